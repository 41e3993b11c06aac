//! Comparing two animations of the same surface whose vertices may be numbered differently:
//! another tool's output (gltfpack reorders, welds and quantises vertices) against its
//! input, or fxz's decoded glb against the original. Owns the vertex correspondence and the
//! frame-by-frame error report, in the same metrics as `fxz encode` and `fxz verify`.

use crate::animation::{Animation, Content};
use crate::error::{Error, Result};
use crate::fit::metrics::{ErrorAccumulator, ErrorReport};
use std::collections::HashMap;

/// How a candidate's vertices were matched to the reference's.
#[derive(Debug, Clone, PartialEq)]
pub struct Correspondence {
    /// Reference vertex → candidate vertex.
    pub map: Vec<u32>,
    /// Reference vertices with no candidate within the search radius, matched to the
    /// nearest candidate vertex anywhere instead.
    pub far: usize,
    /// Largest rest-pose distance of a match (model units).
    pub max_rest_distance: f64,
}

/// Matches every reference vertex to a candidate vertex. A candidate with the reference's
/// vertex count whose every vertex lies within `radius` of its namesake keeps the identity.
/// Otherwise: the nearest candidate vertex in
/// the rest pose within `radius`; among candidates as near as that (within 1 % of
/// `radius`), the one whose motion (its displacement at up to 64 evenly spread reference
/// frames) is closest, so that coincident vertices (the two lips of a closed mouth, seam
/// copies) are told apart by how they move.
///
/// # Errors
/// [`Error::InvalidArgument`] when the candidate has no vertices or `radius` is not
/// positive.
pub fn correspond(
    reference: &Animation,
    candidate: &Animation,
    radius: f64,
) -> Result<Correspondence> {
    if candidate.rest.is_empty() || !(radius > 0.0) {
        return Err(Error::InvalidArgument(
            "correspondence needs a candidate with vertices and a positive radius".into(),
        ));
    }
    // Motion signatures at the reference's sampled frame times (the candidate's sampled at
    // the same times when it has a weight track).
    let how = sampling(reference, candidate);
    let csig: Vec<Vec<f64>> = signature_frames(reference)
        .iter()
        .map(|&f| displacement_at(candidate, f, frame_time(reference, f), how))
        .collect::<Result<_>>()?;
    Ok(matched(reference, &candidate.rest, &csig, radius))
}

/// The reference frames whose displacements tell vertices apart in [`correspond`]: up to
/// 64, evenly spread.
fn signature_frames(reference: &Animation) -> Vec<usize> {
    let f = reference.frame_count();
    let k = f.min(64);
    (0..k).map(|i| i * f / k.max(1)).collect()
}

/// Matches every reference vertex to the candidate vertex that follows it most closely
/// over the whole animation: of the candidate vertices within `radius` of it at rest
/// (`rest`; the [`FOLLOW_CANDIDATES`] nearest of them), the one whose largest distance from
/// it over the rest pose and every reference frame is smallest; the nearest anywhere when
/// none is that near (counted in `far`).
/// `frame(f, out)` writes the candidate's positions at reference frame f (3 per candidate
/// vertex). This suits a lossy copy of the reference in another vertex order (a file encoded
/// with `EncodeOptions::reorder`), whose rest grid may put a vertex nearer its neighbour's
/// place than its own while its motion stays its own: the match is never further from a
/// reference vertex, over the animation, than its true copy when that copy is within the
/// radius at rest. Vertices that stay closer to each other than that may be matched either
/// way. The identity is kept, as in [`correspond`], when it is within the radius everywhere.
///
/// # Errors
/// [`Error::InvalidArgument`] when the candidate has no vertices or `radius` is not
/// positive; `frame`'s errors.
pub fn follow(
    reference: &Animation,
    rest: &[[f64; 3]],
    mut frame: impl FnMut(usize, &mut [f32]) -> Result<()>,
    radius: f64,
) -> Result<Correspondence> {
    if rest.is_empty() || !(radius > 0.0) {
        return Err(Error::InvalidArgument(
            "correspondence needs a candidate with vertices and a positive radius".into(),
        ));
    }
    if let Some(identity) = same_order(reference, rest, radius) {
        return Ok(identity);
    }
    let n = reference.rest.len();
    let grid = RestGrid::new(rest, radius);
    // Each reference vertex's candidates (CSR) and their largest squared distance so far: the
    // `FOLLOW_CANDIDATES` nearest within the radius, so that a radius as wide as the mesh (a
    // file's rest grid step is whatever the file says) costs memory in proportion to the
    // vertices, not their square.
    let mut start = Vec::with_capacity(n + 1);
    let mut cand: Vec<u32> = Vec::new();
    let mut worst: Vec<f64> = Vec::new();
    let mut far = 0;
    let mut near: Vec<(f64, u32)> = Vec::new();
    start.push(0);
    for p in &reference.rest {
        grid.within(p, &mut near);
        if near.len() > FOLLOW_CANDIDATES {
            near.select_nth_unstable_by(FOLLOW_CANDIDATES, |a, b| a.0.total_cmp(&b.0));
            near.truncate(FOLLOW_CANDIDATES);
        }
        if near.is_empty() {
            far += 1;
            let c = grid.nearest(p);
            near.push((dist2(p, &rest[c as usize]), c));
        }
        cand.extend(near.iter().map(|&(_, c)| c));
        worst.extend(near.iter().map(|&(d, _)| d));
        start.push(cand.len());
    }
    let mut buf = vec![0.0f32; 3 * rest.len()];
    for f in 0..reference.frame_count() {
        frame(f, &mut buf)?;
        let want = reference.frame_positions(f);
        for r in 0..n {
            let p = &want[3 * r..3 * r + 3];
            for i in start[r]..start[r + 1] {
                let c = 3 * cand[i] as usize;
                let e: f64 = (0..3).map(|k| (p[k] - f64::from(buf[c + k])).powi(2)).sum();
                worst[i] = worst[i].max(e);
            }
        }
    }
    let map: Vec<u32> = (0..n)
        .map(|r| {
            (start[r]..start[r + 1])
                .min_by(|&a, &b| worst[a].total_cmp(&worst[b]))
                .map_or(0, |i| cand[i])
        })
        .collect();
    let max_rest_distance = map
        .iter()
        .zip(&reference.rest)
        .map(|(&c, p)| dist2(p, &rest[c as usize]).sqrt())
        .fold(0.0, f64::max);
    Ok(Correspondence {
        map,
        far,
        max_rest_distance,
    })
}

/// The most candidates [`follow`] weighs for one reference vertex (the nearest at rest).
pub const FOLLOW_CANDIDATES: usize = 32;

/// Which decoded vertex of `dec` each vertex of `reference` (the file's source) is: the
/// identity when the file keeps the source's order, else [`follow`] within twice the rest
/// grid's step (every decoded rest position is within √(3/2) steps of its source's: spec
/// §4.2–4.3 and the encoder's notes, §8), over every decoded frame (or target, without a
/// track).
///
/// # Errors
/// Decoding errors, and [`Error::InvalidArgument`] for a file without vertices.
pub fn decoded_correspondence(
    reference: &Animation,
    dec: &crate::decode::Decoder,
) -> Result<Correspondence> {
    let mut buf = vec![0.0f32; 3 * dec.vertex_count()];
    dec.rest_shape(&mut buf)?;
    let rest: Vec<[f64; 3]> = buf
        .chunks_exact(3)
        .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        .collect();
    let radius = (2.0 * dec.file_model().positions.step).max(f64::MIN_POSITIVE);
    follow(
        reference,
        &rest,
        |f, out| {
            if dec.frame_count() == 0 {
                dec.target_shape(f, out)
            } else {
                dec.decode_frame(f, out)
            }
        },
        radius,
    )
}

/// The correspondence of [`correspond`], `csig` being the candidate's displacements at the
/// [`signature_frames`].
fn matched(
    reference: &Animation,
    crest: &[[f64; 3]],
    csig: &[Vec<f64>],
    radius: f64,
) -> Correspondence {
    if let Some(identity) = same_order(reference, crest, radius) {
        return identity;
    }
    let rsig: Vec<Vec<f64>> = signature_frames(reference)
        .iter()
        .map(|&f| reference.frame_displacement(f))
        .collect();
    let grid = RestGrid::new(crest, radius);
    let motion = |r: usize, c: usize| -> f64 {
        rsig.iter()
            .zip(csig)
            .map(|(a, b)| {
                (0..3)
                    .map(|k| (a[3 * r + k] - b[3 * c + k]).powi(2))
                    .sum::<f64>()
            })
            .sum()
    };
    // Motion decides only between candidates about as near as the nearest one (coincident
    // vertices); otherwise a neighbour whose motion happens to be closer would win.
    let tie = 1e-2 * radius;
    let mut map = Vec::with_capacity(reference.rest.len());
    let (mut far, mut max_rest) = (0usize, 0.0f64);
    let mut near: Vec<(f64, u32)> = Vec::new();
    for (r, p) in reference.rest.iter().enumerate() {
        grid.within(p, &mut near);
        for x in &mut near {
            x.0 = x.0.sqrt();
        }
        let nearest = near.iter().map(|&(d, _)| d).fold(f64::INFINITY, f64::min);
        let best = near
            .iter()
            .filter(|&&(d, _)| d <= nearest + tie)
            .map(|&(_, c)| (motion(r, c as usize), c))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let c = match best {
            Some((_, c)) => c,
            None => {
                far += 1;
                grid.nearest(p)
            }
        };
        max_rest = max_rest.max(dist2(p, &crest[c as usize]).sqrt());
        map.push(c);
    }
    Correspondence {
        map,
        far,
        max_rest_distance: max_rest,
    }
}

/// How the candidate is evaluated at a reference frame.
#[derive(Clone, Copy)]
enum Sampling {
    /// Frame by frame: the same key times (or both without a weight track).
    ByIndex,
    /// At the reference's key time, weights linear between the candidate's keys.
    ByTime,
    /// The candidate has targets but no weight track: its default (rest) pose.
    Rest,
}

/// The weight track's key times; `None` for a vertex cache.
fn key_times(a: &Animation) -> Option<&[f64]> {
    match &a.content {
        Content::Targets { times, .. } => Some(times),
        Content::Frames { .. } => None,
    }
}

fn sampling(reference: &Animation, candidate: &Animation) -> Sampling {
    match (key_times(reference), key_times(candidate)) {
        (Some(r), Some(c)) if !r.is_empty() && c.is_empty() => Sampling::Rest,
        (Some(r), Some(c)) if !r.is_empty() => {
            // Key times written as f32 by another tool still count as the same keys.
            let same = r.len() == c.len()
                && r.iter()
                    .zip(c)
                    .all(|(a, b)| (a - b).abs() <= 1e-5 * a.abs().max(1.0));
            if same {
                Sampling::ByIndex
            } else {
                Sampling::ByTime
            }
        }
        _ => Sampling::ByIndex,
    }
}

/// The time of frame `f` (its key time; the frame index when there is no weight track).
fn frame_time(a: &Animation, f: usize) -> f64 {
    match &a.content {
        Content::Targets { times, .. } if !times.is_empty() => times[f],
        _ => f as f64,
    }
}

/// Displacement of `a` at reference frame `f` / time `t`: by key index, at `t` (weights
/// linear between keys, held beyond the ends) or the rest pose, as `how` says.
fn displacement_at(a: &Animation, f: usize, t: f64, how: Sampling) -> Result<Vec<f64>> {
    if let Sampling::Rest = how {
        return Ok(vec![0.0; 3 * a.vertex_count()]);
    }
    match &a.content {
        Content::Targets {
            deltas,
            times,
            weights,
            ..
        } if !times.is_empty() && matches!(how, Sampling::ByTime) => {
            let w = crate::animation::weights_at(
                times,
                weights,
                t,
                crate::animation::Interpolation::Linear,
            );
            let n = a.vertex_count();
            let mut out = vec![0.0f64; 3 * n];
            for (d, &wk) in deltas.iter().zip(&w) {
                if wk == 0.0 {
                    continue;
                }
                for (i, x) in d.iter().enumerate() {
                    for c in 0..3 {
                        out[3 * i + c] += wk * x[c] as f64;
                    }
                }
            }
            Ok(out)
        }
        _ => {
            if f >= a.frame_count() {
                return Err(Error::InvalidArgument(format!(
                    "the candidate has {} frames; the reference needs frame {f}",
                    a.frame_count()
                )));
            }
            Ok(a.frame_displacement(f))
        }
    }
}

/// Error of `candidate` against `reference` over every reference frame (positions, each
/// reference vertex against its corresponding candidate vertex), relative to the
/// reference's diagonal. The candidate is evaluated frame by frame when both have the same
/// key times (or both are vertex caches), at the reference's key times when their keys
/// differ (a resampled track), and in its rest pose when it has targets but no weight
/// track (a tool dropped a constant track).
///
/// # Errors
/// As [`correspond`], and for a frame-count mismatch between two vertex caches.
pub fn compare(
    reference: &Animation,
    candidate: &Animation,
    corr: &Correspondence,
) -> Result<ErrorReport> {
    let mut acc = ErrorAccumulator::new();
    let how = sampling(reference, candidate);
    let mut cand = vec![0.0f64; 3 * reference.vertex_count()];
    for f in 0..reference.frame_count() {
        let want = reference.frame_positions(f);
        let d = displacement_at(candidate, f, frame_time(reference, f), how)?;
        for (r, &c) in corr.map.iter().enumerate() {
            let c = c as usize;
            for k in 0..3 {
                cand[3 * r + k] = candidate.rest[c][k] + d[3 * c + k];
            }
        }
        acc.add_frame(&want, &cand);
    }
    Ok(acc.finish(reference.diagonal()))
}

fn dist2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// The identity, when `rest` has the reference's vertex count and every vertex lies within
/// `radius` of its namesake: a candidate that keeps the reference's order needs no search.
fn same_order(reference: &Animation, rest: &[[f64; 3]], radius: f64) -> Option<Correspondence> {
    if rest.len() != reference.rest.len() {
        return None;
    }
    let max_rest = reference
        .rest
        .iter()
        .zip(rest)
        .map(|(a, b)| dist2(a, b).sqrt())
        .fold(0.0, f64::max);
    (max_rest <= radius).then(|| Correspondence {
        map: (0..rest.len() as u32).collect(),
        far: 0,
        max_rest_distance: max_rest,
    })
}

/// Candidate rest positions bucketed in cubes of the search radius, so that the candidates
/// within the radius of a point are in its cube's 27.
struct RestGrid<'a> {
    rest: &'a [[f64; 3]],
    radius: f64,
    cells: HashMap<[i64; 3], Vec<u32>>,
}

impl<'a> RestGrid<'a> {
    fn new(rest: &'a [[f64; 3]], radius: f64) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (i, p) in rest.iter().enumerate() {
            cells
                .entry(Self::key(p, radius))
                .or_default()
                .push(i as u32);
        }
        RestGrid {
            rest,
            radius,
            cells,
        }
    }

    fn key(p: &[f64; 3], radius: f64) -> [i64; 3] {
        std::array::from_fn(|k| (p[k] / radius).floor() as i64)
    }

    /// Every candidate within the radius of `p`, as (squared distance, candidate), into `out`
    /// (cleared first).
    fn within(&self, p: &[f64; 3], out: &mut Vec<(f64, u32)>) {
        out.clear();
        let [x, y, z] = Self::key(p, self.radius);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = self.cells.get(&[x + dx, y + dy, z + dz]) else {
                        continue;
                    };
                    out.extend(
                        list.iter()
                            .map(|&c| (dist2(p, &self.rest[c as usize]), c))
                            .filter(|&(d, _)| d.sqrt() <= self.radius),
                    );
                }
            }
        }
    }

    /// The nearest candidate anywhere (0 when there is none).
    fn nearest(&self, p: &[f64; 3]) -> u32 {
        (0..self.rest.len())
            .min_by(|&a, &b| dist2(p, &self.rest[a]).total_cmp(&dist2(p, &self.rest[b])))
            .unwrap_or(0) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three vertices on a line, vertex 0 still and vertex 1 moving; the candidate holds
    /// them in reverse order, its copies of vertices 0 and 1 moved at rest (as a coarse
    /// rest grid may move them) so that vertex 1's copy is the nearest to vertex 0 and the
    /// other way round. Nearest-first matching swaps them; following the motion recovers
    /// the reversal.
    #[test]
    fn follow_matches_by_motion_where_the_rest_pose_misleads() {
        let rest = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]];
        let frames: Vec<Vec<[f32; 3]>> = (0..4)
            .map(|f| {
                let y = f as f32;
                vec![[0.0, 0.0, 0.0], [1.0, y, 0.0], [5.0, 0.0, 0.0]]
            })
            .collect();
        let reference = Animation {
            source: "line".into(),
            rest,
            triangles: vec![[0, 1, 2]],
            content: Content::Frames {
                times: (0..4).map(f64::from).collect(),
                frames,
            },
        };
        // Candidate vertex c is reference vertex 2 − c.
        let crest = [[5.0, 0.0, 0.0], [0.45, 0.0, 0.0], [0.6, 0.0, 0.0]];
        let frame = |f: usize, out: &mut [f32]| -> Result<()> {
            let y = f as f32;
            out.copy_from_slice(&[5.0, 0.0, 0.0, 0.45, y, 0.0, 0.6, 0.0, 0.0]);
            Ok(())
        };
        let followed = follow(&reference, &crest, frame, 1.0).unwrap();
        assert_eq!(followed.map, vec![2, 1, 0]);
        assert_eq!(followed.far, 0);
        let sig: Vec<Vec<f64>> = signature_frames(&reference)
            .iter()
            .map(|&f| vec![0.0, 0.0, 0.0, 0.0, f as f64, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let nearest = matched(&reference, &crest, &sig, 1.0);
        assert_eq!(
            nearest.map[..2],
            [1, 2],
            "the rest pose alone misleads here"
        );
        // A frame that fails fails the match.
        let failing = |_: usize, _: &mut [f32]| -> Result<()> {
            Err(Error::InvalidArgument("no frame".into()))
        };
        assert!(follow(&reference, &crest, failing, 1.0).is_err());
    }
}
