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
