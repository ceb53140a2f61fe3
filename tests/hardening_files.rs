//! Issue 8, files written and read safely, tested with real faults: a child `gpebo` killed
//! with SIGKILL while it writes, two runs into one folder at once, a full device (`/dev/full`
//! and a small tmpfs), a planted symlink, a closed pipe, `/dev/zero` and a FIFO as input.
//!
//! `GPEBO_BIN` runs these tests against another build (e.g. the previous release) to see
//! them fail there.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> PathBuf {
    std::env::var_os("GPEBO_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_gpebo")))
}

fn gpebo(args: &[&str]) -> Command {
    let mut c = Command::new(bin());
    c.args(args);
    c
}

/// Runs with a time bound: a hang fails the test instead of blocking it.
fn run_bounded(mut c: Command, secs: u64) -> Output {
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = c.spawn().unwrap();
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if Instant::now() > end {
            let _ = child.kill();
            let _ = child.wait();
            panic!("gpebo did not finish within {secs} s: {c:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A model and two scenarios that differ (t_end 2 s and 3 s), from the `gpebo new` template.
fn project(dir: &Path) -> (PathBuf, PathBuf) {
    let o = gpebo(&["new", "m", "--dir", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let sc = std::fs::read_to_string(dir.join("m.scenario.toml")).unwrap();
    let a = dir.join("a.toml");
    let b = dir.join("b.toml");
    std::fs::write(&a, sc.replace("t_end = 20.0", "t_end = 2.0")).unwrap();
    std::fs::write(&b, sc.replace("t_end = 20.0", "t_end = 3.0")).unwrap();
    (a, b)
}

fn simulate(scenario: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = gpebo(&[
        "simulate",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    c.args(extra);
    c
}

/// The files of a folder, with the run-dependent wall time taken out of the summary.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut m = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let mut bytes = std::fs::read(e.path()).unwrap();
        if name == "summary.json" {
            let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap_or_default();
            if let Some(s) = v.get_mut("stats").and_then(|s| s.as_object_mut()) {
                s.remove("wall_time");
            }
            bytes = serde_json::to_vec(&v).unwrap();
        }
        m.insert(name, bytes);
    }
    m
}

/// Entries of `dir` other than the lock files.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && !n.ends_with(".gpebo-lock"))
        .collect()
}

/// Item 2: SIGKILL at many points of a `--force` run over an earlier one: the folder is
/// always exactly the old set or exactly the new one, never a mix, never a temporary file.
#[test]
fn a_killed_run_never_mixes_two_runs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = project(dir.path());
    let out = dir.path().join("out");
    let refb = dir.path().join("ref_b");
    assert!(simulate(&a, &out, &[]).output().unwrap().status.success());
    let start = Instant::now();
    assert!(simulate(&b, &refb, &[]).output().unwrap().status.success());
    let runtime = start.elapsed();
    let set_a = snapshot(&out);
    let set_b = snapshot(&refb);
    assert_ne!(set_a["simulation.csv"], set_b["simulation.csv"]);
    let mut saw = [0, 0];
    for k in 0..32 {
        let mut c = simulate(&b, &out, &["--force"]);
        c.stdout(Stdio::null()).stderr(Stdio::null());
        let mut child = c.spawn().unwrap();
        std::thread::sleep(runtime.mul_f64(0.2 + 1.2 * k as f64 / 32.0));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let now = snapshot(&out);
        if now == set_a {
            saw[0] += 1;
        } else if now == set_b {
            saw[1] += 1;
        } else {
            let mixed: Vec<_> = now
                .iter()
                .map(|(n, v)| {
                    let from = if set_a.get(n) == Some(v) {
                        "old"
                    } else if set_b.get(n) == Some(v) {
                        "new"
                    } else {
                        "neither"
                    };
                    format!("{n}: {from}")
                })
                .collect();
            panic!("kill {k}: the folder mixes runs: {mixed:?}");
        }
        // Back to the old set for the next kill.
        if now == set_b {
            assert!(simulate(&a, &out, &["--force"])
                .output()
                .unwrap()
                .status
                .success());
        }
    }
    eprintln!(
        "old set kept {} times, new set complete {} times",
        saw[0], saw[1]
    );
    // The next run removes what the killed ones left beside the folder.
    assert!(simulate(&a, &out, &["--force"])
        .output()
        .unwrap()
        .status
        .success());
    assert_eq!(leftovers(dir.path()), Vec::<String>::new());
}

/// Item 2: two runs into the same new folder at once: one writes, the other is refused; the
/// folder holds one complete run.
#[test]
fn two_runs_into_one_new_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = project(dir.path());
    let out = dir.path().join("out");
    let mut ca = simulate(&a, &out, &[]);
    let mut cb = simulate(&b, &out, &[]);
    for c in [&mut ca, &mut cb] {
        c.stdout(Stdio::null()).stderr(Stdio::piped());
    }
    let (pa, pb) = (ca.spawn().unwrap(), cb.spawn().unwrap());
    let (oa, ob) = (
        pa.wait_with_output().unwrap(),
        pb.wait_with_output().unwrap(),
    );
    let codes = [oa.status.code(), ob.status.code()];
    assert_eq!(
        codes.iter().filter(|c| **c == Some(0)).count(),
        1,
        "exactly one run may write: {codes:?}\n{}\n{}",
        text(&oa.stderr),
        text(&ob.stderr)
    );
    let loser = if codes[0] == Some(0) { &ob } else { &oa };
    assert_eq!(loser.status.code(), Some(2));
    let why = text(&loser.stderr);
    assert!(
        why.contains("another gpebo run") || why.contains("--force"),
        "{why}"
    );
    // The folder is one run: the summary's horizon matches the CSV's last time.
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("simulation.csv")).unwrap();
    let last_t: f64 = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(summary["t_end"].as_f64(), Some(last_t));
}

/// Item 2: `--force --no-plots` replaces the whole set: no old figure beside the new CSV.
#[test]
fn force_without_plots_leaves_no_old_figure() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = project(dir.path());
    let out = dir.path().join("out");
    assert!(simulate(&a, &out, &[]).output().unwrap().status.success());
    assert!(out.join("states.png").exists());
    let o = simulate(&b, &out, &["--force", "--no-plots"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let names: Vec<String> = snapshot(&out).into_keys().collect();
    assert_eq!(names, ["simulation.csv", "summary.json"]);
}

/// Item 2: an `--out` that is a file fails at once (exit 2), before any simulation.
#[test]
fn out_that_is_a_file_fails_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = project(dir.path());
    let f = dir.path().join("file");
    std::fs::write(&f, "keep").unwrap();
    let o = simulate(&a, &f, &[]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("not a folder"),
        "{}",
        text(&o.stderr)
    );
    assert!(o.stdout.is_empty(), "nothing was simulated");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep");
}

/// Item 1: symlinks planted at the temporary names gpebo used (`.NAME.tmp-PID`, for the
/// next few thousand process ids) do not redirect any write.
#[test]
fn planted_symlinks_at_temporary_names_are_not_followed() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let target = dir.path().join("t");
    std::fs::create_dir(&target).unwrap();
    let me = std::process::id();
    for pid in me..me + 3000 {
        for name in ["m.toml", "m.scenario.toml"] {
            let _ = std::os::unix::fs::symlink(&victim, target.join(format!(".{name}.tmp-{pid}")));
        }
    }
    let o = gpebo(&["new", "m", "--dir", target.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    assert!(std::fs::symlink_metadata(target.join("m.toml"))
        .unwrap()
        .is_file());
}

/// Item 3: a reader that goes away (`| head -1`): a quiet exit, no panic.
#[test]
fn a_closed_pipe_is_a_quiet_exit() {
    for args in [
        &["design", "pmsm"][..],
        &["completions", "zsh"],
        &["design", "maglev", "--format", "json"],
    ] {
        let mut c = gpebo(args);
        c.stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = c.spawn().unwrap();
        drop(child.stdout.take()); // the reader is gone before gpebo writes
        let o = child.wait_with_output().unwrap();
        let err = text(&o.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.is_empty(), "{args:?}: quiet, but said {err}");
    }
}

/// Item 3: a full device (`/dev/full`) is an error with exit code 1, no panic.
#[test]
fn a_full_stdout_is_an_error_with_exit_code_1() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = gpebo(&["design", "maglev", "--format", "json"])
        .stdout(full)
        .output()
        .unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("no space left"), "{err}");
}

/// Items 2 and 3: out of space (a 64 KiB... sized tmpfs) while `--force` replaces an earlier
/// run: an error with exit code 1, and the earlier run is intact. Needs `mount` (root);
/// skipped with a message elsewhere.
#[test]
fn out_of_space_keeps_the_earlier_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = project(dir.path());
    let probe = dir.path().join("probe");
    assert!(simulate(&a, &probe, &[]).output().unwrap().status.success());
    let size: u64 = snapshot(&probe).values().map(|v| v.len() as u64).sum();
    // Room for one run and a half: the second run cannot fit beside the first.
    let mnt = dir.path().join("small");
    let kib = size * 3 / 2 / 1024 + 16;
    let Some(_tmpfs) = common::small_tmpfs(&mnt, kib) else {
        return;
    };
    let out = mnt.join("out");
    let o = simulate(&a, &out, &[]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let before = snapshot(&out);
    let o = simulate(&b, &out, &["--force"]).output().unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no space left"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(snapshot(&out), before, "the earlier run is intact");
    assert_eq!(leftovers(&mnt), Vec::<String>::new());
}

/// Item 4: `/dev/zero` and a FIFO without writer as a model: an error, promptly, in
/// bounded memory.
#[test]
fn devices_and_fifos_as_input_do_not_hang_or_exhaust_memory() {
    let o = run_bounded(gpebo(&["design", "/dev/zero"]), 30);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("larger than the limit"),
        "{}",
        text(&o.stderr)
    );

    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let o = run_bounded(gpebo(&["design", fifo.to_str().unwrap()]), 30);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    // A scenario naming the FIFO as its model.
    let sc = dir.path().join("s.toml");
    std::fs::write(&sc, "model = \"fifo\"\n").unwrap();
    let o = run_bounded(
        gpebo(&[
            "simulate",
            sc.to_str().unwrap(),
            "--out",
            dir.path().join("o").to_str().unwrap(),
        ]),
        30,
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
}

/// Item 4: a pipe with a writer (`gpebo design <(cat model.toml)`) is read as a file.
#[test]
fn a_pipe_with_a_writer_is_read() {
    let o = run_bounded(
        {
            let mut c = Command::new("bash");
            c.arg("-c").arg(format!(
                "{} design <(cat models/maglev.toml) --quiet",
                bin().display()
            ));
            c
        },
        60,
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
}

/// Results are written with the mode `File::create` gives (0666 less the umask), not the
/// private 0600 of a temporary file: a colleague or a web server must be able to read them.
#[cfg(unix)]
#[test]
fn results_are_as_readable_as_any_new_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = project(dir.path());
    let out = dir.path().join("out");
    assert!(simulate(&a, &out, &["--no-plots"])
        .output()
        .unwrap()
        .status
        .success());
    let plain = dir.path().join("plain");
    std::fs::File::create(&plain).unwrap();
    let want = std::fs::metadata(&plain).unwrap().permissions().mode() & 0o777;
    for name in ["simulation.csv", "summary.json"] {
        let mode = std::fs::metadata(out.join(name))
            .unwrap()
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, want, "{name}: {mode:o}, a new file gets {want:o}");
    }
}
