//! The muscle model: RI and AI against hand-computed values, the ellipse centre of a ring,
//! zero contraction gives the rest face, and a symmetric rig on a mirrored face gives
//! mirrored results.

use fxz::muscle::{
    LinearMuscle, Muscle, angular_influence, displacements, ellipse_centre, radial_influence,
    register,
};
use std::f64::consts::FRAC_1_SQRT_2;

#[test]
fn radial_and_angular_influence_by_hand() {
    // rs = 1, rf = 3: RI(0) = cos(π/2) = 0, RI(0.5) = cos(π/4), RI(1) = 1,
    // RI(2) = cos(π/4), RI(3) = 0, RI(3.5) = 0.
    let ri = |r| radial_influence(r, 1.0, 3.0);
    assert!(ri(0.0).abs() < 1e-15);
    assert!((ri(0.5) - FRAC_1_SQRT_2).abs() < 1e-15);
    assert!((ri(1.0) - 1.0).abs() < 1e-15);
    assert!((ri(2.0) - FRAC_1_SQRT_2).abs() < 1e-15);
    assert!(ri(3.0).abs() < 1e-15);
    assert_eq!(ri(3.5), 0.0);
    // Ω = 60°: AI(0) = 1, AI(30°) = cos(π/4), AI(60°) = 0, beyond 0.
    let om = 60f64.to_radians();
    assert!((angular_influence(0.0, om) - 1.0).abs() < 1e-15);
    assert!((angular_influence(30f64.to_radians(), om) - FRAC_1_SQRT_2).abs() < 1e-15);
    assert!(angular_influence(om, om).abs() < 1e-15);
    assert_eq!(angular_influence(61f64.to_radians(), om), 0.0);
}

fn muscle(bony: [f64; 3], skin: [f64; 3]) -> LinearMuscle {
    LinearMuscle {
        name: "m".into(),
        bony,
        skin,
        rs: 1.0,
        rf: 3.0,
        omega: 60f64.to_radians(),
        strength: 1.0,
    }
}

#[test]
fn registration_and_displacement_by_hand() {
    let m = muscle([0.0, 0.0, 0.0], [2.0, 0.0, 0.0]);
    // A point at distance 2 and 30° off the axis: RI = AI = cos(π/4).
    let p = [
        2.0 * 30f64.to_radians().cos(),
        2.0 * 30f64.to_radians().sin(),
        0.0,
    ];
    let (ri, ai) = register(&m, p).unwrap();
    assert!((ri - FRAC_1_SQRT_2).abs() < 1e-12 && (ai - FRAC_1_SQRT_2).abs() < 1e-12);
    assert!(
        register(&m, [-1.0, 0.0, 0.0]).is_none(),
        "behind the bony attachment"
    );
    assert!(register(&m, [4.0, 0.0, 0.0]).is_none(), "beyond rf");
    // w = 1, FAPU = 10: dv = 1 · (10/10) · m̂ with m̂ from skin to bone = (−1, 0, 0);
    // df = dv · (RI + AI)/2 = −cos(π/4) along x.
    let (d, unreg) =
        displacements(&[Muscle::Linear(m)], &[1.0], &[p, [5.0, 5.0, 5.0]], 10.0).unwrap();
    assert!((d[0] + FRAC_1_SQRT_2).abs() < 1e-12 && d[1].abs() < 1e-15 && d[2].abs() < 1e-15);
    assert_eq!(&d[3..], &[0.0, 0.0, 0.0]);
    assert_eq!(unreg, vec![1]);
    assert!(
        displacements(
            &[Muscle::Linear(muscle([0.0; 3], [1.0, 0.0, 0.0]))],
            &[1.5],
            &[p],
            1.0
        )
        .is_err()
    );
}

#[test]
fn ellipse_centre_of_an_unevenly_sampled_ring() {
    // An ellipse centred at (1, 2, 3), semi-axes 2 and 1, in a tilted plane, sampled densely on
    // one side: the centroid is off-centre, the fitted centre is not.
    let (c, a, b) = ([1.0, 2.0, 3.0], 2.0, 1.0);
    let u = [0.8, 0.6, 0.0];
    let v = [0.0, 0.0, 1.0];
    let angles = [0.0f64, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 2.5, 4.0, 5.5];
    let ring: Vec<[f64; 3]> = angles
        .iter()
        .map(|&t| {
            let (x, y) = (a * t.cos(), b * t.sin());
            [
                c[0] + x * u[0] + y * v[0],
                c[1] + x * u[1] + y * v[1],
                c[2] + x * u[2] + y * v[2],
            ]
        })
        .collect();
    let e = ellipse_centre(&ring).unwrap();
    for k in 0..3 {
        assert!((e[k] - c[k]).abs() < 1e-9, "centre {e:?} vs {c:?}");
    }
}

#[test]
fn zero_contraction_gives_the_rest_face_and_mirrored_rigs_mirror() {
    let a = fxz::synth::face();
    let s = fxz::mesh::Surface::weld(
        &a.rest,
        &a.triangles,
        &a.motion_arrays(),
        Default::default(),
    )
    .unwrap();
    // Control points: a symmetric set (each point's mirror image in x is also a vertex).
    let find = |p: [f64; 3]| -> u32 {
        (0..s.vertex_count())
            .min_by(|&i, &j| {
                let d = |k: usize| {
                    (0..3)
                        .map(|x| (s.positions[k][x] - p[x]).powi(2))
                        .sum::<f64>()
                };
                d(i).total_cmp(&d(j))
            })
            .unwrap() as u32
    };
    let mut handles = Vec::new();
    for &(x, y) in &[
        (0.25, -0.47),
        (0.4, -0.3),
        (0.3, 0.3),
        (0.5, 0.0),
        (0.2, 0.6),
    ] {
        for sx in [1.0, -1.0] {
            let p = [0.8 * sx * x, y, 0.0];
            let v = find([p[0], p[1], s.positions[find(p) as usize][2]]);
            if !handles.contains(&v) {
                handles.push(v);
            }
        }
    }
    let cps: Vec<[f64; 3]> = handles.iter().map(|&h| s.positions[h as usize]).collect();
    let mirror = |p: [f64; 3]| [-p[0], p[1], p[2]];
    let left = muscle([0.6, 0.2, 0.3], [0.3, -0.4, 0.9]);
    let right = LinearMuscle {
        bony: mirror(left.bony),
        skin: mirror(left.skin),
        ..left.clone()
    };
    let rig = [Muscle::Linear(left.clone()), Muscle::Linear(right.clone())];
    let (zero, _) = displacements(&rig, &[0.0, 0.0], &cps, 1.0).unwrap();
    assert!(
        zero.iter().all(|&x| x == 0.0),
        "zero contraction moves nothing"
    );
    let b = fxz::solve::build_basis(
        &s,
        Default::default(),
        &fxz::solve::Constraints {
            handles: handles.clone(),
            fixed: vec![],
        },
    )
    .unwrap();
    let mut surf = vec![0.0; s.vertex_count() * 3];
    b.apply_add(&zero, &mut surf);
    assert!(surf.iter().all(|&x| x == 0.0), "…so the face stays at rest");
    // Contract the left muscle on the face, and the right muscle on the mirrored face.
    let (dl, _) = displacements(&rig, &[0.7, 0.0], &cps, 1.0).unwrap();
    let mirrored_cps: Vec<[f64; 3]> = cps.iter().map(|&p| mirror(p)).collect();
    let (dr, _) = displacements(&rig, &[0.0, 0.7], &mirrored_cps, 1.0).unwrap();
    assert!(
        dl.iter().any(|&x| x.abs() > 1e-6),
        "the contraction moves something"
    );
    for i in 0..cps.len() {
        assert!(
            (dl[3 * i] + dr[3 * i]).abs() < 1e-12
                && (dl[3 * i + 1] - dr[3 * i + 1]).abs() < 1e-12
                && (dl[3 * i + 2] - dr[3 * i + 2]).abs() < 1e-12,
            "control point {i} not mirrored"
        );
    }
}

/// The built-in rig on the synthetic face, with its MPEG-4 landmarks.
fn preset_on_synth() -> (
    fxz::muscle::Rig,
    Vec<[f64; 3]>,
    std::collections::HashMap<String, u32>,
    f64,
) {
    let a = fxz::synth::face();
    let names: std::collections::HashMap<String, u32> = fxz::synth::face_landmarks()
        .into_iter()
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    let p = |n: &str| a.rest[names[n] as usize];
    let (l, r) = (p("3.11"), p("3.12"));
    let fapu = ((l[0] - r[0]).powi(2) + (l[1] - r[1]).powi(2) + (l[2] - r[2]).powi(2)).sqrt();
    let json: serde_json::Value = serde_json::from_str(fxz::muscle::PRESET_SIX).unwrap();
    let frame = fxz::muscle::RigFrame {
        positions: &a.rest,
        names: &names,
        fapu,
    };
    let rig = fxz::muscle::parse_rig(&json, &frame).unwrap();
    (rig, a.rest, names, fapu)
}

#[test]
fn committed_synth_landmarks_are_the_generated_ones() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpora/landmarks/synth_face_mpeg4.json");
    assert_eq!(
        std::fs::read_to_string(path).unwrap(),
        fxz::synth::face_landmarks_json(),
        "regenerate with: fxz synth corpora/synth_face.glb --landmarks corpora/landmarks/synth_face_mpeg4.json"
    );
}

#[test]
fn preset_six_expressions_move_the_features_the_right_way() {
    let (rig, rest, names, fapu) = preset_on_synth();
    let expected = [
        "anger",
        "disgust",
        "fear",
        "happiness",
        "sadness",
        "surprise",
    ];
    let got: Vec<&str> = rig.expressions.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(got, expected);
    // Control points: every landmark, in the landmarks order.
    let order: Vec<&str> = fxz::synth::face_landmarks()
        .iter()
        .map(|(n, _)| *n)
        .collect();
    let cps: Vec<[f64; 3]> = order.iter().map(|n| rest[names[*n] as usize]).collect();
    let moved = |expr: &str| -> std::collections::HashMap<&str, [f64; 3]> {
        let w = rig.expression(expr).unwrap();
        let (d, _) = displacements(&rig.muscles, &w, &cps, fapu).unwrap();
        order
            .iter()
            .enumerate()
            .map(|(i, n)| (*n, [d[3 * i], d[3 * i + 1], d[3 * i + 2]]))
            .collect()
    };
    let small = 0.01 * fapu;
    // Happiness: mouth corners up and outwards (the face's left is +x).
    let h = moved("happiness");
    assert!(h["8.3"][1] > small && h["8.3"][0] > small, "{:?}", h["8.3"]);
    assert!(
        h["8.4"][1] > small && h["8.4"][0] < -small,
        "{:?}",
        h["8.4"]
    );
    // Sadness: corners down, inner brows up.
    let s = moved("sadness");
    assert!(s["8.3"][1] < -small && s["8.4"][1] < -small);
    assert!(s["4.1"][1] > small && s["4.2"][1] > small);
    // Surprise: every brow point up, lower lip down.
    let u = moved("surprise");
    for b in ["4.1", "4.2", "4.5", "4.6"] {
        assert!(u[b][1] > small, "surprise: brow {b} moved {:?}", u[b]);
    }
    assert!(u["8.2"][1] < -small);
    // Anger: inner brows down and together.
    let a = moved("anger");
    assert!(
        a["4.1"][1] < -small && a["4.1"][0] < -small,
        "{:?}",
        a["4.1"]
    );
    assert!(
        a["4.2"][1] < -small && a["4.2"][0] > small,
        "{:?}",
        a["4.2"]
    );
    // Disgust: upper lip up. Fear: inner brows up, jaw down.
    let g = moved("disgust");
    assert!(g["8.5"][1] > small && g["8.6"][1] > small);
    let f = moved("fear");
    assert!(f["4.1"][1] > small && f["8.2"][1] < -small);
    // The face is mirror-symmetric and so is the rig: left and right mirror each other.
    for e in expected {
        let d = moved(e);
        for (l, r) in [
            ("8.3", "8.4"),
            ("4.1", "4.2"),
            ("4.5", "4.6"),
            ("8.5", "8.6"),
        ] {
            let (a, b) = (d[l], d[r]);
            assert!(
                (a[0] + b[0]).abs() < 1e-9
                    && (a[1] - b[1]).abs() < 1e-9
                    && (a[2] - b[2]).abs() < 1e-9,
                "{e}: {l} {a:?} does not mirror {r} {b:?}"
            );
        }
    }
    // The nose does not move in any expression: no muscle reaches it.
    for e in expected {
        assert_eq!(moved(e)["9.3"], [0.0; 3], "{e} moved the nose tip");
    }
}

#[test]
fn rig_errors_name_the_entry() {
    let (rig, rest, names, fapu) = preset_on_synth();
    let e = rig.expression("joy").unwrap_err().to_string();
    assert!(e.contains("joy") && e.contains("happiness"), "{e}");
    let json: serde_json::Value = serde_json::from_str(
        r#"{"muscles": [{"name": "m", "bony": "99.9", "skin": 0, "rs": 1, "rf": 2, "omega_degrees": 30}]}"#,
    )
    .unwrap();
    let frame = fxz::muscle::RigFrame {
        positions: &rest,
        names: &names,
        fapu,
    };
    let e = fxz::muscle::parse_rig(&json, &frame)
        .unwrap_err()
        .to_string();
    assert!(e.contains("muscle 0 ('m')") && e.contains("99.9"), "{e}");
    let json: serde_json::Value = serde_json::from_str(
        r#"{"muscles": [{"name": "m", "bony": 1, "skin": 0, "rs": 1, "rf": 2, "omega_degrees": 30}], "expressions": {"x": {"n": 0.5}}}"#,
    )
    .unwrap();
    let e = fxz::muscle::parse_rig(&json, &frame)
        .unwrap_err()
        .to_string();
    assert!(e.contains("expression 'x'") && e.contains("'n'"), "{e}");
    // A strength of 1e308 once made NaN glbs; refused where the rig is read.
    let json: serde_json::Value = serde_json::from_str(
        r#"{"muscles": [{"name": "m", "bony": 1, "skin": 0, "rs": 1, "rf": 2, "omega_degrees": 30, "strength": 1e308}]}"#,
    )
    .unwrap();
    let e = fxz::muscle::parse_rig(&json, &frame)
        .unwrap_err()
        .to_string();
    assert!(e.contains("strength") && e.contains("muscle 0"), "{e}");
}
