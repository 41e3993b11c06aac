//! Development aid: bytes of MESH's range-coded stream (connectivity and output map) for a
//! file's mesh as numbered by the weld and renumbered by first use, as the encoder writes it:
//! `cargo run --release --example prof_mesh FILE…`.
use fxz::entropy::{Encoder, models};
use fxz::format::mesh::{CONTEXTS, canonical_order, encode, first_use_order};

fn bytes(tris: &[[u32; 3]], map: &[u32], n: usize) -> usize {
    let mut e = Encoder::new();
    let mut m = models(CONTEXTS);
    encode(&mut e, &mut m, tris, map, n);
    e.finish().len()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.is_empty() {
        return Err("usage: prof_mesh FILE…".into());
    }
    for path in paths {
        let a = fxz::io::read(std::path::Path::new(&path), None)?;
        let mut s = fxz::mesh::Surface::weld(
            &a.rest,
            &a.triangles,
            &a.motion_arrays(),
            Default::default(),
        )?;
        let n = s.vertex_count();
        s.triangles = canonical_order(&s.triangles);
        let as_welded = bytes(&s.triangles, &s.file_to_welded, n);
        s.renumber(&first_use_order(&s.triangles, n));
        let renumbered = bytes(&s.triangles, &s.file_to_welded, n);
        println!(
            "{path}: {} output vertices, {n} welded, {} triangles: {as_welded} B as welded, {renumbered} B renumbered by first use",
            s.file_to_welded.len(),
            s.triangles.len()
        );
    }
    Ok(())
}
