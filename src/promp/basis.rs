//! Normalised Gaussian basis (thesis §2.3.1): `b_l(t) = exp(−(t − c_l)² / (2h))`,
//! `φ_l = b_l / Σ b`, with analytic first and second time derivatives.

use serde::{Deserialize, Serialize};

/// `M` Gaussian bumps with centres uniform on `[0, duration]` and a common width `h` (s²).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    /// Centres `c_l`, s.
    pub centres: Vec<f64>,
    /// Width `h`, s² (the variance of each bump).
    pub width: f64,
}

/// `φ(t)`, `φ̇(t)`, `φ̈(t)` at one time (M entries each).
#[derive(Clone, Debug, PartialEq)]
pub struct BasisValues {
    pub phi: Vec<f64>,
    pub dphi: Vec<f64>,
    pub ddphi: Vec<f64>,
}

impl Basis {
    /// `m ≥ 2` centres uniform on `[0, duration]`.
    pub fn uniform(m: usize, width: f64, duration: f64) -> Self {
        let centres = (0..m).map(|l| duration * l as f64 / (m - 1) as f64).collect();
        Self { centres, width }
    }

    /// `m ≥ 2` centres uniform on `[t₀, t_end]`, the span of `times` (absolute times: a
    /// grid that starts at `t₀ > 0` gets centres from `t₀` on). On a grid from 0 it equals
    /// [`Basis::uniform`] bit for bit.
    pub fn spanning(m: usize, width: f64, times: &[f64]) -> Self {
        let (t0, t1) = (times[0], times[times.len() - 1]);
        let centres = (0..m).map(|l| t0 + (t1 - t0) * l as f64 / (m - 1) as f64).collect();
        Self { centres, width }
    }

    pub fn len(&self) -> usize {
        self.centres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// `Φ`: row `k` is `φ(times[k])` (`times.len() × M`), one [`Self::eval`] per time.
    pub fn phi_matrix(&self, times: &[f64]) -> nalgebra::DMatrix<f64> {
        let mut phi = nalgebra::DMatrix::zeros(times.len(), self.len());
        for (k, &t) in times.iter().enumerate() {
            phi.row_mut(k).copy_from_slice(&self.eval(t).phi);
        }
        phi
    }

    /// The normalised features and their derivatives at `t`.
    ///
    /// With `S = Σ b`, `φ = b / S`, `φ̇ = (ḃ − φ Ṡ) / S`, `φ̈ = (b̈ − 2 φ̇ Ṡ − φ S̈) / S`.
    /// The exponents are shifted by their maximum before `exp` (a common factor cancels in
    /// every ratio), so narrow bases far from every centre neither underflow nor divide 0/0.
    pub fn eval(&self, t: f64) -> BasisValues {
        let h = self.width;
        let m = self.len();
        let expo: Vec<f64> = self.centres.iter().map(|c| -(t - c) * (t - c) / (2.0 * h)).collect();
        let top = expo.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let (mut b, mut db, mut ddb) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        for l in 0..m {
            let d = t - self.centres[l];
            b[l] = (expo[l] - top).exp();
            db[l] = -d / h * b[l];
            ddb[l] = (d * d / (h * h) - 1.0 / h) * b[l];
        }
        let s: f64 = b.iter().sum();
        let ds: f64 = db.iter().sum();
        let dds: f64 = ddb.iter().sum();
        let phi: Vec<f64> = b.iter().map(|x| x / s).collect();
        let dphi: Vec<f64> = (0..m).map(|l| (db[l] - phi[l] * ds) / s).collect();
        let ddphi: Vec<f64> = (0..m).map(|l| (ddb[l] - 2.0 * dphi[l] * ds - phi[l] * dds) / s).collect();
        BasisValues { phi, dphi, ddphi }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_central_differences() {
        for (m, h) in [(50, 0.2), (10, 0.05), (100, 0.1)] {
            let basis = Basis::uniform(m, h, 3.0);
            for &t in &[0.0, 0.37, 1.5, 2.99] {
                let e = 1e-5;
                let (p, c, n) = (basis.eval(t + e), basis.eval(t), basis.eval(t - e));
                for l in 0..m {
                    let fd1 = (p.phi[l] - n.phi[l]) / (2.0 * e);
                    let fd2 = (p.dphi[l] - n.dphi[l]) / (2.0 * e);
                    let scale1 = c.dphi.iter().map(|x| x.abs()).fold(1e-3, f64::max);
                    let scale2 = c.ddphi.iter().map(|x| x.abs()).fold(1e-3, f64::max);
                    assert!((fd1 - c.dphi[l]).abs() < 1e-6 * scale1, "M={m} t={t} l={l}: φ̇ {} vs {fd1}", c.dphi[l]);
                    assert!((fd2 - c.ddphi[l]).abs() < 1e-6 * scale2, "M={m} t={t} l={l}: φ̈ {} vs {fd2}", c.ddphi[l]);
                }
            }
        }
    }

    #[test]
    fn features_sum_to_one_and_derivatives_to_zero() {
        let basis = Basis::uniform(20, 0.2, 3.0);
        let v = basis.eval(1.234);
        assert!((v.phi.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!(v.dphi.iter().sum::<f64>().abs() < 1e-12);
        assert!(v.ddphi.iter().sum::<f64>().abs() < 1e-10);
    }

    #[test]
    fn narrow_basis_far_from_centres_stays_finite() {
        let basis = Basis::uniform(3, 1e-4, 1.0);
        let v = basis.eval(0.25);
        assert!(v.phi.iter().chain(&v.dphi).chain(&v.ddphi).all(|x| x.is_finite()));
    }
}
