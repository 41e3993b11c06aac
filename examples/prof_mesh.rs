//! Development aid: bytes of the connectivity stream of a glTF's mesh as numbered in the file
//! and renumbered by first use in the encoder's canonical traversal (what a vertex reorder
//! would save): `cargo run --release --example prof_mesh FILE.glb`.
use fxz::entropy::{Encoder, models};

fn bytes(tris: &[[u32; 3]]) -> usize {
    let mut e = Encoder::new();
    let mut m = models(4);
    fxz::connectivity::encode(&mut e, &mut m, tris);
    e.finish().len()
}

/// Kinds: how many triangles name an edge (by FIFO slot), and how many vertices come from
/// the vertex FIFO or explicitly.
fn stats(tris: &[[u32; 3]]) {
    use std::collections::VecDeque;
    let (mut edges, mut verts): (VecDeque<(u32, u32)>, VecDeque<u32>) = Default::default();
    let mut slot = [0usize; 17];
    let (mut vf, mut ve) = (0usize, 0usize);
    let mut touch = |verts: &mut VecDeque<u32>, z: u32| {
        match verts.iter().position(|&v| v == z) {
            Some(k) => {
                vf += 1;
                verts.remove(k);
            }
            None => ve += 1,
        }
        verts.push_front(z);
        verts.truncate(16);
    };
    for &[a, b, c] in tris {
        match edges.iter().position(|&(p, q)| p == b && q == a) {
            Some(k) => {
                slot[1 + k] += 1;
                touch(&mut verts, c);
                for x in [(b, c), (c, a)] {
                    edges.push_front(x);
                }
            }
            None => {
                slot[0] += 1;
                for z in [a, b, c] {
                    touch(&mut verts, z);
                }
                for x in [(a, b), (b, c), (c, a)] {
                    edges.push_front(x);
                }
            }
        }
        edges.truncate(16);
    }
    println!("edge slots (0 = none): {slot:?}; vertices from FIFO {vf}, explicit {ve}");
}

/// The coder with a neighbour code for the new vertex of a triangle across an edge (a, b):
/// C4 = 0 falls back to the vertex FIFO / explicit index; j ≥ 1 is the j-th vertex adjacent
/// to b, then to a, in already-coded triangles (insertion order, a and b left out).
fn bytes_neighbour(tris: &[[u32; 3]], n: usize, use_fresh: bool) -> usize {
    use std::collections::VecDeque;
    let mut e = Encoder::new();
    let mut m = models(5);
    let (mut edges, mut verts): (VecDeque<(u32, u32)>, VecDeque<u32>) = Default::default();
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut last = 0i64;
    let mut fresh = 0u32;
    let mut vertex = |e: &mut Encoder,
                      m: &mut [fxz::entropy::IntModel],
                      verts: &mut VecDeque<u32>,
                      last: &mut i64,
                      z: u32| {
        match verts.iter().position(|&v| v == z) {
            Some(k) => e.uint(&mut m[1], 2 + k as u64),
            None if use_fresh && z == fresh => {
                e.uint(&mut m[1], 1);
                fresh += 1;
            }
            None => {
                if use_fresh && z > fresh {
                    panic!("not first-use order")
                }
                e.uint(&mut m[1], 0);
                e.int(&mut m[2], i64::from(z) - *last);
            }
        }
        *last = i64::from(z);
    };
    let touch = |verts: &mut VecDeque<u32>, z: u32| {
        if let Some(k) = verts.iter().position(|&v| v == z) {
            verts.remove(k);
        }
        verts.push_front(z);
        verts.truncate(16);
    };
    let link = |adj: &mut Vec<Vec<u32>>, t: [u32; 3]| {
        for r in 0..3 {
            let (p, q) = (t[r], t[(r + 1) % 3]);
            if !adj[p as usize].contains(&q) {
                adj[p as usize].push(q);
            }
            if !adj[q as usize].contains(&p) {
                adj[q as usize].push(p);
            }
        }
    };
    for &[a, b, c] in tris {
        match edges.iter().position(|&(p, q)| p == b && q == a) {
            Some(k) => {
                e.uint(&mut m[0], 1 + k as u64);
                let mut cand: Vec<u32> = Vec::new();
                for &x in adj[b as usize].iter().chain(&adj[a as usize]) {
                    if x != a && x != b && !cand.contains(&x) {
                        cand.push(x);
                    }
                }
                match cand.iter().position(|&x| x == c) {
                    Some(j) => {
                        e.uint(&mut m[4], 1 + j as u64);
                        last = i64::from(c);
                    }
                    None => {
                        e.uint(&mut m[4], 0);
                        last = i64::from(b);
                        vertex(&mut e, &mut m, &mut verts, &mut last, c);
                    }
                }
                touch(&mut verts, c);
                for x in [(b, c), (c, a)] {
                    edges.push_front(x);
                }
            }
            None => {
                e.uint(&mut m[0], 0);
                for z in [a, b, c] {
                    vertex(&mut e, &mut m, &mut verts, &mut last, z);
                    touch(&mut verts, z);
                }
                for x in [(a, b), (b, c), (c, a)] {
                    edges.push_front(x);
                }
            }
        }
        link(&mut adj, [a, b, c]);
        edges.truncate(16);
    }
    e.finish().len()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: prof_mesh FILE.glb")?;
    let a = fxz::io::read(std::path::Path::new(&path), None)?;
    let s = fxz::mesh::Surface::weld(&a.rest, &a.triangles, &[], Default::default())?;
    let t = fxz::connectivity::canonical_order(&s.triangles);
    let mut order = vec![u32::MAX; s.vertex_count()];
    let mut next = 0u32;
    let renum: Vec<[u32; 3]> = t
        .iter()
        .map(|tri| {
            tri.map(|v| {
                if order[v as usize] == u32::MAX {
                    order[v as usize] = next;
                    next += 1;
                }
                order[v as usize]
            })
        })
        .collect();
    println!(
        "{} triangles: as numbered {} B, renumbered by traversal {} B",
        t.len(),
        bytes(&t),
        bytes(&renum)
    );
    stats(&t);
    println!(
        "with a neighbour code: as numbered {} B; renumbered with a fresh code {} B",
        bytes_neighbour(&t, s.vertex_count(), false),
        bytes_neighbour(&renum, s.vertex_count(), true)
    );
    Ok(())
}
