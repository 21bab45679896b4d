//! Classical fourth-order Runge–Kutta with the control held over the step (docs/math.md §1).

use super::{MAX_STATE, System};
use crate::scalar::Arith;

/// Advances `y` by `dt` seconds in `substeps` RK4 substeps with `u` held constant.
///
/// Allocation-free: the stages live on the stack (state dimension ≤ [`MAX_STATE`]).
#[inline(always)]
pub fn rk4<T: Arith>(sys: &System, y: &mut [T], u: &[T], dt: f64, substeps: usize) {
    let n = y.len();
    let h = T::of(dt / substeps as f64);
    let half = T::of(0.5) * h;
    let sixth = h / T::of(6.0);
    let two = T::of(2.0);
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        [T::zero(); MAX_STATE],
        [T::zero(); MAX_STATE],
        [T::zero(); MAX_STATE],
        [T::zero(); MAX_STATE],
        [T::zero(); MAX_STATE],
    );
    for _ in 0..substeps {
        sys.derivative(y, u, &mut k1[..n]);
        for i in 0..n {
            tmp[i] = y[i] + half * k1[i];
        }
        sys.derivative(&tmp[..n], u, &mut k2[..n]);
        for i in 0..n {
            tmp[i] = y[i] + half * k2[i];
        }
        sys.derivative(&tmp[..n], u, &mut k3[..n]);
        for i in 0..n {
            tmp[i] = y[i] + h * k3[i];
        }
        sys.derivative(&tmp[..n], u, &mut k4[..n]);
        for i in 0..n {
            y[i] += sixth * (k1[i] + two * k2[i] + two * k3[i] + k4[i]);
        }
    }
}

/// A trajectory that left the finite range.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimulateError {
    #[error(
        "the state is not finite from step {step} on (t = {t}): the torques or the initial state are too \
         large for the integrator"
    )]
    NonFinite { step: usize, t: f64 },
}

/// States `y_0 … y_steps` under the constant torques `u` (RK4, `substeps` per step of `dt`);
/// an error at the first state that is not finite.
pub fn simulate(
    sys: &System,
    y0: &[f64],
    u: &[f64],
    dt: f64,
    substeps: usize,
    steps: usize,
) -> Result<Vec<Vec<f64>>, SimulateError> {
    let mut y = y0.to_vec();
    let mut out = Vec::with_capacity(steps + 1);
    out.push(y.clone());
    for k in 1..=steps {
        rk4(sys, &mut y, u, dt, substeps);
        if !y.iter().all(|v| v.is_finite()) {
            return Err(SimulateError::NonFinite { step: k, t: k as f64 * dt });
        }
        out.push(y.clone());
    }
    Ok(out)
}
