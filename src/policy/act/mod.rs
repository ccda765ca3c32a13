//! LeRobot's ACT in candle, module paths equal to LeRobot's state-dict keys so a
//! `model.safetensors` loads through a VarBuilder. PACT reuses this model with its phase token
//! switched on (see [`crate::policy::phase`]).

pub mod backbone;
pub mod config;
pub mod decoder;
pub mod encoder;
pub mod layers;
pub mod model;
pub mod normalize;
pub mod position;
pub mod row_pack;
pub mod small_backbone;
#[cfg(test)]
pub(crate) mod test_util;
pub mod vae;
