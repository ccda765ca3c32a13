//! Raw access to the f32 elements of contiguous CPU tensors, for the hand-written kernels of
//! the custom ops ([`super::fused`], [`super::conv`], [`super::pool`]). Anything else (another
//! dtype, another device, a strided layout) is an error naming the op, never a silent copy.

use candle_core::{CpuStorage, Error, Layout, Result, Storage, Tensor};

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
