//! Expression cloning onto a uniformly scaled and rotated copy of the source face: FAPU
//! normalisation and alignment must make the cloned targets exactly the scaled, rotated
//! source targets (the bi-Laplacian basis is invariant under similarity transforms).

use fxz::clone::{Face, best_rotation, clone_expressions};
use fxz::encode::{EncodeOptions, encode};
use fxz::io::Content;
use fxz::mesh::{Surface, WeldOptions};

fn rot(angle: f64) -> [[f64; 3]; 3] {
    // About the axis (1, 2, 2)/3.
    let (x, y, z) = (1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0);
    let (c, s, t) = (angle.cos(), angle.sin(), 1.0 - angle.cos());
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

fn apply(r: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2])
}

#[test]
fn kabsch_recovers_a_rotation() {
    let r = rot(0.7);
    let src: Vec<[f64; 3]> = (0..7)
        .map(|i| [i as f64, (i * i) as f64 * 0.3, (i as f64).sin()])
        .collect();
    let dst: Vec<[f64; 3]> = src
        .iter()
        .map(|&p| apply(&r, p).map(|x| 2.5 * x + 1.0))
        .collect();
    let got = best_rotation(&src, &dst).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            assert!((got[i][j] - r[i][j]).abs() < 1e-10);
        }
    }
}

#[test]
fn clone_onto_scaled_rotated_copy_scales_exactly() {
    let a = fxz::synth::face();
    let s_src = Surface::weld(
        &a.rest,
        &a.triangles,
        &a.motion_arrays(),
        WeldOptions::default(),
    )
    .unwrap();
    // Landmarks: 40 spread file vertices (welded-unique).
    let mut lm_file: Vec<u32> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for k in 0..200u32 {
        let v = (k * 131 + 7) % a.rest.len() as u32;
        if seen.insert(s_src.file_to_welded[v as usize]) {
            lm_file.push(v);
        }
        if lm_file.len() == 40 {
            break;
        }
    }
    let opts = EncodeOptions {
        handles: Some(lm_file.clone()),
        fixed: fxz::encode::FixedChoice::None,
        max_error: Some(1e-3 * a.diagonal()),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    let handles = dec.file_model().handles.clone();
    // Source surface as the decoder sees it (dequantised rest).
    let src_surface = dec.surface().unwrap();
    let src_pos = src_surface.positions.clone();
    let (scale, r) = (3.0, rot(0.9));
    let tgt_pos: Vec<[f64; 3]> = src_pos
        .iter()
        .map(|&p| apply(&r, p).map(|x| scale * x + 5.0))
        .collect();
    let tgt_surface = Surface::weld(
        &tgt_pos,
        &dec.file_model().triangles,
        &[],
        WeldOptions {
            disabled: true,
            ..Default::default()
        },
    )
    .unwrap();
    let es = |pos: &[[f64; 3]]| {
        let (p, q) = (pos[handles[0] as usize], pos[handles[1] as usize]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let src = Face {
        surface: &src_surface,
        control_points: &handles,
        fapu: es(&src_pos),
    };
    let tgt = Face {
        surface: &tgt_surface,
        control_points: &handles,
        fapu: es(&tgt_pos),
    };
    let cloned = clone_expressions(&dec, &src, &tgt, Default::default(), &[]).unwrap();
    let Content::Targets { deltas, .. } = &cloned.content else {
        panic!("targets expected")
    };
    // Expected: scale · R · (B P_j), the source's parametric target shapes.
    let m = handles.len();
    let step = dec.file_model().params.step;
    for (j, d) in deltas.iter().enumerate() {
        let p: Vec<f64> = dec.file_model().params.q[j * m * 3..(j + 1) * m * 3]
            .iter()
            .map(|&q| q as f64 * step)
            .collect();
        let mut bp = vec![0.0; src_pos.len() * 3];
        dec.basis().unwrap().apply_add(&p, &mut bp);
        let mut worst = 0.0f64;
        let mut size = 0.0f64;
        for (i, got) in d.iter().enumerate() {
            let want = apply(&r, [bp[3 * i], bp[3 * i + 1], bp[3 * i + 2]]).map(|x| scale * x);
            for k in 0..3 {
                worst = worst.max((got[k] as f64 - want[k]).abs());
                size = size.max(want[k].abs());
            }
        }
        assert!(
            worst <= 1e-5 * size.max(1e-9),
            "target {j}: cloned differs by {worst} (target size {size})"
        );
    }
    // Mismatched control-point sets are refused.
    let wrong = Face {
        surface: &src_surface,
        control_points: &handles[1..],
        fapu: 1.0,
    };
    assert!(clone_expressions(&dec, &wrong, &tgt, Default::default(), &[]).is_err());
}

#[test]
fn fapu_units_by_hand() {
    use fxz::clone::{FapuUnit, fapu};
    let pts = |n: &str| -> Option<[f64; 3]> {
        Some(match n {
            "3.11" => [1.5, 3.0, 0.0],
            "3.12" => [-1.5, 3.0, 0.0],
            "9.3" => [0.0, 0.0, 4.0],
            "8.1" => [0.0, -2.0, 3.0],
            "8.2" => [0.0, -4.0, 3.0],
            "8.3" => [2.5, -3.0, 2.0],
            "8.4" => [-2.5, -3.0, 2.0],
            _ => return None,
        })
    };
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(fapu(FapuUnit::Es, pts).unwrap(), 3.0));
    // Eye midpoint (0, 3, 0) to the nose tip (0, 0, 4): 5.
    assert!(close(fapu(FapuUnit::Ens, pts).unwrap(), 5.0));
    // Nose tip (0, 0, 4) to the mouth centre (0, −3, 3): √10.
    assert!(close(fapu(FapuUnit::Mns, pts).unwrap(), 10f64.sqrt()));
    assert!(close(fapu(FapuUnit::Mw, pts).unwrap(), 5.0));
    let e = fapu(FapuUnit::Irisd, pts).unwrap_err().to_string();
    assert!(e.contains("IRISD") && e.contains("3.1"), "{e}");
    assert_eq!("mw".parse::<FapuUnit>().unwrap(), FapuUnit::Mw);
    assert!("XY".parse::<FapuUnit>().is_err());
}
