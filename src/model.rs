//! The logical content of a `.fxz` file (spec/FORMAT.md §4) and its exact mapping to and from
//! section payloads. Integers here are the stored quantised values; dequantisation and
//! reconstruction live in [`crate::decode`]. Every count read from a file is checked against
//! the header and the [`Limits`] before anything is allocated for it.

use crate::connectivity;
use crate::container::{Compression, SectionIn, SectionOut, tag_str};
use crate::entropy;
use crate::error::{Error, Result};
use crate::limits::Limits;
use crate::quant::{Reader, put_svarint, put_varint};

/// Whether parameters are stored per morph target or per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// One parameter set per frame (vertex caches). Code 0.
    Frames,
    /// One parameter set per morph target, plus weight tracks (paper eq. 7). Code 1.
    Expressions,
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

/// Everything a `.fxz` v1 file carries.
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
    /// Named clips of the track (`CLIP`, optional): name and first key, keys increasing
    /// from 0. Empty: one unnamed clip.
    pub clips: Vec<(String, u32)>,
}

const HEAD_LEN: usize = 64;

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

    /// Welded vertex count.
    pub fn welded_count(&self) -> usize {
        self.positions.q.len() / 3
    }

    /// Columns of parameters (targets or frames).
    pub fn columns(&self) -> usize {
        match self.mode {
            Mode::Frames => self.frame_count as usize,
            Mode::Expressions => self.target_count as usize,
        }
    }

    /// Serialises into sections, in the order the spec prescribes.
    pub fn to_sections(&self) -> Vec<SectionOut> {
        let n = self.welded_count();
        let m = self.handles.len();
        let mut s = Vec::new();
        let mut h = Vec::with_capacity(HEAD_LEN);
        h.push(match self.mode {
            Mode::Frames => 0,
            Mode::Expressions => 1,
        });
        h.push(match self.basis_kind {
            BasisKind::Implicit => 0,
            BasisKind::Stored => 1,
        });
        h.push(self.mass);
        h.push(match self.interpolation {
            Interpolation::Step => 0,
            Interpolation::Linear => 1,
        });
        for v in [
            self.vertex_count,
            n as u32,
            self.triangles.len() as u32,
            m as u32,
            self.fixed.len() as u32,
            self.target_count,
            self.frame_count,
        ] {
            h.extend_from_slice(&v.to_le_bytes());
        }
        for v in [self.ks, self.kb, self.diagonal, self.metres_per_unit] {
            h.extend_from_slice(&v.to_le_bytes());
        }
        s.push(sec(*b"HEAD", true, h, Compression::None));

        let (order, parent) = traversal_order(n, &self.triangles);
        let mut p = Vec::new();
        p.extend_from_slice(&self.positions.step.to_le_bytes());
        for o in self.origin {
            p.extend_from_slice(&o.to_le_bytes());
        }
        let mut enc = entropy::Encoder::new();
        let mut mo = entropy::models(connectivity::CONTEXTS);
        connectivity::encode(&mut enc, &mut mo, &self.triangles, &self.map, n);
        p.extend_from_slice(&enc.finish());
        s.push(sec(*b"MESH", true, p, Compression::None));
        let mut enc = entropy::Encoder::new();
        let mut mo = entropy::models(REST_CONTEXTS);
        let pg = Parallelogram::new(n, &self.triangles);
        let mut decoded = vec![false; n];
        for &v in &order {
            let root = parent[v as usize] == u32::MAX;
            let pred = pg.predict(&self.triangles, &parent, &decoded, &self.positions.q, v);
            for a in 0..3 {
                let q = self.positions.q[3 * v as usize + a];
                enc.int(&mut mo[position_context(a, root)], q - pred[a]);
            }
            decoded[v as usize] = true;
        }
        s.push(sec(*b"REST", true, enc.finish(), Compression::None));

        let mut c = Vec::new();
        let mut prev = 0i64;
        for &hh in &self.handles {
            put_svarint(&mut c, hh as i64 - prev);
            prev = hh as i64;
        }
        let mut prev: i64 = -1;
        for &f in &self.fixed {
            put_varint(&mut c, (f as i64 - prev - 1) as u64);
            prev = f as i64;
        }
        s.push(sec(*b"CTRL", true, c, Compression::Zstd));

        if let Some(b) = &self.basis {
            let mut o = Vec::new();
            o.extend_from_slice(&b.step.to_le_bytes());
            let mut enc = entropy::Encoder::new();
            let mut mo = entropy::models(2);
            for k in 0..m {
                for &v in &order {
                    let q = b.q[v as usize * m + k];
                    let root = parent[v as usize] == u32::MAX;
                    let pred = parent_value(&parent, v, |u| b.q[u * m + k]);
                    enc.int(&mut mo[usize::from(root)], q - pred);
                }
            }
            o.extend_from_slice(&enc.finish());
            s.push(sec(*b"BASS", true, o, Compression::None));
        }

        let mut o = Vec::new();
        o.extend_from_slice(&self.params.step.to_le_bytes());
        let per = 3 * m;
        let code = |order: u8| {
            let mut enc = entropy::Encoder::new();
            let mut mo = entropy::models(PARM_CONTEXTS);
            let mut xs = Vec::with_capacity(self.params.q.len());
            for (i, &q) in self.params.q.iter().enumerate() {
                let (pred, ctx) = parm_prediction(order, &self.params.q, &xs, i, per);
                enc.int(&mut mo[ctx], q - pred);
                xs.push(q - pred);
            }
            enc.finish()
        };
        // Frames mode: both temporal predictors are tried and the smaller kept (samba: linear
        // extrapolation saves 18 %; horse-gallop: the previous frame is 1 % better).
        let (predictor, stream) = match self.mode {
            Mode::Expressions => (0u8, code(0)),
            Mode::Frames => {
                let (a, b) = (code(1), code(2));
                if b.len() < a.len() { (2, b) } else { (1, a) }
            }
        };
        o.push(predictor);
        o.extend_from_slice(&stream);
        s.push(sec(*b"PARM", true, o, Compression::None));

        let mut o = Vec::new();
        let mut gaps = None;
        match &self.times {
            Times::Uniform { start, step } => {
                o.push(0);
                o.extend_from_slice(&start.to_le_bytes());
                o.extend_from_slice(&step.to_le_bytes());
            }
            Times::Explicit(t) => {
                o.push(1);
                for x in t {
                    o.extend_from_slice(&x.to_le_bytes());
                }
            }
            Times::Grid { start, step, k } => {
                o.push(2);
                o.extend_from_slice(&start.to_le_bytes());
                o.extend_from_slice(&step.to_le_bytes());
                gaps = Some(k);
            }
        }
        if let Some(w) = &self.weights {
            o.extend_from_slice(&w.step.to_le_bytes());
        }
        if gaps.is_some() || self.weights.is_some() {
            let k = self.target_count as usize;
            // Both weight predictors (previous key; linear extrapolation, which smooth
            // authored curves favour), the smaller stream kept.
            let stream = |pred: u8| {
                let mut enc = entropy::Encoder::new();
                let mut mo = entropy::models(k + 1);
                if let Some(g) = &gaps {
                    for f in 1..g.len() {
                        enc.uint(&mut mo[k], g[f] - g[f - 1] - 1);
                    }
                }
                if let Some(w) = &self.weights {
                    for (i, &q) in w.q.iter().enumerate() {
                        enc.int(&mut mo[i % k], q - weight_prediction(&w.q, i, k, pred));
                    }
                }
                enc.finish()
            };
            if self.weights.is_some() {
                let (a, b) = (stream(0), stream(1));
                let (pred, best) = if b.len() < a.len() {
                    (1u8, b)
                } else {
                    (0u8, a)
                };
                o.push(pred);
                o.extend_from_slice(&best);
            } else {
                o.extend_from_slice(&stream(0));
            }
        }
        s.push(sec(*b"TRAK", true, o, Compression::None));

        if let Some(r) = &self.residual {
            let frames = self.mode == Mode::Frames;
            let stream = |predictor: u8| {
                let mut rc = ResidualCoder::new(n, &self.triangles, &order, predictor);
                let mut enc = entropy::Encoder::new();
                for c in 0..self.columns() {
                    let col = &r.q[c * n * 3..(c + 1) * n * 3];
                    for &v in &order {
                        let (pred, g) = rc.predict(v as usize);
                        for a in 0..3 {
                            let i = 3 * v as usize + a;
                            let base = if frames && c > 0 {
                                r.q[(c - 1) * n * 3 + i]
                            } else {
                                0
                            };
                            let y = col[i] - base;
                            let ctx = rc.context(v as usize, a, g[a]);
                            enc.int(&mut rc.models[ctx], y - pred[a]);
                            rc.record(i, y - pred[a], y);
                        }
                    }
                    rc.next_column();
                }
                enc.finish()
            };
            // Both coded, the smaller kept: a third smaller with spatial prediction on
            // ICT-FaceKit and facecap, 10 % larger on three.js Horse's targets.
            let (none, spatial) = (stream(0), stream(1));
            let mut o = Vec::new();
            o.extend_from_slice(&r.step.to_le_bytes());
            if spatial.len() < none.len() {
                o.push(1);
                o.extend_from_slice(&spatial);
            } else {
                o.push(0);
                o.extend_from_slice(&none);
            }
            s.push(sec(*b"RESI", true, o, Compression::None));
        }
        if !self.names.is_empty() {
            let mut o = Vec::new();
            put_varint(&mut o, self.names.len() as u64);
            for nm in &self.names {
                put_varint(&mut o, nm.len() as u64);
                o.extend_from_slice(nm.as_bytes());
            }
            s.push(sec(*b"NAME", false, o, Compression::Zstd));
        }
        if !self.clips.is_empty() {
            let mut o = Vec::new();
            put_varint(&mut o, self.clips.len() as u64);
            for (name, first) in &self.clips {
                put_varint(&mut o, u64::from(*first));
                put_varint(&mut o, name.len() as u64);
                o.extend_from_slice(name.as_bytes());
            }
            s.push(sec(*b"CLIP", false, o, Compression::Zstd));
        }
        if let Some(meta) = &self.meta {
            s.push(sec(
                *b"META",
                false,
                meta.as_bytes().to_vec(),
                Compression::Zstd,
            ));
        }
        s
    }

    /// Parses verified sections (spec §4), applying the limits. The model numbers welded
    /// vertices in the order output vertices first name them, whatever the file's numbering
    /// (`to_sections` of it writes an equivalent file, not the same bytes).
    ///
    /// # Errors
    /// [`Error::Format`] naming the section and byte offset, [`Error::LimitExceeded`],
    /// [`Error::Unsupported`] for an unknown required section.
    pub fn from_sections(sections: &[SectionIn], limits: &Limits) -> Result<FileModel> {
        let find = |t: &[u8; 4]| sections.iter().find(|s| &s.tag == t);
        for s in sections {
            let known = matches!(
                &s.tag,
                b"HEAD"
                    | b"MESH"
                    | b"REST"
                    | b"CTRL"
                    | b"BASS"
                    | b"PARM"
                    | b"TRAK"
                    | b"RESI"
                    | b"NAME"
                    | b"CLIP"
                    | b"META"
            );
            if !known && s.required {
                return Err(Error::Unsupported(format!(
                    "required section '{}' at byte {} is unknown to this decoder",
                    tag_str(&s.tag),
                    s.offset
                )));
            }
        }
        let need = |t: &[u8; 4]| {
            find(t).ok_or_else(|| {
                Error::format(0, format!("required section '{}' is missing", tag_str(t)))
            })
        };
        let hs = need(b"HEAD")?;
        let mut r = Reader::new(&hs.payload, hs.offset, "HEAD");
        let mode = match r.u8()? {
            0 => Mode::Frames,
            1 => Mode::Expressions,
            x => return Err(r.error(format!("unknown mode {x}"))),
        };
        let basis_kind = match r.u8()? {
            0 => BasisKind::Implicit,
            1 => BasisKind::Stored,
            x => return Err(r.error(format!("unknown basis kind {x}"))),
        };
        let mass = r.u8()?;
        if mass > 1 {
            return Err(r.error(format!("unknown mass type {mass}")));
        }
        let interpolation = match r.u8()? {
            0 => Interpolation::Step,
            1 => Interpolation::Linear,
            x => return Err(r.error(format!("unknown interpolation {x}"))),
        };
        let vertex_count = r.u32()?;
        let welded = r.u32()?;
        let tri_count = r.u32()?;
        let m = r.u32()?;
        let fixed_count = r.u32()?;
        let target_count = r.u32()?;
        let frame_count = r.u32()?;
        let ks = r.f64()?;
        let kb = r.f64()?;
        let diagonal = r.f64()?;
        let metres_per_unit = r.f64()?;
        r.finish()?;
        let lim = |what: &'static str, v: u32, l: u32| -> Result<()> {
            if v > l {
                Err(Error::LimitExceeded {
                    what,
                    requested: v as u64,
                    limit: l as u64,
                })
            } else {
                Ok(())
            }
        };
        lim("vertices", vertex_count, limits.max_vertices)?;
        lim("welded vertices", welded, limits.max_vertices)?;
        lim("triangles", tri_count, limits.max_triangles)?;
        lim("control points", m, limits.max_control_points)?;
        lim("targets", target_count, limits.max_targets)?;
        lim("frames", frame_count, limits.max_frames)?;
        let bad = |msg: String| Error::format(hs.offset, format!("HEAD: {msg}"));
        if welded == 0 || welded > vertex_count {
            return Err(bad(format!(
                "welded vertex count {welded} must be in 1..={vertex_count}"
            )));
        }
        // Finite (the reader checked) and positive: it scales the conformance tolerance.
        if !(diagonal > 0.0) || !(metres_per_unit >= 0.0) {
            return Err(bad(format!(
                "diagonal {diagonal} must be positive and metres per unit {metres_per_unit} not negative"
            )));
        }
        if m == 0 || m > welded {
            return Err(bad(format!(
                "control point count {m} must be in 1..={welded}"
            )));
        }
        if fixed_count > welded - m {
            return Err(bad(format!(
                "{fixed_count} fixed vertices and {m} control points exceed {welded} vertices"
            )));
        }
        if tri_count == 0 {
            return Err(bad("no triangles".into()));
        }
        match mode {
            Mode::Frames if target_count != 0 => {
                return Err(bad("frames mode with targets".into()));
            }
            Mode::Frames if frame_count == 0 => {
                return Err(bad("frames mode without frames".into()));
            }
            Mode::Expressions if target_count == 0 => {
                return Err(bad("expressions mode without targets".into()));
            }
            _ => {}
        }
        if !(ks >= 0.0 && kb >= 0.0 && ks + kb > 0.0) {
            return Err(bad(format!(
                "energy weights ks = {ks}, kb = {kb} must be ≥ 0 and not both 0"
            )));
        }
        let (n, m, fc, tc) = (
            welded as usize,
            m as usize,
            frame_count as usize,
            target_count as usize,
        );
        let cols = if mode == Mode::Frames { fc } else { tc };
        // Dense arrays the decoder will build from these counts.
        let dense = (n as u64) * (m as u64) + (n as u64) * 3 * (cols as u64).max(1);
        if dense > limits.max_dense_elements {
            return Err(Error::LimitExceeded {
                what: "dense decoder arrays (elements)",
                requested: dense,
                limit: limits.max_dense_elements,
            });
        }
        // One budget for everything this open allocates from the header's counts, charged
        // before any of it: the model's integer arrays (triangles, map, positions, roles,
        // parameters, weights, residual, stored basis), the decoder's f64 arrays (rest,
        // targets or basis, the reconstruction buffers) and the solver's operator (about 40
        // non-zeros a row for the bi-Laplacian, index and value).
        let (nu, mu, cu) = (n as u64, m as u64, cols as u64);
        let budget = [
            12 * tri_count as u64,
            5 * vertex_count as u64,
            (24 + 8 + 24 + 24) * nu,
            24 * cu * mu,
            8 * fc as u64 * tc as u64,
            24 * cu * nu,
            if basis_kind == BasisKind::Stored {
                16 * nu * mu
            } else {
                0
            },
            8 * nu * mu.max(3 * tc as u64).min(nu * mu),
            24 * nu * tc as u64,
            40 * 16 * nu,
            connectivity::BYTES_PER_VERTEX * nu,
            // RESI's coder: neighbour lists, positions and three columns of integers.
            if find(b"RESI").is_some() {
                24 * tri_count as u64 + 40 * nu
            } else {
                0
            },
        ]
        .iter()
        .fold(0u64, |a, &b| a.saturating_add(b));
        if budget > limits.max_memory_bytes {
            return Err(Error::LimitExceeded {
                what: "memory an open would allocate (bytes)",
                requested: budget,
                limit: limits.max_memory_bytes,
            });
        }

        // MESH: the counts are checked against what the range-coded bytes can hold before
        // anything is allocated for them (two symbols at least per triangle, one per output
        // vertex).
        let ms = need(b"MESH")?;
        let mut r = Reader::new(&ms.payload, ms.offset, "MESH");
        let pos_step = r.f64()?;
        if !(pos_step > 0.0) {
            return Err(r.error("position step must be positive"));
        }
        let origin = [r.f64()?, r.f64()?, r.f64()?];
        let symbols = 2 * tri_count as u64 + vertex_count as u64;
        check_symbols(&r, symbols, r.remaining(), "triangle and map symbols")?;
        let base = r.offset();
        let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
        let mut mo = entropy::models(connectivity::CONTEXTS);
        let (triangles, map) = connectivity::decode(
            &mut d,
            &mut mo,
            tri_count as usize,
            n,
            vertex_count as usize,
        )?;
        d.end()?;
        // The model numbers welded vertices in the order output vertices first name them
        // (whatever the file's numbering): a decoder blends blocks of consecutive output
        // vertices, which then read short contiguous runs of every target (ICT-FaceKit,
        // numbered by its encoder in connectivity order: a frame in 1.5 ms instead of 2.6).
        // Sections are decoded in the file's numbering, the residual written straight into
        // the new one; the numbering is in no equation, only in the factorisation's rounding.
        let new_of_old = output_order(&map, n);

        // REST: positions, range coded, in traversal order with parallelogram prediction.
        let (order, parent) = traversal_order(n, &triangles);
        let rs = need(b"REST")?;
        let r = Reader::new(&rs.payload, rs.offset, "REST");
        check_symbols(&r, 3 * n as u64, rs.payload.len(), "position values")?;
        let mut d = entropy::Decoder::new(&rs.payload, rs.offset)?;
        let mut mo = entropy::models(REST_CONTEXTS);
        let mut q = vec![0i64; 3 * n];
        let pg = Parallelogram::new(n, &triangles);
        let mut decoded = vec![false; n];
        for &v in &order {
            let root = parent[v as usize] == u32::MAX;
            // Decoded positions are below 2^52, so a parallelogram's mean is below 2^54.
            let pred = pg.predict(&triangles, &parent, &decoded, &q, v);
            for a in 0..3 {
                let x = d.int(&mut mo[position_context(a, root)])?;
                q[3 * v as usize + a] = pred[a]
                    .checked_add(x)
                    .filter(|x| x.unsigned_abs() < 1 << 52)
                    .ok_or_else(|| r.error("position integer out of range"))?;
            }
            decoded[v as usize] = true;
        }
        d.end()?;

        // CTRL
        let cs = need(b"CTRL")?;
        let mut r = Reader::new(&cs.payload, cs.offset, "CTRL");
        if (cs.payload.len() as u64) < m as u64 + fixed_count as u64 {
            return Err(r.error("too short for the counts in HEAD"));
        }
        let mut handles = Vec::with_capacity(m);
        let mut role = vec![0u8; n];
        let mut prev = 0i64;
        for k in 0..m {
            let at = r.offset();
            let v = prev
                .checked_add(r.svarint()?)
                .filter(|&v| v >= 0 && (v as usize) < n);
            let v = v.ok_or_else(|| {
                Error::format(at, format!("CTRL: control point {k} is out of range"))
            })?;
            if role[v as usize] != 0 {
                return Err(Error::format(
                    at,
                    format!("CTRL: control point {k} repeats vertex {v}"),
                ));
            }
            role[v as usize] = 1;
            handles.push(v as u32);
            prev = v;
        }
        let mut fixed = Vec::with_capacity(fixed_count as usize);
        let mut prev: i64 = -1;
        for k in 0..fixed_count {
            let at = r.offset();
            let gap = r.varint()?;
            let v = i64::try_from(gap)
                .ok()
                .and_then(|g| g.checked_add(1))
                .and_then(|g| prev.checked_add(g))
                .filter(|&v| (v as usize) < n && v >= 0);
            let v = v.ok_or_else(|| {
                Error::format(at, format!("CTRL: fixed vertex {k} is out of range"))
            })?;
            if role[v as usize] != 0 {
                return Err(Error::format(
                    at,
                    format!("CTRL: fixed vertex {v} is also a control point"),
                ));
            }
            role[v as usize] = 2;
            fixed.push(v as u32);
            prev = v;
        }
        r.finish()?;

        // BASS
        let basis = match (basis_kind, find(b"BASS")) {
            (BasisKind::Stored, Some(bs)) => {
                let mut r = Reader::new(&bs.payload, bs.offset, "BASS");
                let step = r.f64()?;
                if !(step > 0.0) {
                    return Err(r.error("basis step must be positive"));
                }
                check_symbols(&r, n as u64 * m as u64, r.remaining(), "basis values")?;
                let base = r.offset();
                let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
                let mut mo = entropy::models(2);
                let mut q = vec![0i64; n * m];
                for k in 0..m {
                    for &v in &order {
                        let root = parent[v as usize] == u32::MAX;
                        let pred = parent_value(&parent, v, |u| q[u * m + k]);
                        q[v as usize * m + k] = pred
                            .checked_add(d.int(&mut mo[usize::from(root)])?)
                            .filter(|x| x.unsigned_abs() < 1 << 52)
                            .ok_or_else(|| r.error("basis integer out of range"))?;
                    }
                }
                d.end()?;
                Some(Quantised { step, q })
            }
            (BasisKind::Stored, None) => {
                return Err(Error::format(
                    0,
                    "stored-basis file without a 'BASS' section",
                ));
            }
            (BasisKind::Implicit, Some(bs)) => {
                return Err(Error::format(
                    bs.offset,
                    "implicit-basis file with a 'BASS' section",
                ));
            }
            (BasisKind::Implicit, None) => None,
        };

        // PARM
        let ps = need(b"PARM")?;
        let mut r = Reader::new(&ps.payload, ps.offset, "PARM");
        let count = cols * m * 3;
        let step = r.f64()?;
        if !(step > 0.0) {
            return Err(r.error("parameter step must be positive"));
        }
        let predictor = r.u8()?;
        match (mode, predictor) {
            (Mode::Expressions, 0) | (Mode::Frames, 1 | 2) => {}
            _ => {
                return Err(r.error(format!(
                    "predictor {predictor} is not valid in {mode:?} mode"
                )));
            }
        }
        check_symbols(&r, count as u64, r.remaining(), "parameter values")?;
        let base = r.offset();
        let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
        let mut mo = entropy::models(PARM_CONTEXTS);
        let mut pq = Vec::with_capacity(count);
        let mut xs = Vec::with_capacity(count);
        for i in 0..count {
            let (pred, ctx) = parm_prediction(predictor, &pq, &xs, i, 3 * m);
            let x = d.int(&mut mo[ctx])?;
            xs.push(x);
            let v = pred
                .checked_add(x)
                .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                .ok_or_else(|| r.error("parameter integer out of range"))?;
            pq.push(v);
        }
        d.end()?;
        let params = Quantised { step, q: pq };

        // TRAK
        let ts = need(b"TRAK")?;
        let mut r = Reader::new(&ts.payload, ts.offset, "TRAK");
        let times = match r.u8()? {
            0 => {
                let start = r.f64()?;
                let step = r.f64()?;
                if !(step > 0.0) {
                    return Err(r.error("uniform time step must be positive"));
                }
                Times::Uniform { start, step }
            }
            1 => {
                if r.remaining() / 8 < fc {
                    return Err(r.error(format!("too short for {fc} key times")));
                }
                let mut t = Vec::with_capacity(fc);
                for f in 0..fc {
                    let x = r.f64()?;
                    if f > 0 && !(x > t[f - 1]) {
                        return Err(
                            r.error(format!("key time {f} is not after key time {}", f - 1))
                        );
                    }
                    t.push(x);
                }
                Times::Explicit(t)
            }
            2 => {
                let start = r.f64()?;
                let step = r.f64()?;
                if !(step > 0.0) {
                    return Err(r.error("grid time step must be positive"));
                }
                Times::Grid {
                    start,
                    step,
                    k: Vec::new(),
                }
            }
            x => return Err(r.error(format!("unknown time kind {x}"))),
        };
        let wstep = if mode == Mode::Expressions {
            let step = r.f64()?;
            if !(step > 0.0) {
                return Err(r.error("weight step must be positive"));
            }
            Some(step)
        } else {
            None
        };
        let wpred = if wstep.is_some() {
            match r.u8()? {
                p @ (0 | 1) => p,
                p => return Err(r.error(format!("unknown weight predictor {p}"))),
            }
        } else {
            0
        };
        let mut times = times;
        let mut weights = None;
        let grid = matches!(times, Times::Grid { .. });
        if grid || wstep.is_some() {
            let count = fc * tc;
            let gaps = if grid { fc.saturating_sub(1) } else { 0 };
            check_symbols(
                &r,
                (count + gaps) as u64,
                r.remaining(),
                "key gaps and weights",
            )?;
            let base = r.offset();
            let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
            let mut mo = entropy::models(tc + 1);
            if let Times::Grid { start, step, k } = &mut times {
                k.reserve_exact(fc);
                k.push(0u64);
                for f in 1..fc {
                    let g = d.uint(&mut mo[tc])?;
                    let next = k[f - 1]
                        .checked_add(1)
                        .and_then(|x| x.checked_add(g))
                        .filter(|&x| x < 1 << 52 && (*start + *step * x as f64).is_finite())
                        .ok_or_else(|| r.error(format!("grid index of key {f} out of range")))?;
                    k.push(next);
                }
            }
            if let Some(step) = wstep {
                let mut q = Vec::with_capacity(count);
                for i in 0..count {
                    let x = d.int(&mut mo[i % tc])?;
                    // Every stored |q| < 2^52, so the prediction cannot overflow.
                    let prev = weight_prediction(&q, i, tc, wpred);
                    let v = prev
                        .checked_add(x)
                        .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                        .ok_or_else(|| r.error("weight integer out of range"))?;
                    q.push(v);
                }
                weights = Some(Quantised { step, q });
            }
            d.end()?;
        }
        r.finish()?;

        // RESI
        let residual = match find(b"RESI") {
            Some(rs) => {
                let mut r = Reader::new(&rs.payload, rs.offset, "RESI");
                let count = cols * n * 3;
                let step = r.f64()?;
                if !(step > 0.0) {
                    return Err(r.error("residual step must be positive"));
                }
                let predictor = r.u8()?;
                if predictor > 1 {
                    return Err(r.error(format!("unknown residual predictor {predictor}")));
                }
                check_symbols(&r, count as u64, r.remaining(), "residual values")?;
                let base = r.offset();
                let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
                let mut rc = ResidualCoder::new(n, &triangles, &order, predictor);
                let mut q = vec![0i64; count];
                let frames = mode == Mode::Frames;
                for c in 0..cols {
                    let (done, rest) = q.split_at_mut(c * n * 3);
                    let col = &mut rest[..n * 3];
                    let prev = (frames && c > 0).then(|| &done[(c - 1) * n * 3..]);
                    for &v in &order {
                        let (pred, g) = rc.predict(v as usize);
                        let out = 3 * new_of_old[v as usize] as usize;
                        for a in 0..3 {
                            let i = 3 * v as usize + a;
                            let ctx = rc.context(v as usize, a, g[a]);
                            let x = d.int(&mut rc.models[ctx])?;
                            // |pred| and |x| are below 2^53 and |base| below 2^52: no overflow.
                            let y = pred[a] + x;
                            let qv = Some(prev.map_or(0, |p| p[out + a]) + y)
                                .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                                .ok_or_else(|| r.error("residual integer out of range"))?;
                            col[out + a] = qv;
                            rc.record(i, x, y);
                        }
                    }
                    rc.next_column();
                }
                d.end()?;
                Some(Quantised { step, q })
            }
            None => None,
        };

        // NAME (optional: a malformed one is still an error, it is not silently dropped)
        let mut names = Vec::new();
        if let Some(ns) = find(b"NAME") {
            let mut r = Reader::new(&ns.payload, ns.offset, "NAME");
            let c = r.varint()?;
            if c != tc as u64 {
                return Err(r.error(format!("{c} names for {tc} targets")));
            }
            for k in 0..tc {
                let len = r.varint()?;
                let len = usize::try_from(len).map_err(|_| r.error("name too long"))?;
                let b = r.bytes(len)?;
                let s = std::str::from_utf8(b)
                    .map_err(|_| r.error(format!("name {k} is not UTF-8")))?;
                names.push(s.to_string());
            }
            r.finish()?;
        }
        // CLIP (optional): clips start at key 0, first keys strictly increase below F.
        let mut clips = Vec::new();
        if let Some(cs) = find(b"CLIP") {
            let mut r = Reader::new(&cs.payload, cs.offset, "CLIP");
            let c = r.varint()?;
            if c == 0 || c > u64::from(fc.max(1) as u32) {
                return Err(r.error(format!("{c} clips for {fc} keys")));
            }
            for i in 0..c {
                let first = r.varint()?;
                let ok = if i == 0 {
                    first == 0
                } else {
                    clips
                        .last()
                        .is_some_and(|&(_, p): &(String, u32)| first > u64::from(p))
                        && first < fc as u64
                };
                if !ok {
                    return Err(r.error(format!("clip {i} starts at key {first}")));
                }
                let len = r.varint()?;
                let len = usize::try_from(len).map_err(|_| r.error("clip name too long"))?;
                let b = r.bytes(len)?;
                let name = std::str::from_utf8(b)
                    .map_err(|_| r.error(format!("clip {i}'s name is not UTF-8")))?;
                clips.push((name.to_string(), first as u32));
            }
            r.finish()?;
        }
        // Every dequantised value must be finite and at most 2^64 in magnitude (spec §1), so
        // no reconstruction overflows: a huge step times a large integer is refused here.
        let bounded = |what: &str, q: &[i64], step: f64, offset: f64| -> Result<()> {
            let big = q.iter().map(|x| x.unsigned_abs()).max().unwrap_or(0) as f64;
            let v = offset.abs() + big * step;
            if !(v.is_finite() && v <= MAX_VALUE) {
                return Err(Error::format(
                    0,
                    format!("{what}: dequantised values reach {v:e}, beyond 2^64"),
                ));
            }
            Ok(())
        };
        let omax = origin.iter().fold(0.0f64, |a, o| a.max(o.abs()));
        bounded("MESH/REST positions", &q, pos_step, omax)?;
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
        let last = times.at(fc.saturating_sub(1));
        if !(times.at(0).is_finite() && last.is_finite() && last.abs() <= MAX_VALUE) {
            return Err(Error::format(0, "TRAK: key times are not finite"));
        }
        let meta = match find(b"META") {
            Some(s) => Some(
                String::from_utf8(s.payload.clone())
                    .map_err(|_| Error::format(s.offset, "META is not UTF-8"))?,
            ),
            None => None,
        };
        let mut model = FileModel {
            mode,
            basis_kind,
            mass,
            interpolation,
            vertex_count,
            ks,
            kb,
            diagonal,
            metres_per_unit,
            origin,
            positions: Quantised { step: pos_step, q },
            triangles,
            map,
            handles,
            fixed,
            basis,
            params,
            target_count,
            frame_count,
            times,
            weights,
            residual,
            names,
            meta,
            clips,
        };
        model.renumber_except_residual(&new_of_old);
        Ok(model)
    }
}

/// The prediction of weight integer `i` (key `i / k`, target `i % k`) from the keys before
/// it (spec §4.7): 0 for the first key; predictor 0 the previous key; predictor 1 linear
/// extrapolation `2·q[f−1] − q[f−2]` from the third key on (the previous key for the second).
fn weight_prediction(q: &[i64], i: usize, k: usize, pred: u8) -> i64 {
    if i < k {
        0
    } else if pred == 1 && i >= 2 * k {
        2 * q[i - k] - q[i - 2 * k]
    } else {
        q[i - k]
    }
}

fn sec(tag: [u8; 4], required: bool, payload: Vec<u8>, compression: Compression) -> SectionOut {
    SectionOut {
        tag,
        required,
        payload,
        compression,
    }
}

/// Contexts of PARM (spec §4.6): axis × magnitude of the previous column's coded value.
const PARM_CONTEXTS: usize = 9;

/// PARM's prediction and context for value `i` (spec §4.6), with `per = 3m` values a column:
/// predictor 0 predicts 0; 1 the same control point and axis one column back; 2 the linear
/// extrapolation `2·q[i − per] − q[i − 2·per]` (predictor 1 in the second column); every
/// predictor gives 0 in the first column. The context is `3·a + min(|x[i − per]|, 2)` (0 for
/// the first column), a the axis and x the coded values.
fn parm_prediction(order: u8, q: &[i64], xs: &[i64], i: usize, per: usize) -> (i64, usize) {
    let pred = match order {
        2 if i >= 2 * per => 2i64
            .saturating_mul(q[i - per])
            .saturating_sub(q[i - 2 * per]),
        1 | 2 if i >= per => q[i - per],
        _ => 0,
    };
    let t = if i >= per {
        xs[i - per].unsigned_abs().min(2) as usize
    } else {
        0
    };
    (pred, 3 * (i % 3) + t)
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

/// Contexts of the REST stream (spec §4.3): positions by axis, for non-roots and roots.
const REST_CONTEXTS: usize = 6;

fn position_context(axis: usize, root: bool) -> usize {
    axis + if root { 3 } else { 0 }
}

/// A conforming range-coded stream spends at least 0.001366 bits a coded bit (probabilities
/// stay within [31, 32737]/32768), so a stream of `b` bytes holds fewer than 5,858·b
/// symbols. Readers check counts against this before allocating (spec §1.2); no valid file
/// fails it.
pub const MAX_SYMBOLS_PER_BYTE: u64 = 6000;

/// Refuses a count of range-coded symbols that `bytes` cannot hold.
fn check_symbols(r: &Reader<'_>, count: u64, bytes: usize, what: &str) -> Result<()> {
    if count > MAX_SYMBOLS_PER_BYTE.saturating_mul(bytes as u64 + 1) {
        return Err(r.error(format!(
            "{bytes} range-coded bytes cannot hold {count} {what}"
        )));
    }
    Ok(())
}

/// Residual prediction and contexts (spec §4.8). Each value is coded as
/// `x = y − pred` with `y = q − base`, `base` the previous column's integer in frames mode
/// (0 in the first column and in expressions mode) and `pred` (predictor 1) the rounded mean
/// of `y` over the vertex's neighbours decoded before it in this column. Its context combines
/// the neighbours' mean |y| (7 buckets), the magnitude of the previous axis's x and that of the
/// previous column's x at the same place.
struct ResidualCoder {
    spatial: bool,
    /// Distinct neighbours of each vertex that come before it in traversal order (CSR over
    /// `start`): the neighbours decoded before it in every column.
    start: Vec<usize>,
    adj: Vec<u32>,
    y: Vec<i64>,
    cur: Vec<i64>,
    prev_x: Vec<i64>,
    models: Vec<entropy::IntModel>,
}

/// Contexts of the RESI stream (spec §4.8): 3 previous-column × 7 activity × 4 previous-axis.
const RESI_CONTEXTS: usize = 84;

/// Most neighbours whose sums [`ResidualCoder::predict`] takes in i64: 511 · 2^53 · 2 + 511
/// is below 2^63.
const NARROW_DEGREE: usize = 511;

/// The activity bucket of k decoded neighbours whose |y| sum to `act` (spec §4.8).
fn activity(act: u128, k: u128) -> usize {
    match act {
        0 => 0,
        x if 2 * x <= k => 1,
        x if x <= k => 2,
        x if x <= 2 * k => 3,
        x if x <= 4 * k => 4,
        _ => 5,
    }
}

impl ResidualCoder {
    fn new(n: usize, triangles: &[[u32; 3]], order: &[u32], predictor: u8) -> Self {
        let (start, mut adj) = neighbour_lists(n, triangles);
        let mut pos = vec![0u32; n];
        for (k, &v) in order.iter().enumerate() {
            pos[v as usize] = k as u32;
        }
        // Each (sorted) list deduplicated and cut to the neighbours decoded before the vertex
        // (earlier in traversal order: the only ones a prediction reads), compacted in place.
        let mut out = 0usize;
        let mut compact = vec![0usize; n + 1];
        for v in 0..n {
            let (s0, s1) = (start[v], start[v + 1]);
            let mut prev = u32::MAX;
            for k in s0..s1 {
                let w = adj[k];
                if w != prev && pos[w as usize] < pos[v] {
                    adj[out] = w;
                    out += 1;
                }
                prev = w;
            }
            compact[v + 1] = out;
        }
        adj.truncate(out);
        ResidualCoder {
            spatial: predictor == 1,
            start: compact,
            adj,
            y: vec![0; 3 * n],
            cur: vec![0; 3 * n],
            prev_x: vec![0; 3 * n],
            models: entropy::models(RESI_CONTEXTS),
        }
    }

    /// The predictions of `y[v, 0..3]` and their activity buckets (one pass over the
    /// neighbours for the three axes). Every |y| is below 2^53, so with at most
    /// [`NARROW_DEGREE`] neighbours the sums fit in i64 (exact, and without i128's division,
    /// which tripled the residual's decoding time); busier vertices take the i128 path.
    #[inline]
    fn predict(&self, v: usize) -> ([i64; 3], [usize; 3]) {
        let nb = &self.adj[self.start[v]..self.start[v + 1]];
        if nb.len() > NARROW_DEGREE {
            return self.predict_wide(v);
        }
        let (mut s, mut act) = ([0i64; 3], [0u64; 3]);
        for &w in nb {
            let y = &self.y[3 * w as usize..3 * w as usize + 3];
            for a in 0..3 {
                s[a] += y[a];
                act[a] += y[a].unsigned_abs();
            }
        }
        let k = nb.len() as i64;
        let mut pred = [0i64; 3];
        let mut g = [6usize; 3];
        if k > 0 {
            for a in 0..3 {
                if self.spatial {
                    pred[a] = (2 * s[a] + k).div_euclid(2 * k);
                }
                g[a] = activity(u128::from(act[a]), k as u128);
            }
        }
        (pred, g)
    }

    fn predict_wide(&self, v: usize) -> ([i64; 3], [usize; 3]) {
        let (mut s, mut act) = ([0i128; 3], [0u128; 3]);
        let nb = &self.adj[self.start[v]..self.start[v + 1]];
        for &w in nb {
            let y = &self.y[3 * w as usize..3 * w as usize + 3];
            for a in 0..3 {
                s[a] += i128::from(y[a]);
                act[a] += u128::from(y[a].unsigned_abs());
            }
        }
        let k = nb.len() as i128;
        let mut pred = [0i64; 3];
        let mut g = [6usize; 3];
        if k > 0 {
            for a in 0..3 {
                // The mean of values below 2^53 in magnitude fits in i64.
                if self.spatial {
                    pred[a] = (2 * s[a] + k).div_euclid(2 * k) as i64;
                }
                g[a] = activity(act[a], k as u128);
            }
        }
        (pred, g)
    }

    /// The model of axis `a`'s x at `v`, given its activity bucket `g`.
    #[inline]
    fn context(&self, v: usize, a: usize, g: usize) -> usize {
        let mag = |x: i64| x.unsigned_abs().min(2) as usize;
        let sc = if a == 0 {
            3
        } else {
            mag(self.cur[3 * v + a - 1])
        };
        let tc = mag(self.prev_x[3 * v + a]);
        (tc * 7 + g) * 4 + sc
    }

    fn record(&mut self, i: usize, x: i64, y: i64) {
        self.cur[i] = x;
        self.y[i] = y;
    }

    fn next_column(&mut self) {
        std::mem::swap(&mut self.cur, &mut self.prev_x);
    }
}

/// Multi-parallelogram prediction of rest positions (spec §4.3). For vertex `v`, every
/// triangle (v, a, b) whose a and b are decoded, and every other triangle (a, b, c) on that
/// edge with c decoded and c ≠ v, gives the parallelogram `a + b − c`; the prediction is
/// their mean, rounded to nearest with halves toward +∞ (`floor((2·sum + k) / (2k))`). With
/// no parallelogram it is the traversal parent's position, and 0 for a root.
struct Parallelogram {
    start: Vec<usize>,
    tris: Vec<u32>,
}

impl Parallelogram {
    fn new(n: usize, triangles: &[[u32; 3]]) -> Self {
        let mut start = vec![0usize; n + 1];
        for t in triangles {
            for &v in t {
                start[v as usize + 1] += 1;
            }
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut tris = vec![0u32; start[n]];
        for (i, t) in triangles.iter().enumerate() {
            for &v in t {
                tris[fill[v as usize]] = i as u32;
                fill[v as usize] += 1;
            }
        }
        Parallelogram { start, tris }
    }

    fn predict(
        &self,
        triangles: &[[u32; 3]],
        parent: &[u32],
        decoded: &[bool],
        q: &[i64],
        v: u32,
    ) -> [i64; 3] {
        let mut sum = [0i128; 3];
        let mut k = 0i128;
        let vi = v as usize;
        for &t in &self.tris[self.start[vi]..self.start[vi + 1]] {
            let tri = triangles[t as usize];
            let r = tri.iter().position(|&x| x == v).unwrap_or(0);
            let (a, b) = (tri[(r + 1) % 3], tri[(r + 2) % 3]);
            if !(decoded[a as usize] && decoded[b as usize]) {
                continue;
            }
            let ai = a as usize;
            for &u in &self.tris[self.start[ai]..self.start[ai + 1]] {
                if u == t {
                    continue;
                }
                let o = triangles[u as usize];
                if !o.contains(&b) {
                    continue;
                }
                let c = o.iter().copied().find(|&x| x != a && x != b).unwrap_or(v);
                if c == v || !decoded[c as usize] {
                    continue;
                }
                for x in 0..3 {
                    sum[x] += i128::from(q[3 * ai + x]) + i128::from(q[3 * b as usize + x])
                        - i128::from(q[3 * c as usize + x]);
                }
                k += 1;
            }
        }
        if k == 0 {
            return [0, 1, 2].map(|x| parent_value(parent, v, |u| q[3 * u + x]));
        }
        sum.map(|s| (2 * s + k).div_euclid(2 * k) as i64)
    }
}

/// The prediction of vertex `v`'s value: its traversal parent's, or 0 for a root.
fn parent_value(parent: &[u32], v: u32, value: impl Fn(usize) -> i64) -> i64 {
    match parent[v as usize] {
        u32::MAX => 0,
        p => value(p as usize),
    }
}

/// For every vertex, the other two vertices of each triangle containing it, sorted by index
/// (duplicates kept), as CSR: vertex v's list is `nb[start[v]..start[v + 1]]`.
fn neighbour_lists(n: usize, triangles: &[[u32; 3]]) -> (Vec<usize>, Vec<u32>) {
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

/// The vertex order used for prediction (spec §4.3) and each vertex's parent in it:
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

    /// A fan: vertex `k` (last in traversal order) shares a triangle with each of the `k`
    /// rim vertices before it.
    fn fan(k: u32) -> (Vec<[u32; 3]>, Vec<u32>) {
        let tris = (0..k).map(|i| [i, (i + 1) % k, k]).collect();
        let order = (0..=k).collect();
        (tris, order)
    }

    #[test]
    fn residual_prediction_is_the_exact_rounded_mean_on_both_paths() {
        for k in [7u32, 600] {
            let (tris, order) = fan(k);
            let n = k as usize + 1;
            let mut rc = ResidualCoder::new(n, &tris, &order, 1);
            assert_eq!(
                rc.start[n] - rc.start[n - 1],
                k as usize,
                "all rim vertices earlier"
            );
            // Values near the format's bound: the sums need more than 64 bits on the fan of 600.
            let big = (1i64 << 53) - 1;
            for w in 0..k as usize {
                let sign = if w % 3 == 0 { -1 } else { 1 };
                rc.y[3 * w] = sign * (big - w as i64);
                rc.y[3 * w + 1] = (w as i64 % 5) - 2;
                rc.y[3 * w + 2] = 0;
            }
            let (pred, g) = rc.predict(n - 1);
            let (wide, gw) = rc.predict_wide(n - 1);
            assert_eq!((pred, g), (wide, gw));
            // Against the definition, in i128 written out here.
            for a in 0..3 {
                let ys: Vec<i128> = (0..k as usize)
                    .map(|w| i128::from(rc.y[3 * w + a]))
                    .collect();
                let s: i128 = ys.iter().sum();
                let kk = i128::from(k);
                let mean = (2 * s + kk).div_euclid(2 * kk);
                assert_eq!(i128::from(pred[a]), mean, "axis {a}");
            }
            assert_eq!(g[2], 0, "no activity where every neighbour is 0");
        }
    }
}
