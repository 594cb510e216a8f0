//! Procedural background textures: the 360° panorama and the tileable ground.
//!
//! Input: an image size. Output: an sRGB `RgbaImage` (opaque). The panorama's columns are yaw
//! and wrap seamlessly, its horizon is at half height: sky gradient, fbm clouds, three layers
//! of hazy hills, hazy ground below. The ground tile wraps in both directions. All noise is
//! hash-based with integer periods (see `noise`), so the bytes never depend on threads.

use super::noise::{fbm2_tiled, hash3, value2_tiled};
use crate::color::{linear_to_srgb, to_u8};
use glam::DVec3;
use rayon::prelude::*;

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Fills an image row by row in parallel from a per-pixel linear-RGB function.
fn render(width: usize, height: usize, f: impl Fn(usize, usize) -> DVec3 + Sync) -> image::RgbaImage {
    let bytes: Vec<u8> = (0..height)
        .into_par_iter()
        .flat_map_iter(|y| {
            let f = &f;
            (0..width).flat_map(move |x| {
                let c = f(x, y);
                let e = |v: f64| to_u8(linear_to_srgb(v as f32));
                [e(c.x), e(c.y), e(c.z), 255]
            })
        })
        .collect();
    image::RgbaImage::from_raw(width as u32, height as u32, bytes).expect("size matches")
}

const ZENITH: DVec3 = DVec3::new(0.045, 0.16, 0.52);
const HORIZON: DVec3 = DVec3::new(0.58, 0.70, 0.82);

/// Three hill layers, far to near: (base elevation, amplitude, cells around 360°, colour, haze).
/// (An elevation unit is 45° for a 4:1 image: the far ridges peak near 8°.)
const HILLS: [(f64, f64, i64, [f64; 3], f64); 3] = [
    (0.035, 0.15, 5, [0.13, 0.22, 0.25], 0.5),
    (0.018, 0.10, 9, [0.07, 0.14, 0.09], 0.3),
    (0.006, 0.07, 17, [0.045, 0.09, 0.035], 0.12),
];

/// A 360° cylindrical panorama, `width`×`height`, horizon at half height.
pub fn panorama(width: usize, height: usize) -> image::RgbaImage {
    let (w, h) = (width.max(1) as f64, height.max(1) as f64);
    // One elevation unit is half the image height; a pixel is `pix` of it.
    let pix = 2.0 / h;
    // Noise cells are square in pixels: `P` cells across the width, aspect from the size.
    let aspect = h / w;
    render(width, height, |x, y| {
        let u = (x as f64 + 0.5) / w;
        let e = 1.0 - (y as f64 + 0.5) * pix;
        let mut col = if e > 0.0 { sky(u, e, aspect) } else { ground_below(u, e, aspect) };
        for (i, &(base, amp, cells, c, haze)) in HILLS.iter().enumerate() {
            // fbm clusters around ½: stretch its usual 0.25..0.75 range to 0..1.
            let n = fbm2_tiled(u * cells as f64, i as f64 * 7.31, cells, 0, 6, 70 + i as u32);
            let ridge = ((n - 0.25) * 2.0).clamp(0.0, 1.0);
            let top = base + amp * ridge;
            let cover = ((top - e) / pix + 0.5).clamp(0.0, 1.0);
            if cover > 0.0 && e > -pix {
                col = col.lerp(hill(u, e, top, c, haze, aspect, i), cover);
            }
        }
        col
    })
}

fn sky(u: f64, e: f64, aspect: f64) -> DVec3 {
    let base = HORIZON.lerp(ZENITH, e.powf(0.55));
    // Clouds flattened vertically (they thin out towards the horizon by perspective).
    let cells = 12i64;
    let (cx, cy) = (u * cells as f64, e * cells as f64 * aspect * 2.5);
    let d = fbm2_tiled(cx, cy, cells, 0, 6, 81);
    let density = smoothstep(0.5, 0.72, d) * smoothstep(0.03, 0.18, e) * 0.9;
    let shade = 0.72 + 0.28 * fbm2_tiled(cx * 2.0, cy * 2.0 + 0.4, cells * 2, 0, 4, 82);
    base.lerp(DVec3::new(0.86, 0.87, 0.90) * shade, density)
}

fn hill(u: f64, e: f64, top: f64, c: [f64; 3], haze: f64, aspect: f64, layer: usize) -> DVec3 {
    // Forest speckle on the slopes, and more haze towards the hill's foot (farther air).
    let cells = 64i64;
    let tex = fbm2_tiled(u * cells as f64, e * cells as f64 * aspect * 2.0, cells, 0, 4, 90 + layer as u32);
    let foot = 1.0 - (e / top.max(1e-6)).clamp(0.0, 1.0);
    let body = DVec3::from(c) * (0.8 + 0.4 * tex);
    body.lerp(HORIZON, (haze + 0.2 * foot).min(1.0))
}

fn ground_below(u: f64, e: f64, aspect: f64) -> DVec3 {
    let g = -e;
    let cells = 24i64;
    // Fields seen in perspective: stretched strongly horizontally near the horizon.
    let (cx, cy) = (u * cells as f64, (1.0 / (g + 0.02)).ln() * 3.0 * aspect * 4.0);
    let patch = fbm2_tiled(cx, cy, cells, 0, 5, 100);
    let grass = DVec3::new(0.07, 0.10, 0.035);
    let earth = DVec3::new(0.12, 0.09, 0.05);
    let near = grass.lerp(earth, smoothstep(0.45, 0.75, patch) * 0.45);
    near.lerp(HORIZON * 0.8, (-g * 25.0).exp() * 0.5)
}

/// A tileable grass-and-earth ground texture, `size`×`size`, subtle and mid-tone.
pub fn ground(size: usize) -> image::RgbaImage {
    let s = size.max(1) as f64;
    let fine = (size / 4).max(1) as i64; // ~4-pixel grain cells
    render(size, size, |x, y| {
        let (u, v) = ((x as f64 + 0.5) / s, (y as f64 + 0.5) / s);
        // Domain warp by a tileable offset hides the value-noise lattice (still tiles:
        // a periodic function of a periodically shifted point is periodic).
        let wu = u + 0.06 * (fbm2_tiled(u * 4.0, v * 4.0, 4, 4, 4, 114) - 0.5);
        let wv = v + 0.06 * (fbm2_tiled(u * 4.0, v * 4.0, 4, 4, 4, 115) - 0.5);
        let patch = fbm2_tiled(wu * 4.0, wv * 4.0, 4, 4, 5, 110);
        let tint = fbm2_tiled(wu * 8.0, wv * 8.0, 8, 8, 3, 111);
        // Per-pixel speckle: single blades catching light.
        let speck = hash3(x as i64, y as i64, 0, 116);
        let grain = value2_tiled(u * fine as f64, v * fine as f64, fine, fine, 112);
        // Blades: grain stretched along y (integer periods on both axes so it still tiles).
        let half = (fine / 2).max(1);
        let blade = value2_tiled(u * (fine * 2) as f64, v * half as f64, fine * 2, half, 113);
        let grass = DVec3::new(0.075, 0.13, 0.035).lerp(DVec3::new(0.11, 0.15, 0.045), tint);
        let earth = DVec3::new(0.14, 0.10, 0.06);
        let base = grass.lerp(earth, smoothstep(0.58, 0.78, patch) * 0.8);
        base * (0.84 + 0.14 * grain + 0.08 * blade + 0.08 * speck)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panorama_wraps_and_has_sky_over_ground() {
        let p = panorama(256, 64);
        // Left and right edges are neighbours on the cylinder: close in colour.
        for y in 0..64 {
            let (a, b) = (p.get_pixel(0, y), p.get_pixel(255, y));
            for c in 0..3 {
                assert!((a[c] as i32 - b[c] as i32).abs() <= 24, "row {y}");
            }
        }
        // Top is blue sky, bottom is not blue.
        let top = p.get_pixel(10, 0);
        assert!(top[2] > top[0] && top[2] > top[1]);
        let bottom = p.get_pixel(10, 63);
        assert!(bottom[2] < bottom[1]);
    }

    #[test]
    fn ground_tiles() {
        let g = ground(64);
        for i in 0..64 {
            for (a, b) in [(g.get_pixel(0, i), g.get_pixel(63, i)), (g.get_pixel(i, 0), g.get_pixel(i, 63))] {
                for c in 0..3 {
                    assert!((a[c] as i32 - b[c] as i32).abs() <= 20);
                }
            }
        }
    }
}
