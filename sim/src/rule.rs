//! The rule a number must keep, checked and said one way everywhere: an interval with its unit.
//! A value outside (NaN and the infinities are always outside) is refused with
//! "must be in [lo, hi] unit (got v)", the interval written with its brackets.

use core::fmt;

/// A closed `[lo, hi]` or half-open `(lo, hi]` interval and its unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    lo: f64,
    hi: f64,
    /// `(lo, hi]` rather than `[lo, hi]`.
    open_low: bool,
    unit: &'static str,
}

impl Range {
    /// `[lo, hi]` in `unit` (`""`: none).
    pub const fn closed(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self { lo, hi, open_low: false, unit }
    }

    /// `(lo, hi]` in `unit`.
    pub const fn above(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self { lo, hi, open_low: true, unit }
    }

    /// Whether `v` is inside.
    pub fn contains(&self, v: f64) -> bool {
        v <= self.hi && if self.open_low { v > self.lo } else { v >= self.lo }
    }

    /// `v`, or the rule it broke ("must be in … (got v)").
    pub fn check(&self, v: f64) -> Result<f64, String> {
        if self.contains(v) { Ok(v) } else { Err(format!("must be in {self} (got {v})")) }
    }

    /// The same for a count (checked as a number: every count here is far below 2^53).
    pub fn check_count(&self, n: u64) -> Result<u64, String> {
        self.check(n as f64).map(|_| n)
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.open_low { '(' } else { '[' };
        write!(f, "{open}{}, {}]", self.lo, self.hi)?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_says_its_brackets_unit_and_the_value_it_refused() {
        let r = Range::above(0.0, 1000.0, "Hz");
        assert_eq!(r.check(100.0), Ok(100.0));
        assert_eq!(r.check(0.0).unwrap_err(), "must be in (0, 1000] Hz (got 0)");
        assert!(r.check(f64::NAN).is_err() && r.check(f64::INFINITY).is_err());
        let c = Range::closed(1.0, 4096.0, "");
        assert_eq!(c.check_count(1), Ok(1));
        assert_eq!(c.check_count(5000).unwrap_err(), "must be in [1, 4096] (got 5000)");
    }
}
