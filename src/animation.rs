//! What every reader produces and every encoder stage consumes: an [`Animation`] (rest mesh
//! plus either morph targets with a weight track, or per-frame positions), its named clips,
//! and the track evaluation (`weights_at`) that playback and measurement share.

use crate::error::{Error, Result};
pub use crate::format::Interpolation;
/// Largest |weight| an animation may key: morph weights are of order 1 (glTF players clamp
/// nothing, so a few units either way are kept); 1e12 is a broken file, not a face.
pub const MAX_WEIGHT: f32 = 1e6;

/// Most weights (keys × targets) a resampled track may hold: 64 Mi, 256 MiB of f32.
pub const MAX_RESAMPLED_WEIGHTS: usize = 64 << 20;

/// The weights of a track at time `t`: held before the first and after the last key,
/// linear between keys or held for STEP. `times` is non-empty, one row of `weights` a key.
pub fn weights_at(
    times: &[f64],
    weights: &[Vec<f32>],
    t: f64,
    interpolation: Interpolation,
) -> Vec<f64> {
    let k = times.partition_point(|&x| x <= t);
    if k == 0 {
        weights[0].iter().map(|&x| x as f64).collect()
    } else if k >= times.len() || interpolation == Interpolation::Step {
        weights[k.min(times.len()) - 1]
            .iter()
            .map(|&x| x as f64)
            .collect()
    } else {
        let (t0, t1) = (times[k - 1], times[k]);
        let s = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        weights[k - 1]
            .iter()
            .zip(&weights[k])
            .map(|(&a, &b)| a as f64 + s * (b as f64 - a as f64))
            .collect()
    }
}

/// What moves the mesh.
#[derive(Debug, Clone)]
pub enum Content {
    /// Per-frame positions (vertex caches).
    Frames {
        /// Time of each frame, seconds.
        times: Vec<f64>,
        /// Positions per frame, one entry per file vertex.
        frames: Vec<Vec<[f32; 3]>>,
    },
    /// Blendshapes and (optionally) weight tracks sampled at key times.
    Targets {
        /// Target names (may be generated).
        names: Vec<String>,
        /// Position deltas per target, one entry per file vertex.
        deltas: Vec<Vec<[f32; 3]>>,
        /// Key times, seconds (empty: no animation).
        times: Vec<f64>,
        /// Weights per key, one per target.
        weights: Vec<Vec<f32>>,
        /// How weights play between keys.
        interpolation: Interpolation,
        /// Named clips (a glTF file's animations) back to back in the track, in key order;
        /// empty: one unnamed clip.
        clips: Vec<Clip>,
        /// Each target's default weight, the pose shown when no animation plays (glTF's
        /// mesh or node `weights`); empty: every weight 0.
        default_weights: Vec<f32>,
    },
}

/// A named part of a weight track: keys `first_key` up to the next clip's first key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Clip {
    /// The clip's name (a glTF animation's name, or `animation_N`).
    pub name: String,
    /// Index of its first key in the track.
    pub first_key: usize,
}

/// A mesh with its animation, in file vertex order and model units.
#[derive(Debug, Clone)]
pub struct Animation {
    /// Where it came from (for messages).
    pub source: String,
    /// Rest positions.
    pub rest: Vec<[f64; 3]>,
    /// Triangles.
    pub triangles: Vec<[u32; 3]>,
    /// The motion.
    pub content: Content,
}

impl Animation {
    /// Number of file vertices.
    pub fn vertex_count(&self) -> usize {
        self.rest.len()
    }

    /// Number of playable frames (key times for targets; targets themselves when there is
    /// no weight track).
    pub fn frame_count(&self) -> usize {
        match &self.content {
            Content::Frames { frames, .. } => frames.len(),
            Content::Targets { times, deltas, .. } => {
                if times.is_empty() {
                    deltas.len()
                } else {
                    times.len()
                }
            }
        }
    }

    /// Displacement of frame `f` from the rest pose, n × 3 row-major. For targets without a
    /// weight track, frame f is target f at weight 1.
    pub fn frame_displacement(&self, f: usize) -> Vec<f64> {
        let n = self.vertex_count();
        let mut out = vec![0.0f64; 3 * n];
        match &self.content {
            Content::Frames { frames, .. } => {
                for (i, (p, r)) in frames[f].iter().zip(&self.rest).enumerate() {
                    for a in 0..3 {
                        out[3 * i + a] = p[a] as f64 - r[a];
                    }
                }
            }
            Content::Targets {
                deltas,
                times,
                weights,
                ..
            } => {
                if times.is_empty() {
                    for (i, d) in deltas[f].iter().enumerate() {
                        for a in 0..3 {
                            out[3 * i + a] = d[a] as f64;
                        }
                    }
                } else {
                    add_blend(&mut out, deltas, weights[f].iter().map(|&w| f64::from(w)));
                }
            }
        }
        out
    }

    /// Positions at time `t` of an animation with a weight track, n × 3 row-major: weights
    /// with the track's interpolation (linear, or held for STEP), clamped to the first and
    /// last keys. `None` for a vertex cache or targets without a track.
    pub fn positions_at(&self, t: f64) -> Option<Vec<f64>> {
        let Content::Targets {
            deltas,
            times,
            weights,
            interpolation,
            ..
        } = &self.content
        else {
            return None;
        };
        if times.is_empty() {
            return None;
        }
        let w = weights_at(times, weights, t, *interpolation);
        let mut out: Vec<f64> = self.rest.iter().flatten().copied().collect();
        add_blend(&mut out, deltas, w);
        Some(out)
    }

    /// Positions of frame `f`, n × 3 row-major.
    pub fn frame_positions(&self, f: usize) -> Vec<f64> {
        let mut d = self.frame_displacement(f);
        for (i, r) in self.rest.iter().enumerate() {
            for a in 0..3 {
                d[3 * i + a] += r[a];
            }
        }
        d
    }

    /// Positions of `count` frames from `start` into `out` (count × n × 3, row-major per
    /// frame): the same floats as [`Animation::frame_positions`] of each, in one pass over
    /// the targets for a tile of vertices and [`BLEND_FRAMES`] frames at a time. Frame by
    /// frame, every target streamed the frame's whole displacement through memory once
    /// (ICT-FaceKit: 55 passes over 640 kB a frame).
    ///
    /// The frames must be in range and `out` sized for them (the encoder's callers size it).
    pub(crate) fn frame_positions_into(&self, start: usize, count: usize, out: &mut [f64]) {
        let n3 = 3 * self.vertex_count();
        assert!(start + count <= self.frame_count() && out.len() == count * n3);
        let rest = self.rest.as_flattened();
        let (deltas, weights) = match &self.content {
            Content::Targets {
                deltas,
                times,
                weights,
                ..
            } if !times.is_empty() => (deltas, weights),
            _ => {
                for (i, o) in out.chunks_exact_mut(n3.max(1)).enumerate() {
                    o.copy_from_slice(&self.frame_positions(start + i));
                }
                return;
            }
        };
        // Per frame and coordinate the sum runs over the targets in order from zero, zero
        // weights skipped, then the rest is added: `frame_positions`' order, so the floats
        // are the same.
        for f0 in (0..count).step_by(BLEND_FRAMES) {
            let group = BLEND_FRAMES.min(count - f0);
            for e0 in (0..n3).step_by(BLEND_TILE) {
                let e1 = (e0 + BLEND_TILE).min(n3);
                for g in 0..group {
                    out[(f0 + g) * n3 + e0..(f0 + g) * n3 + e1].fill(0.0);
                }
                for (j, d) in deltas.iter().enumerate() {
                    let d = &d.as_flattened()[e0..e1];
                    for g in 0..group {
                        let w = f64::from(weights[start + f0 + g][j]);
                        if w == 0.0 {
                            continue;
                        }
                        let o = &mut out[(f0 + g) * n3 + e0..(f0 + g) * n3 + e1];
                        for (o, &x) in o.iter_mut().zip(d) {
                            *o += w * f64::from(x);
                        }
                    }
                }
                for g in 0..group {
                    let o = &mut out[(f0 + g) * n3 + e0..(f0 + g) * n3 + e1];
                    for (o, &r) in o.iter_mut().zip(&rest[e0..e1]) {
                        *o += r;
                    }
                }
            }
        }
    }

    /// Sets the frame rate: a vertex cache's frames get times `f / fps` (replacing the
    /// file's own timing); a weight track is resampled at `fps` from its first to its last
    /// key with its own interpolation (linear between keys, or held for STEP).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a rate that is not positive and finite, or a resampled
    /// track of more than `max_keys` keys.
    pub fn retime(&mut self, fps: f64, max_keys: usize) -> Result<()> {
        if !((1e-3..=1e6).contains(&fps)) {
            return Err(Error::InvalidArgument(format!(
                "the resampling rate must be a number of frames a second in [0.001, 1e6], got {fps}"
            )));
        }
        match &mut self.content {
            Content::Frames { times, .. } => {
                for (f, t) in times.iter_mut().enumerate() {
                    *t = f as f64 / fps;
                }
            }
            Content::Targets {
                times,
                weights,
                interpolation,
                clips,
                ..
            } => {
                let (Some(&t0), Some(&t1)) = (times.first(), times.last()) else {
                    return Ok(());
                };
                let starts: Vec<f64> = clips
                    .iter()
                    .map(|c| times.get(c.first_key).copied().unwrap_or(t1))
                    .collect();
                let count = ((t1 - t0) * fps).floor() + 1.0;
                if !(count <= max_keys as f64) {
                    return Err(Error::InvalidArgument(format!(
                        "resampling at {fps} frames a second over {:.3} s gives {count} keys, more than {max_keys}",
                        t1 - t0
                    )));
                }
                // The resampled track holds count × K weights: bound the product, not the
                // keys alone (500 targets at a high rate are a lot of memory).
                let per = weights.first().map_or(0, Vec::len) as f64;
                if count * per > MAX_RESAMPLED_WEIGHTS as f64 {
                    return Err(Error::InvalidArgument(format!(
                        "resampling at {fps} frames a second gives {count} keys × {per} weights, more than {MAX_RESAMPLED_WEIGHTS}"
                    )));
                }
                let step = *interpolation == Interpolation::Step;
                let count = count as usize;
                let mut nt = Vec::with_capacity(count);
                let mut nw = Vec::with_capacity(count);
                for f in 0..count {
                    let t = t0 + f as f64 / fps;
                    let k = times.partition_point(|&x| x <= t);
                    let w = if k == 0 {
                        weights[0].clone()
                    } else if k >= times.len() {
                        weights[times.len() - 1].clone()
                    } else {
                        let (a, b) = (times[k - 1], times[k]);
                        let s = if step {
                            0.0
                        } else if b > a {
                            ((t - a) / (b - a)) as f32
                        } else {
                            0.0
                        };
                        weights[k - 1]
                            .iter()
                            .zip(&weights[k])
                            .map(|(&x, &y)| x + s * (y - x))
                            .collect()
                    };
                    nt.push(t);
                    nw.push(w);
                }
                // Each clip starts at the first resampled key at or after its old start.
                for (c, &st) in clips.iter_mut().zip(&starts) {
                    c.first_key = nt.partition_point(|&t| t < st - 1e-9);
                }
                clips.dedup_by(|b, a| b.first_key == a.first_key);
                *times = nt;
                *weights = nw;
            }
        }
        Ok(())
    }

    /// The arrays that welding must respect: every target delta, or every frame.
    pub fn motion_arrays(&self) -> Vec<&[[f32; 3]]> {
        match &self.content {
            Content::Frames { frames, .. } => frames.iter().map(|f| &f[..]).collect(),
            Content::Targets { deltas, .. } => deltas.iter().map(|f| &f[..]).collect(),
        }
    }

    /// The same animation with its vertices renumbered: vertex i of the result is vertex
    /// `source_of[i]` of this one (a permutation of `0 … n−1`), triangles following.
    ///
    /// # Panics
    /// If `source_of` is not a permutation of this animation's vertices (a caller's bug).
    pub fn reordered(&self, source_of: &[u32]) -> Animation {
        let n = self.vertex_count();
        assert_eq!(source_of.len(), n, "a permutation of the vertices");
        let mut new_of = vec![u32::MAX; n];
        for (i, &s) in source_of.iter().enumerate() {
            assert_eq!(
                new_of[s as usize],
                u32::MAX,
                "a permutation of the vertices"
            );
            new_of[s as usize] = i as u32;
        }
        self.remapped(source_of, &new_of)
    }

    /// The animation on the vertices `source_of` (new vertex i is vertex `source_of[i]`),
    /// every vertex v's triangles moved to new vertex `new_of[v]`: a permutation, or a
    /// subset where the vertices left out move exactly as the ones they are moved to (the
    /// copies that welding merges).
    ///
    /// # Panics
    /// If an index is out of range.
    pub fn remapped(&self, source_of: &[u32], new_of: &[u32]) -> Animation {
        assert_eq!(new_of.len(), self.vertex_count(), "a new vertex for each");
        let pick = |v: &[[f32; 3]]| -> Vec<[f32; 3]> {
            source_of.iter().map(|&s| v[s as usize]).collect()
        };
        // Only the per-vertex arrays change; names, times, weights and clips are kept.
        let mut content = self.content.clone();
        let per_vertex = match &mut content {
            Content::Frames { frames, .. } => frames,
            Content::Targets { deltas, .. } => deltas,
        };
        for v in per_vertex {
            *v = pick(v);
        }
        Animation {
            source: self.source.clone(),
            rest: source_of.iter().map(|&s| self.rest[s as usize]).collect(),
            triangles: self
                .triangles
                .iter()
                .map(|t| t.map(|v| new_of[v as usize]))
                .collect(),
            content,
        }
    }

    /// Checks that every number the encoder will use is finite: rest and frame positions,
    /// target deltas, weights and key times (key times also strictly increasing). One
    /// infinite weight would otherwise make the diagonal infinite and every step search
    /// endless; a NaN would hide from every error bound. (Finite values whose extent still
    /// overflows are caught where the encoder computes the diagonal.)
    ///
    /// # Errors
    /// [`Error::Input`] naming the source and where the bad value is.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::input(self.source.clone(), what));
        for (v, p) in self.rest.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return bad(format!("rest position of vertex {v} is not finite: {p:?}"));
            }
        }
        let check_times = |times: &[f64]| -> Result<()> {
            for (f, t) in times.iter().enumerate() {
                if !t.is_finite() {
                    return bad(format!("key time {f} is not finite ({t})"));
                }
                if f > 0 && !(*t > times[f - 1]) {
                    return bad(format!(
                        "key times must increase: key {f} is at {t} after {}",
                        times[f - 1]
                    ));
                }
            }
            Ok(())
        };
        match &self.content {
            Content::Frames { times, frames } => {
                check_times(times)?;
                for (f, fr) in frames.iter().enumerate() {
                    if let Some(v) = fr.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
                        return bad(format!(
                            "frame {f}, vertex {v}: position {:?} is not finite",
                            fr[v]
                        ));
                    }
                }
            }
            Content::Targets {
                names,
                deltas,
                times,
                weights,
                default_weights,
                ..
            } => {
                check_times(times)?;
                if !default_weights.is_empty() && default_weights.len() != deltas.len() {
                    return bad(format!(
                        "{} default weights for {} targets",
                        default_weights.len(),
                        deltas.len()
                    ));
                }
                if let Some(j) = default_weights
                    .iter()
                    .position(|x| !(x.abs() <= MAX_WEIGHT))
                {
                    return bad(format!(
                        "target {j}: default weight {} is not a finite number within ±{MAX_WEIGHT}",
                        default_weights[j]
                    ));
                }
                for (j, d) in deltas.iter().enumerate() {
                    if let Some(v) = d.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
                        let name = names.get(j).map(String::as_str).unwrap_or("");
                        return bad(format!(
                            "target {j} ({name:?}), vertex {v}: delta {:?} is not finite",
                            d[v]
                        ));
                    }
                }
                for (f, w) in weights.iter().enumerate() {
                    if let Some(j) = w.iter().position(|x| !(x.abs() <= MAX_WEIGHT)) {
                        return bad(format!(
                            "key {f}, target {j}: weight {} is not a finite number within ±{MAX_WEIGHT}",
                            w[j]
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// Bounding-box diagonal over the rest pose and every frame.
    pub fn diagonal(&self) -> f64 {
        self.diagonal_over(None)
    }

    /// [`Animation::diagonal`], bounding `frames` (every frame's positions, n × 3 each, as
    /// `frame_positions` gives them) instead of blending the frames again when given.
    pub(crate) fn diagonal_over(&self, frames: Option<&[f64]>) -> f64 {
        fn add(b: &mut [[f64; 3]; 2], p: &[f64]) {
            for a in 0..3 {
                b[0][a] = b[0][a].min(p[a]);
                b[1][a] = b[1][a].max(p[a]);
            }
        }
        let empty = [[f64::INFINITY; 3], [f64::NEG_INFINITY; 3]];
        let mut bounds = empty;
        for r in &self.rest {
            add(&mut bounds, r);
        }
        let parts: Vec<[[f64; 3]; 2]> = match frames {
            Some(frames) => {
                let mut b = empty;
                for p in frames.chunks_exact(3) {
                    add(&mut b, p);
                }
                vec![b]
            }
            // Otherwise every frame is blended to be bounded (ICT-FaceKit: 335 frames of 55
            // targets, about a second on one core), so the frames are split over the cores.
            None => std::thread::scope(|sc| {
                let handles: Vec<_> = frame_blocks(self.frame_count())
                    .map(|r| {
                        sc.spawn(move || {
                            let mut b = empty;
                            for f in r {
                                for p in self.frame_positions(f).chunks_exact(3) {
                                    add(&mut b, p);
                                }
                            }
                            b
                        })
                    })
                    .collect();
                // A part's panic is the caller's, as it would be without threads.
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                    .collect()
            }),
        };
        for b in &parts {
            merge(&mut bounds, b);
        }
        let [lo, hi] = bounds;
        let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }
}

/// Widens `bounds` by the box `part`, which may be empty (a frame block with no frames is
/// `[+inf, -inf]`: taken as two points, its corners had widened the box to infinity).
fn merge(bounds: &mut [[f64; 3]; 2], part: &[[f64; 3]; 2]) {
    for a in 0..3 {
        bounds[0][a] = bounds[0][a].min(part[0][a]);
        bounds[1][a] = bounds[1][a].max(part[1][a]);
    }
}

/// `count` frames split into contiguous blocks, one per core (at most 8): how every
/// frame-parallel pass of the library shares the work. Always at least one block, which may
/// be empty.
/// Adds `Σ_k w_k · Δ_k` to `out` (n × 3 row-major), target by target in their order,
/// skipping zero weights. Each target is read as one flat slice, so the loop vectorises:
/// the same sums as vertex by vertex, in half the time (ICT-FaceKit's encode blends every
/// frame twice, for the diagonal and the frames it holds: 1.4 → 0.7 s of CPU).
/// Frames [`Animation::frame_positions_into`] blends in one pass over the targets.
const BLEND_FRAMES: usize = 8;
/// Coordinates of a tile (512 vertices): the tile's sums of every frame of a pass stay in
/// cache while each target's tile is read once.
const BLEND_TILE: usize = 1536;

fn add_blend(out: &mut [f64], deltas: &[Vec<[f32; 3]>], weights: impl IntoIterator<Item = f64>) {
    for (d, w) in deltas.iter().zip(weights) {
        if w == 0.0 {
            continue;
        }
        for (o, &x) in out.iter_mut().zip(d.as_flattened()) {
            *o += w * f64::from(x);
        }
    }
}

pub(crate) fn frame_blocks(count: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |t| t.get())
        .clamp(1, 8)
        .min(count.max(1));
    let per = count.div_ceil(threads).max(1);
    (0..threads).map(move |t| (t * per).min(count)..((t + 1) * per).min(count))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_frame_block_leaves_the_bounds_alone() {
        // More cores than frames leave some blocks empty (8 cores, 9 frames: three).
        assert!(frame_blocks(0).all(|r| r.is_empty()));
        let mut b = [[-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]];
        merge(&mut b, &[[f64::INFINITY; 3], [f64::NEG_INFINITY; 3]]);
        assert_eq!(b, [[-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]]);
        merge(&mut b, &[[-5.0, 0.0, 0.0], [0.0, 7.0, 0.0]]);
        assert_eq!(b, [[-5.0, -2.0, -3.0], [1.0, 7.0, 3.0]]);
    }

    #[test]
    fn frames_blended_in_tiles_are_the_frame_by_frame_floats() {
        let a = crate::synth::face();
        let n3 = 3 * a.vertex_count();
        let Content::Targets { weights, .. } = &a.content else {
            panic!("the synthetic face has targets")
        };
        // Several passes and tiles, a partial last one of each, and skipped zero weights.
        assert!(a.frame_count() > 2 * BLEND_FRAMES + 1 && n3 > 2 * BLEND_TILE);
        assert!(!n3.is_multiple_of(BLEND_TILE));
        let w = weights.iter().flatten();
        assert!(w.clone().any(|&x| x == 0.0) && w.clone().any(|&x| x != 0.0));
        for (start, count) in [(0, a.frame_count()), (3, 2 * BLEND_FRAMES + 3), (1, 1)] {
            let mut out = vec![f64::NAN; count * n3];
            a.frame_positions_into(start, count, &mut out);
            for (i, got) in out.chunks_exact(n3).enumerate() {
                let want = a.frame_positions(start + i);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(g, w)| g.to_bits() == w.to_bits()),
                    "frame {} of {start}+{count} differs",
                    start + i
                );
            }
        }
        // A cache takes its frames as they are.
        let c = crate::synth::mini(true);
        let mut out = vec![0.0; 2 * 3 * c.vertex_count()];
        c.frame_positions_into(1, 2, &mut out);
        let want: Vec<f64> = (1..3).flat_map(|f| c.frame_positions(f)).collect();
        assert_eq!(out, want);
    }

    #[test]
    fn the_diagonal_over_given_frames_is_the_blended_one() {
        let a = crate::synth::face();
        let frames: Vec<f64> = (0..a.frame_count())
            .flat_map(|f| a.frame_positions(f))
            .collect();
        assert!(a.frame_count() > 1);
        assert_eq!(a.diagonal_over(Some(&frames)), a.diagonal());
        assert!(a.diagonal() > 0.0 && a.diagonal().is_finite());
    }
}
