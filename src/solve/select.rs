//! Automatic control points and fixed regions.
//!
//! Control points: farthest-point sampling over *surface* distance (Dijkstra on the edge
//! graph; lips and eyelids are close in space but far along the surface), seeded with the
//! most-moving vertex of every moving component, then greedy refinement: fit, find the
//! vertices with the largest residual over all frames or targets, add a batch of them (spread
//! apart), refit, until the count (or an error target) is met. The symbolic factorisation is
//! reused across rounds ([`BasisSolver`]). Everything is deterministic.

use super::{BasisSolver, ConstrainedSolver, Constraints};
use crate::basis::Basis;
use crate::error::{Error, Result};
use crate::fit::Fitter;
use crate::mesh::{Surface, bbox_diagonal, norm, sub};
use faer::Mat;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Per-vertex largest displacement length over all columns of `d` (n × 3k, xyz per frame).
pub fn max_displacement(d: &Mat<f64>) -> Vec<f64> {
    let n = d.nrows();
    let mut out = vec![0.0f64; n];
    for f in 0..d.ncols() / 3 {
        for (i, o) in out.iter_mut().enumerate() {
            let l = (d[(i, 3 * f)].powi(2) + d[(i, 3 * f + 1)].powi(2) + d[(i, 3 * f + 2)].powi(2))
                .sqrt();
            if l > *o {
                *o = l;
            }
        }
    }
    out
}

/// Default tolerance of the automatic fixed region, relative to the bounding-box diagonal:
/// a vertex whose displacement never exceeds it is held fixed. 1e-5 is the corpora's own
/// "static" threshold (PROVENANCE.md): on facecap it selects exactly the 754 vertices that are
/// zero in every target, and it is 100× below the finest error budget users ask for (1e-3), so
/// fixing never costs visible error.
pub const DEFAULT_FIXED_TOLERANCE: f64 = 1e-5;

/// Vertices whose displacement never exceeds `tolerance × diagonal`.
pub fn fixed_static(surface: &Surface, d: &Mat<f64>, tolerance: f64) -> Vec<u32> {
    let diag = bbox_diagonal(&surface.positions);
    max_displacement(d)
        .iter()
        .enumerate()
        .filter(|(_, m)| **m <= tolerance * diag)
        .map(|(i, _)| i as u32)
        .collect()
}

/// The paper's rule: vertices farther than `1.5 R` from the nose tip, `R` = nose tip to
/// forehead centre.
///
/// # Errors
/// [`Error::InvalidArgument`] for an out-of-range vertex or `R = 0`.
pub fn fixed_paper(surface: &Surface, nose_tip: u32, forehead: u32) -> Result<Vec<u32>> {
    let p = &surface.positions;
    let (a, b) = (nose_tip as usize, forehead as usize);
    if a >= p.len() || b >= p.len() {
        return Err(Error::InvalidArgument(format!(
            "nose tip {a} or forehead {b} is out of range ({} vertices)",
            p.len()
        )));
    }
    let r = norm(sub(p[a], p[b]));
    if !(r > 0.0) {
        return Err(Error::InvalidArgument(
            "nose tip and forehead centre coincide".into(),
        ));
    }
    Ok((0..p.len())
        .filter(|&i| norm(sub(p[i], p[a])) > 1.5 * r)
        .map(|i| i as u32)
        .collect())
}

#[derive(PartialEq)]
struct Item(f64, u32);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    // Min-heap on distance, ties on the lower vertex id (deterministic).
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}

/// Surface (edge-graph) distance field, updated incrementally as sources are added.
pub struct Geodesic {
    ptr: Vec<usize>,
    nb: Vec<u32>,
    len: Vec<f64>,
    /// Distance of each vertex to the nearest source so far.
    pub dist: Vec<f64>,
}

impl Geodesic {
    /// A field with no sources (all distances infinite).
    pub fn new(surface: &Surface) -> Geodesic {
        let (ptr, nb, len) = surface.adjacency();
        let n = surface.vertex_count();
        Geodesic {
            ptr,
            nb,
            len,
            dist: vec![f64::INFINITY; n],
        }
    }

    /// Adds a source; only vertices that get closer are visited.
    pub fn add_source(&mut self, s: u32) {
        let mut heap = BinaryHeap::new();
        self.dist[s as usize] = 0.0;
        heap.push(Item(0.0, s));
        while let Some(Item(d, v)) = heap.pop() {
            if d > self.dist[v as usize] {
                continue;
            }
            for p in self.ptr[v as usize]..self.ptr[v as usize + 1] {
                let (w, nd) = (self.nb[p], d + self.len[p]);
                if nd < self.dist[w as usize] {
                    self.dist[w as usize] = nd;
                    heap.push(Item(nd, w));
                }
            }
        }
    }

    /// Vertices within `radius` of `s` (a bounded Dijkstra that leaves `dist` alone).
    pub fn ball(&self, s: u32, radius: f64) -> Vec<u32> {
        let mut seen = std::collections::HashMap::new();
        let mut heap = BinaryHeap::new();
        seen.insert(s, 0.0);
        heap.push(Item(0.0, s));
        let mut out = Vec::new();
        while let Some(Item(d, v)) = heap.pop() {
            if seen.get(&v).is_some_and(|&x| d > x) {
                continue;
            }
            out.push(v);
            for p in self.ptr[v as usize]..self.ptr[v as usize + 1] {
                let (w, nd) = (self.nb[p], d + self.len[p]);
                if nd <= radius && seen.get(&w).is_none_or(|&x| nd < x) {
                    seen.insert(w, nd);
                    heap.push(Item(nd, w));
                }
            }
        }
        out
    }
}

/// One seed per component that has a free vertex: its most-moving free vertex (lowest id on
/// ties; the lowest free id if nothing moves).
pub fn component_seeds(surface: &Surface, motion: &[f64], fixed: &[u32]) -> Vec<u32> {
    let (comp, count) = surface.components();
    let mut is_fixed = vec![false; surface.vertex_count()];
    for &f in fixed {
        is_fixed[f as usize] = true;
    }
    let mut best: Vec<Option<(f64, u32)>> = vec![None; count];
    for v in 0..surface.vertex_count() {
        if is_fixed[v] {
            continue;
        }
        let c = comp[v] as usize;
        let m = motion.get(v).copied().unwrap_or(0.0);
        if best[c].is_none_or(|(bm, _)| m > bm) {
            best[c] = Some((m, v as u32));
        }
    }
    best.into_iter().flatten().map(|(_, v)| v).collect()
}

/// Farthest-point sampling over surface distance: extends `chosen` to `m` points among the
/// non-fixed vertices. Unreachable vertices (other components) count as infinitely far.
pub fn farthest_points(
    surface: &Surface,
    fixed: &[u32],
    mut chosen: Vec<u32>,
    m: usize,
) -> Vec<u32> {
    let n = surface.vertex_count();
    let mut geo = Geodesic::new(surface);
    let mut candidate = vec![true; n];
    for &f in fixed {
        candidate[f as usize] = false;
    }
    if chosen.is_empty() {
        // Seed away from F: the candidate farthest from the fixed set (or vertex 0's
        // farthest point when nothing is fixed).
        let mut g = Geodesic::new(surface);
        if fixed.is_empty() {
            g.add_source(0);
        } else {
            for &f in fixed {
                g.add_source(f);
            }
        }
        if let Some(s) = argmax(&g.dist, &candidate) {
            chosen.push(s);
        }
    }
    for &c in &chosen {
        geo.add_source(c);
        candidate[c as usize] = false;
    }
    while chosen.len() < m {
        let Some(s) = argmax(&geo.dist, &candidate) else {
            break;
        };
        chosen.push(s);
        candidate[s as usize] = false;
        geo.add_source(s);
    }
    chosen
}

fn argmax(d: &[f64], ok: &[bool]) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for (i, &x) in d.iter().enumerate() {
        if ok[i] && best.is_none_or(|(b, _)| x > b) {
            best = Some((x, i as u32));
        }
    }
    best.map(|b| b.1)
}

/// Settings of [`choose_control_points`].
#[derive(Debug, Clone, Copy)]
pub struct SelectOptions {
    /// Number of control points wanted.
    pub count: usize,
    /// Share of `count` placed by farthest-point sampling before greedy refinement.
    pub fps_share: f64,
    /// Stop early once the RMS residual relative to the diagonal is at most this.
    pub target_rms_rel: Option<f64>,
    /// Fit weights for the residual (None: unweighted).
    pub area_weighted: bool,
}

impl Default for SelectOptions {
    fn default() -> Self {
        SelectOptions {
            count: 128,
            fps_share: 0.5,
            target_rms_rel: None,
            area_weighted: false,
        }
    }
}

/// Result of [`choose_control_points`]: the constraints and the basis built for them.
pub struct Selection {
    /// The chosen handles and the fixed set.
    pub constraints: Constraints,
    /// The basis for those constraints.
    pub basis: Basis,
    /// Number of greedy rounds run.
    pub rounds: usize,
}

/// Chooses control points for the displacement data `d` (n × 3k): component seeds, surface
/// FPS, then greedy residual refinement in batches.
///
/// # Errors
/// From the solver (see [`BasisSolver::basis`]) and the fit.
pub fn choose_control_points(
    surface: &Surface,
    solver: &BasisSolver,
    d: &Mat<f64>,
    fixed: Vec<u32>,
    opts: SelectOptions,
    progress: impl FnMut(usize, usize),
) -> Result<Selection> {
    let chosen = choose_fitted(surface, solver, d, fixed, opts, false, progress)?;
    let basis = match chosen.fit {
        Fit::Basis(b) => b,
        Fit::Parameters(_) => solver.basis(surface, &chosen.constraints)?,
    };
    Ok(Selection {
        constraints: chosen.constraints,
        basis,
        rounds: chosen.rounds,
    })
}

/// What [`choose_fitted`] ends with besides the constraints.
pub(crate) enum Fit {
    /// The set's basis (the encoder fits against it).
    Basis(Basis),
    /// The least-squares parameters of the data against the set's basis (m × columns, row
    /// k handle k's), read off the grown span's fit without forming the basis.
    Parameters(Mat<f64>),
}

/// The outcome of [`choose_fitted`].
pub(crate) struct Chosen {
    /// The chosen handles and the fixed set.
    pub constraints: Constraints,
    /// The basis, or the fit itself.
    pub fit: Fit,
    /// Number of greedy rounds run.
    pub rounds: usize,
}

/// [`choose_control_points`] for a caller that needs the least-squares parameters rather
/// than the basis (`parameters`): where the last round's points extend the grown span, the
/// fit is read off it — the set's basis is 1 at its own handle and 0 at the others, so the
/// data's projection onto the span holds `P` in the handles' rows (ICT-FaceKit, m = 1024:
/// one solve a last point instead of the set's 1,024 and its Gram matrix). Otherwise the
/// basis, as [`choose_control_points`] gives it.
///
/// # Errors
/// As [`choose_control_points`].
pub(crate) fn choose_fitted(
    surface: &Surface,
    solver: &BasisSolver,
    d: &Mat<f64>,
    fixed: Vec<u32>,
    opts: SelectOptions,
    parameters: bool,
    mut progress: impl FnMut(usize, usize),
) -> Result<Chosen> {
    let n = surface.vertex_count();
    let motion = max_displacement(d);
    let seeds = component_seeds(surface, &motion, &fixed);
    let free = n - fixed.len();
    let count = opts.count.max(seeds.len()).min(free);
    let fps_count = ((count as f64 * opts.fps_share).round() as usize).clamp(seeds.len(), count);
    let handles = farthest_points(surface, &fixed, seeds, fps_count.max(1));
    let mut c = Constraints { handles, fixed };
    let diag = bbox_diagonal(&surface.positions);
    let weights = if opts.area_weighted {
        Some(crate::mesh::operator::mass_diagonal(
            surface,
            crate::mesh::operator::MassKind::Voronoi,
        ))
    } else {
        None
    };
    let total_area: f64 = surface
        .triangles
        .iter()
        .map(|t| {
            0.5 * crate::mesh::double_area(
                surface.positions[t[0] as usize],
                surface.positions[t[1] as usize],
                surface.positions[t[2] as usize],
            )
        })
        .sum();
    let geo = Geodesic::new(surface);
    let mut rounds = 0;
    // From the first round on (unweighted fits whose Gram factor held), the span of the
    // basis grown by each round's points and the residual against it: a round then costs a
    // solve a new point instead of its whole set's basis and Gram matrix (ICT-FaceKit,
    // m = 1024: 288 solves for the rounds of 640 and 800 points instead of 1,440).
    let mut grown: Option<(ConstrainedSolver, Span)> = None;
    let mut added: Vec<u32> = Vec::new();
    // The selection's end: the set's basis is the span's if it never grew, else solved.
    let finish = |c: Constraints, grown: Option<(ConstrainedSolver, Span)>, rounds: usize| {
        let basis = match grown.and_then(|(_, s)| s.into_basis()) {
            Some(b) => b,
            None => solver.basis(surface, &c)?,
        };
        Ok(Chosen {
            constraints: c,
            fit: Fit::Basis(basis),
            rounds,
        })
    };
    loop {
        progress(c.handles.len(), count);
        let have = c.handles.len();
        let done = have >= count;
        if done && opts.target_rms_rel.is_none() {
            if let (true, Some((cs, span))) = (parameters && !added.is_empty(), &grown) {
                if let Some(p) = span.fit_grown(&cs.green(&added)?, d, &c.handles) {
                    return Ok(Chosen {
                        constraints: c,
                        fit: Fit::Parameters(p),
                        rounds,
                    });
                }
            }
            // The span is not needed for the set's basis: its memory is freed first.
            drop(grown);
            return Ok(Chosen {
                fit: Fit::Basis(solver.basis(surface, &c)?),
                constraints: c,
                rounds,
            });
        }
        let extended = match &mut grown {
            Some((cs, span)) if !added.is_empty() => span.extend(cs.green(&added)?),
            _ => false,
        };
        let (_, span) = match grown {
            Some(ref mut g) if extended => g,
            _ => {
                let cs = solver.constrained(surface, &c)?;
                let basis = cs.basis()?;
                let fitter = Fitter::new(&basis, weights.as_deref())?;
                let p = fitter.fit(d);
                // B read in place (row-major): a column-major copy of it cost as much as
                // the product.
                let bm = faer::MatRef::from_row_major_slice(basis.data(), n, basis.cols());
                let mut r = d.clone();
                // A fixed vertex's row of B is zero: its residual is its data.
                for (s, e) in basis.nonzero_runs() {
                    faer::linalg::matmul::matmul(
                        r.as_mut().subrows_mut(s, e - s),
                        faer::Accum::Add,
                        bm.subrows(s, e - s),
                        &p,
                        -1.0,
                        faer::get_global_parallelism(),
                    );
                }
                // The span grows only from an unweighted Gram fit.
                let l = match &weights {
                    None => fitter.gram_factor().cloned(),
                    Some(_) => None,
                };
                drop(fitter);
                grown.insert((cs, Span::new(n, basis, l, r)))
            }
        };
        let r = &span.r;
        let mut res = vec![0.0f64; n];
        let mut total = 0.0;
        for j in 0..r.ncols() {
            for (i, x) in res.iter_mut().enumerate() {
                let e = r[(i, j)] * r[(i, j)];
                *x += e;
                total += e;
            }
        }
        let frames = (d.ncols() / 3).max(1);
        let rms_rel = (total / (n * frames) as f64).sqrt() / diag.max(f64::MIN_POSITIVE);
        if done || opts.target_rms_rel.is_some_and(|t| rms_rel <= t) {
            return finish(c, grown, rounds);
        }
        rounds += 1;
        // Batches grow with the set (a quarter of it, at least 4) so the number of
        // refactorisations stays logarithmic in m.
        let batch = batch_size(have, count);
        let mut blocked = vec![false; n];
        for &h in &c.handles {
            blocked[h as usize] = true;
        }
        for &f in &c.fixed {
            blocked[f as usize] = true;
        }
        let mut order: Vec<u32> = (0..n as u32)
            .filter(|&i| !blocked[i as usize] && res[i as usize] > 0.0)
            .collect();
        order.sort_by(|&a, &b| res[b as usize].total_cmp(&res[a as usize]).then(a.cmp(&b)));
        // Keep new points apart: half the mean spacing of the final set.
        let radius = 0.5 * (total_area / count as f64).sqrt();
        added.clear();
        for v in order {
            if added.len() == batch {
                break;
            }
            if blocked[v as usize] {
                continue;
            }
            c.handles.push(v);
            added.push(v);
            for w in geo.ball(v, radius) {
                blocked[w as usize] = true;
            }
        }
        if added.is_empty() {
            return finish(c, grown, rounds);
        }
    }
}

/// The residual of the least-squares fit of the data against a span that grows block by
/// block: the basis of the selection's first handle set, then each round's Green's
/// functions of that set's `Q_UU` ([`ConstrainedSolver::green`]), which with it span the
/// basis of the grown set. The fit is the Gram path's ([`Fitter`]), extended by a block
/// Cholesky step.
struct Span {
    n: usize,
    /// The spanning columns in blocks (the first the basis of the first handle set, also
    /// when the span does not grow), each with its runs of non-zero rows.
    blocks: Vec<(Basis, Vec<(usize, usize)>)>,
    /// `L Lᵀ = Aᵀ A` over every block's columns (`None`: the span does not grow).
    l: Option<Mat<f64>>,
    /// `D − A (Aᵀ A)⁻¹ Aᵀ D`.
    r: Mat<f64>,
}

impl Span {
    /// The span of a handle set's basis with its Gram factor (`None`: a span that does
    /// not grow) and the data's residual against it.
    fn new(n: usize, basis: Basis, l: Option<Mat<f64>>, r: Mat<f64>) -> Span {
        let runs = basis.nonzero_runs();
        Span {
            n,
            blocks: vec![(basis, runs)],
            l,
            r,
        }
    }

    /// For new columns `cr` (n × k) against the span's columns A with `L Lᵀ = Aᵀ A`: `Z =
    /// L⁻¹ Aᵀ C` (the grown factor's new rows, transposed) and `Y = L⁻ᵀ Z` (C's projection
    /// onto the span is `A Y`).
    fn coefficients(&self, l0: &Mat<f64>, cr: faer::MatRef<'_, f64>) -> (Mat<f64>, Mat<f64>) {
        use faer::linalg::triangular_solve::{
            solve_lower_triangular_in_place, solve_upper_triangular_in_place,
        };
        use faer::{Accum, Par};
        let par = faer::get_global_parallelism();
        let mut z = Mat::<f64>::zeros(l0.nrows(), cr.ncols());
        for (am, off, runs) in self.columns() {
            for &(s, e) in runs {
                faer::linalg::matmul::matmul(
                    z.as_mut().subrows_mut(off, am.ncols()),
                    Accum::Add,
                    am.subrows(s, e - s).transpose(),
                    cr.subrows(s, e - s),
                    1.0,
                    par,
                );
            }
        }
        solve_lower_triangular_in_place(l0.as_ref(), z.as_mut(), Par::Seq);
        let mut y = z.clone();
        solve_upper_triangular_in_place(l0.transpose(), y.as_mut(), Par::Seq);
        (z, y)
    }

    /// Whether the grown factor is safely positive definite: `l22`'s diagonal (each new
    /// column's part outside the span and the columns before it) against the new columns'
    /// own lengths `norms` when given (scale-free: a coarse grid's Green's functions are far
    /// shorter than the basis' columns), else against the whole factor's largest diagonal.
    fn independent(l0: &Mat<f64>, l22: &Mat<f64>, norms: Option<&[f64]>) -> bool {
        let diag = |l: &Mat<f64>| (0..l.nrows()).map(|i| l[(i, i)].abs()).collect::<Vec<_>>();
        let ratio = crate::fit::GRAM_DIAGONAL_RATIO;
        match norms {
            Some(norms) => {
                let outside = diag(l22)
                    .iter()
                    .zip(norms)
                    .map(|(d, n)| d / n)
                    .fold(f64::INFINITY, f64::min);
                outside.is_finite() && outside > ratio
            }
            None => {
                let max = diag(l0).into_iter().chain(diag(l22)).fold(0.0, f64::max);
                let min = diag(l22).into_iter().fold(f64::INFINITY, f64::min);
                max.is_finite() && min > ratio * max
            }
        }
    }

    /// The fit's parameters against the basis of the handle set that the span grown by the
    /// columns `c` spans, `handles` in its column order (m × the data's columns): that basis
    /// is the identity in the handles' rows, so the data's projection onto the grown span,
    /// `D − R + C⊥ t`, is `P` there. Only the handles' rows of the projection are formed:
    /// `C⊥ = C − A Y` is needed in those rows alone, its Gram matrix is `Cᵀ C − Zᵀ Z`, and
    /// `C⊥ᵀ R = Cᵀ R` since `R` is orthogonal to `A` (ICT-FaceKit, the last 224 of 1,024
    /// points: the two products over every row that [`Span::extend`] needs are left out).
    /// `None` where the grown Gram matrix is not safely positive definite, as for
    /// [`Span::extend`].
    fn fit_grown(&self, c: &Basis, d: &Mat<f64>, handles: &[u32]) -> Option<Mat<f64>> {
        use faer::linalg::triangular_solve::{
            solve_lower_triangular_in_place, solve_upper_triangular_in_place,
        };
        use faer::{Accum, MatRef, Par};
        let l0 = self.l.as_ref()?;
        let (n, m, k) = (self.n, l0.nrows(), c.cols());
        let par = faer::get_global_parallelism();
        let cr = MatRef::from_row_major_slice(c.data(), n, k);
        let (z, y) = self.coefficients(l0, cr);
        let cols = self.r.ncols();
        let mut g = Mat::<f64>::zeros(k, k);
        let mut t = Mat::<f64>::zeros(k, cols);
        for (s, e) in c.nonzero_runs() {
            let cs = cr.subrows(s, e - s);
            faer::linalg::matmul::matmul(g.as_mut(), Accum::Add, cs.transpose(), cs, 1.0, par);
            faer::linalg::matmul::matmul(
                t.as_mut(),
                Accum::Add,
                cs.transpose(),
                self.r.as_ref().subrows(s, e - s),
                1.0,
                par,
            );
        }
        let norms: Vec<f64> = (0..k).map(|j| g[(j, j)].sqrt()).collect();
        faer::linalg::matmul::matmul(g.as_mut(), Accum::Add, z.transpose(), &z, -1.0, par);
        let l22 = g.llt(faer::Side::Lower).ok()?.L().to_owned();
        // Scale-free (ICT-FaceKit at 1 %: the new columns' diagonal 3.5e-4 against the
        // basis' 430, which the test against the largest diagonal refused).
        if !Self::independent(l0, &l22, Some(&norms)) {
            return None;
        }
        solve_lower_triangular_in_place(l22.as_ref(), t.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(l22.transpose(), t.as_mut(), Par::Seq);
        // C⊥ in the handles' rows: C's row less A's row times Y, block by block.
        let mut cp = Mat::<f64>::from_fn(handles.len(), k, |i, j| cr[(handles[i] as usize, j)]);
        let mut a_rows = Mat::<f64>::zeros(handles.len(), m);
        for (am, off, _) in self.columns() {
            for (i, &h) in handles.iter().enumerate() {
                for j in 0..am.ncols() {
                    a_rows[(i, off + j)] = am[(h as usize, j)];
                }
            }
        }
        faer::linalg::matmul::matmul(cp.as_mut(), Accum::Add, &a_rows, &y, -1.0, par);
        let mut p = Mat::<f64>::from_fn(handles.len(), d.ncols(), |i, j| {
            let h = handles[i] as usize;
            d[(h, j)] - self.r[(h, j)]
        });
        faer::linalg::matmul::matmul(p.as_mut(), Accum::Add, &cp, &t, 1.0, par);
        Some(p)
    }

    /// The basis the span began with, if it never grew (then it is the set's basis).
    fn into_basis(self) -> Option<Basis> {
        let mut blocks = self.blocks;
        (blocks.len() == 1).then(|| blocks.swap_remove(0).0)
    }

    /// Each block as a matrix (n × its width), with the index of its first column among
    /// all the span's and its runs of non-zero rows.
    fn columns(&self) -> impl Iterator<Item = (faer::MatRef<'_, f64>, usize, &[(usize, usize)])> {
        let n = self.n;
        self.blocks.iter().scan(0, move |off, (a, runs)| {
            let first = *off;
            *off += a.cols();
            Some((
                faer::MatRef::from_row_major_slice(a.data(), n, a.cols()),
                first,
                runs.as_slice(),
            ))
        })
    }

    /// Adds the columns `c` (n × k) and projects them out of the residual.
    /// `false` (the span unchanged) when the grown Gram matrix is not
    /// safely positive definite: its factor's diagonal spreads more than the fit allows
    /// ([`crate::fit::GRAM_DIAGONAL_RATIO`]); the caller then solves the set's basis.
    fn extend(&mut self, c: Basis) -> bool {
        use faer::linalg::triangular_solve::{
            solve_lower_triangular_in_place, solve_upper_triangular_in_place,
        };
        use faer::{Accum, MatRef, Par};
        let Some(l0) = &self.l else {
            return false;
        };
        let (n, m, k) = (self.n, l0.nrows(), c.cols());
        let par = faer::get_global_parallelism();
        let cr = MatRef::from_row_major_slice(c.data(), n, k);
        // S = Aᵀ C, then Z = L⁻¹ S (the new rows of the factor, transposed) and Y = L⁻ᵀ Z
        // (C's projection onto the span is A Y).
        let (z, y) = self.coefficients(l0, cr);
        // C⊥ = C − A Y, and the new diagonal block of the factor from C⊥ᵀ C⊥ (= Cᵀ C − Zᵀ Z,
        // without its cancellation).
        let mut cp = cr.to_owned();
        for (am, off, runs) in self.columns() {
            for &(s, e) in runs {
                faer::linalg::matmul::matmul(
                    cp.as_mut().subrows_mut(s, e - s),
                    Accum::Add,
                    am.subrows(s, e - s),
                    y.as_ref().subrows(off, am.ncols()),
                    -1.0,
                    par,
                );
            }
        }
        let g = cp.transpose() * &cp;
        let Ok(llt) = g.llt(faer::Side::Lower) else {
            return false;
        };
        let l22 = llt.L().to_owned();
        if !Self::independent(l0, &l22, None) {
            return false;
        }
        // The residual loses its part along C⊥: R −= C⊥ (C⊥ᵀ C⊥)⁻¹ C⊥ᵀ R.
        let mut t = cp.transpose() * &self.r;
        solve_lower_triangular_in_place(l22.as_ref(), t.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(l22.transpose(), t.as_mut(), Par::Seq);
        faer::linalg::matmul::matmul(self.r.as_mut(), Accum::Add, &cp, &t, -1.0, par);
        let mut l = Mat::<f64>::zeros(m + k, m + k);
        l.as_mut().submatrix_mut(0, 0, m, m).copy_from(l0);
        l.as_mut()
            .submatrix_mut(m, 0, k, m)
            .copy_from(z.transpose());
        l.as_mut().submatrix_mut(m, m, k, k).copy_from(&l22);
        self.l = Some(l);
        let runs = c.nonzero_runs();
        self.blocks.push((c, runs));
        true
    }
}

/// Points added by a greedy round that has `have` of `count`: a quarter of the set (at least
/// 4), so the number of refactorisations stays logarithmic in m, and all that remain when
/// fewer than half a round's would be left, since a last round of a few points costs a whole
/// basis and fit (ICT-FaceKit, m = 1024: 512, 640, 800, 1024 instead of 512, 640, 800, 1000,
/// 1024; the encode 1–2 s shorter, its size within ±0.8 % on seven corpus files).
fn batch_size(have: usize, count: usize) -> usize {
    let left = count.saturating_sub(have);
    let batch = (have / 4).max(4).min(left);
    if left - batch < batch / 2 {
        left
    } else {
        batch
    }
}

/// Every vertex of a component that holds none of `handles`. Such a component (eyeballs,
/// teeth, when the control points sit on the skin) has nothing to drive it, so it is held
/// fixed as a whole rather than left singular.
pub fn unconstrained_components(surface: &Surface, handles: &[u32]) -> Vec<u32> {
    let (comp, count) = surface.components();
    let mut has = vec![false; count];
    for &v in handles {
        if let Some(&c) = comp.get(v as usize) {
            has[c as usize] = true;
        }
    }
    (0..comp.len() as u32)
        .filter(|&v| !has[comp[v as usize] as usize])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{Fit, SelectOptions, Span, batch_size, choose_fitted};
    use crate::fit::Fitter;
    use crate::mesh::operator::{Energy, MassKind};
    use crate::solve::{BasisSolver, Constraints};
    use faer::Mat;

    /// A 20 × 20 grid under pure bending, its solver, and smooth data of six columns that
    /// no small handle set spans.
    fn fixture() -> (crate::mesh::Surface, BasisSolver, Mat<f64>) {
        let s = crate::solve::tests::grid(20);
        let n = s.vertex_count();
        let energy = Energy {
            ks: 0.0,
            kb: 1.0,
            mass: MassKind::Voronoi,
        };
        let solver = BasisSolver::new(&s, energy).unwrap();
        let d = Mat::<f64>::from_fn(n, 6, |i, j| {
            let (x, y) = ((i % 20) as f64, (i / 20) as f64);
            ((0.3 + 0.1 * j as f64) * x).sin() * (0.2 * y).cos() + 0.01 * (i * j % 7) as f64
        });
        (s, solver, d)
    }

    /// The residual a grown span keeps is the one a fit against the grown set's own basis
    /// leaves (the span's algebra checked against the solver and fitter it replaces).
    #[test]
    fn a_grown_span_leaves_the_residual_of_the_grown_sets_basis() {
        let (s, solver, d) = fixture();
        let n = s.vertex_count();
        let residual_of = |c: &Constraints| {
            let b = solver.basis(&s, c).unwrap();
            let p = Fitter::new(&b, None).unwrap().fit(&d);
            let bm = Mat::<f64>::from_fn(n, b.cols(), |i, k| b.get(i, k));
            &d - &bm * &p
        };
        let mut c = Constraints {
            handles: vec![21, 150, 278, 390],
            fixed: (0..20).collect(),
        };
        let cs = solver.constrained(&s, &c).unwrap();
        let b0 = cs.basis().unwrap();
        let l = Fitter::new(&b0, None).unwrap().gram_factor().cloned();
        let mut span = Span::new(n, b0, l, residual_of(&c));
        for round in [vec![45u32, 199], vec![333, 87, 260]] {
            assert!(span.extend(cs.green(&round).unwrap()));
            c.handles.extend(&round);
            let want = residual_of(&c);
            let scale = want.norm_max();
            assert!(scale > 1e-3, "the data is not already in the span");
            for i in 0..n {
                for j in 0..6 {
                    let (a, b) = (span.r[(i, j)], want[(i, j)]);
                    assert!((a - b).abs() <= 1e-8 * scale, "{i},{j}: {a} against {b}");
                }
            }
        }
        // A column already in the span cannot extend it.
        let again = cs.green(&[45]).unwrap();
        assert!(!span.extend(again));
        assert!(span.into_basis().is_none());
    }

    /// The parameters read off the grown span are the least-squares fit against the chosen
    /// set's own basis (the solver's basis and the Gram fitter as the oracle), and the basis
    /// is identity in the handles' rows, which the reading relies on.
    #[test]
    fn the_fit_read_off_the_grown_span_is_the_fit_against_the_sets_basis() {
        let (s, solver, d) = fixture();
        let opts = SelectOptions {
            count: 40,
            ..Default::default()
        };
        let chosen =
            choose_fitted(&s, &solver, &d, (0..20).collect(), opts, true, |_, _| {}).unwrap();
        assert!(chosen.rounds >= 2, "the span grew");
        let Fit::Parameters(p) = chosen.fit else {
            panic!("the selection formed the basis instead of reading the fit off its span");
        };
        let c = &chosen.constraints;
        let b = solver.basis(&s, c).unwrap();
        for (k, &h) in c.handles.iter().enumerate() {
            for j in 0..b.cols() {
                assert_eq!(b.get(h as usize, j), f64::from(k == j), "row of handle {k}");
            }
        }
        let want = Fitter::new(&b, None).unwrap().fit(&d);
        let scale = want.norm_max();
        assert!(scale > 1e-3);
        assert_eq!((p.nrows(), p.ncols()), (want.nrows(), want.ncols()));
        for k in 0..p.nrows() {
            for j in 0..p.ncols() {
                let (a, w) = (p[(k, j)], want[(k, j)]);
                assert!((a - w).abs() <= 1e-8 * scale, "{k},{j}: {a} against {w}");
            }
        }
        // Asked for the basis, the same selection forms it.
        let opts = SelectOptions {
            count: 40,
            ..Default::default()
        };
        let again = choose_fitted(&s, &solver, &d, (0..20).collect(), opts, false, |_, _| {});
        assert!(matches!(again.unwrap().fit, Fit::Basis(_)));
    }

    /// The last round's fit does not depend on the scale of the new columns: the Green's
    /// functions shrunk a billionfold (as a coarse grid's are short against the basis'
    /// columns) give the same parameters, those of the Gram fit on the grown set's basis.
    #[test]
    fn the_grown_fit_is_the_same_for_new_columns_of_any_length() {
        let (s, solver, d) = fixture();
        let n = s.vertex_count();
        let mut c = Constraints {
            handles: vec![21, 150, 278, 390],
            fixed: (0..20).collect(),
        };
        let cs = solver.constrained(&s, &c).unwrap();
        let b0 = cs.basis().unwrap();
        let fitter = Fitter::new(&b0, None).unwrap();
        let p0 = fitter.fit(&d);
        let l = fitter.gram_factor().cloned();
        let bm = Mat::<f64>::from_fn(n, b0.cols(), |i, k| b0.get(i, k));
        let r = &d - &bm * &p0;
        drop(fitter);
        let span = Span::new(n, b0, l, r);
        let new = [45u32, 199, 333];
        let g = cs.green(&new).unwrap();
        let short = crate::basis::Basis::from_row_major(
            n,
            g.cols(),
            g.data().iter().map(|x| x * 1e-9).collect(),
        );
        c.handles.extend(new);
        let b = solver.basis(&s, &c).unwrap();
        let want = Fitter::new(&b, None).unwrap().fit(&d);
        let scale = want.norm_max();
        for cols in [&g, &short] {
            let p = span.fit_grown(cols, &d, &c.handles).unwrap();
            for k in 0..p.nrows() {
                for j in 0..p.ncols() {
                    let (a, w) = (p[(k, j)], want[(k, j)]);
                    assert!((a - w).abs() <= 1e-8 * scale, "{k},{j}: {a} against {w}");
                }
            }
        }
        // A column repeated is no new direction: refused.
        let twice = cs.green(&[45, 45]).unwrap();
        assert!(
            span.fit_grown(&twice, &d, &[21, 150, 278, 390, 45, 45])
                .is_none()
        );
    }

    /// The rounds a selection runs from `start` points to `count`.
    fn schedule(start: usize, count: usize) -> Vec<usize> {
        let mut have = start;
        let mut out = vec![have];
        while have < count {
            let b = batch_size(have, count);
            assert!(b >= 1 && have + b <= count, "{have} + {b} of {count}");
            have += b;
            out.push(have);
        }
        out
    }

    #[test]
    fn rounds_grow_by_a_quarter_and_never_end_on_a_small_one() {
        assert_eq!(schedule(512, 1024), [512, 640, 800, 1024]);
        assert_eq!(schedule(256, 512), [256, 320, 400, 512]);
        // Small sets add at least 4 a round; exactly half a round left is still a round.
        assert_eq!(schedule(2, 16), [2, 6, 10, 14, 16]);
        assert_eq!(schedule(2, 15), [2, 6, 10, 15]);
        // Every schedule ends on the count (`schedule` checks each round stays within it).
        for count in 1..300 {
            for start in 1..=count {
                assert_eq!(*schedule(start, count).last().unwrap(), count);
            }
        }
    }
}
