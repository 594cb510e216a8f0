//! Colour: sRGB transfer functions and a linear-light RGBA image.
//!
//! PNG files are sRGB-encoded with straight alpha; shading happens in linear light (SPEC §1).
//! `LinearImage` is the exchange type between the shading model, the ray caster's truth and
//! the error metrics: row-major, top row first, straight (not premultiplied) alpha.

use crate::error::{Error, Result};
use std::path::Path;
use std::sync::OnceLock;

/// sRGB-encoded value (0..1) to linear light (0..1), the exact IEC 61966-2-1 curve.
pub fn srgb_to_linear(e: f32) -> f32 {
    if e <= 0.04045 {
        e / 12.92
    } else {
        ((e + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light (0..1, clamped) to sRGB-encoded (0..1), the exact curve.
pub fn linear_to_srgb(l: f32) -> f32 {
    let l = if l.is_nan() { 0.0 } else { l.clamp(0.0, 1.0) };
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Decoding table: sRGB byte to linear light.
pub fn srgb8_to_linear_table() -> &'static [f32; 256] {
    static T: OnceLock<[f32; 256]> = OnceLock::new();
    T.get_or_init(|| std::array::from_fn(|i| srgb_to_linear(i as f32 / 255.0)))
}

/// A texel (linear RGB, straight alpha, 0..1) packed into four bytes, for the compositor's
/// fetches: sRGB-encoded colour, each channel the byte whose decoded value is nearest (so a
/// texel decoded from an 8-bit image packs back to its own bytes), and alpha × 255 rounded.
/// Little-endian order R, G, B, A; NaN packs as 0.
pub fn pack_texel(p: [f32; 4]) -> u32 {
    pack_with(padded_table(), srgb8_cells(), p)
}

/// The decoding table and, past byte 255, +∞: no value is nearer that than byte 255, so the
/// test for the next byte needs no bound (and no branch).
fn padded_table() -> &'static [f32; 257] {
    static T: OnceLock<[f32; 257]> = OnceLock::new();
    T.get_or_init(|| std::array::from_fn(|i| srgb8_to_linear_table().get(i).copied().unwrap_or(f32::INFINITY)))
}

/// `pack_texel` of every texel of a layer, the tables looked up once; clear texels (all
/// zero, most of a morphed view) pack to 0 without the search, as `pack_texel` packs them.
pub fn pack_texels(src: &[[f32; 4]]) -> Vec<u32> {
    let packer = Packer::new();
    src.iter().map(|&p| if p == [0.0; 4] { 0 } else { packer.pack(p) }).collect()
}

/// `pack_texel` with its tables looked up once, for packing texel by texel.
#[derive(Clone, Copy)]
pub struct Packer {
    t: &'static [f32; 257],
    cells: &'static [u8; CELLS + 1],
}

impl Packer {
    pub fn new() -> Self {
        Packer { t: padded_table(), cells: srgb8_cells() }
    }

    /// `pack_texel(p)`.
    #[inline(always)]
    pub fn pack(&self, p: [f32; 4]) -> u32 {
        pack_with(self.t, self.cells, p)
    }
}

impl Default for Packer {
    fn default() -> Self {
        Packer::new()
    }
}

#[inline(always)]
fn pack_with(t: &[f32; 257], cells: &[u8; CELLS + 1], p: [f32; 4]) -> u32 {
    let code = |v: f32| {
        let v = if v > 0.0 { v.min(1.0) } else { 0.0 };
        // A cell is narrower than the smallest step between decoded bytes: the nearest byte
        // is the cell's or the next (ties go down).
        // v·CELLS is in [0, CELLS]: the float floor is the cast's truncation, in fewer
        // instructions than a saturating cast to usize. The `min` only tells the compiler
        // that the index is in bounds (a compare and branch a channel otherwise).
        let k = cells[(crate::num::floor_index(v * CELLS as f32, CELLS as f32) as usize).min(CELLS)] as usize;
        // The test as a number, not a branch: it goes either way about as often, and as a
        // branch the packing had twice the morph's samples that its instructions have
        // (docs/performance-history.md, "The packing's branch"); t[256] = ∞ answers k = 255.
        k as u32 + (v - t[k] > t[k + 1] - v) as u32
    };
    let a = to_u8(p[3]) as u32;
    code(p[0]) | code(p[1]) << 8 | code(p[2]) << 16 | a << 24
}

/// Cells of the linear range in `srgb8_cells`.
const CELLS: usize = 1 << 16;

/// Per cell [i/CELLS, (i+1)/CELLS) of linear light, the byte whose decoded value is nearest
/// the cell's lower end (ties go down), by search over the decoding table.
fn srgb8_cells() -> &'static [u8; CELLS + 1] {
    static T: OnceLock<Box<[u8; CELLS + 1]>> = OnceLock::new();
    T.get_or_init(|| {
        let cells: Box<[u8]> = (0..=CELLS).map(|i| nearest_byte(i as f32 / CELLS as f32) as u8).collect();
        cells.try_into().expect("CELLS + 1 cells")
    })
}

/// The byte whose decoded value is nearest linear value `v` (ties go down), by binary search
/// of the decoding table: what `pack_texel` gives, found the slow way.
fn nearest_byte(v: f32) -> usize {
    let t = srgb8_to_linear_table();
    let k = t.partition_point(|&x| x < v).min(255);
    if k > 0 && v - t[k - 1] <= t[k] - v {
        k - 1
    } else {
        k
    }
}

/// The texel `pack_texel` packed, decoded as an 8-bit image is (`LinearImage::from_rgba8`).
#[inline]
pub fn unpack_texel(t: &[f32; 256], p: u32) -> [f32; 4] {
    [t[(p & 0xff) as usize], t[(p >> 8 & 0xff) as usize], t[(p >> 16 & 0xff) as usize], ALPHA[(p >> 24) as usize]]
}

/// Alpha byte k as k / 255 (a table: the same values without a division per texel).
static ALPHA: [f32; 256] = {
    let mut t = [0.0; 256];
    let mut k = 0;
    while k < 256 {
        t[k] = k as f32 / 255.0;
        k += 1;
    }
    t
};

#[cfg(test)]
mod pack_tests {
    use super::*;

    #[test]
    fn packing_an_8bit_texel_gives_its_own_bytes() {
        let t = srgb8_to_linear_table();
        for k in 0..=255u32 {
            let p = [t[k as usize], t[255 - k as usize], t[(k as usize * 7) % 256], k as f32 / 255.0];
            let q = pack_texel(p);
            assert_eq!(q, k | (255 - k) << 8 | ((k * 7) % 256) << 16 | k << 24, "byte {k}");
            assert_eq!(unpack_texel(t, q), p, "byte {k} decodes to the same floats");
        }
    }

    #[test]
    fn packing_is_the_nearest_byte_for_floats_across_the_range() {
        // Every 97th float in [0, 1]: 11 million, the dark end as densely as the floats are.
        for bits in (0..=1.0f32.to_bits()).step_by(97).chain([1.0f32.to_bits()]) {
            let v = f32::from_bits(bits);
            assert_eq!(pack_texel([v, 0.0, 0.0, 0.0]) & 0xff, nearest_byte(v) as u32, "v = {v:e}");
        }
    }

    #[test]
    fn packing_agrees_with_a_search_of_the_table() {
        // Values across the range, the dark end densely: the byte nearest by exhaustive search.
        let t = srgb8_to_linear_table();
        for i in 0..200_000 {
            let v = (i as f32 / 200_000.0).powi(3);
            let best = (0..256).fold(0, |b, k| if (t[k] - v).abs() < (t[b] - v).abs() { k } else { b });
            assert_eq!(pack_texel([v, 0.0, 0.0, 0.0]) & 0xff, best as u32, "v = {v}");
        }
    }

    #[test]
    fn bulk_packing_is_the_per_texel_packing() {
        // Clear texels (the fast path) among covered ones, and values that are not bytes.
        let texels: Vec<[f32; 4]> =
            (0..2000).map(|k| std::array::from_fn(|c| ((k * 3 + c) % 7) as f32 / 6.0 * (k % 3) as f32)).collect();
        let want: Vec<u32> = texels.iter().map(|&p| pack_texel(p)).collect();
        assert_eq!(pack_texels(&texels), want);
        assert_eq!(pack_texel([0.0; 4]), 0, "a clear texel packs to 0");
    }

    #[test]
    fn to_u8_is_the_saturating_cast_of_the_rounded_value() {
        // The reading it replaced: (v·255 + ½) clamped to [0, 255], truncated by `as u8`.
        let old = |v: f32| (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
        for k in -70_000..=330_000 {
            let v = k as f32 / 256_000.0;
            assert_eq!(to_u8(v), old(v), "v = {v}");
        }
        for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 1.0, 2.5e9] {
            assert_eq!(to_u8(v), old(v), "v = {v}");
        }
    }

    #[test]
    fn packing_picks_the_nearest_byte() {
        // Between decoded bytes 100 and 101: just below the midpoint goes to 100, above to 101.
        let t = srgb8_to_linear_table();
        let mid = (t[100] + t[101]) / 2.0;
        assert_eq!(pack_texel([mid - 1e-5, 0.0, 0.0, 0.0]) & 0xff, 100);
        assert_eq!(pack_texel([mid + 1e-5, 0.0, 0.0, 0.0]) & 0xff, 101);
        // Out of range and NaN clamp; alpha rounds.
        assert_eq!(pack_texel([2.0, -1.0, f32::NAN, 0.5]), 255 | 128 << 24);
    }
}

/// Coefficients of the sRGB curve's power segment, 1.055·l^(1/2.4) − 0.055, as a polynomial of
/// degree 5 in t = l^(1/4), fitted for the least maximum error on [0.0031308, 1] with 1 ↦ 1
/// exactly: within 0.002 of an 8-bit step of the exact curve (tested).
const ENCODE_POLY: [f32; 6] = [-0.061_428_73, 0.162_992_55, 1.251_441_6, -0.569_838_1, 0.282_563_54, -0.065_730_81];

/// Fast linear-to-sRGB in plain float operations (two square roots and a polynomial, no table),
/// so that a loop of it vectorises; NaN and out-of-range values are clamped.
#[inline(always)]
pub fn encode_fast(l: f32) -> f32 {
    // The comparisons send NaN to 0 without a branch.
    let l = if l > 0.0 { l } else { 0.0 };
    let l = if l < 1.0 { l } else { 1.0 };
    let t = l.sqrt().sqrt();
    let c = ENCODE_POLY;
    let p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        p
    }
}

/// 0..1 to a byte, rounding to nearest; NaN gives 0.
#[inline]
pub fn to_u8(v: f32) -> u8 {
    // The clamped value's floor, as `(…).clamp(0.0, 255.0) as u8` truncates it, without the
    // saturating cast's extra instructions.
    crate::num::floor_index(v * 255.0 + 0.5, 255.0) as u8
}

/// Each channel of a pixel, 0..1, to a byte: the nearest, ties to even (`to_u8` rounds them
/// up; the two differ only where v·255 is exactly half an integer). In float operations only
/// (`num::round_index`), so that the lanes convert at once: half the operations of flooring
/// v·255 + ½ the same way, and the frame's packing is one of these a channel.
#[inline]
pub fn pixel_to_u8(p: [f32; 4]) -> [u8; 4] {
    p.map(channel_to_u8)
}

/// One lane of `pixel_to_u8`.
#[inline(always)]
fn channel_to_u8(v: f32) -> u8 {
    crate::num::round_index(v * 255.0, 255.0) as u8
}

/// `pixel_to_u8` of every pixel of `src` into `dst` (the same length): one flat loop over
/// the channels, which the compiler vectorises across pixels.
#[inline(always)]
pub fn pixels_to_u8(src: &[[f32; 4]], dst: &mut [[u8; 4]]) {
    for (o, &v) in dst.as_flattened_mut().iter_mut().zip(src.as_flattened()) {
        *o = channel_to_u8(v);
    }
}

/// `pixels_to_u8` eight pixels at a time in AVX2 (`src` and `dst` the same length): the same
/// clamps and rounding (`num::round_index`: 2²³ added, the byte then the sum's lowest bits),
/// the lanes then narrowed by two saturating packs and one permutation (every lane is already
/// 0..=255, so the packs saturate nothing), where the compiler's narrowing of the loop above
/// took twelve shuffles for eight pixels; the last, partial eight by `pixels_to_u8`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn pixels_to_u8_avx2(src: &[[f32; 4]], dst: &mut [[u8; 4]]) {
    use std::arch::x86_64::*;
    let n = src.len().min(dst.len());
    let (src, src_rest) = src[..n].as_chunks::<8>();
    let (dst, dst_rest) = dst[..n].as_chunks_mut::<8>();
    let (scale, zero, magic) = (_mm256_set1_ps(255.0), _mm256_setzero_ps(), _mm256_set1_ps(crate::num::MAGIC));
    let (low, order) = (_mm256_set1_epi32(0xff), _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7));
    for (s, d) in src.iter().zip(dst) {
        let f: &[f32; 32] = s.as_flattened().try_into().expect("8 pixels");
        let lanes = |i: usize| {
            // Safety: reads floats 8i..8i + 8 of the 32 (i < 4).
            let v = _mm256_mul_ps(unsafe { _mm256_loadu_ps(f[8 * i..][..8].as_ptr()) }, scale);
            // `num::clamp`: max(v, 0) is v > 0 ? v : 0 (NaN to 0), min(v, 255) v < 255 ? v : 255.
            let v = _mm256_min_ps(_mm256_max_ps(v, zero), scale);
            _mm256_and_si256(_mm256_castps_si256(_mm256_add_ps(v, magic)), low)
        };
        // Per 128-bit half, the packs give pixels 0, 2, 4, 6 (lower) and 1, 3, 5, 7 (upper).
        let words =
            _mm256_packus_epi16(_mm256_packus_epi32(lanes(0), lanes(1)), _mm256_packus_epi32(lanes(2), lanes(3)));
        let bytes = _mm256_permutevar8x32_epi32(words, order);
        // Safety: writes the 32 bytes of `d`.
        unsafe { _mm256_storeu_si256(d.as_flattened_mut().as_mut_ptr().cast(), bytes) };
    }
    pixels_to_u8(src_rest, dst_rest);
}

/// A linear-light RGBA image, row-major, top row first, straight alpha.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<[f32; 4]>,
}

impl LinearImage {
    /// A transparent black image.
    pub fn new(width: usize, height: usize) -> Self {
        LinearImage { width, height, data: vec![[0.0; 4]; width * height] }
    }

    /// The pixel at column `x`, row `y` (top row 0).
    pub fn get(&self, x: usize, y: usize) -> [f32; 4] {
        self.data[y * self.width + x]
    }

    /// Sets the pixel at column `x`, row `y` (top row 0).
    pub fn set(&mut self, x: usize, y: usize, v: [f32; 4]) {
        self.data[y * self.width + x] = v;
    }

    /// Decodes an sRGB RGBA8 image.
    pub fn from_rgba8(img: &image::RgbaImage) -> Self {
        let t = srgb8_to_linear_table();
        let data =
            img.pixels().map(|p| [t[p[0] as usize], t[p[1] as usize], t[p[2] as usize], p[3] as f32 / 255.0]).collect();
        LinearImage { width: img.width() as usize, height: img.height() as usize, data }
    }

    /// Encodes to sRGB RGBA8 with straight alpha (the exact curve, rounded).
    pub fn to_rgba8(&self) -> image::RgbaImage {
        let mut out = image::RgbaImage::new(self.width as u32, self.height as u32);
        for (o, p) in out.pixels_mut().zip(&self.data) {
            *o = image::Rgba([
                to_u8(linear_to_srgb(p[0])),
                to_u8(linear_to_srgb(p[1])),
                to_u8(linear_to_srgb(p[2])),
                to_u8(p[3]),
            ]);
        }
        out
    }

    /// Writes an sRGB PNG with straight alpha.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        save_rgba8(&self.to_rgba8(), path)
    }
}

/// Writes an RGBA8 PNG, mapping failures to the crate's error with the path.
pub fn save_rgba8(img: &image::RgbaImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png).map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::Other(format!("{}: {other}", path.display())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 packing gives `pixels_to_u8`'s bytes: the values k/510 (every step and half
    /// step, to the float), the floats just beside them, out-of-range values, ±0, ±∞ and NaN,
    /// in strips of every length up to 40 pixels (whole eights and a partial last one).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn pixels_to_u8_avx2_is_pixels_to_u8() {
        if !crate::simd::avx2_available() {
            return;
        }
        let mut values: Vec<f32> = (0..=510).map(|k| k as f32 / 510.0).collect();
        values.extend((0..=510).flat_map(|k| {
            let v = k as f32 / 510.0;
            [v.next_up(), v.next_down()]
        }));
        values.extend([-0.0, -1e-30, -3.0, 1.5, 7e30, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, -f32::NAN]);
        // A spread of ordinary values too (a fixed linear congruential sequence).
        let mut x = 12345u32;
        values.extend((0..4000).map(|_| {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (x >> 8) as f32 / (1 << 24) as f32 * 1.2 - 0.1
        }));
        let pixels: Vec<[f32; 4]> =
            values.chunks(4).filter(|c| c.len() == 4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        for start in 0..8 {
            for len in 0..=40 {
                let src = &pixels[start..][..len];
                let (mut want, mut got) = (vec![[0u8; 4]; len], vec![[7u8; 4]; len]);
                pixels_to_u8(src, &mut want);
                // Safety: AVX2 is available (tested above).
                unsafe { pixels_to_u8_avx2(src, &mut got) };
                assert_eq!(want, got, "pixels {start}..{}", start + len);
            }
        }
        let all = pixels.len();
        let (mut want, mut got) = (vec![[0u8; 4]; all], vec![[7u8; 4]; all]);
        pixels_to_u8(&pixels, &mut want);
        // Safety: as above.
        unsafe { pixels_to_u8_avx2(&pixels, &mut got) };
        assert_eq!(want, got);
    }

    #[test]
    fn pixel_to_u8_rounds_to_nearest_ties_to_even() {
        // The reference: v·255 clamped and rounded half to even, NaN to 0.
        let reference = |v: f32| if v.is_nan() { 0 } else { (v * 255.0).clamp(0.0, 255.0).round_ties_even() as u8 };
        let vals = [f32::NAN, f32::NEG_INFINITY, -1.0, 0.0, 0.001, 0.5 / 255.0, 0.5, 0.999, 1.0, 1.5, f32::INFINITY];
        for (i, &a) in vals.iter().enumerate() {
            let p = [a, vals[(i + 3) % vals.len()], vals[(i + 5) % vals.len()], vals[(i + 7) % vals.len()]];
            assert_eq!(pixel_to_u8(p), p.map(reference), "{p:?}");
        }
        // Ties: 0.5 and 1.5 steps go to the even byte.
        assert_eq!(pixel_to_u8([0.5 / 255.0, 1.5 / 255.0, 2.5 / 255.0, 254.5 / 255.0]), [0, 2, 2, 254]);
        for k in 0..=100_000 {
            let v = k as f32 / 100_000.0;
            assert_eq!(pixel_to_u8([v; 4])[0], reference(v), "{v}");
            // Off the ties, the nearest byte, as `to_u8` gives it.
            if ((v * 255.0).fract() - 0.5).abs() > 1e-3 {
                assert_eq!(pixel_to_u8([v; 4])[0], to_u8(v), "{v}");
            }
        }
        let src: Vec<[f32; 4]> =
            (0..1000).map(|k| std::array::from_fn(|c| (k * 4 + c) as f32 / 3000.0 - 0.1)).collect();
        let mut dst = vec![[0u8; 4]; src.len()];
        pixels_to_u8(&src, &mut dst);
        assert!(src.iter().zip(&dst).all(|(p, q)| pixel_to_u8(*p) == *q), "the flat loop is the per-pixel one");
    }

    #[test]
    fn srgb_round_trip_every_byte() {
        let t = srgb8_to_linear_table();
        for (i, &l) in t.iter().enumerate() {
            assert_eq!(to_u8(linear_to_srgb(l)) as usize, i);
        }
    }

    #[test]
    fn srgb_known_values() {
        // 0.5 linear is 0.7354 encoded (hand value from the IEC curve).
        assert!((linear_to_srgb(0.5) - 0.735_357).abs() < 1e-5);
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
    }

    #[test]
    fn fast_encoding_within_a_five_hundredth_of_a_step_and_monotonic() {
        let mut last = 0.0;
        for i in 0..=1_000_000 {
            let l = i as f32 / 1_000_000.0;
            let e = encode_fast(l);
            let d = (e as f64 - linear_to_srgb_f64(l as f64)).abs() * 255.0;
            assert!(d < 0.002, "l={l} d={d}");
            assert!(e >= last, "l={l}: {e} < {last}");
            last = e;
        }
        assert_eq!(encode_fast(f32::NAN), 0.0);
        assert_eq!(encode_fast(-3.0), 0.0);
        assert_eq!(encode_fast(1.0), 1.0);
        assert_eq!(encode_fast(7.0), 1.0);
    }

    /// The IEC curve in f64, the reference for the fast encoding.
    fn linear_to_srgb_f64(l: f64) -> f64 {
        if l <= 0.003_130_8 {
            l * 12.92
        } else {
            1.055 * l.powf(1.0 / 2.4) - 0.055
        }
    }
}
