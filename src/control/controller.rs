//! The ProMP controller of one run, per rollout and step: the Rust mirror, one to one, of
//! `control()` in `shaders/control.wgsl` (same operations in the same order, so the f32
//! instantiation reproduces the shader).
//!
//! One evaluation at step k and state `y`:
//! 1. aim: where the model is queried (`y`, or under the discrete and plan laws the mid-step
//!    point for a model of the instantaneous derivative, see [`Prediction`]) and, for those
//!    laws, the goal `y* = μ_{k+1} + H_k (y − μ_k)` (discrete) or `p_{k+1} + H_k (y − p_k)`
//!    about the rollout's plan (plan, [`super::plan`]);
//! 2. the model-based signal `u_MB` ([`law`]);
//! 3. rate clipping `uᶜ_MB` against the previous clipped signal ([`clip`]; not at k = 0;
//!    with [`ClipMode::Shadow`](super::ClipMode::Shadow) of the difference to the shadow's
//!    signal, after step 4, with [`ClipMode::Plan`](super::ClipMode::Plan) to the plan's);
//! 4. the PD backup `u_PD` towards its reference ([`pd`], [`PdReference`]), its gains fixed
//!    or scheduled ([`PdGainMode`]);
//! 5. motor noise `ε = B⁺ L_k ξ`, `ξ` from the `ControlNoise` stream of (rollout, k) (none
//!    under the plan law);
//! 6. `u = uᶜ_MB + u_PD + ε` (+ the exploration torque of online runs); the per-rollout state
//!    advances (reference, previous clipped signal; with the shadow reference, the shadow
//!    rollout by one model step; the plan by one step).
//! 7. Only for an inverse-dynamics model ([`Signal::Acceleration`]: the GP of thesis A.6, not
//!    in the shader: on the GPU engine the host runs this controller): `uᶜ_MB + ε` is a
//!    desired acceleration, and the applied torque is
//!    `u = g(y, uᶜ_MB + ε) + u_PD`, with `u_MB` reported as the torque `g(y, u_MB)`.

use super::{ControlSettings, LawKind, MAX_PLAN_RANK, PdGainMode, PdReference, StepTerms, TimeTerms, clip, law, pd};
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
    /// Clip the difference to the plan's signal ([`ControlSettings::clips_plan_difference`]).
    clip_plan: bool,
    /// RK4 substeps of the analytic model's shadow step.
    substeps: usize,
    /// Rate limit times dt per joint (largest change of `uᶜ_MB` per step), when clipping is on.
    max_step: Option<[T; MAX_LINKS]>,
    rng: Rng,
    dt: T,
    /// Apply the model-based signal ([`ControlSettings::feedforward`]).
    feedforward: bool,
    /// Each rollout draws a plan ([`ControlSettings::uses_plan`]).
    plan: bool,
    /// Exploration torque sd per joint ([`ControlSettings::excitation`]).
    excitation: Option<[T; MAX_LINKS]>,
    /// Under [`PdGainMode::Uncertainty`]: per step k and joint i (K × D), the ProMP's
    /// conditional spread factor `c_ki = mean_k σ_ki / σ_ki`, `σ_ki` the sd of `q̇_i` in `Σ_s`
    /// (where the ProMP lets the next state vary more, the gains are lower).
    spread: Option<Vec<T>>,
}

/// Largest factor [`PdGainMode::Uncertainty`] puts on the fixed gains: beyond about 3× the
/// tracking gains the explicit PD at dt = 10 ms loses stability on the light distal link.
pub const MAX_GAIN_FACTOR: f64 = 2.0;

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
    /// The rollout's plan, when the controller uses one ([`ControlSettings::uses_plan`]).
    pub plan: PlanState<T>,
}

/// A rollout's plan ([`super::plan`]): its weight coordinates and the planned states of the
/// current and the next step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanState<T> {
    /// `z` (r entries used), drawn once from `p(z | y₀)`.
    pub z: [T; MAX_PLAN_RANK],
    /// `p_k = μ_k + A_k z` (n entries used).
    pub now: [T; MAX_STATE],
    /// `p_{k+1}` (n entries used; past the last step it keeps the last planned state).
    pub next: [T; MAX_STATE],
}

impl<T: Real> ControlState<T> {
    /// Every entry zero (the state of no rollout yet).
    pub fn zero() -> Self {
        let z = [T::zero(); MAX_STATE];
        Self {
            pd_reference: z,
            shadow: z,
            prev_clipped: [T::zero(); MAX_LINKS],
            plan: PlanState { z: [T::zero(); MAX_PLAN_RANK], now: z, next: z },
        }
    }
}

/// `c_ki = mean_k σ_ki / σ_ki` per step k and joint i (K × D), `σ_ki² = (L_k L_kᵀ)[q̇_i, q̇_i]`
/// the conditional variance rate of `q̇_i` (`L_k L_kᵀ = Σ_s / dt`); 1 where it vanishes.
fn spread_factors<T: Real>(terms: &TimeTerms<T>) -> Vec<T> {
    let (n, d, steps) = (terms.n, terms.n / 2, terms.steps - 1);
    let sd: Vec<f64> = (0..steps)
        .flat_map(|k| {
            (0..d).map(move |i| {
                let row = &terms.noise[(k * n + 2 * i + 1) * n..(k * n + 2 * i + 2) * n];
                row.iter().map(|v| v.to_f64() * v.to_f64()).sum::<f64>().sqrt()
            })
        })
        .collect();
    let mean: Vec<f64> = (0..d).map(|i| (0..steps).map(|k| sd[k * d + i]).sum::<f64>() / steps.max(1) as f64).collect();
    (0..steps * d).map(|e| T::of(if sd[e] > 0.0 { mean[e % d] / sd[e] } else { 1.0 })).collect()
}

/// Where the model is queried at one step, and the discrete law's goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aim<T> {
    /// The state the model is queried at (n entries used): `y`, or the mid-step point
    /// `(y + y*)/2` under the discrete law for a [`Prediction::Instantaneous`] model.
    pub query: [T; MAX_STATE],
    /// `y* = μ_{k+1} + H_k (y − μ_k)` (discrete law), `y* = p_{k+1} + H_k (y − p_k)` (plan
    /// law); zeros under the continuous law.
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
            clip_plan: settings.clips_plan_difference(),
            substeps,
            max_step: settings.clip.as_ref().map(|l| per_joint(l, terms.dt)),
            rng,
            dt: T::of(terms.dt),
            feedforward: settings.feedforward,
            plan: settings.uses_plan(),
            excitation: settings.excitation.as_ref().map(|e| per_joint(e, 1.0)),
            spread: (settings.pd_gain_mode == PdGainMode::Uncertainty).then(|| spread_factors(terms)),
        }
    }

    /// The exploration torque of `rollout` at step k ([`ControlSettings::excitation`]; zeros
    /// without).
    #[inline]
    fn excitation(&self, rollout: u32, k: usize) -> [T; MAX_LINKS] {
        let mut out = [T::zero(); MAX_LINKS];
        if let Some(sd) = &self.excitation {
            let d = self.dof();
            self.rng.normals(Stream::Excitation, rollout, k as u32, &mut out[..d]);
            for (o, s) in out[..d].iter_mut().zip(sd) {
                *o *= *s;
            }
        }
        out
    }

    /// Degrees of freedom D.
    pub fn dof(&self) -> usize {
        self.terms.n / 2
    }

    /// The state of rollout `rollout` that starts at `y0`: the thesis' and the shadow PD
    /// references start there (`μᶜ_0 = r_0 = y_0`); a controller that uses a plan draws the
    /// rollout's `z` from `p(z | y₀)` with r normals of `(PlanSample, rollout, 0)`.
    pub fn start(&self, rollout: u32, y0: &[T]) -> ControlState<T> {
        let n = self.terms.n;
        let mut state = ControlState::zero();
        state.pd_reference[..n].copy_from_slice(&y0[..n]);
        state.shadow = state.pd_reference;
        if self.plan {
            let plan = &self.terms.plan;
            let r = plan.rank;
            let mut xi = [T::zero(); MAX_PLAN_RANK];
            self.rng.normals(Stream::PlanSample, rollout, 0, &mut xi[..r]);
            let p = &mut state.plan;
            plan.draw(self.terms.mean(0), &y0[..n], &xi[..r], &mut p.z[..r]);
            plan.point(0, self.terms.mean(0), &p.z[..r], &mut p.now[..n]);
            if self.terms.steps > 1 {
                plan.point(1, self.terms.mean(1), &p.z[..r], &mut p.next[..n]);
            }
        }
        state
    }

    /// The PD gains at step k where the model answered `local`: the fixed gains, or under
    /// [`PdGainMode::Uncertainty`] each joint's gains times `clamp(u_i · c_ki, 0,`
    /// [`MAX_GAIN_FACTOR`]`)`, `u_i` the model's uncertainty of `q̈_i` here
    /// ([`LocalModel::uncertainty`]) and `c_ki` the ProMP's conditional spread factor.
    #[inline]
    fn scheduled_gains(
        &self,
        k: usize,
        local: &LocalModel<T>,
        gq: &[T; MAX_LINKS],
        gqd: &[T; MAX_LINKS],
    ) -> ([T; MAX_LINKS], [T; MAX_LINKS]) {
        let Some(spread) = &self.spread else { return (*gq, *gqd) };
        let d = self.dof();
        let (mut q, mut qd) = (*gq, *gqd);
        for i in 0..d {
            let f = (local.uncertainty[i] * spread[k * d + i]).max(T::zero()).min(T::of(MAX_GAIN_FACTOR));
            q[i] *= f;
            qd[i] *= f;
        }
        (q, qd)
    }

    /// Whether each rollout draws a plan ([`ControlSettings::uses_plan`]).
    pub fn uses_plan(&self) -> bool {
        self.plan
    }

    /// Moves a rollout's plan on by one step, after step k: `p_k ← p_{k+1}`, `p_{k+1} ← p_{k+2}`
    /// ([`Self::step`] does it; a caller that only [`Self::aim`]s does it itself).
    #[inline]
    pub fn advance_plan(&self, k: usize, state: &mut ControlState<T>) {
        let (n, r) = (self.terms.n, self.terms.plan.rank);
        let plan = &mut state.plan;
        plan.now = plan.next;
        if k + 2 < self.terms.steps {
            self.terms.plan.point(k + 2, self.terms.mean(k + 2), &plan.z[..r], &mut plan.next[..n]);
        }
    }

    /// Whether this controller carries a shadow rollout (PD on, shadow reference).
    pub fn has_shadow(&self) -> bool {
        self.pd.is_some() && self.pd_reference == PdReference::Shadow
    }

    /// Where to query a model that makes `prediction`s at step `k` and state `y` of a rollout
    /// in `state` (and the discrete and plan laws' goal): `y` itself, except for the discrete
    /// and plan laws with a model of the instantaneous derivative, which is queried at the
    /// mid-step point.
    #[inline]
    pub fn aim(&self, k: usize, y: &[T], state: &ControlState<T>, prediction: Prediction) -> Aim<T> {
        let n = self.terms.n;
        let mut aim = Aim { query: [T::zero(); MAX_STATE], goal: [T::zero(); MAX_STATE] };
        let step = self.terms.step(k);
        match self.law {
            LawKind::Continuous => {
                aim.query[..n].copy_from_slice(&y[..n]);
                return aim;
            }
            LawKind::Discrete => step.conditional_mean(y, &mut aim.goal[..n]),
            LawKind::Plan => {
                let p = &state.plan;
                step.conditional_about(&p.now[..n], &p.next[..n], y, &mut aim.goal[..n]);
            }
        }
        if prediction == Prediction::StepAverage {
            aim.query[..n].copy_from_slice(&y[..n]);
        } else {
            law::midpoint(&y[..n], &aim.goal[..n], &mut aim.query[..n]);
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
            LawKind::Discrete | LawKind::Plan => {
                law::discrete_signal(local, &y[..n], &aim.goal[..n], self.dt, &mut u_mb[..d])
            }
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
        let aim = self.aim(k, y, state, prediction);
        model.local_model(&aim.query[..n], local);
        let step: StepTerms<T> = self.terms.step(k);
        let zero = [T::zero(); MAX_LINKS];
        let mut s =
            ControlSignals { u: zero, u_mb: self.model_based(&step, y, &aim, local), u_clipped: zero, u_pd: zero };
        // The plan law has no motor noise: the rollout's spread is its plan's.
        let noisy = self.law != LawKind::Plan;
        let mut xi = [T::zero(); MAX_STATE];
        if noisy {
            self.rng.normals(Stream::ControlNoise, rollout, k as u32, &mut xi[..n]);
        }
        // The shadow's model-based signal, when the PD follows the shadow.
        let mut u_mb_shadow = None;
        if let Some((gq, gqd)) = &self.pd {
            let (gq, gqd) = &self.scheduled_gains(k, local, gq, gqd);
            match self.pd_reference {
                PdReference::Thesis => {
                    pd::pd_signal(&gq[..d], &gqd[..d], &state.pd_reference[..n], &y[..n], &mut s.u_pd[..d]);
                    pd::advance_reference(&step, &mut state.pd_reference[..n]);
                }
                PdReference::Plan => {
                    pd::pd_signal(&gq[..d], &gqd[..d], &state.plan.now[..n], &y[..n], &mut s.u_pd[..d]);
                }
                PdReference::Shadow => {
                    pd::pd_signal(&gq[..d], &gqd[..d], &state.shadow[..n], &y[..n], &mut s.u_pd[..d]);
                    let (u_mb, u) = self.shadow_signal(k, &step, &xi, model, state, shadow_local);
                    if defer_shadow {
                        owed = Some(u);
                    } else {
                        model.advance(&mut state.shadow[..n], &u[..d], shadow_local, self.terms.dt, self.substeps);
                    }
                    u_mb_shadow = Some(u_mb);
                }
            }
        }
        let base = match u_mb_shadow {
            Some(u) if self.clip_shadow => Some(u),
            _ if self.clip_plan => {
                // The model-based signal at the plan: the same law at p_k (a query of its own).
                let p = &state.plan.now;
                let aim = self.aim(k, p, state, prediction);
                model.local_model(&aim.query[..n], shadow_local);
                Some(self.model_based(&step, p, &aim, shadow_local))
            }
            _ => None,
        };
        match (&self.max_step, base) {
            (Some(max_step), Some(base)) => {
                // Rate-limit the difference to the shadow's (or the plan's) signal: zero for an
                // exact model under the shadow.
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
        if noisy {
            law::motor_noise(&step, local, &xi[..n], &mut eps[..d]);
        }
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
        if self.excitation.is_some() {
            // Exploration on the robot only: the shadow and the plan do not follow it, so the
            // law and the PD backup take it out again, and the samples record it.
            let excite = self.excitation(rollout, k);
            for j in 0..d {
                s.u[j] += excite[j];
            }
        }
        if self.plan {
            self.advance_plan(k, state);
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
        state: &ControlState<T>,
        local: &mut LocalModel<T>,
    ) -> ([T; MAX_LINKS], [T; MAX_LINKS]) {
        let (n, d) = (self.terms.n, self.dof());
        let r = &state.shadow;
        let aim = self.aim(k, r, state, model.prediction());
        model.local_model(&aim.query[..n], local);
        let u_mb = self.model_based(step, r, &aim, local);
        let mut u = u_mb;
        let mut eps = [T::zero(); MAX_LINKS];
        if self.law != LawKind::Plan {
            law::motor_noise(step, local, &xi[..n], &mut eps[..d]);
        }
        for (uj, ej) in u[..d].iter_mut().zip(&eps) {
            *uj += *ej;
        }
        (u_mb, u)
    }
}
