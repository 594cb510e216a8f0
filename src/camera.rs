//! The camera of SPEC §1: it walks on the ground plane at a fixed eye height and turns by yaw.
//!
//! Input: position (x, z), yaw, field of view, frame size. Output: a `Projection` that maps
//! world points to pixels with exact perspective. Yaw 0 looks along −z; positive yaw turns left.
//! Looking up or down is a vertical image shift, so vertical world lines stay vertical.

use glam::{DVec2, DVec3};

/// Nearest distance along the view axis that is drawn, metres.
pub const NEAR: f64 = 0.05;

/// Where the camera is and where it looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// x, z on the ground plane.
    pub position: DVec2,
    pub eye_height: f64,
    /// Radians; 0 looks along −z, positive turns left (towards −x).
    pub yaw: f64,
    /// Horizontal field of view, radians.
    pub hfov: f64,
    /// Look up (+) or down (−), radians, applied as a vertical image shift.
    pub pitch: f64,
}

impl Camera {
    /// The camera a scene file starts with.
    pub fn from_start(s: &crate::scene::CameraStart) -> Camera {
        Camera {
            position: s.position,
            eye_height: s.eye_height,
            yaw: s.yaw_deg.to_radians(),
            hfov: s.hfov_deg.to_radians(),
            pitch: 0.0,
        }
    }

    /// Horizontal forward direction (x, z).
    pub fn forward(&self) -> DVec2 {
        DVec2::new(-self.yaw.sin(), -self.yaw.cos())
    }

    /// Horizontal right direction (x, z).
    pub fn right(&self) -> DVec2 {
        DVec2::new(self.yaw.cos(), -self.yaw.sin())
    }

    /// Eye position in world space.
    pub fn eye(&self) -> DVec3 {
        DVec3::new(self.position.x, self.eye_height, self.position.y)
    }

    /// The projection of this camera onto a `width`×`height` frame.
    pub fn projection(&self, width: u32, height: u32) -> Projection {
        let w = width.max(1) as f64;
        let h = height.max(1) as f64;
        let hfov = self.hfov.clamp(1f64.to_radians(), 179f64.to_radians());
        let focal = (w / 2.0) / (hfov / 2.0).tan();
        let shift = focal * self.pitch.clamp(-1.2, 1.2).tan();
        Projection {
            width: width.max(1),
            height: height.max(1),
            focal,
            cx: w / 2.0,
            cy: h / 2.0 + shift,
            eye: self.eye(),
            forward: self.forward(),
            right: self.right(),
        }
    }
}

/// A camera bound to a frame size: world to camera space to pixels.
///
/// Pixel (i, j) covers [i, i+1) × [j, j+1); row 0 is the top. Camera space: x right, y up,
/// z forward (depth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    pub width: u32,
    pub height: u32,
    /// Focal length in pixels: (width / 2) / tan(hfov / 2).
    pub focal: f64,
    /// Principal point: the screen position of the view axis (cy includes the pitch shift).
    pub cx: f64,
    pub cy: f64,
    pub eye: DVec3,
    pub forward: DVec2,
    pub right: DVec2,
}

impl Projection {
    /// Camera-space coordinates of a world-space offset from the eye (`p − eye`).
    pub fn to_camera(&self, d: DVec3) -> DVec3 {
        let h = DVec2::new(d.x, d.z);
        DVec3::new(h.dot(self.right), d.y, h.dot(self.forward))
    }

    /// Screen position (x, y) of a camera-space point in front of the camera.
    pub fn project_camera(&self, c: DVec3) -> DVec2 {
        DVec2::new(self.cx + self.focal * c.x / c.z, self.cy - self.focal * c.y / c.z)
    }

    /// Screen position and depth of a world point, or `None` behind the near plane.
    pub fn project(&self, p: DVec3) -> Option<(DVec2, f64)> {
        let c = self.to_camera(p - self.eye);
        (c.z >= NEAR).then(|| (self.project_camera(c), c.z))
    }

    /// Camera-space x per unit depth of the ray through the centre of pixel column `col`.
    pub fn column_slope(&self, col: u32) -> f64 {
        (col as f64 + 0.5 - self.cx) / self.focal
    }

    /// Camera-space y per unit depth of the ray through the centre of pixel row `row`.
    pub fn row_slope(&self, row: u32) -> f64 {
        (self.cy - (row as f64 + 0.5)) / self.focal
    }

    /// Horizontal world direction (x, z) of the ray through column `col`, with forward part 1.
    pub fn column_dir(&self, col: u32) -> DVec2 {
        self.forward + self.right * self.column_slope(col)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(yaw_deg: f64) -> Camera {
        Camera {
            position: DVec2::ZERO,
            eye_height: 1.6,
            yaw: yaw_deg.to_radians(),
            hfov: 90f64.to_radians(),
            pitch: 0.0,
        }
    }

    #[test]
    fn yaw_zero_looks_down_minus_z_and_positive_yaw_turns_left() {
        let c = cam(0.0);
        assert!((c.forward() - DVec2::new(0.0, -1.0)).length() < 1e-12);
        assert!((c.right() - DVec2::new(1.0, 0.0)).length() < 1e-12);
        let l = cam(90.0);
        assert!((l.forward() - DVec2::new(-1.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn point_on_axis_projects_to_centre_and_edge_at_half_fov() {
        let p = cam(0.0).projection(200, 100);
        assert!((p.focal - 100.0).abs() < 1e-9);
        let (s, z) = p.project(DVec3::new(0.0, 1.6, -10.0)).unwrap();
        assert!((s - DVec2::new(100.0, 50.0)).length() < 1e-9);
        assert_eq!(z, 10.0);
        // 45° to the right at 90° hfov is the right edge of the frame.
        let (s, _) = p.project(DVec3::new(10.0, 1.6, -10.0)).unwrap();
        assert!((s.x - 200.0).abs() < 1e-9);
        // A point 1 m above the eye at 10 m depth: focal * 1 / 10 = 10 px above the centre.
        let (s, _) = p.project(DVec3::new(0.0, 2.6, -10.0)).unwrap();
        assert!((s.y - 40.0).abs() < 1e-9);
        assert!(p.project(DVec3::new(0.0, 1.6, 1.0)).is_none());
    }
}
