//! Proves that estimator derivatives and integrator steps do not allocate,
//! with a counting global allocator. Counting is per thread, so the test
//! harness's own threads cannot disturb the result.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use gpebo::estimation::{
    Drem, DremConfig, Estimator, FiniteTime, FiniteTimeConfig, Gradient, KreisselmeierDrem,
    KreisselmeierDremConfig, LeastSquares, LeastSquaresConfig, MatrixNorm, Weighting,
};
use gpebo::integrators::{DormandPrince54, Integrator, OdeSystem, Rk4, StepStats};

struct Counting;

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn bump() {
    let _ = ENABLED.try_with(|e| {
        if e.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        System.alloc(layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        System.realloc(ptr, layout, new_size)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Number of allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    ENABLED.with(|e| e.set(true));
    f();
    ENABLED.with(|e| e.set(false));
    COUNT.with(|c| c.get())
}

/// Regression m = 5, p = 2, with preallocated buffers.
struct Sim<E> {
    est: E,
    y: [f64; 2],
    psi: [f64; 10],
}

impl<E: Estimator> OdeSystem for Sim<E> {
    fn dim(&self) -> usize {
        self.est.state_dim()
    }
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        for (k, p) in self.psi.iter_mut().enumerate() {
            *p = ((k + 1) as f64 * 0.3 * t).sin() + 0.1 * k as f64;
        }
        for r in 0..2 {
            self.y[r] = (0..5).map(|j| self.psi[r * 5 + j] * (j as f64 - 2.0)).sum();
        }
        self.est.derivative(x, &self.y, &self.psi, dx);
    }
}

fn exercise<E: Estimator>(est: E) {
    let name = est.name();
    let mut sim = Sim {
        est,
        y: [0.0; 2],
        psi: [0.0; 10],
    };
    let n = sim.dim();
    let mut s = vec![0.0; n];
    sim.est.init(&mut s);
    let mut ds = vec![0.0; n];
    let mut eta = vec![0.0; 5];
    let mut rk = Rk4::with_dim(1e-2, n).unwrap();
    let mut dp = DormandPrince54::with_tolerances(n, 1e-8, 1e-10).unwrap();
    let mut stats = StepStats::default();
    let mut s2 = s.clone();

    let count = allocations(|| {
        for k in 0..50 {
            sim.rhs(k as f64 * 0.1, &s, &mut ds);
        }
        rk.advance(&mut sim, 0.0, &mut s, 1.0, &mut stats).unwrap();
        for k in 0..5 {
            dp.advance(
                &mut sim,
                k as f64 * 0.2,
                &mut s2,
                (k + 1) as f64 * 0.2,
                &mut stats,
            )
            .unwrap();
        }
        sim.est.estimate(&s, &mut eta);
    });
    assert_eq!(count, 0, "{name}: {count} allocations");
    assert!(stats.steps >= 100);
    // The counter does see allocations (the test would be vacuous otherwise).
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))), 1);
}

#[test]
fn derivatives_and_steps_do_not_allocate() {
    let eta0 = vec![0.0; 5];
    exercise(Gradient::try_new(2, 1.0, eta0.clone()).unwrap());
    for norm in [MatrixNorm::Spectral, MatrixNorm::Frobenius] {
        let cfg = LeastSquaresConfig {
            norm,
            ..LeastSquaresConfig::new(1.0, 0.5, 1.0, eta0.clone())
        };
        exercise(LeastSquares::try_new(2, cfg.clone()).unwrap());
        exercise(
            Drem::try_new(
                2,
                cfg,
                DremConfig {
                    gamma: 1.0.into(),
                    indices: Some(vec![0, 3]),
                },
            )
            .unwrap(),
        );
    }
    // The finite-time estimator with either weighting (its solve is the batch fit's).
    for weighting in Weighting::ALL {
        exercise(
            FiniteTime::try_new(
                2,
                FiniteTimeConfig {
                    delta: 1e-10,
                    eta0: eta0.clone(),
                    weighting,
                },
            )
            .unwrap(),
        );
    }
    exercise(
        KreisselmeierDrem::try_new(
            2,
            KreisselmeierDremConfig {
                a: 1.0,
                gamma: 1.0.into(),
                indices: None,
                eta0,
            },
        )
        .unwrap(),
    );
}

/// An observer that counts the allocations made between its first and its last sample:
/// everything the runner does per step and per sample (integrator, closed-loop right-hand
/// side with tapes, estimator, Jacobi, output row), with this observer doing nothing.
struct CountBetweenSamples {
    samples: usize,
    count_at_last: u64,
}

impl gpebo::simulation::Monitor for CountBetweenSamples {
    fn sample(&mut self, _t: f64, _row: &[f64]) {
        self.samples += 1;
        if self.samples == 2 {
            // From here on: counting (the first sample may size buffers).
            COUNT.with(|c| c.set(0));
            ENABLED.with(|e| e.set(true));
        }
    }
    fn finish(&mut self) {
        ENABLED.with(|e| e.set(false));
        self.count_at_last = COUNT.with(|c| c.get());
    }
}

/// "The step loop allocates nothing": a whole closed-loop run with the runner, for every
/// bundled scenario (its first 0.05 s) and both integrators, allocates nothing after the
/// first sample (a run that fails is left out: its error message is built then).
#[test]
fn closed_loop_runs_do_not_allocate() {
    use gpebo::simulation::setup::Method;
    use gpebo::simulation::{run, ObserverKind, Scenario, ScenarioFile};
    let mut paths: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    let mut checked = 0;
    let mut kalman_checked = 0;
    for p in paths {
        let base = Scenario::resolve(ScenarioFile::read(&p).unwrap()).unwrap();
        // The scenario's own observer, and the Kalman filters where it has their settings.
        let mut kinds = vec![base.observer];
        if base.kalman.is_some() {
            kinds.extend([ObserverKind::Ekf, ObserverKind::Ukf]);
        }
        for (kind, dopri) in kinds.into_iter().flat_map(|k| [(k, false), (k, true)]) {
            let mut sc = base.with_observer(kind).unwrap();
            sc.t_end = sc.t_end.min(0.05).min(20.0 * sc.sample);
            if dopri {
                sc.method = Method::DormandPrince {
                    rtol: 1e-8,
                    atol: 1e-10,
                };
            }
            let mut obs = CountBetweenSamples {
                samples: 0,
                count_at_last: 0,
            };
            let (stats, result) = run(&sc, &mut [&mut obs]);
            if result.is_err() {
                // maglev_paper fails at 0.28 ms; building the error message allocates.
                continue;
            }
            checked += 1;
            kalman_checked += usize::from(kind != ObserverKind::Gpebo);
            assert!(obs.samples >= 3, "{}: {} samples", p.display(), obs.samples);
            assert!(stats.steps > 0);
            assert_eq!(
                obs.count_at_last,
                0,
                "{} ({}, {}): allocations during the run",
                p.display(),
                kind.name(),
                if dopri { "dopri5" } else { "rk4" }
            );
        }
    }
    assert!(checked >= 18, "{checked}");
    assert!(kalman_checked >= 8, "{kalman_checked}");
}

/// The observer fed sample by sample (`Observer::update`) allocates nothing, for every
/// bundled scenario's design and estimator, with RK4 and Euler, both holds, and sub-steps.
#[test]
fn observer_updates_do_not_allocate() {
    use gpebo::observer::{Hold, Observer, OnlineConfig, StepMethod};
    use gpebo::simulation::{Scenario, ScenarioFile};
    let mut paths: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    for p in paths {
        let sc = Scenario::resolve(ScenarioFile::read(&p).unwrap()).unwrap();
        let (nu, ny) = (sc.model().inputs.len(), sc.model().outputs.len());
        for cfg in [
            OnlineConfig::default(),
            OnlineConfig::default()
                .method(StepMethod::Euler)
                .hold(Hold::Linear)
                .max_step(Some(2.5e-4)),
        ] {
            let mut obs = Observer::from_observer(sc.build_observer(), nu, ny, cfg);
            let u = vec![0.1; nu];
            let mut y = vec![0.2; ny];
            obs.update(0.0, &u, &y).unwrap();
            let n = allocations(|| {
                for k in 1..200 {
                    y[0] = 0.2 + 0.01 * (k as f64 * 0.1).sin();
                    let _ = obs.update(k as f64 * 1e-3, &u, &y);
                    std::hint::black_box(obs.x_hat());
                }
            });
            assert_eq!(
                n,
                0,
                "{}: Observer::update allocated {n} times",
                p.display()
            );
        }
    }
}

/// The Kalman filters fed sample by sample allocate nothing (the EKF's Jacobians and update,
/// the UKF's sigma points and factorisations are in preallocated scratch).
#[test]
fn kalman_updates_do_not_allocate() {
    use gpebo::observer::{
        Ekf, KalmanConfig, Observer, OnlineConfig, SigmaPoints, StateObserver, Ukf,
    };
    let model = gpebo::model::resolve("pendulum_velocity").unwrap();
    let n = model.n();
    let v = model.parameter_values();
    let cfg = KalmanConfig::new(vec![0.1; n], vec![1.0; n], vec![0.01; n], vec![0.1]);
    let filters: [Box<dyn StateObserver>; 2] = [
        Box::new(Ekf::new(&model, &v, cfg.clone()).unwrap()),
        Box::new(Ukf::new(&model, &v, cfg, SigmaPoints::default()).unwrap()),
    ];
    for filter in filters {
        let name = filter.name();
        let mut obs = Observer::from_observer(filter, 1, 1, OnlineConfig::default());
        obs.update(0.0, &[0.0], &[0.0]).unwrap();
        let count = allocations(|| {
            for k in 1..200 {
                let t = k as f64 * 1e-3;
                let _ = obs.update(t, &[t.sin()], &[t.cos()]);
                std::hint::black_box(obs.x_hat());
            }
        });
        assert_eq!(count, 0, "the {name} allocated {count} times");
    }
}
