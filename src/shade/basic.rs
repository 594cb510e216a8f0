//! The comparison modes of SPEC §4: `unshaded`, `flat` and `normalmap`.
//!
//! `flat` is the conventional billboard model the paper criticises (one normal, light vectors
//! at the support's centre); `normalmap` shades each texel with its own normal and 3D point
//! from the normal and depth layers, the upper bound an image-based model can reach.

use super::cylinder::Facing;
use super::support::ShadeLight;
use super::{Lanes, Lanes3, Shader, BLOCKS, CHUNK, LANES};
use crate::asset::View;
use glam::Vec3;

/// `unshaded`: the albedo as it is.
pub struct UnshadedShader;

impl Shader for UnshadedShader {
    type Column = ();

    fn column(&self, _c: usize, _col: &mut ()) {}

    #[inline]
    fn pixel(&self, _col: &(), _r: usize, albedo: [f32; 4]) -> [f32; 3] {
        [albedo[0], albedo[1], albedo[2]]
    }
}

/// `flat`: the whole sprite gets one factor, ambient + Σ color·max(0, l·n).
pub struct FlatShader {
    factor: Vec3,
}

impl FlatShader {
    /// The flat factor for a support of height `height` facing `facing`: normal n = d(φ), light
    /// vectors taken at the support's centre (0, H/2, 0).
    pub fn new(facing: &Facing, height: f32, lights: &[ShadeLight], ambient: f32) -> FlatShader {
        let centre = Vec3::new(0.0, height / 2.0, 0.0);
        let lit: Vec3 = lights.iter().map(|l| l.color * l.vector_at(centre).dot(facing.n).max(0.0)).sum();
        FlatShader { factor: Vec3::splat(ambient) + lit }
    }
}

impl Shader for FlatShader {
    type Column = ();

    fn column(&self, _c: usize, _col: &mut ()) {}

    #[inline]
    fn pixel(&self, _col: &(), _r: usize, albedo: [f32; 4]) -> [f32; 3] {
        (Vec3::new(albedo[0], albedo[1], albedo[2]) * self.factor).to_array()
    }
}

/// `normalmap`: per-texel normal (object frame, rotated to the world) and 3D point from depth.
pub struct NormalMapShader<'a> {
    pub view: &'a View,
    pub normals: &'a [[f32; 3]],
    pub depths: &'a [f32],
    pub facing: Facing,
    /// The object's own yaw: rotates object-frame normals into the frame of the lights.
    pub yaw: f32,
    /// Scaled support radius and height, and the scale (depth is in object units).
    pub radius: f32,
    pub height: f32,
    pub scale: f32,
    pub lights: &'a [ShadeLight],
    pub ambient: f32,
    /// Skip, per chunk of texels, a light that provably faces none of them.
    pub cull_lights: bool,
    /// Shade runs in the AVX2 clone (`crate::simd`; only where the CPU has it).
    pub avx2: bool,
}

/// A column of `normalmap`: its index and its position along the image's right axis, and the
/// scratch of its runs.
#[derive(Default)]
pub struct NormalMapColumn {
    c: usize,
    base: Vec3,
    /// sin and cos of the object's yaw (hoisted out of the per-pixel loop).
    sin_cos: (f32, f32),
    /// The chunk a run fills, kept from run to run: made anew for each run (a window's), it was
    /// copied from the empty chunk every time (a `memcpy` of 1.7 KB a window, besides 1.3 KB
    /// of scratch arrays zeroed).
    chunk: std::cell::RefCell<Chunk>,
}

/// Rotates an object-frame vector by the object's yaw about +y (positive turns left).
#[inline]
pub fn rotate_yaw(v: Vec3, sin: f32, cos: f32) -> Vec3 {
    Vec3::new(v.x * cos + v.z * sin, v.y, -v.x * sin + v.z * cos)
}

impl Shader for NormalMapShader<'_> {
    type Column = NormalMapColumn;

    fn column(&self, c: usize, col: &mut NormalMapColumn) {
        let x = ((c as f32 + 0.5) / self.view.width as f32) * 2.0 * self.radius - self.radius;
        col.c = c;
        col.base = self.facing.t * x;
        col.sin_cos = self.yaw.sin_cos();
    }

    #[inline]
    fn pixel(&self, col: &NormalMapColumn, r: usize, albedo: [f32; 4]) -> [f32; 3] {
        let i = self.view.idx(col.c, r);
        let (s, c) = col.sin_cos;
        let n = rotate_yaw(Vec3::from_array(self.normals[i]), s, c);
        let h = (r as f32 + 0.5) / self.view.height as f32 * self.height;
        let p = col.base + Vec3::Y * h - self.facing.n * (self.depths[i] * self.scale);
        let spread = self.spread(col.c, r, n, s, c);
        let lit: Vec3 = self.lights.iter().map(|l| l.color * filtered_lambert(n, l.vector_at(p), &spread)).sum();
        (Vec3::new(albedo[0], albedo[1], albedo[2]) * (Vec3::splat(self.ambient) + lit)).to_array()
    }

    /// `NormalMapShader::run`, in the AVX2 clone where the CPU has it.
    fn pixels(&self, col: &NormalMapColumn, rows: &[u32], albedo: &Lanes<4>, out: &mut Lanes3) {
        run_dispatched(self.avx2, self, col, rows, albedo, out);
    }
}

crate::avx2_dispatch! {
    /// `NormalMapShader::run`, in the AVX2 clone when asked.
    fn run_dispatched(
        shader: &NormalMapShader,
        col: &NormalMapColumn,
        rows: &[u32],
        albedo: &Lanes<4>,
        out: &mut Lanes3,
    ) = NormalMapShader::run;
}

impl NormalMapShader<'_> {
    /// `pixel` over a chunk in plain arrays: the texels' normals and points first, then one
    /// loop per light over the chunk (`ShadeLight::vector_at` and the clamp, written out lane
    /// by lane: the same operations in the same order, so the same values), which vectorises.
    /// Texels whose normals spread (`filtered_lambert`), rare, are shaded by `pixel` itself.
    /// The loops go over whole blocks of `LANES` texels, the last padded with values that are
    /// never used (as the cylinder's run does).
    #[inline(always)]
    fn run(&self, col: &NormalMapColumn, rows: &[u32], albedo: &Lanes<4>, out: &mut Lanes3) {
        let rows = &rows[..rows.len().min(CHUNK)];
        // Touch each cache line of the rows' normals and depths first: independent loads that
        // the core overlaps (the loop below would meet each miss on its own).
        if let (Some(&first), Some(&last)) = (rows.first(), rows.last()) {
            let (a, b) =
                (self.view.idx(col.c, first.min(last) as usize), self.view.idx(col.c, first.max(last) as usize));
            // Over slices (an inclusive range's `step_by` compiled to about 18 instructions a
            // step, with a bounds check each).
            let normals = self.normals[a..=b].iter().step_by(5).fold(0.0, |acc, n| acc + n[0]);
            let depths = self.depths[a..=b].iter().step_by(16).fold(0.0, |acc, d| acc + d);
            std::hint::black_box((normals, depths));
        }
        let blocks = rows.len().div_ceil(LANES);
        let mut chunk = col.chunk.borrow_mut();
        self.chunk(col, rows, blocks, &mut chunk);
        let chunk = &*chunk;
        let mut lit: Lanes3 = [[[0.0; LANES]; BLOCKS]; 3];
        // The cull eight lights at a time, in lanes (one light at a time, the box test took
        // about 70 instructions a light and chunk: forest's eight lights, 6% of its frame).
        for lights in self.lights.chunks(DARK_LANES) {
            let dark = if self.cull_lights { chunk.bounds.dark_lanes(lights) } else { [false; DARK_LANES] };
            for (l, _) in lights.iter().zip(dark).filter(|&(_, dark)| !dark) {
                if l.inverse_square {
                    add_light::<true>(l, chunk, blocks, &mut lit);
                } else {
                    add_light::<false>(l, chunk, blocks, &mut lit);
                }
            }
        }
        super::finish_chunk(albedo, self.ambient, &lit, blocks, out);
        // Most chunks have none (an OR over the flags, which vectorises, rather than a test a
        // texel).
        if !chunk.spread[..blocks].as_flattened().iter().fold(false, |a, &s| a | s) {
            return;
        }
        for (j, &r) in rows.iter().enumerate().filter(|&(j, _)| chunk.spread[j / LANES][j % LANES]) {
            super::set_rgb(out, j, self.pixel(col, r as usize, super::texel_of(albedo, j)));
        }
    }

    /// The world normals and points of a chunk's texels (`rows`, in `blocks` blocks), which of
    /// them spread, and the box of those that do not, into `ch` (its first `blocks` blocks and
    /// its box: what the run reads): `pixel`'s operations, lane by lane.
    #[inline(always)]
    fn chunk(&self, col: &NormalMapColumn, rows: &[u32], blocks: usize, ch: &mut Chunk) {
        let (s, c) = col.sin_cos;
        // The layers' values and the rows, by lane, in the chunk's scratch (the padded lanes
        // keep values of earlier runs, which give values no texel uses): the column's layers
        // sliced once, and the planes indexed flat (`j % CHUNK`, which needs no bounds check;
        // indexed as [block][lane], each store took its own address arithmetic, about 40
        // instructions a texel where this takes about 15).
        let (raw, row) = (&mut ch.raw, &mut ch.row);
        let column = self.view.idx(col.c, 0)..self.view.idx(col.c + 1, 0);
        let (normals, depths) = (&self.normals[column.clone()], &self.depths[column]);
        let [x, y, z, depth] = raw.each_mut().map(|plane| plane.as_flattened_mut());
        for (j, &r) in rows.iter().enumerate() {
            let (j, r) = (j % CHUNK, r as usize);
            let n = normals[r];
            (x[j], y[j], z[j], depth[j]) = (n[0], n[1], n[2], depths[r]);
        }
        // The rows as floats in a loop of their own, which vectorises.
        for (f, &r) in row.as_flattened_mut().iter_mut().zip(rows) {
            *f = r as f32;
        }
        let (base, fnrm, height, vh, scale) =
            (col.base, self.facing.n, self.height, self.view.height as f32, self.scale);
        let mut inside = [[false; LANES]; BLOCKS];
        for b in 0..blocks {
            for j in 0..LANES {
                let (x, y, z) = (raw[0][b][j], raw[1][b][j], raw[2][b][j]);
                // rotate_yaw
                let n = [x * c + z * s, y, -x * s + z * c];
                let h = (row[b][j] + 0.5) / vh * height;
                let d = raw[3][b][j] * scale;
                // base + Y·h − n_facing·d, as glam computes it
                let p = [base.x + 0.0 * h - fnrm.x * d, base.y + 1.0 * h - fnrm.y * d, base.z + 0.0 * h - fnrm.z * d];
                for k in 0..3 {
                    (ch.n[k][b][j], ch.p[k][b][j]) = (n[k], p[k]);
                }
                let spread = 1.0 - (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) - QUANTISED_SPREAD > 0.0;
                let real = b * LANES + j < rows.len();
                (ch.spread[b][j], inside[b][j]) = (spread && real, !spread && real);
            }
        }
        // The box, lane by lane over the blocks, then across the lanes (min and max are
        // exact: any order gives the same box).
        let mut lo = [[f32::INFINITY; LANES]; 6];
        let mut hi = [[f32::NEG_INFINITY; LANES]; 6];
        for k in 0..6 {
            let v = if k < 3 { &ch.n[k] } else { &ch.p[k - 3] };
            for b in 0..blocks {
                for j in 0..LANES {
                    let x = v[b][j];
                    lo[k][j] = lo[k][j].min(if inside[b][j] { x } else { f32::INFINITY });
                    hi[k][j] = hi[k][j].max(if inside[b][j] { x } else { f32::NEG_INFINITY });
                }
            }
        }
        let min = |v: &[f32; LANES]| v.iter().fold(f32::INFINITY, |a, &b| a.min(b));
        let max = |v: &[f32; LANES]| v.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        let v3 = |f: &dyn Fn(usize) -> f32| Vec3::new(f(0), f(1), f(2));
        ch.bounds = ChunkBounds {
            lo: v3(&|k| min(&lo[k])),
            hi: v3(&|k| max(&hi[k])),
            p_lo: v3(&|k| min(&lo[k + 3])),
            p_hi: v3(&|k| max(&hi[k + 3])),
        };
    }
}

/// A chunk of a run, as `NormalMapShader::chunk` makes it.
struct Chunk {
    /// World normal and point of each texel, by component.
    n: Lanes3,
    p: Lanes3,
    /// The texels that `pixel` shades (their normals spread).
    spread: [[bool; LANES]; BLOCKS],
    bounds: ChunkBounds,
    /// Scratch: each texel's normal (object frame) and depth as the layers hold them, and its
    /// row.
    raw: Lanes<4>,
    row: [[f32; LANES]; BLOCKS],
}

impl Chunk {
    const EMPTY: Chunk = Chunk {
        n: [[[0.0; LANES]; BLOCKS]; 3],
        p: [[[0.0; LANES]; BLOCKS]; 3],
        spread: [[false; LANES]; BLOCKS],
        bounds: ChunkBounds::EMPTY,
        raw: [[[0.0; LANES]; BLOCKS]; 4],
        row: [[0.0; LANES]; BLOCKS],
    };
}

impl Default for Chunk {
    fn default() -> Self {
        Chunk::EMPTY
    }
}

/// Adds light `l`'s term (`ShadeLight::vector_at`, then the clamped Lambert term: the same
/// operations) for the first `blocks` blocks of `chunk` to `lit`; `INV_SQ` is the light's
/// `inverse_square`, a constant so that the block's lanes are one straight-line computation.
#[inline(always)]
fn add_light<const INV_SQ: bool>(l: &ShadeLight, chunk: &Chunk, blocks: usize, lit: &mut Lanes3) {
    let (q, e0, color) = (l.position, l.intensity, l.color);
    let (n, p) = (&chunk.n, &chunk.p);
    for b in 0..blocks {
        for j in 0..LANES {
            let (dx, dy, dz) = (q.x - p[0][b][j], q.y - p[1][b][j], q.z - p[2][b][j]);
            let len2 = dx * dx + dy * dy + dz * dz;
            let e = if INV_SQ { (e0 / len2).min(super::support::MAX_LIGHT_LENGTH) } else { e0 };
            // `vector_at` gives 0 where len2 is not positive or not finite; here only k is
            // zeroed where len2 is not positive (0 or NaN), and every such lane still ends
            // with d = 0: where len2 = +∞, k is 0 or NaN (e finite, or +∞ / +∞), so each
            // product is 0 or NaN; a component that is NaN, and a non-finite normal, make the
            // dot NaN, and `max` takes 0 over a NaN. (A select of k where three selects of
            // the vector and two tests took nine instructions a light and block.)
            let k = if len2 > 0.0 { e / len2.sqrt() } else { 0.0 };
            let (lx, ly, lz) = (dx * k, dy * k, dz * k);
            let d = (n[0][b][j] * lx + n[1][b][j] * ly + n[2][b][j] * lz).max(0.0);
            lit[0][b][j] += color.x * d;
            lit[1][b][j] += color.y * d;
            lit[2][b][j] += color.z * d;
        }
    }
}

/// The box of a chunk's normals and points (its texels whose normals do not spread): bounds
/// the sign of every texel's Lambert term for a light at once, so that a light none of them
/// faces is skipped for the whole chunk (the cull of issue 8 for per-pixel normals).
struct ChunkBounds {
    lo: Vec3,
    hi: Vec3,
    p_lo: Vec3,
    p_hi: Vec3,
}

impl ChunkBounds {
    const EMPTY: ChunkBounds =
        ChunkBounds { lo: Vec3::INFINITY, hi: Vec3::NEG_INFINITY, p_lo: Vec3::INFINITY, p_hi: Vec3::NEG_INFINITY };

    /// Adds a texel to the box (the tests' way to build one; `chunk` builds it lane by lane).
    #[cfg(test)]
    fn add(&mut self, n: Vec3, p: Vec3) {
        (self.lo, self.hi) = (self.lo.min(n), self.hi.max(n));
        (self.p_lo, self.p_hi) = (self.p_lo.min(p), self.p_hi.max(p));
    }

    /// Whether light `l` lights none of the chunk's texels: the largest n·(q − p) over the
    /// boxes (interval products) is negative by a margin far above the rounding of the
    /// per-texel term, whose clamp then gives exactly 0 for each texel — so skipping the light
    /// changes no value. Never for a negative or NaN intensity (the sign would flip), nor for
    /// an empty or NaN box (the comparison is false). The reference for `dark_lanes`, which
    /// the shader uses.
    #[cfg(test)]
    fn dark(&self, l: &ShadeLight) -> bool {
        if !(l.intensity >= 0.0) {
            return false;
        }
        let (dlo, dhi) = (l.position - self.p_hi, l.position - self.p_lo);
        let top = (self.lo * dlo).max(self.lo * dhi).max(self.hi * dlo).max(self.hi * dhi);
        let scale = self.lo.abs().max(self.hi.abs()) * dlo.abs().max(dhi.abs());
        top.x + top.y + top.z < -1e-4 * (scale.x + scale.y + scale.z)
    }

    /// `dark` of each of `lights` (at most `DARK_LANES`; the lanes past them: false), lane by
    /// lane in plain arrays so that the lights are the vector's lanes: the same operations in
    /// the same order (glam's `max` is this select, and its sums go x, y, z), so the same
    /// answers (tested).
    #[inline(always)]
    fn dark_lanes(&self, lights: &[ShadeLight]) -> [bool; DARK_LANES] {
        // Positions by component, and intensities; a padded lane's NaN intensity is never dark.
        let mut q = [[0.0f32; DARK_LANES]; 3];
        let mut e = [f32::NAN; DARK_LANES];
        for (k, l) in lights.iter().take(DARK_LANES).enumerate() {
            (q[0][k], q[1][k], q[2][k], e[k]) = (l.position.x, l.position.y, l.position.z, l.intensity);
        }
        let max = |a: f32, b: f32| if a > b { a } else { b };
        let (lo, hi, p_lo, p_hi) = (self.lo.to_array(), self.hi.to_array(), self.p_lo.to_array(), self.p_hi.to_array());
        let mut dark = [false; DARK_LANES];
        for (k, dark) in dark.iter_mut().enumerate() {
            let (mut top, mut scale) = ([0.0f32; 3], [0.0f32; 3]);
            for c in 0..3 {
                let (dlo, dhi) = (q[c][k] - p_hi[c], q[c][k] - p_lo[c]);
                top[c] = max(max(max(lo[c] * dlo, lo[c] * dhi), hi[c] * dlo), hi[c] * dhi);
                scale[c] = max(lo[c].abs(), hi[c].abs()) * max(dlo.abs(), dhi.abs());
            }
            // Not `&&`: both sides computed, so that the lanes need no branch.
            *dark = (e[k] >= 0.0) & (top[0] + top[1] + top[2] < -1e-4 * (scale[0] + scale[1] + scale[2]));
        }
        dark
    }
}

/// Lights `ChunkBounds::dark_lanes` tests at once: eight, one AVX2 vector.
const DARK_LANES: usize = 8;

/// Below this, 1 − |n̄|² is the 8-bit quantisation of a unit normal, not a spread of normals
/// (each component is off by up to 1/255, so |n|² by up to about 0.012).
pub const QUANTISED_SPREAD: f32 = 0.02;

/// How the normals that a texel averages spread about their mean n̄: in total 1 − |n̄|² (the
/// mean of unit normals is shorter the more they differ), along the directions in which the
/// normal field changes across the texel (the differences of its covered neighbours').
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spread {
    /// 1 − |n̄|², less the 8-bit quantisation; 0 for a unit normal.
    pub total: f32,
    /// The normal's change per texel along the row and along the column.
    pub gx: Vec3,
    pub gy: Vec3,
}

impl NormalMapShader<'_> {
    /// The spread of texel (c, r)'s normals (`n` its mean, in the world; `sin`, `cos` the
    /// object's yaw).
    #[inline]
    fn spread(&self, c: usize, r: usize, n: Vec3, sin: f32, cos: f32) -> Spread {
        let total = (1.0 - n.length_squared() - QUANTISED_SPREAD).max(0.0);
        if total <= 0.0 {
            return Spread::default();
        }
        let v = self.view;
        // A covered neighbour's normal, in the world.
        let at = |c: usize, r: usize| {
            let i = v.idx(c, r);
            v.is_covered(i).then(|| rotate_yaw(Vec3::from_array(self.normals[i]), sin, cos))
        };
        // The central difference, or a one-sided one beside an uncovered neighbour.
        let diff = |a: Option<Vec3>, b: Option<Vec3>| match (a, b) {
            (Some(a), Some(b)) => (b - a) * 0.5,
            (Some(a), None) => n - a,
            (None, Some(b)) => b - n,
            (None, None) => Vec3::ZERO,
        };
        let left = (c > 0).then(|| at(c - 1, r)).flatten();
        let right = (c + 1 < v.width).then(|| at(c + 1, r)).flatten();
        let down = (r > 0).then(|| at(c, r - 1)).flatten();
        let up = (r + 1 < v.height).then(|| at(c, r + 1)).flatten();
        Spread { total, gx: diff(left, right), gy: diff(down, up) }
    }
}

/// A texel's mean diffuse term, mean(max(0, n·l)) over the normals it averages, from their
/// mean n̄ and their [`Spread`]: n̄·l is the mean of n·l exactly (it is linear), but the clamp
/// is not, and where a texel holds a terminator (some of its normals face the light, some
/// away) max(0, n̄·l) is too dark. The variance of n·l is the spread's share along l,
/// σ² = total · ((gx·l)² + (gy·l)²) / (|gx|² + |gy|²); taken as a uniform spread over
/// [μ − w, μ + w] (w = √3·σ), mean(max(0, n·l)) = (μ + w)² / 4w where |μ| < w, and max(0, μ)
/// elsewhere. A unit normal, or one whose neighbours are alike, shades as max(0, n·l).
#[inline]
pub fn filtered_lambert(n: Vec3, l: Vec3, spread: &Spread) -> f32 {
    let mu = n.dot(l);
    let g2 = spread.gx.length_squared() + spread.gy.length_squared();
    if spread.total <= 0.0 || !(g2 > 1e-12) {
        return mu.max(0.0);
    }
    let (a, b) = (spread.gx.dot(l), spread.gy.dot(l));
    let w = (3.0 * spread.total * (a * a + b * b) / g2).sqrt();
    if !(mu < w) {
        mu.max(0.0)
    } else if mu <= -w {
        0.0
    } else {
        (mu + w) * (mu + w) / (4.0 * w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2048, ..ProptestConfig::default() })]
        /// A light the chunk's box calls dark lights none of its texels: each texel's Lambert
        /// term, computed as the shading loop computes it, is exactly 0. Small chunks (tight
        /// boxes, the cases where the bound is near 0) are drawn often.
        #[test]
        fn a_dark_light_lights_no_texel_of_the_chunk(
            texels in prop::collection::vec(((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), (-1.0f32..1.0, 0.0f32..2.0, -1.0f32..1.0)), 1..5),
            q in (-30.0f32..30.0, -5.0f32..10.0, -30.0f32..30.0),
            inverse_square in any::<bool>(),
        ) {
            let light = ShadeLight { position: Vec3::new(q.0, q.1, q.2), intensity: 0.7, color: Vec3::ONE, inverse_square };
            let mut bounds = ChunkBounds::EMPTY;
            let texels: Vec<(Vec3, Vec3)> = texels
                .iter()
                .map(|&((nx, ny, nz), (px, py, pz))| (Vec3::new(nx, ny, nz).normalize_or_zero(), Vec3::new(px, py, pz)))
                .collect();
            for &(n, p) in &texels {
                bounds.add(n, p);
            }
            if bounds.dark(&light) {
                for &(n, p) in &texels {
                    prop_assert_eq!(n.dot(light.vector_at(p)).max(0.0), 0.0, "n {} p {}", n, p);
                }
            }
        }

        /// The cull in lanes answers as `dark` does, light by light: boxes of normals and
        /// points (the empty box among them), lights near and far, in front and behind, with
        /// zero, negative and NaN intensities, fewer lights than lanes and as many.
        #[test]
        fn dark_lanes_is_dark_light_by_light(
            texels in prop::collection::vec(((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), (-1.0f32..1.0, 0.0f32..2.0, -1.0f32..1.0)), 0..5),
            lights in prop::collection::vec(
                ((-30.0f32..30.0, -5.0f32..10.0, -30.0f32..30.0), prop_oneof![Just(0.0f32), Just(-1.0), Just(f32::NAN), 0.0f32..2.0]),
                0..=DARK_LANES,
            ),
        ) {
            let mut bounds = ChunkBounds::EMPTY;
            for &((nx, ny, nz), (px, py, pz)) in &texels {
                bounds.add(Vec3::new(nx, ny, nz).normalize_or_zero(), Vec3::new(px, py, pz));
            }
            let lights: Vec<ShadeLight> = lights
                .iter()
                .map(|&((x, y, z), intensity)| ShadeLight { position: Vec3::new(x, y, z), intensity, color: Vec3::ONE, inverse_square: false })
                .collect();
            let lanes = bounds.dark_lanes(&lights);
            for (k, l) in lights.iter().enumerate() {
                prop_assert_eq!(lanes[k], bounds.dark(l), "light {}", k);
            }
            prop_assert!(lanes[lights.len()..].iter().all(|&d| !d));
        }
    }

    #[test]
    fn a_light_behind_every_normal_is_dark_and_one_in_front_is_not() {
        let mut bounds = ChunkBounds::EMPTY;
        for k in 0..10 {
            bounds.add(Vec3::new(0.1 * (k as f32 - 5.0), 0.0, 1.0).normalize(), Vec3::new(0.0, k as f32 * 0.1, 0.0));
        }
        let behind = ShadeLight {
            position: Vec3::new(0.0, 1.0, -10.0),
            intensity: 1.0,
            color: Vec3::ONE,
            inverse_square: false,
        };
        let front = ShadeLight { position: Vec3::new(0.0, 1.0, 10.0), ..behind };
        assert!(bounds.dark(&behind));
        assert!(!bounds.dark(&front));
        // A negative intensity would light the back: never dark.
        assert!(!bounds.dark(&ShadeLight { intensity: -1.0, ..behind }));
        assert!(!ChunkBounds::EMPTY.dark(&behind), "an empty box is never dark");
    }

    fn white(p: Vec3) -> ShadeLight {
        ShadeLight { position: p, intensity: 1.0, color: Vec3::ONE, inverse_square: false }
    }

    #[test]
    fn flat_factor_by_hand() {
        // Facing +z, support height 2, light at (0, 1, 5): l = (0, 0, 1), l·n = 1 → 0.2 + 1.
        let f = FlatShader::new(&Facing::from_yaw(0.0), 2.0, &[white(Vec3::new(0.0, 1.0, 5.0))], 0.2);
        assert!((Vec3::from_array(f.pixel(&(), 0, [0.5, 0.5, 0.5, 1.0])) - Vec3::splat(0.6)).length() < 1e-6);
        // A light behind the plane adds nothing.
        let b = FlatShader::new(&Facing::from_yaw(0.0), 2.0, &[white(Vec3::new(0.0, 1.0, -5.0))], 0.2);
        assert!((Vec3::from_array(b.pixel(&(), 0, [0.5, 0.5, 0.5, 1.0])) - Vec3::splat(0.1)).length() < 1e-6);
    }

    #[test]
    fn filtered_lambert_by_hand() {
        // n̄ = (0.8, 0, 0): total = 1 − 0.64 − 0.02 = 0.34, changing along z only (gx = (0, 0, ½)).
        let n = Vec3::new(0.8, 0.0, 0.0);
        let s = Spread { total: 0.34, gx: Vec3::new(0.0, 0.0, 0.5), gy: Vec3::ZERO };
        // l along the change: μ = 0, w = √(3·0.34·0.25/0.25) = 1.009950; w/4 = 0.252488.
        assert!((filtered_lambert(n, Vec3::Z, &s) - 0.252_488).abs() < 1e-5);
        // l = (0.5, 0, 1): μ = 0.4, (μ + w)² / 4w = 1.409950² / 4.039800 = 0.492093.
        assert!((filtered_lambert(n, Vec3::new(0.5, 0.0, 1.0), &s) - 0.492_093).abs() < 1e-5);
        // Across the change the normals agree on n·l: the plain clamp, whatever the spread.
        assert_eq!(filtered_lambert(n, Vec3::Y, &s), 0.0);
        assert_eq!(filtered_lambert(n, Vec3::X, &s), 0.8);
        // A unit normal (no spread) is max(0, n·l).
        assert_eq!(filtered_lambert(Vec3::X, -Vec3::X, &Spread::default()), 0.0);
        assert_eq!(filtered_lambert(Vec3::X, Vec3::new(0.3, 1.0, 0.0), &Spread::default()), 0.3);
    }

    #[test]
    fn filtered_lambert_lies_between_the_clamp_and_the_clamp_plus_a_quarter_width() {
        // Convexity: mean(max(0, x)) ≥ max(0, mean x); and it exceeds it by at most w/4.
        let s = Spread { total: 0.3, gx: Vec3::new(0.3, 0.1, -0.2), gy: Vec3::new(0.0, 0.2, 0.1) };
        let n = Vec3::new(0.1, 0.6, 0.5);
        for i in 0..200 {
            let a = i as f32 * 0.1;
            let l = Vec3::new(a.cos(), (0.7 * a).sin(), a.sin()) * (1.0 + 0.01 * i as f32);
            let (mu, f) = (n.dot(l), filtered_lambert(n, l, &s));
            let g2 = s.gx.length_squared() + s.gy.length_squared();
            let w = (3.0 * s.total * (s.gx.dot(l).powi(2) + s.gy.dot(l).powi(2)) / g2).sqrt();
            assert!(f >= mu.max(0.0) - 1e-6 && f <= mu.max(0.0) + w / 4.0 + 1e-6, "l={l}: {f} vs μ={mu}, w={w}");
        }
    }

    #[test]
    fn yaw_rotation_matches_the_view_convention() {
        // d(φ) rotated by θ is d(φ + θ): d(0) = +z rotated by 90° is d(90°) = +x.
        let (s, c) = std::f32::consts::FRAC_PI_2.sin_cos();
        assert!((rotate_yaw(Vec3::Z, s, c) - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn normalmap_lights_by_the_texel_normal() {
        // One texel, normal +x, at the axis; a light on +x lights it fully, on −x not at all.
        let v = View::from_rows(1, 1, &[[1.0, 1.0, 1.0, 1.0]], Some(&[[1.0, 0.0, 0.0]]), Some(&[0.0]));
        let mk = |p: Vec3| {
            NormalMapShader {
                view: &v,
                normals: v.normal.as_deref().unwrap(),
                depths: v.depth.as_deref().unwrap(),
                facing: Facing::from_yaw(0.0),
                yaw: 0.0,
                radius: 1.0,
                height: 1.0,
                scale: 1.0,
                lights: &[],
                ambient: 0.0,
                cull_lights: true,
                avx2: false,
            }
            .pixel_with(p)
        };
        assert!((mk(Vec3::new(10.0, 0.5, 0.0))[0] - 1.0).abs() < 1e-5);
        assert_eq!(mk(Vec3::new(-10.0, 0.5, 0.0))[0], 0.0);
    }

    /// The normal-map shader of `view` (with normals and depth) that the run tests use: the
    /// portable run, lights culled.
    fn test_shader<'a>(view: &'a View, lights: &'a [ShadeLight], facing: Facing) -> NormalMapShader<'a> {
        NormalMapShader {
            view,
            normals: view.normal.as_deref().unwrap(),
            depths: view.depth.as_deref().unwrap(),
            facing,
            yaw: 0.8,
            radius: 1.0,
            height: 2.0,
            scale: 1.0,
            lights,
            ambient: 0.1,
            cull_lights: true,
            avx2: false,
        }
    }

    #[test]
    fn normalmap_run_equals_pixel_by_pixel() {
        // A 3×70 view (more than one chunk of the run): unit normals, short ones (spread),
        // varied depths; lights of both falloffs, one exactly on a texel's point, one far.
        let (w, h) = (3usize, 70usize);
        let mut albedo = Vec::new();
        let (mut normals, mut depths) = (Vec::new(), Vec::new());
        for i in 0..w * h {
            let a = i as f32 * 0.37;
            let len = if i % 5 == 0 { 0.6 } else { 1.0 };
            albedo.push([0.2 + 0.5 * (a.sin() * 0.5 + 0.5), 0.4, 0.9, 1.0]);
            normals.push([a.cos() * len, (0.3 * a).sin() * 0.3 * len, a.sin() * len]);
            depths.push(0.1 * (0.7 * a).sin());
        }
        let v = View::from_rows(w, h, &albedo, Some(&normals), Some(&depths));
        let light = |p: Vec3, inverse_square: bool| ShadeLight {
            position: p,
            intensity: 0.7,
            color: Vec3::new(1.0, 0.8, 0.6),
            inverse_square,
        };
        let facing = Facing::from_yaw(0.3);
        // The point of texel (1, 10): x = 0, height 10.5/70·2, depth of that texel.
        let on_point = Vec3::Y * (10.5 / 70.0 * 2.0) - facing.n * v.depth.as_ref().unwrap()[v.idx(1, 10)];
        // And the degenerate lengths the run treats apart from `vector_at`: exactly 0 (on the
        // point, both falloffs, and 1e-30 off it, which the point's rounding absorbs) and +∞
        // (1e30 off: its square overflows). A length that underflows from an offset that
        // does not is `add_light_is_vector_at_at_degenerate_distances`'s case.
        let lights = [
            light(Vec3::new(3.0, 2.0, 1.0), false),
            light(Vec3::new(-2.0, 0.5, 2.0), true),
            light(on_point, true),
            light(on_point, false),
            light(on_point + Vec3::new(1e-30, 0.0, -1e-30), false),
            light(on_point + Vec3::new(1e-30, 1e-30, 0.0), true),
            light(Vec3::new(1e30, 0.0, -1e30), false),
            light(Vec3::new(-1e30, 1e30, 0.0), true),
            light(Vec3::new(0.0, 1e6, 0.0), false),
        ];
        let sh = test_shader(&v, &lights, facing);
        // The portable run and, where the CPU has AVX2, its clone.
        for avx2 in [false, crate::simd::avx2_available()] {
            let sh = NormalMapShader { avx2, ..sh };
            let mut col = NormalMapColumn::default();
            for c in 0..w {
                sh.column(c, &mut col);
                let rows: Vec<u32> = (0..h as u32).rev().collect();
                let texels: Vec<[f32; 4]> = rows.iter().map(|&r| v.albedo[v.idx(c, r as usize)]).collect();
                let run = super::super::pixels_of(&sh, &col, &rows, &texels);
                for ((&r, t), got) in rows.iter().zip(&texels).zip(&run) {
                    let want = sh.pixel(&col, r as usize, *t);
                    assert_eq!(want.map(f32::to_bits), got.map(f32::to_bits), "avx2={avx2} c={c} r={r}");
                }
                // A whole chunk and a partial one (padded), filled into one chunk as the run
                // does: the box is that of their texels that do not spread, and no padded lane
                // of the blocks in use spreads.
                let mut chunk = Chunk::EMPTY;
                for part in [&rows[..64], &rows[64..]] {
                    let blocks = part.len().div_ceil(LANES);
                    sh.chunk(&col, part, blocks, &mut chunk);
                    let mut want = ChunkBounds::EMPTY;
                    for j in 0..blocks * LANES {
                        let (b, k) = (j / LANES, j % LANES);
                        assert!(j < part.len() || !chunk.spread[b][k]);
                        if j < part.len() && !chunk.spread[b][k] {
                            let at = |v: &Lanes3| Vec3::new(v[0][b][k], v[1][b][k], v[2][b][k]);
                            want.add(at(&chunk.n), at(&chunk.p));
                        }
                    }
                    let b = &chunk.bounds;
                    assert_eq!((b.lo, b.hi, b.p_lo, b.p_hi), (want.lo, want.hi, want.p_lo, want.p_hi), "c={c}");
                }
            }
        }
    }

    #[test]
    fn a_view_kept_without_its_albedo_shades_the_same_bits() {
        // A 3×70 view whose texels spread (short normals) beside uncovered texels and faint
        // ones (alpha 0.001, an alpha byte of 0 when packed): a spread reads which of its
        // neighbours are covered, and the coverage flags of a morph kept without its f32
        // albedo (`morph::without_albedo`) must give it the albedo's answer.
        let (w, h) = (3usize, 70usize);
        let (mut albedo, mut normals, mut depths) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..w * h {
            let a = i as f32 * 0.37;
            let len = if i % 3 == 0 { 0.5 } else { 1.0 };
            let alpha = [1.0, 0.0, 1.0, 0.001, 1.0, 0.0, 0.7][i % 7];
            albedo.push([0.3, 0.6, 0.2, alpha]);
            normals.push(if alpha > 0.0 { [a.cos() * len, 0.2 * len, a.sin() * len] } else { [0.0; 3] });
            depths.push(0.1 * (0.7 * a).sin());
        }
        let v = View::from_rows(w, h, &albedo, Some(&normals), Some(&depths));
        let lean = crate::morph::without_albedo(v.clone());
        // Flags that call every texel covered: the test must tell them apart.
        let wrong = View { coverage: vec![true; w * h], ..lean.clone() };
        let lights = [ShadeLight {
            position: Vec3::new(3.0, 2.0, 1.0),
            intensity: 0.9,
            color: Vec3::ONE,
            inverse_square: false,
        }];
        let shade = |view: &View, c: usize| {
            let sh = test_shader(view, &lights, Facing::from_yaw(0.3));
            let mut col = NormalMapColumn::default();
            sh.column(c, &mut col);
            let rows: Vec<u32> = (0..h as u32).filter(|&r| v.is_covered(v.idx(c, r as usize))).collect();
            let texels: Vec<[f32; 4]> = rows.iter().map(|&r| v.albedo[v.idx(c, r as usize)]).collect();
            let out = super::super::pixels_of(&sh, &col, &rows, &texels);
            out.into_iter().flatten().map(f32::to_bits).collect::<Vec<u32>>()
        };
        let mut told_apart = false;
        for c in 0..w {
            assert_eq!(shade(&v, c), shade(&lean, c), "column {c}");
            told_apart |= shade(&v, c) != shade(&wrong, c);
        }
        assert!(told_apart, "the shading does not depend on the neighbours' coverage here");
    }

    /// `add_light` gives, lane by lane, `pixel`'s term (n · `vector_at`(p), clamped) to the
    /// bit, also where the light's distance is 0, underflows to 0 from an offset that is not
    /// (1e-30), overflows to +∞ (1e30), or is NaN (a NaN point), for both falloffs.
    #[test]
    fn add_light_is_vector_at_at_degenerate_distances() {
        let points = [
            Vec3::ZERO,
            Vec3::splat(1e-30),
            Vec3::new(1e-30, -1e-30, 1e-30),
            Vec3::new(1e30, 0.0, 0.0),
            Vec3::new(-1e30, 1e30, 0.0),
            Vec3::new(f32::NAN, 0.0, 0.0),
            Vec3::new(0.5, 0.25, -1.0),
            Vec3::new(f32::INFINITY, 0.0, 0.0),
        ];
        // Facing the light at the underflowing offsets with no zero component (a zero times
        // an infinite light vector would make the dot NaN, and hide the case).
        let toward = |v: Vec3| v.normalize();
        let normals = [
            Vec3::X,
            toward(Vec3::splat(-1.0)),
            toward(Vec3::new(-1.0, 1.0, -1.0)),
            Vec3::new(0.6, 0.0, 0.8),
            Vec3::Z,
            Vec3::X,
            -Vec3::Z,
            Vec3::X,
        ];
        let mut chunk = Chunk::EMPTY;
        for (j, (p, n)) in points.iter().zip(normals).enumerate() {
            for k in 0..3 {
                (chunk.p[k][0][j], chunk.n[k][0][j]) = (p[k], n[k]);
            }
        }
        for inverse_square in [false, true] {
            let l =
                ShadeLight { position: Vec3::ZERO, intensity: 0.7, color: Vec3::new(1.0, 0.5, 0.25), inverse_square };
            let mut lit: Lanes3 = [[[0.0; LANES]; BLOCKS]; 3];
            if inverse_square {
                add_light::<true>(&l, &chunk, 1, &mut lit);
            } else {
                add_light::<false>(&l, &chunk, 1, &mut lit);
            }
            for (j, (&p, n)) in points.iter().zip(normals).enumerate() {
                let d = n.dot(l.vector_at(p)).max(0.0);
                let want = [l.color.x * d, l.color.y * d, l.color.z * d];
                let got = [lit[0][0][j], lit[1][0][j], lit[2][0][j]];
                assert_eq!(got.map(f32::to_bits), want.map(|v| (0.0 + v).to_bits()), "lane {j}, {inverse_square}");
            }
        }
    }

    impl NormalMapShader<'_> {
        fn pixel_with(self, light: Vec3) -> [f32; 3] {
            let ls = [white(light)];
            let s = NormalMapShader { lights: &ls, ..self };
            let mut col = NormalMapColumn::default();
            s.column(0, &mut col);
            s.pixel(&col, 0, [1.0, 1.0, 1.0, 1.0])
        }
    }
}
