//! The generated C and Rust steps against the runtime observer: for every bundled scenario
//! whose estimator code generation supports, the measured (u, y) of a simulated run drive
//! both the runtime `Observer` (zero-order hold, one RK4 step per sample) and the generated
//! `example_main`, and x̂, θ̂ must agree to 1e-12 relative to each signal's peak.
//!
//! The step is a power of two near the scenario's integration step (so that the sample times
//! `k·dt` are exact and the runtime's step `t_k − t_{k−1}` is exactly `dt`, as in the
//! generated code); runs are cut at 4 s (and 100 000 samples). Rust is built for every case too (parameters at run time).
#![allow(clippy::needless_range_loop)]

use gpebo::codegen::{self, CodegenOptions, ControllerSpec, Float, Lang, SUPPORTED_ESTIMATORS};
use gpebo::observer::{OnlineConfig, StepMethod};
use gpebo::simulation::setup::Method;
use gpebo::simulation::system::ClosedLoop;
use gpebo::simulation::{run, Columns, Recorder, Scenario, ScenarioFile};
use gpebo::Observer;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const T_MAX: f64 = 4.0;
const TOL: f64 = 1e-12;
/// At most this many samples per run (maglev samples at 1e-5 s).
const MAX_SAMPLES: usize = 100_000;

struct Case {
    name: String,
    sc: Scenario,
    dt: f64,
    /// Rows `t, u…, y…`.
    samples: Vec<Vec<f64>>,
    /// The runtime's `x̂…, θ̂…` per row.
    expected: Vec<Vec<f64>>,
    /// The runtime controller's `u…` at each row's estimates, `y` and `t` (a scenario with
    /// inputs whose controller reads no true state).
    controls: Option<Vec<Vec<f64>>>,
}

fn scenario_paths() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
    v.sort();
    v
}

/// A bundled scenario with its `[estimator]` block replaced.
fn with_estimator(base: &str, block: &str) -> Scenario {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let text = std::fs::read_to_string(dir.join(base)).unwrap();
    let start = text.find("[estimator]").unwrap();
    let end = start + text[start + 1..].find("\n[").unwrap() + 1;
    let text = format!("{}{}{}", &text[..start], block, &text[end..]);
    let file = ScenarioFile::parse(base, std::sync::Arc::new(text), Some(&dir)).unwrap();
    Scenario::resolve(file).unwrap()
}

/// Estimators no bundled scenario uses, on a bundled scenario: Kreisselmeier + DREM on
/// Bernard 7.1 (the reference loop's variant) and on the prismatic robot, and the finite-time
/// estimator with normalised weighting on the noisy robot comparison. (scenario, estimator,
/// the case's name suffix)
const KREISSELMEIER: [(&str, &str, &str); 3] = [
    (
        "bernard_7_1.toml",
        "[estimator]\nkind = \"kreisselmeier+drem\"\na = 1.0\ngamma_i = 1e3\n",
        "kreisselmeier",
    ),
    (
        "prismatic_robot.toml",
        "[estimator]\nkind = \"kreisselmeier+drem\"\na = 2.0\ngamma_i = 1e6\neta0 = 1.0\n",
        "kreisselmeier",
    ),
    (
        "prismatic_robot_compare.toml",
        "[estimator]\nkind = \"finite-time\"\nweighting = \"normalized\"\n",
        "normalized",
    ),
];

fn kreisselmeier_case(k: usize) -> Case {
    let (base, block, suffix) = KREISSELMEIER[k];
    let sc = with_estimator(base, block);
    let stem = base.trim_end_matches(".toml");
    case_of(sc, format!("{stem}+{suffix}")).unwrap()
}

fn case(path: &Path) -> Option<Case> {
    let sc = Scenario::resolve(ScenarioFile::read(path).unwrap()).unwrap();
    let name = path.file_stem().unwrap().to_string_lossy().into_owned();
    case_of(sc, name)
}

fn case_of(mut sc: Scenario, name: String) -> Option<Case> {
    if !SUPPORTED_ESTIMATORS.contains(&sc.estimator.kind()) {
        return None;
    }
    let h = match sc.method {
        Method::Rk4 { dt } => dt,
        _ => sc.sample,
    };
    let dt = 2f64.powi(h.log2().round() as i32);
    sc.method = Method::Rk4 { dt };
    sc.sample = dt;
    sc.t_end = sc.t_end.min(T_MAX);
    let mut rec = Recorder::default();
    let (_, result) = run(&sc, &mut [&mut rec]);
    let _ = result; // a run that stops early still gives its samples
    let cols = Columns::of(&sc.design);
    let (nu, ny) = (sc.design.model.inputs.len(), sc.design.model.outputs.len());
    let mut samples = Vec::new();
    for r in 0..rec.rows().min(MAX_SAMPLES) {
        let row = &rec.data[r * rec.width..(r + 1) * rec.width];
        let mut s = vec![r as f64 * dt];
        s.extend((0..nu).map(|j| row[cols.u(j)]));
        s.extend((0..ny).map(|j| row[cols.y(j)]));
        if s.iter().any(|v| !v.is_finite()) {
            break;
        }
        samples.push(s);
    }
    let mut obs = Observer::with_xi0(&sc.design, &sc.estimator, &sc.xi0)
        .unwrap()
        .with_config(OnlineConfig::default().method(StepMethod::Rk4));
    let mut expected = Vec::new();
    let mut lp = (nu > 0 && !sc.uses_true_state).then(|| ClosedLoop::new(&sc));
    let mut controls = Vec::new();
    for s in &samples {
        if obs.update(s[0], &s[1..1 + nu], &s[1 + nu..]).is_err() {
            break;
        }
        let mut e = obs.x_hat().to_vec();
        e.extend_from_slice(obs.theta_hat());
        expected.push(e);
        if let Some(lp) = &mut lp {
            let x_hat = obs.x_hat().to_vec();
            let extra = obs.inner().extra().to_vec();
            controls.push(lp.control(s[0], &s[1 + nu..], &x_hat, &extra).to_vec());
        }
    }
    samples.truncate(expected.len());
    let controls = lp.map(|_| controls);
    Some(Case {
        name,
        sc,
        dt,
        samples,
        expected,
        controls,
    })
}

fn options(c: &Case, lang: Lang, float: Float, fold: bool) -> CodegenOptions {
    let mut o = CodegenOptions::new(lang, c.dt);
    o.float = float;
    o.fold_parameters = fold;
    o.fold_gains = fold;
    o.prefix = "obs".into();
    o
}

fn input_text(c: &Case) -> String {
    let mut s = String::from("t,u,y\n");
    for row in &c.samples {
        let v: Vec<String> = row.iter().map(|x| format!("{x:?}")).collect();
        s.push_str(&v.join(","));
        s.push('\n');
    }
    s
}

fn run_program(cmd: &mut Command, input: &str) -> String {
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_string();
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(input.as_bytes());
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(
        out.status.success(),
        "program failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Largest deviation relative to each signal's peak over the run.
fn deviation(c: &Case, output: &str) -> (f64, String) {
    deviation_of(c, &c.expected, output)
}

/// Largest deviation of the controller's columns (after `x̂`, `θ̂`) relative to each one's peak.
fn control_deviation(c: &Case, output: &str) -> (f64, String) {
    let controls = c.controls.as_ref().expect("a controller");
    let skip = c.expected[0].len();
    // Only the controller's columns: t, then u….
    let output: String = output
        .lines()
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let mut w = vec![v[0]];
            w.extend_from_slice(&v[1 + skip..]);
            w.join(",") + "\n"
        })
        .collect();
    deviation_of(c, controls, &output)
}

fn deviation_of(c: &Case, expected: &[Vec<f64>], output: &str) -> (f64, String) {
    let rows: Vec<Vec<f64>> = output
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(
        rows.len(),
        expected.len(),
        "{}: one output line per sample",
        c.name
    );
    let width = expected[0].len();
    let mut worst = (0.0, String::new());
    for k in 0..width {
        let peak = expected
            .iter()
            .map(|r| r[k].abs())
            .fold(0.0, f64::max)
            .max(1e-300);
        for (i, (r, e)) in rows.iter().zip(expected).enumerate() {
            let d = (r[1 + k] - e[k]).abs() / peak;
            let d = if d.is_nan() { f64::INFINITY } else { d };
            if d > worst.0 {
                worst = (
                    d,
                    format!("column {k} at row {i}: {} vs {}", r[1 + k], e[k]),
                );
            }
        }
    }
    worst
}

fn generate_into(c: &Case, lang: Lang, float: Float, fold: bool, dir: &Path) {
    generate_with(c, options(c, lang, float, fold), dir)
}

/// With the scenario's controller when it has one the test checks.
fn options_with_controller(c: &Case, lang: Lang, fold: bool) -> CodegenOptions {
    let mut o = options(c, lang, Float::F64, fold);
    if c.controls.is_some() {
        o.controller = Some(ControllerSpec::of(&c.sc).unwrap());
    }
    o
}

fn generate_with(c: &Case, opts: CodegenOptions, dir: &Path) {
    let files = codegen::generate(&c.sc.design, &c.sc.estimator, &c.sc.xi0, &opts)
        .unwrap_or_else(|e| panic!("{}: {e}", c.name));
    std::fs::create_dir_all(dir).unwrap();
    for f in files {
        std::fs::write(dir.join(&f.name), f.text).unwrap();
    }
}

fn compile_c(dir: &Path, name: &str) -> PathBuf {
    let out = Command::new("cc")
        .current_dir(dir)
        .args([
            "-std=c99",
            "-O2",
            "-ffp-contract=off",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-c",
            "obs.c",
            "-o",
            "obs.o",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: cc obs.c: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let nm = Command::new("nm")
        .current_dir(dir)
        .args(["-u", "obs.o"])
        .output()
        .unwrap();
    let undefined = String::from_utf8_lossy(&nm.stdout);
    for sym in ["malloc", "free", "calloc", "realloc"] {
        assert!(
            !undefined.split_whitespace().any(|w| w == sym),
            "{name}: the object uses {sym}: {undefined}"
        );
    }
    let out = Command::new("cc")
        .current_dir(dir)
        .args([
            "-std=c99",
            "-O2",
            "-ffp-contract=off",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "example_main.c",
            "obs.o",
            "-o",
            "observer",
            "-lm",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: cc example_main.c: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("observer")
}

#[test]
fn generated_c_equals_the_runtime_for_every_supported_scenario() {
    let tmp = tempfile::tempdir().unwrap();
    let mut checked = Vec::new();
    let mut failures = Vec::new();
    let cases = scenario_paths()
        .into_iter()
        .filter_map(|p| case(&p))
        .chain((0..KREISSELMEIER.len()).map(kreisselmeier_case));
    for c in cases {
        assert!(
            c.samples.len() > 10,
            "{}: only {} samples",
            c.name,
            c.samples.len()
        );
        let input = input_text(&c);
        for fold in [false, true] {
            let dir = tmp.path().join(format!("{}-{fold}", c.name));
            // With the scenario's controller where it has one (its columns follow θ̂).
            generate_with(&c, options_with_controller(&c, Lang::C, fold), &dir);
            let exe = compile_c(&dir, &c.name);
            let out = run_program(&mut Command::new(exe), &input);
            let (dev, at) = deviation(&c, &out);
            // Folded or not, the generated arithmetic is the runtime's: with parameters at
            // run time, `init` computes each tape's parameter terms by the tape's own
            // prologue, so the step rounds as the runtime does. (Before, products of
            // parameters were rounded in another order: maglev deviated by 1.3e-10 after
            // 262 144 steps, and smib_flux_decay's finite-time estimator amplified it to
            // 5.7e-6 where it switches a direction in.)
            let tol = TOL;
            let ctrl = if c.controls.is_some() {
                let (d, at) = control_deviation(&c, &out);
                if d > tol {
                    failures.push(format!(
                        "{} (fold {fold}): the generated C controller deviates by {d:.3e} ({at})",
                        c.name
                    ));
                }
                format!(", controller {d:.2e}")
            } else {
                String::new()
            };
            eprintln!(
                "{}: {} samples, C f64 (parameters {}) deviation {dev:.2e}{ctrl}",
                c.name,
                c.samples.len(),
                if fold { "folded" } else { "at run time" }
            );
            if dev > tol {
                failures.push(format!(
                    "{} (fold {fold}): generated C deviates by {dev:.3e} ({at})",
                    c.name
                ));
            }
        }
        checked.push(c.name);
    }
    assert!(failures.is_empty(), "{failures:#?}");
    // All 15 bundled scenarios (11 LS(+DREM), 4 finite-time), 2 Kreisselmeier variants and
    // the normalised finite-time one.
    assert!(checked.len() >= 18, "only {checked:?}");
}

#[test]
fn generated_rust_equals_the_runtime() {
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("target");
    // Every case the C test checks, parameters at run time, with the controller where the
    // scenario has one; the crates share one target folder (libm is built once).
    let cases = scenario_paths()
        .into_iter()
        .filter_map(|p| case(&p))
        .chain((0..KREISSELMEIER.len()).map(kreisselmeier_case));
    let mut failures = Vec::new();
    let mut checked = 0;
    for c in cases {
        let name = c.name.as_str();
        let dir = tmp.path().join(name);
        generate_with(&c, options_with_controller(&c, Lang::Rust, false), &dir);
        let lib = std::fs::read_to_string(dir.join("lib.rs")).unwrap();
        assert!(lib.contains("#![no_std]") && lib.contains("#![forbid(unsafe_code)]"));
        let out = Command::new("cargo")
            .current_dir(&dir)
            .env("CARGO_TARGET_DIR", &target)
            .args([
                "build",
                "--offline",
                "--release",
                "--quiet",
                "--example",
                "main",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: cargo build: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let exe = target.join("release/examples/main");
        let out = run_program(&mut Command::new(exe), &input_text(&c));
        let (dev, at) = deviation(&c, &out);
        let tol = TOL;
        if dev > tol {
            failures.push(format!(
                "{name}: generated Rust deviates by {dev:.3e} ({at})"
            ));
        }
        let ctrl = if c.controls.is_some() {
            let (d, at) = control_deviation(&c, &out);
            if d > tol {
                failures.push(format!(
                    "{name}: the generated Rust controller deviates by {d:.3e} ({at})"
                ));
            }
            format!(", controller {d:.2e}")
        } else {
            String::new()
        };
        eprintln!("{name}: Rust f64 deviation {dev:.2e}{ctrl}");
        checked += 1;
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(checked >= 15, "only {checked}");
}

#[test]
fn generated_f32_c_deviation_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let bundled = |name: &str| {
        case(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml"))).unwrap()
    };
    // LS+DREM, finite-time, Kreisselmeier + DREM.
    for c in [
        bundled("prismatic_robot"),
        bundled("sir"),
        kreisselmeier_case(0),
    ] {
        let dir = tmp.path().join(format!("{}-f32", c.name));
        generate_into(&c, Lang::C, Float::F32, false, &dir);
        let exe = compile_c(&dir, &format!("{} f32", c.name));
        let out = run_program(&mut Command::new(exe), &input_text(&c));
        let (dev, at) = deviation(&c, &out);
        // Not asserted tight: single precision.
        eprintln!(
            "{}: C f32 deviation {dev:.2e} relative to each signal's peak ({at})",
            c.name
        );
        assert!(dev.is_finite());
    }
}

#[test]
fn unsupported_estimators_and_bad_options_are_clear_errors() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sir.toml");
    let sc = Scenario::resolve(ScenarioFile::read(&path).unwrap()).unwrap();
    // A held estimate (a batch fit's) is no estimator to generate.
    let fixed = gpebo::EstimatorConfig::Fixed(vec![0.0; sc.design.regression.g.len()]);
    let e = codegen::generate(
        &sc.design,
        &fixed,
        &sc.xi0,
        &CodegenOptions::new(Lang::C, 1e-3),
    )
    .unwrap_err();
    assert!(e.to_string().contains("fixed"), "{e}");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/prismatic_robot.toml");
    let sc = Scenario::resolve(ScenarioFile::read(&path).unwrap()).unwrap();
    let mut o = CodegenOptions::new(Lang::C, 1e-3);
    o.prefix = "1bad".into();
    assert!(codegen::generate(&sc.design, &sc.estimator, &sc.xi0, &o).is_err());
    let o = CodegenOptions::new(Lang::C, -1.0);
    assert!(codegen::generate(&sc.design, &sc.estimator, &sc.xi0, &o).is_err());
    // A non-separable regression (the PMSM without its relation).
    let mut m = gpebo::model::resolve("pmsm").unwrap();
    m.relations.clear();
    let d = gpebo::design(&m, &gpebo::Options::default()).unwrap();
    let e = codegen::generate(
        &d,
        &sc.estimator,
        &vec![0.0; d.immersion.nz()],
        &CodegenOptions::new(Lang::C, 1e-3),
    )
    .unwrap_err();
    assert!(matches!(e, codegen::CodegenError::NonSeparable), "{e}");
}

/// The C generated for `gen`'s design and estimator at `c`'s step (parameters and gains at
/// run time), with `set` inserted into `example_main.c` after the line `after` (empty:
/// nothing inserted), compiled in `dir`: the example program.
fn patched_c(gen: &Scenario, c: &Case, after: &str, set: &str, dir: &Path) -> PathBuf {
    let files = codegen::generate(
        &gen.design,
        &gen.estimator,
        &gen.xi0,
        &options(c, Lang::C, Float::F64, false),
    )
    .unwrap();
    std::fs::create_dir_all(dir).unwrap();
    for f in files {
        let text = if f.name == "example_main.c" && !set.is_empty() {
            assert!(f.text.contains(after), "example_main.c has no `{after}`");
            f.text.replace(after, &format!("{after}\n    {set}"))
        } else {
            f.text
        };
        std::fs::write(dir.join(&f.name), text).unwrap();
    }
    compile_c(dir, &c.name)
}

/// One build, other gains: the code generated for a scenario's estimator, given other gains
/// at run time (set in the example program after `default_gains`), equals the runtime
/// observer built with those gains; a gain out of range is refused by `init`.
#[test]
fn gains_at_run_time_serve_other_gains() {
    let tmp = tempfile::tempdir().unwrap();
    // (scenario, the estimator the code is generated for, the one run with, the C that sets it)
    let variants = [
        (
            "prismatic_robot.toml",
            "[estimator]\nkind = \"ls+drem\"\ngamma = 1.8\nchi0 = 5.0\nf0 = 20.0\nk = 0.5\neta0 = 1.0\ngamma_i = 1100.0\n",
            "[estimator]\nkind = \"ls+drem\"\ngamma = 3.5\nchi0 = 2.0\nf0 = 10.0\nk = 0.25\neta0 = 0.5\ngamma_i = 400.0\n",
            "gains.gamma = 3.5; gains.chi0 = 2.0; gains.f0 = 10.0; gains.k = 0.25;\
             for (i = 0; i < 5; ++i) gains.eta0[i] = 0.5;\
             for (i = 0; i < 5; ++i) gains.gamma_i[i] = 400.0;",
        ),
        (
            "sir.toml",
            "[estimator]\nkind = \"finite-time\"\n",
            "[estimator]\nkind = \"finite-time\"\ndelta = 1e-6\neta0 = 0.25\n",
            "gains.delta = 1e-6; for (i = 0; i < (int)(sizeof gains.eta0 / sizeof gains.eta0[0]); ++i) gains.eta0[i] = 0.25;",
        ),
        (
            "bernard_7_1.toml",
            KREISSELMEIER[0].1,
            "[estimator]\nkind = \"kreisselmeier+drem\"\na = 3.0\ngamma_i = 5e3\n",
            "gains.a = 3.0; for (i = 0; i < (int)(sizeof gains.gamma_i / sizeof gains.gamma_i[0]); ++i) gains.gamma_i[i] = 5e3;",
        ),
    ];
    for (k, (base, generated_for, run_with, set)) in variants.into_iter().enumerate() {
        let gen = with_estimator(base, generated_for);
        let c = case_of(
            with_estimator(base, run_with),
            format!("{base} other gains"),
        )
        .unwrap();
        let dir = tmp.path().join(format!("g{k}"));
        let exe = patched_c(&gen, &c, "obs_default_gains(&gains);", set, &dir);
        let out = run_program(&mut Command::new(&exe), &input_text(&c));
        let (dev, at) = deviation(&c, &out);
        eprintln!(
            "{}: C f64 with gains set at run time, deviation {dev:.2e}",
            c.name
        );
        assert!(dev <= TOL, "{}: deviates by {dev:.3e} ({at})", c.name);
    }
    // A gain out of range: init returns 2, the example says so.
    let c = case(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/prismatic_robot.toml"))
        .unwrap();
    let dir = tmp.path().join("bad");
    generate_into(&c, Lang::C, Float::F64, false, &dir);
    let main = std::fs::read_to_string(dir.join("example_main.c")).unwrap();
    std::fs::write(
        dir.join("example_main.c"),
        main.replace(
            "obs_default_gains(&gains);",
            "obs_default_gains(&gains);\n    gains.gamma = -1.0;",
        ),
    )
    .unwrap();
    let exe = compile_c(&dir, "bad gain");
    let out = Command::new(exe).arg("--bench").arg("1").output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("a gain is out of the estimator's range"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn parameters_at_run_time_serve_another_plant() {
    // Code generated for the model's parameter values, run with others set before `init`,
    // equals the runtime's observer designed for those others (and driven by that plant),
    // bit for bit: `init` recomputes every parameter term by the runtime's own instructions.
    let tmp = tempfile::tempdir().unwrap();
    let variants: [(&str, &[(&str, f64)]); 3] = [
        ("maglev.toml", &[("R", 2.3), ("k", 7.1e-3), ("m", 0.09)]),
        (
            "smib_flux_decay.toml",
            &[("D", 1.4), ("M", 0.12), ("Td", 4.0)],
        ),
        ("prismatic_robot.toml", &[("a", 1.3), ("b", 2.5)]),
    ];
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    for (k, (base, values)) in variants.into_iter().enumerate() {
        let gen = Scenario::resolve(ScenarioFile::read(&dir.join(base)).unwrap()).unwrap();
        let mut other = Scenario::resolve(ScenarioFile::read(&dir.join(base)).unwrap()).unwrap();
        let mut set = String::new();
        for (name, v) in values {
            let model = &mut other.design.model;
            let sym = model
                .parameters
                .iter()
                .position(|(s, _)| model.name_of(*s) == *name)
                .unwrap_or_else(|| panic!("{base}: no parameter {name}"));
            model.parameters[sym].1 = *v;
            set.push_str(&format!("params.{name} = {v:?}; "));
        }
        let c = case_of(other, format!("{base} other parameters")).unwrap();
        let after = "obs_default_params(&params);";
        let exe = patched_c(&gen, &c, after, &set, &tmp.path().join(format!("p{k}")));
        let out = run_program(&mut Command::new(&exe), &input_text(&c));
        let (dev, at) = deviation(&c, &out);
        eprintln!(
            "{}: C f64, parameters set at run time, deviation {dev:.2e}",
            c.name
        );
        assert!(dev <= TOL, "{}: deviates by {dev:.3e} ({at})", c.name);
        // And the defaults would not do: the other plant is really another plant.
        let exe = patched_c(&gen, &c, after, "", &tmp.path().join(format!("q{k}")));
        let (dev_default, _) =
            deviation(&c, &run_program(&mut Command::new(&exe), &input_text(&c)));
        assert!(
            dev_default > 1e-6,
            "{}: the default parameters give the same estimates ({dev_default:.2e})",
            c.name
        );
    }
}

/// A clang to compile with: `$GPEBO_CLANG` (a command line), `clang`, or the clang that the
/// `ziglang` PyPI package ships (`python3 -m ziglang cc`; `.ci/run` installs it).
fn clang() -> Option<Vec<String>> {
    let candidates: Vec<Vec<String>> = match std::env::var("GPEBO_CLANG") {
        Ok(c) if !c.trim().is_empty() => vec![c.split_whitespace().map(String::from).collect()],
        _ => vec![
            vec!["clang".into()],
            vec!["python3".into(), "-m".into(), "ziglang".into(), "cc".into()],
        ],
    };
    candidates.into_iter().find(|c| {
        Command::new(&c[0])
            .args(&c[1..])
            .arg("--version")
            .output()
            .is_ok_and(|o| {
                o.status.success() && String::from_utf8_lossy(&o.stdout).contains("clang")
            })
    })
}

/// The generated C of every case (parameters and gains at run time, the controller where
/// there is one; and one f32 build) compiles under clang with `-std=c99 -Wall -Wextra -Werror
/// -pedantic`, and for three cases (LS+DREM, finite-time, Kreisselmeier + DREM) the clang
/// build's estimates equal the runtime's as gcc's do.
#[test]
fn generated_c_compiles_under_clang_and_equals_the_runtime() {
    let Some(cc) = clang() else {
        eprintln!(
            "no clang found (set GPEBO_CLANG, install clang, or pip install ziglang): skipped"
        );
        return;
    };
    let flags = [
        "-std=c99",
        "-O2",
        "-ffp-contract=off",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-pedantic",
    ];
    let compile = |dir: &Path, args: &[&str], what: &str| {
        let out = Command::new(&cc[0])
            .args(&cc[1..])
            .args(flags)
            .args(args)
            .current_dir(dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{what}: clang: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let tmp = tempfile::tempdir().unwrap();
    let cases = scenario_paths()
        .into_iter()
        .filter_map(|p| case(&p))
        .chain((0..KREISSELMEIER.len()).map(kreisselmeier_case));
    let run = ["prismatic_robot", "sir", "bernard_7_1+kreisselmeier"];
    let mut ran = 0;
    for (k, c) in cases.enumerate() {
        let dir = tmp.path().join(format!("c{k}"));
        generate_with(&c, options_with_controller(&c, Lang::C, false), &dir);
        if run.contains(&c.name.as_str()) {
            compile(
                &dir,
                &["example_main.c", "obs.c", "-o", "observer", "-lm"],
                &c.name,
            );
            let out = run_program(&mut Command::new(dir.join("observer")), &input_text(&c));
            let (dev, at) = deviation(&c, &out);
            eprintln!("{}: clang C f64 deviation {dev:.2e}", c.name);
            assert!(
                dev <= TOL,
                "{}: the clang build deviates by {dev:.3e} ({at})",
                c.name
            );
            ran += 1;
        } else {
            compile(&dir, &["-c", "obs.c", "-o", "obs.o"], &c.name);
        }
        if c.name == "prismatic_robot" {
            let dir = tmp.path().join("f32");
            generate_into(&c, Lang::C, Float::F32, false, &dir);
            compile(&dir, &["-c", "obs.c", "-o", "obs.o"], "prismatic_robot f32");
            compile(
                &dir,
                &["-c", "example_main.c", "-o", "main.o"],
                "prismatic_robot f32 main",
            );
        }
    }
    assert_eq!(ran, run.len());
}

/// The command line: bad requests of the new options are clear errors with exit code 2, and
/// `--with-controller`, `--fold-gains` and the new estimators generate.
#[test]
fn cli_controller_gains_and_estimators() {
    let tmp = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sc = |n: &str| {
        root.join("scenarios")
            .join(n)
            .to_string_lossy()
            .into_owned()
    };
    let gpebo = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gpebo"))
            .args(args)
            .output()
            .unwrap()
    };
    let out_dir = |n: &str| tmp.path().join(n).to_string_lossy().into_owned();
    let bad: [(Vec<String>, &str); 5] = [
        (
            vec![
                "prismatic_robot".into(),
                "--dt".into(),
                "1e-3".into(),
                "--with-controller".into(),
            ],
            "--with-controller needs a scenario",
        ),
        (
            vec![sc("levine_marino.toml"), "--with-controller".into()],
            "the model has no inputs",
        ),
        (
            vec![
                "prismatic_robot".into(),
                "--dt".into(),
                "1e-3".into(),
                "--estimator".into(),
                "finite-time:gamma=2".into(),
            ],
            "unknown key `gamma` in --estimator finite-time",
        ),
        (
            vec![
                "prismatic_robot".into(),
                "--dt".into(),
                "1e-3".into(),
                "--estimator".into(),
                "finite-time:weighting=normalised".into(),
            ],
            "weighting = normalised: use none or normalized",
        ),
        (
            vec![
                "prismatic_robot".into(),
                "--dt".into(),
                "1e-3".into(),
                "--estimator".into(),
                "kreisselmeier+drem:a=-1".into(),
            ],
            "`a` must be > 0",
        ),
    ];
    for (k, (args, msg)) in bad.iter().enumerate() {
        let o = out_dir(&format!("bad{k}"));
        let mut a: Vec<&str> = vec!["codegen"];
        a.extend(args.iter().map(|s| s.as_str()));
        a.extend(["--lang", "c", "--out", &o]);
        let r = gpebo(&a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains(msg), "{a:?}: {err}");
    }
    let o = out_dir("ok");
    let r = gpebo(&[
        "codegen",
        &sc("pmsm.toml"),
        "--lang",
        "c",
        "--out",
        &o,
        "--with-controller",
        "--fold-gains",
        "--prefix",
        "obs",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let h = std::fs::read_to_string(tmp.path().join("ok/obs.h")).unwrap();
    assert!(
        h.contains("void obs_control(const obs_state *st, double u[]);"),
        "{h}"
    );
    assert!(
        h.contains("gains folded into the code (--fold-gains)"),
        "{h}"
    );
    let o = out_dir("ft");
    let r = gpebo(&[
        "codegen",
        "prismatic_robot",
        "--dt",
        "1e-3",
        "--lang",
        "rust",
        "--out",
        &o,
        "--estimator",
        "finite-time:delta=1e-8",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let lib = std::fs::read_to_string(tmp.path().join("ft/lib.rs")).unwrap();
    assert!(
        lib.contains("pub delta: f64,") && lib.contains("delta: 1e-8,"),
        "{lib}"
    );
    assert!(!lib.contains("ft_w"), "{lib}");
    // Normalised weighting: the weight w = 1/(1 + |psi|^2) is in the generated derivative
    // (its values against the runtime: the C test's robot_compare+normalized case).
    let o = out_dir("ftw");
    let r = gpebo(&[
        "codegen",
        "prismatic_robot",
        "--dt",
        "1e-3",
        "--lang",
        "rust",
        "--out",
        &o,
        "--estimator",
        "finite-time:weighting=normalized",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let lib = std::fs::read_to_string(tmp.path().join("ftw/lib.rs")).unwrap();
    assert!(lib.contains("let ft_w: f64 = "), "{lib}");
}

/// Issue 12 §4's bad requests through the command line: exit 2, a message that says what is
/// wrong, and nothing written (or, for an existing set, nothing changed).
#[test]
fn cli_refuses_bad_requests_and_keeps_existing_files() {
    let tmp = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let robot = root.join("scenarios/prismatic_robot.toml");
    let robot = robot.to_str().unwrap();
    let gpebo = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gpebo"))
            .args(args)
            .output()
            .unwrap()
    };
    let grow = tmp.path().join("grow.toml");
    std::fs::write(
        &grow,
        "name='grow'\nstates=['x1','x2']\noutputs=['y']\n[dynamics]\nx1='x2'\nx2='x2^2'\n[output]\ny='x1'\n",
    )
    .unwrap();
    let out = tmp.path().join("out");
    let o = out.to_str().unwrap();
    let cases: [(Vec<&str>, &str); 2] = [
        (
            vec!["codegen", grow.to_str().unwrap(), "--dt", "1e-3"],
            "no immersion, so no observer to generate",
        ),
        (
            vec!["codegen", robot, "--dt", "0.1"],
            "--dt 0.1 is larger than the scenario's sample time 0.01",
        ),
    ];
    for (args, msg) in cases {
        let mut a = args.clone();
        a.extend(["--lang", "c", "--out", o]);
        let r = gpebo(&a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains(msg), "{a:?}: {err}");
        assert!(!out.exists(), "{a:?} wrote {}", out.display());
    }
    // An existing set is not overwritten without --force, and a user's file beside it is kept.
    let ok = gpebo(&["codegen", robot, "--lang", "c", "--out", o]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    std::fs::write(out.join("gpebo_obs.c"), "/* edited by hand */\n").unwrap();
    std::fs::write(out.join("main.c"), "int main(void) { return 0; }\n").unwrap();
    let r = gpebo(&["codegen", robot, "--lang", "c", "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("exists") && err.contains("--force"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("gpebo_obs.c")).unwrap(),
        "/* edited by hand */\n"
    );
    let r = gpebo(&["codegen", robot, "--lang", "c", "--out", o, "--force"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(std::fs::read_to_string(out.join("gpebo_obs.c"))
        .unwrap()
        .contains("gpebo_obs_step"));
    assert!(
        out.join("main.c").exists(),
        "--force removed the user's main.c"
    );
}
