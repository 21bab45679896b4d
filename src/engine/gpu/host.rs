//! The per-step host-model work of the GPU engine's host path (learned models, sample
//! collection, prediction errors): before each controlled step the CPU model is queried for
//! every live slot (B⁺ and h to upload); after it, each slot's transition is booked (its
//! learning sample and prediction errors).
//!
//! [`query_point`] (where the model is queried) and [`transition`] (what a step books) are
//! the two per-slot pieces; [`HostModel`] runs them over the slots in parallel (rayon).

use super::super::RolloutSetup;
use super::super::cpu::prediction_errors;
use super::buffers::{self, SlotState};
use crate::config::LawKind;
use crate::control::terms::StepTerms;
use crate::control::{TimeTerms, law};
use crate::metrics::StatSums;
use crate::model::{DynamicsModel, LocalModel, Model, Sample};
use crate::system::MAX_STATE;
use rayon::prelude::*;

/// What the host-model work reads of a run.
#[derive(Clone, Copy)]
pub(super) struct HostInputs<'a> {
    pub setup: &'a RolloutSetup<'a>,
    pub model: &'a Model,
    pub terms: &'a TimeTerms<f32>,
    /// Collect learning samples.
    pub collect: bool,
}

/// A slot's local model and the point it was queried at, for the current step.
#[derive(Clone)]
struct Queried {
    local: LocalModel<f32>,
    at: [f32; MAX_STATE],
}

/// One control step of a slot, as read back: `y_k`, the applied `u_k`, and `y_{k+1}`.
struct Transition<'a> {
    y: &'a [f32],
    u: &'a [f32],
    y_next: &'a [f32],
}

/// The host-model work of one group of slots, step by step.
pub(super) struct HostModel<'a> {
    inputs: HostInputs<'a>,
    queried: Vec<Queried>,
    /// Per slot: B⁺ (d × n) and h (n), the layout of the `model` buffer.
    upload: Vec<f32>,
    /// Learning samples per slot (empty unless collecting).
    pub samples: Vec<Vec<Sample>>,
    /// Prediction errors per slot.
    pub pred: Vec<StatSums>,
}

impl<'a> HostModel<'a> {
    pub fn new(inputs: HostInputs<'a>, count: usize) -> Self {
        let (n, d) = (inputs.terms.n, inputs.terms.n / 2);
        Self {
            inputs,
            queried: vec![Queried { local: LocalModel::new(d), at: [0.0; MAX_STATE] }; count],
            upload: vec![0f32; count * buffers::model_stride(n, d)],
            samples: vec![Vec::new(); if inputs.collect { count } else { 0 }],
            pred: vec![StatSums::default(); count],
        }
    }

    /// Before controlled step `k` from the states `cur`: the local model of every live slot
    /// at its query point; returns B⁺ and h of every slot (zeros for the others) to upload.
    pub fn query(&mut self, k: usize, cur: &SlotState) -> &[f32] {
        let HostInputs { setup, model, terms, .. } = self.inputs;
        let (n, d) = (terms.n, terms.n / 2);
        let step = terms.step(k);
        let ms = buffers::model_stride(n, d);
        self.upload.par_chunks_mut(ms).zip(self.queried.par_iter_mut()).enumerate().for_each(|(s, (up, q))| {
            let y = cur.y(s);
            if !cur.alive(s) || !y.iter().all(|v| v.is_finite()) {
                up.fill(0.0);
                return;
            }
            query_point(setup.control.law, &step, y, &mut q.at[..n]);
            DynamicsModel::<f32>::local_model(model, &q.at[..n], &mut q.local);
            up[..n * d].copy_from_slice(&q.local.b_pinv[..n * d]);
            up[n * d..].copy_from_slice(&q.local.h[..n]);
        });
        &self.upload
    }

    /// After controlled step `k` from `cur` to `next`: books the transition of every slot
    /// that was alive before the step and did not diverge on its result.
    pub fn record(&mut self, k: usize, cur: &SlotState, next: &SlotState) {
        let inputs = &self.inputs;
        if !(inputs.collect || inputs.setup.measure_prediction) {
            return;
        }
        let queried = &self.queried;
        let work: Vec<(usize, Option<Sample>, StatSums)> = (0..cur.len())
            .into_par_iter()
            .filter(|&s| cur.alive(s) && next.divergence(s) > k as u32)
            .map(|s| {
                let tr = Transition { y: cur.y(s), u: next.u(s), y_next: next.y(s) };
                let (sample, st) = transition(inputs, &queried[s], &tr);
                (s, sample, st)
            })
            .collect();
        for (s, sample, st) in work {
            self.pred[s].add(&st);
            if let Some(x) = sample {
                self.samples[s].push(x);
            }
        }
    }
}

/// Where the CPU model is queried for the state `y` at `step`: `y` itself for the continuous
/// law, the host's [`law::discrete_target`] point for the discrete one.
fn query_point(law: LawKind, step: &StepTerms<f32>, y: &[f32], at: &mut [f32]) {
    match law {
        LawKind::Continuous => at.copy_from_slice(y),
        LawKind::Discrete => {
            let mut target = [0f32; MAX_STATE];
            law::discrete_target(step, y, &mut target[..y.len()], at);
        }
    }
}

/// What one transition books: its learning sample (when collecting and finite) and its
/// prediction errors (when measured) against the local model `q` was queried for.
fn transition(inputs: &HostInputs, q: &Queried, tr: &Transition) -> (Option<Sample>, StatSums) {
    let (setup, dt) = (inputs.setup, inputs.terms.dt);
    let n = tr.y.len();
    let yp: Vec<f64> = tr.y.iter().map(|&v| v as f64).collect();
    let uf: Vec<f64> = tr.u.iter().map(|&v| v as f64).collect();
    let ydot: Vec<f64> = (0..n).map(|i| (tr.y_next[i] as f64 - yp[i]) / dt).collect();
    let mut st = StatSums::default();
    if setup.measure_prediction {
        let yq: Vec<f64> = q.at[..n].iter().map(|&v| v as f64).collect();
        prediction_errors(setup, &q.local, &yq, &uf, &ydot, &mut st);
    }
    let sample =
        (inputs.collect && ydot.iter().chain(&uf).all(|v| v.is_finite())).then_some(Sample { y: yp, u: uf, ydot });
    (sample, st)
}
