//! Demonstrations from arrays (the Python package's `Demos.from_arrays`): the same checks
//! and the same derived velocities as the CSV reader.

use super::{Demo, DemoError, Demonstrations, with_velocities};

/// `[demo][step][joint]` values.
pub type PerDemo = [Vec<Vec<f64>>];

impl Demonstrations {
    /// Demonstrations from their time grid `times` (T ≥ 2, uniform, any start), positions `q`
    /// (N × T × D), optional velocities `dq` (N × T × D; without them central differences
    /// inside and one-sided ones at the ends, as for a CSV without `dq`) and optional motor
    /// signals `u` (N × (T − 1) × D). Every value must be finite.
    pub fn from_arrays(
        times: &[f64],
        q: &PerDemo,
        dq: Option<&PerDemo>,
        u: Option<&PerDemo>,
    ) -> Result<Self, DemoError> {
        let bad = |reason: String| DemoError::Arrays { reason };
        let (n, t) = (q.len(), times.len());
        if n == 0 {
            return Err(bad("q holds no demonstration".into()));
        }
        if t < 2 {
            return Err(bad(format!("t needs at least 2 times, got {t}")));
        }
        let d = q[0].first().map_or(0, Vec::len);
        if d == 0 {
            return Err(bad("q needs at least one joint".into()));
        }
        let dt = times[1] - times[0];
        let uniform = times.windows(2).all(|w| ((w[1] - w[0]) - dt).abs() <= 1e-9 * dt.max(1.0));
        if !(dt.is_finite() && dt > 0.0 && uniform && times.iter().all(|x| x.is_finite())) {
            return Err(bad("t must be finite, increasing and uniformly spaced".into()));
        }
        let check = |name: &str, a: &PerDemo, steps: usize| -> Result<(), DemoError> {
            if a.len() != n {
                return Err(bad(format!("{name} holds {} demonstrations, q {n}", a.len())));
            }
            for (j, demo) in a.iter().enumerate() {
                if demo.len() != steps || demo.iter().any(|row| row.len() != d) {
                    return Err(bad(format!("{name}[{j}] must be {steps} × {d} (steps × joints)")));
                }
                if !demo.iter().flatten().all(|v| v.is_finite()) {
                    return Err(bad(format!("{name}[{j}] has a value that is not finite")));
                }
            }
            Ok(())
        };
        check("q", q, t)?;
        if let Some(dq) = dq {
            check("dq", dq, t)?;
        }
        if let Some(u) = u {
            check("u", u, t - 1)?;
        }
        let demos = (0..n)
            .map(|j| Demo {
                states: match dq {
                    Some(dq) => q[j]
                        .iter()
                        .zip(&dq[j])
                        .map(|(p, v)| p.iter().zip(v).flat_map(|(&a, &b)| [a, b]).collect())
                        .collect(),
                    None => with_velocities(&q[j], dt),
                },
                controls: u.map_or_else(Vec::new, |u| u[j].clone()),
            })
            .collect();
        Ok(Self { dof: d, times: times.to_vec(), demos })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_give_what_the_csv_gives() {
        let times = [0.0, 0.1, 0.2];
        let q = vec![vec![vec![0.0, 1.0], vec![0.1, 1.1], vec![0.3, 1.0]]];
        let u = vec![vec![vec![1.0, 2.0], vec![3.0, 4.0]]];
        let a = Demonstrations::from_arrays(&times, &q, None, Some(&u)).unwrap();
        let csv = "demo,t,q1,q2,u1,u2\n0,0,0,1,1,2\n0,0.1,0.1,1.1,3,4\n0,0.2,0.3,1,,\n";
        assert_eq!(a, Demonstrations::parse_csv(csv).unwrap());
        assert!(Demonstrations::from_arrays(&times, &q, None, None).is_ok_and(|d| !d.has_controls()));
    }

    #[test]
    fn bad_shapes_name_the_array() {
        let times = [0.0, 0.1, 0.2];
        let q = vec![vec![vec![0.0], vec![0.1], vec![0.3]]];
        let e = |r: Result<Demonstrations, DemoError>| r.unwrap_err().to_string();
        assert!(e(Demonstrations::from_arrays(&times[..1], &q, None, None)).contains("2 times"));
        assert!(e(Demonstrations::from_arrays(&[0.0, 0.1, 0.5], &q, None, None)).contains("uniformly"));
        let short = vec![vec![vec![0.0]]];
        assert!(e(Demonstrations::from_arrays(&times, &q, None, Some(&short))).contains("u[0] must be 2 × 1"));
        let nan = vec![vec![vec![0.0], vec![f64::NAN], vec![0.3]]];
        assert!(e(Demonstrations::from_arrays(&times, &nan, None, None)).contains("not finite"));
    }
}
