//! The residual's integers (encoder side): the budget is a maximum, so any lattice point whose
//! decoded frames stay within it is allowed. Starting from plain rounding, a vertex that some
//! frame leaves over the bound is first lowered (one integer, one step at a time, the move
//! that lowers its largest error most, or two at once where no single move does); then each
//! integer is moved toward the value the RESI coder codes cheapest (spec §4.8: `x = 0`, the decoder's own prediction) wherever that
//! keeps every frame of its vertex within the bound (spec §8 describes the procedure).
//!
//! The error at a welded vertex depends only on its own integers (the decoder adds the
//! residual after the basis), so each vertex is settled on its own, in the traversal order
//! the coder uses: the prediction of a vertex reads only integers already settled, which
//! are the decoder's.

use crate::format::{Earlier, neighbour_mean, traversal_order};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

/// The frames each welded vertex must meet.
pub(crate) enum Rows<'a> {
    /// Expressions mode: `count` rows (frames of the track, targets alone), each blending
    /// the columns; `decoded[c·count + r]` is the decoder's weight of column c in row r and
    /// `original[c·count + r]` the source's. Row r of file vertex o is originally
    /// `rest[o] + Σ_c original[c·count + r] · deltas[c][o]`.
    Blend {
        /// Rows.
        count: usize,
        /// The decoder's weights, column-major.
        decoded: Vec<f64>,
        /// The source's weights, column-major.
        original: Vec<f64>,
        /// The source's rest positions (file vertices).
        rest: &'a [[f64; 3]],
        /// The source's targets (target × file vertex).
        deltas: &'a [Vec<[f32; 3]>],
        /// The leading rows the encoder's own measurement of the decoded file checks (the
        /// track's frames, or the targets when there is no track): [`Settled::worst`] is
        /// over these rows as decoded.
        measured: usize,
    },
    /// Frames mode: row c is frame c (column c at weight 1), originally `original(c, o)`
    /// for file vertex o.
    Frames {
        /// The source's position of file vertex o in frame c.
        original: &'a (dyn Fn(usize, usize) -> [f64; 3] + Sync),
    },
}

/// What the decoder reconstructs at a welded vertex, and what it must stay close to.
pub(crate) struct Lattice<'a> {
    /// Residual step.
    pub step: f64,
    /// Predictor the integers are steered toward (spec §4.8: 0 none, 1 neighbour mean).
    pub predictor: u8,
    /// Welded triangles in the file's numbering (the traversal and the neighbours).
    pub triangles: &'a [[u32; 3]],
    /// Dequantised welded rest positions, as the decoder has them.
    pub rest: &'a [[f64; 3]],
    /// The basis' part of each column, `B̂ P̂` (welded × 3·columns).
    pub prediction: &'a Mat<f64>,
    /// The welded vertex of each file vertex.
    pub file_to_welded: &'a [u32],
    /// The rows every vertex must meet.
    pub rows: &'a Rows<'a>,
    /// Largest error accepted anywhere. A vertex whose rounded integers exceed it is first
    /// moved, one integer and one step at a time, to lower its largest error; then no
    /// integer moves where that would raise its largest error above this bound (or above
    /// its own, when still higher).
    pub bound: f64,
    /// Expressions mode: where no single move lowers a vertex's largest error and it is
    /// still over the bound, also try two moves at once ([`PAIR_FIRSTS`]). Worth it on a
    /// step close to passing, where a few vertices are left stuck (ICT-FaceKit at 0.03 %:
    /// 14 of 26,511 after the second step's lowering), not on a first step that leaves
    /// thousands over.
    pub pairs: bool,
    /// Frames mode: the column each column's base is read from (spec §4.8's predictors 4
    /// and 5); empty: the previous column.
    pub references: &'a [u32],
}

/// The first moves a stuck vertex's pair search tries (those leaving the smallest largest
/// error), each followed by every second move. With pairs on every step after the first,
/// ICT-FaceKit at 0.01 % passed at its second step instead of its third, 283,445 → 274,808
/// bytes, and at 0.03 % its second instead of its fourth, 147,101 → 145,687.
const PAIR_FIRSTS: usize = 8;

/// How much [`Lattice::settle`] moved.
#[derive(Debug, Default, Clone, PartialEq)]
pub(crate) struct Settled {
    /// Integers the rounding made that were not already their prediction.
    pub off_prediction: usize,
    /// Of those, the ones moved onto it.
    pub onto: usize,
    /// Of the rest, the ones moved closer to it.
    pub closer: usize,
    /// Steps taken to lower a vertex's largest error below the bound.
    pub lowered: usize,
    /// The largest error left at any vertex in each measured row (expressions mode: see
    /// `Rows::Blend::measured`; frames mode: each frame), as decoded: where it is above the
    /// bound, a decoder measuring those rows finds it too.
    pub worst: Vec<f64>,
}

impl Settled {
    /// Adds another part's counts, and its rows' largest errors where they are larger.
    fn merge(&mut self, o: Settled) {
        self.off_prediction += o.off_prediction;
        self.onto += o.onto;
        self.closer += o.closer;
        self.lowered += o.lowered;
        if self.worst.len() < o.worst.len() {
            self.worst.resize(o.worst.len(), 0.0);
        }
        for (w, x) in self.worst.iter_mut().zip(o.worst) {
            *w = w.max(x);
        }
    }
}

/// A move of the lowering: column, axis, and the change of the residual's value (± one step).
type Move = (usize, usize, f64);

/// One vertex's rows in expressions mode ([`Lattice::blend_prepare`]).
#[derive(Clone)]
struct Prepared {
    /// Errors per axis, row r of copy j at `j·count + r`.
    e: [Vec<f64>; 3],
    /// Their squared norms.
    n2: Vec<f64>,
    /// Copies of the rows (two per file vertex).
    copies: usize,
    /// The largest squared norm.
    worst2: f64,
    /// The lowering's steps: column, axis, ±1.
    moves: Vec<(usize, usize, i64)>,
}

impl Prepared {
    /// The largest squared norm over the rows after the move `(c, a, delta)` (adding
    /// `delta` to axis a of column c), or, once some row's is above `stop`, that row's (a
    /// value above `stop`, which is all the callers ask then: most candidate moves are
    /// refused, and a refusal is usually known from the first rows; row `first`, when
    /// given, is read first).
    fn after(
        &self,
        decoded: &[f64],
        count: usize,
        (c, a, delta): (usize, usize, f64),
        stop: f64,
        first: Option<usize>,
    ) -> f64 {
        // The search's hottest loop (every candidate move of every vertex). A maximum is
        // exact in any order, so it runs in LANES independent lanes (one running maximum
        // serialises every comparison) and is checked against `stop` every BLOCK rows.
        const LANES: usize = 8;
        const BLOCK: usize = 8 * LANES;
        let w = &decoded[c * count..(c + 1) * count];
        // The row most likely over `stop` first (the lowering's worst row): a move that
        // leaves it over is refused without reading the others.
        if let Some(i) = first {
            let d = w[i % count] * delta;
            let v = self.n2[i] + d * (2.0 * self.e[a][i] + d);
            if v > stop {
                return v;
            }
        }
        let mut lanes = [0.0f64; LANES];
        let most = |lanes: &[f64; LANES]| lanes.iter().fold(0.0f64, |a, &b| a.max(b));
        for j in 0..self.copies {
            let r = j * count..(j + 1) * count;
            let (x, m) = (&self.e[a][r.clone()], &self.n2[r]);
            for ((x, m), u) in x.chunks(BLOCK).zip(m.chunks(BLOCK)).zip(w.chunks(BLOCK)) {
                let (xc, mc, uc) = (
                    x.chunks_exact(LANES),
                    m.chunks_exact(LANES),
                    u.chunks_exact(LANES),
                );
                let tail = xc
                    .remainder()
                    .iter()
                    .zip(mc.remainder())
                    .zip(uc.remainder());
                for ((x, m), u) in xc.zip(mc).zip(uc) {
                    for l in 0..LANES {
                        let d = u[l] * delta;
                        lanes[l] = lanes[l].max(m[l] + d * (2.0 * x[l] + d));
                    }
                }
                for ((&x, &m), &u) in tail {
                    let d = u * delta;
                    lanes[0] = lanes[0].max(m + d * (2.0 * x + d));
                }
                let worst = most(&lanes);
                if worst > stop {
                    return worst;
                }
            }
        }
        most(&lanes)
    }

    /// Makes the move `(c, a, delta)`: adds `delta` to axis a of column c in every row.
    fn apply(&mut self, decoded: &[f64], count: usize, (c, a, delta): (usize, usize, f64)) {
        let w = &decoded[c * count..(c + 1) * count];
        let len = self.copies * count;
        // Two passes over slices (they vectorise; indexing every array per row did not),
        // the same values: each norm still reads the updated axis.
        for (x, &u) in self.e[a][..len].iter_mut().zip(w.iter().cycle()) {
            *x += u * delta;
        }
        let [e0, e1, e2] = &self.e;
        for (((m, &x0), &x1), &x2) in self.n2[..len].iter_mut().zip(e0).zip(e1).zip(e2) {
            *m = x0 * x0 + x1 * x1 + x2 * x2;
        }
    }
}

/// Vertices prepared together before they are steered in order: enough to keep every
/// core busy, few enough that their rows stay small (ICT-FaceKit: 26 kB a vertex).
const CHUNK: usize = 256;

/// Where to split the traversal `order` in two for [`Lattice::settle`]: a position between a
/// quarter and three quarters of it that no later vertex's earlier neighbours straddle (a
/// boundary between components), the one nearest the middle, the first on a tie. `None`
/// where every position is straddled: a vertex of the second half would steer against its
/// neighbour's rounded integer instead of its settled one (three.js Horse, one component,
/// split where the fewest straddled: `RESI` 91 → 171 bytes at 1 %).
fn quiet_split(order: &[u32], earlier: &Earlier) -> Option<usize> {
    let n = order.len();
    let mut pos = vec![0usize; n];
    for (k, &v) in order.iter().enumerate() {
        pos[v as usize] = k;
    }
    // Vertex v at position p, its earliest earlier neighbour at e < p, is cut by every
    // split k with e < k ≤ p: +1 from e + 1, −1 after p.
    let mut diff = vec![0i64; n + 2];
    for (k, &v) in order.iter().enumerate() {
        if let Some(e) = earlier
            .of(v as usize)
            .iter()
            .map(|&w| pos[w as usize])
            .min()
        {
            if e < k {
                diff[e + 1] += 1;
                diff[k + 1] -= 1;
            }
        }
    }
    let (lo, hi) = (n / 4, 3 * n / 4);
    let mut cut = 0i64;
    let mut best: Option<usize> = None;
    for (k, d) in diff.iter().enumerate().take(hi + 1) {
        cut += d;
        if k >= lo.max(1) && cut == 0 && best.is_none_or(|b| k.abs_diff(n / 2) < b.abs_diff(n / 2))
        {
            best = Some(k);
        }
    }
    best
}

/// Threads a search spreads its vertices over: the machine's cores, at most 8.
fn threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |t| t.get())
        .clamp(1, 8)
}

/// The integers of the welded vertices `chunk` from `q` (columns × `n` welded × 3): vertex by
/// vertex, column by column, x y z.
fn gather(chunk: &[u32], q: &[i64], n: usize, cols: usize) -> Vec<i64> {
    let mut local = Vec::with_capacity(chunk.len() * cols * 3);
    for &v in chunk {
        for c in 0..cols {
            let at = (c * n + v as usize) * 3;
            local.extend_from_slice(&q[at..at + 3]);
        }
    }
    local
}

impl Lattice<'_> {
    /// The file vertices of each welded vertex (CSR): welded vertex v's are
    /// `members[start[v]..start[v + 1]]`, in file order.
    fn members(&self) -> (Vec<usize>, Vec<usize>) {
        let n = self.rest.len();
        let mut start = vec![0usize; n + 1];
        for &w in self.file_to_welded {
            start[w as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut members = vec![0usize; self.file_to_welded.len()];
        for (o, &w) in self.file_to_welded.iter().enumerate() {
            members[fill[w as usize]] = o;
            fill[w as usize] += 1;
        }
        (start, members)
    }

    /// Moves the rounded integers `q` (columns × welded × 3, as RESI stores them) toward
    /// the coder's prediction within [`Lattice::bound`].
    pub(crate) fn settle(&self, q: &mut [i64]) -> Settled {
        let n = self.rest.len();
        let cols = self.prediction.ncols() / 3;
        debug_assert_eq!(q.len(), cols * n * 3);
        let (order, _) = traversal_order(n, self.triangles);
        let earlier = Earlier::new(n, self.triangles, &order);
        let (start, members) = self.members();
        let mut stats = Settled::default();
        match self.rows {
            Rows::Blend { count, .. } => {
                let count = *count;
                // Where a boundary between components splits the traversal near its middle,
                // the two halves are steered side by side, the second on a copy of the
                // integers: a vertex reads only earlier neighbours, none of which lies across
                // the boundary, so the moves are the sequential ones (ICT-FaceKit at 0.1 %:
                // the steering, one vertex after the other, was 0.63 s of the 0.78 s search).
                let steer_part = |part: &[u32], threads: usize, q: &mut [i64]| {
                    self.blend_settle_part(part, count, threads, &start, &members, &earlier, q)
                };
                match quiet_split(&order, &earlier) {
                    Some(half) => {
                        let (first, second) = order.split_at(half);
                        let mut copy = q.to_vec();
                        let part_threads = threads().div_ceil(2);
                        let (a, b) = std::thread::scope(|sc| {
                            let h = sc.spawn(|| steer_part(second, part_threads, &mut copy));
                            let a = steer_part(first, part_threads, q);
                            (a, h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                        });
                        for &v in second {
                            for c in 0..cols {
                                let at = (c * n + v as usize) * 3;
                                q[at..at + 3].copy_from_slice(&copy[at..at + 3]);
                            }
                        }
                        stats = a;
                        stats.merge(b);
                    }
                    None => stats = steer_part(&order, threads(), q),
                }
            }
            Rows::Frames { original } => {
                let mut e = Vec::new();
                for c in 0..cols {
                    for &v in &order {
                        let v = v as usize;
                        let mem = &members[start[v]..start[v + 1]];
                        self.frames_vertex(c, v, mem, *original, &earlier, q, &mut e, &mut stats);
                    }
                }
            }
        }
        stats
    }

    /// Expressions mode: the largest error each measured row keeps at any vertex after
    /// [`Lattice::settle`]'s lowering alone, without its steering (`None` for frames rows).
    ///
    /// An estimate of [`Settled::worst`] that reads no neighbour, so every vertex runs on
    /// every core and the sequential steering is skipped: a cheap judge of a step that
    /// will fail. The steering never raises a vertex's largest error (over all its rows)
    /// above the bound or above what the lowering left; it can lower it, where it moves an
    /// integer several steps at once, and it can raise a measured row up to that largest
    /// error. ICT-FaceKit's first step on every 8th frame: 7.78e-2 here against the
    /// settled 6.84e-2 at 0.1 %, 2.20e-2 against 2.27e-2 at 0.03 %.
    pub(crate) fn lowered_worst(&self, q: &[i64]) -> Option<Vec<f64>> {
        let Rows::Blend {
            count, measured, ..
        } = self.rows
        else {
            return None;
        };
        let (count, measured) = (*count, (*measured).min(*count));
        let n = self.rest.len();
        let cols = self.prediction.ncols() / 3;
        let (start, members) = self.members();
        let mem = |v: usize| &members[start[v]..start[v + 1]];
        let vertices: Vec<u32> = (0..n as u32).collect();
        let chunks: Vec<&[u32]> = vertices.chunks(CHUNK).collect();
        // Chunks are taken one at a time by whichever thread is free: the vertices the
        // rounding left over the bound, which the lowering works on, gather in some regions
        // (ICT-FaceKit: halves by index kept the second core idle a third of the time).
        let next = std::sync::atomic::AtomicUsize::new(0);
        let part_worst = || -> Vec<f64> {
            let mut worst = vec![0.0f64; measured];
            while let Some(&chunk) =
                chunks.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
            {
                let local = gather(chunk, q, n, cols);
                let blended = self.blend_part(chunk, &mem, count, &local);
                let mut first = 0;
                for &v in chunk {
                    let m = mem(v as usize);
                    let p = self.blend_prepare(v as usize, m, count, &blended, first);
                    first += m.len();
                    // The decoded copies (the rest's error included), as `blend_steer` reads.
                    for j in p.copies / 2..p.copies {
                        for (w, &x) in worst.iter_mut().zip(&p.n2[j * count..]) {
                            *w = w.max(x);
                        }
                    }
                }
            }
            worst
        };
        let worst = std::thread::scope(|sc| {
            let part_worst = &part_worst;
            let handles: Vec<_> = (0..threads()).map(|_| sc.spawn(part_worst)).collect();
            handles
                .into_iter()
                .fold(vec![0.0f64; measured], |mut all, h| {
                    let w = h.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                    for (a, b) in all.iter_mut().zip(w) {
                        *a = a.max(b);
                    }
                    all
                })
        });
        Some(worst.into_iter().map(f64::sqrt).collect())
    }

    /// The coder's prediction of `q[c, v, a]`: its base (the previous column's integer in
    /// frames mode, or its reference column's) plus, with predictor 1, the rounded mean of the neighbours' `y`.
    fn predicted(
        &self,
        q: &[i64],
        earlier: &Earlier,
        n: usize,
        c: usize,
        v: usize,
        a: usize,
    ) -> i64 {
        let relative = matches!(self.rows, Rows::Frames { .. }) && c > 0;
        let at = |w: usize| (c * n + w) * 3 + a;
        let from = if relative {
            crate::format::reference_of(self.references, c)
        } else {
            0
        };
        let base = |w: usize| {
            if relative {
                q[(from * n + w) * 3 + a]
            } else {
                0
            }
        };
        let spatial = if self.predictor == 1 {
            neighbour_mean(
                earlier
                    .of(v)
                    .iter()
                    .map(|&w| q[at(w as usize)] - base(w as usize)),
            )
        } else {
            0
        };
        base(v) + spatial
    }

    /// The rows' errors before any move at every (welded vertex, file vertex) pair of
    /// `part` — the vertices in order, each one's file vertices `mem(v)` in order — in two
    /// matrix products: column `3·p + a` is pair p's axis a, row r its row r, the decoded
    /// `Σ_c decoded[c, r] · (B̂P̂ + q·s)[c]` minus the original `Σ_c original[c, r] · Δ_c`
    /// (the loop per vertex and target it replaces read every weight once per vertex: the
    /// row preparation went from 20 % to 12 % of an ICT-FaceKit encode's CPU samples).
    /// `local` holds the part's integers: vertex by vertex, column by column, x y z.
    fn blend_part<'m>(
        &self,
        part: &[u32],
        mem: &dyn Fn(usize) -> &'m [usize],
        count: usize,
        local: &[i64],
    ) -> Mat<f64> {
        let Rows::Blend {
            decoded,
            original,
            deltas,
            ..
        } = self.rows
        else {
            unreachable!("blend rows")
        };
        let cols = deltas.len();
        let s = self.step;
        let pairs: usize = part.iter().map(|&v| mem(v as usize).len()).sum();
        let mut t = Mat::<f64>::zeros(cols, 3 * pairs);
        let mut d = Mat::<f64>::zeros(cols, 3 * pairs);
        let mut p = 0;
        for (j, &v) in part.iter().enumerate() {
            let v = v as usize;
            for &o in mem(v) {
                for c in 0..cols {
                    let at = (j * cols + c) * 3;
                    for a in 0..3 {
                        t[(c, 3 * p + a)] =
                            self.prediction[(v, 3 * c + a)] + local[at + a] as f64 * s;
                        d[(c, 3 * p + a)] = f64::from(deltas[c][o][a]);
                    }
                }
                p += 1;
            }
        }
        let mut e = Mat::<f64>::zeros(count, 3 * pairs);
        let u = faer::MatRef::from_column_major_slice(decoded, count, cols);
        let w = faer::MatRef::from_column_major_slice(original, count, cols);
        matmul(&mut e, Accum::Replace, u, &t, 1.0, Par::Seq);
        matmul(&mut e, Accum::Add, w, &d, -1.0, Par::Seq);
        e
    }

    /// One vertex in expressions mode, the part that reads only its own integers (so
    /// vertices run in parallel): its error in every row (`count` rows for each of two
    /// copies per file vertex of `mem`, the first copies' from `blended`'s columns from
    /// pair `first` on, see [`Lattice::blend_part`]), then, where the largest is above the
    /// bound, one step of one integer at a time, the move that lowers it most, while one
    /// does.
    fn blend_prepare(
        &self,
        v: usize,
        mem: &[usize],
        count: usize,
        blended: &Mat<f64>,
        first: usize,
    ) -> Prepared {
        let Rows::Blend {
            decoded,
            rest,
            deltas,
            ..
        } = self.rows
        else {
            unreachable!("blend rows")
        };
        let cols = deltas.len();
        let s = self.step;
        // Each row is held twice per file vertex: laid on the source's own rest (`fxz decode
        // --template`, the rest's error left out; copy j) and as decoded (copy nm + j, the
        // first plus the rest's error), so both stay within the bound. Errors per axis, row
        // r of copy j at j·count + r; the first copies are `blended`'s columns.
        let nm = mem.len();
        let len = 2 * nm * count;
        let mut e: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; len]);
        for (j, &o) in mem.iter().enumerate() {
            for (a, ea) in e.iter_mut().enumerate() {
                let off = self.rest[v][a] - rest[o][a];
                let col = blended.col(3 * (first + j) + a);
                let (laid, with_rest) = ea.split_at_mut((nm + j) * count);
                for ((y, z), &x) in laid[j * count..(j + 1) * count]
                    .iter_mut()
                    .zip(&mut with_rest[..count])
                    .zip(col.iter())
                {
                    *y = x;
                    *z = x + off;
                }
            }
        }
        let n2: Vec<f64> = (0..len)
            .map(|i| e[0][i] * e[0][i] + e[1][i] * e[1][i] + e[2][i] * e[2][i])
            .collect();
        let worst2 = n2.iter().fold(0.0f64, |m, &x| m.max(x));
        let mut p = Prepared {
            e,
            n2,
            copies: 2 * nm,
            worst2,
            moves: Vec::new(),
        };
        let bound2 = self.bound * self.bound;
        while p.worst2 > bound2 && p.moves.len() < 4 * cols {
            let (i, _) =
                p.n2.iter()
                    .enumerate()
                    .fold((0, f64::MIN), |b, (i, &x)| if x > b.1 { (i, x) } else { b });
            let r = i % count;
            let mut best: Option<(f64, usize, usize, f64)> = None;
            for c in 0..cols {
                let u = decoded[c * count + r];
                if u == 0.0 {
                    continue;
                }
                for a in 0..3 {
                    let delta = if p.e[a][i] * u > 0.0 { -s } else { s };
                    // A move no better than the best so far (or than no move) is refused
                    // whatever its exact value.
                    let stop = best.map_or(p.worst2, |b| b.0);
                    let w2 = p.after(decoded, count, (c, a, delta), stop, Some(i));
                    if best.is_none_or(|b| w2 < b.0) {
                        best = Some((w2, c, a, delta));
                    }
                }
            }
            let step = match best {
                Some((w2, c, a, delta)) if w2 < p.worst2 => Some((w2, vec![(c, a, delta)])),
                _ if self.pairs => self.pair_lowering(&p, count, r, cols),
                _ => None,
            };
            let Some((w2, moves)) = step else { break };
            for (c, a, delta) in moves {
                p.apply(decoded, count, (c, a, delta));
                p.moves.push((c, a, if delta > 0.0 { 1 } else { -1 }));
            }
            p.worst2 = w2;
        }
        p
    }

    /// Two moves that together lower the largest error of a vertex that no single move
    /// lowers (its worst row is `r`): each of the [`PAIR_FIRSTS`] moves of an integer active
    /// in row r that leave the smallest largest error, then the best second move of any
    /// integer after it. `None` when no pair lowers it.
    fn pair_lowering(
        &self,
        p: &Prepared,
        count: usize,
        r: usize,
        cols: usize,
    ) -> Option<(f64, Vec<Move>)> {
        let Rows::Blend { decoded, .. } = self.rows else {
            return None;
        };
        let s = self.step;
        let mut firsts: Vec<(f64, usize, usize, f64)> = Vec::new();
        for c in (0..cols).filter(|&c| decoded[c * count + r] != 0.0) {
            for a in 0..3 {
                for delta in [-s, s] {
                    let w2 = p.after(decoded, count, (c, a, delta), f64::INFINITY, None);
                    firsts.push((w2, c, a, delta));
                }
            }
        }
        // Ties in the order tried, so the search is the same on every machine.
        firsts.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut pair: Option<(f64, Vec<Move>)> = None;
        for &(_, c1, a1, d1) in firsts.iter().take(PAIR_FIRSTS) {
            let mut q = p.clone();
            q.apply(decoded, count, (c1, a1, d1));
            for c in 0..cols {
                for a in 0..3 {
                    for delta in [-s, s] {
                        if c == c1 && a == a1 && delta == -d1 {
                            continue;
                        }
                        let stop = pair.as_ref().map_or(p.worst2, |b| b.0);
                        let w2 = q.after(decoded, count, (c, a, delta), stop, None);
                        if w2 < stop {
                            pair = Some((w2, vec![(c1, a1, d1), (c, a, delta)]));
                        }
                    }
                }
            }
        }
        pair
    }

    /// The sequential part of one vertex in expressions mode: its lowering's moves written
    /// into `q`, then every integer moved toward its prediction (which reads the neighbours
    /// settled before it) as far as the rows allow.
    fn blend_steer(
        &self,
        v: usize,
        mut p: Prepared,
        count: usize,
        earlier: &Earlier,
        q: &mut [i64],
        stats: &mut Settled,
    ) {
        let Rows::Blend {
            decoded, measured, ..
        } = self.rows
        else {
            unreachable!("blend rows")
        };
        let measured = *measured;
        let n = self.rest.len();
        let cols = decoded.len() / count.max(1);
        for &(c, a, d) in &p.moves {
            q[(c * n + v) * 3 + a] += d;
        }
        stats.lowered += p.moves.len();
        let lim2 = (self.bound * self.bound).max(p.worst2);
        self.steer(v, 0..cols, earlier, q, stats, |c, a, delta| {
            let fits = p.after(decoded, count, (c, a, delta), lim2, None) <= lim2;
            if fits {
                p.apply(decoded, count, (c, a, delta));
            }
            fits
        });
        // The decoded copies (the rest's error included) are the second half.
        let measured = measured.min(count);
        stats.worst.resize(measured, 0.0);
        for j in p.copies / 2..p.copies {
            for (w, &x) in stats.worst.iter_mut().zip(&p.n2[j * count..]) {
                *w = w.max(x.sqrt());
            }
        }
    }

    /// [`Lattice::settle`] in expressions mode over the vertices `part` (in traversal
    /// order), writing only their integers in `q`: each chunk of [`CHUNK`] vertices is
    /// prepared (on `threads` threads) from a copy of its integers while the chunk before it
    /// is steered, which reads its own and earlier vertices' integers.
    #[allow(clippy::too_many_arguments)]
    fn blend_settle_part(
        &self,
        part: &[u32],
        count: usize,
        threads: usize,
        start: &[usize],
        members: &[usize],
        earlier: &Earlier,
        q: &mut [i64],
    ) -> Settled {
        let n = self.rest.len();
        let cols = self.prediction.ncols() / 3;
        let mut stats = Settled::default();
        let mem = |v: usize| &members[start[v]..start[v + 1]];
        // A chunk's preparation reads only its own vertices' integers, which no other
        // vertex's steering writes: each chunk is prepared from a copy of them while the
        // chunk before it is steered (the same moves).
        let gather = |chunk: &[u32], q: &[i64]| gather(chunk, q, n, cols);
        let prepare_part = |part: &[u32], local: &[i64]| -> Vec<Prepared> {
            let blended = self.blend_part(part, &mem, count, local);
            let mut first = 0;
            part.iter()
                .map(|&v| {
                    let mem = mem(v as usize);
                    let p = self.blend_prepare(v as usize, mem, count, &blended, first);
                    first += mem.len();
                    p
                })
                .collect()
        };
        let prepare = |chunk: &[u32], local: &[i64]| -> Vec<Prepared> {
            if threads <= 1 {
                return prepare_part(chunk, local);
            }
            let per = chunk.len().div_ceil(threads);
            std::thread::scope(|sc| {
                let handles: Vec<_> = chunk
                    .chunks(per)
                    .zip(local.chunks(per * cols * 3))
                    .map(|(part, l)| sc.spawn(move || prepare_part(part, l)))
                    .collect();
                handles
                    .into_iter()
                    .flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            })
        };
        let chunks: Vec<&[u32]> = part.chunks(CHUNK).collect();
        let mut prepared = chunks
            .first()
            .map_or_else(Vec::new, |c| prepare(c, &gather(c, q)));
        for (i, chunk) in chunks.iter().enumerate() {
            let this = std::mem::take(&mut prepared);
            let next = chunks.get(i + 1).map(|c| (*c, gather(c, q)));
            let steer = |q: &mut [i64], stats: &mut Settled| {
                for (&v, p) in chunk.iter().zip(this) {
                    self.blend_steer(v as usize, p, count, earlier, q, stats);
                }
            };
            match next {
                Some((c, local)) => std::thread::scope(|sc| {
                    let h = sc.spawn(move || prepare(c, &local));
                    steer(q, &mut stats);
                    prepared = h.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                }),
                None => steer(q, &mut stats),
            }
        }
        stats
    }

    /// Moves every integer of vertex v in `cols` that is off its prediction onto it, or as
    /// close as `try_move(column, axis, delta)` accepts (it applies the move when it does),
    /// the nearest first (the cheapest to move).
    fn steer(
        &self,
        v: usize,
        cols: std::ops::Range<usize>,
        earlier: &Earlier,
        q: &mut [i64],
        stats: &mut Settled,
        mut try_move: impl FnMut(usize, usize, f64) -> bool,
    ) {
        let n = self.rest.len();
        let mut cand: Vec<(i64, usize, usize, i64)> = Vec::new();
        for c in cols {
            for a in 0..3 {
                let pr = self.predicted(q, earlier, n, c, v, a);
                let x0 = q[(c * n + v) * 3 + a] - pr;
                if x0 != 0 {
                    cand.push((x0.abs(), c, a, pr));
                }
            }
        }
        cand.sort_unstable_by_key(|&(m, c, a, _)| (m, c, a));
        stats.off_prediction += cand.len();
        for (m, c, a, pr) in cand {
            let at = (c * n + v) * 3 + a;
            let sign = (q[at] - pr).signum();
            for t in 0..m {
                let want = pr + sign * t;
                if try_move(c, a, (want - q[at]) as f64 * self.step) {
                    q[at] = want;
                    if t == 0 {
                        stats.onto += 1;
                    } else {
                        stats.closer += 1;
                    }
                    break;
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn frames_vertex(
        &self,
        c: usize,
        v: usize,
        mem: &[usize],
        original: &(dyn Fn(usize, usize) -> [f64; 3] + Sync),
        earlier: &Earlier,
        q: &mut [i64],
        e: &mut Vec<[f64; 3]>,
        stats: &mut Settled,
    ) {
        let n = self.rest.len();
        let s = self.step;
        let at = |a: usize| (c * n + v) * 3 + a;
        let x: [f64; 3] = std::array::from_fn(|a| {
            self.rest[v][a] + self.prediction[(v, 3 * c + a)] + q[at(a)] as f64 * s
        });
        e.clear();
        for &o in mem {
            let want = original(c, o);
            e.push(std::array::from_fn(|a| x[a] - want[a]));
        }
        let norm2 = |x: &[f64; 3]| x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        let worst = e.iter().map(norm2).fold(0.0f64, f64::max).sqrt();
        let lim2 = self.bound.max(worst).powi(2);
        self.steer(v, c..c + 1, earlier, q, stats, |_, a, delta| {
            let fits = e.iter().all(|x| {
                let mut y = *x;
                y[a] += delta;
                norm2(&y) <= lim2
            });
            if fits {
                for x in e.iter_mut() {
                    x[a] += delta;
                }
            }
            fits
        });
        let left = e.iter().map(norm2).fold(0.0f64, f64::max).sqrt();
        if stats.worst.len() <= c {
            stats.worst.resize(c + 1, 0.0);
        }
        stats.worst[c] = stats.worst[c].max(left);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic generator in [−1, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// A strip of `len` vertices (triangles i, i+1, i+2) from vertex `first`.
    fn strip(first: u32, len: u32) -> Vec<[u32; 3]> {
        (0..len - 2)
            .map(|i| [first + i, first + i + 1, first + i + 2])
            .collect()
    }

    /// Later vertices whose earliest earlier neighbour lies before split k, counted one by
    /// one (the reference for `quiet_split`'s difference array).
    fn straddling(order: &[u32], earlier: &Earlier, k: usize) -> usize {
        let pos = |w: u32| order.iter().position(|&x| x == w).unwrap();
        order[k..]
            .iter()
            .filter(|&&v| earlier.of(v as usize).iter().any(|&w| pos(w) < k))
            .count()
    }

    #[test]
    fn the_settles_split_is_a_boundary_no_vertex_straddles_or_none() {
        // Two strips: the split falls between them, where nothing straddles.
        let mut tris = strip(0, 11);
        tris.extend(strip(11, 9));
        let (order, _) = traversal_order(20, &tris);
        let earlier = Earlier::new(20, &tris, &order);
        let k = quiet_split(&order, &earlier).expect("a boundary between the strips");
        assert_eq!(
            order[k], 11,
            "the second strip's first vertex begins the second half"
        );
        assert_eq!(straddling(&order, &earlier, k), 0);
        // Three strips, the boundaries at 9 and 17 of 30: the one nearer the middle.
        let mut tris = strip(0, 9);
        tris.extend(strip(9, 8));
        tris.extend(strip(17, 13));
        let (order, _) = traversal_order(30, &tris);
        let earlier = Earlier::new(30, &tris, &order);
        let k = quiet_split(&order, &earlier).expect("a boundary within the middle half");
        assert_eq!(k, 17);
        assert_eq!(straddling(&order, &earlier, k), 0);
        // One grid-like surface: every position is straddled (checked by direct count), so
        // the settle does not split it.
        let grid = crate::mesh::grid_triangles(8);
        let n = 64;
        let (order, _) = traversal_order(n, &grid);
        let earlier = Earlier::new(n, &grid, &order);
        assert!((1..n).all(|j| straddling(&order, &earlier, j) > 0));
        assert_eq!(quiet_split(&order, &earlier), None);
    }

    #[test]
    fn a_moves_largest_error_is_the_rows_maximum_or_a_value_over_the_stop() {
        // Odd row counts leave a tail after the lanes and the blocks; the naive maximum
        // over every row of every copy is the reference.
        let mut g = Lcg(7);
        for count in [1usize, 5, 8, 63, 64, 65, 390] {
            let copies = 4;
            let cols = 3;
            let e: [Vec<f64>; 3] =
                std::array::from_fn(|_| (0..copies * count).map(|_| g.next()).collect());
            let n2: Vec<f64> = (0..copies * count)
                .map(|i| e[0][i] * e[0][i] + e[1][i] * e[1][i] + e[2][i] * e[2][i])
                .collect();
            let decoded: Vec<f64> = (0..cols * count).map(|_| g.next()).collect();
            let p = Prepared {
                e,
                n2,
                copies,
                worst2: 0.0,
                moves: Vec::new(),
            };
            for (c, a, delta) in [(0, 0, 0.3), (1, 2, -0.7), (2, 1, 0.05)] {
                let naive = (0..copies * count)
                    .map(|i| {
                        let d = decoded[c * count + i % count] * delta;
                        p.n2[i] + d * (2.0 * p.e[a][i] + d)
                    })
                    .fold(0.0f64, f64::max);
                assert_eq!(
                    p.after(&decoded, count, (c, a, delta), f64::INFINITY, None),
                    naive
                );
                for (stop, first) in [0.5, 0.999, 1.0, 2.0]
                    .into_iter()
                    .flat_map(|k| [(k * naive, None), (k * naive, Some(count / 2))])
                {
                    let got = p.after(&decoded, count, (c, a, delta), stop, first);
                    if naive > stop {
                        assert!(got > stop && got <= naive, "{got} for stop {stop}");
                    } else {
                        assert_eq!(got, naive);
                    }
                }
            }
        }
    }

    /// A k × k grid of vertices, two triangles a cell.
    fn grid(k: u32) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let p = (0..k * k)
            .map(|i| [f64::from(i % k), f64::from(i / k), 0.0])
            .collect();
        (p, crate::mesh::grid_triangles(k))
    }

    /// Every row's error at every vertex as decoded, written out from the definition: the
    /// decoded rest `qrest` + Σ decoded · (prediction + q·s) against the source's rest +
    /// Σ original · Δ.
    fn blend_errors(
        rows: &Rows<'_>,
        qrest: &[[f64; 3]],
        pred: &Mat<f64>,
        q: &[i64],
        s: f64,
    ) -> Vec<Vec<f64>> {
        let Rows::Blend {
            count,
            decoded,
            original,
            deltas,
            rest,
            ..
        } = rows
        else {
            unreachable!()
        };
        let n = qrest.len();
        (0..n)
            .map(|v| {
                (0..*count)
                    .map(|r| {
                        let mut e2 = 0.0;
                        for a in 0..3 {
                            let mut x = qrest[v][a] - rest[v][a];
                            for c in 0..deltas.len() {
                                let t = pred[(v, 3 * c + a)] + q[(c * n + v) * 3 + a] as f64 * s;
                                x += decoded[c * count + r] * t
                                    - original[c * count + r] * f64::from(deltas[c][v][a]);
                            }
                            e2 += x * x;
                        }
                        e2.sqrt()
                    })
                    .collect()
            })
            .collect()
    }

    /// The integers that are not their predictor-1 prediction, from a traversal and
    /// neighbour lists written out here (breadth-first over sorted triangle neighbours).
    fn off_prediction(n: usize, tris: &[[u32; 3]], q: &[i64], cols: usize) -> usize {
        let mut nb = vec![std::collections::BTreeSet::new(); n];
        for t in tris {
            for &a in t {
                for &b in t {
                    if a != b {
                        nb[a as usize].insert(b as usize);
                    }
                }
            }
        }
        let (mut order, mut seen) = (Vec::new(), vec![false; n]);
        for s in 0..n {
            if seen[s] {
                continue;
            }
            seen[s] = true;
            let mut queue = std::collections::VecDeque::from([s]);
            while let Some(v) = queue.pop_front() {
                order.push(v);
                for &w in &nb[v] {
                    if !seen[w] {
                        seen[w] = true;
                        queue.push_back(w);
                    }
                }
            }
        }
        let mut pos = vec![0; n];
        for (k, &v) in order.iter().enumerate() {
            pos[v] = k;
        }
        let mut off = 0;
        for c in 0..cols {
            for v in 0..n {
                let before: Vec<usize> =
                    nb[v].iter().copied().filter(|&w| pos[w] < pos[v]).collect();
                for a in 0..3 {
                    let k = before.len() as f64;
                    let p = if before.is_empty() {
                        0
                    } else {
                        let s: i64 = before.iter().map(|&w| q[(c * n + w) * 3 + a]).sum();
                        (s as f64 / k + 0.5).floor() as i64
                    };
                    off += usize::from(q[(c * n + v) * 3 + a] != p);
                }
            }
        }
        off
    }

    /// Two targets of 0.4 steps each, played together: rounding gives 0 and 0, so the frame
    /// is 0.8 steps off, over a bound of 0.65. One of them moved to 1 brings the frame to
    /// 0.2 and leaves that target alone 0.6 steps off: within the bound.
    #[test]
    fn a_vertex_that_rounding_leaves_over_the_bound_is_brought_within_it() {
        let rest = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let tris = [[0u32, 1, 2]];
        let deltas = vec![vec![[0.4f32, 0.0, 0.0]; 3]; 2];
        let count = 3; // the frame, then each target alone
        let decoded = vec![1.0, 1.0, 0.0, 1.0, 0.0, 1.0];
        let rows = Rows::Blend {
            count,
            decoded: decoded.clone(),
            original: decoded,
            rest: &rest,
            deltas: &deltas,
            measured: 1,
        };
        let pred = Mat::<f64>::zeros(3, 6);
        let map = [0u32, 1, 2];
        let l = Lattice {
            step: 1.0,
            predictor: 1,
            triangles: &tris,
            rest: &rest,
            prediction: &pred,
            file_to_welded: &map,
            rows: &rows,
            bound: 0.65,
            pairs: false,
            references: &[],
        };
        let mut q = vec![0i64; 2 * 3 * 3];
        let before = blend_errors(&rows, &rest, &pred, &q, 1.0);
        assert!(
            before.iter().all(|v| (v[0] - 0.8).abs() < 1e-6),
            "{before:?}"
        );
        let st = l.settle(&mut q);
        let after = blend_errors(&rows, &rest, &pred, &q, 1.0);
        for (v, e) in after.iter().enumerate() {
            for (r, &x) in e.iter().enumerate() {
                assert!(x <= 0.65 + 1e-12, "vertex {v} row {r}: {x}");
            }
        }
        assert!(st.lowered >= 3, "{st:?}");
        let frame = after.iter().map(|e| e[0]).fold(0.0, f64::max);
        assert_eq!(st.worst.len(), 1, "{st:?}");
        assert!(
            (st.worst[0] - frame).abs() < 1e-12,
            "{st:?} against {frame}"
        );
    }

    /// Three targets whose rounding leaves errors −0.43, 0.46 and 0.29 steps, played in two
    /// frames with weights (0, 1, ½) and (½, 1, 0): the first frame is 0.605 steps off, over
    /// a bound of 0.6, and every single move of one integer by one step leaves some row at
    /// least that far off. The pair (first +1, second −1) brings every row within 0.57.
    #[test]
    fn a_vertex_no_single_move_lowers_is_lowered_by_a_pair() {
        let rest = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let tris = [[0u32, 1, 2]];
        let errors = [-0.43f32, 0.46, 0.29];
        // Error = Σ w (prediction + q·s − Δ) with prediction 0 and q 0: Δ = −error.
        let deltas: Vec<Vec<[f32; 3]>> = errors.iter().map(|&e| vec![[-e, 0.0, 0.0]; 3]).collect();
        let count = 5; // two frames, then each target alone
        let frames = [[0.0, 1.0, 0.5], [0.5, 1.0, 0.0]];
        let mut weights = vec![0.0; 3 * count];
        for c in 0..3 {
            for (f, w) in frames.iter().enumerate() {
                weights[c * count + f] = w[c];
            }
            weights[c * count + 2 + c] = 1.0;
        }
        let rows = Rows::Blend {
            count,
            decoded: weights.clone(),
            original: weights,
            rest: &rest,
            deltas: &deltas,
            measured: 2,
        };
        let pred = Mat::<f64>::zeros(3, 9);
        let map = [0u32, 1, 2];
        let single = Lattice {
            step: 1.0,
            predictor: 0,
            triangles: &tris,
            rest: &rest,
            prediction: &pred,
            file_to_welded: &map,
            rows: &rows,
            bound: 0.6,
            pairs: false,
            references: &[],
        };
        let q = vec![0i64; 3 * 3 * 3];
        let stuck = single.lowered_worst(&q).expect("blend rows");
        assert!((stuck[0] - 0.605).abs() < 1e-6, "{stuck:?}");
        let paired = Lattice {
            pairs: true,
            ..single
        };
        let mut q = q;
        let st = paired.settle(&mut q);
        for (v, e) in blend_errors(&rows, &rest, &pred, &q, 1.0)
            .iter()
            .enumerate()
        {
            for (r, &x) in e.iter().enumerate() {
                assert!(x <= 0.6 + 1e-6, "vertex {v} row {r}: {x} ({q:?})");
            }
        }
        assert!(st.lowered >= 2 * 3, "{st:?}");
    }

    /// Random targets, weights and a basis prediction on a grid: every row stays within the
    /// bound (or within the vertex's own rounded error where that is larger), and fewer
    /// integers are off the decoder's prediction than after rounding.
    #[test]
    fn settled_integers_stay_within_the_bound_and_leave_the_prediction_less_often() {
        // One chunk of vertices, and three (each prepared while the one before is steered).
        for k in [6, 24] {
            for pairs in [false, true] {
                settle_within_the_bound(k, pairs);
            }
        }
    }

    fn settle_within_the_bound(k: u32, pairs: bool) {
        let (rest, tris) = grid(k);
        let n = rest.len();
        let (cols, frames) = (3usize, 12usize);
        let mut g = Lcg(7);
        let deltas: Vec<Vec<[f32; 3]>> = (0..cols)
            .map(|_| {
                (0..n)
                    .map(|_| std::array::from_fn(|_| (0.5 * g.next()) as f32))
                    .collect()
            })
            .collect();
        let count = frames + cols;
        let mut original = vec![0.0; cols * count];
        for c in 0..cols {
            for f in 0..frames {
                original[c * count + f] = (0.5 * (g.next() + 1.0) * 100.0).round() / 100.0;
            }
            original[c * count + frames + c] = 1.0;
        }
        let rows = Rows::Blend {
            count,
            decoded: original.clone(),
            original,
            rest: &rest,
            deltas: &deltas,
            measured: frames,
        };
        // A smooth, imperfect fit: the targets plus a small error.
        let mut pred = Mat::<f64>::zeros(n, 3 * cols);
        for v in 0..n {
            for c in 0..cols {
                for a in 0..3 {
                    pred[(v, 3 * c + a)] = f64::from(deltas[c][v][a]) + 0.02 * g.next();
                }
            }
        }
        let s = 0.01;
        let mut q = vec![0i64; cols * n * 3];
        for c in 0..cols {
            for v in 0..n {
                for a in 0..3 {
                    q[(c * n + v) * 3 + a] =
                        ((f64::from(deltas[c][v][a]) - pred[(v, 3 * c + a)]) / s).round() as i64;
                }
            }
        }
        // Decoded rest positions off the source's (the rows' two copies then differ).
        let qrest: Vec<[f64; 3]> = rest
            .iter()
            .map(|p| std::array::from_fn(|a| p[a] + 0.004 * g.next()))
            .collect();
        // A vertex's own rounded error: the larger of its two copies'.
        let rounded: Vec<Vec<f64>> = blend_errors(&rows, &qrest, &pred, &q, s)
            .into_iter()
            .zip(blend_errors(&rows, &rest, &pred, &q, s))
            .map(|(a, b)| a.iter().zip(&b).map(|(x, y)| x.max(*y)).collect())
            .collect();
        let bound = 0.03;
        let map: Vec<u32> = (0..n as u32).collect();
        let l = Lattice {
            step: s,
            predictor: 1,
            triangles: &tris,
            rest: &qrest,
            prediction: &pred,
            file_to_welded: &map,
            rows: &rows,
            bound,
            pairs,
            references: &[],
        };
        let off_before = off_prediction(n, &tris, &q, cols);
        // The lowering alone: no measured row is worse than rounding left its worst vertex
        // (the lowering only takes moves that lower a vertex's largest error), and with a
        // bound nothing is over, it is exactly rounding's own rows as decoded.
        let lowered = l.lowered_worst(&q).expect("blend rows");
        assert_eq!(lowered.len(), frames);
        let rounded_max = rounded.iter().flatten().copied().fold(0.0f64, f64::max);
        assert!(
            lowered.iter().all(|&w| w <= rounded_max + 1e-12),
            "{lowered:?}"
        );
        let loose = Lattice {
            bound: 2.0 * rounded_max,
            ..l
        };
        let as_rounded = blend_errors(&rows, &qrest, &pred, &q, s);
        for (r, &w) in loose
            .lowered_worst(&q)
            .expect("blend rows")
            .iter()
            .enumerate()
        {
            let want = as_rounded.iter().map(|e| e[r]).fold(0.0f64, f64::max);
            assert!((w - want).abs() < 1e-12, "row {r}: {w} against {want}");
        }
        let st = l.settle(&mut q);
        // Where the lowering brought every vertex within the bound, so did the settle.
        if lowered.iter().all(|&w| w <= bound) {
            assert!(st.worst.iter().all(|&w| w <= bound + 1e-12), "{st:?}");
        }
        let settled = blend_errors(&rows, &qrest, &pred, &q, s);
        for v in 0..n {
            let own = rounded[v].iter().copied().fold(bound, f64::max);
            for (r, &x) in settled[v].iter().enumerate() {
                assert!(x <= own + 1e-12, "vertex {v} row {r}: {x} > {own}");
            }
        }
        // The worst it reports in each frame (the measured rows), as the definition gives.
        assert_eq!(st.worst.len(), frames);
        for (r, &w) in st.worst.iter().enumerate() {
            let want = settled.iter().map(|e| e[r]).fold(0.0f64, f64::max);
            assert!((w - want).abs() < 1e-12, "row {r}: {w} against {want}");
        }
        let off_after = off_prediction(n, &tris, &q, cols);
        assert!(
            off_after < off_before,
            "{off_after} of {off_before} off the prediction ({st:?})"
        );
    }

    /// Frames-mode settles on a 3×3 grid whose every vertex moves by `moves[c]` on x in frame
    /// c: the integers rounded at step 0.1, then settled within a bound of 0.07 toward the
    /// previous frame's integers, or each frame's reference's (`references`). Returns the
    /// vertex count, the settled integers and the settle's report.
    fn settled_moves(moves: &[f64], references: &[u32]) -> (usize, Vec<i64>, Settled) {
        let (rest, tris) = grid(3);
        let n = rest.len();
        let original =
            |c: usize, o: usize| -> [f64; 3] { [rest[o][0] + moves[c], rest[o][1], rest[o][2]] };
        let rows = Rows::Frames {
            original: &original,
        };
        let pred = Mat::<f64>::zeros(n, 3 * moves.len());
        let map: Vec<u32> = (0..n as u32).collect();
        let l = Lattice {
            step: 0.1,
            predictor: 0,
            triangles: &tris,
            rest: &rest,
            prediction: &pred,
            file_to_welded: &map,
            rows: &rows,
            bound: 0.07,
            pairs: false,
            references,
        };
        let mut q = vec![0i64; moves.len() * n * 3];
        for (c, &m) in moves.iter().enumerate() {
            for v in 0..n {
                q[(c * n + v) * 3] = (m / 0.1f64).round() as i64;
            }
        }
        let st = l.settle(&mut q);
        (n, q, st)
    }

    /// Frames mode: each frame within the bound, and a vertex that barely moves keeps the
    /// previous frame's integer (the cheapest value with predictor 0).
    #[test]
    fn a_frame_keeps_the_previous_integer_where_the_bound_allows() {
        // Frame 0 moves every vertex by 0.30 on x, frame 1 by 0.36: rounded at step 0.1
        // they are 3 and 4, but 3 in frame 1 is only 0.06 off, within a bound of 0.07.
        let moves = [0.30, 0.36];
        assert_eq!((moves[1] / 0.1f64).round(), 4.0);
        let (n, q, st) = settled_moves(&moves, &[]);
        assert_eq!(st.worst.len(), 2, "{st:?}");
        for c in 0..2 {
            let mut worst = 0.0f64;
            for v in 0..n {
                let x = q[(c * n + v) * 3] as f64 * 0.1 - moves[c];
                worst = worst.max(x.abs());
            }
            assert!(
                (st.worst[c] - worst).abs() < 1e-12,
                "{st:?} against {worst}"
            );
        }
        for v in 0..n {
            assert_eq!(q[(n + v) * 3], 3, "vertex {v} keeps frame 0's integer");
            let err = (q[(n + v) * 3] as f64 * 0.1 - moves[1]).abs();
            assert!(err <= 0.07, "{err}");
        }
    }

    /// Frames mode with a column reference: a frame whose base is an earlier frame than the
    /// previous one keeps that frame's integer where the bound allows, which it could not
    /// reach from the previous frame's.
    #[test]
    fn a_frame_keeps_its_reference_frames_integer_where_the_bound_allows() {
        // Frame 2 (0.36) returns to frame 0 (0.30) after frame 1 (0.80): it rounds to 4,
        // nowhere near frame 1's 8, and frame 0's 3 is 0.06 off, within 0.07.
        let moves = [0.30, 0.80, 0.36];
        let (n, previous, st) = settled_moves(&moves, &[]);
        assert!(st.worst.iter().all(|&w| w <= 0.07 + 1e-12), "{st:?}");
        let (_, referenced, st) = settled_moves(&moves, &[0, 0, 0]);
        assert!(st.worst.iter().all(|&w| w <= 0.07 + 1e-12), "{st:?}");
        for v in 0..n {
            assert_eq!(previous[(2 * n + v) * 3], 4, "vertex {v} rounds in frame 2");
            assert_eq!(
                referenced[(2 * n + v) * 3],
                3,
                "vertex {v} keeps frame 0's integer"
            );
            assert_eq!(
                referenced[(n + v) * 3],
                8,
                "vertex {v}'s frame 1 is its own"
            );
        }
    }
}
