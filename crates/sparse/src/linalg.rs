//! Small dense linear algebra for the geometric solvers.

/// Eigen-decomposition of a symmetric matrix by cyclic Jacobi rotations: eigenvalues and eigenvectors as the
/// columns of the second result.
pub fn jacobi_eigen<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..60 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                for (k, (apk, aqk)) in row_p.iter().zip(row_q.iter()).enumerate() {
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    (std::array::from_fn(|i| a[i][i]), v)
}

/// `AᵀA` of the matrix whose rows are `rows`, accumulated row by row.
pub fn gram<const N: usize>(rows: impl IntoIterator<Item = [f64; N]>) -> [[f64; N]; N] {
    let mut ata = [[0.0; N]; N];
    for r in rows {
        for i in 0..N {
            for j in 0..N {
                ata[i][j] += r[i] * r[j];
            }
        }
    }
    ata
}

/// The eigenvectors of a symmetric matrix in ascending order of their eigenvalues (the first spans the least
/// squares null space of `A` when the matrix is `AᵀA`).
pub fn eigenvectors_ascending<const N: usize>(m: [[f64; N]; N]) -> Vec<[f64; N]> {
    let (values, vectors) = jacobi_eigen(m);
    let mut order: Vec<usize> = (0..N).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    order.into_iter().map(|k| std::array::from_fn(|i| vectors[i][k])).collect()
}
