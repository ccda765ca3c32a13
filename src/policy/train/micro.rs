//! Micro-batches: how a step's batch is split over the threads, the one-thread pools they run
//! on, and the sum of their gradients. The trainer ([`super::trainer`]) runs them.

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};
use rayon::prelude::*;

use crate::policy::act::cpu_f32::{share_out, with_tensor};
use crate::policy::act::layers::Part;
use crate::policy::PolicyError;

/// Elements per block of a gradient sum shared out over the threads.
const BLOCK: usize = 1 << 15;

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

/// The gradients of the micro-batches' losses summed for each of `vars`, in micro-batch
/// order (the first store, with the sums in place of its gradients).
pub(super) fn sum_gradients(
    mut stores: Vec<GradStore>,
    vars: &[(String, Var)],
) -> Result<GradStore, PolicyError> {
    if stores.is_empty() {
        return Err(PolicyError::Tensor("no micro-batch gradients".into()));
    }
    let mut sum = stores.remove(0);
    for (_, var) in vars {
        for other in stores.iter().filter_map(|s| s.get(var)) {
            let total = match sum.remove(var) {
                Some(g) => add(&g, other)?,
                None => other.clone(),
            };
            sum.insert(var, total);
        }
    }
    Ok(sum)
}

/// `a + b`: for contiguous f32 CPU tensors in blocks shared out over the threads (each
/// element the same sum whatever the thread count), otherwise candle's add.
fn add(a: &Tensor, b: &Tensor) -> Result<Tensor, PolicyError> {
    let fast = a.dims() == b.dims()
        && [a, b]
            .iter()
            .all(|t| t.device().is_cpu() && t.dtype() == DType::F32 && t.is_contiguous());
    if !fast {
        return (a + b).map_err(PolicyError::from);
    }
    let out = with_tensor(a, "gradient sum", |xs| {
        with_tensor(b, "gradient sum", |ys| {
            let mut out = vec![0f32; xs.len()];
            let block = |((o, x), y): ((&mut [f32], &[f32]), &[f32])| {
                o.iter_mut()
                    .zip(x.iter().zip(y))
                    .for_each(|(o, (x, y))| *o = x + y)
            };
            if share_out(out.len()) {
                out.par_chunks_mut(BLOCK)
                    .zip(xs.par_chunks(BLOCK))
                    .zip(ys.par_chunks(BLOCK))
                    .for_each(block);
            } else {
                out.chunks_mut(BLOCK)
                    .zip(xs.chunks(BLOCK))
                    .zip(ys.chunks(BLOCK))
                    .for_each(block);
            }
            Ok(out)
        })
    })
    .map_err(PolicyError::from)?;
    Tensor::from_vec(out, a.shape(), a.device()).map_err(PolicyError::from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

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
        let sum = sum_gradients(stores, &vars).unwrap();
        let got = sum.get(&p).unwrap().to_vec1::<f32>().unwrap();
        assert!(got.iter().enumerate().all(|(i, &g)| g == 7.0 * i as f32));
        let got = sum.get(&q).unwrap().to_vec1::<f32>().unwrap();
        assert!(got.iter().all(|&g| g == 1.0));
    }
}
