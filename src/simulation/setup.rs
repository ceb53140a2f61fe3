//! Resolving a scenario against its model's design: dimensions, parameter values, the
//! controller's expressions, the estimator.

use super::scenario::{ScenarioFile, SpannedValue, MAX_FIXED_STEPS, MAX_RECORDED_VALUES};
use crate::design::{design, Design};
use crate::diagnostics::InputError;
use crate::estimation::{
    DremConfig, EstimatorConfig, EstimatorKind, FiniteTimeConfig, Gain, KreisselmeierDremConfig,
    LeastSquaresConfig, MatrixNorm, Weighting,
};
use crate::expr::{Expr, SymId, SymbolKind, SymbolTable};

use crate::immersion::{ImmersionError, Options};
use crate::model::Model;
use crate::observer::{
    Ekf, Gpebo, KalmanConfig, ObserverError, RuntimeSymbols, SigmaPoints, StateObserver, Ukf,
};
use serde_spanned::Spanned;

pub use super::builder::ScenarioBuilder;
pub use crate::estimation::FINITE_TIME_DELTA;
pub use crate::integrators::{DEFAULT_ATOL, DEFAULT_RTOL};

/// Default magnitude above which a signal counts as blown up (the scenario key `blow_up`).
pub const DEFAULT_BLOW_UP: f64 = 1e12;
/// Default seed of the measurement noise.
pub const DEFAULT_SEED: u64 = 1;

pub use crate::integrators::Method;

/// Which observer a scenario runs in its closed loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum ObserverKind {
    /// The design's GPEBO with the scenario's estimator (the default).
    #[default]
    Gpebo,
    /// The continuous–discrete extended Kalman filter ([`Ekf`]).
    Ekf,
    /// The continuous–discrete unscented Kalman filter ([`Ukf`]).
    Ukf,
}

impl ObserverKind {
    /// Every kind, in the order the documentation lists them.
    pub const ALL: [ObserverKind; 3] = [ObserverKind::Gpebo, ObserverKind::Ekf, ObserverKind::Ukf];

    /// The name in a scenario file (`gpebo`, `ekf`, `ukf`).
    pub fn name(self) -> &'static str {
        match self {
            ObserverKind::Gpebo => "gpebo",
            ObserverKind::Ekf => "ekf",
            ObserverKind::Ukf => "ukf",
        }
    }

    /// The kind of a name (case-insensitive).
    pub fn parse(s: &str) -> Option<ObserverKind> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s.trim()))
    }

    /// The kind as a person reads it (`GPEBO`, `EKF`, `UKF`).
    pub fn display(self) -> &'static str {
        match self {
            ObserverKind::Gpebo => "GPEBO",
            ObserverKind::Ekf => "EKF",
            ObserverKind::Ukf => "UKF",
        }
    }
}

/// What the observer is fed between samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Measurements {
    /// `y(t)` and `u(t)` of the simulated plant at every evaluation (the default): an
    /// observer running in continuous time beside the plant, as in the paper.
    #[default]
    Continuous,
    /// The last sample's `y` and `u`, held until the next sample: what an observer on a
    /// sampled rig sees, and what `gpebo estimate` and generated code compute from a log of
    /// the run (zero-order hold). The plant and the controller stay continuous.
    Sampled,
}

impl Measurements {
    /// The scenario file's names.
    pub const NAMES: [&'static str; 2] = ["continuous", "sampled"];

    /// The scenario file's name.
    pub fn name(self) -> &'static str {
        match self {
            Measurements::Continuous => "continuous",
            Measurements::Sampled => "sampled",
        }
    }

    /// Parses a scenario file's name.
    pub fn parse(s: &str) -> Option<Measurements> {
        match s {
            "continuous" => Some(Measurements::Continuous),
            "sampled" => Some(Measurements::Sampled),
            _ => None,
        }
    }
}

/// The Kalman filters' settings of a scenario (`[observer]` `x0_hat`, `P0`, `Q`, `R`,
/// `alpha`, `beta`, `kappa`).
#[derive(Clone, Debug, PartialEq)]
pub struct KalmanSettings {
    /// Initial estimate and covariances.
    pub config: KalmanConfig,
    /// The UKF's sigma points (the EKF ignores them).
    pub sigma_points: SigmaPoints,
}

/// A scenario resolved against its design.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Where the scenario comes from: the file's path, or a label of a scenario built in
    /// code.
    pub source: String,
    /// The design the observer runs.
    pub design: Design,
    /// The simulation's symbols: the regression's plus `t`, the estimates `x_i_hat` and the
    /// controller's constants.
    pub symbols: SymbolTable,
    /// `t`.
    pub t_sym: SymId,
    /// `x1_hat`, ...
    pub xhat_syms: Vec<SymId>,
    /// Estimates of the extra coordinates: `(index k in z, symbol)`, `phi1_hat` and a
    /// readable alias (`sin_x1_hat`) per coordinate.
    pub zhat_syms: Vec<(usize, SymId)>,
    /// Parameter values of the plant, by symbol (model values unless overridden).
    pub plant_values: Vec<f64>,
    /// Parameter values the observer and controller use (the model's), by symbol.
    pub model_values: Vec<f64>,
    /// `x(0)`.
    pub x0: Vec<f64>,
    /// `ξ(0)`.
    pub xi0: Vec<f64>,
    /// The true `θ = ξ(0) − z(0)`.
    pub theta: Vec<f64>,
    /// The GPEBO's estimator (validated: it builds).
    pub estimator: EstimatorConfig,
    /// The observer the closed loop runs.
    pub observer: ObserverKind,
    /// What the observer is fed between samples (`[observer] measurements`).
    pub measurements: Measurements,
    /// The EKF's and UKF's settings, when the scenario gives them.
    pub kalman: Option<KalmanSettings>,
    /// What a sweep of this scenario varies by default (`[sweep] vary`).
    pub sweep: Vec<crate::sweep::Vary>,
    /// Controller law per input.
    pub controller: Vec<Expr>,
    /// The controller reads true states (not realisable; said in the output).
    pub uses_true_state: bool,
    /// Horizon.
    pub t_end: f64,
    /// Sample period of the outputs.
    pub sample: f64,
    /// Integration method.
    pub method: Method,
    /// Magnitude above which a signal counts as blown up.
    pub blow_up: f64,
    /// Noise standard deviation per output, and the seed.
    pub noise: (Vec<f64>, u64),
    /// Bounds on named signals (column name, lower, upper).
    pub limits: Vec<(String, f64, f64)>,
}

/// Why a scenario could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetupError {
    /// Bad input, located.
    #[error("{}", .0.message)]
    Input(InputError),
    /// The model has no verified design.
    #[error("{0}")]
    Design(ImmersionError),
}

impl From<InputError> for SetupError {
    fn from(e: InputError) -> Self {
        SetupError::Input(e)
    }
}

/// What locates an error in a TOML text: a scenario file, or a `--config` file.
trait Locate {
    fn at(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> InputError;
}

impl Locate for ScenarioFile {
    fn at(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> InputError {
        ScenarioFile::at(self, span, msg)
    }
}

impl Locate for crate::model::load::Cx<'_> {
    fn at(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> InputError {
        crate::model::load::Cx::at(self, span, msg)
    }
}

fn number_or_list(
    file: &impl Locate,
    v: &SpannedValue,
    len: usize,
    what: &str,
) -> Result<Vec<f64>, InputError> {
    let bad = || {
        file.at(
            v.span(),
            format!("{what} must be a number or a list of {len} numbers"),
        )
    };
    let num = |x: &toml::Value| match x {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let out = match v.get_ref() {
        toml::Value::Array(a) => {
            if a.len() != len {
                return Err(file.at(
                    v.span(),
                    format!("{what} has {} entries, expected {len}", a.len()),
                ));
            }
            a.iter()
                .map(num)
                .collect::<Option<Vec<f64>>>()
                .ok_or_else(bad)?
        }
        x => vec![num(x).ok_or_else(bad)?; len],
    };
    if out.iter().any(|x| !x.is_finite()) {
        return Err(file.at(v.span(), format!("{what} must be finite")));
    }
    Ok(out)
}

fn finite(
    file: &impl Locate,
    v: &Spanned<f64>,
    what: &str,
    positive: bool,
) -> Result<f64, InputError> {
    let x = *v.get_ref();
    if !x.is_finite() || (positive && x <= 0.0) {
        let need = if positive {
            "a positive number"
        } else {
            "finite"
        };
        return Err(file.at(v.span(), format!("{what} must be {need}, got {x}")));
    }
    Ok(x)
}

fn vector(
    file: &ScenarioFile,
    v: &Spanned<Vec<f64>>,
    len: usize,
    what: &str,
    hint: &str,
) -> Result<Vec<f64>, InputError> {
    if v.get_ref().len() != len {
        return Err(file
            .at(
                v.span(),
                format!("{what} has {} entries, expected {len}", v.get_ref().len()),
            )
            .with_help(hint.to_string()));
    }
    if let Some(x) = v.get_ref().iter().find(|x| !x.is_finite()) {
        return Err(file.at(v.span(), format!("{what} contains {x}")));
    }
    Ok(v.get_ref().clone())
}

/// The controller: one law per input, the constants' values, whether a law reads true states.
pub(crate) struct Controller {
    pub(crate) laws: Vec<Expr>,
    pub(crate) constants: Vec<(SymId, f64)>,
    pub(crate) uses_true_state: bool,
}

/// What a scenario says, resolved per concern; [`Scenario::assemble`] derives the rest.
pub(crate) struct Parts {
    pub(crate) source: String,
    pub(crate) design: Design,
    pub(crate) symbols: RuntimeSymbols,
    pub(crate) plant_values: Vec<f64>,
    pub(crate) x0: Vec<f64>,
    pub(crate) xi0: Vec<f64>,
    pub(crate) estimator: EstimatorConfig,
    pub(crate) observer: ObserverKind,
    pub(crate) measurements: Measurements,
    pub(crate) kalman: Option<KalmanSettings>,
    pub(crate) sweep: Vec<crate::sweep::Vary>,
    pub(crate) controller: Controller,
    pub(crate) t_end: f64,
    pub(crate) sample: f64,
    pub(crate) method: Method,
    pub(crate) blow_up: f64,
    pub(crate) noise: (Vec<f64>, u64),
    pub(crate) limits: Vec<(String, f64, f64)>,
}

impl Scenario {
    /// Resolves a scenario file: loads its model, designs the observer, checks everything.
    pub fn resolve(file: ScenarioFile) -> Result<Scenario, SetupError> {
        let model = resolve_model(&file)?;
        let design = design(&model, &design_options(&file)).map_err(SetupError::Design)?;
        let n = model.n();
        let nz = design.immersion.nz();
        let raw = &file.raw;
        let plant_values = plant_parameters(&file, &model)?;
        let x0 = vector(
            &file,
            &raw.plant.get_ref().x0,
            n,
            "x0",
            &format!("one value per state: {}", names(&model, &model.states)),
        )?;
        let coords = design
            .immersion
            .z
            .iter()
            .map(|e| e.to_text(&model.symbols))
            .collect::<Vec<_>>()
            .join(", ");
        let obs = raw.observer.get_ref();
        let obs_span = raw.observer.span();
        let xi0 = match (&obs.xi0, &obs.x0_hat) {
            (Some(v), None) => vector(
                &file,
                v,
                nz,
                "xi0",
                &format!("one value per coordinate of z = ({coords})"),
            )?,
            (None, Some(v)) => {
                let x0_hat = vector(
                    &file,
                    v,
                    n,
                    "x0_hat",
                    &format!("one value per state: {}", names(&model, &model.states)),
                )?;
                let xi0 = xi0_from_estimate(&design, &x0_hat);
                if let Some(bad) = xi0.iter().find(|x| !x.is_finite()) {
                    return Err(file
                        .at(
                            v.span(),
                            format!("the coordinates z = ({coords}) at x0_hat give {bad}"),
                        )
                        .into());
                }
                xi0
            }
            (Some(a), Some(_)) => {
                return Err(file
                    .at(a.span(), "give either xi0 or x0_hat, not both")
                    .with_help("x0_hat sets xi0 = col(x0_hat, phi(x0_hat))")
                    .into())
            }
            (None, None) => {
                return Err(file
                    .at(raw.observer.span(), "[observer] needs xi0 or x0_hat")
                    .with_help(format!(
                        "xi0: one value per coordinate of z = ({coords}); or x0_hat: one per state"
                    ))
                    .into())
            }
        };
        let (kind, kalman) = observer_spec(&file, &model)?;
        let measurements = match &obs.measurements {
            None => Measurements::default(),
            Some(m) => Measurements::parse(m.get_ref()).ok_or_else(|| {
                file.at(m.span(), format!("unknown measurements `{}`", m.get_ref()))
                    .with_help(format!("one of: {}", Measurements::NAMES.join(", ")))
            })?,
        };
        let estimator = match &file.raw.estimator {
            Some(table) => estimator_spec(&file, table, &design, design.regression.g.len())?,
            None if kind == ObserverKind::Gpebo => {
                return Err(InputError::file(
                    &file.path,
                    "the scenario has no [estimator]: the GPEBO needs one",
                )
                .with_help("add [estimator] with kind = \"finite-time\" (or \"ls+drem\", ...; see docs/scenario-files.md)")
                .into())
            }
            None => EstimatorConfig::finite_time(design.regression.g.len())
                .with_default_indices(&crate::observer::drem_indices(&design)),
        };
        let mut symbols = RuntimeSymbols::of(&design);
        let controller = controller(&file, &model, &mut symbols.table)?;
        if kind != ObserverKind::Gpebo {
            if let Some(name) = reads_extra(&controller.laws, &symbols) {
                return Err(file
                    .at(
                        file.raw.controller.as_ref().map_or(obs_span.clone(), |c| c.span()),
                        format!("the controller reads `{name}`, an estimate only the GPEBO gives (the {} estimates x)", kind.display()),
                    )
                    .into());
            }
        }
        let (t_end, sample, method, blow_up) = integration(&file, &design)?;
        let noise = noise(&file, &model)?;
        let limits = limits(&file, &super::Columns::of_kind(&design, kind))?;
        let sweep = sweep_spec(&file, &model)?;
        Scenario::assemble(Parts {
            source: file.path.clone(),
            design,
            symbols,
            plant_values,
            x0,
            xi0,
            estimator,
            observer: kind,
            measurements,
            kalman,
            sweep,
            controller,
            t_end,
            sample,
            method,
            blow_up,
            noise,
            limits,
        })
    }

    /// A scenario built in code around `design` (see [`ScenarioBuilder`] for the defaults).
    pub fn builder(design: Design) -> ScenarioBuilder {
        ScenarioBuilder::new(design)
    }

    /// Derives what every scenario needs from its parts: the true `θ`, the parameter values
    /// of the observer and the plant, and the checks that involve several parts.
    pub(crate) fn assemble(p: Parts) -> Result<Scenario, SetupError> {
        let Parts {
            source,
            design,
            symbols,
            plant_values: plant_values_base,
            x0,
            xi0,
            estimator,
            observer,
            measurements,
            kalman,
            sweep,
            controller,
            t_end,
            sample,
            method,
            blow_up,
            noise,
            limits,
        } = p;
        let model = &design.model;
        if model
            .output_maps
            .iter()
            .any(|h| h.any_symbol(&mut |s| matches!(model.symbols.kind(s), SymbolKind::Input(_))))
        {
            return Err(InputError::file(&source, "an output map depends on an input: the simulator does not solve the algebraic loop y = h(x, u(y))").into());
        }
        let model_values_base = model.parameter_values();
        let theta = true_theta(&design, &x0, &xi0);
        let RuntimeSymbols {
            table: symbols,
            t: t_sym,
            x_hat: xhat_syms,
            z_hat: zhat_syms,
        } = symbols;
        let mut model_values = model_values_base;
        model_values.resize(symbols.len(), f64::NAN);
        let mut plant_values = plant_values_base;
        plant_values.resize(symbols.len(), f64::NAN);
        for (s, v) in &controller.constants {
            model_values[s.index()] = *v;
            plant_values[s.index()] = *v;
        }
        // ξ(0) is a constant of the run (homogeneous rows of nonlinear equations use it).
        for (s, v) in design.regression.xi0.iter().zip(&xi0) {
            model_values[s.index()] = *v;
            plant_values[s.index()] = *v;
        }
        Ok(Scenario {
            source,
            symbols,
            t_sym,
            xhat_syms,
            zhat_syms,
            plant_values,
            model_values,
            x0,
            xi0,
            theta,
            estimator,
            observer,
            measurements,
            kalman,
            sweep,
            controller: controller.laws,
            uses_true_state: controller.uses_true_state,
            t_end,
            sample,
            method,
            blow_up,
            noise,
            limits,
            design,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.design.model
    }

    /// Builds the scenario's observer (its `[observer] kind`): the design's GPEBO with the
    /// model's parameters, the scenario's `ξ(0)` and estimator, or the EKF or UKF with the
    /// scenario's settings.
    pub fn build_observer(&self) -> Box<dyn StateObserver> {
        self.observer_of(self.observer)
            .unwrap_or_else(|e| unreachable!("validated when the scenario was resolved: {e}"))
    }

    /// The layout of this scenario's samples (its observer's columns).
    pub fn columns(&self) -> super::Columns {
        super::Columns::of_kind(&self.design, self.observer)
    }

    /// The same scenario with another observer in the loop (what `compare` does).
    ///
    /// # Errors
    ///
    /// What [`Scenario::observer_of`] says about that observer.
    pub fn with_observer(&self, kind: ObserverKind) -> Result<Scenario, ObserverError> {
        self.observer_of(kind)?;
        let mut sc = self.clone();
        sc.observer = kind;
        let columns = sc.columns();
        sc.limits
            .retain(|(name, _, _)| columns.position(name).is_some());
        Ok(sc)
    }

    /// The same scenario with every observer starting from the estimate `x0_hat`: the
    /// GPEBO's `ξ(0) = col(x0_hat, φ(x0_hat))` (so `θ` changes with it) and the Kalman
    /// filters' `x̂(0)`. A Monte Carlo draw of the initial error is this.
    ///
    /// # Errors
    ///
    /// A wrong length, or coordinates `z` that are not finite at `x0_hat` (a `1/x` at 0).
    pub fn with_x0_hat(&self, x0_hat: &[f64]) -> Result<Scenario, ObserverError> {
        let n = self.design.model.n();
        if x0_hat.len() != n {
            return Err(ObserverError::Length {
                what: "x0_hat",
                got: x0_hat.len(),
                expected: n,
            });
        }
        let xi0 = xi0_from_estimate(&self.design, x0_hat);
        if let Some(bad) = xi0.iter().chain(x0_hat).find(|x| !x.is_finite()) {
            return Err(ObserverError::NonFinite {
                what: "xi0 = z(x0_hat)",
                value: *bad,
            });
        }
        let mut sc = self.clone();
        sc.theta = true_theta(&sc.design, &sc.x0, &xi0);
        // ξ(0) is a constant of the run, as in `assemble`.
        for (s, v) in sc.design.regression.xi0.iter().zip(&xi0) {
            sc.model_values[s.index()] = *v;
            sc.plant_values[s.index()] = *v;
        }
        sc.xi0 = xi0;
        if let Some(k) = &mut sc.kalman {
            k.config.x0_hat = x0_hat.to_vec();
        }
        Ok(sc)
    }

    /// Builds an observer of kind `kind` for this scenario.
    ///
    /// # Errors
    ///
    /// An EKF or UKF asked of a scenario without `P0`, `Q` and `R`, or whose controller
    /// reads an estimate of an extra coordinate (`phi1_hat`, which only the GPEBO gives);
    /// a model without Jacobians (EKF); a GPEBO without a regression to estimate from.
    pub fn observer_of(&self, kind: ObserverKind) -> Result<Box<dyn StateObserver>, ObserverError> {
        let model = &self.design.model;
        let syms = RuntimeSymbols::of(&self.design);
        if kind != ObserverKind::Gpebo {
            if let Some(name) = reads_extra(&self.controller, &syms) {
                return Err(ObserverError::ReadsExtra {
                    observer: kind.display(),
                    name,
                });
            }
        }
        let kalman = || {
            self.kalman.as_ref().ok_or(ObserverError::MissingSettings {
                observer: kind.display(),
                what: "x0_hat, P0, Q and R ([observer] x0_hat, P0, Q, R)",
            })
        };
        Ok(match kind {
            ObserverKind::Gpebo => {
                let mut values = self.model_values.clone();
                values.truncate(syms.table.len());
                let estimator = self
                    .estimator
                    .build(self.design.regression.equations.len())?;
                Box::new(Gpebo::build(
                    &self.design,
                    &syms,
                    estimator,
                    self.estimator.kind().name(),
                    &self.xi0,
                    values,
                ))
            }
            // The filters read the model's parameters (by symbol, the model's own symbols).
            ObserverKind::Ekf => Box::new(Ekf::new(
                model,
                &self.model_values[..model.symbols.len()],
                kalman()?.config.clone(),
            )?),
            ObserverKind::Ukf => {
                let k = kalman()?;
                Box::new(Ukf::new(
                    model,
                    &self.model_values[..model.symbols.len()],
                    k.config.clone(),
                    k.sigma_points,
                )?)
            }
        })
    }
}

/// The first estimate of an extra coordinate (`phi1_hat`, an alias) the laws read.
fn reads_extra(laws: &[Expr], syms: &RuntimeSymbols) -> Option<String> {
    let extra: Vec<SymId> = syms.z_hat.iter().map(|(_, s)| *s).collect();
    laws.iter().find_map(|e| {
        let mut hit = None;
        e.any_symbol(&mut |s| {
            let found = extra.contains(&s);
            if found && hit.is_none() {
                hit = Some(syms.table.name(s).to_string());
            }
            found
        });
        hit
    })
}

/// `[observer] kind`, and the Kalman filters' `x0_hat`, `P0`, `Q`, `R`, `alpha`, `beta`,
/// `kappa`: required by `ekf` and `ukf`, checked whenever given (a GPEBO scenario may carry
/// them for a comparison).
fn observer_spec(
    file: &ScenarioFile,
    model: &Model,
) -> Result<(ObserverKind, Option<KalmanSettings>), InputError> {
    let raw = &file.raw.observer;
    let obs = raw.get_ref();
    let kind = match &obs.kind {
        None => ObserverKind::Gpebo,
        Some(k) => ObserverKind::parse(k.get_ref()).ok_or_else(|| {
            file.at(k.span(), format!("unknown observer `{}`", k.get_ref()))
                .with_help("use \"gpebo\" (the default), \"ekf\" or \"ukf\"")
        })?,
    };
    let (n, p) = (model.n(), model.outputs.len());
    let given = [&obs.p0, &obs.q, &obs.r];
    let any_kalman = given.iter().any(|v| v.is_some());
    if kind == ObserverKind::Gpebo {
        for (v, name) in [
            (&obs.alpha, "alpha"),
            (&obs.beta, "beta"),
            (&obs.kappa, "kappa"),
        ] {
            if let (Some(v), false) = (v, any_kalman) {
                return Err(file
                    .at(v.span(), format!("`{name}` is a setting of the UKF (kind = \"ukf\"), and no P0, Q, R are given"))
                    .with_help("give P0, Q and R for a comparison with the UKF, or remove it"));
            }
        }
    }
    if kind == ObserverKind::Gpebo && !any_kalman {
        return Ok((kind, None));
    }
    let what = kind.display();
    let Some(x0_hat) = &obs.x0_hat else {
        let msg = if kind == ObserverKind::Gpebo {
            "P0, Q and R are the EKF's and UKF's settings; they start from x0_hat".to_string()
        } else {
            format!("the {what} starts from x0_hat: give [observer] x0_hat")
        };
        return Err(file.at(raw.span(), msg).with_help(format!(
            "x0_hat: one value per state ({}); the GPEBO then starts from the same point",
            names(model, &model.states)
        )));
    };
    let x0_hat = vector(file, x0_hat, n, "x0_hat", "one value per state")?;
    let diag = |v: &Option<SpannedValue>, name: &str, len: usize, positive: bool| {
        let Some(v) = v else {
            return Err(file
                .at(raw.span(), format!("the {what} needs `{name}`"))
                .with_help(format!(
                    "{name}: a number (every diagonal entry) or the diagonal, {len} values"
                )));
        };
        let d = number_or_list(file, v, len, name)?;
        if d.iter()
            .any(|x| if positive { *x <= 0.0 } else { *x < 0.0 })
        {
            let need = if positive { "positive" } else { "non-negative" };
            return Err(file.at(v.span(), format!("{name} must be {need}")));
        }
        Ok(d)
    };
    let config = KalmanConfig::new(
        x0_hat,
        diag(&obs.p0, "P0", n, true)?,
        diag(&obs.q, "Q", n, false)?,
        diag(&obs.r, "R", p, true)?,
    );
    let mut sigma_points = SigmaPoints::default();
    for (v, slot, name) in [
        (&obs.alpha, &mut sigma_points.alpha, "alpha"),
        (&obs.beta, &mut sigma_points.beta, "beta"),
        (&obs.kappa, &mut sigma_points.kappa, "kappa"),
    ] {
        if let Some(v) = v {
            *slot = finite(file, v, name, false)?;
        }
    }
    // The filters' own checks, located at the table.
    let values = model.parameter_values();
    Ukf::new(model, &values, config.clone(), sigma_points)
        .map_err(|e| file.at(raw.span(), format!("[observer]: {e}")))?;
    if kind == ObserverKind::Ekf {
        Ekf::new(model, &values, config.clone())
            .map_err(|e| file.at(raw.span(), format!("[observer]: {e}")))?;
    }
    Ok((
        kind,
        Some(KalmanSettings {
            config,
            sigma_points,
        }),
    ))
}

pub use crate::observer::gpebo::coordinate_alias;

fn names(m: &Model, syms: &[SymId]) -> String {
    syms.iter()
        .map(|s| m.name_of(*s))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A file that holds an `[estimator]` table (other tables, e.g. a whole scenario's, are
/// ignored).
#[derive(serde::Deserialize)]
struct EstimatorTable {
    estimator: Spanned<super::scenario::RawEstimator>,
}

/// The estimator of an `[estimator]` table in the TOML text `src` (read from `path`), with
/// the keys and defaults of a scenario's `[estimator]` (see docs/scenario-files.md), for
/// `design`. Every other table of the text is ignored, so a scenario file serves as well.
///
/// # Errors
///
/// A located [`InputError`]: bad TOML, no `[estimator]`, an unknown kind or key, a
/// missing or bad gain.
pub fn estimator_from_toml(
    path: &str,
    src: &std::sync::Arc<String>,
    design: &Design,
) -> Result<EstimatorConfig, InputError> {
    let cx = crate::model::load::Cx { path, src };
    let t: EstimatorTable = toml::from_str(src).map_err(|e| {
        cx.toml_error(&e).with_help(
            "an estimator file holds an [estimator] table with the keys of a scenario's (kind = \"finite-time\", ...; see docs/scenario-files.md)",
        )
    })?;
    estimator_spec(&cx, &t.estimator, design, design.regression.g.len())
}

fn estimator_spec(
    file: &impl Locate,
    table: &Spanned<super::scenario::RawEstimator>,
    design: &Design,
    m: usize,
) -> Result<EstimatorConfig, InputError> {
    let e = table.get_ref();
    let span = table.span();
    let reg = &design.regression;
    if reg.equations.is_empty() {
        return Err(file
            .at(
                span,
                "the design has no separable regression equation to estimate from",
            )
            .with_help(
                "add a relation that is polynomial in the states (see docs/model-files.md)",
            ));
    }
    let need = |v: &Option<Spanned<f64>>, name: &str| -> Result<f64, InputError> {
        let v = v.as_ref().ok_or_else(|| {
            file.at(
                span.clone(),
                format!("estimator `{}` needs `{name}`", e.kind.get_ref()),
            )
        })?;
        finite(file, v, name, true)
    };
    let eta0 = match &e.eta0 {
        Some(v) => number_or_list(file, v, m, "eta0")?,
        None => vec![0.0; m],
    };
    let gamma_value = |name: &str| -> Result<Gain, InputError> {
        let v = e.gamma.as_ref().ok_or_else(|| {
            file.at(
                span.clone(),
                format!("estimator `{}` needs `gamma`", e.kind.get_ref()),
            )
        })?;
        let g = number_or_list(file, v, m, name)?;
        if g.iter().any(|x| *x <= 0.0) {
            return Err(file.at(v.span(), "gamma must be positive"));
        }
        Ok(if g.iter().all(|x| *x == g[0]) {
            Gain::Scalar(g[0])
        } else {
            Gain::PerEntry(g)
        })
    };
    let indices = crate::observer::drem_indices(design);
    let ls = || -> Result<LeastSquaresConfig, InputError> {
        let gamma = match gamma_value("gamma")? {
            Gain::Scalar(g) => g,
            Gain::PerEntry(_) => return Err(file.at(span.clone(), "least squares takes one scalar gamma (the same gain in the estimate and in F, Appendix A)")),
        };
        let chi0 = need(&e.chi0, "chi0")?;
        let f0 = need(&e.f0, "f0")?;
        let k =
            e.k.as_ref()
                .map(|v| finite(file, v, "k", true))
                .transpose()?;
        let norm = match e.norm.as_ref().map(|s| s.get_ref().as_str()) {
            None | Some("spectral") => MatrixNorm::Spectral,
            Some("frobenius") => MatrixNorm::Frobenius,
            Some(other) => {
                return Err(file
                    .at(
                        e.norm.as_ref().map_or(span.clone(), |s| s.span()),
                        format!("unknown norm `{other}`"),
                    )
                    .with_help("use \"spectral\" (the induced 2-norm, default) or \"frobenius\""))
            }
        };
        Ok(LeastSquaresConfig {
            gamma,
            chi0,
            f0,
            k,
            eta0: eta0.clone(),
            norm,
        })
    };
    let gamma_i = |n_idx: usize| -> Result<Gain, InputError> {
        let v = e.gamma_i.as_ref().ok_or_else(|| {
            file.at(
                span.clone(),
                "DREM needs `gamma_i` (a number or one per estimated θ entry)",
            )
        })?;
        let g = number_or_list(file, v, n_idx, "gamma_i")?;
        Ok(if g.iter().all(|x| *x == g[0]) {
            Gain::Scalar(g[0])
        } else {
            Gain::PerEntry(g)
        })
    };
    let Some(kind) = EstimatorKind::parse(e.kind.get_ref()) else {
        return Err(file
            .at(
                e.kind.span(),
                format!("unknown estimator `{}`", e.kind.get_ref()),
            )
            .with_help(EstimatorKind::names_help()));
    };
    // A key the chosen kind does not read would otherwise be ignored without a word.
    let present: [(&str, Option<std::ops::Range<usize>>); 10] = [
        ("gamma", e.gamma.as_ref().map(|v| v.span())),
        ("chi0", e.chi0.as_ref().map(|v| v.span())),
        ("f0", e.f0.as_ref().map(|v| v.span())),
        ("k", e.k.as_ref().map(|v| v.span())),
        ("norm", e.norm.as_ref().map(|v| v.span())),
        ("eta0", e.eta0.as_ref().map(|v| v.span())),
        ("gamma_i", e.gamma_i.as_ref().map(|v| v.span())),
        ("a", e.a.as_ref().map(|v| v.span())),
        ("delta", e.delta.as_ref().map(|v| v.span())),
        ("weighting", e.weighting.as_ref().map(|v| v.span())),
    ];
    let unused: Vec<_> = present
        .into_iter()
        .filter_map(|(key, at)| at.filter(|_| !kind.keys().contains(&key)).map(|a| (key, a)))
        .collect();
    if let Some((_, at)) = unused.first() {
        let names: Vec<String> = unused.iter().map(|(k, _)| format!("`{k}`")).collect();
        let (what, verb) = if names.len() == 1 {
            (names[0].clone(), "is")
        } else {
            (names.join(", "), "are")
        };
        return Err(file
            .at(
                at.clone(),
                format!("{what} {verb} not used by estimator `{}`", e.kind.get_ref()),
            )
            .with_help(format!(
                "{}; remove what it does not read, or choose the estimator that reads it",
                kind.help()
            )));
    }
    let drem_indices = || {
        if indices.is_empty() {
            Err(file.at(
                span.clone(),
                "no entry of G is a θ entry: DREM has nothing to estimate",
            ))
        } else {
            Ok(indices.clone())
        }
    };
    let spec = match kind {
        EstimatorKind::Gradient => EstimatorConfig::Gradient {
            gamma: gamma_value("gamma")?,
            eta0: eta0.clone(),
        },
        EstimatorKind::LeastSquares => EstimatorConfig::LeastSquares(ls()?),
        EstimatorKind::LsDrem => {
            let indices = drem_indices()?;
            let d = DremConfig {
                gamma: gamma_i(indices.len())?,
                indices: Some(indices),
            };
            EstimatorConfig::LsDrem(ls()?, d)
        }
        EstimatorKind::KreisselmeierDrem => {
            let a = need(&e.a, "a")?;
            let indices = drem_indices()?;
            EstimatorConfig::KreisselmeierDrem(KreisselmeierDremConfig {
                a,
                gamma: gamma_i(indices.len())?,
                indices: Some(indices),
                eta0: eta0.clone(),
            })
        }
        EstimatorKind::Fixed => {
            return Err(file.at(
                e.kind.span(),
                "the fixed estimator holds a given η and is not a choice of a file",
            ))
        }
        EstimatorKind::FiniteTime => EstimatorConfig::FiniteTime(FiniteTimeConfig {
            delta: e
                .delta
                .as_ref()
                .map(|v| finite(file, v, "delta", true))
                .transpose()?
                .unwrap_or(FINITE_TIME_DELTA),
            eta0: eta0.clone(),
            weighting: match &e.weighting {
                None => Weighting::None,
                Some(w) => Weighting::parse(w.get_ref()).ok_or_else(|| {
                    file.at(w.span(), format!("unknown weighting `{}`", w.get_ref()))
                        .with_help(
                            "use \"none\" (ordinary least squares, default) or \"normalized\" (each sample weighted by 1/(1 + |psi|^2))",
                        )
                })?,
            },
        }),
    };
    // Validated by the one constructor the run uses.
    spec.build(reg.equations.len())
        .map_err(|err| file.at(span.clone(), format!("estimator: {err}")))?;
    Ok(spec)
}

/// The true `θ = ξ(0) − z(x(0))`, `z` with the model's parameters.
fn true_theta(design: &Design, x0: &[f64], xi0: &[f64]) -> Vec<f64> {
    xi0.iter()
        .zip(xi0_from_estimate(design, x0))
        .map(|(xi, z)| xi - z)
        .collect()
}

/// `ξ(0) = z(x̂(0)) = col(x̂(0), φ(x̂(0)))` with the model's parameters: the GPEBO starts with
/// `x̂(0) = x0_hat` (where `θ̂(0) = 0`).
pub fn xi0_from_estimate(design: &Design, x0_hat: &[f64]) -> Vec<f64> {
    let model = &design.model;
    let mut vals = model.parameter_values();
    for (s, v) in model.states.iter().zip(x0_hat) {
        vals[s.index()] = *v;
    }
    design.immersion.z.iter().map(|z| z.eval(&vals)).collect()
}

/// The scenario's model, its errors shown against the `model` key unless they are located in
/// the model file itself.
fn resolve_model(file: &ScenarioFile) -> Result<Model, InputError> {
    file.load_model().map_err(|e| {
        if e.line > 0 {
            return e;
        }
        let mut e2 = file.at(
            file.raw.model.span(),
            format!("model `{}`: {}", file.raw.model.get_ref(), e.message),
        );
        if let Some(h) = &e.help {
            e2 = e2.with_help(h.clone());
        }
        e2
    })
}

/// The `[design]` table as design options.
fn design_options(file: &ScenarioFile) -> Options {
    let d = &file.raw.design;
    let default = Options::default();
    Options {
        use_proposed: !d.ignore_proposed,
        max_extra: d.max_extra.unwrap_or(default.max_extra),
        max_degree: d.max_degree.unwrap_or(default.max_degree),
        structured_regression: d.structured_regression.unwrap_or(true),
        implied_relations: d.auto_relations.unwrap_or(true),
        measured_in_w: !d.measured_in_l,
        ..default
    }
}

/// The plant's parameter values by symbol: the model's, overridden by `[plant.parameters]`.
fn plant_parameters(file: &ScenarioFile, model: &Model) -> Result<Vec<f64>, InputError> {
    let mut values = model.parameter_values();
    for (k, v) in &file.raw.plant.get_ref().parameters {
        let Some(id) = model
            .symbols
            .get(k.get_ref())
            .filter(|id| matches!(model.symbols.kind(*id), SymbolKind::Parameter(_)))
        else {
            return Err(file
                .at(
                    k.span(),
                    format!("`{}` is not a parameter of the model", k.get_ref()),
                )
                .with_help(format!(
                    "the parameters are {}",
                    parameter_names(model).join(", ")
                )));
        };
        values[id.index()] = finite(file, v, "a plant parameter", false)?;
    }
    Ok(values)
}

fn parameter_names(model: &Model) -> Vec<&str> {
    model
        .parameters
        .iter()
        .map(|(s, _)| model.name_of(*s))
        .collect()
}

/// `[constants]` and `[controller]`: the constants become symbols of the run (in file
/// order, each may use the ones before), the laws expressions over outputs, parameters,
/// estimates and (not realisable, said in the output) true states.
fn controller(
    file: &ScenarioFile,
    model: &Model,
    symbols: &mut SymbolTable,
) -> Result<Controller, InputError> {
    let raw = &file.raw;
    let cx = file.cx();
    let mut constants: Vec<(SymId, f64)> = Vec::new();
    let mut laws = vec![Expr::zero(); model.inputs.len()];
    let mut uses_true_state = false;
    let Some(c) = &raw.controller else {
        if !model.inputs.is_empty() {
            return Err(InputError::file(
                &file.path,
                format!(
                    "the model has inputs ({}) but the scenario has no [controller]",
                    names(model, &model.inputs)
                ),
            )
            .with_help("add [controller] with one law per input, e.g. u = '0' or u = 'sin(t)'"));
        }
        return Ok(Controller {
            laws,
            constants,
            uses_true_state,
        });
    };
    let given = c.get_ref();
    let mut consts: Vec<_> = raw.constants.iter().collect();
    consts.sort_by_key(|(k, _)| k.span().start);
    for (k, v) in consts {
        let id = symbols
            .try_add(k.get_ref(), SymbolKind::Parameter(usize::MAX))
            .ok_or_else(|| {
                file.at(
                    k.span(),
                    format!(
                        "controller constant `{}` clashes with a name of the model",
                        k.get_ref()
                    ),
                )
            })?;
        let only_params = |kind: SymbolKind| matches!(kind, SymbolKind::Parameter(_));
        let e = cx.expression(v, symbols, &only_params, "controller constants")?;
        let mut vv = model.parameter_values();
        vv.resize(symbols.len(), f64::NAN);
        for (s, x) in &constants {
            vv[s.index()] = *x;
        }
        let value = e.eval(&vv);
        if !value.is_finite() {
            return Err(file.at(
                v.span(),
                format!("controller constant `{}` evaluates to {value}", k.get_ref()),
            ));
        }
        constants.push((id, value));
    }
    for (k, v) in given {
        let Some(j) = model
            .inputs
            .iter()
            .position(|s| model.name_of(*s) == k.get_ref())
        else {
            return Err(file
                .at(
                    k.span(),
                    format!("`{}` is not an input of the model", k.get_ref()),
                )
                .with_help(format!(
                    "the inputs are {}; constants go in [constants]",
                    names(model, &model.inputs)
                )));
        };
        let e = cx.expression(v, symbols, &law_symbol, "controller laws")?;
        uses_true_state |= e.any_symbol(&mut |s| matches!(symbols.kind(s), SymbolKind::State(_)));
        laws[j] = e;
    }
    for s in &model.inputs {
        if !given.keys().any(|k| k.get_ref() == model.name_of(*s)) {
            return Err(file
                .at(
                    c.span(),
                    format!(
                        "the controller gives no law for input `{}`",
                        model.name_of(*s)
                    ),
                )
                .with_help(format!(
                    "add `{} = '...'` (use '0' for none)",
                    model.name_of(*s)
                )));
        }
    }
    Ok(Controller {
        laws,
        constants,
        uses_true_state,
    })
}

/// What a controller law may read: outputs, parameters and constants, signals (`t`, the
/// estimates) and true states.
pub(crate) fn law_symbol(kind: SymbolKind) -> bool {
    matches!(
        kind,
        SymbolKind::Output(_)
            | SymbolKind::Parameter(_)
            | SymbolKind::Signal(_)
            | SymbolKind::State(_)
    )
}

/// `[simulation]`: horizon, sample period, method, blow-up threshold.
fn integration(
    file: &ScenarioFile,
    design: &Design,
) -> Result<(f64, f64, Method, f64), InputError> {
    let raw = &file.raw;
    let sim = raw.simulation.get_ref();
    let t_end = finite(file, &sim.t_end, "t_end", true)?;
    let sample = finite(file, &sim.sample, "sample", true)?;
    if sample > t_end {
        return Err(file.at(sim.sample.span(), "sample is longer than the horizon t_end"));
    }
    let recorded = recorded_values(t_end, sample, design);
    if recorded > MAX_RECORDED_VALUES as f64 {
        return Err(file
            .at(sim.sample.span(), format!("t_end/sample × columns = {recorded:.0} values, more than the limit of {MAX_RECORDED_VALUES}"))
            .with_help("use a longer sample period or a shorter horizon"));
    }
    let method = match sim.method.get_ref().as_str() {
        "rk4" => {
            let dt = sim
                .dt
                .as_ref()
                .ok_or_else(|| file.at(raw.simulation.span(), "method rk4 needs a step `dt`"))?;
            let dt_v = finite(file, dt, "dt", true)?;
            if t_end / dt_v > MAX_FIXED_STEPS {
                return Err(file.at(
                    dt.span(),
                    format!(
                        "t_end/dt = {:.3e} steps, more than the limit of {MAX_FIXED_STEPS:e}",
                        t_end / dt_v
                    ),
                ));
            }
            if dt_v > sample {
                return Err(file
                    .at(dt.span(), "dt is longer than the sample period")
                    .with_help("use dt ≤ sample"));
            }
            Method::Rk4 { dt: dt_v }
        }
        "dopri5" => {
            let tol = |v: &Option<Spanned<f64>>, name, default| {
                v.as_ref()
                    .map(|v| finite(file, v, name, true))
                    .transpose()
                    .map(|x| x.unwrap_or(default))
            };
            Method::DormandPrince {
                rtol: tol(&sim.rtol, "rtol", DEFAULT_RTOL)?,
                atol: tol(&sim.atol, "atol", DEFAULT_ATOL)?,
            }
        }
        other => {
            return Err(file
                .at(sim.method.span(), format!("unknown method `{other}`"))
                .with_help("use \"rk4\" (with dt) or \"dopri5\" (with rtol, atol)"))
        }
    };
    let blow_up = sim
        .blow_up
        .as_ref()
        .map(|v| finite(file, v, "blow_up", true))
        .transpose()?
        .unwrap_or(DEFAULT_BLOW_UP);
    Ok((t_end, sample, method, blow_up))
}

/// Values a run records: samples × columns.
pub(crate) fn recorded_values(t_end: f64, sample: f64, design: &Design) -> f64 {
    ((t_end / sample).ceil() + 1.0) * super::Columns::of(design).len() as f64
}

/// `[noise]`: one standard deviation per output (0 for the others) and the seed.
fn noise(file: &ScenarioFile, model: &Model) -> Result<(Vec<f64>, u64), InputError> {
    let mut std = vec![0.0; model.outputs.len()];
    let mut seed = DEFAULT_SEED;
    let Some(table) = &file.raw.noise else {
        return Ok((std, seed));
    };
    for (k, v) in table.get_ref() {
        if k.get_ref() == "seed" {
            seed = match v.get_ref() {
                toml::Value::Integer(i) if *i >= 0 => *i as u64,
                _ => return Err(file.at(v.span(), "seed must be a non-negative integer")),
            };
            continue;
        }
        let Some(j) = model
            .outputs
            .iter()
            .position(|s| model.name_of(*s) == k.get_ref())
        else {
            return Err(file
                .at(k.span(), format!("`{}` is not an output", k.get_ref()))
                .with_help(format!("the outputs are {}", names(model, &model.outputs))));
        };
        let sd = match v.get_ref() {
            toml::Value::Float(f) if f.is_finite() => *f,
            toml::Value::Integer(i) => *i as f64,
            _ => return Err(file.at(v.span(), "a noise standard deviation is a finite number")),
        };
        if sd < 0.0 {
            return Err(file.at(v.span(), "a standard deviation cannot be negative"));
        }
        std[j] = sd;
    }
    Ok((std, seed))
}

/// `[sweep] vary`: the default specifications of a sweep, each checked where it is written.
fn sweep_spec(file: &ScenarioFile, model: &Model) -> Result<Vec<crate::sweep::Vary>, InputError> {
    let Some(t) = &file.raw.sweep else {
        return Ok(Vec::new());
    };
    let states: Vec<&str> = model.states.iter().map(|s| model.name_of(*s)).collect();
    let params = parameter_names(model);
    t.get_ref()
        .vary
        .iter()
        .map(|v| {
            crate::sweep::Vary::parse(v.get_ref(), &states, &params)
                .map_err(|e| file.at(v.span(), format!("[sweep] vary: {}", e.why)))
        })
        .collect()
}

/// `[limits]`: bounds on recorded signals.
fn limits(
    file: &ScenarioFile,
    columns: &super::Columns,
) -> Result<Vec<(String, f64, f64)>, InputError> {
    let mut out = Vec::new();
    for (k, v) in &file.raw.limits {
        let name = k.get_ref().clone();
        if columns.position(&name).is_none() {
            return Err(file
                .at(k.span(), format!("`{name}` is not a recorded signal"))
                .with_help(format!("signals: {}", columns.names().join(", "))));
        }
        match v.get_ref().as_slice() {
            [lo, hi] if lo < hi => out.push((name, *lo, *hi)),
            _ => return Err(file.at(v.span(), "a limit is [lower, upper] with lower < upper")),
        }
    }
    Ok(out)
}
