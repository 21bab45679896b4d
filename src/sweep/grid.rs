//! The grid file of a sweep (docs/sweep.md): which runs, as dotted settings onto a base
//! configuration.
//!
//! ```toml
//! base = "configs/x.toml"          # optional, relative to this file; else the embedded default
//! [set]                            # every run
//! "rollouts.n" = 100
//! [grid]                           # the Cartesian product, first key slowest
//! "demos.n" = [2, 5, 10]
//! seed = [1, 2, 3]
//! [[zip]]                          # keys varied together (one axis per [[zip]])
//! "control.pd" = [true, false]
//! "control.clip" = [true, false]
//! ```
//!
//! Keys may be quoted (`"demos.n"`) or TOML's dotted keys (`demos.n`): both name the key of
//! `--set`. The points are the product of the `[grid]` axes (in file order), then the
//! `[[zip]]` axes (in file order), the last axis varying fastest.

use super::SweepError;
use crate::config::Setting;
use std::path::{Path, PathBuf};

/// One varied key (or several, `[[zip]]`) and its values, one row per point of the axis.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    keys: Vec<String>,
    /// `rows[i][k]`: the value of `keys[k]` at the axis' i-th position.
    rows: Vec<Vec<toml::Value>>,
}

/// A parsed grid file.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The base configuration file (resolved against the grid file's directory); `None`:
    /// the embedded default.
    pub base: Option<PathBuf>,
    /// `[set]`: the settings every run shares.
    pub set: Vec<Setting>,
    axes: Vec<Axis>,
}

/// The settings that make one point of a grid: its varied keys and values, in axis order.
pub type Point = Vec<(String, toml::Value)>;

/// Most points of one grid: each point is a whole batch-eval (about a second on 2 cores), so
/// beyond this a grid is a typo (a product that multiplied by mistake), not a plan. Planning
/// takes some 60 µs a point (10 000 points in 0.56 s), so even this many fail in seconds.
pub const MAX_POINTS: usize = 100_000;

fn bad(reason: impl Into<String>) -> SweepError {
    SweepError::Grid(reason.into())
}

/// The leaves of `table` as dotted keys (`{demos: {n: 5}}` → `demos.n = 5`), in file order. A table
/// is descended into only where the config has a section of that name (`control`, `demos`);
/// elsewhere it is the value of its key (`"control.pd_gains" = { q = 50.0, qd = 5.0 }`, as
/// `--set` takes it). An array (of values, of tables) is one leaf.
fn leaves(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) if is_section(&key) => leaves(&key, t, out),
            v => out.push((key, v.clone())),
        }
    }
}

/// Whether the dotted `key` names a table of the embedded config (a section, not a value).
fn is_section(key: &str) -> bool {
    static SECTIONS: std::sync::OnceLock<toml::Table> = std::sync::OnceLock::new();
    let root = SECTIONS.get_or_init(|| toml::Table::try_from(crate::config::Config::embedded()).unwrap_or_default());
    let mut at = root;
    for part in key.split('.') {
        match at.get(part) {
            Some(toml::Value::Table(t)) => at = t,
            _ => return false,
        }
    }
    true
}

fn table<'a>(v: &'a toml::Value, what: &str) -> Result<&'a toml::Table, SweepError> {
    v.as_table().ok_or_else(|| bad(format!("[{what}] must be a table of dotted keys")))
}

fn values(key: &str, v: toml::Value, section: &str) -> Result<Vec<toml::Value>, SweepError> {
    match v {
        toml::Value::Array(a) if a.is_empty() => Err(bad(format!("[{section}] {key}: has no values"))),
        toml::Value::Array(a) => Ok(a),
        other => Err(bad(format!(
            "[{section}] {key}: must be a list of values, got {other} (a value every run shares goes in [set])"
        ))),
    }
}

impl Grid {
    /// Parses a grid file's text; `dir` is the directory `base` is relative to.
    pub fn from_toml_str(text: &str, dir: &Path) -> Result<Self, SweepError> {
        let doc: toml::Table = toml::from_str(text).map_err(|e| bad(one_line(&e.to_string())))?;
        Self::from_table(doc, dir)
    }

    /// Reads the grid file `path`.
    pub fn from_file(path: &Path) -> Result<Self, SweepError> {
        let text = crate::files::read_text(path)
            .map_err(|e| SweepError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        Self::from_toml_str(&text, dir).map_err(|e| e.in_file(path))
    }

    /// The grid of a JSON object shaped like the file (`{"set": {...}, "grid": {...},
    /// "zip": [{...}]}`, the Python package's dicts); `dir` as in [`Grid::from_toml_str`].
    pub fn from_json_str(text: &str, dir: &Path) -> Result<Self, SweepError> {
        let json: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(one_line(&e.to_string())))?;
        match toml::Value::try_from(json) {
            Ok(toml::Value::Table(t)) => Self::from_table(t, dir),
            Ok(_) => Err(bad("a grid must be a table (a dict) with set, grid and zip")),
            Err(e) => Err(bad(one_line(&e.to_string()))),
        }
    }

    fn from_table(mut doc: toml::Table, dir: &Path) -> Result<Self, SweepError> {
        let base = match doc.remove("base") {
            Some(toml::Value::String(s)) => Some(dir.join(s)),
            Some(other) => return Err(bad(format!("base must be a file name, got {other}"))),
            None => None,
        };
        let mut set = Vec::new();
        if let Some(v) = doc.remove("set") {
            let mut flat = Vec::new();
            leaves("", table(&v, "set")?, &mut flat);
            for (k, v) in flat {
                set.push(Setting::new(&k, v).map_err(|e| bad(format!("[set] {e}")))?);
            }
        }
        let mut axes = Vec::new();
        if let Some(v) = doc.remove("grid") {
            let mut flat = Vec::new();
            leaves("", table(&v, "grid")?, &mut flat);
            for (k, v) in flat {
                let rows = values(&k, v, "grid")?.into_iter().map(|v| vec![v]).collect();
                axes.push(Axis { keys: vec![k], rows });
            }
        }
        if let Some(v) = doc.remove("zip") {
            let zips = v.as_array().ok_or_else(|| bad("zip must be [[zip]] tables"))?;
            for (i, z) in zips.iter().enumerate() {
                let mut flat = Vec::new();
                leaves("", table(z, "zip")?, &mut flat);
                if flat.is_empty() {
                    return Err(bad(format!("[[zip]] number {} has no keys", i + 1)));
                }
                let columns: Vec<(String, Vec<toml::Value>)> =
                    flat.into_iter().map(|(k, v)| Ok((k.clone(), values(&k, v, "zip")?))).collect::<Result<_, _>>()?;
                let n = columns[0].1.len();
                if let Some((k, c)) = columns.iter().find(|(_, c)| c.len() != n) {
                    return Err(bad(format!(
                        "[[zip]] {}: {} values, but {} has {n}: keys varied together need as many values each",
                        k,
                        c.len(),
                        columns[0].0
                    )));
                }
                let rows = (0..n).map(|r| columns.iter().map(|(_, c)| c[r].clone()).collect()).collect();
                axes.push(Axis { keys: columns.into_iter().map(|(k, _)| k).collect(), rows });
            }
        }
        if let Some(k) = doc.keys().next() {
            return Err(bad(format!("unknown section {k:?} (base, set, grid or zip)")));
        }
        let grid = Self { base, set, axes };
        grid.check_keys()?;
        Ok(grid)
    }

    /// A key may be varied by one axis only, and not also be in `[set]`.
    fn check_keys(&self) -> Result<(), SweepError> {
        let mut seen: Vec<&str> = self.set.iter().map(|s| s.key.as_str()).collect();
        for key in self.axes.iter().flat_map(|a| &a.keys) {
            if key.split('.').any(|p| p.trim().is_empty()) {
                return Err(bad(format!("{key:?}: a key needs names separated by dots")));
            }
            if seen.contains(&key.as_str()) {
                return Err(bad(format!("{key} is given twice (in [set], [grid] or [[zip]])")));
            }
            seen.push(key);
        }
        Ok(())
    }

    /// The varied keys, in axis order (the columns a point adds to `results.csv`).
    pub fn varied_keys(&self) -> Vec<&str> {
        self.axes.iter().flat_map(|a| a.keys.iter().map(String::as_str)).collect()
    }

    /// How many points the grid has (1 without axes: the base with `[set]`).
    pub fn point_count(&self) -> Result<usize, SweepError> {
        self.axes
            .iter()
            .try_fold(1usize, |n, a| n.checked_mul(a.rows.len()))
            .filter(|&n| n <= MAX_POINTS)
            .ok_or_else(|| bad(format!("the grid has more than {MAX_POINTS} points")))
    }

    /// Every point, first axis slowest.
    pub fn points(&self) -> Result<Vec<Point>, SweepError> {
        let n = self.point_count()?;
        let mut out = Vec::with_capacity(n);
        for mut i in 0..n {
            let mut point = Vec::new();
            // Mixed radix, the last axis the least significant digit.
            let mut digits = vec![0; self.axes.len()];
            for (d, a) in digits.iter_mut().zip(&self.axes).rev() {
                *d = i % a.rows.len();
                i /= a.rows.len();
            }
            for (a, &d) in self.axes.iter().zip(&digits) {
                point.extend(a.keys.iter().cloned().zip(a.rows[d].iter().cloned()));
            }
            out.push(point);
        }
        Ok(out)
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(text: &str) -> Result<Grid, SweepError> {
        Grid::from_toml_str(text, Path::new("."))
    }

    #[test]
    fn the_product_then_the_zips_last_axis_fastest() {
        let g = grid(
            "[set]\nrollouts.n = 50\n[grid]\n\"demos.n\" = [2, 5, 10]\nseed = [1, 2]\n\
             [[zip]]\n\"control.pd\" = [true, false]\ncontrol.clip = [true, false]\n",
        )
        .unwrap();
        assert_eq!(g.point_count().unwrap(), 12);
        assert_eq!(g.varied_keys(), ["demos.n", "seed", "control.pd", "control.clip"]);
        assert_eq!(g.set[0].key, "rollouts.n");
        let p = g.points().unwrap();
        assert_eq!(p.len(), 12);
        let show = |p: &Point| p.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ");
        assert_eq!(show(&p[0]), "demos.n=2 seed=1 control.pd=true control.clip=true");
        assert_eq!(show(&p[1]), "demos.n=2 seed=1 control.pd=false control.clip=false");
        assert_eq!(show(&p[2]), "demos.n=2 seed=2 control.pd=true control.clip=true");
        assert_eq!(show(&p[11]), "demos.n=10 seed=2 control.pd=false control.clip=false");
        // Every combination once.
        let mut all: Vec<String> = p.iter().map(show).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 12);
    }

    #[test]
    fn no_axes_is_one_point() {
        let g = grid("[set]\nseed = 3\n").unwrap();
        assert_eq!(g.point_count().unwrap(), 1);
        assert_eq!(g.points().unwrap(), vec![Vec::new()]);
    }

    #[test]
    fn bad_grids_say_what_is_wrong() {
        for (text, needle) in [
            ("[grid]\nseed = 3\n", "must be a list of values"),
            ("[grid]\nseed = []\n", "has no values"),
            ("[set]\nseed = 1\n[grid]\nseed = [1, 2]\n", "given twice"),
            ("[grid]\nseed = [1]\n[[zip]]\nseed = [2]\n", "given twice"),
            ("[[zip]]\ndemos.n = [1, 2]\nc = [1]\n", "as many values"),
            ("[grids]\nseed = [1]\n", "unknown section"),
            ("base = 3\n", "base must be a file name"),
            ("[grid]\nseed = [1, 2\n", "TOML parse error"),
            (
                "[grid]\na = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nb = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n\
              c = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nd = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n\
              e = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nf = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\ng = [1, 2]\n",
                "more than",
            ),
        ] {
            let e = grid(text).and_then(|g| g.points()).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }

    #[test]
    fn json_grids_read_like_files() {
        let toml = grid("[set]\n\"rollouts.n\" = 50\n[grid]\nseed = [1, 2]\n[[zip]]\na = [1]\nb = [\"x\"]\n").unwrap();
        let json = Grid::from_json_str(
            r#"{"set": {"rollouts.n": 50}, "grid": {"seed": [1, 2]}, "zip": [{"a": [1], "b": ["x"]}]}"#,
            Path::new("."),
        )
        .unwrap();
        assert_eq!(toml, json);
    }
}
