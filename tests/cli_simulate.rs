//! `gpebo simulate` and `gpebo excitation` as a user runs them.

use assert_cmd::Command;
use predicates::prelude::*;

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

#[test]
fn simulate_writes_csv_plots_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("robot");
    let o = gpebo()
        .args([
            "simulate",
            "scenarios/prismatic_robot.toml",
            "--out",
            out.to_str().unwrap(),
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["success"], true);
    assert!(
        v["theta_error"]["t_01pct"].as_f64().unwrap() > 10.0,
        "the robot is slow to converge (NOTES)"
    );
    for f in [
        "simulation.csv",
        "summary.json",
        "states.png",
        "states.svg",
        "theta_error.png",
        "theta_error.svg",
        "state_error.png",
        "state_error.svg",
    ] {
        assert!(out.join(f).metadata().unwrap().len() > 0, "{f}");
    }
    let csv = std::fs::read_to_string(out.join("simulation.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("t,x1,x2,x3,x4,x1_hat,"), "{header}");
    assert!(header.ends_with(",y1,y2,u1,u2,phi1_hat"), "{header}");
    assert_eq!(csv.lines().count(), 1 + 4001);
    // A second run into the same directory needs --force.
    gpebo()
        .args([
            "simulate",
            "scenarios/prismatic_robot.toml",
            "--out",
            out.to_str().unwrap(),
        ])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--force"));
}

#[test]
fn a_diverging_run_fails_and_writes_no_good_result() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("maglev");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("simulation.csv"), "stale").unwrap();
    gpebo()
        .args([
            "simulate",
            "scenarios/maglev_paper.toml",
            "--out",
            out.to_str().unwrap(),
            "--force",
        ])
        .assert()
        .code(1)
        .stdout(predicate::str::contains("FAILED"))
        .stderr(predicate::str::contains(" at t = "));
    assert!(
        !out.join("simulation.csv").exists(),
        "a stale good-run file is removed"
    );
    assert!(!out.join("summary.json").exists());
    let failure: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failure.json")).unwrap()).unwrap();
    assert_eq!(failure["success"], false);
    assert!(failure["failure_signal"].is_string());
}

#[test]
fn bad_scenarios_are_located() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string("scenarios/prismatic_robot.toml")
        .unwrap()
        .replace(
            "../models/",
            &format!("{}/models/", env!("CARGO_MANIFEST_DIR")),
        );
    let cases = [
        (
            "xi0 = [1.0, 2.0, 3.0, 4.0, 5.0]",
            "xi0 = [1.0, 2.0]",
            "xi0 has 2 entries, expected 5",
        ),
        (
            "kind = \"ls+drem\"",
            "kind = \"lsq\"",
            "unknown estimator `lsq`",
        ),
        (
            "u1 = '-Kp1*(y1 - q1s) - Kd*x3_hat'",
            "u1 = '-Kp1*(y1 - q1s) - Kd*x3_hatt'",
            "unknown identifier `x3_hatt`",
        ),
        ("dt = 1e-3", "dt = -1e-3", "dt must be a positive number"),
        ("f0 = 20.0", "f0 = 20.0\nk = 0.01", "estimator"),
    ];
    for (from, to, msg) in cases {
        let p = dir.path().join("s.toml");
        std::fs::write(&p, base.replace(from, to)).unwrap();
        gpebo()
            .args([
                "simulate",
                p.to_str().unwrap(),
                "--out",
                dir.path().join("o").to_str().unwrap(),
            ])
            .assert()
            .code(2)
            .stderr(predicate::str::contains(msg).and(predicate::str::contains("s.toml:")));
    }
}

#[test]
fn excitation_reports_ie_and_rank() {
    let dir = tempfile::tempdir().unwrap();
    let o = gpebo()
        .args([
            "excitation",
            "scenarios/maglev_paper.toml",
            "--out",
            dir.path().to_str().unwrap(),
            "--window",
            "0.1",
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    // The printed maglev scenario diverges: the analysis of the part that ran is written, and
    // the command fails.
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("the simulation inside the excitation analysis failed"));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["simulation_failure"].is_string());
    // The paper's 14-entry regressor can never be interval exciting (NOTES erratum 8).
    assert!(v["rank"].as_u64().unwrap() < 14);
    assert!(v["ie_time"].is_null());
    assert!(dir.path().join("excitation.png").exists());
}
