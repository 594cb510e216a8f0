//! Deterministic hash-based value noise for procedural albedo and textures.
//!
//! Input: a position (2D or 3D), a seed, and for the tileable 2D variant the lattice period.
//! Output: values in [0, 1]. No RNG state: every value is a pure function of its lattice
//! corners' hashes, so any thread order gives the same bytes.

/// splitmix64 finaliser: a well-mixed 64-bit hash of `x`.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform value in [0, 1) for the lattice point (x, y, z) and `seed`.
pub fn hash3(x: i64, y: i64, z: i64, seed: u32) -> f64 {
    let h = mix(mix(mix(mix(seed as u64) ^ x as u64) ^ y as u64) ^ z as u64);
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Quintic fade: C2-continuous interpolation weight, so noise has no visible lattice creases.
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// 3D value noise in [0, 1].
pub fn value3(x: f64, y: f64, z: f64, seed: u32) -> f64 {
    let (fx, fy, fz) = (x.floor(), y.floor(), z.floor());
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let (tx, ty, tz) = (fade(x - fx), fade(y - fy), fade(z - fz));
    let h = |dx: i64, dy: i64, dz: i64| hash3(ix + dx, iy + dy, iz + dz, seed);
    let plane = |dz: i64| lerp(lerp(h(0, 0, dz), h(1, 0, dz), tx), lerp(h(0, 1, dz), h(1, 1, dz), tx), ty);
    lerp(plane(0), plane(1), tz)
}

/// 3D fractal noise: `octaves` octaves of value noise, frequency doubling, gain ½; in [0, 1].
pub fn fbm3(x: f64, y: f64, z: f64, octaves: u32, seed: u32) -> f64 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value3(x * f, y * f, z * f, seed.wrapping_add(o * 101));
        norm += amp;
        amp *= 0.5;
        f *= 2.0;
    }
    sum / norm
}

/// 2D value noise in [0, 1] that repeats every `px` lattice cells in x and `py` in y
/// (a period of 0 means no wrap along that axis).
pub fn value2_tiled(x: f64, y: f64, px: i64, py: i64, seed: u32) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (fade(x - fx), fade(y - fy));
    let wrap = |i: i64, p: i64| if p > 0 { i.rem_euclid(p) } else { i };
    let h = |dx: i64, dy: i64| hash3(wrap(ix + dx, px), wrap(iy + dy, py), 0, seed);
    lerp(lerp(h(0, 0), h(1, 0), tx), lerp(h(0, 1), h(1, 1), tx), ty)
}

/// Tileable 2D fractal noise in [0, 1]: `x`, `y` in lattice cells of the first octave, which
/// repeats every `px` × `py` cells; each octave doubles frequency and period, so the sum
/// tiles with the first octave's period.
pub fn fbm2_tiled(x: f64, y: f64, px: i64, py: i64, octaves: u32, seed: u32) -> f64 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1i64);
    for o in 0..octaves {
        let fl = f as f64;
        sum += amp * value2_tiled(x * fl, y * fl, px * f, py * f, seed.wrapping_add(o * 101));
        norm += amp;
        amp *= 0.5;
        f *= 2;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiled_noise_wraps() {
        for i in 0..50 {
            let y = i as f64 * 0.37;
            let a = fbm2_tiled(0.0, y, 8, 4, 4, 3);
            let b = fbm2_tiled(8.0, y, 8, 4, 4, 3);
            assert!((a - b).abs() < 1e-12);
            let c = fbm2_tiled(y, 0.0, 8, 4, 4, 3);
            let d = fbm2_tiled(y, 4.0, 8, 4, 4, 3);
            assert!((c - d).abs() < 1e-12);
        }
    }

    #[test]
    fn noise_in_unit_range_and_varies() {
        let v: Vec<f64> = (0..200).map(|i| fbm3(i as f64 * 0.13, 0.5, -i as f64 * 0.07, 4, 1)).collect();
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
        let (lo, hi) = v.iter().fold((1.0f64, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(hi - lo > 0.2);
    }
}
