//! `spec/vectors/`: every valid vector decodes to its recorded info and frames (stored-basis
//! files bit-exactly, by CRC-32; implicit-basis files within the spec's conformance tolerance);
//! every invalid vector fails with its recorded error. Builds without the encoder, so it also
//! runs as `cargo test --no-default-features --test spec_vectors` (a decoder with no solver,
//! where implicit-basis vectors must fail with a clear "needs the solver" error).

use fxz::{Decoder, Error};
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("spec/vectors")
}

fn json(name: &str) -> serde_json::Value {
    let p = dir().join(name);
    serde_json::from_str(
        &std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

fn crc32(f: &[f32]) -> String {
    let b: Vec<u8> = f.iter().flat_map(|x| x.to_le_bytes()).collect();
    format!("{:08x}", crc32fast::hash(&b))
}

#[test]
fn valid_vectors_decode_as_recorded() {
    let list = json("valid.json");
    assert!(list.as_array().unwrap().len() >= 4);
    for v in list.as_array().unwrap() {
        let file = v["file"].as_str().unwrap();
        let bytes = std::fs::read(dir().join(file)).unwrap();
        assert_eq!(
            format!("{:08x}", crc32fast::hash(&bytes)),
            v["crc32"].as_str().unwrap(),
            "{file}: file bytes changed"
        );
        let info = fxz::decode::read_info(&bytes, &fxz::Limits::default()).unwrap();
        let want = &v["info"];
        assert_eq!(
            format!("{:?}", info.mode).to_lowercase(),
            want["mode"].as_str().unwrap(),
            "{file}"
        );
        assert_eq!(
            info.vertex_count as u64,
            want["vertices"].as_u64().unwrap(),
            "{file}"
        );
        assert_eq!(
            info.control_points as u64,
            want["control_points"].as_u64().unwrap(),
            "{file}"
        );
        assert_eq!(
            info.frame_count as u64,
            want["frames"].as_u64().unwrap(),
            "{file}"
        );
        assert_eq!(
            info.target_count as u64,
            want["targets"].as_u64().unwrap(),
            "{file}"
        );
        assert_eq!(
            info.has_residual,
            want["residual"].as_bool().unwrap(),
            "{file}"
        );
        let pose: Vec<f32> = want["default_weights"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(info.default_weights, pose, "{file}: default weights");
        // The minor version is the lowest that defines everything the file holds (spec
        // Appendix A): 2 for REST's copies (order kinds 4–7), 1 for POSE.
        let sections = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
        let copies = sections
            .iter()
            .any(|s| &s.tag == b"REST" && s.payload.first().is_some_and(|&k| k >= 4));
        let minor = if copies {
            2
        } else {
            u16::from(info.sections.iter().any(|s| s.tag == "POSE"))
        };
        assert_eq!(info.version.minor, minor, "{file}: minor version");
        let stored = want["basis"] == "stored";
        let dec = match Decoder::new(&bytes) {
            Ok(d) => d,
            Err(Error::Unsupported(msg)) if !stored && !cfg!(feature = "solver") => {
                assert!(msg.contains("solver"), "{file}: {msg}");
                continue;
            }
            Err(e) => panic!("{file}: {e}"),
        };
        let frames: Vec<Vec<f32>> = dec.frames().collect();
        let expect = v["frames"].as_array().unwrap();
        assert_eq!(frames.len(), expect.len(), "{file}");
        for (f, (got, exp)) in frames.iter().zip(expect).enumerate() {
            if stored {
                assert_eq!(
                    crc32(got),
                    v["frame_crc32"][f].as_str().unwrap(),
                    "{file}: frame {f} is not bit-exact"
                );
            }
            // Conformance tolerance (spec §6): 1e-6 of the diagonal for implicit bases.
            let tol = 1e-6 * info.diagonal.max(1.0);
            for (i, (a, b)) in got.iter().zip(exp.as_array().unwrap()).enumerate() {
                let b = b.as_f64().unwrap() as f32;
                assert!(
                    ((a - b).abs() as f64) <= tol,
                    "{file}: frame {f} value {i}: {a} vs {b}"
                );
            }
        }
        assert_eq!(
            format!("{:?}", info.interpolation).to_lowercase(),
            v["interpolation"].as_str().unwrap(),
            "{file}"
        );
        // Sampling between keys (and beyond both ends) with the file's interpolation.
        let mut out = vec![0.0f32; 3 * dec.vertex_count()];
        let samples = v["sample_crc32"].as_array().unwrap();
        assert_eq!(samples.is_empty(), dec.frame_count() < 2, "{file}");
        for s in samples {
            let t = s["t"].as_f64().unwrap();
            dec.sample(t, &mut out).unwrap();
            if stored {
                assert_eq!(crc32(&out), s["crc32"].as_str().unwrap(), "{file}: t = {t}");
            }
            if info.interpolation == fxz::format::Interpolation::Step {
                // Step: the sample is exactly the key at or before t.
                let k = (0..dec.frame_count())
                    .rev()
                    .find(|&k| dec.time(k) <= t)
                    .unwrap_or(0);
                assert_eq!(out, frames[k], "{file}: t = {t} is not key {k}");
            }
        }
    }
    // The vectors cover what spec/vectors/README.md lists.
    let all = list.as_array().unwrap();
    let has = |p: &dyn Fn(&serde_json::Value) -> bool| all.iter().any(p);
    assert!(has(
        &|v| v["info"]["vertices"].as_u64() > v["info"]["welded"].as_u64()
    ));
    assert!(has(&|v| v["interpolation"] == "step"));
    assert!(has(&|v| v["info"]["frames"] == 0));
    assert!(has(&|v| v["info"]["default_weights"]
        .as_array()
        .is_some_and(|w| !w.is_empty())));
}

#[test]
fn invalid_vectors_fail_with_their_error() {
    let list = json("invalid.json");
    let mut kinds = std::collections::BTreeSet::new();
    for v in list.as_array().unwrap() {
        let file = v["file"].as_str().unwrap();
        let bytes = std::fs::read(dir().join(file)).unwrap();
        let want = v["error"].as_str().unwrap();
        let kind = v["kind"].as_str().unwrap();
        kinds.insert(kind.to_string());
        // The basis rules (spec §5) need the rebuild to see them; a decoder without the
        // solver refuses those files as needing it.
        let needs_solver = kind == "undefined_basis" && !cfg!(feature = "solver");
        match Decoder::new(&bytes) {
            Ok(_) => panic!("{file}: decoded, expected a {kind} error containing '{want}'"),
            Err(Error::Unsupported(_)) if needs_solver => {}
            Err(e) => {
                assert_eq!(
                    e.format_kind().map(|k| k.name()),
                    Some(kind),
                    "{file}: '{e}' is not a {kind} error"
                );
                assert!(
                    e.to_string().contains(want),
                    "{file}: '{e}' does not contain '{want}'"
                );
            }
        }
        if kind != "undefined_basis" {
            assert!(
                fxz::decode::read_info(&bytes, &fxz::Limits::default()).is_err(),
                "{file}: info accepted it"
            );
        }
    }
    // One vector at least for every kind of error the spec defines.
    for k in fxz::format::FormatErrorKind::ALL {
        assert!(kinds.contains(k.name()), "no invalid vector of kind {k}");
    }
}

#[test]
fn unknown_optional_section_is_skipped() {
    let a = std::fs::read(dir().join("expr_implicit_residual.fxz")).unwrap();
    let b = std::fs::read(dir().join("unknown_optional.fxz")).unwrap();
    let ia = fxz::decode::read_info(&a, &fxz::Limits::default()).unwrap();
    let ib = fxz::decode::read_info(&b, &fxz::Limits::default()).unwrap();
    assert_eq!(ib.sections.len(), ia.sections.len() + 1);
    if cfg!(feature = "solver") {
        let fa: Vec<Vec<f32>> = Decoder::new(&a).unwrap().frames().collect();
        let fb: Vec<Vec<f32>> = Decoder::new(&b).unwrap().frames().collect();
        assert_eq!(fa, fb);
    }
}
