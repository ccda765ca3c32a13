//! The dense matrix products of the CPU kernels, all through the `gemm` crate: accumulating
//! products of strided views (the training convolutions, linear layers and attention) and the
//! parallelism they may use.

use std::mem::MaybeUninit;

/// gemm's parallelism for the threads this code may use ([`super::cpu_f32::threads`]).
pub(super) fn parallelism() -> gemm::Parallelism {
    match super::cpu_f32::threads() {
        n if n > 1 => gemm::Parallelism::Rayon(n),
        _ => gemm::Parallelism::None,
    }
}

/// `dst (m, n; row stride dst_rs) += lhs (m, k; row-major) · rhs (k, n; row stride rhs_rs)`.
///
/// # Safety
/// The slices must hold the matrices they describe: `dst` at least `(m - 1)·dst_rs + n`
/// elements, `lhs` `m·k`, `rhs` `(k - 1)·rhs_rs + n`.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm_acc(
    dst: &mut [f32],
    dst_rs: usize,
    lhs: &[f32],
    rhs: &[f32],
    m: usize,
    n: usize,
    k: usize,
    rhs_rs: usize,
    par: gemm::Parallelism,
) {
    debug_assert!(m == 0 || dst.len() >= (m - 1) * dst_rs + n);
    debug_assert!(lhs.len() >= m * k);
    debug_assert!(k == 0 || rhs.len() >= (k - 1) * rhs_rs + n);
    gemm::gemm(
        m,
        n,
        k,
        dst.as_mut_ptr(),
        1,
        dst_rs as isize,
        true,
        lhs.as_ptr(),
        1,
        k as isize,
        rhs.as_ptr(),
        1,
        rhs_rs as isize,
        1.0,
        1.0,
        false,
        false,
        false,
        par,
    );
}

/// `dst (m, n; row stride dst_rs, unit column stride) = [dst +] lhs · rhs`, `lhs` (m, k) and
/// `rhs` (k, n) given as (slice, row stride, column stride); `accumulate` adds to `dst`.
/// Panics, before gemm reads anything, when a slice is shorter than the matrix its strides
/// describe.
pub(super) fn gemm_strided(
    dims: (usize, usize, usize),
    (dst, dst_rs): (&mut [f32], usize),
    lhs: (&[f32], usize, usize),
    rhs: (&[f32], usize, usize),
    accumulate: bool,
    par: gemm::Parallelism,
) {
    let (m, n, k) = dims;
    check_gemm(dims, (dst.len(), dst_rs), lhs, rhs);
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                dst[i * dst_rs..][..n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: `check_gemm`: every matrix lies inside its slice, and dst (unit column stride,
    // row stride ≥ n) does not alias the inputs (a &mut borrow); dst is initialised.
    unsafe { gemm_unchecked(dims, (dst.as_mut_ptr(), dst_rs), lhs, rhs, accumulate, par) }
}

/// [`gemm_strided`] without accumulating, into memory not yet written: gemm stores every
/// element of the (m, n) block and reads none of `dst`, so the block is initialised after.
pub(super) fn gemm_strided_into_uninit(
    dims: (usize, usize, usize),
    (dst, dst_rs): (&mut [MaybeUninit<f32>], usize),
    lhs: (&[f32], usize, usize),
    rhs: (&[f32], usize, usize),
    par: gemm::Parallelism,
) {
    let (m, n, k) = dims;
    check_gemm(dims, (dst.len(), dst_rs), lhs, rhs);
    if k == 0 {
        for i in 0..m {
            dst[i * dst_rs..][..n].fill(MaybeUninit::new(0.0));
        }
        return;
    }
    // SAFETY: as in `gemm_strided`; with `accumulate` false gemm never reads dst, so its
    // being uninitialised is never observed (`MaybeUninit<f32>` has `f32`'s layout).
    unsafe {
        gemm_unchecked(
            dims,
            (dst.as_mut_ptr().cast::<f32>(), dst_rs),
            lhs,
            rhs,
            false,
            par,
        )
    }
}

/// Panics unless each matrix of a [`gemm_strided`] call lies inside its slice (dst given by
/// its length and row stride).
fn check_gemm(
    (m, n, k): (usize, usize, usize),
    (dst_len, dst_rs): (usize, usize),
    (lhs, lhs_rs, lhs_cs): (&[f32], usize, usize),
    (rhs, rhs_rs, rhs_cs): (&[f32], usize, usize),
) {
    let need = |rows: usize, cols: usize, rs: usize, cs: usize| {
        if rows == 0 || cols == 0 {
            0
        } else {
            (rows - 1) * rs + (cols - 1) * cs + 1
        }
    };
    assert!(dst_len >= need(m, n, dst_rs, 1), "gemm: dst too short");
    assert!(
        lhs.len() >= need(m, k, lhs_rs, lhs_cs),
        "gemm: lhs too short"
    );
    assert!(
        rhs.len() >= need(k, n, rhs_rs, rhs_cs),
        "gemm: rhs too short"
    );
}

/// gemm's call for [`gemm_strided`].
///
/// # Safety
/// [`check_gemm`] passed for these arguments, `dst` points at that many elements that
/// nothing else borrows, and with `accumulate` they are initialised.
unsafe fn gemm_unchecked(
    (m, n, k): (usize, usize, usize),
    (dst, dst_rs): (*mut f32, usize),
    (lhs, lhs_rs, lhs_cs): (&[f32], usize, usize),
    (rhs, rhs_rs, rhs_cs): (&[f32], usize, usize),
    accumulate: bool,
    par: gemm::Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the caller's promise.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        )
    };
}
