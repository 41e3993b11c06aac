//! `include/fxz.h` is hand-written: it must declare exactly the functions the library exports,
//! with the same return codes, so a header that drifts from the code fails here.

use std::collections::BTreeSet;

fn read(p: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn names_after(text: &str, marker: &str) -> BTreeSet<String> {
    text.match_indices(marker)
        .map(|(i, _)| {
            text[i + marker.len()..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect()
        })
        .collect()
}

#[test]
fn header_declares_every_exported_function() {
    let h = read("include/fxz.h");
    let rs = read("src/lib.rs");
    let declared: BTreeSet<String> = h
        .lines()
        .filter(|l| !l.trim_start().starts_with(['*', '/', '#']))
        .flat_map(|l| names_after(l, "fxz_"))
        .map(|n| format!("fxz_{n}"))
        .collect();
    let exported: BTreeSet<String> = names_after(&rs, "extern \"C\" fn fxz_")
        .into_iter()
        .map(|n| format!("fxz_{n}"))
        .collect();
    assert!(!exported.is_empty());
    assert_eq!(declared, exported, "fxz.h and src/lib.rs disagree");
}

#[test]
fn header_codes_match_the_library() {
    let h = read("include/fxz.h");
    let consts = [
        ("FXZ_OK", fxz_ffi::FXZ_OK),
        ("FXZ_ERR_NULL", fxz_ffi::FXZ_ERR_NULL),
        ("FXZ_ERR_BUFFER", fxz_ffi::FXZ_ERR_BUFFER),
        ("FXZ_ERR_RANGE", fxz_ffi::FXZ_ERR_RANGE),
        ("FXZ_ERR_FORMAT", fxz_ffi::FXZ_ERR_FORMAT),
        ("FXZ_ERR_UNSUPPORTED", fxz_ffi::FXZ_ERR_UNSUPPORTED),
        ("FXZ_ERR_LIMIT", fxz_ffi::FXZ_ERR_LIMIT),
        ("FXZ_ERR_ARGUMENT", fxz_ffi::FXZ_ERR_ARGUMENT),
        ("FXZ_ERR_INTERNAL", fxz_ffi::FXZ_ERR_INTERNAL),
    ];
    let defines = h
        .lines()
        .filter(|l| l.starts_with("#define FXZ_") && !l.starts_with("#define FXZ_H"))
        .count();
    assert_eq!(defines, consts.len(), "every code is defined once");
    for (name, value) in consts {
        let line = h
            .lines()
            .find(|l| l.starts_with(&format!("#define {name} ")))
            .unwrap_or_else(|| panic!("{name} is not defined in fxz.h"));
        let v: String = line[format!("#define {name} ").len()..]
            .chars()
            .filter(|c| c.is_ascii_digit() || *c == '-')
            .collect();
        assert_eq!(v.parse::<i32>().unwrap(), value, "{name}");
    }
}

#[test]
fn junk_and_valid_files_through_the_abi() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../spec/vectors");
    let bytes = std::fs::read(dir.join("expr_implicit_residual.fxz")).unwrap();
    let mut dec = std::ptr::null_mut();
    // SAFETY: valid pointers and lengths, as the header requires.
    unsafe {
        assert_eq!(
            fxz_ffi::fxz_open(b"junk".as_ptr(), 4, &mut dec),
            fxz_ffi::FXZ_ERR_FORMAT
        );
        assert!(dec.is_null());
        let msg = std::ffi::CStr::from_ptr(fxz_ffi::fxz_last_error());
        assert!(!msg.to_bytes().is_empty());
        assert_eq!(
            fxz_ffi::fxz_open(bytes.as_ptr(), bytes.len(), &mut dec),
            fxz_ffi::FXZ_OK
        );
        let v = fxz_ffi::fxz_vertex_count(dec) as usize;
        let mut out = vec![0.0f32; 3 * v];
        assert_eq!(
            fxz_ffi::fxz_decode_frame(dec, 0, out.as_mut_ptr(), out.len()),
            0
        );
        let d = fxz::Decoder::new(&bytes).unwrap();
        let mut want = vec![0.0f32; 3 * v];
        d.decode_frame(0, &mut want).unwrap();
        assert_eq!(out, want, "the ABI returns the library's floats");
        assert_eq!(
            fxz_ffi::fxz_decode_frame(dec, 0, out.as_mut_ptr(), out.len() - 1),
            fxz_ffi::FXZ_ERR_BUFFER
        );
        let name = std::ffi::CStr::from_ptr(fxz_ffi::fxz_target_name(dec, 0));
        assert_eq!(name.to_str().unwrap(), d.target_names()[0]);
        // Shared between threads for reading.
        let shared = dec as usize;
        std::thread::scope(|s| {
            for f in 0..fxz_ffi::fxz_frame_count(dec) {
                s.spawn(move || {
                    let mut o = vec![0.0f32; 3 * v];
                    let r =
                        fxz_ffi::fxz_decode_frame(shared as *const _, f, o.as_mut_ptr(), o.len());
                    assert_eq!(r, 0);
                });
            }
        });
        fxz_ffi::fxz_close(dec);
    }
}
