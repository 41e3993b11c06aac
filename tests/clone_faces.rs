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
        .map(|&v| dec.file_model().map[v as usize])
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
    let step = dec.file_model().params.step;
    let mut checked = 0;
    for (j, d) in deltas.iter().enumerate() {
        for k in 0..m {
            let q = &dec.file_model().params.q[(j * m + k) * 3..(j * m + k) * 3 + 3];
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

/// Nearest vertex of `pos` to `p` (brute force: a few hundred queries).
fn nearest(pos: &[[f64; 3]], p: [f64; 3]) -> u32 {
    let d2 = |q: &[f64; 3]| (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f64>();
    (0..pos.len())
        .min_by(|&a, &b| d2(&pos[a]).total_cmp(&d2(&pos[b])))
        .unwrap_or(0) as u32
}

#[test]
fn ict_onto_its_own_decimated_mesh_matches_the_resampled_targets() {
    // Issue check, cloning with ground truth: ICT-FaceKit's 55 expressions cloned onto a
    // re-meshed copy of the same face (meshoptimizer's simplifier at half the triangles:
    // another vertex count, another connectivity, vertices renumbered), control points matched
    // by nearest vertex. The truth is ICT's own targets resampled onto that mesh (a decimated
    // mesh keeps a subset of the vertices, so resampling is exact). The clone carries only the
    // parametric part B'P', so the fair yardstick is the source's own parametric error B P on
    // the same vertices: the clone must come close to it.
    let Some(shared) = common::shared() else {
        return;
    };
    let anim = fxz::io::read(
        &shared.join("corpora/ict-facekit/ict_facekit_expressions.glb"),
        None,
    )
    .unwrap();
    let fxz::io::Content::Targets { deltas: truth, .. } = &anim.content else {
        panic!("targets expected")
    };
    let opts = EncodeOptions {
        control_points: Some(128),
        ..Default::default()
    };
    let (bytes, _) = encode(&anim, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    let ssurf = dec.surface().unwrap();
    // Kept by the simplifier: the nearest vertex is the control point itself, which isolates
    // what the new connectivity does to the basis.
    let (rc, rf) = clone_onto_decimated(&dec, &ssurf, truth, true);
    assert!(rc.is_finite() && rf > 0.0);
    assert!(
        rc <= 2.0 * rf,
        "cloned targets are {:.2} % off the resampled truth, the source's own fit {:.2} %",
        100.0 * rc,
        100.0 * rf
    );
    // Free decimation: a third of the control points lose their vertex and move to the
    // nearest free one (across the lips, sometimes). Reported; it must still beat not
    // moving at all by a wide margin.
    let (rc2, _) = clone_onto_decimated(&dec, &ssurf, truth, false);
    assert!(rc2 < 0.6, "free decimation: clone {:.2} % off", 100.0 * rc2);
}

/// Clones `dec`'s targets onto a copy of `ssurf` simplified to half its triangles, with the
/// control points locked in the simplifier or not; returns the relative RMS error of the
/// clone and of the source's own parametric reconstruction, over the kept vertices.
fn clone_onto_decimated(
    dec: &fxz::Decoder,
    ssurf: &fxz::mesh::Surface,
    truth: &[Vec<[f32; 3]>],
    lock: bool,
) -> (f64, f64) {
    let n = ssurf.vertex_count();
    let mut welded_to_file = vec![0usize; n];
    for (f, &w) in dec.file_model().map.iter().enumerate() {
        welded_to_file[w as usize] = f;
    }

    // The re-meshed copy.
    let flat: Vec<u32> = ssurf.triangles.iter().flatten().copied().collect();
    let pos32: Vec<f32> = ssurf
        .positions
        .iter()
        .flat_map(|p| p.map(|x| x as f32))
        .collect();
    let adapter =
        meshopt::VertexDataAdapter::new(bytemuck_bytes(&pos32), 12, 0).expect("vertex adapter");
    let mut locks = vec![meshopt::SimplifyVertex::empty(); n];
    if lock {
        for &h in &dec.file_model().handles {
            locks[h as usize] = meshopt::SimplifyVertex::Lock;
        }
    }
    let simplified = meshopt::simplify_with_locks(
        &flat,
        &adapter,
        &locks,
        flat.len() / 2,
        0.02,
        meshopt::SimplifyOptions::None,
        None,
    );
    let mut new_id = vec![u32::MAX; n];
    let mut from = Vec::new();
    let mut tris = Vec::new();
    for t in simplified.chunks_exact(3) {
        let tri = [0, 1, 2].map(|k| {
            let v = t[k] as usize;
            if new_id[v] == u32::MAX {
                new_id[v] = from.len() as u32;
                from.push(v);
            }
            new_id[v]
        });
        tris.push(tri);
    }
    let tpos: Vec<[f64; 3]> = from.iter().map(|&v| ssurf.positions[v]).collect();
    let tsurf = fxz::mesh::Surface::weld(
        &tpos,
        &tris,
        &[],
        fxz::mesh::WeldOptions {
            disabled: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(tsurf.vertex_count() < n * 3 / 4 && tsurf.triangles.len() < ssurf.triangles.len());

    let src_cp = dec.file_model().handles.clone();
    // Nearest vertex not already taken: two control points may share a nearest vertex once
    // the mesh is coarser.
    let mut taken = vec![false; tsurf.vertex_count()];
    let tgt_cp: Vec<u32> = src_cp
        .iter()
        .map(|&h| {
            let p = ssurf.positions[h as usize];
            let free: Vec<[f64; 3]> = tsurf
                .positions
                .iter()
                .zip(&taken)
                .map(|(q, &t)| if t { [f64::INFINITY; 3] } else { *q })
                .collect();
            let v = nearest(&free, p);
            taken[v as usize] = true;
            v
        })
        .collect();
    let moved = src_cp
        .iter()
        .zip(&tgt_cp)
        .filter(|&(&s, &t)| from[t as usize] != s as usize)
        .count();
    // ES from ICT's inner eye corners (68-point 39 and 42).
    let es = |pos: &[[f64; 3]], a: usize, b: usize| {
        (0..3)
            .map(|k| (pos[a][k] - pos[b][k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let (ea, eb) = (
        dec.file_model().map[1528] as usize,
        dec.file_model().map[3742] as usize,
    );
    let (ta, tb) = (
        nearest(&tsurf.positions, ssurf.positions[ea]) as usize,
        nearest(&tsurf.positions, ssurf.positions[eb]) as usize,
    );
    let src = fxz::clone::Face {
        surface: ssurf,
        control_points: &src_cp,
        fapu: es(&ssurf.positions, ea, eb),
    };
    let tgt = fxz::clone::Face {
        surface: &tsurf,
        control_points: &tgt_cp,
        fapu: es(&tsurf.positions, ta, tb),
    };
    let fixed: Vec<u32> = dec
        .file_model()
        .fixed
        .iter()
        .filter_map(|&f| Some(new_id[f as usize]).filter(|&t| t != u32::MAX))
        .filter(|t| !tgt_cp.contains(t))
        .collect();
    let cloned =
        fxz::clone::clone_expressions(dec, &src, &tgt, Default::default(), &fixed).unwrap();
    let fxz::io::Content::Targets { deltas, names, .. } = &cloned.content else {
        panic!("targets expected")
    };

    let m = src_cp.len();
    let step = dec.file_model().params.step;
    let (mut clone_sq, mut fit_sq, mut size_sq) = (0.0f64, 0.0f64, 0.0f64);
    let mut worst_ratio: (f64, String) = (0.0, String::new());
    let mut lines = Vec::new();
    for (j, d) in deltas.iter().enumerate() {
        let p: Vec<f64> = dec.file_model().params.q[j * m * 3..(j + 1) * m * 3]
            .iter()
            .map(|&q| q as f64 * step)
            .collect();
        let mut bp = vec![0.0; n * 3];
        dec.basis().unwrap().apply_add(&p, &mut bp);
        let (mut ce, mut fe, mut sz) = (0.0f64, 0.0f64, 0.0f64);
        for (t, &v) in from.iter().enumerate() {
            let want = truth[j][welded_to_file[v]];
            for a in 0..3 {
                let w = want[a] as f64;
                ce += (d[t][a] as f64 - w).powi(2);
                fe += (bp[3 * v + a] - w).powi(2);
                sz += w * w;
            }
        }
        clone_sq += ce;
        fit_sq += fe;
        size_sq += sz;
        if sz > 0.0 {
            let (rc, rf) = ((ce / sz).sqrt(), (fe / sz).sqrt());
            lines.push(format!(
                "{:>24} clone {:6.2} %  source fit {:6.2} %",
                names[j],
                100.0 * rc,
                100.0 * rf
            ));
            if rc - rf > worst_ratio.0 {
                worst_ratio = (rc - rf, names[j].clone());
            }
        }
    }
    let (rc, rf) = ((clone_sq / size_sq).sqrt(), (fit_sq / size_sq).sqrt());
    eprintln!(
        "ICT → decimated ICT (locked control points: {lock}; {} → {} vertices, {} of {m} control points moved to a neighbour, FAPU ratio {:.4}):\n{}\nall targets: clone {:.2} %, source fit {:.2} % (relative RMS)",
        n,
        tsurf.vertex_count(),
        moved,
        tgt.fapu / src.fapu,
        lines.join("\n"),
        100.0 * rc,
        100.0 * rf
    );
    (rc, rf)
}

fn bytemuck_bytes(v: &[f32]) -> &[u8] {
    // Little-endian layout is what VertexDataAdapter reads; f32 has no padding.
    // SAFETY: a [f32] is valid as bytes of the same total length and alignment 1.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}
