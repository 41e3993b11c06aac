//! The muscle model (paper section 6; DESIGN.md §5 with its corrected eq. 8): linear muscles
//! (a bony attachment that stays, a skin attachment that moves) and sphincter muscles (linear
//! muscles arranged radially around a centre fitted as an ellipse to a ring of vertices).
//! Control points inside a muscle's zone are registered with a radial influence RI and an
//! angular influence AI; a contraction `w ∈ [−1, 1]` moves them by
//! `df = dv · (RI + AI)/2` with `dv = w · (FAPU/10) · m̂` (eq. 10–12), summed over muscles
//! (eq. 11). The surface follows through the basis: `D = B · ΔP`.
//!
//! Direction convention: `m̂` points from the skin attachment to the bony attachment, so a
//! positive contraction pulls the skin towards the bone (a sphincter closes).

use crate::error::{Error, Result};
use std::f64::consts::FRAC_PI_2;

/// Radial influence (corrected eq. 8): 0 at the bony attachment, 1 at `rs`, 0 again at `rf`,
/// cosine falloff in between, 0 beyond.
pub fn radial_influence(r: f64, rs: f64, rf: f64) -> f64 {
    if !(r >= 0.0) || r > rf {
        0.0
    } else if r <= rs {
        ((1.0 - r / rs) * FRAC_PI_2).cos()
    } else {
        (((r - rs) / (rf - rs)) * FRAC_PI_2).cos()
    }
}

/// Angular influence (eq. 9): `cos((θ/Ω)·π/2)` inside the cone of half-angle Ω, 0 outside.
pub fn angular_influence(theta: f64, omega: f64) -> f64 {
    if !(theta >= 0.0) || theta > omega {
        0.0
    } else {
        ((theta / omega) * FRAC_PI_2).cos()
    }
}

/// One linear muscle in model coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearMuscle {
    /// Name, for messages and contraction lists.
    pub name: String,
    /// Bony attachment (fixed).
    pub bony: [f64; 3],
    /// Skin attachment (moves).
    pub skin: [f64; 3],
    /// Distance from the bony attachment of full radial influence.
    pub rs: f64,
    /// Distance from the bony attachment where influence ends (`rf > rs`).
    pub rf: f64,
    /// Half-angle of the zone around the muscle direction, radians.
    pub omega: f64,
}

/// A muscle of a rig: linear, or a sphincter (a ring of radial linear muscles).
#[derive(Debug, Clone, PartialEq)]
pub enum Muscle {
    /// One linear muscle.
    Linear(LinearMuscle),
    /// Radial muscles from a fitted centre to each ring point, sharing one contraction.
    Sphincter {
        /// Name.
        name: String,
        /// The radial muscles (bony = the fitted centre).
        radial: Vec<LinearMuscle>,
    },
}

impl Muscle {
    /// The muscle's name.
    pub fn name(&self) -> &str {
        match self {
            Muscle::Linear(l) => &l.name,
            Muscle::Sphincter { name, .. } => name,
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// A control point's registration with one linear muscle: `(RI, AI)`, or `None` outside the
/// zone (farther than `rf`, or outside the cone).
pub fn register(m: &LinearMuscle, p: [f64; 3]) -> Option<(f64, f64)> {
    let axis = sub(m.skin, m.bony);
    let v = sub(p, m.bony);
    let (la, lv) = (norm(axis), norm(v));
    if !(la > 0.0) || lv > m.rf {
        return None;
    }
    let theta = if lv > 0.0 {
        (dot(axis, v) / (la * lv)).clamp(-1.0, 1.0).acos()
    } else {
        0.0
    };
    if theta > m.omega {
        return None;
    }
    Some((
        radial_influence(lv, m.rs, m.rf),
        angular_influence(theta, m.omega),
    ))
}

/// Centre of the ellipse best fitting a ring of points (least-squares conic in the ring's
/// plane; Newell normal, in-plane axes from the centroid to the farthest point).
///
/// # Errors
/// [`Error::InvalidArgument`] for fewer than 5 points or a degenerate ring.
pub fn ellipse_centre(ring: &[[f64; 3]]) -> Result<[f64; 3]> {
    if ring.len() < 5 {
        return Err(Error::InvalidArgument(format!(
            "a sphincter ring needs at least 5 points, got {}",
            ring.len()
        )));
    }
    let k = ring.len() as f64;
    let c = ring.iter().fold([0.0; 3], |a, p| {
        [a[0] + p[0] / k, a[1] + p[1] / k, a[2] + p[2] / k]
    });
    let mut nrm = [0.0; 3];
    for i in 0..ring.len() {
        let (p, q) = (ring[i], ring[(i + 1) % ring.len()]);
        nrm[0] += (p[1] - q[1]) * (p[2] + q[2]);
        nrm[1] += (p[2] - q[2]) * (p[0] + q[0]);
        nrm[2] += (p[0] - q[0]) * (p[1] + q[1]);
    }
    let ln = norm(nrm);
    let far = ring
        .iter()
        .map(|&p| sub(p, c))
        .max_by(|a, b| norm(*a).total_cmp(&norm(*b)))
        .unwrap_or([0.0; 3]);
    let lf = norm(far);
    if !(ln > 0.0 && lf > 0.0) {
        return Err(Error::InvalidArgument(
            "the sphincter ring is degenerate".into(),
        ));
    }
    let nz = [nrm[0] / ln, nrm[1] / ln, nrm[2] / ln];
    let u = [far[0] / lf, far[1] / lf, far[2] / lf];
    let v = [
        nz[1] * u[2] - nz[2] * u[1],
        nz[2] * u[0] - nz[0] * u[2],
        nz[0] * u[1] - nz[1] * u[0],
    ];
    // Conic x² + B xy + C y² + D x + E y + F = 0: least squares for (B, C, D, E, F), scaled
    // by the ring size for conditioning.
    let pts: Vec<(f64, f64)> = ring
        .iter()
        .map(|&p| (dot(sub(p, c), u) / lf, dot(sub(p, c), v) / lf))
        .collect();
    let mut ata = [[0.0f64; 5]; 5];
    let mut atb = [0.0f64; 5];
    for &(x, y) in &pts {
        let row = [x * y, y * y, x, y, 1.0];
        for i in 0..5 {
            for j in 0..5 {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] -= row[i] * x * x;
        }
    }
    let sol = solve5(ata, atb).ok_or_else(|| {
        Error::InvalidArgument("the sphincter ring does not determine an ellipse".into())
    })?;
    let (b, cc, d, e) = (sol[0], sol[1], sol[2], sol[3]);
    // Centre: gradient zero: [2 B; B 2C] [x y]ᵀ = −[D E]ᵀ.
    let det = 4.0 * cc - b * b;
    if !(det > 0.0) {
        return Err(Error::InvalidArgument(
            "the sphincter ring is not elliptical".into(),
        ));
    }
    let x0 = (-2.0 * cc * d + b * e) / det;
    let y0 = (b * d - 2.0 * e) / det;
    Ok([
        c[0] + lf * (x0 * u[0] + y0 * v[0]),
        c[1] + lf * (x0 * u[1] + y0 * v[1]),
        c[2] + lf * (x0 * u[2] + y0 * v[2]),
    ])
}

/// Gaussian elimination with partial pivoting on a 5 × 5 system.
fn solve5(mut a: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for col in 0..5 {
        let piv = (col..5).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if !(a[piv][col].abs() > 1e-12) {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..5 {
            let f = a[r][col] / a[col][col];
            for k in col..5 {
                a[r][k] -= f * a[col][k];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 5];
    for r in (0..5).rev() {
        let s: f64 = (r + 1..5).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

/// Control-point displacements (m × 3, row-major) for contractions `w` (one per muscle,
/// each in [−1, 1]), and the indices of control points that no muscle registers.
///
/// # Errors
/// [`Error::InvalidArgument`] for a contraction outside [−1, 1] or a length mismatch.
pub fn displacements(
    muscles: &[Muscle],
    contractions: &[f64],
    control_points: &[[f64; 3]],
    fapu: f64,
) -> Result<(Vec<f64>, Vec<usize>)> {
    if contractions.len() != muscles.len() {
        return Err(Error::InvalidArgument(format!(
            "{} contractions for {} muscles",
            contractions.len(),
            muscles.len()
        )));
    }
    let mut out = vec![0.0f64; control_points.len() * 3];
    let mut registered = vec![false; control_points.len()];
    for (mu, &w) in muscles.iter().zip(contractions) {
        if !(-1.0..=1.0).contains(&w) {
            return Err(Error::InvalidArgument(format!(
                "muscle '{}': contraction {w} is outside [-1, 1]",
                mu.name()
            )));
        }
        let linear: &[LinearMuscle] = match mu {
            Muscle::Linear(l) => std::slice::from_ref(l),
            Muscle::Sphincter { radial, .. } => radial,
        };
        for l in linear {
            let dir = sub(l.bony, l.skin);
            let len = norm(dir);
            if !(len > 0.0) {
                continue;
            }
            let dv = [
                w * fapu / 10.0 * dir[0] / len,
                w * fapu / 10.0 * dir[1] / len,
                w * fapu / 10.0 * dir[2] / len,
            ];
            for (i, &p) in control_points.iter().enumerate() {
                if let Some((ri, ai)) = register(l, p) {
                    registered[i] = true;
                    let s = (ri + ai) / 2.0;
                    for a in 0..3 {
                        out[3 * i + a] += dv[a] * s;
                    }
                }
            }
        }
    }
    let unregistered = (0..control_points.len())
        .filter(|&i| !registered[i])
        .collect();
    Ok((out, unregistered))
}

/// Reads a rig (JSON, see spec/LANDMARKS.md) against vertex positions.
///
/// # Errors
/// [`Error::InvalidArgument`] naming the bad muscle entry.
pub fn parse_rig(json: &serde_json::Value, positions: &[[f64; 3]]) -> Result<Vec<Muscle>> {
    let list = json["muscles"]
        .as_array()
        .ok_or_else(|| Error::InvalidArgument("rig: no \"muscles\" array".into()))?;
    let vert = |i: usize, k: &str, e: &serde_json::Value| -> Result<[f64; 3]> {
        let v = e.as_u64().ok_or_else(|| {
            Error::InvalidArgument(format!("rig muscle {i}: \"{k}\" is not a vertex index"))
        })?;
        positions.get(v as usize).copied().ok_or_else(|| {
            Error::InvalidArgument(format!(
                "rig muscle {i}: \"{k}\" vertex {v} is out of range ({} vertices)",
                positions.len()
            ))
        })
    };
    let mut out = Vec::new();
    for (i, m) in list.iter().enumerate() {
        let name = m["name"]
            .as_str()
            .map(str::to_string)
            .unwrap_or_else(|| format!("muscle_{i}"));
        let num = |k: &str| -> Result<f64> {
            m[k].as_f64().ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "rig muscle {i} ('{name}'): \"{k}\" is missing or not a number"
                ))
            })
        };
        let (rs, rf, omega) = (num("rs")?, num("rf")?, num("omega_degrees")?.to_radians());
        if !(rs > 0.0 && rf > rs && omega > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "rig muscle {i} ('{name}'): need 0 < rs < rf and omega > 0"
            )));
        }
        match m["type"].as_str().unwrap_or("linear") {
            "linear" => out.push(Muscle::Linear(LinearMuscle {
                name,
                bony: vert(i, "bony", &m["bony"])?,
                skin: vert(i, "skin", &m["skin"])?,
                rs,
                rf,
                omega,
            })),
            "sphincter" => {
                let ring: Vec<[f64; 3]> = m["ring"]
                    .as_array()
                    .ok_or_else(|| {
                        Error::InvalidArgument(format!(
                            "rig muscle {i} ('{name}'): \"ring\" is not an array"
                        ))
                    })?
                    .iter()
                    .map(|e| vert(i, "ring", e))
                    .collect::<Result<_>>()?;
                let c = ellipse_centre(&ring)?;
                let radial = ring
                    .iter()
                    .map(|&s| LinearMuscle {
                        name: name.clone(),
                        bony: c,
                        skin: s,
                        rs,
                        rf,
                        omega,
                    })
                    .collect();
                out.push(Muscle::Sphincter { name, radial });
            }
            t => {
                return Err(Error::InvalidArgument(format!(
                    "rig muscle {i} ('{name}'): unknown type '{t}'"
                )));
            }
        }
    }
    Ok(out)
}
