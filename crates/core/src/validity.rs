//! Which depth pixels are valid, and the reference's `ReplaceInvalid("max")` (spec §2.3).

use crate::error::{CoreError, Result};
use crate::image::{DepthMap, Mask};

/// A depth value is valid when it is finite and strictly positive (0 marks "no ground truth" in FLSea;
/// NaN, infinities and negatives are treated the same way).
pub fn is_valid_depth(depth_m: f32) -> bool {
    depth_m.is_finite() && depth_m > 0.0
}

/// How many of `values` are NaN or infinite (a prediction or weights that must not be written or used as if valid).
pub fn count_non_finite(values: &[f32]) -> usize {
    values.iter().filter(|v| !v.is_finite()).count()
}

/// The validity mask of a depth map.
pub fn valid_mask(depth: &DepthMap) -> Mask {
    depth.map(is_valid_depth)
}

/// A training/evaluation target: depth with invalid pixels filled, and the mask of the originally valid ones.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// Depth in metres; invalid pixels hold `max_valid_m`.
    pub depth_m: DepthMap,
    /// `true` where the input depth was valid.
    pub mask: Mask,
    /// The largest valid depth, in metres.
    pub max_valid_m: f32,
}

impl Target {
    /// The depth with NaN where the input was invalid (for display: the filled-in maximum is not a measurement).
    pub fn masked_depth_m(&self) -> DepthMap {
        let mut depth = self.depth_m.clone();
        for (d, &valid) in depth.as_mut_slice().iter_mut().zip(self.mask.as_slice()) {
            if !valid {
                *d = f32::NAN;
            }
        }
        depth
    }
}

/// `ReplaceInvalid(value="max")`: the mask is `depth > 0` (and finite), and every invalid pixel is set to the
/// maximum over the valid pixels. A map without any valid pixel is an error ([`CoreError::NoValidDepth`])
/// naming `origin`; the reference instead prints a message and its dataset picks another random sample.
pub fn replace_invalid_with_max(depth: &DepthMap, origin: &str) -> Result<Target> {
    let mask = valid_mask(depth);
    let max_valid_m = depth
        .as_slice()
        .iter()
        .zip(mask.as_slice())
        .filter(|&(_, &valid)| valid)
        .map(|(&d, _)| d)
        .fold(None, |acc: Option<f32>, d| Some(acc.map_or(d, |m| m.max(d))))
        .ok_or_else(|| CoreError::NoValidDepth { what: origin.to_string() })?;
    let mut filled = depth.clone();
    for (d, &valid) in filled.as_mut_slice().iter_mut().zip(mask.as_slice()) {
        if !valid {
            *d = max_valid_m;
        }
    }
    Ok(Target { depth_m: filled, mask, max_valid_m })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_values_are_replaced_by_the_valid_max() {
        let depth = DepthMap::new(3, 2, vec![0.0, 2.0, f32::NAN, -1.0, 5.0, f32::INFINITY]).unwrap();
        let t = replace_invalid_with_max(&depth, "test").unwrap();
        assert_eq!(t.max_valid_m, 5.0);
        assert_eq!(t.depth_m.as_slice(), &[5.0, 2.0, 5.0, 5.0, 5.0, 5.0]);
        assert_eq!(t.mask.as_slice(), &[false, true, false, false, true, false]);
        let masked = t.masked_depth_m();
        let shown: Vec<Option<f32>> = masked.as_slice().iter().map(|v| (!v.is_nan()).then_some(*v)).collect();
        assert_eq!(shown, [None, Some(2.0), None, None, Some(5.0), None]);
    }

    #[test]
    fn all_invalid_is_an_error_naming_the_origin() {
        let depth = DepthMap::new(2, 1, vec![0.0, f32::NAN]).unwrap();
        let err = replace_invalid_with_max(&depth, "frame.tif").unwrap_err();
        assert!(err.to_string().contains("frame.tif"), "{err}");
    }
}
