//! Bad geometry: every error and warning class of the welded surface, on hand-made meshes
//! and on real ones, and the motion-aware weld (a closed mouth stays open).

mod common;

use fxz::Error;
use fxz::mesh::{Surface, Warning, WeldOptions};
use fxz::solve::{Constraints, build_basis};

fn square() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    (
        vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

#[test]
fn nan_coordinate_names_the_vertex() {
    let (mut v, t) = square();
    v[2][1] = f64::NAN;
    match Surface::weld(&v, &t, &[], WeldOptions::default()) {
        Err(Error::NonFiniteVertex {
            vertex: 2, axis: 1, ..
        }) => {}
        other => panic!("expected NonFiniteVertex for vertex 2, got {other:?}"),
    }
    let (v, t) = square();
    let motion = vec![[0.0f32; 3], [0.0; 3], [0.0; 3], [f32::INFINITY, 0.0, 0.0]];
    assert!(matches!(
        Surface::weld(&v, &t, &[&motion], WeldOptions::default()),
        Err(Error::NonFiniteVertex {
            vertex: 3,
            axis: 0,
            ..
        })
    ));
}

#[test]
fn out_of_range_index_names_the_face() {
    let (v, mut t) = square();
    t[1][2] = 9;
    let e = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            Error::IndexOutOfRange {
                face: 1,
                index: 9,
                vertex_count: 4
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("triangle 1"));
}

#[test]
fn zero_area_triangle_is_an_error_or_dropped_on_request() {
    let (mut v, mut t) = square();
    v.push([2.0, 0.0, 0.0]);
    t.push([0, 1, 4]); // collinear
    let e = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap_err();
    assert!(
        matches!(e, Error::ZeroAreaTriangle { face: 2, .. }),
        "{e:?}"
    );
    let s = Surface::weld(
        &v,
        &t,
        &[],
        WeldOptions {
            drop_degenerate: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(s.triangles.len(), 2);
    assert!(s.warnings.contains(&Warning::ZeroArea { face: 2 }));
    assert!(
        s.warnings
            .contains(&Warning::UnreferencedVertex { vertex: 4 })
    );
}

#[test]
fn duplicate_face_is_dropped_with_a_warning() {
    let (v, mut t) = square();
    t.push([2, 0, 1]); // same vertex set as face 0
    let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
    assert_eq!(s.triangles.len(), 2);
    assert_eq!(
        s.warnings,
        vec![Warning::DuplicateFace { face: 2, first: 0 }]
    );
}

#[test]
fn non_manifold_edges_are_reported() {
    let (mut v, mut t) = square();
    v.push([0.5, 0.5, 1.0]);
    t.push([0, 2, 4]); // third triangle on edge 0-2
    let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
    assert_eq!(s.non_manifold_edges(), vec![(0, 2, 3)]);
    assert!(s.warnings.contains(&Warning::NonManifoldEdge {
        a: 0,
        b: 2,
        faces: 3
    }));
}

#[test]
fn sydney_non_manifold_edges_detected() {
    // ../shared/reference/README.md: sydney has 10 non-manifold edges and 2 components.
    let Some(shared) = common::shared() else {
        return;
    };
    let s = common::reference_surface(&shared.join("reference/sydney"));
    assert_eq!(s.non_manifold_edges().len(), 10);
    assert_eq!(s.components().1, 2);
    assert_eq!(s.boundary_edges().len(), 7);
}

#[test]
fn unconstrained_component_is_a_clear_error() {
    let (mut v, mut t) = square();
    // A second, separate triangle with no control point.
    v.extend([[5.0, 0.0, 0.0], [6.0, 0.0, 0.0], [5.0, 1.0, 0.0]]);
    t.push([4, 5, 6]);
    let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
    let e = build_basis(
        &s,
        Default::default(),
        &Constraints {
            handles: vec![0],
            fixed: vec![],
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("component 1"), "{e}");
    let e = build_basis(
        &s,
        Default::default(),
        &Constraints {
            handles: vec![0],
            fixed: vec![0],
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("also a fixed vertex"), "{e}");
    let e = build_basis(
        &s,
        Default::default(),
        &Constraints {
            handles: vec![1, 1],
            fixed: vec![],
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("same vertex"), "{e}");
}

#[test]
fn weld_merges_seams_but_keeps_lips_apart() {
    // The synthetic face has seam copies (move together: merged) and lip copies (same rest
    // position, part when the jaw opens: kept).
    let a = fxz::synth::face();
    let motion = a.motion_arrays();
    let s = Surface::weld(&a.rest, &a.triangles, &motion, WeldOptions::default()).unwrap();
    let rest_only = Surface::weld(&a.rest, &a.triangles, &[], WeldOptions::default()).unwrap();
    assert!(s.vertex_count() < a.rest.len(), "seam copies are merged");
    assert!(
        rest_only.vertex_count() < s.vertex_count(),
        "a rest-only weld glues the lips; the motion-aware one does not"
    );
    // Welding then scattering is the identity on positions.
    let back = s.scatter(&s.positions);
    assert_eq!(back, a.rest);
    // The mouth stays a cut: the motion-aware surface has more boundary edges.
    assert!(s.boundary_edges().len() > rest_only.boundary_edges().len());
}

#[test]
fn unreferenced_vertex_gets_a_valid_basis() {
    // Regression: a vertex in no triangle had no diagonal entry in Q, so its identity row was
    // never written and the factorisation failed (seen on peer-dev/synth_face.glb).
    let (mut v, t) = square();
    v.push([3.0, 3.0, 0.0]);
    let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
    assert!(
        s.warnings
            .contains(&Warning::UnreferencedVertex { vertex: 4 })
    );
    for c in [
        Constraints {
            handles: vec![0, 4],
            fixed: vec![],
        },
        Constraints {
            handles: vec![0],
            fixed: vec![4],
        },
    ] {
        let b = build_basis(&s, Default::default(), &c).unwrap_or_else(|e| panic!("{c:?}: {e}"));
        assert_eq!(b.rows(), 5);
    }
}
