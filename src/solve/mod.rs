//! Constraints and the precomputed basis (paper eq. 4–6): handles `H`, fixed `F`,
//! `B[H,:] = I`, `B[F,:] = 0`, `B[U,:] = −Q_UU⁻¹ Q_UH`, from one sparse Cholesky
//! factorisation.
//!
//! The factorised matrix is `K`: `Q` with the rows and columns of every constrained vertex
//! replaced by the identity. `K` has the sparsity pattern of `Q` whatever `H` and `F` are, so
//! the symbolic analysis (AMD ordering, supernodal structure) is done once per surface and
//! reused for every handle set (greedy control-point refinement re-solves many).
//! The solution of `K x = b` with `b[U] = −Q[U,h_k]`, `b[h_k] = 1` is exactly column k of B.

#[cfg(feature = "encoder")]
pub mod select;

use crate::basis::Basis;
use crate::error::{Error, Result};
use crate::mesh::Surface;
use crate::mesh::operator::{Energy, SymSparse, energy_matrix};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{SymbolicCholesky, factorize_symbolic_cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, Par, Side};

/// Handles (control points, one column of B each, in this order) and fixed vertices, as
/// welded vertex indices.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Constraints {
    /// Control points; column k of B belongs to `handles[k]`.
    pub handles: Vec<u32>,
    /// Vertices held at zero displacement.
    pub fixed: Vec<u32>,
}

/// Role of each vertex under a set of constraints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Free,
    Handle(u32),
    Fixed,
}

impl Constraints {
    /// Checks the constraints against a surface and returns each vertex's role.
    ///
    /// # Errors
    /// [`Error::Constraint`] when there is no handle, an index is out of range, a handle is
    /// repeated or fixed, or a connected component has free vertices but no constrained one
    /// (its energy has a null space, so its displacement would be undetermined).
    pub(crate) fn roles(&self, surface: &Surface) -> Result<Vec<Role>> {
        let n = surface.vertex_count();
        if self.handles.is_empty() {
            return Err(Error::Constraint(
                "at least one control point is needed".into(),
            ));
        }
        let mut role = vec![Role::Free; n];
        for &f in &self.fixed {
            let r = role.get_mut(f as usize).ok_or_else(|| {
                Error::Constraint(format!("fixed vertex {f} is out of range ({n} vertices)"))
            })?;
            *r = Role::Fixed;
        }
        for (k, &h) in self.handles.iter().enumerate() {
            let r = role.get_mut(h as usize).ok_or_else(|| {
                Error::Constraint(format!(
                    "control point {k} (vertex {h}) is out of range ({n} vertices)"
                ))
            })?;
            match *r {
                Role::Fixed => {
                    return Err(Error::Constraint(format!(
                        "control point {k} (vertex {h}) is also a fixed vertex"
                    )));
                }
                Role::Handle(j) => {
                    return Err(Error::Constraint(format!(
                        "control points {j} and {k} are the same vertex {h}"
                    )));
                }
                Role::Free => *r = Role::Handle(k as u32),
            }
        }
        let (comp, count) = surface.components();
        let mut constrained = vec![false; count];
        let mut free_example = vec![u32::MAX; count];
        for v in 0..n {
            let c = comp[v] as usize;
            match role[v] {
                Role::Free => {
                    if free_example[c] == u32::MAX {
                        free_example[c] = v as u32;
                    }
                }
                _ => constrained[c] = true,
            }
        }
        for c in 0..count {
            if !constrained[c] && free_example[c] != u32::MAX {
                return Err(Error::Constraint(format!(
                    "connected component {c} (containing vertex {}) has no control point or fixed vertex",
                    free_example[c]
                )));
            }
        }
        Ok(role)
    }
}

/// The energy matrix of a surface with its symbolic Cholesky analysis, ready to produce
/// bases for any constraint set.
pub struct BasisSolver {
    q: SymSparse,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    symbolic: SymbolicCholesky<usize>,
}

/// Threads for the numeric factorisation and solves: below 50k vertices the work is too
/// small for two threads to beat their synchronisation (measured: 5k vertices / 47 points took
/// 36 ms on 2 threads, 19 ms on one).
fn parallelism(n: usize) -> Par {
    #[cfg(feature = "parallel")]
    if n >= 50_000 {
        return Par::rayon(0);
    }
    let _ = n;
    Par::Seq
}

/// Columns solved together; bounds the dense right-hand side to `n × 64` f64.
const RHS_BLOCK: usize = 256;

impl BasisSolver {
    /// Assembles `Q` for `surface` and runs the symbolic analysis.
    ///
    /// # Errors
    /// [`Error::Solver`] if the analysis fails (out of memory).
    pub fn new(surface: &Surface, energy: Energy) -> Result<BasisSolver> {
        let q = energy_matrix(surface, energy);
        Self::from_matrix(q)
    }

    /// Uses an already assembled symmetric energy matrix.
    ///
    /// # Errors
    /// [`Error::Solver`] if the analysis fails.
    pub fn from_matrix(q: SymSparse) -> Result<BasisSolver> {
        let col_ptr = q.ptr.clone();
        let row_idx: Vec<usize> = q.idx.iter().map(|&i| i as usize).collect();
        let sym = SymbolicSparseColMatRef::new_checked(q.n, q.n, &col_ptr, None, &row_idx);
        let symbolic =
            factorize_symbolic_cholesky(sym, Side::Lower, Default::default(), Default::default())
                .map_err(|e| Error::Solver(format!("symbolic analysis failed: {e:?}")))?;
        Ok(BasisSolver {
            q,
            col_ptr,
            row_idx,
            symbolic,
        })
    }

    /// Non-zeros of the Cholesky factor the symbolic analysis predicts (known before any
    /// numeric work, so a caller can refuse a factor beyond its memory budget).
    pub fn factor_values(&self) -> usize {
        self.symbolic.len_val()
    }

    /// The energy matrix `Q`.
    pub fn energy(&self) -> &SymSparse {
        &self.q
    }

    /// Builds `B` (n × m) for the given constraints.
    ///
    /// Solved through `Q_UU` alone ([`ConstrainedSolver`], the decoder's procedure) rather
    /// than through the shared analysis: on ICT-FaceKit its factor has 1.6 M values instead
    /// of 2.4 M, and the solves, which dominate, outweigh the one new symbolic analysis per
    /// constraint set (about 0.04 s).
    ///
    /// # Errors
    /// [`Error::Constraint`] for invalid constraints (see [`Constraints`]),
    /// [`Error::Solver`] if `Q_UU` is not positive definite.
    pub fn basis(&self, surface: &Surface, c: &Constraints) -> Result<Basis> {
        ConstrainedSolver::with_matrix(surface, self.q.clone(), c)?.basis()
    }

    /// `B · P` for `cols` parameter columns without forming `B`: each column is one solve
    /// `Q_UU x_U = −Q_UH p` (with `x_H = p`, `x_F = 0`), so a decoder that needs 3·K target
    /// displacements pays 3·K solves whatever m is. `p` holds column c's m values at
    /// `p[c·m .. (c+1)·m]`; the result is n × cols, row-major.
    ///
    /// # Errors
    /// As [`BasisSolver::basis`], and [`Error::InvalidArgument`] for a wrong `p` length.
    pub fn apply(
        &self,
        surface: &Surface,
        c: &Constraints,
        p: &[f64],
        cols: usize,
    ) -> Result<Vec<f64>> {
        let role = c.roles(surface)?;
        let n = self.q.n;
        let m = c.handles.len();
        if p.len() != m * cols {
            return Err(Error::InvalidArgument(format!(
                "{} parameter values for {cols} columns of {m}",
                p.len()
            )));
        }
        let mut out = vec![0.0f64; n * cols];
        self.solve_blocks(
            &role,
            cols,
            |start, nb, rhs| {
                for jc in 0..nb {
                    let pc = &p[(start + jc) * m..(start + jc + 1) * m];
                    for (k, &pk) in pc.iter().enumerate() {
                        let h = c.handles[k] as usize;
                        if pk != 0.0 {
                            let (ci, vi) = self.q.row(h);
                            for (&i, &v) in ci.iter().zip(vi) {
                                if role[i as usize] == Role::Free {
                                    rhs[(i as usize, jc)] -= v * pk;
                                }
                            }
                        }
                        rhs[(h, jc)] = pk;
                    }
                }
            },
            |start, nb, rhs| {
                for i in 0..n {
                    for jc in 0..nb {
                        out[i * cols + start + jc] = match role[i] {
                            Role::Free => rhs[(i, jc)],
                            Role::Handle(k) => p[(start + jc) * m + k as usize],
                            Role::Fixed => 0.0,
                        };
                    }
                }
            },
        )?;
        Ok(out)
    }

    /// Factorises `K` (Q on free × free, identity on constrained rows and columns) once and
    /// solves `total` right-hand sides in blocks: `fill` writes a block, `take` reads its
    /// solution.
    fn solve_blocks(
        &self,
        role: &[Role],
        total: usize,
        fill: impl Fn(usize, usize, &mut Mat<f64>) + Sync,
        take: impl FnMut(usize, usize, &Mat<f64>),
    ) -> Result<()> {
        let n = self.q.n;
        if role.len() != n {
            return Err(Error::InvalidArgument(format!(
                "surface has {} vertices, the solver was built for {n}",
                role.len()
            )));
        }
        let mut kval = self.q.val.clone();
        for i in 0..n {
            for p in self.q.ptr[i]..self.q.ptr[i + 1] {
                let j = self.q.idx[p] as usize;
                if role[i] != Role::Free || role[j] != Role::Free {
                    kval[p] = if i == j { 1.0 } else { 0.0 };
                }
            }
        }
        factor_and_solve(
            &self.symbolic,
            (&self.col_ptr, &self.row_idx, &kval),
            parallelism(n),
            total,
            fill,
            take,
        )
    }
}

/// The decoder's solver for one constraint set: only `Q_UU` (free × free) is analysed and
/// factorised, so fixed vertices and handles add neither rows nor fill. The solution is that
/// of [`BasisSolver`] (K's identity rows and columns decouple from the free block), to
/// rounding; a decoder knows its constraints at open and needs no symbolic analysis shared
/// across handle sets. On ICT-FaceKit (26,511 vertices, 6,954 fixed, 512 handles) the factor
/// has 1.2 M values instead of 2.4 M.
pub struct ConstrainedSolver {
    q: SymSparse,
    role: Vec<Role>,
    /// Free index of each vertex (`u32::MAX` when constrained).
    free: Vec<u32>,
    handles: Vec<u32>,
    uu_ptr: Vec<usize>,
    uu_idx: Vec<usize>,
    uu_val: Vec<f64>,
    symbolic: SymbolicCholesky<usize>,
}

impl ConstrainedSolver {
    /// Assembles `Q` for `surface`, checks the constraints and analyses `Q_UU`.
    ///
    /// # Errors
    /// As [`Constraints`]' checks; [`Error::Solver`] if the analysis fails.
    pub fn new(surface: &Surface, energy: Energy, c: &Constraints) -> Result<ConstrainedSolver> {
        Self::with_matrix(surface, energy_matrix(surface, energy), c)
    }

    /// [`ConstrainedSolver::new`] with `Q` already assembled for `surface`.
    fn with_matrix(surface: &Surface, q: SymSparse, c: &Constraints) -> Result<ConstrainedSolver> {
        let role = c.roles(surface)?;
        let mut free = vec![u32::MAX; q.n];
        let mut nu = 0u32;
        for (i, r) in role.iter().enumerate() {
            if *r == Role::Free {
                free[i] = nu;
                nu += 1;
            }
        }
        // Rows of Q restricted to free columns keep their sorted order.
        let mut uu_ptr = Vec::with_capacity(nu as usize + 1);
        let (mut uu_idx, mut uu_val) = (Vec::new(), Vec::new());
        uu_ptr.push(0);
        for i in (0..q.n).filter(|&i| role[i] == Role::Free) {
            let (ci, vi) = q.row(i);
            for (&j, &v) in ci.iter().zip(vi) {
                let fj = free[j as usize];
                if fj != u32::MAX {
                    uu_idx.push(fj as usize);
                    uu_val.push(v);
                }
            }
            uu_ptr.push(uu_idx.len());
        }
        let nu = nu as usize;
        let sym = SymbolicSparseColMatRef::new_checked(nu, nu, &uu_ptr, None, &uu_idx);
        let symbolic =
            factorize_symbolic_cholesky(sym, Side::Lower, Default::default(), Default::default())
                .map_err(|e| Error::Solver(format!("symbolic analysis failed: {e:?}")))?;
        Ok(ConstrainedSolver {
            q,
            role,
            free,
            handles: c.handles.clone(),
            uu_ptr,
            uu_idx,
            uu_val,
            symbolic,
        })
    }

    /// Non-zeros of the Cholesky factor (known before any numeric work).
    pub fn factor_values(&self) -> usize {
        self.symbolic.len_val()
    }

    /// `B · P` for `cols` parameter columns (as [`BasisSolver::apply`]): n × cols, row-major.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a wrong `p` length; [`Error::Solver`] if `Q_UU` is not
    /// positive definite.
    pub fn apply(&self, p: &[f64], cols: usize) -> Result<Vec<f64>> {
        let mut out = vec![0.0f64; self.q.n * cols];
        self.apply_each(p, cols, |i, c, x| out[i * cols + c] = x)?;
        Ok(out)
    }

    /// [`ConstrainedSolver::apply`], handing each value `(B P)[i, c]` to `put(i, c, value)`
    /// as its block of columns is solved, so a caller lays the product out as it needs
    /// (the decoder writes its targets target-major, residual added, in one pass).
    ///
    /// # Errors
    /// As [`ConstrainedSolver::apply`].
    pub fn apply_each(
        &self,
        p: &[f64],
        cols: usize,
        mut put: impl FnMut(usize, usize, f64),
    ) -> Result<()> {
        let m = self.handles.len();
        if p.len() != m * cols {
            return Err(Error::InvalidArgument(format!(
                "{} parameter values for {cols} columns of {m}",
                p.len()
            )));
        }
        let n = self.q.n;
        self.solve_blocks(
            cols,
            |start, nb, rhs| {
                for jc in 0..nb {
                    let pc = &p[(start + jc) * m..(start + jc + 1) * m];
                    for (k, &pk) in pc.iter().enumerate() {
                        if pk != 0.0 {
                            self.subtract_column(self.handles[k] as usize, pk, jc, rhs);
                        }
                    }
                }
            },
            |start, nb, rhs| {
                // Column by column: the solution is column-major, and the decoder's targets
                // take a column as one strided run (vertex-major order scattered every value
                // over the block's targets: 12 % of an open's cycles).
                for jc in 0..nb {
                    let col = rhs.col(jc);
                    let pc = &p[(start + jc) * m..(start + jc + 1) * m];
                    for i in 0..n {
                        let x = match self.role[i] {
                            Role::Free => col[self.free[i] as usize],
                            Role::Handle(k) => pc[k as usize],
                            Role::Fixed => 0.0,
                        };
                        put(i, start + jc, x);
                    }
                }
            },
        )
    }

    /// The basis `B` (n × m), column k the response to a unit displacement of handle k.
    ///
    /// # Errors
    /// As [`ConstrainedSolver::apply`].
    pub fn basis(&self) -> Result<Basis> {
        let (n, m) = (self.q.n, self.handles.len());
        let mut out = vec![0.0f64; n * m];
        self.solve_blocks(
            m,
            |start, nb, rhs| {
                for jc in 0..nb {
                    self.subtract_column(self.handles[start + jc] as usize, 1.0, jc, rhs);
                }
            },
            |start, nb, rhs| {
                for i in 0..n {
                    let row = &mut out[i * m + start..i * m + start + nb];
                    for (jc, x) in row.iter_mut().enumerate() {
                        *x = match self.role[i] {
                            Role::Free => rhs[(self.free[i] as usize, jc)],
                            Role::Handle(k) => f64::from(k as usize == start + jc),
                            Role::Fixed => 0.0,
                        };
                    }
                }
            },
        )?;
        Ok(Basis::from_row_major(n, m, out))
    }

    /// `rhs[:, jc] −= Q[U, h] · x`: handle h displaced by x pushes on its free neighbours.
    fn subtract_column(&self, h: usize, x: f64, jc: usize, rhs: &mut Mat<f64>) {
        let (ci, vi) = self.q.row(h);
        for (&i, &v) in ci.iter().zip(vi) {
            let fi = self.free[i as usize];
            if fi != u32::MAX {
                rhs[(fi as usize, jc)] -= v * x;
            }
        }
    }

    /// Factorises `Q_UU` once and solves `total` right-hand sides in blocks: `fill` writes a
    /// block, `take` reads its solution (in block order). With the `parallel` feature the
    /// blocks are spread over the machine's cores (each block's solve is independent).
    fn solve_blocks(
        &self,
        total: usize,
        fill: impl Fn(usize, usize, &mut Mat<f64>) + Sync,
        take: impl FnMut(usize, usize, &Mat<f64>),
    ) -> Result<()> {
        factor_and_solve(
            &self.symbolic,
            (&self.uu_ptr, &self.uu_idx, &self.uu_val),
            parallelism(self.q.n),
            total,
            fill,
            take,
        )
    }
}

/// Factorises the matrix `pattern` (compressed columns, both triangles) under `symbolic` and
/// solves `total` right-hand sides in blocks: `fill` writes a block, `take` reads its
/// solution, in block order. With the `parallel` feature the blocks are spread over the
/// machine's cores (each block's solve is independent).
fn factor_and_solve(
    symbolic: &SymbolicCholesky<usize>,
    pattern: (&[usize], &[usize], &[f64]),
    par: Par,
    total: usize,
    fill: impl Fn(usize, usize, &mut Mat<f64>) + Sync,
    mut take: impl FnMut(usize, usize, &Mat<f64>),
) -> Result<()> {
    let (ptr, idx, val) = pattern;
    let nu = ptr.len() - 1;
    let sym = SymbolicSparseColMatRef::new_checked(nu, nu, ptr, None, idx);
    let k = SparseColMatRef::new(sym, val);
    let mut lval = vec![0.0f64; symbolic.len_val()];
    let req = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
    let mut buf = MemBuffer::try_new(req)
        .map_err(|_| Error::Solver("out of memory for the factorisation".into()))?;
    let llt = symbolic
        .factorize_numeric_llt(
            &mut lval,
            k,
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|e| Error::Solver(format!("Q_UU is not positive definite: {e:?}")))?;
    let threads = solve_threads(total);
    let block = RHS_BLOCK.min(total.div_ceil(threads).max(1));
    let blocks: Vec<(usize, usize)> = (0..total)
        .step_by(block)
        .map(|s| (s, block.min(total - s)))
        .collect();
    // One block, solved with its own scratch.
    let solve = |start: usize, cols: usize| -> Result<Mat<f64>> {
        let sreq = symbolic.solve_in_place_scratch::<f64>(cols, Par::Seq);
        let mut sbuf = MemBuffer::try_new(sreq)
            .map_err(|_| Error::Solver("out of memory for the solves".into()))?;
        let mut rhs = Mat::<f64>::zeros(nu, cols);
        fill(start, cols, &mut rhs);
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(&mut sbuf));
        Ok(rhs)
    };
    // Rounds of one block per thread: at most `threads` blocks are held at once.
    for round in blocks.chunks(threads) {
        let solved: Vec<Result<Mat<f64>>> = if round.len() > 1 {
            std::thread::scope(|sc| {
                let hs: Vec<_> = round
                    .iter()
                    .map(|&(start, cols)| sc.spawn(move || solve(start, cols)))
                    .collect();
                hs.into_iter()
                    .map(|h| {
                        h.join()
                            .map_err(|_| Error::Solver("a solver thread panicked".into()))?
                    })
                    .collect()
            })
        } else {
            round.iter().map(|&(s, c)| solve(s, c)).collect()
        };
        for (&(start, cols), rhs) in round.iter().zip(solved) {
            take(start, cols, &rhs?);
        }
    }
    Ok(())
}

/// Threads for `total` independent right-hand sides: with the `parallel` feature, the cores
/// (at most 8) when there are enough columns to share; otherwise one.
fn solve_threads(total: usize) -> usize {
    #[cfg(feature = "parallel")]
    if total >= 32 {
        return std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(8);
    }
    let _ = total;
    1
}

/// Convenience: assemble, analyse and solve once.
///
/// # Errors
/// As [`BasisSolver::new`] and [`BasisSolver::basis`].
pub fn build_basis(surface: &Surface, energy: Energy, c: &Constraints) -> Result<Basis> {
    BasisSolver::new(surface, energy)?.basis(surface, c)
}
