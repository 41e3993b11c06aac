//! The encoder's lattice mode (spec/FORMAT.md §4.12): finds whether every frame of a vertex
//! cache lies on a coarse lattice of its own per axis (formats that quantise each frame to its
//! bounding box, such as Quake II's MD2, make such caches), and turns an encoded file into its
//! lattice-mode equivalent, which reproduces those positions exactly instead of coding the
//! quantisation's noise at a fine budget.

use crate::animation::{Animation, Content};
use crate::format::{FileModel, Lattices, Mode, Quantised};

/// Most lattice steps an axis may span for its frame to count as quantised: 16 bits. A float
/// cache's smallest gap between coordinates is millions of times below its range, so it is
/// never taken for one.
pub const MAX_LATTICE_SPAN: u64 = 1 << 16;

/// How far (relative to the bounding-box diagonal) a coordinate may lie from its lattice point
/// for the frame to count as quantised: the binary32 rounding of the source's own `byte ·
/// scale + translate` is far below it, and it is 100× below the finest budget users ask for.
pub const LATTICE_TOLERANCE: f64 = 1e-6;

/// One frame's axis: its lattice origin and step (binary32) and every coordinate's integer,
/// or `None` when the coordinates are not on a lattice of at most [`MAX_LATTICE_SPAN`] steps
/// within `tol`.
fn axis_lattice(x: &[f32], tol: f64) -> Option<(f32, f32, Vec<i64>)> {
    let lo = x.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    if lo == hi {
        return Some((lo, 1.0, vec![0; x.len()]));
    }
    let mut v: Vec<f32> = x.to_vec();
    v.sort_unstable_by(f32::total_cmp);
    v.dedup();
    let gap = v
        .windows(2)
        .map(|w| f64::from(w[1]) - f64::from(w[0]))
        .fold(f64::INFINITY, f64::min);
    let range = f64::from(hi) - f64::from(lo);
    // The step divides every gap; the smallest gap is a small multiple of it when the values
    // are few (30 vertices on 256 levels need not hold two neighbouring ones).
    (1..=MAX_GAP_STEPS).find_map(|j| {
        let span = (range * j as f64 / gap).round();
        if !(span >= 1.0 && span <= MAX_LATTICE_SPAN as f64) {
            return None;
        }
        // The step that puts the largest coordinate on the lattice exactly, as binary32.
        let s = (range / span) as f32;
        if !(s > 0.0 && s.is_finite()) {
            return None;
        }
        let mut k = Vec::with_capacity(x.len());
        for &c in x {
            let q = ((f64::from(c) - f64::from(lo)) / f64::from(s)).round();
            if (crate::format::lattice_point(lo, s, q as i64) - f64::from(c)).abs() > tol {
                return None;
            }
            k.push(q as i64);
        }
        Some((lo, s, k))
    })
}

/// The lattice file's rest grid, in frame 0's finest lattice steps (measured on sydney and
/// faerie at 0.01 %: 2 and 8 within 0.1 % of 4, the basis file's grid 0.8 % larger).
const REST_LATTICE_STEPS: f64 = 4.0;

/// Most lattice steps the smallest gap between an axis's coordinates is tried as.
const MAX_GAP_STEPS: usize = 64;

/// Every frame's lattices and integers (file vertex order, frames × vertices × 3), or `None`
/// unless `anim` is a vertex cache whose every frame and axis is on a coarse lattice within
/// [`LATTICE_TOLERANCE`] of the diagonal.
pub fn detect(anim: &Animation) -> Option<Lattices> {
    let Content::Frames { frames, .. } = &anim.content else {
        return None;
    };
    let tol = LATTICE_TOLERANCE * anim.diagonal();
    let nv = anim.vertex_count();
    let mut origin = Vec::with_capacity(frames.len());
    let mut step = Vec::with_capacity(frames.len());
    let mut k = vec![0i64; frames.len() * nv * 3];
    let mut col = Vec::with_capacity(nv);
    for (f, x) in frames.iter().enumerate() {
        let (mut o, mut s) = ([0f32; 3], [0f32; 3]);
        for a in 0..3 {
            col.clear();
            col.extend(x.iter().map(|p| p[a]));
            let (oa, sa, ka) = axis_lattice(&col, tol)?;
            o[a] = oa;
            s[a] = sa;
            for (v, q) in ka.into_iter().enumerate() {
                k[(f * nv + v) * 3 + a] = q;
            }
        }
        origin.push(o);
        step.push(s);
    }
    Some(Lattices { origin, step, k })
}

/// The lattice-mode file equivalent to `model` (an encoded file of the same cache, parsed):
/// its mesh, rest positions, map, times and text, with `source` (file vertex order, from
/// [`detect`]) for the frames. `source_of[o]` is the source vertex of output vertex `o`
/// (`None`: the same vertex). Each welded vertex takes the integers of the first output
/// vertex that names it (welding merged only vertices that coincide in every frame).
pub fn lattice_model(
    model: &FileModel,
    source: &Lattices,
    nv: usize,
    source_of: Option<&[u32]>,
) -> FileModel {
    let n = model.welded_count();
    let frames = source.origin.len();
    let mut first = vec![usize::MAX; n];
    for (o, &w) in model.map.iter().enumerate() {
        if first[w as usize] == usize::MAX {
            first[w as usize] = source_of.map_or(o, |s| s[o] as usize);
        }
    }
    let mut k = vec![0i64; frames * n * 3];
    for f in 0..frames {
        for (w, &v) in first.iter().enumerate() {
            for a in 0..3 {
                k[(f * n + w) * 3 + a] = source.k[(f * nv + v) * 3 + a];
            }
        }
    }
    // The rest positions only predict the first frame here: on a grid of four of frame 0's
    // finest lattice steps they cost a third of the basis file's and the first frame little
    // more (sydney at 0.01 %: REST 1,453 → 609 bytes, LATT 74,245 → 74,445; faerie alike).
    let f0 = source.step.first().copied().unwrap_or([1.0; 3]);
    let step = REST_LATTICE_STEPS * f64::from(f0[0].min(f0[1]).min(f0[2]));
    let positions = Quantised {
        step,
        q: model
            .rest_dequantised()
            .iter()
            .enumerate()
            .map(|(i, &x)| crate::quant::quantize(x - model.origin[i % 3], step))
            .collect(),
    };
    FileModel {
        positions,
        mode: Mode::Lattice,
        handles: Vec::new(),
        fixed: Vec::new(),
        basis: None,
        basis_kind: crate::format::BasisKind::Implicit,
        params: Quantised {
            step: 1.0,
            q: Vec::new(),
        },
        weights: None,
        residual: None,
        lattice: Some(Lattices {
            origin: source.origin.clone(),
            step: source.step.clone(),
            k,
        }),
        ..model.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_on_a_lattice_is_found_and_float_noise_is_not() {
        // 0.75 + 0.1·k for k in 0..=255, as binary32 (MD2's byte · scale + translate).
        let x: Vec<f32> = [0u8, 3, 255, 17, 17, 128]
            .iter()
            .map(|&b| f32::from(b) * 0.1 + 0.75)
            .collect();
        let (o, s, k) = axis_lattice(&x, 1e-5).expect("a lattice");
        assert_eq!(o, 0.75);
        assert_eq!(k, vec![0, 3, 255, 17, 17, 128]);
        for (&c, &q) in x.iter().zip(&k) {
            assert!((crate::format::lattice_point(o, s, q) - f64::from(c)).abs() <= 1e-5);
        }
        // Smooth floats: the smallest gap is far below the range.
        let y: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin()).collect();
        assert!(axis_lattice(&y, 1e-5).is_none());
        // A constant axis is its own lattice.
        assert_eq!(axis_lattice(&[2.5; 4], 1e-5), Some((2.5, 1.0, vec![0; 4])));
    }
}
