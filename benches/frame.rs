//! Per-frame benches: whole frames over resolutions, sprite and light counts, and one group
//! per stage (background, panorama, ground, cull, shade, composite). The morph stage is in `benches/morph.rs`.
//! See benches/README.md for comparing against a saved baseline.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use glam::{DVec2, DVec3, Vec3};
use spritewalk::camera::Camera;
use spritewalk::frame::{object_light, shade_sprite, RenderOptions, Renderer};
use spritewalk::scene::{Light, Scene};
use spritewalk::shade::Mode;
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

fn bench_scene() -> Scene {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/bench-1000.toml");
    spritewalk::scene::load(&p).expect("assets/scenes/bench-1000.toml loads")
}

/// `scene` with its first `sprites` sprites and `lights` lights (repeating the scene's four).
fn variant(scene: &Scene, sprites: usize, lights: usize) -> Scene {
    let mut s = scene.clone();
    s.sprites.truncate(sprites);
    s.lights = (0..lights)
        .map(|i| {
            let l = scene.lights[i % scene.lights.len()];
            Light { position: l.position + DVec3::new(i as f64 * 0.7, 0.0, 0.0), ..l }
        })
        .collect();
    s
}

fn frame(r: &mut Renderer, s: &Scene, cam: &Camera, pm: &mut tiny_skia::Pixmap) {
    r.render_into(s, cam, pm);
    black_box(pm.data()[0]);
}

fn whole_frames(c: &mut Criterion) {
    let base = bench_scene();
    let cam = Camera::from_start(&base.camera);
    let mut g = c.benchmark_group("frame");
    g.sample_size(10).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    for (w, h) in [(640, 360), (1280, 720), (1920, 1080)] {
        for sprites in [100, 1000] {
            for lights in [1, 4, 8] {
                let s = variant(&base, sprites, lights);
                let mut r = Renderer::new(&s);
                let mut pm = tiny_skia::Pixmap::new(w, h).unwrap();
                let id = BenchmarkId::new(format!("{w}x{h}"), format!("{sprites}sprites-{lights}lights"));
                g.bench_function(id, |b| b.iter(|| frame(&mut r, &s, &cam, &mut pm)));
            }
        }
    }
    g.finish();
}

fn stages(c: &mut Criterion) {
    let base = bench_scene();
    let cam = Camera::from_start(&base.camera);
    let mut g = c.benchmark_group("stage");
    g.sample_size(10).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    // Background: a frame with no sprites is panorama + ground only.
    let empty = variant(&base, 0, 0);
    let mut r = Renderer::new(&empty);
    let mut pm = tiny_skia::Pixmap::new(1280, 720).unwrap();
    g.bench_function("background/1280x720", |b| b.iter(|| frame(&mut r, &empty, &cam, &mut pm)));
    // Panorama and ground each alone: the same frame looking up by 0.4 rad (a shift of 387 rows
    // at this focal length of 914 px: the horizon 27 rows below the bottom row, all sky) and
    // down by 0.4 (all ground). Each includes the clearing and packing of a whole frame.
    for (name, pitch) in [("panorama/1280x720", 0.4), ("ground/1280x720", -0.4)] {
        let cam = Camera { pitch, ..cam };
        let p = cam.projection(1280, 720);
        let (top, bottom) = (p.row_slope(0), p.row_slope(719));
        assert!(if pitch > 0.0 { bottom > 0.0 } else { top < 0.0 }, "{name}: rows of both kinds");
        g.bench_function(name, |b| b.iter(|| frame(&mut r, &empty, &cam, &mut pm)));
    }
    // Cull: the billboards of 10,000 sprites around the camera.
    let proj = cam.projection(1280, 720);
    let bases: Vec<DVec2> = (0..10_000).map(|i| DVec2::new((i % 100) as f64 - 50.0, (i / 100) as f64 - 50.0)).collect();
    g.bench_function("cull/10000", |b| {
        b.iter(|| {
            bases.iter().filter(|&&p| spritewalk::cull::Billboard::new(&proj, p, 0.5, 2.0, true).is_some()).count()
        })
    });
    // Shade: one sprite at asset resolution, four lights, per mode.
    let asset = &base.assets[0];
    let lights: Vec<_> = (0..4)
        .map(|i| object_light(Vec3::new(3.0 * (i as f32).cos(), 2.0, 3.0 * (i as f32).sin()), 0.6, Vec3::ONE))
        .collect();
    for mode in [Mode::Flat, Mode::Cylinder, Mode::NormalMap] {
        g.bench_function(BenchmarkId::new("shade", mode.name()), |b| {
            b.iter(|| shade_sprite(asset, black_box(0.3), &lights, 0.15, mode, false))
        });
    }
    // Composite: the 1,000-sprite frame unshaded, with and without the occlusion skip.
    for occlusion in [true, false] {
        let s = variant(&base, 1000, 0);
        let mut r = Renderer::new(&s);
        r.options = RenderOptions { mode: Some(Mode::Unshaded), occlusion, ..RenderOptions::default() };
        let name = if occlusion { "composite/front-to-back-skip" } else { "composite/no-skip" };
        g.bench_function(name, |b| b.iter(|| frame(&mut r, &s, &cam, &mut pm)));
    }
    g.finish();
}

criterion_group!(benches, whole_frames, stages);
criterion_main!(benches);
