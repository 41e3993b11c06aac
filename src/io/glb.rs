//! A minimal, valid GLB writer for what fxz decodes: one mesh (positions, triangles, morph
//! targets with names in `extras.targetNames`) on one node, plus an optional weights
//! animation. Every accessor that glTF requires bounds for gets `min`/`max`.

use super::{Animation, Content, Interpolation};
use crate::error::{Error, Result};
use serde_json::{Value, json};

/// A morph-target animation to write.
pub struct GlbAnimation<'a> {
    /// Rest positions.
    pub positions: &'a [[f32; 3]],
    /// Triangles.
    pub triangles: &'a [[u32; 3]],
    /// Target names.
    pub names: &'a [String],
    /// Target position deltas, one array per target.
    pub targets: &'a [Vec<[f32; 3]>],
    /// Key times (seconds), empty for no animation.
    pub times: &'a [f32],
    /// Weights per key (one per target).
    pub weights: &'a [Vec<f32>],
    /// Ignore `weights`: key f shows target f alone (one target per frame), written as a
    /// sparse accessor without ever building the F × F matrix.
    pub one_hot: bool,
    /// Named clips (name, first key), in key order: one glTF animation each, all starting
    /// at the first key's time. Empty: one animation named "fxz".
    pub clips: &'a [(String, usize)],
    /// `"LINEAR"` or `"STEP"`.
    pub interpolation: &'a str,
    /// Each target's default weight (the mesh's `weights`, the pose shown when no animation
    /// plays); empty: every weight 0.
    pub default_weights: &'a [f32],
    /// Write vertex normals of the rest pose and normal deltas for every target.
    pub normals: bool,
    /// For each vertex, the vertex whose normal it takes (empty: its own). Duplicates that
    /// no triangle uses (seam copies kept to preserve a file's vertex order) borrow their
    /// twin's normal, so every normal is a unit vector.
    pub normal_of: &'a [u32],
}

/// Area-weighted vertex normals of `positions` (n × 3 row-major), unit length; +z for a vertex
/// in no triangle. Shared by the glb writer and the renderer.
pub fn vertex_normals_f64(positions: &[f64], triangles: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut n = vec![[0.0f64; 3]; positions.len() / 3];
    let at = |i: u32| {
        [
            positions[3 * i as usize],
            positions[3 * i as usize + 1],
            positions[3 * i as usize + 2],
        ]
    };
    for t in triangles {
        let [a, b, c] = t.map(at);
        let (u, v) = (
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let f = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for &i in t {
            for k in 0..3 {
                n[i as usize][k] += f[k];
            }
        }
    }
    for x in &mut n {
        let l = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        *x = if l > 0.0 {
            [x[0] / l, x[1] / l, x[2] / l]
        } else {
            [0.0, 0.0, 1.0]
        };
    }
    n
}

/// Area-weighted unit vertex normals of f32 positions (see [`vertex_normals_f64`]).
pub fn vertex_normals(p: &[[f32; 3]], tris: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let flat: Vec<f64> = p.iter().flatten().map(|&x| f64::from(x)).collect();
    vertex_normals_f64(&flat, tris)
        .iter()
        .map(|n| n.map(|x| x as f32))
        .collect()
}

/// [`vertex_normals`], each vertex then taking the normal of `normal_of[v]` when given.
fn normals_for(p: &[[f32; 3]], tris: &[[u32; 3]], normal_of: &[u32]) -> Vec<[f32; 3]> {
    let n = vertex_normals(p, tris);
    if normal_of.len() != n.len() {
        return n;
    }
    normal_of
        .iter()
        .map(|&o| n.get(o as usize).copied().unwrap_or([0.0, 0.0, 1.0]))
        .collect()
}

struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn push(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let off = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": off, "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.views.push(v);
        self.views.len() - 1
    }

    fn vec3(&mut self, data: &[[f32; 3]]) -> usize {
        let mut b = Vec::with_capacity(data.len() * 12);
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in data {
            for a in 0..3 {
                b.extend_from_slice(&p[a].to_le_bytes());
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if data.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let v = self.push(&b, Some(34962));
        self.accessors.push(json!({"bufferView": v, "componentType": 5126, "count": data.len(), "type": "VEC3", "min": lo, "max": hi}));
        self.accessors.len() - 1
    }

    fn scalars(&mut self, data: &[f32], bounds: bool) -> usize {
        let b: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let v = self.push(&b, None);
        let mut a =
            json!({"bufferView": v, "componentType": 5126, "count": data.len(), "type": "SCALAR"});
        if bounds {
            let lo = data.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            a["min"] = json!([lo]);
            a["max"] = json!([hi]);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

impl Builder {
    /// Weights of `keys` keys over `k` targets, key f showing target f alone: a sparse
    /// accessor of `min(keys, k)` ones. Falls back to dense rows beyond 32-bit indices.
    fn one_hot(&mut self, keys: usize, k: usize) -> usize {
        let total = keys as u64 * k as u64;
        if total > u64::from(u32::MAX) || keys == 0 || k == 0 {
            let rows: Vec<Vec<f32>> = (0..keys)
                .map(|f| (0..k).map(|g| if f == g { 1.0 } else { 0.0 }).collect())
                .collect();
            return self.scalars(&rows.concat(), false);
        }
        let n = keys.min(k);
        let idx: Vec<u8> = (0..n)
            .flat_map(|f| ((f * k + f) as u32).to_le_bytes())
            .collect();
        let val: Vec<u8> = (0..n).flat_map(|_| 1f32.to_le_bytes()).collect();
        let iv = self.push(&idx, None);
        let vv = self.push(&val, None);
        self.accessors.push(json!({
            "componentType": 5126, "count": total, "type": "SCALAR",
            "sparse": {"count": n, "indices": {"bufferView": iv, "componentType": 5125}, "values": {"bufferView": vv}},
        }));
        self.accessors.len() - 1
    }

    /// The weights output accessor: dense, or — when at most one value in eight is non-zero,
    /// as for the one-hot weights of one target per frame — a sparse accessor without a
    /// buffer view (zeros, then the non-zero values; glTF 2.0 §3.6.2.3), so F frames cost
    /// O(F) bytes instead of F².
    fn weights(&mut self, rows: &[Vec<f32>]) -> usize {
        let k = rows.first().map_or(0, Vec::len);
        let total = rows.len() as u64 * k as u64;
        let nonzero: Vec<(u32, f32)> = if total <= u64::from(u32::MAX) {
            rows.iter()
                .enumerate()
                .flat_map(|(f, r)| {
                    r.iter()
                        .enumerate()
                        .filter(|(_, w)| **w != 0.0)
                        .map(move |(j, &w)| ((f * k + j) as u32, w))
                })
                .collect()
        } else {
            Vec::new()
        };
        if total <= u64::from(u32::MAX) && (nonzero.len() as u64) * 8 <= total && total > 0 {
            let mut a = json!({"componentType": 5126, "count": total, "type": "SCALAR"});
            if !nonzero.is_empty() {
                let idx: Vec<u8> = nonzero.iter().flat_map(|(i, _)| i.to_le_bytes()).collect();
                let val: Vec<u8> = nonzero.iter().flat_map(|(_, w)| w.to_le_bytes()).collect();
                let iv = self.push(&idx, None);
                let vv = self.push(&val, None);
                a["sparse"] = json!({
                    "count": nonzero.len(),
                    "indices": {"bufferView": iv, "componentType": 5125},
                    "values": {"bufferView": vv},
                });
            }
            self.accessors.push(a);
            return self.accessors.len() - 1;
        }
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        self.scalars(&flat, false)
    }
}

/// Serialises to GLB bytes.
///
/// # Errors
/// As [`container`].
pub fn write(a: &GlbAnimation<'_>) -> Result<Vec<u8>> {
    let mut b = Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let pos = b.vec3(a.positions);
    let idx: Vec<u8> = a
        .triangles
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let iv = b.push(&idx, Some(34963));
    let max_index = a.triangles.iter().flatten().copied().max().unwrap_or(0);
    b.accessors.push(json!({"bufferView": iv, "componentType": 5125, "count": a.triangles.len() * 3, "type": "SCALAR", "min": [0], "max": [max_index]}));
    let ia = b.accessors.len() - 1;
    let rest_normals = a
        .normals
        .then(|| normals_for(a.positions, a.triangles, a.normal_of));
    let mut targets: Vec<Value> = Vec::with_capacity(a.targets.len());
    for t in a.targets {
        let mut o = json!({"POSITION": b.vec3(t)});
        if let Some(rn) = &rest_normals {
            let moved: Vec<[f32; 3]> = a
                .positions
                .iter()
                .zip(t)
                .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
                .collect();
            let nd: Vec<[f32; 3]> = normals_for(&moved, a.triangles, a.normal_of)
                .iter()
                .zip(rn)
                .map(|(x, y)| [x[0] - y[0], x[1] - y[1], x[2] - y[2]])
                .collect();
            o["NORMAL"] = json!(b.vec3(&nd));
        }
        targets.push(o);
    }
    let mut prim = json!({"attributes": {"POSITION": pos}, "indices": ia, "mode": 4});
    if let Some(rn) = &rest_normals {
        prim["attributes"]["NORMAL"] = json!(b.vec3(rn));
    }
    if !targets.is_empty() {
        prim["targets"] = json!(targets);
    }
    let mut mesh = json!({"name": "fxz", "primitives": [prim]});
    if !a.targets.is_empty() {
        mesh["weights"] = if a.default_weights.len() == a.targets.len() {
            json!(a.default_weights)
        } else {
            json!(vec![0.0; a.targets.len()])
        };
        mesh["extras"] = json!({"targetNames": a.names});
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": concat!("fxz ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "fxz"}],
        "meshes": [mesh],
    });
    if !a.times.is_empty() && !a.targets.is_empty() {
        let whole = [("fxz".to_string(), 0usize)];
        let clips = if a.clips.is_empty() || a.one_hot {
            &whole[..]
        } else {
            a.clips
        };
        let mut anims = Vec::new();
        for (ci, (name, first)) in clips.iter().enumerate() {
            let end = clips
                .get(ci + 1)
                .map_or(a.times.len(), |c| c.1)
                .min(a.times.len());
            let first = (*first).min(end);
            if first == end {
                continue;
            }
            // Every clip starts where the first does (glTF clips usually share a start,
            // often 0 or one frame in), which is also how readers lay them back to back.
            let input = if clips.len() > 1 {
                let shift = a.times[first] - a.times[0];
                let t: Vec<f32> = a.times[first..end].iter().map(|&t| t - shift).collect();
                b.scalars(&t, true)
            } else {
                b.scalars(a.times, true)
            };
            let output = if a.one_hot {
                b.one_hot(a.times.len(), a.targets.len())
            } else {
                b.weights(&a.weights[first..end])
            };
            anims.push(json!({
                "name": name,
                "samplers": [{"input": input, "output": output, "interpolation": a.interpolation}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
            }));
        }
        doc["animations"] = json!(anims);
    }
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    doc["buffers"] = json!([{"byteLength": b.bin.len()}]);
    doc["bufferViews"] = json!(b.views);
    doc["accessors"] = json!(b.accessors);
    container(&doc, &b.bin)
}

/// A GLB file: the 12-byte header, the JSON chunk (padded with spaces) and the BIN chunk
/// (`bin`, padded with zeros), every length little-endian as glTF 2.0 §4.4 requires.
///
/// # Errors
/// [`Error::LimitExceeded`] when the file would exceed the 4 GiB that GLB's 32-bit length
/// fields can describe: refused before anything is written, never truncated.
pub fn container(json: &Value, bin: &[u8]) -> Result<Vec<u8>> {
    let mut js = json.to_string().into_bytes();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let pad = (4 - bin.len() % 4) % 4;
    let total = 12u64 + 8 + js.len() as u64 + 8 + bin.len() as u64 + pad as u64;
    glb_fits(total)?;
    let total = total as usize;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F534Au32.to_le_bytes());
    out.extend_from_slice(&js);
    out.extend_from_slice(&((bin.len() + pad) as u32).to_le_bytes());
    out.extend_from_slice(&0x004E4942u32.to_le_bytes());
    out.extend_from_slice(bin);
    out.extend(std::iter::repeat_n(0u8, pad));
    Ok(out)
}

/// GLB's header and chunk lengths are u32 (glTF 2.0 §4.4).
pub fn glb_fits(total: u64) -> Result<()> {
    if total > u64::from(u32::MAX) {
        return Err(Error::LimitExceeded {
            what: "GLB file bytes (32-bit length fields)",
            requested: total,
            limit: u64::from(u32::MAX),
        });
    }
    Ok(())
}

/// Target names, deltas, key times and weights.
type Tracks<'a> = (
    &'a [String],
    &'a [Vec<[f32; 3]>],
    &'a [f64],
    &'a [Vec<f32>],
    Interpolation,
    Vec<(String, usize)>,
);

/// A glb of an [`Animation`]: its rest pose and morph targets with their weight track
/// (with its interpolation); a vertex cache gives its rest mesh alone. `fxz synth` and the tests write
/// their inputs with it.
///
/// # Errors
/// As [`container`].
pub fn from_animation(a: &Animation) -> Result<Vec<u8>> {
    let rest: Vec<[f32; 3]> = a.rest.iter().map(|p| p.map(|x| x as f32)).collect();
    let (names, targets, times, weights, interpolation, clips): Tracks<'_> = match &a.content {
        Content::Targets {
            names,
            deltas,
            times,
            weights,
            interpolation,
            clips,
            ..
        } => (
            &names[..],
            &deltas[..],
            &times[..],
            &weights[..],
            *interpolation,
            clips
                .iter()
                .map(|c| (c.name.clone(), c.first_key))
                .collect(),
        ),
        Content::Frames { .. } => return static_mesh(&rest, &a.triangles),
    };
    let times: Vec<f32> = times.iter().map(|&x| x as f32).collect();
    write(&GlbAnimation {
        positions: &rest,
        triangles: &a.triangles,
        names,
        targets,
        times: &times,
        weights,
        one_hot: false,
        clips: &clips,
        interpolation: match interpolation {
            Interpolation::Step => "STEP",
            Interpolation::Linear => "LINEAR",
        },
        normals: false,
        normal_of: &[],
        default_weights: match &a.content {
            Content::Targets {
                default_weights, ..
            } => default_weights,
            Content::Frames { .. } => &[],
        },
    })
}

/// A glb of one static mesh (no targets, no animation, no normals).
///
/// # Errors
/// As [`container`].
pub fn static_mesh(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Result<Vec<u8>> {
    write(&GlbAnimation {
        positions,
        triangles,
        names: &[],
        targets: &[],
        times: &[],
        weights: &[],
        one_hot: false,
        clips: &[],
        interpolation: "LINEAR",
        normals: false,
        normal_of: &[],
        default_weights: &[],
    })
}
