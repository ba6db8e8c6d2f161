//! The transcendental functions kinevo's own code calls, with the same bits on every x86-64 CPU.
//!
//! `f64::exp`, `sin`, `cos`, ... call the C library, and glibc picks CPU-specific variants of
//! them at run time (FMA, AVX2): a replay with those masked wrote trajectories one unit in the
//! last place apart, and one ulp that crosses an f32 rounding of a motor target changes a trial —
//! so a mixed cluster would give histories that depend on which node ran which job. These are
//! the pure-Rust `libm` crate's, as rapier's `enhanced-determinism` (which forces `libm` in
//! nalgebra's and parry's math too) uses. `sqrt` and the arithmetic operators are correctly
//! rounded by IEEE 754 and need nothing.

pub use libm::{asin, cos, exp, pow, sin};

/// `(sin x, cos x)`.
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}
