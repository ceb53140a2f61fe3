//! Gradient estimator.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{Estimator, Gradient};

#[test]
fn converges_on_exciting_regression() {
    // A moderate gain: with p = 1 a large gain only chases the projection
    // onto the current ψ(t) and converges more slowly (γ = 20 fails here).
    let est = Gradient::try_new(1, 1.0, vec![0.0; 3]).unwrap();
    assert_eq!(est.name(), "gradient");
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 60.0, 1.0, |_, _, _| {});
    let err = sim.error(&s);
    assert!(err < 1e-5, "error {err}");
}

#[test]
fn per_entry_gain() {
    let est = Gradient::try_new(1, vec![1.0, 1.0, 0.5], vec![0.0; 3]).unwrap();
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 80.0, 1.0, |_, _, _| {});
    assert!(sim.error(&s) < 1e-3);
}
