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
    /// Factor on the skin attachment's displacement (1: the paper's eq. 12, `FAPU/10` at
    /// full contraction); an fxz extension so that a rig can reach visible amplitudes.
    pub strength: f64,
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
    // The in-plane axis is the farthest direction projected into the plane: a ring that is
    // not flat would otherwise get skewed axes and a centre off its symmetry plane.
    let h = dot(far, nz);
    let inplane = [far[0] - h * nz[0], far[1] - h * nz[1], far[2] - h * nz[2]];
    let li = norm(inplane);
    if !(li > 0.0) {
        return Err(Error::InvalidArgument(
            "the sphincter ring is degenerate".into(),
        ));
    }
    let u = [inplane[0] / li, inplane[1] / li, inplane[2] / li];
    let v = [
        nz[1] * u[2] - nz[2] * u[1],
        nz[2] * u[0] - nz[0] * u[2],
        nz[0] * u[1] - nz[1] * u[0],
    ];
    // Conic A x² + B xy + C y² + D x + E y + F = 0 with A + C = 1: least squares for
    // (B, C, D, E, F), scaled by the ring size for conditioning. The trace normalisation is
    // invariant under rotations and reflections of the in-plane axes, so a mirrored ring
    // gives the mirrored centre (normalising A = 1 would depend on the axis choice).
    let pts: Vec<(f64, f64)> = ring
        .iter()
        .map(|&p| (dot(sub(p, c), u) / lf, dot(sub(p, c), v) / lf))
        .collect();
    let mut ata = [[0.0f64; 5]; 5];
    let mut atb = [0.0f64; 5];
    for &(x, y) in &pts {
        let row = [x * y, y * y - x * x, x, y, 1.0];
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
    let a = 1.0 - cc;
    // Centre: gradient zero: [2A B; B 2C] [x y]ᵀ = −[D E]ᵀ.
    let det = 4.0 * a * cc - b * b;
    if !(det > 0.0) {
        return Err(Error::InvalidArgument(
            "the sphincter ring is not elliptical".into(),
        ));
    }
    let x0 = (-2.0 * cc * d + b * e) / det;
    let y0 = (b * d - 2.0 * a * e) / det;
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
            let g = w * l.strength * fapu / 10.0 / len;
            let dv = [g * dir[0], g * dir[1], g * dir[2]];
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
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "the muscles move control point {} to a non-finite position (a rig length or strength overflows)",
            i / 3
        )));
    }
    let unregistered = (0..control_points.len())
        .filter(|&i| !registered[i])
        .collect();
    Ok((out, unregistered))
}

/// Largest muscle strength a rig may give (the built-in rig's are of order 1; a strength is
/// a multiple of FAPU/10 of contraction).
pub const MAX_STRENGTH: f64 = 1e6;

/// The built-in rig (`builtin:six` on the command line): linear muscles of brows, cheeks,
/// lips and jaw and the orbicularis oris, placed by MPEG-4 feature-point names in FAPU units,
/// with the six canonical expressions. Documented in spec/LANDMARKS.md.
pub const PRESET_SIX: &str = include_str!("../corpora/rigs/mpeg4_six.json");

/// What a rig's point references resolve against.
pub struct RigFrame<'a> {
    /// Vertex positions (file vertex order).
    pub positions: &'a [[f64; 3]],
    /// Landmark names (e.g. MPEG-4 labels) → file vertex.
    pub names: &'a std::collections::HashMap<String, u32>,
    /// FAPU in model units (scales lengths of a rig with `"units": "fapu"`).
    pub fapu: f64,
}

/// A parsed rig: its muscles and its named expressions (contraction sets).
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Muscles, in file order.
    pub muscles: Vec<Muscle>,
    /// Named expressions: (name, [(muscle, contraction)]), sorted by name.
    pub expressions: Vec<(String, Vec<(String, f64)>)>,
}

impl Rig {
    /// Sets the contraction of the muscle called `name` in `w` (one entry per muscle).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an unknown muscle or a value outside [−1, 1].
    pub fn set(&self, w: &mut [f64], name: &str, value: f64) -> Result<()> {
        let j = self
            .muscles
            .iter()
            .position(|m| m.name() == name)
            .ok_or_else(|| {
                let all: Vec<&str> = self.muscles.iter().map(Muscle::name).collect();
                Error::InvalidArgument(format!(
                    "no muscle '{name}' in the rig (muscles: {})",
                    all.join(", ")
                ))
            })?;
        if !(-1.0..=1.0).contains(&value) {
            return Err(Error::InvalidArgument(format!(
                "muscle '{name}': contraction {value} is outside [-1, 1]"
            )));
        }
        w[j] = value;
        Ok(())
    }

    /// The contractions (one per muscle) of the expression called `name`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an unknown expression.
    pub fn expression(&self, name: &str) -> Result<Vec<f64>> {
        let (_, list) = self
            .expressions
            .iter()
            .find(|(n, _)| n == name)
            .ok_or_else(|| {
                let all: Vec<&str> = self.expressions.iter().map(|(n, _)| n.as_str()).collect();
                Error::InvalidArgument(format!(
                    "no expression '{name}' in the rig (expressions: {})",
                    all.join(", ")
                ))
            })?;
        let mut w = vec![0.0; self.muscles.len()];
        for (m, v) in list {
            self.set(&mut w, m, *v)?;
        }
        Ok(w)
    }
}

/// Deepest nesting of `lerp`/`plus` point expressions; hostile files cannot recurse further.
const MAX_POINT_DEPTH: usize = 8;

/// Resolves a point reference: a vertex index, a landmark name, `{"lerp": [A, B, t]}`
/// (`A + t (B − A)`) or `{"plus": [A, B, C, s]}` (`A + s (B − C)`).
fn point(
    frame: &RigFrame<'_>,
    v: &serde_json::Value,
    depth: usize,
) -> std::result::Result<[f64; 3], String> {
    if depth > MAX_POINT_DEPTH {
        return Err(format!(
            "point expressions nest deeper than {MAX_POINT_DEPTH}"
        ));
    }
    let vertex = |i: u64| {
        frame.positions.get(i as usize).copied().ok_or_else(|| {
            format!(
                "vertex {i} is out of range ({} vertices)",
                frame.positions.len()
            )
        })
    };
    if let Some(i) = v.as_u64() {
        return vertex(i);
    }
    if let Some(name) = v.as_str() {
        let i = frame
            .names
            .get(name)
            .ok_or_else(|| format!("no landmark named '{name}' in the landmarks file"))?;
        return vertex(*i as u64);
    }
    let num = |x: &serde_json::Value| x.as_f64().ok_or_else(|| format!("'{x}' is not a number"));
    if let Some(a) = v["lerp"].as_array().filter(|a| a.len() == 3) {
        let (p, q, t) = (
            point(frame, &a[0], depth + 1)?,
            point(frame, &a[1], depth + 1)?,
            num(&a[2])?,
        );
        return Ok([0, 1, 2].map(|k| p[k] + t * (q[k] - p[k])));
    }
    if let Some(a) = v["plus"].as_array().filter(|a| a.len() == 4) {
        let (p, q, r) = (
            point(frame, &a[0], depth + 1)?,
            point(frame, &a[1], depth + 1)?,
            point(frame, &a[2], depth + 1)?,
        );
        let t = num(&a[3])?;
        return Ok([0, 1, 2].map(|k| p[k] + t * (q[k] - r[k])));
    }
    Err(format!(
        "'{v}' is not a point (a vertex index, a landmark name, {{\"lerp\": [A, B, t]}} or {{\"plus\": [A, B, C, s]}})"
    ))
}

/// Reads a rig (JSON, see spec/LANDMARKS.md) against a face.
///
/// # Errors
/// [`Error::InvalidArgument`] naming the bad muscle or expression entry.
pub fn parse_rig(json: &serde_json::Value, frame: &RigFrame<'_>) -> Result<Rig> {
    let list = json["muscles"]
        .as_array()
        .ok_or_else(|| Error::InvalidArgument("rig: no \"muscles\" array".into()))?;
    let unit = match json["units"].as_str().unwrap_or("model") {
        "model" => 1.0,
        "fapu" if frame.fapu > 0.0 && frame.fapu.is_finite() => frame.fapu,
        "fapu" => {
            return Err(Error::InvalidArgument(
                "rig in FAPU units but the FAPU is not positive".into(),
            ));
        }
        u => {
            return Err(Error::InvalidArgument(format!(
                "rig: unknown \"units\" '{u}' (model or fapu)"
            )));
        }
    };
    let mut out = Vec::new();
    for (i, m) in list.iter().enumerate() {
        let name = m["name"]
            .as_str()
            .map(str::to_string)
            .unwrap_or_else(|| format!("muscle_{i}"));
        let bad = |msg: String| Error::InvalidArgument(format!("rig muscle {i} ('{name}'): {msg}"));
        let num = |k: &str| -> Result<f64> {
            m[k].as_f64()
                .ok_or_else(|| bad(format!("\"{k}\" is missing or not a number")))
        };
        let omega = num("omega_degrees")?.to_radians();
        let strength = match m.get("strength") {
            None => 1.0,
            Some(v) => v
                .as_f64()
                .filter(|x| x.is_finite() && *x > 0.0 && *x <= MAX_STRENGTH)
                .ok_or_else(|| {
                    bad(format!(
                        "\"strength\" must be a positive number up to {MAX_STRENGTH}"
                    ))
                })?,
        };
        // rs: a length, or "length" (the muscle's own length, so that the skin attachment
        // gets full influence); rf: a length, or rf_extra beyond rs.
        let zone = |bony: [f64; 3], skin: [f64; 3]| -> Result<(f64, f64)> {
            let rs = if m["rs"].as_str() == Some("length") {
                norm(sub(skin, bony))
            } else {
                num("rs")? * unit
            };
            let rf = match (m["rf"].as_f64(), m["rf_extra"].as_f64()) {
                (Some(rf), None) => rf * unit,
                (None, Some(x)) => rs + x * unit,
                _ => return Err(bad("give exactly one of \"rf\" and \"rf_extra\"".into())),
            };
            if !(rs > 0.0 && rf > rs && omega > 0.0) {
                return Err(bad(format!(
                    "need 0 < rs < rf and omega > 0 (rs {rs}, rf {rf})"
                )));
            }
            Ok((rs, rf))
        };
        let at = |k: &str, v: &serde_json::Value| -> Result<[f64; 3]> {
            point(frame, v, 0).map_err(|e| bad(format!("\"{k}\": {e}")))
        };
        match m["type"].as_str().unwrap_or("linear") {
            "linear" => {
                let (bony, skin) = (at("bony", &m["bony"])?, at("skin", &m["skin"])?);
                let (rs, rf) = zone(bony, skin)?;
                out.push(Muscle::Linear(LinearMuscle {
                    name,
                    bony,
                    skin,
                    rs,
                    rf,
                    omega,
                    strength,
                }));
            }
            "sphincter" => {
                let ring: Vec<[f64; 3]> = m["ring"]
                    .as_array()
                    .ok_or_else(|| bad("\"ring\" is not an array".into()))?
                    .iter()
                    .map(|e| at("ring", e))
                    .collect::<Result<_>>()?;
                let c = ellipse_centre(&ring).map_err(|e| bad(e.to_string()))?;
                let mut radial = Vec::with_capacity(ring.len());
                for &s in &ring {
                    let (rs, rf) = zone(c, s)?;
                    radial.push(LinearMuscle {
                        name: name.clone(),
                        bony: c,
                        skin: s,
                        rs,
                        rf,
                        omega,
                        strength,
                    });
                }
                out.push(Muscle::Sphincter { name, radial });
            }
            t => return Err(bad(format!("unknown type '{t}'"))),
        }
    }
    let mut rig = Rig {
        muscles: out,
        expressions: Vec::new(),
    };
    if let Some(ex) = json.get("expressions") {
        let ex = ex.as_object().ok_or_else(|| {
            Error::InvalidArgument("rig: \"expressions\" is not an object".into())
        })?;
        for (name, set) in ex {
            let set = set.as_object().ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "rig expression '{name}': not an object of muscle contractions"
                ))
            })?;
            let mut list = Vec::with_capacity(set.len());
            let mut w = vec![0.0; rig.muscles.len()];
            for (muscle, v) in set {
                let v = v.as_f64().ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "rig expression '{name}': '{muscle}' is not a number"
                    ))
                })?;
                rig.set(&mut w, muscle, v)
                    .map_err(|e| Error::InvalidArgument(format!("rig expression '{name}': {e}")))?;
                list.push((muscle.clone(), v));
            }
            rig.expressions.push((name.clone(), list));
        }
    }
    Ok(rig)
}
/// A face ready for a muscle rig (paper section 6): its welded surface, the landmarks'
/// control points, the fixed region (the paper's nose/forehead rule when the landmarks give
/// it, plus every component without a control point) and the basis they define.
pub struct MuscleFace {
    /// The welded surface.
    pub surface: crate::mesh::Surface,
    /// Rest positions in the mesh's file order (what rigs and landmarks index).
    pub rest: Vec<[f64; 3]>,
    /// Positions of the control points, in basis-column order.
    pub control_points: Vec<[f64; 3]>,
    /// FAPU in model units.
    pub fapu: f64,
    /// False when the landmarks name no FAPU and one tenth of the diagonal stands in.
    pub fapu_measured: bool,
    basis: crate::basis::Basis,
}

impl MuscleFace {
    /// Welds the mesh, maps the landmarks onto it and builds the basis.
    ///
    /// # Errors
    /// [`Error::Input`] naming the landmarks file for a vertex beyond the mesh; the weld's
    /// and the solver's errors.
    pub fn new(
        rest: &[[f64; 3]],
        triangles: &[[u32; 3]],
        landmarks: &crate::landmarks::Landmarks,
        energy: crate::mesh::operator::Energy,
    ) -> Result<MuscleFace> {
        use crate::solve::select::{fixed_paper, unconstrained_components};
        let surface = crate::mesh::Surface::weld(rest, triangles, &[], Default::default())?;
        let table = &surface.file_to_welded;
        let handles = landmarks.control_points_in(table)?;
        let (fapu, fapu_measured) = match landmarks.fapu(rest)? {
            Some(f) => (f, true),
            None => (crate::mesh::bbox_diagonal(rest) / 10.0, false),
        };
        let mut fixed = match landmarks.nose_forehead {
            Some((n, f)) => {
                let mut fx = fixed_paper(
                    &surface,
                    landmarks.map(n, table, "nose_tip")?,
                    landmarks.map(f, table, "forehead")?,
                )?;
                fx.retain(|v| !handles.contains(v));
                fx
            }
            None => Vec::new(),
        };
        fixed.extend(unconstrained_components(&surface, &handles));
        fixed.sort_unstable();
        fixed.dedup();
        let control_points = handles
            .iter()
            .map(|&h| surface.positions[h as usize])
            .collect();
        let basis = crate::solve::build_basis(
            &surface,
            energy,
            &crate::solve::Constraints { handles, fixed },
        )?;
        Ok(MuscleFace {
            surface,
            rest: rest.to_vec(),
            control_points,
            fapu,
            fapu_measured,
            basis,
        })
    }

    /// Parses a rig for this face (its points resolved against the landmarks' names).
    ///
    /// # Errors
    /// As [`parse_rig`].
    pub fn rig(
        &self,
        json: &serde_json::Value,
        landmarks: &crate::landmarks::Landmarks,
    ) -> Result<Rig> {
        parse_rig(
            json,
            &RigFrame {
                positions: &self.rest,
                names: &landmarks.names,
                fapu: self.fapu,
            },
        )
    }

    /// The surface displacement (welded × 3) of contractions `w` of `rig`'s muscles,
    /// `D = B · ΔP`, and the control points no muscle registers.
    ///
    /// # Errors
    /// As [`displacements`].
    pub fn pose(&self, rig: &Rig, w: &[f64]) -> Result<(Vec<[f32; 3]>, Vec<usize>)> {
        let (dp, still) = displacements(&rig.muscles, w, &self.control_points, self.fapu)?;
        let mut d = vec![0.0f64; self.surface.vertex_count() * 3];
        self.basis.apply_add(&dp, &mut d);
        Ok((
            d.chunks_exact(3)
                .map(|x| [x[0] as f32, x[1] as f32, x[2] as f32])
                .collect(),
            still,
        ))
    }

    /// A glb of named poses (welded displacements from [`MuscleFace::pose`]): one pose is a
    /// static mesh; several are morph targets, each rising and falling in its own second.
    ///
    /// # Errors
    /// The glb writer's.
    #[cfg(feature = "io")]
    pub fn glb(&self, poses: &[(String, Vec<[f32; 3]>)]) -> Result<Vec<u8>> {
        use crate::io::glb;
        let tris = &self.surface.triangles;
        if let [(_, d)] = poses {
            let pos: Vec<[f32; 3]> = self
                .surface
                .positions
                .iter()
                .zip(d)
                .map(|(p, d)| [0, 1, 2].map(|a| p[a] as f32 + d[a]))
                .collect();
            return glb::static_mesh(&pos, tris);
        }
        let k = poses.len();
        let times: Vec<f32> = (0..=2 * k).map(|t| t as f32 * 0.5).collect();
        let weights: Vec<Vec<f32>> = (0..=2 * k)
            .map(|t| {
                (0..k)
                    .map(|j| if t == 2 * j + 1 { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let names: Vec<String> = poses.iter().map(|(n, _)| n.clone()).collect();
        let targets: Vec<Vec<[f32; 3]>> = poses.iter().map(|(_, d)| d.clone()).collect();
        let pos: Vec<[f32; 3]> = self
            .surface
            .positions
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect();
        glb::write(&glb::GlbAnimation {
            positions: &pos,
            triangles: tris,
            names: &names,
            targets: &targets,
            times: &times,
            weights: &weights,
            one_hot: false,
            clips: &[],
            interpolation: "LINEAR",
            normals: true,
            normal_of: &[],
            default_weights: &[],
        })
    }
}
