//! The paper's per-pixel model on the support (§3.3, eq. 3–7; SPEC §4 "read exactly").
//!
//! Input: the sprite's facing (plane normal n = d(φ), in-plane axis t = r(φ)), the view's
//! width and spans, and the support maps. Output: shaded linear colour per texel. Everything
//! that depends only on the column (eq. 3–4: P_c, Nc, rim index j, the rim light vectors and
//! the cull) is computed once per column; eq. 5–7 run per pixel.

use super::support::SupportMaps;
use super::{Lanes, Lanes3, Shader};
use crate::asset::Span;
use glam::Vec3;

/// The sprite plane's orientation in the frame the maps live in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facing {
    /// n = d(φ) = (sin φ, 0, cos φ): from the axis towards the viewer.
    pub n: Vec3,
    /// t = r(φ) = (cos φ, 0, −sin φ): the image's right axis.
    pub t: Vec3,
}

impl Facing {
    /// The facing of a viewing yaw φ (radians).
    pub fn from_yaw(phi: f32) -> Facing {
        Facing { n: Vec3::new(phi.sin(), 0.0, phi.cos()), t: Vec3::new(phi.cos(), 0.0, -phi.sin()) }
    }
}

/// Column c's point on the support and its rim component (eq. 3–4 as SPEC §4 reads them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColumnGeom {
    /// x_c = ((c + ½)/W)·2R − R (the paper's 2kS_c/C_resX lacks the −R).
    pub x: f32,
    /// P_c = x_c·t + sqrt(R² − x_c²)·n: the front surface point.
    pub p: Vec3,
    /// Nc = P_c / R: the lateral normal.
    pub nc: Vec3,
    /// j = ⌊angle(P_c)/2π · M⌋ mod M, angle by atan2 in [0, 2π) (never the paper's Arccos).
    pub j: usize,
}

/// Eq. 3–4: maps image column `c` of a `width`-wide view onto the support.
pub fn column_geometry(c: usize, width: usize, radius: f32, facing: &Facing, m: usize) -> ColumnGeom {
    let x = ((c as f32 + 0.5) / width as f32) * 2.0 * radius - radius;
    let front = (radius * radius - x * x).max(0.0).sqrt();
    let p = facing.t * x + facing.n * front;
    let nc = p / radius;
    let angle = p.z.atan2(p.x).rem_euclid(std::f32::consts::TAU);
    let j = ((angle / std::f32::consts::TAU * m as f32) as usize) % m;
    ColumnGeom { x, p, nc, j }
}

/// The interpolation parameter of row `r` in a column's span (SPEC §4, eq. 5):
/// t = (r − Y1)/C_resY, and ½ when C_resY = 0.
pub fn span_t(r: usize, span: Span) -> f32 {
    let res = span.res_y();
    if res == 0 {
        0.5
    } else {
        ((r as f32 - span.y1 as f32) / res as f32).clamp(0.0, 1.0)
    }
}

/// Eq. 5: l = t·Lu[j] + (1 − t)·Ll[j].
#[inline]
pub fn eq5_light(t: f32, lu: Vec3, ll: Vec3) -> Vec3 {
    lu * t + ll * (1.0 - t)
}

/// Eq. 6 with s = 1 − t (the paper's (1 − y)/C_resY is a typo: the top must tilt up):
/// N = normalize(Nc + (1 − s)·Ns − s·Ns), Ns = ŷ.
#[inline]
pub fn eq6_normal(nc: Vec3, t: f32) -> Vec3 {
    let s = 1.0 - t;
    (nc + Vec3::Y * (1.0 - s) - Vec3::Y * s).normalize_or_zero()
}

/// Eq. 7 with SPEC §4's additions: albedo·(ambient + Σ_i color_i·max(0, l_i·N)).
#[inline]
pub fn eq7_colour(albedo: Vec3, ambient: f32, lit: Vec3) -> Vec3 {
    albedo * (Vec3::splat(ambient) + lit)
}

/// The cull that never changes a pixel: light vectors `lu`, `ll` contribute nothing for any
/// normal eq. 6 can give at a column with lateral normal `nc` (N ∝ Nc + m·Ns, m ∈ [−1, 1], and
/// l·N is linear in m for each rim vector, so checking m = ±1 for both suffices).
pub fn provably_dark(nc: Vec3, lu: Vec3, ll: Vec3) -> bool {
    let (up, down) = (nc + Vec3::Y, nc - Vec3::Y);
    lu.dot(up) <= 0.0 && lu.dot(down) <= 0.0 && ll.dot(up) <= 0.0 && ll.dot(down) <= 0.0
}

/// `cylinder` and `cylinder-literal`: the paper's model over one view.
pub struct CylinderShader<'a> {
    pub maps: &'a SupportMaps,
    pub facing: Facing,
    pub width: usize,
    pub spans: &'a [Option<Span>],
    pub colors: &'a [Vec3],
    pub ambient: f32,
    /// Skip, per column, a light that provably adds nothing there (`provably_dark`).
    pub cull_lights: bool,
    /// Shade runs in the AVX2 clone (`crate::simd`; only where the CPU has it).
    pub avx2: bool,
}

/// What a column of the cylinder model keeps: its span and, per light not culled there, the
/// rim vectors reduced to the four dot products eq. 5–7 need (see `pixel`).
#[derive(Default)]
pub struct CylinderColumn {
    /// First row of the span, and 1 / C_resY (0 when C_resY = 0: t = ½).
    y1: f32,
    inv_res: f32,
    /// Per light: [Lu·Nc, Lu·Ns, Ll·Nc, Ll·Ns] and its colour.
    lights: Vec<([f32; 4], Vec3)>,
}

impl Shader for CylinderShader<'_> {
    type Column = CylinderColumn;

    #[inline(always)]
    fn column(&self, c: usize, col: &mut CylinderColumn) {
        let g = column_geometry(c, self.width, self.maps.radius, &self.facing, self.maps.m);
        let span = self.spans.get(c).copied().flatten().unwrap_or(Span { y1: 0, y2: 0 });
        col.y1 = span.y1 as f32;
        col.inv_res = if span.res_y() == 0 { 0.0 } else { 1.0 / span.res_y() as f32 };
        col.lights.clear();
        for (&[lu, ll], &color) in self.maps.component(g.j).iter().zip(self.colors) {
            if !(self.cull_lights && provably_dark(g.nc, lu, ll)) {
                col.lights.push(([lu.dot(g.nc), lu.y, ll.dot(g.nc), ll.y], color));
            }
        }
    }

    /// Eq. 5–7 per pixel, with the column's part hoisted: N = (Nc + m·Ns)/√(1 + m²) with
    /// m = 2t − 1 (eq. 6, |Nc| = 1, Nc ⊥ Ns), so l·N = [t·(Lu·Nc + m·Lu·Ns) + (1 − t)·(Ll·Nc +
    /// m·Ll·Ns)]/√(1 + m²) with l from eq. 5 — the same value as `eq5_light(..).dot(eq6_normal(..))`
    /// (tested), without a vector normalisation per pixel.
    #[inline]
    fn pixel(&self, col: &CylinderColumn, r: usize, albedo: [f32; 4]) -> [f32; 3] {
        let t = if col.inv_res == 0.0 { 0.5 } else { ((r as f32 - col.y1) * col.inv_res).clamp(0.0, 1.0) };
        let m = 2.0 * t - 1.0;
        let inv = 1.0 / (1.0 + m * m).sqrt();
        let mut lit = Vec3::ZERO;
        for &([au, bu, al, bl], color) in &col.lights {
            let d = (t * (au + m * bu) + (1.0 - t) * (al + m * bl)) * inv;
            lit += color * d.max(0.0);
        }
        eq7_colour(Vec3::new(albedo[0], albedo[1], albedo[2]), self.ambient, lit).to_array()
    }

    /// `CylinderShader::run`, in the AVX2 clone where the CPU has it.
    fn pixels(&self, col: &CylinderColumn, rows: &[u32], albedo: &Lanes<4>, out: &mut Lanes3) {
        run_dispatched(self.avx2, self, col, rows, albedo, out);
    }
}

crate::avx2_dispatch! {
    /// `CylinderShader::run`, in the AVX2 clone when asked.
    fn run_dispatched(
        shader: &CylinderShader,
        col: &CylinderColumn,
        rows: &[u32],
        albedo: &Lanes<4>,
        out: &mut Lanes3,
    ) = CylinderShader::run;
}

impl CylinderShader<'_> {
    /// `pixel` over a chunk in plain arrays (the same operations in the same order, so the
    /// same values): one loop per light over the chunk's pixels, which vectorises. The loops
    /// go over whole blocks of `LANES` pixels (the last block padded with harmless values,
    /// never used; `super::CHUNK`).
    #[inline(always)]
    fn run(&self, col: &CylinderColumn, rows: &[u32], albedo: &Lanes<4>, out: &mut Lanes3) {
        use super::{CHUNK, LANES};
        let rows = &rows[..rows.len().min(CHUNK)];
        // A block at a time, from its rows to its colours, with every light inside it: the
        // block's parameters and sums stay in registers (lights outside the blocks, the sums
        // were loaded and stored again for each light, and every array of the chunk was
        // zeroed first). Each pixel's operations and their order are those of `pixel`.
        for (b, rows) in rows.chunks(LANES).enumerate() {
            // The padded lanes of a last, short block shade row 0: harmless, never used.
            let mut r = [0.0f32; LANES];
            for (r, &row) in r.iter_mut().zip(rows) {
                *r = row as f32;
            }
            // t as `pixel` takes it, the test of C_resY out of the lanes' loop (inside it, the
            // loop was not vectorised).
            let mut t = [0.5f32; LANES];
            if col.inv_res != 0.0 {
                for (t, r) in t.iter_mut().zip(r) {
                    *t = ((r - col.y1) * col.inv_res).clamp(0.0, 1.0);
                }
            }
            let (mut m, mut inv) = ([0.0f32; LANES], [0.0f32; LANES]);
            for j in 0..LANES {
                m[j] = 2.0 * t[j] - 1.0;
                inv[j] = 1.0 / (1.0 + m[j] * m[j]).sqrt();
            }
            let mut lit = [[0.0f32; LANES]; 3];
            for &([au, bu, al, bl], color) in &col.lights {
                for j in 0..LANES {
                    let (t, m) = (t[j], m[j]);
                    let d = ((t * (au + m * bu) + (1.0 - t) * (al + m * bl)) * inv[j]).max(0.0);
                    lit[0][j] += color.x * d;
                    lit[1][j] += color.y * d;
                    lit[2][j] += color.z * d;
                }
            }
            // Eq. 7's last step (`super::finish_chunk`'s, a block at a time).
            for k in 0..3 {
                for j in 0..LANES {
                    out[k][b][j] = albedo[k][b][j] * (self.ambient + lit[k][j]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq3_eq4_column_mapping_by_hand() {
        // φ = 0: n = +z, t = +x. W = 4, R = 1: column 3 has x = (3.5/4)·2 − 1 = 0.75,
        // P = (0.75, 0, sqrt(1 − 0.5625) = 0.661438); angle = atan2(0.661438, 0.75) = 0.722734 rad;
        // with M = 8: j = ⌊0.722734 / 2π · 8⌋ = ⌊0.920217⌋ = 0.
        let f = Facing::from_yaw(0.0);
        let g = column_geometry(3, 4, 1.0, &f, 8);
        assert!((g.x - 0.75).abs() < 1e-6);
        assert!((g.p - Vec3::new(0.75, 0.0, 0.661_438)).length() < 1e-5);
        assert!((g.nc.length() - 1.0).abs() < 1e-6);
        assert_eq!(g.j, 0);
        // Column 0: x = −0.75, angle = π − 0.722734 = 2.418858 → j = ⌊3.07978⌋ = 3.
        assert_eq!(column_geometry(0, 4, 1.0, &f, 8).j, 3);
    }

    #[test]
    fn eq4_uses_atan2_over_the_full_circle() {
        // φ = π: n = −z, the front surface has z < 0, angles in (π, 2π): j in the upper half.
        let f = Facing::from_yaw(std::f32::consts::PI);
        for c in 0..16 {
            let g = column_geometry(c, 16, 1.0, &f, 64);
            assert!(g.j >= 32 && g.j < 64, "c={c} j={}", g.j);
        }
    }

    #[test]
    fn eq5_interpolates_between_rims() {
        let (lu, ll) = (Vec3::new(0.0, 2.0, 0.0), Vec3::new(2.0, 0.0, 0.0));
        assert_eq!(eq5_light(1.0, lu, ll), lu);
        assert_eq!(eq5_light(0.0, lu, ll), ll);
        assert!((eq5_light(0.25, lu, ll) - Vec3::new(1.5, 0.5, 0.0)).length() < 1e-6);
    }

    #[test]
    fn eq5_span_parameter() {
        let s = Span { y1: 10, y2: 30 };
        assert_eq!(span_t(10, s), 0.0);
        assert_eq!(span_t(30, s), 1.0);
        assert_eq!(span_t(15, s), 0.25);
        assert_eq!(span_t(7, Span { y1: 7, y2: 7 }), 0.5);
    }

    #[test]
    fn eq6_normal_tilts_up_at_the_top() {
        // Nc = +x: bottom (t = 0, s = 1) → (1, −1, 0)/√2; top → (1, 1, 0)/√2; middle → +x.
        let h = 1.0 / 2f32.sqrt();
        assert!((eq6_normal(Vec3::X, 0.0) - Vec3::new(h, -h, 0.0)).length() < 1e-6);
        assert!((eq6_normal(Vec3::X, 1.0) - Vec3::new(h, h, 0.0)).length() < 1e-6);
        assert!((eq6_normal(Vec3::X, 0.5) - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn eq7_colour_by_hand() {
        // Albedo 0.5, ambient 0.1, one white light with l·N = 0.6: 0.5·(0.1 + 0.6) = 0.35.
        let c = eq7_colour(Vec3::splat(0.5), 0.1, Vec3::splat(0.6));
        assert!((c - Vec3::splat(0.35)).length() < 1e-6);
    }

    /// The shader the tests use: 8 columns, ambient 0.1, the light cull on.
    fn shader<'a>(
        maps: &'a SupportMaps,
        spans: &'a [Option<Span>],
        colors: &'a [Vec3],
        f: Facing,
    ) -> CylinderShader<'a> {
        CylinderShader { maps, facing: f, width: 8, spans, colors, ambient: 0.1, cull_lights: true, avx2: false }
    }

    #[test]
    fn hoisted_pixel_equals_the_equations() {
        use super::super::support::{ShadeLight, SupportMaps};
        let light =
            ShadeLight { position: Vec3::new(2.0, 3.0, 1.0), intensity: 0.9, color: Vec3::ONE, inverse_square: false };
        let mut maps = SupportMaps::new(16, 1.0, 2.0, false);
        maps.update(&[light]);
        let spans = vec![Some(Span { y1: 2, y2: 12 }); 8];
        let colors = [Vec3::ONE];
        let f = Facing::from_yaw(0.4);
        let sh = shader(&maps, &spans, &colors, f);
        let mut col = CylinderColumn::default();
        for c in 0..8 {
            sh.column(c, &mut col);
            let g = column_geometry(c, 8, 1.0, &f, 16);
            let [lu, ll] = maps.component(g.j)[0];
            for r in 2..=12 {
                let t = span_t(r, Span { y1: 2, y2: 12 });
                let l = eq5_light(t, lu, ll);
                let want = eq7_colour(Vec3::splat(0.5), 0.1, Vec3::splat(l.dot(eq6_normal(g.nc, t)).max(0.0)));
                let got = Vec3::from_array(sh.pixel(&col, r, [0.5, 0.5, 0.5, 1.0]));
                assert!((got - want).length() < 1e-5, "c={c} r={r}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn cylinder_run_equals_pixel_by_pixel() {
        use super::super::support::{ShadeLight, SupportMaps};
        let lights: Vec<ShadeLight> = (0..5)
            .map(|i| ShadeLight {
                position: Vec3::new(2.0 - i as f32, 0.5 + i as f32, 1.5 * (i as f32).cos()),
                intensity: 0.3 + 0.1 * i as f32,
                color: Vec3::new(1.0, 0.9 - 0.1 * i as f32, 0.7),
                inverse_square: i % 2 == 1,
            })
            .collect();
        let mut maps = SupportMaps::new(32, 1.0, 2.0, false);
        maps.update(&lights);
        let spans: Vec<Option<Span>> = (0..8).map(|c| Some(Span { y1: c, y2: 100 + 3 * c })).collect();
        let colors: Vec<Vec3> = lights.iter().map(|l| l.color).collect();
        let f = Facing::from_yaw(-0.7);
        // The portable run and, where the CPU has AVX2, its clone.
        for avx2 in [false, crate::simd::avx2_available()] {
            let sh = CylinderShader { avx2, ..shader(&maps, &spans, &colors, f) };
            let mut col = CylinderColumn::default();
            for c in 0..8 {
                sh.column(c, &mut col);
                // More rows than one chunk, some outside the span (t clamps).
                let rows: Vec<u32> = (0..150).rev().collect();
                let texels: Vec<[f32; 4]> = rows.iter().map(|&r| [0.3 + r as f32 / 300.0, 0.5, 0.7, 1.0]).collect();
                let run = super::super::pixels_of(&sh, &col, &rows, &texels);
                for ((&r, t), got) in rows.iter().zip(&texels).zip(&run) {
                    let want = sh.pixel(&col, r as usize, *t);
                    assert_eq!(want.map(f32::to_bits), got.map(f32::to_bits), "avx2={avx2} c={c} r={r}");
                }
            }
        }
    }

    #[test]
    fn cull_is_exact_on_the_eq6_normals() {
        // A light vector below and behind: dark for every m in [−1, 1].
        let nc = Vec3::X;
        assert!(provably_dark(nc, Vec3::new(-1.0, 0.0, 0.0), Vec3::new(-1.0, -0.5, 0.0)));
        // Straight overhead: lit at the top (N tilts up), so never culled.
        assert!(!provably_dark(nc, Vec3::Y, Vec3::Y));
        for i in 0..=20 {
            let n = eq6_normal(nc, i as f32 / 20.0);
            assert!(Vec3::new(-1.0, 0.0, 0.0).dot(n) <= 0.0);
            assert!(Vec3::new(-1.0, -0.5, 0.0).dot(n) <= 0.0);
        }
    }
}
