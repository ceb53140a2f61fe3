//! RK4: order of convergence, exact end times, failure reporting.

use super::problems::{BlowUp, Decay, Harmonic, NanAfterHalf, Power};
use gpebo::integrators::{IntegrationError, Integrator, OdeSystem, Rk4, StepStats};

fn solve<S: OdeSystem>(sys: &mut S, dt: f64, x0: &[f64], t_end: f64) -> Vec<f64> {
    let mut x = x0.to_vec();
    let mut stats = StepStats::default();
    Rk4::new(dt)
        .unwrap()
        .advance(sys, 0.0, &mut x, t_end, &mut stats)
        .unwrap();
    x
}

/// log2 of the error ratio when halving dt.
fn observed_order(err: impl Fn(f64) -> f64, dt: f64) -> f64 {
    (err(dt) / err(dt / 2.0)).log2()
}

#[test]
fn order_four_on_decay() {
    let err = |dt| (solve(&mut Decay, dt, &[1.0], 2.0)[0] - (-2.0f64).exp()).abs();
    for dt in [0.2, 0.1, 0.05] {
        let p = observed_order(err, dt);
        assert!((3.7..=4.3).contains(&p), "dt = {dt}: observed order {p}");
    }
}

#[test]
fn order_four_on_harmonic_oscillator() {
    let t_end = 10.0;
    let err = |dt| {
        let x = solve(&mut Harmonic, dt, &[1.0, 0.0], t_end);
        ((x[0] - t_end.cos()).powi(2) + (x[1] + t_end.sin()).powi(2)).sqrt()
    };
    for dt in [0.2, 0.1, 0.05] {
        let p = observed_order(err, dt);
        assert!((3.7..=4.3).contains(&p), "dt = {dt}: observed order {p}");
    }
}

#[test]
fn quadrature_exact_for_cubics_and_order_four_beyond() {
    // For x' = f(t), RK4 is Simpson's rule: exact up to degree 3.
    for k in 0..=3 {
        let mut sys = Power::new(k);
        let x = solve(&mut sys, 0.1, &[0.0], 1.7);
        assert!((x[0] - sys.exact(1.7)).abs() < 1e-13, "k = {k}");
    }
    let err = |dt| {
        let mut sys = Power::new(4);
        (solve(&mut sys, dt, &[0.0], 1.0)[0] - 0.2).abs()
    };
    let p = observed_order(err, 0.1);
    assert!((3.7..=4.3).contains(&p), "observed order {p}");
}

#[test]
fn hits_t_end_exactly_with_shortened_last_step() {
    let mut sys = Power::new(2);
    sys.record = true;
    let mut x = [0.0];
    let mut stats = StepStats::default();
    let mut rk = Rk4::new(0.3).unwrap();
    rk.advance(&mut sys, 0.0, &mut x, 1.0, &mut stats).unwrap();
    // steps at 0, 0.3, 0.6, 0.9 (last one 0.1 long), never beyond 1.0
    assert_eq!(stats.steps, 4);
    assert_eq!(stats.rhs_evals, 16);
    assert_eq!(sys.max_t, 1.0);
    assert!((x[0] - 1.0 / 3.0).abs() < 1e-14);
}

#[test]
fn step_times_do_not_drift() {
    // Step start times must be t0 + k*dt exactly, not a running sum.
    let mut sys = Power::new(0);
    sys.record = true;
    let mut x = [0.0];
    let mut stats = StepStats::default();
    let dt = 0.1;
    Rk4::new(dt)
        .unwrap()
        .advance(&mut sys, 0.0, &mut x, 100.0, &mut stats)
        .unwrap();
    assert_eq!(stats.steps, 1000);
    for (k, chunk) in sys.times.chunks(4).enumerate() {
        assert_eq!(chunk[0], k as f64 * dt, "step {k}");
    }
    // Repeated addition would have drifted by many ulps by now.
    let mut summed = 0.0;
    for _ in 0..999 {
        summed += dt;
    }
    assert_ne!(summed, 999.0 * dt);
    assert_eq!(x[0], 100.0);
}

#[test]
fn no_sliver_step_from_rounding() {
    // (1.0 - 0.0) / 0.1 rounds above 10; this must still be 10 steps.
    let mut x = [1.0];
    let mut stats = StepStats::default();
    Rk4::new(0.1)
        .unwrap()
        .advance(&mut Decay, 0.0, &mut x, 1.0, &mut stats)
        .unwrap();
    assert_eq!(stats.steps, 10);
}

#[test]
fn nan_reports_component_and_keeps_last_good_state() {
    let mut x = [1.0, 1.0, 1.0];
    let mut stats = StepStats::default();
    let err = Rk4::new(0.1)
        .unwrap()
        .advance(&mut NanAfterHalf { bad: 2 }, 0.0, &mut x, 2.0, &mut stats)
        .unwrap_err();
    match err {
        IntegrationError::NonFinite { index, t, value } => {
            assert_eq!(index, 2);
            assert!(value.is_nan());
            // The step starting at 0.5 evaluates rhs at 0.55 > 0.5: ends at 0.6.
            assert!((t - 0.6).abs() < 1e-12, "t = {t}");
        }
        e => panic!("unexpected {e:?}"),
    }
    // The last good state is the RK4 solution at t = 0.5: five steps of the decay's
    // amplification factor R(h) = 1 − h + h²/2 − h³/6 + h⁴/24, in every component (not only
    // finite: not the half-updated state of the failed step, not x(0)).
    let h: f64 = 0.1;
    let r = 1.0 - h + h * h / 2.0 - h.powi(3) / 6.0 + h.powi(4) / 24.0;
    let expected = r.powi(5);
    for v in x {
        assert!((v - expected).abs() < 1e-15, "{v} vs {expected}");
        assert!((v - (-0.5f64).exp()).abs() < 1e-6);
    }
}

#[test]
fn blow_up_errors_instead_of_hanging() {
    let mut x = [1.0];
    let mut stats = StepStats::default();
    let err = Rk4::new(0.01)
        .unwrap()
        .advance(&mut BlowUp, 0.0, &mut x, 2.0, &mut stats)
        .unwrap_err();
    assert!(
        matches!(err, IntegrationError::NonFinite { index: 0, .. }),
        "{err:?}"
    );
}

#[test]
fn invalid_interval_and_config() {
    let mut rk = Rk4::new(0.1).unwrap();
    let mut x = [1.0];
    let mut stats = StepStats::default();
    assert!(matches!(
        rk.advance(&mut Decay, 1.0, &mut x, 0.5, &mut stats),
        Err(IntegrationError::InvalidInterval { .. })
    ));
    assert!(matches!(
        rk.advance(&mut Decay, 0.0, &mut x, f64::NAN, &mut stats),
        Err(IntegrationError::InvalidInterval { .. })
    ));
    // t_end == t is a no-op.
    rk.advance(&mut Decay, 1.0, &mut x, 1.0, &mut stats)
        .unwrap();
    assert_eq!(x[0], 1.0);
    assert_eq!(stats, StepStats::default());
    assert!(Rk4::new(0.0).is_err());
    assert!(Rk4::new(-1.0).is_err());
    assert!(Rk4::new(f64::NAN).is_err());
}

#[test]
fn works_through_dyn_system() {
    let mut sys: Box<dyn OdeSystem> = Box::new(Decay);
    let mut x = [1.0];
    let mut stats = StepStats::default();
    Rk4::new(0.01)
        .unwrap()
        .advance(sys.as_mut(), 0.0, &mut x, 1.0, &mut stats)
        .unwrap();
    assert!((x[0] - (-1.0f64).exp()).abs() < 1e-10);
}
