//! Untrusted input and output safety (issue 12): glTF buffer URIs cannot reach outside the
//! asset's folder, OUT is never a symlink, device or FIFO, non-finite input is refused up front,
//! a hostile template is an error, and GLB's 32-bit lengths are never truncated.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fxz() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fxz"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fxz-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `.gltf` (JSON) of the small synthetic animation with its binary chunk in `dir/bin_name`
/// and the buffer URI set to `uri`; returns the `.gltf` path.
fn gltf_with_uri(dir: &Path, bin_name: &str, uri: &str) -> PathBuf {
    let glb = fxz::io::glb::from_animation(&fxz::synth::mini(false)).unwrap();
    let jl = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + jl]).unwrap();
    let bin = &glb[20 + jl + 8..];
    std::fs::write(dir.join(bin_name), bin).unwrap();
    json["buffers"][0]["uri"] = serde_json::json!(uri);
    let p = dir.join("asset.gltf");
    std::fs::write(&p, json.to_string()).unwrap();
    p
}

fn read_err(p: &Path) -> String {
    match fxz::io::read(p, None) {
        Ok(_) => panic!("{} was read", p.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn buffer_uris_stay_inside_the_assets_folder() {
    let root = scratch("uri");
    let dir = root.join("asset");
    std::fs::create_dir_all(&dir).unwrap();
    // A percent-encoded relative name is read.
    let ok = gltf_with_uri(&dir, "buf data.bin", "buf%20data.bin");
    let a = fxz::io::read(&ok, None).expect("a relative URI inside the folder is read");
    assert_eq!(a.vertex_count(), fxz::synth::mini(false).vertex_count());

    // A secret one level up, reached by every kind of escape.
    std::fs::write(root.join("secret.bin"), vec![7u8; 4096]).unwrap();
    let secret = root.join("secret.bin").display().to_string();
    for uri in [
        "../secret.bin".to_string(),
        "%2E%2E/secret.bin".to_string(),
        "sub/../../secret.bin".to_string(),
        secret.clone(),
        format!("file://{secret}"),
        "/etc/passwd".to_string(),
        "/dev/zero".to_string(),
        "/proc/self/environ".to_string(),
        "..\\secret.bin".to_string(),
        "bad%zzescape".to_string(),
    ] {
        let p = gltf_with_uri(&dir, "buf.bin", &uri);
        let e = read_err(&p);
        assert!(e.contains("buffer 0"), "{uri}: {e}");
    }
    // A symlink inside the folder that points outside it.
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(root.join("secret.bin"), dir.join("link.bin")).unwrap();
        let p = gltf_with_uri(&dir, "buf.bin", "link.bin");
        assert!(read_err(&p).contains("outside"), "a symlink out is refused");
        // A FIFO would block a reader forever: it is not a regular file.
        let fifo = dir.join("fifo.bin");
        let st = Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(st.success());
        let p = gltf_with_uri(&dir, "buf.bin", "fifo.bin");
        assert!(read_err(&p).contains("regular file"));
        // A folder is not a buffer either.
        std::fs::create_dir_all(dir.join("d")).unwrap();
        let p = gltf_with_uri(&dir, "buf.bin", "d");
        assert!(read_err(&p).contains("regular file"));
    }
    // Only byteLength bytes are read: a longer file is cut at the declared length (the
    // reader then sees exactly the buffer glTF describes).
    let mut big = std::fs::read(dir.join("buf data.bin")).unwrap();
    let want = big.len();
    big.extend(vec![0u8; 1 << 20]);
    std::fs::write(dir.join("long.bin"), &big).unwrap();
    let p = gltf_with_uri(&dir, "buf.bin", "long.bin");
    assert!(
        fxz::io::read(&p, None).is_ok(),
        "{want} declared bytes are read"
    );
    // A byteLength beyond the limit is refused before reading.
    let mut json: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    json["buffers"][0]["byteLength"] = serde_json::json!(1u64 << 40);
    std::fs::write(&p, json.to_string()).unwrap();
    assert!(read_err(&p).contains("limit"));
    // A data: URI must be base64.
    json["buffers"][0]["byteLength"] = serde_json::json!(4);
    json["buffers"][0]["uri"] = serde_json::json!("data:application/octet-stream,AAAA");
    std::fs::write(&p, json.to_string()).unwrap();
    assert!(read_err(&p).contains("base64"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn output_is_never_a_symlink_device_or_fifo() {
    let dir = scratch("out");
    let input = dir.join("in.glb");
    std::fs::write(
        &input,
        fxz::io::glb::from_animation(&fxz::synth::mini(false)).unwrap(),
    )
    .unwrap();
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, b"keep me").unwrap();
    #[cfg(unix)]
    {
        let link = dir.join("out.fxz");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let o = fxz()
            .args(["encode"])
            .arg(&input)
            .arg(&link)
            .output()
            .unwrap();
        assert!(!o.status.success(), "a symlinked OUT is refused");
        assert!(String::from_utf8_lossy(&o.stderr).contains("not a regular file"));
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
        let fifo = dir.join("fifo.fxz");
        assert!(
            Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .unwrap()
                .success()
        );
        let o = fxz()
            .args(["encode"])
            .arg(&input)
            .arg(&fifo)
            .output()
            .unwrap();
        assert!(!o.status.success(), "a FIFO OUT is refused");
        let meta = std::fs::symlink_metadata(&fifo).unwrap();
        assert!(!meta.file_type().is_file(), "the FIFO is still a FIFO");
        let o = fxz()
            .args(["encode"])
            .arg(&input)
            .arg("/dev/null")
            .output()
            .unwrap();
        assert!(!o.status.success(), "a device OUT is refused");
        assert!(!std::fs::symlink_metadata("/dev/null").unwrap().is_file());
    }
    // A regular OUT is replaced, and no temporary file is left beside it.
    let out = dir.join("plain.fxz");
    std::fs::write(&out, b"old").unwrap();
    let o = fxz()
        .args(["encode"])
        .arg(&input)
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&out).unwrap().starts_with(b"\x89FXZ"));
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn non_finite_input_is_refused_up_front() {
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-3),
        control_points: Some(8),
        ..Default::default()
    };
    for bad in [f32::INFINITY, f32::NAN, f32::NEG_INFINITY] {
        let mut a = fxz::synth::mini(false);
        let fxz::io::Content::Targets { weights, .. } = &mut a.content else {
            unreachable!()
        };
        weights[1][0] = bad;
        let e = fxz::encode::encode(&a, &opts, |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("key 1, target 0"), "{bad}: {e}");
    }
    let mut a = fxz::synth::mini(false);
    if let fxz::io::Content::Targets { deltas, .. } = &mut a.content {
        deltas[0][3][1] = f32::NAN;
    }
    let e = fxz::encode::encode(&a, &opts, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("vertex 3"), "{e}");
    let mut a = fxz::synth::mini(false);
    if let fxz::io::Content::Targets { times, .. } = &mut a.content {
        times[1] = f64::INFINITY;
    }
    let e = fxz::encode::encode(&a, &opts, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("key time 1"), "{e}");
    let mut a = fxz::synth::mini(true);
    a.rest[2][0] = f64::NAN;
    let e = fxz::encode::encode(&a, &opts, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("vertex 2"), "{e}");
}

#[test]
fn templates_with_non_object_targets_are_errors() {
    let a = fxz::synth::mini(false);
    let fxz::io::Content::Targets { deltas, .. } = &a.content else {
        unreachable!()
    };
    let glb = fxz::io::glb::from_animation(&a).unwrap();
    let l = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let json: serde_json::Value = serde_json::from_slice(&glb[20..20 + l]).unwrap();
    let bin = &glb[20 + l + 8..];
    let opts = fxz::io::gltf::Options::default();
    let mut j = json.clone();
    j["buffers"][0] = serde_json::json!(5);
    let bad = fxz::io::glb::container(&j, bin).unwrap();
    assert!(fxz::io::gltf::replace_targets(&bad, "t.glb", &opts, deltas).is_err());
    // A target that is a number: the reader finds its POSITION missing or the rewriter
    // refuses it; either way an error, never a panic.
    let mut j = json.clone();
    j["meshes"][0]["primitives"][0]["targets"][0] = serde_json::json!(3);
    let bad = fxz::io::glb::container(&j, bin).unwrap();
    assert!(fxz::io::gltf::replace_targets(&bad, "t.glb", &opts, deltas).is_err());
}

#[test]
fn glb_lengths_beyond_32_bits_are_refused() {
    assert!(fxz::io::glb::glb_fits(u64::from(u32::MAX)).is_ok());
    let e = fxz::io::glb::glb_fits(u64::from(u32::MAX) + 1).unwrap_err();
    assert!(matches!(e, fxz::Error::LimitExceeded { .. }), "{e}");
}

/// The small synthetic animation as glTF JSON and its binary chunk, to be edited.
fn mini_parts() -> (serde_json::Value, Vec<u8>) {
    let glb = fxz::io::glb::from_animation(&fxz::synth::mini(false)).unwrap();
    let jl = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let json: serde_json::Value = serde_json::from_slice(&glb[20..20 + jl]).unwrap();
    (json, glb[20 + jl + 8..].to_vec())
}

fn parse_parts(
    json: &serde_json::Value,
    bin: &[u8],
    opts: &fxz::io::gltf::Options,
) -> fxz::Result<fxz::io::Animation> {
    let mut j = json.clone();
    j["buffers"][0]["byteLength"] = serde_json::json!(bin.len());
    let glb = fxz::io::glb::container(&j, bin).unwrap();
    fxz::io::gltf::parse(&glb, None, "hostile.glb", opts)
}

/// Appends `floats` to the binary chunk as a new view and a new float accessor of `ty`.
fn add_accessor(
    json: &mut serde_json::Value,
    bin: &mut Vec<u8>,
    floats: &[f32],
    ty: &str,
    width: usize,
) -> usize {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let off = bin.len();
    for f in floats {
        bin.extend_from_slice(&f.to_le_bytes());
    }
    let views = json["bufferViews"].as_array_mut().unwrap();
    views.push(serde_json::json!({"buffer": 0, "byteOffset": off, "byteLength": 4 * floats.len()}));
    let v = views.len() - 1;
    let acc = json["accessors"].as_array_mut().unwrap();
    acc.push(serde_json::json!({"bufferView": v, "componentType": 5126, "count": floats.len() / width, "type": ty}));
    acc.len() - 1
}

#[test]
fn gltf_accessors_cannot_ask_for_more_than_their_bytes() {
    let (json, bin) = mini_parts();
    let opts = fxz::io::gltf::Options::default();
    assert!(parse_parts(&json, &bin, &opts).is_ok());
    let pos = json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
        .as_u64()
        .unwrap() as usize;
    let view = json["accessors"][pos]["bufferView"].as_u64().unwrap() as usize;
    // byteStride 0 with a billion elements: glTF requires a stride of at least the element.
    let mut j = json.clone();
    j["bufferViews"][view]["byteStride"] = serde_json::json!(0);
    j["accessors"][pos]["count"] = serde_json::json!(1_000_000_000u64);
    let e = parse_parts(&j, &bin, &opts).unwrap_err().to_string();
    assert!(e.contains("byteStride 0 is smaller"), "{e}");
    // A count whose byte size wraps 64 bits, and a billion keys in a small view.
    for count in [u64::MAX / 3 + 2, 1_000_000_000] {
        let mut j = json.clone();
        j["accessors"][pos]["count"] = serde_json::json!(count);
        let e = parse_parts(&j, &bin, &opts).unwrap_err().to_string();
        assert!(e.contains("do not fit in bufferView"), "{count}: {e}");
    }
    // A meshopt view declaring 1 TiB decoded.
    let mut j = json.clone();
    j["extensionsUsed"] = serde_json::json!(["EXT_meshopt_compression"]);
    j["bufferViews"][view]["extensions"] = serde_json::json!({"EXT_meshopt_compression": {
        "buffer": 0, "byteOffset": 0, "byteLength": 16, "byteStride": 8,
        "count": 1u64 << 37, "mode": "ATTRIBUTES"}});
    j["bufferViews"][view]["byteLength"] = serde_json::json!(1u64 << 40);
    let e = parse_parts(&j, &bin, &opts).unwrap_err().to_string();
    assert!(e.contains("meshopt count"), "{e}");
}

/// The smallest budget (bytes) with which `json` reads.
fn least_budget(json: &serde_json::Value, bin: &[u8]) -> u64 {
    let ok = |b: u64| {
        let o = fxz::io::gltf::Options {
            max_memory_bytes: Some(b),
            ..Default::default()
        };
        parse_parts(json, bin, &o).is_ok()
    };
    let (mut lo, mut hi) = (0u64, 1u64 << 30);
    assert!(ok(hi));
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if ok(mid) { hi = mid } else { lo = mid }
    }
    hi
}

#[test]
fn the_gltf_budget_counts_every_use_of_a_shared_accessor() {
    let (json, bin) = mini_parts();
    let n = fxz::synth::mini(false).vertex_count() as u64;
    let base = least_budget(&json, &bin);
    let e = parse_parts(
        &json,
        &bin,
        &fxz::io::gltf::Options {
            max_memory_bytes: Some(base - 1),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("budget"), "{e}");
    // Ten more targets all reading target 0's accessor (and ten more weights per key):
    // each use is charged, so the least budget grows by at least ten decoded copies.
    let mut j = json.clone();
    let t0 = j["meshes"][0]["primitives"][0]["targets"][0].clone();
    let k = j["meshes"][0]["primitives"][0]["targets"]
        .as_array()
        .unwrap()
        .len();
    for _ in 0..10 {
        j["meshes"][0]["primitives"][0]["targets"]
            .as_array_mut()
            .unwrap()
            .push(t0.clone());
    }
    let mut bin2 = bin.clone();
    let sampler = &j["animations"][0]["samplers"][0];
    let (input, output) = (
        sampler["input"].as_u64().unwrap() as usize,
        sampler["output"].as_u64().unwrap() as usize,
    );
    let keys = j["accessors"][input]["count"].as_u64().unwrap() as usize;
    let w = add_accessor(&mut j, &mut bin2, &vec![0.25; keys * (k + 10)], "SCALAR", 1);
    let _ = output;
    j["animations"][0]["samplers"][0]["output"] = serde_json::json!(w);
    let more = least_budget(&j, &bin2);
    assert!(
        more >= base + 10 * n * 3 * 8,
        "base {base}, with ten shared targets {more}"
    );
}

#[test]
fn resampling_bounds_keys_times_weights() {
    let n = 4;
    let k = 500;
    let a = fxz::io::Animation {
        source: "wide".into(),
        rest: vec![[0.0; 3]; n],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        content: fxz::io::Content::Targets {
            names: (0..k).map(|j| format!("t{j}")).collect(),
            deltas: vec![vec![[0.0; 3]; n]; k],
            times: vec![0.0, 1000.0],
            weights: vec![vec![0.0; k]; 2],
            interpolation: fxz::io::Interpolation::Linear,
            clips: Vec::new(),
            default_weights: Vec::new(),
        },
    };
    let mut b = a.clone();
    let e = b.retime(900.0, 1_000_000).unwrap_err().to_string();
    assert!(e.contains("weights, more than"), "{e}");
    let mut c = a.clone();
    assert!(c.retime(30.0, 1_000_000).is_ok());
    assert_eq!(c.frame_count(), 30_001);
}

#[test]
fn step_tracks_keep_their_interpolation_and_verify_checks_between_keys() {
    let (mut json, bin) = mini_parts();
    json["animations"][0]["samplers"][0]["interpolation"] = serde_json::json!("STEP");
    let a = parse_parts(&json, &bin, &Default::default()).unwrap();
    let fxz::io::Content::Targets {
        interpolation,
        times,
        ..
    } = &a.content
    else {
        unreachable!()
    };
    assert_eq!(*interpolation, fxz::io::Interpolation::Step);
    // Halfway between keys a STEP track still shows the earlier key.
    let mid = 0.5 * (times[1] + times[2]);
    assert_eq!(a.positions_at(mid).unwrap(), a.frame_positions(1));
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-3),
        control_points: Some(8),
        ..Default::default()
    };
    let out = fxz::encode::encode(&a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&out.0).unwrap();
    assert_eq!(dec.info().interpolation, fxz::io::Interpolation::Step);
    let diag = a.diagonal();
    let between = fxz::encode::measure_between_keys(&a, &dec, diag)
        .unwrap()
        .unwrap();
    assert!(between.max <= 1e-3 * diag * 1.0001, "{:?}", between);
}

#[test]
fn cubic_spline_tracks_are_resampled_within_tolerance() {
    let (mut json, mut bin) = mini_parts();
    let s = json["animations"][0]["samplers"][0].clone();
    let input = s["input"].as_u64().unwrap() as usize;
    let keys = json["accessors"][input]["count"].as_u64().unwrap() as usize;
    let k = json["meshes"][0]["primitives"][0]["targets"]
        .as_array()
        .unwrap()
        .len();
    let key_times = fxz::io::read_with(
        &{
            let d = scratch("cubic");
            let p = d.join("a.glb");
            std::fs::write(
                &p,
                fxz::io::glb::from_animation(&fxz::synth::mini(false)).unwrap(),
            )
            .unwrap();
            p
        },
        None,
        &Default::default(),
    )
    .unwrap();
    let fxz::io::Content::Targets { times, .. } = &key_times.content else {
        unreachable!()
    };
    let times = times.clone();
    // Values v, in-tangents a, out-tangents b per key and target (glTF's layout).
    let val = |i: usize, j: usize| ((i * 7 + j * 3) % 5) as f32 * 0.2;
    let tan = |i: usize, j: usize| ((i + 2 * j) % 3) as f32 - 1.0;
    let mut out = Vec::new();
    for i in 0..keys {
        for j in 0..k {
            out.push(tan(i, j)); // in-tangent
        }
        for j in 0..k {
            out.push(val(i, j));
        }
        for j in 0..k {
            out.push(-tan(i, j)); // out-tangent
        }
    }
    let acc = add_accessor(&mut json, &mut bin, &out, "SCALAR", 1);
    json["animations"][0]["samplers"][0]["output"] = serde_json::json!(acc);
    json["animations"][0]["samplers"][0]["interpolation"] = serde_json::json!("CUBICSPLINE");
    let a = parse_parts(&json, &bin, &Default::default()).unwrap();
    let fxz::io::Content::Targets {
        times: rt,
        weights: rw,
        interpolation,
        ..
    } = &a.content
    else {
        unreachable!()
    };
    assert_eq!(*interpolation, fxz::io::Interpolation::Linear);
    assert!(rt.len() > keys, "{} keys resampled to {}", keys, rt.len());
    // glTF 2.0 Appendix C, evaluated here independently at many points of every interval,
    // against the resampled track played linearly.
    for i in 0..keys - 1 {
        let (t0, t1) = (times[i], times[i + 1]);
        let dt = t1 - t0;
        for q in 0..=40 {
            let u = q as f64 / 40.0;
            let t = t0 + u * dt;
            let p = rt.partition_point(|&x| x <= t).clamp(1, rt.len() - 1);
            let s = ((t - rt[p - 1]) / (rt[p] - rt[p - 1])).clamp(0.0, 1.0);
            for j in 0..k {
                let (u2, u3) = (u * u, u * u * u);
                let want = (2.0 * u3 - 3.0 * u2 + 1.0) * val(i, j) as f64
                    + (u3 - 2.0 * u2 + u) * dt * -tan(i, j) as f64
                    + (-2.0 * u3 + 3.0 * u2) * val(i + 1, j) as f64
                    + (u3 - u2) * dt * tan(i + 1, j) as f64;
                let got = rw[p - 1][j] as f64 + s * (rw[p][j] as f64 - rw[p - 1][j] as f64);
                assert!(
                    (want - got).abs() <= fxz::io::gltf::CUBIC_TOLERANCE + 1e-6,
                    "interval {i}, u {u}, target {j}: spline {want}, resampled {got}"
                );
            }
        }
    }
}

#[test]
fn gltf_inputs_are_not_silently_changed() {
    let (json, bin) = mini_parts();
    let e = parse_parts(
        &json,
        &bin,
        &fxz::io::gltf::Options {
            animation: Some("nonexistent".into()),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("no animation named or numbered 'nonexistent'"),
        "{e}"
    );
    let ix = json["meshes"][0]["primitives"][0]["indices"]
        .as_u64()
        .unwrap() as usize;
    let mut j = json.clone();
    let c = j["accessors"][ix]["count"].as_u64().unwrap();
    j["accessors"][ix]["count"] = serde_json::json!(c - 1);
    let e = parse_parts(&j, &bin, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a whole number of triangles"), "{e}");
    let mut j = json.clone();
    j["accessors"][ix]["componentType"] = serde_json::json!(5126);
    let e = parse_parts(&j, &bin, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("unsigned-integer SCALARs"), "{e}");
}

#[test]
fn blend_factors_must_be_finite_and_bounded() {
    let a = fxz::synth::mini(false);
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-3),
        control_points: Some(8),
        ..Default::default()
    };
    let (bytes, _) = fxz::encode::encode(&a, &opts, |_| {}).unwrap();
    let dec = fxz::Decoder::new(&bytes).unwrap();
    let k = dec.target_count();
    let m = dec.info().control_points;
    let ok = vec![0.5; k];
    assert!(fxz::blend::blend_parameters(&dec, &ok, None).is_ok());
    for bad in [f64::INFINITY, f64::NAN, 1e308, -1e308] {
        let mut w = ok.clone();
        w[0] = bad;
        let e = fxz::blend::blend_parameters(&dec, &w, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("target 0"), "{bad}: {e}");
        assert!(
            fxz::blend::blend_model(&dec, &w, None, "b").is_err(),
            "{bad}"
        );
    }
    for bad in [1e308, f64::NAN, -1.0] {
        let mut imp = vec![1.0; m];
        imp[m - 1] = bad;
        let e = fxz::blend::blend_parameters(&dec, &ok, Some(&imp))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("control point {}", m - 1)),
            "{bad}: {e}"
        );
    }
}

#[test]
fn bad_inputs_are_named_as_input_problems() {
    let opts = fxz::encode::EncodeOptions {
        max_error: Some(1e-3),
        control_points: Some(8),
        ..Default::default()
    };
    // Weights of 1e12: finite, but no face plays them; the error names the input.
    let mut a = fxz::synth::mini(false);
    if let fxz::io::Content::Targets { weights, .. } = &mut a.content {
        weights[2][1] = 1e12;
    }
    let e = fxz::encode::encode(&a, &opts, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("key 2, target 1"), "{e}");
    // A bound below f32 precision, zero control points.
    let a = fxz::synth::mini(false);
    let tight = fxz::encode::EncodeOptions {
        max_error: Some(1e-14),
        ..opts.clone()
    };
    let e = fxz::encode::encode(&a, &tight, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("below the f32 precision"), "{e}");
    let none = fxz::encode::EncodeOptions {
        control_points: Some(0),
        ..opts.clone()
    };
    let e = fxz::encode::encode(&a, &none, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 1"), "{e}");
    // analyze checks its input as encode does.
    let mut a = fxz::synth::mini(false);
    if let fxz::io::Content::Targets { weights, .. } = &mut a.content {
        weights[0][0] = f32::NAN;
    }
    let Err(e) = fxz::analysis::analyze(&a, &Default::default(), |_| {}) else {
        panic!("analyze accepted a NaN weight")
    };
    let e = e.to_string();
    assert!(e.contains("key 0, target 0"), "{e}");
    // --fps of a denormal, or of a million frames a second.
    for fps in [1e-320, 1e7] {
        let mut a = fxz::synth::mini(false);
        let e = a.retime(fps, 1_000_000).unwrap_err().to_string();
        assert!(e.contains("frames a second"), "{e}");
    }
    let d = scratch("caches");
    // PC2 with a NaN start and an infinite rate, MDD with non-increasing times.
    let base = fxz::synth::mini(true);
    let fxz::io::Content::Frames { frames, .. } = &base.content else {
        unreachable!()
    };
    let obj = d.join("m.obj");
    std::fs::write(&obj, fxz::io::obj::write(&base.rest, &base.triangles)).unwrap();
    for (start, rate) in [
        (f32::NAN, 1.0),
        (0.0, f32::INFINITY),
        (0.0, -1.0),
        (f32::INFINITY, 1.0),
    ] {
        let mut b = fxz::io::pc2::write(frames);
        b[20..24].copy_from_slice(&start.to_le_bytes());
        b[24..28].copy_from_slice(&rate.to_le_bytes());
        let p = d.join("c.pc2");
        std::fs::write(&p, &b).unwrap();
        let e = read_or_encode_error(&p, &obj, &opts);
        assert!(
            e.contains("c.pc2") && e.contains("PC2"),
            "{start} {rate}: {e}"
        );
    }
    let mut b = fxz::io::pc2::write_mdd(frames, 30.0);
    b[12..16].copy_from_slice(&0f32.to_be_bytes());
    let p = d.join("c.mdd");
    std::fs::write(&p, &b).unwrap();
    let e = read_or_encode_error(&p, &obj, &opts);
    assert!(
        e.contains("c.mdd") && e.contains("key times must increase"),
        "{e}"
    );
}

/// The error reading the cache `p` (rest mesh `obj`), or encoding it if it reads.
fn read_or_encode_error(p: &Path, obj: &Path, opts: &fxz::encode::EncodeOptions) -> String {
    match fxz::io::read(p, Some(obj)) {
        Ok(a) => fxz::encode::encode(&a, opts, |_| {})
            .map(|_| ())
            .unwrap_err()
            .to_string(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn static_and_single_frame_caches_encode() {
    let base = fxz::synth::mini(true);
    let fxz::io::Content::Frames { frames, .. } = &base.content else {
        unreachable!()
    };
    let still: Vec<Vec<[f32; 3]>> = base
        .rest
        .iter()
        .map(|p| p.map(|x| x as f32))
        .collect::<Vec<_>>()
        .chunks(base.vertex_count())
        .map(|c| c.to_vec())
        .collect();
    for (what, fr) in [
        ("static", vec![still[0].clone(); 4]),
        ("single frame", vec![frames[1].clone()]),
    ] {
        let a = fxz::io::Animation {
            content: fxz::io::Content::Frames {
                times: (0..fr.len()).map(|i| i as f64).collect(),
                frames: fr,
            },
            ..base.clone()
        };
        for max_error in [Some(1e-3), None] {
            let opts = fxz::encode::EncodeOptions {
                max_error,
                ..Default::default()
            };
            let (bytes, _) = fxz::encode::encode(&a, &opts, |_| {})
                .unwrap_or_else(|e| panic!("{what}, {max_error:?}: {e}"));
            let dec = fxz::Decoder::new(&bytes).unwrap();
            assert_eq!(dec.frame_count(), a.frame_count());
            let err = fxz::encode::measure_decoded(&a, &dec, a.diagonal()).unwrap();
            if let Some(e) = max_error {
                assert!(err.max <= e * 1.0001, "{what}: {}", err.max);
            }
        }
    }
}
