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
    Ok(matched(
        reference,
        &candidate.rest,
        &csig,
        radius,
        Pick::NearestThenMotion,
    ))
}

/// The reference frames whose displacements tell vertices apart in [`correspond`] and
/// [`follow`]: up to 64, evenly spread.
pub fn signature_frames(reference: &Animation) -> Vec<usize> {
    let f = reference.frame_count();
    let k = f.min(64);
    (0..k).map(|i| i * f / k.max(1)).collect()
}

/// Matches every reference vertex to the candidate vertex within `radius` (rest pose) that
/// follows it most closely: the smallest largest distance over the rest pose and the
/// [`signature_frames`], `signature[i]` being the candidate's displacements (3 per vertex)
/// at the i-th. This suits a lossy copy of the reference in another vertex order (a file
/// encoded with `EncodeOptions::reorder`), whose rest grid may move a vertex nearer to
/// its neighbour's place than to its own, while its motion stays its own. The identity is
/// kept, as in [`correspond`], when it is within the radius everywhere.
///
/// # Errors
/// [`Error::InvalidArgument`] when the candidate has no vertices, `radius` is not positive
/// or a signature's length is not three per candidate vertex.
pub fn follow(
    reference: &Animation,
    rest: &[[f64; 3]],
    signature: &[Vec<f64>],
    radius: f64,
) -> Result<Correspondence> {
    if rest.is_empty() || !(radius > 0.0) || signature.iter().any(|s| s.len() != 3 * rest.len()) {
        return Err(Error::InvalidArgument(
            "correspondence needs a candidate with vertices, a positive radius and a displacement per vertex".into(),
        ));
    }
    Ok(matched(reference, rest, signature, radius, Pick::Tracking))
}

/// Which decoded vertex of `dec` each vertex of `reference` (the file's source) is: the
/// identity when the file keeps the source's order; otherwise, for each source vertex, the
/// decoded vertex on the rest grid point its position rounds to (spec §4.2–4.3: the
/// encoder's own rounding), the one that [`follow`]s it most closely when several share
/// that point, and [`follow`]'s match within two grid steps where none is there (a corner
/// the encoder moved off a collapsed triangle, at most √(3/2) steps away). Motion is
/// compared at the [`signature_frames`], decoded (or the targets, without a track).
///
/// # Errors
/// Decoding errors, and [`Error::InvalidArgument`] for a file without vertices.
pub fn decoded_correspondence(
    reference: &Animation,
    dec: &crate::decode::Decoder,
) -> Result<Correspondence> {
    let n3 = 3 * dec.vertex_count();
    let mut buf = vec![0.0f32; n3];
    dec.rest_shape(&mut buf)?;
    let rest: Vec<[f64; 3]> = buf
        .chunks_exact(3)
        .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        .collect();
    let signature: Vec<Vec<f64>> = signature_frames(reference)
        .into_iter()
        .map(|f| {
            if dec.frame_count() == 0 {
                dec.target_shape(f, &mut buf)?;
            } else {
                dec.decode_frame(f, &mut buf)?;
            }
            Ok(buf
                .iter()
                .zip(rest.iter().flatten())
                .map(|(&x, &r)| f64::from(x) - r)
                .collect())
        })
        .collect::<Result<_>>()?;
    let model = dec.file_model();
    let step = model.positions.step;
    let radius = (2.0 * step).max(f64::MIN_POSITIVE);
    let mut corr = follow(reference, &rest, &signature, radius)?;
    if corr.map.iter().enumerate().all(|(r, &c)| r as u32 == c) {
        return Ok(corr);
    }
    let grid_point = |p: &[f64; 3]| -> [i64; 3] {
        std::array::from_fn(|a| crate::quant::quantize(p[a] - model.origin[a], step))
    };
    let welded = dec.welded_rest();
    let mut at: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (c, &w) in dec.output_map().iter().enumerate() {
        let w = 3 * w as usize;
        let p = [welded[w], welded[w + 1], welded[w + 2]];
        at.entry(grid_point(&p)).or_default().push(c as u32);
    }
    let rsig: Vec<Vec<f64>> = signature_frames(reference)
        .iter()
        .map(|&f| reference.frame_displacement(f))
        .collect();
    let (mut far, mut max_rest) = (0usize, 0.0f64);
    for (r, p) in reference.rest.iter().enumerate() {
        let c = match at.get(&grid_point(p)).map(|v| &v[..]) {
            Some(&[c]) => c,
            Some(several) => several
                .iter()
                .map(|&c| {
                    (
                        tracking(reference, r, &rsig, &rest, &signature, c as usize),
                        c,
                    )
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map_or(corr.map[r], |x| x.1),
            None => corr.map[r],
        };
        corr.map[r] = c;
        let d = (0..3)
            .map(|a| (p[a] - rest[c as usize][a]).powi(2))
            .sum::<f64>()
            .sqrt();
        far += usize::from(d > radius);
        max_rest = max_rest.max(d);
    }
    corr.far = far;
    corr.max_rest_distance = max_rest;
    Ok(corr)
}

/// The largest squared distance between reference vertex r and candidate vertex c over the
/// rest pose and the signature frames (`rsig`, `csig`: displacements, 3 per vertex).
fn tracking(
    reference: &Animation,
    r: usize,
    rsig: &[Vec<f64>],
    crest: &[[f64; 3]],
    csig: &[Vec<f64>],
    c: usize,
) -> f64 {
    let (p, q) = (&reference.rest[r], &crest[c]);
    let rest2: f64 = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum();
    rsig.iter().zip(csig).fold(rest2, |m, (a, b)| {
        let e: f64 = (0..3)
            .map(|k| (p[k] + a[3 * r + k] - q[k] - b[3 * c + k]).powi(2))
            .sum();
        m.max(e)
    })
}

/// How [`matched`] chooses among the candidates within the radius.
#[derive(Clone, Copy, PartialEq)]
enum Pick {
    /// The nearest at rest; motion among those as near (within 1 % of the radius).
    NearestThenMotion,
    /// The smallest largest distance over the rest pose and the signature frames.
    Tracking,
}

fn matched(
    reference: &Animation,
    crest: &[[f64; 3]],
    csig: &[Vec<f64>],
    radius: f64,
    pick: Pick,
) -> Correspondence {
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    // A candidate that keeps the reference's vertex order (same count, every vertex within
    // the radius of its namesake) needs no search: the identity is the correspondence.
    let same_order_max = (crest.len() == reference.rest.len()).then(|| {
        reference
            .rest
            .iter()
            .zip(crest)
            .map(|(a, b)| d2(a, b).sqrt())
            .fold(0.0, f64::max)
    });
    if let Some(max_rest) = same_order_max.filter(|&d| d <= radius) {
        return Correspondence {
            map: (0..reference.rest.len() as u32).collect(),
            far: 0,
            max_rest_distance: max_rest,
        };
    }
    let rsig: Vec<Vec<f64>> = signature_frames(reference)
        .iter()
        .map(|&f| reference.frame_displacement(f))
        .collect();
    let key = |p: &[f64; 3]| -> (i64, i64, i64) {
        (
            (p[0] / radius).floor() as i64,
            (p[1] / radius).floor() as i64,
            (p[2] / radius).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    for (i, p) in crest.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i as u32);
    }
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
        let (x, y, z) = key(p);
        near.clear();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = grid.get(&(x + dx, y + dy, z + dz)) else {
                        continue;
                    };
                    for &c in list {
                        let rd = d2(p, &crest[c as usize]).sqrt();
                        if rd <= radius {
                            near.push((rd, c));
                        }
                    }
                }
            }
        }
        let best = match pick {
            Pick::NearestThenMotion => {
                let nearest = near.iter().map(|&(d, _)| d).fold(f64::INFINITY, f64::min);
                near.iter()
                    .filter(|&&(d, _)| d <= nearest + tie)
                    .map(|&(_, c)| (motion(r, c as usize), c))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
            }
            Pick::Tracking => near
                .iter()
                .map(|&(_, c)| (tracking(reference, r, &rsig, crest, csig, c as usize), c))
                .min_by(|a, b| a.0.total_cmp(&b.0)),
        };
        let c = match best {
            Some((_, c)) => c,
            None => {
                far += 1;
                (0..crest.len())
                    .min_by(|&a, &b| d2(p, &crest[a]).total_cmp(&d2(p, &crest[b])))
                    .unwrap_or(0) as u32
            }
        };
        max_rest = max_rest.max(d2(p, &crest[c as usize]).sqrt());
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
        let sig: Vec<Vec<f64>> = signature_frames(&reference)
            .iter()
            .map(|&f| {
                let y = f as f64;
                vec![0.0, 0.0, 0.0, 0.0, y, 0.0, 0.0, 0.0, 0.0]
            })
            .collect();
        let followed = follow(&reference, &crest, &sig, 1.0).unwrap();
        assert_eq!(followed.map, vec![2, 1, 0]);
        assert_eq!(followed.far, 0);
        let nearest = matched(&reference, &crest, &sig, 1.0, Pick::NearestThenMotion);
        assert_eq!(
            nearest.map[..2],
            [1, 2],
            "the rest pose alone misleads here"
        );
        // A signature of the wrong length is refused.
        assert!(follow(&reference, &crest, &[vec![0.0; 3]], 1.0).is_err());
    }
}
