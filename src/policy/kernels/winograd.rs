//! Winograd F(2×2, 3×3) for the frozen 3×3 / stride 1 / padding 1 convolutions of ResNet18 at
//! inference (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", 2016).
//!
//! Each 2×2 tile of the output comes from the 4×4 input patch around it: the patch is
//! transformed (`V = Bᵀ d B`), multiplied element by element with the transformed kernel
//! (`U = G g Gᵀ`, computed once at load) and summed over the input channels, then transformed
//! back (`Y = Aᵀ M A`). Summing over channels turns the 16 element-wise products into 16
//! matrix products `M_ξ (O, tiles) = U_ξ (O, C) · V_ξ (C, tiles)`, which is 16 multiplications
//! per channel pair and tile where the direct convolution needs 36: 2.25× fewer. The transform
//! constants are 0, ±1 and ½, so only the order of the additions (the rounding) differs from
//! the direct convolution.
//!
//! The input is first laid out channels last, so that the input transform runs along the
//! channels of each tile ([`transform_input_channels_last`]), at inference and in training
//! ([`super::winograd_train`]).
//!
//! The transformed kernel is 16/9 the size of the direct one, so on small maps (few tiles per
//! product, ResNet18's last stage) the products are bound by reading the weights, and the
//! direct path stays ([`Winograd::pays`]).
//!
//! At inference, products of at most [`thin_gemm::MAX_ROWS`] tiles (ResNet18's middle stages
//! at 96×128) run through the packed few-row kernel ([`super::thin_gemm`]) instead of gemm:
//! the 16 matrices are packed for it on the first such call, and kept.

use std::cell::RefCell;
use std::sync::OnceLock;

use rayon::prelude::*;

use super::buffers::Buffer;
use super::thin_gemm::{self, PackedLinear};
use super::transpose::transpose_images;

/// Below this many tiles in a batch the direct path is used (measured at 96×128 and 480×640,
/// docs/performance-policy.md; at 2×512×3×4, 8 tiles, the packed products of the transform
/// were measured no faster than the direct few-pixel product, and read 16/9 the weights).
const MIN_TILES: usize = 16;

/// Scratch budget per block of tile rows, in f32 elements (transformed input + products):
/// 2 MiB, so a block stays in L2 while the 16 products run over it.
const BLOCK_ELEMS: usize = 1 << 19;

/// The fewest columns (tiles) per block of the 16 products.
const MIN_COLS: usize = 256;

thread_local! {
    /// Reused transform buffers (fresh megabytes per call would fault in new pages each time).
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// A 3×3 kernel (O, C, 3, 3) in the Winograd domain.
#[derive(Debug)]
pub(super) struct Winograd {
    /// The 16 matrices `U_ξ`, ξ = 4·i + j, each (O, C) column-major (the layout gemm packs
    /// fastest): `u[(ξ·C + c)·O + o]`.
    u: Buffer,
    o: usize,
    c: usize,
    /// The 16 matrices packed for the few-row kernel (each `U_ξ` as a `(C, O)` weight),
    /// packed on the first inference call with few enough tiles; `None` on CPUs without it.
    packed: OnceLock<Option<Vec<PackedLinear>>>,
}

impl Winograd {
    /// `weight`: (O, C, 3, 3) row-major.
    pub(super) fn new(weight: &[f32], o: usize, c: usize) -> Winograd {
        assert_eq!(
            weight.len(),
            o * c * 9,
            "Winograd: weight is not (O, C, 3, 3)"
        );
        // Every element is written below.
        let mut u = Buffer::for_overwrite(16 * o * c);
        // For each input channel, the kernels of LANES output channels at a time, tap-major
        // in `taps`, so that every step below runs across the lanes (vectorised) and each of
        // the 16 matrices is written along its contiguous output-channel columns (the kernel
        // is transformed at every training step, [`super::winograd_train`]).
        let mut taps = [[0f32; LANES]; 9];
        let mut tile = [[0f32; LANES]; 16];
        for ci in 0..c {
            for o0 in (0..o).step_by(LANES) {
                let lanes = LANES.min(o - o0);
                for (l, oi) in (o0..o0 + lanes).enumerate() {
                    let g = &weight[(oi * c + ci) * 9..][..9];
                    for (k, &v) in g.iter().enumerate() {
                        taps[k][l] = v;
                    }
                }
                kernel_tiles(&taps, &mut tile);
                for (xi, row) in tile.iter().enumerate() {
                    u[(xi * c + ci) * o + o0..][..lanes].copy_from_slice(&row[..lanes]);
                }
            }
        }
        Winograd {
            u,
            o,
            c,
            packed: OnceLock::new(),
        }
    }

    /// The 16 matrices packed for the few-row kernel, packed on first use.
    fn packed(&self) -> Option<&[PackedLinear]> {
        let (o, c) = (self.o, self.c);
        self.packed
            .get_or_init(|| {
                let zero = vec![0f32; o];
                (0..16)
                    .map(|xi| PackedLinear::new(&self.u[xi * o * c..][..o * c], c, o, &zero))
                    .collect()
            })
            .as_deref()
    }

    /// Whether a batch of `n` maps of `h × w` has enough tiles for the transform to pay.
    pub(super) fn pays(n: usize, h: usize, w: usize) -> bool {
        n * h.div_ceil(2) * w.div_ceil(2) >= MIN_TILES
    }

    /// `out (N, O, H, W) += conv3x3(src (N, C, H, W))`, stride 1, zero padding 1.
    pub(super) fn accumulate(
        &self,
        src: &[f32],
        (n, h, w): (usize, usize, usize),
        out: &mut [f32],
        par: gemm::Parallelism,
    ) {
        let (o, c) = (self.o, self.c);
        assert_eq!(
            src.len(),
            n * c * h * w,
            "Winograd: input is not (N, C, H, W)"
        );
        assert_eq!(
            out.len(),
            n * o * h * w,
            "Winograd: output is not (N, O, H, W)"
        );
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        // Blocks of whole tile rows; a tile row of one image is `tw` columns of the products.
        let rows = n * th;
        let rows_per_block = rows_per_block(c + o, tw, rows);
        SCRATCH.with_borrow_mut(|scratch| {
            // The input channels last, then the block's transformed input and products.
            let cap = n * c * h * w + 16 * (c + o) * rows_per_block * tw;
            if scratch.len() < cap {
                scratch.resize(cap, 0.0);
            }
            let (xt, rest) = scratch.split_at_mut(n * c * h * w);
            transpose_images(src, c, h * w, xt);
            for r0 in (0..rows).step_by(rows_per_block) {
                let r1 = (r0 + rows_per_block).min(rows);
                let nb = (r1 - r0) * tw;
                let (v, m) = rest[..16 * (c + o) * nb].split_at_mut(16 * c * nb);
                transform_input_channels_last(xt, c, (h, w), (r0, r1), v);
                let thin = if nb <= thin_gemm::MAX_ROWS {
                    self.packed()
                } else {
                    None
                };
                match thin {
                    Some(packed) => each_of_16(m, par, |xi, mm| {
                        let vv = &v[xi * c * nb..][..c * nb];
                        packed[xi].forward_into(vv, nb, mm, false, false);
                    }),
                    None => self.products(v, nb, m, par),
                }
                transform_output(m, o, (h, w), (r0, r1), out);
            }
        });
    }

    /// The 16 products `M_ξ = U_ξ · V_ξ` of a block of `nb` tiles, from the tile-major
    /// `v[(ξ·nb + col)·C + c]` of [`transform_input_channels_last`] into the tile-major
    /// `m[(ξ·nb + col)·O + o]`.
    pub(super) fn products(&self, v: &[f32], nb: usize, m: &mut [f32], par: gemm::Parallelism) {
        let (o, c) = (self.o, self.c);
        assert_eq!(v.len(), 16 * c * nb, "Winograd: transformed input size");
        assert_eq!(m.len(), 16 * o * nb, "Winograd: products size");
        each_of_16(m, par, |xi, mm| {
            let (uu, vv) = (&self.u[xi * o * c..][..o * c], &v[xi * c * nb..][..c * nb]);
            // SAFETY: mm holds (nb, o) row-major, uu (o, c) column-major and vv (c, nb)
            // column-major (tile-major), each of exactly that length (the asserts above).
            unsafe { product_tile_major(mm, uu, vv, (o, nb, c), (c, 1), gemm::Parallelism::None) };
        });
    }

    /// The 16 transformed matrices, `u[(ξ·C + c)·O + o]` (each `U_ξ` (O, C) column-major).
    pub(super) fn matrices(&self) -> &[f32] {
        &self.u
    }
}

crate::multiversioned! {
/// `out (N, O, H, W) += Aᵀ M A` of every tile in tile rows `r0..r1`, clipped to the map
/// (odd sides). `m` is tile-major: `m[(ξ·nb + col)·O + o]`, so each step runs over the O
/// channels.
pub(super) fn transform_output(
    m: &[f32],
    o: usize,
    h_w: (usize, usize),
    r0_r1: (usize, usize),
    out: &mut [f32],
) {
    let (h, w) = h_w;
    let (r0, r1) = r0_r1;
    let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
    let nb = (r1 - r0) * tw;
    // Aᵀ along the rows (s0 = m0 + m1 + m2, s1 = m1 − m2 − m3, per column j), then A
    // along the columns: y[a][0] = s_a0 + s_a1 + s_a2, y[a][1] = s_a1 − s_a2 − s_a3.
    let mut s = vec![0f32; 8 * o];
    let mut y = vec![0f32; 4 * o];
    for row in r0..r1 {
        let (img, ty) = (row / th, row % th);
        for tx in 0..tw {
            let col = (row - r0) * tw + tx;
            let mk = |xi: usize| &m[(xi * nb + col) * o..][..o];
            for j in 0..4 {
                let (s0, s1) = s[2 * j * o..][..2 * o].split_at_mut(o);
                zip3_map(s0, mk(j), mk(4 + j), mk(8 + j), |a, b, c| a + b + c);
                zip3_map(s1, mk(4 + j), mk(8 + j), mk(12 + j), |a, b, c| a - b - c);
            }
            // s[(2·j + a)·O ..] holds s_a,j; y[(2·a + b)·O ..] output (2·ty + a, 2·tx + b).
            let sj = |a: usize, j: usize| &s[(2 * j + a) * o..][..o];
            for a in 0..2 {
                let (y0, y1) = y[2 * a * o..][..2 * o].split_at_mut(o);
                zip3_map(y0, sj(a, 0), sj(a, 1), sj(a, 2), |p, q, r| p + q + r);
                zip3_map(y1, sj(a, 1), sj(a, 2), sj(a, 3), |p, q, r| p - q - r);
            }
            let planes = &mut out[img * o * h * w..][..o * h * w];
            for (ab, ys) in y.chunks_exact(o).enumerate() {
                let (yy, xx) = (2 * ty + ab / 2, 2 * tx + ab % 2);
                if yy < h && xx < w {
                    let at = yy * w + xx;
                    for (plane, &v) in planes.chunks_exact_mut(h * w).zip(ys) {
                        plane[at] += v;
                    }
                }
            }
        }
    }
}
}

crate::multiversioned! {
/// `V = Bᵀ d B` of every tile in tile rows `r0..r1` (over the batch) of `xt` (N, H, W, C),
/// into the tile-major `v[(ξ·nb + col)·C + c]` (col = (row − r0)·tw + tx). Every step runs
/// along the C channels of one tile, contiguous in both, so the vectors are full whatever
/// the map's width (4 to 16 tiles per row at 96×128, where a row-wise form ran mostly in
/// remainders). The same additions in the same order as that form (kept in the tests), so
/// the same bits.
pub(super) fn transform_input_channels_last(
    xt: &[f32],
    c: usize,
    h_w: (usize, usize),
    r0_r1: (usize, usize),
    v: &mut [f32],
) {
    let (h, w) = h_w;
    let (r0, r1) = r0_r1;
    let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
    let nb = (r1 - r0) * tw;
    let zero = vec![0f32; c];
    // Bᵀ along the patch's rows: d[(4·i + j)·C + c] for patch column j.
    let mut d = vec![0f32; 16 * c];
    for row in r0..r1 {
        let (img, ty) = (row / th, row % th);
        for tx in 0..tw {
            let col = (row - r0) * tw + tx;
            let px = |i: usize, j: usize| -> &[f32] {
                let (y, x) = ((2 * ty + i).wrapping_sub(1), (2 * tx + j).wrapping_sub(1));
                if y < h && x < w {
                    &xt[((img * h + y) * w + x) * c..][..c]
                } else {
                    &zero
                }
            };
            for j in 0..4 {
                let (p0, p1, p2, p3) = (px(0, j), px(1, j), px(2, j), px(3, j));
                let (d0, rest) = d[j * c..].split_at_mut(4 * c);
                let (d1, rest) = rest.split_at_mut(4 * c);
                let (d2, d3) = rest.split_at_mut(4 * c);
                zip_map(&mut d0[..c], p0, p2, |a, b| a - b);
                zip_map(&mut d1[..c], p1, p2, |a, b| a + b);
                zip_map(&mut d2[..c], p2, p1, |a, b| a - b);
                zip_map(&mut d3[..c], p1, p3, |a, b| a - b);
            }
            for i in 0..4 {
                let q = |j: usize| &d[(4 * i + j) * c..][..c];
                let dst = |j: usize| ((4 * i + j) * nb + col) * c;
                zip_map(&mut v[dst(0)..][..c], q(0), q(2), |a, b| a - b);
                zip_map(&mut v[dst(1)..][..c], q(1), q(2), |a, b| a + b);
                zip_map(&mut v[dst(2)..][..c], q(2), q(1), |a, b| a - b);
                zip_map(&mut v[dst(3)..][..c], q(1), q(3), |a, b| a - b);
            }
        }
    }
}
}

/// Runs `f(ξ, part)` on each of the 16 equal parts of `dst`, one per Winograd product. With
/// several threads the 16 independent products are shared out, each on one thread: splitting
/// each small product across threads costs more than it gains (2.2× slower at 2×64×24×32
/// with two threads). Each part is computed alone, so the bits are the same either way.
pub(super) fn each_of_16(
    dst: &mut [f32],
    par: gemm::Parallelism,
    f: impl Fn(usize, &mut [f32]) + Sync,
) {
    let len = dst.len() / 16;
    debug_assert_eq!(len * 16, dst.len());
    match par {
        gemm::Parallelism::Rayon(n) if n > 1 => dst
            .par_chunks_exact_mut(len)
            .enumerate()
            .for_each(|(xi, part)| f(xi, part)),
        _ => dst
            .chunks_exact_mut(len)
            .enumerate()
            .for_each(|(xi, part)| f(xi, part)),
    }
}

/// Kernels transformed together by [`Winograd::new`].
const LANES: usize = 64;

/// `u = G g Gᵀ` of LANES 3×3 kernels given tap-major (`taps[3·r + col][lane]`), the 16
/// values of each in order ξ = 4·i + j: `G g` combines the kernel rows (4 × 3), `(G g) Gᵀ`
/// then its columns, each as `(t0, ½(t0 + t1 + t2), ½(t0 − t1 + t2), t2)`.
fn kernel_tiles(taps: &[[f32; LANES]; 9], u: &mut [[f32; LANES]; 16]) {
    let combine =
        |t0: &[f32; LANES], t1: &[f32; LANES], t2: &[f32; LANES], out: &mut [[f32; LANES]]| {
            for l in 0..LANES {
                let (a, b, c) = (t0[l], t1[l], t2[l]);
                out[0][l] = a;
                out[1][l] = 0.5 * (a + b + c);
                out[2][l] = 0.5 * (a - b + c);
                out[3][l] = c;
            }
        };
    // gg[col][i]: combined row i of kernel column col.
    let mut gg = [[[0f32; LANES]; 4]; 3];
    for (col, g) in gg.iter_mut().enumerate() {
        combine(&taps[col], &taps[3 + col], &taps[6 + col], g);
    }
    for i in 0..4 {
        combine(&gg[0][i], &gg[1][i], &gg[2][i], &mut u[4 * i..][..4]);
    }
}

/// `dst[i] = f(a[i], b[i])`.
#[inline]
pub(super) fn zip_map(dst: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    for ((d, &x), &y) in dst.iter_mut().zip(a).zip(b) {
        *d = f(x, y);
    }
}

/// `dst[i] = f(a[i], b[i], c[i])`.
#[inline]
pub(super) fn zip3_map(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    c: &[f32],
    f: impl Fn(f32, f32, f32) -> f32,
) {
    for (((d, &x), &y), &z) in dst.iter_mut().zip(a).zip(b).zip(c) {
        *d = f(x, y, z);
    }
}

/// Tile rows per block: blocks that stay in L2, but at least [`MIN_COLS`] columns per product
/// (the 16 transformed weight matrices are packed again for every block).
fn rows_per_block(channels: usize, tw: usize, rows: usize) -> usize {
    (BLOCK_ELEMS / (16 * channels * tw))
        .max(MIN_COLS.div_ceil(tw))
        .clamp(1, rows)
}

/// `dst = lhs (m, k) · rhs (k, n)` stored transposed, as (n, m) row-major, so that gemm's
/// register tiles run along `m` (the output channels: multiples of 64 in ResNet18) however
/// few the tiles `n` are. `lhs` is column-major, `rhs` has column and row strides
/// `rhs_cs`, `rhs_rs` (row-major: (1, n); column-major: (k, 1)).
///
/// # Safety
/// `dst` must hold `m·n` elements, `lhs` `m·k`, `rhs` `k·n`.
unsafe fn product_tile_major(
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    (m, n, k): (usize, usize, usize),
    (rhs_cs, rhs_rs): (usize, usize),
    par: gemm::Parallelism,
) {
    debug_assert!(dst.len() >= m * n && lhs.len() >= m * k && rhs.len() >= k * n);
    gemm::gemm(
        m,
        n,
        k,
        dst.as_mut_ptr(),
        m as isize,
        1,
        false,
        lhs.as_ptr(),
        m as isize,
        1,
        rhs.as_ptr(),
        rhs_cs as isize,
        rhs_rs as isize,
        0.0,
        1.0,
        false,
        false,
        false,
        par,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::max_abs_diff;
    use candle_core::{Device, Tensor};

    /// The row-wise form of [`transform_input_channels_last`] (the form both paths used
    /// before the channels-last one), kept as the reference it must equal bit for bit:
    /// `V = Bᵀ d B` of every tile in tile rows `r0..r1` (over the batch) of `src` (N, C, H, W),
    /// into `v[(ξ·C + c)·nb + col]` with col = (row − r0)·tw + tx.
    ///
    /// Tile tx reads padded columns 2·tx .. 2·tx + 3 of its four input rows (padded column x
    /// is input column x − 1). Each padded row is split into its even and odd columns, so
    /// those four are `e[tx], od[tx], e[tx + 1], od[tx + 1]` and every step below is an
    /// element-wise operation on contiguous slices.
    fn transform_input(
        src: &[f32],
        c: usize,
        h_w: (usize, usize),
        r0_r1: (usize, usize),
        v: &mut [f32],
    ) {
        let (h, w) = h_w;
        let (r0, r1) = r0_r1;
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        let nb = (r1 - r0) * tw;
        let n1 = tw + 1;
        // Rows 0..4 of the patch, even columns then odd columns: pad[(2·i + parity)·n1 ..].
        let mut pad = vec![0f32; 8 * n1];
        // Bᵀ applied along the rows, same layout.
        let mut d = vec![0f32; 8 * n1];
        for row in r0..r1 {
            let (img, ty) = (row / th, row % th);
            let col0 = (row - r0) * tw;
            for ci in 0..c {
                let plane = &src[(img * c + ci) * h * w..][..h * w];
                for (i, eo) in pad.chunks_exact_mut(2 * n1).enumerate() {
                    eo.fill(0.0);
                    let y = (2 * ty + i).wrapping_sub(1);
                    if y < h {
                        let (even, odd) = eo.split_at_mut(n1);
                        split_padded_row(&plane[y * w..][..w], even, odd);
                    }
                }
                // Bᵀ along the rows: d0 = p0 − p2, d1 = p1 + p2, d2 = p2 − p1, d3 = p1 − p3.
                let p = |i: usize| &pad[2 * i * n1..][..2 * n1];
                let (d0, rest) = d.split_at_mut(2 * n1);
                let (d1, rest) = rest.split_at_mut(2 * n1);
                let (d2, d3) = rest.split_at_mut(2 * n1);
                zip_map(d0, p(0), p(2), |a, b| a - b);
                zip_map(d1, p(1), p(2), |a, b| a + b);
                zip_map(d2, p(2), p(1), |a, b| a - b);
                zip_map(d3, p(1), p(3), |a, b| a - b);
                // B along the columns: q0 − q2, q1 + q2, q2 − q1, q1 − q3.
                for i in 0..4 {
                    let (e, od) = d[2 * i * n1..][..2 * n1].split_at(n1);
                    let dst = |j: usize| ((4 * i + j) * c + ci) * nb + col0;
                    let (e0, e1, o0, o1) = (&e[..tw], &e[1..], &od[..tw], &od[1..]);
                    zip_map(&mut v[dst(0)..][..tw], e0, e1, |a, b| a - b);
                    zip_map(&mut v[dst(1)..][..tw], o0, e1, |a, b| a + b);
                    zip_map(&mut v[dst(2)..][..tw], e1, o0, |a, b| a - b);
                    zip_map(&mut v[dst(3)..][..tw], o0, o1, |a, b| a - b);
                }
            }
        }
    }

    /// Splits a row of `w` inputs, zero-padded by one on the left (and right), into its even and
    /// odd padded columns: `even[t]` = input column 2·t − 1, `odd[t]` = input column 2·t (zero
    /// outside the row). Both have ⌈w/2⌉ + 1 elements and arrive zeroed.
    fn split_padded_row(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
        let pairs = row.chunks_exact(2);
        if let &[last] = pairs.remainder() {
            odd[row.len() / 2] = last;
        }
        for ((o, e), pair) in odd.iter_mut().zip(&mut even[1..]).zip(pairs) {
            *o = pair[0];
            *e = pair[1];
        }
    }

    /// `base + conv3x3(x, k)` through the Winograd path, as a tensor of `base`'s shape.
    fn winograd_conv(x: &Tensor, k: &Tensor, base: &Tensor, par: gemm::Parallelism) -> Tensor {
        let ((n, c, h, w), (o, ..)) = (x.dims4().unwrap(), k.dims4().unwrap());
        let wg = Winograd::new(&k.flatten_all().unwrap().to_vec1().unwrap(), o, c);
        let src = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut out = base.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        wg.accumulate(&src, (n, h, w), &mut out, par);
        Tensor::from_vec(out, base.dims(), base.device()).unwrap()
    }

    /// The direct convolution (candle's conv2d, padding 1) of random data, against the
    /// Winograd path, on even and odd sides, one and several images, blocks of one tile row
    /// and of many.
    #[test]
    fn equals_the_direct_convolution_on_even_and_odd_maps() {
        let dev = Device::Cpu;
        for (n, c, o, h, w) in [
            (1, 3, 4, 2, 2),
            (1, 5, 6, 1, 1),
            (2, 5, 6, 7, 9),
            (3, 4, 2, 8, 6),
            (1, 6, 5, 1, 7),
            (2, 64, 64, 24, 32),
            (1, 300, 260, 9, 11),
        ] {
            let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
            let k = Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev).unwrap();
            let base = Tensor::randn(0f32, 1.0, (n, o, h, w), &dev).unwrap();
            let want = (x.conv2d(&k, 1, 1, 1, 1).unwrap() + &base).unwrap();
            let got = winograd_conv(&x, &k, &base, gemm::Parallelism::None);
            let worst = max_abs_diff(&got, &want);
            // Sums of c·9 unit-variance products: rounding grows like √(c·9)·ε·|terms|.
            let scale = (c * 9) as f32;
            assert!(worst < 2e-6 * scale, "{n}×{c}→{o} {h}×{w}: max |Δ| {worst}");
        }
    }

    /// Few tiles (30, with 300 channels: two depth slices of the packed kernel, and 260
    /// outputs: a partial last panel) take the packed few-row products; a batch with more
    /// tiles than that kernel takes keeps gemm and packs nothing. Both give the direct result.
    #[test]
    fn few_tiles_take_the_packed_products_and_many_do_not() {
        use crate::policy::kernels::simd::{detected, Level};
        let dev = Device::Cpu;
        for (n, c, o, h, w, packs) in [(1, 300, 260, 9, 11, true), (2, 8, 20, 24, 32, false)] {
            let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
            let k = Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev).unwrap();
            let want = x.conv2d(&k, 1, 1, 1, 1).unwrap();
            let wg = Winograd::new(&k.flatten_all().unwrap().to_vec1().unwrap(), o, c);
            let src = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let mut out = vec![0f32; n * o * h * w];
            wg.accumulate(&src, (n, h, w), &mut out, gemm::Parallelism::None);
            let got = Tensor::from_vec(out, want.dims(), &dev).unwrap();
            let worst = max_abs_diff(&got, &want);
            assert!(worst < 2e-6 * (c * 9) as f32, "{c}→{o}: max |Δ| {worst}");
            let packed = wg.packed.get().is_some_and(|p| p.is_some());
            assert_eq!(packed, packs && detected() >= Level::Avx2, "{c}→{o}");
        }
    }

    #[test]
    fn several_row_blocks_give_the_direct_result() {
        // Enough tile rows that they are split into three blocks, the last one partial.
        let (n, c, o, h, w) = (2, 64, 48, 29usize, 40usize);
        let rows = n * h.div_ceil(2);
        let per = rows_per_block(c + o, w.div_ceil(2), rows);
        assert!(
            rows > 2 * per && rows % per != 0,
            "{rows} rows, {per} per block"
        );
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev).unwrap();
        let want = x.conv2d(&k, 1, 1, 1, 1).unwrap();
        let zero = want.zeros_like().unwrap();
        let worst = max_abs_diff(
            &winograd_conv(&x, &k, &zero, gemm::Parallelism::None),
            &want,
        );
        assert!(worst < 2e-6 * (c * 9) as f32, "max |Δ| {worst}");
    }

    #[test]
    fn several_threads_give_the_same_bits_as_one() {
        let (n, c, o, h, w) = (2, 16, 24, 13, 18);
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev).unwrap();
        let zero = Tensor::zeros((n, o, h, w), candle_core::DType::F32, &dev).unwrap();
        let bits = |par| {
            let t = winograd_conv(&x, &k, &zero, par);
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        let one = bits(gemm::Parallelism::None);
        assert_eq!(one, bits(gemm::Parallelism::Rayon(2)));
        assert!(one.iter().any(|&v| v != 0.0));
    }

    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        use crate::policy::kernels::simd::{capped, current, Level};
        let (n, c, o, h, w) = (2, 5, 7, 11, 34);
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev).unwrap();
        let zero = Tensor::zeros((n, o, h, w), candle_core::DType::F32, &dev).unwrap();
        let bits = |level| {
            capped(level, || {
                assert!(current() <= level);
                let t = winograd_conv(&x, &k, &zero, gemm::Parallelism::None);
                t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
            })
        };
        let base = bits(Level::Baseline);
        assert!(base.iter().any(|&v| v != 0.0));
        assert_eq!(base, bits(Level::Avx2));
        assert_eq!(base, bits(Level::Avx512));
    }

    /// The channels-last input transform (inference) gives the bits of the row-wise one
    /// (training), in its tile-major layout, on odd and even sides and a partial block of
    /// tile rows.
    #[test]
    fn the_channels_last_transform_equals_the_row_wise_one() {
        let (n, c, h, w) = (2usize, 5usize, 7usize, 10usize);
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        let src: Vec<f32> = (0..n * c * h * w)
            .map(|i| ((i * 7919) % 1000) as f32 / 250.0 - 2.0)
            .collect();
        let mut xt = vec![0f32; src.len()];
        transpose_images(&src, c, h * w, &mut xt);
        assert_eq!(
            xt[((h + 2) * w + 3) * c + 4],
            src[((c + 4) * h + 2) * w + 3]
        );
        for (r0, r1) in [(0, n * th), (1, th + 2)] {
            let nb = (r1 - r0) * tw;
            let (mut rows, mut tiles) = (vec![0f32; 16 * c * nb], vec![0f32; 16 * c * nb]);
            transform_input(&src, c, (h, w), (r0, r1), &mut rows);
            transform_input_channels_last(&xt, c, (h, w), (r0, r1), &mut tiles);
            for xi in 0..16 {
                for ci in 0..c {
                    for col in 0..nb {
                        let (a, b) = (
                            rows[(xi * c + ci) * nb + col],
                            tiles[(xi * nb + col) * c + ci],
                        );
                        assert_eq!(a.to_bits(), b.to_bits(), "ξ {xi}, channel {ci}, tile {col}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_transform_pays_only_with_enough_tiles() {
        // ResNet18 at 96×128, two cameras: layer 3 (6×8) yes, layer 4 (3×4) no.
        assert!(Winograd::pays(2, 6, 8));
        assert!(!Winograd::pays(2, 3, 4));
        assert!(Winograd::pays(1, 8, 8));
        assert!(!Winograd::pays(1, 6, 7));
    }
}
