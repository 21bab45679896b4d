//! Planar serial chain of uniform thin rods (docs/math.md §1).
//!
//! Relative joint angles `q`, `q = 0` hangs straight down, every joint actuated, viscous
//! damping per joint. The equations of motion `M(q) q̈ + b(q, q̇) = u` are assembled in
//! absolute angles `θ = L q` (`L` lower-triangular ones), where the mass matrix has the
//! closed form `Mθ_ij = S_ij cos(θ_i − θ_j)`, and mapped back with `M = Lᵀ Mθ L`,
//! `b = Lᵀ bθ + d ∘ q̇` in O(n²) by suffix sums. No dynamic allocation: at most
//! [`MAX_LINKS`] links, stack arrays.

use super::{Dynamics, MassTerms};
use crate::scalar::Arith;

/// Largest chain supported by the fixed-size hot path (and by the GPU shaders).
pub const MAX_LINKS: usize = 8;

/// Physical parameters of one link: a uniform thin rod.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Link {
    /// Mass in kg (> 0).
    pub mass: f64,
    /// Length in m (> 0); centre of mass at `length / 2`, inertia `m l² / 12` about it.
    pub length: f64,
    /// Viscous joint damping in N·m·s/rad (≥ 0).
    pub damping: f64,
}

/// A planar chain of 1 to [`MAX_LINKS`] links under gravity.
#[derive(Clone, Debug, PartialEq)]
pub struct Chain {
    links: Vec<Link>,
    gravity: f64,
    /// `S_ij = Σ_k m_k r_ki r_kj` (+ rod inertia on the diagonal): the constant part of `Mθ`.
    s: [[f64; MAX_LINKS]; MAX_LINKS],
    /// `a_i = l_i (m_i / 2 + Σ_{k>i} m_k)`: gravity torque `g a_i sin θ_i` in absolute angles.
    a: [f64; MAX_LINKS],
}

/// `M(q)` (row-major, n × n) and `b(q, q̇)` at one state, in the scalar `T`, in arrays of
/// `N ≥ n` (the derivative picks the smallest of 1, 2, 4, 8 that holds the chain, so that a
/// lane pack of a double pendulum does not clear and copy 8 × 8 entries per call).
pub struct ChainTerms<T, const N: usize = MAX_LINKS> {
    pub mass: [[T; N]; N],
    pub bias: [T; N],
}

impl Chain {
    /// Panics only through the caller's invariant: `config::validate` checks
    /// `1 <= links.len() <= MAX_LINKS`, positive masses and lengths, before any `Chain` exists.
    pub fn new(links: Vec<Link>, gravity: f64) -> Self {
        let n = links.len();
        assert!((1..=MAX_LINKS).contains(&n), "chain needs 1..={MAX_LINKS} links");
        let mut s = [[0.0; MAX_LINKS]; MAX_LINKS];
        let mut a = [0.0; MAX_LINKS];
        let tail = |i: usize| links[i + 1..].iter().map(|l| l.mass).sum::<f64>();
        for i in 0..n {
            let (mi, li) = (links[i].mass, links[i].length);
            s[i][i] = mi * li * li / 3.0 + li * li * tail(i);
            a[i] = li * (mi / 2.0 + tail(i));
            for j in i + 1..n {
                let (mj, lj) = (links[j].mass, links[j].length);
                s[i][j] = li * lj * (mj / 2.0 + tail(j));
                s[j][i] = s[i][j];
            }
        }
        Self { links, gravity, s, a }
    }

    /// `n` equal undamped uniform rods of `mass` (kg) and `length` (m).
    fn rods(n: usize, mass: f64, length: f64, gravity: f64) -> Self {
        Self::new(vec![Link { mass, length, damping: 0.0 }; n], gravity)
    }

    /// The `pendulum` preset: one rod of 0.2 kg, 0.5 m.
    pub fn pendulum(gravity: f64) -> Self {
        Self::rods(1, 0.2, 0.5, gravity)
    }

    /// The `double-pendulum` preset: two rods of 1 kg, 1 m.
    pub fn double_pendulum(gravity: f64) -> Self {
        Self::rods(2, 1.0, 1.0, gravity)
    }

    /// The `quad-pendulum` preset: four rods of 1 kg, 1 m.
    pub fn quad_pendulum(gravity: f64) -> Self {
        Self::rods(4, 1.0, 1.0, gravity)
    }

    pub fn links(&self) -> &[Link] {
        &self.links
    }

    pub fn dof(&self) -> usize {
        self.links.len()
    }

    pub fn gravity(&self) -> f64 {
        self.gravity
    }

    /// `S_ij`, the constant part of the absolute-angle mass matrix (uploaded to the shaders).
    pub fn inertia_coupling(&self) -> &[[f64; MAX_LINKS]; MAX_LINKS] {
        &self.s
    }

    /// `a_i`, the gravity lever of joint i in absolute angles (uploaded to the shaders).
    pub fn gravity_lever(&self) -> &[f64; MAX_LINKS] {
        &self.a
    }

    /// Mass matrix and bias forces at the interleaved state `y = [q1, q̇1, …]`.
    // Indexed loops: mirrors `chain_terms` in shaders/chain.wgsl operation by operation.
    #[inline(always)]
    pub fn terms<T: Arith>(&self, y: &[T]) -> ChainTerms<T> {
        self.terms_in::<T, MAX_LINKS>(y)
    }

    /// [`Self::terms`] in arrays of `N ≥ n`.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn terms_in<T: Arith, const N: usize>(&self, y: &[T]) -> ChainTerms<T, N> {
        let n = self.dof();
        debug_assert!(n <= N);
        let mut theta = [T::zero(); N];
        let mut omega = [T::zero(); N];
        let (mut th, mut om) = (T::zero(), T::zero());
        for i in 0..n {
            th += y[2 * i];
            om += y[2 * i + 1];
            theta[i] = th;
            omega[i] = om;
        }
        let (mut sin, mut cos) = ([T::zero(); N], [T::zero(); N]);
        for i in 0..n {
            (sin[i], cos[i]) = theta[i].sin_cos();
        }
        // Mθ and bθ in absolute angles; cos(θi−θj), sin(θi−θj) by angle-difference formulas.
        // Mθ is symmetric and sin(θi−θj) antisymmetric: one pass over j ≥ i fills both halves.
        let mut m_abs = [[T::zero(); N]; N];
        let mut coriolis = [T::zero(); N];
        let mut omega_sq = [T::zero(); N];
        for i in 0..n {
            omega_sq[i] = omega[i] * omega[i];
        }
        for i in 0..n {
            m_abs[i][i] = T::of(self.s[i][i]);
            for j in i + 1..n {
                let sij = T::of(self.s[i][j]);
                let c_ij = cos[i] * cos[j] + sin[i] * sin[j];
                let s_ij = sin[i] * cos[j] - cos[i] * sin[j];
                m_abs[i][j] = sij * c_ij;
                m_abs[j][i] = m_abs[i][j];
                let t = sij * s_ij;
                coriolis[i] += t * omega_sq[j];
                coriolis[j] -= t * omega_sq[i];
            }
        }
        let g = T::of(self.gravity);
        let mut b_abs = [T::zero(); N];
        for i in 0..n {
            b_abs[i] = coriolis[i] + g * T::of(self.a[i]) * sin[i];
        }
        // M = Lᵀ Mθ L: suffix sums over columns, then over rows.
        for row in m_abs.iter_mut().take(n) {
            for j in (0..n - 1).rev() {
                row[j] += row[j + 1];
            }
        }
        for i in (0..n - 1).rev() {
            for j in 0..n {
                m_abs[i][j] += m_abs[i + 1][j];
            }
        }
        for i in (0..n - 1).rev() {
            b_abs[i] += b_abs[i + 1];
        }
        for (i, link) in self.links.iter().enumerate() {
            b_abs[i] += T::of(link.damping) * y[2 * i + 1];
        }
        ChainTerms { mass: m_abs, bias: b_abs }
    }

    /// The chain's input linearisation at `y`: `ẏ = f(y, u)` is affine in `u`, with
    /// `∂q̈/∂u = M⁻¹` and `q̈(u = 0) = −M⁻¹ b` (the analytic model's `B` and `h`), and `M`
    /// itself (its `B⁺`). In the smallest arrays of 1, 2, 4, 8 that hold the chain, like
    /// [`Self::derivative`]: the same operations for every size.
    #[inline(always)]
    pub fn linearisation<T: Arith>(&self, y: &[T]) -> MassTerms<T> {
        match self.dof() {
            1 => self.linearisation_in::<T, 1>(y),
            2 => self.linearisation_in::<T, 2>(y),
            3 | 4 => self.linearisation_in::<T, 4>(y),
            _ => self.linearisation_in::<T, MAX_LINKS>(y),
        }
    }

    #[inline(always)]
    fn linearisation_in<T: Arith, const N: usize>(&self, y: &[T]) -> MassTerms<T> {
        let terms = self.terms_in::<T, N>(y);
        MassTerms::from_terms::<N>(&terms.mass, &terms.bias, self.dof())
    }

    /// `ẏ = f(y, u)` with `q̈ = M⁻¹ (u − b)`.
    #[inline(always)]
    pub fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        match self.dof() {
            1 => self.derivative_in::<T, 1>(y, u, ydot),
            2 => self.derivative_in::<T, 2>(y, u, ydot),
            3 | 4 => self.derivative_in::<T, 4>(y, u, ydot),
            _ => self.derivative_in::<T, MAX_LINKS>(y, u, ydot),
        }
    }

    /// [`Self::derivative`] in arrays of `N ≥ n` (the same operations for every `N`).
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn derivative_in<T: Arith, const N: usize>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        let n = self.dof();
        let terms = self.terms_in::<T, N>(y);
        let mut rhs = [T::zero(); N];
        for i in 0..n {
            rhs[i] = u[i] - terms.bias[i];
        }
        let chol = Cholesky::<T, N>::new(&terms.mass, n);
        chol.solve_in_place(&mut rhs);
        for i in 0..n {
            ydot[2 * i] = y[2 * i + 1];
            ydot[2 * i + 1] = rhs[i];
        }
    }

    /// Total mechanical energy `½ q̇ᵀ M q̇ + V(q)` in J (f64; for conservation tests).
    pub fn energy(&self, y: &[f64]) -> f64 {
        let n = self.dof();
        let terms = self.terms(y);
        let mut kinetic = 0.0;
        for i in 0..n {
            for j in 0..n {
                kinetic += 0.5 * y[2 * i + 1] * terms.mass[i][j] * y[2 * j + 1];
            }
        }
        // V = Σ_k m_k g height_k, height of a rod's centre measured upwards from the base.
        let (mut theta, mut joint_h, mut potential) = (0.0, 0.0, 0.0);
        for (i, link) in self.links.iter().enumerate() {
            theta += y[2 * i];
            let centre = joint_h - 0.5 * link.length * theta.cos();
            potential += link.mass * self.gravity * centre;
            joint_h -= link.length * theta.cos();
        }
        kinetic + potential
    }
}

/// Core-µs of one 10-substep RK4 control step per link on the lane engine (the open-loop quad
/// pendulum: 6.2 µs per rollout-step).
const STEP_US_PER_LINK: f64 = 1.55;

impl Dynamics for Chain {
    fn dof(&self) -> usize {
        self.links.len()
    }

    #[inline(always)]
    fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        Chain::derivative(self, y, u, ydot)
    }

    #[inline(always)]
    fn mass_terms<T: Arith>(&self, y: &[T]) -> MassTerms<T> {
        self.linearisation(y)
    }

    fn step_core_us(&self) -> f64 {
        STEP_US_PER_LINK * self.links.len() as f64
    }

    fn gpu_shader(&self) -> super::GpuShader {
        super::GpuShader { name: "chain", source: include_str!("../../shaders/chain.wgsl") }
    }

    /// `S_ij` (8 × 8) at 0, `a_i` at 64, the damping at 72 (shaders/chain.wgsl).
    fn gpu_params(&self, out: &mut [f64; super::GPU_PARAMS]) {
        let n = self.dof();
        for i in 0..n {
            for j in 0..n {
                out[i * MAX_LINKS + j] = self.s[i][j];
            }
            out[64 + i] = self.a[i];
            out[72 + i] = self.links[i].damping;
        }
    }
}

/// Cholesky factor `M = L Lᵀ` of a small SPD matrix on the stack.
///
/// The chain's mass matrix is SPD for every `q` (it is a Gram matrix of link Jacobians plus
/// rod inertias), so no pivoting or jitter is needed; a non-positive pivot can only come
/// from a non-finite state and then propagates as NaN, which the engine counts as divergence.
pub struct Cholesky<T, const N: usize = MAX_LINKS> {
    l: [[T; N]; N],
    n: usize,
}

impl<T: Arith, const N: usize> Cholesky<T, N> {
    /// Factors the leading `n × n` block of `m`.
    // Indexed loops: mirrors `cholesky` in shaders/chain.wgsl operation by operation.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub fn new(m: &[[T; N]; N], n: usize) -> Self {
        let mut l = [[T::zero(); N]; N];
        for j in 0..n {
            let mut d = m[j][j];
            for k in 0..j {
                d -= l[j][k] * l[j][k];
            }
            let djj = d.sqrt();
            l[j][j] = djj;
            for i in j + 1..n {
                let mut s = m[i][j];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                l[i][j] = s / djj;
            }
        }
        Self { l, n }
    }

    /// Overwrites `x` (first `n` entries) with `M⁻¹ x`.
    #[inline(always)]
    pub fn solve_in_place(&self, x: &mut [T]) {
        let (l, n) = (&self.l, self.n);
        for i in 0..n {
            let mut s = x[i];
            for k in 0..i {
                s -= l[i][k] * x[k];
            }
            x[i] = s / l[i][i];
        }
        for i in (0..n).rev() {
            let mut s = x[i];
            for k in i + 1..n {
                s -= l[k][i] * x[k];
            }
            x[i] = s / l[i][i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::TestRng;
    use crate::system::System;
    use crate::system::integrate::rk4;

    fn quad() -> Chain {
        Chain::new(vec![Link { mass: 1.0, length: 1.0, damping: 0.0 }; 4], 9.81)
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_definite() {
        let chain = Chain::new(
            (0..6).map(|i| Link { mass: 0.5 + 0.3 * i as f64, length: 0.4 + 0.1 * i as f64, damping: 0.0 }).collect(),
            9.81,
        );
        let mut rng = TestRng::new(11);
        for _ in 0..200 {
            let y: Vec<f64> = (0..12).map(|_| 4.0 * rng.range(-1.0, 1.0)).collect();
            let t = chain.terms(&y);
            let m = nalgebra::DMatrix::from_fn(6, 6, |i, j| t.mass[i][j]);
            assert!((&m - m.transpose()).amax() < 1e-12 * m.amax());
            let eig = m.symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "eigenvalues {eig}");
        }
    }

    #[test]
    fn single_link_matches_closed_form() {
        let (m, l, g) = (0.2, 0.5, 9.81);
        let chain = Chain::new(vec![Link { mass: m, length: l, damping: 0.0 }], g);
        let mut rng = TestRng::new(5);
        for _ in 0..50 {
            let y = [3.0 * rng.range(-1.0, 1.0), 5.0 * rng.range(-1.0, 1.0)];
            let u = [2.0 * rng.range(-1.0, 1.0)];
            let mut ydot = [0.0; 2];
            chain.derivative(&y, &u, &mut ydot);
            let expected = (u[0] - m * g * (l / 2.0) * y[0].sin()) / (m * l * l / 3.0);
            assert!((ydot[1] - expected).abs() < 1e-12 * expected.abs().max(1.0));
            assert_eq!(ydot[0], y[1]);
        }
    }

    #[test]
    fn energy_is_conserved_without_torque_and_damping() {
        for chain in [quad(), Chain::new(vec![Link { mass: 1.0, length: 1.0, damping: 0.0 }; 2], 9.81)] {
            let sys = System::Chain(chain.clone());
            let n = chain.dof();
            let mut y: Vec<f64> = (0..2 * n).map(|i| if i % 2 == 0 { 0.8 - 0.3 * i as f64 } else { 0.5 }).collect();
            let u = vec![0.0; n];
            let e0 = chain.energy(&y);
            let scale = e0.abs().max(chain.links().iter().map(|l| l.mass * 9.81 * l.length).sum());
            // 10 s at 1 ms RK4 steps (dt 0.01 s with 10 substeps, the defaults).
            for _ in 0..1000 {
                rk4(&sys, &mut y, &u, 0.01, 10);
            }
            let drift = (chain.energy(&y) - e0).abs() / scale;
            assert!(drift < 1e-8, "{n} links: relative energy drift {drift:e}");
        }
    }

    #[test]
    fn damping_removes_energy() {
        let chain = Chain::new(vec![Link { mass: 1.0, length: 1.0, damping: 0.5 }; 2], 9.81);
        let sys = System::Chain(chain.clone());
        let mut y = vec![1.0, 0.0, -0.5, 0.0];
        let e0 = chain.energy(&y);
        for _ in 0..300 {
            rk4(&sys, &mut y, &[0.0, 0.0], 0.01, 10);
        }
        assert!(chain.energy(&y) < e0 - 0.1);
    }
}
