//! Cull stage: which sprites a frame can show, where, and in which order.
//!
//! Input: the projection and a sprite's base position, scale and support size. Output: its
//! `Billboard` — the plane turned to face the camera about the vertical axis (the paper's
//! operator R), its screen column range after near-plane clipping, and its depth — or `None`
//! when it cannot reach the frame. All geometry is relative to the eye, in f64.

use crate::camera::{Projection, NEAR};
use glam::DVec2;

/// A sprite's billboard for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Billboard {
    /// Eye minus base centre, horizontal (x, z).
    pub eye_rel: DVec2,
    /// Unit plane normal towards the eye (x, z): d(φ_w).
    pub n: DVec2,
    /// Unit in-plane right axis (x, z): r(φ_w).
    pub t: DVec2,
    /// Viewing yaw φ_w in the world: n = (sin φ_w, cos φ_w).
    pub yaw: f64,
    /// Scaled support radius and height.
    pub radius: f64,
    pub height: f64,
    /// Depth of the base centre along the view axis (the sort key).
    pub depth: f64,
    /// Screen columns [x0, x1) the billboard may cover.
    pub cols: (u32, u32),
    /// Per-column ray coefficients for `hit`, of the projection the billboard was made for
    /// (`hit` must be given that one).
    rays: Rays,
}

/// The billboard's column rays as affine functions of x = col + ½ − cx, set up once a frame.
/// The plane's 1/z is affine in screen x, and so is u/z: a column's hit then takes one
/// division where the ray-plane form took seven in a dependent chain.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Rays {
    /// Eye to plane along n, metres: the ray meets the plane at z = dist / w.
    dist: f64,
    /// w(x) = w0 + w1·x = −d·n for the ray d = forward + right·x/focal.
    w0: f64,
    w1: f64,
    /// g(x) = g0 + g1·x = a·w, where a is the hit's offset along t from the base centre.
    g0: f64,
    g1: f64,
    /// focal / dist, so that focal / z = w · focal / dist.
    focal_per_dist: f64,
    /// 1 / 2R: u = a / 2R + ½.
    inv_width: f64,
}

impl Rays {
    fn new(proj: &Projection, eye_rel: DVec2, n: DVec2, t: DVec2, radius: f64) -> Rays {
        let dist = eye_rel.dot(n);
        let (w0, w1) = (-proj.forward.dot(n), -proj.right.dot(n) / proj.focal);
        let (et, ft, rt) = (eye_rel.dot(t), proj.forward.dot(t), proj.right.dot(t) / proj.focal);
        // a = et + z·(d·t) with z = dist / w, so a·w = et·w + dist·(ft + rt·x).
        let (g0, g1) = (et * w0 + dist * ft, et * w1 + dist * rt);
        Rays { dist, w0, w1, g0, g1, focal_per_dist: proj.focal / dist, inv_width: 0.5 / radius }
    }
}

/// Where one screen column's ray meets the billboard.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColumnHit {
    /// Horizontal image coordinate, 0..1 left to right.
    pub u: f64,
    /// Depth along the view axis.
    pub z: f64,
    /// Screen y of the billboard's bottom (height 0) and top (height H) in this column.
    pub y_bottom: f64,
    pub y_top: f64,
}

impl Billboard {
    /// Sets up the billboard of a sprite at `base` (x, z) or returns `None` if culled.
    pub fn new(proj: &Projection, base: DVec2, radius: f64, height: f64, cull: bool) -> Option<Billboard> {
        let eye = DVec2::new(proj.eye.x, proj.eye.z);
        let eye_rel = eye - base;
        let dist = eye_rel.length();
        // On the axis the facing is undefined: face the camera's view instead (stable).
        let n = if dist > 1e-9 && dist.is_finite() { eye_rel / dist } else { -proj.forward };
        let t = DVec2::new(n.y, -n.x);
        let depth = (-eye_rel).dot(proj.forward);
        let rays = Rays::default();
        let mut bb = Billboard { eye_rel, n, t, yaw: 0.0, radius, height, depth, cols: (0, proj.width), rays };
        if cull {
            bb.cols = bb.column_range(proj)?;
            if !bb.vertically_visible(proj) {
                return None;
            }
        }
        // What only a drawn billboard needs, after the cull, which does not use it: most of
        // a large scene's sprites are culled (forest: two in three).
        bb.yaw = n.x.atan2(n.y);
        bb.rays = Rays::new(proj, eye_rel, n, t, radius);
        Some(bb)
    }

    /// Screen columns of the segment base ± R·t after clipping it to the near plane.
    fn column_range(&self, proj: &Projection) -> Option<(u32, u32)> {
        let cam = |a: f64| {
            let p = -self.eye_rel + self.t * a;
            DVec2::new(p.dot(proj.right), p.dot(proj.forward))
        };
        let (mut p0, mut p1) = (cam(-self.radius), cam(self.radius));
        if p0.y < NEAR && p1.y < NEAR {
            return None;
        }
        if p0.y < NEAR {
            p0 = p0 + (p1 - p0) * ((NEAR - p0.y) / (p1.y - p0.y));
        } else if p1.y < NEAR {
            p1 = p1 + (p0 - p1) * ((NEAR - p1.y) / (p0.y - p1.y));
        }
        let sx = |p: DVec2| proj.cx + proj.focal * p.x / p.y.max(NEAR);
        let (a, b) = (sx(p0), sx(p1));
        let (lo, hi) = (a.min(b).floor().max(0.0), a.max(b).ceil().min(proj.width as f64));
        (lo < hi).then_some((lo as u32, hi as u32))
    }

    /// Whether the billboard's vertical extent meets the frame.
    fn vertically_visible(&self, proj: &Projection) -> bool {
        let (top, bottom) = self.screen_rows(proj);
        bottom >= 0.0 && top <= proj.height as f64
    }

    /// Screen y range (top, bottom) that the billboard may cover: its top and bottom edges at
    /// its nearest and farthest depths, depth ∓ R. An edge's y = cy + f·c/z is monotone in the
    /// depth z, so its extremes are at the ends of the range; every column's hit lies inside.
    pub fn screen_rows(&self, proj: &Projection) -> (f64, f64) {
        let (mut top, mut bottom) = (f64::INFINITY, f64::NEG_INFINITY);
        for z in [(self.depth - self.radius).max(NEAR), (self.depth + self.radius).max(NEAR)] {
            let f = proj.focal / z;
            for y in [proj.cy + f * proj.eye.y, proj.cy - f * (self.height - proj.eye.y)] {
                (top, bottom) = (top.min(y), bottom.max(y));
            }
        }
        (top, bottom)
    }

    /// The ray through the centre of column `col` against the billboard plane.
    #[inline]
    pub fn hit(&self, proj: &Projection, col: u32) -> Option<ColumnHit> {
        let k = &self.rays;
        let x = col as f64 + 0.5 - proj.cx;
        let w = k.w0 + k.w1 * x;
        if !(w > 0.0 && k.dist > 0.0) {
            return None;
        }
        let iw = 1.0 / w;
        let z = k.dist * iw;
        if !(z >= NEAR && z.is_finite()) {
            return None;
        }
        let u = (k.g0 + k.g1 * x) * iw * k.inv_width + 0.5;
        if !(0.0..1.0).contains(&u) {
            return None;
        }
        let f = k.focal_per_dist * w;
        Some(ColumnHit { u, z, y_bottom: proj.cy + f * proj.eye.y, y_top: proj.cy - f * (self.height - proj.eye.y) })
    }

    /// Height on screen at the base centre's depth, pixels (picks the mip level).
    pub fn screen_height(&self, proj: &Projection) -> f64 {
        proj.focal * self.height / self.depth.max(NEAR)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;

    fn proj() -> Projection {
        Camera { position: DVec2::ZERO, eye_height: 1.0, yaw: 0.0, hfov: 90f64.to_radians(), pitch: 0.0 }
            .projection(200, 100)
    }

    #[test]
    fn centred_billboard_columns_and_heights() {
        // Sprite 10 m ahead, R = 1, H = 2: columns 100 ± 100·1/10 = [90, 110); the bottom
        // (1 m below the eye) at 50 + 100·1/10 = 60, the top at 50 − 100·1/10 = 40.
        let p = proj();
        let b = Billboard::new(&p, DVec2::new(0.0, -10.0), 1.0, 2.0, true).unwrap();
        assert_eq!(b.cols, (90, 110));
        let h = b.hit(&p, 100).unwrap();
        assert!((h.u - 0.5 - 0.5 / 20.0).abs() < 1e-9);
        assert!((h.y_bottom - 60.0).abs() < 1e-9 && (h.y_top - 40.0).abs() < 1e-9);
    }

    /// The ray through column `col` against the billboard plane, solved directly (the form
    /// `hit` had before its affine set-up): z = (eye − base)·n / −(d·n), the offset along t,
    /// and the edges' screen rows at that depth.
    fn hit_by_ray(b: &Billboard, proj: &Projection, col: u32) -> Option<ColumnHit> {
        let d = proj.column_dir(col);
        let (dn, dist) = (d.dot(b.n), b.eye_rel.dot(b.n));
        if dn >= 0.0 || dist <= 0.0 {
            return None;
        }
        let z = dist / -dn;
        let u = ((b.eye_rel.dot(b.t) + z * d.dot(b.t)) / b.radius + 1.0) / 2.0;
        if !(z >= NEAR && z.is_finite() && (0.0..1.0).contains(&u)) {
            return None;
        }
        let f = proj.focal / z;
        Some(ColumnHit { u, z, y_bottom: proj.cy + f * proj.eye.y, y_top: proj.cy - f * (b.height - proj.eye.y) })
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]
        #[test]
        fn affine_rays_hit_where_the_ray_meets_the_plane(
            x in -30.0f64..30.0, z in -60.0f64..0.5, yaw_deg in -30.0f64..30.0,
            radius in 0.05f64..3.0, height in 0.1f64..6.0, hfov in 30.0f64..120.0,
        ) {
            let cam = Camera { position: DVec2::ZERO, eye_height: 1.6, yaw: yaw_deg.to_radians(), hfov: hfov.to_radians(), pitch: 0.1 };
            let p = cam.projection(160, 90);
            let Some(b) = Billboard::new(&p, DVec2::new(x, z), radius, height, true) else { return Ok(()) };
            let mut hits = 0;
            for col in b.cols.0..b.cols.1 {
                let (got, want) = (b.hit(&p, col), hit_by_ray(&b, &p, col));
                hits += got.is_some() as usize;
                match (got, want) {
                    (Some(g), Some(w)) => {
                        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
                        let same = close(g.u, w.u) && close(g.z, w.z) && close(g.y_top, w.y_top) && close(g.y_bottom, w.y_bottom);
                        proptest::prop_assert!(same, "col {}: {:?} vs {:?}", col, g, w);
                    }
                    (None, None) => {}
                    // Rounding may differ only at the support's edges or at the near plane.
                    (g, w) => {
                        let h = g.or(w).unwrap();
                        let edge = h.u < 1e-9 || h.u > 1.0 - 1e-9 || (h.z - NEAR).abs() < 1e-9;
                        proptest::prop_assert!(edge, "col {}: {:?} vs {:?}", col, g, w);
                    }
                }
            }
            // A billboard wider than a column is hit in some column (the check is not vacuous).
            proptest::prop_assert!(hits > 0 || b.cols.1 - b.cols.0 <= 2, "{:?}: no column hits", b);
        }
    }

    #[test]
    fn behind_the_camera_is_culled() {
        assert!(Billboard::new(&proj(), DVec2::new(0.0, 10.0), 1.0, 2.0, true).is_none());
        assert!(Billboard::new(&proj(), DVec2::new(100.0, -1.0), 1.0, 2.0, true).is_none());
    }

    #[test]
    fn off_centre_edges_differ_in_height() {
        // The billboard faces the eye, so its edges are at different depths: n = (−0.6, 0.8),
        // t = (0.8, 0.6); the left edge (5.2, −8.6) is 8.6 m deep, the right (6.8, −7.4) 7.4 m.
        // A vertical edge at depth z is f·H/z pixels tall: 100·2/8.6 and 100·2/7.4.
        let p = proj();
        let b = Billboard::new(&p, DVec2::new(6.0, -8.0), 1.0, 2.0, true).unwrap();
        let l = b.hit(&p, b.cols.0).unwrap();
        let r = b.hit(&p, b.cols.1 - 1).unwrap();
        // Edge columns sample near (not at) the edges: within a column's depth change.
        assert!(((l.y_bottom - l.y_top) - 200.0 / 8.6).abs() < 0.3, "{l:?}");
        assert!(((r.y_bottom - r.y_top) - 200.0 / 7.4).abs() < 0.3, "{r:?}");
        // Screen x of the edges: 100 + 100·5.2/8.6 = 160.47 and 100 + 100·6.8/7.4 = 191.89.
        assert_eq!(b.cols, (160, 192));
    }
}
