//! Dormand–Prince 5(4): tolerance proportionality, exact end times, carried
//! step size, failure reporting.

use super::problems::{BlowUp, Decay, Harmonic, NanAfterHalf, Power};
use gpebo::integrators::{
    DormandPrince54, DormandPrince54Config, IntegrationError, Integrator, OdeSystem, StepStats,
};

fn dp(dim: usize, rtol: f64) -> DormandPrince54 {
    DormandPrince54::with_tolerances(dim, rtol, rtol * 1e-3).unwrap()
}

fn solve<S: OdeSystem>(sys: &mut S, rtol: f64, x0: &[f64], t_end: f64) -> (Vec<f64>, StepStats) {
    let mut x = x0.to_vec();
    let mut stats = StepStats::default();
    dp(x0.len(), rtol)
        .advance(sys, 0.0, &mut x, t_end, &mut stats)
        .unwrap();
    (x, stats)
}

#[test]
fn error_tracks_tolerance_on_decay() {
    let exact = (-5.0f64).exp();
    let mut prev = f64::INFINITY;
    for rtol in [1e-3, 1e-5, 1e-7, 1e-9, 1e-11] {
        let (x, _) = solve(&mut Decay, rtol, &[1.0], 5.0);
        let err = (x[0] - exact).abs();
        assert!(
            err < prev,
            "rtol {rtol}: error {err} did not decrease from {prev}"
        );
        assert!(err <= 100.0 * rtol * exact, "rtol {rtol}: error {err}");
        prev = err;
    }
}

#[test]
fn error_tracks_tolerance_on_harmonic_oscillator() {
    let t_end = 20.0f64;
    let mut errs = Vec::new();
    for rtol in [1e-4, 1e-6, 1e-8, 1e-10] {
        let (x, stats) = solve(&mut Harmonic, rtol, &[1.0, 0.0], t_end);
        let err = ((x[0] - t_end.cos()).powi(2) + (x[1] + t_end.sin()).powi(2)).sqrt();
        assert!(err <= 100.0 * rtol, "rtol {rtol}: error {err}");
        assert_eq!(stats.rhs_evals, 6 * (stats.steps + stats.rejected) + 2);
        errs.push(err);
    }
    for w in errs.windows(2) {
        assert!(w[1] < w[0], "{errs:?}");
    }
    // Tolerance proportionality: 100x tighter tolerance, roughly 100x smaller error.
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (10.0..=1000.0).contains(&ratio),
            "ratio {ratio} in {errs:?}"
        );
    }
}

#[test]
fn exact_for_quartic_quadrature_and_never_steps_past_t_end() {
    // DP5 integrates polynomials in t up to degree 4 exactly.
    let mut sys = Power::new(4);
    let (x, _) = solve(&mut sys, 1e-6, &[0.0], 1.3);
    assert!((x[0] - sys.exact(1.3)).abs() < 1e-13);
    assert!(sys.max_t <= 1.3);
}

#[test]
fn output_sampling_hits_grid_exactly_and_keeps_step_size() {
    let rtol = 1e-8;
    // One long advance.
    let (_, single) = solve(&mut Harmonic, rtol, &[1.0, 0.0], 10.0);
    // 1000 output times, each advance starting exactly where the last ended.
    let mut dp = dp(2, rtol);
    let mut x = [1.0, 0.0];
    let mut stats = StepStats::default();
    let mut sys = Harmonic;
    let mut t = 0.0;
    for k in 1..=1000 {
        let t_next = k as f64 * 0.01;
        dp.advance(&mut sys, t, &mut x, t_next, &mut stats).unwrap();
        t = t_next;
        let err = ((x[0] - t.cos()).powi(2) + (x[1] + t.sin()).powi(2)).sqrt();
        assert!(err < 100.0 * rtol, "t = {t}: {err}");
    }
    // Outputs every 0.01 are finer than the natural step, so about one step
    // per output and almost no rejections: the step size is not restarted.
    assert!(
        stats.steps <= 1000 + single.steps,
        "{stats:?} vs {single:?}"
    );
    assert!(stats.rejected <= 5, "{stats:?}");

    // Coarse outputs: the carried step must make the work comparable to a
    // single advance (a restart from a tiny step would add many steps).
    let mut dp2 = self::dp(2, rtol);
    let mut x = [1.0, 0.0];
    let mut coarse = StepStats::default();
    for k in 0..10 {
        dp2.advance(&mut sys, k as f64, &mut x, (k + 1) as f64, &mut coarse)
            .unwrap();
    }
    assert!(
        coarse.steps <= single.steps + 15,
        "{coarse:?} vs {single:?}"
    );
    let err = ((x[0] - 10f64.cos()).powi(2) + (x[1] + 10f64.sin()).powi(2)).sqrt();
    assert!(err < 100.0 * rtol);
}

#[test]
fn nan_reports_component() {
    let mut x = [1.0, 1.0, 1.0];
    let mut stats = StepStats::default();
    let err = dp(3, 1e-6)
        .advance(&mut NanAfterHalf { bad: 1 }, 0.0, &mut x, 2.0, &mut stats)
        .unwrap_err();
    match err {
        IntegrationError::NonFinite { index, value, t } => {
            assert_eq!(index, 1);
            assert!(value.is_nan());
            assert!(t > 0.5 && t < 2.0, "t = {t}");
        }
        e => panic!("unexpected {e:?}"),
    }
    // The state is the last accepted one (before the NaN region).
    assert!(x.iter().all(|v| v.is_finite() && *v > 0.5));
}

#[test]
fn blow_up_errors_instead_of_hanging() {
    let mut x = [1.0];
    let mut stats = StepStats::default();
    let err = dp(1, 1e-6)
        .advance(&mut BlowUp, 0.0, &mut x, 2.0, &mut stats)
        .unwrap_err();
    match err {
        IntegrationError::StepSizeCollapse { t, .. } | IntegrationError::NonFinite { t, .. } => {
            assert!((t - 1.0).abs() < 1e-3, "t = {t}");
        }
        e => panic!("unexpected {e:?}"),
    }
    assert!(stats.steps + stats.rejected < 100_000);
}

#[test]
fn too_many_steps() {
    let mut dp = DormandPrince54::new(
        2,
        DormandPrince54Config {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 20,
            ..Default::default()
        },
    )
    .unwrap();
    let mut x = [1.0, 0.0];
    let mut stats = StepStats::default();
    let err = dp
        .advance(&mut Harmonic, 0.0, &mut x, 100.0, &mut stats)
        .unwrap_err();
    assert!(
        matches!(err, IntegrationError::TooManySteps { limit: 20, .. }),
        "{err:?}"
    );
}

#[test]
fn user_floor_and_bad_config() {
    let mut dp = DormandPrince54::new(
        1,
        DormandPrince54Config {
            h_min: Some(1e-3),
            // The tolerances under which the blow-up first needs a step below the floor.
            rtol: 1e-6,
            atol: 1e-9,
            ..Default::default()
        },
    )
    .unwrap();
    let mut x = [1.0];
    let mut stats = StepStats::default();
    let err = dp
        .advance(&mut BlowUp, 0.0, &mut x, 2.0, &mut stats)
        .unwrap_err();
    assert!(
        matches!(err, IntegrationError::StepSizeCollapse { h, .. } if h < 1e-3),
        "{err:?}"
    );

    for cfg in [
        DormandPrince54Config {
            rtol: 0.0,
            ..Default::default()
        },
        DormandPrince54Config {
            atol: f64::NAN,
            ..Default::default()
        },
        DormandPrince54Config {
            h_init: Some(-1.0),
            ..Default::default()
        },
        DormandPrince54Config {
            h_max: f64::NAN,
            ..Default::default()
        },
        DormandPrince54Config {
            max_steps: 0,
            ..Default::default()
        },
    ] {
        assert!(DormandPrince54::new(1, cfg).is_err(), "{cfg:?}");
    }
}

#[test]
fn h_max_is_respected() {
    let mut dp = DormandPrince54::new(
        1,
        DormandPrince54Config {
            h_max: 0.01,
            ..Default::default()
        },
    )
    .unwrap();
    let mut x = [1.0];
    let mut stats = StepStats::default();
    dp.advance(&mut Decay, 0.0, &mut x, 1.0, &mut stats)
        .unwrap();
    assert!(stats.steps >= 99, "{stats:?}");
}
