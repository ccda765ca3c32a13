//! Checks shared by the unit tests of the policy kernels: the largest element-wise difference
//! of two tensors, closeness relative to the expected values' scale (of tensors, and of every
//! parameter's gradient in two passes), and analytic gradients against central finite
//! differences.

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use candle_nn::VarMap;

/// max |a − b| over all elements.
pub(crate) fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// Σ t², the scalar loss the gradient checks differentiate.
pub(crate) fn sum_of_squares(t: &Tensor) -> Tensor {
    t.sqr().unwrap().sum_all().unwrap()
}

/// |a − e| ≤ tol · max(1, max |e|) element-wise, with equal shapes.
pub(crate) fn assert_close_relative(a: &Tensor, e: &Tensor, tol: f32, label: &str) {
    assert_eq!(a.dims(), e.dims(), "{label}");
    let scale = e
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let d = max_abs_diff(a, e);
    assert!(
        d <= tol * scale.max(1.0),
        "{label}: diff {d}, scale {scale}"
    );
}

/// Every variable of `varmap` has a gradient in both stores or in neither, and where both have
/// one they agree ([`assert_close_relative`] with `tol`).
pub(crate) fn assert_gradients_close(
    varmap: &VarMap,
    got: &GradStore,
    expected: &GradStore,
    tol: f32,
    label: &str,
) {
    for (name, v) in varmap.data().lock().unwrap().iter() {
        match (got.get(v.as_tensor()), expected.get(v.as_tensor())) {
            (Some(a), Some(e)) => assert_close_relative(a, e, tol, &format!("d{name}, {label}")),
            (None, None) => {}
            _ => panic!("d{name}: a gradient on one side only, {label}"),
        }
    }
}

/// A variable of normal samples (mean 0, standard deviation `std`) from a generator seeded
/// with `seed`: the same values on every run. For the finite-difference checks through a
/// ReLU, whose central difference is off when a pre-activation lies within a step of the
/// kink: about 1 run in 300 of one such check failed on unseeded inputs.
pub(crate) fn seeded_var(shape: &[usize], std: f32, seed: u64) -> Var {
    let normal = super::layers::Ctx::training(0.0, seed)
        .randn(shape, &Device::Cpu)
        .unwrap();
    Var::from_tensor(&normal.affine(f64::from(std), 0.0).unwrap()).unwrap()
}

/// Backpropagates the scalar `loss(x, w)` once, then checks the gradient of each input at the
/// flat indices `at(len)` against the central difference `(L(v + ε) − L(v − ε)) / 2ε`,
/// ε = 1e-2, within 2e-2 · (1 + |analytic|); also checks each gradient has its input's shape.
pub(crate) fn assert_gradients_match_finite_differences(
    loss: impl Fn(&Tensor, &Tensor) -> Tensor,
    x: &Var,
    w: &Var,
    at: impl Fn(usize) -> [usize; 4],
    label: &str,
) {
    let value = |x: &Tensor, w: &Tensor| loss(x, w).to_scalar::<f32>().unwrap();
    let grads = loss(x.as_tensor(), w.as_tensor()).backward().unwrap();
    for (var, other, is_x) in [(x, w, true), (w, x, false)] {
        let grad = grads.get(var.as_tensor()).unwrap();
        assert_eq!(grad.dims(), var.as_tensor().dims(), "{label}");
        let grad = grad.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let base = var
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for idx in at(base.len()) {
            let eps = 1e-2f32;
            let bump = |d: f32| {
                let mut v = base.clone();
                v[idx] += d;
                let t = Tensor::from_vec(v, var.as_tensor().dims(), &Device::Cpu).unwrap();
                if is_x {
                    value(&t, other.as_tensor())
                } else {
                    value(other.as_tensor(), &t)
                }
            };
            let fd = (bump(eps) - bump(-eps)) / (2.0 * eps);
            let an = grad[idx];
            assert!(
                (fd - an).abs() <= 2e-2 * (1.0 + an.abs()),
                "{label} d/d{} [{idx}]: analytic {an}, finite difference {fd}",
                if is_x { "x" } else { "w" }
            );
        }
    }
}
