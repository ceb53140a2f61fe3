//! How far `Φ` has grown during a run: the cheap part of D5 that every simulation can watch,
//! so that a failure caused by an unstable `W(y(t), u(t))` says so instead of blaming the
//! signal that finally blew up.

use crate::simulation::system::ClosedLoop;
use crate::simulation::Monitor;

/// `max |Φ_ij|` at which a failure is blamed on the growth of `Φ` (it starts at 1).
pub const PHI_GROWTH_BLAME: f64 = 1e6;

/// Watches `max |Φ_ij|` at every sample (a GPEBO in the loop; other observers have no `Φ`).
#[derive(Clone, Debug, Default)]
pub struct PhiGrowth {
    /// Largest `|Φ_ij|` at the last sample seen.
    pub last_max: f64,
    /// The time of that sample.
    pub last_t: f64,
    /// Whether a GPEBO was seen at all.
    pub seen: bool,
}

impl PhiGrowth {
    /// A monitor that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes in `Φ` (row-major, any shape) at time `t`.
    pub fn observe(&mut self, t: f64, phi: &[f64]) {
        self.seen = true;
        self.last_t = t;
        // A NaN entry counts as unbounded growth.
        self.last_max = phi.iter().fold(0.0_f64, |a, v| {
            if v.is_nan() {
                f64::INFINITY
            } else {
                a.max(v.abs())
            }
        });
    }

    /// The average exponential rate `ln(max |Φ_ij|) / t` up to the last sample (1/s).
    pub fn rate(&self) -> Option<f64> {
        (self.seen && self.last_t > 0.0 && self.last_max > 1.0)
            .then(|| self.last_max.ln() / self.last_t)
    }

    /// When `Φ` had grown past [`PHI_GROWTH_BLAME`]: why, in words, as the likely cause of a
    /// failure.
    pub fn blame(&self) -> Option<String> {
        if !(self.seen && self.last_max > PHI_GROWTH_BLAME) {
            return None;
        }
        let rate = self.rate().unwrap_or(f64::NAN);
        Some(format!(
            "Φ had grown to max |Φ_ij| = {:.3e} by t = {} s (from 1 at t = 0: about e^({:.3} t)), so \
             W(y(t), u(t)) is not stable along this run (the paper's condition D5): the regressor ψ \
             and the estimator's equations grow with it, which is the likely cause; `gpebo \
             excitation` shows the growth",
            self.last_max,
            crate::escape::num(self.last_t),
            rate
        ))
    }

    /// [`PhiGrowth::blame`] in a few words, for a table cell.
    pub fn short_blame(&self) -> Option<String> {
        if !(self.seen && self.last_max > PHI_GROWTH_BLAME) {
            return None;
        }
        Some(format!(
            "Φ had grown to {:.3e} (about e^({:.3} t)): W(y, u) not stable (D5)",
            self.last_max,
            self.rate().unwrap_or(f64::NAN)
        ))
    }
}

impl Monitor for PhiGrowth {
    fn sample(&mut self, _t: f64, _row: &[f64]) {}

    fn state(&mut self, t: f64, _s: &[f64], sys: &mut ClosedLoop) {
        if let Some(g) = sys.observer().as_gpebo() {
            self.observe(t, g.phi());
        }
    }
}
