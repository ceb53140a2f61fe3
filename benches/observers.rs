//! The observers side by side on the prismatic robot (`scenarios/prismatic_robot_compare.toml`):
//! one RK4 step of the whole closed loop with the GPEBO, the EKF and the UKF in it; one
//! sample (predict over 10 ms as one RK4 step + update) of the EKF and the UKF alone through
//! `Observer::update`, the unit filterpy's `predict()` + `update()` is timed in; and the
//! throughput of a sweep on one and on two threads.
//!
//! Run: `cargo bench --bench observers`.

use criterion::{criterion_group, criterion_main, Criterion};
use gpebo::integrators::{Integrator, Rk4, StepStats};
use gpebo::observer::{Observer, OnlineConfig};
use gpebo::simulation::system::ClosedLoop;
use gpebo::simulation::{ObserverKind, Scenario, ScenarioFile};
use gpebo::sweep::{self, SweepConfig, Vary};
use std::path::Path;
use std::sync::Arc;

fn robot(t_end: &str) -> Scenario {
    let text = std::fs::read_to_string("scenarios/prismatic_robot_compare.toml")
        .unwrap()
        .replacen("t_end = 10.0", &format!("t_end = {t_end}"), 1);
    let file = ScenarioFile::parse(
        "prismatic_robot_compare.toml",
        Arc::new(text),
        Some(Path::new("scenarios")),
    )
    .unwrap();
    Scenario::resolve(file).unwrap()
}

fn closed_loop_steps(c: &mut Criterion) {
    let base = robot("10.0");
    for kind in ObserverKind::ALL {
        let sc = base.with_observer(kind).unwrap();
        let mut sys = ClosedLoop::new(&sc);
        let s0 = sys.initial_state(&sc);
        let dt = 1e-3;
        let mut rk = Rk4::with_dim(dt, s0.len()).unwrap();
        let mut s = s0.clone();
        let mut stats = StepStats::default();
        rk.advance(&mut sys, 0.0, &mut s, 1000.0 * dt, &mut stats)
            .unwrap();
        let start = s.clone();
        c.bench_function(&format!("closed_loop_rk4_100_steps/{}", kind.name()), |b| {
            b.iter(|| {
                s.copy_from_slice(&start);
                rk.advance(&mut sys, 1000.0 * dt, &mut s, 1100.0 * dt, &mut stats)
                    .unwrap();
            })
        });
    }
}

fn filter_samples(c: &mut Criterion) {
    // filterpy's script uses the same filters' settings: P0 = I, Q = diag(1e-8, 1e-8, 1e-6,
    // 1e-6)·dt (continuous intensity here), R = 1e-4 I (a larger R than the scenario's keeps
    // one RK4 step of 10 ms of the UKF's covariance flow positive definite on these
    // synthetic measurements).
    let mut sc = robot("10.0");
    if let Some(k) = &mut sc.kalman {
        k.config.r = vec![1e-4; 2];
    }
    for kind in [ObserverKind::Ekf, ObserverKind::Ukf] {
        let inner = sc.observer_of(kind).unwrap();
        let mut obs = Observer::from_observer(inner, 2, 2, OnlineConfig::default());
        let mut t = 0.0f64;
        c.bench_function(&format!("predict_update/{}", kind.name()), |b| {
            b.iter(|| {
                t += 0.01;
                let u = [(0.7 * t).sin(), (0.3 * t).cos()];
                let y = [0.1 * (0.5 * t).sin(), 0.3 + 0.05 * (0.2 * t).cos()];
                obs.update(t, &u, &y).unwrap();
            })
        });
    }
}

fn sweep_threads(c: &mut Criterion) {
    let sc = robot("1.0");
    let m = sc.model();
    let states: Vec<&str> = m.states.iter().map(|s| m.name_of(*s)).collect();
    let cfg = SweepConfig {
        vary: vec![Vary::parse("x0_hat=ball(1|10)", &states, &[]).unwrap()],
        ..SweepConfig::new(8)
    };
    let mut g = c.benchmark_group("sweep_8_runs_of_1s");
    g.sample_size(10);
    for threads in [1, 2] {
        g.bench_function(format!("threads_{threads}"), |b| {
            b.iter(|| sweep::sweep(&sc, &cfg, Some(threads), &|_| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, closed_loop_steps, filter_samples, sweep_threads);
criterion_main!(benches);
