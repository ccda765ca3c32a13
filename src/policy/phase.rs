//! PACT's phase token: ACT plus one more 1-D encoder token carrying the episode phase
//! (frame index / maximum episode length, clamped to [0, 1]). The phase is expanded into
//! Fourier features `[sin(kπφ), cos(kπφ)]` for k = 1..F and projected to the model width by
//! `model.encoder_phase_input_proj`; the token gets its own learned row of
//! `model.encoder_1d_feature_pos_embed` (after latent, state and env). ACT and PACT share one
//! model code path: the config's `"type": "pact"` switches the token on.

/// Phase of a frame: `frame / max_len`, clamped to [0, 1] (0 when `max_len` is 0).
pub fn phase_of(frame: usize, max_len: usize) -> f32 {
    if max_len == 0 {
        return 0.0;
    }
    (frame as f32 / max_len as f32).clamp(0.0, 1.0)
}

/// Fourier features of one phase value: `2·n_freq` numbers.
pub fn fourier_features(phase: f32, n_freq: usize) -> Vec<f32> {
    let p = phase.clamp(0.0, 1.0);
    let mut out = Vec::with_capacity(2 * n_freq);
    for k in 1..=n_freq {
        let a = k as f32 * std::f32::consts::PI * p;
        out.push(a.sin());
        out.push(a.cos());
    }
    out
}

/// [`fourier_features`] of a phase tensor `(B,)` with tensor ops → `(B, 2·n_freq)`, laid out
/// `[sin(πφ), cos(πφ), sin(2πφ), …]` and bit-identical to the CPU version for phases in
/// [0, 1] (same f32 products, same `sin`/`cos`). Differentiable in the phase; the input is
/// not clamped (clamp before making it a variable).
pub fn fourier_features_tensor(
    phase: &candle_core::Tensor,
    n_freq: usize,
) -> candle_core::Result<candle_core::Tensor> {
    let b = phase.dim(0)?;
    let freqs: Vec<f32> = (1..=n_freq)
        .map(|k| k as f32 * std::f32::consts::PI)
        .collect();
    let freqs = candle_core::Tensor::from_vec(freqs, (1, n_freq), phase.device())?;
    let angles = phase.reshape((b, 1))?.broadcast_mul(&freqs)?;
    candle_core::Tensor::stack(&[angles.sin()?, angles.cos()?], 2)?.reshape((b, 2 * n_freq))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensor_features_are_bit_identical_to_the_cpu_features() {
        let phases = [0.0f32, 1e-3, 0.123_456, 0.25, 0.5, 0.77, 0.999, 1.0];
        let t = candle_core::Tensor::new(&phases[..], &candle_core::Device::Cpu).unwrap();
        let got = fourier_features_tensor(&t, 5)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        for (row, p) in got.iter().zip(phases) {
            let want = fourier_features(p, 5);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(row), bits(&want), "phase {p}");
        }
    }

    #[test]
    fn phase_is_clamped_and_features_are_distinct() {
        assert_eq!(phase_of(50, 100), 0.5);
        assert_eq!(phase_of(150, 100), 1.0);
        assert_eq!(phase_of(3, 0), 0.0);
        let a = fourier_features(0.0, 4);
        assert_eq!(a, vec![0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]);
        let b = fourier_features(0.5, 4);
        assert!((b[0] - 1.0).abs() < 1e-6 && b[1].abs() < 1e-6);
        assert_ne!(fourier_features(0.25, 4), fourier_features(0.75, 4));
    }
}
