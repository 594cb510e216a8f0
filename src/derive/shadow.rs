//! `hull-shadow`: the `hull` shading plus self-shadowing against the visual hull.
//!
//! Input: a hull asset (`super::for_mode`), a view of it, the sprite's pose and the lights.
//! Output: the view pre-shaded — albedo·(ambient + Σ colour·max(0, l·n)·visible) — with its
//! normal and depth layers dropped, so that `SpriteShader` passes it through unchanged.
//! Visibility: the segment from the texel's 3D point (from the hull depth, offset off the
//! surface by 1.5 voxels along the normal) to the light is marched through a voxel grid of
//! the hull, built once per asset from the K silhouettes; any occupied voxel shadows.
//!
//! The frame reaches this through `prepare_view`, called where it picks each sprite's view;
//! the shading is the same per texel as `normalmap`'s (`crate::shade::NormalMapShader`).

use super::{par_map, view_runs, yaw_of, Run};
use crate::asset::{SpriteAsset, View};
use crate::shade::basic::rotate_yaw;
use crate::shade::{Facing, Mode, ShadeLight};
use glam::Vec3;
use std::borrow::Cow;

/// A voxel grid of the visual hull in the object frame: the box [−R, R] × [0, H] × [−R, R]
/// in cubic cells; a cell is occupied when its centre is inside all K silhouettes.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    radius: f32,
    height: f32,
    /// Cells across (x and z) and up (y), and the cell size.
    g: usize,
    gy: usize,
    cell: f32,
    occupied: Vec<bool>,
}

/// Cells across the grid for views `width` texels wide: half the texel resolution, at most 96.
pub fn grid_cells(width: usize) -> usize {
    (width / 2).clamp(8, 96)
}

impl Occupancy {
    /// Carves the grid from the coverage of `asset`'s level-0 views.
    pub fn build(asset: &SpriteAsset) -> Occupancy {
        let base: Vec<&View> = asset.views.iter().map(|c| &c[0]).collect();
        let (radius, height) = (asset.radius, asset.height);
        let (_, rows) = asset.size();
        let g = grid_cells(asset.size().0);
        let cell = 2.0 * radius / g as f32;
        let gy = ((height / cell).ceil() as usize).max(1);
        let runs: Vec<Vec<Vec<Run>>> = par_map(base.len(), |k| view_runs(base[k], radius));
        let axes: Vec<Vec3> = (0..base.len()).map(|k| super::silhouette::frame(yaw_of(k, base.len())).0).collect();
        let layers = par_map(gy, |l| {
            let y = (l as f32 + 0.5) * cell;
            let row = ((y / height * rows as f32) as usize).min(rows - 1);
            let mut layer = vec![false; g * g];
            for iz in 0..g {
                let z = -radius + (iz as f32 + 0.5) * cell;
                for ix in 0..g {
                    let x = -radius + (ix as f32 + 0.5) * cell;
                    layer[iz * g + ix] = axes.iter().zip(&runs).all(|(r, rr)| {
                        let s = x * r.x + z * r.z;
                        rr[row].iter().any(|u| u.lo <= s && s <= u.hi)
                    });
                }
            }
            layer
        });
        Occupancy { radius, height, g, gy, cell, occupied: layers.concat() }
    }

    /// The cell size, metres (object units).
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// Whether the cell holding `p` is occupied (outside the grid: no).
    #[inline]
    pub fn at(&self, p: Vec3) -> bool {
        let fx = (p.x + self.radius) / self.cell;
        let fz = (p.z + self.radius) / self.cell;
        let fy = p.y / self.cell;
        if !(fx >= 0.0 && fz >= 0.0 && fy >= 0.0) {
            return false;
        }
        let (ix, iy, iz) = (fx as usize, fy as usize, fz as usize);
        if ix >= self.g || iz >= self.g || iy >= self.gy {
            return false;
        }
        self.occupied[(iy * self.g + iz) * self.g + ix]
    }

    /// Whether the segment from `from` to `to` (object frame) crosses an occupied cell,
    /// sampled every half cell within the grid's box.
    pub fn blocked(&self, from: Vec3, to: Vec3) -> bool {
        let seg = to - from;
        let len = seg.length();
        if !(len > 0.0) || !len.is_finite() {
            return false;
        }
        let dir = seg / len;
        // Clip to the box by slabs.
        let lo = Vec3::new(-self.radius, 0.0, -self.radius);
        let hi = Vec3::new(self.radius, self.height, self.radius);
        let (mut t0, mut t1) = (0.0f32, len);
        for a in 0..3 {
            let (o, d) = (from[a], dir[a]);
            if d.abs() < 1e-12 {
                if o < lo[a] || o > hi[a] {
                    return false;
                }
                continue;
            }
            let (ta, tb) = ((lo[a] - o) / d, (hi[a] - o) / d);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        let step = 0.5 * self.cell;
        let mut t = t0;
        while t <= t1 {
            if self.at(from + dir * t) {
                return true;
            }
            t += step;
        }
        false
    }
}

/// Where a sprite stands, for shading one of its views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Yaw of the billboard's facing n = d(yaw) in the frame of the lights.
    pub facing_yaw: f32,
    /// The object's own yaw (its views' normals are in the object frame).
    pub yaw: f32,
    pub scale: f32,
}

impl Pose {
    /// The pose of `spritewalk shade`: at the origin, object frame, seen from `yaw`.
    pub fn object(yaw: f32) -> Pose {
        Pose { facing_yaw: yaw, yaw: 0.0, scale: 1.0 }
    }
}

/// The view the frame (and `spritewalk shade`) shades for `mode`: `view` itself, except for
/// `hull-shadow`, where it is the view pre-shaded with shadows (`preshade`). `asset` is the
/// asset `view` came from (`SpriteAsset::for_mode`); `lights` are relative to the sprite's
/// base centre, as `ShaderInputs::lights`.
pub fn prepare_view<'a>(
    asset: &SpriteAsset,
    view: Cow<'a, View>,
    mode: Mode,
    pose: &Pose,
    lights: &[ShadeLight],
    ambient: f32,
) -> Cow<'a, View> {
    if mode != Mode::HullShadow || view.normal.is_none() || view.depth.is_none() {
        return view;
    }
    Cow::Owned(preshade(asset, &view, pose, lights, ambient))
}

/// Offset of a shadow ray's origin along the normal, in cells.
pub const SHADOW_OFFSET: f32 = 1.5;

/// `view` (with normal and depth layers) shaded as `normalmap` shades it, each light tested
/// against the hull's voxel grid; the result has no normal or depth layer.
pub fn preshade(asset: &SpriteAsset, view: &View, pose: &Pose, lights: &[ShadeLight], ambient: f32) -> View {
    let (Some(normals), Some(depths)) = (&view.normal, &view.depth) else { return view.clone() };
    let occ = super::occupancy(asset);
    let offset = SHADOW_OFFSET * occ.cell();
    let facing = Facing::from_yaw(pose.facing_yaw);
    let scale = pose.scale;
    let (radius, height) = (asset.radius * scale, asset.height * scale);
    let (sy, cy) = pose.yaw.sin_cos();
    let to_object = |v: Vec3| rotate_yaw(v, -sy, cy) / scale;
    let object_lights: Vec<Vec3> = lights.iter().map(|l| to_object(l.position)).collect();
    let (w, h) = (view.width, view.height);
    let mut albedo = view.albedo.clone();
    for c in 0..w {
        let Some(span) = view.spans[c] else { continue };
        let base = facing.t * (((c as f32 + 0.5) / w as f32) * 2.0 * radius - radius);
        for r in span.y1 as usize..=span.y2 as usize {
            let i = view.idx(c, r);
            let a = albedo[i];
            if a[3] <= 0.0 {
                continue;
            }
            let n_obj = Vec3::from_array(normals[i]);
            let n = rotate_yaw(n_obj, sy, cy);
            let p = base + Vec3::Y * ((r as f32 + 0.5) / h as f32 * height) - facing.n * (depths[i] * scale);
            let from = to_object(p) + n_obj * offset;
            let mut lit = Vec3::ZERO;
            for (l, &lo) in lights.iter().zip(&object_lights) {
                let d = l.vector_at(p).dot(n);
                if d > 0.0 && !occ.blocked(from, lo) {
                    lit += l.color * d;
                }
            }
            let e = Vec3::splat(ambient) + lit;
            albedo[i] = [a[0] * e.x, a[1] * e.y, a[2] * e.z, a[3]];
        }
    }
    View { width: w, height: h, albedo, normal: None, depth: None, spans: view.spans.clone() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Occupancy {
        // 4×4 cells across, 4 up; one occupied cell in the middle of layer 1.
        let mut occupied = vec![false; 64];
        occupied[(16) + 4 + 1] = true; // iy = 1, iz = 1, ix = 1
        Occupancy { radius: 1.0, height: 2.0, g: 4, gy: 4, cell: 0.5, occupied }
    }

    #[test]
    fn cells_and_segments() {
        let o = grid();
        // Cell (1, 1, 1) spans x ∈ [−0.5, 0), y ∈ [0.5, 1), z ∈ [−0.5, 0).
        assert!(o.at(Vec3::new(-0.25, 0.75, -0.25)));
        assert!(!o.at(Vec3::new(0.25, 0.75, -0.25)));
        assert!(!o.at(Vec3::new(-5.0, 0.75, -0.25)));
        // A segment through it is blocked, one beside it is not, and one that starts and
        // ends outside the box but crosses it is blocked.
        assert!(o.blocked(Vec3::new(-0.25, 0.75, 0.9), Vec3::new(-0.25, 0.75, -0.9)));
        assert!(!o.blocked(Vec3::new(0.25, 0.75, 0.9), Vec3::new(0.25, 0.75, -0.9)));
        assert!(o.blocked(Vec3::new(-0.25, 0.75, 5.0), Vec3::new(-0.25, 0.75, -5.0)));
        assert!(!o.blocked(Vec3::ZERO, Vec3::ZERO));
    }
}
