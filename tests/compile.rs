//! The compiled tape agrees with the tree-walking `Expr::eval`: on random expressions and
//! on every expression of every bundled model's design.

use gpebo::compile::Tape;
use gpebo::design::Design;
use gpebo::expr::{rat, Atom, Expr, Func, Monomial, SymError, SymId};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Relative agreement to 1e-12, measured against the larger of the value and its
/// first-order rounding sensitivity [`sensitivity`]: a sum that cancels to nearly 0, or a
/// function of such a sum, is only determined to that precision whichever order the
/// operations are done in, so the two evaluators may legitimately differ by that much.
fn agree(tape: f64, naive: f64, scale: f64) -> bool {
    if !naive.is_finite() || !tape.is_finite() {
        // At a pole the sign of the infinity follows the sign of a zero (`Expr::eval` sums
        // from -0.0, a folded constant 0 is +0.0), which carries no information.
        return tape.is_nan() && naive.is_nan() || tape.is_infinite() && naive.is_infinite();
    }
    (tape - naive).abs() <= 1e-12 * naive.abs().max(scale)
}

/// `A(e)` such that evaluating `e` with relative rounding `ε` per operation errs by about
/// `ε·A(e)`: terms contribute their magnitude times their degree, atoms propagate the error
/// of their arguments through the derivative. Only a scale, not a rigorous bound.
fn sensitivity(e: &Expr, x: &[f64]) -> f64 {
    e.terms()
        .iter()
        .map(|t| {
            let term = Expr::term(t.coeff.clone(), t.mono.clone()).eval(x).abs();
            let relative: f64 = t
                .mono
                .factors()
                .iter()
                .map(|(a, k)| {
                    let v = Expr::term(rat(1), Monomial::atom(a.clone(), 1))
                        .eval(x)
                        .abs();
                    // An exactly-zero factor makes the term's magnitude 0; skip its (0/0) ratio.
                    let ratio = if v == 0.0 {
                        0.0
                    } else {
                        atom_sensitivity(a, x) / v
                    };
                    k.unsigned_abs() as f64 * (1.0 + ratio)
                })
                .sum();
            term * (1.0 + relative)
        })
        .sum()
}

fn atom_sensitivity(a: &Atom, x: &[f64]) -> f64 {
    match a {
        Atom::Sym(s) => x[s.index()].abs(),
        Atom::Sum(e) => sensitivity(e, x),
        Atom::Func(f, args) => {
            let arg_err: Vec<f64> = args.iter().map(|e| sensitivity(e, x)).collect();
            let v = args[0].eval(x);
            let slope = match f {
                Func::Sin => v.cos(),
                Func::Cos => v.sin(),
                Func::Tan => 1.0 + v.tan().powi(2),
                Func::Exp => v.exp(),
                Func::Ln => 1.0 / v,
                Func::Sqrt => 0.5 / v.sqrt(),
                Func::Tanh => 1.0 - v.tanh().powi(2),
                Func::Atan => 1.0 / (1.0 + v * v),
                // |∇atan2(a, b)| = 1/√(a² + b²)
                Func::Atan2 => 1.0 / v.hypot(args[1].eval(x)),
                Func::Abs | Func::Min | Func::Max | Func::Clamp => 1.0,
            };
            let value = f
                .apply(&args.iter().map(|e| e.eval(x)).collect::<Vec<_>>())
                .abs();
            value + slope.abs() * arg_err.iter().filter(|e| !e.is_nan()).sum::<f64>()
        }
    }
}

/// Evaluates `exprs` with the tape and naively at `inputs`; panics with context on the
/// first disagreement. Returns the largest plain relative difference `|t − n| / |n|`.
/// `eval_with` on kept registers gives `eval`'s values bit for bit, also when the
/// registers were used before (the constants written once must still be there).
fn same_with_registers(label: &str, tape: &Tape, inputs: &[f64], expected: &[f64]) {
    let mut regs = tape.registers();
    let mut out = vec![0.0; expected.len()];
    let other: Vec<f64> = inputs.iter().map(|x| 0.5 - x).collect();
    tape.eval_with(&other, &mut regs, &mut out);
    tape.eval_with(inputs, &mut regs, &mut out);
    for (i, (a, b)) in out.iter().zip(expected).enumerate() {
        assert!(
            a.to_bits() == b.to_bits() || a.is_nan() && b.is_nan(),
            "{label}[{i}]: eval_with {a:e} vs eval {b:e} at {inputs:?}"
        );
    }
}

fn check(label: &str, tape: &Tape, exprs: &[Expr], inputs: &[f64]) -> f64 {
    check_against(label, tape, exprs, exprs, inputs)
}

/// Like [`check`], comparing with the naive values of `reference` and the larger of the
/// sensitivities of `reference` and `compiled` (what the tape was compiled from).
fn check_against(
    label: &str,
    tape: &Tape,
    compiled: &[Expr],
    reference: &[Expr],
    inputs: &[f64],
) -> f64 {
    let mut scratch = vec![0.0; tape.scratch_len()];
    let mut out = vec![0.0; reference.len()];
    tape.eval(inputs, &mut scratch, &mut out);
    same_with_registers(label, tape, inputs, &out);
    let mut worst: f64 = 0.0;
    for (i, ((e, c), &t)) in reference.iter().zip(compiled).zip(&out).enumerate() {
        let n = e.eval(inputs);
        // `max` skips a NaN sensitivity (of a term the tape dropped).
        let scale = sensitivity(e, inputs).max(sensitivity(c, inputs));
        assert!(
            agree(t, n, scale),
            "{label}[{i}]: tape {t:e} vs naive {n:e} (diff {:e}, scale {scale:e}) at {inputs:?}\n{e:?}",
            (t - n).abs(),
        );
        if n.is_finite() && n != 0.0 {
            worst = worst.max((t - n).abs() / n.abs());
        }
    }
    worst
}

/// Every group of expressions of a design, by name.
fn groups(d: &Design) -> Vec<(&'static str, Vec<Expr>)> {
    let r = &d.regression;
    vec![
        ("f", d.model.dynamics.clone()),
        ("h", d.model.output_maps.clone()),
        ("W", d.immersion.w.iter().flatten().cloned().collect()),
        ("L", d.immersion.l.clone()),
        ("z", d.immersion.z.clone()),
        ("Y", r.equations.iter().map(|e| e.y.clone()).collect()),
        (
            "psi",
            r.equations.iter().flat_map(|e| e.psi.clone()).collect(),
        ),
        ("G", r.g.clone()),
        ("x(theta)", r.state_in_theta.clone()),
    ]
}

fn designs() -> Vec<(&'static str, Design)> {
    gpebo::model::bundled::MODELS
        .iter()
        .map(|(name, _)| {
            let model = gpebo::model::resolve(name).expect("bundled model loads");
            let d = gpebo::design::design(&model, &Default::default())
                .unwrap_or_else(|e| panic!("{name}: design fails: {e}"));
            (*name, d)
        })
        .collect()
}

/// Random values for every symbol of the design, parameters at their values. `signed`
/// draws from ±[0.3, 2], otherwise from [0.3, 2] (inside the domain of `ln`, `sqrt`).
fn point(d: &Design, rng: &mut ChaCha8Rng, signed: bool) -> Vec<f64> {
    let mut v: Vec<f64> = (0..d.regression.symbols.len())
        .map(|_| {
            let m = rng.random_range(0.3..2.0);
            if signed && rng.random_bool(0.5) {
                -m
            } else {
                m
            }
        })
        .collect();
    for &(p, value) in &d.model.parameters {
        v[p.index()] = value;
    }
    v
}

#[test]
fn every_bundled_design_agrees_with_naive_evaluation() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (name, d) in designs() {
        let n = d.regression.symbols.len();
        let params = &d.model.parameters;
        let mut summary = Vec::new();
        for (group, exprs) in groups(&d) {
            let folded = Tape::compile(&exprs, n, params);
            let unfolded = Tape::compile(&exprs, n, &[]);
            let mut worst: f64 = 0.0;
            for k in 0..40 {
                let x = point(&d, &mut rng, k % 2 == 1);
                worst = worst.max(check(&format!("{name} {group}"), &folded, &exprs, &x));
                let label = format!("{name} {group} (unfolded)");
                worst = worst.max(check(&label, &unfolded, &exprs, &x));
            }
            summary.push(format!(
                "{group}: {} exprs {} ops {worst:.0e}",
                exprs.len(),
                folded.len()
            ));
        }
        // Shown with `--nocapture`: sizes, and the worst plain relative difference seen.
        eprintln!("{name}: {}", summary.join(", "));
    }
}

#[test]
fn one_tape_for_a_whole_design_agrees_and_shares_work() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (name, d) in designs() {
        let n = d.regression.symbols.len();
        let params = &d.model.parameters;
        let groups = groups(&d);
        let all: Vec<Expr> = groups.iter().flat_map(|g| g.1.clone()).collect();
        let tape = Tape::compile(&all, n, params);
        let separate: usize = all
            .iter()
            .map(|e| Tape::compile(std::slice::from_ref(e), n, params).len())
            .sum();
        assert!(
            tape.len() <= separate,
            "{name}: {} > {separate}",
            tape.len()
        );
        for k in 0..40 {
            check(name, &tape, &all, &point(&d, &mut rng, k % 2 == 1));
        }
    }
}

#[test]
fn compiled_maglev_shares_subexpressions() {
    let d = designs().into_iter().find(|d| d.0 == "maglev").unwrap().1;
    let g = groups(&d);
    let exprs: Vec<Expr> = g
        .iter()
        .filter(|g| matches!(g.0, "W" | "L" | "Y" | "psi"))
        .flat_map(|g| g.1.clone())
        .collect();
    let n = d.regression.symbols.len();
    let tape = Tape::compile(&exprs, n, &d.model.parameters);
    let separate: usize = exprs
        .iter()
        .map(|e| Tape::compile(std::slice::from_ref(e), n, &d.model.parameters).len())
        .sum();
    assert!(tape.len() < separate, "{} vs {separate}", tape.len());
}

/// A random expression tree, built into canonical form through the `Expr` operations.
#[derive(Clone, Debug)]
enum Ast {
    Sym(u32),
    Num(i64, i64),
    Add(Box<Ast>, Box<Ast>),
    Sub(Box<Ast>, Box<Ast>),
    Mul(Box<Ast>, Box<Ast>),
    Div(Box<Ast>, Box<Ast>),
    Pow(Box<Ast>, i64),
    Call(Func, Vec<Ast>),
}

impl Ast {
    fn build(&self) -> Result<Expr, SymError> {
        Ok(match self {
            Ast::Sym(s) => Expr::sym(SymId(*s)),
            Ast::Num(p, q) => Expr::constant(&rat(*p) / &rat(*q)),
            Ast::Add(a, b) => a.build()?.add(&b.build()?),
            Ast::Sub(a, b) => a.build()?.sub(&b.build()?),
            Ast::Mul(a, b) => a.build()?.mul(&b.build()?)?,
            Ast::Div(a, b) => a.build()?.div(&b.build()?)?,
            Ast::Pow(a, n) => a.build()?.pow(*n)?,
            Ast::Call(f, args) => {
                Expr::func(*f, args.iter().map(Ast::build).collect::<Result<_, _>>()?)?
            }
        })
    }
}

/// Symbols 0..4 are inputs; symbol 3 is also the constant `K` = 17/10 in the folded tapes.
const K: f64 = 1.7;

fn ast() -> impl Strategy<Value = Ast> {
    let leaf = prop_oneof![
        3 => (0u32..4).prop_map(Ast::Sym),
        1 => (-4i64..=4, 1i64..=3).prop_map(|(p, q)| Ast::Num(p, q)),
    ];
    leaf.prop_recursive(4, 40, 3, |inner| {
        let b = |f: fn(Box<Ast>, Box<Ast>) -> Ast| {
            (inner.clone(), inner.clone()).prop_map(move |(x, y)| f(Box::new(x), Box::new(y)))
        };
        let unary = prop::sample::select(
            Func::ALL
                .iter()
                .copied()
                .filter(|f| f.arity() == 1)
                .collect::<Vec<_>>(),
        );
        prop_oneof![
            3 => b(Ast::Add),
            2 => b(Ast::Sub),
            3 => b(Ast::Mul),
            1 => b(Ast::Div),
            2 => (inner.clone(), -3i64..=6).prop_map(|(x, n)| Ast::Pow(Box::new(x), n)),
            2 => (unary, inner.clone()).prop_map(|(f, x)| Ast::Call(f, vec![x])),
            1 => (prop::sample::select(vec![Func::Min, Func::Max]), inner.clone(), inner.clone())
                .prop_map(|(f, x, y)| Ast::Call(f, vec![x, y])),
            1 => (inner.clone(), inner.clone(), inner.clone())
                .prop_map(|(x, y, z)| Ast::Call(Func::Clamp, vec![x, y, z])),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn random_expressions_agree_with_naive_evaluation(
        asts in prop::collection::vec(ast(), 1..4),
        points in prop::collection::vec(prop::array::uniform4(-2.0f64..2.0), 4),
    ) {
        let exprs: Result<Vec<Expr>, _> = asts.iter().map(Ast::build).collect();
        prop_assume!(exprs.is_ok());
        let exprs = exprs.unwrap();
        // The folded tape is compared with `K` substituted exactly: a term whose coefficient
        // becomes 0 (`min(K, 0)·ln(y)`) vanishes there as it does in the tape, while the
        // unsubstituted expression evaluates it to `0·NaN` when `y < 0`.
        let k = Expr::constant(&rat(17) / &rat(10));
        let substituted: Result<Vec<Expr>, _> = exprs
            .iter()
            .map(|e| e.substitute(&mut |s| (s == SymId(3)).then(|| k.clone())))
            .collect();
        prop_assume!(substituted.is_ok());
        let substituted = substituted.unwrap();
        let folded = Tape::compile(&exprs, 4, &[(SymId(3), K)]);
        let unfolded = Tape::compile(&exprs, 4, &[]);
        for mut x in points {
            check("unfolded", &unfolded, &exprs, &x);
            x[3] = K;
            check_against("folded", &folded, &exprs, &substituted, &x);
        }
    }
}

#[test]
fn a_tape_beyond_the_small_register_file_evaluates_with_registers_too() {
    // 400 distinct products x^i·y^j: more instructions than the 256 registers of the
    // bounds-check-free path, so `eval_with` takes the general one.
    let (x, y) = (Expr::sym(SymId(0)), Expr::sym(SymId(1)));
    let exprs: Vec<Expr> = (1..=20)
        .flat_map(|i| (1..=20).map(move |j| (i, j)))
        .map(|(i, j)| x.pow(i).unwrap().mul(&y.pow(j).unwrap()).unwrap())
        .collect();
    let tape = Tape::compile(&exprs, 2, &[]);
    assert!(tape.len() > 256, "{} instructions", tape.len());
    for p in [[1.1, 0.9], [-0.7, 1.05]] {
        check("large", &tape, &exprs, &p);
    }
}

#[test]
#[should_panic(expected = "registers of another tape")]
fn registers_of_another_tape_are_refused() {
    let x = Expr::sym(SymId(0));
    let (a, b) = (
        Tape::compile(&[x.mul(&x).unwrap()], 1, &[]),
        Tape::compile(&[x.mul(&x).unwrap()], 1, &[]),
    );
    let mut regs = a.registers();
    b.eval_with(&[2.0], &mut regs, &mut [0.0]);
}
