//! Merging the outputs of a sharded sweep (`gpebo sweep --shard i/N` on N machines) into what
//! one unsharded run writes: the rows of `runs.csv` in the order of the run index (the same
//! bytes), and the statistics recomputed from them.

use super::spec::Vary;
use super::{Draw, RunOutcome, SweepSummary};
use crate::simulation::ObserverKind;

/// One shard's files, read.
#[derive(Clone, Debug)]
pub struct ShardFiles {
    /// Where they came from (for messages).
    pub origin: String,
    /// `runs.csv`.
    pub runs_csv: String,
    /// `sweep.json`.
    pub sweep_json: serde_json::Value,
}

/// The merged sweep.
#[derive(Clone, Debug)]
pub struct Merged {
    /// `runs.csv`, as one unsharded run writes it.
    pub runs_csv: String,
    /// `sweep.json` (with `"shard": null` and the statistics of all runs).
    pub sweep_json: serde_json::Value,
    /// The runs, in order (for the figures).
    pub runs: Vec<RunOutcome>,
    /// The specifications (for the figures).
    pub vary: Vec<Vary>,
    /// The observer.
    pub observer: ObserverKind,
    /// The statistics of all runs.
    pub summary: SweepSummary,
}

/// The keys of `sweep.json` every shard must share.
const SAME: [&str; 7] = [
    "scenario",
    "observer",
    "runs_total",
    "seed",
    "vary",
    "model_states",
    "model_parameters",
];

/// Merges the shards.
///
/// # Errors
///
/// No shard; shards of different sweeps (the key that differs is named); a run given twice or
/// missing (named, with the shard it belongs to); a `runs.csv` whose header or a row is not
/// what `gpebo sweep` writes (file and line).
pub fn merge(shards: &[ShardFiles]) -> Result<Merged, String> {
    let first = shards.first().ok_or("no shard to merge")?;
    for s in &shards[1..] {
        for k in SAME {
            if s.sweep_json[k] != first.sweep_json[k] {
                return Err(format!(
                    "{} and {} are not shards of one sweep: `{k}` is {} in one and {} in the other",
                    first.origin, s.origin, first.sweep_json[k], s.sweep_json[k]
                ));
            }
        }
    }
    let j = &first.sweep_json;
    let names = |k: &str| -> Vec<String> {
        j[k].as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    let states = names("model_states");
    let params = names("model_parameters");
    let st: Vec<&str> = states.iter().map(String::as_str).collect();
    let pa: Vec<&str> = params.iter().map(String::as_str).collect();
    let vary = names("vary")
        .iter()
        .map(|v| Vary::parse(v, &st, &pa).map_err(|e| format!("{}: {e}", first.origin)))
        .collect::<Result<Vec<_>, _>>()?;
    let observer = match j["observer"].as_str() {
        Some("ekf") => ObserverKind::Ekf,
        Some("ukf") => ObserverKind::Ukf,
        Some("gpebo") => ObserverKind::Gpebo,
        other => {
            return Err(format!(
                "{}: sweep.json names no observer ({other:?})",
                first.origin
            ))
        }
    };
    let total = j["runs_total"]
        .as_u64()
        .ok_or_else(|| format!("{}: sweep.json has no runs_total", first.origin))?
        as usize;
    let header = super::csv_header(&st, &vary)
        .iter()
        .map(|f| crate::escape::csv_field(f).into_owned())
        .collect::<Vec<_>>()
        .join(",");
    let mut rows: Vec<Option<(String, RunOutcome, &str)>> = vec![None; total];
    for s in shards {
        let mut lines = s.runs_csv.lines();
        if lines.next() != Some(header.as_str()) {
            return Err(format!(
                "{}: line 1: the header is not the one of this sweep (`{header}`)",
                s.origin
            ));
        }
        for (i, line) in lines.enumerate() {
            let o = parse_row(line, st.len(), &vary)
                .map_err(|e| format!("{}: line {}: {e}", s.origin, i + 2))?;
            let k = o.draw.run;
            if k >= total {
                return Err(format!(
                    "{}: line {}: run {k} is beyond the sweep's {total} runs",
                    s.origin,
                    i + 2
                ));
            }
            if let Some((_, _, other)) = &rows[k] {
                return Err(format!(
                    "run {k} is in {other} and in {} (a shard given twice?)",
                    s.origin
                ));
            }
            rows[k] = Some((line.to_string(), o, s.origin.as_str()));
        }
    }
    let missing: Vec<usize> = (0..total).filter(|k| rows[*k].is_none()).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(|k| k.to_string()).collect();
        return Err(format!(
            "{} of {total} runs are missing (runs {}{}): a shard was not given or did not finish",
            missing.len(),
            shown.join(", "),
            if missing.len() > 10 { ", …" } else { "" }
        ));
    }
    let mut csv = header;
    csv.push('\n');
    let mut runs = Vec::with_capacity(total);
    for (line, o, _) in rows.into_iter().flatten() {
        csv.push_str(&line);
        csv.push('\n');
        runs.push(o);
    }
    // The wall time is not in the rows: the shards' totals add up.
    let (steps, wall) = shards.iter().fold((0u64, 0.0), |(s, w), f| {
        let sum = &f.sweep_json["summary"];
        (
            s + sum["total_steps"].as_u64().unwrap_or(0),
            w + sum["total_wall_time"].as_f64().unwrap_or(0.0),
        )
    });
    let mut summary = SweepSummary::of(observer, &runs, &vary);
    summary.total_steps = steps;
    summary.total_wall_time = wall;
    summary.us_per_step = (steps > 0).then(|| 1e6 * wall / steps as f64);
    let mut json = j.clone();
    json["shard"] = serde_json::Value::Null;
    json["summary"] = serde_json::to_value(&summary).map_err(|e| e.to_string())?;
    Ok(Merged {
        summary,
        runs_csv: csv,
        sweep_json: json,
        runs,
        vary,
        observer,
    })
}

/// Splits one CSV line as [`super::csv_row`] writes it (fields quoted when they hold a comma
/// or a quote).
fn fields(line: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (false, ',') => out.push(std::mem::take(&mut cur)),
            (false, '"') if cur.is_empty() => quoted = true,
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cur.push('"');
            }
            (true, '"') => quoted = false,
            (_, c) => cur.push(c),
        }
    }
    if quoted {
        return Err("an unterminated quoted field".into());
    }
    out.push(cur);
    Ok(out)
}

fn parse_row(line: &str, n: usize, vary: &[Vary]) -> Result<RunOutcome, String> {
    let f = fields(line)?;
    let nparams = vary
        .iter()
        .filter(|v| matches!(v.target, super::Target::PlantParameter(_)))
        .count();
    let want = 1 + vary.len() + n + nparams + 9;
    if f.len() != want {
        return Err(format!("{} fields, expected {want}", f.len()));
    }
    let num = |s: &str| -> Result<f64, String> {
        s.parse::<f64>()
            .map_err(|_| format!("`{s}` is not a number"))
    };
    let opt = |s: &str| -> Result<Option<f64>, String> {
        if s.is_empty() {
            Ok(None)
        } else {
            num(s).map(Some)
        }
    };
    let int = |s: &str| -> Result<u64, String> {
        s.parse::<u64>()
            .map_err(|_| format!("`{s}` is not a whole number"))
    };
    let mut i = 0;
    let mut next = || {
        i += 1;
        &f[i - 1]
    };
    let run = int(next())? as usize;
    let levels = (0..vary.len())
        .map(|_| int(next()).map(|l| (l as usize).saturating_sub(1)))
        .collect::<Result<Vec<_>, _>>()?;
    let x0_hat = (0..n).map(|_| num(next())).collect::<Result<Vec<_>, _>>()?;
    let parameters = vary
        .iter()
        .filter_map(|v| match &v.target {
            super::Target::PlantParameter(p) => Some(p.clone()),
            _ => None,
        })
        .map(|p| num(next()).map(|v| (p, v)))
        .collect::<Result<Vec<_>, _>>()?;
    let noise_seed = int(next())?;
    let initial_error = num(next())?;
    let converged = match next().as_str() {
        "true" => true,
        "false" => false,
        other => return Err(format!("`{other}` is not true or false")),
    };
    let t_1pct = opt(next())?;
    let t_01pct = opt(next())?;
    let final_error = num(next())?;
    let max_abs_u = num(next())?;
    let failure_time = opt(next())?;
    let failure = Some(next().clone()).filter(|s| !s.is_empty());
    Ok(RunOutcome {
        draw: Draw {
            run,
            levels,
            x0_hat,
            parameters,
            noise_seed,
        },
        initial_error,
        converged,
        t_1pct,
        t_01pct,
        final_error,
        max_abs_u,
        failure,
        failure_time,
        steps: 0,
        wall_time: 0.0,
        trajectory: None,
    })
}
