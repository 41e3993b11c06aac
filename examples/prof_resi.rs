//! Development aid: a file's residual re-coded with parts of RESI's scheme switched off, and
//! (expressions mode, given the source) where its integers are non-zero by how far the source
//! target moves the vertex: `cargo run --release --example prof_resi FILE.fxz [SOURCE.glb]`.
//! The reader numbers welded vertices in output order, so the re-coding follows that
//! numbering's traversal and differs from the file's section by a few percent.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let path = a.get(1).ok_or("usage: prof_resi FILE.fxz [SOURCE.glb]")?;
    let bytes = std::fs::read(path)?;
    let dec = fxz::Decoder::new(&bytes)?;
    let m = dec.file_model();
    let r = m.residual.as_ref().ok_or("no residual")?;
    let n = m.welded_count();
    let frames = m.mode == fxz::format::Mode::Frames;
    for (t, sp) in [(false, true), (true, true), (true, false)] {
        println!(
            "frames {frames} temporal ctx {t} spatial {sp}: {} B",
            recode(n, m.columns(), &r.q, &m.triangles, frames, t, sp)
        );
    }
    if frames || a.len() < 3 {
        return Ok(());
    }
    let anim = fxz::io::read(std::path::Path::new(&a[2]), None)?;
    let rep = dec.welded_representatives();
    let fxz::io::Content::Targets { deltas, .. } = &anim.content else {
        return Err("not targets".into());
    };
    let k = deltas.len();
    // Buckets of |delta| in residual steps: 0, <0.5, <2, <8, ≥8.
    let mut cnt = [[0usize; 2]; 5];
    for j in 0..k {
        for w in 0..n {
            let d = deltas[j][rep[w] as usize];
            let norm = (d.iter().map(|x| (*x as f64).powi(2)).sum::<f64>()).sqrt() / r.step;
            let b = if norm == 0.0 {
                0
            } else if norm < 0.5 {
                1
            } else if norm < 2.0 {
                2
            } else if norm < 8.0 {
                3
            } else {
                4
            };
            let nz = (0..3).any(|ax| r.q[(j * n + w) * 3 + ax] != 0);
            cnt[b][usize::from(nz)] += 1;
        }
    }
    println!(
        "step {:.3e}; |delta| in steps: [zero, nonzero residual] per bucket 0 | <0.5 | <2 | <8 | >=8",
        r.step
    );
    for (b, c) in cnt.iter().enumerate() {
        println!("bucket {b}: {c:?}");
    }
    Ok(())
}

/// RESI's coding (spec §4.8), parts switchable: y = q − (previous column's q in frames
/// mode), predicted (when `spatial`) by the rounded mean of y over decoded neighbours;
/// context = activity bucket × previous-axis magnitude (× previous column's x magnitude
/// when `temporal`).
pub fn recode(
    n: usize,
    cols: usize,
    q: &[i64],
    triangles: &[[u32; 3]],
    frames: bool,
    temporal: bool,
    spatial: bool,
) -> usize {
    use fxz::entropy::{Encoder, models};
    let (order, _parent) = fxz::format::traversal_order(n, triangles);
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in triangles {
        for r in 0..3 {
            adj[t[r] as usize].push(t[(r + 1) % 3]);
            adj[t[(r + 1) % 3] as usize].push(t[r]);
        }
    }
    for l in &mut adj {
        l.sort_unstable();
        l.dedup();
    }
    let mut e = Encoder::new();
    let mut m = models(7 * 4 * 3);
    let mut prev_x = vec![0i64; 3 * n];
    let mut cur = vec![0i64; 3 * n];
    let mut y = vec![0i64; 3 * n];
    let mag = |x: i64| x.unsigned_abs().min(2) as usize;
    for c in 0..cols {
        let col = &q[c * n * 3..(c + 1) * n * 3];
        for i in 0..3 * n {
            y[i] = col[i]
                - if frames && c > 0 {
                    q[(c - 1) * n * 3 + i]
                } else {
                    0
                };
        }
        let mut done = vec![false; n];
        for &v in &order {
            let v = v as usize;
            for a in 0..3 {
                let (mut s, mut sa, mut k) = (0i64, 0u64, 0i64);
                for &w in &adj[v] {
                    if done[w as usize] {
                        s += y[3 * w as usize + a];
                        sa += y[3 * w as usize + a].unsigned_abs();
                        k += 1;
                    }
                }
                let pred = if k == 0 || !spatial {
                    0
                } else {
                    (2 * s + k).div_euclid(2 * k)
                };
                let k = k as u64;
                let act = if k == 0 {
                    6
                } else if sa == 0 {
                    0
                } else if 2 * sa <= k {
                    1
                } else if sa <= k {
                    2
                } else if sa <= 2 * k {
                    3
                } else if sa <= 4 * k {
                    4
                } else {
                    5
                };
                let ac = if a == 0 { 3 } else { mag(cur[3 * v + a - 1]) };
                let tc = if temporal { mag(prev_x[3 * v + a]) } else { 0 };
                let x = y[3 * v + a] - pred;
                e.int(&mut m[(tc * 7 + act) * 4 + ac], x);
                cur[3 * v + a] = x;
            }
            done[v] = true;
        }
        std::mem::swap(&mut cur, &mut prev_x);
    }
    e.finish().len()
}
