//! Numerical stability under degenerate geometry (issue 7): property tests that try hard to
//! break the frame path, and the frame sizes and loads a window or a timedemo can ask for.
//!
//! Scenes are built in code from synthetic assets (made once per test binary): a normal 24×48
//! sprite with normal and depth layers, a 1×1 sprite, a 1×40 single-pixel column, a fully
//! transparent one, a speckled one (empty columns, one-texel spans, partial alpha) and a wide,
//! flat one without layers. The degenerate cases are drawn often: lights on rim points, on the
//! axis, straight overhead, at the eye and inside supports; intensities 0, 1e6 and 1e9; the
//! camera on a sprite's axis and inside a support; coordinates up to ±1e6; fields of view from
//! 1° to 179°; sprites touching the near plane and wider than the screen; 0 and 64 lights.
//!
//! Seeds are fixed so that the suite is reproducible; `STABILITY_SEED=random` (or a number)
//! and `STABILITY_CASES=N` explore further.

mod common;

use common::{temp_dir, write_sprite};
use glam::{DVec2, DVec3, Vec3};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use spritewalk::asset::SpriteAsset;
use spritewalk::background::{Panorama, TiledTexture};
use spritewalk::camera::{Camera, NEAR};
use spritewalk::cull::Billboard;
use spritewalk::frame::{mip_level, relative_lights, shade_sprite, Renderer};
use spritewalk::morph::Between;
use spritewalk::scene::{Falloff, Light, Scene, Shading, SpriteInstance};
use spritewalk::shade::basic::rotate_yaw;
use spritewalk::shade::cylinder::column_geometry;
use spritewalk::shade::support::{rim_components, rim_points};
use spritewalk::shade::{Facing, Mode, ShadeLight, SupportMaps};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Instant;
use tiny_skia::Pixmap;

// ---------------------------------------------------------------------------------------------
// Fixture: synthetic assets, made once per test binary.

/// Indices into `Fixture::sprites`.
const NORMAL: usize = 0;
const PIXEL: usize = 1;
const COLUMN: usize = 2;
const EMPTY: usize = 3;
const SPECKLE: usize = 4;
const WIDE: usize = 5;
const ASSETS: usize = 6;

struct Fixture {
    sprites: Vec<Arc<SpriteAsset>>,
    ground: image::RgbaImage,
    panorama: Arc<Panorama>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = temp_dir("stability-assets");
        write_sprite(&dir.join("normal"), 24, 48, 8, true);
        write_sprite(&dir.join("pixel"), 1, 1, 4, true);
        write_sprite(&dir.join("column"), 1, 40, 3, true);
        write_custom(&dir.join("empty"), 0.5, 2.0, 16, 32, 4, true, |_, _, _| [0; 4]);
        write_custom(&dir.join("speckle"), 0.4, 1.5, 9, 17, 5, true, |k, x, y| {
            // Column kinds: empty, one opaque texel, a partial-alpha run, a full run.
            let h = (x as usize * 7 + k * 3) % 4;
            let a = match h {
                0 => 0,
                1 if y == (x * 5 + 3) % 17 => 255,
                1 => 0,
                2 if y % 3 != 0 => (40 + 50 * (y % 4)) as u8,
                2 => 0,
                _ => 255,
            };
            [30 + 20 * k as u8, 200, (x * 25) as u8, a]
        });
        write_custom(&dir.join("wide"), 4.0, 1.5, 64, 12, 2, false, |k, x, y| {
            let s = (x as f32 + 0.5) / 32.0 - 1.0;
            let t = (y as f32 + 0.5) / 6.0 - 1.0;
            let r = s * s + t * t;
            let a = if r < 0.8 {
                255
            } else if r < 1.0 {
                120
            } else {
                0
            };
            [250, 100 + 60 * k as u8, 20, a]
        });
        let sprites = ["normal", "pixel", "column", "empty", "speckle", "wide"]
            .iter()
            .map(|n| Arc::new(SpriteAsset::load(&dir.join(n)).expect("synthetic asset loads")))
            .collect();
        let ground = image::RgbaImage::from_fn(8, 8, |x, y| {
            let v = if (x + y) % 2 == 0 { 60 } else { 190 };
            image::Rgba([v, (x * 30) as u8, (y * 30) as u8, 255])
        });
        let pano = image::RgbaImage::from_fn(64, 32, |x, y| image::Rgba([(x * 4) as u8, (y * 8) as u8, 150, 255]));
        Fixture { sprites, ground, panorama: Arc::new(Panorama::from_image(&pano, 0.5, 90f32.to_radians())) }
    })
}

/// Writes a sprite asset whose albedo texel (x, y) of view k (top row first) is `px(k, x, y)`,
/// with constant normal and depth layers of the same coverage when `layers`.
#[allow(clippy::too_many_arguments)]
fn write_custom(
    dir: &Path,
    radius: f64,
    height: f64,
    w: u32,
    h: u32,
    views: usize,
    layers: bool,
    px: impl Fn(usize, u32, u32) -> [u8; 4],
) {
    std::fs::create_dir_all(dir).unwrap();
    let mut toml = format!("radius = {radius}\nheight = {height}\nviews = {views}\nalbedo = \"albedo_{{k:02}}.png\"\n");
    if layers {
        toml += &format!(
            "normal = \"normal_{{k:02}}.png\"\ndepth = \"depth_{{k:02}}.png\"\ndepth_range = [{}, {radius}]\n",
            -radius
        );
    }
    std::fs::write(dir.join("sprite.toml"), toml).unwrap();
    for k in 0..views {
        let a = image::RgbaImage::from_fn(w, h, |x, y| image::Rgba(px(k, x, y)));
        a.save(dir.join(format!("albedo_{k:02}.png"))).unwrap();
        if layers {
            let n = image::RgbaImage::from_fn(w, h, |x, y| image::Rgba([128, 128, 255, px(k, x, y)[3]]));
            n.save(dir.join(format!("normal_{k:02}.png"))).unwrap();
            let d = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, _| {
                image::Luma([(x * 65535 / w.max(1)) as u16])
            });
            d.save(dir.join(format!("depth_{k:02}.png"))).unwrap();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Test configuration.

fn config(cases: u32) -> ProptestConfig {
    let rng_seed = match std::env::var("STABILITY_SEED") {
        Ok(s) if s == "random" => RngSeed::Random,
        Ok(s) => RngSeed::Fixed(s.parse().expect("STABILITY_SEED is `random` or a number")),
        Err(_) => RngSeed::Fixed(0x5717_ab1e),
    };
    let cases = std::env::var("STABILITY_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(cases);
    ProptestConfig {
        cases,
        rng_seed,
        failure_persistence: None,
        max_shrink_iters: 512,
        max_global_rejects: cases.max(1024),
        ..ProptestConfig::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Scenes as data, placed relative to the camera so that huge coordinates stay meaningful.

/// Where a sprite stands.
#[derive(Clone, Debug)]
enum Place {
    /// Offsets along the camera's right and forward axes.
    Ahead { right: f64, fwd: f64 },
    /// The camera exactly on the sprite's axis (the facing is undefined).
    OnAxis,
    /// The camera inside the support, at `frac` of its radius from the axis.
    Inside { angle: f64, frac: f64 },
    /// The billboard straddling the near plane: base `depth` ahead, `side` radii to the right.
    NearPlane { side: f64, depth: f64 },
    /// Anywhere (up to ±1e6 from the origin).
    Absolute(DVec2),
}

#[derive(Clone, Debug)]
struct SpriteSpec {
    asset: usize,
    place: Place,
    yaw: f64,
    scale: f64,
}

/// Where a light is.
#[derive(Clone, Debug)]
enum LightAt {
    /// On rim component `j` (of the level-0 map) of a sprite's support, plus `eps` on each axis.
    Rim { sprite: usize, j: usize, upper: bool, eps: f64 },
    /// On a sprite's axis at `y` heights of the support.
    Axis { sprite: usize, y: f64 },
    /// Straight above a sprite's support, `dy` metres above its top.
    Overhead { sprite: usize, dy: f64 },
    /// At the eye, plus `eps`.
    Eye { eps: f64 },
    /// Inside a sprite's support: angle, fraction of the radius, fraction of the height.
    Inside { sprite: usize, angle: f64, r: f64, y: f64 },
    /// Camera-relative: right, up, forward.
    Free(DVec3),
    /// Anywhere (up to ±1e6 from the origin).
    Absolute(DVec3),
}

#[derive(Clone, Debug)]
struct LightSpec {
    at: LightAt,
    intensity: f32,
    color: [f32; 3],
    inverse_square: bool,
}

#[derive(Clone, Debug)]
struct Case {
    camera: Camera,
    sprites: Vec<SpriteSpec>,
    lights: Vec<LightSpec>,
    mode: Mode,
    ambient: f32,
    /// Ground texture tile (metres), or a plain ground.
    tile: Option<f64>,
    panorama: bool,
    size: (u32, u32),
}

/// A resolved scene: positions in the world.
struct Built {
    scene: Scene,
    camera: Camera,
}

impl Case {
    fn build(&self) -> Built {
        let f = fixture();
        let cam = self.camera;
        let (fwd, right) = (cam.forward(), cam.right());
        let sprites: Vec<SpriteInstance> = self
            .sprites
            .iter()
            .map(|s| {
                let r = f.sprites[s.asset].radius as f64 * s.scale;
                let position = match s.place {
                    Place::Ahead { right: x, fwd: z } => cam.position + right * x + fwd * z,
                    Place::OnAxis => cam.position,
                    Place::Inside { angle, frac } => cam.position - DVec2::new(angle.cos(), angle.sin()) * (frac * r),
                    Place::NearPlane { side, depth } => cam.position + fwd * depth + right * (side * r),
                    Place::Absolute(p) => p,
                };
                SpriteInstance { asset: s.asset, position, yaw: s.yaw, scale: s.scale }
            })
            .collect();
        let eye = cam.eye();
        let support = |i: usize| {
            let s = &sprites[i % sprites.len()];
            let a = &f.sprites[s.asset];
            (s, a, a.radius as f64 * s.scale, a.height as f64 * s.scale)
        };
        let lights = self
            .lights
            .iter()
            .map(|l| {
                let position = match l.at {
                    _ if sprites.is_empty() && !matches!(l.at, LightAt::Free(_) | LightAt::Absolute(_)) => eye,
                    LightAt::Rim { sprite, j, upper, eps } => {
                        let (s, a, r, h) = support(sprite);
                        let m = rim_components(a.map_resolution);
                        let ang = TAU * (j % m) as f64 / m as f64;
                        let y = if upper { h } else { 0.0 };
                        DVec3::new(s.position.x + r * ang.cos(), y, s.position.y + r * ang.sin()) + DVec3::splat(eps)
                    }
                    LightAt::Axis { sprite, y } => {
                        let (s, _, _, h) = support(sprite);
                        DVec3::new(s.position.x, y * h, s.position.y)
                    }
                    LightAt::Overhead { sprite, dy } => {
                        let (s, _, _, h) = support(sprite);
                        DVec3::new(s.position.x, h + dy, s.position.y)
                    }
                    LightAt::Eye { eps } => eye + DVec3::splat(eps),
                    LightAt::Inside { sprite, angle, r: fr, y } => {
                        let (s, _, r, h) = support(sprite);
                        let p = s.position + DVec2::new(angle.cos(), angle.sin()) * (fr * r);
                        DVec3::new(p.x, y * h, p.y)
                    }
                    LightAt::Free(d) => DVec3::new(
                        cam.position.x + right.x * d.x + fwd.x * d.z,
                        d.y,
                        cam.position.y + right.y * d.x + fwd.y * d.z,
                    ),
                    LightAt::Absolute(p) => p,
                };
                Light {
                    position,
                    intensity: l.intensity,
                    color: Vec3::from_array(l.color),
                    falloff: if l.inverse_square { Falloff::InverseSquare } else { Falloff::None },
                }
            })
            .collect();
        let mut scene = Scene::empty(self.size.0, self.size.1);
        scene.assets = f.sprites.clone();
        scene.sprites = sprites;
        scene.lights = lights;
        scene.shading = Shading { mode: self.mode, ambient: self.ambient };
        scene.ground = self.tile.map(|t| Arc::new(TiledTexture::from_image(&f.ground, t as f32)));
        scene.panorama = self.panorama.then(|| f.panorama.clone());
        Built { scene, camera: cam }
    }
}

impl Built {
    fn render(&self) -> Pixmap {
        Renderer::new(&self.scene).render(&self.scene, &self.camera, self.scene.width, self.scene.height)
    }
}

// ---------------------------------------------------------------------------------------------
// Strategies, with the degenerate values drawn often.

fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        1 => Just(0.0),
        1 => Just(FRAC_PI_2),
        1 => Just(PI),
        1 => Just(-PI),
        1 => Just(TAU),
        6 => -20.0..20.0f64,
    ]
}

fn huge() -> impl Strategy<Value = f64> {
    prop_oneof![Just(1e6), Just(-1e6), -1e6..1e6f64, -20.0..20.0f64]
}

fn world_point() -> impl Strategy<Value = DVec2> {
    prop_oneof![
        3 => (-20.0..20.0f64, -20.0..20.0f64).prop_map(|(x, z)| DVec2::new(x, z)),
        1 => Just(DVec2::ZERO),
        2 => (huge(), huge()).prop_map(|(x, z)| DVec2::new(x, z)),
    ]
}

fn hfov() -> impl Strategy<Value = f64> {
    prop_oneof![1 => Just(1.0f64), 1 => Just(179.0f64), 1 => Just(70.0f64), 3 => 1.0..179.0f64]
        .prop_map(f64::to_radians)
}

fn camera() -> impl Strategy<Value = Camera> {
    (
        world_point(),
        prop_oneof![3 => Just(1.6), 1 => Just(1e-3), 1 => 1e-3..10.0f64],
        angle(),
        hfov(),
        prop_oneof![3 => Just(0.0), 1 => -1.5..1.5f64],
    )
        .prop_map(|(position, eye_height, yaw, hfov, pitch)| Camera { position, eye_height, yaw, hfov, pitch })
}

fn place() -> impl Strategy<Value = Place> {
    prop_oneof![
        5 => (-10.0..10.0f64, -2.0..30.0f64).prop_map(|(right, fwd)| Place::Ahead { right, fwd }),
        1 => Just(Place::OnAxis),
        1 => (angle(), prop_oneof![Just(0.0), Just(1e-12), Just(1e-9), Just(1.0), 0.0..1.0f64])
            .prop_map(|(angle, frac)| Place::Inside { angle, frac }),
        1 => (-1.5..1.5f64, prop_oneof![Just(NEAR), Just(NEAR + 1e-9), Just(NEAR - 1e-9), 0.0..0.5f64])
            .prop_map(|(side, depth)| Place::NearPlane { side, depth }),
        1 => world_point().prop_map(Place::Absolute),
    ]
}

fn scale() -> impl Strategy<Value = f64> {
    prop_oneof![4 => Just(1.0), 4 => 0.05..3.0f64, 1 => Just(1e-6), 1 => 10.0..200.0f64]
}

fn sprite_spec() -> impl Strategy<Value = SpriteSpec> {
    (0..ASSETS, place(), angle(), scale()).prop_map(|(asset, place, yaw, scale)| SpriteSpec {
        asset,
        place,
        yaw,
        scale,
    })
}

fn eps() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1e-30), Just(1e-20), Just(1e-12), Just(1e-6), Just(1e-3)]
}

fn light_at() -> impl Strategy<Value = LightAt> {
    prop_oneof![
        2 => (0..8usize, 0..512usize, any::<bool>(), eps()).prop_map(|(sprite, j, upper, eps)| LightAt::Rim { sprite, j, upper, eps }),
        1 => (0..8usize, prop_oneof![Just(0.0), Just(0.5), Just(1.0), 0.0..1.5f64]).prop_map(|(sprite, y)| LightAt::Axis { sprite, y }),
        1 => (0..8usize, prop_oneof![Just(0.0), 0.0..10.0f64]).prop_map(|(sprite, dy)| LightAt::Overhead { sprite, dy }),
        1 => eps().prop_map(|eps| LightAt::Eye { eps }),
        1 => (0..8usize, angle(), 0.0..1.0f64, 0.0..1.0f64).prop_map(|(sprite, angle, r, y)| LightAt::Inside { sprite, angle, r, y }),
        3 => (-10.0..10.0f64, -1.0..8.0f64, -5.0..20.0f64).prop_map(|(x, y, z)| LightAt::Free(DVec3::new(x, y, z))),
        1 => (huge(), -10.0..1e6f64, huge()).prop_map(|(x, y, z)| LightAt::Absolute(DVec3::new(x, y, z))),
    ]
}

fn intensity() -> impl Strategy<Value = f32> {
    prop_oneof![1 => Just(0.0f32), 1 => Just(1e6f32), 1 => Just(1e9f32), 1 => Just(1.0f32), 4 => 0.0..2.0f32]
}

fn colour() -> impl Strategy<Value = [f32; 3]> {
    prop_oneof![3 => [0.0..1.0f32, 0.0..1.0f32, 0.0..1.0f32], 1 => Just([1.0; 3]), 1 => Just([1e6; 3])]
}

fn light_spec() -> impl Strategy<Value = LightSpec> {
    (light_at(), intensity(), colour(), prop::bool::weighted(0.3))
        .prop_map(|(at, intensity, color, inverse_square)| LightSpec { at, intensity, color, inverse_square })
}

fn light_count() -> impl Strategy<Value = usize> {
    prop_oneof![2 => Just(0usize), 6 => 1..8usize, 1 => Just(64usize)]
}

fn any_case() -> impl Strategy<Value = Case> {
    (
        camera(),
        prop::collection::vec(sprite_spec(), 0..7),
        light_count().prop_flat_map(|n| prop::collection::vec(light_spec(), n)),
        prop::sample::select(Mode::ALL.to_vec()),
        prop_oneof![Just(0.0f32), Just(0.15f32), 0.0..1.0f32, Just(1e3f32)],
        prop_oneof![Just(None), Just(Some(4.0)), (1e-3..10.0f64).prop_map(Some)],
        any::<bool>(),
        prop_oneof![8 => Just((48u32, 32u32)), 1 => Just((1u32, 1u32)), 1 => (1..64u32, 1..64u32)],
    )
        .prop_map(|(camera, sprites, lights, mode, ambient, tile, panorama, size)| Case {
            camera,
            sprites,
            lights,
            mode,
            ambient,
            tile,
            panorama,
            size,
        })
}

// ---------------------------------------------------------------------------------------------
// Checks.

/// Every pixel of a frame is opaque (the background is): alpha 255 everywhere.
fn check_opaque(pm: &Pixmap) -> Result<(), TestCaseError> {
    for (i, px) in pm.data().chunks_exact(4).enumerate() {
        prop_assert_eq!(px[3], 255, "pixel {} of {}x{} is {:?}", i, pm.width(), pm.height(), px);
    }
    Ok(())
}

/// Every value of a shaded image is finite, colour ≥ 0 and alpha in 0..=1.
fn check_linear(img: &spritewalk::color::LinearImage, what: &str) -> Result<(), TestCaseError> {
    for (i, p) in img.data.iter().enumerate() {
        prop_assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0) && p[3] <= 1.0, "{}: texel {} is {:?}", what, i, p);
    }
    Ok(())
}

/// Per-channel absolute differences of two frames of the same size.
fn diffs(a: &Pixmap, b: &Pixmap) -> Vec<u8> {
    assert_eq!((a.width(), a.height()), (b.width(), b.height()));
    a.data().iter().zip(b.data()).map(|(x, y)| x.abs_diff(*y)).collect()
}

fn max_diff(a: &Pixmap, b: &Pixmap) -> u8 {
    diffs(a, b).into_iter().max().unwrap_or(0)
}

/// Pixels of `b` that differ by more than `tol` in some channel from `a` at the same pixel and
/// at each of its 8 neighbours: what a sub-pixel displacement of `a` does not explain.
fn unexplained(a: &Pixmap, b: &Pixmap, tol: u8) -> Vec<(u32, u32)> {
    let (w, h) = (a.width() as i64, a.height() as i64);
    let px = |pm: &Pixmap, x: i64, y: i64| {
        let i = 4 * (y * w + x) as usize;
        <[u8; 4]>::try_from(&pm.data()[i..i + 4]).unwrap()
    };
    let close = |p: [u8; 4], q: [u8; 4]| p.iter().zip(q).all(|(u, v)| u.abs_diff(v) <= tol);
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let q = px(b, x, y);
            let near = (-1..=1).any(|dy| {
                (-1..=1).any(|dx| {
                    let (nx, ny) = (x + dx, y + dy);
                    (0..w).contains(&nx) && (0..h).contains(&ny) && close(px(a, nx, ny), q)
                })
            });
            if !near {
                out.push((x as u32, y as u32));
            }
        }
    }
    out
}

/// How many of `pixels` are left after removing the two rows or columns holding most of them.
fn off_two_lines(pixels: &[(u32, u32)]) -> usize {
    let mut left: Vec<(u32, u32)> = pixels.to_vec();
    for _ in 0..2 {
        let mut lines: std::collections::BTreeMap<(bool, u32), usize> = Default::default();
        for &(x, y) in &left {
            *lines.entry((false, x)).or_default() += 1;
            *lines.entry((true, y)).or_default() += 1;
        }
        let Some((&(row, at), _)) = lines.iter().max_by_key(|(_, &n)| n) else { break };
        left.retain(|&(x, y)| if row { y != at } else { x != at });
    }
    left.len()
}

/// The lights of a sprite in its object frame at scale 1 (what `shade_sprite` takes).
fn object_lights(scene: &Scene, s: &SpriteInstance) -> Vec<ShadeLight> {
    let (sin, cos) = (-s.yaw as f32).sin_cos();
    relative_lights(scene, s.position)
        .into_iter()
        .map(|l| ShadeLight { position: rotate_yaw(l.position, sin, cos) / s.scale as f32, ..l })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Properties.

proptest! {
    #![proptest_config(config(4096))]

    /// Random scenes with the degenerate cases drawn often: the frame is opaque and the same
    /// from a fresh and a warm renderer; lights of intensity 0 change no byte; every mode's
    /// shaded image of every sprite (at its viewing yaw, with its lights) is finite and ≥ 0.
    #[test]
    fn frames_and_shading_stay_finite(case in any_case()) {
        let b = case.build();
        let mut r = Renderer::new(&b.scene);
        let (w, h) = case.size;
        let first = r.render(&b.scene, &b.camera, w, h);
        check_opaque(&first)?;
        let warm = r.render(&b.scene, &b.camera, w, h);
        prop_assert!(first.data() == warm.data(), "a warm renderer (cached maps) draws a different frame");
        let mut lit = Built { scene: b.scene.clone(), camera: b.camera };
        lit.scene.lights.retain(|l| l.intensity > 0.0);
        if lit.scene.lights.len() != b.scene.lights.len() {
            prop_assert!(lit.render().data() == first.data(), "lights of intensity 0 changed the frame");
        }
        let proj = b.camera.projection(w, h);
        for s in &b.scene.sprites {
            let asset = &b.scene.assets[s.asset];
            let (rad, hgt) = (asset.radius as f64 * s.scale, asset.height as f64 * s.scale);
            let Some(bb) = Billboard::new(&proj, s.position, rad, hgt, true) else { continue };
            let lights = object_lights(&b.scene, s);
            for mode in Mode::ALL {
                let img = shade_sprite(asset, bb.yaw - s.yaw, &lights, case.ambient, mode, true);
                check_linear(&img, mode.name())?;
            }
        }
    }
}

proptest! {
    #![proptest_config(config(2048))]

    /// One renderer drawing a scene and then the scene changed (sprites moved and given other
    /// assets, other lights, mode, camera and size) draws what a fresh renderer draws: its
    /// caches (support maps per sprite and mip level, buffers) never go stale.
    #[test]
    fn a_warm_renderer_draws_what_a_fresh_one_draws(
        first in prop_oneof![any_case(), calm_case(Mode::ALL.to_vec())],
        assets in prop::collection::vec(0..ASSETS, 7),
        moves in prop::collection::vec(prop_oneof![Just(DVec2::ZERO), (-1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, z)| DVec2::new(x, z))], 7),
        lights in prop_oneof![Just(None), light_count().prop_flat_map(|n| prop::collection::vec(light_spec(), n)).prop_map(Some)],
        mode in prop::sample::select(Mode::ALL.to_vec()),
        camera in prop_oneof![Just(None), camera().prop_map(Some)],
        size in prop_oneof![Just((48u32, 32u32)), (1..64u32, 1..64u32)],
    ) {
        let a = first.build();
        let mut then = first.clone();
        for (i, s) in then.sprites.iter_mut().enumerate() {
            s.asset = assets[i];
        }
        if let Some(l) = lights {
            then.lights = l;
        }
        then.mode = mode;
        then.camera = camera.unwrap_or(first.camera);
        then.size = size;
        let mut b = then.build();
        for (s, d) in b.scene.sprites.iter_mut().zip(&moves) {
            s.position += *d;
        }
        let mut r = Renderer::new(&a.scene);
        r.render(&a.scene, &a.camera, first.size.0, first.size.1);
        let warm = r.render(&b.scene, &b.camera, size.0, size.1);
        let fresh = b.render();
        prop_assert!(warm.data() == fresh.data(), "the warm renderer's frame differs from a fresh one's");
    }
}

/// A light in a sprite's object frame (scale 1), at the singular points of each mode.
#[derive(Clone, Debug)]
enum ObjectLight {
    /// On rim component j exactly (f32), plus eps on each axis.
    Rim { j: usize, upper: bool, eps: f32 },
    /// The support's centre (flat's light point), plus eps.
    Centre { eps: f32 },
    /// A texel's 3D point of the shaded view (normalmap's light point), plus eps.
    Texel { c: usize, r: usize, eps: f32 },
    /// Anywhere near.
    Free(Vec3),
}

fn object_eps() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0f32), Just(1e-38f32), Just(1e-30f32), Just(1e-20f32), Just(1e-7f32), Just(1e-3f32)]
}

fn object_light() -> impl Strategy<Value = (ObjectLight, f32, [f32; 3], bool)> {
    (
        prop_oneof![
            3 => (0..4096usize, any::<bool>(), object_eps()).prop_map(|(j, upper, eps)| ObjectLight::Rim { j, upper, eps }),
            1 => object_eps().prop_map(|eps| ObjectLight::Centre { eps }),
            2 => (0..64usize, 0..64usize, object_eps()).prop_map(|(c, r, eps)| ObjectLight::Texel { c, r, eps }),
            2 => (-5.0..5.0f32, -1.0..5.0f32, -5.0..5.0f32).prop_map(|(x, y, z)| ObjectLight::Free(Vec3::new(x, y, z))),
        ],
        intensity(),
        colour(),
        any::<bool>(),
    )
}

proptest! {
    #![proptest_config(config(4096))]

    /// The shading model alone, lights at exactly the points where a light vector is 0/0 or
    /// E/0 (rim components, the centre, texel points), with denormal offsets and 1e9
    /// intensities: every mode gives finite values ≥ 0.
    #[test]
    fn shading_at_singular_points_is_finite(
        asset in 0..ASSETS,
        yaw in angle(),
        lights in prop::collection::vec(object_light(), 0..10),
        ambient in prop_oneof![Just(0.0f32), 0.0..1.0f32, Just(1e3f32)],
    ) {
        let a = &fixture().sprites[asset];
        let m = rim_components(a.map_resolution);
        let view = &a.views[Between::of(yaw, a.view_count()).nearest()][0];
        let facing = Facing::from_yaw(yaw as f32);
        let lights: Vec<ShadeLight> = lights
            .iter()
            .map(|(at, intensity, color, inverse_square)| {
                let position = match *at {
                    ObjectLight::Rim { j, upper, eps } => {
                        let (pu, pl) = rim_points(j % m, m, a.radius, a.height);
                        (if upper { pu } else { pl }) + Vec3::splat(eps)
                    }
                    ObjectLight::Centre { eps } => Vec3::new(0.0, a.height / 2.0, 0.0) + Vec3::splat(eps),
                    ObjectLight::Texel { c, r, eps } => {
                        let (c, r) = (c % view.width, r % view.height);
                        let x = ((c as f32 + 0.5) / view.width as f32) * 2.0 * a.radius - a.radius;
                        let h = (r as f32 + 0.5) / view.height as f32 * a.height;
                        let d = view.depth.as_ref().map_or(0.0, |d| d[view.idx(c, r)]);
                        facing.t * x + Vec3::Y * h - facing.n * d + Vec3::splat(eps)
                    }
                    ObjectLight::Free(p) => p,
                };
                ShadeLight { position, intensity: *intensity, color: Vec3::from_array(*color), inverse_square: *inverse_square }
            })
            .collect();
        // The maps themselves (eq. 1–2, §3.2): no light vector may be NaN or infinite, even
        // where eq. 7's clamp would hide it.
        for literal in [false, true] {
            let mut maps = SupportMaps::new(m, a.radius, a.height, literal);
            maps.update(&lights);
            for j in 0..m {
                for (i, v) in maps.component(j).iter().enumerate() {
                    prop_assert!(
                        v.iter().all(|v| v.is_finite()),
                        "light {} {:?}, component {}: a map vector is not finite", i, lights[i], j
                    );
                }
            }
        }
        for l in &lights {
            let at = [Vec3::new(0.0, a.height / 2.0, 0.0), l.position, l.position + Vec3::splat(1e-30)];
            prop_assert!(at.iter().all(|&p| l.vector_at(p).is_finite()), "{:?}: vector_at is not finite", l);
        }
        for mode in Mode::ALL {
            for morph in [false, true] {
                let img = shade_sprite(a, yaw, &lights, ambient, mode, morph);
                check_linear(&img, mode.name())?;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Continuity: a small step of a light or of the camera changes the frame by a small amount.

/// Distance from `p` to the solid cylinder of radius `r`, height `h` on the axis through `base`.
fn cylinder_distance(p: DVec3, base: DVec2, r: f64, h: f64) -> f64 {
    let rho = DVec2::new(p.x - base.x, p.z - base.y).length();
    let dr = (rho - r).max(0.0);
    let dy = (-p.y).max(p.y - h).max(0.0);
    (dr * dr + dy * dy).sqrt()
}

/// Distance from `p` to the nearest support, with the radius widened by half (normalmap's
/// texel points may lie outside the cylinder, up to √(0.8² + 1) R for the synthetic depth).
fn support_distance(scene: &Scene, p: DVec3) -> f64 {
    scene
        .sprites
        .iter()
        .map(|s| {
            let a = &scene.assets[s.asset];
            cylinder_distance(p, s.position, 1.5 * a.radius as f64 * s.scale, a.height as f64 * s.scale)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Lifts `p` straight up until it is at least `margin` from every support.
fn lift_clear(scene: &Scene, p: DVec3, margin: f64) -> DVec3 {
    if support_distance(scene, p) >= margin {
        return p;
    }
    let top = scene.sprites.iter().map(|s| scene.assets[s.asset].height as f64 * s.scale).fold(0.0, f64::max);
    DVec3::new(p.x, p.y.max(top + margin), p.z)
}

/// A calm scene: camera near the origin, 1..5 sprites in view in front of it.
fn calm_case(modes: Vec<Mode>) -> impl Strategy<Value = Case> {
    (
        (
            (-5.0..5.0f64, -5.0..5.0f64),
            prop_oneof![Just(1.6), 0.3..3.0f64],
            angle(),
            hfov(),
            prop_oneof![Just(0.0), -0.4..0.4f64],
        ),
        prop::collection::vec(
            (
                prop::sample::select(vec![NORMAL, COLUMN, SPECKLE, WIDE, PIXEL, EMPTY]),
                -1.0..1.0f64,
                1.5..15.0f64,
                angle(),
                0.5..2.0f64,
            ),
            1..5,
        ),
        prop::collection::vec(light_spec(), 0..5),
        prop::sample::select(modes),
        0.0..0.5f32,
        prop_oneof![Just(None), (0.5..6.0f64).prop_map(Some)],
        any::<bool>(),
    )
        .prop_map(|(((x, z), eye_height, yaw, hfov, pitch), sprites, lights, mode, ambient, tile, panorama)| {
            let spread = (hfov / 2.0).tan();
            Case {
                camera: Camera { position: DVec2::new(x, z), eye_height, yaw, hfov, pitch },
                sprites: sprites
                    .into_iter()
                    .map(|(asset, u, fwd, yaw, scale)| SpriteSpec {
                        asset,
                        place: Place::Ahead { right: u * fwd * spread, fwd },
                        yaw,
                        scale,
                    })
                    .collect(),
                lights,
                mode,
                ambient,
                tile,
                panorama,
                size: (48, 32),
            }
        })
}

/// The modes whose shading is continuous in the light position: all but `cylinder-literal`
/// (its sub-space test jumps when a light crosses the axis) and `hull-shadow` (a moving light
/// moves shadow edges: true visibility changes).
fn continuous_modes() -> Vec<Mode> {
    Mode::ALL.into_iter().filter(|m| !matches!(m, Mode::CylinderLiteral | Mode::HullShadow)).collect()
}

/// The light that moves, and its step.
#[derive(Clone, Debug)]
enum Mover {
    /// Camera-relative start (right, up, forward), lifted clear of the supports.
    Free(DVec3),
    /// Above sprite 0's axis, `dy` over its top, stepping horizontally across the axis.
    AcrossAxis { dy: f64 },
}

fn unit3() -> impl Strategy<Value = DVec3> {
    (0.0..TAU, -1.0..1.0f64).prop_map(|(a, z)| {
        let r = (1.0 - z * z).sqrt();
        DVec3::new(r * a.cos(), z, r * a.sin())
    })
}

/// How the camera steps.
#[derive(Clone, Copy, Debug)]
enum Step {
    /// Moves by 1e-4 m in the horizontal direction of this angle.
    Move(f64),
    /// Turns by 1e-5 rad, signed.
    Turn(f64),
}

/// What a camera step may legitimately change at once: for each sprite, whether it is drawn,
/// its reference view, its mip level, the rim component of each image column; and the
/// drawing order.
fn visibility_key(scene: &Scene, camera: &Camera) -> Vec<(usize, usize, usize, Vec<usize>)> {
    let proj = camera.projection(scene.width, scene.height);
    let mut key: Vec<(f64, usize, usize, usize, Vec<usize>)> = scene
        .sprites
        .iter()
        .enumerate()
        .filter_map(|(id, s)| {
            let a = &scene.assets[s.asset];
            let bb = Billboard::new(&proj, s.position, a.radius as f64 * s.scale, a.height as f64 * s.scale, true)?;
            let level = mip_level(a.size().1, bb.screen_height(&proj), a.views[0].len());
            let view = Between::of(bb.yaw - s.yaw, a.view_count()).nearest();
            let width = a.views[view][level.min(a.views[view].len() - 1)].width;
            let m = rim_components((a.map_resolution >> level).max(1));
            let facing = Facing::from_yaw(bb.yaw as f32);
            let rims = (0..width).map(|c| column_geometry(c, width, bb.radius as f32, &facing, m).j).collect();
            Some((bb.depth, id, view, level, rims))
        })
        .collect();
    key.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    key.into_iter().map(|(_, id, view, level, rims)| (id, view, level, rims)).collect()
}

proptest! {
    #![proptest_config(config(2048))]

    /// Moving one light by 1e-3 m, at least 0.6 m from every support (2.5 m for inverse-square
    /// lights), changes no channel by more than 8 of 255 — also when it crosses a sprite's axis
    /// straight overhead (where the literal sub-space test jumps; see `continuous_modes`). Bound: |Δ(l·N)| ≤ E·δ/d = 1.7e-3, times the sRGB slope 12.92 at
    /// most: 5.6 steps, plus rounding.
    #[test]
    fn a_small_light_step_changes_the_frame_a_little(
        case in calm_case(continuous_modes()),
        mover in prop_oneof![
            3 => (-10.0..10.0f64, -1.0..8.0f64, -3.0..18.0f64).prop_map(|(x, y, z)| Mover::Free(DVec3::new(x, y, z))),
            1 => (0.6..5.0f64).prop_map(|dy| Mover::AcrossAxis { dy }),
        ],
        dir in unit3(),
        intensity in 0.0..1.0f32,
        color in [0.0..1.0f32, 0.0..1.0f32, 0.0..1.0f32],
        inverse_square in prop::bool::weighted(0.25),
    ) {
        let b = case.build();
        let margin = if inverse_square { 2.5 } else { 0.6 };
        let step = 1e-3;
        let (start, dir) = match mover {
            Mover::Free(d) => {
                let c = &case.camera;
                let p = DVec3::new(
                    c.position.x + c.right().x * d.x + c.forward().x * d.z,
                    d.y,
                    c.position.y + c.right().y * d.x + c.forward().y * d.z,
                );
                (lift_clear(&b.scene, p, margin + step), dir)
            }
            Mover::AcrossAxis { dy } => {
                let s = &b.scene.sprites[0];
                let top = b.scene.assets[s.asset].height as f64 * s.scale;
                let h = DVec3::new(dir.x, 0.0, dir.z).normalize_or(DVec3::X);
                let p = DVec3::new(s.position.x, top + dy, s.position.y) - h * (step / 2.0);
                (lift_clear(&b.scene, p, margin + step), h)
            }
        };
        prop_assume!(support_distance(&b.scene, start) >= margin + step);
        let light = |p: DVec3| Light {
            position: p,
            intensity,
            color: Vec3::from_array(color),
            falloff: if inverse_square { Falloff::InverseSquare } else { Falloff::None },
        };
        let mut a = Built { scene: b.scene.clone(), camera: b.camera };
        a.scene.lights.push(light(start));
        let mut c = Built { scene: b.scene.clone(), camera: b.camera };
        c.scene.lights.push(light(start + dir * step));
        let (fa, fc) = (a.render(), c.render());
        let d = max_diff(&fa, &fc);
        prop_assert!(d <= 8, "a 1e-3 m light step changed a channel by {}", d);
    }

    /// Moving the camera by 1e-4 m or turning it by 1e-5 rad changes the frame by a small
    /// amount, unless a sprite appears or disappears, switches reference view or mip level,
    /// an image column switches rim component (the paper's maps are discrete in j), or two
    /// sprites swap order (true visibility changes, skipped). With nearest sampling a texel
    /// boundary may cross pixel centres — a whole row or column of them when a sprite is
    /// magnified, texels never shown before when it is minified — so the measure is where the
    /// frame changes, not by how much: the pixels that are not within 8 of the other frame at
    /// the same pixel or one of its 8 neighbours lie on at most two rows or columns, but for
    /// two strays.
    #[test]
    fn a_small_camera_step_changes_the_frame_a_little(
        case in calm_case(Mode::ALL.to_vec()),
        step in prop_oneof![(0.0..TAU).prop_map(Step::Move), prop_oneof![Just(-1.0), Just(1.0)].prop_map(Step::Turn)],
        morph in any::<bool>(),
    ) {
        let mut b = case.build();
        // Lights where shading is Lipschitz in the facing: 0.6 m clear of the supports, E ≤ 2
        // (a light on a rim with E = 1e6 turns a 1e-5 rad change of facing into a jump).
        let scene = b.scene.clone();
        for l in &mut b.scene.lights {
            l.position = lift_clear(&scene, l.position, 0.6);
            l.intensity = l.intensity.min(2.0);
            l.color = l.color.min(Vec3::ONE);
        }
        let mut moved = b.camera;
        match step {
            Step::Move(a) => moved.position += DVec2::new(a.cos(), a.sin()) * 1e-4,
            Step::Turn(s) => moved.yaw += s * 1e-5,
        }
        for s in &b.scene.sprites {
            let r = b.scene.assets[s.asset].radius as f64 * s.scale;
            prop_assume!((b.camera.position - s.position).length() > r + 0.05);
        }
        prop_assume!(visibility_key(&b.scene, &b.camera) == visibility_key(&b.scene, &moved));
        let render = |cam: &Camera| {
            let mut r = Renderer::new(&b.scene);
            r.options.morph = morph;
            r.render(&b.scene, cam, 48, 32)
        };
        let (f0, f1) = (render(&b.camera), render(&moved));
        let (a, c) = (unexplained(&f0, &f1, 8), unexplained(&f1, &f0, 8));
        prop_assert!(
            off_two_lines(&a).max(off_two_lines(&c)) <= 2,
            "camera step {:?}: pixels {:?} / {:?} are not a neighbour's value of the other frame",
            step,
            a,
            c
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Huge coordinates: render relative to the camera.

/// A scene that is regular enough to be compared after a shift: no light within 0.05 m of a
/// support (0.5 m for inverse-square ones), intensities ≤ 2, the camera not within 1e-3 of an
/// axis (the facing switches rule at 1e-9 m from it).
fn shiftable_case() -> impl Strategy<Value = Case> {
    (
        (
            (-20.0..20.0f64, -20.0..20.0f64),
            prop_oneof![Just(1.6), 1e-3..10.0f64],
            angle(),
            hfov(),
            prop_oneof![Just(0.0), -1.0..1.0f64],
        ),
        prop::collection::vec(
            (
                0..ASSETS,
                prop_oneof![
                    4 => (-10.0..10.0f64, -2.0..30.0f64).prop_map(|(right, fwd)| Place::Ahead { right, fwd }),
                    1 => Just(Place::OnAxis),
                    1 => (angle(), 1e-2..1.0f64).prop_map(|(angle, frac)| Place::Inside { angle, frac }),
                    1 => (-1.5..1.5f64, 0.0..0.5f64).prop_map(|(side, depth)| Place::NearPlane { side, depth }),
                ],
                angle(),
                prop_oneof![Just(1.0), 0.05..3.0f64, 10.0..200.0f64],
            )
                .prop_map(|(asset, place, yaw, scale)| SpriteSpec { asset, place, yaw, scale }),
            0..6,
        ),
        prop::collection::vec(
            (
                prop_oneof![
                    (-10.0..10.0f64, -1.0..8.0f64, -5.0..20.0f64)
                        .prop_map(|(x, y, z)| LightAt::Free(DVec3::new(x, y, z))),
                    (0..8usize, 0.05..5.0f64).prop_map(|(sprite, dy)| LightAt::Overhead { sprite, dy }),
                    Just(LightAt::Eye { eps: 0.0 }),
                ],
                prop_oneof![Just(0.0f32), Just(1.0f32), 0.0..2.0f32],
                [0.0..1.0f32, 0.0..1.0f32, 0.0..1.0f32],
                prop::bool::weighted(0.3),
            )
                .prop_map(|(at, intensity, color, inverse_square)| LightSpec {
                    at,
                    intensity,
                    color,
                    inverse_square,
                }),
            0..6,
        ),
        // Not `cylinder-literal`: its sub-space test jumps where (I − axis)·N_j changes sign,
        // and a light exactly on such a plane (a light at the eye of a camera placed on a rim
        // normal, say) is moved off it by the shift's rounding.
        prop::sample::select(Mode::ALL.into_iter().filter(|&m| m != Mode::CylinderLiteral).collect::<Vec<_>>()),
        0.0..0.5f32,
        prop_oneof![Just(4.0), Just(1.7), 0.25..8.0f64],
        any::<bool>(),
    )
        .prop_map(|(((x, z), eye_height, yaw, hfov, pitch), sprites, lights, mode, ambient, tile, panorama)| {
            Case {
                camera: Camera { position: DVec2::new(x, z), eye_height, yaw, hfov, pitch },
                sprites,
                lights,
                mode,
                ambient,
                tile: Some(tile),
                panorama,
                size: (48, 32),
            }
        })
}

proptest! {
    #![proptest_config(config(2048))]

    /// The same scene shifted by a whole number of ground tiles close to ±1e6 m (and ±1e9 m,
    /// the largest coordinate a scene file may hold) in x and z — camera, sprites and lights —
    /// renders within one 8-bit step of the unshifted scene.
    #[test]
    fn a_scene_far_from_the_origin_renders_as_at_the_origin(
        case in shiftable_case(),
        far in prop_oneof![Just(1e6), Just(1e9)],
        signs in (prop_oneof![Just(-1.0), Just(1.0)], prop_oneof![Just(-1.0), Just(1.0)]),
    ) {
        let mut b = case.build();
        let lights = std::mem::take(&mut b.scene.lights);
        for (spec, mut l) in case.lights.iter().zip(lights) {
            let margin = if spec.inverse_square { 0.5 } else { 0.05 };
            l.position = lift_clear(&b.scene, l.position, margin);
            b.scene.lights.push(l);
        }
        for s in &b.scene.sprites {
            let d = (b.camera.position - s.position).length();
            prop_assume!(d == 0.0 || d > 1e-3);
        }
        // Sprites at the same depth (within rounding at 1e6: 1e-10 m) are drawn in an order
        // that the rounding decides: skip such ties.
        let mut depths: Vec<f64> =
            b.scene.sprites.iter().map(|s| (s.position - b.camera.position).dot(b.camera.forward())).collect();
        depths.sort_by(f64::total_cmp);
        prop_assume!(depths.windows(2).all(|w| w[1] - w[0] > 1e-6));
        // The texture repeats every `tile` metres as the renderer stores it (f32).
        let tile = case.tile.unwrap() as f32 as f64;
        let shift = DVec2::new(signs.0 * (far / tile).round() * tile, signs.1 * (far / tile).round() * tile);
        let mut far_b = Built { scene: b.scene.clone(), camera: b.camera };
        far_b.camera.position += shift;
        for s in &mut far_b.scene.sprites {
            s.position += shift;
        }
        for l in &mut far_b.scene.lights {
            l.position += DVec3::new(shift.x, 0.0, shift.y);
        }
        let (f0, f1) = (b.render(), far_b.render());
        let d = max_diff(&f0, &f1);
        prop_assert!(d <= 1, "shifted by {:?}: a channel differs by {}", shift, d);
    }
}

// ---------------------------------------------------------------------------------------------
// Deterministic edge cases.

/// A few sprites, a wide one among them, lights, ground and panorama: the scene of the size tests.
fn busy_scene() -> Built {
    let case = Case {
        camera: Camera {
            position: DVec2::new(0.3, 4.0),
            eye_height: 1.6,
            yaw: 0.2,
            hfov: 70f64.to_radians(),
            pitch: 0.0,
        },
        sprites: [(NORMAL, 0.0, 3.0), (WIDE, 1.0, 0.3), (SPECKLE, -1.0, 2.0), (COLUMN, 0.5, 6.0), (NORMAL, -3.0, 9.0)]
            .into_iter()
            .map(|(asset, right, fwd)| SpriteSpec { asset, place: Place::Ahead { right, fwd }, yaw: 0.4, scale: 1.0 })
            .collect(),
        lights: (0..4)
            .map(|i| LightSpec {
                at: LightAt::Free(DVec3::new(i as f64 * 2.0 - 3.0, 3.0, 2.0 + i as f64)),
                intensity: 0.6,
                color: [1.0, 0.9, 0.8],
                inverse_square: i == 3,
            })
            .collect(),
        mode: Mode::Cylinder,
        ambient: 0.15,
        tile: Some(4.0),
        panorama: true,
        size: (64, 48),
    };
    case.build()
}

/// Window sizes: 1×1, 1×2000, 2000×1, 3840×2160, 0×0 (minimised), and sizes changing between
/// frames on one renderer — every frame opaque and the same as a fresh renderer draws.
#[test]
fn frame_sizes_from_one_pixel_to_4k_and_back() {
    let b = busy_scene();
    let mut r = Renderer::new(&b.scene);
    for (w, h) in
        [(64, 48), (1, 1), (1, 2000), (2000, 1), (3840, 2160), (0, 0), (1, 1), (320, 180), (3840, 2160), (7, 5)]
    {
        let warm = r.render(&b.scene, &b.camera, w, h);
        assert_eq!((warm.width(), warm.height()), (w.max(1), h.max(1)));
        assert!(warm.data().chunks_exact(4).all(|p| p[3] == 255), "{w}x{h}: not opaque");
        let fresh = Renderer::new(&b.scene).render(&b.scene, &b.camera, w, h);
        assert!(warm.data() == fresh.data(), "{w}x{h}: a renderer that drew other sizes before differs");
    }
    // `render_into` a pixmap whose size changes between frames.
    for (w, h) in [(5, 3), (640, 1), (1, 480)] {
        let mut pm = Pixmap::new(w, h).unwrap();
        r.render_into(&b.scene, &b.camera, &mut pm);
        assert!(pm.data().chunks_exact(4).all(|p| p[3] == 255));
    }
}

/// The camera on a sprite's axis (and within 1e-9 m of it) draws nothing of that sprite; up to
/// 1e-3 m from it the sprite is seen edge-on: at most two columns change. Every approach
/// direction and view direction gives the same answer.
#[test]
fn camera_on_a_sprite_axis_is_stable() {
    let f = fixture();
    let mut scene = Scene::empty(48, 32);
    scene.assets = f.sprites.clone();
    scene.lights =
        vec![Light { position: DVec3::new(2.0, 3.0, 1.0), intensity: 1.0, color: Vec3::ONE, falloff: Falloff::None }];
    let base = DVec2::new(3.0, -7.0);
    let mut with = scene.clone();
    with.sprites = vec![SpriteInstance { asset: NORMAL, position: base, yaw: 0.3, scale: 1.0 }];
    for mode in Mode::ALL {
        with.shading.mode = mode;
        for yaw in [0.0, 0.7, FRAC_PI_2, PI, -2.0] {
            for approach in [0.0, 1.0, 2.5, 4.0, 5.5] {
                for eps in [0.0, 1e-300, 1e-12, 1e-9, 2e-9, 1e-6, 1e-3] {
                    let camera = Camera {
                        position: base + DVec2::new(f64::cos(approach), f64::sin(approach)) * eps,
                        eye_height: 1.6,
                        yaw,
                        hfov: 70f64.to_radians(),
                        pitch: 0.0,
                    };
                    let empty = Renderer::new(&scene).render(&scene, &camera, 48, 32);
                    let frame = Renderer::new(&with).render(&with, &camera, 48, 32);
                    assert!(frame.data().chunks_exact(4).all(|p| p[3] == 255));
                    let changed: std::collections::BTreeSet<usize> = diffs(&empty, &frame)
                        .chunks_exact(4)
                        .enumerate()
                        .filter(|(_, p)| p.iter().any(|&v| v > 0))
                        .map(|(i, _)| i % 48)
                        .collect();
                    let allowed = if eps <= 1e-9 { 0 } else { 2 };
                    assert!(
                        changed.len() <= allowed,
                        "{} yaw {yaw} approach {approach} eps {eps}: columns {changed:?} changed",
                        mode.name()
                    );
                }
            }
        }
    }
}

/// The brief's extremes as one scene: 64 lights on rims, axes, the eye and inside supports with
/// intensities 0, 1e6 and 1e9; a sprite wider than the screen across the near plane; fields of
/// view of 1° and 179°: every mode renders an opaque frame.
#[test]
fn extremes_in_one_scene() {
    let mut lights = Vec::new();
    for i in 0..64usize {
        let at = match i % 6 {
            0 => LightAt::Rim { sprite: i, j: i * 7, upper: i % 2 == 0, eps: 0.0 },
            1 => LightAt::Axis { sprite: i, y: (i % 3) as f64 * 0.5 },
            2 => LightAt::Overhead { sprite: i, dy: (i % 4) as f64 },
            3 => LightAt::Eye { eps: 0.0 },
            4 => LightAt::Inside { sprite: i, angle: i as f64, r: 0.5, y: 0.5 },
            _ => LightAt::Free(DVec3::new(i as f64 - 32.0, 3.0, 5.0)),
        };
        let intensity = [0.0, 1e6, 1e9, 0.5][i % 4];
        lights.push(LightSpec { at, intensity, color: [1.0, 0.5, 0.25], inverse_square: i % 5 == 0 });
    }
    let sprites = vec![
        SpriteSpec { asset: WIDE, place: Place::NearPlane { side: 0.7, depth: NEAR }, yaw: 0.0, scale: 50.0 },
        SpriteSpec { asset: NORMAL, place: Place::OnAxis, yaw: 1.0, scale: 1.0 },
        SpriteSpec { asset: PIXEL, place: Place::Ahead { right: 0.0, fwd: 2.0 }, yaw: 0.0, scale: 1.0 },
        SpriteSpec { asset: COLUMN, place: Place::Inside { angle: 0.3, frac: 0.5 }, yaw: 0.0, scale: 1.0 },
        SpriteSpec { asset: EMPTY, place: Place::Ahead { right: 0.5, fwd: 3.0 }, yaw: 0.0, scale: 1.0 },
        SpriteSpec { asset: SPECKLE, place: Place::Ahead { right: -0.5, fwd: 1.0 }, yaw: 0.0, scale: 1.0 },
    ];
    for mode in Mode::ALL {
        for hfov_deg in [1.0, 70.0, 179.0] {
            for position in [DVec2::ZERO, DVec2::new(1e6, -1e6), DVec2::new(-1e9, 1e9)] {
                let case = Case {
                    camera: Camera { position, eye_height: 1.6, yaw: 0.4, hfov: f64::to_radians(hfov_deg), pitch: 0.0 },
                    sprites: sprites.clone(),
                    lights: lights.clone(),
                    mode,
                    ambient: 0.15,
                    tile: Some(4.0),
                    panorama: true,
                    size: (96, 54),
                };
                let b = case.build();
                let pm = b.render();
                assert!(pm.data().chunks_exact(4).all(|p| p[3] == 255), "{} {hfov_deg}°", mode.name());
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Stress: many sprites and lights, in-process.

/// A smaller version of `assets/scenes/stress.toml`: 20,000 sprites of a tiny synthetic asset
/// and 64 lights at 320×180 — a timedemo of 5 frames finishes within a generous bound.
#[test]
fn stress_timedemo_of_20000_sprites_and_64_lights() {
    let dir = temp_dir("stability-stress");
    write_sprite(&dir.join("tiny"), 8, 16, 8, false);
    let mut scene = Scene::empty(320, 180);
    scene.assets = vec![Arc::new(SpriteAsset::load(&dir.join("tiny")).unwrap())];
    let mut rng = spritewalk::scene::SplitMix64(11);
    scene.sprites = (0..20_000)
        .map(|_| SpriteInstance {
            asset: 0,
            position: DVec2::new(rng.unit() * 200.0 - 100.0, rng.unit() * 200.0 - 100.0),
            yaw: rng.unit() * TAU,
            scale: 0.7 + 0.6 * rng.unit(),
        })
        .collect();
    scene.lights = (0..64)
        .map(|i| Light {
            position: DVec3::new(rng.unit() * 200.0 - 100.0, 2.0 + 6.0 * rng.unit(), rng.unit() * 200.0 - 100.0),
            intensity: 0.05,
            color: Vec3::new(1.0, 0.9, 0.8),
            falloff: if i % 2 == 0 { Falloff::None } else { Falloff::InverseSquare },
        })
        .collect();
    scene.camera.position = DVec2::new(0.0, 90.0);
    let t = Instant::now();
    let timing = spritewalk::timedemo::run(
        &scene,
        spritewalk::timedemo::Path::Sway,
        5,
        Default::default(),
        (320, 180),
        false,
        |_| {},
    );
    let total = t.elapsed().as_secs_f64();
    eprintln!("stress 20k sprites, 64 lights, 320x180: {} ({total:.2} s with set-up)", timing.to_text());
    assert_eq!(timing.frames, 5);
    assert!(timing.drawn + timing.hidden > 1000, "{}", timing.to_text());
    assert!(timing.median_ms < 5000.0 && total < 60.0, "{} in {total:.1} s", timing.to_text());
}

/// Regression: the support maps cached for a sprite were keyed by radius and height only, so a
/// sprite given another asset of the same support size but another map resolution (M) kept
/// the old maps.
#[test]
fn a_sprite_given_another_asset_gets_new_maps() {
    for (from, to) in [(PIXEL, NORMAL), (NORMAL, PIXEL), (COLUMN, NORMAL), (NORMAL, EMPTY), (EMPTY, NORMAL)] {
        let case = |asset| Case {
            camera: Camera { position: DVec2::ZERO, eye_height: 1.0, yaw: 0.0, hfov: 70f64.to_radians(), pitch: 0.0 },
            sprites: vec![SpriteSpec { asset, place: Place::Ahead { right: 0.0, fwd: 1.5 }, yaw: 0.3, scale: 1.0 }],
            lights: vec![LightSpec {
                at: LightAt::Free(DVec3::new(-1.0, 2.5, 0.5)),
                intensity: 1.0,
                color: [1.0; 3],
                inverse_square: false,
            }],
            mode: Mode::Cylinder,
            ambient: 0.1,
            tile: None,
            panorama: false,
            size: (48, 32),
        };
        let (a, b) = (case(from).build(), case(to).build());
        let mut r = Renderer::new(&a.scene);
        r.render(&a.scene, &a.camera, 48, 32);
        let warm = r.render(&b.scene, &b.camera, 48, 32);
        assert!(warm.data() == b.render().data(), "asset {from} then {to}: stale maps");
    }
}

/// `assets/scenes/stress.toml` (the full stress timedemo, docs/robustness.md) loads with what it
/// promises: 100,000 sprites and 64 lights; one small frame of it renders.
#[test]
fn the_stress_scene_file_loads() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/stress.toml");
    let scene = spritewalk::scene::load(&path).unwrap();
    assert_eq!((scene.sprites.len(), scene.lights.len()), (100_000, 64));
    let camera = Camera::from_start(&scene.camera);
    let pm = Renderer::new(&scene).render(&scene, &camera, 64, 36);
    assert!(pm.data().chunks_exact(4).all(|p| p[3] == 255));
}

/// The camera-continuity measure has teeth: a reference-view switch (a true visibility change,
/// which the property skips) right at a view boundary fails it.
#[test]
fn the_continuity_measure_sees_a_view_switch() {
    let boundary = 0.5 * TAU / 8.0;
    let case = Case {
        camera: Camera { position: DVec2::ZERO, eye_height: 1.6, yaw: 0.0, hfov: 70f64.to_radians(), pitch: 0.0 },
        sprites: vec![SpriteSpec {
            asset: NORMAL,
            place: Place::Ahead { right: 0.0, fwd: 3.0 },
            // φ = billboard yaw − sprite yaw = −yaw: just on one side of the view boundary.
            yaw: -boundary + 1e-5,
            scale: 1.0,
        }],
        lights: vec![],
        mode: Mode::Unshaded,
        ambient: 0.0,
        tile: None,
        panorama: false,
        size: (48, 32),
    };
    let b = case.build();
    let mut moved = b.camera;
    moved.position.x += 1e-4; // turns the billboard by 1e-4/3 rad: φ crosses the boundary
    assert_ne!(visibility_key(&b.scene, &b.camera), visibility_key(&b.scene, &moved));
    let mut r = Renderer::new(&b.scene);
    r.options.morph = false;
    let (f0, f1) = (r.render(&b.scene, &b.camera, 48, 32), r.render(&b.scene, &moved, 48, 32));
    let (a, c) = (unexplained(&f0, &f1, 8), unexplained(&f1, &f0, 8));
    assert!(off_two_lines(&a).max(off_two_lines(&c)) > 2, "{a:?}");
}
