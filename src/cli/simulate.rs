//! `gpebo simulate`.

use super::{ExcitationArgs, Output, SimulateArgs, EXIT_FAILED, EXIT_INPUT, EXIT_OK};
use crate::report::Format;
use crate::simulation::output::{check_dir, write_failure, write_results};
use crate::simulation::{columns, Observer, Recorder, Scenario, ScenarioFile, SetupError, Summary};
use std::io::IsTerminal;
use std::path::Path;

/// A progress bar on a terminal; nothing in a pipe.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    t_end: f64,
}

impl Observer for Progress {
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

fn load(out: &Output, path: &str) -> Result<Scenario, u8> {
    let file = ScenarioFile::read(Path::new(path)).map_err(|e| out.input_error(&e))?;
    match Scenario::resolve(file) {
        Ok(s) => Ok(s),
        Err(SetupError::Input(e)) => Err(out.input_error(&e)),
        Err(SetupError::Design(e)) => {
            eprintln!("error: {path}: the scenario's model has no design: {e}");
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
        eprintln!("error: --window and --delta must be positive numbers");
        return EXIT_INPUT;
    }
    let files = ["excitation.json", "excitation.png", "excitation.svg"];
    if !a.output.force {
        if let Some(f) = files
            .iter()
            .map(|f| a.output.out.join(f))
            .find(|p| p.exists())
        {
            eprintln!("error: {} exists; pass --force to overwrite", f.display());
            return EXIT_INPUT;
        }
    }
    let reg = &sc.design.regression;
    let g: Vec<String> = reg.g.iter().map(|e| e.to_text(&reg.symbols)).collect();
    let mut exc = crate::excitation::Excitation::new(
        g,
        reg.equations.len(),
        sc.sample,
        a.window,
        a.delta,
        reg.rows_for_regression.clone(),
    );
    let mut progress = progress_bar(out, sc.t_end);
    let (_, result) =
        crate::simulation::run(&sc, &mut [&mut exc as &mut dyn Observer, &mut progress]);
    let rep = exc.report();
    if let Err(e) = std::fs::create_dir_all(&a.output.out) {
        eprintln!("error: {}: {e}", a.output.out.display());
        return EXIT_FAILED;
    }
    let mut written = Vec::new();
    if !a.output.no_plots && !rep.time.is_empty() {
        let lg = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x.max(1e-300).log10()).collect() };
        let (c, w) = (lg(&rep.lambda_min_cumulative), lg(&rep.lambda_min_window));
        let fig = crate::plot::Figure {
            title: format!("{}: excitation of the regressor", sc.design.model.name),
            x_label: "t [s]".into(),
            time: &rep.time,
            panels: vec![
                crate::plot::Panel {
                    title: "smallest eigenvalue of the Gramian from 0".into(),
                    y_label: "log10 λmin".into(),
                    series: vec![crate::plot::Series {
                        label: "∫₀ᵗ ψᵀψ".into(),
                        values: &c,
                    }],
                },
                crate::plot::Panel {
                    title: format!("over a window of {} s", a.window),
                    y_label: "log10 λmin".into(),
                    series: vec![crate::plot::Series {
                        label: "window".into(),
                        values: &w,
                    }],
                },
            ],
            width: 1200,
            height: 800,
        };
        match crate::plot::write_figure(&fig, &a.output.out.join("excitation")) {
            Ok(w) => written.extend(w),
            Err(e) => {
                eprintln!("error: {e}");
                return EXIT_FAILED;
            }
        }
    }
    let mut json = serde_json::to_value(&rep).unwrap_or_default();
    if let (Some(o), Err(e)) = (json.as_object_mut(), &result) {
        o.insert("simulation_failure".into(), e.to_string().into());
    }
    let path = a.output.out.join("excitation.json");
    if let Err(e) = crate::simulation::output::write_atomic(
        &path,
        serde_json::to_string_pretty(&json)
            .unwrap_or_default()
            .as_bytes(),
    ) {
        eprintln!("error: {e}");
        return EXIT_FAILED;
    }
    written.push(path);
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
    if let Err(e) = check_dir(&a.output.out, a.output.force) {
        eprintln!("error: {e}");
        return EXIT_INPUT;
    }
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
    let (stats, result) =
        crate::simulation::run(&sc, &mut [&mut rec as &mut dyn Observer, &mut progress]);
    let summary = Summary::new(&sc, &rec, stats, &result);
    let cols = columns(&sc.design);
    let n = sc.design.model.n();
    let nz = sc.design.immersion.nz();
    let written = match &result {
        Ok(()) => write_results(
            &a.output.out,
            &cols,
            &rec,
            &summary,
            n,
            nz,
            !a.output.no_plots,
        ),
        Err(_) => write_failure(&a.output.out, &cols, &rec, &summary),
    };
    let written = match written {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: {e}");
            return EXIT_FAILED;
        }
    };
    match out.format {
        Format::Json => {
            let mut v = serde_json::to_value(&summary).unwrap_or_default();
            if let Some(o) = v.as_object_mut() {
                o.insert(
                    "files".into(),
                    written.iter().map(|p| p.display().to_string()).collect(),
                );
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
        eprintln!("error: the simulation failed: {e}");
        return EXIT_FAILED;
    }
    EXIT_OK
}

/// "wrote a, b, c" for the terminal.
fn wrote(paths: &[std::path::PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    format!("wrote {}\n", names.join(", "))
}
