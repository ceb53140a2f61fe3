//! `gpebo simulate`.

use super::{design_error, Output, SimulateArgs, EXIT_FAILED, EXIT_INPUT, EXIT_OK};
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

pub(crate) fn run(out: &Output, a: &SimulateArgs) -> u8 {
    let file = match ScenarioFile::read(Path::new(&a.scenario)) {
        Ok(f) => f,
        Err(e) => return out.input_error(&e),
    };
    let sc = match Scenario::resolve(file) {
        Ok(s) => s,
        Err(SetupError::Input(e)) => return out.input_error(&e),
        Err(SetupError::Design(e)) => {
            let m = match crate::cli::resolve_model(&a.scenario) {
                Ok(m) => m,
                Err(_) => {
                    eprintln!("error: {}: the model has no design: {e}", a.scenario);
                    return EXIT_FAILED;
                }
            };
            return design_error(out, &m, e);
        }
    };
    if let Err(e) = check_dir(&a.out, a.force) {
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
    let cols = columns(&sc.design.model, sc.design.immersion.nz());
    let n = sc.design.model.n();
    let nz = sc.design.immersion.nz();
    let written = match &result {
        Ok(()) => write_results(&a.out, &cols, &rec, &summary, n, nz, !a.no_plots),
        Err(_) => write_failure(&a.out, &cols, &rec, &summary),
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
            s.push_str(&format!(
                "wrote {}\n",
                written
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            out.print(&s);
        }
    }
    if let Err(e) = &result {
        eprintln!("error: the simulation failed: {e}");
        return EXIT_FAILED;
    }
    EXIT_OK
}
