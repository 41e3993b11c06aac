//! Times the pieces of one basis solve (development aid): `cargo run --release --example prof_basis`.
use fxz::mesh::operator::{Energy, energy_matrix};
use fxz::mesh::{Surface, WeldOptions};
use fxz::solve::{BasisSolver, Constraints};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5000);
    let w = (n as f64).sqrt() as usize;
    let mut v = Vec::new();
    for j in 0..w {
        for i in 0..w {
            v.push([i as f64, j as f64, ((i as f64) * 0.1).sin()]);
        }
    }
    let mut t = Vec::new();
    for j in 0..w - 1 {
        for i in 0..w - 1 {
            let a = (j * w + i) as u32;
            t.push([a, a + 1, a + 1 + w as u32]);
            t.push([a, a + 1 + w as u32, a + w as u32]);
        }
    }
    let s = Surface::weld(
        &v,
        &t,
        &[],
        WeldOptions {
            disabled: true,
            ..Default::default()
        },
    )
    .unwrap();
    let t0 = Instant::now();
    let q = energy_matrix(&s, Energy::default());
    println!("assemble {:?} nnz {}", t0.elapsed(), q.nnz());
    let t0 = Instant::now();
    let solver = BasisSolver::from_matrix(q).unwrap();
    println!("symbolic {:?}", t0.elapsed());
    let nn = s.vertex_count();
    let m: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(47);
    let c = Constraints {
        handles: (0..m).map(|k| (k * nn / m) as u32).collect(),
        fixed: vec![],
    };
    for _ in 0..3 {
        let t0 = Instant::now();
        let _b = solver.basis(&s, &c).unwrap();
        println!("basis m{m} {:?}", t0.elapsed());
    }
}
