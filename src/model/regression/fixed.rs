//! The normal equations of [`super::NormalEquations`] on the stack: `N = 2D` outputs,
//! `P = 3D + 1` inputs as const parameters, so accumulating and solving allocate nothing
//! (except the SVD fallback of a failed Cholesky factorisation, which rounding alone can
//! cause and which is rare). The weighted model's per-query regression accumulates here;
//! [`super::NormalEquations::solve`] (the global model's) copies its sums here to solve.
//!
//! Every entry is accumulated by the same floating-point operations in the same order as
//! in [`super::NormalEquations`], and solved by nalgebra's Cholesky factorisation and solve
//! replayed operation by operation, so `θ` is bit-identical to a nalgebra solve of the same
//! sums (tested), which the recorded presets were computed with.

use nalgebra::{DMatrix, SMatrix};

use super::{RegressionConfig, svd_solve};
use crate::system::MAX_LINKS;

/// `ΦᵀWΦ` (`P × P`, lower triangle) and `ΦᵀWY` (`P × N`) of one weighted regression.
#[derive(Clone, Debug)]
pub struct FixedNormalEquations<const N: usize, const P: usize> {
    /// Only the lower triangle (row ≥ column) is accumulated, which is all Cholesky reads.
    gram: SMatrix<f64, P, P>,
    /// Column `r` belongs to output row `r`.
    moment: SMatrix<f64, P, N>,
    /// `Σ w ẏᵣ²` per output row (the residuals' sums, [`Self::residual_sd`]).
    target_sq: [f64; N],
}

impl<const N: usize, const P: usize> Default for FixedNormalEquations<N, P> {
    fn default() -> Self {
        Self { gram: SMatrix::zeros(), moment: SMatrix::zeros(), target_sq: [0.0; N] }
    }
}

impl<const N: usize, const P: usize> FixedNormalEquations<N, P> {
    /// The sums of a [`super::NormalEquations`] of the same shape: `gram` (`P × P`, lower
    /// triangle read) and `moment` (`P × N`), column-major.
    pub fn from_columns(gram: &[f64], moment: &[f64]) -> Self {
        Self { gram: SMatrix::from_column_slice(gram), moment: SMatrix::from_column_slice(moment), target_sq: [0.0; N] }
    }

    /// The weighted root-mean-square residual `√(Σ w (ẏᵣ − θᵣ·x)² / Σ w)` of output row `r`
    /// under `theta`, from the sums alone: `Σ w ẏᵣ² − 2 θᵣ·(ΦᵀWẏᵣ) + θᵣᵀ(ΦᵀWΦ)θᵣ` (the
    /// inputs' last entry is the constant 1, so `Σ w` is the Gram matrix's last diagonal
    /// entry). Rounding can make the sum slightly negative for a near-perfect fit: 0 then.
    #[inline(always)]
    pub fn residual_sd(&self, theta: &SMatrix<f64, N, P>, r: usize) -> f64 {
        let wsum = self.gram[(P - 1, P - 1)];
        if wsum <= 0.0 {
            return 0.0;
        }
        let mut cross = 0.0;
        let mut quad = 0.0;
        for i in 0..P {
            cross += theta[(r, i)] * self.moment[(i, r)];
            // The lower triangle holds the Gram matrix: (i, j) with i ≥ j.
            let mut row = 0.0;
            for j in 0..P {
                let g = if i >= j { self.gram[(i, j)] } else { self.gram[(j, i)] };
                row += g * theta[(r, j)];
            }
            quad += theta[(r, i)] * row;
        }
        ((self.target_sq[r] - 2.0 * cross + quad).max(0.0) / wsum).sqrt()
    }

    /// Adds one sample `x = [y; u; 1]` (length `P`), target `ẏ` (length `N`), weight `w ≥ 0`.
    #[cfg(test)]
    pub fn add(&mut self, x: &[f64; P], ydot: &[f64; N], w: f64) {
        self.add_all(1, |_| (x, ydot, w));
    }

    /// Adds the samples `sample(0..count)` (`(x, ẏ, w)` as in [`Self::add`]) in this order.
    ///
    /// Each entry gets the same operations in the same order as from repeated single adds,
    /// so the sums do not depend on how the loops are laid out (see `accumulate`).
    #[inline(always)]
    pub fn add_all<'a>(&mut self, count: usize, sample: impl Fn(usize) -> (&'a [f64; P], &'a [f64; N], f64)) {
        accumulate(self, count, &sample);
    }

    /// The MAP `θ` (`N × P`), one factorisation per precision group (the module docs of
    /// [`super`]); `None` for an invalid prior or a non-finite `θ`. `D = N / 2`.
    #[inline(always)]
    pub fn solve<const D: usize>(&self, cfg: &RegressionConfig) -> Option<SMatrix<f64, N, P>> {
        debug_assert_eq!(2 * D, N);
        cfg.validate().ok()?;
        let mut theta = SMatrix::<f64, N, P>::zeros();
        // Group 1: q̈ rows (2i + 1), mean 0; group 0: q̇ rows (2i), prior mean e_{q̇_i}
        // (+ dt/2 · θ_{q̈_i} with the consistent prior, hence q̈ first).
        let half_step = 0.5 * cfg.position_prior_step;
        for (group, var) in [(1usize, cfg.prior_var), (0, cfg.qdot_prior_var)] {
            let lam = 1.0 / var;
            let mut rhs = SMatrix::<f64, P, D>::zeros();
            for i in 0..D {
                rhs.column_mut(i).copy_from(&self.moment.column(2 * i + group));
                if group == 0 {
                    rhs[(2 * i + 1, i)] += lam;
                    if half_step > 0.0 {
                        for c in 0..P {
                            rhs[(c, i)] += lam * half_step * theta[(2 * i + 1, c)];
                        }
                    }
                }
            }
            let mut m = self.gram;
            for k in 0..P {
                m[(k, k)] += lam;
            }
            let mut chol = m;
            let sol = match cholesky(&mut chol) {
                true => {
                    for i in 0..D {
                        solve_factored(&chol, rhs.column_mut(i).as_mut_slice());
                    }
                    rhs
                }
                false => {
                    let rhs = DMatrix::from_column_slice(P, D, rhs.as_slice());
                    let sol = svd_solve(DMatrix::from_column_slice(P, P, m.as_slice()), &rhs, lam)?;
                    SMatrix::<f64, P, D>::from_column_slice(sol.as_slice())
                }
            };
            for i in 0..D {
                theta.row_mut(2 * i + group).tr_copy_from(&sol.column(i));
            }
        }
        theta.iter().all(|v| v.is_finite()).then_some(theta)
    }
}

/// Cholesky factorisation `m = L Lᵀ` in place (`L` in the lower triangle; the upper one is
/// not read) by exactly the operations, in the same order, of nalgebra's `Cholesky::new`,
/// so `L` is bit-identical; `false`
/// where nalgebra gives `None` (a zero, negative or NaN pivot). Hand-rolled because
/// nalgebra's generic views cost about three times as much at these sizes.
#[inline(always)]
fn cholesky<const P: usize>(m: &mut SMatrix<f64, P, P>) -> bool {
    let a = m.as_mut_slice(); // column-major: (row i, column j) at j·P + i
    for j in 0..P {
        for k in 0..j {
            // nalgebra: column j += (−L_jk) · column k, rows j.. (an axpy).
            let factor = -a[k * P + j];
            for i in j..P {
                a[j * P + i] += factor * a[k * P + i];
            }
        }
        let diag = a[j * P + j];
        // `try_sqrt` refuses negative and NaN pivots, `is_zero` a zero one.
        if diag.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return false;
        }
        let denom = diag.sqrt();
        a[j * P + j] = denom;
        for i in j + 1..P {
            a[j * P + i] /= denom;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place for one right-hand side, by the operations of nalgebra's
/// `Cholesky::solve_mut` (forward substitution by axpys, back substitution by its unrolled
/// dot product).
#[inline(always)]
fn solve_factored<const P: usize>(l: &SMatrix<f64, P, P>, b: &mut [f64]) {
    let l = l.as_slice();
    for i in 0..P {
        let coeff = b[i] / l[i * P + i];
        b[i] = coeff;
        for r in i + 1..P {
            b[r] += -coeff * l[i * P + r];
        }
    }
    for i in (0..P).rev() {
        let dot = nalgebra_dot(&l[i * P + i + 1..(i + 1) * P], &b[i + 1..P]);
        b[i] = (b[i] - dot) / l[i * P + i];
    }
}

/// nalgebra's dot product of dynamic-length vectors: eight partial sums over blocks of
/// eight, combined pairwise, then the remainder one by one.
#[inline(always)]
fn nalgebra_dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len();
    let mut acc = [0.0f64; 8];
    let mut k = 0;
    while len - k >= 8 {
        for (t, s) in acc.iter_mut().enumerate() {
            *s += a[k + t] * b[k + t];
        }
        k += 8;
    }
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for t in k..len {
        res += a[t] * b[t];
    }
    res
}

/// Lanes of the accumulators of [`accumulate`]: one 256-bit register of `f64`.
const LANE: usize = 4;
/// Most inputs `P = 3D + 1`.
const MAX_P: usize = 3 * MAX_LINKS + 1;
/// Most chunks of [`LANE`] rows that a padded column of `P` rows splits into.
const MAX_CHUNKS: usize = MAX_P.div_ceil(LANE);

/// The sums of [`FixedNormalEquations::add_all`].
///
/// `x` is copied into whole chunks of [`LANE`] rows (zero-padded), and each column `j`
/// of `ΦᵀWΦ` accumulates `(w xⱼ) x` over the chunks from the one holding row `j`: whole
/// chunks are one vector operation each, and for the small systems (`P = 7`: 11 chunks)
/// all of them stay in registers across the samples. Entries above the diagonal or in the
/// padding are computed and dropped; each kept entry gets exactly the products and sums,
/// in sample order, of one add at a time. The moment `(w ẏᵣ) x` follows in a second pass
/// (together they would not stay in registers).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // one index addresses the matrix entry and its chunk
fn accumulate<'a, const N: usize, const P: usize>(
    ne: &mut FixedNormalEquations<N, P>,
    count: usize,
    sample: &impl Fn(usize) -> (&'a [f64; P], &'a [f64; N], f64),
) {
    let mut acc = [[[0.0f64; LANE]; MAX_CHUNKS]; MAX_P];
    for j in 0..P {
        for i in j..P {
            acc[j][i / LANE][i % LANE] = ne.gram[(i, j)];
        }
    }
    sum_scaled_inputs(&mut acc[..P], count, sample, |j| j / LANE, |x, _, j| x[j]);
    for j in 0..P {
        for i in j..P {
            ne.gram[(i, j)] = acc[j][i / LANE][i % LANE];
        }
    }
    let mut acc = [[[0.0f64; LANE]; MAX_CHUNKS]; 2 * MAX_LINKS];
    for r in 0..N {
        for i in 0..P {
            acc[r][i / LANE][i % LANE] = ne.moment[(i, r)];
        }
    }
    sum_scaled_inputs(&mut acc[..N], count, sample, |_| 0, |_, ydot, r| ydot[r]);
    for r in 0..N {
        for i in 0..P {
            ne.moment[(i, r)] = acc[r][i / LANE][i % LANE];
        }
    }
    for k in 0..count {
        let (_, ydot, w) = sample(k);
        for (acc, t) in ne.target_sq.iter_mut().zip(ydot) {
            *acc += w * t * t;
        }
    }
}

/// One pass over the samples of [`accumulate`]: column `c` of `acc` adds `(w · coef(c)) x`,
/// `x` in zero-padded chunks of [`LANE`] rows, from chunk `first(c)` on.
#[inline(always)]
fn sum_scaled_inputs<'a, const N: usize, const P: usize>(
    acc: &mut [[[f64; LANE]; MAX_CHUNKS]],
    count: usize,
    sample: &impl Fn(usize) -> (&'a [f64; P], &'a [f64; N], f64),
    first: impl Fn(usize) -> usize,
    coef: impl Fn(&[f64; P], &[f64; N], usize) -> f64,
) {
    let chunks = P.div_ceil(LANE);
    for k in 0..count {
        let (x, ydot, w) = sample(k);
        let mut xp = [[0.0; LANE]; MAX_CHUNKS];
        for (i, &v) in x.iter().enumerate() {
            xp[i / LANE][i % LANE] = v;
        }
        for (c, column) in acc.iter_mut().enumerate() {
            let scale = w * coef(x, ydot, c);
            for q in first(c)..chunks {
                for l in 0..LANE {
                    column[q][l] += scale * xp[q][l];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{ModelError, NormalEquations, test_config};
    use super::*;
    use crate::rng::TestRng;
    use nalgebra::Cholesky;

    /// The MAP `θ` by nalgebra's own Cholesky (the algorithm the solve replays), on the
    /// statistics of `ne`: the reference of the bit-for-bit test.
    fn nalgebra_solve<const D: usize, const N: usize, const P: usize>(
        ne: &FixedNormalEquations<N, P>,
        cfg: &RegressionConfig,
    ) -> Result<DMatrix<f64>, ModelError> {
        cfg.validate()?;
        let (gram, moment) = (DMatrix::from_column_slice(P, P, ne.gram.as_slice()), ne.moment);
        let mut theta = DMatrix::zeros(N, P);
        let half_step = 0.5 * cfg.position_prior_step;
        for (group, var) in [(1usize, cfg.prior_var), (0, cfg.qdot_prior_var)] {
            let lam = 1.0 / var;
            let mut rhs = DMatrix::zeros(P, D);
            for i in 0..D {
                rhs.column_mut(i).copy_from(&moment.column(2 * i + group));
                if group == 0 {
                    rhs[(2 * i + 1, i)] += lam;
                    if half_step > 0.0 {
                        for c in 0..P {
                            rhs[(c, i)] += lam * half_step * theta[(2 * i + 1, c)];
                        }
                    }
                }
            }
            let mut m = gram.clone();
            for k in 0..P {
                m[(k, k)] += lam;
            }
            let sol = match Cholesky::new(m.clone()) {
                Some(chol) => chol.solve(&rhs),
                None => svd_solve(m, &rhs, lam).ok_or(ModelError::NotPositiveDefinite)?,
            };
            for i in 0..D {
                theta.row_mut(2 * i + group).tr_copy_from(&sol.column(i));
            }
        }
        if theta.iter().all(|v| v.is_finite()) { Ok(theta) } else { Err(ModelError::NotPositiveDefinite) }
    }

    /// Random statistics, solved by the replay, by nalgebra and through the dynamic
    /// [`NormalEquations`]: the same bits, including the consistent prior
    /// (`position_prior_step > 0`) and a Gram matrix so large that Cholesky fails.
    fn check<const D: usize, const N: usize, const P: usize>(seed: u64) {
        let mut rng = TestRng::new(seed);
        for trial in 0..40 {
            let mut fixed = FixedNormalEquations::<N, P>::default();
            let mut dynamic = NormalEquations::new(D);
            let scale = if trial == 7 { 1e150 } else { 1.0 };
            for _ in 0..(10 + trial) {
                let mut x = [1.0; P];
                x[..P - 1].iter_mut().for_each(|v| *v = scale * rng.range(-2.0, 2.0));
                let t: [f64; N] = std::array::from_fn(|_| rng.range(-3.0, 3.0));
                let w = rng.uniform();
                fixed.add(&x, &t, w);
                dynamic.add(&x, &t, w);
            }
            let cfg =
                RegressionConfig { position_prior_step: if trial % 2 == 0 { 0.01 } else { 0.0 }, ..test_config(10) };
            let want = nalgebra_solve::<D, N, P>(&fixed, &cfg).ok();
            let got = fixed.solve::<D>(&cfg);
            let through_dynamic = dynamic.solve(&cfg).ok();
            assert_eq!(want.is_some(), got.is_some(), "D = {D}, trial {trial}");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(want.as_ref().map(|w| bits(w.as_slice())), through_dynamic.map(|t| bits(t.as_slice())));
            if let (Some(w), Some(g)) = (want, got) {
                assert_eq!(bits(w.as_slice()), bits(g.as_slice()), "D = {D}, trial {trial}");
            }
        }
    }

    /// The residual sd from the sums equals the one summed over the samples themselves.
    #[test]
    fn residual_sd_from_the_sums_equals_the_direct_one() {
        let mut rng = TestRng::new(11);
        let mut ne = FixedNormalEquations::<4, 7>::default();
        let mut data = Vec::new();
        for _ in 0..60 {
            let mut x = [1.0; 7];
            x[..6].iter_mut().for_each(|v| *v = rng.range(-2.0, 2.0));
            // A linear target plus noise of sd 0.1 per row.
            let t: [f64; 4] = std::array::from_fn(|r| x[r] * (r as f64 + 1.0) - x[5] + 0.1 * rng.range(-1.7, 1.7));
            let w = rng.uniform();
            ne.add(&x, &t, w);
            data.push((x, t, w));
        }
        let theta = ne.solve::<2>(&test_config(10)).unwrap();
        for r in 0..4 {
            let (mut ss, mut wsum) = (0.0, 0.0);
            for (x, t, w) in &data {
                let pred: f64 = (0..7).map(|i| theta[(r, i)] * x[i]).sum();
                ss += w * (t[r] - pred).powi(2);
                wsum += w;
            }
            let direct = (ss / wsum).sqrt();
            let from_sums = ne.residual_sd(&theta, r);
            assert!((direct - from_sums).abs() < 1e-9 * direct.max(1e-3), "row {r}: {direct} vs {from_sums}");
            if r % 2 == 1 {
                // The q̈ rows' prior is broad: their residual is the noise's.
                assert!(direct > 0.01 && direct < 0.2, "row {r}: the noise is there: {direct}");
            }
        }
    }

    #[test]
    fn fixed_solve_equals_nalgebra_bit_for_bit() {
        check::<1, 2, 4>(1);
        check::<2, 4, 7>(2);
        check::<3, 6, 10>(3);
        check::<4, 8, 13>(4);
        check::<8, 16, 25>(8);
    }
}
