//! `hull`: normals and depth from the visual hull of all K silhouettes.
//!
//! All views look horizontally and share their rows, so the hull is a stack of horizontal
//! slices and each row is solved on its own, exactly (no voxels): texel column x of view k
//! looks along the ray q(t) = x·r_k − t·d_k (t is the depth, SPEC §2). View j sees q(t) at
//! s_j(t) = q(t)·r_j = x·cos Δ − t·sin Δ (Δ = φ_k − φ_j), so each of its opaque runs [lo, hi]
//! in this row admits an interval of t. The surface is the smallest t admitted by every
//! view, found by pushing t forward to the next admitted interval until all agree.
//!
//! The hull is a polygon in each slice (for K = 16 a circle becomes a 16-gon), so normals
//! taken from the one bounding silhouette edge would be faceted. Instead every view's entry
//! edge near the surface point contributes its normal (±r_j, tilted by the edge's slope with
//! height), weighted by exp(−distance/τ), τ a small fraction of the local width: a smooth
//! normal field that is exact at facet centres and on symmetric shapes, and rounds box
//! corners over a few texels only. Texels whose ray misses the hull (coverage noise at the
//! rim) keep the `silhouette` estimate.

use super::silhouette::{circle_normal, frame};
use super::{par_map, run_of, view_runs, yaw_of, Run};
use crate::asset::View;
use glam::Vec3;

/// τ / local half-width, per unit of (1 − cos(2π/K)) (the facet's sagitta ratio).
pub const BLEND: f32 = 0.35;

/// Views whose direction differs from view k's by less than this (|sin Δ|) carry no depth
/// information along k's rays.
const PARALLEL: f32 = 1e-4;

/// Normal and depth layers for every view of `views` (same size, view k taken from yaw
/// 2πk/K), support radius `radius`.
pub fn derive(views: &[&View], radius: f32, _height: f32) -> Vec<(Vec<[f32; 3]>, Vec<f32>)> {
    let runs: Vec<Vec<Vec<Run>>> = par_map(views.len(), |k| view_runs(views[k], radius));
    par_map(views.len(), |k| derive_view(k, views, &runs, radius))
}

/// One other view as seen from view k: cos Δ, sin Δ and its right axis r_j.
struct Other {
    j: usize,
    cos: f32,
    sin: f32,
    r: Vec3,
}

fn derive_view(k: usize, views: &[&View], runs: &[Vec<Vec<Run>>], radius: f32) -> (Vec<[f32; 3]>, Vec<f32>) {
    let n_views = views.len();
    let view = views[k];
    let (w, h) = (view.width, view.height);
    let phi_k = yaw_of(k, n_views);
    let (r_k, _) = frame(phi_k);
    let others: Vec<Other> = (0..n_views)
        .filter_map(|j| {
            let delta = std::f64::consts::TAU * (k as f64 - j as f64) / n_views as f64;
            let (sin, cos) = (delta.sin() as f32, delta.cos() as f32);
            (sin.abs() > PARALLEL).then(|| Other { j, cos, sin, r: frame(yaw_of(j, n_views)).0 })
        })
        .collect();
    let sagitta = (1.0 - (std::f64::consts::TAU / n_views as f64).cos()) as f32;
    let tau_ratio = (BLEND * sagitta).clamp(0.005, 0.1);
    let mut normal = vec![[0.0; 3]; w * h];
    let mut depth = vec![0.0; w * h];
    for (r, own_runs) in runs[k].iter().enumerate().take(h) {
        let rows: Vec<&[Run]> = others.iter().map(|o| runs[o.j][r].as_slice()).collect();
        for c in 0..w {
            let i = view.idx(c, r);
            if view.albedo[i][3] <= 0.0 {
                continue;
            }
            let Some(own) = run_of(own_runs, c) else { continue };
            let x = ((c as f32 + 0.5) / w as f32) * 2.0 * radius - radius;
            let (fallback_n, fallback_d) = circle_normal(own, x, phi_k);
            let (n, d) = match front(x, &others, &rows, radius) {
                Some(t) => {
                    let tau = (tau_ratio * own.half()).max(1e-5);
                    (blend_normal(x, t, own, r_k, &others, &rows, tau).unwrap_or(fallback_n), t)
                }
                None => (fallback_n, fallback_d),
            };
            normal[i] = n.to_array();
            depth[i] = d;
        }
    }
    (normal, depth)
}

/// The interval of t that run [lo, hi] of a view admits along the ray at x.
#[inline]
fn admitted(x: f32, o: &Other, u: &Run) -> (f32, f32) {
    let s = x * o.cos;
    let (a, b) = ((s - u.hi) / o.sin, (s - u.lo) / o.sin);
    if a <= b {
        (a, b)
    } else {
        (b, a)
    }
}

/// The smallest depth t ≥ −2R at which the ray at x is inside every view's silhouette.
fn front(x: f32, others: &[Other], rows: &[&[Run]], radius: f32) -> Option<f32> {
    let mut t = -2.0 * radius;
    for _ in 0..256 {
        let mut moved = false;
        for (o, runs) in others.iter().zip(rows) {
            let mut inside = false;
            let mut next = f32::INFINITY;
            for u in runs.iter() {
                let (a, b) = admitted(x, o, u);
                if a <= t && t <= b {
                    inside = true;
                    break;
                }
                if a > t {
                    next = next.min(a);
                }
            }
            if !inside {
                if !(next <= 2.0 * radius) {
                    return None;
                }
                t = next;
                moved = true;
            }
        }
        if !moved {
            return Some(t);
        }
    }
    None
}

/// The blended normal at depth t on the ray at x: every view's entry edge (and view k's own
/// silhouette edges) weighted by exp(−distance/τ).
fn blend_normal(x: f32, t: f32, own: &Run, r_k: Vec3, others: &[Other], rows: &[&[Run]], tau: f32) -> Option<Vec3> {
    let mut sum = Vec3::ZERO;
    let mut add = |dist: f32, n: Vec3| {
        let wgt = (-(dist.max(0.0)) / tau).exp();
        if wgt > 1e-6 {
            sum += n.normalize_or_zero() * wgt;
        }
    };
    // The silhouette edges of the view itself: the limb, where the normal is ±r_k.
    add(x - own.lo, -r_k + Vec3::Y * own.slo);
    add(own.hi - x, r_k - Vec3::Y * own.shi);
    for (o, runs) in others.iter().zip(rows) {
        let s = x * o.cos - t * o.sin;
        let tol = 1e-4 + tau * 1e-3;
        let Some(u) = runs.iter().find(|u| u.lo - tol <= s && s <= u.hi + tol) else { continue };
        // Going deeper (t up) moves s by −sin Δ: the ray enters through hi when sin Δ > 0.
        if o.sin > 0.0 {
            add(u.hi - s, o.r - Vec3::Y * u.shi);
        } else {
            add(s - u.lo, -o.r + Vec3::Y * u.slo);
        }
    }
    sum.try_normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// K views of a vertical cylinder of radius `rad` on the axis (same silhouette in all).
    fn cylinder_views(k: usize, w: usize, rad: f32) -> Vec<View> {
        let h = 8;
        let rows: Vec<[f32; 4]> = (0..w * h)
            .map(|i| {
                let x = ((i % w) as f32 + 0.5) / w as f32 - 0.5;
                if x.abs() < rad {
                    [0.5, 0.5, 0.5, 1.0]
                } else {
                    [0.0; 4]
                }
            })
            .collect();
        (0..k).map(|_| View::from_rows(w, h, &rows, None, None)).collect()
    }

    #[test]
    fn hull_of_a_cylinder_is_close_to_it() {
        let views = cylinder_views(16, 64, 0.3);
        let refs: Vec<&View> = views.iter().collect();
        let layers = derive(&refs, 0.5, 1.0);
        let v = &views[0];
        let (n, d) = &layers[0];
        let mut worst = 0.0f32;
        for c in 0..v.width {
            let i = v.idx(c, 4);
            if v.albedo[i][3] <= 0.0 {
                continue;
            }
            let x = ((c as f32 + 0.5) / v.width as f32) - 0.5;
            // The true cylinder: front depth −sqrt(ρ² − x²), normal (x, 0, sqrt(ρ² − x²))/ρ.
            let rho = 0.3f32.max(x.abs());
            let z = (rho * rho - x * x).sqrt();
            let truth = Vec3::new(x, 0.0, z) / rho;
            let got = Vec3::from_array(n[i]);
            worst = worst.max(got.angle_between(truth).to_degrees());
            // Depth: the 16-gon lies in front of the circle, along a ray by at most
            // ρ·tan(π/16) ≈ 0.2ρ (next to the limb).
            assert!(d[i] <= -z + 0.01 && d[i] >= -z - 0.2 * 0.3 - 0.01, "c={c} d={} z={z}", d[i]);
        }
        assert!(worst < 8.0, "worst normal error {worst}°");
    }
}
