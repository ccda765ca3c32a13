//! Action selection from predicted chunks: LeRobot's `ACTTemporalEnsembler` (online weighted
//! mean of overlapping chunks, weights exp(-coeff·i) with i = 0 the oldest prediction) and
//! plain chunked execution (`n_action_steps` actions per inference). [`ActionSelector`] is the
//! one inference path; its effective settings are reported to the UI.

use std::collections::VecDeque;

/// Online temporal ensembler, exactly as LeRobot's `ACTTemporalEnsembler`.
#[derive(Debug, Clone)]
pub struct TemporalEnsembler {
    coeff: f32,
    chunk_size: usize,
    /// w[i] = exp(-coeff·i)
    weights: Vec<f32>,
    /// W[i] = w[0] + … + w[i]
    cumsum: Vec<f32>,
    /// Running weighted means for steps t, t+1, …
    means: VecDeque<Vec<f32>>,
    /// How many predictions each running mean has absorbed.
    counts: VecDeque<usize>,
}

impl TemporalEnsembler {
    pub fn new(coeff: f32, chunk_size: usize) -> Self {
        assert!(chunk_size > 0, "chunk_size must be positive");
        let weights: Vec<f32> = (0..chunk_size).map(|i| (-coeff * i as f32).exp()).collect();
        let mut cumsum = Vec::with_capacity(chunk_size);
        let mut acc = 0f32;
        for w in &weights {
            acc += w;
            cumsum.push(acc);
        }
        TemporalEnsembler {
            coeff,
            chunk_size,
            weights,
            cumsum,
            means: VecDeque::new(),
            counts: VecDeque::new(),
        }
    }

    pub fn coeff(&self) -> f32 {
        self.coeff
    }

    pub fn chunk_size(&self) -> usize {
        self.chunk_size
    }

    /// Forget all history (episode start).
    pub fn reset(&mut self) {
        self.means.clear();
        self.counts.clear();
    }

    /// Number of future steps with history.
    pub fn depth(&self) -> usize {
        self.means.len()
    }

    /// Absorb a new chunk predicted at the current tick (`chunk.len() == chunk_size`) and
    /// return the action to execute now.
    pub fn update(&mut self, chunk: &[Vec<f32>]) -> Vec<f32> {
        assert_eq!(
            chunk.len(),
            self.chunk_size,
            "chunk length must equal chunk_size"
        );
        if self.means.is_empty() {
            self.means = chunk.iter().cloned().collect();
            self.counts = std::iter::repeat_n(1, self.chunk_size).collect();
        } else {
            // Here means.len() == chunk_size - 1: step k of the history is step k of the chunk.
            for (k, (mean, count)) in self
                .means
                .iter_mut()
                .zip(self.counts.iter_mut())
                .enumerate()
            {
                let n = *count;
                let old_w = self.cumsum[n - 1];
                let new_w = self.weights[n.min(self.chunk_size - 1)];
                let denom = self.cumsum[n.min(self.chunk_size - 1)];
                for (m, a) in mean.iter_mut().zip(chunk[k].iter()) {
                    *m = (*m * old_w + a * new_w) / denom;
                }
                *count = (n + 1).min(self.chunk_size);
            }
            self.means.push_back(chunk[self.chunk_size - 1].clone());
            self.counts.push_back(1);
        }
        self.counts.pop_front();
        self.means.pop_front().unwrap_or_default()
    }
}

/// The offline rule of the original ACT: at tick t average every chunk predicted at s ≤ t that
/// covers t, oldest first, with weights exp(-coeff·i) / Σ. `chunks[s]` was predicted at tick s.
pub fn offline_ensemble(chunks: &[Vec<Vec<f32>>], coeff: f32, t: usize) -> Vec<f32> {
    let c = chunks[0].len();
    let first = (t + 1).saturating_sub(c);
    let mut acc: Vec<f64> = vec![0.0; chunks[0][0].len()];
    let mut wsum = 0f64;
    for (i, s) in (first..=t).enumerate() {
        let w = (-(coeff as f64) * i as f64).exp();
        for (a, v) in acc.iter_mut().zip(chunks[s][t - s].iter()) {
            *a += w * *v as f64;
        }
        wsum += w;
    }
    acc.iter().map(|a| (a / wsum) as f32).collect()
}

/// How actions are chosen from chunks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Execution {
    /// Model every tick, overlapping chunks averaged.
    TemporalEnsemble { coeff: f32 },
    /// Model every `n_action_steps` ticks, the chunk executed open loop.
    Chunked { n_action_steps: usize },
}

/// The one path from predicted chunks to executed actions.
#[derive(Debug, Clone)]
pub struct ActionSelector {
    execution: Execution,
    chunk_size: usize,
    ensembler: Option<TemporalEnsembler>,
    queue: VecDeque<Vec<f32>>,
}

impl ActionSelector {
    pub fn new(execution: Execution, chunk_size: usize) -> Self {
        let ensembler = match execution {
            Execution::TemporalEnsemble { coeff } => {
                Some(TemporalEnsembler::new(coeff, chunk_size))
            }
            Execution::Chunked { .. } => None,
        };
        ActionSelector {
            execution,
            chunk_size,
            ensembler,
            queue: VecDeque::new(),
        }
    }

    pub fn execution(&self) -> Execution {
        self.execution
    }

    pub fn chunk_size(&self) -> usize {
        self.chunk_size
    }

    /// Effective actions executed per inference (1 with TE).
    pub fn n_action_steps(&self) -> usize {
        match self.execution {
            Execution::TemporalEnsemble { .. } => 1,
            Execution::Chunked { n_action_steps } => n_action_steps.clamp(1, self.chunk_size),
        }
    }

    pub fn reset(&mut self) {
        if let Some(e) = &mut self.ensembler {
            e.reset();
        }
        self.queue.clear();
    }

    /// True when the next tick needs a fresh chunk from the model.
    pub fn needs_inference(&self) -> bool {
        match self.execution {
            Execution::TemporalEnsemble { .. } => true,
            Execution::Chunked { .. } => self.queue.is_empty(),
        }
    }

    /// Actions still queued (chunked) or future steps with history (TE).
    pub fn queue_depth(&self) -> usize {
        match &self.ensembler {
            Some(e) => e.depth(),
            None => self.queue.len(),
        }
    }

    /// Feed a freshly predicted chunk. With TE this returns the ensembled action for now; in
    /// chunked mode it fills the queue and returns its first action.
    pub fn push_chunk(&mut self, chunk: &[Vec<f32>]) -> Vec<f32> {
        match &mut self.ensembler {
            Some(e) => e.update(chunk),
            None => {
                let n = self.n_action_steps();
                self.queue = chunk.iter().take(n).cloned().collect();
                self.queue.pop_front().unwrap_or_default()
            }
        }
    }

    /// Next action without a new chunk (chunked mode between inferences; with TE, reuse the
    /// ensemble's history when inference overran). None when nothing is left.
    pub fn next_without_inference(&mut self) -> Option<Vec<f32>> {
        match &mut self.ensembler {
            Some(e) => {
                if e.means.is_empty() {
                    None
                } else {
                    e.counts.pop_front();
                    e.means.pop_front()
                }
            }
            None => self.queue.pop_front(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_chunks(n: usize, c: usize, a: usize, seed: u64) -> Vec<Vec<Vec<f32>>> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                (0..c)
                    .map(|_| (0..a).map(|_| rng.random_range(-1.0..1.0)).collect())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn online_matches_offline_formula() {
        for &coeff in &[0.01f32, 0.0, 0.1, -0.05] {
            let chunks = random_chunks(60, 10, 6, 7);
            let mut e = TemporalEnsembler::new(coeff, 10);
            for (t, chunk) in chunks.iter().enumerate() {
                let online = e.update(chunk);
                let offline = offline_ensemble(&chunks, coeff, t);
                for (x, y) in online.iter().zip(offline.iter()) {
                    assert!((x - y).abs() <= 1e-6, "coeff {coeff} t {t}: {x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn positive_coeff_weights_oldest_most() {
        // Chunk s predicts the constant s: with coeff > 0 the average is pulled to the oldest.
        let c = 4;
        let chunks: Vec<Vec<Vec<f32>>> = (0..c).map(|s| vec![vec![s as f32]; c]).collect();
        let mut e = TemporalEnsembler::new(1.0, c);
        let mut last = vec![];
        for ch in &chunks {
            last = e.update(ch);
        }
        let uniform = (0 + 1 + 2 + 3) as f32 / 4.0;
        assert!(last[0] < uniform, "{} should be below {uniform}", last[0]);
    }

    #[test]
    fn chunked_execution_runs_model_every_n_steps() {
        let mut s = ActionSelector::new(Execution::Chunked { n_action_steps: 3 }, 5);
        let chunk: Vec<Vec<f32>> = (0..5).map(|i| vec![i as f32]).collect();
        assert!(s.needs_inference());
        assert_eq!(s.push_chunk(&chunk), vec![0.0]);
        assert!(!s.needs_inference());
        assert_eq!(s.next_without_inference(), Some(vec![1.0]));
        assert_eq!(s.next_without_inference(), Some(vec![2.0]));
        assert!(s.needs_inference());
        assert_eq!(s.next_without_inference(), None);
    }
}
