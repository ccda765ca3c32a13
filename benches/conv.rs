//! ResNet18's convolutions one layer at a time, as pact runs them for inference
//! ([`FrozenConv`]: im2col + gemm, bias / residual / ReLU fused), at the sim camera size
//! (96×128) and LeRobot's default (480×640), batch 1 (one camera). Throughput is in FLOP
//! (2·O·C·k²·Ho·Wo per call), so criterion's "elem/s" reads as FLOP/s.
//! `--features`-free; run one thread: `RAYON_NUM_THREADS=1 cargo bench --bench conv`.
//! Results: docs/performance-policy.md.

use std::time::Duration;

use candle_core::{Device, Tensor};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

use pact::policy::bench_kernels::max_pool_3x3_s2;
use pact::policy::bench_kernels::{ConvGeometry, FrozenConv};

/// (name, in channels, out channels, kernel, stride, padding, input side divisor) of every
/// distinct ResNet18 convolution; the input of a layer is the camera image / divisor.
const LAYERS: [(&str, usize, usize, usize, usize, usize, usize); 10] = [
    ("stem_7x7s2", 3, 64, 7, 2, 3, 1),
    ("layer1_3x3", 64, 64, 3, 1, 1, 4),
    ("layer2_3x3s2", 64, 128, 3, 2, 1, 4),
    ("layer2_down", 64, 128, 1, 2, 0, 4),
    ("layer2_3x3", 128, 128, 3, 1, 1, 8),
    ("layer3_3x3s2", 128, 256, 3, 2, 1, 8),
    ("layer3_3x3", 256, 256, 3, 1, 1, 16),
    ("layer4_3x3s2", 256, 512, 3, 2, 1, 16),
    ("layer4_3x3", 512, 512, 3, 1, 1, 32),
    ("layer4_down", 256, 512, 1, 2, 0, 16),
];

fn layers(c: &mut Criterion) {
    let dev = Device::Cpu;
    for (size, (h, w)) in [
        ("sim_96x128", (96usize, 128usize)),
        ("default_480x640", (480, 640)),
    ] {
        let mut g = c.benchmark_group(format!("resnet18_conv/{size}"));
        g.sample_size(10)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_secs(2));
        for (name, cin, cout, k, s, p, div) in LAYERS {
            let (hi, wi) = (h.div_ceil(div), w.div_ceil(div));
            let geo = ConvGeometry::new(k, s, p);
            let (ho, wo) = (geo.out_size(hi).unwrap(), geo.out_size(wi).unwrap());
            let x = Tensor::rand(0f32, 1.0, (1, cin, hi, wi), &dev).unwrap();
            let wt = Tensor::randn(0f32, 0.05, (cout, cin, k, k), &dev).unwrap();
            let b = Tensor::zeros(cout, candle_core::DType::F32, &dev).unwrap();
            let conv = FrozenConv::new(&wt, &b, geo).unwrap();
            g.throughput(Throughput::Elements(
                (2 * cout * cin * k * k * ho * wo) as u64,
            ));
            g.bench_function(BenchmarkId::new(name, "im2col_gemm"), |bch| {
                bch.iter(|| conv.forward(&x, None, true).unwrap())
            });
        }
        let x = Tensor::rand(0f32, 1.0, (1, 64, h / 2, w / 2), &dev).unwrap();
        g.throughput(Throughput::Elements((64 * h / 2 * w / 2) as u64));
        g.bench_function("maxpool_3x3s2", |bch| {
            bch.iter(|| max_pool_3x3_s2(&x).unwrap())
        });
        g.finish();
    }
}

criterion_group!(benches, layers);
criterion_main!(benches);
