//! Scenario files: which model, initial conditions, estimator, controller, integration and
//! noise. Read in two steps: the TOML (with spans) first, then, once the design is known,
//! the expressions and the dimensions, so every error points into the file.

use crate::diagnostics::{read_text, InputError};
use crate::model::load::Cx;
use serde::Deserialize;
use serde_spanned::Spanned;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Largest scenario file accepted, in bytes.
pub const SCENARIO_FILE_LIMIT: u64 = 1 << 20;
/// Most samples × columns a run may record (the CSV and the plots are built from them).
pub const MAX_RECORDED_VALUES: u64 = 50_000_000;
/// Most integration steps a fixed-step run may take.
pub const MAX_FIXED_STEPS: f64 = 2.0e8;

pub(crate) type SpannedValue = Spanned<toml::Value>;

/// The raw scenario file.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// Model file, relative to the scenario file, or a bundled model name.
    pub model: Spanned<String>,
    /// Free text.
    pub description: Option<String>,
    /// Design options.
    #[serde(default)]
    pub design: RawDesign,
    /// The plant.
    pub plant: Spanned<RawPlant>,
    /// The observer.
    pub observer: Spanned<RawObserver>,
    /// The estimator (the GPEBO's; optional when `[observer] kind` is another observer).
    #[serde(default)]
    pub estimator: Option<Spanned<RawEstimator>>,
    /// The controller (required when the model has inputs): input name ↦ law.
    pub controller: Option<Spanned<BTreeMap<Spanned<String>, SpannedValue>>>,
    /// Named constants for the controller laws (numbers, or expressions in the model's
    /// parameters and earlier constants).
    #[serde(default)]
    pub constants: BTreeMap<Spanned<String>, SpannedValue>,
    /// Integration and sampling.
    pub simulation: Spanned<RawSimulation>,
    /// Measurement noise: `seed`, and output name ↦ standard deviation.
    pub noise: Option<Spanned<BTreeMap<Spanned<String>, SpannedValue>>>,
    /// Bounds on signals that end the run as a failure when left.
    #[serde(default)]
    pub limits: BTreeMap<Spanned<String>, Spanned<Vec<f64>>>,
    /// What `gpebo sweep` and `gpebo compare` vary when no `--vary` is given.
    pub sweep: Option<Spanned<RawSweep>>,
}

/// `[sweep]`.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawSweep {
    /// Specifications, as `--vary` takes them (`x0_hat=ball(0.1|1|10)`).
    #[serde(default)]
    pub vary: Vec<Spanned<String>>,
}

/// `[design]`.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
pub struct RawDesign {
    /// Search from scratch instead of the model's `[proposed] phi`.
    #[serde(default)]
    pub ignore_proposed: bool,
    /// Leave a measured state's linear terms in `L` (an output injection), see
    /// [`crate::immersion::Options::measured_in_w`].
    #[serde(default)]
    pub measured_in_l: bool,
    /// Bound on extra coordinates.
    pub max_extra: Option<usize>,
    /// Bound on monomial degree.
    pub max_degree: Option<u32>,
    /// Use the structure of Φ in the regression (default true).
    pub structured_regression: Option<bool>,
    /// Add the relations the coordinates imply by themselves (default true).
    #[serde(default)]
    pub auto_relations: Option<bool>,
}

/// `[plant]`.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// Initial state.
    pub x0: Spanned<Vec<f64>>,
    /// Parameter values of the true plant that differ from the model's.
    #[serde(default)]
    pub parameters: BTreeMap<Spanned<String>, Spanned<f64>>,
}

/// `[observer]`.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawObserver {
    /// `ξ(0)`, in the design's coordinates.
    pub xi0: Option<Spanned<Vec<f64>>>,
    /// An initial estimate of the state: `ξ(0) = z(x̂(0)) = col(x̂(0), φ(x̂(0)))`, so that
    /// `θ̂(0) = 0` means `x̂(0) = x0_hat` (the same starting point as another observer's).
    pub x0_hat: Option<Spanned<Vec<f64>>>,
    /// Which observer runs: `gpebo` (default), `ekf`, `ukf`.
    pub kind: Option<Spanned<String>>,
    /// What the observer is fed between samples: `continuous` (default) or `sampled`.
    pub measurements: Option<Spanned<String>>,
    /// The EKF's and UKF's `P(0)`: a number (every diagonal entry) or the diagonal.
    #[serde(rename = "P0")]
    pub p0: Option<SpannedValue>,
    /// Their process noise intensity `Q` (diagonal).
    #[serde(rename = "Q")]
    pub q: Option<SpannedValue>,
    /// Their measurement noise covariance `R` (diagonal, one per output).
    #[serde(rename = "R")]
    pub r: Option<SpannedValue>,
    /// The UKF's sigma point spread α (default 1).
    pub alpha: Option<Spanned<f64>>,
    /// The UKF's β (default 2).
    pub beta: Option<Spanned<f64>>,
    /// The UKF's κ (default 0).
    pub kappa: Option<Spanned<f64>>,
}

/// `[estimator]`.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawEstimator {
    /// `gradient`, `ls`, `drem` / `ls+drem`, `kreisselmeier+drem`, `finite-time`.
    pub kind: Spanned<String>,
    /// Gain γ (LS, gradient).
    pub gamma: Option<Spanned<toml::Value>>,
    /// χ0 (LS).
    pub chi0: Option<Spanned<f64>>,
    /// f0 (LS).
    pub f0: Option<Spanned<f64>>,
    /// k in χ = χ0(1 − ‖F‖/k) (LS; default 1/f0).
    pub k: Option<Spanned<f64>>,
    /// Matrix norm of ‖F‖: `spectral` (default) or `frobenius`.
    pub norm: Option<Spanned<String>>,
    /// Initial estimate of η = G(θ): a number for every entry, or a list.
    pub eta0: Option<SpannedValue>,
    /// DREM gains γ_i: a number or a list (one per θ entry estimated).
    pub gamma_i: Option<SpannedValue>,
    /// Kreisselmeier filter pole a.
    pub a: Option<Spanned<f64>>,
    /// finite-time: relative eigenvalue threshold of an excited direction.
    pub delta: Option<Spanned<f64>>,
    /// finite-time: the weight of a sample, `none` (default) or `normalized`.
    pub weighting: Option<Spanned<String>>,
}

/// `[simulation]`.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub struct RawSimulation {
    /// Horizon (s).
    pub t_end: Spanned<f64>,
    /// `rk4` or `dopri5`.
    #[serde(default = "default_method")]
    pub method: Spanned<String>,
    /// RK4 step.
    pub dt: Option<Spanned<f64>>,
    /// Output sample period.
    pub sample: Spanned<f64>,
    /// Dormand–Prince relative tolerance.
    pub rtol: Option<Spanned<f64>>,
    /// Dormand–Prince absolute tolerance.
    pub atol: Option<Spanned<f64>>,
    /// Magnitude above which a signal counts as blown up (default 1e12).
    pub blow_up: Option<Spanned<f64>>,
}

fn default_method() -> Spanned<String> {
    Spanned::new(0..0, "rk4".to_string())
}

/// A scenario file read from disk, before it is resolved against its design.
#[derive(Debug)]
pub struct ScenarioFile {
    /// Path as given.
    pub path: String,
    /// The text (for located errors).
    pub src: Arc<String>,
    /// Parsed TOML.
    pub raw: RawScenario,
    /// The model's path resolved relative to the scenario (or the bundled name).
    pub model_ref: String,
    source: ModelSource,
}

/// Where a scenario's model comes from, decided once: a path relative to the scenario file
/// (never to the current directory), or else a bundled name.
#[derive(Debug, Clone)]
enum ModelSource {
    File(PathBuf),
    Bundled(&'static str, &'static str),
}

impl ScenarioFile {
    /// Reads a scenario file.
    pub fn read(path: &Path) -> Result<Self, InputError> {
        let src = read_text(path, SCENARIO_FILE_LIMIT)?;
        Self::parse(&path.display().to_string(), src, path.parent())
    }

    /// Parses scenario text; `dir` is where relative model paths start.
    pub fn parse(path: &str, src: Arc<String>, dir: Option<&Path>) -> Result<Self, InputError> {
        let cx = Cx { path, src: &src };
        let raw: RawScenario = toml::from_str(&src).map_err(|e| {
            use crate::model::load::{looks_like_model, looks_like_scenario};
            if looks_like_model(&src) && !looks_like_scenario(&src) {
                return InputError::file(path, "this is a model file, not a scenario file")
                    .with_help(format!("`gpebo design {path}` designs its observer; to simulate it, write a scenario that names it (`gpebo new NAME` writes a model and a scenario that run as written)"));
            }
            cx.toml_error(&e)
        })?;
        let given = raw.model.get_ref();
        let rel: PathBuf = dir.map_or_else(|| PathBuf::from(given), |d| d.join(given));
        let source = match crate::files::exists(&rel) {
            Ok(false) => match crate::model::bundled::find(given) {
                Some((name, text)) => ModelSource::Bundled(name, text),
                None => ModelSource::File(rel),
            },
            // Present, or there but unreadable: the read says which.
            _ => ModelSource::File(rel),
        };
        let model_ref = match &source {
            ModelSource::File(p) => p.display().to_string(),
            ModelSource::Bundled(..) => given.clone(),
        };
        Ok(ScenarioFile {
            path: path.to_string(),
            src,
            raw,
            model_ref,
            source,
        })
    }

    /// Loads the scenario's model. A file that does not look like a model is reported by
    /// its path alone: its lines are not shown (a scenario may name any file, e.g.
    /// `/etc/shadow`).
    pub fn load_model(&self) -> Result<crate::model::Model, InputError> {
        match &self.source {
            ModelSource::Bundled(name, text) => crate::model::parse_model(
                &format!("<bundled>/{name}.toml"),
                Arc::new(text.to_string()),
            ),
            ModelSource::File(p) => match crate::files::exists(p) {
                Ok(false) => Err(InputError::file(
                    &p.display().to_string(),
                    format!("no such file ({}), and not a bundled model", p.display()),
                )
                .with_help(
                    "a scenario's `model` is a path relative to the scenario file, or the name of a bundled model (see `gpebo models`)",
                )),
                Err(e) => Err(InputError::file(
                    &p.display().to_string(),
                    format!("cannot read: {}", crate::files::describe(&e)),
                )),
                Ok(true) => crate::model::load::load_referenced_model(p),
            },
        }
    }

    /// Located error at a span of this file.
    pub fn at(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> InputError {
        InputError::at(&self.path, &self.src, span, msg)
    }

    pub(crate) fn cx(&self) -> Cx<'_> {
        Cx {
            path: &self.path,
            src: &self.src,
        }
    }
}
