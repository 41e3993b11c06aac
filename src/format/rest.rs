//! `REST` (spec/FORMAT.md §4.3): the welded rest positions' grid integers, range coded in
//! the traversal order or their prediction order (the vertex with the most decoded
//! neighbours next), each predicted from the parallelograms of its decoded neighbours.

use super::{FileModel, check_symbols, neighbour_lists, parent_value, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// The bucket of a parallelogram prediction's spread (spec §4.3): 29 without a
/// parallelogram, 28 with one; for k ≥ 2 the spread `u` (largest minus smallest
/// parallelogram) in half-octaves: `u` for u ≤ 1, else `2·b − 2` plus the bit below the
/// leading one, `b` the bit length, capped at 27.
fn spread_bucket(k: usize, u: u64) -> usize {
    match k {
        0 => 29,
        1 => 28,
        _ => {
            let b = (64 - u.leading_zeros()) as usize;
            if b <= 1 {
                b
            } else {
                (2 * b - 2 + usize::from((u >> (b - 2)) & 1 == 1)).min(27)
            }
        }
    }
}

/// REST's models and mixer, and the magnitudes its contexts read (spec §4.3): by axis for
/// vertices with a parent and for roots (6); by axis and the spread of the vertex's
/// parallelograms (3 × 30); by axis and the decoded neighbours' mean |x| (3 × 12). Each
/// value is coded in the three mixed (§1.2).
struct RestCoder {
    roots: Vec<entropy::IntModel>,
    spread: Vec<entropy::IntModel>,
    around: Vec<entropy::IntModel>,
    weights: entropy::Weights<3>,
    /// |x| of every value coded so far (0 for the rest).
    coded: Vec<u64>,
}

impl RestCoder {
    fn new(n: usize) -> Self {
        RestCoder {
            roots: entropy::models(6),
            spread: entropy::models(90),
            around: entropy::models(36),
            weights: entropy::Weights::default(),
            coded: vec![0; 3 * n],
        }
    }

    /// The three models of each axis at `v` (spec §4.3): by root, by spread, by the decoded
    /// neighbours' mean |x| (`bucket` of §4.8 over v's neighbour-list entries decoded). One
    /// walk over the neighbours serves the three axes: an axis' models read only other
    /// vertices' values.
    fn contexts(
        &self,
        pg: &Parallelogram,
        triangles: &[[u32; 3]],
        decoded: &[bool],
        (v, root): (u32, bool),
        guess: &Guess,
    ) -> [[usize; 3]; 3] {
        let (mut sum, mut k) = ([0u128; 3], 0u128);
        for w in pg.neighbours(triangles, v) {
            if decoded[w as usize] {
                for (a, s) in sum.iter_mut().enumerate() {
                    *s += u128::from(self.coded[3 * w as usize + a]);
                }
                k += 1;
            }
        }
        std::array::from_fn(|a| {
            [
                a + if root { 3 } else { 0 },
                30 * a + spread_bucket(guess.k, guess.spread[a]),
                12 * a + super::resi::bucket(sum[a], k),
            ]
        })
    }

    /// The three models `c` names, in the order they are mixed, and the mixer.
    fn models(&mut self, c: [usize; 3]) -> ([&mut entropy::IntModel; 3], &mut entropy::Weights<3>) {
        (
            [
                &mut self.roots[c[0]],
                &mut self.spread[c[1]],
                &mut self.around[c[2]],
            ],
            &mut self.weights,
        )
    }

    fn encode(&mut self, enc: &mut entropy::Encoder, c: [usize; 3], i: usize, x: i64) {
        let (mut ms, w) = self.models(c);
        enc.int_mixed(&mut ms, w, x);
        self.coded[i] = x.unsigned_abs();
    }

    fn decode(&mut self, d: &mut entropy::Decoder, c: [usize; 3], i: usize) -> Result<i64> {
        let (mut ms, w) = self.models(c);
        let x = d.int_mixed(&mut ms, w)?;
        self.coded[i] = x.unsigned_abs();
        Ok(x)
    }
}

/// Writes `REST`; `order` and `parent` are the traversal (spec §4.3), which the caller
/// holds for BASS and RESI too.
pub(super) fn write(model: &FileModel, order: &[u32], parent: &[u32]) -> SectionOut {
    let n = model.welded_count();
    // Both orders are coded and the smaller kept: the prediction order wins on most meshes
    // (ICT-FaceKit at 0.1 %: 29.3 kB against 31.0 kB), the traversal on some
    // (RobotExpressive: 990 bytes against 1,010).
    let pg = Parallelogram::new(n, &model.triangles);
    let tris = &model.triangles;
    let code = |kind: u8, order: &[u32], parent: &[u32]| {
        let mut enc = entropy::Encoder::new();
        let mut rc = RestCoder::new(n);
        let mut decoded = vec![false; n];
        for &v in order {
            let root = parent[v as usize] == u32::MAX;
            let guess = pg.predict(tris, parent, &decoded, &model.positions.q, v);
            let cs = rc.contexts(&pg, tris, &decoded, (v, root), &guess);
            for (a, c) in cs.into_iter().enumerate() {
                let i = 3 * v as usize + a;
                rc.encode(&mut enc, c, i, model.positions.q[i] - guess.pred[a]);
            }
            decoded[v as usize] = true;
        }
        let mut out = vec![kind];
        out.extend_from_slice(&enc.finish());
        out
    };
    let (po, pp) = prediction_order(n, &model.triangles);
    let (a, b) = (
        code(ORDER_TRAVERSAL, order, parent),
        code(ORDER_PREDICTION, &po, &pp),
    );
    sec(
        *b"REST",
        true,
        if b.len() < a.len() { b } else { a },
        Compression::None,
    )
}

/// REST's order kinds (spec §4.3): the traversal order, or the prediction order.
const ORDER_TRAVERSAL: u8 = 0;
const ORDER_PREDICTION: u8 = 1;

/// Reads `REST`: `3n` grid integers in the file's numbering; `order` and `parent` are the
/// traversal (spec §4.3), which the caller holds for BASS and RESI too.
pub(super) fn read(
    rs: &SectionIn,
    n: usize,
    triangles: &[[u32; 3]],
    order: &[u32],
    parent: &[u32],
) -> Result<Vec<i64>> {
    let mut r = Reader::new(&rs.payload, rs.offset, "REST");
    let kind = r.u8()?;
    if kind > ORDER_PREDICTION {
        return Err(r.error(format!("unknown order kind {kind}")));
    }
    check_symbols(&r, 3 * n as u64, r.remaining(), "position values")?;
    let prediction;
    let (order, parent) = if kind == ORDER_PREDICTION {
        prediction = prediction_order(n, triangles);
        (&prediction.0[..], &prediction.1[..])
    } else {
        (order, parent)
    };
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut rc = RestCoder::new(n);
    let mut q = vec![0i64; 3 * n];
    let pg = Parallelogram::new(n, triangles);
    let mut decoded = vec![false; n];
    for &v in order {
        let root = parent[v as usize] == u32::MAX;
        // Decoded positions are below 2^52, so a parallelogram's mean is below 2^54.
        let guess = pg.predict(triangles, parent, &decoded, &q, v);
        let cs = rc.contexts(&pg, triangles, &decoded, (v, root), &guess);
        for (a, c) in cs.into_iter().enumerate() {
            let i = 3 * v as usize + a;
            let x = rc.decode(&mut d, c, i)?;
            q[i] = guess.pred[a]
                .checked_add(x)
                .filter(|x| x.unsigned_abs() < 1 << 52)
                .ok_or_else(|| r.fail(K::IntegerRange, "position integer out of range"))?;
        }
        decoded[v as usize] = true;
    }
    d.end()?;
    Ok(q)
}

/// REST's prediction order (spec §4.3) and each vertex's parent in it (`u32::MAX` for a
/// root): from the lowest vertex not yet decoded, the next vertex is always the one with the
/// most decoded entries in its neighbour list (ties to the lowest index), so most vertices
/// find two or three parallelograms (ICT-FaceKit's `REST` at 0.1 %: 31.0 kB in breadth-first
/// order, 29.3 kB in this one; the synthetic face 3.9 → 3.0 kB). A vertex's parent is the
/// first decoded vertex among its neighbours. O(T log T) with a lazy heap: at most one entry
/// per neighbour-list entry and one per root.
pub(super) fn prediction_order(n: usize, triangles: &[[u32; 3]]) -> (Vec<u32>, Vec<u32>) {
    let (start, list) = neighbour_lists(n, triangles);
    let mut count = vec![0u32; n];
    let mut done = vec![false; n];
    let mut parent = vec![u32::MAX; n];
    let mut order = Vec::with_capacity(n);
    let mut heap = BinaryHeap::new();
    for s in 0..n {
        if done[s] {
            continue;
        }
        heap.push((0u32, Reverse(s as u32)));
        while let Some((c, Reverse(v))) = heap.pop() {
            let vi = v as usize;
            // Counts only grow, so an entry whose count is not the vertex's own is stale.
            if done[vi] || c != count[vi] {
                continue;
            }
            done[vi] = true;
            order.push(v);
            for &w in &list[start[vi]..start[vi + 1]] {
                let wi = w as usize;
                if !done[wi] {
                    count[wi] += 1;
                    if parent[wi] == u32::MAX {
                        parent[wi] = v;
                    }
                    heap.push((count[wi], Reverse(w)));
                }
            }
        }
    }
    (order, parent)
}

/// Multi-parallelogram prediction of rest positions (spec §4.3). For vertex `v`, every
/// triangle (v, a, b) whose a and b are decoded, and every other triangle (a, b, c) on that
/// edge with c decoded and c ≠ v, gives the parallelogram `a + b − c`; the prediction is
/// their mean, rounded to nearest with halves toward +∞ (`floor((2·sum + k) / (2k))`). With
/// no parallelogram it is the traversal parent's position, and 0 for a root.
pub(super) struct Parallelogram {
    start: Vec<usize>,
    tris: Vec<u32>,
}

impl Parallelogram {
    /// The triangles around each of `n` vertices.
    pub(super) fn new(n: usize, triangles: &[[u32; 3]]) -> Self {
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

    /// Vertex `v`'s neighbour-list entries (spec §4.3): the other two vertices of each
    /// triangle containing it, duplicates included.
    pub(super) fn neighbours<'a>(
        &'a self,
        triangles: &'a [[u32; 3]],
        v: u32,
    ) -> impl Iterator<Item = u32> + 'a {
        self.tris[self.start[v as usize]..self.start[v as usize + 1]]
            .iter()
            .flat_map(move |&t| triangles[t as usize].into_iter().filter(move |&w| w != v))
    }

    fn predict(
        &self,
        triangles: &[[u32; 3]],
        parent: &[u32],
        decoded: &[bool],
        q: &[i64],
        v: u32,
    ) -> Guess {
        self.parallelograms(triangles, decoded, q, v)
            .unwrap_or_else(|| Guess {
                pred: [0, 1, 2].map(|x| parent_value(parent, v, |u| q[3 * u + x])),
                k: 0,
                spread: [0; 3],
            })
    }

    /// The mean of v's parallelograms over the values `q` (three a vertex) of the vertices
    /// `decoded` marks, with their count and spread; `None` where v has none.
    pub(super) fn parallelograms(
        &self,
        triangles: &[[u32; 3]],
        decoded: &[bool],
        q: &[i64],
        v: u32,
    ) -> Option<Guess> {
        let mut sum = [0i128; 3];
        let (mut lo, mut hi) = ([i128::MAX; 3], [i128::MIN; 3]);
        let mut k = 0i128;
        self.each_parallelogram(triangles, decoded, v, |a, b, c| {
            for x in 0..3 {
                let p = i128::from(q[3 * a as usize + x]) + i128::from(q[3 * b as usize + x])
                    - i128::from(q[3 * c as usize + x]);
                sum[x] += p;
                lo[x] = lo[x].min(p);
                hi[x] = hi[x].max(p);
            }
            k += 1;
        });
        (k > 0).then(|| Guess {
            pred: sum.map(|s| (2 * s + k).div_euclid(2 * k) as i64),
            k: k as usize,
            // Parallelograms of values below 2^54 (rest positions below 2^52, PARM's y)
            // lie within 3·2^54 of 0.
            spread: [0, 1, 2].map(|x| (hi[x] - lo[x]) as u64),
        })
    }

    /// v's parallelograms as [`Parallelogram::parallelograms`] finds them over `decoded`,
    /// each evaluated at the vertices `image` maps its three to (`PARM`'s scheme 4, spec
    /// §4.6: their mirror images): the mean on each axis; `None` where v has no
    /// parallelogram, `Some(None)` where an image is not decoded.
    pub(super) fn parallelograms_at(
        &self,
        triangles: &[[u32; 3]],
        decoded: &[bool],
        q: &[i64],
        v: u32,
        image: impl Fn(u32) -> u32,
    ) -> Option<Option<[i64; 3]>> {
        let mut sum = [0i128; 3];
        let mut k = 0i128;
        let mut all = true;
        self.each_parallelogram(triangles, decoded, v, |a, b, c| {
            let [a, b, c] = [a, b, c].map(|w| image(w) as usize);
            all &= decoded[a] && decoded[b] && decoded[c];
            for x in 0..3 {
                sum[x] +=
                    i128::from(q[3 * a + x]) + i128::from(q[3 * b + x]) - i128::from(q[3 * c + x]);
            }
            k += 1;
        });
        (k > 0).then(|| all.then(|| sum.map(|s| (2 * s + k).div_euclid(2 * k) as i64)))
    }

    /// Calls `f(a, b, c)` for each of v's parallelograms `a + b − c` over the vertices
    /// `decoded` marks (spec §4.3), in the order of v's triangles and then of a's.
    fn each_parallelogram(
        &self,
        triangles: &[[u32; 3]],
        decoded: &[bool],
        v: u32,
        mut f: impl FnMut(u32, u32, u32),
    ) {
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
                f(a, b, c);
            }
        }
    }
}

/// A vertex's predicted value, from how many parallelograms, and how far they disagree
/// on each axis (spec §4.3).
pub(super) struct Guess {
    /// The prediction on each axis.
    pub(super) pred: [i64; 3],
    /// How many parallelograms it is the mean of (0: the parent's value).
    pub(super) k: usize,
    /// The largest minus the smallest parallelogram on each axis.
    pub(super) spread: [u64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_fall_in_half_octaves() {
        // Without parallelograms and with one, their own buckets.
        assert_eq!((spread_bucket(0, 99), spread_bucket(1, 99)), (29, 28));
        // u = 0, 1 as they are; then 2b − 2 plus the bit below the leading one:
        // 2 → 2, 3 → 3, 4..5 → 4, 6..7 → 5, 8..11 → 6, 12..15 → 7.
        let got: Vec<usize> = (0..16).map(|u| spread_bucket(2, u)).collect();
        assert_eq!(got, [0, 1, 2, 3, 4, 4, 5, 5, 6, 6, 6, 6, 7, 7, 7, 7]);
        // Every bucket below the cap is one half-octave: [2^(b−1), 1.5·2^(b−1)) and
        // [1.5·2^(b−1), 2^b).
        for b in 2..15u32 {
            let lo = 1u64 << (b - 1);
            assert_eq!(spread_bucket(3, lo), 2 * b as usize - 2);
            assert_eq!(spread_bucket(3, lo + lo / 2 - 1), 2 * b as usize - 2);
            assert_eq!(spread_bucket(3, lo + lo / 2), 2 * b as usize - 1);
        }
        assert_eq!(spread_bucket(2, 1 << 14), 27);
        assert_eq!(spread_bucket(2, u64::MAX), 27);
    }

    #[test]
    fn the_prediction_order_takes_the_vertex_with_the_most_decoded_neighbours_next() {
        // A fan around 0 (triangles 0-1-2, 0-2-3, 0-3-4) and a separate triangle 5-6-7.
        // From 0 every rim vertex has one decoded entry per triangle it shares with 0:
        // 2 and 3 have two, 1 and 4 one; 2 (lowest of the two) goes first, then 3 (now three
        // entries: two from 0, one from 2), then 1 and 4; 5 starts the second component.
        let tris = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [5, 6, 7]];
        let (order, parent) = prediction_order(8, &tris);
        assert_eq!(order, vec![0, 2, 3, 1, 4, 5, 6, 7]);
        assert_eq!(parent[0], u32::MAX);
        assert_eq!(parent[5], u32::MAX);
        assert_eq!(&parent[1..5], &[0, 0, 0, 0]);
        assert_eq!((parent[6], parent[7]), (5, 5));
        // Every vertex once, vertices in no triangle included.
        let (order, _) = prediction_order(10, &tris);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<u32>>());
    }
}
