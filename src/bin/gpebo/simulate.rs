//! `gpebo simulate`.

use crate::cli::{say, ExcitationArgs, Output, SimulateArgs, EXIT_FAILED, EXIT_INPUT, EXIT_OK};
use gpebo::files::{OutputSet, SetKind};
use gpebo::report::Format;
use gpebo::simulation::output::{write_failure, write_results, OutputError, SIMULATE_SET};
use gpebo::simulation::{Columns, Monitor, Recorder, Scenario, ScenarioFile, SetupError, Summary};
use std::io::IsTerminal;
use std::path::Path;

/// A progress bar on a terminal; nothing in a pipe.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    t_end: f64,
}

impl Monitor for Progress {
    fn sample(&mut self, t: f64, _row: &[f64]) {
        if let Some(b) = &self.bar {
            b.set_position((t / self.t_end * 1000.0) as u64);
        }
    }

    fn finish(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

pub(crate) fn load(out: &Output, path: &str) -> Result<Scenario, u8> {
    let file = ScenarioFile::read(Path::new(path)).map_err(|e| out.input_error(&e))?;
    match Scenario::resolve(file) {
        Ok(s) => Ok(s),
        Err(SetupError::Input(e)) => Err(out.input_error(&e)),
        Err(SetupError::Design(e)) => {
            say!("error: {path}: the scenario's model has no design: {e}");
            Err(EXIT_FAILED)
        }
        Err(e) => {
            say!("error: {path}: {e}");
            Err(EXIT_FAILED)
        }
    }
}

fn progress_bar(out: &Output, t_end: f64) -> Progress {
    let bar = (!out.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {elapsed} (eta {eta})")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    Progress { bar, t_end }
}

pub(crate) fn excitation(out: &Output, a: &ExcitationArgs) -> u8 {
    let sc = match load(out, &a.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    if !(a.window > 0.0 && a.window.is_finite() && a.delta > 0.0 && a.delta.is_finite()) {
        say!("error: --window and --delta must be positive numbers");
        return EXIT_INPUT;
    }
    // The excitation is the GPEBO's regressor's: a scenario of another observer runs with
    // the GPEBO in the loop here.
    let sc = match sc.with_observer(gpebo::simulation::ObserverKind::Gpebo) {
        Ok(s) => s,
        Err(e) => {
            say!("error: {}: {e}", sc.source);
            return EXIT_INPUT;
        }
    };
    // The folder is checked and locked before the run, not after it.
    let set = match begin(&a.output, EXCITATION_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let reg = &sc.design.regression;
    let g: Vec<String> = reg.g.iter().map(|e| e.to_text(&reg.symbols)).collect();
    let mut exc = gpebo::excitation::Excitation::new(
        g,
        reg.equations.len(),
        sc.sample,
        a.window,
        a.delta,
        reg.rows_for_regression.clone(),
    );
    let mut progress = progress_bar(out, sc.t_end);
    let (_, result) =
        gpebo::simulation::run(&sc, &mut [&mut exc as &mut dyn Monitor, &mut progress]);
    let rep = exc.report();
    let mut json = serde_json::to_value(&rep).unwrap_or_default();
    if let (Some(o), Err(e)) = (json.as_object_mut(), &result) {
        o.insert("simulation_failure".into(), e.to_string().into());
    }
    let mut written = Vec::new();
    let mut notes = Vec::new();
    // The data first: a figure never costs it.
    match set.write("excitation.json", |w| {
        serde_json::to_writer_pretty(&mut *w, &json)?;
        w.write_all(b"\n")
    }) {
        Ok(p) => written.push(p),
        Err(e) => return write_error(&OutputError::File(e)),
    }
    if !a.output.no_plots && !rep.time.is_empty() {
        match excitation_figure(
            &rep,
            &sc.design.model.name,
            a.window,
            a.delta,
            set.staging(),
        ) {
            Ok(files) => written.extend(
                files
                    .iter()
                    .filter_map(|f| f.file_name())
                    .map(|n| set.final_path(&n.to_string_lossy())),
            ),
            Err(gpebo::plot::PlotError::Io { path, source }) => {
                return write_error(&OutputError::File(gpebo::files::FileError { path, source }))
            }
            Err(e) => notes.push(format!("figure excitation skipped: {e}")),
        }
    }
    if let Err(e) = set.commit() {
        return write_error(&OutputError::Set(e));
    }
    for n in &notes {
        say!("note: {n}");
    }
    match out.format {
        Format::Json => out.json(&json),
        _ => {
            let mut s = rep.text();
            if let Err(e) = &result {
                s.push_str(&format!("note: the simulation stopped early: {e}\n"));
            }
            let rc = &sc.design.reconstruction;
            let m = &sc.design.model;
            for i in rc.not_delivered() {
                s.push_str(&format!(
                    "note: {} is not delivered by this observer, whatever the excitation: {}\n",
                    m.name_of(m.states[i]),
                    rc.states[i].note
                ));
            }
            s.push_str(&wrote(&written));
            out.print(&s);
        }
    }
    // The analysis of the part that ran is written, but a run that stopped is a failure.
    if let Err(e) = &result {
        eprintln!("error: the simulation inside the excitation analysis failed: {e}");
        return EXIT_FAILED;
    }
    EXIT_OK
}

pub(crate) fn run(out: &Output, a: &SimulateArgs) -> u8 {
    let sc = match load(out, &a.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    if let Some(log) = &a.log {
        if !a.output.force && !matches!(gpebo::files::exists(log), Ok(false)) {
            say!(
                "error: {} exists; pass --force to replace it",
                log.display()
            );
            return EXIT_INPUT;
        }
    }
    // The folder is checked and locked before the run, not after it.
    let set = match begin(&a.output, SIMULATE_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let mut rec = Recorder::default();
    let bar = (!out.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {elapsed} (eta {eta})")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut progress = Progress {
        bar,
        t_end: sc.t_end,
    };
    let mut growth = gpebo::excitation::PhiGrowth::new();
    let (stats, result) = gpebo::simulation::run(
        &sc,
        &mut [&mut rec as &mut dyn Monitor, &mut progress, &mut growth],
    );
    let mut summary = Summary::new(&sc, &rec, stats, &result);
    if let Err(e) = &result {
        // The growth of Φ explains a failure whatever signal blew up last.
        summary.likely_cause = growth
            .blame()
            .or_else(|| failure_hint(e).map(str::to_string));
    }
    let cols = sc.columns();
    let written = match &result {
        Ok(()) => write_results(&set, &cols, &rec, &summary, !a.output.no_plots),
        Err(_) => write_failure(&set, cols.names(), &rec, &summary),
    };
    let written = match written.and_then(|w| set.commit().map(|()| w).map_err(OutputError::from)) {
        Ok(w) => w,
        Err(e) => return write_error(&e),
    };
    for n in &written.notes {
        say!("note: {n}");
    }
    let notes = written.notes;
    let mut written = written.files;
    if let (Some(log), Ok(())) = (&a.log, &result) {
        match write_log(log, &sc, &cols, &rec, a.output.force) {
            Ok(()) => written.push(log.clone()),
            Err(e) => {
                say!("error: {e}");
                say!("note: the results in the output folder were written; the log was not");
                return EXIT_FAILED;
            }
        }
    } else if a.log.is_some() {
        say!("note: the run failed, so no log was written");
    }
    match out.format {
        Format::Json => {
            let mut v = serde_json::to_value(&summary).unwrap_or_default();
            if let Some(o) = v.as_object_mut() {
                o.insert(
                    "files".into(),
                    written.iter().map(|p| p.display().to_string()).collect(),
                );
                if !notes.is_empty() {
                    o.insert("notes".into(), notes.iter().cloned().collect());
                }
            }
            out.json(&v);
        }
        _ => {
            let mut s = summary.text();
            s.push_str(&wrote(&written));
            out.print(&s);
        }
    }
    if let Err(e) = &result {
        say!("error: the simulation failed: {e}");
        if let Some(c) = &summary.likely_cause {
            say!("note: {c}");
        }
        return EXIT_FAILED;
    }
    EXIT_OK
}

/// The log of a run: `t`, the inputs, the outputs as measured (with the scenario's noise),
/// then the true states `x1_true`, ... (which `gpebo estimate` ignores), one row per sample,
/// written atomically.
fn write_log(
    path: &Path,
    sc: &Scenario,
    cols: &Columns,
    rec: &Recorder,
    force: bool,
) -> Result<(), gpebo::files::FileError> {
    let m = sc.model();
    let inputs: Vec<&str> = m.inputs.iter().map(|s| m.name_of(*s)).collect();
    let outputs: Vec<&str> = m.outputs.iter().map(|s| m.name_of(*s)).collect();
    let truth: Vec<String> = m
        .states
        .iter()
        .map(|s| format!("{}_true", m.name_of(*s)))
        .collect();
    let truth_ref: Vec<&str> = truth.iter().map(String::as_str).collect();
    let header = gpebo::data::LogHeader::new(&inputs, &outputs).with_extra(&truth_ref);
    let mode = if force {
        gpebo::files::Overwrite::Replace
    } else {
        gpebo::files::Overwrite::Refuse
    };
    let (nu, ny, n) = (inputs.len(), outputs.len(), m.n());
    gpebo::data::write_log(path, mode, &header, |w| {
        let (mut u, mut y, mut x) = (vec![0.0; nu], vec![0.0; ny], vec![0.0; n]);
        for row in rec.data.chunks(rec.width.max(1)) {
            for (j, v) in u.iter_mut().enumerate() {
                *v = row[cols.u(j)];
            }
            for (j, v) in y.iter_mut().enumerate() {
                *v = row[cols.y(j)];
            }
            for (i, v) in x.iter_mut().enumerate() {
                *v = row[cols.x(i)];
            }
            w.row(row[0], &u, &y, &x)?;
        }
        Ok(())
    })
}

/// "wrote a, b, c" for the terminal.
pub(crate) fn wrote(paths: &[std::path::PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    format!("wrote {}\n", names.join(", "))
}

/// The files `excitation` writes (replaced as a set; a `simulate` run's files beside them are
/// kept).
const EXCITATION_SET: SetKind = SetKind {
    own: &["excitation.json", "excitation.png", "excitation.svg"],
};

/// Starts the output set, or reports why not: exit 2, the `--out` folder is the problem
/// (checked before any work, so nothing was done).
pub(crate) fn begin(o: &crate::cli::OutputDir, kind: SetKind) -> Result<OutputSet, u8> {
    OutputSet::begin(&o.out, kind, o.force).map_err(|e| {
        say!("error: {e}");
        EXIT_INPUT
    })
}

/// A write that failed after the run: the previous results stay as they were.
pub(crate) fn write_error(e: &OutputError) -> u8 {
    let full = matches!(e, OutputError::File(f) if f.is_full())
        || matches!(e, OutputError::Set(s) if s.is_full());
    say!("error: {e}");
    if full {
        say!("note: nothing was changed in the output folder; free some space and run again");
    } else {
        say!("note: nothing was changed in the output folder");
    }
    EXIT_FAILED
}

/// The excitation figure: `log10 λmin` of the Gramian from 0 and over the window, with the
/// threshold δ drawn. Values below `1e-16 ×` the largest (the exact zero at `t = 0`, rounding
/// noise) are drawn at that floor, so the axis shows the run, not `10⁻³⁰⁰`.
fn excitation_figure(
    rep: &gpebo::excitation::Report,
    model: &str,
    window: f64,
    delta: f64,
    dir: &Path,
) -> Result<Vec<std::path::PathBuf>, gpebo::plot::PlotError> {
    use gpebo::plot::{Figure, Panel, Series};
    let all = rep
        .lambda_min_cumulative
        .iter()
        .chain(&rep.lambda_min_window)
        .copied()
        .filter(|v| v.is_finite());
    let top = all.fold(delta, f64::max);
    let floor = (top * 1e-16).max(f64::MIN_POSITIVE);
    let lg = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .map(|x| if x.is_finite() { x.max(floor) } else { floor }.log10())
            .collect()
    };
    let (c, w) = (lg(&rep.lambda_min_cumulative), lg(&rep.lambda_min_window));
    let d = vec![delta.log10(); rep.time.len()];
    let delta_label = format!("δ = {}", gpebo::escape::num(delta));
    let fig = Figure {
        title: format!(
            "{}: excitation of the regressor",
            gpebo::escape::shorten(model, 60)
        ),
        x_label: "t [s]".into(),
        time: &rep.time,
        panels: vec![
            Panel {
                title: "smallest eigenvalue of the Gramian from 0".into(),
                y_label: "log10 λmin".into(),
                series: vec![
                    Series {
                        label: "∫₀ᵗ ψᵀψ".into(),
                        values: &c,
                    },
                    Series {
                        label: delta_label.clone(),
                        values: &d,
                    },
                ],
            },
            Panel {
                title: format!("over a window of {} s", gpebo::escape::num(window)),
                y_label: "log10 λmin".into(),
                series: vec![
                    Series {
                        label: "window".into(),
                        values: &w,
                    },
                    Series {
                        label: delta_label,
                        values: &d,
                    },
                ],
            },
        ],
        width: 1200,
        height: 800,
    };
    gpebo::plot::write_figure(&fig, &dir.join("excitation"))
}

/// The known cause of a failure, where there is one.
fn failure_hint(e: &gpebo::simulation::RunError) -> Option<&'static str> {
    let s = e.signal()?;
    if s.starts_with("Phi") {
        Some("Φ grows without bound when the matrix W(y(t), u(t)) is not stable along the run (the paper's condition D5): the regressor ψ then grows with it; `gpebo excitation` shows how Φ grows")
    } else if s.contains("estimator's F[") || s.contains("estimator's z ") {
        Some("the least-squares gain F left its bounds: check the estimator's gamma, f0 and k (k >= 1/f0), and that the regressor ψ stays bounded")
    } else {
        None
    }
}
