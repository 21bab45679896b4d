//! Dynamical systems the ProMP is executed on (docs/math.md §1).
//!
//! State `y = [q1, q̇1, …, qD, q̇D]` (interleaved per joint), control `u ∈ R^D`,
//! continuous dynamics `ẏ = f(y, u)`.

pub mod chain;
pub mod integrate;
pub mod linear;

pub use chain::{Chain, Link, MAX_LINKS};
pub use integrate::{SimulateError, rk4, simulate};
pub use linear::LinearSystem;

use crate::scalar::Arith;
use nalgebra::{DMatrix, DVector};

/// Largest state dimension of the fixed-size hot path.
pub const MAX_STATE: usize = 2 * MAX_LINKS;

/// The CSV columns of a state `[q1, q̇1, …]` of `dof` joints, `,q1,dq1,…,qD,dqD` (each with
/// its leading comma, to follow the columns before it): the header of every state CSV.
pub fn state_columns(dof: usize) -> String {
    (1..=dof).map(|i| format!(",q{i},dq{i}")).collect()
}

/// A simulated system. An enum rather than a trait object so that the per-sample path is
/// generic over the scalar and statically dispatched.
#[derive(Clone, Debug, PartialEq)]
// One `System` per run, read on every derivative call: boxing the chain would only add an
// indirection to the hot path.
#[allow(clippy::large_enum_variant)]
pub enum System {
    Linear(LinearSystem),
    Chain(Chain),
}

/// A local linear model `ẏ ≈ A y + B u + c` around an operating point, written through
/// `h = A y + c` at that point (docs/math.md §4): only `B` and `h` drive the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Linearisation {
    /// `∂f/∂y`, 2D × 2D.
    pub a: DMatrix<f64>,
    /// `∂f/∂u`, 2D × D.
    pub b: DMatrix<f64>,
    /// `f(y, u) − B u`, 2D: the drift at the operating point.
    pub h: DVector<f64>,
}

impl System {
    /// Degrees of freedom `D` (joints).
    pub fn dof(&self) -> usize {
        match self {
            System::Linear(s) => s.dof,
            System::Chain(c) => c.dof(),
        }
    }

    /// State dimension `2D`.
    pub fn state_dim(&self) -> usize {
        2 * self.dof()
    }

    /// `ẏ = f(y, u)`; slices of length `2D`, `D`, `2D`.
    #[inline(always)]
    pub fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        match self {
            System::Linear(s) => s.derivative(y, u, ydot),
            System::Chain(c) => c.derivative(y, u, ydot),
        }
    }

    /// Central-difference linearisation of `f` at `(y, u)`, valid for any system.
    ///
    /// Step `1e-6·max(1, |x|)` per coordinate: near the optimum for central differences of a
    /// smooth f64 function (error ~ ε^(2/3)).
    pub fn linearise(&self, y: &[f64], u: &[f64]) -> Linearisation {
        let (n, d) = (self.state_dim(), self.dof());
        let mut a = DMatrix::zeros(n, n);
        let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
        let mut yp = y.to_vec();
        for j in 0..n {
            let step = 1e-6 * y[j].abs().max(1.0);
            yp[j] = y[j] + step;
            self.derivative(&yp, u, &mut fp);
            yp[j] = y[j] - step;
            self.derivative(&yp, u, &mut fm);
            yp[j] = y[j];
            for i in 0..n {
                a[(i, j)] = (fp[i] - fm[i]) / (2.0 * step);
            }
        }
        let input = self.input_linearisation(y, u);
        Linearisation {
            a,
            b: DMatrix::from_fn(n, d, |i, j| input.b[i * d + j]),
            h: DVector::from_column_slice(&input.h[..n]),
        }
    }

    /// `B* = ∂f/∂u` by central differences and `h* = f(y, u) − B* u`: the ground truth the
    /// prediction errors compare with (docs/math.md §9). Allocation-free (it runs every step of
    /// every rollout of a learned model).
    pub fn input_linearisation(&self, y: &[f64], u: &[f64]) -> InputLinearisation {
        let (n, d) = (self.state_dim(), self.dof());
        let mut out = InputLinearisation { b: [0.0; MAX_STATE * MAX_LINKS], h: [0.0; MAX_STATE] };
        let (mut fp, mut fm) = ([0.0; MAX_STATE], [0.0; MAX_STATE]);
        let mut up = [0.0; MAX_LINKS];
        up[..d].copy_from_slice(&u[..d]);
        for j in 0..d {
            let step = 1e-6 * u[j].abs().max(1.0);
            up[j] = u[j] + step;
            self.derivative(y, &up[..d], &mut fp[..n]);
            up[j] = u[j] - step;
            self.derivative(y, &up[..d], &mut fm[..n]);
            up[j] = u[j];
            for i in 0..n {
                out.b[i * d + j] = (fp[i] - fm[i]) / (2.0 * step);
            }
        }
        self.derivative(y, &u[..d], &mut out.h[..n]);
        for i in 0..n {
            for (j, &uj) in u[..d].iter().enumerate() {
                out.h[i] -= out.b[i * d + j] * uj;
            }
        }
        out
    }
}

/// `B*` (row-major n × d) and `h*` (n) of [`System::input_linearisation`].
#[derive(Clone, Copy, Debug)]
pub struct InputLinearisation {
    pub b: [f64; MAX_STATE * MAX_LINKS],
    pub h: [f64; MAX_STATE],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linearisation_of_linear_system_is_exact() {
        let lin = LinearSystem::preset();
        let sys = System::Linear(lin.clone());
        let y = [0.3, -0.2, 1.1, 0.4];
        let u = [0.7, -1.3];
        let l = sys.linearise(&y, &u);
        // Rows of q̈_i: [Aq | Ad] interleaved; rows of q̇_i: unit vectors.
        for i in 0..2 {
            for j in 0..2 {
                assert!((l.a[(2 * i + 1, 2 * j)] - lin.aq[2 * i + j]).abs() < 1e-8);
                assert!((l.a[(2 * i + 1, 2 * j + 1)] - lin.ad[2 * i + j]).abs() < 1e-8);
                assert!((l.b[(2 * i + 1, j)] - lin.bu[2 * i + j]).abs() < 1e-8);
                assert!(l.b[(2 * i, j)].abs() < 1e-12);
            }
            assert!((l.a[(2 * i, 2 * i + 1)] - 1.0).abs() < 1e-10);
        }
        let ay = &l.a * DVector::from_column_slice(&y);
        for i in 0..2 {
            // h = A y + c.
            assert!((l.h[2 * i + 1] - (ay[2 * i + 1] + lin.c[i])).abs() < 1e-7);
        }
    }
}
