//! The FXZ_morph_compression extension (spec/FXZ_morph_compression.md): `pack` drops the
//! target bytes and carries a payload within the error bound, a reader without the
//! extension refuses to mistake the zero fallback for the targets, and `unpack` restores
//! float targets within the bound.

mod common;

use fxz::io::gltf::{FXZ_EXTENSION, Options};
use fxz::io::{Animation, Content};
use std::process::Command;

fn deltas(a: &Animation) -> &Vec<Vec<[f32; 3]>> {
    match &a.content {
        Content::Targets { deltas, .. } => deltas,
        Content::Frames { .. } => panic!("targets expected"),
    }
}

/// Largest per-vertex distance between two animations' targets.
fn worst_target_difference(a: &Animation, b: &Animation) -> f64 {
    let (da, db) = (deltas(a), deltas(b));
    assert_eq!(da.len(), db.len());
    let mut worst = 0.0f64;
    for (x, y) in da.iter().zip(db) {
        assert_eq!(x.len(), y.len());
        for (p, q) in x.iter().zip(y) {
            let d = (0..3)
                .map(|k| f64::from(p[k] - q[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn pack_and_unpack_round_trip_within_the_bound() {
    let a = fxz::synth::mini(false);
    let glb = fxz::io::glb::from_animation(&a).unwrap();
    let opts = Options {
        mesh_space: true,
        ..Default::default()
    };
    let read = fxz::io::gltf::parse(&glb, None, "mini.glb", &opts).unwrap();
    let mut targets_only = read.clone();
    if let Content::Targets { times, weights, .. } = &mut targets_only.content {
        times.clear();
        weights.clear();
    }
    let bound = 1e-3 * read.diagonal();
    let enc = fxz::encode::EncodeOptions {
        max_error: Some(bound),
        control_points: Some(8),
        mode: Some(fxz::format::Mode::Expressions),
        ..Default::default()
    };
    let (payload, _) = fxz::encode::encode(&targets_only, &enc, |_| {}).unwrap();
    let packed = fxz::pack::pack(
        &glb,
        "mini.glb",
        &opts,
        &payload,
        fxz::pack::NormalTargets::Derived,
    )
    .unwrap();
    // The old target bytes are gone: the packed asset is the original without them, plus
    // the payload (and alignment).
    let target_bytes: usize = deltas(&read).iter().map(|d| 12 * d.len()).sum();
    assert!(
        packed.len() + target_bytes <= glb.len() + payload.len() + 64,
        "packed {} bytes, original {} with {} of targets, payload {}",
        packed.len(),
        glb.len(),
        target_bytes,
        payload.len()
    );
    let e = fxz::io::gltf::parse(&packed, None, "packed.glb", &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains(FXZ_EXTENSION) && e.contains("unpack"), "{e}");
    let (_, inner) = fxz::pack::payload(&packed, "packed.glb", &opts)
        .unwrap()
        .expect("a payload");
    assert_eq!(inner, payload);
    let plain = fxz::pack::unpack(&packed, "packed.glb", &Options::default()).unwrap();
    assert!(
        fxz::pack::payload(&plain, "plain.glb", &opts)
            .unwrap()
            .is_none()
    );
    let back = fxz::io::gltf::parse(&plain, None, "plain.glb", &opts).unwrap();
    let worst = worst_target_difference(&read, &back);
    assert!(
        worst <= bound * 1.0001,
        "targets differ by {worst}, bound {bound}"
    );
    // Animations survive untouched.
    let (Content::Targets { times: t0, .. }, Content::Targets { times: t1, .. }) =
        (&read.content, &back.content)
    else {
        unreachable!()
    };
    assert_eq!(t0, t1);
    // Packing twice, or a payload of another mesh, is refused.
    assert!(
        fxz::pack::pack(
            &packed,
            "p",
            &opts,
            &payload,
            fxz::pack::NormalTargets::Kept
        )
        .is_err()
    );
    let other = fxz::encode::encode(&fxz::synth::mini(true), &Default::default(), |_| {})
        .unwrap()
        .0;
    assert!(fxz::pack::pack(&glb, "m", &opts, &other, fxz::pack::NormalTargets::Kept).is_err());
}

#[test]
fn fxz_pack_then_decode_restores_a_real_asset() {
    let Some(shared) = common::shared() else {
        return;
    };
    let src = shared.join("corpora/facecap/facecap_plain.glb");
    let dir = std::env::temp_dir().join(format!("fxz-pack-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (packed, plain) = (dir.join("packed.glb"), dir.join("plain.glb"));
    let bin = env!("CARGO_BIN_EXE_fxz");
    let r = Command::new(bin)
        .args(["pack"])
        .arg(&src)
        .arg(&packed)
        .args(["--control-points", "64"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = Command::new(bin)
        .arg("decode")
        .arg(&packed)
        .arg(&plain)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let opts = Options {
        mesh_space: true,
        ..Default::default()
    };
    let orig = fxz::io::gltf::read(&src, &opts).unwrap();
    let back = fxz::io::gltf::read(&plain, &opts).unwrap();
    let worst = worst_target_difference(&orig, &back);
    let bound = 0.0005 * orig.diagonal();
    assert!(worst <= bound * 1.0001, "{worst} > {bound}");
    let (a, b) = (
        std::fs::metadata(&src).unwrap().len(),
        std::fs::metadata(&packed).unwrap().len(),
    );
    assert!(b * 4 < a, "packed {b} bytes from {a}");
}
