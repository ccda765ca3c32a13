//! 2-D convolution (any square kernel, stride and zero padding; no dilation or groups) as
//! im2col + one matrix product: the geometry, the CPU im2col kernels and their col2im adjoint
//! shared by the frozen ([`super::frozen_conv`]) and trainable ([`super::fused_conv`])
//! convolutions, and [`conv2d_im2col`], a differentiable bias-free convolution whose columns
//! come from the CPU im2col node (backward: col2im, a scatter-add) or, on other devices, from
//! composed tensor ops (pad, reshape, narrow, stack); its product is candle's matmul. Its
//! backward thus runs through the fast matmul instead of candle's direct convolution kernels
//! (about 10× slower on CPU), and it is correct on odd feature maps, where candle's
//! transposed-convolution backward produces the wrong shape.

use candle_core::{CpuStorage, CustomOp1, Error, Layout, Result, Shape, Tensor};

use super::cpu_f32::storage_slice;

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

    pub(super) fn is_pointwise(&self) -> bool {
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

/// `conv2d(x, w, stride, padding)` without bias as one product with differentiable columns
/// from the CPU im2col node (f32 CPU tensors). x: (B, C, H, W), w: (O, C, k, k) →
/// (B, O, Ho, Wo). The reference of the frozen and fused convolutions' tests.
#[cfg(test)]
pub fn conv2d_im2col(x: &Tensor, w: &Tensor, g: ConvGeometry) -> Result<Tensor> {
    conv2d_columns(x, w, g, true)
}

/// [`conv2d_im2col`] with the columns from composed tensor ops (any device).
pub(crate) fn conv2d_composed(x: &Tensor, w: &Tensor, g: ConvGeometry) -> Result<Tensor> {
    conv2d_columns(x, w, g, false)
}

fn conv2d_columns(x: &Tensor, w: &Tensor, g: ConvGeometry, kernel: bool) -> Result<Tensor> {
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
    let cols = if kernel {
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
pub(super) fn im2col_composed(x: &Tensor, g: ConvGeometry) -> Result<Tensor> {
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
pub(super) struct Im2Col {
    pub(super) geometry: ConvGeometry,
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
pub(super) struct Col2Im {
    pub(super) geometry: ConvGeometry,
    pub(super) c: usize,
    pub(super) h: usize,
    pub(super) w: usize,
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
