//! Continuous-time parameter estimators for the linear regression
//! `Y(t) = ψ(t) η`, behind one trait.
//!
//! In a GPEBO the unknown η is (part of) the observer's initial condition,
//! and the estimator is an ODE integrated together with plant and observer.
//! [`Estimator`] therefore exposes its state as a flat `f64` slice that the
//! caller embeds into the big state vector handed to an
//! [`crate::integrators::Integrator`].
//!
//! Conventions shared by all members:
//!
//! * `Y` has length `p` (number of equations), `ψ` is `p × m`, row-major.
//! * Symmetric matrices in the state (the LS gain `F`, the Kreisselmeier
//!   matrix `Ω`) are stored as their packed upper triangle (see
//!   [`packed_index`]), which keeps them exactly symmetric under any
//!   integrator and saves almost half of the entries.
//! * Every `derivative` is allocation-free: all scratch lives in the
//!   estimator and is sized in the constructor. The slices' lengths are only
//!   `debug_assert`ed there, because the method sits in the integrator's inner
//!   loop.
//! * Constructors validate every gain and return an
//!   [`EstimatorConfigError`] carrying the offending value.
//!
//! Members: [`Gradient`], [`LeastSquares`] ("ls"), [`Drem`] ("ls+drem"),
//! [`KreisselmeierDrem`] ("kreisselmeier+drem") and [`FiniteTime`] ("finite-time", least
//! squares over the growing window), and [`Fixed`] (a given η̂, for the reconstruction after a batch fit). The eigen-solver behind the
//! spectral norm and the division-free adjugates is [`JacobiEigen`]. Over a whole log, in
//! batch: [`NormalEquations`] (least squares from the normal equations, one pass). LS and
//! LS+DREM take `‖F‖₂`, `det` and the adjugate from [`Tridiagonal`] (a Householder reduction,
//! no eigenvectors).

mod batch;
mod config;
mod drem;
mod finite_time;
mod fixed;
mod gradient;
pub(crate) mod jacobi;
mod kreisselmeier;
mod least_squares;
pub(crate) mod tridiagonal;

pub use batch::{
    BatchError, BatchFit, BatchOptions, NormalEquations, ResidualPass, RssSource,
    UnexcitedDirection, CORRELATED_RESIDUALS,
};
pub use config::{EstimatorConfig, EstimatorKind, FINITE_TIME_DELTA};
pub use drem::{Drem, DremConfig};
pub use finite_time::{FiniteTime, FiniteTimeConfig, Weighting};
pub use fixed::Fixed;
pub use gradient::Gradient;
pub use jacobi::{JacobiEigen, JacobiStats, JacobiThreshold};
// Helpers of the estimators' packed symmetric matrices, reachable for the tests that check
// them against dense formulas; not part of the documented API.
#[doc(hidden)]
pub use jacobi::{
    adjugate_apply, adjugate_from_eigen, eigen_cofactors, pack_upper, packed_index, packed_len,
    unpack_symmetric,
};
pub use kreisselmeier::{KreisselmeierDrem, KreisselmeierDremConfig};
pub use least_squares::{LeastSquares, LeastSquaresConfig};
pub use tridiagonal::{Tridiagonal, TridiagonalStats, MAX_STEPS, MIN_MARGIN};

/// A continuous-time estimator of the constant η in `Y(t) = ψ(t) η`.
pub trait Estimator {
    /// number of f64 state entries
    fn state_dim(&self) -> usize;
    /// write the initial state
    fn init(&self, s: &mut [f64]);
    /// ds/dt given the current regression (Y: p, psi: p*m row-major). Must not allocate (use scratch in self).
    fn derivative(&mut self, s: &[f64], y: &[f64], psi: &[f64], ds: &mut [f64]);
    /// the current estimate of η (length m) from the state s
    fn estimate(&mut self, s: &[f64], eta: &mut [f64]);
    /// a short name ("ls", "drem", ...)
    fn name(&self) -> &'static str;
    /// Appends what the estimator keeps outside its state and that its results depend on
    /// (a warm-started eigen-solver's basis), for a checkpoint.
    fn memory(&self, _out: &mut Vec<f64>) {}
    /// Restores what [`Estimator::memory`] gave.
    fn set_memory(&mut self, _m: &[f64]) {}
    /// What entry `k` of the state is, for a person (`F[1,2]`, "an entry of the gain F"), so
    /// a failure names the quantity, not an index.
    fn entry_name(&self, k: usize) -> String {
        format!("state entry {}", k + 1)
    }
}

/// `(i, j)`, 1-based, of entry `k` of a packed upper triangle of an `m × m` matrix.
pub(crate) fn packed_pair(m: usize, k: usize) -> (usize, usize) {
    let mut k = k;
    for i in 0..m {
        let row = m - i;
        if k < row {
            return (i + 1, i + k + 1);
        }
        k -= row;
    }
    (m, m)
}

/// Which matrix norm bounds the LS gain `F` through the forgetting factor
/// `χ = χ0 (1 − ‖F‖/k)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatrixNorm {
    /// Induced 2-norm, i.e. the largest eigenvalue of the SPD matrix `F`
    /// (the paper's choice). Costs one (warm-started) Jacobi decomposition.
    #[default]
    Spectral,
    /// Frobenius norm `sqrt(Σ F_ij²)`: cheaper, and an upper bound of the
    /// spectral norm, so it keeps `F` a bit smaller.
    Frobenius,
}

/// A positive gain: one value for all entries or one per entry.
#[derive(Debug, Clone, PartialEq)]
pub enum Gain {
    /// The same gain for every entry.
    Scalar(f64),
    /// One gain per entry (a diagonal gain matrix).
    PerEntry(Vec<f64>),
}

impl From<f64> for Gain {
    fn from(v: f64) -> Self {
        Gain::Scalar(v)
    }
}

impl From<Vec<f64>> for Gain {
    fn from(v: Vec<f64>) -> Self {
        Gain::PerEntry(v)
    }
}

impl From<&[f64]> for Gain {
    fn from(v: &[f64]) -> Self {
        Gain::PerEntry(v.to_vec())
    }
}

impl Gain {
    /// Expand to `n` validated (finite, > 0) values.
    ///
    /// # Errors
    ///
    /// [`EstimatorConfigError::LengthMismatch`] for a per-entry gain of the
    /// wrong length; [`EstimatorConfigError::NonFinite`] or
    /// [`EstimatorConfigError::NotPositive`] for a bad value.
    pub fn expand(&self, name: &'static str, n: usize) -> Result<Vec<f64>, EstimatorConfigError> {
        let v = match self {
            Gain::Scalar(g) => vec![*g; n],
            Gain::PerEntry(v) => {
                if v.len() != n {
                    return Err(EstimatorConfigError::LengthMismatch {
                        name,
                        expected: n,
                        got: v.len(),
                    });
                }
                v.clone()
            }
        };
        for &g in &v {
            check_positive(name, g)?;
        }
        Ok(v)
    }
}

/// Invalid estimator settings, detected at construction.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum EstimatorConfigError {
    /// A setting is NaN or infinite.
    #[error("`{name}` must be finite, got {value}")]
    NonFinite {
        /// Name of the setting.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A setting that must be strictly positive is not.
    #[error("`{name}` must be > 0, got {value}")]
    NotPositive {
        /// Name of the setting.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A setting that must be non-negative is negative.
    #[error("`{name}` must be >= 0, got {value}")]
    Negative {
        /// Name of the setting.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The LS norm bound `k` is below `‖F(0)‖ = ‖I/f0‖` (that is `1/f0` for
    /// the spectral norm), so the forgetting factor would start negative.
    #[error("k = {k} must be >= ‖I/f0‖ = {min}")]
    NormBoundTooSmall {
        /// The rejected bound.
        k: f64,
        /// The smallest admissible bound.
        min: f64,
    },
    /// A vector setting has the wrong length.
    #[error("`{name}` has length {got}, expected {expected}")]
    LengthMismatch {
        /// Name of the setting.
        name: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A dimension (`p` or `m`) is zero.
    #[error("dimension `{name}` must be >= 1")]
    ZeroDimension {
        /// Name of the dimension.
        name: &'static str,
    },
    /// A DREM index is not below `m`.
    #[error("DREM index {index} out of range for m = {m}")]
    IndexOutOfRange {
        /// The rejected index.
        index: usize,
        /// Number of parameters.
        m: usize,
    },
    /// A DREM index appears more than once.
    #[error("DREM index {index} appears more than once")]
    DuplicateIndex {
        /// The repeated index.
        index: usize,
    },
    /// The DREM index set is empty.
    #[error("DREM index set is empty")]
    EmptyIndexSet,
}

/// `Ok` iff `value` is finite and > 0.
fn check_positive(name: &'static str, value: f64) -> Result<(), EstimatorConfigError> {
    if !value.is_finite() {
        Err(EstimatorConfigError::NonFinite { name, value })
    } else if value <= 0.0 {
        Err(EstimatorConfigError::NotPositive { name, value })
    } else {
        Ok(())
    }
}

/// `Ok` iff `value` is finite and >= 0.
fn check_non_negative(name: &'static str, value: f64) -> Result<(), EstimatorConfigError> {
    if !value.is_finite() {
        Err(EstimatorConfigError::NonFinite { name, value })
    } else if value < 0.0 {
        Err(EstimatorConfigError::Negative { name, value })
    } else {
        Ok(())
    }
}

/// `Ok` iff `v` has length `n` and only finite entries.
fn check_finite_vec(name: &'static str, v: &[f64], n: usize) -> Result<(), EstimatorConfigError> {
    if v.len() != n {
        return Err(EstimatorConfigError::LengthMismatch {
            name,
            expected: n,
            got: v.len(),
        });
    }
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(EstimatorConfigError::NonFinite { name, value }),
        None => Ok(()),
    }
}

/// `Ok` iff `n >= 1`.
fn check_dim(name: &'static str, n: usize) -> Result<(), EstimatorConfigError> {
    if n == 0 {
        Err(EstimatorConfigError::ZeroDimension { name })
    } else {
        Ok(())
    }
}

/// Validate a DREM index set (`None` = all `m` indices, in order).
fn check_indices(indices: Option<&[usize]>, m: usize) -> Result<Vec<usize>, EstimatorConfigError> {
    let Some(idx) = indices else {
        return Ok((0..m).collect());
    };
    if idx.is_empty() {
        return Err(EstimatorConfigError::EmptyIndexSet);
    }
    let mut seen = vec![false; m];
    for &index in idx {
        if index >= m {
            return Err(EstimatorConfigError::IndexOutOfRange { index, m });
        }
        if seen[index] {
            return Err(EstimatorConfigError::DuplicateIndex { index });
        }
        seen[index] = true;
    }
    Ok(idx.to_vec())
}

#[cfg(test)]
mod packed_tests {
    #[test]
    fn packed_pair_inverts_packed_index() {
        for m in 1..6 {
            for i in 0..m {
                for j in i..m {
                    let k = super::packed_index(m, i, j);
                    assert_eq!(super::packed_pair(m, k), (i + 1, j + 1));
                }
            }
        }
    }
}
