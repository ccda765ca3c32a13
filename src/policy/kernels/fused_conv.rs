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
//! they follow PyTorch (`y > 0`), not candle (`x ≥ 0`). CPU f32 only: other devices take
//! [`super::candle_ops::conv_affine_act`].

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Error, Layout, Result, Shape, Tensor};

use super::buffers::Buffer;
use super::conv::{check_shapes, col2im_add, im2col_rows, ConvGeometry};
use super::cpu_f32::{storage_slice, with_tensor};
use super::gemm::{gemm_strided, parallelism};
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

#[cfg(test)]
mod tests;
