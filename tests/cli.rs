//! The `fxz` binary on bad input: one clear error line, a non-zero exit code, no panic, no
//! output file. And the README's main command on the embedded default.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fxz"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fxz-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn synth_glb(nan: bool, targets: bool) -> Vec<u8> {
    let mut a = fxz::synth::mini(false);
    if nan {
        a.rest[7][1] = f64::NAN;
    }
    if !targets {
        if let fxz::io::Content::Targets { names, deltas, .. } = &mut a.content {
            names.clear();
            deltas.clear();
        }
    }
    fxz::io::glb::from_animation(&a).unwrap()
}

/// Runs `fxz encode IN OUT ARGS…`, which must succeed.
/// `fxz verify FILE --against SOURCE --max-error BUDGET --json`, which must succeed: its
/// report.
fn verify_json(file: &Path, source: &Path, budget: &str) -> serde_json::Value {
    let r = bin()
        .arg("verify")
        .arg(file)
        .arg("--against")
        .arg(source)
        .args(["--max-error", budget, "--json"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    serde_json::from_slice(&r.stdout).unwrap()
}

fn encode_ok(input: &Path, out: &Path, args: &[&str]) {
    let r = bin()
        .arg("encode")
        .arg(input)
        .arg(out)
        .args(args)
        .output()
        .unwrap();
    assert!(
        r.status.success(),
        "{}: {}",
        input.display(),
        String::from_utf8_lossy(&r.stderr)
    );
}

/// Runs `fxz encode IN OUT` and checks the failure contract for a bad input file (exit 1).
fn expect_failure(input: &Path, extra: &[&str], phrase: &str) {
    expect_exit(input, extra, phrase, 1)
}

/// The failure contract: exit `code` (1 bad input, 2 usage), one error line naming `phrase`,
/// no output file.
fn expect_exit(input: &Path, extra: &[&str], phrase: &str, code: i32) {
    let out = tmp("out.fxz");
    let _ = std::fs::remove_file(&out);
    let r = bin()
        .arg("encode")
        .arg(input)
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{}: succeeded", input.display());
    assert_eq!(
        r.status.code(),
        Some(code),
        "{}: exit code {:?} (a panic gives 101)",
        input.display(),
        r.status.code()
    );
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {stderr}");
    assert!(
        lines[0].contains(phrase),
        "'{}' does not mention '{phrase}'",
        lines[0]
    );
    assert!(!out.exists(), "an output file was left behind");
}

#[test]
fn truncated_glb() {
    let p = tmp("truncated.glb");
    std::fs::write(&p, &synth_glb(false, true)[..100]).unwrap();
    expect_failure(&p, &[], "truncated GLB");
    std::fs::write(&p, &synth_glb(false, true)[..15]).unwrap();
    expect_failure(&p, &[], "truncated GLB");
}

#[test]
fn glb_json_lies_about_buffer_sizes() {
    let glb = synth_glb(false, true);
    let jlen = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + jlen]).unwrap();
    json["bufferViews"][0]["byteLength"] = serde_json::json!(1_000_000_000u64);
    let mut js = json.to_string().into_bytes();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let bin_chunk = &glb[20 + jlen..];
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + js.len() + bin_chunk.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F534Au32.to_le_bytes());
    out.extend_from_slice(&js);
    out.extend_from_slice(bin_chunk);
    let p = tmp("lying.glb");
    std::fs::write(&p, &out).unwrap();
    expect_failure(&p, &[], "bufferView 0");
}

#[test]
fn nan_position() {
    let p = tmp("nan.glb");
    std::fs::write(&p, synth_glb(true, true)).unwrap();
    expect_failure(&p, &[], "vertex 7");
}

#[test]
fn mesh_without_morph_targets() {
    let p = tmp("static.glb");
    std::fs::write(&p, synth_glb(false, false)).unwrap();
    expect_failure(&p, &[], "no mesh has morph targets");
}

#[test]
fn pc2_vertex_count_differs_from_mesh() {
    let a = fxz::synth::mini(true);
    let obj = tmp("cache_ref.obj");
    std::fs::write(
        &obj,
        fxz::io::obj::write(&a.rest[..a.rest.len() - 1], &a.triangles[..10]),
    )
    .unwrap();
    let fxz::io::Content::Frames { frames, .. } = &a.content else {
        unreachable!()
    };
    let pc2 = tmp("cache.pc2");
    std::fs::write(&pc2, fxz::io::pc2::write(frames)).unwrap();
    expect_failure(&pc2, &[], "vertices but the rest mesh");
}

#[test]
fn bad_max_error_argument() {
    let p = tmp("ok.glb");
    std::fs::write(&p, synth_glb(false, true)).unwrap();
    expect_exit(&p, &["--max-error", "lots"], "--max-error", 2);
    // A number that is no bound is named as such, not as something that is not a number.
    for zero in ["--max-error=0", "--max-error=0%", "--max-error=-1"] {
        expect_exit(&p, &[zero], "must be positive", 2);
    }
}

#[test]
fn never_overwrites_the_input() {
    let p = tmp("self.glb");
    std::fs::write(&p, synth_glb(false, true)).unwrap();
    let before = std::fs::read(&p).unwrap();
    let r = bin().arg("encode").arg(&p).arg(&p).output().unwrap();
    assert!(!r.status.success());
    assert_eq!(std::fs::read(&p).unwrap(), before);
}

#[test]
fn readme_main_command_on_the_embedded_default() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let input = root.join("corpora/synth_face.glb");
    // The committed file is what `fxz synth` generates.
    let regen = tmp("synth_face.glb");
    let r = bin().arg("synth").arg(&regen).output().unwrap();
    assert!(r.status.success());
    assert_eq!(
        std::fs::read(&regen).unwrap(),
        std::fs::read(&input).unwrap(),
        "corpora/synth_face.glb is stale: run `fxz synth corpora/synth_face.glb`"
    );
    let out = tmp("synth.fxz");
    let r = bin()
        .args(["encode"])
        .arg(&input)
        .arg(&out)
        .args(["--max-error", "0.1%", "--json"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let max_rel = rep["error"]["max_rel"].as_f64().unwrap();
    assert!(
        max_rel <= 1e-3,
        "max error {max_rel} of the diagonal exceeds 0.1 %"
    );
    // verify measures the same error independently of encode's report.
    let v = verify_json(&out, &input, "0.1%");
    assert_eq!(v["error"]["max"], rep["error"]["max"]);
    // decode writes a glb that fxz's own reader loads with the same frames.
    let glb = tmp("decoded.glb");
    let r = bin().arg("decode").arg(&out).arg(&glb).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let back = fxz::io::read(&glb, None).unwrap();
    let dec = fxz::Decoder::new(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(back.frame_count(), dec.frame_count());
    // File order on both sides (seam copies included), lengths checked: a zip over
    // welded-order values would silently drop the copies and misalign the rest.
    assert_eq!(back.vertex_count(), dec.vertex_count());
    assert!(
        dec.vertex_count() > dec.info().welded_count,
        "the test needs seam copies"
    );
    let mut want = vec![0.0f32; 3 * dec.vertex_count()];
    for f in 0..dec.frame_count() {
        dec.decode_frame(f, &mut want).unwrap();
        let got = back.frame_positions(f);
        assert_eq!(got.len(), want.len());
        let worst = want
            .iter()
            .zip(&got)
            .map(|(a, b)| (f64::from(*a) - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "frame {f}: decoded glb differs by {worst}");
    }
}

#[test]
fn render_writes_a_png_of_the_expected_size() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fxz_file = tmp("render.fxz");
    encode_ok(
        &root.join("corpora/synth_face.glb"),
        &fxz_file,
        &["--max-error", "0.5%"],
    );
    let png_path = tmp("render.png");
    let r = bin()
        .arg("render")
        .arg(&fxz_file)
        .args(["--frame", "10", "--width", "64", "--heatmap", "--against"])
        .arg(root.join("corpora/synth_face.glb"))
        .arg(&png_path)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let b = std::fs::read(&png_path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        u32::from_be_bytes([b[16], b[17], b[18], b[19]]),
        64,
        "IHDR width"
    );
}

#[test]
fn muscle_preset_writes_six_expressions_and_blend_writes_a_one_target_fxz() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let glb = tmp("six.glb");
    let r = bin()
        .args(["muscle", "builtin:six", "--mesh"])
        .arg(root.join("corpora/synth_face.glb"))
        .arg("--landmarks")
        .arg(root.join("corpora/landmarks/synth_face_mpeg4.json"))
        .args(["--expression", "all"])
        .arg(&glb)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let a = fxz::io::read(&glb, None).unwrap();
    let fxz::io::Content::Targets { names, deltas, .. } = &a.content else {
        panic!("targets expected")
    };
    assert_eq!(
        names,
        &[
            "anger",
            "disgust",
            "fear",
            "happiness",
            "sadness",
            "surprise"
        ]
    );
    assert!(deltas.iter().all(|d| d.iter().any(|v| v[1].abs() > 1e-3)));
    // An unknown expression: one error line naming the choices, no output.
    let bad = tmp("bad.glb");
    let r = bin()
        .args(["muscle", "builtin:six", "--mesh"])
        .arg(root.join("corpora/synth_face.glb"))
        .arg("--landmarks")
        .arg(root.join("corpora/landmarks/synth_face_mpeg4.json"))
        .args(["--expression", "joy"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!r.status.success() && !bad.exists());
    assert!(String::from_utf8_lossy(&r.stderr).contains("happiness"));

    // blend OUT.fxz: a one-target file that decodes.
    let src = tmp("blend_src.fxz");
    encode_ok(
        &root.join("corpora/synth_face.glb"),
        &src,
        &["--max-error", "0.1%"],
    );
    let out = tmp("blend.fxz");
    let r = bin()
        .arg("blend")
        .arg(&src)
        .args(["--weights", "jawOpen=0.5,smile_L=1"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let d = fxz::Decoder::new(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(d.target_count(), 1);
}

fn glb_json(b: &[u8]) -> serde_json::Value {
    let l = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
    serde_json::from_slice(&b[20..20 + l]).unwrap()
}

#[test]
fn decode_with_template_keeps_the_asset_and_carries_the_decoded_targets() {
    // facecap.glb: meshopt-compressed, quantised positions scaled by the node transform,
    // four meshes, four animations. The decoded targets must go back into that asset.
    let Some(shared) = common::shared() else {
        return;
    };
    let orig = shared.join("corpora/facecap/facecap.glb");
    let fxz_file = tmp("template.fxz");
    encode_ok(
        &orig,
        &fxz_file,
        &["--max-error", "0.1%", "--control-points", "64"],
    );
    let out = tmp("template.glb");
    let r = bin()
        .arg("decode")
        .arg(&fxz_file)
        .arg(&out)
        .arg("--template")
        .arg(&orig)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (a, b) = (
        glb_json(&std::fs::read(&orig).unwrap()),
        glb_json(&std::fs::read(&out).unwrap()),
    );
    for key in [
        "meshes",
        "nodes",
        "materials",
        "textures",
        "images",
        "skins",
        "animations",
        "scenes",
        "extensionsRequired",
        "extensionsUsed",
    ] {
        assert_eq!(
            a[key].as_array().map(Vec::len),
            b[key].as_array().map(Vec::len),
            "{key} changed"
        );
    }
    assert_eq!(a["animations"], b["animations"], "animations must be kept");
    // Read back: the template's rest pose, and the decoder's targets.
    let back = fxz::io::read(&out, None).unwrap();
    let src = fxz::io::read(&orig, None).unwrap();
    assert_eq!(
        back.rest, src.rest,
        "rest positions must stay the template's"
    );
    let dec = fxz::Decoder::new(&std::fs::read(&fxz_file).unwrap()).unwrap();
    let fxz::io::Content::Targets { deltas, .. } = &back.content else {
        panic!("targets expected")
    };
    let rest_w = dec.welded_rest();
    let mut shape = vec![0.0f32; dec.vertex_count() * 3];
    let diag = src.diagonal();
    let mut worst = 0.0f64;
    for (j, d) in deltas.iter().enumerate() {
        dec.target_shape(j, &mut shape).unwrap();
        for (i, got) in d.iter().enumerate() {
            let w = dec.file_model().map[i] as usize;
            for k in 0..3 {
                let want = f64::from(shape[3 * i + k]) - rest_w[3 * w + k];
                worst = worst.max((f64::from(got[k]) - want).abs());
            }
        }
    }
    assert!(
        worst < 1e-6 * diag,
        "template targets differ from the decoder's by {worst}"
    );
    // And the whole animation against the original, through `fxz compare`.
    let r = bin()
        .arg("compare")
        .arg(&orig)
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    assert!(r.status.success());
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let max_rel = j["error"]["max_rel"].as_f64().unwrap();
    assert!(
        max_rel > 0.0 && max_rel <= 1.2e-3,
        "template glb max error {max_rel} of the diagonal"
    );
    assert_eq!(j["unmatched_within_radius"], 0);
    // A template that is another asset is refused with one line and no output.
    let wrong = tmp("wrong.glb");
    let r = bin()
        .arg("decode")
        .arg(&fxz_file)
        .arg(&wrong)
        .arg("--template")
        .arg(shared.join("corpora/threejs/Horse.glb"))
        .output()
        .unwrap();
    assert!(!r.status.success() && !wrong.exists());
    assert!(String::from_utf8_lossy(&r.stderr).contains("vertices"));
}

#[test]
fn frames_without_residual_decode_to_basis_targets_driven_by_the_parameters() {
    let Some(shared) = common::shared() else {
        return;
    };
    let pc2 = shared.join("corpora/md2/sydney_frames.pc2");
    let f = tmp("basis_targets.fxz");
    encode_ok(&pc2, &f, &["--control-points", "32", "--max-error", "none"]);
    let glb = tmp("basis_targets.glb");
    let r = bin().arg("decode").arg(&f).arg(&glb).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let dec = fxz::Decoder::new(&std::fs::read(&f).unwrap()).unwrap();
    assert!(dec.file_model().residual.is_none());
    let back = fxz::io::read(&glb, None).unwrap();
    let fxz::io::Content::Targets { deltas, times, .. } = &back.content else {
        panic!("targets expected")
    };
    assert_eq!(deltas.len(), 3 * 32, "3·m basis targets");
    assert_eq!(times.len(), dec.frame_count());
    // Every frame of the glb is the decoder's frame.
    let diag = dec.file_model().diagonal;
    let mut pos = vec![0.0f32; dec.vertex_count() * 3];
    let mut worst = 0.0f64;
    for fr in 0..dec.frame_count() {
        dec.decode_frame(fr, &mut pos).unwrap();
        let got = back.frame_positions(fr);
        // The glb keeps the file's vertex order.
        for (g, p) in got.iter().zip(&pos) {
            worst = worst.max((g - f64::from(*p)).abs());
        }
    }
    assert!(worst < 1e-5 * diag, "glb frames differ by {worst}");
}

#[test]
fn the_default_is_error_bounded_and_none_is_the_papers_representation() {
    let input = tmp("default_in.glb");
    std::fs::write(&input, synth_glb(false, true)).unwrap();
    let out = tmp("default.fxz");
    let r = bin()
        .arg("encode")
        .arg(&input)
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let max_rel = rep["error"]["max_rel"].as_f64().unwrap();
    assert!(max_rel <= 0.0005, "default max error {max_rel} over 0.05 %");
    let paper = tmp("paper.fxz");
    let r = bin()
        .arg("encode")
        .arg(&input)
        .arg(&paper)
        .args(["--max-error", "none"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let dec = fxz::Decoder::new(&std::fs::read(&paper).unwrap()).unwrap();
    assert!(
        dec.file_model().residual.is_none(),
        "none writes no residual"
    );
}

#[test]
fn long_frames_with_residual_decode_without_an_f_by_f_matrix_and_within_max_output() {
    // A 1,500-frame cache of the small synthetic surface, encoded with a residual.
    let base = fxz::synth::mini(true);
    let fxz::io::Content::Frames { frames, .. } = &base.content else {
        unreachable!()
    };
    let f = 1500;
    let long: Vec<Vec<[f32; 3]>> = (0..f)
        .map(|i| {
            let s = (i as f32 * 0.01).sin();
            frames[i % frames.len()]
                .iter()
                .map(|p| [p[0] + 0.01 * s, p[1], p[2] - 0.005 * s * p[0]])
                .collect()
        })
        .collect();
    let n = base.vertex_count();
    let a = fxz::io::Animation {
        content: fxz::io::Content::Frames {
            times: (0..f).map(|i| i as f64 / 30.0).collect(),
            frames: long,
        },
        ..base
    };
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-4),
        control_points: Some(4),
        ..Default::default()
    };
    let (bytes, _) = fxz::encode::encode(&a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    assert!(
        dec.file_model().residual.is_some(),
        "the test needs a residual"
    );
    let fxz_path = tmp("long.fxz");
    std::fs::write(&fxz_path, &bytes).unwrap();
    let glb = tmp("long.glb");
    let r = bin()
        .arg("decode")
        .arg(&fxz_path)
        .arg(&glb)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let len = std::fs::metadata(&glb).unwrap().len() as usize;
    // One target per frame (positions and normals, two accessors of JSON each): linear in
    // F; the dense one-hot matrix alone would add 4·F² = 9 MB.
    assert!(
        len < (30 * n + 1000) * f,
        "{len} bytes for {f} frames of {n} vertices"
    );
    let back = fxz::io::read(&glb, None).unwrap();
    assert_eq!(back.frame_count(), f);
    let pc2 = tmp("long.pc2");
    let r = bin()
        .arg("decode")
        .arg(&fxz_path)
        .arg(&pc2)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let cache = fxz::io::read(&pc2, None).unwrap_or_else(|_| {
        let obj = tmp("long.obj");
        std::fs::write(&obj, fxz::io::obj::write(&back.rest, &back.triangles)).unwrap();
        fxz::io::read(&pc2, Some(&obj)).unwrap()
    });
    let mut worst = 0.0f64;
    for fr in [0, 1, 777, f - 1] {
        for (x, y) in back
            .frame_positions(fr)
            .iter()
            .zip(cache.frame_positions(fr))
        {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-5, "glb and pc2 frames differ by {worst}");
    // --max-output is checked from the counts before anything is written.
    let small = tmp("small.pc2");
    let r = bin()
        .arg("decode")
        .arg(&fxz_path)
        .arg(&small)
        .args(["--max-output", "100K"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("--max-output"), "{e}");
    assert!(!small.exists());
}

#[test]
fn stdin_stdout_quiet_report_and_exit_codes() {
    use std::io::Write;
    use std::process::Stdio;
    let glb = synth_glb(false, true);
    // encode - -: the glb from stdin, the .fxz on stdout, the summary on stderr.
    let mut child = bin()
        .args(["encode", "-", "-", "--max-error", "0.1%"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&glb).unwrap();
    let r = child.wait_with_output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let dec = fxz::Decoder::new(&r.stdout).expect("stdout is the .fxz");
    assert!(dec.target_count() > 0);
    assert!(String::from_utf8_lossy(&r.stderr).contains("wrote"));
    let f = tmp("stdio.fxz");
    std::fs::write(&f, &r.stdout).unwrap();
    // --quiet: nothing on stdout; --report: the JSON with its schema and generator.
    let report = tmp("stdio_report.json");
    let r = bin()
        .args(["info", "--quiet", "--report"])
        .arg(&report)
        .arg(&f)
        .output()
        .unwrap();
    assert!(r.status.success());
    assert!(
        r.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&r.stdout)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(j["schema"], "fxz-report/1");
    assert_eq!(j["command"], "info");
    assert!(j["generator"].as_str().unwrap().starts_with("fxz "));
    assert_eq!(j["targets"].as_u64(), Some(dec.target_count() as u64));
    // Exit codes: 3 when verify's bound is exceeded, 2 for bad arguments, 1 for a bad file.
    let orig = tmp("stdio.glb");
    std::fs::write(&orig, &glb).unwrap();
    let code = |args: &[&str], extra: &[&Path]| {
        bin().args(args).args(extra).output().unwrap().status.code()
    };
    assert_eq!(
        code(
            &["verify", "--max-error", "1e-12"],
            &[&f, Path::new("--against"), &orig]
        ),
        Some(3)
    );
    assert_eq!(
        code(
            &["verify", "--max-error", "1%"],
            &[&f, Path::new("--against"), &orig]
        ),
        Some(0)
    );
    assert_eq!(
        code(
            &["encode", "--control-points", "0"],
            &[&orig, &tmp("x.fxz")]
        ),
        Some(2)
    );
    assert_eq!(
        code(&["encode", "--no-such-flag"], &[&orig, &tmp("x.fxz")]),
        Some(2)
    );
    assert_eq!(code(&["info"], &[&tmp("does_not_exist.fxz")]), Some(1));
    // decode - -: a .fxz from stdin, a glb on stdout.
    let mut child = bin()
        .args(["decode", "-", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(&std::fs::read(&f).unwrap())
        .unwrap();
    let r = child.wait_with_output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(r.stdout.starts_with(b"glTF"));
}

#[test]
fn batch_encodes_every_file_and_reports_failures_without_stopping() {
    let d = std::env::temp_dir().join(format!("fxz-batch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let inputs = d.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    let glb = synth_glb(false, true);
    std::fs::write(inputs.join("a.glb"), &glb).unwrap();
    std::fs::write(inputs.join("b.glb"), &glb).unwrap();
    std::fs::write(inputs.join("broken.glb"), &glb[..300]).unwrap();
    let other = d.join("c.glb");
    std::fs::write(&other, &glb).unwrap();
    let out = d.join("out");
    let report = d.join("report.json");
    let r = bin()
        .arg("encode")
        .arg(&inputs)
        .arg(&other)
        .arg("--out-dir")
        .arg(&out)
        .args(["--max-error", "0.1%", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(r.status.code(), Some(1), "one input is broken: {stderr}");
    assert!(stderr.contains("broken.glb"), "{stderr}");
    assert!(stdout.contains("3 of 4 files encoded"), "{stdout}");
    for name in ["a", "b", "c"] {
        let bytes = std::fs::read(out.join(format!("{name}.fxz"))).unwrap();
        assert!(fxz::Decoder::new(&bytes).is_ok(), "{name}.fxz");
    }
    assert!(!out.join("broken.fxz").exists());
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let files = j["files"].as_array().unwrap();
    assert_eq!(files.len(), 4);
    assert_eq!(files.iter().filter(|f| f["ok"] == true).count(), 3);
    // Two inputs with one name would overwrite each other: refused before any work.
    let r = bin()
        .arg("encode")
        .arg(inputs.join("a.glb"))
        .arg(d.join("in").join("..").join("in").join("a.glb"))
        .arg("--out-dir")
        .arg(d.join("out2"))
        .output()
        .unwrap();
    assert_eq!(
        r.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(!d.join("out2").join("a.fxz").exists());
}

/// The CLI is a thin shell: it reaches neither the solver nor the file model, builds no JSON
/// by hand (reports are `fxz::report` types) and has one function per command.
#[test]
fn the_cli_is_a_thin_shell_over_the_library() {
    let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/bin/fxz.rs"))
        .expect("the CLI's source");
    for banned in [
        "fxz::solve",
        "FileModel",
        "file_model",
        "serde_json::json",
        "basis()",
        "apply_add",
    ] {
        assert!(!src.contains(banned), "src/bin/fxz.rs uses {banned}");
    }
    let commands = [
        "encode", "pack", "decode", "info", "verify", "compare", "analyze", "blend", "muscle",
        "clone", "render", "synth",
    ];
    for c in commands {
        assert!(
            src.contains(&format!("fn {c}_command(")),
            "no function for `fxz {c}`"
        );
    }
    // No command function is a second `run`: each stays well under the old 833 lines.
    let longest = src
        .split("\nfn ")
        .map(|f| f.lines().take_while(|l| *l != "}").count())
        .max()
        .unwrap_or(0);
    assert!(longest < 150, "a CLI function of {longest} lines");
}

/// `fxz encode --reorder` writes a smaller file than the source's order costs, and `fxz
/// verify` measures it by matching vertices (`"reordered": true`), within the budget; a
/// file that keeps the order is measured vertex by vertex (`false`).
#[test]
fn verify_matches_the_vertices_of_a_reordered_file() {
    let input = tmp("scrambled.glb");
    std::fs::write(
        &input,
        fxz::io::glb::from_animation(&common::scrambled_face()).unwrap(),
    )
    .unwrap();
    let mut len = Vec::new();
    for (flag, name) in [(None, "kept.fxz"), (Some("--reorder"), "reordered.fxz")] {
        let out = tmp(name);
        let order = tmp("order.json");
        let mut args = vec!["--max-error", "0.2%", "--control-points", "64", "-q"];
        args.extend(flag);
        if flag.is_some() {
            args.extend(["--order-out", order.to_str().unwrap()]);
        }
        encode_ok(&input, &out, &args);
        if flag.is_some() {
            // The order written is the library's own report of the same encode, one source
            // vertex per decoded vertex.
            let v: serde_json::Value =
                serde_json::from_slice(&std::fs::read(&order).unwrap()).unwrap();
            let written: Vec<u32> = serde_json::from_value(v["source_vertex"].clone()).unwrap();
            let a = fxz::io::read(&input, None).unwrap();
            let opts = fxz::encode::EncodeOptions {
                control_points: Some(64),
                max_error: Some(2e-3 * a.diagonal()),
                reorder: true,
                ..Default::default()
            };
            let (_, rep) = fxz::encode::encode(&a, &opts, |_| {}).unwrap();
            assert_eq!(Some(written), rep.source_vertex);
        }
        len.push(std::fs::metadata(&out).unwrap().len());
        let v = verify_json(&out, &input, "0.2%");
        assert_eq!(v["reordered"], flag.is_some(), "{name}");
        assert_eq!(v["ok"], true, "{name}");
    }
    assert!(
        len[1] < len[0],
        "reordered {} bytes, kept {}",
        len[1],
        len[0]
    );
}

/// `fxz encode --reorder --merge-copies`: the decoded mesh has one vertex per welded vertex
/// (`fxz info`), `--order-out` names one source vertex for each, and `fxz verify` measures
/// the file within its budget; without `--reorder` the flag is refused by name.
#[test]
fn merged_copies_are_verified_and_need_reorder() {
    let input = tmp("merge.glb");
    std::fs::write(
        &input,
        fxz::io::glb::from_animation(&common::scrambled_face()).unwrap(),
    )
    .unwrap();
    let out = tmp("merged.fxz");
    let order = tmp("merged-order.json");
    let r = bin()
        .arg("encode")
        .arg(&input)
        .arg(&out)
        .args(["--max-error", "0.2%", "--merge-copies", "-q"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("--reorder"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(!out.exists(), "nothing written for a refused command");
    encode_ok(
        &input,
        &out,
        &[
            "--max-error",
            "0.2%",
            "--control-points",
            "64",
            "--reorder",
            "--merge-copies",
            "--order-out",
            order.to_str().unwrap(),
            "-q",
        ],
    );
    let dec = fxz::Decoder::new(&std::fs::read(&out).unwrap()).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&order).unwrap()).unwrap();
    let written: Vec<u32> = serde_json::from_value(v["source_vertex"].clone()).unwrap();
    assert_eq!(written.len(), dec.vertex_count());
    assert!(dec.vertex_count() < common::scrambled_face().vertex_count());
    let v = verify_json(&out, &input, "0.2%");
    assert_eq!(v["reordered"], true);
    assert_eq!(v["ok"], true);
}
