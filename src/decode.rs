//! The decoder library: open a `.fxz` file, ask for frame i or time t, get positions.
//!
//! Opening parses and validates everything (every size against the file and the
//! [`Limits`]), dequantises, and builds the basis: from the `BASS` section for stored-basis
//! files, or by the spec's rebuild procedure for implicit-basis files (cargo feature
//! `solver`). Expressions-mode files are reconstructed into their target shapes once, so a
//! frame is one weighted sum; frames-mode files decode each frame as `rest + B P_f + R_f`.

use crate::basis::Basis;
use crate::error::{Error, Result};
use crate::format::container::{self, SectionInfo, Version};
use crate::format::{BasisKind, FileModel, Interpolation, Mode, PendingResidual, Times};
use crate::limits::Limits;
use crate::quant::dequantize;

/// A named clip of the weight track (`CLIP`, spec §4.11): keys `first_key ..
/// first_key + key_count`, from `start` to `end` seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipInfo {
    /// Its name (a glTF animation's name).
    pub name: String,
    /// Index of its first key.
    pub first_key: usize,
    /// Number of keys.
    pub key_count: usize,
    /// Time of its first key, seconds.
    pub start: f64,
    /// Time of its last key, seconds.
    pub end: f64,
}

/// What a file holds, without decoding any frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// Format version.
    pub version: Version,
    /// Parameter layout.
    pub mode: Mode,
    /// Basis transport.
    pub basis_kind: BasisKind,
    /// Output vertices.
    pub vertex_count: usize,
    /// Welded vertices.
    pub welded_count: usize,
    /// Triangles.
    pub triangle_count: usize,
    /// Control points.
    pub control_points: usize,
    /// Fixed vertices.
    pub fixed_count: usize,
    /// Targets (expressions mode).
    pub target_count: usize,
    /// Frames (keys).
    pub frame_count: usize,
    /// Whether a residual layer is present.
    pub has_residual: bool,
    /// Energy weights and mass code.
    pub ks: f64,
    /// Bending weight.
    pub kb: f64,
    /// Mass code: 0 Voronoi, 1 barycentric.
    pub mass: u8,
    /// Interpolation between keys.
    pub interpolation: Interpolation,
    /// Bounding-box diagonal of the source (model units).
    pub diagonal: f64,
    /// Duration from the first to the last key, seconds.
    pub duration: f64,
    /// Target names.
    pub names: Vec<String>,
    /// Each target's default weight (`POSE`, spec §4.13; empty: every weight 0).
    pub default_weights: Vec<f32>,
    /// Metadata JSON, if any.
    pub meta: Option<String>,
    /// Sections with their sizes, in file order.
    pub sections: Vec<SectionInfo>,
    /// Named clips of the track, in key order (empty: the track is one unnamed clip).
    pub clips: Vec<ClipInfo>,
    /// File size, bytes.
    pub file_bytes: u64,
}

/// Parses and validates a file, returning its model and info (no basis is built).
///
/// # Errors
/// Any format, checksum, limit or unsupported-version error.
pub fn parse(bytes: &[u8], limits: &Limits) -> Result<(FileModel, Info)> {
    parse_deferring(bytes, limits, false).map(|(m, i, _)| (m, i))
}

/// [`parse`], leaving the residual to decode when `defer` is set
/// ([`FileModel::from_sections_deferred`]): an implicit basis does not depend on it, so a
/// decoder can rebuild it while another thread decodes RESI.
fn parse_deferring(
    bytes: &[u8],
    limits: &Limits,
    defer: bool,
) -> Result<(FileModel, Info, Option<PendingResidual>)> {
    let (version, entries) = container::read_table(bytes, limits)?;
    let mut sections = Vec::with_capacity(entries.len());
    let mut infos = Vec::with_capacity(entries.len());
    for e in &entries {
        infos.push(SectionInfo {
            tag: container::tag_str(&e.tag),
            required: e.required,
            stored_len: e.stored_len,
            raw_len: e.raw_len,
        });
        sections.push(container::load(bytes, e)?);
    }
    let (model, pending) = if defer {
        FileModel::from_sections_deferred(&sections, limits)?
    } else {
        (FileModel::from_sections(&sections, limits)?, None)
    };
    let duration = match &model.times {
        Times::Uniform { step, .. } => *step * (model.frame_count.saturating_sub(1)) as f64,
        Times::Explicit(t) => t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0),
        Times::Grid { step, k, .. } => step * k.last().copied().unwrap_or(0) as f64,
    };
    let info = Info {
        version,
        mode: model.mode,
        basis_kind: model.basis_kind,
        vertex_count: model.vertex_count as usize,
        welded_count: model.welded_count(),
        triangle_count: model.triangles.len(),
        control_points: model.handles.len(),
        fixed_count: model.fixed.len(),
        target_count: model.target_count as usize,
        frame_count: model.frame_count as usize,
        has_residual: model.residual.is_some() || pending.is_some(),
        ks: model.ks,
        kb: model.kb,
        mass: model.mass,
        interpolation: model.interpolation,
        diagonal: model.diagonal,
        duration,
        names: model.names.clone(),
        default_weights: model.default_weights.clone().unwrap_or_default(),
        meta: model.meta.clone(),
        sections: infos,
        file_bytes: bytes.len() as u64,
        clips: model
            .clips
            .iter()
            .enumerate()
            .map(|(i, (name, first))| {
                let first = *first as usize;
                let next = model
                    .clips
                    .get(i + 1)
                    .map_or(model.frame_count as usize, |c| c.1 as usize);
                ClipInfo {
                    name: name.clone(),
                    first_key: first,
                    key_count: next - first,
                    start: model.times.at(first),
                    end: model.times.at(next.saturating_sub(1)),
                }
            })
            .collect(),
    };
    Ok((model, info, pending))
}

/// Reads only the information of a file (validates everything, builds no basis).
///
/// # Errors
/// As [`parse`].
pub fn read_info(bytes: &[u8], limits: &Limits) -> Result<Info> {
    parse(bytes, limits).map(|(_, i)| i)
}

/// Dequantised rest positions (welded × 3).
pub fn rest_positions(model: &FileModel) -> Vec<f64> {
    model.rest_dequantised()
}

/// Builds the decoder's basis for a model (spec §5).
///
/// # Errors
/// [`Error::Unsupported`] for an implicit basis without the `solver` feature; solver or
/// constraint errors for a file whose surface cannot carry its constraints.
pub fn model_basis(model: &FileModel, rest: &[f64]) -> Result<Basis> {
    model_basis_within(model, rest, &Limits::default())
}

/// [`model_basis`] under `limits`: an implicit basis whose sparse factor (its fill predicted
/// by the symbolic analysis) would exceed `limits.max_memory_bytes` is refused before the
/// numeric factorisation allocates it.
///
/// # Errors
/// As [`model_basis`], and [`Error::LimitExceeded`].
pub fn model_basis_within(model: &FileModel, rest: &[f64], limits: &Limits) -> Result<Basis> {
    let n = model.welded_count();
    let m = model.handles.len();
    if model.mode == Mode::Lattice {
        // No control points: the basis has no columns.
        return Ok(Basis::from_row_major(n, 0, Vec::new()));
    }
    match (&model.basis, model.basis_kind) {
        (Some(b), BasisKind::Stored) => Ok(Basis::from_row_major(
            n,
            m,
            b.q.iter().map(|&q| dequantize(q, b.step)).collect(),
        )),
        _ => rebuild_basis(model, rest, limits),
    }
}

/// The welded rest surface of a file (its own vertex order, maps the identity).
///
/// # Errors
/// [`Error::Format`] for a triangle whose three corners coincide (spec §5 rule 1 makes
/// such a file invalid: even the floored area is zero).
#[cfg(feature = "solver")]
pub fn welded_surface(model: &FileModel, rest: &[f64]) -> Result<crate::mesh::Surface> {
    let n = model.welded_count();
    let positions: Vec<[f64; 3]> = rest.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    for (f, t) in model.triangles.iter().enumerate() {
        let (d, _) = crate::mesh::operator::floored_double_area(t.map(|v| positions[v as usize]));
        if !(d > 0.0 && d.is_finite()) {
            return Err(Error::format(
                0,
                crate::format::FormatErrorKind::UndefinedBasis,
                format!(
                    "MESH: triangle {f} has all three corners at one point, the basis is undefined"
                ),
            ));
        }
    }
    Ok(crate::mesh::Surface {
        positions,
        triangles: model.triangles.clone(),
        file_to_welded: (0..n as u32).collect(),
        welded_to_file: (0..n as u32).collect(),
        warnings: Vec::new(),
    })
}

/// The solver of an implicit-basis file's surface and constraints (spec §5): `Q_UU` alone,
/// analysed, its fill checked against the limits before any numeric work.
#[cfg(feature = "solver")]
fn implicit_solver(
    model: &FileModel,
    rest: &[f64],
    limits: &Limits,
) -> Result<crate::solve::ConstrainedSolver> {
    use crate::mesh::operator::{Energy, MassKind};
    use crate::solve::{ConstrainedSolver, Constraints};
    let surface = welded_surface(model, rest)?;
    let mass = MassKind::from_code(model.mass).ok_or_else(|| {
        Error::format(
            0,
            crate::format::FormatErrorKind::InvalidValue,
            "HEAD: unknown mass type",
        )
    })?;
    let c = Constraints {
        handles: model.handles.clone(),
        fixed: model.fixed.clone(),
    };
    let energy = Energy {
        ks: model.ks,
        kb: model.kb,
        mass,
    };
    // The constraints were read from CTRL, so a component they leave free is the file's
    // fault (spec §5 rule 5), not the caller's.
    let solver = ConstrainedSolver::new(&surface, energy, &c).map_err(|e| match e {
        Error::Constraint(msg) => {
            Error::format(0, crate::format::FormatErrorKind::UndefinedBasis, msg)
        }
        e => e,
    })?;
    // The factor's fill is the one allocation the header's counts cannot bound (a grid of a
    // million vertices fills far more than a strip of them); the symbolic analysis knows it.
    let fill = (solver.factor_values() as u64).saturating_mul(8);
    if fill > limits.max_memory_bytes {
        return Err(Error::LimitExceeded {
            what: "sparse factor of the implicit basis (bytes)",
            requested: fill,
            limit: limits.max_memory_bytes,
        });
    }
    Ok(solver)
}

#[cfg(feature = "solver")]
fn rebuild_basis(model: &FileModel, rest: &[f64], limits: &Limits) -> Result<Basis> {
    implicit_solver(model, rest, limits)?.basis()
}

/// Expressions mode, implicit basis: `D_j = B P_j + R_j` for every target by 3·K direct
/// solves ([`crate::solve::ConstrainedSolver::add_targets`]) instead of m basis columns and a
/// product; K × welded × 3. A residual, if any, is decoded column by column beside the
/// rebuild (a thread of its own with the `threads` feature) and added where it belongs, so
/// its integers are never all held at once.
///
/// # Errors
/// RESI's own error first if it fails (the full parse would have stopped there), then the
/// rebuild's.
#[cfg(feature = "solver")]
fn implicit_targets(
    model: &FileModel,
    rest: &[f64],
    limits: &Limits,
    residual: Option<&PendingResidual>,
) -> Result<Vec<f64>> {
    let (n, m, k) = (
        model.welded_count(),
        model.handles.len(),
        model.target_count as usize,
    );
    let p = crate::quant::parameter_columns(&model.params.q, model.params.step, m, k);
    let mut targets = vec![0.0f64; k * n * 3];
    let slabs = crate::solve::Slabs::new(&mut targets, n);
    // RESI's layout is the targets': column j is target j's welded × 3 values.
    let decode = || {
        let Some(r) = residual else { return Ok(()) };
        let add = |j: usize, q: &[i64], step: f64| {
            slabs.add(j, |i| [0, 1, 2].map(|a| dequantize(q[3 * i + a], step)));
        };
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| r.decode_columns(add)))
            .unwrap_or_else(|_| Err(Error::Solver("the residual's decoding panicked".into())))
    };
    // RESI decodes on its own thread while this one assembles and factorises `Q_UU`, then
    // joins the solves.
    #[cfg(feature = "threads")]
    let (solved, decoded) = std::thread::scope(|sc| {
        let resi = sc.spawn(decode);
        let joined = || joined_residual(resi);
        match implicit_solver(model, rest, limits) {
            Ok(solver) => solver.add_targets(&p, k, &slabs, joined),
            Err(e) => (Err(e), joined()),
        }
    });
    #[cfg(not(feature = "threads"))]
    let (solved, decoded) = match implicit_solver(model, rest, limits) {
        Ok(solver) => solver.add_targets(&p, k, &slabs, decode),
        Err(e) => (Err(e), decode()),
    };
    decoded?;
    solved?;
    drop(slabs);
    Ok(targets)
}

/// The result of the thread that decoded RESI; its panic (a bug) is an error, not the
/// caller's panic.
#[cfg(feature = "threads")]
fn joined_residual<T>(h: std::thread::ScopedJoinHandle<'_, Result<T>>) -> Result<T> {
    h.join()
        .unwrap_or_else(|_| Err(Error::Solver("the residual's thread panicked".into())))
}

/// Targets kept target-major (K × n × 3, so a blend reads only the targets whose weight is
/// not zero) from products `at(i, 3j + a)` that come vertex-major.
#[cfg(feature = "encoder")]
fn target_major(n: usize, k: usize, at: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let mut t = vec![0.0f64; k * n * 3];
    for i in 0..n {
        for j in 0..k {
            for a in 0..3 {
                t[(j * n + i) * 3 + a] = at(i, 3 * j + a);
            }
        }
    }
    t
}

/// Adds `R_j` to target displacements (K × welded × 3, the residual's own layout).
#[cfg(feature = "encoder")]
fn add_target_residual(t: &mut [f64], model: &FileModel) {
    if let Some(r) = &model.residual {
        for (x, &q) in t.iter_mut().zip(&r.q) {
            *x += dequantize(q, r.step);
        }
    }
}

#[cfg(not(feature = "solver"))]
fn rebuild_basis(_: &FileModel, _: &[f64], _: &Limits) -> Result<Basis> {
    Err(Error::Unsupported(
        "this file has an implicit basis, which needs the decoder's 'solver' feature (sparse Cholesky); build the decoder with the solver feature or encode the file with a stored basis".into(),
    ))
}

/// Output vertices reconstructed together by the decoder (a 3 KB stack buffer of f64 sums).
const BLOCK: usize = 128;

/// Widest welded range a block blends as one flat slice (a 12 KB stack buffer).
const SPAN: usize = 512;

/// Keys [`Decoder::decode_range`] blends in one pass over the targets (expressions mode):
/// 96 KB of sums, within a core's L2 cache.
const KEYS: usize = 8;

/// The lowest welded vertex of a block and the length of the range from it to the highest.
#[inline]
fn welded_span(ws: &[u32]) -> (u32, usize) {
    let (lo, hi) = ws
        .iter()
        .fold((u32::MAX, 0), |(lo, hi), &w| (lo.min(w), hi.max(w)));
    (lo, (hi as usize + 1).saturating_sub(lo as usize))
}

/// Lattice mode (spec §6): frame f at welded vertex w is `o_f + s_f · k_f[w]` per axis, kept
/// as its displacement from the rest position (F × welded × 3) so that every mode's frame is
/// `rest + displacement`.
fn lattice_displacements(l: &crate::format::Lattices, rest: &[f64]) -> Vec<f64> {
    let n3 = rest.len();
    let mut d = Vec::with_capacity(l.k.len());
    for (f, k) in l.k.chunks_exact(n3.max(1)).enumerate() {
        for (i, (&k, &r)) in k.iter().zip(rest).enumerate() {
            let a = i % 3;
            d.push(crate::format::lattice_point(l.origin[f][a], l.step[f][a], k) - r);
        }
    }
    d
}

/// An open `.fxz` file, ready to decode frames.
pub struct Decoder {
    model: FileModel,
    info: Info,
    rest: Vec<f64>,
    /// Built at open in frames mode; in expressions mode with an implicit basis the targets
    /// are solved for directly and `B` is rebuilt only if a caller asks for it.
    basis: std::sync::OnceLock<Basis>,
    /// Expressions mode: reconstructed target displacements, K × welded × 3 (a blend reads
    /// only the targets whose weight is not zero). Lattice mode: every frame's displacement
    /// from the rest positions, F × welded × 3 (`o + s · k − rest`).
    targets: Vec<f64>,
    /// The bounds it was opened with (a lazy basis rebuild stays within them).
    limits: Limits,
    /// An implicit expressions file's RESI, still coded: its values are in `targets`, and
    /// [`Decoder::file_model`] decodes its integers again only if asked.
    residual_source: Option<PendingResidual>,
    /// The model with that residual, built on the first call of [`Decoder::file_model`].
    full_model: std::sync::OnceLock<FileModel>,
}

impl Decoder {
    /// Opens a file with the default [`Limits`].
    ///
    /// # Errors
    /// As [`Decoder::with_limits`].
    pub fn new(bytes: &[u8]) -> Result<Decoder> {
        Self::with_limits(bytes, Limits::default())
    }

    /// Opens a file, refusing anything beyond `limits`.
    ///
    /// # Errors
    /// Format, checksum, limit, unsupported-version or solver errors; never panics.
    pub fn with_limits(bytes: &[u8], limits: Limits) -> Result<Decoder> {
        #[cfg(feature = "solver")]
        if let Some(d) = Self::open_deferred(bytes, &limits)? {
            return Ok(d);
        }
        let (model, info) = parse(bytes, &limits)?;
        let rest = rest_positions(&model);
        if let Some(l) = &model.lattice {
            let frames = lattice_displacements(l, &rest);
            return Ok(Decoder::with_targets(
                model, info, rest, limits, frames, None,
            ));
        }
        #[cfg(feature = "solver")]
        if model.mode == Mode::Expressions && model.basis_kind == BasisKind::Implicit {
            let targets = implicit_targets(&model, &rest, &limits, None)?;
            return Ok(Decoder::with_targets(
                model, info, rest, limits, targets, None,
            ));
        }
        let basis = model_basis_within(&model, &rest, &limits)?;
        Self::assemble(model, info, rest, basis, limits)
    }

    /// An implicit-basis file with a residual: every section but RESI is parsed first, then
    /// RESI is decoded beside the rebuild (with the `threads` feature, on a thread of its
    /// own while the other assembles and factorises the energy matrix, which do not depend
    /// on it). In expressions mode its columns are added into the targets as they are
    /// decoded and not kept (ICT-FaceKit: 35 MB of integers); [`Decoder::file_model`]
    /// decodes them again if asked. `None` for other files.
    #[cfg(feature = "solver")]
    fn open_deferred(bytes: &[u8], limits: &Limits) -> Result<Option<Decoder>> {
        let (_, entries) = container::read_table(bytes, limits)?;
        let has = |t: &[u8; 4]| entries.iter().any(|e| &e.tag == t);
        if !has(b"RESI") || has(b"BASS") {
            return Ok(None);
        }
        let (mut model, info, pending) = match parse_deferring(bytes, limits, true) {
            Ok(p) => p,
            // A bad file is reported as the full parse finds it (the deferred parse skips
            // RESI, which comes before some other checks).
            Err(e) => return Err(parse(bytes, limits).err().unwrap_or(e)),
        };
        let Some(pending) = pending else {
            return Ok(None);
        };
        let rest = rest_positions(&model);
        if (model.mode, model.basis_kind) == (Mode::Expressions, BasisKind::Implicit) {
            let targets = implicit_targets(&model, &rest, limits, Some(&pending))?;
            return Ok(Some(Decoder::with_targets(
                model,
                info,
                rest,
                *limits,
                targets,
                Some(pending),
            )));
        }
        // Frames mode: every frame reads the residual, which is kept. A residual that fails
        // to decode is the error, whatever the rebuild said: the full parse stops there.
        #[cfg(feature = "threads")]
        let (basis, residual) = std::thread::scope(|sc| {
            let resi = sc.spawn(|| pending.decode());
            let basis = model_basis_within(&model, &rest, limits);
            (basis, joined_residual(resi))
        });
        // One thread: RESI first, so a bad one costs no rebuild.
        #[cfg(not(feature = "threads"))]
        let (basis, residual) = {
            let r = pending.decode()?;
            (model_basis_within(&model, &rest, limits), Ok::<_, Error>(r))
        };
        model.residual = Some(residual?);
        Self::assemble(model, info, rest, basis?, *limits).map(Some)
    }

    /// A decoder over displacements already reconstructed (expressions mode's targets,
    /// lattice mode's frames), with no basis built.
    fn with_targets(
        model: FileModel,
        info: Info,
        rest: Vec<f64>,
        limits: Limits,
        targets: Vec<f64>,
        residual_source: Option<PendingResidual>,
    ) -> Decoder {
        Decoder {
            model,
            info,
            rest,
            limits,
            basis: std::sync::OnceLock::new(),
            targets,
            residual_source,
            full_model: std::sync::OnceLock::new(),
        }
    }

    /// Opens bytes the encoder has just written with the basis it built for them, skipping
    /// the rebuild: the encoder's candidates are measured this way, and its final report
    /// always reopens the chosen bytes with [`Decoder::new`].
    #[cfg(feature = "encoder")]
    pub(crate) fn with_known_basis(bytes: &[u8], basis: Basis) -> Result<Decoder> {
        let (model, info) = parse(bytes, &Limits::default())?;
        if basis.rows() != model.welded_count() || basis.cols() != model.handles.len() {
            return Err(Error::InvalidArgument(
                "the given basis does not fit the file".into(),
            ));
        }
        let rest = rest_positions(&model);
        if model.mode == Mode::Expressions {
            // The targets by one blocked product (the encoder measures many candidates; the
            // decoder proper reconstructs with the row kernel, equal to rounding).
            let (n, m, k) = (
                model.welded_count(),
                model.handles.len(),
                model.target_count as usize,
            );
            let p = crate::quant::parameter_columns(&model.params.q, model.params.step, m, k);
            let bp = basis.times(&p, 3 * k);
            let mut targets = target_major(n, k, |i, c| bp[(i, c)]);
            add_target_residual(&mut targets, &model);
            return Ok(Decoder {
                model,
                info,
                rest,
                limits: Limits::default(),
                basis: std::sync::OnceLock::from(basis),
                targets,
                residual_source: None,
                full_model: std::sync::OnceLock::new(),
            });
        }
        Self::assemble(model, info, rest, basis, Limits::default())
    }

    /// Opens expressions-mode bytes the encoder has just written with the basis part of the
    /// targets, `B̂ P̂`, that it already computed: `prediction(i, c)` for welded vertex `i` in
    /// the decoder's (output-order) numbering and column `3·target + axis`. Skips the rebuild
    /// and the product each candidate step would otherwise repeat; the basis itself is
    /// rebuilt only if something asks for it.
    #[cfg(feature = "encoder")]
    pub(crate) fn with_known_prediction(
        bytes: &[u8],
        prediction: impl Fn(usize, usize) -> f64,
    ) -> Result<Decoder> {
        let (model, info) = parse(bytes, &Limits::default())?;
        if model.mode != Mode::Expressions {
            return Err(Error::InvalidArgument(
                "a known prediction opens only an expressions-mode file".into(),
            ));
        }
        let rest = rest_positions(&model);
        let mut targets = target_major(
            model.welded_count(),
            model.target_count as usize,
            prediction,
        );
        add_target_residual(&mut targets, &model);
        Ok(Decoder {
            model,
            info,
            rest,
            limits: Limits::default(),
            basis: std::sync::OnceLock::new(),
            targets,
            residual_source: None,
            full_model: std::sync::OnceLock::new(),
        })
    }

    fn assemble(
        model: FileModel,
        info: Info,
        rest: Vec<f64>,
        basis: Basis,
        limits: Limits,
    ) -> Result<Decoder> {
        let mut d = Decoder {
            model,
            info,
            rest,
            limits,
            basis: std::sync::OnceLock::from(basis),
            targets: Vec::new(),
            residual_source: None,
            full_model: std::sync::OnceLock::new(),
        };
        if d.model.mode == Mode::Expressions {
            let (n, k) = (d.model.welded_count(), d.target_count());
            let b = d.basis()?;
            let mut t = vec![0.0f64; k * n * 3];
            for j in 0..k {
                for w in 0..n {
                    t[(j * n + w) * 3..(j * n + w) * 3 + 3].copy_from_slice(&d.column_at(b, j, w));
                }
            }
            d.targets = t;
        }
        Ok(d)
    }

    /// The file's information.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// The named clips of the track (empty: one unnamed clip).
    pub fn clips(&self) -> &[ClipInfo] {
        &self.info.clips
    }

    /// Positions at time `t` seconds into clip `clip` (clamped to the clip's own keys, so
    /// one clip never plays into the next), with the file's interpolation.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a clip out of range, a non-finite `t` or a wrong buffer.
    pub fn sample_clip(&self, clip: usize, t: f64, out: &mut [f32]) -> Result<()> {
        let c = self.info.clips.get(clip).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "clip {clip} out of range ({} clips)",
                self.info.clips.len()
            ))
        })?;
        if !t.is_finite() {
            return Err(Error::InvalidArgument(format!("time {t} is not finite")));
        }
        self.sample((c.start + t.max(0.0)).min(c.end), out)
    }

    /// Output vertices per frame.
    pub fn vertex_count(&self) -> usize {
        self.model.vertex_count as usize
    }

    /// Frames (keys).
    pub fn frame_count(&self) -> usize {
        self.model.frame_count as usize
    }

    /// Number of morph targets (0 in frames mode).
    pub fn target_count(&self) -> usize {
        self.model.target_count as usize
    }

    /// The basis the decoder uses (rebuilt on first use for an expressions-mode file with
    /// an implicit basis, whose open solves for the targets directly).
    ///
    /// # Errors
    /// As [`Decoder::new`] for the rebuild.
    pub fn basis(&self) -> Result<&Basis> {
        if let Some(b) = self.basis.get() {
            return Ok(b);
        }
        let b = model_basis_within(&self.model, &self.rest, &self.limits)?;
        let _ = self.basis.set(b);
        self.basis
            .get()
            .ok_or_else(|| Error::Solver("the basis could not be kept".into()))
    }

    /// The parsed sections as the reader validated them: for conformance tools and the tests
    /// that check the stored integers. Playback and export use the accessors below.
    ///
    /// For an implicit expressions file the residual's integers are decoded again on the
    /// first call (the decoder itself keeps only their sum with `B · P`); they decoded when
    /// the file was opened, so they decode the same way again.
    pub fn file_model(&self) -> &FileModel {
        match &self.residual_source {
            None => &self.model,
            Some(r) => self.full_model.get_or_init(|| {
                let mut m = self.model.clone();
                m.residual = r.decode().ok();
                m
            }),
        }
    }

    /// Output vertex → welded vertex (the file's vertex order onto the welded surface).
    pub fn output_map(&self) -> &[u32] {
        &self.model.map
    }

    /// Triangles over welded vertices (the surface the basis lives on).
    pub fn welded_triangles(&self) -> &[[u32; 3]] {
        &self.model.triangles
    }

    /// The bounding-box diagonal of the encoded animation (the unit of relative errors).
    pub fn diagonal(&self) -> f64 {
        self.model.diagonal
    }

    /// Whether the file stores a residual (frames mode: then `B · P_f` alone is not frame f).
    pub fn has_residual(&self) -> bool {
        self.info.has_residual
    }

    /// Dequantised control-point displacements `P_c` of column c (a frame in frames mode, a
    /// target in expressions mode), m × 3 row-major; `None` out of range.
    pub fn parameters(&self, c: usize) -> Option<Vec<f64>> {
        let m3 = self.model.handles.len() * 3;
        let s = self.model.params.step;
        Some(
            self.model
                .params
                .q
                .get(c * m3..(c + 1) * m3)?
                .iter()
                .map(|&q| dequantize(q, s))
                .collect(),
        )
    }

    /// For each welded vertex, the first output vertex that maps to it (every welded vertex
    /// has one: the reader checks it).
    pub fn welded_representatives(&self) -> Vec<u32> {
        let mut first = vec![u32::MAX; self.info.welded_count];
        for (o, &w) in self.model.map.iter().enumerate() {
            if first[w as usize] == u32::MAX {
                first[w as usize] = o as u32;
            }
        }
        first
    }

    /// Triangles over output vertices: each welded vertex is represented by the first output
    /// vertex that maps to it (seam copies share their twin's position in every frame).
    pub fn output_triangles(&self) -> Vec<[u32; 3]> {
        let first = self.welded_representatives();
        self.model
            .triangles
            .iter()
            .map(|t| t.map(|w| first[w as usize]))
            .collect()
    }

    /// Time of key `f`, seconds.
    pub fn time(&self, f: usize) -> f64 {
        self.model.times.at(f)
    }

    /// The reconstruction kernel (spec §6) for one column c (a frame, or a target) at welded
    /// vertex w: `D_c[w] = Σ_k B[w,k] · (q_k · s) + R_c[w]`.
    #[inline]
    fn column_at(&self, b: &Basis, c: usize, w: usize) -> [f64; 3] {
        let m = self.model.handles.len();
        let (ps, q) = (
            self.model.params.step,
            &self.model.params.q[c * m * 3..(c + 1) * m * 3],
        );
        let mut d = b.row_dot(w, |k| {
            [
                dequantize(q[3 * k], ps),
                dequantize(q[3 * k + 1], ps),
                dequantize(q[3 * k + 2], ps),
            ]
        });
        if let Some(r) = &self.model.residual {
            let at = (c * self.model.welded_count() + w) * 3;
            for a in 0..3 {
                d[a] += dequantize(r.q[at + a], r.step);
            }
        }
        d
    }

    /// The blend kernel on a block of welded vertices `ws`, for `keys` keys at once:
    /// `acc[k · BLOCK + i] = Σ_j weight(k, j) · D_j[ws[i]]`, summed in j order from zero, each
    /// key's zero weights skipped, so a key's floats do not depend on the others; each
    /// target's rows are read once for all the keys. `sums` holds `keys × 3 · SPAN` entries,
    /// `acc` at least `(keys − 1) · BLOCK + ws.len()`.
    #[inline]
    fn blend_block(
        &self,
        keys: usize,
        weight: impl Fn(usize, usize) -> f64,
        ws: &[u32],
        sums: &mut [f64],
        acc: &mut [[f64; 3]],
    ) {
        let n3 = self.model.welded_count() * 3;
        let (lo, span) = welded_span(ws);
        if span <= SPAN {
            // The block's welded vertices lie in a short contiguous range (the usual case:
            // welded vertices are numbered in file order): accumulate the whole range as one
            // flat slice, which vectorises, then pick the block's vertices from it.
            let lo3 = 3 * lo as usize;
            for k in 0..keys {
                sums[k * 3 * SPAN..k * 3 * SPAN + 3 * span].fill(0.0);
            }
            for j in 0..self.target_count() {
                let t = &self.targets[j * n3 + lo3..j * n3 + lo3 + 3 * span];
                for k in 0..keys {
                    let x = weight(k, j);
                    if x == 0.0 {
                        continue;
                    }
                    let sum = &mut sums[k * 3 * SPAN..k * 3 * SPAN + 3 * span];
                    for (s, &p) in sum.iter_mut().zip(t) {
                        *s += x * p;
                    }
                }
            }
            for k in 0..keys {
                let sum = &sums[k * 3 * SPAN..];
                for (d, &w) in acc[k * BLOCK..].iter_mut().zip(ws) {
                    let at = 3 * (w - lo) as usize;
                    *d = [sum[at], sum[at + 1], sum[at + 2]];
                }
            }
            return;
        }
        for k in 0..keys {
            acc[k * BLOCK..k * BLOCK + ws.len()].fill([0.0; 3]);
        }
        for j in 0..self.target_count() {
            let t = &self.targets[j * n3..(j + 1) * n3];
            for k in 0..keys {
                let x = weight(k, j);
                if x == 0.0 {
                    continue;
                }
                for (d, &w) in acc[k * BLOCK..].iter_mut().zip(ws) {
                    let p = &t[3 * w as usize..3 * w as usize + 3];
                    d[0] += x * p[0];
                    d[1] += x * p[1];
                    d[2] += x * p[2];
                }
            }
        }
    }

    /// [`Decoder::blend_block`] for one key, its sums in a 12 KB stack buffer.
    #[inline]
    fn blend_one(&self, weight: impl Fn(usize) -> f64, ws: &[u32], acc: &mut [[f64; 3]]) {
        let mut sums = [0.0f64; 3 * SPAN];
        self.blend_block(1, |_, j| weight(j), ws, &mut sums, acc);
    }

    /// Displacements of key f on a block of welded vertices; `b` is the basis in frames mode.
    #[inline]
    fn key_block(&self, b: Option<&Basis>, f: usize, ws: &[u32], acc: &mut [[f64; 3]]) {
        if self.model.mode == Mode::Lattice {
            let n3 = self.model.welded_count() * 3;
            let frame = &self.targets[f * n3..(f + 1) * n3];
            for (d, &w) in acc.iter_mut().zip(ws) {
                let w = 3 * w as usize;
                *d = [frame[w], frame[w + 1], frame[w + 2]];
            }
            return;
        }
        match (b, &self.model.weights) {
            (Some(b), _) => {
                for (d, &w) in acc.iter_mut().zip(ws) {
                    *d = self.column_at(b, f, w as usize);
                }
            }
            (None, Some(q)) => {
                let k = self.target_count();
                let row = &q.q[f * k..(f + 1) * k];
                self.blend_one(|j| dequantize(row[j], q.step), ws, acc);
            }
            (None, None) => acc.fill([0.0; 3]),
        }
    }

    /// The basis a frame needs: frames mode only (built at open, so this cannot fail there).
    fn frame_basis(&self) -> Result<Option<&Basis>> {
        match self.model.mode {
            Mode::Frames => self.basis().map(Some),
            Mode::Expressions | Mode::Lattice => Ok(None),
        }
    }

    fn check_out(&self, out: &[f32]) -> Result<()> {
        let need = self.vertex_count() * 3;
        if out.len() != need {
            return Err(Error::InvalidArgument(format!(
                "output buffer has {} floats, a frame needs {need}",
                out.len()
            )));
        }
        Ok(())
    }

    /// Writes `rest + D` for every output vertex, block by block: `fill(ws, acc)` puts the
    /// displacements of the block's welded vertices `ws` into a stack buffer, so nothing is
    /// allocated and a blend streams each target once per block. (Seam copies evaluate their
    /// welded vertex again: a handful of rows.)
    #[inline]
    fn write_blocked(&self, out: &mut [f32], mut fill: impl FnMut(&[u32], &mut [[f64; 3]])) {
        let mut acc = [[0.0f64; 3]; BLOCK];
        for (oc, ws) in out.chunks_mut(3 * BLOCK).zip(self.model.map.chunks(BLOCK)) {
            let acc = &mut acc[..ws.len()];
            fill(ws, acc);
            for ((o, &w), d) in oc.chunks_exact_mut(3).zip(ws).zip(acc.iter()) {
                let w = w as usize;
                for a in 0..3 {
                    o[a] = (self.rest[3 * w + a] + d[a]) as f32;
                }
            }
        }
    }

    /// The rest pose (every weight zero), 3 floats per output vertex: what morph targets
    /// are relative to.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a buffer of the wrong length.
    pub fn rest_shape(&self, out: &mut [f32]) -> Result<()> {
        self.check_out(out)?;
        for (o, &w) in out.chunks_exact_mut(3).zip(&self.model.map) {
            let w = w as usize;
            for a in 0..3 {
                o[a] = self.rest[3 * w + a] as f32;
            }
        }
        Ok(())
    }

    /// Dequantised rest positions of the welded surface (welded × 3).
    pub fn welded_rest(&self) -> &[f64] {
        &self.rest
    }

    /// Expressions mode: reconstructed displacement of target j on the welded surface
    /// (welded × 3), or `None` out of range / in the other modes.
    pub fn welded_target(&self, j: usize) -> Option<&[f64]> {
        if self.model.mode != Mode::Expressions {
            return None;
        }
        let n3 = self.model.welded_count() * 3;
        self.targets.get(j * n3..(j + 1) * n3)
    }

    /// The welded rest surface the basis lives on (dequantised positions, the file's
    /// triangles).
    ///
    /// # Errors
    /// As [`welded_surface`].
    #[cfg(feature = "solver")]
    pub fn surface(&self) -> Result<crate::mesh::Surface> {
        welded_surface(&self.model, &self.rest)
    }

    /// Target names: the file's, or `target_j` when it stores none.
    pub fn target_names(&self) -> Vec<String> {
        let k = self.target_count();
        if self.info.names.len() == k {
            self.info.names.clone()
        } else {
            (0..k).map(|j| format!("target_{j}")).collect()
        }
    }

    /// Each target's default weight (`POSE`, spec §4.13): the pose a player shows when no
    /// animation plays, as glTF's mesh `weights`. `None`: every weight 0 (also in frames and
    /// lattice mode).
    pub fn default_weights(&self) -> Option<&[f32]> {
        self.model.default_weights.as_deref()
    }

    /// The whole weight track (expressions mode): key times and, per key, one f32 weight
    /// per target (empty rows in frames mode).
    pub fn weight_track(&self) -> (Vec<f64>, Vec<Vec<f32>>) {
        let fc = self.frame_count();
        let times = (0..fc).map(|f| self.time(f)).collect();
        let weights = (0..fc)
            .map(|f| {
                self.weights(f)
                    .unwrap_or_default()
                    .iter()
                    .map(|&w| w as f32)
                    .collect()
            })
            .collect();
        (times, weights)
    }

    /// Weights of key f (expressions mode), dequantised.
    pub fn weights(&self, f: usize) -> Option<Vec<f64>> {
        let k = self.target_count();
        let w = self.model.weights.as_ref()?;
        Some(
            w.q.get(f * k..(f + 1) * k)?
                .iter()
                .map(|&q| dequantize(q, w.step))
                .collect(),
        )
    }

    /// Displacement of frame f on the welded surface (welded × 3, f64); frames out of
    /// range give zeros.
    pub fn welded_frame(&self, f: usize) -> Vec<f64> {
        let n = self.model.welded_count();
        if f >= self.frame_count() {
            return vec![0.0; n * 3];
        }
        // Frames-mode decoders build B at open, so this cannot fail; zeros if it did.
        let Ok(b) = self.frame_basis() else {
            return vec![0.0; n * 3];
        };
        let ws: Vec<u32> = (0..n as u32).collect();
        let mut acc = vec![[0.0f64; 3]; n];
        self.key_block(b, f, &ws, &mut acc);
        acc.into_iter().flatten().collect()
    }

    /// Decodes frame `f` into `out` (vertex_count × 3 floats, xyz per vertex). Allocates
    /// nothing: each output vertex is reconstructed straight into `out`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a frame out of range or a buffer of the wrong size.
    pub fn decode_frame(&self, f: usize, out: &mut [f32]) -> Result<()> {
        self.check_out(out)?;
        if f >= self.frame_count() {
            return Err(Error::InvalidArgument(format!(
                "frame {f} is out of range ({} frames)",
                self.frame_count()
            )));
        }
        let b = self.frame_basis()?;
        self.write_blocked(out, |ws, acc| self.key_block(b, f, ws, acc));
        Ok(())
    }

    /// Decodes `count` frames from `start` into `out` (count × vertex_count × 3). In frames
    /// mode vertex by vertex across the frames, so each basis row is read once for all of
    /// them; in expressions mode eight keys a pass over each block's targets. The same sums
    /// as [`Decoder::decode_frame`]: the same floats.
    ///
    /// # Errors
    /// As [`Decoder::decode_frame`].
    pub fn decode_range(&self, start: usize, count: usize, out: &mut [f32]) -> Result<()> {
        let per = self.vertex_count() * 3;
        if start
            .checked_add(count)
            .is_none_or(|e| e > self.frame_count())
            || out.len() != per * count
        {
            return Err(Error::InvalidArgument(format!(
                "range {start}+{count} of {} frames into {} floats",
                self.frame_count(),
                out.len()
            )));
        }
        let b = self.frame_basis()?;
        if let (None, Some(q)) = (b, &self.model.weights) {
            // Expressions: a frame is a blend of targets held in memory, KEYS keys a pass
            // over each block's targets (one frame at a time streamed every target from
            // memory once a frame: ICT-FaceKit's 55 × 26,511 × 3 floats, 35 MB).
            let k = self.target_count();
            let mut sums = vec![0.0f64; KEYS * 3 * SPAN];
            let mut acc = vec![[0.0f64; 3]; KEYS * BLOCK];
            for f0 in (0..count).step_by(KEYS) {
                let keys = KEYS.min(count - f0);
                let mut rows: [&[i64]; KEYS] = [&[]; KEYS];
                for (i, r) in rows.iter_mut().enumerate().take(keys) {
                    let f = start + f0 + i;
                    *r = &q.q[f * k..(f + 1) * k];
                }
                for (ci, ws) in self.model.map.chunks(BLOCK).enumerate() {
                    self.blend_block(
                        keys,
                        |i, j| dequantize(rows[i][j], q.step),
                        ws,
                        &mut sums,
                        &mut acc,
                    );
                    for i in 0..keys {
                        let o = &mut out[(f0 + i) * per + 3 * BLOCK * ci..][..3 * ws.len()];
                        for ((o, &w), d) in o.chunks_exact_mut(3).zip(ws).zip(&acc[i * BLOCK..]) {
                            let w = w as usize;
                            for a in 0..3 {
                                o[a] = (self.rest[3 * w + a] + d[a]) as f32;
                            }
                        }
                    }
                }
            }
            return Ok(());
        }
        if b.is_none() {
            for f in 0..count {
                self.decode_frame(start + f, &mut out[f * per..(f + 1) * per])?;
            }
            return Ok(());
        }
        for (o, &w) in self.model.map.iter().enumerate() {
            let w = w as usize;
            for f in 0..count {
                let d = b.map_or([0.0; 3], |b| self.column_at(b, start + f, w));
                let x = &mut out[f * per + 3 * o..f * per + 3 * o + 3];
                for a in 0..3 {
                    x[a] = (self.rest[3 * w + a] + d[a]) as f32;
                }
            }
        }
        Ok(())
    }

    /// Positions at time `t` (seconds) with the file's interpolation; clamps outside the
    /// key range. Allocates nothing.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a buffer of the wrong size or a non-finite time.
    pub fn sample(&self, t: f64, out: &mut [f32]) -> Result<()> {
        self.check_out(out)?;
        if !t.is_finite() {
            return Err(Error::InvalidArgument("time is not finite".into()));
        }
        let fc = self.frame_count();
        if fc == 0 {
            return Err(Error::InvalidArgument("the file has no frames".into()));
        }
        // Key interval containing t.
        let (mut lo, mut hi) = (0usize, fc - 1);
        if t <= self.time(0) {
            hi = 0;
        } else if t >= self.time(fc - 1) {
            lo = fc - 1;
        } else {
            while hi - lo > 1 {
                let mid = (lo + hi) / 2;
                if self.time(mid) <= t {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
        }
        if lo >= hi || self.model.interpolation == Interpolation::Step {
            let f = if hi == 0 { 0 } else { lo };
            return self.decode_frame(f, out);
        }
        let a = (t - self.time(lo)) / (self.time(hi) - self.time(lo));
        let b = self.frame_basis()?;
        let mut next = [[0.0f64; 3]; BLOCK];
        self.write_blocked(out, |ws, acc| {
            let d1 = &mut next[..ws.len()];
            self.key_block(b, lo, ws, acc);
            self.key_block(b, hi, ws, d1);
            for (d0, d1) in acc.iter_mut().zip(d1.iter()) {
                *d0 = [0, 1, 2].map(|k| d0[k] + a * (d1[k] - d0[k]));
            }
        });
        Ok(())
    }

    /// Iterates over every frame's positions.
    pub fn frames(&self) -> impl Iterator<Item = Vec<f32>> + '_ {
        (0..self.frame_count()).map(move |f| {
            let mut out = vec![0.0f32; self.vertex_count() * 3];
            // In range and sized: cannot fail (zeros if it somehow did).
            let _ = self.decode_frame(f, &mut out);
            out
        })
    }

    /// Expressions mode: the reconstructed shape of target j at weight 1 (positions).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] in frames mode, for j out of range or a wrong buffer.
    pub fn target_shape(&self, j: usize, out: &mut [f32]) -> Result<()> {
        self.check_out(out)?;
        if self.model.mode != Mode::Expressions || j >= self.target_count() {
            return Err(Error::InvalidArgument(format!(
                "target {j} is out of range ({} targets)",
                self.target_count()
            )));
        }
        self.write_blocked(out, |ws, acc| {
            self.blend_one(|i| if i == j { 1.0 } else { 0.0 }, ws, acc)
        });
        Ok(())
    }

    /// Expressions mode: positions for caller-given weights (eq. 7; weights are not clamped).
    /// Allocates nothing.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] in frames mode or for wrong lengths.
    pub fn blend(&self, weights: &[f32], out: &mut [f32]) -> Result<()> {
        self.check_out(out)?;
        if self.model.mode != Mode::Expressions {
            return Err(Error::InvalidArgument(
                "blending needs an expressions-mode file".into(),
            ));
        }
        if weights.len() != self.target_count() {
            return Err(Error::InvalidArgument(format!(
                "{} weights for {} targets",
                weights.len(),
                self.target_count()
            )));
        }
        self.write_blocked(out, |ws, acc| {
            self.blend_one(|j| f64::from(weights[j]), ws, acc)
        });
        Ok(())
    }
}
