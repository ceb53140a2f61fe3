//! `gpebo sweep` and `gpebo compare`: Monte Carlo runs of a scenario on all cores.

use crate::cli::{
    say, CompareArgs, MergeArgs, Output, SweepArgs, SweepOptions, EXIT_FAILED, EXIT_INPUT, EXIT_OK,
};
use crate::simulate::{begin, load, write_error};
use gpebo::report::Format;
use gpebo::simulation::output::{OutputError, Written};
use gpebo::simulation::{ObserverKind, Scenario};
use gpebo::sweep::{
    self, RunOutcome, Shard, SweepConfig, SweepSummary, Vary, COMPARE_SET, SWEEP_SET,
};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The sweep's configuration from the arguments, validated once.
fn config(sc: &Scenario, o: &SweepOptions) -> Result<SweepConfig, String> {
    if o.runs == 0 {
        return Err("--runs must be at least 1".into());
    }
    if o.threads == Some(0) {
        return Err("--threads must be at least 1".into());
    }
    let m = sc.model();
    let states: Vec<&str> = m.states.iter().map(|s| m.name_of(*s)).collect();
    let params: Vec<&str> = m.parameters.iter().map(|(s, _)| m.name_of(*s)).collect();
    // The scenario's `[sweep] vary` unless the command line gives its own.
    let vary = if o.vary.is_empty() {
        sc.sweep.clone()
    } else {
        o.vary
            .iter()
            .map(|v| Vary::parse(v, &states, &params).map_err(|e| e.to_string()))
            .collect::<Result<Vec<_>, _>>()?
    };
    let shard = o.shard.as_deref().map(Shard::parse).transpose()?;
    Ok(SweepConfig {
        runs: o.runs,
        seed: o.seed,
        vary,
        shard,
        keep_trajectories: o.keep_trajectories,
    })
}

/// Runs one observer's sweep with a progress bar (runs done, failures, ETA) on a terminal.
fn run_sweep(
    out: &Output,
    sc: &Scenario,
    cfg: &SweepConfig,
    threads: Option<usize>,
    label: &str,
) -> Result<Vec<RunOutcome>, String> {
    let total = cfg.indices().len() as u64;
    let bar = (!out.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} {bar:40} {pos}/{len} runs, {msg} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(label.to_string());
        b.set_message("0 failed");
        b
    });
    let failed = AtomicUsize::new(0);
    let done = |o: &RunOutcome| {
        if o.failure.is_some() {
            failed.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(b) = &bar {
            b.set_message(format!("{} failed", failed.load(Ordering::Relaxed)));
            b.inc(1);
        }
    };
    let r = sweep::sweep(sc, cfg, threads, &done);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    r
}

fn state_names(sc: &Scenario) -> Vec<String> {
    let m = sc.model();
    m.states.iter().map(|s| m.name_of(*s).to_string()).collect()
}

/// The JSON of a sweep: its configuration and its statistics.
fn sweep_json(sc: &Scenario, cfg: &SweepConfig, s: &SweepSummary) -> serde_json::Value {
    let mut o = sweep::config_json(sc, cfg);
    o.insert("observer".into(), serde_json::json!(sc.observer));
    o.insert("summary".into(), serde_json::json!(s));
    serde_json::Value::Object(o)
}

/// The limit on each file `merge` reads.
const MERGE_READ_LIMIT: u64 = 1 << 30;

pub(crate) fn merge(out: &Output, a: &MergeArgs) -> u8 {
    let mut shards = Vec::new();
    for dir in &a.dirs {
        let read = |name: &str| -> Result<String, String> {
            let path = dir.join(name);
            let bytes = gpebo::files::read_bounded(&path, MERGE_READ_LIMIT)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            String::from_utf8(bytes).map_err(|_| format!("{}: not UTF-8 text", path.display()))
        };
        let files = read("runs.csv").and_then(|csv| {
            let json = read("sweep.json")?;
            let v: serde_json::Value = serde_json::from_str(&json).map_err(|e| {
                format!(
                    "{}: line {}, column {}: {e}",
                    dir.join("sweep.json").display(),
                    e.line(),
                    e.column()
                )
            })?;
            Ok(sweep::merge::ShardFiles {
                origin: dir.display().to_string(),
                runs_csv: csv,
                sweep_json: v,
            })
        });
        match files {
            Ok(f) => shards.push(f),
            Err(e) => {
                say!("error: {e}");
                return EXIT_INPUT;
            }
        }
    }
    let merged = match sweep::merge::merge(&shards) {
        Ok(m) => m,
        Err(e) => {
            say!("error: {e}");
            return EXIT_INPUT;
        }
    };
    let set = match begin(&a.output, SWEEP_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let mut written = Written::default();
    let result = set
        .write("runs.csv", |w| w.write_all(merged.runs_csv.as_bytes()))
        .and_then(|p| {
            written.files.push(p);
            set.write("sweep.json", |w| {
                serde_json::to_writer_pretty(&mut *w, &merged.sweep_json)?;
                w.write_all(b"\n")
            })
        })
        .map_err(OutputError::from)
        .and_then(|p| {
            written.files.push(p);
            if !a.output.no_plots {
                gpebo::sweep::figures(
                    &set,
                    &[(merged.observer, &merged.runs)],
                    &merged.vary,
                    &mut written,
                )?;
            }
            set.commit().map_err(OutputError::from)
        });
    if let Err(e) = result {
        return write_error(&e);
    }
    for n in &written.notes {
        say!("note: {n}");
    }
    match out.format {
        Format::Json => out.json(&merged.sweep_json),
        _ => {
            let mut text = table(std::slice::from_ref(&merged.summary));
            text.push_str(&crate::simulate::wrote(&written.files));
            out.print(&text);
        }
    }
    EXIT_OK
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |t| format!("{t:.4} s"))
}

/// One line per observer: the table of a comparison (and of a sweep).
fn table(rows: &[SweepSummary]) -> String {
    let mut s = format!(
        "{:<8} {:>6} {:>10} {:>8} {:>13} {:>13} {:>12} {:>10}\n",
        "observer",
        "runs",
        "converged",
        "failed",
        "t_1% median",
        "t_1% p90",
        "final median",
        "us/step"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<8} {:>6} {:>9.1}% {:>7.1}% {:>13} {:>13} {:>12} {:>10}\n",
            r.observer.name(),
            r.runs,
            100.0 * r.fraction_converged,
            100.0 * r.fraction_failed,
            opt(r.t_1pct_median),
            opt(r.t_1pct_p90),
            r.final_error_median
                .map_or("-".to_string(), |v| format!("{v:.3e}")),
            r.us_per_step.map_or("-".to_string(), |v| format!("{v:.3}")),
        ));
    }
    for r in rows {
        for l in &r.by_level {
            s.push_str(&format!(
                "  {:<6} {} level {}: {} of {} converged, {} failed\n",
                r.observer.name(),
                l.vary,
                l.level,
                l.converged,
                l.runs,
                l.failed
            ));
        }
    }
    s
}

pub(crate) fn sweep(out: &Output, a: &SweepArgs) -> u8 {
    let sc = match load(out, &a.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let cfg = match config(&sc, &a.sweep) {
        Ok(c) => c,
        Err(e) => {
            say!("error: {e}");
            return EXIT_INPUT;
        }
    };
    let set = match begin(&a.output, SWEEP_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let runs = match run_sweep(out, &sc, &cfg, a.sweep.threads, sc.observer.name()) {
        Ok(r) => r,
        Err(e) => {
            say!("error: {e}");
            return EXIT_FAILED;
        }
    };
    let summary = SweepSummary::of(sc.observer, &runs, &cfg.vary);
    let names = state_names(&sc);
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let csv = sweep::csv(&names, &cfg.vary, &runs);
    let json = sweep_json(&sc, &cfg, &summary);
    let mut written = Written::default();
    let files = set
        .write("runs.csv", |w| w.write_all(csv.as_bytes()))
        .and_then(|a| {
            set.write("sweep.json", |w| {
                serde_json::to_writer_pretty(&mut *w, &json)?;
                w.write_all(b"\n")
            })
            .map(|b| vec![a, b])
        })
        .map_err(OutputError::from);
    let result = files.and_then(|mut f| {
        if cfg.keep_trajectories {
            let text = sweep::trajectories_csv(sc.columns().names(), &runs);
            f.push(set.write("trajectories.csv", |w| w.write_all(text.as_bytes()))?);
        }
        written.files = f;
        if !a.output.no_plots {
            gpebo::sweep::figures(&set, &[(sc.observer, &runs)], &cfg.vary, &mut written)?;
        }
        set.commit().map_err(OutputError::from)
    });
    if let Err(e) = result {
        return write_error(&e);
    }
    for n in &written.notes {
        say!("note: {n}");
    }
    let written = written.files;
    match out.format {
        Format::Json => out.json(&json),
        _ => {
            let mut s = table(std::slice::from_ref(&summary));
            s.push_str(&crate::simulate::wrote(&written));
            out.print(&s);
        }
    }
    EXIT_OK
}

pub(crate) fn compare(out: &Output, a: &CompareArgs) -> u8 {
    let base = match load(out, &a.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let mut kinds = Vec::new();
    for name in a.with.split(',') {
        match ObserverKind::parse(name) {
            Some(k) if !kinds.contains(&k) => kinds.push(k),
            Some(_) => {}
            None => {
                say!(
                    "error: --with: unknown observer `{}` (use gpebo, ekf, ukf)",
                    name.trim()
                );
                return EXIT_INPUT;
            }
        }
    }
    let mut scenarios = Vec::new();
    for k in &kinds {
        match base.with_observer(*k) {
            Ok(s) => scenarios.push(s),
            Err(e) => {
                say!("error: {}: {e}", base.source);
                return EXIT_INPUT;
            }
        }
    }
    let cfg = match config(&base, &a.sweep) {
        Ok(c) => c,
        Err(e) => {
            say!("error: {e}");
            return EXIT_INPUT;
        }
    };
    let set = match begin(&a.output, COMPARE_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let names = state_names(&base);
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut summaries = Vec::new();
    let mut all_runs = Vec::new();
    let mut written = Vec::new();
    for sc in &scenarios {
        let runs = match run_sweep(out, sc, &cfg, a.sweep.threads, sc.observer.name()) {
            Ok(r) => r,
            Err(e) => {
                say!("error: {e}");
                return EXIT_FAILED;
            }
        };
        let csv = sweep::csv(&names, &cfg.vary, &runs);
        match set.write(&format!("runs-{}.csv", sc.observer.name()), |w| {
            w.write_all(csv.as_bytes())
        }) {
            Ok(p) => written.push(p),
            Err(e) => return write_error(&OutputError::File(e)),
        }
        if cfg.keep_trajectories {
            let text = sweep::trajectories_csv(sc.columns().names(), &runs);
            match set.write(&format!("trajectories-{}.csv", sc.observer.name()), |w| {
                w.write_all(text.as_bytes())
            }) {
                Ok(p) => written.push(p),
                Err(e) => return write_error(&OutputError::File(e)),
            }
        }
        summaries.push(SweepSummary::of(sc.observer, &runs, &cfg.vary));
        all_runs.push((sc.observer, runs));
    }
    let mut json = sweep::config_json(&base, &cfg);
    json.insert("observers".into(), serde_json::json!(summaries));
    let json = serde_json::Value::Object(json);
    match set.write("compare.json", |w| {
        serde_json::to_writer_pretty(&mut *w, &json)?;
        w.write_all(b"\n")
    }) {
        Ok(p) => written.push(p),
        Err(e) => return write_error(&OutputError::File(e)),
    }
    let mut figs = Written::default();
    if !a.output.no_plots {
        let results: Vec<(ObserverKind, &[RunOutcome])> =
            all_runs.iter().map(|(k, r)| (*k, r.as_slice())).collect();
        if let Err(e) = gpebo::sweep::figures(&set, &results, &cfg.vary, &mut figs) {
            return write_error(&e);
        }
    }
    written.extend(figs.files);
    if let Err(e) = set.commit() {
        return write_error(&OutputError::Set(e));
    }
    for n in &figs.notes {
        say!("note: {n}");
    }
    match out.format {
        Format::Json => out.json(&json),
        _ => {
            let mut s = table(&summaries);
            s.push_str(&crate::simulate::wrote(&written));
            out.print(&s);
        }
    }
    EXIT_OK
}
