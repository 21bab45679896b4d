//! The CPU engine: rollouts in parallel (rayon), each stepped on the stack, generic over
//! the scalar (`f64` reference, `f32` mirror of the shaders).

use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutOutcome, RolloutSetup, Trajectory};
use crate::config::LawKind;
use crate::control::{TimeTerms, clip, law, pd};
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

fn norm<T: Real>(v: &[T]) -> f64 {
    v.iter().map(|x| x.to_f64() * x.to_f64()).sum::<f64>().sqrt()
}

/// Ratio with a 0/0 guard: steps where the denominator vanishes count as 0.
fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 { num / den } else { 0.0 }
}

struct Worker<'a, T: Real> {
    setup: &'a RolloutSetup<'a>,
    terms: &'a TimeTerms<T>,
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
        let dt = terms.dt;
        let rng = s.rng;
        let dt_t = T::of(dt);
        let ru = r as u32;

        // y_0 = μ_0 + L_0 z.
        let mut z = [T::zero(); MAX_STATE];
        rng.normals(Stream::InitialState, ru, 0, &mut z[..n]);
        let mut y = [T::zero(); MAX_STATE];
        for i in 0..n {
            let mut acc = terms.mu[i];
            for j in 0..=i {
                acc += terms.init_chol[i * n + j] * z[j];
            }
            y[i] = acc;
        }
        let mut mu_c = y;
        let mut local = LocalModel::<T>::new(d);
        let (mut u_mb, mut u_c, mut u_c_prev, mut u_pd, mut eps, mut u) = (
            [T::zero(); MAX_LINKS],
            [T::zero(); MAX_LINKS],
            [T::zero(); MAX_LINKS],
            [T::zero(); MAX_LINKS],
            [T::zero(); MAX_LINKS],
            [T::zero(); MAX_LINKS],
        );
        let max_step: Vec<T> =
            s.control.clip.as_ref().map(|l| l.iter().map(|x| T::of(x * dt)).collect()).unwrap_or_default();
        let mut stats = StatSums::default();
        let mut diverged = false;
        // Where the model was queried this step (y_k, or the mid-step point of the discrete law).
        let (mut query, mut target) = ([T::zero(); MAX_STATE], [T::zero(); MAX_STATE]);

        for k in 0..steps {
            // Divergence test on y_k (DESIGN §5).
            let mu_k = terms.mean(k);
            for i in 0..d {
                let dev = y[2 * i].to_f64() - mu_k[2 * i].to_f64();
                self.deviations[k * d + i] = dev;
                if !(dev.abs() <= s.bounds[i]) || !y[2 * i + 1].is_finite() {
                    diverged = true;
                }
            }
            if let Some(t) = traj.as_deref_mut() {
                for i in 0..n {
                    t.states[k * n + i] = y[i].to_f64();
                }
            }
            // Open-loop runs (benchmarks) integrate every step whatever the state does.
            if (diverged && s.control.open_loop.is_none()) || k == steps - 1 {
                break;
            }
            let step = terms.step(k);
            if let Some(torques) = &s.control.open_loop {
                for j in 0..d {
                    u[j] = T::of(torques[k * d + j]);
                }
                rk4(s.system, &mut y[..n], &u[..d], dt, s.substeps);
                continue;
            }
            match s.control.law {
                LawKind::Continuous => {
                    query = y;
                    DynamicsModel::<T>::local_model(self.model, &y[..n], &mut local);
                    law::model_based_signal(&step, &local, &y[..n], &mut u_mb[..d]);
                }
                LawKind::Discrete => {
                    law::discrete_target(&step, &y[..n], &mut target[..n], &mut query[..n]);
                    DynamicsModel::<T>::local_model(self.model, &query[..n], &mut local);
                    law::discrete_signal(&local, &y[..n], &target[..n], dt_t, &mut u_mb[..d]);
                }
            }
            if k > 0 && !max_step.is_empty() {
                clip::rate_clip(&u_c_prev[..d], &u_mb[..d], &max_step, &mut u_c[..d]);
            } else {
                u_c = u_mb;
            }
            if let Some(g) = &s.control.pd {
                pd::pd_signal(g, &mu_c[..n], &y[..n], &mut u_pd[..d]);
            }
            let mut xi = [T::zero(); MAX_STATE];
            rng.normals(Stream::ControlNoise, ru, k as u32, &mut xi[..n]);
            law::motor_noise(&step, &local, &xi[..n], &mut eps[..d]);
            for j in 0..d {
                u[j] = u_c[j] + u_pd[j] + eps[j];
            }
            let (n_pd, n_mb) = (norm(&u_pd[..d]), norm(&u_mb[..d]));
            let n_clip = (0..d).map(|j| (u_c[j] - u_mb[j]).to_f64().powi(2)).sum::<f64>().sqrt();
            stats.pd_share += ratio(n_pd, n_pd + n_mb);
            stats.clipped += ratio(n_clip, n_mb);
            stats.control_steps += 1;

            let y_prev = y;
            rk4(s.system, &mut y[..n], &u[..d], dt, s.substeps);

            if s.measure_prediction || samples.is_some() {
                let (mut yp, mut uf, mut ydot, mut yq) =
                    ([0.0; MAX_STATE], [0.0; MAX_LINKS], [0.0; MAX_STATE], [0.0; MAX_STATE]);
                for i in 0..n {
                    yp[i] = y_prev[i].to_f64();
                    yq[i] = query[i].to_f64();
                    ydot[i] = (y[i].to_f64() - yp[i]) / dt;
                }
                for j in 0..d {
                    uf[j] = u[j].to_f64();
                }
                if s.measure_prediction {
                    prediction_errors(s, &local, &yq[..n], &uf[..d], &ydot[..n], &mut stats);
                }
                if let Some(out) = samples.as_deref_mut() {
                    if ydot[..n].iter().chain(&uf[..d]).all(|v| v.is_finite()) {
                        out.push(&yp[..n], &uf[..d], &ydot[..n]);
                    }
                }
            }
            if let Some(t) = traj.as_deref_mut() {
                for j in 0..d {
                    t.controls[k * d + j] = u[j].to_f64();
                }
            }
            if s.control.pd.is_some() {
                pd::advance_reference(&step, &mut mu_c[..n]);
            }
            u_c_prev = u_c;
        }
        if let Some(t) = traj {
            t.diverged = diverged;
        }
        RolloutOutcome { diverged, stats }
    }
}

/// Adds the three DESIGN §5 prediction errors of step `(y, u) → ẏ_obs` to `stats`; `y` is
/// where the model was queried.
pub(crate) fn prediction_errors<T: Real>(
    s: &RolloutSetup,
    local: &LocalModel<T>,
    y: &[f64],
    u: &[f64],
    ydot_obs: &[f64],
    stats: &mut StatSums,
) {
    let (n, d) = (local.n, local.d);
    let truth = s.system.input_linearisation(y, u);
    let (mut db, mut bstar, mut dh, mut hstar, mut dy, mut ny) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let h = local.h[i].to_f64();
        let mut pred = h;
        for j in 0..d {
            let (b, b_true) = (local.b_at(i, j).to_f64(), truth.b[i * d + j]);
            pred += b * u[j];
            db += (b - b_true).abs();
            bstar += b_true.abs();
        }
        dh += (h - truth.h[i]).powi(2);
        hstar += truth.h[i].powi(2);
        dy += (pred - ydot_obs[i]).powi(2);
        ny += ydot_obs[i].powi(2);
    }
    stats.pred_ydot += ratio(dy.sqrt(), ny.sqrt());
    stats.pred_b += ratio(db, bstar);
    stats.pred_h += ratio(dh.sqrt(), hstar.sqrt());
    stats.pred_steps += 1;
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
        let (c0, chunks) = moments.chunks_mut(first, end);
        let parts: Vec<BatchOutput> = chunks
            .par_iter_mut()
            .enumerate()
            .map(|(ci, acc): (usize, &mut ChunkAccum)| {
                let c = c0 + ci;
                let lo = first.max(c * CHUNK);
                let hi = end.min((c + 1) * CHUNK);
                let mut worker = Worker { setup, terms, model, deviations: vec![0.0; steps * d] };
                let mut out = BatchOutput { samples: Samples::new(d), ..Default::default() };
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
        let mut merged = BatchOutput::default();
        for p in parts {
            merged.trajectories.extend(p.trajectories);
            merged.samples.append(&p.samples);
            merged.outcomes.extend(p.outcomes);
        }
        Ok(merged)
    }
}
