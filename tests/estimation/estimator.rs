//! The `Estimator` trait's defaults (`src/estimation/mod.rs`).

use gpebo::estimation::{Estimator, FiniteTime, FiniteTimeConfig};

/// An estimator that keeps only the trait's defaults.
struct Bare;

impl Estimator for Bare {
    fn state_dim(&self) -> usize {
        2
    }
    fn init(&self, s: &mut [f64]) {
        s.fill(0.0);
    }
    fn derivative(&mut self, _s: &[f64], _y: &[f64], _psi: &[f64], ds: &mut [f64]) {
        ds.fill(0.0);
    }
    fn estimate(&mut self, s: &[f64], eta: &mut [f64]) {
        eta.copy_from_slice(s);
    }
    fn name(&self) -> &'static str {
        "bare"
    }
}

/// Without its own `entry_name`, entry `k` is "state entry k+1" (1-based), so a failure
/// still names the entry; `FiniteTime` keeps the default.
#[test]
fn the_default_entry_name_is_the_one_based_index() {
    let names: Vec<String> = (0..2).map(|k| Bare.entry_name(k)).collect();
    assert_eq!(names, ["state entry 1", "state entry 2"]);
    let ft = FiniteTime::try_new(
        1,
        FiniteTimeConfig {
            delta: 0.5,
            eta0: vec![0.0; 2],
            weighting: Default::default(),
        },
    )
    .unwrap();
    // The finite-time estimator names its own entries: Ω packed (3), then b (2).
    assert_eq!(
        ft.entry_name(1),
        "Ω[1,2] (an entry of the Gramian ∫ψᵀψ over the window)"
    );
    assert_eq!(ft.entry_name(4), "b2 (an entry of ∫ψᵀY over the window)");
    // The default memory is empty and restoring it changes nothing.
    let mut out = vec![7.0];
    Bare.memory(&mut out);
    assert_eq!(out, [7.0]);
}
