//! LeRobot's ACT in candle, module paths equal to LeRobot's state-dict keys so a
//! `model.safetensors` loads through a VarBuilder. PACT reuses this model with its phase token
//! switched on (see [`crate::policy::pact`]).

pub mod backbone;
mod buffers;
pub mod config;
pub mod conv;
pub(crate) mod cpu_f32;
pub mod decoder;
mod dropout_mask;
pub mod encoder;
pub mod fused;
pub mod fused_conv;
pub mod grads_aside;
pub mod layers;
pub mod model;
pub mod normalize;
pub mod pool;
pub mod position;
pub mod row_pack;
pub mod simd;
pub mod small_backbone;
mod softmax;
#[cfg(test)]
pub(crate) mod test_util;
pub mod thin_gemm;
pub mod train_attention;
pub mod train_linear;
mod transpose;
pub mod vae;
mod winograd;
mod winograd_train;
