//! Discrete operators on a [`Surface`]: the cotangent Laplacian `L`, the lumped mass `M`
//! (mixed Voronoi or barycentric) and the elastic energy `Q = ks·(−L) + kb·(L M⁻¹ L)`.
//!
//! Conventions are libigl's (`cotmatrix`, `massmatrix`): `L_ij = ½ Σ cot θ` over the
//! triangles on edge ij, θ the angle opposite the edge, `L_ii = −Σ_j L_ij`, so L is negative
//! semidefinite, except that a triangle thinner than [`THIN_FLOOR`] has its area floored. The
//! same formulas are normative for implicit-basis decoding (spec/FORMAT.md §5).

use super::{Surface, cross, dot, norm, sub};

/// A symmetric sparse matrix in compressed rows (both triangles stored, columns sorted).
/// Because it is symmetric, the same arrays read as compressed columns.
#[derive(Debug, Clone, PartialEq)]
pub struct SymSparse {
    /// Order of the matrix.
    pub n: usize,
    /// Row offsets, `n + 1` entries.
    pub ptr: Vec<usize>,
    /// Column index of each stored entry.
    pub idx: Vec<u32>,
    /// Value of each stored entry.
    pub val: Vec<f64>,
}

impl SymSparse {
    /// Builds from (row, col, value) triplets, summing duplicates in the order given.
    /// Linear in the triplets: a counting sort by row, then each (short) row sorted by
    /// column, stably, so the sums are the same on every machine.
    pub fn from_triplets(n: usize, t: Vec<(u32, u32, f64)>) -> SymSparse {
        let mut start = vec![0usize; n + 1];
        for e in &t {
            start[e.0 as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut next = start.clone();
        let mut by_row = vec![(0u32, 0.0f64); t.len()];
        for (r, c, v) in t {
            by_row[next[r as usize]] = (c, v);
            next[r as usize] += 1;
        }
        let mut ptr = Vec::with_capacity(n + 1);
        let mut idx = Vec::with_capacity(by_row.len());
        let mut val: Vec<f64> = Vec::with_capacity(by_row.len());
        ptr.push(0);
        for i in 0..n {
            let row = &mut by_row[start[i]..start[i + 1]];
            row.sort_by_key(|e| e.0);
            let first = idx.len();
            for &(c, v) in row.iter() {
                if idx.len() > first && idx.last() == Some(&c) {
                    if let Some(x) = val.last_mut() {
                        *x += v;
                    }
                } else {
                    idx.push(c);
                    val.push(v);
                }
            }
            ptr.push(idx.len());
        }
        SymSparse { n, ptr, idx, val }
    }

    /// The stored entry (i, j), which must be in the pattern.
    fn entry_mut(&mut self, i: usize, j: usize) -> &mut f64 {
        let (s, e) = (self.ptr[i], self.ptr[i + 1]);
        let k = self.idx[s..e]
            .binary_search(&(j as u32))
            .expect("entry in the pattern");
        &mut self.val[s + k]
    }

    /// Entry (i, j), zero when not stored.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let row = &self.idx[self.ptr[i]..self.ptr[i + 1]];
        match row.binary_search(&(j as u32)) {
            Ok(k) => self.val[self.ptr[i] + k],
            Err(_) => 0.0,
        }
    }

    /// Row i as (columns, values).
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.ptr[i]..self.ptr[i + 1];
        (&self.idx[r.clone()], &self.val[r])
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.idx.len()
    }

    /// `self · diag(d) · self`, the product used for `L M⁻¹ L`.
    pub fn sandwich(&self, d: &[f64]) -> SymSparse {
        self.sandwich_with(d, 0, |_, cols, acc, val| {
            val.extend(cols.iter().map(|&k| acc[k as usize]));
        })
    }

    /// `a·self + b·(self · diag(d) · self)`, the same values as
    /// `self.add_scaled(a, &self.sandwich(d), b)` (the same sums in the same order) without
    /// the intermediate matrix: on ICT-FaceKit the two passes and their 12 MB took 30 ms of
    /// a decoder's open. `self` must store every diagonal entry, so its pattern lies within
    /// the product's.
    pub fn plus_sandwich(&self, a: f64, d: &[f64], b: f64) -> SymSparse {
        let len = |j: u32| self.ptr[j as usize + 1] - self.ptr[j as usize];
        // At most Σ_i Σ_{j ∈ row i} |row j| entries; reserved untouched, so not paid for.
        let bound: usize = (0..self.n)
            .map(|i| self.row(i).0.iter().map(|&j| len(j)).sum::<usize>())
            .sum();
        self.sandwich_with(d, bound, |i, cols, acc, val| {
            let (ci, vi) = self.row(i);
            let mut p = 0;
            for &k in cols {
                let y = acc[k as usize];
                if ci.get(p) == Some(&k) {
                    val.push(a * vi[p] + b * y);
                    p += 1;
                } else {
                    val.push(b * y);
                }
            }
        })
    }

    /// The pattern of `self · diag(d) · self`, row by row with sorted columns, and the values
    /// `value(i, cols, acc, val)` pushes for row i, one per column (`acc` holds the product's
    /// entries, indexed by column). `capacity` entries are reserved.
    fn sandwich_with(
        &self,
        d: &[f64],
        capacity: usize,
        mut value: impl FnMut(usize, &[u32], &[f64], &mut Vec<f64>),
    ) -> SymSparse {
        let n = self.n;
        let mut ptr = Vec::with_capacity(n + 1);
        ptr.push(0);
        let mut idx = Vec::with_capacity(capacity);
        let mut val = Vec::with_capacity(capacity);
        let mut acc = vec![0.0f64; n];
        let mut mark = vec![usize::MAX; n];
        let mut cols: Vec<u32> = Vec::new();
        for i in 0..n {
            cols.clear();
            let (ci, vi) = self.row(i);
            for (&j, &lij) in ci.iter().zip(vi) {
                let w = lij * d[j as usize];
                let (cj, vj) = self.row(j as usize);
                for (&k, &ljk) in cj.iter().zip(vj) {
                    if mark[k as usize] != i {
                        mark[k as usize] = i;
                        acc[k as usize] = 0.0;
                        cols.push(k);
                    }
                    acc[k as usize] += w * ljk;
                }
            }
            cols.sort_unstable();
            idx.extend_from_slice(&cols);
            value(i, &cols, &acc, &mut val);
            ptr.push(idx.len());
        }
        debug_assert_eq!(idx.len(), val.len());
        SymSparse { n, ptr, idx, val }
    }

    /// `a·self + b·other` over the union of patterns (a merge of sorted rows).
    pub fn add_scaled(&self, a: f64, other: &SymSparse, b: f64) -> SymSparse {
        let n = self.n;
        let mut ptr = Vec::with_capacity(n + 1);
        let mut idx = Vec::with_capacity(self.nnz().max(other.nnz()));
        let mut val = Vec::with_capacity(idx.capacity());
        ptr.push(0);
        for i in 0..n {
            let (c1, v1) = self.row(i);
            let (c2, v2) = other.row(i);
            let (mut p, mut q) = (0, 0);
            while p < c1.len() || q < c2.len() {
                let j1 = c1.get(p).copied().unwrap_or(u32::MAX);
                let j2 = c2.get(q).copied().unwrap_or(u32::MAX);
                // Same sums as the triplets of self then other: a·x + b·y.
                if j1 == j2 {
                    idx.push(j1);
                    val.push(a * v1[p] + b * v2[q]);
                    p += 1;
                    q += 1;
                } else if j1 < j2 {
                    idx.push(j1);
                    val.push(a * v1[p]);
                    p += 1;
                } else {
                    idx.push(j2);
                    val.push(b * v2[q]);
                    q += 1;
                }
            }
            ptr.push(idx.len());
        }
        SymSparse { n, ptr, idx, val }
    }

    /// `y = self · x` for one column.
    pub fn mul_vec(&self, x: &[f64]) -> Vec<f64> {
        (0..self.n)
            .map(|i| {
                let (c, v) = self.row(i);
                c.iter().zip(v).map(|(&j, &a)| a * x[j as usize]).sum()
            })
            .collect()
    }
}

/// Lumped mass matrix type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MassKind {
    /// Mixed Voronoi areas (Meyer et al. 2003; libigl `MASSMATRIX_TYPE_VORONOI`).
    Voronoi,
    /// One third of each incident triangle's area.
    Barycentric,
}

impl MassKind {
    /// The code stored in `.fxz` files.
    pub fn code(self) -> u8 {
        match self {
            MassKind::Voronoi => 0,
            MassKind::Barycentric => 1,
        }
    }
    /// Inverse of [`MassKind::code`].
    pub fn from_code(c: u8) -> Option<MassKind> {
        match c {
            0 => Some(MassKind::Voronoi),
            1 => Some(MassKind::Barycentric),
            _ => None,
        }
    }
}

/// Parameters of the elastic energy (paper eq. 1–3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Energy {
    /// Stretching weight (membrane, `−L`).
    pub ks: f64,
    /// Bending weight (thin plate, `L M⁻¹ L`).
    pub kb: f64,
    /// Mass matrix used in the bending term.
    pub mass: MassKind,
}

impl Default for Energy {
    /// Pure bending with Voronoi mass, as the paper uses for faces.
    fn default() -> Self {
        Energy {
            ks: 0.0,
            kb: 1.0,
            mass: MassKind::Voronoi,
        }
    }
}

/// Thinness floor σ = 2⁻¹⁰ (spec/FORMAT.md §5 rule 1): a triangle's doubled area `D` is
/// used as `D* = max(D, σ·ℓ²)`, ℓ² the sum of its squared edge lengths.
///
/// An equilateral triangle has `D/ℓ² = √3/6 ≈ 0.29`; σ only touches triangles about 300×
/// thinner, whose angles the rest grid has already made meaningless. Flooring the area
/// caps every cotangent near `1/(4σ)` while keeping each triangle's stiffness a Gram matrix
/// `e_i·e_j / (2D*)` (e_i the edge opposite corner i), so L stays negative semidefinite
/// with constant null space whatever the slivers: without it, captured meshes on a coarse
/// grid made `Q_UU` lose positive definiteness in floating point.
pub const THIN_FLOOR: f64 = 1.0 / 1024.0;

/// κ = 2⁻⁸, added to the cotangent of every corner of a thin triangle (spec/FORMAT.md §5
/// rule 1): a collinear triangle's Gram stiffness has rank 1, so a corner whose triangles
/// had all collapsed onto a segment of the rest grid was coupled to nothing and `Q_UU` lost
/// its positive definiteness (16 of 192 sliver sheets on coarse grids; the synthetic face and
/// ICT-FaceKit at 1 % on a grid of half the budget). κ adds a graph Laplacian with positive
/// weights, which joins all three corners and leaves the stiffness positive semidefinite
/// with zero row sums. Added rather than a floor on the cotangent: clamping thin triangles'
/// negative cotangents to +2⁻⁴ cost ICT-FaceKit 2.3 % at 0.1 %; with 2⁻⁸ added it is 116.0 kB
/// against 116.1 kB without κ.
pub const THIN_STIFFNESS: f64 = 1.0 / 256.0;

/// A triangle's doubled area `D = |(p1 − p0) × (p2 − p0)|`, floored to `σ·ℓ²`
/// ([`THIN_FLOOR`]), and whether the floor applied.
pub fn floored_double_area(p: [[f64; 3]; 3]) -> (f64, bool) {
    let d = norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
    let l2 = dot(sub(p[1], p[2]), sub(p[1], p[2]))
        + dot(sub(p[2], p[0]), sub(p[2], p[0]))
        + dot(sub(p[0], p[1]), sub(p[0], p[1]));
    let floor = THIN_FLOOR * l2;
    if d < floor { (floor, true) } else { (d, false) }
}

/// The cotangent Laplacian (libigl `cotmatrix` convention, negative semidefinite), with each
/// triangle's area floored as [`THIN_FLOOR`] describes.
pub fn cotangent_laplacian(s: &Surface) -> SymSparse {
    let n = s.vertex_count();
    let mut l = edge_pattern(n, &s.triangles);
    // Each entry sums its triangles' terms in triangle order, starting from 0, which is the
    // order `SymSparse::from_triplets` sums the same terms pushed triangle by triangle: the
    // values are those of the triplet assembly (ten times slower on ICT-FaceKit: 20 MB of
    // triplets) to the bit, but for the sign of an entry whose every term is −0.
    for tri in &s.triangles {
        let p = tri.map(|v| s.positions[v as usize]);
        let (d, thin) = floored_double_area(p);
        for k in 0..3 {
            let i = tri[k] as usize;
            let j = tri[(k + 1) % 3] as usize;
            let o = tri[(k + 2) % 3] as usize;
            // Angle at o, opposite edge ij: cot = (u·v)/D*, which is (u·v)/|u×v| unless
            // the triangle is thinner than the floor.
            let u = sub(s.positions[i], s.positions[o]);
            let v = sub(s.positions[j], s.positions[o]);
            let mut w = 0.5 * dot(u, v) / d;
            // A thin triangle's angles are the grid's artefacts; THIN_STIFFNESS keeps all
            // three of its edges coupled.
            if thin {
                w += 0.5 * THIN_STIFFNESS;
            }
            *l.entry_mut(i, j) += w;
            *l.entry_mut(j, i) += w;
            *l.entry_mut(i, i) -= w;
            *l.entry_mut(j, j) -= w;
        }
    }
    l
}

/// The pattern of a triangle mesh's edges with every diagonal entry (even a vertex in no
/// triangle has one: the basis solver writes the identity into constrained rows through
/// this pattern), all values 0.
fn edge_pattern(n: usize, triangles: &[[u32; 3]]) -> SymSparse {
    // The format's neighbour lists (sorted, an edge once per triangle on it) are the same
    // counting sort; each row gains its diagonal and loses the repeats.
    let (start, nb) = crate::format::neighbour_lists(n, triangles);
    let mut ptr = Vec::with_capacity(n + 1);
    ptr.push(0);
    let mut idx = Vec::with_capacity(nb.len() + n);
    let mut row = Vec::new();
    for i in 0..n {
        row.clear();
        row.extend_from_slice(&nb[start[i]..start[i + 1]]);
        row.push(i as u32);
        row.sort_unstable();
        row.dedup();
        idx.extend_from_slice(&row);
        ptr.push(idx.len());
    }
    let val = vec![0.0; idx.len()];
    SymSparse { n, ptr, idx, val }
}

/// Diagonal of the lumped mass matrix.
pub fn mass_diagonal(s: &Surface, kind: MassKind) -> Vec<f64> {
    let mut m = vec![0.0; s.vertex_count()];
    for tri in &s.triangles {
        let p = [
            s.positions[tri[0] as usize],
            s.positions[tri[1] as usize],
            s.positions[tri[2] as usize],
        ];
        // l[i]: length of the edge opposite corner i.
        let l = [
            norm(sub(p[1], p[2])),
            norm(sub(p[2], p[0])),
            norm(sub(p[0], p[1])),
        ];
        let (d, thin) = floored_double_area(p);
        let area = 0.5 * d;
        // A floored triangle has no meaningful angles for the Voronoi split (an edge may
        // even have length 0): its corners share the floored area equally.
        let add: [f64; 3] = match kind {
            MassKind::Voronoi if !thin => voronoi_corners(l, area),
            _ => [area / 3.0; 3],
        };
        for k in 0..3 {
            m[tri[k] as usize] += add[k];
        }
    }
    m
}

/// Mixed Voronoi area of each corner (libigl's formula, see the module docs).
fn voronoi_corners(l: [f64; 3], area: f64) -> [f64; 3] {
    let cos = [
        (l[1] * l[1] + l[2] * l[2] - l[0] * l[0]) / (2.0 * l[1] * l[2]),
        (l[2] * l[2] + l[0] * l[0] - l[1] * l[1]) / (2.0 * l[2] * l[0]),
        (l[0] * l[0] + l[1] * l[1] - l[2] * l[2]) / (2.0 * l[0] * l[1]),
    ];
    for k in 0..3 {
        if cos[k] < 0.0 {
            let mut out = [area / 4.0; 3];
            out[k] = area / 2.0;
            return out;
        }
    }
    let c = [cos[0] * l[0], cos[1] * l[1], cos[2] * l[2]];
    let sum = c[0] + c[1] + c[2];
    let p = [c[0] / sum * area, c[1] / sum * area, c[2] / sum * area];
    [
        (p[1] + p[2]) / 2.0,
        (p[2] + p[0]) / 2.0,
        (p[0] + p[1]) / 2.0,
    ]
}

/// The energy matrix `Q = ks·(−L) + kb·(L M⁻¹ L)`.
pub fn energy_matrix(s: &Surface, e: Energy) -> SymSparse {
    let l = cotangent_laplacian(s);
    let m = mass_diagonal(s, e.mass);
    let minv: Vec<f64> = m
        .iter()
        .map(|&x| if x > 0.0 { 1.0 / x } else { 0.0 })
        .collect();
    l.plus_sandwich(-e.ks, &minv, e.kb)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The triplet assembly the direct one replaced, written out as the definition: every
    /// diagonal 0, then each triangle's four terms per edge, summed by `from_triplets`.
    fn by_triplets(s: &Surface) -> SymSparse {
        let n = s.vertex_count();
        let mut t: Vec<(u32, u32, f64)> = (0..n as u32).map(|i| (i, i, 0.0)).collect();
        for tri in &s.triangles {
            let p = tri.map(|v| s.positions[v as usize]);
            let (d, thin) = floored_double_area(p);
            for k in 0..3 {
                let (i, j, o) = (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]);
                let u = sub(s.positions[i as usize], s.positions[o as usize]);
                let v = sub(s.positions[j as usize], s.positions[o as usize]);
                let cot = dot(u, v) / d;
                let w = 0.5 * if thin { cot + THIN_STIFFNESS } else { cot };
                t.extend([(i, j, w), (j, i, w), (i, i, -w), (j, j, -w)]);
            }
        }
        SymSparse::from_triplets(n, t)
    }

    #[test]
    fn direct_assembly_equals_the_triplet_sums_to_the_bit() {
        // Irregular positions, a vertex in no triangle (4), a sliver and an edge shared by
        // three triangles, so rows have repeated and floored terms.
        let mut positions = Vec::new();
        for k in 0..12u32 {
            let x = f64::from(k);
            positions.push([x.sin() * 3.0 + x, (x * 0.7).cos() * 2.0, (x * 1.3).sin()]);
        }
        positions[9] = [positions[8][0] + 1e-12, positions[8][1], positions[8][2]];
        let triangles = vec![
            [0, 1, 2],
            [1, 3, 2],
            [2, 3, 5],
            [1, 2, 6],
            [2, 5, 7],
            [7, 8, 9],
            [5, 7, 8],
            [10, 11, 0],
            [0, 2, 10],
            [1, 6, 3],
        ];
        let n = positions.len();
        let s = Surface {
            positions,
            triangles,
            file_to_welded: (0..n as u32).collect(),
            welded_to_file: (0..n as u32).collect(),
            warnings: Vec::new(),
        };
        let (a, b) = (cotangent_laplacian(&s), by_triplets(&s));
        assert_eq!((&a.ptr, &a.idx), (&b.ptr, &b.idx));
        let bits = |m: &SymSparse| m.val.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert!(a.get(4, 4) == 0.0 && a.row(4).0 == [4]);
        // The energy's one-pass product against the two passes it replaced.
        let d: Vec<f64> = (0..n)
            .map(|i| 1.0 + (i as f64 * 0.37).sin().abs())
            .collect();
        let fused = a.plus_sandwich(-0.3, &d, 1.7);
        let two = a.add_scaled(-0.3, &a.sandwich(&d), 1.7);
        assert_eq!((&fused.ptr, &fused.idx), (&two.ptr, &two.idx));
        assert_eq!(bits(&fused), bits(&two));
    }
}
