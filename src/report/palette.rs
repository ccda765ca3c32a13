//! Colours: a colour-blind-safe series palette (Okabe–Ito), light stage shades, and the
//! perceptual colour map used for saliency heatmaps (a piecewise-linear "inferno").

use plotters::style::RGBColor;

/// Series colours in order (Okabe–Ito, without yellow, which is illegible on white).
pub const SERIES: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
];

/// The colour of series `i` (cycles).
pub fn series(i: usize) -> RGBColor {
    SERIES[i % SERIES.len()]
}

/// Light background shades for stage bands (cycles).
pub const SHADES: [RGBColor; 4] = [
    RGBColor(230, 236, 245),
    RGBColor(245, 235, 222),
    RGBColor(227, 242, 232),
    RGBColor(242, 230, 240),
];

pub fn shade(i: usize) -> RGBColor {
    SHADES[i % SHADES.len()]
}

/// Anchor points of the inferno map at t = 0, 1/6, …, 1.
const INFERNO: [[u8; 3]; 7] = [
    [0, 0, 4],
    [40, 11, 84],
    [101, 21, 110],
    [159, 42, 99],
    [212, 72, 66],
    [245, 125, 21],
    [252, 255, 164],
];

/// Map t in [0, 1] (clamped; NaN → 0) to the heatmap colour.
pub fn heat(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (INFERNO.len() - 1) as f32;
    let i = (x.floor() as usize).min(INFERNO.len() - 2);
    let f = x - i as f32;
    let (a, b) = (INFERNO[i], INFERNO[i + 1]);
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (a[c] as f32 + (b[c] as f32 - a[c] as f32) * f).round() as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_map_ends_and_clamps() {
        assert_eq!(heat(0.0), [0, 0, 4]);
        assert_eq!(heat(1.0), [252, 255, 164]);
        assert_eq!(heat(-3.0), heat(0.0));
        assert_eq!(heat(f32::NAN), heat(0.0));
        assert_eq!(heat(2.0), heat(1.0));
        // Brightness grows monotonically along the map.
        let lum = |c: [u8; 3]| c[0] as u32 * 3 + c[1] as u32 * 6 + c[2] as u32;
        for k in 0..20 {
            assert!(lum(heat(k as f32 / 20.0)) <= lum(heat((k + 1) as f32 / 20.0)));
        }
    }
}
