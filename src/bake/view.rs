//! Orthographic reference views and lit truth of a model (SPEC §1, §6).
//!
//! Input: a model (or built-in `Object`), a yaw, an image size and a supersampling factor;
//! for the truth also point lights, ambient and a shadow switch. Output: `ViewLayers`
//! (albedo with coverage alpha, unit normals, depth) or a lit `LinearImage`. Both walk the
//! same regular ss×ss subsamples, so their coverage is identical; rows run in parallel but
//! every pixel is computed by one thread in a fixed order, so results are bit-identical.

use super::objects::{Hit, Model, Object};
use super::raycast::Ray;
use crate::color::LinearImage;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// The layers of one orthographic reference view.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewLayers {
    pub width: usize,
    pub height: usize,
    /// Linear-light mean albedo of the covered subsamples; alpha = coverage fraction.
    pub albedo: LinearImage,
    /// Object-frame normals: the mean of the covered subsamples' unit normals, not
    /// renormalised — shorter than 1 where the surface turns within the pixel, so that
    /// Lambert shading with it is the pixel's mean shading; (0, 0, 0) where uncovered.
    pub normal: Vec<[f32; 3]>,
    /// Mean depth −(p·d(φ)) of the covered subsamples; 0 where uncovered.
    pub depth: Vec<f32>,
}

/// A point light of the truth, in the object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthLight {
    pub position: Vec3,
    pub intensity: f32,
    pub color: Vec3,
}

/// Pixel height of a bake view: round(W·H/(2R)), at least 1 (square pixels).
pub fn view_height(radius: f32, height: f32, width: usize) -> usize {
    ((width as f64 * height as f64 / (2.0 * radius as f64)).round() as usize).max(1)
}

/// One covered subsample: the hit and the material's albedo there.
#[derive(Clone, Copy, Debug)]
struct Sample {
    hit: Hit,
    albedo: DVec3,
    depth: f64,
}

/// The camera of one view: the ray of each subsample and the primitives it may meet.
struct Camera<'a> {
    model: &'a Model,
    r: DVec3,
    d: DVec3,
    /// Distance of the ray origins from the axis plane, beyond every primitive.
    dist: f64,
    width: usize,
    height: usize,
    ss: usize,
    /// Per primitive: its bounds projected on r (s range) and on y.
    s_range: Vec<(f64, f64)>,
    y_range: Vec<(f64, f64)>,
}

impl<'a> Camera<'a> {
    fn new(model: &'a Model, yaw: f64, width: usize, height: usize, ss: usize) -> Self {
        let (sin, cos) = yaw.sin_cos();
        let d = DVec3::new(sin, 0.0, cos);
        let r = DVec3::new(cos, 0.0, -sin);
        let mut s_range = Vec::new();
        let mut y_range = Vec::new();
        let mut far: f64 = model.radius;
        for i in 0..model.prims.len() {
            let (lo, hi) = model.bounds(i);
            // Project the box's corners: extremes along r, and along d for the origin.
            let mut s = (f64::INFINITY, f64::NEG_INFINITY);
            for c in 0..8 {
                let p = DVec3::new(if c & 1 == 0 { lo.x } else { hi.x }, 0.0, if c & 2 == 0 { lo.z } else { hi.z });
                let ps = p.dot(r);
                s = (s.0.min(ps), s.1.max(ps));
                far = far.max(p.dot(d).abs());
            }
            // A small margin keeps rounding in the projection from dropping an edge hit.
            s_range.push((s.0 - 1e-9, s.1 + 1e-9));
            y_range.push((lo.y - 1e-9, hi.y + 1e-9));
        }
        Camera { model, r, d, dist: far + 1.0, width, height, ss: ss.max(1), s_range, y_range }
    }

    /// Height of sub-row `j` of pixel row `y` (SPEC §1: bottom row at y = 0).
    fn sub_h(&self, y: usize, j: usize) -> f64 {
        let v = (y as f64 + (j as f64 + 0.5) / self.ss as f64) / self.height as f64;
        self.model.height * (1.0 - v)
    }

    /// Position along r of sub-column `i` of pixel column `x`.
    fn sub_s(&self, x: usize, i: usize) -> f64 {
        let u = (x as f64 + (i as f64 + 0.5) / self.ss as f64) / self.width as f64;
        u * 2.0 * self.model.radius - self.model.radius
    }

    /// The covered subsamples of every pixel of row `y`, handed to `f` pixel by pixel.
    fn row<T>(&self, y: usize, f: &impl Fn(&[Sample]) -> T) -> Vec<T> {
        // Rays are horizontal, so a primitive can only be met on sub-rows within its y range.
        let rows: Vec<(f64, Vec<usize>)> = (0..self.ss)
            .map(|j| {
                let h = self.sub_h(y, j);
                let c =
                    (0..self.model.prims.len()).filter(|&k| self.y_range[k].0 <= h && h <= self.y_range[k].1).collect();
                (h, c)
            })
            .collect();
        let mut samples = Vec::with_capacity(self.ss * self.ss);
        let mut cands = Vec::new();
        (0..self.width)
            .map(|x| {
                samples.clear();
                for (h, row_cands) in &rows {
                    for i in 0..self.ss {
                        let s = self.sub_s(x, i);
                        cands.clear();
                        cands.extend(row_cands.iter().copied().filter(|&k| {
                            let (a, b) = self.s_range[k];
                            a <= s && s <= b
                        }));
                        if let Some(sample) = self.cast(s, *h, &cands) {
                            samples.push(sample);
                        }
                    }
                }
                f(&samples)
            })
            .collect()
    }

    fn cast(&self, s: f64, h: f64, cands: &[usize]) -> Option<Sample> {
        if cands.is_empty() {
            return None;
        }
        let ray = Ray { origin: self.r * s + DVec3::Y * h + self.d * self.dist, dir: -self.d };
        let hit = self.model.hit_among(&ray, cands, 0.0, f64::INFINITY)?;
        Some(Sample {
            hit,
            albedo: self.model.albedo(&hit),
            // depth = −(p·d) = −(dist − t)
            depth: hit.t - self.dist,
        })
    }

    /// `f` applied to every pixel's covered subsamples, row-major, top row first.
    fn pixels<T: Send>(&self, f: impl Fn(&[Sample]) -> T + Sync) -> Vec<T> {
        (0..self.height).into_par_iter().flat_map_iter(|y| self.row(y, &f)).collect()
    }

    fn subsamples(&self) -> f64 {
        (self.ss * self.ss) as f64
    }
}

/// Per pixel: (albedo rgba, normal, depth) from its covered subsamples.
fn layer_pixel(samples: &[Sample], total: f64) -> ([f32; 4], [f32; 3], f32) {
    if samples.is_empty() {
        return ([0.0; 4], [0.0; 3], 0.0);
    }
    let k = samples.len() as f64;
    let albedo = samples.iter().map(|s| s.albedo).sum::<DVec3>() / k;
    // The mean normal, kept at its length: n̄·l is the mean of the subsamples' n·l wherever
    // they are all lit (renormalising brightens fluted or bumpy texels). Opposite normals
    // could cancel; fall back to the first subsample's normal then.
    let mean = samples.iter().map(|s| s.hit.n).sum::<DVec3>() / k;
    let n = if mean.length() > 1e-6 { mean } else { samples[0].hit.n };
    let depth = samples.iter().map(|s| s.depth).sum::<f64>() / k;
    let a = albedo.as_vec3();
    ([a.x, a.y, a.z, (k / total) as f32], n.as_vec3().to_array(), depth as f32)
}

/// The reference view of `model` from yaw `yaw`, `width`×`height` pixels, ss×ss subsamples.
pub fn raycast_model(model: &Model, yaw: f64, width: usize, height: usize, ss: usize) -> ViewLayers {
    let cam = Camera::new(model, yaw, width, height, ss);
    let total = cam.subsamples();
    let px = cam.pixels(|s| layer_pixel(s, total));
    let mut albedo = LinearImage::new(width, height);
    let mut normal = Vec::with_capacity(px.len());
    let mut depth = Vec::with_capacity(px.len());
    for (i, (a, n, d)) in px.into_iter().enumerate() {
        albedo.data[i] = a;
        normal.push(n);
        depth.push(d);
    }
    ViewLayers { width, height, albedo, normal, depth }
}

/// The orthographic reference view of a built-in object (SPEC §1): `ss`×`ss` regular
/// supersampling per pixel (0 is taken as 1).
pub fn raycast_view(obj: Object, yaw: f32, width: usize, height: usize, ss: usize) -> ViewLayers {
    raycast_model(obj.model(), yaw as f64, width, height, ss)
}

/// The lit colour of one subsample (SPEC §6).
fn shade(model: &Model, s: &Sample, lights: &[TruthLight], ambient: f64, shadows: bool) -> DVec3 {
    let (p, n) = (s.hit.p, s.hit.n);
    let mut e = DVec3::splat(ambient);
    for l in lights {
        let to = l.position.as_dvec3() - p;
        // A light at the point itself gives the zero vector: no contribution, never NaN.
        let cos = n.dot(to.normalize_or_zero());
        if cos <= 0.0 {
            continue;
        }
        if shadows {
            let origin = p + n * 1e-4;
            let seg = l.position.as_dvec3() - origin;
            let len = seg.length();
            let ray = Ray { origin, dir: seg / len };
            if len > 0.0 && model.occluded(&ray, 0.0, len) {
                continue;
            }
        }
        e += l.color.as_dvec3() * (l.intensity as f64 * cos);
    }
    s.albedo * e
}

/// The lit truth of `model`: `render_truth` for any model.
#[allow(clippy::too_many_arguments)]
pub fn truth_model(
    model: &Model,
    yaw: f64,
    width: usize,
    height: usize,
    lights: &[TruthLight],
    ambient: f32,
    shadows: bool,
    ss: usize,
) -> LinearImage {
    let cam = Camera::new(model, yaw, width, height, ss);
    let total = cam.subsamples();
    let data = cam.pixels(|samples| {
        if samples.is_empty() {
            return [0.0; 4];
        }
        let sum: DVec3 = samples.iter().map(|s| shade(model, s, lights, ambient as f64, shadows)).sum();
        let c = (sum / samples.len() as f64).as_vec3();
        [c.x, c.y, c.z, (samples.len() as f64 / total) as f32]
    });
    LinearImage { width, height, data }
}

/// The lit truth of a built-in object seen from `yaw` (SPEC §6): per covered subsample
/// albedo·(ambient + Σ colorᵢ·Eᵢ·max(0, n·normalize(Iᵢ − p))) with the exact normal and point;
/// with `shadows` a light counts only if the segment from p (offset 1e-4 along n) to it is
/// free. Pixel rgb = mean over covered subsamples, alpha = coverage (as in `raycast_view`).
#[allow(clippy::too_many_arguments)]
pub fn render_truth(
    obj: Object,
    yaw: f32,
    width: usize,
    height: usize,
    lights: &[TruthLight],
    ambient: f32,
    shadows: bool,
    ss: usize,
) -> LinearImage {
    truth_model(obj.model(), yaw as f64, width, height, lights, ambient, shadows, ss)
}
