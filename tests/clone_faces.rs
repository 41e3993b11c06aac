//! Cloning across faces: ICT-FaceKit's captured animation onto the MediaPipe canonical face,
//! with the 15-point correspondence in `corpora/landmarks/`. It must run, and the cloned
//! control-point motion must be the source's scaled by the FAPU ratio (and rotated by the
//! alignment): since `B'[H,:] = I`, the target's control points move by exactly `P'`.

mod common;

use fxz::encode::{EncodeOptions, encode};

fn indices(v: &serde_json::Value) -> Vec<u32> {
    v["control_points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u32)
        .collect()
}

#[test]
fn ict_onto_mediapipe_keeps_the_fapu_scaling() {
    let Some(shared) = common::shared() else {
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let src_lm = common::read_json(&root.join("corpora/landmarks/ict_facekit_15.json"));
    let tgt_lm = common::read_json(&root.join("corpora/landmarks/mediapipe_15.json"));
    let anim = fxz::io::read(
        &shared.join("corpora/ict-facekit/ict_facekit_expressions.glb"),
        None,
    )
    .unwrap();
    let opts = EncodeOptions {
        handles: Some(indices(&src_lm)),
        ..Default::default()
    };
    let (bytes, _) = encode(&anim, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();

    let mp =
        fxz::io::obj::read(&shared.join("corpora/mediapipe/canonical_face_model.obj")).unwrap();
    let tsurf =
        fxz::mesh::Surface::weld(&mp.positions, &mp.triangles, &[], Default::default()).unwrap();
    let ssurf = dec.surface().unwrap();
    let src_pos = ssurf.positions.clone();
    let src_cp: Vec<u32> = indices(&src_lm)
        .iter()
        .map(|&v| dec.model().map[v as usize])
        .collect();
    let tgt_cp: Vec<u32> = indices(&tgt_lm)
        .iter()
        .map(|&v| tsurf.file_to_welded[v as usize])
        .collect();
    let dist = |p: [f64; 3], q: [f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let fs = dist(src_pos[src_cp[0] as usize], src_pos[src_cp[1] as usize]);
    let ft = dist(
        tsurf.positions[tgt_cp[0] as usize],
        tsurf.positions[tgt_cp[1] as usize],
    );
    let src = fxz::clone::Face {
        surface: &ssurf,
        control_points: &src_cp,
        fapu: fs,
    };
    let tgt = fxz::clone::Face {
        surface: &tsurf,
        control_points: &tgt_cp,
        fapu: ft,
    };
    let cloned = fxz::clone::clone_expressions(&dec, &src, &tgt, Default::default(), &[]).unwrap();
    let fxz::io::Content::Targets { deltas, .. } = &cloned.content else {
        panic!()
    };
    assert_eq!(deltas.len(), dec.target_count());
    assert_eq!(cloned.rest.len(), 468);
    // Control-point motion: |cloned| = (FAPU_t / FAPU_s) · |source| (a rotation keeps length).
    let m = src_cp.len();
    let step = dec.model().params.step;
    let mut checked = 0;
    for (j, d) in deltas.iter().enumerate() {
        for k in 0..m {
            let q = &dec.model().params.q[(j * m + k) * 3..(j * m + k) * 3 + 3];
            let ls = (0..3)
                .map(|a| (q[a] as f64 * step).powi(2))
                .sum::<f64>()
                .sqrt();
            let c = d[tgt_cp[k] as usize];
            let lt = (0..3).map(|a| (c[a] as f64).powi(2)).sum::<f64>().sqrt();
            if ls > 1e-3 {
                assert!(
                    (lt / ls - ft / fs).abs() < 1e-4 * (ft / fs),
                    "target {j}, point {k}: ratio {} vs FAPU ratio {}",
                    lt / ls,
                    ft / fs
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 20, "only {checked} moving control points checked");
    eprintln!(
        "ICT → MediaPipe: FAPU ratio {:.4}, {checked} control-point motions checked",
        ft / fs
    );
}
