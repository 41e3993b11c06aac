//! Expression cloning (paper section 5): a source face's expression parameters applied to a
//! differently built target face. The target gets its own basis `B'` from its own mesh and
//! control points (in one-to-one correspondence with the source's); the source parameters are
//! normalised by FAPU (`P' = (FAPU_t / FAPU_s) · R · P`) and expressed in the target's frame
//! by `R`, the rotation that best aligns the source landmarks to the target's (Kabsch, after
//! removing each set's centroid and scale) — the same as aligning both models to a canonical
//! frame, applying, and moving back. The result is an [`Animation`] of the target mesh with
//! the cloned targets and the source's weight tracks, ready for the encoder.

use crate::animation::{Animation, Content};
use crate::decode::Decoder;
use crate::error::{Error, Result};
use crate::format::Mode;
use crate::mesh::Surface;
use crate::mesh::operator::Energy;
use crate::quant::dequantize;
use crate::solve::select::unconstrained_components;
use crate::solve::{BasisSolver, Constraints};

/// A face for cloning: its surface, its control points (welded indices, in correspondence
/// order) and its FAPU (model units).
pub struct Face<'a> {
    /// The welded surface.
    pub surface: &'a Surface,
    /// Control points, welded indices.
    pub control_points: &'a [u32],
    /// FAPU (e.g. ES, the inner eye-corner distance).
    pub fapu: f64,
}

/// Rotation (row-major 3 × 3) that best maps the centred, scale-normalised `src` points onto
/// the `dst` points (Kabsch; reflections excluded).
///
/// # Errors
/// [`Error::InvalidArgument`] for fewer than 3 points or a degenerate configuration.
pub fn best_rotation(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Result<[[f64; 3]; 3]> {
    if src.len() != dst.len() || src.len() < 3 {
        return Err(Error::InvalidArgument(
            "alignment needs at least 3 corresponding points".into(),
        ));
    }
    let centre = |p: &[[f64; 3]]| {
        let k = p.len() as f64;
        p.iter().fold([0.0; 3], |a, q| {
            [a[0] + q[0] / k, a[1] + q[1] / k, a[2] + q[2] / k]
        })
    };
    let (cs, cd) = (centre(src), centre(dst));
    let mut h = faer::Mat::<f64>::zeros(3, 3);
    for (s, d) in src.iter().zip(dst) {
        for i in 0..3 {
            for j in 0..3 {
                h[(i, j)] += (s[i] - cs[i]) * (d[j] - cd[j]);
            }
        }
    }
    let svd = h
        .svd()
        .map_err(|_| Error::InvalidArgument("alignment SVD did not converge".into()))?;
    let (u, v) = (svd.U(), svd.V());
    // R = V · diag(1, 1, sign(det(V Uᵀ))) · Uᵀ.
    let mut r = [[0.0f64; 3]; 3];
    let mut det = 0.0;
    {
        let mut vu = [[0.0f64; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                vu[i][j] = (0..3).map(|k| v[(i, k)] * u[(j, k)]).sum();
            }
        }
        det += vu[0][0] * (vu[1][1] * vu[2][2] - vu[1][2] * vu[2][1])
            - vu[0][1] * (vu[1][0] * vu[2][2] - vu[1][2] * vu[2][0])
            + vu[0][2] * (vu[1][0] * vu[2][1] - vu[1][1] * vu[2][0]);
    }
    let d = [1.0, 1.0, if det < 0.0 { -1.0 } else { 1.0 }];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| v[(i, k)] * d[k] * u[(j, k)]).sum();
        }
    }
    if r.iter().flatten().any(|x| !x.is_finite()) {
        return Err(Error::InvalidArgument(
            "degenerate landmark configuration".into(),
        ));
    }
    Ok(r)
}

/// Clones every target of an expressions-mode source file onto `target`.
///
/// `source.control_points` must be the file's own control points in order (the file was
/// encoded with these landmarks). Target components with no control point are held fixed
/// (added to `fixed`). Returns the target animation (welded target vertices) with
/// one cloned target per source target and the source's weight track.
///
/// # Errors
/// [`Error::InvalidArgument`] for mismatched control-point sets or a frames-mode file, and
/// solver errors for the target's basis.
pub fn clone_expressions(
    dec: &Decoder,
    source: &Face<'_>,
    target: &Face<'_>,
    energy: Energy,
    fixed: &[u32],
) -> Result<Animation> {
    let model = dec.file_model();
    if model.mode != Mode::Expressions {
        return Err(Error::InvalidArgument(
            "cloning needs an expressions-mode source".into(),
        ));
    }
    if model.handles.as_slice() != source.control_points {
        return Err(Error::InvalidArgument(
            "the source file's control points are not the source landmarks: encode it with the source landmarks as its control points".into(),
        ));
    }
    let m = source.control_points.len();
    if target.control_points.len() != m {
        return Err(Error::InvalidArgument(format!(
            "{m} source control points but {} target control points",
            target.control_points.len()
        )));
    }
    if !(source.fapu > 0.0 && target.fapu > 0.0) {
        return Err(Error::InvalidArgument(
            "both FAPU values must be positive".into(),
        ));
    }
    let rest = dec.welded_rest();
    let src_pts: Vec<[f64; 3]> = source
        .control_points
        .iter()
        .map(|&h| {
            [
                rest[3 * h as usize],
                rest[3 * h as usize + 1],
                rest[3 * h as usize + 2],
            ]
        })
        .collect();
    let dst_pts: Vec<[f64; 3]> = target
        .control_points
        .iter()
        .map(|&h| target.surface.positions[h as usize])
        .collect();
    let r = best_rotation(&src_pts, &dst_pts)?;
    let scale = target.fapu / source.fapu;
    let solver = BasisSolver::new(target.surface, energy)?;
    let mut fixed = fixed.to_vec();
    fixed.extend(unconstrained_components(
        target.surface,
        target.control_points,
    ));
    fixed.sort_unstable();
    fixed.dedup();
    let basis = solver.basis(
        target.surface,
        &Constraints {
            handles: target.control_points.to_vec(),
            fixed,
        },
    )?;
    let k = dec.target_count();
    let n = target.surface.vertex_count();
    let step = model.params.step;
    let mut deltas = Vec::with_capacity(k);
    for j in 0..k {
        let mut p = vec![0.0f64; m * 3];
        for c in 0..m {
            let q = &model.params.q[(j * m + c) * 3..(j * m + c) * 3 + 3];
            let v = [
                dequantize(q[0], step),
                dequantize(q[1], step),
                dequantize(q[2], step),
            ];
            for a in 0..3 {
                p[3 * c + a] = scale * (r[a][0] * v[0] + r[a][1] * v[1] + r[a][2] * v[2]);
            }
        }
        let mut d = vec![0.0f64; n * 3];
        basis.apply_add(&p, &mut d);
        deltas.push(
            d.chunks_exact(3)
                .map(|x| [x[0] as f32, x[1] as f32, x[2] as f32])
                .collect::<Vec<_>>(),
        );
    }
    let names = dec.target_names();
    let (times, weights) = dec.weight_track();
    Ok(Animation {
        source: "clone".into(),
        rest: target.surface.positions.clone(),
        triangles: target.surface.triangles.clone(),
        content: Content::Targets {
            names,
            deltas,
            times,
            weights,
            interpolation: dec.info().interpolation,
            clips: dec
                .clips()
                .iter()
                .map(|c| crate::animation::Clip {
                    name: c.name.clone(),
                    first_key: c.first_key,
                })
                .collect(),
            default_weights: dec
                .default_weights()
                .map(<[f32]>::to_vec)
                .unwrap_or_default(),
        },
    })
}

/// [`clone_expressions`] from landmark files: the source's control points (in its output
/// order) and FAPU from `source`, the target mesh (`rest`, `triangles`) welded and its
/// control points and FAPU from its landmarks. Returns the cloned animation, the target's
/// control points in its file order (to encode it with) and the FAPU ratio target/source.
///
/// # Errors
/// [`Error::Input`] naming a landmarks file whose vertex is out of range or that gives no
/// FAPU; as [`clone_expressions`].
pub fn clone_with_landmarks(
    dec: &Decoder,
    source: &crate::landmarks::Landmarks,
    (rest, triangles, target): (&[[f64; 3]], &[[u32; 3]], &crate::landmarks::Landmarks),
    energy: Energy,
) -> Result<(Animation, Vec<u32>, f64)> {
    let tsurf = Surface::weld(rest, triangles, &[], Default::default())?;
    let src_cp = source.control_points_in(dec.output_map())?;
    let tgt_cp = target.control_points_in(&tsurf.file_to_welded)?;
    let src_surf = dec.surface()?;
    let fapu = |lm: &crate::landmarks::Landmarks, pos: &[[f64; 3]]| -> Result<f64> {
        lm.fapu(pos)?.ok_or_else(|| {
            Error::input(
                &lm.source,
                "cloning needs a FAPU: an \"es\" pair (inner eye corners) or named landmarks",
            )
        })
    };
    let src_file_pos: Vec<[f64; 3]> = dec
        .output_map()
        .iter()
        .map(|&w| src_surf.positions[w as usize])
        .collect();
    let src = Face {
        surface: &src_surf,
        control_points: &src_cp,
        fapu: fapu(source, &src_file_pos)?,
    };
    let tgt = Face {
        surface: &tsurf,
        control_points: &tgt_cp,
        fapu: fapu(target, rest)?,
    };
    let anim = clone_expressions(dec, &src, &tgt, energy, &[])?;
    let handles = tgt_cp
        .iter()
        .map(|&w| tsurf.welded_to_file[w as usize])
        .collect();
    Ok((anim, handles, tgt.fapu / src.fapu))
}

/// An MPEG-4 face animation parameter unit, measured between named landmarks (labels as in
/// spec/LANDMARKS.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FapuUnit {
    /// Eye separation: the inner eye corners, `3.11`–`3.12` (fxz's default).
    Es,
    /// Eye–nose separation: the inner eye corners' midpoint to the nose tip `9.3`.
    Ens,
    /// Mouth–nose separation: the nose tip `9.3` to the midpoint of `8.1` and `8.2`.
    Mns,
    /// Mouth width: the mouth corners, `8.3`–`8.4`.
    Mw,
    /// Iris diameter: the left eye's upper and lower eyelid, `3.1`–`3.3`.
    Irisd,
}

impl FapuUnit {
    /// The MPEG-4 abbreviation.
    pub fn name(self) -> &'static str {
        match self {
            FapuUnit::Es => "ES",
            FapuUnit::Ens => "ENS",
            FapuUnit::Mns => "MNS",
            FapuUnit::Mw => "MW",
            FapuUnit::Irisd => "IRISD",
        }
    }
}

impl std::str::FromStr for FapuUnit {
    type Err = Error;
    fn from_str(s: &str) -> Result<FapuUnit> {
        Ok(match s.to_ascii_uppercase().as_str() {
            "ES" => FapuUnit::Es,
            "ENS" => FapuUnit::Ens,
            "MNS" => FapuUnit::Mns,
            "MW" => FapuUnit::Mw,
            "IRISD" => FapuUnit::Irisd,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown FAPU '{s}' (ES, ENS, MNS, MW or IRISD)"
                )));
            }
        })
    }
}

/// The length of `unit` on a face whose named landmarks `point` resolves.
///
/// # Errors
/// [`Error::InvalidArgument`] naming the landmark the unit needs and the face lacks, or for
/// a zero length.
pub fn fapu(unit: FapuUnit, point: impl Fn(&str) -> Option<[f64; 3]>) -> Result<f64> {
    let get = |n: &str| {
        point(n).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "FAPU {} needs the landmark '{n}', which the landmarks file does not name",
                unit.name()
            ))
        })
    };
    let mid = |a: [f64; 3], b: [f64; 3]| [0, 1, 2].map(|k| 0.5 * (a[k] + b[k]));
    let (p, q) = match unit {
        FapuUnit::Es => (get("3.11")?, get("3.12")?),
        FapuUnit::Ens => (mid(get("3.11")?, get("3.12")?), get("9.3")?),
        FapuUnit::Mns => (get("9.3")?, mid(get("8.1")?, get("8.2")?)),
        FapuUnit::Mw => (get("8.3")?, get("8.4")?),
        FapuUnit::Irisd => (get("3.1")?, get("3.3")?),
    };
    let d = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt();
    if !(d > 0.0 && d.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "FAPU {} has zero length on this face",
            unit.name()
        )));
    }
    Ok(d)
}
