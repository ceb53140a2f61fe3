//! Kreisselmeier regressor extension + DREM.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{Estimator, KreisselmeierDrem, KreisselmeierDremConfig};

fn kd(indices: Option<Vec<usize>>) -> KreisselmeierDrem {
    KreisselmeierDrem::try_new(
        1,
        KreisselmeierDremConfig {
            a: 1.0,
            gamma: 1e4.into(),
            indices,
            eta0: vec![0.0; 3],
        },
    )
    .unwrap()
}

#[test]
fn identity_and_convergence() {
    let mut sim = RegressionSim::new(kd(None), &ETA3, 1, psi3);
    assert_eq!(sim.est.name(), "kreisselmeier+drem");
    let s = sim.run(1e-2, 40.0, 0.5, |t, sim, s| {
        let mut ycal = [0.0; 3];
        let delta = sim.est.extended_regression(s, &mut ycal);
        for i in 0..3 {
            let lhs = delta * ETA3[i];
            let scale = ycal[i].abs().max(lhs.abs()).max(1e-12);
            assert!((lhs - ycal[i]).abs() <= 1e-8 * scale, "t = {t} i = {i}");
        }
    });
    let err = sim.error(&s);
    assert!(err < 1e-4, "error {err}, estimate {:?}", sim.estimate(&s));
}

#[test]
fn entries_outside_index_set_report_eta0() {
    let mut sim = RegressionSim::new(kd(Some(vec![1])), &ETA3, 1, psi3);
    let s = sim.run(1e-2, 1.0, 1.0, |_, _, _| {});
    let eta = sim.estimate(&s);
    assert_eq!(eta[0], 0.0);
    assert_eq!(eta[2], 0.0);
    assert_eq!(sim.est.state_dim(), 6 + 3 + 1);
}
