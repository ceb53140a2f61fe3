//! A scenario built in code around a [`Design`]: the same scenario a file describes, with
//! documented defaults; [`ScenarioBuilder::build`] runs the same checks as a file's.

use super::scenario::{MAX_FIXED_STEPS, MAX_RECORDED_VALUES};
use super::setup::{
    law_symbol, recorded_values, Controller, Parts, Scenario, SetupError, DEFAULT_BLOW_UP,
    DEFAULT_SEED,
};
use crate::design::Design;
use crate::diagnostics::InputError;
use crate::estimation::EstimatorConfig;
use crate::expr::{Expr, SymbolKind};
use crate::integrators::Method;
use crate::observer::{KalmanConfig, RuntimeSymbols, SigmaPoints};

/// Builds a [`Scenario`] in code.
///
/// Defaults: `x(0) = 0`, `ξ(0) = 0`, the finite-time estimator
/// ([`EstimatorConfig::finite_time`]), every input `0` (a law per input with
/// [`controller`](Self::controller)), horizon 10 s, sample period 10 ms, Dormand–Prince with
/// [`crate::integrators::DEFAULT_RTOL`] / [`crate::integrators::DEFAULT_ATOL`], blow-up at
/// 1e12, no noise (seed 1), no limits, the model's parameter values in the plant,
/// continuous measurements ([`measurements`](Self::measurements)).
///
/// ```
/// use gpebo::{design, Model, Options, Scenario};
///
/// let model = gpebo::model::bundled::load("pendulum_velocity").unwrap()?;
/// let d = design(&model, &Options::default())?;
/// let sc = Scenario::builder(d)
///     .x0(&[0.5, 0.0])
///     .controller("u", "0.5*sin(t)")
///     .t_end(2.0)
///     .build()?;
/// assert_eq!(sc.t_end, 2.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct ScenarioBuilder {
    design: Design,
    label: String,
    x0: Option<Vec<f64>>,
    xi0: Option<Vec<f64>>,
    x0_hat: Option<Vec<f64>>,
    estimator: Option<EstimatorConfig>,
    observer: super::ObserverKind,
    measurements: super::Measurements,
    kalman: Option<KalmanConfig>,
    sigma_points: SigmaPoints,
    laws: Vec<(String, String)>,
    constants: Vec<(String, f64)>,
    plant_parameters: Vec<(String, f64)>,
    t_end: f64,
    sample: f64,
    method: Method,
    blow_up: f64,
    noise: Vec<(String, f64)>,
    seed: u64,
    limits: Vec<(String, f64, f64)>,
}

impl ScenarioBuilder {
    /// A builder with the defaults above.
    pub fn new(design: Design) -> ScenarioBuilder {
        ScenarioBuilder {
            design,
            label: "<scenario built in code>".to_string(),
            x0: None,
            xi0: None,
            x0_hat: None,
            estimator: None,
            observer: super::ObserverKind::Gpebo,
            measurements: super::Measurements::Continuous,
            kalman: None,
            sigma_points: SigmaPoints::default(),
            laws: Vec::new(),
            constants: Vec::new(),
            plant_parameters: Vec::new(),
            t_end: 10.0,
            sample: 0.01,
            method: Method::default(),
            blow_up: DEFAULT_BLOW_UP,
            noise: Vec::new(),
            seed: DEFAULT_SEED,
            limits: Vec::new(),
        }
    }

    /// The name errors and the summary show.
    pub fn label(mut self, label: &str) -> Self {
        self.label = label.to_string();
        self
    }

    /// The plant's initial state.
    pub fn x0(mut self, x0: &[f64]) -> Self {
        self.x0 = Some(x0.to_vec());
        self
    }

    /// The observer's `ξ(0)` (one value per coordinate of `z`).
    pub fn xi0(mut self, xi0: &[f64]) -> Self {
        self.xi0 = Some(xi0.to_vec());
        self
    }

    /// `ξ(0) = col(x̂(0), φ(x̂(0)))`: the observer starts from the estimate `x0_hat` (with
    /// `θ̂(0) = 0`), the same point another observer would start from.
    pub fn x0_hat(mut self, x0_hat: &[f64]) -> Self {
        self.x0_hat = Some(x0_hat.to_vec());
        self
    }

    /// The estimator.
    pub fn estimator(mut self, e: EstimatorConfig) -> Self {
        self.estimator = Some(e);
        self
    }

    /// The observer of the closed loop (default: the GPEBO). The EKF and the UKF need
    /// [`kalman`](Self::kalman).
    pub fn observer(mut self, kind: super::ObserverKind) -> Self {
        self.observer = kind;
        self
    }

    /// What the observer is fed between samples (default: continuous `y(t)`, `u(t)`;
    /// [`Measurements::Sampled`](super::Measurements::Sampled) holds each sample).
    pub fn measurements(mut self, m: super::Measurements) -> Self {
        self.measurements = m;
        self
    }

    /// The EKF's and UKF's initial estimate and covariances (a GPEBO scenario may carry
    /// them too, for [`Scenario::with_observer`]).
    pub fn kalman(mut self, config: KalmanConfig) -> Self {
        self.kalman = Some(config);
        self
    }

    /// The UKF's sigma points (default [`SigmaPoints::default`]).
    pub fn sigma_points(mut self, points: SigmaPoints) -> Self {
        self.sigma_points = points;
        self
    }

    /// The law of input `input`, in the model-file syntax, over outputs, parameters,
    /// constants, `t` and the estimates (`x1_hat`, …).
    pub fn controller(mut self, input: &str, law: &str) -> Self {
        self.laws.push((input.to_string(), law.to_string()));
        self
    }

    /// A constant the laws may use.
    pub fn constant(mut self, name: &str, value: f64) -> Self {
        self.constants.push((name.to_string(), value));
        self
    }

    /// A parameter value of the plant that differs from the model's (the observer keeps the
    /// model's).
    pub fn plant_parameter(mut self, name: &str, value: f64) -> Self {
        self.plant_parameters.push((name.to_string(), value));
        self
    }

    /// The horizon.
    pub fn t_end(mut self, t: f64) -> Self {
        self.t_end = t;
        self
    }

    /// The sample period of the outputs.
    pub fn sample(mut self, dt: f64) -> Self {
        self.sample = dt;
        self
    }

    /// The integration method.
    pub fn method(mut self, m: Method) -> Self {
        self.method = m;
        self
    }

    /// The magnitude above which a signal counts as blown up.
    pub fn blow_up(mut self, b: f64) -> Self {
        self.blow_up = b;
        self
    }

    /// Gaussian noise of standard deviation `std` on output `output` (sample-and-hold).
    pub fn noise(mut self, output: &str, std: f64) -> Self {
        self.noise.push((output.to_string(), std));
        self
    }

    /// The seed of the noise.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Stops the run when the recorded signal `column` leaves `[lo, hi]`.
    pub fn limit(mut self, column: &str, lo: f64, hi: f64) -> Self {
        self.limits.push((column.to_string(), lo, hi));
        self
    }

    fn error(&self, message: impl Into<String>) -> SetupError {
        SetupError::Input(InputError::file(&self.label, message))
    }

    fn vector(&self, v: &Option<Vec<f64>>, len: usize, what: &str) -> Result<Vec<f64>, SetupError> {
        let v = v.clone().unwrap_or_else(|| vec![0.0; len]);
        if v.len() != len {
            return Err(self.error(format!("{what} has {} entries, expected {len}", v.len())));
        }
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err(self.error(format!("{what} contains {x}")));
        }
        Ok(v)
    }

    /// Checks everything as a scenario file's resolution does and builds the scenario.
    ///
    /// # Errors
    ///
    /// [`SetupError::Input`] naming the setting that is wrong (a length, a value that is not
    /// finite or positive, an unknown name, a law that does not parse).
    pub fn build(self) -> Result<Scenario, SetupError> {
        let d = &self.design;
        let model = &d.model;
        let (n, nz) = (model.n(), d.immersion.nz());
        let x0 = self.vector(&self.x0, n, "x0")?;
        let xi0 = match &self.x0_hat {
            None => self.vector(&self.xi0, nz, "xi0")?,
            Some(_) if self.xi0.is_some() => {
                return Err(self.error("give either xi0 or x0_hat, not both"))
            }
            Some(_) => {
                let x0_hat = self.vector(&self.x0_hat, n, "x0_hat")?;
                let xi0 = super::setup::xi0_from_estimate(d, &x0_hat);
                self.vector(&Some(xi0), nz, "xi0 from x0_hat")?
            }
        };
        if d.regression.equations.is_empty() {
            return Err(
                self.error("the design has no separable regression equation to estimate from")
            );
        }
        let estimator = self
            .estimator
            .clone()
            .unwrap_or_else(|| EstimatorConfig::finite_time(d.regression.g.len()))
            .with_default_indices(&crate::observer::drem_indices(d));
        estimator
            .build(d.regression.equations.len())
            .map_err(|e| self.error(format!("estimator: {e}")))?;
        let mut plant_values = model.parameter_values();
        for (name, v) in &self.plant_parameters {
            let id = model
                .symbols
                .get(name)
                .filter(|id| matches!(model.symbols.kind(*id), SymbolKind::Parameter(_)))
                .ok_or_else(|| self.error(format!("`{name}` is not a parameter of the model")))?;
            if !v.is_finite() {
                return Err(self.error(format!("plant parameter `{name}` is {v}")));
            }
            plant_values[id.index()] = *v;
        }
        let mut symbols = RuntimeSymbols::of(d);
        let controller = self.controller_laws(&mut symbols)?;
        for (what, v) in [
            ("t_end", self.t_end),
            ("sample", self.sample),
            ("blow_up", self.blow_up),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(self.error(format!("{what} must be a positive number, got {v}")));
            }
        }
        if self.sample > self.t_end {
            return Err(self.error("sample is longer than the horizon t_end"));
        }
        if recorded_values(self.t_end, self.sample, d) > MAX_RECORDED_VALUES as f64 {
            return Err(self.error(format!(
                "t_end/sample × columns is more than the limit of {MAX_RECORDED_VALUES} values"
            )));
        }
        match self.method {
            Method::Rk4 { dt } => {
                if !(dt.is_finite() && dt > 0.0) || dt > self.sample {
                    return Err(self.error(format!(
                        "the rk4 step must be positive and at most the sample period, got {dt}"
                    )));
                }
                if self.t_end / dt > MAX_FIXED_STEPS {
                    return Err(self.error(format!(
                        "t_end/dt = {:.3e} steps, more than the limit of {MAX_FIXED_STEPS:e}",
                        self.t_end / dt
                    )));
                }
            }
            Method::DormandPrince { rtol, atol } => {
                if !(rtol > 0.0 && atol > 0.0 && rtol.is_finite() && atol.is_finite()) {
                    return Err(self.error("rtol and atol must be positive numbers"));
                }
            }
        }
        let mut std = vec![0.0; model.outputs.len()];
        for (name, sd) in &self.noise {
            let j = model
                .outputs
                .iter()
                .position(|s| model.name_of(*s) == name)
                .ok_or_else(|| self.error(format!("`{name}` is not an output")))?;
            if !(sd.is_finite() && *sd >= 0.0) {
                return Err(self.error(format!(
                    "noise on `{name}`: {sd} is not a standard deviation"
                )));
            }
            std[j] = *sd;
        }
        let kalman = match &self.kalman {
            Some(config) => {
                let values = model.parameter_values();
                crate::observer::Ukf::new(model, &values, config.clone(), self.sigma_points)
                    .map_err(|e| self.error(format!("observer: {e}")))?;
                if self.observer == super::ObserverKind::Ekf {
                    crate::observer::Ekf::new(model, &values, config.clone())
                        .map_err(|e| self.error(format!("observer: {e}")))?;
                }
                Some(super::KalmanSettings {
                    config: config.clone(),
                    sigma_points: self.sigma_points,
                })
            }
            None if self.observer != super::ObserverKind::Gpebo => {
                return Err(self.error(format!(
                    "the {} needs its initial estimate and covariances (ScenarioBuilder::kalman)",
                    self.observer.display()
                )))
            }
            None => None,
        };
        let columns = super::Columns::of_kind(d, self.observer);
        for (name, lo, hi) in &self.limits {
            if columns.position(name).is_none() {
                return Err(self.error(format!("`{name}` is not a recorded signal")));
            }
            if lo.partial_cmp(hi) != Some(std::cmp::Ordering::Less) {
                return Err(self.error(format!("the limit of `{name}` needs lower < upper")));
            }
        }
        let kind = self.observer;
        let label = self.label.clone();
        let sc = Scenario::assemble(Parts {
            source: self.label.clone(),
            plant_values,
            x0,
            xi0,
            estimator,
            observer: self.observer,
            measurements: self.measurements,
            kalman,
            sweep: Vec::new(),
            controller,
            t_end: self.t_end,
            sample: self.sample,
            method: self.method.clone(),
            blow_up: self.blow_up,
            noise: (std, self.seed),
            limits: self.limits.clone(),
            symbols,
            design: self.design,
        })?;
        if kind != super::ObserverKind::Gpebo {
            sc.observer_of(kind)
                .map_err(|e| InputError::file(&label, format!("observer: {e}")))?;
        }
        Ok(sc)
    }

    fn controller_laws(&self, symbols: &mut RuntimeSymbols) -> Result<Controller, SetupError> {
        let model = &self.design.model;
        let mut constants = Vec::new();
        for (name, v) in &self.constants {
            if !v.is_finite() {
                return Err(self.error(format!("constant `{name}` is {v}")));
            }
            let id = symbols
                .table
                .try_add(name, SymbolKind::Parameter(usize::MAX))
                .ok_or_else(|| {
                    self.error(format!(
                        "constant `{name}` clashes with a name of the model"
                    ))
                })?;
            constants.push((id, *v));
        }
        let mut laws = vec![Expr::zero(); model.inputs.len()];
        let mut uses_true_state = false;
        for (input, text) in &self.laws {
            let j = model
                .inputs
                .iter()
                .position(|s| model.name_of(*s) == input)
                .ok_or_else(|| self.error(format!("`{input}` is not an input of the model")))?;
            let table = &symbols.table;
            let e = crate::expr::parse_expr(text, &mut |name, span| {
                crate::model::load::resolve_name(table, name, span, &law_symbol, "controller laws")
            })
            .map_err(|e| {
                self.error(format!(
                    "the law of `{input}` (`{text}`): {} at character {}",
                    e.message,
                    e.span.start + 1
                ))
            })?;
            uses_true_state |= e.any_symbol(&mut |s| matches!(table.kind(s), SymbolKind::State(_)));
            laws[j] = e;
        }
        Ok(Controller {
            laws,
            constants,
            uses_true_state,
        })
    }
}
