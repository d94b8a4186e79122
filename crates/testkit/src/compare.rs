//! Comparisons for tests that fail on NaN: `fold(0.0, f32::max)` skips a NaN (`max(0, NaN) = 0`), so an all-NaN
//! prediction would pass a tolerance check built on it.

/// The largest `|a_i - b_i|`; NaN if the lengths differ or any value is NaN (so `d <= tol` fails).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::NAN;
    }
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| {
        let d = (x - y).abs();
        if d.is_nan() || m.is_nan() { f32::NAN } else { m.max(d) }
    })
}

/// The largest of `values` (0 for none); NaN if any is NaN (so `d <= tol` fails), where `fold(0.0, f64::max)`
/// would drop it.
pub fn max_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m, d| if m.is_nan() || d.is_nan() { f64::NAN } else { m.max(d) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_length_mismatches_fail_every_tolerance() {
        assert_eq!(max_abs_diff(&[1.0, 2.0], &[1.5, 2.0]), 0.5);
        assert_eq!(max_abs_diff(&[], &[]), 0.0);
        for (a, b) in [(vec![f32::NAN], vec![0.0]), (vec![0.0, 1.0], vec![0.0, f32::NAN]), (vec![1.0], vec![1.0, 2.0])]
        {
            let d = max_abs_diff(&a, &b);
            assert!(d.partial_cmp(&1e30).is_none(), "{a:?} vs {b:?} gave {d}: every tolerance check must fail");
        }
        let inf = max_abs_diff(&[f32::INFINITY], &[f32::INFINITY]);
        assert!(inf.is_nan(), "inf - inf is NaN: {inf}");
        assert_eq!(max_or_nan([0.5, 2.0, 1.0]), 2.0);
        assert_eq!(max_or_nan([]), 0.0);
        assert!(max_or_nan([1.0, f64::NAN, 3.0]).is_nan() && max_or_nan([f64::NAN, 1.0]).is_nan());
    }
}
