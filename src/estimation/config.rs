//! One value that names an estimator and its gains, validated once and built into a
//! [`Estimator`] by the constructors' `try_new`.

use super::{
    Drem, DremConfig, Estimator, EstimatorConfigError, FiniteTime, FiniteTimeConfig, Fixed, Gain,
    Gradient, KreisselmeierDrem, KreisselmeierDremConfig, LeastSquares, LeastSquaresConfig,
    Weighting,
};

/// Default relative eigenvalue threshold of the finite-time estimator (the scenario key
/// `delta` defaults to it).
pub const FINITE_TIME_DELTA: f64 = 1e-10;

/// The kinds of estimator, with the name a scenario file uses and a line of help.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EstimatorKind {
    /// `"gradient"`.
    Gradient,
    /// `"ls"`.
    LeastSquares,
    /// `"ls+drem"` (also `"drem"`).
    LsDrem,
    /// `"kreisselmeier+drem"`.
    KreisselmeierDrem,
    /// `"finite-time"`.
    FiniteTime,
    /// `"fixed"`: a given `η̂` (a batch fit's), not estimated. Not a scenario's choice, so
    /// not in [`EstimatorKind::ALL`].
    Fixed,
}

impl EstimatorKind {
    /// Every kind, in the order the help lists them.
    pub const ALL: [EstimatorKind; 5] = [
        EstimatorKind::Gradient,
        EstimatorKind::LeastSquares,
        EstimatorKind::LsDrem,
        EstimatorKind::KreisselmeierDrem,
        EstimatorKind::FiniteTime,
    ];

    /// The name in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Gradient => "gradient",
            EstimatorKind::LeastSquares => "ls",
            EstimatorKind::LsDrem => "ls+drem",
            EstimatorKind::KreisselmeierDrem => "kreisselmeier+drem",
            EstimatorKind::FiniteTime => "finite-time",
            EstimatorKind::Fixed => "fixed",
        }
    }

    /// What it needs, for a person.
    pub fn help(self) -> &'static str {
        match self {
            EstimatorKind::Gradient => "gradient descent: `gamma` (one or one per entry)",
            EstimatorKind::LeastSquares => {
                "least squares with forgetting: `gamma`, `chi0`, `f0`, optional `k`, `norm`"
            }
            EstimatorKind::LsDrem => "LS + DREM: the LS keys and `gamma_i`",
            EstimatorKind::KreisselmeierDrem => "Kreisselmeier extension + DREM: `a`, `gamma_i`",
            EstimatorKind::FiniteTime => "least squares over the growing window: optional `delta`, `weighting` (\"none\" or \"normalized\")",
            EstimatorKind::Fixed => "a given estimate, held (after a batch fit)",
        }
    }

    /// The keys of an `[estimator]` table (besides `kind`) this kind reads. A key it does
    /// not read is an error, not silently ignored.
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            EstimatorKind::Gradient => &["gamma", "eta0"],
            EstimatorKind::LeastSquares => &["gamma", "chi0", "f0", "k", "eta0", "norm"],
            EstimatorKind::LsDrem => &["gamma", "chi0", "f0", "k", "eta0", "norm", "gamma_i"],
            EstimatorKind::KreisselmeierDrem => &["a", "gamma_i", "eta0"],
            EstimatorKind::FiniteTime => &["delta", "eta0", "weighting"],
            EstimatorKind::Fixed => &[],
        }
    }

    /// The kind of a name (`"drem"` is `"ls+drem"`).
    pub fn parse(name: &str) -> Option<EstimatorKind> {
        match name {
            "drem" => Some(EstimatorKind::LsDrem),
            _ => Self::ALL.into_iter().find(|k| k.name() == name),
        }
    }

    /// The accepted names, for an error's help.
    pub fn names_help() -> String {
        let names: Vec<String> = Self::ALL
            .iter()
            .map(|k| format!("\"{}\"", k.name()))
            .collect();
        format!("use {}", names.join(", "))
    }
}

/// An estimator and its gains.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum EstimatorConfig {
    /// Gradient: `γ` and `η̂(0)`.
    Gradient {
        /// γ.
        gamma: Gain,
        /// η̂(0).
        eta0: Vec<f64>,
    },
    /// Least squares with forgetting (Appendix A), "LS only".
    LeastSquares(LeastSquaresConfig),
    /// LS + DREM (Appendix A).
    LsDrem(LeastSquaresConfig, DremConfig),
    /// Kreisselmeier regressor extension + DREM.
    KreisselmeierDrem(KreisselmeierDremConfig),
    /// Least squares over the growing window.
    FiniteTime(FiniteTimeConfig),
    /// A given `η̂` (length m), held: the GPEBO's reconstruction with an `η` fitted
    /// elsewhere (a batch fit over a log).
    Fixed(Vec<f64>),
}

impl EstimatorConfig {
    /// Its kind.
    pub fn kind(&self) -> EstimatorKind {
        match self {
            EstimatorConfig::Gradient { .. } => EstimatorKind::Gradient,
            EstimatorConfig::LeastSquares(_) => EstimatorKind::LeastSquares,
            EstimatorConfig::LsDrem(..) => EstimatorKind::LsDrem,
            EstimatorConfig::KreisselmeierDrem(_) => EstimatorKind::KreisselmeierDrem,
            EstimatorConfig::FiniteTime(_) => EstimatorKind::FiniteTime,
            EstimatorConfig::Fixed(_) => EstimatorKind::Fixed,
        }
    }

    /// The finite-time estimator with its default threshold, for `m` unknowns from zero.
    pub fn finite_time(m: usize) -> Self {
        EstimatorConfig::FiniteTime(FiniteTimeConfig {
            delta: FINITE_TIME_DELTA,
            eta0: vec![0.0; m],
            weighting: Weighting::None,
        })
    }

    /// Where DREM is used and no index set is given, `indices` (the design's: the entries
    /// of `G` that are θ entries or that θ is recovered from).
    pub fn with_default_indices(mut self, indices: &[usize]) -> Self {
        match &mut self {
            EstimatorConfig::LsDrem(_, d) if d.indices.is_none() => {
                d.indices = Some(indices.to_vec())
            }
            EstimatorConfig::KreisselmeierDrem(c) if c.indices.is_none() => {
                c.indices = Some(indices.to_vec())
            }
            _ => {}
        }
        self
    }

    /// Builds the estimator for `p` equations, validating every gain.
    ///
    /// # Errors
    ///
    /// The constructor's [`EstimatorConfigError`].
    pub fn build(&self, p: usize) -> Result<Box<dyn Estimator + Send>, EstimatorConfigError> {
        Ok(match self {
            EstimatorConfig::Gradient { gamma, eta0 } => {
                Box::new(Gradient::try_new(p, gamma.clone(), eta0.clone())?)
            }
            EstimatorConfig::LeastSquares(c) => Box::new(LeastSquares::try_new(p, c.clone())?),
            EstimatorConfig::LsDrem(c, d) => Box::new(Drem::try_new(p, c.clone(), d.clone())?),
            EstimatorConfig::KreisselmeierDrem(c) => {
                Box::new(KreisselmeierDrem::try_new(p, c.clone())?)
            }
            EstimatorConfig::FiniteTime(c) => Box::new(FiniteTime::try_new(p, c.clone())?),
            EstimatorConfig::Fixed(eta) => Box::new(Fixed::try_new(eta.clone())?),
        })
    }
}
