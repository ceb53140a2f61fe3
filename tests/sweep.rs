//! Sweeps (`gpebo::sweep`, `gpebo sweep`, `gpebo compare`): draws that depend only on the seed
//! and the run index (the same rows on 1 or 2 threads, and from shards), failed runs counted
//! as rows, bad specifications refused with the reason.

mod common;

use assert_cmd::Command;
use gpebo::simulation::{ObserverKind, Scenario, ScenarioFile};
use gpebo::sweep::{self, Shard, SweepConfig, SweepSummary, Vary};
use std::path::Path;
use std::sync::Arc;

fn robot_compare(t_end: &str) -> Scenario {
    let text = std::fs::read_to_string("scenarios/prismatic_robot_compare.toml")
        .unwrap()
        .replacen("t_end = 10.0", &format!("t_end = {t_end}"), 1);
    let file = ScenarioFile::parse(
        "prismatic_robot_compare.toml",
        Arc::new(text),
        Some(Path::new("scenarios")),
    )
    .unwrap();
    match Scenario::resolve(file) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

fn names(sc: &Scenario) -> (Vec<&str>, Vec<&str>) {
    let m = sc.model();
    (
        m.states.iter().map(|s| m.name_of(*s)).collect(),
        m.parameters.iter().map(|(s, _)| m.name_of(*s)).collect(),
    )
}

#[test]
fn the_rows_do_not_depend_on_threads_or_shards() {
    let sc = robot_compare("0.5");
    let (st, pa) = names(&sc);
    let vary = vec![
        Vary::parse("x0_hat=ball(0.5|5)", &st, &pa).unwrap(),
        Vary::parse("a=uniform(0.9,1.1)", &st, &pa).unwrap(),
    ];
    let cfg = SweepConfig {
        seed: 7,
        vary: vary.clone(),
        ..SweepConfig::new(6)
    };
    let one = sweep::sweep(&sc, &cfg, Some(1), &|_| {}).unwrap();
    let two = sweep::sweep(&sc, &cfg, Some(2), &|_| {}).unwrap();
    let csv1 = sweep::csv(&st, &vary, &one);
    assert_eq!(csv1, sweep::csv(&st, &vary, &two));
    assert_eq!(one.len(), 6);
    // Shards: each run once, the same rows.
    let mut rows: Vec<String> = Vec::new();
    for i in 0..3 {
        let c = SweepConfig {
            shard: Some(Shard { index: i, count: 3 }),
            ..cfg.clone()
        };
        let part = sweep::sweep(&sc, &c, Some(2), &|_| {}).unwrap();
        assert_eq!(part.len(), 2);
        assert!(part.iter().all(|r| r.draw.run % 3 == i));
        rows.extend(
            sweep::csv(&st, &vary, &part)
                .lines()
                .skip(1)
                .map(String::from),
        );
    }
    rows.sort_by_key(|r| r.split(',').next().unwrap().parse::<usize>().unwrap());
    let whole: Vec<&str> = csv1.lines().skip(1).collect();
    assert_eq!(rows, whole);
    // Another seed, other draws; the level cycles with the run index.
    let other = sweep::sweep(
        &sc,
        &SweepConfig {
            seed: 8,
            ..cfg.clone()
        },
        Some(2),
        &|_| {},
    )
    .unwrap();
    assert_ne!(other[0].draw.x0_hat, one[0].draw.x0_hat);
    assert_eq!(
        one.iter().map(|r| r.draw.levels[0]).collect::<Vec<_>>(),
        [0, 1, 0, 1, 0, 1]
    );
    // The drawn plant parameter reached the plant: the run differs from the same draw
    // without it.
    let no_param = SweepConfig {
        vary: vec![vary[0].clone()],
        ..cfg.clone()
    };
    let np = sweep::run_one(&sc, &no_param, 0);
    assert!(one[0].draw.parameters[0].1 != 1.0);
    assert_ne!(np.final_error, one[0].final_error);
}

#[test]
fn draws_follow_their_distributions() {
    let x0 = [1.0, -2.0, 0.0];
    let base = [0.0; 3];
    let st = ["x1", "x2", "x3"];
    let pa = ["k"];
    let ball = Vary::parse("x0_hat=ball(2)", &st, &pa).unwrap();
    let boxed = Vary::parse("x0_hat=box(-1,3)", &st, &pa).unwrap();
    let rel = Vary::parse("x0_hat=rel(0.5)", &st, &pa).unwrap();
    let one = Vary::parse("x2_hat=uniform(10,11)", &st, &pa).unwrap();
    for k in 0..200 {
        let d = sweep::draw(std::slice::from_ref(&ball), 3, k, &x0, &base);
        let r: f64 = d
            .x0_hat
            .iter()
            .zip(&x0)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>();
        assert!(r.sqrt() <= 2.0 + 1e-12);
        let d = sweep::draw(std::slice::from_ref(&boxed), 3, k, &x0, &base);
        assert!(d
            .x0_hat
            .iter()
            .zip(&x0)
            .all(|(a, b)| (-1.0..3.0).contains(&(a - b))));
        let d = sweep::draw(std::slice::from_ref(&rel), 3, k, &x0, &base);
        assert!(d.x0_hat[0] == 0.5 || d.x0_hat[0] == 1.5);
        assert!(d.x0_hat[1] == -1.0 || d.x0_hat[1] == -3.0);
        let d = sweep::draw(std::slice::from_ref(&one), 3, k, &x0, &base);
        assert_eq!(
            (d.x0_hat[0], d.x0_hat[2]),
            (0.0, 0.0),
            "the others as given"
        );
        assert!((8.0..9.0).contains(&d.x0_hat[1]));
    }
    // A ball fills its volume: about 1/8 of the draws inside half the radius in 3-D.
    let inside = (0..4000)
        .filter(|&k| {
            let d = sweep::draw(std::slice::from_ref(&ball), 3, k, &x0, &base);
            d.x0_hat
                .iter()
                .zip(&x0)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
                < 1.0
        })
        .count();
    assert!((400..600).contains(&inside), "{inside}");
}

#[test]
fn bad_specifications_say_why() {
    let st = ["x1", "x2"];
    let pa = ["R"];
    let e = |s: &str| Vary::parse(s, &st, &pa).unwrap_err().to_string();
    assert!(e("y=ball(1)").contains(
        "unknown target `y`: use x0_hat, a state's estimate (x1_hat, x2_hat) or a parameter (R)"
    ));
    assert!(e("x0_hat=box(2,1)").contains("empty range: lo = 2 is not below hi = 1"));
    assert!(e("x0_hat=ball(-1)").contains("a size cannot be negative"));
    assert!(e("x0_hat=gauss(1)").contains("unknown distribution `gauss`"));
    assert!(e("x0_hat=uniform(0,1)").contains("x0_hat takes ball(r), box(lo,hi) or rel(r)"));
    assert!(e("R=ball(1)").contains("takes uniform(lo,hi)"));
    assert!(e("x1_hat=uniform(0)").contains("takes two numbers lo,hi"));
    assert!(e("x0_hat").contains("expected TARGET=DISTRIBUTION"));
    assert!(
        e("x0_hat=ball(nan)").contains("not finite")
            || e("x0_hat=ball(nan)").contains("not a number")
    );
    assert_eq!(
        Shard::parse("3/2").unwrap_err(),
        "--shard `3/2`: shard 3 of 2 does not exist (shards are 0 to 1)"
    );
    assert!(Shard::parse("0/0").unwrap_err().contains("at least 1"));
    assert!(Shard::parse("a/2")
        .unwrap_err()
        .contains("not a whole number"));
}

#[test]
fn failed_runs_are_rows_with_their_reason() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("fast.toml"),
        "name = \"fast decay\"\nstates = [\"x1\"]\noutputs = [\"y\"]\n[parameters]\nk = 1000.0\n[dynamics]\nx1 = '-k*x1'\n[output]\ny = 'x1'\n",
    )
    .unwrap();
    // k·dt = 10: RK4 is unstable, the UKF's flow blows up in every run at once; with
    // k = 1 (drawn for half of the runs... here for the plant only) nothing changes for
    // the filter, which keeps the model's k.
    let text = "model = \"fast.toml\"\n[plant]\nx0 = [0.0]\n[observer]\nkind = \"ukf\"\nx0_hat = [1.0]\nP0 = 1.0\nQ = 0.0\nR = 1.0\n[simulation]\nt_end = 1.0\nsample = 0.1\nmethod = \"rk4\"\ndt = 0.01\n";
    let file =
        ScenarioFile::parse("fast_sc.toml", Arc::new(text.into()), Some(dir.path())).unwrap();
    let sc = match Scenario::resolve(file) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let cfg = SweepConfig::new(4);
    let runs = sweep::sweep(&sc, &cfg, Some(2), &|_| {}).unwrap();
    assert_eq!(runs.len(), 4);
    let s = SweepSummary::of(ObserverKind::Ukf, &runs, &[]);
    assert_eq!((s.failed, s.converged, s.not_converged), (4, 0, 0));
    assert_eq!(s.fraction_failed, 1.0);
    for r in &runs {
        assert!(r
            .failure
            .as_ref()
            .unwrap()
            .contains("x1_hat (the UKF's estimate)"));
        assert_eq!(r.failure_time, Some(0.01));
    }
    let csv = sweep::csv(&["x1"], &[], &runs);
    assert_eq!(csv.lines().count(), 5);
    assert!(csv.lines().nth(1).unwrap().contains("at t = 0.01"));
}

/// A GPEBO run that fails because W is constant and unstable (the double-well Duffing
/// oscillator: Φ = e^{Wt}, rate 0.861) says so in its row; a UKF run of the same loop, which
/// has no Φ, does not.
#[test]
fn a_run_failed_by_the_growth_of_phi_says_so() {
    let dir = tempfile::tempdir().unwrap();
    common::write_duffing(dir.path());
    let text = |kind: &str| {
        format!(
            "model = \"duffing.toml\"\n[plant]\nx0 = [1.0, 0.0]\n[observer]\nkind = \"{kind}\"\n\
             x0_hat = [0.0, 0.0]\nP0 = 1.0\nQ = 1e-6\nR = 1e-4\n\
             [estimator]\nkind = \"ls+drem\"\ngamma = 10.0\nchi0 = 1.0\nf0 = 1.0\nk = 10.0\n\
             eta0 = 0.0\ngamma_i = 100.0\n[controller]\nu = 'sin(t) + 0.5*sin(2.3*t)'\n\
             [simulation]\nt_end = 40.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n"
        )
    };
    let resolve = |kind: &str| {
        let file = ScenarioFile::parse("d.toml", Arc::new(text(kind)), Some(dir.path())).unwrap();
        match Scenario::resolve(file) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        }
    };
    let cfg = SweepConfig::new(1);
    let runs = sweep::sweep(&resolve("gpebo"), &cfg, Some(1), &|_| {}).unwrap();
    let why = runs[0].failure.as_deref().expect("the GPEBO run fails");
    assert!(why.contains("; Φ had grown to "), "{why}");
    assert!(why.ends_with("W(y, u) not stable (D5)"), "{why}");
    let runs = sweep::sweep(&resolve("ukf"), &cfg, Some(1), &|_| {}).unwrap();
    assert!(
        !runs[0].failure.as_deref().unwrap_or("").contains("Φ"),
        "{:?}",
        runs[0].failure
    );
}

/// The robot comparison scenario shortened to 0.3 s, written into `dir` (its model by an
/// absolute path).
fn short_robot_file(dir: &Path) -> std::path::PathBuf {
    let sc = dir.join("robot.toml");
    let text = std::fs::read_to_string("scenarios/prismatic_robot_compare.toml")
        .unwrap()
        .replacen("t_end = 10.0", "t_end = 0.3", 1)
        .replacen(
            "model = \"../models/prismatic_robot.toml\"",
            &format!(
                "model = \"{}\"",
                std::fs::canonicalize("models/prismatic_robot.toml")
                    .unwrap()
                    .display()
            ),
            1,
        );
    std::fs::write(&sc, text).unwrap();
    sc
}

fn gpebo() -> Command {
    Command::cargo_bin("gpebo").unwrap()
}

#[test]
fn the_commands_write_their_files_and_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let sc = short_robot_file(dir.path());
    let out = dir.path().join("s");
    let o = gpebo()
        .args([
            "sweep",
            sc.to_str().unwrap(),
            "--runs",
            "3",
            "--vary",
            "x0_hat=ball(1)",
            "--threads",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(json["summary"]["runs"], 3);
    assert_eq!(json["vary"][0], "x0_hat=ball(1)");
    // The figures, the final-vs-initial scatter among them, written whole.
    for f in ["convergence_ecdf", "final_vs_initial"] {
        let png = std::fs::read(out.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND", "{f}");
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(svg.trim_end().ends_with("</svg>"), "{f}");
    }
    let svg = std::fs::read_to_string(out.join("final_vs_initial.svg")).unwrap();
    assert!(svg.contains("GPEBO: reached the end (3)"), "{svg}");
    // compare: one file per observer, the same draws in each.
    let cmp = dir.path().join("c");
    let o = gpebo()
        .args([
            "compare",
            sc.to_str().unwrap(),
            "--with",
            "gpebo,ekf",
            "--runs",
            "2",
            "--vary",
            "x0_hat=ball(1)",
            "--out",
            cmp.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("gpebo") && text.contains("ekf"), "{text}");
    let draws = |f: &str| -> Vec<String> {
        std::fs::read_to_string(cmp.join(f))
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(6).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(draws("runs-gpebo.csv"), draws("runs-ekf.csv"));
    // One scatter, one colour per observer.
    let svg = std::fs::read_to_string(cmp.join("final_vs_initial.svg")).unwrap();
    assert!(
        svg.contains("GPEBO: reached the end (2)") && svg.contains("EKF: reached the end (2)"),
        "{svg}"
    );
    // Usage errors: exit 2 with the reason, nothing written.
    for (args, msg) in [
        (vec!["--runs", "0"], "--runs must be at least 1"),
        (
            vec!["--runs", "2", "--vary", "x0_hat=box(1,1)"],
            "empty range",
        ),
        (
            vec!["--runs", "2", "--vary", "speed=ball(1)"],
            "unknown target `speed`",
        ),
        (
            vec!["--runs", "2", "--shard", "3/2"],
            "shard 3 of 2 does not exist",
        ),
    ] {
        let bad = dir.path().join("bad");
        let o = gpebo()
            .arg("sweep")
            .arg(&sc)
            .args(&args)
            .args(["--out", bad.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(msg),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!bad.exists());
    }
    let o = gpebo()
        .args([
            "compare",
            sc.to_str().unwrap(),
            "--with",
            "gpebo,kf",
            "--runs",
            "2",
            "--out",
            dir.path().join("bad2").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown observer `kf`"));
}

#[test]
fn merged_shards_are_the_unsharded_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let sc = short_robot_file(dir.path());
    let run = |extra: &[&str], out: &str| {
        let o = gpebo()
            .arg("sweep")
            .arg(&sc)
            .args([
                "--runs",
                "7",
                "--vary",
                "x0_hat=ball(0.5|5)",
                "--vary",
                "a=uniform(0.9,1.1)",
                "--no-plots",
            ])
            .args(extra)
            .args(["--out", dir.path().join(out).to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&[], "whole");
    run(&["--shard", "0/3"], "s0");
    run(&["--shard", "1/3"], "s1");
    run(&["--shard", "2/3", "--threads", "1"], "s2");
    let p = |d: &str| dir.path().join(d).to_str().unwrap().to_string();
    let merge = |dirs: &[&str], out: &str| {
        gpebo()
            .arg("merge")
            .args(dirs.iter().map(|d| p(d)))
            .args(["--no-plots", "--out", &p(out)])
            .output()
            .unwrap()
    };
    // Any order of the shards.
    let o = merge(&["s2", "s0", "s1"], "merged");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole = std::fs::read(dir.path().join("whole/runs.csv")).unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("merged/runs.csv")).unwrap(),
        whole
    );
    let js = |d: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(d).join("sweep.json")).unwrap(),
        )
        .unwrap()
    };
    let (a, b) = (js("whole"), js("merged"));
    for k in [
        "runs",
        "converged",
        "failed",
        "t_1pct_median",
        "by_level",
        "total_steps",
    ] {
        assert_eq!(a["summary"][k], b["summary"][k], "{k}");
    }
    assert!(b["shard"].is_null());
    // Merged with figures: the scatter is drawn from the rows read back.
    let o = gpebo()
        .arg("merge")
        .args(["s0", "s1", "s2"].iter().map(|d| p(d)))
        .args(["--out", &p("merged_figs")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(dir.path().join("merged_figs/final_vs_initial.svg")).unwrap();
    assert!(svg.contains("GPEBO: "), "{svg}");
    assert_eq!(
        std::fs::read(dir.path().join("merged_figs/runs.csv")).unwrap(),
        whole
    );
    // A missing shard, a shard twice, shards of another sweep: exit 2, nothing written.
    let o = merge(&["s0", "s2"], "bad1");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("2 of 7 runs are missing (runs 1, 4)"));
    let o = merge(&["s0", "s0", "s1", "s2"], "bad2");
    assert!(String::from_utf8_lossy(&o.stderr).contains("run 0 is in"));
    run(&["--shard", "1/3", "--seed", "9"], "other");
    let o = merge(&["s0", "other", "s2"], "bad3");
    assert!(String::from_utf8_lossy(&o.stderr).contains("are not shards of one sweep: `seed`"));
    for d in ["bad1", "bad2", "bad3"] {
        assert!(!dir.path().join(d).exists());
    }
}

#[test]
fn the_scenario_s_sweep_table_is_the_default_and_checked_where_written() {
    let sc = robot_compare("0.3");
    assert_eq!(sc.sweep.len(), 1);
    assert_eq!(sc.sweep[0].text, "x0_hat=ball(0.1|1|10|100)");
    let text = std::fs::read_to_string("scenarios/prismatic_robot_compare.toml")
        .unwrap()
        .replacen("x0_hat=ball(0.1|1|10|100)", "x0_hat=ball(0.1|1|-10)", 1);
    let file = ScenarioFile::parse(
        "robot_compare.toml",
        Arc::new(text.clone()),
        Some(Path::new("scenarios")),
    )
    .unwrap();
    let e = match Scenario::resolve(file) {
        Ok(_) => panic!("resolved"),
        Err(gpebo::simulation::SetupError::Input(e)) => e,
        Err(e) => panic!("{e}"),
    };
    assert!(
        e.message
            .contains("[sweep] vary: a size cannot be negative, got -10"),
        "{}",
        e.message
    );
    let line = text
        .lines()
        .position(|l| l.contains("ball(0.1|1|-10)"))
        .unwrap()
        + 1;
    assert_eq!(e.line, line);
    assert!(e.column > 1);
}

#[test]
fn kept_trajectories_are_the_runs_themselves() {
    let sc = robot_compare("0.2");
    let (st, pa) = names(&sc);
    let cfg = SweepConfig {
        vary: vec![Vary::parse("x0_hat=ball(1)", &st, &pa).unwrap()],
        keep_trajectories: true,
        ..SweepConfig::new(3)
    };
    let runs = sweep::sweep(&sc, &cfg, Some(2), &|_| {}).unwrap();
    // Run 2 again by hand from its draw: the same samples.
    let d = &runs[2].draw;
    let mut again = sc.with_x0_hat(&d.x0_hat).unwrap();
    again.noise.1 = d.noise_seed;
    let mut rec = gpebo::simulation::Recorder::default();
    let (_, r) = gpebo::simulation::run(&again, &mut [&mut rec]);
    assert!(r.is_ok());
    assert_eq!(runs[2].trajectory.as_ref().unwrap(), &rec);
    let csv = sweep::trajectories_csv(sc.columns().names(), &runs);
    let rows_per_run = rec.rows();
    assert_eq!(csv.lines().count(), 1 + 3 * rows_per_run);
    assert!(csv.starts_with("run,t,x1,"));
    assert!(csv
        .lines()
        .nth(1 + 2 * rows_per_run)
        .unwrap()
        .starts_with("2,0,"));
    // Off by default: nothing kept.
    let plain = sweep::run_one(&sc, &SweepConfig::new(3), 0);
    assert!(plain.trajectory.is_none());
}

#[test]
fn the_tracker_times_the_last_entry_below_each_threshold() {
    use gpebo::simulation::Monitor;
    let sc = robot_compare("0.3");
    let cols = sc.columns();
    // Error of x3 only (state index 2) against an initial error of 2: above 1 % (0.02) until
    // t = 0.3, below it from t = 0.4 with a bounce above at t = 0.6, below 0.1 % from t = 0.9.
    let errors = [
        (0.0, 2.0),
        (0.3, 0.05),
        (0.4, 0.01),
        (0.5, 0.01),
        (0.6, 0.03),
        (0.7, 0.01),
        (0.9, 0.001),
        (1.0, 0.0005),
    ];
    let mut tr = sweep::ErrorTracker::new(&cols, &[2], 2, 2.0);
    let mut row = vec![0.0; cols.len()];
    for (t, e) in errors {
        row[cols.x_err(2)] = e;
        row[cols.u(1)] = -7.0 * t;
        tr.sample(t, &row);
    }
    assert_eq!(tr.t_1pct(), Some(0.7));
    assert_eq!(tr.t_01pct(), Some(0.9));
    assert_eq!(tr.last(), 0.0005);
    assert_eq!(tr.max_abs_u(), 7.0);
}
