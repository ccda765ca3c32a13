//! ACT's training loss: padding-aware L1 with LeRobot ≥ 0.6's denominator
//! `Σ(|a − â|·valid) / max(1, Σvalid)` (valid counted per element) and the KL divergence of
//! the VAE posterior from N(0, I), averaged over the batch.

use candle_core::{Result, Tensor};

/// `pred`, `target`, `valid`: (B, C, A); `valid` is 1 for real actions, 0 for padding.
pub fn masked_l1(pred: &Tensor, target: &Tensor, valid: &Tensor) -> Result<Tensor> {
    let num = (pred - target)?.abs()?.mul(valid)?.sum_all()?;
    let den = valid.sum_all()?.to_scalar::<f32>()?.max(1.0);
    num / den as f64
}

/// `mean_b Σ_j −½(1 + logvar − μ² − exp(logvar))`.
pub fn kl_divergence(mu: &Tensor, logvar: &Tensor) -> Result<Tensor> {
    let b = mu.dim(0)?;
    let inner = ((logvar + 1.0)? - mu.sqr()?)?.sub(&logvar.exp()?)?;
    inner.sum_all()? * (-0.5 / b as f64)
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
