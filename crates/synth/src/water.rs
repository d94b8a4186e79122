//! Water types for the revised underwater image formation model (Akkaynak & Treibitz, "A Revised Underwater
//! Image Formation Model", CVPR 2018):
//!
//! `I_c = J_c · exp(−β^D_c · z) + B∞_c · (1 − exp(−β^B_c · z))`, with `z` the range along the line of sight.
//!
//! The veiling light `B∞` is stored for just below the surface and dimmed like the downwelling light to the
//! camera's water depth `d`: `B∞_c(d) = B∞_c(0) · exp(−K_d,c · d)`, so deeper water looks darker and bluer.
//!
//! Channels are R, G, B, taken at about 600, 525 and 475 nm. The downwelling coefficients `K_d` are rounded
//! readings of the Jerlov water-type curves (N. G. Jerlov, *Marine Optics*, 1976; tabulated for all types by
//! Solonenko & Mobley, "Inherent optical properties of Jerlov water types", Applied Optics 54(17), 2015). They
//! are approximations for rendering, not a reproduction of those tables. The range coefficients `β^D` are set
//! somewhat above `K_d` (beam attenuation exceeds diffuse attenuation), and `β^B` at about 0.6–0.8 of `β^D`, as
//! Akkaynak & Treibitz measured them to differ; the veiling light `B∞` is chosen for each type's colour. Both are choices for
//! plausible images, not measurements.

use serde::{Deserialize, Serialize};

use crate::error::SynthError;

/// Optical properties of one water body, per channel `[R, G, B]`, coefficients in 1/m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Water {
    /// Attenuation of the direct signal with range, `β^D`.
    pub direct_attenuation_per_m: [f64; 3],
    /// Backscatter coefficient with range, `β^B`.
    pub backscatter_per_m: [f64; 3],
    /// Veiling light (backscatter at infinite range) just below the surface, `B∞(0)`, in the units of the
    /// surface irradiance.
    pub veiling_light: [f64; 3],
    /// Diffuse attenuation of downwelling light with water depth, `K_d`.
    pub downwelling_per_m: [f64; 3],
}

/// The named water types.
pub const WATER_TYPES: [(&str, &str); 5] = [
    ("jerlov-i", "clearest open ocean (Jerlov I)"),
    ("jerlov-iii", "open ocean, e.g. the Red Sea reefs (Jerlov III)"),
    ("coastal-1c", "clear coastal water (Jerlov 1C)"),
    ("coastal-5c", "coastal water (Jerlov 5C)"),
    ("coastal-9c", "turbid coastal water (Jerlov 9C)"),
];

impl Water {
    /// A named water type (see [`WATER_TYPES`]).
    pub fn preset(name: &str) -> Result<Self, SynthError> {
        let (kd, beta_d, beta_b, veil) = match name {
            "jerlov-i" => ([0.24, 0.05, 0.02], [0.28, 0.07, 0.04], [0.17, 0.04, 0.025], [0.012, 0.04, 0.07]),
            "jerlov-iii" => ([0.30, 0.10, 0.11], [0.36, 0.15, 0.16], [0.22, 0.09, 0.10], [0.016, 0.05, 0.065]),
            "coastal-1c" => ([0.36, 0.16, 0.20], [0.45, 0.28, 0.34], [0.27, 0.17, 0.20], [0.02, 0.06, 0.05]),
            "coastal-5c" => ([0.50, 0.36, 0.55], [0.75, 0.60, 0.85], [0.45, 0.36, 0.51], [0.02, 0.05, 0.03]),
            "coastal-9c" => ([0.90, 0.75, 1.30], [1.40, 1.20, 1.90], [0.84, 0.72, 1.14], [0.025, 0.045, 0.02]),
            other => {
                let names: Vec<&str> = WATER_TYPES.iter().map(|(n, _)| *n).collect();
                return Err(SynthError::InvalidParameter {
                    name: "water type",
                    value: other.to_string(),
                    expected: format!("one of {}", names.join(", ")),
                });
            }
        };
        Ok(Self {
            direct_attenuation_per_m: beta_d,
            backscatter_per_m: beta_b,
            veiling_light: veil,
            downwelling_per_m: kd,
        })
    }

    /// The veiling light `B∞` for a camera at `camera_depth_m` below the surface.
    pub fn veiling_light_at(&self, camera_depth_m: f64) -> [f64; 3] {
        let dim = self.downwelling(camera_depth_m);
        std::array::from_fn(|c| self.veiling_light[c] * dim[c])
    }

    /// The signal reaching the camera from a surface of radiance `j` (per channel) at `range_m`, with the
    /// veiling light `veil` ([`Water::veiling_light_at`]).
    pub fn at_range(&self, j: [f64; 3], range_m: f64, veil: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|c| {
            j[c] * (-self.direct_attenuation_per_m[c] * range_m).exp()
                + veil[c] * (1.0 - (-self.backscatter_per_m[c] * range_m).exp())
        })
    }

    /// Downwelling irradiance at `water_depth_m` below the surface, for unit surface irradiance.
    pub fn downwelling(&self, water_depth_m: f64) -> [f64; 3] {
        std::array::from_fn(|c| (-self.downwelling_per_m[c] * water_depth_m.max(0.0)).exp())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_exist_and_signal_tends_to_the_veiling_light() {
        for (name, _) in WATER_TYPES {
            let w = Water::preset(name).unwrap();
            let veil = w.veiling_light_at(8.0);
            assert_eq!(w.at_range([0.3; 3], 0.0, veil), [0.3; 3]);
            let far = w.at_range([0.3; 3], 1e4, veil);
            for c in 0..3 {
                assert!((far[c] - veil[c]).abs() < 1e-9);
                assert!(veil[c] < w.veiling_light[c], "dimmer at depth");
            }
        }
        assert!(Water::preset("muddy").is_err());
    }
}
