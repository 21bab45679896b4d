//! The GP inverse dynamics as the controller's model (thesis §4.4, A.6).
//!
//! The ProMP controller computes a *desired joint acceleration* instead of a torque: its local
//! model is the kinematic one of A.6, `B'` selecting the `q̈` rows (`B'_{2i+1, i} = 1`, so
//! `B'⁺ = B'ᵀ`) and `h' = [q̇_i; 0]`, so that `u_MB` and the motor noise `B'⁺ L ξ` are
//! accelerations ([`Signal::Acceleration`]). [`DynamicsModel::inverse_dynamics`] then maps
//! `(y, q̈_des)` to the torque through the GPs. The kinematic model also steps the PD
//! backup's shadow rollout: the shadow moves with the commanded accelerations (the plan the
//! inverse model is asked to realise).

use super::GpInverseDynamics;
use crate::model::{DynamicsModel, LocalModel, Prediction, Signal};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};

impl<T: Real> DynamicsModel<T> for GpInverseDynamics {
    /// The A.6 matrices at a finite `y` of length 2D (any other state is answered by
    /// [`Model`](crate::model::Model)'s dispatch with the all-zero local model).
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let (d, n) = (self.dof(), 2 * self.dof());
        *out = LocalModel::new(d);
        for i in 0..d {
            out.b[(2 * i + 1) * d + i] = T::one();
            out.b_pinv[i * n + 2 * i + 1] = T::one();
            out.h[2 * i] = y[2 * i + 1];
        }
    }

    /// The GPs learned `u` from the forward-difference acceleration of the step that starts at
    /// the queried state.
    fn prediction(&self) -> Prediction {
        Prediction::StepAverage
    }

    /// The controller's signal is a desired acceleration.
    fn signal(&self) -> Signal {
        Signal::Acceleration
    }

    fn inverse_dynamics(&self, y: &[T], qdd: &[T], u: &mut [T]) {
        let d = self.dof();
        // On the stack: this runs twice per rollout-step.
        let mut y64 = [0.0; MAX_STATE];
        for (o, v) in y64.iter_mut().zip(y) {
            *o = v.to_f64();
        }
        let mut a = [0.0; MAX_LINKS];
        for (a, q) in a.iter_mut().zip(qdd) {
            *a = q.to_f64();
        }
        let mut out = [0.0; MAX_LINKS];
        self.inverse(&y64[..2 * d], &a[..d], &mut out[..d]);
        for (u, o) in u.iter_mut().zip(&out[..d]) {
            *u = T::of(*o);
        }
    }
}
