//! Trainable convolution blocks of the image backbones as single graph nodes with
//! hand-written backward passes, for training on the CPU:
//!
//! - [`conv_affine_act`]: `y = act(scale · conv2d(x, w) + shift)` per output channel, `act`
//!   ReLU or identity. `scale` is a constant (ResNet18's frozen batch norm; none for the small
//!   backbone), `shift` the norm's shift or the trainable bias. Forward: im2col of the whole
//!   batch, one gemm, the affine map and ReLU in the pass that writes (B, O, Ho, Wo).
//!   Backward: the ReLU mask from the saved output, `dshift = Σ g`, `dw = scale · g · colsᵀ`
//!   (one gemm over the whole batch, on the columns kept from the forward pass) and
//!   `dx = col2im(wᵀ · scale · g)` (gemm and col2im block of images by block of images), each
//!   only for the inputs that need a gradient (the image itself does not). 3×3 / stride 1 /
//!   padding 1 kernels on batches with enough 2×2 output tiles run all three products as
//!   Winograd F(2×2, 3×3) instead ([`super::winograd_train`]: 2.25× fewer multiplications, no
//!   column matrix).
//! - [`add_relu`]: `relu(a + b)`, the end of a residual block; backward masks by `y > 0`.
//!
//! candle's composed versions cost five to eight graph nodes per convolution, and candle's
//! backward writes every node's gradient into a fresh zero tensor and adds it (two full memory
//! passes per node and input) and builds ReLU masks from comparison tensors; these are one node
//! each. Under [`grads_aside::backward_with_grads_aside`] their trainable weights' and biases'
//! gradients stay out of that accumulation. Where the gradient of ReLU at exactly 0 matters,
//! they follow PyTorch (`y > 0`), not candle (`x ≥ 0`). On other devices or dtypes they fall
//! back to the composed ops.

use std::mem::MaybeUninit;
use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Error, Layout, Result, Shape, Tensor};

use super::buffers::Buffer;
use super::conv::{
    check_shapes, col2im_add, conv2d_im2col, im2col_rows, parallelism, ConvGeometry,
};
use super::cpu_f32::{storage_slice, with_tensor};
use super::grads_aside;
use super::winograd::Winograd;
use super::winograd_train;

/// Column-gradient budget of one block of images in the backward pass, in f32 elements
/// (4 MiB: the block's columns are scattered back while they are still in cache).
const DCOLS_BLOCK_ELEMS: usize = 1 << 20;

/// `act(scale · conv2d(x, w) + shift)`, per output channel, as one graph node.
///
/// x: (B, C, H, W), w: (O, C, k, k), `scale`: (O) or none (= 1), a constant whose gradient is
/// never computed, `shift`: (O) (a bias: its gradient is returned when it is trainable).
/// → (B, O, Ho, Wo).
pub fn conv_affine_act(
    x: &Tensor,
    w: &Tensor,
    scale: Option<&Tensor>,
    shift: &Tensor,
    geometry: ConvGeometry,
    relu: bool,
) -> Result<Tensor> {
    conv_affine_act_via(x, w, (scale, shift), geometry, relu, true)
}

/// [`conv_affine_act`], with the Winograd path allowed or not.
fn conv_affine_act_via(
    x: &Tensor,
    w: &Tensor,
    (scale, shift): (Option<&Tensor>, &Tensor),
    geometry: ConvGeometry,
    relu: bool,
    winograd: bool,
) -> Result<Tensor> {
    let (o, ..) = check_shapes(x, w, geometry)?;
    for (t, name) in [(Some(shift), "shift"), (scale, "scale")] {
        if let Some(t) = t {
            if t.elem_count() != o {
                return Err(Error::Msg(format!(
                    "convolution {name} {:?} does not fit {o} output channels",
                    t.dims()
                )));
            }
        }
    }
    let fast = [Some(x), Some(w), Some(shift), scale]
        .into_iter()
        .flatten()
        .all(|t| t.device().is_cpu() && t.dtype() == DType::F32);
    if !fast {
        let w = match scale {
            Some(s) => w.broadcast_mul(&s.detach().reshape((o, 1, 1, 1))?)?,
            None => w.clone(),
        };
        let y = conv2d_im2col(x, &w, geometry)?.broadcast_add(&shift.reshape((1, o, 1, 1))?)?;
        return if relu { y.relu() } else { Ok(y) };
    }
    let scale = match scale {
        Some(s) => Some(s.detach().flatten_all()?.to_vec1::<f32>()?),
        None => None,
    };
    let op = ConvAffineAct {
        geometry,
        scale,
        relu,
        winograd,
        keep_cols: w.track_op(),
        cols: Mutex::new(None),
        keep_kernel: x.track_op(),
        kernel: Mutex::new(None),
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &shift.contiguous()?, op)
}

/// `relu(a + b)` as one graph node (`a`, `b` of one shape).
pub fn add_relu(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    if a.dims() != b.dims() {
        return Err(Error::Msg(format!(
            "residual add of {:?} and {:?}",
            a.dims(),
            b.dims()
        )));
    }
    let fast = [a, b]
        .iter()
        .all(|t| t.device().is_cpu() && t.dtype() == DType::F32);
    if !fast {
        return (a + b)?.relu();
    }
    a.contiguous()?.apply_op2(&b.contiguous()?, AddRelu)
}

struct ConvAffineAct {
    geometry: ConvGeometry,
    scale: Option<Vec<f32>>,
    relu: bool,
    /// Run 3×3 / stride 1 / padding 1 kernels as Winograd F(2×2, 3×3) when the batch has
    /// enough tiles ([`super::winograd_train`]); off only to test it against im2col.
    winograd: bool,
    /// Keep what the weight gradient needs from the forward pass (only when the weight is
    /// trainable: saliency differentiates with respect to the image alone): the im2col
    /// columns, or on the Winograd path the transformed input.
    keep_cols: bool,
    cols: Mutex<Option<Buffer>>,
    /// On the Winograd path, keep the forward pass's transformed kernel for the input
    /// gradient (only when the input needs one).
    keep_kernel: bool,
    kernel: Mutex<Option<Winograd>>,
}

/// Sizes of one convolution call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    ho: usize,
    wo: usize,
}

impl Dims {
    fn of(x: &[usize], w: &[usize], g: ConvGeometry) -> Result<Dims> {
        let (&[n, c, h, wd], &[o, ..]) = (x, w) else {
            return Err(Error::Msg(format!(
                "convolution of {x:?} with a weight {w:?}"
            )));
        };
        Ok(Dims {
            n,
            c,
            h,
            w: wd,
            o,
            ho: g.out_size(h)?,
            wo: g.out_size(wd)?,
        })
    }

    fn npix(&self) -> usize {
        self.ho * self.wo
    }

    fn kdim(&self, g: ConvGeometry) -> usize {
        self.c * g.kernel * g.kernel
    }

    fn winograd(&self) -> winograd_train::Sizes {
        winograd_train::Sizes {
            n: self.n,
            c: self.c,
            h: self.h,
            w: self.w,
            o: self.o,
        }
    }
}

/// im2col of the whole batch: (C·k·k, B·Ho·Wo), image b in columns b·Ho·Wo….
fn batch_cols(x: &[f32], d: Dims, g: ConvGeometry) -> Buffer {
    let (npix, ld) = (d.npix(), d.n * d.npix());
    let mut cols = Buffer::zeroed(d.kdim(g) * ld);
    for (b, img) in x.chunks_exact(d.c * d.h * d.w).enumerate() {
        im2col_rows(
            img,
            d.c,
            d.h,
            d.w,
            g,
            d.wo,
            0,
            d.ho,
            &mut cols[b * npix..],
            ld,
        );
    }
    cols
}

impl ConvAffineAct {
    fn uses_winograd(&self, d: Dims) -> bool {
        self.winograd
            && self.geometry == ConvGeometry::new(3, 1, 1)
            && Winograd::pays(d.n, d.h, d.w)
    }

    fn scale_of(&self, oc: usize) -> f32 {
        self.scale.as_ref().map_or(1.0, |s| s[oc])
    }

    /// `z ↦ act(scale · z + shift)` for the raw convolution `z` of output channel `oc`.
    fn affine(&self, oc: usize, shift: &[f32]) -> impl Fn(f32) -> f32 {
        let (sc, sh, relu) = (self.scale_of(oc), shift[oc], self.relu);
        move |z| {
            let y = sc * z + sh;
            if relu {
                y.max(0.0)
            } else {
                y
            }
        }
    }

    /// The output (B, O, Ho, Wo) and what the weight gradient needs from the forward pass.
    fn convolve(&self, x: &[f32], w: &[f32], shift: &[f32], d: Dims) -> (Vec<f32>, Buffer) {
        let g = self.geometry;
        let (kdim, npix, ld) = (d.kdim(g), d.npix(), d.n * d.npix());
        let mut out = vec![0f32; d.n * d.o * npix];
        if self.uses_winograd(d) {
            let kernel = Winograd::new(w, d.o, d.c);
            let v = winograd_train::forward(x, &kernel, d.winograd(), &mut out);
            for plane in out.chunks_exact_mut(d.o * npix) {
                for (oc, row) in plane.chunks_exact_mut(npix).enumerate() {
                    let act = self.affine(oc, shift);
                    row.iter_mut().for_each(|y| *y = act(*y));
                }
            }
            if self.keep_kernel {
                if let Ok(mut slot) = self.kernel.lock() {
                    *slot = Some(kernel);
                }
            }
            return (out, v);
        }
        let cols = batch_cols(x, d, g);
        // The product overwrites every element.
        let mut prod = Buffer::for_overwrite(d.o * ld);
        // prod (o, ld) = w (o, kdim) · cols (kdim, ld), all row-major.
        gemm_strided(
            (d.o, ld, kdim),
            (&mut prod, ld),
            (w, kdim, 1),
            (&cols, ld, 1),
            false,
            parallelism(),
        );
        // (O, B·P) → (B, O, P) with the affine map and ReLU.
        for (b, dst) in out.chunks_exact_mut(d.o * npix).enumerate() {
            for (oc, drow) in dst.chunks_exact_mut(npix).enumerate() {
                let (src, act) = (&prod[oc * ld + b * npix..][..npix], self.affine(oc, shift));
                for (y, &z) in drow.iter_mut().zip(src) {
                    *y = act(z);
                }
            }
        }
        (out, cols)
    }

    /// What the forward pass kept (`kept`), or else `rebuild` of the contiguous `t`.
    fn kept_or_rebuilt<T>(
        &self,
        kept: Option<T>,
        t: &Tensor,
        rebuild: impl FnOnce(&[f32]) -> T,
    ) -> Result<T> {
        match kept {
            Some(k) => Ok(k),
            None => with_tensor(&t.contiguous()?, self.name(), |ts| Ok(rebuild(ts))),
        }
    }
}

impl CustomOp3 for ConvAffineAct {
    fn name(&self) -> &'static str {
        "pact-conv-affine-act"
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
        let g = self.geometry;
        let d = Dims::of(l1.shape().dims(), l2.shape().dims(), g)?;
        let x = storage_slice(s1, l1, self.name())?;
        let w = storage_slice(s2, l2, self.name())?;
        let shift = storage_slice(s3, l3, self.name())?;
        let (out, kept) = self.convolve(x, w, shift, d);
        if self.keep_cols {
            if let Ok(mut slot) = self.cols.lock() {
                *slot = Some(kept);
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((d.n, d.o, d.ho, d.wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        shift: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (need_x, need_w, need_s) = (x.track_op(), w.track_op(), shift.track_op());
        if !(need_x || need_w || need_s) {
            return Ok((None, None, None));
        }
        let g = self.geometry;
        let d = Dims::of(x.dims(), w.dims(), g)?;
        let winograd = self.uses_winograd(d);
        let (npix, ld) = (d.npix(), d.n * d.npix());
        let (y, grad) = (y.contiguous()?, grad.contiguous()?);
        // The masked output gradient (for dshift) and, scaled, as (B, O, P) for the Winograd
        // path or (O, B·P) for the im2col products.
        let mut dshift = vec![0f32; d.o];
        // Every (image, channel) row is written below.
        let mut gz = Buffer::for_overwrite(d.o * ld);
        with_tensor(&grad, self.name(), |gs| {
            with_tensor(&y, self.name(), |ys| {
                for (b, (gb, yb)) in gs
                    .chunks_exact(d.o * npix)
                    .zip(ys.chunks_exact(d.o * npix))
                    .enumerate()
                {
                    for (oc, (grow, yrow)) in
                        gb.chunks_exact(npix).zip(yb.chunks_exact(npix)).enumerate()
                    {
                        let sc = self.scale_of(oc);
                        let at = if winograd {
                            (b * d.o + oc) * npix
                        } else {
                            oc * ld + b * npix
                        };
                        let mut sum = 0f32;
                        for ((z, &gv), &yv) in gz[at..][..npix].iter_mut().zip(grow).zip(yrow) {
                            let v = if self.relu && yv <= 0.0 { 0.0 } else { gv };
                            sum += v;
                            *z = sc * v;
                        }
                        dshift[oc] += sum;
                    }
                }
                Ok(())
            })
        })?;
        let kept = if need_w {
            self.cols.lock().ok().and_then(|mut c| c.take())
        } else {
            None
        };
        let (dw, dx) = if winograd {
            self.winograd_grads(x, w, &gz, kept, d, (need_x, need_w))?
        } else {
            self.im2col_grads(x, w, &gz, kept, d, (need_x, need_w))?
        };
        let dw = dw
            .and_then(|v| grads_aside::give(w, v))
            .map(|v| Tensor::from_vec(v, w.shape(), w.device()))
            .transpose()?;
        let dx = dx
            .map(|v| Tensor::from_vec(v, x.shape(), x.device()))
            .transpose()?;
        let ds = Some(dshift)
            .filter(|_| need_s)
            .and_then(|v| grads_aside::give(shift, v))
            .map(|v| Tensor::from_vec(v, shift.shape(), shift.device()))
            .transpose()?;
        Ok((dx, dw, ds))
    }
}

/// The weight and input gradients of one call, each computed only when asked for.
type Grads = (Option<Vec<f32>>, Option<Vec<f32>>);

impl ConvAffineAct {
    /// `gz`: the masked, scaled output gradient (B, O, Ho, Wo).
    fn winograd_grads(
        &self,
        x: &Tensor,
        w: &Tensor,
        gz: &[f32],
        kept: Option<Buffer>,
        d: Dims,
        (need_x, need_w): (bool, bool),
    ) -> Result<Grads> {
        let s = d.winograd();
        let dm = winograd_train::transform_grad(gz, s);
        let dw = if need_w {
            let v = self.kept_or_rebuilt(kept, x, |xs| winograd_train::transformed_input(xs, s))?;
            Some(winograd_train::grad_weight(&dm, &v, s))
        } else {
            None
        };
        let dx = if need_x {
            let kept = self.kernel.lock().ok().and_then(|mut k| k.take());
            let kernel = self.kept_or_rebuilt(kept, w, |ws| Winograd::new(ws, d.o, d.c))?;
            Some(winograd_train::grad_input(&dm, &kernel, s))
        } else {
            None
        };
        Ok((dw, dx))
    }

    /// `gz`: the masked, scaled output gradient as (O, B·Ho·Wo).
    fn im2col_grads(
        &self,
        x: &Tensor,
        w: &Tensor,
        gz: &[f32],
        kept: Option<Buffer>,
        d: Dims,
        (need_x, need_w): (bool, bool),
    ) -> Result<Grads> {
        let g = self.geometry;
        let (kdim, npix, ld) = (d.kdim(g), d.npix(), d.n * d.npix());
        let dw = if need_w {
            let cols = self.kept_or_rebuilt(kept, x, |xs| batch_cols(xs, d, g))?;
            let mut dw = vec![0f32; d.o * kdim];
            // dw (o, kdim) = gz (o, ld) · colsᵀ, colsᵀ (ld, kdim) being cols (kdim, ld) read
            // with unit row stride and column stride ld.
            gemm_strided(
                (d.o, kdim, ld),
                (&mut dw, kdim),
                (gz, ld, 1),
                (&cols, 1, ld),
                false,
                parallelism(),
            );
            Some(dw)
        } else {
            None
        };
        let dx = if need_x {
            let w = w.contiguous()?;
            let mut dx = vec![0f32; d.n * d.c * d.h * d.w];
            with_tensor(&w, self.name(), |ws| {
                let per_block = (DCOLS_BLOCK_ELEMS / (kdim * npix).max(1)).clamp(1, d.n);
                // Each block's product overwrites the part it then reads.
                let mut dcols = Buffer::for_overwrite(kdim * per_block * npix);
                for b0 in (0..d.n).step_by(per_block) {
                    let nb = per_block.min(d.n - b0);
                    let bld = nb * npix;
                    // dcols (kdim, bld) = wᵀ · gz[:, b0·P…], wᵀ (kdim, o) being w (o, kdim)
                    // read with unit row stride and column stride kdim.
                    gemm_strided(
                        (kdim, bld, d.o),
                        (&mut dcols[..kdim * bld], bld),
                        (ws, 1, kdim),
                        (&gz[b0 * npix..], ld, 1),
                        false,
                        parallelism(),
                    );
                    let img_len = d.c * d.h * d.w;
                    for j in 0..nb {
                        let img = &mut dx[(b0 + j) * img_len..][..img_len];
                        col2im_add(&dcols, bld, j * npix, d.c, d.h, d.w, g, (d.ho, d.wo), img);
                    }
                }
                Ok(())
            })?;
            Some(dx)
        } else {
            None
        };
        Ok((dw, dx))
    }
}

struct AddRelu;

impl CustomOp2 for AddRelu {
    fn name(&self) -> &'static str {
        "pact-add-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let a = storage_slice(s1, l1, self.name())?;
        let b = storage_slice(s2, l2, self.name())?;
        if a.len() != b.len() {
            return Err(Error::Msg(format!(
                "{}: {:?} and {:?}",
                self.name(),
                l1.shape(),
                l2.shape()
            )));
        }
        let y = a.iter().zip(b).map(|(u, v)| (u + v).max(0.0)).collect();
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (y, grad) = (y.contiguous()?, grad.contiguous()?);
        let masked = with_tensor(&grad, self.name(), |gs| {
            with_tensor(&y, self.name(), |ys| {
                Ok(gs
                    .iter()
                    .zip(ys)
                    .map(|(&g, &v)| if v > 0.0 { g } else { 0.0 })
                    .collect::<Vec<f32>>())
            })
        })?;
        let masked = Tensor::from_vec(masked, y.shape(), y.device())?;
        Ok((
            a.track_op().then(|| masked.clone()),
            b.track_op().then_some(masked),
        ))
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{
        assert_close_relative as assert_close, assert_gradients_match_finite_differences,
        max_abs_diff, seeded_var, sum_of_squares,
    };
    use candle_core::{Device, Var};

    /// Every convolution kind of ResNet18 and of the small backbone.
    const KINDS: [(usize, usize, usize); 4] = [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0)];

    fn var(shape: &[usize], std: f32) -> Var {
        Var::from_tensor(&Tensor::randn(0f32, std, shape, &Device::Cpu).unwrap()).unwrap()
    }

    fn weighted_sum(y: &Tensor, weights: &Tensor) -> Tensor {
        y.mul(weights).unwrap().sum_all().unwrap()
    }

    /// The same function from candle's composed ops (as the backbones computed it before).
    fn composed(
        x: &Tensor,
        w: &Tensor,
        scale: Option<&Tensor>,
        shift: &Tensor,
        g: ConvGeometry,
        relu: bool,
    ) -> Tensor {
        let o = w.dim(0).unwrap();
        let w = match scale {
            Some(s) => w.broadcast_mul(&s.reshape((o, 1, 1, 1)).unwrap()).unwrap(),
            None => w.clone(),
        };
        let y = conv2d_im2col(x, &w, g)
            .unwrap()
            .broadcast_add(&shift.reshape((1, o, 1, 1)).unwrap())
            .unwrap();
        if relu {
            y.relu().unwrap()
        } else {
            y
        }
    }

    /// Setting the weight gradients aside gives the same gradients as candle's own backward:
    /// for a weight that is a variable (set aside), one used by two convolutions (summed),
    /// and one computed from a variable (left to candle, which carries it on to the
    /// variable), on both the im2col and the Winograd paths.
    #[test]
    fn weight_gradients_set_aside_equal_candles() {
        let g3 = ConvGeometry::new(3, 1, 1);
        let x = var(&[4, 3, 8, 8], 1.0);
        let (w1, w2, shift) = (
            var(&[3, 3, 3, 3], 0.5),
            var(&[3, 3, 3, 3], 0.5),
            var(&[3], 0.5),
        );
        for geometry in [g3, ConvGeometry::new(3, 2, 1)] {
            let loss = || {
                let doubled = (w2.as_tensor() * 2.0).unwrap();
                let a = conv_affine_act(&x, w1.as_tensor(), None, &shift, geometry, true).unwrap();
                let b = conv_affine_act(&a, w1.as_tensor(), None, &shift, g3, true).unwrap();
                let c = conv_affine_act(&b, &doubled, None, &shift, g3, false).unwrap();
                let weights = Tensor::ones(c.dims(), DType::F32, &Device::Cpu).unwrap();
                weighted_sum(&c.sin().unwrap(), &weights)
            };
            let theirs = loss().backward().unwrap();
            let ours = grads_aside::backward_with_grads_aside(&loss()).unwrap();
            for (v, name) in [(&x, "x"), (&w1, "w1"), (&w2, "w2"), (&shift, "shift")] {
                let (a, e) = (ours.get(v.as_tensor()), theirs.get(v.as_tensor()));
                let (a, e) = (a.unwrap(), e.unwrap());
                assert_close(a, e, 1e-6, &format!("d{name} {geometry:?}"));
            }
            // Outside a collection nothing is set aside.
            assert!(!grads_aside::collecting());
        }
    }

    #[test]
    fn conv_affine_act_matches_the_composed_ops_forward_and_backward() {
        let dev = Device::Cpu;
        for (k, s, p) in KINDS {
            let g = ConvGeometry::new(k, s, p);
            for (b, h, w) in [(1, 8, 12), (2, 7, 9), (2, 12, 5), (1, 1, 1)] {
                for (relu, scaled) in [(true, true), (false, true), (true, false)] {
                    let label = format!("{k}/{s}/{p} {b}×{h}×{w} relu {relu} scale {scaled}");
                    let x = var(&[b, 5, h, w], 1.0);
                    let wt = var(&[6, 5, k, k], 0.5);
                    let shift = var(&[6], 0.5);
                    let scale = Tensor::rand(0.5f32, 1.5, 6, &dev).unwrap();
                    let scale = scaled.then_some(&scale);
                    let ours = conv_affine_act(&x, &wt, scale, &shift, g, relu).unwrap();
                    let theirs = composed(&x, &wt, scale, &shift, g, relu);
                    assert_close(&ours, &theirs, 1e-4, &label);
                    let direct = x.conv2d(&wt, p, s, 1, 1).unwrap();
                    assert_eq!(ours.dims(), direct.dims(), "{label}");
                    let loss_w = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
                    let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
                    let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
                    for (v, name) in [(&x, "x"), (&wt, "w"), (&shift, "shift")] {
                        let a = g1.get(v.as_tensor()).unwrap();
                        let e = g2.get(v.as_tensor()).unwrap();
                        assert_close(a, e, 1e-4, &format!("d{name} {label}"));
                    }
                }
            }
        }
    }

    #[test]
    fn conv_affine_act_gradients_match_finite_differences_on_odd_maps() {
        let dev = Device::Cpu;
        for (k, s, p) in KINDS {
            let g = ConvGeometry::new(k, s, p);
            let x = seeded_var(&[2, 2, 7, 5], 1.0, 1);
            let w = seeded_var(&[3, 2, k, k], 0.5, 2);
            let scale = Tensor::new(&[0.5f32, 1.0, 2.0], &dev).unwrap();
            let shift = Tensor::new(&[0.1f32, -0.2, 0.3], &dev).unwrap();
            // relu(·)² has a continuous derivative, so the central differences are exact
            // enough across the kink.
            assert_gradients_match_finite_differences(
                |x, w| {
                    sum_of_squares(&conv_affine_act(x, w, Some(&scale), &shift, g, true).unwrap())
                },
                &x,
                &w,
                |n| [0, 3, n / 2, n - 1],
                &format!("{k}/{s}/{p}"),
            );
        }
    }

    #[test]
    fn a_constant_image_gets_no_gradient_and_a_second_backward_recomputes_the_columns() {
        let dev = Device::Cpu;
        let g = ConvGeometry::new(7, 2, 3);
        let x = Tensor::randn(0f32, 1.0, (2, 3, 11, 14), &dev).unwrap();
        let w = var(&[4, 3, 7, 7], 0.2);
        let shift = Tensor::new(&[0.1f32, 0.0, -0.1, 0.2], &dev).unwrap();
        let y = conv_affine_act(&x, &w, None, &shift, g, true).unwrap();
        let loss = sum_of_squares(&y);
        let first = loss.backward().unwrap();
        assert!(first.get(&x).is_none());
        assert!(first.get(&shift).is_none());
        let want = sum_of_squares(&composed(&x, &w, None, &shift, g, true))
            .backward()
            .unwrap();
        let (a, e) = (first.get(&w).unwrap(), want.get(&w).unwrap());
        assert_close(a, e, 1e-4, "dw");
        // The kept columns went to the first backward pass; the second rebuilds them.
        let second = loss.backward().unwrap();
        assert_eq!(max_abs_diff(second.get(&w).unwrap(), a), 0.0);
    }

    /// Both paths of the 3×3 / stride 1 kernels, on batches with enough tiles for Winograd:
    /// odd and even sides, more and fewer output than input channels, ResNet18's last stage
    /// at 96×128 (16 images of 3×4).
    #[test]
    fn the_winograd_path_equals_im2col_forward_and_backward() {
        let dev = Device::Cpu;
        let g = ConvGeometry::new(3, 1, 1);
        for (n, c, o, h, w) in [(3, 20, 12, 9, 14), (2, 8, 24, 10, 6), (16, 64, 64, 3, 4)] {
            let label = format!("{n}×{c}→{o} {h}×{w}");
            assert!(Winograd::pays(n, h, w), "{label}");
            let x = var(&[n, c, h, w], 1.0);
            let wt = var(&[o, c, 3, 3], 0.3);
            let shift = var(&[o], 0.5);
            let scale = Tensor::rand(0.5f32, 1.5, o, &dev).unwrap();
            let loss_w = Tensor::randn(0f32, 1.0, (n, o, h, w), &dev).unwrap();
            let run = |winograd| {
                let y = conv_affine_act_via(&x, &wt, (Some(&scale), &shift), g, true, winograd)
                    .unwrap();
                let loss = weighted_sum(&y, &loss_w);
                let grads = loss.backward().unwrap();
                (y, loss, grads)
            };
            let (ya, loss, ga) = run(true);
            let (yb, _, gb) = run(false);
            assert_close(&ya, &yb, 1e-5, &label);
            for (v, name) in [(&x, "x"), (&wt, "w"), (&shift, "shift")] {
                let (a, e) = (
                    ga.get(v.as_tensor()).unwrap(),
                    gb.get(v.as_tensor()).unwrap(),
                );
                assert_close(a, e, 1e-5, &format!("d{name} {label}"));
            }
            // The transformed input and kernel went to the first backward pass; the second
            // rebuilds them.
            let again = loss.backward().unwrap();
            for v in [&wt, &x] {
                let first = ga.get(v.as_tensor()).unwrap();
                assert_eq!(max_abs_diff(again.get(v.as_tensor()).unwrap(), first), 0.0);
            }
        }
    }

    #[test]
    fn the_input_gradient_is_right_across_several_image_blocks() {
        let dev = Device::Cpu;
        let g = ConvGeometry::new(3, 2, 1);
        let (n, c, h, w) = (5, 16, 110, 108);
        let per_image = c * 9 * g.out_size(h).unwrap() * g.out_size(w).unwrap();
        assert!(
            DCOLS_BLOCK_ELEMS / per_image >= 2 && DCOLS_BLOCK_ELEMS / per_image < n - 1,
            "the batch must span several blocks of several images"
        );
        let x = var(&[n, c, h, w], 1.0);
        let wt = var(&[4, c, 3, 3], 0.2);
        let shift = Tensor::zeros(4, DType::F32, &dev).unwrap();
        let ours = conv_affine_act(&x, &wt, None, &shift, g, false).unwrap();
        let theirs = composed(&x, &wt, None, &shift, g, false);
        let loss_w = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
        let a = weighted_sum(&ours, &loss_w).backward().unwrap();
        let e = weighted_sum(&theirs, &loss_w).backward().unwrap();
        assert_close(
            a.get(x.as_tensor()).unwrap(),
            e.get(x.as_tensor()).unwrap(),
            1e-4,
            "dx",
        );
    }

    #[test]
    fn add_relu_matches_the_composed_ops_and_finite_differences() {
        let dev = Device::Cpu;
        for (i, shape) in [[1usize, 3, 5, 7], [2, 4, 6, 6]].into_iter().enumerate() {
            let a = seeded_var(&shape, 1.0, 10 + 2 * i as u64);
            let b = seeded_var(&shape, 1.0, 11 + 2 * i as u64);
            let ours = add_relu(&a, &b).unwrap();
            let theirs = (a.as_tensor() + b.as_tensor()).unwrap().relu().unwrap();
            assert_eq!(max_abs_diff(&ours, &theirs), 0.0);
            let loss_w = Tensor::randn(0f32, 1.0, &shape, &dev).unwrap();
            let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
            let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
            for v in [&a, &b] {
                let (x, e) = (
                    g1.get(v.as_tensor()).unwrap(),
                    g2.get(v.as_tensor()).unwrap(),
                );
                assert_eq!(max_abs_diff(x, e), 0.0);
            }
            assert_gradients_match_finite_differences(
                |a, b| sum_of_squares(&add_relu(a, b).unwrap()),
                &a,
                &b,
                |n| [0, 7, n / 2, n - 1],
                "add_relu",
            );
        }
        // A constant residual gets no gradient; mismatched shapes are an error.
        let a = var(&[1, 2, 3, 3], 1.0);
        let r = Tensor::ones((1, 2, 3, 3), DType::F32, &dev).unwrap();
        let grads = add_relu(&a, &r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(grads.get(&r).is_none() && grads.get(a.as_tensor()).is_some());
        let bad = Tensor::ones((1, 2, 3, 4), DType::F32, &dev).unwrap();
        assert!(add_relu(&a, &bad).is_err());
    }

    #[test]
    fn relu_passes_no_gradient_where_the_output_is_zero() {
        // PyTorch's rule (y > 0); candle's composed relu would pass it at exactly 0.
        let dev = Device::Cpu;
        let a = Var::from_tensor(&Tensor::new(&[[[[1f32, -1.0, 0.0]]]], &dev).unwrap()).unwrap();
        let b = Tensor::zeros((1, 1, 1, 3), DType::F32, &dev).unwrap();
        let grads = add_relu(&a, &b)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let ga = grads.get(a.as_tensor()).unwrap().flatten_all().unwrap();
        assert_eq!(ga.to_vec1::<f32>().unwrap(), vec![1.0, 0.0, 0.0]);
        let x = Tensor::ones((1, 1, 1, 1), DType::F32, &dev).unwrap();
        let w = Var::from_tensor(&Tensor::new(&[[[[2f32]]], [[[-1.0]]]], &dev).unwrap()).unwrap();
        let shift = Tensor::new(&[-2f32, 0.0], &dev).unwrap();
        let g = ConvGeometry::new(1, 1, 0);
        let y = conv_affine_act(&x, &w, None, &shift, g, true).unwrap();
        assert_eq!(
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            vec![0.0, 0.0]
        );
        let grads = y.sum_all().unwrap().backward().unwrap();
        let gw = grads.get(w.as_tensor()).unwrap().flatten_all().unwrap();
        assert_eq!(gw.to_vec1::<f32>().unwrap(), vec![0.0, 0.0]);
    }

    #[test]
    fn shapes_that_do_not_fit_are_errors() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((1, 3, 8, 8), DType::F32, &dev).unwrap();
        let w = Tensor::zeros((4, 3, 3, 3), DType::F32, &dev).unwrap();
        let g = ConvGeometry::new(3, 1, 1);
        let bad_shift = Tensor::zeros(5, DType::F32, &dev).unwrap();
        let err = conv_affine_act(&x, &w, None, &bad_shift, g, true).unwrap_err();
        assert!(err.to_string().contains("shift"), "{err}");
        let shift = Tensor::zeros(4, DType::F32, &dev).unwrap();
        let err = conv_affine_act(&x, &w, Some(&bad_shift), &shift, g, true).unwrap_err();
        assert!(err.to_string().contains("scale"), "{err}");
        let err =
            conv_affine_act(&x, &w, None, &shift, ConvGeometry::new(5, 1, 1), true).unwrap_err();
        assert!(err.to_string().contains("does not fit"), "{err}");
    }
}
