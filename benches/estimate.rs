//! `gpebo estimate` on a logged CSV, as the command runs it but in-process: a 10⁵-row maglev
//! log (1 s sampled every 10 µs, the corrected scenario's closed loop) is simulated and
//! written as CSV into memory in the setup; each iteration parses it, runs the estimator and
//! writes the estimate CSV into a sink.
//!
//! - `estimate/online_ls_drem`: the `Observer` with the scenario's LS+DREM, one RK4 step per
//!   row (what `gpebo estimate maglev --data log.csv --config scenarios/maglev.toml` does).
//! - `estimate/batch`: pass 1 (normal equations, the GPEBO state spilled to a temporary
//!   file), the solve, Gauss–Newton on θ, pass 2 from the spill with the ±2σ bands (what
//!   `--batch` does).
//!
//! Run: `cargo bench --bench estimate` (the setup simulates for a few seconds first).

use criterion::{criterion_group, criterion_main, Criterion};
use gpebo::data::{LogHeader, LogReader, LogSpec, LogWriter};
use gpebo::offline::{self, BatchConfig, Reconstructor, Spill};
use gpebo::simulation::{run, Recorder, Scenario, ScenarioFile};
use gpebo::{Design, Observer};
use std::io::Write;
use std::path::Path;

const ROWS_T_END: f64 = 1.0;
const SAMPLE: f64 = 1e-5;

/// The log of `t, u, y` as `gpebo simulate --log` writes it (without the true states).
fn log(sc: &Scenario) -> Vec<u8> {
    let d = &sc.design;
    let cols = gpebo::Columns::of(d);
    let mut rec = Recorder::default();
    run(sc, &mut [&mut rec]).1.unwrap();
    let (t, u, y) = (rec.column(0), rec.column(cols.u(0)), rec.column(cols.y(0)));
    let mut lw = LogWriter::new(Vec::new(), &LogHeader::new(&["u"], &["y"])).unwrap();
    for k in 0..t.len() {
        lw.row(t[k], &[u[k]], &[y[k]], &[]).unwrap();
    }
    lw.finish().unwrap()
}

fn reader(csv: &[u8]) -> LogReader<&[u8]> {
    LogReader::from_reader("maglev.csv", csv, &LogSpec::default(), &["u"], &["y"]).unwrap()
}

fn online(d: &Design, sc: &Scenario, csv: &[u8]) -> u64 {
    let mut obs = Observer::with_xi0(d, &sc.estimator, &sc.xi0).unwrap();
    let mut r = reader(csv);
    let cols = [
        "x1_hat",
        "x2_hat",
        "x3_hat",
        "theta1_hat",
        "theta2_hat",
        "theta3_hat",
        "theta4_hat",
        "y",
        "u",
    ];
    let mut w =
        LogWriter::new(std::io::sink(), &LogHeader::new(&[], &[]).with_extra(&cols)).unwrap();
    let (mut u, mut y) = ([0.0], [0.0]);
    let mut row = [0.0; 9];
    while let Some(t) = r.next_into(&mut u, &mut y).unwrap() {
        obs.update(t, &u, &y).unwrap();
        row[..3].copy_from_slice(obs.x_hat());
        row[3..7].copy_from_slice(obs.theta_hat());
        row[7] = y[0];
        row[8] = u[0];
        w.row(t, &[], &[], &row).unwrap();
    }
    w.rows()
}

fn batch(d: &Design, sc: &Scenario, csv: &[u8]) -> u64 {
    let cfg = BatchConfig::default();
    let mut r = reader(csv);
    let mut spill = Spill::for_design(d, &sc.xi0, offline::SPILL_LIMIT).unwrap();
    let f = offline::fit_spilling(d, &sc.xi0, &cfg, &mut r, Some(&mut spill)).unwrap();
    let th0 = offline::theta_of_eta(d, &sc.xi0, &f.fit.eta).unwrap();
    let gn = offline::gauss_newton(d, &sc.xi0, &cfg, &f, &th0).unwrap();
    let rf = gn.as_fit(d, &sc.xi0, &f.fit);
    let mut rec = Reconstructor::new(d, &sc.xi0, &cfg, &rf).unwrap();
    let mut sp = spill.into_reader().unwrap();
    let cols = [
        "x1_hat",
        "x1_hat_lo",
        "x1_hat_hi",
        "x2_hat",
        "x2_hat_lo",
        "x2_hat_hi",
        "x3_hat",
        "x3_hat_lo",
        "x3_hat_hi",
        "y",
        "u",
    ];
    let mut w =
        LogWriter::new(std::io::sink(), &LogHeader::new(&[], &[]).with_extra(&cols)).unwrap();
    let (mut u, mut y) = ([0.0], [0.0]);
    let mut s = vec![0.0; rec.state_len()];
    let mut row = [0.0; 11];
    while let Some(t) = sp.next_row(&mut u, &mut y, &mut s).unwrap() {
        rec.update_at_state(t, &u, &y, &s).unwrap();
        let (x, h) = (rec.x_hat(), rec.half_width());
        for i in 0..3 {
            row[3 * i] = x[i];
            row[3 * i + 1] = x[i] - h[i];
            row[3 * i + 2] = x[i] + h[i];
        }
        row[9] = y[0];
        row[10] = u[0];
        w.row(t, &[], &[], &row).unwrap();
    }
    w.rows()
}

fn estimate(c: &mut Criterion) {
    let mut sc =
        Scenario::resolve(ScenarioFile::read(Path::new("scenarios/maglev.toml")).unwrap()).unwrap();
    sc.t_end = ROWS_T_END;
    sc.sample = SAMPLE;
    let csv = log(&sc);
    let d = sc.design.clone();
    let rows = online(&d, &sc, &csv);
    let _ = std::io::stderr().write_all(
        format!(
            "estimate bench: a {rows}-row maglev log, {} bytes of CSV\n",
            csv.len()
        )
        .as_bytes(),
    );
    let mut g = c.benchmark_group("estimate");
    g.sample_size(10);
    g.measurement_time(std::time::Duration::from_secs(10));
    g.bench_function("online_ls_drem", |b| b.iter(|| online(&d, &sc, &csv)));
    g.bench_function("batch", |b| b.iter(|| batch(&d, &sc, &csv)));
    g.finish();
}

criterion_group!(benches, estimate);
criterion_main!(benches);
