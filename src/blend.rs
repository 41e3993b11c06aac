//! Expression blending (paper eq. 7): `P = Σ_k w_k P^k` on the control points, optionally
//! attenuated per control point by an importance map, then one product with `B`. Works on an
//! open expressions-mode [`Decoder`], so it needs no encoder.

use crate::decode::Decoder;
use crate::error::{Error, Result};
use crate::format::{FileModel, Mode, Quantised, Times};
use crate::quant::{dequantize, quantize};

/// Positions (output vertices × 3) of the blend of a file's targets.
///
/// `weights` has one entry per target (not clamped). `importance`, when given, has one factor
/// per control point that scales its blended displacement (the paper's importance map); the
/// residual layer, which belongs to no control point, is blended with the weights alone.
/// Without an importance map the result equals [`Decoder::blend`].
///
/// # Errors
/// [`Error::InvalidArgument`] for a frames-mode file, wrong lengths, a weight or importance
/// that is not finite or beyond [`MAX_FACTOR`], or a blend beyond f32 range.
pub fn blend_parameters(
    dec: &Decoder,
    weights: &[f64],
    importance: Option<&[f64]>,
) -> Result<Vec<f32>> {
    let model = dec.file_model();
    if model.mode != Mode::Expressions {
        return Err(Error::InvalidArgument(
            "blending needs an expressions-mode file".into(),
        ));
    }
    let k = dec.target_count();
    let m = model.handles.len();
    let n = model.welded_count();
    if weights.len() != k {
        return Err(Error::InvalidArgument(format!(
            "{} weights for {k} targets",
            weights.len()
        )));
    }
    if let Some(imp) = importance {
        if imp.len() != m {
            return Err(Error::InvalidArgument(format!(
                "importance map has {} entries for {m} control points",
                imp.len()
            )));
        }
    }
    check_factors(weights, importance)?;
    let p = blended_parameters(model, weights, importance);
    let mut d = vec![0.0f64; n * 3];
    dec.basis()?.apply_add(&p, &mut d);
    if let Some(r) = &model.residual {
        for (j, &w) in weights.iter().enumerate() {
            for (x, &q) in d.iter_mut().zip(&r.q[j * n * 3..(j + 1) * n * 3]) {
                *x += w * dequantize(q, r.step);
            }
        }
    }
    let rest = dec.welded_rest();
    let mut out = Vec::with_capacity(model.map.len() * 3);
    for &w in &model.map {
        let w = w as usize;
        for a in 0..3 {
            out.push((rest[3 * w + a] + d[3 * w + a]) as f32);
        }
    }
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "the blend moves vertex {} beyond f32 range",
            i / 3
        )));
    }
    Ok(out)
}

/// Largest |weight| and importance factor a blend accepts: far beyond any expression
/// (weights are of order 1) and small enough that no blend of stored integers overflows.
pub const MAX_FACTOR: f64 = 1e6;

/// Every weight and importance factor finite and within ±[`MAX_FACTOR`] (importance ≥ 0).
fn check_factors(weights: &[f64], importance: Option<&[f64]>) -> Result<()> {
    if let Some((j, w)) = weights
        .iter()
        .enumerate()
        .find(|(_, w)| !(w.abs() <= MAX_FACTOR))
    {
        return Err(Error::InvalidArgument(format!(
            "weight {w} of target {j} is not a finite number within ±{MAX_FACTOR}"
        )));
    }
    if let Some((c, s)) = importance
        .into_iter()
        .flatten()
        .enumerate()
        .find(|(_, s)| !(**s >= 0.0 && **s <= MAX_FACTOR))
    {
        return Err(Error::InvalidArgument(format!(
            "importance {s} of control point {c} is not a number in [0, {MAX_FACTOR}]"
        )));
    }
    Ok(())
}

/// The blend of a file's targets as a one-target expressions-mode file model, named `name`,
/// keyed once at t = 0 with weight 1, over the same mesh, control points and basis.
///
/// The blended parameters are requantised on a grid 64 times finer than the source's, so
/// they add at most 1/128 of its step; the blended residual goes on a grid 8 times finer
/// than the source's residual grid, adding at most 1/16 of its step. The caller can
/// measure the total against [`blend_parameters`] on the decoded bytes.
///
/// # Errors
/// As [`blend_parameters`].
pub fn blend_model(
    dec: &Decoder,
    weights: &[f64],
    importance: Option<&[f64]>,
    name: &str,
) -> Result<FileModel> {
    // Validates the arguments the same way.
    let model = dec.file_model();
    if model.mode != Mode::Expressions {
        return Err(Error::InvalidArgument(
            "blending needs an expressions-mode file".into(),
        ));
    }
    let (m, n, k) = (
        model.handles.len(),
        model.welded_count(),
        dec.target_count(),
    );
    if weights.len() != k || importance.is_some_and(|i| i.len() != m) {
        return Err(Error::InvalidArgument(format!(
            "{} weights for {k} targets, or an importance map not of {m} entries",
            weights.len()
        )));
    }
    check_factors(weights, importance)?;
    let p = blended_parameters(model, weights, importance);
    let pstep = model.params.step / 64.0;
    // The requantised integers must stay within what the format stores exactly.
    let limit = (1u64 << 52) as f64;
    if p.iter().any(|x| !((x / pstep).abs() < limit)) {
        return Err(Error::InvalidArgument(
            "the blended parameters are too large to store".into(),
        ));
    }
    let residual = model.residual.as_ref().map(|r| {
        let mut d = vec![0.0f64; n * 3];
        for (j, &w) in weights.iter().enumerate() {
            for (x, &q) in d.iter_mut().zip(&r.q[j * n * 3..(j + 1) * n * 3]) {
                *x += w * q as f64;
            }
        }
        Quantised {
            step: r.step / 8.0,
            q: d.iter().map(|&x| (8.0 * x).round() as i64).collect(),
        }
    });
    let weight_step = model.weights.as_ref().map_or(1.0 / 65536.0, |w| w.step);
    Ok(FileModel {
        params: Quantised {
            step: pstep,
            q: p.iter().map(|&x| quantize(x, pstep)).collect(),
        },
        target_count: 1,
        frame_count: 1,
        times: Times::Explicit(vec![0.0]),
        weights: Some(Quantised {
            step: weight_step,
            q: vec![quantize(1.0, weight_step)],
        }),
        residual,
        names: vec![name.to_string()],
        clips: Vec::new(),
        // The blend is the one target, at weight 1 in its one key; the source's default
        // pose weighed its own targets.
        default_weights: None,
        ..model.clone()
    })
}

/// Eq. 7 on the control points: `Σ_j w_j P^j`, each control point's row then scaled by its
/// importance. Lengths are the callers' to check.
fn blended_parameters(model: &FileModel, weights: &[f64], importance: Option<&[f64]>) -> Vec<f64> {
    let m = model.handles.len();
    let mut p = vec![0.0f64; m * 3];
    for (j, &w) in weights.iter().enumerate() {
        for (x, &q) in p
            .iter_mut()
            .zip(&model.params.q[j * m * 3..(j + 1) * m * 3])
        {
            *x += w * dequantize(q, model.params.step);
        }
    }
    if let Some(imp) = importance {
        for (row, &s) in p.chunks_exact_mut(3).zip(imp) {
            row.iter_mut().for_each(|x| *x *= s);
        }
    }
    p
}
/// [`blend_model`] written as `.fxz` bytes, with the largest coordinate deviation of the
/// written file's pose from the exact blend ([`blend_parameters`]), measured on the bytes as
/// written so the figure a caller reports is the truth.
///
/// # Errors
/// As [`blend_model`], and the writer's and reader's errors.
#[cfg(feature = "encoder")]
pub fn blend_file(
    dec: &Decoder,
    weights: &[f64],
    importance: Option<&[f64]>,
    name: &str,
) -> Result<(Vec<u8>, f64)> {
    let exact = blend_parameters(dec, weights, importance)?;
    let bytes = crate::format::container::write(
        &blend_model(dec, weights, importance, name)?.to_sections(),
    )?;
    let back = Decoder::new(&bytes)?;
    let mut got = vec![0.0f32; back.vertex_count() * 3];
    back.target_shape(0, &mut got)?;
    let worst = got
        .iter()
        .zip(&exact)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    Ok((bytes, f64::from(worst)))
}
