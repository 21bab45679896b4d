//! What a sweep derives from `runs.jsonl`: `results.csv` (one flat row per point: its keys,
//! then every scalar of its summary, `baseline.*` and `reference.*` flattened) and
//! `sweep.svg` (each metric against each varied key, mean ± sd over the other keys, with the
//! verdict's thresholds, and the share of the runs that reproduce).

use super::{Plan, Row, Shard, latest, runs, show_value};
use crate::Error;
use crate::config::VerdictConfig;
use crate::metrics::registry::{DIST_ERROR, DIVERGED_FRACTION, Metric, P_VALUE, PD_SHARE};
use crate::report::ReportError;
use crate::report::figure::{
    Swatch, TICKS, axis_label, fig_err, legend_height, legend_strip, tick_decimals, tick_text,
};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// The derived files of a sweep directory.
pub const RESULTS_CSV: &str = "results.csv";
pub const SWEEP_SVG: &str = "sweep.svg";

/// The rows of `plan`'s points (of `shard`) that `dir/runs.jsonl` holds, in plan order.
pub fn rows(plan: &Plan, dir: &Path, shard: Option<Shard>) -> Result<Vec<Row>, Error> {
    let mut latest = latest(runs::read(dir)?.0);
    Ok(plan
        .points
        .iter()
        .filter(|p| shard.is_none_or(|s| s.contains(p.index)))
        .filter_map(|p| latest.remove(&p.run_id))
        .collect())
}

/// Writes `results.csv` and `sweep.svg` of `plan`'s rows in `dir`.
pub fn write(plan: &Plan, dir: &Path, shard: Option<Shard>) -> Result<(), Error> {
    let rows = rows(plan, dir, shard)?;
    let keys = plan.grid.varied_keys();
    let files = vec![(RESULTS_CSV, csv(&keys, &rows)), (SWEEP_SVG, svg(&keys, &rows)?)];
    crate::files::write_staged(dir, &files)?;
    Ok(())
}

/// `summary`'s scalars as `(column, cell)`, nested objects prefixed (`baseline.dist_error`);
/// the config echo and lists are left out (the point's keys say what differs).
fn scalars(prefix: &str, summary: &serde_json::Value, out: &mut Vec<(String, String)>) {
    let Some(map) = summary.as_object() else { return };
    for (k, v) in map {
        let name = format!("{prefix}{k}");
        match v {
            _ if prefix.is_empty() && k == "config" => {}
            serde_json::Value::Object(_) => scalars(&format!("{name}."), v, out),
            serde_json::Value::Array(_) => {}
            serde_json::Value::Null => out.push((name, String::new())),
            serde_json::Value::String(s) => out.push((name, s.clone())),
            v => out.push((name, v.to_string())),
        }
    }
}

fn cell(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_string() }
}

/// One row per run: `index,run_id,status,<keys>,<summary scalars>,error`; the scalar
/// columns are every one any row has, in the order rows first show them.
pub fn csv(keys: &[&str], rows: &[Row]) -> String {
    let flat: Vec<Vec<(String, String)>> = rows
        .iter()
        .map(|r| {
            let mut out = Vec::new();
            if let Some(s) = &r.summary {
                scalars("", s, &mut out);
            }
            out
        })
        .collect();
    // Rows usually share one set of columns: a set keeps a 100 000-run sweep linear.
    let mut columns: Vec<&str> = Vec::new();
    let mut seen: std::collections::HashSet<&str> = keys.iter().copied().collect();
    for (name, _) in flat.iter().flatten() {
        // `seed` is both a key and a summary field: one column.
        if seen.insert(name.as_str()) {
            columns.push(name);
        }
    }
    let mut s = String::from("index,run_id,status");
    for k in keys.iter().chain(&columns) {
        s.push(',');
        s.push_str(&cell(k));
    }
    s.push_str(",error\n");
    for (r, f) in rows.iter().zip(&flat) {
        let f: std::collections::HashMap<&str, &str> = f.iter().map(|(n, v)| (n.as_str(), v.as_str())).collect();
        s.push_str(&format!("{},{},{}", r.index, r.run_id, if r.ok() { "ok" } else { "error" }));
        for k in keys {
            let v = r.point.get(*k).map(json_value_text).unwrap_or_default();
            s.push(',');
            s.push_str(&cell(&v));
        }
        for c in &columns {
            s.push(',');
            s.push_str(&cell(f.get(c).copied().unwrap_or("")));
        }
        s.push(',');
        s.push_str(&cell(r.error.as_deref().unwrap_or("")));
        s.push('\n');
    }
    s
}

/// A point's JSON value as the settings file would say it (`weighted`, `5`, `[1, 2]`).
fn json_value_text(v: &serde_json::Value) -> String {
    match toml::Value::try_from(v) {
        Ok(t) => show_value(&t),
        Err(_) => v.to_string(),
    }
}

/// Mean and sample sd (0 for one value).
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

/// The keys `sweep.svg` puts on its x axes: the varied keys but `seed` (the replicate the
/// figure averages over), or `seed` alone when nothing else varies.
fn axes<'a>(keys: &[&'a str]) -> Vec<&'a str> {
    let others: Vec<&str> = keys.iter().copied().filter(|k| *k != "seed").collect();
    if others.is_empty() { keys.to_vec() } else { others }
}

/// One panel per (metric, x key): the metric's mean ± sd over the finished runs at each
/// value of the key (the other keys averaged over), values in the grid's order, with the
/// verdict's threshold on it where it has one (read from the runs' own `[verdict]`), and a
/// last panel per key: the share of the runs that reproduce. One key: the panels two
/// across; more: one column per key. One legend heads the figure.
pub fn svg(keys: &[&str], rows: &[Row]) -> Result<String, ReportError> {
    let xs = axes(keys);
    let ok: Vec<&Row> = rows.iter().filter(|r| r.ok()).collect();
    let columns = xs.len().max(1);
    let panels = FIGURE.len() + 1;
    let (across, down, size) =
        if columns == 1 { (2, panels.div_ceil(2), (500, 300)) } else { (columns, panels, (420, 280)) };
    let width = size.0 * across as u32;
    let legend = legend();
    let legend_h = legend_height(&legend, width - 24, 16) + 8;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, legend_h + size.1 * down as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let (top, body) = root.split_vertically(legend_h);
        legend_strip(&top.margin(8, 0, 12, 12), &legend, 16)?;
        let grid = body.split_evenly((down, across));
        for m in 0..panels {
            for c in 0..columns {
                let key = xs.get(c).copied();
                let area = &grid[if columns == 1 { m } else { m * columns + c }];
                match FIGURE.get(m) {
                    Some(f) => panel(area, f, key, &ok)?,
                    None => share_panel(area, key, &ok)?,
                }
            }
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// The verdict's test of a metric (docs/verdict.md), drawn as a line on its panel.
enum Threshold {
    /// The run passes at or above `[verdict]`'s key of this name.
    Min(&'static str, fn(&VerdictConfig) -> f64),
    /// The run passes at or below it.
    Max(&'static str, fn(&VerdictConfig) -> f64),
    /// `dist_error`'s null q99 (`null.dist_error.q99`, per value of the key): a run there has
    /// p = 0.01 (the test is `p_value`'s, whose threshold is `p_min`).
    NullQ99,
}

/// A panel of `sweep.svg`: its metric, the verdict's test of it, its largest value (1 for a
/// p-value or a share), all non-negative.
struct Drawn {
    metric: &'static Metric,
    threshold: Threshold,
    max: Option<f64>,
}

impl Drawn {
    /// `v` within the metric's range `[0, max]` (an sd bar's ends).
    fn clip(&self, v: f64) -> f64 {
        self.max.map_or(v, |m| v.min(m)).max(0.0)
    }
}

/// The metric panels of `sweep.svg`.
const FIGURE: [Drawn; 4] = [
    Drawn { metric: &DIST_ERROR, threshold: Threshold::NullQ99, max: None },
    Drawn { metric: &P_VALUE, threshold: Threshold::Min("p_min", |v| v.p_min), max: Some(1.0) },
    Drawn { metric: &DIVERGED_FRACTION, threshold: Threshold::Max("max_diverged", |v| v.max_diverged), max: Some(1.0) },
    Drawn { metric: &PD_SHARE, threshold: Threshold::Max("max_pd_share", |v| v.max_pd_share), max: Some(1.0) },
];

/// Colours: the runs' means and sd bars, the verdict's thresholds, the null's q99, the
/// exact-model reference's share.
const RUNS: RGBColor = RGBColor(30, 70, 200);
const THRESHOLD: RGBColor = RGBColor(200, 30, 30);
const NULL: RGBColor = RGBColor(110, 110, 110);
const REFERENCE: RGBColor = RGBColor(20, 150, 50);

/// `sweep.svg`'s legend.
fn legend() -> Vec<(Swatch, String)> {
    vec![
        (
            Swatch::Bar(RUNS),
            "mean over the runs at each value, bar: ± 1 sd of those runs (clipped to 0…1 or ≥ 0)".into(),
        ),
        (Swatch::Line(THRESHOLD, 2, true), "the verdict's threshold ([verdict] key = value; pass side ≤ or ≥)".into()),
        (Swatch::Line(NULL, 2, true), "null q99 of dist_error: p = 0.01 there".into()),
        (
            Swatch::Line(REFERENCE, 2, false),
            "last panel: blue the runs that reproduce (count), green where the exact-model reference does".into(),
        ),
    ]
}

/// The distinct `[verdict]` values `get` of the runs (one unless the grid varies it).
fn thresholds(rows: &[&Row], get: fn(&VerdictConfig) -> f64) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for r in rows {
        let v = r.summary.as_ref().and_then(|s| s.get("config")).and_then(|c| c.get("verdict"));
        let Some(v) = v.and_then(|v| serde_json::from_value::<VerdictConfig>(v.clone()).ok()) else { continue };
        let t = get(&v);
        if !out.contains(&t) {
            out.push(t);
        }
    }
    out
}

/// The points of one panel: (value label, mean, sd, runs) per distinct value of `key`.
fn groups(metric: &Metric, key: Option<&str>, rows: &[&Row]) -> Vec<(String, f64, f64, usize)> {
    groups_by(|s| s.get(metric.name).and_then(serde_json::Value::as_f64), key, rows)
}

/// [`groups`] of any number `get` reads from a run's summary (a bool as 0 or 1).
fn groups_by(
    get: impl Fn(&serde_json::Value) -> Option<f64>,
    key: Option<&str>,
    rows: &[&Row],
) -> Vec<(String, f64, f64, usize)> {
    let mut labels: Vec<String> = Vec::new();
    let mut values: Vec<Vec<f64>> = Vec::new();
    for r in rows {
        let label = key.and_then(|k| r.point.get(k)).map(json_value_text).unwrap_or_else(|| "all".into());
        let Some(v) = r.summary.as_ref().and_then(&get) else {
            continue;
        };
        match labels.iter().position(|l| *l == label) {
            Some(i) => values[i].push(v),
            None => {
                labels.push(label);
                values.push(vec![v]);
            }
        }
    }
    labels
        .into_iter()
        .zip(values)
        .map(|(l, v)| {
            let (m, s) = mean_sd(&v);
            (l, m, s, v.len())
        })
        .collect()
}

/// A summary's boolean `name` as 0 or 1.
fn flag(name: &'static str) -> impl Fn(&serde_json::Value) -> Option<f64> {
    move |s| s.get(name).and_then(serde_json::Value::as_bool).map(|b| if b { 1.0 } else { 0.0 })
}

/// A chart of categories (the values of `key`, `n` of them) over `0..hi`, its mesh drawn.
fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: String,
    key: Option<&str>,
    labels: &[String],
    hi: f64,
    y_desc: &str,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, ReportError>
where
    DB::ErrorType: 'static,
{
    let n = labels.len().max(1);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 19))
        .margin(10)
        .x_label_area_size(50)
        .y_label_area_size(66)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..hi)
        .map_err(fig_err)?;
    let yd = tick_decimals(0.0, hi, TICKS);
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 16))
        .x_labels(n.min(12))
        .y_labels(TICKS)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|y| tick_text(*y, yd))
        .x_desc(key.unwrap_or(""))
        .y_desc(y_desc)
        .draw()
        .map_err(fig_err)?;
    Ok(chart)
}

/// One metric against `key`: per value its mean and a ± sd bar clipped to the metric's range
/// (`[0, max]`: every metric drawn is non-negative), and the verdict's threshold line labelled
/// with its `[verdict]` key and value.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    drawn: &Drawn,
    key: Option<&str>,
    rows: &[&Row],
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let metric = drawn.metric;
    let clip = |v: f64| drawn.clip(v);
    let g = groups(metric, key, rows);
    let null = match drawn.threshold {
        Threshold::NullQ99 => groups_by(|s| s.pointer("/null/dist_error/q99").and_then(|v| v.as_f64()), key, rows),
        _ => vec![],
    };
    let (label, lines) = match drawn.threshold {
        Threshold::Min(name, get) => ("≥", thresholds(rows, get).into_iter().map(|t| (name, t)).collect()),
        Threshold::Max(name, get) => ("≤", thresholds(rows, get).into_iter().map(|t| (name, t)).collect()),
        Threshold::NullQ99 => ("", vec![]),
    };
    let top = g.iter().map(|x| clip(x.1 + x.2)).chain(null.iter().map(|x| x.1)).chain(lines.iter().map(|l| l.1));
    let hi = top.fold(0.0, f64::max);
    // A flat metric (every run 0 diverged) still gets readable ticks.
    let hi = if hi < 1e-9 { drawn.max.map_or(1.0, |m| 0.1 * m) } else { hi * 1.1 };
    // Room above the highest threshold line for its label.
    let hi = lines.iter().fold(hi, |hi, l| hi.max(l.1 / 0.85));
    let labels: Vec<String> = g.iter().map(|x| x.0.clone()).collect();
    let title = format!("{} vs {}", metric.name, key.unwrap_or("(no varied key)"));
    let mut chart = chart(area, title, key, &labels, hi, &axis_label(metric))?;
    let n = labels.len().max(1) as f64;
    for (name, t) in &lines {
        let style = ShapeStyle { color: THRESHOLD.to_rgba(), filled: false, stroke_width: 2 };
        chart.draw_series(DashedLineSeries::new([(-0.5, *t), (n - 0.5, *t)], 8, 5, style)).map_err(fig_err)?;
        let text = format!("pass {label} {name} = {t}");
        let font = ("sans-serif", 15).into_font().color(&THRESHOLD);
        // Text hangs from its point: lift it by its height (about 0.1 of the axis) over the line.
        chart.draw_series(std::iter::once(Text::new(text, (-0.45, *t + 0.1 * hi), font))).map_err(fig_err)?;
    }
    let null_pts: Vec<(f64, f64)> = null
        .iter()
        .map(|x| (labels.iter().position(|l| *l == x.0), x.1))
        .filter_map(|(i, v)| i.map(|i| (i as f64, v)))
        .collect();
    let style = ShapeStyle { color: NULL.to_rgba(), filled: false, stroke_width: 2 };
    chart.draw_series(DashedLineSeries::new(null_pts, 6, 4, style)).map_err(fig_err)?;
    chart.draw_series(LineSeries::new(g.iter().enumerate().map(|(i, x)| (i as f64, x.1)), &RUNS)).map_err(fig_err)?;
    let bar = |(i, x): (usize, &(String, f64, f64, usize))| {
        PathElement::new(vec![(i as f64, clip(x.1 - x.2)), (i as f64, clip(x.1 + x.2))], RUNS.stroke_width(2))
    };
    chart.draw_series(g.iter().enumerate().map(bar)).map_err(fig_err)?;
    chart
        .draw_series(g.iter().enumerate().map(|(i, x)| Circle::new((i as f64, x.1), 4, RUNS.filled())))
        .map_err(fig_err)?;
    Ok(())
}

/// The share of the runs at each value of `key` that reproduce (`reproduces`, docs/verdict.md),
/// and where the exact-model reference does (`reference_reproduces`: a share the run falls
/// short of is the model's, not the ProMP's).
fn share_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    key: Option<&str>,
    rows: &[&Row],
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let g = groups_by(flag("reproduces"), key, rows);
    let reference = groups_by(flag("reference_reproduces"), key, rows);
    let labels: Vec<String> = g.iter().map(|x| x.0.clone()).collect();
    let title = format!("share that reproduces vs {}", key.unwrap_or("(no varied key)"));
    let mut chart = chart(area, title, key, &labels, 1.15, "share of runs")?;
    let at = |x: &(String, f64, f64, usize)| labels.iter().position(|l| *l == x.0).map(|i| (i as f64, x.1));
    chart.draw_series(LineSeries::new(reference.iter().filter_map(at), REFERENCE.stroke_width(2))).map_err(fig_err)?;
    chart.draw_series(LineSeries::new(g.iter().filter_map(at), RUNS.stroke_width(2))).map_err(fig_err)?;
    let dot = |p: (f64, f64)| Circle::new(p, 4, RUNS.filled());
    chart.draw_series(g.iter().filter_map(at).map(dot)).map_err(fig_err)?;
    let count = |x: &(String, f64, f64, usize)| {
        let text = format!("{:.0}/{}", x.1 * x.3 as f64, x.3);
        at(x).map(|(i, v)| Text::new(text, (i + 0.06, v + 0.13), ("sans-serif", 15).into_font()))
    };
    chart.draw_series(g.iter().filter_map(count)).map_err(fig_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::Status;

    fn row(i: usize, k: i64, d: Option<f64>, error: Option<&str>) -> Row {
        let mut point = serde_json::Map::new();
        point.insert("demos.n".into(), k.into());
        point.insert("seed".into(), (i as i64).into());
        Row {
            run_id: format!("id{i}"),
            index: i,
            point,
            status: if error.is_some() { Status::Error } else { Status::Ok },
            error: error.map(String::from),
            summary: d.map(|d| {
                serde_json::json!({"model": "a,b", "dist_error": d, "p_value": 0.5, "pd_share": null,
                                   "reference": {"dist_error": 0.1}, "clip_limits": [1.0], "config": {"seed": 1}})
            }),
            host: "h".into(),
            version: "v".into(),
        }
    }

    #[test]
    fn results_csv_is_flat_and_quoted() {
        let rows = [row(0, 2, Some(0.25), None), row(1, 5, None, Some("bad, \"very\""))];
        let text = csv(&["demos.n", "seed"], &rows);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "index,run_id,status,demos.n,seed,model,dist_error,p_value,pd_share,reference.dist_error,error"
        );
        assert_eq!(lines[1], "0,id0,ok,2,0,\"a,b\",0.25,0.5,,0.1,");
        assert_eq!(lines[2], "1,id1,error,5,1,,,,,,\"bad, \"\"very\"\"\"");
    }

    #[test]
    fn the_figure_averages_over_the_seeds() {
        let rows = [row(0, 2, Some(0.2), None), row(1, 2, Some(0.4), None), row(2, 5, Some(0.1), None)];
        let refs: Vec<&Row> = rows.iter().collect();
        let g = groups(&DIST_ERROR, Some("demos.n"), &refs);
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].0.as_str(), g[0].3), ("2", 2));
        assert!((g[0].1 - 0.3).abs() < 1e-15 && (g[0].2 - 0.02f64.sqrt()).abs() < 1e-15);
        assert_eq!(axes(&["demos.n", "seed"]), ["demos.n"]);
        assert_eq!(axes(&["seed"]), ["seed"]);
        let svg = svg(&["demos.n", "seed"], &rows).unwrap();
        assert!(svg.contains("dist_error vs demos.n"));
    }

    /// The verdict's thresholds come from the runs' own `[verdict]` and are drawn labelled;
    /// the share that reproduces has its panel; an sd bar of a non-negative metric stops at 0.
    #[test]
    fn the_figure_draws_the_verdict() {
        let verdict = serde_json::to_value(&crate::config::Config::embedded().verdict).unwrap();
        let mut rows = vec![row(0, 2, Some(0.2), None), row(1, 2, Some(0.4), None), row(2, 5, Some(0.1), None)];
        for (r, (share, yes)) in rows.iter_mut().zip([(0.0, true), (0.3, false), (0.01, true)]) {
            let s = r.summary.as_mut().unwrap();
            (s["config"]["verdict"], s["pd_share"], s["reproduces"]) = (verdict.clone(), share.into(), yes.into());
        }
        let refs: Vec<&Row> = rows.iter().collect();
        let v = crate::config::Config::embedded().verdict;
        assert_eq!(thresholds(&refs, |v| v.max_pd_share), [v.max_pd_share]);
        let svg = svg(&["demos.n", "seed"], &rows).unwrap();
        for label in [format!("pass ≤ max_pd_share = {}", v.max_pd_share), format!("pass ≥ p_min = {}", v.p_min)] {
            assert!(svg.contains(&label), "{label}");
        }
        assert!(svg.contains("share that reproduces vs demos.n") && svg.contains("1/2"));
        // pd_share at demos.n = 2 is 0.15 ± 0.21: its bar ends at 0; a p-value's at 1.
        assert_eq!((FIGURE[3].clip(0.15 - 0.21), FIGURE[1].clip(1.3), FIGURE[0].clip(1.3)), (0.0, 1.0, 1.3));
    }
}
