//! LS + DREM: the identity Δ η = 𝐘 along a simulated run, and convergence.

use super::common::{psi3, RegressionSim, ETA3};
use gpebo::estimation::{Drem, DremConfig, Estimator, LeastSquaresConfig};

fn drem(indices: Option<Vec<usize>>, eta0: Vec<f64>) -> Drem {
    drem_f0(indices, eta0, 1.0)
}

fn drem_f0(indices: Option<Vec<usize>>, eta0: Vec<f64>, f0: f64) -> Drem {
    Drem::try_new(
        1,
        LeastSquaresConfig::new(2.0, 0.5, f0, eta0),
        DremConfig {
            gamma: 20.0.into(),
            indices,
        },
    )
    .unwrap()
}

#[test]
fn extended_regression_is_zero_at_start() {
    // At t = 0, I − z f0 F = 0 exactly: Δ = 0 and 𝐘 = adj(0)(…) = 0, no NaN.
    let mut est = drem(None, vec![0.3, -0.1, 2.0]);
    let mut s = vec![0.0; est.state_dim()];
    est.init(&mut s);
    let mut ycal = [f64::NAN; 3];
    let delta = est.extended_regression(&s, &mut ycal);
    assert_eq!(delta, 0.0);
    assert!(ycal.iter().all(|v| v.abs() < 1e-15), "{ycal:?}");
    assert_eq!(est.theta(&s), &[0.3, -0.1, 2.0]);
    assert_eq!(est.name(), "ls+drem");
}

#[test]
fn drem_identity_holds_along_the_run() {
    drem_identity_with_f0(1.0);
}

/// With `f0 ≠ 1` (every bundled scenario has `f0 = 10`): `z·f0` and `z/f0` differ.
#[test]
fn drem_identity_holds_with_f0_not_one() {
    drem_identity_with_f0(4.0);
}

fn drem_identity_with_f0(f0: f64) {
    // F⁻¹(η̂ − η) = z f0 (η0 − η) with one gain  ⇒  Δ η_i = 𝐘_i.
    //
    // Right after t = 0 every a_j = 1 − z f0 μ_j is tiny and is computed by
    // cancellation from z ≈ 1 and μ_j ≈ 1/f0, so it carries an absolute
    // rounding error of a few ε and a relative one of ~ε/a_j: that is the
    // conditioning of the (F, z) state, not a failure of the identity. So
    // the 1e-8 relative bound is asserted once min_j a_j ≥ 1e-5 (t ≳ 0.2
    // here), and before that the residual must stay within 1e3·ε/min_j a_j.
    let est = drem_f0(None, vec![0.3, -0.1, 2.0], f0);
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let mut worst: f64 = 0.0;
    let mut strict = 0;
    let mut min_delta = f64::INFINITY;
    sim.run(1e-3, 20.0, 0.05, |t, sim, s| {
        let mut ycal = [0.0; 3];
        let delta = sim.est.extended_regression(s, &mut ycal);
        let ls = sim.est.least_squares();
        let zf0 = ls.z(s) * ls.f0();
        let mut eig = gpebo::estimation::JacobiEigen::new(3);
        eig.decompose_packed(ls.f_packed(s));
        let min_a = eig
            .eigenvalues()
            .iter()
            .map(|mu| 1.0 - zf0 * mu)
            .fold(f64::INFINITY, f64::min);
        if t > 0.0 {
            min_delta = min_delta.min(delta.abs());
        }
        for i in 0..3 {
            let lhs = delta * ETA3[i];
            let scale = ycal[i].abs().max(lhs.abs()).max(1e-300);
            let rel = (lhs - ycal[i]).abs() / scale;
            let bound = if min_a >= 1e-5 {
                worst = worst.max(rel);
                strict += 1;
                1e-8
            } else {
                1e3 * f64::EPSILON / min_a
            };
            assert!(
                rel <= bound || (lhs - ycal[i]).abs() < 1e-300,
                "t = {t}, i = {i}: Δη = {lhs:e}, 𝐘 = {:e}, rel {rel:e} > {bound:e}",
                ycal[i]
            );
        }
    });
    eprintln!("DREM identity: worst relative residual {worst:e}, min |Δ| (t > 0) = {min_delta:e}");
    // Nearly the whole run is checked at 1e-8, and Δ really is non-zero.
    assert!(strict >= 390 * 3, "{strict}");
    assert!(min_delta > 0.0);
}

#[test]
fn drem_converges() {
    let est = drem(None, vec![0.0; 3]);
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 30.0, 1.0, |_, _, _| {});
    let theta = sim.est.theta(&s).to_vec();
    for (th, eta) in theta.iter().zip(&ETA3) {
        assert!((th - eta).abs() < 1e-6, "{theta:?}");
    }
    assert!(sim.error(&s) < 1e-6);
}

#[test]
fn subset_overrides_only_chosen_entries() {
    let est = drem(Some(vec![2, 0]), vec![0.0; 3]);
    assert_eq!(est.indices(), &[2, 0]);
    assert_eq!(est.state_dim(), 10 + 2);
    let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
    let s = sim.run(1e-2, 2.0, 2.0, |_, _, _| {});
    let eta = sim.estimate(&s);
    let ls_part = sim.est.least_squares().eta_hat(&s).to_vec();
    let theta = sim.est.theta(&s).to_vec();
    assert_eq!(eta[1], ls_part[1]);
    assert_eq!(eta[2], theta[0]);
    assert_eq!(eta[0], theta[1]);
}

#[test]
fn warm_start_cuts_laguerre_steps() {
    let mut sweeps = [0.0; 2];
    for (k, warm) in [true, false].into_iter().enumerate() {
        let mut est = drem(None, vec![0.0; 3]);
        est.least_squares_mut()
            .tridiagonal_mut()
            .set_warm_start(warm);
        let mut sim = RegressionSim::new(est, &ETA3, 1, psi3);
        sim.run(1e-2, 5.0, 5.0, |_, _, _| {});
        let st = sim.est.least_squares().tridiagonal().stats();
        sweeps[k] = st.laguerre_steps as f64 / st.eigenvalue_calls as f64;
    }
    assert!(
        sweeps[0] < sweeps[1],
        "warm {} vs cold {}",
        sweeps[0],
        sweeps[1]
    );
}
