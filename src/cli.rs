//! The command line (SPEC §3): one binary, `spritewalk`, with subcommands.
//!
//! Parses arguments with clap, loads what each command needs, prints notes and progress to
//! stderr, and maps errors to exit status 2 (bad input) or 1 (other failures).

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::frame::{RenderOptions, Renderer};
use crate::scene::Scene;
use crate::shade::Mode;
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};

/// The default scene `spritewalk` and `spritewalk walk` open.
pub const DEFAULT_SCENE: &str = "assets/scenes/default.toml";

#[derive(Parser, Debug)]
#[command(name = "spritewalk", version, about = "CPU walkthrough of image-based scenes: a 360° panorama, a ground plane and view-morphed billboards relit by the cylindrical shading support of Clua, Dreux and Feijó.", long_about = None, after_help = crate::cli::KEYS_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The window's keys, shown by `--help` (the window shows them on H).
pub const KEYS_HELP: &str = "Without a subcommand: `spritewalk walk assets/scenes/default.toml`.

Window keys:
  W / Up, S / Down     walk forward / back        A / D        step left / right
  Left / Right, Q / E  turn left / right          mouse drag   turn and look up/down
  Shift (held)         run (3x), faster edits     PageUp/Down  look up / down (image shift)
  Home                 look level                 R            back to the start view
  M / Shift+M          next / previous mode       1 .. 9       shading mode by number
  O                    view morphing on/off       Tab          select the next light
  J / L                orbit the light            I / K        raise / lower the light
  - / =                dim / brighten the light   U            HUD on/off
  H or F1              help overlay               P            screenshot (spritewalk-NNNN.png)
  F                    lower resolution while moving on/off (on: keeps the frame rate up)
  Esc                  quit

Scripted runs: `spritewalk walk SCENE --script FILE [--frames N] [--record DIR]` plays a timeline
of lines like `frame 0 key W down`, `+30 key W up`, `frame 40 key Left tap`,
`frame 50 mouse drag 120 0 over 10`, `frame 90 end` with a fixed step of 1/30 s.";

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Windowed walkthrough of a scene (keys: see --help and H in the window).
    Walk(WalkArgs),
    /// Render one frame headless to a PNG.
    Render(RenderArgs),
    /// Render a camera path headless and report ms per frame.
    Timedemo(TimedemoArgs),
    /// Shade one sprite seen from a yaw, at the asset's resolution, to a PNG.
    Shade(ShadeArgs),
    /// Ray-cast a built-in object (column, tree, statue, sphere) into a sprite asset (or,
    /// with --truth, the lit truth of one view), or write the procedural `panorama` or
    /// `ground` texture.
    Bake(BakeArgs),
    /// The run-time-against-error report: table and plot.
    Tradeoff(TradeoffArgs),
    /// List the shading modes: name, layers it needs, what it does.
    Modes,
}

#[derive(Args, Debug, Clone)]
#[command(after_help = KEYS_HELP)]
pub struct WalkArgs {
    /// Scene file.
    #[arg(default_value = DEFAULT_SCENE)]
    pub scene: PathBuf,
    /// Timeline of key presses and mouse moves to play instead of live input.
    #[arg(long)]
    pub script: Option<PathBuf>,
    /// Stop after this many frames.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Write every frame as a PNG into this folder.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Window size WxH (default: the scene's output size).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    #[command(flatten)]
    pub skips: SkipArgs,
    #[command(flatten)]
    pub budget: BudgetArgs,
}

/// The morph budget of a walk: the window's (by default `budget::DEFAULT_MORPH_BUDGET`)
/// and the timedemo's (by default none, so that it times the exact frames that `render` draws).
#[derive(Args, Debug, Clone)]
pub struct BudgetArgs {
    /// The most texels of fresh morphs a frame makes; the others wait for later frames, their
    /// sprites shown meanwhile from the nearest kept morph or reference view, so that a walk
    /// that turns does not stall on its morphs (about 60 ns of one core a texel). Ignored with
    /// --no-morph-cache, which would forget the morphs made. Default: 262144 for walk, none
    /// (every morph made) for timedemo.
    #[arg(long, value_name = "TEXELS", conflicts_with = "no_morph_budget")]
    pub morph_budget: Option<usize>,
    /// Make every morph a frame needs in that frame (every frame exact, as `render` draws it;
    /// a walk that turns then has frames many times the median). The timedemo's default.
    #[arg(long)]
    pub no_morph_budget: bool,
}

impl BudgetArgs {
    /// `options` with this budget, or with `default` where neither flag was given.
    pub fn apply(&self, options: RenderOptions, default: Option<usize>) -> RenderOptions {
        let budget = if self.no_morph_budget { None } else { self.morph_budget.or(default) };
        RenderOptions { morph_budget: budget, ..options }
    }
}

/// Switches that turn off the frame's skips, to measure them.
#[derive(Args, Debug, Clone)]
pub struct SkipArgs {
    /// Shading mode (overrides the scene's): see `spritewalk modes`.
    #[arg(long, value_parser = parse_mode)]
    pub mode: Option<Mode>,
    /// Use the nearest reference view instead of morphing.
    #[arg(long)]
    pub no_morph: bool,
    /// Draw sprites outside the view too (no frustum culling).
    #[arg(long)]
    pub no_cull: bool,
    /// Shade every sprite from its full-resolution views (no mip levels).
    #[arg(long)]
    pub no_mips: bool,
    /// Shade pixels even when sprites in front already made them opaque.
    #[arg(long)]
    pub no_occlusion: bool,
    /// Morph, set up and draw sprites even when nearer ones already hide every pixel they
    /// could cover (changes no pixel; only the time).
    #[arg(long)]
    pub no_hidden_skip: bool,
    /// The hidden skip tests only sprites whose fresh morph has at least this many texels; a
    /// smaller morph is made (once, then kept) rather than paying for the occlusion record
    /// every frame. 0 tests every fresh morph.
    #[arg(long, value_name = "N", default_value_t = crate::frame::DEFAULT_HIDDEN_MIN_TEXELS)]
    pub hidden_min_texels: usize,
    /// Morph every frame anew instead of keeping morphed views between frames (changes no
    /// pixel; only the time: a kept morph is reused only for the same quantised yaw).
    #[arg(long)]
    pub no_morph_cache: bool,
    /// The most memory, in MiB, that morphs kept between frames may hold; beyond it the
    /// longest-unused are forgotten first (changes no pixel; only the time and the memory).
    #[arg(long, value_name = "MIB", default_value_t = crate::frame::DEFAULT_MORPH_CACHE_BYTES >> 20)]
    pub morph_cache_mb: usize,
    /// Rebuild every sprite's support maps every frame instead of only when a light or the
    /// support changed (changes no pixel; only the time).
    #[arg(long)]
    pub no_map_cache: bool,
    /// Walk every row of a sprite's view columns, testing transparent texels one by one,
    /// instead of only each column's span of covered texels.
    #[arg(long)]
    pub no_spans: bool,
    /// Shade with every light everywhere, instead of skipping a light for a column or chunk
    /// of texels where it provably adds nothing (changes no pixel; only the time).
    #[arg(long)]
    pub no_light_cull: bool,
    /// Redo a column's shading set-up for every pixel and shade pixels one at a time, instead
    /// of once a column and as one vectorised run (changes no pixel; only the time).
    #[arg(long)]
    pub no_hoist: bool,
    /// Morph sprites shorter than 24 pixels and yaws next to a reference view too, instead of
    /// taking the nearest reference view for them.
    #[arg(long)]
    pub no_morph_skips: bool,
    /// Run the frame's hot loops (the strips' pass and the shaders' runs) in the portable
    /// x86-64-v2 build even where the CPU has AVX2 (changes no pixel; only the time).
    #[arg(long)]
    pub no_avx2: bool,
}

impl SkipArgs {
    /// The render options these switches give.
    pub fn options(&self) -> RenderOptions {
        RenderOptions {
            mode: self.mode,
            morph: !self.no_morph,
            cull: !self.no_cull,
            mips: !self.no_mips,
            occlusion: !self.no_occlusion,
            hidden: !self.no_hidden_skip,
            hidden_min_texels: self.hidden_min_texels,
            morph_cache: !self.no_morph_cache,
            morph_cache_bytes: self.morph_cache_mb.saturating_mul(1 << 20),
            morph_budget: None,
            map_cache: !self.no_map_cache,
            spans: !self.no_spans,
            light_cull: !self.no_light_cull,
            hoist: !self.no_hoist,
            morph_skips: !self.no_morph_skips,
            avx2: !self.no_avx2,
        }
    }
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene file.
    pub scene: PathBuf,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Camera X,Z,YAW_DEG (default: the scene's camera).
    #[arg(long, value_parser = parse_camera, allow_hyphen_values = true)]
    pub camera: Option<(f64, f64, f64)>,
    /// Frame size WxH (default: the scene's output size).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    #[command(flatten)]
    pub skips: SkipArgs,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PathArg {
    Sway,
    Orbit,
}

#[derive(Args, Debug)]
pub struct TimedemoArgs {
    /// Scene file.
    pub scene: PathBuf,
    /// Frames to time.
    #[arg(long, default_value_t = 120)]
    pub frames: usize,
    /// Camera path.
    #[arg(long, value_enum, default_value = "sway")]
    pub path: PathArg,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Frame size WxH (default: the scene's output size).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Also draw each frame, untimed, morphing with every morph made (no budget), and report
    /// how far the run's frames are from those: frames differing, RMSE and largest difference
    /// in 8-bit steps (with --no-morph: the nearest views' error). The times are then longer
    /// (the second renderer's frames evict the caches): time without it.
    #[arg(long)]
    pub error: bool,
    #[command(flatten)]
    pub skips: SkipArgs,
    #[command(flatten)]
    pub budget: BudgetArgs,
}

#[derive(Args, Debug)]
pub struct ShadeArgs {
    /// Sprite asset folder (with sprite.toml), or its sprite.toml.
    pub sprite: PathBuf,
    /// Viewing yaw in degrees (object frame).
    #[arg(long, allow_hyphen_values = true)]
    pub yaw: f64,
    /// A light X,Y,Z,E (object frame, intensity E) or X,Y,Z,E,R,G,B; repeat for more.
    #[arg(long = "light", value_parser = parse_light, allow_hyphen_values = true)]
    pub lights: Vec<[f32; 7]>,
    /// Ambient term.
    #[arg(long, default_value_t = 0.15)]
    pub ambient: f64,
    /// Shading mode: see `spritewalk modes`.
    #[arg(long, value_parser = parse_mode, default_value = "cylinder")]
    pub mode: Mode,
    /// Use the nearest reference view instead of morphing.
    #[arg(long)]
    pub no_morph: bool,
    /// Output PNG (sRGB, straight alpha).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct BakeArgs {
    /// column, tree, statue, sphere, panorama or ground.
    pub object: String,
    /// Output folder (a file path for panorama and ground).
    #[arg(long)]
    pub out: PathBuf,
    /// Reference views K.
    #[arg(long, default_value_t = 16)]
    pub views: usize,
    /// View width in pixels (panorama: image width; ground: texture size). Default: 256 for
    /// objects, 4096 for the panorama, 512 for the ground.
    #[arg(long)]
    pub width: Option<usize>,
    /// Instead of an asset, the lit truth of one view (SPEC §6) to the PNG file `--out`: the
    /// object ray-cast at `--yaw`, lit by the `--light`s (object frame, as `shade`'s) with
    /// its exact normals, the image `shade` approximates.
    #[arg(long)]
    pub truth: bool,
    /// With --truth: the viewing yaw in degrees (object frame).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.0)]
    pub yaw: f64,
    /// With --truth: a light X,Y,Z,E or X,Y,Z,E,R,G,B; repeat for more.
    #[arg(long = "light", value_parser = parse_light, allow_hyphen_values = true)]
    pub lights: Vec<[f32; 7]>,
    /// With --truth: the ambient term.
    #[arg(long, default_value_t = 0.15)]
    pub ambient: f64,
    /// With --truth: the object shadows itself.
    #[arg(long)]
    pub shadows: bool,
}

#[derive(Args, Debug)]
pub struct TradeoffArgs {
    /// Output folder for the table and the plot.
    #[arg(long, default_value = "out/tradeoff")]
    pub out: PathBuf,
    /// A small run, for CI.
    #[arg(long)]
    pub quick: bool,
    /// Instead of the report, write the README's pictures into this folder (modes_compare.png,
    /// normals_compare.png, figure9_10.png), with the assets cached under --out.
    #[arg(long)]
    pub figures: Option<PathBuf>,
}

fn parse_mode(s: &str) -> std::result::Result<Mode, String> {
    Mode::from_name(s).ok_or_else(|| format!("unknown mode `{s}`; expected one of: {}", Mode::names().join(", ")))
}

fn numbers(s: &str, what: &str) -> std::result::Result<Vec<f64>, String> {
    s.split(',')
        .map(|p| {
            let v: f64 = p.trim().parse().map_err(|_| format!("`{p}` in `{s}` is not a number; expected {what}"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("`{p}` in `{s}` is not finite; expected {what}"))
            }
        })
        .collect()
}

/// `X,Z,YAW_DEG`.
pub fn parse_camera(s: &str) -> std::result::Result<(f64, f64, f64), String> {
    match numbers(s, "X,Z,YAW_DEG")?[..] {
        [x, z, yaw] if x.abs() <= 1e9 && z.abs() <= 1e9 && yaw.abs() <= 1e6 => Ok((x, z, yaw)),
        [_, _, _] => Err(format!("`{s}` is out of range: |x|, |z| <= 1e9, |yaw| <= 1e6")),
        _ => Err(format!("`{s}`: expected three numbers X,Z,YAW_DEG")),
    }
}

/// `WxH`.
pub fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 1280x720"))?;
    let p = |v: &str| v.trim().parse::<u32>().ok().filter(|&n| (1..=crate::scene::MAX_OUTPUT_SIDE).contains(&n));
    match (p(w), p(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(format!("`{s}`: width and height must be whole numbers in 1..={}", crate::scene::MAX_OUTPUT_SIDE)),
    }
}

/// `X,Y,Z,E` or `X,Y,Z,E,R,G,B`, within a scene's bounds for a light: |X|, |Y|, |Z| ≤ 1e9,
/// E in 0..=1e9, R, G, B in 0..=1e6 (beyond them, f32 overflows in the shading).
pub fn parse_light(s: &str) -> std::result::Result<[f32; 7], String> {
    let v = numbers(s, "X,Y,Z,E or X,Y,Z,E,R,G,B")?;
    if v.len() != 4 && v.len() != 7 {
        return Err(format!("`{s}`: expected X,Y,Z,E or X,Y,Z,E,R,G,B"));
    }
    let bounds = [(-1e9, 1e9), (-1e9, 1e9), (-1e9, 1e9), (0.0, 1e9), (0.0, 1e6), (0.0, 1e6), (0.0, 1e6)];
    if v.iter().zip(bounds).any(|(&x, (lo, hi))| !(lo..=hi).contains(&x)) {
        return Err(format!("`{s}` is out of range: |X|, |Y|, |Z| <= 1e9, E in 0..=1e9, R, G, B in 0..=1e6"));
    }
    let v: Vec<f32> = v.into_iter().map(|x| x as f32).collect();
    Ok(match v[..] {
        [x, y, z, e] => [x, y, z, e, 1.0, 1.0, 1.0],
        _ => std::array::from_fn(|i| v[i]),
    })
}

/// An error message as the terminal should get it: control characters (an escape sequence
/// quoted from a file) escaped, and each line cut at `MAX_MESSAGE_LINE` characters (a key
/// 100,000 characters long is named in full by the TOML reader).
fn printable(message: &str) -> String {
    const MAX_MESSAGE_LINE: usize = 300;
    let line = |l: &str| {
        let escaped: String =
            l.chars().flat_map(|c| if c.is_control() { c.escape_default().collect() } else { vec![c] }).collect();
        match escaped.char_indices().nth(MAX_MESSAGE_LINE) {
            Some((at, _)) => format!("{}…", &escaped[..at]),
            None => escaped,
        }
    };
    message.lines().map(line).collect::<Vec<_>>().join("\n")
}

/// The command without a subcommand: `spritewalk walk` with its defaults (parsed, so that
/// every default is the one `--help` shows).
fn default_command() -> Command {
    match Cli::parse_from(["spritewalk", "walk"]).command {
        Some(c) => c,
        None => unreachable!("`walk` parses to the walk command"),
    }
}

/// Runs the command line; returns the process exit status.
pub fn main() -> i32 {
    let cli = Cli::parse();
    match run(cli.command.unwrap_or_else(default_command)) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("spritewalk: error: {}", printable(&e.to_string()));
            e.exit_code()
        }
    }
}

fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Walk(a) => walk(a),
        Command::Render(a) => render(a),
        Command::Timedemo(a) => timedemo(a),
        Command::Shade(a) => shade(a),
        Command::Bake(a) if a.truth => bake_truth(a),
        Command::Bake(a) => {
            let width = a.width.unwrap_or_else(|| crate::bake::default_width(&a.object));
            crate::bake::bake_cli(&a.object, &a.out, a.views, width)
        }
        Command::Tradeoff(a) => crate::tradeoff::main(&a.out, a.quick, a.figures.as_ref()),
        Command::Modes => {
            for m in Mode::ALL {
                println!("{:<18} {:<22} {}", m.name(), layers_text(m), m.description());
            }
            Ok(())
        }
    }
}

fn layers_text(m: Mode) -> &'static str {
    match m.layers() {
        crate::shade::Layers::Albedo => "albedo",
        crate::shade::Layers::AlbedoNormalDepth => "albedo+normal+depth",
    }
}

/// Loads a scene, printing its notes to stderr.
pub fn load_scene(path: &Path) -> Result<Scene> {
    let t = std::time::Instant::now();
    let scene = crate::scene::load(path)?;
    for n in &scene.notes {
        eprintln!("note: {n}");
    }
    eprintln!(
        "loaded {} ({} sprites, {} assets, {} lights) in {:.2} s",
        path.display(),
        scene.sprites.len(),
        scene.assets.len(),
        scene.lights.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(scene)
}

fn walk(a: WalkArgs) -> Result<()> {
    #[cfg(feature = "window")]
    {
        let scene = load_scene(&a.scene)?;
        crate::window::run(&scene, &a)
    }
    #[cfg(not(feature = "window"))]
    {
        let _ = a;
        Err(Error::Other("this build has no window (built without the `window` feature)".into()))
    }
}

/// Checks an output PNG's path before the work that makes it: its folder must exist, and a
/// name with an extension must end in `.png` (the file is PNG whatever it is called).
fn check_png_out(path: &Path) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(Error::Usage(format!("--out {}: the folder {} does not exist", path.display(), dir.display())));
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if !e.eq_ignore_ascii_case("png") => {
            Err(Error::Usage(format!("--out {}: the output is a PNG file; name it *.png", path.display())))
        }
        _ => Ok(()),
    }
}

fn render(a: RenderArgs) -> Result<()> {
    check_png_out(&a.out)?;
    let scene = load_scene(&a.scene)?;
    let mut cam = Camera::from_start(&scene.camera);
    if let Some((x, z, yaw)) = a.camera {
        cam.position = glam::DVec2::new(x, z);
        cam.yaw = yaw.to_radians();
    }
    let (w, h) = a.size.unwrap_or((scene.width, scene.height));
    let mut r = Renderer::new(&scene);
    r.options = a.skips.options();
    let t = std::time::Instant::now();
    let frame = r.render(&scene, &cam, w, h);
    let ms = t.elapsed().as_secs_f64() * 1000.0;
    save_pixmap(&frame, &a.out)?;
    eprintln!(
        "rendered {}x{} in {ms:.1} ms (sprites drawn {}, hidden {}, culled {}) -> {}",
        w,
        h,
        r.stats.drawn,
        r.stats.hidden,
        r.stats.culled,
        a.out.display()
    );
    Ok(())
}

/// Writes a pixmap (opaque or premultiplied) as a straight-alpha PNG.
pub fn save_pixmap(pm: &tiny_skia::Pixmap, path: &Path) -> Result<()> {
    let mut img = image::RgbaImage::new(pm.width(), pm.height());
    for (o, p) in img.pixels_mut().zip(pm.pixels()) {
        let c = p.demultiply();
        *o = image::Rgba([c.red(), c.green(), c.blue(), c.alpha()]);
    }
    crate::color::save_rgba8(&img, path)
}

fn timedemo(a: TimedemoArgs) -> Result<()> {
    if a.frames == 0 || a.frames > 1_000_000 {
        return Err(Error::Usage(format!("--frames must be in 1..=1000000, got {}", a.frames)));
    }
    let scene = load_scene(&a.scene)?;
    let path = match a.path {
        PathArg::Sway => crate::timedemo::Path::Sway,
        PathArg::Orbit => crate::timedemo::Path::Orbit,
    };
    let size = a.size.unwrap_or((scene.width, scene.height));
    let n = a.frames;
    let options = a.budget.apply(a.skips.options(), None);
    let t = crate::timedemo::run(&scene, path, n, options, size, a.error, |i| {
        if (i + 1) % 30 == 0 || i + 1 == n {
            eprint!("\rframe {}/{n}", i + 1);
        }
    });
    eprintln!();
    if a.json {
        println!("{}", t.to_json());
    } else {
        println!("{}", t.to_text());
        println!("{}", t.stages_text());
        if let Some(e) = t.error_text() {
            println!("{e}");
        }
    }
    Ok(())
}

/// `bake OBJECT --truth`: the lit truth of one view, the size of the object's baked views.
fn bake_truth(a: BakeArgs) -> Result<()> {
    let obj = crate::bake::Object::from_name(&a.object)
        .ok_or_else(|| Error::Usage(format!("--truth needs an object, not `{}`", a.object)))?;
    check_view_values(a.yaw, a.ambient, a.lights.len())?;
    check_png_out(&a.out)?;
    let width = a.width.unwrap_or_else(|| crate::bake::default_width(&a.object));
    crate::bake::check_sizes(1, width)?;
    let height = crate::bake::view_height(obj.radius(), obj.height(), width);
    let lights: Vec<_> = a
        .lights
        .iter()
        .map(|l| crate::bake::TruthLight {
            position: glam::Vec3::new(l[0], l[1], l[2]),
            intensity: l[3],
            color: glam::Vec3::new(l[4], l[5], l[6]),
        })
        .collect();
    let (yaw, ambient) = (a.yaw.to_radians() as f32, a.ambient as f32);
    let img = crate::bake::render_truth(
        obj,
        yaw,
        width,
        height,
        &lights,
        ambient,
        a.shadows,
        crate::bake::BAKE_SUPERSAMPLING,
    );
    img.save_png(&a.out)?;
    eprintln!("truth of {} at yaw {}° -> {}", obj.name(), a.yaw, a.out.display());
    Ok(())
}

/// A view's yaw (degrees), ambient term and light count within a scene's bounds.
fn check_view_values(yaw: f64, ambient: f64, lights: usize) -> Result<()> {
    if !(yaw.abs() <= 1e6) || !(0.0..=1e3).contains(&ambient) {
        return Err(Error::Usage(format!(
            "--yaw must be within -1e6..=1e6 degrees and --ambient within 0..=1000, got {} and {}",
            crate::error::show_number(yaw),
            crate::error::show_number(ambient)
        )));
    }
    if lights > crate::scene::MAX_LIGHTS {
        return Err(Error::Usage(format!("{lights} --light flags; at most {} are allowed", crate::scene::MAX_LIGHTS)));
    }
    Ok(())
}

fn shade(a: ShadeArgs) -> Result<()> {
    // The bounds a scene file has for the same values.
    check_view_values(a.yaw, a.ambient, a.lights.len())?;
    check_png_out(&a.out)?;
    // The folder, or its sprite.toml named directly (as the scene files' `asset` keys name
    // folders, but a user may well point at the file).
    let dir = match a.sprite.file_name() {
        Some(name) if name == "sprite.toml" && a.sprite.is_file() => a.sprite.parent().unwrap_or(Path::new(".")),
        _ => a.sprite.as_path(),
    };
    let asset = crate::asset::SpriteAsset::load(dir)?;
    for n in &asset.notes {
        eprintln!("note: {n}");
    }
    let lights: Vec<_> = a
        .lights
        .iter()
        .map(|l| crate::frame::object_light(glam::Vec3::new(l[0], l[1], l[2]), l[3], glam::Vec3::new(l[4], l[5], l[6])))
        .collect();
    let img = crate::frame::shade_sprite(&asset, a.yaw.to_radians(), &lights, a.ambient as f32, a.mode, !a.no_morph);
    img.save_png(&a.out)?;
    eprintln!("shaded {} at yaw {}° ({}) -> {}", a.sprite.display(), a.yaw, a.mode.name(), a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_command_is_walk_with_its_defaults() {
        // It was once built by hand, with the derive's zeros for the defaults clap fills in
        // (a morph cache bound of 0 MiB, the hidden skip testing every morph).
        let Command::Walk(w) = default_command() else { panic!("the default command is not walk") };
        assert_eq!(w.scene, PathBuf::from(DEFAULT_SCENE));
        let budget = Some(crate::budget::DEFAULT_MORPH_BUDGET);
        assert_eq!(
            w.budget.apply(w.skips.options(), budget),
            RenderOptions { morph_budget: budget, ..RenderOptions::default() }
        );
    }

    #[test]
    fn the_budget_flags_by_hand() {
        let budget = |args: &[&str], default| {
            let cli = Cli::try_parse_from(["spritewalk", "timedemo", "s.toml"].iter().chain(args)).unwrap();
            let Some(Command::Timedemo(t)) = cli.command else { panic!("not the timedemo") };
            t.budget.apply(RenderOptions::default(), default).morph_budget
        };
        assert_eq!(budget(&[], None), None);
        assert_eq!(budget(&[], Some(7)), Some(7));
        assert_eq!(budget(&["--morph-budget", "5"], None), Some(5));
        assert_eq!(budget(&["--no-morph-budget"], Some(7)), None);
        let both = ["spritewalk", "timedemo", "s.toml", "--morph-budget", "5", "--no-morph-budget"];
        assert!(Cli::try_parse_from(both).is_err(), "both budget flags accepted");
    }

    #[test]
    fn argument_parsers() {
        assert_eq!(parse_camera("1,-2.5,90"), Ok((1.0, -2.5, 90.0)));
        assert!(parse_camera("1,2").is_err());
        assert!(parse_camera("1,nan,2").is_err());
        assert_eq!(parse_size("640x360"), Ok((640, 360)));
        assert!(parse_size("0x10").is_err());
        assert!(parse_size("640").is_err());
        assert_eq!(parse_light("1,2,3,0.5"), Ok([1.0, 2.0, 3.0, 0.5, 1.0, 1.0, 1.0]));
        assert!(parse_light("1,2,3,-1").is_err());
        assert_eq!(parse_light("1,2,3,0.5,0,0.5,1e6"), Ok([1.0, 2.0, 3.0, 0.5, 0.0, 0.5, 1e6]));
        // A scene's bounds: an intensity of 1e39 (∞ as f32) lit nothing, 1e20 left black
        // terminators in `normalmap`.
        for bad in ["1,2,3,1e39", "1,2,3,2e9", "1,2,3,1,2e6,0,0", "2e9,0,0,1", "1,2,3", "1,2,3,1,1,1"] {
            assert!(parse_light(bad).is_err(), "{bad}");
        }
        assert_eq!(crate::error::show_number(1e300), "1e300");
        assert_eq!(printable("a \u{1b}[31mkey"), "a \\u{1b}[31mkey");
        assert_eq!(printable(&"k".repeat(1000)).chars().count(), 301);
        assert_eq!(printable("two\nlines"), "two\nlines");
        assert!(check_png_out(Path::new("frame.png")).is_ok());
        assert!(check_png_out(Path::new("frame")).is_ok());
        assert!(check_png_out(Path::new("frame.jpg")).is_err());
        assert!(check_png_out(Path::new("/no/such/folder/frame.png")).is_err());
        assert_eq!(crate::error::show_number(-2.5), "-2.5");
        assert!(parse_mode("cylinder").is_ok() && parse_mode("nope").is_err());
    }
}
