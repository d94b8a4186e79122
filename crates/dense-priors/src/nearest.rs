//! Exact nearest-site transform on an integer grid, with the reference's tie rule.
//!
//! For every pixel `(row, col)` of an `height x width` grid it finds the site `i` minimising
//! `((row - r_i)² + (col - c_i)², i)` lexicographically: exact integer squared distance, and on a tie the site
//! that comes first (spec §2.5 step 4, `torch.min` first-wins). Sites may lie outside the grid.
//!
//! Algorithm: a separable exact distance transform (Felzenszwalb & Huttenlocher 2012) carried out in integers,
//! with the index as a tie-breaker in both passes.
//! 1. For each distinct site column `c`, and each grid row, the best site of that column: only the two sites
//!    bracketing the row can win, so one sweep per column gives `g_c(row) = (dr², i)`.
//! 2. For each grid row, the lower envelope of the parabolas `(col - c)² + g_c(row)` over the distinct columns,
//!    built with a stack; two parabolas cross once, so each one wins on an interval of integer columns, and the
//!    boundary between neighbours is computed exactly, including which side gets the tied column.
//!
//! Cost: O(K log K) to sort the sites, then O(H · (W + C)) for C distinct columns (C ≤ min(K, W + off-grid)).

/// One nearest-site result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nearest {
    /// Squared distance to the site, in px².
    pub dist2: i64,
    /// Index of the site in the input order.
    pub index: u32,
}

/// The best site of one column at one row.
#[derive(Clone, Copy)]
struct ColumnBest {
    dist2: i64,
    index: u32,
}

/// `(a.dist2, a.index) < (b.dist2, b.index)`.
fn better(a_dist2: i64, a_index: u32, b_dist2: i64, b_index: u32) -> bool {
    a_dist2 < b_dist2 || (a_dist2 == b_dist2 && a_index < b_index)
}

/// Nearest site of every pixel, row-major. `sites` are integer `(row, col)` pairs; at most `u32::MAX` of them.
/// Returns an empty vector when there are no sites.
pub fn nearest_sites(sites: &[(i64, i64)], height: usize, width: usize) -> Vec<Nearest> {
    if sites.is_empty() || height == 0 || width == 0 {
        return Vec::new();
    }
    // Sites sorted by (col, row, index); duplicates of a location keep the first index only.
    let mut sorted: Vec<(i64, i64, u32)> = sites.iter().enumerate().map(|(i, &(r, c))| (c, r, i as u32)).collect();
    sorted.sort_unstable();
    sorted.dedup_by(|b, a| a.0 == b.0 && a.1 == b.1);

    // Pass 1: per distinct column, the best (dr², index) for every grid row.
    let mut columns: Vec<i64> = Vec::new();
    let mut bounds: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    while start < sorted.len() {
        let col = sorted[start].0;
        let end = start + sorted[start..].iter().take_while(|s| s.0 == col).count();
        columns.push(col);
        bounds.push((start, end));
        start = end;
    }
    let ncols = columns.len();
    // ncols x height, column-major: pass 1 writes each column contiguously.
    let mut best = vec![ColumnBest { dist2: 0, index: 0 }; ncols * height];
    for (k, &(start, end)) in bounds.iter().enumerate() {
        let group = &sorted[start..end];
        let mut lower = 0; // group[lower].row <= row < group[lower + 1].row, or lower = 0 above the first
        for row in 0..height as i64 {
            while lower + 1 < group.len() && group[lower + 1].1 <= row {
                lower += 1;
            }
            let (_, r0, i0) = group[lower];
            let mut pick = ColumnBest { dist2: (row - r0) * (row - r0), index: i0 };
            if let Some(&(_, r1, i1)) = group.get(lower + 1) {
                let d1 = (row - r1) * (row - r1);
                if better(d1, i1, pick.dist2, pick.index) {
                    pick = ColumnBest { dist2: d1, index: i1 };
                }
            }
            best[k * height + row as usize] = pick;
        }
    }

    // Pass 2: per row, the lower envelope of the column parabolas.
    let mut out = Vec::with_capacity(height * width);
    let mut stack: Vec<(usize, i64)> = Vec::with_capacity(columns.len()); // (column slot, first winning col)
    for row in 0..height {
        stack.clear();
        let at = |k: usize| best[k * height + row];
        for v in 0..columns.len() {
            loop {
                let Some(&(q, q_start)) = stack.last() else {
                    stack.push((v, i64::MIN));
                    break;
                };
                let b = boundary(columns[q], at(q), columns[v], at(v));
                if b <= q_start {
                    stack.pop();
                } else {
                    stack.push((v, b));
                    break;
                }
            }
        }
        let mut s = 0;
        for col in 0..width as i64 {
            while s + 1 < stack.len() && stack[s + 1].1 <= col {
                s += 1;
            }
            let k = stack[s].0;
            let g = at(k);
            let dc = col - columns[k];
            out.push(Nearest { dist2: dc * dc + g.dist2, index: g.index });
        }
    }
    out
}

/// The first integer column from which the right parabola `(cv, gv)` beats the left one `(cq, gq)` (cq < cv).
///
/// `v` is better at `x` iff `(x - cv)² + gv < (x - cq)² + gq`, i.e. `2(cv - cq)·x > (cv² + gv) - (cq² + gq)`,
/// or equal with the smaller index.
fn boundary(cq: i64, gq: ColumnBest, cv: i64, gv: ColumnBest) -> i64 {
    let n = (cv * cv + gv.dist2) - (cq * cq + gq.dist2);
    let d = 2 * (cv - cq);
    let q = n.div_euclid(d); // floor(n / d), d > 0
    if gv.index < gq.index && q * d == n {
        // smallest x with d·x >= n
        q
    } else {
        // smallest x with d·x > n
        q + 1
    }
}

/// The reference's algorithm: for every pixel, scan all sites in order keeping the first strict minimum.
/// O(K·H·W); kept as the oracle for tests and as the baseline of `uwdepth bench prior-maps`.
pub fn nearest_sites_brute_force(sites: &[(i64, i64)], height: usize, width: usize) -> Vec<Nearest> {
    if sites.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(height * width);
    for y in 0..height as i64 {
        for x in 0..width as i64 {
            let mut best = Nearest { dist2: i64::MAX, index: 0 };
            for (i, &(r, c)) in sites.iter().enumerate() {
                let d = (y - r) * (y - r) + (x - c) * (x - c);
                if d < best.dist2 {
                    best = Nearest { dist2: d, index: i as u32 };
                }
            }
            out.push(best);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force_on_random_tie_heavy_sites() {
        let mut rng = uwdepth_core::rng::SplitMix64::new(42);
        for case in 0..400 {
            let (h, w) = (1 + rng.below(24) as usize, 1 + rng.below(24) as usize);
            let k = 1 + rng.below(if case % 3 == 0 { 4 } else { 40 }) as usize;
            // Coordinates on a coarse lattice (many exact ties and duplicates), some off the grid.
            let sites: Vec<(i64, i64)> = (0..k)
                .map(|_| {
                    let step = 1 + rng.below(3) as i64;
                    (rng.below(12) as i64 * step - 6, rng.below(12) as i64 * step - 6)
                })
                .collect();
            assert_eq!(
                nearest_sites(&sites, h, w),
                nearest_sites_brute_force(&sites, h, w),
                "case {case}: {sites:?} {h}x{w}"
            );
        }
    }

    #[test]
    fn equidistant_sites_first_wins() {
        // Pixel (0, 1) is at distance 1 from both; the first listed wins, in either order.
        let a = nearest_sites(&[(0, 2), (0, 0)], 1, 3);
        assert_eq!(a[1], Nearest { dist2: 1, index: 0 });
        let b = nearest_sites(&[(0, 0), (0, 2)], 1, 3);
        assert_eq!(b[1], Nearest { dist2: 1, index: 0 });
        let c = nearest_sites(&[(2, 0), (0, 0)], 3, 1);
        assert_eq!(c[1], Nearest { dist2: 1, index: 0 });
    }

    #[test]
    fn no_sites_gives_nothing() {
        assert!(nearest_sites(&[], 4, 4).is_empty());
    }
}
