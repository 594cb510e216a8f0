//! The comparison modes of SPEC §4: `unshaded`, `flat` and `normalmap`.
//!
//! `flat` is the conventional billboard model the paper criticises (one normal, light vectors
//! at the support's centre); `normalmap` shades each texel with its own normal and 3D point
//! from the normal and depth layers, the upper bound an image-based model can reach.

use super::cylinder::Facing;
use super::support::ShadeLight;
use super::Shader;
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
}

/// A column of `normalmap`: its index and its position along the image's right axis.
#[derive(Default)]
pub struct NormalMapColumn {
    c: usize,
    base: Vec3,
    /// sin and cos of the object's yaw (hoisted out of the per-pixel loop).
    sin_cos: (f32, f32),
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
        let lit: Vec3 = self.lights.iter().map(|l| l.color * l.vector_at(p).dot(n).max(0.0)).sum();
        (Vec3::new(albedo[0], albedo[1], albedo[2]) * (Vec3::splat(self.ambient) + lit)).to_array()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            }
            .pixel_with(p)
        };
        assert!((mk(Vec3::new(10.0, 0.5, 0.0))[0] - 1.0).abs() < 1e-5);
        assert_eq!(mk(Vec3::new(-10.0, 0.5, 0.0))[0], 0.0);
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
