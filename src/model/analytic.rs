//! The analytic model: `B`, `B⁺`, `h` straight from the simulated system (docs/math.md §6).
//!
//! Chain: `B = [0; M(q)⁻¹]` (interleaved rows), `B⁺ = M(q)` in the q̈ columns,
//! `h = f(y, 0)`. Linear system: `B = [0; Bu]`, `B⁺ = Bu⁻¹` in the q̈ columns, `h = A y + c`.
//! Both are exact because `f` is affine in `u` for these systems.

use super::{DynamicsModel, LocalModel};
use crate::scalar::Real;
use crate::system::chain::Cholesky;
use crate::system::{MAX_LINKS, System};

/// The ground-truth model of a [`System`].
#[derive(Clone, Debug)]
pub struct AnalyticModel {
    system: System,
    /// `Bu⁻¹` for the linear system (row-major D × D), computed once.
    bu_inv: Vec<f64>,
}

impl AnalyticModel {
    /// `Bu` of a linear system must be invertible; `config::validate` checks it.
    pub fn new(system: System) -> Self {
        let bu_inv = match &system {
            System::Linear(lin) => {
                let d = lin.dof;
                let bu = nalgebra::DMatrix::from_row_slice(d, d, &lin.bu);
                // Invariant: validated invertible before a system is built.
                let inv = bu.try_inverse().unwrap_or_else(|| nalgebra::DMatrix::zeros(d, d));
                (0..d * d).map(|k| inv[(k / d, k % d)]).collect()
            }
            System::Chain(_) => Vec::new(),
        };
        Self { system, bu_inv }
    }

    pub fn system(&self) -> &System {
        &self.system
    }

    /// `Bu⁻¹` of a linear system (row-major D × D); empty for a chain.
    pub fn bu_inverse(&self) -> &[f64] {
        &self.bu_inv
    }
}

impl<T: Real> DynamicsModel<T> for AnalyticModel {
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let d = self.system.dof();
        let n = 2 * d;
        out.n = n;
        out.d = d;
        out.b[..n * d].fill(T::zero());
        out.b_pinv[..n * d].fill(T::zero());
        match &self.system {
            System::Linear(lin) => {
                for i in 0..d {
                    for j in 0..d {
                        out.b[(2 * i + 1) * d + j] = T::of(lin.bu[i * d + j]);
                        out.b_pinv[j * n + 2 * i + 1] = T::of(self.bu_inv[j * d + i]);
                    }
                }
                let zero = [T::zero(); MAX_LINKS];
                lin.derivative(y, &zero[..d], &mut out.h[..n]);
            }
            System::Chain(chain) => {
                let terms = chain.terms(y);
                let chol = Cholesky::new(&terms.mass, d);
                let mut col = [T::zero(); MAX_LINKS];
                for j in 0..d {
                    col[..d].fill(T::zero());
                    col[j] = T::one();
                    chol.solve_in_place(&mut col);
                    for (i, &c) in col[..d].iter().enumerate() {
                        out.b[(2 * i + 1) * d + j] = c;
                        out.b_pinv[j * n + 2 * i + 1] = terms.mass[j][i];
                    }
                }
                let mut acc = [T::zero(); MAX_LINKS];
                for (a, &b) in acc[..d].iter_mut().zip(&terms.bias[..d]) {
                    *a = -b;
                }
                chol.solve_in_place(&mut acc);
                for i in 0..d {
                    out.h[2 * i] = y[2 * i + 1];
                    out.h[2 * i + 1] = acc[i];
                }
            }
        }
    }

    /// The instantaneous derivative.
    fn prediction(&self) -> super::Prediction {
        super::Prediction::Instantaneous
    }

    /// The simulator's own RK4 step: the shadow rollout of an exact model is exact.
    fn advance(&self, y: &mut [T], u: &[T], _local: &LocalModel<T>, dt: f64, substeps: usize) {
        crate::system::rk4(&self.system, y, u, dt, substeps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::{Chain, LinearSystem, Link};

    fn check_against_linearisation(system: System, y: &[f64]) {
        let d = system.dof();
        let n = 2 * d;
        let model = AnalyticModel::new(system.clone());
        let mut lm = LocalModel::<f64>::new(d);
        model.local_model(y, &mut lm);
        let lin = system.linearise(y, &vec![0.3; d]);
        for i in 0..n {
            for j in 0..d {
                assert!((lm.b_at(i, j) - lin.b[(i, j)]).abs() < 1e-6, "B[{i}][{j}]");
            }
            assert!((lm.h[i] - lin.h[i]).abs() < 1e-5 * lin.h[i].abs().max(1.0), "h[{i}]");
        }
        // B⁺ B = I.
        for a in 0..d {
            for c in 0..d {
                let s: f64 = (0..n).map(|i| lm.b_pinv_at(a, i) * lm.b_at(i, c)).sum();
                assert!((s - if a == c { 1.0 } else { 0.0 }).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn analytic_matches_central_differences() {
        check_against_linearisation(System::Linear(LinearSystem::preset()), &[0.2, -0.1, 0.4, 0.3]);
        let quad = Chain::new(vec![Link { mass: 1.0, length: 1.0, damping: 0.1 }; 4], 9.81);
        check_against_linearisation(System::Chain(quad), &[0.3, 1.0, -0.7, 0.2, 1.1, -2.0, 0.4, 0.5]);
    }
}
