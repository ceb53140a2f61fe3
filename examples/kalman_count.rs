//! The loop of `cargo bench --bench observers`' `predict_update/ekf|ukf`, without criterion,
//! for counting instructions: `N` samples of the EKF or the UKF of
//! `scenarios/prismatic_robot_compare.toml` (R = 1e-4, as in the bench) through
//! `Observer::update`. Instructions per sample are the difference of two runs over the
//! difference of their `N`:
//!
//! ```text
//! cargo build --release --example kalman_count
//! valgrind --tool=callgrind target/release/examples/kalman_count ekf 1000
//! valgrind --tool=callgrind target/release/examples/kalman_count ekf 3000
//! ```
use gpebo::observer::{Observer, OnlineConfig};
use gpebo::simulation::{ObserverKind, Scenario, ScenarioFile};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = match args.get(1).map(String::as_str) {
        Some("ekf") => ObserverKind::Ekf,
        Some("ukf") => ObserverKind::Ukf,
        _ => {
            eprintln!("usage: kalman_count ekf|ukf N");
            std::process::exit(2);
        }
    };
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let mut sc = Scenario::resolve(
        ScenarioFile::read(Path::new("scenarios/prismatic_robot_compare.toml")).unwrap(),
    )
    .unwrap();
    if let Some(k) = &mut sc.kalman {
        k.config.r = vec![1e-4; 2];
    }
    let mut obs =
        Observer::from_observer(sc.observer_of(kind).unwrap(), 2, 2, OnlineConfig::default());
    for k in 0..n {
        let t = k as f64 * 0.01;
        let u = [(0.7 * t).sin(), (0.3 * t).cos()];
        let y = [0.1 * (0.5 * t).sin(), 0.3 + 0.05 * (0.2 * t).cos()];
        obs.update(t, &u, &y).unwrap();
    }
    println!("{:?}", obs.x_hat());
}
