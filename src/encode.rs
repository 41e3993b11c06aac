//! The encoder: from an [`Animation`] to `.fxz` bytes (spec/FORMAT.md), and a report whose
//! error figures are measured on the decoder's reconstruction of the written bytes.
//!
//! Pipeline: weld → quantise the rest surface (the basis is built from the *dequantised*
//! positions, exactly as the decoder will) → fixed set → control points → basis (implicit, or
//! quantised for a stored basis) → fit P against that basis → quantise P → residual
//! `D − B̂ P̂` quantised with the largest step whose measured max error meets the budget.
//! Without a budget it writes the paper's representation (no residual).

use crate::animation::{Animation, Content};
use crate::basis::Basis;
use crate::decode::Decoder;
use crate::error::{Error, Result};
use crate::fit::Fitter;
use crate::fit::metrics::{ErrorAccumulator, ErrorReport};
use crate::format::container::{self, SectionInfo};
/// The options' mode and basis kinds (the file model's own enums).
pub use crate::format::{BasisKind, Mode};
use crate::format::{FileModel, Interpolation, Quantised, Times};
use crate::limits::Limits;
use crate::mesh::operator::{Energy, MassKind, floored_double_area, mass_diagonal};
use crate::mesh::{Surface, WeldOptions};
use crate::nearest::NearestPoint;
use crate::prepare::prepare;
use crate::quant::{dequantize, quantize};
use crate::solve::select::{
    DEFAULT_FIXED_TOLERANCE, Fit, SelectOptions, choose_fitted, fixed_paper, fixed_static,
};
use crate::solve::{BasisSolver, Constraints};
use faer::Mat;

/// How the fixed region is chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum FixedChoice {
    /// Vertices whose displacement never exceeds this fraction of the diagonal.
    Auto(f64),
    /// Nothing fixed.
    None,
    /// These file vertices.
    Given(Vec<u32>),
    /// The paper's rule from a nose-tip and a forehead-centre file vertex.
    Paper {
        /// Nose tip (file vertex).
        nose_tip: u32,
        /// Forehead centre (file vertex).
        forehead: u32,
    },
}

impl EncodeOptions {
    /// The bound in model units for an animation whose diagonal is `diagonal` (see
    /// [`crate::animation::Animation::diagonal`]): [`EncodeOptions::max_error`], or
    /// [`EncodeOptions::max_error_of_diagonal`] times the diagonal, or `None`.
    pub fn budget(&self, diagonal: f64) -> Option<f64> {
        self.max_error
            .or(self.max_error_of_diagonal.map(|r| r * diagonal))
    }

    /// Whether the options set a bound, in either form.
    fn has_budget(&self) -> bool {
        self.max_error.is_some() || self.max_error_of_diagonal.is_some()
    }
}

impl FixedChoice {
    /// Vertices that never move by more than the encoder's default tolerance.
    pub fn auto() -> FixedChoice {
        FixedChoice::Auto(crate::solve::select::DEFAULT_FIXED_TOLERANCE)
    }
}

/// Encoder settings.
#[derive(Debug, Clone)]
pub struct EncodeOptions {
    /// Control-point count; `None` tries 256, 128, 64, 32 until the file grows and keeps the
    /// smallest (with a budget), or uses 128 (without).
    pub control_points: Option<usize>,
    /// Given control points (file vertex indices), instead of automatic ones.
    pub handles: Option<Vec<u32>>,
    /// Fixed region.
    pub fixed: FixedChoice,
    /// Energy.
    pub energy: Energy,
    /// Largest allowed per-vertex error (model units); `None` writes no residual (unless
    /// [`EncodeOptions::max_error_of_diagonal`] gives it).
    pub max_error: Option<f64>,
    /// The same bound as a fraction of the bounding-box diagonal over the rest pose and
    /// every frame (`1e-3` for 0.1 %), instead of [`EncodeOptions::max_error`]: the encoder
    /// bounds the frames it blends anyway, where a caller would blend them all once more
    /// just to learn the diagonal (ICT-FaceKit: 0.3 s of a 6 s encode).
    pub max_error_of_diagonal: Option<f64>,
    /// Parameter layout; `None`: expressions for morph targets, frames for caches.
    pub mode: Option<Mode>,
    /// Basis transport.
    pub basis: BasisKind,
    /// Welding.
    pub weld: WeldOptions,
    /// Area-weighted fit.
    pub area_weighted: bool,
    /// Metres per model unit stored in the header (0: unknown).
    pub metres_per_unit: f64,
    /// Let the file number its vertices its own way (the connectivity coder's first-use
    /// order, seam copies beside their welded vertex) instead of the source's: the output
    /// map then costs almost nothing (ICT-FaceKit: about 18 kB less). The decoded vertices
    /// come out in that order, as gltfpack's output does; [`EncodeReport::source_vertex`]
    /// says which source vertex each one is. For files that replace the source's mesh, not
    /// for files that drive it.
    pub reorder: bool,
    /// With [`EncodeOptions::reorder`]: one decoded vertex per welded vertex, the copies
    /// that welding merged (seams of UVs or normals, which the file does not carry) left
    /// out, as gltfpack merges a position-only mesh's duplicates (RobotExpressive: 1,742
    /// vertices, 511 welded). [`EncodeReport::decoded_vertex`] names each source vertex's.
    pub merge_copies: bool,
}

impl Default for EncodeOptions {
    fn default() -> Self {
        EncodeOptions {
            control_points: None,
            handles: None,
            fixed: FixedChoice::Auto(DEFAULT_FIXED_TOLERANCE),
            energy: Energy::default(),
            max_error: None,
            max_error_of_diagonal: None,
            mode: None,
            basis: BasisKind::Implicit,
            // Zero-area triangles are kept: the basis floors them (spec §5 rule 1).
            weld: WeldOptions {
                keep_degenerate: true,
                ..WeldOptions::default()
            },
            area_weighted: false,
            metres_per_unit: 0.0,
            reorder: false,
            merge_copies: false,
        }
    }
}

/// One candidate the encoder tried.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// Control points (0: the lattice-mode file, spec §4.12).
    pub control_points: usize,
    /// File size, bytes; `None` when the search stopped this count before measuring an
    /// attempt whose file was already no smaller than the best one (a finer step only adds
    /// bytes).
    pub bytes: Option<usize>,
    /// Measured max error (model units); `None` as for `bytes`.
    pub max_error: Option<f64>,
}

/// What the encoder did and measured.
#[derive(Debug, Clone)]
pub struct EncodeReport {
    /// File vertices.
    pub vertices: usize,
    /// Welded vertices.
    pub welded: usize,
    /// Fixed vertices.
    pub fixed: usize,
    /// Control points used.
    pub control_points: usize,
    /// Parameter layout.
    pub mode: Mode,
    /// Basis transport.
    pub basis: BasisKind,
    /// Frames measured.
    pub frames: usize,
    /// Targets (expressions mode).
    pub targets: usize,
    /// Error of the decoded bytes against the input, every frame.
    pub error: ErrorReport,
    /// Residual step (0 without residual).
    pub residual_step: f64,
    /// Sections and sizes.
    pub sections: Vec<SectionInfo>,
    /// Total bytes.
    pub file_bytes: usize,
    /// The same animation as a raw float32 vertex cache (frames × vertices × 12).
    pub raw_f32_bytes: usize,
    /// Paper eq. 16: `m/n + (1/3)(m/E)` (E = targets or frames).
    pub eq16_ratio: f64,
    /// Candidates tried.
    pub trials: Vec<Trial>,
    /// Geometry warnings.
    pub warnings: Vec<String>,
    /// With [`EncodeOptions::reorder`], the source vertex of each decoded vertex (`None`:
    /// the decoded vertices are the source's, in its order).
    pub source_vertex: Option<Vec<u32>>,
    /// With [`EncodeOptions::reorder`], the decoded vertex of each source vertex (with
    /// [`EncodeOptions::merge_copies`] several source vertices can share one).
    pub decoded_vertex: Option<Vec<u32>>,
}

/// Weight quantisation step, 2^-16: more than 8 bits (facecap's own tracks are 8-bit) and
/// an error of ≤ 7.7e-6 per weight.
const WEIGHT_STEP: f64 = 1.0 / 65536.0;
/// The weight grid: the coarsest of the grids tracks are commonly authored on (8-bit ARKit
/// capture: 1/255; 16-bit: 1/65535; powers of two) on which every weight lies to within
/// 1e-6 (so the grid loses nothing), else [`WEIGHT_STEP`]. An exact grid makes the deltas
/// small integers, where 2^-16 would spread each over 8 bits of noise.
fn weight_step(weights: &[Vec<f32>]) -> f64 {
    let candidates = [
        1.0 / 100.0,
        1.0 / 127.0,
        1.0 / 128.0,
        1.0 / 255.0,
        1.0 / 256.0,
        1.0 / 1000.0,
        1.0 / 1024.0,
        1.0 / 4096.0,
        1.0 / 65535.0,
    ];
    candidates
        .into_iter()
        .find(|&s| {
            weights.iter().flatten().all(|&w| {
                let x = f64::from(w) / s;
                (x - x.round()).abs() * s <= 1e-6
            })
        })
        .unwrap_or(WEIGHT_STEP)
}

/// The weight grid under a budget: rounding every weight by at most s/2 moves a vertex by
/// at most `s/2 · Σ_j |D_j[v]|`; the coarsest power of two that keeps that within
/// `grid.share` of the budget (the rest is the fit's and the residual's, whose search
/// measures the decoded file, weights included) is used when it is coarser than `exact`
/// (the lossless grid of [`weight_step`]), but never coarser than `grid.coarsest`. Without
/// a budget, `exact`.
fn budget_weight_step(
    exact: f64,
    deltas: &[Vec<[f32; 3]>],
    budget: Option<f64>,
    grid: WeightGrid,
) -> f64 {
    let Some(e) = budget else { return exact };
    let n = deltas.first().map_or(0, Vec::len);
    let mut reach = 0.0f64;
    for v in 0..n {
        let s: f64 = deltas
            .iter()
            .map(|d| {
                let p = d[v];
                (f64::from(p[0]).powi(2) + f64::from(p[1]).powi(2) + f64::from(p[2]).powi(2)).sqrt()
            })
            .sum();
        reach = reach.max(s);
    }
    if !(reach > 0.0) {
        return exact;
    }
    let allowed = 2.0 * grid.share * e / reach;
    let pow2 = 2f64.powi(allowed.log2().floor().clamp(-16.0, grid.coarsest) as i32);
    if pow2 > exact && allowed >= pow2 {
        pow2
    } else {
        exact
    }
}

/// How much of the budget [`budget_weight_step`] gives the weights' worst case, and the
/// coarsest grid it may choose (log₂).
#[derive(Clone, Copy)]
struct WeightGrid {
    share: f64,
    coarsest: f64,
}

/// The weight grid of every encode: an eighth of the budget, at most 1/256.
const WEIGHTS: WeightGrid = WeightGrid {
    share: 0.125,
    coarsest: -8.0,
};

/// The coarser grid also tried where a count's weights (`TRAK`) outweigh its residual: half
/// the budget, at most 1/16. The bound is a worst case (every target's rounding adding up at
/// the vertex that moves most), which coarse budgets leave far from the error the decoded
/// file measures (`--reorder --merge-copies` on the morph-only glb: facecap at 1 % 10,081 →
/// 8,386 bytes, ICT-FaceKit 35,050 → 33,305, the synthetic face at 1 % and 0.3 % 1,916 →
/// 1,812 and 2,162 → 2,069); at fine budgets it lost (the synthetic face at 0.03 % 3,553 →
/// 3,573, AnimatedMorphSphere at 0.1 % 2,001 → 2,086), so it is kept only where smaller.
const COARSE_WEIGHTS: WeightGrid = WeightGrid {
    share: 0.5,
    coarsest: -4.0,
};

/// `a()` and `b()` at once, `b` on another thread.
fn side_by_side<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    std::thread::scope(|sc| {
        let hb = sc.spawn(b);
        let ra = a();
        (
            ra,
            hb.join().unwrap_or_else(|p| std::panic::resume_unwind(p)),
        )
    })
}

/// Stored-basis step, 2^-14 (B lies in about [−0.4, 1.6]); its error is absorbed by the
/// residual when there is one.
const BASIS_STEP: f64 = 1.0 / 16384.0;

/// Encodes an animation. `progress` receives short stage descriptions.
///
/// With a budget, the rest positions may take [`REST_SHARE_EXPRESSIONS`] of it in
/// expressions mode and [`REST_SHARE`] in frames mode (the residual's search settles each
/// vertex within what the rest's error leaves); on small inputs (at most [`SMALL_INPUT`]
/// welded vertices × columns, where a whole encode takes well under a second) the larger
/// shares [`LARGE_REST_SHARES`] are also tried and the smallest file kept.
///
/// A vertex cache with a budget whose every frame lies on a coarse lattice of its own (MD2)
/// is also written in lattice mode (spec §4.12), which reproduces those positions exactly,
/// and the smaller file is kept.
///
/// # Errors
/// Geometry, constraint, solver and argument errors, each naming the problem.
pub fn encode(
    anim: &Animation,
    opts: &EncodeOptions,
    mut progress: impl FnMut(&str),
) -> Result<(Vec<u8>, EncodeReport)> {
    let best = encode_with_basis(anim, opts, &mut progress)?;
    let Some(budget) = opts.budget(best.1.error.diagonal) else {
        return Ok(best);
    };
    if mode_of(anim, opts)? != Mode::Frames {
        return Ok(best);
    }
    let Some(source) = crate::lattice::detect(anim) else {
        return Ok(best);
    };
    progress("every frame lies on a lattice of its own: the lattice-mode file");
    let sections = container::read_all(&best.0, &Limits::default())?;
    let model = FileModel::from_sections_as_numbered(&sections, &Limits::default())?;
    let (bytes, report) = best;
    let lm = crate::lattice::lattice_model(
        &model,
        &source,
        anim.vertex_count(),
        report.source_vertex.as_deref(),
    );
    let lattice = container::write(&lm.to_sections())?;
    if lattice.len() >= bytes.len() {
        return Ok((bytes, report));
    }
    let dec = Decoder::new(&lattice)?;
    let diag = report.error.diagonal;
    let error = match &report.decoded_vertex {
        Some(map) => measure_decoded_through(anim, &dec, diag, map)?,
        None => measure_decoded(anim, &dec, diag)?,
    };
    if error.max > budget {
        return Ok((bytes, report));
    }
    let mut trials = report.trials.clone();
    trials.push(Trial {
        control_points: 0,
        bytes: Some(lattice.len()),
        max_error: Some(error.max),
    });
    let report = EncodeReport {
        fixed: 0,
        control_points: 0,
        mode: Mode::Lattice,
        basis: BasisKind::Implicit,
        error,
        residual_step: 0.0,
        sections: dec.info().sections.clone(),
        file_bytes: lattice.len(),
        eq16_ratio: 0.0,
        trials,
        ..report
    };
    Ok((lattice, report))
}

/// [`encode`] with a basis (frames or expressions mode).
fn encode_with_basis(
    anim: &Animation,
    opts: &EncodeOptions,
    mut progress: impl FnMut(&str),
) -> Result<(Vec<u8>, EncodeReport)> {
    let mode = mode_of(anim, opts)?;
    let share = match mode {
        Mode::Expressions => REST_SHARE_EXPRESSIONS,
        Mode::Frames | Mode::Lattice => REST_SHARE,
    };
    // Moving corners of collapsed triangles leaves slivers, and a coarse grid makes thin
    // triangles of its own; where those make Q_UU lose its positive definiteness in floating
    // point, the grid is refined instead of nudged, then the rest's share is cut.
    let at = |share: f64, progress: &mut dyn FnMut(&str)| {
        let mut tries = vec![(share, true), (share, false)];
        let mut s = share / 4.0;
        while s >= REST_SHARE / 16.0 {
            tries.push((s, true));
            tries.push((s, false));
            s /= 4.0;
        }
        let mut last = None;
        for (share, nudge) in tries {
            match encode_at(anim, opts, share, nudge, progress) {
                Err(Error::Solver(why)) => {
                    progress(&format!(
                        "the rest grid at share {share} ({}) failed ({why}); trying a finer one",
                        if nudge { "nudged" } else { "refined" }
                    ));
                    last = Some(Error::Solver(why));
                }
                r => return r,
            }
        }
        Err(last.unwrap_or_else(|| Error::Solver("no rest grid to try".into())))
    };
    let first = at(share, &mut progress)?;
    let cols = match &anim.content {
        Content::Frames { frames, .. } => frames.len(),
        Content::Targets { deltas, .. } => deltas.len(),
    };
    if !opts.has_budget()
        || share >= LARGE_REST_SHARES[0]
        || !within(first.1.welded, cols, SMALL_INPUT)
    {
        return Ok(first);
    }
    let mut best = first;
    for share in LARGE_REST_SHARES {
        progress(&format!(
            "a larger share of the budget for the rest positions: {share}"
        ));
        if let Ok(next) = at(share, &mut progress) {
            if next.0.len() < best.0.len() {
                best = next;
            }
        }
    }
    Ok(best)
}

/// The parameter layout an encode uses: frames for a vertex cache, else the option's
/// (expressions by default).
fn mode_of(anim: &Animation, opts: &EncodeOptions) -> Result<Mode> {
    Ok(match (&anim.content, opts.mode) {
        (Content::Frames { .. }, Some(Mode::Expressions)) => {
            return Err(Error::InvalidArgument(
                "a vertex cache has no morph targets: use frames mode".into(),
            ));
        }
        (_, Some(Mode::Lattice)) => {
            return Err(Error::InvalidArgument(
                "lattice mode is the encoder's own choice for caches quantised frame by frame: ask for frames mode".into(),
            ));
        }
        (Content::Frames { .. }, _) => Mode::Frames,
        (Content::Targets { .. }, Some(m)) => m,
        (Content::Targets { .. }, None) => Mode::Expressions,
    })
}

/// The rest positions' share of the error budget in frames mode (their error is added once
/// to every frame): the grid step is `2·share·E/√3`, so the rest's error is at most
/// `share·E`. Measured at 0.1 % and 0.01 % with the residual's search: 1/8 gives the
/// smaller file on sydney and horse-gallop at 0.01 % (150.2 kB against 162.7 kB at 1/2 on
/// sydney).
pub const REST_SHARE: f64 = 0.125;

/// The share in expressions mode. Measured with the residual's search at 0.1 %:
/// ICT-FaceKit 116.1 kB at 1/2 against 131.1 kB at 1/8, facecap 29.3 kB against 30.7 kB.
pub const REST_SHARE_EXPRESSIONS: f64 = 0.5;

/// The shares also tried on small inputs, the smallest file kept. Meshes this small carry
/// few vertices per target, so their rest positions are a large part of the file, and the
/// residual's search holds each vertex within what the rest's actual error leaves
/// (RobotExpressive at 0.1 %: 2,314 bytes with 0.75 alone, 2,265 with these; the synthetic
/// face at 0.01 %: 5,211 → 4,971; 0.98 as well gained 0.3 % more).
pub const LARGE_REST_SHARES: [f64; 3] = [0.75, 0.9, 0.95];

/// Welded vertices × columns up to which [`encode`] tries the larger rest shares.
pub const SMALL_INPUT: usize = 50_000;

/// Welded vertices × columns up to which the control-point search tries the counts between
/// its doublings. Above [`SMALL_INPUT`] because the MD2 caches (faerie 366 × 198, sydney
/// 342 × 198) gain 2–3 % from them (faerie at 0.1 % 71,321 → 69,558 bytes, at 0.3 % 38,365
/// → 37,470; sydney at 0.3 % 28,009 → 27,253) while the larger rest shares gained them
/// nothing; below facecap (2,659 × 52), where no count between 768 and 1,435 beat 1,024.
pub const REFINE_INPUT: usize = 100_000;

/// Whether `welded` vertices × `cols` columns is at most `limit` ([`SMALL_INPUT`],
/// [`REFINE_INPUT`]).
fn within(welded: usize, cols: usize, limit: usize) -> bool {
    welded.saturating_mul(cols.max(1)) <= limit
}

fn encode_at(
    anim: &Animation,
    opts: &EncodeOptions,
    rest_share: f64,
    nudge: bool,
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<u8>, EncodeReport)> {
    let mode = mode_of(anim, opts)?;
    if opts.max_error.is_some() && opts.max_error_of_diagonal.is_some() {
        return Err(Error::InvalidArgument(
            "give the max error in model units or as a fraction of the diagonal, not both".into(),
        ));
    }
    for (e, what) in [
        (opts.max_error, "max error"),
        (
            opts.max_error_of_diagonal,
            "max error (fraction of the diagonal)",
        ),
    ] {
        if let Some(e) = e {
            if !(e > 0.0 && e.is_finite()) {
                return Err(Error::InvalidArgument(format!(
                    "{what} must be positive, got {e}"
                )));
            }
        }
    }
    if opts.control_points == Some(0) {
        return Err(Error::InvalidArgument(
            "the number of control points must be at least 1".into(),
        ));
    }
    anim.validate()?;
    progress("welding");
    let mut prep = prepare(anim, opts.weld)?;
    let mut surface = prep.surface;
    // Triangle order and rotation carry no meaning: the connectivity coder's preferred order
    // (a spiral that follows its edge FIFO, rotated onto the FIFO's edge) makes MESH small
    // (ICT-FaceKit: 31.2 kB against 110.5 kB in v1), unless the source's own triangle order
    // is what numbers its vertices: then that order, rotated onto the FIFO, leaves the map
    // almost free (the synthetic peer-dev face: 363 bytes against 719; facecap 2,306
    // against 2,371). Both are coded and the smaller kept. Set before the operator is
    // built, so the encoder's basis is the decoder's.
    let n = surface.vertex_count();
    {
        use crate::format::mesh::{canonical_order, coded_len, fifo_rotated, first_use_order};
        // The two orders, and below their costs, side by side (ICT-FaceKit: 0.2 s and 0.1 s
        // one after the other).
        let (spiral, own) = side_by_side(
            || canonical_order(&surface.triangles),
            || fifo_rotated(&surface.triangles, n),
        );
        let map = &surface.file_to_welded;
        // Reordered, the output follows each order's own first use, so the map it is
        // judged with is that sequence.
        let cost = |tris: &[[u32; 3]]| {
            if opts.reorder {
                let first = first_use_order(tris, n);
                let mut m = if opts.merge_copies {
                    (0..n as u32).collect()
                } else {
                    map.clone()
                };
                m.sort_by_key(|&w| first[w as usize]);
                coded_len(tris, &m, n)
            } else {
                coded_len(tris, map, n)
            }
        };
        let (own_cost, spiral_cost) = side_by_side(|| cost(&own), || cost(&spiral));
        surface.triangles = if own_cost < spiral_cost { own } else { spiral };
    }
    // Welded vertices numbered in that order's first use: each vertex a triangle introduces
    // is then the connectivity coder's "next" one (the output order, and so every output
    // file, is unchanged).
    let new_of_old = crate::format::mesh::first_use_order(&surface.triangles, n);
    surface.renumber(&new_of_old);
    // Reordered, output vertex i is source vertex `source_of[i]`: the source's vertices
    // sorted by their welded vertex (seam copies in the source's order), so every map
    // entry is the decoder's cheapest kind (spec §4.2: `lowest`, or `prev` for a copy).
    // With the copies merged, output vertex i is welded vertex i (its first source vertex)
    // and the map is the identity.
    let source_vertices = anim.vertex_count();
    let reordered;
    let (anim, source_of, new_of) = if opts.reorder {
        let (source_of, new_of) = if opts.merge_copies {
            let n = surface.vertex_count() as u32;
            let new_of = std::mem::replace(&mut surface.file_to_welded, (0..n).collect());
            let source_of = std::mem::replace(&mut surface.welded_to_file, (0..n).collect());
            (source_of, new_of)
        } else {
            let mut source_of: Vec<u32> = (0..anim.vertex_count() as u32).collect();
            source_of.sort_by_key(|&o| surface.file_to_welded[o as usize]);
            let mut new_of = vec![0u32; source_of.len()];
            for (i, &o) in source_of.iter().enumerate() {
                new_of[o as usize] = i as u32;
            }
            surface.file_to_welded = source_of
                .iter()
                .map(|&o| surface.file_to_welded[o as usize])
                .collect();
            for f in &mut surface.welded_to_file {
                *f = new_of[*f as usize];
            }
            (source_of, new_of)
        };
        reordered = anim.remapped(&source_of, &new_of);
        (&reordered, Some(source_of), Some(new_of))
    } else {
        (anim, None, None)
    };
    // Vertex indices the caller gave (control points, fixed vertices, landmarks) name the
    // source's vertices; an index out of range stays out of range for the check below.
    let given_index = |v: &[u32]| -> Vec<u32> {
        match &new_of {
            Some(no) => v
                .iter()
                .map(|&x| no.get(x as usize).copied().unwrap_or(x))
                .collect(),
            None => v.to_vec(),
        }
    };
    let mut d = Mat::<f64>::zeros(n, prep.d.ncols());
    for (w, &x) in new_of_old.iter().enumerate() {
        for c in 0..d.ncols() {
            d[(x as usize, c)] = prep.d[(w, c)];
        }
    }
    prep.d = d;
    // Every candidate is measured against the same original frames: compute them once when
    // they fit in 256 MiB (ICT-FaceKit's 335 frames: 215 MB), else per measurement. The
    // diagonal is bounded on them (blending every frame again took 0.27 s there).
    let fc = anim.frame_count();
    progress("original frames");
    let frames: Option<Vec<f64>> = (fc > 0
        && fc.saturating_mul(anim.vertex_count()).saturating_mul(24) <= 256 << 20)
        .then(|| original_frames(anim));
    let diag = anim.diagonal_over(frames.as_deref());
    if !diag.is_finite() {
        return Err(Error::input(
            anim.source.clone(),
            format!("the animation's extent overflows ({diag})"),
        ));
    }
    // From here on the bound is in model units.
    let resolved;
    let opts = match opts.max_error_of_diagonal {
        Some(r) => {
            resolved = EncodeOptions {
                max_error: Some(r * diag),
                max_error_of_diagonal: None,
                ..opts.clone()
            };
            &resolved
        }
        None => opts,
    };
    // Decoded positions are f32: a bound finer than their rounding cannot be met, and
    // chasing it only overflows the parameter integers.
    if let Some(e) = opts.max_error {
        let reach = anim
            .rest
            .iter()
            .flatten()
            .fold(0.0f64, |m, x| m.max(x.abs()))
            .max(diag);
        let floor = reach * f64::from(f32::EPSILON);
        if e < floor {
            return Err(Error::InvalidArgument(format!(
                "max error {e:.3e} is below the f32 precision of the decoded positions ({floor:.3e} for coordinates up to {reach:.3e}); the finest bound fxz can keep is {:.2e} % of the diagonal",
                100.0 * floor / diag.max(f64::MIN_POSITIVE)
            )));
        }
    }
    if anim.frame_count() == 0 && mode == Mode::Frames {
        return Err(Error::InvalidArgument(
            "frames mode needs at least one frame".into(),
        ));
    }
    // Columns to fit: targets, or every frame's displacement.
    let d = if mode == Mode::Frames && matches!(anim.content, Content::Targets { .. }) {
        let fc = anim.frame_count();
        let mut d = Mat::<f64>::zeros(n, 3 * fc);
        for f in 0..fc {
            let disp = anim.frame_displacement(f);
            for (w, &fi) in surface.welded_to_file.iter().enumerate() {
                for a in 0..3 {
                    d[(w, 3 * f + a)] = disp[3 * fi as usize + a];
                }
            }
        }
        d
    } else {
        prep.d
    };

    // Rest grid: 2^-20 of the diagonal (≈1e-6) without a budget. With one, the rest error
    // (at most √3/2 of the step, added once to every frame) may take `rest_share` of the
    // budget: step = 2·share·E/√3. Finer wherever a triangle would collapse to a point.
    let fine = diag.max(f64::MIN_POSITIVE) / (1u64 << 20) as f64;
    let mut pos_step = match opts.max_error {
        Some(e) => (2.0 * rest_share * e / 3f64.sqrt()).max(fine),
        None => fine,
    };
    // A source saved on a grid coarser than that (three.js Horse: 0.1 units, 0.025 % of its
    // diagonal) is stored on its own grid: coarser and exact, so the rest takes none of the
    // budget. Its lowest corner is a grid point, and so the origin.
    let mut source_grid = opts
        .max_error
        .and_then(|_| {
            crate::lattice::common_grid(
                &surface.positions,
                crate::lattice::LATTICE_TOLERANCE * diag,
            )
        })
        .filter(|&g| g > pos_step);
    let budget_step = pos_step;
    if let Some(g) = source_grid {
        pos_step = g;
    }
    let origin = lower_corner(&surface.positions);
    // Bounded: at most ~160 halvings reach 1e-12 of the diagonal from any budget.
    let mut refinements = 0;
    let (pos_q, qsurface) = loop {
        refinements += 1;
        let mut q: Vec<i64> = surface
            .positions
            .iter()
            .flat_map(|p| (0..3).map(move |a| quantize(p[a] - origin[a], pos_step)))
            .collect();
        if source_grid.is_none() {
            snap_copies(
                &mut q,
                &surface.positions,
                origin,
                pos_step,
                &surface.triangles,
            );
        }
        // Without a budget the grid is refined instead, down to its floor, where only corners
        // that share one position are left: those are nudged there.
        let nudged = nudge
            && (opts.max_error.is_some() || pos_step < diag * 2e-12)
            && nudge_collapsed(
                &mut q,
                &surface.positions,
                origin,
                pos_step,
                &surface.triangles,
            );
        // The source's own grid is kept because it is exact: a corner nudged a step of it
        // (a triangle whose corners share one position) is not, and that step may be far
        // beyond the budget, so such a rest goes onto the budget's grid instead.
        if nudged && source_grid.is_some() {
            source_grid = None;
            pos_step = budget_step;
            refinements = 0;
            continue;
        }
        let deq: Vec<[f64; 3]> = q
            .chunks_exact(3)
            .map(|c| {
                [
                    origin[0] + dequantize(c[0], pos_step),
                    origin[1] + dequantize(c[1], pos_step),
                    origin[2] + dequantize(c[2], pos_step),
                ]
            })
            .collect();
        // The basis floors thin triangles' areas (spec §5 rule 1), so only a triangle whose
        // corners all land on one grid point leaves it undefined.
        let ok = surface
            .triangles
            .iter()
            .all(|t| floored_double_area(t.map(|v| deq[v as usize])).0 > 0.0);
        if ok || pos_step < diag * 1e-12 || refinements > 160 {
            progress(&format!(
                "rest grid step {pos_step:.4e} ({} halvings, {} nudged{})",
                refinements - 1,
                if nudged { "some corners" } else { "none" },
                if source_grid.is_some() {
                    ", the source's own grid"
                } else {
                    ""
                }
            ));
            let mut s = surface.clone();
            s.positions = deq;
            break (q, s);
        }
        // Halve (not /16): the coarsest grid that keeps every triangle is the cheapest.
        pos_step /= 2.0;
    };

    progress("operator and symbolic factorisation");
    let solver = BasisSolver::new(&qsurface, opts.energy)?;
    let mut fixed = match &opts.fixed {
        FixedChoice::Auto(tol) => fixed_static(&qsurface, &d, *tol),
        FixedChoice::None => Vec::new(),
        FixedChoice::Given(v) => map_file_vertices(&surface, &given_index(v), "fixed vertex")?,
        FixedChoice::Paper { nose_tip, forehead } => {
            let w = map_file_vertices(&surface, &given_index(&[*nose_tip, *forehead]), "landmark")?;
            fixed_paper(&qsurface, w[0], w[1])?
        }
    };
    fixed.sort_unstable();
    fixed.dedup();
    // A static animation (or one frame equal to the rest) leaves every vertex "static":
    // nothing would be left to carry a control point. Nothing moves, so nothing needs holding
    // either: free them all, and the parameters come out zero.
    if matches!(opts.fixed, FixedChoice::Auto(_)) && fixed.len() >= n {
        fixed.clear();
    }
    let given = match &opts.handles {
        Some(h) => {
            let w = map_file_vertices(&surface, &given_index(h), "control point")?;
            let is_handle: std::collections::HashSet<u32> = w.iter().copied().collect();
            fixed.retain(|f| !is_handle.contains(f));
            // Given control points (landmarks) usually sit on the face alone. A component with
            // none of them (eyeballs, teeth) is held fixed as a whole: the basis cannot move it,
            // and the residual layer, when there is one, carries its motion.
            fixed.extend(crate::solve::select::unconstrained_components(
                &qsurface, &w,
            ));
            fixed.sort_unstable();
            fixed.dedup();
            Some(w)
        }
        None => None,
    };

    let tracks = match (&anim.content, mode) {
        (
            Content::Targets {
                weights, deltas, ..
            },
            Mode::Expressions,
        ) => Some((weights, deltas, weight_step(weights))),
        _ => None,
    };
    let weights_on = |grid: WeightGrid| -> Option<Quantised> {
        let (weights, deltas, exact) = tracks?;
        let step = budget_weight_step(exact, deltas, opts.max_error, grid);
        Some(Quantised {
            step,
            q: weights
                .iter()
                .flatten()
                .map(|&w| quantize(w as f64, step))
                .collect(),
        })
    };
    let weights_q = weights_on(WEIGHTS);
    // The coarser grid, where it differs (a lossless grid coarser than both, or no budget,
    // leaves one choice).
    let coarse_weights =
        weights_on(COARSE_WEIGHTS).filter(|c| weights_q.as_ref().is_some_and(|w| w.step != c.step));

    // With a budget and no count given, the search starts where the file is smallest on
    // most corpus files, then doubles the count while the file shrinks, and halves it instead
    // when the first doubling does not pay: the file size is, in every corpus file
    // measured, unimodal in m. 512 first where the surface is large enough (opening costs
    // nothing per control point in expressions mode, which solves for the targets directly).
    // Going up pays at fine budgets and on small meshes (ICT-FaceKit at 0.1 %: 113.3 kB at
    // 512, 102.3 kB at 1024; facecap at 0.03 %: 47.9 kB at 256, 43.9 kB at 512; three.js
    // Horse at 0.1 %: 9.2 kB at 128, 9.0 kB at 256). Counts stay within the decoder's
    // default limits with room to spare (dense arrays at most half of
    // `Limits::max_dense_elements`), and below three quarters of the moving vertices.
    // Under a budget (resolved to model units above).
    let budgeted = opts.max_error.is_some();
    let search = given.is_none() && opts.control_points.is_none() && budgeted;
    // The most control points the decoder's limits leave room for, and the search's cap.
    let room = {
        let lim = Limits::default();
        let cols = (d.ncols() / 3).max(1);
        let dense = (lim.max_dense_elements / 2).saturating_sub((3 * n * cols) as u64);
        (lim.max_control_points as usize)
            .min(usize::try_from(dense / n.max(1) as u64).unwrap_or(usize::MAX))
    };
    let cap = (n.saturating_sub(fixed.len()) * 3 / 4).min(room);
    let first = match (given.as_ref(), opts.control_points, opts.max_error) {
        (Some(h), _, _) => h.len(),
        (None, Some(m), _) => m,
        (None, None, Some(_)) => [512usize, 256, 128, 64, 32]
            .into_iter()
            .find(|&m| m <= n / 8 || (m <= n / 2 && m <= 256))
            .unwrap_or(32),
        (None, None, None) => 128,
    };
    // Where the search can double only once (2·first ≤ cap < 4·first), it tries the same
    // counts from the top in expressions mode: the doubled count, then the first, then
    // halving while that pays — as doubling from the first would, but the count that usually
    // wins comes first, and with its file to beat the other's attempts stop once they cannot
    // (ICT-FaceKit at 0.1 %: m = 512 stops after two of its three attempts). Frames mode
    // keeps the smaller count first: its first count also tries two parameter steps.
    let from_top = search && mode == Mode::Expressions && 2 * first <= cap && 4 * first > cap;
    let first = if from_top { 2 * first } else { first };
    let references = if mode == Mode::Frames {
        column_references(&d)
    } else {
        Vec::new()
    };
    let mirror = if mode == Mode::Expressions {
        mirror_plane(&pos_q, &d)
    } else {
        None
    };
    // The rest's mirror is searched once for the many files written from this rest.
    let rest_symmetry = crate::format::rest::symmetry(&pos_q);
    let rest_section = std::sync::OnceLock::new();
    let ctx = Ctx {
        anim,
        references: &references,
        mirror,
        rest_symmetry: &rest_symmetry,
        rest_section: &rest_section,
        frames: frames.as_deref(),
        surface: &surface,
        qsurface: &qsurface,
        d: &d,
        mode,
        opts,
        pos_q: &pos_q,
        origin,
        pos_step,
        weights_q: &weights_q,
        diag,
        n,
    };
    // The coarser weight grid's context, tried at the first count whose weights outweigh
    // its residual ([`COARSE_WEIGHTS`]); the counts after that one use the grid that won.
    let coarse_ctx = coarse_weights.as_ref().map(|_| Ctx {
        weights_q: &coarse_weights,
        ..ctx
    });
    // Until it is tried, the coarser grid's context; then none, and `chosen` the winner's.
    let mut coarse_pending = coarse_ctx.as_ref();
    let mut chosen = &ctx;
    // The best file so far: its bytes, control points, residual step, constraints and
    // parameter step factor (the last two to code it again, below).
    let mut best: Option<(Vec<u8>, usize, f64, Constraints, f64)> = None;
    let mut trials = Vec::new();
    // The parameter step as a multiple of the residual step. Expressions mode: 1 (0.5 and
    // 1.5–2 gave larger files on ICT-FaceKit at 0.1 %: 110.7 kB at 1.5 against 102.3 kB), and 2 as
    // well from the first count whose parameters outweigh its residual (`widen`): fine budgets,
    // where parameters take half the file (three.js Horse at 0.01 %: 19.9 → 19.1 kB; facecap
    // 66.5 → 65.1 kB). Frames mode: 1/2 keeps the residual's frame-to-frame prediction clean
    // on some caches (horse-gallop at 0.1 %: 113.5 kB against 122.6 kB at 1), not on others
    // (sydney 58.5 kB against 56.5 kB, faerie at 0.03 % 132.9 kB against 129.1 kB), so the
    // search tries both at its first count. The winner is kept for the other counts. A count
    // given by the caller is such a first count too: with a budget its factors are tried
    // alike (faerie at 0.1 %, `--control-points 128`: 75,989 bytes at 1/2 alone, 71,321 as
    // the search codes that count).
    let mut factors: Vec<f64> = match mode {
        Mode::Frames if budgeted => vec![0.5, 1.0],
        Mode::Frames | Mode::Lattice => vec![0.5],
        Mode::Expressions => vec![1.0],
    };
    let mut widen = budgeted && mode == Mode::Expressions;
    // Frames mode, after 1/2 and 1 at the first count: 2 as well where the better file's
    // residual outweighs its parameters (fine budgets: faerie at 0.03 % 129.1 → 125.7 kB,
    // sydney at 0.01 % 147.3 → 145.2 kB; at 0.3 % faerie's parameters outweigh its residual,
    // and 2 gave 49.5 kB against 40.8 kB).
    let mut widen_frames = budgeted && mode == Mode::Frames;
    // Direction of the search: +1 doubling, −1 halving; `improved_up` once a doubling won.
    let mut up = true;
    let mut improved_up = false;
    // The count of every moving vertex, once the search tried it ([`every_moving_vertex`]);
    // the search ends there.
    let mut every: Option<usize> = None;
    // Inputs up to REFINE_INPUT refine the search between its counts.
    let refine = search && within(n, d.ncols() / 3, REFINE_INPUT);
    // On those inputs the halving takes one step past the first count that does not pay:
    // the file's size is not smooth in the count (RobotExpressive at 1 %, `--reorder
    // --merge-copies`: 106 control points 1,443 bytes, 64 no smaller, 32 1,424).
    let mut spare_halving = refine;
    // Once the every-vertex count or the counts between are reached, the doubling and
    // halving have ended: each count after that ends where it is and the next is chosen anew.
    let mut search_over = false;
    let mut next = Some(first);
    // Expressions mode under a budget with an implicit, unweighted basis reads the basis
    // only through `B̂ P̂`: the selection's grown span gives the fit, the set's solver the
    // products, and the basis is never formed (ICT-FaceKit at 0.1 %: its 1,024 solves and
    // Gram matrix, 1.2 s, against the span's last extension).
    let fit_in_span = mode == Mode::Expressions
        && opts.basis == BasisKind::Implicit
        && !opts.area_weighted
        && budgeted;
    // A count's control points (chosen, or given), their basis, and the fit against it.
    let prepare = |count: usize, report: &mut dyn FnMut(usize, usize)| -> Result<Prepared> {
        let (c, basis) = match &given {
            Some(h) => {
                let c = Constraints {
                    handles: h.clone(),
                    fixed: fixed.clone(),
                };
                let basis = solver.basis(&qsurface, &c)?;
                (c, basis)
            }
            // Every moving vertex a control point ([`every_moving_vertex`]): nothing to
            // choose, and the basis is the identity on them, so P is the data there.
            None if count + fixed.len() == n => {
                let c = Constraints {
                    handles: (0..n as u32)
                        .filter(|v| fixed.binary_search(v).is_err())
                        .collect(),
                    fixed: fixed.clone(),
                };
                if fit_in_span {
                    let h = &c.handles;
                    let p = Mat::from_fn(h.len(), d.ncols(), |k, j| d[(h[k] as usize, j)]);
                    let cs = solver.constrained(&qsurface, &c)?;
                    return Ok((c, Source::Solver(Box::new(cs)), Fitted { stored: None, p }));
                }
                let basis = solver.basis(&qsurface, &c)?;
                (c, basis)
            }
            None => {
                let sel = choose_fitted(
                    &qsurface,
                    &solver,
                    &d,
                    fixed.clone(),
                    SelectOptions {
                        count,
                        area_weighted: opts.area_weighted,
                        ..Default::default()
                    },
                    fit_in_span,
                    report,
                )?;
                // Ascending, so CTRL can code each vertex's role (§4.4 kind 1; as lists, the
                // deltas would be small and positive). The column order is in no equation,
                // and the selection's basis (or fit) follows it instead of being solved again.
                let h = &sel.constraints.handles;
                let mut order: Vec<usize> = (0..h.len()).collect();
                order.sort_unstable_by_key(|&k| h[k]);
                let c = Constraints {
                    handles: order.iter().map(|&k| h[k]).collect(),
                    fixed: sel.constraints.fixed,
                };
                match sel.fit {
                    // Expressions mode under a budget reads the basis only through its
                    // products with P̂, which the set's solver gives a column a solve.
                    Fit::Parameters(p) => {
                        let p = Mat::from_fn(p.nrows(), p.ncols(), |k, j| p[(order[k], j)]);
                        let cs = solver.constrained(&qsurface, &c)?;
                        return Ok((c, Source::Solver(Box::new(cs)), Fitted { stored: None, p }));
                    }
                    Fit::Basis(b) => (c, b.into_columns(&order)),
                }
            }
        };
        let fitted = ctx.fit(&basis)?;
        Ok((c, Source::Basis(basis), fitted))
    };
    // The best file as a decoder opens it, and its error measured on every frame.
    let verify = |bytes: &[u8]| -> Result<(Decoder, ErrorReport)> {
        let dec = Decoder::new(bytes)?;
        let error = measure_against(
            anim,
            frames.as_deref(),
            &dec,
            diag,
            ErrorAccumulator::new,
            1,
            None,
        )?;
        Ok((dec, error))
    };
    let verified = std::thread::scope(|sc| -> Result<Option<(Decoder, ErrorReport)>> {
        // The best file so far, verified on another thread while the next count's attempts
        // run (they leave part of the machine idle; ICT-FaceKit at 0.1 %: 0.45 s), with its
        // length to tell whether it stayed the best (a new best is always shorter).
        let mut verifying: Option<(usize, std::thread::ScopedJoinHandle<'_, _>)> = None;
        let mut ahead: Option<(usize, std::thread::ScopedJoinHandle<'_, Result<Prepared>>)> = None;
        loop {
            // After the search: every moving vertex a control point, where that may pay (once:
            // after that count `next` stays empty and `every` is set).
            if next.is_none() && every.is_none() {
                if let Some((all, resi, rest)) =
                    every_moving_vertex(search, mode, n - fixed.len(), (cap, room), &best, &trials)
                {
                    progress(&format!(
                        "RESI {resi} bytes against CTRL + PARM {rest}: every moving vertex a control point (m = {all}) too"
                    ));
                    (next, every) = (Some(all), Some(all));
                    search_over = true;
                    // Its parameters carry the whole displacement, on the residual's step
                    // (twice that, the winner's step at Horse's top count, leaves their
                    // rounding over the budget and the residual full: 15,397 against 14,113
                    // bytes at 0.01 %).
                    factors = vec![1.0];
                }
            }
            // Then, on small inputs, the counts between the best and its tried neighbours
            // ([`between_count`]); each ends there and the next is chosen again.
            if let (None, true, Some(b)) = (next, refine, &best) {
                next = (Some(b.1) != every)
                    .then(|| between_count(b.1, &trials))
                    .flatten();
                if let Some(m) = next {
                    progress(&format!(
                        "m = {m}: between the best count ({}) and its tried neighbours",
                        b.1
                    ));
                    search_over = true;
                    factors = vec![b.4];
                }
            }
            let Some(m) = next else { break };
            // After the first count the search's next is certain whatever its file (the
            // doubled count where the cap allows, else the first halved): its control points
            // are chosen and fitted on another thread from the start, beside the first
            // count's selection and attempts, which keep only part of the machine busy
            // (ICT-FaceKit at 0.1 %: m = 1024's beside m = 512's attempts, 14.2 → 12.6 s;
            // from the start rather than after the selection, no change measured within the
            // runs' noise, 6.6 s either way).
            // From the top the halved count is tried only where the top's file says it
            // can win (below), so it is not prepared ahead: beside the top count's
            // selection and attempts it took half the machine (ICT-FaceKit at 0.1 %,
            // where it never wins: 9.5–10.5 s against 6.3 s with the top count alone).
            if given.is_none() && m == first && !from_top {
                let (mut up, mut spare) = (up, spare_halving);
                let state = (&mut up, &mut spare);
                if let Some(count) = step_count(search, state, improved_up, first, m, cap, true) {
                    ahead = Some((count, sc.spawn(move || prepare(count, &mut |_, _| {}))));
                }
            }
            progress(&format!("m = {m}: control points, basis and fit"));
            let (c, basis, fitted) = match ahead.take_if(|(count, _)| *count == m) {
                Some((_, h)) => {
                    progress(&format!(
                        "m = {m}: control points chosen and fitted during the previous count's attempts"
                    ));
                    h.join().unwrap_or_else(|_| {
                        Err(Error::Solver("the control-point thread panicked".into()))
                    })?
                }
                None => prepare(m, &mut |have, want| {
                    progress(&format!("m = {m}: control points {have} of {want}"))
                })?,
            };
            let mut result: Option<(Attempted, f64)> = None;
            // Frames mode: the better of 1/2 and 1, for the counts after a first won by 2.
            let mut runner_up: Option<f64> = None;
            let mut tried = 0;
            while let Some(&pk) = factors.get(tried) {
                tried += 1;
                // The count of every moving vertex is not cut short by the best file: its
                // residual is all but empty, so its file shrinks as the step gets finer (the
                // parameters' rounding then stays within the budget alone; three.js Horse at
                // 0.01 %: 15,397 bytes at its second step, 14,113 at the finer third).
                let beat = [
                    best.as_ref()
                        .map(|b| b.0.len())
                        .filter(|_| every != Some(m)),
                    result.as_ref().map(|r| r.0.0.len()),
                ]
                .into_iter()
                .flatten()
                .min();
                let label = if factors.len() > 1 {
                    format!("m = {m}, parameter step {pk} × the residual's")
                } else {
                    format!("m = {m}")
                };
                if let Some(r) = chosen.encode_with(&c, &basis, &fitted, beat, pk, &mut |s| {
                    progress(&format!("{label}: {s}"))
                })? {
                    if widen {
                        let [_, parm, resi, _] = section_bytes(&r.0);
                        if parm > resi {
                            factors.push(2.0 * pk);
                            widen = false;
                        }
                    }
                    if result.as_ref().is_none_or(|x| r.0.len() < x.0.0.len()) {
                        result = Some((r, pk));
                    }
                }
                if widen_frames && tried == 2 {
                    widen_frames = false;
                    runner_up = result.as_ref().map(|r| r.1);
                    if let Some(((b, _, _), _)) = &result {
                        let [_, parm, resi, _] = section_bytes(b);
                        if resi > parm {
                            factors.push(2.0);
                        }
                    }
                }
            }
            // Where this count's weights outweigh its residual, the coarser weight grid is
            // coded too at its best parameter step, and the smaller file kept.
            if let (Some(cc), Some(((b, ..), pk))) = (coarse_pending, &result) {
                let [_, _, resi, trak] = section_bytes(b);
                if trak >= resi {
                    coarse_pending = None;
                    let pk = *pk;
                    let beat = best.as_ref().map_or(b.len(), |x| x.0.len().min(b.len()));
                    progress(&format!(
                        "m = {m}: TRAK {trak} bytes outweighs RESI {resi}: the weights on a coarser grid too"
                    ));
                    if let Some(r) =
                        cc.encode_with(&c, &basis, &fitted, Some(beat), pk, &mut |s| {
                            progress(&format!("m = {m}, coarser weights: {s}"))
                        })?
                    {
                        if r.0.len() < beat {
                            progress(&format!(
                                "m = {m}: the coarser weight grid wins, {} bytes against {beat}",
                                r.0.len()
                            ));
                            result = Some((r, pk));
                            chosen = cc;
                        }
                    }
                }
            }
            if let Some((_, pk)) = &result {
                // A step of 2 that won at the first count need not win at the next (face-poses
                // at 0.03 %: 2 at m = 512, then 191.8 kB at m = 1024 against 186.3 kB with 1/2
                // or 1), so the better of those is tried there too.
                factors = match runner_up {
                    Some(other) if *pk == 2.0 => vec![*pk, other],
                    _ => vec![*pk],
                };
            }
            let Some(((bytes, max_err, step), pk)) = result else {
                trials.push(Trial {
                    control_points: c.handles.len(),
                    bytes: None,
                    max_error: None,
                });
                next = (!search_over)
                    .then(|| {
                        let state = (&mut up, &mut spare_halving);
                        step_count(search, state, improved_up, first, m, cap, false)
                    })
                    .flatten();
                continue;
            };
            trials.push(Trial {
                control_points: c.handles.len(),
                bytes: Some(bytes.len()),
                max_error: Some(max_err),
            });
            let smaller = best.as_ref().is_none_or(|b| bytes.len() < b.0.len());
            if smaller {
                improved_up |= up && m > first;
                best = Some((bytes, c.handles.len(), step, c, pk));
            }
            next = (!search_over)
                .then(|| {
                    let state = (&mut up, &mut spare_halving);
                    step_count(search, state, improved_up, first, m, cap, smaller)
                })
                .flatten();
            // Halving roughly halves `CTRL` and `PARM` and grows `RESI`: where the top's
            // `RESI` outweighs the other two, the residual is no longer mostly zero and the
            // halved count's grew by more than they saved in every measurement (ICT-FaceKit,
            // m = 512 against 1024: `RESI` +50 % at 0.3 %, +88 % at 0.1 %, +45–57 % at 0.03
            // and 0.01 %; it wins only at 1 %, +11 %, where `CTRL` + `PARM` are 3,316 bytes
            // against `RESI`'s 2,646; three.js Horse, m = 128 against 256, never has `RESI`
            // the larger). `PARM` alone against `RESI` would have skipped ICT-FaceKit's 1 %.
            // Only a clear margin counts: with `PARM`'s mirror (spec §4.6) ICT-FaceKit's 1 %
            // top came to `RESI` 3,171 against 3,115, and its halved count still won (34,221
            // → 33,337 bytes); at 0.1 % the margin is 16,906 against 14,632.
            const CLEARLY: f64 = 1.1;
            if let (true, Some((b, ..))) = (from_top && m == first, &best) {
                if let Some((resi, rest)) = residual_outweighs_parameters(b)
                    .filter(|&(resi, rest)| resi as f64 > CLEARLY * rest as f64)
                {
                    progress(&format!(
                        "m = {m}: RESI {resi} bytes outweighs CTRL + PARM {rest}: no smaller count is tried"
                    ));
                    next = None;
                }
            }
            if let (true, Some(_), Some((b, ..))) = (smaller, next, &best) {
                progress(&format!(
                    "m = {m}: measuring the decoded file beside the next count's attempts"
                ));
                let file = b.clone();
                // A file it replaces is still measured to the end (joined with the scope).
                verifying = Some((b.len(), sc.spawn(move || verify(&file))));
            }
        }
        match (verifying, &best) {
            (Some((len, h)), Some((bytes, ..))) if len == bytes.len() => h
                .join()
                .unwrap_or_else(|_| Err(Error::Solver("the measuring thread panicked".into())))
                .map(Some),
            _ => Ok(None),
        }
    })?;
    let Some((mut bytes, m, mut residual_step, c, pk)) = best else {
        return Err(Error::InvalidArgument(
            "no control-point count to try".into(),
        ));
    };
    let (mut dec, mut error) = match verified {
        Some(v) => v,
        None => {
            progress("measuring the decoded file");
            verify(&bytes)?
        }
    };
    if let Some(e) = opts.max_error {
        // The decoder solves for its basis its own way (a fresh factorisation, its vertices
        // in output order), and where slivers make the system ill-conditioned its basis
        // differs from the encoder's by more than the budget's margin (chickenCrossing at
        // 0.1 %, its collapsed corners nudged: 1.9078e-2 against the budget 1.9069e-2). In
        // frames mode the decoder reconstructs through that basis, so the count is coded
        // again with it, read back from the file the decoder opened: its measurement is
        // then the decoder's own (a smaller file than the finer rest grid this fell back on
        // before, 118,708 bytes there).
        if error.max > e && mode == Mode::Frames && opts.basis == BasisKind::Implicit {
            progress(&format!(
                "the decoder's own basis gives max error {:.4e}, over the budget {e:.4e}: m = {m} again with that basis",
                error.max
            ));
            let output_order = crate::format::output_order(&surface.file_to_welded, n);
            let b = dec.basis()?;
            let rows = output_order
                .iter()
                .flat_map(|&x| b.row(x as usize).iter().copied())
                .collect();
            let basis = Basis::from_row_major(n, b.cols(), rows);
            let fitted = ctx.fit(&basis)?;
            if let Some((file, _, step)) =
                ctx.encode_with(&c, &Source::Basis(basis), &fitted, None, pk, &mut |s| {
                    progress(&format!("m = {m}, the decoder's basis: {s}"))
                })?
            {
                (dec, error) = verify(&file)?;
                (bytes, residual_step) = (file, step);
                if let Some(t) = trials.iter_mut().rev().find(|t| t.control_points == m) {
                    (t.bytes, t.max_error) = (Some(bytes.len()), Some(error.max));
                }
            }
        }
        if error.max > e {
            return Err(Error::Solver(format!(
                "the decoder's own basis gives max error {:.4e}, over the budget {e:.4e}, though the encoder's met it: please report this file",
                error.max
            )));
        }
    }
    let info = dec.info();
    let cols = if mode == Mode::Frames {
        anim.frame_count()
    } else {
        dec.target_count()
    };
    let frames_for_raw = anim.frame_count().max(1);
    let report = EncodeReport {
        vertices: source_vertices,
        welded: n,
        fixed: info.fixed_count,
        control_points: m,
        mode,
        basis: opts.basis,
        frames: anim.frame_count(),
        targets: dec.target_count(),
        error,
        residual_step,
        sections: info.sections.clone(),
        file_bytes: bytes.len(),
        raw_f32_bytes: frames_for_raw * source_vertices * 12,
        eq16_ratio: m as f64 / source_vertices as f64 + (m as f64 / cols.max(1) as f64) / 3.0,
        trials,
        warnings: surface.warnings.iter().map(|w| w.to_string()).collect(),
        source_vertex: source_of,
        decoded_vertex: new_of,
    };
    Ok((bytes, report))
}

/// A count's basis as the decoder has it and the least-squares parameters against it.
struct Fitted {
    /// A stored basis: its integers and their dequantised values (`None`: implicit, the
    /// decoder rebuilds the encoder's basis).
    stored: Option<(Quantised, Basis)>,
    /// P, m × 3·columns.
    p: Mat<f64>,
}

/// What a count's predictions `B̂ P̂` are computed from: its basis, or, where the selection
/// fitted the parameters without forming one, the solver of its constraint set (one solve a
/// column, as the decoder reconstructs targets).
enum Source {
    /// The count's basis.
    Basis(Basis),
    /// The constraint set's solver (boxed: the factor's arrays are large).
    Solver(Box<crate::solve::ConstrainedSolver>),
}

impl Source {
    /// `B · P` for `cols` parameter columns (m × cols, column-major): welded × cols.
    fn times(&self, p: &[f64], cols: usize) -> Result<Mat<f64>> {
        match self {
            Source::Basis(b) => Ok(b.times(p, cols)),
            Source::Solver(s) => {
                let rows = s.apply(p, cols)?;
                let n = rows.len() / cols.max(1);
                Ok(Mat::from_fn(n, cols, |i, j| rows[i * cols + j]))
            }
        }
    }

    /// The basis itself, solved for if the source is a solver (the paths that need it
    /// whole — no budget, frames mode, a stored basis — are given one).
    fn basis(&self) -> Result<std::borrow::Cow<'_, Basis>> {
        match self {
            Source::Basis(b) => Ok(std::borrow::Cow::Borrowed(b)),
            Source::Solver(s) => s.basis().map(std::borrow::Cow::Owned),
        }
    }
}

/// A count ready for its attempts: constraints, what its predictions come from, fit.
type Prepared = (Constraints, Source, Fitted);

/// The stored sizes of the file's `CTRL`, `PARM`, `RESI` and `TRAK` sections (an encoder's own
/// file, so its table reads; 0 for a section it lacks or a table that does not read).
fn section_bytes(file: &[u8]) -> [u64; 4] {
    let Ok((_, table)) = container::read_table(file, &crate::limits::Limits::default()) else {
        return [0; 4];
    };
    [b"CTRL", b"PARM", b"RESI", b"TRAK"].map(|tag| {
        table
            .iter()
            .find(|e| &e.tag == tag)
            .map_or(0, |e| e.stored_len)
    })
}

/// `RESI`'s stored bytes and `CTRL` + `PARM`'s, where the first is the larger: the residual
/// is then no longer mostly zero, which decides both whether a halved count is tried from
/// the top and whether a passing step is followed by a finer one.
fn residual_outweighs_parameters(file: &[u8]) -> Option<(u64, u64)> {
    let [ctrl, parm, resi, _] = section_bytes(file);
    (resi > ctrl + parm).then_some((resi, ctrl + parm))
}

/// The count tried after the search (with the best file's `RESI` and `CTRL` + `PARM` bytes)
/// where every moving vertex can be a control point and the search could not get there:
/// the basis is then the identity on the moving vertices,
/// `PARM` carries every target's displacement and `RESI` is all but empty. On small meshes at
/// fine budgets that is the smaller file, since `PARM`'s parent prediction and contexts code
/// a displacement more cheaply than a basis' ripples plus a residual (`--reorder
/// --merge-copies`: three.js Horse at 0.01 %, 494 points, 15,234 → 14,113 bytes;
/// AnimatedMorphSphere at 0.03 % 2,671 → 2,501 and at 0.01 % 3,487 → 3,023). It is tried in
/// expressions mode only (frames mode lost: faerie at 0.3 % 38.4 kB against 63.1 kB), where the
/// best count is the largest tried and its doubling was beyond the cap, and where the best
/// file's `RESI` is at least a third of its `CTRL` + `PARM`. Half, until `PARM`'s mirror:
/// the count lost wherever the residual was smaller then (Horse at 0.03 %, `RESI` 0.49 of
/// them: 10,767 against 11,079; facecap at 0.01 %, 0.40: 60,748 against 62,120; the
/// synthetic face at 0.1 %, 0.03 % and 0.01 %), but with the mirror a face's every-vertex
/// count reads each right target from its left one's mirror-image vertices, and facecap at
/// 0.01 % (`RESI` 0.43 of them) is 58,313 → 57,264 bytes with it.
fn every_moving_vertex(
    search: bool,
    mode: Mode,
    moving: usize,
    (cap, room): (usize, usize),
    best: &Option<(Vec<u8>, usize, f64, Constraints, f64)>,
    trials: &[Trial],
) -> Option<(usize, u64, u64)> {
    let (file, m) = best.as_ref().map(|b| (&b.0, b.1))?;
    let largest = trials.iter().map(|t| t.control_points).max()?;
    let [ctrl, parm, resi, _] = section_bytes(file);
    (search
        && mode == Mode::Expressions
        && m == largest
        && 2 * m > cap
        && moving > cap
        && moving <= room
        && 3 * resi >= ctrl + parm)
        .then_some((moving, resi, ctrl + parm))
}

/// The next count between the best file's and the nearest counts tried on either side of it
/// (a search that doubles and halves leaves gaps of a factor of two; the synthetic peer-dev
/// face at 0.03 %: 512 best of 256, 512 and 1024, then 384 and 448 smaller still), halfway to
/// the nearer side's first, while the gap is at least an eighth of the best count; `None`
/// when there is none left. The every-vertex count is a neighbour like any other (where it is
/// the best, the caller refines nothing: it is no point of a smooth curve).
fn between_count(m: usize, trials: &[Trial]) -> Option<usize> {
    let below = trials
        .iter()
        .map(|t| t.control_points)
        .filter(|&c| c < m)
        .max();
    let above = trials
        .iter()
        .map(|t| t.control_points)
        .filter(|&c| c > m)
        .min();
    let wide = |a: usize, b: usize| (b - a) * 8 >= m;
    [below.map(|b| (b, m)), above.map(|a| (m, a))]
        .into_iter()
        .flatten()
        .filter(|&(a, b)| wide(a, b))
        .map(|(a, b)| (a + b) / 2)
        .find(|c| trials.iter().all(|t| t.control_points != *c))
}

/// The finer step tried after a passing one where the residual is the file's smaller part
/// (`Ctx::encode_with`).
const FINER_STEP: f64 = 0.8;

/// How much larger than the best file a step over the budget must code for its count to
/// stop there: a finer step's file was up to 3.4 % smaller than it (see `Ctx::encode_with`),
/// while a count that cannot win was 11–15 % larger at its first step (ICT-FaceKit's m = 512
/// against m = 1024 at 0.3 % and 0.1 %).
const OVER_MARGIN: f64 = 1.04;

/// The factor the residual step is multiplied by after attempt `attempts` (from 0) reached
/// max error `err` over the budget `e`: in proportion to the overshoot, with a margin — a
/// wide one after the first step (its error is far from linear in the step there), a narrow
/// one once the step is close (a fixed 10 % cut cost facecap 3 % of its bytes at 0.1 %,
/// where the step had missed by 1 %).
fn shrink(attempts: usize, e: f64, err: f64) -> f64 {
    if attempts == 0 {
        (0.95 * e / err).min(0.9)
    } else {
        (0.98 * e / err).min(0.99)
    }
}

/// The next control-point count of the encoder's search after count `m` of a search that
/// began at `first` (`smaller`: m's file is the smallest so far): doubling while that pays
/// and `cap` allows, then, if no doubling paid, halving from `first` down to 32 while it
/// pays, and one step further the first time it does not where `spare` is still set.
/// `None` ends the search (or when it is off). The state is the direction (`up`) and the
/// spare step.
fn step_count(
    search: bool,
    (up, spare): (&mut bool, &mut bool),
    improved_up: bool,
    first: usize,
    m: usize,
    cap: usize,
    smaller: bool,
) -> Option<usize> {
    if !search {
        return None;
    }
    let down = |from: usize| (from > 32).then_some(from / 2);
    if *up {
        if (smaller || m == first) && 2 * m <= cap {
            return Some(2 * m);
        }
        *up = false;
        if improved_up {
            return None;
        }
        return down(first);
    }
    // `||` takes the spare step only where the count did not pay.
    if smaller || std::mem::take(spare) {
        down(m)
    } else {
        None
    }
}

/// Every frame's original positions, frame after frame (n × 3 each), computed on every core
/// (ICT-FaceKit's 335 frames of 55 targets: about a second on one).
fn original_frames(anim: &Animation) -> Vec<f64> {
    let (fc, n3) = (anim.frame_count(), anim.vertex_count() * 3);
    let mut out = vec![0.0f64; fc * n3];
    std::thread::scope(|s| {
        let mut rest = &mut out[..];
        for r in crate::animation::frame_blocks(fc) {
            let (chunk, tail) = std::mem::take(&mut rest).split_at_mut(r.len() * n3);
            rest = tail;
            s.spawn(move || anim.frame_positions_into(r.start, r.len(), chunk));
        }
    });
    out
}

/// The decoder's error against the input, every frame (or every target when there is no
/// animation).
///
/// # Errors
/// If the decoder and the input disagree in vertex count.
pub fn measure_decoded(anim: &Animation, dec: &Decoder, diag: f64) -> Result<ErrorReport> {
    measure_against(anim, None, dec, diag, ErrorAccumulator::new, 1, None)
}

/// [`measure_decoded`] for a file whose vertices are the input's in another order: input
/// vertex r is measured against decoded vertex `map[r]` (from
/// [`crate::compare::follow`], for a file encoded with [`EncodeOptions::reorder`]).
///
/// # Errors
/// If `map` does not have one entry per input vertex, each a decoded vertex.
pub fn measure_decoded_through(
    anim: &Animation,
    dec: &Decoder,
    diag: f64,
    map: &[u32],
) -> Result<ErrorReport> {
    check_map(anim, dec, map)?;
    measure_against(anim, None, dec, diag, ErrorAccumulator::new, 1, Some(map))
}

fn check_map(anim: &Animation, dec: &Decoder, map: &[u32]) -> Result<()> {
    if map.len() != anim.vertex_count() {
        return Err(Error::ShapeMismatch {
            what: "vertex correspondence".into(),
            expected: anim.vertex_count(),
            found: map.len(),
        });
    }
    if let Some((r, &c)) = map
        .iter()
        .enumerate()
        .find(|&(_, &c)| c as usize >= dec.vertex_count())
    {
        return Err(Error::InvalidArgument(format!(
            "input vertex {r} corresponds to decoded vertex {c}, beyond the file's {}",
            dec.vertex_count()
        )));
    }
    Ok(())
}

/// [`measure_decoded`] with the original frames' positions precomputed (`frames`, all
/// frames concatenated) or computed per frame (`None`), into `accumulator`'s kind, over
/// every `stride`-th frame only (1: every frame; a larger stride gives a lower bound of the
/// max); input vertex r against decoded vertex `gather[r]` when given (a checked map), else
/// against decoded vertex r.
fn measure_against(
    anim: &Animation,
    cache: Option<&[f64]>,
    dec: &Decoder,
    diag: f64,
    accumulator: fn() -> ErrorAccumulator,
    stride: usize,
    gather: Option<&[u32]>,
) -> Result<ErrorReport> {
    if gather.is_none() && dec.vertex_count() != anim.vertex_count() {
        return Err(Error::ShapeMismatch {
            what: "decoded vertices".into(),
            expected: anim.vertex_count(),
            found: dec.vertex_count(),
        });
    }
    let stride = stride.max(1);
    let fc = anim.frame_count().div_ceil(stride);
    let from_targets = dec.frame_count() == 0;
    // Consecutive frames are decoded GROUP at a time (`decode_range` blends them in one pass
    // over the targets: the same floats, a fraction of the memory traffic).
    const GROUP: usize = 8;
    let group = if stride == 1 && !from_targets {
        GROUP
    } else {
        1
    };
    let range = |samples: std::ops::Range<usize>| -> Result<ErrorAccumulator> {
        let mut acc = accumulator();
        let n3 = dec.vertex_count() * 3;
        let mut buf = vec![0.0f32; n3 * group];
        // One widened copy per thread, not per frame (a fresh 640 kB buffer a frame was a
        // page-fault storm: 1.9 M faults in one ICT-FaceKit encode).
        let mut dd = vec![0.0f64; 3 * anim.vertex_count()];
        let (first, end) = (samples.start, samples.end);
        for k0 in (first..end).step_by(group) {
            let count = group.min(end - k0);
            let buf = &mut buf[..n3 * count];
            if from_targets {
                dec.target_shape(k0 * stride, buf)?;
            } else if count == 1 {
                dec.decode_frame(k0 * stride, buf)?;
            } else {
                dec.decode_range(k0, count, buf)?;
            }
            for (i, frame) in buf.chunks_exact(n3).enumerate() {
                let f = (k0 + i) * stride;
                match gather {
                    Some(map) => {
                        for (d, &c) in dd.chunks_exact_mut(3).zip(map) {
                            let c = 3 * c as usize;
                            for (x, &y) in d.iter_mut().zip(&frame[c..c + 3]) {
                                *x = f64::from(y);
                            }
                        }
                    }
                    None => {
                        for (d, &x) in dd.iter_mut().zip(frame) {
                            *d = f64::from(x);
                        }
                    }
                }
                match cache.and_then(|c| c.get(f * n3..(f + 1) * n3)) {
                    Some(want) => acc.add_frame(want, &dd),
                    None => acc.add_frame(&anim.frame_positions(f), &dd),
                }
            }
        }
        Ok(acc)
    };
    // Frames are independent: measure them on every core in fixed contiguous blocks (the
    // result does not depend on the thread count beyond float summation order).
    let parts: Vec<Result<ErrorAccumulator>> = std::thread::scope(|s| {
        let handles: Vec<_> = crate::animation::frame_blocks(fc)
            .map(|r| s.spawn(move || range(r)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(Error::Solver("a measuring thread panicked".into())))
            })
            .collect()
    });
    let mut acc = ErrorAccumulator::new();
    for p in parts {
        acc.merge(p?);
    }
    Ok(acc.finish(diag))
}

/// The error of `dec` against `anim` halfway between consecutive keys of a weight track
/// (the original with its own interpolation, the file with `Decoder::sample`): the bound
/// [`measure_decoded`] checks at the keys must also hold between them, which it does only if
/// the file plays the track the way the original does. `None` when there is no track of two
/// keys or more.
///
/// # Errors
/// As [`measure_decoded`].
pub fn measure_between_keys(
    anim: &Animation,
    dec: &Decoder,
    diag: f64,
) -> Result<Option<ErrorReport>> {
    between_keys(anim, dec, diag, None)
}

/// [`measure_between_keys`] through a correspondence, as [`measure_decoded_through`].
///
/// # Errors
/// As [`measure_decoded_through`].
pub fn measure_between_keys_through(
    anim: &Animation,
    dec: &Decoder,
    diag: f64,
    map: &[u32],
) -> Result<Option<ErrorReport>> {
    check_map(anim, dec, map)?;
    between_keys(anim, dec, diag, Some(map))
}

fn between_keys(
    anim: &Animation,
    dec: &Decoder,
    diag: f64,
    gather: Option<&[u32]>,
) -> Result<Option<ErrorReport>> {
    let Content::Targets { times, .. } = &anim.content else {
        return Ok(None);
    };
    if times.len() < 2 || dec.frame_count() == 0 {
        return Ok(None);
    }
    if gather.is_none() && dec.vertex_count() != anim.vertex_count() {
        return Err(Error::ShapeMismatch {
            what: "decoded vertices".into(),
            expected: anim.vertex_count(),
            found: dec.vertex_count(),
        });
    }
    let mut acc = ErrorAccumulator::new();
    let mut buf = vec![0.0f32; dec.vertex_count() * 3];
    for w in times.windows(2) {
        let t = 0.5 * (w[0] + w[1]);
        dec.sample(t, &mut buf)?;
        let got: Vec<f64> = match gather {
            Some(map) => map
                .iter()
                .flat_map(|&c| (0..3).map(move |a| 3 * c as usize + a))
                .map(|i| f64::from(buf[i]))
                .collect(),
            None => buf.iter().map(|&x| f64::from(x)).collect(),
        };
        if let Some(want) = anim.positions_at(t) {
            acc.add_frame(&want, &got);
        }
    }
    Ok(Some(acc.finish(diag)))
}

/// Moves one corner of each triangle whose corners all rounded to one grid point to its
/// second-nearest point on one axis (the corner and axis that move least), so the triangle
/// keeps an area for the basis (spec §5 rule 1) without a finer grid everywhere. A moved
/// corner is at most `√(1 + ½) · step` from its position (against `√¾ · step` rounded),
/// which the residual's measured search accounts for. Returns whether anything moved;
/// leaves collapsed triangles (for the caller to refine the grid) when rounds run out.
fn nudge_collapsed(
    q: &mut [i64],
    positions: &[[f64; 3]],
    origin: [f64; 3],
    step: f64,
    triangles: &[[u32; 3]],
) -> bool {
    let corner = |q: &[i64], v: u32| -> [i64; 3] {
        let i = 3 * v as usize;
        [q[i], q[i + 1], q[i + 2]]
    };
    let mut moved = vec![false; positions.len()];
    let mut any = false;
    for _round in 0..8 {
        let mut changed = false;
        for t in triangles {
            let c0 = corner(q, t[0]);
            if corner(q, t[1]) != c0 || corner(q, t[2]) != c0 {
                continue;
            }
            // The corner and axis closest to a rounding boundary, an unmoved corner first.
            let mut best: Option<(bool, f64, u32, usize)> = None;
            for &v in t {
                for a in 0..3 {
                    let x = (positions[v as usize][a] - origin[a]) / step;
                    let off = (x - q[3 * v as usize + a] as f64).abs();
                    let key = (moved[v as usize], -off);
                    if best.is_none_or(|b| key < (b.0, b.1)) {
                        best = Some((key.0, key.1, v, a));
                    }
                }
            }
            if let Some((_, _, v, a)) = best {
                let i = 3 * v as usize + a;
                let x = (positions[v as usize][a] - origin[a]) / step;
                q[i] += if x >= q[i] as f64 { 1 } else { -1 };
                moved[v as usize] = true;
                changed = true;
                any = true;
            }
        }
        if !changed {
            break;
        }
    }
    any
}

fn lower_corner(p: &[[f64; 3]]) -> [f64; 3] {
    let mut lo = [f64::INFINITY; 3];
    for q in p {
        for a in 0..3 {
            lo[a] = lo[a].min(q[a]);
        }
    }
    lo
}

fn map_file_vertices(s: &Surface, v: &[u32], what: &str) -> Result<Vec<u32>> {
    v.iter()
        .map(|&f| {
            s.file_to_welded.get(f as usize).copied().ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "{what} {f} is out of range ({} vertices)",
                    s.file_to_welded.len()
                ))
            })
        })
        .collect()
}

#[derive(Clone, Copy)]
struct Ctx<'a> {
    anim: &'a Animation,
    /// Frames mode: each column's reference column ([`column_references`]; empty: the
    /// previous one everywhere).
    references: &'a [u32],
    /// Expressions mode: the rest grid's mirror ([`mirror_plane`]).
    mirror: Option<crate::format::MirrorPlane>,
    /// The rest's own mirror (`REST`, spec §4.3).
    rest_symmetry: &'a crate::format::rest::RestSymmetry,
    /// `REST` as the first file from this rest wrote it: every attempt's is the same (it
    /// reads only the rest, the triangles and the mirror), and it codes four variants.
    rest_section: &'a std::sync::OnceLock<container::SectionOut>,
    /// The original frames' positions, all frames concatenated (when they fit).
    frames: Option<&'a [f64]>,
    surface: &'a Surface,
    qsurface: &'a Surface,
    d: &'a Mat<f64>,
    mode: Mode,
    opts: &'a EncodeOptions,
    pos_q: &'a [i64],
    origin: [f64; 3],
    pos_step: f64,
    weights_q: &'a Option<Quantised>,
    diag: f64,
    n: usize,
}

/// Expressions mode: the rest grid's mirror `(axis, plane)` (spec §4.6's predictor 4,
/// `r ↦ plane − r` on the axis) under which the targets best predict each other's
/// reflections (a face's `_L` and `_R`), or else under which they best predict their own,
/// or `None` where no target's reflection of an earlier one or of itself leaves under half
/// of its energy. Over at most 512 evenly spaced moving
/// vertices (`rest`'s integers, `d` their displacements, welded × 3·targets), each paired
/// with the vertex nearest to its reflection ([`NearestPoint`]): for each axis the plane
/// through the middle of the extent, moved three times to the median of `r + r'`, and the
/// axis whose pairs lie nearest kept; then the plane that leaves the targets the least
/// energy, each target predicted by the best reflection of the 64 before it or by nothing,
/// searched in steps of 32 half-steps over 320 either side, then of 8 over 24 and of 2
/// over 6 either side of the best so far. facecap's
/// neutral is not symmetric where its targets are: the rest's own plane lies 56 rest
/// steps from the targets' (x ≈ −0.011), and at 0.01 % its file was 59,603 bytes against
/// 58,441 there.
fn mirror_plane(rest: &[i64], d: &Mat<f64>) -> Option<crate::format::MirrorPlane> {
    const SAMPLED: usize = 512;
    // A target's reflection lies among the few before it (ARKit's `_L` just before `_R`),
    // as in PARM's list (spec §8).
    const WINDOW: usize = 64;
    let pts: Vec<[f64; 3]> = rest
        .chunks_exact(3)
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect();
    let (n, cols) = (pts.len(), d.ncols() / 3);
    if n < 2 || cols == 0 || d.nrows() != n {
        return None;
    }
    let moving: Vec<usize> = (0..n)
        .filter(|&v| (0..3 * cols).any(|j| d[(v, j)] != 0.0))
        .collect();
    if moving.is_empty() {
        return None;
    }
    let sample: Vec<usize> = moving
        .iter()
        .step_by(moving.len().div_ceil(SAMPLED))
        .copied()
        .collect();
    let near = NearestPoint::new(&pts);
    let reflect = |v: usize, axis: usize, plane: f64| {
        let mut x = pts[v];
        x[axis] = plane - x[axis];
        near.find(x)
    };
    // Each axis' plane and how near its pairs lie.
    let mut planes = [(0.0f64, 0.0f64); 3];
    for (axis, best) in planes.iter_mut().enumerate() {
        let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            (l.min(p[axis]), h.max(p[axis]))
        });
        let mut plane = lo + hi;
        let mut spread = 0.0;
        for _ in 0..3 {
            spread = 0.0;
            let mut sums: Vec<f64> = sample
                .iter()
                .map(|&v| {
                    let (j, e) = reflect(v, axis, plane);
                    spread += e;
                    pts[v][axis] + pts[j][axis]
                })
                .collect();
            sums.sort_unstable_by(f64::total_cmp);
            plane = sums[sums.len() / 2];
        }
        *best = (spread, plane);
    }
    let nearest = (0..3)
        .min_by(|&a, &b| planes[a].0.total_cmp(&planes[b].0))
        .unwrap_or(0);
    // The sampled displacements, sample-major, and each target's energy.
    let at = |v: usize, c: usize| -> [f64; 3] { std::array::from_fn(|a| d[(v, 3 * c + a)]) };
    let own: Vec<[f64; 3]> = sample
        .iter()
        .flat_map(|&v| (0..cols).map(move |c| at(v, c)))
        .collect();
    let sq = |x: [f64; 3], y: [f64; 3]| (0..3).map(|a| (x[a] - y[a]).powi(2)).sum::<f64>();
    let plain: Vec<f64> = (0..cols)
        .map(|c| {
            (0..sample.len())
                .map(|s| sq(own[s * cols + c], [0.0; 3]))
                .sum()
        })
        .collect();
    // The energy the targets keep under the plane, each predicted by the best reflection of
    // an earlier target (or, with `itself`, of itself too) where that leaves less than its
    // own, with whether one leaves under half.
    let left = |axis: usize, plane: f64, itself: bool| -> (f64, bool) {
        let mirrored: Vec<[f64; 3]> = sample
            .iter()
            .flat_map(|&v| {
                let w = reflect(v, axis, plane).0;
                (0..cols).map(move |c| {
                    let mut x = at(w, c);
                    x[axis] = -x[axis];
                    x
                })
            })
            .collect();
        let mut total = 0.0;
        let mut any = false;
        for c in 0..cols {
            let reflected = (c.saturating_sub(WINDOW)..c + usize::from(itself))
                .map(|j| {
                    (0..sample.len())
                        .map(|s| sq(own[s * cols + c], mirrored[s * cols + j]))
                        .sum::<f64>()
                })
                .fold(f64::INFINITY, f64::min);
            any |= 2.0 * reflected < plain[c];
            total += plain[c].min(reflected);
        }
        (total, any)
    };
    // The plane on `axis` that leaves the least energy, with that energy, where one target
    // leaves under half.
    let search = |axis: usize, itself: bool| {
        let mut plane = planes[axis].1.round();
        let mut kept = left(axis, plane, itself);
        for (reach, step) in [(320.0, 32.0), (24.0, 8.0), (6.0, 2.0)] {
            let centre = plane;
            let mut delta = -reach;
            while delta <= reach {
                let here = left(axis, centre + delta, itself);
                if here.0 < kept.0 {
                    (plane, kept) = (centre + delta, here);
                }
                delta += step;
            }
        }
        // Rest integers are below 2^52 in magnitude, so a plane within the search's reach
        // of their sums is far below spec §4.6's bound of 2^53.
        kept.1.then_some((kept.0, (axis as u8, plane as i64)))
    };
    // Targets that are each other's reflection place the plane, on the axis whose pairs lie
    // nearest (predictor 4 reads them, and scheme 4 its partners). Without such a pair,
    // targets that are their own reflection, on whichever axis leaves them the least energy
    // (AnimatedMorphSphere's two, on a sphere that is symmetric about every axis: scheme 4
    // alone). Counted in the search from the start, they moved facecap's plane off its
    // pairs' (0.01 %: 52,212 → 53,284 bytes).
    search(nearest, false)
        .or_else(|| {
            (0..3)
                .filter_map(|axis| search(axis, true))
                .min_by(|a, b| a.0.total_cmp(&b.0))
        })
        .map(|(_, mirror)| mirror)
}

/// Frames mode: the column each frame's temporal prediction reads (spec §4.6, §4.8): the
/// earlier frame nearest to it where that is nearer than the previous frame by half (its
/// summed squared difference from this frame under half the previous frame's), else the
/// previous frame; empty where every frame keeps the previous one, or where fewer than 1/32
/// of the frames have another reference. A motion that repeats is then coded once:
/// horse-gallop's 48 frames are its first 24 twice, each within 0.0043 % of the diagonal of
/// the frame 24 before, against 5–22 % between neighbouring frames. The distances are over
/// at most 512 evenly spaced vertices of `d` (welded × 3·frames).
fn column_references(d: &Mat<f64>) -> Vec<u32> {
    // The distances only rank frames: a sample of the vertices ranks them as all do, at a
    // fraction of the O(frames² · vertices) cost (chickenCrossing: 400 frames).
    const SAMPLED: usize = 512;
    // Half, of the thresholds measured at 0.1 % (1, 1.2, 1.5, 2, 3, 4 and 16 times nearer):
    // faerie 68,387, 67,985, 67,881, 67,616, 67,895, 68,123 and 69,001 bytes; sydney 53,475,
    // 52,743, 52,688, 52,534, 52,931, 52,931 and 53,099; face-poses 75,276 at 2, 77,547 at 16.
    const NEARER: f64 = 2.0;
    let (n, cols) = (d.nrows(), d.ncols() / 3);
    if cols < 3 || n == 0 {
        return Vec::new();
    }
    let stride = n.div_ceil(SAMPLED);
    let rows: Vec<usize> = (0..n).step_by(stride).collect();
    let sample: Vec<Vec<f64>> = (0..cols)
        .map(|c| {
            rows.iter()
                .flat_map(|&i| (0..3).map(move |a| d[(i, 3 * c + a)]))
                .collect()
        })
        .collect();
    let dist =
        |x: &[f64], y: &[f64]| -> f64 { x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum() };
    let mut refs: Vec<u32> = (0..cols).map(|c| c.saturating_sub(1) as u32).collect();
    for c in 2..cols {
        let previous = dist(&sample[c], &sample[c - 1]);
        // The first of equally near frames (`min_by` keeps the first minimum).
        let nearest = (0..c - 1)
            .map(|r| (dist(&sample[c], &sample[r]), r))
            .min_by(|x, y| x.0.total_cmp(&y.0));
        if let Some((_, r)) = nearest.filter(|&(e, _)| NEARER * e < previous) {
            refs[c] = r as u32;
        }
    }
    // A few frames that come back are not worth a list and the writers' extra streams
    // (chickenCrossing: 6 of 400 frames, a few bytes, and every attempt's coding longer:
    // 3.4–3.7 → 5.0–5.2 s at 1 %).
    if 32 * crate::format::listed(&refs).count() < cols {
        return Vec::new();
    }
    refs
}

/// A written candidate: its bytes, measured max error and residual step.
type Attempted = (Vec<u8>, f64, f64);

impl Ctx<'_> {
    /// The largest error of `dec` over every `stride`-th frame, nothing else accumulated.
    fn max_error(&self, dec: &Decoder, stride: usize) -> Result<f64> {
        let acc = ErrorAccumulator::max_only;
        Ok(measure_against(self.anim, self.frames, dec, self.diag, acc, stride, None)?.max)
    }

    /// The basis as the decoder has it and P fitted against it (the same for every
    /// parameter step tried at one count).
    fn fit(&self, basis: &Basis) -> Result<Fitted> {
        let stored = match self.opts.basis {
            BasisKind::Implicit => None,
            BasisKind::Stored => {
                let q: Vec<i64> = basis
                    .data()
                    .iter()
                    .map(|&b| quantize(b, BASIS_STEP))
                    .collect();
                let deq = Basis::from_row_major(
                    basis.rows(),
                    basis.cols(),
                    q.iter().map(|&x| dequantize(x, BASIS_STEP)).collect(),
                );
                Some((
                    Quantised {
                        step: BASIS_STEP,
                        q,
                    },
                    deq,
                ))
            }
        };
        let weights = self
            .opts
            .area_weighted
            .then(|| mass_diagonal(self.qsurface, MassKind::Voronoi));
        let bhat = stored.as_ref().map_or(basis, |s| &s.1);
        let p = Fitter::new(bhat, weights.as_deref())?.fit(self.d);
        Ok(Fitted { stored, p })
    }

    /// Encodes with one constraint set, its basis and fit, and a parameter step of `pk`
    /// residual steps: returns the bytes, the measured max error and the residual step, or
    /// `None` when the file cannot be smaller than `beat` bytes.
    fn encode_with(
        &self,
        c: &Constraints,
        source: &Source,
        fitted: &Fitted,
        beat: Option<usize>,
        pk: f64,
        progress: &mut dyn FnMut(&str),
    ) -> Result<Option<Attempted>> {
        let n = self.n;
        let m = c.handles.len();
        let stored_q = fitted.stored.as_ref().map(|s| &s.0);
        // B̂: a stored basis as the file holds it, else the count's own.
        let bhat_times = |p: &[f64], cols: usize| match &fitted.stored {
            Some(s) => Ok(s.1.times(p, cols)),
            None => source.times(p, cols),
        };
        let bhat = || match &fitted.stored {
            Some(s) => Ok(std::borrow::Cow::Borrowed(&s.1)),
            None => source.basis(),
        };
        let p = &fitted.p;
        let cols = self.d.ncols() / 3;
        let budget = self.opts.max_error;
        // With a residual, P finer than the residual step is wasted bytes; without one, P
        // carries the whole signal at ~1e-6 of the diagonal.
        let mut rstep = budget.map(|e| 2.0 * e / 3f64.sqrt()).unwrap_or(0.0);
        // Every moving vertex a control point: P is the displacements themselves, and where
        // those lie on a grid coarser than the first step (three.js Horse's, 0.1 units, at
        // 0.01 %) they are coded on it, exactly: coarser and with no rounding error.
        if rstep > 0.0 && m + c.fixed.len() == n && pk == 1.0 {
            let tol = crate::lattice::LATTICE_TOLERANCE * self.diag;
            if let Some(g) =
                crate::lattice::value_grid(p.col_iter().flat_map(|c| c.iter().copied()), tol)
                    .filter(|&g| g > rstep)
            {
                progress(&format!(
                    "the displacements lie on a grid of {g:.4e}: the first step is that grid's"
                ));
                rstep = g;
            }
        }
        let pstep_for = |rs: f64| {
            if rs > 0.0 {
                rs * pk
            } else {
                self.diag.max(f64::MIN_POSITIVE) / (1u64 << 20) as f64
            }
        };
        let mut attempts = 0;
        // Expressions mode, where a passing step's `RESI` does not outweigh its `CTRL` +
        // `PARM` (coarse budgets): that file, kept while one step FINER_STEP as fine is
        // tried, which leaves the search more integers within the bound to move onto the
        // prediction (ICT-FaceKit at 1 %, m = 1024: 35,727 bytes at the passing step
        // 4.09e-1, 35,176 at 3.2e-1; at 0.1 %, where `RESI` is the larger, finer steps only
        // grew the file: 72,359, 72,930, 73,513 bytes at 3.19e-2, 2.9e-2, 2.6e-2).
        let mut passed: Option<Attempted> = None;
        // The measured decoder numbers welded vertices in output order; the encoder's rows
        // are found through the inverse, once per count.
        let output_order = crate::format::output_order(&self.surface.file_to_welded, n);
        let mut old_of_new = vec![0usize; n];
        for (w, &x) in output_order.iter().enumerate() {
            old_of_new[x as usize] = w;
        }
        // With the original frames in memory, the rounded residual is then moved, vertex by
        // vertex, onto the integers RESI codes cheapest wherever every frame stays within
        // the budget (`residual::Lattice`; ICT-FaceKit at 0.1 %: 200.7 kB -> 130.9 kB,
        // horse-gallop 171.7 kB -> 135.3 kB). Without them, frames mode keeps the previous
        // frame's integer within 0.9 steps (9 % smaller files at the same max error on
        // ICT-FaceKit and horse-gallop at 0.1 %); in expressions mode any uniform dead zone
        // beyond rounding costs bytes.
        let frames_cache = self.frames;
        let nfile = self.anim.vertex_count();
        let frame_original = |c: usize, o: usize| -> [f64; 3] {
            let f = frames_cache.unwrap_or(&[]);
            std::array::from_fn(|a| f[(c * nfile + o) * 3 + a])
        };
        let lattice_rows = self.lattice_rows(&frame_original);
        let dead = if self.mode == Mode::Frames && lattice_rows.is_none() {
            0.9
        } else {
            0.5
        };
        let reach = self
            .anim
            .rest
            .iter()
            .flatten()
            .fold(0.0f64, |m, x| m.max(x.abs()))
            + self.diag;
        loop {
            progress(&format!(
                "attempt {}: residual step {rstep:.4e}",
                attempts + 1
            ));
            let pstep = pstep_for(rstep);
            // P as the decoder stores it: column-major over (column, control point, axis).
            let mut pq = vec![0i64; cols * m * 3];
            for col in 0..cols {
                for k in 0..m {
                    for a in 0..3 {
                        pq[(col * m + k) * 3 + a] = quantize(p[(k, 3 * col + a)], pstep);
                    }
                }
            }
            // B̂ P̂ for every column in one blocked product (column 3·col + a): the residual's
            // prediction, and in expressions mode the measured decoder's targets.
            let pred = if rstep > 0.0 {
                Some(bhat_times(
                    &crate::quant::parameter_columns(&pq, pstep, m, cols),
                    3 * cols,
                )?)
            } else {
                None
            };
            // The first step (the whole budget to one target's rounding) overshoots wherever
            // several targets are active, and in every measured file it was rejected: judge
            // it on every 8th frame (a lower bound of the max, so the next step is no finer
            // than the full measurement would give), and only a step that passes on the
            // sample is judged on every frame.
            let stride = if attempts == 0 && self.anim.frame_count() >= 64 {
                8
            } else {
                1
            };
            // The error the measurement below would find over the budget, known from the
            // lattice search's own rows: such an attempt is neither coded nor measured
            // (ICT-FaceKit at 0.1 %: three of five).
            let mut over: Option<(f64, usize)> = None;
            // The largest error of every measured frame, known from the search's rows to
            // be within the budget as decoded: then the measurement is skipped.
            let mut within: Option<f64> = None;
            let residual = if let Some(pred) = &pred {
                let mut rq = vec![0i64; cols * n * 3];
                for col in 0..cols {
                    for i in 0..n {
                        for a in 0..3 {
                            let x = (self.d[(i, 3 * col + a)] - pred[(i, 3 * col + a)]) / rstep;
                            // The integer the decoder predicts (the previous frame's in
                            // frames mode, 0 otherwise) is kept whenever it lies within
                            // `dead` steps: the budget is a maximum, and a repeated value
                            // costs almost nothing after prediction.
                            let guess = if self.mode == Mode::Frames && col > 0 {
                                let from = crate::format::reference_of(self.references, col);
                                rq[(from * n + i) * 3 + a]
                            } else {
                                0
                            };
                            rq[(col * n + i) * 3 + a] = if (x - guess as f64).abs() <= dead {
                                guess
                            } else {
                                x.round() as i64
                            };
                        }
                    }
                }
                // The bound leaves room for the decoder's rounding to f32 (at most
                // √3·2⁻²⁴ of the coordinates' reach); the attempt is measured afterwards
                // in any case.
                if let (Some(rows), Some(e)) = (&lattice_rows, budget) {
                    // Steered toward the predictor RESI usually picks (spec §4.8): the
                    // neighbours' mean for targets; for frames the previous frame alone
                    // (horse-gallop at 0.1 %: 135.3 kB against 142.8 kB toward the mean).
                    let predictor = if self.mode == Mode::Frames { 0 } else { 1 };
                    let l = crate::residual::Lattice {
                        step: rstep,
                        predictor,
                        triangles: &self.surface.triangles,
                        rest: &self.qsurface.positions,
                        prediction: pred,
                        file_to_welded: &self.surface.file_to_welded,
                        rows,
                        bound: e - 2.0 * f64::from(f32::EPSILON) * reach,
                        pairs: attempts > 0,
                        references: self.references,
                    };
                    // The decoded floats are within half the margin of the search's values,
                    // so beyond the budget plus the margin the measurement fails too.
                    let over_of = |worst: &[f64]| {
                        let at = |stride: usize| {
                            worst.iter().step_by(stride).fold(0.0f64, |m, &x| m.max(x))
                        };
                        [(at(stride), stride), (at(1), 1)]
                            .into_iter()
                            .find(|&(w, _)| w > e + (e - l.bound))
                    };
                    // A count's first step without a file to beat is rejected in every
                    // measured file, and nothing is coded from a rejected step: where the
                    // lowering alone leaves it over, the steering is not run (ICT-FaceKit at
                    // 0.1 %: 1.0 → 0.5 s).
                    let probed = if attempts == 0 && beat.is_none() {
                        l.lowered_worst(&rq).and_then(|w| over_of(&w))
                    } else {
                        None
                    };
                    if let Some(o) = probed {
                        progress(&format!(
                            "attempt {}: the lowering alone leaves max error {:.4e}",
                            attempts + 1,
                            o.0
                        ));
                        over = Some(o);
                    } else {
                        let st = l.settle(&mut rq);
                        let all = st.worst.iter().fold(0.0f64, |m, &x| m.max(x));
                        over = over_of(&st.worst);
                        // And within the bound, the measurement passes too (the decoded
                        // floats are within half the margin of the search's values):
                        // ICT-FaceKit at 0.1 % skips two measurements of every frame, 0.7 s.
                        within = Some(all).filter(|&w| w <= l.bound);
                        progress(&format!(
                            "attempt {}: {} of {} integers off their prediction moved onto it, {} closer; {} steps lowered an error",
                            attempts + 1,
                            st.onto,
                            st.off_prediction,
                            st.closer,
                            st.lowered
                        ));
                    }
                }
                Some(Quantised { step: rstep, q: rq })
            } else {
                None
            };
            if over.is_some() && passed.is_some() {
                return Ok(passed);
            }
            if let Some((err, s)) = over.filter(|_| attempts < 12) {
                // The file mostly grows as the step shrinks (below), so with a file to beat
                // this step is still coded: clearly larger than the best, it ends the count
                // before its finer steps are searched. Clearly: a step over the budget
                // leaves vertices that the search moved off their prediction to lower their
                // error, so a finer step's file can be a little smaller (ICT-FaceKit at
                // m = 512: 40,618, 40,725 then 39,391 bytes at 1 %; 91,284, 90,929 then
                // 90,719 at 0.1 %), and at fine budgets the first step's file is the count's
                // smallest by far (167,767 then 192,444 at 0.03 %).
                if let Some(b) = beat {
                    progress(&format!("attempt {}: coding the sections", attempts + 1));
                    let params = Quantised { step: pstep, q: pq };
                    let len = self.file(c, stored_q, params, residual, cols)?.len();
                    if len as f64 >= OVER_MARGIN * b as f64 {
                        progress(&format!(
                            "attempt {}: {len} bytes over the budget, clearly more than the best file's {b}: the count stops",
                            attempts + 1
                        ));
                        return Ok(None);
                    }
                    progress(&format!(
                        "attempt {}: {len} bytes over the budget, the best file {b}",
                        attempts + 1
                    ));
                }
                progress(&format!(
                    "attempt {}: max error {err:.4e} over the budget {:.4e} (every {}): a finer step",
                    attempts + 1,
                    budget.unwrap_or(0.0),
                    if s == 1 { "frame" } else { "8th frame" }
                ));
                rstep *= shrink(attempts, budget.unwrap_or(err), err);
                attempts += 1;
                continue;
            }
            progress(&format!("attempt {}: coding the sections", attempts + 1));
            let params = Quantised { step: pstep, q: pq };
            let file = self.file(c, stored_q, params, residual, cols)?;
            let Some(e) = budget else {
                let dec = decoder_with_basis(&file, bhat()?.as_ref(), &output_order)?;
                return Ok(Some((file, self.max_error(&dec, 1)?, 0.0)));
            };
            // The step only shrinks from here and the file only grows with it (in every
            // measurement so far), so an attempt no smaller than the best candidate's file
            // cannot win: stop before measuring it.
            if passed.as_ref().is_some_and(|p| file.len() >= p.0.len()) {
                return Ok(passed);
            }
            if let Some(b) = beat.filter(|&b| file.len() >= b) {
                progress(&format!(
                    "attempt {}: {} bytes, no smaller than the best file's {b}: the count stops",
                    attempts + 1,
                    file.len()
                ));
                return Ok(None);
            }
            // Known within the budget from the search's rows, or measured.
            let err = match within {
                Some(w) => w,
                None => {
                    let dec = match (&pred, self.mode) {
                        (Some(pred), Mode::Expressions) => {
                            Decoder::with_known_prediction(&file, |i, c| pred[(old_of_new[i], c)])?
                        }
                        _ => decoder_with_basis(&file, bhat()?.as_ref(), &output_order)?,
                    };
                    let mut err = f64::INFINITY;
                    for s in [stride, 1] {
                        progress(&format!(
                            "attempt {}: measuring {}",
                            attempts + 1,
                            if s == 1 {
                                "every frame"
                            } else {
                                "every 8th frame"
                            }
                        ));
                        err = self.max_error(&dec, s)?;
                        if err > e || s == 1 {
                            break;
                        }
                    }
                    err
                }
            };
            // A pass is always the full measurement's; a failure may be the sample's.
            if err > e && attempts < 12 {
                if passed.is_some() {
                    return Ok(passed);
                }
                rstep *= shrink(attempts, e, err);
                attempts += 1;
                continue;
            }
            if err > e {
                return Err(Error::InvalidArgument(format!(
                    "could not meet max error {e:.3e} (reached {err:.3e}); the budget is below what float32 output can represent"
                )));
            }
            if passed.is_none()
                && self.mode == Mode::Expressions
                && residual_outweighs_parameters(&file).is_none()
            {
                passed = Some((file, err, rstep));
                rstep *= FINER_STEP;
                attempts += 1;
                continue;
            }
            return Ok(Some((file, err, rstep)));
        }
    }

    /// The rows [`crate::residual::Lattice`] holds every welded vertex to: in expressions
    /// mode every frame of the track with the decoder's weights, then every target alone;
    /// in frames mode none are needed (one per frame). `None` when the original frames are
    /// not held in memory.
    fn lattice_rows<'b>(
        &'b self,
        frame_original: &'b (dyn Fn(usize, usize) -> [f64; 3] + Sync),
    ) -> Option<crate::residual::Rows<'b>> {
        self.frames?;
        match (&self.anim.content, self.mode) {
            (
                Content::Targets {
                    times,
                    deltas,
                    weights,
                    ..
                },
                Mode::Expressions,
            ) => {
                let cols = deltas.len();
                let fr = if times.is_empty() { 0 } else { times.len() };
                let count = fr + cols;
                let mut decoded = vec![0.0f64; cols * count];
                let mut original = vec![0.0f64; cols * count];
                if fr > 0 {
                    let w = self.weights_q.as_ref()?;
                    for f in 0..fr {
                        for c in 0..cols {
                            decoded[c * count + f] = dequantize(w.q[f * cols + c], w.step);
                            original[c * count + f] = f64::from(weights[f][c]);
                        }
                    }
                }
                for c in 0..cols {
                    decoded[c * count + fr + c] = 1.0;
                    original[c * count + fr + c] = 1.0;
                }
                Some(crate::residual::Rows::Blend {
                    count,
                    decoded,
                    original,
                    rest: &self.anim.rest,
                    deltas,
                    // `measure_against` checks the track's frames, or the targets alone
                    // when the file has no track.
                    measured: if fr > 0 { fr } else { count },
                })
            }
            _ => Some(crate::residual::Rows::Frames {
                original: frame_original,
            }),
        }
    }

    /// The file of one attempt: [`Ctx::model`]'s sections, written.
    fn file(
        &self,
        c: &Constraints,
        stored: Option<&Quantised>,
        params: Quantised,
        residual: Option<Quantised>,
        cols: usize,
    ) -> Result<Vec<u8>> {
        let model = self.model(c, stored.cloned(), params, residual, cols);
        let rest = self
            .rest_section
            .get_or_init(|| model.rest_section(Some(self.rest_symmetry)));
        container::write(&model.to_sections_with_rest(Some(rest.clone())))
    }

    fn model(
        &self,
        c: &Constraints,
        stored: Option<Quantised>,
        params: Quantised,
        residual: Option<Quantised>,
        cols: usize,
    ) -> FileModel {
        let (names, target_count, frame_count, times, interpolation) =
            match (&self.anim.content, self.mode) {
                (
                    Content::Targets {
                        names,
                        times,
                        interpolation,
                        ..
                    },
                    Mode::Expressions,
                ) => (
                    names.clone(),
                    cols as u32,
                    times.len() as u32,
                    times_of(times),
                    *interpolation,
                ),
                (
                    Content::Targets {
                        times,
                        interpolation,
                        ..
                    },
                    Mode::Frames | Mode::Lattice,
                ) => {
                    // Targets without a weight track are the frames themselves, one a second
                    // (as `fxz compare` times them): `times` is empty, and the file needs a
                    // time for every frame.
                    let times = if times.is_empty() {
                        Times::Uniform {
                            start: 0.0,
                            step: 1.0,
                        }
                    } else {
                        times_of(times)
                    };
                    (Vec::new(), 0, cols as u32, times, *interpolation)
                }
                (Content::Frames { times, .. }, _) => (
                    Vec::new(),
                    0,
                    cols as u32,
                    times_of(times),
                    Interpolation::Linear,
                ),
            };
        // The source's file name only: a full path says where the encoding machine keeps its
        // files, which a shipped asset has no business telling (and costs bytes).
        let source = std::path::Path::new(&self.anim.source)
            .file_name()
            .map_or_else(
                || self.anim.source.clone(),
                |f| f.to_string_lossy().into_owned(),
            );
        // The budget to four significant digits: informational, and the 17 of a binary64
        // were a tenth of the smallest files' metadata.
        let max_error = self.opts.max_error.map(|e| {
            let scale = 10f64.powi(3 - e.abs().log10().floor() as i32);
            (e * scale).round() / scale
        });
        let meta = serde_json::json!({
            "encoder": concat!("fxz ", env!("CARGO_PKG_VERSION")),
            "source": source,
            "max_error": max_error,
        })
        .to_string();
        FileModel {
            mode: self.mode,
            basis_kind: self.opts.basis,
            mass: self.opts.energy.mass.code(),
            interpolation,
            vertex_count: self.surface.file_to_welded.len() as u32,
            ks: self.opts.energy.ks,
            kb: self.opts.energy.kb,
            diagonal: self.diag,
            metres_per_unit: self.opts.metres_per_unit,
            origin: self.origin,
            positions: Quantised {
                step: self.pos_step,
                q: self.pos_q.to_vec(),
            },
            triangles: self.surface.triangles.clone(),
            map: self.surface.file_to_welded.clone(),
            handles: c.handles.clone(),
            fixed: c.fixed.clone(),
            basis: stored,
            params,
            target_count,
            frame_count,
            times,
            weights: if self.mode == Mode::Expressions {
                self.weights_q.clone()
            } else {
                None
            },
            residual,
            lattice: None,
            references: self.references.to_vec(),
            mirror: self.mirror,
            names,
            meta: Some(meta),
            default_weights: match (&self.anim.content, self.mode) {
                (
                    Content::Targets {
                        default_weights, ..
                    },
                    Mode::Expressions,
                ) if default_weights.iter().any(|&w| w != 0.0) => Some(default_weights.clone()),
                _ => None,
            },
            clips: match &self.anim.content {
                Content::Targets { clips, times, .. } if !times.is_empty() => clips
                    .iter()
                    .map(|c| (c.name.clone(), c.first_key as u32))
                    .collect(),
                _ => Vec::new(),
            },
        }
    }
}

/// How far (in key intervals) the encoder moves a key time to store the track on a uniform
/// grid or a grid with gaps: 10⁻⁴ of an interval, 3.3 µs at 30 fps, against 8 bytes a key
/// for explicit times. Exporters that accumulate f32 time steps (Khronos
/// AnimatedMorphSphere: keys a few 10⁻⁶ of an interval off 1/30 s) no longer pay 8 bytes a
/// key; positions are not moved, and a player's sampling between keys moves by at most that.
const TIME_TOLERANCE: f64 = 1e-4;

/// Key times as the container stores them most cheaply: uniform, or on a grid with gaps, when
/// every key lies within [`TIME_TOLERANCE`] of an interval of it (or within f32 rounding),
/// else explicit.
fn times_of(t: &[f64]) -> Times {
    if t.len() >= 2 {
        let f = (t.len() - 1) as f64;
        let step = (t[t.len() - 1] - t[0]) / f;
        let near = |x: f64, y: f64, step: f64| {
            (x - y).abs() <= (TIME_TOLERANCE * step).max(4.0 * f64::from(f32::EPSILON) * x.abs())
        };
        let uniform = step > 0.0
            && step.is_finite()
            && t.iter()
                .enumerate()
                .all(|(f, &x)| near(x, t[0] + step * f as f64, step));
        if uniform {
            return Times::Uniform { start: t[0], step };
        }
        // Keys at fixed rates with gaps (clips back to back, at 24 and 30 fps, say): on the
        // grid of the smallest interval or a fraction of it (1/30 s over 4 also holds 1/24 s),
        // to within f32 rounding of the key time (glTF times are f32); a time then costs a
        // fraction of a byte, not 8.
        let min = t
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min);
        if min > 0.0 && min.is_finite() {
            for div in 1..=6 {
                let rough = min / div as f64;
                let k: Vec<f64> = t.iter().map(|&x| ((x - t[0]) / rough).round()).collect();
                // The smallest interval carries f32 noise: fit the step to every key.
                let kk: f64 = k.iter().map(|k| k * k).sum();
                let kx: f64 = k.iter().zip(t).map(|(k, &x)| k * (x - t[0])).sum();
                let step = if kk > 0.0 { kx / kk } else { rough };
                let k: Vec<f64> = t.iter().map(|&x| ((x - t[0]) / step).round()).collect();
                let on_grid = t
                    .iter()
                    .zip(&k)
                    .all(|(&x, &k)| near(x, t[0] + step * k, step) && k < 2f64.powi(52))
                    && k.windows(2).all(|w| w[1] > w[0]);
                if on_grid {
                    return Times::Grid {
                        start: t[0],
                        step,
                        k: k.into_iter().map(|k| k as u64).collect(),
                    };
                }
            }
        }
    }
    Times::Explicit(t.to_vec())
}

/// Opens bytes the encoder just wrote, reusing the basis it already has (identical to the
/// decoder's rebuild: the same dequantised positions through the same procedure; for a
/// stored basis, the dequantised one), to measure candidates without a factorisation each.
/// The final report always reopens the chosen bytes with a full [`Decoder::new`], and
/// `encode` fails if that measurement disagrees with the budget.
/// `basis` is in the file's welded numbering; the decoder numbers welded vertices in output
/// order (`new_of_old`, from [`crate::format::output_order`]), so its rows are moved there.
fn decoder_with_basis(bytes: &[u8], basis: &Basis, new_of_old: &[u32]) -> Result<Decoder> {
    let (n, m) = (basis.rows(), basis.cols());
    let mut data = vec![0.0f64; n * m];
    for (w, &x) in new_of_old.iter().enumerate() {
        let x = x as usize;
        data[x * m..(x + 1) * m].copy_from_slice(basis.row(w));
    }
    Decoder::with_known_basis(bytes, Basis::from_row_major(n, m, data))
}

/// Puts a component that repeats an earlier one moved (the source's copies: rivets, bolts,
/// teeth) onto the earlier one's integers moved by one offset wherever that keeps the
/// vertex within the rounding's own bound (√3/2 of the step), so that `REST` codes its
/// copies as zeros (spec §4.3's copy kinds, §8). Rounding each copy on its own leaves
/// differences of a step here and there wherever the offset is not a multiple of the step.
fn snap_copies(
    q: &mut [i64],
    positions: &[[f64; 3]],
    origin: [f64; 3],
    step: f64,
    triangles: &[[u32; 3]],
) {
    let comps = crate::format::rest::Components::new(q.len() / 3, triangles);
    let source = crate::format::rest::translation_copies(q, &comps, 1);
    let bound2 = 0.75 * step * step * (1.0 + 1e-9);
    // The offsets of each copy's vertices, by the copy's lowest vertex (its component).
    let mut by_copy: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
    for (v, &u) in source.iter().enumerate() {
        if u != u32::MAX {
            by_copy.entry(comps.root[v]).or_default().push(v as u32);
        }
    }
    let err2 = |qv: [i64; 3], p: [f64; 3]| -> f64 {
        (0..3)
            .map(|a| (origin[a] + dequantize(qv[a], step) - p[a]).powi(2))
            .sum()
    };
    for members in by_copy.values() {
        // The offset that puts the most of the copy within the bound.
        let mut offsets: Vec<[i64; 3]> = members
            .iter()
            .map(|&v| {
                let (v, u) = (v as usize, source[v as usize] as usize);
                std::array::from_fn(|a| q[3 * v + a] - q[3 * u + a])
            })
            .collect();
        offsets.sort_unstable();
        offsets.dedup();
        let fits = |d: [i64; 3], v: usize| {
            let u = source[v] as usize;
            let qv = std::array::from_fn(|a| q[3 * u + a] + d[a]);
            (err2(qv, positions[v]) <= bound2).then_some(qv)
        };
        let Some(best) = offsets.into_iter().max_by_key(|&d| {
            members
                .iter()
                .filter(|&&v| fits(d, v as usize).is_some())
                .count()
        }) else {
            continue;
        };
        // Components are snapped in order, so a copy of a copy reads its source snapped.
        let snapped: Vec<(usize, [i64; 3])> = members
            .iter()
            .filter_map(|&v| fits(best, v as usize).map(|qv| (v as usize, qv)))
            .collect();
        for (v, qv) in snapped {
            q[3 * v..3 * v + 3].copy_from_slice(&qv);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_grid_is_the_coarsest_power_of_two_within_its_share_of_the_budget() {
        // Two targets, |D| = 3 and 4 at vertex 0 (reach 7), smaller elsewhere.
        let deltas = vec![
            vec![[3.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
            vec![[0.0, 4.0, 0.0], [0.0, 0.0, 1.0]],
        ];
        let exact = 1.0 / 65536.0;
        let step = |e: f64, g: WeightGrid| budget_weight_step(exact, &deltas, Some(e), g);
        // s/2 · 7 ≤ share · e: s ≤ 2 · share · e / 7, floored to a power of two.
        for e in [0.01, 0.07, 0.3] {
            for g in [WEIGHTS, COARSE_WEIGHTS] {
                let s = step(e, g);
                let allowed = 2.0 * g.share * e / 7.0;
                assert!(s.log2().fract() == 0.0, "{s} is a power of two");
                assert!(s <= allowed && (2.0 * s > allowed || s == g.coarsest.exp2()));
                assert!(s <= g.coarsest.exp2());
            }
            // Four times the share: four times the step, where neither grid is capped.
            if step(e, WEIGHTS) < 1.0 / 256.0 {
                assert_eq!(step(e, COARSE_WEIGHTS), 4.0 * step(e, WEIGHTS));
            }
        }
        assert!(step(0.01, WEIGHTS) < 1.0 / 256.0 && step(0.3, WEIGHTS) == 1.0 / 256.0);
        // The caps: 1/256 and 1/16 however large the budget.
        assert_eq!(step(100.0, WEIGHTS), 1.0 / 256.0);
        assert_eq!(step(100.0, COARSE_WEIGHTS), 1.0 / 16.0);
        // A lossless grid coarser than the budget's is kept, and so is any without a budget.
        assert_eq!(
            budget_weight_step(0.5, &deltas, Some(0.01), COARSE_WEIGHTS),
            0.5
        );
        assert_eq!(
            budget_weight_step(exact, &deltas, None, COARSE_WEIGHTS),
            exact
        );
    }

    /// The counts `step_count` tries for a file whose size is `size(m)`, and the best.
    fn search(first: usize, cap: usize, size: impl Fn(usize) -> u64) -> (Vec<usize>, usize) {
        let (mut up, mut improved_up) = (true, false);
        let (mut tried, mut best) = (Vec::new(), (u64::MAX, 0));
        let mut next = Some(first);
        while let Some(m) = next {
            tried.push(m);
            let smaller = size(m) < best.0;
            if smaller {
                improved_up |= up && m > first;
                best = (size(m), m);
            }
            next = step_count(
                true,
                (&mut up, &mut false),
                improved_up,
                first,
                m,
                cap,
                smaller,
            );
        }
        (tried, best.1)
    }

    #[test]
    fn the_count_search_finds_the_minimum_of_a_unimodal_size_either_way() {
        // |log2(m / best)| as the size: unimodal, minimum at `best`.
        let at =
            |best: usize| move |m: usize| (m.ilog2() as i64 - best.ilog2() as i64).unsigned_abs();
        assert_eq!(search(512, 4096, at(1024)), (vec![512, 1024, 2048], 1024));
        assert_eq!(search(512, 4096, at(512)), (vec![512, 1024, 256], 512));
        assert_eq!(
            search(512, 4096, at(128)),
            (vec![512, 1024, 256, 128, 64], 128)
        );
        assert_eq!(search(128, 4096, at(32)), (vec![128, 256, 64, 32], 32));
        // The cap stops the doubling, even while it pays.
        assert_eq!(search(512, 2047, at(4096)), (vec![512, 1024], 1024));
        assert_eq!(search(512, 1023, at(4096)), (vec![512, 256], 512));
        // Without the search only the first count is tried.
        let (mut up, improved) = (true, false);
        assert_eq!(
            step_count(false, (&mut up, &mut false), improved, 512, 512, 4096, true),
            None
        );
    }

    #[test]
    fn counts_between_the_doublings_close_in_on_the_minimum_of_a_unimodal_size() {
        // The doubling search, then between_count until it has nothing left, on |m − 416|.
        let size = |m: usize| m.abs_diff(416) as u64;
        let (tried, mut best) = search(512, 4096, size);
        let mut trials: Vec<Trial> = tried
            .iter()
            .map(|&m| Trial {
                control_points: m,
                bytes: Some(size(m) as usize),
                max_error: None,
            })
            .collect();
        while let Some(m) = between_count(best, &trials) {
            assert!(trials.iter().all(|t| t.control_points != m), "{m} twice");
            trials.push(Trial {
                control_points: m,
                bytes: Some(size(m) as usize),
                max_error: None,
            });
            if size(m) < size(best) {
                best = m;
            }
        }
        let order: Vec<usize> = trials.iter().map(|t| t.control_points).collect();
        // 384 wins, then 320 and 352 below it lose, 448 above wins, and 416 between.
        assert_eq!(order, [512, 1024, 256, 384, 320, 352, 448, 416]);
        assert_eq!(best, 416);
        // Gaps under an eighth of the best count are left: 416's neighbours are 384 and 448.
        assert_eq!(between_count(416, &trials), None);
        // Nothing tried beside the best: nothing between.
        let alone = [Trial {
            control_points: 64,
            bytes: Some(1),
            max_error: None,
        }];
        assert_eq!(between_count(64, &alone), None);
    }

    #[test]
    fn a_search_that_can_double_once_finds_the_same_counts_from_the_top() {
        // encode_at starts from 2·first when 2·first ≤ cap < 4·first: the same counts are
        // tried (in another order) and the same one wins, wherever the minimum is.
        let at =
            |best: usize| move |m: usize| (m.ilog2() as i64 - best.ilog2() as i64).unsigned_abs();
        for (first, cap) in [(512, 1024), (512, 1500), (512, 2047), (128, 370)] {
            for best in [16, 32, 64, 128, 256, 512, 1024, 2048, 4096] {
                let (mut a, wa) = search(first, cap, at(best));
                let (mut b, wb) = search(2 * first, cap, at(best));
                a.sort_unstable();
                b.sort_unstable();
                assert_eq!(
                    (a, wa),
                    (b, wb),
                    "first {first}, cap {cap}, minimum at {best}"
                );
            }
        }
    }

    #[test]
    fn meta_names_the_source_file_without_its_directory() {
        let mut a = crate::synth::mini(true);
        a.source = "/home/someone/private/shots/take_07.glb".into();
        let (bytes, _) = encode(&a, &EncodeOptions::default(), |_| {}).unwrap();
        let meta = Decoder::new(&bytes).unwrap().info().meta.clone().unwrap();
        let v: serde_json::Value = serde_json::from_str(&meta).unwrap();
        assert_eq!(v["source"], "take_07.glb", "{meta}");
        assert!(!meta.contains("private"), "{meta}");
        // The budget to four significant digits.
        let opts = EncodeOptions {
            max_error: Some(0.012416260420329924),
            ..Default::default()
        };
        let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
        let meta = Decoder::new(&bytes).unwrap().info().meta.clone().unwrap();
        assert!(meta.contains(r#""max_error":0.01242"#), "{meta}");
    }

    /// Times as an exporter that adds an f32 step writes them (Khronos AnimatedMorphSphere).
    fn accumulated(n: usize, step: f32) -> Vec<f64> {
        let mut t = 0f32;
        (0..n)
            .map(|_| {
                let x = t;
                t += step;
                f64::from(x)
            })
            .collect()
    }

    /// Three corners within a tenth of a step of each other round to one point; one of
    /// them moves one step on one axis, and no coordinate ends more than a step from its
    /// position.
    #[test]
    fn a_collapsed_triangle_gets_one_corner_moved_to_its_second_nearest_point() {
        let p = [
            [0.02, 0.01, 0.0],
            [0.08, 0.0, 0.01],
            [0.0, 0.09, 0.0],
            [5.0, 5.0, 5.0],
        ];
        let tris = [[0u32, 1, 2], [1, 3, 2]];
        let step = 1.0;
        let mut q: Vec<i64> = p
            .iter()
            .flat_map(|x| x.iter().map(|&c| quantize(c, step)))
            .collect();
        assert_eq!(&q[0..3], &q[3..6]);
        assert_eq!(&q[0..3], &q[6..9]);
        assert!(nudge_collapsed(&mut q, &p, [0.0; 3], step, &tris));
        let c = |v: usize| &q[3 * v..3 * v + 3];
        assert!(c(0) != c(1) || c(1) != c(2), "still collapsed: {q:?}");
        let moved: usize = (0..9).filter(|&i| q[i] != 0).count();
        assert_eq!(moved, 1, "{q:?}");
        for (i, &x) in q[..9].iter().enumerate() {
            assert!((x as f64 - p[i / 3][i % 3]).abs() <= 1.0, "{i}: {x}");
        }
        // Nothing to do where no triangle collapses.
        let mut r = q.clone();
        assert!(!nudge_collapsed(&mut r, &p, [0.0; 3], step, &tris));
        assert_eq!(r, q);
    }

    #[test]
    fn times_within_the_tolerance_of_a_grid_are_stored_on_it() {
        let t = accumulated(217, 1.0 / 30.0);
        // The f32 sums drift off k/30 s by more than f32 rounding of each key.
        assert!(t.iter().enumerate().any(|(k, &x)| {
            (x - k as f64 / 30.0).abs() > 4.0 * f64::from(f32::EPSILON) * x.abs()
        }));
        match times_of(&t) {
            Times::Uniform { start, step } => {
                assert_eq!(start, 0.0);
                assert!((step - 1.0 / 30.0).abs() < 1e-6, "{step}");
                for (k, &x) in t.iter().enumerate() {
                    assert!((x - step * k as f64).abs() <= TIME_TOLERANCE * step);
                }
            }
            other => panic!("{other:?}"),
        }
        // Two clips with a gap: a grid.
        let mut g = accumulated(40, 1.0 / 24.0);
        let end = g[39];
        g.extend(accumulated(30, 1.0 / 24.0).iter().map(|x| x + end + 0.5));
        assert!(
            matches!(times_of(&g), Times::Grid { .. }),
            "{:?}",
            times_of(&g)
        );
        // One key moved by a thousandth of an interval: kept as given.
        let mut off = t.clone();
        off[100] += 1e-3 / 30.0;
        assert!(matches!(times_of(&off), Times::Explicit(_)));
    }

    #[test]
    fn snapped_copies_repeat_their_source_and_stay_within_the_roundings_bound() {
        // A rough 4 × 3 patch and three copies moved by offsets that are not multiples of
        // the step, and one moved a little and scaled (not a copy within a step).
        let step = 0.1;
        let patch = |at: [f64; 3], scale: f64| -> Vec<[f64; 3]> {
            (0..12)
                .map(|i| {
                    let (x, y) = ((i % 4) as f64, (i / 4) as f64);
                    let z = ((i * 7919) % 13) as f64 * 0.037;
                    [
                        at[0] + scale * 0.91 * x,
                        at[1] + scale * 1.07 * y,
                        at[2] + scale * z,
                    ]
                })
                .collect()
        };
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for (k, (at, scale)) in [
            ([0.0, 0.0, 0.0], 1.0),
            ([5.013, -0.377, 0.0611], 1.0),
            ([-2.5071, 3.3333, 1.2345], 1.0),
            ([9.04, 9.04, 9.04], 1.0),
            ([-7.0, 1.0, 2.0], 1.2),
        ]
        .into_iter()
        .enumerate()
        {
            positions.extend(patch(at, scale));
            let b = 12 * k as u32;
            for y in 0..2u32 {
                for x in 0..3u32 {
                    let v = b + 4 * y + x;
                    triangles.push([v, v + 1, v + 5]);
                    triangles.push([v, v + 5, v + 4]);
                }
            }
        }
        let origin = [-10.0, -10.0, -10.0];
        let mut q: Vec<i64> = positions
            .iter()
            .flat_map(|p| (0..3).map(move |a| quantize(p[a] - origin[a], step)))
            .collect();
        let rounded = q.clone();
        snap_copies(&mut q, &positions, origin, step, &triangles);
        let bound = 3f64.sqrt() / 2.0 * step * (1.0 + 1e-9);
        for (v, p) in positions.iter().enumerate() {
            let e: f64 = (0..3)
                .map(|a| (origin[a] + dequantize(q[3 * v + a], step) - p[a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(e <= bound, "vertex {v}: {e} over {bound}");
        }
        // Each copy's integers are, but where that would take a vertex beyond the bound,
        // an earlier patch's moved by one offset: most of them, and more than the rounding
        // alone left so.
        let off = |q: &[i64], k: usize, j: usize, i: usize| -> [i64; 3] {
            std::array::from_fn(|a| q[3 * (12 * k + i) + a] - q[3 * (12 * j + i) + a])
        };
        let repeated = |q: &[i64], k: usize| {
            (0..k)
                .map(|j| {
                    let mut d: Vec<[i64; 3]> = (0..12).map(|i| off(q, k, j, i)).collect();
                    d.sort_unstable();
                    d.chunk_by(|a, b| a == b).map(<[_]>::len).max().unwrap_or(0)
                })
                .max()
                .unwrap_or(0)
        };
        let (mut now, mut before) = (0, 0);
        for k in 1..4 {
            let (n, b) = (repeated(&q, k), repeated(&rounded, k));
            assert!(n >= 9 && n >= b, "copy {k}: {n} of 12, {b} rounded");
            (now, before) = (now + n, before + b);
        }
        assert!(now > before, "{now} against {before}");
        assert!(
            rounded[36..144] != q[36..144],
            "the rounding already repeated the patch"
        );
        assert_eq!(rounded[144..], q[144..]);
    }
}
