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

/// Contexts of the REST stream (spec §4.3): positions by axis, for non-roots and roots.
const REST_CONTEXTS: usize = 6;

fn position_context(axis: usize, root: bool) -> usize {
    axis + if root { 3 } else { 0 }
}

/// Writes `REST`; `order` and `parent` are the traversal (spec §4.3), which the caller
/// holds for BASS and RESI too.
pub(super) fn write(model: &FileModel, order: &[u32], parent: &[u32]) -> SectionOut {
    let n = model.welded_count();
    // Both orders are coded and the smaller kept: the prediction order wins on most meshes
    // (ICT-FaceKit at 0.1 %: 29.3 kB against 31.0 kB), the traversal on some
    // (RobotExpressive: 990 bytes against 1,010).
    let pg = Parallelogram::new(n, &model.triangles);
    let code = |kind: u8, order: &[u32], parent: &[u32]| {
        let mut enc = entropy::Encoder::new();
        let mut mo = entropy::models(REST_CONTEXTS);
        let mut decoded = vec![false; n];
        for &v in order {
            let root = parent[v as usize] == u32::MAX;
            let pred = pg.predict(&model.triangles, parent, &decoded, &model.positions.q, v);
            for a in 0..3 {
                let q = model.positions.q[3 * v as usize + a];
                enc.int(&mut mo[position_context(a, root)], q - pred[a]);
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
    let mut mo = entropy::models(REST_CONTEXTS);
    let mut q = vec![0i64; 3 * n];
    let pg = Parallelogram::new(n, triangles);
    let mut decoded = vec![false; n];
    for &v in order {
        let root = parent[v as usize] == u32::MAX;
        // Decoded positions are below 2^52, so a parallelogram's mean is below 2^54.
        let pred = pg.predict(triangles, parent, &decoded, &q, v);
        for a in 0..3 {
            let x = d.int(&mut mo[position_context(a, root)])?;
            q[3 * v as usize + a] = pred[a]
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

#[cfg(test)]
mod tests {
    use super::*;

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
