//! Time to build a target face's basis at the paper's Table 1 sizes (755, 2,362 and 5,226
//! vertices; 2.5 s, 6.2 s and 17.1 s in the paper), on ICT-FaceKit's neutral face decimated to
//! those vertex counts with meshoptimizer's simplifier:
//! `cargo run --release --example table1 [M]` (M control points, default 47, by farthest-point
//! sampling). Needs `../shared/corpora/ict-facekit/`.
use fxz::mesh::{Surface, WeldOptions};
use fxz::solve::select::farthest_points;
use fxz::solve::{BasisSolver, Constraints};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let m: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(47);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/corpora/ict-facekit/generic_neutral_mesh.obj");
    let mesh = fxz::io::obj::read(&path)?;
    let full = Surface::weld(
        &mesh.positions,
        &mesh.triangles,
        &[],
        WeldOptions::default(),
    )?;
    // The face skin alone: the component with the most vertices.
    let (comp, count) = full.components();
    let mut sizes = vec![0usize; count];
    comp.iter().for_each(|&c| sizes[c as usize] += 1);
    let skin = (0..count).max_by_key(|&c| sizes[c]).unwrap_or(0) as u32;
    let keep: Vec<[u32; 3]> = full
        .triangles
        .iter()
        .filter(|t| comp[t[0] as usize] == skin)
        .copied()
        .collect();
    println!(
        "ICT-FaceKit skin: {} vertices, {m} control points",
        sizes[skin as usize]
    );
    println!(
        "{:>8} {:>10} {:>10} {:>10}  paper",
        "vertices", "factor s", "solve s", "total s"
    );
    let pos32: Vec<f32> = full
        .positions
        .iter()
        .flat_map(|p| p.map(|x| x as f32))
        .collect();
    // SAFETY: [f32] viewed as its bytes: same length in bytes, alignment 1, no padding.
    let bytes = unsafe { std::slice::from_raw_parts(pos32.as_ptr().cast::<u8>(), pos32.len() * 4) };
    let adapter = meshopt::VertexDataAdapter::new(bytes, 12, 0)?;
    let flat: Vec<u32> = keep.iter().flatten().copied().collect();
    for (want, paper) in [(755usize, 2.5), (2362, 6.2), (5226, 17.1)] {
        // Bisect the triangle target until the kept vertex count is within 1 % of `want`.
        let (mut lo, mut hi) = (want / 4, flat.len() / 3);
        let mut mesh = None;
        for _ in 0..40 {
            let mid = (lo + hi) / 2;
            let s = meshopt::simplify(
                &flat,
                &adapter,
                mid * 3,
                1.0,
                meshopt::SimplifyOptions::LockBorder,
                None,
            );
            let (pos, tris) = compact(&full.positions, &s);
            let got = pos.len();
            mesh = Some((pos, tris));
            if got.abs_diff(want) * 100 <= want {
                break;
            }
            if got < want {
                lo = mid + 1;
            } else {
                hi = mid.saturating_sub(1);
            }
        }
        let Some((pos, tris)) = mesh else { continue };
        let surf = Surface::weld(
            &pos,
            &tris,
            &[],
            WeldOptions {
                disabled: true,
                ..Default::default()
            },
        )?;
        let handles = farthest_points(&surf, &[], Vec::new(), m);
        let t0 = Instant::now();
        let solver = BasisSolver::new(&surf, Default::default())?;
        let t1 = Instant::now();
        let basis = solver.basis(
            &surf,
            &Constraints {
                handles,
                fixed: Vec::new(),
            },
        )?;
        let t2 = Instant::now();
        std::hint::black_box(&basis);
        println!(
            "{:>8} {:>10.4} {:>10.4} {:>10.4}  {paper} s",
            surf.vertex_count(),
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t2 - t0).as_secs_f64()
        );
    }
    Ok(())
}

/// The vertices an index buffer uses, renumbered in order of first use.
fn compact(positions: &[[f64; 3]], indices: &[u32]) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut id = vec![u32::MAX; positions.len()];
    let mut pos = Vec::new();
    let tris = indices
        .chunks_exact(3)
        .map(|t| {
            [0, 1, 2].map(|k| {
                let v = t[k] as usize;
                if id[v] == u32::MAX {
                    id[v] = pos.len() as u32;
                    pos.push(positions[v]);
                }
                id[v]
            })
        })
        .collect();
    (pos, tris)
}
