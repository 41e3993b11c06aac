//! `PARM` (spec/FORMAT.md §4.6): the control-point parameters of every column, range coded
//! with a temporal predictor in frames mode (the previous frame, its extrapolation, or each
//! frame's reference from the section's list) and a spatial one (the nearest earlier control
//! point on the rest grid, and in context scheme 3 the parallelograms of the control points
//! decoded around it on the mesh) in both modes.

use super::rest::{Guess, Parallelogram};
use super::{
    FileModel, MirrorPlane, Mode, Quantised, bitlen, check_symbols, closer_to_previous,
    nontrivial_references, read_list, read_references, sec, write_list, write_references,
};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut o = Vec::new();
    o.extend_from_slice(&model.params.step.to_le_bytes());
    let per = 3 * model.handles.len();
    let q = &model.params.q;
    let parent = parents(&model.handles, &model.positions.q);
    let refs = match model.mode {
        Mode::Frames => nontrivial_references(&model.references, model.columns()),
        _ => None,
    };
    let mirror = match (model.mode, model.mirror) {
        (Mode::Expressions, Some(plane)) => {
            mirrored_columns(&model.handles, &model.positions.q, q, plane)
        }
        _ => None,
    };
    let mirrors = mirror
        .as_ref()
        .is_some_and(|mi| mi.refs.iter().any(|&r| r != UNLISTED));
    // A stream with its reference list or mirror in front where it reads one (so the sizes
    // compared below include them).
    let mesh = Mesh::new(model.welded_count(), &model.triangles, &model.handles);
    // Scheme 3 reads the mesh around each control point, which pays only where the control
    // points are most of the moving vertices (a small mesh or a fine budget: every moving
    // vertex a control point); elsewhere it is not coded. Scheme 4 reads the mirror's
    // partners too, in the columns that are their own mirror image.
    let pays = mesh.pays();
    // Each predictor's `y` is the same for every scheme: computed once a predictor, the
    // mirror's before the symmetric list that reads it.
    let mirror_ys = mirror
        .as_ref()
        .map(|mi| predicted(MIRROR, q, per, &[], Some(mi)));
    let symmetric = match (&mirror, &mirror_ys) {
        (Some(mi), Some(ys)) if pays => symmetric_columns(&mesh, mi, &parent, ys, per),
        _ => Vec::new(),
    };
    let code = |order: u8, context: u8, ys: &[i64]| {
        let mut out = Vec::new();
        if order == REFERENCES {
            write_references(&mut out, refs.unwrap_or(&[]));
        }
        if let (MIRROR, Some(mi)) = (order, &mirror) {
            mi.write(&mut out);
        }
        if context == SYMMETRIC {
            write_symmetric(&mut out, &symmetric);
        }
        let mut enc = entropy::Encoder::new();
        let mut mo = Models::new(context);
        let mut xs = Vec::with_capacity(q.len());
        let mut state = (context >= MESH).then(|| {
            let partners = mirror.as_ref().filter(|_| context == SYMMETRIC);
            mesh.stream(partners.map(|mi| Symmetric::new(mi, &symmetric)))
        });
        for (i, &y) in ys.iter().enumerate() {
            let (pred, ctx) = match &mut state {
                Some(state) => state.spatial(&parent, ys, &xs, i, per),
                None => spatial(&parent, ys, &xs, i, per),
            };
            mo.encode(&mut enc, context, ctx, y - pred);
            if let Some(state) = &mut state {
                state.decoded(i, per, y);
            }
            xs.push(y - pred);
        }
        out.extend_from_slice(&enc.finish());
        out
    };
    let schemes = if pays { MESH + 1 } else { MESH };
    // Every predictor and context the mode allows is tried and the smallest stream kept.
    // Frames mode, temporal: samba saves 18 % with linear extrapolation, horse-gallop is 1 %
    // better with the previous frame. Context: faces' targets are local (a control point's
    // value is as large as its neighbour's: ICT-FaceKit 10.9 → 8.9 kB at 0.1 %), whole-body
    // poses and caches are not (three.js Horse 3.2 kB against 3.5 kB with the other).
    // Expressions mode: the temporal predictors too where the targets differ less from the
    // previous target than from zero (frames of one motion as targets: three.js Horse at
    // 0.03 % 7.4 → 5.9 kB), not for a face's blendshapes.
    // Frames mode with column references (a motion that repeats: horse-gallop's 48 frames
    // are its first 24 twice, to 0.0043 % of the diagonal) tries them as well.
    // Expressions mode with a mirror (a face's left and right targets) tries it as well,
    // in every scheme where it lists a target, and in scheme 4 where that lists one.
    let mirrored = mirrors || !symmetric.is_empty();
    let orders: &[u8] = match model.mode {
        Mode::Expressions if closer_to_previous(q, per) && mirrored => &[0, 1, 2, MIRROR],
        Mode::Expressions if closer_to_previous(q, per) => &[0, 1, 2],
        Mode::Expressions if mirrored => &[0, MIRROR],
        Mode::Expressions => &[0],
        Mode::Frames if refs.is_some() => &[1, 2, 3],
        Mode::Frames | Mode::Lattice => &[1, 2],
    };
    let mut best: Option<(u8, u8, Vec<u8>)> = None;
    for &order in orders {
        let own;
        let ys = match (order, &mirror_ys) {
            (MIRROR, Some(ys)) => ys,
            _ => {
                own = predicted(order, q, per, refs.unwrap_or(&[]), None);
                &own
            }
        };
        let contexts: Vec<u8> = match order {
            MIRROR => (0..schemes)
                .filter(|_| mirrors)
                .chain((!symmetric.is_empty()).then_some(SYMMETRIC))
                .collect(),
            _ => (0..schemes).collect(),
        };
        for context in contexts {
            let s = code(order, context, ys);
            if best.as_ref().is_none_or(|b| s.len() < b.2.len()) {
                best = Some((order, context, s));
            }
        }
    }
    let (predictor, context, stream) = best.expect("every mode has a predictor");
    o.push(predictor);
    o.push(context);
    o.extend_from_slice(&stream);
    sec(*b"PARM", true, o, Compression::None)
}

/// PARM's predictor that reads each column's reference column (spec §4.6, frames mode).
const REFERENCES: u8 = 3;

/// PARM's predictor that reads a mirrored earlier column (spec §4.6, expressions mode).
const MIRROR: u8 = 4;

/// A column without a mirrored reference (no temporal prediction).
const UNLISTED: u32 = u32::MAX;

/// The bound on a mirror's plane (spec §4.6): |t| below 2^53, so `t − r` of any rest
/// integer (|r| < 2^52) stays below 2^54 and its square in an i128.
const PLANE_LIMIT: i64 = 1 << 53;

/// A mirror (spec §4.6, predictor 4): the rest grid's reflection `r_axis ↦ plane − r_axis`,
/// the earlier column each listed column mirrors, and each control point's partner, the
/// control point nearest to its reflection. A face's left and right targets (ARKit's `_L`
/// and `_R`) are each other's reflection, so one predicts the other.
struct Mirror {
    axis: usize,
    plane: i64,
    /// Each column's mirrored reference, [`UNLISTED`] for none.
    refs: Vec<u32>,
    partner: Vec<u32>,
}

impl Mirror {
    /// The temporal prediction of value `i` (`per = 3m` values a column): the partner's
    /// value in the column's reference, negated on the mirror's axis; 0 in an unlisted
    /// column.
    fn prediction(&self, q: &[i64], i: usize, per: usize) -> i64 {
        match self.refs.get(i / per) {
            Some(&r) if r != UNLISTED => self.reflected(q, r as usize * per, i % per),
            _ => 0,
        }
    }

    /// Value `j` (`3k + a`) of the column starting at `q[from]`, reflected: the partner's
    /// value there, negated on the mirror's axis.
    fn reflected(&self, q: &[i64], from: usize, j: usize) -> i64 {
        let (k, a) = (j / 3, j % 3);
        let v = q[from + 3 * self.partner[k] as usize + a];
        // Every stored |q| < 2^52: the negation cannot overflow.
        if a == self.axis { -v } else { v }
    }

    /// The axis byte, the plane (svarint) and the list (spec §4.6).
    fn write(&self, o: &mut Vec<u8>) {
        o.push(self.axis as u8);
        crate::quant::put_svarint(o, self.plane);
        let entries: Vec<(usize, usize)> = self
            .refs
            .iter()
            .enumerate()
            .filter(|&(_, &r)| r != UNLISTED)
            .map(|(c, &r)| (c, r as usize))
            .collect();
        write_list(o, &entries, 1);
    }

    /// Reads the mirror block of `cols` columns: the axis MUST be 0, 1 or 2, |plane| below
    /// 2^53, and the list as §4.6's with each reference any earlier column.
    fn read(r: &mut Reader<'_>, cols: usize, handles: &[u32], rest: &[i64]) -> Result<Mirror> {
        let axis = r.u8()?;
        if axis > 2 {
            return Err(r.error(format!("mirror axis {axis} is not 0, 1 or 2")));
        }
        let plane = r.svarint()?;
        if plane.unsigned_abs() >= PLANE_LIMIT as u64 {
            return Err(r.error(format!("mirror plane {plane} is 2^53 or more from 0")));
        }
        let mut refs = vec![UNLISTED; cols];
        for (c, to) in read_list(r, cols, 1)? {
            refs[c] = to as u32;
        }
        let axis = usize::from(axis);
        let partner = partners(&points(handles, rest), axis, plane);
        Ok(Mirror {
            axis,
            plane,
            refs,
            partner,
        })
    }
}

/// The control points' rest integers.
fn points(handles: &[u32], rest: &[i64]) -> Vec<[i64; 3]> {
    handles
        .iter()
        .map(|&h| std::array::from_fn(|a| rest[3 * h as usize + a]))
        .collect()
}

/// Each point's partner (spec §4.6): the point (itself included) nearest to its reflection
/// `plane − r` on `axis`, the smallest summed squared difference in exact integers, ties to
/// the smallest index. O(m²), as the parents are.
fn partners(points: &[[i64; 3]], axis: usize, plane: i64) -> Vec<u32> {
    points
        .iter()
        .map(|p| nearest(points, reflect(p, axis, plane)).0 as u32)
        .collect()
}

/// `p` reflected by the plane: `plane − p[axis]` on the axis (exact: |plane| < 2^53 and
/// |p| < 2^52).
fn reflect(p: &[i64; 3], axis: usize, plane: i64) -> [i128; 3] {
    std::array::from_fn(|a| {
        if a == axis {
            i128::from(plane) - i128::from(p[a])
        } else {
            i128::from(p[a])
        }
    })
}

/// The index of the point of `points` nearest to `x` (the first on a tie) and its squared
/// distance.
fn nearest(points: &[[i64; 3]], x: [i128; 3]) -> (usize, i128) {
    let mut best = (0, i128::MAX);
    for (j, o) in points.iter().enumerate() {
        let d: i128 = (0..3).map(|a| (x[a] - i128::from(o[a])).pow(2)).sum();
        if d < best.1 {
            best = (j, d);
        }
    }
    best
}

/// The reference encoder's list (spec §8): with the mirror `(axis, plane)`, for each column
/// the earlier column (of the 64 before it) whose reflection predicts it best, listed where
/// that leaves under half of the column's energy (possibly none: scheme 4 reads the
/// partners alone). `None` where the mirror cannot be coded.
fn mirrored_columns(
    handles: &[u32],
    rest: &[i64],
    q: &[i64],
    (axis, plane): MirrorPlane,
) -> Option<Mirror> {
    let m = handles.len();
    let per = 3 * m;
    let cols = q.len().checked_div(per)?;
    if cols == 0 || axis > 2 || plane.unsigned_abs() >= PLANE_LIMIT as u64 {
        return None;
    }
    let axis = usize::from(axis);
    let mut mirror = Mirror {
        axis,
        plane,
        refs: Vec::new(),
        partner: partners(&points(handles, rest), axis, plane),
    };
    // Every column reflected once, where each is compared with up to 64 later ones.
    let reflected: Vec<i64> = (0..cols * per)
        .map(|i| mirror.reflected(q, i / per * per, i % per))
        .collect();
    let energy = |c: usize, reference: Option<usize>| -> f64 {
        (0..per)
            .map(|i| {
                let p = reference.map_or(0, |r| reflected[r * per + i]);
                ((q[c * per + i] - p) as f64).powi(2)
            })
            .sum()
    };
    // Half, as frames mode's references (§8).
    const NEARER: f64 = 2.0;
    // A target's mirror image lies among the few before it (ARKit's and ICT-FaceKit's `_L`
    // just before its `_R`): the window bounds the search at 64 · columns · 3m.
    const WINDOW: usize = 64;
    let mut refs = vec![UNLISTED; cols];
    for (c, r) in refs.iter_mut().enumerate().skip(1) {
        let plain = energy(c, None);
        let (j, e) = (c.saturating_sub(WINDOW)..c)
            .map(|j| (j, energy(c, Some(j))))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if NEARER * e < plain {
            *r = j as u32;
        }
    }
    mirror.refs = refs;
    Some(mirror)
}

/// Reads `PARM`: `cols × m × 3` integers, `handles` being the `m` control points and `rest`
/// the rest grid's integers (welded × 3, the numbering `handles` use), and the section's
/// column references (empty unless its predictor reads them).
pub(super) fn read(
    ps: &SectionIn,
    mode: Mode,
    cols: usize,
    handles: &[u32],
    rest: &[i64],
    triangles: &[[u32; 3]],
) -> Result<(Quantised, Vec<u32>, Option<MirrorPlane>)> {
    let mut r = Reader::new(&ps.payload, ps.offset, "PARM");
    let m = handles.len();
    let count = cols * m * 3;
    let step = r.f64()?;
    if !(step > 0.0) {
        return Err(r.error("parameter step must be positive"));
    }
    let predictor = r.u8()?;
    match (mode, predictor) {
        (Mode::Expressions, 0..=2 | MIRROR) | (Mode::Frames, 1..=REFERENCES) => {}
        _ => {
            return Err(r.error(format!(
                "predictor {predictor} is not valid in {mode:?} mode"
            )));
        }
    }
    let context = r.u8()?;
    if context >= SCHEMES {
        return Err(r.error(format!("unknown context scheme {context}")));
    }
    if context == SYMMETRIC && predictor != MIRROR {
        return Err(r.error(format!(
            "context scheme 4 reads the mirror's partners: predictor {predictor} has none"
        )));
    }
    let refs = if predictor == REFERENCES {
        read_references(&mut r, cols)?
    } else {
        Vec::new()
    };
    let mirror = if predictor == MIRROR {
        Some(Mirror::read(&mut r, cols, handles, rest)?)
    } else {
        None
    };
    let symmetric = if context == SYMMETRIC {
        read_symmetric(&mut r, cols)?
    } else {
        Vec::new()
    };
    check_symbols(&r, count as u64, r.remaining(), "parameter values")?;
    let parent = parents(handles, rest);
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut mo = Models::new(context);
    let mut pq = Vec::with_capacity(count);
    let mut ys = Vec::with_capacity(count);
    let mut xs = Vec::with_capacity(count);
    let mesh = (context >= MESH).then(|| Mesh::new(rest.len() / 3, triangles, handles));
    let partners = mirror.as_ref().filter(|_| context == SYMMETRIC);
    let mut mesh = mesh
        .as_ref()
        .map(|mesh| mesh.stream(partners.map(|mi| Symmetric::new(mi, &symmetric))));
    for i in 0..count {
        let (pred, ctx) = match &mut mesh {
            Some(mesh) => mesh.spatial(&parent, &ys, &xs, i, 3 * m),
            None => spatial(&parent, &ys, &xs, i, 3 * m),
        };
        let x = mo.decode(&mut d, context, ctx)?;
        let range = || r.fail(K::IntegerRange, "parameter integer out of range");
        // |x| < 2^52 and every earlier |y| < 2^54, so the sums cannot overflow; the checks
        // keep that true by construction rather than by argument.
        let y = pred.checked_add(x).ok_or_else(range)?;
        let t = match &mirror {
            Some(mi) => mi.prediction(&pq, i, 3 * m),
            None => temporal(predictor, &pq, i, 3 * m, &refs),
        };
        let v = t
            .checked_add(y)
            .filter(|v: &i64| v.unsigned_abs() < 1 << 52)
            .ok_or_else(range)?;
        if let Some(mesh) = &mut mesh {
            mesh.decoded(i, 3 * m, y);
        }
        xs.push(x);
        ys.push(y);
        pq.push(v);
    }
    d.end()?;
    let plane = mirror.map(|mi| (mi.axis as u8, mi.plane));
    Ok((Quantised { step, q: pq }, refs, plane))
}

/// Context schemes of PARM (spec §4.6): 0 and 1 code each value in one model, 2 mixes
/// the two with a third by the control point's earlier axes, 3 predicts and models each
/// value from the mesh around its control point as well, 4 from the mirror image of that
/// mesh too in the columns it lists.
const SCHEMES: u8 = 5;

/// The context scheme that reads the mesh (spec §4.6).
const MESH: u8 = 3;

/// Scheme 3 with the mirror's partners (spec §4.6): a listed column is its own mirror
/// image.
const SYMMETRIC: u8 = 4;

/// PARM's models (spec §4.6): scheme 0's `3·a + t` (t < 3), scheme 1's `3·g + a`
/// (g ≤ 7), and scheme 2's `9·a + f` (f ≤ 8) and third set, by the control point's axes
/// coded before this one in the column (15), with the weights that mix scheme 2's three.
struct Models {
    temporal: Vec<entropy::IntModel>,
    fine: Vec<entropy::IntModel>,
    parent: Vec<entropy::IntModel>,
    axes: Vec<entropy::IntModel>,
    weights: entropy::Weights<3>,
    /// Scheme 3's `M` (the parent's octave by the parallelograms' disagreement with it;
    /// in scheme 4, 168 more for the values their mirror image predicts) and `N` (the mesh
    /// neighbours' activity).
    spread: Vec<entropy::IntModel>,
    around: Vec<entropy::IntModel>,
}

impl Models {
    /// The models scheme `scheme` reads, fresh; the others' sets are left empty (a stream
    /// has one scheme, and the writer starts up to sixteen streams).
    fn new(scheme: u8) -> Self {
        let set = |used: bool, count: usize| {
            if used {
                entropy::models(count)
            } else {
                Vec::new()
            }
        };
        Models {
            temporal: set(scheme == 0, 9),
            fine: set(scheme == 2, 27),
            parent: set(scheme == 1 || scheme == 2, 24),
            axes: set(scheme >= 2, 15),
            weights: entropy::Weights::default(),
            spread: match scheme {
                MESH => entropy::models(192),
                SYMMETRIC => entropy::models(MIRRORED_MODELS + 168),
                _ => Vec::new(),
            },
            around: set(scheme >= MESH, 36),
        }
    }

    fn encode(&mut self, enc: &mut entropy::Encoder, scheme: u8, c: Contexts, x: i64) {
        match scheme {
            0 => enc.int(&mut self.temporal[c.t], x),
            1 => enc.int(&mut self.parent[c.g], x),
            MESH | SYMMETRIC => enc.int_mixed(
                &mut [
                    &mut self.spread[c.s],
                    &mut self.around[c.n],
                    &mut self.axes[c.j],
                ],
                &mut self.weights,
                x,
            ),
            _ => enc.int_mixed(
                &mut [
                    &mut self.parent[c.g],
                    &mut self.fine[c.f],
                    &mut self.axes[c.j],
                ],
                &mut self.weights,
                x,
            ),
        }
    }

    fn decode(&mut self, d: &mut entropy::Decoder, scheme: u8, c: Contexts) -> Result<i64> {
        match scheme {
            0 => d.int(&mut self.temporal[c.t]),
            1 => d.int(&mut self.parent[c.g]),
            MESH | SYMMETRIC => d.int_mixed(
                &mut [
                    &mut self.spread[c.s],
                    &mut self.around[c.n],
                    &mut self.axes[c.j],
                ],
                &mut self.weights,
            ),
            _ => d.int_mixed(
                &mut [
                    &mut self.parent[c.g],
                    &mut self.fine[c.f],
                    &mut self.axes[c.j],
                ],
                &mut self.weights,
            ),
        }
    }
}

/// The model indices of one value (spec §4.6): `t` in scheme 0's set, `g` in scheme 1's,
/// `f` and `j` in scheme 2's others, `s` and `n` in scheme 3's (0 in the other schemes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Contexts {
    t: usize,
    g: usize,
    j: usize,
    f: usize,
    s: usize,
    n: usize,
}

/// "No parent": control point 0.
const ROOT: u32 = u32::MAX;

/// Each control point's parent (spec §4.6): the earlier control point (in CTRL's order)
/// nearest to it on the rest grid, ties to the earliest; [`ROOT`] for the first. Exact in
/// integers, so every decoder finds the same parents. O(m²), below the basis' O(n·m).
fn parents(handles: &[u32], rest: &[i64]) -> Vec<u32> {
    let at = |k: usize| -> [i128; 3] {
        let h = handles[k] as usize;
        std::array::from_fn(|a| i128::from(rest[3 * h + a]))
    };
    let points: Vec<[i128; 3]> = (0..handles.len()).map(at).collect();
    let mut out = Vec::with_capacity(points.len());
    for (k, p) in points.iter().enumerate() {
        let mut best: Option<(i128, usize)> = None;
        for (j, o) in points[..k].iter().enumerate() {
            let d: i128 = (0..3).map(|a| (p[a] - o[a]) * (p[a] - o[a])).sum();
            if best.is_none_or(|(b, _)| d < b) {
                best = Some((d, j));
            }
        }
        out.push(best.map_or(ROOT, |(_, j)| j as u32));
    }
    out
}

/// The temporal prediction of value `i` (spec §4.6), with `per = 3m` values a column:
/// predictor 0 predicts 0; 1 the same control point and axis one column back; 2 the linear
/// extrapolation `2·q[i − per] − q[i − 2·per]` (predictor 1 in the second column); 3 the
/// same control point and axis in the column's reference `refs[c]`; every predictor gives 0
/// in the first column.
fn temporal(order: u8, q: &[i64], i: usize, per: usize, refs: &[u32]) -> i64 {
    match order {
        REFERENCES if i >= per => q[refs[i / per] as usize * per + i % per],
        2 if i >= 2 * per => 2i64
            .saturating_mul(q[i - per])
            .saturating_sub(q[i - 2 * per]),
        1 | 2 if i >= per => q[i - per],
        _ => 0,
    }
}

/// The spatial prediction and models of value `i` (spec §4.6): the parent's temporal
/// difference `y` (0 at the root), scheme 0's model `3·a + min(|x[i − per]|, 2)` (0 in the
/// first column), scheme 1's `3·g + a`, g the bit length of the parent's `|y|` capped at 6,
/// 7 at the root, scheme 2's `9·a + ` the bit length of `|x[i − per]|` capped at 7 (8 in the
/// first column), and its third, 0 for a = 0, else `1 + 7·(a − 1) + ` the bit length
/// of the control point's earlier axes' summed |x| in this column, capped at 6. `ys` and
/// `xs` hold the earlier values' `y` and coded `x`.
fn spatial(parent: &[u32], ys: &[i64], xs: &[i64], i: usize, per: usize) -> (i64, Contexts) {
    let a = i % 3;
    let k = (i % per) / 3;
    let p = parent[k];
    let py = (p != ROOT).then(|| ys[i - 3 * (k - p as usize)]);
    let before = (i >= per).then(|| xs[i - per].unsigned_abs());
    let t = before.map_or(0, |x| x.min(2) as usize);
    // Scheme 2's temporal model reads the previous column's |x| in octaves: at fine budgets
    // most values are larger than scheme 0's cap of 2 (horse-gallop at 0.01 %: 5.8 bits a
    // value; 2.5 % off its PARM).
    let f = before.map_or(8, |x| bitlen(x, 7));
    let g = py.map_or(7, |y| bitlen(y.unsigned_abs(), 6));
    let j = if a == 0 {
        0
    } else {
        let sum: u64 = xs[i - a..i].iter().map(|x| x.unsigned_abs()).sum();
        1 + 7 * (a - 1) + bitlen(sum, 6)
    };
    (
        py.unwrap_or(0),
        Contexts {
            t: 3 * a + t,
            g: 3 * g + a,
            j,
            f: 9 * a + f,
            s: 0,
            n: 0,
        },
    )
}

/// Scheme 4's view of the mirror (spec §4.6): each control point's partner, the mirror's
/// axis, and the columns that are their own mirror image.
struct Symmetric<'a> {
    partner: &'a [u32],
    axis: usize,
    listed: &'a [bool],
}

impl<'a> Symmetric<'a> {
    fn new(mirror: &'a Mirror, listed: &'a [bool]) -> Self {
        Symmetric {
            partner: &mirror.partner,
            axis: mirror.axis,
            listed,
        }
    }
}

/// Each value's temporal difference `y = q − tpred` under predictor `order` (spec §4.6).
fn predicted(order: u8, q: &[i64], per: usize, refs: &[u32], mirror: Option<&Mirror>) -> Vec<i64> {
    (0..q.len())
        .map(|i| {
            let t = match (order, mirror) {
                (MIRROR, Some(mi)) => mi.prediction(q, i, per),
                _ => temporal(order, q, i, per, refs),
            };
            q[i] - t
        })
        .collect()
}

/// The reference encoder's symmetric columns (spec §8): of the values `ys` under the
/// mirror's predictor, the columns whose values scheme 4's prediction leaves at most `SYMMETRIC_GAIN` of scheme
/// 3's summed `log₂(1 + |x|)` (a face's jawOpen, cheekPuff, mouthFunnel: targets that are
/// their own mirror image). Empty where there is none.
fn symmetric_columns(
    mesh: &Mesh<'_>,
    mirror: &Mirror,
    parent: &[u32],
    ys: &[i64],
    per: usize,
) -> Vec<bool> {
    let cols = ys.len().checked_div(per).unwrap_or(0);
    let cost = |listed: &[bool]| {
        let mut state = mesh.stream(Some(Symmetric::new(mirror, listed)));
        let mut xs = Vec::with_capacity(ys.len());
        let mut sum = vec![0.0f64; cols];
        for (i, &y) in ys.iter().enumerate() {
            let x = y - state.spatial(parent, ys, &xs, i, per).0;
            state.decoded(i, per, y);
            sum[i / per] += (1.0 + x.unsigned_abs() as f64).log2();
            xs.push(x);
        }
        sum
    };
    let (plain, mirrored) = (cost(&vec![false; cols]), cost(&vec![true; cols]));
    let listed: Vec<bool> = (0..cols)
        .map(|c| mirrored[c] < SYMMETRIC_GAIN * plain[c])
        .collect();
    if listed.iter().any(|&l| l) {
        listed
    } else {
        Vec::new()
    }
}

/// Scheme 4's models of the values its mirror image predicts (spec §4.6) start after
/// scheme 3's 192 (s ≤ 6 there: 168 more).
const MIRRORED_MODELS: usize = 192;

/// A column is listed where scheme 4 leaves under this share of its `log₂(1 + |x|)`.
const SYMMETRIC_GAIN: f64 = 0.95;

/// Writes scheme 4's list (spec §4.6): the count E of listed columns, then for each, in
/// column order, the varint gap to the one before (`c_i − c_{i−1} − 1`, `c_{−1} = −1`).
fn write_symmetric(o: &mut Vec<u8>, listed: &[bool]) {
    let columns: Vec<usize> = (0..listed.len()).filter(|&c| listed[c]).collect();
    crate::quant::put_varint(o, columns.len() as u64);
    let mut next = 0;
    for c in columns {
        crate::quant::put_varint(o, (c - next) as u64);
        next = c + 1;
    }
}

/// Reads scheme 4's list of `cols` columns (spec §4.6): at most `cols` entries, each
/// column below `cols`.
fn read_symmetric(r: &mut Reader<'_>, cols: usize) -> Result<Vec<bool>> {
    let count = r.varint()?;
    if count > cols as u64 {
        return Err(r.error(format!("{count} symmetric columns for {cols} columns")));
    }
    let mut listed = vec![false; cols];
    let mut next = 0u64;
    for _ in 0..count {
        let c = r.varint()?.checked_add(next).filter(|&c| c < cols as u64);
        let Some(c) = c else {
            return Err(r.error(format!(
                "a symmetric column beyond the last of {cols} columns"
            )));
        };
        listed[c as usize] = true;
        next = c + 1;
    }
    Ok(listed)
}

/// The mesh as scheme 3 reads it (spec §4.6): each control point's vertex, its triangles
/// and neighbour list (§4.3). A face's targets and a cache's frames vary smoothly over the
/// surface, so where the control points are the mesh's vertices, the parallelograms of the
/// points decoded around one predict it beside its parent. Built once a section; each
/// stream reads it through its own [`MeshSpatial`].
struct Mesh<'a> {
    triangles: &'a [[u32; 3]],
    handles: &'a [u32],
    around: Parallelogram,
    /// Each vertex's control point, [`ROOT`] for none.
    point: Vec<u32>,
}

impl<'a> Mesh<'a> {
    fn new(n: usize, triangles: &'a [[u32; 3]], handles: &'a [u32]) -> Self {
        let mut point = vec![ROOT; n];
        for (k, &h) in handles.iter().enumerate() {
            point[h as usize] = k as u32;
        }
        Mesh {
            triangles,
            handles,
            around: Parallelogram::new(n, triangles),
            point,
        }
    }

    /// A stream's state over this mesh: nothing decoded yet; with `symmetric`, scheme 4's.
    fn stream<'b>(&'b self, symmetric: Option<Symmetric<'b>>) -> MeshSpatial<'b> {
        let n = self.point.len();
        MeshSpatial {
            mesh: self,
            symmetric,
            done: vec![false; n],
            values: vec![0; 3 * n],
            guess: None,
            image: None,
        }
    }

    /// Whether at least a quarter of the control points have a parallelogram of earlier
    /// ones: the encoder codes scheme 3 only then.
    fn pays(&self) -> bool {
        let mut state = self.stream(None);
        let mut with = 0usize;
        for &h in self.handles {
            with += usize::from(
                self.around
                    .parallelograms(self.triangles, &state.done, &state.values, h)
                    .is_some(),
            );
            state.done[h as usize] = true;
        }
        4 * with >= self.handles.len().max(1)
    }
}

/// One scheme-3 stream's view of its [`Mesh`]: the values of the current column's control
/// points decoded so far, at their vertices.
struct MeshSpatial<'a> {
    mesh: &'a Mesh<'a>,
    /// Scheme 4's partners and listed columns.
    symmetric: Option<Symmetric<'a>>,
    /// The control points of the current column decoded so far, by vertex.
    done: Vec<bool>,
    /// Their `y`, three a vertex.
    values: Vec<i64>,
    /// The current control point's parallelograms (computed at its first axis).
    guess: Option<Guess>,
    /// Scheme 4: the mean of their images, as [`Parallelogram::parallelograms_at`] gives it
    /// (computed at the first axis of a point the mirror image predicts).
    image: Option<Option<[i64; 3]>>,
}

impl MeshSpatial<'_> {
    /// Value `i`'s prediction and models (spec §4.6, scheme 3), `per = 3m` values a
    /// column: the parent's `y` and scheme 2's models as [`spatial`], then, where the
    /// control point has parallelograms, `⌊(3·y_parent + 5·mean)/8⌋` of the parent's and
    /// their mean; `s` by the parallelograms' disagreement with the parent (7 without), `n`
    /// by the neighbours' |x|.
    fn spatial(
        &mut self,
        parent: &[u32],
        ys: &[i64],
        xs: &[i64],
        i: usize,
        per: usize,
    ) -> (i64, Contexts) {
        let mesh = self.mesh;
        let (a, k) = (i % 3, (i % per) / 3);
        if i.is_multiple_of(per) {
            // A new column: none of its control points is decoded yet.
            for &h in mesh.handles {
                self.done[h as usize] = false;
            }
        }
        let v = mesh.handles[k];
        if a == 0 {
            self.guess = mesh
                .around
                .parallelograms(mesh.triangles, &self.done, &self.values, v);
        }
        let (py, mut c) = spatial(parent, ys, xs, i, per);
        let g = c.g / 3;
        let (pred, s) = match &self.guess {
            // Every |y| < 2^54, so the mean of parallelograms is below 3·2^54 and the
            // weighted sum below 2^59.
            Some(guess) => {
                let pg = guess.pred[a];
                // Five eighths of the parallelograms' mean (facecap's every moving vertex
                // at 0.01 %: 53,645 bytes against 53,721 with half, 54,120 with three
                // eighths, 53,653 with six).
                ((3 * py + 5 * pg).div_euclid(8), bitlen(py.abs_diff(pg), 6))
            }
            None => (py, 7),
        };
        // Scheme 4, a listed column whose control point's partner is decoded: the
        // partner's value less the prediction its mirror-image stencil gives it, reflected,
        // corrects this point's prediction (exact where the column is its own mirror image).
        // Its own models, 192 on (AnimatedMorphSphere at 0.01 %: 2,524 → 2,459 bytes,
        // facecap 52,013 → 51,835).
        let (pred, s, mirrored) = match self.mirrored(parent, i, per, (pred, py)) {
            Some((pred, s)) => (pred, s, MIRRORED_MODELS),
            None => (pred, s, 0),
        };
        let column = i - i % per;
        let (mut sum, mut count) = (0u128, 0u128);
        for w in mesh.around.neighbours(mesh.triangles, v) {
            if self.done[w as usize] {
                let j = mesh.point[w as usize] as usize;
                sum += u128::from(xs[column + 3 * j + a].unsigned_abs());
                count += 1;
            }
        }
        c.s = mirrored + 3 * (8 * s + g) + a;
        c.n = 12 * a + super::resi::bucket(sum, count);
        (pred, c)
    }

    /// Scheme 4's prediction and `s` of value `i` (spec §4.6) from scheme 3's prediction
    /// and the parent's `y` (`own`): in a listed column, where control point k's partner
    /// j and the image of its parent are decoded, `P + σ·(y[j] − P')` with σ −1 on the
    /// mirror's axis, `P'` the prediction at the images of k's stencil (its parent and
    /// parallelograms) and `P` scheme 3's, or both from the parents alone where an image of
    /// a parallelogram's vertex is not decoded; `None` elsewhere.
    fn mirrored(
        &mut self,
        parent: &[u32],
        i: usize,
        per: usize,
        (pred, py): (i64, i64),
    ) -> Option<(i64, usize)> {
        let sym = self.symmetric.as_ref()?;
        let (a, k) = (i % 3, (i % per) / 3);
        if !*sym.listed.get(i / per)? {
            return None;
        }
        let mesh = self.mesh;
        let image = |k: usize| mesh.handles[sym.partner[k] as usize] as usize;
        let (hj, p) = (image(k), parent[k]);
        if !self.done[hj] || p == ROOT || !self.done[image(p as usize)] {
            return None;
        }
        let u = self.values[3 * image(p as usize) + a];
        let at = |w: u32| image(mesh.point[w as usize] as usize) as u32;
        let v = mesh.handles[k];
        // Both stencils alike, so that a symmetric column is predicted exactly: k's
        // parallelograms and their images, or (no parallelogram, or an image not decoded:
        // facecap at 0.01 %, 52,212 → 52,013 bytes against scheme 3's prediction there)
        // the parents alone.
        // Whether a point is predicted so does not depend on the axis: the images are
        // found at its first one, and their values do not change before its last.
        if a == 0 {
            self.image =
                mesh.around
                    .parallelograms_at(mesh.triangles, &self.done, &self.values, v, at);
        }
        let (own, image) = match self.image {
            Some(Some(mean)) => (pred, (3 * u + 5 * mean[a]).div_euclid(8)),
            _ => (py, u),
        };
        let d = self.values[3 * hj + a] - image;
        let sign = if a == sym.axis { -1 } else { 1 };
        Some((own + sign * d, bitlen(d.unsigned_abs(), 6)))
    }

    /// Records value `i`'s `y` (`per = 3m` values a column); its control point counts as
    /// decoded once its last axis is.
    fn decoded(&mut self, i: usize, per: usize, y: i64) {
        let (a, k) = (i % 3, (i % per) / 3);
        let v = self.mesh.handles[k] as usize;
        self.values[3 * v + a] = y;
        if a == 2 {
            self.done[v] = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partners_are_the_nearest_to_each_reflection_ties_to_the_smallest() {
        // Reflection about x = 5 (plane 10): 2 ↔ 8, and points on the plane partner
        // themselves. [4,1,0] reflects to [6,1,0], as near to [5,1,0] as to [7,1,0]: the
        // smaller index (5) wins. [7,0,0] reflects to [3,0,0], 1 from [2,0,0] and 2 from
        // [4,1,0].
        let pts = [
            [2, 0, 0],
            [8, 0, 0],
            [5, 0, 0],
            [7, 0, 0],
            [4, 1, 0],
            [5, 1, 0],
            [7, 1, 0],
        ];
        assert_eq!(partners(&pts, 0, 10), [1, 0, 2, 0, 5, 5, 4]);
        assert_eq!(nearest(&pts, reflect(&pts[3], 0, 10)), (0, 1));
        // The other axes are kept: reflect about y = 0 (plane 0) maps y = 1 to −1.
        assert_eq!(reflect(&[4, 1, 0], 1, 0), [4, -1, 0]);
    }

    #[test]
    fn a_mirrors_prediction_reflects_its_partners_value_in_listed_columns_only() {
        // Two control points, partners of each other; column 1 mirrors column 0, column 2
        // is unlisted. Values (x, y, z) per point, per column.
        let mi = Mirror {
            axis: 0,
            plane: 0,
            refs: vec![UNLISTED, 0, UNLISTED],
            partner: vec![1, 0],
        };
        let q = [3, 4, 5, -6, 7, 8, 0, 0, 0, 0, 0, 0, 9, 9, 9, 9, 9, 9];
        let per = 6;
        let got: Vec<i64> = (0..q.len()).map(|i| mi.prediction(&q, i, per)).collect();
        assert_eq!(got, [0, 0, 0, 0, 0, 0, 6, 7, 8, -3, 4, 5, 0, 0, 0, 0, 0, 0]);
        // Written and read back: the same axis, plane and list.
        let mut o = Vec::new();
        mi.write(&mut o);
        let mut r = Reader::new(&o, 0, "PARM");
        let rest = [0, 0, 0, 0, 0, 0];
        let back = Mirror::read(&mut r, 3, &[0, 1], &rest).unwrap();
        assert_eq!(r.remaining(), 0);
        assert_eq!((back.axis, back.plane, back.refs), (0, 0, mi.refs.clone()));
    }

    #[test]
    fn parents_are_the_nearest_earlier_control_points_ties_to_the_earliest() {
        // Four control points on a line at x = 0, 10, 4, 7 (vertices 0..3), vertex order
        // 3, 0, 2, 1 as CTRL lists them: 7 has none, 0's nearest earlier is 7, 4's is 7
        // (3 against 4), 10's is 7 (3).
        let rest = [0, 0, 0, 10, 0, 0, 4, 0, 0, 7, 0, 0];
        assert_eq!(parents(&[3, 0, 2, 1], &rest), vec![ROOT, 0, 0, 0]);
        // A tie (x = 2 and x = 6 around 4) goes to the earlier of the two.
        let rest = [2, 0, 0, 6, 0, 0, 4, 0, 0];
        assert_eq!(parents(&[1, 0, 2], &rest), vec![ROOT, 0, 0]);
        assert_eq!(parents(&[0, 1, 2], &rest), vec![ROOT, 0, 0]);
        // Distances are squared in 128 bits: grid integers near 2^52 do not overflow.
        let big = (1i64 << 52) - 1;
        let rest = [-big, -big, -big, big, big, big, big - 1, big, big];
        assert_eq!(parents(&[0, 1, 2], &rest), vec![ROOT, 0, 1]);
    }

    #[test]
    fn the_spatial_prediction_reads_the_parents_temporal_difference() {
        // Two control points, parent of 1 is 0, two columns: the second column's y of
        // control point 1 is predicted by control point 0's y in the same column and axis.
        let parent = [ROOT, 0];
        let ys = [5, 6, 7, -1, -2, -3, 40, 50, 60];
        let xs = [0; 12];
        assert_eq!(spatial(&parent, &ys, &xs, 9, 6).0, 40);
        assert_eq!(spatial(&parent, &ys, &xs, 9, 6).1.t, 0);
        assert_eq!(spatial(&parent, &ys, &xs, 11, 6).0, 60);
        assert_eq!(spatial(&parent, &ys, &xs, 11, 6).1.t, 3 * 2);
        // Scheme 1: the parent's |y| = 60 has bit length 6.
        assert_eq!(spatial(&parent, &ys, &xs, 11, 6).1.g, 3 * 6 + 2);
        // Scheme 2's third model: the control point's earlier axes in this column, 5 then
        // 5 + 3 (bit lengths 3 and 4), after axis 0's own model 0.
        let xs = [0, 0, 0, 0, 0, 0, 0, 0, 0, 5, -3, 7];
        let ys12 = [0; 12];
        let js: Vec<usize> = (9..12)
            .map(|i| spatial(&parent, &ys12, &xs, i, 6).1.j)
            .collect();
        assert_eq!(js, [0, 1 + 3, 1 + 7 + 4]);
        // The root predicts 0, model 3·7 + a.
        assert_eq!(spatial(&parent, &ys, &xs, 7, 6).0, 0);
        assert_eq!(spatial(&parent, &ys, &xs, 7, 6).1.g, 21 + 1);
    }

    #[test]
    fn scheme_4_corrects_a_listed_columns_prediction_by_the_partners_mirror_image_stencil() {
        // A 3 × 2 strip, x = 0, 1, 2 and y = 0, 1, mirrored about x = 1 (plane 2): vertices
        // A0 B0 A1 B1 A2 B2 (0 … 5, the control points in that order), A0 ↔ A2, B0 ↔ B2,
        // and A1, B1 their own partners.
        let triangles = [[0, 2, 1], [2, 3, 1], [2, 4, 3], [4, 5, 3]];
        let handles = [0, 1, 2, 3, 4, 5];
        let rest = [0, 0, 0, 0, 1, 0, 1, 0, 0, 1, 1, 0, 2, 0, 0, 2, 1, 0];
        let parent = parents(&handles, &rest);
        // Ties go to the earlier point: B1's parent is B0 (not A1), B2's is B1 (not A2).
        assert_eq!(parent, [ROOT, 0, 0, 1, 2, 3]);
        let partner = partners(&points(&handles, &rest), 0, 2);
        assert_eq!(partner, [4, 5, 2, 3, 0, 1]);
        let mesh = Mesh::new(6, &triangles, &handles);
        let per = 18;
        // y of A0, B0, A1, B1, A2 on the three axes; B2 is left to predict.
        let ys = [3, 10, 0, -4, 20, 0, 1, 7, 0, 2, 5, 0, -6, 12, 0, 0, 0, 0];
        let predict = |listed: bool, upto: usize| {
            let listed = [listed];
            let sym = Symmetric {
                partner: &partner,
                axis: 0,
                listed: &listed,
            };
            let mut state = mesh.stream(Some(sym));
            let mut xs = Vec::new();
            let mut out = Vec::new();
            for i in 0..upto {
                let (pred, c) = state.spatial(&parent, &ys, &xs, i, per);
                out.push((pred, c.s));
                xs.push(ys[i] - pred);
                state.decoded(i, per, ys[i]);
            }
            out
        };
        let (listed, plain) = (predict(true, 17), predict(false, 17));
        // B2 (values 15 and 16): its parallelogram B1 + A2 − A1 and parent B1 give scheme
        // 3's P; their images B1 + A0 − A1 and B1 give P', and d = y[B0] − P'.
        // Axis 0 (the mirror's, σ = −1): P = ⌊(3·2 + 5·(2 − 6 − 1))/8⌋ = −3,
        // P' = ⌊(3·2 + 5·(2 + 3 − 1))/8⌋ = 3, d = −4 − 3 = −7: 4, s = bitlen(7) = 3.
        // Axis 1 (σ = 1): P = ⌊(15 + 5·10)/8⌋ = 8, P' = ⌊(15 + 5·8)/8⌋ = 6, d = 14: 22, s = 4.
        // M's index from s, the parent's y and the axis; the values the mirror image
        // predicts have their own, 192 on.
        let m = |s: usize, y: i64, a: usize| 3 * (8 * s + bitlen(y.unsigned_abs(), 6)) + a;
        let mm = |s: usize, y: i64, a: usize| 192 + m(s, y, a);
        assert_eq!(listed[15], (4, mm(3, 2, 0)));
        assert_eq!(listed[16], (22, mm(4, 5, 1)));
        // Unlisted, scheme 3's: P, s from the parallelogram's disagreement with the parent.
        assert_eq!(plain[15], (-3, m(bitlen(7, 6), 2, 0)));
        assert_eq!(plain[16].0, 8);
        // A2 (12 …): partner A0 and parent A1's image (A1) are decoded, but its
        // parallelogram B1 + A1 − B0 has the image B2, not yet decoded: both stencils are
        // the parents alone, y[A1] + σ·(y[A0] − y[A1]): d = 2, 3 and 0 on the three axes.
        assert_eq!(listed[12], (1 - 2, mm(2, 1, 0)));
        assert_eq!(listed[13], (7 + 3, mm(2, 7, 1)));
        assert_eq!(listed[14], (0, mm(0, 0, 2)));
        assert_ne!(plain[12].0, listed[12].0);
        // Every point before its partner (A0, B0) and every point that is its own (A1, B1)
        // is predicted as in scheme 3.
        for i in 0..12 {
            assert_eq!(listed[i], plain[i], "value {i}");
        }
    }

    #[test]
    fn a_symmetric_list_beyond_its_columns_is_an_invalid_value() {
        let mut o = Vec::new();
        write_symmetric(&mut o, &[true, false, true]);
        assert_eq!(o, [2, 0, 1]);
        let read = |b: &[u8], cols: usize| read_symmetric(&mut Reader::new(b, 0, "PARM"), cols);
        assert_eq!(read(&o, 3).unwrap(), [true, false, true]);
        // Every column may be listed; one more is an error, as is a column past the last.
        assert_eq!(read(&[3, 0, 0, 0], 3).unwrap(), [true; 3]);
        for bad in [&[4u8, 0, 0, 0, 0][..], &[1, 3], &[2, 1, 1]] {
            let e = read(bad, 3).unwrap_err();
            assert!(
                matches!(&e, crate::Error::Format(f) if f.kind == K::InvalidValue),
                "{bad:?}: {e}"
            );
        }
    }

    #[test]
    fn scheme_3_weighs_the_parallelograms_of_decoded_neighbours_against_the_parent() {
        // A quad of two triangles, every vertex a control point in vertex order; the rest
        // grid puts 3 nearest to 2, so 2 is its parent. Control point 3's parallelogram
        // (its triangle (0, 2, 3), across edge (0, 2) from 1) is y0 + y2 − y1.
        let triangles = [[0, 1, 2], [0, 2, 3]];
        let handles = [0, 1, 2, 3];
        let rest = [0, 0, 0, 10, 0, 0, 10, 10, 0, 2, 9, 0];
        let parent = parents(&handles, &rest);
        assert_eq!(parent, [ROOT, 0, 1, 2]);
        let mesh = Mesh::new(4, &triangles, &handles);
        let mut mesh = mesh.stream(None);
        let per = 12;
        // y of points 0, 1 and 2 on the three axes, point 3's left to decode; x as coded.
        let ys = [100, -8, 3, 40, -8, 9, 70, 4, 3];
        let mut xs = Vec::new();
        for i in 0..9 {
            let (pred, c) = mesh.spatial(&parent, &ys, &xs, i, per);
            let k = i / 3;
            if k == 0 {
                assert_eq!((pred, c.s / 3 / 8), (0, 7), "the root: 0, no parallelogram");
            } else {
                // No parallelogram of earlier points: the parent's y, s = 7.
                let py = ys[i - 3 * (k - parent[k] as usize)];
                assert_eq!(pred, py, "value {i}");
                assert_eq!(c.s / 3 / 8, 7);
            }
            xs.push(ys[i] - pred);
            mesh.decoded(i, per, ys[i]);
        }
        for a in 0..3 {
            let (pred, c) = mesh.spatial(&parent, &ys, &xs, 9 + a, per);
            let pg = ys[a] + ys[6 + a] - ys[3 + a];
            let py = ys[6 + a];
            assert_eq!(pred, (3 * py + 5 * pg).div_euclid(8), "axis {a}");
            let s = bitlen(py.abs_diff(pg), 6);
            let g = bitlen(py.unsigned_abs(), 6);
            assert_eq!(c.s, 3 * (8 * s + g) + a, "axis {a}");
            // Its neighbour list holds 0 twice, 1 and 2 once each (duplicates counted).
            let sum = 2 * xs[a].unsigned_abs() + xs[6 + a].unsigned_abs();
            assert_eq!(
                c.n,
                12 * a + super::super::resi::bucket(u128::from(sum), 3),
                "axis {a}"
            );
            xs.push(-pred);
            mesh.decoded(9 + a, per, 0);
        }
        // A new column starts with nothing decoded: with only point 0 decoded in column 1,
        // point 3 has no parallelogram there (in column 0 it had).
        let mut ys2: Vec<i64> = ys.iter().chain(&[0, 0, 0]).copied().collect();
        for i in 12..15 {
            let (pred, _) = mesh.spatial(&parent, &ys2, &xs, i, per);
            xs.push(5 - pred);
            ys2.push(5);
            mesh.decoded(i, per, 5);
        }
        xs.extend([0; 6]);
        ys2.extend([0; 6]);
        let (pred, c) = mesh.spatial(&parent, &ys2, &xs, 21, per);
        assert_eq!((pred, c.s / 3 / 8), (0, 7), "point 3 of column 1");
    }
}
