//! Writes `spec/vectors/`: small valid files made by fxz's own encoder (both basis kinds,
//! both modes, with and without residual) with their expected `info` and decoded frames, and
//! invalid files with the error each must produce. Run: `cargo run --example make_vectors`.

use fxz::encode::{EncodeOptions, encode};
use fxz::model::{BasisKind, Mode};
use serde_json::json;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new("spec/vectors");
    std::fs::create_dir_all(dir)?;
    let cases = [
        (
            "expr_implicit_residual",
            false,
            Mode::Expressions,
            BasisKind::Implicit,
            Some(0.002),
        ),
        (
            "expr_stored",
            false,
            Mode::Expressions,
            BasisKind::Stored,
            None,
        ),
        (
            "frames_implicit",
            true,
            Mode::Frames,
            BasisKind::Implicit,
            None,
        ),
        (
            "frames_stored_residual",
            true,
            Mode::Frames,
            BasisKind::Stored,
            Some(0.002),
        ),
    ];
    let mut valid = Vec::new();
    let mut all: Vec<(&str, fxz::io::Animation, EncodeOptions)> = cases
        .into_iter()
        .map(|(name, frames, mode, basis, max_error)| {
            let opts = EncodeOptions {
                control_points: Some(4),
                mode: Some(mode),
                basis,
                max_error,
                ..Default::default()
            };
            (name, fxz::synth::mini(frames), opts)
        })
        .collect();
    all.extend(extra_cases());
    for (name, anim, opts) in all {
        let (bytes, _) = encode(&anim, &opts, |_| {})?;
        // Drop the metadata (it names the encoder version) so vectors stay byte-stable.
        let bytes = strip_meta(&bytes)?;
        std::fs::write(dir.join(format!("{name}.fxz")), &bytes)?;
        let dec = fxz::Decoder::new(&bytes)?;
        let info = dec.info();
        let frames_out: Vec<Vec<f32>> = dec.frames().collect();
        let crcs: Vec<String> = frames_out
            .iter()
            .map(|f| format!("{:08x}", crc32(f)))
            .collect();
        // Halfway between consecutive keys (and before the first, after the last): what
        // `sample(t)` must return with the file's interpolation (spec §6, "Time t").
        let mut samples = Vec::new();
        let f = dec.frame_count();
        if f >= 2 {
            let mut ts = vec![dec.time(0) - 1.0, dec.time(f - 1) + 1.0];
            ts.extend((0..f - 1).map(|i| 0.5 * (dec.time(i) + dec.time(i + 1))));
            let mut out = vec![0.0f32; 3 * dec.vertex_count()];
            for t in ts {
                dec.sample(t, &mut out)?;
                samples.push(json!({"t": t, "crc32": format!("{:08x}", crc32(&out))}));
            }
        }
        valid.push(json!({
            "file": format!("{name}.fxz"),
            "interpolation": format!("{:?}", info.interpolation).to_lowercase(),
            "sample_crc32": samples,
            "bytes": bytes.len(),
            "crc32": format!("{:08x}", crc32fast::hash(&bytes)),
            "info": {
                "mode": format!("{:?}", info.mode).to_lowercase(),
                "basis": format!("{:?}", info.basis_kind).to_lowercase(),
                "vertices": info.vertex_count, "welded": info.welded_count, "triangles": info.triangle_count,
                "control_points": info.control_points, "fixed": info.fixed_count, "targets": info.target_count,
                "frames": info.frame_count, "residual": info.has_residual, "names": info.names,
                "sections": info.sections.iter().map(|s| json!([s.tag, s.stored_len, s.raw_len])).collect::<Vec<_>>(),
            },
            "frame_crc32": crcs,
            "frames": frames_out,
        }));
    }
    std::fs::write(
        dir.join("valid.json"),
        serde_json::to_string_pretty(&valid)?,
    )?;

    // Invalid files, each derived from the first valid vector.
    let base = std::fs::read(dir.join("expr_implicit_residual.fxz"))?;
    let mut invalid = Vec::new();
    let mut put = |name: &str, bytes: Vec<u8>, error: &str| -> std::io::Result<()> {
        std::fs::write(dir.join(format!("{name}.fxz")), &bytes)?;
        invalid.push(json!({"file": format!("{name}.fxz"), "error": error}));
        Ok(())
    };
    put("invalid_truncated_header", base[..10].to_vec(), "too short")?;
    let mut b = base.clone();
    b[1] = b'G';
    put("invalid_magic", b, "bad signature")?;
    let mut b = base.clone();
    b[8] = 3;
    put("invalid_major_version", b, "format version 3")?;
    let mut b = base.clone();
    b[13] ^= 0x01;
    put("invalid_header_crc", b, "CRC-32 mismatch")?;
    let mut b = base.clone();
    let last = b.len() - 1;
    b[last] ^= 0x40;
    put("invalid_section_crc", b, "CRC-32 mismatch")?;
    put(
        "invalid_truncated_section",
        base[..base.len() - 3].to_vec(),
        "outside the data area",
    )?;
    let mut b = base.clone();
    b.push(0);
    put("invalid_trailing_byte", b, "trailing bytes")?;
    put(
        "invalid_unknown_required",
        with_extra(&base, *b"ZZZZ", true)?,
        "required section 'ZZZZ'",
    )?;
    std::fs::write(
        dir.join("invalid.json"),
        serde_json::to_string_pretty(&invalid)?,
    )?;
    // A valid file with an unknown optional section: must decode exactly like its base.
    std::fs::write(
        dir.join("unknown_optional.fxz"),
        with_extra(&base, *b"ZZZZ", false)?,
    )?;
    println!(
        "wrote {} valid and {} invalid vectors to {}",
        valid.len(),
        invalid.len(),
        dir.display()
    );
    Ok(())
}

/// Vectors for what the four above leave out: seam copies (V > n), explicit key times, step
/// interpolation, barycentric mass with ks > 0, an isolated vertex, and F = 0 (targets
/// without a weight track).
fn extra_cases() -> Vec<(&'static str, fxz::io::Animation, EncodeOptions)> {
    use fxz::io::{Content, Interpolation};
    // Seams: copies of the first three vertices, used by the first triangle instead of the
    // originals (same positions and motion, so they weld), and a second copy of the third
    // right after it (MESH's map kind 2); a triangle that meets the mesh at one vertex only
    // (its own component: a triangle of three vertices naming an old one); irregular key
    // times; STEP.
    let mut a = fxz::synth::mini(false);
    let n = a.vertex_count() as u32;
    let t0 = a.triangles[0];
    let copies = [t0[0], t0[1], t0[2], t0[2]];
    for &k in &copies {
        a.rest.push(a.rest[k as usize]);
    }
    a.triangles[0] = [n, n + 1, n + 2];
    let tip = 5usize;
    for off in [[0.3, 0.0, 0.1], [0.0, 0.3, 0.1]] {
        let r = a.rest[tip];
        a.rest.push([r[0] + off[0], r[1] + off[1], r[2] + off[2]]);
    }
    a.triangles.push([tip as u32, n + 4, n + 5]);
    if let Content::Targets {
        deltas,
        times,
        interpolation,
        ..
    } = &mut a.content
    {
        for d in deltas.iter_mut() {
            for &k in &copies {
                d.push(d[k as usize]);
            }
            for _ in 0..2 {
                d.push(d[tip]);
            }
        }
        for (i, t) in times.iter_mut().enumerate() {
            *t = (i as f64).powf(1.5) * 0.13 + 0.01;
        }
        *interpolation = Interpolation::Step;
    }
    let seams = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Stored,
        max_error: Some(0.002),
        ..Default::default()
    };
    // Barycentric mass, ks > 0, and a vertex in no triangle (its own component: it never
    // moves, so it is fixed).
    let mut b = fxz::synth::mini(true);
    b.rest.push([2.0, 2.0, 2.0]);
    if let Content::Frames { frames, .. } = &mut b.content {
        for f in frames.iter_mut() {
            f.push([2.0, 2.0, 2.0]);
        }
    }
    let energy = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Frames),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        energy: fxz::mesh::operator::Energy {
            ks: 0.5,
            kb: 1.0,
            mass: fxz::mesh::operator::MassKind::Barycentric,
        },
        ..Default::default()
    };
    // F = 0: the targets alone.
    let mut c = fxz::synth::mini(false);
    if let Content::Targets { times, weights, .. } = &mut c.content {
        times.clear();
        weights.clear();
    }
    let no_track = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    vec![
        ("expr_seams_step_explicit", a, seams),
        ("frames_barycentric_ks_isolated", b, energy),
        ("expr_no_track", c, no_track),
    ]
}

fn crc32(f: &[f32]) -> u32 {
    let b: Vec<u8> = f.iter().flat_map(|x| x.to_le_bytes()).collect();
    crc32fast::hash(&b)
}

fn strip_meta(bytes: &[u8]) -> fxz::Result<Vec<u8>> {
    rebuild(bytes, |s| s.retain(|x| &x.tag != b"META"))
}

fn with_extra(bytes: &[u8], tag: [u8; 4], required: bool) -> fxz::Result<Vec<u8>> {
    rebuild(bytes, |s| {
        s.push(fxz::container::SectionOut {
            tag,
            required,
            payload: b"future".to_vec(),
            compression: fxz::container::Compression::None,
        })
    })
}

fn rebuild(
    bytes: &[u8],
    f: impl FnOnce(&mut Vec<fxz::container::SectionOut>),
) -> fxz::Result<Vec<u8>> {
    let secs = fxz::container::read_all(bytes, &fxz::Limits::default())?;
    let mut out: Vec<fxz::container::SectionOut> = secs
        .into_iter()
        .map(|s| fxz::container::SectionOut {
            tag: s.tag,
            required: s.required,
            compression: if s.tag == *b"HEAD" {
                fxz::container::Compression::None
            } else {
                fxz::container::Compression::Zstd
            },
            payload: s.payload,
        })
        .collect();
    f(&mut out);
    fxz::container::write(&out)
}
