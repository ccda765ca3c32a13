//! AdamW (torch semantics: decoupled weight decay applied before the Adam step) with global
//! gradient-norm clipping. The moment estimates are exposed so training can resume exactly.
//! On the CPU each parameter and its moments are updated in place, in one pass over their
//! elements; elsewhere with tensor ops (the same arithmetic, tested equal).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use rayon::prelude::*;

use crate::policy::kernels::cpu_f32::{
    is_contiguous_cpu_f32, share_out, with_tensor, with_tensor_mut,
};
use crate::policy::kernels::{simd, Kernels};

/// Elements per block of the update and of the gradient norm's partial sums. The blocks are
/// fixed, whatever the thread count, so the norm's additions, and so every bit of a training
/// run, do not depend on it.
pub(super) const BLOCK: usize = 1 << 15;

/// True when the blocks of `n` elements are worth sharing out over the threads: at least
/// two of them, and [`share_out`]'s conditions.
fn in_parallel(n: usize) -> bool {
    n >= 2 * BLOCK && share_out(n)
}

/// The scalars of one update, as f32 (what candle's tensor-scalar ops compute with).
#[derive(Debug, Clone, Copy)]
struct Coefs {
    clip: f32,
    beta1: f32,
    one_minus_beta1: f32,
    beta2: f32,
    one_minus_beta2: f32,
    decay: f32,
    inv_bc1: f32,
    inv_bc2: f32,
    eps: f32,
    lr: f32,
}

/// True when every tensor is a contiguous f32 CPU tensor of `n` elements.
fn fusable(n: usize, ts: &[&Tensor]) -> bool {
    ts.iter()
        .all(|t| is_contiguous_cpu_f32(t) && t.elem_count() == n)
}

/// One AdamW update of `p` and its moments `m`, `v`, in place and in a single pass over their
/// elements. Returns false, touching nothing, when the tensors are not contiguous f32 CPU
/// tensors (the caller then uses tensor ops). Zero moments give the first step's update.
fn update_in_place(p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, k: Coefs) -> Result<bool> {
    if !fusable(p.elem_count(), &[p, g, m, v]) {
        return Ok(false);
    }
    with_tensor(g, "adamw", |gs| {
        with_tensor_mut(m, "adamw", |ms| {
            with_tensor_mut(v, "adamw", |vs| {
                with_tensor_mut(p, "adamw", |ps| {
                    update_blocks(ps, ms, vs, gs, k);
                    Ok(())
                })
            })
        })
    })?;
    Ok(true)
}

/// [`update_elements`] on each block of [`BLOCK`] elements, the blocks shared out over the
/// threads when there are several (each element's update is independent of the others, so
/// the bits are the same).
fn update_blocks(ps: &mut [f32], ms: &mut [f32], vs: &mut [f32], gs: &[f32], k: Coefs) {
    if !in_parallel(ps.len()) {
        return update_elements(ps, ms, vs, gs, k);
    }
    // The workers run at this thread's level (tests cap it to check every path).
    let level = simd::current();
    ps.par_chunks_mut(BLOCK)
        .zip(ms.par_chunks_mut(BLOCK))
        .zip(vs.par_chunks_mut(BLOCK))
        .zip(gs.par_chunks(BLOCK))
        .for_each(|(((p, m), v), g)| simd::capped(level, || update_elements(p, m, v, g, k)));
}

crate::multiversioned! {
/// The update of each element (vectorised per CPU; no fused multiply-adds, so every level
/// gives the same bits).
fn update_elements(ps: &mut [f32], ms: &mut [f32], vs: &mut [f32], gs: &[f32], k: Coefs) {
    for (((p, m), v), &g) in ps.iter_mut().zip(ms.iter_mut()).zip(vs.iter_mut()).zip(gs) {
        let g = g * k.clip;
        *m = *m * k.beta1 + g * k.one_minus_beta1;
        *v = *v * k.beta2 + g * g * k.one_minus_beta2;
        let upd = (*m * k.inv_bc1) / ((*v * k.inv_bc2).sqrt() + k.eps);
        *p = *p * k.decay - upd * k.lr;
    }
}
}

/// Σ g² over the elements of one gradient, in f64: the partial sums of the [`BLOCK`]-element
/// blocks (shared out over the threads when there are several), added in block order.
pub(super) fn sum_of_squares(g: &Tensor) -> Result<f64> {
    if fusable(g.elem_count(), &[g]) {
        with_tensor(g, "adamw", |gs| {
            let sums: Vec<f64> = if in_parallel(gs.len()) {
                gs.par_chunks(BLOCK).map(block_sum_of_squares).collect()
            } else {
                gs.chunks(BLOCK).map(block_sum_of_squares).collect()
            };
            Ok(sums.iter().sum())
        })
    } else {
        Ok(g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64)
    }
}

/// Σ x² of one block, in f64, in 16 partial sums so that the loop runs across vector lanes.
pub(super) fn block_sum_of_squares(xs: &[f32]) -> f64 {
    let mut acc = [0f64; 16];
    let chunks = xs.chunks_exact(16);
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&x| f64::from(x).powi(2))
        .sum();
    for chunk in chunks {
        for (a, &x) in acc.iter_mut().zip(chunk) {
            *a += f64::from(x) * f64::from(x);
        }
    }
    acc.iter().sum::<f64>() + tail
}

pub struct AdamW {
    pub vars: Vec<(String, Var)>,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    pub clip_norm: f64,
    pub step: usize,
    pub m: HashMap<String, Tensor>,
    pub v: HashMap<String, Tensor>,
    /// Always use the tensor-op form: candle's ops ([`Kernels::Candle`]), and tests comparing
    /// the two.
    composed: bool,
}

impl AdamW {
    pub fn new(vars: Vec<(String, Var)>, lr: f64, weight_decay: f64, clip_norm: f64) -> AdamW {
        AdamW {
            vars,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            clip_norm,
            step: 0,
            m: HashMap::new(),
            v: HashMap::new(),
            composed: false,
        }
    }

    /// The update through `kernels`: in place on the CPU kernels, tensor ops with candle's.
    pub(crate) fn with_kernels(mut self, kernels: Kernels) -> AdamW {
        self.composed = !kernels.is_fast();
        self
    }

    /// Global L2 norm of the gradients of the optimised variables.
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        self.grad_norm_with(grads, &[])
    }

    /// [`AdamW::grad_norm`], taking each variable's Σ g² from `squares` (in `vars`' order)
    /// where it has one: the same bits when those were computed as [`sum_of_squares`] does.
    fn grad_norm_with(&self, grads: &GradStore, squares: &[Option<f64>]) -> Result<f64> {
        let mut total = 0f64;
        for (i, (_, var)) in self.vars.iter().enumerate() {
            if let Some(g) = grads.get(var.as_tensor()) {
                total += match squares.get(i).copied().flatten() {
                    Some(s) => s,
                    None => sum_of_squares(g)?,
                };
            }
        }
        Ok(total.sqrt())
    }

    /// Clip, then apply one AdamW update. Returns the gradient norm before clipping.
    pub fn step(&mut self, grads: &GradStore) -> Result<f64> {
        self.step_with_squares(grads, &[])
    }

    /// [`AdamW::step`] with the Σ g² of some gradients already known (`squares`, in `vars`'
    /// order; `None` where not), so that the clipping norm does not read them again.
    pub fn step_with_squares(&mut self, grads: &GradStore, squares: &[Option<f64>]) -> Result<f64> {
        let norm = self.grad_norm_with(grads, squares)?;
        let clip = if self.clip_norm > 0.0 && norm > self.clip_norm {
            self.clip_norm / (norm + 1e-6)
        } else {
            1.0
        };
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let k = Coefs {
            clip: clip as f32,
            beta1: self.beta1 as f32,
            one_minus_beta1: (1.0 - self.beta1) as f32,
            beta2: self.beta2 as f32,
            one_minus_beta2: (1.0 - self.beta2) as f32,
            decay: (1.0 - self.lr * self.weight_decay) as f32,
            inv_bc1: (1.0 / bc1) as f32,
            inv_bc2: (1.0 / bc2) as f32,
            eps: self.eps as f32,
            lr: self.lr as f32,
        };
        for (name, var) in &self.vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            if !self.composed {
                let p = var.as_tensor();
                let zeros = || Tensor::zeros(p.shape(), p.dtype(), p.device());
                if !self.m.contains_key(name) {
                    self.m.insert(name.clone(), zeros()?);
                    self.v.insert(name.clone(), zeros()?);
                }
                if update_in_place(p, g, &self.m[name], &self.v[name], k)? {
                    continue;
                }
            }
            let g = (g * clip)?;
            let m = match self.m.get(name) {
                Some(m) => ((m * self.beta1)? + (&g * (1.0 - self.beta1))?)?,
                None => (&g * (1.0 - self.beta1))?,
            };
            let v = match self.v.get(name) {
                Some(v) => ((v * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?,
                None => (g.sqr()? * (1.0 - self.beta2))?,
            };
            let p = var.as_tensor();
            let decayed = (p * (1.0 - self.lr * self.weight_decay))?;
            let upd = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            var.set(&(decayed - (upd * self.lr)?)?)?;
            self.m.insert(name.clone(), m.detach());
            self.v.insert(name.clone(), v.detach());
        }
        Ok(norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::max_abs_diff;
    use candle_core::Device;

    fn vars(seed: f64) -> Vec<(String, Var)> {
        let dev = Device::Cpu;
        [("a", vec![3, 5]), ("b", vec![7]), ("frozen", vec![2])]
            .into_iter()
            .map(|(n, shape)| {
                let len: usize = shape.iter().product();
                let vals: Vec<f32> = (0..len)
                    .map(|i| ((i as f64 * 0.37 + seed).sin() * 2.0) as f32)
                    .collect();
                let t = Tensor::from_vec(vals, shape, &dev).unwrap();
                (n.to_string(), Var::from_tensor(&t).unwrap())
            })
            .collect()
    }

    /// sum(p³ / 3 + c·p) over "a" and "b" only: "frozen" gets no gradient.
    fn grads(vars: &[(String, Var)], c: f64) -> GradStore {
        let mut loss = Tensor::new(0f32, &Device::Cpu).unwrap();
        for (_, v) in vars.iter().filter(|(n, _)| n != "frozen") {
            let p = v.as_tensor();
            let term = ((p.powf(3.0).unwrap() / 3.0).unwrap() + (p * c).unwrap()).unwrap();
            loss = (loss + term.sum_all().unwrap()).unwrap();
        }
        loss.backward().unwrap()
    }

    #[test]
    fn the_single_pass_update_equals_the_tensor_op_form() {
        // clip_norm 1.0 clips every step here; 1e9 never does.
        for clip_norm in [1.0, 1e9] {
            let (va, vb) = (vars(0.3), vars(0.3));
            let mut fused = AdamW::new(va.clone(), 1e-2, 1e-2, clip_norm);
            let mut composed = AdamW::new(vb.clone(), 1e-2, 1e-2, clip_norm);
            composed.composed = true;
            for step in 0..4 {
                let c = 0.5 - step as f64 * 0.3;
                let na = fused.step(&grads(&va, c)).unwrap();
                let nb = composed.step(&grads(&vb, c)).unwrap();
                assert!((na - nb).abs() <= 1e-6 * nb.max(1.0));
                for ((name, a), (_, b)) in va.iter().zip(&vb) {
                    let d = max_abs_diff(a.as_tensor(), b.as_tensor());
                    assert!(d <= 1e-6, "{name} step {step} clip {clip_norm}: {d}");
                }
                for key in ["a", "b"] {
                    for (ma, mb) in [(&fused.m, &composed.m), (&fused.v, &composed.v)] {
                        let d = max_abs_diff(&ma[key], &mb[key]);
                        assert!(d <= 1e-6, "moment of {key} step {step}: {d}");
                    }
                }
            }
            // The parameters moved, and the one without a gradient did not.
            let start = vars(0.3);
            let moved = |i: usize| max_abs_diff(va[i].1.as_tensor(), start[i].1.as_tensor());
            assert!(moved(0) > 1e-3 && moved(1) > 1e-3);
            assert_eq!(moved(2), 0.0);
            assert!(!fused.m.contains_key("frozen"));
        }
    }

    /// The block-wise (and, with several threads, parallel) update gives the bits of one pass
    /// over all the elements, and the blocked norm equals an f64 sum of squares.
    #[test]
    fn the_blocked_update_and_norm_equal_one_pass() {
        let n = 5 * BLOCK + 123;
        let wave = |i: usize, f: f64| ((i as f64 * f).sin() * 0.1) as f32;
        let k = Coefs {
            clip: 0.7,
            beta1: 0.9,
            one_minus_beta1: 0.1,
            beta2: 0.999,
            one_minus_beta2: 0.001,
            decay: 0.9999,
            inv_bc1: 10.0,
            inv_bc2: 1000.0,
            eps: 1e-8,
            lr: 1e-3,
        };
        let start = |f: f64| (0..n).map(|i| wave(i, f)).collect::<Vec<f32>>();
        let gs = start(0.11);
        let (mut p1, mut m1, mut v1) = (start(0.3), start(0.5), start(0.7));
        let (mut p2, mut m2, mut v2) = (p1.clone(), m1.clone(), v1.clone());
        v1.iter_mut()
            .chain(v2.iter_mut())
            .for_each(|v| *v = v.abs());
        update_blocks(&mut p1, &mut m1, &mut v1, &gs, k);
        update_elements(&mut p2, &mut m2, &mut v2, &gs, k);
        assert!(p1 == p2 && m1 == m2 && v1 == v2, "blocked update differs");
        assert_ne!(p1, start(0.3), "the update changed nothing");

        let g = Tensor::from_vec(gs.clone(), n, &Device::Cpu).unwrap();
        let exact: f64 = gs.iter().map(|&x| f64::from(x).powi(2)).sum();
        let got = sum_of_squares(&g).unwrap();
        assert!(
            (got - exact).abs() <= 1e-12 * exact,
            "{got} against {exact}"
        );
    }
}
