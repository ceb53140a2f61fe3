//! Every documented feature exercised once: the commands `new` (its templates run as
//! written), `immerse`, `completions`, `--force` of `new` and `excitation`; in closed loop,
//! dopri5, the gradient and Kreisselmeier+DREM estimators, `[noise]`, `[plant.parameters]`
//! and a stop by `[limits]`.

use assert_cmd::Command;
use gpebo::simulation::{run, Recorder, RunError, Scenario, ScenarioFile, Summary};
use predicates::prelude::*;
use std::path::Path;
use std::sync::Arc;

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

/// `scenarios/<base>` with textual edits (each `from` must occur), resolved from
/// `scenarios/`.
fn variant(base: &str, edits: &[(&str, &str)]) -> Scenario {
    let mut text = std::fs::read_to_string(format!("scenarios/{base}")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{base} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let file = ScenarioFile::parse(base, Arc::new(text), Some(Path::new("scenarios"))).unwrap();
    Scenario::resolve(file).unwrap_or_else(|e| panic!("{base}: {e}"))
}

fn simulate(sc: &Scenario) -> (Summary, Recorder, Result<(), RunError>) {
    let mut rec = Recorder::default();
    let (stats, result) = run(sc, &mut [&mut rec]);
    (Summary::new(sc, &rec, stats, &result), rec, result)
}

/// The estimator block of a scenario (everything from `[estimator]` to the next table).
fn estimator_block(base: &str) -> String {
    let text = std::fs::read_to_string(format!("scenarios/{base}")).unwrap();
    let start = text.find("[estimator]").unwrap();
    let end = start + text[start + 1..].find("\n[").unwrap() + 1;
    text[start..end].to_string()
}

#[test]
fn new_writes_templates_that_run_as_written_and_force_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    gpebo()
        .args(["new", "foo", "--dir", d])
        .assert()
        .success()
        .stdout(predicate::str::contains("wrote"));
    let model = dir.path().join("foo.toml");
    let scenario = dir.path().join("foo.scenario.toml");
    gpebo()
        .args(["design", model.to_str().unwrap()])
        .assert()
        .success()
        .stdout(predicate::str::contains("verified independently: yes"));
    let out = dir.path().join("out");
    gpebo()
        .args([
            "simulate",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ])
        .assert()
        .success();
    assert!(out.join("simulation.csv").exists());
    // Without --force an existing template is not overwritten; with it, it is.
    std::fs::write(&model, "edited").unwrap();
    gpebo()
        .args(["new", "foo", "--dir", d])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("pass --force"));
    assert_eq!(std::fs::read_to_string(&model).unwrap(), "edited");
    gpebo()
        .args(["new", "foo", "--dir", d, "--force"])
        .assert()
        .success();
    assert!(std::fs::read_to_string(&model)
        .unwrap()
        .contains("[dynamics]"));
}

#[test]
fn immerse_prints_both_verdicts() {
    gpebo().args(["immerse", "pmsm"]).assert().success().stdout(
        predicate::str::contains("verified: yes")
            .and(predicate::str::contains("verified independently: yes"))
            // immerse stops before the GPEBO and the regression.
            .and(predicate::str::contains("Regression").not()),
    );
    let o = gpebo()
        .args(["immerse", "maglev", "--format", "json"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["verified"], true);
    assert_eq!(v["verification"]["independent"]["verified"], true);
    assert!(v["verification"]["independent"]["points"].as_u64().unwrap() > 0);
    assert!(v.get("regression").is_none());
}

#[test]
fn completions_for_every_shell() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let o = gpebo().args(["completions", shell]).output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{shell}");
        let s = String::from_utf8(o.stdout).unwrap();
        for sub in ["design", "simulate", "excitation", "completions"] {
            assert!(s.contains(sub), "{shell}: no `{sub}`");
        }
    }
    gpebo().args(["completions", "tcsh"]).assert().code(2);
}

#[test]
fn excitation_needs_force_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let args = [
        "excitation",
        "scenarios/remark4.toml",
        "--out",
        out,
        "--no-plots",
    ];
    gpebo().args(args).assert().success();
    let json = dir.path().join("excitation.json");
    std::fs::write(&json, "old").unwrap();
    gpebo()
        .args(args)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("pass --force"));
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "old");
    gpebo().args(args).arg("--force").assert().success();
    assert!(std::fs::read_to_string(&json).unwrap().contains("rank"));
}

/// dopri5 in closed loop: converges as RK4 does, and agrees with it at the samples.
#[test]
fn dopri5_closed_loop() {
    let rk = variant("bernard_7_1.toml", &[]);
    let dp = variant(
        "bernard_7_1.toml",
        &[
            (
                "method = \"rk4\"",
                "method = \"dopri5\"\nrtol = 1e-10\natol = 1e-12",
            ),
            ("dt = 1e-3\n", ""),
        ],
    );
    let (s_rk, r_rk, res) = simulate(&rk);
    assert!(res.is_ok());
    let (s_dp, r_dp, res) = simulate(&dp);
    assert!(res.is_ok(), "{res:?}");
    assert!(s_dp.method.starts_with("dopri5"), "{}", s_dp.method);
    assert!(s_dp.stats.rejected < s_dp.stats.steps);
    assert!(s_dp.theta_error.as_ref().unwrap().t_01pct.is_some());
    assert_eq!(r_rk.rows(), r_dp.rows());
    // States agree to the integrators' accuracy at every sample.
    let n = rk.design.model.n();
    for (a, b) in r_rk
        .data
        .chunks(r_rk.width)
        .zip(r_dp.data.chunks(r_dp.width))
    {
        assert_eq!(a[0], b[0]);
        for i in 1..=n {
            assert!(
                (a[i] - b[i]).abs() < 1e-6 * (1.0 + a[i].abs()),
                "t = {}: {} vs {}",
                a[0],
                a[i],
                b[i]
            );
        }
    }
    assert!(
        (s_rk.theta_error.as_ref().unwrap().last - s_dp.theta_error.as_ref().unwrap().last).abs()
            < 1e-6
    );
}

/// The gradient estimator in closed loop (PMSM, γ = 30): ‖θ̃‖ falls below 2 % in 5 s.
#[test]
fn gradient_estimator_closed_loop() {
    let block = estimator_block("pmsm.toml");
    let sc = variant(
        "pmsm.toml",
        &[(&block, "[estimator]\nkind = \"gradient\"\ngamma = 30.0\n")],
    );
    let (s, _, res) = simulate(&sc);
    assert!(res.is_ok(), "{res:?}");
    assert_eq!(s.estimator, "gradient");
    assert!(
        s.theta_error.as_ref().unwrap().last < 0.02 * s.theta_error.as_ref().unwrap().initial,
        "{:?}",
        s.theta_error
    );
}

/// Kreisselmeier + DREM in closed loop (Bernard 7.1): converges to 0.1 %.
#[test]
fn kreisselmeier_drem_closed_loop() {
    let block = estimator_block("bernard_7_1.toml");
    let sc = variant(
        "bernard_7_1.toml",
        &[(
            &block,
            "[estimator]\nkind = \"kreisselmeier+drem\"\na = 1.0\ngamma_i = 1e3\n",
        )],
    );
    let (s, _, res) = simulate(&sc);
    assert!(res.is_ok(), "{res:?}");
    assert_eq!(s.estimator, "kreisselmeier+drem");
    assert!(
        s.theta_error.as_ref().unwrap().t_01pct.is_some(),
        "{:?}",
        s.theta_error
    );
    assert!(s.theta_error.as_ref().unwrap().last < 1e-6 * s.theta_error.as_ref().unwrap().initial);
}

/// `[noise]`: the measured outputs differ from `h(x)` by sample-and-hold noise of the given
/// standard deviation, reproducibly for a seed.
#[test]
fn noise_is_sample_and_hold_and_seeded() {
    let noisy = |seed: u64| {
        variant(
            "pmsm.toml",
            &[(
                "[simulation]",
                &format!("[noise]\nseed = {seed}\ny1 = 0.01\ny2 = 0.0\n\n[simulation]"),
            )],
        )
    };
    let clean = variant("pmsm.toml", &[]);
    let (_, r0, _) = simulate(&clean);
    let (_, r1, res) = simulate(&noisy(1));
    assert!(res.is_ok());
    let (_, r1b, _) = simulate(&noisy(1));
    let (_, r2, _) = simulate(&noisy(2));
    assert_eq!(r1.data, r1b.data, "same seed, same run");
    assert_ne!(r1.data, r2.data, "another seed, another run");
    // Column of y1 (after t, x, x_hat, x_err, theta_hat, theta_err) vs the clean run's y1 at
    // t = 0, where the states are the same.
    let (n, nz) = (clean.design.model.n(), clean.design.immersion.nz());
    let y1 = 1 + 3 * n + 2 * nz;
    let y2 = y1 + 1;
    assert_eq!(r0.data[y2], r1.data[y2], "y2 has no noise");
    // The noise on y1: differences between consecutive samples of the noisy y1 minus the
    // clean y1's are dominated by the noise; their spread is √2·σ.
    let e: Vec<f64> = r1
        .data
        .chunks(r1.width)
        .zip(r0.data.chunks(r0.width))
        .take(200)
        .map(|(a, b)| a[y1] - b[y1])
        .collect();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let sd = (e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / e.len() as f64).sqrt();
    assert!(sd > 0.005 && sd < 0.03, "{sd}");
}

/// `[plant.parameters]`: the plant runs with its own parameters, the observer with the
/// model's, and `θ` is computed with the model's.
#[test]
fn plant_parameters_differ_from_the_model() {
    let nominal = variant("pmsm.toml", &[]);
    let mismatch = variant(
        "pmsm.toml",
        &[("[observer]", "[plant.parameters]\nR = 1.0\n\n[observer]")],
    );
    let r = nominal.design.model.symbols.get("R").unwrap().index();
    assert_eq!(mismatch.plant_values[r], 1.0);
    assert_eq!(mismatch.model_values[r], nominal.model_values[r]);
    assert_ne!(nominal.model_values[r], 1.0);
    assert_eq!(mismatch.theta, nominal.theta);
    let (_, a, _) = simulate(&nominal);
    let (_, b, _) = simulate(&mismatch);
    let last = |rec: &Recorder| rec.data[rec.data.len() - rec.width + 1];
    assert!(
        (last(&a) - last(&b)).abs() > 1e-3,
        "the plant's x1 must change"
    );
}

/// `[limits]`: a signal leaving its bounds stops the run with its name and the time.
#[test]
fn limits_stop_the_run() {
    let sc = variant(
        "pmsm.toml",
        &[("[simulation]", "[limits]\nx3 = [-1.0, 1.0]\n\n[simulation]")],
    );
    let (s, rec, res) = simulate(&sc);
    match res {
        Err(RunError::Limit {
            signal,
            t,
            value,
            lo,
            hi,
        }) => {
            assert_eq!(signal, "x3");
            assert!(!(lo..=hi).contains(&value));
            assert!(t > 0.0 && t < sc.t_end);
            assert_eq!(s.failure_signal.as_deref(), Some("x3"));
            // The failing sample is recorded, the ones before are inside the limits.
            let x3 = 3;
            let col = rec.column(x3);
            assert!(col[..col.len() - 1]
                .iter()
                .all(|v| (-1.0..=1.0).contains(v)));
        }
        other => panic!("{other:?}"),
    }
}
