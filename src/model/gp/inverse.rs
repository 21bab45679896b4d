//! [`GpInverseDynamics`]: one GP per joint, `u_i = g_i([y; q̈])`, with a bounded reservoir of
//! samples for online use (policy in the module doc of [`super`]).

use rand::Rng as _;
use rayon::prelude::*;

use super::hyper::{GpHyper, HyperFit, SearchWatch, Tracker, Unwatched, best_of, draw_starts, search_watched};
use super::regression::{GpRegression, Standardisation, gather, hyper_subset};
use super::{GpConfig, GpError};
use crate::model::regression::{check_dof, check_samples};
use crate::model::{ModelError, Samples};
use crate::rng::PhiloxRng;
use crate::system::MAX_LINKS;

/// The learned inverse dynamics `u = g(y, q̈)` of a `D`-joint system.
///
/// Invariants: `joints.len() = D`, every joint conditions on the same `sample_count()` inputs
/// `[y; q̈]` (3D each) with the same input standardisation.
#[derive(Clone, Debug)]
pub struct GpInverseDynamics {
    dof: usize,
    cfg: GpConfig,
    /// Draws of the reservoir, the hyperparameter subsets and the restarts, in call order.
    rng: PhiloxRng,
    /// The conditioning set (reservoir): inputs `[y; q̈]`, `3D` per sample, sample-major.
    xs: Vec<f64>,
    /// Its targets `u`, `D` per sample.
    us: Vec<f64>,
    /// Samples offered so far (fit and every extension).
    seen: usize,
    /// Extensions since the last hyperparameter search.
    extensions: usize,
    joints: Vec<GpRegression>,
    /// The last search of each joint.
    fits: Vec<HyperFit>,
}

/// How a search starts: fresh (the neutral start plus `restarts` draws) or warm (the current
/// hyperparameters only).
enum Starts<'a> {
    Fresh,
    Warm(&'a [GpRegression]),
}

impl GpInverseDynamics {
    /// Learns `g` from `samples` (of `D = dof`), seeded by `seed`: reservoir of at most
    /// `cfg.max_samples`, standardisation, a hyperparameter search per joint on a random subset
    /// of `cfg.subset_per_dim · 3D`, conditioning on the whole reservoir.
    ///
    /// Errors: `UnsupportedDof`, `DimensionMismatch`, `NonFiniteSample` (index in `samples`),
    /// `Gp(InvalidConfig)`, `Gp(TooFewSamples)` below `3D + 2` samples, `Gp(NotPositiveDefinite)`.
    pub fn fit(dof: usize, samples: &Samples, cfg: &GpConfig, seed: u64) -> Result<Self, ModelError> {
        Self::fit_watched(dof, samples, cfg, seed, &Unwatched)
    }

    /// [`fit`](Self::fit), its hyperparameter search reported to `watch` (which can stop it:
    /// `Gp(Cancelled)`). The result does not depend on the watch.
    pub fn fit_watched(
        dof: usize,
        samples: &Samples,
        cfg: &GpConfig,
        seed: u64,
        watch: &dyn SearchWatch,
    ) -> Result<Self, ModelError> {
        check_dof(dof)?;
        cfg.validate()?;
        check_samples(dof, samples)?;
        let mut rng = PhiloxRng::new(seed);
        let (mut xs, mut us, mut seen) = (Vec::new(), Vec::new(), 0);
        offer(dof, cfg.max_samples, samples, &mut xs, &mut us, &mut seen, &mut rng);
        let (joints, fits) = search(dof, cfg, &xs, &us, &mut rng, Starts::Fresh, watch)?;
        Ok(Self { dof, cfg: cfg.clone(), rng, xs, us, seen, extensions: 0, joints, fits })
    }

    /// `u = g(y, q̈)`: `y` the state (2D, interleaved), `qdd` the desired accelerations (D),
    /// `u_out` the signal (D). `O(D · n · 3D)`, no allocation. Panics only on a length
    /// mismatch (a bug of the caller); a non-finite input gives a non-finite `u`.
    pub fn inverse(&self, y: &[f64], qdd: &[f64], u_out: &mut [f64]) {
        let d = self.dof;
        assert!(
            y.len() == 2 * d && qdd.len() == d && u_out.len() == d,
            "inverse of lengths ({}, {}, {}) on a model of D = {d}",
            y.len(),
            qdd.len(),
            u_out.len()
        );
        let mut x = [0.0; 3 * MAX_LINKS];
        x[..2 * d].copy_from_slice(y);
        x[2 * d..3 * d].copy_from_slice(qdd);
        for (u, gp) in u_out.iter_mut().zip(&self.joints) {
            *u = gp.predict(&x[..3 * d]);
        }
    }

    /// Like [`inverse`](Self::inverse), and the latent posterior variance of each `u_i`
    /// (N²·m², without the noise) into `var_out` (D). `O(D n²)`, allocates.
    pub fn inverse_with_variance(&self, y: &[f64], qdd: &[f64], u_out: &mut [f64], var_out: &mut [f64]) {
        self.inverse(y, qdd, u_out);
        let x: Vec<f64> = y.iter().chain(qdd).copied().collect();
        for (v, gp) in var_out.iter_mut().zip(&self.joints) {
            *v = gp.predict_with_variance(&x).1;
        }
    }

    /// Offers new samples to the reservoir and re-conditions every joint at its current
    /// hyperparameters and standardisation; on every `cfg.reoptimise_every`-th extension,
    /// re-standardises and re-searches instead, warm-started from the current hyperparameters.
    /// An empty `samples` is a no-op. All-or-nothing: on error the model is unchanged (error
    /// indices refer to positions in `samples`).
    pub fn extend(&mut self, samples: &Samples) -> Result<(), ModelError> {
        self.extend_watched(samples, &Unwatched)
    }

    /// [`Self::extend`], a re-search reported to `watch`, which may stop it
    /// ([`GpError::Cancelled`](super::GpError::Cancelled); the model is then unchanged).
    pub fn extend_watched(&mut self, samples: &Samples, watch: &dyn SearchWatch) -> Result<(), ModelError> {
        if samples.is_empty() {
            return Ok(());
        }
        check_samples(self.dof, samples)?;
        let (mut xs, mut us, mut seen, mut rng) = (self.xs.clone(), self.us.clone(), self.seen, self.rng.clone());
        let changed = offer(self.dof, self.cfg.max_samples, samples, &mut xs, &mut us, &mut seen, &mut rng);
        let extensions = self.extensions + 1;
        let (joints, fits, extensions) = if self.cfg.reoptimise_every > 0 && extensions >= self.cfg.reoptimise_every {
            let (joints, fits) = search(self.dof, &self.cfg, &xs, &us, &mut rng, Starts::Warm(&self.joints), watch)?;
            (joints, fits, 0)
        } else if changed {
            (condition(self.dof, &xs, &us, &self.joints)?, self.fits.clone(), extensions)
        } else {
            (std::mem::take(&mut self.joints), self.fits.clone(), extensions)
        };
        *self = Self { dof: self.dof, cfg: self.cfg.clone(), rng, xs, us, seen, extensions, joints, fits };
        Ok(())
    }

    /// Re-searches the hyperparameters of every joint now, from fresh starts as [`fit`](Self::fit)
    /// does, on the current reservoir. All-or-nothing.
    pub fn reoptimise(&mut self) -> Result<(), ModelError> {
        let mut rng = self.rng.clone();
        let (joints, fits) = search(self.dof, &self.cfg, &self.xs, &self.us, &mut rng, Starts::Fresh, &Unwatched)?;
        (self.rng, self.joints, self.fits, self.extensions) = (rng, joints, fits, 0);
        Ok(())
    }

    /// Degrees of freedom `D`.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Samples the joints condition on (`≤ max_samples`).
    pub fn sample_count(&self) -> usize {
        self.us.len() / self.dof
    }

    /// Samples offered so far (fit and extensions).
    pub fn samples_seen(&self) -> usize {
        self.seen
    }

    /// The GP of joint `i` (`< D`).
    pub fn joint(&self, i: usize) -> &GpRegression {
        &self.joints[i]
    }

    /// The last hyperparameter search of each joint (D).
    pub fn hyper_fits(&self) -> &[HyperFit] {
        &self.fits
    }

    pub fn config(&self) -> &GpConfig {
        &self.cfg
    }
}

/// Offers `samples` to the reservoir `(xs, us)` of capacity `cap` (Algorithm R: sample number
/// `t` of all offered replaces a uniform slot with probability `cap / (t + 1)`, so the reservoir
/// is a uniform sample of everything offered). Returns whether the reservoir changed.
pub(super) fn offer(
    dof: usize,
    cap: usize,
    samples: &Samples,
    xs: &mut Vec<f64>,
    us: &mut Vec<f64>,
    seen: &mut usize,
    rng: &mut PhiloxRng,
) -> bool {
    let d = 3 * dof;
    let mut row = [0.0; 3 * MAX_LINKS];
    let mut changed = false;
    for s in samples.iter() {
        row[..2 * dof].copy_from_slice(s.y);
        for i in 0..dof {
            row[2 * dof + i] = s.ydot[2 * i + 1];
        }
        let stored = us.len() / dof;
        let slot = if stored < cap { Some(stored) } else { Some(rng.random_range(0..=*seen)).filter(|&j| j < cap) };
        match slot {
            Some(j) if j == stored => {
                xs.extend_from_slice(&row[..d]);
                us.extend_from_slice(s.u);
            }
            Some(j) => {
                xs[j * d..(j + 1) * d].copy_from_slice(&row[..d]);
                us[j * dof..(j + 1) * dof].copy_from_slice(s.u);
            }
            None => {}
        }
        changed |= slot.is_some();
        *seen += 1;
    }
    changed
}

/// Targets of joint `i`: column `i` of `us` (n × D).
fn joint_targets(us: &[f64], dof: usize, i: usize) -> Vec<f64> {
    us.iter().skip(i).step_by(dof).copied().collect()
}

/// A hyperparameter search of every joint on one shared random subset of the reservoir, then
/// conditioning on the whole reservoir. Draws from `rng`: the subset, then (fresh starts) each
/// joint's starts in joint order. The (joint, start) searches run in parallel, reported to
/// `watch`.
fn search(
    dof: usize,
    cfg: &GpConfig,
    xs: &[f64],
    us: &[f64],
    rng: &mut PhiloxRng,
    starts: Starts,
    watch: &dyn SearchWatch,
) -> Result<(Vec<GpRegression>, Vec<HyperFit>), GpError> {
    let (d, n) = (3 * dof, us.len() / dof);
    if n < d + 2 {
        return Err(GpError::TooFewSamples { needed: d + 2, have: n });
    }
    let subset = hyper_subset(n, cfg.subset_per_dim * d, rng);
    let mut problems = Vec::with_capacity(dof);
    for i in 0..dof {
        let targets = joint_targets(us, dof, i);
        let standardisation = Standardisation::of(xs, &targets, d);
        let (sub_x, sub_y) = gather(xs, &targets, d, &subset);
        let (sub_x, sub_y) = standardisation.apply(&sub_x, &sub_y);
        let joint_starts: Vec<GpHyper> = match &starts {
            Starts::Fresh => draw_starts(d, cfg.restarts, &cfg.bounds, rng),
            Starts::Warm(joints) => vec![joints[i].hyper().clone()],
        };
        problems.push((standardisation, sub_x, sub_y, joint_starts));
    }
    let tasks: Vec<(usize, &GpHyper)> =
        problems.iter().enumerate().flat_map(|(i, p)| p.3.iter().map(move |s| (i, s))).collect();
    let mut results: Vec<Vec<Result<HyperFit, GpError>>> = (0..dof).map(|_| Vec::new()).collect();
    let tracker = Tracker::new(watch, dof, tasks.len());
    let outcomes: Vec<(usize, Result<HyperFit, GpError>)> = tasks
        .par_iter()
        .map(|&(i, start)| {
            let (x, y) = (&problems[i].1, &problems[i].2);
            let fit = search_watched(x, y, &cfg.bounds, start, cfg.max_iters, Some((&tracker, i)));
            tracker.finished();
            (i, fit)
        })
        .collect();
    for (i, r) in outcomes {
        results[i].push(r);
    }
    let fits = results.into_iter().map(best_of).collect::<Result<Vec<_>, _>>()?;
    let joints = problems
        .into_par_iter()
        .zip(&fits)
        .enumerate()
        .map(|(i, ((standardisation, ..), fit))| {
            GpRegression::condition(xs, &joint_targets(us, dof, i), d, standardisation, fit.hyper.clone())
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((joints, fits))
}

/// Every joint re-conditioned on `(xs, us)` at its current hyperparameters and standardisation.
fn condition(dof: usize, xs: &[f64], us: &[f64], joints: &[GpRegression]) -> Result<Vec<GpRegression>, GpError> {
    joints
        .par_iter()
        .enumerate()
        .map(|(i, gp)| {
            let targets = joint_targets(us, dof, i);
            GpRegression::condition(xs, &targets, 3 * dof, gp.standardisation().clone(), gp.hyper().clone())
        })
        .collect()
}
