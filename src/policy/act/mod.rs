//! LeRobot's ACT in candle, module paths equal to LeRobot's state-dict keys so a
//! `model.safetensors` loads through a VarBuilder. PACT reuses this model with its phase token
//! switched on (see [`crate::policy::phase`]).

pub(crate) mod backbone;
pub mod config;
pub(crate) mod decoder;
pub(crate) mod encoder;
pub mod layers;
pub mod model;
pub mod normalize;
pub(crate) mod position;
pub(crate) mod row_pack;
pub(crate) mod small_backbone;
#[cfg(test)]
pub(crate) mod test_util;
pub(crate) mod vae;
