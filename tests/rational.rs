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
