//! Helpers shared by the integration tests.
#![allow(dead_code)] // each test binary uses a different subset

use std::path::PathBuf;

/// `../shared` beside the repository, or `None` (with a printed reason) on a user's machine
/// without it. Under CI (`CI=true`) a missing `../shared` is a failure, not a skip.
pub fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if p.join("reference").is_dir() {
        return Some(p);
    }
    if std::env::var("CI").map(|v| v == "true").unwrap_or(false) {
        panic!("../shared is missing but CI=true: the shared corpora are required under CI");
    }
    eprintln!("skipping: ../shared not found beside the repository");
    None
}

pub fn read_json(p: &std::path::Path) -> serde_json::Value {
    let s = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&s).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub fn mat(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|r| {
            r.as_array()
                .expect("row")
                .iter()
                .map(|x| x.as_f64().expect("number"))
                .collect()
        })
        .collect()
}

pub fn ints(v: &serde_json::Value) -> Vec<u32> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_u64().expect("int") as u32)
        .collect()
}

/// The welded surface stored in `reference/<case>/mesh.json`, in its own vertex order
/// (welding disabled: the oracle's indices must stay valid).
pub fn reference_surface(dir: &std::path::Path) -> fxz::mesh::Surface {
    let mesh = read_json(&dir.join("mesh.json"));
    let v: Vec<[f64; 3]> = mat(&mesh["vertices"])
        .iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect();
    let t: Vec<[u32; 3]> = mat(&mesh["triangles"])
        .iter()
        .map(|r| [r[0] as u32, r[1] as u32, r[2] as u32])
        .collect();
    let opts = fxz::mesh::WeldOptions {
        disabled: true,
        ..Default::default()
    };
    fxz::mesh::Surface::weld(&v, &t, &[], opts).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// The decoder's max error against the input over every frame, measured by the tests' own
/// loop (not the encoder's report).
pub fn true_max_error(a: &fxz::io::Animation, d: &fxz::Decoder) -> f64 {
    let same: Vec<u32> = (0..a.vertex_count() as u32).collect();
    true_max_error_through(a, d, &same)
}

/// [`true_max_error`] with input vertex r measured against decoded vertex `of[r]`.
pub fn true_max_error_through(a: &fxz::io::Animation, d: &fxz::Decoder, of: &[u32]) -> f64 {
    let mut worst = 0.0f64;
    let mut buf = vec![0.0f32; d.vertex_count() * 3];
    for f in 0..a.frame_count() {
        d.decode_frame(f, &mut buf).unwrap();
        let want = a.frame_positions(f);
        for (p, &o) in want.chunks_exact(3).zip(of) {
            let q = &buf[3 * o as usize..3 * o as usize + 3];
            let e2: f64 = (0..3).map(|k| (p[k] - f64::from(q[k])).powi(2)).sum();
            worst = worst.max(e2.sqrt());
        }
    }
    worst
}

/// The synthetic face with its vertices in a fixed scrambled order (vertex i is the face's
/// vertex `i · k mod n`, k the first number from 7919 coprime with n): an order that is
/// neither its triangles' first use nor the connectivity coder's, so keeping it costs a map.
pub fn scrambled_face() -> fxz::io::Animation {
    let face = fxz::synth::face();
    let n = face.vertex_count();
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let k = (7919..).find(|&s| gcd(s, n) == 1).unwrap();
    let order: Vec<u32> = (0..n).map(|i| (i * k % n) as u32).collect();
    face.reordered(&order)
}

/// The synthetic face's weight animation as a vertex cache (30 fps), every frame quantised
/// to 8 bits over its own bounding box as MD2 stores it: what lattice mode (spec §4.12)
/// reproduces exactly.
pub fn md2_like_face() -> fxz::io::Animation {
    let a = fxz::synth::face();
    let frames: Vec<Vec<[f32; 3]>> = (0..a.frame_count())
        .map(|f| {
            a.frame_positions(f)
                .chunks_exact(3)
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect()
        })
        .collect();
    let times = (0..frames.len()).map(|f| f as f64 / 30.0).collect();
    let cache = fxz::io::Animation {
        content: fxz::io::Content::Frames { times, frames },
        ..a
    };
    fxz::synth::per_frame_quantised(&cache, 255)
}
