//! Sparse depth priors as CSV: header `row,column,depth`, one point per line (spec §2.4).
//!
//! `row` and `column` are sub-pixel coordinates in the prior grid (240x320 for the reference), `depth` is in
//! metres. Points outside the grid are kept: they still act as nearest neighbours (spec §2.5).

use std::io::Write;
use std::path::Path;

use crate::error::{CoreError, Result};
use crate::io::atomic::write_atomic;
use crate::io::read_nonempty;

/// The header the reference writes (pandas, no index column).
pub const PRIOR_CSV_HEADER: &str = "row,column,depth";

/// One sparse depth measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparsePoint {
    /// Sub-pixel row in the prior grid (0 = top).
    pub row: f64,
    /// Sub-pixel column in the prior grid (0 = left).
    pub col: f64,
    /// Depth in metres (usable when finite, > 0 and at most [`MAX_PRIOR_DEPTH_M`]).
    pub depth_m: f64,
}

/// The deepest prior a reader or the prior maps accept: 10 km, beyond any optical range underwater. Larger values
/// are dropped: 1e308 is finite in f64 but infinite in the network's f32 and used to leave a hole of zeros in S1.
pub const MAX_PRIOR_DEPTH_M: f64 = 10_000.0;

impl SparsePoint {
    /// Whether the depth is usable: finite, > 0 and at most [`MAX_PRIOR_DEPTH_M`].
    pub fn has_usable_depth(&self) -> bool {
        self.depth_m.is_finite() && self.depth_m > 0.0 && self.depth_m <= MAX_PRIOR_DEPTH_M
    }
}

/// The points of a prior CSV that have a usable depth, and how many were dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct SparsePriors {
    /// Points with a usable depth ([`SparsePoint::has_usable_depth`]), in file order.
    pub points: Vec<SparsePoint>,
    /// Rows dropped because their depth was ≤ 0, not finite or above [`MAX_PRIOR_DEPTH_M`].
    pub dropped: usize,
}

/// Reads a prior CSV. The header must name the columns `row`, `column` and `depth` (any order, extra columns
/// ignored). A malformed line is an error with its line number; rows whose depth is ≤ 0, non-finite or above
/// [`MAX_PRIOR_DEPTH_M`] are dropped and counted, and rows with non-finite coordinates are errors. A header-only file has zero points.
pub fn read_sparse_priors(path: &Path) -> Result<SparsePriors> {
    let bytes = read_nonempty(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| CoreError::Csv {
        path: path.to_path_buf(),
        line: 0,
        reason: format!("not UTF-8 text: {e}"),
    })?;
    let csv_err = |line: usize, reason: String| CoreError::Csv { path: path.to_path_buf(), line, reason };
    let mut lines = crate::io::text::numbered_lines(text);
    let (_, header) = lines.next().ok_or_else(|| CoreError::Empty { path: path.to_path_buf() })?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            csv_err(1, format!("missing column {name:?} in header {header:?} (expected {PRIOR_CSV_HEADER:?})"))
        })
    };
    let (i_row, i_col, i_depth) = (column("row")?, column("column")?, column("depth")?);
    let mut points = Vec::new();
    let mut dropped = 0;
    for (line_no, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(csv_err(line_no, format!("{} fields, header has {}", fields.len(), names.len())));
        }
        let number = |i: usize| {
            fields[i]
                .parse::<f64>()
                .map_err(|_| csv_err(line_no, format!("{:?} in column {:?} is not a number", fields[i], names[i])))
        };
        let (row, col, depth_m) = (number(i_row)?, number(i_col)?, number(i_depth)?);
        if !row.is_finite() || !col.is_finite() {
            return Err(csv_err(line_no, format!("non-finite coordinate ({row}, {col})")));
        }
        let point = SparsePoint { row, col, depth_m };
        if point.has_usable_depth() {
            points.push(point);
        } else {
            dropped += 1;
        }
    }
    Ok(SparsePriors { points, dropped })
}

/// Writes points as a prior CSV atomically, with full `f64` precision (shortest round-trip representation).
pub fn write_sparse_priors(path: &Path, points: &[SparsePoint]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| CoreError::io(path, "write", e);
        writeln!(w, "{PRIOR_CSV_HEADER}").map_err(io)?;
        for p in points {
            writeln!(w, "{},{},{}", p.row, p.col, p.depth_m).map_err(io)?;
        }
        Ok(())
    })
}

/// The header with a per-point uncertainty column.
pub const PRIOR_CSV_HEADER_WITH_UNCERTAINTY: &str = "row,column,depth,uncertainty";

/// Writes points with a one-sigma depth uncertainty (metres) as a fourth column `uncertainty`, atomically. Readers
/// that know only `row,column,depth` (ours, pandas by name) ignore it.
pub fn write_sparse_priors_with_uncertainty(path: &Path, points: &[(SparsePoint, f64)]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| CoreError::io(path, "write", e);
        writeln!(w, "{PRIOR_CSV_HEADER_WITH_UNCERTAINTY}").map_err(io)?;
        for (p, sigma) in points {
            writeln!(w, "{},{},{},{}", p.row, p.col, p.depth_m, sigma).map_err(io)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> uwdepth_testkit::ScratchFile {
        let path = uwdepth_testkit::ScratchFile::new(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn invalid_depths_are_dropped_and_counted_offgrid_kept() {
        let path = write(
            "a.csv",
            "row,column,depth\n1.5,2.5,3.0\n-5,330,1\n4,4,0\n4,4,-1\n4,4,nan\n4,4,inf\n4,4,1e308\n4,4,10001\n\n",
        );
        let p = read_sparse_priors(&path).unwrap();
        assert_eq!(p.dropped, 6);
        assert_eq!(p.points.len(), 2);
        assert_eq!(p.points[1], SparsePoint { row: -5.0, col: 330.0, depth_m: 1.0 });
    }

    #[test]
    fn columns_are_found_by_name() {
        let path = write("b.csv", "depth,row,column\n2,10,20\n");
        let p = read_sparse_priors(&path).unwrap();
        assert_eq!(p.points, vec![SparsePoint { row: 10.0, col: 20.0, depth_m: 2.0 }]);
    }

    #[test]
    fn errors_name_the_line() {
        let path = write("c.csv", "row,column,depth\n1,2,3\n1,x,3\n");
        let err = read_sparse_priors(&path).unwrap_err().to_string();
        assert!(err.contains("c.csv: line 3") && err.contains("\"x\""), "{err}");
        let path = write("d.csv", "row,column,depth\n1,2\n");
        assert!(read_sparse_priors(&path).unwrap_err().to_string().contains("line 2"));
        let path = write("e.csv", "row,col,depth\n1,2,3\n");
        assert!(read_sparse_priors(&path).unwrap_err().to_string().contains("missing column \"column\""));
        let path = write("f.csv", "");
        assert!(matches!(read_sparse_priors(&path), Err(CoreError::Empty { .. })));
    }

    #[test]
    fn header_only_is_zero_points() {
        let path = write("g.csv", "row,column,depth\n");
        assert_eq!(read_sparse_priors(&path).unwrap(), SparsePriors { points: vec![], dropped: 0 });
    }

    #[test]
    fn write_round_trips_bit_exactly() {
        let pts = vec![
            SparsePoint { row: 47.57048416137695, col: 11.313252449035645, depth_m: 1.3181078433990479 },
            SparsePoint { row: 1e-7, col: 0.1 + 0.2, depth_m: 1234.56789 },
        ];
        let path = write("h.csv", "");
        write_sparse_priors(&path, &pts).unwrap();
        assert_eq!(read_sparse_priors(&path).unwrap().points, pts);
    }
}
