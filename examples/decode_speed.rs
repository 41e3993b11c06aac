//! Decode throughput of a .fxz file (development aid; the criterion `corpus` group measures the
//! same with statistics): `cargo run --release --example decode_speed FILE.fxz`.
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: decode_speed FILE.fxz")?;
    let bytes = std::fs::read(&path)?;
    let t = Instant::now();
    let d = fxz::Decoder::new(&bytes)?;
    let open = t.elapsed().as_secs_f64();
    let mut out = vec![0.0f32; d.vertex_count() * 3];
    let t = Instant::now();
    let reps = 50;
    for _ in 0..reps {
        d.decode_frame(d.frame_count() / 2, &mut out)?;
    }
    let one = t.elapsed().as_secs_f64() / reps as f64;
    let t = Instant::now();
    for f in 0..d.frame_count() {
        d.decode_frame(f, &mut out)?;
    }
    let clip = t.elapsed().as_secs_f64();
    // The whole clip in one call (expressions mode blends eight keys a pass over the targets).
    let mut all = vec![0.0f32; d.vertex_count() * 3 * d.frame_count()];
    let t = Instant::now();
    d.decode_range(0, d.frame_count(), &mut all)?;
    let range = t.elapsed().as_secs_f64();
    let (n, m, k) = (
        d.info().welded_count as f64,
        d.info().control_points as f64,
        d.target_count() as f64,
    );
    // Flops per frame: expressions mode blends K targets (2·3·n·K); frames mode is B·P (2·3·n·m).
    let flops = if k > 0.0 { 6.0 * n * k } else { 6.0 * n * m };
    println!(
        "{path}: open {open:.3} s ({:?} basis), one frame {:.3} ms, clip of {} frames {:.3} s = {:.0} frames/s, {:.2} GFLOP/s; decode_range of the clip {:.3} s",
        d.info().basis_kind,
        one * 1e3,
        d.frame_count(),
        clip,
        d.frame_count() as f64 / clip,
        flops * d.frame_count() as f64 / clip / 1e9,
        range
    );
    Ok(())
}
