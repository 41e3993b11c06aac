//! PC2 point caches (Blender / 3ds Max "POINTCACHE2"): a 32-byte header (signature
//! `POINTCACHE2\0`, version 1, point count, start frame, sample rate, sample count; all
//! little-endian) followed by samples × points × 3 float32.

use crate::error::{Error, Result};
use byteorder::{LittleEndian, ReadBytesExt};
use std::io::{Cursor, Write};
use std::path::{Path, PathBuf};

/// A decoded PC2 cache.
#[derive(Debug, Clone)]
pub struct Pc2 {
    /// Points per sample.
    pub vertex_count: usize,
    /// Time of each sample (start + k · rate, in the file's frame units).
    pub times: Vec<f64>,
    /// Positions per sample.
    pub frames: Vec<Vec<[f32; 3]>>,
}

/// Reads a PC2 file.
///
/// # Errors
/// [`Error::Input`] for a bad signature, a size that does not match the header, or NaN data.
pub fn read(path: &Path) -> Result<Pc2> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::input(&name, e.to_string()))?;
    parse(&bytes, &name)
}

/// Parses PC2 bytes; `name` is used in messages.
///
/// # Errors
/// As [`read`].
pub fn parse(bytes: &[u8], name: &str) -> Result<Pc2> {
    if bytes.len() < 32 || &bytes[..12] != b"POINTCACHE2\0" {
        return Err(Error::input(
            name,
            "not a PC2 file (missing POINTCACHE2 signature)",
        ));
    }
    let mut c = Cursor::new(&bytes[12..32]);
    let bad = |_| Error::input(name, "truncated PC2 header");
    let _version = c.read_i32::<LittleEndian>().map_err(bad)?;
    let points = c.read_i32::<LittleEndian>().map_err(bad)?;
    let start = c.read_f32::<LittleEndian>().map_err(bad)?;
    let rate = c.read_f32::<LittleEndian>().map_err(bad)?;
    let samples = c.read_i32::<LittleEndian>().map_err(bad)?;
    if points <= 0 || samples < 0 {
        return Err(Error::input(
            name,
            format!("bad PC2 counts: {points} points, {samples} samples"),
        ));
    }
    let (p, s) = (points as usize, samples as usize);
    let need = p
        .checked_mul(s)
        .and_then(|x| x.checked_mul(12))
        .and_then(|x| x.checked_add(32))
        .ok_or_else(|| Error::input(name, "PC2 size overflows"))?;
    if need != bytes.len() {
        return Err(Error::input(
            name,
            format!(
                "PC2 header says {s} samples × {p} points = {need} bytes, file has {}",
                bytes.len()
            ),
        ));
    }
    let mut c = Cursor::new(&bytes[32..]);
    let mut frames = Vec::with_capacity(s);
    for f in 0..s {
        let mut fr = Vec::with_capacity(p);
        for v in 0..p {
            let mut q = [0f32; 3];
            for x in &mut q {
                *x = c
                    .read_f32::<LittleEndian>()
                    .map_err(|e| Error::input(name, e.to_string()))?;
                if !x.is_finite() {
                    return Err(Error::input(
                        name,
                        format!("sample {f}, vertex {v}: coordinate is not finite"),
                    ));
                }
            }
            fr.push(q);
        }
        frames.push(fr);
    }
    // A zero rate (some exporters leave it unset) means one frame per sample; a negative or
    // non-finite rate, or a non-finite start, is a broken header, not a timing to guess.
    if !start.is_finite() || !rate.is_finite() || rate < 0.0 {
        return Err(Error::input(
            name,
            format!(
                "PC2 header: start frame {start} and sample rate {rate} must be finite, the rate not negative"
            ),
        ));
    }
    let step = if rate > 0.0 { rate as f64 } else { 1.0 };
    Ok(Pc2 {
        vertex_count: p,
        times: (0..s).map(|k| start as f64 + k as f64 * step).collect(),
        frames,
    })
}

/// Reads an MDD point cache (big-endian: u32 frame count, u32 point count, frame times as
/// f32, then frames × points × 3 f32).
///
/// # Errors
/// [`Error::Input`] for a size that does not match the header or NaN data.
pub fn read_mdd(path: &Path) -> Result<Pc2> {
    let name = path.display().to_string();
    let b = std::fs::read(path).map_err(|e| Error::input(&name, e.to_string()))?;
    parse_mdd(&b, &name)
}

/// Parses MDD bytes; `name` is used in messages.
///
/// # Errors
/// As [`read_mdd`].
pub fn parse_mdd(b: &[u8], name: &str) -> Result<Pc2> {
    if b.len() < 8 {
        return Err(Error::input(name, "truncated MDD header"));
    }
    let be = |o: usize| u32::from_be_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let (frames, points) = (be(0) as usize, be(4) as usize);
    let need = points
        .checked_mul(12)
        .and_then(|x| x.checked_add(4))
        .and_then(|x| x.checked_mul(frames))
        .and_then(|x| x.checked_add(8))
        .ok_or_else(|| Error::input(name, "MDD size overflows"))?;
    if need != b.len() || points == 0 {
        return Err(Error::input(
            name,
            format!(
                "MDD header says {frames} frames × {points} points = {need} bytes, file has {}",
                b.len()
            ),
        ));
    }
    let f32at = |o: usize| f32::from_be_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let times: Vec<f64> = (0..frames).map(|f| f32at(8 + 4 * f) as f64).collect();
    let mut out = Vec::with_capacity(frames);
    let base = 8 + 4 * frames;
    for f in 0..frames {
        let mut fr = Vec::with_capacity(points);
        for v in 0..points {
            let o = base + (f * points + v) * 12;
            let q = [f32at(o), f32at(o + 4), f32at(o + 8)];
            if q.iter().any(|x| !x.is_finite()) {
                return Err(Error::input(
                    name,
                    format!("frame {f}, vertex {v}: coordinate is not finite"),
                ));
            }
            fr.push(q);
        }
        out.push(fr);
    }
    Ok(Pc2 {
        vertex_count: points,
        times,
        frames: out,
    })
}

/// Serialises frames as MDD (times in seconds at the given rate).
pub fn write_mdd(frames: &[Vec<[f32; 3]>], fps: f32) -> Vec<u8> {
    let p = frames.first().map_or(0, |f| f.len());
    let mut out = Vec::new();
    // Writes into a Vec cannot fail.
    let _ = write_mdd_to(
        &mut out,
        p,
        frames.len(),
        fps,
        frames.iter().map(|f| f.iter().flatten().copied().collect()),
    );
    out
}

/// Bytes of an MDD of `frames` frames of `points` points.
pub fn mdd_size(points: usize, frames: usize) -> u64 {
    8 + 4 * frames as u64 + 12 * frames as u64 * points as u64
}

/// Bytes of a PC2 of `frames` frames of `points` points.
pub fn pc2_size(points: usize, frames: usize) -> u64 {
    32 + 12 * frames as u64 * points as u64
}

/// Streams an MDD to `w`: `frames` items of `3 · points` coordinates each, so a long
/// decode never holds more than one frame.
///
/// # Errors
/// The writer's errors, and [`std::io::ErrorKind::InvalidInput`] for counts beyond MDD's
/// 32-bit fields or a frame of the wrong length.
pub fn write_mdd_to(
    w: &mut impl Write,
    points: usize,
    frames: usize,
    fps: f32,
    data: impl Iterator<Item = Vec<f32>>,
) -> std::io::Result<()> {
    let (p, f) = header_counts(points, frames)?;
    w.write_all(&f.to_be_bytes())?;
    w.write_all(&p.to_be_bytes())?;
    for k in 0..frames {
        w.write_all(&(k as f32 / fps).to_be_bytes())?;
    }
    write_frames(w, points, data, f32::to_be_bytes)
}

/// Streams a PC2 (start frame 0, sample rate 1) to `w`, one frame at a time.
///
/// # Errors
/// As [`write_mdd_to`].
pub fn write_to(
    w: &mut impl Write,
    points: usize,
    frames: usize,
    data: impl Iterator<Item = Vec<f32>>,
) -> std::io::Result<()> {
    let (p, f) = header_counts(points, frames)?;
    w.write_all(b"POINTCACHE2\0")?;
    w.write_all(&1i32.to_le_bytes())?;
    w.write_all(&(p as i32).to_le_bytes())?;
    w.write_all(&0f32.to_le_bytes())?;
    w.write_all(&1f32.to_le_bytes())?;
    w.write_all(&(f as i32).to_le_bytes())?;
    write_frames(w, points, data, f32::to_le_bytes)
}

/// Writes each frame (3 · `points` floats, checked) in the byte order `bytes` gives, one
/// frame buffered at a time.
fn write_frames(
    w: &mut impl Write,
    points: usize,
    data: impl Iterator<Item = Vec<f32>>,
    bytes: fn(f32) -> [u8; 4],
) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(12 * points);
    for fr in data {
        check_frame(&fr, points)?;
        buf.clear();
        buf.extend(fr.iter().flat_map(|&x| bytes(x)));
        w.write_all(&buf)?;
    }
    Ok(())
}

fn header_counts(points: usize, frames: usize) -> std::io::Result<(u32, u32)> {
    let ok = |x: usize| u32::try_from(x).ok().filter(|&v| v <= i32::MAX as u32);
    match (ok(points), ok(frames)) {
        (Some(p), Some(f)) => Ok((p, f)),
        _ => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{points} points × {frames} frames do not fit a cache header"),
        )),
    }
}

fn check_frame(fr: &[f32], points: usize) -> std::io::Result<()> {
    if fr.len() != 3 * points {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "a frame of {} values, {points} points need {}",
                fr.len(),
                3 * points
            ),
        ));
    }
    Ok(())
}

/// Serialises frames as PC2 (start frame 0, sample rate 1).
pub fn write(frames: &[Vec<[f32; 3]>]) -> Vec<u8> {
    let p = frames.first().map_or(0, |f| f.len());
    let mut out = Vec::with_capacity(32 + frames.len() * p * 12);
    // Writes into a Vec cannot fail.
    let _ = write_to(
        &mut out,
        p,
        frames.len(),
        frames.iter().map(|f| f.iter().flatten().copied().collect()),
    );
    out
}

/// The rest mesh conventionally stored beside a cache.
pub fn find_rest(pc2: &Path) -> Option<PathBuf> {
    let stem = pc2.file_stem()?.to_str()?;
    let dir = pc2.parent()?;
    let base = stem.strip_suffix("_frames").unwrap_or(stem);
    [
        format!("{base}_ref.obj"),
        format!("{base}_frame0.obj"),
        format!("{base}.obj"),
    ]
    .into_iter()
    .map(|n| dir.join(n))
    .find(|p| p.is_file())
}
