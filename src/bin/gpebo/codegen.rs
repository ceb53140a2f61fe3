//! `gpebo codegen`: the observer's step as C99 or no_std Rust.

use crate::cli::{say, Output, EXIT_FAILED, EXIT_INPUT, EXIT_OK};
use clap::{Args, ValueEnum};
use gpebo::codegen::{self, CodegenError, CodegenOptions, Float, Lang};
use gpebo::estimation::{
    DremConfig, EstimatorConfig, EstimatorKind, FiniteTimeConfig, Gain, KreisselmeierDremConfig,
    LeastSquaresConfig, MatrixNorm, Weighting, FINITE_TIME_DELTA,
};
use gpebo::observer::StepMethod;
use gpebo::simulation::{Scenario, ScenarioFile, SetupError};
use std::path::{Path, PathBuf};

/// The language of `codegen`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum LangArg {
    /// C99: PREFIX.h, PREFIX.c, example_main.c.
    C,
    /// Rust: a no_std crate (Cargo.toml, lib.rs, example_main.rs).
    Rust,
}

/// The step method of `codegen`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MethodArg {
    /// Classical Runge-Kutta 4 (the runtime's default).
    Rk4,
    /// Explicit Euler.
    Euler,
}

/// The float type of `codegen`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FloatArg {
    /// double / f64.
    F64,
    /// float / f32.
    F32,
}

/// Arguments of `codegen`.
#[derive(Args, Debug, Clone)]
pub struct CodegenArgs {
    /// A model (file or bundled name) or a scenario file (design, estimator, xi0, dt from it).
    pub input: String,
    /// The language.
    #[arg(long, value_enum)]
    pub lang: LangArg,
    /// The output folder (written whole or not at all).
    #[arg(long)]
    pub out: PathBuf,
    /// The step [s]: the sample period of the data (default with a scenario: its `sample`).
    #[arg(long)]
    pub dt: Option<f64>,
    /// The integration method of one step.
    #[arg(long, value_enum, default_value = "rk4")]
    pub method: MethodArg,
    /// With a model: `ls+drem`, `ls`, `gradient`, `finite-time` or `kreisselmeier+drem`,
    /// optionally with gains, e.g. `ls+drem:gamma=10,chi0=1,f0=1,k=100,gamma_i=100,norm=frobenius`,
    /// `finite-time:delta=1e-10`, `kreisselmeier+drem:a=1,gamma_i=100` (defaults: gamma = 1,
    /// chi0 = 1, f0 = 1, k = 1/f0 (‖I/f0‖), eta0 = 0, gamma_i = 1, spectral norm,
    /// delta = 1e-10, a = 1).
    /// With a scenario it replaces the scenario's estimator.
    #[arg(long)]
    pub estimator: Option<String>,
    /// The float type.
    #[arg(long, value_enum, default_value = "f64")]
    pub float: FloatArg,
    /// Prefix of the C names / name of the Rust crate.
    #[arg(long, default_value = "gpebo_obs")]
    pub prefix: String,
    /// Fold the model's parameter values into the code.
    #[arg(long)]
    pub fold_parameters: bool,
    /// Fold the estimator's gains into the code (by default they are a `gains` argument of
    /// init, with the scenario's or --estimator's values as defaults).
    #[arg(long)]
    pub fold_gains: bool,
    /// Replace generated files in an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Also generate the scenario's controller: `control(st, u)` computes its law from the
    /// estimates, y and t of the last sample (a scenario only).
    #[arg(long)]
    pub with_controller: bool,
}

/// An estimator from `KIND[:key=value,...]` for `m` unknowns.
fn parse_estimator(text: &str, m: usize) -> Result<EstimatorConfig, String> {
    let (kind, rest) = text.split_once(':').unwrap_or((text, ""));
    let allowed: &[&str] = match EstimatorKind::parse(kind) {
        Some(k) if k != EstimatorKind::Fixed => k.keys(),
        _ => {
            return Err(format!(
                "--estimator {kind}: code generation supports ls+drem, ls, gradient, finite-time and kreisselmeier+drem"
            ))
        }
    };
    let mut gamma = 1.0;
    let mut chi0 = 1.0;
    let mut f0 = 1.0;
    let mut k = None;
    let mut eta0 = 0.0;
    let mut gamma_i = 1.0;
    let mut delta = FINITE_TIME_DELTA;
    let mut a = 1.0;
    let mut norm = MatrixNorm::Spectral;
    let mut weighting = Weighting::None;
    for kv in rest.split(',').filter(|s| !s.trim().is_empty()) {
        let (key, value) = kv
            .split_once('=')
            .ok_or_else(|| format!("`{kv}` in --estimator is not key=value"))?;
        let key = key.trim();
        if !allowed.contains(&key) {
            return Err(format!(
                "unknown key `{key}` in --estimator {kind} (its keys: {})",
                allowed.join(", ")
            ));
        }
        if key == "norm" {
            norm = match value.trim() {
                "spectral" => MatrixNorm::Spectral,
                "frobenius" => MatrixNorm::Frobenius,
                v => return Err(format!("norm = {v}: use spectral or frobenius")),
            };
            continue;
        }
        if key == "weighting" {
            weighting = Weighting::parse(value.trim())
                .ok_or_else(|| format!("weighting = {}: use none or normalized", value.trim()))?;
            continue;
        }
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| format!("{key} = {value} in --estimator is not a number"))?;
        match key {
            "gamma" => gamma = v,
            "chi0" => chi0 = v,
            "f0" => f0 = v,
            "k" => k = Some(v),
            "eta0" => eta0 = v,
            "gamma_i" => gamma_i = v,
            "delta" => delta = v,
            _ => a = v,
        }
    }
    let mut ls = LeastSquaresConfig::new(gamma, chi0, f0, vec![eta0; m]);
    ls.k = k;
    ls.norm = norm;
    Ok(match kind {
        "ls+drem" | "drem" => EstimatorConfig::LsDrem(
            ls,
            DremConfig {
                gamma: Gain::Scalar(gamma_i),
                indices: None,
            },
        ),
        "ls" => EstimatorConfig::LeastSquares(ls),
        "gradient" => EstimatorConfig::Gradient {
            gamma: Gain::Scalar(gamma),
            eta0: vec![eta0; m],
        },
        "finite-time" => EstimatorConfig::FiniteTime(FiniteTimeConfig {
            delta,
            eta0: vec![eta0; m],
            weighting,
        }),
        _ => EstimatorConfig::KreisselmeierDrem(KreisselmeierDremConfig {
            a,
            gamma: Gain::Scalar(gamma_i),
            indices: None,
            eta0: vec![eta0; m],
        }),
    })
}

fn is_scenario(input: &str) -> bool {
    let p = Path::new(input);
    p.is_file()
        && std::fs::read_to_string(p).is_ok_and(|s| {
            s.lines().any(|l| {
                let l = l.trim_start();
                l.starts_with("[estimator]")
                    || l.starts_with("[simulation]")
                    || l.starts_with("[observer]")
            })
        })
}

pub(crate) fn run(out: &Output, a: &CodegenArgs) -> u8 {
    if let Some(dt) = a.dt {
        if !(dt.is_finite() && dt > 0.0) {
            say!("error: --dt must be a positive number, got {dt}");
            return EXIT_INPUT;
        }
    }
    let (design, estimator, xi0, dt, source);
    let scenario;
    let mut controller = None;
    if is_scenario(&a.input) {
        let file = match ScenarioFile::read(Path::new(&a.input)) {
            Ok(f) => f,
            Err(e) => return out.input_error(&e),
        };
        scenario = match Scenario::resolve(file) {
            Ok(s) => s,
            Err(SetupError::Input(e)) => return out.input_error(&e),
            Err(SetupError::Design(e)) => {
                say!(
                    "error: {}: the scenario's model has no design (no immersion): {e}",
                    a.input
                );
                return EXIT_INPUT;
            }
            Err(e) => {
                say!("error: {}: {e}", a.input);
                return EXIT_INPUT;
            }
        };
        let sample = scenario.sample;
        dt = match a.dt {
            Some(d) if d > sample * (1.0 + 1e-12) => {
                say!("error: --dt {d} is larger than the scenario's sample time {sample}: the observer would skip samples; use --dt {sample} or less (and feed it every sample)");
                return EXIT_INPUT;
            }
            Some(d) => d,
            None => sample,
        };
        estimator = match &a.estimator {
            Some(t) => match parse_estimator(t, scenario.design.regression.g.len()) {
                Ok(e) => e,
                Err(m) => {
                    say!("error: {m}");
                    return EXIT_INPUT;
                }
            },
            None => scenario.estimator.clone(),
        };
        xi0 = scenario.xi0.clone();
        design = scenario.design.clone();
        if a.with_controller {
            match codegen::ControllerSpec::of(&scenario) {
                Ok(c) => controller = Some(c),
                Err(e) => {
                    say!("error: {}: {e}", a.input);
                    return EXIT_INPUT;
                }
            }
        }
        source = format!("scenario {}", a.input);
    } else {
        if a.with_controller {
            say!("error: --with-controller needs a scenario (its [controller] is what is generated); {} is a model", a.input);
            return EXIT_INPUT;
        }
        let model = match gpebo::model::resolve(&a.input) {
            Ok(m) => m,
            Err(e) => return out.input_error(&e),
        };
        let d = match gpebo::design(&model, &gpebo::Options::default()) {
            Ok(d) => d,
            Err(e) => {
                say!(
                    "error: {}: no immersion, so no observer to generate: {e}",
                    a.input
                );
                return EXIT_INPUT;
            }
        };
        let Some(d0) = a.dt else {
            say!("error: with a model, --dt is needed (the sample period of your data, e.g. --dt 1e-3); a scenario gives its own");
            return EXIT_INPUT;
        };
        dt = d0;
        let text = a.estimator.clone().unwrap_or_else(|| "ls+drem".to_string());
        estimator = match parse_estimator(&text, d.regression.g.len()) {
            Ok(e) => e,
            Err(m) => {
                say!("error: {m}");
                return EXIT_INPUT;
            }
        };
        xi0 = vec![0.0; d.immersion.nz()];
        design = d;
        source = format!("model {}", a.input);
    }
    let lang = match a.lang {
        LangArg::C => Lang::C,
        LangArg::Rust => Lang::Rust,
    };
    let mut opts = CodegenOptions::new(lang, dt);
    opts.method = match a.method {
        MethodArg::Rk4 => StepMethod::Rk4,
        MethodArg::Euler => StepMethod::Euler,
    };
    opts.float = match a.float {
        FloatArg::F64 => Float::F64,
        FloatArg::F32 => Float::F32,
    };
    opts.prefix = a.prefix.clone();
    opts.fold_parameters = a.fold_parameters;
    opts.fold_gains = a.fold_gains;
    opts.controller = controller;
    let fail = |e: CodegenError| {
        say!("error: {e}");
        if e.is_usage() {
            EXIT_INPUT
        } else {
            EXIT_FAILED
        }
    };
    // The folder first: a wrong --out fails before any work.
    let set = match codegen::begin_set(codegen::file_names(lang, &a.prefix), &a.out, a.force) {
        Ok(s) => s,
        Err(e) => return fail(e),
    };
    let files = match codegen::generate(&design, &estimator, &xi0, &opts) {
        Ok(f) => f,
        Err(e) => return fail(e),
    };
    if let Err(e) = codegen::write_into(set, &files) {
        return fail(e);
    }
    let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
    let ops = codegen::operation_counts(&design, &estimator, &xi0, &opts).unwrap_or_default();
    out.print(&format!(
        "generated the observer of {source} ({}, dt = {dt:?} s) into {}: {}\ndt must equal the sample period of the data the step is fed with.\noperations:\n{ops}",
        design.model.name,
        a.out.display(),
        names.join(", ")
    ));
    EXIT_OK
}
