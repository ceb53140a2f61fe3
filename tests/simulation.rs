//! Section 5 reproduced: the bundled scenarios run as a user runs them.

use gpebo::simulation::{run, Recorder, Scenario, ScenarioFile, Summary};
use std::path::Path;

fn simulate(path: &str) -> (Summary, Recorder) {
    let sc = Scenario::resolve(ScenarioFile::read(Path::new(path)).unwrap())
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut rec = Recorder::default();
    let (stats, result) = run(&sc, &mut [&mut rec]);
    (Summary::new(&sc, &rec, stats, &result), rec)
}

fn max_abs(rec: &Recorder, cols: std::ops::Range<usize>) -> f64 {
    rec.data
        .chunks(rec.width)
        .flat_map(|r| r[cols.clone()].iter().map(|v| v.abs()))
        .fold(0.0, f64::max)
}

/// Sec. 5.2 with every number of the paper: θ̃ → 0 and x̃ → 0, with x, u and x̂ bounded.
#[test]
fn prismatic_robot_converges() {
    let (s, rec) = simulate("scenarios/prismatic_robot.toml");
    assert!(s.success, "{:?}", s.failure);
    assert!(
        s.theta_error.as_ref().unwrap().last < 1e-6 * s.theta_error.as_ref().unwrap().initial,
        "{:?}",
        s.theta_error
    );
    assert!(
        s.state_error.last < 1e-6 * s.state_error.initial,
        "{:?}",
        s.state_error
    );
    assert!(s.theta_error.as_ref().unwrap().t_01pct.is_some());
    // x, x̂ (columns 1..9) and u (the last two) stay bounded.
    assert!(max_abs(&rec, 1..9) < 200.0);
    assert!(max_abs(&rec, rec.width - 2..rec.width) < 1e3);
}

/// Sec. 5.1 exactly as printed diverges, and gpebo says which signal and when.
#[test]
fn maglev_as_printed_diverges_and_says_so() {
    let (s, _) = simulate("scenarios/maglev_paper.toml");
    assert!(!s.success);
    assert!(s.failure_signal.is_some(), "{:?}", s.failure);
    assert!(s.failure_time.unwrap() < 0.01, "{:?}", s.failure);
}

/// The documented variant converges in closed loop.
#[test]
fn maglev_corrected_converges() {
    let (s, _) = simulate("scenarios/maglev.toml");
    assert!(s.success, "{:?}", s.failure);
    assert!(
        s.theta_error.as_ref().unwrap().last < 1e-6 * s.theta_error.as_ref().unwrap().initial,
        "{:?}",
        s.theta_error
    );
    assert!(
        s.state_error.t_01pct.is_some_and(|t| t < 1.5),
        "{:?}",
        s.state_error
    );
}

/// Every bundled scenario runs (the paper-exact maglev is the one that must fail), and those
/// that converge say so.
#[test]
fn every_bundled_scenario_runs() {
    for entry in std::fs::read_dir("scenarios").unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let (s, _) = simulate(path.to_str().unwrap());
        if name == "maglev_paper" {
            assert!(!s.success);
            continue;
        }
        if name == "maglev_compare" {
            // The comparison where the GPEBO loses (docs/comparison.md): it reaches the end
            // with x̃ at 5 % of its initial value and θ̂ not converged within 2 s.
            assert!(s.success, "{name}: {:?}", s.failure);
            assert!(s.state_error.last < 0.1 * s.state_error.initial);
            continue;
        }
        assert!(s.success, "{name}: {:?}", s.failure);
        assert!(
            s.theta_error.as_ref().unwrap().last < 1e-3 * s.theta_error.as_ref().unwrap().initial,
            "{name}: {:?}",
            s.theta_error
        );
    }
}

/// Only the rows of Φ that x̂ or the regression need are integrated: here φ = x3² feeds no
/// state (its row of W is only its own 2φ), so Φ's row 4 is never part of the state.
#[test]
fn unneeded_rows_of_phi_are_not_integrated() {
    use gpebo::integrators::OdeSystem;
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("m.toml"),
        "name='m'\nstates=['x1','x2','x3']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='-x1'\nx3='-x3'\n[output]\ny='x1'\n[proposed]\nphi=['x3^2']\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("s.toml"),
        "model='m.toml'\n[plant]\nx0=[1.0,0.0,0.5]\n[observer]\nxi0=[0.0,0.0,0.0,0.0]\n[estimator]\nkind='ls'\ngamma=10.0\nchi0=1.0\nf0=1.0\nk=10.0\n[simulation]\nt_end=1.0\ndt=1e-3\nsample=1e-2\n",
    )
    .unwrap();
    let sc = Scenario::resolve(ScenarioFile::read(&dir.path().join("s.toml")).unwrap()).unwrap();
    let sys = gpebo::simulation::system::ClosedLoop::new(&sc);
    let names: Vec<String> = (0..sys.dim()).map(|k| sys.state_name(&sc, k)).collect();
    assert!(names.iter().any(|n| n.starts_with("Phi1_")), "{names:?}");
    assert!(!names.iter().any(|n| n.starts_with("Phi4_")), "{names:?}");
    let mut rec = Recorder::default();
    let (_, r) = run(&sc, &mut [&mut rec]);
    assert!(r.is_ok(), "{r:?}");
}
