//! The summary of a run: how fast ‖θ̃‖ and ‖x̃‖ fall under 1 % and 0.1 % of their reference
//! values and stay there, per state too, final errors, effort. Only the states the design
//! delivers are counted in ‖x̃‖; the others are named, with the reason.

use super::run::{Recorder, RunError, RunStats};
use super::setup::{Method, Scenario};
use serde::Serialize;

/// An error below `ROUND_OFF × scale` counts as zero (round-off of the arithmetic).
pub const ROUND_OFF: f64 = 1e-12;

/// What the 1 % and 0.1 % thresholds are relative to.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// The error at t = 0.
    Initial,
    /// The initial error was zero (round-off): the first error that is not.
    FirstNonZero,
    /// The error is round-off all along: the scale of the quantity itself.
    Scale,
}

/// Convergence of one error norm.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Convergence {
    /// Norm at t = 0.
    pub initial: f64,
    /// Norm at the end.
    pub last: f64,
    /// The value the thresholds are relative to.
    pub reference: f64,
    /// Where the reference comes from.
    pub reference_kind: Reference,
    /// First time after which the norm stays below 1 % of the reference (None: never).
    pub t_1pct: Option<f64>,
    /// The same for 0.1 %.
    pub t_01pct: Option<f64>,
    /// The longest stretch under 1 % that ends above it again, as `[start, end]` (`end`:
    /// the first sample above again); `None` when there is none. Tells a user how close an
    /// error that did not settle came.
    pub longest_dip_1pct: Option<[f64; 2]>,
    /// The same for 0.1 %.
    pub longest_dip_01pct: Option<[f64; 2]>,
}

impl Convergence {
    /// From a norm sampled at times `t`, for a quantity of magnitude `scale` (the largest
    /// norm of the true values over the run). The reference is the initial error; when that
    /// is zero (below [`ROUND_OFF`] × scale), the first error that is not; when there is none,
    /// the scale itself, so that an error at round-off all along has converged at t = 0.
    pub fn of(t: &[f64], e: &[f64], scale: f64) -> Self {
        let initial = e.first().copied().unwrap_or(0.0);
        let last = e.last().copied().unwrap_or(0.0);
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let zero = ROUND_OFF * scale;
        let (reference, reference_kind) = if initial > zero {
            (initial, Reference::Initial)
        } else if let Some(v) = e.iter().find(|v| **v > zero) {
            (*v, Reference::FirstNonZero)
        } else {
            (scale, Reference::Scale)
        };
        let settle = |frac: f64| -> Option<f64> {
            let thr = (frac * reference).max(zero);
            // A NaN error counts as above the threshold.
            match e.iter().rposition(|v| v.is_nan() || *v > thr) {
                None => Some(t.first().copied().unwrap_or(0.0)),
                Some(i) if i + 1 < e.len() => Some(t[i + 1]),
                Some(_) => None,
            }
        };
        // The longest stretch under the threshold that rises above it again.
        let dip = |frac: f64| -> Option<[f64; 2]> {
            let thr = (frac * reference).max(zero);
            let mut best: Option<[f64; 2]> = None;
            let mut start = None;
            for (i, v) in e.iter().enumerate() {
                let below = *v <= thr;
                match (below, start) {
                    (true, None) => start = Some(t[i]),
                    (false, Some(s0)) => {
                        let longer = match best {
                            None => true,
                            Some([a, b]) => t[i] - s0 > b - a,
                        };
                        if longer {
                            best = Some([s0, t[i]]);
                        }
                        start = None;
                    }
                    _ => {}
                }
            }
            best
        };
        Convergence {
            initial,
            last,
            reference,
            reference_kind,
            t_1pct: settle(0.01),
            t_01pct: settle(0.001),
            longest_dip_1pct: dip(0.01),
            longest_dip_01pct: dip(0.001),
        }
    }
}

impl Convergence {
    /// When the norm settled under 1 %: `"0.9312 s"`, `"not reached"`, or, when it was
    /// under and rose again, `"not settled (under from 0.6485 s to 1.9574 s at most)"`
    /// (the longest such stretch).
    pub fn text_1pct(&self) -> String {
        settling_text(self.t_1pct, self.longest_dip_1pct)
    }

    /// The same for 0.1 %.
    pub fn text_01pct(&self) -> String {
        settling_text(self.t_01pct, self.longest_dip_01pct)
    }
}

fn settling_text(settled: Option<f64>, dip: Option<[f64; 2]>) -> String {
    match (settled, dip) {
        (Some(t), _) => format!("{t:.4} s"),
        (None, Some([a, b])) => format!("not settled (under from {a:.4} s to {b:.4} s at most)"),
        (None, None) => "not reached".to_string(),
    }
}

/// How one state fared.
#[derive(Clone, Debug, Serialize)]
pub struct StateSummary {
    /// The state's name.
    pub name: String,
    /// How the design delivers it (`measured`, `theta`, `coordinate`, `none`).
    pub via: String,
    /// Its error |x̂ − x| (modulo the period for an angle); `None` for a state not
    /// delivered.
    pub error: Option<Convergence>,
    /// Why it is not delivered.
    pub reason: Option<String>,
}

/// Everything a user wants to know about a run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Scenario file.
    pub scenario: String,
    /// Model name.
    pub model: String,
    /// The observer in the loop (`gpebo`, `ekf`, `ukf`).
    pub observer: super::ObserverKind,
    /// The GPEBO's estimator (`none` for another observer).
    pub estimator: String,
    /// Integration method.
    pub method: String,
    /// Horizon.
    pub t_end: f64,
    /// The run reached `t_end` without numerical trouble.
    pub success: bool,
    /// Why it stopped, if it did.
    pub failure: Option<String>,
    /// Which signal, if one.
    pub failure_signal: Option<String>,
    /// When.
    pub failure_time: Option<f64>,
    /// The likely cause of the failure, when something that watched the run knows it
    /// (e.g. [`crate::excitation::PhiGrowth::blame`]); set by the caller, `None` here.
    pub likely_cause: Option<String>,
    /// True θ = ξ(0) − z(0).
    pub theta: Vec<f64>,
    /// θ̂ at the end.
    pub theta_hat: Vec<f64>,
    /// Entries of θ the regression estimates (0-based).
    #[serde(skip)]
    pub estimated_theta: Vec<usize>,
    /// The same, named (`theta2`, ...).
    #[serde(rename = "estimated_theta")]
    pub estimated_theta_names: Vec<String>,
    /// States the design delivers (0-based).
    #[serde(skip)]
    pub reconstructed_states: Vec<usize>,
    /// The same, named.
    #[serde(rename = "reconstructed_states")]
    pub reconstructed_names: Vec<String>,
    /// States the observer does not deliver, named (left out of ‖x̃‖).
    pub not_reconstructed: Vec<String>,
    /// ‖θ̃‖ over the estimated entries (`None` for an observer without `θ`).
    pub theta_error: Option<Convergence>,
    /// ‖x̃‖ over the delivered states.
    pub state_error: Convergence,
    /// Each state: its route and its error.
    pub states: Vec<StateSummary>,
    /// The controller reads true states: such a loop is not realisable.
    pub uses_true_state: bool,
    /// Effort.
    pub stats: RunStats,
}

impl Summary {
    /// Builds the summary from the recorded samples.
    pub fn new(
        sc: &Scenario,
        rec: &Recorder,
        stats: RunStats,
        result: &Result<(), RunError>,
    ) -> Summary {
        let d = &sc.design;
        let gpebo = sc.observer == super::ObserverKind::Gpebo;
        let cols = sc.columns();
        let nz = cols.theta_len();
        let estimated: Vec<usize> = if gpebo {
            d.regression
                .theta_estimated()
                .into_iter()
                .enumerate()
                .filter(|(_, e)| *e)
                .map(|(j, _)| j)
                .collect()
        } else {
            Vec::new()
        };
        let rc = &d.reconstruction;
        // A Kalman filter estimates every state (whether the outputs determine it is for the
        // error to show).
        let reconstructed: Vec<usize> = if gpebo {
            rc.delivered()
        } else {
            (0..d.model.n()).collect()
        };
        let t = rec.column(0);
        let norm = |cols: Vec<usize>| -> Vec<f64> {
            rec.data
                .chunks(rec.width.max(1))
                .map(|r| cols.iter().map(|&c| r[c] * r[c]).sum::<f64>().sqrt())
                .collect()
        };
        let max = |v: Vec<f64>| v.into_iter().fold(0.0, f64::max);
        let theta_scale = estimated
            .iter()
            .map(|&j| sc.theta[j] * sc.theta[j])
            .sum::<f64>()
            .sqrt();
        let theta_error = gpebo.then(|| {
            Convergence::of(
                &t,
                &norm(estimated.iter().map(|&j| cols.theta_err(j)).collect()),
                theta_scale,
            )
        });
        let state_error = Convergence::of(
            &t,
            &norm(reconstructed.iter().map(|&i| cols.x_err(i)).collect()),
            max(norm(reconstructed.iter().map(|&i| cols.x(i)).collect())),
        );
        let name = |i: usize| d.model.name_of(d.model.states[i]).to_string();
        let states: Vec<StateSummary> = rc
            .states
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let delivered = reconstructed.contains(&i);
                StateSummary {
                    name: name(i),
                    via: if gpebo {
                        m.via.as_str().to_string()
                    } else {
                        sc.observer.name().to_string()
                    },
                    error: delivered.then(|| {
                        Convergence::of(&t, &norm(vec![cols.x_err(i)]), max(norm(vec![cols.x(i)])))
                    }),
                    reason: (!delivered).then(|| m.note.clone()),
                }
            })
            .collect();
        let last = rec.data.chunks(rec.width.max(1)).last();
        let theta_hat = last.map_or_else(Vec::new, |r| {
            r[cols.theta_hat(0)..cols.theta_hat(nz)].to_vec()
        });
        let method = match &sc.method {
            Method::Rk4 { dt } => format!("rk4 (dt = {dt:e})"),
            Method::DormandPrince { rtol, atol } => {
                format!("dopri5 (rtol = {rtol:e}, atol = {atol:e})")
            }
        };
        let (failure, failure_signal, failure_time) = match result {
            Ok(()) => (None, None, None),
            Err(e) => (
                Some(e.to_string()),
                e.signal().map(str::to_string),
                e.time(),
            ),
        };
        Summary {
            scenario: sc.source.clone(),
            model: d.model.name.clone(),
            observer: sc.observer,
            estimator: if gpebo {
                sc.estimator.kind().name().to_string()
            } else {
                "none".to_string()
            },
            method,
            t_end: sc.t_end,
            success: result.is_ok(),
            failure,
            failure_signal,
            failure_time,
            likely_cause: None,
            theta: if gpebo { sc.theta.clone() } else { Vec::new() },
            theta_hat,
            estimated_theta_names: estimated
                .iter()
                .map(|j| format!("theta{}", j + 1))
                .collect(),
            estimated_theta: estimated,
            reconstructed_names: reconstructed.iter().map(|&i| name(i)).collect(),
            reconstructed_states: reconstructed,
            not_reconstructed: if gpebo {
                rc.not_delivered().into_iter().map(name).collect()
            } else {
                Vec::new()
            },
            theta_error,
            state_error,
            states,
            uses_true_state: sc.uses_true_state,
            stats,
        }
    }

    /// A few lines for the terminal.
    pub fn text(&self) -> String {
        let mut s = match self.observer {
            super::ObserverKind::Gpebo => format!(
                "{}  ({}, {}, {})\n",
                self.model, self.scenario, self.estimator, self.method
            ),
            other => format!(
                "{}  ({}, observer {}, {})\n",
                self.model,
                self.scenario,
                other.name(),
                self.method
            ),
        };
        if let Some(f) = &self.failure {
            s.push_str(&format!("FAILED: {f}\n"));
        } else {
            s.push_str(&format!(
                "reached t = {} s\n",
                crate::escape::num(self.t_end)
            ));
        }
        if self.uses_true_state {
            s.push_str("note: the controller reads true states; this loop is a study, not a realisable design\n");
        }
        let line = |name: &str, c: &Convergence| {
            let of = match c.reference_kind {
                Reference::Initial => String::new(),
                Reference::FirstNonZero => {
                    format!(" (of the first non-zero error {:.3e})", c.reference)
                }
                Reference::Scale => format!(
                    " (of the scale {:.3e}: the error is round-off)",
                    c.reference
                ),
            };
            format!(
                "{name:<9} initial {:.4e}, final {:.4e}; below 1%: {}, below 0.1%: {}{of}\n",
                c.initial,
                c.last,
                c.text_1pct(),
                c.text_01pct()
            )
        };
        if let Some(c) = &self.theta_error {
            s.push_str(&line("|theta~|", c));
        }
        if self.reconstructed_names.is_empty() {
            s.push_str("|x~|      no state is delivered by this observer\n");
        } else {
            s.push_str(&line("|x~|", &self.state_error));
            s.push_str(&format!(
                "          over {}\n",
                self.reconstructed_names.join(", ")
            ));
        }
        for st in &self.states {
            match (&st.error, &st.reason) {
                (Some(c), _) => s.push_str(&format!(
                    "  {:<8} {:<10} final error {:.3e}; below 1%: {}\n",
                    st.name,
                    st.via,
                    c.last,
                    c.text_1pct()
                )),
                (None, Some(r)) => s.push_str(&format!(
                    "  {:<8} NOT DELIVERED, left out of |x~|: {r}\n",
                    st.name
                )),
                _ => {}
            }
        }
        if self.estimated_theta.len() < self.theta.len() {
            s.push_str(&format!(
                "theta entries not in the regression (held at 0): {}\n",
                (0..self.theta.len())
                    .filter(|j| !self.estimated_theta.contains(j))
                    .map(|j| format!("theta{}", j + 1))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        s.push_str(&format!(
            "steps {}, rejected {}, rhs evaluations {}, wall time {:.3} s\n",
            self.stats.steps, self.stats.rejected, self.stats.rhs_evals, self.stats.wall_time
        ));
        s
    }
}
