//! Simulation (Sec. 5): scenario files, the closed loop of plant + observer + estimator +
//! controller as one ODE, the runner and its observers, and the summary of a run.

pub mod output;
pub mod run;
pub mod scenario;
pub mod setup;
pub mod summary;
pub mod system;

pub use run::{run, Observer, Recorder, RunError, RunStats};
pub use scenario::ScenarioFile;
pub use setup::{Scenario, SetupError};
pub use summary::Summary;

use crate::design::Design;

/// Column names of a run's samples: `t`, `x`, `x̂`, `x̃ = x̂ − x`, `θ̂`, `θ̃ = θ̂ − θ`, the
/// measured `y`, `u` (names from the model), and the estimates `φ̂_k` of the extra
/// coordinates of `z` that the design estimates (`phi1_hat`, …).
pub fn columns(d: &Design) -> Vec<String> {
    let (m, nz) = (&d.model, d.immersion.nz());
    let states: Vec<&str> = m.states.iter().map(|s| m.name_of(*s)).collect();
    let mut c = vec!["t".to_string()];
    c.extend(states.iter().map(|s| s.to_string()));
    c.extend(states.iter().map(|s| format!("{s}_hat")));
    c.extend(states.iter().map(|s| format!("{s}_err")));
    c.extend((1..=nz).map(|j| format!("theta{j}_hat")));
    c.extend((1..=nz).map(|j| format!("theta{j}_err")));
    c.extend(m.outputs.iter().map(|s| m.name_of(*s).to_string()));
    c.extend(m.inputs.iter().map(|s| m.name_of(*s).to_string()));
    c.extend(estimated_phi(d).map(|k| format!("phi{}_hat", k - m.n() + 1)));
    c
}

/// The rows `k ≥ n` of `z` (extra coordinates) whose estimate the design delivers.
pub fn estimated_phi(d: &Design) -> impl Iterator<Item = usize> + '_ {
    let n = d.model.n();
    d.reconstruction
        .estimated_coordinates
        .iter()
        .copied()
        .filter(move |&k| k >= n)
}
