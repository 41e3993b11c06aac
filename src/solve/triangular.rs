//! The triangular solves of a supernodal Cholesky factor for many right-hand sides at once,
//! laid out row-major (each row's right-hand-side values contiguous).
//!
//! faer's own solve keeps the right-hand sides column-major and scatters every supernode's
//! update over all their columns; on ICT-FaceKit's `Q_UU` (median supernode 4 columns, 165
//! right-hand sides) that ran at about 3.4 GFLOP/s. Row-major, a supernode's update is a
//! handful of contiguous multiply-adds per pattern row. This module owns only the
//! arithmetic; what the right-hand sides mean is [`super`]'s business.

use faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef;
use std::ops::{Index, IndexMut};

/// A block of right-hand sides (then solutions), row-major in the factor's numbering and
/// addressed in the matrix's: row r of the matrix is factor row `at[r]`, so filling and
/// reading need no permuted copy.
#[derive(Debug)]
pub struct Rhs<'p> {
    cols: usize,
    at: &'p [usize],
    data: Vec<f64>,
}

impl<'p> Rhs<'p> {
    /// Zeros for the matrix rows `at` maps, `cols` values a row.
    pub(super) fn zeros(at: &'p [usize], cols: usize) -> Rhs<'p> {
        Rhs {
            cols,
            at,
            data: vec![0.0; at.len() * cols],
        }
    }

    /// Zeros again, `cols` values a row (at most the columns it was made with, so the
    /// buffer is reused, not reallocated).
    pub(super) fn reset(&mut self, cols: usize) {
        self.cols = cols;
        self.data.truncate(self.at.len() * cols);
        self.data.fill(0.0);
    }

    /// Matrix row `r`'s values.
    pub fn row(&self, r: usize) -> &[f64] {
        let f = self.at[r];
        &self.data[f * self.cols..(f + 1) * self.cols]
    }

    /// Matrix row `r`'s values, to write.
    pub fn row_mut(&mut self, r: usize) -> &mut [f64] {
        let f = self.at[r];
        &mut self.data[f * self.cols..(f + 1) * self.cols]
    }

    /// Every value in the factor's row order.
    pub(super) fn factor_rows(&mut self) -> &mut [f64] {
        &mut self.data
    }
}

impl Index<(usize, usize)> for Rhs<'_> {
    type Output = f64;
    fn index(&self, (r, c): (usize, usize)) -> &f64 {
        &self.row(r)[c]
    }
}

impl IndexMut<(usize, usize)> for Rhs<'_> {
    fn index_mut(&mut self, (r, c): (usize, usize)) -> &mut f64 {
        &mut self.row_mut(r)[c]
    }
}

/// `x −= l · y` over one row of right-hand sides.
#[inline(always)]
fn sub1(x: &mut [f64], l: f64, y: &[f64]) {
    for (x, y) in x.iter_mut().zip(y) {
        *x -= l * y;
    }
}

/// `x −= Σ l[t] · y[t]` for four rows at once: `x` is loaded and stored once instead of four
/// times (the update is bound by those loads, not by the multiply-adds).
#[inline(always)]
fn sub4(x: &mut [f64], l: [f64; 4], y: [&[f64]; 4]) {
    let n = x.len();
    let (y0, y1, y2, y3) = (&y[0][..n], &y[1][..n], &y[2][..n], &y[3][..n]);
    for j in 0..n {
        x[j] -= l[0] * y0[j] + l[1] * y1[j] + l[2] * y2[j] + l[3] * y3[j];
    }
}

/// One supernode: first column, width, the rows below its diagonal block and its values
/// (column-major, `(width + pattern.len()) × width`, the diagonal block on top).
struct Node<'a> {
    start: usize,
    width: usize,
    pattern: &'a [usize],
    values: &'a [f64],
}

/// A Cholesky factor as faer leaves it: supernodal, or simplicial (compressed columns, each
/// column's diagonal stored first), which reads as supernodes one column wide.
#[derive(Clone, Copy)]
pub enum Factor<'a> {
    /// Dense column-major blocks of consecutive columns.
    Supernodal(SupernodalLltRef<'a, usize, f64>),
    /// One column at a time.
    Simplicial {
        /// Column offsets.
        ptr: &'a [usize],
        /// Row of each value.
        rows: &'a [usize],
        /// The values.
        values: &'a [f64],
    },
}

impl<'a> Factor<'a> {
    fn count(self) -> usize {
        match self {
            Factor::Supernodal(l) => l.symbolic().n_supernodes(),
            Factor::Simplicial { ptr, .. } => ptr.len() - 1,
        }
    }

    fn node(self, s: usize) -> Node<'a> {
        match self {
            Factor::Supernodal(l) => {
                let ptr = l.symbolic().col_ptr_for_val();
                let sn = l.supernode(s);
                Node {
                    start: sn.start(),
                    width: sn.val().ncols(),
                    pattern: sn.pattern(),
                    values: &l.values()[ptr[s]..ptr[s + 1]],
                }
            }
            Factor::Simplicial { ptr, rows, values } => Node {
                start: s,
                width: 1,
                pattern: &rows[ptr[s] + 1..ptr[s + 1]],
                values: &values[ptr[s]..ptr[s + 1]],
            },
        }
    }
}

/// Solves `L Lᵀ X = B` in place for the factor `l`, `x` holding B row-major in the factor's
/// (permuted) numbering with `k` values a row.
pub fn solve_llt(l: Factor<'_>, x: &mut [f64], k: usize) {
    pulp::Arch::new().dispatch(Solve { l, x, k });
}

/// The solve as pulp dispatches it: `with_simd` is compiled once per instruction set and
/// called for the widest the CPU reports (checked at run time), and everything it calls is
/// inlined into it, so the updates' plain loops are vectorised 4 lanes wide with AVX2
/// instead of SSE2's 2. Multiplies and adds stay separate operations, so every machine
/// rounds alike.
struct Solve<'a, 'x> {
    l: Factor<'a>,
    x: &'x mut [f64],
    k: usize,
}

impl pulp::WithSimd for Solve<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Solve { l, x, k } = self;
        let count = l.count();
        for s in 0..count {
            forward(&l.node(s), x, k);
        }
        for s in (0..count).rev() {
            backward(&l.node(s), x, k);
        }
    }
}

/// `L y = b` for one supernode's columns, then their contribution to the rows below.
#[inline(always)]
fn forward(nd: &Node<'_>, x: &mut [f64], k: usize) {
    let (w, rows) = (nd.width, nd.width + nd.pattern.len());
    let col = |c: usize| &nd.values[c * rows..(c + 1) * rows];
    let (head, tail) = x.split_at_mut((nd.start + w) * k);
    let top = &mut head[nd.start * k..];
    for c in 0..w {
        let lc = col(c);
        let (done, later) = top.split_at_mut((c + 1) * k);
        let xc = &mut done[c * k..];
        let d = lc[c];
        xc.iter_mut().for_each(|v| *v /= d);
        for r in c + 1..w {
            sub1(&mut later[(r - c - 1) * k..(r - c) * k], lc[r], xc);
        }
    }
    let top = &*top;
    // Every pattern row lies below the diagonal block, so in `tail`.
    let base = nd.start + w;
    for (idx, &i) in nd.pattern.iter().enumerate() {
        let xi = &mut tail[(i - base) * k..(i - base + 1) * k];
        let at = |c: usize| nd.values[c * rows + w + idx];
        let mut c = 0;
        while c + 4 <= w {
            sub4(
                xi,
                [at(c), at(c + 1), at(c + 2), at(c + 3)],
                [
                    &top[c * k..],
                    &top[(c + 1) * k..],
                    &top[(c + 2) * k..],
                    &top[(c + 3) * k..],
                ],
            );
            c += 4;
        }
        for c in c..w {
            sub1(xi, at(c), &top[c * k..(c + 1) * k]);
        }
    }
}

/// `Lᵀ x = y` for one supernode's columns, the rows below already solved.
#[inline(always)]
fn backward(nd: &Node<'_>, x: &mut [f64], k: usize) {
    let (w, rows) = (nd.width, nd.width + nd.pattern.len());
    let col = |c: usize| &nd.values[c * rows..(c + 1) * rows];
    let (head, tail) = x.split_at_mut((nd.start + w) * k);
    let top = &mut head[nd.start * k..];
    let base = nd.start + w;
    let below = |idx: usize| {
        let i = nd.pattern[idx] - base;
        &tail[i * k..(i + 1) * k]
    };
    let p = nd.pattern.len();
    for c in 0..w {
        let lc = &col(c)[w..];
        let xc = &mut top[c * k..(c + 1) * k];
        let mut idx = 0;
        while idx + 4 <= p {
            sub4(
                xc,
                [lc[idx], lc[idx + 1], lc[idx + 2], lc[idx + 3]],
                [below(idx), below(idx + 1), below(idx + 2), below(idx + 3)],
            );
            idx += 4;
        }
        for idx in idx..p {
            sub1(xc, lc[idx], below(idx));
        }
    }
    for c in (0..w).rev() {
        let lc = col(c);
        let (upto, later) = top.split_at_mut((c + 1) * k);
        let xc = &mut upto[c * k..];
        for r in c + 1..w {
            sub1(xc, lc[r], &later[(r - c - 1) * k..(r - c) * k]);
        }
        let d = lc[c];
        xc.iter_mut().for_each(|v| *v /= d);
    }
}
