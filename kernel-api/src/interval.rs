//! Outward-rounded interval arithmetic: the number type of the generated *interval
//! kernels* (`<model>::interval::*`) and of the interpreter's `codegen::Tape::eval_interval`. Every
//! operation returns an interval that contains the exact real result for every choice of
//! real operands inside its arguments, so a kernel evaluated on boxes encloses the
//! kernel's exact value (the formula in real arithmetic) over the whole box. That is what
//! the verifier's region arguments need (entry bounds of a Jacobian over a velocity and
//! attitude box), where sampling would only be evidence.
//!
//! Rounding: `+ − × ÷` and `sqrt` are correctly rounded in IEEE 754, so one step outwards
//! (`next_down`/`next_up`) of the nearest result is an enclosure. `sin`, `cos` and
//! `atan` come from the platform's libm, which is not correctly rounded: their results are
//! widened by [`LIBM_SLACK`] (far above the documented few-ulp error). An operation that
//! cannot be bounded (division by an interval containing 0, a root of a negative number,
//! NaN) returns [`Interval::ENTIRE`], never a narrower guess.

use std::f64::consts::{FRAC_PI_2, PI};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Absolute widening of `sin`, `cos` results and relative widening of `atan` results.
pub const LIBM_SLACK: f64 = 1e-14;

/// A closed interval `[lo, hi]` of reals (`lo ≤ hi`; infinite ends allowed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Interval {
    /// `(−∞, ∞)`: nothing is known.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// `[lo, hi]`; `ENTIRE` when an end is NaN or `lo > hi`.
    pub fn new(lo: f64, hi: f64) -> Interval {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            Interval::ENTIRE
        } else {
            Interval { lo, hi }
        }
    }

    /// The point `[x, x]`.
    pub const fn point(x: f64) -> Interval {
        Interval { lo: x, hi: x }
    }

    /// `[−r, r]`.
    pub fn symmetric(r: f64) -> Interval {
        Interval::new(-r.abs(), r.abs())
    }

    /// Whether `x` lies in the interval.
    pub fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// `max(|lo|, |hi|)`: the largest magnitude in the interval.
    pub fn magnitude(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// Whether both ends are finite.
    pub fn is_bounded(self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// The smallest interval containing both.
    pub fn hull(self, other: Interval) -> Interval {
        Interval::new(self.lo.min(other.lo), self.hi.max(other.hi))
    }

    /// `[lo, hi]` from two roundings-to-nearest, one step outwards each.
    fn outward(lo: f64, hi: f64) -> Interval {
        Interval::new(lo.next_down(), hi.next_up())
    }

    /// `|x|` over the interval.
    pub fn abs(self) -> Interval {
        if self.lo >= 0.0 {
            self
        } else if self.hi <= 0.0 {
            -self
        } else {
            Interval::new(0.0, self.magnitude())
        }
    }

    /// `√x`; `ENTIRE` when the interval reaches below 0 (the kernel would be NaN there).
    pub fn sqrt(self) -> Interval {
        if self.lo < 0.0 {
            return Interval::ENTIRE;
        }
        Interval::new(
            self.lo.sqrt().next_down().max(0.0),
            self.hi.sqrt().next_up(),
        )
    }

    /// `xⁿ` for any integer `n` (negative: `1 / x^|n|`).
    pub fn powi(self, n: i32) -> Interval {
        if n < 0 {
            return Interval::point(1.0) / self.powi(-n);
        }
        // even powers of |x| are monotone on [0, ∞): tight; odd powers are monotone
        let base = if n % 2 == 0 { self.abs() } else { self };
        (0..n).fold(Interval::point(1.0), |acc, _| acc * base)
    }

    /// `atan x` (monotone).
    pub fn atan(self) -> Interval {
        let widen = |y: f64, s: f64| y + s * (LIBM_SLACK * y.abs() + f64::MIN_POSITIVE);
        Interval::new(
            widen(self.lo.atan(), -1.0).max(-FRAC_PI_2.next_up()),
            widen(self.hi.atan(), 1.0).min(FRAC_PI_2.next_up()),
        )
    }

    /// `exp x` (monotone; never below 0).
    pub fn exp(self) -> Interval {
        let widen = |y: f64, s: f64| y + s * (LIBM_SLACK * y.abs() + f64::MIN_POSITIVE);
        Interval::new(
            widen(self.lo.exp(), -1.0).max(0.0),
            widen(self.hi.exp(), 1.0),
        )
    }

    /// `ln x` (monotone on `x > 0`; an interval reaching below 0 is not in its domain and
    /// gives [`Interval::ENTIRE`]).
    pub fn ln(self) -> Interval {
        if self.lo < 0.0 {
            return Interval::ENTIRE;
        }
        let widen = |y: f64, s: f64| y + s * (LIBM_SLACK * y.abs() + f64::MIN_POSITIVE);
        let lo = if self.lo == 0.0 {
            f64::NEG_INFINITY
        } else {
            widen(self.lo.ln(), -1.0)
        };
        Interval::new(lo, widen(self.hi.ln(), 1.0))
    }

    /// `atan2(self, x)`: `atan(y/x)` where `x > 0` throughout (the right half-plane, where
    /// `atan2` is continuous); elsewhere only the range `[−π, π]` is claimed.
    pub fn atan2(self, x: Interval) -> Interval {
        let range = Interval::new(-PI.next_up(), PI.next_up());
        if x.lo > 0.0 {
            let a = (self / x).atan();
            return Interval::new(a.lo.max(range.lo), a.hi.min(range.hi));
        }
        range
    }

    /// `sin x`.
    pub fn sin(self) -> Interval {
        self.periodic(f64::sin, FRAC_PI_2, -FRAC_PI_2)
    }

    /// `cos x`.
    pub fn cos(self) -> Interval {
        self.periodic(f64::cos, 0.0, PI)
    }

    /// A 2π-periodic function with values in `[−1, 1]`, its maximum at `peak + 2kπ` and
    /// minimum at `trough + 2kπ`, monotone between them.
    fn periodic(self, f: fn(f64) -> f64, peak: f64, trough: f64) -> Interval {
        const FULL: Interval = Interval { lo: -1.0, hi: 1.0 };
        // beyond 1e6 the argument reduction and the critical-point test lose precision
        if !self.is_bounded() || self.hi - self.lo >= 6.0 || self.magnitude() > 1e6 {
            return FULL;
        }
        let (fa, fb) = (f(self.lo), f(self.hi));
        let mut lo = fa.min(fb) - LIBM_SLACK;
        let mut hi = fa.max(fb) + LIBM_SLACK;
        // a critical point within 1e-9 of the interval counts as inside (only widens)
        let reaches = |c: f64| {
            let k = ((self.lo - 1e-9 - c) / (2.0 * PI)).ceil();
            c + 2.0 * PI * k <= self.hi + 1e-9
        };
        if reaches(peak) {
            hi = 1.0;
        }
        if reaches(trough) {
            lo = -1.0;
        }
        Interval::new(lo.max(-1.0), hi.min(1.0))
    }

    /// `sign x` with `sign 0 = 0`.
    pub fn sign(self) -> Interval {
        Interval::new(crate::sign(self.lo), crate::sign(self.hi))
    }
}

/// `(sin x, cos x)`, the generated kernels' helper, in interval form.
pub fn sin_cos(x: Interval) -> (Interval, Interval) {
    (x.sin(), x.cos())
}

/// `sign x`, the generated kernels' helper, in interval form.
pub fn sign(x: Interval) -> Interval {
    x.sign()
}

impl From<f64> for Interval {
    fn from(x: f64) -> Interval {
        if x.is_nan() {
            Interval::ENTIRE
        } else {
            Interval::point(x)
        }
    }
}

impl Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval::new(-self.hi, -self.lo)
    }
}

impl Add for Interval {
    type Output = Interval;
    fn add(self, b: Interval) -> Interval {
        Interval::outward(self.lo + b.lo, self.hi + b.hi)
    }
}

impl Sub for Interval {
    type Output = Interval;
    fn sub(self, b: Interval) -> Interval {
        Interval::outward(self.lo - b.hi, self.hi - b.lo)
    }
}

/// `a·b` where an exact zero times an infinite end is 0 (the operands are finite reals).
fn end_product(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 { 0.0 } else { a * b }
}

impl Mul for Interval {
    type Output = Interval;
    fn mul(self, b: Interval) -> Interval {
        let p = [
            end_product(self.lo, b.lo),
            end_product(self.lo, b.hi),
            end_product(self.hi, b.lo),
            end_product(self.hi, b.hi),
        ];
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval::outward(lo, hi)
    }
}

impl Div for Interval {
    type Output = Interval;
    fn div(self, b: Interval) -> Interval {
        if b.lo <= 0.0 && b.hi >= 0.0 {
            return Interval::ENTIRE;
        }
        let q = [
            self.lo / b.lo,
            self.lo / b.hi,
            self.hi / b.lo,
            self.hi / b.hi,
        ];
        if q.iter().any(|x| x.is_nan()) {
            return Interval::ENTIRE;
        }
        let lo = q.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval::outward(lo, hi)
    }
}

macro_rules! mixed {
    ($tr:ident, $f:ident) => {
        impl $tr<f64> for Interval {
            type Output = Interval;
            fn $f(self, b: f64) -> Interval {
                self.$f(Interval::from(b))
            }
        }
        impl $tr<Interval> for f64 {
            type Output = Interval;
            fn $f(self, b: Interval) -> Interval {
                Interval::from(self).$f(b)
            }
        }
    };
}
mixed!(Add, add);
mixed!(Sub, sub);
mixed!(Mul, mul);
mixed!(Div, div);

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn interval() -> impl Strategy<Value = (Interval, f64)> {
        (-50.0f64..50.0, 0.0f64..10.0, 0.0f64..=1.0).prop_map(|(lo, w, s)| {
            let iv = Interval::new(lo, lo + w);
            (iv, (lo + s * w).clamp(iv.lo, iv.hi))
        })
    }

    proptest! {
        #[test]
        fn every_operation_encloses_its_point_values(
            (a, x) in interval(), (b, y) in interval(), n in -4i32..5
        ) {
            let checks = [
                ("+", a + b, x + y),
                ("-", a - b, x - y),
                ("*", a * b, x * y),
                ("neg", -a, -x),
                ("abs", a.abs(), x.abs()),
                ("sin", a.sin(), x.sin()),
                ("cos", a.cos(), x.cos()),
                ("atan", a.atan(), x.atan()),
                ("sign", a.sign(), crate::sign(x)),
                ("atan2", a.atan2(b), x.atan2(y)),
            ];
            for (name, iv, v) in checks {
                prop_assert!(iv.contains(v), "{name}: {v} not in {iv:?} ({a:?}, {b:?})");
            }
            if !b.contains(0.0) {
                prop_assert!((a / b).contains(x / y));
            }
            if a.lo >= 0.0 {
                prop_assert!(a.sqrt().contains(x.sqrt()));
                prop_assert!(a.ln().contains(x.ln()), "ln: {x} in {a:?}");
            }
            prop_assert!(a.exp().contains(x.exp()), "exp: {x} in {a:?}");
            if n >= 0 || !a.contains(0.0) {
                prop_assert!(a.powi(n).contains(x.powi(n)), "{a:?}^{n} ∌ {}", x.powi(n));
            }
        }
    }

    #[test]
    fn rounding_is_outward() {
        // 0.1 + 0.2 rounds to 0.30000000000000004 in f64; the exact sum of the two
        // doubles lies strictly between its neighbours, so the enclosure must straddle it
        let s = Interval::point(0.1) + Interval::point(0.2);
        assert!(s.lo < 0.1 + 0.2 && s.hi > 0.1 + 0.2);
        let third = Interval::point(1.0) / Interval::point(3.0);
        assert!(third.lo < 1.0 / 3.0 && third.hi > 1.0 / 3.0);
    }

    #[test]
    fn extrema_inside_the_interval_are_reached() {
        let s = Interval::new(1.0, 2.0).sin();
        assert_eq!(s.hi, 1.0);
        assert!((s.lo - 1f64.sin()).abs() < 1e-13);
        let c = Interval::new(-1.3, 1.3).cos();
        assert_eq!(c.hi, 1.0);
        assert!(c.lo <= 1.3f64.cos() && c.lo > 1.3f64.cos() - 1e-13);
        assert_eq!(Interval::ENTIRE.sin(), Interval::new(-1.0, 1.0));
        let sec = Interval::point(1.0) / Interval::new(-1.3, 1.3).cos();
        assert!(sec.hi >= 1.0 / 1.3f64.cos() && sec.hi < 1.0 / 1.3f64.cos() + 1e-12);
    }

    #[test]
    fn what_cannot_be_bounded_is_entire() {
        assert_eq!(
            Interval::point(1.0) / Interval::new(-1.0, 1.0),
            Interval::ENTIRE
        );
        assert_eq!(Interval::new(-1.0, 4.0).sqrt(), Interval::ENTIRE);
        assert_eq!(Interval::from(f64::NAN), Interval::ENTIRE);
        // 0 × (−∞, ∞) is 0: the operands are reals
        let z = Interval::point(0.0) * Interval::ENTIRE;
        assert!(z.is_bounded() && z.contains(0.0) && z.magnitude() < 1e-300);
    }
}
