//! Metrics of docs/math.md §9, accumulated so that results are bit-identical for any thread count
//! and batch split.
//!
//! Rollouts are grouped in fixed chunks of [`CHUNK`] consecutive indices. Within a chunk,
//! rollouts are always added in index order (whatever the batch boundaries: a chunk's
//! partial sum carries over between batches), and completed chunks are folded into the
//! total in chunk order. So the floating-point summation order is a function of the
//! rollout count alone. Positions are accumulated as deviations from the learned mean
//! `q_ki − μ_ki` to keep the sum-of-squares variance free of cancellation.

use serde::Serialize;

pub mod corr;
pub mod null;
pub mod registry;

/// Rollouts per accumulation chunk: small enough to balance a few hundred rollouts over the
/// threads, large enough that per-chunk sums stay cheap.
pub const CHUNK: usize = 16;

/// Sums of per-step controller statistics over the steps of kept rollouts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StatSums {
    /// Σ ‖u_PD‖ / (‖u_PD‖ + ‖u_MB‖).
    pub pd_share: f64,
    /// Σ ‖uᶜ_MB − u_MB‖ / ‖u_MB‖.
    pub clipped: f64,
    /// Controlled steps counted in `pd_share` and `clipped`.
    pub control_steps: u64,

    /// Σ ‖(B u + h) − ẏ_obs‖ / ‖ẏ_obs‖.
    pub pred_ydot: f64,
    /// Σ mean|B − B*| / mean|B*|.
    pub pred_b: f64,
    /// Σ ‖h − h*‖ / ‖h*‖.
    pub pred_h: f64,
    /// Steps counted in the three prediction errors.
    pub pred_steps: u64,
}

impl StatSums {
    pub fn add(&mut self, o: &StatSums) {
        self.pd_share += o.pd_share;
        self.clipped += o.clipped;
        self.control_steps += o.control_steps;
        self.pred_ydot += o.pred_ydot;
        self.pred_b += o.pred_b;
        self.pred_h += o.pred_h;
        self.pred_steps += o.pred_steps;
    }

    fn mean(sum: f64, n: u64) -> Option<f64> {
        (n > 0).then(|| sum / n as f64)
    }

    pub fn pd_share_mean(&self) -> Option<f64> {
        Self::mean(self.pd_share, self.control_steps)
    }
    pub fn clipped_mean(&self) -> Option<f64> {
        Self::mean(self.clipped, self.control_steps)
    }
    pub fn pred_ydot_mean(&self) -> Option<f64> {
        Self::mean(self.pred_ydot, self.pred_steps)
    }
    pub fn pred_b_mean(&self) -> Option<f64> {
        Self::mean(self.pred_b, self.pred_steps)
    }
    pub fn pred_h_mean(&self) -> Option<f64> {
        Self::mean(self.pred_h, self.pred_steps)
    }
}

/// Sums over the kept rollouts of one chunk (or of everything folded so far).
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkAccum {
    pub kept: u64,
    pub diverged: u64,
    /// Σ (q_ki − μ_ki), T × D row-major.
    pub sum: Vec<f64>,
    /// Σ (q_ki − μ_ki)², T × D row-major.
    pub sumsq: Vec<f64>,
    /// Σ (q_ai − μ_ai)(q_bi − μ_bi) over the time pairs (a, b) of [`corr::CorrGrid`], pair-major
    /// (pairs × D); `None` where an engine does not accumulate it (the GPU's device sums).
    pub cross: Option<Vec<f64>>,
    pub stats: StatSums,
    dof: usize,
    /// The steps (a, b) of `cross`'s time pairs.
    pairs: Vec<(usize, usize)>,
}

impl ChunkAccum {
    pub fn new(steps: usize, dof: usize) -> Self {
        let pairs = corr::CorrGrid::new(steps).pairs;
        Self {
            kept: 0,
            diverged: 0,
            sum: vec![0.0; steps * dof],
            sumsq: vec![0.0; steps * dof],
            cross: Some(vec![0.0; pairs.len() * dof]),
            stats: StatSums::default(),
            dof,
            pairs,
        }
    }

    /// Adds one finished rollout: `deviations` are its `q_ki − μ_ki` (T × D).
    /// A diverged rollout only counts as diverged.
    pub fn add_rollout(&mut self, deviations: &[f64], diverged: bool, stats: &StatSums) {
        if diverged {
            self.diverged += 1;
            return;
        }
        self.kept += 1;
        for ((s, q), &x) in self.sum.iter_mut().zip(self.sumsq.iter_mut()).zip(deviations) {
            *s += x;
            *q += x * x;
        }
        if let Some(cross) = &mut self.cross {
            let dof = self.dof;
            for (p, &(a, b)) in self.pairs.iter().enumerate() {
                for i in 0..dof {
                    cross[p * dof + i] += deviations[a * dof + i] * deviations[b * dof + i];
                }
            }
        }
        self.stats.add(stats);
    }

    fn fold(&mut self, o: &ChunkAccum) {
        self.kept += o.kept;
        self.diverged += o.diverged;
        for (a, b) in self.sum.iter_mut().zip(&o.sum) {
            *a += b;
        }
        for (a, b) in self.sumsq.iter_mut().zip(&o.sumsq) {
            *a += b;
        }
        self.cross = match (self.cross.take(), &o.cross) {
            (Some(mut a), Some(b)) => {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                Some(a)
            }
            _ => None,
        };
        self.stats.add(&o.stats);
    }
}

/// Chunked accumulation over a whole run (see the module docs).
#[derive(Clone, Debug)]
pub struct Moments {
    steps: usize,
    dof: usize,
    folded: ChunkAccum,
    /// Index of `open[0]`.
    first_open: usize,
    open: Vec<ChunkAccum>,
}

impl Moments {
    pub fn new(steps: usize, dof: usize) -> Self {
        Self { steps, dof, folded: ChunkAccum::new(steps, dof), first_open: 0, open: Vec::new() }
    }

    /// The accumulators of the chunks touched by rollouts `first..end` (in chunk order) and
    /// the index of the first of them. Rollouts must arrive in increasing batches.
    pub fn chunks_mut(&mut self, first: usize, end: usize) -> (usize, &mut [ChunkAccum]) {
        let (c0, c1) = (first / CHUNK, (end - 1) / CHUNK);
        debug_assert!(c0 >= self.first_open, "batches must arrive in rollout order");
        while self.first_open + self.open.len() <= c1 {
            self.open.push(ChunkAccum::new(self.steps, self.dof));
        }
        let lo = c0 - self.first_open;
        (c0, &mut self.open[lo..=c1 - self.first_open])
    }

    /// Folds every chunk that lies entirely below `done` rollouts, in chunk order.
    pub fn fold_completed(&mut self, done: usize) {
        while !self.open.is_empty() && (self.first_open + 1) * CHUNK <= done {
            let c = self.open.remove(0);
            self.folded.fold(&c);
            self.first_open += 1;
        }
    }

    /// Adds totals reduced elsewhere (the GPU engine sums on the device, see
    /// `engine::gpu`) straight to the run total.
    pub fn add_totals(&mut self, acc: &ChunkAccum) {
        self.folded.fold(acc);
    }

    /// The total over all rollouts.
    pub fn finish(mut self) -> ChunkAccum {
        for c in std::mem::take(&mut self.open) {
            self.folded.fold(&c);
        }
        self.folded
    }
}

/// Distribution metrics of one run (docs/math.md §9) plus the reproduced moments for figures.
/// Each scalar has its row in [`registry::METRICS`].
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct RunMetrics {
    /// Mean over steps and joints of `√((m − μ)² + (s − σ)²) / σ̄_i`; `None` if < 2 rollouts kept.
    pub dist_error: Option<f64>,
    /// Max of the same over steps and joints.
    pub dist_error_max: Option<f64>,
    pub diverged_fraction: f64,
    pub rollouts: u64,
    pub diverged: u64,
    pub pd_share: Option<f64>,
    pub clipped: Option<f64>,
    pub pred_err_ydot: Option<f64>,
    #[serde(rename = "pred_err_B")]
    pub pred_err_b: Option<f64>,
    pub pred_err_h: Option<f64>,
    /// Mean |ρ_rollouts − ρ_ProMP| of each joint's position over the time pairs of
    /// [`corr::CorrGrid`]; `None` on the GPU (no cross sums) or with < 3 rollouts kept.
    pub corr_error: Option<f64>,
    /// The calibrated test of `dist_error`: the share of null replicates ≥ it.
    pub p_value: Option<f64>,
    /// The same for `corr_error`.
    pub corr_p_value: Option<f64>,
    /// The null distributions' quantiles (docs/verdict.md).
    pub null: Option<NullReport>,
    /// Compliance (`control.push`): mean over rollouts of the peak position deviation from
    /// the same rollout unpushed, rad.
    pub push_deflection: Option<f64>,
    /// Reproduced position mean and standard deviation (T × D), for the figure.
    #[serde(skip)]
    pub mean: Vec<Vec<f64>>,
    #[serde(skip)]
    pub std: Vec<Vec<f64>>,
}

/// The quantiles of the null distributions a run was tested against.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct NullReport {
    pub replicates: usize,
    /// Kept rollouts per replicate (the run's).
    pub rollouts: usize,
    pub dist_error: Quantiles,
    pub corr_error: Option<Quantiles>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Quantiles {
    pub q95: f64,
    pub q99: f64,
}

impl RunMetrics {
    /// The metrics that the step statistics and the divergence alone give (`stats` summed
    /// over the steps of `rollouts` rollouts of which `diverged` diverged): a batch's point
    /// of the learning curve, which has the metrics of [`registry::CURVE`]; the rest is
    /// `None`, and [`run_metrics`] adds it for a whole run.
    pub fn of_steps(stats: &StatSums, rollouts: u64, diverged: u64) -> Self {
        RunMetrics {
            dist_error: None,
            dist_error_max: None,
            diverged_fraction: if rollouts > 0 { diverged as f64 / rollouts as f64 } else { 0.0 },
            rollouts,
            diverged,
            pd_share: stats.pd_share_mean(),
            clipped: stats.clipped_mean(),
            pred_err_ydot: stats.pred_ydot_mean(),
            pred_err_b: stats.pred_b_mean(),
            pred_err_h: stats.pred_h_mean(),
            corr_error: None,
            p_value: None,
            corr_p_value: None,
            null: None,
            push_deflection: None,
            mean: Vec::new(),
            std: Vec::new(),
        }
    }

    /// Adds the calibrated tests of `dist_error` and `corr_error` against `null`.
    pub fn attach_null(&mut self, null: &null::NullDistribution, replicates: usize) {
        let quant = |t: null::NullTest| Quantiles { q95: t.q95, q99: t.q99 };
        let Some(d) = self.dist_error else { return };
        let dist = null.test_dist(d);
        let corr = self.corr_error.and_then(|c| null.test_corr(c));
        self.p_value = Some(dist.p_value);
        self.corr_p_value = corr.map(|t| t.p_value);
        self.null = Some(NullReport {
            replicates,
            rollouts: null.rollouts,
            dist_error: quant(dist),
            corr_error: corr.map(quant),
        });
    }
}

/// Largest `diverged_fraction` of a run that meets the thesis-era criterion (docs/verdict.md).
pub const REPRODUCE_MAX_DIVERGED: f64 = 0.02;
/// Largest excess of `dist_error` over the baseline's for a run that `reproduces_thesis`
/// (the thesis-era criterion, docs/math.md §9).
pub const THESIS_MARGIN: f64 = 0.15;

/// A reproduction verdict: always a boolean; `reason` says why when it is `false`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    pub reproduces: bool,
    pub reason: Option<String>,
}

impl Verdict {
    fn no(reason: String) -> Self {
        Self { reproduces: false, reason: Some(reason) }
    }
}

/// `reproduces` (docs/verdict.md) of a run: at least 2 rollouts kept,
/// `diverged_fraction ≤ max_diverged`, the calibrated test's `p_value ≥ p_min`, with
/// `corr_required` (the plan law) also `corr_p_value ≥ p_min` (the other laws cannot
/// reproduce the correlation across time: reported, not required), the model's accuracy ([`model_accurate`], for a learned
/// forward model) and the correction effort `pd_share ≤ max_pd_share`, `clipped ≤
/// max_clipped` (each where the action is on).
pub fn verdict(run: &RunMetrics, t: &crate::config::VerdictConfig, corr_required: bool) -> Verdict {
    let kept = run.rollouts - run.diverged;
    let (Some(d), Some(p)) = (run.dist_error, run.p_value) else {
        return Verdict::no(format!("{kept} of {} rollouts kept: no dist_error", run.rollouts));
    };
    if run.diverged_fraction > t.max_diverged {
        return Verdict::no(format!("diverged_fraction {:.3} > {}", run.diverged_fraction, t.max_diverged));
    }
    if p < t.p_min {
        let q99 = run.null.map_or(f64::NAN, |n| n.dist_error.q99);
        return Verdict::no(format!("dist_error {d:.3}: p = {p:.3} < {} (null q99 {q99:.3})", t.p_min));
    }
    if corr_required {
        match (run.corr_error, run.corr_p_value) {
            (Some(c), Some(cp)) if cp < t.p_min => {
                let q99 = run.null.and_then(|n| n.corr_error).map_or(f64::NAN, |q| q.q99);
                return Verdict::no(format!("corr_error {c:.3}: p = {cp:.3} < {} (null q99 {q99:.3})", t.p_min));
            }
            (Some(_), Some(_)) => {}
            _ => return Verdict::no(format!("{kept} of {} rollouts kept: no corr_error", run.rollouts)),
        }
    }
    if let Some(v) = model_accurate(run, t).filter(|v| !v.reproduces) {
        return v;
    }
    if let Some(share) = run.pd_share.filter(|&s| s > t.max_pd_share) {
        return Verdict::no(format!(
            "pd_share {share:.3} > {}: the PD backup, not the model, controls",
            t.max_pd_share
        ));
    }
    if let Some(c) = run.clipped.filter(|&c| c > t.max_clipped) {
        return Verdict::no(format!("clipped {c:.3} > {}: the rate limit, not the model, controls", t.max_clipped));
    }
    Verdict { reproduces: true, reason: None }
}

/// `model_accurate` (docs/verdict.md): the learned model's `pred_err_B ≤ max_pred_err_B` and
/// `pred_err_h ≤ max_pred_err_h` along the executed states, against the true system's
/// linearisation; `None` where they are not measured (the analytic model, the GP).
pub fn model_accurate(run: &RunMetrics, t: &crate::config::VerdictConfig) -> Option<Verdict> {
    let (b, h) = (run.pred_err_b?, run.pred_err_h?);
    Some(if b > t.max_pred_err_b {
        Verdict::no(format!("pred_err_B {b:.3} > {}: the model's B is not the system's", t.max_pred_err_b))
    } else if h > t.max_pred_err_h {
        Verdict::no(format!("pred_err_h {h:.3} > {}: the model's h is not the system's", t.max_pred_err_h))
    } else {
        Verdict { reproduces: true, reason: None }
    })
}

/// `reproduces_thesis`: whether `run` reproduces the learned distribution as well as `yardstick` (named `name`):
/// `diverged_fraction ≤ 0.02` and `dist_error ≤ yardstick.dist_error + margin`. `false` with
/// a reason when the run kept fewer than two rollouts, or when the yardstick itself diverged
/// (more than 0.02) or kept fewer than two.
pub fn thesis_verdict(run: &RunMetrics, yardstick: &RunMetrics, margin: f64, name: &str) -> Verdict {
    let kept = |m: &RunMetrics| m.rollouts - m.diverged;
    if yardstick.diverged_fraction > REPRODUCE_MAX_DIVERGED {
        return Verdict::no(format!(
            "the {name} itself diverged in {:.1} % of the rollouts",
            100.0 * yardstick.diverged_fraction
        ));
    }
    let Some(y) = yardstick.dist_error else {
        return Verdict::no(format!("the {name} kept {} rollouts: no dist_error", kept(yardstick)));
    };
    let Some(d) = run.dist_error else {
        return Verdict::no(format!("{} of {} rollouts kept: no dist_error", kept(run), run.rollouts));
    };
    if run.diverged_fraction > REPRODUCE_MAX_DIVERGED {
        return Verdict::no(format!("diverged_fraction {:.3} > {REPRODUCE_MAX_DIVERGED}", run.diverged_fraction));
    }
    if d > y + margin {
        return Verdict::no(format!("dist_error {d:.3} > {name} {y:.3} + {margin}"));
    }
    Verdict { reproduces: true, reason: None }
}

/// Metrics from the run totals against the learned position marginals `N(μ_ki, σ_ki²)`
/// (`mu`, `sigma`: T rows of D) and the ProMP's correlations on the run's
/// [`corr::CorrGrid`] (`promp_corr`); without the null tests ([`RunMetrics::attach_null`]).
pub fn run_metrics(acc: &ChunkAccum, mu: &[Vec<f64>], sigma: &[Vec<f64>], promp_corr: &[f64]) -> RunMetrics {
    let (steps, dof) = (mu.len(), mu[0].len());
    let n = acc.kept as f64;
    let total = acc.kept + acc.diverged;
    let mut mean = vec![vec![f64::NAN; dof]; steps];
    let mut std = vec![vec![f64::NAN; dof]; steps];
    let (mut err_sum, mut err_max) = (0.0, 0.0f64);
    let sigma_bar: Vec<f64> = (0..dof).map(|i| sigma.iter().map(|s| s[i]).sum::<f64>() / steps as f64).collect();
    for k in 0..steps {
        for i in 0..dof {
            let (s1, s2) = (acc.sum[k * dof + i], acc.sumsq[k * dof + i]);
            let m_dev = s1 / n;
            let var = if acc.kept > 1 { ((s2 - s1 * m_dev) / (n - 1.0)).max(0.0) } else { 0.0 };
            mean[k][i] = mu[k][i] + m_dev;
            std[k][i] = var.sqrt();
            let e = (m_dev * m_dev + (std[k][i] - sigma[k][i]).powi(2)).sqrt() / sigma_bar[i];
            err_sum += e;
            err_max = err_max.max(e);
        }
    }
    let ok = acc.kept >= 2;
    RunMetrics {
        dist_error: ok.then(|| err_sum / (steps * dof) as f64),
        dist_error_max: ok.then_some(err_max),
        corr_error: corr::rollout_correlations(acc, &corr::CorrGrid::new(steps), dof)
            .and_then(|rho| corr::corr_error(&rho, promp_corr)),
        mean,
        std,
        ..RunMetrics::of_steps(&acc.stats, total, acc.diverged)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dev(r: usize, steps: usize) -> Vec<f64> {
        (0..steps).map(|k| ((r * 31 + k * 7) % 13) as f64 * 0.1 - 0.6).collect()
    }

    /// The same rollouts give bit-identical totals for any batch split.
    #[test]
    fn totals_do_not_depend_on_batch_split() {
        let (steps, total) = (5, 300);
        let run = |batch: usize| {
            let mut m = Moments::new(steps, 1);
            let mut first = 0;
            while first < total {
                let end = (first + batch).min(total);
                let (c0, chunks) = m.chunks_mut(first, end);
                for r in first..end {
                    chunks[r / CHUNK - c0].add_rollout(&dev(r, steps), r % 17 == 0, &StatSums::default());
                }
                m.fold_completed(end);
                first = end;
            }
            m.finish()
        };
        let whole = run(total);
        for b in [1, 7, 64, 100] {
            assert_eq!(run(b), whole, "batch {b}");
        }
        assert_eq!(whole.kept + whole.diverged, total as u64);
    }

    #[test]
    fn perfect_reproduction_has_small_error() {
        // Rollouts ±σ around μ: mean μ, sample std slightly above σ.
        let steps = 3;
        let mut acc = ChunkAccum::new(steps, 1);
        for r in 0..1000 {
            let x = if r % 2 == 0 { 0.5 } else { -0.5 };
            acc.add_rollout(&vec![x; steps], false, &StatSums::default());
        }
        let mu = vec![vec![1.0]; steps];
        let sigma = vec![vec![0.5]; steps];
        let m = run_metrics(&acc, &mu, &sigma, &[]);
        assert!(m.dist_error.unwrap() < 1e-3, "{:?}", m.dist_error);
        assert_eq!(m.diverged_fraction, 0.0);
    }
}
