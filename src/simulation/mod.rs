//! Simulation (Sec. 5): scenario files, the closed loop of plant + observer + estimator +
//! controller as one ODE, the runner and its observers, and the summary of a run.

pub mod builder;
pub mod columns;
#[cfg(feature = "plot")]
pub(crate) mod figures;
pub mod output;
pub mod run;
pub mod scenario;
pub mod setup;
pub mod summary;
pub mod system;

pub use builder::ScenarioBuilder;
pub use columns::Columns;
pub use run::{run, run_with, Monitor, Recorder, RunError, RunStats};
pub use scenario::ScenarioFile;
pub use setup::{
    estimator_from_toml, KalmanSettings, Measurements, ObserverKind, Scenario, SetupError,
};
pub use summary::Summary;

use crate::design::Design;

/// The column names of a design's runs (see [`Columns`]).
pub fn columns(d: &Design) -> Vec<String> {
    Columns::of(d).names().to_vec()
}

/// The rows `k ≥ n` of `z` (extra coordinates) whose estimate the design delivers.
pub use crate::observer::gpebo::estimated_extra as estimated_phi;
