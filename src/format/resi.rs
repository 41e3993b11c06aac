//! `RESI` (spec/FORMAT.md §4.8): the residual layer, every column's welded × 3 integers in
//! traversal order, each predicted from its decoded neighbours (predictor 1) and coded in
//! contexts of their activity; in frames mode relative to the previous column or to each
//! column's reference from the section's list.

use super::{
    FileModel, Mode, Quantised, bitlen, check_symbols, closer_to_previous, neighbour_lists,
    nontrivial_references, read_references, reference_of, sec, write_references,
};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

pub(super) fn write(model: &FileModel, r: &Quantised, order: &[u32]) -> SectionOut {
    let n = model.welded_count();
    let per = 3 * n;
    let frames = model.mode == Mode::Frames;
    let refs = if frames {
        nontrivial_references(&model.references, model.columns())
    } else {
        None
    };
    let stream = |predictor: u8| {
        let temporal = frames || predictor >= 2;
        let read = match refs {
            Some(refs) if predictor >= REFERENCES => refs,
            _ => &[],
        };
        // The reference list in front of the stream that reads it, so the sizes compared
        // include it.
        let mut out = Vec::new();
        if predictor >= REFERENCES {
            write_references(&mut out, refs.unwrap_or(&[]));
        }
        out.extend_from_slice(&code_columns(
            (n, &model.triangles, order),
            predictor & 1,
            model.columns(),
            |c, i| {
                if temporal && c > 0 {
                    r.q[reference_of(read, c) * per + i]
                } else {
                    0
                }
            },
            |c, i| r.q[c * per + i],
        ));
        out
    };
    // Both coded, the smaller kept: a third smaller with spatial prediction on ICT-FaceKit
    // and facecap, 10 % larger on three.js Horse's targets. Targets that are frames of one
    // motion (three.js Horse: 15 gallop poses) differ less from the previous target than
    // from zero; a face's blendshapes do not, and their streams (ICT-FaceKit: 4.4 M values)
    // are only coded relative to the previous column when that test passes.
    // Frames mode with column references: each column also relative to its reference.
    let predictors: &[u8] = if frames && refs.is_some() {
        &[0, 1, REFERENCES, REFERENCES + 1]
    } else if frames || !closer_to_previous(&r.q, per) {
        &[0, 1]
    } else {
        &[0, 1, 2, 3]
    };
    let (predictor, stream) = smallest(predictors, stream);
    let mut o = Vec::new();
    o.extend_from_slice(&r.step.to_le_bytes());
    o.push(predictor);
    o.extend_from_slice(&stream);
    sec(*b"RESI", true, o, Compression::None)
}

/// Codes `cols` columns of `n × 3` integers (n, triangles and traversal order in `mesh`) with
/// RESI's prediction and models (spec §4.8; LATT's too, §4.12): the value at index
/// `i = 3·v + a` of column c is `value(c, i)`, coded relative to `base(c, i)` and, with
/// `spatial` 1, to the neighbours' mean.
pub(super) fn code_columns(
    (n, triangles, order): (usize, &[[u32; 3]], &[u32]),
    spatial: u8,
    cols: usize,
    base: impl Fn(usize, usize) -> i64,
    value: impl Fn(usize, usize) -> i64,
) -> Vec<u8> {
    let mut rc = ResidualCoder::new(n, triangles, order, spatial);
    let mut enc = entropy::Encoder::new();
    for c in 0..cols {
        for &v in order {
            let near = rc.predict(v as usize);
            for a in 0..3 {
                let i = 3 * v as usize + a;
                let y = value(c, i) - base(c, i);
                let x = y - near.pred[a];
                rc.encode(&mut enc, v as usize, a, &near, x);
                rc.record(i, x, y);
            }
        }
        rc.next_column();
    }
    enc.finish()
}

/// The shortest of the streams `stream(p)` over the predictors `predictors`, the first on a
/// tie, with its predictor.
pub(super) fn smallest(predictors: &[u8], stream: impl Fn(u8) -> Vec<u8> + Sync) -> (u8, Vec<u8>) {
    // Each predictor's stream on a thread of its own: ICT-FaceKit's residual (4.4 M values
    // through three mixed models) takes about 0.2 s a stream.
    #[cfg(feature = "threads")]
    let streams: Vec<(u8, Vec<u8>)> = std::thread::scope(|sc| {
        let stream = &stream;
        let rest: Vec<_> = predictors[1..]
            .iter()
            .map(|&p| sc.spawn(move || (p, stream(p))))
            .collect();
        let first = (predictors[0], stream(predictors[0]));
        std::iter::once(first)
            .chain(
                rest.into_iter()
                    .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))),
            )
            .collect()
    });
    #[cfg(not(feature = "threads"))]
    let streams: Vec<(u8, Vec<u8>)> = predictors.iter().map(|&p| (p, stream(p))).collect();
    streams
        .into_iter()
        .min_by_key(|(_, s)| s.len())
        .expect("at least one predictor")
}

/// RESI's first predictor relative to each column's reference column (spec §4.8, frames
/// mode: 4 none, 5 the neighbours' mean).
const REFERENCES: u8 = 4;

/// What RESI is decoded against (spec §4.8): the mode, the column count, and the triangles,
/// traversal order and renumbering in the file's numbering.
pub(super) struct Layout<'a> {
    pub mode: Mode,
    pub cols: usize,
    pub triangles: &'a [[u32; 3]],
    pub order: &'a [u32],
    pub new_of_old: &'a [u32],
}

/// Reads `RESI`: `cols × n × 3` integers, decoded in the file's numbering and written
/// straight into the reader's (`new_of_old`).
pub(super) fn read(rs: &SectionIn, at: &Layout<'_>) -> Result<Quantised> {
    let mut q = Vec::new();
    let (step, _) = read_columns(rs, at, |c, col, _| {
        if c == 0 {
            // The count was checked against the section's size before the first column.
            q.reserve_exact(at.cols * col.len());
        }
        q.extend_from_slice(col);
    })?;
    Ok(Quantised { step, q })
}

/// Decodes `RESI` one column at a time: `column(c, integers, step)` receives column c's
/// `n × 3` integers in the reader's numbering as soon as they are decoded, so a decoder can
/// add them where they belong without holding every column. Returns the step and the largest
/// |integer| (for the caller's bound on the dequantised values). On an error some columns
/// may already have been passed on.
pub(super) fn read_columns(
    rs: &SectionIn,
    at: &Layout<'_>,
    mut column: impl FnMut(usize, &[i64], f64),
) -> Result<(f64, u64)> {
    let Layout {
        mode,
        cols,
        triangles,
        order,
        new_of_old,
    } = *at;
    let n = new_of_old.len();
    let mut r = Reader::new(&rs.payload, rs.offset, "RESI");
    let count = cols * n * 3;
    let step = r.f64()?;
    if !(step > 0.0) {
        return Err(r.error("residual step must be positive"));
    }
    let predictor = r.u8()?;
    let valid = match mode {
        Mode::Frames => matches!(predictor, 0 | 1 | REFERENCES | 5),
        _ => predictor <= 3,
    };
    if !valid {
        return Err(r.error(format!(
            "unknown residual predictor {predictor} in {mode:?} mode"
        )));
    }
    let refs = if predictor >= REFERENCES {
        read_references(&mut r, cols)?
    } else {
        Vec::new()
    };
    check_symbols(&r, count as u64, r.remaining(), "residual values")?;
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut rc = ResidualCoder::new(n, triangles, order, predictor & 1);
    // This column and, in frames mode or with a temporal predictor, the one before (each is
    // coded relative to it); `order` is a permutation of the vertices, so every entry of
    // `col` is written in each column. With references every column is kept (any later one
    // may read it; charged to the open's budget, spec §4.8).
    let frames = mode == Mode::Frames || predictor >= 2;
    let (mut col, mut prev) = (
        vec![0i64; 3 * n],
        vec![0i64; if frames && refs.is_empty() { 3 * n } else { 0 }],
    );
    let mut kept: Vec<i64> = Vec::new();
    let mut largest = 0u64;
    for c in 0..cols {
        let relative = frames && c > 0;
        // The column this one is relative to: the previous, or its reference among those
        // kept (read in place).
        let base: &[i64] = match (relative, refs.is_empty()) {
            (false, _) => &[],
            (true, true) => &prev,
            (true, false) => {
                let from = refs[c] as usize * 3 * n;
                &kept[from..from + 3 * n]
            }
        };
        for &v in order {
            let near = rc.predict(v as usize);
            let out = 3 * new_of_old[v as usize] as usize;
            for a in 0..3 {
                let i = 3 * v as usize + a;
                let x = rc.decode(&mut d, v as usize, a, &near)?;
                // |pred| and |x| are below 2^53 and |base| below 2^52: no overflow.
                let y = near.pred[a] + x;
                let qv = Some(if relative { base[out + a] } else { 0 } + y)
                    .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                    .ok_or_else(|| r.fail(K::IntegerRange, "residual integer out of range"))?;
                largest = largest.max(qv.unsigned_abs());
                col[out + a] = qv;
                rc.record(i, x, y);
            }
        }
        rc.next_column();
        column(c, &col, step);
        if !refs.is_empty() {
            if c == 0 {
                kept.reserve_exact(cols * 3 * n);
            }
            kept.extend_from_slice(&col);
        } else if frames {
            std::mem::swap(&mut col, &mut prev);
        }
    }
    d.end()?;
    Ok((step, largest))
}

/// Residual prediction and contexts (spec §4.8). Each value is coded as
/// `x = y − pred` with `y = q − base`, `base` the previous column's integer in frames mode
/// (0 in the first column and in expressions mode) and `pred` (predictor 1) the rounded mean
/// of `y` over the vertex's neighbours decoded before it in this column. It is coded in three
/// models mixed (spec §1.2): one that combines the neighbours' mean |y| (7 buckets), the
/// magnitude of the previous axis's x and that of the previous column's x at the same place;
/// one of the neighbours' mean |y| in 12 finer buckets; one of the previous column's |x| over
/// every neighbour, decoded or not.
pub(super) struct ResidualCoder {
    spatial: bool,
    earlier: Earlier,
    around: Earlier,
    y: Vec<i64>,
    /// min(|x|, 255) of this column's and the previous column's x: all the contexts read of
    /// them (a byte instead of eight keeps the decoder's working set in cache).
    cur: Vec<u8>,
    prev_x: Vec<u8>,
    models: Vec<entropy::IntModel>,
    fine: Vec<entropy::IntModel>,
    previous: Vec<entropy::IntModel>,
    /// The mixer's weights, one set for each activity bucket of the first model.
    weights: [entropy::Weights<3>; 7],
}

/// Contexts of the RESI stream's first model (spec §4.8): 3 previous-column × 7 activity ×
/// 4 previous-axis.
const RESI_CONTEXTS: usize = 84;
/// Contexts of its second and third models: 3 axes × 12 buckets.
const BUCKETED: usize = 36;

/// What a vertex's neighbours say about its three values (spec §4.8): the prediction of
/// each axis' `y` and the buckets that choose its models.
pub(super) struct Near {
    /// Predictor 1's rounded mean (0 with predictor 0 or no decoded neighbour).
    pub pred: [i64; 3],
    /// The activity bucket `g` of the decoded neighbours' |y|.
    g: [usize; 3],
    /// The finer bucket `h` of the same.
    h: [usize; 3],
    /// The bucket `e` of the previous column's |x| over every neighbour.
    e: [usize; 3],
}

/// What no decoded neighbour says: no prediction, the buckets of k = 0 (and the previous
/// column's, filled in after).
const ALONE: Near = Near {
    pred: [0; 3],
    g: [6; 3],
    h: [11; 3],
    e: [0; 3],
};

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

/// The 12-way bucket of a sum over k values (spec §4.8): 11 for k = 0, else the bit length
/// of ⌊4·sum / k⌋ capped at 10.
pub(super) fn bucket(sum: u128, k: u128) -> usize {
    (4 * sum)
        .checked_div(k)
        .map_or(11, |r| ((128 - r.leading_zeros()) as usize).min(10))
}

/// [`bucket`] in u64 for a sum whose 4 · sum fits, its division skipped where the sum is 0
/// (most vertices): u128's division was a tenth of the residual's decoding.
#[inline]
fn narrow_bucket(sum: u64, k: u64) -> usize {
    match (k, sum) {
        (0, _) => 11,
        (_, 0) => 0,
        (k, s) => bitlen(4 * s / k, 10),
    }
}

/// Each vertex's distinct neighbours that come before it in traversal order (spec §4.8: the
/// neighbours decoded before it in every column), or all of them, as CSR.
pub(crate) struct Earlier {
    start: Vec<usize>,
    adj: Vec<u32>,
}

impl Earlier {
    /// The lists for `n` vertices of `triangles` in traversal order `order`.
    #[cfg(feature = "encoder")]
    pub(crate) fn new(n: usize, triangles: &[[u32; 3]], order: &[u32]) -> Earlier {
        Self::before(neighbour_lists(n, triangles), order)
    }

    /// The lists of neighbours decoded before each vertex in `order`, cut from
    /// [`neighbour_lists`]' `lists`.
    fn before(lists: (Vec<usize>, Vec<u32>), order: &[u32]) -> Earlier {
        let mut pos = vec![0u32; lists.0.len() - 1];
        for (k, &v) in order.iter().enumerate() {
            pos[v as usize] = k as u32;
        }
        Self::keeping(lists, |v, w| pos[w] < pos[v])
    }

    /// Each vertex v's distinct neighbours w with `keep(v, w)`, cut from
    /// [`neighbour_lists`]' `(start, adj)`.
    fn keeping(
        (start, mut adj): (Vec<usize>, Vec<u32>),
        keep: impl Fn(usize, usize) -> bool,
    ) -> Earlier {
        let n = start.len() - 1;
        // Each (sorted) list deduplicated and cut to the neighbours kept, compacted in place.
        let mut out = 0usize;
        let mut compact = vec![0usize; n + 1];
        for v in 0..n {
            let (s0, s1) = (start[v], start[v + 1]);
            let mut prev = u32::MAX;
            for k in s0..s1 {
                let w = adj[k];
                if w != prev && keep(v, w as usize) {
                    adj[out] = w;
                    out += 1;
                }
                prev = w;
            }
            compact[v + 1] = out;
        }
        adj.truncate(out);
        Earlier {
            start: compact,
            adj,
        }
    }

    /// Vertex `v`'s neighbours decoded before it (or all of them, for `ResidualCoder`'s
    /// `around`).
    #[inline]
    pub(crate) fn of(&self, v: usize) -> &[u32] {
        &self.adj[self.start[v]..self.start[v + 1]]
    }
}

/// Predictor 1 (spec §4.8) of one axis: the mean of the neighbours' `y`, rounded to nearest
/// with halves toward +∞; 0 without neighbours. The encoder's reference for the decoder's
/// two fast paths ([`ResidualCoder::predict`]).
#[cfg(any(feature = "encoder", test))]
pub(crate) fn neighbour_mean(ys: impl Iterator<Item = i64>) -> i64 {
    let (mut s, mut k) = (0i128, 0i128);
    for y in ys {
        s += i128::from(y);
        k += 1;
    }
    if k == 0 {
        0
    } else {
        (2 * s + k).div_euclid(2 * k) as i64
    }
}

impl ResidualCoder {
    pub(super) fn new(n: usize, triangles: &[[u32; 3]], order: &[u32], predictor: u8) -> Self {
        // The decoded-before lists and the full ones are cut from the same lists.
        let lists = neighbour_lists(n, triangles);
        ResidualCoder {
            spatial: predictor == 1,
            earlier: Earlier::before(lists.clone(), order),
            around: Earlier::keeping(lists, |_, _| true),
            y: vec![0; 3 * n],
            cur: vec![0; 3 * n],
            prev_x: vec![0; 3 * n],
            models: entropy::models(RESI_CONTEXTS),
            fine: entropy::models(BUCKETED),
            previous: entropy::models(BUCKETED),
            weights: Default::default(),
        }
    }

    /// The predictions of `y[v, 0..3]` and their models' buckets (one pass over the
    /// decoded neighbours for the three axes, one over all). Every |y| is below 2^53, so
    /// with at most [`NARROW_DEGREE`] neighbours the sums fit in i64 (exact, and without
    /// i128's division, which tripled the residual's decoding time); busier vertices take
    /// the i128 path.
    #[inline]
    pub(super) fn predict(&self, v: usize) -> Near {
        let nb = self.earlier.of(v);
        let mut near = if nb.len() > NARROW_DEGREE {
            self.predict_wide(v)
        } else {
            let (mut s, mut act) = ([0i64; 3], [0u64; 3]);
            for &w in nb {
                let y = &self.y[3 * w as usize..3 * w as usize + 3];
                for a in 0..3 {
                    s[a] += y[a];
                    act[a] += y[a].unsigned_abs();
                }
            }
            let k = nb.len() as i64;
            let mut near = ALONE;
            if k > 0 {
                for a in 0..3 {
                    // Most neighbourhoods sum to 0, whose rounded mean is 0: the division (a
                    // third of this function's time) is skipped there.
                    if self.spatial && s[a] != 0 {
                        near.pred[a] = (2 * s[a] + k).div_euclid(2 * k);
                    }
                    near.g[a] = activity(u128::from(act[a]), k as u128);
                    // 4·act < 2^64 (act < 511 · 2^53).
                    near.h[a] = narrow_bucket(act[a], k as u64);
                }
            }
            near
        };
        let all = self.around.of(v);
        let mut sum = [0u64; 3];
        for &w in all {
            let x = &self.prev_x[3 * w as usize..3 * w as usize + 3];
            for a in 0..3 {
                sum[a] += u64::from(x[a]);
            }
        }
        // Each sum is below 256 · |N(v)|.
        for a in 0..3 {
            near.e[a] = narrow_bucket(sum[a], all.len() as u64);
        }
        near
    }

    fn predict_wide(&self, v: usize) -> Near {
        let (mut s, mut act) = ([0i128; 3], [0u128; 3]);
        let nb = self.earlier.of(v);
        for &w in nb {
            let y = &self.y[3 * w as usize..3 * w as usize + 3];
            for a in 0..3 {
                s[a] += i128::from(y[a]);
                act[a] += u128::from(y[a].unsigned_abs());
            }
        }
        let k = nb.len() as i128;
        let mut near = ALONE;
        if k > 0 {
            for a in 0..3 {
                // The mean of values below 2^53 in magnitude fits in i64.
                if self.spatial {
                    near.pred[a] = (2 * s[a] + k).div_euclid(2 * k) as i64;
                }
                near.g[a] = activity(act[a], k as u128);
                near.h[a] = bucket(act[a], k as u128);
            }
        }
        near
    }

    /// The three models of axis `a`'s x at `v` and the mixer's weight set (spec §4.8).
    #[inline(always)]
    fn contexts(&self, v: usize, a: usize, near: &Near) -> [usize; 4] {
        let sc = if a == 0 {
            3
        } else {
            usize::from(self.cur[3 * v + a - 1].min(2))
        };
        let tc = usize::from(self.prev_x[3 * v + a].min(2));
        let g = near.g[a];
        [
            (tc * 7 + g) * 4 + sc,
            12 * a + near.h[a],
            12 * a + near.e[a],
            g,
        ]
    }

    /// Codes axis `a`'s `x` at `v`.
    pub(super) fn encode(
        &mut self,
        enc: &mut entropy::Encoder,
        v: usize,
        a: usize,
        near: &Near,
        x: i64,
    ) {
        let [c0, c1, c2, set] = self.contexts(v, a, near);
        enc.int_mixed(
            &mut [
                &mut self.models[c0],
                &mut self.fine[c1],
                &mut self.previous[c2],
            ],
            &mut self.weights[set],
            x,
        );
    }

    /// Decodes axis `a`'s `x` at `v`.
    ///
    /// # Errors
    /// As [`entropy::Decoder::int_mixed`].
    #[inline]
    pub(super) fn decode(
        &mut self,
        d: &mut entropy::Decoder,
        v: usize,
        a: usize,
        near: &Near,
    ) -> Result<i64> {
        let [c0, c1, c2, set] = self.contexts(v, a, near);
        d.int_mixed(
            &mut [
                &mut self.models[c0],
                &mut self.fine[c1],
                &mut self.previous[c2],
            ],
            &mut self.weights[set],
        )
    }

    pub(super) fn record(&mut self, i: usize, x: i64, y: i64) {
        self.cur[i] = x.unsigned_abs().min(255) as u8;
        self.y[i] = y;
    }

    pub(super) fn next_column(&mut self) {
        std::mem::swap(&mut self.cur, &mut self.prev_x);
    }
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
                rc.earlier.of(n - 1).len(),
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
            let near = rc.predict(n - 1);
            let wide = rc.predict_wide(n - 1);
            assert_eq!((near.pred, near.g, near.h), (wide.pred, wide.g, wide.h));
            let (pred, g) = (near.pred, near.g);
            // Against the definition, in i128 written out here.
            for a in 0..3 {
                let ys: Vec<i128> = (0..k as usize)
                    .map(|w| i128::from(rc.y[3 * w + a]))
                    .collect();
                let s: i128 = ys.iter().sum();
                let kk = i128::from(k);
                let mean = (2 * s + kk).div_euclid(2 * kk);
                assert_eq!(i128::from(pred[a]), mean, "axis {a}");
                let shared = neighbour_mean((0..k as usize).map(|w| rc.y[3 * w + a]));
                assert_eq!(shared, pred[a], "the encoder's mean, axis {a}");
            }
            assert_eq!(g[2], 0, "no activity where every neighbour is 0");
        }
    }
}
