//! Encode → bytes → decode, in both modes and both basis kinds, with and without a budget:
//! the error measured here, by code independent of the encoder's report, meets the budget
//! and is never above what the encoder reported. Plus the decoder API's consistency
//! (ranges, sampling, blending) and end-to-end runs on real corpus files.

mod common;

use fxz::Decoder;
use fxz::encode::{EncodeOptions, encode};
use fxz::format::{BasisKind, Mode};

#[test]
fn synthetic_face_every_mode_and_basis() {
    let a = fxz::synth::face();
    let diag = a.diagonal();
    for mode in [Mode::Expressions, Mode::Frames] {
        for basis in [BasisKind::Implicit, BasisKind::Stored] {
            for budget in [None, Some(1e-3 * diag), Some(2e-4 * diag)] {
                let opts = EncodeOptions {
                    control_points: Some(64),
                    mode: Some(mode),
                    basis,
                    max_error: budget,
                    ..Default::default()
                };
                let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
                let d = Decoder::new(&bytes).unwrap();
                let t = common::true_max_error(&a, &d);
                let what = format!("{mode:?} {basis:?} {budget:?}");
                if let Some(b) = budget {
                    assert!(t <= b, "{what}: true max error {t} exceeds the budget {b}");
                    assert!(d.info().has_residual, "{what}");
                }
                assert!(
                    rep.error.max >= t * (1.0 - 1e-12),
                    "{what}: reported {} is below the true {t}",
                    rep.error.max
                );
                assert_eq!(rep.file_bytes, bytes.len());
                assert_eq!(d.info().basis_kind, basis);
            }
        }
    }
}

/// The synthetic face encoded at `rel` of its diagonal, its file's max error measured by a
/// fresh decoder and held to that budget.
fn synthetic_face_within(rel: f64) -> Vec<u8> {
    let a = fxz::synth::face();
    let e = rel * a.diagonal();
    let o = EncodeOptions {
        max_error: Some(e),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &o, |_| {}).unwrap();
    let d = Decoder::new(&bytes).unwrap();
    let err = fxz::encode::measure_decoded(&a, &d, a.diagonal()).unwrap();
    assert!(err.max <= e, "max error {} over the budget {e}", err.max);
    bytes
}

/// The synthetic face is modelled symmetric, as faces are: its `REST` is coded with a mirror
/// plane (order kind 2 or 3, spec §4.3) on an axis, and the same rest coded without one is
/// larger.
#[test]
fn a_symmetric_faces_rest_is_coded_with_its_mirror_plane_where_that_is_smaller() {
    use fxz::format::rest::RestSymmetry;
    use fxz::format::{FileModel, container};
    for rel in [0.01, 0.0001] {
        let bytes = synthetic_face_within(rel);
        let limits = fxz::Limits::default();
        let sections = container::read_all(&bytes, &limits).unwrap();
        let rest = &sections.iter().find(|s| &s.tag == b"REST").unwrap().payload;
        assert!(rest[0] >= 2, "at {rel}: REST's order kind {}", rest[0]);
        let mut r = fxz::quant::Reader::new(&rest[1..], 0, "REST");
        let normal = [
            r.svarint().unwrap(),
            r.svarint().unwrap(),
            r.svarint().unwrap(),
        ];
        assert_eq!(
            normal.iter().filter(|&&c| c != 0).count(),
            1,
            "at {rel}: an axis plane, not {normal:?}"
        );
        // Re-coded from the parsed model (in the reader's numbering), with the writer's own
        // search and without a mirror.
        let model = FileModel::from_sections(&sections, &limits).unwrap();
        let mirrored = model.rest_section(None).payload;
        let plain = model
            .rest_section(Some(&RestSymmetry {
                mirror: None,
                partner: Vec::new(),
            }))
            .payload;
        assert!(mirrored[0] >= 2 && plain[0] < 2);
        assert!(
            (mirrored.len() as f64) < 0.9 * plain.len() as f64,
            "at {rel}: {} bytes with the mirror against {} without",
            mirrored.len(),
            plain.len()
        );
    }
}

#[test]
fn a_budget_as_a_fraction_of_the_diagonal_is_that_fraction_of_the_animations_diagonal() {
    let a = fxz::synth::face();
    let rel = 3e-3;
    let of_diagonal = EncodeOptions {
        max_error_of_diagonal: Some(rel),
        ..Default::default()
    };
    let (bytes, report) = encode(&a, &of_diagonal, |_| {}).unwrap();
    // The diagonal the encoder bounded on its own blended frames is the animation's.
    assert_eq!(report.error.diagonal, a.diagonal());
    assert_eq!(of_diagonal.budget(a.diagonal()), Some(rel * a.diagonal()));
    let absolute = EncodeOptions {
        max_error: Some(rel * a.diagonal()),
        ..Default::default()
    };
    assert!(bytes == encode(&a, &absolute, |_| {}).unwrap().0);
    let both = EncodeOptions {
        max_error: Some(1.0),
        ..of_diagonal.clone()
    };
    assert!(encode(&a, &both, |_| {}).is_err());
    let negative = EncodeOptions {
        max_error_of_diagonal: Some(-rel),
        ..Default::default()
    };
    assert!(encode(&a, &negative, |_| {}).is_err());
}

#[test]
fn a_small_mesh_at_a_fine_budget_tries_every_moving_vertex_as_a_control_point() {
    // AnimatedMorphSphere at 0.01 %: the search's top count (256 of 460 moving vertices, its
    // doubling beyond the cap) leaves a residual about as large as its parameters, so every
    // moving vertex is tried as a control point too. The basis is then the identity on them:
    // the parameters carry every displacement and the residual is all but empty.
    let Some(shared) = common::shared() else {
        return;
    };
    let rel = "corpora/khronos/AnimatedMorphSphere/AnimatedMorphSphere.gltf";
    let a = fxz::io::read(&shared.join(rel), None).unwrap();
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-4),
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
    let moving = rep.welded - rep.fixed;
    let every = rep
        .trials
        .iter()
        .find(|t| t.control_points == moving)
        .unwrap_or_else(|| panic!("no trial of all {moving} moving vertices: {:?}", rep.trials));
    // The search keeps the smallest file it coded, and here that is this one.
    let smallest = rep.trials.iter().filter_map(|t| t.bytes).min().unwrap();
    assert_eq!(every.bytes, Some(smallest));
    assert_eq!((rep.control_points, bytes.len()), (moving, smallest));
    let size = |tag: &str| {
        rep.sections
            .iter()
            .find(|s| s.tag == tag)
            .map_or(0, |s| s.stored_len)
    };
    // (A tenth: with scheme 4 below, PARM is a third smaller than the residual's share was
    // measured against; RESI 64 bytes against PARM 970.)
    assert!(
        10 * size("RESI") < size("PARM"),
        "RESI {} bytes against PARM {}",
        size("RESI"),
        size("PARM")
    );
    // Its two targets are each their own mirror image (no pair predicts the other): the
    // mirror lists no target and scheme 4 lists both.
    assert_eq!(symmetric_lists(&bytes), (0, vec![0, 1]));
    let d = Decoder::new(&bytes).unwrap();
    let diag = a.diagonal();
    assert!(common::true_max_error(&a, &d) <= 1e-4 * diag);
}

/// `PARM`'s mirror and scheme 4 (spec §4.6): the number of targets the mirror list names
/// and the columns the symmetric list names. Panics unless the section has both.
fn symmetric_lists(bytes: &[u8]) -> (u64, Vec<usize>) {
    let s = fxz::format::container::read_all(bytes, &Default::default()).unwrap();
    let parm = &s.iter().find(|x| &x.tag == b"PARM").unwrap().payload;
    assert_eq!(
        (parm[8], parm[9]),
        (4, 4),
        "PARM's mirror and context scheme 4"
    );
    let mut r = fxz::quant::Reader::new(&parm[11..], 0, "PARM");
    r.svarint().unwrap();
    let mirrored = r.varint().unwrap();
    for _ in 0..2 * mirrored {
        r.varint().unwrap();
    }
    let mut next = 0;
    let columns = (0..r.varint().unwrap())
        .map(|_| {
            next += r.varint().unwrap() as usize + 1;
            next - 1
        })
        .collect();
    (mirrored, columns)
}

#[test]
fn a_faces_every_moving_vertex_count_is_tried_where_its_residual_is_a_third_of_its_parameters() {
    // facecap at 0.01 %, numbered as gltfpack numbers it: the search's top count (1,024 of
    // 1,914 moving vertices) leaves a residual under half but over a third of its
    // parameters. With PARM's mirror every right target reads its left one's mirror-image
    // vertices, and every moving vertex as a control point is the smaller file.
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/facecap/facecap_plain.glb"), None).unwrap();
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-4),
        reorder: true,
        merge_copies: true,
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
    let moving = rep.welded - rep.fixed;
    let smallest = rep.trials.iter().filter_map(|t| t.bytes).min().unwrap();
    let top = rep
        .trials
        .iter()
        .filter(|t| t.control_points < moving)
        .max_by_key(|t| t.control_points)
        .unwrap();
    assert!(
        top.bytes.is_some_and(|b| b > smallest),
        "the top count {} coded {:?}, the smallest file {smallest}",
        top.control_points,
        top.bytes
    );
    assert_eq!((rep.control_points, bytes.len()), (moving, smallest));
    // PARM's mirror, and every moving vertex a control point: the parallelograms of the
    // vertices decoded around each one predict it too (context scheme 3), and in the
    // targets that are their own mirror image, the partner's value as well (scheme 4).
    let (mirrored, columns) = symmetric_lists(&bytes);
    assert!(mirrored >= 20, "{mirrored} targets mirrored");
    let d = Decoder::new(&bytes).unwrap();
    let names = d.target_names();
    let symmetric: Vec<&str> = columns.iter().map(|&c| names[c].as_str()).collect();
    // ARKit's symmetric targets: none is one side's (`_L`, `_R`, `Left`, `Right`).
    assert!(symmetric.contains(&"jawOpen"), "{symmetric:?}");
    assert!(
        symmetric
            .iter()
            .all(|n| !["_L", "_R", "Left", "Right"].iter().any(|s| n.ends_with(s))),
        "{symmetric:?}"
    );
    let of = rep.decoded_vertex.as_deref().unwrap();
    assert!(common::true_max_error_through(&a, &d, of) <= 1e-4 * a.diagonal());
}

#[test]
fn a_small_input_tries_counts_between_the_doublings_and_keeps_the_smallest_file() {
    // The embedded synthetic face (a small input) at 1 %: the doubling and halving search's
    // counts are powers of two, and the counts between them find a smaller file than any.
    let a = fxz::synth::face();
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-2),
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
    let smallest = |between: bool| {
        rep.trials
            .iter()
            .filter(|t| t.control_points.is_power_of_two() != between)
            .filter_map(|t| t.bytes)
            .min()
    };
    let (doubling, between) = (smallest(false).unwrap(), smallest(true));
    let between = between.unwrap_or_else(|| panic!("no count between: {:?}", rep.trials));
    assert!(
        between < doubling,
        "{between} against {doubling}: {:?}",
        rep.trials
    );
    assert_eq!(bytes.len(), between);
    assert!(!rep.control_points.is_power_of_two());
    let d = Decoder::new(&bytes).unwrap();
    assert!(common::true_max_error(&a, &d) <= 1e-2 * a.diagonal());
}

#[test]
fn a_cache_above_the_small_input_size_refines_its_count_search_but_keeps_one_rest_share() {
    // faerie, an MD2 cache of 366 vertices × 198 frames, is above the rest shares' size and
    // within the counts-between's: at 1 % a count between the doublings is the smallest
    // file, and no larger rest share is tried.
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/md2/faerie_frames.pc2"), None).unwrap();
    let size = a.vertex_count() * a.frame_count();
    assert!(
        size > fxz::encode::SMALL_INPUT && size <= fxz::encode::REFINE_INPUT,
        "{size}"
    );
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-2),
        ..Default::default()
    };
    let mut shares = 0;
    let (bytes, rep) = encode(&a, &opts, |s| {
        if s.contains("larger share of the budget for the rest") {
            shares += 1;
        }
    })
    .unwrap();
    assert_eq!(shares, 0);
    let doubling = rep
        .trials
        .iter()
        .filter(|t| t.control_points.is_power_of_two())
        .filter_map(|t| t.bytes)
        .min()
        .unwrap();
    assert!(bytes.len() < doubling, "{:?}", rep.trials);
    assert!(!rep.control_points.is_power_of_two());
    let d = Decoder::new(&bytes).unwrap();
    assert!(common::true_max_error(&a, &d) <= 1e-2 * a.diagonal());
}

#[test]
fn a_given_count_under_a_budget_is_coded_as_the_search_codes_that_count() {
    // faerie at 0.1 %: the search's first count is 128, where it tries the parameter step at
    // 1/2, 1 and 2 of the residual's. A caller who gives 128 gets the same file, not the one
    // step 1/2 alone would code (a larger file there).
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/md2/faerie_frames.pc2"), None).unwrap();
    let searched = EncodeOptions {
        max_error_of_diagonal: Some(1e-3),
        ..Default::default()
    };
    let (_, rep) = encode(&a, &searched, |_| {}).unwrap();
    let at_128 = rep
        .trials
        .iter()
        .find(|t| t.control_points == 128)
        .and_then(|t| t.bytes)
        .unwrap_or_else(|| panic!("the search did not code 128: {:?}", rep.trials));
    let given = EncodeOptions {
        control_points: Some(128),
        ..searched
    };
    let mut steps = Vec::new();
    let (bytes, _) = encode(&a, &given, |s| {
        if let Some(i) = s.find("parameter step ") {
            let f = s[i..].split_whitespace().nth(2).unwrap_or("").to_string();
            if !steps.contains(&f) {
                steps.push(f);
            }
        }
    })
    .unwrap();
    assert!(steps.len() >= 2, "{steps:?}");
    assert_eq!(bytes.len(), at_128);
    let d = Decoder::new(&bytes).unwrap();
    assert!(common::true_max_error(&a, &d) <= 1e-3 * a.diagonal());
}

#[test]
fn below_its_own_grid_a_source_saved_on_a_grid_is_coded_on_it_exactly() {
    // three.js Horse's rest positions and poses are at 0.1 units (0.025 % of its diagonal).
    // At 0.01 % the rest is stored on that grid, and every moving vertex a control point
    // carries the displacements on it too: the decoded file reproduces the source up to
    // binary32 rounding, in fewer bytes than any finer step gave.
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/threejs/Horse.glb"), None).unwrap();
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-4),
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
    let (model, _) = fxz::decode::parse(&bytes, &Default::default()).unwrap();
    assert!(
        (model.positions.step - 0.1).abs() < 1e-6,
        "rest step {}",
        model.positions.step
    );
    assert!(
        (model.params.step - 0.1).abs() < 1e-6,
        "parameter step {}",
        model.params.step
    );
    assert_eq!(rep.control_points + rep.fixed, rep.welded);
    let d = Decoder::new(&bytes).unwrap();
    let err = common::true_max_error(&a, &d);
    assert!(err <= 1e-6 * a.diagonal(), "max error {err}");
    // Smaller than every other count the search coded (each on a finer step).
    let smallest = rep.trials.iter().filter_map(|t| t.bytes).min().unwrap();
    assert_eq!(bytes.len(), smallest);
}

#[test]
fn a_coarse_budget_puts_the_weights_on_the_coarser_grid_and_stays_within_it() {
    // At 0.3 % the synthetic face's weights outweigh its residual, and the coarser grid
    // (half the budget for the weights' worst case, at most 1/16) codes the smaller file.
    let bytes = synthetic_face_within(3e-3);
    let (model, _) = fxz::decode::parse(&bytes, &Default::default()).unwrap();
    let step = model.weights.as_ref().unwrap().step;
    assert!(
        step > 1.0 / 256.0,
        "weight step {step}, the default grid's at most 1/256"
    );
}

#[test]
fn targets_that_move_together_code_their_weights_relative_to_each_other() {
    // Captured tracks are irregular (no predictor follows them), but a face's left and
    // right targets move together: target 2 follows target 1 within a few hundredths. TRAK
    // lists target 2 with target 1 as its partner (scheme 2, spec §4.7) and decodes every
    // weight to the grid point nearest the source's.
    let anim = fxz::synth::mini_partnered(60, 0.04);
    let opts = EncodeOptions {
        control_points: Some(4),
        max_error: Some(0.002),
        ..Default::default()
    };
    let (bytes, _) = encode(&anim, &opts, |_| {}).unwrap();
    let s = fxz::format::container::read_all(&bytes, &Default::default()).unwrap();
    let trak = &s.iter().find(|x| &x.tag == b"TRAK").unwrap().payload;
    assert_eq!(trak[0], 0, "uniform key times: the scheme is byte 26");
    // Scheme 2, one entry: target 0 + 1 + gap 1 = 2, its partner 2 − 1 − back 0 = 1.
    assert_eq!(
        &trak[26..30],
        &[2, 1, 1, 0],
        "scheme 2 listing target 2 with 1"
    );
    let d = Decoder::new(&bytes).unwrap();
    let step = d.file_model().weights.as_ref().unwrap().step;
    let fxz::io::Content::Targets { weights, .. } = &anim.content else {
        unreachable!("a morph animation")
    };
    for (f, w) in weights.iter().enumerate() {
        let got = d.weights(f).unwrap();
        for (j, (&src, dec)) in w.iter().zip(got).enumerate() {
            assert!(
                (f64::from(src) - dec).abs() <= 0.5 * step * (1.0 + 1e-9),
                "key {f} target {j}: {src} decoded {dec}, step {step}"
            );
        }
    }
    assert!(common::true_max_error(&anim, &d) <= 0.002 * (1.0 + 1e-9));
}

#[test]
fn smooth_authored_weights_take_a_higher_order_predictor_and_decode_within_the_budget() {
    // The synthetic face's weights are sinusoids: at a fine budget (a fine weight grid) the
    // encoder's smallest TRAK stream extrapolates them at order 2 or 3 (spec §4.7).
    let bytes = synthetic_face_within(1e-4);
    let s = fxz::format::container::read_all(&bytes, &Default::default()).unwrap();
    let trak = &s.iter().find(|x| &x.tag == b"TRAK").unwrap().payload;
    assert_eq!(trak[0], 0, "uniform key times: the predictor is byte 25");
    assert!(trak[25] >= 2, "weight predictor {}", trak[25]);
}

#[test]
fn tighter_budget_costs_bytes_and_the_basis_alone_is_coarse() {
    let a = fxz::synth::face();
    let diag = a.diagonal();
    let size = |b: Option<f64>| {
        let o = EncodeOptions {
            control_points: Some(64),
            max_error: b,
            ..Default::default()
        };
        let (bytes, rep) = encode(&a, &o, |_| {}).unwrap();
        (bytes.len(), rep.error.max)
    };
    let (s_none, e_none) = size(None);
    let (s_coarse, e_coarse) = size(Some(1e-3 * diag));
    let (s_fine, e_fine) = size(Some(1e-4 * diag));
    assert!(e_fine <= 1e-4 * diag && e_coarse <= 1e-3 * diag);
    assert!(
        e_none > e_coarse,
        "the basis alone is a low-fidelity representation"
    );
    assert!(
        s_fine > s_coarse,
        "sizes: no budget {s_none}, 1e-3 {s_coarse}, 1e-4 {s_fine}"
    );
}

#[test]
fn decoder_api_is_consistent() {
    let a = fxz::synth::face();
    for mode in [Mode::Expressions, Mode::Frames] {
        let opts = EncodeOptions {
            control_points: Some(32),
            mode: Some(mode),
            max_error: Some(0.002),
            ..Default::default()
        };
        let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
        let d = Decoder::new(&bytes).unwrap();
        let per = d.vertex_count() * 3;
        // More frames than the decoder blends in one pass (8), and a partial pass after.
        let count = (d.frame_count() - 3).min(13);
        assert!(count > 8, "{} frames", d.frame_count());
        let mut range = vec![0.0f32; per * count];
        d.decode_range(3, count, &mut range).unwrap();
        let mut one = vec![0.0f32; per];
        for f in 0..count {
            d.decode_frame(3 + f, &mut one).unwrap();
            for (x, y) in range[f * per..(f + 1) * per].iter().zip(&one) {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "{mode:?}: decode_range differs from decode_frame in frame {}",
                    3 + f
                );
            }
        }
        // sample() at a key is that key; halfway is the mean of its neighbours (LINEAR).
        let mut s = vec![0.0f32; per];
        d.sample(d.time(4), &mut s).unwrap();
        d.decode_frame(4, &mut one).unwrap();
        assert!(s.iter().zip(&one).all(|(x, y)| (x - y).abs() <= 1e-5));
        let mut f5 = vec![0.0f32; per];
        d.decode_frame(5, &mut f5).unwrap();
        d.sample(0.5 * (d.time(4) + d.time(5)), &mut s).unwrap();
        for ((x, y), z) in s.iter().zip(&one).zip(&f5) {
            assert!((x - 0.5 * (y + z)).abs() <= 1e-5);
        }
        assert!(d.decode_frame(d.frame_count(), &mut one).is_err());
        assert!(d.decode_frame(0, &mut one[1..]).is_err());
        assert_eq!(d.frames().count(), d.frame_count());
    }
}

#[test]
fn blending_is_linear_in_the_weights() {
    let a = fxz::synth::face();
    let (bytes, _) = encode(
        &a,
        &EncodeOptions {
            control_points: Some(32),
            ..Default::default()
        },
        |_| {},
    )
    .unwrap();
    let d = Decoder::new(&bytes).unwrap();
    let k = d.target_count();
    let per = d.vertex_count() * 3;
    let mut rest = vec![0.0f32; per];
    d.blend(&vec![0.0; k], &mut rest).unwrap();
    let w: Vec<f32> = (0..k)
        .map(|j| 0.3 + 0.2 * j as f32 - 0.1 * (j * j) as f32)
        .collect();
    let mut blended = vec![0.0f32; per];
    d.blend(&w, &mut blended).unwrap();
    let mut sum: Vec<f64> = rest.iter().map(|&x| x as f64).collect();
    let mut shape = vec![0.0f32; per];
    for (j, &wj) in w.iter().enumerate() {
        d.target_shape(j, &mut shape).unwrap();
        for ((s, &t), &r) in sum.iter_mut().zip(&shape).zip(&rest) {
            *s += wj as f64 * (t as f64 - r as f64);
        }
    }
    for (x, y) in blended.iter().zip(&sum) {
        assert!(
            (*x as f64 - y).abs() < 1e-5,
            "blend is not the weighted sum of targets"
        );
    }
}

fn corpus_roundtrip(rel: &str, m: usize, budget_rel: f64) {
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join(rel), None).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let diag = a.diagonal();
    let opts = EncodeOptions {
        control_points: Some(m),
        max_error: Some(budget_rel * diag),
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let d = Decoder::new(&bytes).unwrap();
    let t = common::true_max_error(&a, &d);
    eprintln!(
        "{rel}: {} bytes, max error {:.3e} of the diagonal (KG {:.4} %)",
        bytes.len(),
        t / diag,
        rep.error.kg_percent
    );
    assert!(t <= budget_rel * diag, "{rel}: {t} over budget");
}

#[test]
fn corpus_facecap_plain() {
    corpus_roundtrip("corpora/facecap/facecap_plain.glb", 64, 1e-3);
}

#[test]
fn corpus_facecap_sparse_reads_like_plain() {
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/facecap/facecap_plain.glb"), None).unwrap();
    let b = fxz::io::read(
        &shared.join("corpora/facecap/facecap_plain_sparse.glb"),
        None,
    )
    .unwrap();
    assert_eq!(a.frame_count(), 335);
    assert_eq!(a.vertex_count(), 2694);
    for f in [0, 100, 334] {
        assert_eq!(a.frame_positions(f), b.frame_positions(f), "frame {f}");
    }
}

#[test]
fn corpus_robot_rivets_are_coded_as_copies_within_the_budget() {
    // RobotExpressive's head carries 24 rivets, 18 of them translated copies of 6 (spec
    // §4.3's copies): its REST has an order kind of 4–7 and the file minor version 2.
    let Some(shared) = common::shared() else {
        return;
    };
    let rel = "corpora/threejs/RobotExpressive.glb";
    let a = fxz::io::read(&shared.join(rel), None).unwrap();
    let diag = a.diagonal();
    let opts = EncodeOptions {
        control_points: Some(16),
        max_error: Some(1e-3 * diag),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
    let sections = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
    let rest = sections.iter().find(|s| &s.tag == b"REST").unwrap();
    assert!(
        rest.payload[0] >= 4,
        "REST's order kind {}",
        rest.payload[0]
    );
    assert_eq!(u16::from_le_bytes([bytes[10], bytes[11]]), 2);
    let d = Decoder::new(&bytes).unwrap();
    let t = common::true_max_error(&a, &d);
    assert!(t <= 1e-3 * diag, "{t} over budget");
}

#[test]
fn corpus_md2_caches() {
    corpus_roundtrip("corpora/md2/sydney_frames.pc2", 32, 1e-3);
    corpus_roundtrip("corpora/md2/faerie_frames.pc2", 32, 1e-3);
}

#[test]
fn corpus_peer_dev_and_skinned_multi_primitive() {
    // A sphere "face" with an unreferenced vertex (once a factorisation failure), its
    // CUBICSPLINE and STEP + sparse variants, and a skinned mesh with 3 morphed primitives.
    corpus_roundtrip("corpora/peer-dev/synth_face.glb", 32, 1e-3);
    corpus_roundtrip("corpora/peer-dev/synth_face_cubic.glb", 32, 1e-3);
    corpus_roundtrip("corpora/peer-dev/synth_face_step_sparse.glb", 32, 1e-3);
    corpus_roundtrip("corpora/threejs/RobotExpressive.glb", 16, 1e-3);
}

#[test]
fn corpus_khronos_samples() {
    corpus_roundtrip(
        "corpora/khronos/AnimatedMorphCube/AnimatedMorphCube.gltf",
        4,
        1e-3,
    );
    corpus_roundtrip(
        "corpora/khronos/MorphStressTest/MorphStressTest.gltf",
        32,
        1e-3,
    );
}

#[test]
fn corpus_facecap_meshopt_reads_like_plain() {
    // The original three.js facecap.glb: EXT_meshopt_compression, KHR_mesh_quantization,
    // normalised-byte weights. It must read as the same animation as the plain copy.
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/facecap/facecap_plain.glb"), None).unwrap();
    let b = fxz::io::read(&shared.join("corpora/facecap/facecap.glb"), None).unwrap();
    assert_eq!(a.vertex_count(), b.vertex_count());
    assert_eq!(a.frame_count(), b.frame_count());
    assert_eq!(a.triangles, b.triangles);
    for f in [0, 17, 200, 334] {
        let (pa, pb) = (a.frame_positions(f), b.frame_positions(f));
        let worst = pa
            .iter()
            .zip(&pb)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "frame {f}: meshopt read differs by {worst}");
    }
}

#[test]
fn blended_parameters_decode_to_blended_shapes_on_facecap() {
    // Issue check: the weighted sum of parameters decodes to the weighted sum of the decoded
    // target shapes (linearity), on facecap.
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/facecap/facecap_plain.glb"), None).unwrap();
    let opts = EncodeOptions {
        control_points: Some(64),
        max_error: Some(1e-3 * a.diagonal()),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
    let d = Decoder::new(&bytes).unwrap();
    let k = d.target_count();
    let w: Vec<f64> = (0..k)
        .map(|j| ((j * 37) % 11) as f64 / 10.0 - 0.2)
        .collect();
    let from_params = fxz::blend::blend_parameters(&d, &w, None).unwrap();
    let wf: Vec<f32> = w.iter().map(|&x| x as f32).collect();
    let mut from_shapes = vec![0.0f32; d.vertex_count() * 3];
    d.blend(&wf, &mut from_shapes).unwrap();
    let worst = from_params
        .iter()
        .zip(&from_shapes)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-5,
        "parameter blend differs from shape blend by {worst}"
    );
    // An importance map of zeros removes the parametric part: only rest + residual remain.
    let zeros = vec![0.0; d.info().control_points];
    let flat = fxz::blend::blend_parameters(&d, &w, Some(&zeros)).unwrap();
    assert!(
        flat.iter()
            .zip(&from_params)
            .any(|(x, y)| (x - y).abs() > 1e-3)
    );
    // The blend written as a one-target .fxz decodes to the exact blend within the bound
    // its requantisation allows: 1/16 of a residual step plus 1/128 of a parameter step
    // times the largest absolute row sum of B.
    let model = fxz::blend::blend_model(&d, &w, None, "mix").unwrap();
    let bytes2 = fxz::format::container::write(&model.to_sections()).unwrap();
    let d2 = Decoder::new(&bytes2).unwrap();
    assert_eq!(d2.target_count(), 1);
    assert_eq!(d2.target_names(), ["mix".to_string()]);
    let mut got = vec![0.0f32; d2.vertex_count() * 3];
    d2.target_shape(0, &mut got).unwrap();
    let rstep = d.file_model().residual.as_ref().map_or(0.0, |r| r.step);
    let bound = rstep / 16.0 + d.file_model().params.step / 128.0 * row_bound(&d) + 1e-5;
    let worst = got
        .iter()
        .zip(&from_params)
        .map(|(x, y)| (x - y).abs() as f64)
        .fold(0.0, f64::max);
    assert!(
        worst <= bound,
        "one-target blend file is off by {worst} (bound {bound})"
    );
}

/// Largest absolute row sum of B over its columns (per axis, the three axes are alike).
fn row_bound(d: &Decoder) -> f64 {
    let n = d.file_model().welded_count();
    let m = d.info().control_points;
    let mut sums = vec![0.0f64; n];
    let mut e = vec![0.0; m * 3];
    let mut out = vec![0.0; n * 3];
    for c in 0..m {
        e.iter_mut().for_each(|x| *x = 0.0);
        out.iter_mut().for_each(|x| *x = 0.0);
        e[3 * c] = 1.0;
        d.basis().unwrap().apply_add(&e, &mut out);
        for (s, o) in sums.iter_mut().zip(out.chunks_exact(3)) {
            *s += o[0].abs();
        }
    }
    sums.into_iter().fold(0.0, f64::max)
}

#[test]
fn vertex_cache_formats_read_the_same_frames() {
    // PC2, MDD and an OBJ sequence of the same motion read as the same animation.
    let a = fxz::synth::mini(true);
    let fxz::io::Content::Frames { frames, .. } = &a.content else {
        panic!()
    };
    let dir = std::env::temp_dir().join(format!("fxz-caches-{}", std::process::id()));
    let seq = dir.join("seq");
    std::fs::create_dir_all(&seq).unwrap();
    std::fs::write(
        dir.join("m_ref.obj"),
        fxz::io::obj::write(&a.rest, &a.triangles),
    )
    .unwrap();
    std::fs::write(dir.join("m.pc2"), fxz::io::pc2::write(frames)).unwrap();
    std::fs::write(dir.join("m.mdd"), fxz::io::pc2::write_mdd(frames, 4.0)).unwrap();
    for (f, fr) in frames.iter().enumerate() {
        let p: Vec<[f64; 3]> = fr
            .iter()
            .map(|q| [q[0] as f64, q[1] as f64, q[2] as f64])
            .collect();
        // Names that sort differently as text and as numbers.
        std::fs::write(
            seq.join(format!("frame{}.obj", f * 5)),
            fxz::io::obj::write(&p, &a.triangles),
        )
        .unwrap();
    }
    let pc2 = fxz::io::read(&dir.join("m.pc2"), None).unwrap();
    let mdd = fxz::io::read(&dir.join("m.mdd"), None).unwrap();
    let objs = fxz::io::read(&seq, Some(&dir.join("m_ref.obj"))).unwrap();
    assert_eq!(pc2.frame_count(), frames.len());
    for f in 0..frames.len() {
        assert_eq!(
            pc2.frame_positions(f),
            mdd.frame_positions(f),
            "mdd frame {f}"
        );
        let (x, y) = (pc2.frame_positions(f), objs.frame_positions(f));
        assert!(
            x.iter().zip(&y).all(|(p, q)| (p - q).abs() < 1e-6),
            "obj sequence frame {f}"
        );
    }
    let mut bad = fxz::io::pc2::write_mdd(frames, 4.0);
    bad.truncate(bad.len() - 4);
    std::fs::write(dir.join("bad.mdd"), bad).unwrap();
    std::fs::copy(dir.join("m_ref.obj"), dir.join("bad_ref.obj")).unwrap();
    let e = fxz::io::read(&dir.join("bad.mdd"), None).unwrap_err();
    assert!(e.to_string().contains("MDD header says"), "{e}");
}

#[test]
fn retime_resamples_weight_tracks_and_retimes_caches() {
    let a = fxz::synth::face();
    let mut b = a.clone();
    b.retime(10.0, 10_000).unwrap();
    let (
        fxz::io::Content::Targets {
            times: t0,
            weights: w0,
            ..
        },
        fxz::io::Content::Targets {
            times: t1,
            weights: w1,
            ..
        },
    ) = (&a.content, &b.content)
    else {
        panic!("targets expected")
    };
    // 30 fps keys over 2.967 s resampled at 10 fps: 30 keys, every third original key.
    assert_eq!(t1.len(), 30);
    for (f, (t, w)) in t1.iter().zip(w1).enumerate() {
        assert!((t - f as f64 / 10.0).abs() < 1e-12);
        let k = 3 * f;
        assert!((t0[k] - t).abs() < 1e-9);
        for (x, y) in w.iter().zip(&w0[k]) {
            assert!((x - y).abs() < 1e-6, "key {f}: {x} vs {y}");
        }
    }
    // Halfway between two keys: the mean of their weights.
    let mut c = a.clone();
    c.retime(60.0, 10_000).unwrap();
    let fxz::io::Content::Targets { weights: w2, .. } = &c.content else {
        unreachable!()
    };
    for (x, (p, q)) in w2[1].iter().zip(w0[0].iter().zip(&w0[1])) {
        assert!((x - 0.5 * (p + q)).abs() < 1e-6);
    }
    // Too many keys, or a bad rate, is an error, not an allocation.
    assert!(a.clone().retime(1e9, 10_000).is_err());
    assert!(a.clone().retime(0.0, 10_000).is_err());
    // A cache: frame f at f / fps.
    let mut m = fxz::synth::mini(true);
    m.retime(24.0, 10_000).unwrap();
    let fxz::io::Content::Frames { times, .. } = &m.content else {
        panic!("frames expected")
    };
    for (f, t) in times.iter().enumerate() {
        assert!((t - f as f64 / 24.0).abs() < 1e-12);
    }
}

#[test]
fn direct_target_solves_match_the_basis_product() {
    // Expressions-mode files with an implicit basis open by solving for B·P_j directly
    // (3·K solves); the basis, rebuilt on request, must give the same targets.
    let a = fxz::synth::face();
    let opts = fxz::encode::EncodeOptions {
        control_points: Some(48),
        max_error: Some(0.002),
        ..Default::default()
    };
    let (bytes, _) = fxz::encode::encode(&a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    // The decoder keeps RESI coded (its values are in the targets); the model it hands out
    // decodes the same integers the full parse reads.
    let model = dec.file_model();
    let (full, _) = fxz::decode::parse(&bytes, &fxz::Limits::default()).unwrap();
    assert!(
        dec.has_residual() && model.residual.is_some(),
        "the test needs a residual"
    );
    assert_eq!(model.residual, full.residual);
    let (n, m) = (model.welded_count(), model.handles.len());
    let b = dec.basis().unwrap();
    let mut worst = 0.0f64;
    for j in 0..dec.target_count() {
        let p: Vec<f64> = model.params.q[j * m * 3..(j + 1) * m * 3]
            .iter()
            .map(|&q| q as f64 * model.params.step)
            .collect();
        let mut d = vec![0.0; n * 3];
        b.apply_add(&p, &mut d);
        if let Some(r) = &model.residual {
            for (x, &q) in d.iter_mut().zip(&r.q[j * n * 3..(j + 1) * n * 3]) {
                *x += q as f64 * r.step;
            }
        }
        let t = dec.welded_target(j).unwrap();
        for (x, y) in d.iter().zip(t) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(dec.target_count() > 0);
    assert!(
        worst < 1e-9 * model.diagonal,
        "direct solves differ by {worst:e}"
    );
}

#[test]
fn keys_at_two_rates_are_stored_on_a_grid() {
    // Two clips back to back, at 24 and 30 fps, with f32 key times as glTF stores them: time
    // kind 2 (spec §4.7) keeps every time to f32 rounding in a fraction of a byte each.
    let mut a = fxz::synth::mini(false);
    let fxz::io::Content::Targets { times, .. } = &mut a.content else {
        unreachable!()
    };
    let f = times.len();
    for (i, t) in times.iter_mut().enumerate() {
        let x = if i < f / 2 {
            i as f64 / 24.0
        } else {
            (f / 2) as f64 / 24.0 + 0.5 + (i - f / 2) as f64 / 30.0
        };
        *t = f64::from(x as f32);
    }
    let (_, dec) = encoded_keeping_times(&a);
    assert!(matches!(
        dec.file_model().times,
        fxz::format::Times::Grid { .. }
    ));
}

/// `a` encoded (6 control points, budget 10⁻³) and decoded, every key time back to within
/// 10⁻⁶ s.
fn encoded_keeping_times(a: &fxz::io::Animation) -> (Vec<u8>, Decoder) {
    let fxz::io::Content::Targets { times, .. } = &a.content else {
        unreachable!()
    };
    let opts = fxz::encode::EncodeOptions {
        control_points: Some(6),
        max_error: Some(1e-3),
        ..Default::default()
    };
    let (bytes, _) = fxz::encode::encode(a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    for (i, &t) in times.iter().enumerate() {
        assert!(
            (dec.time(i) - t).abs() <= 1e-6,
            "key {i}: {} vs {t}",
            dec.time(i)
        );
    }
    (bytes, dec)
}

#[test]
fn long_clips_at_fixed_rates_code_their_gaps_relative_to_the_previous_gap() {
    // RobotExpressive's shape of track: 60 keys at 24 fps, then 60 at 30 fps, on a 1/120 s
    // grid (gaps of 4, then 3), f32 times as glTF stores them. As they are, every 4 would
    // pay a direct mantissa bit; relative to the previous gap (time kind 3, spec §4.7)
    // nearly every gap is a zero.
    let mut a = fxz::synth::mini(false);
    let fxz::io::Content::Targets { times, weights, .. } = &mut a.content else {
        unreachable!()
    };
    *times = (0..60)
        .map(|i| i as f64 / 24.0)
        .chain((0..60).map(|i| 60.0 / 24.0 + i as f64 / 30.0))
        .map(|t| f64::from(t as f32))
        .collect();
    *weights = (0..times.len())
        .map(|i| {
            let u = (i as f32 * 0.1).sin();
            vec![u, 0.5 * u, 0.0]
        })
        .collect();
    let (bytes, dec) = encoded_keeping_times(&a);
    let sections = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
    let trak = sections.iter().find(|s| &s.tag == b"TRAK").unwrap();
    assert_eq!(trak.payload[0], 3, "time kind 3");
    match &dec.file_model().times {
        fxz::format::Times::Grid { step, k, .. } => {
            assert!((step - 1.0 / 120.0).abs() < 1e-9, "grid step {step}");
            let gaps: Vec<u64> = k.windows(2).map(|w| w[1] - w[0] - 1).collect();
            // The join (59/24 s to 60/24 s) is a 24 fps interval too.
            assert_eq!(gaps.iter().filter(|&&g| g == 4).count(), 60);
            assert_eq!(gaps.iter().filter(|&&g| g == 3).count(), 59);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn named_clips_survive_encode_decode_and_the_glb() {
    // Two glTF animations driving one mesh: "talk" and "blink".
    let a = fxz::synth::mini(false);
    let glb = fxz::io::glb::from_animation(&a).unwrap();
    let jl = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + jl]).unwrap();
    let bin = glb[20 + jl + 8..].to_vec();
    let mut second = json["animations"][0].clone();
    second["name"] = serde_json::json!("blink");
    json["animations"][0]["name"] = serde_json::json!("talk");
    json["animations"].as_array_mut().unwrap().push(second);
    let two = fxz::io::glb::container(&json, &bin).unwrap();
    let read = fxz::io::gltf::parse(&two, None, "two.glb", &Default::default()).unwrap();
    let fxz::io::Content::Targets { clips, times, .. } = &read.content else {
        unreachable!()
    };
    let keys = times.len() / 2;
    assert_eq!(clips.len(), 2);
    assert_eq!((clips[0].name.as_str(), clips[0].first_key), ("talk", 0));
    assert_eq!(
        (clips[1].name.as_str(), clips[1].first_key),
        ("blink", keys)
    );
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-3),
        control_points: Some(8),
        ..Default::default()
    };
    let (bytes, _) = fxz::encode::encode(&read, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    let c = dec.clips();
    assert_eq!(c.len(), 2);
    assert_eq!(c[1].name, "blink");
    assert_eq!((c[1].first_key, c[1].key_count), (keys, keys));
    // sample_clip(1, 0) is clip 1's first key; past its end it holds its last key, never
    // running into another clip.
    let n = dec.vertex_count();
    let (mut s, mut f) = (vec![0.0f32; 3 * n], vec![0.0f32; 3 * n]);
    dec.sample_clip(1, 0.0, &mut s).unwrap();
    dec.decode_frame(keys, &mut f).unwrap();
    assert_eq!(s, f);
    dec.sample_clip(0, 1e6, &mut s).unwrap();
    dec.decode_frame(keys - 1, &mut f).unwrap();
    assert_eq!(s, f);
    assert!(dec.sample_clip(2, 0.0, &mut s).is_err());
    // A glb of the decoded animation has one animation per clip, by name.
    let back = fxz::io::glb::from_animation(&read).unwrap();
    let jl = u32::from_le_bytes([back[12], back[13], back[14], back[15]]) as usize;
    let j: serde_json::Value = serde_json::from_slice(&back[20..20 + jl]).unwrap();
    let names: Vec<&str> = j["animations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["talk", "blink"]);
}

/// The scrambled face encoded at 0.1 % with 64 control points, reordered or not and with its
/// copies merged or not: the decoder, the file's length and the report.
fn scrambled_encode(
    a: &fxz::io::Animation,
    reorder: bool,
    merge_copies: bool,
) -> (Decoder, usize, fxz::encode::EncodeReport) {
    let opts = EncodeOptions {
        control_points: Some(64),
        max_error: Some(1e-3 * a.diagonal()),
        reorder,
        merge_copies,
        ..Default::default()
    };
    let (bytes, rep) = encode(a, &opts, |_| {}).unwrap();
    (Decoder::new(&bytes).unwrap(), bytes.len(), rep)
}

/// `EncodeOptions::reorder` on a source whose vertex order is neither its triangles' first
/// use nor the coder's: kept, the order costs a map; reordered, the file is smaller, its map
/// is the cheapest sequence (non-decreasing), every decoded vertex is within the budget of
/// the source vertex the report names, and `compare::decoded_correspondence` (what `fxz
/// verify` uses) finds those vertices without the report.
#[test]
fn a_reordered_file_drops_the_map_and_names_each_decoded_vertex_source() {
    let a = common::scrambled_face();
    let n = a.vertex_count();
    let budget = 1e-3 * a.diagonal();
    let run = |reorder: bool| scrambled_encode(&a, reorder, false);
    let (kept, kept_len, kept_rep) = run(false);
    assert!(kept_rep.source_vertex.is_none());
    assert!(common::true_max_error(&a, &kept) <= budget);
    let same = fxz::compare::decoded_correspondence(&a, &kept).unwrap();
    assert!(same.map.iter().enumerate().all(|(r, &c)| r as u32 == c));

    let (re, re_len, re_rep) = run(true);
    assert!(
        re_len < kept_len,
        "reordered {re_len} bytes, kept {kept_len}"
    );
    let src = re_rep
        .source_vertex
        .expect("a reordered file names its sources");
    let mut sorted = src.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>());
    assert!(re.output_map().windows(2).all(|w| w[0] <= w[1]));
    // Decoded vertex i against source vertex src[i].
    let t = common::true_max_error(&a.reordered(&src), &re);
    assert!(
        t <= budget,
        "true max error {t} exceeds the budget {budget}"
    );
    let mut truth = vec![0u32; n];
    for (i, &s) in src.iter().enumerate() {
        truth[s as usize] = i as u32;
    }
    let found = fxz::compare::decoded_correspondence(&a, &re).unwrap();
    let welded = re.output_map();
    let agree = found
        .map
        .iter()
        .zip(&truth)
        .filter(|&(&c, &t)| welded[c as usize] == welded[t as usize])
        .count();
    assert!(
        agree * 100 >= 99 * n,
        "{agree} of {n} vertices matched to their own decoded vertex"
    );
    let through = fxz::encode::measure_decoded_through(&a, &re, a.diagonal(), &found.map).unwrap();
    assert!(through.max <= budget);
    let exact = fxz::encode::measure_decoded_through(&a, &re, a.diagonal(), &truth).unwrap();
    assert!((exact.max - t).abs() <= 1e-12 * t.max(1.0));
}

/// `EncodeOptions::merge_copies`: the synthetic face's seam copies (3,185 vertices, 3,073
/// welded) are decoded as one vertex each, the file is smaller than the reordered file that
/// keeps them, and every source vertex, measured by the tests' own loop against the decoded
/// vertex the report names for it, is within the budget.
#[test]
fn merged_copies_decode_one_vertex_per_welded_vertex_within_the_budget() {
    let a = common::scrambled_face();
    let n = a.vertex_count();
    let budget = 1e-3 * a.diagonal();
    let run = |merge_copies: bool| scrambled_encode(&a, true, merge_copies);
    let (_, kept_len, kept_rep) = run(false);
    let (dec, len, rep) = run(true);
    assert!(rep.welded < n, "the face has seam copies");
    assert_eq!(kept_rep.vertices, n);
    assert_eq!(rep.vertices, n, "the report counts the source's vertices");
    assert_eq!(dec.vertex_count(), rep.welded);
    assert!(len < kept_len, "merged {len} bytes, copies kept {kept_len}");
    let src = rep
        .source_vertex
        .expect("decoded vertices name their sources");
    let of = rep
        .decoded_vertex
        .expect("source vertices name their decoded ones");
    assert_eq!((src.len(), of.len()), (rep.welded, n));
    for (i, &s) in src.iter().enumerate() {
        assert_eq!(
            of[s as usize] as usize, i,
            "decoded vertex {i}'s source {s}"
        );
    }
    let worst = common::true_max_error_through(&a, &dec, &of);
    assert!(
        worst <= budget,
        "true max error {worst} over the budget {budget}"
    );
    let through = fxz::encode::measure_decoded_through(&a, &dec, a.diagonal(), &of).unwrap();
    assert!((through.max - worst).abs() <= 1e-12 * worst.max(1.0));
}

/// Targets that are frames of one motion (as three.js Horse's gallop poses) have their
/// parameters coded relative to the previous target (PARM's temporal predictors in
/// expressions mode, spec §4.6), and decode within the budget.
#[test]
fn targets_that_are_frames_of_one_motion_use_the_temporal_predictors() {
    use fxz::io::Content;
    let cache = fxz::synth::face();
    let k = 12;
    let deltas: Vec<Vec<[f32; 3]>> = (0..k)
        .map(|f| {
            let p = cache.frame_positions(f * 7);
            p.chunks_exact(3)
                .zip(&cache.rest)
                .map(|(p, r)| std::array::from_fn(|a| (p[a] - r[a]) as f32))
                .collect()
        })
        .collect();
    let a = fxz::io::Animation {
        content: Content::Targets {
            names: (0..k).map(|j| format!("pose_{j}")).collect(),
            deltas,
            times: (0..k).map(|f| f as f64 / 30.0).collect(),
            weights: (0..k)
                .map(|f| (0..k).map(|j| if j == f { 1.0 } else { 0.0 }).collect())
                .collect(),
            interpolation: fxz::io::Interpolation::Linear,
            clips: Vec::new(),
            default_weights: Vec::new(),
        },
        ..cache
    };
    let budget = 2e-4 * a.diagonal();
    let opts = EncodeOptions {
        max_error: Some(budget),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
    let secs = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
    let byte = |tag: &[u8; 4]| secs.iter().find(|s| &s.tag == tag).unwrap().payload[8];
    assert!(byte(b"PARM") > 0, "PARM's predictor");
    // RESI's temporal predictors win where the residual is correlated from pose to pose
    // (`expr_motion_targets.fxz` uses predictor 2); here any of the four may.
    assert!(byte(b"RESI") <= 3, "RESI's predictor");
    let d = Decoder::new(&bytes).unwrap();
    assert!(common::true_max_error(&a, &d) <= budget);
}

/// chickenCrossing at 0.1 % (its collapsed corners nudged into slivers): the decoder's own
/// basis differs from the encoder's by more than the budget's margin, so the encoder codes
/// the count again with the decoder's basis instead of falling back on a finer rest grid
/// (which made the file 10 % larger), and a fresh decoder measures the file within the
/// budget by the tests' own loop.
#[test]
fn a_decoder_basis_off_the_encoders_recodes_the_count_not_the_rest_grid() {
    let Some(shared) = common::shared() else {
        return;
    };
    let a = fxz::io::read(&shared.join("corpora/sequences/chickenCrossing.pc2"), None).unwrap();
    let budget = 1e-3 * a.diagonal();
    let opts = EncodeOptions {
        max_error: Some(budget),
        ..Default::default()
    };
    let mut said = Vec::new();
    let (bytes, rep) = encode(&a, &opts, |s| said.push(s.to_string())).unwrap();
    let finer = said.iter().find(|s| s.contains("trying a finer one"));
    assert!(finer.is_none(), "fell back on a finer grid: {finer:?}");
    assert!(
        said.iter().any(|s| s.contains("again with that basis")),
        "the encoder's basis met the decoder's: this test no longer exercises the recode"
    );
    let dec = Decoder::new(&bytes).unwrap();
    let t = common::true_max_error(&a, &dec);
    assert!(t <= budget, "true max error {t} over the budget {budget}");
    assert!(
        (rep.error.max - t).abs() <= 1e-9 * budget,
        "the report's max error {} against the decoder's {t}",
        rep.error.max
    );
}

#[test]
fn a_motion_played_twice_is_coded_once_and_then_against_itself() {
    // The synthetic face's motion as a vertex cache, its first 20 frames and then the same
    // 20 again (as horse-gallop's 48 frames are its first 24 twice): the second pass reads
    // the first through PARM's and RESI's column references, so the file is far from twice
    // the first pass's, and each frame of the second pass references the frame 20 before.
    let face = fxz::synth::face();
    let once: Vec<Vec<[f32; 3]>> = (0..20)
        .map(|f| {
            face.frame_positions(2 * f)
                .chunks_exact(3)
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect()
        })
        .collect();
    let cache = |frames: Vec<Vec<[f32; 3]>>| fxz::io::Animation {
        content: fxz::io::Content::Frames {
            times: (0..frames.len()).map(|f| f as f64 / 30.0).collect(),
            frames,
        },
        ..face.clone()
    };
    let single = cache(once.clone());
    let twice = cache(once.iter().chain(&once).cloned().collect());
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-3),
        control_points: Some(128),
        ..Default::default()
    };
    let (one, _) = encode(&single, &opts, |_| {}).unwrap();
    let (two, _) = encode(&twice, &opts, |_| {}).unwrap();
    assert!(
        (two.len() as f64) < 1.1 * one.len() as f64,
        "{} bytes for the motion twice against {} once",
        two.len(),
        one.len()
    );
    let d = Decoder::new(&two).unwrap();
    assert!(common::true_max_error(&twice, &d) <= 1e-3 * twice.diagonal());
    let refs = &d.file_model().references;
    assert_eq!(refs.len(), 40, "PARM's column references");
    for c in 21..40 {
        assert_eq!(refs[c] as usize, c - 20, "frame {c}'s reference");
    }
}

#[test]
fn a_faces_right_targets_are_predicted_from_the_left_ones_reflection() {
    // The synthetic face's smile_R and blink_R are smile_L's and blink_L's mirror images
    // about x = 0, the face's own plane of symmetry: PARM reads them through its mirror
    // (predictor 4, spec §4.6), which the writer keeps only where it codes smaller.
    let face = fxz::synth::face();
    let opts = EncodeOptions {
        max_error_of_diagonal: Some(1e-4),
        control_points: Some(256),
        ..Default::default()
    };
    let (bytes, _) = encode(&face, &opts, |_| {}).unwrap();
    let sections = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
    let parm = sections.iter().find(|s| &s.tag == b"PARM").unwrap();
    assert_eq!(parm.payload[8], 4, "PARM's mirror");
    let d = Decoder::new(&bytes).unwrap();
    let m = d.file_model();
    let (axis, plane) = m.mirror.expect("a mirror");
    assert_eq!(axis, 0, "the face is symmetric in x");
    // The rest is symmetric about x = 0: the plane is the sum of the extreme x integers.
    let (lo, hi) = m
        .positions
        .q
        .chunks_exact(3)
        .fold((i64::MAX, i64::MIN), |(l, h), p| (l.min(p[0]), h.max(p[0])));
    assert!(
        (plane - (lo + hi)).abs() <= 2,
        "plane {plane}, extent {lo}..{hi}"
    );
    assert!(common::true_max_error(&face, &d) <= 1e-4 * face.diagonal());
}

#[test]
fn targets_without_a_track_encode_in_frames_mode_one_frame_a_target() {
    // A glTF whose morph targets no animation drives (Khronos MorphPrimitivesTest): in frames
    // mode the targets are the frames. The file once stored no key times for them, and the
    // encoder's own reading of it failed ("TRAK: too short for 3 key times").
    let mut a = fxz::synth::mini(false);
    if let fxz::io::Content::Targets { times, weights, .. } = &mut a.content {
        times.clear();
        weights.clear();
    }
    let budget = 1e-3 * a.diagonal();
    let opts = EncodeOptions {
        mode: Some(Mode::Frames),
        max_error: Some(budget),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).expect("encodes");
    let d = Decoder::new(&bytes).expect("decodes");
    assert_eq!(d.info().mode, Mode::Frames);
    assert_eq!(d.frame_count(), 3);
    for f in 0..3 {
        assert_eq!(d.time(f), f as f64, "frame {f}'s time");
    }
    let t = common::true_max_error(&a, &d);
    assert!(
        t <= budget,
        "true max error {t} exceeds the budget {budget}"
    );
}

#[test]
fn zero_area_triangles_are_kept_and_encode_within_the_budget() {
    // Exporters leave zero-area triangles in real assets. The basis floors a thin triangle's
    // area (spec §5 rule 1), so the encoder keeps them: a collinear one (a vertex at the
    // midpoint of an edge) and one whose three corners share a rest position but move apart
    // (nudged apart on the rest grid). Both were once refused ("has zero area").
    let mut a = fxz::synth::mini(false);
    let n = a.rest.len() as u32;
    let (p0, p1, p7) = (a.rest[0], a.rest[1], a.rest[7]);
    a.rest
        .push(std::array::from_fn(|k| 0.5 * p0[k] + 0.5 * p1[k]));
    a.rest.extend([p7; 3]);
    a.triangles.push([0, n, 1]);
    a.triangles.push([n + 1, n + 2, n + 3]);
    if let fxz::io::Content::Targets { deltas, .. } = &mut a.content {
        for (t, d) in deltas.iter_mut().enumerate() {
            let s = 0.01 * (t + 1) as f32;
            d.extend([[0.0, s, 0.0], [s, 0.0, 0.0], [0.0, 0.0, s], [-s, s, 0.0]]);
        }
    }
    let tris = a.triangles.len();
    let diag = a.diagonal();
    for mode in [Mode::Expressions, Mode::Frames] {
        for budget in [Some(1e-2 * diag), Some(1e-4 * diag), None] {
            let opts = EncodeOptions {
                mode: Some(mode),
                max_error: budget,
                control_points: budget.is_none().then_some(8),
                ..Default::default()
            };
            let what = format!("{mode:?} {budget:?}");
            let (bytes, _) = encode(&a, &opts, |_| {}).unwrap_or_else(|e| panic!("{what}: {e}"));
            let d = Decoder::new(&bytes).unwrap();
            assert_eq!(
                d.output_triangles().len(),
                tris,
                "{what}: every triangle kept"
            );
            if let Some(b) = budget {
                let t = common::true_max_error(&a, &d);
                assert!(t <= b, "{what}: true max error {t} exceeds the budget {b}");
            }
        }
    }
}

#[test]
fn corners_sharing_a_position_on_the_sources_own_grid_leave_it_for_the_budgets() {
    // A rest saved on a grid coarser than the budget's is coded on it exactly, but a triangle
    // whose three corners share one position must have a corner nudged apart: a step of the
    // source's grid (here 0.1, over 10 % of the diagonal) would break the budget, which the
    // encoder once reported as unreachable.
    let mut rest: Vec<[f64; 3]> = (0..25)
        .map(|k| [0.1 * (k % 5) as f64, 0.1 * (k / 5) as f64, 0.0])
        .collect();
    let mut triangles = Vec::new();
    for y in 0..4u32 {
        for x in 0..4u32 {
            let a = 5 * y + x;
            triangles.extend([[a, a + 1, a + 6], [a, a + 6, a + 5]]);
        }
    }
    rest.extend([[0.2, 0.2, 0.0]; 3]);
    triangles.push([25, 26, 27]);
    let frames: Vec<Vec<[f32; 3]>> = (0..4)
        .map(|f| {
            rest.iter()
                .enumerate()
                .map(|(k, p)| {
                    let s = 0.01 * f as f64;
                    let dx = if k >= 25 { s * (k - 24) as f64 } else { 0.0 };
                    [
                        (p[0] + dx) as f32,
                        p[1] as f32,
                        (p[2] + s * (k as f64).sin()) as f32,
                    ]
                })
                .collect()
        })
        .collect();
    let a = fxz::io::Animation {
        source: "coincident".into(),
        rest,
        triangles,
        content: fxz::io::Content::Frames {
            times: (0..4).map(f64::from).collect(),
            frames,
        },
    };
    let budget = 1e-2 * a.diagonal();
    let opts = EncodeOptions {
        max_error: Some(budget),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).expect("encodes");
    let d = Decoder::new(&bytes).unwrap();
    let t = common::true_max_error(&a, &d);
    assert!(
        t <= budget,
        "true max error {t} exceeds the budget {budget}"
    );
}

/// `glb` with its JSON chunk edited by `f` (the binary chunk kept).
fn glb_with_json(glb: &[u8], f: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + len]).unwrap();
    f(&mut json);
    let mut text = serde_json::to_vec(&json).unwrap();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let bin = &glb[20 + len..];
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + text.len() + bin.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(bin);
    out
}

#[test]
fn default_weights_go_from_the_gltf_through_the_file_to_the_decoded_glb() {
    let a = fxz::synth::mini(false);
    let glb = fxz::io::glb::from_animation(&a).unwrap();
    let dir = std::env::temp_dir().join(format!("fxz-pose-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let read = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        fxz::io::read(&p, None)
    };
    let pose = |a: &fxz::io::Animation| match &a.content {
        fxz::io::Content::Targets {
            default_weights, ..
        } => default_weights.clone(),
        fxz::io::Content::Frames { .. } => panic!("targets"),
    };
    // The mesh's weights, and a node's, which glTF says take precedence.
    let mesh_posed = glb_with_json(&glb, |j| {
        j["meshes"][0]["weights"] = serde_json::json!([0.25, 0.0, -0.5])
    });
    let src = read("mesh.glb", &mesh_posed).unwrap();
    assert_eq!(pose(&src), vec![0.25, 0.0, -0.5]);
    let node_posed = glb_with_json(&mesh_posed, |j| {
        j["nodes"][0]["weights"] = serde_json::json!([0.0, 1.0, 0.0])
    });
    assert_eq!(
        pose(&read("node.glb", &node_posed).unwrap()),
        vec![0.0, 1.0, 0.0]
    );
    // All zero: no pose to keep.
    let zeros = glb_with_json(&glb, |j| {
        j["meshes"][0]["weights"] = serde_json::json!([0.0, 0.0, 0.0])
    });
    assert!(pose(&read("zeros.glb", &zeros).unwrap()).is_empty());
    // Zeros left at a stale length (targets added, weights not) lose nothing: accepted.
    let stale = glb_with_json(&glb, |j| {
        j["meshes"][0]["weights"] = serde_json::json!([0.0])
    });
    assert!(pose(&read("stale.glb", &stale).unwrap()).is_empty());
    // A count that is not the targets' is refused, naming the mesh.
    let short = glb_with_json(&glb, |j| {
        j["meshes"][0]["weights"] = serde_json::json!([0.5])
    });
    let e = read("short.glb", &short).unwrap_err().to_string();
    assert!(
        e.contains("mesh 0 has 1 default weights for 3 morph targets"),
        "{e}"
    );
    let text = glb_with_json(&glb, |j| {
        j["meshes"][0]["weights"] = serde_json::json!([0.5, "x", 0.0])
    });
    let e = read("text.glb", &text).unwrap_err().to_string();
    assert!(e.contains("default weight 1"), "{e}");

    // Encoded, the pose is the file's (minor version 1), and the decoded glb shows it.
    let opts = EncodeOptions {
        max_error: Some(1e-3 * src.diagonal()),
        ..Default::default()
    };
    let (bytes, _) = encode(&src, &opts, |_| {}).expect("encodes");
    let d = Decoder::new(&bytes).unwrap();
    assert_eq!(d.default_weights(), Some(&[0.25f32, 0.0, -0.5][..]));
    assert_eq!(d.info().version.minor, 1);
    let out = fxz::export::decoded_glb(&d).unwrap();
    assert_eq!(
        pose(&read("decoded.glb", &out).unwrap()),
        vec![0.25, 0.0, -0.5]
    );
    // An animation built in code with a pose that does not fit its targets is refused.
    let mut bad = src.clone();
    if let fxz::io::Content::Targets {
        default_weights, ..
    } = &mut bad.content
    {
        default_weights.pop();
    }
    let e = encode(&bad, &opts, |_| {}).unwrap_err().to_string();
    assert!(e.contains("2 default weights for 3 targets"), "{e}");
    // In frames mode there are no targets to weigh: the pose is not stored.
    let frames = EncodeOptions {
        mode: Some(Mode::Frames),
        ..opts
    };
    let (bytes, _) = encode(&src, &frames, |_| {}).expect("encodes");
    let d = Decoder::new(&bytes).unwrap();
    assert_eq!(d.default_weights(), None);
    assert_eq!(d.info().version.minor, 0);
    std::fs::remove_dir_all(&dir).ok();
}
