//! Reproducers found by fuzzing (fuzz/, cargo-fuzz). Each one goes through the public entry
//! point it was found on and must come back as `Ok` or `Err`: no panic, no stack overflow,
//! no hang. Every case runs on its own thread with the main thread's usual 8 MiB stack and a
//! wall-clock bound, so a regression fails this test instead of hanging the suite.

use std::sync::{mpsc, Arc};
use std::time::Duration;

/// Generous wall-clock bound per reproducer (the fixed code answers in milliseconds).
const BOUND: Duration = Duration::from_secs(20);

fn bounded<R: Send + 'static>(what: &str, f: impl FnOnce() -> R + Send + 'static) -> R {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name(what.to_string())
        .stack_size(8 << 20)
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
            let _ = tx.send(r);
        })
        .expect("spawn");
    match rx.recv_timeout(BOUND) {
        Ok(Ok(r)) => {
            handle.join().expect("join");
            r
        }
        Ok(Err(p)) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("{what}: panicked: {msg}")
        }
        // The thread is left running; the test process ends with the failure.
        Err(_) => panic!("{what}: no answer within {BOUND:?}"),
    }
}

/// `parse` and then `parse_expr` with every identifier accepted as a fresh state, as the
/// `expr_parse` fuzz target does. Returns the number of terms, or the error's message, so
/// that each reproducer asserts the outcome it expects (a build that wraps an exponent
/// silently, or loses a limit, fails here).
fn expr(src: &'static str) -> Result<String, String> {
    bounded(src.get(..40).unwrap_or(src), move || {
        use gpebo::expr::{parse, parse_expr, SymbolKind, SymbolTable};
        let _ = parse::parse(src);
        let mut symbols = SymbolTable::new();
        let mut resolve = |name: &str, _s: &parse::Span| {
            if let Some(id) = symbols.get(name) {
                return Ok(id);
            }
            let n = symbols.len();
            Ok(symbols.add_fresh(name, SymbolKind::State(n)))
        };
        match parse_expr(src, &mut resolve) {
            Ok(e) => Ok(e.to_text(&symbols)),
            Err(e) => Err(e.message),
        }
    })
}

fn expr_owned(src: String) -> Result<String, String> {
    let leaked: &'static str = Box::leak(src.into_boxed_str());
    expr(leaked)
}

/// The error of `r`, which must be one.
fn error(r: Result<String, String>) -> String {
    match r {
        Ok(v) => panic!("expected an error, got `{}`", v.get(..60).unwrap_or(&v)),
        Err(m) => m,
    }
}

/// A model through `parse_model` and, when it loads, `design` with the default options.
#[allow(dead_code)]
fn model_and_design(src: &'static str) {
    bounded("model", move || {
        if let Ok(m) = gpebo::model::parse_model("fuzz.toml", Arc::new(src.to_string())) {
            let _ = gpebo::design::design(&m, &gpebo::immersion::Options::default());
        }
    })
}

/// A scenario through `ScenarioFile::parse` and `Scenario::resolve`.
#[allow(dead_code)]
fn scenario(src: &'static str) {
    bounded("scenario", move || {
        use gpebo::simulation::{Scenario, ScenarioFile};
        if let Ok(f) = ScenarioFile::parse("fuzz.toml", Arc::new(src.to_string()), None) {
            let _ = Scenario::resolve(f);
        }
    })
}

// F1: exponent overflow. `(...(x^64)...)^64` saturates a monomial exponent at i32::MAX
// (Monomial::pow), and the product with `x` then adds 1 to it (Monomial::mul):
// "attempt to add with overflow" at src/expr/canonical.rs:213 with debug assertions, a wrapped
// exponent (x^-2147483648) without.
#[test]
fn f1_saturated_exponent_times_symbol() {
    let m = error(expr("(((((x^64)^64)^64)^64)^64)^64*x"));
    assert_eq!(
        m,
        "exponent 262144 is larger than the limit of 4096 in absolute value"
    );
    // Within the limit the exponent is exact (not saturated, not wrapped).
    assert_eq!(expr("((x^64)^64)*x^-1").unwrap(), "x^4095");
}

// F2: unbounded coefficient growth. Each `^64` is within the exponent limit, but the exact
// coefficient doubles its size 64-fold per level: 2^(64^5) is a 128 MiB integer.
#[test]
fn f2_constant_tower() {
    let m = error(expr("((((2^64)^64)^64)^64)^64"));
    assert!(m.contains("more than the limit of 2048"), "{m}");
    // One level is an ordinary (big) constant.
    assert_eq!(expr("2^64").unwrap(), "18446744073709551616");
}

// F2, one level more: 2^(64^6) would be a 8 GiB integer.
#[test]
fn f2_constant_tower_6() {
    let m = error(expr("(((((2^64)^64)^64)^64)^64)^64"));
    assert!(m.contains("more than the limit of 2048"), "{m}");
}

// F3: found by the expr_parse fuzzer (timeout): a 3-term sum to the 22nd power with 13/10
// coefficients: few terms, but thousands-of-digit rationals, each product reduced by a gcd.
#[test]
fn f3_fuzzer_timeout_power_of_sum() {
    let m = error(expr("0-Kp*((-1.3*t)^44- 6 -1.3*t)^22- 66"));
    assert!(m.contains("bits, more than the limit of 2048"), "{m}");
}

// F3, second fuzzer artifact (timeout-ec939a80...).
#[test]
fn f3_fuzzer_timeout_nested_powers() {
    let m = error(expr(
        "07-2^47- 6-Kp*(6-Kp*(y -222222220222222222221.7*t)^47- y -1.7*t)^16- 64",
    ));
    assert!(m.contains("bits, more than the limit of 2048"), "{m}");
}

// F4: stack overflow. A long flat chain `x+x+...+x` (or `*`) is parsed by a loop, so the
// parser's depth limit (MAX_DEPTH = 64) never sees it, but the tree is 10 000 levels deep
// and `lower` (and the tree's Drop) recurse on it.
#[test]
fn f4_long_sum_chain() {
    assert_eq!(expr_owned(vec!["x"; 10_000].join("+")).unwrap(), "10000*x");
}

#[test]
fn f4_long_product_chain() {
    // A product chain is not a power: the monomial exponent grows by multiplication and is
    // exact (the 4096 bound applies to powers of powers, F1).
    assert_eq!(expr_owned(vec!["x"; 10_000].join("*")).unwrap(), "x^10000");
}
