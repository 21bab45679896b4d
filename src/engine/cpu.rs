//! The CPU engine: rollouts in parallel (rayon), each stepped on the stack, generic over
//! the scalar (`f64` reference, `f32` mirror of the shaders) and over how many rollouts one
//! RK4 call steps at once ([`Pack`]: one, the scalar engine, or four SIMD lanes).
//!
//! The lane engine ([`LaneEngine`], `rollouts.backend = "cpu"`) runs blocks of four rollouts
//! in lockstep: the controller, the learned models' queries and the bookkeeping stay per
//! rollout; the two integrations of a step (the system's RK4 and, for the analytic model,
//! the shadow's) step the four states as one, `sin_cos` included ([`crate::trig`]), and so
//! do the analytic model's queries (the block's, then its shadows', one lane call each:
//! [`Pack::ANALYTIC_LANES`], answered to the controller through `Precomputed`). A lane
//! does exactly the scalar's arithmetic ([`Arith`]), so the lane engine's results are
//! bit-identical to the scalar engine's (`cpu-scalar`, kept as the reference;
//! `tests/lanes.rs` checks it).

use super::transition::{self, Transition};
use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutOutcome, RolloutSetup, Trajectory};
use crate::control::{ControlState, Controller, TimeTerms};
use crate::metrics::{CHUNK, ChunkAccum, Moments, StatSums};
use crate::model::{AnalyticModel, DynamicsModel, LocalModel, Model, Prediction, Samples, Signal};
use crate::rng::Stream;
use crate::scalar::{Arith, LANES, Lanes4, Real};
use crate::system::{MAX_LINKS, MAX_STATE, System, rk4};
use rayon::prelude::*;
use std::marker::PhantomData;

/// The analytic model's local models at a block's [`LANES`] query states, into the block's
/// local models ([`AnalyticModel::local_models_lanes`]).
type LaneQuery<T> = fn(&AnalyticModel, &[[T; MAX_STATE]; LANES], &mut [LocalModel<T>; LANES]);

/// The number the engine integrates in: `LANES` rollouts' values of the scalar `T`.
pub trait Pack<T: Real>: Arith + Send + Sync + 'static {
    /// Rollouts stepped by one integration (at most [`LANES`]).
    const LANES: usize;
    /// The backend's name, e.g. "cpu-f64" or "cpu-f64x4".
    fn backend() -> String;
    /// The pack whose lane `l` is `f(l)`.
    fn gather(f: impl FnMut(usize) -> T) -> Self;
    /// Lane `l`.
    fn lane(self, l: usize) -> T;
    /// [`rk4`] of `sys` on the packed states.
    fn rk4(sys: &System, y: &mut [Self], u: &[Self], dt: f64, substeps: usize) {
        rk4(sys, y, u, dt, substeps);
    }
    /// How the engine asks the analytic model for a block's local models at once (the
    /// block's queries, then their answers); `None`, the scalar engine's (the reference),
    /// leaves the queries to the controller, rollout by rollout.
    const ANALYTIC_LANES: Option<LaneQuery<T>> = None;
}

impl<T: Real> Pack<T> for T {
    const LANES: usize = 1;
    fn backend() -> String {
        format!("cpu-{}", std::any::type_name::<T>())
    }
    #[inline(always)]
    fn gather(mut f: impl FnMut(usize) -> T) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, _: usize) -> T {
        self
    }
}

impl Pack<f64> for Lanes4 {
    const LANES: usize = LANES;
    fn backend() -> String {
        "cpu-f64x4".into()
    }
    #[inline(always)]
    fn gather(f: impl FnMut(usize) -> f64) -> Self {
        Lanes4(std::array::from_fn(f))
    }
    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        self.0[l]
    }
    /// With AVX2 (checked once at run time, cached by std) the whole RK4 step, chain
    /// dynamics and Cholesky solve inlined, is compiled for 256-bit registers: one
    /// instruction per operation on the four lanes instead of two SSE2 ones.
    fn rk4(sys: &System, y: &mut [Self], u: &[Self], dt: f64, substeps: usize) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            unsafe { rk4_avx2(sys, y, u, dt, substeps) };
            return;
        }
        rk4(sys, y, u, dt, substeps);
    }
    const ANALYTIC_LANES: Option<LaneQuery<f64>> = Some(AnalyticModel::local_models_lanes);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rk4_avx2(sys: &System, y: &mut [Lanes4], u: &[Lanes4], dt: f64, substeps: usize) {
    rk4(sys, y, u, dt, substeps);
}

/// A model whose answers at up to two states (a rollout's query and its shadow's) were
/// computed beforehand, for the whole block in lanes ([`Pack::ANALYTIC_LANES`]): a query
/// at exactly such a state copies the answer, any other goes to `inner`. Everything else is
/// `inner`'s.
struct Precomputed<'a, T: Real> {
    inner: &'a Model,
    answers: [Option<(&'a [T; MAX_STATE], &'a LocalModel<T>)>; 2],
}

impl<T: Real> DynamicsModel<T> for Precomputed<'_, T>
where
    Model: DynamicsModel<T>,
{
    #[inline]
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        match self.answers.iter().flatten().find(|(q, _)| q[..y.len()] == *y) {
            Some((_, local)) => out.copy_leading_from(local),
            None => self.inner.local_model(y, out),
        }
    }
    fn prediction(&self) -> Prediction {
        self.inner.prediction()
    }
    fn advance(&self, y: &mut [T], u: &[T], local: &LocalModel<T>, dt: f64, substeps: usize) {
        self.inner.advance(y, u, local, dt, substeps);
    }
    fn signal(&self) -> Signal {
        DynamicsModel::<T>::signal(self.inner)
    }
    fn inverse_dynamics(&self, y: &[T], qdd: &[T], u: &mut [T]) {
        self.inner.inverse_dynamics(y, qdd, u);
    }
}

/// The default CPU engine: f64, four rollouts per integration.
pub type LaneEngine = CpuEngine<f64, Lanes4>;

/// Batched rollouts on the CPU in the scalar `T`, integrated in packs `P`.
pub struct CpuEngine<T: Real, P: Pack<T> = T> {
    terms: TimeTerms<T>,
    done: usize,
    pack: PhantomData<P>,
}

impl<T: Real, P: Pack<T>> CpuEngine<T, P> {
    /// Converts the per-time terms to `T` once for the whole run.
    pub fn new(terms: &TimeTerms<f64>) -> Self {
        Self { terms: terms.cast(), done: 0, pack: PhantomData }
    }
}

/// The states of one block of rollouts, one row per lane (`live` lanes are still running).
struct Block<T, const W: usize> {
    rows: [[T; W]; LANES],
}

impl<T: Real, const W: usize> Block<T, W> {
    fn new() -> Self {
        Self { rows: [[T::zero(); W]; LANES] }
    }

    /// `P::rk4` of `sys` on the first `n` entries of the live rows under the controls `u`
    /// (first `d` entries). Lanes that are not live carry a live lane's values, so that no
    /// lane feeds a diverged state to `sin_cos` (huge or non-finite angles take
    /// [`crate::trig`]'s remainder branch, per lane and slow); their results are dropped.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn integrate<P: Pack<T>>(
        &mut self,
        u: &Block<T, MAX_LINKS>,
        live: &[bool; LANES],
        sys: &System,
        (n, d): (usize, usize),
        dt: f64,
        substeps: usize,
    ) {
        let Some(fill) = live.iter().position(|&l| l) else { return };
        let source = |l: usize| if l < P::LANES && live[l] { l } else { fill };
        let mut y = [P::zero(); MAX_STATE];
        let mut v = [P::zero(); MAX_LINKS];
        for (i, yi) in y[..n].iter_mut().enumerate() {
            *yi = P::gather(|l| self.rows[source(l)][i]);
        }
        for (j, vj) in v[..d].iter_mut().enumerate() {
            *vj = P::gather(|l| u.rows[source(l)][j]);
        }
        P::rk4(sys, &mut y[..n], &v[..d], dt, substeps);
        for (l, row) in self.rows.iter_mut().enumerate().take(P::LANES) {
            if live[l] {
                for (dst, yi) in row[..n].iter_mut().zip(&y) {
                    *dst = yi.lane(l);
                }
            }
        }
    }
}

struct Worker<'a, T: Real> {
    setup: &'a RolloutSetup<'a>,
    terms: &'a TimeTerms<T>,
    controller: &'a Controller<'a, T>,
    model: &'a Model,
    /// The analytic model's system when the shadow rollout is stepped by the engine (the
    /// model's advance is that system's RK4, so it packs like the system's own).
    shadow_system: Option<&'a System>,
    /// `q_ki − μ_ki` of the block's rollouts (lane × T × D), reused between blocks.
    deviations: Vec<f64>,
    /// Each lane's regression samples (online learning), appended in rollout order.
    samples: Vec<Samples>,
}

impl<'a, T: Real> Worker<'a, T>
where
    Model: DynamicsModel<T>,
{
    fn deviations(&self, lane: usize) -> &[f64] {
        let len = self.terms.steps * self.terms.n / 2;
        &self.deviations[lane * len..(lane + 1) * len]
    }

    /// Runs rollouts `first .. first + count` (`count ≤ P::LANES`) in lockstep; records into
    /// `trajs[l]` when given and, with `collect`, into `self.samples[l]`.
    // A lane index addresses several per-lane arrays at once.
    #[allow(clippy::needless_range_loop)]
    fn rollouts<P: Pack<T>>(
        &mut self,
        first: usize,
        count: usize,
        trajs: &mut [Option<Trajectory>; LANES],
        collect: bool,
    ) -> [RolloutOutcome; LANES] {
        let s = self.setup;
        let terms = self.terms;
        let (n, d) = (terms.n, terms.n / 2);
        let steps = terms.steps;
        let dev_len = steps * d;

        let mut y = Block::<T, MAX_STATE>::new();
        let mut state = [ControlState::zero(); LANES];
        for l in 0..count {
            // y_0 = μ_0 + L_0 z.
            let mut z = [T::zero(); MAX_STATE];
            s.rng.normals(Stream::InitialState, (first + l) as u32, 0, &mut z[..n]);
            for (i, yi) in y.rows[l][..n].iter_mut().enumerate() {
                let mut acc = terms.mu[i];
                for (c, zj) in terms.init_chol[i * n..i * n + i + 1].iter().zip(&z) {
                    acc += *c * *zj;
                }
                *yi = acc;
            }
            state[l] = self.controller.start((first + l) as u32, &y.rows[l]);
        }
        let mut local: [LocalModel<T>; LANES] = std::array::from_fn(|_| LocalModel::new(d));
        let mut shadow_local: [LocalModel<T>; LANES] = std::array::from_fn(|_| LocalModel::new(d));
        // The lane-computed answers of the analytic model: [rollouts, shadows] per lane.
        let mut queries = [[[T::zero(); MAX_STATE]; LANES]; 2];
        let mut precomputed: [[LocalModel<T>; LANES]; 2] =
            std::array::from_fn(|_| std::array::from_fn(|_| LocalModel::new(d)));
        let mut answered = [false; 2];
        let observing = transition::wants_observation(s, collect);
        let mut stats = [StatSums::default(); LANES];
        let mut diverged = [false; LANES];
        let mut live: [bool; LANES] = std::array::from_fn(|l| l < count);

        for k in 0..steps {
            for l in 0..count {
                if !live[l] {
                    continue;
                }
                let dev = &mut self.deviations[l * dev_len + k * d..l * dev_len + (k + 1) * d];
                if transition::diverged(&y.rows[l][..n], terms.mean(k), s.bounds, dev) {
                    diverged[l] = true;
                }
                if let Some(t) = trajs[l].as_mut() {
                    for (dst, v) in t.states[k * n..(k + 1) * n].iter_mut().zip(&y.rows[l]) {
                        *dst = v.to_f64();
                    }
                }
                // Open-loop runs (benchmarks) integrate every step whatever the state does.
                if (diverged[l] && s.control.open_loop.is_none()) || k == steps - 1 {
                    live[l] = false;
                }
            }
            if !live.contains(&true) {
                break;
            }
            let mut applied = Block::<T, MAX_LINKS>::new();
            if let Some(torques) = &s.control.open_loop {
                for row in applied.rows.iter_mut() {
                    for (uj, tq) in row.iter_mut().zip(&torques[k * d..(k + 1) * d]) {
                        *uj = T::of(*tq);
                    }
                }
                y.integrate::<P>(&applied, &live, s.system, (n, d), terms.dt, s.substeps);
                continue;
            }
            let mut signals = [None; LANES];
            let mut aims = [None; LANES];
            let mut shadow_u = Block::<T, MAX_LINKS>::new();
            let y_prev = y.rows;
            let shadowed = self.controller.has_shadow();
            if let (Model::Analytic(m), Some(answer)) = (self.model, P::ANALYTIC_LANES) {
                // The block's queries, where the controller will make them, answered in one
                // lane call each (a dead lane asks a live lane's, like `Block::integrate`).
                let fill = live.iter().position(|&l| l).unwrap_or(0);
                let source = |l: usize| if l < count && live[l] { l } else { fill };
                let prediction = DynamicsModel::<T>::prediction(self.model);
                let aim = |y: &[T], st: &ControlState<T>| self.controller.aim(k, &y[..n], st, prediction).query;
                queries[0] = std::array::from_fn(|l| aim(&y.rows[source(l)], &state[source(l)]));
                answer(m, &queries[0], &mut precomputed[0]);
                answered[0] = true;
                if shadowed {
                    queries[1] = std::array::from_fn(|l| aim(&state[source(l)].shadow, &state[source(l)]));
                    answer(m, &queries[1], &mut precomputed[1]);
                    answered[1] = true;
                }
            }
            for l in 0..count {
                if !live[l] {
                    continue;
                }
                let defer = self.shadow_system.is_some();
                let model = Precomputed {
                    inner: self.model,
                    answers: std::array::from_fn(|a| answered[a].then(|| (&queries[a][l], &precomputed[a][l]))),
                };
                let (sig, aim, owed) = self.controller.step_deferring_shadow(
                    k,
                    (first + l) as u32,
                    &y.rows[l][..n],
                    &model,
                    &mut local[l],
                    &mut shadow_local[l],
                    &mut state[l],
                    defer,
                );
                transition::add_control_shares(&sig, d, &mut stats[l]);
                applied.rows[l] = sig.u;
                if let Some(push) = s.control.push.as_ref().filter(|p| p.step == k) {
                    // Unseen by the controller: the observed transition keeps `sig.u`.
                    for (a, tau) in applied.rows[l][..d].iter_mut().zip(&push.torque) {
                        *a += T::of(*tau);
                    }
                }
                if let Some(u) = owed {
                    shadow_u.rows[l] = u;
                }
                signals[l] = Some(sig);
                aims[l] = Some(aim);
            }
            if let Some(sys) = self.shadow_system.filter(|_| self.controller.has_shadow()) {
                let mut shadows = Block::<T, MAX_STATE> { rows: std::array::from_fn(|l| state[l].shadow) };
                shadows.integrate::<P>(&shadow_u, &live, sys, (n, d), terms.dt, s.substeps);
                for l in (0..count).filter(|&l| live[l]) {
                    state[l].shadow = shadows.rows[l];
                }
            }
            y.integrate::<P>(&applied, &live, s.system, (n, d), terms.dt, s.substeps);
            for l in 0..count {
                let (Some(sig), Some(aim)) = (&signals[l], &aims[l]) else { continue };
                if observing {
                    let tr = Transition {
                        y: &y_prev[l][..n],
                        query: &aim.query[..n],
                        u: &sig.u[..d],
                        y_next: &y.rows[l][..n],
                    };
                    let samples = collect.then(|| &mut self.samples[l]);
                    transition::observe(s, &local[l], &tr, &mut stats[l], samples);
                }
                if let Some(t) = trajs[l].as_mut() {
                    for (dst, v) in t.controls[k * d..(k + 1) * d].iter_mut().zip(&sig.u) {
                        *dst = v.to_f64();
                    }
                }
            }
        }
        for (t, &div) in trajs.iter_mut().zip(&diverged) {
            if let Some(t) = t {
                t.diverged = div;
            }
        }
        std::array::from_fn(|l| RolloutOutcome { diverged: diverged[l], stats: stats[l] })
    }
}

impl<T: Real, P: Pack<T>> Engine for CpuEngine<T, P>
where
    Model: DynamicsModel<T>,
{
    fn backend(&self) -> String {
        P::backend()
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
        let shadow_system = match model {
            Model::Analytic(m) => Some(m.system()),
            _ => None,
        };
        let (c0, chunks) = moments.chunks_mut(first, end);
        let parts: Vec<BatchOutput> = chunks
            .par_iter_mut()
            .enumerate()
            .map(|(ci, acc): (usize, &mut ChunkAccum)| {
                let c = c0 + ci;
                let lo = first.max(c * CHUNK);
                let hi = end.min((c + 1) * CHUNK);
                let mut worker = Worker {
                    setup,
                    terms,
                    controller: &controller,
                    model,
                    shadow_system,
                    deviations: vec![0.0; LANES * steps * d],
                    samples: (0..LANES).map(|_| Samples::new(d)).collect(),
                };
                let mut out = BatchOutput::new(d);
                let mut r = lo;
                while r < hi {
                    let count = P::LANES.min(hi - r);
                    let mut trajs: [Option<Trajectory>; LANES] = std::array::from_fn(|l| {
                        (l < count && r + l < req.record_below).then(|| Trajectory {
                            rollout: r + l,
                            states: vec![f64::NAN; steps * n],
                            controls: vec![f64::NAN; (steps - 1) * d],
                            diverged: false,
                        })
                    });
                    let outcomes = worker.rollouts::<P>(r, count, &mut trajs, req.collect_samples);
                    for (l, (outcome, traj)) in outcomes.iter().zip(&mut trajs).take(count).enumerate() {
                        acc.add_rollout(worker.deviations(l), outcome.diverged, &outcome.stats);
                        out.outcomes.push(*outcome);
                        if req.collect_samples {
                            out.samples.append(&worker.samples[l]);
                            worker.samples[l] = Samples::new(d);
                        }
                        out.trajectories.extend(traj.take());
                        progress(1);
                    }
                    r += count;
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
