//! Numeric ranges with rclcpp's rules: ends inclusive, `step` 0 = continuous, doubles compared with
//! a 100-ulp tolerance.

use super::ParamValue;

/// rcl_interfaces IntegerRange / FloatingPointRange (at most one, as in the .msg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NumericRange {
    None,
    Integer { from: i64, to: i64, step: u64 },
    Floating { from: f64, to: f64, step: f64 },
}

/// rclcpp's `__are_doubles_equal` (ulp = 100).
pub(crate) fn doubles_equal(x: f64, y: f64) -> bool {
    (x - y).abs() <= f64::EPSILON * (x + y).abs() * 100.0
}

pub(crate) fn range_text(r: &NumericRange) -> String {
    match r {
        NumericRange::None => String::new(),
        NumericRange::Integer { from, to, step } if *step > 1 => format!("[{from}, {to}] step {step}"),
        NumericRange::Integer { from, to, .. } => format!("[{from}, {to}]"),
        NumericRange::Floating { from, to, step } if *step > 0.0 => format!("[{from:?}, {to:?}] step {step:?}"),
        NumericRange::Floating { from, to, .. } => format!("[{from:?}, {to:?}]"),
    }
}

pub(crate) fn in_range(range: &NumericRange, value: &ParamValue) -> bool {
    match (range, value) {
        (NumericRange::Integer { from, to, step }, ParamValue::Integer(v)) => {
            if v == from || v == to {
                return true;
            }
            if v < from || v > to {
                return false;
            }
            *step == 0 || (v - from).unsigned_abs() % step == 0
        }
        (NumericRange::Floating { from, to, step }, ParamValue::Double(v)) => {
            // Before the tolerance test: |inf - to| <= eps * inf holds for every finite `to`.
            if !v.is_finite() {
                return false;
            }
            if doubles_equal(*v, *from) || doubles_equal(*v, *to) {
                return true;
            }
            if v.is_nan() || v < from || v > to {
                return false;
            }
            if *step == 0.0 {
                return true;
            }
            let k = ((v - from) / step).round();
            doubles_equal(*v, from + k * step)
        }
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stepped_ranges() {
        let r = NumericRange::Integer { from: 0, to: 64, step: 16 };
        assert!(in_range(&r, &ParamValue::Integer(32)));
        assert!(!in_range(&r, &ParamValue::Integer(33)));
        let f = NumericRange::Floating { from: 0.0, to: 1.0, step: 0.1 };
        assert!(in_range(&f, &ParamValue::Double(0.3)));
        assert!(!in_range(&f, &ParamValue::Double(0.35)));
    }

    #[test]
    fn non_finite_doubles_are_outside_every_range() {
        let r = NumericRange::Floating { from: 0.0, to: 1.0, step: 0.0 };
        for v in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            assert!(!in_range(&r, &ParamValue::Double(v)), "{v}");
        }
    }
}
