//! `HEAD` (spec/FORMAT.md §4.1): modes, counts (varints) and energy weights. Every
//! other section is read against the [`Head`] it yields, and the memory an open will
//! allocate is charged against the [`Limits`] here, before any of it.

use super::{BasisKind, FileModel, Interpolation, Mode, sec};
use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::format::mesh;
use crate::limits::Limits;
use crate::quant::{Reader, put_varint};

/// The longest `HEAD` payload: four code bytes, seven counts of at most five varint bytes
/// (each below 2³²), four `f64`.
const HEAD_MAX: usize = 4 + 7 * 5 + 32;

/// What `HEAD` says, validated.
#[derive(Debug, Clone, Copy)]
pub(super) struct Head {
    pub mode: Mode,
    pub basis_kind: BasisKind,
    pub mass: u8,
    pub interpolation: Interpolation,
    /// Output vertices (V).
    pub vertex_count: u32,
    /// Welded vertices (n).
    pub n: usize,
    pub tri_count: u32,
    /// Control points (m).
    pub m: usize,
    pub fixed_count: u32,
    pub target_count: u32,
    pub frame_count: u32,
    pub ks: f64,
    pub kb: f64,
    pub diagonal: f64,
    pub metres_per_unit: f64,
}

impl Head {
    /// Parameter columns C: frames in frames mode, targets in expressions mode.
    pub fn cols(&self) -> usize {
        match self.mode {
            Mode::Frames | Mode::Lattice => self.frame_count as usize,
            Mode::Expressions => self.target_count as usize,
        }
    }
}

pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut h = Vec::with_capacity(HEAD_MAX);
    h.push(match model.mode {
        Mode::Frames => 0,
        Mode::Expressions => 1,
        Mode::Lattice => 2,
    });
    h.push(match model.basis_kind {
        BasisKind::Implicit => 0,
        BasisKind::Stored => 1,
    });
    h.push(model.mass);
    h.push(match model.interpolation {
        Interpolation::Step => 0,
        Interpolation::Linear => 1,
    });
    for v in [
        model.vertex_count,
        model.welded_count() as u32,
        model.triangles.len() as u32,
        model.handles.len() as u32,
        model.fixed.len() as u32,
        model.target_count,
        model.frame_count,
    ] {
        put_varint(&mut h, u64::from(v));
    }
    for v in [model.ks, model.kb, model.diagonal, model.metres_per_unit] {
        h.extend_from_slice(&v.to_le_bytes());
    }
    sec(*b"HEAD", true, h, Compression::None)
}

/// Reads and validates `HEAD`, and checks its counts against the limits.
pub(super) fn read(hs: &SectionIn, limits: &Limits) -> Result<Head> {
    let mut r = Reader::new(&hs.payload, hs.offset, "HEAD");
    let mode = match r.u8()? {
        0 => Mode::Frames,
        1 => Mode::Expressions,
        2 => Mode::Lattice,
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
    let mut count = |what: &str| -> Result<u32> {
        let at = r.offset();
        let v = r.varint()?;
        u32::try_from(v).map_err(|_| {
            Error::format(
                at,
                K::InvalidValue,
                format!("HEAD: {what} = {v} is not below 2^32"),
            )
        })
    };
    let vertex_count = count("V")?;
    let welded = count("n")?;
    let tri_count = count("T")?;
    let m = count("m")?;
    let fixed_count = count("nF")?;
    let target_count = count("K")?;
    let frame_count = count("F")?;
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
    let bad = |msg: String| Error::format(hs.offset, K::InvalidValue, format!("HEAD: {msg}"));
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
    if mode == Mode::Lattice {
        // No basis: no control points, no fixed vertices, nothing stored for one.
        if m != 0 || fixed_count != 0 || basis_kind != BasisKind::Implicit {
            return Err(bad(format!(
                "lattice mode with {m} control points, {fixed_count} fixed vertices or a stored basis"
            )));
        }
    } else if m == 0 || m > welded {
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
        Mode::Frames | Mode::Lattice if target_count != 0 => {
            return Err(bad("frames or lattice mode with targets".into()));
        }
        Mode::Frames | Mode::Lattice if frame_count == 0 => {
            return Err(bad("frames or lattice mode without frames".into()));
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
    let head = Head {
        mode,
        basis_kind,
        mass,
        interpolation,
        vertex_count,
        n: welded as usize,
        tri_count,
        m: m as usize,
        fixed_count,
        target_count,
        frame_count,
        ks,
        kb,
        diagonal,
        metres_per_unit,
    };
    // Dense arrays the decoder will build from these counts.
    let (n, m, cols) = (head.n as u64, head.m as u64, head.cols() as u64);
    let dense = n * m + n * 3 * cols.max(1);
    if dense > limits.max_dense_elements {
        return Err(Error::LimitExceeded {
            what: "dense decoder arrays (elements)",
            requested: dense,
            limit: limits.max_dense_elements,
        });
    }
    Ok(head)
}

/// One budget for everything an open allocates from the header's counts, charged before any
/// of it: the model's integer arrays (triangles, map, positions, roles, parameters, weights,
/// residual, stored basis), the decoder's f64 arrays (rest, targets or basis, the
/// reconstruction buffers) and the solver's operator (about 40 non-zeros a row for the
/// bi-Laplacian, index and value).
pub(super) fn charge_memory(h: &Head, has_residual: bool, limits: &Limits) -> Result<()> {
    let (nu, mu, cu) = (h.n as u64, h.m as u64, h.cols() as u64);
    let (fc, tc) = (u64::from(h.frame_count), u64::from(h.target_count));
    let tri = u64::from(h.tri_count);
    let budget = [
        12 * tri,
        5 * u64::from(h.vertex_count),
        (24 + 8 + 24 + 24) * nu,
        24 * cu * mu,
        8 * fc * tc,
        24 * cu * nu,
        if h.basis_kind == BasisKind::Stored {
            16 * nu * mu
        } else {
            0
        },
        8 * nu * mu.max(3 * tc).min(nu * mu),
        24 * nu * tc,
        40 * 16 * nu,
        mesh::BYTES_PER_VERTEX * nu,
        // REST's prediction order: neighbour lists (6 entries a triangle), counts, flags,
        // parents, the order, and its heap (one 8-byte entry per list entry and per root);
        // its coder's |x| of every value (24 bytes a vertex).
        24 * tri + 48 * tri + 48 * nu,
        // REST's mirror (order kinds 2 and 3): sorted neighbour lists and their starts, a
        // partner and a candidate stamp a vertex.
        24 * tri + 16 * nu,
        // REST's copies (order kinds 4–7): a vertex's component, the components' members
        // and starts, the copy it is a partner of and whether it has a partner, and the
        // components' union-find while they are found.
        32 * nu,
        // CTRL's roles (kind 1): neighbour lists and a role a vertex.
        24 * tri + 9 * nu,
        // RESI's coder: two sets of neighbour lists, positions and three columns of
        // integers.
        if has_residual { 48 * tri + 48 * nu } else { 0 },
        // Frames mode: PARM's and RESI's column references, and RESI's every column kept
        // for the columns that reference it (spec §4.8).
        if h.mode == Mode::Frames {
            8 * cu + if has_residual { 24 * cu * nu } else { 0 }
        } else {
            0
        },
        // Expressions mode: PARM's mirror, a column's mirrored reference, whether it is
        // symmetric (scheme 4) and a control point's partner (spec §4.6); TRAK's scheme 2,
        // a target's partner and its value in the current key (§4.7).
        if h.mode == Mode::Expressions {
            5 * cu + 4 * mu + 24 * tc
        } else {
            0
        },
        // PARM's scheme 3 (spec §4.6): the triangles around each vertex and their starts
        // (12 a triangle, 8 a vertex), a vertex's control point, whether it is decoded and
        // its values in the current column (4 + 1 + 24 a vertex; 37 in all, rounded up).
        if h.mode == Mode::Lattice {
            0
        } else {
            12 * tri + 40 * nu
        },
        // Lattice mode: LATT's integers are counted above (as a residual's); its coder, the
        // lattices and the decoder's f64 displacements of every frame besides.
        if h.mode == Mode::Lattice {
            48 * tri + 48 * nu + 24 * fc + 24 * cu * nu
        } else {
            0
        },
        // The range coders' integer models: TRAK's one a target and the other sections'
        // fixed sets (MESH 191, REST 151, PARM at most 411 (scheme 4's), RESI 156, TRAK 25,
        // CTRL's 48 bits; fewer than 1,000 in all; the mixers' weights are a few hundred
        // bytes).
        (tc + 1000) * std::mem::size_of::<crate::entropy::IntModel>() as u64,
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
    Ok(())
}
