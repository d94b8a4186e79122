//! Analytic shapes with exact ray intersections: spheres, capped cylinders (pillars, pipes), convex polyhedra
//! given by half-spaces (cubes, slabs, pyramids) and planes.

use serde::{Deserialize, Serialize};

use crate::math::{Ray, Vec3};

/// A half-space `normal · p ≤ offset` (normal points out of the solid).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HalfSpace {
    /// Outward unit normal.
    pub normal: Vec3,
    /// Offset along the normal.
    pub offset: f64,
}

/// A solid shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A sphere.
    Sphere {
        /// Centre (metres).
        center: Vec3,
        /// Radius (metres).
        radius: f64,
    },
    /// A capped cylinder from `base` along the unit `axis` for `length`.
    Cylinder {
        /// Centre of the first cap.
        base: Vec3,
        /// Unit axis.
        axis: Vec3,
        /// Length along the axis.
        length: f64,
        /// Radius.
        radius: f64,
    },
    /// The intersection of half-spaces (a convex polyhedron).
    Convex {
        /// The faces.
        faces: Vec<HalfSpace>,
    },
    /// An infinite plane through `point`; the side `normal` points to is outside.
    Plane {
        /// A point on the plane.
        point: Vec3,
        /// Unit normal.
        normal: Vec3,
    },
}

/// Where a ray meets a shape.
#[derive(Clone, Copy, Debug)]
pub struct ShapeHit {
    /// Ray parameter.
    pub t: f64,
    /// Unit outward normal.
    pub normal: Vec3,
}

impl Shape {
    /// An axis-aligned box rotated by `yaw_rad` about the vertical through `center`.
    pub fn yawed_box(center: Vec3, half_size: Vec3, yaw_rad: f64) -> Self {
        let (c, s) = (yaw_rad.cos(), yaw_rad.sin());
        let ex = Vec3::new(c, s, 0.0);
        let ey = Vec3::new(-s, c, 0.0);
        let mut faces = Vec::with_capacity(6);
        for (axis, half) in [(ex, half_size.x), (ey, half_size.y), (Vec3::UP, half_size.z)] {
            faces.push(HalfSpace { normal: axis, offset: axis.dot(center) + half });
            faces.push(HalfSpace { normal: -axis, offset: -axis.dot(center) + half });
        }
        Self::Convex { faces }
    }

    /// A square pyramid standing on `base_center`, rotated by `yaw_rad`.
    pub fn pyramid(base_center: Vec3, half_base: f64, height: f64, yaw_rad: f64) -> Self {
        let apex = base_center + Vec3::UP * height;
        let mut faces = vec![HalfSpace { normal: -Vec3::UP, offset: -base_center.z }];
        for k in 0..4 {
            let a = yaw_rad + k as f64 * std::f64::consts::FRAC_PI_2;
            let out = Vec3::new(a.cos(), a.sin(), 0.0);
            // The face through the apex and the base edge at distance half_base along `out`.
            let normal = Vec3::new(out.x * height, out.y * height, half_base).normalized();
            faces.push(HalfSpace { normal, offset: normal.dot(apex) });
        }
        Self::Convex { faces }
    }

    /// A sphere bounding the shape (`None` for a plane, which is unbounded).
    pub fn bounding_sphere(&self) -> Option<(Vec3, f64)> {
        match self {
            Self::Sphere { center, radius } => Some((*center, *radius)),
            Self::Cylinder { base, axis, length, radius } => {
                Some((*base + *axis * (length / 2.0), (length * length / 4.0 + radius * radius).sqrt()))
            }
            Self::Convex { faces } => convex_bounds(faces),
            Self::Plane { .. } => None,
        }
    }

    /// The first hit with ray parameter in `(t_min, t_max)`, from outside the solid.
    pub fn intersect(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<ShapeHit> {
        let hit = match self {
            Self::Sphere { center, radius } => sphere_hit(ray, *center, *radius, t_min),
            Self::Cylinder { base, axis, length, radius } => cylinder_hit(ray, *base, *axis, *length, *radius, t_min),
            Self::Convex { faces } => convex_hit(ray, faces, t_min),
            Self::Plane { point, normal } => {
                let denom = normal.dot(ray.dir);
                let t = normal.dot(*point - ray.origin) / denom;
                (denom < 0.0 && t > t_min).then_some(ShapeHit { t, normal: *normal })
            }
        }?;
        (hit.t < t_max).then_some(hit)
    }
}

fn sphere_hit(ray: &Ray, center: Vec3, radius: f64, t_min: f64) -> Option<ShapeHit> {
    let oc = ray.origin - center;
    let a = ray.dir.dot(ray.dir);
    let half_b = oc.dot(ray.dir);
    let c = oc.dot(oc) - radius * radius;
    let disc = half_b * half_b - a * c;
    if disc < 0.0 || c < 0.0 {
        return None;
    }
    // The numerically stable near root.
    let q = -(half_b + half_b.signum() * disc.sqrt());
    let (r1, r2) = (q / a, c / q);
    let t = r1.min(r2);
    (t > t_min).then(|| ShapeHit { t, normal: (ray.at(t) - center) * (1.0 / radius) })
}

fn cylinder_hit(ray: &Ray, base: Vec3, axis: Vec3, length: f64, radius: f64, t_min: f64) -> Option<ShapeHit> {
    let w = ray.origin - base;
    let (wd, dd) = (w.dot(axis), ray.dir.dot(axis));
    let w_perp = w - axis * wd;
    let d_perp = ray.dir - axis * dd;
    let mut best: Option<ShapeHit> = None;
    let mut consider = |t: f64, normal: Vec3| {
        if t > t_min && best.is_none_or(|b| t < b.t) {
            best = Some(ShapeHit { t, normal });
        }
    };
    let a = d_perp.dot(d_perp);
    if a > 0.0 {
        let half_b = w_perp.dot(d_perp);
        let c = w_perp.dot(w_perp) - radius * radius;
        let disc = half_b * half_b - a * c;
        if disc >= 0.0 {
            let t = (-half_b - disc.sqrt()) / a;
            let along = wd + dd * t;
            if (0.0..=length).contains(&along) {
                consider(t, (w_perp + d_perp * t) * (1.0 / radius));
            }
        }
    }
    if dd != 0.0 {
        for (cap, normal) in [(0.0, -axis), (length, axis)] {
            let t = (cap - wd) / dd;
            let radial = w_perp + d_perp * t;
            if normal.dot(ray.dir) < 0.0 && radial.dot(radial) <= radius * radius {
                consider(t, normal);
            }
        }
    }
    best
}

fn convex_hit(ray: &Ray, faces: &[HalfSpace], t_min: f64) -> Option<ShapeHit> {
    let (mut t_enter, mut t_exit) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut normal = Vec3::ZERO;
    for face in faces {
        let denom = face.normal.dot(ray.dir);
        let dist = face.offset - face.normal.dot(ray.origin);
        if denom == 0.0 {
            if dist < 0.0 {
                return None;
            }
            continue;
        }
        let t = dist / denom;
        if denom < 0.0 {
            if t > t_enter {
                t_enter = t;
                normal = face.normal;
            }
        } else {
            t_exit = t_exit.min(t);
        }
        if t_enter > t_exit {
            return None;
        }
    }
    (t_enter > t_min && t_enter.is_finite()).then_some(ShapeHit { t: t_enter, normal })
}

/// A bounding sphere of a convex polyhedron from its vertices (every triple of faces that meets inside).
fn convex_bounds(faces: &[HalfSpace]) -> Option<(Vec3, f64)> {
    let mut vertices = Vec::new();
    for i in 0..faces.len() {
        for j in i + 1..faces.len() {
            for k in j + 1..faces.len() {
                let (a, b, c) = (faces[i], faces[j], faces[k]);
                let det = a.normal.dot(b.normal.cross(c.normal));
                if det.abs() < 1e-12 {
                    continue;
                }
                let p = (b.normal.cross(c.normal) * a.offset
                    + c.normal.cross(a.normal) * b.offset
                    + a.normal.cross(b.normal) * c.offset)
                    * (1.0 / det);
                if faces.iter().all(|f| f.normal.dot(p) <= f.offset + 1e-9) {
                    vertices.push(p);
                }
            }
        }
    }
    let first = *vertices.first()?;
    let (lo, hi) = vertices.iter().fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let center = (lo + hi) * 0.5;
    let radius = vertices.iter().map(|&v| (v - center).length()).fold(0.0, f64::max);
    Some((center, radius))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_pyramid_and_cylinder_hits_lie_on_their_surfaces() {
        let cube = Shape::yawed_box(Vec3::new(0.0, 5.0, 0.0), Vec3::new(0.5, 0.5, 0.5), 0.3);
        let ray = Ray { origin: Vec3::ZERO, dir: Vec3::new(0.0, 1.0, 0.0) };
        let hit = cube.intersect(&ray, 0.0, 100.0).unwrap();
        assert!(hit.t > 4.3 && hit.t < 4.5, "{}", hit.t);
        let (c, r) = cube.bounding_sphere().unwrap();
        assert!((c - Vec3::new(0.0, 5.0, 0.0)).length() < 1e-9 && (r - 0.75f64.sqrt()).abs() < 1e-9);

        let pyramid = Shape::pyramid(Vec3::new(0.0, 0.0, -2.0), 1.0, 1.0, 0.0);
        let down = Ray { origin: Vec3::new(0.5, 0.0, 0.0), dir: Vec3::new(0.0, 0.0, -1.0) };
        let hit = pyramid.intersect(&down, 0.0, 100.0).unwrap();
        assert!((down.at(hit.t).z - -1.5).abs() < 1e-12, "slope 1: half way up at x = 0.5");

        let pipe = Shape::Cylinder {
            base: Vec3::new(-1.0, 3.0, 0.0),
            axis: Vec3::new(1.0, 0.0, 0.0),
            length: 2.0,
            radius: 0.2,
        };
        let hit = pipe.intersect(&ray, 0.0, 100.0).unwrap();
        assert!((hit.t - 2.8).abs() < 1e-12 && (hit.normal - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-12);
        let end_on = Ray { origin: Vec3::new(-5.0, 3.0, 0.0), dir: Vec3::new(1.0, 0.0, 0.0) };
        assert!((pipe.intersect(&end_on, 0.0, 100.0).unwrap().t - 4.0).abs() < 1e-12);
    }
}
