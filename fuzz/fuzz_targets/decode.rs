//! Decoder::new on arbitrary bytes, then every frame, a sample and (expressions) a blend.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = fxz::Limits { max_decompressed_bytes: 16 << 20, max_dense_elements: 1 << 20, ..Default::default() };
    if let Ok(d) = fxz::Decoder::with_limits(data, limits) {
        let mut out = vec![0.0f32; d.vertex_count() * 3];
        for f in 0..d.frame_count().min(64) {
            let _ = d.decode_frame(f, &mut out);
        }
        let _ = d.sample(0.5, &mut out);
        let w = vec![0.5f32; d.target_count()];
        let _ = d.blend(&w, &mut out);
    }
});
