//! The operator, basis and fit against libigl oracle values (`../shared/reference/`), at the
//! tolerances its README sets: L and M within 1e-9 relative, B within 1e-6, P within 1e-6.

mod common;

use fxz::basis::Basis;
use fxz::fit::Fitter;
use fxz::mesh::Surface;
use fxz::mesh::operator::{Energy, MassKind, cotangent_laplacian, mass_diagonal};
use fxz::solve::{BasisSolver, Constraints};

const CASES: &[&str] = &[
    "two_triangles",
    "tetra",
    "grid12",
    "grid12_free",
    "mediapipe_face",
    "sydney",
    "lee_perry_smith",
];

fn load(case: &str) -> Option<(std::path::PathBuf, Surface)> {
    let dir = common::shared()?.join("reference").join(case);
    let s = common::reference_surface(&dir);
    Some((dir, s))
}

#[test]
fn laplacian_matches_libigl() {
    for case in CASES {
        let Some((dir, s)) = load(case) else { return };
        let l = cotangent_laplacian(&s);
        let j = common::read_json(&dir.join("laplacian.json"));
        let trip = j["triplets_row_col_value"].as_array().unwrap();
        let max_ref = trip
            .iter()
            .map(|t| t[2].as_f64().unwrap().abs())
            .fold(0.0, f64::max);
        let mut worst = 0.0f64;
        let mut dense_ref = std::collections::HashMap::new();
        for t in trip {
            let (i, k, v) = (
                t[0].as_u64().unwrap() as usize,
                t[1].as_u64().unwrap() as usize,
                t[2].as_f64().unwrap(),
            );
            dense_ref.insert((i, k), v);
            worst = worst.max((l.get(i, k) - v).abs());
        }
        // Entries we store that libigl does not (must be zero).
        for i in 0..l.n {
            let (c, v) = l.row(i);
            for (&k, &x) in c.iter().zip(v) {
                if !dense_ref.contains_key(&(i, k as usize)) {
                    worst = worst.max(x.abs());
                }
            }
        }
        assert!(
            worst <= 1e-9 * max_ref,
            "{case}: max |L - L_ref| = {worst:e} (max |L_ref| = {max_ref})"
        );
    }
}

#[test]
fn mass_matches_libigl() {
    for case in CASES {
        let Some((dir, s)) = load(case) else { return };
        for (kind, file) in [
            (MassKind::Voronoi, "mass_voronoi.json"),
            (MassKind::Barycentric, "mass_barycentric.json"),
        ] {
            let m = mass_diagonal(&s, kind);
            let j = common::read_json(&dir.join(file));
            let r: Vec<f64> = j["diagonal"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(m.len(), r.len());
            for (i, (a, b)) in m.iter().zip(&r).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-9 * b.abs(),
                    "{case} {file}: vertex {i}: {a} vs {b}"
                );
            }
        }
    }
}

fn check_basis(case: &str, b: &Basis, reference: &serde_json::Value, what: &str) {
    let r = common::mat(reference);
    assert_eq!(r.len(), b.rows(), "{case} {what} rows");
    let mut worst = 0.0f64;
    for (i, row) in r.iter().enumerate() {
        assert_eq!(row.len(), b.cols());
        for (k, &x) in row.iter().enumerate() {
            worst = worst.max((b.get(i, k) - x).abs());
        }
    }
    assert!(worst <= 1e-6, "{case} {what}: max |B - B_ref| = {worst:e}");
}

#[test]
fn basis_matches_libigl_every_energy_and_mass() {
    for case in CASES {
        let Some((dir, s)) = load(case) else { return };
        let k2 = common::read_json(&dir.join("basis_k2.json"));
        let c = Constraints {
            handles: common::ints(&k2["H"]),
            fixed: common::ints(&k2["F"]),
        };
        for (mass, key) in [
            (MassKind::Voronoi, "voronoi"),
            (MassKind::Barycentric, "barycentric"),
        ] {
            let solver = BasisSolver::new(
                &s,
                Energy {
                    ks: 0.0,
                    kb: 1.0,
                    mass,
                },
            )
            .unwrap();
            let b = solver.basis(&s, &c).unwrap();
            check_basis(case, &b, &k2[key]["B"], &format!("k2 {key}"));
            check_constrained(case, &s, &c, mass, &k2[key]["B"], key);
            let mixed = common::read_json(&dir.join("basis_mixed.json"));
            let solver = BasisSolver::new(
                &s,
                Energy {
                    ks: 1.0,
                    kb: 1.0,
                    mass,
                },
            )
            .unwrap();
            let b = solver.basis(&s, &c).unwrap();
            check_basis(case, &b, &mixed[key]["B"], &format!("mixed {key}"));
        }
        let k1 = common::read_json(&dir.join("basis_k1.json"));
        let b = BasisSolver::new(
            &s,
            Energy {
                ks: 1.0,
                kb: 0.0,
                mass: MassKind::Voronoi,
            },
        )
        .unwrap()
        .basis(&s, &c)
        .unwrap();
        check_basis(case, &b, &k1["B"], "k1");
    }
}

#[test]
fn fit_matches_numpy_lstsq() {
    for case in CASES {
        let Some((dir, s)) = load(case) else { return };
        let f = common::read_json(&dir.join("fit.json"));
        let k2 = common::read_json(&dir.join("basis_k2.json"));
        let bref = common::mat(&k2["voronoi"]["B"]);
        let (n, m) = (bref.len(), bref[0].len());
        // Fit from the stored B, as the README prescribes.
        let b = Basis::from_row_major(n, m, bref.into_iter().flatten().collect());
        let d = common::mat(&f["D"]);
        let dm = faer::Mat::from_fn(n, 3, |i, a| d[i][a]);
        let w = mass_diagonal(&s, MassKind::Voronoi);
        for (key, weights) in [("unweighted", None), ("area_weighted", Some(&w[..]))] {
            let p = Fitter::new(&b, weights).unwrap().fit(&dm);
            let pref = common::mat(&f[key]["P"]);
            let scale = pref.iter().flatten().fold(1.0f64, |a, &x| a.max(x.abs()));
            for k in 0..m {
                for a in 0..3 {
                    let e = (p[(k, a)] - pref[k][a]).abs();
                    assert!(
                        e <= 1e-6 * scale,
                        "{case} {key}: P[{k},{a}] = {} vs {}",
                        p[(k, a)],
                        pref[k][a]
                    );
                }
            }
        }
    }
}

/// The decoder's solver (`Q_UU` alone) against the same libigl basis, and its `apply`
/// against `B · P` formed from it.
fn check_constrained(
    case: &str,
    s: &Surface,
    c: &Constraints,
    mass: MassKind,
    reference: &serde_json::Value,
    key: &str,
) {
    let e = Energy {
        ks: 0.0,
        kb: 1.0,
        mass,
    };
    let solver = fxz::solve::ConstrainedSolver::new(s, e, c).unwrap();
    check_basis(
        case,
        &solver.basis().unwrap(),
        reference,
        &format!("constrained k2 {key}"),
    );
    // Three columns of parameters: B·P by direct solves equals the product.
    let m = c.handles.len();
    let p: Vec<f64> = (0..3 * m)
        .map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.5)
        .collect();
    let bp = solver.apply(&p, 3).unwrap();
    for (i, row) in common::mat(reference).iter().enumerate() {
        for col in 0..3 {
            let want: f64 = (0..m).map(|k| row[k] * p[col * m + k]).sum();
            let got = bp[i * 3 + col];
            assert!(
                (got - want).abs() <= 1e-6,
                "{case} {key}: (B·P)[{i},{col}] {got} vs {want}"
            );
        }
    }
}
