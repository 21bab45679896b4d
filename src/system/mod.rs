//! Dynamical systems the ProMP is executed on (docs/math.md §1).
//!
//! State `y = [q1, q̇1, …, qD, q̇D]` (interleaved per joint), control `u ∈ R^D`,
//! continuous dynamics `ẏ = f(y, u)`.

pub mod chain;
pub mod integrate;
pub mod linear;
pub mod rigid_body;
pub mod urdf;

pub use chain::{Chain, Cholesky, Link, MAX_LINKS};
pub use integrate::{SimulateError, rk4, simulate};
pub use linear::LinearSystem;
pub use rigid_body::{Body, RigidBody};

use crate::scalar::Arith;
use nalgebra::{DMatrix, DVector};

/// Largest state dimension of the fixed-size hot path.
pub const MAX_STATE: usize = 2 * MAX_LINKS;

/// The CSV columns of a state `[q1, q̇1, …]` of `dof` joints, `,q1,dq1,…,qD,dqD` (each with
/// its leading comma, to follow the columns before it): the header of every state CSV.
pub fn state_columns(dof: usize) -> String {
    (1..=dof).map(|i| format!(",q{i},dq{i}")).collect()
}

/// What a simulated system is to the rest of the engine: its joints, its dynamics in any
/// [`Arith`], the mass-matrix form the analytic model reads, the demonstrations' tracking
/// gains and its cost. Adding a system is one file implementing this and one variant of
/// [`System`] (docs/architecture.md, "adding a system").
pub trait Dynamics {
    /// Degrees of freedom `D` (joints, 1..=[`MAX_LINKS`]).
    fn dof(&self) -> usize;

    /// `ẏ = f(y, u)`; slices of length `2D`, `D`, `2D`.
    fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]);

    /// `M⁻¹`, `M` and the unforced `q̈` at `y`: `f` is affine in `u` with `∂q̈/∂u = M⁻¹`.
    fn mass_terms<T: Arith>(&self, y: &[T]) -> MassTerms<T>;

    /// The joint positions (rad) the preset movement starts from and the tracking gains are
    /// computed at.
    fn home(&self) -> Vec<f64> {
        vec![0.0; self.dof()]
    }

    /// The preset movement's via-points, P rows of D positions (rad), without noise: a stroke
    /// out and back, joint i at `a_i · [0, 0.6, 1, 0.5, 0.2]` with `a_i = (−1)^i / (1 + 0.5 i)`
    /// rad, so joints move in opposite senses with decreasing amplitude (the pendulums').
    fn via_points(&self) -> Vec<Vec<f64>> {
        STROKE
            .iter()
            .map(|s| {
                (0..self.dof()).map(|i| s * if i % 2 == 0 { 1.0 } else { -1.0 } / (1.0 + 0.5 * i as f64)).collect()
            })
            .collect()
    }

    /// PD tracking gains of the demonstrations, `(K_p, K_d)` per joint (N·m/rad, N·m·s/rad).
    ///
    /// A PD loop whose signal is held over `dt` is unstable once `eig(M⁻¹ K_d)·dt` nears 2,
    /// and `M(q)⁻¹` of a chain has large eigenvalues at the tip (one gain for all joints made
    /// the quad-pendulum's demonstrations chatter). So each joint's gains scale with its
    /// effective inertia, `m_i = 1 / (M⁻¹)_ii`: `K_p,i = ω² m_i`, `K_d,i = 2ω m_i`
    /// (critical damping per joint). Then `eig(M⁻¹ K_d) ≤ 2ωD`, and `ω = min(20, 0.5 / (D·dt))`
    /// keeps the sampled loop at `eig·dt ≤ 1` wherever `m_i` is the effective inertia
    /// ([`Dynamics::tracking_inertia`] says at which poses of the movement through `via`).
    fn tracking_gains(&self, dt: f64, via: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
        let omega = (0.5 / (self.dof() as f64 * dt)).min(20.0);
        let eff = self.tracking_inertia(via);
        (eff.iter().map(|m| omega * omega * m).collect(), eff.iter().map(|m| 2.0 * omega * m).collect())
    }

    /// Whether the demonstrations' tracking adds the inverse-dynamics feedforward
    /// `M(q) q̈_ref + b(q, q̇)` to its PD (`demo::DemoSpec::feedforward`). The pendulums track
    /// with the PD alone (the thesis); a robot arm's controller compensates its dynamics: with
    /// the PD alone the Panda's demonstrations leave their path within a second (sd of q up to
    /// 4.9 rad, torques up to 4 000 N·m) and there is no movement left to learn.
    fn tracking_feedforward(&self) -> bool {
        false
    }

    /// The effective inertia of each joint at home, `m_i = 1 / (M⁻¹)_ii` (kg·m²): the torque
    /// per rad/s² of joint i alone.
    fn effective_inertia(&self) -> Vec<f64> {
        effective_inertia_at(self, &self.home())
    }

    /// The inertia the tracking gains scale with, kg·m² per joint: the effective inertia at
    /// home (the pendulums, whose inertia varies little along their stroke). A robot arm's
    /// varies much more: the Panda's joint 3 drops from 0.53 to 0.018 kg·m² where its axis
    /// lines up with joint 1's, and gains sized at home made its demonstrations, and the PD
    /// behind its rollouts, unstable there (`eig·dt` up to 4.7); the arms take the minimum
    /// along the movement through the via-points `via` (rad, one pose per via-point).
    fn tracking_inertia(&self, via: &[Vec<f64>]) -> Vec<f64> {
        let _ = via;
        self.effective_inertia()
    }

    /// Core-µs of one 10-substep RK4 control step on the lane engine, per rollout (the cost
    /// model of `crate::estimate`; measured on the 2-core development machine,
    /// docs/performance.md).
    fn step_core_us(&self) -> f64;

    /// The system's WGSL: `system_derivative` and `system_mass_terms` over `setup.sys`
    /// (shaders/dynamics.wgsl states the signature).
    fn gpu_shader(&self) -> GpuShader;

    /// The constants `gpu_shader` reads from `setup.sys`, in its layout (`out` has
    /// [`GPU_PARAMS`] zeros; rounded to f32 by the upload).
    fn gpu_params(&self, out: &mut [f64; GPU_PARAMS]);
}

/// Floats of the system constants in the GPU's setup (`setup.sys`): the linear system's four
/// 8 × 8 matrices and `c`, the most any system needs.
pub const GPU_PARAMS: usize = 4 * MAX_LINKS * MAX_LINKS + 3 * MAX_LINKS;

/// A system's WGSL source (one file under `shaders/`), named for the pipeline cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct GpuShader {
    pub name: &'static str,
    pub source: &'static str,
}

/// The shape of the preset movements in time, at five via-points uniform over the duration.
pub const STROKE: [f64; 5] = [0.0, 0.6, 1.0, 0.5, 0.2];

/// `1 / (M⁻¹)_ii` at joint positions `q` (rad), kg·m² per joint.
pub(crate) fn effective_inertia_at<S: Dynamics + ?Sized>(system: &S, q: &[f64]) -> Vec<f64> {
    let d = system.dof();
    let mut y = vec![0.0; 2 * d];
    for (i, &qi) in q.iter().enumerate() {
        y[2 * i] = qi;
    }
    let terms = system.mass_terms(&y);
    let m = DMatrix::from_fn(d, d, |i, j| terms.mass[i][j]);
    // Invariant: the mass matrix is SPD, so it is invertible. nalgebra's inverse (not the
    // Cholesky solves of `mass_inv`): the gains the recorded presets were made with.
    let minv = m.try_inverse().unwrap_or_else(|| DMatrix::identity(d, d));
    (0..d).map(|i| 1.0 / minv[(i, i)]).collect()
}

/// `M⁻¹`, `M` (row-major `[i][j]`, leading `D × D`) and the unforced acceleration
/// `q̈(u = 0) = −M⁻¹ b` (leading `D`) at one state: [`Dynamics::mass_terms`].
pub struct MassTerms<T> {
    pub mass_inv: [[T; MAX_LINKS]; MAX_LINKS],
    pub mass: [[T; MAX_LINKS]; MAX_LINKS],
    pub drift: [T; MAX_LINKS],
}

impl<T: Arith> MassTerms<T> {
    /// From `M` and `b` in arrays of `N ≥ n`: one Cholesky factor, `n + 1` solves.
    #[inline(always)]
    pub fn from_terms<const N: usize>(mass: &[[T; N]; N], bias: &[T; N], n: usize) -> Self {
        let chol = Cholesky::<T, N>::new(mass, n);
        let mut out = MassTerms {
            mass: [[T::zero(); MAX_LINKS]; MAX_LINKS],
            mass_inv: [[T::zero(); MAX_LINKS]; MAX_LINKS],
            drift: [T::zero(); MAX_LINKS],
        };
        for j in 0..n {
            let mut col = [T::zero(); N];
            col[j] = T::one();
            chol.solve_in_place(&mut col);
            for i in 0..n {
                out.mass_inv[i][j] = col[i];
                out.mass[i][j] = mass[i][j];
            }
        }
        let mut acc = [T::zero(); N];
        for (a, &b) in acc[..n].iter_mut().zip(&bias[..n]) {
            *a = -b;
        }
        chol.solve_in_place(&mut acc);
        out.drift[..n].copy_from_slice(&acc[..n]);
        out
    }
}

/// A simulated system. An enum rather than a trait object so that the per-sample path is
/// generic over the scalar and statically dispatched; this file holds its only `match`.
#[derive(Clone, Debug, PartialEq)]
// One `System` per run, read on every derivative call: boxing the chain would only add an
// indirection to the hot path.
#[allow(clippy::large_enum_variant)]
pub enum System {
    Linear(LinearSystem),
    Chain(Chain),
    RigidBody(RigidBody),
}

/// `$body` with `$s` bound to the variant's system (the one dispatch of [`System`]).
macro_rules! each_system {
    ($self:expr, $s:ident => $body:expr) => {
        match $self {
            System::Linear($s) => $body,
            System::Chain($s) => $body,
            System::RigidBody($s) => $body,
        }
    };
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

impl Dynamics for System {
    fn dof(&self) -> usize {
        each_system!(self, s => s.dof())
    }

    #[inline(always)]
    fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        each_system!(self, s => s.derivative(y, u, ydot))
    }

    #[inline(always)]
    fn mass_terms<T: Arith>(&self, y: &[T]) -> MassTerms<T> {
        each_system!(self, s => s.mass_terms(y))
    }

    fn home(&self) -> Vec<f64> {
        each_system!(self, s => s.home())
    }

    fn via_points(&self) -> Vec<Vec<f64>> {
        each_system!(self, s => s.via_points())
    }

    fn tracking_gains(&self, dt: f64, via: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
        each_system!(self, s => s.tracking_gains(dt, via))
    }

    fn effective_inertia(&self) -> Vec<f64> {
        each_system!(self, s => s.effective_inertia())
    }

    fn tracking_feedforward(&self) -> bool {
        each_system!(self, s => s.tracking_feedforward())
    }

    fn tracking_inertia(&self, via: &[Vec<f64>]) -> Vec<f64> {
        each_system!(self, s => s.tracking_inertia(via))
    }

    fn step_core_us(&self) -> f64 {
        each_system!(self, s => s.step_core_us())
    }

    fn gpu_shader(&self) -> GpuShader {
        each_system!(self, s => s.gpu_shader())
    }

    fn gpu_params(&self, out: &mut [f64; GPU_PARAMS]) {
        each_system!(self, s => s.gpu_params(out))
    }
}

impl System {
    /// Degrees of freedom `D` (joints).
    pub fn dof(&self) -> usize {
        Dynamics::dof(self)
    }

    /// `ẏ = f(y, u)`; slices of length `2D`, `D`, `2D`.
    #[inline(always)]
    pub fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        Dynamics::derivative(self, y, u, ydot)
    }

    /// The system's gravity (m/s²; 0 for the linear system): the GPU's setup reads it.
    pub fn gravity(&self) -> f64 {
        match self {
            System::Linear(_) => 0.0,
            System::Chain(s) => s.gravity(),
            System::RigidBody(s) => s.gravity(),
        }
    }

    /// State dimension `2D`.
    pub fn state_dim(&self) -> usize {
        2 * self.dof()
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
