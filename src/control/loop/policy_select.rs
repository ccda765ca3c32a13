//! Which policy the loop runs: loading a checkpoint onto a fresh inference thread (and its
//! live saliency worker), temporal ensembling, and the models list with trial scores.

use std::path::PathBuf;
use std::sync::Arc;

use super::{Active, ControlLoop};
use crate::control::runner::Runner;
use crate::control::saliency_probe::PhaseProbe;
use crate::policy::PolicySpec;

impl ControlLoop {
    pub(super) fn load_policy(&mut self, dir: PathBuf) {
        let t = self.now();
        if matches!(self.active, Active::Policy(_)) {
            self.events
                .warn(t, "cannot load a policy while one is running; park first");
            return;
        }
        let Some(loader) = self.opts.loader.as_mut() else {
            self.events.warn(t, "this build has no policy loader");
            return;
        };
        match loader(&dir) {
            Ok(p) => match Runner::spawn(p) {
                Ok(r) => {
                    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
                    self.events
                        .info(t, format!("loaded policy {}", dir.display()));
                    if let Some(c) = r.spec().temporal_ensemble_coeff {
                        self.te_coeff = self.session.policy.temporal_ensemble_coeff.unwrap_or(c);
                    }
                    self.runner = Some(r);
                    self.probe = if self.opts.live_saliency {
                        PhaseProbe::spawn(&dir).ok()
                    } else {
                        None
                    };
                    self.policy_name = name;
                    self.refresh_models();
                }
                Err(e) => self
                    .events
                    .error(t, format!("cannot start the inference thread: {e}")),
            },
            Err(e) => self
                .events
                .error(t, format!("cannot load {}: {e}", dir.display())),
        }
    }

    /// Takes effect from the next policy run (a running one keeps its selector).
    pub(super) fn set_temporal_ensemble(&mut self, on: bool) {
        let t = self.now();
        self.temporal_ensemble = on;
        self.events.info(
            t,
            format!(
                "temporal ensembling {} (from the next run)",
                if on { "on" } else { "off" }
            ),
        );
    }

    /// Rescan the checkpoints and attach each one's trial score from the book.
    pub(super) fn refresh_models(&mut self) {
        if let Some(list) = self.opts.models.as_mut() {
            let mut m = list();
            for entry in &mut m {
                let trials = self
                    .trials
                    .results
                    .iter()
                    .filter(|c| c.arch == entry.arch && c.dim == entry.dim);
                let (s, n) = trials.fold((0, 0), |(s, n), c| (s + c.successes, n + c.trials));
                if n > 0 {
                    entry.trial_score = Some((s, n));
                }
            }
            self.models = Arc::new(m);
        }
    }

    /// The loaded policy's spec, running or not.
    pub(super) fn runner_spec(&self) -> Option<&PolicySpec> {
        match &self.active {
            Active::Policy(p) => Some(p.runner().spec()),
            _ => self.runner.as_ref().map(Runner::spec),
        }
    }
}
