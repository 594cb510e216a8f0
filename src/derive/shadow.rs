//! `hull-shadow`: the `hull` shading plus self-shadowing against the visual hull.
//!
//! Input: a hull asset (`super::for_mode`), a view of it, the sprite's pose and the lights.
//! Output: the view pre-shaded — albedo·(ambient + Σ colour·max(0, l·n)·visible) — with its
//! normal and depth layers dropped, so that `SpriteShader` passes it through unchanged.
//! Visibility: the segment from the texel's 3D point (from the hull depth, offset off the
//! surface by 1.5 voxels towards the viewer and half that along the normal) to the light is
//! marched through a voxel grid of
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
/// in cubic cells (taller ones for a support more than `MAX_ASPECT` times as tall as it is
/// wide); a cell is occupied when its centre is inside all K silhouettes.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    radius: f32,
    height: f32,
    /// Cells across (x and z) and up (y), and the cell's width and height.
    g: usize,
    gy: usize,
    cell: f32,
    cell_y: f32,
    /// Per cell (index (y·g + z)·g + x): 0 when occupied, else the Chebyshev distance in
    /// cells to the nearest occupied cell (capped at 255) — the march skips empty space by it.
    dist: Vec<u8>,
}

/// The Chebyshev distance (in cells, capped at 255) of every cell of a g×gy×g grid to the
/// nearest occupied one: two raster passes over the 26-neighbourhood (exact for L∞).
fn chebyshev(occupied: &[bool], g: usize, gy: usize) -> Vec<u8> {
    let mut d: Vec<u8> = occupied.iter().map(|&o| if o { 0 } else { 255 }).collect();
    let idx = |x: usize, y: usize, z: usize| (y * g + z) * g + x;
    let mut pass = |forward: bool| {
        for n in 0..g * g * gy {
            let n = if forward { n } else { g * g * gy - 1 - n };
            let (x, z, y) = (n % g, (n / g) % g, n / (g * g));
            let mut best = d[n];
            for dy in -1i64..=1 {
                for dz in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (qx, qy, qz) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
                        if qx < 0 || qz < 0 || qy < 0 || qx >= g as i64 || qz >= g as i64 || qy >= gy as i64 {
                            continue;
                        }
                        best = best.min(d[idx(qx as usize, qy as usize, qz as usize)].saturating_add(1));
                    }
                }
            }
            d[n] = best;
        }
    };
    pass(true);
    pass(false);
    d
}

/// Cells across the grid for views `width` texels wide: a quarter of the texel resolution,
/// at most 64 (measured on the report: as accurate against the shadow truth as W/2, with
/// fewer false shadows where the hull is too fat, and half the frame time).
pub fn grid_cells(width: usize) -> usize {
    (width / 4).clamp(8, 64)
}

/// Layers of the grid at most, in grid widths: a support taller than this for its width
/// (a pole, or a radius of 1e-30) gets cells taller than wide rather than a grid, and
/// marches, of a size without bound (at 1e-30, a capacity overflow).
pub const MAX_ASPECT: usize = 8;

impl Occupancy {
    /// Carves the grid from the coverage of `asset`'s level-0 views.
    pub fn build(asset: &SpriteAsset) -> Occupancy {
        let base: Vec<&View> = asset.views.iter().map(|c| &c[0]).collect();
        let (radius, height) = (asset.radius, asset.height);
        let (_, rows) = asset.size();
        let g = grid_cells(asset.size().0);
        let cell = 2.0 * radius / g as f32;
        // `height / cell` is at least 0 and may be +∞ (a denormal radius): the cast saturates.
        let cubic = ((height / cell).ceil() as usize).max(1);
        let (gy, cell_y) =
            if cubic <= MAX_ASPECT * g { (cubic, cell) } else { (MAX_ASPECT * g, height / (MAX_ASPECT * g) as f32) };
        let runs: Vec<Vec<Vec<Run>>> = par_map(base.len(), |k| view_runs(base[k], radius));
        let axes: Vec<Vec3> = (0..base.len()).map(|k| super::silhouette::frame(yaw_of(k, base.len())).0).collect();
        let layers = par_map(gy, |l| {
            let y = (l as f32 + 0.5) * cell_y;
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
        let dist = chebyshev(&layers.concat(), g, gy);
        Occupancy { radius, height, g, gy, cell, cell_y, dist }
    }

    /// The cell size, metres (object units).
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// Cells across the grid.
    pub fn cells(&self) -> usize {
        self.g
    }

    /// Whether the cell holding `p` is occupied (outside the grid: no).
    #[inline]
    pub fn at(&self, p: Vec3) -> bool {
        self.free(p) == Some(0)
    }

    /// The Chebyshev distance in cells from the cell holding `p` to the nearest occupied
    /// cell (0: occupied), `None` outside the grid.
    #[inline]
    pub fn free(&self, p: Vec3) -> Option<u8> {
        let fx = (p.x + self.radius) / self.cell;
        let fz = (p.z + self.radius) / self.cell;
        let fy = p.y / self.cell_y;
        if !(fx >= 0.0 && fz >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy, iz) = (fx as usize, fy as usize, fz as usize);
        if ix >= self.g || iz >= self.g || iy >= self.gy {
            return None;
        }
        Some(self.dist[(iy * self.g + iz) * self.g + ix])
    }

    /// Whether the segment from `from` to `to` (object frame) crosses an occupied cell,
    /// sampled at least every ¾ cell within the grid's box; where the nearest occupied cell is
    /// d cells away, the next (d − 1) cells are skipped.
    pub fn blocked(&self, from: Vec3, to: Vec3) -> bool {
        let seg = to - from;
        let mut len = seg.length();
        let longest = seg.abs().max_element();
        if !(len >= 1e-18) && longest > 0.0 {
            // The squares underflowed (a segment under about 1e-19 long, across a support as
            // thin): the length of the segment scaled to 1, scaled back.
            len = (seg / longest).length() * longest;
        }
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
        // The length along the segment that moves it at most one cell on every axis: for
        // cubic cells the cell itself (at least that), for taller ones the shorter of the
        // cell's width across and its height up, as the segment runs.
        let unit = if self.cell_y == self.cell {
            self.cell
        } else {
            let across = self.cell / dir.x.abs().max(dir.z.abs());
            across.min(self.cell_y / dir.y.abs())
        };
        if !(unit > 0.0) {
            // Cells of no width (a radius so small that 2R / g is 0): nothing to march.
            return false;
        }
        let step = 0.75 * unit;
        let mut t = t0;
        while t <= t1 {
            let next = match self.free(from + dir * t) {
                Some(0) => return true,
                Some(d) => t + step.max((d as f32 - 1.0) * unit),
                None => t + step,
            };
            if !(next > t) {
                // A step below t's precision (cells far smaller than the segment): the march
                // would not move.
                return false;
            }
            t = next;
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

/// Offset of a shadow ray's origin towards the viewer (and half of it along the normal), in
/// cells.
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
    // Towards the viewer, in the object frame: the view ray reached the texel through empty
    // space, so this way leaves the hull even where the derived normal is off.
    let toward = rotate_yaw(facing.n, -sy, cy);
    let (w, h) = (view.width, view.height);
    let mut albedo = view.albedo.clone();
    // Visibility is found once per light and block of `stride`² texels (a block is at most
    // a voxel wide), by the first texel of the block that faces the light: 0 unknown,
    // 1 lit, 2 shadowed.
    let stride = (w / occ.cells()).max(1);
    let (bw, bh) = (w.div_ceil(stride), h.div_ceil(stride));
    let mut seen = vec![0u8; bw * bh * lights.len()];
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
            let from = to_object(p) + (toward + n_obj * 0.5) * offset;
            let block = ((c / stride) * bh + r / stride) * lights.len();
            let mut lit = Vec3::ZERO;
            for (li, (l, &lo)) in lights.iter().zip(&object_lights).enumerate() {
                let d = l.vector_at(p).dot(n);
                if d <= 0.0 {
                    continue;
                }
                let v = &mut seen[block + li];
                if *v == 0 {
                    *v = if occ.blocked(from, lo) { 2 } else { 1 };
                }
                if *v == 1 {
                    lit += l.color * d;
                }
            }
            let e = Vec3::splat(ambient) + lit;
            albedo[i] = [a[0] * e.x, a[1] * e.y, a[2] * e.z, a[3]];
        }
    }
    View::from_columns(w, h, albedo)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An asset of 4 opaque views, 8 × 16 texels, on a support of `radius` and `height`.
    fn opaque_asset(radius: f32, height: f32) -> SpriteAsset {
        let view = View::from_rows(8, 16, &[[0.5, 0.5, 0.5, 1.0]; 8 * 16], None, None);
        SpriteAsset {
            dir: "test".into(),
            radius,
            height,
            views: vec![vec![view]; 4],
            map_resolution: 8,
            has_normal: false,
            has_depth: false,
            notes: Vec::new(),
            derived: Default::default(),
        }
    }

    #[test]
    fn a_thin_support_gets_tall_cells_not_a_huge_grid() {
        // A support as wide as it is tall keeps cubic cells.
        let o = Occupancy::build(&opaque_asset(0.6, 2.2));
        assert_eq!((o.g, o.gy, o.cell_y), (8, 15, o.cell));
        // Thin ones (a radius of 1e-30 overflowed the grid's capacity; 1e-6 took minutes):
        // at most MAX_ASPECT grid widths of layers, and marches that end, blocked inside.
        for radius in [1e-6, 1e-30, 1e-45] {
            let o = Occupancy::build(&opaque_asset(radius, 2.0));
            assert_eq!(o.gy, MAX_ASPECT * o.g, "radius {radius}");
            assert_eq!(o.cell_y, 2.0 / (MAX_ASPECT * o.g) as f32);
            let inside = o.blocked(Vec3::new(0.0, 0.1, 0.0), Vec3::new(0.0, 1.9, 0.0));
            assert_eq!(inside, o.cell > 0.0, "radius {radius}: blocked up the axis where cells have width");
            assert!(!o.blocked(Vec3::new(1.0, 0.1, 0.0), Vec3::new(1.0, 1.9, 0.3)), "beside it");
            // Across the support at half height, on a segment of the support's own scale
            // (four radii long): blocked where cells have width, like the march up the axis.
            let r = radius;
            let across = o.blocked(Vec3::new(-2.0 * r, 1.0, 0.0), Vec3::new(2.0 * r, 1.0, 0.1 * r));
            assert_eq!(across, o.cell > 0.0, "radius {radius}: blocked across the support");
            // A metre-long segment through the axis resolves a support of 1e-6 (its cells are
            // wider than the float steps of positions near 1) and is blocked; a narrower one
            // falls between two steps, and the march must still end.
            let long = o.blocked(Vec3::new(-1.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 0.0));
            if radius == 1e-6 {
                assert!(long, "a metre-long segment across a support of 1e-6");
            }
            // Level with the top and beside it, and above it: not blocked.
            assert!(!o.blocked(Vec3::new(-2.0 * r, 1.0, r), Vec3::new(2.0 * r, 1.0, 3.0 * r)), "beside it");
            assert!(!o.blocked(Vec3::new(-1.0, 2.5, 0.0), Vec3::new(1.0, 2.5, 0.0)), "above it");
        }
    }

    fn grid() -> Occupancy {
        // 4×4 cells across, 4 up; one occupied cell in the middle of layer 1.
        let mut occupied = vec![false; 64];
        occupied[(16) + 4 + 1] = true; // iy = 1, iz = 1, ix = 1
        Occupancy { radius: 1.0, height: 2.0, g: 4, gy: 4, cell: 0.5, cell_y: 0.5, dist: chebyshev(&occupied, 4, 4) }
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
        // Distances: the occupied cell 0, its neighbours 1, the far corner 2.
        assert_eq!(o.free(Vec3::new(-0.25, 0.75, -0.25)), Some(0));
        assert_eq!(o.free(Vec3::new(0.25, 1.25, 0.25)), Some(1));
        assert_eq!(o.free(Vec3::new(0.75, 1.75, 0.75)), Some(2));
        assert_eq!(o.free(Vec3::new(0.75, 5.0, 0.75)), None);
    }

    #[test]
    fn skipping_finds_what_stepping_finds() {
        // A random-ish grid: the skipping march agrees with a plain march every ¼ cell.
        let (g, gy) = (12, 10);
        let occupied: Vec<bool> = (0..g * g * gy).map(|i| (i * 7919 + 13) % 97 < 4).collect();
        let o = Occupancy {
            radius: 1.0,
            height: 10.0 / 6.0,
            g,
            gy,
            cell: 2.0 / 12.0,
            cell_y: 2.0 / 12.0,
            dist: chebyshev(&occupied, g, gy),
        };
        let mut rng = crate::scene::SplitMix64(5);
        let mut p =
            || Vec3::new(rng.unit() as f32 * 2.0 - 1.0, rng.unit() as f32 * 1.66, rng.unit() as f32 * 2.0 - 1.0);
        // The same march without skipping (¾-cell steps from the segment's start).
        let stepped = |a: Vec3, b: Vec3| {
            let (len, step) = ((b - a).length(), 0.75 * o.cell);
            (0..).map(|i| i as f32 * step).take_while(|&t| t <= len).any(|t| o.at(a + (b - a) * (t / len)))
        };
        let (mut hits, mut missed, mut missed_stepping) = (0, 0, 0);
        for _ in 0..400 {
            let (a, b) = (p(), p());
            let plain = (0..=400).any(|i| o.at(a + (b - a) * (i as f32 / 400.0)));
            let skipping = o.blocked(a, b);
            assert!(plain || !skipping, "{a} {b}");
            hits += plain as usize;
            missed += (plain && !skipping) as usize;
            missed_stepping += (plain && !stepped(a, b)) as usize;
        }
        // Steps of ¾ cell cut corners of isolated cells; skipping adds (almost) no misses.
        assert!(hits > 30 && missed <= missed_stepping + hits / 20, "{missed} vs {missed_stepping} of {hits}");
    }
}
