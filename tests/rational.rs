//! The exact rationals of the symbolic core against `num_rational::BigRational`: every
//! operation, on values that stay small, cross into big and come back.

use gpebo::expr::Rat;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, Zero};
use proptest::prelude::*;

fn to_big(r: &Rat) -> BigRational {
    BigRational::new(r.numer(), r.denom())
}

fn from_big(b: &BigRational) -> Rat {
    Rat::new(b.numer().clone(), b.denom().clone())
}

/// Numerators and denominators from tiny to near `i64::MAX`, so sums and products overflow
/// the inline representation.
fn arb_int() -> impl Strategy<Value = i64> {
    prop_oneof![
        -20i64..20,
        any::<i32>().prop_map(i64::from),
        any::<i64>().prop_filter("not MIN", |v| *v != i64::MIN),
        (0i64..1000).prop_map(|k| i64::MAX - k),
    ]
}

fn arb_rat() -> impl Strategy<Value = BigRational> {
    (
        arb_int(),
        arb_int().prop_filter("d != 0", |d| *d != 0),
        0u32..3,
    )
        .prop_map(|(n, d, sq)| {
            let mut r = BigRational::new(BigInt::from(n), BigInt::from(d));
            // Sometimes a value that is big from the start.
            for _ in 0..sq {
                r = &r * &r + BigRational::new(BigInt::from(1), BigInt::from(3));
            }
            r
        })
}

/// The representation is canonical: small whenever it fits, reduced, positive denominator.
fn assert_canonical(r: &Rat) {
    match r {
        Rat::Small(n, d) => {
            assert!(*d > 0);
            assert_eq!(num_integer::gcd(*n, *d), 1, "{n}/{d}");
        }
        Rat::Big(b) => {
            let fits = i64::try_from(b.numer().clone()).is_ok()
                && i64::try_from(b.denom().clone()).is_ok();
            assert!(!fits, "{b} fits but is stored big");
            assert!(b.denom().is_positive());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arithmetic_agrees_with_big_rational(a in arb_rat(), b in arb_rat(), e in -4i32..5) {
        let (ra, rb) = (from_big(&a), from_big(&b));
        assert_canonical(&ra);
        assert_canonical(&rb);
        prop_assert_eq!(to_big(&ra), a.clone());
        let cases: Vec<(&str, Rat, BigRational)> = vec![
            ("+", &ra + &rb, &a + &b),
            ("-", &ra - &rb, &a - &b),
            ("*", &ra * &rb, &a * &b),
            ("neg", -&ra, -a.clone()),
            ("abs", ra.abs(), a.abs()),
        ];
        for (op, got, want) in cases {
            assert_canonical(&got);
            prop_assert_eq!(to_big(&got), want, "{}", op);
        }
        if !b.is_zero() {
            let got = &ra / &rb;
            assert_canonical(&got);
            prop_assert_eq!(to_big(&got), &a / &b);
            let got = rb.recip();
            assert_canonical(&got);
            prop_assert_eq!(to_big(&got), b.recip());
        }
        if !(a.is_zero() && e < 0) && a.numer().bits() + a.denom().bits() < 512 {
            let got = ra.pow(e);
            assert_canonical(&got);
            let want = if e >= 0 { num_traits::pow(a.clone(), e as usize) } else { num_traits::pow(a.recip(), (-e) as usize) };
            prop_assert_eq!(to_big(&got), want, "pow {}", e);
        }
        prop_assert_eq!(ra.cmp(&rb), a.cmp(&b));
        prop_assert_eq!(ra == rb, a == b);
        prop_assert_eq!(ra.is_zero(), a.is_zero());
        prop_assert_eq!(ra.is_one(), a.is_one());
        prop_assert_eq!(ra.is_negative(), a.is_negative());
        prop_assert_eq!(ra.is_integer(), a.is_integer());
        let mut acc = ra.clone();
        acc += rb.clone();
        prop_assert_eq!(to_big(&acc), &a + &b);
        // to_f64 is the nearest double (or close to it) when the value is in range.
        if let Some(f) = ra.to_f64() {
            let (n, d) = (a.numer().to_string().parse::<f64>().unwrap(), a.denom().to_string().parse::<f64>().unwrap());
            let want = n / d;
            if want.is_finite() && want != 0.0 {
                prop_assert!((f - want).abs() <= 4.0 * f64::EPSILON * want.abs(), "{} vs {}", f, want);
            }
        }
        prop_assert_eq!(ra.to_string(), if a.is_integer() { a.numer().to_string() } else { format!("{}/{}", a.numer(), a.denom()) });
    }
}

/// `bits` is the size of the numerator plus that of the denominator, the same for a small
/// value as for the big one with the same value (the coefficient limit reads it).
#[test]
fn bits_is_the_size_of_numerator_and_denominator() {
    let big = |r: &Rat| to_big(r).numer().bits() + to_big(r).denom().bits();
    let cases = [
        (Rat::zero(), 1),
        (Rat::one(), 2),
        (Rat::Small(5, 3), 5),
        (Rat::Small(-8, 1), 5),
        (Rat::Small(-1, 12), 5),
        (Rat::Small(i64::MAX, 1), 64),
        (Rat::Small(1, i64::MAX), 64),
        (Rat::Small(i64::MIN, 1), 65),
    ];
    for (r, want) in cases {
        assert_eq!(r.bits(), want, "{r}");
        assert_eq!(r.bits(), big(&r), "{r}");
    }
    // (2^70 + 1)/3: 71 + 2 bits, stored big.
    let p70: BigInt = BigInt::from(1u8) << 70u32;
    let b = Rat::new(p70 + BigInt::from(1u8), BigInt::from(3));
    assert!(matches!(b, Rat::Big(_)));
    assert_eq!(b.bits(), 73);
}

/// `to_integer` truncates toward zero, small or big.
#[test]
fn to_integer_truncates_toward_zero() {
    let cases = [
        (Rat::Small(7, 2), 3),
        (Rat::Small(-7, 2), -3),
        (Rat::Small(1, 3), 0),
        (Rat::Small(-1, 3), 0),
        (Rat::int(6), 6),
        (Rat::int(-6), -6),
        (Rat::Small(i64::MAX, 2), i64::MAX / 2),
    ];
    for (r, want) in cases {
        assert_eq!(r.to_integer(), BigInt::from(want), "{r}");
    }
    let p70: BigInt = BigInt::from(1u8) << 70u32;
    let p69: BigInt = BigInt::from(1u8) << 69u32;
    let b = Rat::new(-(p70 + BigInt::from(1u8)), BigInt::from(2));
    assert_eq!(b.to_integer(), -p69);
}

/// Edge values the random cases reach only by chance: a zeroth power (of 0 too), the
/// negation and the magnitude of `i64::MIN` (which does not fit once negated), and the
/// default value.
#[test]
fn edge_values_are_exact() {
    for r in [
        Rat::zero(),
        Rat::one(),
        Rat::Small(-2, 3),
        Rat::int(i64::MAX),
    ] {
        assert_eq!(r.pow(0), Rat::one(), "{r}^0");
    }
    assert_eq!(Rat::zero().pow(3), Rat::zero());
    let min = Rat::Small(i64::MIN, 1);
    let two63: BigInt = BigInt::from(1u8) << 63u32;
    for got in [-&min, -min.clone(), min.abs()] {
        assert_canonical(&got);
        assert_eq!(got, Rat::from_integer(two63.clone()));
    }
    let min_half = Rat::Small(i64::MIN + 1, 2);
    assert_eq!(-&min_half, Rat::Small(i64::MAX, 2));
    assert_eq!(Rat::default(), Rat::zero());
}

/// Every operation on every pair of a fixed list of values: 0, ±1, small fractions and the
/// edges of `i64`, which the random cases reach only by chance (`0` in about one case of
/// 500), deterministically.
#[test]
fn fixed_edge_values_agree_with_big_rational() {
    let ints = [
        0,
        1,
        -1,
        2,
        -3,
        7,
        i64::MAX,
        i64::MAX - 1,
        -i64::MAX,
        i64::MIN,
        1 << 32,
    ];
    let mut values = Vec::new();
    for &n in &ints {
        for &d in &[1i64, 2, 3, i64::MAX, 1 << 32] {
            values.push(BigRational::new(BigInt::from(n), BigInt::from(d)));
        }
    }
    for a in &values {
        let ra = from_big(a);
        assert_canonical(&ra);
        assert_eq!(ra.is_zero(), a.is_zero(), "{a}");
        assert_eq!(ra.is_one(), a.is_one(), "{a}");
        assert_eq!(ra.is_negative(), a.is_negative(), "{a}");
        assert_eq!(ra.is_integer(), a.is_integer(), "{a}");
        assert_eq!(to_big(&-&ra), -a.clone(), "-{a}");
        assert_eq!(to_big(&ra.abs()), a.abs(), "|{a}|");
        for e in -3..4 {
            if !(a.is_zero() && e < 0) {
                let want = if e >= 0 {
                    num_traits::pow(a.clone(), e as usize)
                } else {
                    num_traits::pow(a.recip(), (-e) as usize)
                };
                let got = ra.pow(e);
                assert_canonical(&got);
                assert_eq!(to_big(&got), want, "{a}^{e}");
            }
        }
        for b in &values {
            let rb = from_big(b);
            for (op, got, want) in [
                ("+", &ra + &rb, a + b),
                ("-", &ra - &rb, a - b),
                ("*", &ra * &rb, a * b),
            ] {
                assert_canonical(&got);
                assert_eq!(to_big(&got), want, "{a} {op} {b}");
            }
            if !b.is_zero() {
                let got = &ra / &rb;
                assert_canonical(&got);
                assert_eq!(to_big(&got), a / b, "{a} / {b}");
            }
            assert_eq!(ra.cmp(&rb), a.cmp(b), "{a} cmp {b}");
            assert_eq!(ra.partial_cmp(&rb), Some(a.cmp(b)), "{a} partial_cmp {b}");
            assert_eq!(ra < rb, a < b, "{a} < {b}");
            assert_eq!(ra == rb, a == b, "{a} == {b}");
        }
    }
}
