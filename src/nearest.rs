//! Nearest-point queries over a fixed point set, for the encoders' mirror searches (the
//! parameters' and the rest's, spec §8): exact answers, in about constant time a query on a
//! surface's vertices.

/// Nearest-point queries over a fixed set of points (the encoder's mirror search): a
/// uniform grid of cells holding about four points each, searched in growing shells of
/// cells around the query until no nearer point can lie beyond.
pub(crate) struct NearestPoint<'a> {
    pts: &'a [[f64; 3]],
    lo: [f64; 3],
    cell: f64,
    dims: [i64; 3],
    /// Points sorted by cell, and each cell's first index into them (one past the end last).
    order: Vec<u32>,
    starts: Vec<u32>,
}

impl<'a> NearestPoint<'a> {
    /// The grid over `pts` (at least one point).
    pub(crate) fn new(pts: &'a [[f64; 3]]) -> Self {
        let lo: [f64; 3] =
            std::array::from_fn(|a| pts.iter().map(|p| p[a]).fold(f64::MAX, f64::min));
        let hi: [f64; 3] =
            std::array::from_fn(|a| pts.iter().map(|p| p[a]).fold(f64::MIN, f64::max));
        let ext: [f64; 3] = std::array::from_fn(|a| (hi[a] - lo[a]).max(1.0));
        let volume = ext[0] * ext[1] * ext[2];
        let cell = (4.0 * volume / pts.len() as f64).cbrt().max(1.0);
        // At most 128 cells a side (2 M cells) for any extent.
        let dims: [i64; 3] = std::array::from_fn(|a| ((ext[a] / cell) as i64 + 1).min(1 << 7));
        let cell = (0..3).map(|a| ext[a] / dims[a] as f64).fold(cell, f64::max);
        let mut g = NearestPoint {
            pts,
            lo,
            cell,
            dims,
            order: Vec::new(),
            starts: Vec::new(),
        };
        let cells = (dims[0] * dims[1] * dims[2]) as usize;
        let key = |p: &[f64; 3]| g.index(g.cell_of(p));
        let mut counts = vec![0u32; cells + 1];
        for p in pts {
            counts[key(p) + 1] += 1;
        }
        for i in 0..cells {
            counts[i + 1] += counts[i];
        }
        let mut order = vec![0u32; pts.len()];
        let mut fill = counts.clone();
        for (i, p) in pts.iter().enumerate() {
            let k = key(p);
            order[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        g.order = order;
        g.starts = counts;
        g
    }

    /// The side of the grid's cells (about four points a cell on a solid; a surface's
    /// vertices fill fewer cells, more each).
    pub(crate) fn cell(&self) -> f64 {
        self.cell
    }

    fn cell_of(&self, p: &[f64; 3]) -> [i64; 3] {
        std::array::from_fn(|a| {
            (((p[a] - self.lo[a]) / self.cell) as i64).clamp(0, self.dims[a] - 1)
        })
    }

    fn index(&self, c: [i64; 3]) -> usize {
        ((c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]) as usize
    }

    /// The point nearest to `x` (the lowest index among equals found first) and its squared
    /// distance.
    #[cfg_attr(not(feature = "encoder"), allow(dead_code))]
    pub(crate) fn find(&self, x: [f64; 3]) -> (usize, f64) {
        self.find_near(x, usize::MAX, f64::INFINITY)
    }

    /// As [`NearestPoint::find`], point `skip` left out (a mirror search scores a plane by
    /// the vertices its reflections land near, and a vertex on the plane lands on itself:
    /// a flat sheet is its own reflection in its own plane), searching no farther than
    /// `limit` from `x`: `(usize::MAX, ∞)` where no point lies within it. A mirror search scores hundreds of
    /// planes whose reflections mostly land in empty space; unbounded, each such query
    /// searched shell after empty shell.
    pub(crate) fn find_near(&self, x: [f64; 3], skip: usize, limit: f64) -> (usize, f64) {
        let c = self.cell_of(&x);
        // How far x lies outside the grid's box: shells start counting from its edge.
        let outside: f64 = (0..3)
            .map(|a| {
                let lo = self.lo[a];
                let hi = lo + self.cell * self.dims[a] as f64;
                (lo - x[a]).max(x[a] - hi).max(0.0).powi(2)
            })
            .sum::<f64>()
            .sqrt();
        let mut best = (usize::MAX, f64::INFINITY);
        let reach = *self.dims.iter().max().expect("three axes");
        for r in 0..=reach {
            // A point of shell r lies r − 1 whole cells or more from x's cell, and as far
            // as the box from x (projecting x onto the box brings it no farther from any
            // point inside).
            let floor = outside.max((r - 1).max(0) as f64 * self.cell);
            if (best.0 != usize::MAX && floor * floor > best.1) || floor > limit {
                break;
            }
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                        if (0..3).any(|a| q[a] < 0 || q[a] >= self.dims[a]) {
                            continue;
                        }
                        let k = self.index(q);
                        for &i in &self.order[self.starts[k] as usize..self.starts[k + 1] as usize]
                        {
                            if i as usize == skip {
                                continue;
                            }
                            let p = &self.pts[i as usize];
                            let e: f64 = (0..3).map(|a| (x[a] - p[a]).powi(2)).sum();
                            if e < best.1 || (e == best.1 && (i as usize) < best.0) {
                                best = (i as usize, e);
                            }
                        }
                    }
                }
            }
        }
        best
    }
}
