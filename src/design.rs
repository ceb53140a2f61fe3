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
    // A bounded Schur iteration (30 sweeps per eigenvalue, LAPACK's budget): the unbounded
    // one of `complex_eigenvalues` ran for minutes on an 80-state chain, whose eigenvalues
    // all have modulus 1 (nalgebra's QR has no exceptional shifts). Without convergence, the
    // rate from the growth of `e^{Wt}` itself.
    let rate = match nalgebra::linalg::Schur::try_new(mat.clone(), f64::EPSILON, 30 * nz) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|l| l.re)
            .fold(f64::NEG_INFINITY, f64::max),
        None => rate_by_squaring(mat)?,
    };
    rate.is_finite().then_some(rate)
}

/// `lim ln‖e^{Wt}‖ / t`, the largest real part of `W`'s eigenvalues, from `e^{Wh}` (its
/// Taylor series, `h‖W‖ ≤ 1/2`) squared 60 times, each square scaled back to a largest entry
/// of 1 with the logarithm of the scale kept: at `t = h·2⁶⁰` a Jordan block's polynomial
/// factor is below 1e-15 of the rate.
fn rate_by_squaring(w: nalgebra::DMatrix<f64>) -> Option<f64> {
    let n = w.nrows();
    let norm = w.row_iter().map(|r| r.abs().sum()).fold(0.0, f64::max);
    if norm == 0.0 {
        return Some(0.0);
    }
    let h = 0.5 / norm;
    let a = w * h;
    let mut term = nalgebra::DMatrix::<f64>::identity(n, n);
    let mut e = term.clone();
    for k in 1..40 {
        term = &term * &a / k as f64;
        e += &term;
        if term.amax() <= f64::EPSILON * 1e-3 {
            break;
        }
    }
    let (mut log_scale, mut t) = (0.0, h);
    for _ in 0..60 {
        e = &e * &e;
        t *= 2.0;
        let s = e.amax();
        if !(s.is_finite() && s > 0.0) {
            return None;
        }
        e /= s;
        log_scale = 2.0 * log_scale + s.ln();
    }
    Some(log_scale / t)
}

#[cfg(test)]
mod tests {
    use super::rate_by_squaring;
    use nalgebra::DMatrix;

    /// Against eigenvalues known by hand: diagonal, a rotation (modulus 1, real part 0), a
    /// Jordan block (its polynomial factor does not count), a decaying pair, zero, and the
    /// 80-state chain `ẋ_i = x_{i+1}`, `ẋ_80 = −x1` whose eigenvalues are the 80th roots of
    /// −1 (largest real part cos(π/80)), on which the unbounded Schur iteration ran for minutes.
    #[test]
    fn rate_by_squaring_is_the_largest_real_part() {
        let cases: Vec<(DMatrix<f64>, f64)> = vec![
            (DMatrix::from_row_slice(2, 2, &[-0.3, 0.0, 0.0, 0.7]), 0.7),
            (DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]), 0.0),
            (DMatrix::from_row_slice(2, 2, &[0.5, 1.0, 0.0, 0.5]), 0.5),
            (
                DMatrix::from_row_slice(2, 2, &[-1.0, 3.0, -3.0, -1.0]),
                -1.0,
            ),
            (DMatrix::zeros(3, 3), 0.0),
            (
                DMatrix::from_fn(80, 80, |i, j| {
                    if j == i + 1 {
                        1.0
                    } else if i == 79 && j == 0 {
                        -1.0
                    } else {
                        0.0
                    }
                }),
                (std::f64::consts::PI / 80.0).cos(),
            ),
        ];
        for (w, want) in cases {
            let got = rate_by_squaring(w.clone()).unwrap();
            assert!((got - want).abs() < 1e-12, "{got} vs {want} for {w}");
        }
    }
}
