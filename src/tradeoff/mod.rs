//! The run-time-against-error report (SPEC §6; issue 5): `spritewalk tradeoff`.
//!
//! Input: the built-in objects, baked into sprite assets (cached under `<out>/assets`).
//! Output: for objects × modes × shading-map resolutions × viewing yaws (on and between
//! reference views) × light setups × truth without and with shadows, the time per shaded
//! sprite (median of repeated runs, at the asset's resolution and at a typical on-screen size)
//! and the RMSE / PSNR over covered pixels against the ray-cast truth (`bake::render_truth`):
//! `tradeoff.md` (summary and full table), `tradeoff.csv`, and `tradeoff.png` (error against
//! time, log axes, one marker per mode, the Pareto front). Progress goes to stderr.
//!
//! Conventions: the shaded image is `frame::shade_sprite`'s (through [`Shading`], which also
//! takes a mip level and a map resolution); the truth is rendered at the same size with the
//! bake's 4×4 subsamples, so at reference yaws the coverage is identical. Errors are over the
//! pixels covered in either image, on premultiplied linear RGB. Map resolution is given as
//! M, the number of rim components (M = 2·S_res; the paper's default M = 2W): SPEC §6's
//! "from W/8 to 2W" is read as M ∈ {W/8, W/4, W/2, W, 2W}. Timing covers the shading stage
//! (view preparation, shader set-up and shading every texel, on one thread); view selection,
//! the support maps (cached by the frame) and the one-off derivation are timed apart.

pub mod figures;
pub mod plot;

use crate::asset::{SpriteAsset, View};
use crate::bake::{Object, TruthLight};
use crate::color::LinearImage;
use crate::error::{Error, Result};
use crate::shade::{Facing, Mode, ShadeLight, ShaderInputs, SpriteShader, SupportMaps};
use glam::Vec3;
use std::borrow::Cow;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Ambient term of every case (the scenes' default).
pub const AMBIENT: f32 = 0.15;
/// Reference views of the baked assets.
pub const VIEWS: usize = 16;
/// "A typical on-screen size": the mip level at least this many rows tall is timed too.
pub const SCREEN_ROWS: f64 = 64.0;
/// Subsamples per pixel side of the truth (the bake's, so coverage agrees at reference yaws).
pub const TRUTH_SS: usize = 4;

/// A light setup of the report, placed relative to the viewer (so "side" always lights the
/// image's right-hand side).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightSetup {
    /// To the right of the image, a little above the middle.
    Side,
    /// Behind the viewer, a little to the right and above.
    Front,
    /// Behind the object, to the right and above: lights the rims.
    Back,
    /// Straight above the axis.
    Overhead,
    /// On the support cylinder's upper rim, front right (SPEC §7's degenerate case).
    Rim,
    /// Key, fill and back lights of intensities 1, 0.35 and 0.6.
    Three,
}

impl LightSetup {
    pub const ALL: [LightSetup; 6] = [
        LightSetup::Side,
        LightSetup::Front,
        LightSetup::Back,
        LightSetup::Overhead,
        LightSetup::Rim,
        LightSetup::Three,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LightSetup::Side => "side",
            LightSetup::Front => "front",
            LightSetup::Back => "back",
            LightSetup::Overhead => "overhead",
            LightSetup::Rim => "rim",
            LightSetup::Three => "three",
        }
    }

    /// The lights (object frame, white, no falloff) for a support of radius `r`, height `h`
    /// seen from yaw `yaw` (radians).
    pub fn lights(self, r: f32, h: f32, yaw: f32) -> Vec<ShadeLight> {
        let f = Facing::from_yaw(yaw);
        let (right, toward) = (f.t, f.n);
        let centre = Vec3::new(0.0, h / 2.0, 0.0);
        let dist = 2.5 * h.max(2.0 * r);
        let at = |dir: Vec3| centre + dir.normalize() * dist;
        let white = |p: Vec3, e: f32| ShadeLight { position: p, intensity: e, color: Vec3::ONE, inverse_square: false };
        match self {
            LightSetup::Side => vec![white(at(right + Vec3::Y * 0.25), 1.0)],
            LightSetup::Front => vec![white(at(toward + right * 0.25 + Vec3::Y * 0.35), 1.0)],
            LightSetup::Back => vec![white(at(-toward + right * 0.35 + Vec3::Y * 0.35), 1.0)],
            LightSetup::Overhead => vec![white(Vec3::new(0.0, h + dist, 0.0), 1.0)],
            LightSetup::Rim => vec![white((right + toward).normalize() * r + Vec3::Y * h, 1.0)],
            LightSetup::Three => vec![
                white(at(right * 0.7 + toward + Vec3::Y * 0.6), 1.0),
                white(at(-right + toward * 0.5 + Vec3::Y * 0.1), 0.35),
                white(at(-right * 0.5 - toward + Vec3::Y * 0.8), 0.6),
            ],
        }
    }
}

/// The lights of the truth renderer for shading lights.
pub fn truth_lights(lights: &[ShadeLight]) -> Vec<TruthLight> {
    lights.iter().map(|l| TruthLight { position: l.position, intensity: l.intensity, color: l.color }).collect()
}

/// What a report covers.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub objects: Vec<Object>,
    /// Width of the baked views.
    pub width: usize,
    /// Viewing yaws in degrees.
    pub yaws: Vec<f64>,
    pub lights: Vec<LightSetup>,
    /// Map resolutions M as fractions num/den of W (M = 2W is the paper's default).
    pub map_fractions: Vec<(usize, usize)>,
    pub modes: Vec<Mode>,
    /// Timed runs per case (the median is reported).
    pub runs: usize,
}

impl Config {
    /// The full report: 4 objects at 128 px, 4 yaws, 6 light setups, M from W/8 to 2W.
    pub fn full() -> Config {
        Config {
            objects: Object::ALL.to_vec(),
            width: 128,
            yaws: vec![0.0, 11.25, 90.0, 95.625],
            lights: LightSetup::ALL.to_vec(),
            map_fractions: vec![(1, 8), (1, 4), (1, 2), (1, 1), (2, 1)],
            modes: Mode::ALL.to_vec(),
            runs: 7,
        }
    }

    /// A small run for CI: 2 objects at 64 px, 2 yaws, 2 light setups, 2 map resolutions.
    pub fn quick() -> Config {
        Config {
            objects: vec![Object::Sphere, Object::Statue],
            width: 64,
            yaws: vec![0.0, 11.25],
            lights: vec![LightSetup::Side, LightSetup::Three],
            map_fractions: vec![(1, 2), (2, 1)],
            modes: Mode::ALL.to_vec(),
            runs: 5,
        }
    }

    /// Whether a yaw (degrees) falls on a reference view.
    pub fn on_view(yaw_deg: f64) -> bool {
        let x = yaw_deg / (360.0 / VIEWS as f64);
        (x - x.round()).abs() < 1e-9
    }
}

/// Bakes (or reuses) the objects' assets under `dir/<name>` at `width` px, 16 views.
pub fn prepare_assets(dir: &Path, objects: &[Object], width: usize) -> Result<Vec<(Object, SpriteAsset)>> {
    objects
        .iter()
        .map(|&obj| {
            let d = dir.join(obj.name());
            let fits = |a: &SpriteAsset| a.size().0 == width && a.view_count() == VIEWS && a.has_normal && a.has_depth;
            match SpriteAsset::load(&d) {
                Ok(a) if fits(&a) => Ok((obj, a)),
                _ => {
                    crate::bake::bake_asset(obj, &d, VIEWS, width)?;
                    Ok((obj, SpriteAsset::load(&d)?))
                }
            }
        })
        .collect()
}

/// One sprite's shading set up for a mode: the view chosen, the support maps built. `shade`
/// then runs what the frame runs per sprite (view preparation, shader, every texel).
pub struct Shading<'a> {
    pub asset: &'a SpriteAsset,
    pub mode: Mode,
    pub view: Cow<'a, View>,
    pub maps: Option<SupportMaps>,
    pub yaw: f32,
}

impl<'a> Shading<'a> {
    /// `frame::shade_sprite`'s set-up, at mip `level`, with map resolution M = `m` (rim
    /// components at level 0; `None`: the asset's own, 2·S_res).
    pub fn new(
        asset: &'a SpriteAsset,
        yaw: f64,
        level: usize,
        lights: &[ShadeLight],
        mode: Mode,
        m: Option<usize>,
    ) -> Shading<'a> {
        let mode = mode.for_asset(asset);
        let asset = asset.for_mode(mode);
        let chain = &asset.views[0];
        let level = level.min(chain.len() - 1);
        let screen = if level == 0 { f64::INFINITY } else { chain[level].height as f64 };
        let view = crate::morph::select(asset, yaw, level, screen, true);
        let s_res = m.map_or(asset.map_resolution, |m| (m / 2).max(1));
        let maps = mode.support_maps().map(|literal| {
            let m = crate::shade::support::rim_components((s_res >> level).max(1));
            let mut maps = SupportMaps::new(m, asset.radius, asset.height, literal);
            maps.update(lights);
            maps
        });
        Shading { asset, mode, view, maps, yaw: yaw as f32 }
    }

    /// The shaded image (top row first, straight alpha).
    pub fn shade(&self, lights: &[ShadeLight], ambient: f32) -> LinearImage {
        let pose = crate::derive::Pose::object(self.yaw);
        let view =
            crate::derive::prepare_view(self.asset, Cow::Borrowed(&*self.view), self.mode, &pose, lights, ambient);
        let colors: Vec<Vec3> = lights.iter().map(|l| l.color).collect();
        let shader = SpriteShader::new(ShaderInputs {
            mode: self.mode,
            view: &view,
            facing: Facing::from_yaw(self.yaw),
            radius: self.asset.radius,
            height: self.asset.height,
            scale: 1.0,
            yaw: 0.0,
            lights,
            colors: &colors,
            ambient,
            maps: self.maps.as_ref(),
            cull_lights: true,
            avx2: crate::simd::avx2_available(),
        });
        crate::shade::shade_view(&shader, &view)
    }

    /// Median milliseconds of `runs` shadings (after one untimed run).
    pub fn time(&self, lights: &[ShadeLight], ambient: f32, runs: usize) -> f64 {
        std::hint::black_box(self.shade(lights, ambient));
        let mut ms: Vec<f64> = (0..runs.max(1))
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(self.shade(lights, ambient));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        median(&mut ms)
    }
}

/// The median of `v` (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// RMSE and PSNR (peak 1) in linear RGB over the pixels covered in either image, comparing
/// premultiplied colour (so coverage differences count). Sizes must agree.
pub fn error(shaded: &LinearImage, truth: &LinearImage) -> (f64, f64) {
    assert_eq!((shaded.width, shaded.height), (truth.width, truth.height), "image sizes differ");
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (s, t) in shaded.data.iter().zip(&truth.data) {
        if s[3] <= 0.0 && t[3] <= 0.0 {
            continue;
        }
        n += 1;
        for c in 0..3 {
            let e = (s[c] * s[3]) as f64 - (t[c] * t[3]) as f64;
            sum += e * e;
        }
    }
    if n == 0 {
        return (0.0, f64::INFINITY);
    }
    let rmse = (sum / (3 * n) as f64).sqrt();
    (rmse, if rmse > 0.0 { -20.0 * rmse.log10() } else { f64::INFINITY })
}

/// One row of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub object: &'static str,
    pub mode: Mode,
    /// Rim components M at level 0, for the modes with support maps.
    pub m: Option<usize>,
    pub yaw: f64,
    pub on_view: bool,
    pub light: &'static str,
    pub shadows: bool,
    /// Median ms per shaded sprite at the asset's resolution and at the on-screen level.
    pub ms: f64,
    pub ms_screen: f64,
    pub rmse: f64,
    pub psnr: f64,
}

/// One-off costs of an asset: derivation of the image-only modes' layers.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    pub object: &'static str,
    pub size: (usize, usize),
    pub screen_size: (usize, usize),
    pub silhouette_ms: f64,
    pub hull_ms: f64,
    pub occupancy_ms: f64,
}

/// The (mode, M) combinations of a config for width `w`.
pub fn combos(cfg: &Config, w: usize) -> Vec<(Mode, Option<usize>)> {
    let mut out = Vec::new();
    for &mode in &cfg.modes {
        if mode.support_maps().is_some() {
            for &(a, b) in &cfg.map_fractions {
                out.push((mode, Some((w * a / b).max(2))));
            }
        } else {
            out.push((mode, None));
        }
    }
    out
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Derives (and times) the image-only modes' layers of an asset.
pub fn setup(obj: Object, asset: &SpriteAsset) -> Setup {
    let t = Instant::now();
    asset.for_mode(Mode::Silhouette);
    let silhouette_ms = ms_since(t);
    let t = Instant::now();
    let hull = asset.for_mode(Mode::Hull);
    let hull_ms = ms_since(t);
    let t = Instant::now();
    crate::derive::occupancy(hull);
    let occupancy_ms = ms_since(t);
    let chain = &asset.views[0];
    let level = crate::frame::mip_level(asset.size().1, SCREEN_ROWS, chain.len());
    Setup {
        object: obj.name(),
        size: asset.size(),
        screen_size: (chain[level].width, chain[level].height),
        silhouette_ms,
        hull_ms,
        occupancy_ms,
    }
}

/// Runs every case of `cfg` on `assets`, printing progress to stderr.
pub fn measure(cfg: &Config, assets: &[(Object, SpriteAsset)]) -> (Vec<Row>, Vec<Setup>) {
    let mut rows = Vec::new();
    let mut setups = Vec::new();
    let total: usize =
        assets.iter().map(|(_, a)| combos(cfg, a.size().0).len()).sum::<usize>() * cfg.yaws.len() * cfg.lights.len();
    let mut done = 0;
    for (obj, asset) in assets {
        let s = setup(*obj, asset);
        eprintln!(
            "{}: derived silhouette in {:.0} ms, hull in {:.0} ms, hull voxels in {:.0} ms",
            obj.name(),
            s.silhouette_ms,
            s.hull_ms,
            s.occupancy_ms
        );
        setups.push(s);
        let (w, h) = asset.size();
        let screen_level = crate::frame::mip_level(h, SCREEN_ROWS, asset.views[0].len());
        for &yaw_deg in &cfg.yaws {
            let yaw = yaw_deg.to_radians();
            for &setup in &cfg.lights {
                let lights = setup.lights(asset.radius, asset.height, yaw as f32);
                let tl = truth_lights(&lights);
                let t = Instant::now();
                let truths: Vec<(bool, LinearImage)> = [false, true]
                    .into_iter()
                    .map(|sh| (sh, crate::bake::render_truth(*obj, yaw as f32, w, h, &tl, AMBIENT, sh, TRUTH_SS)))
                    .collect();
                eprintln!("{} yaw {yaw_deg} {}: truth in {:.0} ms", obj.name(), setup.name(), ms_since(t));
                for (mode, m) in combos(cfg, w) {
                    done += 1;
                    let label = m.map_or(String::new(), |m| format!(" M={m}"));
                    eprintln!("[{done}/{total}] {} {}{label} yaw {yaw_deg} {}", obj.name(), mode.name(), setup.name());
                    let full = Shading::new(asset, yaw, 0, &lights, mode, m);
                    let img = full.shade(&lights, AMBIENT);
                    let ms = full.time(&lights, AMBIENT, cfg.runs);
                    let ms_screen =
                        Shading::new(asset, yaw, screen_level, &lights, mode, m).time(&lights, AMBIENT, cfg.runs);
                    for (shadows, truth) in &truths {
                        let (rmse, psnr) = error(&img, truth);
                        rows.push(Row {
                            object: obj.name(),
                            mode,
                            m,
                            yaw: yaw_deg,
                            on_view: Config::on_view(yaw_deg),
                            light: setup.name(),
                            shadows: *shadows,
                            ms,
                            ms_screen,
                            rmse,
                            psnr,
                        });
                    }
                }
            }
        }
    }
    (rows, setups)
}

/// Per (mode, M): the aggregates of the summary and the plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub mode: Mode,
    pub m: Option<usize>,
    /// M as a fraction of W, e.g. "2W", "W/8".
    pub m_label: String,
    pub rmse: f64,
    pub rmse_noshadow: f64,
    pub rmse_shadow: f64,
    pub rmse_on: f64,
    pub rmse_between: f64,
    pub psnr: f64,
    pub ms: f64,
    pub ms_screen: f64,
    /// Mean RMSE per object, in the order of the config.
    pub per_object: Vec<(&'static str, f64)>,
    /// Mean RMSE per light setup.
    pub per_light: Vec<(&'static str, f64)>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// M as a fraction of the width: "2W", "W", "W/4".
pub fn m_fraction(m: usize, w: usize) -> String {
    if m >= 2 * w && m.is_multiple_of(w) {
        format!("{}W", m / w)
    } else if m == w {
        "W".into()
    } else if m < w && w.is_multiple_of(m) {
        format!("W/{}", w / m)
    } else {
        format!("{m}")
    }
}

/// Aggregates the rows per (mode, M fraction of W); objects may differ in W, so M is grouped
/// by its fraction.
pub fn summarize(rows: &[Row], widths: &[(&'static str, usize)]) -> Vec<Summary> {
    let width_of = |o: &str| widths.iter().find(|(n, _)| *n == o).map_or(1, |&(_, w)| w);
    let key = |r: &Row| (r.mode, r.m.map(|m| m_fraction(m, width_of(r.object))));
    let mut keys: Vec<(Mode, Option<String>)> = Vec::new();
    for r in rows {
        let k = key(r);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let objects: Vec<&'static str> = widths.iter().map(|&(n, _)| n).collect();
    let mut lights: Vec<&'static str> = Vec::new();
    for r in rows {
        if !lights.contains(&r.light) {
            lights.push(r.light);
        }
    }
    keys.into_iter()
        .map(|k| {
            let sel: Vec<&Row> = rows.iter().filter(|r| key(r) == k).collect();
            let mut ms: Vec<f64> = sel.iter().map(|r| r.ms).collect();
            let mut ms_screen: Vec<f64> = sel.iter().map(|r| r.ms_screen).collect();
            Summary {
                mode: k.0,
                m: sel.first().and_then(|r| r.m),
                m_label: k.1.clone().unwrap_or_else(|| "-".into()),
                rmse: mean(sel.iter().map(|r| r.rmse)),
                rmse_noshadow: mean(sel.iter().filter(|r| !r.shadows).map(|r| r.rmse)),
                rmse_shadow: mean(sel.iter().filter(|r| r.shadows).map(|r| r.rmse)),
                rmse_on: mean(sel.iter().filter(|r| r.on_view).map(|r| r.rmse)),
                rmse_between: mean(sel.iter().filter(|r| !r.on_view).map(|r| r.rmse)),
                psnr: mean(sel.iter().map(|r| r.psnr).filter(|p| p.is_finite())),
                ms: median(&mut ms),
                ms_screen: median(&mut ms_screen),
                per_object: objects
                    .iter()
                    .map(|&o| (o, mean(sel.iter().filter(|r| r.object == o).map(|r| r.rmse))))
                    .collect(),
                per_light: lights
                    .iter()
                    .map(|&l| (l, mean(sel.iter().filter(|r| r.light == l).map(|r| r.rmse))))
                    .collect(),
            }
        })
        .collect()
}

/// The summary row of a mode at its default map resolution (M = 2W for the map modes).
pub fn default_summary(summaries: &[Summary], mode: Mode) -> Option<&Summary> {
    summaries.iter().find(|s| s.mode == mode && (s.m.is_none() || s.m_label == "2W"))
}

/// The Markdown report: setup, summary tables, the goal check, the full table.
pub fn markdown(cfg: &Config, rows: &[Row], setups: &[Setup], summaries: &[Summary], seconds: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Run time against error\n");
    let _ = writeln!(
        s,
        "`spritewalk tradeoff{}`: {} objects baked at {} px wide ({} views), {} modes, map resolutions M ∈ {{{}}} \
         (rim components; M = 2·S_res, the paper's default is 2W), yaws {:?}° (on a reference view: multiples of 22.5°), light setups {}, truth \
         without and with shadows (`bake::render_truth`, {}×{} subsamples, ambient {}). {} rows in {:.0} s.\n",
        if cfg.width < 128 { " --quick" } else { "" },
        cfg.objects.len(),
        cfg.width,
        VIEWS,
        cfg.modes.len(),
        cfg.map_fractions.iter().map(|&(a, b)| m_fraction(64 * a / b, 64)).collect::<Vec<_>>().join(", "),
        cfg.yaws,
        cfg.lights.iter().map(|l| l.name()).collect::<Vec<_>>().join(", "),
        TRUTH_SS,
        TRUTH_SS,
        AMBIENT,
        rows.len(),
        seconds
    );
    let _ = writeln!(
        s,
        "Error: RMSE of premultiplied linear RGB over the pixels covered in the shaded image or the truth; \
         PSNR = −20·log10(RMSE). Time: median of {} runs of shading one sprite on one thread (view preparation, \
         shader set-up, every covered texel), at the asset's resolution and at the mip level at least {} rows tall \
         (\"screen\").\n",
        cfg.runs, SCREEN_ROWS
    );
    let _ = writeln!(s, "## Summary per mode (map modes at the default M = 2W)\n");
    let objects: Vec<&str> = setups.iter().map(|u| u.object).collect();
    let _ = write!(
        s,
        "| mode | mean RMSE | vs cylinder | RMSE no shadows | RMSE shadows | on view | between | mean PSNR dB | ms (full) | ms (screen) |"
    );
    for o in &objects {
        let _ = write!(s, " {o} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|{}", "---|".repeat(10 + objects.len()));
    let cyl = default_summary(summaries, Mode::Cylinder).map_or(f64::NAN, |c| c.rmse);
    for mode in &cfg.modes {
        let Some(u) = default_summary(summaries, *mode) else { continue };
        let _ = write!(
            s,
            "| {} | {:.4} | {:.2}× | {:.4} | {:.4} | {:.4} | {:.4} | {:.1} | {:.3} | {:.3} |",
            mode.name(),
            u.rmse,
            u.rmse / cyl,
            u.rmse_noshadow,
            u.rmse_shadow,
            u.rmse_on,
            u.rmse_between,
            u.psnr,
            u.ms,
            u.ms_screen
        );
        for (_, e) in &u.per_object {
            let _ = write!(s, " {e:.4} |");
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "\n## The paper's model at each map resolution\n");
    let _ = writeln!(s, "| mode | M | mean RMSE | mean PSNR dB | ms (full) | ms (screen) |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for u in summaries.iter().filter(|u| u.m.is_some()) {
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} | {:.1} | {:.3} | {:.3} |",
            u.mode.name(),
            u.m_label,
            u.rmse,
            u.psnr,
            u.ms,
            u.ms_screen
        );
    }
    let _ = writeln!(s, "\n## Mean RMSE per light setup\n");
    if let Some(first) = summaries.first() {
        let _ = write!(s, "| mode |");
        for (l, _) in &first.per_light {
            let _ = write!(s, " {l} |");
        }
        let _ = writeln!(s, "\n|---|{}", "---|".repeat(first.per_light.len()));
    }
    for mode in &cfg.modes {
        let Some(u) = default_summary(summaries, *mode) else { continue };
        let _ = write!(s, "| {} |", mode.name());
        for (_, e) in &u.per_light {
            let _ = write!(s, " {e:.4} |");
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "\n## Goal: mean RMSE at most half of `cylinder`'s\n");
    for mode in [Mode::Silhouette, Mode::Hull, Mode::HullShadow] {
        if let Some(u) = default_summary(summaries, mode) {
            let c = default_summary(summaries, Mode::Cylinder);
            let _ = writeln!(
                s,
                "- `{}`: mean RMSE {:.4} = {:.2} × cylinder's ({:.4}); time per sprite {:.2} × cylinder's (full), {:.2} × (screen){}",
                mode.name(),
                u.rmse,
                u.rmse / cyl,
                cyl,
                c.map_or(f64::NAN, |c| u.ms / c.ms),
                c.map_or(f64::NAN, |c| u.ms_screen / c.ms_screen),
                if u.rmse <= 0.5 * cyl { " — meets the goal" } else { " — misses the goal" }
            );
        }
    }
    let _ = writeln!(s, "\n## One-off set-up per asset (derivation from the RGBA views)\n");
    let _ = writeln!(s, "| object | size | screen level | silhouette ms | hull ms | hull voxels ms |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for u in setups {
        let _ = writeln!(
            s,
            "| {} | {}×{} | {}×{} | {:.0} | {:.0} | {:.0} |",
            u.object, u.size.0, u.size.1, u.screen_size.0, u.screen_size.1, u.silhouette_ms, u.hull_ms, u.occupancy_ms
        );
    }
    let _ = writeln!(s, "\n## All rows\n");
    let _ =
        writeln!(s, "| object | mode | M | yaw ° | view | light | truth | ms (full) | ms (screen) | RMSE | PSNR dB |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.4} | {:.1} |",
            r.object,
            r.mode.name(),
            r.m.map_or("-".to_string(), |m| m.to_string()),
            r.yaw,
            if r.on_view { "on" } else { "between" },
            r.light,
            if r.shadows { "shadows" } else { "no shadows" },
            r.ms,
            r.ms_screen,
            r.rmse,
            r.psnr
        );
    }
    s
}

/// The rows as CSV.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("object,mode,m,yaw_deg,on_view,light,shadows,ms,ms_screen,rmse,psnr\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{:.4},{:.4},{:.6},{:.3}",
            r.object,
            r.mode.name(),
            r.m.map_or(String::new(), |m| m.to_string()),
            r.yaw,
            r.on_view,
            r.light,
            r.shadows,
            r.ms,
            r.ms_screen,
            r.rmse,
            r.psnr
        );
    }
    s
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Writes the report for `cfg` into `out` (assets cached in `out/assets`).
pub fn report(out: &Path, cfg: &Config) -> Result<Vec<Summary>> {
    let t = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let assets = prepare_assets(&out.join("assets"), &cfg.objects, cfg.width)?;
    let (rows, setups) = measure(cfg, &assets);
    let widths: Vec<(&'static str, usize)> = assets.iter().map(|(o, a)| (o.name(), a.size().0)).collect();
    let summaries = summarize(&rows, &widths);
    let md = markdown(cfg, &rows, &setups, &summaries, t.elapsed().as_secs_f64());
    write(&out.join("tradeoff.md"), &md)?;
    write(&out.join("tradeoff.csv"), &csv(&rows))?;
    plot::plot_summaries(&summaries, &out.join("tradeoff.png"))?;
    eprintln!(
        "wrote {} rows to {}, {} and {} in {:.1} s",
        rows.len(),
        out.join("tradeoff.md").display(),
        out.join("tradeoff.csv").display(),
        out.join("tradeoff.png").display(),
        t.elapsed().as_secs_f64()
    );
    Ok(summaries)
}

/// `spritewalk tradeoff [--out DIR] [--quick]`.
pub fn run(out: &Path, quick: bool) -> Result<()> {
    report(out, &if quick { Config::quick() } else { Config::full() }).map(|_| ())
}

/// `spritewalk tradeoff` with all its flags: `--figures DIR` writes the figures (using the
/// asset cache under `--out`) instead of the report.
pub fn main(out: &Path, quick: bool, figures: Option<&PathBuf>) -> Result<()> {
    match figures {
        Some(dir) => figures::write_all(&out.join("assets"), dir),
        None => run(out, quick),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_by_hand() {
        let mut a = LinearImage::new(2, 1);
        let mut b = LinearImage::new(2, 1);
        a.data[0] = [0.5, 0.5, 0.5, 1.0];
        b.data[0] = [0.4, 0.5, 0.6, 1.0];
        // One covered pixel: errors 0.1, 0, 0.1 → RMSE sqrt(0.02/3).
        let (rmse, psnr) = error(&a, &b);
        assert!((rmse - (0.02f64 / 3.0).sqrt()).abs() < 1e-6);
        assert!((psnr + 20.0 * rmse.log10()).abs() < 1e-9);
        // A pixel covered in one image only counts in full.
        b.data[1] = [1.0, 1.0, 1.0, 1.0];
        assert!(error(&a, &b).0 > rmse);
        assert_eq!(error(&LinearImage::new(1, 1), &LinearImage::new(1, 1)).0, 0.0);
    }

    #[test]
    fn fractions_and_yaws() {
        assert_eq!(m_fraction(256, 128), "2W");
        assert_eq!(m_fraction(128, 128), "W");
        assert_eq!(m_fraction(16, 128), "W/8");
        assert!(Config::on_view(0.0) && Config::on_view(90.0) && Config::on_view(22.5));
        assert!(!Config::on_view(11.25) && !Config::on_view(95.625));
        let cfg = Config::full();
        let c = combos(&cfg, 128);
        assert_eq!(c.len(), 6 + 2 * 5);
        assert!(c.contains(&(Mode::Cylinder, Some(16))) && c.contains(&(Mode::Cylinder, Some(256))));
    }

    #[test]
    fn side_light_is_on_the_right() {
        for yaw in [0.0f32, 1.0, 3.0] {
            let l = LightSetup::Side.lights(0.5, 2.0, yaw)[0].position;
            assert!(l.dot(Facing::from_yaw(yaw).t) > 0.0);
        }
        let rim = LightSetup::Rim.lights(0.5, 2.0, 0.0)[0].position;
        assert!(((rim.x * rim.x + rim.z * rim.z).sqrt() - 0.5).abs() < 1e-6 && rim.y == 2.0);
    }
}
