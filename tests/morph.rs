//! Tests of the view-morphing stage (SPEC §5) against the ray-cast truth of the baked objects.
//!
//! Every object is baked once per test process (16 views, 64 px wide, as `spritewalk bake`
//! writes them: 8-bit albedo, 16-bit depth) into a temporary folder and loaded as the frame
//! loads it. Halfway between two reference views, the morph is compared with the nearest view
//! and with the cross-dissolve: colour error (RMSE of premultiplied linear RGB over the
//! pixels covered in either image) and coverage overlap (Σ min α / Σ max α) against the
//! truth, ray-cast at that yaw with the bake's 4×4 supersampling.
//!
//! Ignored tests write the numbers and the picture of `docs/morph.md`:
//! `cargo test --release --test morph -- --ignored --nocapture`.

use spritewalk::asset::{SpriteAsset, View};
use spritewalk::bake::{bake_asset, raycast_model, render_truth, Object, TruthLight, BAKE_SUPERSAMPLING};
use spritewalk::camera::Camera;
use spritewalk::frame::{RenderOptions, Renderer};
use spritewalk::morph::{self, Between, MorphParams, Plan};
use spritewalk::scene::{Falloff, Light, Scene, SpriteInstance};
use spritewalk::shade::Mode;
use std::borrow::Cow;
use std::f64::consts::TAU;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

const VIEWS: usize = 16;
const WIDTH: usize = 64;

fn temp_root() -> PathBuf {
    std::env::temp_dir().join(format!("spritewalk-morph-{}", std::process::id()))
}

/// The baked and loaded asset of `obj` at `width`, once per process and size.
fn asset_at(obj: Object, width: usize) -> Arc<SpriteAsset> {
    type Cache = Mutex<Vec<((Object, usize), Arc<OnceLock<Arc<SpriteAsset>>>)>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cell = {
        let mut cache = CACHE.get_or_init(|| Mutex::new(Vec::new())).lock().unwrap();
        match cache.iter().find(|(k, _)| *k == (obj, width)) {
            Some((_, c)) => c.clone(),
            None => {
                let c = Arc::new(OnceLock::new());
                cache.push(((obj, width), c.clone()));
                c
            }
        }
    };
    cell.get_or_init(|| {
        let dir = temp_root().join(format!("{}-{width}", obj.name()));
        let _ = std::fs::remove_dir_all(&dir);
        bake_asset(obj, &dir, VIEWS, width).unwrap();
        let a = SpriteAsset::load(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        Arc::new(a)
    })
    .clone()
}

fn asset(obj: Object) -> Arc<SpriteAsset> {
    asset_at(obj, WIDTH)
}

/// The ray-cast truth of `obj` at yaw `phi`, the size of `a`'s level 0, as a `View`.
fn truth(obj: Object, a: &SpriteAsset, phi: f64) -> View {
    let (w, h) = a.size();
    let t = raycast_model(obj.model(), phi, w, h, BAKE_SUPERSAMPLING);
    View::from_rows(w, h, &t.albedo.data, Some(&t.normal), Some(&t.depth))
}

/// RMSE of premultiplied linear RGB over the pixels covered in either view.
fn rmse(v: &View, t: &View) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (p, q) in v.albedo.iter().zip(&t.albedo) {
        if p[3] <= 0.0 && q[3] <= 0.0 {
            continue;
        }
        n += 1;
        for k in 0..3 {
            let d = (p[k] * p[3] - q[k] * q[3]) as f64;
            sum += d * d;
        }
    }
    (sum / (3 * n.max(1)) as f64).sqrt()
}

/// Coverage overlap Σ min(α, α_t) / Σ max(α, α_t) (1 = the same coverage).
fn iou(v: &View, t: &View) -> f64 {
    let (mut i, mut u) = (0.0f64, 0.0f64);
    for (p, q) in v.albedo.iter().zip(&t.albedo) {
        i += p[3].min(q[3]) as f64;
        u += p[3].max(q[3]) as f64;
    }
    if u > 0.0 {
        i / u
    } else {
        1.0
    }
}

/// Mean angle (degrees) between the normals' directions at the pixels covered in both views
/// (normal layers hold mean normals, shorter than 1 where the surface turns).
fn normal_error_deg(v: &View, t: &View) -> f64 {
    let (vn, tn) = (v.normal.as_ref().unwrap(), t.normal.as_ref().unwrap());
    let (mut sum, mut n) = (0.0f64, 0usize);
    for i in 0..v.albedo.len() {
        if v.albedo[i][3] > 0.5 && t.albedo[i][3] > 0.5 {
            let (a, b) = (glam::Vec3::from(vn[i]).normalize_or_zero(), glam::Vec3::from(tn[i]).normalize_or_zero());
            sum += (a.dot(b).clamp(-1.0, 1.0) as f64).acos().to_degrees();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// Mean |depth − truth| (object units) over the pixels covered in both views.
fn depth_error(v: &View, t: &View) -> f64 {
    let (vd, td) = (v.depth.as_ref().unwrap(), t.depth.as_ref().unwrap());
    let (mut sum, mut n) = (0.0f64, 0usize);
    for i in 0..v.albedo.len() {
        if v.albedo[i][3] > 0.5 && t.albedo[i][3] > 0.5 {
            sum += (vd[i] - td[i]).abs() as f64;
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

fn yaw_of(x: f64) -> f64 {
    TAU * x / VIEWS as f64
}

/// The three candidates at yaw `phi`, level 0: nearest, cross-dissolve, morph.
fn candidates(a: &SpriteAsset, phi: f64) -> [View; 3] {
    let b = Between::of(phi, a.view_count());
    let nearest = morph::select(a, phi, 0, f64::INFINITY, false).into_owned();
    let dissolve = morph::cross_dissolve(&a.views[b.k0][0], &a.views[b.k1][0], b.frac);
    let morphed = morph::select(a, phi, 0, f64::INFINITY, true).into_owned();
    [nearest, dissolve, morphed]
}

/// Per candidate (nearest, dissolve, morph): mean RMSE, mean IoU, min IoU over the yaws.
fn accuracy(obj: Object, a: &SpriteAsset, yaws: &[f64]) -> [(f64, f64, f64); 3] {
    let mut acc = [(0.0, 0.0, f64::INFINITY); 3];
    for &phi in yaws {
        let t = truth(obj, a, phi);
        for (m, v) in candidates(a, phi).iter().enumerate() {
            let (e, o) = (rmse(v, &t), iou(v, &t));
            acc[m].0 += e / yaws.len() as f64;
            acc[m].1 += o / yaws.len() as f64;
            acc[m].2 = acc[m].2.min(o);
        }
    }
    acc
}

#[test]
fn at_a_reference_yaw_the_view_is_returned_byte_for_byte() {
    let a = asset(Object::Statue);
    for k in [0, 3, 15] {
        for level in [0, 1, 3] {
            for phi in [yaw_of(k as f64), yaw_of(k as f64) + 1e-7, yaw_of(k as f64 + 1.0) - 1e-7] {
                let v = morph::select(&a, phi, level, f64::INFINITY, true);
                let Cow::Borrowed(v) = v else { panic!("yaw {phi}: a morph at a reference yaw") };
                assert!(std::ptr::eq(v, &a.views[Between::of(phi, VIEWS).nearest()][level]));
            }
        }
    }
    // Within the epsilon, still the reference view; the tiny-sprite rule too.
    let phi = yaw_of(2.0 + 0.5 * morph::NEAREST_EPSILON as f64);
    assert!(matches!(morph::select(&a, phi, 0, 500.0, true), Cow::Borrowed(_)));
    assert!(matches!(morph::select(&a, yaw_of(2.5), 0, 10.0, true), Cow::Borrowed(_)));
    assert!(matches!(morph::select(&a, yaw_of(2.5), 0, f64::NAN, true), Cow::Borrowed(_)));
    assert!(matches!(morph::select(&a, yaw_of(2.5), 0, 30.0, true), Cow::Owned(_)));
    assert!(matches!(morph::select(&a, yaw_of(2.5), 0, 500.0, false), Cow::Borrowed(_)));
}

#[test]
fn morphs_are_views_of_the_level_with_spans_and_all_layers() {
    let a = asset(Object::Tree);
    let p = MorphParams::default();
    for level in 0..a.views[0].len() {
        let phi = yaw_of(5.3);
        assert!(matches!(morph::plan(&a, phi, level, 100.0, true, &p), Plan::Warp(_)));
        let v = morph::select(&a, phi, level, 100.0, true);
        let r = &a.views[5][level];
        assert_eq!((v.width, v.height), (r.width, r.height));
        assert!(v.normal.is_some() && v.depth.is_some());
        let mut fresh = v.clone().into_owned();
        fresh.compute_spans();
        assert_eq!(fresh.spans, v.spans);
        for (i, px) in v.albedo.iter().enumerate() {
            assert!(px.iter().all(|c| c.is_finite() && (0.0..=1.0).contains(c)), "{px:?}");
            if px[3] > 0.0 {
                // Mean normals: at most unit long (see `View::normal`).
                let n = v.normal.as_ref().unwrap()[i];
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                assert!(len <= 1.0 + 1e-4, "{n:?}");
            }
        }
    }
}

#[test]
fn halfway_morph_beats_nearest_and_cross_dissolve_on_every_object() {
    let yaws: Vec<f64> = (0..VIEWS).map(|k| yaw_of(k as f64 + 0.5)).collect();
    let results: Vec<_> = Object::ALL.iter().map(|&obj| (obj, accuracy(obj, &asset(obj), &yaws))).collect();
    for (obj, [near, diss, morph]) in &results {
        println!(
            "{:7} RMSE nearest {:.4} dissolve {:.4} morph {:.4} | IoU nearest {:.4} dissolve {:.4} morph {:.4} (min {:.4})",
            obj.name(),
            near.0,
            diss.0,
            morph.0,
            near.1,
            diss.1,
            morph.1,
            morph.2
        );
    }
    for (obj, [near, diss, morph]) in &results {
        assert!(morph.0 < near.0 && morph.0 < diss.0, "{}: colour RMSE {morph:?} {near:?} {diss:?}", obj.name());
        assert!(morph.1 > near.1 && morph.1 > diss.1, "{}: coverage IoU {morph:?} {near:?} {diss:?}", obj.name());
        assert!(morph.2 >= 0.97, "{}: IoU at some halfway yaw {:.4} < 0.97", obj.name(), morph.2);
    }
}

#[test]
fn morphed_normals_and_depth_follow_the_truth() {
    for obj in [Object::Statue, Object::Column] {
        let a = asset(obj);
        let (mut nn, mut nm, mut dn, mut dm) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..VIEWS {
            let phi = yaw_of(k as f64 + 0.5);
            let t = truth(obj, &a, phi);
            let [near, _, morph] = candidates(&a, phi);
            nn += normal_error_deg(&near, &t);
            nm += normal_error_deg(&morph, &t);
            dn += depth_error(&near, &t);
            dm += depth_error(&morph, &t);
        }
        let k = VIEWS as f64;
        println!(
            "{:7} normal error nearest {:.2}° morph {:.2}° | depth error nearest {:.4} morph {:.4}",
            obj.name(),
            nn / k,
            nm / k,
            dn / k,
            dm / k
        );
        assert!(nm < nn, "{}: normals {nm} vs nearest {nn}", obj.name());
        assert!(dm < dn, "{}: depth {dm} vs nearest {dn}", obj.name());
    }
}

#[test]
fn shading_a_morph_is_closer_to_the_lit_truth_than_shading_the_nearest_view() {
    // `shade` (frame::shade_sprite) morphs too: in `normalmap` (normals and depth of the morph)
    // and in the paper's `cylinder` (spans of the morph), at halfway yaws.
    let obj = Object::Statue;
    let a = asset(obj);
    let (w, h) = a.size();
    let (pos, e) = (glam::Vec3::new(2.0, 3.0, 1.5), 0.9);
    let lights = [spritewalk::frame::object_light(pos, e, glam::Vec3::ONE)];
    let truth_lights = [TruthLight { position: pos, intensity: e, color: glam::Vec3::ONE }];
    let err = |img: &spritewalk::color::LinearImage, t: &spritewalk::color::LinearImage| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (p, q) in img.data.iter().zip(&t.data) {
            if p[3] > 0.0 || q[3] > 0.0 {
                n += 1;
                sum += (0..3).map(|k| ((p[k] * p[3] - q[k] * q[3]) as f64).powi(2)).sum::<f64>();
            }
        }
        (sum / (3 * n.max(1)) as f64).sqrt()
    };
    for mode in [Mode::NormalMap, Mode::Cylinder] {
        let (mut near, mut morphed) = (0.0, 0.0);
        for k in [1.5, 6.5, 11.5] {
            let phi = yaw_of(k);
            let t = render_truth(obj, phi as f32, w, h, &truth_lights, 0.15, false, BAKE_SUPERSAMPLING);
            near += err(&spritewalk::frame::shade_sprite(&a, phi, &lights, 0.15, mode, false), &t);
            morphed += err(&spritewalk::frame::shade_sprite(&a, phi, &lights, 0.15, mode, true), &t);
        }
        println!("{}: lit RMSE nearest {:.4}, morph {:.4}", mode.name(), near / 3.0, morphed / 3.0);
        assert!(morphed < near, "{}: {morphed} vs {near}", mode.name());
    }
}

#[test]
fn without_depth_the_morph_is_a_cross_dissolve() {
    // The sphere's bake with the depth layer left out of `sprite.toml`.
    let dir = temp_root().join("sphere-no-depth");
    let _ = std::fs::remove_dir_all(&dir);
    bake_asset(Object::Sphere, &dir, VIEWS, 48).unwrap();
    let toml = dir.join("sprite.toml");
    let text = std::fs::read_to_string(&toml).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| !l.starts_with("depth")).collect();
    std::fs::write(&toml, kept.join("\n")).unwrap();
    let a = SpriteAsset::load(&dir).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!a.has_depth && a.has_normal);
    let phi = yaw_of(7.4);
    let b = Between::of(phi, VIEWS);
    assert!(matches!(morph::plan(&a, phi, 1, 200.0, true, &MorphParams::default()), Plan::CrossDissolve(_)));
    let v = morph::select(&a, phi, 1, 200.0, true);
    assert_eq!(*v, morph::cross_dissolve(&a.views[b.k0][1], &a.views[b.k1][1], b.frac));
    assert!(v.depth.is_none() && v.normal.is_some());
}

#[test]
fn the_morph_is_deterministic_for_any_thread_count() {
    // 128×320: large enough to be warped in parallel row ranges.
    let a = asset_at(Object::Column, 128);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| morph::select(&a, yaw_of(9.37), 0, f64::INFINITY, true).into_owned())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
    assert_eq!(one, run(7));
}

#[test]
fn the_morph_tends_to_the_reference_view_as_the_fraction_tends_to_0_or_1() {
    // No pop where `select` switches between the morph and a reference view: the morph's
    // difference to the reference shrinks with the fraction (linearly: texels move by
    // fraction × view spacing), both on the view k0 side and on the k1 side.
    let a = asset(Object::Statue);
    let p = MorphParams::default();
    let diff = |v: &View, r: &View| {
        let mut s = 0.0f64;
        for (x, y) in v.albedo.iter().zip(&r.albedo) {
            for c in 0..4 {
                let e = if c < 3 { x[c] * x[3] - y[c] * y[3] } else { x[3] - y[3] } as f64;
                s += e * e;
            }
        }
        (s / (4 * v.albedo.len()) as f64).sqrt()
    };
    let mut last = (f64::INFINITY, f64::INFINITY);
    for f in [0.1f32, 0.02, 0.002] {
        let near0 = diff(&morph::warp_between(&a, Between { k0: 4, k1: 5, frac: f }, 0, &p), &a.views[4][0]);
        let near1 = diff(&morph::warp_between(&a, Between { k0: 4, k1: 5, frac: 1.0 - f }, 0, &p), &a.views[5][0]);
        println!("fraction {f}: RMS difference to view 4 {near0:.5}, 1 − {f}: to view 5 {near1:.5}");
        assert!(near0 < last.0 * 0.5 && near1 < last.1 * 0.5, "{f}: {near0} {near1} after {last:?}");
        last = (near0, near1);
    }
    assert!(last.0 < 2e-3 && last.1 < 2e-3, "{last:?}");
}

/// A scene with one sprite of `a` at the origin, one light, and the camera distance at which
/// the sprite is 180 px tall in a 200×200 frame.
fn walk_scene(a: Arc<SpriteAsset>) -> (Scene, f64) {
    let mut scene = Scene::empty(WALK_SIZE.0, WALK_SIZE.1);
    // At distance D the sprite is focal·H/D pixels tall: choose the focal (the fov) for 180.
    let dist = 6.0;
    let focal = 180.0 * dist / a.height as f64;
    scene.camera.hfov_deg = (2.0 * (WALK_SIZE.0 as f64 / 2.0 / focal).atan()).to_degrees();
    scene.camera.eye_height = a.height as f64 * 0.55;
    scene.assets.push(a);
    scene.sprites.push(SpriteInstance { asset: 0, position: glam::DVec2::ZERO, yaw: 0.0, scale: 1.0 });
    // A light fixed in the world, for the lit modes (`unshaded` ignores it).
    scene.lights.push(Light {
        position: glam::DVec3::new(4.0, 3.0, 2.0),
        intensity: 0.9,
        color: glam::Vec3::ONE,
        falloff: Falloff::None,
    });
    (scene, dist)
}

const WALK_SIZE: (u32, u32) = (200, 200);

/// The camera at angle θ on a circle of radius `dist` around the origin, looking at it.
fn orbit_camera(scene: &Scene, dist: f64, theta: f64) -> Camera {
    let mut c = Camera::from_start(&scene.camera);
    c.position = glam::DVec2::new(dist * theta.sin(), dist * theta.cos());
    c.yaw = theta;
    c
}

/// RMS difference of two frames' 8-bit RGB.
fn frame_change(a: &[u8], b: &[u8]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (p, q) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        for k in 0..3 {
            let d = p[k] as f64 - q[k] as f64;
            sum += d * d;
        }
        n += 3;
    }
    (sum / n as f64).sqrt()
}

/// Over a full circle of the camera around the sprite in `steps` steps: per consecutive pair,
/// the RMS frame change; returns (largest, median).
fn walk_around(obj: Object, mode: Mode, morph: bool, steps: usize) -> (f64, f64) {
    let (scene, dist) = walk_scene(asset(obj));
    let mut r = Renderer::new(&scene);
    r.options.mode = Some(mode);
    r.options.morph = morph;
    let frame = |r: &mut Renderer, i: usize| {
        let cam = orbit_camera(&scene, dist, TAU * i as f64 / steps as f64);
        r.render(&scene, &cam, WALK_SIZE.0, WALK_SIZE.1).data().to_vec()
    };
    let first = frame(&mut r, 0);
    let mut prev = first.clone();
    let mut changes = Vec::with_capacity(steps);
    for i in 1..=steps {
        let cur = if i == steps { first.clone() } else { frame(&mut r, i) };
        changes.push(frame_change(&prev, &cur));
        prev = cur;
    }
    changes.sort_by(f64::total_cmp);
    (changes[steps - 1], changes[steps / 2])
}

#[test]
fn walking_around_a_sprite_morphing_never_pops() {
    // 0.5° steps: 45 frames between reference views.
    let steps = 720;
    for obj in [Object::Statue, Object::Tree] {
        let (near_max, near_med) = walk_around(obj, Mode::Unshaded, false, steps);
        let (morph_max, morph_med) = walk_around(obj, Mode::Unshaded, true, steps);
        println!(
            "{:7} largest frame change: nearest {near_max:.2}, morph {morph_max:.2} (median {near_med:.2} / {morph_med:.2})",
            obj.name()
        );
        assert!(morph_max < 0.5 * near_max, "{}: morph {morph_max} vs nearest {near_max}", obj.name());
    }
}

/// The numbers of `docs/morph.md`.
#[test]
#[ignore]
fn report_numbers() {
    for width in [64, 128] {
        println!("\n### {VIEWS} views, {width} px wide, at the 16 halfway yaws (k + ½)·22.5°\n");
        println!("| object | RMSE nearest | RMSE dissolve | RMSE morph | IoU nearest | IoU dissolve | IoU morph | min IoU morph |");
        println!("|---|---|---|---|---|---|---|---|");
        let yaws: Vec<f64> = (0..VIEWS).map(|k| yaw_of(k as f64 + 0.5)).collect();
        for obj in Object::ALL {
            let a = asset_at(obj, width);
            let [n, d, m] = accuracy(obj, &a, &yaws);
            println!(
                "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
                obj.name(),
                n.0,
                d.0,
                m.0,
                n.1,
                d.1,
                m.1,
                m.2
            );
        }
    }
    println!("\n### Walk-around, {}×{} frames, 720 steps of 0.5°\n", WALK_SIZE.0, WALK_SIZE.1);
    println!("| object | mode | largest change nearest | largest change morph | median nearest | median morph |");
    println!("|---|---|---|---|---|---|");
    for obj in Object::ALL {
        for mode in [Mode::Unshaded, Mode::Cylinder] {
            let (nm, nd) = walk_around(obj, mode, false, 720);
            let (mm, md) = walk_around(obj, mode, true, 720);
            println!("| {} | {} | {nm:.2} | {mm:.2} | {nd:.2} | {md:.2} |", obj.name(), mode.name());
        }
    }
}

/// Writes `docs/morph_compare.png`: per object, nearest | cross-dissolve | morph | truth at a
/// halfway yaw, 128 px wide views shown 2× over grey, labelled.
#[test]
#[ignore]
fn write_compare_picture() {
    let rows = [(Object::Statue, 2.5), (Object::Tree, 6.5)];
    let tiles: Vec<Vec<View>> = rows
        .iter()
        .map(|&(obj, x)| {
            let a = asset_at(obj, 128);
            let phi = yaw_of(x);
            let [n, d, m] = candidates(&a, phi);
            vec![n, d, m, truth(obj, &a, phi)]
        })
        .collect();
    let (zoom, gap, label_h) = (2, 6, 14);
    let tile_w = zoom * tiles.iter().flatten().map(|v| v.width).max().unwrap();
    let row_h: Vec<usize> = tiles.iter().map(|r| zoom * r.iter().map(|v| v.height).max().unwrap()).collect();
    let w = 4 * tile_w + 5 * gap;
    let h = label_h + row_h.iter().sum::<usize>() + (rows.len() + 1) * gap;
    let mut img = image::RgbaImage::from_pixel(w as u32, h as u32, image::Rgba([40, 40, 40, 255]));
    for (i, name) in ["nearest view", "cross-dissolve", "morph", "ray-cast truth"].iter().enumerate() {
        let x0 = gap + i * (tile_w + gap);
        for (k, ch) in name.bytes().enumerate() {
            let glyph = font8x8::legacy::BASIC_LEGACY[ch as usize];
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8 {
                    if bits >> gx & 1 == 1 {
                        img.put_pixel((x0 + 8 * k + gx) as u32, (gap + gy) as u32, image::Rgba([230, 230, 230, 255]));
                    }
                }
            }
        }
    }
    let mut y0 = gap + label_h;
    for (r, row) in tiles.iter().enumerate() {
        for (i, v) in row.iter().enumerate() {
            let x0 = gap + i * (tile_w + gap);
            for x in 0..zoom * v.width {
                for y in 0..zoom * v.height {
                    let p = v.albedo[v.idx(x / zoom, v.height - 1 - y / zoom)];
                    let bg = 0.18f32;
                    let e = |k: usize| {
                        spritewalk::color::to_u8(spritewalk::color::linear_to_srgb(p[k] * p[3] + bg * (1.0 - p[3])))
                    };
                    img.put_pixel((x0 + x) as u32, (y0 + y) as u32, image::Rgba([e(0), e(1), e(2), 255]));
                }
            }
        }
        y0 += row_h[r] + gap;
    }
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs").join("morph_compare.png");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    img.save(&out).unwrap();
    println!("wrote {}", out.display());
}

/// Minimum wall time of the morph of the column (256×640 at level 0) over repeated runs, per
/// level: a rough figure robust to a busy machine (the benches give the full statistics).
#[test]
#[ignore]
fn time_morph() {
    let committed = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sprites/column");
    let a = SpriteAsset::load(&committed).map(Arc::new).unwrap_or_else(|_| asset_at(Object::Column, 256));
    let p = MorphParams::default();
    let levels: usize = std::env::var("LEVELS").map_or(5, |v| v.parse().unwrap());
    for level in 0..levels {
        let b = Between { k0: 3, k1: 4, frac: 0.5 };
        let mut best = f64::INFINITY;
        for _ in 0..std::env::var("ITERS").map_or(30, |v| v.parse().unwrap()) {
            let t = std::time::Instant::now();
            let v = morph::warp_between(&a, b, level, &p);
            best = best.min(t.elapsed().as_secs_f64());
            std::hint::black_box(v);
        }
        let v = &a.views[3][level];
        println!("level {level} ({}x{}): {:.3} ms", v.width, v.height, best * 1e3);
    }
}

// ---------------------------------------------------------------------------------------------
// The morph budget (`RenderOptions::morph_budget`).

/// Twelve statues (64 px views) on a grid around the origin, each turned its own way, and the
/// camera 6 m out: a walk round them needs fresh morphs for every sprite in every frame.
fn grove_scene() -> (Scene, f64) {
    let (mut scene, dist) = walk_scene(asset(Object::Statue));
    scene.sprites = (0..12)
        .map(|i| SpriteInstance {
            asset: 0,
            position: glam::DVec2::new((i % 4) as f64 * 1.2 - 1.8, (i / 4) as f64 * 1.2 - 1.2),
            yaw: i as f64 * 0.7,
            scale: 1.0,
        })
        .collect();
    (scene, dist + 2.0)
}

/// Frames of a walk of `steps` 2° steps round the grove, then `hold` frames at its last camera,
/// by one renderer with `options`: each frame's bytes, morphed texels and stand-ins.
fn grove_walk(options: RenderOptions, steps: usize, hold: usize) -> Vec<(Vec<u8>, usize, usize)> {
    let (scene, dist) = grove_scene();
    let mut r = Renderer::new(&scene);
    r.options = options;
    (0..steps + hold)
        .map(|i| {
            let cam = orbit_camera(&scene, dist, (i.min(steps - 1) as f64 * 2.0).to_radians());
            let frame = r.render(&scene, &cam, WALK_SIZE.0, WALK_SIZE.1).data().to_vec();
            (frame, r.stats.morph_texels, r.stats.stand_ins)
        })
        .collect()
}

/// The exact frame (every morph made, a fresh renderer) at step `i` of `grove_walk`.
fn grove_exact(i: usize, morph: bool) -> Vec<u8> {
    let (scene, dist) = grove_scene();
    let mut r = Renderer::new(&scene);
    r.options.morph = morph;
    r.render(&scene, &orbit_camera(&scene, dist, (i as f64 * 2.0).to_radians()), WALK_SIZE.0, WALK_SIZE.1)
        .data()
        .to_vec()
}

#[test]
fn the_morph_budget_bounds_each_frame_and_a_still_camera_converges_to_the_exact_frame() {
    let a = asset(Object::Statue);
    // The largest morph: a full-resolution view.
    let one = a.views[0][0].width * a.views[0][0].height;
    let budgeted = RenderOptions { morph_budget: Some(1), ..RenderOptions::default() };
    let (steps, hold) = (16, 30);
    let walk = grove_walk(budgeted, steps, hold);
    // A budget of one texel: one morph a frame (the first costly one is always made).
    for (i, (_, texels, _)) in walk.iter().enumerate() {
        assert!(*texels <= one, "frame {i} morphed {texels} texels, more than one morph ({one})");
    }
    assert!(walk[..steps].iter().all(|w| w.2 > 0), "the walk deferred no morph in some frame");
    // Without the budget the same walk makes many morphs a frame (so the bound above can fail).
    let exact = grove_walk(RenderOptions::default(), steps, 0);
    assert!(exact.iter().any(|w| w.1 > 2 * one), "the exact walk never made more than two morphs a frame");
    assert!(exact.iter().all(|w| w.2 == 0), "no budget, yet stand-ins");
    // Without the morph cache the budget is off: what it made would be forgotten, and a still
    // camera would never see its morphs.
    let uncached = grove_walk(RenderOptions { morph_cache: false, ..budgeted }, 4, 0);
    assert!(uncached.iter().all(|w| w.2 == 0), "a budget without the morph cache");
    // Held still, the deferred morphs are made one a frame, and the frame becomes the exact one.
    let settled = walk.iter().position(|w| w.2 == 0).expect("the stand-ins never ran out");
    assert!(settled >= steps, "settled at frame {settled}, before the walk stopped");
    let still = grove_exact(steps - 1, true);
    assert!(walk[settled].0 == still, "the settled frame is not the exact one");
    assert!(walk.last().unwrap().0 == still, "the last frame is not the exact one");
}

#[test]
fn a_budgeted_walk_is_the_same_for_any_thread_count_and_nearer_the_exact_frames_than_the_nearest_views() {
    let budgeted = RenderOptions { morph_budget: Some(1), ..RenderOptions::default() };
    let steps = 16;
    let walks: Vec<Vec<(Vec<u8>, usize, usize)>> = [1, 2, 3]
        .iter()
        .map(|&n| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| grove_walk(budgeted, steps, 0))
        })
        .collect();
    assert!(walks[0] == walks[1] && walks[1] == walks[2], "the budgeted walk differs between thread counts");
    // Each stand-in is a view at least as near the sprite's yaw as the nearest reference view,
    // so over the walk the frames are nearer the exact ones than the nearest views' frames.
    let (mut budget_err, mut nearest_err) = (0.0, 0.0);
    for (i, (frame, _, _)) in walks[0].iter().enumerate() {
        let exact = grove_exact(i, true);
        budget_err += frame_change(frame, &exact);
        nearest_err += frame_change(&grove_exact(i, false), &exact);
    }
    println!(
        "mean RMS difference from the exact frames: budget {:.3}, nearest views {:.3}",
        budget_err / steps as f64,
        nearest_err / steps as f64
    );
    assert!(budget_err > 0.0, "the budget changed no frame");
    assert!(budget_err < nearest_err, "budget {budget_err} against nearest {nearest_err}");
}

/// The picture of the README's morph budget: a frame of the default scene's orbit (1280×720,
/// cropped to its centre), exact, under the walkthrough's budget, and from the nearest views,
/// and the budget's difference from the exact frame, times 4.
#[test]
#[ignore]
fn write_budget_picture() {
    use spritewalk::timedemo::{camera_at, Path};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/default.toml");
    let scene = spritewalk::scene::load(&path).unwrap();
    let (w, h, at) = (1280, 720, 30);
    let walk = |options: RenderOptions| {
        let mut r = Renderer::new(&scene);
        r.options = options;
        let mut pm = tiny_skia::Pixmap::new(w, h).unwrap();
        for i in 0..=at {
            r.render_into(&scene, &camera_at(&scene, Path::Orbit, i), &mut pm);
        }
        println!("frame {at}: {} stand-ins", r.stats.stand_ins);
        pm
    };
    let budget = Some(spritewalk::budget::DEFAULT_MORPH_BUDGET);
    let exact = walk(RenderOptions::default());
    let budgeted = walk(RenderOptions { morph_budget: budget, ..RenderOptions::default() });
    let nearest = walk(RenderOptions { morph: false, ..RenderOptions::default() });
    let (cw, ch, x0, y0) = (w / 2, h / 2, w / 4, h / 3);
    let gap = 4;
    let mut out = tiny_skia::Pixmap::new(2 * cw + 3 * gap, 2 * ch + 3 * gap).unwrap();
    out.fill(tiny_skia::Color::from_rgba8(40, 40, 40, 255));
    let px = |pm: &tiny_skia::Pixmap, x: u32, y: u32| pm.pixel(x, y).unwrap();
    let diff = |x: u32, y: u32| {
        let (a, b) = (px(&budgeted, x, y), px(&exact, x, y));
        let d = |p: u8, q: u8| (p.abs_diff(q) as u32 * 4).min(255) as u8;
        tiny_skia::PremultipliedColorU8::from_rgba(
            d(a.red(), b.red()),
            d(a.green(), b.green()),
            d(a.blue(), b.blue()),
            255,
        )
        .unwrap()
    };
    type Panel<'a> = (&'a str, Box<dyn Fn(u32, u32) -> tiny_skia::PremultipliedColorU8 + 'a>);
    let panels: [Panel; 4] = [
        ("exact: every morph made", Box::new(|x, y| px(&exact, x, y))),
        ("the walkthrough's budget", Box::new(|x, y| px(&budgeted, x, y))),
        ("nearest reference views", Box::new(|x, y| px(&nearest, x, y))),
        ("budget minus exact, x4", Box::new(diff)),
    ];
    let ow = out.width();
    for (i, (label, get)) in panels.iter().enumerate() {
        let (ox, oy) = (gap + (i as u32 % 2) * (cw + gap), gap + (i as u32 / 2) * (ch + gap));
        let data = out.pixels_mut();
        for y in 0..ch {
            for x in 0..cw {
                data[((oy + y) * ow + ox + x) as usize] = get(x0 + x, y0 + y);
            }
        }
        spritewalk::hud::panel(
            &mut out,
            (ox + 4) as f32,
            (oy + 4) as f32,
            8.0 + spritewalk::hud::text_width(label, 2) as f32,
            24.0,
            170,
        );
        spritewalk::hud::draw_text(&mut out, (ox + 8) as i32, (oy + 8) as i32, label, 2, [240, 240, 240]);
    }
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs").join("budget_compare.png");
    out.save_png(&file).unwrap();
    println!("wrote {}", file.display());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 24, ..Default::default() })]

    /// Random walks round the grove (each step a random turn of the camera about the grove,
    /// and a random distance), random budgets and modes: every frame makes at most one morph
    /// past its budget; held still, the stand-ins only fall, all are gone within a frame a
    /// sprite, and the frame is then the exact one.
    #[test]
    fn under_any_budget_a_still_camera_settles_on_the_exact_frame(
        turns in proptest::collection::vec(-6.0f64..6.0, 1..8),
        far in 0.0f64..4.0,
        budget in 1usize..20_000,
        hull in proptest::bool::ANY,
    ) {
        let (scene, dist) = grove_scene();
        let mode = if hull { Mode::Hull } else { Mode::Cylinder };
        let one = scene.assets[0].views[0][0].width * scene.assets[0].views[0][0].height;
        let mut r = Renderer::new(&scene);
        r.options = RenderOptions { mode: Some(mode), morph_budget: Some(budget), ..RenderOptions::default() };
        let mut theta = 0.0f64;
        let frame = |r: &mut Renderer, theta: f64| {
            let cam = orbit_camera(&scene, dist + far, theta.to_radians());
            let f = r.render(&scene, &cam, WALK_SIZE.0, WALK_SIZE.1).data().to_vec();
            proptest::prop_assert!(r.stats.morph_texels <= budget.max(one), "{} texels", r.stats.morph_texels);
            Ok((f, r.stats.stand_ins))
        };
        for t in &turns {
            theta += t;
            frame(&mut r, theta)?;
        }
        let mut last = usize::MAX;
        let mut settled = None;
        for _ in 0..=scene.sprites.len() {
            let (f, waiting) = frame(&mut r, theta)?;
            proptest::prop_assert!(waiting <= last, "the stand-ins rose from {last} to {waiting} while still");
            last = waiting;
            if waiting == 0 {
                settled = Some(f);
                break;
            }
        }
        let settled = settled.ok_or_else(|| proptest::test_runner::TestCaseError::fail("never settled"))?;
        let mut exact = Renderer::new(&scene);
        exact.options.mode = Some(mode);
        let cam = orbit_camera(&scene, dist + far, theta.to_radians());
        proptest::prop_assert!(settled == exact.render(&scene, &cam, WALK_SIZE.0, WALK_SIZE.1).data(), "settled, but not on the exact frame");
    }
}
