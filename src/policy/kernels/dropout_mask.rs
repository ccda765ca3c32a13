//! Filling a dropout mask from the seeded generator: the factors a run of `Pcg64Mcg` draws
//! gives, written into uninitialised memory, several stretches of the run at once.
//!
//! Each draw's state update is a 128-bit multiply that waits on the one before, so one
//! generator leaves the multiplier idle most of the time. The part is cut into [`LANES`]
//! consecutive stretches, each from its own copy of the generator jumped ahead to its first
//! draw, and the lanes are stepped together: the same draws in the same places, about twice
//! as fast.

use std::mem::MaybeUninit;

use rand::RngCore;
use rand_pcg::Pcg64Mcg;

/// Generators stepped together.
const LANES: usize = 4;

/// The factor one 32-bit half of a draw gives: `scale` where `rand`'s `random::<f32>()` of
/// that half, `(u >> 8)·2⁻²⁴`, is below the keep probability, that is where `u >> 8 < below`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Factor {
    pub below: u32,
    pub scale: f32,
}

impl Factor {
    #[inline(always)]
    fn of(self, half: u32) -> f32 {
        if (half >> 8) < self.below {
            self.scale
        } else {
            0.0
        }
    }

    /// Both halves of one draw, the low half first.
    #[inline(always)]
    fn pair(self, draw: u64, out: &mut [MaybeUninit<f32>]) {
        out[0].write(self.of(draw as u32));
        out[1].write(self.of((draw >> 32) as u32));
    }
}

/// Writes factors `first..first + part.len()` of the run of draws that starts at `start`
/// (factor `e` comes from draw `e / 2`, the low half when `e` is even). Every element of
/// `part` is written.
pub(crate) fn fill(start: &Pcg64Mcg, first: usize, part: &mut [MaybeUninit<f32>], f: Factor) {
    let mut rng = start.clone();
    rng.advance((first / 2) as u128);
    let mut part = part;
    if !first.is_multiple_of(2) && !part.is_empty() {
        part[0].write(f.of((rng.next_u64() >> 32) as u32));
        part = &mut part[1..];
    }
    // `part` now starts on a whole draw, the one `rng` gives next.
    let per = part.len() / (2 * LANES);
    let (lanes, tail) = part.split_at_mut(2 * LANES * per);
    if per > 0 {
        let mut gens: [Pcg64Mcg; LANES] = std::array::from_fn(|l| {
            let mut g = rng.clone();
            g.advance((l * per) as u128);
            g
        });
        let mut outs = lanes.chunks_exact_mut(2 * per);
        let out: [&mut [MaybeUninit<f32>]; LANES] =
            std::array::from_fn(|_| outs.next().expect("LANES stretches"));
        for j in (0..2 * per).step_by(2) {
            let draws: [u64; LANES] = std::array::from_fn(|l| gens[l].next_u64());
            for l in 0..LANES {
                f.pair(draws[l], &mut out[l][j..j + 2]);
            }
        }
        rng.advance((LANES * per) as u128);
    }
    let mut pairs = tail.chunks_exact_mut(2);
    for pair in &mut pairs {
        f.pair(rng.next_u64(), pair);
    }
    if let [last] = pairs.into_remainder() {
        last.write(f.of(rng.next_u64() as u32));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `MaybeUninit` slice → initialised slice, once every element has been written.
    ///
    /// # Safety
    /// Every element of `s` must have been written.
    unsafe fn assume_init(s: &[MaybeUninit<f32>]) -> &[f32] {
        // SAFETY: the caller promises every element is initialised; `MaybeUninit<f32>` has
        // `f32`'s layout.
        unsafe { &*(s as *const [MaybeUninit<f32>] as *const [f32]) }
    }

    /// The factors one generator gives, drawn one by one.
    fn plain(start: &Pcg64Mcg, first: usize, n: usize, f: Factor) -> Vec<f32> {
        let mut rng = start.clone();
        let mut all = Vec::new();
        while all.len() < first + n {
            let v = rng.next_u64();
            all.push(f.of(v as u32));
            all.push(f.of((v >> 32) as u32));
        }
        all[first..first + n].to_vec()
    }

    #[test]
    fn lanes_give_the_factors_of_one_generator_at_any_offset_and_length() {
        let start = Pcg64Mcg::new(11 | 1);
        let f = Factor {
            below: (0.7f64 * 16_777_216.0).ceil() as u32,
            scale: 1.0 / 0.7,
        };
        // Lengths around the lanes' multiple (8), odd and even offsets, an empty part.
        for first in [0usize, 1, 2, 7, 1_000, 1_001] {
            for n in [0usize, 1, 2, 7, 8, 9, 15, 16, 17, 31, 1_003] {
                let mut got = vec![MaybeUninit::new(f32::NAN); n];
                fill(&start, first, &mut got, f);
                let got = unsafe { assume_init(&got) };
                assert_eq!(
                    got,
                    plain(&start, first, n, f),
                    "first {first}, {n} factors"
                );
            }
        }
    }
}
