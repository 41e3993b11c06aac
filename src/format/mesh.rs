//! Triangle connectivity and output-map coding of container 2 (spec/FORMAT.md §4.2). Each
//! triangle either continues an edge of a recent triangle (an edge FIFO) and adds one vertex,
//! or gives three; the previous triangle's kinds choose the models. A vertex is the *next*
//! one in numbering order (free when welded vertices are numbered by first use, as the
//! reference encoder numbers them), a neighbour of the shared edge in the triangles coded so
//! far, a recent vertex (a vertex FIFO), or an explicit index. The output map then names each
//! output vertex's welded vertex: the lowest one not yet named, a neighbour of the previous
//! one (unnamed ones first), the previous one, or an explicit index. All in the range coder
//! of [`crate::entropy`].
//!
//! `write` and `read` frame it as the `MESH` section: the rest grid's step and origin,
//! then the range-coded triangles and map.
//!
//! The coder codes any triangle list and numbering exactly as given; [`canonical_order`] and
//! [`first_use_order`] are the encoder's choices that make it cheap. ICT-FaceKit (52,220
//! triangles, 26,719 output vertices): 31.1 kB for triangles (12.4 kB) and map (18.7 kB),
//! against 41.4 kB with one model per kind, 55.6 kB with a depth-first order as well, 67.3 kB
//! with container 2.0's first coder and 93.8 kB for sorted triangle deltas through zstd -19.

use super::head::Head;
use super::{FileModel, check_symbols, sec};
use crate::entropy::{self, Decoder, Encoder, IntModel, Weights};
use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;
use std::collections::VecDeque;

/// Entries in each FIFO.
pub const FIFO: usize = 16;
/// Neighbours remembered per vertex (later ones are not added: a hostile fan cannot make the
/// coder quadratic).
pub const ADJ: usize = 16;
/// First of the six triangle-kind models, chosen by `3·pk + pt`: `pk` is 0 when the previous
/// triangle named an edge and took the *next* vertex, else 1; `pt` is `min(k − 1, 2)` for its
/// edge kind k, or 2 after a triangle of three (and at the start).
pub const TRIANGLE_KIND: usize = 0;
/// First of the six models of a vertex kind across an edge, chosen by `2·tk + pk`, with
/// `tk = min(k − 1, 2)` for the triangle's own edge kind k.
pub const ACROSS_KIND: usize = 6;
/// The model of a vertex kind in a triangle of three.
pub const THREE_KIND: usize = 12;
/// First of the three neighbour-position models, chosen by `tk`.
pub const NEIGHBOUR: usize = 13;
/// The vertex-FIFO position model.
pub const VERTEX_FIFO: usize = 16;
/// The explicit-index model.
pub const EXPLICIT: usize = 17;
/// The map-kind model of an output vertex that follows a change of welded vertex (or is
/// the first); after r ≥ 1 repeats of the previous one, [`MAP_REPEAT`]` + min(r, 7) − 1`.
pub const MAP_KIND: usize = 18;
/// The map's neighbour-position model.
pub const MAP_NEIGHBOUR: usize = 19;
/// The map's explicit-index model.
pub const MAP_EXPLICIT: usize = 20;
/// First of the seven map-kind models chosen by the run of repeats before the output vertex
/// (1 … 7 or more): welded vertices split at seams repeat a few times each, and the run's
/// models learn how often (AnimatedMorphSphere with `--reorder`: the map of 1,876 output
/// vertices onto 482 welded ones, 3 repeats each for most; `MESH` 357 → 186 bytes).
pub const MAP_REPEAT: usize = 21;
/// First of the 81 models mixed with a vertex-across-an-edge kind's, chosen by
/// [`valence`] of the edge's two vertices (`b`, `a`): in a spiral, a fan closes when its
/// centre has all its neighbours, so how many each has met tells a new vertex from a
/// closing one (ICT-FaceKit's triangles: 9 % fewer bytes).
pub const VALENCE: usize = 28;
/// [`valence`]'s values are below this; a triangle kind after an empty edge FIFO takes it.
pub const NO_EDGE: usize = 81;
/// First of the 82 models mixed with a triangle kind's: [`valence`] of the edge FIFO's
/// first entry, or [`NO_EDGE`] when the FIFO is empty.
pub const TRIANGLE_VALENCE: usize = VALENCE + NO_EDGE;
/// Models the coder uses (spec §4.2's C0 … C190, in the order of the constants above).
pub const CONTEXTS: usize = TRIANGLE_VALENCE + NO_EDGE + 1;

/// The kind model `kind` (below [`VALENCE`]) and the valence model `valence` (from it),
/// in the order they are mixed (spec §4.2).
fn mixed_pair(m: &mut [IntModel], kind: usize, valence: usize) -> [&mut IntModel; 2] {
    let (lo, hi) = m.split_at_mut(VALENCE);
    [&mut lo[kind], &mut hi[valence - VALENCE]]
}

/// The offset of the valence model for vertices that have met `p` and `q` neighbours
/// (spec §4.2): `9·min(p, 8) + min(q, 8)`.
pub fn valence(p: usize, q: usize) -> usize {
    9 * p.min(8) + q.min(8)
}

/// The map-kind model after `run` repeats of the previous welded vertex (spec §4.2).
pub fn map_kind(run: usize) -> usize {
    match run {
        0 => MAP_KIND,
        r => MAP_REPEAT + r.min(7) - 1,
    }
}

/// Bytes per welded vertex the coder's state needs (adjacency, counts, map flags), for the
/// reader's memory budget.
pub const BYTES_PER_VERTEX: u64 = 4 * ADJ as u64 + 2;

/// Each vertex's first [`ADJ`] neighbours in coded triangles, in the order they were met.
#[derive(Debug)]
struct Adjacency {
    list: Vec<u32>,
    len: Vec<u8>,
}

impl Adjacency {
    fn new(n: usize) -> Self {
        Adjacency {
            list: vec![0; n * ADJ],
            len: vec![0; n],
        }
    }

    /// How many neighbours `v` has met (at most [`ADJ`]).
    fn count(&self, v: u32) -> usize {
        usize::from(self.len[v as usize])
    }

    fn of(&self, v: u32) -> &[u32] {
        let v = v as usize;
        &self.list[v * ADJ..v * ADJ + self.len[v] as usize]
    }

    fn link(&mut self, p: u32, q: u32) {
        let l = self.len[p as usize] as usize;
        if l < ADJ && !self.of(p).contains(&q) {
            self.list[p as usize * ADJ + l] = q;
            self.len[p as usize] += 1;
        }
    }

    fn add(&mut self, t: [u32; 3]) {
        for r in 0..3 {
            let (p, q) = (t[r], t[(r + 1) % 3]);
            self.link(p, q);
            self.link(q, p);
        }
    }
}

/// The vertices adjacent to b, then to a, each in reverse order of meeting, leaving out a,
/// b and repeats (at most 2·ADJ).
struct Candidates {
    v: [u32; 2 * ADJ],
    len: usize,
}

impl Candidates {
    fn none() -> Self {
        Candidates {
            v: [0; 2 * ADJ],
            len: 0,
        }
    }

    /// Most recently met first: in a spiral, the vertex that closes a fan was usually met
    /// last (ICT-FaceKit: 8 % fewer triangle bytes than in meeting order, with the same
    /// models).
    fn across(adj: &Adjacency, a: u32, b: u32) -> Self {
        let mut c = Candidates::none();
        for &x in adj.of(b).iter().rev().chain(adj.of(a).iter().rev()) {
            if x != a && x != b && !c.get().contains(&x) {
                c.v[c.len] = x;
                c.len += 1;
            }
        }
        c
    }

    /// The map's neighbours of `p`: its adjacency list, the vertices no output vertex has
    /// named yet first, then the named ones, each in list order. The next output vertex is
    /// more often a new welded vertex than a seam's second copy (ICT-FaceKit's map: 8 %
    /// fewer bytes than in list order, facecap's 29 %).
    fn unnamed_first(adj: &Adjacency, p: u32, named: &[bool]) -> Self {
        let mut c = Candidates::none();
        for pass in [false, true] {
            for &x in adj.of(p).iter().filter(|&&x| named[x as usize] == pass) {
                c.v[c.len] = x;
                c.len += 1;
            }
        }
        c
    }

    fn get(&self) -> &[u32] {
        &self.v[..self.len]
    }
}

/// The kind models of a vertex in a triangle of three.
const THREE: KindModels = KindModels {
    kind: THREE_KIND,
    neighbour: NEIGHBOUR,
    valence: None,
};

/// The coder's state, identical on both sides. `pk` and `pt` describe the previous
/// triangle and choose the next one's models, as [`TRIANGLE_KIND`] says.
#[derive(Debug)]
struct State {
    edges: VecDeque<(u32, u32)>,
    verts: VecDeque<u32>,
    last: i64,
    next: u64,
    adj: Adjacency,
    pk: usize,
    pt: usize,
    /// The mixers of the triangle kind and of the kind of a vertex across an edge.
    triangle_mix: Weights<2>,
    across_mix: Weights<2>,
}

/// How a vertex's kind is coded: in one model, or (across an edge) mixed with the model of
/// the edge's valences.
#[derive(Debug, Clone, Copy)]
struct KindModels {
    kind: usize,
    neighbour: usize,
    valence: Option<usize>,
}

impl State {
    fn new(n: usize) -> Self {
        State {
            edges: VecDeque::with_capacity(FIFO + 3),
            verts: VecDeque::with_capacity(FIFO + 1),
            last: 0,
            next: 0,
            adj: Adjacency::new(n),
            pk: 1,
            pt: 2,
            triangle_mix: Weights::default(),
            across_mix: Weights::default(),
        }
    }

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

    fn encode_vertex(
        &mut self,
        enc: &mut Encoder,
        m: &mut [IntModel],
        km: KindModels,
        cand: &Candidates,
        z: u32,
    ) -> u64 {
        let (k, j) = if u64::from(z) == self.next {
            (0, 0)
        } else if let Some(j) = cand.get().iter().position(|&x| x == z) {
            (1, j)
        } else if let Some(j) = self.verts.iter().position(|&v| v == z) {
            (2, j)
        } else {
            (3, 0)
        };
        match km.valence {
            None => enc.uint(&mut m[km.kind], k),
            Some(v) => enc.uint_mixed(&mut mixed_pair(m, km.kind, v), &mut self.across_mix, k),
        }
        match k {
            0 => self.next += 1,
            1 => enc.uint(&mut m[km.neighbour], j as u64),
            2 => enc.uint(&mut m[VERTEX_FIFO], j as u64),
            _ => enc.int(&mut m[EXPLICIT], i64::from(z) - self.last),
        }
        self.last = i64::from(z);
        self.touch(z);
        k
    }

    fn decode_vertex(
        &mut self,
        d: &mut Decoder<'_>,
        m: &mut [IntModel],
        km: KindModels,
        cand: &Candidates,
        n: usize,
    ) -> std::result::Result<(u32, u64), String> {
        let neighbour = km.neighbour;
        let k = match km.valence {
            None => d.uint(&mut m[km.kind]),
            Some(v) => d.uint_mixed(&mut mixed_pair(m, km.kind, v), &mut self.across_mix),
        }
        .map_err(|e| e.to_string())?;
        let z = match k {
            0 => {
                let z = self.next;
                if z >= n as u64 {
                    return Err(format!("next vertex {z} beyond the {n} vertices"));
                }
                self.next += 1;
                z as u32
            }
            1 => {
                let j = d.uint(&mut m[neighbour]).map_err(|e| e.to_string())?;
                *cand
                    .get()
                    .get(j as usize)
                    .ok_or("neighbour position beyond the edge's neighbours")?
            }
            2 => {
                let k = d.uint(&mut m[VERTEX_FIFO]).map_err(|e| e.to_string())?;
                *self
                    .verts
                    .get(k as usize)
                    .ok_or("vertex FIFO position beyond its entries")?
            }
            3 => {
                let x = d.int(&mut m[EXPLICIT]).map_err(|e| e.to_string())?;
                let z = self
                    .last
                    .checked_add(x)
                    .filter(|&z| z >= 0 && (z as u64) < n as u64)
                    .ok_or_else(|| format!("vertex index out of range ({n} vertices)"))?;
                z as u32
            }
            k => return Err(format!("vertex kind {k} (0 to 3 are defined)")),
        };
        self.last = i64::from(z);
        self.touch(z);
        Ok((z, k))
    }

    /// The two models of the next triangle's kind: by the previous triangle, and by the
    /// valences of the edge FIFO's first entry.
    fn triangle_models(&self) -> (usize, usize) {
        let v = match self.edges.front() {
            Some(&(p, q)) => valence(self.adj.count(p), self.adj.count(q)),
            None => NO_EDGE,
        };
        (TRIANGLE_KIND + 3 * self.pk + self.pt, TRIANGLE_VALENCE + v)
    }

    fn encode_triangle_kind(&mut self, enc: &mut Encoder, m: &mut [IntModel], k: u64) {
        let (t, v) = self.triangle_models();
        enc.uint_mixed(&mut mixed_pair(m, t, v), &mut self.triangle_mix, k);
    }

    fn decode_triangle_kind(&mut self, d: &mut Decoder<'_>, m: &mut [IntModel]) -> Result<u64> {
        let (t, v) = self.triangle_models();
        d.uint_mixed(&mut mixed_pair(m, t, v), &mut self.triangle_mix)
    }

    /// The models of a vertex across FIFO edge kind `k` (≥ 1) from `a` to `b`: its kind
    /// (mixed with the valence model of b and a) and its neighbour position.
    fn across_models(&self, k: u64, a: u32, b: u32) -> KindModels {
        let tk = (k - 1).min(2) as usize;
        KindModels {
            kind: ACROSS_KIND + 2 * tk + self.pk,
            neighbour: NEIGHBOUR + tk,
            valence: Some(VALENCE + valence(self.adj.count(b), self.adj.count(a))),
        }
    }

    /// After a triangle across edge kind `k` whose vertex had kind `vk` (or, with `k = 0`, a
    /// triangle of three).
    fn after(&mut self, k: u64, vk: u64) {
        if k == 0 {
            (self.pk, self.pt) = (1, 2);
        } else {
            self.pk = usize::from(vk != 0);
            self.pt = (k - 1).min(2) as usize;
        }
    }
}

/// Codes `triangles` (in the order and rotation given) over `n` vertices, then `map`, the
/// welded vertex of each output vertex.
pub fn encode(
    enc: &mut Encoder,
    m: &mut [IntModel],
    triangles: &[[u32; 3]],
    map: &[u32],
    n: usize,
) {
    let mut st = State::new(n);
    for &[a, b, c] in triangles {
        match st.edge_of(a, b) {
            Some(k) => {
                let k = 1 + k as u64;
                st.encode_triangle_kind(enc, m, k);
                let cand = Candidates::across(&st.adj, a, b);
                st.last = i64::from(b);
                let vk = st.encode_vertex(enc, m, st.across_models(k, a, b), &cand, c);
                st.push_edges(&[(b, c), (c, a)]);
                st.after(k, vk);
            }
            None => {
                st.encode_triangle_kind(enc, m, 0);
                for z in [a, b, c] {
                    st.encode_vertex(enc, m, THREE, &Candidates::none(), z);
                }
                st.push_edges(&[(a, b), (b, c), (c, a)]);
                st.after(0, 0);
            }
        }
        st.adj.add([a, b, c]);
    }
    let mut named = vec![false; n];
    let mut lowest = 0usize;
    let mut prev: Option<u32> = None;
    let mut run = 0;
    for &z in map {
        let kind = map_kind(run);
        run = if prev == Some(z) { run + 1 } else { 0 };
        if z as usize == lowest {
            enc.uint(&mut m[kind], 0);
        } else if prev == Some(z) {
            enc.uint(&mut m[kind], 2);
        } else if let Some(j) = prev.and_then(|p| {
            let list = Candidates::unnamed_first(&st.adj, p, &named);
            list.get().iter().position(|&x| x == z)
        }) {
            enc.uint(&mut m[kind], 1);
            enc.uint(&mut m[MAP_NEIGHBOUR], j as u64);
        } else {
            enc.uint(&mut m[kind], 3);
            enc.int(
                &mut m[MAP_EXPLICIT],
                i64::from(z) - prev.map_or(0, |p| i64::from(p) + 1),
            );
        }
        named[z as usize] = true;
        while lowest < n && named[lowest] {
            lowest += 1;
        }
        prev = Some(z);
    }
}

/// Decodes `count` triangles over `n` vertices and the map of `outputs` output vertices.
///
/// # Errors
/// A kind or position beyond what is defined or present, an index outside `0..n`, a triangle
/// that repeats a vertex, a welded vertex no output vertex names, or the stream ending early.
pub fn decode(
    d: &mut Decoder<'_>,
    m: &mut [IntModel],
    count: usize,
    n: usize,
    outputs: usize,
) -> Result<(Vec<[u32; 3]>, Vec<u32>)> {
    let mut st = State::new(n);
    let mut out = Vec::with_capacity(count);
    for t in 0..count {
        let at = d.position();
        let bad = |what: String| {
            Error::format(at, K::InvalidValue, format!("MESH: triangle {t}: {what}"))
        };
        let kind = st.decode_triangle_kind(d, m)?;
        let tri = if kind == 0 {
            let none = Candidates::none();
            let three = THREE;
            let (a, _) = st.decode_vertex(d, m, three, &none, n).map_err(bad)?;
            let (b, _) = st.decode_vertex(d, m, three, &none, n).map_err(bad)?;
            let (c, _) = st.decode_vertex(d, m, three, &none, n).map_err(bad)?;
            st.push_edges(&[(a, b), (b, c), (c, a)]);
            st.after(0, 0);
            [a, b, c]
        } else {
            let (p, q) = *st
                .edges
                .get(kind as usize - 1)
                .ok_or_else(|| bad("edge FIFO position beyond its entries".into()))?;
            let (a, b) = (q, p);
            let cand = Candidates::across(&st.adj, a, b);
            st.last = i64::from(b);
            let models = st.across_models(kind, a, b);
            let (c, vk) = st.decode_vertex(d, m, models, &cand, n).map_err(bad)?;
            st.push_edges(&[(b, c), (c, a)]);
            st.after(kind, vk);
            [a, b, c]
        };
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            return Err(bad("repeats a vertex".into()));
        }
        st.adj.add(tri);
        out.push(tri);
    }
    let mut map = Vec::with_capacity(outputs);
    let mut named = vec![false; n];
    let mut lowest = 0usize;
    let mut prev: Option<u32> = None;
    let mut run = 0;
    for o in 0..outputs {
        let at = d.position();
        let bad = |what: &str| {
            Error::format(
                at,
                K::InvalidValue,
                format!("MESH: output vertex {o}: {what}"),
            )
        };
        let z = match d.uint(&mut m[map_kind(run)])? {
            0 if lowest < n => lowest as u32,
            0 => return Err(bad("every welded vertex is already named")),
            1 => {
                let p = prev.ok_or_else(|| bad("a neighbour of no previous vertex"))?;
                let j = d.uint(&mut m[MAP_NEIGHBOUR])?;
                *Candidates::unnamed_first(&st.adj, p, &named)
                    .get()
                    .get(j as usize)
                    .ok_or_else(|| bad("neighbour position beyond the vertex's neighbours"))?
            }
            2 => prev.ok_or_else(|| bad("repeats no previous vertex"))?,
            3 => {
                let base = prev.map_or(0, |p| i64::from(p) + 1);
                let z = base
                    .checked_add(d.int(&mut m[MAP_EXPLICIT])?)
                    .filter(|&z| z >= 0 && (z as u64) < n as u64)
                    .ok_or_else(|| bad(&format!("maps outside the {n} welded vertices")))?;
                z as u32
            }
            k => return Err(bad(&format!("map kind {k} (0 to 3 are defined)"))),
        };
        named[z as usize] = true;
        while lowest < n && named[lowest] {
            lowest += 1;
        }
        run = if prev == Some(z) { run + 1 } else { 0 };
        map.push(z);
        prev = Some(z);
    }
    if let Some(w) = named.iter().position(|s| !s) {
        return Err(Error::format(
            d.position(),
            K::InvalidValue,
            format!("MESH: welded vertex {w} has no output vertex"),
        ));
    }
    Ok((out, map))
}

/// The encoder's numbering: welded vertices in the order `triangles` first use them
/// (vertices in no triangle after, in their own order), as `new_of_old`. With it every
/// vertex a triangle introduces is the coder's *next* vertex.
pub fn first_use_order(triangles: &[[u32; 3]], n: usize) -> Vec<u32> {
    let mut new_of_old = vec![u32::MAX; n];
    let mut next = 0u32;
    for t in triangles {
        for &v in t {
            if new_of_old[v as usize] == u32::MAX {
                new_of_old[v as usize] = next;
                next += 1;
            }
        }
    }
    for x in new_of_old.iter_mut().filter(|x| **x == u32::MAX) {
        *x = next;
        next += 1;
    }
    new_of_old
}

/// The encoder's order, a spiral over shared edges: each next triangle is the unvisited one
/// across the most useful edge of the coder's edge FIFO (entry 1, the edge the last
/// triangle left on the far side of its new vertex, then entry 0, then the rest in order),
/// rotated so that edge comes first. With no such edge it is the one across the most
/// recently pushed edge that still has one (coded with three vertices), and then the lowest
/// unvisited triangle (a new component). Winding is kept.
///
/// Following the FIFO keeps the coded region's boundary short, so a triangle's third vertex
/// is usually new or a neighbour of its edge. On ICT-FaceKit the triangles took 20.9 kB
/// instead of 34.7 kB with the depth-first order this replaced, before the coder gained its
/// per-triangle models (12.4 kB now).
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
    // The unvisited triangle that holds the FIFO edge (p, q) as (q, p), rotated to start
    // with it: exactly what the coder's `edge_of` finds.
    let across = |seen: &[bool], (p, q): (u32, u32)| -> Option<(usize, [u32; 3])> {
        by_edge[&key(p, q)].iter().find_map(|&j| {
            let t = triangles[j];
            (0..3)
                .find(|&r| !seen[j] && t[r] == q && t[(r + 1) % 3] == p)
                .map(|r| (j, [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]))
        })
    };
    let mut seen = vec![false; triangles.len()];
    let mut order = Vec::with_capacity(triangles.len());
    // Only the FIFOs matter here, so the state needs no vertices.
    let mut st = State::new(0);
    let mut pushed: Vec<(u32, u32)> = Vec::new();
    let mut lowest = 0;
    while order.len() < triangles.len() {
        let preference = [1, 0].into_iter().chain(2..st.edges.len());
        let mut pick = preference
            .filter(|&k| k < st.edges.len())
            .find_map(|k| across(&seen, st.edges[k]));
        while pick.is_none() {
            let Some(e) = pushed.pop() else { break };
            pick = across(&seen, e);
        }
        let (j, t) = pick.unwrap_or_else(|| {
            while seen[lowest] {
                lowest += 1;
            }
            (lowest, triangles[lowest])
        });
        seen[j] = true;
        // A triangle reached off the FIFO may still share a FIFO edge with a different
        // winding of its neighbour; rotate onto whatever edge the coder will find.
        let hit = (0..3).find(|&r| st.edge_of(t[r], t[(r + 1) % 3]).is_some());
        let r = hit.unwrap_or(0);
        let [a, b, c] = [t[r], t[(r + 1) % 3], t[(r + 2) % 3]];
        // The edges the coder pushes: the two new ones, or all three of a triangle of three.
        let edges: &[(u32, u32)] = if hit.is_some() {
            &[(b, c), (c, a)]
        } else {
            &[(a, b), (b, c), (c, a)]
        };
        st.push_edges(edges);
        pushed.extend_from_slice(edges);
        order.push([a, b, c]);
    }
    order
}

/// `triangles` in their own order, each rotated onto the connectivity coder's edge FIFO where
/// it shares an edge with it (the most recent such edge), so the coder names it across that
/// edge. The encoder's alternative to [`canonical_order`] where the output vertices follow the
/// triangles' first use (the synthetic peer-dev face: its map costs 21 bytes this way, 364 in
/// the spiral's numbering).
pub fn fifo_rotated(triangles: &[[u32; 3]], n: usize) -> Vec<[u32; 3]> {
    let mut st = State::new(n);
    let mut out = Vec::with_capacity(triangles.len());
    for &t in triangles {
        let across = (0..3)
            .filter_map(|r| {
                let u = [t[r], t[(r + 1) % 3], t[(r + 2) % 3]];
                st.edge_of(u[0], u[1]).map(|k| (k, u))
            })
            .min_by_key(|x| x.0);
        let [a, b, c] = across.map_or(t, |x| x.1);
        if across.is_some() {
            st.push_edges(&[(b, c), (c, a)]);
        } else {
            st.push_edges(&[(a, b), (b, c), (c, a)]);
        }
        out.push([a, b, c]);
    }
    out
}

/// Bytes of the range-coded triangles and map when the welded vertices are numbered in the
/// first use of `triangles` (as the encoder numbers them), `map` being in `triangles`'
/// numbering.
pub fn coded_len(triangles: &[[u32; 3]], map: &[u32], n: usize) -> usize {
    let order = first_use_order(triangles, n);
    let t: Vec<[u32; 3]> = triangles
        .iter()
        .map(|t| t.map(|v| order[v as usize]))
        .collect();
    let m: Vec<u32> = map.iter().map(|&w| order[w as usize]).collect();
    let mut enc = Encoder::new();
    let mut mo = entropy::models(CONTEXTS);
    encode(&mut enc, &mut mo, &t, &m, n);
    enc.finish().len()
}

/// The `MESH` section of `model`: position step, grid origin, then triangles and map.
pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut p = Vec::new();
    p.extend_from_slice(&model.positions.step.to_le_bytes());
    for o in model.origin {
        p.extend_from_slice(&o.to_le_bytes());
    }
    let mut enc = Encoder::new();
    let mut mo = entropy::models(CONTEXTS);
    encode(
        &mut enc,
        &mut mo,
        &model.triangles,
        &model.map,
        model.welded_count(),
    );
    p.extend_from_slice(&enc.finish());
    sec(*b"MESH", true, p, Compression::None)
}

/// What `MESH` holds.
pub(super) struct Mesh {
    /// Rest grid step (> 0).
    pub step: f64,
    /// Rest grid origin.
    pub origin: [f64; 3],
    /// Triangles over welded vertices, in the file's numbering.
    pub triangles: Vec<[u32; 3]>,
    /// Output vertex → welded vertex.
    pub map: Vec<u32>,
}

/// Reads `MESH`. The counts are checked against what the range-coded bytes can hold before
/// anything is allocated for them (two symbols at least per triangle, one per output vertex).
pub(super) fn read(ms: &SectionIn, h: &Head) -> Result<Mesh> {
    let mut r = Reader::new(&ms.payload, ms.offset, "MESH");
    let step = r.f64()?;
    if !(step > 0.0) {
        return Err(r.error("position step must be positive"));
    }
    let origin = [r.f64()?, r.f64()?, r.f64()?];
    let symbols = 2 * u64::from(h.tri_count) + u64::from(h.vertex_count);
    check_symbols(&r, symbols, r.remaining(), "triangle and map symbols")?;
    let base = r.offset();
    let mut d = Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut mo = entropy::models(CONTEXTS);
    let (triangles, map) = decode(
        &mut d,
        &mut mo,
        h.tri_count as usize,
        h.n,
        h.vertex_count as usize,
    )?;
    d.end()?;
    Ok(Mesh {
        step,
        origin,
        triangles,
        map,
    })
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
        let n = (w * w) as usize;
        // Output vertices: every welded vertex once, a few twice (seams), out of order.
        let map: Vec<u32> = (0..n as u32)
            .chain([5, 77, 3])
            .map(|v| (v * 31) % n as u32)
            .collect();
        let mut enc = Encoder::new();
        let mut m = entropy::models(CONTEXTS);
        encode(&mut enc, &mut m, &canon, &map, n);
        let bytes = enc.finish();
        let mut d = Decoder::new(&bytes, 0).unwrap();
        let mut m = entropy::models(CONTEXTS);
        assert_eq!(
            decode(&mut d, &mut m, canon.len(), n, map.len()).unwrap(),
            (canon.clone(), map.clone())
        );
        d.end().unwrap();
        // An index beyond n is an error, not a panic.
        let mut d = Decoder::new(&bytes, 0).unwrap();
        let mut m = entropy::models(CONTEXTS);
        assert!(decode(&mut d, &mut m, canon.len(), 5, map.len()).is_err());

        // Numbered by first use, every vertex a triangle introduces is the next one: the
        // grid's triangles with their map cost under a byte a triangle while the models
        // learn, and less than as numbered.
        let order = first_use_order(&canon, n);
        let renumbered: Vec<[u32; 3]> =
            canon.iter().map(|t| t.map(|v| order[v as usize])).collect();
        let identity: Vec<u32> = (0..n as u32).collect();
        let mut enc = Encoder::new();
        let mut m = entropy::models(CONTEXTS);
        encode(&mut enc, &mut m, &renumbered, &identity, n);
        let small = enc.finish();
        assert!(
            small.len() < canon.len(),
            "{} bytes for {} triangles",
            small.len(),
            canon.len()
        );
        assert!(small.len() < bytes.len());
    }

    #[test]
    fn first_use_order_is_a_permutation_that_puts_isolated_vertices_last() {
        // 4, 2, 0 and 5 in first use; 1, 3 and 6 in no triangle, after them in their order.
        let order = first_use_order(&[[4, 2, 0], [2, 4, 5]], 7);
        assert_eq!(order, vec![2, 4, 1, 5, 0, 3, 6]);
    }

    #[test]
    fn fifo_rotation_keeps_each_triangle_and_a_row_major_grid_codes_smaller_in_its_own_order() {
        // A 20 × 20 grid numbered row by row, its triangles listed row by row, the output
        // vertices in the same order: the source's order names every vertex as it comes.
        let k = 20u32;
        let tris = crate::mesh::grid_triangles(k);
        let n = (k * k) as usize;
        let own = fifo_rotated(&tris, n);
        assert_eq!(own.len(), tris.len());
        for (t, u) in tris.iter().zip(&own) {
            assert!(
                (0..3).any(|r| [t[r], t[(r + 1) % 3], t[(r + 2) % 3]] == *u),
                "{u:?} is not a rotation of {t:?}"
            );
        }
        let map: Vec<u32> = (0..k * k).collect();
        let (a, b) = (
            coded_len(&own, &map, n),
            coded_len(&canonical_order(&tris), &map, n),
        );
        assert!(a < b, "own order {a} bytes, spiral {b}");
        // Each triangle after the first is named across a FIFO edge in its own order: far
        // below the three explicit vertices of an unrotated list.
        assert!(a < tris.len() / 2, "{a} bytes for {} triangles", tris.len());
    }
}
