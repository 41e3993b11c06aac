//! The dense basis matrix `B` (n × m, row-major) and reconstruction `D = B P`. Shared by the
//! encoder and every decoder (stored or rebuilt basis), so it depends on no solver.

/// A dense n × m basis, row-major (row i: the weights of every control point on vertex i).
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    n: usize,
    m: usize,
    data: Vec<f64>,
}

impl Basis {
    /// Wraps row-major data. `data.len()` must be `n * m`.
    ///
    /// # Panics
    /// If the length does not match (a programming error, never file data).
    pub fn from_row_major(n: usize, m: usize, data: Vec<f64>) -> Basis {
        assert_eq!(data.len(), n * m, "basis data length");
        Basis { n, m, data }
    }
    /// Number of vertices (rows).
    pub fn rows(&self) -> usize {
        self.n
    }
    /// Number of control points (columns).
    pub fn cols(&self) -> usize {
        self.m
    }
    /// Entry (i, k).
    pub fn get(&self, i: usize, k: usize) -> f64 {
        self.data[i * self.m + k]
    }
    /// Row i.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.m..(i + 1) * self.m]
    }
    /// The row-major data.
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// The basis with its columns reordered: column `k` of the result is column `order[k]`
    /// of `self` (the encoder sorts its control points after choosing them, and the columns
    /// follow them rather than being solved again). In place, a row at a time: a copy was
    /// 220 MB of fresh pages at ICT-FaceKit's m = 1024.
    ///
    /// # Panics
    /// If `order` is longer than the basis is wide or an index is out of range (a
    /// programming error, never file data).
    pub fn into_columns(mut self, order: &[usize]) -> Basis {
        let (m, k) = (self.m, order.len());
        assert!(k <= m, "{k} columns taken from {m}");
        let mut row = vec![0.0f64; m];
        // Row i's new values go to i·k.., at or before its old place i·m..: rows before it
        // are done, so only its own values need the copy.
        for i in 0..self.n {
            row.copy_from_slice(&self.data[i * m..(i + 1) * m]);
            for (x, &c) in self.data[i * k..(i + 1) * k].iter_mut().zip(order) {
                *x = row[c];
            }
        }
        self.data.truncate(self.n * k);
        Basis::from_row_major(self.n, k, self.data)
    }

    /// Row i of `B · P`, `Σ_k B[i,k] · p(k)` summed in k order: the one reconstruction
    /// kernel of every decoder path and [`Basis::apply_add`], so all give the same floats.
    /// `p(k)` is control point k's displacement.
    #[inline]
    pub fn row_dot(&self, i: usize, p: impl Fn(usize) -> [f64; 3]) -> [f64; 3] {
        let mut s = [0.0f64; 3];
        for (k, b) in self.row(i).iter().enumerate() {
            let pk = p(k);
            s[0] += b * pk[0];
            s[1] += b * pk[1];
            s[2] += b * pk[2];
        }
        s
    }

    /// Adds `B · p` to `out` for one frame: `p` is m × 3 row-major (control point k's
    /// displacement at `p[3k..3k+3]`), `out` is n × 3.
    pub fn apply_add(&self, p: &[f64], out: &mut [f64]) {
        debug_assert_eq!(p.len(), self.m * 3);
        debug_assert_eq!(out.len(), self.n * 3);
        for (i, o) in out.chunks_exact_mut(3).enumerate() {
            let s = self.row_dot(i, |k| [p[3 * k], p[3 * k + 1], p[3 * k + 2]]);
            o[0] += s[0];
            o[1] += s[1];
            o[2] += s[2];
        }
    }

    /// `B · P` for `cols` columns at once (`p` is m × cols, column-major, as
    /// [`crate::quant::parameter_columns`] gives it): a blocked, multi-threaded product for the
    /// encoder's predictions and candidate measurements. Decoders reconstruct with
    /// [`Basis::row_dot`]; the two agree to rounding.
    #[cfg(feature = "solver")]
    pub fn times(&self, p: &[f64], cols: usize) -> faer::Mat<f64> {
        let bm = faer::MatRef::from_row_major_slice(&self.data, self.n, self.m);
        let p = faer::MatRef::from_column_major_slice(p, self.m, cols);
        // Fixed vertices' rows are zero, and so is their product.
        let mut out = faer::Mat::<f64>::zeros(self.n, cols);
        for (s, e) in self.nonzero_runs() {
            faer::linalg::matmul::matmul(
                out.as_mut().subrows_mut(s, e - s),
                faer::Accum::Replace,
                bm.subrows(s, e - s),
                p,
                1.0,
                faer::get_global_parallelism(),
            );
        }
        out
    }

    /// Maximal runs `start..end` of the rows that are not all zero (see [`nonzero_runs`]).
    pub fn nonzero_runs(&self) -> Vec<(usize, usize)> {
        nonzero_runs(&self.data, self.n, self.m)
    }
}

/// Maximal runs `start..end` of the rows of a row-major n × m matrix that are not all zero
/// (a fixed vertex's row of the basis is zero), runs fewer than [`RUN_GAP`] zero rows apart
/// joined: a product per run costs a pass over its output, which a few zero rows do not
/// repay.
pub fn nonzero_runs(data: &[f64], n: usize, m: usize) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for i in 0..n {
        if data[i * m..(i + 1) * m].iter().all(|&x| x == 0.0) {
            continue;
        }
        match runs.last_mut() {
            Some(r) if i - r.1 < RUN_GAP => r.1 = i + 1,
            _ => runs.push((i, i + 1)),
        }
    }
    runs
}

/// Zero rows fewer than this between two runs are multiplied rather than skipped.
pub const RUN_GAP: usize = 64;

#[cfg(test)]
mod tests {
    use super::Basis;

    #[test]
    fn columns_are_taken_in_the_given_order_in_place() {
        let (n, m) = (5, 4);
        let b = Basis::from_row_major(n, m, (0..n * m).map(|x| x as f64 * 1.5).collect());
        for order in [vec![3, 0, 2, 1], vec![1, 3], vec![2, 2, 0], vec![]] {
            let r = b.clone().into_columns(&order);
            assert_eq!((r.rows(), r.cols()), (n, order.len()));
            for i in 0..n {
                for (k, &c) in order.iter().enumerate() {
                    assert_eq!(r.get(i, k), b.get(i, c), "row {i}, column {k}");
                }
            }
        }
    }
}
