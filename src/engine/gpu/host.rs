//! The per-step host-model work of the GPU engine's host path (learned models, sample
//! collection, prediction errors): before each controlled step the CPU model is queried for
//! every live slot at the point [`Controller::aim`] gives (B⁺ and h to upload); after it,
//! each slot's transition is booked by [`transition::observe`], as on the CPU engine.
//! [`HostModel`] runs both over the slots in parallel (rayon).

use super::super::RolloutSetup;
use super::super::transition::{self, Transition};
use super::buffers::{self, SlotState};
use super::path::ModelPath;
use crate::control::{ControlState, Controller};
use crate::metrics::StatSums;
use crate::model::{DynamicsModel, LocalModel, Model, Samples};
use crate::system::MAX_STATE;
use rayon::prelude::*;

/// What the host-model work reads of a run.
#[derive(Clone, Copy)]
pub(super) struct HostInputs<'a> {
    pub setup: &'a RolloutSetup<'a>,
    pub model: &'a Model,
    /// The run's controller in f32 (the shader's): only its [`Controller::aim`] is used here.
    pub controller: &'a Controller<'a, f32>,
    /// Collect learning samples.
    pub collect: bool,
    /// The run's path: with [`ModelPath::HostController`] the host runs the whole controller
    /// and uploads its signals; otherwise it uploads the local models.
    pub path: ModelPath,
}

/// A slot's local model and the point it was queried at, for the current step.
#[derive(Clone)]
struct Queried {
    local: LocalModel<f32>,
    at: [f32; MAX_STATE],
}

/// The transitions of a group whose model the device evaluated (the global linear model),
/// booked from its recorded trajectories (`traj`, every slot recorded, in the layout of
/// [`buffers::traj_stride`]) exactly as [`HostModel::record`] books them step by step:
/// transition `k` of a slot counts when `y_0..y_k` passed the divergence test, with the
/// local model at the point [`Controller::aim`] gives. Returns the samples and prediction
/// errors per slot.
pub(super) fn observe_recorded(
    inputs: &HostInputs,
    slots: &SlotState,
    traj: &[f32],
    steps: usize,
) -> (Vec<Samples>, Vec<StatSums>) {
    let HostInputs { setup, model, controller, collect, .. } = *inputs;
    let d = controller.dof();
    let n = 2 * d;
    let ts = buffers::traj_stride(steps, n, d);
    let prediction = DynamicsModel::<f32>::prediction(model);
    // The device evaluates only the global linear model, learned from forward differences: it
    // is queried at the state itself under every law, so the aim needs no plan.
    debug_assert_eq!(prediction, crate::model::Prediction::StepAverage);
    let no_plan = ControlState::zero();
    (0..slots.len())
        .into_par_iter()
        .map(|s| {
            let tr = &traj[s * ts..(s + 1) * ts];
            let (states, controls) = tr.split_at(steps * n);
            let mut samples = Samples::new(d);
            let mut pred = StatSums::default();
            let mut local = LocalModel::<f32>::new(d);
            let booked = (slots.divergence(s) as usize).min(steps - 1);
            for k in 0..booked {
                let y = &states[k * n..(k + 1) * n];
                let at = controller.aim(k, y, &no_plan, prediction).query;
                DynamicsModel::<f32>::local_model(model, &at[..n], &mut local);
                let t = Transition {
                    y,
                    query: &at[..n],
                    u: &controls[k * d..(k + 1) * d],
                    y_next: &states[(k + 1) * n..(k + 2) * n],
                };
                // A fresh sum per transition, added in step order: the host path's arithmetic.
                let mut st = StatSums::default();
                transition::observe(setup, &local, &t, &mut st, collect.then_some(&mut samples));
                pred.add(&st);
            }
            (samples, pred)
        })
        .unzip()
}

/// Where a slot's local models are queried before controlled step `k`.
pub(super) struct SlotQuery<'s> {
    pub k: usize,
    /// The slot's state `y_k` (n).
    pub y: &'s [f32],
    /// With the shadow PD reference, the slot's shadow state `r_k` (n).
    pub shadow: Option<&'s [f32]>,
    /// The slot's controller state (only its plan is read, by [`Controller::aim`]).
    pub state: &'s ControlState<f32>,
}

/// One slot's upload in the layout of [`buffers::model_stride`] (the shaders' `local_at` and
/// `shadow_local_at` read it): B⁺ (d × n) and h (n) of `model` at the query point
/// [`Controller::aim`] gives for `y_k`, and with a shadow B⁺, h and B (n × d) at the shadow's.
/// Leaves the first local model in `local` and returns its query point.
pub(super) fn upload_local_models(
    controller: &Controller<'_, f32>,
    model: &Model,
    at: &SlotQuery,
    up: &mut [f32],
    local: &mut LocalModel<f32>,
) -> [f32; MAX_STATE] {
    let d = controller.dof();
    let n = 2 * d;
    let prediction = DynamicsModel::<f32>::prediction(model);
    let query = controller.aim(at.k, at.y, at.state, prediction).query;
    DynamicsModel::<f32>::local_model(model, &query[..n], local);
    up[..n * d].copy_from_slice(&local.b_pinv[..n * d]);
    up[n * d..n * d + n].copy_from_slice(&local.h[..n]);
    if let Some(r) = at.shadow {
        let q = controller.aim(at.k, r, at.state, prediction).query;
        let mut shadow_local = LocalModel::<f32>::new(d);
        DynamicsModel::<f32>::local_model(model, &q[..n], &mut shadow_local);
        let up = &mut up[n * d + n..];
        up[..n * d].copy_from_slice(&shadow_local.b_pinv[..n * d]);
        up[n * d..n * d + n].copy_from_slice(&shadow_local.h[..n]);
        up[n * d + n..].copy_from_slice(&shadow_local.b[..n * d]);
    }
    query
}

/// The host-model work of one group of slots, step by step.
pub(super) struct HostModel<'a> {
    inputs: HostInputs<'a>,
    /// The rollout of each slot.
    ids: &'a [u32],
    queried: Vec<Queried>,
    /// Per slot, the controller's state when the host runs it ([`ModelPath::HostController`]).
    states: Vec<ControlState<f32>>,
    /// Per slot: B⁺ (d × n) and h (n), the layout of the `model` buffer.
    upload: Vec<f32>,
    /// Learning samples per slot (empty unless collecting).
    pub samples: Vec<Samples>,
    /// Prediction errors per slot.
    pub pred: Vec<StatSums>,
}

impl<'a> HostModel<'a> {
    pub fn new(inputs: HostInputs<'a>, ids: &'a [u32]) -> Self {
        let d = inputs.controller.dof();
        let n = 2 * d;
        let count = ids.len();
        let start = ControlState::zero();
        Self {
            inputs,
            ids,
            states: if inputs.path == ModelPath::HostController || inputs.controller.uses_plan() {
                vec![start; count]
            } else {
                Vec::new()
            },
            queried: vec![Queried { local: LocalModel::new(d), at: [0.0; MAX_STATE] }; count],
            upload: vec![0f32; count * buffers::model_stride(n, d, inputs.controller.has_shadow())],
            samples: vec![Samples::new(d); count],
            pred: vec![StatSums::default(); count],
        }
    }

    /// Before controlled step `k` from the states `cur`: the local model of every live slot
    /// at its query point (and at its shadow state's, with the shadow PD reference); returns
    /// the uploads of every slot (zeros for the others) in the layout of
    /// [`buffers::model_stride`].
    pub fn query(&mut self, k: usize, cur: &SlotState) -> &[f32] {
        if self.inputs.path == ModelPath::HostController {
            return self.control(k, cur);
        }
        let HostInputs { model, controller, .. } = self.inputs;
        let d = controller.dof();
        let shadow = controller.has_shadow();
        let ms = buffers::model_stride(2 * d, d, shadow);
        let fill = |s: usize, up: &mut [f32], q: &mut Queried, state: &ControlState<f32>| {
            let y = cur.y(s);
            if !cur.alive(s) || !y.iter().all(|v| v.is_finite()) {
                up.fill(0.0);
                return;
            }
            let at = SlotQuery { k, y, shadow: shadow.then(|| cur.shadow(s)), state };
            q.at = upload_local_models(controller, model, &at, up, &mut q.local);
        };
        let slots = self.upload.par_chunks_mut(ms).zip(self.queried.par_iter_mut());
        if controller.uses_plan() {
            // The aim needs the slot's plan: the host draws and advances its own copy, in the
            // device's f32 operations (the device's copy drives the law).
            let ids = self.ids;
            slots.zip(self.states.par_iter_mut()).enumerate().for_each(|(s, ((up, q), state))| {
                if k == 0 {
                    *state = controller.start(ids[s], cur.y(s));
                }
                fill(s, up, q, state);
                controller.advance_plan(k, state);
            });
        } else {
            let none = ControlState::zero();
            slots.enumerate().for_each(|(s, (up, q))| fill(s, up, q, &none));
        }
        &self.upload
    }

    /// Before controlled step `k` from the states `cur`, with the host running the controller:
    /// [`Controller::step`] for every live slot (its state starts at the slot's `y_0`), as the
    /// CPU engine runs it; returns per slot `u`, `u_MB`, `uᶜ_MB`, `u_PD` (D each) at the start
    /// of its upload (`shaders/step.wgsl`, `host_signals`).
    fn control(&mut self, k: usize, cur: &SlotState) -> &[f32] {
        let HostInputs { model, controller, .. } = self.inputs;
        let d = controller.dof();
        let ms = buffers::model_stride(2 * d, d, controller.has_shadow());
        let ids = self.ids;
        let slots = self.upload.par_chunks_mut(ms).zip(self.queried.par_iter_mut()).zip(self.states.par_iter_mut());
        slots.enumerate().for_each(|(s, ((up, q), state))| {
            let y = cur.y(s);
            if !cur.alive(s) || !y.iter().all(|v| v.is_finite()) {
                up.fill(0.0);
                return;
            }
            if k == 0 {
                *state = controller.start(ids[s], y);
            }
            let (signals, aim) = controller.step(k, ids[s], y, model, &mut q.local, state);
            q.at = aim.query;
            for (j, part) in [signals.u, signals.u_mb, signals.u_clipped, signals.u_pd].iter().enumerate() {
                up[j * d..(j + 1) * d].copy_from_slice(&part[..d]);
            }
        });
        &self.upload
    }

    /// After controlled step `k` from `cur` to `next`: books the transition of every slot
    /// that was alive before the step and did not diverge on its result.
    pub fn record(&mut self, k: usize, cur: &SlotState, next: &SlotState) {
        let HostInputs { setup, collect, .. } = self.inputs;
        if !transition::wants_observation(setup, collect) {
            return;
        }
        let queried = &self.queried;
        let work: Vec<(usize, Samples, StatSums)> = (0..cur.len())
            .into_par_iter()
            .filter(|&s| cur.alive(s) && next.divergence(s) > k as u32)
            .map(|s| {
                let q = &queried[s];
                let tr = Transition { y: cur.y(s), query: &q.at[..cur.y(s).len()], u: next.u(s), y_next: next.y(s) };
                let (mut sample, mut st) =
                    (Samples::with_capacity(q.local.d, usize::from(collect)), StatSums::default());
                transition::observe(setup, &q.local, &tr, &mut st, collect.then_some(&mut sample));
                (s, sample, st)
            })
            .collect();
        for (s, sample, st) in work {
            self.pred[s].add(&st);
            self.samples[s].append(&sample);
        }
    }
}
