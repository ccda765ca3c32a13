//! Raw access to the f32 elements of contiguous CPU tensors, for the hand-written kernels of
//! the custom ops ([`super::fused`], [`super::conv`], [`super::pool`]) and, mutably, for the
//! optimizer's in-place update. Anything else (another dtype, another device, a strided
//! layout) is an error naming the op, never a silent copy.

use candle_core::{CpuStorage, Error, Layout, Result, Storage, Tensor};

/// Elements below which an elementwise or row-wise kernel runs on one thread: sharing out
/// less work costs more than it saves.
const SHARE_FROM: usize = 1 << 16;

/// True when a kernel over `n` elements should share its rows or blocks out over the threads
/// (more than one thread configured, and enough work). Every kernel that does computes each
/// output element exactly as on one thread, so the bits do not depend on the thread count.
pub(crate) fn share_out(n: usize) -> bool {
    n >= SHARE_FROM && threads() > 1
}

/// The threads the kernels may use: those of the rayon pool this code runs in, the global
/// pool (`RAYON_NUM_THREADS`) or a training micro-batch's own pool
/// ([`crate::policy::train`]).
pub(crate) fn threads() -> usize {
    rayon::current_num_threads()
}

/// Whether `t` is a contiguous f32 CPU tensor, which [`with_tensor`] and [`with_tensor_mut`]
/// read in place (the optimizer's and the gradient sum's in-place passes; anything else takes
/// tensor ops).
pub(crate) fn is_contiguous_cpu_f32(t: &Tensor) -> bool {
    t.device().is_cpu() && t.dtype() == candle_core::DType::F32 && t.is_contiguous()
}

/// The contiguous f32 slice of a CPU storage as a custom op receives it.
pub(crate) fn storage_slice<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    op: &str,
) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        return Err(Error::Msg(format!("{op}: expected f32 input")));
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(Error::Msg(format!("{op}: non-contiguous input"))),
    }
}

/// Runs `f` on the f32 elements of a contiguous CPU tensor.
pub(crate) fn with_tensor<T>(
    t: &Tensor,
    op: &str,
    f: impl FnOnce(&[f32]) -> Result<T>,
) -> Result<T> {
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        return Err(Error::Msg(format!("{op}: expected a tensor on the CPU")));
    };
    f(storage_slice(cpu, layout, op)?)
}

/// Runs `f` on the f32 elements of a contiguous CPU tensor, mutably, in its own storage (no
/// copy; every tensor sharing that storage sees the change). Used by the optimizer to update
/// parameters and moments in place.
pub(crate) fn with_tensor_mut(
    t: &Tensor,
    op: &'static str,
    f: impl FnOnce(&mut [f32]) -> Result<()>,
) -> Result<()> {
    /// The closure, run once from candle's in-place hook, which hands out the storage mutably.
    struct Mutate<F> {
        op: &'static str,
        f: std::cell::RefCell<Option<F>>,
    }
    impl<F: FnOnce(&mut [f32]) -> Result<()>> candle_core::InplaceOp1 for Mutate<F> {
        fn name(&self) -> &'static str {
            self.op
        }
        fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
            let CpuStorage::F32(data) = storage else {
                return Err(Error::Msg(format!("{}: expected f32 input", self.op)));
            };
            let Some((a, b)) = layout.contiguous_offsets() else {
                return Err(Error::Msg(format!("{}: non-contiguous input", self.op)));
            };
            let f = self.f.borrow_mut().take();
            match f {
                Some(f) => f(&mut data[a..b]),
                None => Err(Error::Msg(format!("{}: ran twice", self.op))),
            }
        }
    }
    if !t.device().is_cpu() {
        return Err(Error::Msg(format!("{op}: expected a tensor on the CPU")));
    }
    t.inplace_op1(&Mutate {
        op,
        f: std::cell::RefCell::new(Some(f)),
    })
}
