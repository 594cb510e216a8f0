//! The paper's model in use: maps re-evaluated only on change, `cylinder` against
//! `cylinder-literal`, continuity when a light crosses the axis, lights on the rim.

mod common;
use glam::{DVec2, DVec3, Vec3};
use spritewalk::asset::SpriteAsset;
use spritewalk::camera::Camera;
use spritewalk::frame::{object_light, shade_sprite, Renderer};
use spritewalk::scene::{Falloff, Light, Scene, SpriteInstance};
use spritewalk::shade::cylinder::{column_geometry, Facing};
use spritewalk::shade::support::{literal_keeps, rim_components, rim_points};
use spritewalk::shade::Mode;
use std::path::Path;
use std::sync::{Arc, OnceLock};

fn column() -> Arc<SpriteAsset> {
    static A: OnceLock<Arc<SpriteAsset>> = OnceLock::new();
    A.get_or_init(|| {
        Arc::new(SpriteAsset::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sprites/column")).unwrap())
    })
    .clone()
}

fn scene() -> Scene {
    let mut s = Scene::empty(160, 90);
    s.assets.push(column());
    for (i, (x, z)) in [(0.0, -6.0), (2.5, -9.0), (-2.0, -12.0)].into_iter().enumerate() {
        s.sprites.push(SpriteInstance { asset: 0, position: DVec2::new(x, z), yaw: i as f64, scale: 1.0 });
    }
    let l = |p: [f64; 3]| Light {
        position: DVec3::from_array(p),
        intensity: 0.7,
        color: Vec3::ONE,
        falloff: Falloff::None,
    };
    s.lights = vec![l([4.0, 3.0, -4.0]), l([-5.0, 4.0, -8.0])];
    s
}

fn cam(x: f64, z: f64, yaw_deg: f64) -> Camera {
    Camera {
        position: DVec2::new(x, z),
        eye_height: 1.6,
        yaw: yaw_deg.to_radians(),
        hfov: 70f64.to_radians(),
        pitch: 0.0,
    }
}

#[test]
fn maps_are_re_evaluated_only_when_a_support_or_light_moves() {
    let mut s = scene();
    let mut r = Renderer::new(&s);
    r.render(&s, &cam(0.0, 0.0, 0.0), 160, 90);
    assert_eq!(r.stats.drawn, 3);
    assert_eq!(r.stats.maps_built, 3 * 2, "first frame: one map per sprite and light");
    let per_sprite = |r: &Renderer| (0..3).map(|i| r.sprite_maps_rebuilt(i)).collect::<Vec<_>>();
    // Turning the camera, walking and rotating a sprite: no re-evaluation.
    // (Turning changes the sprites' depth along the view axis, so a sprite may be drawn from
    // another mip level whose maps are then built once: a first evaluation, not a re-evaluation.)
    r.render(&s, &cam(0.0, 0.0, 8.0), 160, 90);
    assert_eq!(r.stats.maps_rebuilt, 0, "turning");
    r.render(&s, &cam(0.05, -0.1, 8.0), 160, 90);
    assert_eq!(r.stats.maps_rebuilt, 0, "walking");
    s.sprites[1].yaw += 1.0;
    r.render(&s, &cam(0.05, -0.1, 8.0), 160, 90);
    assert_eq!(r.stats.maps_rebuilt, 0, "rotating a sprite");
    assert_eq!(per_sprite(&r), vec![0, 0, 0]);
    // Moving one sprite re-evaluates its own maps (both lights), nobody else's.
    s.sprites[1].position.x += 0.3;
    r.render(&s, &cam(0.05, -0.1, 8.0), 160, 90);
    assert_eq!(r.stats.maps_rebuilt, 2);
    assert_eq!(per_sprite(&r), vec![0, 2, 0]);
    // Moving light 0 re-evaluates light 0's map of every sprite, and only that one.
    s.lights[0].position.y += 0.5;
    r.render(&s, &cam(0.05, -0.1, 8.0), 160, 90);
    assert_eq!(r.stats.maps_rebuilt, 3);
    assert_eq!(per_sprite(&r), vec![1, 3, 1]);
}

#[test]
fn a_renderer_kept_across_edits_draws_what_a_fresh_one_draws() {
    // The maps' stamps (lights' version, sprite position) and the colours kept per frame must
    // follow every edit: a light's colour, intensity and position, a sprite moved, a light
    // added and removed; each frame against a renderer made for it.
    let mut s = scene();
    let mut kept = Renderer::new(&s);
    let camera = cam(0.05, -0.1, 8.0);
    let edits: [fn(&mut Scene); 7] = [
        |_| {},
        |s| s.lights[0].color = Vec3::new(1.0, 0.3, 0.2),
        |s| s.lights[1].intensity = 0.2,
        |s| s.lights[0].position.x -= 1.5,
        |s| s.sprites[2].position.y += 0.7,
        |s| s.lights.push(Light { position: DVec3::new(0.0, 5.0, -3.0), ..s.lights[0] }),
        |s| {
            s.lights.remove(0);
        },
    ];
    for (i, edit) in edits.iter().enumerate() {
        edit(&mut s);
        let a = kept.render(&s, &camera, 160, 90).data().to_vec();
        let b = Renderer::new(&s).render(&s, &camera, 160, 90).data().to_vec();
        assert!(a == b, "edit {i}: the kept renderer differs from a fresh one");
    }
}

/// Shaded image as linear RGBA rows.
fn shade(mode: Mode, light: Vec3, yaw: f64) -> spritewalk::color::LinearImage {
    shade_sprite(&column(), yaw, &[object_light(light, 0.8, Vec3::ONE)], 0.1, mode, false)
}

#[test]
fn cylinder_and_literal_agree_where_the_literal_test_keeps_the_light() {
    let a = column();
    let m = rim_components(a.map_resolution);
    for (light, yaw) in
        [(Vec3::new(3.0, 2.0, 1.0), 0.0), (Vec3::new(-2.0, 1.0, 2.5), 0.7), (Vec3::new(0.5, 4.0, -3.0), 2.0)]
    {
        let (c, l) = (shade(Mode::Cylinder, light, yaw), shade(Mode::CylinderLiteral, light, yaw));
        let facing = Facing::from_yaw(yaw as f32);
        let mut kept = 0;
        for x in 0..c.width {
            let j = column_geometry(x, c.width, a.radius, &facing, m).j;
            let same = (0..c.height).all(|y| c.get(x, y) == l.get(x, y));
            if literal_keeps(light, j, m) {
                kept += 1;
                assert!(same, "column {x} (j = {j}) keeps the light but differs");
            }
        }
        assert!(kept > 0, "the case should keep the light somewhere");
    }
}

fn max_diff(a: &spritewalk::color::LinearImage, b: &spritewalk::color::LinearImage) -> f32 {
    a.data.iter().zip(&b.data).flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs())).fold(0.0, f32::max)
}

#[test]
fn cylinder_is_continuous_when_a_light_crosses_the_axis() {
    // A light passing over the axis at 5 m in steps of 1 mm: `cylinder` changes by about the
    // step's worth; the literal sub-space test flips whole columns at once.
    let step = 0.001;
    let (mut cyl, mut lit) = (0.0f32, 0.0f32);
    let mut prev: Option<(spritewalk::color::LinearImage, spritewalk::color::LinearImage)> = None;
    for i in -5..=5 {
        let p = Vec3::new(i as f32 * step, 5.0, 0.0);
        let now = (shade(Mode::Cylinder, p, 0.0), shade(Mode::CylinderLiteral, p, 0.0));
        if let Some((c, l)) = &prev {
            cyl = cyl.max(max_diff(c, &now.0));
            lit = lit.max(max_diff(l, &now.1));
        }
        prev = Some(now);
    }
    // A 1 mm move of a light 5 m away turns its vectors by ~0.0002 rad: changes ~1e-3 at most.
    assert!(cyl < 2e-3, "cylinder jumps by {cyl}");
    assert!(lit > 0.05, "the literal test should jump when the light crosses the axis (it changed {lit})");
}

#[test]
fn a_light_on_a_rim_point_gives_finite_colours() {
    let a = column();
    let m = rim_components(a.map_resolution);
    for j in [0, m / 4, m / 2, 3 * m / 4] {
        let (pu, pl) = rim_points(j, m, a.radius, a.height);
        for p in [pu, pl, Vec3::new(0.0, a.height / 2.0, 0.0), Vec3::ZERO] {
            for mode in Mode::ALL {
                let img = shade_sprite(&a, 0.3, &[object_light(p, 1.0, Vec3::ONE)], 0.1, mode, true);
                assert!(img.data.iter().flatten().all(|v| v.is_finite() && *v >= 0.0), "{} light at {p}", mode.name());
            }
        }
    }
}

#[test]
fn a_light_on_the_right_lights_the_right_side() {
    // Seen from yaw 0 the image's right is +x. With a light at +x the right half of the
    // shaded column is brighter than the left, in every mode that shades.
    for mode in [Mode::Cylinder, Mode::NormalMap] {
        let img = shade(mode, Vec3::new(6.0, 1.5, 1.0), 0.0);
        let half = |right: bool| -> f32 {
            let xs = if right { img.width / 2..img.width } else { 0..img.width / 2 };
            xs.flat_map(|x| (0..img.height).map(move |y| (x, y))).map(|(x, y)| img.get(x, y)[1]).sum()
        };
        assert!(half(true) > 1.5 * half(false), "{}: right {} left {}", mode.name(), half(true), half(false));
    }
}

#[test]
fn without_the_map_cache_every_map_is_rebuilt_every_frame_to_the_same_bytes() {
    // `--no-map-cache` (the timedemo's switch to measure this skip): every light map of every
    // drawn sprite re-evaluated each frame, and the frames the same as with the cache.
    let s = scene();
    let (mut cached, mut anew) = (Renderer::new(&s), Renderer::new(&s));
    anew.options.map_cache = false;
    for (i, c) in [cam(0.0, 0.0, 0.0), cam(0.05, -0.1, 4.0), cam(0.1, -0.2, 8.0)].iter().enumerate() {
        let a = cached.render(&s, c, 160, 90).data().to_vec();
        let b = anew.render(&s, c, 160, 90).data().to_vec();
        assert!(a == b, "frame {i} differs without the map cache");
        if i > 0 {
            assert_eq!(cached.stats.maps_rebuilt, 0, "frame {i}");
            // (A sprite at a mip level not drawn before has its maps built, not rebuilt.)
            let made = anew.stats.maps_rebuilt + anew.stats.maps_built;
            assert_eq!(made, anew.stats.drawn * s.lights.len(), "frame {i}");
            assert!(anew.stats.maps_rebuilt > 0, "frame {i}");
        }
    }
}
