//! The saliency report of one recorded episode for one or more checkpoints: sample frames,
//! compute image and phase saliency ([`crate::policy::saliency`]), and write the figures
//! (a heatmap PNG per sampled frame and camera, a contact sheet, the phase-saliency curve with
//! the sim stages shaded, a side-by-side comparison of several models) and `summary.json`
//! (peak frames, per-camera statistics, the share of saliency mass on the task objects when
//! object masks are known).
//!
//! Heatmaps are normalised per image (see [`super::heatmap::normalise`]): they show *where*
//! a model looks; the absolute amounts are in `summary.json`. For legibility the drawn map is
//! smoothed (two 3×3 box passes, ≈ a Gaussian of σ ≈ 1.2 px: raw gradients of a strided CNN
//! are a speckled grid); every statistic uses the raw map.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::compose::{contact_sheet, Tile};
use super::heatmap::heatmap_overlay;
use super::line::{line_plot, Band, Series};
use super::raster::RgbImage;
use super::ReportError;
use crate::dataset::EpisodeData;
use crate::policy::saliency::{mass_share, Saliency, SaliencyModel, Target};
use crate::policy::{PolicyError, PolicyInput};

/// Report failures.
#[derive(Debug, thiserror::Error)]
pub enum SaliencyReportError {
    #[error("{path}: {source}")]
    Policy {
        path: String,
        #[source]
        source: PolicyError,
    },
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("{0}")]
    Input(String),
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Per camera: (name, row-major mask, `true` on task-object pixels).
pub type CameraMasks = Vec<(String, Vec<bool>)>;

/// Object masks of some frames of the episode (from a sim replay) and how they were made.
#[derive(Debug, Clone, Default)]
pub struct EpisodeMasks {
    /// (frame index, per camera (name, row-major mask)).
    pub frames: Vec<(usize, CameraMasks)>,
    /// Free-form provenance written into `summary.json` (method, seed, fidelity).
    pub provenance: Value,
}

impl EpisodeMasks {
    fn get(&self, frame: usize, camera: &str) -> Option<&[bool]> {
        self.frames
            .iter()
            .find(|(i, _)| *i == frame)
            .and_then(|(_, m)| m.iter().find(|(n, _)| n == camera))
            .map(|(_, m)| m.as_slice())
    }
}

/// Saliency of one model on one episode.
pub struct EpisodeSaliency {
    /// Short label for figures ("pact d=32").
    pub label: String,
    /// Sampled frame indices and their saliency.
    pub sampled: Vec<(usize, Saliency)>,
    /// ∂S/∂φ at every frame of the episode.
    pub phase_curve: Vec<f32>,
    pub target: Target,
}

/// The model input at frame `t` of a recorded episode (phase as the model was trained).
pub fn frame_input(model: &SaliencyModel, ep: &EpisodeData, t: usize) -> PolicyInput {
    PolicyInput {
        state: ep.states.get(t).cloned().unwrap_or_default(),
        images: ep
            .images
            .iter()
            .filter_map(|(n, frames)| frames.get(t).map(|f| (n.clone(), f.clone())))
            .collect(),
        phase: model.phase_of_frame(t),
        env_state: None,
    }
}

/// Frames `0, every, 2·every, …` (and the last one) of an episode of `len` frames.
pub fn sample_frames(len: usize, every: usize) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    let mut v: Vec<usize> = (0..len).step_by(every.max(1)).collect();
    if v.last() != Some(&(len - 1)) {
        v.push(len - 1);
    }
    v
}

/// Compute image saliency at `frames` and phase saliency at every frame.
pub fn analyse(
    model: &SaliencyModel,
    ep: &EpisodeData,
    frames: &[usize],
    target: Target,
    mut progress: impl FnMut(usize, usize),
) -> Result<EpisodeSaliency, SaliencyReportError> {
    let perr = |source| SaliencyReportError::Policy {
        path: model.dir().display().to_string(),
        source,
    };
    let total = frames.len() + ep.len();
    let mut sampled = Vec::with_capacity(frames.len());
    for (k, &t) in frames.iter().enumerate() {
        let s = model
            .gradients(&frame_input(model, ep, t), target)
            .map_err(perr)?;
        sampled.push((t, s));
        progress(k + 1, total);
    }
    let mut phase_curve = Vec::with_capacity(ep.len());
    for start in (0..ep.len()).step_by(32) {
        let inputs: Vec<PolicyInput> = (start..(start + 32).min(ep.len()))
            .map(|t| frame_input(model, ep, t))
            .collect();
        phase_curve.extend(model.phase_saliency(&inputs, target).map_err(perr)?);
        progress(frames.len() + phase_curve.len(), total);
    }
    let spec = model.spec();
    Ok(EpisodeSaliency {
        label: format!("{} d={}", spec.arch.to_uppercase(), spec.dim),
        sampled,
        phase_curve,
        target,
    })
}

/// Up to `k` local maxima of |curve|, strongest first, at least `min_sep` frames apart.
pub fn peaks(curve: &[f32], k: usize, min_sep: usize) -> Vec<usize> {
    let a: Vec<f32> = curve.iter().map(|v| v.abs()).collect();
    let mut cand: Vec<usize> = (0..a.len())
        .filter(|&i| {
            a[i] > 0.0
                && a[i].is_finite()
                && (i == 0 || a[i] >= a[i - 1])
                && (i + 1 == a.len() || a[i] >= a[i + 1])
        })
        .collect();
    cand.sort_by(|x, y| a[*y].total_cmp(&a[*x]));
    let mut out: Vec<usize> = Vec::new();
    for i in cand {
        if out.len() == k {
            break;
        }
        if out.iter().all(|&j| i.abs_diff(j) >= min_sep.max(1)) {
            out.push(i);
        }
    }
    out
}

/// The name of stage `s` ("done" past the last one, "stage s" when the names are unknown).
fn stage_label(s: usize, names: &[String]) -> String {
    match names.get(s) {
        Some(n) => n.clone(),
        None if s == names.len() && !names.is_empty() => "done".into(),
        None => format!("stage {s}"),
    }
}

/// Contiguous runs of the per-frame stage index as shaded bands.
pub fn stage_bands(stages: &[usize], names: &[String]) -> Vec<Band> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=stages.len() {
        if i == stages.len() || stages[i] != stages[start] {
            let name = stage_label(stages[start], names);
            out.push(Band::new(start as f64, (i - 1) as f64 + 0.999, name));
            start = i;
        }
    }
    out
}

/// Two passes of a 3×3 box filter (edges clamp) over a row-major `w × h` map.
pub fn smooth_for_display(map: &[f32], w: usize, h: usize) -> Vec<f32> {
    if map.len() != w * h || w == 0 || h == 0 {
        return map.to_vec();
    }
    let pass = |src: &[f32]| -> Vec<f32> {
        let mut out = vec![0f32; src.len()];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0f32;
                let mut n = 0f32;
                for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                    for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                        acc += src[yy * w + xx];
                        n += 1.0;
                    }
                }
                out[y * w + x] = acc / n;
            }
        }
        out
    };
    pass(&pass(map))
}

fn frame_png_name(t: usize, camera: &str) -> String {
    format!("frame_{t:04}_{camera}.png")
}

fn recorded_frame<'a>(
    ep: &'a EpisodeData,
    camera: &str,
    t: usize,
) -> Option<&'a crate::camera::Frame> {
    ep.images
        .iter()
        .find(|(n, _)| n == camera)
        .and_then(|(_, f)| f.get(t))
}

/// Write the heatmap PNG of every sampled frame and camera under `dir`; returns their
/// (frame, camera, path) in order.
fn write_heatmaps(
    dir: &Path,
    ep: &EpisodeData,
    a: &EpisodeSaliency,
) -> Result<Vec<(usize, String, PathBuf)>, SaliencyReportError> {
    std::fs::create_dir_all(dir).map_err(|source| SaliencyReportError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (t, s) in &a.sampled {
        for cam in &s.cameras {
            let frame = recorded_frame(ep, &cam.name, *t).ok_or_else(|| {
                SaliencyReportError::Input(format!(
                    "episode has no frame {t} for camera {}",
                    cam.name
                ))
            })?;
            let p = dir.join(frame_png_name(*t, &cam.name));
            let title = format!(
                "{} · frame {t} · {} · S = {:.3}",
                a.label, cam.name, s.value
            );
            let shown = smooth_for_display(&cam.map, cam.width as usize, cam.height as usize);
            heatmap_overlay(&p, &frame.rgb, cam.width, cam.height, &shown, &title)?;
            out.push((*t, cam.name.clone(), p));
        }
    }
    Ok(out)
}

/// Everything one `pact saliency --policy` run writes.
pub struct ReportInputs<'a> {
    pub out: &'a Path,
    pub ep: &'a EpisodeData,
    pub analysis: &'a EpisodeSaliency,
    pub masks: Option<&'a EpisodeMasks>,
    /// Names of the sim stages (indexed by `EpisodeData::stages`), empty when unknown.
    pub stage_names: &'a [String],
    /// Free-form facts for `summary.json` (policy dir, dataset, episode, …).
    pub header: Value,
    pub joint_names: &'a [String],
}

/// Write the heatmaps, the contact sheet, the phase curve and `summary.json`; returns the
/// summary.
pub fn write_report(r: &ReportInputs) -> Result<Value, SaliencyReportError> {
    let a = r.analysis;
    let frames_dir = r.out.join("frames");
    let pngs = write_heatmaps(&frames_dir, r.ep, a)?;
    // Contact sheet: the full heatmap figures (title and colour bar included) as tiles.
    let mut tiles = Vec::new();
    for (t, cam, p) in &pngs {
        tiles.push(Tile::new(
            RgbImage::load_png(p)?,
            format!("frame {t} · {cam}"),
        ));
    }
    let ncams = a.sampled.first().map_or(1, |(_, s)| s.cameras.len().max(1));
    let cols = if ncams >= 2 { ncams * 2 } else { 4 };
    let sheet = r.out.join("contact_sheet.png");
    if !tiles.is_empty() {
        contact_sheet(&sheet, &tiles, cols)?;
    }
    // Phase curve.
    let curve = &a.phase_curve;
    let n = curve.len();
    let top = peaks(curve, 5, (n / 20).max(3));
    let is_zero = curve.iter().all(|v| *v == 0.0);
    let stage_of = |t: usize| -> Option<String> {
        let s = *r.ep.stages.as_ref()?.get(t)?;
        Some(stage_label(s, r.stage_names))
    };
    let bands =
        r.ep.stages
            .as_ref()
            .map(|s| stage_bands(s, r.stage_names))
            .unwrap_or_default();
    let mut peak_list: Vec<usize> = top.clone();
    peak_list.sort();
    let (label, title_peaks) = if is_zero {
        ("∂S/∂φ = 0 (no phase input)".to_string(), String::new())
    } else {
        (
            "∂S/∂φ".to_string(),
            format!(
                " · peaks at {}",
                peak_list
                    .iter()
                    .map(|p| p.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    };
    let target = a.target.describe(r.joint_names);
    let curve_png = r.out.join("phase_saliency.png");
    if n > 0 {
        line_plot(
            &curve_png,
            &format!(
                "Phase saliency · {} · episode {}{title_peaks}",
                a.label, r.ep.episode_index
            ),
            "frame",
            &format!("∂S/∂φ  (S = {target})"),
            &[Series::from_values(label, curve)],
            &bands,
        )?;
    }
    // Per-camera statistics over the sampled frames.
    let mut cams = serde_json::Map::new();
    let names: Vec<String> = a
        .sampled
        .first()
        .map(|(_, s)| s.cameras.iter().map(|c| c.name.clone()).collect())
        .unwrap_or_default();
    for (ci, name) in names.iter().enumerate() {
        let mut masses = Vec::new();
        let mut maxima = Vec::new();
        let mut shares = Vec::new();
        let mut areas = Vec::new();
        for (t, s) in &a.sampled {
            let Some(c) = s.cameras.get(ci) else { continue };
            masses.push((*t, c.map.iter().map(|v| *v as f64).sum::<f64>()));
            maxima.push(c.map.iter().copied().fold(0.0f32, f32::max) as f64);
            if let Some(mask) = r.masks.and_then(|m| m.get(*t, name)) {
                if let Some(sh) = mass_share(&c.map, mask) {
                    shares.push(sh);
                    areas.push(
                        mask.iter().filter(|m| **m).count() as f64 / mask.len().max(1) as f64,
                    );
                }
            }
        }
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let mut by_mass = masses.clone();
        by_mass.sort_by(|x, y| y.1.total_cmp(&x.1));
        let share = mean(&shares);
        let area = mean(&areas);
        cams.insert(
            name.clone(),
            json!({
                "mean_mass": mean(&masses.iter().map(|m| m.1).collect::<Vec<_>>()),
                "mean_max": mean(&maxima),
                "peak_frames": by_mass.iter().take(3).map(|m| m.0).collect::<Vec<_>>(),
                "object_mass_share": share,
                "object_area_share": area,
                "object_lift": match (share, area) {
                    (Some(s), Some(a)) if a > 0.0 => Some(s / a),
                    _ => None,
                },
                "frames_with_masks": shares.len(),
            }),
        );
    }
    let abs: Vec<f64> = curve.iter().map(|v| v.abs() as f64).collect();
    let summary = json!({
        "header": r.header,
        "model": a.label,
        "target": target,
        "image_saliency": "per pixel: max over R,G,B of |dS/dx|, x the raw pixel value in [0,1] (before the camera normalisation)",
        "phase_saliency": "dS/dphi, phi = frame / max_episode_length (the PACT phase); exactly 0 for ACT",
        "episode_frames": r.ep.len(),
        "sampled_frames": a.sampled.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        "value_mean": a.sampled.iter().map(|(_, s)| s.value as f64).sum::<f64>() / a.sampled.len().max(1) as f64,
        "phase": {
            "exactly_zero": is_zero,
            "abs_mean": abs.iter().sum::<f64>() / abs.len().max(1) as f64,
            "abs_max": abs.iter().copied().fold(0.0, f64::max),
            "peaks": top.iter().map(|&t| json!({
                "frame": t,
                "value": curve[t],
                "stage": stage_of(t),
            })).collect::<Vec<_>>(),
            "values": curve,
        },
        "cameras": cams,
        "masks": r.masks.map(|m| m.provenance.clone()),
        "files": {
            "frames": "frames/frame_<frame>_<camera>.png",
            "contact_sheet": (!tiles.is_empty()).then_some("contact_sheet.png"),
            "phase_curve": (n > 0).then_some("phase_saliency.png"),
        },
    });
    let path = r.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| {
        SaliencyReportError::Input(format!("cannot serialise {}: {e}", path.display()))
    })?;
    std::fs::write(&path, text).map_err(|source| SaliencyReportError::Io { path, source })?;
    Ok(summary)
}

/// One comparison figure: rows = (frame, camera), columns = models, every tile the full
/// heatmap figure of that model on the same recorded frame, taken from each model's report
/// directory (written by [`write_report`], in the order of `analyses`). Writes
/// `<out>/compare.png`.
pub fn write_comparison(
    out: &Path,
    analyses: &[EpisodeSaliency],
    report_dirs: &[PathBuf],
) -> Result<PathBuf, SaliencyReportError> {
    if analyses.len() < 2 || report_dirs.len() != analyses.len() {
        return Err(SaliencyReportError::Input(
            "--compare needs at least two checkpoints, each with its report".into(),
        ));
    }
    let rows: Vec<(usize, String)> = analyses[0]
        .sampled
        .iter()
        .flat_map(|(t, s)| s.cameras.iter().map(move |c| (*t, c.name.clone())))
        .collect();
    let mut tiles = Vec::new();
    for (t, cam) in &rows {
        for (a, dir) in analyses.iter().zip(report_dirs) {
            let p = dir.join("frames").join(frame_png_name(*t, cam));
            if !p.exists() {
                return Err(SaliencyReportError::Input(format!(
                    "{} is missing: the checkpoints must see the same cameras (compare models trained on the same dataset)",
                    p.display()
                )));
            }
            tiles.push(Tile::new(
                RgbImage::load_png(&p)?,
                format!("{} · frame {t} · {cam}", a.label),
            ));
        }
    }
    let path = out.join("compare.png");
    contact_sheet(&path, &tiles, analyses.len())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_are_separated_local_maxima_of_the_magnitude() {
        let c = [0.0, 1.0, 0.5, 0.2, -3.0, 0.1, 0.0, 2.0, 2.5, 0.0];
        assert_eq!(peaks(&c, 2, 2), vec![4, 8]);
        assert_eq!(peaks(&c, 5, 1), vec![4, 8, 1]);
        assert!(peaks(&[0.0; 5], 3, 1).is_empty());
    }

    #[test]
    fn display_smoothing_spreads_a_spike_and_keeps_its_mass_nearby() {
        let mut m = vec![0f32; 81];
        m[40] = 9.0;
        let s = smooth_for_display(&m, 9, 9);
        assert!(
            s[40] > s[39] && s[39] > s[38] && s[38] > 0.0 && s[37] == 0.0,
            "{s:?}"
        );
        assert!((s.iter().sum::<f32>() - 9.0).abs() < 1e-4);
        assert_eq!(smooth_for_display(&m[..3], 9, 9), m[..3].to_vec());
    }

    #[test]
    fn sampling_keeps_the_last_frame() {
        assert_eq!(sample_frames(10, 4), vec![0, 4, 8, 9]);
        assert_eq!(sample_frames(9, 4), vec![0, 4, 8]);
        assert!(sample_frames(0, 3).is_empty());
    }

    #[test]
    fn stage_runs_become_named_bands() {
        let names = vec!["reach".to_string(), "scoop".to_string()];
        let b = stage_bands(&[0, 0, 1, 1, 1, 2], &names);
        let got: Vec<(f64, &str)> = b.iter().map(|b| (b.start, b.label.as_str())).collect();
        assert_eq!(got, vec![(0.0, "reach"), (2.0, "scoop"), (5.0, "done")]);
    }
}
