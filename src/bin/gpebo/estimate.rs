//! `gpebo estimate`: the states of a model from a logged CSV, online or in batch.

use crate::cli::{say, EstimateArgs, Output, EXIT_FAILED, EXIT_INPUT, EXIT_OK};
use crate::simulate::{begin, write_error, wrote};
use gpebo::data::{Interp, LogHeader, LogReader, LogSpec, LogSummary, LogWriter};
use gpebo::design::Design;
use gpebo::estimation::EstimatorConfig;
use gpebo::files::SetKind;
use gpebo::observer::{Hold, Observer, OnlineConfig, Via};
use gpebo::offline::{self, BatchConfig, OfflineError, Reconstructor, Spill};
use gpebo::report::Format;
use gpebo::simulation::output::OutputError;
use serde_json::{json, Value};
use std::path::Path;

/// The files `estimate` writes (replaced as a set).
const ESTIMATE_SET: SetKind = SetKind {
    own: &[
        "estimate.csv",
        "summary.json",
        "estimate.png",
        "estimate.svg",
    ],
};

/// Most points of a figure's series: a long log is thinned (every k-th sample) for the
/// figure, so its memory does not grow with the log.
const FIGURE_POINTS: usize = 4000;

/// Default gains of `--estimator KIND`, as an `[estimator]` table (parsed by the same code
/// as a scenario's). They are a starting point, not a tuning: the right gains depend on
/// the scale of ψ; give your own with `--config`.
fn default_table(kind: &str) -> Option<&'static str> {
    Some(match kind {
        "finite-time" => "[estimator]\nkind = \"finite-time\"\n",
        "gradient" => "[estimator]\nkind = \"gradient\"\ngamma = 1.0\n",
        "ls" => "[estimator]\nkind = \"ls\"\ngamma = 1.0\nchi0 = 1.0\nf0 = 1.0\n",
        "ls+drem" | "drem" => {
            "[estimator]\nkind = \"ls+drem\"\ngamma = 1.0\nchi0 = 1.0\nf0 = 1.0\ngamma_i = 1.0\n"
        }
        "kreisselmeier+drem" => {
            "[estimator]\nkind = \"kreisselmeier+drem\"\na = 1.0\ngamma_i = 1.0\n"
        }
        _ => return None,
    })
}

/// Keeps at most about [`FIGURE_POINTS`] samples of a stream: every `stride`-th, the stride
/// doubling whenever the buffer is full.
struct Thin {
    stride: usize,
    seen: usize,
    t: Vec<f64>,
    cols: Vec<Vec<f64>>,
}

impl Thin {
    fn new(n: usize) -> Thin {
        Thin {
            stride: 1,
            seen: 0,
            t: Vec::new(),
            cols: vec![Vec::new(); n],
        }
    }

    fn push(&mut self, t: f64, v: &[f64]) {
        if self.seen % self.stride == 0 {
            self.t.push(t);
            for (c, x) in self.cols.iter_mut().zip(v) {
                c.push(*x);
            }
            if self.t.len() >= 2 * FIGURE_POINTS {
                let keep = |v: &mut Vec<f64>| {
                    let w: Vec<f64> = v.iter().step_by(2).copied().collect();
                    *v = w;
                };
                keep(&mut self.t);
                self.cols.iter_mut().for_each(keep);
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }
}

/// What the parsed flags give.
struct Plan {
    spec: LogSpec,
    online: OnlineConfig,
    xi0: Vec<f64>,
    window: Option<(f64, f64)>,
    interp: Interp,
}

fn usage(msg: String) -> u8 {
    say!("error: {msg}");
    EXIT_INPUT
}

fn plan(a: &EstimateArgs, d: &Design) -> Result<Plan, u8> {
    let mut spec = LogSpec::default()
        .with_time(a.time.clone())
        .with_allow_gaps(a.allow_gaps);
    if let Some(dl) = &a.delimiter {
        let c = match dl.as_str() {
            "," => b',',
            ";" => b';',
            "tab" | "\t" | "\\t" => b'\t',
            other => {
                return Err(usage(format!(
                    "--delimiter `{other}`: use `,`, `;` or `tab`"
                )))
            }
        };
        spec = spec.with_delimiter(c);
    }
    let m = &d.model;
    let signals: Vec<&str> = m
        .inputs
        .iter()
        .chain(&m.outputs)
        .map(|s| m.name_of(*s))
        .collect();
    for entry in &a.map {
        let Some((sig, col)) = entry.split_once('=') else {
            return Err(usage(format!(
                "--map `{entry}`: write SIGNAL=COLUMN, e.g. --map y=coil_current"
            )));
        };
        let (sig, col) = (sig.trim(), col.trim());
        if !signals.contains(&sig) {
            return Err(usage(format!(
                "--map `{entry}`: the model has no input or output `{sig}` (it has {})",
                signals.join(", ")
            )));
        }
        spec = spec.with_map(sig, col);
    }
    let interp: Interp = a
        .interp
        .parse()
        .map_err(|e| usage(format!("--interp: {e}")))?;
    let hold = match interp {
        Interp::ZeroOrderHold => Hold::ZeroOrder,
        Interp::Linear => Hold::Linear,
    };
    if let Some(h) = a.max_step {
        if !(h > 0.0 && h.is_finite()) {
            return Err(usage(format!(
                "--max-step must be a positive number, got {h}"
            )));
        }
    }
    let online = OnlineConfig::default().hold(hold).max_step(a.max_step);
    let nz = d.immersion.nz();
    let coords = || {
        d.immersion
            .z
            .iter()
            .map(|e| e.to_text(&m.symbols))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let xi0 = match &a.xi0 {
        None => vec![0.0; nz],
        Some(text) => {
            let v: Result<Vec<f64>, _> = text.split(',').map(|x| x.trim().parse::<f64>()).collect();
            match v {
                Ok(v) if v.len() == nz && v.iter().all(|x| x.is_finite()) => v,
                Ok(v) if v.len() != nz => {
                    return Err(usage(format!(
                        "--xi0 has {} values; the design needs {nz}, one per coordinate of z = ({})",
                        v.len(),
                        coords()
                    )))
                }
                _ => {
                    return Err(usage(format!(
                        "--xi0 `{text}`: give {nz} finite numbers separated by commas, one per coordinate of z = ({})",
                        coords()
                    )))
                }
            }
        }
    };
    let window = match &a.window {
        None => None,
        Some(text) => {
            let v: Vec<Option<f64>> = text.split(',').map(|x| x.trim().parse().ok()).collect();
            match v.as_slice() {
                [Some(t0), Some(t1)] if t0.is_finite() && t1.is_finite() && t0 < t1 => {
                    Some((*t0, *t1))
                }
                _ => return Err(usage(format!("--window `{text}`: give t0,t1 with t0 < t1"))),
            }
        }
    };
    Ok(Plan {
        spec,
        online,
        xi0,
        window,
        interp,
    })
}

fn estimator(out: &Output, a: &EstimateArgs, d: &Design) -> Result<EstimatorConfig, u8> {
    let m = d.regression.g.len();
    if let Some(path) = &a.config {
        let src = gpebo::diagnostics::read_text(path, 1 << 20).map_err(|e| out.input_error(&e))?;
        return gpebo::simulation::estimator_from_toml(&path.display().to_string(), &src, d)
            .map_err(|e| out.input_error(&e));
    }
    match &a.estimator {
        None => Ok(EstimatorConfig::finite_time(m)),
        Some(kind) => {
            let Some(table) = default_table(kind) else {
                return Err(usage(format!(
                    "--estimator `{kind}`: {}",
                    gpebo::estimation::EstimatorKind::names_help()
                )));
            };
            let src = std::sync::Arc::new(table.to_string());
            gpebo::simulation::estimator_from_toml("--estimator", &src, d)
                .map_err(|e| out.input_error(&e))
        }
    }
}

/// Names of the model's signals.
fn names(d: &Design) -> (Vec<String>, Vec<String>, Vec<String>) {
    let m = &d.model;
    let f = |v: &[gpebo::expr::SymId]| v.iter().map(|s| m.name_of(*s).to_string()).collect();
    (f(&m.states), f(&m.inputs), f(&m.outputs))
}

fn open(out: &Output, d: &Design, data: &Path, spec: &LogSpec) -> Result<LogReader, u8> {
    let (_, inputs, outputs) = names(d);
    let i: Vec<&str> = inputs.iter().map(String::as_str).collect();
    let o: Vec<&str> = outputs.iter().map(String::as_str).collect();
    LogReader::open(data, spec, &i, &o).map_err(|e| out.input_error(&e))
}

/// A failure inside the streamed pass, carried out of the writer's closure.
enum Stop {
    Offline(OfflineError),
}

fn stop_code(out: &Output, s: Stop) -> u8 {
    match s {
        Stop::Offline(OfflineError::Input(e)) => out.input_error(&e),
        Stop::Offline(OfflineError::Observer(e)) => usage(format!("{e}")),
        Stop::Offline(e @ OfflineError::NotSupported(_)) => {
            say!("error: --batch: {e}");
            EXIT_FAILED
        }
        Stop::Offline(e) => {
            say!("error: {e}");
            say!("note: nothing was written");
            EXIT_FAILED
        }
    }
}

pub(crate) fn run(out: &Output, a: &EstimateArgs) -> u8 {
    crate::cli::with_model(out, &a.model, |model| {
        let d = match gpebo::design::design(model, &a.model.options()) {
            Ok(d) => d,
            Err(e) => return crate::cli::design_error(out, model, e),
        };
        if !d.verified() {
            say!(
                "error: the design of {} did not pass verification (run `gpebo design` to see why)",
                model.path
            );
            return EXIT_FAILED;
        }
        estimate(out, a, &d)
    })
}

fn state_notes(d: &Design) -> Vec<Value> {
    let m = &d.model;
    let rc = &d.reconstruction;
    m.states
        .iter()
        .enumerate()
        .map(|(i, s)| {
            json!({"state": m.name_of(*s), "via": rc.states[i].via.as_str(), "delivered": rc.states[i].via != Via::None, "note": rc.states[i].note})
        })
        .collect()
}

fn log_json(r: &LogReader, s: &LogSummary, a: &EstimateArgs, p: &Plan) -> Value {
    json!({
        "file": a.data.display().to_string(),
        "rows": s.rows,
        "t_first": s.t_first,
        "t_last": s.t_last,
        "median_step": s.median_step,
        "max_step": s.max_step.map(|(h, line)| json!({"step": h, "line": line})),
        "delimiter": (r.delimiter() as char).to_string(),
        "ignored_columns": r.ignored(),
        "interp": p.interp.name(),
        "max_integration_step": a.max_step,
    })
}

fn estimate(out: &Output, a: &EstimateArgs, d: &Design) -> u8 {
    let p = match plan(a, d) {
        Ok(p) => p,
        Err(c) => return c,
    };
    if a.batch {
        if let Err(e) = offline::check_batch(d) {
            return stop_code(out, Stop::Offline(e));
        }
    }
    let est = if a.batch {
        None
    } else {
        match estimator(out, a, d) {
            Ok(e) => Some(e),
            Err(c) => return c,
        }
    };
    // The folder is checked and locked before the work; committed only after the whole log
    // was read, so bad data leaves it as it was.
    let set = match begin(&a.output, ESTIMATE_SET) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let mut reader = match open(out, d, &a.data, &p.spec) {
        Ok(r) => r,
        Err(c) => return c,
    };
    let ignored = reader.ignored().to_vec();
    if !ignored.is_empty() && !out.quiet {
        say!(
            "note: {}: ignoring the columns {}",
            a.data.display(),
            ignored.join(", ")
        );
    }
    let (states, inputs, outputs) = names(d);
    let delivered: Vec<usize> = d.reconstruction.delivered();
    let nz = d.immersion.nz();
    let (mut u, mut y) = (vec![0.0; inputs.len()], vec![0.0; outputs.len()]);

    let summary;
    let mut thin;
    let mut lines = Vec::new();
    if let Some(est) = est {
        // Online.
        let mut obs = match Observer::with_xi0(d, &est, &p.xi0) {
            Ok(o) => o.with_config(p.online.clone()),
            Err(e) => return usage(format!("{e}")),
        };
        let mut cols: Vec<String> = delivered
            .iter()
            .map(|&i| format!("{}_hat", states[i]))
            .collect();
        cols.extend((1..=nz).map(|j| format!("theta{j}_hat")));
        cols.extend(outputs.iter().cloned());
        cols.extend(inputs.iter().cloned());
        thin = Thin::new(delivered.len());
        let mut stop = None;
        let mut growth = gpebo::excitation::PhiGrowth::new();
        let mut row = vec![0.0; cols.len()];
        let written = set.write("estimate.csv", |w| {
            let refs: Vec<&str> = cols.iter().map(String::as_str).collect();
            let mut lw = LogWriter::new(w, &LogHeader::new(&[], &[]).with_extra(&refs))?;
            loop {
                let t = match reader.next_into(&mut u, &mut y) {
                    Ok(Some(t)) => t,
                    Ok(None) => break,
                    Err(e) => {
                        stop = Some(Stop::Offline(OfflineError::Input(e)));
                        return Err(std::io::Error::other("stopped"));
                    }
                };
                if let Err(source) = obs.update(t, &u, &y) {
                    // Φ at the last good sample explains the failure when it has grown.
                    let t0 = obs.time();
                    if let (Some(g), Some(t0)) = (obs.inner().as_gpebo(), t0) {
                        growth.observe(t0, g.phi());
                    }
                    stop = Some(Stop::Offline(OfflineError::Update { t, source }));
                    return Err(std::io::Error::other("stopped"));
                }
                let x = obs.x_hat();
                let mut k = 0;
                for &i in &delivered {
                    row[k] = x[i];
                    k += 1;
                }
                thin.push(t, &row[..delivered.len()]);
                for &v in obs.theta_hat().iter().chain(&y).chain(&u) {
                    row[k] = v;
                    k += 1;
                }
                lw.row(t, &[], &[], &row)?;
            }
            lw.finish().map(drop)
        });
        if let Some(s) = stop {
            let code = stop_code(out, s);
            if let Some(b) = growth.blame() {
                say!("note: {b}");
            }
            return code;
        }
        let csv = match written {
            Ok(p) => p,
            Err(e) => return write_error(&OutputError::File(e)),
        };
        let ls = reader.summary();
        let m = &d.model;
        summary = json!({
            "mode": "online",
            "model": m.name,
            "model_file": m.path,
            "estimator": est.kind().name(),
            "xi0": p.xi0,
            "log": log_json(&reader, &ls, a, &p),
            "states": state_notes(d),
            "final": {
                "t": ls.t_last,
                "x_hat": delivered.iter().map(|&i| json!({"state": states[i], "value": obs.x_hat()[i]})).collect::<Vec<_>>(),
                "theta_hat": obs.theta_hat(),
            },
        });
        lines.push(format!(
            "{}: online ({}) over {} samples, t = {} … {}",
            m.name,
            est.kind().name(),
            ls.rows,
            gpebo::escape::num(ls.t_first),
            gpebo::escape::num(ls.t_last)
        ));
        for &i in &delivered {
            lines.push(format!(
                "  {}_hat(t_end) = {}",
                states[i],
                gpebo::escape::num(obs.x_hat()[i])
            ));
        }
        let mut files = vec![csv];
        return finish(out, a, d, set, summary, thin, None, lines, &mut files);
    }

    // Batch: pass 1 (the fit), then pass 2 over the log again (x̂ and its band).
    let cfg = BatchConfig::default()
        .online(p.online.clone())
        .window(p.window);
    // Pass 1 keeps each sample and the GPEBO's state after it in a temporary file, so that
    // pass 2 neither parses nor integrates the log again (if the file cannot be made or grows
    // past its limit, pass 2 reads the log again).
    let mut spill = Spill::for_design(d, &p.xi0, offline::SPILL_LIMIT).ok();
    let f = match offline::fit_spilling(d, &p.xi0, &cfg, &mut reader, spill.as_mut()) {
        Ok(f) => f,
        Err(e) => return stop_code(out, Stop::Offline(e)),
    };
    if f.used == 0 {
        return usage("--window: no sample of the log lies inside it".into());
    }
    let ls = reader.summary();
    // A separable regression: θ from the over-parameterised G, then Gauss–Newton on θ itself
    // (on pass 1's sums, no further pass); x̂ and the bands then come from its θ̂, cov(θ̂).
    let mut gn = None;
    let mut theta_ls = None;
    if d.regression.kind == gpebo::regression::Kind::Separable {
        let th0 = match offline::theta_of_eta(d, &p.xi0, &f.fit.eta) {
            Ok(t) => t,
            Err(e) => return stop_code(out, Stop::Offline(e)),
        };
        match offline::gauss_newton(d, &p.xi0, &cfg, &f, &th0) {
            Ok(g) => gn = Some(g),
            Err(e) => {
                if !out.quiet {
                    say!("note: Gauss–Newton on θ not done ({e}); θ from the least-squares G(θ)");
                }
            }
        }
        theta_ls = Some(th0);
    }
    let rec_fit = match &gn {
        Some(g) => g.as_fit(d, &p.xi0, &f.fit),
        None => f.fit.clone(),
    };
    let mut rec = match Reconstructor::new(d, &p.xi0, &cfg, &rec_fit) {
        Ok(r) => r,
        Err(e) => return stop_code(out, Stop::Offline(e)),
    };
    let mut spilled = spill.and_then(Spill::into_reader);
    let mut again = None;
    if spilled.is_none() {
        again = match open(out, d, &a.data, &p.spec) {
            Ok(r) => Some(r),
            Err(c) => return c,
        };
    }
    let mut s_row = vec![0.0; rec.state_len()];
    let mut cols = Vec::new();
    for &i in &delivered {
        cols.push(format!("{}_hat", states[i]));
        cols.push(format!("{}_hat_lo", states[i]));
        cols.push(format!("{}_hat_hi", states[i]));
    }
    cols.extend(outputs.iter().cloned());
    cols.extend(inputs.iter().cloned());
    thin = Thin::new(3 * delivered.len());
    let mut stop = None;
    let mut row = vec![0.0; cols.len()];
    let mut widest = vec![0.0f64; states.len()];
    let written = set.write("estimate.csv", |w| {
        let refs: Vec<&str> = cols.iter().map(String::as_str).collect();
        let mut lw = LogWriter::new(w, &LogHeader::new(&[], &[]).with_extra(&refs))?;
        loop {
            let next = match (&mut spilled, &mut again) {
                (Some(sp), _) => sp
                    .next_row(&mut u, &mut y, &mut s_row)
                    .map(|t| t.map(|t| (t, true))),
                (None, Some(r)) => match r.next_into(&mut u, &mut y) {
                    Ok(t) => Ok(t.map(|t| (t, false))),
                    Err(e) => {
                        stop = Some(Stop::Offline(OfflineError::Input(e)));
                        return Err(std::io::Error::other("stopped"));
                    }
                },
                (None, None) => unreachable!("one source for pass 2"),
            };
            let (t, from_spill) = match next? {
                Some(x) => x,
                None => break,
            };
            let done = if from_spill {
                rec.update_at_state(t, &u, &y, &s_row)
            } else {
                rec.update(t, &u, &y)
            };
            if let Err(e) = done {
                stop = Some(Stop::Offline(e));
                return Err(std::io::Error::other("stopped"));
            }
            let (x, h) = (rec.x_hat(), rec.half_width());
            let mut k = 0;
            for &i in &delivered {
                row[k] = x[i];
                row[k + 1] = x[i] - h[i];
                row[k + 2] = x[i] + h[i];
                widest[i] = widest[i].max(h[i]);
                k += 3;
            }
            thin.push(t, &row[..3 * delivered.len()]);
            for &v in y.iter().chain(&u) {
                row[k] = v;
                k += 1;
            }
            lw.row(t, &[], &[], &row)?;
        }
        lw.finish().map(drop)
    });
    if let Some(s) = stop {
        return stop_code(out, s);
    }
    let csv = match written {
        Ok(p) => p,
        Err(e) => return write_error(&OutputError::File(e)),
    };
    let fit = &f.fit;
    let statements = offline::undetermined_statements(d, &rec_fit, &rec.undetermined_dependence());
    // The bands assume independent residuals; say so when the log contradicts it.
    let correlated = rec
        .residuals()
        .lag1_autocorrelation()
        .filter(|rho| *rho > gpebo::estimation::CORRELATED_RESIDUALS.max(4.0 / (f.used.max(1) as f64).sqrt()))
        .map(|rho| {
            let k = rec.residuals().band_inflation().unwrap_or(f64::INFINITY);
            format!(
                "warning: the residuals are correlated from sample to sample (lag-1 autocorrelation {:.3}; independent noise gives about ±{:.3} here), so the ±2σ bands, which assume independent residuals, are too narrow: by about {:.2}× if the residuals are an AR(1) process, by more if they carry a systematic error. Usual causes: a zero-order hold too coarse for the signals (try --interp linear or a finer log), noise of y entering W(y,u) and L(y,u) (it is integrated into ξ and Φ), or a model that does not fit the data",
                rho,
                2.0 / (f.used.max(1) as f64).sqrt(),
                k
            )
        });
    let theta_cov = rec.theta_covariance();
    let reg = &d.regression;
    let m = &d.model;
    let finite_or_null = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    let theta_hat = rec.theta_hat().to_vec();
    let theta_rows: Vec<Value> = (0..nz)
        .map(|j| {
            let est = reg.theta_in_g[j].is_some()
                || reg.initial_in_g[j].is_some()
                || reg.recovery.iter().any(|r| r.theta == j);
            let hw = theta_cov.as_ref().map(|(_, h)| h[j]);
            json!({
                "name": format!("theta{}", j + 1),
                "coordinate": d.immersion.z[j].to_text(&m.symbols),
                "estimated": est,
                "value": theta_hat[j],
                "half_width_2sigma": hw.map(finite_or_null),
                "determined": est && hw.is_none_or_finite(),
            })
        })
        .collect();
    let eta_rows: Vec<Value> = (0..fit.eta.len())
        .map(|k| {
            json!({
                "entry": offline::g_entry_name(d, k),
                "value": fit.eta[k],
                "half_width_2sigma": fit.half_width.as_ref().map(|h| finite_or_null(h[k])),
                "determined": !fit.undetermined.contains(&k),
            })
        })
        .collect();
    summary = json!({
        "mode": "batch",
        "model": m.name,
        "model_file": m.path,
        "regression": reg.kind.as_str(),
        "gauss_newton": match (&gn, &theta_ls) {
            (Some(g), Some(t0)) => json!({
                "done": true,
                "iterations": g.iterations,
                "converged": g.converged,
                "rss_start": g.rss_start,
                "rss": g.rss,
                "theta_least_squares": t0,
                "parameters": g.params.iter().map(|j| format!("theta{}", j + 1)).collect::<Vec<_>>(),
            }),
            _ => json!({
                "done": false,
                "why": if d.regression.kind == gpebo::regression::Kind::Separable {
                    "the refinement failed: θ comes from the least-squares G(θ) as the runtime maps it"
                } else {
                    "a linear regression: the least-squares θ is already the minimiser"
                },
            }),
        },
        "xi0": p.xi0,
        "window": p.window.map(|(a, b)| vec![a, b]),
        "log": log_json(&reader, &ls, a, &p),
        "samples_in_fit": f.used,
        "states": state_notes(d),
        "theta": theta_rows,
        "eta": eta_rows,
        "residual_rms": fit.residual_rms,
        "rss": fit.rss,
        "rss_rounding": fit.rss_rounding,
        "sigma2": fit.sigma2,
        "dof": fit.dof,
        "rank": fit.rank,
        "condition": finite_or_null(fit.condition),
        "condition_equilibrated": finite_or_null(fit.condition_equilibrated),
        "cov_eta": fit.cov,
        "cov_theta": theta_cov.as_ref().map(|(c, _)| c.clone()),
        "unexcited": fit.unexcited.iter().map(|u| json!({
            "direction": u.direction,
            "relative_eigenvalue": u.relative_eigenvalue,
            "entries": u.direction.iter().enumerate().filter(|(_, x)| x.abs() > 1e-6).map(|(k, _)| offline::g_entry_name(d, k)).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "undetermined": statements,
        "residual_lag1_autocorrelation": rec.residuals().lag1_autocorrelation(),
        "band_inflation_ar1": rec.residuals().band_inflation().map(finite_or_null),
        "bands_assume_independent_residuals": correlated.is_none(),
        "x_hat_half_width_max": delivered.iter().map(|&i| json!({"state": states[i], "max_2sigma": finite_or_null(widest[i])})).collect::<Vec<_>>(),
    });
    lines.push(format!(
        "{}: batch fit over {} of {} samples, t = {} … {}; residual rms {}, condition {}",
        m.name,
        f.used,
        ls.rows,
        gpebo::escape::num(ls.t_first),
        gpebo::escape::num(ls.t_last),
        gpebo::escape::num(fit.residual_rms),
        gpebo::escape::num(fit.condition)
    ));
    if let Some(g) = &gn {
        lines.push(format!(
            "  θ refined by Gauss–Newton on θ itself ({} step{}{}): sum of squares {} → {}",
            g.iterations,
            if g.iterations == 1 { "" } else { "s" },
            if g.converged { "" } else { ", not converged" },
            gpebo::escape::num(g.rss_start),
            gpebo::escape::num(g.rss)
        ));
    }
    for (j, th) in theta_hat.iter().enumerate() {
        let hw = theta_cov.as_ref().map_or(f64::NAN, |(_, h)| h[j]);
        let band = if hw.is_finite() {
            format!("± {} (2σ)", gpebo::escape::num(hw))
        } else if hw.is_infinite() {
            "not determined by this log".into()
        } else {
            "(no band: no degree of freedom left for the noise)".into()
        };
        lines.push(format!(
            "  theta{} = {} {band}",
            j + 1,
            gpebo::escape::num(*th)
        ));
    }
    for s in &statements {
        lines.push(format!("  {s}"));
    }
    if let Some(w) = &correlated {
        lines.push(format!("  {w}"));
    }
    let mut files = vec![csv];
    finish(out, a, d, set, summary, thin, Some(()), lines, &mut files)
}

trait NoneOrFinite {
    fn is_none_or_finite(&self) -> bool;
}

impl NoneOrFinite for Option<f64> {
    fn is_none_or_finite(&self) -> bool {
        self.map_or(true, f64::is_finite)
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    out: &Output,
    a: &EstimateArgs,
    d: &Design,
    set: gpebo::files::OutputSet,
    summary: Value,
    thin: Thin,
    band: Option<()>,
    mut lines: Vec<String>,
    files: &mut Vec<std::path::PathBuf>,
) -> u8 {
    let mut notes = Vec::new();
    let m = &d.model;
    for i in d.reconstruction.not_delivered() {
        notes.push(format!(
            "{} is not estimated (not delivered by this observer): {}",
            m.name_of(m.states[i]),
            d.reconstruction.states[i].note
        ));
    }
    match set.write("summary.json", |w| {
        serde_json::to_writer_pretty(&mut *w, &summary)?;
        w.write_all(b"\n")
    }) {
        Ok(p) => files.push(p),
        Err(e) => return write_error(&OutputError::File(e)),
    }
    if !a.output.no_plots && !thin.t.is_empty() {
        match figure(d, &thin, band.is_some(), set.staging()) {
            Ok(f) => files.extend(
                f.iter()
                    .filter_map(|f| f.file_name())
                    .map(|n| set.final_path(&n.to_string_lossy())),
            ),
            Err(gpebo::plot::PlotError::Io { path, source }) => {
                return write_error(&OutputError::File(gpebo::files::FileError { path, source }))
            }
            Err(e) => notes.push(format!("figure estimate skipped: {e}")),
        }
    }
    if let Err(e) = set.commit() {
        return write_error(&OutputError::Set(e));
    }
    for n in &notes {
        say!("note: {n}");
    }
    match out.format {
        Format::Json => {
            let mut v = summary;
            if let Some(o) = v.as_object_mut() {
                o.insert(
                    "files".into(),
                    files.iter().map(|p| p.display().to_string()).collect(),
                );
            }
            out.json(&v);
        }
        _ => {
            lines.push(wrote(files).trim_end().to_string());
            out.print(&lines.join("\n"));
        }
    }
    EXIT_OK
}

/// One panel per delivered state: x̂ (and, in batch, its ±2σ band as two lines where it is
/// finite).
fn figure(
    d: &Design,
    thin: &Thin,
    band: bool,
    dir: &Path,
) -> Result<Vec<std::path::PathBuf>, gpebo::plot::PlotError> {
    use gpebo::plot::{Figure, Panel, Series};
    let m = &d.model;
    let delivered = d.reconstruction.delivered();
    let per = if band { 3 } else { 1 };
    let mut panels = Vec::new();
    for (q, &i) in delivered
        .iter()
        .enumerate()
        .take(gpebo::simulation::output::MAX_PANELS)
    {
        let name = m.name_of(m.states[i]);
        let mut series = vec![Series {
            label: format!("{name} estimate"),
            values: &thin.cols[per * q],
        }];
        if band {
            let lo = &thin.cols[per * q + 1];
            let hi = &thin.cols[per * q + 2];
            if lo.iter().chain(hi).all(|v| v.is_finite()) {
                series.push(Series {
                    label: "−2σ".into(),
                    values: lo,
                });
                series.push(Series {
                    label: "+2σ".into(),
                    values: hi,
                });
            }
        }
        if series[0].values.iter().all(|v| v.is_finite()) {
            panels.push(Panel {
                title: String::new(),
                y_label: name.to_string(),
                series,
            });
        }
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    let height = (300 * panels.len() as u32).clamp(400, 16000);
    let fig = Figure {
        title: format!(
            "{}: estimated states{}",
            gpebo::escape::shorten(&m.name, 60),
            if band { " (batch, ±2σ)" } else { " (online)" }
        ),
        x_label: "t [s]".into(),
        time: &thin.t,
        panels,
        width: 1200,
        height,
    };
    gpebo::plot::write_figure(&fig, &dir.join("estimate"))
}
