//! A deterministic [`Snapshot`] of a simulated feeding run (fixed seed): joint angles,
//! patterned camera frames, traces with chunk seams, models and results. Used by the snapshot
//! tests, the key-sequence tests and the render benchmark, so they never need a bench.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg32;

use pact::camera::Frame;
use pact::control::snapshot::{
    ArmedMode, EpisodeView, JointsView, Level, LogEvent, LoopStats, ModelEntry, PhaseSaliencyPoint,
    PhaseSaliencyView, PhaseView, PolicyView, RecordPhase, ResultCell, SafetyState, Snapshot,
    TraceSample,
};
use pact::robot::{JointLimit, Joints, MotorHealth, NUM_JOINTS};

/// SO-101-like joint limits (degrees; gripper 0–100).
pub const FIXTURE_LIMITS: [JointLimit; NUM_JOINTS] = [
    JointLimit {
        min: -110.0,
        max: 110.0,
    },
    JointLimit {
        min: -100.0,
        max: 100.0,
    },
    JointLimit {
        min: -97.0,
        max: 97.0,
    },
    JointLimit {
        min: -95.0,
        max: 95.0,
    },
    JointLimit {
        min: -160.0,
        max: 160.0,
    },
    JointLimit {
        min: 0.0,
        max: 100.0,
    },
];

fn pose(t: f64) -> Joints {
    let s = |f: f64, ph: f64| (t * f + ph).sin() as f32;
    [
        35.0 * s(0.7, 0.0),
        -20.0 + 30.0 * s(0.9, 1.0),
        40.0 + 25.0 * s(1.1, 2.0),
        // wrist_flex rides close to its upper limit: the near-limit warning
        88.0 + 3.0 * s(1.3, 0.5),
        10.0 * s(0.5, 3.0),
        50.0 + 40.0 * s(0.6, 1.5),
    ]
}

fn frame(w: u32, h: u32, seed: u64, variant: u8, t: f64) -> Frame {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let cx = w as f32 * (0.5 + 0.25 * (t as f32 * 0.7).sin());
    let cy = h as f32 * 0.55;
    let r = h as f32 * 0.22;
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f32, y as f32);
            let inside = (xf - cx).powi(2) + (yf - cy).powi(2) < r * r;
            let px = if inside {
                [230, 120, 40]
            } else if variant == 0 {
                // top view: table gradient with a grid
                let grid = x % 16 == 0 || y % 16 == 0;
                let g = (60 + y * 120 / h) as u8;
                if grid {
                    [200, 200, 210]
                } else {
                    [40, g, (90 + (seed % 50)) as u8]
                }
            } else {
                // side view: wall / table split with stripes
                if y < h / 2 {
                    let stripe = (x / 8) % 2 == 0;
                    if stripe {
                        [150, 150, 170]
                    } else {
                        [120, 120, 140]
                    }
                } else {
                    [90, 60, 30]
                }
            };
            rgb.extend_from_slice(&px);
        }
    }
    Frame {
        width: w,
        height: h,
        rgb: Arc::new(rgb),
        captured_at: t,
        seq: (t * 30.0) as u64,
    }
}

/// The fixture: an armed recording on the simulated feeding task, frame 312 of 1200.
pub fn demo_snapshot(seed: u64) -> Snapshot {
    let mut rng = Pcg32::seed_from_u64(seed);
    let fps = 30.0;
    let frame_idx = 312usize;
    let t = frame_idx as f64 / fps;
    let follower = pose(t);
    let leader = pose(t + 0.08);
    let goal = pose(t + 0.04);
    let mut health = [MotorHealth::default(); NUM_JOINTS];
    for (i, h) in health.iter_mut().enumerate() {
        h.temperature_c = 32.0 + 2.0 * i as f32 + rng.random_range(0.0..1.0f32).round();
        h.load_pct = 8.0 + 9.0 * i as f32 * if i % 2 == 0 { 1.0 } else { -1.0 };
        h.voltage_v = 12.1;
    }
    health[2].temperature_c = 58.0;
    health[1].load_pct = -82.0;

    let mut traces = VecDeque::new();
    let n = 120;
    for k in 0..n {
        let ts = t - (n - 1 - k) as f64 / fps;
        let measured = pose(ts);
        let mut raw = pose(ts + 0.05);
        for v in raw.iter_mut() {
            *v += rng.random_range(-6.0..6.0f32);
        }
        let smoothed = pose(ts + 0.045);
        traces.push_back(TraceSample {
            t: ts,
            raw: Some(raw),
            smoothed: Some(smoothed),
            measured,
            seam: k % 25 == 0,
        });
    }

    let stages: Vec<String> = [
        "reach bowl",
        "scoop",
        "to mouth",
        "scoop again",
        "to mouth",
        "rest",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();

    let events = VecDeque::from(vec![
        LogEvent {
            t: 0.0,
            level: Level::Info,
            message: "session sim-feeding: bench sim so101, 2 cameras".into(),
            count: 1,
        },
        LogEvent {
            t: 2.1,
            level: Level::Info,
            message: "episode 2 saved (1200 frames)".into(),
            count: 1,
        },
        LogEvent {
            t: 8.7,
            level: Level::Warn,
            message: "elbow_flex temperature 58.0 °C (limit 65.0)".into(),
            count: 1,
        },
    ]);

    let model = |name: &str, arch: &str, dim: usize, params: usize, loss: f64, score| ModelEntry {
        dir: PathBuf::from(format!("models/{name}")),
        name: name.to_string(),
        arch: arch.to_string(),
        dim,
        num_parameters: params,
        dataset: "local/sim-feeding".to_string(),
        task: "feeding".to_string(),
        val_loss: Some(loss),
        trial_score: score,
    };
    let models = vec![
        model(
            "act-d64-feeding",
            "act",
            64,
            1_204_480,
            0.0712,
            Some((7, 10)),
        ),
        model(
            "pact-d64-feeding",
            "pact",
            64,
            1_204_544,
            0.0655,
            Some((9, 10)),
        ),
        model("act-d128-feeding", "act", 128, 3_020_160, 0.0583, None),
        model(
            "pact-d256-feeding",
            "pact",
            256,
            9_781_504,
            0.0497,
            Some((4, 5)),
        ),
    ];

    let cell = |task: &str, arch: &str, dim, te, trials, successes, partials| ResultCell {
        task: task.to_string(),
        arch: arch.to_string(),
        dim,
        te,
        trials,
        successes,
        partials,
        ..ResultCell::default()
    };
    let results = vec![
        cell("feeding", "act", 64, true, 10, 7, 1),
        cell("feeding", "pact", 64, true, 10, 9, 0),
        cell("feeding", "act", 128, false, 8, 4, 2),
        cell("feeding", "pact", 256, false, 5, 4, 0),
        cell("wiping", "pact", 64, true, 6, 6, 0),
    ];

    Snapshot {
        seq: 9_360 + seed,
        t,
        backend: "sim".to_string(),
        session_name: "sim-feeding".to_string(),
        task: Some("feeding".to_string()),
        safety: SafetyState::Armed(ArmedMode::Record),
        joints: JointsView {
            follower,
            leader: Some(leader),
            goal: Some(goal),
            limits: FIXTURE_LIMITS,
            health,
        },
        phase: PhaseView {
            frame: frame_idx,
            max_frames: 1200,
            phase: frame_idx as f32 / 1200.0,
            stages,
            stage_index: Some(1),
        },
        traces: Arc::new(traces),
        episode: EpisodeView {
            index: 3,
            total: 50,
            frame: frame_idx,
            elapsed_s: t,
            record_phase: Some(RecordPhase::Episode),
            remaining_s: 40.0 - t,
            successes: 2,
            failures: 1,
            partials: 1,
            dataset_episodes: 3,
            dataset_frames: 3_587,
        },
        cameras: vec![frame(128, 96, seed, 0, t), frame(128, 96, seed, 1, t)],
        stats: LoopStats {
            nominal_hz: 30.0,
            achieved_hz: 29.97,
            inference_p50_ms: Some(12.4),
            inference_p99_ms: Some(19.8),
            inference_overruns: 0,
            bus_errors: 2,
            per_motor_errors: [0, 0, 2, 0, 0, 0],
            missed_deadlines: 0,
            estop_latency_ms: None,
        },
        policy: Some(PolicyView {
            name: "pact-d64-feeding".to_string(),
            arch: "pact".to_string(),
            dim: 64,
            temporal_ensemble: true,
            te_coeff: Some(0.01),
            chunk_size: 100,
            n_action_steps: 1,
            queue_depth: 0,
        }),
        events: Arc::new(events),
        pending_trial: None,
        preflight_failures: Vec::new(),
        replay_episodes: vec![(0, 1200), (1, 1187), (2, 1200)],
        recorded_episodes: [(1200, false), (1187, true), (1200, false)]
            .iter()
            .enumerate()
            .map(|(index, &(frames, failed))| pact::dataset::EpisodeSummary {
                index,
                frames,
                failed,
            })
            .collect(),
        replay: None,
        models: Arc::new(models),
        selected_model: Some(1),
        results: Arc::new(results),
        calibration: Default::default(),
        phase_saliency: Some(Arc::new(PhaseSaliencyView {
            points: (0..40)
                .map(|i| PhaseSaliencyPoint {
                    frame: frame_idx.saturating_sub((39 - i) * 7),
                    phase: frame_idx.saturating_sub((39 - i) * 7) as f32 / 1200.0,
                    gradient: 20.0 * ((i as f32) / 6.0).sin() + 4.0 * (i as f32 / 2.0).cos(),
                    ms: 31.5,
                })
                .collect(),
            no_phase_input: false,
            error: None,
        })),
    }
}

/// The fixture latched in an e-stop.
pub fn estopped_snapshot(seed: u64) -> Snapshot {
    let mut s = demo_snapshot(seed);
    s.safety = SafetyState::EStopped {
        reason: "operator pressed Space".to_string(),
        acknowledged: false,
    };
    s.stats.estop_latency_ms = Some(1.8);
    s.joints.goal = None;
    s
}

/// The fixture late in an operator's day (t = 124 s), just e-stopped: a long event log
/// whose older entries wrap onto two or three rows, a flood of inference overruns folded by
/// the log into one "×12" entry, then a trial end and the e-stop as the newest events.
pub fn busy_day_snapshot(seed: u64) -> Snapshot {
    use pact::control::events::EventLog;
    let mut s = estopped_snapshot(seed);
    s.t = 124.0;
    let mut log = EventLog::new();
    log.info(0.0, "session sim-feeding: bench sim so101, 2 cameras");
    log.warn(
        1.2,
        "pre-flight refused to arm Policy: camera `wrist`: model expects it | bench has no such camera (have: top, side)",
    );
    log.info(
        3.0,
        "loaded policy pact-d64-feeding (PACT d=64, chunk 100, TE on)",
    );
    for k in 0..4 {
        let t0 = 5.0 + 24.0 * k as f64;
        log.info(t0, "armed: Policy at 30 fps");
        log.warn(
            t0 + 6.5,
            "watchdog StaleFrame: camera `side`: newest frame is 412 ms old (limit 200 ms): holding",
        );
        log.info(
            t0 + 18.0,
            format!("trial {k} ended (Success) after 540 frames; auto score Some(Success)"),
        );
        log.info(t0 + 18.1, "parking (mode finished)");
        log.info(t0 + 20.0, "parked: torque off");
        log.info(
            t0 + 22.0,
            format!("trial {k} scored Success by the operator: spoon reached the mouth, a little spilled"),
        );
    }
    log.info(101.0, "armed: Policy at 30 fps");
    for i in 0..12 {
        log.warn(
            110.3 + 0.1 * i as f64,
            "watchdog InferenceOverrun: inference slower than the control period: reusing the ensemble",
        );
    }
    log.info(
        123.2,
        "trial 4 ended (OperatorStopped) after 662 frames; auto score Some(Fail)",
    );
    log.error(
        124.0,
        "E-STOP (operator pressed Space): torque off in 1.80 ms",
    );
    s.events = log.shared();
    s
}

/// The fixture on a real SO-101 bench (both arms calibratable), disarmed, with the follower's
/// calibration at the direction check when `mid_procedure`, or idle otherwise.
pub fn calibrating_snapshot(seed: u64, mid_procedure: bool) -> Snapshot {
    use pact::control::snapshot::{CalibrationArm, CalibrationView};
    use pact::robot::calibration::procedure::{DirectionCheck, ProcedureView, Step};
    let mut s = demo_snapshot(seed);
    s.backend = "so101".to_string();
    s.safety = SafetyState::Disarmed;
    s.joints.goal = None;
    let procedure = mid_procedure.then(|| {
        (
            CalibrationArm::Follower,
            ProcedureView {
                kind: "so101_follower".into(),
                path: "/home/op/.cache/huggingface/lerobot/calibration/robots/so101_follower/bench.json"
                    .into(),
                step: Step::Direction { joint: 2 },
                raw: [2310, 1620, 2049, 2047, 3011, 2600],
                offsets: Some([-1399, -766, 1011, -877, 1512, 1316]),
                ranges: Some([
                    (874, 2979),
                    (970, 3048),
                    (1005, 3219),
                    (908, 3076),
                    (0, 4095),
                    (2021, 3469),
                ]),
                directions: [
                    Some(DirectionCheck {
                        before: 2047,
                        after: 2310,
                        ok: true,
                    }),
                    Some(DirectionCheck {
                        before: 1700,
                        after: 1620,
                        ok: false,
                    }),
                    None,
                    None,
                    None,
                    None,
                ],
                check_direction: true,
                problem: None,
            },
        )
    });
    s.calibration = CalibrationView {
        arms: vec![CalibrationArm::Follower, CalibrationArm::Leader],
        procedure,
    };
    s
}
