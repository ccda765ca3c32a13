//! ResNet18's stem max-pool (3×3, stride 2, padding 1) in two forms: from differentiable
//! tensor ops for training (candle's `max_pool2d` has no backward when kernel ≠ stride), and a
//! direct separable CPU kernel (rows, then columns) for inference. Padding taps are ignored,
//! as in PyTorch.

use candle_core::{Device, Result, Tensor};

use super::cpu_f32::with_tensor;

/// Output side of the 3×3 / 2 / pad-1 pool: ⌊(n − 1) / 2⌋ + 1 = ⌈n / 2⌉.
fn out_side(n: usize) -> usize {
    n.div_ceil(2)
}

/// 3×3 / stride-2 / padding-1 max-pool of a non-negative (post-ReLU) map, from differentiable
/// ops: zero padding (exact for non-negative input), the element-wise maximum of the nine
/// shifted views, then every second row and column.
pub fn max_pool_3x3_s2_differentiable(x: &Tensor) -> Result<Tensor> {
    let xp = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
    let (_, _, hp, wp) = xp.dims4()?;
    let (h1, w1) = (hp - 2, wp - 2);
    let mut m: Option<Tensor> = None;
    for di in 0..3 {
        for dj in 0..3 {
            let v = xp.narrow(2, di, h1)?.narrow(3, dj, w1)?;
            m = Some(match m {
                None => v,
                Some(m) => m.maximum(&v)?,
            });
        }
    }
    let m = m.ok_or_else(|| candle_core::Error::Msg("empty pool".into()))?;
    let rows: Vec<u32> = (0..h1).step_by(2).map(|i| i as u32).collect();
    let cols: Vec<u32> = (0..w1).step_by(2).map(|i| i as u32).collect();
    let ri = Tensor::new(rows.as_slice(), xp.device())?;
    let ci = Tensor::new(cols.as_slice(), xp.device())?;
    m.index_select(&ri, 2)?.index_select(&ci, 3)
}

/// The same pool for inference: a direct separable kernel on the CPU,
/// candle's `max_pool2d` on a zero-padded map elsewhere. Any real input (padding ignored).
pub fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    if !x.device().is_cpu() || x.dtype() != candle_core::DType::F32 {
        return x
            .pad_with_zeros(2, 1, 1)?
            .pad_with_zeros(3, 1, 1)?
            .max_pool2d_with_stride((3, 3), (2, 2));
    }
    let x = x.contiguous()?;
    let (n, c, h, w) = x.dims4()?;
    let (ho, wo) = (out_side(h), out_side(w));
    let mut out = vec![0f32; n * c * ho * wo];
    with_tensor(&x, "max-pool", |src| {
        // Rows first (three full rows, contiguous), then columns of the row maxima.
        let mut colmax = vec![0f32; w];
        for (plane, dst) in src.chunks_exact(h * w).zip(out.chunks_exact_mut(ho * wo)) {
            for (i, drow) in dst.chunks_exact_mut(wo).enumerate() {
                let lo = (2 * i).saturating_sub(1);
                let hi = (2 * i + 1).min(h - 1);
                colmax.copy_from_slice(&plane[lo * w..][..w]);
                for y in lo + 1..=hi {
                    for (d, &v) in colmax.iter_mut().zip(&plane[y * w..][..w]) {
                        *d = d.max(v);
                    }
                }
                // Output column j covers columns 2j-1, 2j, 2j+1 (those inside the map).
                drow[0] = if w > 1 {
                    colmax[0].max(colmax[1])
                } else {
                    colmax[0]
                };
                for (j, d) in drow.iter_mut().enumerate().skip(1) {
                    let m = colmax[2 * j - 1].max(colmax[2 * j]);
                    *d = match colmax.get(2 * j + 1) {
                        Some(&v) => m.max(v),
                        None => m,
                    };
                }
            }
        }
        Ok(())
    })?;
    Tensor::from_vec(out, (n, c, ho, wo), &Device::Cpu)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::max_abs_diff;

    #[test]
    fn direct_and_differentiable_pools_equal_candles_on_even_and_odd_maps() {
        let dev = Device::Cpu;
        for (b, h, w) in [(1, 8, 12), (2, 7, 9), (1, 1, 1), (2, 2, 3), (1, 48, 64)] {
            let x = Tensor::rand(0f32, 1.0, (b, 3, h, w), &dev).unwrap();
            let want = x
                .pad_with_zeros(2, 1, 1)
                .unwrap()
                .pad_with_zeros(3, 1, 1)
                .unwrap()
                .max_pool2d_with_stride((3, 3), (2, 2))
                .unwrap();
            for got in [
                max_pool_3x3_s2(&x).unwrap(),
                max_pool_3x3_s2_differentiable(&x).unwrap(),
            ] {
                assert_eq!(got.dims(), want.dims(), "{b}×{h}×{w}");
                assert_eq!(max_abs_diff(&got, &want), 0.0, "{b}×{h}×{w}");
            }
        }
    }

    #[test]
    fn direct_pool_ignores_padding_for_negative_input() {
        // PyTorch pads with -inf: a negative corner value survives.
        let x = Tensor::new(&[[-1f32, -2.0], [-3.0, -4.0]], &Device::Cpu)
            .unwrap()
            .reshape((1, 1, 2, 2))
            .unwrap();
        let y = max_pool_3x3_s2(&x).unwrap().flatten_all().unwrap();
        assert_eq!(y.to_vec1::<f32>().unwrap(), vec![-1.0]);
    }
}
