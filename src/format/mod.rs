//! The `.fxz` format (spec/FORMAT.md): the container's bytes ([`container`]), one file per
//! section with its writer and reader side by side (`head`, [`mesh`], `rest`, `ctrl`,
//! `bass`, `parm`, `trak`, `resi`, `text`), the typed errors a malformed file produces
//! ([`FormatError`]), and the logical content they carry ([`FileModel`]). Integers here are
//! the stored quantised values; dequantisation and reconstruction live in [`crate::decode`].
//! Every count read from a file is checked against the header and the [`Limits`] before
//! anything is allocated for it.

mod bass;
pub mod container;
mod ctrl;
mod error;
mod head;
mod latt;
pub mod mesh;
mod parm;
mod pose;
mod resi;
pub mod rest;
mod text;
mod trak;

pub use error::{FormatError, FormatErrorKind};
pub use latt::{Lattices, lattice_base, lattice_point};
#[cfg(feature = "encoder")]
pub(crate) use resi::{Earlier, neighbour_mean};

use crate::error::{Error, Result};
use crate::limits::Limits;
use crate::quant::Reader;
use container::{Compression, SectionIn, SectionOut, tag_str};

/// Whether parameters are stored per morph target or per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// One parameter set per frame (vertex caches). Code 0.
    Frames,
    /// One parameter set per morph target, plus weight tracks (paper eq. 7). Code 1.
    Expressions,
    /// Every frame's positions on a lattice of its own, without a basis (`LATT`, spec
    /// §4.12): lossless for caches whose source quantised each frame (MD2). Code 2.
    Lattice,
}

/// How the basis reaches the decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BasisKind {
    /// Rebuilt by the decoder from the surface and constraints (spec §5). Code 0.
    Implicit,
    /// Quantised in the file (section `BASS`). Code 1.
    Stored,
}

/// Interpolation between keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Hold the previous key. Code 0.
    Step,
    /// Linear between keys. Code 1.
    Linear,
}

/// Key times.
#[derive(Debug, Clone, PartialEq)]
pub enum Times {
    /// `t_f = start + f · step`.
    Uniform {
        /// First key time, seconds.
        start: f64,
        /// Interval, seconds (> 0).
        step: f64,
    },
    /// One time per key, strictly increasing.
    Explicit(Vec<f64>),
    /// `t_f = start + k_f · step` on an integer grid (`k_0 = 0`, strictly increasing): clips
    /// played back to back, or keys with gaps, at a fixed rate.
    Grid {
        /// First key time, seconds.
        start: f64,
        /// Grid interval, seconds (> 0).
        step: f64,
        /// Grid index of each key.
        k: Vec<u64>,
    },
}

impl Times {
    /// Time of key `f` (0 beyond the keys of an explicit or grid list).
    pub fn at(&self, f: usize) -> f64 {
        match self {
            Times::Uniform { start, step } => start + step * f as f64,
            Times::Explicit(t) => t.get(f).copied().unwrap_or(0.0),
            Times::Grid { start, step, k } => k.get(f).map_or(0.0, |&k| start + step * k as f64),
        }
    }
}

/// A quantised integer array with its step.
#[derive(Debug, Clone, PartialEq)]
pub struct Quantised {
    /// Value = `q · step`.
    pub step: f64,
    /// Stored integers.
    pub q: Vec<i64>,
}

/// Everything a `.fxz` file carries.
#[derive(Debug, Clone, PartialEq)]
pub struct FileModel {
    /// Parameter layout.
    pub mode: Mode,
    /// Basis transport.
    pub basis_kind: BasisKind,
    /// Mass code (0 Voronoi, 1 barycentric).
    pub mass: u8,
    /// Interpolation of tracks.
    pub interpolation: Interpolation,
    /// Output (file) vertex count.
    pub vertex_count: u32,
    /// Stretching weight.
    pub ks: f64,
    /// Bending weight.
    pub kb: f64,
    /// Bounding-box diagonal of the source animation (model units; informational).
    pub diagonal: f64,
    /// Metres per model unit (0: unknown).
    pub metres_per_unit: f64,
    /// Rest positions: grid origin.
    pub origin: [f64; 3],
    /// Rest positions: grid step and per-vertex integers (welded count × 3).
    pub positions: Quantised,
    /// Triangles over welded vertices.
    pub triangles: Vec<[u32; 3]>,
    /// Output vertex → welded vertex.
    pub map: Vec<u32>,
    /// Control points (welded indices), column order of B.
    pub handles: Vec<u32>,
    /// Fixed vertices, strictly increasing.
    pub fixed: Vec<u32>,
    /// Stored basis (welded × m, row-major), when `basis_kind` is stored.
    pub basis: Option<Quantised>,
    /// Parameters: columns (targets or frames) × m × 3.
    pub params: Quantised,
    /// Number of targets (expressions mode; 0 in frames mode).
    pub target_count: u32,
    /// Number of frames (keys).
    pub frame_count: u32,
    /// Key times.
    pub times: Times,
    /// Weights (expressions mode): frames × targets.
    pub weights: Option<Quantised>,
    /// Residual: columns × welded × 3.
    pub residual: Option<Quantised>,
    /// Target names (may be empty).
    pub names: Vec<String>,
    /// Free-form JSON metadata.
    pub meta: Option<String>,
    /// Expressions mode: the targets' default weights (`POSE`, optional; glTF's mesh
    /// `weights`), the pose shown when no animation plays. `None`: every weight 0.
    pub default_weights: Option<Vec<f32>>,
    /// Named clips of the track (`CLIP`, optional): name and first key, keys increasing
    /// from 0. Empty: one unnamed clip.
    pub clips: Vec<(String, u32)>,
    /// Lattice mode's frames (`LATT`); `None` in the other modes.
    pub lattice: Option<Lattices>,
    /// Frames mode: the column each column's temporal prediction may read instead of the
    /// previous one (`references[c] < c` for c ≥ 1; entry 0 unused), which `PARM` and `RESI`
    /// each use where that codes smaller (spec §4.6, §4.8). Empty: the previous column
    /// everywhere. The reader fills it from `PARM`'s list when `PARM` has one.
    pub references: Vec<u32>,
    /// Expressions mode: the rest grid's mirror `(axis, plane)`, each rest integer `r` on the
    /// axis reflected to `plane − r`, which `PARM`'s predictor 4 reads where that codes
    /// smaller (spec §4.6); `None`: no mirror tried. The reader fills it from `PARM` when
    /// `PARM` reads one.
    pub mirror: Option<MirrorPlane>,
}

impl FileModel {
    /// Renames welded vertex w to `new_of_old[w]` (a permutation) in every array but the
    /// residual, which the reader writes in the new numbering as it decodes it.
    fn renumber_except_residual(&mut self, new_of_old: &[u32]) {
        let n = new_of_old.len();
        let rename = |v: &mut u32| *v = new_of_old[*v as usize];
        self.map.iter_mut().for_each(rename);
        self.handles.iter_mut().for_each(rename);
        self.fixed.iter_mut().for_each(rename);
        self.fixed.sort_unstable();
        for t in &mut self.triangles {
            t.iter_mut().for_each(rename);
        }
        let permute_rows = |q: &mut Vec<i64>, width: usize| {
            let mut out = vec![0i64; q.len()];
            for (w, &x) in new_of_old.iter().enumerate() {
                let x = x as usize;
                out[x * width..(x + 1) * width].copy_from_slice(&q[w * width..(w + 1) * width]);
            }
            *q = out;
        };
        debug_assert_eq!(self.positions.q.len(), 3 * n);
        permute_rows(&mut self.positions.q, 3);
        let m = self.handles.len();
        if let Some(b) = &mut self.basis {
            permute_rows(&mut b.q, m);
        }
    }

    /// Dequantised rest positions (welded × 3): `o_a + q · s` in binary64 (spec §1).
    pub fn rest_dequantised(&self) -> Vec<f64> {
        rest_values(self.origin, self.positions.step, &self.positions.q)
    }

    /// Welded vertex count.
    pub fn welded_count(&self) -> usize {
        self.positions.q.len() / 3
    }

    /// Columns of parameters (targets or frames).
    pub fn columns(&self) -> usize {
        match self.mode {
            Mode::Frames | Mode::Lattice => self.frame_count as usize,
            Mode::Expressions => self.target_count as usize,
        }
    }

    /// Serialises into sections, in the order the spec prescribes.
    pub fn to_sections(&self) -> Vec<SectionOut> {
        self.to_sections_with_rest(None)
    }

    /// The `REST` section [`FileModel::to_sections`] writes, with `symmetry` the rest's
    /// mirror ([`rest::symmetry`] of its integers; `None`: the writer searches, as
    /// `to_sections` does). It depends on the rest integers, the triangles and the mirror
    /// alone, so an encoder writing many files from one rest searches and codes it once.
    pub fn rest_section(&self, symmetry: Option<&rest::RestSymmetry>) -> SectionOut {
        let (order, parent) = traversal_order(self.welded_count(), &self.triangles);
        rest::write(self, &order, &parent, symmetry)
    }

    /// [`FileModel::to_sections`] with `rest` (this model's [`FileModel::rest_section`]) in
    /// place of coding `REST` again; `None` codes it.
    pub fn to_sections_with_rest(&self, rest: Option<SectionOut>) -> Vec<SectionOut> {
        let (order, parent) = traversal_order(self.welded_count(), &self.triangles);
        let (order, parent) = (&order, &parent);
        // The range-coded sections are independent of each other: with the `threads` feature
        // the large ones are coded side by side (each codes its variants and keeps the
        // smallest), the same bytes as one after another.
        let mesh = || mesh::write(self);
        let rest = || rest.unwrap_or_else(|| rest::write(self, order, parent, None));
        let body = || -> Vec<SectionOut> {
            if let Some(l) = &self.lattice {
                let rest = self.rest_dequantised();
                return vec![trak::write(self), latt::write(self, l, order, &rest)];
            }
            let mut s = vec![ctrl::write(self)];
            if let Some(b) = &self.basis {
                s.push(bass::write(b, self.handles.len(), order, parent));
            }
            s.push(parm::write(self));
            s.push(trak::write(self));
            if let Some(r) = &self.residual {
                s.push(resi::write(self, r, order));
            }
            s
        };
        #[cfg(feature = "threads")]
        let (mesh, rest, body) = std::thread::scope(|sc| {
            let m = sc.spawn(mesh);
            let r = sc.spawn(rest);
            let b = body();
            let join = |h: std::thread::ScopedJoinHandle<'_, SectionOut>| {
                h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
            };
            (join(m), join(r), b)
        });
        #[cfg(not(feature = "threads"))]
        let (mesh, rest, body) = (mesh(), rest(), body());
        let mut s = vec![head::write(self), mesh, rest];
        s.extend(body);
        s.extend(pose::write(self));
        s.extend(text::write(self));
        s
    }

    /// Parses verified sections (spec §4), applying the limits. The model numbers welded
    /// vertices in the order output vertices first name them, whatever the file's numbering
    /// (`to_sections` of it writes an equivalent file, not the same bytes).
    ///
    /// # Errors
    /// [`Error::Format`] naming the section, byte offset and [`FormatErrorKind`],
    /// [`Error::LimitExceeded`].
    pub fn from_sections(sections: &[SectionIn], limits: &Limits) -> Result<FileModel> {
        Self::read_sections(sections, limits, false, false).map(|(m, _)| m)
    }

    /// [`FileModel::from_sections`] keeping the file's own numbering of welded vertices: the
    /// encoder rewrites its own file in another mode without moving what it chose.
    #[cfg(feature = "encoder")]
    pub(crate) fn from_sections_as_numbered(
        sections: &[SectionIn],
        limits: &Limits,
    ) -> Result<FileModel> {
        Self::read_sections(sections, limits, false, true).map(|(m, _)| m)
    }

    /// [`FileModel::from_sections`] with the residual left to decode: the model's `residual`
    /// is `None` and the returned [`PendingResidual`] (if the file has one) decodes it. RESI
    /// is most of a parse's work and an implicit basis does not depend on it, so a decoder can
    /// decode it beside the rebuild. Every other check is made; a file this accepts whose
    /// residual then decodes is one `from_sections` accepts, and a residual that fails fails
    /// with the error `from_sections` reports (the checks it skips come after RESI's).
    ///
    /// # Errors
    /// As [`FileModel::from_sections`], for every section but RESI.
    pub fn from_sections_deferred(
        sections: &[SectionIn],
        limits: &Limits,
    ) -> Result<(FileModel, Option<PendingResidual>)> {
        Self::read_sections(sections, limits, true, false)
    }

    fn read_sections(
        sections: &[SectionIn],
        limits: &Limits,
        defer: bool,
        as_numbered: bool,
    ) -> Result<(FileModel, Option<PendingResidual>)> {
        let find = |t: &[u8; 4]| sections.iter().find(|s| &s.tag == t);
        for s in sections {
            let known = KNOWN.contains(&&s.tag);
            if !known && s.required {
                return Err(Error::format(
                    s.offset,
                    FormatErrorKind::UnknownRequiredSection,
                    format!(
                        "required section '{}' is unknown to this decoder",
                        tag_str(&s.tag)
                    ),
                ));
            }
        }
        let need = |t: &[u8; 4]| {
            find(t).ok_or_else(|| {
                Error::format(
                    0,
                    FormatErrorKind::MissingSection,
                    format!("required section '{}' is missing", tag_str(t)),
                )
            })
        };
        let h = head::read(need(b"HEAD")?, limits)?;
        head::charge_memory(&h, find(b"RESI").is_some(), limits)?;
        let (n, m, fc, tc, cols) = (
            h.n,
            h.m,
            h.frame_count as usize,
            h.target_count as usize,
            h.cols(),
        );
        let mesh = mesh::read(need(b"MESH")?, &h)?;
        // The model numbers welded vertices in the order output vertices first name them
        // (whatever the file's numbering): a decoder blends blocks of consecutive output
        // vertices, which then read short contiguous runs of every target (ICT-FaceKit,
        // numbered by its encoder in connectivity order: a frame in 1.5 ms instead of 2.6).
        // Sections are decoded in the file's numbering, the residual written straight into
        // the new one; the numbering is in no equation, only in the factorisation's rounding.
        let new_of_old = if as_numbered {
            (0..n as u32).collect()
        } else {
            output_order(&mesh.map, n)
        };
        let (mut order, parent) = traversal_order(n, &mesh.triangles);
        let q = rest::read(need(b"REST")?, n, &mesh.triangles, &order, &parent)?;
        let omax = mesh.origin.iter().fold(0.0f64, |a, o| a.max(o.abs()));
        bounded("MESH/REST positions", &q, mesh.step, omax)?;
        let lattice_mode = h.mode == Mode::Lattice;
        // Sections a mode must not have (§4's table).
        let banned: &[&[u8; 4]] = if lattice_mode {
            &[b"CTRL", b"BASS", b"PARM", b"RESI"]
        } else {
            &[b"LATT"]
        };
        if let Some(s) = banned.iter().find_map(|t| find(t)) {
            return Err(Error::format(
                s.offset,
                FormatErrorKind::MissingSection,
                format!(
                    "a {} file with a '{}' section",
                    if lattice_mode {
                        "lattice-mode"
                    } else {
                        "basis"
                    },
                    tag_str(&s.tag)
                ),
            ));
        }
        if lattice_mode {
            let (times, _) = trak::read(need(b"TRAK")?, h.mode, fc, tc)?;
            let rest = rest_values(mesh.origin, mesh.step, &q);
            let l = latt::read(
                need(b"LATT")?,
                fc,
                &mesh.triangles,
                &order,
                &rest,
                &new_of_old,
            )?;
            let body = Body {
                handles: Vec::new(),
                fixed: Vec::new(),
                basis: None,
                params: Quantised {
                    step: 1.0,
                    q: Vec::new(),
                },
                weights: None,
                residual: None,
                references: Vec::new(),
                mirror: None,
                lattice: Some(l),
                text: read_tail(&find, fc, tc, &times)?,
                times,
            };
            return Ok((assemble(&h, mesh, q, body, &new_of_old), None));
        }
        let (handles, fixed) = ctrl::read(need(b"CTRL")?, n, &mesh.triangles, m, h.fixed_count)?;
        let basis = match (h.basis_kind, find(b"BASS")) {
            (BasisKind::Stored, Some(bs)) => Some(bass::read(bs, n, m, &order, &parent)?),
            (BasisKind::Stored, None) => {
                return Err(Error::format(
                    0,
                    FormatErrorKind::MissingSection,
                    "stored-basis file without a 'BASS' section",
                ));
            }
            (BasisKind::Implicit, Some(bs)) => {
                return Err(Error::format(
                    bs.offset,
                    FormatErrorKind::MissingSection,
                    "implicit-basis file with a 'BASS' section",
                ));
            }
            (BasisKind::Implicit, None) => None,
        };
        let (params, references, mirror) =
            parm::read(need(b"PARM")?, h.mode, cols, &handles, &q, &mesh.triangles)?;
        let (times, weights) = trak::read(need(b"TRAK")?, h.mode, fc, tc)?;
        let (residual, pending) = match find(b"RESI") {
            Some(rs) if defer => (
                None,
                Some(PendingResidual {
                    section: rs.clone(),
                    mode: h.mode,
                    cols,
                    triangles: mesh.triangles.clone(),
                    // The order is not needed again; the renumbering is, below.
                    order: std::mem::take(&mut order),
                    new_of_old: new_of_old.clone(),
                }),
            ),
            Some(rs) => {
                let at = resi::Layout {
                    mode: h.mode,
                    cols,
                    triangles: &mesh.triangles,
                    order: &order,
                    new_of_old: &new_of_old,
                };
                (Some(resi::read(rs, &at)?), None)
            }
            None => (None, None),
        };
        bounded("PARM", &params.q, params.step, 0.0)?;
        if let Some(w) = &weights {
            bounded("TRAK weights", &w.q, w.step, 0.0)?;
        }
        if let Some(r) = &residual {
            bounded("RESI", &r.q, r.step, 0.0)?;
        }
        if let Some(b) = &basis {
            bounded("BASS", &b.q, b.step, 0.0)?;
        }
        let body = Body {
            handles,
            fixed,
            basis,
            params,
            weights,
            residual,
            references,
            mirror,
            lattice: None,
            text: read_tail(&find, fc, tc, &times)?,
            times,
        };
        Ok((assemble(&h, mesh, q, body, &new_of_old), pending))
    }
}

/// Rest positions `o_a + q · s` (binary64, spec §1) of rest integers `q` (welded × 3).
fn rest_values(origin: [f64; 3], step: f64, q: &[i64]) -> Vec<f64> {
    q.chunks_exact(3)
        .flat_map(|r| (0..3).map(move |a| origin[a] + crate::quant::dequantize(r[a], step)))
        .collect()
}

/// Whether columns of `per` integers (`q` holds them back to back) differ less from the
/// column before than from zero, in sum: then a temporal predictor is worth coding (the
/// reference encoder's test for expressions mode's, spec §4.6 and §4.8).
fn closer_to_previous(q: &[i64], per: usize) -> bool {
    let (mut plain, mut delta) = (0u128, 0u128);
    for i in per..q.len() {
        plain += u128::from(q[i].unsigned_abs());
        delta += u128::from(q[i].abs_diff(q[i - per]));
    }
    delta < plain
}

/// Column c's reference (spec §4.6, c ≥ 1): `references[c]`, or the previous column where
/// `references` is empty.
pub(crate) fn reference_of(references: &[u32], c: usize) -> usize {
    references.get(c).map_or(c - 1, |&r| r as usize)
}

/// The columns of `references` whose reference is not the previous column, with it: what a
/// reference list (spec §4.6) names.
pub(crate) fn listed(references: &[u32]) -> impl Iterator<Item = (usize, usize)> + '_ {
    references
        .iter()
        .enumerate()
        .skip(1)
        .filter(|&(c, &r)| r as usize + 1 != c)
        .map(|(c, &r)| (c, r as usize))
}

/// The column references a section codes against (spec §4.6): `Some` where `references`
/// names, for `cols` columns, some column other than the previous one.
fn nontrivial_references(references: &[u32], cols: usize) -> Option<&[u32]> {
    (references.len() == cols && listed(references).next().is_some()).then_some(references)
}

/// Writes a reference list (spec §4.6): the count E of columns whose reference is not the
/// previous column, then for each, in column order, the varint gap to the one before
/// (`c_i − c_{i−1} − 1`, with `c_{−1} = 0`) and the varint `c_i − 2 − ref(c_i)`.
fn write_references(o: &mut Vec<u8>, references: &[u32]) {
    let jumps: Vec<(usize, usize)> = listed(references).collect();
    write_list(o, &jumps, 2);
}

/// Writes the entries `(c, ref)` of a list in the form of spec §4.6 (increasing columns,
/// each reference at least `skip` columns back), the back distance `c − skip − ref`.
fn write_list(o: &mut Vec<u8>, entries: &[(usize, usize)], skip: usize) {
    crate::quant::put_varint(o, entries.len() as u64);
    let mut last = 0;
    for &(c, r) in entries {
        debug_assert!(
            r + skip <= c && c > last,
            "a list's columns increase, references back"
        );
        crate::quant::put_varint(o, (c - last - 1) as u64);
        crate::quant::put_varint(o, (c - skip - r) as u64);
        last = c;
    }
}

/// Reads a reference list of `cols` columns (spec §4.6) into each column's reference
/// (entry 0 is 0). The columns listed MUST be increasing and below `cols`, and each one's
/// reference an earlier column than the previous one.
fn read_references(r: &mut crate::quant::Reader<'_>, cols: usize) -> Result<Vec<u32>> {
    let mut out: Vec<u32> = (0..cols).map(|c| c.saturating_sub(1) as u32).collect();
    for (c, to) in read_list(r, cols, 2)? {
        out[c] = to as u32;
    }
    Ok(out)
}

/// Reads the entries `(c, ref)` of a list of `cols` columns in the form of spec §4.6, each
/// reference `skip` or more columns before its column: fewer entries than `max(cols, 1)`,
/// columns increasing and below `cols`, and no reference before column 0.
fn read_list(
    r: &mut crate::quant::Reader<'_>,
    cols: usize,
    skip: u64,
) -> Result<Vec<(usize, usize)>> {
    let count = r.varint()?;
    if count >= cols.max(1) as u64 {
        return Err(r.error(format!("{count} column references for {cols} columns")));
    }
    // count < cols, which the caller has already allocated for.
    let mut out = Vec::with_capacity(count as usize);
    let mut last = 0u64;
    for _ in 0..count {
        let c = r
            .varint()?
            .checked_add(last + 1)
            .filter(|&c| c < cols as u64);
        let Some(c) = c else {
            return Err(r.error(format!(
                "a column reference beyond the last of {cols} columns"
            )));
        };
        let back = r.varint()?;
        if c < skip || back > c - skip {
            return Err(r.error(format!(
                "column {c}'s reference lies {back} columns before the one {skip} back, before column 0"
            )));
        }
        out.push((c as usize, (c - skip - back) as usize));
        last = c;
    }
    Ok(out)
}

/// What a mode's sections carry besides `HEAD`, `MESH` and `REST`.
struct Body {
    handles: Vec<u32>,
    fixed: Vec<u32>,
    basis: Option<Quantised>,
    params: Quantised,
    times: Times,
    weights: Option<Quantised>,
    residual: Option<Quantised>,
    references: Vec<u32>,
    mirror: Option<MirrorPlane>,
    lattice: Option<Lattices>,
    text: Tail,
}

/// A reflection of the rest grid (spec §4.6's mirror): the axis (0, 1 or 2) and the plane,
/// each rest integer `r` on the axis mapped to `plane − r`.
pub type MirrorPlane = (u8, i64);

/// The model of a parsed file, renumbered as [`FileModel::from_sections`] says (`q` the rest
/// integers in the file's numbering).
fn assemble(
    h: &head::Head,
    mesh: mesh::Mesh,
    q: Vec<i64>,
    b: Body,
    new_of_old: &[u32],
) -> FileModel {
    let (names, clips, meta, default_weights) = b.text;
    let mut model = FileModel {
        mode: h.mode,
        basis_kind: h.basis_kind,
        mass: h.mass,
        interpolation: h.interpolation,
        vertex_count: h.vertex_count,
        ks: h.ks,
        kb: h.kb,
        diagonal: h.diagonal,
        metres_per_unit: h.metres_per_unit,
        origin: mesh.origin,
        positions: Quantised { step: mesh.step, q },
        triangles: mesh.triangles,
        map: mesh.map,
        handles: b.handles,
        fixed: b.fixed,
        basis: b.basis,
        params: b.params,
        target_count: h.target_count,
        frame_count: h.frame_count,
        times: b.times,
        weights: b.weights,
        residual: b.residual,
        names,
        meta,
        default_weights,
        clips,
        lattice: b.lattice,
        references: b.references,
        mirror: b.mirror,
    };
    model.renumber_except_residual(new_of_old);
    model
}

/// What every mode's reader ends with: the optional text sections (names, clips, metadata),
/// the default weights and the key times' bound.
type Tail = (
    Vec<String>,
    Vec<(String, u32)>,
    Option<String>,
    Option<Vec<f32>>,
);

fn read_tail<'s>(
    find: &dyn Fn(&[u8; 4]) -> Option<&'s SectionIn>,
    fc: usize,
    tc: usize,
    times: &Times,
) -> Result<Tail> {
    let names = match find(b"NAME") {
        Some(s) => text::read_names(s, tc)?,
        None => Vec::new(),
    };
    let clips = match find(b"CLIP") {
        Some(s) => text::read_clips(s, fc)?,
        None => Vec::new(),
    };
    let last = times.at(fc.saturating_sub(1));
    if !(times.at(0).is_finite() && last.is_finite() && last.abs() <= MAX_VALUE) {
        return Err(Error::format(
            0,
            FormatErrorKind::IntegerRange,
            "TRAK: key times are not finite",
        ));
    }
    let meta = match find(b"META") {
        Some(s) => Some(text::read_meta(s)?),
        None => None,
    };
    let default_weights = match find(&pose::TAG) {
        Some(s) => Some(pose::read(s, tc)?),
        None => None,
    };
    Ok((names, clips, meta, default_weights))
}

/// A file's residual, checked by the container but not yet decoded
/// ([`FileModel::from_sections_deferred`]).
#[derive(Debug)]
pub struct PendingResidual {
    section: SectionIn,
    mode: Mode,
    cols: usize,
    /// The triangles, traversal order and renumbering in the file's numbering, which RESI is
    /// coded in.
    triangles: Vec<[u32; 3]>,
    order: Vec<u32>,
    new_of_old: Vec<u32>,
}

impl PendingResidual {
    fn layout(&self) -> resi::Layout<'_> {
        resi::Layout {
            mode: self.mode,
            cols: self.cols,
            triangles: &self.triangles,
            order: &self.order,
            new_of_old: &self.new_of_old,
        }
    }

    /// Decodes the residual, in the parsed model's numbering.
    ///
    /// # Errors
    /// As [`FileModel::from_sections`] for RESI.
    pub fn decode(&self) -> Result<Quantised> {
        let r = resi::read(&self.section, &self.layout())?;
        bounded("RESI", &r.q, r.step, 0.0)?;
        Ok(r)
    }

    /// Decodes the residual column by column without keeping it: `column(c, integers,
    /// step)` receives column c's welded × 3 integers in the parsed model's numbering (value
    /// = integer · step), in column order.
    ///
    /// # Errors
    /// As [`PendingResidual::decode`]. The bound on the dequantised values is checked once
    /// every column is decoded, so on an error the columns passed on must be discarded.
    pub fn decode_columns(&self, column: impl FnMut(usize, &[i64], f64)) -> Result<()> {
        let (step, largest) = resi::read_columns(&self.section, &self.layout(), column)?;
        bounded_by("RESI", largest, step, 0.0)
    }
}

/// Every dequantised value must be finite and at most 2^64 in magnitude (spec §1), so no
/// reconstruction overflows: a huge step times a large integer is refused here. `offset` is
/// added to every value (the positions' origin).
fn bounded(what: &str, q: &[i64], step: f64, offset: f64) -> Result<()> {
    let largest = q.iter().map(|x| x.unsigned_abs()).max().unwrap_or(0);
    bounded_by(what, largest, step, offset)
}

/// [`bounded`] for integers whose largest magnitude is `largest`.
fn bounded_by(what: &str, largest: u64, step: f64, offset: f64) -> Result<()> {
    let v = offset.abs() + largest as f64 * step;
    if !(v.is_finite() && v <= MAX_VALUE) {
        return Err(Error::format(
            0,
            FormatErrorKind::IntegerRange,
            format!("{what}: dequantised values reach {v:e}, beyond 2^64"),
        ));
    }
    Ok(())
}

/// The section tags this reader knows (spec §4).
const KNOWN: [&[u8; 4]; 13] = [
    b"HEAD",
    b"MESH",
    b"REST",
    b"CTRL",
    b"BASS",
    b"PARM",
    b"TRAK",
    b"RESI",
    b"LATT",
    b"NAME",
    b"CLIP",
    b"META",
    &pose::TAG,
];

fn sec(tag: [u8; 4], required: bool, payload: Vec<u8>, compression: Compression) -> SectionOut {
    SectionOut {
        tag,
        required,
        payload,
        compression,
    }
}

/// Largest magnitude of any dequantised value (spec §1): 2^64.
const MAX_VALUE: f64 = 18_446_744_073_709_551_616.0;

/// The numbering a parsed [`FileModel`] gives welded vertices: `new_of_old[w]` is the rank of
/// w among welded vertices by the first output vertex that names it. `map` MUST name every
/// one of the `n` welded vertices (the reader checks it).
pub fn output_order(map: &[u32], n: usize) -> Vec<u32> {
    let mut new_of_old = vec![u32::MAX; n];
    let mut next = 0u32;
    for &w in map {
        if new_of_old[w as usize] == u32::MAX {
            new_of_old[w as usize] = next;
            next += 1;
        }
    }
    new_of_old
}

/// A conforming range-coded stream spends at least 0.001366 bits a coded bit (probabilities
/// stay within [31, 32737]/32768), so a stream of `b` bytes holds fewer than 5,858·b
/// symbols. Readers check counts against this before allocating (spec §1.2); no valid file
/// fails it.
pub const MAX_SYMBOLS_PER_BYTE: u64 = 6000;

/// Refuses a count of range-coded symbols that `bytes` cannot hold.
fn check_symbols(r: &Reader<'_>, count: u64, bytes: usize, what: &str) -> Result<()> {
    if count > MAX_SYMBOLS_PER_BYTE.saturating_mul(bytes as u64 + 1) {
        return Err(r.fail(
            FormatErrorKind::RangeCoder,
            format!("{bytes} range-coded bytes cannot hold {count} {what}"),
        ));
    }
    Ok(())
}

/// The contexts' `min(bitlen(u), cap)` (spec §4.6–§4.8): 0 for 0, else ⌊log₂ u⌋ + 1.
fn bitlen(u: u64, cap: usize) -> usize {
    ((u64::BITS - u.leading_zeros()) as usize).min(cap)
}

/// The prediction of vertex `v`'s value: its traversal parent's, or 0 for a root.
pub(crate) fn parent_value(parent: &[u32], v: u32, value: impl Fn(usize) -> i64) -> i64 {
    match parent[v as usize] {
        u32::MAX => 0,
        p => value(p as usize),
    }
}

/// For every vertex, the other two vertices of each triangle containing it, sorted by index
/// (duplicates kept), as CSR: vertex v's list is `nb[start[v]..start[v + 1]]`.
pub(crate) fn neighbour_lists(n: usize, triangles: &[[u32; 3]]) -> (Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; n + 1];
    for t in triangles {
        for &v in t {
            start[v as usize + 1] += 2;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut nb = vec![0u32; start[n]];
    for t in triangles {
        for k in 0..3 {
            let v = t[k] as usize;
            nb[fill[v]] = t[(k + 1) % 3];
            nb[fill[v] + 1] = t[(k + 2) % 3];
            fill[v] += 2;
        }
    }
    for i in 0..n {
        nb[start[i]..start[i + 1]].sort_unstable();
    }
    (start, nb)
}

/// Each of `n` vertices' connected component through `triangles`, named by its lowest vertex
/// (a vertex in no triangle is its own): spec §4.3's `comp`, and the solver's components.
pub(crate) fn component_roots(n: usize, triangles: &[[u32; 3]]) -> Vec<u32> {
    let mut root: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in triangles {
        for &v in &t[1..] {
            let (a, b) = (find(&mut root, t[0]), find(&mut root, v));
            if a != b {
                root[a.max(b) as usize] = a.min(b);
            }
        }
    }
    (0..n as u32).map(|v| find(&mut root, v)).collect()
}

/// The traversal order of BASS and RESI (spec §4.3) and each vertex's parent in it:
/// breadth-first over the triangle adjacency, starting from the lowest unvisited vertex,
/// visiting neighbours in increasing index; the parent of a vertex is the vertex whose visit
/// enqueued it (`u32::MAX` for the root of each search). Vertices in no triangle are roots
/// where the scan reaches them.
pub fn traversal_order(n: usize, triangles: &[[u32; 3]]) -> (Vec<u32>, Vec<u32>) {
    let (deg, nb) = neighbour_lists(n, triangles);
    let mut seen = vec![false; n];
    let mut parent = vec![u32::MAX; n];
    let mut order = Vec::with_capacity(n);
    let mut queue = std::collections::VecDeque::new();
    for s in 0..n {
        if seen[s] {
            continue;
        }
        seen[s] = true;
        queue.push_back(s as u32);
        while let Some(v) = queue.pop_front() {
            order.push(v);
            for &w in &nb[deg[v as usize]..deg[v as usize + 1]] {
                if !seen[w as usize] {
                    seen[w as usize] = true;
                    parent[w as usize] = v;
                    queue.push_back(w);
                }
            }
        }
    }
    (order, parent)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_list(bytes: &[u8], cols: usize) -> Result<Vec<u32>> {
        let mut r = Reader::new(bytes, 0, "PARM");
        let out = read_references(&mut r, cols)?;
        assert_eq!(r.remaining(), 0, "the list is read to its end");
        Ok(out)
    }

    #[test]
    fn reference_lists_read_back_what_was_written() {
        // Every column's reference drawn from a fixed generator: the previous column most
        // of the time, else any earlier one (spec §4.6), for lists of 0 to 40 columns.
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |k: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % k
        };
        let mut listed = 0;
        for cols in 0..40usize {
            let refs: Vec<u32> = (0..cols)
                .map(|c| match c {
                    0 => 0,
                    _ if next(3) == 0 => next(c as u64) as u32,
                    _ => c as u32 - 1,
                })
                .collect();
            let mut bytes = Vec::new();
            write_references(&mut bytes, &refs);
            listed += refs
                .iter()
                .enumerate()
                .skip(1)
                .filter(|&(c, &r)| r as usize + 1 != c)
                .count();
            assert_eq!(read_list(&bytes, cols).unwrap(), refs, "{cols} columns");
        }
        assert!(
            listed > 50,
            "the lists name other columns than the previous: {listed}"
        );
    }

    #[test]
    fn a_reference_list_that_breaks_a_must_is_an_invalid_value() {
        let invalid = |bytes: &[u8], cols: usize| match read_list(bytes, cols) {
            Err(Error::Format(e)) => assert_eq!(e.kind, FormatErrorKind::InvalidValue, "{e}"),
            other => panic!("{bytes:?} over {cols} columns: {other:?}"),
        };
        // Column 4 references column 0 (back 2): valid, the others' references previous.
        assert_eq!(read_list(&[1, 3, 2], 5).unwrap(), [0, 0, 1, 2, 0]);
        // As many entries as columns; a column beyond the last; a back distance past
        // column 0; column 1 listed (its only earlier column is the previous one).
        invalid(&[5, 0, 0], 5);
        invalid(&[1, 4, 0], 5);
        invalid(&[1, 3, 3], 5);
        invalid(&[1, 0, 0], 5);
        // Listed columns increase: after column 4, a gap of 0 names column 5, beyond 5.
        invalid(&[2, 3, 0, 0, 0], 5);
        // No columns: no entry at all.
        invalid(&[1, 0, 0], 0);
        assert_eq!(read_list(&[0], 0).unwrap(), Vec::<u32>::new());
    }
}
