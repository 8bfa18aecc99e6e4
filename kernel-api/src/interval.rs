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
        // one comparison: it fails for a NaN end as for lo > hi
        if lo <= hi {
            Interval { lo, hi }
        } else {
            Interval::ENTIRE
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
        Interval::new(next_down(lo), next_up(hi))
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
    #[inline]
    fn add(self, b: Interval) -> Interval {
        Interval::outward(self.lo + b.lo, self.hi + b.hi)
    }
}

impl Sub for Interval {
    type Output = Interval;
    #[inline]
    fn sub(self, b: Interval) -> Interval {
        Interval::outward(self.lo - b.hi, self.hi - b.lo)
    }
}

/// `f64::next_up` without its branches (the same value for every input but a NaN's
/// payload): `x + 0.0` turns −0 into +0, whose successor is the smallest subnormal, like
/// every other non-negative number's is its bits plus one; a negative number's is its bits
/// minus one; +∞ and NaN stay. The interval operations' hot path (issue 26's timings).
#[inline(always)]
fn next_up(x: f64) -> f64 {
    let y = x + 0.0;
    let bits = y.to_bits() as i64;
    let next = f64::from_bits(bits.wrapping_add((bits >> 63) | 1) as u64);
    // NaN and +∞ stay (one comparison: both fail `y < ∞`)
    if y < f64::INFINITY { next } else { y }
}

/// `f64::next_down`, as [`next_up`] of `−x`, negated.
#[inline(always)]
fn next_down(x: f64) -> f64 {
    -next_up(-x)
}

/// `a·b` where an exact zero times an infinite end is 0 (the operands are finite reals).
fn end_product(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 { 0.0 } else { a * b }
}

/// The ends of `a·b` by the signs of the operands (two products where neither straddles
/// 0); NaN where an exact zero meets an infinite end or an end is NaN, which the caller
/// then computes from all four end products.
#[inline(always)]
fn product_ends(a: Interval, b: Interval) -> (f64, f64) {
    let (a0, a1, b0, b1) = (a.lo, a.hi, b.lo, b.hi);
    if a0 >= 0.0 {
        if b0 >= 0.0 {
            (a0 * b0, a1 * b1)
        } else if b1 <= 0.0 {
            (a1 * b0, a0 * b1)
        } else {
            (a1 * b0, a1 * b1)
        }
    } else if a1 <= 0.0 {
        if b0 >= 0.0 {
            (a0 * b1, a1 * b0)
        } else if b1 <= 0.0 {
            (a1 * b1, a0 * b0)
        } else {
            (a0 * b1, a0 * b0)
        }
    } else if b0 >= 0.0 {
        (a0 * b1, a1 * b1)
    } else if b1 <= 0.0 {
        (a1 * b0, a0 * b0)
    } else {
        let (l0, l1, h0, h1) = (a0 * b1, a1 * b0, a0 * b0, a1 * b1);
        (if l0 < l1 { l0 } else { l1 }, if h0 > h1 { h0 } else { h1 })
    }
}

impl Mul for Interval {
    type Output = Interval;
    fn mul(self, b: Interval) -> Interval {
        let (lo, hi) = product_ends(self, b);
        if !lo.is_nan() && !hi.is_nan() {
            return Interval::outward(lo, hi);
        }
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
    fn the_branch_free_successors_are_the_standard_librarys() {
        let mut specials = vec![
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            f64::from_bits(1),
            -f64::from_bits(1),
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1.0,
            -1.0,
        ];
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..100_000 {
            // xorshift: random bit patterns, subnormals and NaNs among them
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            specials.push(f64::from_bits(state));
        }
        for x in specials {
            for (mine, std) in [(next_up(x), x.next_up()), (next_down(x), x.next_down())] {
                if x.is_nan() {
                    assert!(mine.is_nan() && std.is_nan(), "{x:e}");
                } else {
                    assert_eq!(mine.to_bits(), std.to_bits(), "{x:e}: {mine:e} vs {std:e}");
                }
            }
        }
        let nan = f64::from_bits(0x7FFF_FFFF_FFFF_FFFF);
        assert!(next_up(nan).is_nan() && next_down(nan).is_nan());
    }

    proptest! {
        #[test]
        fn the_product_by_signs_is_the_four_end_products(
            a0 in -3.0f64..3.0, wa in 0.0f64..3.0, b0 in -3.0f64..3.0, wb in 0.0f64..3.0,
            zero in 0usize..6, infinite in 0usize..6
        ) {
            let mut ends = [a0, a0 + wa, b0, b0 + wb];
            // some ends exactly 0 or infinite, to reach the cases and the fallback
            if zero < 4 {
                ends[zero] = 0.0;
            }
            if infinite < 4 {
                ends[infinite] = if infinite % 2 == 0 { f64::NEG_INFINITY } else { f64::INFINITY };
            }
            let (a, b) = (Interval::new(ends[0], ends[1]), Interval::new(ends[2], ends[3]));
            let p = [
                end_product(a.lo, b.lo),
                end_product(a.lo, b.hi),
                end_product(a.hi, b.lo),
                end_product(a.hi, b.hi),
            ];
            let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let four = Interval::new(lo.next_down(), hi.next_up());
            prop_assert_eq!(a * b, four, "{:?} × {:?}", a, b);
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
