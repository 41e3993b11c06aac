//! A small software rasteriser for looking at faces: orthographic camera on the +z axis
//! looking at the model (the canonical face frame: y up, face towards +z), z-buffered
//! triangles, Lambert shading from area-weighted vertex normals, and optionally a per-vertex
//! scalar (an error) as a colour map. Output: RGB8 pixels. The work is bounded before any
//! pixel is drawn ([`MAX_RENDER_WORK`]): each triangle costs its rows and its covered pixels,
//! never its bounding box, so slivers are cheap and a hostile mesh is refused.

use crate::decode::Decoder;
use crate::error::{Error, Result};

/// Most pixel tests one [`render`] may do (triangle rows plus covered pixels, summed over
/// triangles): 2³², about 30 times what a face filling an 8,192-pixel-wide image needs.
pub const MAX_RENDER_WORK: u64 = 1 << 32;

/// An RGB image, row-major, top row first.
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub rgb: Vec<u8>,
}

/// The colour map for `t ∈ [0, 1]`: blue → cyan → green → yellow → red.
pub fn colour_map(t: f64) -> [f64; 3] {
    let t = t.clamp(0.0, 1.0) * 4.0;
    let (i, f) = (t.floor().min(3.0) as usize, t - t.floor().min(3.0));
    let stops = [
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
    ];
    let (a, b) = (stops[i], stops[i + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

/// Renders `positions` (n × 3 row-major) with `triangles` into a `width`-pixel-wide image
/// framed on the bounding box of `frame_positions` (so several renders share one camera).
/// `values`, if given, colours each vertex by `value / scale` through [`colour_map`].
pub fn render(
    positions: &[f64],
    triangles: &[[u32; 3]],
    frame_positions: &[f64],
    width: usize,
    values: Option<(&[f64], f64)>,
) -> Result<Image> {
    if width == 0 || width > 1 << 16 {
        return Err(Error::InvalidArgument(format!(
            "render width {width} is not in 1..=65536"
        )));
    }
    if let Some(i) = triangles
        .iter()
        .flatten()
        .find(|&&i| 3 * i as usize + 2 >= positions.len())
    {
        return Err(Error::InvalidArgument(format!(
            "a triangle uses vertex {i}; there are {}",
            positions.len() / 3
        )));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in frame_positions.chunks_exact(3) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let span = [(hi[0] - lo[0]).max(1e-12), (hi[1] - lo[1]).max(1e-12)];
    let margin = 0.05;
    let scale = (width as f64) * (1.0 - 2.0 * margin) / span[0].max(span[1]);
    let height = ((span[1] * scale) / (1.0 - 2.0 * margin)).ceil().max(1.0) as usize;
    let (ox, oy) = (
        width as f64 / 2.0 - scale * (lo[0] + hi[0]) / 2.0,
        height as f64 / 2.0 + scale * (lo[1] + hi[1]) / 2.0,
    );
    let n = positions.len() / 3;
    let at = |i: u32| {
        [
            positions[3 * i as usize],
            positions[3 * i as usize + 1],
            positions[3 * i as usize + 2],
        ]
    };
    let normals = crate::io::glb::vertex_normals_f64(positions, triangles);
    let light = {
        let l = [0.3f64, 0.4, 1.0];
        let s = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        [l[0] / s, l[1] / s, l[2] / s]
    };
    let shade: Vec<f64> = normals
        .iter()
        .map(|nr| {
            let l = (nr[0] * nr[0] + nr[1] * nr[1] + nr[2] * nr[2]).sqrt();
            if l > 0.0 {
                0.15 + 0.85 * ((nr[0] * light[0] + nr[1] * light[1] + nr[2] * light[2]) / l).abs()
            } else {
                0.15
            }
        })
        .collect();
    let base: Vec<[f64; 3]> = (0..n)
        .map(|i| match values {
            Some((v, s)) => colour_map(v[i] / s.max(f64::MIN_POSITIVE)),
            None => [0.85, 0.72, 0.62],
        })
        .collect();
    if height > 1 << 16 || !scale.is_finite() {
        return Err(Error::InvalidArgument(format!(
            "the frame's extent gives an image {width} × {height} pixels; nothing to render"
        )));
    }
    let project = |t: &[u32; 3]| {
        t.map(|i| {
            let q = at(i);
            [ox + scale * q[0], oy - scale * q[1], q[2]]
        })
    };
    // The bound, before any pixel: rows inside the image plus covered pixels, per triangle.
    let mut work = 0u64;
    for t in triangles {
        let p = project(t);
        let area = ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1])
            - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]))
            .abs()
            / 2.0;
        let ys = p.map(|q| q[1].clamp(0.0, height as f64));
        let rows = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - ys.iter().copied().fold(f64::INFINITY, f64::min);
        // Each row tests its span plus a pixel either side.
        let cost = 4.0 * (rows + 1.0) + area.min((width * height) as f64);
        work = work.saturating_add(if cost.is_finite() {
            cost as u64
        } else {
            u64::MAX
        });
        if work > MAX_RENDER_WORK {
            return Err(Error::LimitExceeded {
                what: "render work (triangle rows plus covered pixels; a narrower image costs less)",
                requested: work,
                limit: MAX_RENDER_WORK,
            });
        }
    }
    let mut rgb = vec![255u8; width * height * 3];
    let mut z = vec![f64::NEG_INFINITY; width * height];
    for t in triangles {
        let p = project(t);
        let area =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area.abs() < 1e-12 || !area.is_finite() {
            continue;
        }
        let y0 = p
            .iter()
            .map(|q| q[1])
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0) as usize;
        let y1 = (p
            .iter()
            .map(|q| q[1])
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil() as usize)
            .min(height.saturating_sub(1));
        for y in y0..=y1 {
            // The row's span: where the pixel-centre line crosses the triangle's edges.
            let py = y as f64 + 0.5;
            let (mut sx0, mut sx1) = (f64::INFINITY, f64::NEG_INFINITY);
            for e in 0..3 {
                let (a, b) = (p[e], p[(e + 1) % 3]);
                if (a[1] - py) * (b[1] - py) > 0.0 || a[1] == b[1] {
                    continue;
                }
                let x = a[0] + (py - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                sx0 = sx0.min(x);
                sx1 = sx1.max(x);
            }
            if !(sx0 <= sx1) {
                continue;
            }
            let x0 = (sx0 - 1.0).floor().max(0.0) as usize;
            let x1 = ((sx1 + 1.0).ceil().max(0.0) as usize).min(width.saturating_sub(1));
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((p[1][0] - px) * (p[2][1] - py) - (p[2][0] - px) * (p[1][1] - py)) / area;
                let w1 = ((p[2][0] - px) * (p[0][1] - py) - (p[0][0] - px) * (p[2][1] - py)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let depth = w0 * p[0][2] + w1 * p[1][2] + w2 * p[2][2];
                let k = y * width + x;
                if depth <= z[k] {
                    continue;
                }
                z[k] = depth;
                let w = [w0, w1, w2];
                for c in 0..3 {
                    let v: f64 = (0..3)
                        .map(|j| w[j] * base[t[j] as usize][c] * shade[t[j] as usize])
                        .sum();
                    rgb[3 * k + c] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
    }
    Ok(Image { width, height, rgb })
}

impl Image {
    /// The image as a PNG file (8-bit RGB).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] if the encoder refuses the image.
    pub fn png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let bad = |e: png::EncodingError| Error::InvalidArgument(format!("png: {e}"));
        let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()
            .map_err(bad)?
            .write_image_data(&self.rgb)
            .map_err(bad)?;
        Ok(out)
    }
}

/// Per-welded-vertex distance between decoded `positions` (output order, as
/// [`Decoder::decode_frame`] gives them) and `want` (output order, 3 per vertex): the error
/// map of `fxz render --heatmap`. Each welded vertex takes its first output copy.
///
/// # Errors
/// [`Error::InvalidArgument`] for arrays not of `vertex_count × 3`.
pub fn error_values(dec: &Decoder, positions: &[f32], want: &[f64]) -> Result<Vec<f64>> {
    let n3 = dec.vertex_count() * 3;
    if positions.len() != n3 || want.len() != n3 {
        return Err(Error::InvalidArgument(format!(
            "{} decoded and {} reference coordinates for {} vertices",
            positions.len(),
            want.len(),
            dec.vertex_count()
        )));
    }
    Ok(dec
        .welded_representatives()
        .iter()
        .map(|&o| {
            let o = 3 * o as usize;
            (0..3)
                .map(|a| (want[o + a] - f64::from(positions[o + a])).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect())
}

/// Renders a decoded pose (output order) on the file's welded surface, framed on the rest
/// pose; `values` as in [`render`], one per welded vertex.
///
/// # Errors
/// As [`render`], and for positions not of `vertex_count × 3`.
pub fn render_decoded(
    dec: &Decoder,
    positions: &[f32],
    width: usize,
    values: Option<(&[f64], f64)>,
) -> Result<Image> {
    if positions.len() != dec.vertex_count() * 3 {
        return Err(Error::InvalidArgument(format!(
            "{} coordinates for {} vertices",
            positions.len(),
            dec.vertex_count()
        )));
    }
    let welded: Vec<f64> = dec
        .welded_representatives()
        .iter()
        .flat_map(|&o| {
            let o = 3 * o as usize;
            [0, 1, 2].map(|a| f64::from(positions[o + a]))
        })
        .collect();
    render(
        &welded,
        dec.welded_triangles(),
        dec.welded_rest(),
        width,
        values,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square as two triangles, framed on itself.
    fn square() -> (Vec<f64>, Vec<[u32; 3]>) {
        (
            vec![0., 0., 0., 1., 0., 0., 1., 1., 0., 0., 1., 0.],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn covered_pixels_match_the_projected_area() {
        let (p, t) = square();
        for w in [16, 101, 512] {
            let img = render(&p, &t, &p, w, None).unwrap();
            let drawn = img
                .rgb
                .chunks_exact(3)
                .filter(|c| c != &[255, 255, 255])
                .count();
            // The square spans 90 % of the width each way (5 % margins).
            let side = 0.9 * w as f64;
            let want = side * side;
            assert!(
                (drawn as f64 - want).abs() <= 4.0 * side + 4.0,
                "width {w}: {drawn} pixels drawn, the square covers {want}"
            );
        }
    }

    #[test]
    fn slivers_cost_their_area_and_overdraw_is_bounded() {
        // Long thin diagonal slivers: each bounding box is the whole image (2,000 of them
        // would be 2.7e10 pixel tests by box), their area is a few pixels: within the bound.
        let mut p = vec![0., 0., 0., 1., 1., 0.];
        let mut t = Vec::new();
        for i in 0..2_000u32 {
            let e = 1e-8 * f64::from(i);
            p.extend_from_slice(&[e, 0.0, 0.0]);
            t.push([0, 1, 2 + i]);
        }
        assert!(render(&p, &t, &p, 4096, None).is_ok());
        // The same full-frame square drawn over and over: refused before drawing.
        let (p, t) = square();
        let many: Vec<[u32; 3]> = t.iter().cycle().take(2_000).copied().collect();
        let e = render(&p, &many, &p, 8192, None).err().expect("refused");
        assert!(matches!(e, Error::LimitExceeded { .. }), "{e}");
    }
}
