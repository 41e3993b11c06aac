//! `TRAK` (spec/FORMAT.md §4.7): key times (uniform, explicit or on a grid with gaps) and,
//! in expressions mode, the weight tracks.

use super::resi::bucket;
use super::{FileModel, Mode, Quantised, Times, bitlen, check_symbols, read_list, sec, write_list};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut o = Vec::new();
    let mut gaps = None;
    match &model.times {
        Times::Uniform { start, step } => {
            o.push(0);
            o.extend_from_slice(&start.to_le_bytes());
            o.extend_from_slice(&step.to_le_bytes());
        }
        Times::Explicit(t) => {
            o.push(1);
            for x in t {
                o.extend_from_slice(&x.to_le_bytes());
            }
        }
        Times::Grid { start, step, k } => {
            // The gaps as they are (kind 2) or relative to the previous gap (kind 3),
            // whichever codes smaller: the gaps have their own model, so coding them alone
            // ranks the two as the whole stream would.
            let kind = GRID_KINDS
                .into_iter()
                .min_by_key(|&kind| {
                    let mut enc = entropy::Encoder::new();
                    code_gaps(&mut enc, &mut entropy::models(1)[0], k, kind);
                    enc.finish().len()
                })
                .expect("two grid kinds");
            o.push(kind);
            o.extend_from_slice(&start.to_le_bytes());
            o.extend_from_slice(&step.to_le_bytes());
            gaps = Some((k, kind));
        }
    }
    if let Some(w) = &model.weights {
        o.extend_from_slice(&w.step.to_le_bytes());
    }
    if gaps.is_some() || model.weights.is_some() {
        let k = model.target_count as usize;
        // Every weight predictor (the previous key for captured tracks; extrapolation of
        // order 1 to 3 for authored curves, which baked splines make piecewise cubic) and
        // every context scheme, the smallest stream kept (a partner list in front of its
        // stream, so that its bytes count in the comparison).
        // Each predictor's values less their prediction, d, which every scheme codes.
        let ds: Vec<Vec<i64>> = match &model.weights {
            Some(w) => (0..WEIGHT_PREDICTORS)
                .map(|pred| {
                    (0..w.q.len())
                        .map(|i| w.q[i] - weight_prediction(&w.q, i, k, pred))
                        .collect()
                })
                .collect(),
            None => Vec::new(),
        };
        let stream = |pred: u8, scheme: u8| {
            let mut out = Vec::new();
            let mut enc = entropy::Encoder::new();
            let mut mo = entropy::models(k + 1);
            if let Some((g, kind)) = gaps {
                code_gaps(&mut enc, &mut mo[k], g, kind);
            }
            if let Some(d) = ds.get(usize::from(pred)) {
                let partner = if scheme == PARTNERS {
                    let partner = weight_partners(d, k);
                    let entries: Vec<(usize, usize)> = partner
                        .iter()
                        .enumerate()
                        .filter_map(|(j, p)| p.map(|p| (j, p)))
                        .collect();
                    if entries.is_empty() {
                        return None;
                    }
                    write_list(&mut out, &entries, 1);
                    partner
                } else {
                    vec![None; k]
                };
                let mut wc = WeightCoder::new(k);
                for (i, &di) in d.iter().enumerate() {
                    let j = i % k;
                    let x = di - partner[j].map_or(0, |p| d[i - j + p]);
                    if scheme == 0 {
                        enc.int(&mut mo[j], x);
                    } else {
                        let (mut ms, mix) = wc.models(&mut mo, j);
                        enc.int_mixed(&mut ms, mix, x);
                    }
                    wc.coded(j, x);
                }
            }
            out.extend_from_slice(&enc.finish());
            Some(out)
        };
        if model.weights.is_some() {
            let mut best: Option<(u8, u8, Vec<u8>)> = None;
            for scheme in 0..WEIGHT_SCHEMES {
                for pred in 0..WEIGHT_PREDICTORS {
                    let Some(s) = stream(pred, scheme) else {
                        continue;
                    };
                    if best.as_ref().is_none_or(|b| s.len() < b.2.len()) {
                        best = Some((pred, scheme, s));
                    }
                }
            }
            let (pred, scheme, best) = best.expect("schemes 0 and 1 always code");
            o.push(pred);
            o.push(scheme);
            o.extend_from_slice(&best);
        } else {
            o.extend_from_slice(&stream(0, 0).expect("scheme 0 always codes"));
        }
    }
    sec(*b"TRAK", true, o, Compression::None)
}

/// Reads `TRAK`: the times of `fc` keys and, in expressions mode, `fc × tc` weights.
pub(super) fn read(
    ts: &SectionIn,
    mode: Mode,
    fc: usize,
    tc: usize,
) -> Result<(Times, Option<Quantised>)> {
    let mut r = Reader::new(&ts.payload, ts.offset, "TRAK");
    let mut relative = false;
    let mut times = match r.u8()? {
        0 => {
            let start = r.f64()?;
            let step = r.f64()?;
            if !(step > 0.0) {
                return Err(r.error("uniform time step must be positive"));
            }
            Times::Uniform { start, step }
        }
        1 => {
            if r.remaining() / 8 < fc {
                return Err(r.fail(K::Truncated, format!("too short for {fc} key times")));
            }
            let mut t = Vec::with_capacity(fc);
            for f in 0..fc {
                let x = r.f64()?;
                if f > 0 && !(x > t[f - 1]) {
                    return Err(r.error(format!("key time {f} is not after key time {}", f - 1)));
                }
                t.push(x);
            }
            Times::Explicit(t)
        }
        kind @ (GRID | GRID_RELATIVE) => {
            let start = r.f64()?;
            let step = r.f64()?;
            if !(step > 0.0) {
                return Err(r.error("grid time step must be positive"));
            }
            relative = kind == GRID_RELATIVE;
            Times::Grid {
                start,
                step,
                k: Vec::new(),
            }
        }
        x => return Err(r.error(format!("unknown time kind {x}"))),
    };
    let wstep = if mode == Mode::Expressions {
        let step = r.f64()?;
        if !(step > 0.0) {
            return Err(r.error("weight step must be positive"));
        }
        Some(step)
    } else {
        None
    };
    let (wpred, scheme) = if wstep.is_some() {
        let p = match r.u8()? {
            p if p < WEIGHT_PREDICTORS => p,
            p => return Err(r.error(format!("unknown weight predictor {p}"))),
        };
        match r.u8()? {
            c if c < WEIGHT_SCHEMES => (p, c),
            c => return Err(r.error(format!("unknown weight context scheme {c}"))),
        }
    } else {
        (0, 0)
    };
    // Scheme 2's partner list; tc entries, which the weights' models already take.
    let mut partner: Vec<Option<usize>> = Vec::new();
    if scheme == PARTNERS {
        partner = vec![None; tc];
        for (j, p) in read_list(&mut r, tc, 1)? {
            partner[j] = Some(p);
        }
    }
    let mut weights = None;
    let grid = matches!(times, Times::Grid { .. });
    if grid || wstep.is_some() {
        let count = fc * tc;
        let gaps = if grid { fc.saturating_sub(1) } else { 0 };
        check_symbols(
            &r,
            (count + gaps) as u64,
            r.remaining(),
            "key gaps and weights",
        )?;
        let base = r.offset();
        let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
        let mut mo = entropy::models(tc + 1);
        if let Times::Grid { start, step, k } = &mut times {
            k.reserve_exact(fc);
            k.push(0u64);
            let mut last = 0u64;
            for f in 1..fc {
                let g = if relative {
                    // |x| < 2^52 and the previous gap is below 2^52 (its key is), so the
                    // sum stays in range.
                    let x = d.int(&mut mo[tc])?;
                    last.checked_add_signed(x).ok_or_else(|| {
                        r.fail(
                            K::IntegerRange,
                            format!("the gap before key {f} is negative"),
                        )
                    })?
                } else {
                    d.uint(&mut mo[tc])?
                };
                last = g;
                let next = k[f - 1]
                    .checked_add(1)
                    .and_then(|x| x.checked_add(g))
                    .filter(|&x| x < 1 << 52 && (*start + *step * x as f64).is_finite())
                    .ok_or_else(|| {
                        r.fail(
                            K::IntegerRange,
                            format!("grid index of key {f} out of range"),
                        )
                    })?;
                k.push(next);
            }
        }
        if let Some(step) = wstep {
            let mut q = Vec::with_capacity(count);
            let mut wc = WeightCoder::new(tc);
            // This key's values less their prediction, d (what a partner reads).
            let mut dk = vec![0i64; if partner.is_empty() { 0 } else { tc }];
            for i in 0..count {
                let j = i % tc;
                let x = if scheme == 0 {
                    d.int(&mut mo[j])?
                } else {
                    let (mut ms, mix) = wc.models(&mut mo, j);
                    d.int_mixed(&mut ms, mix)?
                };
                wc.coded(j, x);
                // Every stored |q| < 2^52, so the prediction cannot overflow, |d| < 2^56
                // and |x| < 2^52, so neither can their sums.
                let prev = weight_prediction(&q, i, tc, wpred);
                let dj = match partner.get(j).copied().flatten() {
                    Some(p) => x + dk[p],
                    None => x,
                };
                let v = prev
                    .checked_add(dj)
                    .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
                    .ok_or_else(|| r.fail(K::IntegerRange, "weight integer out of range"))?;
                if let Some(slot) = dk.get_mut(j) {
                    *slot = v - prev;
                }
                q.push(v);
            }
            weights = Some(Quantised { step, q });
        }
        d.end()?;
    }
    r.finish()?;
    Ok((times, weights))
}

/// Time kind 2: keys on a grid, each gap `g_f = k_f − k_{f−1} − 1` coded as it is.
const GRID: u8 = 2;
/// Time kind 3: keys on a grid, each gap coded as its difference from the previous gap.
const GRID_RELATIVE: u8 = 3;
const GRID_KINDS: [u8; 2] = [GRID, GRID_RELATIVE];

/// Codes the gaps of grid indices `k` (spec §4.7) in model `m`: kind 2 each gap as an
/// unsigned integer; kind 3 its difference from the previous gap (0 before the first), so a
/// clip at a fixed rate costs a fraction of a bit a key where kind 2 pays the gap's
/// mantissa bits (RobotExpressive: 468 of its 481 gaps are 4, whose second bit is direct).
fn code_gaps(enc: &mut entropy::Encoder, m: &mut entropy::IntModel, k: &[u64], kind: u8) {
    let mut last = 0i64;
    for f in 1..k.len() {
        // Every k_f < 2^52 (the grid's detection and the reader both hold it).
        let g = (k[f] - k[f - 1] - 1) as i64;
        if kind == GRID_RELATIVE {
            enc.int(m, g - last);
        } else {
            enc.uint(m, g as u64);
        }
        last = g;
    }
}

/// Weight predictors (spec §4.7): 0 the previous key, 1 … 3 polynomial extrapolation of
/// that order.
const WEIGHT_PREDICTORS: u8 = 4;

/// Weight context schemes (spec §4.7): 0 each target's own model; 1 mixed with the models
/// of the previous key and of this key's earlier targets; 2 as 1, each listed target coded
/// relative to its partner's value.
const WEIGHT_SCHEMES: u8 = 3;

/// The weight context scheme with a partner list (spec §4.7).
const PARTNERS: u8 = 2;

/// How much of a target's summed |d| its partner must leave at most for the target to be
/// listed. Measured on facecap at 0.01 % and ICT-FaceKit at 0.1 % (`TRAK` 4,122 and 4,235
/// bytes without partners): 1/2 listed 11 and 13 targets, 3,840 and 3,825 bytes; 0.7 16
/// and 19, 3,816 and 3,797; 0.85 24 and 25, 3,898 and 3,848; 1, 32 and 31, 3,991 and 3,923.
const PARTNER_GAIN: f64 = 0.7;

/// How many targets before each one [`weight_partners`] compares it with: a face's left
/// and right targets are neighbours in every naming scheme in the corpus (ARKit's, and
/// ICT-FaceKit's), and the search stays linear in the track's size (a file may have 4,096
/// targets).
const PARTNER_WINDOW: usize = 64;

/// Each target's partner (spec §4.7, scheme 2): of the [`PARTNER_WINDOW`] targets before
/// it, the one whose values `d` (the integers less their prediction, `k` targets a key)
/// differ least from its own, summed over the keys, where that sum is under
/// [`PARTNER_GAIN`] of the target's own summed |d|; ties to the nearest earlier target. A
/// face's left and right targets move together (ARKit's `eyeBlink_L` and `eyeBlink_R`), so
/// one predicts the other.
fn weight_partners(d: &[i64], k: usize) -> Vec<Option<usize>> {
    let keys = d.len().checked_div(k).unwrap_or(0);
    let col = |j: usize| (0..keys).map(move |f| d[f * k + j]);
    (0..k)
        .map(|j| {
            // u128: |d| < 2^56 (§4.7) over up to 2^20 keys.
            let own: u128 = col(j).map(|x| u128::from(x.unsigned_abs())).sum();
            (j.saturating_sub(PARTNER_WINDOW)..j)
                .rev()
                .map(|p| {
                    let apart: u128 = col(j)
                        .zip(col(p))
                        .map(|(a, b)| u128::from(a.abs_diff(b)))
                        .sum();
                    (apart, p)
                })
                .min_by_key(|&(apart, _)| apart)
                .filter(|&(apart, _)| (apart as f64) < PARTNER_GAIN * own as f64)
                .map(|(_, p)| p)
        })
        .collect()
}

/// The prediction of weight integer `i` (key `f = i / k`, target `i % k`) from the keys
/// before it (spec §4.7): 0 for the first key; else the extrapolation of order
/// `r = min(pred, f − 1)` through the last `r + 1` keys, `Σ_{t=1}^{r+1} (−1)^{t+1} C(r+1, t)
/// q[f−t]` (the previous key for r = 0, `2·q[f−1] − q[f−2]` for r = 1). Every stored
/// |q| < 2^52, so the sum stays below 15·2^52.
fn weight_prediction(q: &[i64], i: usize, k: usize, pred: u8) -> i64 {
    const BINOMIAL: [[i64; 4]; 4] = [[1, 0, 0, 0], [2, -1, 0, 0], [3, -3, 1, 0], [4, -6, 4, -1]];
    let f = i / k;
    if f == 0 {
        return 0;
    }
    let r = usize::from(pred).min(f - 1).min(3);
    (0..=r).map(|t| BINOMIAL[r][t] * q[i - (t + 1) * k]).sum()
}

/// The models of weight context scheme 1 beside each target's own (spec §4.7): by the bit
/// length of the same target's value at the previous key (`R_0 … R_12`), and by the mean
/// |x| of this key's earlier targets (`A_0 … A_11`, §4.8's bucket): a captured face moves
/// many targets at once, and a target that just moved keeps moving.
struct WeightCoder {
    previous: Vec<entropy::IntModel>,
    key: Vec<entropy::IntModel>,
    mix: entropy::Weights<3>,
    /// |x| of each target at the previous key (`None` before the first key is done).
    last: Vec<Option<u64>>,
    /// This key's |x| so far, summed over its earlier targets.
    sum: u128,
}

impl WeightCoder {
    fn new(k: usize) -> Self {
        WeightCoder {
            previous: entropy::models(13),
            key: entropy::models(12),
            mix: entropy::Weights::default(),
            last: vec![None; k],
            sum: 0,
        }
    }

    /// Target j's three models (its own is `own[j]`) and the mixer.
    fn models<'a>(
        &'a mut self,
        own: &'a mut [entropy::IntModel],
        j: usize,
    ) -> ([&'a mut entropy::IntModel; 3], &'a mut entropy::Weights<3>) {
        let r = self.last[j].map_or(12, |u| bitlen(u, 11));
        let a = bucket(self.sum, j as u128);
        (
            [&mut own[j], &mut self.previous[r], &mut self.key[a]],
            &mut self.mix,
        )
    }

    /// Records target j's coded value; the last target of a key starts the next.
    fn coded(&mut self, j: usize, x: i64) {
        self.last[j] = Some(x.unsigned_abs());
        self.sum = if j + 1 == self.last.len() {
            0
        } else {
            self.sum + u128::from(x.unsigned_abs())
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    /// A TRAK section holding `payload`.
    fn section(payload: Vec<u8>) -> SectionIn {
        SectionIn {
            tag: *b"TRAK",
            required: true,
            offset: 100,
            stored_len: payload.len() as u64,
            payload,
        }
    }

    /// A frames-mode TRAK (no weights): grid kind `kind` from `start` by `step`, then the
    /// range-coded `stream`.
    fn grid_payload(kind: u8, start: f64, step: f64, stream: &[u8]) -> SectionIn {
        let mut payload = vec![kind];
        payload.extend_from_slice(&start.to_le_bytes());
        payload.extend_from_slice(&step.to_le_bytes());
        payload.extend_from_slice(stream);
        section(payload)
    }

    /// The keys `k` as grid kind `kind`, their gaps coded by the writer's own coding, read
    /// back, with the stream's length.
    fn grid_section(k: &[u64], kind: u8) -> (usize, Result<(Times, Option<Quantised>)>) {
        let mut enc = entropy::Encoder::new();
        code_gaps(&mut enc, &mut entropy::models(1)[0], k, kind);
        let stream = enc.finish();
        let s = grid_payload(kind, 0.5, 1.0 / 120.0, &stream);
        (stream.len(), read(&s, Mode::Frames, k.len(), 0))
    }

    /// Keys from gaps: k_0 = 0, k_f = k_{f−1} + 1 + g_f.
    fn keys(gaps: impl IntoIterator<Item = u64>) -> Vec<u64> {
        let mut k = vec![0];
        for g in gaps {
            k.push(k[k.len() - 1] + 1 + g);
        }
        k
    }

    #[test]
    fn both_grid_kinds_read_back_the_keys_and_clips_at_fixed_rates_are_smaller_as_kind_3() {
        // Clips at 24 and 30 fps on a 1/120 s grid (gaps 4 and 3), joined by other gaps.
        let clips = keys(
            std::iter::repeat_n(4, 80)
                .chain([3])
                .chain(std::iter::repeat_n(3, 60))
                .chain([9])
                .chain(std::iter::repeat_n(4, 40)),
        );
        // Gaps of 0 or 1 at random (the top bit of a xorshift): about a bit each as they
        // are, where their differences (−1, 0 or 1) take about 1.5.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let irregular = keys((0..400).map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x >> 63
        }));
        let mut sizes = Vec::new();
        for k in [&clips, &irregular] {
            for kind in GRID_KINDS {
                let (len, got) = grid_section(k, kind);
                match got.expect("a valid grid") {
                    (
                        Times::Grid {
                            start,
                            step,
                            k: got,
                        },
                        None,
                    ) => {
                        assert_eq!((start, step), (0.5, 1.0 / 120.0));
                        assert_eq!(&got, k, "kind {kind}");
                    }
                    other => panic!("kind {kind}: {other:?}"),
                }
                sizes.push(len);
            }
        }
        // 181 gaps, runs of one value: a fraction of a bit each, where kind 2 pays every
        // 4 its direct mantissa bit (34 against 11 bytes, 5 of them the coder's flush).
        assert!(
            sizes[1] * 2 < sizes[0],
            "clips: kind 2 {} B, kind 3 {} B",
            sizes[0],
            sizes[1]
        );
        assert!(
            sizes[2] < sizes[3],
            "irregular: kind 2 {} B, kind 3 {} B",
            sizes[2],
            sizes[3]
        );
    }

    #[test]
    fn a_relative_gap_below_zero_is_an_integer_range_error() {
        // Kind 3 with a first difference of −1: the first gap would be −1.
        let mut enc = entropy::Encoder::new();
        let mut g = entropy::models(1);
        enc.int(&mut g[0], -1);
        enc.int(&mut g[0], 0);
        let s = grid_payload(GRID_RELATIVE, 0.0, 1.0, &enc.finish());
        match read(&s, Mode::Frames, 3, 0) {
            Err(Error::Format(e)) => {
                assert_eq!(e.kind, K::IntegerRange, "{e}");
                assert!(e.to_string().contains("key 1"), "{e}");
            }
            other => panic!("a negative gap read as {other:?}"),
        }
        // The same values as kind 2 (unsigned, so the sign bit is read as magnitude bits)
        // are some valid grid or a range-coder error, never this one.
        let mut ok = s.clone();
        ok.payload[0] = GRID;
        if let Err(Error::Format(e)) = read(&ok, Mode::Frames, 3, 0) {
            assert_ne!(e.to_string(), "the gap before key 1 is negative");
        }
    }

    #[test]
    fn partners_are_the_earlier_target_that_moves_most_alike_ties_to_the_nearest() {
        // Four targets a key over 50 keys: 0 an irregular track, 1 the same within ±1,
        // 2 another track, 3 exactly track 0 (so targets 0 and 1 are both near it: 0 exact,
        // 1 within ±1), 4 all zero, 5 a copy of 2 and 3 summed (near neither).
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = |m: u64| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % m) as i64
        };
        let k = 6;
        let mut d = Vec::new();
        for _ in 0..50 {
            let (a, b) = (next(41) - 20, next(41) - 20);
            d.extend([a, a + next(3) - 1, b, a, 0, a + b]);
        }
        let p = weight_partners(&d, k);
        assert_eq!(p[0], None, "the first target has no earlier one");
        assert_eq!(p[1], Some(0));
        assert_eq!(p[2], None, "an independent track");
        assert_eq!(p[3], Some(0), "the exact copy, not the near one");
        assert_eq!(p[4], None, "a target that never moves gains nothing");
        assert_eq!(
            p[5], None,
            "the sum is as far from either part as from zero"
        );
        // Ties go to the nearest earlier target: two exact copies of one track.
        let tie: Vec<i64> = (0..40).flat_map(|f| [f % 7 - 3; 3]).collect();
        assert_eq!(weight_partners(&tie, 3), [None, Some(0), Some(1)]);
        // The search looks 64 targets back: a copy 64 back is found, one 65 back is not.
        for (k, found) in [(65, Some(0)), (66, None)] {
            let d: Vec<i64> = (0..40)
                .flat_map(|f| {
                    let a = f % 7 - 3;
                    (0..k).map(move |j| if j == 0 || j == k - 1 { a } else { 0 })
                })
                .collect();
            assert_eq!(weight_partners(&d, k)[k - 1], found, "{k} targets");
        }
    }

    #[test]
    fn a_partner_list_beyond_its_targets_is_an_invalid_value() {
        // Uniform times, one weight step, predictor 0, scheme 2, then each list.
        let listing = |list: &[u8]| {
            let mut payload = vec![0];
            for v in [0.0f64, 1.0, 0.25] {
                payload.extend_from_slice(&v.to_le_bytes());
            }
            payload.extend([0, PARTNERS]);
            payload.extend_from_slice(list);
            payload.extend([0, 0, 0, 0, 0, 0]);
            section(payload)
        };
        // Three targets: two entries is the most (target 0 has no earlier one).
        for (list, why) in [
            (&[3u8, 0, 0, 0, 0, 0, 0][..], "three entries"),
            (&[1, 2, 0][..], "target 3"),
            (&[1, 1, 2][..], "target 2's partner three back"),
            (
                &[2, 0, 0, 0, 2][..],
                "the second entry's partner before target 0",
            ),
        ] {
            match read(&listing(list), Mode::Expressions, 2, 3) {
                Err(Error::Format(e)) => assert_eq!(e.kind, K::InvalidValue, "{why}: {e}"),
                other => panic!("{why}: read as {other:?}"),
            }
        }
    }

    #[test]
    fn weight_predictors_extrapolate_polynomials_of_their_order_exactly() {
        // Two targets a key: a cubic and a quadratic in the key index.
        let cubic = |f: i64| 7 - 3 * f + 2 * f * f + f * f * f;
        let quadratic = |f: i64| -5 + 4 * f - 3 * f * f;
        let q: Vec<i64> = (0..8).flat_map(|f| [cubic(f), quadratic(f)]).collect();
        let k = 2;
        for i in 0..q.len() {
            let f = i / k;
            let at = |p: u8| weight_prediction(&q, i, k, p);
            if f == 0 {
                assert!((0..WEIGHT_PREDICTORS).all(|p| at(p) == 0));
                continue;
            }
            // Every predictor starts as the previous key, and order r needs r + 1 keys.
            assert_eq!(at(0), q[i - k]);
            for p in 1..WEIGHT_PREDICTORS {
                let r = usize::from(p).min(f - 1);
                assert_eq!(
                    at(p),
                    weight_prediction(&q, i, k, r as u8),
                    "order {r} at key {f}"
                );
            }
            if f >= 4 {
                assert_eq!(at(3), q[i], "cubic extrapolation at key {f}");
            }
            if f >= 3 && i % k == 1 {
                assert_eq!(at(2), q[i], "quadratic extrapolation at key {f}");
            }
            if f >= 2 {
                // Linear extrapolation, the 2·q[f−1] − q[f−2] of the format before it.
                assert_eq!(at(1), 2 * q[i - k] - q[i - 2 * k]);
            }
        }
        // A cubic is not predicted exactly by order 2.
        assert_ne!(weight_prediction(&q, 8, k, 2), q[8]);
    }
}
