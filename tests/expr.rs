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
        let fd = (e.eval(&vp) - e.eval(&vm)) / (2.0 * h);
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
