//! `gpebo simulate` and `gpebo excitation` as a user runs them.

mod common;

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
        // A key the kind does not read is named, all of them at once, at the first one
        // (line 18, column 9: the value of `gamma`), never silently ignored.
        (
            "kind = \"ls+drem\"",
            "kind = \"finite-time\"",
            "`gamma`, `chi0`, `f0`, `gamma_i` are not used by estimator `finite-time`",
        ),
        (
            "kind = \"ls+drem\"",
            "kind = \"finite-time\"",
            "s.toml:18:9",
        ),
        (
            "gamma_i = 1100.0",
            "gamma_i = 1100.0\nweighting = \"none\"",
            "`weighting` is not used by estimator `ls+drem`",
        ),
        (
            "kind = \"ls+drem\"",
            "kind = \"ls\"",
            "`gamma_i` is not used by estimator `ls`",
        ),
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

/// The same Duffing oscillator with its measured state's linear term left in `L` (the
/// output injection of `--measured-in-l` / `[design] measured_in_l = true`): `design` says so
/// in its warning, the injected design has `W = [[0, 1], [0, −δ]]` and `L₂ = u − α y − β y³`,
/// verified by both checks, and the 40 s loop that fails with the paper's form at 19.5 s
/// reaches its end with `x̂` converged.
#[test]
fn an_output_injection_keeps_the_duffing_oscillators_phi_bounded() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    let model = dir.path().join("duffing.toml");
    let o = gpebo()
        .args(["design", model.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(
        text.contains("an output injection: `--measured-in-l`")
            && text.contains("W's largest real part is 0.0000, so Phi does not grow exponentially"),
        "{text}"
    );
    let o = gpebo()
        .args(["design", model.to_str().unwrap(), "--format", "json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rate = v["gpebo"]["constant_w_rate"].as_f64().unwrap();
    assert!((rate - 0.861_187_420_807_834).abs() < 1e-12, "{rate}");
    let injected = v["gpebo"]["rate_with_measured_in_l"].as_f64().unwrap();
    assert!(injected.abs() < 1e-12, "{injected}");
    let o = gpebo()
        .args([
            "design",
            model.to_str().unwrap(),
            "--measured-in-l",
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = v.to_string();
    assert!(text.contains("u - alpha*y - beta*y^3"), "{text}");
    // Injected, W's rate is that of [[0, 1], [0, −δ]], and no other design is suggested.
    assert!(v["gpebo"]["constant_w_rate"].as_f64().unwrap().abs() < 1e-12);
    assert!(
        v["gpebo"]["rate_with_measured_in_l"].is_null(),
        "{}",
        v["gpebo"]
    );
    let o = gpebo()
        .args(["design", model.to_str().unwrap(), "--measured-in-l"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("[ 0  -delta ]"), "{text}");
    assert!(!text.contains("warning: W is constant"), "{text}");
    assert_eq!(
        text.matches("verified independently: yes").count(),
        2,
        "{text}"
    );
    let sc = dir.path().join("s.toml");
    std::fs::write(
        &sc,
        "model = \"duffing.toml\"\n[design]\nmeasured_in_l = true\n[plant]\nx0 = [1.0, 0.0]\n\
         [observer]\nxi0 = [0.0, 0.0]\n[estimator]\nkind = \"ls\"\ngamma = 10.0\nchi0 = 1.0\n\
         f0 = 1.0\nk = 10.0\neta0 = 0.0\n[controller]\nu = '0.3*cos(1.2*t)'\n\
         [simulation]\nt_end = 40.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n",
    )
    .unwrap();
    let run = |file: &std::path::Path, out: &str| {
        let o = gpebo()
            .args(["simulate", file.to_str().unwrap(), "--no-plots", "--out"])
            .arg(dir.path().join(out))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).to_string(),
        )
    };
    let (code, out) = run(&sc, "inj");
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("reached t = 40 s"), "{out}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("inj").join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["success"], true, "{summary}");
    let last = summary["state_error"]["last"].as_f64().unwrap();
    assert!(last < 1e-6, "{summary}");
    assert_eq!(summary["states"][1]["via"], "theta", "{summary}");
    // The paper's form of the same loop stops with Φ grown.
    let paper = dir.path().join("p.toml");
    std::fs::write(
        &paper,
        std::fs::read_to_string(&sc)
            .unwrap()
            .replace("measured_in_l = true", "measured_in_l = false"),
    )
    .unwrap();
    let (code, out) = run(&paper, "paper");
    assert_eq!(code, Some(1), "{out}");
}

/// A textbook model whose W is constant and unstable (the double-well Duffing oscillator,
/// W = [[0, 1], [1, -0.3]], eigenvalue (-0.3 + sqrt(4.09))/2 = 0.861): Φ = e^{Wt} grows, and
/// the run that fails says so, with the rate, whatever signal blew up last.
#[test]
fn a_failure_from_an_unstable_w_blames_the_growth_of_phi() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    let scenario = |t_end: f64| {
        format!(
            "model = \"duffing.toml\"\n[plant]\nx0 = [1.0, 0.0]\n[observer]\nx0_hat = [0.0, 0.0]\n\
             [estimator]\nkind = \"ls+drem\"\ngamma = 10.0\nchi0 = 1.0\nf0 = 1.0\nk = 10.0\n\
             eta0 = 0.0\ngamma_i = 100.0\n[controller]\nu = 'sin(t) + 0.5*sin(2.3*t)'\n\
             [simulation]\nt_end = {t_end}\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n"
        )
    };
    let run = |t_end: f64| {
        let p = dir.path().join("s.toml");
        std::fs::write(&p, scenario(t_end)).unwrap();
        let o = gpebo()
            .args(["simulate", p.to_str().unwrap(), "--no-plots", "--out"])
            .arg(dir.path().join(format!("o{t_end}")))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (code, err) = run(40.0);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("Φ had grown to max |Φ_ij| = "), "{err}");
    assert!(
        err.contains("not stable along this run (the paper's condition D5)"),
        "{err}"
    );
    let rate = common::growth_rate_in(&err);
    assert!((0.75..0.9).contains(&rate), "rate {rate}: {err}");
    let failure: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("o40").join("failure.json")).unwrap(),
    )
    .unwrap();
    let cause = failure["likely_cause"].as_str().unwrap_or_default();
    assert!(cause.starts_with("Φ had grown to max |Φ_ij|"), "{failure}");
    // A short run of the same loop succeeds, and a failure of a stable loop blames nothing
    // of the kind (the bundled maglev_paper diverges for another reason).
    let (code, err) = run(2.0);
    assert_eq!(code, Some(0), "{err}");
    let o = gpebo()
        .args([
            "simulate",
            "scenarios/maglev_paper.toml",
            "--no-plots",
            "--out",
        ])
        .arg(dir.path().join("mp"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("Φ had grown"), "{err}");
}
