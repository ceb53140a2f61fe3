//! The whole design stage: model → immersion → GPEBO structure → regression, verified.

use crate::expr::Expr;
use crate::immersion::{self, Immersion, ImmersionError, Options};
use crate::model::Model;
use crate::observer::{reconstruction, Reconstruction, Structure};
use crate::regression::{self, Regression};
use crate::verify::{verify_identity, IdentityVerification};

/// A complete, verified design.
#[derive(Clone, Debug)]
pub struct Design {
    /// The model.
    pub model: Model,
    /// The immersion.
    pub immersion: Immersion,
    /// Structure of `Φ`.
    pub structure: Structure,
    /// The regression equation.
    pub regression: Regression,
    /// How each state is delivered (or why not).
    pub reconstruction: Reconstruction,
    /// The independent check of the regression identity (direct evaluation, integrated
    /// `Φ`); it agrees with the regression's own verification or [`design`] fails.
    pub independent: IdentityVerification,
    /// When `W` is constant and grows, and leaving the measured states' linear terms in `L`
    /// ([`Options::measured_in_w`] off) gives another constant `W`: that `W`'s rate (the
    /// largest real part of its eigenvalues), for the report to suggest it. `None` otherwise.
    pub rate_with_measured_in_l: Option<f64>,
}

impl Design {
    /// When `W` is constant (its entries depend on the model's parameters only, not on `y`
    /// or `u`): the largest real part of its eigenvalues, i.e. the exponential rate at which
    /// `Φ = e^{Wt}` grows (positive) or decays. `None` when `W` depends on a signal, so its
    /// stability depends on the run (the paper's D5; `gpebo excitation` measures it).
    pub fn constant_w_rate(&self) -> Option<f64> {
        constant_rate(&self.model, &self.immersion.w)
    }

    /// True when the immersion and the regression passed verification.
    pub fn verified(&self) -> bool {
        self.immersion.verification.verified
            && self.immersion.independent.verified
            && ((self.regression.verification.verified && self.independent.verified)
                || self.regression.kind == regression::Kind::NonSeparable)
    }
}

/// Runs the design stage (with the term limit `opts.max_terms`).
pub fn design(model: &Model, opts: &Options) -> Result<Design, ImmersionError> {
    crate::expr::limits::with_max_terms(opts.max_terms, || design_within_limits(model, opts))
}

fn design_within_limits(model: &Model, opts: &Options) -> Result<Design, ImmersionError> {
    let immersion = immersion::immerse(model, opts)?;
    let structure = Structure::from_w(immersion.n, &immersion.w).with_l(&immersion.l);
    let regression = regression::derive(model, &immersion, &structure, opts)?;
    let reconstruction = reconstruction::reconstruct(model, &immersion, &structure, &regression)?;
    let independent = verify_identity(model, &immersion, &regression, opts.points, opts.seed);
    if regression.kind != regression::Kind::NonSeparable
        && regression.verification.verified != independent.verified
    {
        let symbolic = if regression.verification.verified {
            "the expanded form yes".to_string()
        } else {
            format!(
                "the expanded form NO (max relative residual {:.1e})",
                regression.verification.relative_residual
            )
        };
        return Err(ImmersionError::VerifiersDisagree {
            what: "regression",
            symbolic,
            independent: independent.summary(),
        });
    }
    let mut d = Design {
        model: model.clone(),
        immersion,
        structure,
        regression,
        reconstruction,
        independent,
        rate_with_measured_in_l: None,
    };
    if opts.measured_in_w && d.constant_w_rate().is_some_and(|r| r > 0.0) {
        let other = Options {
            measured_in_w: false,
            ..opts.clone()
        };
        if let Ok(im) = immersion::immerse(model, &other) {
            if im.w != d.immersion.w {
                d.rate_with_measured_in_l = constant_rate(model, &im.w);
            }
        }
    }
    Ok(d)
}

/// The largest real part of the eigenvalues of a `W` whose entries depend on parameters
/// only; `None` when one depends on a signal or is not finite.
fn constant_rate(m: &Model, w: &[Vec<Expr>]) -> Option<f64> {
    let nz = w.len();
    let params: Vec<_> = m.parameters.iter().map(|(s, _)| *s).collect();
    let constant = w
        .iter()
        .flatten()
        .all(|e| e.symbols().iter().all(|s| params.contains(s)));
    if !constant || nz == 0 {
        return None;
    }
    let values = m.parameter_values();
    let mat = nalgebra::DMatrix::from_fn(nz, nz, |i, j| w[i][j].eval(&values));
    if mat.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let rate = mat
        .complex_eigenvalues()
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    rate.is_finite().then_some(rate)
}
