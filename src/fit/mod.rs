//! Least-squares parameters (paper section 4): `P = argmin Σ_i a_i ‖(B P)_i − D_i‖²`,
//! from the normal equations `(Bᵀ W B) P = Bᵀ W D` (one Gram product and an m × m
//! Cholesky factor), falling back to a thin QR of `W^½ B` when `B` is ill-conditioned.
//! Also the error metrics every report uses ([`metrics`]).

pub mod metrics;

use crate::basis::Basis;
use crate::error::{Error, Result};
use faer::Mat;
use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};

/// Smallest ratio of the Cholesky factor's diagonal to its largest entry accepted for the
/// normal equations. Below it `cond(B) ≳ 10⁵`, the Gram matrix squares that, and fewer than
/// six digits of P would survive: the QR path is taken instead.
pub(crate) const GRAM_DIAGONAL_RATIO: f64 = 1e-5;

/// How a [`Fitter`] solves: the Gram factor, or the thin QR.
enum Factor {
    /// `L` with `L Lᵀ = Aᵀ A`, m × m lower triangular.
    Gram(Mat<f64>),
    /// Thin `Q` (n × m) and `R` (m × m upper triangular) of `A`.
    Qr(Mat<f64>, Mat<f64>),
}

/// A factorised least-squares problem for one basis (which it borrows when the fit is
/// unweighted).
pub struct Fitter<'b> {
    /// `A = W^½ B`, n × m row-major (kept for the Gram path's `Aᵀ W^½ D`): the basis itself
    /// when unweighted (a copy was 219 MB and a fifth of a second at ICT-FaceKit's m = 1024).
    a: std::borrow::Cow<'b, [f64]>,
    rows: usize,
    /// Maximal runs `start..end` of rows of `A` that are not all zero: the Gram path's
    /// products read only these (a fixed vertex's row is zero: ICT-FaceKit's 6,954 of
    /// 26,511).
    runs: Vec<(usize, usize)>,
    factor: Factor,
    /// `√a_i`, or `None` for the unweighted fit.
    sqrt_w: Option<Vec<f64>>,
}

fn parallelism() -> faer::Par {
    #[cfg(feature = "parallel")]
    {
        faer::Par::rayon(0)
    }
    #[cfg(not(feature = "parallel"))]
    {
        faer::Par::Seq
    }
}

impl<'b> Fitter<'b> {
    /// Factorises the problem for `B`. `weights` are per-vertex `a_i` (e.g. the mass
    /// diagonal) or `None` for the paper's unweighted fit.
    ///
    /// The Gram product's lower half costs `n m² / 2` multiply-adds, a quarter of a
    /// Householder QR with its explicit `Q` (ICT-FaceKit, n = 26,511, m = 500, one run:
    /// 1.63 s → 0.33 s, the same file bytes). A well-conditioned basis (control points kept
    /// apart, as the encoder places them) loses nothing that the residual layer would notice;
    /// the residual is computed from the quantised P either way.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a weight vector of the wrong length,
    /// [`Error::Solver`] when B is rank deficient (a zero diagonal in R).
    pub fn new(basis: &'b Basis, weights: Option<&[f64]>) -> Result<Fitter<'b>> {
        let (n, m) = (basis.rows(), basis.cols());
        if let Some(w) = weights {
            if w.len() != n {
                return Err(Error::ShapeMismatch {
                    what: "fit weights".into(),
                    expected: n,
                    found: w.len(),
                });
            }
        }
        let sqrt_w: Option<Vec<f64>> =
            weights.map(|w| w.iter().map(|&a| a.max(0.0).sqrt()).collect());
        // Scaled row by row into a row-major copy, read through a transposed view: reading
        // B column by column (4 kB strides on ICT-FaceKit) cost more than the Gram product.
        let a_rows: std::borrow::Cow<'b, [f64]> = match &sqrt_w {
            None => std::borrow::Cow::Borrowed(basis.data()),
            Some(s) => basis
                .data()
                .chunks_exact(m.max(1))
                .zip(s)
                .flat_map(|(row, &w)| row.iter().map(move |&b| b * w))
                .collect(),
        };
        let a = faer::MatRef::from_row_major_slice(&a_rows, n, m);
        let runs = crate::basis::nonzero_runs(&a_rows, n, m);
        let factor = match gram_factor(a, &runs) {
            Some(l) => Factor::Gram(l),
            None => {
                let qr = a.qr();
                let q = qr.compute_thin_Q();
                let r = qr.thin_R().to_owned();
                let rmax = (0..m).map(|k| r[(k, k)].abs()).fold(0.0, f64::max);
                for k in 0..m {
                    if !(r[(k, k)].abs() > 1e-13 * rmax) {
                        return Err(Error::Solver(format!(
                            "the basis is rank deficient at control point {k}"
                        )));
                    }
                }
                Factor::Qr(q, r)
            }
        };
        Ok(Fitter {
            a: a_rows,
            rows: n,
            runs,
            factor,
            sqrt_w,
        })
    }

    /// `L` with `L Lᵀ = Aᵀ A` when the fit solves the normal equations (`None` on the QR
    /// path): a caller that grows the basis extends it instead of factorising again.
    pub(crate) fn gram_factor(&self) -> Option<&Mat<f64>> {
        match &self.factor {
            Factor::Gram(l) => Some(l),
            Factor::Qr(..) => None,
        }
    }

    /// Fits the columns of `d` (n × k): returns P (m × k).
    pub fn fit(&self, d: &Mat<f64>) -> Mat<f64> {
        let weighted;
        let d = match &self.sqrt_w {
            None => d,
            Some(s) => {
                weighted = Mat::from_fn(d.nrows(), d.ncols(), |i, j| d[(i, j)] * s[i]);
                &weighted
            }
        };
        let mut rhs = match &self.factor {
            Factor::Gram(l) => {
                let a = faer::MatRef::from_row_major_slice(&self.a, self.rows, l.nrows());
                let mut rhs = Mat::<f64>::zeros(l.nrows(), d.ncols());
                for &(s, e) in &self.runs {
                    faer::linalg::matmul::matmul(
                        rhs.as_mut(),
                        faer::Accum::Add,
                        a.subrows(s, e - s).transpose(),
                        d.as_ref().subrows(s, e - s),
                        1.0,
                        parallelism(),
                    );
                }
                rhs
            }
            Factor::Qr(q, _) => q.transpose() * d,
        };
        match &self.factor {
            Factor::Gram(l) => {
                solve_lower_triangular_in_place(l.as_ref(), rhs.as_mut(), faer::Par::Seq);
                solve_upper_triangular_in_place(l.transpose(), rhs.as_mut(), faer::Par::Seq);
            }
            Factor::Qr(_, r) => {
                solve_upper_triangular_in_place(r.as_ref(), rhs.as_mut(), faer::Par::Seq);
            }
        }
        rhs
    }
}

/// The Cholesky factor of `Aᵀ A`, or `None` when it fails or its diagonal spreads more than
/// [`GRAM_DIAGONAL_RATIO`] (then the QR path keeps the digits the Gram matrix would lose).
fn gram_factor(a: faer::MatRef<'_, f64>, runs: &[(usize, usize)]) -> Option<Mat<f64>> {
    let m = a.ncols();
    let mut g = Mat::<f64>::zeros(m, m);
    // Zero rows add nothing: only the runs of other rows are multiplied.
    for &(s, e) in runs {
        let r = a.subrows(s, e - s);
        matmul(
            g.as_mut(),
            BlockStructure::TriangularLower,
            faer::Accum::Add,
            r.transpose(),
            BlockStructure::Rectangular,
            r,
            BlockStructure::Rectangular,
            1.0,
            parallelism(),
        );
    }
    for j in 0..m {
        for i in 0..j {
            g[(i, j)] = g[(j, i)];
        }
    }
    let llt = g.llt(faer::Side::Lower).ok()?;
    let l = llt.L().to_owned();
    let diag: Vec<f64> = (0..m).map(|k| l[(k, k)].abs()).collect();
    let max = diag.iter().copied().fold(0.0, f64::max);
    let min = diag.iter().copied().fold(f64::INFINITY, f64::min);
    (m == 0 || (max.is_finite() && min > GRAM_DIAGONAL_RATIO * max)).then_some(l)
}

/// `B` as a faer matrix (n × m).
pub fn basis_mat(basis: &Basis) -> Mat<f64> {
    Mat::from_fn(basis.rows(), basis.cols(), |i, k| basis.get(i, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A basis of `n` rows whose third column is the second plus `eps` times a ripple.
    fn near_collinear(n: usize, eps: f64) -> Basis {
        let mut data = Vec::with_capacity(n * 3);
        for i in 0..n {
            let x = i as f64 / n as f64;
            data.extend([1.0 - x, x * x, x * x + eps * (7.0 * x).sin()]);
        }
        Basis::from_row_major(n, 3, data)
    }

    fn recovery_error(b: &Basis) -> f64 {
        let p_true = Mat::from_fn(3, 2, |k, a| [0.5, -1.25, 2.0][k] + a as f64);
        let d = basis_mat(b) * &p_true;
        let p = Fitter::new(b, None).unwrap().fit(&d);
        (0..3)
            .flat_map(|k| (0..2).map(move |a| (k, a)))
            .map(|(k, a)| (p[(k, a)] - p_true[(k, a)]).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn well_conditioned_bases_take_the_gram_path_and_recover_p() {
        let b = near_collinear(200, 0.5);
        let f = Fitter::new(&b, None).unwrap();
        assert!(matches!(f.factor, Factor::Gram(_)));
        assert!(recovery_error(&b) < 1e-10, "{}", recovery_error(&b));
    }

    #[test]
    fn ill_conditioned_bases_fall_back_to_qr_and_keep_their_digits() {
        // cond(B) ≈ 1e7: the Gram matrix (≈ 1e14) would leave about two digits of P.
        let b = near_collinear(200, 1e-7);
        let f = Fitter::new(&b, None).unwrap();
        assert!(matches!(f.factor, Factor::Qr(..)));
        assert!(recovery_error(&b) < 1e-6, "{}", recovery_error(&b));
        // The Gram path on the same basis is what the fallback avoids.
        let g = gram_factor(basis_mat(&b).as_ref(), &[(0, b.rows())]);
        assert!(g.is_none());
    }

    #[test]
    fn zero_rows_are_skipped_and_change_nothing() {
        // The basis of 200 rows with zero rows spliced in: a long block (skipped as its own
        // gap) and short ones (joined into the runs around them).
        let b = near_collinear(200, 0.5);
        let mut data = Vec::new();
        let mut rows = 0;
        for i in 0..200 {
            let zeros = match i {
                50 => crate::basis::RUN_GAP + 30,
                120 | 121 => 3,
                _ => 0,
            };
            data.extend(std::iter::repeat_n(0.0, 3 * zeros));
            data.extend_from_slice(b.row(i));
            rows += zeros + 1;
        }
        let z = Basis::from_row_major(rows, 3, data);
        let runs = z.nonzero_runs();
        assert_eq!(runs, vec![(0, 50), (50 + crate::basis::RUN_GAP + 30, rows)]);
        // The same fit as the basis without them, for data that is anything on the zero rows.
        let p_true = Mat::from_fn(3, 2, |k, a| [0.5, -1.25, 2.0][k] + a as f64);
        let dz = Mat::from_fn(rows, 2, |i, a| {
            let r = z.row(i);
            if r.iter().all(|&x| x == 0.0) {
                7.0 + a as f64
            } else {
                (0..3).map(|k| r[k] * p_true[(k, a)]).sum()
            }
        });
        let p = Fitter::new(&z, None).unwrap().fit(&dz);
        for k in 0..3 {
            for a in 0..2 {
                assert!((p[(k, a)] - p_true[(k, a)]).abs() < 1e-10);
            }
        }
    }
}
