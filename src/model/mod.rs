//! Dynamics models for the ProMP controller (docs/math.md §6, thesis §3.1).
//!
//! A model answers, at a state `y`, the local linear model `ẏ ≈ B u + h` the controller needs:
//! `B` (2D × D), its pseudo-inverse `B⁺` (D × 2D) and the drift `h = A y + c` (2D). The
//! engine never needs `A` itself (thesis §3.1.5).

pub mod analytic;
pub mod global;
pub mod gp;
pub mod local;
pub mod regression;
pub mod samples;

pub use analytic::AnalyticModel;
pub use global::GlobalModel;
pub use local::WeightedModel;
pub use samples::{SampleRef, Samples};

use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};
use regression::state_is_finite;

/// `B`, `B⁺` and `h` at one state. Fixed capacity so the per-sample path never allocates;
/// only the leading `n × d` (resp. `d × n`, `n`) entries are meaningful.
#[derive(Clone, Debug)]
pub struct LocalModel<T> {
    /// State dimension `n = 2D`.
    pub n: usize,
    /// Control dimension `d = D`.
    pub d: usize,
    /// `B`, row-major `n × d`: `b[i * d + j]`.
    pub b: [T; MAX_STATE * MAX_LINKS],
    /// `B⁺`, row-major `d × n`: `b_pinv[j * n + i]`.
    pub b_pinv: [T; MAX_STATE * MAX_LINKS],
    /// `h = A y + c`, length `n`.
    pub h: [T; MAX_STATE],
    /// How uncertain the model is of each joint's acceleration here, relative to where it
    /// is typically (length `d`, dimensionless): the weighted regression's local residual sd
    /// of `q̈_i` over its median on the demonstrations; 1 for every other model. The PD gains
    /// of `control.pd_gain_mode = "uncertainty"` scale with it.
    pub uncertainty: [T; MAX_LINKS],
}

impl<T: Real> LocalModel<T> {
    pub fn new(dof: usize) -> Self {
        Self {
            n: 2 * dof,
            d: dof,
            b: [T::zero(); MAX_STATE * MAX_LINKS],
            b_pinv: [T::zero(); MAX_STATE * MAX_LINKS],
            h: [T::zero(); MAX_STATE],
            uncertainty: [T::one(); MAX_LINKS],
        }
    }

    /// `B[i][j]`.
    #[inline(always)]
    pub fn b_at(&self, i: usize, j: usize) -> T {
        self.b[i * self.d + j]
    }

    /// `B⁺[j][i]`.
    #[inline(always)]
    pub fn b_pinv_at(&self, j: usize, i: usize) -> T {
        self.b_pinv[j * self.n + i]
    }

    /// Copies the leading entries of `other` (its `n × d` of `B` and `B⁺`, its `n` of `h`),
    /// the ones a local model of its shape means.
    #[inline]
    pub fn copy_leading_from(&mut self, other: &LocalModel<T>) {
        let (n, nd) = (other.n, other.n * other.d);
        self.n = other.n;
        self.d = other.d;
        self.b[..nd].copy_from_slice(&other.b[..nd]);
        self.b_pinv[..nd].copy_from_slice(&other.b_pinv[..nd]);
        self.h[..n].copy_from_slice(&other.h[..n]);
        self.uncertainty[..other.d].copy_from_slice(&other.uncertainty[..other.d]);
    }

    /// Converts every entry to another scalar (used where a model is evaluated in f64
    /// and consumed in f32).
    pub fn convert_from<S: Real>(&mut self, other: &LocalModel<S>) {
        self.n = other.n;
        self.d = other.d;
        for (dst, src) in self.b.iter_mut().zip(&other.b) {
            *dst = T::of(src.to_f64());
        }
        for (dst, src) in self.b_pinv.iter_mut().zip(&other.b_pinv) {
            *dst = T::of(src.to_f64());
        }
        for (dst, src) in self.h.iter_mut().zip(&other.h) {
            *dst = T::of(src.to_f64());
        }
        for (dst, src) in self.uncertainty.iter_mut().zip(&other.uncertainty) {
            *dst = T::of(src.to_f64());
        }
    }
}

/// Errors of model learning.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error(
        "weighted regression needs K + 1 = {needed} samples but only {have} are available (lower model.neighbours or add demonstrations)"
    )]
    TooFewSamples { needed: usize, have: usize },
    #[error("sample {index} is not finite")]
    NonFiniteSample { index: usize },
    #[error("the samples have D = {got} degrees of freedom, the model {expected}")]
    DimensionMismatch { got: usize, expected: usize },
    #[error("D = {dof} degrees of freedom is outside the supported 1..={max}")]
    UnsupportedDof { dof: usize, max: usize },
    #[error("the regression's normal equations are not positive definite (prior precision must be > 0)")]
    NotPositiveDefinite,
    #[error(transparent)]
    Gp(#[from] gp::GpError),
}

/// What a model's `ẏ ≈ B u + h` stands for, which decides where the discrete law queries it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prediction {
    /// The instantaneous derivative at the queried state (the analytic model): the discrete
    /// law queries it at the mid-step point `(y + y*)/2`.
    Instantaneous,
    /// The average derivative over the control step that starts at the queried state
    /// (models learned from forward differences `(y_{k+1} − y_k)/dt`): queried at `y_k`;
    /// querying it at the mid-step point would add a persistent mean bias.
    StepAverage,
}

/// A dynamics model queried by the engine, per sample, in the engine's scalar `T`.
pub trait DynamicsModel<T: Real>: Sync {
    /// Fills `out` with `B`, `B⁺`, `h` at the state `y` (length 2D).
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>);

    /// What the local model predicts (see [`Prediction`]).
    fn prediction(&self) -> Prediction;

    /// Advances `y` by one control step of `dt` under the held signal `u`, as the model
    /// predicts it; `local` is the model's local linearisation for this step (queried where
    /// [`crate::control::Controller::aim`] says). This is `Φ̂` of the shadow rollout of the
    /// PD backup. The default, for models learned from forward differences, steps the
    /// velocities by the predicted `q̈` and the positions by the trapezoid rule
    /// ([`advance_by_local_model`]).
    fn advance(&self, y: &mut [T], u: &[T], local: &LocalModel<T>, dt: f64, substeps: usize) {
        let _ = substeps;
        advance_by_local_model(y, u, local, dt);
    }

    /// What the controller's signal is (see [`Signal`]); forward models keep the default.
    fn signal(&self) -> Signal {
        Signal::Torque
    }

    /// For a model whose [`Self::signal`] is [`Signal::Acceleration`] (the GP of thesis A.6):
    /// writes the torque `u = g(y, qdd)` that realises the desired acceleration `qdd` (D) at
    /// `y`. The controller calls it only for such a model; forward models keep the default,
    /// which leaves `u` untouched.
    fn inverse_dynamics(&self, y: &[T], qdd: &[T], u: &mut [T]) {
        let _ = (y, qdd, u);
    }
}

/// What the controller's signal `u` is, as the model maps it to the system's torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// A forward model predicts the accelerations from the torque, `ẏ = B u + h`: the signal
    /// is the torque itself.
    Torque,
    /// An inverse model (the GP of thesis A.6) outputs the torque for a desired acceleration:
    /// its local model is kinematic, the signal a desired acceleration, and
    /// [`DynamicsModel::inverse_dynamics`] gives the torque.
    Acceleration,
}

/// A model's local model in closed form, for an engine that evaluates it without querying
/// the model state by state (the GPU engine's shaders).
#[derive(Clone, Copy, Debug)]
pub enum ClosedForm<'a> {
    /// The simulated system's own dynamics (the analytic model).
    System,
    /// Constant `B` and `B⁺`, `h = A y + c`: the global linear model's parameters.
    Linear(&'a GlobalModel),
}

/// One step `dt` of `ẏ = B u + h` (`local`): `q̇_{k+1} = q̇_k + dt·q̈`,
/// `q_{k+1} = q_k + dt·(q̇_k + q̇_{k+1})/2`.
///
/// Positions by the trapezoid rule, not by the model's own position rows: a learned model's
/// `q̇` rows are held to the current velocity by the §3.1.2 prior, which lags by `dt·q̈/2`
/// per step, a lag the real system does not have.
pub fn advance_by_local_model<T: Real>(y: &mut [T], u: &[T], local: &LocalModel<T>, dt: f64) {
    let (d, dt, half) = (local.d, T::of(dt), T::of(0.5));
    for i in 0..d {
        let row = 2 * i + 1;
        let mut qdd = local.h[row];
        for (j, &uj) in u.iter().enumerate().take(d) {
            qdd += local.b_at(row, j) * uj;
        }
        let (qd, qd_next) = (y[row], y[row] + dt * qdd);
        y[2 * i] += dt * half * (qd + qd_next);
        y[row] = qd_next;
    }
}

/// Every model the evaluation can use; an enum so the engine dispatches statically and the
/// learners can absorb samples between online batches.
#[allow(clippy::large_enum_variant)] // one per run: its size does not matter
pub enum Model {
    Analytic(AnalyticModel),
    Global(GlobalModel),
    Weighted(WeightedModel),
    /// GP inverse dynamics (thesis §4.4; on the GPU engine its controller runs on the host).
    Gp(gp::GpInverseDynamics),
    /// A forward model whose `B` is multiplied by the factor (`B⁺` divided by it):
    /// `model.b_scale`, the verdict's negative control of a wrong input matrix.
    ScaledB(Box<Model>, f64),
}

impl Model {
    /// Adds observed transitions (online learning). The analytic model ignores them.
    pub fn absorb(&mut self, samples: &Samples) -> Result<(), ModelError> {
        self.absorb_watched(samples, &gp::Unwatched)
    }

    /// [`Self::absorb`], the GP's hyperparameter re-search (every `reoptimise_every`-th
    /// update) reported to `watch`, which may stop it.
    pub fn absorb_watched(&mut self, samples: &Samples, watch: &dyn gp::SearchWatch) -> Result<(), ModelError> {
        match self {
            Model::Analytic(_) => Ok(()),
            Model::Global(m) => m.absorb(samples),
            Model::Weighted(m) => m.absorb(samples),
            Model::Gp(m) => m.extend_watched(samples, watch),
            Model::ScaledB(m, _) => m.absorb_watched(samples, watch),
        }
    }

    /// Whether the model is learned from data (and so is compared with the analytic baseline).
    pub fn is_learned(&self) -> bool {
        match self {
            Model::ScaledB(m, _) => m.is_learned(),
            m => !matches!(m, Model::Analytic(_)),
        }
    }

    /// What the controller's signal is: the torque, except for the GP inverse dynamics.
    pub fn signal(&self) -> Signal {
        match self {
            Model::Analytic(_) | Model::Global(_) | Model::Weighted(_) => Signal::Torque,
            Model::Gp(_) => Signal::Acceleration,
            Model::ScaledB(m, _) => m.signal(),
        }
    }

    /// Whether the model is a forward one ([`Signal::Torque`]): its `ẏ ≈ B u + h` predicts
    /// the transitions, so its prediction errors are defined (not for the GP, whose local
    /// model is the kinematic one of A.6).
    pub fn is_forward(&self) -> bool {
        self.signal() == Signal::Torque
    }

    /// The model's local model in closed form, where it has one (`None`: only by querying).
    /// A scaled `B` has none: the scaling is applied to the queried local model.
    pub fn closed_form(&self) -> Option<ClosedForm<'_>> {
        match self {
            Model::Analytic(_) => Some(ClosedForm::System),
            Model::Global(m) => Some(ClosedForm::Linear(m)),
            Model::Weighted(_) | Model::Gp(_) | Model::ScaledB(..) => None,
        }
    }

    /// Degrees of freedom `D` of the model's states.
    pub fn dof(&self) -> usize {
        match self {
            Model::Analytic(m) => m.system().dof(),
            Model::Global(m) => m.dof(),
            Model::Weighted(m) => m.dof(),
            Model::Gp(m) => m.dof(),
            Model::ScaledB(m, _) => m.dof(),
        }
    }

    /// Number of stored samples (0 for the analytic model).
    pub fn sample_count(&self) -> usize {
        match self {
            Model::Analytic(_) => 0,
            Model::Global(m) => m.sample_count(),
            Model::Weighted(m) => m.sample_count(),
            Model::Gp(m) => m.sample_count(),
            Model::ScaledB(m, _) => m.sample_count(),
        }
    }
}

impl<T: Real> DynamicsModel<T> for Model {
    /// The local model at `y`. A learned model answers a non-finite `y`, or one of the wrong
    /// length, with the all-zero local model (so only the PD backup acts; the state itself
    /// stays non-finite, so the divergence remains visible), checked here once for all of
    /// them: their own `local_model`s assume a finite state of length 2D. The analytic model
    /// is the system's own dynamics and answers every state as the system does.
    #[inline]
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        match self {
            Model::Analytic(m) => m.local_model(y, out),
            // Guarded by the recursion (zeros stay zeros under the scaling).
            Model::ScaledB(m, scale) => {
                DynamicsModel::<T>::local_model(&**m, y, out);
                let (s, n, d) = (T::of(*scale), out.n, out.d);
                out.b[..n * d].iter_mut().for_each(|b| *b *= s);
                out.b_pinv[..n * d].iter_mut().for_each(|b| *b /= s);
            }
            learned if y.len() != 2 * learned.dof() || !state_is_finite(y) => *out = LocalModel::new(learned.dof()),
            Model::Global(m) => m.local_model(y, out),
            Model::Weighted(m) => m.local_model(y, out),
            Model::Gp(m) => m.local_model(y, out),
        }
    }

    fn prediction(&self) -> Prediction {
        match self {
            Model::Analytic(_) => Prediction::Instantaneous,
            Model::Global(_) | Model::Weighted(_) | Model::Gp(_) => Prediction::StepAverage,
            Model::ScaledB(m, _) => DynamicsModel::<T>::prediction(&**m),
        }
    }

    fn advance(&self, y: &mut [T], u: &[T], local: &LocalModel<T>, dt: f64, substeps: usize) {
        match self {
            Model::Analytic(m) => m.advance(y, u, local, dt, substeps),
            Model::Global(m) => m.advance(y, u, local, dt, substeps),
            Model::Weighted(m) => m.advance(y, u, local, dt, substeps),
            Model::Gp(m) => m.advance(y, u, local, dt, substeps),
            Model::ScaledB(m, _) => m.advance(y, u, local, dt, substeps),
        }
    }

    fn signal(&self) -> Signal {
        Model::signal(self)
    }

    fn inverse_dynamics(&self, y: &[T], qdd: &[T], u: &mut [T]) {
        match self {
            Model::Gp(m) => m.inverse_dynamics(y, qdd, u),
            Model::ScaledB(m, _) => DynamicsModel::<T>::inverse_dynamics(&**m, y, qdd, u),
            // Forward models: the signal is the torque (never called).
            Model::Analytic(_) | Model::Global(_) | Model::Weighted(_) => {}
        }
    }
}
