//! A convolution with constant weights (inference) and a fused epilogue (bias, optional
//! residual add, optional ReLU): [`FrozenConv`]. The input is unfolded straight from its f32
//! buffer into one contiguous column buffer, block of output rows by block of output rows, and
//! multiplied with the weights pre-packed at load as an (O, C·k·k) matrix by one `gemm` call
//! per block that accumulates onto the bias (and residual) already written into the NCHW
//! output. 3×3 / stride 1 / padding 1 kernels on maps with enough 2×2 tiles run as Winograd
//! F(2×2, 3×3) instead ([`super::winograd`]: 2.25× fewer multiplications). Batches of at most
//! [`thin_gemm::MAX_ROWS`] output pixels (ResNet18's last stages at 96×128) run instead as one
//! product of the pixels' receptive fields, gathered channels last, with the weight packed for
//! the few-row kernel ([`super::thin_gemm`]). With several threads and a batch they divide
//! (the two cameras), each image's whole convolution runs on one thread.

use std::cell::RefCell;
use std::mem::MaybeUninit;
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use candle_core::{Device, Error, Result, Tensor};

use super::conv::{check_shapes, im2col_rows, ConvGeometry};
use super::cpu_f32::with_tensor;
use super::gemm::{gemm_acc, parallelism};
use super::thin_gemm::{self, PackedLinear};
use super::transpose::transpose_images;
use super::winograd::Winograd;

/// Column-buffer budget per block, in f32 elements (1 MiB: the block stays in L2 while gemm
/// packs it).
pub(super) const BLOCK_ELEMS: usize = 1 << 18;

/// Below this many output pixels per image, a batch goes through one merged product.
pub(super) const MERGE_BELOW: usize = 256;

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

/// A convolution with constant weights and bias, with the epilogue fused on the CPU; without
/// packed weights (other devices: [`super::Kernels::Candle`]) candle's `conv2d` and ops.
#[derive(Debug, Clone)]
pub struct FrozenConv {
    /// (O, C, k, k), for candle's `conv2d`.
    weight: Tensor,
    /// (1, O, 1, 1), for candle's `conv2d`.
    bias: Tensor,
    geometry: ConvGeometry,
    packed: Option<Arc<Packed>>,
}

impl FrozenConv {
    /// `weight`: (O, C, k, k), `bias`: (O). Both are detached; on the CPU (f32) they are
    /// packed once here.
    pub fn new(weight: &Tensor, bias: &Tensor, geometry: ConvGeometry) -> Result<FrozenConv> {
        let kernels = super::Kernels::select(weight.device(), weight.dtype());
        FrozenConv::with_packing(weight, bias, geometry, kernels.is_fast())
    }

    /// [`FrozenConv::new`], packed for the CPU kernels (f32 CPU tensors) or not.
    pub fn with_packing(
        weight: &Tensor,
        bias: &Tensor,
        geometry: ConvGeometry,
        pack: bool,
    ) -> Result<FrozenConv> {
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
        let packed = if pack {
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
            Some(p) => self.forward_cpu(p, x, residual, relu),
            None => {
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

#[cfg(test)]
mod tests;
