//! The 3-D types of the core crate ([`uwdepth_core::geometry`]) and the renderer's helpers.

pub use uwdepth_core::geometry::{Mat3, Ray, Vec3};

/// Hermite smoothstep of `x` between `edge0` and `edge1`.
pub fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}
