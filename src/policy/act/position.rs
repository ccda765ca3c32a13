//! Fixed position embeddings: LeRobot's 2-D sine embedding of a feature map
//! (`ACTSinusoidalPositionEmbedding2d`) and the 1-D sinusoid table of the VAE encoder.
//! Both depend only on shapes, so models compute them once at construction.

use std::f64::consts::PI;

/// 2-D sine embedding for an `h × w` map with `dim` channels, as rows in row-major pixel order:
/// returns `h·w` rows of `dim` values (Y part in channels 0..dim/2, X part after).
pub fn sine_2d(h: usize, w: usize, dim: usize) -> Vec<f32> {
    let c2 = dim / 2;
    let freq: Vec<f32> = (0..c2)
        .map(|j| 10000f32.powf((2 * (j / 2)) as f32 / c2 as f32))
        .collect();
    // torch computes in float32: positions and divisions in f32.
    let embed = |pos: usize, n: usize| -> Vec<f32> {
        let p = (pos as f32 + 1.0) / (n as f32 + 1e-6) * (2.0 * PI as f32);
        (0..c2)
            .map(|j| {
                let v = p / freq[j];
                if j % 2 == 0 {
                    v.sin()
                } else {
                    v.cos()
                }
            })
            .collect()
    };
    let ey: Vec<Vec<f32>> = (0..h).map(|i| embed(i, h)).collect();
    let ex: Vec<Vec<f32>> = (0..w).map(|k| embed(k, w)).collect();
    let mut out = Vec::with_capacity(h * w * dim);
    for row in &ey {
        for col in &ex {
            out.extend_from_slice(row);
            out.extend_from_slice(col);
        }
    }
    out
}

/// 1-D sinusoid table `PE[p, j]` (sin for even j, cos for odd j), `n` rows of `dim`.
pub fn sinusoid_1d(n: usize, dim: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * dim);
    for p in 0..n {
        for j in 0..dim {
            let angle = p as f64 / 10000f64.powf((2 * (j / 2)) as f64 / dim as f64);
            out.push(if j % 2 == 0 { angle.sin() } else { angle.cos() } as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_2d_matches_the_formula_at_a_corner() {
        let (h, w, d) = (3, 4, 8);
        let pe = sine_2d(h, w, d);
        assert_eq!(pe.len(), h * w * d);
        // Row i=2, col k=1: Y part uses (2+1)/3·2π, X part (1+1)/4·2π.
        let y = 3.0f32 / (3.0 + 1e-6) * 2.0 * PI as f32;
        let x = 2.0f32 / (4.0 + 1e-6) * 2.0 * PI as f32;
        let base = (2 * w + 1) * d;
        assert!((pe[base] - y.sin()).abs() < 1e-6);
        assert!((pe[base + 1] - y.cos()).abs() < 1e-6);
        let f2 = 10000f32.powf(2.0 / 4.0);
        assert!((pe[base + 2] - (y / f2).sin()).abs() < 1e-6);
        assert!((pe[base + 4] - x.sin()).abs() < 1e-6);
        assert!((pe[base + 7] - (x / f2).cos()).abs() < 1e-6);
    }

    #[test]
    fn sinusoid_1d_starts_at_zero_angle() {
        let pe = sinusoid_1d(3, 4);
        assert_eq!(&pe[0..4], &[0.0, 1.0, 0.0, 1.0]);
        assert!((pe[4] - 1f32.sin()).abs() < 1e-6);
        assert!((pe[4 + 2] - (1.0f64 / 100.0).sin() as f32).abs() < 1e-6);
    }
}
