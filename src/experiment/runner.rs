//! Drives a bench run: record each task's demonstrations, train each model, evaluate each
//! cell with TE on and off, and after every cell rewrite `table.md`, `results.json` and
//! `paper_comparison.md`; at the end draw the success-vs-dim plots and the TE vs raw trace.
//! Every finished unit is recorded in the state file first, so a rerun skips it. Several
//! workers (threads, each with its own trainer and evaluator) can share one run.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::Instant;

use super::plan::{BenchPlan, EvalJob, TrainJob};
use super::stages::{ActionTrace, Evaluator, Recorder, Trainer};
use super::state::{BenchState, DatasetDone, ModelDone};
use super::ExperimentError;
use crate::report::table::{render_table_md, write_atomic, write_results_json, Arch, BenchCell};
use crate::report::{line_plot, paper::render_comparison_md, success_vs_dim, Series};

/// Progress of a run, for the front end. `done`/`total` count units (datasets, models,
/// evaluation cells) over the whole run.
#[derive(Debug, Clone, PartialEq)]
pub enum BenchEvent {
    /// Already finished in an earlier run.
    Skipped {
        done: usize,
        total: usize,
        what: String,
    },
    Started {
        done: usize,
        total: usize,
        what: String,
    },
    TrainStep {
        what: String,
        step: usize,
        steps: usize,
    },
    Finished {
        done: usize,
        total: usize,
        what: String,
        seconds: f64,
        cell: Option<BenchCell>,
    },
    Wrote {
        path: PathBuf,
    },
}

/// One worker of a run: its own trainer and evaluator (a run with several workers trains and
/// evaluates that many models at once, each on its own thread).
pub struct Worker<'a> {
    pub trainer: &'a mut (dyn Trainer + Send),
    pub evaluator: &'a mut (dyn Evaluator + Send),
}

/// What the workers share: the state file, the unit counter, the stop flag.
struct Shared<'p> {
    plan: &'p BenchPlan,
    state: Mutex<BenchState>,
    done: AtomicUsize,
    total: usize,
    failed: AtomicBool,
}

impl Shared<'_> {
    fn tick(&self) -> usize {
        self.done.fetch_add(1, Ordering::SeqCst) + 1
    }
    fn done(&self) -> usize {
        self.done.load(Ordering::SeqCst)
    }
    fn lock(&self) -> Result<std::sync::MutexGuard<'_, BenchState>, ExperimentError> {
        self.state.lock().map_err(|_| ExperimentError::State {
            path: BenchState::path(&self.plan.out),
            message: "a worker panicked while holding the progress state".into(),
        })
    }
}

/// Run (or resume) the bench described by `plan`, writing into `plan.out`, with one thread
/// per worker (models are handed out largest first when there are several, so the run ends
/// with small ones). Returns the finished cells in `results.json` order.
pub fn run_bench(
    plan: &BenchPlan,
    recorder: &mut dyn Recorder,
    workers: &mut [Worker<'_>],
    on_event: &mut dyn FnMut(BenchEvent),
) -> Result<Vec<BenchCell>, ExperimentError> {
    if workers.is_empty() {
        return Err(ExperimentError::Plan(
            "a bench run needs at least one worker".into(),
        ));
    }
    std::fs::create_dir_all(&plan.out).map_err(|e| ExperimentError::State {
        path: plan.out.clone(),
        message: format!("cannot create the results directory: {e}"),
    })?;
    let shared = Shared {
        plan,
        state: Mutex::new(BenchState::open(plan)?),
        done: AtomicUsize::new(0),
        total: plan.total_units(),
        failed: AtomicBool::new(false),
    };
    {
        let sink = RefCell::new(&mut *on_event);
        record_all(&shared, recorder, &|ev| (sink.borrow_mut())(ev))?;
    }

    let mut jobs: VecDeque<TrainJob> = plan.train_jobs().into();
    if workers.len() > 1 {
        jobs.make_contiguous()
            .sort_by_key(|j| std::cmp::Reverse(j.dim));
    }
    let queue = Mutex::new(jobs);
    let (tx, rx) = mpsc::channel::<BenchEvent>();
    let results: Vec<Result<(), ExperimentError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = workers
            .iter_mut()
            .map(|w| {
                let tx = tx.clone();
                let (shared, queue) = (&shared, &queue);
                scope.spawn(move || {
                    let r = work(shared, queue, w, &tx);
                    if r.is_err() {
                        shared.failed.store(true, Ordering::SeqCst);
                    }
                    r
                })
            })
            .collect();
        drop(tx);
        for ev in rx {
            on_event(ev);
        }
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(ExperimentError::Plan("a bench worker panicked".into()))
                })
            })
            .collect()
    });
    for r in results {
        r?;
    }
    let mut st = shared
        .state
        .into_inner()
        .map_err(|_| ExperimentError::State {
            path: BenchState::path(&plan.out),
            message: "a worker panicked while holding the progress state".into(),
        })?;

    let cells = st.results();
    for p in write_tables(plan, &cells)? {
        on_event(BenchEvent::Wrote { path: p });
    }
    for task in &plan.tasks {
        if cells.iter().any(|c| &c.task == task) {
            let p = plan
                .out
                .join("plots")
                .join(format!("success_vs_dim_{task}.png"));
            success_vs_dim(&p, task, &cells)?;
            on_event(BenchEvent::Wrote { path: p });
        }
    }
    if let Some(job) = trace_job(plan) {
        let p = plan
            .out
            .join("plots")
            .join(format!("te_vs_raw_{}.png", job.key()));
        if !st.trace_done || !p.exists() {
            let dir = plan.model_dir(&job);
            let trace = workers[0]
                .evaluator
                .action_trace(&job, &dir, plan.trace_seed(&job.task))
                .map_err(|source| ExperimentError::Eval {
                    job: format!("{job} (TE vs raw trace)"),
                    checkpoint: dir.clone(),
                    source,
                })?;
            plot_trace(&p, &job, &trace)?;
            st.trace_done = true;
            st.save()?;
        }
        on_event(BenchEvent::Wrote { path: p });
    }
    Ok(cells)
}

/// Record every task's demonstrations that are not on disk yet.
fn record_all(
    sh: &Shared<'_>,
    recorder: &mut dyn Recorder,
    send: &dyn Fn(BenchEvent),
) -> Result<(), ExperimentError> {
    let plan = sh.plan;
    for task in &plan.tasks {
        let what = format!("record {} demos of {task}", plan.demos);
        let root = plan.dataset_dir(task);
        let finished = sh.lock()?.datasets.contains_key(task) && root.exists();
        unit(sh, what, finished, send, |t0| {
            // A directory without a state entry is a recording that was cut short.
            remove_partial(&root)?;
            let seed = plan.record_seed(task);
            let frames = recorder
                .record(task, plan.demos, seed, &root)
                .map_err(|source| ExperimentError::Record {
                    task: task.clone(),
                    root: root.clone(),
                    source,
                })?;
            let seconds = t0.elapsed().as_secs_f64();
            let mut st = sh.lock()?;
            st.datasets.insert(
                task.clone(),
                DatasetDone {
                    demos: plan.demos,
                    frames,
                    seed,
                    seconds,
                },
            );
            st.save()?;
            Ok((seconds, None))
        })?;
    }
    Ok(())
}

/// A worker's loop: take the next model, train it unless done, evaluate its cells.
fn work(
    sh: &Shared<'_>,
    queue: &Mutex<VecDeque<TrainJob>>,
    w: &mut Worker<'_>,
    tx: &mpsc::Sender<BenchEvent>,
) -> Result<(), ExperimentError> {
    // A closed channel only means nobody listens any more; the work still counts.
    let send = |ev: BenchEvent| {
        let _ = tx.send(ev);
    };
    loop {
        if sh.failed.load(Ordering::SeqCst) {
            return Ok(());
        }
        let Some(job) = queue.lock().ok().and_then(|mut q| q.pop_front()) else {
            return Ok(());
        };
        train_one(sh, &job, w, &send)?;
        for ev in sh.plan.eval_jobs(&job) {
            evaluate_one(sh, &job, &ev, w, &send)?;
        }
    }
}

/// A worker's unit of work with its events: `Skipped` when an earlier run finished it, else
/// `Started`, then `body(start)` — which does the work, records it in the state and returns
/// its seconds and cell — then `Finished`.
fn unit(
    sh: &Shared<'_>,
    what: String,
    finished_before: bool,
    send: &dyn Fn(BenchEvent),
    body: impl FnOnce(Instant) -> Result<(f64, Option<BenchCell>), ExperimentError>,
) -> Result<(), ExperimentError> {
    if finished_before {
        send(BenchEvent::Skipped {
            done: sh.tick(),
            total: sh.total,
            what,
        });
        return Ok(());
    }
    send(BenchEvent::Started {
        done: sh.done(),
        total: sh.total,
        what: what.clone(),
    });
    let (seconds, cell) = body(Instant::now())?;
    send(BenchEvent::Finished {
        done: sh.tick(),
        total: sh.total,
        what,
        seconds,
        cell,
    });
    Ok(())
}

fn train_one(
    sh: &Shared<'_>,
    job: &TrainJob,
    w: &mut Worker<'_>,
    send: &dyn Fn(BenchEvent),
) -> Result<(), ExperimentError> {
    let plan = sh.plan;
    let dir = plan.model_dir(job);
    let what = format!("train {job} ({} steps)", job.steps);
    let finished = sh.lock()?.models.contains_key(&job.key()) && dir.exists();
    unit(sh, what, finished, send, |t0| {
        let label = job.to_string();
        let summary = w
            .trainer
            .train(
                job,
                &plan.dataset_dir(&job.task),
                &dir,
                &mut |step, steps| {
                    send(BenchEvent::TrainStep {
                        what: label.clone(),
                        step,
                        steps,
                    })
                },
            )
            .map_err(|source| ExperimentError::Train {
                job: job.to_string(),
                out: dir.clone(),
                source,
            })?;
        let seconds = t0.elapsed().as_secs_f64();
        let mut st = sh.lock()?;
        st.models.insert(
            job.key(),
            ModelDone {
                steps: summary.steps,
                seed: job.seed,
                seconds,
                val_loss: summary.val_loss,
            },
        );
        st.save()?;
        Ok((seconds, None))
    })
}

fn evaluate_one(
    sh: &Shared<'_>,
    job: &TrainJob,
    ev: &EvalJob,
    w: &mut Worker<'_>,
    send: &dyn Fn(BenchEvent),
) -> Result<(), ExperimentError> {
    let plan = sh.plan;
    let dir = plan.model_dir(job);
    let what = format!("evaluate {ev} ({} trials)", ev.trials);
    let finished = sh.lock()?.cells.contains_key(&ev.key());
    unit(sh, what, finished, send, |t0| {
        let r = w
            .evaluator
            .evaluate(ev, &dir)
            .map_err(|source| ExperimentError::Eval {
                job: ev.to_string(),
                checkpoint: dir.clone(),
                source,
            })?;
        let seconds = t0.elapsed().as_secs_f64();
        let mut st = sh.lock()?;
        let steps = st.models.get(&job.key()).map_or(job.steps, |m| m.steps);
        let cell = BenchCell::new(
            &job.task,
            job.arch,
            job.dim,
            ev.te,
            r.trials,
            r.successes,
            steps,
            job.seed,
        );
        st.cells.insert(ev.key(), (cell.clone(), seconds));
        st.save()?;
        write_tables(plan, &st.results())?;
        Ok((seconds, Some(cell)))
    })
}

/// The model whose TE vs raw trace is drawn: the smallest PACT model of the first task
/// (ACT when PACT is not in the plan).
pub fn trace_job(plan: &BenchPlan) -> Option<TrainJob> {
    let jobs = plan.train_jobs();
    let first = plan.tasks.first()?;
    let min_dim = *plan.dims.first()?;
    let of = |a: Arch| {
        jobs.iter()
            .find(|j| &j.task == first && j.dim == min_dim && j.arch == a)
            .cloned()
    };
    of(Arch::Pact).or_else(|| of(Arch::Act))
}

/// Write `table.md`, `results.json` and `paper_comparison.md`; returns their paths.
fn write_tables(plan: &BenchPlan, cells: &[BenchCell]) -> Result<Vec<PathBuf>, ExperimentError> {
    let tasks: Vec<&str> = plan.tasks.iter().map(|s| s.as_str()).collect();
    let json = plan.out.join("results.json");
    write_results_json(&json, cells)?;
    let table = plan.out.join("table.md");
    write_atomic(&table, render_table_md(cells, &tasks).as_bytes())?;
    let cmp = plan.out.join("paper_comparison.md");
    write_atomic(&cmp, render_comparison_md(cells, &tasks).as_bytes())?;
    Ok(vec![json, table, cmp])
}

fn plot_trace(path: &Path, job: &TrainJob, trace: &ActionTrace) -> Result<(), ExperimentError> {
    let fps = if trace.fps > 0.0 { trace.fps } else { 1.0 };
    let at = |v: &[f32]| {
        v.iter()
            .enumerate()
            .map(|(i, y)| (i as f64 / fps, *y as f64))
            .collect()
    };
    let title = format!(
        "{job}: {} command, raw chunk vs temporal ensemble",
        trace.joint
    );
    line_plot(
        path,
        &title,
        "time (s)",
        &format!("{} (deg)", trace.joint),
        &[
            Series::new("raw (first action of each chunk)", at(&trace.raw)),
            Series::new("temporal ensemble", at(&trace.ensembled)),
        ],
        &[],
    )?;
    Ok(())
}

fn remove_partial(root: &Path) -> Result<(), ExperimentError> {
    if root.exists() {
        std::fs::remove_dir_all(root).map_err(|e| ExperimentError::State {
            path: root.to_path_buf(),
            message: format!("cannot remove the unfinished recording: {e}"),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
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
        fn evaluate(
            &mut self,
            job: &EvalJob,
            checkpoint: &Path,
        ) -> Result<EvalSummary, StageError> {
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

    fn plan(out: &Path) -> BenchPlan {
        BenchPlan::new(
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
        let cells = run_bench(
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
        let json: Vec<BenchCell> =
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
            .filter(|e| matches!(e, BenchEvent::Finished { .. }))
            .count();
        assert_eq!(finished, p.total_units());
        assert!(matches!(
            events
                .iter()
                .rev()
                .find(|e| matches!(e, BenchEvent::Finished { .. })),
            Some(BenchEvent::Finished {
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
        let cells = run_bench(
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
                BenchEvent::Finished { .. } => finished += 1,
                BenchEvent::Started { what, .. } if what.starts_with("train ") => {
                    started.push(what)
                }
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
        // Largest models first: in the order they were handed out (whichever worker took
        // them), a task's dim-128 models all start before its dim-32 ones.
        assert!(started[0].contains("dim 128"), "{started:?}");
        for task in ["feeding", "wiping"] {
            let at = |dim: &str| {
                started
                    .iter()
                    .enumerate()
                    .filter(|(_, w)| w.contains(task) && w.contains(dim))
                    .map(|(i, _)| i)
                    .collect::<Vec<_>>()
            };
            let (wide, narrow) = (at("dim 128 "), at("dim 32 "));
            assert!(
                wide.len() == 2 && narrow.len() == 2 && wide.iter().max() < narrow.iter().min(),
                "{task}: {started:?}"
            );
        }
        // The same table as a sequential run.
        let seq_dir = tempfile::tempdir().unwrap();
        let sp = plan(&seq_dir.path().join("results"));
        let (mut r, mut t, mut e) = (
            FakeRecorder::default(),
            FakeTrainer::default(),
            FakeEvaluator::default(),
        );
        let seq = run_bench(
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
        let err = run_bench(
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
        let partial: Vec<BenchCell> =
            serde_json::from_str(&std::fs::read_to_string(p.out.join("results.json")).unwrap())
                .unwrap();
        assert_eq!(partial.len(), 8);

        let (mut r2, mut t2, mut e2) = (
            FakeRecorder::default(),
            FakeTrainer::default(),
            FakeEvaluator::default(),
        );
        let mut skipped = 0;
        let cells = run_bench(
            &p,
            &mut r2,
            &mut [Worker {
                trainer: &mut t2,
                evaluator: &mut e2,
            }],
            &mut |ev| {
                if matches!(ev, BenchEvent::Skipped { .. }) {
                    skipped += 1
                }
            },
        )
        .unwrap();
        assert!(r2.calls.is_empty(), "datasets re-recorded: {:?}", r2.calls);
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
        run_bench(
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
        run_bench(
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
        let err = run_bench(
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
            err.contains("trials 8 vs 9") && err.contains("bench_state.json"),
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
}
