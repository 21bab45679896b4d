//! The 2-DoF linear benchmark system of docs/math.md §1: `q̈ = Aq q + Ad q̇ + Bu u + c`.

use super::{Dynamics, MAX_LINKS, MassTerms};
use crate::scalar::Arith;

/// Joint-space linear dynamics with `D` degrees of freedom (row-major `D × D` matrices).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSystem {
    pub dof: usize,
    /// Stiffness-like coupling `Aq` (D × D, row-major), 1/s².
    pub aq: Vec<f64>,
    /// Damping-like coupling `Ad` (D × D, row-major), 1/s.
    pub ad: Vec<f64>,
    /// Input matrix `Bu` (D × D, row-major); must be invertible.
    pub bu: Vec<f64>,
    /// Constant drift `c` (D), rad/s².
    pub c: Vec<f64>,
    /// `Bu⁻¹` (D × D, row-major): the analytic model's `B⁺`.
    pub bu_inv: Vec<f64>,
}

impl LinearSystem {
    /// The docs/math.md §1 preset.
    pub fn preset() -> Self {
        let bu = vec![1.0, 0.2, 0.0, 0.8];
        let d = 2;
        let m = nalgebra::DMatrix::from_row_slice(d, d, &bu);
        // Invariant: the preset's Bu is invertible (det 0.8).
        let inv = m.try_inverse().unwrap_or_else(|| nalgebra::DMatrix::zeros(d, d));
        Self {
            dof: d,
            aq: vec![-2.0, 0.5, 0.3, -1.5],
            ad: vec![-0.4, 0.0, 0.1, -0.6],
            bu,
            c: vec![0.5, -0.3],
            bu_inv: (0..d * d).map(|k| inv[(k / d, k % d)]).collect(),
        }
    }

    #[inline(always)]
    pub fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        let d = self.dof;
        for i in 0..d {
            let mut acc = T::of(self.c[i]);
            for j in 0..d {
                acc += T::of(self.aq[i * d + j]) * y[2 * j]
                    + T::of(self.ad[i * d + j]) * y[2 * j + 1]
                    + T::of(self.bu[i * d + j]) * u[j];
            }
            ydot[2 * i] = y[2 * i + 1];
            ydot[2 * i + 1] = acc;
        }
    }
}

/// Core-µs of one 10-substep RK4 control step on the lane engine.
const STEP_US: f64 = 0.6;

impl Dynamics for LinearSystem {
    fn dof(&self) -> usize {
        self.dof
    }

    #[inline(always)]
    fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        LinearSystem::derivative(self, y, u, ydot)
    }

    /// `M⁻¹ = Bu`, `M = Bu⁻¹`, `q̈(u = 0) = Aq q + Ad q̇ + c`.
    #[inline(always)]
    fn mass_terms<T: Arith>(&self, y: &[T]) -> MassTerms<T> {
        let d = self.dof;
        let mut out = MassTerms {
            mass_inv: [[T::zero(); MAX_LINKS]; MAX_LINKS],
            mass: [[T::zero(); MAX_LINKS]; MAX_LINKS],
            drift: [T::zero(); MAX_LINKS],
        };
        for i in 0..d {
            for j in 0..d {
                out.mass_inv[i][j] = T::of(self.bu[i * d + j]);
                out.mass[i][j] = T::of(self.bu_inv[i * d + j]);
            }
        }
        let zero = [T::zero(); MAX_LINKS];
        let mut ydot = [T::zero(); 2 * MAX_LINKS];
        self.derivative(y, &zero[..d], &mut ydot[..2 * d]);
        for i in 0..d {
            out.drift[i] = ydot[2 * i + 1];
        }
        out
    }

    /// `M⁻¹ = Bu` is O(1): fixed gains.
    fn tracking_gains(&self, _dt: f64, _via: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
        (vec![50.0; self.dof], vec![10.0; self.dof])
    }

    /// `1 / (Bu)_ii`: `M⁻¹ = Bu` itself, not the inverse of its inverse.
    fn effective_inertia(&self) -> Vec<f64> {
        (0..self.dof).map(|i| 1.0 / self.bu[i * self.dof + i]).collect()
    }

    fn step_core_us(&self) -> f64 {
        STEP_US
    }

    fn gpu_shader(&self) -> super::GpuShader {
        super::GpuShader { name: "linear", source: include_str!("../../shaders/linear.wgsl") }
    }

    /// `Aq`, `Ad`, `Bu`, `Bu⁻¹` (row-major, stride 8) at 0, 64, 128, 192 and `c` at 256
    /// (shaders/linear.wgsl).
    fn gpu_params(&self, out: &mut [f64; super::GPU_PARAMS]) {
        let d = self.dof;
        for i in 0..d {
            for j in 0..d {
                let (e, k) = (i * MAX_LINKS + j, i * d + j);
                out[e] = self.aq[k];
                out[64 + e] = self.ad[k];
                out[128 + e] = self.bu[k];
                out[192 + e] = self.bu_inv[k];
            }
            out[256 + i] = self.c[i];
        }
    }
}
