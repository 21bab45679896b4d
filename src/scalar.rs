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
}
