//! The analytic model: `B`, `B⁺`, `h` straight from the simulated system (docs/math.md §6).
//!
//! Every system is affine in `u` with `q̈ = M⁻¹ u + q̈(u = 0)` ([`Dynamics::mass_terms`]):
//! `B = [0; M⁻¹]` (interleaved rows), `B⁺ = M` in the q̈ columns, `h = [q̇; q̈(u = 0)]`. For
//! the linear system `M⁻¹ = Bu`; for the chains and the URDF robots `M(q)`. Exact for all of
//! them.

use super::{DynamicsModel, LocalModel};
use crate::scalar::{LANES, Lanes4, Real};
use crate::system::{Dynamics, MAX_STATE, MassTerms, System};

/// The ground-truth model of a [`System`].
#[derive(Clone, Debug)]
pub struct AnalyticModel {
    system: System,
}

impl AnalyticModel {
    pub fn new(system: System) -> Self {
        Self { system }
    }

    pub fn system(&self) -> &System {
        &self.system
    }

    /// [`DynamicsModel::local_model`] at [`LANES`] states at once (`ys[l]`, first `2D`
    /// entries), into `out[l]`: the lane engine's query. The mass matrix, its Cholesky
    /// factor and solves run in [`Lanes4`], each lane by exactly the operations of one scalar
    /// query, so `out` holds the same numbers as `LANES` scalar calls (tested).
    pub fn local_models_lanes(&self, ys: &[[f64; MAX_STATE]; LANES], out: &mut [LocalModel<f64>; LANES]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            return unsafe { lanes_avx2(&self.system, ys, out) };
        }
        lanes(&self.system, ys, out);
    }
}

/// [`AnalyticModel::local_models_lanes`] compiled for 256-bit registers (one instruction per
/// operation on the four lanes), like the lanes' RK4.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_avx2(system: &System, ys: &[[f64; MAX_STATE]; LANES], out: &mut [LocalModel<f64>; LANES]) {
    lanes(system, ys, out);
}

#[inline(always)]
fn lanes(system: &System, ys: &[[f64; MAX_STATE]; LANES], out: &mut [LocalModel<f64>; LANES]) {
    let n = 2 * system.dof();
    let mut y = [Lanes4([0.0; LANES]); MAX_STATE];
    for (i, yi) in y[..n].iter_mut().enumerate() {
        *yi = Lanes4(std::array::from_fn(|l| ys[l][i]));
    }
    let terms = system.mass_terms(&y[..n]);
    for (l, o) in out.iter_mut().enumerate() {
        write_local(&terms, &ys[l][..n], n, |v: Lanes4| v.0[l], o);
    }
}

/// `B = [0; M⁻¹]` (interleaved rows), `B⁺ = M` in the `q̈` columns and `h = [q̇; q̈(u = 0)]`
/// of the mass terms at `y` (`n = 2D` entries), lane `pick` of them, into `out`.
#[inline(always)]
fn write_local<T: Real, S: Copy>(
    terms: &MassTerms<S>,
    y: &[T],
    n: usize,
    pick: impl Fn(S) -> T,
    out: &mut LocalModel<T>,
) {
    let d = n / 2;
    out.n = n;
    out.d = d;
    out.b[..n * d].fill(T::zero());
    out.b_pinv[..n * d].fill(T::zero());
    for j in 0..d {
        for i in 0..d {
            out.b[(2 * i + 1) * d + j] = pick(terms.mass_inv[i][j]);
            out.b_pinv[j * n + 2 * i + 1] = pick(terms.mass[j][i]);
        }
    }
    for i in 0..d {
        out.h[2 * i] = y[2 * i + 1];
        out.h[2 * i + 1] = pick(terms.drift[i]);
    }
}

impl<T: Real> DynamicsModel<T> for AnalyticModel {
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let n = 2 * self.system.dof();
        write_local(&self.system.mass_terms(y), y, n, |v| v, out);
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

    /// The lane query against four scalar ones, entry by entry and bit for bit: chains of
    /// 1 to 8 links (the array sizes 1, 2, 4 and 8 of `Chain::linearisation`) and the
    /// linear system, over states with large angles and velocities. Negative control: each
    /// lane differs from the scalar answer at another lane's state, so a lane mix-up fails.
    #[test]
    fn lane_queries_equal_scalar_ones() {
        let mut rng = crate::rng::TestRng::new(3);
        let chain = |links: usize| {
            let l = |i: usize| Link { mass: 0.5 + 0.3 * i as f64, length: 1.0 - 0.05 * i as f64, damping: 0.1 };
            System::Chain(Chain::new((0..links).map(l).collect(), 9.81))
        };
        let systems: Vec<System> =
            [1, 2, 3, 4, 5, 8].map(chain).into_iter().chain([System::Linear(LinearSystem::preset())]).collect();
        let bits = |lm: &LocalModel<f64>| -> Vec<u64> {
            let (n, nd) = (lm.n, lm.n * lm.d);
            lm.b[..nd].iter().chain(&lm.b_pinv[..nd]).chain(&lm.h[..n]).map(|v| v.to_bits()).collect()
        };
        for system in systems {
            let model = AnalyticModel::new(system.clone());
            let (d, n) = (system.dof(), 2 * system.dof());
            for _ in 0..50 {
                let ys: [[f64; MAX_STATE]; LANES] = std::array::from_fn(|_| {
                    std::array::from_fn(|i| if i < n { 6.0 * rng.range(-1.0, 1.0) } else { 0.0 })
                });
                let mut lanes: [LocalModel<f64>; LANES] = std::array::from_fn(|_| LocalModel::new(d));
                model.local_models_lanes(&ys, &mut lanes);
                for (l, y) in ys.iter().enumerate() {
                    let mut scalar = LocalModel::new(d);
                    model.local_model(&y[..n], &mut scalar);
                    assert_eq!(bits(&lanes[l]), bits(&scalar), "{d} joints, lane {l}, y = {:?}", &y[..n]);
                    let mut other = LocalModel::new(d);
                    model.local_model(&ys[(l + 1) % LANES][..n], &mut other);
                    assert_ne!(bits(&lanes[l]), bits(&other), "the control: another lane's state");
                }
            }
        }
    }
}
