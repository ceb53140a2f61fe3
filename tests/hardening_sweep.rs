//! `gpebo sweep`, `compare` and `merge` under real faults, as `tests/hardening_files.rs`
//! does for `simulate`: a child killed with SIGKILL while it runs and writes, two runs into
//! one folder at once, and a full device (a small tmpfs; needs root, skipped elsewhere).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

fn gpebo(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gpebo"));
    c.args(args);
    c
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The robot comparison scenario shortened to 0.3 s (its model by an absolute path).
fn robot(dir: &Path) -> PathBuf {
    let sc = dir.join("robot.toml");
    let model = std::fs::canonicalize("models/prismatic_robot.toml").unwrap();
    let t = std::fs::read_to_string("scenarios/prismatic_robot_compare.toml")
        .unwrap()
        .replacen("t_end = 10.0", "t_end = 0.3", 1)
        .replacen(
            "model = \"../models/prismatic_robot.toml\"",
            &format!("model = \"{}\"", model.display()),
            1,
        );
    std::fs::write(&sc, t).unwrap();
    sc
}

fn sweep(sc: &Path, out: &Path, runs: usize, extra: &[&str]) -> Command {
    let runs = runs.to_string();
    let mut c = gpebo(&[
        "sweep",
        sc.to_str().unwrap(),
        "--runs",
        &runs,
        "--vary",
        "x0_hat=ball(1)",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    c.args(extra);
    c
}

/// What a sweep folder holds: its file names, and the number of runs `runs.csv` and
/// `sweep.json` each say (they must agree for a folder that is one sweep).
fn contents(dir: &Path) -> (Vec<String>, usize, u64) {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let rows = std::fs::read_to_string(dir.join("runs.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("sweep.json")).unwrap()).unwrap();
    (names, rows, json["summary"]["runs"].as_u64().unwrap())
}

/// Hidden entries beside the outputs other than the lock files (temporary folders left).
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && !n.ends_with(".gpebo-lock"))
        .collect()
}

/// SIGKILL at many points of a `--force` sweep over an earlier one: the folder is always
/// the old sweep byte for byte or a complete new one (its rows and summary agree), never a
/// mix and never a temporary file once the next run has cleaned up.
#[test]
fn a_killed_sweep_never_mixes_two_sweeps() {
    let dir = tempfile::tempdir().unwrap();
    let sc = robot(dir.path());
    let out = dir.path().join("out");
    assert!(sweep(&sc, &out, 20, &[]).output().unwrap().status.success());
    let snapshot = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let mut old = snapshot(&out);
    let (old_names, _, _) = contents(&out);
    let start = Instant::now();
    let probe = dir.path().join("probe");
    assert!(sweep(&sc, &probe, 400, &[])
        .output()
        .unwrap()
        .status
        .success());
    let runtime = start.elapsed();
    let mut saw = [0, 0];
    for k in 0..12 {
        let mut c = sweep(&sc, &out, 400, &["--force"]);
        c.stdout(Stdio::null()).stderr(Stdio::null());
        let mut child = c.spawn().unwrap();
        std::thread::sleep(runtime.mul_f64(0.1 + 1.1 * k as f64 / 12.0));
        let _ = child.kill();
        let _ = child.wait();
        let (names, rows, runs) = contents(&out);
        let same_as_old = names == old_names
            && old
                .iter()
                .all(|(n, b)| std::fs::read(out.join(n)).unwrap() == *b);
        if same_as_old {
            saw[0] += 1;
        } else {
            assert_eq!(
                (rows, runs),
                (400, 400),
                "kill {k}: the folder is neither the old sweep nor a complete new one: {names:?}"
            );
            saw[1] += 1;
            // Back to the old sweep for the next kill.
            assert!(sweep(&sc, &out, 20, &["--force"])
                .output()
                .unwrap()
                .status
                .success());
            let (_, rows, _) = contents(&out);
            assert_eq!(rows, 20);
            // The restored sweep is the reference now (its summary's wall time differs).
            old = snapshot(&out);
        }
    }
    eprintln!(
        "old sweep kept {} times, new sweep complete {} times",
        saw[0], saw[1]
    );
    assert!(sweep(&sc, &out, 20, &["--force"])
        .output()
        .unwrap()
        .status
        .success());
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

/// Two sweeps, and two comparisons, into the same new folder at once: one writes, the other
/// is refused (exit 2) and the folder is one complete result.
#[test]
fn two_sweeps_into_one_new_folder() {
    let dir = tempfile::tempdir().unwrap();
    let sc = robot(dir.path());
    let out = dir.path().join("out");
    let mut a = sweep(&sc, &out, 60, &[]);
    let mut b = sweep(&sc, &out, 90, &[]);
    for c in [&mut a, &mut b] {
        c.stdout(Stdio::null()).stderr(Stdio::piped());
    }
    let (pa, pb) = (a.spawn().unwrap(), b.spawn().unwrap());
    let (oa, ob) = (
        pa.wait_with_output().unwrap(),
        pb.wait_with_output().unwrap(),
    );
    let codes = [oa.status.code(), ob.status.code()];
    assert_eq!(
        codes.iter().filter(|c| **c == Some(0)).count(),
        1,
        "exactly one sweep may write: {codes:?}\n{}\n{}",
        text(&oa.stderr),
        text(&ob.stderr)
    );
    let (winner_runs, loser) = if codes[0] == Some(0) {
        (60, &ob)
    } else {
        (90, &oa)
    };
    assert_eq!(loser.status.code(), Some(2), "{}", text(&loser.stderr));
    let (_, rows, runs) = contents(&out);
    assert_eq!((rows, runs as usize), (winner_runs, winner_runs));

    let cmp = dir.path().join("cmp");
    let compare = |runs: &str| {
        let mut c = gpebo(&[
            "compare",
            sc.to_str().unwrap(),
            "--with",
            "gpebo,ekf",
            "--runs",
            runs,
            "--vary",
            "x0_hat=ball(1)",
            "--out",
            cmp.to_str().unwrap(),
        ]);
        c.stdout(Stdio::null()).stderr(Stdio::piped());
        c.spawn().unwrap()
    };
    let (pa, pb) = (compare("30"), compare("40"));
    let (oa, ob) = (
        pa.wait_with_output().unwrap(),
        pb.wait_with_output().unwrap(),
    );
    let codes = [oa.status.code(), ob.status.code()];
    assert_eq!(
        codes.iter().filter(|c| **c == Some(0)).count(),
        1,
        "exactly one comparison may write: {codes:?}\n{}\n{}",
        text(&oa.stderr),
        text(&ob.stderr)
    );
    let winner = if codes[0] == Some(0) { 30 } else { 40 };
    for obs in ["gpebo", "ekf"] {
        let rows = std::fs::read_to_string(cmp.join(format!("runs-{obs}.csv")))
            .unwrap()
            .lines()
            .count()
            - 1;
        assert_eq!(rows, winner, "runs-{obs}.csv is not the winner's");
    }
}

/// A merge into a folder that holds a result is refused without `--force` and leaves it
/// as it was; shards written into a tmpfs too small for a second copy: the sweep that does
/// not fit fails with "no space left" (exit 1), the earlier one intact.
#[test]
fn merge_refuses_to_overwrite_and_a_full_device_keeps_the_earlier_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let sc = robot(dir.path());
    let (s1, s2, m) = (
        dir.path().join("s1"),
        dir.path().join("s2"),
        dir.path().join("m"),
    );
    assert!(sweep(&sc, &s1, 10, &["--shard", "0/2"])
        .output()
        .unwrap()
        .status
        .success());
    assert!(sweep(&sc, &s2, 10, &["--shard", "1/2"])
        .output()
        .unwrap()
        .status
        .success());
    let merge = |force: bool| {
        let mut c = gpebo(&[
            "merge",
            s1.to_str().unwrap(),
            s2.to_str().unwrap(),
            "--out",
            m.to_str().unwrap(),
        ]);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    assert!(merge(false).status.success());
    let before = std::fs::read(m.join("runs.csv")).unwrap();
    let o = merge(false);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("--force"), "{}", text(&o.stderr));
    assert_eq!(std::fs::read(m.join("runs.csv")).unwrap(), before);
    assert!(merge(true).status.success());

    let size: u64 = std::fs::read_dir(&s1)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    let mnt = dir.path().join("small");
    // Room for the small sweep and a little: a sweep ten times its size does not fit.
    let kib = size * 3 / 2 / 1024 + 16;
    let Some(_tmpfs) = common::small_tmpfs(&mnt, kib) else {
        return;
    };
    let out = mnt.join("out");
    let o = sweep(&sc, &out, 5, &["--shard", "0/2"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let before: Vec<u8> = std::fs::read(out.join("runs.csv")).unwrap();
    let o = sweep(&sc, &out, 400, &["--force"]).output().unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no space left"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(std::fs::read(out.join("runs.csv")).unwrap(), before);
    assert_eq!(leftovers(&mnt), Vec::<String>::new());
}
