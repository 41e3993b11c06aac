//! The `.fxz` byte container (spec/FORMAT.md §2–3): header, section table, CRC-32 and zstd.
//! Bytes only, no maths: sections go in as tagged payloads and come out verified and
//! decompressed, each size checked against the file and the caller's [`Limits`] first.

use crate::error::{Error, Result};
use crate::format::FormatErrorKind as K;
use crate::limits::Limits;
use crate::quant::{Reader, put_varint};

/// The 8-byte signature: a non-ASCII byte, "FXZ", CR LF, ^Z, LF (catches text-mode damage).
pub const MAGIC: [u8; 8] = [0x89, b'F', b'X', b'Z', b'\r', b'\n', 0x1a, b'\n'];
/// Major version written and read by this library.
pub const MAJOR: u16 = 2;
/// Highest minor version this library writes (and every section it knows): 1 added `POSE`,
/// 2 `REST`'s copies.
pub const MINOR: u16 = 2;

/// The minor version that first defined what section `s` holds (spec Appendix A): a file is
/// written with the lowest minor version that defines all of it, so a file without `POSE`
/// or `REST`'s copies stays a 2.0 file, byte for byte.
fn minor_of(s: &SectionOut) -> u16 {
    if s.tag == super::pose::TAG {
        1
    } else if s.tag == super::rest::TAG {
        super::rest::minor(&s.payload)
    } else {
        0
    }
}
/// Header size in bytes.
pub const HEADER_LEN: usize = 24;
/// Smallest section table entry: tag, flags, a one-byte stored length and the CRC.
pub const MIN_ENTRY_LEN: usize = 10;
/// Flag bit: a reader that does not know this section must fail.
pub const FLAG_REQUIRED: u8 = 1;
/// Flag bit: the stored bytes are one zstd frame (coding 1), followed in the entry by the
/// raw length.
pub const FLAG_ZSTD: u8 = 2;
/// zstd level the encoder uses (19: the files are written once and read many times).
pub const ZSTD_LEVEL: i32 = 19;

/// How a section payload is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// Raw bytes.
    None = 0,
    /// One zstd frame.
    Zstd = 1,
}

/// A section to write.
#[derive(Debug, Clone)]
pub struct SectionOut {
    /// Four ASCII bytes.
    pub tag: [u8; 4],
    /// Whether readers must understand it.
    pub required: bool,
    /// Uncompressed payload.
    pub payload: Vec<u8>,
    /// Storage.
    pub compression: Compression,
}

/// A section after reading: verified and decompressed.
#[derive(Debug, Clone)]
pub struct SectionIn {
    /// Four ASCII bytes.
    pub tag: [u8; 4],
    /// The required flag.
    pub required: bool,
    /// Absolute offset of the stored bytes.
    pub offset: u64,
    /// Stored (possibly compressed) length.
    pub stored_len: u64,
    /// Decompressed payload.
    pub payload: Vec<u8>,
}

/// Sizes of one section, as [`crate::decode::Info`] reports them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SectionInfo {
    /// Tag as text.
    pub tag: String,
    /// Required flag.
    pub required: bool,
    /// Bytes in the file.
    pub stored_len: u64,
    /// Bytes after decompression.
    pub raw_len: u64,
}

fn crc(b: &[u8]) -> u32 {
    crc32fast::hash(b)
}

/// Serialises sections into a complete file.
pub fn write(sections: &[SectionOut]) -> Result<Vec<u8>> {
    let mut stored: Vec<Vec<u8>> = Vec::with_capacity(sections.len());
    let mut modes: Vec<Compression> = Vec::with_capacity(sections.len());
    for s in sections {
        // zstd only where it pays: tiny payloads grow by the frame header.
        let (data, mode) = match s.compression {
            Compression::None => (s.payload.clone(), Compression::None),
            #[cfg(feature = "encoder")]
            Compression::Zstd => {
                let z = zstd::bulk::compress(&s.payload, ZSTD_LEVEL)?;
                if z.len() < s.payload.len() {
                    (z, Compression::Zstd)
                } else {
                    (s.payload.clone(), Compression::None)
                }
            }
            // A playback build has no compressor: stored sections are valid files too.
            #[cfg(not(feature = "encoder"))]
            Compression::Zstd => (s.payload.clone(), Compression::None),
        };
        stored.push(data);
        modes.push(mode);
    }
    // Entries are written field by field (spec §2); offsets are implied by the tiling.
    let mut table = Vec::with_capacity(16 * sections.len());
    for ((s, data), mode) in sections.iter().zip(&stored).zip(&modes) {
        table.extend_from_slice(&s.tag);
        let zstd = *mode == Compression::Zstd;
        table.push(if s.required { FLAG_REQUIRED } else { 0 } | if zstd { FLAG_ZSTD } else { 0 });
        put_varint(&mut table, data.len() as u64);
        if zstd {
            put_varint(&mut table, s.payload.len() as u64);
        }
        table.extend_from_slice(&crc(data).to_le_bytes());
    }
    let total = HEADER_LEN + table.len() + stored.iter().map(Vec::len).sum::<usize>();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&MAJOR.to_le_bytes());
    let minor = sections.iter().map(minor_of).max().unwrap_or(0);
    out.extend_from_slice(&minor.to_le_bytes());
    out.extend_from_slice(&(table.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc(&table).to_le_bytes());
    let hc = crc(&out[..20]);
    out.extend_from_slice(&hc.to_le_bytes());
    out.extend_from_slice(&table);
    for d in stored {
        out.extend_from_slice(&d);
    }
    Ok(out)
}

/// Checksums are skipped under `cfg(fuzzing)` so fuzzers reach the parsers behind them.
fn check_crc(what: &str, offset: u64, stored: u32, data: &[u8]) -> Result<()> {
    let computed = crc(data);
    if cfg!(fuzzing) || computed == stored {
        Ok(())
    } else {
        Err(Error::format(
            offset,
            K::Checksum,
            format!("{what}: CRC-32 mismatch (stored {stored:08x}, computed {computed:08x})"),
        ))
    }
}

/// The version found in a file header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Version {
    /// Incompatible changes.
    pub major: u16,
    /// Compatible additions.
    pub minor: u16,
}

/// A parsed table entry (before the payload is touched).
#[derive(Debug, Clone)]
pub(crate) struct Entry {
    pub tag: [u8; 4],
    pub required: bool,
    /// Coding 1: the stored bytes are one zstd frame.
    pub zstd: bool,
    pub offset: u64,
    pub stored_len: u64,
    pub raw_len: u64,
    pub crc: u32,
}

/// Tag as printable text (non-ASCII bytes escaped).
pub fn tag_str(t: &[u8; 4]) -> String {
    t.iter()
        .map(|&b| {
            if b.is_ascii_graphic() {
                (b as char).to_string()
            } else {
                format!("\\x{b:02x}")
            }
        })
        .collect()
}

/// Reads header and table, checking them (spec §3 steps 1–6), without touching payloads.
pub(crate) fn read_table(bytes: &[u8], limits: &Limits) -> Result<(Version, Vec<Entry>)> {
    let len = bytes.len() as u64;
    if len > limits.max_input_bytes {
        return Err(Error::LimitExceeded {
            what: "input size",
            requested: len,
            limit: limits.max_input_bytes,
        });
    }
    if bytes.len() >= MAGIC.len() && bytes[..MAGIC.len()] != MAGIC {
        return Err(Error::format(
            0,
            K::BadSignature,
            "not an .fxz file (bad signature)",
        ));
    }
    if bytes.len() < HEADER_LEN {
        return Err(Error::format(
            0,
            K::TooShort,
            format!(
                "file is too short ({} bytes) for the {HEADER_LEN}-byte header",
                bytes.len()
            ),
        ));
    }
    let mut r = Reader::new(bytes, 0, "header");
    let magic = r.bytes(MAGIC.len()).map_err(|_| {
        Error::format(
            0,
            K::TooShort,
            "not an .fxz file (too short for the signature)",
        )
    })?;
    if magic != MAGIC {
        return Err(Error::format(
            0,
            K::BadSignature,
            "not an .fxz file (bad signature)",
        ));
    }
    let major = r.u16()?;
    let minor = r.u16()?;
    if major != MAJOR {
        return Err(Error::format(
            8,
            K::UnsupportedVersion,
            format!("format version {major}.{minor}; this decoder reads major version {MAJOR}"),
        ));
    }
    let table_len = r.u32()?;
    let table_crc = r.u32()?;
    let header_crc = r.u32()?;
    check_crc("header", 0, header_crc, &bytes[..20])?;
    let table = r.bytes(table_len as usize).map_err(|_| {
        Error::format(
            HEADER_LEN as u64,
            K::Layout,
            format!("section table of {table_len} bytes is cut off by the end of the file"),
        )
    })?;
    check_crc("section table", HEADER_LEN as u64, table_crc, table)?;
    let mut t = Reader::new(table, HEADER_LEN as u64, "section table");
    let data_start = HEADER_LEN as u64 + u64::from(table_len);
    // Every entry takes at least MIN_ENTRY_LEN bytes: the table's length bounds the count.
    let most = (table.len() / MIN_ENTRY_LEN).min(limits.max_sections as usize);
    let mut entries: Vec<Entry> = Vec::with_capacity(most);
    let mut total_raw = 0u64;
    let mut offset = data_start;
    while t.remaining() > 0 {
        let i = entries.len();
        if i >= limits.max_sections as usize {
            return Err(Error::LimitExceeded {
                what: "section count",
                requested: i as u64 + 1,
                limit: u64::from(limits.max_sections),
            });
        }
        let at = t.offset();
        let cut = |e: Error| match e {
            Error::Format(f) if f.kind == K::Truncated => Error::format(
                f.offset,
                K::Layout,
                format!("section {i}: entry cut off by the end of the section table"),
            ),
            e => e,
        };
        let tag: [u8; 4] = t
            .bytes(4)
            .map_err(cut)?
            .try_into()
            .map_err(|_| Error::format(at, K::Layout, "tag"))?;
        let flags = t.u8().map_err(cut)?;
        if flags & !(FLAG_REQUIRED | FLAG_ZSTD) != 0 {
            return Err(Error::format(
                at + 4,
                K::Reserved,
                format!("section {i} ('{}'): reserved bits are set", tag_str(&tag)),
            ));
        }
        let zstd = flags & FLAG_ZSTD != 0;
        let stored_len = t.varint().map_err(cut)?;
        let raw_len = if zstd {
            t.varint().map_err(cut)?
        } else {
            stored_len
        };
        let crc = t.u32().map_err(cut)?;
        let end = offset.checked_add(stored_len);
        if end.is_none_or(|e| e > len) {
            return Err(Error::format(
                at,
                K::Layout,
                format!(
                    "section {i} ('{}'): bytes {offset}..{} lie outside the data area {data_start}..{len}",
                    tag_str(&tag),
                    offset.saturating_add(stored_len)
                ),
            ));
        }
        if entries.iter().any(|e| e.tag == tag) {
            return Err(Error::format(
                at,
                K::DuplicateSection,
                format!("section '{}' appears twice", tag_str(&tag)),
            ));
        }
        total_raw = total_raw.saturating_add(raw_len);
        if total_raw > limits.max_decompressed_bytes {
            return Err(Error::LimitExceeded {
                what: "decompressed bytes",
                requested: total_raw,
                limit: limits.max_decompressed_bytes,
            });
        }
        entries.push(Entry {
            tag,
            required: flags & FLAG_REQUIRED != 0,
            zstd,
            offset,
            stored_len,
            raw_len,
            crc,
        });
        offset += stored_len;
    }
    // The sections tile the data area: the last ends at the end of the file.
    if offset != len {
        return Err(Error::format(
            offset,
            K::TrailingBytes,
            format!("{} trailing bytes after the last section", len - offset),
        ));
    }
    Ok((Version { major, minor }, entries))
}

/// The magic number that opens a (non-skippable) zstd frame, RFC 8878 §3.1.1.
const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];

/// Verifies and decompresses one section.
pub(crate) fn load(bytes: &[u8], e: &Entry) -> Result<SectionIn> {
    let name = tag_str(&e.tag);
    // In range: checked by read_table.
    let data = &bytes[e.offset as usize..(e.offset + e.stored_len) as usize];
    check_crc(&format!("section '{name}'"), e.offset, e.crc, data)?;
    let payload = if e.zstd {
        // Exactly one zstd frame (spec §3): a skippable frame, a second frame or trailing
        // bytes would be data no conforming decoder is required to see the same way. Pure
        // Rust (ruzstd), so the playback and wasm builds need no C toolchain; the window it
        // allocates is bounded by the section's own size (a frame of `raw` bytes never needs
        // a larger one; 1 MiB of slack for encoders that round it up).
        let fail = |what: String| {
            Error::format(
                e.offset,
                K::Compression,
                format!("section '{name}': {what}"),
            )
        };
        if !data.starts_with(&ZSTD_MAGIC) {
            return Err(fail("the payload is not exactly one zstd frame".into()));
        }
        let mut src: &[u8] = data;
        let mut out = Vec::new();
        {
            use std::io::Read;
            let dec = ruzstd::decoding::StreamingDecoder::new_with_max_window_size(
                &mut src,
                e.raw_len.max(1 << 20),
            )
            .map_err(|err| fail(format!("zstd: {err}")))?;
            out.try_reserve_exact(e.raw_len as usize)
                .map_err(|_| fail("no memory for the decompressed section".into()))?;
            dec.take(e.raw_len + 1)
                .read_to_end(&mut out)
                .map_err(|err| fail(format!("zstd: {err}")))?;
        }
        if !src.is_empty() {
            return Err(fail("the payload is not exactly one zstd frame".into()));
        }
        if out.len() as u64 != e.raw_len {
            return Err(Error::format(
                e.offset,
                K::Compression,
                format!(
                    "section '{name}': decompressed to {} bytes, the table says {}",
                    out.len(),
                    e.raw_len
                ),
            ));
        }
        out
    } else {
        data.to_vec()
    };
    Ok(SectionIn {
        tag: e.tag,
        required: e.required,
        offset: e.offset,
        stored_len: e.stored_len,
        payload,
    })
}

/// Reads, verifies and decompresses every section (spec §3), in file order.
///
/// # Errors
/// Format, checksum, limit and version errors.
pub fn read_all(bytes: &[u8], limits: &Limits) -> Result<Vec<SectionIn>> {
    let (_, entries) = read_table(bytes, limits)?;
    entries.iter().map(|e| load(bytes, e)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(data: &[u8], raw_len: u64) -> Entry {
        Entry {
            tag: *b"MESH",
            required: true,
            zstd: true,
            offset: 0,
            stored_len: data.len() as u64,
            raw_len,
            crc: crc(data),
        }
    }

    #[test]
    fn a_compressed_section_is_exactly_one_zstd_frame() {
        // 100 bytes of 7, compressed by the zstd command-line tool (1.5, level 3), without
        // and with the frame's content checksum.
        let a = vec![
            0x28, 0xb5, 0x2f, 0xfd, 0x20, 0x64, 0x45, 0x00, 0x00, 0x10, 0x07, 0x07, 0x01, 0x00,
            0x3f, 0x01, 0x2c,
        ];
        assert_eq!(load(&a, &entry(&a, 100)).unwrap().payload, vec![7u8; 100]);
        let checked = vec![
            0x28, 0xb5, 0x2f, 0xfd, 0x24, 0x64, 0x45, 0x00, 0x00, 0x10, 0x07, 0x07, 0x01, 0x00,
            0x3f, 0x01, 0x2c, 0x45, 0x83, 0x9b, 0xdd,
        ];
        assert_eq!(
            load(&checked, &entry(&checked, 100)).unwrap().payload,
            vec![7u8; 100]
        );
        // A table that says fewer bytes than the frame holds: decoding stops one byte past.
        assert!(load(&a, &entry(&a, 99)).is_err());
        // Two frames: zstd alone would decode both (200 bytes) or stop after the first.
        let two = [a.clone(), a.clone()].concat();
        let e = load(&two, &entry(&two, 200)).expect_err("refused");
        assert!(e.to_string().contains("exactly one zstd frame"), "{e}");
        // A skippable frame (magic 0x184D2A50, 4 bytes of content) before the real one.
        let mut skip = vec![0x50, 0x2A, 0x4D, 0x18, 4, 0, 0, 0, 1, 2, 3, 4];
        skip.extend_from_slice(&a);
        let e = load(&skip, &entry(&skip, 100)).expect_err("refused");
        assert!(e.to_string().contains("exactly one zstd frame"), "{e}");
        // Trailing bytes after the frame.
        let mut tail = a.clone();
        tail.push(0);
        assert!(load(&tail, &entry(&tail, 100)).is_err());
    }
}
