//! The table driver against fake stages: every output written, two workers sharing a run,
//! resuming after a crash, refusing a results dir from other settings, the trace model.

use super::*;
use crate::experiment::plan::{Profile, TeMode};
use crate::experiment::stages::{EvalSummary, StageError, TrainSummary};
use std::collections::HashSet;

#[derive(Default)]
struct FakeRecorder {
    calls: Vec<(String, u64)>,
}
impl Recorder for FakeRecorder {
    fn record(
        &mut self,
        task: &str,
        demos: usize,
        seed: u64,
        root: &Path,
    ) -> Result<usize, StageError> {
        std::fs::create_dir_all(root)?;
        std::fs::write(root.join("info.json"), format!("{demos}"))?;
        self.calls.push((task.into(), seed));
        Ok(demos * 100)
    }
}

#[derive(Default)]
struct FakeTrainer {
    calls: Vec<String>,
    seeds: Vec<u64>,
    fail_on: Option<String>,
}
impl Trainer for FakeTrainer {
    fn train(
        &mut self,
        job: &TrainJob,
        dataset: &Path,
        out: &Path,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<TrainSummary, StageError> {
        if self.fail_on.as_deref() == Some(job.key().as_str()) {
            return Err("simulated crash".into());
        }
        assert!(
            dataset.join("info.json").exists(),
            "trained before its dataset was recorded"
        );
        std::fs::create_dir_all(out)?;
        progress(job.steps, job.steps);
        self.calls.push(job.key());
        self.seeds.push(job.seed);
        Ok(TrainSummary {
            steps: job.steps,
            seconds: 0.0,
            val_loss: Some(0.1),
        })
    }
}

/// Success count grows with dim; PACT and TE help: a table with a known shape.
#[derive(Default)]
struct FakeEvaluator {
    calls: Vec<String>,
    seeds: HashSet<u64>,
}
impl Evaluator for FakeEvaluator {
    fn evaluate(&mut self, job: &EvalJob, checkpoint: &Path) -> Result<EvalSummary, StageError> {
        assert!(checkpoint.exists());
        self.calls.push(job.key());
        self.seeds.extend(job.seeds.iter().copied());
        let base = (job.train.dim as f64).log2() as usize; // 5..9
        let bonus = usize::from(job.train.arch == Arch::Pact) + usize::from(job.te);
        Ok(EvalSummary {
            trials: job.trials,
            successes: (base - 4 + bonus).min(job.trials),
        })
    }
    fn action_trace(
        &mut self,
        _job: &TrainJob,
        _checkpoint: &Path,
        seed: u64,
    ) -> Result<ActionTrace, StageError> {
        self.seeds.insert(seed);
        let raw: Vec<f32> = (0..120)
            .map(|i| (i as f32 / 10.0).sin() * 20.0 + if i % 7 == 0 { 6.0 } else { 0.0 })
            .collect();
        let ensembled = (0..120).map(|i| (i as f32 / 10.0).sin() * 20.0).collect();
        Ok(ActionTrace {
            joint: "shoulder_lift".into(),
            fps: 30.0,
            raw,
            ensembled,
        })
    }
}

fn plan(out: &Path) -> TablePlan {
    TablePlan::new(
        vec!["feeding".into(), "wiping".into()],
        vec![32, 128],
        vec![Arch::Act, Arch::Pact],
        TeMode::Both,
        4,
        8,
        Some(3),
        None,
        Profile::Quick,
        out,
    )
    .unwrap()
}

#[test]
fn a_run_records_trains_evaluates_and_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&dir.path().join("results"));
    let (mut r, mut t, mut e) = (
        FakeRecorder::default(),
        FakeTrainer::default(),
        FakeEvaluator::default(),
    );
    let mut events = Vec::new();
    let cells = run_table(
        &p,
        &mut r,
        &mut [Worker {
            trainer: &mut t,
            evaluator: &mut e,
        }],
        &mut |ev| events.push(ev),
    )
    .unwrap();
    assert_eq!(r.calls.len(), 2);
    assert_eq!(
        t.calls,
        [
            "feeding-act-32",
            "feeding-pact-32",
            "feeding-act-128",
            "feeding-pact-128",
            "wiping-act-32",
            "wiping-pact-32",
            "wiping-act-128",
            "wiping-pact-128"
        ]
    );
    assert_eq!(e.calls.len(), 16);
    assert_eq!(cells.len(), 16);
    // Evaluation seeds never coincide with training or recording seeds.
    for s in t.seeds.iter().chain(r.calls.iter().map(|(_, s)| s)) {
        assert!(!e.seeds.contains(s));
    }
    let c = cells
        .iter()
        .find(|c| c.task == "feeding" && c.arch == Arch::Pact && c.dim == 128 && c.te)
        .unwrap();
    assert_eq!((c.trials, c.successes, c.train_steps), (8, 5, 3));
    let json: Vec<TableCell> =
        serde_json::from_str(&std::fs::read_to_string(p.out.join("results.json")).unwrap())
            .unwrap();
    assert_eq!(json, cells);
    let md = std::fs::read_to_string(p.out.join("table.md")).unwrap();
    // feeding dim 128: ACT 3/8, ACT+TE 4/8, PACT 4/8, PACT+TE 5/8.
    assert!(
        md.contains("| 128 | 38 % [14–69] | 50 % [22–78] | 50 % [22–78] | **62 % [31–86]** |"),
        "{md}"
    );
    assert!(md.contains("### Wiping"));
    for f in [
        "plots/success_vs_dim_feeding.png",
        "plots/success_vs_dim_wiping.png",
        "plots/te_vs_raw_feeding-pact-32.png",
        "paper_comparison.md",
    ] {
        assert!(p.out.join(f).exists(), "{f} missing");
    }
    use crate::report::testutil::assert_png_legible;
    assert_png_legible(
        &p.out.join("plots/te_vs_raw_feeding-pact-32.png"),
        1000,
        560,
    );
    assert_png_legible(&p.out.join("plots/success_vs_dim_wiping.png"), 900, 600);
    let finished = events
        .iter()
        .filter(|e| matches!(e, TableEvent::Finished { .. }))
        .count();
    assert_eq!(finished, p.total_units());
    assert!(matches!(
        events
            .iter()
            .rev()
            .find(|e| matches!(e, TableEvent::Finished { .. })),
        Some(TableEvent::Finished {
            done: 26,
            total: 26,
            ..
        })
    ));
}

#[test]
fn two_workers_share_the_run_and_write_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&dir.path().join("results"));
    let mut r = FakeRecorder::default();
    let (mut t1, mut e1) = (FakeTrainer::default(), FakeEvaluator::default());
    let (mut t2, mut e2) = (FakeTrainer::default(), FakeEvaluator::default());
    let mut finished = 0;
    let mut started: Vec<String> = Vec::new();
    let cells = run_table(
        &p,
        &mut r,
        &mut [
            Worker {
                trainer: &mut t1,
                evaluator: &mut e1,
            },
            Worker {
                trainer: &mut t2,
                evaluator: &mut e2,
            },
        ],
        &mut |ev| match ev {
            TableEvent::Finished { .. } => finished += 1,
            TableEvent::Started { what, .. } if what.starts_with("train ") => started.push(what),
            _ => {}
        },
    )
    .unwrap();
    // Every model trained exactly once, by one worker or the other.
    let mut trained: Vec<String> = t1.calls.iter().chain(&t2.calls).cloned().collect();
    trained.sort();
    let mut want: Vec<String> = p.train_jobs().iter().map(|j| j.key()).collect();
    want.sort();
    assert_eq!(trained, want);
    assert_eq!(e1.calls.len() + e2.calls.len(), 16);
    assert_eq!(finished, p.total_units());
    // Largest models first. Each worker takes its models one after another from the
    // largest-first queue, so its own sequence never grows in dim (the two workers' Started
    // events may interleave in either order, so their merged order is not checked); the
    // first two models handed out are dim-128 ones, so the first event is one of them.
    assert!(started[0].contains("dim 128"), "{started:?}");
    for calls in [&t1.calls, &t2.calls] {
        let dims: Vec<usize> = calls
            .iter()
            .map(|k| k.rsplit('-').next().unwrap().parse().unwrap())
            .collect();
        assert!(dims.windows(2).all(|w| w[0] >= w[1]), "{calls:?}");
    }
    // The same table as a sequential run.
    let seq_dir = tempfile::tempdir().unwrap();
    let sp = plan(&seq_dir.path().join("results"));
    let (mut r, mut t, mut e) = (
        FakeRecorder::default(),
        FakeTrainer::default(),
        FakeEvaluator::default(),
    );
    let seq = run_table(
        &sp,
        &mut r,
        &mut [Worker {
            trainer: &mut t,
            evaluator: &mut e,
        }],
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(cells, seq);
    assert_eq!(
        std::fs::read_to_string(p.out.join("table.md")).unwrap(),
        std::fs::read_to_string(sp.out.join("table.md")).unwrap()
    );
}

#[test]
fn a_rerun_skips_finished_work_and_resumes_after_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&dir.path().join("results"));
    let (mut r, mut e) = (FakeRecorder::default(), FakeEvaluator::default());
    let mut t = FakeTrainer {
        fail_on: Some("wiping-act-32".into()),
        ..Default::default()
    };
    let err = run_table(
        &p,
        &mut r,
        &mut [Worker {
            trainer: &mut t,
            evaluator: &mut e,
        }],
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("training wiping ACT dim 32") && err.contains("simulated crash"),
        "{err}"
    );
    assert_eq!(e.calls.len(), 8);
    // The partial table is already on disk.
    let partial: Vec<TableCell> =
        serde_json::from_str(&std::fs::read_to_string(p.out.join("results.json")).unwrap())
            .unwrap();
    assert_eq!(partial.len(), 8);
    // The run resumes from an older pact's state file name too (renamed to the new one).
    std::fs::rename(
        p.out.join("table_state.json"),
        p.out.join("bench_state.json"),
    )
    .unwrap();

    let (mut r2, mut t2, mut e2) = (
        FakeRecorder::default(),
        FakeTrainer::default(),
        FakeEvaluator::default(),
    );
    let mut skipped = 0;
    let cells = run_table(
        &p,
        &mut r2,
        &mut [Worker {
            trainer: &mut t2,
            evaluator: &mut e2,
        }],
        &mut |ev| {
            if matches!(ev, TableEvent::Skipped { .. }) {
                skipped += 1
            }
        },
    )
    .unwrap();
    assert!(r2.calls.is_empty(), "datasets re-recorded: {:?}", r2.calls);
    assert!(p.out.join("table_state.json").exists() && !p.out.join("bench_state.json").exists());
    assert_eq!(
        t2.calls,
        [
            "wiping-act-32",
            "wiping-pact-32",
            "wiping-act-128",
            "wiping-pact-128"
        ]
    );
    assert_eq!(e2.calls.len(), 8);
    assert_eq!(skipped, 2 + 4 + 8);
    assert_eq!(cells.len(), 16);

    // A third run does nothing new.
    let (mut r3, mut t3, mut e3) = (
        FakeRecorder::default(),
        FakeTrainer::default(),
        FakeEvaluator::default(),
    );
    run_table(
        &p,
        &mut r3,
        &mut [Worker {
            trainer: &mut t3,
            evaluator: &mut e3,
        }],
        &mut |_| {},
    )
    .unwrap();
    assert!(r3.calls.is_empty() && t3.calls.is_empty() && e3.calls.is_empty());
}

#[test]
fn a_results_dir_from_other_settings_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&dir.path().join("results"));
    let (mut r, mut t, mut e) = (
        FakeRecorder::default(),
        FakeTrainer::default(),
        FakeEvaluator::default(),
    );
    run_table(
        &p,
        &mut r,
        &mut [Worker {
            trainer: &mut t,
            evaluator: &mut e,
        }],
        &mut |_| {},
    )
    .unwrap();
    let mut other = p.clone();
    other.trials = 9;
    let err = run_table(
        &other,
        &mut r,
        &mut [Worker {
            trainer: &mut t,
            evaluator: &mut e,
        }],
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("trials 8 vs 9") && err.contains("table_state.json"),
        "{err}"
    );
}

#[test]
fn the_trace_uses_the_smallest_pact_model() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(dir.path());
    assert_eq!(trace_job(&p).unwrap().key(), "feeding-pact-32");
    let mut act_only = p.clone();
    act_only.archs = vec![Arch::Act];
    assert_eq!(trace_job(&act_only).unwrap().key(), "feeding-act-32");
}
