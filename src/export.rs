//! What a decoded `.fxz` becomes on disk: a glb that any glTF viewer plays (the file's own
//! vertex order, seams and clips kept), the encoded asset's own glb with its targets replaced
//! (`--template`), a PC2 or MDD cache streamed one frame at a time, and a static glb of one
//! pose. Every size is computable from the header's counts before anything is built, so a
//! caller can refuse an output bomb up front.

use crate::decode::Decoder;
use crate::error::{Error, Result};
use crate::format::{Interpolation, Mode};
use crate::io::{glb, gltf, pc2};
use std::path::Path;

/// A vertex-cache format fxz writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheFormat {
    /// Point Cache 2 (little-endian; 3ds Max, Blender, Houdini).
    Pc2,
    /// MDD (big-endian; LightWave, Blender).
    Mdd,
}

/// Welded per-vertex values (welded × 3) in the file's vertex order, through the output map.
pub fn file_order(dec: &Decoder, welded: &[f64]) -> Vec<[f32; 3]> {
    dec.output_map()
        .iter()
        .map(|&w| {
            let w = 3 * w as usize;
            [welded[w] as f32, welded[w + 1] as f32, welded[w + 2] as f32]
        })
        .collect()
}

/// Bytes of the cache [`write_cache`] writes, from the counts alone.
pub fn cache_size(format: CacheFormat, vertices: usize, frames: usize) -> u64 {
    match format {
        CacheFormat::Pc2 => pc2::pc2_size(vertices, frames),
        CacheFormat::Mdd => pc2::mdd_size(vertices, frames),
    }
}

/// Streams every frame as a cache into `w`: one frame in memory at a time, however long.
/// MDD's rate is the first key interval's (30 fps for a single frame).
///
/// # Errors
/// The writer's errors.
pub fn write_cache(
    dec: &Decoder,
    format: CacheFormat,
    w: &mut impl std::io::Write,
) -> std::io::Result<()> {
    let (v, f) = (dec.vertex_count(), dec.frame_count());
    match format {
        CacheFormat::Pc2 => pc2::write_to(w, v, f, dec.frames()),
        CacheFormat::Mdd => {
            let fps = if f > 1 {
                1.0 / (dec.time(1) - dec.time(0)) as f32
            } else {
                30.0
            };
            pc2::write_mdd_to(w, v, f, fps, dec.frames())
        }
    }
}

/// Whether [`decoded_glb`] writes the paper's own representation (3·m targets, one per
/// control point and axis, weighted by the parameter tracks): a frames-mode file without a
/// residual, when that is smaller than one target per frame.
fn parameter_targets(dec: &Decoder) -> bool {
    dec.info().mode == Mode::Frames
        && !dec.has_residual()
        && 3 * dec.info().control_points < dec.frame_count()
}

/// About how many bytes [`decoded_glb`] writes (positions, normals, indices, every target
/// with its normals, times and weights), from counts alone, before building anything.
pub fn decoded_glb_size(dec: &Decoder) -> u64 {
    let (v, t, f) = (
        dec.vertex_count() as u64,
        dec.info().triangle_count as u64,
        dec.frame_count() as u64,
    );
    let m = dec.info().control_points as u64;
    let (k, weights) = if dec.info().mode == Mode::Expressions {
        let k = dec.target_count() as u64;
        (k, 4 * f * k)
    } else if parameter_targets(dec) {
        (3 * m, 4 * f * 3 * m)
    } else {
        (f, 8 * f)
    };
    24 * v + 12 * t + 24 * v * k + 4 * f + weights + 4096
}

/// The decoded animation as a glb in the file's own vertex order (a drop-in for the
/// original's indices): expressions mode as morph targets with the weight track and one
/// animation per clip; frames mode as 3·m parameter targets when that is exact and smaller
/// ([`decoded_glb_size`] says which), else one target per frame with one-hot weights (stored
/// sparsely: F values, not F²).
///
/// # Errors
/// As [`Decoder::basis`] (a lazy rebuild) and the glb writer.
pub fn decoded_glb(dec: &Decoder) -> Result<Vec<u8>> {
    // Triangles on each welded vertex's first file vertex; the other copies (seams) borrow
    // that vertex's normal.
    let first = dec.welded_representatives();
    let map = dec.output_map();
    let normal_of: Vec<u32> = map.iter().map(|&w| first[w as usize]).collect();
    let rest = file_order(dec, dec.welded_rest());
    let tris = dec.output_triangles();
    let fc = dec.frame_count();
    let times: Vec<f32> = (0..fc).map(|f| dec.time(f) as f32).collect();
    let interp = match dec.info().interpolation {
        Interpolation::Step => "STEP",
        Interpolation::Linear => "LINEAR",
    };
    let (names, targets, weights, interp) = if dec.info().mode == Mode::Expressions {
        let targets: Vec<Vec<[f32; 3]>> = (0..dec.target_count())
            .map(|j| file_order(dec, dec.welded_target(j).unwrap_or_default()))
            .collect();
        (dec.target_names(), targets, dec.weight_track().1, interp)
    } else if parameter_targets(dec) {
        // Column c of B along axis a, weighted by P_f: exact, since positions are linear in P.
        let basis = dec.basis()?;
        let m = basis.cols();
        let mut targets = Vec::with_capacity(3 * m);
        let mut names = Vec::with_capacity(3 * m);
        for c in 0..m {
            for a in 0..3 {
                targets.push(
                    map.iter()
                        .map(|&w| {
                            let mut v = [0.0f32; 3];
                            v[a] = basis.get(w as usize, c) as f32;
                            v
                        })
                        .collect::<Vec<_>>(),
                );
                names.push(format!("cp{c}_{}", ["x", "y", "z"][a]));
            }
        }
        let weights: Vec<Vec<f32>> = (0..fc)
            .map(|f| {
                dec.parameters(f)
                    .unwrap_or_default()
                    .iter()
                    .map(|&p| p as f32)
                    .collect()
            })
            .collect();
        (names, targets, weights, interp)
    } else {
        let targets: Vec<Vec<[f32; 3]>> = (0..fc)
            .map(|f| file_order(dec, &dec.welded_frame(f)))
            .collect();
        let names: Vec<String> = (0..fc).map(|f| format!("frame_{f}")).collect();
        (names, targets, Vec::new(), "STEP")
    };
    let one_hot = weights.is_empty();
    let clips: Vec<(String, usize)> = dec
        .clips()
        .iter()
        .map(|c| (c.name.clone(), c.first_key))
        .collect();
    glb::write(&glb::GlbAnimation {
        clips: &clips,
        positions: &rest,
        triangles: &tris,
        names: &names,
        targets: &targets,
        times: &times,
        weights: &weights,
        one_hot,
        interpolation: interp,
        normals: true,
        normal_of: &normal_of,
        default_weights: dec.default_weights().unwrap_or_default(),
    })
}

/// The template glb (the encoded asset, `bytes` named `name`, external buffers beside it in
/// `dir`) with its morph targets replaced by the decoded ones. Checks that the template is
/// the encoded asset: same vertex count, rest positions within 1 % of the diagonal.
///
/// # Errors
/// [`Error::InvalidArgument`] for a frames-mode file; [`Error::Input`] naming the template
/// and the first vertex that does not match, or as [`gltf::replace_targets`].
pub fn templated_glb(
    dec: &Decoder,
    bytes: &[u8],
    dir: Option<&Path>,
    name: &str,
    opts: &gltf::Options,
) -> Result<Vec<u8>> {
    if dec.info().mode != Mode::Expressions {
        return Err(Error::InvalidArgument(
            "a template takes the targets of an expressions-mode .fxz (morph targets); this one holds frames".into(),
        ));
    }
    let orig = gltf::parse(bytes, dir, name, opts)?;
    let n = dec.vertex_count();
    if orig.vertex_count() != n {
        return Err(Error::input(
            name,
            format!(
                "the template mesh has {} vertices, the .fxz {n}: not the encoded asset (or another mesh of it), or encoded with --merge-copies, which keeps one vertex per position",
                orig.vertex_count()
            ),
        ));
    }
    let rest = file_order(dec, dec.welded_rest());
    let tol = 1e-2 * dec.diagonal().max(f64::MIN_POSITIVE);
    if let Some((v, d)) = rest
        .iter()
        .zip(&orig.rest)
        .map(|(a, b)| {
            (0..3)
                .map(|k| (f64::from(a[k]) - b[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .enumerate()
        .find(|&(_, d)| d > tol)
    {
        return Err(Error::input(
            name,
            format!(
                "vertex {v} of the template is {d:.4e} away from the .fxz's: not the encoded asset"
            ),
        ));
    }
    let deltas: Vec<Vec<[f32; 3]>> = (0..dec.target_count())
        .map(|j| file_order(dec, dec.welded_target(j).unwrap_or_default()))
        .collect();
    gltf::replace_targets(bytes, name, opts, &deltas)
}

/// A static glb of one pose: `positions` in output order (as [`Decoder::decode_frame`]
/// gives them), written on the welded surface (each welded vertex from its first copy).
///
/// # Errors
/// [`Error::InvalidArgument`] for positions not of `vertex_count × 3`; as the glb writer.
pub fn pose_glb(dec: &Decoder, positions: &[f32]) -> Result<Vec<u8>> {
    if positions.len() != dec.vertex_count() * 3 {
        return Err(Error::InvalidArgument(format!(
            "{} coordinates for {} vertices",
            positions.len(),
            dec.vertex_count()
        )));
    }
    let welded: Vec<[f32; 3]> = dec
        .welded_representatives()
        .iter()
        .map(|&o| {
            let o = 3 * o as usize;
            [positions[o], positions[o + 1], positions[o + 2]]
        })
        .collect();
    glb::static_mesh(&welded, dec.welded_triangles())
}
