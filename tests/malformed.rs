//! Hostile input: every prefix and every single-bit flip of every valid spec vector and of an
//! encoded synthetic face gives `Err` (or, for a flip no check can see, a valid decode), never
//! a panic. Flips are also made *inside* decompressed payloads with checksums recomputed, so
//! the parsers behind the CRCs are exercised too. A counting allocator checks that peak
//! allocation stays within what the (tightened) `Limits` allow.

use fxz::format::container::{Compression, SectionOut, read_all, write};
use fxz::{Decoder, Limits};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts bytes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = CURRENT.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        CURRENT.fetch_sub(l.size(), Ordering::Relaxed);
        // SAFETY: p was allocated by System with layout l.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Tests share the allocation counters, so they run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// Tight limits: 4 MiB decompressed, 2^18 dense elements, 32 MiB charged per open.
fn limits() -> Limits {
    Limits {
        max_decompressed_bytes: 4 << 20,
        max_dense_elements: 1 << 18,
        max_memory_bytes: 32 << 20,
        ..Limits::default()
    }
}

/// Allocation budget implied by `limits()` for inputs of at most 64 KiB: the input copy, the
/// decompressed payloads (twice: the zstd output and its copy), what the open is charged for
/// (model and decoder arrays, `max_memory_bytes`), and solver work space proportional to the
/// dense arrays.
const PEAK_BUDGET: usize = 64 * 1024 + 2 * (4 << 20) + (32 << 20) + 8 * 8 * (1 << 18);

fn try_decode(bytes: &[u8]) -> bool {
    let before = CURRENT.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let ok = match Decoder::with_limits(bytes, limits()) {
        Ok(d) => {
            let mut out = vec![0.0f32; d.vertex_count() * 3];
            for f in 0..d.frame_count() {
                d.decode_frame(f, &mut out).unwrap();
            }
            let _ = d.sample(0.1, &mut out);
            true
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            false
        }
    };
    let peak = PEAK.load(Ordering::Relaxed) - before;
    assert!(
        peak <= PEAK_BUDGET,
        "peak allocation {peak} exceeds the budget {PEAK_BUDGET}"
    );
    ok
}

fn vectors() -> Vec<(String, Vec<u8>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("spec/vectors");
    let mut v = Vec::new();
    for name in [
        "expr_implicit_residual",
        "expr_stored",
        "frames_implicit",
        "frames_stored_residual",
        "frames_lattice",
        "expr_motion_targets",
    ] {
        v.push((
            name.to_string(),
            std::fs::read(dir.join(format!("{name}.fxz"))).unwrap(),
        ));
    }
    v
}

#[test]
fn every_prefix_fails_cleanly() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (name, bytes) in vectors() {
        assert!(try_decode(&bytes), "{name} must decode");
        for len in 0..bytes.len() {
            assert!(
                !try_decode(&bytes[..len]),
                "{name}: prefix of {len} bytes decoded"
            );
        }
    }
}

#[test]
fn every_bit_flip_is_caught_or_harmless() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut files = vectors();
    #[cfg(feature = "encoder")]
    {
        let a = fxz::synth::face();
        let opts = fxz::encode::EncodeOptions {
            control_points: Some(32),
            max_error: Some(0.005),
            ..Default::default()
        };
        files.push((
            "synthetic face".into(),
            fxz::encode::encode(&a, &opts, |_| {}).unwrap().0,
        ));
    }
    for (name, bytes) in files {
        let mut caught = 0;
        for i in 0..bytes.len() * 8 {
            let mut b = bytes.clone();
            b[i / 8] ^= 1 << (i % 8);
            if !try_decode(&b) {
                caught += 1;
            }
        }
        // Every byte is under a CRC, so every flip must be caught.
        assert_eq!(caught, bytes.len() * 8, "{name}: some bit flips decoded");
    }
}

#[test]
fn payload_bit_flips_behind_valid_checksums_never_panic() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (name, bytes) in vectors() {
        let secs = read_all(&bytes, &Limits::default()).unwrap();
        let mut decoded = 0;
        let mut total = 0;
        for s in 0..secs.len() {
            for bit in 0..secs[s].payload.len() * 8 {
                let file = rewrite(&secs, |k, _, p| {
                    if k == s {
                        p[bit / 8] ^= 1 << (bit % 8);
                    }
                });
                total += 1;
                if try_decode(&file) {
                    decoded += 1;
                }
            }
        }
        eprintln!("{name}: {total} payload flips, {decoded} still decode (flips in values)");
        assert!(decoded < total, "{name}: structural flips must be rejected");
    }
}

#[test]
fn hostile_counts_are_rejected_before_allocation() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_, bytes) = vectors().remove(0);
    let secs = read_all(&bytes, &Limits::default()).unwrap();
    // HEAD's counts (spec §4.1): V 0, n 1, T 2, m 3, nF 4, K 5, F 6.
    for (field, value) in [
        (0usize, u64::from(u32::MAX)),
        (1, 3_999_999),
        (2, 7_999_999),
        (3, 4096),
        (6, 999_999),
        (5, 4096),
        (0, 1 << 32),
    ] {
        let out: Vec<SectionOut> = secs
            .iter()
            .map(|x| {
                let mut p = x.payload.clone();
                if &x.tag == b"HEAD" {
                    p = head_with(&p, field, value);
                }
                SectionOut {
                    tag: x.tag,
                    required: x.required,
                    payload: p,
                    compression: Compression::Zstd,
                }
            })
            .collect();
        let file = write(&out).unwrap();
        assert!(
            !try_decode(&file),
            "HEAD count {field} = {value} was accepted"
        );
    }
}

#[test]
fn hostile_templates_fail_cleanly() {
    // `fxz decode --template` parses a user-given glb: every prefix, and a JSON that lies
    // about the vertex count, give an error, not a panic.
    let a = fxz::synth::mini(false);
    let fxz::io::Content::Targets { deltas, .. } = &a.content else {
        unreachable!()
    };
    let glb = fxz::io::glb::from_animation(&a).unwrap();
    let opts = fxz::io::gltf::Options::default();
    let ok = fxz::io::gltf::replace_targets(&glb, "t.glb", &opts, deltas).unwrap();
    let back = fxz::io::gltf::parse(&ok, None, "back.glb", &opts).unwrap();
    let fxz::io::Content::Targets { deltas: d2, .. } = &back.content else {
        panic!("targets expected")
    };
    assert_eq!(
        d2, deltas,
        "replacing the targets by themselves changes nothing"
    );
    for k in 0..glb.len() {
        assert!(fxz::io::gltf::replace_targets(&glb[..k], "t.glb", &opts, deltas).is_err());
    }
    // The POSITION accessor's count set to 2^62.
    let l = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + l]).unwrap();
    json["accessors"][0]["count"] = serde_json::json!(1u64 << 62);
    // The BIN chunk's payload starts after its 8-byte chunk header.
    let bad = fxz::io::glb::container(&json, &glb[20 + l + 8..]).unwrap();
    let e = fxz::io::gltf::replace_targets(&bad, "t.glb", &opts, deltas).unwrap_err();
    assert!(e.to_string().contains("vertices"), "{e}");
}

#[test]
fn the_memory_budget_is_charged_before_allocation() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // HEAD: V and n = 2,000,000, within the vertex limit; the arrays an open would build for
    // them exceed the default 1 GiB budget.
    let name = vectors().remove(0).0;
    let file = with_payload(&name, b"HEAD", |p| {
        *p = head_with(&head_with(p, 0, 2_000_000), 1, 2_000_000);
    });
    let before = CURRENT.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let e = Decoder::new(&file).err().expect("refused");
    assert!(e.to_string().contains("memory"), "{e}");
    // Without the budget, the range-coded MESH cannot hold that many symbols: still refused
    // before the arrays exist.
    let open = Limits {
        max_memory_bytes: u64::MAX,
        ..Limits::default()
    };
    let e = Decoder::with_limits(&file, open).err().expect("refused");
    assert!(e.to_string().contains("cannot hold"), "{e}");
    let peak = PEAK.load(Ordering::Relaxed) - before;
    assert!(peak < 1 << 20, "{peak} bytes allocated before refusing");
}

/// A file of `secs` with each payload passed through `edit(index, tag, payload)`, stored
/// uncompressed behind valid checksums.
fn rewrite(
    secs: &[fxz::format::container::SectionIn],
    edit: impl Fn(usize, &[u8; 4], &mut Vec<u8>),
) -> Vec<u8> {
    let out: Vec<SectionOut> = secs
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let mut p = x.payload.clone();
            edit(k, &x.tag, &mut p);
            SectionOut {
                tag: x.tag,
                required: x.required,
                payload: p,
                compression: Compression::None,
            }
        })
        .collect();
    write(&out).unwrap()
}

/// The named vector with the payload of section `tag` edited.
/// HEAD's payload with count `field` (0 V … 6 F, varints after four code bytes; spec §4.1)
/// set to `value`, every other field kept.
fn head_with(p: &[u8], field: usize, value: u64) -> Vec<u8> {
    let mut r = fxz::quant::Reader::new(p, 0, "HEAD");
    r.bytes(4).unwrap();
    let mut c: [u64; 7] = std::array::from_fn(|_| r.varint().unwrap());
    c[field] = value;
    let mut out = p[..4].to_vec();
    for v in c {
        fxz::quant::put_varint(&mut out, v);
    }
    out.extend_from_slice(&p[r.offset() as usize..]);
    out
}

fn with_payload(name: &str, tag: &[u8; 4], edit: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
    let bytes = vectors().into_iter().find(|(n, _)| n == name).unwrap().1;
    let secs = read_all(&bytes, &Limits::default()).unwrap();
    rewrite(&secs, |_, t, p| {
        if t == tag {
            edit(p)
        }
    })
}

#[test]
fn huge_steps_and_gaps_are_format_errors_not_overflows() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // A parameter step of 1e300: every integer is finite, the values are not.
    let f = with_payload("frames_implicit", b"PARM", |p| {
        p[..8].copy_from_slice(&1e300f64.to_le_bytes())
    });
    let e = Decoder::new(&f).err().expect("refused").to_string();
    assert!(e.contains("beyond 2^64"), "{e}");
    // A fixed-vertex gap of i64::MAX (CTRL kind 0: the kind byte, four 1-byte handle deltas,
    // then the gaps): the running sum overflows, which must be an error in debug builds too.
    let f = with_payload("frames_implicit", b"CTRL", |p| {
        assert_eq!(p[0], 0, "frames_implicit's CTRL lists its control points");
        let mut v = vec![0xffu8; 8];
        v.push(0x7f);
        p.splice(5..6, v);
    });
    let e = Decoder::new(&f).err().expect("refused").to_string();
    assert!(e.contains("fixed vertex 0"), "{e}");
}

#[test]
fn the_implicit_factor_is_refused_beyond_the_budget_before_it_is_built() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (name, bytes) = vectors()
        .into_iter()
        .find(|(_, b)| {
            fxz::decode::parse(b, &Limits::default())
                .is_ok_and(|(m, _)| m.basis_kind == fxz::format::BasisKind::Implicit)
        })
        .expect("an implicit-basis vector");
    let (model, _) = fxz::decode::parse(&bytes, &Limits::default()).unwrap();
    let rest = fxz::decode::rest_positions(&model);
    assert!(fxz::decode::model_basis_within(&model, &rest, &Limits::default()).is_ok());
    // Halve the budget until the factor no longer fits: the refusal names the factor and
    // the fill the symbolic analysis predicted, which exceeds the budget.
    let mut budget = 1u64 << 30;
    let e = loop {
        budget /= 2;
        assert!(budget > 0, "{name}: the factor was never refused");
        let l = Limits {
            max_memory_bytes: budget,
            ..Limits::default()
        };
        if let Err(e) = fxz::decode::model_basis_within(&model, &rest, &l) {
            break e;
        }
    };
    match &e {
        fxz::Error::LimitExceeded {
            what, requested, ..
        } => {
            assert!(what.contains("sparse factor"), "{e}");
            assert!(*requested > budget, "{e}");
        }
        _ => panic!("{e}"),
    }
}
