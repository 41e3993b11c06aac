//! glTF 2.0 / GLB reader for morph-target animations, on `serde_json` with fxz's own
//! bounds-checked accessor decoding (every component type, normalised integers, sparse
//! accessors with and without a base view, strides). Several primitives of one mesh become
//! one surface; the mesh node's world transform is applied (so `KHR_mesh_quantization`
//! positions come out in model units); LINEAR and STEP weight channels are kept at their
//! keys with their interpolation, CUBICSPLINE ones resampled within [`CUBIC_TOLERANCE`].
//! Every allocation is charged to a per-read budget ([`Options::max_memory_bytes`]) before
//! it is made; external buffers are read only under the URI policy of `read_relative_uri`.

use super::{Animation, Content};
use crate::error::{Error, Result};
use crate::format::Interpolation;
use base64::Engine;
use serde_json::Value;
use std::path::Path;

/// Which mesh and animation to read.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Mesh name or index; default: the mesh with the most morph-target data.
    pub mesh: Option<String>,
    /// Animation name or index; default: every animation that drives the mesh, back to back.
    pub animation: Option<String>,
    /// Most bytes the reader may allocate for one file (buffers, decoded meshopt views,
    /// accessors, the animation it returns); `None`: [`DEFAULT_MEMORY_BYTES`].
    pub max_memory_bytes: Option<u64>,
    /// Positions and deltas in the mesh's own space (the node transform not applied), as
    /// the `FXZ_morph_compression` extension stores them.
    pub mesh_space: bool,
    /// Read a mesh whose morph targets are packed with `FXZ_morph_compression` as its
    /// fallback (zero deltas) instead of refusing it; `crate::pack` fills them in.
    pub packed: bool,
}

/// The vendor extension whose payload is a `.fxz` of a mesh's morph targets
/// (spec/FXZ_morph_compression.md).
pub const FXZ_EXTENSION: &str = "FXZ_morph_compression";

/// The reader's default allocation budget (1 GiB): what one glTF may make [`read`]
/// allocate, counted before each allocation.
pub const DEFAULT_MEMORY_BYTES: u64 = 1 << 30;

/// What one read may still allocate. Every buffer, decoded view, accessor and output array
/// is charged before it is allocated, so views shared between accessors or accessors shared
/// between targets cost what they really cost.
struct Budget {
    left: std::cell::Cell<u64>,
    limit: u64,
}

impl Budget {
    fn new(limit: u64) -> Budget {
        Budget {
            left: std::cell::Cell::new(limit),
            limit,
        }
    }

    fn charge(&self, name: &str, what: &str, bytes: u64) -> Result<()> {
        match self.left.get().checked_sub(bytes) {
            Some(l) => {
                self.left.set(l);
                Ok(())
            }
            None => Err(err(
                name,
                format!(
                    "{what} needs {bytes} bytes, beyond what is left of the reader's {} byte budget (gltf::Options::max_memory_bytes)",
                    self.limit
                ),
            )),
        }
    }
}

struct Doc<'a> {
    name: &'a str,
    json: Value,
    buffers: Vec<Vec<u8>>,
    /// Decoded `EXT_meshopt_compression` / `KHR_meshopt_compression` buffer views.
    meshopt: std::collections::HashMap<usize, Vec<u8>>,
    budget: Budget,
}

/// Reads a `.glb` or `.gltf` file.
///
/// # Errors
/// [`Error::Input`] naming the file and the accessor, mesh or byte offset at fault.
pub fn read(path: &Path, opts: &Options) -> Result<Animation> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::input(&name, e.to_string()))?;
    parse(&bytes, path.parent(), &name, opts)
}

/// Largest glTF buffer fxz reads (1 GiB): a declared `byteLength` above it is refused before
/// anything is read.
pub const MAX_BUFFER_BYTES: usize = 1 << 30;

/// Decodes a `data:` URI; only base64 payloads are valid glTF buffers.
fn decode_data_uri(uri: &str) -> std::result::Result<Vec<u8>, String> {
    let comma = uri.find(',').ok_or("bad data URI: no comma")?;
    if !uri[..comma].ends_with(";base64") {
        return Err("data URI is not base64 (glTF buffers must be ';base64,')".into());
    }
    if (uri.len() - comma - 1) / 4 * 3 > MAX_BUFFER_BYTES + 3 {
        return Err(format!("data URI exceeds {MAX_BUFFER_BYTES} bytes"));
    }
    base64::engine::general_purpose::STANDARD
        .decode(&uri[comma + 1..])
        .map_err(|e| format!("bad base64: {e}"))
}

/// Percent-decodes a URI reference (RFC 3986 §2.1); a malformed escape or non-UTF-8 result
/// is an error, not a literal.
fn percent_decode(uri: &str) -> std::result::Result<String, String> {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = b
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok());
            let v = hex
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad percent escape in URI {uri:?}"))?;
            out.push(v);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("URI {uri:?} is not UTF-8 once decoded"))
}

/// Reads an external buffer under fxz's URI policy: the URI is a relative path inside the
/// asset's folder (percent-decoded; no scheme, no absolute path, no `..`, no backslash),
/// the file is a regular file whose real path stays inside that folder (symlinks resolved),
/// and at most `len` bytes are read: a device, FIFO or huge file cannot stall or exhaust
/// the reader.
fn read_relative_uri(dir: &Path, uri: &str, len: usize) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let path = percent_decode(uri)?;
    let scheme = path.find(':').is_some_and(|c| !path[..c].contains('/'));
    if scheme {
        return Err(format!(
            "URI {uri:?} has a scheme: only relative paths and data: URIs are read"
        ));
    }
    if path.starts_with('/') || path.contains('\\') || path.contains('\0') {
        return Err(format!(
            "URI {uri:?} is not a relative path inside the asset's folder"
        ));
    }
    if path.split('/').any(|c| c == "..") {
        return Err(format!("URI {uri:?} leaves the asset's folder (\"..\")"));
    }
    let full = dir.join(&path);
    let base = std::fs::canonicalize(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let real = std::fs::canonicalize(&full).map_err(|e| format!("{}: {e}", full.display()))?;
    if !real.starts_with(&base) {
        return Err(format!(
            "URI {uri:?} resolves outside the asset's folder ({})",
            real.display()
        ));
    }
    let meta = std::fs::metadata(&real).map_err(|e| format!("{}: {e}", real.display()))?;
    if !meta.is_file() {
        return Err(format!("URI {uri:?} does not name a regular file"));
    }
    let f = std::fs::File::open(&real).map_err(|e| format!("{}: {e}", real.display()))?;
    let mut data = Vec::with_capacity(len.min(meta.len() as usize));
    f.take(len as u64)
        .read_to_end(&mut data)
        .map_err(|e| format!("{}: {e}", real.display()))?;
    Ok(data)
}

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::input(name, msg)
}

/// Splits a GLB into its JSON and BIN chunks, checking every length against the bytes.
pub(crate) fn split_glb<'b>(b: &'b [u8], name: &str) -> Result<(&'b [u8], Option<&'b [u8]>)> {
    let rd = |o: usize| -> Option<u32> {
        b.get(o..o + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    };
    if b.len() < 20 {
        return Err(err(
            name,
            format!("truncated GLB: {} bytes, the header needs 20", b.len()),
        ));
    }
    let version = rd(4).unwrap_or(0);
    if version != 2 {
        return Err(err(
            name,
            format!("GLB version {version}, only 2 is supported"),
        ));
    }
    let total = rd(8).unwrap_or(0) as usize;
    if total > b.len() {
        return Err(err(
            name,
            format!(
                "truncated GLB: header says {total} bytes, file has {}",
                b.len()
            ),
        ));
    }
    let b = &b[..total];
    let mut off = 12;
    let mut json = None;
    let mut bin = None;
    while off + 8 <= b.len() {
        let len = rd(off).unwrap_or(0) as usize;
        let kind = rd(off + 4).unwrap_or(0);
        let start = off + 8;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= b.len())
            .ok_or_else(|| {
                err(
                    name,
                    format!("GLB chunk at byte {off} claims {len} bytes past the end of the file"),
                )
            })?;
        match kind {
            0x4E4F534A if json.is_none() => json = Some(&b[start..end]),
            0x004E4942 if bin.is_none() => bin = Some(&b[start..end]),
            _ => {}
        }
        off = end;
    }
    let json = json.ok_or_else(|| err(name, "GLB has no JSON chunk"))?;
    Ok((json, bin))
}

/// Parses glTF/GLB bytes. `dir` resolves external buffer URIs.
///
/// # Errors
/// As [`read`].
pub fn parse(bytes: &[u8], dir: Option<&Path>, name: &str, opts: &Options) -> Result<Animation> {
    let (json_bytes, bin) = if bytes.starts_with(b"glTF") {
        split_glb(bytes, name)?
    } else {
        (bytes, None)
    };
    let json: Value =
        serde_json::from_slice(json_bytes).map_err(|e| err(name, format!("invalid JSON: {e}")))?;
    for ext in json["extensionsRequired"].as_array().into_iter().flatten() {
        let e = ext.as_str().unwrap_or("");
        let known = [
            "KHR_mesh_quantization",
            "EXT_meshopt_compression",
            "KHR_meshopt_compression",
        ];
        if !known.contains(&e) && !e.starts_with("KHR_texture") && !e.starts_with("KHR_materials") {
            return Err(err(
                name,
                format!("required extension {e} is not supported"),
            ));
        }
    }
    let budget = Budget::new(opts.max_memory_bytes.unwrap_or(DEFAULT_MEMORY_BYTES));
    let mut buffers = Vec::new();
    for (i, b) in json["buffers"].as_array().into_iter().flatten().enumerate() {
        let len = b["byteLength"].as_u64().unwrap_or(0) as usize;
        let fallback = b["extensions"]["EXT_meshopt_compression"]["fallback"].as_bool()
            == Some(true)
            || b["extensions"]["KHR_meshopt_compression"]["fallback"].as_bool() == Some(true);
        if fallback {
            // Placeholder for meshopt-decoded views: it holds no data by design.
            buffers.push(Vec::new());
            continue;
        }
        if len > MAX_BUFFER_BYTES {
            return Err(err(
                name,
                format!(
                    "buffer {i}: byteLength {len} exceeds fxz's limit of {MAX_BUFFER_BYTES} bytes"
                ),
            ));
        }
        let held = match b["uri"].as_str() {
            None if i == 0 => bin.map_or(0, |s| s.len()),
            _ => len,
        };
        budget.charge(name, &format!("buffer {i}"), held as u64)?;
        let data = match b["uri"].as_str() {
            None if i == 0 => bin.map(|s| s.to_vec()).unwrap_or_default(),
            None => Vec::new(),
            Some(uri) if uri.starts_with("data:") => {
                decode_data_uri(uri).map_err(|m| err(name, format!("buffer {i}: {m}")))?
            }
            Some(uri) => match dir {
                Some(d) => read_relative_uri(d, uri, len),
                None => Err(format!(
                    "external URI {uri:?} with no asset folder to resolve it in"
                )),
            }
            .map_err(|m| err(name, format!("buffer {i}: {m}")))?,
        };
        if data.len() < len {
            return Err(err(
                name,
                format!(
                    "buffer {i}: byteLength is {len} but only {} bytes are present",
                    data.len()
                ),
            ));
        }
        buffers.push(data);
    }
    let mut doc = Doc {
        name,
        json,
        buffers,
        meshopt: Default::default(),
        budget,
    };
    doc.decode_meshopt()?;
    doc.animation(opts)
}

fn comp_size(ct: u64) -> Option<usize> {
    match ct {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

fn type_width(t: &str) -> Option<usize> {
    Some(match t {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" => 4,
        "MAT4" => 16,
        _ => return None,
    })
}

fn read_comp(b: &[u8], ct: u64, normalized: bool) -> f64 {
    match ct {
        5120 => {
            let v = b[0] as i8 as f64;
            if normalized { (v / 127.0).max(-1.0) } else { v }
        }
        5121 => {
            let v = b[0] as f64;
            if normalized { v / 255.0 } else { v }
        }
        5122 => {
            let v = i16::from_le_bytes([b[0], b[1]]) as f64;
            if normalized {
                (v / 32767.0).max(-1.0)
            } else {
                v
            }
        }
        5123 => {
            let v = u16::from_le_bytes([b[0], b[1]]) as f64;
            if normalized { v / 65535.0 } else { v }
        }
        5125 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
    }
}

impl Doc<'_> {
    fn e(&self, msg: impl Into<String>) -> Error {
        err(self.name, msg)
    }

    /// Bytes of a buffer view and its stride.
    fn view(&self, i: u64) -> Result<(&[u8], Option<usize>)> {
        let v = &self.json["bufferViews"][i as usize];
        if v.is_null() {
            return Err(self.e(format!("bufferView {i} does not exist")));
        }
        if let Some(d) = self.meshopt.get(&(i as usize)) {
            return Ok((d, v["byteStride"].as_u64().map(|s| s as usize)));
        }
        let b = v["buffer"].as_u64().unwrap_or(u64::MAX) as usize;
        let buf = self
            .buffers
            .get(b)
            .ok_or_else(|| self.e(format!("bufferView {i}: buffer {b} does not exist")))?;
        let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
        let len = v["byteLength"].as_u64().unwrap_or(0) as usize;
        let slice = off
            .checked_add(len)
            .and_then(|end| buf.get(off..end))
            .ok_or_else(|| {
                self.e(format!(
                    "bufferView {i}: bytes {off}..{} lie outside buffer {b} ({} bytes)",
                    off.saturating_add(len),
                    buf.len()
                ))
            })?;
        Ok((slice, v["byteStride"].as_u64().map(|s| s as usize)))
    }

    /// Decodes every meshopt-compressed buffer view (filters included) up front.
    fn decode_meshopt(&mut self) -> Result<()> {
        let views = self.json["bufferViews"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        for (i, v) in views.iter().enumerate() {
            let ext = if v["extensions"]["KHR_meshopt_compression"].is_object() {
                &v["extensions"]["KHR_meshopt_compression"]
            } else if v["extensions"]["EXT_meshopt_compression"].is_object() {
                &v["extensions"]["EXT_meshopt_compression"]
            } else {
                continue;
            };
            let b = ext["buffer"].as_u64().unwrap_or(u64::MAX) as usize;
            let buf = self.buffers.get(b).ok_or_else(|| {
                self.e(format!("bufferView {i}: meshopt buffer {b} does not exist"))
            })?;
            let off = ext["byteOffset"].as_u64().unwrap_or(0) as usize;
            let len = ext["byteLength"].as_u64().unwrap_or(0) as usize;
            let src = off
                .checked_add(len)
                .and_then(|e| buf.get(off..e))
                .ok_or_else(|| {
                    self.e(format!(
                        "bufferView {i}: meshopt bytes {off}+{len} lie outside buffer {b}"
                    ))
                })?;
            let stride = ext["byteStride"].as_u64().unwrap_or(0) as usize;
            let count = ext["count"].as_u64().unwrap_or(0) as usize;
            // The decoded size is count × stride; bound it by the view's declared length.
            let declared = v["byteLength"].as_u64().unwrap_or(0) as usize;
            if stride == 0
                || count
                    .checked_mul(stride)
                    .is_none_or(|t| t > declared.max(1) || t > 1 << 30)
            {
                return Err(self.e(format!("bufferView {i}: meshopt count {count} × stride {stride} does not match byteLength {declared}")));
            }
            // The decoder's output, the byte copy of index views and the padding to the
            // declared length.
            self.budget.charge(
                self.name,
                &format!("bufferView {i} (meshopt)"),
                2 * declared.max(count * stride) as u64,
            )?;
            let mode = ext["mode"].as_str().unwrap_or("");
            let filter = ext["filter"].as_str().unwrap_or("NONE");
            let fail = |what: String| {
                self.e(format!(
                    "bufferView {i}: meshopt {mode} decoding failed: {what}"
                ))
            };
            let mut out = match mode {
                "ATTRIBUTES" => decode_attributes(src, count, stride).map_err(fail)?,
                "TRIANGLES" | "INDICES" => {
                    let seq = mode == "INDICES";
                    match stride {
                        2 => {
                            let r: Vec<u16> = if seq {
                                meshopt::decode_index_sequence(src, count)
                            } else {
                                meshopt::decode_index_buffer(src, count)
                            }
                            .map_err(|e| fail(e.to_string()))?;
                            r.iter().flat_map(|x| x.to_le_bytes()).collect()
                        }
                        4 => {
                            let r: Vec<u32> = if seq {
                                meshopt::decode_index_sequence(src, count)
                            } else {
                                meshopt::decode_index_buffer(src, count)
                            }
                            .map_err(|e| fail(e.to_string()))?;
                            r.iter().flat_map(|x| x.to_le_bytes()).collect()
                        }
                        _ => return Err(fail(format!("index stride {stride}"))),
                    }
                }
                _ => return Err(fail("unknown mode".into())),
            };
            apply_filter(&mut out, stride, filter).map_err(fail)?;
            out.resize(declared.max(out.len()), 0);
            self.meshopt.insert(i, out);
        }
        Ok(())
    }

    /// Charges `count × width` decoded f64 values of accessor `i` to the budget.
    fn charge_values(&self, i: u64, count: usize, width: usize) -> Result<()> {
        let bytes = (count as u64)
            .saturating_mul(width as u64)
            .saturating_mul(8);
        self.budget
            .charge(self.name, &format!("accessor {i}"), bytes)
    }

    /// Decodes an accessor to `count × width` f64 values (row-major).
    fn accessor(&self, i: u64) -> Result<(Vec<f64>, usize)> {
        let a = &self.json["accessors"][i as usize];
        if a.is_null() {
            return Err(self.e(format!("accessor {i} does not exist")));
        }
        let ct = a["componentType"].as_u64().unwrap_or(0);
        let cs =
            comp_size(ct).ok_or_else(|| self.e(format!("accessor {i}: bad componentType {ct}")))?;
        let width = type_width(a["type"].as_str().unwrap_or(""))
            .ok_or_else(|| self.e(format!("accessor {i}: bad type {}", a["type"])))?;
        let count = a["count"].as_u64().unwrap_or(0) as usize;
        let normalized = a["normalized"].as_bool().unwrap_or(false);
        let elem = cs * width;
        let mut out = Vec::new();
        match a["bufferView"].as_u64() {
            Some(v) => {
                let (bytes, stride) = self.view(v)?;
                // glTF 2.0 §3.6.2.4: a defined byteStride is at least the element size; a
                // zero or smaller stride would let a tiny view stand for any count.
                if let Some(s) = stride {
                    if s < elem {
                        return Err(self.e(format!(
                            "accessor {i}: bufferView {v} byteStride {s} is smaller than the element ({elem} bytes)"
                        )));
                    }
                }
                let stride = stride.unwrap_or(elem);
                let off = a["byteOffset"].as_u64().unwrap_or(0) as usize;
                if count > 0 {
                    let need = (count - 1)
                        .checked_mul(stride)
                        .and_then(|x| x.checked_add(off))
                        .and_then(|x| x.checked_add(elem));
                    if need.is_none_or(|n| n > bytes.len()) {
                        return Err(self.e(format!(
                            "accessor {i}: {count} elements of {elem} bytes (stride {stride}, offset {off}) do not fit in bufferView {v} ({} bytes)",
                            bytes.len()
                        )));
                    }
                }
                self.charge_values(i, count, width)?;
                out.reserve_exact(count * width);
                for k in 0..count {
                    let base = off + k * stride;
                    for c in 0..width {
                        out.push(read_comp(&bytes[base + c * cs..], ct, normalized));
                    }
                }
            }
            None => {
                // No bufferView: zeros (glTF 2.0 §3.6.2.3), optionally overwritten by sparse
                // values. 2^26 elements (768 MiB of f64 for VEC3) bounds what a lying count
                // can make us allocate; real meshes are far below it.
                if count > 1 << 26 {
                    return Err(self.e(format!("accessor {i}: {count} elements without a bufferView is beyond the reader's bound of 2^26")));
                }
                self.charge_values(i, count, width)?;
                out = vec![0.0; count * width];
            }
        }
        let sp = &a["sparse"];
        if sp.is_object() {
            let sc = sp["count"].as_u64().unwrap_or(0) as usize;
            let ict = sp["indices"]["componentType"].as_u64().unwrap_or(0);
            let ics = comp_size(ict)
                .ok_or_else(|| self.e(format!("accessor {i}: bad sparse index type")))?;
            let (ib, _) = self.view(sp["indices"]["bufferView"].as_u64().unwrap_or(u64::MAX))?;
            let io = sp["indices"]["byteOffset"].as_u64().unwrap_or(0) as usize;
            let (vb, _) = self.view(sp["values"]["bufferView"].as_u64().unwrap_or(u64::MAX))?;
            let vo = sp["values"]["byteOffset"].as_u64().unwrap_or(0) as usize;
            if sc
                .checked_mul(ics)
                .and_then(|x| x.checked_add(io))
                .is_none_or(|n| n > ib.len())
                || sc
                    .checked_mul(elem)
                    .and_then(|x| x.checked_add(vo))
                    .is_none_or(|n| n > vb.len())
            {
                return Err(self.e(format!(
                    "accessor {i}: sparse data ({sc} entries) exceeds its buffer views"
                )));
            }
            for s in 0..sc {
                let idx = read_comp(&ib[io + s * ics..], ict, false) as usize;
                if idx >= count {
                    return Err(self.e(format!(
                        "accessor {i}: sparse index {idx} out of range ({count})"
                    )));
                }
                for c in 0..width {
                    out[idx * width + c] = read_comp(&vb[vo + s * elem + c * cs..], ct, normalized);
                }
            }
        }
        Ok((out, width))
    }

    fn node_world(&self, target: usize) -> Option<[[f64; 4]; 4]> {
        let nodes = self.json["nodes"].as_array()?;
        let mut parent = vec![usize::MAX; nodes.len()];
        for (i, n) in nodes.iter().enumerate() {
            for c in n["children"].as_array().into_iter().flatten() {
                if let Some(c) = c.as_u64() {
                    if (c as usize) < nodes.len() {
                        parent[c as usize] = i;
                    }
                }
            }
        }
        let mut m = identity();
        let mut cur = target;
        let mut guard = 0;
        while cur != usize::MAX && guard <= nodes.len() {
            m = matmul(&local(&nodes[cur]), &m);
            cur = parent[cur];
            guard += 1;
        }
        Some(m)
    }

    /// The mesh [`read`] decodes: the one `opts` names, or the one with the most morph
    /// targets.
    fn chosen_mesh(&self, opts: &Options) -> Result<usize> {
        let meshes = self.json["meshes"].as_array().cloned().unwrap_or_default();
        Ok(match &opts.mesh {
            Some(sel) => meshes
                .iter()
                .enumerate()
                .find(|(i, m)| {
                    m["name"].as_str() == Some(sel.as_str())
                        || sel.parse::<usize>().ok() == Some(*i)
                })
                .map(|(i, _)| i)
                .ok_or_else(|| self.e(format!("no mesh named or numbered '{sel}'")))?,
            None => {
                let score = |m: &Value| -> usize {
                    m["primitives"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|p| p["targets"].as_array().map_or(0, |t| t.len()))
                        .sum()
                };
                let best = meshes
                    .iter()
                    .enumerate()
                    .max_by_key(|(i, m)| (score(m), usize::MAX - i));
                match best {
                    Some((i, m)) if score(m) > 0 => i,
                    _ => return Err(self.e("no mesh has morph targets")),
                }
            }
        })
    }

    fn animation(&self, opts: &Options) -> Result<Animation> {
        let meshes = self.json["meshes"].as_array().cloned().unwrap_or_default();
        let chosen = self.chosen_mesh(opts)?;
        let mesh = &meshes[chosen];
        let node = self.json["nodes"].as_array().and_then(|ns| {
            ns.iter()
                .position(|n| n["mesh"].as_u64() == Some(chosen as u64))
        });
        let world = node
            .filter(|_| !opts.mesh_space)
            .and_then(|n| self.node_world(n))
            .unwrap_or_else(identity);
        if mesh["extensions"][FXZ_EXTENSION].is_object() && !opts.packed {
            return Err(self.e(format!(
                "mesh {chosen}'s morph targets are packed with {FXZ_EXTENSION}: unpack it first (fxz decode IN.glb OUT.glb)"
            )));
        }

        let mut rest = Vec::new();
        let mut tris = Vec::new();
        let mut deltas: Vec<Vec<[f32; 3]>> = Vec::new();
        let prims = mesh["primitives"].as_array().cloned().unwrap_or_default();
        let target_count = prims
            .first()
            .and_then(|p| p["targets"].as_array())
            .map_or(0, |t| t.len());
        if target_count == 0 {
            return Err(self.e(format!("mesh {chosen} has no morph targets")));
        }
        deltas.resize(target_count, Vec::new());
        for (pi, p) in prims.iter().enumerate() {
            let mode = p["mode"].as_u64().unwrap_or(4);
            if mode != 4 {
                return Err(self.e(format!(
                    "mesh {chosen} primitive {pi}: mode {mode} is not triangles"
                )));
            }
            let pos = p["attributes"]["POSITION"]
                .as_u64()
                .ok_or_else(|| self.e(format!("mesh {chosen} primitive {pi}: no POSITION")))?;
            let (v, w) = self.accessor(pos)?;
            if w != 3 {
                return Err(self.e(format!(
                    "mesh {chosen} primitive {pi}: POSITION is not VEC3"
                )));
            }
            let base = rest.len() as u32;
            let nv = v.len() / 3;
            for q in v.chunks_exact(3) {
                rest.push(xform_point(&world, [q[0], q[1], q[2]]));
            }
            self.budget.charge(
                self.name,
                &format!("mesh {chosen} primitive {pi}: rest positions and target deltas"),
                (nv as u64).saturating_mul(24 + 12 * target_count as u64),
            )?;
            match p["indices"].as_u64() {
                Some(ix) => {
                    let ia = &self.json["accessors"][ix as usize];
                    let ct = ia["componentType"].as_u64().unwrap_or(0);
                    if ![5121, 5123, 5125].contains(&ct) || ia["type"].as_str() != Some("SCALAR") {
                        return Err(self.e(format!(
                            "mesh {chosen} primitive {pi}: indices accessor {ix} is {} of componentType {ct}; glTF indices are unsigned-integer SCALARs",
                            ia["type"]
                        )));
                    }
                    let (idx, _) = self.accessor(ix)?;
                    if idx.len() % 3 != 0 {
                        return Err(self.e(format!(
                            "mesh {chosen} primitive {pi}: {} indices is not a whole number of triangles",
                            idx.len()
                        )));
                    }
                    for (t, tri) in idx.chunks_exact(3).enumerate() {
                        let mut o = [0u32; 3];
                        for k in 0..3 {
                            let x = tri[k] as usize;
                            if x >= nv {
                                return Err(self.e(format!(
                                    "mesh {chosen} primitive {pi}: triangle {t} uses vertex {x}, the primitive has {nv}"
                                )));
                            }
                            o[k] = base + x as u32;
                        }
                        tris.push(o);
                    }
                }
                None => {
                    if nv % 3 != 0 {
                        return Err(self.e(format!(
                            "mesh {chosen} primitive {pi}: {nv} unindexed vertices is not a whole number of triangles"
                        )));
                    }
                    for t in 0..nv / 3 {
                        tris.push([
                            base + 3 * t as u32,
                            base + 3 * t as u32 + 1,
                            base + 3 * t as u32 + 2,
                        ]);
                    }
                }
            }
            let targets = p["targets"].as_array().cloned().unwrap_or_default();
            if targets.len() != target_count {
                return Err(self.e(format!(
                    "mesh {chosen} primitive {pi} has {} morph targets, primitive 0 has {target_count}",
                    targets.len()
                )));
            }
            for (k, t) in targets.iter().enumerate() {
                match t["POSITION"].as_u64() {
                    Some(a) => {
                        let (d, _) = self.accessor(a)?;
                        if d.len() != 3 * nv {
                            return Err(self.e(format!(
                                "mesh {chosen} primitive {pi} target {k}: POSITION has {} vertices, the primitive {nv}",
                                d.len() / 3
                            )));
                        }
                        for q in d.chunks_exact(3) {
                            let x = xform_vec(&world, [q[0], q[1], q[2]]);
                            deltas[k].push([x[0] as f32, x[1] as f32, x[2] as f32]);
                        }
                    }
                    None => deltas[k].extend(std::iter::repeat_n([0.0f32; 3], nv)),
                }
            }
        }
        let names: Vec<String> = (0..target_count)
            .map(|k| {
                mesh["extras"]["targetNames"][k]
                    .as_str()
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("target_{k}"))
            })
            .collect();
        let default_weights = self.default_weights(mesh, node, chosen, target_count)?;
        let (times, weights, interpolation, clips) = match node {
            Some(n) => self.weight_tracks(n, target_count, opts)?,
            None => (Vec::new(), Vec::new(), Interpolation::Linear, Vec::new()),
        };
        Ok(Animation {
            source: self.name.to_string(),
            rest,
            triangles: tris,
            content: Content::Targets {
                names,
                deltas,
                times,
                weights,
                interpolation,
                clips,
                default_weights,
            },
        })
    }

    /// The pose mesh `chosen` shows when no animation plays: its node's `weights`, which
    /// glTF says take precedence, else the mesh's; empty when neither has them or they are
    /// all 0. A list that is not one number per target is refused unless it is all zeros.
    fn default_weights(
        &self,
        mesh: &Value,
        node: Option<usize>,
        chosen: usize,
        k: usize,
    ) -> Result<Vec<f32>> {
        let (w, whose) = match node {
            Some(n) if !self.json["nodes"][n]["weights"].is_null() => {
                (&self.json["nodes"][n]["weights"], format!("node {n}"))
            }
            _ => (&mesh["weights"], format!("mesh {chosen}")),
        };
        if w.is_null() {
            return Ok(Vec::new());
        }
        let list = w
            .as_array()
            .ok_or_else(|| self.e(format!("{whose}: weights is not an array")))?;
        // Zeros are the default anyway: a list of them left at a stale length loses nothing.
        if list.iter().all(|x| x.as_f64() == Some(0.0)) {
            return Ok(Vec::new());
        }
        if list.len() != k {
            return Err(self.e(format!(
                "{whose} has {} default weights for {k} morph targets",
                list.len()
            )));
        }
        let mut out = Vec::with_capacity(k);
        for (j, x) in list.iter().enumerate() {
            let v = x
                .as_f64()
                .map(|v| v as f32)
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    self.e(format!(
                        "{whose}: default weight {j} ({x}) is not a finite number"
                    ))
                })?;
            out.push(v);
        }
        if out.iter().all(|&v| v == 0.0) {
            out.clear();
        }
        Ok(out)
    }

    /// Weight channels of `node`, animations back to back: LINEAR and STEP tracks at their
    /// own keys (the interpolation is kept); CUBICSPLINE tracks resampled on each key
    /// interval finely enough that linear interpolation stays within [`CUBIC_TOLERANCE`] of
    /// the spline (the chord bound h²/8 · max|p''|, exact for a cubic's linear second
    /// derivative).
    fn weight_tracks(&self, node: usize, k: usize, opts: &Options) -> Result<WeightTrack> {
        let anims = self.json["animations"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        if let Some(sel) = &opts.animation {
            let found = anims.iter().enumerate().any(|(ai, a)| {
                a["name"].as_str() == Some(sel.as_str()) || sel.parse::<usize>().ok() == Some(ai)
            });
            if !found {
                return Err(self.e(format!(
                    "no animation named or numbered '{sel}' ({} animations in the file)",
                    anims.len()
                )));
            }
        }
        let mut times = Vec::new();
        let mut weights: Vec<Vec<f32>> = Vec::new();
        let mut offset = 0.0f64;
        let mut kept: Option<(Interpolation, usize)> = None;
        let mut clips = Vec::new();
        let row_bytes = 4 * k as u64 + 32;
        for (ai, a) in anims.iter().enumerate() {
            if let Some(sel) = &opts.animation {
                if a["name"].as_str() != Some(sel.as_str()) && sel.parse::<usize>().ok() != Some(ai)
                {
                    continue;
                }
            }
            for ch in a["channels"].as_array().into_iter().flatten() {
                if ch["target"]["node"].as_u64() != Some(node as u64)
                    || ch["target"]["path"].as_str() != Some("weights")
                {
                    continue;
                }
                let s = &a["samplers"][ch["sampler"].as_u64().unwrap_or(u64::MAX) as usize];
                if s.is_null() {
                    return Err(self.e(format!(
                        "animation {ai}: channel refers to a missing sampler"
                    )));
                }
                let (t, _) = self.accessor(s["input"].as_u64().unwrap_or(u64::MAX))?;
                let (v, _) = self.accessor(s["output"].as_u64().unwrap_or(u64::MAX))?;
                let interp = s["interpolation"].as_str().unwrap_or("LINEAR");
                let (cubic, mode) = match interp {
                    "LINEAR" => (false, Interpolation::Linear),
                    "STEP" => (false, Interpolation::Step),
                    "CUBICSPLINE" => (true, Interpolation::Linear),
                    x => {
                        return Err(self.e(format!(
                            "animation {ai}: unknown sampler interpolation {x:?}"
                        )));
                    }
                };
                match kept {
                    Some((m, first)) if m != mode => {
                        return Err(self.e(format!(
                            "animation {first} plays its weights {} and animation {ai} {}: fxz keeps one interpolation per track; select one animation",
                            interp_name(m),
                            interp_name(mode)
                        )));
                    }
                    _ => kept = Some((mode, ai)),
                }
                let per = if cubic { 3 * k } else { k };
                if t.is_empty() || v.len() != t.len() * per {
                    return Err(self.e(format!(
                        "animation {ai}: sampler has {} keys but {} output values ({per} per key expected)",
                        t.len(),
                        v.len()
                    )));
                }
                if let Some(f) = t.iter().position(|x| !x.is_finite()) {
                    return Err(self.e(format!(
                        "animation {ai}: key time {f} is not finite ({})",
                        t[f]
                    )));
                }
                if t.windows(2).any(|w| !(w[1] > w[0])) {
                    return Err(self.e(format!(
                        "animation {ai}: key times are not strictly increasing"
                    )));
                }
                let start = if times.is_empty() {
                    0.0
                } else {
                    offset - t[0] + 1.0 / 30.0
                };
                clips.push(super::Clip {
                    name: a["name"]
                        .as_str()
                        .map_or_else(|| format!("animation_{ai}"), str::to_string),
                    first_key: times.len(),
                });
                let value = |ki: usize, j: usize| v[ki * per + if cubic { k } else { 0 } + j];
                for ki in 0..t.len() {
                    self.budget
                        .charge(self.name, &format!("animation {ai} keys"), row_bytes)?;
                    times.push(t[ki] + start);
                    weights.push((0..k).map(|j| value(ki, j) as f32).collect());
                    if !cubic || ki + 1 == t.len() {
                        continue;
                    }
                    let dt = t[ki + 1] - t[ki];
                    let (p0, p1) = (ki * per, (ki + 1) * per);
                    let mut curv = 0.0f64;
                    for j in 0..k {
                        let (v0, b0) = (v[p0 + k + j], dt * v[p0 + 2 * k + j]);
                        let (v1, a1) = (v[p1 + k + j], dt * v[p1 + j]);
                        let d0 = -6.0 * v0 - 4.0 * b0 + 6.0 * v1 - 2.0 * a1;
                        let d1 = 6.0 * v0 + 2.0 * b0 - 6.0 * v1 + 4.0 * a1;
                        curv = curv.max(d0.abs()).max(d1.abs());
                    }
                    if !curv.is_finite() {
                        return Err(self.e(format!(
                            "animation {ai}: CUBICSPLINE tangents at key {ki} are not finite"
                        )));
                    }
                    let n =
                        ((curv / (8.0 * CUBIC_TOLERANCE)).sqrt().ceil()).clamp(1.0, 256.0) as usize;
                    for q in 1..n {
                        self.budget.charge(
                            self.name,
                            &format!("animation {ai} keys"),
                            row_bytes,
                        )?;
                        let u = q as f64 / n as f64;
                        let (u2, u3) = (u * u, u * u * u);
                        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
                        let h10 = u3 - 2.0 * u2 + u;
                        let h01 = -2.0 * u3 + 3.0 * u2;
                        let h11 = u3 - u2;
                        times.push(t[ki] + u * dt + start);
                        weights.push(
                            (0..k)
                                .map(|j| {
                                    (h00 * v[p0 + k + j]
                                        + h10 * dt * v[p0 + 2 * k + j]
                                        + h01 * v[p1 + k + j]
                                        + h11 * dt * v[p1 + j])
                                        as f32
                                })
                                .collect(),
                        );
                    }
                }
                offset = times.last().copied().unwrap_or(0.0);
                break;
            }
        }
        let mode = kept.map_or(Interpolation::Linear, |(m, _)| m);
        Ok((times, weights, mode, clips))
    }
}

/// Key times, weights per key, interpolation and clips of a mesh's weight animations.
type WeightTrack = (Vec<f64>, Vec<Vec<f32>>, Interpolation, Vec<super::Clip>);

/// Largest weight deviation between a CUBICSPLINE track and the linear resampling of it
/// that [`read`] returns.
pub const CUBIC_TOLERANCE: f64 = 1e-4;

fn interp_name(m: Interpolation) -> &'static str {
    match m {
        Interpolation::Step => "STEP",
        Interpolation::Linear => "LINEAR",
    }
}

/// A document of JSON alone (no buffers read): for choosing meshes and walking nodes.
fn json_only(name: &str, json: Value) -> Doc<'_> {
    Doc {
        name,
        json,
        buffers: Vec::new(),
        meshopt: Default::default(),
        budget: Budget::new(0),
    }
}

/// The JSON of a `.glb` and its binary chunk, and the index of the mesh [`read`] would pick
/// with `opts`.
///
/// # Errors
/// As [`read`] for the container, the JSON and the mesh choice.
pub(crate) fn glb_json(
    bytes: &[u8],
    name: &str,
    opts: &Options,
) -> Result<(Value, Vec<u8>, usize)> {
    if !bytes.starts_with(b"glTF") {
        return Err(err(name, "not a .glb (binary glTF)"));
    }
    let (json_bytes, bin) = split_glb(bytes, name)?;
    let json: Value =
        serde_json::from_slice(json_bytes).map_err(|e| err(name, format!("invalid JSON: {e}")))?;
    let doc = json_only(name, json);
    let chosen = doc.chosen_mesh(opts)?;
    Ok((
        doc.json,
        bin.map(<[u8]>::to_vec).unwrap_or_default(),
        chosen,
    ))
}

/// Puts new morph-target position deltas (model units, the vertex order [`read`] gives:
/// primitives back to back) into a GLB template for the mesh [`read`] would pick, and
/// returns the new GLB. Everything else in the template (materials, textures, skins, other
/// meshes, node and weight animations, extensions) is kept: the new deltas go into new
/// float accessors appended to the binary chunk, in the mesh's own space (the mesh node's
/// world transform undone, so a `KHR_mesh_quantization` node scale still applies), and the
/// old target accessors are left unreferenced. Normal and tangent deltas stay the
/// template's own.
///
/// # Errors
/// [`Error::Input`] for a template that is not a GLB, whose mesh has another vertex or
/// target count, whose buffer 0 is not the binary chunk, or whose mesh transform is singular.
pub fn replace_targets(
    bytes: &[u8],
    name: &str,
    opts: &Options,
    deltas: &[Vec<[f32; 3]>],
) -> Result<Vec<u8>> {
    replace_target_attributes(bytes, name, opts, "POSITION", deltas)
}

/// [`replace_targets`] for any VEC3 target attribute (`POSITION`, `NORMAL`): new float
/// accessors for `attribute` of every target, the old ones left unreferenced.
///
/// # Errors
/// As [`replace_targets`].
pub fn replace_target_attributes(
    bytes: &[u8],
    name: &str,
    opts: &Options,
    attribute: &str,
    deltas: &[Vec<[f32; 3]>],
) -> Result<Vec<u8>> {
    let (json, bin, chosen) = glb_json(bytes, name, opts)?;
    let doc = json_only(name, json);
    let node = doc.json["nodes"].as_array().and_then(|ns| {
        ns.iter()
            .position(|n| n["mesh"].as_u64() == Some(chosen as u64))
    });
    let world = node
        .filter(|_| !opts.mesh_space)
        .and_then(|n| doc.node_world(n))
        .unwrap_or_else(identity);
    let inv = invert3(&world).ok_or_else(|| {
        err(
            name,
            format!("mesh {chosen}: the node transform is singular"),
        )
    })?;
    let mut json = doc.json;
    if json["buffers"][0]["uri"].is_string() {
        return Err(err(
            name,
            "buffer 0 has a URI: fxz appends to the GLB binary chunk",
        ));
    }
    let prims = json["meshes"][chosen]["primitives"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let mut counts = Vec::with_capacity(prims.len());
    for (pi, p) in prims.iter().enumerate() {
        let t = p["targets"].as_array().map_or(0, |t| t.len());
        if t != deltas.len() {
            return Err(err(
                name,
                format!(
                    "mesh {chosen} primitive {pi} has {t} morph targets, the .fxz {}",
                    deltas.len()
                ),
            ));
        }
        let count = p["attributes"]["POSITION"]
            .as_u64()
            .and_then(|a| json["accessors"][a as usize]["count"].as_u64())
            .ok_or_else(|| {
                err(
                    name,
                    format!("mesh {chosen} primitive {pi}: no POSITION count"),
                )
            })?;
        counts.push(count as usize);
    }
    // Checked: the counts come from the template, which may lie.
    let total = counts
        .iter()
        .try_fold(0usize, |a, &c| a.checked_add(c))
        .unwrap_or(usize::MAX);
    if let Some(d) = deltas.iter().find(|d| d.len() != total) {
        return Err(err(
            name,
            format!("mesh {chosen} has {total} vertices, the .fxz {}", d.len()),
        ));
    }
    let mut bin = bin;
    let mut views = json["bufferViews"].as_array().cloned().unwrap_or_default();
    let mut accessors = json["accessors"].as_array().cloned().unwrap_or_default();
    let mut base = 0usize;
    for (pi, &count) in counts.iter().enumerate() {
        for (k, d) in deltas.iter().enumerate() {
            while bin.len() % 4 != 0 {
                bin.push(0);
            }
            let off = bin.len();
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for v in &d[base..base + count] {
                let l = xform_vec(&inv, [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]);
                for a in 0..3 {
                    let x = l[a] as f32;
                    bin.extend_from_slice(&x.to_le_bytes());
                    lo[a] = lo[a].min(x);
                    hi[a] = hi[a].max(x);
                }
            }
            if count == 0 {
                (lo, hi) = ([0.0; 3], [0.0; 3]);
            }
            views.push(serde_json::json!({"buffer": 0, "byteOffset": off, "byteLength": count * 12, "target": 34962}));
            accessors.push(serde_json::json!({"bufferView": views.len() - 1, "componentType": 5126, "count": count, "type": "VEC3", "min": lo, "max": hi}));
            // Checked access: serde_json's index-assignment panics on a non-object, and a
            // template is untrusted.
            let target = json
                .get_mut("meshes")
                .and_then(|m| m.get_mut(chosen))
                .and_then(|m| m.get_mut("primitives"))
                .and_then(|p| p.get_mut(pi))
                .and_then(|p| p.get_mut("targets"))
                .and_then(|t| t.get_mut(k))
                .and_then(Value::as_object_mut)
                .ok_or_else(|| {
                    err(
                        name,
                        format!("mesh {chosen} primitive {pi}: morph target {k} is not an object"),
                    )
                })?;
            target.insert(attribute.into(), serde_json::json!(accessors.len() - 1));
        }
        base += count;
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    json["bufferViews"] = Value::Array(views);
    json["accessors"] = Value::Array(accessors);
    match json.get_mut("buffers").and_then(Value::as_array_mut) {
        Some(b) if !b.is_empty() => match b[0].as_object_mut() {
            Some(b0) => {
                b0.insert("byteLength".into(), serde_json::json!(bin.len()));
            }
            None => return Err(err(name, "buffer 0 is not an object")),
        },
        _ => {
            if let Some(o) = json.as_object_mut() {
                o.insert(
                    "buffers".into(),
                    serde_json::json!([{"byteLength": bin.len()}]),
                );
            }
        }
    }
    super::glb::container(&json, &bin)
}

/// Inverse of the linear (upper-left 3 × 3) part of `m`, as a 4 × 4 with no translation.
fn invert3(m: &[[f64; 4]; 4]) -> Option<[[f64; 4]; 4]> {
    let a = |i: usize, j: usize| m[i][j];
    let det = a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
        - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
        + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
    if !(det.abs() > 1e-300) || !det.is_finite() {
        return None;
    }
    let mut r = identity();
    for i in 0..3 {
        for j in 0..3 {
            // Cofactor of (j, i) over the determinant.
            let (r0, r1) = (
                [0, 1, 2]
                    .iter()
                    .filter(|&&x| x != j)
                    .copied()
                    .collect::<Vec<_>>(),
                [0, 1, 2]
                    .iter()
                    .filter(|&&x| x != i)
                    .copied()
                    .collect::<Vec<_>>(),
            );
            let minor = a(r0[0], r1[0]) * a(r0[1], r1[1]) - a(r0[0], r1[1]) * a(r0[1], r1[0]);
            let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
            r[i][j] = sign * minor / det;
        }
    }
    Some(r)
}

fn identity() -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for (i, r) in m.iter_mut().enumerate() {
        r[i] = 1.0;
    }
    m
}

fn matmul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// A node's local matrix (row-major), from `matrix` or TRS.
fn local(n: &Value) -> [[f64; 4]; 4] {
    if let Some(m) = n["matrix"].as_array().filter(|m| m.len() == 16) {
        let mut out = [[0.0; 4]; 4];
        for c in 0..4 {
            for r in 0..4 {
                out[r][c] = m[c * 4 + r].as_f64().unwrap_or(0.0);
            }
        }
        return out;
    }
    let g = |k: &str, i: usize, d: f64| n[k][i].as_f64().unwrap_or(d);
    let (tx, ty, tz) = (
        g("translation", 0, 0.0),
        g("translation", 1, 0.0),
        g("translation", 2, 0.0),
    );
    let (x, y, z, w) = (
        g("rotation", 0, 0.0),
        g("rotation", 1, 0.0),
        g("rotation", 2, 0.0),
        g("rotation", 3, 1.0),
    );
    let (sx, sy, sz) = (g("scale", 0, 1.0), g("scale", 1, 1.0), g("scale", 2, 1.0));
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [
        [r[0][0] * sx, r[0][1] * sy, r[0][2] * sz, tx],
        [r[1][0] * sx, r[1][1] * sy, r[1][2] * sz, ty],
        [r[2][0] * sx, r[2][1] * sy, r[2][2] * sz, tz],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn xform_point(m: &[[f64; 4]; 4], p: [f64; 3]) -> [f64; 3] {
    let v = xform_vec(m, p);
    [v[0] + m[0][3], v[1] + m[1][3], v[2] + m[2][3]]
}

fn xform_vec(m: &[[f64; 4]; 4], p: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2],
        m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2],
        m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2],
    ]
}

/// meshopt vertex decoding for any stride that is a multiple of 4 up to 128 bytes (the
/// extension requires a multiple of 4 ≤ 256; glTF tools write ≤ 64).
fn decode_attributes(
    src: &[u8],
    count: usize,
    stride: usize,
) -> std::result::Result<Vec<u8>, String> {
    macro_rules! by_words {
        ($($k:literal)*) => {
            match stride / 4 {
                $($k => {
                    let v: Vec<[u32; $k]> = meshopt::decode_vertex_buffer(src, count).map_err(|e| e.to_string())?;
                    Ok(v.iter().flatten().flat_map(|w| w.to_le_bytes()).collect())
                })*
                _ => Err(format!("vertex stride {stride} is not supported")),
            }
        };
    }
    if !stride.is_multiple_of(4) {
        return Err(format!("vertex stride {stride} is not a multiple of 4"));
    }
    by_words!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32)
}

/// The extension's filters, in place on little-endian bytes.
fn apply_filter(data: &mut [u8], stride: usize, filter: &str) -> std::result::Result<(), String> {
    fn chunks4<T: Copy + Default>(d: &[u8], size: usize, conv: impl Fn(&[u8]) -> T) -> Vec<[T; 4]> {
        d.chunks_exact(4 * size)
            .map(|c| {
                [
                    conv(&c[..size]),
                    conv(&c[size..2 * size]),
                    conv(&c[2 * size..3 * size]),
                    conv(&c[3 * size..]),
                ]
            })
            .collect()
    }
    match (filter, stride) {
        ("NONE", _) => Ok(()),
        ("OCTAHEDRAL", 4) => {
            let mut v = chunks4(data, 1, |b| b[0] as i8);
            meshopt::decode_filter_oct(&mut v);
            for (o, x) in data.iter_mut().zip(v.iter().flatten()) {
                *o = *x as u8;
            }
            Ok(())
        }
        ("OCTAHEDRAL", 8) | ("QUATERNION", 8) => {
            let mut v = chunks4(data, 2, |b| i16::from_le_bytes([b[0], b[1]]));
            if filter == "OCTAHEDRAL" {
                meshopt::decode_filter_oct(&mut v);
            } else {
                meshopt::decode_filter_quat(&mut v);
            }
            for (o, x) in data.chunks_exact_mut(2).zip(v.iter().flatten()) {
                o.copy_from_slice(&x.to_le_bytes());
            }
            Ok(())
        }
        ("EXPONENTIAL", s) if s % 4 == 0 => {
            let mut v: Vec<[u32; 1]> = data
                .chunks_exact(4)
                .map(|c| [u32::from_le_bytes([c[0], c[1], c[2], c[3]])])
                .collect();
            meshopt::decode_filter_exp(&mut v);
            for (o, x) in data.chunks_exact_mut(4).zip(v.iter().flatten()) {
                o.copy_from_slice(&x.to_le_bytes());
            }
            Ok(())
        }
        (f, s) => Err(format!("filter {f} with stride {s} is not supported")),
    }
}
