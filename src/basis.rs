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

    /// Adds `B · p` to `out` for one frame: `p` is m × 3 row-major (control point k's
    /// displacement at `p[3k..3k+3]`), `out` is n × 3.
    pub fn apply_add(&self, p: &[f64], out: &mut [f64]) {
        debug_assert_eq!(p.len(), self.m * 3);
        debug_assert_eq!(out.len(), self.n * 3);
        for (row, o) in self.data.chunks_exact(self.m).zip(out.chunks_exact_mut(3)) {
            let (mut x, mut y, mut z) = (0.0, 0.0, 0.0);
            for (b, pk) in row.iter().zip(p.chunks_exact(3)) {
                x += b * pk[0];
                y += b * pk[1];
                z += b * pk[2];
            }
            o[0] += x;
            o[1] += y;
            o[2] += z;
        }
    }
}
