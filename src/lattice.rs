//! The encoder's lattice mode (spec/FORMAT.md §4.12): finds whether every frame of a vertex
//! cache lies on a coarse lattice of its own per axis (formats that quantise each frame to its
//! bounding box, such as Quake II's MD2, make such caches), and turns an encoded file into its
//! lattice-mode equivalent, which reproduces those positions exactly instead of coding the
//! quantisation's noise at a fine budget. Also finds the one grid a mesh saved at a fixed
//! number of decimals lies on ([`common_grid`], [`value_grid`]), which the encoder stores
//! such a source's rest positions and displacements on when its budget is finer.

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

/// Most grid steps the rest positions' common grid may span on an axis (20 bits): an
/// authored mesh saved at a fixed number of decimals (three.js Horse: 0.1 units, 3,753 steps
/// across) is far below it, and a float mesh's gaps far above.
const MAX_GRID_SPAN: f64 = (1u64 << 20) as f64;

/// The step of a uniform grid that every coordinate of `points` lies on within `tol` (each
/// axis from its own lowest coordinate, one step for the three axes), or `None`. Gaps
/// within `2·tol` are taken for the binary32 noise of one grid point (an exporter's
/// arithmetic leaves copies of a point a few ulps apart), so they do not set the step.
pub fn common_grid(points: &[[f64; 3]], tol: f64) -> Option<f64> {
    let mut g = f64::INFINITY;
    let mut steps = Vec::with_capacity(3);
    for a in 0..3 {
        let s = axis_grid(points.iter().map(|p| p[a]).collect(), tol)?;
        g = g.min(s);
        steps.push(s);
    }
    // Every axis's step a whole multiple of the finest (or the axis constant): then all three
    // lie on its grid.
    let whole = steps.iter().all(|&s| {
        let r = s / g;
        s.is_infinite() || (r - r.round()).abs() * g <= tol / 8.0
    });
    (g.is_finite() && whole).then_some(g)
}

/// The step of a uniform grid through 0 that every value lies on within `tol` (the
/// displacements of a source whose rest and poses are on one grid are whole multiples of its
/// step), or `None`.
pub fn value_grid(values: impl Iterator<Item = f64>, tol: f64) -> Option<f64> {
    let v: Vec<f64> = values.chain(std::iter::once(0.0)).collect();
    axis_grid(v, tol).filter(|s| s.is_finite())
}

/// One axis of [`common_grid`]: the grid step from the lowest coordinate, infinite for a
/// constant axis, `None` off every grid.
fn axis_grid(mut v: Vec<f64>, tol: f64) -> Option<f64> {
    if v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let (lo, hi) = (*v.first()?, *v.last()?);
    let range = hi - lo;
    if range <= 2.0 * tol {
        return Some(f64::INFINITY);
    }
    let gap = v
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&g| g > 2.0 * tol)
        .fold(f64::INFINITY, f64::min);
    let on = |s: f64| {
        v.iter().all(|&x| {
            let k = ((x - lo) / s).round();
            (lo + k * s - x).abs() <= tol
        })
    };
    // The smallest gap is itself noisy by up to 2·tol, which over thousands of steps moves
    // the span it implies by a few (three.js Horse's 361-unit range at 0.1: 3,612 for
    // 3,611), so the spans next to it are tried too.
    (1..=MAX_GAP_STEPS).find_map(|j| {
        let at = (range * j as f64 / gap).round();
        [0.0, -1.0, 1.0, -2.0, 2.0].into_iter().find_map(|d| {
            let span = at + d;
            let s = range / span;
            ((1.0..=MAX_GRID_SPAN).contains(&span) && s > 2.0 * tol && on(s)).then_some(s)
        })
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
    fn a_mesh_saved_at_fixed_decimals_has_a_common_grid_and_a_float_mesh_has_none() {
        // Coordinates at 0.1 units with binary32 noise a few ulps wide, as three.js Horse.
        let tol = 1e-6 * 400.0;
        let on: Vec<[f64; 3]> = (0..500)
            .map(|i| {
                let k = [(i * 37) % 3001, (i * 11) % 1700, (i * 7) % 900];
                std::array::from_fn(|a| f64::from((k[a] as f64 * 0.1 - 150.0) as f32))
            })
            .collect();
        let g = common_grid(&on, tol).expect("a grid");
        assert!((g - 0.1).abs() < 1e-6, "step {g}");
        // One axis at twice the step: still the finer grid; at 1.5 times it: none.
        let coarse: Vec<[f64; 3]> = on.iter().map(|p| [p[0], 2.0 * p[1], p[2]]).collect();
        assert!((common_grid(&coarse, tol).unwrap() - 0.1).abs() < 1e-6);
        let odd: Vec<[f64; 3]> = on.iter().map(|p| [p[0], 1.5 * p[1], p[2]]).collect();
        assert!(common_grid(&odd, tol).is_none_or(|s| s < 0.06));
        // Smooth floats.
        let float: Vec<[f64; 3]> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                [100.0 * t.sin(), 100.0 * t.cos(), 50.0 * (1.3 * t).sin()]
            })
            .collect();
        assert_eq!(common_grid(&float, tol), None);
        // Displacements: whole multiples of the step through 0, a range of 3,611 steps whose
        // smallest gap (noisy by the binary32 rounding of values up to 200) implies 3,612.
        let moves = (0..3612).map(|k| f64::from((k as f64 * 0.1 - 161.4) as f32));
        let g = value_grid(moves, tol).expect("a grid");
        assert!((g - 0.1).abs() < 1e-6, "step {g}");
        // Off by a third of a step: no grid through 0.
        let off = (0..100).map(|k| k as f64 * 0.1 + 0.0333);
        assert!(value_grid(off, tol).is_none_or(|s| s < 0.05));
        assert_eq!(value_grid(float.iter().map(|p| p[0]), tol), None);
    }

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
