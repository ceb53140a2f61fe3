//! `gpebo design` in-process: every bundled model, and a chain of k coupled
//! Levine–Marino oscillators (n = 2k, ℓ = k) to show how the cost grows with size.
//!
//! Run: `cargo bench --bench design`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use gpebo::design::design;
use gpebo::immersion::Options;
use gpebo::model::parse_model;
use std::sync::Arc;

/// k oscillators q_i' = p_i + p_i^2/2 + sin(q_i), p_i' = p_i - q_{i-1}, all q measured.
fn chain(k: usize) -> String {
    let mut states = Vec::new();
    let mut outputs = Vec::new();
    let mut dynamics = String::new();
    let mut output = String::new();
    for i in 1..=k {
        states.push(format!("'q{i}'"));
        states.push(format!("'p{i}'"));
        outputs.push(format!("'y{i}'"));
        let prev = if i > 1 {
            format!(" - q{}", i - 1)
        } else {
            String::new()
        };
        dynamics.push_str(&format!(
            "q{i} = 'p{i} + p{i}^2/2 + sin(q{i})'\np{i} = 'p{i}{prev}'\n"
        ));
        output.push_str(&format!("y{i} = 'q{i}'\n"));
    }
    format!(
        "name = 'chain'\nstates = [{}]\noutputs = [{}]\n[dynamics]\n{dynamics}[output]\n{output}",
        states.join(", "),
        outputs.join(", ")
    )
}

fn bundled(c: &mut Criterion) {
    let mut g = c.benchmark_group("design");
    for (name, text) in gpebo::model::bundled::MODELS {
        let m = parse_model(name, Arc::new(text.to_string())).unwrap();
        let opts = Options::default();
        g.bench_function(*name, |b| b.iter(|| design(&m, &opts).unwrap()));
    }
    g.finish();
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("design_chain");
    g.sample_size(20);
    for k in [1usize, 2, 4, 8, 16, 32] {
        let m = parse_model("chain", Arc::new(chain(k))).unwrap();
        // k extra coordinates: raise the default bound of 16.
        let opts = Options {
            max_extra: 64,
            ..Options::default()
        };
        let d = design(&m, &opts).unwrap();
        assert_eq!(d.immersion.nz(), 3 * k);
        g.bench_with_input(BenchmarkId::from_parameter(k), &m, |b, m| {
            b.iter(|| design(m, &opts).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bundled, scaling);
criterion_main!(benches);
