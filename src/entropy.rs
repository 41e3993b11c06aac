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

/// One adaptive bit of an [`IntModel`], named so that mixed coding can take the same bit
/// of several models.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Zero,
    Sign,
    Unary(usize),
    Bucket(usize),
    Lead(usize),
}

impl Slot {
    /// The mixer's weight vector for this bit (spec §1.2: zero 0, sign 1, unary 2 … 5,
    /// bucket tree 6, leading mantissa bit 7).
    #[inline(always)]
    fn role(self) -> usize {
        match self {
            Slot::Zero => 0,
            Slot::Sign => 1,
            Slot::Unary(i) => 2 + i,
            Slot::Bucket(_) => 6,
            Slot::Lead(_) => 7,
        }
    }
}

impl IntModel {
    #[inline(always)]
    fn slot(&mut self, s: Slot) -> &mut Bit {
        match s {
            Slot::Zero => &mut self.zero,
            Slot::Sign => &mut self.sign,
            Slot::Unary(i) => &mut self.unary[i],
            Slot::Bucket(i) => &mut self.bucket[i],
            Slot::Lead(i) => &mut self.lead[i],
        }
    }
}

/// Weight vectors of mixed coding ([`Encoder::int_mixed`]): one per bit role, with 16
/// fractional bits. Each starts at 1/N per model, so a fresh mixer averages the models'
/// stretched probabilities.
#[derive(Debug, Clone)]
pub struct Weights<const N: usize>([[i32; N]; ROLES]);

impl<const N: usize> Default for Weights<N> {
    fn default() -> Self {
        Weights([[(65536 / N) as i32; N]; ROLES])
    }
}

/// Bit roles of mixed coding, each with its own weights.
const ROLES: usize = 8;
/// Weights learn by `s · err / 2^13` a bit.
const MIX_SHIFT: u32 = 13;
/// Weights stay within ±16 (so the dot product of three fits easily in i64 and no
/// stream can drive them to overflow).
const WEIGHT_LIMIT: i32 = 1 << 20;

/// squash(d) = 4096 / (1 + e^(−d/256)), from 33 points 128 apart and linear interpolation
/// between them (lpaq1's table): integer only, so every decoder computes the same value.
/// Defined for |d| ≤ 2047, where it runs from 1 to 4094.
const fn squash(d: i32) -> i32 {
    const T: [i32; 33] = [
        1, 2, 3, 6, 10, 16, 27, 45, 73, 120, 194, 310, 488, 747, 1101, 1546, 2047, 2549, 2994,
        3348, 3607, 3785, 3901, 3975, 4022, 4050, 4068, 4079, 4085, 4089, 4092, 4093, 4094,
    ];
    let w = d & 127;
    let i = ((d >> 7) + 16) as usize;
    (T[i] * (128 - w) + T[i + 1] * w + 64) >> 7
}

/// stretch(p), p < 4096: the least d in −2047 … 2047 with squash(d) ≥ p, or 2047 if none
/// (the inverse of [`squash`] on its range).
const STRETCH: [i16; 4096] = {
    let mut t = [2047i16; 4096];
    let mut next = 0usize;
    let mut d = -2047i32;
    while d <= 2047 {
        let v = squash(d) as usize;
        while next <= v {
            t[next] = d as i16;
            next += 1;
        }
        d += 1;
    }
    t
};

/// [`squash`] of every d in −2047 … 2047 (index d + 2047): one load instead of two loads and
/// an interpolation on the mixer's serial path.
const SQUASHED: [i16; 4095] = {
    let mut t = [0i16; 4095];
    let mut i = 0;
    while i < 4095 {
        t[i] = squash(i as i32 - 2047) as i16;
        i += 1;
    }
    t
};

/// The mixed probability ×2¹² that the next bit is 0, and each model's stretched input.
#[inline(always)]
fn mix<const N: usize>(ms: &mut [&mut IntModel; N], w: &[i32; N], slot: Slot) -> (i32, [i32; N]) {
    let mut s = [0i32; N];
    let mut dot = 0i64;
    for j in 0..N {
        s[j] = i32::from(STRETCH[(ms[j].slot(slot).p() >> 3) as usize]);
        dot += i64::from(w[j]) * i64::from(s[j]);
    }
    let d = (dot >> 16).clamp(-2047, 2047) as i32;
    (i32::from(SQUASHED[(d + 2047) as usize]), s)
}

/// After coding `bit` at mixed probability `p`: the weights move along the gradient of
/// the bit's cost, and every model's bit adapts as it would alone.
#[inline(always)]
fn learn<const N: usize>(
    ms: &mut [&mut IntModel; N],
    w: &mut [i32; N],
    slot: Slot,
    (p, s): (i32, [i32; N]),
    bit: bool,
) {
    let err = if bit { 0 } else { 4096 } - p;
    for j in 0..N {
        w[j] = (w[j] + ((s[j] * err + (1 << (MIX_SHIFT - 1))) >> MIX_SHIFT))
            .clamp(-WEIGHT_LIMIT, WEIGHT_LIMIT);
        ms[j].slot(slot).update(bit);
    }
}

/// The coding probability ×2¹⁵ of a mixed probability ×2¹².
#[inline(always)]
fn coding(p: i32) -> u32 {
    ((p as u32) << 3).clamp(PROB_MIN, PROB_MAX)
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
        self.split(p.p(), bit);
        p.update(bit);
        self.normalize();
    }

    /// Narrows the range to `bit` at coding probability `p` (×2¹⁵ that it is 0).
    #[inline(always)]
    fn split(&mut self, p: u32, bit: bool) {
        let bound = (self.range >> PROB_BITS) * p;
        if bit {
            self.low += u64::from(bound);
            self.range -= bound;
        } else {
            self.range = bound;
        }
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
        self.binarise(u, |e, slot, b| e.bit(m.slot(slot), b));
    }

    /// Codes magnitude `u` (1 ≤ u < 2^52, spec §1.2): its bucket in unary, then (from 4) in
    /// the bit tree, then the mantissa, every adaptive bit through `bit`, the rest direct.
    #[inline(always)]
    fn binarise(&mut self, u: u64, mut bit: impl FnMut(&mut Self, Slot, bool)) {
        debug_assert!((1..1 << 52).contains(&u));
        let e = 63 - u.leading_zeros() as usize;
        for i in 0..UNARY {
            bit(self, Slot::Unary(i), e > i);
            if e == i {
                break;
            }
        }
        if e >= UNARY {
            let mut node = 1;
            for i in (0..BUCKET_BITS).rev() {
                let b = ((e - UNARY) >> i) & 1 == 1;
                bit(self, Slot::Bucket(node), b);
                node = 2 * node + usize::from(b);
            }
        }
        if e > 0 {
            bit(self, Slot::Lead(e), (u >> (e - 1)) & 1 == 1);
            for i in (0..e - 1).rev() {
                self.direct((u >> i) & 1 == 1);
            }
        }
    }

    fn mixed_bit<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
        slot: Slot,
        bit: bool,
    ) {
        let w = &mut w.0[slot.role()];
        let m = mix(ms, w, slot);
        self.split(coding(m.0), bit);
        learn(ms, w, slot, m, bit);
        self.normalize();
    }

    /// Codes a signed integer (`|v| < 2^52`) in N models at once (spec §1.2, mixed
    /// integers): each adaptive bit is coded at the logistic mix of the N models' own
    /// probabilities for it, with weights `w` learnt as the stream goes, and every model
    /// adapts. Mixing a detailed context with coarser ones codes a value at whichever
    /// predicts it better where it is coded (1.5–3 % off `PARM` and `RESI`).
    pub fn int_mixed<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
        v: i64,
    ) {
        debug_assert!(v.unsigned_abs() < 1 << 52);
        self.mixed_bit(ms, w, Slot::Zero, v != 0);
        if v == 0 {
            return;
        }
        self.mixed_bit(ms, w, Slot::Sign, v < 0);
        self.mixed_magnitude(ms, w, v.unsigned_abs());
    }

    /// Codes an unsigned integer (`u < 2^52`) in N models at once: [`Encoder::int_mixed`]
    /// without the sign bit.
    pub fn uint_mixed<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
        u: u64,
    ) {
        debug_assert!(u < 1 << 52);
        self.mixed_bit(ms, w, Slot::Zero, u != 0);
        if u != 0 {
            self.mixed_magnitude(ms, w, u);
        }
    }

    fn mixed_magnitude<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
        u: u64,
    ) {
        self.binarise(u, |e, slot, b| e.mixed_bit(ms, w, slot, b));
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

    /// The bit at coding probability `p` (×2¹⁵ that it is 0), before normalising.
    #[inline(always)]
    fn decide(&mut self, p: u32) -> bool {
        let bound = (self.range >> PROB_BITS) * p;
        if self.code < bound {
            self.range = bound;
            false
        } else {
            self.code -= bound;
            self.range -= bound;
            true
        }
    }

    #[inline(always)]
    fn raw_bit(&mut self, p: &mut Bit) -> bool {
        let bit = self.decide(p.p());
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
        self.unbinarise(|d, slot| d.raw_bit(m.slot(slot)))
    }

    /// Decodes a magnitude coded by [`Encoder`]'s binarisation, every adaptive bit through
    /// `bit`.
    #[inline(always)]
    fn unbinarise(&mut self, mut bit: impl FnMut(&mut Self, Slot) -> bool) -> Result<u64> {
        let mut e = 0;
        while e < UNARY && bit(self, Slot::Unary(e)) {
            e += 1;
        }
        if e == UNARY {
            let mut node = 1;
            for _ in 0..BUCKET_BITS {
                node = 2 * node + usize::from(bit(self, Slot::Bucket(node)));
            }
            e = UNARY + node - (1 << BUCKET_BITS);
        }
        self.mantissa(e, |d| bit(d, Slot::Lead(e)))
    }

    /// The magnitude of bucket `e`: its leading mantissa bit from `lead`, the rest direct.
    #[inline(always)]
    fn mantissa(&mut self, e: usize, lead: impl FnOnce(&mut Self) -> bool) -> Result<u64> {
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
            u = (u << 1) | u64::from(lead(self));
            for _ in 0..e - 1 {
                u = (u << 1) | u64::from(self.raw_direct());
            }
        }
        Ok(u)
    }

    #[inline(always)]
    fn mixed_bit<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
        slot: Slot,
    ) -> bool {
        let w = &mut w.0[slot.role()];
        let m = mix(ms, w, slot);
        let bit = self.decide(coding(m.0));
        learn(ms, w, slot, m, bit);
        self.normalize();
        bit
    }

    /// Decodes a signed integer coded by [`Encoder::int_mixed`].
    ///
    /// # Errors
    /// The stream ends early, or the magnitude is 2^52 or more.
    pub fn int_mixed<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
    ) -> Result<i64> {
        if !self.mixed_bit(ms, w, Slot::Zero) {
            return self.checked(0);
        }
        let neg = self.mixed_bit(ms, w, Slot::Sign);
        let u = self.mixed_magnitude(ms, w)? as i64;
        self.checked(if neg { -u } else { u })
    }

    /// Decodes an unsigned integer coded by [`Encoder::uint_mixed`].
    ///
    /// # Errors
    /// As [`Decoder::int_mixed`].
    pub fn uint_mixed<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
    ) -> Result<u64> {
        if !self.mixed_bit(ms, w, Slot::Zero) {
            return self.checked(0);
        }
        let u = self.mixed_magnitude(ms, w)?;
        self.checked(u)
    }

    fn mixed_magnitude<const N: usize>(
        &mut self,
        ms: &mut [&mut IntModel; N],
        w: &mut Weights<N>,
    ) -> Result<u64> {
        self.unbinarise(|d, slot| d.mixed_bit(ms, w, slot))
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

    /// Zeros, ±1, small and mid-sized values of both signs, and magnitudes up to the
    /// format's 2⁵² − 1.
    fn values(count: i64) -> Vec<i64> {
        (0..count)
            .map(|i| match i % 7 {
                0 => 0,
                1 => (i * 7919) % 2001 - 1000,
                2 => -(1i64 << 51) + i,
                3 => (1i64 << 52) - 1 - i,
                4 => 1,
                5 => -1,
                _ => (i * i) % 97,
            })
            .collect()
    }

    #[test]
    fn round_trip_of_mixed_symbols() {
        let vals = values(5000);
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

    /// A stream that starts as the coder requires (a 0 byte), then `len` xorshift bytes.
    fn noise(mut x: u32, len: usize) -> Vec<u8> {
        std::iter::once(0)
            .chain((0..len).map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            }))
            .collect()
    }

    #[test]
    fn hostile_streams_never_panic() {
        for seed in 0..200u32 {
            let data = noise(seed.wrapping_mul(2_654_435_761), 40);
            let mut d = Decoder::new(&data, 0).unwrap();
            let mut m = models(1);
            for _ in 0..200 {
                if d.int(&mut m[0]).is_err() {
                    break;
                }
            }
        }
    }
    #[test]
    fn squash_follows_the_logistic_and_stretch_inverts_it() {
        // The closed form 4096 / (1 + e^(−d/256)): the 33-point table with linear
        // interpolation stays within 14/4096 of it everywhere, and within 11/256 of d in
        // the logit domain while |d| ≤ 1024 (beyond, the table's integers are the limit).
        for d in -2047..=2047 {
            let exact = 4096.0 / (1.0 + (-f64::from(d) / 256.0).exp());
            let got = f64::from(squash(d));
            assert!((got - exact).abs() <= 14.0, "{d}: {got} against {exact}");
            if d.abs() <= 1024 {
                let logit = 256.0 * (got / (4096.0 - got)).ln();
                assert!((logit - f64::from(d)).abs() <= 11.0, "{d}: logit {logit}");
            }
            if d > -2047 {
                assert!(squash(d) >= squash(d - 1), "monotone at {d}");
            }
            // stretch is the least d reaching squash(d): stretch(squash(d)) ≤ d, and it
            // maps back onto the same probability.
            let back = i32::from(STRETCH[squash(d) as usize]);
            assert!(back <= d && squash(back) == squash(d), "{d}");
            // The mixer's table is the interpolation, value for value.
            assert_eq!(i32::from(SQUASHED[(d + 2047) as usize]), squash(d), "{d}");
        }
        assert_eq!((squash(-2047), squash(0), squash(2047)), (1, 2047, 4094));
        assert_eq!((STRETCH[0], STRETCH[4095]), (-2047, 2047));
        // Symmetric to a step: a probability and its complement stretch to opposite values.
        for p in 1..4095 {
            let (a, b) = (i32::from(STRETCH[p]), i32::from(STRETCH[4095 - p]));
            assert!((a + b).abs() <= 128, "{p}: {a} {b}");
        }
    }

    #[test]
    fn mixed_integers_signed_and_unsigned_round_trip_in_one_two_and_three_models() {
        let vals = values(4000);
        fn run<const N: usize>(vals: &[i64]) {
            let ctx = |i: usize, j: usize| (i * (j + 1)) % 5;
            let mut enc = Encoder::new();
            let mut mo: Vec<Vec<IntModel>> = (0..N).map(|_| models(5)).collect();
            let mut w = Weights::<N>::default();
            for (i, &v) in vals.iter().enumerate() {
                let mut it = mo.iter_mut().enumerate();
                let ms: [&mut IntModel; N] = std::array::from_fn(|_| {
                    let (j, m) = it.next().unwrap();
                    &mut m[ctx(i, j)]
                });
                let mut ms = ms;
                enc.int_mixed(&mut ms, &mut w, v);
                enc.uint_mixed(&mut ms, &mut w, v.unsigned_abs());
                enc.direct(i % 7 == 0);
            }
            let bytes = enc.finish();
            let mut dec = Decoder::new(&bytes, 0).unwrap();
            let mut mo: Vec<Vec<IntModel>> = (0..N).map(|_| models(5)).collect();
            let mut w = Weights::<N>::default();
            for (i, &v) in vals.iter().enumerate() {
                let mut it = mo.iter_mut().enumerate();
                let mut ms: [&mut IntModel; N] = std::array::from_fn(|_| {
                    let (j, m) = it.next().unwrap();
                    &mut m[ctx(i, j)]
                });
                assert_eq!(
                    dec.int_mixed(&mut ms, &mut w).unwrap(),
                    v,
                    "N = {N}, value {i}"
                );
                assert_eq!(dec.uint_mixed(&mut ms, &mut w).unwrap(), v.unsigned_abs());
                assert_eq!(dec.direct().unwrap(), i % 7 == 0);
            }
            dec.end().unwrap();
        }
        run::<1>(&vals);
        run::<2>(&vals);
        run::<3>(&vals);
    }

    #[test]
    fn the_mixer_learns_to_trust_the_model_that_predicts() {
        // Zeros and ones whose probability depends on a hidden state s (P(1) = 1/32 or
        // 1/2): one model sees s, the other codes everything in one context. The mix must
        // cost about what the informed model alone costs, and clearly less than the blind
        // one.
        let mut x = 99u32;
        let data: Vec<(usize, i64)> = (0..20_000)
            .map(|i| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                let s = (i / 50) % 2;
                let one = if s == 0 {
                    (x >> 16).is_multiple_of(32)
                } else {
                    (x >> 16).is_multiple_of(2)
                };
                (s, i64::from(one))
            })
            .collect();
        let alone = |informed: bool| {
            let mut enc = Encoder::new();
            let mut m = models(2);
            for &(s, v) in &data {
                enc.int(&mut m[if informed { s } else { 0 }], v);
            }
            enc.finish().len()
        };
        let mut enc = Encoder::new();
        let (mut a, mut b) = (models(2), models(1));
        let mut w = Weights::<2>::default();
        for &(s, v) in &data {
            enc.int_mixed(&mut [&mut b[0], &mut a[s]], &mut w, v);
        }
        let mixed = enc.finish().len();
        let (good, blind) = (alone(true), alone(false));
        assert!(
            mixed as f64 <= good as f64 * 1.03,
            "mixed {mixed}, informed {good}"
        );
        assert!(
            (mixed as f64) < blind as f64 * 0.9,
            "mixed {mixed}, blind {blind}"
        );
        // The informed model's weight grew past the blind one's.
        assert!(w.0[0][1] > w.0[0][0], "{:?}", w.0[0]);
    }

    #[test]
    fn hostile_streams_never_panic_in_mixed_integers() {
        for seed in 0..200u32 {
            let data = noise(seed.wrapping_mul(2_654_435_761) | 1, 60);
            let mut d = Decoder::new(&data, 0).unwrap();
            let (mut a, mut b, mut c) = (models(1), models(1), models(1));
            let mut w = Weights::<3>::default();
            for _ in 0..300 {
                match d.int_mixed(&mut [&mut a[0], &mut b[0], &mut c[0]], &mut w) {
                    Ok(v) => assert!(v.unsigned_abs() < 1 << 52),
                    Err(_) => break,
                }
                for row in &w.0 {
                    assert!(row.iter().all(|x| x.abs() <= WEIGHT_LIMIT));
                }
            }
        }
    }
}
