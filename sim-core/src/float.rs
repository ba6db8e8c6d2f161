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

/// `libm::exp` of each of `N` values, to the same bits, computed lane by lane without branches
/// so that the compiler can take the lanes together in vector registers (the sigmoids of a fit's
/// batch). It is FreeBSD's `e_exp.c` as `libm` has it, step for step: the same constants and the
/// same IEEE 754 operations in the same order, so the same results, for |x| in (2⁻²⁸, 700). A
/// lane outside that (tiny, huge, infinite or NaN) is handed to `libm::exp` itself.
#[inline(always)] // into the fit's kernels, compiled for the CPU's widest registers
pub fn exp_lanes<const N: usize>(x: [f64; N]) -> [f64; N] {
    // libm's constants, by their bits (its source gives them in hexadecimal too).
    const LN2HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const INVLN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
    const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e);
    const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93);
    const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c);
    const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1);
    const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0);
    // libm's tests on the high word of |x| as comparisons of |x| itself (for numbers ≥ 0 the
    // bits order as the values do): hx > 0x3e300000 (2⁻²⁸), hx > 0x3fd62e42 (0.5·ln 2),
    // hx >= 0x3ff0a2b2 (1.5·ln 2); and the fast range's end, 700, below libm's own 708.39 so that
    // 2ᵏ is a normal number and the scaling one exact multiplication, as scalbn makes it.
    const ABOVE_TINY: f64 = f64::from_bits(0x3e30_0001_0000_0000);
    const ABOVE_HALF_LN2: f64 = f64::from_bits(0x3fd6_2e43_0000_0000);
    const THREE_HALVES_LN2: f64 = f64::from_bits(0x3ff0_a2b2_0000_0000);
    const LARGE: f64 = 700.0;
    const SIGN: u64 = 1 << 63;
    // Adding 1.5·2⁵² rounds a number under 2⁵¹ in magnitude to an integer; 2⁵² + 1023 puts an
    // integer k's biased exponent k + 1023 in the low bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    const BIASED: f64 = 4_503_599_627_371_519.0;
    let mut out = [0.0; N];
    let mut outside = false;
    for (out, &x) in out.iter_mut().zip(&x) {
        let ax = x.abs();
        outside |= !(ABOVE_TINY..LARGE).contains(&ax);
        // k = (int)(INVLN2·x ± 0.5), the cast truncating towards zero.
        let half = f64::from_bits(0.5f64.to_bits() | (x.to_bits() & SIGN));
        let v = INVLN2 * x + half;
        let nearest = (v + ROUND) - ROUND;
        let truncated = if v > 0.0 && nearest > v {
            nearest - 1.0
        } else if v < 0.0 && nearest < v {
            nearest + 1.0
        } else {
            nearest
        };
        let k = if ax >= THREE_HALVES_LN2 {
            truncated
        } else if ax >= ABOVE_HALF_LN2 {
            // 1 − 2·sign
            f64::from_bits(1.0f64.to_bits() | (x.to_bits() & SIGN))
        } else {
            // libm's k = 0 branch sets hi = x, lo = 0: what the lines below give
            // (x − 0·LN2HI = x, 0·LN2LO = +0, x − +0 = x, and a final ·1).
            0.0
        };
        let hi = x - k * LN2HI;
        let lo = k * LN2LO;
        let r = hi - lo;
        let rr = r * r;
        let c = r - rr * (P1 + rr * (P2 + rr * (P3 + rr * (P4 + rr * P5))));
        let y = 1.0 + (r * c / (2.0 - c) - lo + hi);
        // scalbn(y, k) with 2ᵏ normal (|k| ≤ 1010 in the fast range): one multiplication. The
        // mask only keeps a lane outside the range (redone below) harmless.
        let exponent = (k + BIASED).to_bits().wrapping_sub(BIASED.to_bits() - 1023) & 0x7ff;
        *out = y * f64::from_bits(exponent << 52);
    }
    if outside {
        for (out, &x) in out.iter_mut().zip(&x) {
            let ax = x.abs();
            if !(ABOVE_TINY..LARGE).contains(&ax) {
                *out = libm::exp(x);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit for bit `libm::exp`: across the fast range (where the sigmoids of a fit fall), at
    /// the edges of every branch of libm's argument reduction, and outside it.
    #[test]
    fn exp_lanes_has_libm_s_bits() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut values: Vec<f64> = (0..200_000)
            .map(|i| match i % 4 {
                0 => rng.random_range(-40.0..40.0),
                1 => rng.random_range(-1.2..1.2),
                2 => rng.random_range(-800.0..800.0),
                _ => {
                    let scale = f64::from(rng.random_range(-40i32..12)).exp2();
                    rng.random_range(-1.0..1.0) * scale
                }
            })
            .collect();
        let edges = [
            0.0,
            f64::MIN_POSITIVE,
            2f64.powi(-28),
            0.5 * std::f64::consts::LN_2,
            1.5 * std::f64::consts::LN_2,
            700.0,
            708.39,
            709.78,
            745.2,
            f64::INFINITY,
            f64::MAX,
        ];
        for e in edges {
            for ulps in -3i64..=3 {
                // Positive edges, so the bits step within the positive numbers; −v covers the rest.
                let v = f64::from_bits(e.to_bits().saturating_add_signed(ulps));
                values.extend([v, -v]);
            }
        }
        values.push(f64::NAN);
        values.resize(values.len().next_multiple_of(8), f64::NAN);
        for chunk in values.chunks_exact(8) {
            let x: [f64; 8] = chunk.try_into().unwrap();
            for (got, &x) in exp_lanes(x).iter().zip(&x) {
                let want = libm::exp(x);
                assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "exp({x:e}): {got:e}, libm {want:e}"
                );
            }
        }
    }
}
