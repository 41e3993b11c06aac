//! Encode → decode on arbitrary small meshes (a jittered grid driven by the input bytes):
//! the encoder either refuses with an error or writes a file that decodes within the budget.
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
    let byte = |k: usize| data[k % data.len()] as f64 / 255.0 - 0.5;
    let mut rest = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            rest.push([i as f64 + 0.3 * byte(3 * k), j as f64 + 0.3 * byte(3 * k + 1), 0.5 * byte(3 * k + 2)]);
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
    let n = rest.len();
    let deltas: Vec<Vec<[f32; 3]>> = (0..2)
        .map(|t| (0..n).map(|v| [byte(7 * v + t) as f32 * 0.2, byte(5 * v + t + 1) as f32 * 0.2, 0.0]).collect())
        .collect();
    let anim = Animation {
        source: "fuzz".into(),
        rest,
        triangles: tris,
        content: Content::Targets { names: vec!["a".into(), "b".into()], deltas, times: vec![0.0, 1.0], weights: vec![vec![1.0, 0.0], vec![0.3, 0.7]], interpolation: Interpolation::Linear, clips: Vec::new() },
    };
    let budget = 0.01 * anim.diagonal();
    let opts = fxz::encode::EncodeOptions { control_points: Some(m), max_error: Some(budget), ..Default::default() };
    if let Ok((bytes, _)) = fxz::encode::encode(&anim, &opts, |_| {}) {
        let d = fxz::Decoder::new(&bytes).expect("the encoder's own output must decode");
        let e = fxz::encode::measure_decoded(&anim, &d, anim.diagonal()).expect("same vertex count");
        assert!(e.max <= budget, "max error {} over budget {budget}", e.max);
    }
});
