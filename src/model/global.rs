//! PLACEHOLDER (being written by a helper).
use super::regression::RegressionConfig;
use super::{DynamicsModel, LocalModel, ModelError, Sample};
use crate::scalar::Real;
pub struct GlobalModel;
impl GlobalModel {
    pub fn fit(_dof: usize, _s: &[Sample], _c: &RegressionConfig) -> Result<Self, ModelError> {
        Ok(Self)
    }
    pub fn absorb(&mut self, _s: &[Sample]) -> Result<(), ModelError> {
        Ok(())
    }
    pub fn sample_count(&self) -> usize {
        0
    }
}
impl<T: Real> DynamicsModel<T> for GlobalModel {
    fn local_model(&self, _y: &[T], _o: &mut LocalModel<T>) {}
}
