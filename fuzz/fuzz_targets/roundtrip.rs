//! Encode → decode on arbitrary small meshes (a jittered grid driven by the input bytes):
//! the encoder either refuses with an error or writes a file that decodes within the budget.
//! Byte 3 picks the case: frames or expressions mode, targets with or without a weight track,
//! a mirror-symmetric rest (so `REST`'s mirror is coded), a row of vertices no target moves,
//! the budget (3 %, 1 %, 0.1 %, 0.01 %) and a given count or the encoder's search; byte 4's
//! bit 0 a default pose, its bit 1 two still copies of the grid (so `REST`'s copies are
//! coded).
#![no_main]
use fxz::io::{Animation, Content, Interpolation};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 8 {
        return;
    }
    let w = 3 + (data[0] % 5) as usize;
    let h = 3 + (data[1] % 5) as usize;
    let m = 1 + (data[2] % 6) as usize;
    let case = data[3];
    let (frames, untracked, symmetric, still) = (case & 1 != 0, case & 2 != 0, case & 4 != 0, case & 8 != 0);
    let budget_rel = [0.03, 0.01, 1e-3, 1e-4][usize::from((case >> 4) & 3)];
    let search = case & 64 != 0;
    let data = &data[4..];
    let byte = |k: usize| data[k % data.len()] as f64 / 255.0 - 0.5;
    let mut rest = Vec::new();
    for j in 0..h {
        for i in 0..w {
            // A symmetric rest reads the jitter of the column's mirror image, reflected.
            let (ii, sign) = if symmetric && 2 * i >= w { (w - 1 - i, -1.0) } else { (i, 1.0) };
            let k = j * w + ii;
            let dx = if symmetric && 2 * ii + 1 == w { 0.0 } else { sign * 0.3 * byte(3 * k) };
            rest.push([i as f64 + dx, j as f64 + 0.3 * byte(3 * k + 1), 0.5 * byte(3 * k + 2)]);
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
    let moving = rest.len();
    // Two still copies of the grid moved off its grid steps (so `REST`'s copies are coded).
    if data[0] & 2 == 2 {
        let (grid, cells) = (rest.clone(), tris.clone());
        for at in [[w as f64 + 1.37, 0.29, 0.11], [-(w as f64) - 0.71, 0.5 * byte(9), -0.3]] {
            let first = rest.len() as u32;
            rest.extend(grid.iter().map(|p| [p[0] + at[0], p[1] + at[1], p[2] + at[2]]));
            tris.extend(cells.iter().map(|t| t.map(|v| v + first)));
        }
    }
    let n = rest.len();
    let deltas: Vec<Vec<[f32; 3]>> = (0..2)
        .map(|t| {
            (0..n)
                .map(|v| if (still && v < w) || v >= moving { [0.0; 3] } else { [byte(7 * v + t) as f32 * 0.2, byte(5 * v + t + 1) as f32 * 0.2, 0.0] })
                .collect()
        })
        .collect();
    let (times, weights) = if untracked { (Vec::new(), Vec::new()) } else { (vec![0.0, 1.0], vec![vec![1.0, 0.0], vec![0.3, 0.7]]) };
    // A default pose (POSE) from the data, or none.
    let pose = if data[0] & 1 == 1 { vec![byte(1) as f32, 0.0] } else { Vec::new() };
    let anim = Animation {
        source: "fuzz".into(),
        rest,
        triangles: tris,
        content: Content::Targets { names: vec!["a".into(), "b".into()], deltas, times, weights, interpolation: Interpolation::Linear, clips: Vec::new(), default_weights: pose.clone() },
    };
    let budget = budget_rel * anim.diagonal();
    let opts = fxz::encode::EncodeOptions {
        control_points: if search { None } else { Some(m) },
        max_error: Some(budget),
        mode: frames.then_some(fxz::format::Mode::Frames),
        ..Default::default()
    };
    if let Ok((bytes, _)) = fxz::encode::encode(&anim, &opts, |_| {}) {
        let d = fxz::Decoder::new(&bytes).expect("the encoder's own output must decode");
        let e = fxz::encode::measure_decoded(&anim, &d, anim.diagonal()).expect("same vertex count");
        assert!(e.max <= budget, "max error {} over budget {budget}", e.max);
        let kept = pose.iter().any(|&w| w != 0.0) && !frames;
        assert_eq!(d.default_weights(), kept.then_some(&pose[..]), "the default weights");
    }
});
