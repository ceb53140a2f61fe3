//! Each documented limit (docs/robustness.md) hit on its own, at its documented value, with
//! its own message (two limits never share the words a test matches).

use gpebo::expr::limits::{MAX_DEPTH, MAX_EXPONENT};
use gpebo::expr::{parse_expr, Atom, Expr, Monomial, Rat, SymError, SymbolKind, SymbolTable};
use gpebo::immersion::rewrite::{Rewriter, REWRITE_STEP_LIMIT};
use gpebo::simulation::{Scenario, ScenarioFile, SetupError};
use std::path::Path;
use std::sync::Arc;

fn table() -> SymbolTable {
    let mut t = SymbolTable::new();
    t.try_add("a", SymbolKind::State(0));
    t
}

fn parse(src: &str) -> Result<Expr, gpebo::expr::ParseError> {
    let t = table();
    parse_expr(src, &mut |n, _| Ok(t.get(n).unwrap()))
}

fn setup_error(edits: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string("scenarios/levine_marino.toml").unwrap();
    for (from, to) in edits {
        let line = text
            .lines()
            .find(|l| l.starts_with(from))
            .unwrap()
            .to_string();
        text = text.replace(&line, to);
    }
    let file = ScenarioFile::parse("s.toml", Arc::new(text), Some(Path::new("scenarios"))).unwrap();
    match Scenario::resolve(file) {
        Err(SetupError::Input(e)) => e.message.clone(),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    }
}

/// Fixed RK4 steps: 2·10⁸ (with few samples, so the recorded-values limit is not the one hit).
#[test]
fn fixed_step_limit_has_its_own_message() {
    let m = setup_error(&[("t_end", "t_end = 3e5"), ("sample", "sample = 100.0")]);
    assert!(m.contains("steps, more than the limit of 2e8"), "{m}");
    // Just under: 2·10⁸ steps exactly is allowed.
    let mut text = std::fs::read_to_string("scenarios/levine_marino.toml").unwrap();
    for (from, to) in [("t_end", "t_end = 2e5"), ("sample", "sample = 100.0")] {
        let line = text
            .lines()
            .find(|l| l.starts_with(from))
            .unwrap()
            .to_string();
        text = text.replace(&line, to);
    }
    let file = ScenarioFile::parse("s.toml", Arc::new(text), Some(Path::new("scenarios"))).unwrap();
    assert!(Scenario::resolve(file).is_ok());
}

/// Recorded values: 5·10⁷ (samples × columns), a different message.
#[test]
fn recorded_values_limit_has_its_own_message() {
    let m = setup_error(&[("t_end", "t_end = 1e6"), ("dt", "dt = 1.0")]);
    assert!(m.contains("values, more than the limit of 50000000"), "{m}");
    assert!(!m.contains("steps"), "{m}");
}

/// Rewriting steps per expression: 10⁴. Each step divides one term by the rule's leading
/// monomial once; five terms `x1^4096·…` with the rule `x1² → y` need 5·2048 steps.
#[test]
fn rewriting_limit_has_its_own_message() {
    let mut t = SymbolTable::new();
    let x: Vec<_> = (0..3)
        .map(|i| {
            t.try_add(&format!("x{}", i + 1), SymbolKind::State(i))
                .unwrap()
        })
        .collect();
    let y = t.try_add("y", SymbolKind::Output(0)).unwrap();
    let h = Expr::sym(x[0]).pow(2).unwrap();
    let rw = Rewriter::from_outputs(&t, &[y], &[h]).unwrap();
    let term = |others: Vec<(usize, i32)>| {
        let mut f = vec![(Atom::Sym(x[0]), 4096)];
        f.extend(others.into_iter().map(|(i, e)| (Atom::Sym(x[i]), e)));
        Expr::term(Rat::one(), Monomial::from_factors(f))
    };
    let mut e = Expr::zero();
    for others in [
        vec![(1, 1)],
        vec![(2, 1)],
        vec![(1, 2)],
        vec![(2, 2)],
        vec![(1, 1), (2, 1)],
    ] {
        e = e.add(&term(others));
    }
    let err = rw.rewrite(&e).unwrap_err();
    assert_eq!(err, SymError::RewriteLimit(REWRITE_STEP_LIMIT));
    assert_eq!(REWRITE_STEP_LIMIT, 10_000);
    assert!(err
        .to_string()
        .contains("did not terminate within 10000 steps"));
    // Four such terms (8192 steps) are within the limit.
    let mut e = Expr::zero();
    for others in [vec![(1, 1)], vec![(2, 1)], vec![(1, 2)], vec![(2, 2)]] {
        e = e.add(&term(others));
    }
    assert!(rw.rewrite(&e).is_ok());
}

/// Number literals: 400 digits and decimal exponents ±400 are accepted, 401 are not, each
/// with its own message.
#[test]
fn literal_limits_have_their_own_messages() {
    assert!(parse(&"7".repeat(400)).is_ok());
    let m = parse(&"7".repeat(401)).unwrap_err();
    assert!(m.message.contains("too many digits"), "{}", m.message);
    assert!(parse("1e400").is_ok());
    assert!(parse("1e-400").is_ok());
    let m = parse("1e401").unwrap_err();
    assert!(
        m.message.contains("exponent") && m.message.contains("out of range"),
        "{}",
        m.message
    );
    assert!(!m.message.contains("digits"));
}

/// Nesting: 64 levels parse, 65 do not.
#[test]
fn depth_64_parses_and_65_does_not() {
    assert_eq!(MAX_DEPTH, 64);
    let nest = |n: usize| format!("{}a{}", "sin(".repeat(n), ")".repeat(n));
    let deepest_ok = (1..200)
        .take_while(|&n| parse(&nest(n)).is_ok())
        .last()
        .unwrap();
    let m = parse(&nest(deepest_ok + 1)).unwrap_err();
    assert!(m.message.contains("nested too deeply"), "{}", m.message);
    // The documented value is the number of nested calls accepted (it was 20: the parser
    // counted three of its frames per level).
    assert_eq!(deepest_ok, 64, "sin() nests {deepest_ok} deep");
    let parens = |n: usize| format!("{}a{}", "(".repeat(n), ")".repeat(n));
    let deepest_ok = (1..200)
        .take_while(|&n| parse(&parens(n)).is_ok())
        .last()
        .unwrap();
    assert_eq!(deepest_ok, 64, "parentheses nest {deepest_ok} deep");
    let signs = |n: usize| format!("{}a", "-".repeat(n));
    assert!(parse(&signs(64)).is_ok());
    assert!(parse(&signs(65))
        .unwrap_err()
        .message
        .contains("nested too deeply"));
}

/// Integer exponents: ±64 accepted, ±65 not (a single term's power above 32 was refused as
/// an oversized constant: `Rat::bits` counted 128 bits for every small value).
#[test]
fn exponent_64_is_accepted_and_65_is_not() {
    assert_eq!(MAX_EXPONENT, 64);
    for s in [
        "a^33",
        "a^64",
        "a^-64",
        "(2*a)^64",
        "(a/3)^64",
        "(a + 1)^64",
    ] {
        assert!(
            parse(s).is_ok(),
            "{s}: {:?}",
            parse(s).err().map(|e| e.message)
        );
    }
    for s in ["a^65", "a^-65"] {
        let m = parse(s).unwrap_err();
        assert!(m.message.contains("exponent"), "{s}: {}", m.message);
    }
}

/// The term limit: a product needing exactly the limit's number of terms is made, one more
/// is refused with both numbers; the limit is this thread's for the duration of
/// `with_max_terms` only (restored after, also after a panic; 0 means 1).
#[test]
fn term_limit_is_exact_and_restored() {
    use gpebo::expr::limits::{max_terms, with_max_terms, DEFAULT_MAX_TERMS};
    let mut t = SymbolTable::new();
    let s: Vec<Expr> = ["a", "b", "c"]
        .iter()
        .enumerate()
        .map(|(i, n)| Expr::sym(t.try_add(n, SymbolKind::State(i)).unwrap()))
        .collect();
    let three = s[0].add(&s[1]).add(&s[2]);
    let two = s[0].add(&Expr::int(1));
    assert_eq!(max_terms(), DEFAULT_MAX_TERMS);
    assert_eq!(
        with_max_terms(6, || three.mul(&two).map(|e| e.terms().len())),
        Ok(6)
    );
    assert_eq!(
        with_max_terms(5, || three.mul(&two)),
        Err(SymError::TooManyTerms {
            needed: 6,
            limit: 5
        })
    );
    assert_eq!(with_max_terms(7, max_terms), 7);
    assert_eq!(with_max_terms(0, max_terms), 1);
    assert_eq!(
        with_max_terms(9, || (
            max_terms(),
            with_max_terms(4, max_terms),
            max_terms()
        )),
        (9, 4, 9)
    );
    assert_eq!(max_terms(), DEFAULT_MAX_TERMS);
    let panicked = std::panic::catch_unwind(|| with_max_terms(3, || panic!("inside")));
    assert!(panicked.is_err());
    assert_eq!(max_terms(), DEFAULT_MAX_TERMS);
}

/// Powers of powers: a factor may reach the exponent 4096 (either sign), not 4097.
#[test]
fn monomial_exponent_4096_is_accepted_and_4097_is_not() {
    use gpebo::expr::limits::MAX_MONOMIAL_EXPONENT;
    assert_eq!(MAX_MONOMIAL_EXPONENT, 4096);
    let mut t = SymbolTable::new();
    let x = t.try_add("x", SymbolKind::State(0)).unwrap();
    let xe = |e: i32| Expr::term(Rat::one(), Monomial::from_factors(vec![(Atom::Sym(x), e)]));
    let x64 = Expr::sym(x).pow(64).unwrap();
    assert_eq!(x64.pow(64), Ok(xe(4096)));
    assert_eq!(x64.pow(-64), Ok(xe(-4096)));
    assert_eq!(xe(-64).pow(64), Ok(xe(-4096)));
    for (base, n, exponent) in [(4097, 1, 4097), (4097, -1, -4097), (-4097, 1, -4097)] {
        assert_eq!(
            xe(base).pow(n),
            Err(SymError::ExponentTooLarge {
                exponent,
                limit: 4096
            }),
            "x^{base} ^ {n}"
        );
    }
    assert_eq!(xe(2048).pow(2), Ok(xe(4096)));
    assert!(xe(2049).pow(2).is_err());
}

/// Exact constants: a product of 2048 bits (numerator plus denominator: 2^2046 has
/// 2047 + 1) is made, one of 2049 is refused with both numbers.
#[test]
fn constant_of_2048_bits_is_accepted_and_2049_is_not() {
    let two = |k: i32| Expr::term(Rat::int(2).pow(k), Monomial::one());
    assert_eq!(two(1023).mul(&two(1023)), Ok(two(2046)));
    assert_eq!(
        two(1023).mul(&two(1024)),
        Err(SymError::ConstantTooLarge {
            bits: 2049,
            limit: 2048
        })
    );
    assert_eq!(two(1).mul(&two(2)), Ok(two(3)));
}
