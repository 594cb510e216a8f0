//! The binary as a user runs it: subcommands, exit codes, and every kind of bad input giving
//! status 2 with a message naming the file, the line and what was expected — never a panic.

mod common;
use common::*;
use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spritewalk")).args(args).output().expect("runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Renders `scene` and expects exit status 2, no panic, and all of `needles` in stderr.
fn expect_bad_input(name: &str, scene: &Path, dir: &Path, needles: &[&str]) {
    let o = run(&["render", scene.to_str().unwrap(), "--out", dir.join("o.png").to_str().unwrap()]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {e}");
    assert!(!e.contains("panicked"), "{name}: {e}");
    for n in needles {
        assert!(e.contains(n), "{name}: expected `{n}` in: {e}");
    }
}

/// Runs `render` on a scene text and expects exit status 2 with all of `needles` in stderr.
fn bad_scene(name: &str, text: &str, needles: &[&str]) {
    let dir = temp_dir(name);
    write_sprite(&dir.join("sprite"), 8, 16, 2, false);
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    expect_bad_input(name, &p, &dir, needles);
}

const CAMERA: &str = "[camera]\nposition = [0.0, 5.0]\n";

#[test]
fn malformed_toml_names_line_and_column() {
    bad_scene("malformed", &format!("{CAMERA}[output]\nwidth = 64\nheight = = 3\n"), &["scene.toml:5:"]);
}

#[test]
fn unknown_key_is_named() {
    bad_scene(
        "unknown",
        &format!("{CAMERA}[output]\nwidth = 64\nheight = 48\ncolour = 3\n"),
        &["scene.toml:6:", "colour"],
    );
}

#[test]
fn wrong_type_is_named() {
    bad_scene("wrongtype", "[camera]\nposition = \"here\"\n", &["scene.toml:2:", "position"]);
}

#[test]
fn missing_camera_table() {
    bad_scene("nocamera", "[output]\nwidth = 64\nheight = 48\n", &["scene.toml", "camera"]);
}

/// Bad values are reported at their key's line (not only their table's).
#[test]
fn nan_and_infinity_are_refused() {
    bad_scene("nan", "[camera]\nposition = [nan, 5.0]\n", &["scene.toml:2:", "finite"]);
    bad_scene(
        "inf",
        &format!("{CAMERA}[[light]]\nposition = [1.0, inf, 0.0]\nintensity = 1.0\n"),
        &["scene.toml:4:", "[[light]] #1", "finite"],
    );
}

#[test]
fn out_of_range_numbers() {
    bad_scene("fov", "[camera]\nposition = [0.0, 5.0]\nhfov_deg = 0.0\n", &["scene.toml:3:", "hfov_deg"]);
    bad_scene(
        "scale",
        &format!("{CAMERA}[[sprite]]\nasset = \"sprite\"\nposition = [0.0, 0.0]\nscale = -1.0\n"),
        &["scene.toml:6:", "[[sprite]] #1", "scale"],
    );
    bad_scene("mode", &format!("{CAMERA}[shading]\nmode = \"phong\"\n"), &["scene.toml:4:", "phong", "cylinder"]);
}

#[test]
fn missing_files_are_named() {
    // The missing file, and where the scene names it.
    bad_scene(
        "noasset",
        &format!("{CAMERA}[[sprite]]\nasset = \"nothere\"\nposition = [0.0, 0.0]\n"),
        &["nothere", "scene.toml:4: [[sprite]] #1 `asset`"],
    );
    bad_scene(
        "nopano",
        &format!("{CAMERA}[panorama]\nimage = \"sky.png\"\n"),
        &["sky.png", "scene.toml:4: [panorama] `image`"],
    );
    let o = run(&["render", "/nonexistent/scene.toml", "--out", "/tmp/x.png"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/scene.toml"));
}

#[test]
fn grove_count_past_the_bound() {
    bad_scene(
        "grove",
        &format!("{CAMERA}[[grove]]\nasset = \"sprite\"\ncount = 1000000000\narea = [0.0, 0.0, 1.0, 1.0]\n"),
        &["scene.toml:5:", "[[grove]] #1", "count"],
    );
}

/// Renders a scene using a sprite folder that `spoil` has damaged; expects status 2 and
/// all of `needles`.
fn bad_sprite(name: &str, spoil: impl FnOnce(&Path), needles: &[&str]) {
    let dir = temp_dir(name);
    write_sprite(&dir.join("sprite"), 8, 16, 3, true);
    spoil(&dir.join("sprite"));
    let p = dir.join("scene.toml");
    std::fs::write(&p, format!("{CAMERA}[[sprite]]\nasset = \"sprite\"\nposition = [0.0, 0.0]\n")).unwrap();
    expect_bad_input(name, &p, &dir, needles);
}

fn edit_toml(dir: &Path, from: &str, to: &str) {
    let p = dir.join("sprite.toml");
    let t = std::fs::read_to_string(&p).unwrap();
    assert!(t.contains(from));
    std::fs::write(&p, t.replace(from, to)).unwrap();
}

#[test]
fn sprite_asset_errors() {
    bad_sprite(
        "notpng",
        |d| std::fs::write(d.join("albedo_01.png"), b"GIF89a not a png").unwrap(),
        &["albedo_01.png", "PNG"],
    );
    bad_sprite(
        "sizes",
        |d| image::RgbaImage::new(9, 16).save(d.join("albedo_02.png")).unwrap(),
        &["albedo_02.png", "9x16", "same size"],
    );
    bad_sprite("radius", |d| edit_toml(d, "radius = 0.5", "radius = 0.0"), &["sprite.toml:1:", "radius"]);
    bad_sprite("height", |d| edit_toml(d, "height = 2.0", "height = -2.0"), &["sprite.toml:2:", "height"]);
    bad_sprite("views0", |d| edit_toml(d, "views = 3", "views = 0"), &["sprite.toml:3:", "views"]);
    bad_sprite("views_million", |d| edit_toml(d, "views = 3", "views = 1000000"), &["sprite.toml", "views"]);
    bad_sprite("nanradius", |d| edit_toml(d, "radius = 0.5", "radius = nan"), &["sprite.toml:1:", "radius"]);
    bad_sprite("badtoml", |d| edit_toml(d, "views = 3", "views = [3"), &["sprite.toml:4:"]);
    bad_sprite("unknownkey", |d| edit_toml(d, "views = 3", "views = 3\nshine = 1"), &["sprite.toml:4:", "shine"]);
    bad_sprite("missingview", |d| std::fs::remove_file(d.join("albedo_02.png")).unwrap(), &["albedo_02.png"]);
    bad_sprite(
        "normal_size",
        |d| image::RgbaImage::new(4, 4).save(d.join("normal_00.png")).unwrap(),
        &["normal_00.png", "4x4"],
    );
}

#[test]
fn a_missing_optional_layer_is_left_out_with_a_note() {
    // SPEC §2: a missing optional layer switches off what needs it, with a note, never an
    // error: a normal layer named but missing for one view, and a depth layer without its
    // range (read as the support's −R..R).
    let dir = temp_dir("missinglayer");
    let sprite = dir.join("sprite");
    write_sprite(&sprite, 8, 16, 3, true);
    std::fs::remove_file(sprite.join("normal_01.png")).unwrap();
    edit_toml(&sprite, "depth_range = [-0.5, 0.5]\n", "");
    let out = dir.join("o.png");
    let o = run(&[
        "shade",
        sprite.to_str().unwrap(),
        "--yaw",
        "30",
        "--light",
        "1,1,1,1",
        "--mode",
        "normalmap",
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    assert!(e.contains("normal_01.png is missing") && e.contains("falls back to `cylinder`"), "{e}");
    assert!(image::open(&out).is_ok());
    // The same view shaded with the range written as the default gives the same image.
    edit_toml(&sprite, "views = 3", "views = 3\ndepth_range = [-0.5, 0.5]");
    let out2 = dir.join("o2.png");
    let mut args: Vec<&str> = vec!["shade", sprite.to_str().unwrap(), "--yaw", "30", "--light", "1,1,1,1"];
    args.extend(["--mode", "normalmap", "--out", out2.to_str().unwrap()]);
    assert_eq!(run(&args).status.code(), Some(0));
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&out2).unwrap());
}

#[test]
fn bake_truth_writes_the_lit_view() {
    // SPEC §6: `bake` also renders the lit truth of a view, the size of the baked views.
    let dir = temp_dir("truth");
    let png = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let truth = |out: &str, extra: &[&str]| {
        let mut args = vec!["bake", "sphere", "--truth", "--yaw", "30", "--width", "32", "--out", out];
        args.extend(extra);
        run(&args)
    };
    let (dark, lit, shadowed) = (png("dark.png"), png("lit.png"), png("shadowed.png"));
    assert_eq!(truth(&dark, &[]).status.code(), Some(0));
    assert_eq!(truth(&lit, &["--light", "2,2,1,1"]).status.code(), Some(0));
    assert_eq!(truth(&shadowed, &["--light", "2,2,1,1", "--shadows"]).status.code(), Some(0));
    let (d, l) = (image::open(&dark).unwrap().to_rgba8(), image::open(&lit).unwrap().to_rgba8());
    assert_eq!(d.width(), 32);
    assert_eq!(d.dimensions(), l.dimensions());
    let sum = |i: &image::RgbaImage| i.pixels().map(|p| p[0] as u64 + p[1] as u64 + p[2] as u64).sum::<u64>();
    assert!(sum(&l) > sum(&d), "a light brightens the view");
    // The sphere is convex: its own shadow is its dark side, which the light never reached.
    let s = image::open(&shadowed).unwrap().to_rgba8();
    assert_eq!(s.dimensions(), l.dimensions());
    // The statue on its pedestal, lit from high on one side, shadows parts of itself: the
    // shadowed truth darkens some pixels and brightens none (within rounding), and keeps the
    // same silhouette.
    let statue = |out: &str, extra: &[&str]| {
        let mut args = vec!["bake", "statue", "--truth", "--yaw", "0", "--width", "48", "--out", out];
        args.extend(["--light", "1.5,2.5,0.5,2"]);
        args.extend(extra);
        run(&args)
    };
    let (plain, shaded) = (png("statue.png"), png("statue-shadows.png"));
    assert_eq!(statue(&plain, &[]).status.code(), Some(0));
    assert_eq!(statue(&shaded, &["--shadows"]).status.code(), Some(0));
    let (p, q) = (image::open(&plain).unwrap().to_rgba8(), image::open(&shaded).unwrap().to_rgba8());
    let mut darker = 0;
    for (a, b) in p.pixels().zip(q.pixels()) {
        assert_eq!(a[3], b[3], "the same silhouette");
        assert!((0..3).all(|c| b[c] <= a[c].saturating_add(1)), "a shadow brightens nothing: {a:?} -> {b:?}");
        darker += (0..3).any(|c| b[c] + 8 < a[c]) as usize;
    }
    assert!(darker > 20, "the statue shadows itself: {darker} pixels darker by more than 8 steps");
    let o = run(&["bake", "panorama", "--truth", "--out", &png("p.png")]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn huge_png_header_is_refused_before_allocating() {
    bad_sprite(
        "hugepng",
        |d| {
            // A valid PNG signature and IHDR claiming 100000×100000, and nothing else.
            let mut b = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
            let mut ihdr = b"IHDR".to_vec();
            ihdr.extend_from_slice(&100_000u32.to_be_bytes());
            ihdr.extend_from_slice(&100_000u32.to_be_bytes());
            ihdr.extend_from_slice(&[8, 6, 0, 0, 0]);
            b.extend_from_slice(&13u32.to_be_bytes());
            b.extend_from_slice(&ihdr);
            b.extend_from_slice(&crc32(&ihdr).to_be_bytes());
            std::fs::write(d.join("albedo_00.png"), b).unwrap();
        },
        &["albedo_00.png"],
    );
}

#[test]
fn bad_arguments_exit_2() {
    let dir = temp_dir("args");
    let scene = write_scene(&dir, "");
    let s = scene.to_str().unwrap();
    for args in [
        vec!["render", s, "--out", "/tmp/o.png", "--camera", "1,2"],
        vec!["render", s, "--out", "/tmp/o.png", "--size", "0x5"],
        vec!["render", s, "--out", "/tmp/o.png", "--mode", "phong"],
        vec!["timedemo", s, "--frames", "0"],
        vec!["bake", "teapot", "--out", "/tmp/teapot"],
        vec!["nosuchcommand"],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
}

#[test]
fn render_writes_a_png_of_the_requested_size() {
    let dir = temp_dir("render");
    let scene = write_scene(&dir, "");
    let out = dir.join("frame.png");
    let o = run(&[
        "render",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--size",
        "80x40",
        "--camera",
        "0.5,6,10",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).unwrap();
    assert_eq!((img.width(), img.height()), (80, 40));
}

#[test]
fn timedemo_prints_json() {
    let dir = temp_dir("timedemo");
    let scene = write_scene(&dir, "");
    let o = run(&["timedemo", scene.to_str().unwrap(), "--frames", "5", "--json", "--path", "orbit"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for key in ["\"frames\": 5", "min_ms", "median_ms", "p95_ms", "max_ms", "fps"] {
        assert!(out.contains(key), "{out}");
    }
}

#[test]
fn timedemo_measures_the_budgets_error_against_the_exact_frames() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/default.toml");
    let demo = |extra: &[&str]| {
        let mut args = vec!["timedemo", scene.to_str().unwrap(), "--frames", "4", "--size", "160x90", "--path"];
        args.extend(["orbit", "--json", "--error"]);
        args.extend(extra);
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // Every morph made: the frames are the exact ones.
    let exact = demo(&["--no-morph-budget"]);
    assert!(exact.contains("\"stand_ins\": 0,") && exact.contains("\"frames_differing\": 0,"), "{exact}");
    // One texel a frame: most morphs wait, and the frames differ.
    let budgeted = demo(&["--morph-budget", "1"]);
    assert!(!budgeted.contains("\"stand_ins\": 0,"), "{budgeted}");
    assert!(!budgeted.contains("\"frames_differing\": 0,"), "{budgeted}");
    let help = String::from_utf8_lossy(&run(&["walk", "--help"]).stdout).into_owned();
    assert!(help.contains("--morph-budget") && help.contains("--no-morph-budget"), "{help}");
}

#[test]
fn shade_writes_the_asset_resolution() {
    let dir = temp_dir("shade");
    write_sprite(&dir.join("sprite"), 24, 48, 8, true);
    for mode in ["unshaded", "flat", "cylinder", "cylinder-literal", "normalmap"] {
        let out = dir.join(format!("{mode}.png"));
        let o = run(&[
            "shade",
            dir.join("sprite").to_str().unwrap(),
            "--yaw",
            "-30",
            "--light",
            "3,2,1,0.9",
            "--light",
            "-2,3,1,0.4,1,0.5,0.5",
            "--mode",
            mode,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{mode}: {}", stderr(&o));
        let img = image::open(&out).unwrap().to_rgba8();
        assert_eq!((img.width(), img.height()), (24, 48));
        // Straight alpha: the transparent margin stays transparent.
        assert_eq!(img.get_pixel(0, 0)[3], 0);
    }
}

#[test]
fn modes_lists_every_mode_with_its_layers() {
    let o = run(&["modes"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for m in ["unshaded", "flat", "cylinder", "cylinder-literal", "normalmap"] {
        assert!(out.lines().any(|l| l.starts_with(m)), "{out}");
    }
    assert!(out.contains("albedo+normal+depth"));
}

#[test]
fn help_explains_the_commands() {
    let o = run(&["--help"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for c in ["walk", "render", "timedemo", "shade", "bake", "tradeoff", "modes", "Esc"] {
        assert!(out.contains(c), "{out}");
    }
}

#[test]
fn every_skip_has_a_switch() {
    // Issue 8: a switch per skip, so that its effect can be measured; all at once here.
    let dir = temp_dir("timedemo-switches");
    let scene = write_scene(&dir, "");
    let switches = [
        "--no-morph-skips",
        "--no-cull",
        "--no-mips",
        "--no-occlusion",
        "--no-hidden-skip",
        "--no-morph-cache",
        "--no-map-cache",
        "--no-spans",
        "--no-light-cull",
        "--no-hoist",
        "--no-avx2",
    ];
    let mut args = vec!["timedemo", scene.to_str().unwrap(), "--frames", "2", "--json"];
    args.extend(switches);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("median_ms"));
    let help = String::from_utf8_lossy(&run(&["timedemo", "--help"]).stdout).into_owned();
    for s in switches {
        assert!(help.contains(s), "timedemo --help lacks {s}");
    }
}

#[test]
fn shade_takes_the_folder_or_its_sprite_toml() {
    // A user may point at the asset's sprite.toml rather than its folder: the same image.
    let dir = temp_dir("shadetoml");
    let sprite = dir.join("sprite");
    write_sprite(&sprite, 8, 16, 3, false);
    let shade = |path: &Path, out: &Path| {
        let args =
            ["shade", path.to_str().unwrap(), "--yaw", "30", "--light", "1,1,1,1", "--out", out.to_str().unwrap()];
        run(&args)
    };
    let (a, b) = (dir.join("a.png"), dir.join("b.png"));
    assert_eq!(shade(&sprite, &a).status.code(), Some(0));
    let o = shade(&sprite.join("sprite.toml"), &b);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Another file is still not a folder: an error that names it, exit status 2.
    let o = shade(&sprite.join("albedo_00.png"), &b);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("albedo_00.png"), "{}", stderr(&o));
}
