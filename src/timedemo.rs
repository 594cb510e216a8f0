//! Timedemo: renders a camera path headless, every frame drawn anew (no pixel kept from the
//! last), and reports ms/frame. Like the window it keeps morphed views and shading maps
//! between frames, re-making only those whose key (quantised yaw, lights) changed;
//! `--no-morph-cache` morphs every frame anew.
//!
//! Input: a scene, a path (`sway`: the scene camera moved sideways by 0.25·sin(2π·i/60) m;
//! `orbit`: a circle around the scene's centre), a frame count and render options. Output:
//! min, median, p95 and max milliseconds per frame and fps, as text or one JSON object; with
//! `--error`, also how far each frame is from the exact one (morphing, every morph made, no
//! budget), drawn untimed by a second renderer.

use crate::camera::Camera;
use crate::frame::{FrameStats, RenderOptions, Renderer, StageTimes};
use crate::scene::Scene;
use std::time::Instant;

/// A camera path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    Sway,
    Orbit,
}

/// Timing of a run, milliseconds per frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Timing {
    pub frames: usize,
    pub min_ms: f64,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
    pub fps: f64,
    /// Sprites drawn, hidden (skipped: nearer sprites covered them) and culled in the last
    /// frame.
    pub drawn: usize,
    pub hidden: usize,
    pub culled: usize,
    /// The most memory the kept morphs held after any frame, MiB.
    pub morph_cache_mb: f64,
    /// Median ms per frame of each stage (`StageTimes`; the strip stages in CPU time summed
    /// over threads): where the time goes.
    pub stages: Vec<(&'static str, f64)>,
    /// Sprites shown from a stand-in (their morph deferred by the budget), summed over the
    /// timed frames.
    pub stand_ins: usize,
    /// Texels of the morphs made in the timed frames.
    pub morph_texels: usize,
    /// The frames against the exact ones, if asked for.
    pub error: Option<FrameError>,
}

/// How far a run's frames are from the exact frames of the same cameras, in 8-bit steps of
/// the red, green and blue channels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameError {
    /// Frames with any channel different.
    pub frames_differing: usize,
    /// The root mean square difference of a frame's channels: the mean over the frames, and
    /// the worst frame's.
    pub rmse_mean: f64,
    pub rmse_max: f64,
    /// The largest difference of any channel in any frame.
    pub max_diff: u8,
}

impl FrameError {
    /// Adds frame `a` against the exact frame `b` (same size).
    fn add(&mut self, a: &[u8], b: &[u8], frames: usize) {
        let (mut sum, mut max) = (0u64, 0u8);
        for (pa, pb) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
            for c in 0..3 {
                let d = pa[c].abs_diff(pb[c]);
                sum += u64::from(d) * u64::from(d);
                max = max.max(d);
            }
        }
        let channels = (a.len() / 4 * 3).max(1);
        let rmse = (sum as f64 / channels as f64).sqrt();
        self.frames_differing += usize::from(max > 0);
        self.rmse_mean += rmse / frames.max(1) as f64;
        self.rmse_max = self.rmse_max.max(rmse);
        self.max_diff = self.max_diff.max(max);
    }
}

/// How a stage's time is read from `StageTimes`.
type StageOf = fn(&StageTimes) -> u64;

/// The stages `Timing::stages` names, in order, with how each is read from `StageTimes`.
const STAGES: [(&str, StageOf); 8] = [
    ("setup", |t| t.setup),
    ("views", |t| t.views),
    ("strips", |t| t.strips),
    ("clear", |t| t.clear),
    ("sprites", |t| t.sprites),
    ("background", |t| t.background),
    ("pack", |t| t.pack),
    ("idle", |t| t.idle),
];

impl Timing {
    /// Summarises per-frame times (and each frame's stage times, if any).
    pub fn from_times(ms: Vec<f64>, stats: &FrameStats) -> Timing {
        Timing::from_frames(ms, &[], stats)
    }

    /// `from_times` with each frame's stage times.
    pub fn from_frames(mut ms: Vec<f64>, stages: &[StageTimes], stats: &FrameStats) -> Timing {
        ms.sort_by(f64::total_cmp);
        let n = ms.len().max(1);
        let at = |q: f64| ms.get(((n - 1) as f64 * q).round() as usize).copied().unwrap_or(0.0);
        let median = at(0.5);
        let stage_median = |get: StageOf| {
            let mut v: Vec<u64> = stages.iter().map(get).collect();
            v.sort_unstable();
            v.get(v.len() / 2).map_or(0.0, |&ns| ns as f64 / 1e6)
        };
        Timing {
            frames: ms.len(),
            min_ms: at(0.0),
            median_ms: median,
            p95_ms: at(0.95),
            max_ms: at(1.0),
            fps: if median > 0.0 { 1000.0 / median } else { 0.0 },
            drawn: stats.drawn,
            hidden: stats.hidden,
            culled: stats.culled,
            morph_cache_mb: stats.morph_cache_peak_bytes as f64 / (1 << 20) as f64,
            stages: STAGES.iter().map(|&(name, get)| (name, stage_median(get))).collect(),
            stand_ins: 0,
            morph_texels: 0,
            error: None,
        }
    }

    /// One JSON object.
    pub fn to_json(&self) -> String {
        let stages: Vec<String> = self.stages.iter().map(|(k, v)| format!("\"{k}\": {v:.3}")).collect();
        let error = self.error.as_ref().map_or(String::new(), |e| {
            format!(
                ", \"error\": {{\"frames_differing\": {}, \"rmse_mean\": {:.4}, \"rmse_max\": {:.4}, \"max_diff\": {}}}",
                e.frames_differing, e.rmse_mean, e.rmse_max, e.max_diff
            )
        });
        format!(
            "{{\"frames\": {}, \"min_ms\": {:.3}, \"median_ms\": {:.3}, \"p95_ms\": {:.3}, \"max_ms\": {:.3}, \"fps\": {:.1}, \"drawn\": {}, \"hidden\": {}, \"culled\": {}, \"morph_cache_mb\": {:.1}, \"stand_ins\": {}, \"morph_texels\": {}, \"stages_ms\": {{{}}}{error}}}",
            self.frames, self.min_ms, self.median_ms, self.p95_ms, self.max_ms, self.fps, self.drawn, self.hidden, self.culled, self.morph_cache_mb, self.stand_ins, self.morph_texels, stages.join(", ")
        )
    }

    /// The error against the exact frames as text, if it was measured.
    pub fn error_text(&self) -> Option<String> {
        self.error.as_ref().map(|e| {
            format!(
                "against the exact frames: {} of {} differ; RMSE {:.3} steps a frame on average, {:.3} at worst; largest difference {} steps (sprites shown from a stand-in: {} over the run)",
                e.frames_differing, self.frames, e.rmse_mean, e.rmse_max, e.max_diff, self.stand_ins
            )
        })
    }

    /// The stage medians as text: wall time of the set-up, the batches and the strip pass, then
    /// the strip pass's CPU time by stage.
    pub fn stages_text(&self) -> String {
        let get = |name: &str| self.stages.iter().find(|(k, _)| *k == name).map_or(0.0, |s| s.1);
        format!(
            "median ms per frame: set-up {:.2}, views and morphs {:.2}, strips {:.2} (CPU over threads: sprites {:.2}, background {:.2}, packing {:.2}, clearing {:.2}; the strips' threads idle {:.2})",
            get("setup"), get("views"), get("strips"), get("sprites"), get("background"), get("pack"), get("clear"), get("idle")
        )
    }

    /// Human-readable summary.
    pub fn to_text(&self) -> String {
        format!(
            "{} frames: min {:.2} ms, median {:.2} ms, p95 {:.2} ms, max {:.2} ms — {:.1} fps (sprites drawn {}, hidden {}, culled {}; morphs kept at most {:.0} MiB)",
            self.frames, self.min_ms, self.median_ms, self.p95_ms, self.max_ms, self.fps, self.drawn, self.hidden, self.culled, self.morph_cache_mb
        )
    }
}

/// The camera of frame `i` along `path`.
pub fn camera_at(scene: &Scene, path: Path, i: usize) -> Camera {
    let mut cam = Camera::from_start(&scene.camera);
    match path {
        Path::Sway => {
            let off = 0.25 * (std::f64::consts::TAU * i as f64 / 60.0).sin();
            cam.position += cam.right() * off;
        }
        Path::Orbit => {
            let centre = scene_centre(scene);
            let r = (cam.position - centre).length().max(1.0);
            let a0 = (cam.position.x - centre.x).atan2(cam.position.y - centre.y);
            let a = a0 + std::f64::consts::TAU * i as f64 / 240.0;
            cam.position = centre + glam::DVec2::new(a.sin(), a.cos()) * r;
            // Look at the centre: forward = (−sin yaw, −cos yaw) = (centre − position)/r.
            cam.yaw = a;
        }
    }
    cam
}

/// The centre of the scene's sprites (the origin without sprites).
pub fn scene_centre(scene: &Scene) -> glam::DVec2 {
    if scene.sprites.is_empty() {
        return glam::DVec2::ZERO;
    }
    let sum: glam::DVec2 = scene.sprites.iter().map(|s| s.position).sum();
    sum / scene.sprites.len() as f64
}

/// Renders `frames` frames along `path` and times each. With `compare`, each frame is also
/// drawn, untimed, by a second renderer with the same options but morphing, every morph made
/// (no budget), and the run's frames are measured against those (`Timing::error`; with
/// `--no-morph`, the nearest views' error). `progress` is called after each frame.
pub fn run(
    scene: &Scene,
    path: Path,
    frames: usize,
    options: RenderOptions,
    size: (u32, u32),
    compare: bool,
    mut progress: impl FnMut(usize),
) -> Timing {
    let mut r = Renderer::new(scene);
    r.options = options;
    let new_pixmap = || tiny_skia::Pixmap::new(size.0.max(1), size.1.max(1)).expect("non-zero size");
    let mut pm = new_pixmap();
    let mut exact = compare.then(|| {
        let mut e = Renderer::new(scene);
        e.options = RenderOptions { morph: true, morph_budget: None, ..options };
        (e, new_pixmap(), FrameError::default())
    });
    // One warm-up frame, at the path's frame 0: builds the shading maps and touches the
    // textures. The timed frames are the path's frames 1..=frames, so that none of them has
    // the warm-up's camera (which found every morph and map it needed already made).
    let cam0 = camera_at(scene, path, 0);
    r.render_into(scene, &cam0, &mut pm);
    if let Some((e, epm, _)) = exact.as_mut() {
        e.render_into(scene, &cam0, epm);
    }
    let (mut times, mut stages) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
    let (mut stand_ins, mut morph_texels) = (0, 0);
    for i in 0..frames {
        let cam = camera_at(scene, path, i + 1);
        let t = Instant::now();
        r.render_into(scene, &cam, &mut pm);
        times.push(t.elapsed().as_secs_f64() * 1000.0);
        stages.push(r.stats.times);
        stand_ins += r.stats.stand_ins;
        morph_texels += r.stats.morph_texels;
        if let Some((e, epm, err)) = exact.as_mut() {
            e.render_into(scene, &cam, epm);
            err.add(pm.data(), epm.data(), frames);
        }
        progress(i);
    }
    let mut timing = Timing::from_frames(times, &stages, &r.stats);
    (timing.stand_ins, timing.morph_texels) = (stand_ins, morph_texels);
    timing.error = exact.map(|(_, _, err)| err);
    timing
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_quantiles() {
        let t = Timing::from_times((1..=100).map(|i| i as f64).collect(), &FrameStats::default());
        assert_eq!((t.min_ms, t.max_ms), (1.0, 100.0));
        assert_eq!(t.median_ms, 51.0);
        assert_eq!(t.p95_ms, 95.0);
        assert!(t.to_json().contains("\"median_ms\": 51.000"));
    }

    #[test]
    fn stages_are_timed_and_reported() {
        let scene = Scene::empty(64, 48);
        let t = run(&scene, Path::Sway, 3, RenderOptions::default(), (64, 48), false, |_| {});
        let names: Vec<&str> = t.stages.iter().map(|s| s.0).collect();
        assert_eq!(names, ["setup", "views", "strips", "clear", "sprites", "background", "pack", "idle"]);
        let get = |n: &str| t.stages.iter().find(|s| s.0 == n).unwrap().1;
        assert!(get("strips") > 0.0 && get("background") > 0.0, "{:?}", t.stages);
        assert!(t.to_json().contains("\"stages_ms\": {\"setup\": "), "{}", t.to_json());
        assert!(t.stages_text().contains("background"));
    }

    #[test]
    fn orbit_looks_at_the_centre() {
        let scene = Scene::empty(8, 8);
        let mut s = scene.clone();
        s.camera.position = glam::DVec2::new(0.0, 10.0);
        for i in [0, 30, 100] {
            let c = camera_at(&s, Path::Orbit, i);
            let to_centre = (glam::DVec2::ZERO - c.position).normalize();
            assert!((c.forward() - to_centre).length() < 1e-9);
        }
    }
}
