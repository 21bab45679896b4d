//! What a sweep derives from `runs.jsonl`: `results.csv` (one flat row per point: its keys,
//! then every scalar of its summary, `baseline.*` and `reference.*` flattened) and
//! `sweep.svg` (each metric against each varied key, mean ± sd over the other keys).

use super::{Plan, Row, Shard, latest, runs, show_value};
use crate::Error;
use crate::metrics::registry::{DIST_ERROR, DIVERGED_FRACTION, Metric, P_VALUE, PD_SHARE};
use crate::report::ReportError;
use crate::report::figure::fig_err;
use plotters::prelude::*;
use std::path::Path;

/// The derived files of a sweep directory.
pub const RESULTS_CSV: &str = "results.csv";
pub const SWEEP_SVG: &str = "sweep.svg";

/// The metrics `sweep.svg` draws.
const FIGURE: [&Metric; 4] = [&DIST_ERROR, &P_VALUE, &DIVERGED_FRACTION, &PD_SHARE];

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
/// value of the key (the other keys averaged over), values in the grid's order.
pub fn svg(keys: &[&str], rows: &[Row]) -> Result<String, ReportError> {
    let xs = axes(keys);
    let ok: Vec<&Row> = rows.iter().filter(|r| r.ok()).collect();
    let columns = xs.len().max(1);
    let mut svg = String::new();
    {
        let size = (360 * columns as u32, 240 * FIGURE.len() as u32);
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let panels = root.split_evenly((FIGURE.len(), columns));
        for (m, metric) in FIGURE.iter().enumerate() {
            for c in 0..columns {
                let key = xs.get(c).copied();
                panel(&panels[m * columns + c], metric, key, &ok)?;
            }
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// The points of one panel: (value label, mean, sd, runs) per distinct value of `key`.
fn groups(metric: &Metric, key: Option<&str>, rows: &[&Row]) -> Vec<(String, f64, f64, usize)> {
    let mut labels: Vec<String> = Vec::new();
    let mut values: Vec<Vec<f64>> = Vec::new();
    for r in rows {
        let label = key.and_then(|k| r.point.get(k)).map(json_value_text).unwrap_or_else(|| "all".into());
        let Some(v) = r.summary.as_ref().and_then(|s| s.get(metric.name)).and_then(serde_json::Value::as_f64) else {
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

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    metric: &Metric,
    key: Option<&str>,
    rows: &[&Row],
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let g = groups(metric, key, rows);
    let (lo, hi) =
        g.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, m, s, _)| (lo.min(m - s), hi.max(m + s)));
    let (lo, hi) = if lo.is_finite() { (lo.min(0.0), hi) } else { (0.0, 1.0) };
    // A flat metric (every run 0 diverged) still gets readable ticks.
    let hi = if hi - lo < 1e-9 { lo + lo.abs().max(1.0) * 0.1 } else { hi };
    let pad = 0.08 * (hi - lo);
    let n = g.len().max(1);
    let labels: Vec<String> = g.iter().map(|x| x.0.clone()).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{} vs {}", metric.name, key.unwrap_or("(no varied key)")), ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), lo..(hi + pad))
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .x_labels(n.min(12))
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc(key.unwrap_or(""))
        .draw()
        .map_err(fig_err)?;
    let colour = RGBColor(30, 70, 200);
    chart.draw_series(LineSeries::new(g.iter().enumerate().map(|(i, x)| (i as f64, x.1)), &colour)).map_err(fig_err)?;
    chart
        .draw_series(
            g.iter().enumerate().map(|(i, x)| {
                PathElement::new(vec![(i as f64, x.1 - x.2), (i as f64, x.1 + x.2)], colour.stroke_width(2))
            }),
        )
        .map_err(fig_err)?;
    chart
        .draw_series(g.iter().enumerate().map(|(i, x)| Circle::new((i as f64, x.1), 3, colour.filled())))
        .map_err(fig_err)?;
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
}
