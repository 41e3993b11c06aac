//! The basis satisfies its own equations: `Q_UU B_U + Q_UH = 0` to near machine precision,
//! `B[H,:] = I`, `B[F,:] = 0`, and with `F = ∅` every row sums to 1 (constants reproduced).

mod common;

use fxz::basis::Basis;
use fxz::mesh::operator::{Energy, MassKind, SymSparse};
use fxz::mesh::{Surface, WeldOptions};
use fxz::solve::{BasisSolver, Constraints};

/// max |(Q B)_U| / max |Q_UH|: the relative residual of the free rows.
pub fn relative_residual(q: &SymSparse, b: &Basis, c: &Constraints) -> f64 {
    let n = q.n;
    let mut constrained = vec![false; n];
    for &v in c.handles.iter().chain(&c.fixed) {
        constrained[v as usize] = true;
    }
    let (mut worst, mut scale) = (0.0f64, 0.0f64);
    for i in 0..n {
        if constrained[i] {
            continue;
        }
        let (cols, vals) = q.row(i);
        for k in 0..b.cols() {
            let r: f64 = cols
                .iter()
                .zip(vals)
                .map(|(&j, &v)| v * b.get(j as usize, k))
                .sum();
            worst = worst.max(r.abs());
        }
        for (&j, &v) in cols.iter().zip(vals) {
            if c.handles.contains(&j) {
                scale = scale.max(v.abs());
            }
        }
    }
    worst / scale.max(f64::MIN_POSITIVE)
}

fn check(s: &Surface, c: &Constraints, e: Energy, what: &str) {
    let solver = BasisSolver::new(s, e).unwrap();
    let b = solver.basis(s, c).unwrap();
    let r = relative_residual(solver.energy(), &b, c);
    assert!(r < 1e-10, "{what}: relative residual {r:e}");
    for (k, &h) in c.handles.iter().enumerate() {
        for j in 0..b.cols() {
            assert_eq!(
                b.get(h as usize, j),
                if j == k { 1.0 } else { 0.0 },
                "{what}: B[H,:] = I"
            );
        }
    }
    for &f in &c.fixed {
        assert!(
            b.row(f as usize).iter().all(|&x| x == 0.0),
            "{what}: B[F,:] = 0"
        );
    }
    if c.fixed.is_empty() {
        for i in 0..b.rows() {
            let sum: f64 = b.row(i).iter().sum();
            assert!((sum - 1.0).abs() < 1e-9, "{what}: row {i} sums to {sum}");
        }
    }
}

#[test]
fn synthetic_face_identities_all_energies() {
    let a = fxz::synth::face();
    let s = Surface::weld(
        &a.rest,
        &a.triangles,
        &a.motion_arrays(),
        WeldOptions::default(),
    )
    .unwrap();
    let n = s.vertex_count() as u32;
    let handles: Vec<u32> = (0..24).map(|k| (k * 97 + 13) % n).collect();
    for (ks, kb) in [(0.0, 1.0), (1.0, 0.0), (1.0, 1.0)] {
        for mass in [MassKind::Voronoi, MassKind::Barycentric] {
            let e = Energy { ks, kb, mass };
            check(
                &s,
                &Constraints {
                    handles: handles.clone(),
                    fixed: vec![],
                },
                e,
                "F empty",
            );
            let fixed: Vec<u32> = (0..n)
                .filter(|v| v % 11 == 5 && !handles.contains(v))
                .collect();
            check(
                &s,
                &Constraints {
                    handles: handles.clone(),
                    fixed,
                },
                e,
                "F given",
            );
        }
    }
}

#[test]
fn reference_meshes_identities() {
    let Some(shared) = common::shared() else {
        return;
    };
    for case in [
        "grid12",
        "grid12_free",
        "mediapipe_face",
        "sydney",
        "lee_perry_smith",
    ] {
        let dir = shared.join("reference").join(case);
        let s = common::reference_surface(&dir);
        let k2 = common::read_json(&dir.join("basis_k2.json"));
        let c = Constraints {
            handles: common::ints(&k2["H"]),
            fixed: common::ints(&k2["F"]),
        };
        check(&s, &c, Energy::default(), case);
    }
}

#[test]
fn two_triangles_closed_form() {
    // README of ../shared/reference: with H = {0}, F = {2}, every energy gives (1, ½, 0, ½).
    let rest = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ];
    let s = Surface::weld(&rest, &[[0, 1, 2], [0, 2, 3]], &[], WeldOptions::default()).unwrap();
    for (ks, kb) in [(0.0, 1.0), (1.0, 0.0), (1.0, 1.0)] {
        let b = fxz::solve::build_basis(
            &s,
            Energy {
                ks,
                kb,
                mass: MassKind::Voronoi,
            },
            &Constraints {
                handles: vec![0],
                fixed: vec![2],
            },
        )
        .unwrap();
        for (i, want) in [1.0, 0.5, 0.0, 0.5].iter().enumerate() {
            assert!(
                (b.get(i, 0) - want).abs() < 1e-12,
                "ks {ks} kb {kb} vertex {i}: {}",
                b.get(i, 0)
            );
        }
    }
}
