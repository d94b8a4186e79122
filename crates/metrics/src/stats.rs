//! NaN-aware reductions as numpy's `nanmean` / `nanmedian`.

/// Mean of the non-NaN values; NaN when there are none (numpy returns NaN with a warning).
pub fn nan_mean(values: &[f64]) -> f64 {
    let finite: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    if finite.is_empty() {
        return f64::NAN;
    }
    finite.iter().sum::<f64>() / finite.len() as f64
}

/// Median of the non-NaN values (mean of the two middle values for an even count); NaN when there are none.
pub fn nan_median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    if v.len() % 2 == 1 { v[mid] } else { 0.5 * (v[mid - 1] + v[mid]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_values_are_ignored() {
        assert_eq!(nan_mean(&[1.0, f64::NAN, 3.0]), 2.0);
        assert_eq!(nan_median(&[5.0, f64::NAN, 1.0, 3.0]), 3.0);
        assert_eq!(nan_median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(nan_mean(&[f64::NAN]).is_nan());
        assert!(nan_median(&[]).is_nan());
    }
}
