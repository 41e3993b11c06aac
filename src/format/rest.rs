//! `REST` (spec/FORMAT.md §4.3): the welded rest positions' grid integers, range coded in
//! the traversal order or their prediction order (the vertex with the most decoded
//! neighbours next), each predicted from the parallelograms of its decoded neighbours.

use super::{FileModel, check_symbols, neighbour_lists, parent_value, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::nearest::NearestPoint;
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
    /// The mirror's models (spec §4.3): the kind by context (12), the explicit partner, and
    /// the three sets and the mixer of the values a reflection predicts.
    kinds: Vec<entropy::IntModel>,
    explicit: entropy::IntModel,
    mirrored: Vec<entropy::IntModel>,
    agreement: Vec<entropy::IntModel>,
    mirrored_around: Vec<entropy::IntModel>,
    mirrored_weights: entropy::Weights<3>,
    /// The copies' models (spec §4.3): the kind by context (12), the explicit partner, and
    /// the values a copy predicts, by axis and whether the partner was explicit (6).
    copy_kinds: Vec<entropy::IntModel>,
    copy_explicit: entropy::IntModel,
    copied: Vec<entropy::IntModel>,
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
            kinds: entropy::models(12),
            explicit: entropy::IntModel::default(),
            mirrored: entropy::models(6),
            agreement: entropy::models(90),
            mirrored_around: entropy::models(36),
            mirrored_weights: entropy::Weights::default(),
            copy_kinds: entropy::models(12),
            copy_explicit: entropy::IntModel::default(),
            copied: entropy::models(6),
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

    /// The three models `c` names, in the order they are mixed, and the mixer: §4.3's
    /// `R`, `S`, `N` and `X` for a value the parallelograms predict, the mirror's `R'`,
    /// `A`, `N'` and `X'` for one a reflection or a projection predicts.
    fn models(
        &mut self,
        c: [usize; 3],
        mirrored: bool,
    ) -> ([&mut entropy::IntModel; 3], &mut entropy::Weights<3>) {
        if mirrored {
            (
                [
                    &mut self.mirrored[c[0]],
                    &mut self.agreement[c[1]],
                    &mut self.mirrored_around[c[2]],
                ],
                &mut self.mirrored_weights,
            )
        } else {
            (
                [
                    &mut self.roots[c[0]],
                    &mut self.spread[c[1]],
                    &mut self.around[c[2]],
                ],
                &mut self.weights,
            )
        }
    }

    fn encode(&mut self, enc: &mut entropy::Encoder, (c, m): ([usize; 3], bool), i: usize, x: i64) {
        let (mut ms, w) = self.models(c, m);
        enc.int_mixed(&mut ms, w, x);
        self.coded[i] = x.unsigned_abs();
    }

    fn decode(
        &mut self,
        d: &mut entropy::Decoder,
        (c, m): ([usize; 3], bool),
        i: usize,
    ) -> Result<i64> {
        let (mut ms, w) = self.models(c, m);
        let x = d.int_mixed(&mut ms, w)?;
        self.coded[i] = x.unsigned_abs();
        Ok(x)
    }
}

/// A rest mirror (spec §4.3): the plane `n·x = d/2` in grid units, with integer normal `n`
/// (each |n_a| < 2^20, not all 0) and offset `d` (|d| < 2^62). A face, a character or a
/// robot is modelled symmetric: a vertex whose mirror partner is decoded is predicted by
/// its partner's reflection (ICT-FaceKit's rest is symmetric to the bit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RestMirror {
    /// The plane's normal, in grid units.
    pub normal: [i64; 3],
    /// Twice `n·x` at any point x of the plane (the plane is `n·x = d/2`).
    pub d: i64,
}

/// |n_a| MUST be below this (spec §4.3).
const NORMAL_LIMIT: i64 = 1 << 20;
/// |d| MUST be below this (spec §4.3).
const OFFSET_LIMIT: i64 = 1 << 62;
/// Reflections and projections are clamped to ±2^60 (spec §4.3): predictions only, and far
/// beyond any decoded |q| < 2^52.
const IMAGE_LIMIT: i128 = 1 << 60;
/// At most this many neighbour-list entries of partners are read for a vertex's
/// candidates (spec §4.3), so a vertex of huge valence costs bounded work.
const CANDIDATE_REACH: usize = 256;

/// `a / b` rounded to nearest, halves toward +∞ (b > 0): `⌊(2a + b) / (2b)⌋`.
fn round_div(a: i128, b: i128) -> i128 {
    (2 * a + b).div_euclid(2 * b)
}

impl RestMirror {
    /// `2·n·x − d`, exact: |x| < 2^61 keeps it within 2^84.
    fn side(&self, x: &[i64; 3]) -> i128 {
        2 * (0..3)
            .map(|a| i128::from(self.normal[a]) * i128::from(x[a]))
            .sum::<i128>()
            - i128::from(self.d)
    }

    fn norm2(&self) -> i128 {
        self.normal
            .iter()
            .map(|&c| i128::from(c) * i128::from(c))
            .sum()
    }

    /// `x`'s image across the plane: `x_a − round((2·n·x − d)·n_a / |n|²)` on each axis,
    /// clamped to ±2^60.
    pub fn reflect(&self, x: [i64; 3]) -> [i64; 3] {
        self.toward(x, 1)
    }

    /// `x` moved onto the plane: `x_a − round((2·n·x − d)·n_a / (2·|n|²))`, clamped.
    fn project(&self, x: [i64; 3]) -> [i64; 3] {
        self.toward(x, 2)
    }

    fn toward(&self, x: [i64; 3], div: i128) -> [i64; 3] {
        // |x| < 2^61 (parallelogram means of |q| < 2^52 are within 3·2^52; images are
        // clamped to 2^60): the side is within 2^84, times n_a within 2^104.
        let x = x.map(|c| c.clamp(-(1 << 60), 1 << 60));
        let (t, nn) = (self.side(&x), div * self.norm2());
        std::array::from_fn(|a| {
            (i128::from(x[a]) - round_div(t * i128::from(self.normal[a]), nn))
                .clamp(-IMAGE_LIMIT, IMAGE_LIMIT) as i64
        })
    }

    /// The block after the order kind: `svarint n_0, n_1, n_2, d`.
    fn write(&self, o: &mut Vec<u8>) {
        for &c in &self.normal {
            crate::quant::put_svarint(o, c);
        }
        crate::quant::put_svarint(o, self.d);
    }

    fn read(r: &mut Reader<'_>) -> Result<RestMirror> {
        let normal = [r.svarint()?, r.svarint()?, r.svarint()?];
        if normal
            .iter()
            .any(|c| c.unsigned_abs() >= NORMAL_LIMIT as u64)
        {
            return Err(r.error(format!(
                "mirror normal {normal:?}: a component is 2^20 or more from 0"
            )));
        }
        if normal == [0; 3] {
            return Err(r.error("mirror normal is zero"));
        }
        let d = r.svarint()?;
        if d.unsigned_abs() >= OFFSET_LIMIT as u64 {
            return Err(r.error(format!("mirror offset {d} is 2^62 or more from 0")));
        }
        Ok(RestMirror { normal, d })
    }
}

/// The mirror kinds of a vertex (spec §4.3): predicted by the parallelograms; by its own
/// projection onto the plane (a vertex on it); by an explicit earlier vertex's reflection;
/// or by candidate `k − 3`'s.
const KIND_NONE: u64 = 0;
const KIND_SELF: u64 = 1;
const KIND_EXPLICIT: u64 = 2;
const KIND_CANDIDATE: u64 = 3;

/// The decoder's (and writer's) state of a mirrored `REST` (spec §4.3): each vertex's
/// partner once known, the sorted neighbour lists candidates are read from, and a stamp
/// that dedupes a vertex's candidates.
struct MirrorState<'a> {
    mirror: RestMirror,
    partner: Vec<u32>,
    start: &'a [usize],
    list: &'a [u32],
    stamp: Vec<u32>,
    /// Where a candidate stamped for the current vertex sits in its list.
    slot: Vec<u32>,
}

/// Every vertex's sorted neighbour list as CSR ([`neighbour_lists`]): starts, entries.
type NeighbourLists = (Vec<usize>, Vec<u32>);

/// A candidate partner (spec §4.3): how many paired neighbours reach it (sorted most
/// first), its reflection's squared distance from the prediction, its index.
type Candidate = (Reverse<u32>, i128, u32);

impl<'a> MirrorState<'a> {
    /// The state over `lists`, the traversal's sorted neighbour lists ([`neighbour_lists`]),
    /// which the prediction order reads too.
    fn new(mirror: RestMirror, n: usize, (start, list): &'a NeighbourLists) -> Self {
        MirrorState {
            mirror,
            partner: vec![u32::MAX; n],
            start,
            list,
            stamp: vec![u32::MAX; n],
            slot: vec![0; n],
        }
    }

    /// v's candidates (spec §4.3): for each distinct entry w of v's neighbour list that is
    /// decoded and has a partner p, each distinct decoded entry c ≠ v of p's list (at most
    /// [`CANDIDATE_REACH`] entries read in all); sorted by the squared distance of c's
    /// reflection from `pred` divided by 4 for each such w beyond the first that reaches c
    /// (v's partner neighbours the partner of each of v's paired neighbours), then by how
    /// many reach it (most first), then by index.
    fn candidates(
        &mut self,
        v: u32,
        decoded: &[bool],
        q: &[i64],
        pred: [i64; 3],
        out: &mut Vec<Candidate>,
    ) {
        out.clear();
        let vi = v as usize;
        let mut read = 0;
        let mut last = u32::MAX;
        'outer: for &w in &self.list[self.start[vi]..self.start[vi + 1]] {
            if w == last {
                continue;
            }
            last = w;
            let p = self.partner[w as usize];
            if !decoded[w as usize] || p == u32::MAX {
                continue;
            }
            let p = p as usize;
            let mut previous = u32::MAX;
            for &c in &self.list[self.start[p]..self.start[p + 1]] {
                if read == CANDIDATE_REACH {
                    break 'outer;
                }
                read += 1;
                if c == previous || c == v || !decoded[c as usize] {
                    continue;
                }
                previous = c;
                let ci = c as usize;
                if self.stamp[ci] == v {
                    out[self.slot[ci] as usize].0.0 += 1;
                } else {
                    self.stamp[ci] = v;
                    self.slot[ci] = out.len() as u32;
                    let image = self.mirror.reflect(at(q, c));
                    out.push((Reverse(1), distance2(image, pred), c));
                }
            }
        }
        // Each further paired neighbour that reaches c counts as a quarter of its distance:
        // on an exactly symmetric rest the partner's reflection lies at 0, on a roughly
        // symmetric one it is the candidate most neighbours agree on.
        out.sort_unstable_by_key(|&(r, d, c)| (d >> (2 * (r.0 - 1)).min(126), r, c));
    }

    /// The kind's model (spec §4.3): whether v's parent has a partner, and without
    /// candidates 0, else 1 + how far the first candidate's reflection lies from the
    /// parallelograms' prediction (its squared distance 0, under 4, 16, 256, or more).
    fn kind_context(&self, parent: u32, cands: &[Candidate]) -> usize {
        let near = cands.first().map_or(0, |&(_, d, _)| near_bucket(d));
        2 * near + usize::from(parent != u32::MAX && self.partner[parent as usize] != u32::MAX)
    }

    /// Records v's partner j and, where j has none yet, v as j's.
    fn pair(&mut self, v: u32, j: u32) {
        self.partner[v as usize] = j;
        if self.partner[j as usize] == u32::MAX {
            self.partner[j as usize] = v;
        }
    }
}

/// REST's copy kinds (spec §4.3, order kinds 4–7): none, an explicit partner, a candidate.
const COPY_NONE: u64 = 0;
const COPY_EXPLICIT: u64 = 1;
const COPY_CANDIDATE: u64 = 2;

/// A copy candidate (spec §4.3): the squared distance of its image from the prediction, its
/// index, and its image (its value moved by the last pair's offset).
type CopyCandidate = (i128, u32, [i64; 3]);

/// The decoder's (and writer's) state of a `REST` with copies (spec §4.3): every vertex's
/// component and the components' vertices, the last pair (the vertex, its partner, the
/// offset between them), and which copy each vertex is already the partner of.
struct CopyState<'a> {
    components: &'a Components,
    /// The last vertex paired, its partner, and the partner's offset to it.
    last: Option<(u32, u32, [i64; 3])>,
    /// The component of the vertex each vertex was last the partner of (`u32::MAX`: none).
    used: Vec<u32>,
    /// Whether each vertex has a partner.
    paired: Vec<bool>,
}

impl<'a> CopyState<'a> {
    fn new(components: &'a Components) -> Self {
        let n = components.root.len();
        CopyState {
            components,
            last: None,
            used: vec![u32::MAX; n],
            paired: vec![false; n],
        }
    }

    /// v's copy candidates (spec §4.3): where the last vertex paired lies in v's component,
    /// the vertices of its partner's component, in index order (at most [`CANDIDATE_REACH`]),
    /// that are decoded, are not v and are not yet the partner of a vertex of v's component;
    /// each moved by the last pair's offset, sorted by its squared distance from `pred`,
    /// then by index.
    fn candidates(
        &self,
        v: u32,
        decoded: &[bool],
        q: &[i64],
        pred: [i64; 3],
        out: &mut Vec<CopyCandidate>,
    ) {
        out.clear();
        let root = &self.components.root;
        let own = root[v as usize];
        let Some((u, j, shift)) = self.last else {
            return;
        };
        if root[u as usize] != own {
            return;
        }
        for &c in self
            .components
            .members(root[j as usize])
            .iter()
            .take(CANDIDATE_REACH)
        {
            if c != v && decoded[c as usize] && self.used[c as usize] != own {
                let image = moved(at(q, c), shift);
                out.push((distance2(image, pred), c, image));
            }
        }
        out.sort_unstable_by_key(|&(d, c, _)| (d, c));
    }

    /// The copy kind's model (spec §4.3): whether v has candidates and how far the first
    /// one's image lies from the prediction (as the mirror kind's `near`), and whether v's
    /// parent has a partner.
    fn kind_context(&self, parent: u32, cands: &[CopyCandidate]) -> usize {
        let near = cands.first().map_or(0, |&(d, _, _)| near_bucket(d));
        2 * near + usize::from(parent != u32::MAX && self.paired[parent as usize])
    }

    /// The value an explicit partner j predicts: j's moved by the last pair's offset (none
    /// before the first pair).
    fn explicit_image(&self, q: &[i64], j: u32) -> [i64; 3] {
        moved(at(q, j), self.last.map_or([0; 3], |l| l.2))
    }

    /// Records v's partner j once v's value `qv` is decoded.
    fn pair(&mut self, v: u32, j: u32, qv: [i64; 3], qj: [i64; 3]) {
        self.paired[v as usize] = true;
        self.used[j as usize] = self.components.root[v as usize];
        self.last = Some((v, j, std::array::from_fn(|a| qv[a] - qj[a])));
    }
}

/// `x + d` on each axis: decoded values lie below 2^52 and offsets between them below 2^53,
/// so the sum cannot overflow.
fn moved(x: [i64; 3], d: [i64; 3]) -> [i64; 3] {
    std::array::from_fn(|a| x[a] + d[a])
}

/// The bucket of a candidate's squared distance (spec §4.3's `near`): 1 for 0, 2 under 4,
/// 3 under 16, 4 under 256, else 5.
fn near_bucket(d: i128) -> usize {
    match d {
        0 => 1,
        1..4 => 2,
        4..16 => 3,
        16..256 => 4,
        _ => 5,
    }
}

/// The writer's copies (spec §8): for every vertex of a connected component whose integers
/// are, within `tol` on every axis, an earlier component's moved by one offset, the vertex
/// of that component it matches (`u32::MAX` elsewhere). Components of 3 to
/// [`COPY_LIMIT`] vertices are compared with the last [`COPY_SOURCES`] earlier components of
/// their size, and the match estimated cheapest to code is kept (its differences, and its
/// offset from the last copy's). A hint only: the decoder reads the kinds the writer codes.
pub(crate) fn translation_copies(q: &[i64], components: &Components, tol: i64) -> Vec<u32> {
    let n = q.len() / 3;
    let mut source = vec![u32::MAX; n];
    // Earlier components by size; a copy may repeat a copy.
    let mut last = [0i64; 3];
    let mut earlier: std::collections::HashMap<usize, Vec<&[u32]>> = Default::default();
    for comp in components.each() {
        let k = comp.len();
        if !(3..=COPY_LIMIT).contains(&k) {
            continue;
        }
        let sum = |c: &[u32]| -> [i128; 3] {
            std::array::from_fn(|a| c.iter().map(|&v| i128::from(q[3 * v as usize + a])).sum())
        };
        let sc = sum(comp);
        let list = earlier.entry(k).or_default();
        // (estimated bits, (copy vertex, source vertex) pairs, offset)
        let mut best: Option<Match> = None;
        for s in list.iter().rev().take(COPY_SOURCES) {
            let ss = sum(s);
            let t: [i64; 3] = std::array::from_fn(|a| round_div(sc[a] - ss[a], k as i128) as i64);
            // The source's points moved by t, sorted on x, each matched at most once.
            let mut pts: Vec<(i64, u32)> =
                s.iter().map(|&u| (q[3 * u as usize] + t[0], u)).collect();
            pts.sort_unstable();
            let mut used = vec![false; k];
            let mut pairs = Vec::with_capacity(k);
            let mut total = 0.0;
            for &v in comp {
                let p = at(q, v);
                let lo = pts.partition_point(|&(x, _)| x < p[0] - tol);
                let hit = pts[lo..]
                    .iter()
                    .enumerate()
                    .take_while(|(_, (x, _))| *x <= p[0] + tol)
                    .filter(|(i, _)| !used[lo + i])
                    .map(|(i, &(_, u))| {
                        let m = moved(at(q, u), t);
                        (distance2(m, p), lo + i, u, m)
                    })
                    .filter(|(_, _, _, m)| (0..3).all(|a| (m[a] - p[a]).abs() <= tol))
                    .min_by_key(|&(d, _, u, _)| (d, u));
                let Some((_, i, u, m)) = hit else { break };
                used[i] = true;
                pairs.push((v, u));
                total += estimate(p, m);
            }
            // The source whose copy is estimated cheapest: its vertices' differences, and
            // its offset from the last copy's, which an explicit partner codes.
            if pairs.len() == k {
                let key = total + estimate(t, last);
                if best.as_ref().is_none_or(|b| key < b.0) {
                    best = Some((key, pairs, t));
                }
            }
        }
        if let Some((_, pairs, t)) = best {
            for (v, u) in pairs {
                source[v as usize] = u;
            }
            last = t;
        }
        list.push(comp);
    }
    source
}

/// The connected components of a welded mesh (spec §4.3's `comp`): each vertex's component,
/// named by its lowest vertex, and every component's vertices in increasing index.
pub(crate) struct Components {
    /// Each vertex's component: its lowest vertex.
    pub(crate) root: Vec<u32>,
    start: Vec<usize>,
    members: Vec<u32>,
}

impl Components {
    /// The components of `n` vertices joined by `triangles`.
    pub(crate) fn new(n: usize, triangles: &[[u32; 3]]) -> Self {
        let root = super::component_roots(n, triangles);
        let mut start = vec![0usize; n + 1];
        for &c in &root {
            start[c as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; n];
        for (v, &c) in root.iter().enumerate() {
            members[fill[c as usize]] = v as u32;
            fill[c as usize] += 1;
        }
        Components {
            root,
            start,
            members,
        }
    }

    /// The vertices of the component named `root`, in increasing index.
    fn members(&self, root: u32) -> &[u32] {
        &self.members[self.start[root as usize]..self.start[root as usize + 1]]
    }

    /// Every component's vertices, components in the order of their lowest vertex.
    fn each(&self) -> impl Iterator<Item = &[u32]> + '_ {
        (0..self.root.len() as u32)
            .filter(|&v| self.root[v as usize] == v)
            .map(|v| self.members(v))
    }
}

/// A source [`translation_copies`] matched: its estimated bits, the (copy, source) vertex
/// pairs and the offset.
type Match = (f64, Vec<(u32, u32)>, [i64; 3]);

/// The largest component [`translation_copies`] compares.
const COPY_LIMIT: usize = 4096;
/// How many earlier components of a component's size [`translation_copies`] tries.
const COPY_SOURCES: usize = 32;

fn at(q: &[i64], v: u32) -> [i64; 3] {
    let i = 3 * v as usize;
    [q[i], q[i + 1], q[i + 2]]
}

/// The squared distance between two points within 2^61 of 0 (exact: under 2^125).
fn distance2(a: [i64; 3], b: [i64; 3]) -> i128 {
    (0..3)
        .map(|k| (i128::from(a[k]) - i128::from(b[k])).pow(2))
        .sum()
}

/// The models of a value the mirror predicts (spec §4.3): `R'` by axis and whether the
/// vertex is its own partner, `A` by axis and the half-octave of the parallelograms'
/// disagreement with the reflection, `N'` as §4.3's `N`.
fn mirrored_contexts(
    plain: [[usize; 3]; 3],
    pred: [i64; 3],
    image: [i64; 3],
    itself: bool,
) -> [[usize; 3]; 3] {
    std::array::from_fn(|a| {
        let u = (i128::from(pred[a]) - i128::from(image[a]))
            .unsigned_abs()
            .min(u128::from(u64::MAX)) as u64;
        [
            a + if itself { 3 } else { 0 },
            30 * a + spread_bucket(2, u),
            plain[a][2],
        ]
    })
}

/// Writes `REST`; `order` and `parent` are the traversal (spec §4.3), which the caller
/// holds for BASS and RESI too; `given` the rest's mirror, searched here where `None`.
pub(super) fn write(
    model: &FileModel,
    order: &[u32],
    parent: &[u32],
    given: Option<&RestSymmetry>,
) -> SectionOut {
    let n = model.welded_count();
    // Both orders are coded, each with and without the mirror, and the smallest kept: the
    // prediction order wins on most meshes (ICT-FaceKit at 0.1 %: 29.3 kB against 31.0 kB),
    // the traversal on some (RobotExpressive: 990 bytes against 1,010).
    let pg = Parallelogram::new(n, &model.triangles);
    let searched;
    let symmetry = match given {
        Some(s) => s,
        None => {
            searched = symmetry(&model.positions.q);
            &searched
        }
    };
    // The sorted neighbour lists, once: the prediction order and the mirror read them.
    let lists = neighbour_lists(n, &model.triangles);
    let (po, pp) = prediction_order(n, &lists);
    // Copies are coded only where the writer finds a component that repeats an earlier one
    // moved (RobotExpressive's 24 rivets: 18 copies of 6).
    let components = Components::new(n, &model.triangles);
    let hint = translation_copies(&model.positions.q, &components, COPY_TOLERANCE);
    let copies = hint.iter().any(|&u| u != u32::MAX).then_some(&hint[..]);
    let mut best: Option<Vec<u8>> = None;
    for (kind, order, parent) in [
        (ORDER_TRAVERSAL, order, parent),
        (ORDER_PREDICTION, &po[..], &pp[..]),
    ] {
        let mirrors = std::iter::once(None).chain(symmetry.mirror.map(Some));
        for mirror in mirrors {
            for copies in std::iter::once(None).chain(copies.map(Some)) {
                let bytes = code(
                    (&model.triangles, &model.positions.q),
                    (&pg, &lists),
                    (kind, order, parent),
                    mirror.map(|m| (m, &symmetry.partner[..])),
                    copies.map(|h| (h, &components)),
                );
                if best.as_ref().is_none_or(|b| bytes.len() < b.len()) {
                    best = Some(bytes);
                }
            }
        }
    }
    sec(TAG, true, best.unwrap_or_default(), Compression::None)
}

/// One `REST` payload: order kind `kind` (plus [`ORDER_MIRRORED`] with a mirror) over
/// `order` with its `parent`s; with a mirror, each vertex takes the cheapest of its kinds by
/// an estimate of the values' bits, `hint` naming the partner an explicit kind may code.
fn code(
    (tris, q): (&[[u32; 3]], &[i64]),
    (pg, lists): (&Parallelogram, &NeighbourLists),
    (kind, order, parent): (u8, &[u32], &[u32]),
    mirror: Option<(RestMirror, &[u32])>,
    copies: Option<(&[u32], &Components)>,
) -> Vec<u8> {
    let n = q.len() / 3;
    let mut out = vec![
        kind + if mirror.is_some() { ORDER_MIRRORED } else { 0 }
            + if copies.is_some() { ORDER_COPIES } else { 0 },
    ];
    let mut state = mirror.map(|(m, _)| {
        m.write(&mut out);
        MirrorState::new(m, n, lists)
    });
    let mut copy = copies.map(|(_, c)| CopyState::new(c));
    let copy_hint = copies.map_or(&[][..], |(h, _)| h);
    let mut copy_cands = Vec::new();
    let hint = mirror.map_or(&[][..], |(_, h)| h);
    let mut pos = vec![0usize; n];
    for (i, &v) in order.iter().enumerate() {
        pos[v as usize] = i;
    }
    let mut enc = entropy::Encoder::new();
    let mut rc = RestCoder::new(n);
    let mut decoded = vec![false; n];
    let mut cands = Vec::new();
    for (at_pos, &v) in order.iter().enumerate() {
        let root = parent[v as usize] == u32::MAX;
        let guess = pg.predict(tris, parent, &decoded, q, v);
        let cs = rc.contexts(pg, tris, &decoded, (v, root), &guess);
        let qv = at(q, v);
        if let Some(st) = state.as_mut() {
            st.candidates(v, &decoded, q, guess.pred, &mut cands);
        }
        if let Some(cs_state) = copy.as_mut() {
            // A copy is taken where it is estimated cheaper than the plain prediction (and
            // the mirror's nearest candidate, counted as the mirror counts it).
            cs_state.candidates(v, &decoded, q, guess.pred, &mut copy_cands);
            let mut plain = estimate(qv, guess.pred);
            if let Some(st) = state.as_ref() {
                for (i, &(_, _, c)) in cands.iter().enumerate() {
                    let image = st.mirror.reflect(at(q, c));
                    plain = plain.min(estimate(qv, image) + 2.0 * (1.0 + i as f64).log2());
                }
            }
            let mut best: Option<(f64, u64, [i64; 3], u32)> = None;
            let mut consider = |cost: f64, kind: u64, image: [i64; 3], j: u32| {
                if cost < best.map_or(plain, |b| b.0) {
                    best = Some((cost, kind, image, j));
                }
            };
            for (i, &(_, c, image)) in copy_cands.iter().enumerate() {
                consider(
                    estimate(qv, image) + 2.0 * (1.0 + i as f64).log2(),
                    COPY_CANDIDATE + i as u64,
                    image,
                    c,
                );
            }
            if let Some(&j) = copy_hint.get(v as usize) {
                if j != u32::MAX
                    && decoded[j as usize]
                    && !copy_cands.iter().any(|&(_, c, _)| c == j)
                {
                    let s = (at_pos - 1 - pos[j as usize]) as f64;
                    let image = cs_state.explicit_image(q, j);
                    let cost = estimate(qv, image);
                    // A component's root seeds the pairs its other vertices' candidates
                    // then follow (the writer codes the section without copies too).
                    let seed = root || (copy_cands.is_empty() && cost <= SEED_BITS);
                    let cost = if seed {
                        f64::NEG_INFINITY
                    } else {
                        cost + 4.0 + 2.0 * (1.0 + s).log2()
                    };
                    consider(cost, COPY_EXPLICIT, image, j);
                }
            }
            let ctx = cs_state.kind_context(parent[v as usize], &copy_cands);
            let kind = best.map_or(COPY_NONE, |b| b.1);
            enc.uint(&mut rc.copy_kinds[ctx], kind);
            if let Some((_, kind, image, j)) = best {
                if kind == COPY_EXPLICIT {
                    let s = at_pos - 1 - pos[j as usize];
                    enc.uint(&mut rc.copy_explicit, s as u64);
                }
                let e = usize::from(kind == COPY_EXPLICIT);
                for a in 0..3 {
                    let x = qv[a] - image[a];
                    enc.int(&mut rc.copied[a + 3 * e], x);
                    rc.coded[3 * v as usize + a] = x.unsigned_abs();
                }
                cs_state.pair(v, j, qv, at(q, j));
                decoded[v as usize] = true;
                continue;
            }
        }
        let mut choice = (estimate(qv, guess.pred), KIND_NONE, guess.pred, v);
        if let Some(st) = state.as_mut() {
            // Where a candidate exists, the first is taken unless the parallelograms are
            // cheaper by a bit: the kinds' models then learn one kind a context.
            if !cands.is_empty() {
                choice.0 += 1.0;
            }
            let mut consider = |cost: f64, kind: u64, image: [i64; 3], j: u32| {
                if cost < choice.0 {
                    choice = (cost, kind, image, j);
                }
            };
            let own = st.mirror.project(guess.pred);
            consider(estimate(qv, own) + 2.0, KIND_SELF, own, v);
            for (i, &(_, _, c)) in cands.iter().enumerate() {
                let image = st.mirror.reflect(at(q, c));
                consider(
                    estimate(qv, image) + 2.0 * (1.0 + i as f64).log2(),
                    KIND_CANDIDATE + i as u64,
                    image,
                    c,
                );
            }
            if let Some(&j) = hint.get(v as usize) {
                if j != v
                    && j != u32::MAX
                    && decoded[j as usize]
                    && !cands.iter().any(|&(_, _, c)| c == j)
                {
                    let s = (at_pos - 1 - pos[j as usize]) as f64;
                    let image = st.mirror.reflect(at(q, j));
                    let cost = estimate(qv, image);
                    // A vertex without candidates whose partner's reflection lies within a
                    // step on every axis seeds the pairs that its neighbours' candidates
                    // then follow: its explicit index is not counted against it.
                    let seed = cands.is_empty() && cost <= SEED_BITS;
                    let index = if seed {
                        0.0
                    } else {
                        4.0 + 2.0 * (1.0 + s).log2()
                    };
                    consider(cost + index, KIND_EXPLICIT, image, j);
                }
            }
            let ctx = st.kind_context(parent[v as usize], &cands);
            enc.uint(&mut rc.kinds[ctx], choice.1);
            match choice.1 {
                KIND_NONE => {}
                KIND_SELF => st.pair(v, v),
                k => {
                    if k == KIND_EXPLICIT {
                        let s = at_pos - 1 - pos[choice.3 as usize];
                        enc.uint(&mut rc.explicit, s as u64);
                    }
                    st.pair(v, choice.3);
                }
            }
        }
        let (_, kind, image, _) = choice;
        let contexts = if kind == KIND_NONE {
            cs
        } else {
            mirrored_contexts(cs, guess.pred, image, kind == KIND_SELF)
        };
        for (a, c) in contexts.into_iter().enumerate() {
            let i = 3 * v as usize + a;
            rc.encode(&mut enc, (c, kind != KIND_NONE), i, q[i] - image[a]);
        }
        decoded[v as usize] = true;
    }
    out.extend_from_slice(&enc.finish());
    out
}

/// The estimate under which a partner's reflection seeds pairs: every axis within a step
/// ([`estimate`] of 3 for each).
const SEED_BITS: f64 = 9.0;

/// The writer's estimate of the bits of `q − pred`: 1 for a 0, else `2·⌊log₂|x|⌋ + 3`, summed
/// over the axes (an Elias-gamma length with a sign: the kind choice only needs a rank).
fn estimate(q: [i64; 3], pred: [i64; 3]) -> f64 {
    (0..3)
        .map(|a| {
            let x = (i128::from(q[a]) - i128::from(pred[a])).unsigned_abs();
            if x == 0 {
                1.0
            } else {
                2.0 * (127 - x.leading_zeros()) as f64 + 3.0
            }
        })
        .sum()
}

/// The section's tag.
pub(super) const TAG: [u8; 4] = *b"REST";

/// The minor version a `REST` payload needs (spec Appendix A): 2 for the copies' order kinds
/// (4–7), else 0.
pub(super) fn minor(payload: &[u8]) -> u16 {
    if payload.first().is_some_and(|&k| k >= ORDER_COPIES) {
        2
    } else {
        0
    }
}

/// REST's order kinds (spec §4.3): the traversal order, or the prediction order; plus 2
/// with a mirror, plus 4 with copies.
const ORDER_TRAVERSAL: u8 = 0;
const ORDER_PREDICTION: u8 = 1;
const ORDER_MIRRORED: u8 = 2;
/// Added to the order kind where the section codes copies (spec §4.3).
const ORDER_COPIES: u8 = 4;
/// How far, on any axis, a writer's copy may lie from its source moved (grid steps).
const COPY_TOLERANCE: i64 = 8;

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
    if kind > ORDER_PREDICTION + ORDER_MIRRORED + ORDER_COPIES {
        return Err(r.error(format!("unknown order kind {kind}")));
    }
    let copies = kind >= ORDER_COPIES;
    let kind = kind % ORDER_COPIES;
    let mirror = if kind >= ORDER_MIRRORED {
        Some(RestMirror::read(&mut r)?)
    } else {
        None
    };
    check_symbols(&r, 3 * n as u64, r.remaining(), "position values")?;
    // The sorted neighbour lists, once, where the prediction order or the mirror reads them.
    let lists = if kind == ORDER_TRAVERSAL {
        (Vec::new(), Vec::new())
    } else {
        neighbour_lists(n, triangles)
    };
    let mut state = mirror.map(|m| MirrorState::new(m, n, &lists));
    let components = copies.then(|| Components::new(n, triangles));
    let mut copy = components.as_ref().map(CopyState::new);
    let mut copy_cands = Vec::new();
    let prediction;
    let (order, parent) = if kind % ORDER_MIRRORED == ORDER_PREDICTION {
        prediction = prediction_order(n, &lists);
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
    let mut cands = Vec::new();
    let bad = |d: &entropy::Decoder, msg: String| {
        Err(crate::error::Error::format(
            d.position(),
            K::InvalidValue,
            format!("REST: {msg}"),
        ))
    };
    for (at_pos, &v) in order.iter().enumerate() {
        let root = parent[v as usize] == u32::MAX;
        // Decoded positions are below 2^52, so a parallelogram's mean is below 2^54.
        let guess = pg.predict(triangles, parent, &decoded, &q, v);
        let cs = rc.contexts(&pg, triangles, &decoded, (v, root), &guess);
        if let Some(cst) = copy.as_mut() {
            cst.candidates(v, &decoded, &q, guess.pred, &mut copy_cands);
            let ctx = cst.kind_context(parent[v as usize], &copy_cands);
            let ck = d.uint(&mut rc.copy_kinds[ctx])?;
            if ck != COPY_NONE {
                let (j, image) = if ck == COPY_EXPLICIT {
                    let s = d.uint(&mut rc.copy_explicit)?;
                    if s >= at_pos as u64 {
                        return bad(
                            &d,
                            format!("vertex {v}'s explicit copy {s} lies before the first vertex"),
                        );
                    }
                    let j = order[at_pos - 1 - s as usize];
                    (j, cst.explicit_image(&q, j))
                } else {
                    let slot = usize::try_from(ck - COPY_CANDIDATE).ok();
                    let Some(&(_, j, image)) = slot.and_then(|i| copy_cands.get(i)) else {
                        return bad(
                            &d,
                            format!(
                                "vertex {v}'s copy kind {ck}: it has {} candidates",
                                copy_cands.len()
                            ),
                        );
                    };
                    (j, image)
                };
                let e = usize::from(ck == COPY_EXPLICIT);
                for a in 0..3 {
                    let i = 3 * v as usize + a;
                    let x = d.int(&mut rc.copied[a + 3 * e])?;
                    rc.coded[i] = x.unsigned_abs();
                    q[i] = image[a]
                        .checked_add(x)
                        .filter(|x| x.unsigned_abs() < 1 << 52)
                        .ok_or_else(|| r.fail(K::IntegerRange, "position integer out of range"))?;
                }
                cst.pair(v, j, at(&q, v), at(&q, j));
                decoded[v as usize] = true;
                continue;
            }
        }
        let (mut kind, mut image) = (KIND_NONE, guess.pred);
        if let Some(st) = state.as_mut() {
            st.candidates(v, &decoded, &q, guess.pred, &mut cands);
            let ctx = st.kind_context(parent[v as usize], &cands);
            kind = d.uint(&mut rc.kinds[ctx])?;
            match kind {
                KIND_NONE => {}
                KIND_SELF => {
                    image = st.mirror.project(guess.pred);
                    st.pair(v, v);
                }
                KIND_EXPLICIT => {
                    let s = d.uint(&mut rc.explicit)?;
                    if s >= at_pos as u64 {
                        return bad(
                            &d,
                            format!(
                                "vertex {v}'s explicit partner {s} lies before the first vertex"
                            ),
                        );
                    }
                    let j = order[at_pos - 1 - s as usize];
                    image = st.mirror.reflect(at(&q, j));
                    st.pair(v, j);
                }
                k => {
                    let slot = usize::try_from(k - KIND_CANDIDATE).ok();
                    let Some(&(_, _, j)) = slot.and_then(|i| cands.get(i)) else {
                        return bad(
                            &d,
                            format!(
                                "vertex {v}'s mirror kind {k}: it has {} candidates",
                                cands.len()
                            ),
                        );
                    };
                    image = st.mirror.reflect(at(&q, j));
                    st.pair(v, j);
                }
            }
        }
        let contexts = if kind == KIND_NONE {
            cs
        } else {
            mirrored_contexts(cs, guess.pred, image, kind == KIND_SELF)
        };
        for (a, c) in contexts.into_iter().enumerate() {
            let i = 3 * v as usize + a;
            let x = rc.decode(&mut d, (c, kind != KIND_NONE), i)?;
            q[i] = image[a]
                .checked_add(x)
                .filter(|x| x.unsigned_abs() < 1 << 52)
                .ok_or_else(|| r.fail(K::IntegerRange, "position integer out of range"))?;
        }
        decoded[v as usize] = true;
    }
    d.end()?;
    Ok(q)
}

/// The writer's mirror for a rest (spec §8): the plane, and for every vertex the vertex
/// nearest to its reflection, which an explicit kind may name; `mirror` is `None` where the
/// rest is too small to search. Whether the mirror pays is the writer's measure: it codes
/// the section both ways.
#[derive(Clone, Debug, PartialEq)]
pub struct RestSymmetry {
    /// The plane found, if any.
    pub mirror: Option<RestMirror>,
    /// Each vertex's nearest vertex to its reflection (empty without a plane).
    pub partner: Vec<u32>,
}

/// Searches the rest integers `q` for a mirror plane (spec §8): the three axis planes and
/// 240 directions spread over a hemisphere, each through the middle of the rest's extent
/// along it, scored by the median distance from a vertex's reflection to the nearest other
/// vertex (capped at two grid cells) over at most 128 evenly spaced vertices, the best 16
/// again over 256; the best 3 refined six times over 512 (the normal from the pairs'
/// differences, the offset from the median of their midpoints, pairs beyond twice the
/// median distance plus one left out), the best kept, snapped to an axis where it lies
/// within a milliradian of one and the axis scores as well, and rounded onto an integer
/// normal of 2^19 on its largest axis. RobotExpressive's rest is
/// symmetric about a tilted plane (normal about (−0.98, −0.05, −0.20)) to a median
/// 0.9 grid steps at 0.01 %.
pub fn symmetry(q: &[i64]) -> RestSymmetry {
    let n = q.len() / 3;
    let none = RestSymmetry {
        mirror: None,
        partner: Vec::new(),
    };
    if n < 8 {
        return none;
    }
    let pts: Vec<[f64; 3]> = q
        .chunks_exact(3)
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect();
    let near = NearestPoint::new(&pts);
    // Distances are scored up to this (the distance a reflection may lie from its partner
    // and still be a prediction, a few mean vertex spacings), which bounds every query.
    let reach = near.cell() * 2.0;
    let dot = |p: &[f64; 3], u: &[f64; 3]| p[0] * u[0] + p[1] * u[1] + p[2] * u[2];
    let reflect = |p: &[f64; 3], u: &[f64; 3], h: f64| -> [f64; 3] {
        let t = 2.0 * (dot(p, u) - h);
        std::array::from_fn(|a| p[a] - t * u[a])
    };
    let median = |mut x: Vec<f64>| -> f64 {
        x.sort_unstable_by(f64::total_cmp);
        x.get(x.len() / 2).copied().unwrap_or(f64::INFINITY)
    };
    let every = |k: usize| -> Vec<usize> { (0..n).step_by(n.div_ceil(k)).collect() };
    // 128 vertices first, not 64: a sphere is symmetric about many planes, and 64 chose
    // a worse one for AnimatedMorphSphere's rest (0.01 %: 2,162 bytes against 2,069).
    let (first, coarse, fine) = (every(128), every(256), every(512));
    let score = |u: &[f64; 3], h: f64, over: &[usize]| {
        median(
            over.iter()
                .map(|&v| {
                    near.find_near(reflect(&pts[v], u, h), v, reach)
                        .1
                        .sqrt()
                        .min(reach)
                })
                .collect(),
        )
    };
    // The middle of the extent along u, over every vertex: a symmetric shape's extremes
    // are each other's reflections, where a sample's median is off by its own asymmetry.
    let offset = |u: &[f64; 3]| {
        let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            let x = dot(p, u);
            (l.min(x), h.max(x))
        });
        0.5 * (lo + hi)
    };
    // A golden-angle spiral over the hemisphere z ≥ 0 (a normal and its negation are the
    // same plane).
    const DIRECTIONS: usize = 240;
    let mut normals: Vec<[f64; 3]> = vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    normals.extend((0..DIRECTIONS).map(|i| {
        let z = (i as f64 + 0.5) / DIRECTIONS as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
        [r * phi.cos(), r * phi.sin(), z]
    }));
    // Every direction over 128 vertices, the best 16 again over 256.
    let mut scored: Vec<(f64, [f64; 3], f64)> = normals
        .into_iter()
        .map(|u| {
            let h = offset(&u);
            (score(&u, h, &first), u, h)
        })
        .collect();
    scored.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    scored.truncate(16);
    for s in &mut scored {
        s.0 = score(&s.1, s.2, &coarse);
    }
    scored.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    // The median of the pairs' midpoints along u, its pairs found from the extent's middle.
    let refine_offset = |u: &[f64; 3]| -> f64 {
        let h = offset(u);
        let mids: Vec<f64> = fine
            .iter()
            .filter_map(|&v| {
                let (j, _) = near.find_near(reflect(&pts[v], u, h), usize::MAX, reach);
                (j != usize::MAX).then(|| 0.5 * (dot(&pts[v], u) + dot(&pts[j], u)))
            })
            .collect();
        if mids.is_empty() { h } else { median(mids) }
    };
    let refine = |(_, mut u, mut h): (f64, [f64; 3], f64)| -> (f64, [f64; 3], f64) {
        for _ in 0..6 {
            let pairs: Vec<(usize, usize, f64)> = fine
                .iter()
                .map(|&v| {
                    let (j, e) = near.find_near(reflect(&pts[v], &u, h), usize::MAX, reach);
                    (v, j, e.sqrt())
                })
                .filter(|p| p.1 != usize::MAX)
                .collect();
            if pairs.is_empty() {
                break;
            }
            let cut = 2.0 * median(pairs.iter().map(|p| p.2).collect()) + 1.0;
            let kept: Vec<&(usize, usize, f64)> = pairs.iter().filter(|p| p.2 <= cut).collect();
            let mut sum = [0.0f64; 3];
            for &&(v, j, _) in &kept {
                let diff: [f64; 3] = std::array::from_fn(|a| pts[v][a] - pts[j][a]);
                let s = dot(&diff, &u).signum();
                if dot(&diff, &diff) > 1.0 {
                    (0..3).for_each(|a| sum[a] += s * diff[a]);
                }
            }
            let len = dot(&sum, &sum).sqrt();
            if len > 0.0 {
                u = sum.map(|c| c / len);
            }
            let mids = kept.iter().map(|&&(v, j, _)| {
                let m: [f64; 3] = std::array::from_fn(|a| 0.5 * (pts[v][a] + pts[j][a]));
                dot(&m, &u)
            });
            h = median(mids.collect());
        }
        (score(&u, h, &fine), u, h)
    };
    let Some((best, u, h)) = scored
        .into_iter()
        .take(3)
        .map(refine)
        .min_by(|a, b| a.0.total_cmp(&b.0))
    else {
        return none;
    };
    // A plane within a milliradian of an axis plane is usually that plane, the difference
    // the pairs' rounding: the axis is kept where it scores as well.
    let (u, h) = match (0..3).find(|&a| u[a].abs() > 1.0 - 5e-7) {
        Some(a) => {
            let axis: [f64; 3] = std::array::from_fn(|k| if k == a { u[a].signum() } else { 0.0 });
            let snapped = refine_offset(&axis);
            if score(&axis, snapped, &fine) <= best {
                (axis, snapped)
            } else {
                (u, h)
            }
        }
        None => (u, h),
    };
    // The integer plane n·x = d/2 with n ≈ s·u: s puts 2^19 on the largest axis, less where
    // the offset would reach 2^61.
    let big = u.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    let s = ((NORMAL_LIMIT / 2) as f64 / big).min((1u64 << 60) as f64 / (h.abs() + 1.0));
    let normal = u.map(|c| (c * s).round() as i64);
    if !s.is_finite() || s < 1.0 || normal == [0; 3] {
        return none;
    }
    let mirror = RestMirror {
        normal,
        d: (2.0 * s * h).round() as i64,
    };
    let partner: Vec<u32> = (0..n)
        .map(|v| {
            let image = mirror.reflect(at(q, v as u32)).map(|c| c as f64);
            match near.find_near(image, usize::MAX, reach) {
                (usize::MAX, _) => u32::MAX,
                (j, _) => j as u32,
            }
        })
        .collect();
    RestSymmetry {
        mirror: Some(mirror),
        partner,
    }
}

/// REST's prediction order (spec §4.3) and each vertex's parent in it (`u32::MAX` for a
/// root): from the lowest vertex not yet decoded, the next vertex is always the one with the
/// most decoded entries in its neighbour list (ties to the lowest index), so most vertices
/// find two or three parallelograms (ICT-FaceKit's `REST` at 0.1 %: 31.0 kB in breadth-first
/// order, 29.3 kB in this one; the synthetic face 3.9 → 3.0 kB). A vertex's parent is the
/// first decoded vertex among its neighbours. O(T log T) with a lazy heap: at most one entry
/// per neighbour-list entry and one per root.
pub(super) fn prediction_order(n: usize, (start, list): &NeighbourLists) -> (Vec<u32>, Vec<u32>) {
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
            pred: sum.map(|s| round_div(s, k) as i64),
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
        (k > 0).then(|| all.then(|| sum.map(|s| round_div(s, k) as i64)))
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
    fn a_mirror_reflects_and_projects_by_the_planes_integer_formula() {
        // x = 5 (n = (1, 0, 0), d = 10): t = 2·x − 10, N = 1.
        let m = RestMirror {
            normal: [1, 0, 0],
            d: 10,
        };
        assert_eq!(m.reflect([7, 3, 2]), [3, 3, 2]);
        assert_eq!(m.reflect([3, 3, 2]), [7, 3, 2]);
        assert_eq!(m.project([7, 3, 2]), [5, 3, 2]);
        // x = 5.5: an axis plane between grid points reflects exactly; projection rounds the
        // half toward +∞ (7 − rdiv(3, 2) = 7 − 2).
        let half = RestMirror {
            normal: [2, 0, 0],
            d: 22,
        };
        assert_eq!(half.reflect([7, 0, 0]), [4, 0, 0]);
        assert_eq!(half.project([7, 0, 0]), [5, 0, 0]);
        // x + y = 0: (2, 0, 0) ↦ (0, −2, 0), its projection (1, −1, 0).
        let tilted = RestMirror {
            normal: [1, 1, 0],
            d: 0,
        };
        assert_eq!(tilted.reflect([2, 0, 0]), [0, -2, 0]);
        assert_eq!(tilted.project([2, 0, 0]), [1, -1, 0]);
        // Against the exact rational image, on a plane of no special direction: within half
        // a step on every axis.
        let odd = RestMirror {
            normal: [524_288, 24_442, 106_259],
            d: 36_914_550,
        };
        let nn: f64 = odd.normal.iter().map(|&c| (c as f64).powi(2)).sum();
        for x in [
            [0, 0, 0],
            [91, -40, 17],
            [-3, 60, 44],
            [1 << 40, 5, -(1 << 33)],
        ] {
            let t = 2.0
                * (0..3)
                    .map(|a| odd.normal[a] as f64 * x[a] as f64)
                    .sum::<f64>()
                - odd.d as f64;
            let got = odd.reflect(x);
            for a in 0..3 {
                let exact = x[a] as f64 - t * odd.normal[a] as f64 / nn;
                assert!(
                    (got[a] as f64 - exact).abs() <= 0.5 + 1e-9 * exact.abs(),
                    "{x:?} axis {a}"
                );
            }
        }
        // Far beyond any position: clamped, not overflowed.
        let far = RestMirror {
            normal: [1, 0, 0],
            d: (1 << 62) - 1,
        };
        assert_eq!(far.reflect([-(1 << 60), 0, 0])[0], 1 << 60);
    }

    /// A sheet of `w × h` vertices on the rest grid, split into triangles, its heights
    /// even in x about the middle column (plus `tilt·x` where the sheet should not be
    /// symmetric), vertex `y·w + x` at `(4x, 4y, z)`.
    fn sheet(w: usize, h: usize, tilt: i64) -> (Vec<i64>, Vec<[u32; 3]>) {
        let mut q = Vec::new();
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let c = 2 * x - (w as i64 - 1);
                // Rough, so that the parallelograms predict it poorly and its reflection
                // exactly.
                let hash = ((c.abs() * 31 + y) as u32).wrapping_mul(2_654_435_761) >> 16;
                let z = i64::from(hash % 61) + tilt * x;
                q.extend([4 * x, 4 * y, z]);
            }
        }
        let mut t = Vec::new();
        for y in 0..h - 1 {
            for x in 0..w - 1 {
                let v = (y * w + x) as u32;
                let (r, d) = (v + 1, v + w as u32);
                t.push([v, r, d + 1]);
                t.push([v, d + 1, d]);
            }
        }
        (q, t)
    }

    fn read_back(payload: Vec<u8>, n: usize, tris: &[[u32; 3]]) -> Result<Vec<i64>> {
        let (order, parent) = super::super::traversal_order(n, tris);
        let s = SectionIn {
            tag: *b"REST",
            required: true,
            offset: 0,
            stored_len: payload.len() as u64,
            payload,
        };
        read(&s, n, tris, &order, &parent)
    }

    #[test]
    fn a_symmetric_rest_is_found_coded_with_its_mirror_and_read_back_exactly() {
        let (w, h) = (40, 30);
        let (q, tris) = sheet(w, h, 0);
        let n = w * h;
        // The search finds x = 2·(w − 1) (between the middle columns), every vertex's
        // partner its column's reflection.
        let s = symmetry(&q);
        let m = s.mirror.expect("a plane");
        assert_eq!((m.normal[1], m.normal[2]), (0, 0), "{m:?}");
        assert_eq!(m.d, 4 * (w as i64 - 1) * m.normal[0], "{m:?}");
        for v in 0..n {
            let (y, x) = (v / w, v % w);
            assert_eq!(s.partner[v] as usize, y * w + (w - 1 - x), "vertex {v}");
        }
        let (pg, lists) = (Parallelogram::new(n, &tris), neighbour_lists(n, &tris));
        let (po, pp) = prediction_order(n, &lists);
        let with = code(
            (&tris, &q),
            (&pg, &lists),
            (ORDER_PREDICTION, &po, &pp),
            Some((m, &s.partner)),
            None,
        );
        let without = code(
            (&tris, &q),
            (&pg, &lists),
            (ORDER_PREDICTION, &po, &pp),
            None,
            None,
        );
        assert_eq!(with[0], ORDER_PREDICTION + ORDER_MIRRORED);
        smaller_and_exact(with, without, &tris, &q);
    }

    /// An order and each vertex's parent in it.
    type Order = (Vec<u32>, Vec<u32>);

    /// The two orders of §4.3 over `tris` (`lists` its neighbour lists), each with its kind.
    fn both_orders(tris: &[[u32; 3]], lists: &NeighbourLists) -> [(u8, Order); 2] {
        let n = lists.0.len() - 1;
        [
            (ORDER_TRAVERSAL, super::super::traversal_order(n, tris)),
            (ORDER_PREDICTION, prediction_order(n, lists)),
        ]
    }

    /// `with` is smaller than `without`, and both read back as `q`.
    fn smaller_and_exact(with: Vec<u8>, without: Vec<u8>, tris: &[[u32; 3]], q: &[i64]) {
        let n = q.len() / 3;
        assert!(
            with.len() < without.len(),
            "{} against {}",
            with.len(),
            without.len()
        );
        assert_eq!(read_back(with, n, tris).expect("decodes"), q);
        assert_eq!(read_back(without, n, tris).expect("decodes"), q);
    }

    #[test]
    fn every_mirror_kind_reads_back_whatever_the_plane() {
        // An asymmetric sheet under a symmetric sheet's plane, and the symmetric one under a
        // tilted plane: the writer's kinds (none, self, explicit, candidates) differ, the
        // values read back the same.
        let (w, h) = (10, 7);
        let n = w * h;
        for (tilt, plane) in [
            (
                3,
                RestMirror {
                    normal: [1, 0, 0],
                    d: 36,
                },
            ),
            (
                0,
                RestMirror {
                    normal: [5, 1, 0],
                    d: 170,
                },
            ),
            (
                0,
                RestMirror {
                    normal: [1, 0, 0],
                    d: 36,
                },
            ),
        ] {
            let (q, tris) = sheet(w, h, tilt);
            let (pg, lists) = (Parallelogram::new(n, &tris), neighbour_lists(n, &tris));
            let hints: Vec<u32> = (0..n as u32).rev().collect();
            for (kind, (order, parent)) in both_orders(&tris, &lists) {
                let bytes = code(
                    (&tris, &q),
                    (&pg, &lists),
                    (kind, &order, &parent),
                    Some((plane, &hints)),
                    None,
                );
                assert_eq!(bytes[0], kind + ORDER_MIRRORED);
                assert_eq!(
                    read_back(bytes, n, &tris).expect("decodes"),
                    q,
                    "tilt {tilt}, {plane:?}"
                );
            }
        }
    }

    #[test]
    fn a_vertex_takes_its_candidates_from_its_paired_neighbours_partners_lists_nearest_first() {
        // A strip 0-1-2 over 3-4-5 (triangles 0-1-4, 0-4-3, 1-2-5, 1-5-4), mirrored about
        // x = 1 (n = (1, 0, 0), d = 2): 0 ↔ 2, 3 ↔ 5, 1 and 4 on the plane.
        let tris = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]];
        let q = [0, 0, 0, 1, 0, 0, 2, 0, 0, 0, 1, 0, 1, 1, 0, 2, 1, 0];
        let lists = neighbour_lists(6, &tris);
        let mut st = MirrorState::new(
            RestMirror {
                normal: [1, 0, 0],
                d: 2,
            },
            6,
            &lists,
        );
        let mut decoded = [true, true, false, true, true, false];
        let mut cands = Vec::new();
        // No neighbour paired yet: no candidates.
        st.candidates(2, &decoded, &q, [2, 0, 0], &mut cands);
        assert!(cands.is_empty());
        // 1 on the plane (its own partner): 2's candidates are the decoded entries of 1's
        // list (0, 2, 4, 4, 5, 5) but 2, each reached once, by the squared distance of their
        // reflections from (2, 0, 0): 0 ↦ (2, 0, 0) at 0, 4 ↦ (1, 1, 0) at 2.
        st.partner[1] = 1;
        st.candidates(2, &decoded, &q, [2, 0, 0], &mut cands);
        assert_eq!(cands, vec![(Reverse(1), 0, 0), (Reverse(1), 2, 4)]);
        // Pairing 2 with 0 names 2 as 0's partner too; then 5 (list 1, 1, 2, 4; 4 has no
        // partner) reads 1's list (0, 2, 4) and 2's partner 0's (1, 3, 4, 4). From
        // (2, 1, 0): 4 ↦ (1, 1, 0) at 1, reached twice, ranks at ⌊1/4⌋ = 0 and before 3
        // (↦ (2, 1, 0), at 0, reached once); then 0 at 1, 1 at 2, 2 at 5.
        st.pair(2, 0);
        assert_eq!((st.partner[2], st.partner[0]), (0, 2));
        decoded[2] = true;
        st.candidates(5, &decoded, &q, [2, 1, 0], &mut cands);
        let once = |d: i128, c: u32| (Reverse(1), d, c);
        assert_eq!(
            cands,
            vec![
                (Reverse(2), 1, 4),
                once(0, 3),
                once(1, 0),
                once(2, 1),
                once(5, 2)
            ]
        );
        // The kind's context: the first candidate at squared distance 1 (under 4), the
        // parent (1) paired.
        assert_eq!(st.kind_context(1, &cands), 2 * 2 + 1);
        assert_eq!(st.kind_context(u32::MAX, &[]), 0);
    }

    #[test]
    fn the_prediction_order_takes_the_vertex_with_the_most_decoded_neighbours_next() {
        // A fan around 0 (triangles 0-1-2, 0-2-3, 0-3-4) and a separate triangle 5-6-7.
        // From 0 every rim vertex has one decoded entry per triangle it shares with 0:
        // 2 and 3 have two, 1 and 4 one; 2 (lowest of the two) goes first, then 3 (now three
        // entries: two from 0, one from 2), then 1 and 4; 5 starts the second component.
        let tris = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [5, 6, 7]];
        let (order, parent) = prediction_order(8, &neighbour_lists(8, &tris));
        assert_eq!(order, vec![0, 2, 3, 1, 4, 5, 6, 7]);
        assert_eq!(parent[0], u32::MAX);
        assert_eq!(parent[5], u32::MAX);
        assert_eq!(&parent[1..5], &[0, 0, 0, 0]);
        assert_eq!((parent[6], parent[7]), (5, 5));
        // Every vertex once, vertices in no triangle included.
        let (order, _) = prediction_order(10, &neighbour_lists(10, &tris));
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<u32>>());
    }

    /// A rough 4 × 3 patch of integers at `at`, its triangles' diagonals one way or the
    /// other, numbered from `first`.
    fn patch(at: [i64; 3], first: u32, flip: bool) -> (Vec<i64>, Vec<[u32; 3]>) {
        let mut q = Vec::new();
        for y in 0..3i64 {
            for x in 0..4i64 {
                let z = ((x * 7 + y * 13) * 2_654_435_761 % 97).abs();
                q.extend([at[0] + 9 * x, at[1] + 11 * y, at[2] + z]);
            }
        }
        let mut t = Vec::new();
        for y in 0..2u32 {
            for x in 0..3u32 {
                let v = first + y * 4 + x;
                let (r, d) = (v + 1, v + 4);
                if flip {
                    t.push([v, r, d]);
                    t.push([r, d + 1, d]);
                } else {
                    t.push([v, r, d + 1]);
                    t.push([v, d + 1, d]);
                }
            }
        }
        (q, t)
    }

    /// An original patch and four translated copies: one triangulated the other way, one
    /// with a vertex a step off, one listed in another vertex order.
    fn copied_patches() -> (Vec<i64>, Vec<[u32; 3]>) {
        let (mut q, mut tris) = (Vec::new(), Vec::new());
        for (k, (at, flip)) in [
            ([0, 0, 0], false),
            ([517, -33, 9], false),
            ([-260, 401, -77], true),
            ([1000, 1000, 1000], false),
        ]
        .into_iter()
        .enumerate()
        {
            let (pq, pt) = patch(at, 12 * k as u32, flip);
            q.extend(pq);
            tris.extend(pt);
        }
        // The third copy a step off at one vertex.
        q[3 * (36 + 5) + 2] += 1;
        // A fourth copy whose vertices are numbered backwards.
        let (pq, pt) = patch([-900, 50, 300], 0, false);
        let base = 48u32;
        let mut back = vec![0i64; 36];
        for v in 0..12 {
            back[3 * (11 - v)..3 * (11 - v) + 3].copy_from_slice(&pq[3 * v..3 * v + 3]);
        }
        q.extend(back);
        tris.extend(pt.iter().map(|t| t.map(|v| base + 11 - v)));
        (q, tris)
    }

    #[test]
    fn translated_copies_are_found_coded_as_copies_and_read_back_exactly() {
        let (q, tris) = copied_patches();
        let n = q.len() / 3;
        let components = Components::new(n, &tris);
        let hint = translation_copies(&q, &components, 1);
        // Every copy's vertex names the vertex it repeats in an earlier patch: the same
        // position in its patch (the backward copy's numbering reversed).
        let place = |v: usize| if v < 48 { v % 12 } else { 11 - (v - 48) };
        assert!(hint[..12].iter().all(|&u| u == u32::MAX), "{hint:?}");
        for v in 12..n {
            let u = hint[v] as usize;
            assert!(u / 12 < v / 12 && place(u) == place(v), "vertex {v}: {u}");
        }
        let (pg, lists) = (Parallelogram::new(n, &tris), neighbour_lists(n, &tris));
        for (kind, (order, parent)) in both_orders(&tris, &lists) {
            let code_with = |copies| {
                code(
                    (&tris, &q),
                    (&pg, &lists),
                    (kind, &order, &parent),
                    None,
                    copies,
                )
            };
            let (with, without) = (code_with(Some((&hint[..], &components))), code_with(None));
            assert_eq!(with[0], kind + ORDER_COPIES);
            smaller_and_exact(with, without, &tris, &q);
        }
        assert_eq!(minor(&[ORDER_PREDICTION + ORDER_COPIES]), 2);
        assert_eq!(minor(&[ORDER_PREDICTION + ORDER_MIRRORED]), 0);
    }

    #[test]
    fn every_copy_kind_reads_back_whatever_the_hint_and_the_mirror() {
        // Hints that name the wrong vertex, one a step away, none, and the right ones, with
        // and without a mirror: the writer's kinds differ, the values read back the same.
        let (q, tris) = copied_patches();
        let n = q.len() / 3;
        let components = Components::new(n, &tris);
        let right = translation_copies(&q, &components, 1);
        let hints: [Vec<u32>; 3] = [
            right.clone(),
            (0..n as u32).map(|v| v.saturating_sub(13)).collect(),
            (0..n as u32)
                .map(|v| if v % 3 == 0 { u32::MAX } else { v / 2 })
                .collect(),
        ];
        let plane = RestMirror {
            normal: [1, 0, 0],
            d: 517,
        };
        let partners: Vec<u32> = (0..n as u32).rev().collect();
        let (pg, lists) = (Parallelogram::new(n, &tris), neighbour_lists(n, &tris));
        for hint in &hints {
            for mirror in [None, Some((plane, &partners[..]))] {
                for (kind, (order, parent)) in both_orders(&tris, &lists) {
                    let bytes = code(
                        (&tris, &q),
                        (&pg, &lists),
                        (kind, &order, &parent),
                        mirror,
                        Some((&hint[..], &components)),
                    );
                    let m = if mirror.is_some() { ORDER_MIRRORED } else { 0 };
                    assert_eq!(bytes[0], kind + m + ORDER_COPIES);
                    assert_eq!(
                        read_back(bytes, n, &tris).expect("decodes"),
                        q,
                        "{mirror:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_copys_candidates_are_its_partners_component_nearest_first_less_the_partners_taken() {
        // Two triangles' components, 0-1-2 and a copy 3-4-5 moved by (10, 0, 0); 3 paired
        // with 0: vertex 4's candidates are 1 and 2 (0 is taken by 3), the nearest to the
        // prediction first.
        let tris = [[0, 1, 2], [3, 4, 5]];
        let q = [0, 0, 0, 4, 0, 0, 0, 4, 0, 10, 0, 0, 14, 0, 0, 10, 4, 0];
        let components = Components::new(6, &tris);
        let mut st = CopyState::new(&components);
        let mut decoded = [true, true, true, true, false, false];
        st.pair(3, 0, [10, 0, 0], [0, 0, 0]);
        let mut out = Vec::new();
        st.candidates(4, &decoded, &q, [13, 1, 0], &mut out);
        assert_eq!(out, vec![(2, 1, [14, 0, 0]), (18, 2, [10, 4, 0])]);
        // No candidates where the last pair lies in another component.
        decoded[4] = true;
        st.candidates(1, &decoded, &q, [0, 0, 0], &mut out);
        assert!(out.is_empty());
    }
}
