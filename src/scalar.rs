//! The scalar the rollout engine is generic over.
//!
//! `f64` is the accurate CPU default; `f32` mirrors the GPU shaders so the two can be
//! compared element by element. Everything computed once per run (ProMP fit, per-time
//! terms) stays `f64`; only per-sample work is generic.

use nalgebra::RealField;

/// A real scalar usable on the per-sample hot path (`f32` or `f64`).
pub trait Real: RealField + Copy + Send + Sync + std::fmt::Debug + 'static {
    /// Conversion from `f64`, rounding to nearest.
    fn of(x: f64) -> Self;
    /// Conversion to `f64` (exact).
    fn to_f64(self) -> f64;
    /// `(sin x, cos x)` of the dynamics: [`crate::trig::sin_cos`] for f64 (the lane engine's
    /// kernel with one lane), the shaders' kernel [`crate::trig::sin_cos_f32`] for the f32
    /// mirror of them.
    fn chain_sin_cos(self) -> (Self, Self);
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn chain_sin_cos(self) -> (Self, Self) {
        crate::trig::sin_cos(self)
    }
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn chain_sin_cos(self) -> (Self, Self) {
        crate::trig::sin_cos_f32(self)
    }
}

/// The arithmetic the chain dynamics and RK4 are written in: a scalar ([`Real`]) or a
/// [`Lanes4`] pack of four rollouts' values stepped at once (SIMD lanes across rollouts).
///
/// Every operation is the IEEE operation of the scalar, lane by lane, in the same order, and
/// `sin_cos` is one kernel for one lane or four ([`crate::trig`]): a pack's lane is
/// bit-identical to the scalar run (no fused multiply-add is ever formed: Rust does not
/// contract `a * b + c`).
pub trait Arith:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + std::ops::DivAssign
{
    /// `x` rounded to the scalar, in every lane.
    fn of(x: f64) -> Self;
    fn zero() -> Self;
    fn one() -> Self;
    fn sqrt(self) -> Self;
    fn sin_cos(self) -> (Self, Self);
}

impl<T: Real> Arith for T {
    #[inline(always)]
    fn of(x: f64) -> Self {
        <T as Real>::of(x)
    }
    #[inline(always)]
    fn zero() -> Self {
        nalgebra::zero::<T>()
    }
    #[inline(always)]
    fn one() -> Self {
        nalgebra::one::<T>()
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        <T as nalgebra::ComplexField>::sqrt(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        self.chain_sin_cos()
    }
}

/// Number of rollouts a [`Lanes4`] pack steps at once.
pub const LANES: usize = 4;

/// Four f64 lanes, one rollout each: the CPU lane engine's number (`cpu-lanes`). Plain arrays
/// that LLVM turns into 2 × SSE2 or, where the engine runs its AVX2 build, one 256-bit
/// register per operation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes4(pub [f64; LANES]);

macro_rules! lane_op {
    ($tr:ident, $f:ident, $atr:ident, $af:ident, $op:tt) => {
        impl std::ops::$tr for Lanes4 {
            type Output = Lanes4;
            #[inline(always)]
            fn $f(self, o: Lanes4) -> Lanes4 {
                Lanes4([self.0[0] $op o.0[0], self.0[1] $op o.0[1], self.0[2] $op o.0[2], self.0[3] $op o.0[3]])
            }
        }
        impl std::ops::$atr for Lanes4 {
            #[inline(always)]
            fn $af(&mut self, o: Lanes4) {
                *self = std::ops::$tr::$f(*self, o);
            }
        }
    };
}
lane_op!(Add, add, AddAssign, add_assign, +);
lane_op!(Sub, sub, SubAssign, sub_assign, -);
lane_op!(Mul, mul, MulAssign, mul_assign, *);
lane_op!(Div, div, DivAssign, div_assign, /);

impl std::ops::Neg for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn neg(self) -> Lanes4 {
        Lanes4(self.0.map(|x| -x))
    }
}

impl Arith for Lanes4 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        Lanes4([x; LANES])
    }
    #[inline(always)]
    fn zero() -> Self {
        Lanes4([0.0; LANES])
    }
    #[inline(always)]
    fn one() -> Self {
        Lanes4([1.0; LANES])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Lanes4(self.0.map(f64::sqrt))
    }
    /// The scalar's kernel on four lanes at once (vectorised where the RK4 is).
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = crate::trig::sin_cos_lanes(self.0);
        (Lanes4(s), Lanes4(c))
    }
}
