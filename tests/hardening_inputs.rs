//! Issue 8, inputs read safely, work bounded, and the messages a newcomer gets: each test
//! is one observation of the issue on the previous release. `GPEBO_BIN` runs them against
//! another build.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> PathBuf {
    std::env::var_os("GPEBO_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_gpebo")))
}

/// Runs gpebo in `dir` with a time bound (a hang or a day-long run fails the test).
fn run_in(dir: &Path, args: &[&str], secs: u64) -> Output {
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = c.spawn().unwrap();
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if Instant::now() > end {
            let _ = child.kill();
            let _ = child.wait();
            panic!("gpebo {args:?} did not finish within {secs} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run(args: &[&str]) -> Output {
    run_in(Path::new("."), args, 120)
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

/// A model: `x1' = x2`, `x2' = DYN`, `y = x1`, with the given state names.
fn model(name: &str, states: &str, x2: &str) -> String {
    format!(
        "name = \"{name}\"\nstates = [{states}]\ninputs = [\"u\"]\noutputs = [\"y\"]\n[dynamics]\nx1 = 'x2'\nx2 = '{x2}'\n[output]\ny = 'x1'\n"
    )
}

/// A scenario for a two-state model.
fn scenario(model: &str, sim: &str) -> String {
    format!(
        "model = \"{model}\"\n[plant]\nx0 = [1.0, 0.0]\n[observer]\nxi0 = [0.0, 0.0]\n[estimator]\nkind = \"gradient\"\ngamma = 1.0\neta0 = 0.0\n[controller]\nu = '0'\n[simulation]\n{sim}\n"
    )
}

/// A linear chain of `n` states, `y = x1`.
fn chain(n: usize) -> String {
    let st: Vec<String> = (1..=n).map(|i| format!("\"x{i}\"")).collect();
    let mut s = format!(
        "name = \"chain\"\nstates = [{}]\ninputs = [\"u\"]\noutputs = [\"y\"]\n[dynamics]\n",
        st.join(", ")
    );
    for i in 1..n {
        s.push_str(&format!("x{i} = 'x{}'\n", i + 1));
    }
    s.push_str(&format!("x{n} = '-x1 + u'\n[output]\ny = 'x1'\n"));
    s
}

/// Item 5: a scenario naming a file that is not a model shows its path, not its lines.
#[test]
fn a_file_that_is_not_a_model_is_not_echoed() {
    let dir = tempfile::tempdir().unwrap();
    let secret = write(
        dir.path(),
        "shadow",
        "root:$6$SECRETHASH$abc:19000:0:99999:7:::\ndaemon:*:19000:0:99999:7:::\n",
    );
    let sim = "t_end = 1.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2";
    let sc = write(dir.path(), "s.toml", &scenario(&secret, sim));
    let o = run(&[
        "simulate",
        &sc,
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!err(&o).contains("SECRETHASH"), "{}", err(&o));
    assert!(err(&o).contains("not a model file"), "{}", err(&o));
    // The environment of the process, through /proc.
    let sc = write(dir.path(), "env.toml", &scenario("/proc/self/environ", sim));
    let o = Command::new(bin())
        .args([
            "simulate",
            &sc,
            "--out",
            dir.path().join("o").to_str().unwrap(),
        ])
        .env("GPEBO_TEST_SECRET", "SECRETENV")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(!err(&o).contains("SECRETENV"), "{}", err(&o));
}

/// Item 6: a scenario's model path is relative to the scenario file, never to the current
/// directory.
#[test]
fn a_scenario_model_path_does_not_fall_back_to_the_current_directory() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    write(
        dir.path(),
        "m.toml",
        &model("cwd model", "\"x1\", \"x2\"", "-x1 + u"),
    );
    write(
        &dir.path().join("sub"),
        "s.toml",
        &scenario(
            "m.toml",
            "t_end = 1.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2",
        ),
    );
    let o = run_in(dir.path(), &["simulate", "sub/s.toml", "--out", "o"], 60);
    assert_eq!(o.status.code(), Some(2), "{}{}", out(&o), err(&o));
    assert!(err(&o).contains("sub/m.toml"), "{}", err(&o));
    assert!(!dir.path().join("o").exists());
}

/// Item 7: a rejected 1 MB line is shown as a window around the error.
#[test]
fn a_long_line_is_cut_around_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let long = "x1 + ".repeat(180_000);
    let m = write(
        dir.path(),
        "m.toml",
        &model("long", "\"x1\", \"x2\"", &format!("{long}u")),
    );
    let o = run(&["design", &m]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).len() < 4000, "{} bytes on stderr", err(&o).len());
    assert!(err(&o).contains("m.toml:"), "{}", err(&o));
    // A TOML error far into a long line keeps its true line and column.
    let garbage = format!(
        "name = \"g\"\nstates = [\"x1\"]\nx = [{}!]\n",
        "1, ".repeat(300_000)
    );
    let g = write(dir.path(), "g.toml", &garbage);
    let o = run(&["design", &g]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).len() < 4000, "{} bytes on stderr", err(&o).len());
    assert!(err(&o).contains("g.toml:3:900006"), "{}", err(&o));
}

/// Item 8: names that gpebo generates are refused at load, with the place.
#[test]
fn generated_names_are_reserved() {
    let dir = tempfile::tempdir().unwrap();
    for (states, outputs, what) in [
        ("\"t\", \"x2\"", "\"y\"", "time"),
        ("\"x1\", \"x1_hat\"", "\"y\"", "_hat"),
        ("\"x1\", \"x1_err\"", "\"y\"", "_err"),
        ("\"x1\", \"x2\"", "\"theta1_hat\"", "_hat"),
    ] {
        let text = model("m", states, "-x1")
            .replace("outputs = [\"y\"]", &format!("outputs = [{outputs}]"))
            .replace("y = 'x1'", &format!("{} = 'x1'", outputs.trim_matches('"')));
        let m = write(dir.path(), "m.toml", &text);
        let o = run(&["design", &m]);
        assert_eq!(o.status.code(), Some(2), "{states} {outputs}: {}", out(&o));
        assert!(err(&o).contains(what), "{}", err(&o));
        assert!(err(&o).contains("m.toml:"), "located: {}", err(&o));
    }
}

/// Item 9: control characters from a file never reach the terminal raw, and a model name
/// cannot end the LaTeX comment it is printed in.
#[test]
fn control_characters_are_escaped_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    // In a key: echoed in the message.
    let text = model("m", "\"x1\", \"x2\"", "-x1") + "\"\\u001b]0;pwned\\u0007x9\" = 'x1'\n";
    let m = write(dir.path(), "m.toml", &text);
    let o = run(&["design", &m]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        !err(&o).contains('\x1b') && !err(&o).contains('\x07'),
        "{:?}",
        err(&o)
    );
    // In the name: refused.
    let text = model("m\\n\\\\input{/etc/passwd}", "\"x1\", \"x2\"", "-x1");
    let m = write(dir.path(), "n.toml", &text);
    let o = run(&["design", &m, "--format", "latex"]);
    assert_eq!(o.status.code(), Some(2), "{}", out(&o));
    assert!(
        !out(&o).lines().any(|l| l.starts_with("\\input")),
        "{}",
        out(&o)
    );
    assert!(err(&o).contains("control character"), "{}", err(&o));
}

/// Item 10: the number of states is limited, and the limit is named.
#[test]
fn more_states_than_the_limit_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "c.toml", &chain(300));
    let o = run(&["design", &m]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err(&o).contains("300 states, more than the limit of 256"),
        "{}",
        err(&o)
    );
}

/// Item 11: a stiff model under dopri5 stops with a message that says so, instead of
/// running for a day.
#[test]
fn a_stiff_model_stops_with_a_stiffness_message() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "m.toml",
        &model("stiff", "\"x1\", \"x2\"", "-x1 - 1e8*x2 + u"),
    );
    let sc = write(
        dir.path(),
        "s.toml",
        &scenario(
            "m.toml",
            "t_end = 1000.0\nmethod = \"dopri5\"\nsample = 1e-1",
        ),
    );
    let o = run_in(dir.path(), &["simulate", &sc, "--out", "o"], 120);
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    assert!(err(&o).contains("stiff"), "{}", err(&o));
}

/// Item 12: a system too large for one figure still gets its CSV and summary, and is told
/// which figures were skipped.
#[test]
fn figures_that_do_not_fit_never_cost_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let n = 80;
    write(dir.path(), "c.toml", &chain(n));
    let zeros = vec!["0.0"; n].join(", ");
    let sc = format!(
        "model = \"c.toml\"\n[plant]\nx0 = [{}]\n[observer]\nxi0 = [{zeros}]\n[estimator]\nkind = \"gradient\"\ngamma = 1.0\neta0 = 0.0\n[controller]\nu = 'sin(t)'\n[simulation]\nt_end = 0.2\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2\n",
        vec!["0.1"; n].join(", ")
    );
    let s = write(dir.path(), "s.toml", &sc);
    let o = run_in(dir.path(), &["simulate", &s, "--out", "o"], 300);
    assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    assert!(dir.path().join("o/simulation.csv").exists());
    assert!(dir.path().join("o/summary.json").exists());
    assert!(err(&o).contains("figure states skipped"), "{}", err(&o));
}

/// Item 13: CSV numbers in the shortest round-trip form, with an exponent: `1e-304` is six
/// characters, not 322.
#[test]
fn csv_numbers_have_an_exponent() {
    let dir = tempfile::tempdir().unwrap();
    let text = "name = \"decay\"\nstates = [\"x1\", \"x2\"]\ninputs = [\"u\"]\noutputs = [\"y\"]\n[dynamics]\nx1 = '-35*x1'\nx2 = '-x2 + u'\n[output]\ny = 'x2'\n";
    write(dir.path(), "m.toml", text);
    let sc = write(
        dir.path(),
        "s.toml",
        &scenario(
            "m.toml",
            "t_end = 20.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-1",
        ),
    );
    let o = run_in(dir.path(), &["simulate", &sc, "--out", "o"], 120);
    let csv = std::fs::read_to_string(dir.path().join("o/simulation.csv"))
        .or_else(|_| std::fs::read_to_string(dir.path().join("o/failed-samples.csv")))
        .unwrap_or_else(|_| panic!("{}", err(&o)));
    let longest = csv.split([',', '\n']).map(str::len).max().unwrap();
    assert!(longest <= 24, "a cell of {longest} characters");
    assert!(
        csv.contains("e-30"),
        "the decayed state is written with an exponent"
    );
    // Every cell reads back as a number.
    for line in csv.lines().skip(1) {
        for cell in line.split(',') {
            cell.parse::<f64>().unwrap();
        }
    }
}

/// Item 14: RK4 does not step through a singularity (`x'' = -1/x` from `x = 1`).
#[test]
fn rk4_does_not_step_through_a_singularity() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "m.toml",
        &model("singular", "\"x1\", \"x2\"", "-1/x1 + 0*u"),
    );
    let sc = write(
        dir.path(),
        "s.toml",
        &scenario(
            "m.toml",
            "t_end = 3.0\nmethod = \"rk4\"\ndt = 1e-3\nsample = 1e-2",
        ),
    );
    let o = run_in(dir.path(), &["simulate", &sc, "--out", "o"], 120);
    assert_eq!(o.status.code(), Some(1), "{}", out(&o));
    assert!(err(&o).contains("did not resolve"), "{}", err(&o));
    assert!(err(&o).contains("dopri5"), "{}", err(&o));
}

/// Item 15: what a newcomer writes from habit gets advice that sends them the right way.
#[test]
fn habits_from_other_languages_get_the_right_advice() {
    let dir = tempfile::tempdir().unwrap();
    for (x2, advice) in [
        ("-log(x1) + u", "ln"),
        ("-x1**2 + u", "`^`"),
        ("-x(1) + u", "x1"),
        ("-PI*x1 + u", "`pi`"),
    ] {
        let m = write(dir.path(), "m.toml", &model("m", "\"x1\", \"x2\"", x2));
        let o = run(&["design", &m]);
        assert_eq!(o.status.code(), Some(2), "{x2}");
        assert!(err(&o).contains(advice), "{x2}: {}", err(&o));
    }
    let o = run(&["design", "scenarios/maglev.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).contains("gpebo simulate"), "{}", err(&o));
    let o = run(&[
        "simulate",
        "models/maglev.toml",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).contains("this is a model file"), "{}", err(&o));
}

/// Item 16: the excitation figure draws δ and a y-axis fitted to the run; the text says
/// what "numerical rank" means; a long model name is cut with `…` in figure titles.
#[test]
fn excitation_figure_and_text_explain_themselves() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(&["new", "m", "--dir", dir.path().to_str().unwrap()]);
    assert!(o.status.success());
    let sc = dir.path().join("m.scenario.toml");
    let m = dir.path().join("m.toml");
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(
        &m,
        text.replace(
            "name = \"Duffing oscillator measured in velocity\"",
            &format!("name = \"{}\"", "A very long model name ".repeat(8)),
        ),
    )
    .unwrap();
    let o = run(&[
        "excitation",
        sc.to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", err(&o));
    assert!(out(&o).contains("eigenvalues above"), "{}", out(&o));
    let svg = std::fs::read_to_string(dir.path().join("o/excitation.svg")).unwrap();
    assert!(svg.contains("δ = 0.001"), "δ is drawn");
    assert!(svg.contains('…'), "the long title is cut");
    assert!(!svg.contains("-300"), "no axis down to 1e-300");
}

/// Item 17: the first lines of the README say how to get `gpebo` on the PATH; the template
/// does not call the state list "unmeasured"; the docs say what is not available.
#[test]
fn docs_tell_a_newcomer_what_they_need() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let head: String = readme.lines().take(12).collect::<Vec<_>>().join("\n");
    assert!(head.contains("cargo install --path ."), "{head}");
    let dir = tempfile::tempdir().unwrap();
    assert!(run(&["new", "m", "--dir", dir.path().to_str().unwrap()])
        .status
        .success());
    let t = std::fs::read_to_string(dir.path().join("m.toml")).unwrap();
    assert!(!t.contains("unmeasured state"), "{t}");
    let mf = std::fs::read_to_string("docs/model-files.md").unwrap();
    assert!(
        mf.contains("`log`") && mf.contains("`**`"),
        "model-files.md lists what is missing"
    );
    let sf = std::fs::read_to_string("docs/scenario-files.md").unwrap();
    assert!(
        sf.contains("./out"),
        "scenario-files.md says where --out defaults to"
    );
    assert!(
        sf.contains("numerical rank"),
        "scenario-files.md explains numerical rank"
    );
}

/// Item 18: a failure names the quantity, not a solver-internal index, and the known cause:
/// the least-squares gain `F` grows without bound (no excitation, forgetting bound `k` huge).
#[test]
fn a_failure_names_the_quantity() {
    let dir = tempfile::tempdir().unwrap();
    assert!(run(&["new", "m", "--dir", dir.path().to_str().unwrap()])
        .status
        .success());
    let sc = std::fs::read_to_string(dir.path().join("m.scenario.toml")).unwrap();
    let sc: String = sc
        .lines()
        .filter(|l| !l.starts_with("gamma_i"))
        .map(|l| match l.split_whitespace().next() {
            Some("kind") => "kind = \"ls\"".to_string(),
            Some("chi0") => "chi0 = 10.0".to_string(),
            Some("k") => "k = 1e20".to_string(),
            Some("u") => "u = '0'".to_string(),
            Some("x0") => "x0 = [0.0, 0.0]".to_string(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let s = write(dir.path(), "f.toml", &sc);
    let o = run_in(dir.path(), &["simulate", &s, "--out", "o"], 120);
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    let e = err(&o);
    assert!(!e.contains("estimator state "), "{e}");
    assert!(e.contains("F["), "names the entry of F: {e}");
    assert!(e.contains("least-squares gain"), "{e}");
}

/// Item 19: an unreadable path is not "no such file"; `--max-terms 0` is refused as such; a
/// tiny `t_end` prints a short time.
#[test]
fn messages_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let locked = dir.path().join("locked");
    std::fs::create_dir(&locked).unwrap();
    write(&locked, "m.toml", &model("m", "\"x1\", \"x2\"", "-x1 + u"));
    let path = locked.join("m.toml");
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| o.stdout == b"0\n")
        .unwrap_or(false);
    let o = if is_root {
        // Root reads everything: run as `nobody`, for whom the folder is closed.
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o700)).unwrap();
        Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
            .arg(bin())
            .args(["design", path.to_str().unwrap()])
            .output()
            .unwrap()
    } else {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
        let o = Command::new(bin())
            .args(["design", path.to_str().unwrap()])
            .output()
            .unwrap();
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o700)).unwrap();
        o
    };
    assert_eq!(o.status.code(), Some(2), "{}", err(&o));
    assert!(err(&o).contains("permission denied"), "{}", err(&o));
    assert!(!err(&o).contains("no such file"), "{}", err(&o));

    let o = run(&["design", "maglev", "--max-terms", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!err(&o).contains("limit of 1"), "{}", err(&o));
    assert!(err(&o).contains("--max-terms"), "{}", err(&o));

    write(
        dir.path(),
        "m.toml",
        &model("m", "\"x1\", \"x2\"", "-x1 + u"),
    );
    let sc = write(
        dir.path(),
        "s.toml",
        &scenario(
            "m.toml",
            "t_end = 1e-300\nmethod = \"rk4\"\ndt = 1e-301\nsample = 1e-300",
        ),
    );
    let o = run_in(dir.path(), &["simulate", &sc, "--out", "o"], 60);
    for line in out(&o).lines().chain(err(&o).lines()) {
        assert!(
            line.len() < 200,
            "a line of {} characters: {}",
            line.len(),
            &line[..80]
        );
    }
}

/// Item 11, in the library: the total step bound holds across `advance` calls (a sampling
/// loop calls it once per sample, so a per-call bound alone never stops a long run).
#[test]
fn dopri_bounds_the_steps_of_a_whole_run() {
    use gpebo::integrators::{
        DormandPrince54, DormandPrince54Config, IntegrationError, Integrator, OdeSystem, StepStats,
    };
    struct Harmonic;
    impl OdeSystem for Harmonic {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) {
            dx[0] = x[1];
            dx[1] = -x[0];
        }
    }
    let cfg = DormandPrince54Config {
        max_total_steps: 200,
        ..Default::default()
    };
    let mut dp = DormandPrince54::new(2, cfg).unwrap();
    let mut x = [1.0, 0.0];
    let mut stats = StepStats::default();
    let mut t = 0.0;
    let err = loop {
        match dp.advance(&mut Harmonic, t, &mut x, t + 1.0, &mut stats) {
            Ok(()) => t += 1.0,
            Err(e) => break e,
        }
        assert!(t < 1e4, "the bound never stopped the run");
    };
    assert!(
        matches!(err, IntegrationError::TooManyTotalSteps { limit: 200, .. }),
        "{err:?}"
    );
}

/// Item 9, in the library: a figure's texts are made safe for SVG (XML 1.0 forbids control
/// characters even escaped), and a title too wide for the figure is cut with `…`.
#[test]
fn figure_texts_are_valid_xml_and_fit() {
    use gpebo::plot::{write_figure, Figure, Panel, Series};
    let dir = tempfile::tempdir().unwrap();
    let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
    let v: Vec<f64> = t.iter().map(|x| x.sin()).collect();
    let fig = Figure {
        title: format!("{}\u{7}\u{1b}[31m: what it shows", "long name ".repeat(30)),
        x_label: "t\u{0}".into(),
        time: &t,
        panels: vec![Panel {
            title: "a\nb".into(),
            y_label: "y\u{8}".into(),
            series: vec![Series {
                label: "s\u{c}".into(),
                values: &v,
            }],
        }],
        width: 800,
        height: 400,
    };
    let files = write_figure(&fig, &dir.path().join("f")).unwrap();
    let svg = std::fs::read_to_string(&files[1]).unwrap();
    let bad: Vec<char> = svg
        .chars()
        .filter(|c| c.is_control() && !matches!(c, '\n' | '\t' | '\r'))
        .collect();
    assert!(bad.is_empty(), "control characters in the SVG: {bad:?}");
    assert!(
        svg.contains("…: what it shows"),
        "the head of the title is cut, the tail kept"
    );
}

/// Fuzzing after the changes (F5): `1e399^-64` built a 25 536-digit constant before the size
/// check (seconds under ASan); and `x1^40`, coefficient 1, was refused as "2560 bits".
#[test]
fn powers_check_the_constant_size_first_and_measure_it_truly() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(
        dir.path(),
        "m.toml",
        &model("m", "\"x1\", \"x2\"", "-x1 + u + 1e399^-64"),
    );
    let o = run_in(dir.path(), &["design", &m], 20);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err(&o).contains("more than the limit of 2048"),
        "{}",
        err(&o)
    );
    let m = write(
        dir.path(),
        "p.toml",
        &model("m", "\"x1\", \"x2\"", "-x1^40 + u"),
    );
    let o = run_in(dir.path(), &["design", &m, "--quiet"], 60);
    assert!(!err(&o).contains("bits"), "{}", err(&o));
}
