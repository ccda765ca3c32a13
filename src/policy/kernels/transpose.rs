//! Transposes of the images around the Winograd transforms and the few-pixel convolutions:
//! channels first `(C, H·W)` to channels last `(H·W, C)` and back. Pure data movement, so
//! every path gives the same bits; on AVX2 CPUs the whole 8 × 8 blocks go through registers.

use rayon::prelude::*;

use super::cpu_f32::share_out;
use super::simd::{self, Level};

/// `dst (N, cols, rows) = src (N, rows, cols)`: each of the N images transposed, the images
/// shared out over the threads when there are several.
pub(super) fn transpose_images(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    let size = rows * cols;
    if size == 0 {
        return;
    }
    assert!(
        src.len().is_multiple_of(size) && dst.len() == src.len(),
        "transpose: {} and {} elements are not whole {rows} × {cols} images",
        src.len(),
        dst.len()
    );
    if src.len() >= 2 * size && share_out(src.len()) {
        src.par_chunks_exact(size)
            .zip(dst.par_chunks_exact_mut(size))
            .for_each(|(img, out)| transpose_image(img, rows, cols, out));
    } else {
        src.chunks_exact(size)
            .zip(dst.chunks_exact_mut(size))
            .for_each(|(img, out)| transpose_image(img, rows, cols, out));
    }
}

/// `out (cols, rows) = img (rows, cols)`.
fn transpose_image(img: &[f32], rows: usize, cols: usize, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if simd::current() >= Level::Avx2 {
        let (r8, c8) = (rows / 8 * 8, cols / 8 * 8);
        // SAFETY: the CPU has AVX2 (checked above); img and out hold rows·cols elements
        // (`transpose_images`), and the kernel reads and writes only the whole 8 × 8 blocks
        // inside rows r8 × cols c8.
        unsafe { blocks_avx2(img, rows, cols, out, r8, c8) };
        // The right edge (rows 0..r8, columns c8..) and the bottom one (rows r8..).
        transpose_part(img, rows, cols, out, (0, r8), (c8, cols));
        transpose_part(img, rows, cols, out, (r8, rows), (0, cols));
        return;
    }
    transpose_part(img, rows, cols, out, (0, rows), (0, cols));
}

/// Rows `r0..r1` × columns `p0..p1` of `img (rows, cols)` into `out (cols, rows)`, in 16 × 16
/// blocks, each read and written line by line.
fn transpose_part(
    img: &[f32],
    rows: usize,
    cols: usize,
    out: &mut [f32],
    (r_lo, r_hi): (usize, usize),
    (p_lo, p_hi): (usize, usize),
) {
    const B: usize = 16;
    for p0 in (p_lo..p_hi).step_by(B) {
        let p1 = (p0 + B).min(p_hi);
        for r0 in (r_lo..r_hi).step_by(B) {
            let r1 = (r0 + B).min(r_hi);
            for r in r0..r1 {
                let line = &img[r * cols..][p0..p1];
                for (p, &x) in (p0..p1).zip(line) {
                    out[p * rows + r] = x;
                }
            }
        }
    }
}

/// The whole 8 × 8 blocks of rows `0..r8` × columns `0..c8`, two column blocks (a cache
/// line of each input row) at a time where there are two.
///
/// # Safety
/// AVX2; `img` and `out` hold `rows·cols` elements; `r8 ≤ rows`, `c8 ≤ cols`, both multiples
/// of 8.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn blocks_avx2(
    img: &[f32],
    rows: usize,
    cols: usize,
    out: &mut [f32],
    r8: usize,
    c8: usize,
) {
    debug_assert!(img.len() >= rows * cols && out.len() >= rows * cols);
    let (src, dst) = (img.as_ptr(), out.as_mut_ptr());
    for p0 in (0..c8).step_by(16) {
        for r0 in (0..r8).step_by(8) {
            block8(src.add(r0 * cols + p0), cols, dst.add(p0 * rows + r0), rows);
            if p0 + 8 < c8 {
                block8(
                    src.add(r0 * cols + p0 + 8),
                    cols,
                    dst.add((p0 + 8) * rows + r0),
                    rows,
                );
            }
        }
    }
}

/// One 8 × 8 block: `dst[j·ld_dst + i] = src[i·ld_src + j]`.
///
/// # Safety
/// AVX2; the 8 rows of 8 elements at `src` (stride `ld_src`) and at `dst` (stride `ld_dst`)
/// are valid.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn block8(src: *const f32, ld_src: usize, dst: *mut f32, ld_dst: usize) {
    use std::arch::x86_64::*;
    let r: [__m256; 8] = std::array::from_fn(|i| _mm256_loadu_ps(src.add(i * ld_src)));
    // Pairs of rows interleaved, then pairs of pairs: within each 128-bit half, s_k holds
    // column k (low half: columns 0–3 of rows 0–3 … ) of four rows.
    let t: [__m256; 8] = [
        _mm256_unpacklo_ps(r[0], r[1]),
        _mm256_unpackhi_ps(r[0], r[1]),
        _mm256_unpacklo_ps(r[2], r[3]),
        _mm256_unpackhi_ps(r[2], r[3]),
        _mm256_unpacklo_ps(r[4], r[5]),
        _mm256_unpackhi_ps(r[4], r[5]),
        _mm256_unpacklo_ps(r[6], r[7]),
        _mm256_unpackhi_ps(r[6], r[7]),
    ];
    let s: [__m256; 8] = [
        _mm256_shuffle_ps::<0x44>(t[0], t[2]),
        _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
        _mm256_shuffle_ps::<0x44>(t[1], t[3]),
        _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
        _mm256_shuffle_ps::<0x44>(t[4], t[6]),
        _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
        _mm256_shuffle_ps::<0x44>(t[5], t[7]),
        _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
    ];
    // Columns 0–3 from the low halves of rows 0–3 and 4–7, columns 4–7 from the high ones.
    for k in 0..4 {
        let lo = _mm256_permute2f128_ps::<0x20>(s[k], s[k + 4]);
        let hi = _mm256_permute2f128_ps::<0x31>(s[k], s[k + 4]);
        _mm256_storeu_ps(dst.add(k * ld_dst), lo);
        _mm256_storeu_ps(dst.add((k + 4) * ld_dst), hi);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every path (AVX2 blocks with both edges, and the plain blocked loops) against the
    /// index formula, on sides that are and are not multiples of 8 and 16, one image and
    /// several.
    #[test]
    fn every_path_transposes_every_shape() {
        for (n, rows, cols) in [
            (1, 8, 8),
            (2, 13, 37),
            (3, 64, 24),
            (1, 24, 40),
            (2, 7, 5),
            (1, 1, 19),
        ] {
            let src: Vec<f32> = (0..n * rows * cols).map(|i| i as f32).collect();
            let mut want = vec![0f32; src.len()];
            for b in 0..n {
                for r in 0..rows {
                    for p in 0..cols {
                        want[(b * cols + p) * rows + r] = src[(b * rows + r) * cols + p];
                    }
                }
            }
            for level in [Level::Baseline, Level::Avx2] {
                let mut got = vec![-1f32; src.len()];
                simd::capped(level, || transpose_images(&src, rows, cols, &mut got));
                assert_eq!(got, want, "{n} × {rows} × {cols} at {level:?}");
            }
        }
    }
}
