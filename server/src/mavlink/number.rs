//! The checked conversions between the floats and integers MAVLink carries and the numbers of
//! the sim: a parameter that must be a whole number, NaN as "not given", and values clamped to the
//! wire's integer types (never garbage: a value that is not finite goes out as 0).

/// `v` as a whole number of type `T`, if it is one (a command parameter that names a message id
/// or a mode; 3.5, NaN and 1e30 are not).
pub fn whole<T: TryFrom<i64>>(v: f64) -> Option<T> {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 { T::try_from(v as i64).ok() } else { None }
}

/// `v`, unless it is NaN (MAVLink's "unchanged" or "not given").
pub fn given(v: f64) -> Option<f64> {
    (!v.is_nan()).then_some(v)
}

/// `v` as an i32, clamped (0 if not finite).
pub fn clamp_i32(v: f64) -> i32 {
    if v.is_finite() { v.clamp(i32::MIN as f64, i32::MAX as f64) as i32 } else { 0 }
}

/// `v` as an i16, clamped (0 if not finite).
pub fn clamp_i16(v: f64) -> i16 {
    if v.is_finite() { v.clamp(i16::MIN as f64, i16::MAX as f64) as i16 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_whole_finite_numbers_in_range_convert_and_the_rest_clamp() {
        assert_eq!(whole::<u8>(3.0), Some(3));
        assert_eq!(whole::<u8>(3.5), None);
        assert_eq!(whole::<u8>(300.0), None, "out of u8's range");
        assert_eq!(whole::<u32>(f64::NAN), None);
        assert_eq!(whole::<i64>(1e30), None);
        assert_eq!((given(f64::NAN), given(-1.0)), (None, Some(-1.0)));
        assert_eq!((clamp_i16(1e9), clamp_i16(-1e9), clamp_i16(f64::INFINITY)), (i16::MAX, i16::MIN, 0));
        assert_eq!((clamp_i32(2.9), clamp_i32(f64::NAN)), (2, 0));
    }
}
