//! ResNet18's stem max-pool (3×3, stride 2, padding 1): a direct separable CPU kernel (rows,
//! then columns) for inference ([`max_pool_3x3_s2`]), the same kernel as one graph node with
//! a hand-written backward for training ([`max_pool_3x3_s2_train`]; candle's `max_pool2d` has
//! no backward when kernel ≠ stride), both CPU f32, and a version from differentiable tensor
//! ops for other devices. Padding taps are ignored, as in PyTorch, and the backward routes
//! each output's gradient to the first maximum of its window in row-major scan order, as
//! PyTorch's CPU kernel does on ties.

use candle_core::{CpuStorage, CustomOp1, Device, Layout, Result, Shape, Tensor};

use super::cpu_f32::{storage_slice, with_tensor};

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

/// The same pool for inference: a direct separable kernel (CPU f32). Any real input
/// (padding ignored).
pub fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    let x = x.contiguous()?;
    let (n, c, h, w) = x.dims4()?;
    let out = with_tensor(&x, "max-pool", |src| Ok(pool_forward(src, h, w)))?;
    Tensor::from_vec(out, (n, c, out_side(h), out_side(w)), &Device::Cpu)
}

/// The pool for training: one graph node whose backward sends each output's gradient to the
/// first maximum of its window (row-major scan, padding ignored), PyTorch's rule. Any real
/// input (CPU f32).
pub fn max_pool_3x3_s2_train(x: &Tensor) -> Result<Tensor> {
    x.dims4()?;
    x.contiguous()?.apply_op1(MaxPoolTrain)
}

/// The separable kernel over contiguous (…, H, W) planes.
fn pool_forward(src: &[f32], h: usize, w: usize) -> Vec<f32> {
    let (ho, wo) = (out_side(h), out_side(w));
    let planes = src.len() / (h * w).max(1);
    let mut out = vec![0f32; planes * ho * wo];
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
    out
}

struct MaxPoolTrain;

impl CustomOp1 for MaxPoolTrain {
    fn name(&self) -> &'static str {
        "pact-max-pool-3x3-s2"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, c, h, w) = layout.shape().dims4()?;
        let src = storage_slice(storage, layout, self.name())?;
        let out = pool_forward(src, h, w);
        Ok((
            CpuStorage::F32(out),
            Shape::from((n, c, out_side(h), out_side(w))),
        ))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (_, _, h, w) = x.dims4()?;
        let (ho, wo) = (out_side(h), out_side(w));
        let (x, grad) = (x.contiguous()?, grad.contiguous()?);
        let mut dx = vec![0f32; x.elem_count()];
        with_tensor(&x, self.name(), |xs| {
            with_tensor(&grad, self.name(), |gs| {
                for ((plane, gp), dp) in xs
                    .chunks_exact(h * w)
                    .zip(gs.chunks_exact(ho * wo))
                    .zip(dx.chunks_exact_mut(h * w))
                {
                    for (i, grow) in gp.chunks_exact(wo).enumerate() {
                        let (r0, r1) = ((2 * i).saturating_sub(1), (2 * i + 1).min(h - 1));
                        for (j, &g) in grow.iter().enumerate() {
                            let (c0, c1) = ((2 * j).saturating_sub(1), (2 * j + 1).min(w - 1));
                            // PyTorch's scan: the first strictly larger value (or NaN) wins.
                            let mut best = r0 * w + c0;
                            let mut max = f32::NEG_INFINITY;
                            for r in r0..=r1 {
                                for (cc, &v) in plane[r * w..][c0..=c1].iter().enumerate() {
                                    if v > max || v.is_nan() {
                                        max = v;
                                        best = r * w + c0 + cc;
                                    }
                                }
                            }
                            dp[best] += g;
                        }
                    }
                }
                Ok(())
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{assert_gradients_match_finite_differences, max_abs_diff};
    use candle_core::{DType, Var};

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
                max_pool_3x3_s2_train(&x).unwrap(),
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

    #[test]
    fn training_pool_gradient_equals_the_composed_pools_on_even_and_odd_maps() {
        // Random non-negative maps have no ties, so both backward rules agree.
        let dev = Device::Cpu;
        for (b, h, w) in [(1, 8, 12), (2, 7, 9), (1, 1, 1), (2, 2, 3), (1, 5, 6)] {
            let x =
                Var::from_tensor(&Tensor::rand(0f32, 1.0, (b, 3, h, w), &dev).unwrap()).unwrap();
            let ours = max_pool_3x3_s2_train(&x).unwrap();
            let theirs = max_pool_3x3_s2_differentiable(&x).unwrap();
            let loss_w = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
            let loss = |y: &Tensor| y.mul(&loss_w).unwrap().sum_all().unwrap();
            let g1 = loss(&ours).backward().unwrap();
            let g2 = loss(&theirs).backward().unwrap();
            let (a, e) = (
                g1.get(x.as_tensor()).unwrap(),
                g2.get(x.as_tensor()).unwrap(),
            );
            assert_eq!(a.dims(), x.dims(), "{b}×{h}×{w}");
            assert!(max_abs_diff(a, e) < 1e-6, "{b}×{h}×{w}");
        }
    }

    #[test]
    fn training_pool_routes_ties_to_the_first_maximum_in_scan_order() {
        // All equal: window (i, j) covers rows 2i-1..2i+1 and columns 2j-1..2j+1 inside the
        // map; PyTorch's CPU kernel keeps the first strictly larger value of a row-major scan,
        // so each window's gradient lands on its top-left in-map pixel.
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::ones((1, 1, 3, 3), DType::F32, &dev).unwrap()).unwrap();
        let y = max_pool_3x3_s2_train(&x).unwrap();
        assert_eq!(y.dims(), &[1, 1, 2, 2]);
        let wts = Tensor::new(&[1f32, 2.0, 3.0, 4.0], &dev)
            .unwrap()
            .reshape((1, 1, 2, 2))
            .unwrap();
        let grads = y.mul(&wts).unwrap().sum_all().unwrap().backward().unwrap();
        let g = grads.get(x.as_tensor()).unwrap().flatten_all().unwrap();
        assert_eq!(
            g.to_vec1::<f32>().unwrap(),
            vec![1.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0]
        );
        // A tie between a later row and an earlier one, and negative values (padding ignored):
        // the window of output (0, 0) is rows 0..1, columns 0..1.
        let x = Var::from_tensor(
            &Tensor::new(&[[-3f32, -1.0], [-1.0, -2.0]], &dev)
                .unwrap()
                .reshape((1, 1, 2, 2))
                .unwrap(),
        )
        .unwrap();
        let y = max_pool_3x3_s2_train(&x).unwrap();
        assert_eq!(
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            vec![-1.0]
        );
        let grads = y.sum_all().unwrap().backward().unwrap();
        let g = grads.get(x.as_tensor()).unwrap().flatten_all().unwrap();
        assert_eq!(g.to_vec1::<f32>().unwrap(), vec![0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn training_pool_gradient_matches_finite_differences() {
        // Values 0.1 apart (a shuffled ramp), so a ±0.01 step never changes a window's argmax.
        let dev = Device::Cpu;
        let n = 2 * 2 * 7 * 6;
        let vals: Vec<f32> = (0..n).map(|i| ((i * 37) % n) as f32 * 0.1 - 4.0).collect();
        let x = Var::from_tensor(&Tensor::from_vec(vals, (2, 2, 7, 6), &dev).unwrap()).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 2, 4, 3), &dev).unwrap()).unwrap();
        assert_gradients_match_finite_differences(
            |x, w| {
                max_pool_3x3_s2_train(x)
                    .unwrap()
                    .mul(w)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            },
            &x,
            &w,
            |n| [0, 5, n / 2, n - 1],
            "max-pool",
        );
    }
}
