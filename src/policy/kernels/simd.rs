//! Runtime choice of the instruction set for the hand-written loops of the CPU kernels
//! (Winograd transforms, im2col, ...).
//!
//! The crate is built for the baseline x86-64 (SSE2), so that the binary runs on any PC at a
//! bench; gemm picks AVX2 or AVX-512 at run time by itself, but our own loops would stay
//! 4 lanes wide. [`multiversioned!`](crate::multiversioned) compiles a function three times
//! (AVX-512, AVX2 + FMA, baseline) and calls the widest one this CPU runs. The arithmetic is
//! the same IEEE operations in the same order on every path (Rust never contracts `a * b + c`
//! into an FMA on its own), so the results are bit-identical; the tests check that.

use std::cell::Cell;
use std::sync::OnceLock;

/// An instruction-set level, lowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Baseline,
    Avx2,
    Avx512,
}

thread_local! {
    /// A cap on the level for this thread (tests run each path).
    static CAP: Cell<Level> = const { Cell::new(Level::Avx512) };
}

/// This CPU's best level, detected once (no cap).
pub fn detected() -> Level {
    static DETECTED: OnceLock<Level> = OnceLock::new();
    *DETECTED.get_or_init(detect)
}

/// The level multiversioned functions use on this thread: this CPU's best, under the cap.
pub fn current() -> Level {
    detected().min(CAP.get())
}

/// Runs `f` with multiversioned functions capped at `level` on this thread.
pub fn capped<R>(level: Level, f: impl FnOnce() -> R) -> R {
    let before = CAP.replace(level);
    let r = f();
    CAP.set(before);
    r
}

fn detect() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
            return Level::Avx512;
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Level::Avx2;
        }
    }
    Level::Baseline
}

/// Defines `fn name(args) -> R` whose body is compiled for AVX-512, for AVX2 + FMA and for
/// the baseline, and which runs the widest this CPU (and [`current`]) allows. Arguments are
/// plain identifiers; the helpers the body calls should be `#[inline]` so that they are
/// compiled into each version.
#[macro_export]
macro_rules! multiversioned {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::policy::kernels::simd::{current, Level};
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
                match current() {
                    // SAFETY: `current` never exceeds what this CPU was detected to support.
                    Level::Avx512 => return unsafe { avx512($($arg),*) },
                    Level::Avx2 => return unsafe { avx2($($arg),*) },
                    Level::Baseline => {}
                }
            }
            body($($arg),*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_is_honoured_and_restored() {
        let best = current();
        for level in [Level::Baseline, Level::Avx2, Level::Avx512] {
            capped(level, || assert_eq!(current(), best.min(level)));
        }
        assert_eq!(current(), best);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
            assert_eq!(best, Level::Avx512);
        }
    }
}
