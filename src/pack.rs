//! The `FXZ_morph_compression` glTF extension (spec/FXZ_morph_compression.md): a mesh's
//! morph-target positions carried inside the asset as a `.fxz` in a buffer view. Owns both
//! directions — [`pack`] (replace the target POSITION data by the extension and drop the bytes
//! nothing references any more) and [`unpack`] (decode the payload back into float targets) —
//! and the buffer compaction they share.

use crate::decode::Decoder;
use crate::error::{Error, Result};
use crate::format::Mode;
use crate::io::gltf::{self, FXZ_EXTENSION, Options};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::input(name, msg)
}

/// Replaces the morph-target POSITION data of the mesh `opts` picks in the GLB `glb` by the
/// extension carrying `fxz` (expressions mode, encoded in the mesh's own space from that
/// mesh's primitives back to back). The target accessors keep their counts but lose their
/// data (glTF reads an accessor without a buffer view as zeros), so a loader without the
/// extension shows the rest pose; every buffer view nothing references any longer is dropped
/// and buffer 0 (the binary chunk) rebuilt without it.
///
/// # Errors
/// [`Error::Input`] for a GLB whose buffer 0 is not its binary chunk, a mesh already packed,
/// or a `.fxz` that does not fit the mesh (mode, target or vertex count).
pub fn pack(
    glb: &[u8],
    name: &str,
    opts: &Options,
    fxz: &[u8],
    normals: NormalTargets,
) -> Result<Vec<u8>> {
    let (mut doc, bin, chosen) = gltf::glb_json(glb, name, opts)?;
    if doc["buffers"][0]["uri"].is_string() {
        return Err(err(
            name,
            "buffer 0 has a URI: fxz packs into the GLB binary chunk",
        ));
    }
    if doc["meshes"][chosen]["extensions"][FXZ_EXTENSION].is_object() {
        return Err(err(name, format!("mesh {chosen} is already packed")));
    }
    let dec = Decoder::new(fxz)?;
    check_fit(&doc, name, chosen, &dec)?;
    // Accessors referenced anywhere but as this mesh's target POSITIONs must keep their data.
    let mut elsewhere = BTreeSet::new();
    let mut ours = BTreeSet::new();
    for (mi, m) in doc["meshes"].as_array().into_iter().flatten().enumerate() {
        for p in m["primitives"].as_array().into_iter().flatten() {
            for v in p["attributes"]
                .as_object()
                .into_iter()
                .flat_map(|o| o.values())
            {
                elsewhere.extend(v.as_u64());
            }
            elsewhere.extend(p["indices"].as_u64());
            for t in p["targets"].as_array().into_iter().flatten() {
                for (k, v) in t.as_object().into_iter().flatten() {
                    let packed =
                        k == "POSITION" || (k == "NORMAL" && normals == NormalTargets::Derived);
                    if mi == chosen && packed {
                        ours.extend(v.as_u64());
                    } else {
                        elsewhere.extend(v.as_u64());
                    }
                }
            }
        }
    }
    for a in doc["animations"].as_array().into_iter().flatten() {
        for s in a["samplers"].as_array().into_iter().flatten() {
            elsewhere.extend(s["input"].as_u64());
            elsewhere.extend(s["output"].as_u64());
        }
    }
    for s in doc["skins"].as_array().into_iter().flatten() {
        elsewhere.extend(s["inverseBindMatrices"].as_u64());
    }
    let mut accessors = doc["accessors"].as_array().cloned().unwrap_or_default();
    let mut renamed = BTreeMap::new();
    let mut emptied_views = BTreeSet::new();
    for &a in &ours {
        let Some(old) = accessors.get(a as usize) else {
            return Err(err(name, format!("accessor {a} does not exist")));
        };
        if !elsewhere.contains(&a) {
            emptied_views.extend(old["bufferView"].as_u64());
        }
        let zero = json!({"componentType": 5126, "count": old["count"], "type": "VEC3",
            "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]});
        if elsewhere.contains(&a) {
            accessors.push(zero);
            renamed.insert(a, accessors.len() - 1);
        } else {
            accessors[a as usize] = zero;
        }
    }
    let mut bin = bin;
    // Interleaved views (target POSITION and NORMAL side by side, say) lose only some of their
    // accessors: move the others out into views of their own, so the old view's bytes can go.
    let views = doc["bufferViews"]
        .as_array_mut()
        .ok_or_else(|| err(name, "no bufferViews"))?;
    for acc in accessors.iter_mut() {
        let Some(v) = acc["bufferView"]
            .as_u64()
            .filter(|v| emptied_views.contains(v))
        else {
            continue;
        };
        let view = views.get(v as usize).cloned().unwrap_or(Value::Null);
        let (Some(stride), Some(0)) = (view["byteStride"].as_u64(), view["buffer"].as_u64()) else {
            continue;
        };
        let comp: u64 = match acc["componentType"].as_u64() {
            Some(5120 | 5121) => 1,
            Some(5122 | 5123) => 2,
            _ => 4,
        };
        let w: u64 = match acc["type"].as_str() {
            Some("SCALAR") => 1,
            Some("VEC2") => 2,
            Some("VEC3") => 3,
            Some("VEC4") => 4,
            _ => continue,
        };
        let elem = (comp * w) as usize;
        let base =
            view["byteOffset"].as_u64().unwrap_or(0) + acc["byteOffset"].as_u64().unwrap_or(0);
        let count = acc["count"].as_u64().unwrap_or(0);
        let mut packed = Vec::with_capacity(elem * count as usize);
        for e in 0..count {
            let at = (base + e * stride) as usize;
            let bytes = bin.get(at..at + elem).ok_or_else(|| {
                err(
                    name,
                    format!("bufferView {v}: element {e} lies outside the binary chunk"),
                )
            })?;
            packed.extend_from_slice(bytes);
        }
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let mut nv = json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": packed.len()});
        if !view["target"].is_null() {
            nv["target"] = view["target"].clone();
        }
        bin.extend_from_slice(&packed);
        views.push(nv);
        if let Some(o) = acc.as_object_mut() {
            o.insert("bufferView".into(), json!(views.len() - 1));
            o.remove("byteOffset");
        }
    }
    doc["accessors"] = Value::Array(accessors);
    if let Some(prims) = doc["meshes"][chosen]["primitives"].as_array_mut() {
        for p in prims {
            for t in p["targets"].as_array_mut().into_iter().flatten() {
                // Checked: serde_json's index-assignment panics on a non-object.
                if let Some(t) = t.as_object_mut() {
                    if let Some(n) = t
                        .get("POSITION")
                        .and_then(Value::as_u64)
                        .and_then(|a| renamed.get(&a))
                    {
                        t.insert("POSITION".into(), json!(n));
                    }
                }
            }
        }
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let off = bin.len();
    bin.extend_from_slice(fxz);
    let views = doc["bufferViews"]
        .as_array_mut()
        .ok_or_else(|| err(name, "no bufferViews"))?;
    views.push(json!({"buffer": 0, "byteOffset": off, "byteLength": fxz.len()}));
    let v = views.len() - 1;
    let mesh = doc["meshes"][chosen]
        .as_object_mut()
        .ok_or_else(|| err(name, format!("mesh {chosen} is not an object")))?;
    let exts = mesh.entry("extensions").or_insert_with(|| json!({}));
    exts.as_object_mut()
        .ok_or_else(|| err(name, format!("mesh {chosen}: extensions is not an object")))?
        .insert(
            FXZ_EXTENSION.into(),
            match normals {
                NormalTargets::Kept => json!({"bufferView": v}),
                NormalTargets::Derived => json!({"bufferView": v, "normals": "derived"}),
            },
        );
    let used = doc["extensionsUsed"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    if !used.iter().any(|e| e == FXZ_EXTENSION) {
        let mut u = used;
        u.push(json!(FXZ_EXTENSION));
        doc["extensionsUsed"] = Value::Array(u);
    }
    let bin = compact(&mut doc, &bin, name)?;
    crate::io::glb::container(&doc, &bin)
}

/// What [`pack`] does with the mesh's NORMAL morph targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormalTargets {
    /// Kept as they are (uncompressed).
    Kept,
    /// Dropped like the positions; a loader derives them from the decoded positions
    /// (`"normals": "derived"` in the extension).
    Derived,
}

/// The `.fxz` a packed GLB carries for the mesh `opts` picks, and that mesh's index; `None`
/// when that mesh is not packed.
///
/// # Errors
/// [`Error::Input`] for a payload view outside the binary chunk.
pub fn payload(glb: &[u8], name: &str, opts: &Options) -> Result<Option<(usize, Vec<u8>)>> {
    let (doc, bin, chosen) = gltf::glb_json(glb, name, opts)?;
    let Some(v) = doc["meshes"][chosen]["extensions"][FXZ_EXTENSION]["bufferView"].as_u64() else {
        return Ok(None);
    };
    let view = &doc["bufferViews"][v as usize];
    if view["buffer"].as_u64() != Some(0) {
        return Err(err(
            name,
            format!("{FXZ_EXTENSION}: bufferView {v} is not in the binary chunk"),
        ));
    }
    let off = view["byteOffset"].as_u64().unwrap_or(0) as usize;
    let len = view["byteLength"].as_u64().unwrap_or(0) as usize;
    let bytes = off
        .checked_add(len)
        .and_then(|e| bin.get(off..e))
        .ok_or_else(|| {
            err(
                name,
                format!("{FXZ_EXTENSION}: bufferView {v} lies outside the binary chunk"),
            )
        })?;
    Ok(Some((chosen, bytes.to_vec())))
}

/// A packed GLB with its targets decoded back into float accessors and the extension
/// removed (the payload's bytes dropped): a plain glTF any loader reads.
///
/// # Errors
/// As [`payload`]; [`Error::Input`] when the mesh is not packed or the payload does not fit
/// it; the decoder's errors for a bad payload.
pub fn unpack(glb: &[u8], name: &str, opts: &Options) -> Result<Vec<u8>> {
    let (chosen, fxz) = payload(glb, name, opts)?
        .ok_or_else(|| err(name, format!("no mesh is packed with {FXZ_EXTENSION}")))?;
    let dec = Decoder::new(&fxz).map_err(|e| err(name, format!("{FXZ_EXTENSION} payload: {e}")))?;
    let (mut doc, bin, _) = gltf::glb_json(glb, name, opts)?;
    check_fit(&doc, name, chosen, &dec)?;
    let normals_derived =
        doc["meshes"][chosen]["extensions"][FXZ_EXTENSION]["normals"].as_str() == Some("derived");
    let deltas = decoded_deltas(&dec)?;
    // glTF forbids empty extension objects and arrays: remove what becomes empty.
    if let Some(m) = doc["meshes"][chosen].as_object_mut() {
        if let Some(e) = m.get_mut("extensions").and_then(Value::as_object_mut) {
            e.remove(FXZ_EXTENSION);
            if e.is_empty() {
                m.remove("extensions");
            }
        }
    }
    if let Some(d) = doc.as_object_mut() {
        if let Some(u) = d.get_mut("extensionsUsed").and_then(Value::as_array_mut) {
            u.retain(|e| e != FXZ_EXTENSION);
            if u.is_empty() {
                d.remove("extensionsUsed");
            }
        }
    }
    let plain = crate::io::glb::container(&doc, &bin)?;
    let mesh_space = Options {
        mesh: Some(chosen.to_string()),
        mesh_space: true,
        ..opts.clone()
    };
    let mut restored = gltf::replace_targets(&plain, name, &mesh_space, &deltas)?;
    if normals_derived {
        let normals = derived_normal_deltas(&dec, &deltas);
        restored =
            gltf::replace_target_attributes(&restored, name, &mesh_space, "NORMAL", &normals)?;
    }
    let (mut doc, bin, _) = gltf::glb_json(&restored, name, &mesh_space)?;
    let bin = compact(&mut doc, &bin, name)?;
    crate::io::glb::container(&doc, &bin)
}

/// NORMAL target deltas derived from decoded positions: area-weighted vertex normals of
/// rest + delta minus those of the rest, on the decoder's triangles, each seam copy taking
/// its welded vertex's normal (as `fxz decode` writes them).
fn derived_normal_deltas(dec: &Decoder, deltas: &[Vec<[f32; 3]>]) -> Vec<Vec<[f32; 3]>> {
    let n = dec.vertex_count();
    let mut rest = vec![0.0f32; 3 * n];
    // Lengths agree by construction.
    let _ = dec.rest_shape(&mut rest);
    let rest: Vec<[f32; 3]> = rest.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    let tris = dec.output_triangles();
    let first = dec.welded_representatives();
    let map = dec.output_map();
    let owner = |v: usize| first[map[v] as usize] as usize;
    let n0 = crate::io::glb::vertex_normals(&rest, &tris);
    deltas
        .iter()
        .map(|d| {
            let moved: Vec<[f32; 3]> = rest
                .iter()
                .zip(d)
                .map(|(p, x)| [p[0] + x[0], p[1] + x[1], p[2] + x[2]])
                .collect();
            let n1 = crate::io::glb::vertex_normals(&moved, &tris);
            (0..n)
                .map(|v| {
                    let o = owner(v);
                    [
                        n1[o][0] - n0[o][0],
                        n1[o][1] - n0[o][1],
                        n1[o][2] - n0[o][2],
                    ]
                })
                .collect()
        })
        .collect()
}

/// Target deltas (shape − rest) of an expressions-mode decoder, file vertex order.
fn decoded_deltas(dec: &Decoder) -> Result<Vec<Vec<[f32; 3]>>> {
    let n = dec.vertex_count();
    let mut rest = vec![0.0f32; 3 * n];
    dec.rest_shape(&mut rest)?;
    let mut shape = vec![0.0f32; 3 * n];
    (0..dec.target_count())
        .map(|j| {
            dec.target_shape(j, &mut shape)?;
            Ok(shape
                .chunks_exact(3)
                .zip(rest.chunks_exact(3))
                .map(|(s, r)| [s[0] - r[0], s[1] - r[1], s[2] - r[2]])
                .collect())
        })
        .collect()
}

fn check_fit(doc: &Value, name: &str, chosen: usize, dec: &Decoder) -> Result<()> {
    if !doc["meshes"][chosen].is_object() {
        return Err(err(name, format!("mesh {chosen} is not an object")));
    }
    let prims = doc["meshes"][chosen]["primitives"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let mut vertices = 0u64;
    for (pi, p) in prims.iter().enumerate() {
        let t = p["targets"].as_array().map_or(0, Vec::len);
        if t != dec.target_count() {
            return Err(err(
                name,
                format!(
                    "mesh {chosen} primitive {pi} has {t} morph targets, the .fxz {}",
                    dec.target_count()
                ),
            ));
        }
        vertices += p["attributes"]["POSITION"]
            .as_u64()
            .and_then(|a| doc["accessors"][a as usize]["count"].as_u64())
            .unwrap_or(0);
    }
    if dec.info().mode != Mode::Expressions || vertices != dec.vertex_count() as u64 {
        return Err(err(
            name,
            format!(
                "the .fxz ({:?} mode, {} vertices) does not fit mesh {chosen} ({vertices} vertices)",
                dec.info().mode,
                dec.vertex_count()
            ),
        ));
    }
    Ok(())
}

/// Every integer value of a key named `bufferView`, anywhere in the document (accessors,
/// sparse indices and values, images, extensions), as `f` sees it; `f` may rewrite it.
fn each_view_ref(v: &mut Value, f: &mut impl FnMut(u64) -> u64) {
    match v {
        Value::Object(o) => {
            for (k, x) in o.iter_mut() {
                match x.as_u64() {
                    Some(i) if k == "bufferView" => *x = json!(f(i)),
                    _ => each_view_ref(x, f),
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(|x| each_view_ref(x, f)),
        _ => {}
    }
}

/// For each buffer view read only by accessors (tightly packed: no `byteStride`, no meshopt
/// extension), the merged byte ranges those accessors and sparse parts still read, relative
/// to the view. Views referenced in any other way are absent: they are kept whole.
fn used_spans(doc: &mut Value, views: &[Value]) -> BTreeMap<u64, Vec<(u64, u64)>> {
    let comp = |c: u64| -> u64 {
        match c {
            5120 | 5121 => 1,
            5122 | 5123 => 2,
            _ => 4,
        }
    };
    let width = |t: &str| -> Option<u64> {
        match t {
            "SCALAR" => Some(1),
            "VEC2" => Some(2),
            "VEC3" => Some(3),
            "VEC4" => Some(4),
            _ => None, // matrices carry column padding: keep their views whole
        }
    };
    let accessors = doc["accessors"].take();
    let mut whole = BTreeSet::new();
    each_view_ref(doc, &mut |i| {
        whole.insert(i);
        i
    });
    doc["accessors"] = accessors;
    let mut spans: BTreeMap<u64, Vec<(u64, u64)>> = BTreeMap::new();
    let mut add = |v: Option<u64>, a: u64, len: Option<u64>, whole: &mut BTreeSet<u64>| {
        let Some(v) = v else { return };
        match len.and_then(|l| a.checked_add(l)) {
            Some(b) => spans.entry(v).or_default().push((a, b)),
            None => {
                whole.insert(v);
            }
        }
    };
    for acc in doc["accessors"].as_array().into_iter().flatten() {
        let elem = width(acc["type"].as_str().unwrap_or(""))
            .map(|w| w * comp(acc["componentType"].as_u64().unwrap_or(0)));
        let count = acc["count"].as_u64().unwrap_or(0);
        add(
            acc["bufferView"].as_u64(),
            acc["byteOffset"].as_u64().unwrap_or(0),
            elem.and_then(|e| e.checked_mul(count)),
            &mut whole,
        );
        let sp = &acc["sparse"];
        if sp.is_object() {
            let sc = sp["count"].as_u64().unwrap_or(0);
            let ic = comp(sp["indices"]["componentType"].as_u64().unwrap_or(0));
            add(
                sp["indices"]["bufferView"].as_u64(),
                sp["indices"]["byteOffset"].as_u64().unwrap_or(0),
                sc.checked_mul(ic),
                &mut whole,
            );
            add(
                sp["values"]["bufferView"].as_u64(),
                sp["values"]["byteOffset"].as_u64().unwrap_or(0),
                elem.and_then(|e| e.checked_mul(sc)),
                &mut whole,
            );
        }
    }
    spans.retain(|v, parts| {
        let view = views.get(*v as usize);
        let plain = view.is_some_and(|x| {
            x["byteStride"].is_null()
                && x["extensions"]["EXT_meshopt_compression"].is_null()
                && x["extensions"]["KHR_meshopt_compression"].is_null()
        });
        if whole.contains(v) || !plain {
            return false;
        }
        parts.sort_unstable();
        let mut merged: Vec<(u64, u64)> = Vec::with_capacity(parts.len());
        for &(a, b) in parts.iter() {
            match merged.last_mut() {
                Some(m) if a <= m.1 => m.1 = m.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        *parts = merged;
        true
    });
    spans
}

/// Drops buffer views nothing references and rebuilds buffer 0 (`bin`) from the byte ranges
/// still in use (kept views in buffer 0, and the compressed ranges meshopt views point at),
/// each 4-aligned; returns the new binary chunk. Views of other buffers keep their offsets.
fn compact(doc: &mut Value, bin: &[u8], name: &str) -> Result<Vec<u8>> {
    let mut used = BTreeSet::new();
    // Only references from outside the bufferViews array count (views do not refer to views).
    let views = doc["bufferViews"].take();
    each_view_ref(doc, &mut |i| {
        used.insert(i);
        i
    });
    let views: Vec<Value> = views.as_array().cloned().unwrap_or_default();
    let mut spans = used_spans(doc, &views);
    let mut moved: BTreeMap<u64, Vec<(u64, u64, u64)>> = BTreeMap::new();
    let mut remap = BTreeMap::new();
    let mut kept = Vec::new();
    let mut out = Vec::new();
    let copy = |off: u64, len: u64, out: &mut Vec<u8>| -> Result<u64> {
        let (o, l) = (off as usize, len as usize);
        let bytes = o
            .checked_add(l)
            .and_then(|e| bin.get(o..e))
            .ok_or_else(|| {
                err(
                    name,
                    format!("bytes {off}+{len} lie outside the binary chunk"),
                )
            })?;
        while !out.len().is_multiple_of(4) {
            out.push(0);
        }
        let at = out.len() as u64;
        out.extend_from_slice(bytes);
        Ok(at)
    };
    for (i, mut v) in views.into_iter().enumerate() {
        if !used.contains(&(i as u64)) {
            continue;
        }
        if !v.is_object() {
            return Err(err(name, format!("bufferView {i} is not an object")));
        }
        let (vo, vl) = (
            v["byteOffset"].as_u64().unwrap_or(0),
            v["byteLength"].as_u64().unwrap_or(0),
        );
        match spans.remove(&(i as u64)) {
            // Only parts of this view are still read: keep those, each placed at its old
            // offset modulo 4 so every accessor's alignment holds.
            Some(parts) if v["buffer"].as_u64() == Some(0) => {
                while out.len() % 4 != 0 {
                    out.push(0);
                }
                let start = out.len() as u64;
                let mut map = Vec::with_capacity(parts.len());
                for (a, b) in parts {
                    while (out.len() as u64 - start) % 4 != a % 4 {
                        out.push(0);
                    }
                    let rel = out.len() as u64 - start;
                    let bytes = vo
                        .checked_add(b)
                        .filter(|&e| a <= b && b <= vl && e <= bin.len() as u64)
                        .map(|e| &bin[(vo + a) as usize..e as usize])
                        .ok_or_else(|| {
                            err(
                                name,
                                format!("bufferView {i}: bytes {a}..{b} lie outside it"),
                            )
                        })?;
                    out.extend_from_slice(bytes);
                    map.push((a, b, rel));
                }
                v["byteOffset"] = json!(start);
                v["byteLength"] = json!(out.len() as u64 - start);
                moved.insert(i as u64, map);
            }
            _ if v["buffer"].as_u64() == Some(0) => {
                let at = copy(vo, vl, &mut out)?;
                v["byteOffset"] = json!(at);
            }
            _ => {}
        }
        for ext in ["EXT_meshopt_compression", "KHR_meshopt_compression"] {
            let Some(e) = v
                .get_mut("extensions")
                .and_then(|x| x.get_mut(ext))
                .filter(|e| e.is_object())
            else {
                continue;
            };
            if e["buffer"].as_u64() == Some(0) {
                let at = copy(
                    e["byteOffset"].as_u64().unwrap_or(0),
                    e["byteLength"].as_u64().unwrap_or(0),
                    &mut out,
                )?;
                e["byteOffset"] = json!(at);
            }
        }
        remap.insert(i as u64, kept.len() as u64);
        kept.push(v);
    }
    // Accessors into trimmed views: their offsets follow their bytes.
    let shift = |view: Option<u64>, off: u64| -> u64 {
        view.and_then(|v| moved.get(&v))
            .and_then(|m| {
                m.iter()
                    .find(|(a, b, _)| *a <= off && off < (*b).max(*a + 1))
            })
            .map_or(off, |(a, _, rel)| rel + (off - a))
    };
    for acc in doc["accessors"].as_array_mut().into_iter().flatten() {
        let Some(a) = acc.as_object_mut() else {
            continue;
        };
        if let Some(v) = a.get("bufferView").and_then(Value::as_u64) {
            let off = a.get("byteOffset").and_then(Value::as_u64).unwrap_or(0);
            a.insert("byteOffset".into(), json!(shift(Some(v), off)));
        }
        if let Some(sp) = a.get_mut("sparse").and_then(Value::as_object_mut) {
            for part in ["indices", "values"] {
                if let Some(p) = sp.get_mut(part).and_then(Value::as_object_mut) {
                    let v = p.get("bufferView").and_then(Value::as_u64);
                    let off = p.get("byteOffset").and_then(Value::as_u64).unwrap_or(0);
                    p.insert("byteOffset".into(), json!(shift(v, off)));
                }
            }
        }
    }
    each_view_ref(doc, &mut |i| remap.get(&i).copied().unwrap_or(i));
    doc["bufferViews"] = Value::Array(kept);
    while out.len() % 4 != 0 {
        out.push(0);
    }
    if let Some(b0) = doc["buffers"].get_mut(0).and_then(Value::as_object_mut) {
        b0.insert("byteLength".into(), json!(out.len()));
    }
    Ok(out)
}
