//! One planned batch of the GPU engine: its groups of slots run in rollout order (on the host
//! path with double buffering, each in two halves), their outcomes booked, the diverged
//! rollouts' pre-divergence contributions removed, and the sums folded into the moments (see
//! the module docs of [`super`]).

use super::super::{BatchOutput, BatchRequest, EngineError, RolloutOutcome, Trajectory};
use super::buffers::{self, WG};
use super::device::GpuContext;
use super::group::{self, GroupJob, GroupOut};
use super::host::{self, HostInputs};
use super::run::RunState;
use crate::control::TimeTerms;
use crate::metrics::corr::CorrGrid;
use crate::metrics::{ChunkAccum, Moments};
use std::sync::atomic::AtomicU64;

/// A batch after its plan: the engine's run states (already fitted to it) and what every
/// group reads.
pub(super) struct Batch<'a> {
    pub ctx: &'a GpuContext,
    /// One run state, or two on the host path with double buffering (one per half).
    pub runs: &'a [RunState],
    pub terms: &'a TimeTerms<f32>,
    pub transfer_ns: &'a AtomicU64,
    /// What the host-model work reads; its `collect` is the request's.
    pub host: HostInputs<'a>,
    pub req: &'a BatchRequest,
    /// Every slot records its trajectory and the transitions are booked from them afterwards
    /// (the global linear model in-shader, with observed transitions).
    pub record_all: bool,
    /// Slots of one group (a multiple of [`WG`]).
    pub cap: usize,
}

/// What the groups of a batch produced, before the diverged rollouts are removed.
pub(super) struct Booked {
    /// Per step: Σ (q − μ) (D), then Σ (q − μ)² (D), over all slots, f64 in slot order.
    pub sums: Vec<f64>,
    pub out: BatchOutput,
    /// The rollouts that diverged after step 0, in rollout order.
    pub diverged: Vec<u32>,
    /// The kept rollouts' cross-time sums of `corr_error` (pair-major, pairs × D, f64 in
    /// slot order; [`ChunkAccum::cross`]).
    pub cross: Vec<f64>,
}

impl Batch<'_> {
    /// Floats of the per-step sums of one workgroup (`steps · 2D`).
    fn width(&self) -> usize {
        self.terms.steps * self.terms.n
    }

    /// Runs the slots `ids` on `run`, slots `0..nrec` recording, collecting samples if
    /// `collect`.
    fn group(&self, run: &RunState, ids: &[u32], nrec: usize, collect: bool) -> Result<GroupOut, EngineError> {
        group::run_group(&GroupJob {
            ctx: self.ctx,
            run,
            terms: self.terms,
            transfer_ns: self.transfer_ns,
            ids,
            nrec,
            host: HostInputs { collect, ..self.host },
        })
    }

    /// The size of the group that starts at rollout `start` and how many of its slots the
    /// request wants recorded: a whole group, or one that the trajectory buffer holds
    /// (`rec_cap` trajectories) while recorded rollouts are left, or every slot of it.
    fn group_size(&self, start: usize) -> (usize, usize) {
        let (rc, end) = (self.runs[0].shape.rec_cap, self.req.first + self.req.count);
        let rec_left = self.req.record_below.saturating_sub(start);
        let left = end - start;
        let size = if self.record_all {
            self.cap.min(if rc >= left { left } else { rc - rc % WG })
        } else if rec_left > 0 && rc > 0 {
            self.cap.min(rc.max(WG))
        } else {
            self.cap
        }
        .min(left);
        (size, rec_left.min(size).min(rc))
    }

    /// Runs one group (slots `ids`, the first `run_nrec` recording), in two halves stepped in
    /// parallel when there are two run states; returns each part's output with its slots.
    fn halves<'i>(&self, ids: &'i [u32], run_nrec: usize) -> Result<Vec<(GroupOut, &'i [u32])>, EngineError> {
        let collect = self.req.collect_samples;
        // The first half ends at a multiple of 64 slots, so that the workgroup partials are
        // those of the whole group.
        let half = if self.runs.len() == 2 { (ids.len() / 2).next_multiple_of(WG) } else { ids.len() };
        // A single slot has no second half (and an empty first one would have no slot to book).
        if half == 0 || half >= ids.len() {
            return Ok(vec![(self.group(&self.runs[0], ids, run_nrec, collect)?, ids)]);
        }
        let (a, b) = ids.split_at(half);
        let (ga, gb) = std::thread::scope(|scope| {
            let second = scope.spawn(|| self.group(&self.runs[1], b, run_nrec.saturating_sub(half), collect));
            let ga = self.group(&self.runs[0], a, run_nrec.min(half), collect);
            (ga, second.join())
        });
        let gb = gb.map_err(|_| EngineError::Gpu { reason: "a host-path thread panicked".into() })?;
        Ok(vec![(ga?, a), (gb?, b)])
    }

    /// Runs the request's rollouts group by group in rollout order, books their outcomes,
    /// trajectories and samples, and sums their workgroup partials; `progress` gets each
    /// group's size.
    pub fn run_groups(&self, progress: &(dyn Fn(u64) + Sync)) -> Result<Booked, EngineError> {
        let (d, w) = (self.terms.n / 2, self.width());
        let end = self.req.first + self.req.count;
        let pairs = CorrGrid::new(self.terms.steps).pairs.len();
        let mut booked =
            Booked { sums: vec![0.0; w], out: BatchOutput::new(d), diverged: Vec::new(), cross: vec![0.0; pairs * d] };
        let mut start = self.req.first;
        while start < end {
            let (size, nrec) = self.group_size(start);
            let ids: Vec<u32> = (start as u32..(start + size) as u32).collect();
            let run_nrec = if self.record_all { size } else { nrec };
            for (mut g, ids) in self.halves(&ids, run_nrec)? {
                if self.record_all {
                    (g.samples, g.pred) = host::observe_recorded(&self.host, &g.slots, &g.traj, self.terms.steps);
                }
                add_partials(&mut booked.sums, &g.partials[..ids.len().div_ceil(WG) * w]);
                let nrec = nrec.saturating_sub((ids[0] as usize) - start).min(ids.len());
                add_cross(self.terms, &g, ids.len(), &mut booked.cross);
                booked.diverged.extend(book_group(self.terms, g, ids, nrec, &mut booked.out));
            }
            progress(size as u64);
            start += size;
        }
        Ok(booked)
    }

    /// Subtracts from `sums` the pre-divergence contributions of the `diverged` rollouts,
    /// re-run bit-identically (see the module docs of [`super`]).
    pub fn remove_diverged(&self, sums: &mut [f64], diverged: &[u32]) -> Result<(), EngineError> {
        let w = self.width();
        for chunk in diverged.chunks(self.cap) {
            let g = self.group(&self.runs[0], chunk, 0, false)?;
            let mut total = vec![0.0f64; w];
            add_partials(&mut total, &g.partials[..chunk.len().div_ceil(WG) * w]);
            for (a, b) in sums.iter_mut().zip(&total) {
                *a -= b;
            }
        }
        Ok(())
    }
}

/// Adds the batch's per-step `sums` of the kept rollouts and the outcomes of `out` to
/// `moments`.
pub(super) fn fold(t: &TimeTerms<f32>, booked: &Booked, moments: &mut Moments) {
    let (d, steps) = (t.n / 2, t.steps);
    let (sums, out) = (&booked.sums, &booked.out);
    let mut acc = ChunkAccum::new(steps, d);
    acc.cross = Some(booked.cross.clone());
    for o in &out.outcomes {
        if o.diverged {
            acc.diverged += 1;
        } else {
            acc.kept += 1;
            acc.stats.add(&o.stats);
        }
    }
    for k in 0..steps {
        for i in 0..d {
            acc.sum[k * d + i] = sums[k * 2 * d + i];
            acc.sumsq[k * d + i] = sums[k * 2 * d + d + i];
        }
    }
    moments.add_totals(&acc);
}

/// Adds the cross-time products of the `count` slots of group `g` that never diverged to
/// `cross`, in slot order (the device keeps each slot's deviations at the grid's steps).
fn add_cross(t: &TimeTerms<f32>, g: &GroupOut, count: usize, cross: &mut [f64]) {
    let d = t.n / 2;
    let grid = CorrGrid::new(t.steps);
    for s in (0..count).filter(|&s| g.slots.alive(s)) {
        let dev = g.slots.grid_deviations(s);
        for (p, &(a, b)) in grid.index_pairs.iter().enumerate() {
            for i in 0..d {
                cross[p * d + i] += dev[a * d + i] as f64 * dev[b * d + i] as f64;
            }
        }
    }
}

/// Adds the workgroup partials `parts` (`w` floats per workgroup) to `sums`, in f64 and in
/// workgroup order.
fn add_partials(sums: &mut [f64], parts: &[f32]) {
    for group in parts.chunks_exact(sums.len()) {
        for (acc, &p) in sums.iter_mut().zip(group) {
            *acc += p as f64;
        }
    }
}

/// Appends the outcomes, the trajectories of slots `0..nrec` and the samples of group `g`
/// (slots `ids`) to `out`; returns the rollouts that diverged after step 0.
fn book_group(t: &TimeTerms<f32>, g: GroupOut, ids: &[u32], nrec: usize, out: &mut BatchOutput) -> Vec<u32> {
    let (n, d, steps) = (t.n, t.n / 2, t.steps);
    let mut diverged_ids = Vec::new();
    for (s, &id) in ids.iter().enumerate() {
        let div = g.slots.divergence(s);
        let diverged = !g.slots.alive(s);
        if diverged && div > 0 {
            diverged_ids.push(id);
        }
        let mut stats = g.pred[s];
        let (pd_share, clipped) = g.slots.shares(s);
        stats.pd_share = pd_share as f64;
        stats.clipped = clipped as f64;
        stats.control_steps = if diverged { div as u64 } else { (steps - 1) as u64 };
        out.outcomes.push(RolloutOutcome { diverged, stats });
        if s < nrec {
            let ts = buffers::traj_stride(steps, n, d);
            let tr = &g.traj[s * ts..(s + 1) * ts];
            out.trajectories.push(Trajectory {
                rollout: id as usize,
                states: tr[..steps * n].iter().map(|&v| v as f64).collect(),
                controls: tr[steps * n..].iter().map(|&v| v as f64).collect(),
                diverged,
            });
        }
    }
    for s in &g.samples {
        out.samples.append(s);
    }
    diverged_ids
}
