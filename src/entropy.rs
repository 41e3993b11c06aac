//! The adaptive binary range coder of container 2 (spec/FORMAT.md §1.2): the LZMA range
//! coder (32-bit range, carry propagation through a cached byte) driven by adaptive bits
//! that each keep a fast and a slow probability estimate with a warm-up count, and the
//! adaptive Exp-Golomb binarisation of integers on top of it. Integer arithmetic only, so
//! every conforming decoder reproduces the encoder's bits.
//!
//! This module owns the bit-exact coding; which context a value is coded in is each
//! section's business ([`crate::format`]).

use crate::error::{Error, Result};
use crate::format::FormatErrorKind;

/// Coding precision: the coder multiplies by a probability of `p / 2^15` that the next bit
/// is 0.
const PROB_BITS: u32 = 15;
/// A bit's two estimates hold 4 more bits than the coder uses, so the slow one still moves
/// where it is near 0 or 1 (at 15 bits, a shift of 8 stops 2⁻⁷ short of certainty).
const STATE_BITS: u32 = PROB_BITS + 4;
const STATE_ONE: u32 = 1 << STATE_BITS;
/// The fast and the slow estimate's adaptation shifts once warmed up.
const FAST_SHIFT: u32 = 3;
const SLOW_SHIFT: u32 = 8;
/// The coding probability stays within these (so every coded bit costs at least 0.0014
/// bits, which bounds the symbols a stream of L bytes can hold, spec §1.2).
const PROB_MIN: u32 = 31;
const PROB_MAX: u32 = (1 << PROB_BITS) - 31;
const TOP: u32 = 1 << 24;
/// Largest Exp-Golomb bucket: magnitudes are below 2^52 (spec §1), so `e ≤ 51`.
pub const MAX_BUCKET: usize = 52;

/// One adaptive bit (spec §1.2): a fast and a slow estimate of the probability that the
/// next bit is 0, each ×2¹⁹, and the count of bits coded so far. Both estimates adapt at
/// a rate of 1/2^⌊log₂(count + 2)⌋ until they reach their own limits (1/8 and 1/256), so
/// a fresh context learns as fast as a frequency count (the small files' many contexts
/// are mostly fresh) and a busy one settles on its long-run rate; the coder uses their
/// mean. Measured against one estimate adapted by 1/32 (the coder until 2026-12-18):
/// RobotExpressive at 0.3 % 2,380 → 2,175 bytes, ICT-FaceKit at 0.1 % 81,364 → 79,619,
/// horse-gallop at 0.03 % 214,265 → 210,932.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bit {
    fast: u32,
    slow: u32,
    /// Saturates at 255; from 254 on both shifts are at their limits (⌊log₂ 256⌋ = 8).
    count: u8,
}

impl Default for Bit {
    fn default() -> Self {
        Bit {
            fast: STATE_ONE / 2,
            slow: STATE_ONE / 2,
            count: 0,
        }
    }
}

impl Bit {
    /// The probability ×2¹⁵ the coder uses.
    #[inline(always)]
    fn p(&self) -> u32 {
        ((self.fast + self.slow) >> (STATE_BITS - PROB_BITS + 1)).clamp(PROB_MIN, PROB_MAX)
    }

    #[inline(always)]
    fn update(&mut self, bit: bool) {
        // ⌊log₂(count + 2)⌋ (count ≤ 255, so the sum fits in 9 bits).
        let warm = 31 - (u32::from(self.count) + 2).leading_zeros();
        let (f, s) = (warm.min(FAST_SHIFT), warm.min(SLOW_SHIFT));
        if bit {
            self.fast -= self.fast >> f;
            self.slow -= self.slow >> s;
        } else {
            self.fast += (STATE_ONE - self.fast) >> f;
            self.slow += (STATE_ONE - self.slow) >> s;
        }
        self.count = self.count.saturating_add(1);
    }
}

/// Buckets below this are coded in unary (one adaptive bit each: small magnitudes, the
/// common case after prediction, cost least); larger ones after UNARY continue bits as
/// `e − UNARY` in a [`BUCKET_BITS`]-level bit tree (a fresh model pays 10 bits for any
/// bucket, not one per bucket).
const UNARY: usize = 4;
/// Bits of `e − UNARY`, coded MSB first through a binary tree of adaptive bits.
const BUCKET_BITS: usize = 6;

/// The adaptive model of one integer context: a zero flag, a sign, the Exp-Golomb bucket
/// (unary below 4, then a bit tree) and the leading mantissa bit of each bucket.
#[derive(Debug, Clone)]
pub struct IntModel {
    zero: Bit,
    sign: Bit,
    unary: [Bit; UNARY],
    bucket: [Bit; 1 << BUCKET_BITS],
    lead: [Bit; MAX_BUCKET],
}

impl Default for IntModel {
    fn default() -> Self {
        IntModel {
            zero: Bit::default(),
            sign: Bit::default(),
            unary: [Bit::default(); UNARY],
            bucket: [Bit::default(); 1 << BUCKET_BITS],
            lead: [Bit::default(); MAX_BUCKET],
        }
    }
}

/// A set of integer contexts, created fresh (every probability 1/2) for each stream.
pub fn models(count: usize) -> Vec<IntModel> {
    vec![IntModel::default(); count]
}

/// Range encoder writing into a byte vector.
#[derive(Debug)]
pub struct Encoder {
    low: u64,
    range: u32,
    cache: u8,
    cache_size: u64,
    out: Vec<u8>,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Encoder {
    /// An empty stream.
    pub fn new() -> Self {
        Encoder {
            low: 0,
            range: u32::MAX,
            cache: 0,
            cache_size: 1,
            out: Vec::new(),
        }
    }

    fn shift_low(&mut self) {
        if (self.low as u32) < 0xFF00_0000 || (self.low >> 32) != 0 {
            let carry = (self.low >> 32) as u8;
            let mut temp = self.cache;
            loop {
                self.out.push(temp.wrapping_add(carry));
                temp = 0xFF;
                self.cache_size -= 1;
                if self.cache_size == 0 {
                    break;
                }
            }
            self.cache = ((self.low >> 24) & 0xFF) as u8;
        }
        self.cache_size += 1;
        self.low = (self.low & 0x00FF_FFFF) << 8;
    }

    fn normalize(&mut self) {
        while self.range < TOP {
            self.range <<= 8;
            self.shift_low();
        }
    }

    /// Codes one bit with an adaptive probability.
    pub fn bit(&mut self, p: &mut Bit, bit: bool) {
        let bound = (self.range >> PROB_BITS) * p.p();
        if bit {
            self.low += u64::from(bound);
            self.range -= bound;
        } else {
            self.range = bound;
        }
        p.update(bit);
        self.normalize();
    }

    /// Codes one bit with probability exactly 1/2.
    pub fn direct(&mut self, bit: bool) {
        self.range >>= 1;
        if bit {
            self.low += u64::from(self.range);
        }
        self.normalize();
    }

    /// Codes a signed integer (`|v| < 2^52`) in context `m`.
    pub fn int(&mut self, m: &mut IntModel, v: i64) {
        self.bit(&mut m.zero, v != 0);
        if v == 0 {
            return;
        }
        self.bit(&mut m.sign, v < 0);
        self.magnitude(m, v.unsigned_abs());
    }

    /// Codes an unsigned integer (`u < 2^52`) in context `m` (no sign bit).
    pub fn uint(&mut self, m: &mut IntModel, u: u64) {
        self.bit(&mut m.zero, u != 0);
        if u != 0 {
            self.magnitude(m, u);
        }
    }

    fn magnitude(&mut self, m: &mut IntModel, u: u64) {
        debug_assert!((1..1 << 52).contains(&u));
        let e = 63 - u.leading_zeros() as usize;
        for i in 0..UNARY {
            self.bit(&mut m.unary[i], e > i);
            if e == i {
                break;
            }
        }
        if e >= UNARY {
            let mut node = 1;
            for i in (0..BUCKET_BITS).rev() {
                let b = ((e - UNARY) >> i) & 1 == 1;
                self.bit(&mut m.bucket[node], b);
                node = 2 * node + usize::from(b);
            }
        }
        if e > 0 {
            self.bit(&mut m.lead[e], (u >> (e - 1)) & 1 == 1);
            for i in (0..e - 1).rev() {
                self.direct((u >> i) & 1 == 1);
            }
        }
    }

    /// Flushes the coder and returns the stream.
    pub fn finish(mut self) -> Vec<u8> {
        for _ in 0..5 {
            self.shift_low();
        }
        self.out
    }
}

/// Range decoder over a byte slice; reading past its end is an error.
#[derive(Debug)]
pub struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    range: u32,
    code: u32,
    /// Absolute offset of `data[0]` in the file, for error messages.
    base: u64,
    /// The stream was read past its end (see `normalize`).
    short: bool,
}

impl<'a> Decoder<'a> {
    /// Starts decoding `data`, which begins at absolute file offset `base`.
    ///
    /// # Errors
    /// A stream shorter than 5 bytes, or whose first byte is not 0.
    pub fn new(data: &'a [u8], base: u64) -> Result<Self> {
        if data.len() < 5 {
            return Err(Error::format(
                base,
                FormatErrorKind::RangeCoder,
                "range-coded stream shorter than its 5-byte start",
            ));
        }
        if data[0] != 0 {
            return Err(Error::format(
                base,
                FormatErrorKind::RangeCoder,
                "range-coded stream must start with 0",
            ));
        }
        let code = u32::from_be_bytes([data[1], data[2], data[3], data[4]]);
        Ok(Decoder {
            data,
            pos: 5,
            range: u32::MAX,
            code,
            base,
            short: false,
        })
    }

    /// Past the end the stream reads as zero bytes and `short` is set: the check is made
    /// once per integer instead of once per bit (the residual's millions of bits decode
    /// about a third faster), with the same error at the same offset.
    #[inline(always)]
    fn normalize(&mut self) {
        while self.range < TOP {
            let b = match self.data.get(self.pos) {
                Some(&b) => {
                    self.pos += 1;
                    b
                }
                None => {
                    self.short = true;
                    0
                }
            };
            self.range <<= 8;
            self.code = (self.code << 8) | u32::from(b);
        }
    }

    fn checked<T>(&self, v: T) -> Result<T> {
        if self.short {
            return Err(Error::format(
                self.base + self.pos as u64,
                FormatErrorKind::RangeCoder,
                "range-coded stream ends early",
            ));
        }
        Ok(v)
    }

    #[inline(always)]
    fn raw_bit(&mut self, p: &mut Bit) -> bool {
        let bound = (self.range >> PROB_BITS) * p.p();
        let bit = if self.code < bound {
            self.range = bound;
            false
        } else {
            self.code -= bound;
            self.range -= bound;
            true
        };
        p.update(bit);
        self.normalize();
        bit
    }

    #[inline(always)]
    fn raw_direct(&mut self) -> bool {
        self.range >>= 1;
        let bit = self.code >= self.range;
        if bit {
            self.code -= self.range;
        }
        self.normalize();
        bit
    }

    /// Decodes one bit with an adaptive probability.
    ///
    /// # Errors
    /// The stream ends early.
    pub fn bit(&mut self, p: &mut Bit) -> Result<bool> {
        let b = self.raw_bit(p);
        self.checked(b)
    }

    /// Decodes one bit of probability 1/2.
    ///
    /// # Errors
    /// The stream ends early.
    pub fn direct(&mut self) -> Result<bool> {
        let b = self.raw_direct();
        self.checked(b)
    }

    /// Decodes a signed integer coded by [`Encoder::int`].
    ///
    /// # Errors
    /// The stream ends early, or the magnitude is 2^52 or more.
    #[inline]
    pub fn int(&mut self, m: &mut IntModel) -> Result<i64> {
        if !self.raw_bit(&mut m.zero) {
            return self.checked(0);
        }
        let neg = self.raw_bit(&mut m.sign);
        let u = self.magnitude(m)? as i64;
        self.checked(if neg { -u } else { u })
    }

    /// Decodes an unsigned integer coded by [`Encoder::uint`].
    ///
    /// # Errors
    /// As [`Decoder::int`].
    #[inline]
    pub fn uint(&mut self, m: &mut IntModel) -> Result<u64> {
        if !self.raw_bit(&mut m.zero) {
            return self.checked(0);
        }
        let u = self.magnitude(m)?;
        self.checked(u)
    }

    fn magnitude(&mut self, m: &mut IntModel) -> Result<u64> {
        let mut e = 0;
        while e < UNARY && self.raw_bit(&mut m.unary[e]) {
            e += 1;
        }
        if e == UNARY {
            let mut node = 1;
            for _ in 0..BUCKET_BITS {
                node = 2 * node + usize::from(self.raw_bit(&mut m.bucket[node]));
            }
            e = UNARY + node - (1 << BUCKET_BITS);
        }
        if e >= MAX_BUCKET {
            // A stream that ran out reads zeros, which never form this bucket by
            // themselves; report the shortage first if that is what happened.
            self.checked(())?;
            return Err(Error::format(
                self.base + self.pos as u64,
                FormatErrorKind::IntegerRange,
                "range-coded integer of 2^52 or more",
            ));
        }
        let mut u = 1u64;
        if e > 0 {
            u = (u << 1) | u64::from(self.raw_bit(&mut m.lead[e]));
            for _ in 0..e - 1 {
                u = (u << 1) | u64::from(self.raw_direct());
            }
        }
        Ok(u)
    }

    /// Absolute file offset of the next byte to read (for error messages).
    pub fn position(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// Bytes consumed so far.
    pub fn consumed(&self) -> usize {
        self.pos
    }

    /// Checks the stream was consumed exactly (a conforming encoder's flush is read to its
    /// last byte by the last symbol's normalisation).
    ///
    /// # Errors
    /// Bytes left over.
    pub fn end(&self) -> Result<()> {
        self.checked(())?;
        if self.pos != self.data.len() {
            return Err(Error::format(
                self.base + self.pos as u64,
                FormatErrorKind::RangeCoder,
                format!(
                    "{} bytes after the end of the range-coded stream",
                    self.data.len() - self.pos
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_of_mixed_symbols() {
        let vals: Vec<i64> = (0..5000i64)
            .map(|i| match i % 7 {
                0 => 0,
                1 => (i * 7919) % 1000 - 500,
                2 => -(1i64 << 51) + i,
                3 => (1i64 << 51) - 1 - i,
                4 => 1,
                5 => -1,
                _ => (i * i) % 97,
            })
            .collect();
        let mut enc = Encoder::new();
        let mut m = models(3);
        for (i, &v) in vals.iter().enumerate() {
            enc.int(&mut m[i % 3], v);
            enc.uint(&mut m[(i + 1) % 3], v.unsigned_abs());
            enc.direct(i % 5 == 0);
        }
        let bytes = enc.finish();
        let mut dec = Decoder::new(&bytes, 0).unwrap();
        let mut m = models(3);
        for (i, &v) in vals.iter().enumerate() {
            assert_eq!(dec.int(&mut m[i % 3]).unwrap(), v, "value {i}");
            assert_eq!(dec.uint(&mut m[(i + 1) % 3]).unwrap(), v.unsigned_abs());
            assert_eq!(dec.direct().unwrap(), i % 5 == 0);
        }
        dec.end().unwrap();
        // Every truncation is an error or decodes differently, never a panic.
        for k in 0..bytes.len().min(64) {
            if let Ok(mut d) = Decoder::new(&bytes[..k], 0) {
                let mut m = models(3);
                let mut ok = true;
                for (i, _) in vals.iter().enumerate() {
                    if d.int(&mut m[i % 3]).is_err() {
                        ok = false;
                        break;
                    }
                }
                assert!(!ok || d.end().is_err());
            }
        }
    }

    #[test]
    fn skewed_bits_cost_their_entropy() {
        // 10,000 bits with P(1) = 1/16: entropy 0.337 bits each, 421 bytes. The slow
        // estimate must bring the coder within a few percent (and far below 1 bit a symbol).
        let mut enc = Encoder::new();
        let mut p = Bit::default();
        let mut x = 12345u32;
        let mut ones = 0;
        for _ in 0..10_000 {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let b = (x >> 16).is_multiple_of(16);
            ones += usize::from(b);
            enc.bit(&mut p, b);
        }
        let q = ones as f64 / 10_000.0;
        let h = -(q * q.log2() + (1.0 - q) * (1.0 - q).log2()) * 10_000.0 / 8.0;
        let n = enc.finish().len() as f64;
        assert!(n < h * 1.03 + 8.0, "{n} bytes vs entropy {h:.0}");
    }

    #[test]
    fn a_fresh_bit_learns_like_a_count_and_a_settled_one_stays_in_range() {
        // One 0 from fresh moves both estimates half way (shift ⌊log₂ 2⌋ = 1): 3/4.
        let mut p = Bit::default();
        p.update(false);
        assert_eq!((p.fast, p.slow, p.count), (393_216, 393_216, 1));
        assert_eq!(p.p(), 24_576);
        // 40 zeros from fresh cost what a frequency count pays (about ½·log₂ 40 + 1 =
        // 3.7 bits), not the ~18 bits of an estimate adapted by 1/32 from the start.
        let mut p = Bit::default();
        let mut bits = 0.0;
        for _ in 0..40 {
            bits -= (f64::from(p.p()) / f64::from(1u32 << PROB_BITS)).log2();
            p.update(false);
        }
        assert!(bits < 5.0, "{bits} bits for 40 zeros");
        // Long runs reach the clamp and never leave the state's range.
        for bit in [false, true] {
            let mut p = Bit::default();
            for _ in 0..5_000 {
                p.update(bit);
                assert!((1..STATE_ONE).contains(&p.fast) && (1..STATE_ONE).contains(&p.slow));
            }
            assert_eq!(p.p(), if bit { PROB_MIN } else { PROB_MAX });
            assert_eq!(p.count, u8::MAX);
        }
    }

    #[test]
    fn hostile_streams_never_panic() {
        for seed in 0..200u32 {
            let mut x = seed.wrapping_mul(2_654_435_761);
            let data: Vec<u8> = std::iter::once(0)
                .chain((0..40).map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                }))
                .collect();
            let mut d = Decoder::new(&data, 0).unwrap();
            let mut m = models(1);
            for _ in 0..200 {
                if d.int(&mut m[0]).is_err() {
                    break;
                }
            }
        }
    }
}
