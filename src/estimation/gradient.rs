//! Gradient (steepest-descent) estimator.

use super::{check_dim, check_finite_vec, Estimator, EstimatorConfigError, Gain};

/// Gradient estimator ("gradient"): `η̂' = Γ ψᵀ (Y − ψ η̂)`, `η̂(0) = η0`,
/// with `Γ` diagonal (one scalar or one gain per entry).
///
/// The cheapest member (O(p·m) per call, state = η̂ only), but its
/// convergence rate depends on the excitation level and it couples all
/// entries, unlike the DREM variants.
#[derive(Debug, Clone)]
pub struct Gradient {
    p: usize,
    m: usize,
    gamma: Vec<f64>,
    eta0: Vec<f64>,
    /// Prediction error `Y − ψ η̂` (length p).
    err: Vec<f64>,
}

impl Gradient {
    /// Validated constructor for `p` equations; `m` is `eta0.len()`.
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError`] if `p` or `m` is zero, a gain is not finite
    /// and > 0 (or a per-entry gain has the wrong length), or `eta0` has a
    /// non-finite entry.
    pub fn try_new(
        p: usize,
        gamma: impl Into<Gain>,
        eta0: Vec<f64>,
    ) -> Result<Self, EstimatorConfigError> {
        let m = eta0.len();
        check_dim("p", p)?;
        check_dim("m", m)?;
        let gamma = gamma.into().expand("gamma", m)?;
        check_finite_vec("eta0", &eta0, m)?;
        Ok(Self {
            p,
            m,
            gamma,
            eta0,
            err: vec![0.0; p],
        })
    }

    /// As [`Gradient::try_new`].
    ///
    /// # Panics
    ///
    /// If the configuration is invalid.
    pub fn new(p: usize, gamma: impl Into<Gain>, eta0: Vec<f64>) -> Self {
        match Self::try_new(p, gamma, eta0) {
            Ok(s) => s,
            Err(e) => panic!("invalid gradient configuration: {e}"),
        }
    }

    /// Number of equations p.
    pub fn p(&self) -> usize {
        self.p
    }

    /// Number of parameters m.
    pub fn m(&self) -> usize {
        self.m
    }
}

impl Estimator for Gradient {
    fn state_dim(&self) -> usize {
        self.m
    }

    fn init(&self, s: &mut [f64]) {
        s.copy_from_slice(&self.eta0);
    }

    fn derivative(&mut self, s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]) {
        let (p, m) = (self.p, self.m);
        debug_assert_eq!(s.len(), m);
        debug_assert_eq!(y.len(), p);
        debug_assert_eq!(psi.len(), p * m);
        for r in 0..p {
            let row = &psi[r * m..(r + 1) * m];
            self.err[r] = y[r] - row.iter().zip(s).map(|(a, b)| a * b).sum::<f64>();
        }
        for j in 0..m {
            let mut acc = 0.0;
            for r in 0..p {
                acc += psi[r * m + j] * self.err[r];
            }
            ds[j] = self.gamma[j] * acc;
        }
    }

    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        eta.copy_from_slice(s);
    }

    fn name(&self) -> &'static str {
        "gradient"
    }

    fn entry_name(&self, k: usize) -> String {
        format!("η̂{} (the estimate of entry {} of G(θ))", k + 1, k + 1)
    }
}
