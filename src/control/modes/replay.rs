//! Replay: drive the follower through a recorded episode's actions at the recorded fps (the
//! loop may run at another rate: the action shown is the one whose timestamp was reached),
//! through the same clamps as every other mode. Finishes at the last action.

use super::{ModeCtx, Proposal};
use crate::dataset::EpisodeData;
use crate::robot::{Joints, NUM_JOINTS};

/// A recorded episode ready to replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayEpisode {
    pub index: usize,
    pub fps: u32,
    pub actions: Vec<Joints>,
}

impl ReplayEpisode {
    /// From a loaded episode; every action must have one value per joint.
    pub fn from_data(data: &EpisodeData) -> Result<ReplayEpisode, String> {
        if data.fps == 0 {
            return Err(format!("episode {}: fps is 0", data.episode_index));
        }
        let mut actions = Vec::with_capacity(data.actions.len());
        for (i, a) in data.actions.iter().enumerate() {
            let j: Joints = a.as_slice().try_into().map_err(|_| {
                format!(
                    "episode {} frame {i}: action has {} values, this arm has {NUM_JOINTS} joints",
                    data.episode_index,
                    a.len()
                )
            })?;
            actions.push(j);
        }
        if actions.is_empty() {
            return Err(format!("episode {} has no frames", data.episode_index));
        }
        Ok(ReplayEpisode {
            index: data.episode_index,
            fps: data.fps,
            actions,
        })
    }
}

/// Where replay gets episodes (the dataset reader in the console and CLI, fixtures in tests).
pub trait EpisodeSource: Send {
    /// (episode index, frames) of every episode.
    fn episodes(&self) -> Vec<(usize, usize)>;
    /// Load one episode's actions.
    fn load(&mut self, index: usize) -> Result<ReplayEpisode, String>;
    /// Read the episode list again (after episodes were deleted).
    fn refresh(&mut self) -> Result<(), String> {
        Ok(())
    }
}

/// Episodes held in memory.
#[derive(Debug, Clone, Default)]
pub struct MemoryEpisodes(pub Vec<ReplayEpisode>);

impl EpisodeSource for MemoryEpisodes {
    fn episodes(&self) -> Vec<(usize, usize)> {
        self.0.iter().map(|e| (e.index, e.actions.len())).collect()
    }
    fn load(&mut self, index: usize) -> Result<ReplayEpisode, String> {
        self.0
            .iter()
            .find(|e| e.index == index)
            .cloned()
            .ok_or_else(|| format!("no episode {index} (have {})", self.0.len()))
    }
}

/// Replay state.
#[derive(Debug, Clone)]
pub struct ReplayMode {
    episode: ReplayEpisode,
    start_t: Option<f64>,
    frame: usize,
}

impl ReplayMode {
    pub fn new(episode: ReplayEpisode) -> Self {
        ReplayMode {
            episode,
            start_t: None,
            frame: 0,
        }
    }

    /// Recorded frame being played and the episode length.
    pub fn progress(&self) -> (usize, usize) {
        (self.frame, self.episode.actions.len())
    }

    pub fn fps(&self) -> u32 {
        self.episode.fps
    }

    /// Dataset index of the episode being played.
    pub fn episode_index(&self) -> usize {
        self.episode.index
    }

    pub fn propose(&mut self, ctx: &ModeCtx<'_>) -> Proposal {
        let start = *self.start_t.get_or_insert(ctx.t);
        // Small epsilon so k/fps on a float clock lands on frame k, not k-1.
        let k = ((ctx.t - start) * self.episode.fps as f64 + 1e-6).floor() as usize;
        match self.episode.actions.get(k) {
            Some(a) => {
                self.frame = k;
                Proposal::goal(*a)
            }
            None => Proposal::finished(),
        }
    }
}
