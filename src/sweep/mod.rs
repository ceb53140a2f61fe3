//! Monte Carlo sweeps: many runs of one scenario with drawn initial errors, plant parameters
//! and noise seeds, in parallel, deterministic (the draws of run `k` depend only on the seed
//! and `k`, so 1 or 16 threads, one machine or a cluster's shards, give the same rows).
//!
//! Each run is the scenario's closed loop with its observer ([`Scenario::observer`]); a
//! [`ErrorTracker`] watches `‖x̃‖` over the states the design delivers (the same states for
//! every observer, so a comparison measures the same thing) without keeping the trajectory.
//! A run that fails is a row with its reason and time, never a missing row.

#[cfg(feature = "plot")]
mod figures;
pub mod merge;
pub mod spec;

#[cfg(feature = "plot")]
pub use figures::figures;

use crate::files::SetKind;

/// The figures' files, listed once, appended to the data files of a set.
macro_rules! with_figures {
    ($($file:expr),* $(,)?) => {
        SetKind {
            own: &[
                $($file,)*
                "convergence_ecdf.png",
                "convergence_ecdf.svg",
                "final_vs_initial.png",
                "final_vs_initial.svg",
                "success_rate.png",
                "success_rate.svg",
                "final_error.png",
                "final_error.svg",
            ],
        }
    };
}

/// Every file of a sweep (and of a merge): the set replaced as a whole.
pub const SWEEP_SET: SetKind = with_figures!("runs.csv", "sweep.json", "trajectories.csv");

/// Every file of a comparison.
pub const COMPARE_SET: SetKind = with_figures!(
    "runs-gpebo.csv",
    "runs-ekf.csv",
    "runs-ukf.csv",
    "compare.json",
    "trajectories-gpebo.csv",
    "trajectories-ekf.csv",
    "trajectories-ukf.csv",
);

/// The configuration part of `sweep.json` / `compare.json`: the scenario, the draws, the
/// names `merge` needs to read the rows back.
pub fn config_json(sc: &Scenario, cfg: &SweepConfig) -> serde_json::Map<String, serde_json::Value> {
    let m = sc.model();
    let states: Vec<&str> = m.states.iter().map(|s| m.name_of(*s)).collect();
    let v = serde_json::json!({
        "scenario": sc.source,
        "runs_total": cfg.runs,
        "seed": cfg.seed,
        "vary": cfg.vary.iter().map(|v| v.text.clone()).collect::<Vec<_>>(),
        "shard": cfg.shard.map(|s| format!("{}/{}", s.index, s.count)),
        "measured_states": measured_states(sc).iter().map(|&i| states[i]).collect::<Vec<_>>(),
        "model_states": states,
        "model_parameters": m.parameters.iter().map(|(p, _)| m.name_of(*p)).collect::<Vec<_>>(),
    });
    match v {
        serde_json::Value::Object(o) => o,
        _ => serde_json::Map::new(),
    }
}

pub use spec::{draw, Distribution, Draw, SpecError, Target, Vary};

use crate::simulation::{run, Columns, Monitor, ObserverKind, Scenario};
use rayon::prelude::*;

/// Which runs a shard does: run `k` belongs to shard `k mod count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0 ≤ index < count`.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `i/N` (`0 ≤ i < N`).
    ///
    /// # Errors
    ///
    /// Not two integers, `N = 0`, or `i ≥ N`.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard `{s}`: expected i/N, e.g. 0/4"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("--shard `{s}`: `{v}` is not a whole number"))
        };
        let (index, count) = (parse(i)?, parse(n)?);
        if count == 0 {
            return Err(format!(
                "--shard `{s}`: the number of shards must be at least 1"
            ));
        }
        if index >= count {
            return Err(format!(
                "--shard `{s}`: shard {index} of {count} does not exist (shards are 0 to {})",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }

    /// Whether run `k` is this shard's.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// What a sweep does.
#[derive(Clone, Debug)]
pub struct SweepConfig {
    /// Runs in the whole sweep (all shards).
    pub runs: usize,
    /// The seed of the draws.
    pub seed: u64,
    /// What is varied.
    pub vary: Vec<Vary>,
    /// Only this shard's runs (all when `None`).
    pub shard: Option<Shard>,
    /// Keep every run's samples ([`RunOutcome::trajectory`]): memory grows with runs ×
    /// samples, so off by default.
    pub keep_trajectories: bool,
}

impl SweepConfig {
    /// `runs` runs with seed 1, nothing varied (but the noise seed), no shard.
    pub fn new(runs: usize) -> SweepConfig {
        SweepConfig {
            runs,
            seed: 1,
            vary: Vec::new(),
            shard: None,
            keep_trajectories: false,
        }
    }

    /// The indices of the runs this configuration does.
    pub fn indices(&self) -> Vec<usize> {
        (0..self.runs)
            .filter(|k| self.shard.map_or(true, |s| s.contains(*k)))
            .collect()
    }
}

/// The outcome of one run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RunOutcome {
    /// Its draws.
    pub draw: Draw,
    /// `‖x̂(0) − x(0)‖` over the states measured (before any update).
    pub initial_error: f64,
    /// Reached the end with `‖x̃‖` below 1 % of the initial error from some time on.
    pub converged: bool,
    /// The first time after which `‖x̃‖` stays below 1 % of the initial error.
    pub t_1pct: Option<f64>,
    /// The same for 0.1 %.
    pub t_01pct: Option<f64>,
    /// `‖x̃‖` at the last sample.
    pub final_error: f64,
    /// The largest `|u_j|` over the run.
    pub max_abs_u: f64,
    /// Why the run stopped early.
    pub failure: Option<String>,
    /// When.
    pub failure_time: Option<f64>,
    /// Integration steps.
    pub steps: u64,
    /// Wall time of the integration, seconds (not in `runs.csv`: it differs between machines).
    pub wall_time: f64,
    /// The run's samples (the layout of [`Scenario::columns`]), when the sweep keeps them.
    #[serde(skip)]
    pub trajectory: Option<crate::simulation::Recorder>,
}

/// Watches `‖x̃‖` over some states and `max |u|`, keeping no trajectory.
#[derive(Debug)]
pub struct ErrorTracker {
    err: Vec<usize>,
    u: Vec<usize>,
    reference: f64,
    below_1: Option<f64>,
    below_01: Option<f64>,
    last: f64,
    max_u: f64,
}

impl ErrorTracker {
    /// Tracks the error of `states` in the layout `cols`, against `reference` (the initial
    /// error; an initial error of 0 is measured against 1).
    pub fn new(cols: &Columns, states: &[usize], n_inputs: usize, reference: f64) -> Self {
        ErrorTracker {
            err: states.iter().map(|&i| cols.x_err(i)).collect(),
            u: (0..n_inputs).map(|j| cols.u(j)).collect(),
            reference: if reference > 0.0 { reference } else { 1.0 },
            below_1: None,
            below_01: None,
            last: f64::NAN,
            max_u: 0.0,
        }
    }
}

impl ErrorTracker {
    /// The first time after which the error stayed below 1 % of the reference (so far).
    pub fn t_1pct(&self) -> Option<f64> {
        self.below_1
    }

    /// The same for 0.1 %.
    pub fn t_01pct(&self) -> Option<f64> {
        self.below_01
    }

    /// The error at the last sample.
    pub fn last(&self) -> f64 {
        self.last
    }

    /// The largest `|u_j|` so far.
    pub fn max_abs_u(&self) -> f64 {
        self.max_u
    }
}

impl Monitor for ErrorTracker {
    fn sample(&mut self, t: f64, row: &[f64]) {
        let e = self
            .err
            .iter()
            .map(|&c| row[c] * row[c])
            .sum::<f64>()
            .sqrt();
        self.last = e;
        for (slot, frac) in [(&mut self.below_1, 1e-2), (&mut self.below_01, 1e-3)] {
            if e.is_nan() || e > frac * self.reference {
                *slot = None;
            } else if slot.is_none() {
                *slot = Some(t);
            }
        }
        for &c in &self.u {
            self.max_u = self.max_u.max(row[c].abs());
        }
    }
}

/// The initial estimate a scenario's observers start from: the Kalman settings' `x0_hat`, or
/// the GPEBO's `x̂(0) = Dξ(0)` (with `θ̂(0) = 0`).
pub fn base_x0_hat(sc: &Scenario) -> Vec<f64> {
    match &sc.kalman {
        Some(k) => k.config.x0_hat.clone(),
        None => sc.xi0[..sc.design.model.n()].to_vec(),
    }
}

/// The states a sweep measures: those the design delivers (for every observer).
pub fn measured_states(sc: &Scenario) -> Vec<usize> {
    sc.design.reconstruction.delivered()
}

/// Runs run `k` of the sweep `cfg` of `sc`.
pub fn run_one(sc: &Scenario, cfg: &SweepConfig, k: usize) -> RunOutcome {
    let n = sc.design.model.n();
    let d = draw(&cfg.vary, cfg.seed, k, &sc.x0, &base_x0_hat(sc));
    let states = measured_states(sc);
    let initial_error = states
        .iter()
        .map(|&i| (d.x0_hat[i] - sc.x0[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    let failed = |why: String| RunOutcome {
        draw: d.clone(),
        initial_error,
        converged: false,
        t_1pct: None,
        t_01pct: None,
        final_error: f64::NAN,
        max_abs_u: f64::NAN,
        failure: Some(why),
        failure_time: Some(0.0),
        steps: 0,
        wall_time: 0.0,
        trajectory: None,
    };
    let mut run_sc = match sc.with_x0_hat(&d.x0_hat) {
        Ok(s) => s,
        Err(e) => return failed(format!("the drawn initial estimate: {e}")),
    };
    for (name, v) in &d.parameters {
        if let Some(id) = sc.design.model.symbols.get(name) {
            run_sc.plant_values[id.index()] = *v;
        }
    }
    if run_sc.noise.0.iter().any(|s| *s > 0.0) {
        run_sc.noise.1 = d.noise_seed;
    }
    let _ = n;
    let cols = run_sc.columns();
    let mut tracker =
        ErrorTracker::new(&cols, &states, sc.design.model.inputs.len(), initial_error);
    let mut rec = crate::simulation::Recorder::default();
    let mut growth = crate::excitation::PhiGrowth::new();
    let (stats, result) = if cfg.keep_trajectories {
        run(&run_sc, &mut [&mut tracker, &mut growth, &mut rec])
    } else {
        run(&run_sc, &mut [&mut tracker, &mut growth])
    };
    let ok = result.is_ok();
    RunOutcome {
        draw: d,
        initial_error,
        converged: ok && tracker.below_1.is_some(),
        t_1pct: if ok { tracker.below_1 } else { None },
        t_01pct: if ok { tracker.below_01 } else { None },
        final_error: tracker.last,
        max_abs_u: tracker.max_u,
        // A failure caused by the growth of Φ says so, whatever signal blew up last.
        failure: result.as_ref().err().map(|e| match growth.short_blame() {
            Some(b) => format!("{e}; {b}"),
            None => e.to_string(),
        }),
        failure_time: result.as_ref().err().and_then(|e| e.time()),
        steps: stats.steps,
        wall_time: stats.wall_time,
        trajectory: cfg.keep_trajectories.then_some(rec),
    }
}

/// Every kept trajectory as one CSV: a column `run`, then the scenario's columns, the runs in
/// the order given (runs without a trajectory are left out).
pub fn trajectories_csv(columns: &[String], runs: &[RunOutcome]) -> String {
    let mut s = String::from("run");
    for c in columns {
        s.push(',');
        s.push_str(&crate::escape::csv_field(c));
    }
    s.push('\n');
    for r in runs {
        let Some(rec) = &r.trajectory else { continue };
        for row in rec.data.chunks(rec.width.max(1)) {
            s.push_str(&r.draw.run.to_string());
            for v in row {
                s.push(',');
                s.push_str(&crate::simulation::output::csv_number(*v));
            }
            s.push('\n');
        }
    }
    s
}

/// Runs the sweep on `threads` threads (all cores when `None`), calling `done` after each run
/// (from the thread that ran it). The outcomes are in the order of the run indices.
///
/// # Errors
///
/// The thread pool could not be built.
pub fn sweep(
    sc: &Scenario,
    cfg: &SweepConfig,
    threads: Option<usize>,
    done: &(dyn Fn(&RunOutcome) + Sync),
) -> Result<Vec<RunOutcome>, String> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        pool = pool.num_threads(t);
    }
    let pool = pool.build().map_err(|e| e.to_string())?;
    let indices = cfg.indices();
    Ok(pool.install(|| {
        indices
            .par_iter()
            .map(|&k| {
                let o = run_one(sc, cfg, k);
                done(&o);
                o
            })
            .collect()
    }))
}

/// The statistics of a set of runs.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SweepSummary {
    /// The observer.
    pub observer: ObserverKind,
    /// Runs.
    pub runs: usize,
    /// Converged (see [`RunOutcome::converged`]).
    pub converged: usize,
    /// Stopped early (a blow-up, a limit, a covariance, …).
    pub failed: usize,
    /// Reached the end without converging.
    pub not_converged: usize,
    /// `converged / runs`.
    pub fraction_converged: f64,
    /// `failed / runs`.
    pub fraction_failed: f64,
    /// Median time to 1 % over the converged runs.
    pub t_1pct_median: Option<f64>,
    /// 90 % quantile of the same.
    pub t_1pct_p90: Option<f64>,
    /// Median final error over the runs that reached the end.
    pub final_error_median: Option<f64>,
    /// Per level of the first specification with levels: (level, runs, converged).
    pub by_level: Vec<LevelSummary>,
    /// Mean wall time per integration step, microseconds (over runs with steps).
    pub us_per_step: Option<f64>,
    /// Integration steps of all runs (with the wall time, what merging shards needs).
    pub total_steps: u64,
    /// Wall time of all runs' integrations, seconds.
    pub total_wall_time: f64,
}

/// The runs of one level.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LevelSummary {
    /// The specification.
    pub vary: String,
    /// The level's size as text.
    pub level: String,
    /// Its size as a number.
    pub size: f64,
    /// Runs.
    pub runs: usize,
    /// Converged.
    pub converged: usize,
    /// Failed.
    pub failed: usize,
}

/// The `q` quantile (nearest rank) of `v`, sorted in place.
fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[i])
}

impl SweepSummary {
    /// The statistics of `runs` of a sweep that varied `vary`.
    pub fn of(observer: ObserverKind, runs: &[RunOutcome], vary: &[Vary]) -> SweepSummary {
        let converged = runs.iter().filter(|r| r.converged).count();
        let failed = runs.iter().filter(|r| r.failure.is_some()).count();
        let mut t1: Vec<f64> = runs.iter().filter_map(|r| r.t_1pct).collect();
        let mut fe: Vec<f64> = runs
            .iter()
            .filter(|r| r.failure.is_none())
            .map(|r| r.final_error)
            .collect();
        let (steps, wall) = runs
            .iter()
            .fold((0u64, 0.0), |(s, w), r| (s + r.steps, w + r.wall_time));
        let by_level = vary
            .iter()
            .enumerate()
            .find(|(_, v)| v.distribution.levels() > 1)
            .map(|(i, v)| {
                (0..v.distribution.levels())
                    .map(|l| {
                        let of: Vec<&RunOutcome> =
                            runs.iter().filter(|r| r.draw.levels[i] == l).collect();
                        LevelSummary {
                            vary: v.text.clone(),
                            level: v.distribution.level_text(l),
                            size: v.distribution.level_size(l),
                            runs: of.len(),
                            converged: of.iter().filter(|r| r.converged).count(),
                            failed: of.iter().filter(|r| r.failure.is_some()).count(),
                        }
                    })
                    .collect()
            })
            .unwrap_or_default();
        let frac = |c: usize| {
            if runs.is_empty() {
                0.0
            } else {
                c as f64 / runs.len() as f64
            }
        };
        SweepSummary {
            observer,
            runs: runs.len(),
            converged,
            failed,
            not_converged: runs.len() - converged - failed,
            fraction_converged: frac(converged),
            fraction_failed: frac(failed),
            t_1pct_median: quantile(&mut t1, 0.5),
            t_1pct_p90: quantile(&mut t1, 0.9),
            final_error_median: quantile(&mut fe, 0.5),
            by_level,
            us_per_step: (steps > 0).then(|| 1e6 * wall / steps as f64),
            total_steps: steps,
            total_wall_time: wall,
        }
    }
}

/// The header of `runs.csv` for a scenario of `n` states named `states` and the
/// specifications `vary`.
pub fn csv_header(states: &[&str], vary: &[Vary]) -> Vec<String> {
    let mut h = vec!["run".to_string()];
    h.extend((0..vary.len()).map(|i| format!("level{}", i + 1)));
    h.extend(states.iter().map(|s| format!("{s}_hat0")));
    for v in vary {
        if let Target::PlantParameter(p) = &v.target {
            h.push(p.clone());
        }
    }
    h.extend(
        [
            "noise_seed",
            "initial_error",
            "converged",
            "t_1pct",
            "t_01pct",
            "final_error",
            "max_abs_u",
            "failure_time",
            "failure",
        ]
        .map(String::from),
    );
    h
}

/// One row of `runs.csv` (numbers in the shortest form that reads back exactly; empty for
/// none).
pub fn csv_row(r: &RunOutcome) -> Vec<String> {
    let num = crate::simulation::output::csv_number;
    let opt = |v: Option<f64>| v.map_or(String::new(), num);
    let mut row = vec![r.draw.run.to_string()];
    row.extend(r.draw.levels.iter().map(|l| (l + 1).to_string()));
    row.extend(r.draw.x0_hat.iter().map(|v| num(*v)));
    row.extend(r.draw.parameters.iter().map(|(_, v)| num(*v)));
    row.push(r.draw.noise_seed.to_string());
    row.push(num(r.initial_error));
    row.push(r.converged.to_string());
    row.push(opt(r.t_1pct));
    row.push(opt(r.t_01pct));
    row.push(num(r.final_error));
    row.push(num(r.max_abs_u));
    row.push(opt(r.failure_time));
    row.push(r.failure.clone().unwrap_or_default());
    row
}

/// `runs.csv` as text: the header, one line per run in the order given.
pub fn csv(states: &[&str], vary: &[Vary], runs: &[RunOutcome]) -> String {
    let line = |fields: Vec<String>| {
        fields
            .iter()
            .map(|f| crate::escape::csv_field(f).into_owned())
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut s = line(csv_header(states, vary));
    s.push('\n');
    for r in runs {
        s.push_str(&line(csv_row(r)));
        s.push('\n');
    }
    s
}
