//! Development aid: how many bytes each part of a file's streams costs under zstd -19 and
//! under the range coder, to choose codings by measurement:
//! `cargo run --release --example stream_sizes FILE.fxz`.
use fxz::entropy;
use fxz::quant::put_svarint;

fn zstd_len(v: &[u8]) -> usize {
    zstd::bulk::compress(v, 19).map(|c| c.len()).unwrap_or(0)
}

fn report(name: &str, vals: &[i64]) {
    let mut sv = Vec::new();
    for &x in vals {
        put_svarint(&mut sv, x);
    }
    let mut e = entropy::Encoder::new();
    let mut m = entropy::models(1);
    for &x in vals {
        e.int(&mut m[0], x);
    }
    println!(
        "{name:12} {:>9} values  svarint+zstd {:>8}  range {:>8}",
        vals.len(),
        zstd_len(&sv),
        e.finish().len()
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: stream_sizes FILE.fxz")?;
    let bytes = std::fs::read(&path)?;
    let (m, _) = fxz::decode::parse(&bytes, &fxz::Limits::default())?;
    let mut t = Vec::new();
    let mut prev = 0i64;
    for tri in &m.triangles {
        let a = tri[0] as i64;
        t.extend([a - prev, tri[1] as i64 - a, tri[2] as i64 - a]);
        prev = a;
    }
    report("triangles", &t);
    println!("fifo coder, welded order: {}", fifo_code(&m.triangles));
    // Triangles in breadth-first order over shared edges.
    let tris0 = m.triangles.clone();
    let mut by_edge: std::collections::HashMap<(u32, u32), Vec<usize>> = Default::default();
    for (i, t) in tris0.iter().enumerate() {
        for r in 0..3 {
            let (a, b) = (t[r], t[(r + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(i);
        }
    }
    let mut seen = vec![false; tris0.len()];
    let mut order = Vec::new();
    for s0 in 0..tris0.len() {
        if seen[s0] {
            continue;
        }
        seen[s0] = true;
        let mut q = std::collections::VecDeque::from([s0]);
        while let Some(i) = q.pop_front() {
            order.push(i);
            let t = tris0[i];
            for r in 0..3 {
                let (a, b) = (t[r], t[(r + 1) % 3]);
                for &j in &by_edge[&(a.min(b), a.max(b))] {
                    if !seen[j] {
                        seen[j] = true;
                        q.push_back(j);
                    }
                }
            }
        }
    }
    let bfs: Vec<[u32; 3]> = order.iter().map(|&i| tris0[i]).collect();
    // Depth-first (stack) too.
    let depth = {
        let mut seen = vec![false; tris0.len()];
        let mut out = Vec::new();
        for s0 in 0..tris0.len() {
            if seen[s0] {
                continue;
            }
            let mut st = vec![s0];
            while let Some(i) = st.pop() {
                if seen[i] {
                    continue;
                }
                seen[i] = true;
                out.push(tris0[i]);
                let t = tris0[i];
                for r in (0..3).rev() {
                    let (a, b) = (t[r], t[(r + 1) % 3]);
                    for &j in &by_edge[&(a.min(b), a.max(b))] {
                        if !seen[j] {
                            st.push(j);
                        }
                    }
                }
            }
        }
        out
    };
    for (name, tl) in [("bfs", &bfs), ("dfs", &depth)] {
        let mut t = Vec::new();
        let mut prev = 0i64;
        for tri in tl.iter() {
            let a = tri[0] as i64;
            t.extend([a - prev, tri[1] as i64 - a, tri[2] as i64 - a]);
            prev = a;
        }
        report(&format!("{name} deltas"), &t);
        let mut sorted = m.triangles.clone();
        for tr in sorted.iter_mut() {
            let r = (0..3).min_by_key(|&r| tr[r]).unwrap();
            *tr = [tr[r], tr[(r + 1) % 3], tr[(r + 2) % 3]];
        }
        sorted.sort();
        let mut t = Vec::new();
        let mut prev = 0i64;
        for tri in sorted.iter() {
            let a = tri[0] as i64;
            t.extend([a - prev, tri[1] as i64 - a, tri[2] as i64 - a]);
            prev = a;
        }
        report("sorted deltas", &t);
        let mut new_of = vec![u32::MAX; m.welded_count()];
        let mut c = 0;
        for tri in tl.iter() {
            for &v in tri {
                if new_of[v as usize] == u32::MAX {
                    new_of[v as usize] = c;
                    c += 1;
                }
            }
        }
        let rt: Vec<[u32; 3]> = tl.iter().map(|t| t.map(|v| new_of[v as usize])).collect();
        let mut mp = Vec::new();
        let mut prev = 0i64;
        for &w in &m.map {
            let w = new_of[w as usize] as i64;
            mp.push(w - prev);
            prev = w;
        }
        println!("{name}: fifo {}  ", fifo_code(&rt));
        println!("{name}: fifo, original numbering {}", fifo_code(tl));
        report("  map", &mp);
    }
    // Renumbered by first use.
    let mut new_of = vec![u32::MAX; m.welded_count()];
    let mut c = 0;
    for tri in &m.triangles {
        for &v in tri {
            if new_of[v as usize] == u32::MAX {
                new_of[v as usize] = c;
                c += 1;
            }
        }
    }
    let rt: Vec<[u32; 3]> = m
        .triangles
        .iter()
        .map(|t| t.map(|v| new_of[v as usize]))
        .collect();
    println!("fifo coder, first-use order: {}", fifo_code(&rt));
    let mut mp = Vec::new();
    let mut prev = 0i64;
    for &w in &m.map {
        let w = new_of[w as usize] as i64;
        mp.push(w - prev);
        prev = w;
    }
    report("map (first use)", &mp);
    let n = m.welded_count();
    let (order, parent) = fxz::model::traversal_order(n, &m.triangles);
    let mut p = Vec::new();
    for &v in &order {
        for a in 0..3 {
            let pr = match parent[v as usize] {
                u32::MAX => 0,
                u => m.positions.q[3 * u as usize + a],
            };
            p.push(m.positions.q[3 * v as usize + a] - pr);
        }
    }
    report("positions", &p);
    let mut mp = Vec::new();
    let mut prev = 0i64;
    for &w in &m.map {
        mp.push(w as i64 - prev);
        prev = w as i64;
    }
    report("map", &mp);
    if let Some(w) = &m.weights {
        let k = m.target_count as usize;
        let d: Vec<i64> = (0..w.q.len())
            .map(|i| w.q[i] - if i >= k { w.q[i - k] } else { 0 })
            .collect();
        report("weights", &d);
    }
    Ok(())
}

/// Experimental connectivity coder: edge FIFO / vertex FIFO / next-new counter, coded with
/// the range coder; returns bytes.
pub fn fifo_code(tris: &[[u32; 3]]) -> usize {
    let mut e = entropy::Encoder::new();
    let mut m = entropy::models(8);
    let mut edges: std::collections::VecDeque<(u32, u32)> = Default::default();
    let mut verts: std::collections::VecDeque<u32> = Default::default();
    let mut next = 0u32;
    let code_vertex = |e: &mut entropy::Encoder,
                       m: &mut Vec<entropy::IntModel>,
                       verts: &mut std::collections::VecDeque<u32>,
                       next: &mut u32,
                       z: u32| {
        if std::env::var("FIFO_DELTA").is_ok() {
            if let Some(k) = verts.iter().position(|&v| v == z) {
                e.uint(&mut m[2], 1 + k as u64);
            } else {
                e.uint(&mut m[2], 0);
                e.int(&mut m[3], z as i64 - *next as i64);
                *next = z;
            }
        } else if z == *next {
            e.uint(&mut m[2], 0);
            *next += 1;
        } else if let Some(k) = verts.iter().position(|&v| v == z) {
            e.uint(&mut m[2], 1 + k as u64);
        } else {
            e.uint(&mut m[2], 17);
            e.int(&mut m[3], z as i64 - *next as i64);
            *next = (*next).max(z + 1);
        }
        if let Some(k) = verts.iter().position(|&v| v == z) {
            verts.remove(k);
        }
        verts.push_front(z);
        verts.truncate(16);
    };
    for t in tris {
        let mut found = None;
        'o: for r in 0..3 {
            let (x, y, z) = (t[r], t[(r + 1) % 3], t[(r + 2) % 3]);
            for (k, &(p, q)) in edges.iter().enumerate() {
                if p == y && q == x {
                    found = Some((k, z, x, y));
                    break 'o;
                }
            }
        }
        match found {
            Some((k, z, x, y)) => {
                e.uint(&mut m[0], 1 + k as u64);
                code_vertex(&mut e, &mut m, &mut verts, &mut next, z);
                edges.push_front((y, z));
                edges.push_front((z, x));
            }
            None => {
                e.uint(&mut m[0], 0);
                for &z in t {
                    code_vertex(&mut e, &mut m, &mut verts, &mut next, z);
                }
                edges.push_front((t[0], t[1]));
                edges.push_front((t[1], t[2]));
                edges.push_front((t[2], t[0]));
            }
        }
        edges.truncate(16);
    }
    e.finish().len()
}
