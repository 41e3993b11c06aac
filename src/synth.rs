//! The embedded default input: a small synthetic face with an animation, generated
//! deterministically (no downloaded data). A curved grid with a nose, a mouth that is a cut
//! (upper and lower lip vertices share rest positions and part when the jaw opens), a UV-style
//! seam of duplicated vertices that move together (welding must merge them), and seven
//! smooth targets driven by a 3-second, 30 fps weight animation.

use crate::animation::{Animation, Content};

const ROWS: usize = 36;
const COLS: usize = 33;
const MOUTH_ROW: usize = 10;

fn bump(u: f64, v: f64, cu: f64, cv: f64, r2: f64) -> f64 {
    (-((u - cu).powi(2) + (v - cv).powi(2)) / r2).exp()
}

fn smoothstep(x: f64) -> f64 {
    let t = x.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Builds the synthetic face.
pub fn face() -> Animation {
    let mut uv = Vec::new();
    let mut lower = Vec::new();
    let id = |r: usize, c: usize| r * COLS + c;
    for r in 0..ROWS {
        for c in 0..COLS {
            uv.push((
                2.0 * c as f64 / (COLS - 1) as f64 - 1.0,
                2.0 * r as f64 / (ROWS - 1) as f64 - 1.0,
            ));
            lower.push(false);
        }
    }
    let vm = uv[id(MOUTH_ROW, 0)].1;
    // Lower-lip copies of the mouth row's inner vertices.
    let slit_u: Vec<bool> = (0..COLS)
        .map(|c| uv[id(MOUTH_ROW, c)].0.abs() < 0.36)
        .collect();
    let slit = |c: usize| slit_u[c];
    let mut lip_copy = vec![usize::MAX; COLS];
    for c in 1..COLS - 1 {
        if slit(c) && slit(c - 1) && slit(c + 1) {
            lip_copy[c] = uv.len();
            uv.push(uv[id(MOUTH_ROW, c)]);
            lower.push(true);
        }
    }
    // Seam copies of the centre column (rows above the mouth), used by triangles to its right.
    let centre = COLS / 2;
    let mut seam_copy = vec![usize::MAX; ROWS];
    for r in MOUTH_ROW + 1..ROWS {
        seam_copy[r] = uv.len();
        uv.push(uv[id(r, centre)]);
        lower.push(false);
    }
    let mut tris: Vec<[u32; 3]> = Vec::new();
    for r in 0..ROWS - 1 {
        for c in 0..COLS - 1 {
            let mut q = [id(r, c), id(r, c + 1), id(r + 1, c + 1), id(r + 1, c)];
            // Quads below the mouth row use the lower-lip copies on their top edge.
            if r + 1 == MOUTH_ROW {
                for k in [2, 3] {
                    let cc = if k == 2 { c + 1 } else { c };
                    if lip_copy[cc] != usize::MAX {
                        q[k] = lip_copy[cc];
                    }
                }
            }
            // Quads right of the centre column use the seam copies.
            if c == centre && r > MOUTH_ROW {
                q[0] = seam_copy[r];
            }
            if c == centre && r + 1 > MOUTH_ROW {
                q[3] = seam_copy[r + 1];
            }
            let q: Vec<u32> = q.iter().map(|&x| x as u32).collect();
            tris.push([q[0], q[1], q[2]]);
            tris.push([q[0], q[2], q[3]]);
        }
    }
    let rest: Vec<[f64; 3]> = uv
        .iter()
        .map(|&(u, v)| {
            let z = (1.0 - 0.45 * u * u - 0.3 * v * v).max(0.05).sqrt()
                + 0.22 * bump(u, v, 0.0, 0.05, 0.015);
            [0.8 * u, v, z]
        })
        .collect();
    let names: Vec<String> = [
        "jawOpen",
        "smile_L",
        "smile_R",
        "browUp",
        "blink_L",
        "blink_R",
        "cheekPuff",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut deltas = vec![Vec::with_capacity(uv.len()); names.len()];
    for (i, &(u, v)) in uv.iter().enumerate() {
        let below = if lower[i] {
            1.0
        } else {
            smoothstep((vm - v) / 0.2)
        };
        let g = (-u * u / 0.3).exp();
        let jaw = [0.0, -0.18 * below * g, -0.05 * below * g];
        let s_l = bump(u, v, 0.33, vm, 0.02);
        let s_r = bump(u, v, -0.33, vm, 0.02);
        let brow = (-(v - 0.6f64).powi(2) / 0.02).exp() * smoothstep((0.75 - u.abs()) / 0.2);
        let b_l = bump(u, v, 0.35, 0.3, 0.008);
        let b_r = bump(u, v, -0.35, 0.3, 0.008);
        let puff = bump(u.abs(), v, 0.45, -0.2, 0.03);
        let f = |x: [f64; 3]| [x[0] as f32, x[1] as f32, x[2] as f32];
        deltas[0].push(f(jaw));
        deltas[1].push(f([0.05 * s_l, 0.06 * s_l, -0.02 * s_l]));
        deltas[2].push(f([-0.05 * s_r, 0.06 * s_r, -0.02 * s_r]));
        deltas[3].push(f([0.0, 0.06 * brow, 0.01 * brow]));
        deltas[4].push(f([0.0, -0.04 * b_l, -0.01 * b_l]));
        deltas[5].push(f([0.0, -0.04 * b_r, -0.01 * b_r]));
        deltas[6].push(f([0.03 * u.signum() * puff, 0.0, 0.06 * puff]));
    }
    let frames = 90;
    let times: Vec<f64> = (0..frames).map(|f| f as f64 / 30.0).collect();
    let weights: Vec<Vec<f32>> = (0..frames)
        .map(|f| {
            let t = f as f64 / 30.0;
            let s =
                |p: f64, ph: f64| (0.5 - 0.5 * (std::f64::consts::TAU * t / p + ph).cos()) as f32;
            vec![
                s(1.5, 0.0),
                s(3.0, 0.5),
                s(3.0, 0.9),
                s(1.0, 0.3),
                s(0.75, 0.0).powi(4),
                s(0.75, 0.1).powi(4),
                s(3.0, 2.0) * 0.7,
            ]
        })
        .collect();
    Animation {
        source: "synthetic face".into(),
        rest,
        triangles: tris,
        content: Content::Targets {
            names,
            deltas,
            times,
            weights,
            interpolation: crate::format::Interpolation::Linear,
            clips: Vec::new(),
            default_weights: Vec::new(),
        },
    }
}

/// MPEG-4 feature points of [`face`] (file vertex indices), for the built-in muscle rig:
/// eye corners (3.7, 3.8, 3.11, 3.12), brows (4.1–4.6), outer lip contour (8.1–8.8), chin
/// (2.1), nose tip (9.3) and bridge (9.15). The face's left (MPEG-4 "left") is +x. Lower-lip
/// points are the lower lip's own vertices (the mouth is a cut), so the jaw can part them.
pub fn face_landmarks() -> Vec<(&'static str, u32)> {
    let grid = |u: f64, v: f64| -> u32 {
        let c = ((u + 1.0) * (COLS - 1) as f64 / 2.0).round() as usize;
        let r = ((v + 1.0) * (ROWS - 1) as f64 / 2.0).round() as usize;
        (r.min(ROWS - 1) * COLS + c.min(COLS - 1)) as u32
    };
    let vm = 2.0 * MOUTH_ROW as f64 / (ROWS - 1) as f64 - 1.0;
    let row = 2.0 / (ROWS - 1) as f64;
    vec![
        ("3.11", grid(0.22, 0.3)),
        ("3.12", grid(-0.22, 0.3)),
        ("3.7", grid(0.5, 0.3)),
        ("3.8", grid(-0.5, 0.3)),
        ("4.1", grid(0.16, 0.6)),
        ("4.2", grid(-0.16, 0.6)),
        ("4.3", grid(0.35, 0.62)),
        ("4.4", grid(-0.35, 0.62)),
        ("4.5", grid(0.55, 0.6)),
        ("4.6", grid(-0.55, 0.6)),
        ("8.1", grid(0.0, vm + row)),
        ("8.2", grid(0.0, vm - row)),
        ("8.3", grid(0.38, vm)),
        ("8.4", grid(-0.38, vm)),
        ("8.5", grid(0.19, vm + row)),
        ("8.6", grid(-0.19, vm + row)),
        ("8.7", grid(0.19, vm - row)),
        ("8.8", grid(-0.19, vm - row)),
        ("2.1", grid(0.0, -0.88)),
        ("9.3", grid(0.0, 0.05)),
        ("9.15", grid(0.0, 0.37)),
    ]
}

/// [`face_landmarks`] as a landmarks file (spec/LANDMARKS.md), with the ES pair, nose tip and
/// forehead centre.
pub fn face_landmarks_json() -> String {
    let lm = face_landmarks();
    let find = |n: &str| lm.iter().find(|(k, _)| *k == n).map_or(0, |&(_, v)| v);
    let entries: Vec<String> = lm
        .iter()
        .map(|(n, v)| format!("    {{\"vertex\": {v}, \"name\": \"{n}\"}}"))
        .collect();
    let forehead =
        (((0.85 + 1.0) * (ROWS - 1) as f64 / 2.0).round() as usize * COLS + COLS / 2) as u32;
    format!(
        "{{\n  \"control_points\": [\n{}\n  ],\n  \"es\": [{}, {}],\n  \"nose_tip\": {},\n  \"forehead\": {}\n}}\n",
        entries.join(",\n"),
        find("3.12"),
        find("3.11"),
        find("9.3"),
        forehead
    )
}

/// A tiny face-like patch for spec vectors and exhaustive corruption tests: a curved 6 × 5
/// grid, 3 targets and 5 keys (or, with `frames`, the same motion as a 5-frame cache).
pub fn mini(frames: bool) -> Animation {
    let (w, h) = (6usize, 5usize);
    let mut rest = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let (u, v) = (
                i as f64 / (w - 1) as f64 - 0.5,
                j as f64 / (h - 1) as f64 - 0.5,
            );
            rest.push([u, v, 0.3 - 0.4 * (u * u + v * v)]);
        }
    }
    let mut tris = Vec::new();
    for j in 0..h - 1 {
        for i in 0..w - 1 {
            let a = (j * w + i) as u32;
            tris.push([a, a + 1, a + 1 + w as u32]);
            tris.push([a, a + 1 + w as u32, a + w as u32]);
        }
    }
    let deltas: Vec<Vec<[f32; 3]>> = (0..3)
        .map(|k| {
            rest.iter()
                .map(|p| {
                    let (u, v) = (p[0], p[1]);
                    let x = match k {
                        0 => [0.0, -0.1 * (0.5 - v) * (1.0 - 4.0 * u * u), 0.0],
                        1 => [
                            0.05 * bump(u, v, 0.3, -0.2, 0.05),
                            0.05 * bump(u, v, 0.3, -0.2, 0.05),
                            0.0,
                        ],
                        _ => [0.0, 0.0, 0.08 * bump(u, v, 0.0, 0.2, 0.04)],
                    };
                    [x[0] as f32, x[1] as f32, x[2] as f32]
                })
                .collect()
        })
        .collect();
    let times: Vec<f64> = (0..5).map(|f| f as f64 * 0.25).collect();
    let weights: Vec<Vec<f32>> = (0..5)
        .map(|f| {
            vec![
                f as f32 / 4.0,
                1.0 - f as f32 / 4.0,
                if f % 2 == 0 { 0.5 } else { -0.25 },
            ]
        })
        .collect();
    let anim = Animation {
        source: "mini".into(),
        rest,
        triangles: tris,
        content: Content::Targets {
            names: vec!["open".into(), "smile".into(), "puff".into()],
            deltas,
            times: times.clone(),
            weights,
            interpolation: crate::format::Interpolation::Linear,
            clips: Vec::new(),
            default_weights: Vec::new(),
        },
    };
    if !frames {
        return anim;
    }
    let frames: Vec<Vec<[f32; 3]>> = (0..anim.frame_count())
        .map(|f| {
            anim.frame_positions(f)
                .chunks_exact(3)
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect()
        })
        .collect();
    Animation {
        content: Content::Frames { times, frames },
        ..anim
    }
}

/// [`mini`] with `keys` keys at 30 fps whose weight tracks are irregular, as captured ones
/// are (a fixed generator's values in [0, 1), not a curve an extrapolating predictor would
/// follow), and whose third target moves with the second: its weight is the second's within
/// `spread / 2`, as a face's left and right targets move together.
pub fn mini_partnered(keys: usize, spread: f32) -> Animation {
    let mut anim = mini(false);
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed % 1000) as f32 / 1000.0
    };
    if let Content::Targets { times, weights, .. } = &mut anim.content {
        *times = (0..keys).map(|f| f as f64 / 30.0).collect();
        *weights = (0..keys)
            .map(|_| {
                let (a, b, jitter) = (next(), next(), next());
                vec![a, b, b + spread * (jitter - 0.5)]
            })
            .collect();
    }
    anim
}

/// A vertex cache with every frame quantised as MD2 stores it: each axis on `levels` steps
/// over that frame's own bounding box (`byte · scale + translate` in binary32), the kind of
/// source lattice mode (spec §4.12) reproduces exactly. Other content is returned unchanged.
pub fn per_frame_quantised(anim: &Animation, levels: u32) -> Animation {
    let Content::Frames { times, frames } = &anim.content else {
        return anim.clone();
    };
    let top = levels.max(1) as f32;
    let frames = frames
        .iter()
        .map(|f| {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in f {
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
            let scale: [f32; 3] = std::array::from_fn(|a| (hi[a] - lo[a]).max(1e-6) / top);
            f.iter()
                .map(|p| {
                    std::array::from_fn(|a| ((p[a] - lo[a]) / scale[a]).round() * scale[a] + lo[a])
                })
                .collect()
        })
        .collect();
    Animation {
        content: Content::Frames {
            times: times.clone(),
            frames,
        },
        ..anim.clone()
    }
}
