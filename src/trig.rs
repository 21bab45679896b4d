//! The sine and cosine of the f64 chain dynamics: the project's own, written in plain IEEE
//! additions and multiplications, in one generic kernel over `L` lanes.
//!
//! Why not libm's: the lane engine steps four rollouts at once, and a per-lane libm call
//! was 43 % of an analytic quad run (docs/performance.md). A vectorised kernel must give the
//! scalar engine's bits in every lane, or the two CPU engines part ways after a few hundred
//! chaotic steps; so both engines call this kernel (`L = 1` and `L = 4`), which performs the
//! same operations in the same order in every lane, with no fused multiply-add (Rust never
//! contracts `a * b + c`) and no branch that depends on a neighbouring lane. The result is
//! also the same on every IEEE platform, where libm's last bit differs between glibc,
//! musl and macOS.
//!
//! # Method
//!
//! - **Reduction.** `n = round(x · 2/π)` by adding and subtracting `1.5 · 2⁵²`, whose
//!   sum's low mantissa bits are `n mod 4` (the quadrant). `r = x − n·π/2` with π/2 in three
//!   parts of 33, 33 and 53 bits (Cody and Waite): for `|n| < 2²⁰` the products with the
//!   first two parts are exact, the first difference with `x` is exact (Sterbenz) and the
//!   second's rounding error is kept, so `r` comes as a pair `r + r_lo` whose error is
//!   far below an ulp of `r`. Arguments beyond [`REDUCE_LIMIT`] (only a rollout that is
//!   diverging gets there, within the step that ends it) are first taken modulo the f64
//!   nearest 2π by the exact IEEE remainder: still deterministic, bounded, and not accurate
//!   there.
//! - **Polynomials** on `|r| ≤ π/4`: Taylor series of sin to `r¹⁷` and of cos to `r¹⁸`
//!   (truncation below `10⁻¹⁹`), in Horner form, with `r_lo` to first order; cos adds
//!   `1 − r²/2` with its rounding error carried separately (the compensation of fdlibm's
//!   `__kernel_cos`).
//! - **Accuracy**, measured against glibc over 10⁶ arguments per range in the tests: within
//!   1 ulp on `|x| ≤ 10⁴`, the same sign of zero, NaN for NaN and ±∞.
//!
//! # The f32 kernel of the GPU
//!
//! [`sin_cos_f32`] is the kernel of the shaders (`sin_cos` in `shaders/dynamics.wgsl`, the same
//! operations in the same order) and of the CPU's f32 mirror of them: WGSL's `sin` and `cos`
//! are only bounded to 2⁻¹¹ absolute on [−π, π] and not at all outside, which would move a
//! robot's q̈ by up to 3e-3 relative on a GPU that takes the bound. The method is Cephes'
//! `sinf`/`cosf`: `n = round(x · 2/π)`, `r = x − n·π/2` with π/2 in three f32 parts (the first
//! two products exact for `|x| ≤` [`REDUCE_LIMIT_F32`]), and minimax polynomials of degree 7
//! (sin) and 8 (cos) on `|r| ≤ π/4`. Measured within 7.6e-8 absolute of the exact values on
//! `|x| ≤ 100` (the test's bound: 1.2e-7); beyond the limit the argument is first taken
//! modulo 2π (bounded, not accurate). A GPU may fuse a multiply and an add: the shader's
//! answer can then differ from the CPU mirror's in its last bits, never by more than the
//! kernel's error.

/// Arguments of larger magnitude are reduced modulo 2π first (see the module doc). Below
/// it `|n| ≤ 2²⁰ · 2/π < 2²⁰`, which keeps the first two products of the reduction exact.
pub const REDUCE_LIMIT: f64 = 1_048_576.0;

/// `1.5 · 2⁵²`: adding it rounds to an integer and leaves that integer in the low mantissa bits.
const SHIFTER: f64 = 6_755_399_441_055_744.0;
const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// π/2 = P1 + P2 + P3 + O(10⁻³⁷); P1 and P2 have 33 significant bits.
const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
const PIO2_2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
const PIO2_3: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);

/// `(−1)ᵏ / (2k + 1)!`, k = 1 … 8.
const SIN: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// `(−1)ᵏ / (2k)!`, k = 2 … 9.
const COS: [f64; 8] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 6_402_373_705_728_000.0,
];

/// `(sin x, cos x)` of one argument: [`sin_cos_lanes`] with one lane.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let (s, c) = sin_cos_lanes([x]);
    (s[0], c[0])
}

/// `(sin x, cos x)` of every lane of `x`; lane `l` of the result depends on lane `l` of `x`
/// alone, bit for bit, whatever `L`.
#[inline(always)]
pub fn sin_cos_lanes<const L: usize>(mut x: [f64; L]) -> ([f64; L], [f64; L]) {
    // NaN goes there too, and stays NaN.
    let beyond = |v: f64| v.is_nan() || v.abs() > REDUCE_LIMIT;
    if x.iter().any(|&v| beyond(v)) {
        for v in x.iter_mut().filter(|v| beyond(**v)) {
            *v %= std::f64::consts::TAU;
        }
    }
    let mut sin = [0.0; L];
    let mut cos = [0.0; L];
    for l in 0..L {
        let x = x[l];
        let t = x * FRAC_2_PI + SHIFTER;
        let n = t - SHIFTER;
        // r + r_lo = x − n·π/2: the first difference is exact, the second's rounding error
        // is recovered (Fast2Sum), and r_lo enters the polynomials to first order.
        let r1 = x - n * PIO2_1;
        let w2 = n * PIO2_2;
        let r2 = r1 - w2;
        let lo = ((r1 - r2) - w2) - n * PIO2_3;
        let r = r2 + lo;
        let r_lo = (r2 - r) + lo;
        let z = r * r;
        let mut ps = SIN[7];
        for c in SIN[..7].iter().rev() {
            ps = *c + z * ps;
        }
        let half = 0.5 * z;
        // At `r = 0` (`x = ±0`) `r2` has the sign of x, which the sums would turn to +0.
        let sin_r = if r == 0.0 { r2 } else { r + ((r * z) * ps + r_lo * (1.0 - half)) };
        let mut pc = COS[7];
        for c in COS[..7].iter().rev() {
            pc = *c + z * pc;
        }
        let w = 1.0 - half;
        let cos_r = w + (((1.0 - w) - half) + ((z * z) * pc - r * r_lo));
        // sin x = (s, c, −s, −c) and cos x = (c, −s, −c, s) in quadrants n mod 4 = 0 … 3.
        let q = t.to_bits();
        let (a, b) = if q & 1 == 0 { (sin_r, cos_r) } else { (cos_r, sin_r) };
        sin[l] = f64::from_bits(a.to_bits() ^ ((q & 2) << 62));
        cos[l] = f64::from_bits(b.to_bits() ^ (((q + 1) & 2) << 62));
    }
    (sin, cos)
}

/// Arguments of larger magnitude go to [`sin_cos_f32`]'s modulo-2π branch first. Below it
/// `|n| < 2¹²`, which keeps the products with the first two parts of π/2 exact.
pub const REDUCE_LIMIT_F32: f32 = 4096.0;

/// π/2 = `F32_PIO2[0] + F32_PIO2[1] + F32_PIO2[2]` (Cephes' `DP1`–`DP3`, doubled): the first
/// part has 8 significant bits, the second 12.
const F32_PIO2: [f32; 3] = [1.570_312_5, 4.837_513e-4, 7.549_79e-8];
/// Cephes' minimax coefficients of `sinf` (r³, r⁵, r⁷) and `cosf` (r⁴, r⁶, r⁸) on `|r| ≤ π/4`.
const F32_SIN: [f32; 3] = [-1.666_665_5e-1, 8.332_161e-3, -1.951_529_6e-4];
const F32_COS: [f32; 3] = [4.166_664_6e-2, -1.388_731_6e-3, 2.443_315_7e-5];

/// `(sin x, cos x)` in f32: the GPU's kernel (module doc), mirrored by `sin_cos` in
/// `shaders/dynamics.wgsl`.
pub fn sin_cos_f32(x: f32) -> (f32, f32) {
    if x.is_nan() {
        return (f32::NAN, f32::NAN);
    }
    let x = if x.abs() > REDUCE_LIMIT_F32 { x % std::f32::consts::TAU } else { x };
    let n = (x * std::f32::consts::FRAC_2_PI).round_ties_even();
    let r = ((x - n * F32_PIO2[0]) - n * F32_PIO2[1]) - n * F32_PIO2[2];
    let z = r * r;
    let sin_r = ((F32_SIN[2] * z + F32_SIN[1]) * z + F32_SIN[0]) * z * r + r;
    let cos_r = ((F32_COS[2] * z + F32_COS[1]) * z + F32_COS[0]) * z * z - 0.5 * z + 1.0;
    match (n as i32) & 3 {
        0 => (sin_r, cos_r),
        1 => (cos_r, -sin_r),
        2 => (-sin_r, -cos_r),
        _ => (-cos_r, sin_r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::PhiloxRng;
    use rand::{Rng, SeedableRng};

    /// Distance in units in the last place between two finite f64 of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let key = |v: f64| {
            let bits = v.to_bits() as i64;
            if bits < 0 { i64::MIN - bits } else { bits }
        };
        key(a).abs_diff(key(b))
    }

    /// Largest ulp distance to libm's over `count` uniform arguments in `±range`.
    fn worst(range: f64, count: usize, seed: u64) -> u64 {
        let mut rng = PhiloxRng::seed_from_u64(seed);
        let mut worst = 0;
        for _ in 0..count {
            let x = rng.random_range(-range..range);
            let (s, c) = sin_cos(x);
            worst = worst.max(ulps(s, x.sin())).max(ulps(c, x.cos()));
        }
        worst
    }

    #[test]
    fn within_one_ulp_of_libm_where_angles_live() {
        for (i, range) in [1e-6, 0.1, 0.8, 2.4, 10.0, 100.0, 1e4].into_iter().enumerate() {
            assert!(worst(range, 1_000_000, i as u64) <= 1, "range ±{range}");
        }
    }

    #[test]
    fn accurate_up_to_the_reduction_limit() {
        // Larger n leaves more of libm's 0.5 ulp and ours to add up; still a few ulps.
        assert!(worst(REDUCE_LIMIT, 1_000_000, 9) <= 2);
    }

    #[test]
    fn special_arguments() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let (s, c) = sin_cos(-0.0);
        assert!(s == 0.0 && s.is_sign_negative() && c == 1.0);
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan(), "{x}");
        }
        // Beyond the limit: reduced modulo 2π, still bounded.
        for x in [2e6, -3.3e9, 1e300, f64::MAX] {
            let (s, c) = sin_cos(x);
            assert!(s.abs() <= 1.0 && c.abs() <= 1.0, "{x}: {s} {c}");
        }
        // At the f64 nearest π/2 libm's correctly rounded values: 1 and π/2 − fl(π/2).
        let x = std::f64::consts::FRAC_PI_2;
        assert_eq!(sin_cos(x), (x.sin(), x.cos()));
        assert_eq!(x.sin(), 1.0);
    }

    /// Lane `l` is the one-lane kernel's answer, whatever its neighbours (one of them huge
    /// or NaN, taking the remainder branch). This is the baseline build; the AVX2 build
    /// inside the lane engine's RK4 is checked end to end by `tests/lanes.rs`.
    #[test]
    fn lanes_equal_the_scalar_bit_for_bit() {
        let mut rng = PhiloxRng::seed_from_u64(3);
        for _ in 0..100_000 {
            let mut x: [f64; 4] = std::array::from_fn(|_| rng.random_range(-20.0..20.0));
            if rng.random_bool(0.01) {
                x[rng.random_range(0..4)] = [f64::NAN, 5e7, -1e12][rng.random_range(0..3)];
            }
            let (s, c) = sin_cos_lanes(x);
            for l in 0..4 {
                let (s1, c1) = sin_cos(x[l]);
                assert_eq!((s[l].to_bits(), c[l].to_bits()), (s1.to_bits(), c1.to_bits()), "{}", x[l]);
            }
        }
    }

    #[test]
    fn the_f32_kernel_is_within_its_stated_error() {
        let mut rng = PhiloxRng::seed_from_u64(21);
        let mut worst = 0.0f64;
        for _ in 0..1_000_000 {
            let x: f32 = rng.random_range(-100.0..100.0);
            let (s, c) = sin_cos_f32(x);
            let x64 = x as f64;
            worst = worst.max((s as f64 - x64.sin()).abs()).max((c as f64 - x64.cos()).abs());
        }
        eprintln!("sin_cos_f32 on ±100: worst absolute error {worst:e}");
        assert!(worst <= 1.2e-7, "worst {worst:e}");
        // Rounding to f32 alone costs up to 3e-8 near ±1: the bound is not loose.
        assert!(worst >= 3e-8, "worst {worst:e}");
        assert_eq!(sin_cos_f32(0.0), (0.0, 1.0));
        let (s, c) = sin_cos_f32(f32::NAN);
        assert!(s.is_nan() && c.is_nan());
        for x in [5e3f32, -1e6, 3e38, f32::INFINITY] {
            let (s, c) = sin_cos_f32(x);
            assert!(s.is_nan() || (s.abs() <= 1.0 && c.abs() <= 1.0), "{x}: {s} {c}");
        }
    }
}
