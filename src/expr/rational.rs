//! Exact rationals with a fast path: values that fit `i64/i64` live inline (no allocation);
//! only larger ones fall back to a boxed `BigRational`. Canonical: a value that fits is always
//! stored small, so structural equality and hashing are value equality.

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{Signed, ToPrimitive};
use std::cmp::Ordering;
use std::fmt;

/// An exact rational number.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Rat {
    /// `n/d` with `d > 0` and `gcd(n, d) = 1`.
    Small(i64, i64),
    /// Anything that does not fit.
    Big(Box<BigRational>),
}

fn gcd_u128(mut a: u128, mut b: u128) -> u128 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

impl Rat {
    /// 0.
    pub fn zero() -> Self {
        Rat::Small(0, 1)
    }

    /// 1.
    pub fn one() -> Self {
        Rat::Small(1, 1)
    }

    /// An integer.
    pub fn int(n: i64) -> Self {
        Rat::Small(n, 1)
    }

    /// `n/d` from 128-bit parts (d ≠ 0), reduced; stays small when it fits.
    fn from_i128(n: i128, d: i128) -> Self {
        debug_assert!(d != 0);
        let neg = (n < 0) != (d < 0);
        let (un, ud) = (n.unsigned_abs(), d.unsigned_abs());
        let g = gcd_u128(un, ud).max(1);
        let (un, ud) = (un / g, ud / g);
        if un <= i64::MAX as u128 && ud <= i64::MAX as u128 {
            let n = un as i64;
            return Rat::Small(if neg { -n } else { n }, ud as i64);
        }
        let bn = BigInt::from(un);
        Rat::from_big(BigRational::new_raw(
            if neg { -bn } else { bn },
            BigInt::from(ud),
        ))
    }

    /// From a big rational (normalised to small when it fits).
    pub fn from_big(r: BigRational) -> Self {
        if let (Some(n), Some(d)) = (r.numer().to_i64(), r.denom().to_i64()) {
            return Rat::Small(n, d);
        }
        Rat::Big(Box::new(r))
    }

    /// `n/d` (d ≠ 0).
    pub fn new(n: BigInt, d: BigInt) -> Self {
        Rat::from_big(BigRational::new(n, d))
    }

    /// An integer from a big integer.
    pub fn from_integer(n: BigInt) -> Self {
        Rat::from_big(BigRational::from_integer(n))
    }

    fn big(&self) -> BigRational {
        match self {
            Rat::Small(n, d) => BigRational::new_raw(BigInt::from(*n), BigInt::from(*d)),
            Rat::Big(b) => (**b).clone(),
        }
    }

    /// Size in bits of numerator plus denominator.
    ///
    /// Exact for small values too: with a flat 128 every single-term power above 32 (`a^33`,
    /// coefficient 1) was refused as "an exact constant needs 4096 bits".
    pub fn bits(&self) -> u64 {
        match self {
            Rat::Small(n, d) => {
                u64::from(64 - n.unsigned_abs().leading_zeros())
                    + u64::from(64 - d.unsigned_abs().leading_zeros())
            }
            Rat::Big(b) => b.numer().bits() + b.denom().bits(),
        }
    }

    /// True for 0.
    pub fn is_zero(&self) -> bool {
        matches!(self, Rat::Small(0, _))
    }

    /// True for 1.
    pub fn is_one(&self) -> bool {
        matches!(self, Rat::Small(1, 1))
    }

    /// True below 0.
    pub fn is_negative(&self) -> bool {
        match self {
            Rat::Small(n, _) => *n < 0,
            Rat::Big(b) => b.is_negative(),
        }
    }

    /// True for an integer.
    pub fn is_integer(&self) -> bool {
        match self {
            Rat::Small(_, d) => *d == 1,
            Rat::Big(b) => b.is_integer(),
        }
    }

    /// The numerator.
    pub fn numer(&self) -> BigInt {
        match self {
            Rat::Small(n, _) => BigInt::from(*n),
            Rat::Big(b) => b.numer().clone(),
        }
    }

    /// The (positive) denominator.
    pub fn denom(&self) -> BigInt {
        match self {
            Rat::Small(_, d) => BigInt::from(*d),
            Rat::Big(b) => b.denom().clone(),
        }
    }

    /// The integer part, truncated toward zero.
    pub fn to_integer(&self) -> BigInt {
        match self {
            Rat::Small(n, d) => BigInt::from(n / d),
            Rat::Big(b) => b.to_integer(),
        }
    }

    /// The nearest float.
    pub fn to_f64(&self) -> Option<f64> {
        match self {
            Rat::Small(n, d) => Some(*n as f64 / *d as f64),
            Rat::Big(b) => b.to_f64(),
        }
    }

    /// |self|.
    pub fn abs(&self) -> Rat {
        if self.is_negative() {
            -self
        } else {
            self.clone()
        }
    }

    /// 1/self (self ≠ 0).
    pub fn recip(&self) -> Rat {
        match self {
            Rat::Small(n, d) => Rat::from_i128(*d as i128, *n as i128),
            Rat::Big(b) => Rat::from_big(b.recip()),
        }
    }

    /// self^n for an integer n (self ≠ 0 when n < 0).
    pub fn pow(&self, n: i32) -> Rat {
        let base = if n < 0 { self.recip() } else { self.clone() };
        let mut result = Rat::one();
        let mut b = base;
        let mut k = n.unsigned_abs();
        while k > 0 {
            if k & 1 == 1 {
                result = &result * &b;
            }
            k >>= 1;
            if k > 0 {
                b = &b * &b;
            }
        }
        result
    }
}

impl std::ops::Neg for &Rat {
    type Output = Rat;
    fn neg(self) -> Rat {
        match self {
            Rat::Small(n, d) if *n != i64::MIN => Rat::Small(-n, *d),
            other => Rat::from_big(-other.big()),
        }
    }
}

impl std::ops::Neg for Rat {
    type Output = Rat;
    fn neg(self) -> Rat {
        -&self
    }
}

impl std::ops::Add for &Rat {
    type Output = Rat;
    fn add(self, o: &Rat) -> Rat {
        match (self, o) {
            (Rat::Small(a, b), Rat::Small(c, d)) => {
                let (a, b, c, d) = (*a as i128, *b as i128, *c as i128, *d as i128);
                // |a*d + c*b| < 2^127 since every factor is below 2^63.
                Rat::from_i128(a * d + c * b, b * d)
            }
            _ => Rat::from_big(self.big() + o.big()),
        }
    }
}

impl std::ops::Sub for &Rat {
    type Output = Rat;
    fn sub(self, o: &Rat) -> Rat {
        self + &(-o)
    }
}

impl std::ops::Mul for &Rat {
    type Output = Rat;
    fn mul(self, o: &Rat) -> Rat {
        match (self, o) {
            (Rat::Small(a, b), Rat::Small(c, d)) => {
                Rat::from_i128(*a as i128 * *c as i128, *b as i128 * *d as i128)
            }
            _ => Rat::from_big(self.big() * o.big()),
        }
    }
}

impl std::ops::Div for &Rat {
    type Output = Rat;
    fn div(self, o: &Rat) -> Rat {
        #[allow(clippy::suspicious_arithmetic_impl)] // division is multiplication by the reciprocal
        let q = self * &o.recip();
        q
    }
}

impl std::ops::AddAssign<Rat> for Rat {
    fn add_assign(&mut self, o: Rat) {
        *self = &*self + &o;
    }
}

impl Ord for Rat {
    fn cmp(&self, o: &Rat) -> Ordering {
        match (self, o) {
            (Rat::Small(a, b), Rat::Small(c, d)) => {
                (*a as i128 * *d as i128).cmp(&(*c as i128 * *b as i128))
            }
            _ => self.big().cmp(&o.big()),
        }
    }
}

impl PartialOrd for Rat {
    fn partial_cmp(&self, o: &Rat) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl fmt::Display for Rat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rat::Small(n, 1) => write!(f, "{n}"),
            Rat::Small(n, d) => write!(f, "{n}/{d}"),
            Rat::Big(b) => write!(f, "{b}"),
        }
    }
}

impl Default for Rat {
    fn default() -> Self {
        Rat::zero()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_and_big_agree() {
        let a = Rat::Small(i64::MAX, 3);
        let b = Rat::Small(i64::MAX - 1, 7);
        let s = &a + &b;
        assert!(matches!(s, Rat::Big(_)));
        assert_eq!(&s - &b, a, "back to small after subtraction");
        assert_eq!((&a * &a.recip()), Rat::one());
        assert_eq!(Rat::Small(1, 2).pow(-3), Rat::int(8));
        assert!(Rat::Small(-1, 2) < Rat::Small(1, 3));
        assert_eq!(
            -Rat::Small(i64::MIN, 1),
            Rat::from_integer(-BigInt::from(i64::MIN))
        );
    }
}
