//! A "estimator" that estimates nothing: `η̂` is given and stays. With it the GPEBO's
//! reconstruction `x̂ = D(ξ − Φθ̂)` (and every other route of the design) runs with an `η`
//! fitted elsewhere — a batch fit over a whole log — through the same code as online.

use super::{check_finite_vec, Estimator, EstimatorConfigError};

/// `η̂(t) = η` for all `t`; no state.
#[derive(Debug, Clone, PartialEq)]
pub struct Fixed {
    eta: Vec<f64>,
}

impl Fixed {
    /// A fixed estimate `eta` (every entry finite, at least one).
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError`] for an empty or non-finite `eta`.
    pub fn try_new(eta: Vec<f64>) -> Result<Self, EstimatorConfigError> {
        super::check_dim("m", eta.len())?;
        check_finite_vec("eta", &eta, eta.len())?;
        Ok(Fixed { eta })
    }

    /// The estimate.
    pub fn eta(&self) -> &[f64] {
        &self.eta
    }
}

impl Estimator for Fixed {
    fn state_dim(&self) -> usize {
        0
    }

    fn init(&self, _s: &mut [f64]) {}

    fn derivative(&mut self, _s: &[f64], _y: &[f64], _psi: &[f64], _ds: &mut [f64]) {}

    fn estimate(&mut self, _s: &[f64], eta: &mut [f64]) {
        eta.copy_from_slice(&self.eta);
    }

    fn name(&self) -> &'static str {
        "fixed"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gives_its_eta_and_has_no_state() {
        let mut f = Fixed::try_new(vec![1.0, -2.0]).unwrap();
        assert_eq!(f.state_dim(), 0);
        let mut eta = [0.0; 2];
        f.estimate(&[], &mut eta);
        assert_eq!(eta, [1.0, -2.0]);
        assert!(Fixed::try_new(vec![f64::NAN]).is_err());
        assert!(Fixed::try_new(vec![]).is_err());
    }
}
