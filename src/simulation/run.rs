//! The runner: integrates the closed loop sample by sample and hands every sample to
//! observers (a recorder, a progress bar, ...). Blow-up, non-finite values and signals that
//! leave their limits stop the run with the signal and the time.

use super::setup::Scenario;
use super::system::ClosedLoop;
use crate::integrators::{IntegrationError, Integrator, StepStats};
use crate::observer::StateObserver;

/// Something that watches the run (argmin-style: CSV writing and progress bars are just
/// observers of the runner).
pub trait Monitor {
    /// Called with every recorded sample (the row follows [`super::Columns`]).
    fn sample(&mut self, t: f64, row: &[f64]);
    /// Called with every sample's full state and the system, for observers that need more
    /// than the recorded columns (the excitation analysis evaluates ψ here).
    fn state(&mut self, _t: f64, _s: &[f64], _sys: &mut ClosedLoop) {}
    /// Called once at the end, successful or not.
    fn finish(&mut self) {}
}

/// Keeps every sample in memory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recorder {
    /// Row-major samples.
    pub data: Vec<f64>,
    /// Columns per row.
    pub width: usize,
}

impl Recorder {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.data.len().checked_div(self.width).unwrap_or(0)
    }

    /// One column as a vector.
    pub fn column(&self, c: usize) -> Vec<f64> {
        self.data.chunks(self.width).map(|r| r[c]).collect()
    }
}

impl Monitor for Recorder {
    fn sample(&mut self, _t: f64, row: &[f64]) {
        self.width = row.len();
        self.data.extend_from_slice(row);
    }
}

/// Why a run stopped early.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// A signal became NaN or infinite.
    #[error("{signal} became {value} at t = {t:.6} s")]
    NonFinite {
        /// Which signal.
        signal: String,
        /// When.
        t: f64,
        /// The value.
        value: f64,
    },
    /// A signal grew past the blow-up threshold.
    #[error("{signal} blew up: {signal} = {value:.3e}, beyond ±{limit:.1e}, at t = {t:.6} s")]
    BlowUp {
        /// Which signal.
        signal: String,
        /// When.
        t: f64,
        /// The value.
        value: f64,
        /// The threshold.
        limit: f64,
    },
    /// A signal left the scenario's `[limits]`.
    #[error("{signal} = {value:.6} left its limits [{lo}, {hi}] at t = {t:.6} s")]
    Limit {
        /// Which signal.
        signal: String,
        /// When.
        t: f64,
        /// The value.
        value: f64,
        /// Lower limit.
        lo: f64,
        /// Upper limit.
        hi: f64,
    },
    /// The adaptive step size collapsed.
    #[error("the step size collapsed to {h:.3e} at t = {t:.6} s (the closed loop is stiff or singular there)")]
    StepSizeCollapse {
        /// When.
        t: f64,
        /// The step.
        h: f64,
    },
    /// The closed loop is stiff (see [`IntegrationError::Stiff`]).
    #[error("the closed loop is stiff at t = {} s: Dormand–Prince held its step at the stability limit (h = {h:.3e}) for {steps} steps, so the run would take about {} steps; a time scale of the model (a large damping, gain or stiffness) is far faster than the others: rescale it, or make the fast part algebraic", crate::escape::num(*.t), crate::escape::num(*.estimate))]
    Stiff {
        /// Time reached.
        t: f64,
        /// The step size.
        h: f64,
        /// Steps at the stability limit.
        steps: u64,
        /// Steps the whole run would need at that step size.
        estimate: f64,
    },
    /// A fixed RK4 step did not resolve the solution (see [`IntegrationError::Unresolved`]).
    #[error("the rk4 step at t = {} s did not resolve the solution: {signal} changed by {change:.3e} in one step, and two half steps disagree (a singularity, e.g. a division by a state that crosses zero?); use method = \"dopri5\", which adapts its step and stops at a singularity, or a smaller dt", crate::escape::num(*.t))]
    Unresolved {
        /// The quantity.
        signal: String,
        /// Start of the step.
        t: f64,
        /// Its change.
        change: f64,
    },
    /// More steps than the bound on a whole run.
    #[error("more than {limit} steps in the whole run (reached t = {} s); choose a larger dt or rtol, or a shorter t_end", crate::escape::num(*.t))]
    TooManyTotalSteps {
        /// Time reached.
        t: f64,
        /// The bound.
        limit: u64,
    },
    /// Too many steps between two samples.
    #[error("more than {limit} steps between two samples at t = {t:.6} s")]
    TooManySteps {
        /// When.
        t: f64,
        /// The limit.
        limit: u64,
    },
    /// The observer's own state stopped being meaningful (a covariance that is no longer
    /// positive definite).
    #[error("{reason} at t = {} s", crate::escape::num(*.t))]
    Observer {
        /// What happened, in words.
        reason: String,
        /// When (the start of the step or the sample where it was found).
        t: f64,
    },
    /// A bad integrator configuration.
    #[error("integrator: {0}")]
    Config(String),
}

impl RunError {
    /// The signal involved, if any.
    pub fn signal(&self) -> Option<&str> {
        match self {
            RunError::NonFinite { signal, .. }
            | RunError::BlowUp { signal, .. }
            | RunError::Limit { signal, .. }
            | RunError::Unresolved { signal, .. } => Some(signal),
            _ => None,
        }
    }

    /// The time it happened, if known.
    pub fn time(&self) -> Option<f64> {
        match self {
            RunError::NonFinite { t, .. }
            | RunError::BlowUp { t, .. }
            | RunError::Limit { t, .. }
            | RunError::StepSizeCollapse { t, .. }
            | RunError::TooManySteps { t, .. }
            | RunError::TooManyTotalSteps { t, .. }
            | RunError::Stiff { t, .. }
            | RunError::Unresolved { t, .. }
            | RunError::Observer { t, .. } => Some(*t),
            RunError::Config(_) => None,
        }
    }
}

/// Statistics of a finished (or stopped) run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RunStats {
    /// Accepted integration steps.
    pub steps: u64,
    /// Rejected steps (adaptive method).
    pub rejected: u64,
    /// Right-hand side evaluations.
    pub rhs_evals: u64,
    /// Wall-clock time of the integration, seconds.
    pub wall_time: f64,
    /// Samples recorded.
    pub samples: usize,
}

/// Integrates `sc` from 0 to `t_end`, calling every monitor at each sample.
pub fn run(sc: &Scenario, monitors: &mut [&mut dyn Monitor]) -> (RunStats, Result<(), RunError>) {
    let observer = sc.build_observer();
    // A GPEBO scenario's observer is validated when it is resolved; another kind is checked
    // by `Scenario::with_observer`.
    let dim = sc.design.model.n() + observer.state_dim();
    // The same bound on a whole run for every method.
    match sc
        .method
        .integrator(dim, super::scenario::MAX_FIXED_STEPS as u64)
    {
        Ok(integ) => run_with(sc, observer, integ, monitors),
        Err(e) => (RunStats::default(), Err(RunError::Config(e.to_string()))),
    }
}

/// Integrates `sc` from 0 to `t_end` with the observer `observer` in the loop and the
/// integrator `integ` (sized for the plant's and the observer's states), calling every
/// monitor at each sample. [`run`] is this with the scenario's own observer and method.
pub fn run_with(
    sc: &Scenario,
    observer: Box<dyn StateObserver>,
    mut integ: impl Integrator,
    monitors: &mut [&mut dyn Monitor],
) -> (RunStats, Result<(), RunError>) {
    let mut sys = ClosedLoop::with_observer(sc, observer);
    let mut s = sys.initial_state(sc);
    let columns = sc.columns();
    let names = columns.names();
    let limits: Vec<(usize, f64, f64)> = sc
        .limits
        .iter()
        .filter_map(|(n, lo, hi)| columns.position(n).map(|i| (i, *lo, *hi)))
        .collect();
    let mut stats = StepStats::default();
    let mut row = Vec::with_capacity(names.len());
    let n_samples = (sc.t_end / sc.sample - 1e-9).ceil() as usize;
    let start = std::time::Instant::now();
    let mut result = Ok(());
    let mut recorded = 0;
    let mut t = 0.0;
    for k in 0..=n_samples {
        let t_next = if k == n_samples {
            sc.t_end
        } else {
            k as f64 * sc.sample
        };
        if k > 0 {
            let r = integ.advance(&mut sys, t, &mut s, t_next, &mut stats);
            if let Err(e) = r {
                result = Err(match e {
                    IntegrationError::NonFinite { index, t, value } => RunError::NonFinite {
                        signal: sys.state_name(sc, index),
                        t,
                        value,
                    },
                    IntegrationError::StepSizeCollapse { t, h } => {
                        RunError::StepSizeCollapse { t, h }
                    }
                    IntegrationError::TooManySteps { t, limit } => {
                        RunError::TooManySteps { t, limit }
                    }
                    IntegrationError::TooManyTotalSteps { t, limit } => {
                        RunError::TooManyTotalSteps { t, limit }
                    }
                    IntegrationError::Stiff { t, h, steps } => RunError::Stiff {
                        t,
                        h,
                        steps,
                        estimate: (sc.t_end / h).ceil(),
                    },
                    IntegrationError::Unresolved { index, t, change } => RunError::Unresolved {
                        signal: sys.state_name(sc, index),
                        t,
                        change,
                    },
                    other => RunError::Config(other.to_string()),
                });
                if let Some(reason) = sys.observer_failure() {
                    let when = result.as_ref().err().and_then(RunError::time).unwrap_or(t);
                    result = Err(RunError::Observer {
                        reason: reason.to_string(),
                        t: when,
                    });
                }
                break;
            }
            t = t_next;
        }
        // The measurement of this sample reaches the observer (a Kalman filter's update).
        sys.at_sample(t, &mut s);
        sys.row(t, &s, &sc.theta, &mut row);
        let failed =
            check_row(&row, names, &limits, sc.blow_up, t, &s, &sys, sc).map(|e| {
                match sys.observer_failure() {
                    Some(reason) => RunError::Observer {
                        reason: reason.to_string(),
                        t,
                    },
                    None => e,
                }
            });
        if let Some(err) = failed {
            result = Err(err);
            // The failing sample is recorded so that a failure report can show it.
            for o in monitors.iter_mut() {
                o.sample(t, &row);
            }
            recorded += 1;
            break;
        }
        for o in monitors.iter_mut() {
            o.sample(t, &row);
            o.state(t, &s, &mut sys);
        }
        recorded += 1;
    }
    for o in monitors.iter_mut() {
        o.finish();
    }
    let stats = RunStats {
        steps: stats.steps,
        rejected: stats.rejected,
        rhs_evals: stats.rhs_evals,
        wall_time: start.elapsed().as_secs_f64(),
        samples: recorded,
    };
    (stats, result)
}

#[allow(clippy::too_many_arguments)]
fn check_row(
    row: &[f64],
    names: &[String],
    limits: &[(usize, f64, f64)],
    blow_up: f64,
    t: f64,
    s: &[f64],
    sys: &ClosedLoop,
    sc: &Scenario,
) -> Option<RunError> {
    for (i, v) in row.iter().enumerate() {
        if !v.is_finite() {
            return Some(RunError::NonFinite {
                signal: names[i].clone(),
                t,
                value: *v,
            });
        }
        if v.abs() > blow_up {
            return Some(RunError::BlowUp {
                signal: names[i].clone(),
                t,
                value: *v,
                limit: blow_up,
            });
        }
    }
    // Internal states (Φ, estimator) can blow up before any recorded signal does.
    for (k, v) in s.iter().enumerate() {
        if !v.is_finite() {
            return Some(RunError::NonFinite {
                signal: sys.state_name(sc, k),
                t,
                value: *v,
            });
        }
        if v.abs() > blow_up {
            return Some(RunError::BlowUp {
                signal: sys.state_name(sc, k),
                t,
                value: *v,
                limit: blow_up,
            });
        }
    }
    for &(i, lo, hi) in limits {
        if row[i] < lo || row[i] > hi {
            return Some(RunError::Limit {
                signal: names[i].clone(),
                t,
                value: row[i],
                lo,
                hi,
            });
        }
    }
    None
}
