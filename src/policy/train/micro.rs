//! Micro-batches: how a step's batch is split over the threads, the one-thread pools they run
//! on, and the sum of their gradients (with each sum's Σ g² for the clipping norm). The
//! trainer ([`super::trainer`]) runs them.

use std::mem::MaybeUninit;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use rayon::prelude::*;

use super::optim::{block_sum_of_squares, BLOCK};
use crate::policy::act::layers::Part;
use crate::policy::kernels::cpu_f32::{is_contiguous_cpu_f32, share_out, with_tensor};
use crate::policy::PolicyError;

/// The most micro-batches a step is split into. Each holds a gradient of every parameter
/// (208 MB at dim 512), so on a machine with many threads the pools get several threads each
/// instead of more micro-batches.
const MAX_MICRO_BATCHES: usize = 8;

/// The micro-batches of a batch of `batch` samples over `pools` pools: contiguous runs of
/// samples, sizes differing by at most one; one run when there are fewer than two pools.
pub(super) fn micro_batches(batch: usize, pools: usize) -> Vec<Part> {
    let m = pools.min(batch).max(1);
    let mut first = 0;
    (0..m)
        .map(|i| {
            let count = batch / m + usize::from(i < batch % m);
            let part = Part {
                first,
                count,
                batch,
            };
            first += count;
            part
        })
        .collect()
}

/// One pool per micro-batch for `threads` threads and batches of `batch`: min(threads,
/// batch, [`MAX_MICRO_BATCHES`]) pools sharing the threads out (none below two).
pub(super) fn micro_pools(
    threads: usize,
    batch: usize,
) -> Result<Vec<rayon::ThreadPool>, PolicyError> {
    let m = threads.min(batch).min(MAX_MICRO_BATCHES);
    if m < 2 {
        return Ok(Vec::new());
    }
    (0..m)
        .map(|i| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads / m + usize::from(i < threads % m))
                .thread_name(move |t| format!("pact-train-{i}.{t}"))
                .build()
                .map_err(|e| PolicyError::Tensor(format!("training thread pool: {e}")))
        })
        .collect()
}

/// The micro-batches' gradients summed, with the Σ g² of each sum that was made here.
pub(super) struct SummedGradients {
    pub grads: GradStore,
    /// Per variable, in the order of the `vars` summed: Σ g² of its summed gradient, computed
    /// as the optimizer's clipping norm computes it (the same bits), so that the norm does
    /// not read the gradient again; `None` where no sum was made.
    pub squares: Vec<Option<f64>>,
}

/// The gradients of the micro-batches' losses summed for each of `vars`, in micro-batch
/// order (the first store, with the sums in place of its gradients).
pub(super) fn sum_gradients(
    mut stores: Vec<GradStore>,
    vars: &[(String, Var)],
) -> Result<SummedGradients, PolicyError> {
    if stores.is_empty() {
        return Err(PolicyError::Tensor("no micro-batch gradients".into()));
    }
    let mut sum = stores.remove(0);
    let mut squares = vec![None; vars.len()];
    for ((_, var), square) in vars.iter().zip(&mut squares) {
        for other in stores.iter().filter_map(|s| s.get(var)) {
            let (total, sq) = match sum.remove(var) {
                Some(g) => add(&g, other)?,
                None => (other.clone(), None),
            };
            *square = sq;
            sum.insert(var, total);
        }
    }
    Ok(SummedGradients {
        grads: sum,
        squares,
    })
}

/// `a + b` and, for contiguous f32 CPU tensors, its Σ x²: in [`BLOCK`]-element blocks shared
/// out over the threads, each block's Σ x² taken while it is in cache, added in block order
/// (each element and the total the same whatever the thread count). Otherwise candle's add
/// and no Σ x².
fn add(a: &Tensor, b: &Tensor) -> Result<(Tensor, Option<f64>), PolicyError> {
    let fast = a.dims() == b.dims() && [a, b].iter().all(|t| is_contiguous_cpu_f32(t));
    if !fast {
        return Ok(((a + b).map_err(PolicyError::from)?, None));
    }
    let (out, square) = with_tensor(a, "gradient sum", |xs| {
        with_tensor(b, "gradient sum", |ys| {
            let n = xs.len();
            let mut out: Vec<f32> = Vec::with_capacity(n);
            let spare = &mut out.spare_capacity_mut()[..n];
            let partials: Vec<f64> = if share_out(n) {
                spare
                    .par_chunks_mut(BLOCK)
                    .zip(xs.par_chunks(BLOCK))
                    .zip(ys.par_chunks(BLOCK))
                    .map(|((o, x), y)| add_block(o, x, y))
                    .collect()
            } else {
                spare
                    .chunks_mut(BLOCK)
                    .zip(xs.chunks(BLOCK))
                    .zip(ys.chunks(BLOCK))
                    .map(|((o, x), y)| add_block(o, x, y))
                    .collect()
            };
            // SAFETY: the blocks cover the first `n` elements, and each was written.
            unsafe { out.set_len(n) };
            Ok((out, partials.iter().sum::<f64>()))
        })
    })
    .map_err(PolicyError::from)?;
    let t = Tensor::from_vec(out, a.shape(), a.device()).map_err(PolicyError::from)?;
    Ok((t, Some(square)))
}

/// `o = x + y` over one block; returns the block's Σ o² ([`block_sum_of_squares`]).
fn add_block(o: &mut [MaybeUninit<f32>], x: &[f32], y: &[f32]) -> f64 {
    assert!(
        o.len() == x.len() && x.len() == y.len(),
        "gradient sum blocks"
    );
    o.iter_mut().zip(x.iter().zip(y)).for_each(|(o, (x, y))| {
        o.write(x + y);
    });
    // SAFETY: every element of `o` was written just above; `MaybeUninit<f32>` has `f32`'s
    // layout.
    let done = unsafe { &*(o as *const [MaybeUninit<f32>] as *const [f32]) };
    block_sum_of_squares(done)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn micro_batches_cover_the_batch_in_runs_differing_by_at_most_one() {
        for (batch, pools) in [(8, 2), (5, 3), (3, 8), (7, 1), (1, 2)] {
            let parts = micro_batches(batch, pools);
            assert_eq!(parts.len(), pools.min(batch));
            let mut next = 0;
            for p in &parts {
                assert_eq!((p.first, p.batch), (next, batch), "{batch} over {pools}");
                next += p.count;
            }
            assert_eq!(next, batch);
            let sizes: Vec<usize> = parts.iter().map(|p| p.count).collect();
            let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
            assert!(hi - lo <= 1, "{sizes:?}");
        }
        assert!(micro_pools(1, 8).unwrap().is_empty());
        assert!(micro_pools(4, 1).unwrap().is_empty());
        let threads = |pools: Vec<rayon::ThreadPool>| -> Vec<usize> {
            pools.iter().map(|p| p.current_num_threads()).collect()
        };
        assert_eq!(threads(micro_pools(5, 2).unwrap()), [3, 2]);
        assert_eq!(threads(micro_pools(3, 8).unwrap()), [1, 1, 1]);
        assert_eq!(
            threads(micro_pools(20, 16).unwrap()),
            [3, 3, 3, 3, 2, 2, 2, 2]
        );
    }

    #[test]
    fn gradients_are_summed_per_variable_in_order() {
        let dev = Device::Cpu;
        // Large enough for the blocks to be shared out on a machine with several threads.
        let n = 3 * BLOCK + 5;
        let v = |x: f32| Var::from_tensor(&Tensor::full(x, n, &dev).unwrap()).unwrap();
        let (p, q) = (v(0.0), v(0.0));
        let vars = vec![("p".to_string(), p.clone()), ("q".to_string(), q.clone())];
        let ramp = |k: f32| {
            let xs: Vec<f32> = (0..n).map(|i| k * i as f32).collect();
            Tensor::from_vec(xs, n, &dev).unwrap()
        };
        let mut stores = Vec::new();
        for k in [1f32, 2.0, 4.0] {
            // `p`'s loss is Σ k·i·p_i; `q` only in the second micro-batch.
            let loss = (p.as_tensor() * ramp(k)).unwrap().sum_all().unwrap();
            let loss = if k == 2.0 {
                (loss + q.as_tensor().sum_all().unwrap()).unwrap()
            } else {
                loss
            };
            stores.push(loss.backward().unwrap());
        }
        let summed = sum_gradients(stores, &vars).unwrap();
        let sum = &summed.grads;
        let got = sum.get(&p).unwrap().to_vec1::<f32>().unwrap();
        assert!(got.iter().enumerate().all(|(i, &g)| g == 7.0 * i as f32));
        let got = sum.get(&q).unwrap().to_vec1::<f32>().unwrap();
        assert!(got.iter().all(|&g| g == 1.0));
        assert_eq!(
            summed.squares[1], None,
            "`q` had one gradient: no sum was made"
        );
    }

    /// The Σ g² made with a sum has the bits of the optimizer's own ([`sum_of_squares`]) on
    /// the summed gradient, on values whose squares do not add up exactly in any order.
    #[test]
    fn the_sums_squares_are_the_optimizers() {
        let dev = Device::Cpu;
        let n = 5 * BLOCK + 123;
        let p = Var::from_tensor(&Tensor::zeros(n, DType::F32, &dev).unwrap()).unwrap();
        let vars = vec![("p".to_string(), p.clone())];
        let wave = |f: f64| {
            let xs: Vec<f32> = (0..n)
                .map(|i| ((i as f64 * f).sin() * 0.3) as f32)
                .collect();
            Tensor::from_vec(xs, n, &dev).unwrap()
        };
        let (wa, wb) = (wave(0.37), wave(1.13));
        let grad_of = |w: &Tensor| {
            let loss = (p.as_tensor() * w).unwrap().sum_all().unwrap();
            loss.backward().unwrap()
        };
        let summed = sum_gradients(vec![grad_of(&wa), grad_of(&wb)], &vars).unwrap();
        let g = summed.grads.get(&p).unwrap();
        let expect = (&wa + &wb).unwrap();
        assert_eq!(
            g.to_vec1::<f32>().unwrap(),
            expect.to_vec1::<f32>().unwrap()
        );
        let own = super::super::optim::sum_of_squares(g).unwrap();
        assert_eq!(summed.squares, vec![Some(own)]);
    }
}
