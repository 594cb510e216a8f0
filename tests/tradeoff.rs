//! `spritewalk tradeoff --quick`: the report's files, their content, and the figures.

use spritewalk::bake::Object;
use spritewalk::shade::Mode;
use spritewalk::tradeoff::{self, Config};

#[test]
fn quick_report_writes_table_csv_and_plot() {
    let dir = std::env::temp_dir().join(format!("spritewalk-tradeoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let t = std::time::Instant::now();
    let cfg = Config::quick();
    let summaries = tradeoff::report(&dir, &cfg).unwrap();
    eprintln!("quick report in {:.1} s", t.elapsed().as_secs_f64());

    // Every mode has a summary; the map modes one per resolution.
    for mode in Mode::ALL {
        let n = summaries.iter().filter(|s| s.mode == mode).count();
        assert_eq!(n, if mode.support_maps().is_some() { cfg.map_fractions.len() } else { 1 }, "{}", mode.name());
    }
    for s in &summaries {
        assert!(s.rmse.is_finite() && s.rmse >= 0.0 && s.ms > 0.0 && s.ms_screen > 0.0, "{s:?}");
    }
    // The upper bound is far better than unshaded albedo.
    let get = |m: Mode| tradeoff::default_summary(&summaries, m).unwrap().rmse;
    assert!(get(Mode::NormalMap) < 0.5 * get(Mode::Unshaded));

    let md = std::fs::read_to_string(dir.join("tradeoff.md")).unwrap();
    assert!(md.contains("## Summary per mode") && md.contains("## All rows"));
    for mode in Mode::ALL {
        assert!(md.contains(&format!("| {} |", mode.name())), "{}", mode.name());
    }
    let csv = std::fs::read_to_string(dir.join("tradeoff.csv")).unwrap();
    let combos: usize = tradeoff::combos(&cfg, cfg.width).len();
    let rows = cfg.objects.len() * cfg.yaws.len() * cfg.lights.len() * combos * 2;
    assert_eq!(csv.lines().count(), 1 + rows);
    assert!(csv.starts_with("object,mode,m,yaw_deg,on_view,light,shadows,ms,ms_screen,rmse,psnr\n"));
    let png = image::open(dir.join("tradeoff.png")).unwrap();
    assert!(png.width() >= 640 && png.height() >= 480);

    // The figures from the same (cached) assets.
    let assets = tradeoff::prepare_assets(&dir.join("assets"), &cfg.objects, cfg.width).unwrap();
    tradeoff::figures::modes_compare(&assets, &dir.join("modes_compare.png")).unwrap();
    let (obj, sphere) = assets.iter().find(|(o, _)| *o == Object::Sphere).unwrap();
    tradeoff::figures::figure9_10(*obj, sphere, Mode::Hull, &dir.join("figure9_10.png")).unwrap();
    let fig = image::open(dir.join("figure9_10.png")).unwrap().to_rgba8();
    // Three columns of lights, five rows (truth and four modes).
    assert!(fig.width() as usize > 3 * sphere.size().0 && fig.height() as usize > 5 * sphere.size().1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_figures_light_the_side_the_light_is_on() {
    // Sphere, light on the right: the right half of the ball is brighter than the left, in
    // the truth and in every shading mode that is not flat or unshaded.
    let dir = std::env::temp_dir().join(format!("spritewalk-tradeoff-side-{}", std::process::id()));
    let assets = tradeoff::prepare_assets(&dir, &[Object::Sphere], 64).unwrap();
    let (obj, asset) = &assets[0];
    let lights = tradeoff::LightSetup::Side.lights(asset.radius, asset.height, 0.0);
    let (w, h) = asset.size();
    let halves = |img: &spritewalk::color::LinearImage| {
        // Rows of the ball (its centre is at 1.21 m of 1.6 m).
        let row = ((1.0 - 1.21 / 1.6) * h as f64) as usize;
        let lum = |x: usize| {
            let p = img.get(x, row);
            (p[0] + p[1] + p[2]) * p[3]
        };
        ((0..w / 2).map(lum).sum::<f32>(), (w / 2..w).map(lum).sum::<f32>())
    };
    let truth = spritewalk::bake::render_truth(
        *obj,
        0.0,
        w,
        h,
        &tradeoff::truth_lights(&lights),
        tradeoff::AMBIENT,
        false,
        tradeoff::TRUTH_SS,
    );
    let (l, r) = halves(&truth);
    assert!(r > 1.5 * l, "truth {l} {r}");
    for mode in [Mode::Cylinder, Mode::NormalMap, Mode::Silhouette, Mode::Hull, Mode::HullShadow] {
        let img = tradeoff::Shading::new(asset, 0.0, 0, &lights, mode, None).shade(&lights, tradeoff::AMBIENT);
        let (l, r) = halves(&img);
        assert!(r > 1.5 * l, "{}: {l} {r}", mode.name());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
