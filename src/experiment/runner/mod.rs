//! Drives a table run: record each task's demonstrations, train each model, evaluate each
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

use super::plan::{EvalJob, TablePlan, TrainJob};
use super::stages::{ActionTrace, Evaluator, Recorder, Trainer};
use super::state::{DatasetDone, ModelDone, TableState};
use super::ExperimentError;
use crate::report::table::{render_table_md, write_atomic, write_results_json, Arch, TableCell};
use crate::report::{line_plot, paper::render_comparison_md, success_vs_dim, Series};

/// Progress of a run, for the front end. `done`/`total` count units (datasets, models,
/// evaluation cells) over the whole run.
#[derive(Debug, Clone, PartialEq)]
pub enum TableEvent {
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
        cell: Option<TableCell>,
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
    plan: &'p TablePlan,
    state: Mutex<TableState>,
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
    fn lock(&self) -> Result<std::sync::MutexGuard<'_, TableState>, ExperimentError> {
        self.state.lock().map_err(|_| ExperimentError::State {
            path: TableState::path(&self.plan.out),
            message: "a worker panicked while holding the progress state".into(),
        })
    }
}

/// Run (or resume) the table run described by `plan`, writing into `plan.out`, with one thread
/// per worker (models are handed out largest first when there are several, so the run ends
/// with small ones). Returns the finished cells in `results.json` order.
pub fn run_table(
    plan: &TablePlan,
    recorder: &mut dyn Recorder,
    workers: &mut [Worker<'_>],
    on_event: &mut dyn FnMut(TableEvent),
) -> Result<Vec<TableCell>, ExperimentError> {
    if workers.is_empty() {
        return Err(ExperimentError::Plan(
            "a table run needs at least one worker".into(),
        ));
    }
    std::fs::create_dir_all(&plan.out).map_err(|e| ExperimentError::State {
        path: plan.out.clone(),
        message: format!("cannot create the results directory: {e}"),
    })?;
    let shared = Shared {
        plan,
        state: Mutex::new(TableState::open(plan)?),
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
    let (tx, rx) = mpsc::channel::<TableEvent>();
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
                    Err(ExperimentError::Plan("a table worker panicked".into()))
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
            path: TableState::path(&plan.out),
            message: "a worker panicked while holding the progress state".into(),
        })?;

    let cells = st.results();
    for p in write_tables(plan, &cells)? {
        on_event(TableEvent::Wrote { path: p });
    }
    for task in &plan.tasks {
        if cells.iter().any(|c| &c.task == task) {
            let p = plan
                .out
                .join("plots")
                .join(format!("success_vs_dim_{task}.png"));
            success_vs_dim(&p, task, &cells)?;
            on_event(TableEvent::Wrote { path: p });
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
        on_event(TableEvent::Wrote { path: p });
    }
    Ok(cells)
}

/// Record every task's demonstrations that are not on disk yet.
fn record_all(
    sh: &Shared<'_>,
    recorder: &mut dyn Recorder,
    send: &dyn Fn(TableEvent),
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
    tx: &mpsc::Sender<TableEvent>,
) -> Result<(), ExperimentError> {
    // A closed channel only means nobody listens any more; the work still counts.
    let send = |ev: TableEvent| {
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
    send: &dyn Fn(TableEvent),
    body: impl FnOnce(Instant) -> Result<(f64, Option<TableCell>), ExperimentError>,
) -> Result<(), ExperimentError> {
    if finished_before {
        send(TableEvent::Skipped {
            done: sh.tick(),
            total: sh.total,
            what,
        });
        return Ok(());
    }
    send(TableEvent::Started {
        done: sh.done(),
        total: sh.total,
        what: what.clone(),
    });
    let (seconds, cell) = body(Instant::now())?;
    send(TableEvent::Finished {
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
    send: &dyn Fn(TableEvent),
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
                    send(TableEvent::TrainStep {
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
    send: &dyn Fn(TableEvent),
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
        let cell = TableCell::new(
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
pub fn trace_job(plan: &TablePlan) -> Option<TrainJob> {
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
fn write_tables(plan: &TablePlan, cells: &[TableCell]) -> Result<Vec<PathBuf>, ExperimentError> {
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
mod tests;
