//! The symbolic core: canonical form, parser, printers, derivatives, substitution.

use gpebo::expr::parse::{parse, Ast, BinOp};
use gpebo::expr::{parse_expr, Expr, SymError, SymbolKind, SymbolTable};
use proptest::prelude::*;

fn table() -> SymbolTable {
    let mut t = SymbolTable::new();
    for (i, n) in ["a", "b", "c"].iter().enumerate() {
        t.try_add(n, SymbolKind::State(i));
    }
    t.try_add("k", SymbolKind::Parameter(0));
    t
}

fn p(t: &SymbolTable, s: &str) -> Expr {
    parse_expr(s, &mut |n, _| t.get(n).ok_or_else(|| panic!("{n}"))).unwrap()
}

fn eval_ast(ast: &Ast, t: &SymbolTable, v: &[f64]) -> f64 {
    match ast {
        Ast::Num(r, _) => r.to_f64().unwrap(),
        Ast::Ident(n, _) => v[t.get(n).unwrap().index()],
        Ast::Neg(a, _) => -eval_ast(a, t, v),
        Ast::Bin(op, l, r, _) => {
            let (x, y) = (eval_ast(l, t, v), eval_ast(r, t, v));
            match op {
                BinOp::Add => x + y,
                BinOp::Sub => x - y,
                BinOp::Mul => x * y,
                BinOp::Div => x / y,
                BinOp::Pow => x.powi(y as i32),
            }
        }
        Ast::Call(f, args, _) => {
            let a: Vec<f64> = args.iter().map(|x| eval_ast(x, t, v)).collect();
            gpebo::expr::Func::from_name(f).unwrap().apply(&a)
        }
    }
}

#[test]
fn like_terms_collect_and_constants_fold() {
    let t = table();
    assert_eq!(p(&t, "a + a - 2*a"), Expr::zero());
    assert_eq!(p(&t, "(a + b)^2"), p(&t, "a^2 + 2*a*b + b^2"));
    assert_eq!(p(&t, "0.5*a"), p(&t, "a/2"));
    assert_eq!(p(&t, "6.404e-3"), p(&t, "6404/1000000"));
    assert_eq!(p(&t, "sin(-a)"), p(&t, "-sin(a)"));
    assert_eq!(p(&t, "cos(-a)"), p(&t, "cos(a)"));
    assert_eq!(p(&t, "exp(0) + cos(0) + sin(0)"), p(&t, "2"));
    assert_eq!(p(&t, "(a*k)/k"), p(&t, "a"));
    assert_eq!(p(&t, "1/(a + b) * (2*a + 2*b)^-1"), p(&t, "(a + b)^-2/2"));
}

#[test]
fn derivatives_follow_the_rules() {
    let t = table();
    let a = t.get("a").unwrap();
    assert_eq!(p(&t, "a^3*b").diff(a).unwrap(), p(&t, "3*a^2*b"));
    assert_eq!(p(&t, "sin(2*a)").diff(a).unwrap(), p(&t, "2*cos(2*a)"));
    assert_eq!(
        p(&t, "1/(a^2 + k)").diff(a).unwrap(),
        p(&t, "-2*a/(a^2 + k)^2")
    );
    assert_eq!(p(&t, "ln(a)").diff(a).unwrap(), p(&t, "1/a"));
    assert!(matches!(
        p(&t, "min(a, b)").diff(a),
        Err(SymError::NotDifferentiable("min"))
    ));
}

#[test]
fn substitution_recanonicalises_inside_functions() {
    let t = table();
    let a = t.get("a").unwrap();
    let e = p(&t, "sin(a) + a*b");
    let s = e.substitute(&mut |x| (x == a).then(Expr::zero)).unwrap();
    assert_eq!(s, Expr::zero());
}

#[test]
fn term_limit_stops_blow_up() {
    let t = table();
    let e = parse_expr("(a + b + c + k + 1)^60", &mut |n, _| Ok(t.get(n).unwrap()));
    let err = e.unwrap_err();
    assert!(err.message.contains("terms"), "{}", err.message);
}

#[test]
fn printers() {
    let t = table();
    assert_eq!(p(&t, "a^2/(2*k) - k*b").to_text(&t), "a^2/(2*k) - k*b");
    assert_eq!(p(&t, "-3*a/(a*b + k)^2").to_text(&t), "-3*a/(a*b + k)^2");
    assert_eq!(p(&t, "a^2/(2*k)").to_latex(&t), "\\frac{a^{2}}{2 k}");
    assert_eq!(
        p(&t, "sqrt(a)*sin(b)").to_latex(&t),
        "\\sin\\left(b\\right) \\sqrt{a}"
    );
}

/// Every function's LaTeX form (the text form round-trips by the property test below).
#[test]
fn latex_of_every_function() {
    let t = table();
    for (src, latex) in [
        ("abs(a)", "\\left|a\\right|"),
        ("atan(a)", "\\arctan\\left(a\\right)"),
        ("sqrt(a)", "\\sqrt{a}"),
        ("sin(a)", "\\sin\\left(a\\right)"),
        ("cos(a)", "\\cos\\left(a\\right)"),
        ("tan(a)", "\\tan\\left(a\\right)"),
        ("tanh(a)", "\\tanh\\left(a\\right)"),
        ("exp(a)", "\\exp\\left(a\\right)"),
        ("ln(a)", "\\ln\\left(a\\right)"),
        (
            "clamp(a, b, c)",
            "\\operatorname{clamp}\\left(a, b, c\\right)",
        ),
        ("min(a, b)", "\\min\\left(a, b\\right)"),
        ("max(a, b)", "\\max\\left(a, b\\right)"),
    ] {
        assert_eq!(p(&t, src).to_latex(&t), latex, "{src}");
    }
}

fn arb_expr() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        prop::sample::select(vec!["a", "b", "c", "k"]).prop_map(String::from),
        (1i32..9).prop_map(|n| n.to_string()),
        (1i32..99).prop_map(|n| format!("0.{n}")),
    ];
    leaf.prop_recursive(4, 24, 3, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(x, y)| format!("({x} + {y})")),
            (inner.clone(), inner.clone()).prop_map(|(x, y)| format!("({x} - {y})")),
            (inner.clone(), inner.clone()).prop_map(|(x, y)| format!("({x} * {y})")),
            (inner.clone(), 0u32..4).prop_map(|(x, n)| format!("({x})^{n}")),
            inner.clone().prop_map(|x| format!("-{x}")),
            inner.clone().prop_map(|x| format!("sin({x})")),
            inner.clone().prop_map(|x| format!("exp({x}/4)")),
            inner.clone().prop_map(|x| format!("1/(2 + ({x})^2)")),
            // Every other differentiable function, inside its domain: the derivative
            // property below checks each rule against finite differences.
            inner.clone().prop_map(|x| format!("cos({x})")),
            inner.clone().prop_map(|x| format!("tan(sin({x}))")),
            inner.clone().prop_map(|x| format!("tanh({x})")),
            inner.clone().prop_map(|x| format!("sqrt(1 + ({x})^2)")),
            inner.clone().prop_map(|x| format!("atan({x})")),
            inner.clone().prop_map(|x| format!("abs({x})")),
            inner.clone().prop_map(|x| format!("ln(2 + ({x})^2)")),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Expansion into the canonical form does not change the value.
    #[test]
    fn canonical_form_preserves_value(src in arb_expr(), v in prop::array::uniform4(-1.5f64..1.5)) {
        let t = table();
        let ast = parse(&src).unwrap();
        let direct = eval_ast(&ast, &t, &v);
        let e = p(&t, &src);
        let canon = e.eval(&v);
        prop_assume!(direct.is_finite() && direct.abs() < 1e6);
        prop_assert!((direct - canon).abs() <= 1e-9 * (1.0 + direct.abs()), "{src}: {direct} vs {canon}");
    }

    /// The derivative agrees with a central finite difference.
    #[test]
    fn derivative_matches_finite_differences(src in arb_expr(), v in prop::array::uniform4(-1.0f64..1.0)) {
        let t = table();
        let e = p(&t, &src);
        let a = t.get("a").unwrap();
        let d = e.diff(a).unwrap().eval(&v);
        let h = 1e-5;
        let (mut vp, mut vm) = (v, v);
        vp[0] += h;
        vm[0] -= h;
        let (fp, fm) = (e.eval(&vp), e.eval(&vm));
        let fd = (fp - fm) / (2.0 * h);
        // A difference quotient says nothing where the function itself overflows on the
        // stencil (`exp(exp(16)/4)` has derivative 0 in `a`, and `inf − inf` is NaN).
        prop_assume!(fp.is_finite() && fm.is_finite());
        prop_assume!(d.is_finite() && d.abs() < 1e4);
        prop_assert!((d - fd).abs() <= 1e-4 * (1.0 + d.abs()), "{src}: {d} vs {fd}");
    }

    /// Printing in the model syntax and parsing back gives the same canonical expression.
    #[test]
    fn text_round_trips(src in arb_expr()) {
        let t = table();
        let e = p(&t, &src);
        let back = p(&t, &e.to_text(&t));
        prop_assert_eq!(&back, &e, "{} printed as {}", src, e.to_text(&t));
    }

    /// The parser never panics on arbitrary text.
    #[test]
    fn parser_never_panics(s in "\\PC{0,60}") {
        let t = table();
        let _ = parse_expr(&s, &mut |n, _| t.get(n).ok_or(gpebo::expr::ParseError { message: "unknown".into(), span: 0..0, help: None }));
    }
}

#[test]
fn deep_nesting_is_an_error_not_a_stack_overflow() {
    let s = format!("{}a{}", "(".repeat(100_000), ")".repeat(100_000));
    let err = parse(&s).unwrap_err();
    assert!(err.message.contains("too long") || err.message.contains("nested"));
    let s = format!("{}a{}", "(".repeat(5_000), ")".repeat(5_000));
    assert!(parse(&s).unwrap_err().message.contains("nested"));
    let s = format!("{}a", "-".repeat(5_000));
    assert!(parse(&s).unwrap_err().message.contains("nested"));
}

#[test]
fn exponent_limits() {
    let t = table();
    let r = parse_expr("a^65", &mut |n, _| Ok(t.get(n).unwrap()));
    assert!(r.unwrap_err().message.contains("exponent"));
    let r = parse_expr("a^(1/2)", &mut |n, _| Ok(t.get(n).unwrap()));
    assert!(r.unwrap_err().message.contains("integer"));
    let r = parse_expr("1e999999", &mut |n, _| Ok(t.get(n).unwrap()));
    assert!(r.unwrap_err().message.contains("out of range"));
}

/// Number literals become exact rationals, with the span of the literal: a fraction part, an
/// exponent of either sign and case, a leading dot; `2e` is the number 2 followed by the name
/// `e`, not an exponent.
#[test]
fn number_literals_are_exact_rationals() {
    use gpebo::expr::Rat;
    let r = |n: i64, d: i64| Rat::new(n.into(), d.into());
    for (src, want) in [
        ("6.404e-3", r(6404, 1_000_000)),
        ("2.5", r(5, 2)),
        (".5", r(1, 2)),
        ("1.50", r(3, 2)),
        ("10", r(10, 1)),
        ("0.001", r(1, 1000)),
        ("3e2", r(300, 1)),
        ("3E+2", r(300, 1)),
        ("1.5e3", r(1500, 1)),
        ("25e-1", r(5, 2)),
        ("7.25E-2", r(29, 400)),
        ("12.", r(12, 1)),
    ] {
        match parse(src).unwrap() {
            Ast::Num(v, span) => {
                assert_eq!(v, want, "{src}");
                assert_eq!(span, 0..src.len(), "{src}");
            }
            other => panic!("{src}: {other:?}"),
        }
    }
    // In context: the span is the literal's.
    let Ast::Bin(BinOp::Add, _, rhs, _) = parse("a + 6.404e-3").unwrap() else {
        panic!()
    };
    assert!(
        matches!(*rhs, Ast::Num(_, ref s) if *s == (4..12)),
        "{rhs:?}"
    );
    // `2e`, `2e+`: the `e` is a name after a complete expression.
    for src in ["2e", "2e+", "2ex"] {
        let err = parse(src).unwrap_err();
        assert!(
            err.message.starts_with("unexpected `e"),
            "{src}: {}",
            err.message
        );
        assert_eq!(err.span.start, 1, "{src}");
    }
    assert_eq!(
        parse("1.2.3").unwrap_err().message,
        "unexpected number after a complete expression"
    );
    // The exponent's limit is ±400 and its error spans the whole literal.
    let err = parse("x + 1.5e-401").unwrap_err();
    assert_eq!(err.span, 4..12);
    assert_eq!(err.message, "number exponent `401` is out of range");
    let Ast::Num(v, _) = parse("1e-400").unwrap() else {
        panic!()
    };
    assert_eq!(
        v,
        Rat::new(1.into(), num_bigint::BigInt::from(10u8).pow(400))
    );
}

/// The lexer: whitespace of any kind is skipped, names take letters, digits and `_`, and an
/// unexpected character is reported whole (its UTF-8 bytes), with advice for the usual ones.
#[test]
fn tokens_and_unexpected_characters_are_located() {
    for (src, name, span) in [
        ("\t a \n", "a", 2..3),
        ("lambda_m2", "lambda_m2", 0..9),
        ("_x", "_x", 0..2),
        ("  x1", "x1", 2..4),
    ] {
        match parse(src).unwrap() {
            Ast::Ident(n, s) => assert_eq!((n.as_str(), s), (name, span), "{src:?}"),
            other => panic!("{src:?}: {other:?}"),
        }
    }
    let mul = "write multiplication as `*`";
    let minus = "write minus as the ASCII `-`";
    let other = "expressions use numbers, identifiers, + - * / ^, parentheses and function calls";
    for (src, ch, span, help) in [
        ("a · b", "·", 2..4, mul),
        ("a × b", "×", 2..4, mul),
        ("a − b", "−", 2..5, minus),
        ("a – b", "–", 2..5, minus),
        (
            "λm + 1",
            "λ",
            0..2,
            "identifiers are ASCII: write `lambda_m`, not `λm`",
        ),
        ("a $ b", "$", 2..3, other),
        ("a . b", ".", 2..3, other),
    ] {
        let err = parse(src).unwrap_err();
        assert_eq!(err.message, format!("unexpected character `{ch}`"), "{src}");
        assert_eq!(err.span, span, "{src}");
        assert_eq!(err.help.as_deref(), Some(help), "{src}");
    }
}

/// `clamp(v, lo, hi)` on floats: the value limited to `[lo, hi]`, and NaN (not a panic as
/// `f64::clamp` would) when the bounds are crossed or either bound is NaN.
#[test]
fn clamp_on_floats_limits_and_propagates_bad_bounds() {
    use gpebo::expr::Func;
    let c = |v: f64, lo: f64, hi: f64| Func::Clamp.apply(&[v, lo, hi]);
    assert_eq!(c(5.0, 0.0, 1.0), 1.0);
    assert_eq!(c(-1.0, 0.0, 1.0), 0.0);
    assert_eq!(c(0.5, 0.0, 1.0), 0.5);
    // Equal bounds are allowed: the only value is the bound.
    assert_eq!(c(0.3, 1.0, 1.0), 1.0);
    assert_eq!(c(7.0, -2.0, -2.0), -2.0);
    // Crossed bounds, NaN bounds: NaN.
    assert!(c(0.5, 1.0, 0.0).is_nan());
    assert!(c(0.5, f64::NAN, 1.0).is_nan());
    assert!(c(0.5, 0.0, f64::NAN).is_nan());
    assert!(c(0.5, f64::NAN, f64::NAN).is_nan());
    // The same through a parsed expression.
    let t = table();
    let e = p(&t, "clamp(a, b, c)");
    assert_eq!(e.eval(&[2.0, -1.0, 1.5, 0.0]), 1.5);
    assert_eq!(e.eval(&[0.25, 0.25, 0.25, 0.0]), 0.25);
    assert!(e.eval(&[0.0, 1.0, -1.0, 0.0]).is_nan());
}

/// `Monomial::from_factors` sorts, adds the exponents of equal atoms and drops the atoms whose
/// exponents cancel; the result equals the product built one factor at a time.
#[test]
fn monomial_from_factors_combines_equal_atoms() {
    use gpebo::expr::{Atom, Monomial};
    let t = table();
    let (a, b) = (t.get("a").unwrap(), t.get("b").unwrap());
    let m = Monomial::from_factors(vec![
        (Atom::Sym(b), 1),
        (Atom::Sym(a), 2),
        (Atom::Sym(b), 3),
        (Atom::Sym(a), -2),
        (Atom::Sym(a), 1),
    ]);
    // a^(2-2+1) b^(1+3) = a b^4.
    assert_eq!(m.factors(), &[(Atom::Sym(a), 1), (Atom::Sym(b), 4)]);
    assert_eq!(m.to_expr(), p(&t, "a*b^4"));
    assert_eq!(m.degree(), 5);
    let cancel = Monomial::from_factors(vec![(Atom::Sym(a), 3), (Atom::Sym(a), -3)]);
    assert!(cancel.is_one());
}

/// Monomial algebra worked by hand on `a^3 b^2`: products add exponents (and drop the atoms
/// that cancel), inverses and powers act on every exponent, division succeeds only by a
/// monomial with positive exponents no larger than the dividend's, and `split` partitions.
#[test]
fn monomial_algebra_by_hand() {
    use gpebo::expr::{Atom, Monomial, SymId};
    let t = table();
    let (a, b, c) = (
        t.get("a").unwrap(),
        t.get("b").unwrap(),
        t.get("c").unwrap(),
    );
    let m = |f: &[(SymId, i32)]| {
        Monomial::from_factors(f.iter().map(|&(s, e)| (Atom::Sym(s), e)).collect())
    };
    let (sa, sb) = (Atom::Sym(a), Atom::Sym(b));
    let a3b2 = m(&[(a, 3), (b, 2)]);
    assert_eq!(a3b2.factors(), &[(sa.clone(), 3), (sb.clone(), 2)]);
    // Products.
    assert_eq!(a3b2.mul(&m(&[(c, 1), (a, -3)])), m(&[(b, 2), (c, 1)]));
    assert_eq!(
        a3b2.mul(&m(&[(b, 1)])).factors(),
        &[(sa.clone(), 3), (sb.clone(), 3)]
    );
    assert_eq!(
        m(&[(b, 1)]).mul(&m(&[(a, 1)])).factors(),
        &[(sa.clone(), 1), (sb.clone(), 1)]
    );
    assert_eq!(
        m(&[(a, 1)]).mul(&m(&[(b, 1)])).factors(),
        &[(sa.clone(), 1), (sb.clone(), 1)]
    );
    assert_eq!(a3b2.mul(&Monomial::one()), a3b2);
    assert_eq!(Monomial::one().mul(&a3b2), a3b2);
    // Inverse and powers.
    assert_eq!(
        a3b2.inverse().factors(),
        &[(sa.clone(), -3), (sb.clone(), -2)]
    );
    assert!(a3b2.mul(&a3b2.inverse()).is_one());
    assert_eq!(a3b2.pow(2).factors(), &[(sa.clone(), 6), (sb.clone(), 4)]);
    assert_eq!(a3b2.pow(-1), a3b2.inverse());
    assert!(a3b2.pow(0).is_one());
    assert!(Monomial::atom(sa.clone(), 0).is_one());
    assert!(!Monomial::atom(sa.clone(), 2).is_one());
    assert_eq!(Monomial::atom(sa.clone(), 2).factors(), &[(sa.clone(), 2)]);
    // Division.
    assert_eq!(a3b2.divide(&m(&[(a, 1)])), Some(m(&[(a, 2), (b, 2)])));
    assert_eq!(a3b2.divide(&m(&[(a, 3)])), Some(m(&[(b, 2)])));
    assert_eq!(a3b2.divide(&m(&[(a, 1), (b, 2)])), Some(m(&[(a, 2)])));
    assert_eq!(a3b2.divide(&Monomial::one()), Some(a3b2.clone()));
    assert_eq!(a3b2.divide(&m(&[(a, 4)])), None);
    assert_eq!(a3b2.divide(&m(&[(c, 1)])), None);
    assert_eq!(a3b2.divide(&m(&[(a, -1)])), None);
    // Split, degree (absolute exponents), as an expression.
    let (with_a, rest) = a3b2.split(|x| *x == sa);
    assert_eq!((with_a, rest), (m(&[(a, 3)]), m(&[(b, 2)])));
    assert_eq!(m(&[(a, -2), (b, 1)]).degree(), 3);
    assert_eq!(Monomial::one().degree(), 0);
    assert_eq!(a3b2.to_expr(), p(&t, "a^3*b^2"));
}

/// The queries and the arithmetic of the canonical form, with the expected values worked by
/// hand (term counts, exact constants, values at `a = 2, b = 3, c = 5`).
#[test]
fn expr_queries_and_arithmetic_by_hand() {
    use gpebo::expr::{rat, Atom, Monomial, Rat, Term};
    let t = table();
    let (a, b, c, k) = (
        t.get("a").unwrap(),
        t.get("b").unwrap(),
        t.get("c").unwrap(),
        t.get("k").unwrap(),
    );
    let v = [2.0, 3.0, 5.0, 7.0];
    let (ea, eb) = (Expr::sym(a), Expr::sym(b));
    // Constants and queries.
    assert!(Expr::zero().is_zero() && Expr::zero().is_empty());
    assert_eq!(Expr::zero().len(), 0);
    assert_eq!(Expr::zero().as_constant(), Some(Rat::zero()));
    assert_eq!(Expr::int(3).as_constant(), Some(rat(3)));
    assert_eq!(Expr::one().as_constant(), Some(Rat::one()));
    assert_eq!(Expr::constant(Rat::zero()), Expr::zero());
    assert!(!Expr::int(3).is_zero() && !Expr::int(3).is_empty());
    assert_eq!(ea.as_constant(), None);
    assert_eq!(ea.add(&Expr::int(1)).as_constant(), None);
    assert_eq!(ea.as_symbol(), Some(a));
    assert_eq!(ea.scale(&rat(2)).as_symbol(), None);
    assert_eq!(ea.mul(&ea).unwrap().as_symbol(), None);
    assert_eq!(ea.add(&eb).as_symbol(), None);
    assert_eq!(Expr::int(1).as_symbol(), None);
    assert_eq!(
        Expr::term(rat(0), Monomial::atom(Atom::Sym(a), 1)),
        Expr::zero()
    );
    // a + 2b + 1: three terms, the constant first.
    let s = ea.add(&eb.scale(&rat(2))).add(&Expr::one());
    assert_eq!(s.len(), 3);
    assert_eq!(s.terms()[0].coeff, Rat::one());
    assert!(s.terms()[0].mono.is_one());
    assert_eq!(s.eval(&v), 9.0);
    // (a + 2b + 1) + (3 - 2b) = a + 4: the b terms cancel.
    let u = s.add(&Expr::int(3).sub(&eb.scale(&rat(2))));
    assert_eq!(u.len(), 2);
    assert_eq!(u.eval(&v), 6.0);
    assert_eq!(u.sub(&ea).as_constant(), Some(rat(4)));
    assert_eq!(s.sub(&s), Expr::zero());
    assert_eq!(s.add(&s.neg()), Expr::zero());
    assert_eq!(s.neg().eval(&v), -9.0);
    assert_eq!(s.scale(&Rat::zero()), Expr::zero());
    assert_eq!(s.scale(&Rat::new(1.into(), 2.into())).eval(&v), 4.5);
    // Unsorted terms with repeats: a + 2b - a + 5 = 2b + 5.
    let ma = Monomial::atom(Atom::Sym(a), 1);
    let mb = Monomial::atom(Atom::Sym(b), 1);
    let term = |coeff: i64, mono: &Monomial| Term {
        mono: mono.clone(),
        coeff: rat(coeff),
    };
    let f = Expr::from_terms(vec![
        term(1, &ma),
        term(2, &mb),
        term(-1, &ma),
        term(5, &Monomial::one()),
    ]);
    assert_eq!(f.len(), 2);
    assert_eq!(f.eval(&v), 11.0);
    assert_eq!(f, eb.scale(&rat(2)).add(&Expr::int(5)));
    // Products: (a + 1)(a - 1) = a^2 - 1; 3a * (b + c) by a term.
    let p1 = ea.add(&Expr::one()).mul(&ea.sub(&Expr::one())).unwrap();
    assert_eq!(p1.len(), 2);
    assert_eq!(p1.eval(&v), 3.0);
    let q = eb.add(&Expr::sym(c)).mul_term(&rat(3), &ma);
    assert_eq!(q.len(), 2);
    assert_eq!(q.eval(&v), 48.0);
    assert_eq!(q.mul_term(&Rat::zero(), &ma), Expr::zero());
    // Powers: (a + b)^3 has four terms, 125 at (2, 3); (2a)^3 = 8 a^3 is one term.
    let ab = ea.add(&eb);
    let cube = ab.pow(3).unwrap();
    assert_eq!(cube.len(), 4);
    assert_eq!(cube.eval(&v), 125.0);
    assert_eq!(ab.pow(1).unwrap(), ab);
    assert_eq!(ab.pow(2).unwrap().len(), 3);
    assert_eq!(ab.pow(5).unwrap().eval(&v), 3125.0);
    assert_eq!(ab.pow(6).unwrap().len(), 7);
    let a8 = ea.scale(&rat(2)).pow(3).unwrap();
    assert_eq!(a8.len(), 1);
    assert_eq!(a8.terms()[0].coeff, rat(8));
    assert_eq!(a8.terms()[0].mono.factors(), &[(Atom::Sym(a), 3)]);
    assert_eq!(ab.pow(0).unwrap(), Expr::one());
    assert_eq!(Expr::zero().pow(0).unwrap(), Expr::one());
    // Negative powers: (2a + 2b)^-1 = (1/2) (a + b)^-1, one term holding the sum.
    let inv = ab.scale(&rat(2)).pow(-1).unwrap();
    assert_eq!(inv.len(), 1);
    assert_eq!(inv.terms()[0].coeff, Rat::new(1.into(), 2.into()));
    assert_eq!(
        inv.terms()[0].mono.factors(),
        &[(Atom::Sum(ab.clone()), -1)]
    );
    assert_eq!(inv.eval(&v), 0.1);
    assert_eq!(ea.scale(&rat(2)).pow(-2).unwrap().eval(&v), 1.0 / 16.0);
    // Inverting (a + b)^-2 expands (a + b)^2 again.
    let back = ab.pow(-2).unwrap().pow(-1).unwrap();
    assert_eq!(back, ab.pow(2).unwrap());
    // ... also beside another factor: (k (a + b)^-1)^-1 = (a + b)/k.
    let kab = Expr::sym(k).mul(&ab.pow(-1).unwrap()).unwrap();
    assert_eq!(kab.pow(-1).unwrap(), ab.div(&Expr::sym(k)).unwrap());
    assert_eq!(kab.pow(-1).unwrap().len(), 2);
    assert!(matches!(
        Expr::zero().pow(-1),
        Err(SymError::DivisionByZero)
    ));
    assert!(matches!(
        ea.div(&Expr::zero()),
        Err(SymError::DivisionByZero)
    ));
    // a / (a + b) at (2, 3) is 2/5; a / a is 1.
    assert_eq!(ea.div(&ab).unwrap().eval(&v), 0.4);
    assert_eq!(ea.div(&ea).unwrap(), Expr::one());
    assert_eq!(
        ea.scale(&rat(6)).div(&Expr::int(3)).unwrap(),
        ea.scale(&rat(2))
    );
}

/// Default LaTeX of identifiers, worked by hand from the rule: a Greek word is its letter,
/// the part after the first `_` (the later `_` become commas) or the trailing digits a
/// subscript, a longer base upright; a name with an empty side of `_`, or digits only, is
/// one upright word.
#[test]
fn latex_names_of_identifiers() {
    use gpebo::expr::symbols::latex_name;
    for (name, latex) in [
        ("x", "x"),
        ("7", "7"),
        ("theta", "\\theta"),
        ("Omega", "\\Omega"),
        ("ab", "\\mathrm{ab}"),
        ("lambda_m", "\\lambda_{m}"),
        ("x_1", "x_{1}"),
        ("R_s_d", "R_{s,d}"),
        ("my_var", "\\mathrm{my}_{var}"),
        ("x1", "x_{1}"),
        ("x12", "x_{12}"),
        ("omega10", "\\omega_{10}"),
        ("abc12", "\\mathrm{abc}_{12}"),
        ("_a", "\\mathrm{\\_a}"),
        ("a_", "\\mathrm{a\\_}"),
        ("12", "\\mathrm{12}"),
    ] {
        assert_eq!(latex_name(name), latex, "{name}");
    }
}

/// The symbol table by hand: ids in order of addition, a taken name refused, a derived
/// name prefixed with `_` until free, the LaTeX override, and which kinds are measured or
/// signals.
#[test]
fn symbol_table_by_hand() {
    let mut t = SymbolTable::new();
    assert!(t.is_empty());
    assert_eq!(t.len(), 0);
    let a = t.try_add("a", SymbolKind::State(0)).unwrap();
    let u = t.try_add("u2", SymbolKind::Input(1)).unwrap();
    assert_eq!(t.try_add("a", SymbolKind::Parameter(0)), None);
    let fresh = t.add_fresh("a", SymbolKind::Theta(3));
    let fresher = t.add_fresh("a", SymbolKind::Coord(4));
    let new = t.add_fresh("b", SymbolKind::Signal(0));
    assert_eq!(
        [a, u, fresh, fresher, new].map(|id| id.index()),
        [0, 1, 2, 3, 4]
    );
    assert!(!t.is_empty());
    assert_eq!(t.len(), 5);
    assert_eq!(t.names().collect::<Vec<_>>(), ["a", "u2", "_a", "__a", "b"]);
    assert_eq!(t.get("__a"), Some(fresher));
    assert_eq!(t.get("u2"), Some(u));
    assert_eq!(t.get("c"), None);
    assert_eq!(t.name(fresh), "_a");
    assert_eq!(t.kind(fresh), SymbolKind::Theta(3));
    assert_eq!(t.kind(u), SymbolKind::Input(1));
    assert_eq!(t.latex(u), "u_{2}");
    t.set_latex(u, "\\hat{u}".to_string());
    assert_eq!(t.latex(u), "\\hat{u}");
    assert_eq!(t.latex(a), "a");
    use SymbolKind as K;
    for (kind, measured, signal) in [
        (K::State(0), false, false),
        (K::Input(0), true, true),
        (K::Output(0), true, true),
        (K::Parameter(0), true, false),
        (K::Xi(0), true, true),
        (K::Phi(0, 1), true, true),
        (K::Theta(0), false, false),
        (K::Coord(0), false, false),
        (K::XiInitial(0), true, false),
        (K::InitialZ(0), false, false),
        (K::Signal(0), true, true),
    ] {
        assert_eq!(kind.is_measured(), measured, "{kind:?}");
        assert_eq!(kind.is_signal(), signal, "{kind:?}");
    }
}

/// The case that made `derivative_matches_finite_differences` fail on correct code: no `a`
/// in it, so its derivative is 0, while its value overflows (the difference quotient is
/// `inf − inf`, NaN); the property now skips stencils where the function is not finite.
#[test]
fn an_overflowing_expression_without_a_has_derivative_zero() {
    let t = table();
    let e = p(&t, "exp(exp(((2)^2)^3/4)/4)");
    let a = t.get("a").unwrap();
    let v = [0.1, 0.2, 0.3, 0.4];
    assert_eq!(e.diff(a).unwrap().eval(&v), 0.0);
    assert!(e.eval(&v).is_infinite());
}
