//! Issue 4's end-to-end check, through the `fxz` binary, on every animated file in
//! `../shared/corpora`: encode at 0.1 % of the diagonal, verify, decode to glb (and to PC2 for
//! vertex caches), load the decoded files back with fxz's own reader and measure them
//! against the original with `fxz compare` (vertex correspondence by position and motion,
//! since the glb carries the welded surface). Every measured max error must meet the budget.

mod common;

use std::path::{Path, PathBuf};

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fxz"))
}

fn run(c: &mut Command) -> String {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        c,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The budget, and a float32 slack: the decoder's positions are f32, and reloading a glb
/// sums f32 rest and deltas in f64.
const BUDGET: f64 = 1e-3;

fn end_to_end(shared: &Path, rel: &str, dir: &Path) {
    let input = shared.join("corpora").join(rel);
    let stem = rel.replace(['/', '.'], "_");
    let fxz_file = dir.join(format!("{stem}.fxz"));
    run(bin().arg("encode").arg(&input).arg(&fxz_file).args([
        "--max-error",
        "0.1%",
        "--control-points",
        "64",
    ]));
    run(bin()
        .arg("verify")
        .arg(&fxz_file)
        .arg("--against")
        .arg(&input)
        .args(["--max-error", "0.1%"]));
    let is_cache = rel.ends_with(".pc2");
    let mut outputs = vec![dir.join(format!("{stem}.glb"))];
    if is_cache {
        outputs.push(dir.join(format!("{stem}.pc2")));
    }
    for out in &outputs {
        run(bin().arg("decode").arg(&fxz_file).arg(out));
        if out.extension().is_some_and(|e| e == "pc2") {
            continue; // measured below: a PC2 keeps the original vertex order
        }
        let a = fxz::io::read(out, None).unwrap();
        assert!(a.frame_count() > 0, "{rel}: decoded glb has no frames");
        if !is_cache {
            // The pose shown without the animation (the mesh's default weights) survives.
            let pose = |a: &fxz::io::Animation| match &a.content {
                fxz::io::Content::Targets {
                    default_weights, ..
                } => default_weights.clone(),
                fxz::io::Content::Frames { .. } => Vec::new(),
            };
            let original = fxz::io::read(&input, None).unwrap();
            assert_eq!(pose(&a), pose(&original), "{rel}: default weights");
        }
        let decoded = out;
        let j: serde_json::Value = serde_json::from_str(&run(bin()
            .arg("compare")
            .arg(&input)
            .arg(decoded)
            .arg("--json")))
        .unwrap();
        let max_rel = j["error"]["max_rel"].as_f64().unwrap();
        eprintln!(
            "{rel} → {}: max {:.4} % of the diagonal, {} unmatched",
            decoded.display(),
            100.0 * max_rel,
            j["unmatched_within_radius"]
        );
        assert_eq!(j["unmatched_within_radius"], 0, "{rel}");
        assert!(
            max_rel <= BUDGET * (1.0 + 1e-4),
            "{rel}: decoded glb is {:.4} % off",
            100.0 * max_rel
        );
    }
    if is_cache {
        // The PC2 holds file vertices in the original order: compare frame by frame.
        let pc2 = &outputs[1];
        let o = fxz::io::read(&input, None).unwrap();
        let rest = o.rest.clone();
        let frames = fxz::io::pc2::read(pc2).unwrap().frames;
        let diag = o.diagonal();
        let mut worst = 0.0f64;
        for (f, fr) in frames.iter().enumerate() {
            let want = o.frame_positions(f);
            for (i, p) in fr.iter().enumerate() {
                for a in 0..3 {
                    worst = worst.max((f64::from(p[a]) - want[3 * i + a]).abs());
                }
            }
        }
        assert_eq!(rest.len(), frames[0].len());
        assert!(
            worst <= BUDGET * (1.0 + 1e-4) * diag,
            "{rel}: decoded PC2 is {:.4} % off",
            100.0 * worst / diag
        );
    }
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("fxz-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

macro_rules! e2e {
    ($name:ident, $($rel:literal),+) => {
        #[test]
        fn $name() {
            let Some(shared) = common::shared() else {
                return;
            };
            let d = dir();
            $(end_to_end(&shared, $rel, &d);)+
        }
    };
}

e2e!(
    facecap,
    "facecap/facecap.glb",
    "facecap/facecap_plain.glb",
    "facecap/facecap_plain_sparse.glb"
);
e2e!(
    ict_facekit_expressions,
    "ict-facekit/ict_facekit_expressions.glb"
);
e2e!(ict_facecap_animation, "derived/ict_facecap_anim.glb");
e2e!(
    khronos,
    "khronos/AnimatedMorphCube/AnimatedMorphCube.gltf",
    "khronos/AnimatedMorphSphere/AnimatedMorphSphere.gltf",
    "khronos/MorphPrimitivesTest/MorphPrimitivesTest.gltf",
    "khronos/MorphStressTest/MorphStressTest.gltf",
    "khronos/SimpleMorph/SimpleMorph.gltf"
);
e2e!(
    threejs_and_peer_dev,
    "threejs/Horse.glb",
    "threejs/RobotExpressive.glb",
    "peer-dev/synth_face.glb",
    "peer-dev/synth_face_cubic.glb",
    "peer-dev/synth_face_step_sparse.glb"
);
e2e!(md2_caches, "md2/sydney_frames.pc2", "md2/faerie_frames.pc2");
e2e!(
    sequences,
    "sequences/face-poses.pc2",
    "sequences/horse-gallop.pc2",
    "sequences/chickenCrossing.pc2",
    "sequences/samba.pc2"
);

/// The JSON chunk of a glb, or the whole of a `.gltf`.
fn gltf_json(p: &Path) -> serde_json::Value {
    let b = std::fs::read(p).unwrap();
    let text = if b.starts_with(b"glTF") {
        let len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        b[20..20 + len].to_vec()
    } else {
        b
    };
    serde_json::from_slice(&text).unwrap()
}

#[test]
fn a_posed_mesh_without_animation_decodes_to_its_pose() {
    // Khronos MorphPrimitivesTest has no animation: its mesh shows target 0 at weight 0.5.
    // The decoded glb once showed the rest pose (weights 0).
    let Some(shared) = common::shared() else {
        return;
    };
    let input = shared.join("corpora/khronos/MorphPrimitivesTest/MorphPrimitivesTest.gltf");
    let want = gltf_json(&input)["meshes"][0]["weights"].clone();
    assert_eq!(
        want,
        serde_json::json!([0.5]),
        "the corpus file's own weights"
    );
    let d = dir();
    let (f, glb) = (d.join("posed.fxz"), d.join("posed.glb"));
    run(bin()
        .arg("encode")
        .arg(&input)
        .arg(&f)
        .args(["--max-error", "0.1%"]));
    let info: serde_json::Value =
        serde_json::from_str(&run(bin().arg("info").arg(&f).arg("--json"))).unwrap();
    assert_eq!(
        info["version"], "2.1",
        "a file with POSE is minor version 1"
    );
    assert_eq!(info["default_weights"], want);
    run(bin().arg("decode").arg(&f).arg(&glb));
    let got = gltf_json(&glb);
    assert_eq!(got["meshes"][0]["weights"], want);
    assert!(got.get("animations").is_none(), "no animation is made up");
    // Without default weights the file stays 2.0 (AnimatedMorphCube's are all 0).
    let cube = shared.join("corpora/khronos/AnimatedMorphCube/AnimatedMorphCube.gltf");
    run(bin()
        .arg("encode")
        .arg(&cube)
        .arg(&f)
        .args(["--max-error", "0.1%"]));
    let info: serde_json::Value =
        serde_json::from_str(&run(bin().arg("info").arg(&f).arg("--json"))).unwrap();
    assert_eq!(info["version"], "2.0");
    assert_eq!(info["default_weights"], serde_json::json!([]));
}
