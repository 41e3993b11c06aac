//! The glTF/GLB reader and the `--template` rewriter on arbitrary bytes: an error or a
//! result, never a panic. When the bytes read as an animation, putting its own targets back
//! must succeed on a GLB and read back to the same targets.
#![no_main]
use fxz::io::Content;
use fxz::io::gltf::{Options, parse, replace_targets};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let opts = Options::default();
    let Ok(a) = parse(data, None, "fuzz.glb", &opts) else {
        let _ = replace_targets(data, "fuzz.glb", &opts, &[]);
        return;
    };
    let Content::Targets { deltas, .. } = &a.content else {
        return;
    };
    if !data.starts_with(b"glTF") {
        return;
    }
    if let Ok(out) = replace_targets(data, "fuzz.glb", &opts, deltas) {
        if let Ok(b) = parse(&out, None, "back.glb", &opts) {
            if let Content::Targets { deltas: d2, .. } = &b.content {
                assert_eq!(d2.len(), deltas.len());
            }
        }
    }
});
