//! `BASS` (spec/FORMAT.md §4.5): a stored basis, column by column in traversal order, each
//! value predicted by its traversal parent's.

use super::{Quantised, check_symbols, parent_value, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

pub(super) fn write(b: &Quantised, m: usize, order: &[u32], parent: &[u32]) -> SectionOut {
    let mut o = Vec::new();
    o.extend_from_slice(&b.step.to_le_bytes());
    let mut enc = entropy::Encoder::new();
    let mut mo = entropy::models(2);
    for k in 0..m {
        for &v in order {
            let q = b.q[v as usize * m + k];
            let root = parent[v as usize] == u32::MAX;
            let pred = parent_value(parent, v, |u| b.q[u * m + k]);
            enc.int(&mut mo[usize::from(root)], q - pred);
        }
    }
    o.extend_from_slice(&enc.finish());
    sec(*b"BASS", true, o, Compression::None)
}

/// Reads `BASS`: n × m integers, row-major, in the file's numbering.
pub(super) fn read(
    bs: &SectionIn,
    n: usize,
    m: usize,
    order: &[u32],
    parent: &[u32],
) -> Result<Quantised> {
    let mut r = Reader::new(&bs.payload, bs.offset, "BASS");
    let step = r.f64()?;
    if !(step > 0.0) {
        return Err(r.error("basis step must be positive"));
    }
    check_symbols(&r, n as u64 * m as u64, r.remaining(), "basis values")?;
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut mo = entropy::models(2);
    let mut q = vec![0i64; n * m];
    for k in 0..m {
        for &v in order {
            let root = parent[v as usize] == u32::MAX;
            let pred = parent_value(parent, v, |u| q[u * m + k]);
            q[v as usize * m + k] = pred
                .checked_add(d.int(&mut mo[usize::from(root)])?)
                .filter(|x| x.unsigned_abs() < 1 << 52)
                .ok_or_else(|| r.fail(K::IntegerRange, "basis integer out of range"))?;
        }
    }
    d.end()?;
    Ok(Quantised { step, q })
}
