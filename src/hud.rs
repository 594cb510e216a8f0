//! The walkthrough's overlays, drawn with tiny-skia over a finished frame: the HUD (frame
//! time, mode, sprite counts, camera, lights), markers where the lights are, the help overlay
//! and short messages.
//!
//! Text is the public-domain 8×8 bitmap font of `font8x8`, drawn as opaque pixels with a dark
//! shadow, at 1× or (on windows of 1200×640 and more) 2×. Panels are semi-transparent
//! `fill_rect`s. Everything clips to the pixmap, so any size down to 1×1 is safe.

use crate::camera::Camera;
use crate::frame::FrameStats;
use crate::walk::WalkState;
use std::collections::VecDeque;
use tiny_skia::{Color, Paint, PathBuilder, Pixmap, PremultipliedColorU8, Rect, Stroke, Transform};

/// Glyph size at 1×, pixels.
pub const GLYPH: u32 = 8;
/// Frames the moving median of the frame time covers.
pub const MEDIAN_FRAMES: usize = 31;

const WHITE: [u8; 3] = [240, 240, 240];
const YELLOW: [u8; 3] = [255, 214, 64];
const CYAN: [u8; 3] = [120, 210, 255];
const GREY: [u8; 3] = [170, 170, 170];

/// The text scale for a frame size: 2 on large frames, else 1.
pub fn ui_scale(width: u32, height: u32) -> u32 {
    if width >= 1200 && height >= 640 {
        2
    } else {
        1
    }
}

/// Width of `s` in pixels at `scale`.
pub fn text_width(s: &str, scale: u32) -> u32 {
    s.chars().count() as u32 * GLYPH * scale
}

/// Height of a line of text (glyph plus spacing) at `scale`.
pub fn line_height(scale: u32) -> u32 {
    (GLYPH + 2) * scale
}

/// Draws `s` with its top-left corner at (x, y): each glyph pixel a `scale`×`scale` block, with
/// a dark shadow one block down and right. Non-ASCII characters are drawn as `?`.
pub fn draw_text(pm: &mut Pixmap, x: i32, y: i32, s: &str, scale: u32, rgb: [u8; 3]) {
    let shadow = PremultipliedColorU8::from_rgba(0, 0, 0, 255).expect("opaque");
    let color = PremultipliedColorU8::from_rgba(rgb[0], rgb[1], rgb[2], 255).expect("opaque");
    let k = scale.max(1) as i32;
    for (offset, c) in [(k, shadow), (0, color)] {
        let mut gx = x + offset;
        for ch in s.chars() {
            let code = if ch.is_ascii() { ch as usize } else { '?' as usize };
            let glyph = font8x8::legacy::BASIC_LEGACY[code];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        fill_block(pm, gx + col * k, y + offset + row as i32 * k, k, c);
                    }
                }
            }
            gx += 8 * k;
        }
    }
}

fn fill_block(pm: &mut Pixmap, x: i32, y: i32, k: i32, c: PremultipliedColorU8) {
    let (w, h) = (pm.width() as i32, pm.height() as i32);
    let (x0, x1, y0, y1) = (x.max(0), (x + k).min(w), y.max(0), (y + k).min(h));
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    let px = pm.pixels_mut();
    for yy in y0..y1 {
        let row = (yy * w) as usize;
        px[row + x0 as usize..row + x1 as usize].fill(c);
    }
}

/// A semi-transparent dark panel.
pub fn panel(pm: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, alpha: u8) {
    if let Some(r) = Rect::from_xywh(x, y, w, h) {
        let mut paint = Paint::default();
        paint.set_color_rgba8(12, 14, 20, alpha);
        pm.fill_rect(r, &paint, Transform::identity(), None);
    }
}

/// A moving median of frame times.
#[derive(Clone, Debug, Default)]
pub struct FrameTimes {
    samples: VecDeque<f64>,
}

impl FrameTimes {
    /// Adds one frame's time, ms (non-finite values are ignored).
    pub fn push(&mut self, ms: f64) {
        if !ms.is_finite() {
            return;
        }
        if self.samples.len() == MEDIAN_FRAMES {
            self.samples.pop_front();
        }
        self.samples.push_back(ms);
    }

    /// The median of the last frames, if any.
    pub fn median(&self) -> Option<f64> {
        let mut v: Vec<f64> = self.samples.iter().copied().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        Some(if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 })
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// The first HUD line: measured frame time, or (scripted runs, whose frames must be the same
/// bytes every run) the script's frame counter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Timing {
    /// Median ms per drawn frame (render, overlays, conversion), if any frame was drawn yet.
    Measured(Option<f64>),
    /// Frame `frame` of `of` of a script played with a fixed time step of `dt` seconds.
    Scripted { frame: u64, of: u64, dt: f64 },
}

/// What the HUD shows.
#[derive(Clone, Copy, Debug)]
pub struct HudInfo<'a> {
    pub timing: Timing,
    pub state: &'a WalkState,
    pub stats: FrameStats,
    /// Whether some sprite lacks the layers of the mode (and uses `cylinder` instead).
    pub mode_falls_back: bool,
    /// Render size over window size (below 1 while the view moves on a slow machine).
    pub render_scale: f64,
    /// A short message (screenshot saved, ...), shown even without the HUD.
    pub message: Option<&'a str>,
}

/// The HUD's lines, each with its colour.
pub fn hud_lines(info: &HudInfo) -> Vec<(String, [u8; 3])> {
    let s = info.state;
    let mut out = Vec::new();
    out.push((
        match info.timing {
            Timing::Measured(Some(ms)) if info.render_scale < 0.995 => {
                format!("{:.0} fps {ms:.1} ms @{:.0}%", 1000.0 / ms.max(1e-3), info.render_scale * 100.0)
            }
            Timing::Measured(Some(ms)) => format!("{:.0} fps  {ms:.1} ms/frame", 1000.0 / ms.max(1e-3)),
            Timing::Measured(None) => "-- fps".to_string(),
            Timing::Scripted { frame, of, dt } => format!("script {frame}/{of} dt {:.1}ms", dt * 1000.0),
        },
        WHITE,
    ));
    let modes = crate::shade::Mode::ALL;
    let n = modes.iter().position(|&m| m == s.mode()).map_or(0, |i| i + 1);
    let star = if info.mode_falls_back { "*" } else { "" };
    out.push((format!("{n}:{}{star} morph {}", s.mode().name(), if s.options.morph { "on" } else { "off" }), CYAN));
    if info.stats.stand_ins > 0 {
        // Sprites whose morph the budget deferred (`budget`), shown from a stand-in meanwhile.
        out.push((format!("morphs waiting {}", info.stats.stand_ins), CYAN));
    }
    out.push((format!("drawn {} hidden {} culled {}", info.stats.drawn, info.stats.hidden, info.stats.culled), WHITE));
    let c = &s.camera;
    out.push((
        format!("{:.1},{:.1} yaw {:.0} up {:.0}", c.position.x, c.position.y, c.yaw.to_degrees(), c.pitch.to_degrees()),
        GREY,
    ));
    let lights = &s.lights;
    if lights.is_empty() {
        out.push(("no lights".to_string(), GREY));
    }
    const SHOWN: usize = 3;
    let mut shown: Vec<usize> = (0..lights.len().min(SHOWN)).collect();
    if s.selected >= SHOWN && s.selected < lights.len() {
        shown[SHOWN - 1] = s.selected;
    }
    for &i in &shown {
        let l = &lights[i];
        let p = l.position;
        let sel = i == s.selected;
        out.push((
            format!("{}L{} {:.1},{:.1},{:.1} E{:.2}", if sel { ">" } else { " " }, i + 1, p.x, p.y, p.z, l.intensity),
            if sel { YELLOW } else { WHITE },
        ));
    }
    if lights.len() > shown.len() {
        out.push((format!(" +{} more (Tab)", lights.len() - shown.len()), GREY));
    }
    out.push(("H help  U hide".to_string(), GREY));
    out
}

/// Draws the overlays the state asks for onto a finished frame.
pub fn draw_overlays(pm: &mut Pixmap, info: &HudInfo) {
    let scale = ui_scale(pm.width(), pm.height());
    if info.state.hud {
        draw_light_markers(pm, &info.state.camera, info.state, scale);
        // The help panel takes the HUD's place.
        if !info.state.help {
            draw_hud(pm, info, scale);
        }
    }
    if info.state.help {
        draw_help(pm, scale);
    }
    if let Some(m) = info.message {
        let lh = line_height(scale) as i32;
        let y = pm.height() as i32 - lh - 4 * scale as i32;
        panel(pm, 0.0, (y - 3 * scale as i32) as f32, (text_width(m, scale) + 12 * scale) as f32, (lh + 4) as f32, 170);
        draw_text(pm, 6 * scale as i32, y, m, scale, YELLOW);
    }
}

/// The HUD panel in the top-left corner.
pub fn draw_hud(pm: &mut Pixmap, info: &HudInfo, scale: u32) {
    let lines = hud_lines(info);
    let pad = 4 * scale;
    let lh = line_height(scale);
    let w = lines.iter().map(|(t, _)| text_width(t, scale)).max().unwrap_or(0) + 2 * pad;
    let h = lines.len() as u32 * lh + 2 * pad - 2 * scale;
    panel(pm, 0.0, 0.0, w as f32, h as f32, 150);
    for (i, (t, c)) in lines.iter().enumerate() {
        draw_text(pm, pad as i32, (pad + i as u32 * lh) as i32, t, scale, *c);
    }
}

/// A ring where each light is on screen, numbered; the selected one in yellow.
pub fn draw_light_markers(pm: &mut Pixmap, camera: &Camera, state: &WalkState, scale: u32) {
    let proj = camera.projection(pm.width(), pm.height());
    for (i, l) in state.lights.iter().enumerate() {
        let Some((p, _)) = proj.project(l.position) else { continue };
        let (x, y) = (p.x as f32, p.y as f32);
        let r = 5.0 * scale as f32;
        if !(x > -r && y > -r && x < pm.width() as f32 + r && y < pm.height() as f32 + r) {
            continue;
        }
        let rgb = if i == state.selected { YELLOW } else { WHITE };
        let Some(path) = PathBuilder::from_circle(x, y, r) else { continue };
        for (width, c) in [(3.0, [0, 0, 0]), (1.5, rgb)] {
            let mut paint = Paint::default();
            paint.set_color(Color::from_rgba8(c[0], c[1], c[2], 255));
            paint.anti_alias = true;
            let stroke = Stroke { width: width * scale as f32, ..Stroke::default() };
            pm.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
        }
        let label = format!("{}", i + 1);
        draw_text(pm, (x + r + 2.0) as i32, (y - r) as i32, &label, scale, rgb);
    }
}

/// The help overlay: every key and what it does, in a centred panel.
pub fn draw_help(pm: &mut Pixmap, scale: u32) {
    let rows = crate::walk::HELP;
    let title = "spritewalk keys (H closes)";
    let key_w = rows.iter().map(|(k, _)| text_width(k, scale)).max().unwrap_or(0);
    let act_w = rows.iter().map(|(_, a)| text_width(a, scale)).max().unwrap_or(0);
    let gap = 2 * GLYPH * scale;
    let pad = 8 * scale;
    let (pw, ph) = (pm.width(), pm.height());
    // Tight line spacing when the window is short.
    let mut lh = line_height(scale);
    if (rows.len() as u32 + 2) * lh + 2 * pad > ph {
        lh = (GLYPH + 1) * scale;
    }
    let w = (key_w + gap + act_w).max(text_width(title, scale)) + 2 * pad;
    let h = (rows.len() as u32 + 2) * lh + 2 * pad;
    let x0 = (pw as i32 - w as i32) / 2;
    let y0 = ((ph as i32 - h as i32) / 2).max(0);
    panel(pm, x0 as f32, y0 as f32, w as f32, h as f32, 200);
    let (tx, mut y) = (x0 + pad as i32, y0 + pad as i32);
    draw_text(pm, tx, y, title, scale, CYAN);
    y += 2 * lh as i32;
    for (k, a) in rows {
        draw_text(pm, tx, y, k, scale, YELLOW);
        draw_text(pm, tx + (key_w + gap) as i32, y, a, scale, WHITE);
        y += lh as i32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::RenderOptions;
    use crate::scene::Scene;

    fn state() -> WalkState {
        let mut scene = Scene::empty(64, 48);
        scene.lights.push(crate::scene::Light {
            position: glam::DVec3::new(1.0, 3.0, -5.0),
            intensity: 0.8,
            color: glam::Vec3::ONE,
            falloff: Default::default(),
        });
        WalkState::new(&scene, RenderOptions::default())
    }

    fn info(s: &WalkState) -> HudInfo<'_> {
        HudInfo {
            timing: Timing::Measured(Some(12.5)),
            state: s,
            stats: FrameStats { sprites: 10, drawn: 4, culled: 6, ..FrameStats::default() },
            mode_falls_back: false,
            render_scale: 1.0,
            message: Some("saved shot.png"),
        }
    }

    #[test]
    fn frame_time_median_moves() {
        let mut t = FrameTimes::default();
        assert_eq!(t.median(), None);
        for ms in [5.0, 1.0, 3.0] {
            t.push(ms);
        }
        assert_eq!(t.median(), Some(3.0));
        t.push(f64::NAN);
        t.push(10.0);
        assert_eq!(t.median(), Some(4.0));
        for _ in 0..MEDIAN_FRAMES {
            t.push(7.0);
        }
        assert_eq!((t.len(), t.median()), (MEDIAN_FRAMES, Some(7.0)));
    }

    #[test]
    fn text_draws_glyph_pixels_and_clips() {
        let mut pm = Pixmap::new(40, 12).unwrap();
        draw_text(&mut pm, 1, 1, "A", 1, [255, 255, 255]);
        let lit = pm.pixels().iter().filter(|p| p.red() == 255).count();
        assert!(lit > 10, "{lit}");
        // Far outside, negative, and large scales never panic.
        draw_text(&mut pm, -100, -100, "clip", 3, WHITE);
        draw_text(&mut pm, 35, 8, "édge", 2, WHITE);
        draw_text(&mut pm, i32::MAX / 4, 0, "x", 1, WHITE);
    }

    #[test]
    fn hud_lists_what_it_should() {
        let s = state();
        let lines: Vec<String> = hud_lines(&info(&s)).into_iter().map(|l| l.0).collect();
        let all = lines.join("\n");
        assert!(all.contains("80 fps") && all.contains("12.5 ms"), "{all}");
        assert!(all.contains(s.mode().name()) && all.contains("morph on"), "{all}");
        assert!(all.contains("drawn 4 hidden 0 culled 6"), "{all}");
        assert!(all.contains(">L1 1.0,3.0,-5.0 E0.80"), "{all}");
        // Short enough for a small window.
        assert!(lines.iter().all(|l| l.len() <= 30), "{all}");
        let low = HudInfo { render_scale: 0.5, ..info(&s) };
        assert!(hud_lines(&low)[0].0.contains("@50%"), "{:?}", hud_lines(&low)[0]);
        // Morphs the budget deferred are counted, on a line of their own only then.
        assert!(!all.contains("waiting"), "{all}");
        let late = HudInfo { stats: FrameStats { stand_ins: 12, ..info(&s).stats }, ..info(&s) };
        assert!(hud_lines(&late).iter().any(|l| l.0 == "morphs waiting 12"), "{:?}", hud_lines(&late));
    }

    #[test]
    fn overlays_at_any_size() {
        let mut s = state();
        s.help = true;
        for (w, h) in [(1, 1), (2, 3), (64, 48), (320, 180), (1280, 720)] {
            let mut pm = Pixmap::new(w, h).unwrap();
            pm.fill(Color::from_rgba8(90, 120, 200, 255));
            draw_overlays(&mut pm, &info(&s));
            assert!(pm.pixels().iter().all(|p| p.alpha() == 255), "stays opaque at {w}x{h}");
        }
        let mut pm = Pixmap::new(320, 180).unwrap();
        pm.fill(Color::from_rgba8(90, 120, 200, 255));
        s.help = false;
        draw_overlays(&mut pm, &info(&s));
        // The HUD panel darkens the corner and its text is bright.
        let p = pm.pixel(1, 1).unwrap();
        assert!(p.blue() < 150, "{p:?}");
        let bright = (0..60 * 320).filter(|&i| pm.pixels()[i].red() >= 230).count();
        assert!(bright > 50, "{bright}");
    }
}
