//! Via-points the ProMP is conditioned on (`promp.via`, `batch-eval --via`).

use serde::{Deserialize, Serialize};

/// A via-point of the ProMP (`promp.via`, `--via T:Q1,..[:STD]`): its weights are conditioned
/// on observing the positions `q` at time `t` with noise `N(0, std² I)` (docs/math.md §2).
/// Not to be confused with `demos.via_points`, the demonstrations' goal trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViaPoint {
    /// Time from the start, s, within `[0, time.duration]`.
    pub t: f64,
    /// Position per joint, rad (D values).
    pub q: Vec<f64>,
    /// Standard deviation of the observation, rad, ≥ 0.
    #[serde(default = "ViaPoint::default_std")]
    pub std: f64,
}

impl ViaPoint {
    /// The observation noise of a via-point given without one, rad.
    pub const DEFAULT_STD: f64 = 1e-3;

    fn default_std() -> f64 {
        Self::DEFAULT_STD
    }
}

impl std::str::FromStr for ViaPoint {
    type Err = String;

    /// `T:Q1,Q2,..[:STD]`, e.g. `1.5:0.3,-0.2` or `1.5:0.3,-0.2:0.01`.
    fn from_str(text: &str) -> Result<Self, String> {
        let parts: Vec<&str> = text.split(':').collect();
        if !(2..=3).contains(&parts.len()) {
            return Err(format!("{text:?} is not T:Q1,Q2,..[:STD]"));
        }
        let number = |s: &str, what: &str| {
            s.trim().parse::<f64>().map_err(|_| format!("{text:?}: {what} {s:?} is not a number"))
        };
        let t = number(parts[0], "time")?;
        let q = parts[1].split(',').map(|s| number(s, "position")).collect::<Result<Vec<_>, _>>()?;
        let std = match parts.get(2) {
            Some(s) => number(s, "std")?,
            None => Self::DEFAULT_STD,
        };
        Ok(Self { t, q, std })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_with_and_without_std() {
        assert_eq!("1.5:0.3,-0.2".parse(), Ok(ViaPoint { t: 1.5, q: vec![0.3, -0.2], std: ViaPoint::DEFAULT_STD }));
        assert_eq!("0:1:0.01".parse(), Ok(ViaPoint { t: 0.0, q: vec![1.0], std: 0.01 }));
        for bad in ["1.5", "1.5:a", "x:1", "1:2:3:4", "1:2:s"] {
            assert!(bad.parse::<ViaPoint>().is_err(), "{bad}");
        }
    }
}
