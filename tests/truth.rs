//! Shading against the ray-cast truth of the baked objects (issue 3 item 4, issue 5).
//!
//! The objects are baked small into a temporary folder once — 64 px wide with 16 views for
//! the image-only modes, 128 px wide with 8 views for `normalmap` (at 64 px the column's
//! flutes are two texels wide, finer than one normal per texel can shade) — and the shaded
//! image (`frame::shade_sprite`, the `spritewalk shade` image) is compared with
//! `bake::render_truth` at the same size over covered pixels (`tradeoff::error`: RMSE of
//! premultiplied linear RGB). The albedo PNGs are 8-bit sRGB, so agreement is never exact.

use spritewalk::asset::SpriteAsset;
use spritewalk::bake::{self, Object};
use spritewalk::shade::Mode;
use spritewalk::tradeoff::{error, truth_lights, LightSetup, Shading, AMBIENT, TRUTH_SS, VIEWS};
use std::sync::OnceLock;

type Assets = Vec<(Object, SpriteAsset)>;

/// The four objects baked `width` px wide with `views` views.
fn bake_all(width: usize, views: usize) -> Assets {
    let dir = std::env::temp_dir().join(format!("spritewalk-truth-{}-{width}-{views}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Object::ALL
        .iter()
        .map(|&obj| {
            let d = dir.join(obj.name());
            bake::bake_asset(obj, &d, views, width).unwrap();
            (obj, SpriteAsset::load(&d).unwrap())
        })
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    out
}

/// 64 px, 16 views: for the image-only modes (baked once for all tests of this file).
fn assets() -> &'static Assets {
    static ASSETS: OnceLock<Assets> = OnceLock::new();
    ASSETS.get_or_init(|| bake_all(64, VIEWS))
}

/// 128 px, 8 views: for `normalmap` at reference yaws.
fn assets_128() -> &'static Assets {
    static ASSETS: OnceLock<Assets> = OnceLock::new();
    ASSETS.get_or_init(|| bake_all(128, 8))
}

fn rmse(obj: Object, asset: &SpriteAsset, mode: Mode, yaw_deg: f64, setup: LightSetup, shadows: bool) -> f64 {
    let yaw = yaw_deg.to_radians();
    let lights = setup.lights(asset.radius, asset.height, yaw as f32);
    let img = if mode == Mode::NormalMap {
        // The `spritewalk shade` image itself.
        spritewalk::frame::shade_sprite(asset, yaw, &lights, AMBIENT, mode, true)
    } else {
        Shading::new(asset, yaw, 0, &lights, mode, None).shade(&lights, AMBIENT)
    };
    let (w, h) = asset.size();
    let truth = bake::render_truth(obj, yaw as f32, w, h, &truth_lights(&lights), AMBIENT, shadows, TRUTH_SS);
    error(&img, &truth).0
}

/// The RMSE bar of `normalmap` against the noshadow truth (issue 3), on every object and light
/// set-up. The column under a grazing side light needs the filtered clamp of
/// `shade::basic::filtered_lambert`: its flutes' edges turn from lit to unlit within a texel,
/// where max(0, n̄·l) of the mean normal alone measured 0.026.
const NORMALMAP_BAR: f64 = 0.02;

#[test]
fn normalmap_matches_the_noshadow_truth_at_reference_yaws() {
    let mut worst = (0.0f64, String::new());
    for (obj, asset) in assets_128() {
        // 0°, 45° (the column's worst), 90° and 225°.
        for k in [0usize, 1, 2, 5] {
            let yaw = 360.0 * k as f64 / asset.view_count() as f64;
            for setup in LightSetup::ALL {
                let e = rmse(*obj, asset, Mode::NormalMap, yaw, setup, false);
                if e > worst.0 {
                    worst = (e, format!("{} yaw {yaw} {}", obj.name(), setup.name()));
                }
                assert!(
                    e <= NORMALMAP_BAR,
                    "normalmap RMSE {e:.4} > {NORMALMAP_BAR} for {} at yaw {yaw}°, {}",
                    obj.name(),
                    setup.name()
                );
            }
        }
    }
    eprintln!("worst normalmap RMSE at reference yaws (bar {NORMALMAP_BAR}): {:.4} ({})", worst.0, worst.1);
}

#[test]
fn shade_sprite_and_the_report_shade_the_same_image() {
    let (_, asset) = &assets()[3];
    let lights = LightSetup::Three.lights(asset.radius, asset.height, 0.3);
    for mode in Mode::ALL {
        let a = spritewalk::frame::shade_sprite(asset, 0.3, &lights, AMBIENT, mode, true);
        let b = Shading::new(asset, 0.3, 0, &lights, mode, None).shade(&lights, AMBIENT);
        assert_eq!(a, b, "{}", mode.name());
    }
}

#[test]
fn the_best_image_only_mode_halves_the_papers_error() {
    // A small case set: every object, on and between reference views, four light setups,
    // truth without and with shadows.
    let mut sums = [0.0f64; 3];
    let mut n = 0;
    for (obj, asset) in assets() {
        for yaw in [0.0, 11.25, 101.25] {
            for setup in [LightSetup::Side, LightSetup::Front, LightSetup::Overhead, LightSetup::Three] {
                for shadows in [false, true] {
                    for (i, mode) in [Mode::Cylinder, Mode::Hull, Mode::HullShadow].into_iter().enumerate() {
                        sums[i] += rmse(*obj, asset, mode, yaw, setup, shadows);
                    }
                    n += 1;
                }
            }
        }
    }
    let [cyl, hull, hull_shadow] = sums.map(|s| s / n as f64);
    eprintln!("mean RMSE over {n} cases: cylinder {cyl:.4}, hull {hull:.4}, hull-shadow {hull_shadow:.4}");
    assert!(hull <= 0.5 * cyl, "hull {hull:.4} is not at most half of cylinder's {cyl:.4}");
    assert!(hull_shadow <= 0.5 * cyl, "hull-shadow {hull_shadow:.4} vs cylinder {cyl:.4}");
}

#[test]
fn hull_shadow_beats_hull_against_the_shadow_truth() {
    // Lights that cast shadows onto the objects themselves: the ball on its pedestal from
    // above, the column's capital onto its shaft, the crown onto the trunk.
    let (mut plain, mut shadowed) = (0.0, 0.0);
    for (obj, asset) in assets() {
        for setup in [LightSetup::Overhead, LightSetup::Side, LightSetup::Back] {
            plain += rmse(*obj, asset, Mode::Hull, 0.0, setup, true);
            shadowed += rmse(*obj, asset, Mode::HullShadow, 0.0, setup, true);
        }
    }
    eprintln!("shadow truth: hull {plain:.4}, hull-shadow {shadowed:.4} (sums)");
    assert!(shadowed < plain, "hull-shadow {shadowed:.4} vs hull {plain:.4}");
}

#[test]
fn derivation_is_deterministic() {
    let (_, asset) = &assets()[2];
    let a = spritewalk::derive::derive(asset, spritewalk::derive::DeriveKind::Hull);
    let b = asset.for_mode(Mode::Hull);
    for (va, vb) in a.views.iter().zip(&b.views) {
        assert_eq!(va, vb);
    }
    assert!(b.has_normal && b.has_depth);
    // A derived asset answers for itself.
    assert!(std::ptr::eq(b.for_mode(Mode::Silhouette), b));
}

/// Diagnosis (run with `--ignored --nocapture`): the column's normalmap error at reference
/// yaws comes from its flutes, whose normals turn within a texel. Shading with each texel's
/// *mean* subsample normal (Lambert is linear in n) instead of the renormalised one removes
/// most of it under a front light (hence the bake keeps the mean normal's length); under a
/// side light the flutes' own terminators stay finer than a texel at 64 px.
#[test]
#[ignore]
fn diagnose_column_normalmap() {
    use glam::{DVec3, Vec3};
    use spritewalk::bake::raycast::Ray;
    let (obj, asset) = &assets()[0];
    let model = obj.model();
    let (w, h) = asset.size();
    let lights = LightSetup::Front.lights(asset.radius, asset.height, 0.0);
    let truth = bake::render_truth(*obj, 0.0, w, h, &truth_lights(&lights), AMBIENT, false, TRUTH_SS);
    let shaded = spritewalk::frame::shade_sprite(asset, 0.0, &lights, AMBIENT, Mode::NormalMap, false);
    let ss = 4;
    let (mut e_unit, mut e_mean, mut n) = (0.0f64, 0.0f64, 0);
    let view = &asset.views[0][0];
    for y in 0..h {
        for x in 0..w {
            let (mut sum, mut k, mut psum) = (DVec3::ZERO, 0, DVec3::ZERO);
            for j in 0..ss {
                for i in 0..ss {
                    let s = (x as f64 + (i as f64 + 0.5) / ss as f64) / w as f64 * 2.0 * model.radius - model.radius;
                    let hh = model.height * (1.0 - (y as f64 + (j as f64 + 0.5) / ss as f64) / h as f64);
                    let ray = Ray { origin: DVec3::new(s, hh, 10.0), dir: DVec3::new(0.0, 0.0, -1.0) };
                    if let Some(hit) = model.hit(&ray, 0.0, f64::INFINITY) {
                        sum += hit.n;
                        psum += hit.p;
                        k += 1;
                    }
                }
            }
            let t = truth.get(x, y);
            if k == 0 || t[3] <= 0.0 {
                continue;
            }
            let mean = (sum / k as f64).as_vec3();
            let p = (psum / k as f64).as_vec3();
            let a = view.albedo[view.idx(x, h - 1 - y)];
            let shade = |nn: Vec3| {
                let lit: f32 = lights.iter().map(|l| l.vector_at(p).dot(nn).max(0.0)).sum();
                [a[0] * (AMBIENT + lit), a[1] * (AMBIENT + lit), a[2] * (AMBIENT + lit)]
            };
            let (su, sm) = (shade(mean.normalize()), shade(mean));
            for c in 0..3 {
                e_unit += ((su[c] - t[c]) as f64 * t[3] as f64).powi(2);
                e_mean += ((sm[c] - t[c]) as f64 * t[3] as f64).powi(2);
            }
            n += 3;
        }
    }
    let img_err = error(&shaded, &truth).0;
    eprintln!(
        "column, front light, yaw 0: normalmap {img_err:.4}; own unit normal {:.4}; mean normal {:.4}",
        (e_unit / n as f64).sqrt(),
        (e_mean / n as f64).sqrt()
    );
}

/// Debugging aid: `SPRITEWALK_DEBUG=DIR,ASSET_DIR,OBJECT,LIGHT,MODE,YAW_DEG` writes the
/// truth, the shaded image and their difference (red: too bright, green: too dark, ×8) to
/// DIR (run with `--ignored`).
#[test]
#[ignore]
fn debug_images() {
    let Ok(spec) = std::env::var("SPRITEWALK_DEBUG") else { return };
    let p: Vec<&str> = spec.split(',').collect();
    let (dir, asset_dir) = (std::path::Path::new(p[0]), std::path::Path::new(p[1]));
    let obj = Object::from_name(p[2]).unwrap();
    let setup = LightSetup::ALL.into_iter().find(|l| l.name() == p[3]).unwrap();
    let mode = Mode::from_name(p[4]).unwrap();
    let yaw: f64 = p[5].parse::<f64>().unwrap().to_radians();
    let asset = SpriteAsset::load(asset_dir).unwrap();
    let lights = setup.lights(asset.radius, asset.height, yaw as f32);
    let (w, h) = asset.size();
    let truth = bake::render_truth(obj, yaw as f32, w, h, &truth_lights(&lights), AMBIENT, true, TRUTH_SS);
    let img = Shading::new(&asset, yaw, 0, &lights, mode, None).shade(&lights, AMBIENT);
    let mut d = img.clone();
    for (q, t) in d.data.iter_mut().zip(&truth.data) {
        let e: f32 = (0..3).map(|c| q[c] * q[3] - t[c] * t[3]).sum::<f32>() / 3.0;
        *q = [(e * 8.0).max(0.0), (-e * 8.0).max(0.0), 0.0, if q[3] > 0.0 || t[3] > 0.0 { 1.0 } else { 0.0 }];
    }
    truth.save_png(&dir.join("truth.png")).unwrap();
    img.save_png(&dir.join("shaded.png")).unwrap();
    d.save_png(&dir.join("error.png")).unwrap();
    eprintln!("RMSE {:.4} (truth with shadows)", error(&img, &truth).0);
}

#[test]
#[ignore]
fn debug_print_column() {
    let Ok(spec) = std::env::var("SPRITEWALK_DEBUG_COL") else { return };
    let p: Vec<&str> = spec.split(',').collect();
    let asset = SpriteAsset::load(std::path::Path::new(p[0])).unwrap();
    let mode = Mode::from_name(p[1]).unwrap();
    let (c, r0, r1): (usize, usize, usize) = (p[2].parse().unwrap(), p[3].parse().unwrap(), p[4].parse().unwrap());
    let d = asset.for_mode(mode);
    let v = &d.views[0][0];
    for r in r0..=r1 {
        let i = v.idx(c, r);
        eprintln!(
            "r {r}: alpha {:.3} n {:?} depth {:.4}",
            v.albedo[i][3],
            v.normal.as_ref().unwrap()[i],
            v.depth.as_ref().unwrap()[i]
        );
    }
}
