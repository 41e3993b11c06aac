//! `REST` (spec/FORMAT.md §4.3): the welded rest positions' grid integers, range coded in
//! traversal order, each predicted from the parallelograms of its decoded neighbours.

use super::{FileModel, check_symbols, parent_value, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

/// Contexts of the REST stream (spec §4.3): positions by axis, for non-roots and roots.
const REST_CONTEXTS: usize = 6;

fn position_context(axis: usize, root: bool) -> usize {
    axis + if root { 3 } else { 0 }
}

pub(super) fn write(model: &FileModel, order: &[u32], parent: &[u32]) -> SectionOut {
    let n = model.welded_count();
    let mut enc = entropy::Encoder::new();
    let mut mo = entropy::models(REST_CONTEXTS);
    let pg = Parallelogram::new(n, &model.triangles);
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
    sec(*b"REST", true, enc.finish(), Compression::None)
}

/// Reads `REST`: `3n` grid integers in the file's numbering.
pub(super) fn read(
    rs: &SectionIn,
    n: usize,
    triangles: &[[u32; 3]],
    order: &[u32],
    parent: &[u32],
) -> Result<Vec<i64>> {
    let r = Reader::new(&rs.payload, rs.offset, "REST");
    check_symbols(&r, 3 * n as u64, rs.payload.len(), "position values")?;
    let mut d = entropy::Decoder::new(&rs.payload, rs.offset)?;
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
