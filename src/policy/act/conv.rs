//! 2-D convolution (any square kernel, stride and zero padding; no dilation or groups) as
//! im2col + one matrix product, in two forms:
//!
//! - [`conv2d_im2col`]: differentiable, for training: the columns come from a CPU im2col kernel
//!   whose backward is the matching col2im (scatter-add), or on other devices from composed
//!   tensor ops (pad, reshape, narrow, stack); the product is candle's matmul. The backward
//!   thus runs through the fast matmul instead of candle's direct convolution kernels (about
//!   10× slower on CPU), and it is correct on odd feature maps, where candle's
//!   transposed-convolution backward produces the wrong shape.
//! - [`FrozenConv`]: a convolution with constant weights (inference) and a fused epilogue
//!   (bias, optional residual add, optional ReLU). On the CPU the input is unfolded straight
//!   from its f32 buffer into one contiguous column buffer, block of output rows by block of
//!   output rows, and multiplied with the weights pre-packed at load as an (O, C·k·k) matrix by
//!   one `gemm` call per block that accumulates onto the bias (and residual) already written
//!   into the NCHW output. 3×3 / stride 1 / padding 1 kernels on maps with enough 2×2 tiles
//!   run as Winograd F(2×2, 3×3) instead ([`super::winograd`]: 2.25× fewer multiplications).
//!   Batches of at most [`thin_gemm::MAX_ROWS`] output pixels (ResNet18's last stages at
//!   96×128) run instead as one product of the pixels' receptive fields, gathered channels
//!   last, with the weight packed for the few-row kernel ([`super::thin_gemm`]). With several
//!   threads and a batch they divide (the two cameras), each image's whole convolution runs on
//!   one thread. On other devices it falls back to candle's `conv2d`.

use std::cell::RefCell;
use std::mem::MaybeUninit;
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use candle_core::{CpuStorage, CustomOp1, Device, Error, Layout, Result, Shape, Tensor};

use super::cpu_f32::{storage_slice, with_tensor};
use super::thin_gemm::{self, PackedLinear};
use super::transpose::transpose_images;
use super::winograd::Winograd;

/// Kernel size, stride and zero padding of a square convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

impl ConvGeometry {
    pub fn new(kernel: usize, stride: usize, padding: usize) -> ConvGeometry {
        ConvGeometry {
            kernel,
            stride,
            padding,
        }
    }

    /// Output side for an input side `n` (PyTorch's floor rule), or an error when the padded
    /// input is smaller than the kernel.
    pub fn out_size(&self, n: usize) -> Result<usize> {
        let padded = n + 2 * self.padding;
        if self.kernel == 0 || self.stride == 0 || padded < self.kernel {
            return Err(Error::Msg(format!(
                "convolution {}×{} / stride {} / padding {} does not fit an input side of {n}",
                self.kernel, self.kernel, self.stride, self.padding
            )));
        }
        Ok((padded - self.kernel) / self.stride + 1)
    }

    fn is_pointwise(&self) -> bool {
        self.kernel == 1 && self.stride == 1 && self.padding == 0
    }
}

/// Checks `w` against `x` and the geometry → (O, C, Ho, Wo).
pub(super) fn check_shapes(
    x: &Tensor,
    w: &Tensor,
    g: ConvGeometry,
) -> Result<(usize, usize, usize, usize)> {
    let (_, c, h, wd) = x.dims4()?;
    let (o, cw, kh, kw) = w.dims4()?;
    if cw != c || kh != g.kernel || kw != g.kernel {
        return Err(Error::Msg(format!(
            "convolution weight {:?} does not fit a {c}-channel input with a {}×{} kernel",
            w.dims(),
            g.kernel,
            g.kernel
        )));
    }
    Ok((o, c, g.out_size(h)?, g.out_size(wd)?))
}

/// Pads `x` along `dim` with `before` zeros and then zeros or a crop so that the dimension
/// ends up `total` long.
fn pad_to(x: &Tensor, dim: usize, before: usize, total: usize) -> Result<Tensor> {
    let size = x.dim(dim)?;
    if before + size <= total {
        x.pad_with_zeros(dim, before, total - before - size)
    } else {
        x.pad_with_zeros(dim, before, 0)?.narrow(dim, 0, total)
    }
}

/// `conv2d(x, w, stride, padding)` without bias from differentiable tensor ops.
/// x: (B, C, H, W), w: (O, C, k, k) → (B, O, Ho, Wo).
pub fn conv2d_im2col(x: &Tensor, w: &Tensor, g: ConvGeometry) -> Result<Tensor> {
    let (n, _, h, wd) = x.dims4()?;
    let (o, c, ho, wo) = check_shapes(x, w, g)?;
    let k = g.kernel;
    if g.is_pointwise() {
        let y = w
            .reshape((o, c))?
            .broadcast_matmul(&x.reshape((n, c, h * wd))?)?;
        return y.reshape((n, o, ho, wo));
    }
    // Columns of the whole batch side by side, (C·k·k, B·Ho·Wo): one product for the batch, so
    // the weight gradient is one gemm too (a per-image product would materialise a (B, O,
    // C·k·k) gradient and sum it).
    let kdim = c * k * k;
    let cols = if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        // A direct kernel whose backward is the matching col2im.
        x.contiguous()?.apply_op1(Im2Col { geometry: g })?
    } else {
        im2col_composed(x, g)?
            .transpose(0, 1)?
            .reshape((kdim, n * ho * wo))?
    };
    w.reshape((o, kdim))?
        .matmul(&cols)?
        .reshape((o, n, ho, wo))?
        .transpose(0, 1)
}

/// The im2col columns (B, C·k·k, Ho·Wo) from composed tensor ops (any device).
fn im2col_composed(x: &Tensor, g: ConvGeometry) -> Result<Tensor> {
    let (n, c, h, wd) = x.dims4()?;
    let (k, s, p) = (g.kernel, g.stride, g.padding);
    let (ho, wo) = (g.out_size(h)?, g.out_size(wd)?);
    // Output (i, j) with tap (ky, kx) reads padded (s·i + ky, s·j + kx). Split the padded rows
    // into (group, phase) with s rows per group: padded row s·i + ky is group i + ky/s, phase
    // ky%s, so every tap is a plain narrow of the split view.
    let (gh, gw) = (ho + (k - 1) / s, wo + (k - 1) / s);
    let xp = pad_to(&pad_to(x, 2, p, s * gh)?, 3, p, s * gw)?;
    let xp = xp.reshape((n, c, gh, s, gw, s))?;
    let mut taps = Vec::with_capacity(k * k);
    for ky in 0..k {
        let rows = xp.narrow(2, ky / s, ho)?.narrow(3, ky % s, 1)?;
        for kx in 0..k {
            taps.push(rows.narrow(4, kx / s, wo)?.narrow(5, kx % s, 1)?.reshape((
                n,
                c,
                ho * wo,
            ))?);
        }
    }
    // (B, C, k·k, Ho·Wo) → (B, C·k·k, Ho·Wo): row c·k² + ky·k + kx, as in w's layout.
    Tensor::stack(&taps, 2)?.reshape((n, c * k * k, ho * wo))
}

/// CPU im2col as a custom op: (B, C, H, W) → (C·k·k, B·Ho·Wo), image b in columns
/// b·Ho·Wo…; backward = [`Col2Im`].
struct Im2Col {
    geometry: ConvGeometry,
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.geometry;
        let (n, c, h, w) = layout.shape().dims4()?;
        let (ho, wo) = (g.out_size(h)?, g.out_size(w)?);
        let (kdim, npix) = (c * g.kernel * g.kernel, ho * wo);
        let src = storage_slice(storage, layout, self.name())?;
        let mut out = vec![0f32; n * kdim * npix];
        for (b, img) in src.chunks_exact(c * h * w).enumerate() {
            im2col_rows(img, c, h, w, g, wo, 0, ho, &mut out[b * npix..], n * npix);
        }
        Ok((CpuStorage::F32(out), Shape::from((kdim, n * npix))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let (_, c, h, w) = arg.dims4()?;
        let op = Col2Im {
            geometry: self.geometry,
            c,
            h,
            w,
        };
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// The adjoint of [`Im2Col`]: sums every column entry back onto the input pixel it was read
/// from. (C·k·k, B·Ho·Wo) → (B, C, H, W).
struct Col2Im {
    geometry: ConvGeometry,
    c: usize,
    h: usize,
    w: usize,
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (g, c, h, w) = (self.geometry, self.c, self.h, self.w);
        let k = g.kernel;
        let (ho, wo) = (g.out_size(h)?, g.out_size(w)?);
        let (kdim, cols_n) = layout.shape().dims2()?;
        let npix = ho * wo;
        let n = cols_n / npix.max(1);
        if kdim != c * k * k || n * npix != cols_n {
            return Err(Error::Msg(format!(
                "col2im: columns {:?} do not fit a {c}×{h}×{w} input",
                layout.shape().dims()
            )));
        }
        let src = storage_slice(storage, layout, self.name())?;
        let mut out = vec![0f32; n * c * h * w];
        for (b, img) in out.chunks_exact_mut(c * h * w).enumerate() {
            col2im_add(src, cols_n, b * npix, c, h, w, g, (ho, wo), img);
        }
        Ok((CpuStorage::F32(out), Shape::from((n, c, h, w))))
    }
}

/// Adds the columns `col0..col0 + Ho·Wo` of a (C·k·k, `ld`) column matrix (one image's
/// im2col layout, as [`im2col_rows`] writes it) back onto the pixels of `img` (C, H, W) they
/// were read from; taps in the padding are dropped.
#[allow(clippy::too_many_arguments)]
pub(super) fn col2im_add(
    src: &[f32],
    ld: usize,
    col0: usize,
    c: usize,
    h: usize,
    w: usize,
    g: ConvGeometry,
    (ho, wo): (usize, usize),
    img: &mut [f32],
) {
    let (k, s, p) = (g.kernel, g.stride, g.padding);
    let npix = ho * wo;
    for (ci, plane) in img.chunks_exact_mut(h * w).take(c).enumerate() {
        for ky in 0..k {
            for kx in 0..k {
                let row = &src[((ci * k + ky) * k + kx) * ld + col0..][..npix];
                let j_lo = p.saturating_sub(kx).div_ceil(s).min(wo);
                let j_hi = if w + p > kx {
                    ((w + p - kx - 1) / s + 1).min(wo)
                } else {
                    0
                }
                .max(j_lo);
                for (i, seg) in row.chunks_exact(wo).enumerate() {
                    let iy = (i * s + ky) as isize - p as isize;
                    if iy < 0 || iy as usize >= h || j_lo == j_hi {
                        continue;
                    }
                    let dst = &mut plane[iy as usize * w..][..w];
                    let x0 = j_lo * s + kx - p;
                    for (d, &v) in dst[x0..].iter_mut().step_by(s).zip(&seg[j_lo..j_hi]) {
                        *d += v;
                    }
                }
            }
        }
    }
}

/// Column-buffer budget per block, in f32 elements (1 MiB: the block stays in L2 while gemm
/// packs it).
const BLOCK_ELEMS: usize = 1 << 18;

/// Below this many output pixels per image, a batch goes through one merged product.
const MERGE_BELOW: usize = 256;

thread_local! {
    /// Reused column buffer (the first ResNet18 convolution at 480×640 would otherwise fault
    /// in megabytes of fresh pages on every call).
    static COLS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Weights of a [`FrozenConv`] in the layout of the CPU kernel.
#[derive(Debug)]
struct Packed {
    /// (O, C·k·k), row-major.
    weight: Vec<f32>,
    bias: Vec<f32>,
    /// The kernel in the Winograd domain, for 3×3 / stride 1 / padding 1.
    winograd: Option<Winograd>,
    /// The weight as a (k·k·C, O) matrix, tap-major rows ((ky·k + kx)·C + c), packed for the
    /// few-row kernel on the first small batch; `None` on CPUs without that kernel.
    rows: OnceLock<Option<PackedLinear>>,
}

impl Packed {
    fn rows(&self, c: usize, k: usize) -> Option<&PackedLinear> {
        self.rows
            .get_or_init(|| {
                let (o, taps) = (self.bias.len(), k * k);
                let mut w_t = vec![0f32; taps * c * o];
                for (oi, filter) in self.weight.chunks_exact(c * taps).enumerate() {
                    for (ci, channel) in filter.chunks_exact(taps).enumerate() {
                        for (t, &v) in channel.iter().enumerate() {
                            w_t[(t * c + ci) * o + oi] = v;
                        }
                    }
                }
                PackedLinear::new(&w_t, taps * c, o, &vec![0f32; o])
            })
            .as_ref()
    }
}

/// A convolution with constant weights and bias, with the epilogue fused on the CPU.
#[derive(Debug, Clone)]
pub struct FrozenConv {
    /// (O, C, k, k), for the fallback.
    weight: Tensor,
    /// (1, O, 1, 1), for the fallback.
    bias: Tensor,
    geometry: ConvGeometry,
    packed: Option<Arc<Packed>>,
}

impl FrozenConv {
    /// `weight`: (O, C, k, k), `bias`: (O). Both are detached; on the CPU (f32) they are
    /// packed once here.
    pub fn new(weight: &Tensor, bias: &Tensor, geometry: ConvGeometry) -> Result<FrozenConv> {
        let (o, c, kh, kw) = weight.dims4()?;
        if kh != geometry.kernel || kw != geometry.kernel || bias.dims() != [o] {
            return Err(Error::Msg(format!(
                "frozen convolution: weight {:?} / bias {:?} do not fit a {}×{} kernel",
                weight.dims(),
                bias.dims(),
                geometry.kernel,
                geometry.kernel
            )));
        }
        let weight = weight.detach().contiguous()?;
        let bias = bias.detach();
        let packed = if weight.device().is_cpu() && weight.dtype() == candle_core::DType::F32 {
            let flat: Vec<f32> = weight.flatten_all()?.to_vec1()?;
            let winograd =
                (geometry == ConvGeometry::new(3, 1, 1)).then(|| Winograd::new(&flat, o, c));
            Some(Arc::new(Packed {
                weight: flat,
                bias: bias.to_vec1()?,
                winograd,
                rows: OnceLock::new(),
            }))
        } else {
            None
        };
        Ok(FrozenConv {
            weight,
            bias: bias.reshape((1, o, 1, 1))?,
            geometry,
            packed,
        })
    }

    pub fn geometry(&self) -> ConvGeometry {
        self.geometry
    }

    /// `relu?(conv2d(x) + bias + residual?)`. `residual` must have the output's shape.
    pub fn forward(&self, x: &Tensor, residual: Option<&Tensor>, relu: bool) -> Result<Tensor> {
        let (o, _, ho, wo) = check_shapes(x, &self.weight, self.geometry)?;
        if let Some(r) = residual {
            let want = [x.dim(0)?, o, ho, wo];
            if r.dims() != want {
                return Err(Error::Msg(format!(
                    "residual {:?} does not match the convolution output {want:?}",
                    r.dims()
                )));
            }
        }
        match &self.packed {
            Some(p) if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 => {
                self.forward_cpu(p, x, residual, relu)
            }
            _ => {
                let g = self.geometry;
                let mut y = x
                    .conv2d(&self.weight, g.padding, g.stride, 1, 1)?
                    .broadcast_add(&self.bias)?;
                if let Some(r) = residual {
                    y = (y + r)?;
                }
                if relu {
                    y = y.relu()?;
                }
                Ok(y)
            }
        }
    }

    fn forward_cpu(
        &self,
        p: &Packed,
        x: &Tensor,
        residual: Option<&Tensor>,
        relu: bool,
    ) -> Result<Tensor> {
        let g = self.geometry;
        let x = x.contiguous()?;
        let residual = residual.map(Tensor::contiguous).transpose()?;
        let (n, c, h, w) = x.dims4()?;
        let (o, ho, wo) = (p.bias.len(), g.out_size(h)?, g.out_size(w)?);
        let (npix, len) = (ho * wo, n * o * ho * wo);
        let threads = super::cpu_f32::threads();
        // Several threads and a batch they divide (the two cameras): each image's whole
        // convolution on one thread, transforms and epilogue included, rather than every
        // kernel split over the threads with the serial parts in between.
        let by_image = threads > 1 && n % threads == 0 && npix >= MERGE_BELOW;
        let mut out: Vec<f32> = Vec::with_capacity(len);
        let dst = &mut out.spare_capacity_mut()[..len];
        let run = |src: &[f32], res: Option<&[f32]>, dst: &mut [MaybeUninit<f32>], images, par| {
            // Epilogue part 1: the output starts as bias (+ residual); the products add onto it.
            let dst = init_output(dst, &p.bias, npix, res);
            self.convolve(p, src, (images, c, h, w), (ho, wo), dst, par);
            if relu {
                dst.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        };
        with_tensor(&x, "conv", |src| {
            let mut go = |res: Option<&[f32]>| {
                if by_image {
                    let (image_in, image_out) = (c * h * w, o * npix);
                    dst.par_chunks_exact_mut(image_out)
                        .zip(src.par_chunks_exact(image_in))
                        .enumerate()
                        .for_each(|(b, (d, img))| {
                            let r = res.map(|r| &r[b * image_out..][..image_out]);
                            run(img, r, d, 1, gemm::Parallelism::None)
                        });
                } else {
                    run(src, res, dst, n, parallelism());
                }
                Ok(())
            };
            match &residual {
                Some(r) => with_tensor(r, "conv", |res| go(Some(res))),
                None => go(None),
            }
        })?;
        // SAFETY: `init_output` wrote all `len` elements (every image's planes) above.
        unsafe { out.set_len(len) };
        Tensor::from_vec(out, (n, o, ho, wo), &Device::Cpu)
    }

    /// `out += conv(src)` for a batch of `n` images, by the fastest path for its shape.
    fn convolve(
        &self,
        p: &Packed,
        src: &[f32],
        (n, c, h, w): (usize, usize, usize, usize),
        (ho, wo): (usize, usize),
        out: &mut [f32],
        par: gemm::Parallelism,
    ) {
        let g = self.geometry;
        let npix = ho * wo;
        let few_rows = n * npix <= thin_gemm::MAX_ROWS;
        if let Some(wg) = p.winograd.as_ref().filter(|_| Winograd::pays(n, h, w)) {
            wg.accumulate(src, (n, h, w), out, par);
        } else if let Some(rows) = few_rows.then(|| p.rows(c, g.kernel)).flatten() {
            let shared = matches!(par, gemm::Parallelism::Rayon(_));
            self.few_pixels(rows, src, (n, c, h, w), (ho, wo), out, shared);
        } else if n > 1 && npix < MERGE_BELOW && !g.is_pointwise() {
            self.merged_small_maps(p, src, (n, c, h, w), (ho, wo), out, par);
        } else {
            self.per_image(p, src, (n, c, h, w), (ho, wo), out, par);
        }
    }

    /// A batch of at most [`thin_gemm::MAX_ROWS`] output pixels: the input channels last,
    /// each pixel's receptive field gathered into one row (tap-major, zero in the padding, so
    /// every tap is one copy of C contiguous channels), one few-row product with the packed
    /// weight, and the (pixels, O) result added into the NCHW output.
    fn few_pixels(
        &self,
        packed: &PackedLinear,
        src: &[f32],
        (n, c, h, w): (usize, usize, usize, usize),
        (ho, wo): (usize, usize),
        out: &mut [f32],
        shared: bool,
    ) {
        let ConvGeometry {
            kernel: k,
            stride: s,
            padding: pad,
        } = self.geometry;
        let (kdim, o) = packed.dims();
        let (npix, image) = (ho * wo, c * h * w);
        let rows = n * npix;
        COLS.with_borrow_mut(|buf| {
            let need = n * image + rows * (kdim + o);
            if buf.len() < need {
                buf.resize(need, 0.0);
            }
            let (xt, rest) = buf.split_at_mut(n * image);
            let (fields, rest) = rest.split_at_mut(rows * kdim);
            let prod = &mut rest[..rows * o];
            transpose_images(src, c, h * w, xt);
            for (r, field) in fields.chunks_exact_mut(kdim).enumerate() {
                let (b, i, j) = (r / npix, r % npix / wo, r % wo);
                for (t, tap) in field.chunks_exact_mut(c).enumerate() {
                    let iy = (i * s + t / k).wrapping_sub(pad);
                    let ix = (j * s + t % k).wrapping_sub(pad);
                    if iy < h && ix < w {
                        tap.copy_from_slice(&xt[b * image + (iy * w + ix) * c..][..c]);
                    } else {
                        tap.fill(0.0);
                    }
                }
            }
            let shared = shared && packed.worth_sharing(rows);
            packed.forward_into(fields, rows, prod, false, shared);
            for (b, dst) in out.chunks_exact_mut(o * npix).enumerate() {
                for (pix, row) in prod[b * npix * o..][..npix * o].chunks_exact(o).enumerate() {
                    for (plane, &v) in dst.chunks_exact_mut(npix).zip(row) {
                        plane[pix] += v;
                    }
                }
            }
        });
    }

    /// Small output maps of several images (ResNet18's last stages): one gemm over the columns
    /// of all images side by side, (O, B·Ho·Wo), so the weights are packed once and gemm sees
    /// a wider product; then added image by image into the NCHW output.
    fn merged_small_maps(
        &self,
        p: &Packed,
        src: &[f32],
        (n, c, h, w): (usize, usize, usize, usize),
        (ho, wo): (usize, usize),
        out: &mut [f32],
        par: gemm::Parallelism,
    ) {
        let g = self.geometry;
        let (o, npix, kdim) = (p.bias.len(), ho * wo, c * g.kernel * g.kernel);
        let ld = n * npix;
        COLS.with_borrow_mut(|cols| {
            cols.resize(kdim * ld + o * ld, 0.0);
            let (cbuf, tbuf) = cols.split_at_mut(kdim * ld);
            for (b, img) in src.chunks_exact(c * h * w).enumerate() {
                im2col_rows(img, c, h, w, g, wo, 0, ho, &mut cbuf[b * npix..], ld);
            }
            tbuf.fill(0.0);
            // SAFETY: tbuf is (o, ld) row-major, cbuf (kdim, ld) row-major, weight (o, kdim).
            unsafe { gemm_acc(tbuf, ld, &p.weight, cbuf, o, ld, kdim, ld, par) };
            for (b, dst) in out.chunks_exact_mut(o * npix).enumerate() {
                for (drow, trow) in dst.chunks_exact_mut(npix).zip(tbuf.chunks_exact(ld)) {
                    for (d, &t) in drow.iter_mut().zip(&trow[b * npix..][..npix]) {
                        *d += t;
                    }
                }
            }
        });
    }

    /// One image at a time, in blocks of output rows that keep the columns in cache; gemm
    /// accumulates straight into the NCHW output.
    fn per_image(
        &self,
        p: &Packed,
        src: &[f32],
        (_, c, h, w): (usize, usize, usize, usize),
        (ho, wo): (usize, usize),
        out: &mut [f32],
        par: gemm::Parallelism,
    ) {
        let g = self.geometry;
        let (o, npix, kdim) = (p.bias.len(), ho * wo, c * g.kernel * g.kernel);
        {
            for (img, dst) in src
                .chunks_exact(c * h * w)
                .zip(out.chunks_exact_mut(o * npix))
            {
                if g.is_pointwise() {
                    // SAFETY: dst is (o, npix) row-major, weight (o, c), img (c, npix).
                    unsafe { gemm_acc(dst, npix, &p.weight, img, o, npix, c, npix, par) };
                    continue;
                }
                let rows_per_block = (BLOCK_ELEMS / (kdim * wo).max(1)).clamp(1, ho);
                COLS.with_borrow_mut(|cols| {
                    for i0 in (0..ho).step_by(rows_per_block) {
                        let i1 = (i0 + rows_per_block).min(ho);
                        let nb = (i1 - i0) * wo;
                        if cols.len() < kdim * nb {
                            cols.resize(kdim * nb, 0.0);
                        }
                        im2col_rows(img, c, h, w, g, wo, i0, i1, &mut cols[..kdim * nb], nb);
                        // SAFETY: the block (o, nb) starts at column i0·wo of the (o, npix)
                        // output; cols is (kdim, nb) row-major; weight (o, kdim).
                        unsafe {
                            gemm_acc(
                                &mut dst[i0 * wo..],
                                npix,
                                &p.weight,
                                &cols[..kdim * nb],
                                o,
                                nb,
                                kdim,
                                nb,
                                par,
                            )
                        };
                    }
                });
            }
        }
    }
}

/// Writes `bias (+ residual)` into every `npix`-element output plane of `dst` (whole images
/// of `bias.len()` planes) and returns it initialised.
fn init_output<'a>(
    dst: &'a mut [MaybeUninit<f32>],
    bias: &[f32],
    npix: usize,
    residual: Option<&[f32]>,
) -> &'a mut [f32] {
    assert_eq!(
        dst.len() % (bias.len() * npix).max(1),
        0,
        "conv: output is not whole images"
    );
    for (i, plane) in dst.chunks_exact_mut(npix).enumerate() {
        let b = bias[i % bias.len()];
        match residual {
            Some(r) => {
                for (d, &v) in plane.iter_mut().zip(&r[i * npix..][..npix]) {
                    d.write(v + b);
                }
            }
            None => plane.iter_mut().for_each(|d| {
                d.write(b);
            }),
        }
    }
    // SAFETY: every element of `dst` was written above (it is a whole number of planes).
    unsafe { &mut *(dst as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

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

crate::multiversioned! {
/// Writes the im2col columns of output rows `i0..i1` of one image (C, H, W) into `cols`,
/// (C·k·k, (i1 - i0)·Wo) with row stride `ld`, row `c·k² + ky·k + kx`; taps in the padding
/// are zero.
///
/// Tap kx of output column j reads padded column s·j + kx = s·(j + kx/s) + kx%s, so each
/// input row is first split into its s zero-padded phases (`phase[r][t]` = padded column
/// s·t + r) and every tap's segment is then one contiguous copy, whatever the stride.
#[allow(clippy::too_many_arguments)]
pub(super) fn im2col_rows(
    img: &[f32],
    c: usize,
    h: usize,
    w: usize,
    g: ConvGeometry,
    wo: usize,
    i0: usize,
    i1: usize,
    cols: &mut [f32],
    ld: usize,
) {
    let (k, s, p) = (g.kernel, g.stride, g.padding);
    if wo < SHORT_ROWS {
        im2col_gather(img, c, h, w, g, wo, i0, i1, cols, ld);
        return;
    }
    let gw = wo + (k - 1) / s;
    let mut phases = vec![0f32; s * gw];
    for (ci, plane) in img.chunks_exact(h * w).take(c).enumerate() {
        for ky in 0..k {
            let base = (ci * k + ky) * k * ld;
            for (ii, i) in (i0..i1).enumerate() {
                let iy = (i * s + ky) as isize - p as isize;
                if iy < 0 || iy as usize >= h {
                    for kx in 0..k {
                        cols[base + kx * ld + ii * wo..][..wo].fill(0.0);
                    }
                    continue;
                }
                let src = &plane[iy as usize * w..][..w];
                if s == 1 {
                    // gw = w + 2p: the zero-padded row itself.
                    phases[..p].fill(0.0);
                    phases[p..p + w].copy_from_slice(src);
                    phases[p + w..].fill(0.0);
                } else {
                    for r in 0..s {
                        let ph = &mut phases[r * gw..][..gw];
                        for (t, d) in ph.iter_mut().enumerate() {
                            // Padded column s·t + r is input column s·t + r - p.
                            let u = (s * t + r).wrapping_sub(p);
                            *d = if u < w { src[u] } else { 0.0 };
                        }
                    }
                }
                for kx in 0..k {
                    let ph = &phases[(kx % s) * gw + kx / s..][..wo];
                    cols[base + kx * ld + ii * wo..][..wo].copy_from_slice(ph);
                }
            }
        }
    }
}
}

/// Output rows shorter than this (ResNet18's last stages: 4–16 columns) are gathered element
/// by element: a copy per tap and row would be a `memcpy` call for every 4–16 elements.
const SHORT_ROWS: usize = 16;

/// [`im2col_rows`] for short output rows: the source index of every (tap, output pixel) is
/// computed once for the block (`usize::MAX` in the padding), then each channel's columns are
/// one gather per tap. Inlined into each instruction-set version of [`im2col_rows`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn im2col_gather(
    img: &[f32],
    c: usize,
    h: usize,
    w: usize,
    g: ConvGeometry,
    wo: usize,
    i0: usize,
    i1: usize,
    cols: &mut [f32],
    ld: usize,
) {
    let (k, s, p) = (g.kernel, g.stride, g.padding);
    let nb = (i1 - i0) * wo;
    let mut offsets = vec![usize::MAX; k * k * nb];
    for ky in 0..k {
        for kx in 0..k {
            let tap = &mut offsets[(ky * k + kx) * nb..][..nb];
            for (ii, i) in (i0..i1).enumerate() {
                let iy = (i * s + ky).wrapping_sub(p);
                if iy >= h {
                    continue;
                }
                for j in 0..wo {
                    let ix = (j * s + kx).wrapping_sub(p);
                    if ix < w {
                        tap[ii * wo + j] = iy * w + ix;
                    }
                }
            }
        }
    }
    for (ci, plane) in img.chunks_exact(h * w).take(c).enumerate() {
        for (t, tap) in offsets.chunks_exact(nb).enumerate() {
            let dst = &mut cols[(ci * k * k + t) * ld..][..nb];
            for (d, &o) in dst.iter_mut().zip(tap) {
                *d = plane.get(o).copied().unwrap_or(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{
        assert_gradients_match_finite_differences, max_abs_diff, sum_of_squares,
    };
    use candle_core::Var;

    /// Every convolution kind of ResNet18 (and of the small backbone), with channel counts
    /// that are not multiples of anything.
    const KINDS: [(usize, usize, usize); 4] = [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0)];

    #[test]
    fn both_paths_equal_candle_conv2d_for_every_resnet_kind_even_and_odd() {
        let dev = Device::Cpu;
        for (k, s, p) in KINDS.into_iter().chain([(1, 1, 0), (5, 3, 1)]) {
            let g = ConvGeometry::new(k, s, p);
            for (b, h, w) in [
                (1, 8, 12),
                (2, 7, 9),
                (1, 1, 1),
                (2, 12, 5),
                (1, 3, 4),
                (2, 19, 30),
            ] {
                if h + 2 * p < k || w + 2 * p < k {
                    continue;
                }
                let x = Tensor::randn(0f32, 1.0, (b, 5, h, w), &dev).unwrap();
                let wt = Tensor::randn(0f32, 1.0, (6, 5, k, k), &dev).unwrap();
                let bias = Tensor::randn(0f32, 1.0, 6, &dev).unwrap();
                let want = x.conv2d(&wt, p, s, 1, 1).unwrap();
                let ours = conv2d_im2col(&x, &wt, g).unwrap();
                assert_eq!(ours.dims(), want.dims(), "{k}/{s}/{p} {b}×{h}×{w}");
                assert!(max_abs_diff(&ours, &want) < 1e-4, "{k}/{s}/{p} {b}×{h}×{w}");

                let fc = FrozenConv::new(&wt, &bias, g).unwrap();
                let want_b = want
                    .broadcast_add(&bias.reshape((1, 6, 1, 1)).unwrap())
                    .unwrap();
                let fast = fc.forward(&x, None, false).unwrap();
                assert_eq!(fast.dims(), want.dims());
                assert!(
                    max_abs_diff(&fast, &want_b) < 1e-4,
                    "{k}/{s}/{p} {b}×{h}×{w}"
                );
                let res = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
                let fused = fc.forward(&x, Some(&res), true).unwrap();
                let want_f = (want_b + &res).unwrap().relu().unwrap();
                assert!(
                    max_abs_diff(&fused, &want_f) < 1e-4,
                    "{k}/{s}/{p} {b}×{h}×{w}"
                );
            }
        }
    }

    /// Batches of few output pixels with receptive fields deeper than one depth slice of the
    /// few-row kernel (256) and an output width that ends in a partial panel, for every
    /// ResNet18 kind: the gathered rows and the packed product against candle's conv2d, with
    /// the bias, the residual and the ReLU.
    #[test]
    fn few_pixel_batches_equal_candle_conv2d() {
        use crate::policy::act::simd::{detected, Level};
        use crate::policy::act::test_util::assert_close_relative;
        let dev = Device::Cpu;
        for (k, s, p) in KINDS {
            let g = ConvGeometry::new(k, s, p);
            // Stride 1 on 3×4 (8 tiles: below the Winograd path), stride 2 on 6×8 → 3×4.
            let (h, w) = if s == 1 { (3, 4) } else { (6, 8) };
            let x = Tensor::randn(0f32, 1.0, (2, 40, h, w), &dev).unwrap();
            let wt = Tensor::randn(0f32, 1.0, (21, 40, k, k), &dev).unwrap();
            let bias = Tensor::randn(0f32, 1.0, 21, &dev).unwrap();
            let want = x
                .conv2d(&wt, p, s, 1, 1)
                .unwrap()
                .broadcast_add(&bias.reshape((1, 21, 1, 1)).unwrap())
                .unwrap();
            let res = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
            let fc = FrozenConv::new(&wt, &bias, g).unwrap();
            let label = format!("{k}/{s}/{p}");
            assert_close_relative(&fc.forward(&x, None, false).unwrap(), &want, 1e-5, &label);
            let want_f = (want + &res).unwrap().relu().unwrap();
            let fused = fc.forward(&x, Some(&res), true).unwrap();
            assert_close_relative(&fused, &want_f, 1e-5, &label);
            let packed = fc.packed.as_ref().unwrap().rows.get().is_some();
            assert_eq!(packed, detected() >= Level::Avx2, "{label}: few-row path");
        }
    }

    /// On two threads a two-image batch is split by image (each image's whole convolution,
    /// epilogue included, on one thread): the same bits as one thread, on the Winograd and
    /// the im2col paths, with the residual and the ReLU.
    #[test]
    fn two_threads_split_by_image_give_one_threads_bits() {
        let dev = Device::Cpu;
        let pool = |n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        };
        // 16 × 20 outputs (320 pixels per image) from either kind.
        for (k, s, p, h, w) in [(3, 1, 1, 16, 20), (7, 2, 3, 32, 40)] {
            let x = Tensor::randn(0f32, 1.0, (2, 6, h, w), &dev).unwrap();
            let wt = Tensor::randn(0f32, 1.0, (10, 6, k, k), &dev).unwrap();
            let bias = Tensor::randn(0f32, 1.0, 10, &dev).unwrap();
            let res = Tensor::randn(0f32, 1.0, (2, 10, 16, 20), &dev).unwrap();
            let fc = FrozenConv::new(&wt, &bias, ConvGeometry::new(k, s, p)).unwrap();
            let run = |threads| {
                pool(threads).install(|| {
                    let y = fc.forward(&x, Some(&res), true).unwrap();
                    y.flatten_all().unwrap().to_vec1::<f32>().unwrap()
                })
            };
            let one = run(1);
            assert!(one.iter().any(|&v| v > 0.0) && one.contains(&0.0));
            assert_eq!(one, run(2), "{k}/{s}/{p}");
        }
    }

    #[test]
    fn frozen_conv_blocks_large_maps_and_checks_the_residual_shape() {
        // Wide enough that the column buffer is filled in several row blocks (stride 2: the
        // stride-1 3×3 kernel takes the Winograd path on a map this large).
        let dev = Device::Cpu;
        let g = ConvGeometry::new(3, 2, 1);
        let x = Tensor::randn(0f32, 1.0, (1, 64, 37, 70), &dev).unwrap();
        let wt = Tensor::randn(0f32, 0.1, (8, 64, 3, 3), &dev).unwrap();
        let bias = Tensor::randn(0f32, 1.0, 8, &dev).unwrap();
        let fc = FrozenConv::new(&wt, &bias, g).unwrap();
        const {
            assert!(
                BLOCK_ELEMS / (64 * 9 * 35) < 19,
                "test must cover several blocks"
            )
        };
        let want = x
            .conv2d(&wt, 1, 2, 1, 1)
            .unwrap()
            .broadcast_add(&bias.reshape((1, 8, 1, 1)).unwrap())
            .unwrap();
        assert!(max_abs_diff(&fc.forward(&x, None, false).unwrap(), &want) < 1e-4);
        let bad = Tensor::zeros((1, 8, 18, 35), candle_core::DType::F32, &dev).unwrap();
        let err = fc.forward(&x, Some(&bad), false).unwrap_err().to_string();
        assert!(err.contains("residual"), "{err}");
        let err = fc
            .forward(
                &Tensor::zeros((1, 3, 8, 8), candle_core::DType::F32, &dev).unwrap(),
                None,
                false,
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("does not fit"), "{err}");
    }

    #[test]
    fn im2col_kernel_equals_the_composed_columns_and_col2im_is_its_adjoint() {
        let dev = Device::Cpu;
        for (k, s, p) in KINDS {
            let g = ConvGeometry::new(k, s, p);
            let x = Tensor::randn(0f32, 1.0, (2, 3, 9, 6), &dev).unwrap();
            let direct = x.apply_op1(Im2Col { geometry: g }).unwrap();
            let composed = im2col_composed(&x, g).unwrap();
            let (kd, np) = (composed.dim(1).unwrap(), composed.dim(2).unwrap());
            let composed = composed
                .transpose(0, 1)
                .unwrap()
                .reshape((kd, 2 * np))
                .unwrap();
            assert_eq!(direct.dims(), composed.dims(), "{k}/{s}/{p}");
            assert_eq!(max_abs_diff(&direct, &composed), 0.0, "{k}/{s}/{p}");
            // <im2col(x), y> = <x, col2im(y)> for any y.
            let y = Tensor::randn(0f32, 1.0, direct.dims(), &dev).unwrap();
            let back = y
                .apply_op1_no_bwd(&Col2Im {
                    geometry: g,
                    c: 3,
                    h: 9,
                    w: 6,
                })
                .unwrap();
            let dot = |a: &Tensor, b: &Tensor| {
                (a * b)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            let (l, r) = (dot(&direct, &y), dot(&x, &back));
            assert!(
                (l - r).abs() <= 1e-3 * l.abs().max(1.0),
                "{k}/{s}/{p}: {l} vs {r}"
            );
        }
    }

    #[test]
    fn gradients_match_central_finite_differences_for_every_kind_on_odd_maps() {
        let dev = Device::Cpu;
        for (k, s, p) in KINDS {
            let g = ConvGeometry::new(k, s, p);
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 2, 7, 5), &dev).unwrap()).unwrap();
            let w =
                Var::from_tensor(&Tensor::randn(0f32, 0.5, (3, 2, k, k), &dev).unwrap()).unwrap();
            assert_gradients_match_finite_differences(
                |x, w| sum_of_squares(&conv2d_im2col(x, w, g).unwrap()),
                &x,
                &w,
                |n| [0, 3, n / 2, n - 1],
                &format!("{k}/{s}/{p}"),
            );
        }
    }
}
