//! Tests of the trainable convolution nodes ([`super::fused_conv`]): forward and backward
//! against the composed candle ops and finite differences, im2col against Winograd.

use super::*;
use crate::policy::act::test_util::{
    assert_close_relative as assert_close, assert_gradients_match_finite_differences, max_abs_diff,
    seeded_var, sum_of_squares,
};
use crate::policy::kernels::conv::conv2d_im2col;
use candle_core::DType;
use candle_core::{Device, Var};

/// Every convolution kind of ResNet18 and of the small backbone.
const KINDS: [(usize, usize, usize); 4] = [(7, 2, 3), (3, 1, 1), (3, 2, 1), (1, 2, 0)];

fn var(shape: &[usize], std: f32) -> Var {
    Var::from_tensor(&Tensor::randn(0f32, std, shape, &Device::Cpu).unwrap()).unwrap()
}

fn weighted_sum(y: &Tensor, weights: &Tensor) -> Tensor {
    y.mul(weights).unwrap().sum_all().unwrap()
}

/// The same function from candle's composed ops (as the backbones computed it before).
fn composed(
    x: &Tensor,
    w: &Tensor,
    scale: Option<&Tensor>,
    shift: &Tensor,
    g: ConvGeometry,
    relu: bool,
) -> Tensor {
    let o = w.dim(0).unwrap();
    let w = match scale {
        Some(s) => w.broadcast_mul(&s.reshape((o, 1, 1, 1)).unwrap()).unwrap(),
        None => w.clone(),
    };
    let y = conv2d_im2col(x, &w, g)
        .unwrap()
        .broadcast_add(&shift.reshape((1, o, 1, 1)).unwrap())
        .unwrap();
    if relu {
        y.relu().unwrap()
    } else {
        y
    }
}

/// Setting the weight gradients aside gives the same gradients as candle's own backward:
/// for a weight that is a variable (set aside), one used by two convolutions (summed),
/// and one computed from a variable (left to candle, which carries it on to the
/// variable), on both the im2col and the Winograd paths.
#[test]
fn weight_gradients_set_aside_equal_candles() {
    let g3 = ConvGeometry::new(3, 1, 1);
    let x = var(&[4, 3, 8, 8], 1.0);
    let (w1, w2, shift) = (
        var(&[3, 3, 3, 3], 0.5),
        var(&[3, 3, 3, 3], 0.5),
        var(&[3], 0.5),
    );
    for geometry in [g3, ConvGeometry::new(3, 2, 1)] {
        let loss = || {
            let doubled = (w2.as_tensor() * 2.0).unwrap();
            let a = conv_affine_act(&x, w1.as_tensor(), None, &shift, geometry, true).unwrap();
            let b = conv_affine_act(&a, w1.as_tensor(), None, &shift, g3, true).unwrap();
            let c = conv_affine_act(&b, &doubled, None, &shift, g3, false).unwrap();
            let weights = Tensor::ones(c.dims(), DType::F32, &Device::Cpu).unwrap();
            weighted_sum(&c.sin().unwrap(), &weights)
        };
        let theirs = loss().backward().unwrap();
        let ours = grads_aside::backward_with_grads_aside(&loss()).unwrap();
        for (v, name) in [(&x, "x"), (&w1, "w1"), (&w2, "w2"), (&shift, "shift")] {
            let (a, e) = (ours.get(v.as_tensor()), theirs.get(v.as_tensor()));
            let (a, e) = (a.unwrap(), e.unwrap());
            assert_close(a, e, 1e-6, &format!("d{name} {geometry:?}"));
        }
        // Outside a collection nothing is set aside.
        assert!(!grads_aside::collecting());
    }
}

#[test]
fn conv_affine_act_matches_the_composed_ops_forward_and_backward() {
    let dev = Device::Cpu;
    for (k, s, p) in KINDS {
        let g = ConvGeometry::new(k, s, p);
        for (b, h, w) in [(1, 8, 12), (2, 7, 9), (2, 12, 5), (1, 1, 1)] {
            for (relu, scaled) in [(true, true), (false, true), (true, false)] {
                let label = format!("{k}/{s}/{p} {b}×{h}×{w} relu {relu} scale {scaled}");
                let x = var(&[b, 5, h, w], 1.0);
                let wt = var(&[6, 5, k, k], 0.5);
                let shift = var(&[6], 0.5);
                let scale = Tensor::rand(0.5f32, 1.5, 6, &dev).unwrap();
                let scale = scaled.then_some(&scale);
                let ours = conv_affine_act(&x, &wt, scale, &shift, g, relu).unwrap();
                let theirs = composed(&x, &wt, scale, &shift, g, relu);
                assert_close(&ours, &theirs, 1e-4, &label);
                let direct = x.conv2d(&wt, p, s, 1, 1).unwrap();
                assert_eq!(ours.dims(), direct.dims(), "{label}");
                let loss_w = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
                let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
                let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
                for (v, name) in [(&x, "x"), (&wt, "w"), (&shift, "shift")] {
                    let a = g1.get(v.as_tensor()).unwrap();
                    let e = g2.get(v.as_tensor()).unwrap();
                    assert_close(a, e, 1e-4, &format!("d{name} {label}"));
                }
            }
        }
    }
}

#[test]
fn conv_affine_act_gradients_match_finite_differences_on_odd_maps() {
    let dev = Device::Cpu;
    for (k, s, p) in KINDS {
        let g = ConvGeometry::new(k, s, p);
        let x = seeded_var(&[2, 2, 7, 5], 1.0, 1);
        let w = seeded_var(&[3, 2, k, k], 0.5, 2);
        let scale = Tensor::new(&[0.5f32, 1.0, 2.0], &dev).unwrap();
        let shift = Tensor::new(&[0.1f32, -0.2, 0.3], &dev).unwrap();
        // relu(·)² has a continuous derivative, so the central differences are exact
        // enough across the kink.
        assert_gradients_match_finite_differences(
            |x, w| sum_of_squares(&conv_affine_act(x, w, Some(&scale), &shift, g, true).unwrap()),
            &x,
            &w,
            |n| [0, 3, n / 2, n - 1],
            &format!("{k}/{s}/{p}"),
        );
    }
}

#[test]
fn a_constant_image_gets_no_gradient_and_a_second_backward_recomputes_the_columns() {
    let dev = Device::Cpu;
    let g = ConvGeometry::new(7, 2, 3);
    let x = Tensor::randn(0f32, 1.0, (2, 3, 11, 14), &dev).unwrap();
    let w = var(&[4, 3, 7, 7], 0.2);
    let shift = Tensor::new(&[0.1f32, 0.0, -0.1, 0.2], &dev).unwrap();
    let y = conv_affine_act(&x, &w, None, &shift, g, true).unwrap();
    let loss = sum_of_squares(&y);
    let first = loss.backward().unwrap();
    assert!(first.get(&x).is_none());
    assert!(first.get(&shift).is_none());
    let want = sum_of_squares(&composed(&x, &w, None, &shift, g, true))
        .backward()
        .unwrap();
    let (a, e) = (first.get(&w).unwrap(), want.get(&w).unwrap());
    assert_close(a, e, 1e-4, "dw");
    // The kept columns went to the first backward pass; the second rebuilds them.
    let second = loss.backward().unwrap();
    assert_eq!(max_abs_diff(second.get(&w).unwrap(), a), 0.0);
}

/// Both paths of the 3×3 / stride 1 kernels, on batches with enough tiles for Winograd:
/// odd and even sides, more and fewer output than input channels, ResNet18's last stage
/// at 96×128 (16 images of 3×4).
#[test]
fn the_winograd_path_equals_im2col_forward_and_backward() {
    let dev = Device::Cpu;
    let g = ConvGeometry::new(3, 1, 1);
    for (n, c, o, h, w) in [(3, 20, 12, 9, 14), (2, 8, 24, 10, 6), (16, 64, 64, 3, 4)] {
        let label = format!("{n}×{c}→{o} {h}×{w}");
        assert!(Winograd::pays(n, h, w), "{label}");
        let x = var(&[n, c, h, w], 1.0);
        let wt = var(&[o, c, 3, 3], 0.3);
        let shift = var(&[o], 0.5);
        let scale = Tensor::rand(0.5f32, 1.5, o, &dev).unwrap();
        let loss_w = Tensor::randn(0f32, 1.0, (n, o, h, w), &dev).unwrap();
        let run = |winograd| {
            let y =
                conv_affine_act_via(&x, &wt, (Some(&scale), &shift), g, true, winograd).unwrap();
            let loss = weighted_sum(&y, &loss_w);
            let grads = loss.backward().unwrap();
            (y, loss, grads)
        };
        let (ya, loss, ga) = run(true);
        let (yb, _, gb) = run(false);
        assert_close(&ya, &yb, 1e-5, &label);
        for (v, name) in [(&x, "x"), (&wt, "w"), (&shift, "shift")] {
            let (a, e) = (
                ga.get(v.as_tensor()).unwrap(),
                gb.get(v.as_tensor()).unwrap(),
            );
            assert_close(a, e, 1e-5, &format!("d{name} {label}"));
        }
        // The transformed input and kernel went to the first backward pass; the second
        // rebuilds them.
        let again = loss.backward().unwrap();
        for v in [&wt, &x] {
            let first = ga.get(v.as_tensor()).unwrap();
            assert_eq!(max_abs_diff(again.get(v.as_tensor()).unwrap(), first), 0.0);
        }
    }
}

#[test]
fn the_input_gradient_is_right_across_several_image_blocks() {
    let dev = Device::Cpu;
    let g = ConvGeometry::new(3, 2, 1);
    let (n, c, h, w) = (5, 16, 110, 108);
    let per_image = c * 9 * g.out_size(h).unwrap() * g.out_size(w).unwrap();
    assert!(
        DCOLS_BLOCK_ELEMS / per_image >= 2 && DCOLS_BLOCK_ELEMS / per_image < n - 1,
        "the batch must span several blocks of several images"
    );
    let x = var(&[n, c, h, w], 1.0);
    let wt = var(&[4, c, 3, 3], 0.2);
    let shift = Tensor::zeros(4, DType::F32, &dev).unwrap();
    let ours = conv_affine_act(&x, &wt, None, &shift, g, false).unwrap();
    let theirs = composed(&x, &wt, None, &shift, g, false);
    let loss_w = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
    let a = weighted_sum(&ours, &loss_w).backward().unwrap();
    let e = weighted_sum(&theirs, &loss_w).backward().unwrap();
    assert_close(
        a.get(x.as_tensor()).unwrap(),
        e.get(x.as_tensor()).unwrap(),
        1e-4,
        "dx",
    );
}

#[test]
fn add_relu_matches_the_composed_ops_and_finite_differences() {
    let dev = Device::Cpu;
    for (i, shape) in [[1usize, 3, 5, 7], [2, 4, 6, 6]].into_iter().enumerate() {
        let a = seeded_var(&shape, 1.0, 10 + 2 * i as u64);
        let b = seeded_var(&shape, 1.0, 11 + 2 * i as u64);
        let ours = add_relu(&a, &b).unwrap();
        let theirs = (a.as_tensor() + b.as_tensor()).unwrap().relu().unwrap();
        assert_eq!(max_abs_diff(&ours, &theirs), 0.0);
        let loss_w = Tensor::randn(0f32, 1.0, &shape, &dev).unwrap();
        let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
        let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
        for v in [&a, &b] {
            let (x, e) = (
                g1.get(v.as_tensor()).unwrap(),
                g2.get(v.as_tensor()).unwrap(),
            );
            assert_eq!(max_abs_diff(x, e), 0.0);
        }
        assert_gradients_match_finite_differences(
            |a, b| sum_of_squares(&add_relu(a, b).unwrap()),
            &a,
            &b,
            |n| [0, 7, n / 2, n - 1],
            "add_relu",
        );
    }
    // A constant residual gets no gradient; mismatched shapes are an error.
    let a = var(&[1, 2, 3, 3], 1.0);
    let r = Tensor::ones((1, 2, 3, 3), DType::F32, &dev).unwrap();
    let grads = add_relu(&a, &r)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert!(grads.get(&r).is_none() && grads.get(a.as_tensor()).is_some());
    let bad = Tensor::ones((1, 2, 3, 4), DType::F32, &dev).unwrap();
    assert!(add_relu(&a, &bad).is_err());
}

#[test]
fn relu_passes_no_gradient_where_the_output_is_zero() {
    // PyTorch's rule (y > 0); candle's composed relu would pass it at exactly 0.
    let dev = Device::Cpu;
    let a = Var::from_tensor(&Tensor::new(&[[[[1f32, -1.0, 0.0]]]], &dev).unwrap()).unwrap();
    let b = Tensor::zeros((1, 1, 1, 3), DType::F32, &dev).unwrap();
    let grads = add_relu(&a, &b)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let ga = grads.get(a.as_tensor()).unwrap().flatten_all().unwrap();
    assert_eq!(ga.to_vec1::<f32>().unwrap(), vec![1.0, 0.0, 0.0]);
    let x = Tensor::ones((1, 1, 1, 1), DType::F32, &dev).unwrap();
    let w = Var::from_tensor(&Tensor::new(&[[[[2f32]]], [[[-1.0]]]], &dev).unwrap()).unwrap();
    let shift = Tensor::new(&[-2f32, 0.0], &dev).unwrap();
    let g = ConvGeometry::new(1, 1, 0);
    let y = conv_affine_act(&x, &w, None, &shift, g, true).unwrap();
    assert_eq!(
        y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        vec![0.0, 0.0]
    );
    let grads = y.sum_all().unwrap().backward().unwrap();
    let gw = grads.get(w.as_tensor()).unwrap().flatten_all().unwrap();
    assert_eq!(gw.to_vec1::<f32>().unwrap(), vec![0.0, 0.0]);
}

#[test]
fn shapes_that_do_not_fit_are_errors() {
    let dev = Device::Cpu;
    let x = Tensor::zeros((1, 3, 8, 8), DType::F32, &dev).unwrap();
    let w = Tensor::zeros((4, 3, 3, 3), DType::F32, &dev).unwrap();
    let g = ConvGeometry::new(3, 1, 1);
    let bad_shift = Tensor::zeros(5, DType::F32, &dev).unwrap();
    let err = conv_affine_act(&x, &w, None, &bad_shift, g, true).unwrap_err();
    assert!(err.to_string().contains("shift"), "{err}");
    let shift = Tensor::zeros(4, DType::F32, &dev).unwrap();
    let err = conv_affine_act(&x, &w, Some(&bad_shift), &shift, g, true).unwrap_err();
    assert!(err.to_string().contains("scale"), "{err}");
    let err = conv_affine_act(&x, &w, None, &shift, ConvGeometry::new(5, 1, 1), true).unwrap_err();
    assert!(err.to_string().contains("does not fit"), "{err}");
}
