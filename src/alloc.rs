//! The memory allocator every pact executable runs with: mimalloc, set as the global
//! allocator by each executable (`pact` and the policy benchmarks, so that benchmarks measure
//! what the product runs), with its purge delay lengthened by [`tune`].

/// `mi_option_purge_delay` in mimalloc.h (v2 and v3); libmimalloc-sys names only the older
/// options.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// How long mimalloc keeps freed memory before returning it to the OS. Its default (1 s) is
/// shorter than a training step of the wide models (~1.2 s at dim 512), so the step's buffers
/// were returned and faulted in again, zero-filled by the kernel, every step: 6.7 GiB purged
/// in 12 steps, ~25 % of the step's time in the kernel's page clearing (perf).
const PURGE_DELAY_MS: std::ffi::c_long = 10_000;

/// Apply pact's allocator settings; call first thing in `main`. Harmless when mimalloc is not
/// the global allocator (it then only configures mimalloc's own unused heap).
pub fn tune() {
    // SAFETY: sets one integer option; mimalloc reads it at its next purge.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS) };
}
