//! Closed-loop simulation speed: one RK4 step of the robot (LS+DREM, spectral norm) and of
//! the maglev loop, and whole horizons with Dormand–Prince at rtol 1e-8, atol 1e-10.
//!
//! Run: `cargo bench --bench simulation`.

use criterion::{criterion_group, criterion_main, Criterion};
use gpebo::integrators::{Integrator, Rk4, StepStats};
use gpebo::simulation::setup::Method;
use gpebo::simulation::system::ClosedLoop;
use gpebo::simulation::{run, Scenario, ScenarioFile};
use std::path::Path;

fn scenario(path: &str) -> Scenario {
    Scenario::resolve(ScenarioFile::read(Path::new(path)).unwrap()).unwrap()
}

fn rk4_steps(c: &mut Criterion) {
    for (name, path, dt) in [
        ("robot", "scenarios/prismatic_robot.toml", 1e-3),
        ("maglev", "scenarios/maglev.toml", 1e-5),
    ] {
        let sc = scenario(path);
        let mut sys = ClosedLoop::new(&sc);
        let s0 = sys.initial_state(&sc);
        let mut rk = Rk4::with_dim(dt, s0.len()).unwrap();
        // Start from a state along the trajectory (after 1000 steps), then time 100-step blocks.
        let mut s = s0.clone();
        let mut stats = StepStats::default();
        rk.advance(&mut sys, 0.0, &mut s, 1000.0 * dt, &mut stats)
            .unwrap();
        let start = s.clone();
        eprintln!(
            "{name}: {} tape instructions per right-hand side, state dimension {}",
            sys.tape_ops(),
            s.len()
        );
        c.bench_function(&format!("rk4_100_steps/{name}"), |b| {
            b.iter(|| {
                s.copy_from_slice(&start);
                rk.advance(&mut sys, 1000.0 * dt, &mut s, 1100.0 * dt, &mut stats)
                    .unwrap();
            })
        });
    }
}

fn dopri_horizons(c: &mut Criterion) {
    let mut g = c.benchmark_group("dopri5_horizon");
    g.sample_size(10);
    for (name, path, t_end) in [
        ("robot_10s", "scenarios/prismatic_robot.toml", 10.0),
        ("maglev_1s", "scenarios/maglev.toml", 1.0),
    ] {
        let mut sc = scenario(path);
        sc.method = Method::DormandPrince {
            rtol: 1e-8,
            atol: 1e-10,
        };
        sc.t_end = t_end;
        // Outputs every 10 ms (every output time is hit exactly, so a finer sample
        // grid forces at least one step per sample).
        sc.sample = 1e-2;
        let (stats, r) = run(&sc, &mut []);
        r.unwrap();
        eprintln!(
            "{name}: {} steps, {} rejected, {} rhs evaluations",
            stats.steps, stats.rejected, stats.rhs_evals
        );
        g.bench_function(name, |b| b.iter(|| run(&sc, &mut []).1.unwrap()));
    }
    g.finish();
}

criterion_group!(benches, rk4_steps, dopri_horizons);
criterion_main!(benches);
