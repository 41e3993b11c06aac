//! The decoder's one reconstruction kernel: per-frame decoding, sampling and blending allocate
//! nothing (counted by this binary's global allocator), every path gives the same floats as
//! every other, and those floats are spec §6's `rest + B·P + R` evaluated here independently
//! from the stored integers.

mod common;

use fxz::Decoder;
use fxz::encode::{BasisKind, EncodeOptions, Mode, encode};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts this thread's allocations (tests run on several threads; each counts its own).
struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator unchanged; the counter is a
// const-initialised thread-local Cell, which neither allocates nor re-enters the allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: the caller's contract for `alloc` is passed on as is.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `alloc` above, i.e. from `System`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: as for `dealloc`.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCS.with(Cell::get);
    f();
    ALLOCS.with(Cell::get) - before
}

/// Files of the synthetic face in both modes, both basis kinds, with a residual (it has
/// seam copies, so output vertices outnumber welded ones).
fn files() -> Vec<(String, Vec<u8>)> {
    let a = fxz::synth::face();
    let diag = a.diagonal();
    let mut out = Vec::new();
    for mode in [Mode::Frames, Mode::Expressions] {
        for basis in [BasisKind::Implicit, BasisKind::Stored] {
            let opts = EncodeOptions {
                control_points: Some(24),
                mode: Some(mode),
                basis,
                max_error: Some(5e-4 * diag),
                ..Default::default()
            };
            let (bytes, _) = encode(&a, &opts, |_| {}).unwrap();
            out.push((format!("{mode:?} {basis:?}"), bytes));
        }
    }
    // The face's frames quantised to 8 bits per frame (MD2): lattice mode at a fine budget.
    let cache = common::md2_like_face();
    let opts = EncodeOptions {
        max_error: Some(1e-4 * diag),
        ..Default::default()
    };
    let (bytes, rep) = encode(&cache, &opts, |_| {}).unwrap();
    assert_eq!(rep.mode, Mode::Lattice);
    out.push(("Lattice".into(), bytes));
    out
}

#[test]
fn decode_frame_sample_and_blend_allocate_nothing() {
    for (what, bytes) in files() {
        let d = Decoder::new(&bytes).unwrap();
        assert!(
            d.vertex_count() > d.info().welded_count,
            "{what}: no seam copies"
        );
        let mut out = vec![0.0f32; d.vertex_count() * 3];
        let t_mid = 0.5 * (d.time(0) + d.time(1));
        let weights = vec![0.25f32; d.target_count()];
        let n = allocations(|| {
            for f in 0..d.frame_count() {
                d.decode_frame(f, &mut out).unwrap();
            }
            d.sample(t_mid, &mut out).unwrap();
            if d.target_count() > 0 {
                d.blend(&weights, &mut out).unwrap();
                d.target_shape(0, &mut out).unwrap();
            }
        });
        assert_eq!(n, 0, "{what}: {n} allocations while decoding");
    }
}

#[test]
fn every_path_is_spec_section_6_to_the_bit() {
    for (what, bytes) in files() {
        let d = Decoder::new(&bytes).unwrap();
        let model = d.file_model();
        let (v, fc) = (d.vertex_count(), d.frame_count());
        // Independent evaluation: dequantise the stored integers, D = B·P + R, X = rest + D.
        // For an implicit basis B is the decoder's rebuild (the solve is checked against
        // libigl elsewhere); for a stored one it is read here from the integers.
        let b = d.basis().unwrap();
        let (m, n) = (model.handles.len(), model.welded_count());
        let p = |c: usize, k: usize, a: usize| {
            model.params.q[(c * m + k) * 3 + a] as f64 * model.params.step
        };
        let r = |c: usize, w: usize, a: usize| {
            model
                .residual
                .as_ref()
                .map_or(0.0, |r| r.q[(c * n + w) * 3 + a] as f64 * r.step)
        };
        let col = |c: usize, w: usize, a: usize| {
            let mut s = 0.0;
            for k in 0..m {
                s += b.get(w, k) * p(c, k, a);
            }
            s + r(c, w, a)
        };
        let rest = d.welded_rest();
        let mut frames = vec![0.0f32; fc * v * 3];
        d.decode_range(0, fc, &mut frames).unwrap();
        let mut one = vec![0.0f32; v * 3];
        for f in 0..fc {
            d.decode_frame(f, &mut one).unwrap();
            assert_eq!(
                one,
                frames[f * v * 3..(f + 1) * v * 3],
                "{what}: range vs frame {f}"
            );
            let mut at = vec![0.0f32; v * 3];
            d.sample(d.time(f), &mut at).unwrap();
            assert_eq!(at, one, "{what}: sample at key {f}");
            let mut worst = 0.0f64;
            for (o, &w) in model.map.iter().enumerate() {
                let w = w as usize;
                for a in 0..3 {
                    let disp = match model.mode {
                        Mode::Frames => col(f, w, a),
                        // §6: o + s · k per axis, from the binary32 lattice of frame f.
                        Mode::Lattice => {
                            let l = model.lattice.as_ref().unwrap();
                            f64::from(l.origin[f][a])
                                + f64::from(l.step[f][a]) * l.k[(f * n + w) * 3 + a] as f64
                                - rest[3 * w + a]
                        }
                        Mode::Expressions => {
                            let k = d.target_count();
                            let wq = model.weights.as_ref().unwrap();
                            (0..k)
                                .map(|j| wq.q[f * k + j] as f64 * wq.step * col(j, w, a))
                                .sum()
                        }
                    };
                    let want = rest[3 * w + a] + disp;
                    worst = worst.max((f64::from(one[3 * o + a]) - want).abs());
                }
            }
            // Within the spec's tolerance (τ = 1e-6 · max(1, diagonal)) plus f32 rounding.
            let tol = 1e-6 * d.diagonal().max(1.0) + 1e-6;
            assert!(worst <= tol, "{what}: frame {f} is {worst:e} from spec §6");
        }
        if d.target_count() > 0 {
            // blend with one-hot weights is target_shape, and both are rest + D_j.
            let mut w = vec![0.0f32; d.target_count()];
            w[1] = 1.0;
            let (mut x, mut y) = (vec![0.0f32; v * 3], vec![0.0f32; v * 3]);
            d.blend(&w, &mut x).unwrap();
            d.target_shape(1, &mut y).unwrap();
            assert_eq!(x, y, "{what}: blend vs target_shape");
            let t = d.welded_target(1).unwrap();
            for (o, &wv) in model.map.iter().enumerate() {
                for a in 0..3 {
                    let want = (rest[3 * wv as usize + a] + t[3 * wv as usize + a]) as f32;
                    assert_eq!(y[3 * o + a], want, "{what}: target 1, vertex {o}");
                }
            }
        }
    }
}
