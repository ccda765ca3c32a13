//! Tests of the convolutions: im2col + gemm and its col2im adjoint against candle's `conv2d`
//! and finite differences, and [`super::frozen_conv::FrozenConv`] on every ResNet18 kind.

use super::*;
use crate::policy::act::test_util::{
    assert_gradients_match_finite_differences, max_abs_diff, sum_of_squares,
};
use crate::policy::kernels::conv::{conv2d_im2col, im2col_composed, Col2Im, Im2Col};
use candle_core::Var;

/// Every convolution kind of ResNet18 (and of the small backbone), with channel counts
/// that are not multiples of anything.
const KINDS: [(usize, usize, usize); 4] = [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0)];

#[test]
fn both_paths_equal_candle_conv2d_for_every_resnet_kind_even_and_odd() {
    let dev = Device::Cpu;
    for (k, s, p) in KINDS.into_iter().chain([(1, 1, 0), (5, 3, 1)]) {
        let g = ConvGeometry::new(k, s, p);
        for (b, h, w) in [
            (1, 8, 12),
            (2, 7, 9),
            (1, 1, 1),
            (2, 12, 5),
            (1, 3, 4),
            (2, 19, 30),
        ] {
            if h + 2 * p < k || w + 2 * p < k {
                continue;
            }
            let x = Tensor::randn(0f32, 1.0, (b, 5, h, w), &dev).unwrap();
            let wt = Tensor::randn(0f32, 1.0, (6, 5, k, k), &dev).unwrap();
            let bias = Tensor::randn(0f32, 1.0, 6, &dev).unwrap();
            let want = x.conv2d(&wt, p, s, 1, 1).unwrap();
            let ours = conv2d_im2col(&x, &wt, g).unwrap();
            assert_eq!(ours.dims(), want.dims(), "{k}/{s}/{p} {b}×{h}×{w}");
            assert!(max_abs_diff(&ours, &want) < 1e-4, "{k}/{s}/{p} {b}×{h}×{w}");

            let fc = FrozenConv::new(&wt, &bias, g).unwrap();
            let want_b = want
                .broadcast_add(&bias.reshape((1, 6, 1, 1)).unwrap())
                .unwrap();
            let fast = fc.forward(&x, None, false).unwrap();
            assert_eq!(fast.dims(), want.dims());
            assert!(
                max_abs_diff(&fast, &want_b) < 1e-4,
                "{k}/{s}/{p} {b}×{h}×{w}"
            );
            let res = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
            let fused = fc.forward(&x, Some(&res), true).unwrap();
            let want_f = (want_b + &res).unwrap().relu().unwrap();
            assert!(
                max_abs_diff(&fused, &want_f) < 1e-4,
                "{k}/{s}/{p} {b}×{h}×{w}"
            );
        }
    }
}

/// Batches of few output pixels with receptive fields deeper than one depth slice of the
/// few-row kernel (256) and an output width that ends in a partial panel, for every
/// ResNet18 kind: the gathered rows and the packed product against candle's conv2d, with
/// the bias, the residual and the ReLU.
#[test]
fn few_pixel_batches_equal_candle_conv2d() {
    use crate::policy::act::test_util::assert_close_relative;
    use crate::policy::kernels::simd::{detected, Level};
    let dev = Device::Cpu;
    for (k, s, p) in KINDS {
        let g = ConvGeometry::new(k, s, p);
        // Stride 1 on 3×4 (8 tiles: below the Winograd path), stride 2 on 6×8 → 3×4.
        let (h, w) = if s == 1 { (3, 4) } else { (6, 8) };
        let x = Tensor::randn(0f32, 1.0, (2, 40, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (21, 40, k, k), &dev).unwrap();
        let bias = Tensor::randn(0f32, 1.0, 21, &dev).unwrap();
        let want = x
            .conv2d(&wt, p, s, 1, 1)
            .unwrap()
            .broadcast_add(&bias.reshape((1, 21, 1, 1)).unwrap())
            .unwrap();
        let res = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
        let fc = FrozenConv::new(&wt, &bias, g).unwrap();
        let label = format!("{k}/{s}/{p}");
        assert_close_relative(&fc.forward(&x, None, false).unwrap(), &want, 1e-5, &label);
        let want_f = (want + &res).unwrap().relu().unwrap();
        let fused = fc.forward(&x, Some(&res), true).unwrap();
        assert_close_relative(&fused, &want_f, 1e-5, &label);
        let packed = fc.packed.as_ref().unwrap().rows.get().is_some();
        assert_eq!(packed, detected() >= Level::Avx2, "{label}: few-row path");
    }
}

/// On two threads a two-image batch is split by image (each image's whole convolution,
/// epilogue included, on one thread): the same bits as one thread, on the Winograd and
/// the im2col paths, with the residual and the ReLU.
#[test]
fn two_threads_split_by_image_give_one_threads_bits() {
    let dev = Device::Cpu;
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    // 16 × 20 outputs (320 pixels per image) from either kind.
    for (k, s, p, h, w) in [(3, 1, 1, 16, 20), (7, 2, 3, 32, 40)] {
        let x = Tensor::randn(0f32, 1.0, (2, 6, h, w), &dev).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (10, 6, k, k), &dev).unwrap();
        let bias = Tensor::randn(0f32, 1.0, 10, &dev).unwrap();
        let res = Tensor::randn(0f32, 1.0, (2, 10, 16, 20), &dev).unwrap();
        let fc = FrozenConv::new(&wt, &bias, ConvGeometry::new(k, s, p)).unwrap();
        let run = |threads| {
            pool(threads).install(|| {
                let y = fc.forward(&x, Some(&res), true).unwrap();
                y.flatten_all().unwrap().to_vec1::<f32>().unwrap()
            })
        };
        let one = run(1);
        assert!(one.iter().any(|&v| v > 0.0) && one.contains(&0.0));
        assert_eq!(one, run(2), "{k}/{s}/{p}");
    }
}

#[test]
fn frozen_conv_blocks_large_maps_and_checks_the_residual_shape() {
    // Wide enough that the column buffer is filled in several row blocks (stride 2: the
    // stride-1 3×3 kernel takes the Winograd path on a map this large).
    let dev = Device::Cpu;
    let g = ConvGeometry::new(3, 2, 1);
    let x = Tensor::randn(0f32, 1.0, (1, 64, 37, 70), &dev).unwrap();
    let wt = Tensor::randn(0f32, 0.1, (8, 64, 3, 3), &dev).unwrap();
    let bias = Tensor::randn(0f32, 1.0, 8, &dev).unwrap();
    let fc = FrozenConv::new(&wt, &bias, g).unwrap();
    const {
        assert!(
            BLOCK_ELEMS / (64 * 9 * 35) < 19,
            "test must cover several blocks"
        )
    };
    let want = x
        .conv2d(&wt, 1, 2, 1, 1)
        .unwrap()
        .broadcast_add(&bias.reshape((1, 8, 1, 1)).unwrap())
        .unwrap();
    assert!(max_abs_diff(&fc.forward(&x, None, false).unwrap(), &want) < 1e-4);
    let bad = Tensor::zeros((1, 8, 18, 35), candle_core::DType::F32, &dev).unwrap();
    let err = fc.forward(&x, Some(&bad), false).unwrap_err().to_string();
    assert!(err.contains("residual"), "{err}");
    let err = fc
        .forward(
            &Tensor::zeros((1, 3, 8, 8), candle_core::DType::F32, &dev).unwrap(),
            None,
            false,
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("does not fit"), "{err}");
}

#[test]
fn im2col_kernel_equals_the_composed_columns_and_col2im_is_its_adjoint() {
    let dev = Device::Cpu;
    for (k, s, p) in KINDS {
        let g = ConvGeometry::new(k, s, p);
        let x = Tensor::randn(0f32, 1.0, (2, 3, 9, 6), &dev).unwrap();
        let direct = x.apply_op1(Im2Col { geometry: g }).unwrap();
        let composed = im2col_composed(&x, g).unwrap();
        let (kd, np) = (composed.dim(1).unwrap(), composed.dim(2).unwrap());
        let composed = composed
            .transpose(0, 1)
            .unwrap()
            .reshape((kd, 2 * np))
            .unwrap();
        assert_eq!(direct.dims(), composed.dims(), "{k}/{s}/{p}");
        assert_eq!(max_abs_diff(&direct, &composed), 0.0, "{k}/{s}/{p}");
        // <im2col(x), y> = <x, col2im(y)> for any y.
        let y = Tensor::randn(0f32, 1.0, direct.dims(), &dev).unwrap();
        let back = y
            .apply_op1_no_bwd(&Col2Im {
                geometry: g,
                c: 3,
                h: 9,
                w: 6,
            })
            .unwrap();
        let dot = |a: &Tensor, b: &Tensor| {
            (a * b)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let (l, r) = (dot(&direct, &y), dot(&x, &back));
        assert!(
            (l - r).abs() <= 1e-3 * l.abs().max(1.0),
            "{k}/{s}/{p}: {l} vs {r}"
        );
    }
}

#[test]
fn gradients_match_central_finite_differences_for_every_kind_on_odd_maps() {
    let dev = Device::Cpu;
    for (k, s, p) in KINDS {
        let g = ConvGeometry::new(k, s, p);
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 2, 7, 5), &dev).unwrap()).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 0.5, (3, 2, k, k), &dev).unwrap()).unwrap();
        assert_gradients_match_finite_differences(
            |x, w| sum_of_squares(&conv2d_im2col(x, w, g).unwrap()),
            &x,
            &w,
            |n| [0, 3, n / 2, n - 1],
            &format!("{k}/{s}/{p}"),
        );
    }
}
