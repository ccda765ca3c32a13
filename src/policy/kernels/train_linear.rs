//! The trainable linear layer as one graph node with a hand-written backward, for training
//! on the CPU: `y = relu?(x · W[rows]ᵀ + b[rows])`, where `rows` picks a block of the weight's
//! rows and the bias's entries (the q, k and v blocks of attention's `in_proj_weight`) or all
//! of them.
//!
//! Composed from candle's ops this is a transpose, a matmul, a broadcast add, a narrow per
//! parameter and a ReLU mask, and candle's backward adds each of their gradients onto fresh
//! zeros. Here the forward is one gemm onto the bias, and the backward computes
//! `dx = dy · W[rows]`, and adds `dW[rows] += dyᵀ · x`, `db[rows] += Σ dy` straight into the
//! variables' set-aside gradients ([`super::grads_aside`]); without a collection, or for a
//! weight that is not a variable, they go to candle as whole-parameter tensors. The ReLU
//! gradient follows PyTorch (`y > 0`). CPU f32 only (the seam, [`super::Kernels`], sends
//! other devices to candle's ops).

use std::mem::MaybeUninit;
use std::ops::Range;

use candle_core::{CpuStorage, CustomOp3, Error, Layout, Result, Shape, Tensor};

use super::cpu_f32::{storage_slice, with_tensor};
use super::gemm::parallelism;
use super::gemm::{gemm_strided, gemm_strided_into_uninit};
use super::grads_aside;

/// The block `rows` of a linear layer's `w` (R, in) and `b` (R) for an input (…, in): `None`
/// is all R rows; an error names `what` and every shape when they do not fit. Returns the rows
/// and `in`.
pub(super) fn linear_rows_of(
    what: &str,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    rows: Option<Range<usize>>,
) -> Result<(Range<usize>, usize)> {
    let (r, k) = w.dims2()?;
    let rows = rows.unwrap_or(0..r);
    if x.dims().last() != Some(&k) || b.dims() != [r] || rows.end > r || rows.is_empty() {
        return Err(Error::Msg(format!(
            "{what}: input {:?}, weight ({r}, {k}), bias {:?}, rows {rows:?}",
            x.dims(),
            b.dims()
        )));
    }
    Ok((rows, k))
}

/// `relu?(x · W[rows]ᵀ + b[rows])` on the last dimension of `x` (…, in), for `w` (R, in), `b`
/// (R); `rows` ⊂ 0..R (`None`: all R). → (…, rows.len()).
pub fn train_linear(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    rows: Option<Range<usize>>,
    relu: bool,
) -> Result<Tensor> {
    let (rows, _) = linear_rows_of("train-linear", x, w, b, rows)?;
    let op = TrainLinear { rows, relu };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

struct TrainLinear {
    rows: Range<usize>,
    relu: bool,
}

impl CustomOp3 for TrainLinear {
    fn name(&self) -> &'static str {
        "pact-train-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s1, l1, self.name())?;
        let w = storage_slice(s2, l2, self.name())?;
        let b = storage_slice(s3, l3, self.name())?;
        let (m, k) = rows_and_features(l1.shape());
        let n = self.rows.len();
        let mut y = b[self.rows.clone()].repeat(m);
        let wb = &w[self.rows.start * k..self.rows.end * k];
        // wb (n, k) row-major, read as its transpose (k, n): row stride 1, column stride k.
        gemm_strided(
            (m, n, k),
            (&mut y, n),
            (x, k, 1),
            (wb, 1, k),
            true,
            parallelism(),
        );
        if self.relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        let mut dims = l1.shape().dims().to_vec();
        *dims.last_mut().expect("checked rank") = n;
        Ok((CpuStorage::F32(y), Shape::from(dims)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (m, k) = rows_and_features(x.shape());
        let n = self.rows.len();
        let r0 = self.rows.start;
        let name = self.name();
        let grad = grad.contiguous()?;
        // Through a ReLU the gradient is masked into a copy; otherwise it is read in place.
        let masked: Option<Vec<f32>> = if self.relu {
            let mask = |g: &[f32]| {
                with_tensor(y, name, |y| {
                    Ok(g.iter()
                        .zip(y)
                        .map(|(&g, &y)| if y > 0.0 { g } else { 0.0 })
                        .collect())
                })
            };
            Some(with_tensor(&grad, name, mask)?)
        } else {
            None
        };
        let grads = |g: &[f32]| -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
            let dx = if x.track_op() {
                let mut dx: Vec<f32> = Vec::with_capacity(m * k);
                with_tensor(w, name, |w| {
                    // dx (m, k) = g (m, n) · W[rows] (n, k), all row-major.
                    let wb = &w[r0 * k..][..n * k];
                    gemm_strided_into_uninit(
                        (m, k, n),
                        (&mut dx.spare_capacity_mut()[..m * k], k),
                        (g, n, 1),
                        (wb, k, 1),
                        parallelism(),
                    );
                    Ok(())
                })?;
                // SAFETY: the gemm wrote the whole (m, k) block.
                unsafe { dx.set_len(m * k) };
                Some(Tensor::from_vec(dx, x.shape(), x.device())?)
            } else {
                None
            };
            let dw = if w.track_op() {
                with_tensor(x, name, |xs| {
                    // dW[rows] += gᵀ · x: gᵀ (n, m) is g read with row stride 1, column
                    // stride n; `dw` holds the whole (R, k) weight.
                    let add = |dw: &mut [f32]| {
                        let block = &mut dw[r0 * k..][..n * k];
                        gemm_strided(
                            (n, k, m),
                            (block, k),
                            (g, 1, n),
                            (xs, k, 1),
                            true,
                            parallelism(),
                        )
                    };
                    if n * k == w.elem_count() {
                        // These rows are the whole weight: its first contribution is
                        // written without zeroing the buffer first.
                        let write = |dw: &mut [MaybeUninit<f32>]| {
                            gemm_strided_into_uninit(
                                (n, k, m),
                                (dw, k),
                                (g, 1, n),
                                (xs, k, 1),
                                parallelism(),
                            )
                        };
                        // SAFETY: the gemm writes the whole (n, k) block, all of `dw`.
                        if unsafe { grads_aside::accumulate_or_write(w, write, add) } {
                            return Ok(None);
                        }
                    }
                    whole_unless_aside(w, add)
                })?
            } else {
                None
            };
            let db = if b.track_op() {
                let add = |db: &mut [f32]| {
                    let db = &mut db[self.rows.clone()];
                    for row in g.chunks_exact(n) {
                        db.iter_mut().zip(row).for_each(|(d, &v)| *d += v);
                    }
                };
                whole_unless_aside(b, add)?
            } else {
                None
            };
            Ok((dx, dw, db))
        };
        match &masked {
            Some(g) => grads(g),
            None => with_tensor(&grad, name, grads),
        }
    }
}

/// A (…, k) shape as the (m, k) matrix of its rows.
fn rows_and_features(shape: &Shape) -> (usize, usize) {
    let k = shape.dims().last().copied().unwrap_or(1);
    (shape.elem_count() / k.max(1), k)
}

/// `add`'s contribution set aside for the variable `p`, or else as a whole-parameter gradient
/// tensor for candle (zero outside the block `add` writes).
fn whole_unless_aside(p: &Tensor, add: impl Fn(&mut [f32])) -> Result<Option<Tensor>> {
    if grads_aside::accumulate(p, &add) {
        return Ok(None);
    }
    let mut whole = vec![0f32; p.elem_count()];
    add(&mut whole);
    Ok(Some(Tensor::from_vec(whole, p.shape(), p.device())?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::assert_close_relative;
    use candle_core::{Device, Var};

    fn var(shape: &[usize]) -> Var {
        Var::from_tensor(&Tensor::randn(0f32, 1.0, shape, &Device::Cpu).unwrap()).unwrap()
    }

    /// A linear layer: ours or the composed one.
    type Layer = dyn Fn(&Tensor, &Tensor, &Tensor, Range<usize>, bool) -> Tensor;

    /// The same layer from candle's ops.
    fn composed(x: &Tensor, w: &Tensor, b: &Tensor, rows: Range<usize>, relu: bool) -> Tensor {
        let n = rows.len();
        let wb = w.narrow(0, rows.start, n).unwrap();
        let bb = b.narrow(0, rows.start, n).unwrap();
        let y = x
            .matmul(&wb.t().unwrap())
            .unwrap()
            .broadcast_add(&bb)
            .unwrap();
        if relu {
            y.relu().unwrap()
        } else {
            y
        }
    }

    /// A loss that uses every kind of call: the q and k blocks of one weight on the same
    /// input, a whole weight twice (the second time on the first output), with and
    /// without ReLU; the inputs with a shape the gemm kernels do not tile evenly.
    fn loss(
        layer: &Layer,
        x: &Tensor,
        (w3, b3): (&Tensor, &Tensor),
        (w, b): (&Tensor, &Tensor),
        weights: &Tensor,
    ) -> Tensor {
        let q = layer(x, w3, b3, 0..5, false);
        let k = layer(x, w3, b3, 5..10, true);
        let h = layer(&(q * k).unwrap(), w, b, 0..5, true);
        let h = layer(&h, w, b, 0..5, false);
        (h.sin().unwrap() * weights).unwrap().sum_all().unwrap()
    }

    #[test]
    fn forward_and_all_gradients_equal_candles_composed_ops() {
        let x = var(&[7, 3]);
        let (w3, b3) = (var(&[15, 3]), var(&[15]));
        let (w, b) = (var(&[5, 5]), var(&[5]));
        let ours = |x: &Tensor, w: &Tensor, b: &Tensor, rows: Range<usize>, relu| {
            train_linear(x, w, b, Some(rows), relu).unwrap()
        };
        let theirs = |x: &Tensor, w: &Tensor, b: &Tensor, rows, relu| composed(x, w, b, rows, relu);
        for rows in [0..15, 5..10, 10..15] {
            for relu in [false, true] {
                let a = ours(&x, &w3, &b3, rows.clone(), relu);
                let e = theirs(&x, &w3, &b3, rows.clone(), relu);
                assert_close_relative(&a, &e, 1e-6, &format!("forward {rows:?} relu {relu}"));
            }
        }
        let params = (w3.as_tensor(), b3.as_tensor());
        let params2 = (w.as_tensor(), b.as_tensor());
        let weights = Tensor::randn(0f32, 1.0, (7, 5), &Device::Cpu).unwrap();
        let seeded = |layer: &Layer| loss(layer, &x, params, params2, &weights);
        let expected = seeded(&theirs).backward().unwrap();
        let plain = seeded(&ours).backward().unwrap();
        let aside = grads_aside::backward_with_grads_aside(&seeded(&ours)).unwrap();
        assert!(!grads_aside::collecting());
        for (got, how) in [(&plain, "candle's backward"), (&aside, "set aside")] {
            for (v, name) in [(&x, "x"), (&w3, "w3"), (&b3, "b3"), (&w, "w"), (&b, "b")] {
                let (a, e) = (got.get(v.as_tensor()), expected.get(v.as_tensor()));
                assert_close_relative(a.unwrap(), e.unwrap(), 1e-5, &format!("d{name}, {how}"));
            }
        }
    }

    #[test]
    fn a_weight_computed_from_a_variable_gets_its_gradient_through_candle() {
        let x = var(&[4, 6]);
        let (w, b) = (var(&[3, 6]), var(&[3]));
        let run = |layer: &dyn Fn(&Tensor, &Tensor, &Tensor) -> Tensor| {
            let scaled = (w.as_tensor() * 3.0).unwrap();
            let y = layer(x.as_tensor(), &scaled, b.as_tensor());
            grads_aside::backward_with_grads_aside(&y.sqr().unwrap().sum_all().unwrap()).unwrap()
        };
        let ours = run(&|x, w, b| train_linear(x, w, b, None, false).unwrap());
        let theirs = run(&|x, w, b| composed(x, w, b, 0..3, false));
        for v in [&x, &w, &b] {
            let (a, e) = (ours.get(v.as_tensor()), theirs.get(v.as_tensor()));
            assert_close_relative(a.unwrap(), e.unwrap(), 1e-5, "computed weight");
        }
    }

    #[test]
    fn inputs_of_any_rank_are_rows_of_their_last_dimension() {
        let x = var(&[2, 3, 4]);
        let (w, b) = (var(&[5, 4]), var(&[5]));
        let y = train_linear(&x, &w, &b, Some(1..4), true).unwrap();
        assert_eq!(y.dims(), [2, 3, 3]);
        let flat = x.reshape((6, 4)).unwrap();
        let e = composed(&flat, &w, &b, 1..4, true)
            .reshape((2, 3, 3))
            .unwrap();
        assert_close_relative(&y, &e, 1e-6, "rank 3");
        let grads = y.sum_all().unwrap().backward().unwrap();
        assert_eq!(grads.get(&x).unwrap().dims(), [2, 3, 4]);
    }

    #[test]
    fn shapes_that_do_not_fit_are_errors() {
        let x = var(&[4, 6]);
        let (w, b) = (var(&[3, 6]), var(&[3]));
        let err = |x: &Tensor, w: &Tensor, b: &Tensor, rows| {
            train_linear(x, w, b, rows, false).unwrap_err().to_string()
        };
        assert!(err(&x.t().unwrap(), &w, &b, None).contains("input [6, 4]"));
        assert!(err(&x, &w, &w.t().unwrap().contiguous().unwrap(), None).contains("bias"));
        assert!(err(&x, &w, &b, Some(2..4)).contains("rows 2..4"));
    }
}
