//! The peers of `benches/ratio_table.py` (issue 9), so the comparison builds its own curves:
//!
//! - `peers morph-only IN OUT.glb`: the animation fxz reads from IN (rest pose, indices, POSITION
//!   targets, weight track, float32) as a glb, the payload both tools are given;
//! - `peers trivial IN BITS`: the trivial cache codec: every position quantised to a uniform
//!   BITS-bit grid over the animation's bounding box, the previous frame's integers
//!   subtracted, zstd -19 (the smaller of zigzag LEB128 and little-endian i32 before zstd); it
//!   decodes its own bytes and prints `bytes max_rel` (max per-vertex error over every frame,
//!   relative to the same diagonal fxz reports).
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("morph-only") if args.len() == 4 => {
            let a = fxz::io::read(Path::new(&args[2]), None)?;
            std::fs::write(&args[3], fxz::io::glb::from_animation(&a)?)?;
        }
        Some("trivial") if args.len() == 4 => {
            let a = fxz::io::read(Path::new(&args[2]), None)?;
            let bits: u32 = args[3].parse()?;
            let (bytes, max_rel) = trivial(&a, bits)?;
            println!("{bytes} {max_rel}");
        }
        _ => return Err("usage: peers morph-only IN OUT.glb | peers trivial IN BITS".into()),
    }
    Ok(())
}

fn trivial(a: &fxz::io::Animation, bits: u32) -> Result<(usize, f64), Box<dyn std::error::Error>> {
    let frames: Vec<Vec<f64>> = (0..a.frame_count()).map(|f| a.frame_positions(f)).collect();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for f in &frames {
        for p in f.chunks_exact(3) {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let levels = ((1u64 << bits) - 1) as f64;
    let step: Vec<f64> = (0..3)
        .map(|k| ((hi[k] - lo[k]) / levels).max(1e-30))
        .collect();
    let mut prev: Vec<i64> = vec![0; frames.first().map_or(0, Vec::len)];
    let (mut leb, mut le32) = (Vec::new(), Vec::new());
    let mut max_err = 0.0f64;
    for f in &frames {
        for (i, p) in f.chunks_exact(3).enumerate() {
            let mut e2 = 0.0;
            for k in 0..3 {
                let q = ((p[k] - lo[k]) / step[k]).round() as i64;
                let d = q - prev[3 * i + k];
                prev[3 * i + k] = q;
                fxz::quant::put_svarint(&mut leb, d);
                le32.extend_from_slice(&(d as i32).to_le_bytes());
                // Decoded the way its decoder would: lo + q · step, as f32.
                let x = (lo[k] + q as f64 * step[k]) as f32 as f64;
                e2 += (x - p[k]).powi(2);
            }
            max_err = max_err.max(e2.sqrt());
        }
    }
    let z = |v: &[u8]| zstd::bulk::compress(v, 19).map(|c| c.len());
    Ok((z(&leb)?.min(z(&le32)?), max_err / a.diagonal()))
}
