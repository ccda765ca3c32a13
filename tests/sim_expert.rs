//! Scripted expert episodes: success rate over seeds, determinism (same seed → identical frames
//! and report), variety (different seeds → different scenes), stage names.

use pact::control::bench::expert::{builtin_session, run_expert_episode, EpisodeReport};
use pact::robot::sim::TaskKind;

fn episode(task: TaskKind, seed: u64, keep_frames: bool) -> (EpisodeReport, Vec<Vec<u8>>) {
    let session = builtin_session(task);
    let mut frames = Vec::new();
    let report = run_expert_episode(&session, task, seed, |step, bench| -> Result<(), String> {
        if keep_frames && step % 15 == 0 {
            for cam in bench.cameras.iter_mut() {
                let f = cam.latest().ok_or("camera delivered no frame")?;
                frames.push(f.rgb.as_ref().clone());
            }
        }
        Ok(())
    })
    .expect("bench builds")
    .expect("no callback error");
    (report, frames)
}

#[test]
fn expert_succeeds_on_twenty_seeds_of_every_task() {
    for task in TaskKind::ALL {
        let mut failures = Vec::new();
        for seed in 1000..1020 {
            let (r, _) = episode(task, seed, false);
            if !r.success {
                failures.push(format!(
                    "{seed}: {:?} progress {}",
                    r.stages_reached, r.progress
                ));
            }
            assert!(
                r.sim_time_s < r.time_limit_s * 0.8,
                "{task:?} {seed} needs {} s",
                r.sim_time_s
            );
        }
        // ≥ 98 % over 100 seeds allows 2 failures; over 20 seeds we allow none of the first 20.
        assert!(failures.is_empty(), "{task:?} failed on {failures:?}");
    }
}

#[test]
fn every_stage_is_reached_in_order_and_named() {
    let expected: [(TaskKind, &[&str]); 3] = [
        (
            TaskKind::Feeding,
            &["scoop_1", "feed_1", "scoop_2", "feed_2", "rest"],
        ),
        (
            TaskKind::Wiping,
            &["contact", "half_clean", "clean", "rest"],
        ),
        (
            TaskKind::Fetching,
            &["reach", "grasp", "lift", "place", "rest"],
        ),
    ];
    for (task, stages) in expected {
        let (r, _) = episode(task, 1234, false);
        assert_eq!(r.stages_reached, stages, "{task:?}");
        assert_eq!(r.task, task.name());
    }
}

#[test]
fn same_seed_gives_byte_identical_frames_and_report() {
    for task in TaskKind::ALL {
        let (a, fa) = episode(task, 1007, true);
        let (b, fb) = episode(task, 1007, true);
        assert!(!fa.is_empty());
        assert!(
            fa == fb,
            "{task:?}: frames differ between two runs of one seed"
        );
        // Everything but the wall-clock speed is determined by the seed.
        let strip = |r: &EpisodeReport| EpisodeReport {
            steps_per_s: 0.0,
            ..r.clone()
        };
        assert_eq!(strip(&a), strip(&b));
        let ja = serde_json::to_value(strip(&a)).unwrap();
        let jb = serde_json::to_value(strip(&b)).unwrap();
        assert_eq!(ja, jb);
    }
}

#[test]
fn different_seeds_give_different_scenes() {
    for task in TaskKind::ALL {
        let (_, fa) = episode(task, 1001, true);
        let (_, fb) = episode(task, 1002, true);
        // The very first frames (arm at rest in both) already differ: the scene moved.
        assert_ne!(
            fa[0], fb[0],
            "{task:?}: first top frame identical for two seeds"
        );
    }
}
