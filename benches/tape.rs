//! Compiled tape vs tree-walking `Expr::eval` on everything a maglev observer evaluates per
//! step: `W`, `L`, `Y`, `ψ`, at the same inputs.
//!
//! `cargo bench --bench tape -- --warm-up-time 1 --measurement-time 3`

use criterion::{criterion_group, criterion_main, Criterion};
use gpebo::compile::Tape;
use gpebo::expr::Expr;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn maglev_step(c: &mut Criterion) {
    let model = gpebo::model::resolve("maglev").expect("bundled model");
    let d = gpebo::design::design(&model, &Default::default()).expect("maglev design");
    let r = &d.regression;
    let exprs: Vec<Expr> = d
        .immersion
        .w
        .iter()
        .flatten()
        .chain(&d.immersion.l)
        .chain(
            r.equations
                .iter()
                .flat_map(|e| std::iter::once(&e.y).chain(&e.psi)),
        )
        .cloned()
        .collect();

    let n = r.symbols.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut inputs: Vec<f64> = (0..n).map(|_| rng.random_range(0.5..2.0)).collect();
    for &(p, v) in &model.parameters {
        inputs[p.index()] = v;
    }

    let tape = Tape::compile(&exprs, n, &model.parameters);
    let separate: usize = exprs
        .iter()
        .map(|e| Tape::compile(std::slice::from_ref(e), n, &model.parameters).len())
        .sum();
    let terms: usize = exprs.iter().map(Expr::len).sum();
    eprintln!(
        "maglev W, L, Y, psi: {} expressions, {terms} terms, {n} symbols",
        exprs.len()
    );
    eprintln!(
        "tape: {} instructions ({} if each expression were compiled alone): {}",
        tape.len(),
        separate,
        tape.op_counts()
    );

    let mut scratch = vec![0.0; tape.scratch_len()];
    let mut out = vec![0.0; exprs.len()];
    // Same values from both, before timing anything.
    tape.eval(&inputs, &mut scratch, &mut out);
    for (e, t) in exprs.iter().zip(&out) {
        let v = e.eval(&inputs);
        assert!((v - t).abs() <= 1e-12 * v.abs().max(1.0), "{v} vs {t}");
    }

    let mut group = c.benchmark_group("maglev_W_L_Y_psi");
    group.bench_function("tape", |b| {
        b.iter(|| {
            tape.eval(black_box(&inputs), &mut scratch, &mut out);
            black_box(&out);
        })
    });
    group.bench_function("naive", |b| {
        b.iter(|| {
            let x = black_box(&inputs);
            for (o, e) in out.iter_mut().zip(&exprs) {
                *o = e.eval(x);
            }
            black_box(&out);
        })
    });
    group.finish();
}

criterion_group!(benches, maglev_step);
criterion_main!(benches);
