//! A height field `z = h(x, y)` on a regular grid, triangulated (two triangles per cell), with an exact ray
//! intersection accelerated by a two-level grid walk (blocks of cells with their height range, then cells).
//!
//! Heights are exact at the vertices and linear on each triangle: cell `(i, j)` spans vertices `i..=i+1` in x and
//! `j..=j+1` in y and is split along its `(i, j)`–`(i+1, j+1)` diagonal.

use rayon::prelude::*;

use crate::math::{Ray, Vec3};
use crate::noise::floor_i64;

/// Cells per block side of the coarse levels, coarsest first.
const LEVEL_CELLS: [usize; 2] = [64, 8];
/// Slack of the per-cell height pre-test (metres), so rounding at cell borders never skips a hit.
const CELL_SLACK_M: f64 = 1e-6;
/// Slack on the barycentric range so that rays through shared edges never fall between two triangles.
const EDGE_EPS: f64 = 1e-9;

/// A triangulated height field.
#[derive(Clone, Debug)]
pub struct Heightfield {
    origin_x: f64,
    origin_y: f64,
    spacing_m: f64,
    nx: usize,
    ny: usize,
    heights: Vec<f32>,
    /// Per-vertex material weight in [0, 1] (0 = sediment, 1 = rock), interpolated like the heights.
    rockiness: Vec<f32>,
    /// Per-vertex albedo, once baked.
    albedo: Option<Vec<[f32; 3]>>,
    levels: Vec<MaxLevel>,
    min_h: f64,
    max_h: f64,
}

/// A ray's hit on the height field.
#[derive(Clone, Copy, Debug)]
pub struct FieldHit {
    /// Ray parameter.
    pub t: f64,
    /// Unit normal of the triangle hit (pointing up).
    pub normal: Vec3,
    /// Interpolated rock weight in [0, 1].
    pub rockiness: f64,
    /// Interpolated baked albedo, if baked.
    pub albedo: Option<[f64; 3]>,
}

impl Heightfield {
    /// Samples `sample(x, y) -> (height_m, rockiness)` on an `nx` x `ny` vertex grid starting at
    /// `(origin_x, origin_y)` with `spacing_m` between vertices, on all cores.
    pub fn sample(
        origin_x: f64,
        origin_y: f64,
        spacing_m: f64,
        nx: usize,
        ny: usize,
        sample: impl Fn(f64, f64) -> (f64, f64) + Sync,
    ) -> Self {
        let nx = nx.max(2);
        let ny = ny.max(2);
        let rows: Vec<(Vec<f32>, Vec<f32>)> = (0..ny)
            .into_par_iter()
            .map(|j| {
                let y = origin_y + j as f64 * spacing_m;
                (0..nx)
                    .map(|i| {
                        let (h, r) = sample(origin_x + i as f64 * spacing_m, y);
                        (h as f32, r.clamp(0.0, 1.0) as f32)
                    })
                    .unzip()
            })
            .collect();
        let mut heights = Vec::with_capacity(nx * ny);
        let mut rockiness = Vec::with_capacity(nx * ny);
        for (h, r) in rows {
            heights.extend(h);
            rockiness.extend(r);
        }
        let levels = LEVEL_CELLS.iter().map(|&cells| MaxLevel::new(&heights, nx, ny, cells)).collect();
        let min_h = heights.iter().fold(f64::INFINITY, |m, &h| m.min(f64::from(h)));
        let max_h = heights.iter().fold(f64::NEG_INFINITY, |m, &h| m.max(f64::from(h)));
        Self { origin_x, origin_y, spacing_m, nx, ny, heights, rockiness, albedo: None, levels, min_h, max_h }
    }

    /// Stores `albedo(vertex_position, rockiness)` at every vertex (on all cores); hits then carry the albedo
    /// interpolated like the heights.
    pub fn bake_albedo(&mut self, albedo: impl Fn(Vec3, f64) -> [f64; 3] + Sync) {
        let (nx, x0, y0, s) = (self.nx, self.origin_x, self.origin_y, self.spacing_m);
        let heights = &self.heights;
        let rockiness = &self.rockiness;
        let baked: Vec<[f32; 3]> = (0..self.nx * self.ny)
            .into_par_iter()
            .map(|k| {
                let p = Vec3::new(x0 + (k % nx) as f64 * s, y0 + (k / nx) as f64 * s, f64::from(heights[k]));
                albedo(p, f64::from(rockiness[k])).map(|v| v as f32)
            })
            .collect();
        self.albedo = Some(baked);
    }

    /// Grid spacing in metres.
    pub fn spacing_m(&self) -> f64 {
        self.spacing_m
    }

    /// The lowest and highest vertex.
    pub fn height_range(&self) -> (f64, f64) {
        (self.min_h, self.max_h)
    }

    fn h(&self, i: usize, j: usize) -> f64 {
        f64::from(self.heights[j * self.nx + i])
    }

    fn rock(&self, i: usize, j: usize) -> f64 {
        f64::from(self.rockiness[j * self.nx + i])
    }

    /// The surface height at `(x, y)` (on the triangles), or `None` outside the grid.
    pub fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        let gx = (x - self.origin_x) / self.spacing_m;
        let gy = (y - self.origin_y) / self.spacing_m;
        if !(0.0..=(self.nx - 1) as f64).contains(&gx) || !(0.0..=(self.ny - 1) as f64).contains(&gy) {
            return None;
        }
        let i = (gx.floor() as usize).min(self.nx - 2);
        let j = (gy.floor() as usize).min(self.ny - 2);
        let (a, b) = (gx - i as f64, gy - j as f64);
        let (h00, h10, h01, h11) = (self.h(i, j), self.h(i + 1, j), self.h(i, j + 1), self.h(i + 1, j + 1));
        Some(if a >= b { h00 + (h10 - h00) * a + (h11 - h10) * b } else { h00 + (h11 - h01) * a + (h01 - h00) * b })
    }

    /// The first hit of `ray` with parameter in `(t_min, t_max)`.
    pub fn intersect(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<FieldHit> {
        let s = self.spacing_m;
        // Grid coordinates: vertex (i, j) at (i, j).
        let (gx0, gy0) = ((ray.origin.x - self.origin_x) / s, (ray.origin.y - self.origin_y) / s);
        let (dgx, dgy) = (ray.dir.x / s, ray.dir.y / s);
        let (mut t0, mut t1) = (t_min, t_max);
        clip_slab(gx0, dgx, 0.0, (self.nx - 1) as f64, &mut t0, &mut t1);
        clip_slab(gy0, dgy, 0.0, (self.ny - 1) as f64, &mut t0, &mut t1);
        clip_slab(ray.origin.z, ray.dir.z, self.min_h, self.max_h, &mut t0, &mut t1);
        if t0 > t1 {
            return None;
        }
        let walk = RayGrid { gx0, gy0, dgx, dgy, inv_dgx: 1.0 / dgx, inv_dgy: 1.0 / dgy, t_min, t_max };
        self.descend(ray, &walk, 0, t0, t1)
    }

    /// Walks level `level` between ray parameters `ta` and `tb`, descending into blocks the ray may touch.
    fn descend(&self, ray: &Ray, g: &RayGrid, level: usize, ta: f64, tb: f64) -> Option<FieldHit> {
        let Some(lv) = self.levels.get(level) else {
            let cells = GridWalk::new(g, ta, tb, 1.0, self.nx - 1, self.ny - 1);
            for (i, j, ca, cb) in cells {
                let cell_max = fmax(fmax(self.h(i, j), self.h(i + 1, j)), fmax(self.h(i, j + 1), self.h(i + 1, j + 1)));
                if fmin(ray.origin.z + ray.dir.z * ca, ray.origin.z + ray.dir.z * cb) > cell_max + CELL_SLACK_M {
                    continue;
                }
                if let Some(hit) = self.intersect_cell(ray, g, i, j) {
                    return Some(hit);
                }
            }
            return None;
        };
        let blocks = GridWalk::new(g, ta, tb, lv.cells as f64, lv.nx, lv.ny);
        for (bi, bj, ba, bb) in blocks {
            let z_low = fmin(ray.origin.z + ray.dir.z * ba, ray.origin.z + ray.dir.z * bb);
            if z_low > lv.max[bj * lv.nx + bi] + CELL_SLACK_M {
                continue;
            }
            if let Some(hit) = self.descend(ray, g, level + 1, ba, bb) {
                return Some(hit);
            }
        }
        None
    }

    fn intersect_cell(&self, ray: &Ray, g: &RayGrid, i: usize, j: usize) -> Option<FieldHit> {
        let RayGrid { gx0, gy0, dgx, dgy, t_min, t_max, .. } = *g;
        let (h00, h10, h01, h11) = (self.h(i, j), self.h(i + 1, j), self.h(i, j + 1), self.h(i + 1, j + 1));
        let (a0, b0) = (gx0 - i as f64, gy0 - j as f64);
        let mut best: Option<(f64, f64, f64, bool)> = None;
        // Lower triangle (a >= b): h = h00 + pa a + pb b; upper (b >= a).
        for lower in [true, false] {
            let (pa, pb) = if lower { (h10 - h00, h11 - h10) } else { (h11 - h01, h01 - h00) };
            let denom = ray.dir.z - pa * dgx - pb * dgy;
            if denom == 0.0 {
                continue;
            }
            let t = (h00 + pa * a0 + pb * b0 - ray.origin.z) / denom;
            if !(t > t_min && t < t_max) || best.is_some_and(|(bt, ..)| bt <= t) {
                continue;
            }
            let (a, b) = (a0 + dgx * t, b0 + dgy * t);
            let inside_cell = (-EDGE_EPS..=1.0 + EDGE_EPS).contains(&a) && (-EDGE_EPS..=1.0 + EDGE_EPS).contains(&b);
            let inside_triangle = if lower { a >= b - EDGE_EPS } else { b >= a - EDGE_EPS };
            if inside_cell && inside_triangle {
                best = Some((t, a, b, lower));
            }
        }
        let (t, a, b, lower) = best?;
        let (pa, pb) = if lower { (h10 - h00, h11 - h10) } else { (h11 - h01, h01 - h00) };
        let normal = Vec3::new(-pa / self.spacing_m, -pb / self.spacing_m, 1.0).normalized();
        let (r00, r10, r01, r11) = (self.rock(i, j), self.rock(i + 1, j), self.rock(i, j + 1), self.rock(i + 1, j + 1));
        let (a, b) = (a.clamp(0.0, 1.0), b.clamp(0.0, 1.0));
        let weights = [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b];
        let rockiness = r00 * weights[0] + r10 * weights[1] + r01 * weights[2] + r11 * weights[3];
        let albedo = self.albedo.as_ref().map(|baked| {
            let corners = [j * self.nx + i, j * self.nx + i + 1, (j + 1) * self.nx + i, (j + 1) * self.nx + i + 1];
            std::array::from_fn(|c| corners.iter().zip(weights).map(|(&k, w)| f64::from(baked[k][c]) * w).sum())
        });
        Some(FieldHit { t, normal, rockiness, albedo })
    }
}

/// Minimum without `f64::min`'s NaN handling (the hot loops never see NaN: heights and ray parameters are finite).
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// Maximum, see [`fmin`].
fn fmax(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// A ray in grid coordinates and its parameter range.
#[derive(Clone, Copy, Debug)]
struct RayGrid {
    gx0: f64,
    gy0: f64,
    dgx: f64,
    dgy: f64,
    inv_dgx: f64,
    inv_dgy: f64,
    t_min: f64,
    t_max: f64,
}

/// The highest vertex of every block of `cells` x `cells` cells.
#[derive(Clone, Debug)]
struct MaxLevel {
    cells: usize,
    nx: usize,
    ny: usize,
    max: Vec<f64>,
}

impl MaxLevel {
    fn new(heights: &[f32], vertices_x: usize, vertices_y: usize, cells: usize) -> Self {
        let nx = (vertices_x - 1).div_ceil(cells);
        let ny = (vertices_y - 1).div_ceil(cells);
        let mut max = vec![f64::NEG_INFINITY; nx * ny];
        // A vertex on a block edge belongs to the blocks on both sides.
        let span = |vertex: usize, blocks: usize| {
            let hi = (vertex / cells).min(blocks - 1);
            (vertex.saturating_sub(1) / cells).min(blocks - 1)..=hi
        };
        for j in 0..vertices_y {
            for i in 0..vertices_x {
                let h = f64::from(heights[j * vertices_x + i]);
                for bj in span(j, ny) {
                    for bi in span(i, nx) {
                        let b = &mut max[bj * nx + bi];
                        *b = b.max(h);
                    }
                }
            }
        }
        Self { cells, nx, ny, max }
    }
}

/// Narrows `[t0, t1]` to where `origin + t · dir` lies in `[lo, hi]` along one axis.
fn clip_slab(origin: f64, dir: f64, lo: f64, hi: f64, t0: &mut f64, t1: &mut f64) {
    if dir == 0.0 {
        if origin < lo || origin > hi {
            *t0 = f64::INFINITY;
        }
        return;
    }
    let (a, b) = ((lo - origin) / dir, (hi - origin) / dir);
    *t0 = t0.max(a.min(b));
    *t1 = t1.min(a.max(b));
}

/// An Amanatides–Woo walk over square cells of side `cell` (grid units) between ray parameters `t0` and `t1`,
/// yielding `(cell_x, cell_y, t_enter, t_exit)` in order. Cells are clamped to `0..cells_x` x `0..cells_y`.
struct GridWalk {
    cx: i64,
    cy: i64,
    step_x: i64,
    step_y: i64,
    t_next_x: f64,
    t_next_y: f64,
    dt_x: f64,
    dt_y: f64,
    t: f64,
    t_end: f64,
    cells_x: i64,
    cells_y: i64,
}

impl GridWalk {
    fn new(g: &RayGrid, t0: f64, t1: f64, cell: f64, cells_x: usize, cells_y: usize) -> Self {
        let (cells_x, cells_y) = (cells_x as i64, cells_y as i64);
        let inv_cell = 1.0 / cell;
        let tm = t0 + (t1 - t0) * 1e-9;
        let cx = floor_i64((g.gx0 + g.dgx * tm) * inv_cell).clamp(0, cells_x - 1);
        let cy = floor_i64((g.gy0 + g.dgy * tm) * inv_cell).clamp(0, cells_y - 1);
        // Divisions by the direction are precomputed per ray (`inv_dg`): this runs for every block visited.
        let axis = |c: i64, g0: f64, dg: f64, inv_dg: f64| -> (i64, f64, f64) {
            if dg > 0.0 {
                (1, ((c + 1) as f64 * cell - g0) * inv_dg, cell * inv_dg)
            } else if dg < 0.0 {
                (-1, (c as f64 * cell - g0) * inv_dg, -cell * inv_dg)
            } else {
                (0, f64::INFINITY, f64::INFINITY)
            }
        };
        let (step_x, t_next_x, dt_x) = axis(cx, g.gx0, g.dgx, g.inv_dgx);
        let (step_y, t_next_y, dt_y) = axis(cy, g.gy0, g.dgy, g.inv_dgy);
        Self { cx, cy, step_x, step_y, t_next_x, t_next_y, dt_x, dt_y, t: t0, t_end: t1, cells_x, cells_y }
    }
}

impl Iterator for GridWalk {
    type Item = (usize, usize, f64, f64);

    fn next(&mut self) -> Option<Self::Item> {
        if self.t > self.t_end || self.cx < 0 || self.cy < 0 || self.cx >= self.cells_x || self.cy >= self.cells_y {
            return None;
        }
        let exit = fmin(fmin(self.t_next_x, self.t_next_y), self.t_end);
        let item = (self.cx as usize, self.cy as usize, self.t, exit);
        if exit >= self.t_end {
            self.t = f64::INFINITY;
        } else {
            self.t = exit;
            if self.t_next_x < self.t_next_y {
                self.cx += self.step_x;
                self.t_next_x += self.dt_x;
            } else {
                self.cy += self.step_y;
                self.t_next_y += self.dt_y;
            }
        }
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bumpy() -> Heightfield {
        Heightfield::sample(-10.0, -10.0, 0.05, 401, 401, |x, y| (-3.0 + 0.3 * (x * 1.3).sin() * (y * 0.9).cos(), 0.0))
    }

    #[test]
    fn ray_hits_agree_with_the_surface_height() {
        let field = bumpy();
        for k in 0..500 {
            let a = k as f64 * 0.37;
            let ray =
                Ray { origin: Vec3::new(0.3 * a.cos(), 0.2, 0.0), dir: Vec3::new(a.cos(), (a * 0.7).sin(), -0.6) };
            let hit = field.intersect(&ray, 0.0, 100.0).expect("ray points down into the field");
            let p = ray.at(hit.t);
            let h = field.height_at(p.x, p.y).unwrap();
            assert!((p.z - h).abs() < 1e-9, "{k}: z {} vs h {h}", p.z);
            // No earlier crossing: march finely up to the hit.
            for step in 1..200 {
                let q = ray.at(hit.t * step as f64 / 200.0 * 0.999);
                if let Some(hq) = field.height_at(q.x, q.y) {
                    assert!(q.z > hq - 1e-9, "{k}: ray below the surface before its hit");
                }
            }
        }
    }

    #[test]
    fn vertical_and_axis_aligned_rays_hit() {
        let field = bumpy();
        let down = Ray { origin: Vec3::new(1.0, 1.0, 0.0), dir: Vec3::new(0.0, 0.0, -1.0) };
        let hit = field.intersect(&down, 0.0, 10.0).unwrap();
        assert!((down.at(hit.t).z - field.height_at(1.0, 1.0).unwrap()).abs() < 1e-12);
        let along_x = Ray { origin: Vec3::new(-9.9, 0.0, -3.1), dir: Vec3::new(1.0, 0.0, -0.01) };
        assert!(field.intersect(&along_x, 0.0, 100.0).is_some());
        let up = Ray { origin: Vec3::new(0.0, 0.0, 0.0), dir: Vec3::new(0.2, 0.1, 1.0) };
        assert!(field.intersect(&up, 0.0, 100.0).is_none());
    }
}
