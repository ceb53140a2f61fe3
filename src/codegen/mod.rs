//! Code generation: one discrete step of a design's GPEBO and its estimator as C99 (one `.h`
//! and one `.c`) or as a `no_std` Rust crate, computing what the runtime
//! [`crate::observer::Observer`] computes (zero-order hold, one step of the chosen method per
//! sample), operation for operation.
//!
//! - The expressions (`W`'s non-zero entries, `L`, `Y`, `ψ`, the reconstruction maps, the
//!   recovery of θ entries from products) are compiled into [`crate::compile::Tape`]s exactly
//!   as [`crate::observer::Gpebo`] compiles them, and each tape is written out as
//!   straight-line code, one local per register ([`tape`]): common subexpressions shared,
//!   constants folded, integer powers by multiplication.
//! - The layout is the runtime's: only the varying entries of `Φ` of the rows the regression
//!   and `x̂` need are in the state, and products with structurally constant entries of `Φ`
//!   (0 or 1) are not written.
//! - The estimator ([`estimators`]) is the runtime's, fully unrolled: least squares with
//!   bounded-gain forgetting, DREM with the warm-started Jacobi eigen solver (the spectral
//!   norm and the division-free adjugate), the gradient estimator, the finite-time least
//!   squares (equilibrated `Ω`, warm-started Jacobi with the relative threshold) and
//!   Kreisselmeier + DREM.
//!
//! ```no_run
//! use gpebo::codegen::{generate, CodegenOptions, Lang};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let design: gpebo::Design = todo!();
//! # let estimator: gpebo::EstimatorConfig = todo!();
//! let opts = CodegenOptions::new(Lang::C, 1e-3);
//! let xi0 = vec![0.0; design.immersion.nz()];
//! for f in generate(&design, &estimator, &xi0, &opts)? {
//!     println!("{}: {} bytes", f.name, f.text.len());
//! }
//! # Ok(()) }
//! ```

mod c;
mod emit;
pub mod estimators;
mod plan;
mod rust;
pub mod tape;
mod tridiagonal;

use crate::design::Design;
use crate::estimation::{EstimatorConfig, EstimatorKind};
use crate::files::{OutputSet, SetError, SetKind};
use crate::observer::StepMethod;
use std::path::Path;

/// The target language.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lang {
    /// C99: `PREFIX.h`, `PREFIX.c`, `example_main.c`.
    C,
    /// Rust: `Cargo.toml`, `lib.rs` (`no_std`), `example_main.rs`.
    Rust,
}

/// The floating-point type of the generated code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Float {
    /// `double` / `f64` (the runtime's: results agree to rounding).
    #[default]
    F64,
    /// `float` / `f32` (for FPUs without double precision; results deviate).
    F32,
}

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct CodegenOptions {
    /// The language.
    pub lang: Lang,
    /// The step: the sample period of the data the step is fed with.
    pub dt: f64,
    /// The integration method of one step (inputs held over the step).
    pub method: StepMethod,
    /// The floating-point type.
    pub float: Float,
    /// Prefix of every generated C name and name of the Rust crate (an identifier).
    pub prefix: String,
    /// Fold the model's parameter values into the code instead of taking them at `init`.
    pub fold_parameters: bool,
    /// Fold the estimator's gains into the code instead of taking them at `init` (a
    /// `gains` struct with the configured values as defaults).
    pub fold_gains: bool,
    /// Also generate this controller (`control`: `u` from the estimates at the last sample).
    pub controller: Option<ControllerSpec>,
}

/// A scenario's controller, to generate beside the observer: one law per input over the
/// measured outputs `y`, the estimates (`x1_hat`, ..., `phi1_hat`), `t` and the parameters,
/// with the scenario's `[constants]` folded.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSpec {
    /// The laws, one per input of the model, over the scenario's symbols.
    pub laws: Vec<crate::expr::Expr>,
    /// The values of the controller's constants (folded into the code).
    pub constants: Vec<(crate::expr::SymId, f64)>,
    /// Symbols of the scenario's table.
    pub nsym: usize,
}

impl ControllerSpec {
    /// The controller of `sc`.
    ///
    /// # Errors
    ///
    /// [`CodegenError::Unsupported`]: the model has no input, or a law reads a true state
    /// (a simulation may, a deployed controller cannot).
    pub fn of(sc: &crate::simulation::Scenario) -> Result<ControllerSpec, CodegenError> {
        let model = &sc.design.model;
        if model.inputs.is_empty() {
            return Err(CodegenError::Unsupported(
                "--with-controller: the model has no inputs, so there is no controller to generate"
                    .into(),
            ));
        }
        if sc.uses_true_state {
            return Err(CodegenError::Unsupported(
                "--with-controller: the scenario's controller reads true states (x1, ...), which a deployed controller does not have; write it in the estimates (x1_hat, ...)".into(),
            ));
        }
        let base = crate::observer::RuntimeSymbols::of(&sc.design).table.len();
        let constants = sc
            .model_values
            .iter()
            .enumerate()
            .skip(base)
            .filter(|(_, v)| v.is_finite())
            .map(|(i, v)| (crate::expr::SymId(i as u32), *v))
            .collect();
        Ok(ControllerSpec {
            laws: sc.controller.clone(),
            constants,
            nsym: sc.symbols.len(),
        })
    }
}

impl CodegenOptions {
    /// `lang` with step `dt`, RK4, f64, prefix `gpebo_obs`, parameters and gains at run time.
    pub fn new(lang: Lang, dt: f64) -> Self {
        CodegenOptions {
            lang,
            dt,
            method: StepMethod::Rk4,
            float: Float::F64,
            prefix: "gpebo_obs".to_string(),
            fold_parameters: false,
            fold_gains: false,
            controller: None,
        }
    }
}

/// A generated file: its name (relative to the output folder) and its text.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedFile {
    /// File name.
    pub name: String,
    /// Contents.
    pub text: String,
}

/// Why code could not be generated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CodegenError {
    /// The design has no regression equation (nothing estimates θ).
    #[error("the design has no regression equation: there is nothing for an estimator to run on")]
    NoRegression,
    /// The regression is not separable (`Y = ψ G(θ)` does not hold with a known `G`).
    #[error("the regression is non-separable: code generation needs `Y = ψ G(θ)` (a linear or separable regression)")]
    NonSeparable,
    /// Something the generator does not support.
    #[error("not supported by code generation: {0}")]
    Unsupported(String),
    /// A bad option.
    #[error("{0}")]
    Option(String),
    /// The observer could not be built (bad estimator gains, wrong `ξ(0)`).
    #[error(transparent)]
    Observer(#[from] crate::observer::ObserverError),
    /// Writing the files.
    #[error(transparent)]
    Files(#[from] SetError),
    /// Writing one file.
    #[error(transparent)]
    File(#[from] crate::files::FileError),
}

impl CodegenError {
    /// The problem is the request (exit code 2 in the CLI), not the machine.
    pub fn is_usage(&self) -> bool {
        match self {
            CodegenError::Files(e) => e.is_usage(),
            CodegenError::File(_) => false,
            _ => true,
        }
    }
}

/// The estimators code generation supports.
pub const SUPPORTED_ESTIMATORS: [EstimatorKind; 5] = [
    EstimatorKind::LsDrem,
    EstimatorKind::LeastSquares,
    EstimatorKind::Gradient,
    EstimatorKind::FiniteTime,
    EstimatorKind::KreisselmeierDrem,
];

/// Generates the files for `design` with `estimator`; `xi0` is the `ξ(0)` the example
/// program passes to `init` (the generated `init` takes it as an argument).
///
/// # Errors
///
/// [`CodegenError`]: no or a non-separable regression, an unsupported estimator, a bad
/// option or `ξ(0)`.
pub fn generate(
    design: &Design,
    estimator: &EstimatorConfig,
    xi0: &[f64],
    opts: &CodegenOptions,
) -> Result<Vec<GeneratedFile>, CodegenError> {
    check_options(opts)?;
    let plan = plan::Plan::new(design, estimator, xi0, opts)?;
    Ok(match opts.lang {
        Lang::C => c::files(&plan)?,
        Lang::Rust => rust::files(&plan)?,
    })
}

/// Operation counts of the generated step (one call of `step` after the first), for the
/// benchmark report: the tapes' arithmetic per evaluation times the evaluations per step, plus
/// an estimate of the unrolled estimator code (Jacobi counted for one sweep).
pub fn operation_counts(
    design: &Design,
    estimator: &EstimatorConfig,
    xi0: &[f64],
    opts: &CodegenOptions,
) -> Result<String, CodegenError> {
    check_options(opts)?;
    let plan = plan::Plan::new(design, estimator, xi0, opts)?;
    Ok(plan.op_report())
}

fn check_options(opts: &CodegenOptions) -> Result<(), CodegenError> {
    if !(opts.dt.is_finite() && opts.dt > 0.0) {
        return Err(CodegenError::Option(format!(
            "the step dt must be finite and > 0, got {}",
            opts.dt
        )));
    }
    let p = &opts.prefix;
    let ok = p.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && p.len() <= 40;
    if !ok {
        return Err(CodegenError::Option(format!(
            "the prefix `{p}` is not an identifier (letters, digits and `_`, starting with a letter, at most 40 characters)"
        )));
    }
    if emit::is_keyword(p) {
        return Err(CodegenError::Option(format!(
            "the prefix `{p}` is a C or Rust keyword"
        )));
    }
    Ok(())
}

/// The file names a language writes (the output set's own files).
pub fn file_names(lang: Lang, prefix: &str) -> Vec<String> {
    match lang {
        Lang::C => vec![
            format!("{prefix}.h"),
            format!("{prefix}.c"),
            "example_main.c".to_string(),
        ],
        Lang::Rust => vec![
            "Cargo.toml".to_string(),
            "lib.rs".to_string(),
            "example_main.rs".to_string(),
        ],
    }
}

/// Writes `files` into folder `dir` as one set: all of them or none; an existing set is
/// replaced only with `force`.
///
/// # Errors
///
/// [`CodegenError::Files`]: the folder holds generated files and `force` is off, another
/// gpebo run writes there, I/O.
pub fn write_files(files: &[GeneratedFile], dir: &Path, force: bool) -> Result<(), CodegenError> {
    let set = begin_set(files.iter().map(|f| f.name.clone()).collect(), dir, force)?;
    write_into(set, files)
}

/// Starts the output set for `names` in `dir` (the CLI does this before any work, so a wrong
/// folder fails at once).
///
/// # Errors
///
/// As [`write_files`].
pub fn begin_set(names: Vec<String>, dir: &Path, force: bool) -> Result<OutputSet, CodegenError> {
    // The set's names are 'static: a handful of short strings per run.
    let own: Vec<&'static str> = names
        .into_iter()
        .map(|n| &*Box::leak(n.into_boxed_str()))
        .collect();
    let kind = SetKind {
        own: Box::leak(own.into_boxed_slice()),
    };
    Ok(OutputSet::begin(dir, kind, force)?)
}

/// Writes `files` into a begun set and commits it.
///
/// # Errors
///
/// I/O.
pub fn write_into(set: OutputSet, files: &[GeneratedFile]) -> Result<(), CodegenError> {
    for f in files {
        set.write(&f.name, |w| w.write_all(f.text.as_bytes()))?;
    }
    set.commit()?;
    Ok(())
}
