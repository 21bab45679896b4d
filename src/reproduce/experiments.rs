//! The experiments of the thesis' chapter 4 (and figure 5.1): which presets each runs, what
//! the thesis found, and the test of whether a measurement matches it.
//!
//! Every variant is a preset of `configs/` (compiled in), so `batch-eval --config
//! configs/<preset>.toml` runs the same experiment alone under the thesis' controller.

use super::{Arm, ArmResult, Match, Measured};
use crate::metrics::registry::{
    CLIPPED, DIST_ERROR, DIVERGED_FRACTION, PD_SHARE, PRED_ERR_B, PRED_ERR_H, PRED_ERR_YDOT,
};

/// The presets the experiments run, by name (`configs/<name>.toml`).
pub const PRESETS: &[(&str, &str)] = &[
    ("fig4.1-linear-basis-50", include_str!("../../configs/fig4.1-linear-basis-50.toml")),
    ("fig4.1-linear-basis-100", include_str!("../../configs/fig4.1-linear-basis-100.toml")),
    ("fig4.2-linear", include_str!("../../configs/fig4.2-linear.toml")),
    ("fig4.3-pendulum-5", include_str!("../../configs/fig4.3-pendulum-5.toml")),
    ("fig4.3-pendulum-50", include_str!("../../configs/fig4.3-pendulum-50.toml")),
    ("fig4.4-double-pendulum-200", include_str!("../../configs/fig4.4-double-pendulum-200.toml")),
    ("fig4.4-quad-pendulum-200", include_str!("../../configs/fig4.4-quad-pendulum-200.toml")),
    ("fig4.5-double-pendulum-pd", include_str!("../../configs/fig4.5-double-pendulum-pd.toml")),
    ("fig4.5-double-pendulum-pd-clip", include_str!("../../configs/fig4.5-double-pendulum-pd-clip.toml")),
    ("fig4.6-double-pendulum-online", include_str!("../../configs/fig4.6-double-pendulum-online.toml")),
    ("fig4.7-quad-pendulum-online", include_str!("../../configs/fig4.7-quad-pendulum-online.toml")),
    ("fig4.9-double-pendulum-gp", include_str!("../../configs/fig4.9-double-pendulum-gp.toml")),
    ("fig4.10-quad-pendulum-gp", include_str!("../../configs/fig4.10-quad-pendulum-gp.toml")),
    ("fig4.10-quad-pendulum-offline", include_str!("../../configs/fig4.10-quad-pendulum-offline.toml")),
    ("control-pd-only", include_str!("../../configs/control-pd-only.toml")),
    ("control-linear-double", include_str!("../../configs/control-linear-double.toml")),
    ("control-linear-quad", include_str!("../../configs/control-linear-quad.toml")),
    ("control-b-half", include_str!("../../configs/control-b-half.toml")),
    ("control-b-double", include_str!("../../configs/control-b-double.toml")),
    ("control-neighbours-8", include_str!("../../configs/control-neighbours-8.toml")),
    ("control-neighbours-1400", include_str!("../../configs/control-neighbours-1400.toml")),
    ("control-noise-free", include_str!("../../configs/control-noise-free.toml")),
    ("control-wrong-robot", include_str!("../../configs/control-wrong-robot.toml")),
];

/// One configuration of an experiment: a preset and its label in the report.
#[derive(Clone, Copy, Debug)]
pub struct Variant {
    pub label: &'static str,
    pub preset: &'static str,
}

/// What an experiment's figure shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FigureKind {
    /// Learned vs reproduced distributions per joint (thesis figures 4.1–4.5, 4.7, 4.9, 4.10).
    Distribution,
    /// Online learning curves, mean ± sd over demonstration sets (figures 4.6, 4.8).
    LearningCurve,
    /// Prediction errors of ẏ, B and h over online learning (figure 5.1).
    PredictionErrors,
}

/// How many runs an experiment takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Runs {
    /// Seeds 1..=`seeds`.
    Seeds,
    /// One run per demonstration set, seeds 1..=`curve_sets` (the thesis averaged ten).
    DemoSets,
}

/// One experiment of chapter 4.
pub struct Experiment {
    /// The thesis figure, e.g. `fig4.3`; also the SVG's name.
    pub id: &'static str,
    pub title: &'static str,
    /// What the thesis reports, with its numbers.
    pub thesis: &'static str,
    pub variants: &'static [Variant],
    pub figure: FigureKind,
    pub runs: Runs,
    /// Whether the measurement under one controller matches the thesis, and why.
    pub judge: fn(&Measured, Arm) -> (Match, String),
}

const fn v(label: &'static str, preset: &'static str) -> Variant {
    Variant { label, preset }
}

/// Every experiment, in the thesis' order.
pub const EXPERIMENTS: &[Experiment] = &[
    Experiment {
        id: "fig4.1",
        title: "ProMP basis: linear system, 5 demos, analytic model, M = 50 / h = 0.2 against M = 100 / h = 0.1",
        thesis: "the two bases learn the same distribution, but the analytic model reproduces them differently",
        variants: &[v("M = 50, h = 0.2", "fig4.1-linear-basis-50"), v("M = 100, h = 0.1", "fig4.1-linear-basis-100")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_basis,
    },
    Experiment {
        id: "fig4.2",
        title: "Linear system, 5 demos, global linear regression, offline",
        thesis: "reproduces the learned distribution",
        variants: &[v("global LR", "fig4.2-linear")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_reproduces,
    },
    Experiment {
        id: "fig4.3",
        title: "Pendulum, weighted LR, offline, no corrections: 5 against 50 demos",
        thesis: "5 demos: unreliable, 12 of 200 rollouts (6 %) leave the distribution; 50 demos: reliable",
        variants: &[v("5 demos", "fig4.3-pendulum-5"), v("50 demos", "fig4.3-pendulum-50")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_pendulum,
    },
    Experiment {
        id: "fig4.4",
        title: "Double and quad pendulum, 200 demos, weighted LR, offline, no corrections",
        thesis: "neither reproduces: the double pendulum similar but jerky, the quad pendulum not even close \
                 (unstable signals in the last steps)",
        variants: &[
            v("double, 200 demos", "fig4.4-double-pendulum-200"),
            v("quad, 200 demos", "fig4.4-quad-pendulum-200"),
        ],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_many_demos,
    },
    Experiment {
        id: "fig4.5",
        title: "Double pendulum, 5 demos, weighted LR, offline: PD only against PD + clipping",
        thesis: "PD only: a single huge signal can throw a rollout off for good; clipping prevents it, and \
                 with it the distribution is reproduced",
        variants: &[v("PD", "fig4.5-double-pendulum-pd"), v("PD + clip", "fig4.5-double-pendulum-pd-clip")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_clipping,
    },
    Experiment {
        id: "fig4.6",
        title: "Double pendulum, 5 demos, weighted LR + PD + clip, online: learning curves",
        thesis: "PD share and clipping follow the falling prediction error of ẏ; over all rollouts PD share \
                 0.0057, clipped 0.004 (chapter 5)",
        variants: &[v("online", "fig4.6-double-pendulum-online")],
        figure: FigureKind::LearningCurve,
        runs: Runs::DemoSets,
        judge: judge_learning,
    },
    Experiment {
        id: "fig4.7",
        title: "Quad pendulum, 10 demos, weighted LR + PD + clip, online",
        thesis: "reproduces the learned distribution (10 demos were needed)",
        variants: &[v("online", "fig4.7-quad-pendulum-online")],
        figure: FigureKind::Distribution,
        runs: Runs::DemoSets,
        judge: judge_reproduces,
    },
    Experiment {
        id: "fig4.8",
        title: "Quad pendulum, 10 demos, weighted LR + PD + clip, online: learning curves",
        thesis: "the same trends as on the double pendulum; over all rollouts PD share 0.0056, clipped 0.022 \
                 (chapter 5)",
        variants: &[v("online", "fig4.7-quad-pendulum-online")],
        figure: FigureKind::LearningCurve,
        runs: Runs::DemoSets,
        judge: judge_learning,
    },
    Experiment {
        id: "fig4.9",
        title: "Double pendulum, 5 demos, offline: GP inverse dynamics against weighted LR + PD + clip",
        thesis: "the GP does not reproduce the distribution, weighted LR + PD + clip does (PD share 0.0195, \
                 clipped 0.18)",
        variants: &[v("GP", "fig4.9-double-pendulum-gp"), v("weighted + PD + clip", "fig4.5-double-pendulum-pd-clip")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_gp,
    },
    Experiment {
        id: "fig4.10",
        title: "Quad pendulum, 10 demos, offline: GP inverse dynamics against weighted LR + PD + clip",
        thesis: "the GP does not reproduce the distribution, weighted LR + PD + clip does (PD share 0.0069, \
                 clipped 0.0377)",
        variants: &[v("GP", "fig4.10-quad-pendulum-gp"), v("weighted + PD + clip", "fig4.10-quad-pendulum-offline")],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_gp,
    },
    Experiment {
        id: "fig5.1",
        title: "Prediction errors of ẏ, B and h over online learning (double and quad pendulum)",
        thesis: "the error of ẏ falls while those of B and h stay flat or rise slightly",
        variants: &[v("double", "fig4.6-double-pendulum-online"), v("quad", "fig4.7-quad-pendulum-online")],
        figure: FigureKind::PredictionErrors,
        runs: Runs::DemoSets,
        judge: judge_prediction_errors,
    },
    Experiment {
        id: "controls",
        title: "Negative controls (not in the thesis): models that cannot control the robot",
        thesis: "(the project's requirement) none of them reproduces: PD only, global LR on the double and the \
                 quad pendulum, the weighted model with B̂ × 0.5 and × 2, with K = 8 and K = 1400 neighbours, \
                 learned from noise-free demonstrations, learned on another robot",
        variants: &[
            v("PD only", "control-pd-only"),
            v("global LR, double", "control-linear-double"),
            v("global LR, quad", "control-linear-quad"),
            v("weighted, B̂ × 0.5", "control-b-half"),
            v("weighted, B̂ × 2", "control-b-double"),
            v("weighted, K = 8", "control-neighbours-8"),
            v("weighted, K = 1400", "control-neighbours-1400"),
            v("noise-free demonstrations", "control-noise-free"),
            v("another robot's demonstrations", "control-wrong-robot"),
        ],
        figure: FigureKind::Distribution,
        runs: Runs::Seeds,
        judge: judge_controls,
    },
];

/// Every negative control fails on every run: the verdict discriminates.
fn judge_controls(m: &Measured, arm: Arm) -> (Match, String) {
    let arms: Vec<&ArmResult> = (0..m.variants.len()).map(|i| arm_of(m, arm, i)).collect();
    let held: Vec<bool> = arms.iter().map(|a| a.reproduces_count() == 0).collect();
    let parts: Vec<String> = m
        .variants
        .iter()
        .zip(&arms)
        .map(|(v, a)| format!("{}: {} (PD share {})", v.variant.label, a.counts(), a.stats.get(&PD_SHARE).short()))
        .collect();
    (verdict(&held), parts.join("; "))
}

/// The share of runs that reproduce (the discriminating verdict) that counts as reliable (4 of 5).
const RELIABLE: f64 = 0.8;
/// At most this share of runs that reproduce counts as a failure (1 of 5).
const FAILS: f64 = 0.2;
/// A curve falls when its mean over the last tenth of the batches is below this share of its
/// mean over the first tenth.
const FALLS: f64 = 0.8;

fn verdict(held: &[bool]) -> Match {
    let n = held.iter().filter(|&&h| h).count();
    if n == held.len() {
        Match::Yes
    } else if n == 0 {
        Match::No
    } else {
        Match::Partly
    }
}

fn arm_of(m: &Measured, arm: Arm, variant: usize) -> &ArmResult {
    let v = &m.variants[variant];
    if arm == Arm::Thesis { &v.thesis } else { &v.best }
}

fn judge_reproduces(m: &Measured, arm: Arm) -> (Match, String) {
    let a = arm_of(m, arm, 0);
    let rate = a.rate();
    (verdict(&[rate >= RELIABLE]), format!("{} (dist_error {})", a.counts(), a.dist()))
}

fn judge_basis(m: &Measured, arm: Arm) -> (Match, String) {
    let (a, b) = (arm_of(m, arm, 0), arm_of(m, arm, 1));
    // The distance between the two learned ProMPs, in the units of dist_error.
    let gaps: Vec<f64> = a
        .runs
        .iter()
        .zip(&b.runs)
        .map(|(x, y)| {
            let (x, y) = (&x.evaluation, &y.evaluation);
            marginal_gap((&x.learned_mean, &x.learned_std), (&y.learned_mean, &y.learned_std))
        })
        .collect();
    let gap = gaps.iter().sum::<f64>() / gaps.len().max(1) as f64;
    let (da, db) = (a.stats.get(&DIST_ERROR).mean, b.stats.get(&DIST_ERROR).mean);
    let same = gap < 0.05;
    let differs = (da - db).abs() > 0.05;
    (
        verdict(&[same, differs]),
        format!(
            "the two learned distributions differ by {gap:.3} (dist_error of one against the other); the \
             analytic model reproduces them at {} and {}",
            a.dist(),
            b.dist()
        ),
    )
}

/// Mean over steps and joints of `√((μa − μb)² + (σa − σb)²) / σ̄a_i`: the metric `dist_error`
/// with the second distribution in place of the rollouts (T × D each).
pub fn marginal_gap(a: (&[Vec<f64>], &[Vec<f64>]), b: (&[Vec<f64>], &[Vec<f64>])) -> f64 {
    let ((mu_a, sd_a), (mu_b, sd_b)) = (a, b);
    let (steps, dof) = (mu_a.len(), mu_a[0].len());
    let mut sum = 0.0;
    for i in 0..dof {
        let bar = sd_a.iter().map(|s| s[i]).sum::<f64>() / steps as f64;
        for k in 0..steps {
            sum += ((mu_a[k][i] - mu_b[k][i]).powi(2) + (sd_a[k][i] - sd_b[k][i]).powi(2)).sqrt() / bar;
        }
    }
    sum / (steps * dof) as f64
}

fn judge_pendulum(m: &Measured, arm: Arm) -> (Match, String) {
    let (few, many) = (arm_of(m, arm, 0), arm_of(m, arm, 1));
    let unreliable = few.stats.get(&DIVERGED_FRACTION).mean > 0.02 || few.rate() < RELIABLE;
    let reliable = many.rate() >= RELIABLE;
    (
        verdict(&[unreliable, reliable]),
        format!(
            "5 demos: {} diverged, {}; 50 demos: {} diverged, {} (dist_error {} against \
             the baseline's {})",
            few.stats.get(&DIVERGED_FRACTION).short(),
            few.counts(),
            many.stats.get(&DIVERGED_FRACTION).short(),
            many.counts(),
            many.dist(),
            many.stats.baseline.short()
        ),
    )
}

fn judge_many_demos(m: &Measured, arm: Arm) -> (Match, String) {
    let (double, quad) = (arm_of(m, arm, 0), arm_of(m, arm, 1));
    let quad_fails = quad.rate() <= FAILS;
    let double_closer = quad.stats.get(&DIVERGED_FRACTION).mean > double.stats.get(&DIVERGED_FRACTION).mean
        || quad.stats.get(&DIST_ERROR).mean.is_nan()
        || double.stats.get(&DIST_ERROR).mean < quad.stats.get(&DIST_ERROR).mean;
    let double_short = double.rate() < 1.0;
    (
        verdict(&[quad_fails, double_closer, double_short]),
        format!(
            "double: dist_error {}, {} diverged, {}; quad: {} diverged, {}",
            double.dist(),
            double.stats.get(&DIVERGED_FRACTION).short(),
            double.counts(),
            quad.stats.get(&DIVERGED_FRACTION).short(),
            quad.counts()
        ),
    )
}

fn judge_clipping(m: &Measured, arm: Arm) -> (Match, String) {
    let (pd, clip) = (arm_of(m, arm, 0), arm_of(m, arm, 1));
    let prevents = clip.stats.get(&DIVERGED_FRACTION).mean < pd.stats.get(&DIVERGED_FRACTION).mean;
    let reproduces = clip.rate() >= RELIABLE;
    (
        verdict(&[prevents, reproduces]),
        format!(
            "PD only: {} diverged, dist_error {}; PD + clip: {} diverged, dist_error {}, {}",
            pd.stats.get(&DIVERGED_FRACTION).short(),
            pd.dist(),
            clip.stats.get(&DIVERGED_FRACTION).short(),
            clip.dist(),
            clip.counts()
        ),
    )
}

fn judge_learning(m: &Measured, arm: Arm) -> (Match, String) {
    let a = arm_of(m, arm, 0);
    let c = &a.curve;
    let (ydot, pd, clip) = (c.falls(&PRED_ERR_YDOT), c.falls(&PD_SHARE), c.falls(&CLIPPED));
    let show = |r: Option<(f64, f64)>| r.map_or("–".to_string(), |(f, l)| format!("{f:.4} → {l:.4}"));
    (
        verdict(&[ydot.is_some_and(falls), pd.is_some_and(falls), clip.is_some_and(falls)]),
        format!(
            "first → last tenth of the batches: ẏ error {}, PD share {}, clipped {}; over all rollouts PD share \
             {}, clipped {}",
            show(ydot),
            show(pd),
            show(clip),
            a.stats.get(&PD_SHARE).short(),
            a.stats.get(&CLIPPED).short()
        ),
    )
}

fn falls((first, last): (f64, f64)) -> bool {
    last < FALLS * first
}

fn judge_gp(m: &Measured, arm: Arm) -> (Match, String) {
    let (gp, wlr) = (arm_of(m, arm, 0), arm_of(m, arm, 1));
    let gp_fails = gp.rate() <= FAILS;
    let wlr_reproduces = wlr.rate() >= RELIABLE;
    (
        verdict(&[gp_fails, wlr_reproduces]),
        format!(
            "GP: dist_error {}, {}; weighted + PD + clip: {}, {} (PD share {}, clipped {})",
            gp.dist(),
            gp.counts(),
            wlr.dist(),
            wlr.counts(),
            wlr.stats.get(&PD_SHARE).short(),
            wlr.stats.get(&CLIPPED).short()
        ),
    )
}

fn judge_prediction_errors(m: &Measured, arm: Arm) -> (Match, String) {
    let mut held = Vec::new();
    let mut why = Vec::new();
    for (i, label) in ["double", "quad"].into_iter().enumerate() {
        let c = &arm_of(m, arm, i).curve;
        let (y, b, h) = (c.falls(&PRED_ERR_YDOT), c.falls(&PRED_ERR_B), c.falls(&PRED_ERR_H));
        held.push(y.is_some_and(falls));
        // "flat or slightly rising": not falling by more than a tenth.
        held.push(b.is_some_and(|(f, l)| l >= 0.9 * f) && h.is_some_and(|(f, l)| l >= 0.9 * f));
        let show = |r: Option<(f64, f64)>| r.map_or("–".to_string(), |(f, l)| format!("{f:.3} → {l:.3}"));
        why.push(format!("{label}: ẏ {}, B {}, h {}", show(y), show(b), show(h)));
    }
    (verdict(&held), why.join("; "))
}
