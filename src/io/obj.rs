//! Wavefront OBJ: `v` and `f` lines (polygons fan-triangulated, `v/vt/vn` and negative
//! indices accepted); everything else ignored.

use crate::error::{Error, Result};
use std::path::Path;

/// Positions and triangles of an OBJ file.
#[derive(Debug, Clone)]
pub struct ObjMesh {
    /// Vertex positions in file order.
    pub positions: Vec<[f64; 3]>,
    /// Triangles (0-based).
    pub triangles: Vec<[u32; 3]>,
}

/// Reads an OBJ file.
///
/// # Errors
/// [`Error::Input`] with the file and line number of a malformed line.
pub fn read(path: &Path) -> Result<ObjMesh> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::input(&name, e.to_string()))?;
    parse(&text, &name)
}

/// Parses OBJ text; `name` is used in messages.
///
/// # Errors
/// [`Error::Input`] naming the line.
pub fn parse(text: &str, name: &str) -> Result<ObjMesh> {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let mut p = [0.0; 3];
                for x in &mut p {
                    *x = it
                        .next()
                        .and_then(|s| s.parse::<f64>().ok())
                        .ok_or_else(|| {
                            Error::input(name, format!("line {}: bad vertex", ln + 1))
                        })?;
                }
                positions.push(p);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        Error::input(name, format!("line {}: bad face index '{tok}'", ln + 1))
                    })?;
                    let n = positions.len() as i64;
                    let v = if i < 0 { n + i } else { i - 1 };
                    if v < 0 || v >= n {
                        return Err(Error::input(
                            name,
                            format!(
                                "line {}: face index {i} out of range ({n} vertices so far)",
                                ln + 1
                            ),
                        ));
                    }
                    idx.push(v as u32);
                }
                if idx.len() < 3 {
                    return Err(Error::input(
                        name,
                        format!("line {}: face with fewer than 3 vertices", ln + 1),
                    ));
                }
                for k in 1..idx.len() - 1 {
                    triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if positions.is_empty() {
        return Err(Error::input(name, "no vertices"));
    }
    Ok(ObjMesh {
        positions,
        triangles,
    })
}

/// Writes positions and triangles as OBJ text.
pub fn write(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> String {
    let mut s = String::new();
    for p in positions {
        s.push_str(&format!("v {} {} {}\n", p[0], p[1], p[2]));
    }
    for t in triangles {
        s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    s
}
