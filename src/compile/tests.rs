//! Unit tests of what the compiler saves: sharing, power chains, folding, signs.

use super::{OpCounts, Tape};
use crate::expr::{Expr, Func, SymId};

fn x() -> Expr {
    Expr::sym(SymId(0))
}
fn y() -> Expr {
    Expr::sym(SymId(1))
}
fn z() -> Expr {
    Expr::sym(SymId(2))
}
fn k() -> Expr {
    Expr::sym(SymId(3))
}
fn pow(e: &Expr, n: i64) -> Expr {
    e.pow(n).unwrap()
}
fn mul(a: &Expr, b: &Expr) -> Expr {
    a.mul(b).unwrap()
}

/// Compiles over x, y, z (inputs 0..3) with k = 3 constant.
fn tape(outputs: &[Expr]) -> Tape {
    Tape::compile(outputs, 3, &[(SymId(3), 3.0)])
}

fn run(t: &Tape, inputs: &[f64]) -> Vec<f64> {
    let mut scratch = vec![0.0; t.scratch_len()];
    let mut out = vec![0.0; t.n_outputs()];
    t.eval(inputs, &mut scratch, &mut out);
    out
}

fn counts(e: &Expr) -> OpCounts {
    tape(std::slice::from_ref(e)).op_counts()
}

#[test]
fn x_to_the_eighth_is_three_squarings() {
    let c = counts(&pow(&x(), 8));
    assert_eq!((c.muls, c.loads, c.arithmetic()), (3, 1, 3));
}

#[test]
fn odd_powers_use_square_and_multiply() {
    // x^5 = (x^2)^2 · x, x^7 = (x^3)^2 · x
    assert_eq!(counts(&pow(&x(), 5)).muls, 3);
    assert_eq!(counts(&pow(&x(), 7)).muls, 4);
}

#[test]
fn later_powers_reuse_earlier_ones() {
    // x^4 builds x^2 on the way; x^6 is then x^4 · x^2 (one product), x^5 is x^4 · x.
    let t = tape(&[pow(&x(), 4), pow(&x(), 6), pow(&x(), 5)]);
    assert_eq!(t.op_counts().muls, 4);
    assert_eq!(run(&t, &[2.0, 0.0, 0.0]), [16.0, 64.0, 32.0]);
}

#[test]
fn shared_factors_are_computed_once_across_outputs() {
    let a = mul(&pow(&x(), 2), &y());
    let b = mul(&pow(&x(), 2), &z());
    let together = tape(&[a.clone(), b.clone()]);
    let apart = tape(&[a]).len() + tape(&[b]).len();
    // Separately: x, y, x², x²y and x, z, x², x²z; together x and x² are shared.
    assert_eq!((together.len(), apart), (6, 8));
    assert_eq!(together.op_counts().muls, 3);
}

#[test]
fn identical_outputs_share_everything() {
    let e = Expr::func(Func::Sin, vec![x().add(&y())])
        .unwrap()
        .add(&pow(&z(), 3));
    assert_eq!(tape(&[e.clone(), e.clone()]).len(), tape(&[e]).len());
}

#[test]
fn negative_powers_are_one_division() {
    // x^2 / (y^3 z): x², y², y³, y³z, then one division.
    let e = mul(&pow(&x(), 2), &mul(&pow(&y(), -3), &pow(&z(), -1)));
    let c = counts(&e);
    assert_eq!((c.muls, c.divs), (4, 1));
    let v = run(&tape(&[e]), &[3.0, 2.0, 0.5]);
    assert_eq!(v, [9.0 / 4.0]);
}

#[test]
fn a_coefficient_over_a_denominator_is_one_division() {
    // 5 / (x + y): the sum, then 5 / it; no multiplication by 5.
    let e = Expr::int(5).div(&x().add(&y())).unwrap();
    let c = counts(&e);
    assert_eq!((c.adds, c.divs, c.muls, c.consts), (1, 1, 0, 1));
    assert_eq!(run(&tape(&[e]), &[1.0, 1.5, 0.0]), [2.0]);
}

#[test]
fn unit_coefficients_cost_nothing() {
    // x y - x - y + z: one product, then only additions and subtractions.
    let e = mul(&x(), &y()).sub(&x()).sub(&y()).add(&z());
    let c = counts(&e);
    assert_eq!((c.muls, c.negs, c.consts, c.adds + c.subs), (1, 0, 0, 3));
    assert_eq!(run(&tape(&[e]), &[2.0, 3.0, 4.0]), [5.0]);
}

#[test]
fn an_all_negative_sum_needs_at_most_one_negation() {
    let c = counts(&x().add(&y()).neg());
    assert_eq!((c.negs, c.subs, c.adds), (1, 1, 0));
    // A scaled term takes the sign into its coefficient instead.
    let c = counts(&x().scale(&crate::expr::rat(-2)).sub(&y()));
    assert_eq!((c.negs, c.muls, c.subs, c.consts), (0, 1, 1, 1));
    // A positive constant is a free starting point: 1 - x.
    let c = counts(&Expr::one().sub(&x()));
    assert_eq!((c.negs, c.subs), (0, 1));
}

#[test]
fn parameters_fold_into_coefficients() {
    // k x + k^2 x y + sin(k) with k = 3: 3x + 9xy + sin 3, the two x-terms stay separate
    // monomials, the constant is folded completely.
    let e = mul(&k(), &x())
        .add(&mul(&pow(&k(), 2), &mul(&x(), &y())))
        .add(&Expr::func(Func::Sin, vec![k()]).unwrap());
    let t = tape(std::slice::from_ref(&e));
    let c = t.op_counts();
    assert_eq!((c.loads, c.calls, c.muls), (2, 0, 3));
    let inputs = [0.5, 2.0, 0.0, 3.0];
    assert!((run(&t, &inputs)[0] - e.eval(&inputs)).abs() < 1e-14);
}

#[test]
fn terms_that_differ_only_in_parameters_merge() {
    // (k - 3) x + y: one x-term whose coefficient the prologue computes from k. With k = 3
    // it is 0, and it still multiplies: the instructions do not depend on k's value.
    let e = mul(&k(), &x())
        .sub(&x().scale(&crate::expr::rat(3)))
        .add(&y());
    let t = tape(std::slice::from_ref(&e));
    let c = t.op_counts();
    assert_eq!((c.loads, c.muls, c.adds + c.subs), (2, 1, 1));
    assert_eq!(run(&t, &[2.0, 5.0, 0.0]), [5.0]);
    let t5 = t.with_constants(&[(3, 5.0)]);
    assert_eq!(run(&t5, &[2.0, 5.0, 0.0]), [9.0]);
}

/// Expressions whose coefficients involve `k` with every sign and power the lowering
/// treats differently.
fn parameter_cases() -> Vec<Expr> {
    let r = |n: i64| crate::expr::rat(n);
    let sin_k = Expr::func(Func::Sin, vec![k()]).unwrap();
    vec![
        mul(&k(), &x()).sub(&y()),
        mul(&k(), &x()).neg().sub(&y()),
        k().sub(&x()),
        k().neg().sub(&x()).sub(&y()),
        mul(&sin_k, &x()).add(&mul(&pow(&k(), -2), &y())),
        mul(&k(), &x())
            .sub(&x().scale(&r(3)))
            .add(&mul(&pow(&k(), 3), &z())),
        Expr::one().sub(&mul(&k(), &x())).add(&mul(&x(), &y())),
        mul(&pow(&x(), -1), &k()).sub(&mul(&y(), &pow(&z(), -2))),
        Expr::func(Func::Exp, vec![mul(&k(), &x())])
            .unwrap()
            .sub(&k()),
    ]
}

#[test]
fn recomputed_constants_round_as_a_fresh_compile() {
    // What generated code with run-time parameters relies on: running the prologue for
    // new values gives, bit for bit, the tape compiled with those values.
    let inputs = [0.7, -1.3, 2.1];
    for e in parameter_cases() {
        let compiled = Tape::compile(std::slice::from_ref(&e), 3, &[(SymId(3), 1.0)]);
        for kv in [1.0, -1.0, 0.0, 2.5, -0.37, 1e-3] {
            let fresh = Tape::compile(std::slice::from_ref(&e), 3, &[(SymId(3), kv)]);
            let moved = compiled.with_constants(&[(3, kv)]);
            assert_eq!(fresh.ops(), moved.ops(), "{e:?} at k = {kv}");
            let (a, b) = (run(&fresh, &inputs)[0], run(&moved, &inputs)[0]);
            assert_eq!(a.to_bits(), b.to_bits(), "{e:?} at k = {kv}");
            let mut with_k = inputs.to_vec();
            with_k.push(kv);
            let exact = e.eval(&with_k);
            let close = a == exact || (a - exact).abs() <= 1e-12 * (1.0 + exact.abs());
            assert!(close, "{e:?}: {a} vs {exact}");
        }
    }
}

#[test]
fn constant_outputs_are_single_constants() {
    let t = tape(&[Expr::func(Func::Exp, vec![k()]).unwrap(), Expr::zero()]);
    assert_eq!(t.op_counts().consts, 2);
    assert_eq!(run(&t, &[0.0; 3]), [3.0f64.exp(), 0.0]);
}

#[test]
fn multi_argument_functions() {
    let e = Expr::func(Func::Clamp, vec![x(), y().neg(), y()]).unwrap();
    let m = Expr::func(Func::Max, vec![x(), z()]).unwrap();
    let t = tape(&[e, m]);
    assert_eq!(t.op_counts().calls, 2);
    assert_eq!(run(&t, &[5.0, 2.0, 7.0]), [2.0, 7.0]);
    assert!(run(&t, &[5.0, -2.0, 7.0])[0].is_nan());
}

#[test]
fn listing_names_every_instruction() {
    let t = tape(&[mul(&x(), &y()).add(&Expr::int(2))]);
    let s = t.to_string();
    assert_eq!(s.lines().count(), t.len() + 1, "{s}");
    // Constants first (r0 = 2.0), then the loads (r1, r2), then the arithmetic.
    assert!(s.starts_with("r0 = 2.0\nr1 = in[0]\nr2 = in[1]\n"), "{s}");
    assert!(s.contains("r1 * r2") || s.contains("r2 * r1"), "{s}");
}

#[test]
#[should_panic(expected = "neither a constant nor an input")]
fn unknown_symbols_are_rejected() {
    Tape::compile(&[Expr::sym(SymId(7))], 3, &[]);
}

#[test]
fn registers_do_not_serve_a_tape_with_other_constants() {
    // `with_constants` changes the constants' registers: registers made for the original
    // would hold the old values, so the new tape must refuse them.
    let t = tape(&[mul(&k(), &x())]);
    let other = t.with_constants(&[(3, 5.0)]);
    let mut out = [0.0];
    let mut regs = other.registers();
    other.eval_with(&[2.0, 0.0, 0.0], &mut regs, &mut out);
    assert_eq!(out, [10.0]);
    let refused = std::panic::catch_unwind(move || {
        let mut regs = t.registers();
        other.eval_with(&[2.0, 0.0, 0.0], &mut regs, &mut [0.0]);
    });
    assert!(refused.is_err());
}
