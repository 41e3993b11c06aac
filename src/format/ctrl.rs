//! `CTRL` (spec/FORMAT.md §4.4): the control points (basis column order) and the fixed
//! vertices, as varint deltas through zstd.

use super::{FileModel, sec};
use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::{Reader, put_svarint, put_varint};

pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut c = Vec::new();
    let mut prev = 0i64;
    for &hh in &model.handles {
        put_svarint(&mut c, hh as i64 - prev);
        prev = hh as i64;
    }
    let mut prev: i64 = -1;
    for &f in &model.fixed {
        put_varint(&mut c, (f as i64 - prev - 1) as u64);
        prev = f as i64;
    }
    sec(*b"CTRL", true, c, Compression::Zstd)
}

/// Reads `CTRL`: `m` control points and `fixed_count` fixed vertices among `n`, all distinct.
pub(super) fn read(
    cs: &SectionIn,
    n: usize,
    m: usize,
    fixed_count: u32,
) -> Result<(Vec<u32>, Vec<u32>)> {
    let mut r = Reader::new(&cs.payload, cs.offset, "CTRL");
    if (cs.payload.len() as u64) < m as u64 + u64::from(fixed_count) {
        return Err(r.fail(K::Truncated, "too short for the counts in HEAD"));
    }
    let bad = |at: u64, msg: String| Error::format(at, K::InvalidValue, format!("CTRL: {msg}"));
    let mut handles = Vec::with_capacity(m);
    let mut role = vec![0u8; n];
    let mut prev = 0i64;
    for k in 0..m {
        let at = r.offset();
        let v = prev
            .checked_add(r.svarint()?)
            .filter(|&v| v >= 0 && (v as usize) < n);
        let v = v.ok_or_else(|| bad(at, format!("control point {k} is out of range")))?;
        if role[v as usize] != 0 {
            return Err(bad(at, format!("control point {k} repeats vertex {v}")));
        }
        role[v as usize] = 1;
        handles.push(v as u32);
        prev = v;
    }
    let mut fixed = Vec::with_capacity(fixed_count as usize);
    let mut prev: i64 = -1;
    for k in 0..fixed_count {
        let at = r.offset();
        let gap = r.varint()?;
        let v = i64::try_from(gap)
            .ok()
            .and_then(|g| g.checked_add(1))
            .and_then(|g| prev.checked_add(g))
            .filter(|&v| (v as usize) < n && v >= 0);
        let v = v.ok_or_else(|| bad(at, format!("fixed vertex {k} is out of range")))?;
        if role[v as usize] != 0 {
            return Err(bad(at, format!("fixed vertex {v} is also a control point")));
        }
        role[v as usize] = 2;
        fixed.push(v as u32);
        prev = v;
    }
    r.finish()?;
    Ok((handles, fixed))
}
