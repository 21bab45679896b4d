//! Global linear regression (thesis §3.1.2): one affine model `ẏ ≈ A y + B u + c` for the
//! whole state space, MAP under the prior of [`super::regression`] with unit weights.
//!
//! Keeps the sufficient statistics `ΦᵀΦ`, `ΦᵀY`, so [`GlobalModel::absorb`] costs
//! `O(new samples · p²)` and never revisits old samples. `B` and `B⁺` do not depend on the
//! state and are computed once per (re)fit.

use nalgebra::DMatrix;

use super::regression::{
    NormalEquations, RegressionConfig, check_dof, check_samples, convert_local_model, fill_input_and_drift, input_dim,
    regression_input, robust_pinv,
};
use super::{DynamicsModel, LocalModel, ModelError, Samples};
use crate::scalar::Real;
use crate::system::MAX_STATE;

/// The globally linear learned model.
#[derive(Clone, Debug)]
pub struct GlobalModel {
    dof: usize,
    cfg: RegressionConfig,
    stats: NormalEquations,
    count: usize,
    /// `θ = [A B c]`, `2D × (3D + 1)`.
    theta: DMatrix<f64>,
    /// `B` and robust `B⁺` of the current `θ` (with `h` unused), ready to copy per query.
    constant: LocalModel<f64>,
}

impl GlobalModel {
    /// Fits `θ` to `samples` (of `D = dof`).
    ///
    /// An empty `samples` is allowed: `θ` is then the prior mean (`q̇` rows `e_{q̇_i}`, the rest
    /// 0), so `B = 0`, `B⁺ = 0`. Errors: `dof` outside `1..=MAX_LINKS` (see
    /// [`check_dof`]), `DimensionMismatch` when `samples.dof() != dof`, `NonFiniteSample` with
    /// the index in `samples`, `NotPositiveDefinite` for a prior variance that is not finite
    /// and `> 0`.
    pub fn fit(dof: usize, samples: &Samples, cfg: &RegressionConfig) -> Result<Self, ModelError> {
        check_dof(dof)?;
        cfg.validate()?;
        let stats = NormalEquations::new(dof);
        let theta = stats.solve(cfg)?;
        let mut model = Self { dof, cfg: cfg.clone(), stats, count: 0, theta, constant: LocalModel::new(dof) };
        model.refresh_constant();
        model.absorb(samples)?;
        Ok(model)
    }

    /// Adds samples and refits `θ`, `B⁺`. All-or-nothing: on error the model is unchanged
    /// (error indices refer to positions in `samples`).
    pub fn absorb(&mut self, samples: &Samples) -> Result<(), ModelError> {
        if samples.is_empty() {
            return Ok(());
        }
        check_samples(self.dof, samples)?;
        let mut stats = self.stats.clone();
        let mut x = vec![0.0; input_dim(self.dof)];
        for s in samples.iter() {
            regression_input(s.y, s.u, &mut x);
            stats.add(&x, s.ydot, 1.0);
        }
        self.theta = stats.solve(&self.cfg)?;
        self.stats = stats;
        self.count += samples.len();
        self.refresh_constant();
        Ok(())
    }

    fn refresh_constant(&mut self) {
        let zero = [0.0; MAX_STATE];
        fill_input_and_drift(self.theta.as_slice(), &zero[..2 * self.dof], &mut self.constant);
        let (n, d) = (self.constant.n, self.constant.d);
        robust_pinv(&self.constant.b, n, d, self.cfg.pinv_rcond, &mut self.constant.b_pinv);
    }

    /// Number of samples absorbed so far.
    pub fn sample_count(&self) -> usize {
        self.count
    }

    /// `θ = [A B c]` (`2D × (3D + 1)`, columns in the order of `x = [y; u; 1]`).
    pub fn theta(&self) -> &DMatrix<f64> {
        &self.theta
    }

    /// Degrees of freedom `D`.
    pub fn dof(&self) -> usize {
        self.dof
    }
}

impl GlobalModel {
    /// The model as the GPU evaluates it in-shader (`global_local` in
    /// `shaders/control.wgsl`), f32, row-major: `B⁺` (`D × 2D`), `A` (`2D × 2D`), `c` (`2D`),
    /// `B` (`2D × D`). `B` and `B⁺` are those of the f32 [`DynamicsModel::local_model`]
    /// (zero when they do not fit f32).
    pub fn device_block(&self) -> Vec<f32> {
        let (n, d) = (2 * self.dof, self.dof);
        let mut constant = LocalModel::<f32>::new(d);
        convert_local_model(&self.constant, &mut constant);
        let mut out = Vec::with_capacity(2 * n * d + n * n + n);
        out.extend_from_slice(&constant.b_pinv[..n * d]);
        out.extend((0..n).flat_map(|i| (0..n).map(move |k| (i, k))).map(|(i, k)| self.theta[(i, k)] as f32));
        out.extend((0..n).map(|i| self.theta[(i, n + d)] as f32));
        out.extend_from_slice(&constant.b[..n * d]);
        out
    }
}

impl<T: Real> DynamicsModel<T> for GlobalModel {
    /// `B`, `B⁺` constant, `h = A y + c` at a finite `y` of length 2D (any other state is
    /// answered by [`Model`](super::Model)'s dispatch with the all-zero local model).
    ///
    /// `h = c + Σ_k A_ik y_k` is summed in `T`, from `A` and `c` rounded once to `T`: in f64
    /// this is the regression's own `h`; in f32 it is what the shader computes on the GPU
    /// (the f32 instantiation mirrors it operation by operation).
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let n = 2 * self.dof;
        convert_local_model(&self.constant, out);
        let d = self.dof;
        let mut finite = true;
        for i in 0..n {
            let mut acc = T::of(self.theta[(i, n + d)]);
            for (k, &yk) in y.iter().enumerate() {
                acc += T::of(self.theta[(i, k)]) * yk;
            }
            out.h[i] = acc;
            finite &= acc.to_f64().is_finite();
        }
        if !finite {
            out.h[..n].fill(T::zero());
        }
    }

    /// Learned from forward differences: the step-averaged derivative from the queried state.
    fn prediction(&self) -> super::Prediction {
        super::Prediction::StepAverage
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;
    use crate::model::regression::test_config;
    use crate::rng::TestRng;
    use crate::system::{LinearSystem, System, rk4};

    /// Piecewise-constant random controls on the preset linear system, `ẏ` by forward
    /// differences over one control step `dt`.
    fn simulate(dt: f64, trajectories: usize, steps: usize, seed: u64) -> Samples {
        let sys = System::Linear(LinearSystem::preset());
        let mut rng = TestRng::new(seed);
        let mut samples = Samples::new(2);
        for _ in 0..trajectories {
            let mut y: Vec<f64> = (0..4).map(|_| rng.range(-1.0, 1.0)).collect();
            for _ in 0..steps {
                let u: Vec<f64> = (0..2).map(|_| rng.range(-3.0, 3.0)).collect();
                let mut next = y.clone();
                rk4(&sys, &mut next, &u, dt, 10);
                let ydot: Vec<f64> = next.iter().zip(&y).map(|(a, b)| (a - b) / dt).collect();
                samples.push(&y, &u, &ydot);
                y = next;
            }
        }
        samples
    }

    /// True `θ = [A B c]` of the preset in the interleaved layout.
    fn true_theta() -> DMatrix<f64> {
        let lin = LinearSystem::preset();
        let mut t = DMatrix::zeros(4, 7);
        for i in 0..2 {
            t[(2 * i, 2 * i + 1)] = 1.0;
            for j in 0..2 {
                t[(2 * i + 1, 2 * j)] = lin.aq[2 * i + j];
                t[(2 * i + 1, 2 * j + 1)] = lin.ad[2 * i + j];
                t[(2 * i + 1, 4 + j)] = lin.bu[2 * i + j];
            }
            t[(2 * i + 1, 6)] = lin.c[i];
        }
        t
    }

    /// Relative Frobenius errors of the `A`, `B`, `c` blocks.
    fn block_errors(est: &DMatrix<f64>, truth: &DMatrix<f64>) -> [f64; 3] {
        let rel =
            |c0: usize, nc: usize| (est.columns(c0, nc) - truth.columns(c0, nc)).norm() / truth.columns(c0, nc).norm();
        [rel(0, 4), rel(4, 2), rel(6, 1)]
    }

    #[test]
    fn global_lr_recovers_linear_system() {
        let cfg = test_config(100);
        let truth = true_theta();
        // The forward difference measures (e^{A dt} − I)/dt ≈ A + A² dt/2: an O(dt) bias of
        // ≈ 0.43·dt relative here (measured: 4.3e-3 for A at dt = 0.01, 8.6e-4 at 2e-3,
        // 4.3e-4 at 1e-3), so the 1e-3 claim needs dt ≤ 2e-3; the test uses 1e-3.
        let coarse = GlobalModel::fit(2, &simulate(0.01, 20, 300, 1), &cfg).unwrap();
        let err_coarse = block_errors(coarse.theta(), &truth);
        let fine = GlobalModel::fit(2, &simulate(1e-3, 20, 300, 1), &cfg).unwrap();
        let err_fine = block_errors(fine.theta(), &truth);
        println!("relative errors [A, B, c]: dt=0.01 {err_coarse:?}, dt=1e-3 {err_fine:?}");
        assert!(err_fine.iter().all(|&e| e < 1e-3), "{err_fine:?}");
        // The bias is real at dt = 0.01 (this is why the fine step is used above).
        assert!(err_coarse.iter().any(|&e| e > 1e-3), "{err_coarse:?}");
        // B and B⁺ of the fit: B⁺B = I.
        let mut lm = LocalModel::<f64>::new(2);
        fine.local_model(&[0.1, 0.2, -0.3, 0.4], &mut lm);
        for a in 0..2 {
            for c in 0..2 {
                let s: f64 = (0..4).map(|i| lm.b_pinv_at(a, i) * lm.b_at(i, c)).sum();
                assert!((s - if a == c { 1.0 } else { 0.0 }).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn absorb_equals_batch_fit() {
        let cfg = test_config(100);
        let samples = simulate(0.01, 6, 100, 3);
        let batch = GlobalModel::fit(2, &samples, &cfg).unwrap();
        let mut online = GlobalModel::fit(2, &samples.slice(0..250), &cfg).unwrap();
        online.absorb(&samples.slice(250..400)).unwrap();
        online.absorb(&samples.slice(400..samples.len())).unwrap();
        assert_eq!(online.sample_count(), samples.len());
        let diff = (batch.theta() - online.theta()).abs().max();
        assert!(diff < 1e-9 * batch.theta().abs().max(), "{diff}");
        // A failing absorb leaves the model as it was.
        let before = online.theta().clone();
        let mut bad = samples.slice(0..3);
        bad.get_mut(2).1[1] = f64::INFINITY;
        assert_eq!(online.absorb(&bad), Err(ModelError::NonFiniteSample { index: 2 }));
        assert_eq!(online.absorb(&simulate(0.01, 1, 2, 4).slice(0..0)), Ok(()));
        let mut other_dof = Samples::new(1);
        other_dof.push(&[0.0; 2], &[0.0], &[0.0; 2]);
        assert_eq!(online.absorb(&other_dof), Err(ModelError::DimensionMismatch { got: 1, expected: 2 }));
        assert_eq!(online.theta(), &before);
        assert_eq!(online.sample_count(), samples.len());
    }

    #[test]
    fn global_model_in_f32_and_degenerate_inputs() {
        let cfg = test_config(100);
        let model = GlobalModel::fit(2, &simulate(0.01, 4, 100, 9), &cfg).unwrap();
        let y = [0.3f64, -0.2, 0.5, 0.1];
        let (mut lm64, mut lm32) = (LocalModel::<f64>::new(2), LocalModel::<f32>::new(2));
        model.local_model(&y, &mut lm64);
        model.local_model(&y.map(|v| v as f32), &mut lm32);
        for k in 0..8 {
            assert!((lm64.b_pinv[k] - lm32.b_pinv[k] as f64).abs() < 1e-5 * lm64.b_pinv[k].abs().max(1.0));
        }
        for k in 0..4 {
            assert!((lm64.h[k] - lm32.h[k] as f64).abs() < 1e-5 * lm64.h[k].abs().max(1.0));
        }
        // Through the model dispatch, which guards the state: non-finite or of the wrong length.
        let guarded = Model::Global(model);
        for y in [&[f64::NAN, 0.0, 0.0, 0.0][..], &[0.0; 5]] {
            DynamicsModel::<f64>::local_model(&guarded, y, &mut lm64);
            assert!(lm64.b.iter().chain(&lm64.b_pinv).chain(&lm64.h).all(|&v| v == 0.0), "{y:?}");
        }
        // No samples: the prior mean, B = 0 so B⁺ = 0.
        let empty = GlobalModel::fit(2, &Samples::new(2), &cfg).unwrap();
        empty.local_model(&y, &mut lm64);
        assert!(lm64.b_pinv.iter().all(|&v| v == 0.0));
        assert_eq!(lm64.h[..4], [y[1], 0.0, y[3], 0.0]);
        assert!(GlobalModel::fit(0, &Samples::new(0), &cfg).is_err());
    }
}
