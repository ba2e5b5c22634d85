//! sin and cos of angles in degrees, and the attitude's rotation R = Rz(ψ)·Ry(θ)·Rx(φ), lane by
//! lane: one implementation for a single pose ([`Pose::rotation`](super::Pose::rotation), `L =
//! 1`) and for the vector lanes of [`lanes`](super::lanes) (`L = 4`), so that both give the same
//! bits. Each lane is the same sequence of IEEE operations (no fused multiply-add, no call), and
//! the compiler keeps four lanes in one vector register: the localize job's lanes turn the
//! attitudes of four stations at once instead of calling libm's `sin_cos` three times a station.
//!
//! The reduction is exact: x = 90°·q + r with q = round(x / 90°) and r = x − 90°·q computed
//! without rounding (90·q is exact for |q| < 2⁴⁶ and the difference is exact by Sterbenz's lemma),
//! so |r| ≤ 45° (a hair more when x / 90 rounds to the other side of a half). Only r·π/180 is
//! rounded, once, and the kernels are fdlibm's `__kernel_sin` and `__kernel_cos` on |r| ≤ π/4:
//! the result is within 1.6 units in the last place of the true sin and cos of x degrees (the
//! worst of 200,000 angles up to 10⁷°, against 200-bit arithmetic: `cargo run --release
//! --example degrees_dump | python3 scripts/degrees-accuracy.py`), and exact where it should be
//! (sin 90° = 1, cos 90° = 0, sin 180° = 0, ...). libm's `x.to_radians().sin_cos()` rounds
//! x·π/180 first: cos 90° comes out 6·10⁻¹⁷, and near a zero of sin or cos within ±720° the
//! same script finds it 3·10⁵ units off; at x = 10⁶° the rounding alone is 3.6·10⁻¹² of
//! absolute error. Angles of 2⁴⁰° or more are first reduced modulo 360° (exact: `%` on floats
//! is), out of line. NaN and ±∞ give NaN.

use super::lane::Lane;

/// fdlibm `__kernel_sin`: sin x ≈ x + x³(S1 + x²(S2 + … + x²S6)) on |x| ≤ π/4 (fdlibm's
/// decimals as published, which name the doubles exactly).
#[allow(clippy::excessive_precision)]
const S: [f64; 6] = [
    -1.666_666_666_666_663_243_48e-1,
    8.333_333_333_322_489_461_24e-3,
    -1.984_126_982_985_794_931_34e-4,
    2.755_731_370_707_006_767_89e-6,
    -2.505_076_025_340_686_341_95e-8,
    1.589_690_995_211_550_102_21e-10,
];

/// fdlibm `__kernel_cos`: cos x ≈ 1 − x²/2 + x⁴(C1 + x²(C2 + … + x²C6)) on |x| ≤ π/4.
#[allow(clippy::excessive_precision)]
const C: [f64; 6] = [
    4.166_666_666_666_660_190_37e-2,
    -1.388_888_888_887_410_957_49e-3,
    2.480_158_728_947_672_941_78e-5,
    -2.755_731_435_139_066_330_35e-7,
    2.087_572_321_298_174_827_90e-9,
    -1.135_964_755_778_819_482_65e-11,
];

/// From this magnitude on an angle is reduced modulo 360° first (90·q stays exact below it).
const LARGE_DEG: f64 = 1_099_511_627_776.0; // 2⁴⁰

/// (sin x, cos x) of angles x in degrees, lane by lane (module docs).
#[inline(always)]
pub fn sin_cos_deg<const L: usize>(x: Lane<L>) -> (Lane<L>, Lane<L>) {
    let (mut x, mut s, mut c) = (x, x, x);
    sin_cos_deg_each(&mut x.0, &mut s.0, &mut c.0);
    (s, c)
}

/// sin and cos of every angle of `x`, degrees, into `s` and `c` (`x` is reduced in place where
/// an angle is large): one loop over the angles with a plain body, which the compiler's loop
/// vectorizer turns into vector code (four angles an instruction with AVX2). A short fixed
/// count is unrolled first and vectorised only in part, so the lanes hand over all their angles
/// at once ([`AttitudeTrig::new`]: 3·L).
#[inline(always)]
fn sin_cos_deg_each(x: &mut [f64], s: &mut [f64], c: &mut [f64]) {
    let mut large = false;
    for v in x.iter() {
        large |= v.abs() >= LARGE_DEG;
    }
    if large {
        // Out of line: a `%` among the lanes would be computed for every angle and blended.
        reduce_large(x);
    }
    for ((x, s), c) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
        (*s, *c) = reduced_sin_cos_deg(*x);
    }
}

/// x modulo 360° (exact) where |x| ≥ 2⁴⁰°; NaN and ±∞ as they are.
#[cold]
#[inline(never)]
fn reduce_large(x: &mut [f64]) {
    for v in x {
        if v.abs() >= LARGE_DEG {
            *v %= 360.0;
        }
    }
}

/// y rounded to the nearest integer, halves to even, for |y| < 2⁵¹: adding and taking away
/// 1.5·2⁵² leaves no fraction (the sum's last place is 1) and rounds as the hardware does, to
/// nearest even. Two additions, no call: `f64::round_ties_even` is a libm call on a machine
/// without SSE4.1, where the single-pose path runs.
#[inline(always)]
fn round_half_even(y: f64) -> f64 {
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²
    (y + SHIFT) - SHIFT
}

/// (sin x, cos x) of x degrees, |x| < 2⁴⁰ (module docs).
#[inline(always)]
fn reduced_sin_cos_deg(x: f64) -> (f64, f64) {
    let q = round_half_even(x * (1.0 / 90.0));
    // The quadrant, q mod 4 as n in −2..=2 (exact: q is an integer below 2⁴⁶ in magnitude).
    let n = q - round_half_even(q * 0.25) * 4.0;
    let r = (x - q * 90.0) * (std::f64::consts::PI / 180.0);
    let z = r * r;
    let sin = r + z * r * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])))));
    let cos = {
        let p = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
        let hz = z * 0.5;
        let w = 1.0 - hz;
        w + (((1.0 - w) - hz) + z * p)
    };
    // sin(r + 90°n), cos(r + 90°n): odd quadrants (±1) swap sin and cos, −2, −1 and 2 negate
    // sin, −2, 1 and 2 negate cos. 0 − x rather than −x: cos 90° = +0, as at 0°.
    let swap = (n == 1.0) | (n == -1.0);
    let (a, b) = if swap { (cos, sin) } else { (sin, cos) };
    let s = if (n == 2.0) | (n == -2.0) | (n == -1.0) {
        0.0 - a
    } else {
        a
    };
    let c = if (n == 2.0) | (n == -2.0) | (n == 1.0) {
        0.0 - b
    } else {
        b
    };
    (s, c)
}

/// sin and cos of roll φ, pitch θ and heading ψ.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeTrig<const L: usize> {
    pub roll: (Lane<L>, Lane<L>),
    pub pitch: (Lane<L>, Lane<L>),
    pub heading: (Lane<L>, Lane<L>),
}

impl<const L: usize> AttitudeTrig<L> {
    /// Of `[roll, pitch, heading]`, degrees.
    #[inline(always)]
    pub fn new(attitude_deg: [Lane<L>; 3]) -> Self {
        // All 3·L angles in one loop ([`sin_cos_deg_each`]).
        let mut x = attitude_deg.map(|a| a.0);
        let (mut s, mut c) = (x, x);
        sin_cos_deg_each(
            x.as_flattened_mut(),
            s.as_flattened_mut(),
            c.as_flattened_mut(),
        );
        let pair = |i: usize| (Lane(s[i]), Lane(c[i]));
        Self {
            roll: pair(0),
            pitch: pair(1),
            heading: pair(2),
        }
    }

    /// R = Rz(ψ)·Ry(θ)·Rx(φ) by rows, multiplied out (takes the gradiometer frame to the world;
    /// a test checks it against quaternions). A lane whose roll and pitch are both zero gets
    /// Rz(ψ) = [[c, −s, 0], [s, c, 0], [0, 0, 1]] exactly (the product would give the same
    /// numbers up to the signs of some zeros).
    #[inline(always)]
    pub fn rotation(&self, level: [bool; L]) -> [[Lane<L>; 3]; 3] {
        let ((sr, cr), (sp, cp), (s, c)) = (self.roll, self.pitch, self.heading);
        let (sp_sr, sp_cr) = (sp * sr, sp * cr);
        let mut m = [
            [c * cp, c * sp_sr - s * cr, c * sp_cr + s * sr],
            [s * cp, s * sp_sr + c * cr, s * sp_cr - c * sr],
            [-sp, cp * sr, cp * cr],
        ];
        let (z, o) = (Lane::splat(0.0), Lane::splat(1.0));
        let rz = [[c, -s, z], [s, c, z], [z, z, o]];
        for (row, rz_row) in m.iter_mut().zip(&rz) {
            for (x, v) in row.iter_mut().zip(rz_row) {
                for (l, &flat) in level.iter().enumerate() {
                    x.0[l] = if flat { v.0[l] } else { x.0[l] };
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn one(x: f64) -> (f64, f64) {
        let (s, c) = sin_cos_deg(Lane([x]));
        (s.0[0], c.0[0])
    }

    /// Units in the last place of `x` (at least the smallest normal's, for values near 0).
    fn ulp(x: f64) -> f64 {
        let a = x.abs().max(f64::MIN_POSITIVE);
        f64::from_bits(a.to_bits() + 1) - a
    }

    #[test]
    fn exact_where_the_angle_is_a_multiple_of_ninety_degrees() {
        for (k, (s, c)) in [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0)]
            .into_iter()
            .enumerate()
        {
            for turns in [-3.0, -1.0, 0.0, 1.0, 7.0, 1e9] {
                let x = 90.0 * k as f64 + 360.0 * turns;
                assert_eq!(one(x), (s, c), "{x}°");
            }
        }
        // cos 90° is +0, as cos 0° is +1: no negative zeros out of the quadrant swap.
        assert!(one(90.0).1.is_sign_positive() && one(-90.0).1.is_sign_positive());
        assert!(one(0.0).0.is_sign_positive() && one(180.0).0.is_sign_positive());
    }

    #[test]
    fn known_values_to_the_last_place() {
        // sin 30° = 1/2, cos 60° = 1/2, sin 45° = cos 45° = 1/√2, sin 60° = √3/2: the nearest
        // doubles of the exact values, or one place from them.
        let half_sqrt2 = std::f64::consts::FRAC_1_SQRT_2;
        let half_sqrt3 = 3f64.sqrt() / 2.0;
        for (x, s, c) in [
            (30.0, 0.5, half_sqrt3),
            (45.0, half_sqrt2, half_sqrt2),
            (60.0, half_sqrt3, 0.5),
            (150.0, 0.5, -half_sqrt3),
            (-135.0, -half_sqrt2, -half_sqrt2),
            (390.0, 0.5, half_sqrt3),
        ] {
            let (gs, gc) = one(x);
            assert!((gs - s).abs() <= ulp(s), "sin {x}° = {gs:e}, want {s:e}");
            assert!((gc - c).abs() <= ulp(c), "cos {x}° = {gc:e}, want {c:e}");
        }
    }

    #[test]
    fn large_angles_keep_their_accuracy() {
        // x = 10⁶ + 30 degrees is 30° after whole turns (10⁶ = 2777 · 360 + 280: 280 + 30 = 310°).
        let (s, c) = one(1e6 + 30.0);
        let want = 310f64.to_radians().sin_cos();
        assert!((s - want.0).abs() < 4e-16 && (c - want.1).abs() < 4e-16);
        // Past 2⁴⁰ degrees the angle is reduced modulo 360° first: 2⁵⁰ degrees are 2⁵⁰ mod 360
        // (integer arithmetic) after whole turns.
        let big = 2f64.powi(50);
        let rest = (1u64 << 50) % 360;
        let want = (rest as f64).to_radians().sin_cos();
        let got = one(big);
        assert!((got.0 - want.0).abs() < 4e-16 && (got.1 - want.1).abs() < 4e-16);
        assert!(one(f64::NAN).0.is_nan() && one(f64::INFINITY).1.is_nan());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        /// Against libm on angles small enough that converting them to radians first costs
        /// libm nothing that matters (|x| ≤ 720°, where an ulp of x·π/180 is 1.8·10⁻¹⁵ at most):
        /// within that ulp plus two of the result.
        #[test]
        fn agrees_with_libm(x in -720.0f64..720.0) {
            let (s, c) = one(x);
            let (ls, lc) = x.to_radians().sin_cos();
            let slack = ulp(x.to_radians()) + 2.0 * ulp(1.0);
            prop_assert!((s - ls).abs() <= slack, "sin {x}° = {s:e}, libm {ls:e}");
            prop_assert!((c - lc).abs() <= slack, "cos {x}° = {c:e}, libm {lc:e}");
            prop_assert!((s * s + c * c - 1.0).abs() <= 4.0 * ulp(1.0));
        }

        /// Every lane of four gives the bits of one lane alone: the vector lanes and a single
        /// pose turn a station the same way.
        #[test]
        fn four_lanes_give_the_bits_of_one(xs in prop::array::uniform4(-1e7f64..1e7)) {
            let (s, c) = sin_cos_deg(Lane(xs));
            for (l, &x) in xs.iter().enumerate() {
                let (s1, c1) = one(x);
                prop_assert_eq!(s.0[l].to_bits(), s1.to_bits());
                prop_assert_eq!(c.0[l].to_bits(), c1.to_bits());
            }
        }

        /// Odd and even: sin(−x) = −sin x and cos(−x) = cos x exactly (the reduction and the
        /// kernels are symmetric; round-half-even is too).
        #[test]
        fn odd_and_even(x in -1e5f64..1e5) {
            let ((s, c), (sn, cn)) = (one(x), one(-x));
            prop_assert_eq!(s, -sn);
            prop_assert_eq!(c, cn);
        }
    }
}
