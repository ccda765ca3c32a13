//! Policy speed: `select_action` with temporal ensembling on (the model runs every control
//! step) for the sim configuration (2 cameras 96×128, small backbone, dims 32–512) and for
//! LeRobot's default (2 cameras 480×640, ResNet18, dim 512, ffn 3200), plus training
//! samples/s for the sim configuration (small backbone, and LeRobot's ResNet18 model of
//! tools/peer_bench/bench_lerobot_act.py), and the frozen 3×3 convolutions of ResNet18 at
//! inference (Winograd above a few tiles) and the frozen linear layers (the packed few-row
//! kernel against candle's matmul). Results: docs/performance-policy.md.
//!
//! `cargo bench --bench policy` (filter with e.g. `-- select_action/sim`).

use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};

use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::ensemble::{ActionSelector, Execution};
use pact::policy::runtime::{select_action_step, synthetic_input};
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::{load_policy, Policy};

// The allocator `pact` itself runs with (pact::alloc), so that training measures what
// `pact train` does.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn episodes(n: usize, len: usize, h: u32, w: u32) -> Vec<EpisodeData> {
    (0..n)
        .map(|e| {
            let frame = |seed: usize| Frame {
                width: w,
                height: h,
                rgb: Arc::new(
                    (0..(h * w * 3) as usize)
                        .map(|i| ((i * 31 + seed * 7) % 251) as u8)
                        .collect(),
                ),
                captured_at: 0.0,
                seq: 0,
            };
            EpisodeData {
                episode_index: e,
                task: "bench".into(),
                fps: 30,
                states: (0..len).map(|t| vec![t as f32; 6]).collect(),
                actions: (0..len).map(|t| vec![t as f32 + 1.0; 6]).collect(),
                images: vec![
                    ("top".into(), (0..len).map(frame).collect()),
                    ("wrist".into(), (0..len).map(|t| frame(t + 1)).collect()),
                ],
                frame_index: (0..len).collect(),
                timestamps: (0..len).map(|t| t as f64 / 30.0).collect(),
                stages: None,
            }
        })
        .collect()
}

fn sim_opts(dim: usize, pact: bool) -> TrainOptions {
    TrainOptions {
        pact,
        dim,
        chunk: 50,
        val_frac: 0.0,
        ..TrainOptions::default()
    }
}

fn policy_for(eps: &[EpisodeData], opts: TrainOptions) -> Box<dyn Policy> {
    let dir = tempfile::tempdir().expect("tempdir");
    Trainer::new(eps, opts)
        .expect("model")
        .save(dir.path())
        .expect("save");
    load_policy(dir.path()).expect("load")
}

fn bench_step(c: &mut Criterion, group: &str, id: BenchmarkId, mut p: Box<dyn Policy>) {
    let spec = p.spec().clone();
    let input = synthetic_input(&spec, 1);
    let mut sel = ActionSelector::new(Execution::TemporalEnsemble { coeff: 0.01 }, spec.chunk_size);
    let mut g = c.benchmark_group(group);
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    g.bench_function(id, |b| {
        b.iter(|| select_action_step(p.as_mut(), &mut sel, &input).expect("step"))
    });
    g.finish();
}

fn select_action_sim(c: &mut Criterion) {
    let eps = episodes(2, 3, 96, 128);
    for dim in [32, 64, 128, 256, 512] {
        for pact in [false, true] {
            let p = policy_for(&eps, sim_opts(dim, pact));
            let name = if pact { "pact" } else { "act" };
            bench_step(
                c,
                "select_action/sim_2x96x128_small",
                BenchmarkId::new(name, dim),
                p,
            );
        }
    }
}

fn select_action_lerobot_default(c: &mut Criterion) {
    let eps = episodes(1, 2, 480, 640);
    let opts = TrainOptions {
        dim: 512,
        chunk: 100,
        small_backbone: false,
        dim_feedforward: Some(3200),
        val_frac: 0.0,
        ..TrainOptions::default()
    };
    bench_step(
        c,
        "select_action/lerobot_default_2x480x640_resnet18",
        BenchmarkId::new("act", 512),
        policy_for(&eps, opts),
    );
}

fn train_step_sim(c: &mut Criterion) {
    let eps = episodes(2, 60, 96, 128);
    let mut g = c.benchmark_group("train_step/sim_2x96x128_small_batch8");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(8));
    g.throughput(Throughput::Elements(8));
    for dim in [32, 128, 512] {
        let mut tr = Trainer::new(&eps, sim_opts(dim, true)).expect("trainer");
        g.bench_function(BenchmarkId::new("pact", dim), |b| {
            b.iter(|| tr.step().expect("step"))
        });
    }
    g.finish();
}

/// The model of `tools/peer_bench/bench_lerobot_act.py`'s training measurement: ACT with
/// LeRobot's ResNet18 backbone, two 96×128 cameras, batch 8, chunk 100, 8 heads,
/// dim_feedforward 6.25·dim, 4 encoder / 1 decoder / 4 VAE-encoder layers.
fn train_step_resnet18(c: &mut Criterion) {
    // 250 frames: a chunk of 100 from a uniformly drawn frame is padded by 49.5 / 250 = 19.8 %
    // on average, as the Python side's batches are (their last 20 of 100 actions). The VAE
    // encoder leaves padded actions out (`RowPack`), so the share matters.
    let eps = episodes(2, 250, 96, 128);
    let mut g = c.benchmark_group("train_step/sim_2x96x128_resnet18_batch8");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    g.throughput(Throughput::Elements(8));
    for dim in [32, 128, 512] {
        let opts = TrainOptions {
            small_backbone: false,
            chunk: 100,
            dim_feedforward: Some(dim * 25 / 4),
            ..sim_opts(dim, false)
        };
        let mut tr = Trainer::new(&eps, opts).expect("trainer");
        // Micro-batches per step other than one per thread: e.g. two micro-batches
        // time-sliced on one core measure what the split itself costs.
        if let Some(n) = std::env::var("PACT_BENCH_MICRO_BATCHES")
            .ok()
            .and_then(|n| n.parse().ok())
        {
            tr.set_micro_batches(n).expect("micro-batch pools");
        }
        g.bench_function(BenchmarkId::new("act", dim), |b| {
            b.iter(|| tr.step().expect("step"))
        });
    }
    g.finish();
}

/// One frozen 3×3 / stride 1 convolution (C → C channels, two images) at each ResNet18 stage,
/// for the sim cameras (96×128) and LeRobot's default (480×640). Throughput: the direct
/// convolution's multiply-adds.
fn frozen_conv3x3(c: &mut Criterion) {
    use candle_core::{DType, Device, Tensor};
    use pact::policy::bench_kernels::{ConvGeometry, FrozenConv};
    let mut g = c.benchmark_group("frozen_conv3x3");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for (ch, h, w) in [
        (64, 24, 32),
        (128, 12, 16),
        (256, 6, 8),
        (512, 3, 4),
        (64, 120, 160),
        (128, 60, 80),
        (256, 30, 40),
        (512, 15, 20),
    ] {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (2, ch, h, w), &dev).expect("input");
        let k = Tensor::randn(0f32, 0.05, (ch, ch, 3, 3), &dev).expect("kernel");
        let b = Tensor::zeros(ch, DType::F32, &dev).expect("bias");
        let conv = FrozenConv::new(&k, &b, ConvGeometry::new(3, 1, 1)).expect("conv");
        g.throughput(Throughput::Elements((2 * ch * ch * h * w * 9) as u64));
        g.bench_function(format!("2x{ch}x{h}x{w}"), |bn| {
            bn.iter(|| conv.forward(&x, None, true).expect("forward"))
        });
    }
    g.finish();
}

/// The frozen linear layers of inference at their shapes for dim 512 (26 encoder tokens, 100
/// decoder queries): the packed few-row kernel (`Linear` with a loaded weight) against
/// candle's matmul on the same transposed weight plus the bias. Throughput: multiply-adds.
fn thin_linear(c: &mut Criterion) {
    use candle_core::{Device, Tensor};
    use pact::policy::bench_kernels::{Kernels, Linear};
    let mut g = c.benchmark_group("thin_linear");
    g.sample_size(30).measurement_time(Duration::from_secs(3));
    for (m, k, n) in [
        (26, 512, 3200),
        (26, 3200, 512),
        (26, 512, 512),
        (100, 512, 3200),
        (100, 3200, 512),
    ] {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (m, k), &dev).expect("input");
        let w = Tensor::randn(0f32, 0.05, (n, k), &dev).expect("weight");
        let b = Tensor::randn(0f32, 0.05, n, &dev).expect("bias");
        let wt = w.t().expect("t").contiguous().expect("contiguous");
        let linear = Linear::new(Kernels::Cpu, w, b.clone()).expect("linear");
        g.throughput(Throughput::Elements((m * k * n) as u64));
        g.bench_function(format!("{m}x{k}x{n}/packed"), |bn| {
            bn.iter(|| linear.forward(&x).expect("forward"))
        });
        g.bench_function(format!("{m}x{k}x{n}/candle_matmul"), |bn| {
            bn.iter(|| {
                x.matmul(&wt)
                    .and_then(|y| y.broadcast_add(&b))
                    .expect("matmul")
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    thin_linear,
    frozen_conv3x3,
    select_action_sim,
    select_action_lerobot_default,
    train_step_sim,
    train_step_resnet18
);
fn main() {
    pact::alloc::tune();
    pact::threads::tune();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
