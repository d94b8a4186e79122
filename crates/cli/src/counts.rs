//! Argument parsers for whole numbers in a range: counts that must be at least 1 (`--batch-size`, `--max-priors`,
//! `--gap`, `--iters`), grid sides and thread counts. 0, negative and out-of-range numbers are refused with a
//! message instead of being replaced by 1.

use std::ops::RangeInclusive;

/// `value` as a whole number within `range`, or `None`.
pub fn whole_number_in(value: &str, range: RangeInclusive<usize>) -> Option<usize> {
    value.trim().parse::<usize>().ok().filter(|n| range.contains(n))
}

/// Parses a whole number of at least 1.
pub fn parse_count(value: &str) -> Result<usize, String> {
    whole_number_in(value, 1..=usize::MAX).ok_or_else(|| "expected a whole number of at least 1".into())
}

/// The largest `prior-maps --height`/`--width`: 8192 x 8192 grids are 67 megapixels, under the image readers'
/// [`uwdepth_core::io::MAX_IMAGE_PIXELS`].
pub const MAX_GRID_SIDE: usize = 8192;
const _: () = assert!((MAX_GRID_SIDE * MAX_GRID_SIDE) as u64 <= uwdepth_core::io::MAX_IMAGE_PIXELS);

/// Parses a grid side of 1 to [`MAX_GRID_SIDE`] pixels.
pub fn parse_grid_side(value: &str) -> Result<usize, String> {
    whole_number_in(value, 1..=MAX_GRID_SIDE)
        .ok_or_else(|| format!("expected a whole number of pixels from 1 to {MAX_GRID_SIDE}"))
}

/// Parses a positive, finite distance in metres (`--max-depth`, `--max-sigma`).
pub fn parse_positive_m(value: &str) -> Result<f32, String> {
    match value.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err("expected a distance in metres, > 0".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_start_at_one() {
        assert_eq!(parse_count("1"), Ok(1));
        assert_eq!(parse_count(" 12 "), Ok(12));
        for bad in ["0", "-1", "1.5", "", "many", "99999999999999999999999"] {
            assert!(parse_count(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn grid_sides_are_bounded() {
        assert_eq!(parse_grid_side("240"), Ok(240));
        assert_eq!(parse_grid_side("8192"), Ok(MAX_GRID_SIDE));
        for bad in ["0", "8193", "100000", "-5"] {
            assert!(parse_grid_side(bad).is_err(), "{bad:?}");
        }
    }
}
