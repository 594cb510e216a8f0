//! The pictures of the README: `spritewalk tradeoff --figures DIR`.
//!
//! - `modes_compare.png`: each object lit from the side (the light on the image's right),
//!   truth (without and with shadows) next to every mode.
//! - `figure9_10.png`: the paper's Figures 9 and 10 — one sprite lit by one light at three
//!   positions (left, front, right) — for the truth, `flat` (Figure 9), `cylinder`
//!   (Figure 10), `normalmap` and the best image-only mode.

use super::plot::text;
use super::{prepare_assets, truth_lights, LightSetup, Shading, AMBIENT, TRUTH_SS};
use crate::asset::SpriteAsset;
use crate::bake::Object;
use crate::color::{linear_to_srgb, to_u8, LinearImage};
use crate::error::{Error, Result};
use crate::shade::{Facing, Mode, ShadeLight};
use glam::Vec3;
use std::path::Path;
use tiny_skia::{Color, IntSize, Pixmap, PixmapPaint, Transform};

/// The image-only mode the figures show as "best".
pub const BEST: Mode = Mode::Hull;
/// Width of the assets the figures use.
pub const FIGURE_WIDTH: usize = 128;

/// Background behind the sprites.
fn bg() -> Color {
    Color::from_rgba8(58, 62, 70, 255)
}

fn label_color() -> Color {
    Color::from_rgba8(235, 235, 235, 255)
}

/// A linear image as a premultiplied pixmap (sRGB-encoded).
pub fn to_pixmap(img: &LinearImage) -> Option<Pixmap> {
    let mut data = Vec::with_capacity(img.data.len() * 4);
    for p in &img.data {
        let a = p[3].clamp(0.0, 1.0);
        let e = |c: f32| to_u8(linear_to_srgb(c.max(0.0)) * a);
        data.extend_from_slice(&[e(p[0]), e(p[1]), e(p[2]), to_u8(a)]);
    }
    Pixmap::from_vec(data, IntSize::from_wh(img.width as u32, img.height as u32)?)
}

/// A grid of images with row labels on the left and column labels on top.
struct Grid {
    pm: Pixmap,
    left: i32,
    top: i32,
    cell_w: i32,
    row_y: Vec<i32>,
}

impl Grid {
    fn new(cols: &[&str], row_heights: &[i32], cell_w: i32, left: i32) -> Option<Grid> {
        let top = 28;
        let gap = 8;
        let mut row_y = Vec::new();
        let mut y = top;
        for &h in row_heights {
            row_y.push(y);
            y += h + gap;
        }
        let w = left + cols.len() as i32 * (cell_w + gap) + gap;
        let mut pm = Pixmap::new(w as u32, y as u32)?;
        pm.fill(bg());
        for (i, c) in cols.iter().enumerate() {
            let x = left + i as i32 * (cell_w + gap) + gap;
            text(&mut pm, x + (cell_w - super::plot::text_width(c, 1)) / 2, 10, c, 1, label_color());
        }
        Some(Grid { pm, left, top, cell_w, row_y })
    }

    fn label_row(&mut self, row: usize, label: &str) {
        let y = self.row_y[row] + 4;
        for (i, part) in label.split('\n').enumerate() {
            text(&mut self.pm, 6, y + 12 * i as i32, part, 1, label_color());
        }
    }

    fn put(&mut self, row: usize, col: usize, img: &LinearImage) {
        let Some(p) = to_pixmap(img) else { return };
        let x = self.left + col as i32 * (self.cell_w + 8) + 8 + (self.cell_w - img.width as i32) / 2;
        let _ = self.top;
        self.pm.draw_pixmap(x, self.row_y[row], p.as_ref(), &PixmapPaint::default(), Transform::identity(), None);
    }

    fn save(&self, path: &Path) -> Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        self.pm.save_png(path).map_err(|e| Error::Other(format!("{}: {e}", path.display())))
    }
}

fn truth(obj: Object, asset: &SpriteAsset, yaw: f32, lights: &[ShadeLight], shadows: bool) -> LinearImage {
    let (w, h) = asset.size();
    crate::bake::render_truth(obj, yaw, w, h, &truth_lights(lights), AMBIENT, shadows, TRUTH_SS)
}

fn shaded(asset: &SpriteAsset, yaw: f32, lights: &[ShadeLight], mode: Mode) -> LinearImage {
    Shading::new(asset, yaw as f64, 0, lights, mode, None).shade(lights, AMBIENT)
}

/// `modes_compare.png`: rows = objects, columns = truth, truth with shadows and the modes;
/// one side light (on the image's right), yaw 0.
pub fn modes_compare(assets: &[(Object, SpriteAsset)], path: &Path) -> Result<()> {
    let modes = [Mode::Flat, Mode::Cylinder, Mode::NormalMap, Mode::Silhouette, Mode::Hull, Mode::HullShadow];
    let mut cols = vec!["truth", "truth+shadows"];
    cols.extend(modes.iter().map(|m| m.name()));
    let heights: Vec<i32> = assets.iter().map(|(_, a)| a.size().1 as i32).collect();
    let cell_w = assets.iter().map(|(_, a)| a.size().0 as i32).max().unwrap_or(64);
    let mut g = Grid::new(&cols, &heights, cell_w, 64).ok_or_else(|| Error::Other("cannot allocate".into()))?;
    for (row, (obj, asset)) in assets.iter().enumerate() {
        eprintln!("modes_compare: {}", obj.name());
        let lights = LightSetup::Side.lights(asset.radius, asset.height, 0.0);
        g.label_row(row, obj.name());
        g.put(row, 0, &truth(*obj, asset, 0.0, &lights, false));
        g.put(row, 1, &truth(*obj, asset, 0.0, &lights, true));
        for (i, &m) in modes.iter().enumerate() {
            g.put(row, 2 + i, &shaded(asset, 0.0, &lights, m));
        }
    }
    g.save(path)
}

/// `figure9_10.png`: one sprite lit by one light at three positions (left, front, right of
/// the viewer, a little above), rows truth, flat (Fig. 9), cylinder (Fig. 10), normalmap and
/// the best image-only mode.
pub fn figure9_10(obj: Object, asset: &SpriteAsset, best: Mode, path: &Path) -> Result<()> {
    let yaw = 0.0f32;
    let f = Facing::from_yaw(yaw);
    let centre = Vec3::new(0.0, asset.height / 2.0, 0.0);
    let dist = 2.5 * asset.height.max(2.0 * asset.radius);
    let light = |dir: Vec3| {
        vec![ShadeLight {
            position: centre + dir.normalize() * dist,
            intensity: 1.0,
            color: Vec3::ONE,
            inverse_square: false,
        }]
    };
    let setups = [
        ("light left", light(-f.t + f.n * 0.3 + Vec3::Y * 0.3)),
        ("light front", light(f.n + Vec3::Y * 0.3)),
        ("light right", light(f.t + f.n * 0.3 + Vec3::Y * 0.3)),
    ];
    let rows = [("truth", None), ("flat\n(Fig. 9)", Some(Mode::Flat)), ("cylinder\n(Fig. 10)", Some(Mode::Cylinder))];
    let mut rows: Vec<(String, Option<Mode>)> = rows.iter().map(|(n, m)| (n.to_string(), *m)).collect();
    rows.push(("normalmap".into(), Some(Mode::NormalMap)));
    rows.push((format!("{}\n(RGBA\nonly)", best.name()), Some(best)));
    let (w, h) = asset.size();
    let cols: Vec<&str> = setups.iter().map(|s| s.0).collect();
    let heights = vec![h as i32; rows.len()];
    let mut g = Grid::new(&cols, &heights, w as i32, 84).ok_or_else(|| Error::Other("cannot allocate".into()))?;
    for (r, (name, mode)) in rows.iter().enumerate() {
        g.label_row(r, name);
        for (c, (_, lights)) in setups.iter().enumerate() {
            let img = match mode {
                None => truth(obj, asset, yaw, lights, false),
                Some(m) => shaded(asset, yaw, lights, *m),
            };
            g.put(r, c, &img);
        }
    }
    g.save(path)
}

/// View k's normal layer as an image, in the view's frame (red: right, green: up, blue:
/// towards the viewer), straight alpha from the albedo.
pub fn normal_image(asset: &SpriteAsset, k: usize) -> LinearImage {
    let v = &asset.views[k][0];
    let (r, d) = crate::derive::silhouette::frame(crate::derive::yaw_of(k, asset.view_count()));
    let mut img = LinearImage::new(v.width, v.height);
    let Some(normals) = &v.normal else { return img };
    for c in 0..v.width {
        for row in 0..v.height {
            let i = v.idx(c, row);
            let n = Vec3::from_array(normals[i]);
            let e = |x: f32| crate::color::srgb_to_linear(x * 0.5 + 0.5);
            img.set(c, v.height - 1 - row, [e(n.dot(r)), e(n.y), e(n.dot(d)), v.albedo[i][3]]);
        }
    }
    img
}

/// Mean angle (degrees) between two assets' normal layers over texels covered at least
/// half, all views at level 0.
pub fn normal_error_deg(a: &SpriteAsset, b: &SpriteAsset) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (va, vb) in a.views.iter().zip(&b.views) {
        let (va, vb) = (&va[0], &vb[0]);
        let (Some(na), Some(nb)) = (&va.normal, &vb.normal) else { continue };
        for i in 0..va.albedo.len() {
            if va.albedo[i][3] >= 0.5 {
                let (x, y) = (Vec3::from_array(na[i]).normalize_or_zero(), Vec3::from_array(nb[i]).normalize_or_zero());
                sum += x.dot(y).clamp(-1.0, 1.0).acos().to_degrees() as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// `normals_compare.png`: view 0's normals of each object, baked (the truth) against those
/// derived from the silhouettes and from the visual hull.
pub fn normals_compare(assets: &[(Object, SpriteAsset)], path: &Path) -> Result<()> {
    let cols = ["baked normals", "silhouette", "hull"];
    let heights: Vec<i32> = assets.iter().map(|(_, a)| a.size().1 as i32).collect();
    let cell_w = assets.iter().map(|(_, a)| a.size().0 as i32).max().unwrap_or(64);
    let mut g = Grid::new(&cols, &heights, cell_w, 64).ok_or_else(|| Error::Other("cannot allocate".into()))?;
    for (row, (obj, asset)) in assets.iter().enumerate() {
        g.label_row(row, obj.name());
        g.put(row, 0, &normal_image(asset, 0));
        g.put(row, 1, &normal_image(asset.for_mode(Mode::Silhouette), 0));
        g.put(row, 2, &normal_image(asset.for_mode(Mode::Hull), 0));
    }
    g.save(path)
}

/// Writes `modes_compare.png` and `figure9_10.png` into `out`, baking (or reusing) the
/// objects at 128 px under `asset_dir`.
pub fn write_all(asset_dir: &Path, out: &Path) -> Result<()> {
    let assets = prepare_assets(asset_dir, &Object::ALL, FIGURE_WIDTH)?;
    modes_compare(&assets, &out.join("modes_compare.png"))?;
    normals_compare(&assets, &out.join("normals_compare.png"))?;
    let (obj, sphere) = assets.iter().find(|(o, _)| *o == Object::Sphere).unwrap_or(&assets[0]);
    figure9_10(*obj, sphere, BEST, &out.join("figure9_10.png"))?;
    for (obj, a) in &assets {
        eprintln!(
            "{}: mean normal error, silhouette {:.1}°, hull {:.1}°",
            obj.name(),
            normal_error_deg(a, a.for_mode(Mode::Silhouette)),
            normal_error_deg(a, a.for_mode(Mode::Hull))
        );
    }
    eprintln!("wrote modes_compare.png, normals_compare.png and figure9_10.png into {}", out.display());
    Ok(())
}
