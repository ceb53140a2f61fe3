//! The summary of a run: how fast ‖θ̃‖ and ‖x̃‖ fall under 1 % and 0.1 % of their initial
//! values and stay there, final errors, effort.

use super::run::{Recorder, RunError, RunStats};
use super::setup::{Method, Scenario};
use serde::Serialize;

/// Convergence of one error norm.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Convergence {
    /// Norm at t = 0.
    pub initial: f64,
    /// Norm at the end.
    pub last: f64,
    /// First time after which the norm stays below 1 % of its initial value (None: never).
    pub t_1pct: Option<f64>,
    /// The same for 0.1 %.
    pub t_01pct: Option<f64>,
}

impl Convergence {
    /// From a norm sampled at times `t`.
    pub fn of(t: &[f64], e: &[f64]) -> Self {
        let initial = e.first().copied().unwrap_or(0.0);
        let last = e.last().copied().unwrap_or(0.0);
        let settle = |frac: f64| -> Option<f64> {
            let thr = frac * initial;
            match e.iter().rposition(|v| *v > thr) {
                None => Some(t.first().copied().unwrap_or(0.0)),
                Some(i) if i + 1 < e.len() => Some(t[i + 1]),
                Some(_) => None,
            }
        };
        Convergence {
            initial,
            last,
            t_1pct: settle(0.01),
            t_01pct: settle(0.001),
        }
    }
}

/// Everything a user wants to know about a run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Scenario file.
    pub scenario: String,
    /// Model name.
    pub model: String,
    /// Estimator.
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
    /// True θ = ξ(0) − z(0).
    pub theta: Vec<f64>,
    /// θ̂ at the end.
    pub theta_hat: Vec<f64>,
    /// Entries of θ the regression estimates (0-based).
    pub estimated_theta: Vec<usize>,
    /// States whose x̂ is reconstructed from estimated θ entries only (0-based).
    pub reconstructed_states: Vec<usize>,
    /// ‖θ̃‖ over the estimated entries.
    pub theta_error: Convergence,
    /// ‖x̃‖ over the reconstructed states.
    pub state_error: Convergence,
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
        let n = d.model.n();
        let nz = d.immersion.nz();
        let estimated: Vec<usize> = d
            .regression
            .theta_in_g
            .iter()
            .enumerate()
            .filter(|(_, g)| g.is_some())
            .map(|(j, _)| j)
            .collect();
        let reconstructed: Vec<usize> = (0..n)
            .filter(|&i| (0..nz).all(|j| d.structure.phi_zero[i][j] || estimated.contains(&j)))
            .collect();
        let t = rec.column(0);
        let norm = |cols: Vec<usize>| -> Vec<f64> {
            rec.data
                .chunks(rec.width.max(1))
                .map(|r| cols.iter().map(|&c| r[c] * r[c]).sum::<f64>().sqrt())
                .collect()
        };
        let x_err_col = 1 + 2 * n;
        let th_hat_col = 1 + 3 * n;
        let th_err_col = th_hat_col + nz;
        let theta_error = Convergence::of(
            &t,
            &norm(estimated.iter().map(|j| th_err_col + j).collect()),
        );
        let state_error = Convergence::of(
            &t,
            &norm(reconstructed.iter().map(|i| x_err_col + i).collect()),
        );
        let last = rec.data.chunks(rec.width.max(1)).last();
        let theta_hat = last.map_or_else(Vec::new, |r| r[th_hat_col..th_hat_col + nz].to_vec());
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
            scenario: sc.file.path.clone(),
            model: d.model.name.clone(),
            estimator: match &sc.estimator {
                super::setup::EstimatorSpec::Gradient { .. } => "gradient",
                super::setup::EstimatorSpec::LeastSquares(_) => "ls",
                super::setup::EstimatorSpec::LsDrem(..) => "ls+drem",
                super::setup::EstimatorSpec::KreisselmeierDrem(_) => "kreisselmeier+drem",
            }
            .to_string(),
            method,
            t_end: sc.t_end,
            success: result.is_ok(),
            failure,
            failure_signal,
            failure_time,
            theta: sc.theta.clone(),
            theta_hat,
            estimated_theta: estimated,
            reconstructed_states: reconstructed,
            theta_error,
            state_error,
            uses_true_state: sc.uses_true_state,
            stats,
        }
    }

    /// A few lines for the terminal.
    pub fn text(&self) -> String {
        let fmt_t = |t: Option<f64>| t.map_or("not reached".to_string(), |t| format!("{t:.4} s"));
        let mut s = format!(
            "{}  ({}, {}, {})\n",
            self.model, self.scenario, self.estimator, self.method
        );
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
        for (name, c) in [("|theta~|", &self.theta_error), ("|x~|", &self.state_error)] {
            s.push_str(&format!(
                "{name:<9} initial {:.4e}, final {:.4e}; below 1%: {}, below 0.1%: {}\n",
                c.initial,
                c.last,
                fmt_t(c.t_1pct),
                fmt_t(c.t_01pct)
            ));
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
