//! The windowed walkthrough: minifb glue around [`crate::walk`], [`crate::hud`] and the
//! renderer.
//!
//! Each turn of the loop turns the window's input (or the script's) into a [`WalkState`]
//! change, draws a frame only when what it depends on changed (camera, lights, options, size;
//! overlays alone are redrawn without rendering) or the last frame still showed stand-ins for
//! morphs the budget deferred (`crate::budget`), and presents it; when nothing changed it only
//! polls events, at the rate minifb's `set_target_fps` sleeps to, so an idle window costs
//! next to no CPU. Scripted runs (`--script`) step a fixed dt of 1/30 s and ignore live input
//! but Esc, so the frames they record are the same bytes each run.

use crate::cli::WalkArgs;
use crate::error::{Error, Result};
use crate::frame::Renderer;
use crate::hud::{FrameTimes, HudInfo, Timing};
use crate::scene::Scene;
use crate::script::{Script, ScriptPlayer};
use crate::walk::{InputFrame, Key, ViewKey, WalkState};
use glam::DVec2;
use minifb::{InputCallback, MouseButton, MouseMode, Window, WindowOptions};
use rayon::prelude::*;
use std::cell::RefCell;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;
use tiny_skia::Pixmap;

/// Time step of scripted runs, s.
pub const SCRIPT_DT: f64 = 1.0 / 30.0;
/// How often an idle window polls for events, per second.
pub const IDLE_FPS: usize = 60;
/// How long a message (screenshot saved, ...) stays, s.
const MESSAGE_SECONDS: f64 = 3.0;

/// Opens the window on `scene` and walks until Esc, the window is closed, `--frames` or the
/// script's end.
pub fn run(scene: &Scene, args: &WalkArgs) -> Result<()> {
    let script = args.script.as_deref().map(Script::load).transpose()?;
    if args.frames == Some(0) {
        return Err(Error::Usage("--frames must be at least 1".into()));
    }
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (w, h) = args.size.unwrap_or((scene.width, scene.height));
    let title = format!("spritewalk: {} (H: help, Esc: quit)", scene.path.display());
    let opts = WindowOptions { resize: true, ..WindowOptions::default() };
    let mut window = Window::new(&title, w as usize, h as usize, opts)
        .map_err(|e| Error::Other(format!("cannot open the window: {e} (is an X server running and DISPLAY set?)")))?;
    window.set_target_fps(if script.is_some() { (1.0 / SCRIPT_DT).round() as usize } else { IDLE_FPS });
    let keys = Rc::new(RefCell::new(KeyEvents::default()));
    window.set_input_callback(Box::new(KeyRecorder(keys.clone())));
    let mut walk = Walk::new(scene, args, script, keys);
    while window.is_open() && walk.running() {
        let input = walk.input(&window);
        match walk.step(&input, window.get_size())? {
            Some((buffer, w, h)) => window.update_with_buffer(buffer, w, h).map_err(|e| Error::Other(e.to_string()))?,
            None => window.update(),
        }
    }
    walk.finish();
    Ok(())
}

/// Key presses as they arrive, so that a tap shorter than a frame is not lost (minifb's own
/// key state only tells what is down at each poll).
#[derive(Default)]
struct KeyEvents {
    down: HashSet<minifb::Key>,
    pressed: Vec<minifb::Key>,
}

struct KeyRecorder(Rc<RefCell<KeyEvents>>);

impl InputCallback for KeyRecorder {
    fn add_char(&mut self, _: u32) {}

    fn set_key_state(&mut self, key: minifb::Key, down: bool) {
        let mut e = self.0.borrow_mut();
        if !down {
            e.down.remove(&key);
        } else if e.down.insert(key) {
            // Auto-repeat sends more presses without releases: only the first counts.
            e.pressed.push(key);
        }
    }
}

/// Everything the loop keeps between frames.
struct Walk {
    scene: Scene,
    renderer: Renderer,
    state: WalkState,
    player: Option<ScriptPlayer>,
    keys: Rc<RefCell<KeyEvents>>,
    /// Frames to run, if bounded.
    limit: Option<u64>,
    frame: u64,
    quit: bool,
    /// What the current `render` shows.
    drawn: Option<Drawn>,
    /// Render scale while moving (adapted to the frame time), and whether it is allowed.
    scale: f64,
    adaptive: bool,
    /// Overlay state the current `shown` has (HUD, help, selection, message).
    shown_overlay: Option<OverlayKey>,
    render: Pixmap,
    shown: Pixmap,
    buffer: Vec<u32>,
    times: FrameTimes,
    mouse: Option<(f32, f32)>,
    last_tick: Instant,
    /// Seconds of walk time (fixed steps in scripts).
    clock: f64,
    message: Option<(String, f64)>,
    record: Option<PathBuf>,
    /// Mode fallback of the current mode (some asset lacks its layers).
    falls_back: bool,
    /// Ms per frame of all drawn frames, for the summary at the end.
    all_ms: Vec<f64>,
}

/// The view, window size and render size of a rendered frame.
type Drawn = (ViewKey, (u32, u32), (u32, u32));

#[derive(Clone, Debug, PartialEq)]
struct OverlayKey {
    hud: bool,
    help: bool,
    selected: usize,
    message: Option<String>,
}

impl Walk {
    fn new(scene: &Scene, args: &WalkArgs, script: Option<Script>, keys: Rc<RefCell<KeyEvents>>) -> Walk {
        let budget = Some(crate::budget::DEFAULT_MORPH_BUDGET);
        let state = WalkState::new(scene, args.budget.apply(args.skips.options(), budget));
        let player = script.map(ScriptPlayer::new);
        let limit = args.frames.or(player.as_ref().map(|p| p.length().max(1)));
        Walk {
            scene: scene.clone(),
            renderer: Renderer::new(scene),
            state,
            player,
            keys,
            limit,
            frame: 0,
            quit: false,
            drawn: None,
            scale: 1.0,
            adaptive: true,
            shown_overlay: None,
            render: Pixmap::new(1, 1).expect("1x1"),
            shown: Pixmap::new(1, 1).expect("1x1"),
            buffer: Vec::new(),
            times: FrameTimes::default(),
            mouse: None,
            last_tick: Instant::now(),
            clock: 0.0,
            message: None,
            record: args.record.clone(),
            falls_back: false,
            all_ms: Vec::new(),
        }
    }

    fn running(&self) -> bool {
        !self.quit && self.limit.is_none_or(|n| self.frame < n)
    }

    /// This frame's input: the script's, or the window's keys and mouse.
    fn input(&mut self, window: &Window) -> InputFrame {
        let pressed = std::mem::take(&mut self.keys.borrow_mut().pressed);
        if let Some(p) = &mut self.player {
            let mut input = p.next_frame();
            if pressed.contains(&minifb::Key::Escape) || window.is_key_down(minifb::Key::Escape) {
                input.pressed.push(Key::Escape);
            }
            return input;
        }
        let map = |keys: Vec<minifb::Key>| -> Vec<Key> {
            let mut v: Vec<Key> = keys.into_iter().filter_map(map_key).collect();
            v.sort();
            v.dedup();
            v
        };
        // A key pressed and released between two polls still counts as down for this frame.
        let down = map(window.get_keys().into_iter().chain(pressed.iter().copied()).collect());
        let pressed = map(pressed);
        let mut drag = DVec2::ZERO;
        if window.get_mouse_down(MouseButton::Left) {
            if let Some((x, y)) = window.get_mouse_pos(MouseMode::Pass) {
                if let Some((lx, ly)) = self.mouse {
                    drag = DVec2::new((x - lx) as f64, (y - ly) as f64);
                }
                self.mouse = Some((x, y));
            }
        } else {
            self.mouse = None;
        }
        InputFrame { down, pressed, drag }
    }

    /// Applies the input; returns the frame to present when it changed.
    fn step(&mut self, input: &InputFrame, window_size: (usize, usize)) -> Result<Option<(&[u32], usize, usize)>> {
        let now = Instant::now();
        let dt = if self.player.is_some() { SCRIPT_DT } else { now.duration_since(self.last_tick).as_secs_f64() };
        self.last_tick = now;
        self.clock += dt;
        self.state.apply(input, dt);
        let requests = self.state.take_requests();
        if requests.quit {
            self.quit = true;
            return Ok(None);
        }
        if self.message.as_ref().is_some_and(|(_, until)| self.clock >= *until) {
            self.message = None;
        }
        if self.state.adaptive != self.adaptive {
            self.adaptive = self.state.adaptive;
            let on = if self.adaptive { "on" } else { "off" };
            self.message = Some((format!("lower resolution while moving: {on}"), self.clock + MESSAGE_SECONDS));
        }
        let clamp = |v: usize| v.clamp(1, crate::scene::MAX_OUTPUT_SIDE as usize) as u32;
        let size = (clamp(window_size.0), clamp(window_size.1));
        let t0 = Instant::now();
        let view = self.state.view();
        // While the view moves, live runs may render smaller to keep the frame rate up; a still
        // view is always drawn at full size. Scripted and recorded runs never scale.
        let moving = self.drawn.as_ref().is_some_and(|d| d.0 != view);
        let adaptive = self.adaptive && moving && self.player.is_none() && self.record.is_none();
        // Huge windows render at most MAX_RENDER_PIXELS and are scaled up.
        let cap = (MAX_RENDER_PIXELS / (size.0 as f64 * size.1 as f64)).sqrt().min(1.0);
        let scale = if adaptive { self.scale.min(cap) } else { cap };
        let rsize = (((size.0 as f64 * scale).round() as u32).max(1), ((size.1 as f64 * scale).round() as u32).max(1));
        // A frame that showed stand-ins for morphs the budget deferred is drawn again, still
        // view or not, until every morph is made: a view held still becomes exact.
        let waiting = self.renderer.stats.stand_ins > 0;
        let rendered = waiting || self.drawn.as_ref().is_none_or(|d| d.0 != view || d.1 != size || d.2 != rsize);
        if rendered {
            if (self.render.width(), self.render.height()) != rsize {
                self.render = Pixmap::new(rsize.0, rsize.1).expect("a frame size in 1..=MAX_OUTPUT_SIDE");
            }
            if (self.shown.width(), self.shown.height()) != size {
                self.shown = Pixmap::new(size.0, size.1).expect("a frame size in 1..=MAX_OUTPUT_SIDE");
            }
            self.scene.lights.clone_from(&self.state.lights);
            self.renderer.options = self.state.options;
            self.renderer.render_into(&self.scene, &self.state.camera, &mut self.render);
            self.falls_back = !self.state.mode().layers_available(&self.scene.assets);
            self.drawn = Some((view, size, rsize));
            if adaptive {
                self.scale = adapt_scale(self.scale, t0.elapsed().as_secs_f64() * 1000.0);
            }
        }
        let overlay = OverlayKey {
            hud: self.state.hud,
            help: self.state.help,
            selected: self.state.selected,
            message: self.message.as_ref().map(|m| m.0.clone()),
        };
        let present = rendered || self.shown_overlay.as_ref() != Some(&overlay);
        if present {
            self.compose();
            self.shown_overlay = Some(overlay);
        }
        if rendered {
            let ms = t0.elapsed().as_secs_f64() * 1000.0;
            self.times.push(ms);
            self.all_ms.push(ms);
        }
        if requests.screenshot {
            let msg = match self.screenshot() {
                Ok(p) => format!("saved {}", p.display()),
                Err(e) => format!("screenshot failed: {e}"),
            };
            eprintln!("{msg}");
            self.message = Some((msg, self.clock + MESSAGE_SECONDS));
        }
        if let Some(dir) = &self.record {
            crate::cli::save_pixmap(&self.shown, &dir.join(format!("frame_{:05}.png", self.frame)))?;
        }
        self.frame += 1;
        Ok(present.then_some((&self.buffer[..], size.0 as usize, size.1 as usize)))
    }

    /// Copies the rendered frame, draws the overlays and converts it for minifb (0RGB).
    fn compose(&mut self) {
        if (self.render.width(), self.render.height()) == (self.shown.width(), self.shown.height()) {
            self.shown.data_mut().copy_from_slice(self.render.data());
        } else {
            upscale(&self.render, &mut self.shown);
        }
        let timing = match &self.player {
            Some(_) => Timing::Scripted { frame: self.frame, of: self.limit.unwrap_or(0), dt: SCRIPT_DT },
            None => Timing::Measured(self.times.median()),
        };
        let info = HudInfo {
            timing,
            state: &self.state,
            stats: self.renderer.stats,
            mode_falls_back: self.falls_back,
            render_scale: self.render.width() as f64 / self.shown.width() as f64,
            message: self.message.as_ref().map(|m| m.0.as_str()),
        };
        crate::hud::draw_overlays(&mut self.shown, &info);
        let n = (self.shown.width() * self.shown.height()) as usize;
        self.buffer.resize(n, 0);
        // The frame is opaque, so premultiplied equals straight colour.
        self.buffer.par_chunks_mut(4096).zip(self.shown.pixels().par_chunks(4096)).for_each(|(out, px)| {
            for (o, p) in out.iter_mut().zip(px) {
                *o = (p.red() as u32) << 16 | (p.green() as u32) << 8 | p.blue() as u32;
            }
        });
    }

    /// Saves the shown frame as the next free `spritewalk-NNNN.png` in the current folder.
    fn screenshot(&self) -> Result<PathBuf> {
        let path = (1..10_000)
            .map(|i| PathBuf::from(format!("spritewalk-{i:04}.png")))
            .find(|p| !p.exists())
            .ok_or_else(|| Error::Other("spritewalk-0001.png .. spritewalk-9999.png all exist".into()))?;
        crate::cli::save_pixmap(&self.shown, Path::new(&path))?;
        Ok(path)
    }

    /// Prints a summary of the frame times.
    fn finish(&self) {
        let mut v = self.all_ms.clone();
        if v.is_empty() {
            return;
        }
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        eprintln!(
            "walk: {} frames, {} drawn; ms per drawn frame: median {:.1}, p95 {:.1}, max {:.1}",
            self.frame,
            v.len(),
            q(0.5),
            q(0.95),
            q(1.0)
        );
    }
}

/// Frame time the lower resolution while moving aims at, ms.
pub const TARGET_MS: f64 = 33.0;
/// Lowest render scale while moving.
pub const MIN_SCALE: f64 = 0.25;
/// Most pixels a frame is rendered with (twice 3840×2160); larger windows get it scaled up.
pub const MAX_RENDER_PIXELS: f64 = 2.0 * 3840.0 * 2160.0;

/// The next render scale after a moving frame at `scale` took `ms`: the pixel count goes with
/// the square of the scale, so the scale moves halfway towards `scale·sqrt(TARGET_MS/ms)`;
/// frame times near the target leave it alone, so it settles instead of hunting.
pub fn adapt_scale(scale: f64, ms: f64) -> f64 {
    if !(ms.is_finite() && ms > 0.0) || (0.6 * TARGET_MS..=1.25 * TARGET_MS).contains(&ms) {
        return scale;
    }
    let want = (scale * (TARGET_MS / ms).sqrt()).clamp(MIN_SCALE, 1.0);
    (0.5 * (scale + want)).clamp(MIN_SCALE, 1.0)
}

/// Bilinear upscale of the (opaque) `src` to the size of `dst`.
fn upscale(src: &Pixmap, dst: &mut Pixmap) {
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    let (dw, dh) = (dst.width() as usize, dst.height() as usize);
    let px = src.data();
    let (fx, fy) = (sw as f32 / dw as f32, sh as f32 / dh as f32);
    // Per destination column: the two source columns and the weight of the second.
    let cols: Vec<(usize, usize, f32)> = (0..dw)
        .map(|x| {
            let s = ((x as f32 + 0.5) * fx - 0.5).clamp(0.0, (sw - 1) as f32);
            let x0 = s.floor() as usize;
            (x0, (x0 + 1).min(sw - 1), s - x0 as f32)
        })
        .collect();
    dst.data_mut().par_chunks_mut(dw * 4).enumerate().for_each(|(y, row)| {
        let s = ((y as f32 + 0.5) * fy - 0.5).clamp(0.0, (sh - 1) as f32);
        let y0 = s.floor() as usize;
        let (y1, wy) = ((y0 + 1).min(sh - 1), s - y0 as f32);
        let (r0, r1) = (&px[y0 * sw * 4..(y0 + 1) * sw * 4], &px[y1 * sw * 4..(y1 + 1) * sw * 4]);
        for (out, &(x0, x1, wx)) in row.chunks_exact_mut(4).zip(&cols) {
            for c in 0..4 {
                let top = r0[x0 * 4 + c] as f32 * (1.0 - wx) + r0[x1 * 4 + c] as f32 * wx;
                let bot = r1[x0 * 4 + c] as f32 * (1.0 - wx) + r1[x1 * 4 + c] as f32 * wx;
                out[c] = (top * (1.0 - wy) + bot * wy + 0.5) as u8;
            }
        }
    });
}

/// The walkthrough's key for a minifb key.
fn map_key(k: minifb::Key) -> Option<Key> {
    use minifb::Key as M;
    Some(match k {
        M::W => Key::W,
        M::A => Key::A,
        M::S => Key::S,
        M::D => Key::D,
        M::Q => Key::Q,
        M::E => Key::E,
        M::Up => Key::Up,
        M::Down => Key::Down,
        M::Left => Key::Left,
        M::Right => Key::Right,
        M::LeftShift | M::RightShift => Key::Shift,
        M::PageUp => Key::PageUp,
        M::PageDown => Key::PageDown,
        M::Home => Key::Home,
        M::R => Key::R,
        M::M => Key::M,
        M::O => Key::O,
        M::Tab => Key::Tab,
        M::J => Key::J,
        M::L => Key::L,
        M::I => Key::I,
        M::K => Key::K,
        M::Minus | M::NumPadMinus => Key::Minus,
        M::Equal | M::NumPadPlus => Key::Equal,
        M::U => Key::U,
        M::H => Key::H,
        M::F1 => Key::F1,
        M::P => Key::P,
        M::F => Key::F,
        M::Escape => Key::Escape,
        M::Key1 | M::NumPad1 => Key::Digit(1),
        M::Key2 | M::NumPad2 => Key::Digit(2),
        M::Key3 | M::NumPad3 => Key::Digit(3),
        M::Key4 | M::NumPad4 => Key::Digit(4),
        M::Key5 | M::NumPad5 => Key::Digit(5),
        M::Key6 | M::NumPad6 => Key::Digit(6),
        M::Key7 | M::NumPad7 => Key::Digit(7),
        M::Key8 | M::NumPad8 => Key::Digit(8),
        M::Key9 | M::NumPad9 => Key::Digit(9),
        M::Key0 | M::NumPad0 => Key::Digit(0),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adapted_scale_settles_near_the_target_and_stays_in_range() {
        for full_ms in [10.0, 50.0, 72.0, 400.0, 5000.0] {
            let mut s = 1.0;
            for _ in 0..30 {
                s = adapt_scale(s, full_ms * s * s);
                assert!((MIN_SCALE..=1.0).contains(&s), "{s}");
            }
            let ms = full_ms * s * s;
            let ok =
                (0.6 * TARGET_MS..=1.25 * TARGET_MS).contains(&ms) || !(MIN_SCALE + 1e-6..=1.0 - 1e-6).contains(&s);
            assert!(ok, "full {full_ms} ms: scale {s}, {ms:.1} ms");
        }
        assert_eq!(adapt_scale(0.5, f64::NAN), 0.5);
        assert_eq!(adapt_scale(0.5, 0.0), 0.5);
    }

    #[test]
    fn upscale_keeps_flat_colour_and_corners() {
        let mut src = Pixmap::new(3, 2).unwrap();
        src.fill(tiny_skia::Color::from_rgba8(10, 200, 30, 255));
        for (w, h) in [(3, 2), (7, 5), (1, 1), (1280, 3)] {
            let mut dst = Pixmap::new(w, h).unwrap();
            upscale(&src, &mut dst);
            assert!(dst.pixels().iter().all(|p| (p.red(), p.green(), p.blue(), p.alpha()) == (10, 200, 30, 255)));
        }
        let mut src = Pixmap::new(2, 1).unwrap();
        src.data_mut().copy_from_slice(&[0, 0, 0, 255, 200, 200, 200, 255]);
        let mut dst = Pixmap::new(8, 1).unwrap();
        upscale(&src, &mut dst);
        let reds: Vec<u8> = dst.pixels().iter().map(|p| p.red()).collect();
        assert_eq!((reds[0], reds[7]), (0, 200));
        assert!(reds.windows(2).all(|w| w[0] <= w[1]), "{reds:?}");
    }

    #[test]
    fn every_walk_key_has_a_window_key() {
        use minifb::Key as M;
        let all = [
            M::W,
            M::A,
            M::S,
            M::D,
            M::Q,
            M::E,
            M::Up,
            M::Down,
            M::Left,
            M::Right,
            M::LeftShift,
            M::PageUp,
            M::PageDown,
            M::Home,
            M::R,
            M::M,
            M::O,
            M::Tab,
            M::J,
            M::L,
            M::I,
            M::K,
            M::Minus,
            M::Equal,
            M::U,
            M::H,
            M::F1,
            M::P,
            M::F,
            M::Escape,
            M::Key1,
            M::Key2,
            M::Key3,
            M::Key4,
            M::Key5,
            M::Key6,
            M::Key7,
            M::Key8,
            M::Key9,
            M::Key0,
        ];
        let mut mapped: Vec<Key> = all.into_iter().filter_map(map_key).collect();
        mapped.sort();
        let mut want = Key::ALL.to_vec();
        want.sort();
        assert_eq!(mapped, want);
    }
}
