//! The 2-DoF linear benchmark system of docs/math.md §1: `q̈ = Aq q + Ad q̇ + Bu u + c`.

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
}

impl LinearSystem {
    /// The docs/math.md §1 preset.
    pub fn preset() -> Self {
        Self {
            dof: 2,
            aq: vec![-2.0, 0.5, 0.3, -1.5],
            ad: vec![-0.4, 0.0, 0.1, -0.6],
            bu: vec![1.0, 0.2, 0.0, 0.8],
            c: vec![0.5, -0.3],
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
