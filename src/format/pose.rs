//! `POSE` (spec/FORMAT.md §4.13, minor version 1): the targets' default weights, the pose a
//! glTF mesh shows when no animation plays (its `weights`). Expressions mode only; without
//! the section every default weight is 0. The weights are stored as the source's binary32
//! values: a default pose is a handful of numbers, and a player shows it exactly.

use super::{FileModel, sec};
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::{Reader, put_varint};

/// The section tag.
pub(super) const TAG: [u8; 4] = *b"POSE";

/// `POSE` for `model`'s default weights, when it has them.
pub(super) fn write(model: &FileModel) -> Option<SectionOut> {
    let w = model.default_weights.as_ref()?;
    let mut o = Vec::with_capacity(5 + 4 * w.len());
    put_varint(&mut o, w.len() as u64);
    for x in w {
        o.extend_from_slice(&x.to_le_bytes());
    }
    Some(sec(TAG, false, o, Compression::Zstd))
}

/// Reads `POSE` for a file of `tc` targets: exactly `tc` finite binary32 weights.
pub(super) fn read(s: &SectionIn, tc: usize) -> Result<Vec<f32>> {
    let mut r = Reader::new(&s.payload, s.offset, "POSE");
    let c = r.varint()?;
    if tc == 0 || c != tc as u64 {
        return Err(r.error(format!("{c} default weights for {tc} targets")));
    }
    let need = 4 * tc;
    if r.remaining() < need {
        return Err(r.fail(
            K::Truncated,
            format!("{tc} default weights need {need} bytes"),
        ));
    }
    let mut w = Vec::with_capacity(tc);
    for _ in 0..tc {
        w.push(r.f32()?);
    }
    r.finish()?;
    Ok(w)
}
