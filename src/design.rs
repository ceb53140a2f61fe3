//! The whole design stage: model → immersion → GPEBO structure → regression, verified.

use crate::immersion::{self, Immersion, ImmersionError, Options};
use crate::model::Model;
use crate::observer::{reconstruction, Reconstruction, Structure};
use crate::regression::{self, Regression};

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
}

impl Design {
    /// True when the immersion and the regression passed verification.
    pub fn verified(&self) -> bool {
        self.immersion.verification.verified
            && (self.regression.verification.verified
                || self.regression.kind == regression::Kind::NonSeparable)
    }
}

/// Runs the design stage.
pub fn design(model: &Model, opts: &Options) -> Result<Design, ImmersionError> {
    let immersion = immersion::immerse(model, opts)?;
    let structure = Structure::from_w(immersion.n, &immersion.w).with_l(&immersion.l);
    let regression = regression::derive(model, &immersion, &structure, opts)?;
    let reconstruction = reconstruction::reconstruct(model, &immersion, &structure, &regression)?;
    Ok(Design {
        model: model.clone(),
        immersion,
        structure,
        regression,
        reconstruction,
    })
}
