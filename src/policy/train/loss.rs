//! ACT's training loss: padding-aware L1 with LeRobot ≥ 0.6's denominator
//! `Σ(|a − â|·valid) / max(1, Σvalid)` (valid counted per element) and the KL divergence of
//! the VAE posterior from N(0, I), averaged over the batch. A micro-batch's share of either
//! term takes the whole batch's denominator ([`masked_l1_part`], [`kl_divergence_part`]): the
//! shares then add up to the whole batch's loss, and their gradients to its gradient.

use candle_core::{Result, Tensor};

/// `pred`, `target`, `valid`: (B, C, A); `valid` is 1 for real actions, 0 for padding.
pub fn masked_l1(pred: &Tensor, target: &Tensor, valid: &Tensor) -> Result<Tensor> {
    masked_l1_part(pred, target, valid, valid_count(valid)?)
}

/// `Σvalid` of a batch (or of a micro-batch, to add up over the batch).
pub fn valid_count(valid: &Tensor) -> Result<f32> {
    valid.sum_all()?.to_scalar::<f32>()
}

/// A micro-batch's share of the batch's masked L1: `Σ(|a − â|·valid) / max(1, valid_total)`,
/// `valid_total` counted over the whole batch.
pub fn masked_l1_part(
    pred: &Tensor,
    target: &Tensor,
    valid: &Tensor,
    valid_total: f32,
) -> Result<Tensor> {
    let num = (pred - target)?.abs()?.mul(valid)?.sum_all()?;
    num / valid_total.max(1.0) as f64
}

/// `mean_b Σ_j −½(1 + logvar − μ² − exp(logvar))`.
pub fn kl_divergence(mu: &Tensor, logvar: &Tensor) -> Result<Tensor> {
    kl_divergence_part(mu, logvar, mu.dim(0)?)
}

/// A micro-batch's share of the batch's KL term: its samples' sum over `batch`, the whole
/// batch's size.
pub fn kl_divergence_part(mu: &Tensor, logvar: &Tensor, batch: usize) -> Result<Tensor> {
    let inner = ((logvar + 1.0)? - mu.sqr()?)?.sub(&logvar.exp()?)?;
    inner.sum_all()? * (-0.5 / batch as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn padding_is_excluded_from_numerator_and_denominator() {
        let d = Device::Cpu;
        let pred = Tensor::new(&[[[1f32, 1.0], [5.0, 5.0]]], &d).unwrap();
        let target = Tensor::new(&[[[0f32, 0.0], [0.0, 0.0]]], &d).unwrap();
        let valid = Tensor::new(&[[[1f32, 1.0], [0.0, 0.0]]], &d).unwrap();
        let l = masked_l1(&pred, &target, &valid)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((l - 1.0).abs() < 1e-6, "{l}"); // ≤ 0.5 would give 0.5
        let zero = valid.zeros_like().unwrap();
        assert_eq!(
            masked_l1(&pred, &target, &zero)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap(),
            0.0
        );
    }

    #[test]
    fn kl_is_zero_at_the_prior_and_matches_the_formula() {
        let d = Device::Cpu;
        let mu = Tensor::zeros((2, 3), candle_core::DType::F32, &d).unwrap();
        assert_eq!(
            kl_divergence(&mu, &mu).unwrap().to_scalar::<f32>().unwrap(),
            0.0
        );
        let mu = Tensor::new(&[[1f32, 0.0]], &d).unwrap();
        let lv = Tensor::new(&[[0f32, 1.0]], &d).unwrap();
        let want = -0.5 * ((1.0 + 0.0 - 1.0 - 1.0) + (1.0 + 1.0 - 0.0 - 1f32.exp()));
        let got = kl_divergence(&mu, &lv).unwrap().to_scalar::<f32>().unwrap();
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}
