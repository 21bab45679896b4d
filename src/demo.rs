//! Demonstrations (thesis §3.2): goal trajectories as cubic splines through noisy
//! via-points, tracked by a PD controller in the simulator; the recorded states and motor
//! signals are the demonstrations. CSV in and out (docs/math.md §1).

use crate::control::JointGains;
use crate::model::Samples;
use crate::rng::{Rng, Stream};
use crate::system::{Dynamics, System, rk4};
use std::fmt::Write as _;
use std::path::Path;

mod arrays;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DemoError {
    #[error("cannot read {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("demonstration CSV line {line}: {reason}")]
    Format { line: usize, reason: String },
    #[error("demonstration CSV line {line}, column {column}: value is not a finite number")]
    NonFinite { line: usize, column: String },
    #[error(
        "demonstration CSV line {line}, column {column}: {value:e} is beyond ±{max:e}, no state or torque of a movement (an outlier or a unit error?)"
    )]
    TooLarge { line: usize, column: String, value: f64, max: f64 },
    #[error("demonstration CSV has no data rows")]
    Empty,
    #[error("demonstration arrays: {reason}")]
    Arrays { reason: String },
    #[error(
        "demonstration {demo} is not finite, or beyond ±1e6, from step {step} on: the system diverges under its \
         tracking controller (check system.gravity, system.links, time.dt and demos.torque_noise), or the data holds an outlier"
    )]
    Diverged { demo: usize, step: usize },
}

/// One recorded movement.
#[derive(Clone, Debug, PartialEq)]
pub struct Demo {
    /// States `y_k` (T rows of 2D).
    pub states: Vec<Vec<f64>>,
    /// Motor signals `u_k` held over `[t_k, t_{k+1})` (T − 1 rows of D).
    pub controls: Vec<Vec<f64>>,
}

/// A set of demonstrations on a common time grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstrations {
    pub dof: usize,
    /// `t_k = k·dt`, T entries.
    pub times: Vec<f64>,
    pub demos: Vec<Demo>,
}

/// Settings of the demonstration generator.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoSpec<'a> {
    /// Nominal via-points, P rows of D values (rad), at times uniform on `[0, duration]`.
    pub via_points: &'a [Vec<f64>],
    /// Standard deviation (rad) of the noise added to each via-point, P values.
    pub via_noise: &'a [f64],
    /// PD tracking gains.
    pub gains: JointGains,
    /// Add the inverse-dynamics feedforward `M(q) q̈_ref + b(q, q̇)` to the PD
    /// ([`Dynamics::tracking_feedforward`]: the robot arms).
    pub feedforward: bool,
    /// Standard deviation of the white torque noise added to the tracking signal, N·m per
    /// joint (D values; zeros for noise-free tracking).
    pub torque_noise: Vec<f64>,
    /// Time grid `t_k`, T entries.
    pub times: &'a [f64],
    pub dt: f64,
    pub substeps: usize,
}

/// Preset via-points and via-point noise of `system`: (P rows of D values, P values).
///
/// The system's movement ([`Dynamics::via_points`]: on the pendulums a stroke out and back,
/// on the robots a reach from their start pose); the noise is largest mid-movement (thesis
/// §3.2: "varying variance").
pub fn preset_via_points(system: &System) -> (Vec<Vec<f64>>, Vec<f64>) {
    (system.via_points(), vec![0.05, 0.1, 0.15, 0.1, 0.05])
}

/// Preset PD tracking gains of demonstrations through the via-points `via`:
/// [`Dynamics::tracking_gains`] (by each joint's effective inertia along the movement; fixed
/// on the linear system).
pub fn tracking_gains(system: &System, dt: f64, via: &[Vec<f64>]) -> JointGains {
    let (q, qd) = system.tracking_gains(dt, via);
    JointGains { q, qd }
}

/// The effective inertia of each joint at home, `m_i = 1 / (M⁻¹)_ii` (kg·m²; for the
/// linear system `M⁻¹ = Bu`): the torque per rad/s² of joint i alone.
pub fn effective_inertia(system: &System) -> Vec<f64> {
    system.effective_inertia()
}

/// A cubic spline with zero end slopes (the movement starts and ends at rest).
#[derive(Clone, Debug)]
pub struct Spline {
    knots: Vec<f64>,
    values: Vec<f64>,
    /// Second derivatives at the knots.
    curvature: Vec<f64>,
}

impl Spline {
    /// Clamped spline through `(knots[j], values[j])`; knots strictly increasing, ≥ 2 of them.
    pub fn clamped(knots: &[f64], values: &[f64]) -> Self {
        let n = knots.len();
        // Tridiagonal system for the knot curvatures (Thomas algorithm), end slopes 0.
        let mut diag = vec![0.0; n];
        let mut upper = vec![0.0; n];
        let mut rhs = vec![0.0; n];
        let h: Vec<f64> = knots.windows(2).map(|w| w[1] - w[0]).collect();
        diag[0] = h[0] / 3.0;
        upper[0] = h[0] / 6.0;
        rhs[0] = (values[1] - values[0]) / h[0];
        for j in 1..n - 1 {
            diag[j] = (h[j - 1] + h[j]) / 3.0;
            upper[j] = h[j] / 6.0;
            rhs[j] = (values[j + 1] - values[j]) / h[j] - (values[j] - values[j - 1]) / h[j - 1];
        }
        diag[n - 1] = h[n - 2] / 3.0;
        rhs[n - 1] = -(values[n - 1] - values[n - 2]) / h[n - 2];
        let lower = |j: usize| h[j - 1] / 6.0;
        for j in 1..n {
            let m = lower(j) / diag[j - 1];
            diag[j] -= m * upper[j - 1];
            rhs[j] -= m * rhs[j - 1];
        }
        let mut curvature = vec![0.0; n];
        curvature[n - 1] = rhs[n - 1] / diag[n - 1];
        for j in (0..n - 1).rev() {
            curvature[j] = (rhs[j] - upper[j] * curvature[j + 1]) / diag[j];
        }
        Self { knots: knots.to_vec(), values: values.to_vec(), curvature }
    }

    /// Value and first derivative at `t` (clamped to the knot range).
    pub fn eval(&self, t: f64) -> (f64, f64) {
        let n = self.knots.len();
        let t = t.clamp(self.knots[0], self.knots[n - 1]);
        let j = match self.knots.iter().rposition(|&k| k <= t) {
            Some(j) if j >= n - 1 => n - 2,
            Some(j) => j,
            None => 0,
        };
        let h = self.knots[j + 1] - self.knots[j];
        let a = (self.knots[j + 1] - t) / h;
        let b = (t - self.knots[j]) / h;
        let (m0, m1) = (self.curvature[j], self.curvature[j + 1]);
        let (y0, y1) = (self.values[j], self.values[j + 1]);
        let value = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let slope = (y1 - y0) / h + (-(3.0 * a * a - 1.0) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        (value, slope)
    }

    /// Second derivative at `t` (clamped to the knot range; 0 outside it).
    pub fn curvature(&self, t: f64) -> f64 {
        let n = self.knots.len();
        if t < self.knots[0] || t > self.knots[n - 1] {
            return 0.0;
        }
        let j = self.knots.iter().rposition(|&k| k <= t).map_or(0, |j| j.min(n - 2));
        let h = self.knots[j + 1] - self.knots[j];
        let (a, b) = ((self.knots[j + 1] - t) / h, (t - self.knots[j]) / h);
        a * self.curvature[j] + b * self.curvature[j + 1]
    }
}

impl Demonstrations {
    /// Generates `n` demonstrations; demonstration `j` draws its via-point noise from
    /// `(seed, Stream::Demo, rollout = j, step = via-point, lane = joint)`.
    pub fn generate(system: &System, spec: &DemoSpec, n: usize, rng: Rng) -> Self {
        let d = system.dof();
        let p = spec.via_points.len();
        let duration = spec.times[spec.times.len() - 1];
        let knots: Vec<f64> = (0..p).map(|j| duration * j as f64 / (p - 1) as f64).collect();
        let mut demos = Vec::with_capacity(n);
        let mut z = vec![0.0; d];
        for j in 0..n {
            let mut noisy = vec![vec![0.0; p]; d];
            for (v, row) in spec.via_points.iter().enumerate() {
                rng.normals(Stream::Demo, j as u32, v as u32, &mut z);
                for i in 0..d {
                    noisy[i][v] = row[i] + spec.via_noise[v] * z[i];
                }
            }
            let splines: Vec<Spline> = noisy.iter().map(|vals| Spline::clamped(&knots, vals)).collect();
            demos.push(track(system, &splines, spec, |k, noise| rng.normals(Stream::DemoTorque, j as u32, k, noise)));
        }
        Self { dof: d, times: spec.times.to_vec(), demos }
    }

    pub fn steps(&self) -> usize {
        self.times.len()
    }

    /// The first demonstration and step whose state or motor signal is not finite or beyond
    /// [`crate::limits::MAX_MAGNITUDE`], as an error.
    pub fn check_finite(&self) -> Result<(), DemoError> {
        let fine = |v: &f64| v.abs() <= crate::limits::MAX_MAGNITUDE;
        for (j, demo) in self.demos.iter().enumerate() {
            let bad_state = demo.states.iter().position(|y| !y.iter().all(fine));
            let bad_control = demo.controls.iter().position(|u| !u.iter().all(fine));
            let step = match (bad_state, bad_control) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            if let Some(step) = step {
                return Err(DemoError::Diverged { demo: j, step });
            }
        }
        Ok(())
    }

    pub fn dt(&self) -> f64 {
        self.times[1] - self.times[0]
    }

    /// Positions of joint `i` of demonstration `j` over time.
    pub fn positions(&self, j: usize, i: usize) -> Vec<f64> {
        self.demos[j].states.iter().map(|y| y[2 * i]).collect()
    }

    /// Motor signal of joint `i` of demonstration `j` on all T steps (the last repeats).
    pub fn controls(&self, j: usize, i: usize) -> Vec<f64> {
        let c = &self.demos[j].controls;
        (0..self.steps()).map(|k| c[k.min(c.len() - 1)][i]).collect()
    }

    /// `signal(self, j, i)` of every demonstration j and joint i (N × D series): the
    /// trajectories a ProMP is fitted to ([`Self::positions`], [`Self::controls`]).
    pub fn paths(&self, signal: fn(&Self, usize, usize) -> Vec<f64>) -> Vec<Vec<Vec<f64>>> {
        (0..self.demos.len()).map(|j| (0..self.dof).map(|i| signal(self, j, i)).collect()).collect()
    }

    /// Regression samples `(y_k, u_k) → (y_{k+1} − y_k)/dt` of all demonstrations.
    pub fn samples(&self) -> Samples {
        self.samples_lagged(0)
    }

    /// [`Self::samples`] with each `[y_k; u_k]` labelled by the forward difference `lag`
    /// steps later, `(y_{k+lag+1} − y_{k+lag})/dt` (the GP's `model.gp.label`); the last
    /// `lag` steps of each demonstration have no label and are left out.
    pub fn samples_lagged(&self, lag: usize) -> Samples {
        let dt = self.dt();
        let per_demo = (self.steps() - 1).saturating_sub(lag);
        let mut out = Samples::with_capacity(self.dof, self.demos.len() * per_demo);
        let mut ydot = vec![0.0; 2 * self.dof];
        for demo in &self.demos {
            for k in 0..per_demo {
                let (y0, y1) = (&demo.states[k + lag], &demo.states[k + lag + 1]);
                for ((d, a), b) in ydot.iter_mut().zip(y0).zip(y1) {
                    *d = (b - a) / dt;
                }
                out.push(&demo.states[k], &demo.controls[k], &ydot);
            }
        }
        out
    }

    /// CSV `demo,t,q1,dq1,…,qD,dqD,u1,…,uD`; the last row of a demo has empty `u`.
    pub fn to_csv(&self) -> String {
        let d = self.dof;
        let mut s = format!("demo,t{}", crate::system::state_columns(d));
        for i in 1..=d {
            let _ = write!(s, ",u{i}");
        }
        s.push('\n');
        for (j, demo) in self.demos.iter().enumerate() {
            for (k, y) in demo.states.iter().enumerate() {
                let _ = write!(s, "{j},{}", self.times[k]);
                for v in y {
                    let _ = write!(s, ",{v}");
                }
                match demo.controls.get(k) {
                    Some(u) => u.iter().for_each(|v| {
                        let _ = write!(s, ",{v}");
                    }),
                    None => (0..d).for_each(|_| s.push(',')),
                }
                s.push('\n');
            }
        }
        s
    }

    pub fn read_csv(path: &Path) -> Result<Self, DemoError> {
        let text = crate::files::read_text(path)
            .map_err(|e| DemoError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        Self::parse_csv(&text)
    }

    /// Whether every demonstration has motor signals (a CSV may leave the `u` columns out).
    pub fn has_controls(&self) -> bool {
        self.demos.iter().all(|d| !d.controls.is_empty())
    }

    /// Parses the demonstration CSV (docs/math.md §1). Every demo must share one uniform time grid
    /// (any start time). The `dq` columns are optional: without them the velocities are
    /// derived from the positions by finite differences (central inside, one-sided at the
    /// ends, like `numpy.gradient`). The `u` columns are optional: without them the demos
    /// have no motor signals ([`Demonstrations::has_controls`]).
    pub fn parse_csv(text: &str) -> Result<Self, DemoError> {
        // A byte-order mark (spreadsheets write one) is not part of the header.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().ok_or(DemoError::Empty)?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let fmt = |line: usize, reason: String| DemoError::Format { line, reason };
        let indexed = |c: &str, p: &str| c.strip_prefix(p).is_some_and(|r| r.parse::<usize>().is_ok());
        let d = cols.iter().filter(|c| indexed(c, "q")).count();
        let has_dq = cols.iter().any(|c| indexed(c, "dq"));
        let has_u = cols.iter().any(|c| indexed(c, "u"));
        let mut expected = vec!["demo".to_string(), "t".to_string()];
        for i in 1..=d {
            expected.push(format!("q{i}"));
            if has_dq {
                expected.push(format!("dq{i}"));
            }
        }
        if has_u {
            expected.extend((1..=d).map(|i| format!("u{i}")));
        }
        if d == 0 || cols != expected {
            let want = if d == 0 { "demo,t,q1,dq1,…,u1,… (dq and u optional)".into() } else { expected.join(",") };
            return Err(fmt(1, format!("header must be {want}")));
        }
        let width = if has_dq { 2 * d } else { d };
        let mut demos: Vec<Demo> = Vec::new();
        let mut times: Vec<Vec<f64>> = Vec::new();
        // The line of each time, for errors.
        let mut time_lines: Vec<Vec<usize>> = Vec::new();
        let mut ids: Vec<String> = Vec::new();
        let mut open_last = false;
        for (idx, line) in lines {
            let ln = idx + 1;
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != cols.len() {
                return Err(fmt(ln, format!("expected {} fields, got {}", cols.len(), fields.len())));
            }
            let num = |c: usize| -> Result<f64, DemoError> {
                let v: f64 = fields[c]
                    .parse()
                    .map_err(|_| fmt(ln, format!("column {}: not a number: {:?}", cols[c], fields[c])))?;
                let max = crate::limits::MAX_MAGNITUDE;
                match v {
                    v if !v.is_finite() => Err(DemoError::NonFinite { line: ln, column: cols[c].to_string() }),
                    // Times are any (epoch seconds too); states and torques are bounded.
                    v if c >= 2 && v.abs() > max => {
                        Err(DemoError::TooLarge { line: ln, column: cols[c].to_string(), value: v, max })
                    }
                    v => Ok(v),
                }
            };
            if ids.last().map(String::as_str) != Some(fields[0]) {
                if ids.iter().any(|id| id == fields[0]) {
                    return Err(fmt(ln, format!("rows of demo {} are not contiguous", fields[0])));
                }
                ids.push(fields[0].to_string());
                demos.push(Demo { states: Vec::new(), controls: Vec::new() });
                times.push(Vec::new());
                time_lines.push(Vec::new());
                open_last = false;
            } else if open_last {
                return Err(fmt(ln, "only the last row of a demo may have empty u".into()));
            }
            let demo = demos.last_mut().ok_or(DemoError::Empty)?;
            times.last_mut().ok_or(DemoError::Empty)?.push(num(1)?);
            time_lines.last_mut().ok_or(DemoError::Empty)?.push(ln);
            demo.states.push((0..width).map(|c| num(2 + c)).collect::<Result<_, _>>()?);
            if has_u {
                let u_cols = 2 + width..2 + width + d;
                if fields[u_cols.clone()].iter().all(|f| f.is_empty()) {
                    open_last = true;
                } else {
                    demo.controls.push(u_cols.map(num).collect::<Result<_, _>>()?);
                }
            }
        }
        if demos.is_empty() {
            return Err(DemoError::Empty);
        }
        let grid = times[0].clone();
        if grid.len() < 2 {
            return Err(fmt(2, "a demo needs at least 2 time steps".into()));
        }
        if grid.len() > crate::limits::MAX_STEPS {
            let max = crate::limits::MAX_STEPS;
            return Err(fmt(2, format!("a demo of {} time steps is more than the {max} a run may have", grid.len())));
        }
        let dt = grid[1] - grid[0];
        // Times as f64 hold about 16 digits: at t = 1.7e9 s (epoch seconds) a step of 0.01 s
        // is only resolved to ~2e-7 s, which the tolerance must allow.
        let resolution = 4.0 * f64::EPSILON * grid.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        let tol = 1e-9 * dt.abs().max(1.0) + resolution;
        // Every time is finite (checked as read).
        let bad_step = grid.windows(2).position(|w| ((w[1] - w[0]) - dt).abs() > tol);
        if dt.is_nan() || dt <= 0.0 || bad_step.is_some() {
            let k = if dt.is_nan() || dt <= 0.0 { 0 } else { bad_step.unwrap_or(0) };
            let (a, b) = (grid[k], grid[k + 1]);
            return Err(fmt(
                time_lines[0][k + 1],
                format!(
                    "t = {b} after t = {a}: times must be uniformly spaced (dt = {dt} from the first two) and increasing"
                ),
            ));
        }
        for (j, (t, demo)) in times.iter().zip(demos.iter_mut()).enumerate() {
            if t.len() != grid.len() || t.iter().zip(&grid).any(|(a, b)| (a - b).abs() > 1e-9 * dt + resolution) {
                let k = t.iter().zip(&grid).position(|(a, b)| (a - b).abs() > 1e-9 * dt + resolution);
                let line = k.map_or(*time_lines[j].last().unwrap_or(&1), |k| time_lines[j][k]);
                return Err(fmt(line, format!("demo {} does not share the time grid of demo {}", ids[j], ids[0])));
            }
            if !has_dq {
                demo.states = with_velocities(&demo.states, dt);
            }
            if has_u {
                // `u` on the last row "is empty or repeats": keep T − 1 controls.
                demo.controls.truncate(grid.len() - 1);
                if demo.controls.len() != grid.len() - 1 {
                    return Err(fmt(1, format!("demo {} lacks motor signals", ids[j])));
                }
            }
        }
        // Times so far from 0 that f64 does not resolve their step to 1e-9 of it (epoch
        // seconds) carry that rounding into every step: the run's grid is relative
        // (`userdata::check_demos`), so they are taken from the first time, at the mean step.
        // Other times are kept as they are (`fit` writes its centres at them).
        let span = grid[grid.len() - 1] - grid[0];
        let grid = if resolution > 1e-9 * dt {
            let dt = span / (grid.len() - 1) as f64;
            (0..grid.len()).map(|k| k as f64 * dt).collect()
        } else {
            grid
        };
        Ok(Self { dof: d, times: grid, demos })
    }
}

/// States `[q1, q̇1, …]` from positions `[q1, …]` (T ≥ 2 rows): `q̇` by central differences
/// inside and one-sided differences at the two ends.
fn with_velocities(positions: &[Vec<f64>], dt: f64) -> Vec<Vec<f64>> {
    let t = positions.len();
    (0..t)
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(t - 1));
            let span = (b - a) as f64 * dt;
            positions[k]
                .iter()
                .enumerate()
                .flat_map(|(i, &q)| [q, (positions[b][i] - positions[a][i]) / span])
                .collect()
        })
        .collect()
}

/// PD tracking of the goal splines from rest at their start (with `spec.feedforward` plus
/// `M(q) q̈_ref + b(q, q̇)` at the step's start, held over it as the PD is), plus
/// `spec.torque_noise` times the standard normals `normals(k, ·)` writes for step k.
fn track(system: &System, splines: &[Spline], spec: &DemoSpec, normals: impl Fn(u32, &mut [f64])) -> Demo {
    let d = splines.len();
    let t_len = spec.times.len();
    let mut y: Vec<f64> = splines.iter().flat_map(|s| [s.eval(0.0).0, 0.0]).collect();
    let mut states = Vec::with_capacity(t_len);
    let mut controls = Vec::with_capacity(t_len - 1);
    let mut u = vec![0.0; d];
    let mut z = vec![0.0; d];
    // q̈_ref − q̈(u = 0) of the feedforward, per step.
    let mut accel = vec![0.0; d];
    let noisy = spec.torque_noise.iter().any(|&s| s > 0.0);
    states.push(y.clone());
    for (k, &t) in spec.times[..t_len - 1].iter().enumerate() {
        if noisy {
            normals(k as u32, &mut z);
        }
        for (i, s) in splines.iter().enumerate() {
            let (q_ref, qd_ref) = s.eval(t);
            u[i] = spec.gains.q[i] * (q_ref - y[2 * i]) + spec.gains.qd[i] * (qd_ref - y[2 * i + 1]);
            if noisy {
                u[i] += spec.torque_noise[i] * z[i];
            }
        }
        if spec.feedforward {
            // M q̈_ref + b = M (q̈_ref − q̈(u = 0)): `drift` is −M⁻¹ b.
            let terms = system.mass_terms(&y);
            for (j, a) in accel.iter_mut().enumerate() {
                *a = splines[j].curvature(t) - terms.drift[j];
            }
            for (i, ui) in u.iter_mut().enumerate() {
                *ui += (0..d).map(|j| terms.mass[i][j] * accel[j]).sum::<f64>();
            }
        }
        rk4(system, &mut y, &u, spec.dt, spec.substeps);
        controls.push(u.clone());
        states.push(y.clone());
    }
    Demo { states, controls }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::LinearSystem;

    #[test]
    fn spline_interpolates_with_zero_end_slopes() {
        let knots = [0.0, 0.75, 1.5, 2.25, 3.0];
        let vals = [0.1, 0.7, 1.0, 0.4, 0.2];
        let s = Spline::clamped(&knots, &vals);
        for (k, v) in knots.iter().zip(vals) {
            assert!((s.eval(*k).0 - v).abs() < 1e-12);
        }
        assert!(s.eval(0.0).1.abs() < 1e-12 && s.eval(3.0).1.abs() < 1e-12);
        // Slope is the derivative of the value.
        let (t, e) = (1.1, 1e-6);
        let fd = (s.eval(t + e).0 - s.eval(t - e).0) / (2.0 * e);
        assert!((fd - s.eval(t).1).abs() < 1e-7);
    }

    #[test]
    fn csv_round_trips() {
        let sys = System::Linear(LinearSystem::preset());
        let times: Vec<f64> = (0..31).map(|k| k as f64 * 0.01).collect();
        let via = vec![vec![0.0, 0.0], vec![0.5, -0.2], vec![0.1, 0.0]];
        let spec = DemoSpec {
            via_points: &via,
            via_noise: &[0.1, 0.1, 0.1],
            gains: JointGains::uniform(2, 50.0, 10.0),
            feedforward: false,
            times: &times,
            dt: 0.01,
            torque_noise: vec![0.0; 2],
            substeps: 10,
        };
        let demos = Demonstrations::generate(&sys, &spec, 3, Rng::new(4));
        let back = Demonstrations::parse_csv(&demos.to_csv()).unwrap();
        assert_eq!(back, demos);
        let samples = back.samples();
        assert_eq!((samples.dof(), samples.len()), (2, 3 * 30));
        let s = samples.get(30 + 4);
        let demo = &back.demos[1];
        assert_eq!((s.y, s.u), (&demo.states[4][..], &demo.controls[4][..]));
        for i in 0..4 {
            assert_eq!(s.ydot[i], (demo.states[5][i] - demo.states[4][i]) / back.dt());
        }
    }

    #[test]
    fn csv_errors_name_the_line() {
        let ok = "demo,t,q1,dq1,u1\n0,0,0,0,1\n0,0.01,0,0,\n";
        assert!(Demonstrations::parse_csv(ok).is_ok());
        let nan = "demo,t,q1,dq1,u1\n0,0,0,NaN,1\n0,0.01,0,0,\n";
        assert_eq!(Demonstrations::parse_csv(nan), Err(DemoError::NonFinite { line: 2, column: "dq1".into() }));
        let header = "demo,t,q1,dq2,u1\n0,0,0,0,1\n";
        assert!(matches!(Demonstrations::parse_csv(header), Err(DemoError::Format { line: 1, .. })));
        // A time error names the row where the grid breaks: a duplicated row (line 5), two
        // swapped rows (lines 4–5), a second demo's row off the first's grid (line 7).
        let rows = |id: usize, t: &[f64]| t.iter().map(|t| format!("{id},{t},0\n")).collect::<String>();
        let line = |text: &str| match Demonstrations::parse_csv(text) {
            Err(DemoError::Format { line, .. }) => line,
            other => panic!("{other:?}"),
        };
        assert_eq!(line(&format!("demo,t,q1\n{}", rows(0, &[0.0, 0.1, 0.2, 0.2, 0.3]))), 5);
        assert_eq!(line(&format!("demo,t,q1\n{}", rows(0, &[0.0, 0.1, 0.3, 0.2, 0.4]))), 4);
        assert_eq!(line(&format!("demo,t,q1\n{}{}", rows(0, &[0.0, 0.1, 0.2]), rows(1, &[0.0, 0.1, 0.25]))), 7);
        // Epoch seconds (t0 = 1.7e9 s, dt = 0.01 s): f64 resolves them to ~2e-7 s, enough.
        let epoch: Vec<f64> = (0..50).map(|k| 1.7e9 + 0.01 * k as f64).collect();
        let d = Demonstrations::parse_csv(&format!("demo,t,q1\n{}{}", rows(0, &epoch), rows(1, &epoch))).unwrap();
        assert!((d.dt() - 0.01).abs() < 1e-6 && d.demos.len() == 2, "{}", d.dt());
    }

    #[test]
    fn positions_only_csv_derives_velocities() {
        let d = Demonstrations::parse_csv("demo,t,q1\n0,5,0\n0,5.5,1\n0,6,4\n").unwrap();
        assert_eq!(d.demos[0].states, vec![vec![0.0, 2.0], vec![1.0, 4.0], vec![4.0, 6.0]]);
        assert!(!d.has_controls());
    }
}
