//! Inference softmax over the last dimension with an exponential the compiler vectorizes
//! (attention's scores: LeRobot's default configuration takes 11.6 M exponentials a step).
//!
//! candle's softmax calls the C library's `expf` once per element, about 2 ns each here. This
//! one evaluates Cephes' single-precision polynomial eight lanes at a time, with plain
//! multiplies and adds and no table, within 1 ulp of the true value; it is compiled for each
//! instruction-set level ([`crate::multiversioned`]) with the same operations in the same
//! order, so every level gives the same bits. No backward: training takes
//! [`super::fused::softmax_last_dim`].

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu_f32::{share_out, storage_slice};

/// Lanes evaluated together.
const LANES: usize = 8;

/// `exp(x)` for x ≤ 88: 0 is not reached (below −87.34 the result is 2⁻¹²⁶), nor is ∞.
#[inline(always)]
fn exp_lane(x: f32) -> f32 {
    // Cephes `expf`: x = n·ln 2 + r, |r| ≤ ln 2 / 2, exp(r) by a degree-7 polynomial, times 2ⁿ.
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding it rounds to an integer (to even), kept in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.336_54, 88.0);
    let shifted = x * LOG2E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let z = r * r;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5; // Cephes: 5.0000001201e-1, which is 0.5 in f32
    let e = p * z + r + 1.0;
    // 2ⁿ from n's bits inside `shifted` (0x4B40_0000 + n for |n| < 2²²).
    let two_n = f32::from_bits(shifted.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23);
    e * two_n
}

crate::multiversioned! {
/// Each row of `d` elements of `y` ← its softmax, `exp(v − max) / Σ exp(v − max)`.
fn softmax_rows(y: &mut [f32], d: usize) {
    for row in y.chunks_exact_mut(d) {
        let mut lanes = [f32::NEG_INFINITY; LANES];
        let mut blocks = row.chunks_exact(LANES);
        for b in &mut blocks {
            for (m, &v) in lanes.iter_mut().zip(b) {
                *m = m.max(v);
            }
        }
        let tail_max = blocks.remainder().iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        let max = lanes.iter().fold(tail_max, |m, &v| m.max(v));
        let mut sums = [0f32; LANES];
        let mut blocks = row.chunks_exact_mut(LANES);
        for b in &mut blocks {
            for (s, v) in sums.iter_mut().zip(b.iter_mut()) {
                *v = exp_lane(*v - max);
                *s += *v;
            }
        }
        let mut sum = 0f32;
        for v in blocks.into_remainder() {
            *v = exp_lane(*v - max);
            sum += *v;
        }
        let sum = sums.iter().fold(sum, |a, &s| a + s);
        let inv = 1.0 / sum;
        row.iter_mut().for_each(|v| *v *= inv);
    }
}
}

/// Softmax over the last dimension, for inference (no backward).
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    if x.rank() == 0 {
        return Err(candle_core::Error::Msg("softmax of a scalar".into()));
    }
    x.contiguous()?.apply_op1_no_bwd(&Softmax)
}

struct Softmax;

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "pact-inference-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s, l, self.name())?;
        let d = l.shape().dims().last().copied().unwrap_or(0);
        if d == 0 {
            return Ok((CpuStorage::F32(Vec::new()), l.shape().clone()));
        }
        let mut y = x.to_vec();
        if share_out(y.len()) {
            // Blocks of whole rows, about 16 K elements each.
            let rows = (16_384 / d).max(1);
            y.par_chunks_mut(rows * d)
                .for_each(|block| softmax_rows(block, d));
        } else {
            softmax_rows(&mut y, d);
        }
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::kernels::simd::{capped, Level};
    use candle_core::Device;
    use candle_core::D;

    #[test]
    fn the_exponential_is_within_one_ulp_from_the_smallest_normal_result_to_88() {
        let mut worst = 0f64;
        let mut x = -87.3f32;
        while x <= 88.0 {
            let got = f64::from(exp_lane(x));
            let want = f64::from(x).exp();
            // One ulp of the f32 nearest the true value.
            let ulp =
                f64::from(f32::from_bits((want as f32).to_bits() + 1)) - f64::from(want as f32);
            worst = worst.max((got - want).abs() / ulp);
            x += 0.000_37;
        }
        assert!(worst <= 1.0, "worst error {worst} ulp");
        // The clamp: far below, about the smallest normal, never 0; 0 gives exactly 1.
        for x in [f32::NEG_INFINITY, -1.0e4, -88.0] {
            let e = exp_lane(x);
            assert!(e > 0.0 && e < 1.01 * f32::MIN_POSITIVE, "exp({x}) = {e}");
        }
        assert_eq!(exp_lane(0.0), 1.0);
    }

    #[test]
    fn rows_equal_candles_softmax_with_the_same_bits_at_every_level() {
        // Row lengths with and without a partial block of lanes; one row with a -inf (a
        // masked key) and large spreads.
        for d in [1usize, 7, 8, 26, 602] {
            let x = Tensor::randn(0f32, 4.0, (3, 5, d), &Device::Cpu).unwrap();
            let mut v = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            if d > 1 {
                v[1] = f32::NEG_INFINITY;
                v[d] = 80.0;
            }
            let x = Tensor::from_vec(v, (3, 5, d), &Device::Cpu).unwrap();
            let want = candle_nn::ops::softmax_last_dim(&x).unwrap();
            let got = softmax_last_dim(&x).unwrap();
            let diff = (&got - &want)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff <= 1e-6, "row of {d}: max |Δ| {diff}");
            let sums = got.sum(D::Minus1).unwrap().flatten_all().unwrap();
            for s in sums.to_vec1::<f32>().unwrap() {
                assert!((s - 1.0).abs() <= 1e-5, "row of {d} sums to {s}");
            }
            let bits = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for level in [Level::Baseline, Level::Avx2, Level::Avx512] {
                let capped_out = capped(level, || softmax_last_dim(&x).unwrap());
                assert_eq!(bits(&capped_out), bits(&got), "row of {d}, {level:?}");
            }
        }
    }
}
