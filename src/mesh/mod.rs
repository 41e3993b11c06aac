//! The welded rest surface: vertex welding that respects motion, connectivity checks of bad
//! geometry, connected components, and the discrete operators built on it ([`operator`]).
//!
//! Exported meshes split vertices at UV and normal seams. The Laplacian of a split mesh treats
//! every seam as a boundary, so [`Surface::weld`] merges file vertices that coincide in the rest
//! pose *and in every target or frame*, keeping the maps both ways. Vertices that share a rest
//! position but move apart (a closed mouth's lips) stay separate.

pub mod operator;

use crate::error::{Error, Result};
use std::collections::HashMap;

/// A problem found in the input geometry that fxz works around rather than rejects.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Warning {
    /// A triangle listed twice (same vertex set); the copy was dropped.
    DuplicateFace {
        /// Index of the dropped copy.
        face: usize,
        /// Index of the first occurrence.
        first: usize,
    },
    /// A triangle that repeats a vertex (after welding); it was dropped.
    RepeatedIndex {
        /// Index of the triangle in the input.
        face: usize,
    },
    /// A zero-area triangle that was dropped because [`WeldOptions::drop_degenerate`] is set.
    ZeroArea {
        /// Index of the triangle in the input.
        face: usize,
    },
    /// An edge shared by more than two triangles. Its cotangent weight sums every incident
    /// triangle (libigl's behaviour).
    NonManifoldEdge {
        /// First vertex (welded index).
        a: usize,
        /// Second vertex (welded index).
        b: usize,
        /// Number of triangles on the edge.
        faces: usize,
    },
    /// A welded vertex that no triangle uses. It forms a component of its own.
    UnreferencedVertex {
        /// Welded index.
        vertex: usize,
    },
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Warning::DuplicateFace { face, first } => {
                write!(f, "triangle {face} duplicates triangle {first}; dropped")
            }
            Warning::RepeatedIndex { face } => {
                write!(f, "triangle {face} repeats a vertex; dropped")
            }
            Warning::ZeroArea { face } => write!(f, "triangle {face} has zero area; dropped"),
            Warning::NonManifoldEdge { a, b, faces } => {
                write!(
                    f,
                    "edge ({a}, {b}) is shared by {faces} triangles (non-manifold)"
                )
            }
            Warning::UnreferencedVertex { vertex } => {
                write!(f, "welded vertex {vertex} is used by no triangle")
            }
        }
    }
}

/// How [`Surface::weld`] merges vertices and treats degenerate triangles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeldOptions {
    /// Merge vertices whose rest positions and all displacements agree to within this
    /// distance (model units). `0.0` merges only bit-identical trajectories.
    pub tolerance: f64,
    /// Drop zero-area triangles with a warning instead of failing.
    pub drop_degenerate: bool,
    /// Keep zero-area triangles (their corners distinct welded vertices) as they are: the
    /// basis floors a thin triangle's area (spec §5 rule 1), so its cotangents are defined.
    /// The encoder and `analyze` keep them, which exporters leave in real assets; a triangle
    /// whose corners coincide on the rest grid is separated there. Takes precedence over
    /// `drop_degenerate`.
    pub keep_degenerate: bool,
    /// Do not merge anything (the welded surface is the file's).
    pub disabled: bool,
}

impl Default for WeldOptions {
    fn default() -> Self {
        WeldOptions {
            tolerance: 0.0,
            drop_degenerate: false,
            keep_degenerate: false,
            disabled: false,
        }
    }
}

/// A triangle mesh after welding, with the maps between file and welded vertices.
#[derive(Debug, Clone)]
pub struct Surface {
    /// Welded rest positions.
    pub positions: Vec<[f64; 3]>,
    /// Triangles over welded vertices.
    pub triangles: Vec<[u32; 3]>,
    /// For each file vertex, its welded vertex.
    pub file_to_welded: Vec<u32>,
    /// For each welded vertex, the first file vertex that maps to it.
    pub welded_to_file: Vec<u32>,
    /// Problems that were worked around.
    pub warnings: Vec<Warning>,
}

/// Checks that every coordinate is finite, naming the first vertex that is not.
pub fn check_finite(positions: &[[f64; 3]]) -> Result<()> {
    for (vertex, p) in positions.iter().enumerate() {
        for (axis, &value) in p.iter().enumerate() {
            if !value.is_finite() {
                return Err(Error::NonFiniteVertex {
                    vertex,
                    axis,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Twice the area of a triangle.
pub fn double_area(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    norm(cross(sub(b, a), sub(c, a)))
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Length of the diagonal of the axis-aligned bounding box of `positions`.
pub fn bbox_diagonal(positions: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if positions.is_empty() {
        return 0.0;
    }
    norm(sub(hi, lo))
}

impl Surface {
    /// Welds a mesh.
    ///
    /// `motion` holds any number of per-vertex displacement (or position) arrays, one per
    /// target or frame, each with one entry per file vertex; two vertices merge only if they
    /// agree in the rest pose and in every one of them.
    ///
    /// # Errors
    /// [`Error::NonFiniteVertex`] for a NaN or infinite coordinate (rest or motion),
    /// [`Error::IndexOutOfRange`] for a bad triangle index, [`Error::ZeroAreaTriangle`] for a
    /// zero-area triangle (unless `drop_degenerate` or `keep_degenerate`),
    /// [`Error::ShapeMismatch`] when a motion
    /// array has the wrong length, [`Error::EmptyMesh`] without vertices or triangles.
    pub fn weld(
        rest: &[[f64; 3]],
        triangles: &[[u32; 3]],
        motion: &[&[[f32; 3]]],
        options: WeldOptions,
    ) -> Result<Surface> {
        let n = rest.len();
        if n == 0 {
            return Err(Error::EmptyMesh {
                what: "no vertices",
            });
        }
        if triangles.is_empty() {
            return Err(Error::EmptyMesh {
                what: "no triangles",
            });
        }
        check_finite(rest)?;
        for (k, m) in motion.iter().enumerate() {
            if m.len() != n {
                return Err(Error::ShapeMismatch {
                    what: format!("motion array {k} (vertices)"),
                    expected: n,
                    found: m.len(),
                });
            }
            for (vertex, p) in m.iter().enumerate() {
                for (axis, &value) in p.iter().enumerate() {
                    if !value.is_finite() {
                        return Err(Error::NonFiniteVertex {
                            vertex,
                            axis,
                            value: value as f64,
                        });
                    }
                }
            }
        }
        for (face, t) in triangles.iter().enumerate() {
            for &index in t {
                if index as usize >= n {
                    return Err(Error::IndexOutOfRange {
                        face,
                        index: index as u64,
                        vertex_count: n,
                    });
                }
            }
        }

        let file_to_welded = if options.disabled {
            (0..n as u32).collect::<Vec<_>>()
        } else {
            weld_map(rest, motion, options.tolerance)
        };
        let welded_count = file_to_welded
            .iter()
            .map(|&w| w as usize + 1)
            .max()
            .unwrap_or(0);
        let mut welded_to_file = vec![u32::MAX; welded_count];
        let mut positions = vec![[0.0; 3]; welded_count];
        for (f, &w) in file_to_welded.iter().enumerate() {
            if welded_to_file[w as usize] == u32::MAX {
                welded_to_file[w as usize] = f as u32;
                positions[w as usize] = rest[f];
            }
        }

        let mut warnings = Vec::new();
        let mut out = Vec::with_capacity(triangles.len());
        let mut seen: HashMap<[u32; 3], usize> = HashMap::with_capacity(triangles.len());
        for (face, t) in triangles.iter().enumerate() {
            let w = [
                file_to_welded[t[0] as usize],
                file_to_welded[t[1] as usize],
                file_to_welded[t[2] as usize],
            ];
            if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
                warnings.push(Warning::RepeatedIndex { face });
                continue;
            }
            let a2 = double_area(
                positions[w[0] as usize],
                positions[w[1] as usize],
                positions[w[2] as usize],
            );
            let scale = norm(sub(positions[w[1] as usize], positions[w[0] as usize])).max(norm(
                sub(positions[w[2] as usize], positions[w[0] as usize]),
            ));
            // A triangle whose area is below f64 round-off of its edge lengths has no
            // meaningful angles; 1e-12 relative keeps slivers that are merely thin.
            if !(a2 > 1e-12 * scale * scale) && !options.keep_degenerate {
                if options.drop_degenerate {
                    warnings.push(Warning::ZeroArea { face });
                    continue;
                }
                return Err(Error::ZeroAreaTriangle {
                    face,
                    a: t[0] as usize,
                    b: t[1] as usize,
                    c: t[2] as usize,
                });
            }
            let mut key = w;
            key.sort_unstable();
            if let Some(&first) = seen.get(&key) {
                warnings.push(Warning::DuplicateFace { face, first });
                continue;
            }
            seen.insert(key, face);
            out.push(w);
        }
        if out.is_empty() {
            return Err(Error::EmptyMesh {
                what: "no usable triangles",
            });
        }
        let mut surface = Surface {
            positions,
            triangles: out,
            file_to_welded,
            welded_to_file,
            warnings,
        };
        let mut extra = Vec::new();
        for (a, b, faces) in surface.non_manifold_edges() {
            extra.push(Warning::NonManifoldEdge { a, b, faces });
        }
        let mut used = vec![false; surface.vertex_count()];
        for t in &surface.triangles {
            for &v in t {
                used[v as usize] = true;
            }
        }
        for (vertex, u) in used.iter().enumerate() {
            if !u {
                extra.push(Warning::UnreferencedVertex { vertex });
            }
        }
        surface.warnings.extend(extra);
        Ok(surface)
    }

    /// Renames welded vertex `w` to `new_of_old[w]` (a permutation of `0..n`) everywhere:
    /// positions, triangles and both maps to file vertices.
    ///
    /// # Panics
    /// If `new_of_old` is not a permutation of the welded vertices.
    pub fn renumber(&mut self, new_of_old: &[u32]) {
        let n = self.vertex_count();
        assert_eq!(new_of_old.len(), n, "a permutation of the welded vertices");
        let mut positions = vec![[0.0f64; 3]; n];
        let mut welded_to_file = vec![u32::MAX; n];
        for (w, &x) in new_of_old.iter().enumerate() {
            assert_eq!(welded_to_file[x as usize], u32::MAX, "a permutation");
            positions[x as usize] = self.positions[w];
            welded_to_file[x as usize] = self.welded_to_file[w];
        }
        self.positions = positions;
        self.welded_to_file = welded_to_file;
        for t in &mut self.triangles {
            *t = t.map(|v| new_of_old[v as usize]);
        }
        for w in &mut self.file_to_welded {
            *w = new_of_old[*w as usize];
        }
    }

    /// Number of welded vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Gathers per-file-vertex values onto welded vertices (first occurrence wins, which is
    /// exact because merged vertices agree).
    pub fn gather<T: Copy>(&self, file_values: &[T]) -> Vec<T> {
        self.welded_to_file
            .iter()
            .map(|&f| file_values[f as usize])
            .collect()
    }

    /// Scatters per-welded-vertex values back to every file vertex.
    pub fn scatter<T: Copy>(&self, welded_values: &[T]) -> Vec<T> {
        self.file_to_welded
            .iter()
            .map(|&w| welded_values[w as usize])
            .collect()
    }

    /// Edges (a < b) with the number of triangles on each, sorted.
    pub fn edges(&self) -> Vec<(u32, u32, u32)> {
        let mut e: Vec<(u32, u32)> = Vec::with_capacity(self.triangles.len() * 3);
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                e.push((a.min(b), a.max(b)));
            }
        }
        e.sort_unstable();
        let mut out: Vec<(u32, u32, u32)> = Vec::new();
        for (a, b) in e {
            match out.last_mut() {
                Some(last) if last.0 == a && last.1 == b => last.2 += 1,
                _ => out.push((a, b, 1)),
            }
        }
        out
    }

    /// Edges on exactly one triangle.
    pub fn boundary_edges(&self) -> Vec<(usize, usize)> {
        self.edges()
            .into_iter()
            .filter(|e| e.2 == 1)
            .map(|e| (e.0 as usize, e.1 as usize))
            .collect()
    }

    /// Edges on more than two triangles.
    pub fn non_manifold_edges(&self) -> Vec<(usize, usize, usize)> {
        self.edges()
            .into_iter()
            .filter(|e| e.2 > 2)
            .map(|e| (e.0 as usize, e.1 as usize, e.2 as usize))
            .collect()
    }

    /// Connected components: a component id per welded vertex (numbered in order of the
    /// lowest vertex in each), and the number of components. An unreferenced vertex is a
    /// component of its own.
    pub fn components(&self) -> (Vec<u32>, usize) {
        let root = crate::format::component_roots(self.vertex_count(), &self.triangles);
        // Roots are the lowest vertex of each component, so labelling them as the scan meets
        // them numbers the components in order of their lowest vertex.
        let mut label = vec![u32::MAX; root.len()];
        let mut count = 0u32;
        let id = root
            .iter()
            .map(|&r| {
                if label[r as usize] == u32::MAX {
                    label[r as usize] = count;
                    count += 1;
                }
                label[r as usize]
            })
            .collect();
        (id, count as usize)
    }

    /// Vertex adjacency as compressed rows: `(offsets, neighbours, edge lengths)`.
    pub fn adjacency(&self) -> (Vec<usize>, Vec<u32>, Vec<f64>) {
        let n = self.vertex_count();
        let edges = self.edges();
        let mut deg = vec![0usize; n + 1];
        for &(a, b, _) in &edges {
            deg[a as usize + 1] += 1;
            deg[b as usize + 1] += 1;
        }
        for i in 0..n {
            deg[i + 1] += deg[i];
        }
        let mut fill = deg.clone();
        let mut nb = vec![0u32; deg[n]];
        let mut len = vec![0.0; deg[n]];
        for &(a, b, _) in &edges {
            let l = norm(sub(self.positions[a as usize], self.positions[b as usize]));
            nb[fill[a as usize]] = b;
            len[fill[a as usize]] = l;
            fill[a as usize] += 1;
            nb[fill[b as usize]] = a;
            len[fill[b as usize]] = l;
            fill[b as usize] += 1;
        }
        (deg, nb, len)
    }
}

/// Assigns welded ids in order of first occurrence. Exact mode compares bit patterns of the
/// rest position and every motion entry; tolerance mode snaps them to a grid of that size
/// (vertices closer than the tolerance can still fall into neighbouring cells; documented as
/// "up to the tolerance").
fn weld_map(rest: &[[f64; 3]], motion: &[&[[f32; 3]]], tol: f64) -> Vec<u32> {
    let n = rest.len();
    let key_rest = |v: usize| -> [i64; 3] {
        if tol > 0.0 {
            let p = rest[v];
            [
                (p[0] / tol).round() as i64,
                (p[1] / tol).round() as i64,
                (p[2] / tol).round() as i64,
            ]
        } else {
            let p = rest[v];
            [
                (p[0] + 0.0).to_bits() as i64,
                (p[1] + 0.0).to_bits() as i64,
                (p[2] + 0.0).to_bits() as i64,
            ]
        }
    };
    // Group by rest position first, then split groups by trajectory.
    let mut groups: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for v in 0..n {
        groups.entry(key_rest(v)).or_default().push(v as u32);
    }
    let mut rep = vec![u32::MAX; n];
    for members in groups.values() {
        if members.len() == 1 {
            rep[members[0] as usize] = members[0];
            continue;
        }
        let mut classes: Vec<u32> = Vec::new();
        for &v in members {
            let same = classes.iter().copied().find(|&c| {
                motion.iter().all(|m| {
                    let (a, b) = (m[v as usize], m[c as usize]);
                    (0..3).all(|k| {
                        if tol > 0.0 {
                            ((a[k] - b[k]) as f64).abs() <= tol
                        } else {
                            a[k] + 0.0 == b[k] + 0.0
                        }
                    })
                })
            });
            match same {
                Some(c) => rep[v as usize] = c,
                None => {
                    classes.push(v);
                    rep[v as usize] = v;
                }
            }
        }
    }
    let mut id = vec![u32::MAX; n];
    let mut out = vec![0u32; n];
    let mut next = 0u32;
    for v in 0..n {
        let r = rep[v] as usize;
        if id[r] == u32::MAX {
            id[r] = next;
            next += 1;
        }
        out[v] = id[r];
    }
    out
}
/// The triangles of a k × k grid whose vertices are numbered row by row, two a cell
/// (`[i, i+1, i+k]`, `[i+1, i+k+1, i+k]`): the test meshes of several modules.
#[cfg(test)]
pub(crate) fn grid_triangles(k: u32) -> Vec<[u32; 3]> {
    let mut t = Vec::new();
    for y in 0..k - 1 {
        for x in 0..k - 1 {
            let i = y * k + x;
            t.push([i, i + 1, i + k]);
            t.push([i + 1, i + k + 1, i + k]);
        }
    }
    t
}
