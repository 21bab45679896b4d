//! The CPU engine: rollouts in parallel (rayon), each stepped on the stack, generic over
//! the scalar (`f64` reference, `f32` mirror of the shaders).

use super::transition::{self, Transition};
use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutOutcome, RolloutSetup, Trajectory};
use crate::control::{Controller, TimeTerms};
use crate::metrics::{CHUNK, ChunkAccum, Moments, StatSums};
use crate::model::{DynamicsModel, LocalModel, Model, Samples};
use crate::rng::Stream;
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE, rk4};
use rayon::prelude::*;

/// Batched rollouts on the CPU in the scalar `T`.
pub struct CpuEngine<T: Real> {
    terms: TimeTerms<T>,
    done: usize,
}

impl<T: Real> CpuEngine<T> {
    /// Converts the per-time terms to `T` once for the whole run.
    pub fn new(terms: &TimeTerms<f64>) -> Self {
        Self { terms: terms.cast(), done: 0 }
    }
}

struct Worker<'a, T: Real> {
    setup: &'a RolloutSetup<'a>,
    terms: &'a TimeTerms<T>,
    controller: &'a Controller<'a, T>,
    model: &'a Model,
    /// `q_ki − μ_ki` of the current rollout (T × D), reused between rollouts.
    deviations: Vec<f64>,
}

impl<'a, T: Real> Worker<'a, T>
where
    Model: DynamicsModel<T>,
{
    /// Runs rollout `r`; records into `traj` and `samples` when given.
    fn rollout(
        &mut self,
        r: usize,
        mut traj: Option<&mut Trajectory>,
        mut samples: Option<&mut Samples>,
    ) -> RolloutOutcome {
        let s = self.setup;
        let terms = self.terms;
        let (n, d) = (terms.n, terms.n / 2);
        let steps = terms.steps;
        let ru = r as u32;

        // y_0 = μ_0 + L_0 z.
        let mut z = [T::zero(); MAX_STATE];
        s.rng.normals(Stream::InitialState, ru, 0, &mut z[..n]);
        let mut y = [T::zero(); MAX_STATE];
        for (i, yi) in y[..n].iter_mut().enumerate() {
            let mut acc = terms.mu[i];
            for (l, zj) in terms.init_chol[i * n..i * n + i + 1].iter().zip(&z) {
                acc += *l * *zj;
            }
            *yi = acc;
        }
        let mut state = self.controller.start(&y);
        let mut local = LocalModel::<T>::new(d);
        let observing = transition::wants_observation(s, samples.is_some());
        let mut stats = StatSums::default();
        let mut diverged = false;

        for k in 0..steps {
            if transition::diverged(&y[..n], terms.mean(k), s.bounds, &mut self.deviations[k * d..(k + 1) * d]) {
                diverged = true;
            }
            if let Some(t) = traj.as_deref_mut() {
                for (dst, v) in t.states[k * n..(k + 1) * n].iter_mut().zip(&y) {
                    *dst = v.to_f64();
                }
            }
            // Open-loop runs (benchmarks) integrate every step whatever the state does.
            if (diverged && s.control.open_loop.is_none()) || k == steps - 1 {
                break;
            }
            if let Some(torques) = &s.control.open_loop {
                let mut u = [T::zero(); MAX_LINKS];
                for (uj, tq) in u.iter_mut().zip(&torques[k * d..(k + 1) * d]) {
                    *uj = T::of(*tq);
                }
                rk4(s.system, &mut y[..n], &u[..d], terms.dt, s.substeps);
                continue;
            }
            let (signals, aim) = self.controller.step(k, ru, &y[..n], self.model, &mut local, &mut state);
            transition::add_control_shares(&signals, d, &mut stats);
            let y_prev = y;
            let mut applied = signals.u;
            if let Some(push) = s.control.push.as_ref().filter(|p| p.step == k) {
                // Unseen by the controller: the observed transition keeps `signals.u`.
                for (a, tau) in applied[..d].iter_mut().zip(&push.torque) {
                    *a += T::of(*tau);
                }
            }
            rk4(s.system, &mut y[..n], &applied[..d], terms.dt, s.substeps);
            if observing {
                let tr = Transition { y: &y_prev[..n], query: &aim.query[..n], u: &signals.u[..d], y_next: &y[..n] };
                transition::observe(s, &local, &tr, &mut stats, samples.as_deref_mut());
            }
            if let Some(t) = traj.as_deref_mut() {
                for (dst, v) in t.controls[k * d..(k + 1) * d].iter_mut().zip(&signals.u) {
                    *dst = v.to_f64();
                }
            }
        }
        if let Some(t) = traj {
            t.diverged = diverged;
        }
        RolloutOutcome { diverged, stats }
    }
}

impl<T: Real> Engine for CpuEngine<T>
where
    Model: DynamicsModel<T>,
{
    fn backend(&self) -> String {
        format!("cpu-{}", std::any::type_name::<T>())
    }

    fn run_batch(
        &mut self,
        setup: &RolloutSetup,
        model: &Model,
        req: &BatchRequest,
        moments: &mut Moments,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<BatchOutput, EngineError> {
        let (first, end) = (req.first, req.first + req.count);
        if first != self.done || req.count == 0 {
            return Err(EngineError::OutOfOrder { first, end, done: self.done });
        }
        let terms = &self.terms;
        let (n, d, steps) = (terms.n, terms.n / 2, terms.steps);
        let controller = Controller::new(terms, setup.control, setup.rng, setup.substeps);
        let (c0, chunks) = moments.chunks_mut(first, end);
        let parts: Vec<BatchOutput> = chunks
            .par_iter_mut()
            .enumerate()
            .map(|(ci, acc): (usize, &mut ChunkAccum)| {
                let c = c0 + ci;
                let lo = first.max(c * CHUNK);
                let hi = end.min((c + 1) * CHUNK);
                let mut worker =
                    Worker { setup, terms, controller: &controller, model, deviations: vec![0.0; steps * d] };
                let mut out = BatchOutput::new(d);
                for r in lo..hi {
                    let mut traj = (r < req.record_below).then(|| Trajectory {
                        rollout: r,
                        states: vec![f64::NAN; steps * n],
                        controls: vec![f64::NAN; (steps - 1) * d],
                        diverged: false,
                    });
                    let samples = req.collect_samples.then_some(&mut out.samples);
                    let outcome = worker.rollout(r, traj.as_mut(), samples);
                    acc.add_rollout(&worker.deviations, outcome.diverged, &outcome.stats);
                    out.outcomes.push(outcome);
                    out.trajectories.extend(traj);
                    progress(1);
                }
                out
            })
            .collect();
        moments.fold_completed(end);
        self.done = end;
        let mut merged = BatchOutput::new(d);
        for p in parts {
            merged.trajectories.extend(p.trajectories);
            merged.samples.append(&p.samples);
            merged.outcomes.extend(p.outcomes);
        }
        Ok(merged)
    }
}
