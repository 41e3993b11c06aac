//! `LATT` (spec/FORMAT.md §4.12): lattice mode's frames. Each frame's positions lie on a
//! lattice of its own (an origin and a step per axis, binary32), as in formats that quantise
//! every frame to its bounding box (Quake II's MD2); the section stores those lattices and
//! every frame's integers, each predicted from the previous frame's position rounded onto this
//! frame's lattice (the rest position for the first frame) and from its decoded neighbours,
//! and coded with RESI's models (§4.8). Only binary64 subtraction, multiplication, division
//! and floor enter the prediction, so every decoder computes the same integers.

use super::resi::{ResidualCoder, code_columns, smallest};
use super::{FileModel, bounded_by, check_symbols, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

/// Lattice mode's frames: frame f's axis a lies on `origin[f][a] + step[f][a] · k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Lattices {
    /// Each frame's lattice origin per axis.
    pub origin: Vec<[f32; 3]>,
    /// Each frame's lattice step per axis (> 0).
    pub step: Vec<[f32; 3]>,
    /// Frames × welded × 3 integers: frame f, welded vertex w, axis a at `(f·n + w)·3 + a`.
    pub k: Vec<i64>,
}

/// A lattice point in binary64: `o + s · k` (spec §4.12), the decoded coordinate.
#[inline]
pub fn lattice_point(o: f32, s: f32, k: i64) -> f64 {
    f64::from(o) + f64::from(s) * k as f64
}

/// The prediction's base (spec §4.12): `x` (the previous frame's coordinate, or the rest
/// position's) rounded onto the lattice `(o, s)`, `⌊(x − o)/s + 1/2⌋`; `None` when it is not
/// finite or not below 2⁵² in magnitude (the file is then invalid).
#[inline]
pub fn lattice_base(x: f64, o: f32, s: f32) -> Option<i64> {
    let b = ((x - f64::from(o)) / f64::from(s) + 0.5).floor();
    (b.is_finite() && b.abs() < (1u64 << 52) as f64).then_some(b as i64)
}

pub(super) fn write(model: &FileModel, l: &Lattices, order: &[u32], rest: &[f64]) -> SectionOut {
    let n = model.welded_count();
    let per = 3 * n;
    let frames = l.origin.len();
    let base = |f: usize, i: usize| {
        let a = i % 3;
        let prev = match f {
            0 => rest[i],
            _ => lattice_point(l.origin[f - 1][a], l.step[f - 1][a], l.k[(f - 1) * per + i]),
        };
        // The encoder keeps its integers within what the reader accepts.
        lattice_base(prev, l.origin[f][a], l.step[f][a]).unwrap_or(0)
    };
    let stream = |predictor: u8| {
        code_columns(
            (n, &model.triangles, order),
            predictor,
            frames,
            base,
            |f, i| l.k[f * per + i],
        )
    };
    let mut o = Vec::with_capacity(24 * frames + 1);
    for f in 0..frames {
        for a in 0..3 {
            o.extend_from_slice(&l.origin[f][a].to_le_bytes());
            o.extend_from_slice(&l.step[f][a].to_le_bytes());
        }
    }
    // As RESI: both predictors coded, the smaller kept.
    let (predictor, stream) = smallest(&[0, 1], stream);
    o.push(predictor);
    o.extend_from_slice(&stream);
    // The lattices' floats are most of the section's raw bytes that the range coder does not
    // touch; zstd is kept only where it pays (the container stores whichever is smaller).
    sec(*b"LATT", true, o, Compression::Zstd)
}

/// Reads `LATT` for `frames` frames of the `n` welded vertices: `rest` holds the dequantised
/// rest positions in the file's numbering, `order` the traversal order; the integers are
/// written in the reader's numbering (`new_of_old`).
pub(super) fn read(
    ls: &SectionIn,
    frames: usize,
    triangles: &[[u32; 3]],
    order: &[u32],
    rest: &[f64],
    new_of_old: &[u32],
) -> Result<Lattices> {
    let n = new_of_old.len();
    let mut r = Reader::new(&ls.payload, ls.offset, "LATT");
    let need = frames.saturating_mul(24);
    if r.remaining() < need {
        return Err(r.fail(
            K::Truncated,
            format!("{frames} frames' lattices need {need} bytes"),
        ));
    }
    let mut origin = Vec::with_capacity(frames);
    let mut step = Vec::with_capacity(frames);
    for f in 0..frames {
        let (mut o, mut s) = ([0f32; 3], [0f32; 3]);
        for a in 0..3 {
            o[a] = r.f32()?;
            s[a] = r.f32()?;
            if !(s[a] > 0.0) {
                return Err(r.error(format!("frame {f}: lattice step {} must be positive", s[a])));
            }
        }
        origin.push(o);
        step.push(s);
    }
    let predictor = r.u8()?;
    if predictor > 1 {
        return Err(r.error(format!("unknown lattice predictor {predictor}")));
    }
    let count = frames * n * 3;
    check_symbols(&r, count as u64, r.remaining(), "lattice integers")?;
    let base_at = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base_at)?;
    let mut rc = ResidualCoder::new(n, triangles, order, predictor);
    let mut k = Vec::with_capacity(count);
    let mut col = vec![0i64; 3 * n];
    for f in 0..frames {
        let prev = f.checked_sub(1).map(|p| &k[p * n * 3..(p + 1) * n * 3]);
        for &v in order {
            let near = rc.predict(v as usize);
            let out = 3 * new_of_old[v as usize] as usize;
            for a in 0..3 {
                let i = 3 * v as usize + a;
                let x_prev = match prev {
                    None => rest[i],
                    Some(p) => lattice_point(origin[f - 1][a], step[f - 1][a], p[out + a]),
                };
                let base = lattice_base(x_prev, origin[f][a], step[f][a]).ok_or_else(|| {
                    r.fail(
                        K::IntegerRange,
                        format!("frame {f}: the prediction leaves the lattice's range"),
                    )
                })?;
                let x = rc.decode(&mut d, v as usize, a, &near)?;
                // |pred|, |x| < 2^53 and |base| < 2^52: no overflow.
                let y = near.pred[a] + x;
                let kv = Some(base + y)
                    .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                    .ok_or_else(|| r.fail(K::IntegerRange, "lattice integer out of range"))?;
                col[out + a] = kv;
                rc.record(i, x, y);
            }
        }
        rc.next_column();
        // Every dequantised value within 2^64 (spec §1).
        for a in 0..3 {
            let largest = col
                .iter()
                .skip(a)
                .step_by(3)
                .map(|x| x.unsigned_abs())
                .max();
            let (o, s) = (f64::from(origin[f][a]), f64::from(step[f][a]));
            bounded_by("LATT", largest.unwrap_or(0), s, o)?;
        }
        k.extend_from_slice(&col);
    }
    d.end()?;
    Ok(Lattices { origin, step, k })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_base_rounds_halves_up_and_refuses_what_leaves_the_range() {
        // (x − o)/s = 2.5 exactly: halves go up.
        assert_eq!(lattice_base(3.0, 0.5, 1.0), Some(3));
        assert_eq!(lattice_base(-2.0, 0.5, 1.0), Some(-2));
        assert_eq!(lattice_base(0.74, 0.0, 0.5), Some(1));
        assert_eq!(lattice_base(0.74, 0.0, f32::MIN_POSITIVE), None);
        assert_eq!(lattice_base(f64::INFINITY, 0.0, 1.0), None);
        // The point is exact in binary64 for binary32 inputs and small integers.
        assert_eq!(lattice_point(0.25, 0.125, -3), -0.125);
    }
}
