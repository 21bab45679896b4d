//! The ProMP controller of one run, per rollout and step: the Rust mirror, one to one, of
//! `control()` in `shaders/control.wgsl` (same operations in the same order, so the f32
//! instantiation reproduces the shader).
//!
//! One evaluation at step k and state `y`:
//! 1. aim: where the model is queried (`y`, or under the discrete law the mid-step point for
//!    a model of the instantaneous derivative, see [`Prediction`]) and, for
//!    the discrete law, its goal `y* = μ_{k+1} + H_k (y − μ_k)`;
//! 2. the model-based signal `u_MB` ([`law`]);
//! 3. rate clipping `uᶜ_MB` against the previous clipped signal ([`clip`]; not at k = 0;
//!    with [`ClipMode::Shadow`](super::ClipMode::Shadow) of the difference to the shadow's signal, after step 4);
//! 4. the PD backup `u_PD` towards its reference ([`pd`], [`PdReference`]);
//! 5. motor noise `ε = B⁺ L_k ξ`, `ξ` from the `ControlNoise` stream of (rollout, k);
//! 6. `u = uᶜ_MB + u_PD + ε`; the per-rollout state advances (reference, previous clipped
//!    signal; with the shadow reference, the shadow rollout by one model step).
//! 7. Only for an inverse-dynamics model ([`Signal::Acceleration`]: the GP of thesis A.6, not
//!    in the shader: on the GPU engine the host runs this controller): `uᶜ_MB + ε` is a
//!    desired acceleration, and the applied torque is
//!    `u = g(y, uᶜ_MB + ε) + u_PD`, with `u_MB` reported as the torque `g(y, u_MB)`.

use super::{ControlSettings, LawKind, PdReference, StepTerms, TimeTerms, clip, law, pd};
use crate::model::{DynamicsModel, LocalModel, Prediction, Signal};
use crate::rng::{Rng, Stream};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};

/// The controller of one run in the scalar `T`: per-time terms, law, corrective actions
/// and the noise generator. Cheap to share between threads (`&self` everywhere).
pub struct Controller<'a, T: Real> {
    terms: &'a TimeTerms<T>,
    law: LawKind,
    /// PD gains `(g_q, g_q̇)` per joint, when the backup is on.
    pd: Option<([T; MAX_LINKS], [T; MAX_LINKS])>,
    pd_reference: PdReference,
    /// Clip the difference to the shadow's signal ([`ControlSettings::clips_shadow_difference`]).
    clip_shadow: bool,
    /// RK4 substeps of the analytic model's shadow step.
    substeps: usize,
    /// Rate limit times dt per joint (largest change of `uᶜ_MB` per step), when clipping is on.
    max_step: Option<[T; MAX_LINKS]>,
    rng: Rng,
    dt: T,
    /// Apply the model-based signal ([`ControlSettings::feedforward`]).
    feedforward: bool,
}

/// The per-rollout state the controller carries from step to step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlState<T> {
    /// The thesis' PD reference `μᶜ_k` (n entries used).
    pub pd_reference: [T; MAX_STATE],
    /// The shadow rollout `r_k` of [`PdReference::Shadow`] (n entries used).
    pub shadow: [T; MAX_STATE],
    /// `uᶜ_{k−1}`, the previous rate-clipped model-based signal (D entries used); with
    /// [`ClipMode::Shadow`](super::ClipMode::Shadow) the previous clipped difference to the shadow's signal.
    pub prev_clipped: [T; MAX_LINKS],
}

/// Where the model is queried at one step, and the discrete law's goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aim<T> {
    /// The state the model is queried at (n entries used): `y`, or the mid-step point
    /// `(y + y*)/2` under the discrete law for a [`Prediction::Instantaneous`] model.
    pub query: [T; MAX_STATE],
    /// `y* = μ_{k+1} + H_k (y − μ_k)` (discrete law only; zeros otherwise).
    pub goal: [T; MAX_STATE],
}

/// The signals of one evaluation (D entries used each).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlSignals<T> {
    /// Applied signal `u = uᶜ_MB + u_PD + ε`.
    pub u: [T; MAX_LINKS],
    /// Model-based signal `u_MB`.
    pub u_mb: [T; MAX_LINKS],
    /// Rate-clipped model-based signal `uᶜ_MB` (equal to `u_MB` without clipping and at k = 0).
    pub u_clipped: [T; MAX_LINKS],
    /// PD backup signal `u_PD` (zero without the backup).
    pub u_pd: [T; MAX_LINKS],
}

impl<'a, T: Real> Controller<'a, T> {
    /// The controller of `settings` on the per-time terms `terms`, drawing noise from `rng`;
    /// `substeps` RK4 substeps per step where the shadow rollout simulates (the analytic
    /// model). `settings.open_loop` is not the controller's business (the engine applies it).
    pub fn new(terms: &'a TimeTerms<T>, settings: &ControlSettings, rng: Rng, substeps: usize) -> Self {
        let per_joint = |v: &[f64], scale: f64| {
            let mut out = [T::zero(); MAX_LINKS];
            for (o, x) in out.iter_mut().zip(v) {
                // Rounded once to T, as the shader's setup upload does.
                *o = T::of(x * scale);
            }
            out
        };
        Self {
            terms,
            law: settings.law,
            pd: settings.pd.as_ref().map(|g| (per_joint(&g.q, 1.0), per_joint(&g.qd, 1.0))),
            pd_reference: settings.pd_reference,
            clip_shadow: settings.clips_shadow_difference(),
            substeps,
            max_step: settings.clip.as_ref().map(|l| per_joint(l, terms.dt)),
            rng,
            dt: T::of(terms.dt),
            feedforward: settings.feedforward,
        }
    }

    /// Degrees of freedom D.
    pub fn dof(&self) -> usize {
        self.terms.n / 2
    }

    /// The state of a rollout that starts at `y0`: both PD references start there
    /// (`μᶜ_0 = r_0 = y_0`).
    pub fn start(&self, y0: &[T]) -> ControlState<T> {
        let mut pd_reference = [T::zero(); MAX_STATE];
        pd_reference[..self.terms.n].copy_from_slice(&y0[..self.terms.n]);
        ControlState { pd_reference, shadow: pd_reference, prev_clipped: [T::zero(); MAX_LINKS] }
    }

    /// Whether this controller carries a shadow rollout (PD on, shadow reference).
    pub fn has_shadow(&self) -> bool {
        self.pd.is_some() && self.pd_reference == PdReference::Shadow
    }

    /// Where to query a model that makes `prediction`s at step `k` and state `y` (and the
    /// discrete law's goal): `y` itself, except for the discrete law with a model of the
    /// instantaneous derivative, which is queried at the mid-step point.
    #[inline]
    pub fn aim(&self, k: usize, y: &[T], prediction: Prediction) -> Aim<T> {
        let n = self.terms.n;
        let mut aim = Aim { query: [T::zero(); MAX_STATE], goal: [T::zero(); MAX_STATE] };
        match self.law {
            LawKind::Continuous => aim.query[..n].copy_from_slice(&y[..n]),
            LawKind::Discrete => {
                law::discrete_target(&self.terms.step(k), y, &mut aim.goal[..n], &mut aim.query[..n]);
                if prediction == Prediction::StepAverage {
                    aim.query[..n].copy_from_slice(&y[..n]);
                }
            }
        }
        aim
    }

    /// The model-based signal at `y` with the local model `local` queried at `aim.query`.
    #[inline]
    fn model_based(&self, step: &StepTerms<T>, y: &[T], aim: &Aim<T>, local: &LocalModel<T>) -> [T; MAX_LINKS] {
        let (n, d) = (self.terms.n, self.dof());
        let mut u_mb = [T::zero(); MAX_LINKS];
        match self.law {
            LawKind::Continuous => law::model_based_signal(step, local, &y[..n], &mut u_mb[..d]),
            LawKind::Discrete => law::discrete_signal(local, &y[..n], &aim.goal[..n], self.dt, &mut u_mb[..d]),
        }
        u_mb
    }

    /// One evaluation at step `k` (0 ≤ k < T − 1) of rollout `rollout` in state `y`: queries
    /// `model` where [`Self::aim`] says (into `local`), computes the signals and advances
    /// `state`. Returns the signals and the aim (its `query` is where `local` holds).
    #[inline]
    #[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
    pub fn step<M: DynamicsModel<T> + ?Sized>(
        &self,
        k: usize,
        rollout: u32,
        y: &[T],
        model: &M,
        local: &mut LocalModel<T>,
        state: &mut ControlState<T>,
    ) -> (ControlSignals<T>, Aim<T>) {
        let mut shadow_local = LocalModel::new(self.dof());
        let (signals, aim, _) =
            self.step_deferring_shadow(k, rollout, y, model, local, &mut shadow_local, state, false);
        (signals, aim)
    }

    /// [`Self::step`], except that with `defer_shadow` the shadow rollout is not advanced:
    /// the shadow's applied signal is returned instead, and the caller owes the step
    /// `state.shadow ← model.advance(state.shadow, u)`. Only meaningful for a model whose
    /// advance ignores its local model (the analytic model's RK4): the lane engine then
    /// steps four shadows at once. `None` when nothing is owed. `shadow_local` is scratch
    /// for the shadow's query (the engine keeps one per lane, so that a step neither zeroes
    /// nor copies a local model of its own).
    #[inline]
    #[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
    pub fn step_deferring_shadow<M: DynamicsModel<T> + ?Sized>(
        &self,
        k: usize,
        rollout: u32,
        y: &[T],
        model: &M,
        local: &mut LocalModel<T>,
        shadow_local: &mut LocalModel<T>,
        state: &mut ControlState<T>,
        defer_shadow: bool,
    ) -> (ControlSignals<T>, Aim<T>, Option<[T; MAX_LINKS]>) {
        let (n, d) = (self.terms.n, self.dof());
        let mut owed = None;
        let prediction = model.prediction();
        let aim = self.aim(k, y, prediction);
        model.local_model(&aim.query[..n], local);
        let step: StepTerms<T> = self.terms.step(k);
        let zero = [T::zero(); MAX_LINKS];
        let mut s =
            ControlSignals { u: zero, u_mb: self.model_based(&step, y, &aim, local), u_clipped: zero, u_pd: zero };
        let mut xi = [T::zero(); MAX_STATE];
        self.rng.normals(Stream::ControlNoise, rollout, k as u32, &mut xi[..n]);
        // The shadow's model-based signal, when the PD follows the shadow.
        let mut u_mb_shadow = None;
        if let Some((gq, gqd)) = &self.pd {
            match self.pd_reference {
                PdReference::Thesis => {
                    pd::pd_signal(&gq[..d], &gqd[..d], &state.pd_reference[..n], &y[..n], &mut s.u_pd[..d]);
                    pd::advance_reference(&step, &mut state.pd_reference[..n]);
                }
                PdReference::Shadow => {
                    pd::pd_signal(&gq[..d], &gqd[..d], &state.shadow[..n], &y[..n], &mut s.u_pd[..d]);
                    let (u_mb, u) = self.shadow_signal(k, &step, &xi, model, &state.shadow, shadow_local);
                    if defer_shadow {
                        owed = Some(u);
                    } else {
                        model.advance(&mut state.shadow[..n], &u[..d], shadow_local, self.terms.dt, self.substeps);
                    }
                    u_mb_shadow = Some(u_mb);
                }
            }
        }
        match (&self.max_step, u_mb_shadow) {
            (Some(max_step), Some(base)) if self.clip_shadow => {
                // Rate-limit the difference to the shadow's signal: zero for an exact model.
                let mut diff = [T::zero(); MAX_LINKS];
                for j in 0..d {
                    diff[j] = s.u_mb[j] - base[j];
                }
                let mut clipped = diff;
                if k > 0 {
                    clip::rate_clip(&state.prev_clipped[..d], &diff[..d], &max_step[..d], &mut clipped[..d]);
                }
                for j in 0..d {
                    s.u_clipped[j] = base[j] + clipped[j];
                }
                state.prev_clipped = clipped;
            }
            (Some(max_step), _) if k > 0 => {
                clip::rate_clip(&state.prev_clipped[..d], &s.u_mb[..d], &max_step[..d], &mut s.u_clipped[..d]);
                state.prev_clipped = s.u_clipped;
            }
            _ => {
                s.u_clipped = s.u_mb;
                state.prev_clipped = s.u_clipped;
            }
        }
        let mut eps = [T::zero(); MAX_LINKS];
        law::motor_noise(&step, local, &xi[..n], &mut eps[..d]);
        for j in 0..d {
            s.u[j] = s.u_clipped[j] + s.u_pd[j] + eps[j];
        }
        if model.signal() == Signal::Acceleration {
            let mut acc = [T::zero(); MAX_LINKS];
            for j in 0..d {
                acc[j] = s.u_clipped[j] + eps[j];
            }
            let mut torque = [T::zero(); MAX_LINKS];
            model.inverse_dynamics(&y[..n], &acc[..d], &mut torque[..d]);
            let mut mb = [T::zero(); MAX_LINKS];
            model.inverse_dynamics(&y[..n], &s.u_mb[..d], &mut mb[..d]);
            s.u_mb = mb;
            s.u_clipped = mb;
            for j in 0..d {
                s.u[j] = torque[j] + s.u_pd[j];
            }
        }
        if !self.feedforward {
            // The PD backup and the motor noise alone; `validate` refuses this for the
            // inverse-dynamics model, whose noise is an acceleration.
            for j in 0..d {
                s.u[j] = s.u_pd[j] + eps[j];
            }
            s.u_mb = zero;
            s.u_clipped = zero;
        }
        (s, aim, owed)
    }

    /// The shadow's step `r ← Φ̂(r, u_MB(r) + ε(r))`, short of the advance: the same
    /// controller at the shadow state, with the same normals `xi`, no PD and no clipping.
    /// Returns the shadow's model-based signal `u_MB(r)` and its applied signal
    /// `u_MB(r) + ε(r)`; `local` is left holding the local model the advance takes.
    #[inline]
    fn shadow_signal<M: DynamicsModel<T> + ?Sized>(
        &self,
        k: usize,
        step: &StepTerms<T>,
        xi: &[T; MAX_STATE],
        model: &M,
        r: &[T; MAX_STATE],
        local: &mut LocalModel<T>,
    ) -> ([T; MAX_LINKS], [T; MAX_LINKS]) {
        let (n, d) = (self.terms.n, self.dof());
        let aim = self.aim(k, r, model.prediction());
        model.local_model(&aim.query[..n], local);
        let u_mb = self.model_based(step, r, &aim, local);
        let mut u = u_mb;
        let mut eps = [T::zero(); MAX_LINKS];
        law::motor_noise(step, local, &xi[..n], &mut eps[..d]);
        for (uj, ej) in u[..d].iter_mut().zip(&eps) {
            *uj += *ej;
        }
        (u_mb, u)
    }
}
