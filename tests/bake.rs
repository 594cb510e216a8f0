//! Tests of the bake stage: exact intersections, coverage, lit truth, shadows, the asset
//! files (determinism, `sprite.toml`, 16-bit depth) and the CLI entry's errors.
//!
//! Small sizes (32–64 px) keep the whole file to a few seconds in release. The ignored test
//! `bake_committed_assets` writes the repository's `assets/` (run it with `--ignored`).

use glam::{DVec3, Vec3};
use spritewalk::bake::raycast::{Ray, Shape, Solid};
use spritewalk::bake::*;
use spritewalk::error::Error;
use std::path::{Path, PathBuf};

/// A fresh, empty temporary directory unique to this test process and `name`.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spritewalk-bake-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sphere_model(center: DVec3, r: f64, radius: f64, height: f64) -> Model {
    Model::new(
        radius,
        height,
        vec![Prim {
            solid: Solid::new(Shape::Sphere { center, radius: r }),
            material: Material::Plain([0.5, 0.5, 0.5]),
        }],
    )
}

#[test]
fn sphere_hit_by_hand() {
    let s = Shape::Sphere { center: DVec3::ZERO, radius: 1.0 };
    let ray = Ray { origin: DVec3::new(0.0, 0.0, 5.0), dir: DVec3::NEG_Z };
    let span = s.span(&ray).unwrap();
    let p = ray.at(span.t0);
    assert!((p - DVec3::Z).length() < 1e-12);
    assert!((span.n0 - DVec3::Z).length() < 1e-12);
    // Off-centre: x = 0.6 meets the sphere at z = 0.8, normal (0.6, 0, 0.8).
    let ray = Ray { origin: DVec3::new(0.6, 0.0, 5.0), dir: DVec3::NEG_Z };
    let span = s.span(&ray).unwrap();
    assert!((span.t0 - 4.2).abs() < 1e-12);
    assert!((span.n0 - DVec3::new(0.6, 0.0, 0.8)).length() < 1e-12);
}

#[test]
fn box_and_cylinder_hits_by_hand() {
    let b = Shape::Box { center: DVec3::new(0.0, 1.0, 0.0), half: DVec3::new(0.5, 1.0, 0.25), yaw: 0.0 };
    let ray = Ray { origin: DVec3::new(0.1, 0.5, 3.0), dir: DVec3::NEG_Z };
    let s = b.span(&ray).unwrap();
    assert!((s.t0 - 2.75).abs() < 1e-12 && (s.n0 - DVec3::Z).length() < 1e-12);
    assert!((s.t1 - 3.25).abs() < 1e-12 && (s.n1 + DVec3::Z).length() < 1e-12);
    let c = Shape::cylinder_y(DVec3::ZERO, 1.0, 1.0);
    let ray = Ray { origin: DVec3::new(5.0, 0.5, 0.0), dir: DVec3::NEG_X };
    let s = c.span(&ray).unwrap();
    assert!((s.t0 - 4.0).abs() < 1e-12 && (s.n0 - DVec3::X).length() < 1e-12);
}

#[test]
fn sphere_coverage_matches_its_area() {
    let (r, radius, height) = (0.4, 0.5, 1.0);
    let m = sphere_model(DVec3::new(0.0, 0.5, 0.0), r, radius, height);
    let w = 64;
    let h = view_height(radius as f32, height as f32, w);
    assert_eq!(h, 64);
    let v = raycast_model(&m, 0.3, w, h, 4);
    let covered: f64 = v.albedo.data.iter().map(|p| p[3] as f64).sum();
    let pixel = (2.0 * radius / w as f64) * (height / h as f64);
    let expect = std::f64::consts::PI * r * r / pixel;
    assert!((covered / expect - 1.0).abs() < 0.01, "{covered} vs {expect}");
}

#[test]
fn view_conventions_normal_and_depth() {
    // Sphere object, ball of radius 0.38 centred at (0, 1.21, 0).
    let obj = Object::Sphere;
    let (w, h) = (50, view_height(obj.radius(), obj.height(), 50));
    let row = ((1.0 - 1.21 / obj.height() as f64) * h as f64) as usize;
    for (yaw, n) in [(0.0f32, Vec3::Z), (std::f32::consts::FRAC_PI_2, Vec3::X)] {
        let v = raycast_view(obj, yaw, w, h, 2);
        let i = row * w + w / 2;
        let got = Vec3::from(v.normal[i]);
        assert!((got - n).length() < 0.08, "yaw {yaw}: {got}");
        // The front of the ball faces the camera: depth = −(p·d) ≈ −0.38.
        assert!((v.depth[i] + 0.38).abs() < 0.01, "{}", v.depth[i]);
        assert!(v.albedo.data[i][3] == 1.0);
        // Corners are empty, with zero normal and depth.
        assert_eq!(v.albedo.data[0], [0.0; 4]);
        assert_eq!((v.normal[0], v.depth[0]), ([0.0; 3], 0.0));
    }
}

#[test]
fn image_right_is_plus_x_in_view_zero() {
    // The statue raises its right arm (+x) with a torch above the head (top 2.035 m).
    let obj = Object::Statue;
    let (w, h) = (48, view_height(obj.radius(), obj.height(), 48));
    let v = raycast_view(obj, 0.0, w, h, 2);
    let top_rows = ((1.0 - 2.06 / obj.height()) * h as f32) as usize;
    let (mut left, mut right) = (0.0, 0.0);
    for y in 0..top_rows {
        for x in 0..w {
            let a = v.albedo.get(x, y)[3];
            if x < w / 2 {
                left += a;
            } else {
                right += a;
            }
        }
    }
    assert!(right > 0.0 && left == 0.0, "left {left} right {right}");
}

#[test]
fn views_differ_around_the_axis() {
    for obj in Object::ALL {
        let (w, h) = (32, view_height(obj.radius(), obj.height(), 32));
        let a = raycast_view(obj, 0.0, w, h, 1);
        let b = raycast_view(obj, std::f32::consts::FRAC_PI_2, w, h, 1);
        assert_ne!(a.albedo, b.albedo, "{}", obj.name());
    }
}

fn luminance(p: [f32; 4]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

#[test]
fn truth_lit_from_plus_x_is_brighter_on_the_right() {
    let obj = Object::Sphere;
    let (w, h) = (48, view_height(obj.radius(), obj.height(), 48));
    let light = TruthLight { position: Vec3::new(5.0, 1.2, 0.0), intensity: 1.0, color: Vec3::ONE };
    let img = render_truth(obj, 0.0, w, h, &[light], 0.1, false, 2);
    let (mut l, mut r) = (0.0, 0.0);
    for y in 0..h {
        for x in 0..w {
            let p = img.get(x, y);
            if x < w / 2 {
                l += luminance(p) * p[3];
            } else {
                r += luminance(p) * p[3];
            }
        }
    }
    assert!(r > 2.0 * l, "right {r} left {l}");
    // Coverage is the view's.
    let v = raycast_view(obj, 0.0, w, h, 2);
    assert!(img.data.iter().zip(&v.albedo.data).all(|(a, b)| a[3] == b[3]));
}

#[test]
fn light_at_a_surface_point_gives_no_nan() {
    let obj = Object::Sphere;
    let light = TruthLight { position: Vec3::new(0.0, 1.21, 0.38), intensity: 1.0, color: Vec3::ONE };
    let img = render_truth(obj, 0.0, 20, 32, &[light], 0.0, true, 3);
    assert!(img.data.iter().flatten().all(|c| c.is_finite()));
}

#[test]
fn shadow_darkens_the_point_behind_an_occluder() {
    // A wall facing +z and a ball in front of it; the light, off to the right, throws the
    // ball's shadow onto the wall at about x = −0.44 (hand-computed), height 0.5.
    let wall = Prim {
        solid: Solid::new(Shape::Box { center: DVec3::new(0.0, 0.5, -0.3), half: DVec3::new(0.6, 0.5, 0.1), yaw: 0.0 }),
        material: Material::Plain([0.6, 0.6, 0.6]),
    };
    let ball = Prim {
        solid: Solid::new(Shape::Sphere { center: DVec3::new(0.0, 0.5, 0.2), radius: 0.15 }),
        material: Material::Plain([0.6, 0.6, 0.6]),
    };
    let m = Model::new(0.6, 1.0, vec![wall, ball]);
    let light = [TruthLight { position: Vec3::new(2.0, 0.5, 2.0), intensity: 1.0, color: Vec3::ONE }];
    let (w, h) = (48, 40);
    let lit = truth_model(&m, 0.0, w, h, &light, 0.1, false, 2);
    let shad = truth_model(&m, 0.0, w, h, &light, 0.1, true, 2);
    let px = |s: f64| ((s + 0.6) / 1.2 * w as f64) as usize;
    let y = h / 2;
    let (a, b) = (lit.get(px(-0.44), y), shad.get(px(-0.44), y));
    assert!(b[0] < 0.5 * a[0], "shadowed {b:?} lit {a:?}");
    // Ambient remains in the shadow: albedo · ambient.
    assert!((b[0] - 0.06).abs() < 1e-4, "{b:?}");
    // Away from the shadow both agree.
    assert_eq!(lit.get(px(0.4), y), shad.get(px(0.4), y));
}

#[test]
fn same_result_on_one_thread() {
    let obj = Object::Column;
    let (w, h) = (24, view_height(obj.radius(), obj.height(), 24));
    let many = raycast_view(obj, 0.7, w, h, 3);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let one = pool.install(|| raycast_view(obj, 0.7, w, h, 3));
    assert_eq!(many, one);
}

fn dir_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    files.sort();
    files
}

#[test]
fn bake_is_deterministic_and_complete() {
    let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
    bake_asset(Object::Tree, &a, 3, 32).unwrap();
    bake_asset(Object::Tree, &b, 3, 32).unwrap();
    let (fa, fb) = (dir_bytes(&a), dir_bytes(&b));
    let names: Vec<&str> = fa.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "albedo_00.png",
            "albedo_01.png",
            "albedo_02.png",
            "depth_00.png",
            "depth_01.png",
            "depth_02.png",
            "normal_00.png",
            "normal_01.png",
            "normal_02.png",
            "sprite.toml"
        ]
    );
    assert!(fa == fb, "two bakes differ");
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn sprite_toml_and_layers_read_back() {
    let obj = Object::Column;
    let dir = temp_dir("toml");
    let w = 32;
    bake_asset(obj, &dir, 4, w).unwrap();
    let text = std::fs::read_to_string(dir.join("sprite.toml")).unwrap();
    let t: toml::Table = toml::from_str(&text).unwrap();
    let r = obj.radius() as f64;
    let close = |v: &toml::Value, x: f64| (v.as_float().unwrap() - x).abs() < 1e-6;
    assert!(close(&t["radius"], r));
    assert!(close(&t["height"], obj.height() as f64));
    assert_eq!(t["views"].as_integer(), Some(4));
    assert_eq!(t["albedo"].as_str(), Some("albedo_{k:02}.png"));
    assert_eq!(t["normal"].as_str(), Some("normal_{k:02}.png"));
    assert_eq!(t["depth"].as_str(), Some("depth_{k:02}.png"));
    let range: Vec<f64> = t["depth_range"].as_array().unwrap().iter().map(|v| v.as_float().unwrap()).collect();
    assert!(range.len() == 2 && (range[0] + r).abs() < 1e-6 && (range[1] - r).abs() < 1e-6);

    // View 1 (yaw 90°): the layers decode back to the ray-cast values.
    let h = view_height(obj.radius(), obj.height(), w);
    let v = raycast_view(obj, std::f32::consts::FRAC_PI_2, w, h, 4);
    let albedo = image::open(dir.join("albedo_01.png")).unwrap().to_rgba8();
    let depth = image::open(dir.join("depth_01.png")).unwrap();
    let depth = depth.as_luma16().expect("16-bit grey depth");
    assert_eq!((albedo.width() as usize, albedo.height() as usize), (w, h));
    let step = 2.0 * obj.radius() / 65535.0;
    for (i, p) in v.albedo.data.iter().enumerate() {
        let (x, y) = ((i % w) as u32, (i / w) as u32);
        let a = albedo.get_pixel(x, y);
        assert_eq!(a[3], spritewalk::color::to_u8(p[3]));
        let code = depth.get_pixel(x, y)[0];
        if p[3] > 0.0 {
            let back = decode_depth(code, [-obj.radius(), obj.radius()]);
            assert!((back - v.depth[i]).abs() <= step, "{back} vs {}", v.depth[i]);
        } else {
            assert_eq!((a[0], a[1], a[2], code), (0, 0, 0, 0));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn depth_code_round_trips() {
    let range = [-0.6f32, 0.6];
    let step = (range[1] - range[0]) / 65535.0;
    for i in 0..=10_000 {
        let d = range[0] + (range[1] - range[0]) * i as f32 / 10_000.0;
        let back = decode_depth(encode_depth(d, range), range);
        assert!((back - d).abs() <= step, "{d} -> {back}");
    }
    assert_eq!(encode_depth(-5.0, range), 0);
    assert_eq!(encode_depth(5.0, range), 65535);
    assert_eq!(encode_depth(f32::NAN, range), 0);
}

#[test]
fn cli_rejects_bad_input() {
    let dir = temp_dir("cli");
    let err = bake_cli("teapot", &dir.join("x"), 16, 64).unwrap_err();
    match err {
        Error::Usage(m) => assert!(m.contains("teapot") && m.contains("column") && m.contains("ground")),
        other => panic!("{other}"),
    }
    for (views, width) in [(0, 64), (1025, 64), (16, 0), (16, 4097)] {
        let e = bake_cli("sphere", &dir.join("s"), views, width).unwrap_err();
        assert!(matches!(e, Error::Usage(_)), "{views} {width}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_writes_textures() {
    let dir = temp_dir("tex");
    let pano = dir.join("p").join("pano.png");
    bake_cli("panorama", &pano, 16, 128).unwrap();
    let img = image::open(&pano).unwrap();
    assert_eq!((img.width(), img.height()), (128, 32));
    let g = dir.join("g.png");
    bake_cli("ground", &g, 16, 64).unwrap();
    let img = image::open(&g).unwrap();
    assert_eq!((img.width(), img.height()), (64, 64));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes the committed assets: `cargo test --release --test bake -- --ignored bake_committed_assets`.
#[test]
#[ignore]
fn bake_committed_assets() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    let t = std::time::Instant::now();
    bake_all_assets(&root).unwrap();
    eprintln!("baked all assets in {:.1} s", t.elapsed().as_secs_f64());
}

/// Writes lit truth previews (with shadows) of every object to `target/bake-preview/`, to
/// look at: `cargo test --release --test bake -- --ignored preview_truth`.
#[test]
#[ignore]
fn preview_truth() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target").join("bake-preview");
    std::fs::create_dir_all(&dir).unwrap();
    let lights = [
        TruthLight { position: Vec3::new(4.0, 3.0, 2.0), intensity: 0.8, color: Vec3::new(1.0, 0.95, 0.9) },
        TruthLight { position: Vec3::new(-3.0, 1.0, 1.0), intensity: 0.3, color: Vec3::new(0.6, 0.7, 1.0) },
    ];
    for obj in Object::ALL {
        let w = 256;
        let h = view_height(obj.radius(), obj.height(), w);
        let img = render_truth(obj, 0.5, w, h, &lights, 0.15, true, 4);
        img.save_png(&dir.join(format!("{}_truth.png", obj.name()))).unwrap();
    }
}
