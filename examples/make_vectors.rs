//! Writes `spec/vectors/`: small valid files made by fxz's own encoder (both basis kinds,
//! both modes, with and without residual) with their expected `info` and decoded frames, and
//! invalid files with the error each must produce. Run: `cargo run --example make_vectors`.

use fxz::encode::{EncodeOptions, encode};
use fxz::entropy::{Encoder, IntModel, Weights, models};
use fxz::format::mesh::{
    ACROSS_KIND, CONTEXTS, EXPLICIT, MAP_EXPLICIT, MAP_KIND, MAP_NEIGHBOUR, NEIGHBOUR, NO_EDGE,
    THREE_KIND, TRIANGLE_KIND, TRIANGLE_VALENCE, VALENCE, VERTEX_FIFO, map_kind, valence,
};
use fxz::format::{BasisKind, Mode};
use serde_json::json;
use std::path::Path;

/// Writes a MESH stream by hand: the encoder, the MESH contexts, the welded vertex count and
/// the base file's triangles.
type StreamWriter<'a> = dyn Fn(&mut Encoder, &mut [IntModel], usize, &[[u32; 3]]) + 'a;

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
        let (bytes, rep) = encode(&anim, &opts, |_| {})?;
        if name.contains("lattice") {
            assert_eq!(rep.mode, Mode::Lattice, "{name} is a lattice-mode vector");
        }
        if name == "frames_ctrl_roles" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let ctrl = s.iter().find(|x| &x.tag == b"CTRL").expect("CTRL");
            assert_eq!(ctrl.payload[0], 1, "{name}: CTRL's roles (kind 1)");
        }
        if name == "expr_mirror_targets" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let parm = s.iter().find(|x| &x.tag == b"PARM").expect("PARM");
            assert_eq!(parm.payload[8], 4, "{name}: PARM's mirror");
        }
        if name == "expr_symmetric_parameters" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let parm = s.iter().find(|x| &x.tag == b"PARM").expect("PARM");
            assert_eq!(
                (parm.payload[8], parm.payload[9]),
                (4, 4),
                "{name}: PARM's mirror with context scheme 4"
            );
        }
        if name == "expr_symmetric_parameters" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let rest = s.iter().find(|x| &x.tag == b"REST").expect("REST");
            assert!(
                rest.payload[0] >= 2,
                "{name}: REST's mirror (order kind 2 or 3)"
            );
        }
        if name == "expr_rest_copies" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let rest = s.iter().find(|x| &x.tag == b"REST").expect("REST");
            assert!(
                rest.payload[0] >= 4,
                "{name}: REST's copies (order kinds 4–7)"
            );
            assert_eq!(
                u16::from_le_bytes([bytes[10], bytes[11]]),
                2,
                "{name}: minor 2"
            );
        }
        if name == "expr_mesh_parameters" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let parm = s.iter().find(|x| &x.tag == b"PARM").expect("PARM");
            assert_eq!(parm.payload[9], 3, "{name}: PARM's context scheme 3");
        }
        if name == "expr_weight_partners" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let trak = s.iter().find(|x| &x.tag == b"TRAK").expect("TRAK");
            assert_eq!(
                (trak.payload[0], trak.payload[26], trak.payload[27]),
                (0, 2, 1),
                "{name}: uniform times, weight context scheme 2 with one partner"
            );
        }
        if name == "expr_time_grid" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let trak = s.iter().find(|x| &x.tag == b"TRAK").expect("TRAK");
            assert_eq!(trak.payload[0], 3, "{name}: grid times with relative gaps");
        }
        if name == "frames_references" {
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let parm = s.iter().find(|x| &x.tag == b"PARM").expect("PARM");
            let resi = s.iter().find(|x| &x.tag == b"RESI").expect("RESI");
            assert_eq!(parm.payload[8], 3, "{name}: PARM's column references");
            assert!(resi.payload[8] >= 4, "{name}: RESI's column references");
        }
        if name == "expr_motion_targets" {
            let (m, _) = fxz::decode::parse(&bytes, &fxz::Limits::default())?;
            let s = fxz::format::container::read_all(&bytes, &fxz::Limits::default())?;
            let parm = s.iter().find(|x| &x.tag == b"PARM").expect("PARM");
            assert!(parm.payload[8] > 0, "{name}: PARM's temporal predictor");
            let trak = s.iter().find(|x| &x.tag == b"TRAK").expect("TRAK");
            assert_eq!(
                (trak.payload[0], trak.payload[26]),
                (0, 1),
                "{name}: uniform times, weight context scheme 1"
            );
            assert!(m.residual.is_some(), "{name} has a residual");
        }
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
                "default_weights": info.default_weights,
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

    // Invalid files, each derived from a valid vector and breaking one rule of the spec; the
    // `kind` is the FormatErrorKind name the reference decoder must report (spec §3.1).
    let base = std::fs::read(dir.join("expr_implicit_residual.fxz"))?;
    let mut invalid = Vec::new();
    let mut put = |name: &str, bytes: Vec<u8>, kind: &str, error: &str| -> std::io::Result<()> {
        std::fs::write(dir.join(format!("{name}.fxz")), &bytes)?;
        invalid.push(json!({"file": format!("{name}.fxz"), "kind": kind, "error": error}));
        Ok(())
    };
    // §3 reader rules 1–7, on the bytes.
    put(
        "invalid_truncated_header",
        base[..10].to_vec(),
        "too_short",
        "too short",
    )?;
    let mut b = base.clone();
    b[1] = b'G';
    put("invalid_magic", b, "bad_signature", "bad signature")?;
    let mut b = base.clone();
    b[8] = 3;
    put(
        "invalid_major_version",
        b,
        "unsupported_version",
        "format version 3",
    )?;
    let mut b = base.clone();
    b[13] ^= 0x01;
    put(
        "invalid_header_crc",
        b,
        "checksum",
        "header: CRC-32 mismatch",
    )?;
    let mut b = base.clone();
    b[24 + 20] ^= 0x01;
    put(
        "invalid_table_crc",
        b,
        "checksum",
        "section table: CRC-32 mismatch",
    )?;
    let mut b = base.clone();
    let last = b.len() - 1;
    b[last] ^= 0x40;
    put("invalid_section_crc", b, "checksum", "CRC-32 mismatch")?;
    put(
        "invalid_truncated_section",
        base[..base.len() - 3].to_vec(),
        "layout",
        "outside the data area",
    )?;
    let mut b = base.clone();
    b.push(0);
    put(
        "invalid_trailing_byte",
        b,
        "trailing_bytes",
        "trailing bytes",
    )?;
    let plain = raw_sections(&base)?;
    let edit = |f: &dyn Fn(&mut Vec<Raw>)| edited(&plain, f);
    put(
        "invalid_reserved_flags",
        edit(&|r| r[1].flags |= 4),
        "reserved",
        "reserved bits",
    )?;
    put(
        "invalid_duplicate_tag",
        edit(&|r| r[2].tag = r[1].tag),
        "duplicate_section",
        "appears twice",
    )?;
    let mut cut = raw_file(&plain);
    let table_len = u32::from_le_bytes([cut[12], cut[13], cut[14], cut[15]]) - 1;
    cut[12..16].copy_from_slice(&table_len.to_le_bytes());
    let table_crc = crc32fast::hash(&cut[24..24 + table_len as usize]);
    cut[16..20].copy_from_slice(&table_crc.to_le_bytes());
    let header_crc = crc32fast::hash(&cut[..20]);
    cut[20..24].copy_from_slice(&header_crc.to_le_bytes());
    put(
        "invalid_table_cut",
        cut,
        "layout",
        "cut off by the end of the section table",
    )?;
    let ctrl = plain
        .iter()
        .position(|x| &x.tag == b"CTRL")
        .ok_or("no CTRL")?;
    let zstd = |data: &[u8]| zstd::bulk::compress(data, 19);
    let z = zstd(&plain[ctrl].stored)?;
    put(
        "invalid_zstd_two_frames",
        edit(&|r| {
            r[ctrl].flags |= 2;
            r[ctrl].stored = [z.clone(), zstd(b"").unwrap()].concat();
        }),
        "compression",
        "exactly one zstd frame",
    )?;
    put(
        "invalid_zstd_skippable",
        edit(&|r| {
            r[ctrl].flags |= 2;
            r[ctrl].stored = [&[0x50, 0x2a, 0x4d, 0x18, 0, 0, 0, 0][..], &z].concat();
        }),
        "compression",
        "exactly one zstd frame",
    )?;
    put(
        "invalid_zstd_size",
        edit(&|r| {
            r[ctrl].flags |= 2;
            r[ctrl].raw_len += 1;
            r[ctrl].stored = z.clone();
        }),
        "compression",
        "decompressed to",
    )?;
    // §3 rule 8 and §4: sections.
    put(
        "invalid_unknown_required",
        with_extra(&base, *b"ZZZZ", true)?,
        "unknown_required_section",
        "required section 'ZZZZ'",
    )?;
    put(
        "invalid_missing_section",
        edit(&|r| r.retain(|x| &x.tag != b"PARM")),
        "missing_section",
        "required section 'PARM' is missing",
    )?;
    let payload = |r: &mut Vec<Raw>, tag: &[u8; 4], f: &dyn Fn(&mut Vec<u8>)| {
        let x = r.iter_mut().find(|x| &x.tag == tag).unwrap();
        f(&mut x.stored);
        x.raw_len = x.stored.len() as u64;
    };
    put(
        "invalid_head_unconsumed",
        edit(&|r| payload(r, b"HEAD", &|p| p.push(0))),
        "unconsumed_bytes",
        "trailing bytes",
    )?;
    put(
        "invalid_head_truncated",
        edit(&|r| payload(r, b"HEAD", &|p| p.truncate(p.len() - 4))),
        "truncated",
        "more bytes",
    )?;
    put(
        "invalid_head_nan",
        edit(&|r| {
            payload(r, b"HEAD", &|p| {
                // The diagonal: the third of the four closing f64.
                let at = p.len() - 16;
                p[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes())
            })
        }),
        "not_finite",
        "not finite",
    )?;
    put(
        "invalid_head_mode",
        edit(&|r| payload(r, b"HEAD", &|p| p[0] = 7)),
        "invalid_value",
        "unknown mode 7",
    )?;
    put(
        "invalid_head_counts",
        edit(&|r| payload(r, b"HEAD", &|p| *p = head_with(p, 1, 0))),
        "invalid_value",
        "welded vertex count 0",
    )?;
    put(
        "invalid_head_count_range",
        edit(&|r| payload(r, b"HEAD", &|p| *p = head_with(p, 0, 1 << 32))),
        "invalid_value",
        "V = 4294967296 is not below 2^32",
    )?;
    put(
        "invalid_stored_without_bass",
        edit(&|r| payload(r, b"HEAD", &|p| p[1] = 1)),
        "missing_section",
        "without a 'BASS' section",
    )?;
    // The base's CTRL is kind 0 (lists): byte 0 the kind, then the first handle's delta.
    put(
        "invalid_varint",
        edit(&|r| {
            payload(r, b"CTRL", &|p| {
                assert_eq!(p[0], 0, "the base's CTRL lists its control points");
                p.splice(1..2, [0x80u8; 9].into_iter().chain([0x02]));
            })
        }),
        "varint",
        "varint overflows",
    )?;
    put(
        "invalid_ctrl_repeat",
        edit(&|r| payload(r, b"CTRL", &|p| p[2] = 0)),
        "invalid_value",
        "repeats vertex",
    )?;
    put(
        "invalid_ctrl_kind",
        edit(&|r| payload(r, b"CTRL", &|p| p[0] = 2)),
        "invalid_value",
        "unknown kind 2",
    )?;
    // §4.4 kind 1: the roles MUST name HEAD's m control points and nF fixed vertices. HEAD's
    // nF edited by one either way.
    let roles = raw_sections(&std::fs::read(dir.join("frames_ctrl_roles.fxz"))?)?;
    let fixed_count = |delta: i64| {
        let mut r = roles.clone();
        payload(&mut r, b"HEAD", &|p| {
            let nf = head_count(p, 4).checked_add_signed(delta).unwrap();
            *p = head_with(p, 4, nf);
        });
        raw_file(&r)
    };
    put(
        "invalid_ctrl_roles_extra",
        fixed_count(-1),
        "invalid_value",
        "one fixed vertex more than HEAD's",
    )?;
    put(
        "invalid_ctrl_roles_missing",
        fixed_count(1),
        "invalid_value",
        "HEAD says",
    )?;
    put(
        "invalid_range_start",
        edit(&|r| payload(r, b"REST", &|p| p[1] = 1)),
        "range_coder",
        "must start with 0",
    )?;
    put(
        "invalid_range_tail",
        edit(&|r| payload(r, b"REST", &|p| p.push(0))),
        "range_coder",
        "after the end of the range-coded stream",
    )?;
    put(
        "invalid_range_short",
        edit(&|r| {
            payload(r, b"REST", &|p| {
                p.truncate(p.len() - 2);
            })
        }),
        "range_coder",
        "ends early",
    )?;
    put(
        "invalid_trak_kind",
        edit(&|r| payload(r, b"TRAK", &|p| p[0] = 9)),
        "invalid_value",
        "unknown time kind 9",
    )?;
    // §4.6 predictor 4: the mirror's MUSTs, on the mirror vector (PARM's axis after its
    // step, predictor and scheme, then the plane's svarint, then the list: the count, the
    // first column's gap and its back distance, one byte each there).
    let mirror = raw_sections(&std::fs::read(dir.join("expr_mirror_targets.fxz"))?)?;
    let mirror_edit = |f: &dyn Fn(&mut Vec<u8>)| {
        edited(&mirror, &|r| {
            payload(r, b"PARM", &|p| {
                assert_eq!(p[8], 4, "the mirror vector's PARM reads its mirror");
                f(p)
            })
        })
    };
    let plane_len = |p: &[u8]| {
        p[11..]
            .iter()
            .position(|b| b & 0x80 == 0)
            .expect("a varint")
            + 1
    };
    // §4.6 scheme 4: the symmetric list's MUSTs, on its vector (the list after the mirror:
    // its axis, plane and list, then the count and each column's gap).
    let symmetric = raw_sections(&std::fs::read(dir.join("expr_symmetric_parameters.fxz"))?)?;
    let symmetric_edit = |f: &dyn Fn(&mut Vec<u8>, usize)| {
        edited(&symmetric, &|r| {
            payload(r, b"PARM", &|p| {
                assert_eq!((p[8], p[9]), (4, 4), "the vector's PARM reads scheme 4");
                let mut at = fxz::quant::Reader::new(&p[11..], 0, "PARM");
                at.svarint().expect("the plane");
                let listed = at.varint().expect("the mirror list's count");
                for _ in 0..2 * listed {
                    at.varint().expect("a mirror list entry");
                }
                let list = 11 + at.offset() as usize;
                assert!(
                    (1..0x80).contains(&p[list]) && p[list + 1] < 0x80,
                    "one-byte count and first gap of the symmetric list"
                );
                f(p, list)
            })
        })
    };
    put(
        "invalid_parm_symmetric_predictor",
        symmetric_edit(&|p, _| p[8] = 0),
        "invalid_value",
        "context scheme 4 reads the mirror's partners",
    )?;
    put(
        "invalid_parm_symmetric_count",
        symmetric_edit(&|p, list| p[list] = 4),
        "invalid_value",
        "4 symmetric columns for 3 columns",
    )?;
    put(
        "invalid_parm_symmetric_column",
        symmetric_edit(&|p, list| p[list + 1] = 3),
        "invalid_value",
        "a symmetric column beyond the last of 3 columns",
    )?;
    // §4.3's mirror: its MUSTs on the symmetric sheet's REST (order kind 2 or 3, the
    // plane's four svarints, then the range-coded stream).
    let rest_mirror = |f: &dyn Fn(&mut [i64; 4]), stream: Option<Vec<u8>>| -> Vec<u8> {
        let mut r = symmetric.to_vec();
        let x = r.iter_mut().find(|x| &x.tag == b"REST").expect("REST");
        let p = x.stored.clone();
        assert!(p[0] >= 2, "the vector's REST reads a mirror");
        let mut at = fxz::quant::Reader::new(&p[1..], 0, "REST");
        let mut plane = [0i64; 4];
        for c in &mut plane {
            *c = at.svarint().expect("the mirror plane");
        }
        let coded = p[1 + at.offset() as usize..].to_vec();
        f(&mut plane);
        let mut out = vec![p[0]];
        for c in plane {
            fxz::quant::put_svarint(&mut out, c);
        }
        out.extend(stream.unwrap_or(coded));
        x.stored = out;
        x.raw_len = x.stored.len() as u64;
        raw_file(&r)
    };
    // The first vertex's mirror kind: model K_0 (no candidates, no parent), fresh.
    let first_kind = |k: u64, explicit: Option<u64>| -> Vec<u8> {
        let mut e = Encoder::new();
        e.uint(&mut models(1)[0], k);
        if let Some(s) = explicit {
            e.uint(&mut models(1)[0], s);
        }
        e.finish()
    };
    put(
        "invalid_rest_mirror_normal",
        rest_mirror(&|p| p[0] = 1 << 20, None),
        "invalid_value",
        "a component is 2^20 or more from 0",
    )?;
    put(
        "invalid_rest_mirror_zero",
        rest_mirror(&|p| p[..3].fill(0), None),
        "invalid_value",
        "mirror normal is zero",
    )?;
    put(
        "invalid_rest_mirror_offset",
        rest_mirror(&|p| p[3] = 1 << 62, None),
        "invalid_value",
        "is 2^62 or more from 0",
    )?;
    put(
        "invalid_rest_mirror_explicit",
        rest_mirror(&|_| {}, Some(first_kind(2, Some(0)))),
        "invalid_value",
        "lies before the first vertex",
    )?;
    put(
        "invalid_rest_mirror_kind",
        rest_mirror(&|_| {}, Some(first_kind(3, None))),
        "invalid_value",
        "it has 0 candidates",
    )?;
    // §4.3's copies: their MUSTs on the rivets' REST (order kind 4–7; with a mirror, its
    // plane first), the first vertex's copy kind coded with model T_0 (no candidates, no
    // parent), fresh.
    let copies = raw_sections(&std::fs::read(dir.join("expr_rest_copies.fxz"))?)?;
    let rest_copies = |stream: Vec<u8>| -> Vec<u8> {
        edited(&copies, &|r| {
            let x = r.iter_mut().find(|x| &x.tag == b"REST").expect("REST");
            let p = x.stored.clone();
            assert!(p[0] >= 4, "the vector's REST has copies");
            let mut at = fxz::quant::Reader::new(&p[1..], 0, "REST");
            if p[0] % 4 >= 2 {
                for _ in 0..4 {
                    at.svarint().expect("the mirror plane");
                }
            }
            let mut out = p[..1 + at.offset() as usize].to_vec();
            out.extend(&stream);
            x.stored = out;
            x.raw_len = x.stored.len() as u64;
        })
    };
    put(
        "invalid_rest_copy_explicit",
        rest_copies(first_kind(1, Some(0))),
        "invalid_value",
        "explicit copy 0 lies before the first vertex",
    )?;
    put(
        "invalid_rest_copy_kind",
        rest_copies(first_kind(2, None)),
        "invalid_value",
        "copy kind 2: it has 0 candidates",
    )?;
    put(
        "invalid_parm_mirror_axis",
        mirror_edit(&|p| p[10] = 3),
        "invalid_value",
        "mirror axis 3",
    )?;
    put(
        "invalid_parm_mirror_plane",
        mirror_edit(&|p| {
            let mut plane = Vec::new();
            fxz::quant::put_svarint(&mut plane, 1 << 53);
            let end = 11 + plane_len(p);
            p.splice(11..end, plane);
        }),
        "invalid_value",
        "2^53 or more",
    )?;
    put(
        "invalid_parm_mirror_back",
        mirror_edit(&|p| {
            let list = 11 + plane_len(p);
            assert!(
                p[list] >= 1 && p[list] < 0x80,
                "one-byte count of listed columns"
            );
            p[list + 2] = 100;
        }),
        "invalid_value",
        "before column 0",
    )?;
    // §4.7 kind 3: a gap that its difference from the previous one makes negative. The grid
    // vector's TRAK keeps its 27 bytes of fields (kind, start, step, weight step, predictor,
    // scheme) and gets a stream whose first value, the first gap, is −1 (model G is fresh).
    let grid = raw_sections(&std::fs::read(dir.join("expr_time_grid.fxz"))?)?;
    put(
        "invalid_trak_negative_gap",
        edited(&grid, &|r| {
            payload(r, b"TRAK", &|p| {
                assert_eq!(p[0], 3, "the grid vector's gaps are relative");
                p.truncate(27);
                let mut enc = fxz::entropy::Encoder::new();
                enc.int(&mut fxz::entropy::models(1)[0], -1);
                p.extend_from_slice(&enc.finish());
            })
        }),
        "integer_range",
        "is negative",
    )?;
    // §4.7: uniform times (kind 0, two f64), the weight step, the predictor, then the
    // weight context scheme at byte 26.
    put(
        "invalid_trak_weight_scheme",
        edit(&|r| {
            payload(r, b"TRAK", &|p| {
                assert_eq!(p[0], 0, "the base's key times are uniform");
                p[26] = 3;
            })
        }),
        "invalid_value",
        "unknown weight context scheme 3",
    )?;
    // §4.7 scheme 2: the partner list's MUSTs, on the partners vector (uniform times, so
    // the list starts at byte 27: the count, the first target's gap and its back distance,
    // one byte each there).
    let partners = raw_sections(&std::fs::read(dir.join("expr_weight_partners.fxz"))?)?;
    let partner_edit = |f: &dyn Fn(&mut Vec<u8>)| {
        edited(&partners, &|r| {
            payload(r, b"TRAK", &|p| {
                assert_eq!(
                    (p[26], p[27]),
                    (2, 1),
                    "the partners vector lists one target"
                );
                f(p)
            })
        })
    };
    put(
        "invalid_trak_partner_count",
        partner_edit(&|p| p[27] = 3),
        "invalid_value",
        "3 column references for 3 columns",
    )?;
    put(
        "invalid_trak_partner_target",
        partner_edit(&|p| p[28] = 5),
        "invalid_value",
        "beyond the last of 3 columns",
    )?;
    put(
        "invalid_trak_partner_back",
        partner_edit(&|p| p[29] = 100),
        "invalid_value",
        "before column 0",
    )?;
    // The weight predictor at byte 25: 0 … 3 are defined.
    put(
        "invalid_trak_weight_predictor",
        edit(&|r| {
            payload(r, b"TRAK", &|p| {
                assert_eq!(p[0], 0, "the base's key times are uniform");
                p[25] = 4;
            })
        }),
        "invalid_value",
        "unknown weight predictor 4",
    )?;
    put(
        "invalid_parm_range",
        edit(&|r| {
            payload(r, b"PARM", &|p| {
                p[0..8].copy_from_slice(&1e300f64.to_le_bytes())
            })
        }),
        "integer_range",
        "beyond 2^64",
    )?;
    put(
        "invalid_parm_predictor",
        edit(&|r| payload(r, b"PARM", &|p| p[8] = 3)),
        "invalid_value",
        "predictor 3 is not valid in Expressions mode",
    )?;
    put(
        "invalid_resi_predictor",
        edit(&|r| payload(r, b"RESI", &|p| p[8] = 4)),
        "invalid_value",
        "unknown residual predictor 4 in Expressions mode",
    )?;
    put(
        "invalid_rest_order",
        edit(&|r| payload(r, b"REST", &|p| p[0] = 8)),
        "invalid_value",
        "unknown order kind 8",
    )?;
    put(
        "invalid_parm_context",
        edit(&|r| payload(r, b"PARM", &|p| p[9] = 5)),
        "invalid_value",
        "unknown context scheme 5",
    )?;
    put(
        "invalid_name_count",
        edit(&|r| payload(r, b"NAME", &|p| p[0] += 1)),
        "invalid_value",
        "names for",
    )?;
    put(
        "invalid_name_utf8",
        edit(&|r| payload(r, b"NAME", &|p| p[2] = 0xff)),
        "utf8",
        "not UTF-8",
    )?;
    put(
        "invalid_meta_utf8",
        edit(&|r| {
            r.push(Raw {
                tag: *b"META",
                flags: 0,
                stored: b"{\"a\": \"\xff\"}".to_vec(),
                raw_len: 10,
            })
        }),
        "utf8",
        "META is not UTF-8",
    )?;
    // §4.2: the MUSTs inside MESH's range-coded stream, each broken by a stream written
    // symbol by symbol with the spec's coder (§4.1) behind the base's own step and origin.
    // Symbols after the offending one are never read. Map errors follow the base's own
    // triangles, coded by the reference connectivity coder.
    let lim = fxz::Limits::default();
    let mesh_edit = |from: &[u8], f: &StreamWriter<'_>| {
        let (m, _) = fxz::decode::parse(from, &lim).expect("a valid base");
        let mut e = Encoder::new();
        let mut mo = models(CONTEXTS);
        f(&mut e, &mut mo, m.welded_count(), &m.triangles);
        let stream = e.finish();
        let mut r = raw_sections(from).expect("a valid base");
        let x = r.iter_mut().find(|x| &x.tag == b"MESH").expect("MESH");
        x.stored.truncate(32);
        x.stored.extend_from_slice(&stream);
        x.raw_len = x.stored.len() as u64;
        raw_file(&r)
    };
    // The triangle kind at the start: models C5 (pk = 1, pt = 2) and the valence model of
    // an empty edge FIFO, in a fresh mixer.
    const FIRST: usize = TRIANGLE_KIND + 5;
    let first = |e: &mut Encoder, mo: &mut [IntModel], k: u64| {
        let (lo, hi) = mo.split_at_mut(VALENCE);
        let mut w = Weights::<2>::default();
        e.uint_mixed(
            &mut [
                &mut lo[FIRST],
                &mut hi[TRIANGLE_VALENCE + NO_EDGE - VALENCE],
            ],
            &mut w,
            k,
        );
        w
    };
    let triangles_then = |e: &mut Encoder, mo: &mut [IntModel], n: usize, t: &[[u32; 3]]| {
        fxz::format::mesh::encode(e, mo, t, &[], n);
    };
    put(
        "invalid_mesh_vertex_kind",
        mesh_edit(&base, &|e, mo, _, _| {
            first(e, mo, 0);
            e.uint(&mut mo[THREE_KIND], 4);
        }),
        "invalid_value",
        "vertex kind 4",
    )?;
    put(
        "invalid_mesh_vertex_range",
        mesh_edit(&base, &|e, mo, n, _| {
            first(e, mo, 0);
            e.uint(&mut mo[THREE_KIND], 3);
            e.int(&mut mo[EXPLICIT], n as i64 + 5);
        }),
        "invalid_value",
        "vertex index out of range",
    )?;
    put(
        "invalid_mesh_edge_fifo",
        mesh_edit(&base, &|e, mo, _, _| {
            first(e, mo, 5);
        }),
        "invalid_value",
        "edge FIFO position beyond its entries",
    )?;
    put(
        "invalid_mesh_vertex_fifo",
        mesh_edit(&base, &|e, mo, _, _| {
            first(e, mo, 0);
            e.uint(&mut mo[THREE_KIND], 2);
            e.uint(&mut mo[VERTEX_FIFO], 7);
        }),
        "invalid_value",
        "vertex FIFO position beyond its entries",
    )?;
    put(
        "invalid_mesh_repeated_vertex",
        mesh_edit(&base, &|e, mo, _, _| {
            first(e, mo, 0);
            e.uint(&mut mo[THREE_KIND], 0);
            e.uint(&mut mo[THREE_KIND], 2);
            e.uint(&mut mo[VERTEX_FIFO], 0);
            e.uint(&mut mo[THREE_KIND], 0);
        }),
        "invalid_value",
        "repeats a vertex",
    )?;
    put(
        "invalid_mesh_edge_neighbour",
        mesh_edit(&base, &|e, mo, _, _| {
            let mut w = first(e, mo, 0);
            for _ in 0..3 {
                e.uint(&mut mo[THREE_KIND], 0);
            }
            // After the triangle (0, 1, 2) the edge FIFO's first entry is (2, 0), and each
            // vertex has met 2 neighbours: valence model 9·2 + 2. Across that edge (a = 0,
            // b = 2; pk = 1, tk = 0), the vertex kind in C7 mixed with the same valence's.
            let v = valence(2, 2);
            let (lo, hi) = mo.split_at_mut(VALENCE);
            e.uint_mixed(
                &mut [&mut lo[FIRST], &mut hi[TRIANGLE_VALENCE + v - VALENCE]],
                &mut w,
                1,
            );
            let mut across = Weights::<2>::default();
            e.uint_mixed(&mut [&mut lo[ACROSS_KIND + 1], &mut hi[v]], &mut across, 1);
            e.uint(&mut mo[NEIGHBOUR], 9);
        }),
        "invalid_value",
        "neighbour position beyond the edge's neighbours",
    )?;
    put(
        "invalid_mesh_next_beyond",
        mesh_edit(&base, &|e, mo, n, _| {
            // A fan around vertex 0 in which every edge triangle takes the next vertex, one
            // more than there are: the reference coder codes it as given.
            let fan: Vec<[u32; 3]> = std::iter::once([0, 1, 2])
                .chain((3..=n as u32).map(|i| [0, i - 1, i]))
                .collect();
            fxz::format::mesh::encode(e, mo, &fan, &[], n + 1);
        }),
        "invalid_value",
        "beyond the 30 vertices",
    )?;
    put(
        "invalid_map_kind",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 4);
        }),
        "invalid_value",
        "map kind 4",
    )?;
    put(
        "invalid_map_first_neighbour",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 1);
        }),
        "invalid_value",
        "a neighbour of no previous vertex",
    )?;
    put(
        "invalid_map_first_repeat",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 2);
        }),
        "invalid_value",
        "repeats no previous vertex",
    )?;
    put(
        "invalid_map_neighbour",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 0);
            e.uint(&mut mo[MAP_KIND], 1);
            e.uint(&mut mo[MAP_NEIGHBOUR], 50);
        }),
        "invalid_value",
        "neighbour position beyond the vertex's neighbours",
    )?;
    put(
        "invalid_map_range",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 3);
            e.int(&mut mo[MAP_EXPLICIT], n as i64 + 3);
        }),
        "invalid_value",
        "maps outside the 30 welded vertices",
    )?;
    put(
        "invalid_map_unnamed",
        mesh_edit(&base, &|e, mo, n, t| {
            triangles_then(e, mo, n, t);
            e.uint(&mut mo[MAP_KIND], 0);
            // Output vertex i follows i − 1 repeats.
            for i in 1..n {
                e.uint(&mut mo[map_kind(i - 1)], 2);
            }
        }),
        "invalid_value",
        "welded vertex 1 has no output vertex",
    )?;
    let seams = std::fs::read(dir.join("expr_seams_step_explicit.fxz"))?;
    put(
        "invalid_map_all_named",
        mesh_edit(&seams, &|e, mo, n, t| {
            // 36 output vertices over 32 welded: the 33rd "lowest unnamed" has none.
            triangles_then(e, mo, n, t);
            for _ in 0..=n {
                e.uint(&mut mo[MAP_KIND], 0);
            }
        }),
        "invalid_value",
        "every welded vertex is already named",
    )?;
    // §5: an implicit basis must be defined. Edited as a model and written again.
    let (mut m, _) = fxz::decode::parse(&base, &lim)?;
    let t = m.triangles[0];
    for a in 0..3 {
        let x = m.positions.q[3 * t[0] as usize + a];
        for v in [t[1], t[2]] {
            m.positions.q[3 * v as usize + a] = x;
        }
    }
    put(
        "invalid_collapsed_triangle",
        fxz::format::container::write(&m.to_sections())?,
        "undefined_basis",
        "all three corners at one point",
    )?;
    let iso = std::fs::read(dir.join("frames_barycentric_ks_isolated.fxz"))?;
    let (mut m, _) = fxz::decode::parse(&iso, &lim)?;
    let mut in_triangle = vec![false; m.welded_count()];
    m.triangles
        .iter()
        .flatten()
        .for_each(|&v| in_triangle[v as usize] = true);
    let before = m.fixed.len();
    m.fixed.retain(|&v| in_triangle[v as usize]);
    assert!(m.fixed.len() < before, "the isolated vertex is fixed");
    put(
        "invalid_unconstrained_component",
        fxz::format::container::write(&m.to_sections())?,
        "undefined_basis",
        "has no control point or fixed vertex",
    )?;
    // §4.6 and §4.8: the column references' MUSTs, on the references vector (PARM's list
    // after its step, predictor and scheme; RESI's after its step and predictor: the count,
    // then the first column's gap and back distance, each one byte there).
    let refs = std::fs::read(dir.join("frames_references.fxz"))?;
    let refs_plain = raw_sections(&refs)?;
    let refs_edit = |f: &dyn Fn(&mut Vec<Raw>)| edited(&refs_plain, f);
    put(
        "invalid_parm_reference_column",
        refs_edit(&|r| payload(r, b"PARM", &|p| p[11] = 100)),
        "invalid_value",
        "a column reference beyond the last",
    )?;
    put(
        "invalid_parm_reference_back",
        refs_edit(&|r| payload(r, b"PARM", &|p| p[12] = 100)),
        "invalid_value",
        "before column 0",
    )?;
    put(
        "invalid_resi_reference_count",
        refs_edit(&|r| payload(r, b"RESI", &|p| p[9] = 100)),
        "invalid_value",
        "column references for",
    )?;
    // §4.1 and §4.12: lattice mode's MUSTs, on the lattice vector.
    let lat = std::fs::read(dir.join("frames_lattice.fxz"))?;
    let lat_plain = raw_sections(&lat)?;
    let lat_edit = |f: &dyn Fn(&mut Vec<Raw>)| edited(&lat_plain, f);
    put(
        "invalid_latt_step",
        lat_edit(&|r| {
            payload(r, b"LATT", &|p| {
                p[4..8].copy_from_slice(&0f32.to_le_bytes())
            })
        }),
        "invalid_value",
        "lattice step 0 must be positive",
    )?;
    put(
        "invalid_latt_predictor",
        lat_edit(&|r| {
            let frames = 5;
            payload(r, b"LATT", &|p| p[24 * frames] = 2)
        }),
        "invalid_value",
        "unknown lattice predictor 2",
    )?;
    put(
        "invalid_latt_base",
        lat_edit(&|r| {
            payload(r, b"LATT", &|p| {
                p[0..4].copy_from_slice(&1e30f32.to_le_bytes())
            })
        }),
        "integer_range",
        "leaves the lattice's range",
    )?;
    put(
        "invalid_latt_not_finite",
        lat_edit(&|r| {
            payload(r, b"LATT", &|p| {
                p[0..4].copy_from_slice(&f32::NAN.to_le_bytes())
            })
        }),
        "not_finite",
        "LATT: value is not finite",
    )?;
    put(
        "invalid_latt_control_points",
        lat_edit(&|r| payload(r, b"HEAD", &|p| *p = head_with(p, 3, 1))),
        "invalid_value",
        "lattice mode with 1 control points",
    )?;
    let ctrl = plain
        .iter()
        .find(|x| &x.tag == b"CTRL")
        .cloned()
        .expect("CTRL");
    put(
        "invalid_latt_with_ctrl",
        lat_edit(&|r| r.push(ctrl.clone())),
        "missing_section",
        "a lattice-mode file with a 'CTRL' section",
    )?;
    put(
        "invalid_latt_missing",
        lat_edit(&|r| r.retain(|x| &x.tag != b"LATT")),
        "missing_section",
        "required section 'LATT' is missing",
    )?;
    let latt = lat_plain
        .iter()
        .find(|x| &x.tag == b"LATT")
        .cloned()
        .expect("LATT");
    put(
        "invalid_latt_in_basis_file",
        edit(&|r| r.push(latt.clone())),
        "missing_section",
        "a basis file with a 'LATT' section",
    )?;
    // §4.13: POSE's MUSTs, on the pose vector (a varint count of 3, then three f32).
    let pose = raw_sections(&std::fs::read(dir.join("expr_pose.fxz"))?)?;
    let pose_edit = |f: &dyn Fn(&mut Vec<u8>)| {
        edited(&pose, &|r| {
            let x = r.iter_mut().find(|x| &x.tag == b"POSE").expect("POSE");
            assert_eq!(
                x.stored.len(),
                13,
                "the pose vector's POSE: a count and 3 weights"
            );
            f(&mut x.stored);
            x.raw_len = x.stored.len() as u64;
        })
    };
    put(
        "invalid_pose_count",
        pose_edit(&|p| p[0] = 2),
        "invalid_value",
        "2 default weights for 3 targets",
    )?;
    put(
        "invalid_pose_not_finite",
        pose_edit(&|p| p[5..9].copy_from_slice(&f32::NAN.to_le_bytes())),
        "not_finite",
        "not finite",
    )?;
    put(
        "invalid_pose_truncated",
        pose_edit(&|p| p.truncate(11)),
        "truncated",
        "3 default weights need 12 bytes",
    )?;
    put(
        "invalid_pose_unconsumed",
        pose_edit(&|p| p.push(0)),
        "unconsumed_bytes",
        "trailing bytes",
    )?;
    let pose_section = pose
        .iter()
        .find(|x| &x.tag == b"POSE")
        .cloned()
        .expect("POSE");
    let frames_plain = raw_sections(&std::fs::read(dir.join("frames_implicit.fxz"))?)?;
    put(
        "invalid_pose_in_frames_file",
        edited(&frames_plain, &|r| r.push(pose_section.clone())),
        "invalid_value",
        "3 default weights for 0 targets",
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
    // A sliver beside the mesh's vertex 5: its third corner 10⁻⁴ off the opposite edge, so
    // it is thin (§5 rule 1: floored area, κ added to its cotangents) on any rest grid.
    let mut d = fxz::synth::mini(true);
    let m = d.vertex_count() as u32;
    let r = d.rest[tip];
    d.rest.push([r[0] + 0.3, r[1], r[2]]);
    d.rest.push([r[0] + 0.15, r[1] + 1e-4, r[2]]);
    d.triangles.push([tip as u32, m, m + 1]);
    if let Content::Frames { frames, .. } = &mut d.content {
        for f in frames.iter_mut() {
            let p = f[tip];
            f.push([p[0] + 0.3, p[1], p[2]]);
            f.push([p[0] + 0.15, p[1] + 1e-4, p[2]]);
        }
    }
    let thin = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Frames),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // A cache quantised frame by frame to 8 bits over each frame's bounding box (MD2): under
    // a fine budget the encoder writes it in lattice mode (§4.12).
    let lattice = fxz::synth::per_frame_quantised(&fxz::synth::mini(true), 255);
    let lossless = EncodeOptions {
        max_error: Some(1e-4),
        ..Default::default()
    };
    // Targets that are frames of one motion (three.js Horse's gallop poses): each is coded
    // relative to the one before (PARM and RESI's temporal predictors in expressions mode).
    let cache = fxz::synth::mini(true);
    let motion = match &cache.content {
        Content::Frames { frames, .. } => {
            let deltas: Vec<Vec<[f32; 3]>> = frames
                .iter()
                .map(|f| {
                    f.iter()
                        .zip(&cache.rest)
                        .map(|(p, r)| std::array::from_fn(|a| (f64::from(p[a]) - r[a]) as f32))
                        .collect()
                })
                .collect();
            let k = deltas.len();
            fxz::io::Animation {
                content: Content::Targets {
                    names: (0..k).map(|j| format!("pose_{j}")).collect(),
                    deltas,
                    times: (0..k).map(|f| f as f64 * 0.1).collect(),
                    weights: (0..k)
                        .map(|f| (0..k).map(|j| if j == f { 1.0 } else { 0.0 }).collect())
                        .collect(),
                    interpolation: Interpolation::Linear,
                    clips: Vec::new(),
                    default_weights: Vec::new(),
                },
                ..cache.clone()
            }
        }
        Content::Targets { .. } => unreachable!("a cache"),
    };
    let poses = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // Many control points and a fixed border: CTRL's roles (§4.4 kind 1) are smaller than
    // its lists.
    let border: Vec<u32> = (0..30).filter(|v| v / 6 == 0 || v / 6 == 4).collect();
    let roles = EncodeOptions {
        control_points: Some(10),
        fixed: fxz::encode::FixedChoice::Given(border),
        mode: Some(Mode::Frames),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // A motion played twice (the cache's frames, then the same frames again): the second
    // pass is coded relative to the first (PARM predictor 3, RESI 4 or 5, §4.6 and §4.8).
    let mut twice = fxz::synth::mini(true);
    if let Content::Frames { frames, times } = &mut twice.content {
        let once = frames.clone();
        frames.extend(once);
        let dt = times[1] - times[0];
        *times = (0..frames.len()).map(|f| f as f64 * dt).collect();
    }
    let repeated = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Frames),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // Two clips back to back at 24 and 30 fps (RobotExpressive's rates): the keys lie on a
    // 1/120 s grid with gaps of 4 and 3, coded relative to the previous gap (§4.7 kind 3).
    let mut clips = fxz::synth::mini(false);
    if let Content::Targets { times, weights, .. } = &mut clips.content {
        *times = (0..10)
            .map(|f| f as f64 / 24.0)
            .chain((1..=10).map(|f| 9.0 / 24.0 + f as f64 / 30.0))
            .collect();
        *weights = (0..times.len())
            .map(|f| {
                let u = f as f32 / 19.0;
                vec![u, 1.0 - u, if f % 3 == 0 { 0.5 } else { -0.25 }]
            })
            .collect();
    }
    let grid = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // A face's left and right targets: a bump at u = +0.3 and its mirror image at u = −0.3
    // (the grid is symmetric about u = 0), the x displacement negated. PARM predicts the
    // right one from the left one's reflection (predictor 4, §4.6).
    let mut mirror = fxz::synth::mini(false);
    let mirror_rest = mirror.rest.clone();
    // The synthetic face's bump: 1 at (cu, cv), falling off over radius² `r2`.
    let bump = |u: f64, v: f64, cu: f64, cv: f64, r2: f64| {
        (-((u - cu).powi(2) + (v - cv).powi(2)) / r2).exp()
    };
    if let Content::Targets {
        names,
        deltas,
        weights,
        ..
    } = &mut mirror.content
    {
        let side = |s: f64| -> Vec<[f32; 3]> {
            mirror_rest
                .iter()
                .map(|p| {
                    let b = bump(p[0], p[1], 0.3 * s, -0.1, 0.06);
                    [(0.06 * s * b) as f32, (0.04 * b) as f32, (0.02 * b) as f32]
                })
                .collect()
        };
        deltas[1] = side(1.0);
        deltas.insert(2, side(-1.0));
        names[1] = "smile_L".into();
        names.insert(2, "smile_R".into());
        for (f, w) in weights.iter_mut().enumerate() {
            w.insert(2, 1.0 - f as f32 / 4.0);
        }
    }
    let mirrored = EncodeOptions {
        control_points: Some(12),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // A face's left and right targets moving together, as a capture's blinks do: target
    // 2's track is target 1's within a few weight steps, so TRAK codes it relative to its
    // partner (scheme 2, §4.7). Tracks are irregular, as captured ones are: a fixed
    // generator's steps, not a curve the extrapolating predictors would follow.
    let partners = fxz::synth::mini_partnered(40, 0.004);
    let paired = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.002),
        ..Default::default()
    };
    // Every vertex a control point, at a fine budget: PARM carries each displacement, and
    // scheme 3 predicts it from the parallelograms of the vertices decoded around it as
    // well as from the nearest (§4.6).
    let (w, h) = (16usize, 12usize);
    let mut sheet = fxz::synth::mini(false);
    sheet.rest = (0..h)
        .flat_map(|j| {
            (0..w).map(move |i| {
                let (u, v) = (
                    i as f64 / (w - 1) as f64 - 0.5,
                    j as f64 / (h - 1) as f64 - 0.5,
                );
                [u, v, 0.3 - 0.4 * (u * u + v * v)]
            })
        })
        .collect();
    sheet.triangles = (0..h - 1)
        .flat_map(|j| {
            (0..w - 1).flat_map(move |i| {
                let a = (j * w + i) as u32;
                let w = w as u32;
                [[a, a + 1, a + 1 + w], [a, a + 1 + w, a + w]]
            })
        })
        .collect();
    let rest = sheet.rest.clone();
    if let Content::Targets { deltas, .. } = &mut sheet.content {
        *deltas = (0..3)
            .map(|k| {
                rest.iter()
                    .map(|p| {
                        let (u, v) = (p[0], p[1]);
                        let b = bump(u, v, 0.3 * (k as f64 - 1.0), 0.1, 0.08);
                        [
                            (0.05 * b * v) as f32,
                            (0.08 * b) as f32,
                            (0.03 * b * u) as f32,
                        ]
                    })
                    .collect()
            })
            .collect();
    }
    // Default weights (POSE, §4.13): the pose the mesh shows without its animation.
    let mut posed = fxz::synth::mini(false);
    if let Content::Targets {
        default_weights, ..
    } = &mut posed.content
    {
        *default_weights = vec![0.25, 0.0, -0.5];
    }
    let pose = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        max_error: Some(0.002),
        ..Default::default()
    };
    let dense = EncodeOptions {
        control_points: Some(w * h),
        fixed: fxz::encode::FixedChoice::None,
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.0005),
        ..Default::default()
    };
    // The sheet's targets made mirror-symmetric about u = 0 (its grid is): a left bump, its
    // mirror image on the right (so the encoder finds the mirror, §8), and a bump in the
    // middle that is its own mirror image, its x displacement odd in u. Scheme 4 predicts
    // the middle one's right half from its left half's reflection (§4.6).
    let mut symmetric = sheet.clone();
    if let Content::Targets { deltas, .. } = &mut symmetric.content {
        let field = |cu: f64, s: f64| -> Vec<[f32; 3]> {
            rest.iter()
                .map(|p| {
                    let (u, v) = (p[0], p[1]);
                    let b = bump(u, v, cu, 0.1, 0.08);
                    [
                        (0.05 * b * (u - cu) * s) as f32,
                        (0.08 * b) as f32,
                        (0.03 * b * v) as f32,
                    ]
                })
                .collect()
        };
        *deltas = vec![field(-0.3, 1.0), field(0.3, 1.0), field(0.0, 1.0)];
    }
    // Rivets: a rough 3 × 3 patch beside the face and four copies of it, moved by offsets
    // that are not multiples of any grid step, never moving (REST's copies, §4.3).
    let mut rivets = fxz::synth::mini(false);
    let rivet: Vec<[f64; 3]> = (0..9)
        .map(|i| {
            let (x, y) = ((i % 3) as f64, (i / 3) as f64);
            [
                0.6 + 0.031 * x,
                0.2 + 0.027 * y,
                ((i * 7) % 5) as f64 * 0.009,
            ]
        })
        .collect();
    for (k, at) in [
        [0.0, 0.0, 0.0],
        [0.1137, -0.0213, 0.0071],
        [0.0529, -0.3317, 0.0123],
        [-1.3711, 0.0419, -0.0057],
        [-1.2573, -0.3021, 0.0191],
    ]
    .into_iter()
    .enumerate()
    {
        let first = rivets.vertex_count() as u32;
        for p in &rivet {
            rivets.rest.push([p[0] + at[0], p[1] + at[1], p[2] + at[2]]);
        }
        for y in 0..2u32 {
            for x in 0..2u32 {
                let v = first + 3 * y + x;
                // The third copy triangulated the other way, as exporters leave them.
                if k == 2 {
                    rivets.triangles.push([v, v + 1, v + 3]);
                    rivets.triangles.push([v + 1, v + 4, v + 3]);
                } else {
                    rivets.triangles.push([v, v + 1, v + 4]);
                    rivets.triangles.push([v, v + 4, v + 3]);
                }
            }
        }
    }
    if let Content::Targets { deltas, .. } = &mut rivets.content {
        for d in deltas.iter_mut() {
            d.resize(rivets.rest.len(), [0.0; 3]);
        }
    }
    let riveted = EncodeOptions {
        control_points: Some(4),
        mode: Some(Mode::Expressions),
        basis: BasisKind::Implicit,
        max_error: Some(0.0005),
        ..Default::default()
    };
    vec![
        ("expr_rest_copies", rivets, riveted),
        (
            "expr_symmetric_parameters",
            symmetric,
            EncodeOptions {
                max_error: Some(0.0001),
                ..dense.clone()
            },
        ),
        ("expr_mesh_parameters", sheet, dense),
        ("expr_weight_partners", partners, paired),
        ("expr_mirror_targets", mirror, mirrored),
        ("expr_time_grid", clips, grid),
        ("frames_references", twice, repeated),
        ("frames_ctrl_roles", fxz::synth::mini(true), roles),
        ("expr_motion_targets", motion, poses),
        ("frames_lattice", lattice, lossless),
        ("frames_thin_triangle", d, thin),
        ("expr_seams_step_explicit", a, seams),
        ("frames_barycentric_ks_isolated", b, energy),
        ("expr_no_track", c, no_track),
        ("expr_pose", posed, pose),
    ]
}

/// HEAD's counts (spec §4.1: V, n, T, m, nF, K, F, varints after the four code bytes) and
/// the offset of the bytes after them.
fn head_counts(p: &[u8]) -> ([u64; 7], usize) {
    let mut r = fxz::quant::Reader::new(p, 0, "HEAD");
    r.bytes(4).expect("HEAD's codes");
    let c = std::array::from_fn(|_| r.varint().expect("a HEAD count"));
    (c, r.offset() as usize)
}

fn head_count(p: &[u8], field: usize) -> u64 {
    head_counts(p).0[field]
}

/// HEAD's payload with count `field` (0 V … 6 F) set to `value`, every other field kept.
fn head_with(p: &[u8], field: usize, value: u64) -> Vec<u8> {
    let (mut c, end) = head_counts(p);
    c[field] = value;
    let mut out = p[..4].to_vec();
    for v in c {
        fxz::quant::put_varint(&mut out, v);
    }
    out.extend_from_slice(&p[end..]);
    out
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
        s.push(fxz::format::container::SectionOut {
            tag,
            required,
            payload: b"future".to_vec(),
            compression: fxz::format::container::Compression::None,
        })
    })
}

fn rebuild(
    bytes: &[u8],
    f: impl FnOnce(&mut Vec<fxz::format::container::SectionOut>),
) -> fxz::Result<Vec<u8>> {
    let secs = fxz::format::container::read_all(bytes, &fxz::Limits::default())?;
    let mut out: Vec<fxz::format::container::SectionOut> = secs
        .into_iter()
        .map(|s| fxz::format::container::SectionOut {
            tag: s.tag,
            required: s.required,
            compression: if s.tag == *b"HEAD" {
                fxz::format::container::Compression::None
            } else {
                fxz::format::container::Compression::Zstd
            },
            payload: s.payload,
        })
        .collect();
    f(&mut out);
    fxz::format::container::write(&out)
}

/// A section as its table entry describes it, for writing files that break one rule.
#[derive(Clone)]
struct Raw {
    tag: [u8; 4],
    /// Bit 0 REQUIRED, bit 1 zstd (then `raw_len` is written).
    flags: u8,
    stored: Vec<u8>,
    raw_len: u64,
}

/// A file's sections, decompressed (coding 0).
fn raw_sections(bytes: &[u8]) -> fxz::Result<Vec<Raw>> {
    Ok(
        fxz::format::container::read_all(bytes, &fxz::Limits::default())?
            .into_iter()
            .map(|s| Raw {
                tag: s.tag,
                flags: u8::from(s.required),
                raw_len: s.payload.len() as u64,
                stored: s.payload,
            })
            .collect(),
    )
}

/// Header, table and data written field by field from the spec (§2), with correct CRCs.
/// The file of `plain`'s sections after `f` edits them (a copy; `plain` is kept).
fn edited(plain: &[Raw], f: &dyn Fn(&mut Vec<Raw>)) -> Vec<u8> {
    let mut r = plain.to_vec();
    f(&mut r);
    raw_file(&r)
}

fn raw_file(sections: &[Raw]) -> Vec<u8> {
    let mut table = Vec::new();
    for s in sections {
        table.extend_from_slice(&s.tag);
        table.push(s.flags);
        fxz::quant::put_varint(&mut table, s.stored.len() as u64);
        if s.flags & 2 != 0 {
            fxz::quant::put_varint(&mut table, s.raw_len);
        }
        table.extend_from_slice(&crc32fast::hash(&s.stored).to_le_bytes());
    }
    let mut out = Vec::new();
    out.extend_from_slice(&fxz::format::container::MAGIC);
    out.extend_from_slice(&2u16.to_le_bytes());
    // Minor version 2 where REST has copies, else 1 where the file has POSE (spec Appendix
    // A), as the writer does.
    let copies = sections
        .iter()
        .any(|s| &s.tag == b"REST" && s.stored.first().is_some_and(|&k| (4..8).contains(&k)));
    let minor = if copies {
        2
    } else {
        u16::from(sections.iter().any(|s| &s.tag == b"POSE"))
    };
    out.extend_from_slice(&minor.to_le_bytes());
    out.extend_from_slice(&(table.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&table).to_le_bytes());
    let hc = crc32fast::hash(&out[..20]);
    out.extend_from_slice(&hc.to_le_bytes());
    out.extend_from_slice(&table);
    for s in sections {
        out.extend_from_slice(&s.stored);
    }
    out
}
