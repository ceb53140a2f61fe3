//! `gpebo estimate` and `gpebo simulate --log` as a user runs them, and the library's
//! batch fit (`gpebo::offline`) where many runs are needed.

mod common;

use assert_cmd::Command;
use gpebo::data::{LogReader, LogSpec};
use gpebo::simulation::{Scenario, ScenarioFile};
use std::path::{Path, PathBuf};

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

/// A bundled scenario with its model path made absolute and `[simulation]`'s `dt` and
/// `sample` replaced, written into `dir`.
fn scenario_copy(dir: &Path, name: &str, dt: f64, sample: f64) -> PathBuf {
    let src = std::fs::read_to_string(format!("scenarios/{name}.toml")).unwrap();
    let root = std::env::current_dir().unwrap();
    let mut out = String::new();
    for line in src.lines() {
        let l = line.trim_start();
        if l.starts_with("model =") {
            let rel = l.split('"').nth(1).unwrap();
            let abs = root.join("scenarios").join(rel);
            out.push_str(&format!("model = {:?}\n", abs.display().to_string()));
        } else if l.starts_with("dt =") {
            out.push_str(&format!("dt = {dt:e}\n"));
        } else if l.starts_with("sample =") {
            out.push_str(&format!("sample = {sample:e}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, out).unwrap();
    p
}

fn resolve(path: &Path) -> Scenario {
    Scenario::resolve(ScenarioFile::read(path).unwrap()).unwrap()
}

/// `gpebo simulate SC --log LOG`; returns the log's path.
fn simulate_log(dir: &Path, sc: &Path) -> PathBuf {
    let log = dir.join("log.csv");
    let o = gpebo()
        .args(["simulate", sc.to_str().unwrap(), "--no-plots", "--quiet"])
        .arg("--out")
        .arg(dir.join("sim"))
        .arg("--log")
        .arg(&log)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    log
}

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

fn col(h: &[String], name: &str) -> usize {
    h.iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name} in {h:?}"))
}

fn xi0_arg(sc: &Scenario) -> String {
    sc.xi0
        .iter()
        .map(|v| format!("{v:e}"))
        .collect::<Vec<_>>()
        .join(",")
}

fn estimate(args: &[&str]) -> std::process::Output {
    gpebo().arg("estimate").args(args).output().unwrap()
}

/// Batch over a noise-free log: θ̂ = θ and x̂(t) = x(t) from the first sample.
fn batch_recovers_truth(name: &str, model: &str, dt: f64, theta_tol: f64, x_tol: f64) {
    let dir = tempfile::tempdir().unwrap();
    let sc_path = scenario_copy(dir.path(), name, dt, dt);
    let sc = resolve(&sc_path);
    let log = simulate_log(dir.path(), &sc_path);
    let out = dir.path().join("est");
    let o = estimate(&[
        model,
        "--data",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--batch",
        "--interp",
        "linear",
        "--no-plots",
        "--format",
        "json",
        "--xi0",
        &xi0_arg(&sc),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let d = &sc.design;
    let mut worst_theta = 0.0f64;
    for (j, th) in sc.theta.iter().enumerate() {
        let row = &v["theta"][j];
        if row["estimated"] != true {
            continue;
        }
        let got = row["value"].as_f64().unwrap();
        let rel = (got - th).abs() / th.abs().max(1e-300);
        worst_theta = worst_theta.max(rel);
        assert!(
            rel < theta_tol,
            "{name}: theta{} = {got}, true {th} (rel {rel:e})",
            j + 1
        );
    }
    let (h, rows) = csv(&out.join("estimate.csv"));
    let (lh, lrows) = csv(&log);
    assert_eq!(rows.len(), lrows.len());
    let m = &d.model;
    let mut worst_x = 0.0f64;
    for i in d.reconstruction.delivered() {
        let s = m.name_of(m.states[i]);
        let (c, ct) = (col(&h, &format!("{s}_hat")), col(&lh, &format!("{s}_true")));
        let scale = lrows.iter().map(|r| r[ct].abs()).fold(0.0, f64::max);
        for (r, lr) in rows.iter().zip(&lrows) {
            let e = (r[c] - lr[ct]).abs() / scale;
            worst_x = worst_x.max(e);
            assert!(
                e < x_tol,
                "{name}: {s}_hat({}) = {}, true {} (rel {e:e})",
                r[0],
                r[c],
                lr[ct]
            );
        }
    }
    eprintln!("{name} dt={dt:e}: worst theta rel err {worst_theta:e}, worst x rel err (to max |x|) {worst_x:e}");
    assert!(v["undetermined"].as_array().unwrap().is_empty(), "{v}");
}

#[test]
fn batch_levine_marino_recovers_theta_and_the_states_from_the_first_sample() {
    batch_recovers_truth("levine_marino", "levine_marino", 1e-4, 1e-8, 1e-6);
}

#[test]
fn batch_second_linear_scenario_recovers_theta_and_the_states() {
    batch_recovers_truth("pendulum_velocity", "pendulum_velocity", 1e-4, 1e-8, 1e-6);
}

/// `gpebo estimate` online on `log` with the scenario file's estimator and ξ(0), into
/// `out`: the header and rows of `estimate.csv`.
fn online(
    name: &str,
    sc_path: &Path,
    sc: &Scenario,
    log: &Path,
    out: &Path,
) -> (Vec<String>, Vec<Vec<f64>>) {
    let o = estimate(&[
        name,
        "--data",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--config",
        sc_path.to_str().unwrap(),
        "--xi0",
        &xi0_arg(sc),
        "--quiet",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    csv(&out.join("estimate.csv"))
}

#[test]
fn online_is_the_library_observer_fed_the_same_rows_and_close_to_simulate() {
    let dir = tempfile::tempdir().unwrap();
    let sc_path = scenario_copy(dir.path(), "levine_marino", 1e-3, 1e-3);
    let sc = resolve(&sc_path);
    let log = simulate_log(dir.path(), &sc_path);
    // --config with the scenario itself: its [estimator] table, the simulation's estimator.
    let (h, rows) = online(
        "levine_marino",
        &sc_path,
        &sc,
        &log,
        &dir.path().join("online"),
    );
    assert!(
        h.starts_with(&[
            "t".into(),
            "x1_hat".into(),
            "x2_hat".into(),
            "theta1_hat".into()
        ]),
        "{h:?}"
    );
    // The library, fed the same rows.
    let d = &sc.design;
    let mut obs = gpebo::Observer::with_xi0(d, &sc.estimator, &sc.xi0).unwrap();
    let mut r = LogReader::open(&log, &LogSpec::default(), &[], &["y"]).unwrap();
    let (mut u, mut y) = (vec![], vec![0.0]);
    let mut k = 0;
    while let Some(t) = r.next_into(&mut u, &mut y).unwrap() {
        obs.update(t, &u, &y).unwrap();
        let row = &rows[k];
        assert_eq!(row[0], t);
        assert_eq!(&row[1..3], obs.x_hat(), "t = {t}");
        assert_eq!(&row[3..3 + sc.theta.len()], obs.theta_hat(), "t = {t}");
        k += 1;
    }
    assert_eq!(k, rows.len());
    // Against simulate's own x̂ (which sees y between samples, not held).
    let (sh, srows) = csv(&dir.path().join("sim/simulation.csv"));
    let mut worst = 0.0f64;
    for i in 0..2 {
        let c = col(&sh, &format!("x{}_hat", i + 1));
        let scale = srows.iter().map(|r| r[c].abs()).fold(0.0, f64::max);
        for (a, b) in rows.iter().zip(&srows) {
            worst = worst.max((a[1 + i] - b[c]).abs() / scale);
        }
    }
    eprintln!("online vs simulate x_hat, zoh at 1e-3: max rel diff {worst:e}");
    assert!(worst < 1e-2, "{worst:e}");
}

/// With `[observer] measurements = "sampled"` the simulation's observer sees what a log of
/// the run gives `gpebo estimate`: each sample held to the next. Integrated by RK4 at the
/// sample period, the two compute the same thing, and must agree to 1e-9 (issue 10 §4).
fn sampled_simulate_is_reproduced_online(name: &str, xs: usize) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let sc_path = scenario_copy(dir.path(), name, 1e-3, 1e-3);
    let text = std::fs::read_to_string(&sc_path)
        .unwrap()
        .replace("[observer]\n", "[observer]\nmeasurements = \"sampled\"\n");
    std::fs::write(&sc_path, text).unwrap();
    let sc = resolve(&sc_path);
    assert_eq!(sc.measurements, gpebo::simulation::Measurements::Sampled);
    let log = simulate_log(dir.path(), &sc_path);
    let (h, rows) = online(name, &sc_path, &sc, &log, &dir.path().join("online"));
    let (sh, srows) = csv(&dir.path().join("sim/simulation.csv"));
    assert_eq!(rows.len(), srows.len());
    let mut worst = 0.0f64;
    for i in 0..xs {
        let name = format!("x{}_hat", i + 1);
        let (c, sc_col) = (col(&h, &name), col(&sh, &name));
        let scale = srows.iter().map(|r| r[sc_col].abs()).fold(0.0, f64::max);
        for (a, b) in rows.iter().zip(&srows) {
            assert_eq!(a[0], b[0]);
            worst = worst.max((a[c] - b[sc_col]).abs() / scale);
        }
    }
    eprintln!("{name}: online vs sampled simulate x_hat, max rel diff {worst:e}");
    worst
}

#[test]
fn online_reproduces_a_sampled_simulation() {
    // Without inputs, and with a controller (the held u is the controller's at the sample).
    for (name, xs) in [("levine_marino", 2), ("prismatic_robot", 4)] {
        let worst = sampled_simulate_is_reproduced_online(name, xs);
        assert!(worst < 1e-9, "{name}: {worst:e}");
    }
}

#[test]
fn simulate_log_has_measured_signals_and_true_states() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulate_log(dir.path(), Path::new("scenarios/levine_marino.toml"));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.starts_with("t,y,x1_true,x2_true\n"), "{}", &text[..80]);
    assert_eq!(text.lines().count(), 1 + 301);
    // A second run does not replace it without --force.
    gpebo()
        .args([
            "simulate",
            "scenarios/levine_marino.toml",
            "--quiet",
            "--no-plots",
        ])
        .arg("--out")
        .arg(dir.path().join("sim2"))
        .arg("--log")
        .arg(&log)
        .assert()
        .code(2);
}

/// Over many seeds, the true θ lies inside the ±2σ band in a plausible fraction of runs.
/// The Levine–Marino scenario for 3 s, sampled every 1 ms with noise σ = 1e-3 on `y`: the
/// noise stays in the residual, so the ±2σ band is honest.
fn levine_marino_noisy(base: &Scenario, seed: u64) -> Scenario {
    Scenario::builder(base.design.clone())
        .x0(&base.x0)
        .xi0(&base.xi0)
        .t_end(3.0)
        .sample(1e-3)
        .noise("y", 1e-3)
        .seed(seed)
        .build()
        .unwrap()
}

#[test]
fn batch_band_covers_the_true_theta() {
    use gpebo::offline::{fit, BatchConfig, Reconstructor, SampleSource, Samples};
    let file = ScenarioFile::read(Path::new("scenarios/levine_marino.toml")).unwrap();
    let base = Scenario::resolve(file).unwrap();
    let d = base.design.clone();
    let cols = gpebo::Columns::of(&d);
    let (mut inside, mut total) = (0, 0);
    let seeds = 50;
    for seed in 0..seeds {
        let sc = levine_marino_noisy(&base, seed);
        let mut rec = gpebo::simulation::Recorder::default();
        let (_, r) = gpebo::simulation::run(&sc, &mut [&mut rec]);
        r.unwrap();
        let t = rec.column(0);
        let y = rec.column(cols.y(0));
        // A fine sample and linear interpolation: the hold's error (not noise) stays well
        // below the band (at 10 ms with zero-order hold it is 0.7 % of θ and no band covers it).
        let cfg = BatchConfig::default()
            .online(gpebo::OnlineConfig::default().hold(gpebo::observer::Hold::Linear));
        let f = fit(&d, &sc.xi0, &cfg, &mut Samples::new(&t, &[], &y)).unwrap();
        let mut recon = Reconstructor::new(&d, &sc.xi0, &cfg, &f.fit).unwrap();
        let mut src = Samples::new(&t, &[], &y);
        let (mut u, mut yk) = (vec![], vec![0.0]);
        let t0 = src.next_sample(&mut u, &mut yk).unwrap().unwrap();
        recon.update(t0, &u, &yk).unwrap();
        let (_, half) = recon.theta_covariance().unwrap();
        for (j, th) in sc.theta.iter().enumerate() {
            if !half[j].is_finite() || half[j] == 0.0 {
                continue;
            }
            total += 1;
            if (recon.theta_hat()[j] - th).abs() <= half[j] {
                inside += 1;
            }
        }
    }
    let frac = inside as f64 / total as f64;
    eprintln!("coverage of the ±2σ band over {seeds} seeds: {inside}/{total} = {frac:.3}");
    assert!(total >= seeds, "{total}");
    assert!((0.85..=1.0).contains(&frac), "{inside}/{total}");
}

// ---- bad data: the located message on stderr, exit 2, nothing in --out ----------------

fn bad(name: &str, log: &str, extra: &[&str], expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("log.csv");
    std::fs::write(&data, log).unwrap();
    let out = dir.path().join("est");
    for batch in [false, true] {
        let mut args = vec![
            "levine_marino",
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        if batch {
            args.push("--batch");
        }
        args.extend_from_slice(extra);
        let o = estimate(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name} (batch {batch}): {err}");
        for e in expect {
            assert!(
                err.contains(e),
                "{name} (batch {batch}): `{e}` not in\n{err}"
            );
        }
        assert!(!out.exists(), "{name}: something was written");
    }
}

fn rows(n: usize, f: impl Fn(usize) -> String) -> String {
    (0..n).map(|k| f(k) + "\n").collect()
}

#[test]
fn a_missing_column_says_did_you_mean() {
    let log = "t,yy\n".to_string() + &rows(10, |k| format!("{},1", k as f64 * 0.01));
    bad(
        "missing",
        &log,
        &[],
        &["no column `y`", "did you mean `yy`", "log.csv"],
    );
}

#[test]
fn a_non_numeric_cell_is_located() {
    let mut log = "t,y\n".to_string() + &rows(5, |k| format!("{},1", k as f64 * 0.01));
    log.push_str("0.05,abc\n");
    bad(
        "non-numeric",
        &log,
        &[],
        &["`abc` in column `y` is not a number", "log.csv:7"],
    );
}

#[test]
fn nan_is_refused() {
    let mut log = "t,y\n".to_string() + &rows(5, |k| format!("{},1", k as f64 * 0.01));
    log.push_str("0.05,NaN\n");
    bad("nan", &log, &[], &["is not a finite number", "log.csv:7"]);
}

#[test]
fn time_must_increase() {
    let mut log = "t,y\n".to_string() + &rows(5, |k| format!("{},1", k as f64 * 0.01));
    log.push_str("0.02,1\n");
    bad("time", &log, &[], &["time does not increase", "log.csv:7"]);
}

#[test]
fn a_gap_is_an_error_unless_allowed() {
    let mut log = "t,y\n".to_string() + &rows(50, |k| format!("{},1", k as f64 * 0.01));
    log.push_str("5,1\n");
    bad(
        "gap",
        &log,
        &[],
        &["a gap in the sampling", "median step", "log.csv:52"],
    );
    // With --allow-gaps the same log is estimated.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("log.csv");
    std::fs::write(&data, &log).unwrap();
    let o = estimate(&[
        "levine_marino",
        "--data",
        data.to_str().unwrap(),
        "--out",
        dir.path().join("est").to_str().unwrap(),
        "--allow-gaps",
        "--no-plots",
        "--quiet",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn empty_files_are_refused() {
    bad("empty", "", &[], &["the file is empty"]);
    bad("header only", "t,y\n", &[], &["no data rows"]);
}

#[test]
fn bad_flags_are_usage_errors() {
    let log = "t,y\n".to_string() + &rows(10, |k| format!("{},1", k as f64 * 0.01));
    bad(
        "xi0",
        &log,
        &["--xi0", "1,2"],
        &["--xi0 has 2 values", "needs 3"],
    );
    bad("map", &log, &["--map", "q=y"], &["no input or output `q`"]);
    bad(
        "estimator",
        &log,
        &["--estimator", "nope"],
        &["--estimator"],
    );
}

#[test]
fn map_renames_and_semicolons_are_detected() {
    let log = "time;coil;other\n".to_string()
        + &rows(100, |k| {
            format!("{};{};7", k as f64 * 0.01, 0.5 + 0.01 * k as f64)
        });
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("log.csv");
    std::fs::write(&data, &log).unwrap();
    let out = dir.path().join("est");
    let o = estimate(&[
        "levine_marino",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--time",
        "time",
        "--map",
        "y=coil",
        "--format",
        "json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["log"]["ignored_columns"], serde_json::json!(["other"]));
    assert_eq!(v["log"]["rows"], 100);
    assert!(out.join("estimate.csv").exists() && out.join("summary.json").exists());
}

/// The error of the batch θ̂ from a log shrinks at the order of the hold as the log's sampling
/// gets finer: about 2× per halving with the zero-order hold (first order), about 4× with
/// linear interpolation (second order). The truth is the simulation at a fine sample.
#[test]
fn the_hold_s_error_shrinks_at_its_order() {
    use gpebo::observer::Hold;
    use gpebo::offline::{fit, BatchConfig, Reconstructor, SampleSource, Samples};
    let file = ScenarioFile::read(Path::new("scenarios/levine_marino.toml")).unwrap();
    let base = Scenario::resolve(file).unwrap();
    let d = base.design.clone();
    let cols = gpebo::Columns::of(&d);
    let fine = 1e-4;
    let sc = Scenario::builder(d.clone())
        .x0(&base.x0)
        .xi0(&base.xi0)
        .t_end(2.0)
        .sample(fine)
        .method(gpebo::integrators::Method::Rk4 { dt: fine / 4.0 })
        .build()
        .unwrap();
    let mut rec = gpebo::simulation::Recorder::default();
    gpebo::simulation::run(&sc, &mut [&mut rec]).1.unwrap();
    let (t_all, y_all) = (rec.column(0), rec.column(cols.y(0)));
    let error = |every: usize, hold: Hold| -> f64 {
        let t: Vec<f64> = t_all.iter().step_by(every).copied().collect();
        let y: Vec<f64> = y_all.iter().step_by(every).copied().collect();
        let cfg = BatchConfig::default().online(gpebo::OnlineConfig::default().hold(hold));
        let f = fit(&d, &sc.xi0, &cfg, &mut Samples::new(&t, &[], &y)).unwrap();
        let mut recon = Reconstructor::new(&d, &sc.xi0, &cfg, &f.fit).unwrap();
        let mut src = Samples::new(&t, &[], &y);
        let (mut u, mut yk) = (vec![], vec![0.0]);
        let t0 = src.next_sample(&mut u, &mut yk).unwrap().unwrap();
        recon.update(t0, &u, &yk).unwrap();
        let scale = sc.theta.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        sc.theta
            .iter()
            .zip(recon.theta_hat())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / scale
    };
    for (hold, lo, hi) in [(Hold::ZeroOrder, 1.6, 2.6), (Hold::Linear, 3.0, 5.0)] {
        let e: Vec<f64> = [32, 16, 8].iter().map(|&k| error(k, hold)).collect();
        eprintln!("{hold:?}: relative θ errors at sample 3.2e-3, 1.6e-3, 8e-4: {e:?}");
        for w in e.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (lo..hi).contains(&ratio),
                "{hold:?}: errors {e:?}, ratio {ratio:.2} per halving, expected {lo}..{hi}"
            );
        }
    }
}

/// The maglev scenario (separable regression) with `[simulation]` and `[noise]` replaced.
fn maglev_noisy(t_end: f64, sample: f64, noise: f64, seed: u64) -> Scenario {
    let src = std::fs::read_to_string("scenarios/maglev.toml").unwrap();
    let mut out = String::new();
    for line in src.lines() {
        let l = line.trim_start();
        if l.starts_with("t_end =") {
            out.push_str(&format!("t_end = {t_end:e}\n"));
        } else if l.starts_with("sample =") {
            out.push_str(&format!("sample = {sample:e}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str(&format!("\n[noise]\nseed = {seed}\ny = {noise:e}\n"));
    let file = ScenarioFile::parse(
        "maglev_noisy.toml",
        std::sync::Arc::new(out),
        Some(Path::new("scenarios")),
    )
    .unwrap();
    Scenario::resolve(file).unwrap()
}

/// A simulation of `sc` as a log: the sample times, the inputs (row-major) and the first
/// output, as measured.
fn simulated_log(sc: &Scenario) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let cols = gpebo::Columns::of(&sc.design);
    let mut rec = gpebo::simulation::Recorder::default();
    let (_, r) = gpebo::simulation::run(sc, &mut [&mut rec]);
    r.unwrap();
    let t = rec.column(0);
    let nu = sc.design.model.inputs.len();
    let u = (0..t.len())
        .flat_map(|k| (0..nu).map(move |j| (k, j)))
        .map(|(k, j)| rec.data[k * rec.width + cols.u(j)])
        .collect();
    (t, u, rec.column(cols.y(0)))
}

/// One noisy log of a separable design through the batch fit: `(θ from the over-parameterised
/// least squares, the Gauss–Newton result, the θ̂ and 2σ per entry the Reconstructor delivers
/// from the refined fit)`.
fn ls_and_gauss_newton(
    sc: &Scenario,
    hold: gpebo::observer::Hold,
) -> (Vec<f64>, gpebo::offline::GaussNewton, Vec<f64>, Vec<f64>) {
    use gpebo::offline::{fit, gauss_newton, theta_of_eta, BatchConfig, Reconstructor};
    use gpebo::offline::{SampleSource, Samples};
    let d = &sc.design;
    let (t, u, y) = simulated_log(sc);
    let nu = d.model.inputs.len();
    let cfg = BatchConfig::default().online(gpebo::OnlineConfig::default().hold(hold));
    let f = fit(d, &sc.xi0, &cfg, &mut Samples::new(&t, &u, &y)).unwrap();
    let th_ls = theta_of_eta(d, &sc.xi0, &f.fit.eta).unwrap();
    let gn = gauss_newton(d, &sc.xi0, &cfg, &f, &th_ls).unwrap();
    assert!(gn.rss <= gn.rss_start * (1.0 + 1e-12), "{gn:?}");
    // The Reconstructor built from the refined fit delivers the refined θ̂ and cov(θ̂).
    let rf = gn.as_fit(d, &sc.xi0, &f.fit);
    let mut recon = Reconstructor::new(d, &sc.xi0, &cfg, &rf).unwrap();
    let mut src = Samples::new(&t, &u, &y);
    let (mut uk, mut yk) = (vec![0.0; nu], vec![0.0]);
    let t0 = src.next_sample(&mut uk, &mut yk).unwrap().unwrap();
    recon.update(t0, &uk, &yk).unwrap();
    let (_, half) = recon.theta_covariance().unwrap();
    (th_ls, gn, recon.theta_hat().to_vec(), half)
}

/// Gauss–Newton on θ for a separable regression whose noise stays in the residual (`y` enters
/// neither `W` nor `L`, so `ξ`, `Φ` are exact and the samples' residuals independent): over
/// 50 seeds its θ̂ is closer to the truth than the over-parameterised least squares' θ (as
/// the runtime maps it), the Reconstructor delivers it with the band of `cov(θ̂)` from the
/// Gauss–Newton Jacobian, and that ±2σ band covers the truth in a plausible fraction of runs.
#[test]
fn gauss_newton_on_a_separable_log_is_closer_and_its_band_is_honest() {
    use gpebo::observer::Hold;
    // y = x1 + x1²: G = (z1(0), z2(0), z1(0)², z2(0)², z1(0) z2(0)), θ through initial values.
    let model = gpebo::Model::from_toml_str(
        r#"
        name = "oscillator, measured through a quadratic sensor"
        states = ["x1", "x2"]
        outputs = ["y"]
        [dynamics]
        x1 = "x2"
        x2 = "-4*x1"
        [output]
        y = "x1 + x1^2"
        "#,
        "osc.toml",
    )
    .unwrap();
    let d = gpebo::design(&model, &gpebo::Options::default()).unwrap();
    assert_eq!(d.regression.kind, gpebo::regression::Kind::Separable);
    let (mut inside, mut total) = (0, 0);
    let (mut err_ls, mut err_gn) = (0.0f64, 0.0f64);
    let seeds = 50;
    for seed in 0..seeds {
        let sc = Scenario::builder(d.clone())
            .x0(&[0.8, 0.5])
            .xi0(&[0.0, 0.0])
            .t_end(5.0)
            .sample(1e-2)
            .noise("y", 2e-2)
            .seed(seed)
            .build()
            .unwrap();
        let (th_ls, gn, delivered, half) = ls_and_gauss_newton(&sc, Hold::Linear);
        assert!(gn.converged, "seed {seed}: {gn:?}");
        assert_eq!(gn.params, vec![0, 1]);
        for (k, &j) in gn.params.iter().enumerate() {
            let th = sc.theta[j];
            assert!(
                (delivered[j] - gn.theta[j]).abs() <= 1e-9 * th.abs(),
                "seed {seed}: θ{} delivered {} vs Gauss–Newton {}",
                j + 1,
                delivered[j],
                gn.theta[j]
            );
            let h = 2.0 * gn.fit.cov.as_ref().unwrap()[k * gn.params.len() + k].sqrt();
            assert!((half[j] - h).abs() <= 1e-6 * h, "{} vs {h}", half[j]);
            err_ls += (th_ls[j] - th).powi(2);
            err_gn += (gn.theta[j] - th).powi(2);
            total += 1;
            if (gn.theta[j] - th).abs() <= h {
                inside += 1;
            }
        }
    }
    let frac = inside as f64 / total as f64;
    let (rms_ls, rms_gn) = (
        (err_ls / total as f64).sqrt(),
        (err_gn / total as f64).sqrt(),
    );
    eprintln!(
        "Gauss–Newton over {seeds} seeds: rms error of θ̂ {rms_gn:.3e} (over-parameterised {rms_ls:.3e}); ±2σ coverage {inside}/{total} = {frac:.3}"
    );
    assert!(rms_gn <= rms_ls, "{rms_gn} > {rms_ls}");
    assert!((0.85..=1.0).contains(&frac), "{inside}/{total}");
}

/// The maglev regression (separable) from noisy logs: Gauss–Newton's θ̂ is closer to the truth
/// than the over-parameterised θ. (Its band is not honest here, nor the least squares': `y`
/// enters `L` and `W`, so the noise is integrated into `ξ` and the regressor; the band covers
/// the residual's noise only. Measured: coverage 7 % over 50 seeds.)
#[test]
fn gauss_newton_on_noisy_maglev_logs_is_closer() {
    use gpebo::observer::Hold;
    let (mut err_ls, mut err_gn, mut n) = (0.0f64, 0.0f64, 0);
    for seed in 0..10 {
        let sc = maglev_noisy(0.5, 1e-4, 1e-2, seed);
        let (th_ls, gn, delivered, _) = ls_and_gauss_newton(&sc, Hold::Linear);
        assert_eq!(gn.params, vec![0, 1, 2, 3]);
        for &j in &gn.params {
            let th = sc.theta[j];
            assert!((delivered[j] - gn.theta[j]).abs() <= 1e-9 * th.abs());
            err_ls += ((th_ls[j] - th) / th).powi(2);
            err_gn += ((gn.theta[j] - th) / th).powi(2);
            n += 1;
        }
    }
    let (rms_ls, rms_gn) = ((err_ls / n as f64).sqrt(), (err_gn / n as f64).sqrt());
    eprintln!("maglev, 10 noisy logs: relative rms error of θ̂ {rms_gn:.3e} (Gauss–Newton), {rms_ls:.3e} (over-parameterised)");
    assert!(rms_gn <= rms_ls, "{rms_gn} > {rms_ls}");
}

/// Pass 2 from the spill (the GPEBO state written in pass 1) gives exactly what pass 2 over
/// the log again gives: the same x̂ and bands, bit for bit, for a theta-route design (the
/// chain-rule bands) and for the pendulum (an angle through atan2: forward differences).
#[test]
fn the_spill_reconstructs_bit_for_bit_as_a_second_pass() {
    use gpebo::offline::{fit, fit_spilling, BatchConfig, Reconstructor, Spill, SPILL_LIMIT};
    use gpebo::offline::{SampleSource, Samples};
    for path in [
        "scenarios/levine_marino.toml",
        "scenarios/pendulum_velocity.toml",
    ] {
        let mut sc = Scenario::resolve(ScenarioFile::read(Path::new(path)).unwrap()).unwrap();
        sc.t_end = 2.0;
        sc.sample = 1e-2;
        let d = sc.design.clone();
        let cols = gpebo::Columns::of(&d);
        let mut rec = gpebo::simulation::Recorder::default();
        gpebo::simulation::run(&sc, &mut [&mut rec]).1.unwrap();
        let (nu, ny) = (d.model.inputs.len(), d.model.outputs.len());
        let t = rec.column(0);
        let (mut u, mut y) = (Vec::new(), Vec::new());
        for row in rec.data.chunks(rec.width) {
            u.extend((0..nu).map(|j| row[cols.u(j)]));
            y.extend((0..ny).map(|j| row[cols.y(j)]));
        }
        let cfg = BatchConfig::default();
        let plain = fit(&d, &sc.xi0, &cfg, &mut Samples::new(&t, &u, &y)).unwrap();
        let mut spill = Spill::for_design(&d, &sc.xi0, SPILL_LIMIT).unwrap();
        let f = fit_spilling(
            &d,
            &sc.xi0,
            &cfg,
            &mut Samples::new(&t, &u, &y),
            Some(&mut spill),
        )
        .unwrap();
        assert_eq!(f.fit.eta, plain.fit.eta);
        assert_eq!(spill.rows(), t.len() as u64);
        let mut again = Reconstructor::new(&d, &sc.xi0, &cfg, &f.fit).unwrap();
        let mut from_spill = Reconstructor::new(&d, &sc.xi0, &cfg, &f.fit).unwrap();
        let mut src = Samples::new(&t, &u, &y);
        let mut sp = spill.into_reader().unwrap();
        let (mut u1, mut y1, mut u2, mut y2) =
            (vec![0.0; nu], vec![0.0; ny], vec![0.0; nu], vec![0.0; ny]);
        let mut s = vec![0.0; from_spill.state_len()];
        let mut n = 0;
        while let Some(t1) = src.next_sample(&mut u1, &mut y1).unwrap() {
            let t2 = sp.next_row(&mut u2, &mut y2, &mut s).unwrap().unwrap();
            assert_eq!((t1, &u1, &y1), (t2, &u2, &y2));
            again.update(t1, &u1, &y1).unwrap();
            from_spill.update_at_state(t2, &u2, &y2, &s).unwrap();
            for (a, b) in again.x_hat().iter().zip(from_spill.x_hat()) {
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "{path} t={t1}: {a} vs {b}"
                );
            }
            for (a, b) in again.half_width().iter().zip(from_spill.half_width()) {
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "{path} t={t1}: band {a} vs {b}"
                );
            }
            n += 1;
        }
        assert!(sp.next_row(&mut u2, &mut y2, &mut s).unwrap().is_none());
        assert_eq!(n, t.len());
    }
}

/// `gpebo estimate --batch` of a separable design (maglev) refines θ by Gauss–Newton and says
/// so in the summary and on the terminal.
#[test]
fn batch_of_a_separable_log_runs_gauss_newton() {
    let dir = tempfile::tempdir().unwrap();
    let sc_path = scenario_copy(dir.path(), "maglev", 1e-5, 1e-4);
    let sc = resolve(&sc_path);
    let log = simulate_log(dir.path(), &sc_path);
    let out = dir.path().join("est");
    let o = estimate(&[
        "models/maglev.toml",
        "--data",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--batch",
        "--interp",
        "linear",
        "--no-plots",
        "--xi0",
        &xi0_arg(&sc),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("θ refined by Gauss–Newton on θ itself"),
        "{text}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let gn = &v["gauss_newton"];
    assert_eq!(gn["done"], true, "{gn}");
    assert_eq!(gn["converged"], true, "{gn}");
    assert!(gn["rss"].as_f64().unwrap() <= gn["rss_start"].as_f64().unwrap());
    for (j, th) in sc.theta.iter().enumerate() {
        let got = v["theta"][j]["value"].as_f64().unwrap();
        // At a 0.1 ms sample the linear hold's error is ~2e-3 of θ (docs/performance.md).
        assert!(
            (got - th).abs() < 1e-2 * th.abs(),
            "theta{}: {got} vs {th}",
            j + 1
        );
    }
}

/// The lag-1 autocorrelation of the batch residuals over one noisy log, run through the
/// Reconstructor (pass 2), with the threshold the CLI warns above.
fn residual_lag1(sc: &Scenario, hold: gpebo::observer::Hold) -> (f64, f64) {
    use gpebo::offline::{fit, BatchConfig, Reconstructor, SampleSource, Samples};
    let d = &sc.design;
    let (t, u, y) = simulated_log(sc);
    let nu = d.model.inputs.len();
    let cfg = BatchConfig::default().online(gpebo::OnlineConfig::default().hold(hold));
    let f = fit(d, &sc.xi0, &cfg, &mut Samples::new(&t, &u, &y)).unwrap();
    let mut recon = Reconstructor::new(d, &sc.xi0, &cfg, &f.fit).unwrap();
    let mut src = Samples::new(&t, &u, &y);
    let (mut uk, mut yk) = (vec![0.0; nu], vec![0.0]);
    while let Some(tk) = src.next_sample(&mut uk, &mut yk).unwrap() {
        recon.update(tk, &uk, &yk).unwrap();
    }
    let rho = recon.residuals().lag1_autocorrelation().unwrap();
    let n = t.len() as f64;
    // White noise: rho ~ N(0, 1/N); the warning needs 4/sqrt(N) and the practical floor.
    let threshold = gpebo::estimation::CORRELATED_RESIDUALS.max(4.0 / n.sqrt());
    // The AR(1) factor is 1 at rho <= 0 and grows with rho.
    let k = recon.residuals().band_inflation().unwrap();
    assert!(k >= 1.0 && (rho <= 0.0 || (k * k - (1.0 + rho) / (1.0 - rho)).abs() < 1e-12));
    (rho, threshold)
}

/// The residuals' dependence, the assumption behind every ±2σ band of `--batch`, is measured
/// and tells the honest logs from the dishonest one: the Levine–Marino logs of the coverage
/// test (noise only in the residual: coverage 90–99 %) have independent residuals, the noisy
/// maglev logs (y in W and L, the noise integrated into ξ and Φ: coverage 7 %, above) do not.
#[test]
fn the_residual_correlation_tells_an_honest_band_from_a_dishonest_one() {
    use gpebo::observer::Hold;
    let base =
        Scenario::resolve(ScenarioFile::read(Path::new("scenarios/levine_marino.toml")).unwrap())
            .unwrap();
    for seed in 0..3 {
        let sc = levine_marino_noisy(&base, seed);
        let (rho, thr) = residual_lag1(&sc, Hold::Linear);
        eprintln!(
            "levine_marino seed {seed}: lag-1 autocorrelation {rho:.4} (warning above {thr:.4})"
        );
        assert!(
            rho.abs() < thr,
            "levine_marino seed {seed}: rho {rho} (threshold {thr})"
        );
    }
    for seed in 0..3 {
        let (rho, thr) = residual_lag1(&maglev_noisy(0.5, 1e-4, 1e-2, seed), Hold::Linear);
        eprintln!("maglev seed {seed}: lag-1 autocorrelation {rho:.4} (warning above {thr:.4})");
        assert!(rho > thr, "maglev seed {seed}: rho {rho} (threshold {thr})");
    }
}

/// A textbook model a user writes (the double-well Duffing oscillator, position measured
/// with noise every 10 ms): with the default zero-order hold the batch residuals drift
/// (lag-1 autocorrelation above 0.9) and the report says the bands are then too narrow; with
/// `--interp linear` they are independent and it says nothing.
#[test]
fn a_coarse_hold_is_reported_as_correlated_residuals() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    std::fs::write(
        dir.path().join("s.toml"),
        "model = \"duffing.toml\"\n[plant]\nx0 = [1.0, 0.0]\n[observer]\nx0_hat = [0.0, 0.0]\n\
         [estimator]\nkind = \"finite-time\"\n[controller]\nu = 'sin(t) + 0.5*sin(2.3*t)'\n\
         [noise]\nseed = 3\ny = 1e-3\n\
         [simulation]\nt_end = 10.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n",
    )
    .unwrap();
    let log = dir.path().join("log.csv");
    let o = gpebo()
        .args(["simulate", "--no-plots", "--out"])
        .arg(dir.path().join("sim"))
        .arg(dir.path().join("s.toml"))
        .arg("--log")
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run = |extra: &[&str], out: &str| {
        let mut args = vec![
            "estimate".to_string(),
            dir.path().join("duffing.toml").display().to_string(),
            "--data".into(),
            log.display().to_string(),
            "--batch".into(),
            "--no-plots".into(),
            "--out".into(),
            dir.path().join(out).display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = gpebo().args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(out).join("summary.json")).unwrap(),
        )
        .unwrap();
        (text, json)
    };
    let (text, json) = run(&[], "zoh");
    let rho = json["residual_lag1_autocorrelation"].as_f64().unwrap();
    assert!(rho > 0.9, "{rho}");
    assert_eq!(json["bands_assume_independent_residuals"], false);
    assert!(
        text.contains("warning: the residuals are correlated from sample to sample"),
        "{text}"
    );
    let (text, json) = run(&["--interp", "linear"], "linear");
    let rho = json["residual_lag1_autocorrelation"].as_f64().unwrap();
    assert!(rho.abs() < 0.126, "{rho}"); // 4/sqrt(1001)
    assert_eq!(json["bands_assume_independent_residuals"], true);
    assert!(!text.contains("correlated"), "{text}");
}

/// Online over a log of the double-well Duffing oscillator (simulated with an EKF in the loop,
/// which has no Φ): the GPEBO's Φ = e^{Wt} grows until LS+DREM fails near 20 s, and the error
/// is followed by the note that blames the growth, with its rate (0.861 in theory).
#[test]
fn an_online_failure_from_an_unstable_w_blames_the_growth_of_phi() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    let scenario = |observer: &str, estimator: &str| {
        format!(
            "model = \"duffing.toml\"\n[plant]\nx0 = [1.0, 0.0]\n[observer]\n{observer}\
             x0_hat = [0.0, 0.0]\n[estimator]\n{estimator}\n\
             [controller]\nu = 'sin(t) + 0.5*sin(2.3*t)'\n[noise]\nseed = 3\ny = 1e-3\n\
             [simulation]\nt_end = 30.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n"
        )
    };
    let sim = dir.path().join("ekf.toml");
    std::fs::write(
        &sim,
        scenario(
            "kind = \"ekf\"\nP0 = 1.0\nQ = 1e-6\nR = 1e-6\n",
            "kind = \"finite-time\"",
        ),
    )
    .unwrap();
    let config = dir.path().join("ls.toml");
    std::fs::write(
        &config,
        scenario(
            "",
            "kind = \"ls+drem\"\ngamma = 10.0\nchi0 = 1.0\nf0 = 1.0\nk = 10.0\neta0 = 0.0\ngamma_i = 100.0",
        ),
    )
    .unwrap();
    let log = dir.path().join("log.csv");
    let o = gpebo()
        .args(["simulate", "--no-plots", "--out"])
        .arg(dir.path().join("sim"))
        .arg(&sim)
        .arg("--log")
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = gpebo()
        .arg("estimate")
        .arg(dir.path().join("duffing.toml"))
        .arg("--data")
        .arg(&log)
        .arg("--config")
        .arg(&config)
        .args(["--no-plots", "--out"])
        .arg(dir.path().join("est"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("note: nothing was written"), "{err}");
    assert!(err.contains("note: Φ had grown to max |Φ_ij| = "), "{err}");
    let rate = common::growth_rate_in(&err);
    assert!((0.75..0.9).contains(&rate), "rate {rate}: {err}");
    assert!(!dir.path().join("est").join("estimate.csv").exists());
}
