//! Shape from the RGBA reference views alone (SPEC §4, last bullet; issue 5).
//!
//! Input: a sprite asset — only the coverage (alpha) of its K reference views is used, as a
//! photographed sprite would give it. Output: a *derived* asset with the same albedo whose
//! views carry normal and depth layers recovered from the silhouettes, which the per-texel
//! shader of `normalmap` then lights. Two derivations:
//!
//! - `silhouette` ([`silhouette`]): each view on its own; each row's opaque run is taken as a
//!   circle (a local surface of revolution), its change with height tilts the normal.
//! - `hull` ([`hull`]): the visual hull that all K silhouettes carve together (Matusik et al.
//!   2000): for each texel the first point along its view ray inside every silhouette is the
//!   surface; normals come from the silhouette edges that bound the hull there, blended
//!   smoothly across the hull's facets.
//!
//! `hull-shadow` adds self-shadowing against a voxel grid of the same hull ([`shadow`]).
//! Derived assets are built on first use and cached in the source asset
//! (`SpriteAsset::derived`); derivation is deterministic and independent of the thread count.

pub mod hull;
pub mod shadow;
pub mod silhouette;

use crate::asset::{mip_chain, SpriteAsset, View};
use crate::shade::Mode;
use std::sync::OnceLock;

pub use shadow::{prepare_view, Occupancy, Pose};

/// What a derived asset was derived as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DeriveKind {
    /// Per view, each row's opaque run as a circle.
    Silhouette,
    /// The visual hull of all K silhouettes.
    Hull,
}

impl DeriveKind {
    /// The derivation whose layers `mode` shades, if any.
    pub fn of_mode(mode: Mode) -> Option<DeriveKind> {
        match mode {
            Mode::Silhouette => Some(DeriveKind::Silhouette),
            Mode::Hull | Mode::HullShadow => Some(DeriveKind::Hull),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DeriveKind::Silhouette => "silhouette",
            DeriveKind::Hull => "hull",
        }
    }
}

/// The per-asset cache of derived assets (the one field `SpriteAsset::derived`).
#[derive(Default)]
pub struct DerivedCache {
    /// Set on a derived asset: what it was derived as (its own cache stays empty).
    pub kind: Option<DeriveKind>,
    silhouette: OnceLock<Box<SpriteAsset>>,
    hull: OnceLock<Box<SpriteAsset>>,
    /// On a hull asset: the voxel grid of the hull, for `hull-shadow`.
    occupancy: OnceLock<Occupancy>,
}

impl std::fmt::Debug for DerivedCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DerivedCache")
            .field("kind", &self.kind)
            .field("silhouette", &self.silhouette.get().is_some())
            .field("hull", &self.hull.get().is_some())
            .field("occupancy", &self.occupancy.get().is_some())
            .finish()
    }
}

/// The asset whose layers `mode` shades: `asset` itself for the paper's modes and
/// `normalmap`, the derived asset (built on first use, then cached) for the image-only modes.
/// A derived asset is its own answer for every mode.
pub fn for_mode(asset: &SpriteAsset, mode: Mode) -> &SpriteAsset {
    if asset.derived.kind.is_some() {
        return asset;
    }
    match DeriveKind::of_mode(mode) {
        None => asset,
        Some(kind) => {
            let slot = match kind {
                DeriveKind::Silhouette => &asset.derived.silhouette,
                DeriveKind::Hull => &asset.derived.hull,
            };
            slot.get_or_init(|| Box::new(derive(asset, kind)))
        }
    }
}

/// The hull's voxel grid of a hull asset (built on first use, then cached in it).
pub fn occupancy(hull_asset: &SpriteAsset) -> &Occupancy {
    hull_asset.derived.occupancy.get_or_init(|| Occupancy::build(hull_asset))
}

/// Derives normal and depth layers from the coverage of `asset`'s level-0 views. The result
/// has the same albedo, spans, support and map resolution, and a mip chain of its own.
pub fn derive(asset: &SpriteAsset, kind: DeriveKind) -> SpriteAsset {
    let base: Vec<&View> = asset.views.iter().map(|chain| &chain[0]).collect();
    let (r, h) = (asset.radius, asset.height);
    let layers: Vec<(Vec<[f32; 3]>, Vec<f32>)> = match kind {
        DeriveKind::Silhouette => par_map(base.len(), |k| {
            let runs = view_runs(base[k], r);
            silhouette::derive_view(base[k], &runs, yaw_of(k, base.len()), r)
        }),
        DeriveKind::Hull => hull::derive(&base, r, h),
    };
    let texel = 2.0 * r / asset.size().0 as f32;
    let views = base
        .iter()
        .zip(layers)
        .map(|(v, (mut normal, depth))| {
            smooth_columns(v, &mut normal, &depth, texel);
            mip_chain(View {
                width: v.width,
                height: v.height,
                albedo: v.albedo.clone(),
                normal: Some(normal),
                depth: Some(depth),
                spans: v.spans.clone(),
                solid: v.solid.clone(),
                packed: v.packed.clone(),
                coverage: v.coverage.clone(),
            })
        })
        .collect();
    SpriteAsset {
        dir: asset.dir.clone(),
        radius: r,
        height: h,
        views,
        map_resolution: asset.map_resolution,
        has_normal: true,
        has_depth: true,
        notes: Vec::new(),
        derived: DerivedCache { kind: Some(kind), ..Default::default() },
    }
}

/// Yaw φ_k = 2πk/K of reference view k.
pub fn yaw_of(k: usize, views: usize) -> f32 {
    (std::f64::consts::TAU * k as f64 / views as f64) as f32
}

/// `f(0..n)` on scoped OS threads (as many as the machine has cores), results in order.
///
/// Not rayon: derivation runs inside a `OnceLock` initialiser that the frame may reach from
/// rayon workers, and a rayon join there could steal a task that waits on the same lock.
pub fn par_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(n).max(1);
    if threads == 1 {
        return (0..n).map(f).collect();
    }
    let f = &f;
    let parts: Vec<Vec<(usize, T)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| s.spawn(move || (t..n).step_by(threads).map(|i| (i, f(i))).collect::<Vec<_>>()))
            .collect();
        handles.into_iter().map(|h| h.join().expect("a derivation thread panicked")).collect()
    });
    let mut out: Vec<Option<T>> = (0..n).map(|_| None).collect();
    for (i, v) in parts.into_iter().flatten() {
        out[i] = Some(v);
    }
    out.into_iter().map(|v| v.expect("every index computed")).collect()
}

/// One opaque run of an image row, from coverage: texels `c0..=c1` have alpha > 0; `lo`, `hi`
/// are its edges estimated from the total coverage (metres along the view's right axis), and
/// `slo`, `shi` the edges' slopes with height (metres per metre), from the overlapping runs
/// of the rows above and below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub c0: usize,
    pub c1: usize,
    pub lo: f32,
    pub hi: f32,
    pub slo: f32,
    pub shi: f32,
}

impl Run {
    /// Centre and half-width, metres.
    pub fn centre(&self) -> f32 {
        0.5 * (self.lo + self.hi)
    }

    pub fn half(&self) -> f32 {
        0.5 * (self.hi - self.lo)
    }
}

/// Largest edge slope kept (about 76° from vertical): the first and last rows of a part have
/// no neighbour to difference with, and pixel steps must not turn a normal straight up.
pub const MAX_SLOPE: f32 = 4.0;

/// The runs of every row of `view` (row 0 at the bottom), with edge slopes. `radius` is the
/// support radius R: texel c spans [c, c + 1]·2R/W − R.
pub fn view_runs(view: &View, radius: f32) -> Vec<Vec<Run>> {
    let (w, h) = (view.width, view.height);
    let px = 2.0 * radius / w as f32;
    let mut rows: Vec<Vec<Run>> = (0..h)
        .map(|r| {
            let mut runs = Vec::new();
            let mut c = 0;
            while c < w {
                if view.albedo[view.idx(c, r)][3] <= 0.0 {
                    c += 1;
                    continue;
                }
                let c0 = c;
                while c < w && view.albedo[view.idx(c, r)][3] > 0.0 {
                    c += 1;
                }
                let c1 = c - 1;
                // Sub-texel ends: an end texel covers the fraction of it that its coverage
                // is of its inner neighbour's. Relative, because a row that crosses the top
                // or bottom of a part is partly covered all along, which says where the part
                // ends in height, not that it is narrower.
                let a = |c: usize| view.albedo[view.idx(c, r)][3];
                let (lo, hi) = if c0 == c1 {
                    (c0 as f32 + 0.5 - 0.5 * a(c0), c0 as f32 + 0.5 + 0.5 * a(c0))
                } else {
                    let fl = (a(c0) / a(c0 + 1)).min(1.0);
                    let fr = (a(c1) / a(c1 - 1)).min(1.0);
                    (c0 as f32 + 1.0 - fl, c1 as f32 + fr)
                };
                runs.push(Run { c0, c1, lo: lo * px - radius, hi: hi * px - radius, slo: 0.0, shi: 0.0 });
            }
            runs
        })
        .collect();
    // Edge slopes from both neighbouring rows (`edge_slope`): the central difference where the
    // edge runs smoothly, the gentler side at a step (a plinth under a shaft: the step is a
    // horizontal face the views see edge-on, so the rows beside it keep the vertical faces'
    // normals; or a run that splits from another). A part's first/last row closes towards
    // its centre.
    let edges: Vec<Vec<(f32, f32)>> = rows.iter().map(|rr| rr.iter().map(|u| (u.lo, u.hi)).collect()).collect();
    for r in 0..h {
        for i in 0..rows[r].len() {
            let run = rows[r][i];
            let neighbour = |rr: Option<usize>| -> (f32, f32) {
                match rr {
                    // The image border: the part goes on beyond it.
                    None => (run.lo, run.hi),
                    Some(rr) => match best_overlap(&rows[rr], &edges[rr], run.lo, run.hi) {
                        Some(j) => edges[rr][j],
                        None => (run.centre(), run.centre()),
                    },
                }
            };
            let up = neighbour((r + 1 < h).then_some(r + 1));
            let down = neighbour(r.checked_sub(1));
            let dy = px; // square pixels: a row is as tall as a column is wide
            let run = &mut rows[r][i];
            run.slo = edge_slope((run.lo - down.0) / dy, (up.0 - run.lo) / dy).clamp(-MAX_SLOPE, MAX_SLOPE);
            run.shi = edge_slope((run.hi - down.1) / dy, (up.1 - run.hi) / dy).clamp(-MAX_SLOPE, MAX_SLOPE);
        }
    }
    rows
}

/// The slope of an edge from its one-sided differences to the rows below and above (in
/// pixels per row): their mean, unless they differ by more than a pixel and more than the
/// smaller one — a step, not a slope — where the smaller one is kept.
pub fn edge_slope(down: f32, up: f32) -> f32 {
    let small = if down.abs() <= up.abs() { down } else { up };
    if (up - down).abs() > small.abs().max(1.0) {
        small
    } else {
        0.5 * (down + up)
    }
}

/// Smooths a derived normal layer along each column with weights 1 4 6 4 1, over covered
/// texels (alpha ≥ ½) whose depth is within 3 texels of the centre's per row of distance:
/// per-row estimates carry the coverage's quantisation, which shows as horizontal bands.
pub fn smooth_columns(view: &View, normal: &mut [[f32; 3]], depth: &[f32], texel: f32) {
    const W: [f32; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
    let h = view.height;
    let mut col: Vec<[f32; 3]> = vec![[0.0; 3]; h];
    for c in 0..view.width {
        let base = c * h;
        col.copy_from_slice(&normal[base..base + h]);
        for r in 0..h {
            let i = base + r;
            if view.albedo[i][3] < 0.5 {
                continue;
            }
            let mut sum = glam::Vec3::ZERO;
            for (k, w) in W.iter().enumerate() {
                let rr = r as isize + k as isize - 2;
                if rr < 0 || rr >= h as isize {
                    continue;
                }
                let j = base + rr as usize;
                let dist = (rr - r as isize).unsigned_abs() as f32;
                if view.albedo[j][3] >= 0.5 && (depth[j] - depth[i]).abs() <= 3.0 * texel * dist {
                    sum += glam::Vec3::from_array(col[rr as usize]) * *w;
                }
            }
            if let Some(n) = sum.try_normalize() {
                normal[i] = n.to_array();
            }
        }
    }
}

/// Index of the run of a row overlapping [lo, hi] the most, if any overlaps.
fn best_overlap(runs: &[Run], edges: &[(f32, f32)], lo: f32, hi: f32) -> Option<usize> {
    let mut best = None;
    let mut best_len = 0.0f32;
    for (j, &(a, b)) in edges.iter().enumerate().take(runs.len()) {
        let len = b.min(hi) - a.max(lo);
        if len > best_len {
            best_len = len;
            best = Some(j);
        }
    }
    best
}

/// The run of `runs` that holds texel column `c`.
pub fn run_of(runs: &[Run], c: usize) -> Option<&Run> {
    runs.iter().find(|u| u.c0 <= c && c <= u.c1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc_view(w: usize, h: usize) -> View {
        // A disc of radius 0.3 centred at height 0.5 in a 1 m × 1 m view (R = 0.5).
        let mut rows = vec![[0.0f32; 4]; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut cov = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = (x as f32 + (sx as f32 + 0.5) / 4.0) / w as f32 - 0.5;
                        let py = 1.0 - (y as f32 + (sy as f32 + 0.5) / 4.0) / h as f32 - 0.5;
                        if px * px + py * py < 0.09 {
                            cov += 1.0 / 16.0;
                        }
                    }
                }
                if cov > 0.0 {
                    rows[y * w + x] = [0.5, 0.5, 0.5, cov];
                }
            }
        }
        View::from_rows(w, h, &rows, None, None)
    }

    #[test]
    fn runs_measure_a_disc() {
        let v = disc_view(64, 64);
        let runs = view_runs(&v, 0.5);
        // The middle row: one run of half-width ≈ 0.3, centred on the axis, vertical edges.
        let mid = &runs[32];
        assert_eq!(mid.len(), 1);
        assert!((mid[0].half() - 0.3).abs() < 0.01, "{:?}", mid[0]);
        assert!(mid[0].centre().abs() < 0.01);
        assert!(mid[0].slo.abs() < 0.2 && mid[0].shi.abs() < 0.2);
        // Above the middle the disc narrows: the left edge moves right (positive slope).
        assert!(runs[44][0].slo > 0.3 && runs[44][0].shi < -0.3);
        assert!(runs[2].is_empty());
    }

    #[test]
    fn slopes_are_smooth_but_steps_are_not_slopes() {
        assert_eq!(edge_slope(1.0, 1.0), 1.0);
        assert_eq!(edge_slope(1.0, 2.0), 1.5);
        assert_eq!(edge_slope(0.0, 0.25), 0.125);
        assert_eq!(edge_slope(-3.0, -4.0), -3.5);
        // A step: one side flat, the other jumps by many pixels.
        assert_eq!(edge_slope(0.0, 20.0), 0.0);
        assert_eq!(edge_slope(-4.0, -10.0), -4.0);
    }

    #[test]
    fn par_map_keeps_order() {
        assert_eq!(par_map(10, |i| i * i), (0..10).map(|i| i * i).collect::<Vec<_>>());
        assert!(par_map(0, |i| i).is_empty());
    }
}
