//! Simulated bench speed: one control tick (physics substeps to the next 30 fps tick + both
//! cameras rendered at 96×128), as the recorder and the policy evaluation drive it.

use criterion::{criterion_group, criterion_main, Criterion};

use pact::control::bench::expert::builtin_session;
use pact::control::bench::sim::build_sim_bench;
use pact::robot::sim::TaskKind;

fn sim_step(c: &mut Criterion) {
    for task in TaskKind::ALL {
        let mut session = builtin_session(task);
        if let Some(sim) = session.sim.as_mut() {
            sim.realtime = false;
            sim.seed = 1000;
        }
        for cam in session.cameras.iter_mut() {
            cam.width = 128;
            cam.height = 96;
        }
        let mut bench = match build_sim_bench(&session) {
            Ok(b) => b,
            Err(e) => panic!("{e}"),
        };
        let _ = bench.follower.connect();
        let dt = 1.0 / session.session.fps as f64;
        let limit = session.session.episode_time_s;
        c.bench_function(&format!("sim_step_render_2x96x128/{}", task.name()), |b| {
            b.iter(|| {
                if bench
                    .oracle
                    .as_ref()
                    .is_some_and(|o| o.status().elapsed_s > limit - 1.0)
                {
                    if let Some(o) = bench.oracle.as_mut() {
                        o.reset_episode(1000);
                    }
                }
                let goal = bench.leader.as_mut().and_then(|l| l.read().ok());
                if let Some(g) = goal {
                    let _ = bench.follower.send_action(&g);
                }
                let t = bench.clock.now() + dt;
                bench.clock.advance_to(t);
                let _ = bench.follower.read();
                for cam in bench.cameras.iter_mut() {
                    std::hint::black_box(cam.latest());
                }
            })
        });
    }
}

criterion_group!(benches, sim_step);
criterion_main!(benches);
