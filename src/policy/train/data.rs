//! Training data from in-memory episodes: normalisation statistics (mean/std/min/max of state
//! and action; ImageNet statistics for cameras, as LeRobot by default), the train/validation
//! split by episode, and batches of (state, images, action chunk, padding mask, phase).

use candle_core::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::camera::resize::resize_frame;
use crate::dataset::EpisodeData;
use crate::policy::act::normalize::{Affine, Normalizer, Stats, IMAGENET_MEAN, IMAGENET_STD};
use crate::policy::phase::phase_of;
use crate::policy::runtime::frame_to_chw;
use crate::policy::PolicyError;

/// The episodes of an `n`-episode dataset to train on, and those skipped: episodes tagged as
/// failed demonstrations (`failed`) are left out unless `include_failed`.
pub fn training_episodes(
    n: usize,
    failed: &[usize],
    include_failed: bool,
) -> (Vec<usize>, Vec<usize>) {
    (0..n).partition(|k| include_failed || !failed.contains(k))
}

/// One training sample: an episode and a frame in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleRef {
    pub episode: usize,
    pub frame: usize,
}

/// Episodes split into training and validation sets (by episode, seeded).
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    pub train: Vec<usize>,
    pub val: Vec<usize>,
}

/// Split episode indices: at least one training episode; validation gets
/// `round(n·val_frac)` episodes (at least one when `val_frac > 0` and n ≥ 2).
pub fn split_episodes(n: usize, val_frac: f32, seed: u64) -> Split {
    let mut idx: Vec<usize> = (0..n).collect();
    let mut rng = Pcg64Mcg::new(seed as u128 ^ 0x5851_f42d_4c95_7f2d);
    idx.shuffle(&mut rng);
    let mut n_val = ((n as f32) * val_frac.clamp(0.0, 0.9)).round() as usize;
    if val_frac > 0.0 && n >= 2 {
        n_val = n_val.max(1);
    }
    n_val = n_val.min(n.saturating_sub(1));
    let mut val: Vec<usize> = idx[..n_val].to_vec();
    let mut train: Vec<usize> = idx[n_val..].to_vec();
    val.sort_unstable();
    train.sort_unstable();
    Split { train, val }
}

/// Every frame of the given episodes.
pub fn samples_of(episodes: &[EpisodeData], which: &[usize]) -> Vec<SampleRef> {
    which
        .iter()
        .flat_map(|&e| {
            (0..episodes[e].len()).map(move |f| SampleRef {
                episode: e,
                frame: f,
            })
        })
        .collect()
}

fn moments(rows: impl Iterator<Item = Vec<f32>>, dim: usize) -> [Vec<f32>; 4] {
    let mut n = 0f64;
    let mut sum = vec![0f64; dim];
    let mut sq = vec![0f64; dim];
    let mut min = vec![f32::INFINITY; dim];
    let mut max = vec![f32::NEG_INFINITY; dim];
    for r in rows {
        n += 1.0;
        for j in 0..dim {
            let v = r.get(j).copied().unwrap_or(0.0);
            sum[j] += v as f64;
            sq[j] += (v as f64) * (v as f64);
            min[j] = min[j].min(v);
            max[j] = max[j].max(v);
        }
    }
    let n = n.max(1.0);
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let std: Vec<f32> = sum
        .iter()
        .zip(&sq)
        .map(|(s, q)| ((q / n - (s / n) * (s / n)).max(0.0)).sqrt() as f32)
        .collect();
    [mean, std, min, max]
}

/// Dataset statistics in LeRobot's flat layout (computed over all given episodes).
pub fn compute_stats(episodes: &[EpisodeData], cameras: &[String]) -> Stats {
    let mut s = Stats::new();
    let sd = episodes
        .iter()
        .find_map(|e| e.states.first())
        .map(|r| r.len())
        .unwrap_or(0);
    let ad = episodes
        .iter()
        .find_map(|e| e.actions.first())
        .map(|r| r.len())
        .unwrap_or(0);
    for (key, dim, rows) in [
        (
            "observation.state",
            sd,
            episodes
                .iter()
                .flat_map(|e| e.states.iter().cloned())
                .collect::<Vec<_>>(),
        ),
        (
            "action",
            ad,
            episodes
                .iter()
                .flat_map(|e| e.actions.iter().cloned())
                .collect::<Vec<_>>(),
        ),
    ] {
        let [mean, std, min, max] = moments(rows.into_iter(), dim);
        s.insert(format!("{key}.mean"), mean);
        s.insert(format!("{key}.std"), std);
        s.insert(format!("{key}.min"), min);
        s.insert(format!("{key}.max"), max);
    }
    for c in cameras {
        s.insert(
            format!("observation.images.{c}.mean"),
            IMAGENET_MEAN.to_vec(),
        );
        s.insert(format!("observation.images.{c}.std"), IMAGENET_STD.to_vec());
    }
    s
}

/// A batch ready for the model.
pub struct Batch {
    pub state: Tensor,
    pub images: Vec<Tensor>,
    /// (B, C, A) normalised.
    pub actions: Tensor,
    /// (B, C, A) 1 where valid.
    pub valid: Tensor,
    pub pad: Vec<Vec<bool>>,
    pub phase: Vec<f32>,
}

/// Builds batches from episodes.
pub struct Batcher<'a> {
    pub episodes: &'a [EpisodeData],
    pub cameras: Vec<String>,
    pub norm: Normalizer,
    pub chunk: usize,
    pub max_len: usize,
}

fn norm_or_ident(a: Option<&Affine>, v: &[f32]) -> Vec<f32> {
    match a {
        Some(a) => a.normalize(v),
        None => v.to_vec(),
    }
}

impl<'a> Batcher<'a> {
    pub fn batch(&self, refs: &[SampleRef], dev: &Device) -> Result<Batch, PolicyError> {
        let b = refs.len();
        let mut state = Vec::new();
        let mut actions = Vec::new();
        let mut valid = Vec::new();
        let mut pad = Vec::new();
        let mut phase = Vec::new();
        let mut images: Vec<Vec<f32>> = vec![Vec::new(); self.cameras.len()];
        let mut shapes = vec![(0usize, 0usize); self.cameras.len()];
        let mut sd = 0;
        let mut ad = 0;
        for r in refs {
            let ep = &self.episodes[r.episode];
            let s = norm_or_ident(self.norm.state.as_ref(), &ep.states[r.frame]);
            sd = s.len();
            state.extend(s);
            let last = ep.len() - 1;
            let mut pad_row = Vec::with_capacity(self.chunk);
            for k in 0..self.chunk {
                let idx = (r.frame + k).min(last);
                let is_pad = r.frame + k > last;
                let a = self.norm.action.normalize(&ep.actions[idx]);
                ad = a.len();
                valid.extend(std::iter::repeat_n(
                    if is_pad { 0f32 } else { 1f32 },
                    a.len(),
                ));
                actions.extend(a);
                pad_row.push(is_pad);
            }
            pad.push(pad_row);
            phase.push(phase_of(r.frame, self.max_len));
            for (ci, cam) in self.cameras.iter().enumerate() {
                let frames = ep
                    .images
                    .iter()
                    .find(|(n, _)| n == cam)
                    .map(|(_, f)| f)
                    .ok_or_else(|| {
                        PolicyError::Input(format!(
                            "episode {} has no camera {cam}",
                            ep.episode_index
                        ))
                    })?;
                let f = frames.get(r.frame).ok_or_else(|| {
                    PolicyError::Input(format!(
                        "episode {} camera {cam} has no frame {}",
                        ep.episode_index, r.frame
                    ))
                })?;
                shapes[ci] = (f.height as usize, f.width as usize);
                images[ci].extend(frame_to_chw(f, &self.norm.cameras[ci]));
            }
        }
        let images = images
            .into_iter()
            .zip(&shapes)
            .map(|(v, (h, w))| Tensor::from_vec(v, (b, 3, *h, *w), dev).map_err(PolicyError::from))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Batch {
            state: Tensor::from_vec(state, (b, sd), dev).map_err(PolicyError::from)?,
            images,
            actions: Tensor::from_vec(actions, (b, self.chunk, ad), dev)
                .map_err(PolicyError::from)?,
            valid: Tensor::from_vec(valid, (b, self.chunk, ad), dev).map_err(PolicyError::from)?,
            pad,
            phase,
        })
    }
}

/// Every camera frame of `episode` resized to `(height, width)` with the runtime's filter
/// ([`resize_frame`]): `pact train --image-size`. The checkpoint's config then records the
/// new size, and the runtime resizes camera frames to it the same way.
pub fn resize_episode_images(
    episode: &mut EpisodeData,
    (height, width): (u32, u32),
) -> Result<(), PolicyError> {
    for (cam, frames) in episode.images.iter_mut() {
        for f in frames.iter_mut() {
            *f = resize_frame(f, width, height).map_err(|e| {
                PolicyError::Input(format!(
                    "episode {} camera {cam}: {e}",
                    episode.episode_index
                ))
            })?;
        }
    }
    Ok(())
}

/// `batch` sample indices drawn uniformly with replacement, from the RNG of one step.
pub fn draw(samples: &[SampleRef], batch: usize, rng: &mut Pcg64Mcg) -> Vec<SampleRef> {
    (0..batch)
        .map(|_| samples[rng.random_range(0..samples.len())])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_by_episode_deterministic_and_disjoint() {
        let a = split_episodes(10, 0.2, 7);
        assert_eq!(a, split_episodes(10, 0.2, 7));
        assert_eq!(a.val.len(), 2);
        assert_eq!(a.train.len(), 8);
        assert!(a.val.iter().all(|v| !a.train.contains(v)));
        assert_eq!(split_episodes(1, 0.5, 0).train, vec![0]);
        assert_eq!(split_episodes(3, 0.0, 0).val.len(), 0);
    }

    #[test]
    fn failed_demonstrations_are_skipped_unless_included() {
        assert_eq!(
            training_episodes(5, &[1, 3], false),
            (vec![0, 2, 4], vec![1, 3])
        );
        assert_eq!(training_episodes(3, &[1], true), (vec![0, 1, 2], vec![]));
        assert_eq!(training_episodes(2, &[], false), (vec![0, 1], vec![]));
    }
}
