//! Lattice mode (spec §4.12): a cache quantised frame by frame, as MD2 stores it, is written
//! in lattice mode under a fine budget and decodes to its source's positions; float caches are
//! never taken for one; the section round-trips through the reader; and on the corpus's MD2
//! caches the lattice file is lossless and smaller than the basis file at fine budgets.

mod common;

use fxz::Decoder;
use fxz::encode::{EncodeOptions, encode};
use fxz::format::Mode;
use fxz::io::{Animation, Content};

fn source_frames(a: &Animation) -> &[Vec<[f32; 3]>] {
    match &a.content {
        Content::Frames { frames, .. } => frames,
        Content::Targets { .. } => unreachable!("a cache"),
    }
}

#[test]
fn a_cache_quantised_frame_by_frame_is_written_in_lattice_mode_and_decodes_to_its_source() {
    let a = common::md2_like_face();
    let diag = a.diagonal();
    let budget = 1e-4 * diag;
    let opts = EncodeOptions {
        max_error: Some(budget),
        ..Default::default()
    };
    let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
    assert_eq!(rep.mode, Mode::Lattice);
    let d = Decoder::new(&bytes).unwrap();
    assert_eq!(d.info().mode, Mode::Lattice);
    assert_eq!(d.info().control_points, 0);
    assert!(d.info().sections.iter().any(|s| s.tag == "LATT"));
    // Every decoded coordinate is its source's binary32 value to within the rounding of
    // `o + s · k` (a few ulps), far below any budget.
    let mut out = vec![0f32; 3 * d.vertex_count()];
    let mut worst = 0f64;
    for (f, src) in source_frames(&a).iter().enumerate() {
        d.decode_frame(f, &mut out).unwrap();
        for (p, q) in out.chunks_exact(3).zip(src) {
            for k in 0..3 {
                worst = worst.max((f64::from(p[k]) - f64::from(q[k])).abs());
            }
        }
    }
    assert!(worst <= 1e-6 * diag, "decoded {worst} from the source");
    let t = common::true_max_error(&a, &d);
    assert!(t <= budget && rep.error.max >= t * (1.0 - 1e-12));
    // The same cache without a budget is the paper's representation, not a lattice.
    let (plain, _) = encode(&a, &EncodeOptions::default(), |_| {}).unwrap();
    assert_ne!(Decoder::new(&plain).unwrap().info().mode, Mode::Lattice);
    // And the lattice file is smaller than the basis file the encoder also made.
    let basis = rep
        .trials
        .iter()
        .filter(|t| t.control_points > 0)
        .filter_map(|t| t.bytes)
        .min()
        .unwrap();
    assert!(bytes.len() < basis, "{} against {basis}", bytes.len());
}

#[test]
fn float_caches_and_targets_are_not_taken_for_lattices() {
    let face = fxz::synth::face();
    assert!(fxz::lattice::detect(&face).is_none(), "targets");
    let mini = fxz::synth::mini(true);
    assert!(fxz::lattice::detect(&mini).is_none(), "a float cache");
    let q = fxz::synth::per_frame_quantised(&mini, 255);
    let l = fxz::lattice::detect(&q).expect("quantised per frame");
    assert_eq!(l.origin.len(), q.frame_count());
    assert!(l.k.iter().all(|&k| (0..=255).contains(&k)), "bytes");
}

#[test]
fn a_lattice_file_reads_back_the_integers_it_was_written_with() {
    let a = common::md2_like_face();
    let opts = EncodeOptions {
        max_error: Some(1e-4 * a.diagonal()),
        ..Default::default()
    };
    let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
    let (model, _) = fxz::decode::parse(&bytes, &fxz::Limits::default()).unwrap();
    let again = fxz::format::container::write(&model.to_sections()).unwrap();
    let (back, _) = fxz::decode::parse(&again, &fxz::Limits::default()).unwrap();
    let (l0, l1) = (
        model.lattice.as_ref().unwrap(),
        back.lattice.as_ref().unwrap(),
    );
    assert_eq!(l0.origin, l1.origin);
    assert_eq!(l0.step, l1.step);
    assert_eq!(l0.k, l1.k);
}

#[test]
fn md2_caches_are_lossless_at_fine_budgets() {
    let Some(dir) = common::shared() else {
        return;
    };
    for name in ["sydney", "faerie"] {
        let path = dir.join(format!("corpora/md2/{name}_frames.pc2"));
        let a = fxz::io::read(&path, None).unwrap();
        let diag = a.diagonal();
        let opts = EncodeOptions {
            max_error: Some(1e-4 * diag),
            ..Default::default()
        };
        let (bytes, rep) = encode(&a, &opts, |_| {}).unwrap();
        assert_eq!(rep.mode, Mode::Lattice, "{name}");
        let d = Decoder::new(&bytes).unwrap();
        let t = common::true_max_error(&a, &d);
        assert!(t <= 1e-6 * diag, "{name}: {t}");
    }
}
