//! The thread settings every pact executable runs with (`pact` and the policy benchmarks):
//! the matrix kernels and the training micro-batches run on rayon's threads
//! (`RAYON_NUM_THREADS`), and candle's own pool for large elementwise ops is turned off by
//! [`tune`].

/// candle's variable for the size of its elementwise pool (its workers plus the caller).
const CANDLE_NUM_THREADS: &str = "CANDLE_NUM_THREADS";

/// Turns candle's elementwise pool off (`CANDLE_NUM_THREADS=1`) unless the user set it:
/// candle's large elementwise ops (a backward pass's gradient sums, for instance) then run
/// on the thread that calls them.
///
/// With two or more threads a training step runs one micro-batch per thread
/// ([`crate::policy::train`]), so every core already has work. candle's pool worker then only
/// competes for a core: it spins for up to 25,000 pauses after each op, and the micro-batches
/// queue for the pool's lock. On the 2-core Zen 3 VM, dim-32 and dim-512 training steps with
/// two threads took 0.85–0.92× the time with the pool off (docs/performance-policy.md).
/// pact's own kernels share their work out over rayon's threads instead.
///
/// `pact` has set this since its first version; the policy benchmarks call this too, so that
/// they measure what `pact` runs.
///
/// Call first thing in `main`, before any thread is started: candle reads the variable when
/// its first large elementwise op creates the pool.
pub fn tune() {
    if std::env::var_os(CANDLE_NUM_THREADS).is_none() {
        std::env::set_var(CANDLE_NUM_THREADS, "1");
    }
}
