//! Readers and writers for the files users bring and take away: glTF/GLB morph-target
//! animations, PC2 vertex caches with an OBJ rest mesh. Everything reads into one
//! [`Animation`]; every reader checks sizes against the bytes present before allocating.

pub mod glb;
pub mod gltf;
pub mod obj;
pub mod pc2;

pub use crate::animation::{
    Animation, Clip, Content, Interpolation, MAX_RESAMPLED_WEIGHTS, MAX_WEIGHT, weights_at,
};
use crate::error::{Error, Result};
use std::path::Path;
/// Reads an animation, choosing the reader by extension: `.glb`/`.gltf` (with default
/// [`gltf::Options`]), `.pc2` or `.mdd` (rest mesh: `rest`, or beside the cache as
/// `NAME_ref.obj` / `NAME_frame0.obj` / `NAME.obj`), or a directory of same-topology `.obj`
/// files (an OBJ sequence, in natural file-name order; rest: `rest` or the first file).
///
/// # Errors
/// [`Error::Input`] naming the file and the problem.
pub fn read(path: &Path, rest: Option<&Path>) -> Result<Animation> {
    read_with(path, rest, &gltf::Options::default())
}

/// [`read`] with glTF mesh and animation selection.
///
/// # Errors
/// As [`read`].
pub fn read_with(path: &Path, rest: Option<&Path>, opts: &gltf::Options) -> Result<Animation> {
    if path.is_dir() {
        return obj_sequence(path, rest);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "glb" | "gltf" => gltf::read(path, opts),
        "pc2" | "mdd" => {
            let rest_path = match rest {
                Some(r) => r.to_path_buf(),
                None => pc2::find_rest(path).ok_or_else(|| {
                    Error::input(
                        path.display().to_string(),
                        "no rest mesh given and none found beside it (NAME_ref.obj, NAME_frame0.obj or NAME.obj)",
                    )
                })?,
            };
            let mesh = obj::read(&rest_path)?;
            let cache = if ext == "pc2" {
                pc2::read(path)?
            } else {
                pc2::read_mdd(path)?
            };
            if cache.vertex_count != mesh.positions.len() {
                return Err(Error::input(
                    path.display().to_string(),
                    format!(
                        "the cache has {} vertices but the rest mesh {} has {}",
                        cache.vertex_count,
                        rest_path.display(),
                        mesh.positions.len()
                    ),
                ));
            }
            Ok(Animation {
                source: path.display().to_string(),
                rest: mesh.positions,
                triangles: mesh.triangles,
                content: Content::Frames {
                    times: cache.times,
                    frames: cache.frames,
                },
            })
        }
        _ => Err(Error::input(
            path.display().to_string(),
            "unknown input type (expected .glb, .gltf, .pc2, .mdd or a folder of .obj files)",
        )),
    }
}

/// Natural order: digit runs compare as numbers ("f2" < "f10").
fn natural_key(s: &str) -> Vec<(u8, u64, String)> {
    let mut out = Vec::new();
    let mut chars = s.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_ascii_digit() {
            let mut n = 0u64;
            while let Some(&d) = chars.peek().filter(|d| d.is_ascii_digit()) {
                n = n.saturating_mul(10).saturating_add(d as u64 - '0' as u64);
                chars.next();
            }
            out.push((0, n, String::new()));
        } else {
            let mut t = String::new();
            while let Some(&d) = chars.peek().filter(|d| !d.is_ascii_digit()) {
                t.push(d);
                chars.next();
            }
            out.push((1, 0, t));
        }
    }
    out
}

fn obj_sequence(dir: &Path, rest: Option<&Path>) -> Result<Animation> {
    let name = dir.display().to_string();
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::input(&name, e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("obj"))
        })
        .filter(|p| rest.is_none_or(|r| r != p))
        .collect();
    files.sort_by_key(|p| natural_key(p.file_name().and_then(|n| n.to_str()).unwrap_or("")));
    if files.is_empty() {
        return Err(Error::input(&name, "the folder holds no .obj files"));
    }
    let base = obj::read(rest.unwrap_or(&files[0]))?;
    let mut frames = Vec::with_capacity(files.len());
    for f in &files {
        let m = obj::read(f)?;
        if m.positions.len() != base.positions.len() || m.triangles != base.triangles {
            return Err(Error::input(
                f.display().to_string(),
                format!(
                    "{} vertices / {} triangles, the sequence's first mesh has {} / {} (same topology required)",
                    m.positions.len(),
                    m.triangles.len(),
                    base.positions.len(),
                    base.triangles.len()
                ),
            ));
        }
        frames.push(
            m.positions
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect(),
        );
    }
    Ok(Animation {
        source: name,
        rest: base.positions,
        triangles: base.triangles,
        content: Content::Frames {
            times: (0..files.len()).map(|f| f as f64).collect(),
            frames,
        },
    })
}
