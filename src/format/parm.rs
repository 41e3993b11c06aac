//! `PARM` (spec/FORMAT.md §4.6): the control-point parameters of every column, range coded
//! with a temporal predictor in frames mode.

use super::{FileModel, Mode, Quantised, check_symbols, sec};
use crate::entropy;
use crate::error::Result;
use crate::format::FormatErrorKind as K;
use crate::format::container::{Compression, SectionIn, SectionOut};
use crate::quant::Reader;

pub(super) fn write(model: &FileModel) -> SectionOut {
    let mut o = Vec::new();
    o.extend_from_slice(&model.params.step.to_le_bytes());
    let per = 3 * model.handles.len();
    let q = &model.params.q;
    let code = |order: u8| {
        let mut enc = entropy::Encoder::new();
        let mut mo = entropy::models(PARM_CONTEXTS);
        let mut xs = Vec::with_capacity(q.len());
        for (i, &v) in q.iter().enumerate() {
            let (pred, ctx) = parm_prediction(order, q, &xs, i, per);
            enc.int(&mut mo[ctx], v - pred);
            xs.push(v - pred);
        }
        enc.finish()
    };
    // Frames mode: both temporal predictors are tried and the smaller kept (samba: linear
    // extrapolation saves 18 %; horse-gallop: the previous frame is 1 % better).
    let (predictor, stream) = match model.mode {
        Mode::Expressions => (0u8, code(0)),
        Mode::Frames => {
            let (a, b) = (code(1), code(2));
            if b.len() < a.len() { (2, b) } else { (1, a) }
        }
    };
    o.push(predictor);
    o.extend_from_slice(&stream);
    sec(*b"PARM", true, o, Compression::None)
}

/// Reads `PARM`: `cols × m × 3` integers.
pub(super) fn read(ps: &SectionIn, mode: Mode, cols: usize, m: usize) -> Result<Quantised> {
    let mut r = Reader::new(&ps.payload, ps.offset, "PARM");
    let count = cols * m * 3;
    let step = r.f64()?;
    if !(step > 0.0) {
        return Err(r.error("parameter step must be positive"));
    }
    let predictor = r.u8()?;
    match (mode, predictor) {
        (Mode::Expressions, 0) | (Mode::Frames, 1 | 2) => {}
        _ => {
            return Err(r.error(format!(
                "predictor {predictor} is not valid in {mode:?} mode"
            )));
        }
    }
    check_symbols(&r, count as u64, r.remaining(), "parameter values")?;
    let base = r.offset();
    let mut d = entropy::Decoder::new(r.bytes(r.remaining())?, base)?;
    let mut mo = entropy::models(PARM_CONTEXTS);
    let mut pq = Vec::with_capacity(count);
    let mut xs = Vec::with_capacity(count);
    for i in 0..count {
        let (pred, ctx) = parm_prediction(predictor, &pq, &xs, i, 3 * m);
        let x = d.int(&mut mo[ctx])?;
        xs.push(x);
        let v = pred
            .checked_add(x)
            .filter(|x: &i64| x.unsigned_abs() < 1 << 52)
            .ok_or_else(|| r.fail(K::IntegerRange, "parameter integer out of range"))?;
        pq.push(v);
    }
    d.end()?;
    Ok(Quantised { step, q: pq })
}

/// Contexts of PARM (spec §4.6): axis × magnitude of the previous column's coded value.
const PARM_CONTEXTS: usize = 9;

/// PARM's prediction and context for value `i` (spec §4.6), with `per = 3m` values a column:
/// predictor 0 predicts 0; 1 the same control point and axis one column back; 2 the linear
/// extrapolation `2·q[i − per] − q[i − 2·per]` (predictor 1 in the second column); every
/// predictor gives 0 in the first column. The context is `3·a + min(|x[i − per]|, 2)` (0 for
/// the first column), a the axis and x the coded values.
fn parm_prediction(order: u8, q: &[i64], xs: &[i64], i: usize, per: usize) -> (i64, usize) {
    let pred = match order {
        2 if i >= 2 * per => 2i64
            .saturating_mul(q[i - per])
            .saturating_sub(q[i - 2 * per]),
        1 | 2 if i >= per => q[i - per],
        _ => 0,
    };
    let t = if i >= per {
        xs[i - per].unsigned_abs().min(2) as usize
    } else {
        0
    };
    (pred, 3 * (i % 3) + t)
}
