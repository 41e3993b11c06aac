//! Stage benchmarks on synthetic meshes (5k–100k vertices, m = 47 and 256) and on the corpus
//! faces: assembly of Q, symbolic analysis, numeric factorisation + solves (the basis), thin
//! QR, fit and reconstruction of 1,000 frames, greedy control-point choice, decode.
//! `FXZ_BENCH_SIZES=5000,20000` narrows the sizes. Figures: benches/README.md.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::Mat;
use fxz::fit::{Fitter, basis_mat};
use fxz::mesh::operator::{Energy, energy_matrix};
use fxz::mesh::{Surface, WeldOptions};
use fxz::solve::{BasisSolver, Constraints};
use std::hint::black_box;
use std::time::Duration;

/// A closed lat-long sphere with about `n` vertices (poles shared).
fn sphere(n: usize) -> Surface {
    let rows = ((n as f64 / 2.0).sqrt()).round() as usize;
    let cols = (n - 2) / rows.max(1);
    let mut v = vec![[0.0, 0.0, 1.0]];
    for r in 1..=rows {
        let th = std::f64::consts::PI * r as f64 / (rows + 1) as f64;
        for c in 0..cols {
            let ph = std::f64::consts::TAU * c as f64 / cols as f64;
            v.push([th.sin() * ph.cos(), th.sin() * ph.sin() * 1.2, th.cos()]);
        }
    }
    v.push([0.0, 0.0, -1.0]);
    let last = (v.len() - 1) as u32;
    let id = |r: usize, c: usize| (1 + (r - 1) * cols + c % cols) as u32;
    let mut t = Vec::new();
    for c in 0..cols {
        t.push([0, id(1, c), id(1, c + 1)]);
        t.push([last, id(rows, c + 1), id(rows, c)]);
    }
    for r in 1..rows {
        for c in 0..cols {
            t.push([id(r, c), id(r + 1, c), id(r + 1, c + 1)]);
            t.push([id(r, c), id(r + 1, c + 1), id(r, c + 1)]);
        }
    }
    Surface::weld(
        &v,
        &t,
        &[],
        WeldOptions {
            disabled: true,
            ..Default::default()
        },
    )
    .expect("sphere")
}

fn handles(n: usize, m: usize) -> Vec<u32> {
    (0..m).map(|k| ((k * n) / m + 1) as u32).collect()
}

fn sizes() -> Vec<usize> {
    std::env::var("FXZ_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![5_000, 20_000, 50_000, 100_000])
}

fn stages(c: &mut Criterion) {
    let mut g = c.benchmark_group("stages");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500));
    for n in sizes() {
        let s = sphere(n);
        g.bench_with_input(BenchmarkId::new("assemble_q", n), &s, |b, s| {
            b.iter(|| black_box(energy_matrix(s, Energy::default())))
        });
        let q = energy_matrix(&s, Energy::default());
        g.bench_with_input(BenchmarkId::new("symbolic", n), &q, |b, q| {
            b.iter(|| black_box(BasisSolver::from_matrix(q.clone()).unwrap()))
        });
        let solver = BasisSolver::from_matrix(q).unwrap();
        for m in [47usize, 256] {
            let c = Constraints {
                handles: handles(s.vertex_count(), m),
                fixed: vec![],
            };
            g.bench_with_input(BenchmarkId::new(format!("basis_m{m}"), n), &c, |b, c| {
                b.iter(|| black_box(solver.basis(&s, c).unwrap()))
            });
        }
        let m = 128;
        let basis = solver
            .basis(
                &s,
                &Constraints {
                    handles: handles(s.vertex_count(), m),
                    fixed: vec![],
                },
            )
            .unwrap();
        g.bench_function(BenchmarkId::new("qr_m128", n), |b| {
            b.iter(|| black_box(Fitter::new(&basis, None).unwrap()))
        });
        let fitter = Fitter::new(&basis, None).unwrap();
        // 1,000 frames in chunks of 100 (memory does not grow with the frame count).
        let d = Mat::from_fn(s.vertex_count(), 300, |i, j| {
            ((i * 7 + j * 13) % 101) as f64 * 1e-3
        });
        g.bench_function(BenchmarkId::new("fit_1000_frames_m128", n), |b| {
            b.iter(|| {
                for _ in 0..10 {
                    black_box(fitter.fit(&d));
                }
            })
        });
        let bm = basis_mat(&basis);
        let p = Mat::from_fn(m, 300, |k, j| ((k + j) % 17) as f64 * 1e-2);
        g.bench_function(BenchmarkId::new("reconstruct_1000_frames_m128", n), |b| {
            b.iter(|| {
                for _ in 0..10 {
                    black_box(&bm * &p);
                }
            })
        });
    }
    g.finish();
}

fn corpus(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpora");
    let files = ["facecap/facecap_plain.glb", "derived/ict_facecap_anim.glb"];
    let mut g = c.benchmark_group("corpus");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_millis(500));
    for f in files {
        let p = root.join(f);
        let Ok(anim) = fxz::io::read(&p, None) else {
            eprintln!("skipping {f}: ../shared/corpora not available");
            continue;
        };
        let opts = fxz::encode::EncodeOptions {
            control_points: Some(128),
            max_error: Some(1e-3 * anim.diagonal()),
            ..Default::default()
        };
        let (bytes, _) = fxz::encode::encode(&anim, &opts, |_| {}).unwrap();
        g.bench_function(BenchmarkId::new("open_implicit", f), |b| {
            b.iter(|| black_box(fxz::Decoder::new(&bytes).unwrap()))
        });
        let dec = fxz::Decoder::new(&bytes).unwrap();
        let mut out = vec![0.0f32; dec.vertex_count() * 3];
        g.bench_function(BenchmarkId::new("decode_one_frame", f), |b| {
            b.iter(|| dec.decode_frame(black_box(100), &mut out).unwrap())
        });
        g.bench_function(BenchmarkId::new("decode_clip", f), |b| {
            b.iter(|| {
                for i in 0..dec.frame_count() {
                    dec.decode_frame(i, &mut out).unwrap();
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, stages, corpus);
criterion_main!(benches);
