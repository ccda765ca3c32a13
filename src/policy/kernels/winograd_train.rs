//! Winograd F(2×2, 3×3) for the *trainable* 3×3 / stride 1 / padding 1 convolutions of the
//! backbones ([`super::fused_conv::conv_affine_act`]): the forward pass, which keeps the
//! transformed input, and both gradients, computed in the Winograd domain.
//!
//! With `V_ξ = (Bᵀ d B)_ξ` (C, T) over the T output tiles of the batch, `U_ξ = (G g Gᵀ)_ξ`
//! (O, C) and `M_ξ = U_ξ · V_ξ`, the output is `Y = Aᵀ M A` per tile ([`super::winograd`]).
//! Every step is linear, so the backward pass runs the same steps transposed:
//!
//! - `dM_ξ = (A dY Aᵀ)_ξ` per tile (O, T), from the output gradient;
//! - weight: `dU_ξ = dM_ξ · V_ξᵀ` (O, C), then `dg = Gᵀ dU G` per channel pair;
//! - input: `dV_ξ = U_ξᵀ · dM_ξ` (C, T), then `B dV Bᵀ` per tile, added back onto the 4×4
//!   input patch the tile read (neighbouring patches overlap by two rows or columns).
//!
//! Each of the three products is 16 matrix products of 16 multiply-adds per channel pair and
//! tile, where im2col needs 36, and no column matrix (9× the input) is written or scattered
//! back. The transformed input kept for the weight gradient is 4× the input, not 9×.
//!
//! `V`, `M`, `dM` and `dV` are stored tile-major (`[(ξ·T + t)·C + c]`), and every transform
//! runs channels last, along the C (or O) channels of one tile: full vectors whatever the
//! map's width. The maps are laid out channels last before a transform and back after one.

use super::buffers::Buffer;
use super::gemm::gemm_strided;
use super::gemm::parallelism;
use super::transpose::transpose_images;
use super::winograd::{
    each_of_16, transform_input_channels_last, transform_output, zip3_map, zip_map, Winograd,
};

/// Sizes of one call: `n` images of `c` channels, `h × w`, into `o` channels.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sizes {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
}

impl Sizes {
    fn tile_rows(&self) -> usize {
        self.n * self.h.div_ceil(2)
    }

    fn tiles_per_row(&self) -> usize {
        self.w.div_ceil(2)
    }

    /// Output tiles of the batch.
    fn tiles(&self) -> usize {
        self.tile_rows() * self.tiles_per_row()
    }
}

/// `out (N, O, H, W) += conv3x3(x)` with the kernel `wg`; returns the transformed input
/// `v[(ξ·T + t)·C + c]` for [`grad_weight`].
pub(super) fn forward(x: &[f32], wg: &Winograd, s: Sizes, out: &mut [f32]) -> Buffer {
    assert_eq!(x.len(), s.n * s.c * s.h * s.w, "Winograd: input size");
    assert_eq!(out.len(), s.n * s.o * s.h * s.w, "Winograd: output size");
    let v = transformed_input(x, s);
    // The products write every element.
    let mut m = Buffer::for_overwrite(16 * s.tiles() * s.o);
    wg.products(&v, s.tiles(), &mut m, parallelism());
    transform_output(&m, s.o, (s.h, s.w), (0, s.tile_rows()), out);
    v
}

/// The transformed input of the whole batch `x` (N, C, H, W), tile-major:
/// `v[(ξ·T + t)·C + c]`.
pub(super) fn transformed_input(x: &[f32], s: Sizes) -> Buffer {
    // Both are written in full.
    let mut xt = Buffer::for_overwrite(x.len());
    transpose_images(x, s.c, s.h * s.w, &mut xt);
    let mut v = Buffer::for_overwrite(16 * s.c * s.tiles());
    transform_input_channels_last(&xt, s.c, (s.h, s.w), (0, s.tile_rows()), &mut v);
    v
}

crate::multiversioned! {
/// `dM = A dY Aᵀ` of every output tile, tile-major `dm[(ξ·T + t)·O + o]`, from the output
/// gradient `gy` (N, O, H, W), laid out channels last first so that every step runs along
/// the O channels of one tile. The outputs past an odd side do not exist: they read zeros.
///
/// With `A = [[1, 0], [1, 1], [1, −1], [0, −1]]` and the tile's output rows `g0`, `g1`:
/// along the columns `r_a = (g_a0, g_a0 + g_a1, g_a0 − g_a1, −g_a1)`, then along the rows
/// `(r_0, r_0 + r_1, r_0 − r_1, −r_1)`.
pub(super) fn transform_grad(gy: &[f32], s: Sizes) -> Buffer {
    let (o, h, w) = (s.o, s.h, s.w);
    assert_eq!(gy.len(), s.n * o * h * w, "Winograd: gradient size");
    let (th, tw, t) = (h.div_ceil(2), s.tiles_per_row(), s.tiles());
    // Both are written in full.
    let mut gt = Buffer::for_overwrite(gy.len());
    transpose_images(gy, o, h * w, &mut gt);
    let mut dm = Buffer::for_overwrite(16 * o * t);
    let zero = vec![0f32; o];
    // r[(4·a + j)·O ..]: output row a combined along the columns, for tile column j.
    let mut r = vec![0f32; 8 * o];
    for row in 0..s.tile_rows() {
        let (img, ty) = (row / th, row % th);
        for tx in 0..tw {
            let col = row * tw + tx;
            let px = |a: usize, b: usize| -> &[f32] {
                let (y, x) = (2 * ty + a, 2 * tx + b);
                if y < h && x < w {
                    &gt[((img * h + y) * w + x) * o..][..o]
                } else {
                    &zero
                }
            };
            for a in 0..2 {
                let (g0, g1) = (px(a, 0), px(a, 1));
                let (r0, rest) = r[4 * a * o..][..4 * o].split_at_mut(o);
                let (r1, rest) = rest.split_at_mut(o);
                let (r2, r3) = rest.split_at_mut(o);
                r0.copy_from_slice(g0);
                zip_map(r1, g0, g1, |p, q| p + q);
                zip_map(r2, g0, g1, |p, q| p - q);
                zip_map(r3, g1, g1, |_, q| -q);
            }
            for j in 0..4 {
                let (ra0, ra1) = (&r[j * o..][..o], &r[(4 + j) * o..][..o]);
                let dst = |i: usize| ((4 * i + j) * t + col) * o;
                dm[dst(0)..][..o].copy_from_slice(ra0);
                zip_map(&mut dm[dst(1)..][..o], ra0, ra1, |p, q| p + q);
                zip_map(&mut dm[dst(2)..][..o], ra0, ra1, |p, q| p - q);
                zip_map(&mut dm[dst(3)..][..o], ra1, ra1, |_, q| -q);
            }
        }
    }
    dm
}
}

/// The kernel gradient (O, C, 3, 3) from `dm` ([`transform_grad`]) and the forward pass's
/// transformed input `v` (both tile-major): `dU_ξ = dM_ξ · V_ξᵀ`, then `Gᵀ dU G` per channel
/// pair.
pub(super) fn grad_weight(dm: &[f32], v: &[f32], s: Sizes) -> Vec<f32> {
    let (o, c, t) = (s.o, s.c, s.tiles());
    assert_eq!(dm.len(), 16 * o * t, "Winograd: dM size");
    assert_eq!(v.len(), 16 * c * t, "Winograd: V size");
    // Each product overwrites its (o, c) matrix.
    let mut du = Buffer::for_overwrite(16 * o * c);
    each_of_16(&mut du, parallelism(), |xi, d| {
        // d (o, c) = dM_ξ (o, t) · V_ξᵀ (t, c); both are stored tile-major, (t, o) and (t, c)
        // row-major, so dM_ξ is read with unit row stride.
        gemm_strided(
            (o, c, t),
            (d, c),
            (&dm[xi * o * t..][..o * t], 1, o),
            (&v[xi * c * t..][..c * t], c, 1),
            false,
            gemm::Parallelism::None,
        );
    });
    // Gᵀ X G with G = [[1, 0, 0], [½, ½, ½], [½, −½, ½], [0, 0, 1]]: along each axis,
    // (x0 + ½(x1 + x2), ½(x1 − x2), ½(x1 + x2) + x3), across LANES channel pairs at a time
    // (each ξ plane of du is contiguous over the pairs o·C + c).
    const LANES: usize = 64;
    let fold = |x0: &[f32], x1: &[f32], x2: &[f32], x3: &[f32], out: &mut [[f32; LANES]; 3]| {
        for l in 0..x0.len() {
            let (p, q) = (0.5 * (x1[l] + x2[l]), 0.5 * (x1[l] - x2[l]));
            out[0][l] = x0[l] + p;
            out[1][l] = q;
            out[2][l] = p + x3[l];
        }
    };
    let pairs = o * c;
    let mut dw = vec![0f32; pairs * 9];
    // rows[j][r]: kernel row r folded, for column j of the 4 × 4 tile.
    let mut rows = [[[0f32; LANES]; 3]; 4];
    let mut k = [[0f32; LANES]; 3];
    for p0 in (0..pairs).step_by(LANES) {
        let lanes = LANES.min(pairs - p0);
        let plane = |xi: usize| &du[xi * pairs + p0..][..lanes];
        for (j, r) in rows.iter_mut().enumerate() {
            fold(plane(j), plane(4 + j), plane(8 + j), plane(12 + j), r);
        }
        for r in 0..3 {
            let (c0, c1, c2, c3) = (&rows[0][r], &rows[1][r], &rows[2][r], &rows[3][r]);
            fold(
                &c0[..lanes],
                &c1[..lanes],
                &c2[..lanes],
                &c3[..lanes],
                &mut k,
            );
            for (l, kernel) in dw[p0 * 9..][..lanes * 9].chunks_exact_mut(9).enumerate() {
                for (s, v) in k.iter().enumerate() {
                    kernel[3 * r + s] = v[l];
                }
            }
        }
    }
    dw
}

/// The input gradient (N, C, H, W) from `dm` ([`transform_grad`]) and the kernel `wg`:
/// `dV_ξ = U_ξᵀ · dM_ξ`, then each tile's `B dV Bᵀ` added onto the patch it read.
pub(super) fn grad_input(dm: &[f32], wg: &Winograd, s: Sizes) -> Vec<f32> {
    let (o, c, t) = (s.o, s.c, s.tiles());
    assert_eq!(dm.len(), 16 * o * t, "Winograd: dM size");
    let u = wg.matrices();
    // Each product overwrites its (t, c) matrix.
    let mut dv = Buffer::for_overwrite(16 * c * t);
    each_of_16(&mut dv, parallelism(), |xi, d| {
        // d (t, c) = dM_ξᵀ (t, o) · U_ξ (o, c), tile-major like V: dM_ξ is stored (t, o)
        // row-major, U_ξ (o, c) column-major.
        gemm_strided(
            (t, c, o),
            (d, c),
            (&dm[xi * o * t..][..o * t], o, 1),
            (&u[xi * o * c..][..o * c], 1, o),
            false,
            gemm::Parallelism::None,
        );
    });
    let mut dx = vec![0f32; s.n * c * s.h * s.w];
    transform_input_adjoint(&dv, s, &mut dx);
    dx
}

/// `dx (N, C, H, W) = Σ B dV Bᵀ` over the tiles, each onto the 4×4 patch (padded rows 2·ty ..
/// 2·ty + 3, columns 2·tx .. 2·tx + 3) that [`transform_input_channels_last`] read; the
/// padding's share is dropped. `dv` is tile-major, `dv[(ξ·T + t)·C + c]`; the sum is taken
/// channels last, along the C channels of each tile, then laid out as (N, C, H, W).
///
/// The steps of the input transform transposed, in reverse order: its column step
/// `(q0 − q2, q1 + q2, q2 − q1, q1 − q3)` gives `(v0, v1 − v2 + v3, v1 + v2 − v0, −v3)`,
/// then its row step `(p0 − p2, p1 + p2, p2 − p1, p1 − p3)` the same combination of rows.
fn transform_input_adjoint(dv: &[f32], s: Sizes, dx: &mut [f32]) {
    let (c, h, w) = (s.c, s.h, s.w);
    assert_eq!(dv.len(), 16 * c * s.tiles(), "Winograd: dV size");
    assert_eq!(dx.len(), s.n * c * h * w, "Winograd: input gradient size");
    let mut dxt = Buffer::zeroed(dx.len());
    adjoint_channels_last(dv, s, &mut dxt);
    transpose_images(&dxt, h * w, c, dx);
}

crate::multiversioned! {
/// `dxt (N, H, W, C) += B dV Bᵀ` of every tile ([`transform_input_adjoint`]).
fn adjoint_channels_last(dv: &[f32], s: Sizes, dxt: &mut [f32]) {
    let (c, h, w) = (s.c, s.h, s.w);
    let (th, tw, t) = (h.div_ceil(2), s.tiles_per_row(), s.tiles());
    // dd[(4·i + j)·C ..]: the gradient of the row step's output at patch row i, column j.
    let mut dd = vec![0f32; 16 * c];
    for row in 0..s.tile_rows() {
        let (img, ty) = (row / th, row % th);
        for tx in 0..tw {
            let col = row * tw + tx;
            for i in 0..4 {
                let v = |j: usize| &dv[((4 * i + j) * t + col) * c..][..c];
                let (v0, v1, v2, v3) = (v(0), v(1), v(2), v(3));
                let (d0, rest) = dd[4 * i * c..][..4 * c].split_at_mut(c);
                let (d1, rest) = rest.split_at_mut(c);
                let (d2, d3) = rest.split_at_mut(c);
                d0.copy_from_slice(v0);
                zip3_map(d1, v1, v2, v3, |a, b, q| a - b + q);
                zip3_map(d2, v1, v2, v0, |a, b, q| a + b - q);
                zip_map(d3, v3, v3, |_, q| -q);
            }
            // Patch pixel (i, j) is input pixel (2·ty + i − 1, 2·tx + j − 1).
            for j in 0..4 {
                let x = (2 * tx + j).wrapping_sub(1);
                if x >= w {
                    continue;
                }
                let q = |i: usize| &dd[(4 * i + j) * c..][..c];
                for i in 0..4 {
                    let y = (2 * ty + i).wrapping_sub(1);
                    if y >= h {
                        continue;
                    }
                    let dst = &mut dxt[((img * h + y) * w + x) * c..][..c];
                    match i {
                        0 => dst.iter_mut().zip(q(0)).for_each(|(d, &a)| *d += a),
                        1 => add_combination(dst, q(1), q(2), q(3), |a, b, e| a - b + e),
                        2 => add_combination(dst, q(1), q(2), q(0), |a, b, e| a + b - e),
                        _ => dst.iter_mut().zip(q(3)).for_each(|(d, &a)| *d -= a),
                    }
                }
            }
        }
    }
}
}

/// `dst[i] += f(a[i], b[i], e[i])`.
#[inline]
fn add_combination(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    e: &[f32],
    f: impl Fn(f32, f32, f32) -> f32,
) {
    for (((d, &x), &y), &z) in dst.iter_mut().zip(a).zip(b).zip(e) {
        *d += f(x, y, z);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(len: usize, seed: u64) -> Vec<f32> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
    }

    const SIZES: [Sizes; 4] = [
        Sizes {
            n: 1,
            c: 1,
            h: 2,
            w: 2,
            o: 1,
        },
        Sizes {
            n: 2,
            c: 3,
            h: 7,
            w: 9,
            o: 4,
        },
        Sizes {
            n: 1,
            c: 2,
            h: 1,
            w: 5,
            o: 3,
        },
        Sizes {
            n: 3,
            c: 5,
            h: 6,
            w: 4,
            o: 2,
        },
    ];

    /// ⟨T x, y⟩ = ⟨x, Tᵀ y⟩ for the input transform and its adjoint, on even and odd sides:
    /// the input gradient's transform is exactly the transposed forward one.
    #[test]
    fn the_input_adjoint_is_the_transposed_input_transform() {
        for (i, s) in SIZES.into_iter().enumerate() {
            let x = random(s.n * s.c * s.h * s.w, i as u64);
            let dv = random(16 * s.c * s.tiles(), 100 + i as u64);
            let mut back = vec![0f32; x.len()];
            transform_input_adjoint(&dv, s, &mut back);
            let (lhs, rhs) = (dot(&transformed_input(&x, s), &dv), dot(&x, &back));
            assert!(
                (lhs - rhs).abs() < 1e-4 * (1.0 + lhs.abs()),
                "{s:?}: {lhs} vs {rhs}"
            );
        }
    }

    /// The same for the output transform and the gradient transform.
    #[test]
    fn the_gradient_transform_is_the_transposed_output_transform() {
        for (i, s) in SIZES.into_iter().enumerate() {
            let t = s.tiles();
            // Both are tile-major: m[(ξ·T + t)·O + o], dm the same.
            let m = random(16 * t * s.o, i as u64);
            let gy = random(s.n * s.o * s.h * s.w, 200 + i as u64);
            let mut y = vec![0f32; gy.len()];
            transform_output(&m, s.o, (s.h, s.w), (0, s.tile_rows()), &mut y);
            let dm = transform_grad(&gy, s);
            let mut paired = 0f64;
            for xi in 0..16 {
                for tt in 0..t {
                    for o in 0..s.o {
                        paired +=
                            m[(xi * t + tt) * s.o + o] as f64 * dm[(xi * t + tt) * s.o + o] as f64;
                    }
                }
            }
            let lhs = dot(&y, &gy);
            assert!(
                (lhs - paired).abs() < 1e-4 * (1.0 + lhs.abs()),
                "{s:?}: {lhs} vs {paired}"
            );
        }
    }

    /// The kernel fold `Gᵀ dU G` is the adjoint of `U = G g Gᵀ`: ⟨U(g), dU⟩ = ⟨g, fold(dU)⟩,
    /// with dU = dM · Vᵀ reduced to one tile whose V is the unit matrix.
    #[test]
    fn the_kernel_gradient_fold_is_the_transposed_kernel_transform() {
        let (o, c) = (3, 2);
        let g = random(o * c * 9, 7);
        let u = Winograd::new(&g, o, c);
        // One tile (T = 1) per channel, V_ξ[c, 0] = 1 for c = 0 only: dU_ξ[o, c] = dM_ξ[o].
        let s = Sizes {
            n: 1,
            c,
            h: 2,
            w: 2,
            o,
        };
        let dm = random(16 * o, 8);
        let mut v = vec![0f32; 16 * c];
        for xi in 0..16 {
            v[xi * c] = 1.0;
        }
        let dg = grad_weight(&dm, &v, s);
        // ⟨U, dU⟩ with dU_ξ[o, 0] = dm[ξ·O + o] and 0 for c = 1.
        let um = u.matrices();
        let mut lhs = 0f64;
        for xi in 0..16 {
            for oc in 0..o {
                lhs += um[(xi * c) * o + oc] as f64 * dm[xi * o + oc] as f64;
            }
        }
        let rhs: f64 = (0..o)
            .map(|oc| dot(&g[oc * c * 9..][..9], &dg[oc * c * 9..][..9]))
            .sum();
        assert!(
            (lhs - rhs).abs() < 1e-5 * (1.0 + lhs.abs()),
            "{lhs} vs {rhs}"
        );
        // Channel 1 saw no input: its gradient is zero.
        assert!((0..o).all(|oc| dg[(oc * c + 1) * 9..][..9].iter().all(|&d| d == 0.0)));
    }
}
