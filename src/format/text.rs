//! The optional text sections (spec/FORMAT.md §4.9–4.11): `NAME` (target names), `CLIP`
//! (named clips of the track) and `META` (JSON metadata). A reader may skip them, but one
//! that is present and malformed is an error, never silently dropped.

use super::{FileModel, sec};
use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::{Reader, put_varint};

/// The text sections `model` has, in the spec's order.
pub(super) fn write(model: &FileModel) -> Vec<SectionOut> {
    let mut s = Vec::new();
    if !model.names.is_empty() {
        let mut o = Vec::new();
        put_varint(&mut o, model.names.len() as u64);
        for nm in &model.names {
            put_varint(&mut o, nm.len() as u64);
            o.extend_from_slice(nm.as_bytes());
        }
        s.push(sec(*b"NAME", false, o, Compression::Zstd));
    }
    if !model.clips.is_empty() {
        let mut o = Vec::new();
        put_varint(&mut o, model.clips.len() as u64);
        for (name, first) in &model.clips {
            put_varint(&mut o, u64::from(*first));
            put_varint(&mut o, name.len() as u64);
            o.extend_from_slice(name.as_bytes());
        }
        s.push(sec(*b"CLIP", false, o, Compression::Zstd));
    }
    if let Some(meta) = &model.meta {
        s.push(sec(
            *b"META",
            false,
            meta.as_bytes().to_vec(),
            Compression::Zstd,
        ));
    }
    s
}

/// Reads `NAME`: exactly `tc` UTF-8 names.
pub(super) fn read_names(ns: &SectionIn, tc: usize) -> Result<Vec<String>> {
    let mut r = Reader::new(&ns.payload, ns.offset, "NAME");
    let c = r.varint()?;
    if c != tc as u64 {
        return Err(r.error(format!("{c} names for {tc} targets")));
    }
    let mut names = Vec::new();
    for k in 0..tc {
        let len = r.varint()?;
        let len = usize::try_from(len).map_err(|_| r.fail(K::Truncated, "name too long"))?;
        let b = r.bytes(len)?;
        let s = std::str::from_utf8(b)
            .map_err(|_| r.fail(K::Utf8, format!("name {k} is not UTF-8")))?;
        names.push(s.to_string());
    }
    r.finish()?;
    Ok(names)
}

/// Reads `CLIP`: clips start at key 0, first keys strictly increase below F (`fc`).
pub(super) fn read_clips(cs: &SectionIn, fc: usize) -> Result<Vec<(String, u32)>> {
    let mut clips: Vec<(String, u32)> = Vec::new();
    let mut r = Reader::new(&cs.payload, cs.offset, "CLIP");
    let c = r.varint()?;
    if c == 0 || c > u64::from(fc.max(1) as u32) {
        return Err(r.error(format!("{c} clips for {fc} keys")));
    }
    for i in 0..c {
        let first = r.varint()?;
        let ok = if i == 0 {
            first == 0
        } else {
            clips.last().is_some_and(|&(_, p)| first > u64::from(p)) && first < fc as u64
        };
        if !ok {
            return Err(r.error(format!("clip {i} starts at key {first}")));
        }
        let len = r.varint()?;
        let len = usize::try_from(len).map_err(|_| r.fail(K::Truncated, "clip name too long"))?;
        let b = r.bytes(len)?;
        let name = std::str::from_utf8(b)
            .map_err(|_| r.fail(K::Utf8, format!("clip {i}'s name is not UTF-8")))?;
        clips.push((name.to_string(), first as u32));
    }
    r.finish()?;
    Ok(clips)
}

/// Reads `META`: UTF-8 text.
pub(super) fn read_meta(s: &SectionIn) -> Result<String> {
    String::from_utf8(s.payload.clone())
        .map_err(|_| Error::format(s.offset, K::Utf8, "META is not UTF-8"))
}
