//! Property tests on random small meshes and handle sets: the basis identities, exact
//! recovery of `P_true` from `B P_true`, weld/scatter identity, independence of vertex order,
//! quantiser bounds, and container round trips.

mod common;

use fxz::basis::Basis;
use fxz::fit::Fitter;
use fxz::mesh::operator::{Energy, MassKind};
use fxz::mesh::{Surface, WeldOptions};
use fxz::quant::{Reader, dequantize, put_svarint, quantize};
use fxz::solve::{BasisSolver, Constraints};
use proptest::prelude::*;

/// A jittered, curved (w × h) grid: always a valid, connected, non-degenerate mesh.
fn grid(w: usize, h: usize, jitter: &[f64]) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            let (dx, dy) = (
                0.3 * jitter[(2 * k) % jitter.len()],
                0.3 * jitter[(2 * k + 1) % jitter.len()],
            );
            let (x, y) = (i as f64 + dx, j as f64 + dy);
            v.push([x, y, 0.1 * (x * 0.7).sin() * (y * 0.5).cos()]);
        }
    }
    (v, quads(w, h, || false))
}

/// Two triangles for each quad of a (w × h) grid of vertices, row by row; `flip()` says, quad by
/// quad, whether it is split along its other diagonal.
fn quads(w: usize, h: usize, mut flip: impl FnMut() -> bool) -> Vec<[u32; 3]> {
    let mut t = Vec::new();
    for j in 0..h - 1 {
        for i in 0..w - 1 {
            let a = (j * w + i) as u32;
            let (b, c, d) = (a + 1, a + 1 + w as u32, a + w as u32);
            if flip() {
                t.extend([[a, b, d], [b, c, d]]);
            } else {
                t.extend([[a, b, c], [a, c, d]]);
            }
        }
    }
    t
}

fn case() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<usize>, bool, u8)> {
    (
        3usize..8,
        3usize..8,
        prop::collection::vec(-1.0f64..1.0, 16),
        prop::collection::vec(0usize..1000, 1..6),
        any::<bool>(),
        0u8..3,
    )
}

fn handles_from(n: usize, picks: &[usize]) -> Vec<u32> {
    let mut h: Vec<u32> = Vec::new();
    for &p in picks {
        let v = (p % n) as u32;
        if !h.contains(&v) {
            h.push(v);
        }
    }
    h
}

fn energy(e: u8) -> Energy {
    match e {
        0 => Energy::default(),
        1 => Energy {
            ks: 1.0,
            kb: 0.0,
            mass: MassKind::Voronoi,
        },
        _ => Energy {
            ks: 1.0,
            kb: 1.0,
            mass: MassKind::Barycentric,
        },
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn basis_identities((w, h, jit, picks, with_fixed, e) in case()) {
        let (v, t) = grid(w, h, &jit);
        let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
        let n = s.vertex_count();
        let handles = handles_from(n, &picks);
        let fixed: Vec<u32> = if with_fixed { (0..n as u32).filter(|x| x % 7 == 3 && !handles.contains(x)).collect() } else { vec![] };
        let c = Constraints { handles: handles.clone(), fixed: fixed.clone() };
        let b = BasisSolver::new(&s, energy(e)).unwrap().basis(&s, &c).unwrap();
        for (k, &hv) in handles.iter().enumerate() {
            for j in 0..b.cols() {
                prop_assert_eq!(b.get(hv as usize, j), if j == k { 1.0 } else { 0.0 });
            }
        }
        for &f in &fixed {
            prop_assert!(b.row(f as usize).iter().all(|&x| x == 0.0));
        }
        if fixed.is_empty() {
            for i in 0..n {
                let sum: f64 = b.row(i).iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-8, "row {} sums to {}", i, sum);
            }
        }
    }

    #[test]
    fn fit_recovers_p_true((w, h, jit, picks, _f, e) in case(), p in prop::collection::vec(-2.0f64..2.0, 18)) {
        let (v, t) = grid(w, h, &jit);
        let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
        let handles = handles_from(s.vertex_count(), &picks);
        let m = handles.len();
        let b = BasisSolver::new(&s, energy(e)).unwrap().basis(&s, &Constraints { handles, fixed: vec![] }).unwrap();
        let p_true = faer::Mat::from_fn(m, 3, |k, a| p[(3 * k + a) % p.len()]);
        let d = fxz::fit::basis_mat(&b) * &p_true;
        let fitted = Fitter::new(&b, None).unwrap().fit(&d);
        for k in 0..m {
            for a in 0..3 {
                prop_assert!((fitted[(k, a)] - p_true[(k, a)]).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn basis_does_not_depend_on_vertex_order((w, h, jit, picks, _f, e) in case(), seed in any::<u64>()) {
        let (v, t) = grid(w, h, &jit);
        let n = v.len();
        // A permutation from the seed (Fisher–Yates with an LCG).
        let mut perm: Vec<usize> = (0..n).collect();
        let mut x = seed | 1;
        for i in (1..n).rev() {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (x >> 33) as usize % (i + 1));
        }
        // perm[new] = old
        let mut inv = vec![0usize; n];
        for (new, &old) in perm.iter().enumerate() { inv[old] = new; }
        let v2: Vec<[f64; 3]> = perm.iter().map(|&o| v[o]).collect();
        let t2: Vec<[u32; 3]> = t.iter().map(|tr| [inv[tr[0] as usize] as u32, inv[tr[1] as usize] as u32, inv[tr[2] as usize] as u32]).collect();
        let handles = handles_from(n, &picks);
        let h2: Vec<u32> = handles.iter().map(|&hv| inv[hv as usize] as u32).collect();
        let opts = WeldOptions { disabled: true, ..Default::default() };
        let s1 = Surface::weld(&v, &t, &[], opts).unwrap();
        let s2 = Surface::weld(&v2, &t2, &[], opts).unwrap();
        let b1 = BasisSolver::new(&s1, energy(e)).unwrap().basis(&s1, &Constraints { handles, fixed: vec![] }).unwrap();
        let b2 = BasisSolver::new(&s2, energy(e)).unwrap().basis(&s2, &Constraints { handles: h2, fixed: vec![] }).unwrap();
        for old in 0..n {
            for k in 0..b1.cols() {
                prop_assert!((b1.get(old, k) - b2.get(inv[old], k)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn weld_then_scatter_is_identity((w, h, jit, picks, _f, _e) in case()) {
        let (mut v, mut t) = grid(w, h, &jit);
        // Duplicate some vertices (seams) and re-point one triangle at each copy.
        for (k, &p) in picks.iter().enumerate() {
            let src = p % v.len();
            v.push(v[src]);
            let copy = (v.len() - 1) as u32;
            let tri = k % t.len();
            for x in &mut t[tri] { if *x as usize == src { *x = copy; } }
        }
        let s = Surface::weld(&v, &t, &[], WeldOptions::default()).unwrap();
        prop_assert_eq!(s.scatter(&s.positions), v.clone());
        prop_assert_eq!(s.gather(&v), s.positions.clone());
    }

    #[test]
    fn quantiser_error_is_at_most_half_a_step(x in -1e6f64..1e6, e in -12i32..3) {
        let step = 10f64.powi(e);
        prop_assume!((x / step).abs() < (1u64 << 50) as f64);
        let q = quantize(x, step);
        // Documented bound: half a step, plus the rounding of the product q·step.
        prop_assert!((dequantize(q, step) - x).abs() <= 0.5 * step + 2.0 * f64::EPSILON * x.abs());
    }

    #[test]
    fn varints_round_trip(vals in prop::collection::vec(any::<i64>(), 0..64)) {
        let mut buf = Vec::new();
        for &v in &vals { put_svarint(&mut buf, v); }
        let mut r = Reader::new(&buf, 0, "test");
        for &v in &vals { prop_assert_eq!(r.svarint().unwrap(), v); }
        prop_assert!(r.finish().is_ok());
    }

    #[test]
    fn container_round_trips(payloads in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..200), 1..6), z in any::<bool>()) {
        use fxz::format::container::{Compression, SectionOut, write};
        let secs: Vec<SectionOut> = payloads.iter().enumerate().map(|(i, p)| SectionOut {
            tag: [b'T', b'S', b'T', b'0' + i as u8], required: i % 2 == 0, payload: p.clone(),
            compression: if z { Compression::Zstd } else { Compression::None },
        }).collect();
        let bytes = write(&secs).unwrap();
        // Unknown required sections make the model fail, but the container layer itself
        // must hand back exactly what went in.
        let back = fxz::format::container::read_all(&bytes, &fxz::Limits::default()).unwrap();
        prop_assert_eq!(back.len(), secs.len());
        for (a, b) in back.iter().zip(&secs) {
            prop_assert_eq!(&a.payload, &b.payload);
            prop_assert_eq!(a.tag, b.tag);
            prop_assert_eq!(a.required, b.required);
        }
    }
}

#[test]
fn basis_type_is_plain_data() {
    let b = Basis::from_row_major(2, 1, vec![1.0, 0.5]);
    let mut out = vec![0.0; 6];
    b.apply_add(&[2.0, 4.0, 6.0], &mut out);
    assert_eq!(out, vec![2.0, 4.0, 6.0, 1.0, 2.0, 3.0]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// The encoder's promise on random meshes and motions: the max error that an independent
    /// measurement (this test's own loop over the decoded frames) finds is within the budget,
    /// and the report never claims less than it.
    #[test]
    fn encoded_error_meets_the_budget_and_the_report_is_honest(
        (w, h, jit, picks, _f, e) in case(),
        amp in prop::collection::vec(-1.0f64..1.0, 12),
        budget_exp in -4.0f64..-1.5,
        frames_mode in any::<bool>(),
        stored in any::<bool>(),
    ) {
        use fxz::encode::{EncodeOptions, encode};
        use fxz::io::{Animation, Content};
        let (v, t) = grid(w, h, &jit);
        let n = v.len();
        // Three smooth motions plus a little per-vertex noise (which only the residual can
        // carry), as targets or as a 6-frame cache.
        let motion = |k: usize, i: usize| -> [f32; 3] {
            let p = v[i];
            let s = (p[0] * (0.5 + k as f64) + p[1] * amp[k]).sin();
            let noise = 0.01 * amp[(i + k) % amp.len()] * ((i * 31 + k * 7) % 13) as f64 / 13.0;
            [(amp[3 + k] * s + noise) as f32, (amp[6 + k] * s) as f32, (amp[9 + k] * s - noise) as f32]
        };
        let deltas: Vec<Vec<[f32; 3]>> = (0..3).map(|k| (0..n).map(|i| motion(k, i)).collect()).collect();
        let content = if frames_mode {
            Content::Frames {
                times: (0..6).map(|f| f as f64 / 30.0).collect(),
                frames: (0..6)
                    .map(|f| {
                        (0..n)
                            .map(|i| {
                                let d = deltas[f % 3][i];
                                let s = 0.5 + 0.1 * f as f32;
                                [v[i][0] as f32 + s * d[0], v[i][1] as f32 + s * d[1], v[i][2] as f32 + s * d[2]]
                            })
                            .collect()
                    })
                    .collect(),
            }
        } else {
            Content::Targets {
                names: vec!["a".into(), "b".into(), "c".into()],
                deltas,
                times: vec![0.0, 0.5, 1.0],
                weights: vec![vec![0.0, 0.5, 1.0], vec![1.0, 0.2, 0.0], vec![0.3, 0.3, 0.3]],
                interpolation: fxz::io::Interpolation::Linear,
                clips: Vec::new(),
                default_weights: Vec::new(),
            }
        };
        let a = Animation { source: "prop".into(), rest: v.clone(), triangles: t, content };
        let diag = a.diagonal();
        let budget = 10f64.powf(budget_exp) * diag;
        let opts = EncodeOptions {
            handles: Some(handles_from(n, &picks)),
            fixed: fxz::encode::FixedChoice::None,
            energy: energy(e),
            max_error: Some(budget),
            basis: if stored { fxz::format::BasisKind::Stored } else { fxz::format::BasisKind::Implicit },
            ..Default::default()
        };
        let (bytes, report) = encode(&a, &opts, |_| {}).unwrap();
        let d = fxz::Decoder::new(&bytes).unwrap();
        let worst = common::true_max_error(&a, &d);
        prop_assert!(worst <= budget, "true max {worst} over the budget {budget}");
        prop_assert!(report.error.max >= worst * (1.0 - 1e-9), "reported {} < true {worst}", report.error.max);
    }
}

fn lcg(x: &mut u64) -> f64 {
    *x = x
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*x >> 11) as f64) / ((1u64 << 53) as f64)
}

/// A captured-like sheet from a seed: about a third of its columns sit a hair (down to
/// 5e-10 of the spacing) from their neighbour, and quads split either way, so a coarse rest
/// grid squashes, flattens or folds the slivers.
fn sliver_sheet(seed: u64) -> fxz::animation::Animation {
    use fxz::animation::{Animation, Content};
    let mut r = seed * 7919 + 1;
    let (w, h) = (8 + (seed % 13) as usize, 6 + (seed % 7) as usize);
    let mut xs = vec![0.0f64];
    for _ in 1..w {
        let gap = if lcg(&mut r) < 0.3 {
            0.05 * 10f64.powf(-8.0 * lcg(&mut r))
        } else {
            1.0
        };
        xs.push(xs[xs.len() - 1] + gap);
    }
    let mut v = Vec::new();
    for j in 0..h {
        for &x0 in &xs {
            let y = j as f64 + 0.2 * (lcg(&mut r) - 0.5);
            let x = x0 + 1e-4 * (lcg(&mut r) - 0.5);
            v.push([x, y, 0.3 * (x * 0.7).sin() * (y * 0.5).cos()]);
        }
    }
    let t = quads(w, h, || lcg(&mut r) >= 0.5);
    let frames: Vec<Vec<[f32; 3]>> = (0..6)
        .map(|f| {
            v.iter()
                .map(|p| {
                    let s = 0.2 * (f as f64 * 0.4 + p[0] * 0.3).sin();
                    [
                        p[0] as f32,
                        (p[1] + 0.1 * s * p[0]) as f32,
                        (p[2] + s) as f32,
                    ]
                })
                .collect()
        })
        .collect();
    Animation {
        source: format!("sliver sheet {seed}"),
        rest: v,
        triangles: t,
        content: Content::Frames {
            times: (0..6).map(|f| f as f64 / 30.0).collect(),
            frames,
        },
    }
}

/// Issue 9 direction 6: every budget encodes every valid input. Before the floored triangle
/// area (spec §5 rule 1) five of these encodes (three sheets; 2 % … 0.1 %) failed with
/// `Q_UU is not positive definite`; a wider search also met "rank deficient" control points
/// and a decoder basis that disagreed with the encoder's.
#[test]
fn sliver_meshes_encode_at_every_budget() {
    let mut failures = Vec::new();
    for seed in 0..48 {
        let a = sliver_sheet(seed);
        for pct in [2.0, 1.0, 0.5, 0.1] {
            let budget = pct / 100.0 * a.diagonal();
            let opts = fxz::encode::EncodeOptions {
                max_error: Some(budget),
                ..Default::default()
            };
            match fxz::encode::encode(&a, &opts, |_| {}) {
                Ok((bytes, _)) => {
                    let d = fxz::Decoder::new(&bytes).unwrap();
                    let worst = common::true_max_error(&a, &d);
                    assert!(
                        worst <= budget,
                        "seed {seed} at {pct} %: true max {worst} over {budget}"
                    );
                }
                Err(e) => failures.push(format!("seed {seed} at {pct} %: {e}")),
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} encodes failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Spec §5 rule 1 (a thin triangle's floored area and the κ added to its cotangents): whatever
/// grid the rest positions land on, the basis is defined. Sliver sheets on grids from a
/// quarter of their spacing to twice it (a collapsed triangle gets one corner moved one
/// step, as an encoder must), with every 8th vertex a handle: every `Q_UU` factorises.
/// Without κ, 16 of these 192 bases failed with `Q_UU is not positive
/// definite`.
#[test]
fn coarse_rest_grids_of_sliver_sheets_keep_the_basis_defined() {
    use fxz::mesh::Surface;
    use fxz::mesh::operator::Energy;
    use fxz::solve::{Constraints, build_basis};
    let mut failures = Vec::new();
    for seed in 0..48 {
        let a = sliver_sheet(seed);
        for step in [0.25, 0.5, 1.0, 2.0] {
            let mut q: Vec<[i64; 3]> = a
                .rest
                .iter()
                .map(|p| p.map(|x| (x / step).round() as i64))
                .collect();
            for _ in 0..8 {
                let mut moved = false;
                for t in &a.triangles {
                    let c = q[t[0] as usize];
                    if q[t[1] as usize] == c && q[t[2] as usize] == c {
                        q[t[0] as usize][0] += 1;
                        moved = true;
                    }
                }
                if !moved {
                    break;
                }
            }
            let n = q.len();
            let s = Surface {
                positions: q.iter().map(|c| c.map(|x| x as f64 * step)).collect(),
                triangles: a.triangles.clone(),
                file_to_welded: (0..n as u32).collect(),
                welded_to_file: (0..n as u32).collect(),
                warnings: Vec::new(),
            };
            let c = Constraints {
                handles: (0..n as u32).step_by(8).collect(),
                fixed: Vec::new(),
            };
            if let Err(e) = build_basis(&s, Energy::default(), &c) {
                failures.push(format!("seed {seed}, step {step}: {e}"));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of 192 bases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
