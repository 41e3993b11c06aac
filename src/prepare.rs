//! From a read [`Animation`] to what the maths needs: the welded surface and the
//! displacement matrix `D` (welded vertices × 3 per target or frame) that control-point
//! choice and fitting work on.

use crate::animation::{Animation, Content};
use crate::error::Result;
use crate::mesh::{Surface, WeldOptions};
use faer::Mat;

pub use crate::format::Mode;

/// The welded surface with the displacement columns to fit.
pub struct Prepared {
    /// Welded surface.
    pub surface: Surface,
    /// Fitting mode.
    pub mode: Mode,
    /// Displacements on welded vertices: column `3k + a` is axis a of target or frame k.
    pub d: Mat<f64>,
}

/// Welds the animation's mesh (respecting every target or frame) and gathers `D`.
///
/// # Errors
/// From [`Surface::weld`].
pub fn prepare(anim: &Animation, weld: WeldOptions) -> Result<Prepared> {
    let motion = anim.motion_arrays();
    let surface = Surface::weld(&anim.rest, &anim.triangles, &motion, weld)?;
    let nw = surface.vertex_count();
    let (mode, cols) = match &anim.content {
        Content::Frames { frames, .. } => (Mode::Frames, frames.len()),
        Content::Targets { deltas, .. } => (Mode::Expressions, deltas.len()),
    };
    let mut d = Mat::<f64>::zeros(nw, 3 * cols);
    for (w, &f) in surface.welded_to_file.iter().enumerate() {
        let f = f as usize;
        for k in 0..cols {
            let v = match &anim.content {
                Content::Frames { frames, .. } => {
                    let p = frames[k][f];
                    let r = anim.rest[f];
                    [p[0] as f64 - r[0], p[1] as f64 - r[1], p[2] as f64 - r[2]]
                }
                Content::Targets { deltas, .. } => {
                    let p = deltas[k][f];
                    [p[0] as f64, p[1] as f64, p[2] as f64]
                }
            };
            for a in 0..3 {
                d[(w, 3 * k + a)] = v[a];
            }
        }
    }
    Ok(Prepared { surface, mode, d })
}

/// Displacements of every playable frame (file vertices, n × 3 row-major) from the
/// reconstructed columns `r` (welded vertices × 3 per target or frame).
pub fn frames_from_columns<'a>(
    anim: &'a Animation,
    surface: &'a Surface,
    r: &'a Mat<f64>,
) -> impl Iterator<Item = Vec<f64>> + 'a {
    let n = anim.vertex_count();
    (0..anim.frame_count()).map(move |f| {
        let mut out = vec![0.0; 3 * n];
        let mut welded = vec![0.0f64; 3 * surface.vertex_count()];
        match &anim.content {
            Content::Targets { times, weights, .. } if !times.is_empty() => {
                for (k, &w) in weights[f].iter().enumerate() {
                    if w == 0.0 {
                        continue;
                    }
                    let w = w as f64;
                    for i in 0..surface.vertex_count() {
                        for a in 0..3 {
                            welded[3 * i + a] += w * r[(i, 3 * k + a)];
                        }
                    }
                }
            }
            _ => {
                for i in 0..surface.vertex_count() {
                    for a in 0..3 {
                        welded[3 * i + a] = r[(i, 3 * f + a)];
                    }
                }
            }
        }
        for (fi, &w) in surface.file_to_welded.iter().enumerate() {
            for a in 0..3 {
                out[3 * fi + a] = welded[3 * w as usize + a] + anim.rest[fi][a];
            }
        }
        out
    })
}
