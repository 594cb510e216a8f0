//! The real window under Xvfb: `spritewalk walk` played by a script, recorded and checked
//! frame by frame; resizing to 1×1 and 3840×2160, unmapping and mapping it again never panic.
//!
//! Each test that needs a display starts its own `Xvfb :N` (N picked free from the process id)
//! and kills it when done, also on failure. Without `Xvfb` on PATH these tests print a note
//! and pass, except under CI (the `CI` variable set), where they fail: CI must install `xvfb`
//! (and `xdotool` for the resize test).

#![cfg(feature = "window")]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_spritewalk");

/// A fresh, empty temporary directory unique to this test process and `name`.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spritewalk-window-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn on_path(tool: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
}

/// Whether `tool` is there; without it, fails under CI and otherwise notes the skip.
fn have(tool: &str, package: &str) -> bool {
    if on_path(tool) {
        return true;
    }
    if std::env::var_os("CI").is_some() {
        panic!("`{tool}` is not on PATH: CI must install it (apt-get install {package})");
    }
    eprintln!("note: `{tool}` is not on PATH; skipping this window test (apt-get install {package})");
    false
}

/// An Xvfb server, killed on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Xvfb {
    /// Starts Xvfb on a free display number.
    fn start() -> Xvfb {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        for _ in 0..20 {
            let n = 200 + (std::process::id() * 7 + NEXT.fetch_add(1, Ordering::SeqCst)) % 700;
            let socket = PathBuf::from(format!("/tmp/.X11-unix/X{n}"));
            if socket.exists() || Path::new(&format!("/tmp/.X{n}-lock")).exists() {
                continue;
            }
            let mut child = Command::new("Xvfb")
                .args([&format!(":{n}"), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start Xvfb");
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(15) {
                if socket.exists() {
                    return Xvfb { child, display: format!(":{n}") };
                }
                if child.try_wait().ok().flatten().is_some() {
                    break; // taken meanwhile: try the next number
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        panic!("could not start Xvfb on any display");
    }
}

/// A child process killed on drop (when a check fails before it ends).
struct Running(Option<Child>);

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Running {
    /// The process's output if it has already ended.
    fn ended(&mut self) -> Option<Output> {
        self.0.as_mut()?.try_wait().unwrap()?;
        Some(self.0.take().unwrap().wait_with_output().unwrap())
    }

    /// Kills the process; what it wrote to stderr.
    fn stop(mut self) -> String {
        let mut child = self.0.take().unwrap();
        let _ = child.kill();
        String::from_utf8_lossy(&child.wait_with_output().unwrap().stderr).into_owned()
    }

    /// Waits at most `timeout` for the process; its output, or a panic on timeout.
    fn wait(mut self, timeout: Duration) -> Output {
        let t = Instant::now();
        let child = self.0.as_mut().unwrap();
        while child.try_wait().unwrap().is_none() {
            assert!(t.elapsed() < timeout, "spritewalk did not finish within {timeout:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

fn spawn_walk(display: &str, args: &[&str]) -> Running {
    let child = Command::new(BIN)
        .arg("walk")
        .args(args)
        .env("DISPLAY", display)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start spritewalk");
    Running(Some(child))
}

/// A small scene of the committed assets: panorama, ground, a column off to the right, a light.
fn write_scene(dir: &Path) -> PathBuf {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    let a = |p: &str| assets.join(p).display().to_string().replace('\\', "/");
    let text = format!(
        r#"[camera]
position = [0.0, 0.0]
eye_height = 1.6
yaw_deg = 0.0
hfov_deg = 70.0
[output]
width = 320
height = 180
[panorama]
image = "{}"
[ground]
image = "{}"
tile = 4.0
[[light]]
position = [4.0, 3.0, 6.0]
intensity = 0.9
[[sprite]]
asset = "{}"
position = [2.5, -10.0]
"#,
        a("panoramas/hills.png"),
        a("ground/grass.png"),
        a("sprites/column")
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/scripts").join(name)
}

fn load(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

/// Mean absolute difference (0..255) of rows `rows` between `a` and `b` shifted right by `s`,
/// over the middle half of the columns of `a` (where a turn is close to a pure shift).
fn band_diff(a: &image::RgbImage, b: &image::RgbImage, rows: std::ops::Range<u32>, s: i32) -> f64 {
    let w = a.width() as i32;
    let (mut sum, mut n) = (0.0, 0u64);
    for y in rows {
        for x in w / 8..w * 5 / 8 {
            let xs = x + s;
            if !(0..w).contains(&xs) {
                continue;
            }
            let (p, q) = (a.get_pixel(x as u32, y), b.get_pixel(xs as u32, y));
            sum += (0..3).map(|c| (p[c] as f64 - q[c] as f64).abs()).sum::<f64>() / 3.0;
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// The shift of `b` against `a` in `rows` that matches best.
fn best_shift(a: &image::RgbImage, b: &image::RgbImage, rows: std::ops::Range<u32>) -> (i32, f64) {
    (-120..=120).map(|s| (s, band_diff(a, b, rows.clone(), s))).min_by(|x, y| x.1.total_cmp(&y.1)).unwrap()
}

/// Bounding box (x0, y0, x1, y1) and count of the pixels that differ.
fn diff_box(a: &image::RgbImage, b: &image::RgbImage) -> Option<(u32, u32, u32, u32, usize)> {
    let mut bx: Option<(u32, u32, u32, u32, usize)> = None;
    for (x, y, p) in a.enumerate_pixels() {
        if p != b.get_pixel(x, y) {
            let e = bx.get_or_insert((x, y, x, y, 0));
            *e = (e.0.min(x), e.1.min(y), e.2.max(x), e.3.max(y), e.4 + 1);
        }
    }
    bx
}

/// Plays script `name` for `frames` frames at 320×180, recording into `out`, with `extra` flags.
fn run_script(display: &str, scene: &Path, out: &Path, name: &str, frames: &str, extra: &[&str]) -> Output {
    let s = script(name);
    let mut args = vec![scene.to_str().unwrap(), "--script", s.to_str().unwrap(), "--frames", frames];
    args.extend(["--record", out.to_str().unwrap(), "--size", "320x180"]);
    args.extend(extra);
    let out = spawn_walk(display, &args).wait(Duration::from_secs(300));
    assert!(out.status.success(), "spritewalk failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

#[test]
fn scripted_walk_records_the_expected_frames_the_same_each_run() {
    if !have("Xvfb", "xvfb") {
        return;
    }
    let x = Xvfb::start();
    let dir = temp_dir("script");
    let scene = write_scene(&dir);
    let (rec_a, rec_b) = (dir.join("a"), dir.join("b"));
    run_script(&x.display, &scene, &rec_a, "window_test.script", "20", &[]);

    let mut names: Vec<String> =
        std::fs::read_dir(&rec_a).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let expected: Vec<String> = (0..20).map(|i| format!("frame_{i:05}.png")).collect();
    assert_eq!(names, expected);
    let frames: Vec<image::RgbImage> = names.iter().map(|n| load(&rec_a.join(n))).collect();
    for f in &frames {
        assert_eq!(f.dimensions(), (320, 180));
    }
    // The script: HUD off at 0, walk forward 1..6, turn left 6..10, HUD on at 16.
    let sky = 8..40; // above the column's top (row ~58) and the horizon (row 90)
    let ground = 140..180;
    // Walking forward moves the ground, not the panorama (it is at infinity).
    assert!(band_diff(&frames[0], &frames[5], ground.clone(), 0) > 2.0, "walking changed no ground");
    assert!(band_diff(&frames[0], &frames[5], sky.clone(), 0) < 0.5, "walking moved the sky");
    // Turning left by 12°: the sky shifts right by about focal·tan(12°) ≈ 49 px at 320 wide.
    let (s, d) = best_shift(&frames[5], &frames[15], sky.clone());
    assert!((30..=75).contains(&s), "sky shifted by {s} px (diff {d:.2}); expected about +49 (turned left)");
    let d0 = band_diff(&frames[5], &frames[15], sky.clone(), 0);
    eprintln!("turning left: sky shift {s} px, diff {d:.2} (unshifted {d0:.2})");
    assert!(d < 0.5 * d0, "the shifted sky does not match: diff {d:.2}, unshifted {d0:.2}");
    // The HUD: frame 16 differs from 15 only in the top-left corner, and then nothing moves.
    let (x0, y0, x1, y1, n) = diff_box(&frames[15], &frames[16]).expect("the HUD was not drawn");
    assert!(x0 < 8 && y0 < 8 && x1 < 250 && y1 < 130 && n > 2000, "HUD diff box {x0},{y0}..{x1},{y1}, {n} px");
    let bytes = |d: &Path, n: &str| std::fs::read(d.join(n)).unwrap();
    for n in &names[17..] {
        assert!(bytes(&rec_a, n) == bytes(&rec_a, &names[16]), "{n} changed although nothing moved");
    }
    // A second run records the same bytes.
    run_script(&x.display, &scene, &rec_b, "window_test.script", "20", &[]);
    for n in &names {
        assert!(bytes(&rec_a, n) == bytes(&rec_b, n), "{n} differs between two runs of the script");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_still_view_keeps_drawing_until_the_morphs_the_budget_deferred_are_made() {
    if !have("Xvfb", "xvfb") {
        return;
    }
    let x = Xvfb::start();
    let dir = temp_dir("budget");
    // Six columns ahead: a step sideways needs a fresh morph for each, and a budget of one
    // texel makes one a frame.
    let scene = write_scene(&dir);
    let mut text = std::fs::read_to_string(&scene).unwrap();
    let column = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sprites/column");
    for i in 0..5 {
        // Each turned its own way, so that no two share a morph.
        let at = format!("[{:.1}, {:.1}]", -2.5 + i as f64 * 1.3, -7.0 - i as f64 * 0.7);
        let (asset, yaw) = (column.display().to_string().replace('\\', "/"), 37 * i + 11);
        text += &format!("[[sprite]]\nasset = \"{asset}\"\nposition = {at}\nyaw_deg = {yaw}\n");
    }
    std::fs::write(&scene, text).unwrap();
    let walk = |budget: &[&str], out: &Path| {
        run_script(&x.display, &scene, out, "budget_test.script", "30", budget);
        (0..30).map(|i| std::fs::read(out.join(format!("frame_{i:05}.png"))).unwrap()).collect::<Vec<_>>()
    };
    let (budgeted, exact) =
        (walk(&["--morph-budget", "1"], &dir.join("a")), walk(&["--no-morph-budget"], &dir.join("b")));
    // The step ends at frame 7; the exact walk's view is still from then on.
    assert!(exact[8..].iter().all(|f| *f == exact[8]), "the exact walk changed while still");
    // The budgeted one goes on drawing while its deferred morphs are made, then settles on the
    // exact frame.
    assert!(budgeted[8] != exact[8], "no morph was deferred at the end of the step");
    assert!(budgeted[29] == exact[29], "the still view never became the exact one");
    let _ = std::fs::remove_dir_all(&dir);
}

fn xdotool(display: &str, args: &[&str]) -> String {
    let out = Command::new("xdotool").args(args).env("DISPLAY", display).output().expect("run xdotool");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn resizing_to_1x1_and_4k_unmapping_and_quitting_with_esc() {
    if !have("Xvfb", "xvfb") || !have("xdotool", "xdotool") {
        return;
    }
    let x = Xvfb::start();
    let dir = temp_dir("resize");
    let scene = write_scene(&dir);
    let args = [scene.to_str().unwrap(), "--size", "320x180"];
    let mut child = spawn_walk(&x.display, &args);
    let d = x.display.as_str();
    let t = Instant::now();
    let mut starts = 1;
    let id = loop {
        let found = xdotool(d, &["search", "--name", "spritewalk"]);
        if let Some(id) = found.lines().next() {
            break id.trim().to_string();
        }
        // A walk that ended before its window appeared (a display not yet taking clients, on
        // a machine where Xvfb has just been installed) is started again, twice at most; then
        // its error is the failure.
        if let Some(out) = child.ended() {
            let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
            assert!(starts < 3, "the walk ended before its window appeared: {} {stderr}", out.status);
            eprintln!("the walk ended before its window appeared ({}); starting it again: {stderr}", out.status);
            std::thread::sleep(Duration::from_secs(1));
            child = spawn_walk(&x.display, &args);
            starts += 1;
        }
        if t.elapsed() > Duration::from_secs(120) {
            panic!("the window did not appear within 120 s; the walk's stderr: {}", child.stop());
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let pause = |ms| std::thread::sleep(Duration::from_millis(ms));
    pause(500);
    for size in [["1", "1"], ["3840", "2160"], ["2", "1"], ["640", "360"]] {
        xdotool(d, &["windowsize", &id, size[0], size[1]]);
        pause(1500);
    }
    xdotool(d, &["windowminimize", &id]); // needs a window manager: a no-op under bare Xvfb
    xdotool(d, &["windowunmap", &id]);
    pause(500);
    xdotool(d, &["windowmap", &id]);
    pause(500);
    xdotool(d, &["windowmove", &id, "0", "0"]);
    xdotool(d, &["mousemove", "100", "100"]);
    pause(300);
    for k in ["w", "Left", "m", "h", "Escape"] {
        xdotool(d, &["key", "--delay", "60", k]);
        pause(200);
    }
    let out = child.wait(Duration::from_secs(120));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "spritewalk failed: {err}");
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_script_names_file_and_line_and_exits_2() {
    // The script is read before any window opens: no display needed.
    let dir = temp_dir("bad");
    let scene = write_scene(&dir);
    let bad = dir.join("bad.script");
    std::fs::write(&bad, "frame 0 key W down\nframe 3 key Wx up\n").unwrap();
    let out = Command::new(BIN)
        .args(["walk", scene.to_str().unwrap(), "--script", bad.to_str().unwrap()])
        .env("DISPLAY", ":65000")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("{}:2:13: unknown key `Wx`", bad.display())), "{err}");
    // A display that is not there is a failure (1), not bad input.
    let ok = dir.join("ok.script");
    std::fs::write(&ok, "frame 3 end\n").unwrap();
    let out = Command::new(BIN)
        .args(["walk", scene.to_str().unwrap(), "--script", ok.to_str().unwrap()])
        .env("DISPLAY", ":65000")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("cannot open the window"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
