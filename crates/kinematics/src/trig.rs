//! `sin` and `cos` of a joint angle together, for the joint transforms that the plant and the
//! controller evaluate about 35 times per 125 µs step (7 joints; three RK4 stages, the fourth
//! reuses the step's FK; two forward kinematics). libm's `sincos` handles every double and
//! costs about as much as the rest of a joint transform; joint angles are small, so a short Cody-Waite reduction by π/2 and the
//! minimax kernels of fdlibm (Sun Microsystems, `k_sin.c` / `k_cos.c`, whose coefficients
//! are used here) do the same to within an ulp. Larger or non-finite arguments go to libm.

// The constants are written with fdlibm's published digits (more than a double holds).
#![allow(clippy::excessive_precision)]

/// π/2 split so that `k · PIO2_HI` is exact for the |k| used here (fdlibm's `pio2_1`).
const PIO2_HI: f64 = 1.570_796_326_734_125_614_17e+00;
/// π/2 - PIO2_HI (fdlibm's `pio2_1t`).
const PIO2_LO: f64 = 6.077_100_506_506_192_249_32e-11;
/// Above this the two-part reduction loses accuracy; libm takes over.
const REDUCE_LIMIT: f64 = 1.0e5;

const S1: f64 = -1.666_666_666_666_663_243_48e-01;
const S2: f64 = 8.333_333_333_322_489_461_24e-03;
const S3: f64 = -1.984_126_982_985_794_931_34e-04;
const S4: f64 = 2.755_731_370_707_006_767_89e-06;
const S5: f64 = -2.505_076_025_340_686_341_95e-08;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

const C1: f64 = 4.166_666_666_666_660_190_37e-02;
const C2: f64 = -1.388_888_888_887_410_957_49e-03;
const C3: f64 = 2.480_158_728_947_672_941_78e-05;
const C4: f64 = -2.755_731_435_139_066_330_35e-07;
const C5: f64 = 2.087_572_321_298_174_827_90e-09;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `(sin x, cos x)`.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    // One comparison sends NaN and ±inf to libm too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(x.abs() < REDUCE_LIMIT) {
        return x.sin_cos();
    }
    // Nearest integer by adding and removing 1.5·2⁵² (exact for |x 2/π| < 2⁵¹; ties go to
    // even, either neighbour reduces to |r| <= π/4): `f64::round` is a libm call on
    // baseline x86-64, which has no rounding instruction.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let k = (x * std::f64::consts::FRAC_2_PI + SHIFTER) - SHIFTER;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c =
        w + (((1.0 - w) - hz) + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))))));
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    /// Within about an ulp of libm over the joint range and beyond, at the quadrant
    /// boundaries and through the hand-over to libm.
    #[test]
    fn matches_libm() {
        let mut worst: f64 = 0.0;
        let mut check = |x: f64| {
            let (s, c) = sin_cos(x);
            let (se, ce) = x.sin_cos();
            worst = worst.max((s - se).abs()).max((c - ce).abs());
        };
        for i in -2_000_000..=2_000_000 {
            check(i as f64 * 1.7e-5);
        }
        let h = std::f64::consts::FRAC_PI_2;
        for k in -40..=40 {
            for d in [-1e-9, -1e-15, 0.0, 1e-15, 1e-9] {
                check(k as f64 * h + d);
            }
        }
        for x in [1e-300, -1e-300, 0.0, -0.0, 99_999.9, 100_000.0, 1e7] {
            check(x);
        }
        assert!(
            worst <= 2.3e-16,
            "worst absolute deviation from libm {worst:e}"
        );
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        assert_eq!(
            sin_cos(f64::INFINITY).0.is_nan(),
            f64::INFINITY.sin().is_nan()
        );
    }
}
