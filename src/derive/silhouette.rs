//! `silhouette`: normals and depth of one view from its own coverage.
//!
//! Each row's opaque run [lo, hi] is read as the cross-section of a local surface of
//! revolution: a circle of centre m = (lo + hi)/2 and radius w = (hi − lo)/2 around a vertical
//! line in the view's axis plane. For F = sqrt((x − m)² + z²) − w(y), the outward normal at
//! x is ∇F ∝ (u, −w′ − u·m′, sqrt(1 − u²)) in the view's (right, up, towards-viewer) frame,
//! with u = (x − m)/w and w′, m′ the change of the run's half-width and centre with height
//! (from the neighbouring rows). The depth is the circle's front, −w·sqrt(1 − u²).

use super::{run_of, Run};
use crate::asset::View;
use glam::Vec3;

/// The normal (object frame) and depth of texel column position `x` (metres along the view's
/// right axis) on run `run`, for a view taken from yaw `yaw`.
pub fn circle_normal(run: &Run, x: f32, yaw: f32) -> (Vec3, f32) {
    let half = run.half().max(1e-6);
    let u = ((x - run.centre()) / half).clamp(-1.0, 1.0);
    let dw = 0.5 * (run.shi - run.slo);
    let dm = 0.5 * (run.shi + run.slo);
    let front = (1.0 - u * u).max(0.0).sqrt();
    let (r, d) = frame(yaw);
    let n = (r * u + Vec3::Y * (-dw - u * dm) + d * front).normalize_or(d);
    (n, -half * front)
}

/// The view's right axis r(φ) and its direction towards the viewer d(φ) (SPEC §1).
pub fn frame(yaw: f32) -> (Vec3, Vec3) {
    let (s, c) = yaw.sin_cos();
    (Vec3::new(c, 0.0, -s), Vec3::new(s, 0.0, c))
}

/// Normal and depth layers (column-major like the view) of a view taken from `yaw`, from its
/// runs (`super::view_runs`). Uncovered texels get a zero normal and depth 0.
pub fn derive_view(view: &View, runs: &[Vec<Run>], yaw: f32, radius: f32) -> (Vec<[f32; 3]>, Vec<f32>) {
    let (w, h) = (view.width, view.height);
    let mut normal = vec![[0.0; 3]; w * h];
    let mut depth = vec![0.0; w * h];
    for c in 0..w {
        let x = ((c as f32 + 0.5) / w as f32) * 2.0 * radius - radius;
        for (r, row) in runs.iter().enumerate().take(h) {
            let i = view.idx(c, r);
            if view.albedo[i][3] <= 0.0 {
                continue;
            }
            if let Some(run) = run_of(row, c) {
                let (n, d) = circle_normal(run, x, yaw);
                normal[i] = n.to_array();
                depth[i] = d;
            }
        }
    }
    (normal, depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_normals_by_hand() {
        // A vertical cylinder of radius 0.5 on the axis, seen from yaw 0: at the centre the
        // normal faces the viewer (+z), at the right edge it points right (+x).
        let run = Run { c0: 0, c1: 9, lo: -0.5, hi: 0.5, slo: 0.0, shi: 0.0 };
        let (n, d) = circle_normal(&run, 0.0, 0.0);
        assert!((n - Vec3::Z).length() < 1e-6 && (d + 0.5).abs() < 1e-6);
        let (n, d) = circle_normal(&run, 0.5, 0.0);
        assert!((n - Vec3::X).length() < 1e-6 && d.abs() < 1e-6);
        // A cone narrowing upwards (edges move in by 1 per unit height): tilts up by 45°.
        let cone = Run { slo: 1.0, shi: -1.0, ..run };
        let (n, _) = circle_normal(&cone, 0.0, 0.0);
        assert!((n - Vec3::new(0.0, 1.0, 1.0).normalize()).length() < 1e-6);
        // Seen from yaw 90° (the viewer on +x), the centre faces +x and "right" is −z.
        let (n, _) = circle_normal(&run, 0.0, std::f32::consts::FRAC_PI_2);
        assert!((n - Vec3::X).length() < 1e-6);
        let (n, _) = circle_normal(&run, 0.5, std::f32::consts::FRAC_PI_2);
        assert!((n + Vec3::Z).length() < 1e-6);
    }
}
