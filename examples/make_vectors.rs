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
    for (name, frames, mode, basis, max_error) in cases {
        let anim = fxz::synth::mini(frames);
        let opts = EncodeOptions {
            control_points: Some(4),
            mode: Some(mode),
            basis,
            max_error,
            ..Default::default()
        };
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
        valid.push(json!({
            "file": format!("{name}.fxz"),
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
