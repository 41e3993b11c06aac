//! Scalar quantisation and the integer coding shared by every section: uniform quantisers
//! with a stored step (|x − x̂| ≤ step/2 for |x/step| < 2^52), zigzag signed integers, LEB128
//! varints, and a bounds-checked reader that names the byte offset of any error.

use crate::error::{Error, Result};
use crate::format::FormatErrorKind;

/// Quantises `x` to the integer nearest `x / step` (ties away from zero).
///
/// Bound: `|x − dequantize(quantize(x, s), s)| ≤ s/2 + 2ε|x|` (ε the f64 epsilon, the rounding
/// of the product) whenever `|x/s| < 2^50`; readers reject stored integers of magnitude
/// `≥ 2^52`, and values beyond ±(2^63 − 1) saturate (the encoder's steps keep `|x/s|` far
/// below either).
pub fn quantize(x: f64, step: f64) -> i64 {
    (x / step).round() as i64
}

/// The inverse of [`quantize`]: `q · step`.
pub fn dequantize(q: i64, step: f64) -> f64 {
    q as f64 * step
}

/// Stored control-point parameters (column c's point k, axis a at `q[(c·m + k)·3 + a]`, the
/// PARM layout) dequantised as axis columns: m × 3·cols, column-major, column `3c + a` holding
/// axis a of column c. What the solver's right-hand sides and the blocked `B · P` take.
pub fn parameter_columns(q: &[i64], step: f64, m: usize, cols: usize) -> Vec<f64> {
    let mut p = vec![0.0f64; 3 * cols * m];
    for c in 0..cols {
        for k in 0..m {
            for a in 0..3 {
                p[(3 * c + a) * m + k] = dequantize(q[(c * m + k) * 3 + a], step);
            }
        }
    }
    p
}

/// Maps signed to unsigned so small magnitudes get small codes: 0, −1, 1, −2 → 0, 1, 2, 3.
pub fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

/// Inverse of [`zigzag`].
pub fn unzigzag(u: u64) -> i64 {
    ((u >> 1) as i64) ^ -((u & 1) as i64)
}

/// Appends `v` as an unsigned LEB128 varint (7 bits per byte, low first).
pub fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Appends a signed value as zigzag + varint.
pub fn put_svarint(out: &mut Vec<u8>, v: i64) {
    put_varint(out, zigzag(v));
}

/// A cursor over untrusted bytes: every read checks the remaining length and errors with
/// the absolute byte offset (`base` + position) and what was being read.
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    base: u64,
    what: &'static str,
}

impl<'a> Reader<'a> {
    /// A reader over `data`, whose first byte is at absolute offset `base` (for messages);
    /// `what` names the section.
    pub fn new(data: &'a [u8], base: u64, what: &'static str) -> Reader<'a> {
        Reader {
            data,
            pos: 0,
            base,
            what,
        }
    }

    /// Absolute offset of the next byte.
    pub fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// An [`FormatErrorKind::InvalidValue`] error at the current offset: a field outside
    /// its allowed values.
    pub fn error(&self, msg: impl std::fmt::Display) -> Error {
        self.fail(FormatErrorKind::InvalidValue, msg)
    }

    /// An error of `kind` at the current offset, naming the section.
    pub fn fail(&self, kind: FormatErrorKind, msg: impl std::fmt::Display) -> Error {
        Error::format(self.offset(), kind, format!("{}: {msg}", self.what))
    }

    /// The next `n` bytes.
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.remaining() < n {
            return Err(self.fail(
                FormatErrorKind::Truncated,
                format!("needs {n} more bytes, {} remain", self.remaining()),
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.bytes(1)?[0])
    }
    /// Little-endian u16.
    pub fn u16(&mut self) -> Result<u16> {
        let b = self.bytes(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    /// Little-endian u32.
    pub fn u32(&mut self) -> Result<u32> {
        let b = self.bytes(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    /// Little-endian u64.
    pub fn u64(&mut self) -> Result<u64> {
        let b = self.bytes(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    /// Little-endian IEEE binary64; NaN and infinities are rejected.
    pub fn f64(&mut self) -> Result<f64> {
        let at = self.offset();
        let v = f64::from_bits(self.u64()?);
        if !v.is_finite() {
            return Err(Error::format(
                at,
                FormatErrorKind::NotFinite,
                format!("{}: value is not finite", self.what),
            ));
        }
        Ok(v)
    }
    /// Little-endian IEEE binary32; NaN and infinities are rejected.
    pub fn f32(&mut self) -> Result<f32> {
        let at = self.offset();
        let v = f32::from_bits(self.u32()?);
        if !v.is_finite() {
            return Err(Error::format(
                at,
                FormatErrorKind::NotFinite,
                format!("{}: value is not finite", self.what),
            ));
        }
        Ok(v)
    }
    /// Unsigned LEB128 varint of at most 10 bytes.
    pub fn varint(&mut self) -> Result<u64> {
        let mut v = 0u64;
        for i in 0..10 {
            let b = self.u8()?;
            if i == 9 && b > 1 {
                return Err(self.fail(FormatErrorKind::Varint, "varint overflows 64 bits"));
            }
            v |= ((b & 0x7f) as u64) << (7 * i);
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(self.fail(FormatErrorKind::Varint, "varint longer than 10 bytes"))
    }
    /// Zigzag varint.
    pub fn svarint(&mut self) -> Result<i64> {
        Ok(unzigzag(self.varint()?))
    }
    /// Fails unless every byte was consumed.
    pub fn finish(&self) -> Result<()> {
        if self.remaining() != 0 {
            return Err(self.fail(
                FormatErrorKind::UnconsumedBytes,
                format!("{} unexpected trailing bytes", self.remaining()),
            ));
        }
        Ok(())
    }
}
