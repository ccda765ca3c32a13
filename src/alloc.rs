//! The memory allocator every pact executable runs with: mimalloc, set as the global
//! allocator by each executable (`pact` and the policy benchmarks, so that benchmarks measure
//! what the product runs), with purging turned off by [`tune`].

/// `mi_option_purge_delay` in mimalloc.h (v2 and v3); libmimalloc-sys names only the older
/// options.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// mimalloc never returns freed memory to the OS (`-1`): it keeps it for reuse. Every pact
/// workload (a training step, a control tick, a benchmark iteration) frees and allocates the
/// same buffers again and again, so memory handed back is faulted in again, zero-filled by the
/// kernel, at the next use.
///
/// A delay does not avoid that. mimalloc v3 sets an arena's purge deadline when the first
/// freed block is scheduled and does not move it when more are freed (`arena.c`,
/// `mi_arena_schedule_purge`). Under steady churn it purges everything free at that moment
/// once per delay, however long the delay. With the 10 s delay used before, the dim-512
/// training step (~3 s) took ~2,700 page faults per step and spent ~10 % of its time in the
/// kernel's page clearing. Without purging, a 24-second run takes 1,380 faults (startup only)
/// instead of 11,900–14,200, with the same peak resident size (1.70 against 1.69–1.72 GB).
const PURGE_DELAY_MS: std::ffi::c_long = -1;

/// Apply pact's allocator settings; call first thing in `main`. Harmless when mimalloc is not
/// the global allocator (it then only configures mimalloc's own unused heap).
pub fn tune() {
    // SAFETY: sets one integer option; mimalloc reads it whenever it would schedule a purge.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS) };
}
