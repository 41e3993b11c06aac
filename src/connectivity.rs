//! Triangle connectivity coding of container 2 (spec/FORMAT.md §4.2): each triangle either
//! continues an edge of a recent triangle (an edge FIFO) and adds one vertex, or gives three;
//! a vertex is a recent one (a vertex FIFO) or an explicit index coded as the difference from
//! the previous explicit one. All in the range coder of [`crate::entropy`].
//!
//! The coder codes any triangle list exactly as given; [`canonical_order`] is the encoder's
//! choice of order and rotation that makes it cheap (depth-first over shared edges, each
//! triangle rotated onto an edge in the FIFO). ICT-FaceKit's 52,220 triangles: 66.9 kB, against
//! 93.8 kB for sorted triangle deltas through zstd -19.

use crate::entropy::{Decoder, Encoder, IntModel};
use crate::error::{Error, Result};
use std::collections::VecDeque;

/// Entries in each FIFO.
pub const FIFO: usize = 16;
/// Contexts the coder uses, in order: triangle kind, vertex kind, explicit index delta.
pub const CONTEXTS: usize = 3;

/// The coder's state, identical on both sides.
#[derive(Debug, Default)]
struct State {
    edges: VecDeque<(u32, u32)>,
    verts: VecDeque<u32>,
    last: i64,
}

impl State {
    fn edge_of(&self, a: u32, b: u32) -> Option<usize> {
        self.edges.iter().position(|&(p, q)| p == b && q == a)
    }

    fn touch(&mut self, z: u32) {
        if let Some(k) = self.verts.iter().position(|&v| v == z) {
            self.verts.remove(k);
        }
        self.verts.push_front(z);
        self.verts.truncate(FIFO);
    }

    fn push_edges(&mut self, e: &[(u32, u32)]) {
        for &x in e {
            self.edges.push_front(x);
        }
        self.edges.truncate(FIFO);
    }
}

/// Codes `triangles` in the order and rotation given.
pub fn encode(enc: &mut Encoder, m: &mut [IntModel], triangles: &[[u32; 3]]) {
    let mut st = State::default();
    let vertex = |enc: &mut Encoder, m: &mut [IntModel], st: &mut State, z: u32| {
        match st.verts.iter().position(|&v| v == z) {
            Some(k) => enc.uint(&mut m[1], 1 + k as u64),
            None => {
                enc.uint(&mut m[1], 0);
                enc.int(&mut m[2], i64::from(z) - st.last);
            }
        }
        st.last = i64::from(z);
        st.touch(z);
    };
    for &[a, b, c] in triangles {
        match st.edge_of(a, b) {
            Some(k) => {
                enc.uint(&mut m[0], 1 + k as u64);
                st.last = i64::from(b);
                vertex(enc, m, &mut st, c);
                st.push_edges(&[(b, c), (c, a)]);
            }
            None => {
                enc.uint(&mut m[0], 0);
                for z in [a, b, c] {
                    vertex(enc, m, &mut st, z);
                }
                st.push_edges(&[(a, b), (b, c), (c, a)]);
            }
        }
    }
}

/// Decodes `count` triangles over `n` vertices.
///
/// # Errors
/// A FIFO position beyond the entries present, an index outside `0..n`, a triangle that
/// repeats a vertex, or the stream ending early.
pub fn decode(
    d: &mut Decoder<'_>,
    m: &mut [IntModel],
    count: usize,
    n: usize,
) -> Result<Vec<[u32; 3]>> {
    let mut st = State::default();
    let mut out = Vec::with_capacity(count);
    let bad = |d: &Decoder<'_>, t: usize, what: &str| {
        Error::format(d.position(), format!("MESH: triangle {t}: {what}"))
    };
    for t in 0..count {
        let vertex = |d: &mut Decoder<'_>, m: &mut [IntModel], st: &mut State| -> Result<u32> {
            let k = d.uint(&mut m[1])?;
            let z = if k == 0 {
                let z = st
                    .last
                    .checked_add(d.int(&mut m[2])?)
                    .filter(|&z| z >= 0 && (z as u64) < n as u64)
                    .ok_or_else(|| {
                        bad(d, t, &format!("vertex index out of range ({n} vertices)"))
                    })?;
                z as u32
            } else {
                *st.verts
                    .get(k as usize - 1)
                    .ok_or_else(|| bad(d, t, "vertex FIFO position beyond its entries"))?
            };
            st.last = i64::from(z);
            st.touch(z);
            Ok(z)
        };
        let kind = d.uint(&mut m[0])?;
        let tri = if kind == 0 {
            let a = vertex(d, m, &mut st)?;
            let b = vertex(d, m, &mut st)?;
            let c = vertex(d, m, &mut st)?;
            st.push_edges(&[(a, b), (b, c), (c, a)]);
            [a, b, c]
        } else {
            let (p, q) = *st
                .edges
                .get(kind as usize - 1)
                .ok_or_else(|| bad(d, t, "edge FIFO position beyond its entries"))?;
            let (a, b) = (q, p);
            st.last = i64::from(b);
            let c = vertex(d, m, &mut st)?;
            st.push_edges(&[(b, c), (c, a)]);
            [a, b, c]
        };
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            return Err(bad(d, t, "repeats a vertex"));
        }
        out.push(tri);
    }
    Ok(out)
}

/// The encoder's order: triangles depth-first over shared edges (lowest unvisited triangle
/// starts each component; neighbours pushed in edge order), each rotated, where one of its
/// edges reversed is in the coder's edge FIFO, so that edge comes first. Winding is kept.
pub fn canonical_order(triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let mut by_edge: std::collections::HashMap<(u32, u32), Vec<usize>> = Default::default();
    for (i, t) in triangles.iter().enumerate() {
        for r in 0..3 {
            by_edge
                .entry(key(t[r], t[(r + 1) % 3]))
                .or_default()
                .push(i);
        }
    }
    let mut seen = vec![false; triangles.len()];
    let mut order = Vec::with_capacity(triangles.len());
    for s in 0..triangles.len() {
        if seen[s] {
            continue;
        }
        let mut stack = vec![s];
        while let Some(i) = stack.pop() {
            if seen[i] {
                continue;
            }
            seen[i] = true;
            order.push(i);
            let t = triangles[i];
            for r in (0..3).rev() {
                for &j in &by_edge[&key(t[r], t[(r + 1) % 3])] {
                    if !seen[j] {
                        stack.push(j);
                    }
                }
            }
        }
    }
    let mut st = State::default();
    order
        .into_iter()
        .map(|i| {
            let t = triangles[i];
            let hit = (0..3).find(|&r| st.edge_of(t[r], t[(r + 1) % 3]).is_some());
            let r = hit.unwrap_or(0);
            let [a, b, c] = [t[r], t[(r + 1) % 3], t[(r + 2) % 3]];
            if hit.is_some() {
                st.touch(c);
                st.push_edges(&[(b, c), (c, a)]);
            } else {
                for z in [a, b, c] {
                    st.touch(z);
                }
                st.push_edges(&[(a, b), (b, c), (c, a)]);
            }
            [a, b, c]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::entropy;

    #[test]
    fn canonical_order_round_trips_and_keeps_the_triangle_set() {
        // A 12 × 12 grid of quads, two triangles each, in a scrambled order.
        let w = 13u32;
        let mut tris = Vec::new();
        for y in 0..12 {
            for x in 0..12 {
                let v = y * w + x;
                tris.push([v, v + 1, v + w + 1]);
                tris.push([v, v + w + 1, v + w]);
            }
        }
        let mut scrambled: Vec<[u32; 3]> = (0..tris.len())
            .map(|i| tris[(i * 97) % tris.len()])
            .collect();
        scrambled.dedup();
        let canon = canonical_order(&scrambled);
        let norm = |t: &[u32; 3]| {
            let r = (0..3).min_by_key(|&r| t[r]).unwrap();
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        };
        let mut a: Vec<_> = scrambled.iter().map(norm).collect();
        let mut b: Vec<_> = canon.iter().map(norm).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b, "same triangles, same windings");
        let mut enc = Encoder::new();
        let mut m = entropy::models(CONTEXTS);
        encode(&mut enc, &mut m, &canon);
        let bytes = enc.finish();
        let mut d = Decoder::new(&bytes, 0).unwrap();
        let mut m = entropy::models(CONTEXTS);
        assert_eq!(
            decode(&mut d, &mut m, canon.len(), (w * w) as usize).unwrap(),
            canon
        );
        d.end().unwrap();
        // Most triangles continue an edge: under a byte each even while the models learn.
        assert!(
            bytes.len() < canon.len(),
            "{} bytes for {} triangles",
            bytes.len(),
            canon.len()
        );
        // An index beyond n is an error, not a panic.
        let mut d = Decoder::new(&bytes, 0).unwrap();
        let mut m = entropy::models(CONTEXTS);
        assert!(decode(&mut d, &mut m, canon.len(), 5).is_err());
    }
}
