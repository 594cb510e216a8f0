//! Whole frames: golden images, projection against hand-computed pixel positions, the
//! panorama's yaw mapping, and identical bytes for any thread count.
//!
//! Goldens live in `tests/golden/*.png`. A mismatch writes `<name>.actual.png` and
//! `<name>.diff.png` next to the golden; `SPRITEWALK_BLESS=1 cargo test --release --test frame`
//! rewrites the goldens. Tolerance: `GOLDEN_TOLERANCE` per 8-bit channel.

mod common;
use common::*;
use glam::{DVec2, DVec3, Vec3};
use spritewalk::asset::SpriteAsset;
use spritewalk::camera::Camera;
use spritewalk::frame::{RenderOptions, Renderer};
use spritewalk::scene::{Falloff, Light, Scene, SpriteInstance};
use spritewalk::shade::Mode;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// Largest per-channel difference a golden may show (8-bit steps): libm's transcendental
/// functions may round differently on other platforms; on this one frames are exact.
const GOLDEN_TOLERANCE: u8 = 2;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// A synthetic sprite with layers, written once per test binary.
fn sprite() -> Arc<SpriteAsset> {
    static A: OnceLock<Arc<SpriteAsset>> = OnceLock::new();
    A.get_or_init(|| {
        let d = temp_dir("frame-sprite");
        write_sprite(&d, 32, 64, 8, true);
        Arc::new(SpriteAsset::load(&d).unwrap())
    })
    .clone()
}

/// A red, fully opaque sprite (every texel covered): edges are exactly the billboard's.
fn red_card() -> Arc<SpriteAsset> {
    static A: OnceLock<Arc<SpriteAsset>> = OnceLock::new();
    A.get_or_init(|| {
        let d = temp_dir("frame-card");
        std::fs::write(d.join("sprite.toml"), "radius = 0.5\nheight = 2.0\nviews = 1\nalbedo = \"a{k}.png\"\n")
            .unwrap();
        image::RgbaImage::from_pixel(16, 32, image::Rgba([255, 0, 0, 255])).save(d.join("a0.png")).unwrap();
        Arc::new(SpriteAsset::load(&d).unwrap())
    })
    .clone()
}

fn camera(x: f64, z: f64, yaw_deg: f64, hfov_deg: f64) -> Camera {
    Camera {
        position: DVec2::new(x, z),
        eye_height: 1.6,
        yaw: yaw_deg.to_radians(),
        hfov: hfov_deg.to_radians(),
        pitch: 0.0,
    }
}

fn light(p: [f64; 3], e: f32, c: [f32; 3]) -> Light {
    Light { position: DVec3::from_array(p), intensity: e, color: Vec3::from_array(c), falloff: Falloff::None }
}

/// A small scene: a few synthetic sprites, two coloured lights, the committed panorama and
/// ground.
fn small_scene(mode: Mode) -> Scene {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    let mut s = Scene::empty(128, 96);
    s.panorama = Some(Arc::new(
        spritewalk::background::Panorama::load(&root.join("panoramas/hills.png"), 0.5, 90f32.to_radians()).unwrap(),
    ));
    s.ground = Some(Arc::new(spritewalk::background::TiledTexture::load(&root.join("ground/grass.png"), 4.0).unwrap()));
    s.assets.push(sprite());
    s.shading.mode = mode;
    s.lights = vec![light([4.0, 3.0, 2.0], 0.8, [1.0, 0.9, 0.8]), light([-3.0, 2.0, -4.0], 0.4, [0.5, 0.6, 1.0])];
    for (i, (x, z)) in [(0.0, -3.0), (1.2, -5.0), (-1.5, -6.5), (0.4, -9.0), (-0.3, -2.2)].into_iter().enumerate() {
        s.sprites.push(SpriteInstance { asset: 0, position: DVec2::new(x, z), yaw: i as f64 * 0.7, scale: 1.0 });
    }
    s
}

fn render(scene: &Scene, cam: &Camera, w: u32, h: u32) -> image::RgbaImage {
    let pm = Renderer::new(scene).render(scene, cam, w, h);
    image::RgbaImage::from_raw(w, h, pm.data().to_vec()).unwrap()
}

/// Compares with the golden `name`, or writes it when blessing.
fn check_golden(name: &str, img: &image::RgbaImage) {
    let path = golden_dir().join(format!("{name}.png"));
    if std::env::var_os("SPRITEWALK_BLESS").is_some() {
        img.save(&path).unwrap();
        return;
    }
    let golden = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (run with SPRITEWALK_BLESS=1 to create it)", path.display()))
        .to_rgba8();
    assert_eq!(golden.dimensions(), img.dimensions(), "{name}: size");
    let mut diff = image::RgbaImage::new(img.width(), img.height());
    let mut worst = 0u8;
    for (d, (a, b)) in diff.pixels_mut().zip(img.pixels().zip(golden.pixels())) {
        let m = (0..4).map(|k| a[k].abs_diff(b[k])).max().unwrap();
        worst = worst.max(m);
        *d = image::Rgba([m.saturating_mul(32), 0, 0, 255]);
    }
    if worst > GOLDEN_TOLERANCE {
        img.save(golden_dir().join(format!("{name}.actual.png"))).unwrap();
        diff.save(golden_dir().join(format!("{name}.diff.png"))).unwrap();
        panic!("{name}: differs from the golden by {worst} > {GOLDEN_TOLERANCE} (see {name}.diff.png)");
    }
}

#[test]
fn golden_frames_per_mode() {
    for mode in Mode::ALL {
        let s = small_scene(mode);
        check_golden(&format!("small-{}", mode.name()), &render(&s, &camera(0.0, 0.0, 0.0, 70.0), 128, 96));
    }
}

#[test]
fn golden_turned_and_walked() {
    let s = small_scene(Mode::Cylinder);
    check_golden("small-turned", &render(&s, &camera(1.0, 1.5, 25.0, 60.0), 128, 96));
}

/// At a width whose rows are not whole 64-byte lines (200: the strips at multiples of 16) and
/// at one whose rows are (320: the strips cut at the pixmap's lines, shifted by its offset).
#[test]
fn identical_bytes_for_any_thread_count() {
    let s = small_scene(Mode::Cylinder);
    let cam = camera(0.3, 0.5, -10.0, 75.0);
    for w in [200, 320] {
        let frames: Vec<Vec<u8>> = [1, 2, 3]
            .iter()
            .map(|&n| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
                pool.install(|| Renderer::new(&s).render(&s, &cam, w, 120).data().to_vec())
            })
            .collect();
        assert!(frames[0] == frames[1] && frames[1] == frames[2], "{w} wide: frames differ between thread counts");
    }
}

#[test]
fn identical_bytes_across_runs_of_one_renderer() {
    let s = small_scene(Mode::Cylinder);
    let cam = camera(0.0, 0.0, 5.0, 70.0);
    let mut r = Renderer::new(&s);
    let a = r.render(&s, &cam, 96, 64).data().to_vec();
    let b = r.render(&s, &cam, 96, 64).data().to_vec();
    assert_eq!(a, b, "a second frame with cached maps differs from the first");
}

fn is_red(p: &image::Rgba<u8>) -> bool {
    p[0] == 255 && p[1] == 0 && p[2] == 0
}

/// The red card alone, unshaded, 200×100 at hfov 90° (focal 100 px), eye at 1.6 m.
fn card_frame(x: f64, z: f64) -> image::RgbaImage {
    let mut s = Scene::empty(200, 100);
    s.assets.push(red_card());
    s.shading.mode = Mode::Unshaded;
    s.sprites.push(SpriteInstance { asset: 0, position: DVec2::new(x, z), yaw: 0.0, scale: 1.0 });
    render(&s, &camera(0.0, 0.0, 0.0, 90.0), 200, 100)
}

/// Rows of column `x` that are red: (first, last + 1).
fn red_rows(img: &image::RgbaImage, x: u32) -> (u32, u32) {
    let rows: Vec<u32> = (0..img.height()).filter(|&y| is_red(img.get_pixel(x, y))).collect();
    (rows[0], rows[rows.len() - 1] + 1)
}

#[test]
fn projection_of_a_centred_card() {
    // At 10 m: columns 100 ± 100·0.5/10 = [95, 105); bottom at 50 + 100·1.6/10 = 66, top at
    // 50 − 100·0.4/10 = 46 (pixel rows whose centres fall inside).
    let img = card_frame(0.0, -10.0);
    let cols: Vec<u32> = (0..200).filter(|&x| is_red(img.get_pixel(x, 56))).collect();
    assert_eq!((cols[0], *cols.last().unwrap()), (95, 104));
    assert_eq!(red_rows(&img, 100), (46, 66));
}

#[test]
fn exact_perspective_off_centre() {
    // The card at (6, −8) faces the eye: n = (−0.6, 0.8), t = (0.8, 0.6), R = 0.5, so its left
    // edge is at (5.6, −8.3) and its right edge at (6.4, −7.7): screen x 100 + 100·5.6/8.3 =
    // 167.47 and 100 + 100·6.4/7.7 = 183.12, so pixel columns 167..=182. A vertical edge at
    // depth z is f·H/z = 200/z px tall: 24.10 px on the left, 25.97 px on the right.
    let img = card_frame(6.0, -8.0);
    let cols: Vec<u32> = (0..200).filter(|&x| (0..100).any(|y| is_red(img.get_pixel(x, y)))).collect();
    let (l, r) = (cols[0], *cols.last().unwrap());
    assert_eq!((l, r), (167, 182));
    let (lt, lb) = red_rows(&img, l);
    let (rt, rb) = red_rows(&img, r);
    assert!(((lb - lt) as f64 - 200.0 / 8.3).abs() <= 1.0, "left edge {lt}..{lb}");
    assert!(((rb - rt) as f64 - 200.0 / 7.7).abs() <= 1.0, "right edge {rt}..{rb}");
    assert!(rb - rt > lb - lt);
}

/// A panorama with one red column at u = `u`.
fn marker_scene(u: f64) -> Scene {
    let (w, h) = (720u32, 90u32);
    let mut img = image::RgbaImage::from_pixel(w, h, image::Rgba([20, 40, 200, 255]));
    let x = (u * w as f64) as u32;
    for y in 0..h {
        img.put_pixel(x, y, image::Rgba([255, 0, 0, 255]));
    }
    let mut s = Scene::empty(160, 90);
    s.panorama = Some(Arc::new(spritewalk::background::Panorama::from_image(&img, 0.5, 90f32.to_radians())));
    s
}

fn reddest_column(img: &image::RgbaImage, row: u32) -> u32 {
    (0..img.width()).max_by_key(|&x| img.get_pixel(x, row)[0] as i32 - img.get_pixel(x, row)[2] as i32).unwrap()
}

#[test]
fn panorama_turns_with_the_yaw() {
    // Yaw 0 sees u = 0.5 in the centre. A marker at u = 0.5 + 40/360 is 40° to the right:
    // turning right by 40° (yaw −40°) brings it to the centre column; turning by the field of
    // view moves it by hfov/360 of the panorama's width.
    let s = marker_scene(0.5 + 40.0 / 360.0 + 0.5 / 720.0);
    let centre = render(&s, &camera(0.0, 0.0, -40.0, 90.0), 160, 90);
    assert!((79..=80).contains(&reddest_column(&centre, 10)), "{}", reddest_column(&centre, 10));
    // Before turning, it sits at the column of angle 40°: 80 + 80·tan 40° = 147.1.
    let before = render(&s, &camera(0.0, 0.0, 0.0, 90.0), 160, 90);
    assert!((146..=147).contains(&reddest_column(&before, 10)), "{}", reddest_column(&before, 10));
}

/// Compares the column kernel with the tiny-skia reference: where several partly transparent
/// sprite edges stack, tiny-skia rounds each layer to 8 bits before blending the next while the
/// kernel rounds once, so a pixel may differ by 2; everywhere else within one step.
fn check_against_tiny_skia(name: &str, s: &Scene, cam: &Camera, w: u32, h: u32) {
    let mut r = Renderer::new(s);
    let fast = r.render(s, cam, w, h);
    let reference = r.render_reference(s, cam, w, h);
    let diffs: Vec<u8> = fast.data().iter().zip(reference.data()).map(|(a, b)| a.abs_diff(*b)).collect();
    let worst = *diffs.iter().max().unwrap();
    let over_one = diffs.iter().filter(|&&d| d > 1).count();
    assert!(worst <= 2, "{name}: the column kernel differs from tiny-skia by {worst} steps");
    assert!(over_one * 2_000 <= diffs.len(), "{name}: {over_one} of {} channels differ by more than one", diffs.len());
    eprintln!("{name}: {over_one} of {} channels differ by 2 steps, the rest by at most 1", diffs.len());
}

#[test]
fn column_kernel_matches_tiny_skia_source_over() {
    for (mode, cam) in [(Mode::Cylinder, camera(0.0, 0.0, 0.0, 70.0)), (Mode::Flat, camera(0.6, 1.0, 12.0, 50.0))] {
        check_against_tiny_skia(mode.name(), &small_scene(mode), &cam, 160, 120);
    }
}

#[test]
fn column_kernel_matches_tiny_skia_under_the_gradient_sky() {
    // No panorama: the sky is the gradient, whose undrawn rows are written without a read.
    let mut s = small_scene(Mode::Cylinder);
    s.panorama = None;
    check_against_tiny_skia("gradient sky", &s, &camera(0.0, 0.0, 0.0, 70.0), 160, 120);
}

#[test]
fn column_kernel_matches_tiny_skia_over_the_plain_ground() {
    // No ground texture: the ground is its colour, written without a read on the rows no
    // sprite drew on and composited under the sprites' edges elsewhere.
    let mut s = small_scene(Mode::Cylinder);
    s.ground = None;
    check_against_tiny_skia("plain ground", &s, &camera(0.0, 0.0, 0.0, 70.0), 160, 120);
}

#[test]
fn column_kernel_matches_tiny_skia_on_a_dense_scene() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/bench-1000.toml");
    let s = spritewalk::scene::load(&p).unwrap();
    // 330 columns: the last strip is 10 wide, narrower than the others.
    check_against_tiny_skia("bench-1000", &s, &Camera::from_start(&s.camera), 330, 180);
}

#[test]
fn the_morph_cache_changes_no_byte() {
    // A short walk: one renderer keeping morphed views between frames against a fresh
    // renderer without the cache for every frame.
    let s = small_scene(Mode::Cylinder);
    let mut cached = Renderer::new(&s);
    for i in 0..6 {
        let cam = camera(0.05 * i as f64, -0.1 * i as f64, 3.0 * i as f64, 70.0);
        let a = cached.render(&s, &cam, 128, 96).data().to_vec();
        let mut fresh = Renderer::new(&s);
        fresh.options.morph_cache = false;
        let b = fresh.render(&s, &cam, 128, 96).data().to_vec();
        assert!(a == b, "frame {i} differs with the morph cache");
    }
}

#[test]
fn bounding_the_morph_cache_changes_no_byte() {
    // A walk that turns, so that morphs of earlier yaws go unused: a cache bounded to nothing
    // (it keeps only the morphs the frame just used) against an unbounded one, in a mode
    // that keeps every layer and one that keeps only the packed albedo.
    for mode in [Mode::Cylinder, Mode::Hull] {
        let s = small_scene(mode);
        let (mut bounded, mut unbounded) = (Renderer::new(&s), Renderer::new(&s));
        bounded.options.morph_cache_bytes = 0;
        unbounded.options.morph_cache_bytes = usize::MAX;
        let mut evicted = false;
        for i in 0..8 {
            let cam = camera(0.05 * i as f64, -0.1 * i as f64, 4.0 * i as f64, 70.0);
            let a = bounded.render(&s, &cam, 128, 96).data().to_vec();
            let b = unbounded.render(&s, &cam, 128, 96).data().to_vec();
            assert!(a == b, "{}: frame {i} differs with the cache bounded", mode.name());
            let (kept, all) = (bounded.stats.morph_cache_bytes, unbounded.stats.morph_cache_bytes);
            assert!(kept <= all, "{}: frame {i} keeps {kept} bytes bounded, {all} unbounded", mode.name());
            evicted |= kept < all;
        }
        assert!(evicted, "{}: the walk never made the bound forget a morph", mode.name());
    }
}

#[test]
fn skipping_hidden_sprites_changes_no_byte_for_any_thread_count() {
    // The dense scenes, first frames (every morph fresh): sprites that nearer ones hide
    // entirely are skipped (not morphed, set up or drawn) against drawing every one; 1 and 2
    // threads.
    for (name, least, (w, h)) in [("forest", 30, (640, 360)), ("bench-1000", 1, (320, 180))] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("assets/scenes/{name}.toml"));
        let s = spritewalk::scene::load(&p).unwrap();
        let cam = Camera::from_start(&s.camera);
        let frame = |hidden: bool, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut r = Renderer::new(&s);
                r.options.hidden = hidden;
                // Every fresh morph tested, however small (at these sizes, all are).
                r.options.hidden_min_texels = 0;
                let f = r.render(&s, &cam, w, h).data().to_vec();
                (f, r.stats)
            })
        };
        let (all, stats_all) = frame(false, 2);
        let (skipped, stats) = frame(true, 2);
        assert!(stats.hidden >= least, "{name} hides sprites: {stats:?}");
        assert_eq!(stats_all.hidden, 0);
        assert_eq!(stats.drawn + stats.hidden, stats_all.drawn);
        assert!(all == skipped, "skipping hidden sprites changed the {name} frame");
        assert!(frame(true, 1).0 == skipped, "one thread differs from two in {name}");
    }
}

/// A short walk drawn by one renderer kept across frames with `options` changed by `set`,
/// against the defaults, at `w`×`h`: the frames' bytes.
fn walk_frames(s: &Scene, set: impl Fn(&mut RenderOptions), w: u32, h: u32) -> Vec<Vec<u8>> {
    let mut r = Renderer::new(s);
    set(&mut r.options);
    let start = Camera::from_start(&s.camera);
    (0..3)
        .map(|i| {
            let cam = Camera { yaw: start.yaw + 0.04 * i as f64, ..start };
            r.render(s, &cam, w, h).data().to_vec()
        })
        .collect()
}

#[test]
fn the_exact_skips_switched_off_change_no_byte() {
    // The map cache, the light cull, the hoisting and the AVX2 clones (the timedemo's
    // `--no-map-cache`, `--no-light-cull`, `--no-hoist`, `--no-avx2`) only save time: off,
    // every frame is the same. The cylinder model (bench-1000) and the normal-map shader of
    // the hull mode (forest). (On a CPU without AVX2 the last compares the portable build with
    // itself.)
    type Switch = fn(&mut RenderOptions);
    let switches: [(&str, Switch); 4] = [
        ("map cache", |o| o.map_cache = false),
        ("light cull", |o| o.light_cull = false),
        ("hoisting", |o| o.hoist = false),
        ("AVX2 clones", |o| o.avx2 = false),
    ];
    for name in ["bench-1000", "forest"] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("assets/scenes/{name}.toml"));
        let s = spritewalk::scene::load(&p).unwrap();
        let on = walk_frames(&s, |_| {}, 320, 180);
        for (what, set) in switches {
            assert!(walk_frames(&s, set, 320, 180) == on, "{name}: the frames change without the {what}");
        }
    }
}

#[test]
fn without_the_spans_only_texel_boundaries_move() {
    // `--no-spans` walks every row of a view column (its map then starts at the column's top
    // texel, not its span's): the same texels but where a screen row's texel row rounds the
    // other way at a boundary.
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/bench-1000.toml");
    let s = spritewalk::scene::load(&p).unwrap();
    let (on, off) = (walk_frames(&s, |_| {}, 320, 180), walk_frames(&s, |o| o.spans = false, 320, 180));
    for (a, b) in on.iter().zip(&off) {
        let changed = a.iter().zip(b).filter(|(x, y)| x != y).count();
        assert!(changed * 10_000 <= a.len(), "{changed} of {} channels changed without the spans", a.len());
    }
}

#[test]
fn without_the_morph_skips_small_sprites_are_morphed_too() {
    // `--no-morph-skips`: a sprite under 24 pixels tall, seen halfway between two reference
    // views, is morphed instead of shown in the nearest view (the frame changes), unless
    // morphing is off altogether.
    let mut s = small_scene(Mode::Cylinder);
    s.sprites.truncate(1);
    // 8 views, 45° apart: yaw 22.5° puts the camera halfway; 40 m away the sprite is about
    // 3 pixels tall in a 128×96 frame.
    s.sprites[0] = SpriteInstance { asset: 0, position: DVec2::new(0.0, -40.0), yaw: 22.5f64.to_radians(), scale: 1.0 };
    let cam = camera(0.0, 0.0, 0.0, 70.0);
    let frame = |set: fn(&mut RenderOptions)| {
        let mut r = Renderer::new(&s);
        set(&mut r.options);
        r.render(&s, &cam, 128, 96).data().to_vec()
    };
    let on = frame(|_| {});
    assert!(frame(|o| o.morph_skips = false) != on, "the tiny sprite was not morphed");
    assert!(frame(|o| (o.morph_skips, o.morph) = (false, false)) == on);
    let p = RenderOptions { morph_skips: false, ..RenderOptions::default() }.morph_params();
    assert_eq!((p.epsilon, p.min_screen_height), (0.0, 0.0));
}
