//! The resumable progress file of a table run (`OUT/table_state.json`): the plan it belongs
//! to, the finished datasets and models, and the finished cells. Written atomically after
//! every unit of work, so a killed run resumes where it stopped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::plan::TablePlan;
use super::ExperimentError;
use crate::report::table::TableCell;

pub const STATE_FILE: &str = "table_state.json";
/// The state file's name before `pact bench` became `pact experiment`; opened under the new
/// name, so a run started by an older pact resumes.
const OLD_STATE_FILE: &str = "bench_state.json";

/// A finished dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetDone {
    pub demos: usize,
    pub frames: usize,
    pub seed: u64,
    pub seconds: f64,
}

/// A finished model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDone {
    pub steps: usize,
    pub seed: u64,
    pub seconds: f64,
    pub val_loss: Option<f32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableState {
    pub plan: TablePlan,
    pub datasets: BTreeMap<String, DatasetDone>,
    pub models: BTreeMap<String, ModelDone>,
    /// Finished evaluation cells by `EvalJob::key()`, with their wall time.
    pub cells: BTreeMap<String, (TableCell, f64)>,
    /// Set once the TE vs raw trace was written.
    pub trace_done: bool,
}

impl TableState {
    pub fn path(out: &Path) -> PathBuf {
        out.join(STATE_FILE)
    }

    /// Load the state in `plan.out`, or a fresh one. A state from a different plan is an
    /// error naming what differs (a finished cell must never be mixed with other settings).
    pub fn open(plan: &TablePlan) -> Result<TableState, ExperimentError> {
        let path = Self::path(&plan.out);
        let old = plan.out.join(OLD_STATE_FILE);
        if !path.exists() && old.exists() {
            std::fs::rename(&old, &path).map_err(|e| ExperimentError::State {
                path: old.clone(),
                message: format!("renaming it to {STATE_FILE}: {e}"),
            })?;
        }
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(TableState {
                    plan: plan.clone(),
                    datasets: BTreeMap::new(),
                    models: BTreeMap::new(),
                    cells: BTreeMap::new(),
                    trace_done: false,
                })
            }
            Err(e) => {
                return Err(ExperimentError::State {
                    path,
                    message: e.to_string(),
                })
            }
        };
        let mut st: TableState =
            serde_json::from_str(&text).map_err(|e| ExperimentError::State {
                path: path.clone(),
                message: format!("{e}; the progress file is damaged — delete it to start over"),
            })?;
        st.plan.out = plan.out.clone();
        if st.plan.train_lr.is_empty() {
            // Written before learning rates were planned: every model ran the legacy rate.
            st.plan.train_lr = (0..st.plan.dims.len()).map(|i| st.plan.lr_at(i)).collect();
        }
        if st.plan != *plan {
            return Err(ExperimentError::StateMismatch {
                path,
                detail: describe_difference(&st.plan, plan),
            });
        }
        Ok(st)
    }

    pub fn save(&self) -> Result<(), ExperimentError> {
        let path = Self::path(&self.plan.out);
        let text = serde_json::to_string_pretty(self).map_err(|e| ExperimentError::State {
            path: path.clone(),
            message: e.to_string(),
        })?;
        crate::report::table::write_atomic(&path, text.as_bytes()).map_err(|e| {
            ExperimentError::State {
                path,
                message: e.to_string(),
            }
        })
    }

    /// The finished cells, in `results.json` order.
    pub fn results(&self) -> Vec<TableCell> {
        let mut cells: Vec<TableCell> = self.cells.values().map(|(c, _)| c.clone()).collect();
        crate::report::table::sort_cells(&mut cells);
        cells
    }
}

fn describe_difference(old: &TablePlan, new: &TablePlan) -> String {
    let mut d = Vec::new();
    if old.tasks != new.tasks {
        d.push(format!("tasks {:?} vs {:?}", old.tasks, new.tasks));
    }
    if old.dims != new.dims {
        d.push(format!("dims {:?} vs {:?}", old.dims, new.dims));
    }
    if old.archs != new.archs {
        d.push(format!("archs {:?} vs {:?}", old.archs, new.archs));
    }
    if old.te != new.te {
        d.push(format!("te {:?} vs {:?}", old.te, new.te));
    }
    if old.demos != new.demos {
        d.push(format!("demos {} vs {}", old.demos, new.demos));
    }
    if old.trials != new.trials {
        d.push(format!("trials {} vs {}", old.trials, new.trials));
    }
    if old.train_steps != new.train_steps || old.batch != new.batch {
        d.push(format!(
            "steps {:?} vs {:?}",
            old.train_steps, new.train_steps
        ));
    }
    if old.train_lr != new.train_lr {
        d.push(format!(
            "learning rates {:?} vs {:?}",
            old.train_lr, new.train_lr
        ));
    }
    format!("was {}", d.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::plan::{Profile, TeMode};
    use crate::report::table::Arch;

    fn plan(out: &Path, lr: Option<f64>) -> TablePlan {
        TablePlan::new(
            vec!["feeding".into()],
            vec![32, 64],
            vec![Arch::Pact],
            TeMode::On,
            4,
            3,
            Some(5),
            lr,
            Profile::Full,
            out,
        )
        .unwrap()
    }

    #[test]
    fn a_state_from_before_learning_rates_resumes_only_at_the_legacy_rate() {
        let dir = tempfile::tempdir().unwrap();
        let legacy = plan(dir.path(), Some(1e-4));
        let st = TableState::open(&legacy).unwrap();
        st.save().unwrap();
        // Strip the field, as a state file of the earlier format has it.
        let path = TableState::path(dir.path());
        let mut json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        json["plan"].as_object_mut().unwrap().remove("train_lr");
        std::fs::write(&path, json.to_string()).unwrap();

        assert!(TableState::open(&legacy).is_ok());
        let err = TableState::open(&plan(dir.path(), None))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("learning rates [0.0001, 0.0001] vs [0.001, 0.0001]"),
            "{err}"
        );
    }
}
