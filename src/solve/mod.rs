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
use faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef;
use faer::sparse::linalg::cholesky::{
    SymbolicCholesky, SymbolicCholeskyRaw, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Par, Side};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use triangular::Factor;
use triangular::Rhs;

mod triangular;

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

/// Columns solved together; bounds the dense right-hand side to `n × 256` f64.
const RHS_BLOCK: usize = 256;

/// Vertices a tile of [`ConstrainedSolver::add_targets`]'s output: the solution's rows one
/// tile at a time, every target of a block taking its columns from them.
const TAKE_TILE: usize = 64;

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
        let symbolic = analyse(sym)?;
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
        self.constrained(surface, c)?.basis()
    }

    /// The decoder's solver for one constraint set (as [`BasisSolver::basis`] builds it),
    /// kept for further solves with the same `Q_UU` ([`ConstrainedSolver::green`]).
    ///
    /// # Errors
    /// As [`BasisSolver::basis`] (the factorisation's own at each solve).
    pub(crate) fn constrained(
        &self,
        surface: &Surface,
        c: &Constraints,
    ) -> Result<ConstrainedSolver> {
        ConstrainedSolver::with_matrix(surface, self.q.clone(), c)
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
        check_columns(p, m, cols)?;
        let out = Mutex::new(vec![0.0f64; n * cols]);
        self.solve_blocks(
            &role,
            cols,
            |start, nb, rhs| {
                let mut ph = vec![0.0f64; nb];
                for (k, &h) in c.handles.iter().enumerate() {
                    let h = h as usize;
                    for (jc, x) in ph.iter_mut().enumerate() {
                        *x = p[(start + jc) * m + k];
                    }
                    let (ci, vi) = self.q.row(h);
                    for (&i, &v) in ci.iter().zip(vi) {
                        if role[i as usize] == Role::Free {
                            for (r, x) in rhs.row_mut(i as usize).iter_mut().zip(&ph) {
                                *r -= v * x;
                            }
                        }
                    }
                    rhs.row_mut(h).copy_from_slice(&ph);
                }
            },
            |start, nb, rhs| {
                let mut out = lock(&out);
                for i in 0..n {
                    let row = &mut out[i * cols + start..i * cols + start + nb];
                    match role[i] {
                        Role::Free => row.copy_from_slice(rhs.row(i)),
                        Role::Handle(k) => {
                            for (jc, x) in row.iter_mut().enumerate() {
                                *x = p[(start + jc) * m + k as usize];
                            }
                        }
                        Role::Fixed => row.fill(0.0),
                    }
                }
            },
        )?;
        Ok(out.into_inner().unwrap_or_else(|e| e.into_inner()))
    }

    /// Factorises `K` (Q on free × free, identity on constrained rows and columns) once and
    /// solves `total` right-hand sides in blocks: `fill` writes a block, `take` reads its
    /// solution.
    fn solve_blocks(
        &self,
        role: &[Role],
        total: usize,
        fill: impl Fn(usize, usize, &mut Rhs<'_>) + Sync,
        take: impl Fn(usize, usize, &Rhs<'_>) + Sync,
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
            (total, 1),
            fill,
            take,
            || (),
        )
        .0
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
        // The lower triangle of Q_UU, column by column: row i of the symmetric Q restricted
        // to free columns j ≥ i, in its sorted order (free numbers follow vertex order). The
        // factorisation reads only this triangle, and the ordering's symmetrisation and the
        // permutation take half the entries they would from both.
        let mut uu_ptr = Vec::with_capacity(nu as usize + 1);
        let cap = q.val.len() / 2 + nu as usize;
        let (mut uu_idx, mut uu_val) = (Vec::with_capacity(cap), Vec::with_capacity(cap));
        uu_ptr.push(0);
        for i in (0..q.n).filter(|&i| role[i] == Role::Free) {
            let (ci, vi) = q.row(i);
            for (&j, &v) in ci.iter().zip(vi) {
                let fj = free[j as usize];
                if fj != u32::MAX && j as usize >= i {
                    uu_idx.push(fj as usize);
                    uu_val.push(v);
                }
            }
            uu_ptr.push(uu_idx.len());
        }
        let nu = nu as usize;
        let sym = SymbolicSparseColMatRef::new_checked(nu, nu, &uu_ptr, None, &uu_idx);
        let symbolic = analyse(sym)?;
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
        let (n, m) = (self.q.n, self.handles.len());
        check_columns(p, m, cols)?;
        let out = Mutex::new(vec![0.0f64; n * cols]);
        self.solve_blocks(
            cols,
            1,
            |start, nb, rhs| self.fill_displaced(p, start, nb, rhs),
            |start, nb, rhs| {
                self.write_rows(&out, (cols, start, nb), rhs, |k, c| p[c * m + k]);
            },
        )?;
        Ok(out.into_inner().unwrap_or_else(|e| e.into_inner()))
    }

    /// Adds the 3·K columns of `B · P` that are K targets' displacements (column `3j + a` is
    /// axis `a` of target `j`) into `slabs`, K targets of n × 3. `beside` runs on one of the
    /// solving threads first (with the `threads` feature a thread of its own, beside the
    /// factorisation; otherwise after the solves); others may add into the same slabs
    /// meanwhile (the decoder adds the residual as it decodes RESI). Each value is a sum of
    /// two terms whichever comes first, so the order does not change it. `beside`'s result
    /// comes back whatever became of the solves.
    ///
    /// # Errors
    /// As [`ConstrainedSolver::apply`], and [`Error::InvalidArgument`] if `slabs` does not
    /// hold K targets of this surface's n vertices.
    pub fn add_targets<R: Send>(
        &self,
        p: &[f64],
        k: usize,
        slabs: &Slabs<'_>,
        beside: impl FnOnce() -> R + Send,
    ) -> (Result<()>, R) {
        let (n, m) = (self.q.n, self.handles.len());
        if let Err(e) = check_columns(p, m, 3 * k) {
            return (Err(e), beside());
        }
        if (slabs.slabs.len(), slabs.n) != (k, n) {
            let e = Error::InvalidArgument(format!(
                "{} targets of {} vertices to add {k} targets of {n} into",
                slabs.slabs.len(),
                slabs.n
            ));
            return (Err(e), beside());
        }
        factor_and_solve(
            &self.symbolic,
            (&self.uu_ptr, &self.uu_idx, &self.uu_val),
            parallelism(n),
            (3 * k, 3),
            |start, nb, rhs| self.fill_displaced(p, start, nb, rhs),
            |start, nb, rhs| {
                // In tiles of vertices, so the tile's rows of the solution stay in cache while
                // every target of the block takes its three columns from them; a target's lock
                // is held for one tile, so `beside` never waits long for it.
                for (tile, first) in (0..n).step_by(TAKE_TILE).enumerate() {
                    let last = (first + TAKE_TILE).min(n);
                    for g in 0..nb / 3 {
                        let (j, c) = (start / 3 + g, start + 3 * g);
                        let value = |i: usize| match self.role[i] {
                            Role::Free => {
                                let row = &rhs.row(self.free[i] as usize)[3 * g..3 * g + 3];
                                [row[0], row[1], row[2]]
                            }
                            Role::Handle(h) => {
                                let at = |a: usize| p[(c + a) * m + h as usize];
                                [at(0), at(1), at(2)]
                            }
                            Role::Fixed => [0.0; 3],
                        };
                        lock(&slabs.slabs[j]).add_tile(tile, first..last, value);
                    }
                }
            },
            beside,
        )
    }

    /// Right-hand sides of parameter columns `start .. start + nb`: `−Q_UH p`, handle by
    /// handle, each handle's neighbours' rows updated for all the block's columns at once
    /// (column by column, the rows' scattered writes cost more than the solve's setup).
    fn fill_displaced(&self, p: &[f64], start: usize, nb: usize, rhs: &mut Rhs<'_>) {
        let m = self.handles.len();
        let mut ph = vec![0.0f64; nb];
        for (k, &h) in self.handles.iter().enumerate() {
            let mut any = false;
            for (jc, x) in ph.iter_mut().enumerate() {
                *x = p[(start + jc) * m + k];
                any |= *x != 0.0;
            }
            if any {
                self.subtract_row(h as usize, &ph, rhs);
            }
        }
    }

    /// The basis `B` (n × m), column k the response to a unit displacement of handle k.
    ///
    /// # Errors
    /// As [`ConstrainedSolver::apply`].
    pub fn basis(&self) -> Result<Basis> {
        let (n, m) = (self.q.n, self.handles.len());
        let out = Mutex::new(vec![0.0f64; n * m]);
        self.solve_blocks(
            m,
            1,
            |start, nb, rhs| {
                let mut ph = vec![0.0f64; nb];
                for jc in 0..nb {
                    ph[jc] = 1.0;
                    self.subtract_row(self.handles[start + jc] as usize, &ph, rhs);
                    ph[jc] = 0.0;
                }
            },
            |start, nb, rhs| {
                self.write_rows(&out, (m, start, nb), rhs, |k, c| f64::from(k == c));
            },
        )?;
        let out = out.into_inner().unwrap_or_else(|e| e.into_inner());
        Ok(Basis::from_row_major(n, m, out))
    }

    /// Green's functions of `Q_UU` at free vertices: column j (of an n × |vertices| matrix)
    /// solves `Q_UU x = e_v` for v = `vertices[j]`, divided by its value at
    /// v (1 there, 0 at every handle and fixed vertex). Together with B's columns they span
    /// the basis of the handle set grown by `vertices`: that basis' functions satisfy
    /// `(Q x)_i = 0` on the remaining free vertices, as B's and these do, and the dimensions
    /// agree. So a greedy selection can fit against a grown set with one solve a new point,
    /// against the set's size in solves for its basis.
    ///
    /// # Errors
    /// [`Error::Constraint`] for a vertex that is not free; [`Error::Solver`] if `Q_UU` is
    /// not positive definite.
    #[cfg(feature = "encoder")]
    pub(crate) fn green(&self, vertices: &[u32]) -> Result<Basis> {
        let (n, k) = (self.q.n, vertices.len());
        let mut at = Vec::with_capacity(k);
        for &v in vertices {
            match self.free.get(v as usize) {
                Some(&f) if f != u32::MAX => at.push(f as usize),
                _ => {
                    return Err(Error::Constraint(format!(
                        "vertex {v} is not free under this constraint set"
                    )));
                }
            }
        }
        let out = Mutex::new(vec![0.0f64; n * k]);
        self.solve_blocks(
            k,
            1,
            |start, nb, rhs| {
                for (jc, &f) in at[start..start + nb].iter().enumerate() {
                    rhs.row_mut(f)[jc] = 1.0;
                }
            },
            |start, nb, rhs| self.write_rows(&out, (k, start, nb), rhs, |_, _| 0.0),
        )?;
        let mut out = out.into_inner().unwrap_or_else(|e| e.into_inner());
        // Q_UU is positive definite, so each function's value at its own vertex is positive.
        let peak: Vec<f64> = vertices
            .iter()
            .enumerate()
            .map(|(j, &v)| out[v as usize * k + j])
            .collect();
        for row in out.chunks_exact_mut(k.max(1)) {
            for (x, &p) in row.iter_mut().zip(&peak) {
                *x /= p;
            }
        }
        Ok(Basis::from_row_major(n, k, out))
    }

    /// Columns `start .. start + nb` of a row-major n × `width` output from a solved block:
    /// free rows from the solution, handle k's row `handle(k, column)`, fixed rows 0.
    fn write_rows(
        &self,
        out: &Mutex<Vec<f64>>,
        (width, start, nb): (usize, usize, usize),
        rhs: &Rhs<'_>,
        handle: impl Fn(usize, usize) -> f64,
    ) {
        let mut out = lock(out);
        for i in 0..self.q.n {
            let row = &mut out[i * width + start..i * width + start + nb];
            match self.role[i] {
                Role::Free => row.copy_from_slice(rhs.row(self.free[i] as usize)),
                Role::Handle(k) => {
                    for (jc, x) in row.iter_mut().enumerate() {
                        *x = handle(k as usize, start + jc);
                    }
                }
                Role::Fixed => row.fill(0.0),
            }
        }
    }

    /// `rhs[i, :] −= Q[i, h] · x` for h's free neighbours i: handle h displaced by `x` (one
    /// value a column of the block) pushes on them.
    fn subtract_row(&self, h: usize, x: &[f64], rhs: &mut Rhs<'_>) {
        let (ci, vi) = self.q.row(h);
        for (&i, &v) in ci.iter().zip(vi) {
            let fi = self.free[i as usize];
            if fi != u32::MAX {
                for (r, x) in rhs.row_mut(fi as usize).iter_mut().zip(x) {
                    *r -= v * x;
                }
            }
        }
    }

    /// Factorises `Q_UU` once and solves `total` right-hand sides in blocks: `fill` writes a
    /// block, `take` reads its solution (in block order). With the `threads` feature the
    /// blocks are spread over the machine's cores (each block's solve is independent).
    fn solve_blocks(
        &self,
        total: usize,
        align: usize,
        fill: impl Fn(usize, usize, &mut Rhs<'_>) + Sync,
        take: impl Fn(usize, usize, &Rhs<'_>) + Sync,
    ) -> Result<()> {
        factor_and_solve(
            &self.symbolic,
            (&self.uu_ptr, &self.uu_idx, &self.uu_val),
            parallelism(self.q.n),
            (total, align),
            fill,
            take,
            || (),
        )
        .0
    }
}

/// A target-major output (K × n × 3) that several threads add into: one lock a target, each
/// held only while one writer adds a tile of vertices or a column.
pub struct Slabs<'a> {
    slabs: Vec<Mutex<Slab<'a>>>,
    n: usize,
}

/// One target's n × 3 values and which of its tiles of [`TAKE_TILE`] vertices have been
/// written. The first writer of a tile stores instead of adding: the buffer is fresh (zero
/// pages), and a read before the first write costs a second page fault per page.
struct Slab<'a> {
    values: &'a mut [f64],
    written: Vec<bool>,
}

impl<'a> Slabs<'a> {
    /// `t` (target-major, n × 3 values a target) as slabs of n vertices: `t.len() / (3n)`
    /// whole targets; a shorter tail is not one. `t`'s contents are discarded: each value
    /// becomes the sum of what is added to it, the first add storing (so a fresh buffer's
    /// pages are never read before they are written). [`ConstrainedSolver::add_targets`]
    /// writes every value of every target.
    pub fn new(t: &'a mut [f64], n: usize) -> Self {
        let tiles = n.div_ceil(TAKE_TILE);
        let slabs = t
            .chunks_exact_mut((n * 3).max(1))
            .map(|values| {
                Mutex::new(Slab {
                    values,
                    written: vec![false; tiles],
                })
            })
            .collect();
        Slabs { slabs, n }
    }

    /// Adds `value(i)` to vertex i's three values in target j (nothing for a j out of range).
    pub fn add(&self, j: usize, value: impl Fn(usize) -> [f64; 3]) {
        if let Some(m) = self.slabs.get(j) {
            let mut slab = lock(m);
            for tile in 0..slab.written.len() {
                let first = tile * TAKE_TILE;
                slab.add_tile(tile, first..(first + TAKE_TILE).min(self.n), &value);
            }
        }
    }
}

impl Slab<'_> {
    /// Adds `value(i)` to the values of each vertex i of `tile` (the vertices `range`), or
    /// stores it there if the tile was never written.
    #[inline]
    fn add_tile(
        &mut self,
        tile: usize,
        range: std::ops::Range<usize>,
        value: impl Fn(usize) -> [f64; 3],
    ) {
        let add = std::mem::replace(&mut self.written[tile], true);
        for i in range {
            let (v, x) = (value(i), &mut self.values[3 * i..3 * i + 3]);
            if add {
                x[0] += v[0];
                x[1] += v[1];
                x[2] += v[2];
            } else {
                x.copy_from_slice(&v);
            }
        }
    }
}

/// The symbolic analysis of a lower-triangle pattern: AMD ordering, then faer's choice of a
/// supernodal or simplicial factor (the solves read either).
fn analyse(sym: SymbolicSparseColMatRef<'_, usize>) -> Result<SymbolicCholesky<usize>> {
    factorize_symbolic_cholesky(sym, Side::Lower, Default::default(), Default::default())
        .map_err(|e| Error::Solver(format!("symbolic analysis failed: {e:?}")))
}

/// Blocks of right-hand sides per solving thread. Each block streams the factor through the
/// cache twice, so fewer are cheaper; a thread that joins late (the decoder's, once it has
/// decoded RESI) takes whatever block is left. On ICT-FaceKit's open 1 measured 0.22 s
/// against 0.23 s for 3 and 0.25 s for 6 (best of 7 fresh processes each).
const BLOCKS_PER_THREAD: usize = 1;

/// Factorises the matrix `pattern` (compressed columns; only its lower triangle is read)
/// under `symbolic` and solves `total` right-hand sides in blocks of a multiple of `align`
/// columns: `fill` writes a block, `take` reads its solution (rows in the matrix's numbering
/// for both), each block
/// filled, solved and taken by one thread. With the `threads` feature the blocks are shared
/// by the machine's cores (at most 8); one of the threads first runs `helper_first`, so work
/// that the solves do not need can run beside the factorisation, and its result is returned
/// whatever became of the solves.
fn factor_and_solve<R: Send>(
    symbolic: &SymbolicCholesky<usize>,
    pattern: (&[usize], &[usize], &[f64]),
    par: Par,
    (total, align): (usize, usize),
    fill: impl Fn(usize, usize, &mut Rhs<'_>) + Sync,
    take: impl Fn(usize, usize, &Rhs<'_>) + Sync,
    helper_first: impl FnOnce() -> R + Send,
) -> (Result<()>, R) {
    let lval = match factorize(symbolic, pattern, par) {
        Ok(v) => v,
        Err(e) => return (Err(e), helper_first()),
    };
    let llt = match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => Factor::Supernodal(SupernodalLltRef::new(sn, &lval)),
        SymbolicCholeskyRaw::Simplicial(sm) => Factor::Simplicial {
            ptr: sm.col_ptr(),
            rows: sm.row_idx(),
            values: &lval,
        },
    };
    let nu = pattern.0.len() - 1;
    // AMD's permutation: matrix row r is factor row inv[r].
    let inv: Vec<usize> = match symbolic.perm() {
        Some(p) => p.arrays().1.to_vec(),
        None => (0..nu).collect(),
    };
    let threads = solve_threads(total);
    let align = align.max(1);
    let block = RHS_BLOCK
        .min(total.div_ceil(threads * BLOCKS_PER_THREAD).max(1))
        .next_multiple_of(align);
    let count = total.div_ceil(block);
    let next = AtomicUsize::new(0);
    // A thread's loop over the blocks left, in one buffer (a fresh one a block paid its
    // page faults again: 13 ms for ICT-FaceKit's 83 columns).
    let work = || {
        let mut rhs = Rhs::zeros(&inv, block);
        loop {
            let b = next.fetch_add(1, Ordering::Relaxed);
            if b >= count {
                break;
            }
            let (start, cols) = (b * block, block.min(total - b * block));
            rhs.reset(cols);
            fill(start, cols, &mut rhs);
            triangular::solve_llt(llt, rhs.factor_rows(), cols);
            take(start, cols, &rhs);
        }
    };
    if threads == 1 {
        work();
        return (Ok(()), helper_first());
    }
    std::thread::scope(|sc| {
        let helper = sc.spawn(|| {
            let r = helper_first();
            // The solves' panic (a bug) is an error like the other threads'; `helper_first`'s
            // own is the caller's, as it would be without threads.
            let solved = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work));
            (r, solved.is_ok())
        });
        let others: Vec<_> = (2..threads).map(|_| sc.spawn(work)).collect();
        work();
        let panicked = || Error::Solver("a solver thread panicked".into());
        let solved = others
            .into_iter()
            .try_for_each(|h| h.join().map_err(|_| panicked()));
        match helper.join() {
            Ok((r, true)) => (solved, r),
            Ok((r, false)) => (Err(panicked()), r),
            Err(p) => std::panic::resume_unwind(p),
        }
    })
}

/// The numeric Cholesky factorisation: the factor's values under `symbolic`.
fn factorize(
    symbolic: &SymbolicCholesky<usize>,
    (ptr, idx, val): (&[usize], &[usize], &[f64]),
    par: Par,
) -> Result<Vec<f64>> {
    let nu = ptr.len() - 1;
    let sym = SymbolicSparseColMatRef::new_checked(nu, nu, ptr, None, idx);
    let k = SparseColMatRef::new(sym, val);
    let mut lval = vec![0.0f64; symbolic.len_val()];
    let req = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
    let mut buf = MemBuffer::try_new(req)
        .map_err(|_| Error::Solver("out of memory for the factorisation".into()))?;
    symbolic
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
    Ok(lval)
}

/// `p` must hold `cols` columns of `m` parameter values.
fn check_columns(p: &[f64], m: usize, cols: usize) -> Result<()> {
    if p.len() != m * cols {
        return Err(Error::InvalidArgument(format!(
            "{} parameter values for {cols} columns of {m}",
            p.len()
        )));
    }
    Ok(())
}

/// A poisoned lock's data is still whole here: each writer fills its own rows or slab.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Threads for `total` independent right-hand sides: with the `threads` feature, the cores
/// (at most 8) when there are enough columns to share; otherwise one.
fn solve_threads(total: usize) -> usize {
    #[cfg(feature = "threads")]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::operator::MassKind;

    /// A bumpy `k × k` grid, so the energy's rows differ and the factor has wide supernodes.
    pub(super) fn grid(k: u32) -> Surface {
        let mut positions = Vec::new();
        for r in 0..k {
            for c in 0..k {
                let (x, y) = (f64::from(c), f64::from(r));
                positions.push([x, y, 0.3 * (0.7 * x).sin() * (0.4 * y).cos()]);
            }
        }
        let triangles = crate::mesh::grid_triangles(k);
        let n = positions.len() as u32;
        Surface {
            positions,
            triangles,
            file_to_welded: (0..n).collect(),
            welded_to_file: (0..n).collect(),
            warnings: Vec::new(),
        }
    }

    #[test]
    fn solves_satisfy_the_constrained_equations_and_layouts_agree() {
        let s = grid(24);
        let n = s.vertex_count();
        let energy = Energy {
            ks: 0.5,
            kb: 1.0,
            mass: MassKind::Voronoi,
        };
        let c = Constraints {
            handles: vec![30, 101, 250, 333, 410, 477, 520],
            fixed: (0..24).collect(),
        };
        let solver = ConstrainedSolver::new(&s, energy, &c).unwrap();
        let (m, k) = (c.handles.len(), 9);
        let p: Vec<f64> = (0..3 * k * m)
            .map(|i| ((i * 37 % 101) as f64 - 50.0) / 25.0)
            .collect();
        let x = solver.apply(&p, 3 * k).unwrap();
        // Row i of Q · x is 0 at every free vertex (the energy's stationarity, eq. 5), and x
        // is p on handles and 0 on fixed vertices.
        let q = energy_matrix(&s, energy);
        let role = c.roles(&s).unwrap();
        let scale = q.val.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for col in 0..3 * k {
            for i in 0..n {
                let (ci, vi) = q.row(i);
                let r: f64 = ci
                    .iter()
                    .zip(vi)
                    .map(|(&j, &v)| v * x[j as usize * 3 * k + col])
                    .sum();
                match role[i] {
                    Role::Free => assert!(r.abs() <= 1e-9 * scale, "row {i} col {col}: {r}"),
                    Role::Handle(h) => assert_eq!(x[i * 3 * k + col], p[col * m + h as usize]),
                    Role::Fixed => assert_eq!(x[i * 3 * k + col], 0.0),
                }
            }
        }
        // Target-major, with a helper adding to the same slabs: the same values. The buffer's
        // contents are discarded, so NaN there must not survive.
        let mut t = vec![f64::NAN; k * n * 3];
        let slabs = Slabs::new(&mut t, n);
        let (solved, helped) = solver.add_targets(&p, k, &slabs, || {
            for j in 0..k {
                slabs.add(j, |_| [0.5; 3]);
            }
            42
        });
        solved.unwrap();
        drop(slabs);
        assert_eq!(helped, 42);
        for j in 0..k {
            for i in 0..n {
                for a in 0..3 {
                    let at = (j * n + i) * 3 + a;
                    let v = x[i * 3 * k + 3 * j + a];
                    assert!((t[at] - (0.5 + v)).abs() <= 1e-12, "{at}: {}", t[at]);
                }
            }
        }
        let mut short = vec![0.0; 3 * n];
        let (solved, ()) = solver.add_targets(&p, k, &Slabs::new(&mut short, n), || ());
        assert!(matches!(solved, Err(Error::InvalidArgument(_))));
        // (The encoder's selection is their only user.)
        #[cfg(feature = "encoder")]
        {
            // Green's functions at free vertices: (Q x)_i = 0 on every other free vertex, 1 at
            // their own, 0 on constrained ones; with B they span the grown set's basis.
            let extra = [64u32, 300, 555];
            let g = solver.green(&extra).unwrap();
            let ne = extra.len();
            for (j, &v) in extra.iter().enumerate() {
                assert!((g.get(v as usize, j) - 1.0).abs() <= 1e-12);
                for i in 0..n {
                    let (ci, vi) = q.row(i);
                    let r: f64 = ci
                        .iter()
                        .zip(vi)
                        .map(|(&jj, &val)| val * g.get(jj as usize, j))
                        .sum();
                    match role[i] {
                        Role::Free if i == v as usize => assert!(r > 0.0, "{r}"),
                        Role::Free => assert!(r.abs() <= 1e-9 * scale, "green {j} row {i}: {r}"),
                        _ => assert_eq!(g.get(i, j), 0.0),
                    }
                }
            }
            assert!(matches!(solver.green(&[30]), Err(Error::Constraint(_))));
            assert!(matches!(solver.green(&[0]), Err(Error::Constraint(_))));
            let bigger = Constraints {
                handles: c.handles.iter().chain(&extra).copied().collect(),
                fixed: c.fixed.clone(),
            };
            let b2 = ConstrainedSolver::new(&s, energy, &bigger)
                .unwrap()
                .basis()
                .unwrap();
            let (m2, b1) = (bigger.handles.len(), solver.basis().unwrap());
            let a = faer::Mat::<f64>::from_fn(n, m + ne, |i, k| {
                if k < m { b1.get(i, k) } else { g.get(i, k - m) }
            });
            let target = faer::Mat::<f64>::from_fn(n, m2, |i, k| b2.get(i, k));
            let coef = faer::prelude::SolveLstsq::solve_lstsq(&a.qr(), &target);
            let fit = &a * &coef;
            for i in 0..n {
                for k in 0..m2 {
                    assert!(
                        (fit[(i, k)] - b2.get(i, k)).abs() <= 1e-9,
                        "B2[{i},{k}] is not in the span"
                    );
                }
            }
        }
        // The basis: column h is the response to handle h alone.
        let b = solver.basis().unwrap();
        let unit: Vec<f64> = (0..m * m).map(|i| f64::from(i % (m + 1) == 0)).collect();
        let xb = solver.apply(&unit, m).unwrap();
        for i in 0..n {
            for h in 0..m {
                assert!((b.data()[i * m + h] - xb[i * m + h]).abs() <= 1e-12);
            }
        }
    }
}
