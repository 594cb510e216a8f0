//! The walkthrough's state and how input changes it, without a window.
//!
//! Input: an [`InputFrame`] per frame (keys held, keys that went down, mouse drag) and the
//! frame's time step. Output: a [`WalkState`]: the camera, the edited lights, the render
//! options the user switched, the overlays, and requests (screenshot, quit) for the window.
//! The frame drawn is a pure function of (scene, camera, lights, options), so the window only
//! compares [`WalkState::view`] with what it drew last to know whether to draw again.
//! [`crate::window`] feeds it from minifb, [`crate::script`] from a timeline.

use crate::camera::Camera;
use crate::frame::RenderOptions;
use crate::scene::{Light, Scene};
use crate::shade::Mode;
use glam::{DVec2, DVec3};

/// Walking speed, m/s.
pub const WALK_SPEED: f64 = 2.5;
/// Speed factor while Shift is held.
pub const RUN_FACTOR: f64 = 3.0;
/// Turning speed of the arrow keys, rad/s (90°/s).
pub const TURN_SPEED: f64 = std::f64::consts::FRAC_PI_2;
/// Looking up/down speed of PageUp/PageDown, rad/s (45°/s).
pub const LOOK_SPEED: f64 = std::f64::consts::FRAC_PI_4;
/// Most the view looks up or down, rad (40°).
pub const MAX_PITCH: f64 = 40.0 * std::f64::consts::PI / 180.0;
/// Mouse drag: radians of turn (or look) per pixel (0.2°).
pub const DRAG_RAD_PER_PX: f64 = 0.2 * std::f64::consts::PI / 180.0;
/// Light orbit speed, rad/s (60°/s).
pub const ORBIT_SPEED: f64 = std::f64::consts::FRAC_PI_3;
/// Light raise/lower speed, m/s.
pub const RAISE_SPEED: f64 = 2.0;
/// Lowest a light may be lowered, m.
pub const MIN_LIGHT_HEIGHT: f64 = 0.05;
/// Intensity factor per second while `-` or `=` is held.
pub const DIM_RATE: f64 = 1.5;
/// Clearance kept between the camera and every sprite's support cylinder, m.
pub const COLLISION_MARGIN: f64 = 0.3;

/// The keys the walkthrough knows (window-independent: the window and the script map to these).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Key {
    W,
    A,
    S,
    D,
    Q,
    E,
    Up,
    Down,
    Left,
    Right,
    Shift,
    PageUp,
    PageDown,
    Home,
    R,
    M,
    O,
    Tab,
    J,
    L,
    I,
    K,
    Minus,
    Equal,
    U,
    H,
    F1,
    P,
    F,
    Escape,
    /// The digit keys 1..9.
    Digit(u8),
}

impl Key {
    /// Every key, for the script's names.
    pub const ALL: [Key; 40] = [
        Key::W,
        Key::A,
        Key::S,
        Key::D,
        Key::Q,
        Key::E,
        Key::Up,
        Key::Down,
        Key::Left,
        Key::Right,
        Key::Shift,
        Key::PageUp,
        Key::PageDown,
        Key::Home,
        Key::R,
        Key::M,
        Key::O,
        Key::Tab,
        Key::J,
        Key::L,
        Key::I,
        Key::K,
        Key::Minus,
        Key::Equal,
        Key::U,
        Key::H,
        Key::F1,
        Key::P,
        Key::F,
        Key::Escape,
        Key::Digit(1),
        Key::Digit(2),
        Key::Digit(3),
        Key::Digit(4),
        Key::Digit(5),
        Key::Digit(6),
        Key::Digit(7),
        Key::Digit(8),
        Key::Digit(9),
        Key::Digit(0),
    ];

    /// The key's name in scripts (matched case-insensitively).
    pub fn name(self) -> &'static str {
        match self {
            Key::W => "W",
            Key::A => "A",
            Key::S => "S",
            Key::D => "D",
            Key::Q => "Q",
            Key::E => "E",
            Key::Up => "Up",
            Key::Down => "Down",
            Key::Left => "Left",
            Key::Right => "Right",
            Key::Shift => "Shift",
            Key::PageUp => "PageUp",
            Key::PageDown => "PageDown",
            Key::Home => "Home",
            Key::R => "R",
            Key::M => "M",
            Key::O => "O",
            Key::Tab => "Tab",
            Key::J => "J",
            Key::L => "L",
            Key::I => "I",
            Key::K => "K",
            Key::Minus => "Minus",
            Key::Equal => "Equal",
            Key::U => "U",
            Key::H => "H",
            Key::F1 => "F1",
            Key::P => "P",
            Key::F => "F",
            Key::Escape => "Esc",
            Key::Digit(1) => "1",
            Key::Digit(2) => "2",
            Key::Digit(3) => "3",
            Key::Digit(4) => "4",
            Key::Digit(5) => "5",
            Key::Digit(6) => "6",
            Key::Digit(7) => "7",
            Key::Digit(8) => "8",
            Key::Digit(9) => "9",
            Key::Digit(_) => "0",
        }
    }

    /// The key of a script name (case-insensitive; `Escape` is accepted for `Esc`).
    pub fn from_name(name: &str) -> Option<Key> {
        if name.eq_ignore_ascii_case("escape") {
            return Some(Key::Escape);
        }
        Key::ALL.into_iter().find(|k| k.name().eq_ignore_ascii_case(name))
    }
}

/// The keys of the walkthrough and what they do: the help overlay, `--help` and the README
/// list these.
pub const HELP: &[(&str, &str)] = &[
    ("W / Up, S / Down", "walk forward / back"),
    ("A / D", "step left / right"),
    ("Left / Right, Q / E", "turn left / right"),
    ("mouse drag (left button)", "turn and look up/down"),
    ("Shift (held)", "run (3x), faster light edits"),
    ("PageUp / PageDown", "look up / down (image shift)"),
    ("Home", "look level"),
    ("R", "back to the scene's start view"),
    ("M / Shift+M", "next / previous shading mode"),
    ("1 .. 9", "shading mode by number"),
    ("O", "view morphing on / off"),
    ("Tab / Shift+Tab", "select next / previous light"),
    ("J / L", "orbit the light around what you look at"),
    ("I / K", "raise / lower the light"),
    ("- / =", "dim / brighten the light"),
    ("U", "HUD on / off"),
    ("F", "lower resolution while moving on / off"),
    ("H or F1", "this help on / off"),
    ("P", "save a screenshot PNG"),
    ("Esc", "quit"),
];

/// What the input did in one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputFrame {
    /// Keys held down during the frame.
    pub down: Vec<Key>,
    /// Keys that went down this frame (each once, without auto-repeat).
    pub pressed: Vec<Key>,
    /// Mouse movement with the left button held, pixels (x right, y down).
    pub drag: DVec2,
}

impl InputFrame {
    fn held(&self, k: Key) -> bool {
        self.down.contains(&k)
    }

    fn hit(&self, k: Key) -> bool {
        self.pressed.contains(&k)
    }

    fn shift(&self) -> bool {
        self.held(Key::Shift)
    }
}

/// What the frame depends on: when this is unchanged, the frame is unchanged.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewKey {
    pub camera: Camera,
    pub lights: Vec<Light>,
    pub options: RenderOptions,
}

/// One-shot requests for the window, cleared by [`WalkState::take_requests`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Requests {
    pub screenshot: bool,
    pub quit: bool,
}

/// The walkthrough's state.
#[derive(Clone, Debug)]
pub struct WalkState {
    pub camera: Camera,
    /// The camera the scene starts with (R returns to it).
    pub start: Camera,
    /// The scene's lights as edited.
    pub lights: Vec<Light>,
    /// Index of the selected light (meaningless without lights).
    pub selected: usize,
    /// Render options; `options.mode` is always `Some`.
    pub options: RenderOptions,
    pub hud: bool,
    pub help: bool,
    /// Whether the window may render at a lower resolution while the view moves, to keep
    /// the frame rate up (the still view is always drawn at full resolution).
    pub adaptive: bool,
    /// Centre the selected light orbits around: picked when J or L goes down (see
    /// [`WalkState::orbit_centre`]).
    pub centre: DVec2,
    pub requests: Requests,
    colliders: Colliders,
    /// Sprite positions (x, z) and support radii, to pick the orbit centre from.
    sprites: std::sync::Arc<[(DVec2, f64)]>,
    /// The mean sprite position: the orbit centre when no sprite is in view.
    scene_centre: DVec2,
    /// Whether J or L was held last frame.
    orbiting: bool,
}

impl WalkState {
    /// The state a walk through `scene` starts in, with the given render options.
    pub fn new(scene: &Scene, options: RenderOptions) -> WalkState {
        let camera = Camera::from_start(&scene.camera);
        let centre = if scene.sprites.is_empty() {
            DVec2::ZERO
        } else {
            scene.sprites.iter().map(|s| s.position).sum::<DVec2>() / scene.sprites.len() as f64
        };
        WalkState {
            camera,
            start: camera,
            lights: scene.lights.clone(),
            selected: 0,
            options: RenderOptions { mode: Some(options.mode.unwrap_or(scene.shading.mode)), ..options },
            hud: true,
            help: false,
            adaptive: true,
            centre,
            requests: Requests::default(),
            colliders: Colliders::new(scene, COLLISION_MARGIN),
            sprites: scene
                .sprites
                .iter()
                .map(|s| (s.position, scene.assets[s.asset].radius as f64 * s.scale))
                .collect(),
            scene_centre: centre,
            orbiting: false,
        }
    }

    /// What a light orbits around: the sprite the camera looks at (the nearest whose support
    /// the view axis meets; else the one nearest the axis within 15° and 40 m), else the mean
    /// of all sprite positions.
    pub fn orbit_centre(&self) -> DVec2 {
        let (eye, fwd) = (self.camera.position, self.camera.forward());
        let cos_max = 15f64.to_radians().cos();
        let mut hit: Option<(f64, DVec2)> = None;
        let mut near: Option<(f64, DVec2)> = None;
        for &(p, r) in self.sprites.iter() {
            let d = p - eye;
            let (dist, along) = (d.length(), d.dot(fwd));
            if !(along > 0.0 && dist <= 40.0) {
                continue;
            }
            if (d - fwd * along).length() <= r && hit.is_none_or(|(t, _)| along < t) {
                hit = Some((along, p));
            }
            let cos = along / dist;
            if cos >= cos_max && near.is_none_or(|(c, _)| cos > c) {
                near = Some((cos, p));
            }
        }
        hit.or(near).map_or(self.scene_centre, |(_, p)| p)
    }

    /// The shading mode in use.
    pub fn mode(&self) -> Mode {
        self.options.mode.unwrap_or_default()
    }

    /// What the frame depends on.
    pub fn view(&self) -> ViewKey {
        ViewKey { camera: self.camera, lights: self.lights.clone(), options: self.options }
    }

    /// Takes (and clears) the pending requests.
    pub fn take_requests(&mut self) -> Requests {
        std::mem::take(&mut self.requests)
    }

    /// Applies one frame of input over `dt` seconds; returns whether anything visible changed
    /// (the frame or an overlay).
    pub fn apply(&mut self, input: &InputFrame, dt: f64) -> bool {
        let dt = if dt.is_finite() { dt.clamp(0.0, 0.25) } else { 0.0 };
        let before = (self.view(), self.selected, self.hud, self.help, self.adaptive);
        let shift = input.shift();
        self.walk(input, dt, shift);
        self.switches(input, shift);
        self.edit_light(input, dt, shift);
        if input.hit(Key::P) {
            self.requests.screenshot = true;
        }
        if input.hit(Key::Escape) {
            self.requests.quit = true;
        }
        before != (self.view(), self.selected, self.hud, self.help, self.adaptive)
    }

    fn walk(&mut self, input: &InputFrame, dt: f64, shift: bool) {
        let cam = &mut self.camera;
        let speed = WALK_SPEED * if shift { RUN_FACTOR } else { 1.0 };
        let axis = |plus: bool, minus: bool| plus as i32 as f64 - minus as i32 as f64;
        let ahead = axis(input.held(Key::W) || input.held(Key::Up), input.held(Key::S) || input.held(Key::Down));
        let side = axis(input.held(Key::D), input.held(Key::A));
        let turn = axis(input.held(Key::Left) || input.held(Key::Q), input.held(Key::Right) || input.held(Key::E));
        let look = axis(input.held(Key::PageUp), input.held(Key::PageDown));
        let dir = cam.forward() * ahead + cam.right() * side;
        if dir != DVec2::ZERO && dt > 0.0 {
            let target = cam.position + dir.normalize() * speed * dt;
            cam.position = self.colliders.resolve(cam.position, target);
        }
        // Dragging right turns right, dragging up looks up (mouse look).
        cam.yaw = wrap_angle(cam.yaw + turn * TURN_SPEED * dt - input.drag.x * DRAG_RAD_PER_PX);
        cam.pitch = (cam.pitch + look * LOOK_SPEED * dt - input.drag.y * DRAG_RAD_PER_PX).clamp(-MAX_PITCH, MAX_PITCH);
        if input.hit(Key::Home) {
            cam.pitch = 0.0;
        }
        if input.hit(Key::R) {
            *cam = self.start;
        }
    }

    fn switches(&mut self, input: &InputFrame, shift: bool) {
        let modes = Mode::ALL;
        let i = modes.iter().position(|&m| m == self.mode()).unwrap_or(0);
        if input.hit(Key::M) {
            let n = modes.len();
            self.options.mode = Some(modes[if shift { (i + n - 1) % n } else { (i + 1) % n }]);
        }
        for k in &input.pressed {
            if let Key::Digit(d @ 1..=9) = *k {
                if let Some(&m) = modes.get(d as usize - 1) {
                    self.options.mode = Some(m);
                }
            }
        }
        if input.hit(Key::O) {
            self.options.morph = !self.options.morph;
        }
        if input.hit(Key::U) {
            self.hud = !self.hud;
        }
        if input.hit(Key::F) {
            self.adaptive = !self.adaptive;
        }
        if input.hit(Key::H) || input.hit(Key::F1) {
            self.help = !self.help;
        }
        let n = self.lights.len();
        if input.hit(Key::Tab) && n > 0 {
            self.selected = if shift { (self.selected + n - 1) % n } else { (self.selected + 1) % n };
        }
    }

    fn edit_light(&mut self, input: &InputFrame, dt: f64, shift: bool) {
        let orbiting = input.held(Key::J) || input.held(Key::L);
        if orbiting && !self.orbiting {
            self.centre = self.orbit_centre();
        }
        self.orbiting = orbiting;
        let centre = self.centre;
        let Some(light) = self.lights.get_mut(self.selected) else { return };
        let fast = if shift { RUN_FACTOR } else { 1.0 };
        let axis = |plus: Key, minus: Key| input.held(plus) as i32 as f64 - input.held(minus) as i32 as f64;
        let orbit = axis(Key::J, Key::L);
        if orbit != 0.0 {
            light.position = orbit_about(light.position, centre, orbit * ORBIT_SPEED * fast * dt);
        }
        let raise = axis(Key::I, Key::K);
        if raise != 0.0 {
            light.position.y = (light.position.y + raise * RAISE_SPEED * fast * dt).clamp(MIN_LIGHT_HEIGHT, 1e4);
        }
        let dim = axis(Key::Equal, Key::Minus);
        if dim != 0.0 {
            let f = DIM_RATE.powf(dim * fast * dt) as f32;
            light.intensity = (light.intensity * f).clamp(1e-3, 1e3);
        }
    }
}

/// `p` turned by `angle` (anticlockwise seen from above, i.e. about +y) around the vertical
/// axis through `centre`: its height and distance to the axis are kept.
pub fn orbit_about(p: DVec3, centre: DVec2, angle: f64) -> DVec3 {
    let (s, c) = angle.sin_cos();
    let (dx, dz) = (p.x - centre.x, p.z - centre.y);
    DVec3::new(centre.x + dx * c + dz * s, p.y, centre.y - dx * s + dz * c)
}

/// `a` wrapped into [−π, π).
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if !a.is_finite() {
        return 0.0;
    }
    (a + PI).rem_euclid(TAU) - PI
}

/// The sprites' support circles on the ground, found through a uniform grid (cells of about
/// four typical radii, stored densely: a counting sort of the circles by cell).
#[derive(Clone, Debug, Default)]
pub struct Colliders {
    cell: f64,
    origin: DVec2,
    nx: usize,
    nz: usize,
    /// `circles[starts[i]..starts[i + 1]]` lie in cell `i = iz·nx + ix`.
    starts: Vec<u32>,
    circles: Vec<Circle>,
    /// Circles larger than a cell, checked one by one.
    large: Vec<Circle>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Circle {
    centre: DVec2,
    radius: f64,
}

impl Colliders {
    /// The support circles of `scene`'s sprites (radius `asset.radius·scale + margin`).
    pub fn new(scene: &Scene, margin: f64) -> Colliders {
        let circles: Vec<Circle> = scene
            .sprites
            .iter()
            .map(|s| Circle { centre: s.position, radius: scene.assets[s.asset].radius as f64 * s.scale + margin })
            .filter(|c| c.radius.is_finite() && c.radius > 0.0 && c.centre.is_finite())
            .collect();
        Colliders::from_circles(circles)
    }

    fn from_circles(circles: Vec<Circle>) -> Colliders {
        let mut radii: Vec<f64> = circles.iter().map(|c| c.radius).collect();
        radii.sort_by(f64::total_cmp);
        let typical = radii.get(radii.len() / 2).copied().unwrap_or(1.0);
        let mut cell = (4.0 * typical).max(1.0);
        let (large, small): (Vec<Circle>, Vec<Circle>) = circles.into_iter().partition(|c| c.radius > cell);
        if small.is_empty() {
            return Colliders { cell, large, ..Colliders::default() };
        }
        let lo = small.iter().fold(DVec2::splat(f64::INFINITY), |m, c| m.min(c.centre));
        let hi = small.iter().fold(DVec2::splat(f64::NEG_INFINITY), |m, c| m.max(c.centre));
        // Coarser cells until the grid has at most a few cells per circle (sparse scenes,
        // sprites far apart): still correct, only more circles per cell.
        let most = 4.0 * small.len() as f64 + 1024.0;
        let dims = |cell: f64| (((hi - lo) / cell).floor() + 1.0).max(DVec2::ONE);
        while dims(cell).x * dims(cell).y > most {
            cell *= 2.0;
        }
        let d = dims(cell);
        let mut out = Colliders { cell, origin: lo, nx: d.x as usize, nz: d.y as usize, large, ..Colliders::default() };
        let index: Vec<usize> = small.iter().map(|c| out.cell_index(c.centre)).collect();
        let mut starts = vec![0u32; out.nx * out.nz + 1];
        for &i in &index {
            starts[i + 1] += 1;
        }
        for i in 1..starts.len() {
            starts[i] += starts[i - 1];
        }
        let mut fill = starts.clone();
        let mut placed = vec![Circle { centre: DVec2::ZERO, radius: 0.0 }; small.len()];
        for (c, &i) in small.iter().zip(&index) {
            placed[fill[i] as usize] = *c;
            fill[i] += 1;
        }
        out.starts = starts;
        out.circles = placed;
        out
    }

    /// Cell coordinates of `p` (may lie outside the grid).
    fn cell_of(&self, p: DVec2) -> (i64, i64) {
        let q = ((p - self.origin) / self.cell).floor();
        (q.x as i64, q.y as i64)
    }

    /// Index of the cell of a circle centre (always inside the grid).
    fn cell_index(&self, p: DVec2) -> usize {
        let (x, z) = self.cell_of(p);
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        clamp(z, self.nz) * self.nx + clamp(x, self.nx)
    }

    /// The circles that may contain `p`.
    fn near(&self, p: DVec2) -> impl Iterator<Item = &Circle> {
        let (cx, cz) = self.cell_of(p);
        let (nx, nz) = (self.nx as i64, self.nz as i64);
        (-1..=1)
            .flat_map(move |dz| (-1..=1).map(move |dx| (cx.saturating_add(dx), cz.saturating_add(dz))))
            .filter(move |&(x, z)| (0..nx).contains(&x) && (0..nz).contains(&z))
            .flat_map(move |(x, z)| {
                let i = (z * nx + x) as usize;
                &self.circles[self.starts[i] as usize..self.starts[i + 1] as usize]
            })
            .chain(&self.large)
    }

    /// Whether `p` is strictly inside a circle.
    pub fn blocked(&self, p: DVec2) -> bool {
        self.near(p).any(|c| (p - c.centre).length_squared() < c.radius * c.radius)
    }

    /// Where a walker going from `from` to `to` ends up: `to` pushed out of every circle
    /// along the radial direction, so that it slides along them. A walker hemmed in between
    /// circles stays at `from`; one that starts inside a circle may walk out.
    pub fn resolve(&self, from: DVec2, to: DVec2) -> DVec2 {
        let mut p = to;
        for _ in 0..4 {
            let mut moved = false;
            for c in self.near(p) {
                let d = p - c.centre;
                let r2 = c.radius * c.radius;
                if d.length_squared() < r2 {
                    let dir = d.try_normalize().or_else(|| (from - c.centre).try_normalize()).unwrap_or(DVec2::X);
                    // A hair beyond the rim, so that the next test sees it outside.
                    p = c.centre + dir * c.radius * (1.0 + 1e-9);
                    moved = true;
                }
            }
            if !moved {
                return p;
            }
        }
        if self.blocked(p) && !self.blocked(from) {
            from
        } else {
            p
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Falloff;

    fn state_with(circles: &[(f64, f64, f64)], lights: Vec<Light>) -> WalkState {
        let mut s = WalkState::new(&Scene::empty(64, 48), RenderOptions::default());
        s.colliders = Colliders::from_circles(
            circles.iter().map(|&(x, z, r)| Circle { centre: DVec2::new(x, z), radius: r }).collect(),
        );
        s.lights = lights;
        s
    }

    fn held(keys: &[Key]) -> InputFrame {
        InputFrame { down: keys.to_vec(), ..InputFrame::default() }
    }

    fn pressed(keys: &[Key]) -> InputFrame {
        InputFrame { down: keys.to_vec(), pressed: keys.to_vec(), ..InputFrame::default() }
    }

    fn light(x: f64, y: f64, z: f64) -> Light {
        Light { position: DVec3::new(x, y, z), intensity: 1.0, color: glam::Vec3::ONE, falloff: Falloff::None }
    }

    #[test]
    fn walking_forward_moves_along_forward() {
        let mut s = state_with(&[], vec![]);
        s.camera.yaw = 0.7;
        let start = s.camera.position;
        assert!(s.apply(&held(&[Key::W]), 0.2));
        let moved = s.camera.position - start;
        assert!((moved - s.camera.forward() * WALK_SPEED * 0.2).length() < 1e-12, "{moved}");
        // Shift runs, S walks back, A/D step sideways; nothing held changes nothing.
        let p = s.camera.position;
        s.apply(&held(&[Key::S, Key::Shift]), 0.2);
        assert!((s.camera.position - (p - s.camera.forward() * WALK_SPEED * RUN_FACTOR * 0.2)).length() < 1e-12);
        let p = s.camera.position;
        s.apply(&held(&[Key::D]), 0.25);
        assert!((s.camera.position - (p + s.camera.right() * WALK_SPEED * 0.25)).length() < 1e-12);
        // A stall does not teleport: dt is capped at 0.25 s.
        let p = s.camera.position;
        s.apply(&held(&[Key::W]), 10.0);
        assert!(((s.camera.position - p).length() - WALK_SPEED * 0.25).abs() < 1e-12);
        assert!(!s.apply(&InputFrame::default(), 0.1));
    }

    #[test]
    fn turning_and_looking() {
        let mut s = state_with(&[], vec![]);
        s.apply(&held(&[Key::Left]), 0.25);
        assert!((s.camera.yaw - TURN_SPEED * 0.25).abs() < 1e-12, "left turns left: positive yaw");
        s.apply(&InputFrame { drag: DVec2::new(100.0, 0.0), ..InputFrame::default() }, 0.0);
        assert!((s.camera.yaw - (TURN_SPEED * 0.25 - 100.0 * DRAG_RAD_PER_PX)).abs() < 1e-12, "drag right turns right");
        s.apply(&InputFrame { drag: DVec2::new(0.0, -50.0), ..InputFrame::default() }, 0.0);
        assert!((s.camera.pitch - 50.0 * DRAG_RAD_PER_PX).abs() < 1e-12, "drag up looks up");
        for _ in 0..20 {
            s.apply(&held(&[Key::PageUp]), 0.25);
        }
        assert_eq!(s.camera.pitch, MAX_PITCH, "pitch is clamped");
        s.apply(&pressed(&[Key::Home]), 0.0);
        assert_eq!(s.camera.pitch, 0.0);
        for _ in 0..100 {
            s.apply(&held(&[Key::Right]), 0.25);
        }
        assert!(s.camera.yaw.abs() <= std::f64::consts::PI, "yaw stays wrapped");
        s.apply(&pressed(&[Key::R]), 0.0);
        assert_eq!(s.camera, s.start);
    }

    #[test]
    fn collision_slides_along_the_support() {
        // A support of radius 1 at (0, -5); the camera at the origin looks along -z at it.
        let mut s = state_with(&[(0.0, -5.0, 1.0)], vec![]);
        s.camera.position = DVec2::new(0.3, 0.0);
        for _ in 0..100 {
            s.apply(&held(&[Key::W]), 0.05);
            let d = (s.camera.position - DVec2::new(0.0, -5.0)).length();
            assert!(d >= 1.0 - 1e-9, "inside the support: {d}");
        }
        // It did not stop at the front: it slid around the circle and went on past it.
        assert!(s.camera.position.y < -5.0, "{}", s.camera.position);
        assert!(s.camera.position.x > 0.9, "{}", s.camera.position);
    }

    #[test]
    fn collision_head_on_stops_at_the_rim_and_a_trap_holds() {
        let c = Colliders::from_circles(vec![Circle { centre: DVec2::new(0.0, -2.0), radius: 1.0 }]);
        let p = c.resolve(DVec2::new(0.0, -0.9), DVec2::new(0.0, -1.5));
        assert!((p - DVec2::new(0.0, -1.0)).length() < 1e-6, "{p}");
        // Exactly on the centre: pushed back towards where it came from.
        let p = c.resolve(DVec2::new(0.0, -0.5), DVec2::new(0.0, -2.0));
        assert!((p - DVec2::new(0.0, -1.0)).length() < 1e-6, "{p}");
        // Two overlapping circles: a point in their overlap gets out of both.
        let c = Colliders::from_circles(vec![
            Circle { centre: DVec2::new(-0.8, 0.0), radius: 1.0 },
            Circle { centre: DVec2::new(0.8, 0.0), radius: 1.0 },
        ]);
        let p = c.resolve(DVec2::new(0.0, 2.0), DVec2::new(0.0, 0.1));
        assert!(!c.blocked(p), "{p}");
    }

    #[test]
    fn colliders_find_circles_across_cells_and_large_ones() {
        let mut circles: Vec<Circle> = (0..100)
            .map(|i| Circle { centre: DVec2::new((i % 10) as f64 * 3.0, (i / 10) as f64 * 3.0), radius: 0.9 })
            .collect();
        circles.push(Circle { centre: DVec2::new(100.0, 100.0), radius: 50.0 });
        let c = Colliders::from_circles(circles.clone());
        assert_eq!(c.large.len(), 1);
        let mut rng = crate::scene::SplitMix64(3);
        for _ in 0..5000 {
            let p = DVec2::new(rng.unit() * 160.0 - 10.0, rng.unit() * 160.0 - 10.0);
            let truth = circles.iter().any(|k| (p - k.centre).length_squared() < k.radius * k.radius);
            assert_eq!(c.blocked(p), truth, "{p}");
        }
        // Sprites far apart: the grid coarsens instead of growing.
        let far = Colliders::from_circles(vec![
            Circle { centre: DVec2::ZERO, radius: 1.0 },
            Circle { centre: DVec2::splat(1e7), radius: 1.0 },
        ]);
        assert!(far.nx * far.nz <= 1032, "{} x {}", far.nx, far.nz);
        assert!(far.blocked(DVec2::new(0.5, 0.0)) && far.blocked(DVec2::splat(1e7 - 0.5)));
        assert!(!far.blocked(DVec2::splat(5e6)) && !far.blocked(DVec2::splat(-3.0)));
        assert!(!Colliders::default().blocked(DVec2::ZERO));
    }

    /// Cost of one collision step against many sprites, grid against a linear scan; run with
    /// `cargo test --release --lib collision_cost -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn collision_cost() {
        for n in [10_000usize, 2_000_000] {
            let mut rng = crate::scene::SplitMix64(9);
            let side = (n as f64).sqrt() * 4.0;
            let circles: Vec<Circle> = (0..n)
                .map(|_| Circle {
                    centre: DVec2::new(rng.unit() * side, rng.unit() * side),
                    radius: 0.5 + rng.unit() + COLLISION_MARGIN,
                })
                .collect();
            let t = std::time::Instant::now();
            let c = Colliders::from_circles(circles.clone());
            let build = t.elapsed().as_secs_f64() * 1e3;
            let pts: Vec<DVec2> = (0..10_000).map(|_| DVec2::new(rng.unit() * side, rng.unit() * side)).collect();
            let t = std::time::Instant::now();
            let mut acc = 0.0;
            for p in &pts {
                acc += c.resolve(*p - DVec2::X * 0.05, *p).x;
            }
            let grid_us = t.elapsed().as_secs_f64() * 1e6 / pts.len() as f64;
            let t = std::time::Instant::now();
            let reps = 20.min(pts.len());
            for p in &pts[..reps] {
                acc += circles.iter().filter(|k| (*p - k.centre).length_squared() < k.radius * k.radius).count() as f64;
            }
            let scan_us = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
            eprintln!(
                "{n} sprites: grid built in {build:.1} ms, resolve {grid_us:.2} us/step; linear scan {scan_us:.0} us/step ({acc:.0})"
            );
        }
    }

    #[test]
    fn mode_cycling_covers_every_mode_both_ways() {
        let mut s = state_with(&[], vec![]);
        let first = s.mode();
        let mut seen = vec![first];
        for _ in 1..Mode::ALL.len() {
            assert!(s.apply(&pressed(&[Key::M]), 0.0));
            seen.push(s.mode());
        }
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), Mode::ALL.len());
        s.apply(&pressed(&[Key::M]), 0.0);
        assert_eq!(s.mode(), first, "wraps around");
        s.apply(&pressed(&[Key::M, Key::Shift]), 0.0);
        s.apply(&pressed(&[Key::M]), 0.0);
        assert_eq!(s.mode(), first, "Shift+M goes back");
        s.apply(&pressed(&[Key::Digit(1)]), 0.0);
        assert_eq!(s.mode(), Mode::ALL[0]);
        s.apply(&pressed(&[Key::Digit(9)]), 0.0);
        assert_eq!(s.mode(), Mode::ALL.get(8).copied().unwrap_or(Mode::ALL[0]), "no mode 9: unchanged");
        let morph = s.options.morph;
        assert!(s.apply(&pressed(&[Key::O]), 0.0));
        assert_eq!(s.options.morph, !morph);
        assert!(s.apply(&pressed(&[Key::U]), 0.0) && !s.hud);
        assert!(s.apply(&pressed(&[Key::H]), 0.0) && s.help);
        assert!(s.apply(&pressed(&[Key::F]), 0.0) && !s.adaptive);
        assert!(s.view() == s.clone().view(), "overlays are not part of the view");
    }

    #[test]
    fn light_orbit_keeps_radius_and_height() {
        let mut s = state_with(&[], vec![light(4.0, 3.0, 2.0), light(-1.0, 5.0, 0.0)]);
        s.sprites = vec![
            (DVec2::new(1.2, -8.0), 0.5),
            (DVec2::new(1.0, -1.0), 0.5),
            (DVec2::new(1.0, -5.0), 0.5),
            (DVec2::new(5.0, 5.0), 0.5),
            (DVec2::new(-20.0, 0.0), 0.5),
        ]
        .into();
        s.scene_centre = DVec2::new(-4.0, -4.0);
        // The camera at (1, 3) looks along -z, right at the sprite at (1, -1): the nearest on
        // the view axis.
        s.camera.position = DVec2::new(1.0, 3.0);
        s.camera.yaw = 0.0;
        assert_eq!(s.orbit_centre(), DVec2::new(1.0, -1.0));
        // Looking 11° past it: no support on the axis, the sprite nearest the axis.
        s.camera.yaw = 0.2;
        assert_eq!(s.orbit_centre(), DVec2::new(1.0, -1.0));
        s.camera.yaw = 0.0;
        let r0 = (DVec2::new(4.0, 2.0) - DVec2::new(1.0, -1.0)).length();
        for _ in 0..37 {
            assert!(s.apply(&held(&[Key::J]), 0.1));
            assert_eq!(s.centre, DVec2::new(1.0, -1.0));
            let p = s.lights[0].position;
            assert!(((DVec2::new(p.x, p.z) - s.centre).length() - r0).abs() < 1e-9);
            assert_eq!(p.y, 3.0);
        }
        // J turns anticlockwise seen from above (+y): from +x towards -z.
        let p = orbit_about(DVec3::new(1.0, 0.0, 0.0), DVec2::ZERO, 0.1);
        assert!(p.z < 0.0 && p.x > 0.0);
        for _ in 0..40 {
            s.apply(&held(&[Key::K]), 0.25);
        }
        assert_eq!(s.lights[0].position.y, MIN_LIGHT_HEIGHT);
        s.apply(&held(&[Key::I]), 0.25);
        assert!((s.lights[0].position.y - (MIN_LIGHT_HEIGHT + RAISE_SPEED * 0.25)).abs() < 1e-12);
        s.apply(&held(&[Key::Equal]), 0.25);
        assert!(s.lights[0].intensity > 1.0);
        // Tab selects the next light; the first stays as it was left.
        let first = s.lights[0];
        s.apply(&pressed(&[Key::Tab]), 0.0);
        assert_eq!(s.selected, 1);
        s.apply(&held(&[Key::L]), 0.2);
        assert_eq!(s.lights[0], first);
        assert_ne!(s.lights[1].position, DVec3::new(-1.0, 5.0, 0.0));
        s.apply(&pressed(&[Key::Tab]), 0.0);
        assert_eq!(s.selected, 0, "wraps");
        s.apply(&pressed(&[Key::Tab, Key::Shift]), 0.0);
        assert_eq!(s.selected, 1);
        // Looking at nothing: the orbit goes around the scene's centre.
        s.camera.yaw = std::f64::consts::PI;
        assert_eq!(s.orbit_centre(), DVec2::new(-4.0, -4.0));
        s.apply(&InputFrame::default(), 0.1);
        s.apply(&held(&[Key::L]), 0.1);
        assert_eq!(s.centre, DVec2::new(-4.0, -4.0));
    }

    #[test]
    fn no_lights_no_panic_and_requests() {
        let mut s = state_with(&[], vec![]);
        s.apply(&pressed(&[Key::Tab, Key::J, Key::I, Key::Minus]), 1.0);
        assert!(s.lights.is_empty());
        s.apply(&pressed(&[Key::P]), 0.0);
        assert_eq!(s.take_requests(), Requests { screenshot: true, quit: false });
        assert_eq!(s.take_requests(), Requests::default());
        s.apply(&pressed(&[Key::Escape]), f64::NAN);
        assert!(s.take_requests().quit);
    }

    #[test]
    fn key_names_round_trip_and_help_is_in_cli_help() {
        for k in Key::ALL {
            assert_eq!(Key::from_name(k.name()), Some(k));
            assert_eq!(Key::from_name(&k.name().to_lowercase()), Some(k));
        }
        assert_eq!(Key::from_name("Escape"), Some(Key::Escape));
        assert_eq!(Key::from_name("nope"), None);
        for (keys, _) in HELP {
            let first = keys.split([' ', '/']).next().unwrap();
            assert!(crate::cli::KEYS_HELP.contains(first), "KEYS_HELP lacks {first}");
        }
    }
}
