//! Caller-set bounds on what a `.fxz` file may make the decoder do. Every count and size in
//! a file is checked against these before anything is allocated.

/// Bounds applied while opening a file. The defaults admit every realistic face and body
/// animation (the largest corpus file, ICT-FaceKit: 26,719 vertices, 335 frames, 55 targets)
/// with a wide margin while keeping what a hostile file can make an open allocate to about
/// 1 GiB for the arrays the header's counts determine, plus at most `max_memory_bytes` for
/// an implicit basis's sparse factor (its fill, known from the symbolic analysis before the
/// numeric factorisation) — 2 GiB at worst with the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest accepted file, bytes. Default 1 GiB.
    pub max_input_bytes: u64,
    /// Most sections in the table. Default 64 (v1 defines 9 kinds).
    pub max_sections: u32,
    /// Largest total of decompressed section bytes. Default 256 MiB.
    pub max_decompressed_bytes: u64,
    /// Most vertices (file or welded). Default 4,000,000 (a film-resolution head is ~1M).
    pub max_vertices: u32,
    /// Most triangles. Default 8,000,000.
    pub max_triangles: u32,
    /// Most frames (key times). Default 1,000,000 (9 hours at 30 fps).
    pub max_frames: u32,
    /// Most morph targets. Default 4,096.
    pub max_targets: u32,
    /// Most control points. Default 4,096 (the paper uses 47; fxz rarely needs 1,000).
    pub max_control_points: u32,
    /// Largest dense array the decoder builds at open time (the basis n × m, or the
    /// reconstructed targets n × 3 × K), in f64 elements. Default 64 Mi (512 MiB).
    pub max_dense_elements: u64,
    /// Largest total an open may allocate, estimated from the header's counts before
    /// anything is read (model arrays, decoder arrays, the solver's operator; the sparse
    /// factor is bounded by the same figure on its own, before it is allocated). Default 1 GiB.
    pub max_memory_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_input_bytes: 1 << 30,
            max_sections: 64,
            max_decompressed_bytes: 256 << 20,
            max_vertices: 4_000_000,
            max_triangles: 8_000_000,
            max_frames: 1_000_000,
            max_targets: 4096,
            max_control_points: 4096,
            max_dense_elements: 64 << 20,
            max_memory_bytes: 1 << 30,
        }
    }
}
