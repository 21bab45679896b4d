//! PLACEHOLDER (being written by a helper).
#[derive(Clone, Debug, PartialEq)]
pub struct RegressionConfig {
    pub neighbours: usize,
    pub qdot_prior_var: f64,
    pub prior_var: f64,
    pub pinv_rcond: f64,
}
