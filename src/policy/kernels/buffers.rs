//! Reused f32 buffers for the large temporaries of the training kernels: the Winograd
//! transforms and products, and what the forward pass keeps for the backward pass (the
//! transformed kernel and input, the im2col columns). Every training step asks for the same
//! sizes, so from the second step on each request is served by a buffer the previous step
//! gave back: no fresh pages to fault in, and no zeroing for a buffer its user overwrites.
//!
//! A [`Buffer`] goes back to the pool when dropped. The pool keeps at most [`POOL_BYTES`]
//! (for the life of the process, ready for the next step or the next run); beyond that, and
//! for small buffers, the allocator is used as before.

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// Buffers smaller than this (in elements) are not pooled: the allocator serves them well.
const MIN_POOLED: usize = 16 * 1024;

/// The most the pool keeps, in bytes, across all its buffers.
const POOL_BYTES: usize = 1 << 30;

/// Free buffers, each with its capacity (elements).
static POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// An f32 buffer that returns to the pool when dropped.
#[derive(Debug, Default)]
pub(crate) struct Buffer(Vec<f32>);

impl Buffer {
    /// `n` zeros.
    pub(crate) fn zeroed(n: usize) -> Buffer {
        let mut v = take(n);
        v.clear();
        v.resize(n, 0.0);
        Buffer(v)
    }

    /// `n` elements holding whatever an earlier user left (zeros when fresh), for a caller
    /// that writes every element before reading any.
    pub(crate) fn for_overwrite(n: usize) -> Buffer {
        let mut v = take(n);
        if v.len() >= n {
            v.truncate(n);
        } else {
            v.resize(n, 0.0);
        }
        Buffer(v)
    }
}

impl Deref for Buffer {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl DerefMut for Buffer {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        give(std::mem::take(&mut self.0));
    }
}

/// The smallest free buffer of at least `n` elements and at most 1.5 `n` (so that a small
/// request does not hold a large buffer), or a new empty one.
fn take(n: usize) -> Vec<f32> {
    if n >= MIN_POOLED {
        if let Ok(mut pool) = POOL.lock() {
            let best = pool
                .iter()
                .enumerate()
                .filter(|(_, v)| v.capacity() >= n && v.capacity() <= n + n / 2)
                .min_by_key(|(_, v)| v.capacity())
                .map(|(i, _)| i);
            if let Some(i) = best {
                return pool.swap_remove(i);
            }
        }
    }
    Vec::with_capacity(n)
}

/// Keeps `v` for a later [`take`] while the pool has room; frees it otherwise.
fn give(v: Vec<f32>) {
    if v.capacity() < MIN_POOLED {
        return;
    }
    if let Ok(mut pool) = POOL.lock() {
        let held: usize = pool.iter().map(|b| b.capacity()).sum();
        if (held + v.capacity()) * 4 <= POOL_BYTES {
            pool.push(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_come_back_warm_and_zeroed_ones_are_zero() {
        // A size no other test asks for, so that the pool's other users do not interfere.
        let n = MIN_POOLED * 3 + 17;
        let mut a = Buffer::for_overwrite(n);
        assert_eq!(a.len(), n);
        a.fill(7.0);
        let ptr = a.as_ptr();
        drop(a);
        let b = Buffer::for_overwrite(n);
        assert_eq!(b.len(), n);
        if b.as_ptr() == ptr {
            // Served from the pool: what the last user left.
            assert!(b.iter().all(|&x| x == 7.0));
        }
        drop(b);
        let z = Buffer::zeroed(n);
        assert_eq!(z.len(), n);
        assert!(z.iter().all(|&x| x == 0.0));
        // A shorter request of a pooled size still gets exactly its length.
        drop(z);
        let shorter = Buffer::for_overwrite(n - 5);
        assert_eq!(shorter.len(), n - 5);
    }

    #[test]
    fn small_requests_do_not_take_large_buffers() {
        let big = MIN_POOLED * 40 + 3;
        let a = Buffer::for_overwrite(big);
        let ptr = a.as_ptr();
        drop(a);
        let small = Buffer::for_overwrite(MIN_POOLED * 2);
        assert_ne!(small.as_ptr(), ptr);
        assert!(small.0.capacity() < big);
    }
}
