//! Parameter gradients kept out of candle's accumulation during a backward pass.
//!
//! candle's backward adds every gradient it receives onto a fresh zero tensor of the same
//! shape: two full memory passes per parameter and step (for the dim-512 model, 50 M
//! weights). The trainable graph nodes ([`super::fused_conv`], [`super::train_linear`])
//! instead hand the gradients of their parameters to a per-thread store while
//! [`backward_with_grads_aside`] runs, accumulating in place (a linear layer's backward adds
//! `dyᵀ·x` straight into the buffer), and the store's buffers are inserted into the
//! `GradStore` at the end. Only variables go there: nothing upstream of a variable needs
//! its gradient. Outside a collection, or for a tensor computed from a variable, the nodes
//! return their gradients to candle as usual.

use std::cell::RefCell;
use std::collections::HashMap;
use std::mem::MaybeUninit;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, TensorId};

/// Each variable's gradient so far, the whole variable's size, row-major.
type Store = HashMap<TensorId, (Tensor, Vec<f32>)>;

thread_local! {
    /// The store while [`backward_with_grads_aside`] runs on this thread.
    static ASIDE: RefCell<Option<Store>> = const { RefCell::new(None) };
}

/// `grad` (the whole of `var`'s gradient from one use) back for candle to accumulate, or
/// `None` when it was set aside: `var` is a variable and a collection is running.
pub(super) fn give(var: &Tensor, grad: Vec<f32>) -> Option<Vec<f32>> {
    if !var.is_variable() {
        return Some(grad);
    }
    ASIDE.with_borrow_mut(|aside| {
        let Some(store) = aside else {
            return Some(grad);
        };
        match store.get_mut(&var.id()) {
            Some((_, sum)) => add_into(sum, &grad),
            None => {
                store.insert(var.id(), (var.clone(), grad));
            }
        }
        None
    })
}

/// Runs `add` on `var`'s set-aside gradient (the whole variable, zero before its first
/// contribution) for it to add one use's contribution in place. False, without running
/// `add`, when nothing is set aside: `var` is not a variable or no collection is running.
pub(super) fn accumulate(var: &Tensor, add: impl FnOnce(&mut [f32])) -> bool {
    if !var.is_variable() {
        return false;
    }
    ASIDE.with_borrow_mut(|aside| {
        let Some(store) = aside else {
            return false;
        };
        let (_, sum) = store
            .entry(var.id())
            .or_insert_with(|| (var.clone(), vec![0f32; var.elem_count()]));
        add(sum);
        true
    })
}

/// [`accumulate`] for a use that contributes to every element of `var`: its first
/// contribution is written by `write` into fresh, unwritten memory (no zeroing pass), later
/// ones are added by `add`.
///
/// # Safety
/// `write` must initialise every element of the slice it is given.
pub(super) unsafe fn accumulate_or_write(
    var: &Tensor,
    write: impl FnOnce(&mut [MaybeUninit<f32>]),
    add: impl FnOnce(&mut [f32]),
) -> bool {
    if !var.is_variable() {
        return false;
    }
    ASIDE.with_borrow_mut(|aside| {
        let Some(store) = aside else {
            return false;
        };
        match store.get_mut(&var.id()) {
            Some((_, sum)) => add(sum),
            None => {
                let n = var.elem_count();
                let mut sum = Vec::with_capacity(n);
                write(&mut sum.spare_capacity_mut()[..n]);
                // SAFETY: the caller's promise: `write` initialised all `n` elements.
                unsafe { sum.set_len(n) };
                store.insert(var.id(), (var.clone(), sum));
            }
        }
        true
    })
}

fn add_into(sum: &mut [f32], grad: &[f32]) {
    sum.iter_mut().zip(grad).for_each(|(s, g)| *s += g);
}

/// `loss.backward()`, with the same gradients, the set-aside ones inserted directly.
pub fn backward_with_grads_aside(loss: &Tensor) -> Result<GradStore> {
    ASIDE.with_borrow_mut(|aside| *aside = Some(HashMap::new()));
    let grads = loss.backward();
    let aside = ASIDE
        .with_borrow_mut(|aside| aside.take())
        .unwrap_or_default();
    let mut grads = grads?;
    for (_, (var, sum)) in aside {
        let g = Tensor::from_vec(sum, var.shape(), var.device())?;
        // A variable also used by a node that returned its gradient to candle gets the sum.
        let g = match grads.remove(&var) {
            Some(earlier) => (earlier + g)?,
            None => g,
        };
        grads.insert(&var, g);
    }
    Ok(grads)
}

/// Whether a collection is running on this thread (for the tests).
#[cfg(test)]
pub(super) fn collecting() -> bool {
    ASIDE.with_borrow(|aside| aside.is_some())
}
