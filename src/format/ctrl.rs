//! `CTRL` (spec/FORMAT.md §4.4): the control points (basis column order) and the fixed
//! vertices, either as lists of varint deltas through zstd (kind 0, any column order) or as
//! every welded vertex's range-coded role (kind 1, columns in increasing vertex order).

use super::{FileModel, check_symbols, neighbour_lists, sec};
use crate::entropy;
use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::{Reader, put_svarint, put_varint};

/// Kind 0: the two lists, delta coded.
const LISTS: u8 = 0;
/// Kind 1: each welded vertex's role, range coded in index order.
const ROLES: u8 = 1;

/// Roles of kind 1 (spec §4.4).
const FREE: u8 = 0;
const CONTROL: u8 = 1;
const FIXED: u8 = 2;

pub(super) fn write(model: &FileModel) -> SectionOut {
    let (handles, fixed) = (&model.handles[..], &model.fixed[..]);
    let lists = write_lists(handles, fixed);
    // Kind 1 lists control points in increasing index, so it can only carry such a column
    // order. On the corpora it is about half of kind 0 (AnimatedMorphSphere at 0.3 %: 62
    // against 103 bytes; ICT-FaceKit at 0.1 %: 817 against 1,133), but a handful of
    // scattered points is smaller as lists.
    if handles.windows(2).all(|w| w[0] < w[1]) {
        let roles = write_roles(model.welded_count(), &model.triangles, handles, fixed);
        if roles.len() < stored_len(&lists) {
            return sec(*b"CTRL", true, roles, Compression::None);
        }
    }
    sec(*b"CTRL", true, lists, Compression::Zstd)
}

/// The bytes a zstd-coded payload takes in the file (the container stores the smaller).
fn stored_len(payload: &[u8]) -> usize {
    #[cfg(feature = "encoder")]
    if let Ok(z) = zstd::bulk::compress(payload, super::container::ZSTD_LEVEL) {
        return z.len().min(payload.len());
    }
    payload.len()
}

fn write_lists(handles: &[u32], fixed: &[u32]) -> Vec<u8> {
    let mut c = vec![LISTS];
    let mut prev = 0i64;
    for &hh in handles {
        put_svarint(&mut c, hh as i64 - prev);
        prev = hh as i64;
    }
    let mut prev: i64 = -1;
    for &f in fixed {
        put_varint(&mut c, (f as i64 - prev - 1) as u64);
        prev = f as i64;
    }
    c
}

/// Contexts of kind 1 (spec §4.4): the previous vertex's role (3), whether an earlier
/// neighbour is a control point (2), and how many of the earlier neighbours are fixed (none,
/// under half, at least half, all).
const ROLE_CONTEXTS: usize = 24;

/// Role models and the context of each vertex (spec §4.4). Fixed vertices come in runs
/// along the index and in patches over the mesh (a fixed boundary or back of the head), and
/// a point's earlier neighbours say whether its patch already has one.
struct RoleCoder {
    /// `nb[start[v]..start[v + 1]]`: v's neighbours, increasing.
    start: Vec<usize>,
    nb: Vec<u32>,
    role: Vec<u8>,
    special: [entropy::Bit; ROLE_CONTEXTS],
    fixed: [entropy::Bit; ROLE_CONTEXTS],
}

impl RoleCoder {
    fn new(n: usize, triangles: &[[u32; 3]]) -> Self {
        let (start, nb) = neighbour_lists(n, triangles);
        RoleCoder {
            start,
            nb,
            role: vec![FREE; n],
            special: [entropy::Bit::default(); ROLE_CONTEXTS],
            fixed: [entropy::Bit::default(); ROLE_CONTEXTS],
        }
    }

    /// `8·ρ_{v−1} + 4·[c > 0] + φ` over the k neighbour-list entries w < v, c of them
    /// control points and f fixed: φ = 0 for f = 0, 3 for f = k, 2 for 2f ≥ k, else 1.
    fn context(&self, v: usize) -> usize {
        let previous = if v == 0 { FREE } else { self.role[v - 1] };
        let (mut c, mut f, mut k) = (0usize, 0usize, 0usize);
        // Sorted lists: the neighbours below v come first.
        for &w in self.nb[self.start[v]..self.start[v + 1]]
            .iter()
            .take_while(|&&w| (w as usize) < v)
        {
            k += 1;
            match self.role[w as usize] {
                CONTROL => c += 1,
                FIXED => f += 1,
                _ => {}
            }
        }
        let phi = if f == 0 {
            0
        } else if f == k {
            3
        } else if 2 * f >= k {
            2
        } else {
            1
        };
        8 * previous as usize + 4 * usize::from(c > 0) + phi
    }
}

/// Kind 1's payload; `handles` increasing.
fn write_roles(n: usize, triangles: &[[u32; 3]], handles: &[u32], fixed: &[u32]) -> Vec<u8> {
    let mut rc = RoleCoder::new(n, triangles);
    for &h in handles {
        rc.role[h as usize] = CONTROL;
    }
    for &f in fixed {
        rc.role[f as usize] = FIXED;
    }
    let mut enc = entropy::Encoder::new();
    for v in 0..n {
        let c = rc.context(v);
        let role = rc.role[v];
        enc.bit(&mut rc.special[c], role != FREE);
        if role != FREE {
            enc.bit(&mut rc.fixed[c], role == FIXED);
        }
    }
    let mut o = vec![ROLES];
    o.extend(enc.finish());
    o
}

/// Reads `CTRL`: `m` control points and `fixed_count` fixed vertices among `n`, all distinct.
pub(super) fn read(
    cs: &SectionIn,
    n: usize,
    triangles: &[[u32; 3]],
    m: usize,
    fixed_count: u32,
) -> Result<(Vec<u32>, Vec<u32>)> {
    let mut r = Reader::new(&cs.payload, cs.offset, "CTRL");
    match r.u8()? {
        LISTS => read_lists(r, n, m, fixed_count),
        ROLES => read_roles(r, n, triangles, m, fixed_count),
        kind => Err(Error::format(
            cs.offset,
            K::InvalidValue,
            format!("CTRL: unknown kind {kind}"),
        )),
    }
}

fn read_lists(
    mut r: Reader<'_>,
    n: usize,
    m: usize,
    fixed_count: u32,
) -> Result<(Vec<u32>, Vec<u32>)> {
    if (r.remaining() as u64) < m as u64 + u64::from(fixed_count) {
        return Err(r.fail(K::Truncated, "too short for the counts in HEAD"));
    }
    let bad = |at: u64, msg: String| Error::format(at, K::InvalidValue, format!("CTRL: {msg}"));
    let mut handles = Vec::with_capacity(m);
    let mut role = vec![FREE; n];
    let mut prev = 0i64;
    for k in 0..m {
        let at = r.offset();
        let v = prev
            .checked_add(r.svarint()?)
            .filter(|&v| v >= 0 && (v as usize) < n);
        let v = v.ok_or_else(|| bad(at, format!("control point {k} is out of range")))?;
        if role[v as usize] != FREE {
            return Err(bad(at, format!("control point {k} repeats vertex {v}")));
        }
        role[v as usize] = CONTROL;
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
        if role[v as usize] != FREE {
            return Err(bad(at, format!("fixed vertex {v} is also a control point")));
        }
        role[v as usize] = FIXED;
        fixed.push(v as u32);
        prev = v;
    }
    r.finish()?;
    Ok((handles, fixed))
}

fn read_roles(
    mut r: Reader<'_>,
    n: usize,
    triangles: &[[u32; 3]],
    m: usize,
    fixed_count: u32,
) -> Result<(Vec<u32>, Vec<u32>)> {
    check_symbols(&r, n as u64, r.remaining(), "roles")?;
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut rc = RoleCoder::new(n, triangles);
    let mut handles = Vec::with_capacity(m);
    let mut fixed = Vec::with_capacity(fixed_count as usize);
    for v in 0..n {
        let c = rc.context(v);
        if !d.bit(&mut rc.special[c])? {
            continue;
        }
        let (role, list, limit) = if d.bit(&mut rc.fixed[c])? {
            (FIXED, &mut fixed, fixed_count as usize)
        } else {
            (CONTROL, &mut handles, m)
        };
        // Never more than HEAD's counts, so the lists stay within what it announced.
        if list.len() == limit {
            return Err(Error::format(
                d.position(),
                K::InvalidValue,
                format!(
                    "CTRL: vertex {v} is one {} more than HEAD's {limit}",
                    if role == FIXED {
                        "fixed vertex"
                    } else {
                        "control point"
                    }
                ),
            ));
        }
        list.push(v as u32);
        rc.role[v] = role;
    }
    d.end()?;
    if handles.len() != m || fixed.len() != fixed_count as usize {
        return Err(Error::format(
            d.position(),
            K::InvalidValue,
            format!(
                "CTRL: {} control points and {} fixed vertices, HEAD says {m} and {fixed_count}",
                handles.len(),
                fixed.len()
            ),
        ));
    }
    Ok((handles, fixed))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A w × h grid's triangles.
    fn grid(w: u32, h: u32) -> Vec<[u32; 3]> {
        let mut t = Vec::new();
        for j in 0..h - 1 {
            for i in 0..w - 1 {
                let a = j * w + i;
                t.push([a, a + 1, a + w + 1]);
                t.push([a, a + w + 1, a + w]);
            }
        }
        t
    }

    fn section(payload: Vec<u8>) -> SectionIn {
        SectionIn {
            tag: *b"CTRL",
            required: true,
            offset: 100,
            stored_len: payload.len() as u64,
            payload,
        }
    }

    /// Control points every 7th vertex from 3, fixed the first two rows, on a 20 × 20 grid.
    fn roles() -> (Vec<u32>, Vec<u32>) {
        let fixed: Vec<u32> = (0..40).collect();
        let handles: Vec<u32> = (40..400).filter(|v| v % 7 == 3).collect();
        (handles, fixed)
    }

    #[test]
    fn both_kinds_read_back_what_was_written() {
        let tris = grid(20, 20);
        let (h, f) = roles();
        for payload in [write_roles(400, &tris, &h, &f), write_lists(&h, &f)] {
            let kind = payload[0];
            let got = read(&section(payload), 400, &tris, h.len(), f.len() as u32).unwrap();
            assert_eq!(got, (h.clone(), f.clone()), "kind {kind}");
        }
        // The roles cost under a third of the raw lists here (27 against 92 bytes).
        let (roles, lists) = (write_roles(400, &tris, &h, &f), write_lists(&h, &f));
        assert!(
            3 * roles.len() < lists.len(),
            "{} / {}",
            roles.len(),
            lists.len()
        );
    }

    #[test]
    fn roles_must_match_the_counts_in_head() {
        let tris = grid(20, 20);
        let (h, f) = roles();
        let payload = write_roles(400, &tris, &h, &f);
        for (m, nf, says) in [
            (
                h.len() - 1,
                f.len() as u32,
                "one control point more than HEAD's",
            ),
            (
                h.len(),
                f.len() as u32 - 1,
                "one fixed vertex more than HEAD's",
            ),
            (h.len() + 1, f.len() as u32, "HEAD says"),
            (h.len(), f.len() as u32 + 1, "HEAD says"),
        ] {
            let e = read(&section(payload.clone()), 400, &tris, m, nf).unwrap_err();
            assert!(e.to_string().contains(says), "{m}, {nf}: {e}");
        }
    }

    #[test]
    fn hostile_role_streams_fail_without_panicking() {
        let tris = grid(20, 20);
        let (h, f) = roles();
        let good = write_roles(400, &tris, &h, &f);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut refused = 0;
        for trial in 0..2000 {
            let mut p = good.clone();
            // Flip one to four bytes after the kind, or cut the stream short.
            for _ in 0..1 + trial % 4 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let at = 1 + (state as usize) % (p.len() - 1);
                p[at] ^= (state >> 32) as u8 | 1;
            }
            if trial % 5 == 0 {
                p.truncate(1 + trial % (good.len() - 1));
            }
            match read(&section(p), 400, &tris, h.len(), f.len() as u32) {
                Ok((hh, ff)) => {
                    // Whatever decodes is within HEAD's counts and the mesh.
                    assert_eq!((hh.len(), ff.len()), (h.len(), f.len()));
                    assert!(hh.iter().chain(&ff).all(|&v| v < 400));
                }
                Err(_) => refused += 1,
            }
        }
        assert!(refused > 1000, "{refused} of 2000 refused");
    }
}
