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
    let sig_frames = |a: &Animation| -> Vec<usize> {
        let f = a.frame_count();
        let k = f.min(64);
        (0..k).map(|i| i * f / k.max(1)).collect()
    };
    // Motion signatures at the reference's sampled frame times (the candidate's sampled at
    // the same times when it has a weight track).
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    // A candidate that keeps the reference's vertex order (same count, every vertex within
    // the radius of its namesake) needs no search: the identity is the correspondence.
    let same_order_max = (candidate.rest.len() == reference.rest.len()).then(|| {
        reference
            .rest
            .iter()
            .zip(&candidate.rest)
            .map(|(a, b)| d2(a, b).sqrt())
            .fold(0.0, f64::max)
    });
    if let Some(max_rest) = same_order_max.filter(|&d| d <= radius) {
        return Ok(Correspondence {
            map: (0..reference.rest.len() as u32).collect(),
            far: 0,
            max_rest_distance: max_rest,
        });
    }
    let how = sampling(reference, candidate);
    let ref_frames = sig_frames(reference);
    let ref_times: Vec<f64> = ref_frames
        .iter()
        .map(|&f| frame_time(reference, f))
        .collect();
    let rsig: Vec<Vec<f64>> = ref_frames
        .iter()
        .map(|&f| reference.frame_displacement(f))
        .collect();
    let csig: Vec<Vec<f64>> = ref_frames
        .iter()
        .zip(&ref_times)
        .map(|(&f, &t)| displacement_at(candidate, f, t, how))
        .collect::<Result<_>>()?;
    let key = |p: &[f64; 3]| -> (i64, i64, i64) {
        (
            (p[0] / radius).floor() as i64,
            (p[1] / radius).floor() as i64,
            (p[2] / radius).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    for (i, p) in candidate.rest.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i as u32);
    }
    let motion = |r: usize, c: usize| -> f64 {
        rsig.iter()
            .zip(&csig)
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
                        let rd = d2(p, &candidate.rest[c as usize]).sqrt();
                        if rd <= radius {
                            near.push((rd, c));
                        }
                    }
                }
            }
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
                (0..candidate.rest.len())
                    .min_by(|&a, &b| {
                        d2(p, &candidate.rest[a]).total_cmp(&d2(p, &candidate.rest[b]))
                    })
                    .unwrap_or(0) as u32
            }
        };
        max_rest = max_rest.max(d2(p, &candidate.rest[c as usize]).sqrt());
        map.push(c);
    }
    Ok(Correspondence {
        map,
        far,
        max_rest_distance: max_rest,
    })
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
