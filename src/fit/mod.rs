//! Least-squares parameters (paper section 4): `P = argmin Σ_i a_i ‖(B P)_i − D_i‖²`,
//! from one thin QR of `W^½ B`, then `P = R⁻¹ Qᵀ W^½ D` for any number of columns.
//! Also the error metrics every report uses ([`metrics`]).

pub mod metrics;

use crate::basis::Basis;
use crate::error::{Error, Result};
use faer::Mat;
use faer::linalg::triangular_solve::solve_upper_triangular_in_place;

/// A factorised least-squares problem for one basis.
pub struct Fitter {
    /// Thin Q of `W^½ B`, n × m.
    q: Mat<f64>,
    /// R, m × m upper triangular.
    r: Mat<f64>,
    /// `√a_i`, or `None` for the unweighted fit.
    sqrt_w: Option<Vec<f64>>,
}

impl Fitter {
    /// Factorises `W^½ B`. `weights` are per-vertex `a_i` (e.g. the mass diagonal) or `None`
    /// for the paper's unweighted fit.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a weight vector of the wrong length,
    /// [`Error::Solver`] when B is rank deficient (a zero diagonal in R).
    pub fn new(basis: &Basis, weights: Option<&[f64]>) -> Result<Fitter> {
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
        let a = Mat::from_fn(n, m, |i, k| {
            basis.get(i, k) * sqrt_w.as_ref().map_or(1.0, |s| s[i])
        });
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
        Ok(Fitter { q, r, sqrt_w })
    }

    /// Fits the columns of `d` (n × k): returns P (m × k).
    pub fn fit(&self, d: &Mat<f64>) -> Mat<f64> {
        let mut rhs = match &self.sqrt_w {
            None => self.q.transpose() * d,
            Some(s) => {
                let wd = Mat::from_fn(d.nrows(), d.ncols(), |i, j| d[(i, j)] * s[i]);
                self.q.transpose() * &wd
            }
        };
        solve_upper_triangular_in_place(self.r.as_ref(), rhs.as_mut(), faer::Par::Seq);
        rhs
    }
}

/// `B` as a faer matrix (n × m).
pub fn basis_mat(basis: &Basis) -> Mat<f64> {
    Mat::from_fn(basis.rows(), basis.cols(), |i, k| basis.get(i, k))
}
