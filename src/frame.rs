//! The frame: runs the stages in order and owns what persists between frames.
//!
//! scene + camera → cull (`cull`) → in depth-ordered batches: hidden sprites skipped and view
//! selection and morph (`morph`) for the rest, their solid runs recorded (`occlusion`) →
//! shading set-up (`shade`, maps cached per sprite) → strip by strip: sprites composited front
//! to back (`raster`), background under them (`background`), packed into the strip's own
//! columns of the tiny-skia pixmap (its strips cut at the pixmap's 64-byte lines, so that no
//! two tasks write to one line). Strips are owned by one task each and sprites
//! are ordered by (depth, id), so any thread count gives the same bytes; no float is reduced
//! across threads.

use crate::asset::View;
use crate::background::Background;
use crate::budget;
use crate::camera::{Camera, Projection};
use crate::color::pixel_to_u8;
use crate::cull::Billboard;
use crate::morph::MorphParams;
use crate::occlusion::Coverage;
use crate::raster::{ColumnDrawer, DrawSprite};
use crate::scene::{Falloff, Scene, SpriteInstance};
use crate::shade::{Facing, Mode, ShadeLight, Shader, ShaderInputs, SpriteShader, SupportMaps};
use glam::Vec3;
use rayon::prelude::*;
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;
use tiny_skia::Pixmap;

/// Screen columns per strip: the unit of parallel work.
pub const STRIP: usize = 16;

/// Switches for each skip and feature, so that their effect can be measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Overrides the scene's shading mode.
    pub mode: Option<Mode>,
    /// Morph between reference views (else the nearest view).
    pub morph: bool,
    /// Frustum culling of sprites.
    pub cull: bool,
    /// Shade from the mip level near the sprite's screen size (else level 0).
    pub mips: bool,
    /// Stop shading a pixel once it is opaque (front-to-back early out).
    pub occlusion: bool,
    /// With `occlusion`: skip, before morphing or setting it up, a sprite every pixel of which
    /// nearer sprites will make opaque. Changes no byte.
    pub hidden: bool,
    /// The hidden skip tests only sprites whose fresh morph has at least this many texels
    /// (`DEFAULT_HIDDEN_MIN_TEXELS`).
    pub hidden_min_texels: usize,
    /// Keep morphed views between frames (keyed by asset, mode, quantised yaw and level), so
    /// that a walk re-morphs only the sprites whose viewing yaw moved. Changes no byte: the
    /// yaw is quantised whether or not the cache is on. The timedemo keeps it on, as the
    /// window does (`--no-morph-cache` to morph every frame anew).
    pub morph_cache: bool,
    /// The most bytes of morphs the cache keeps past a frame: beyond them it forgets the
    /// longest-unused ones first, though never one the frame just used. Changes no byte.
    pub morph_cache_bytes: usize,
    /// The most texels of fresh morphs a frame makes (`budget`): the others are deferred to
    /// later frames, and their sprites shown meanwhile from the nearest kept morph or
    /// reference view. `None` (the default, and always for a single frame): every morph the
    /// frame needs; so too without `morph_cache`, which would forget the morphs the budget
    /// made. Changes the frames while morphs are deferred, so that a frame depends on the
    /// frames before it.
    pub morph_budget: Option<usize>,
    /// Keep each sprite's support maps between frames and re-evaluate a light's map only when
    /// that light or the support changed (else every map is rebuilt every frame). Changes no
    /// byte.
    pub map_cache: bool,
    /// Walk only each view column's span of covered texels (else every row of the column,
    /// transparent ones tested and dropped one by one).
    pub spans: bool,
    /// Skip a light for a column (cylinder) or a chunk of texels (normal map) where it
    /// provably adds nothing. Changes no byte.
    pub light_cull: bool,
    /// Do a column's set-up (rim index, Nc, the rim light vectors, the light cull) once and
    /// shade its pixels as one vectorised run (else the set-up again for every pixel, and each
    /// pixel shaded alone). Changes no byte.
    pub hoist: bool,
    /// Take the nearest reference view for sprites under `MIN_MORPH_SCREEN_HEIGHT` pixels and
    /// for yaws within `NEAREST_EPSILON` of a reference view (else morph them too).
    pub morph_skips: bool,
    /// Run the strips' pass and the shaders' runs in clones compiled for AVX2 where the CPU
    /// has it (else the portable x86-64-v2 build). Changes no byte.
    pub avx2: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            mode: None,
            morph: true,
            cull: true,
            mips: true,
            occlusion: true,
            hidden: true,
            hidden_min_texels: DEFAULT_HIDDEN_MIN_TEXELS,
            morph_cache: true,
            morph_cache_bytes: DEFAULT_MORPH_CACHE_BYTES,
            morph_budget: None,
            map_cache: true,
            spans: true,
            light_cull: true,
            hoist: true,
            morph_skips: true,
            avx2: true,
        }
    }
}

impl RenderOptions {
    /// The morph's parameters under these options (`morph_skips` off: morph tiny sprites and
    /// yaws near a reference view too; a yaw exactly on one still takes it, the morph's
    /// identity).
    pub fn morph_params(&self) -> crate::morph::MorphParams {
        let p = crate::morph::MorphParams::default();
        if self.morph_skips {
            p
        } else {
            crate::morph::MorphParams { epsilon: 0.0, min_screen_height: 0.0, ..p }
        }
    }
}

/// Where the last frame's time went, nanoseconds. The set-up stages are wall time; the strip
/// stages are summed over the strips (CPU time over all threads: integers, so the sum is
/// exact in any order). Timing only: no pixel depends on it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Cull and set-up of every sprite, and the sort (wall).
    pub setup: u64,
    /// The depth-ordered batches: hidden test, view selection and morphs, occlusion record (wall).
    pub views: u64,
    /// The strip pass as a whole (wall).
    pub strips: u64,
    /// Clearing the strips' buffers, drawing their sprites, the background, and the packing
    /// into the pixmap's bytes (CPU, summed over strips).
    pub clear: u64,
    pub sprites: u64,
    pub background: u64,
    pub pack: u64,
    /// The strips' threads waiting: the threads × the wall time of the strips' queue, less the
    /// strips' CPU time (each thread's start and end not in step).
    pub idle: u64,
}

/// Counts of the last frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    pub sprites: usize,
    pub drawn: usize,
    pub culled: usize,
    /// Sprites in the view that nearer ones hid entirely: not morphed, set up or drawn.
    pub hidden: usize,
    /// Light maps (one light, one support, one resolution) built for the first time this frame
    /// (a sprite seen for the first time, or at a mip level it was not drawn at before).
    pub maps_built: usize,
    /// Light maps re-evaluated this frame because their light or their support changed.
    pub maps_rebuilt: usize,
    /// Bytes of morphs the cache keeps after this frame, and the most it kept after any
    /// frame of this renderer.
    pub morph_cache_bytes: usize,
    pub morph_cache_peak_bytes: usize,
    /// Texels of the morphs made this frame (`RenderOptions::morph_budget` bounds them), and
    /// sprites shown from a stand-in because the budget deferred their morph.
    pub morph_texels: usize,
    pub stand_ins: usize,
    /// Where the frame's time went.
    pub times: StageTimes,
}

/// What a sprite keeps between frames: its support maps, per mip level and kind.
#[derive(Default)]
struct SpriteState {
    /// Index `2·level + literal`.
    maps: Vec<Option<SupportMaps>>,
    /// Per slot of `maps`: the lights' version and the sprite's position the maps were last
    /// brought up to date for. While both hold, the maps need no look at the lights at all.
    stamps: Vec<Option<LightStamp>>,
    /// Light maps of this sprite re-evaluated since the renderer was made.
    rebuilt: u64,
}

/// What a sprite's support maps depend on besides the support: the scene's lights (by the
/// renderer's count of their changes) and the sprite's position.
type LightStamp = (u64, glam::DVec2);

/// Sprites in a frame's first depth-ordered batch; each later batch is twice as large, so
/// that the nearest sprites, which hide the most, are drawn before the others are looked at,
/// in few rounds.
const FIRST_BATCH: usize = 32;

/// Frames a cached morph survives unused.
const MORPH_CACHE_FRAMES: u64 = 90;

/// The morph cache's default bound (`RenderOptions::morph_cache_bytes`): 1 GiB. Unbounded,
/// the 120-frame sway timedemos at 1280×720 keep at most about 150 MiB of morphs in the
/// albedo-only scenes (bench-1000, stress: 4 bytes a texel) and 421 MiB in forest, whose hull
/// mode keeps every layer but the f32 albedo (21 bytes a texel; 720 MiB when it kept all 36);
/// bounding forest to 512 MiB then made its median frame 1.36× slower, to 256 MiB 2.5×
/// (docs/performance-history.md: "Morph memory").
pub const DEFAULT_MORPH_CACHE_BYTES: usize = 1 << 30;

/// Steps of the viewing yaw per radian for a view `width` texels wide: a step of 2/width
/// radians, so that the quantised yaw is at most 1/width off, which moves a point on the
/// support's rim (width/2 texels from the axis) by at most half a texel of the level — and
/// by at most half a pixel on screen, since a level is never shown magnified. Coarse levels
/// get coarse steps, so that the many small sprites of a frame share their morphs.
fn yaw_steps_per_radian(width: usize) -> f64 {
    (width.max(2) as f64 / 2.0).ceil()
}

/// What fixes a morphed view: the asset, the mode (derived layers), the quantised yaw, the
/// level. Sprites too small to morph have no key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(crate) struct MorphKey {
    pub(crate) asset: usize,
    pub(crate) mode: Mode,
    /// The yaw in steps of 1/`steps` of the reference spacing.
    pub(crate) yaw_step: i64,
    pub(crate) steps: i64,
    pub(crate) level: usize,
}

impl MorphKey {
    fn phi(&self, views: usize) -> f64 {
        self.yaw_step as f64 * std::f64::consts::TAU / (views as f64 * self.steps as f64)
    }
}

fn morph_key(scene: &Scene, v: &Visible, opts: &RenderOptions) -> Option<MorphKey> {
    if !opts.morph || !(v.screen_height >= opts.morph_params().min_screen_height) {
        return None;
    }
    let s = &scene.sprites[v.id];
    let asset = &scene.assets[s.asset];
    let views = asset.view_count();
    let width = crate::morph::level_of(asset, 0, v.level).width;
    // Whole steps per reference spacing, so that reference yaws stay on the grid.
    let steps = (std::f64::consts::TAU / views as f64 * yaw_steps_per_radian(width)).ceil().max(1.0) as i64;
    let k = views as i64 * steps;
    let step = (v.phi.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * k as f64).round() as i64;
    Some(MorphKey { asset: s.asset, mode: v.mode, yaw_step: step.rem_euclid(k), steps, level: v.level })
}

/// A fresh morph of fewer texels than this is made rather than tested for being hidden. The
/// test needs the occlusion record built up to the sprite's batch in every frame the sprite
/// stays fresh, and a hidden sprite stays fresh (its morph is not made); most tested sprites
/// are visible, and pay for the record for nothing. Only a morph far dearer than the record
/// (about 0.5 ms a frame on two threads) is worth testing: 65,536 texels take about 2 ms to
/// morph. On the sway timedemo (2 threads, `benches/timedemo.sh`) the views stage took 1.0 ms
/// a frame testing every fresh morph, 0.6 ms from 16,384 texels and 0.1 ms from 65,536
/// (bench-1000; 0.1 ms without the skip), and 1.6, 0.2 and 0.3 ms (forest; 0.2 ms without).
/// Frames that morph everything anew lose the skip of the small hidden ones: on stress with
/// `--no-morph-cache` the skip's gain fell from 1.09× to 1.02×.
pub const DEFAULT_HIDDEN_MIN_TEXELS: usize = 1 << 16;

/// Texels of the view a morph key makes.
fn morph_texels(scene: &Scene, k: &MorphKey) -> usize {
    let v = crate::morph::level_of(&scene.assets[k.asset], 0, k.level);
    v.width * v.height
}

/// A sprite's view for this frame: a reference view, or a morph shared with the cache.
enum Chosen<'s> {
    Ref(&'s View),
    Shared(Arc<View>),
}

impl Chosen<'_> {
    fn view(&self) -> &View {
        match self {
            Chosen::Ref(v) => v,
            Chosen::Shared(v) => v,
        }
    }
}

/// A renderer for one scene: per-sprite caches and reusable buffers.
pub struct Renderer {
    /// Morphed views by key, with the frame they were last used in.
    morphs: HashMap<MorphKey, (Option<Arc<View>>, u64)>,
    frame_no: u64,
    /// This frame's morphed texels and stand-ins so far (`RenderOptions::morph_budget`).
    morph_texels: usize,
    stand_ins: usize,
    states: Vec<SpriteState>,
    /// The scene's lights as of the last frame, how often they have changed, and their
    /// colours (the same for every sprite).
    lights_seen: Vec<crate::scene::Light>,
    lights_version: u64,
    colors: Vec<Vec3>,
    /// What each strip keeps between frames.
    strips: StripsKept,
    pub options: RenderOptions,
    pub stats: FrameStats,
}

/// A sprite that survived culling, with its set-up for this frame.
struct Visible {
    id: usize,
    billboard: Billboard,
    level: usize,
    /// Height on screen, pixels.
    screen_height: f64,
    /// Viewing yaw in the object frame.
    phi: f64,
    mode: Mode,
    /// Lights relative to the sprite, for the modes that shade with them and for a map
    /// update; empty for a map mode whose maps were up to date.
    lights: Vec<ShadeLight>,
    built: usize,
    rebuilt: usize,
    /// The key of its morph, if it is morphed (computed once, at set-up).
    key: Option<MorphKey>,
}

impl Renderer {
    /// A renderer for `scene` with default options.
    pub fn new(scene: &Scene) -> Renderer {
        Renderer {
            morphs: HashMap::new(),
            frame_no: 0,
            morph_texels: 0,
            stand_ins: 0,
            states: (0..scene.sprites.len()).map(|_| SpriteState::default()).collect(),
            lights_seen: Vec::new(),
            lights_version: 0,
            colors: Vec::new(),
            strips: StripsKept::default(),
            options: RenderOptions::default(),
            stats: FrameStats::default(),
        }
    }

    /// Light maps of sprite `id` re-evaluated (their light or support changed) so far.
    pub fn sprite_maps_rebuilt(&self, id: usize) -> u64 {
        self.states.get(id).map_or(0, |s| s.rebuilt)
    }

    /// Renders a `width`×`height` frame.
    pub fn render(&mut self, scene: &Scene, camera: &Camera, width: u32, height: u32) -> Pixmap {
        let mut pm = Pixmap::new(width.max(1), height.max(1)).expect("a non-zero frame size");
        self.render_into(scene, camera, &mut pm);
        pm
    }

    /// Renders into `out`, whose size is the frame size.
    ///
    /// Two passes. First the sprites, in depth-ordered batches (the nearest first, each batch
    /// twice the last): a batch's sprites that nearer ones already hide (by the occlusion
    /// record) are dropped, the others' views are chosen or morphed in parallel, and their
    /// solid runs go into the record. Then the frame, strip by strip, each strip owned by one
    /// task with a buffer of its own: its sprites front to back, the background under them,
    /// and the packing into its columns of the pixmap — all while the strip is in the cache.
    pub fn render_into(&mut self, scene: &Scene, camera: &Camera, out: &mut Pixmap) {
        let proj = camera.projection(out.width(), out.height());
        let (w, h) = (proj.width as usize, proj.height as usize);
        let occlusion = self.options.occlusion;
        let skip_hidden = occlusion && self.options.hidden;
        let mut cov = Coverage::new(w, h);
        let t0 = Instant::now();
        let all = self.begin_frame(scene, &proj);
        let visible = front_to_back(&all);
        let t1 = Instant::now();
        // Only a sprite that needs a fresh, large morph costs enough to be worth testing (one
        // with a reference view or a kept morph costs little to draw: its hidden pixels are
        // skipped one by one; a small morph costs less than the record, see
        // `RenderOptions::hidden_min_texels`); the record is kept only while such sprites
        // remain.
        let min_texels = self.options.hidden_min_texels;
        let fresh: Vec<bool> = visible
            .iter()
            .map(|v| {
                v.key.is_some_and(|k| {
                    skip_hidden && morph_texels(scene, &k) >= min_texels && !self.morphs.contains_key(&k)
                })
            })
            .collect();
        let last_fresh = fresh.iter().rposition(|&f| f);
        let (mut kept, mut chosen): (Vec<&Visible>, Vec<Chosen>) = (Vec::new(), Vec::new());
        let (mut start, mut size) = (0, FIRST_BATCH);
        while start < visible.len() {
            let end = (start + size).min(visible.len());
            let batch: Vec<&Visible> = (start..end)
                .filter(|&i| !(fresh[i] && cov.hides_billboard(&proj, &visible[i].billboard)))
                .map(|i| visible[i])
                .collect();
            let views = self.choose_views(scene, &batch);
            if last_fresh.is_some_and(|last| end <= last) {
                mark_batch(&mut cov, &proj, &batch, &views, self.options.spans);
            }
            kept.extend(batch);
            chosen.extend(views);
            (start, size) = (end, size * 2);
        }
        let hidden = visible.len() - kept.len();
        let t2 = Instant::now();
        // Taken out for the pass: the strips' shaders borrow the rest of `self`.
        let mut strips_kept = std::mem::take(&mut self.strips);
        let strips = self.draw_strips(scene, &proj, &kept, &chosen, out, &mut strips_kept);
        self.strips = strips_kept;
        let t3 = Instant::now();
        self.end_frame(scene, &all, hidden);
        let ns = |a: Instant, b: Instant| (b - a).as_nanos() as u64;
        self.stats.times = StageTimes { setup: ns(t0, t1), views: ns(t1, t2), strips: ns(t2, t3), ..strips };
    }

    /// The second pass of `render_into`: the frame strip by strip, each strip owned by one
    /// task, drawn in a buffer of the task's own and packed into its columns of `out` (the
    /// strips cut at `out`'s lines: `StripGrid`). Returns the strip stages' times, summed over
    /// the strips.
    fn draw_strips(
        &self,
        scene: &Scene,
        proj: &Projection,
        kept: &[&Visible],
        chosen: &[Chosen],
        out: &mut Pixmap,
        StripsKept { strip_ns, buckets, forced_shift }: &mut StripsKept,
    ) -> StageTimes {
        let (w, h) = (proj.width as usize, proj.height as usize);
        let grid = forced_shift.map_or_else(|| StripGrid::new(w, out.data()), |shift| StripGrid { w, shift });
        let opts = self.options;
        let views = prepare_views(scene, kept, chosen);
        let (draws, shaders) = self.plan(scene, kept, &views);
        strip_buckets(&draws, &grid, buckets);
        let bg = Background::new(proj, scene.panorama.as_deref(), scene.ground.as_deref(), scene.ground_color);
        let pass = StripPass { proj, draws: &draws, shaders: &shaders, bg: &bg };
        let avx2 = opts.avx2 && crate::simd::avx2_available();
        let n = buckets.len();
        strip_ns.resize(n, 0);
        // The strips the costliest first, by their time in the last frame (ties by index),
        // so that the last strips the tasks take are cheap ones and the tasks end together.
        // Which task draws a strip changes none of its bytes.
        let frame = FrameRows::new(out.data_mut(), w, h);
        let mut jobs: Vec<(usize, StripColumns, Vec<usize>)> = (0..n)
            .zip(buckets.iter_mut())
            .map(|(s, b)| {
                let (x0, x1) = grid.range(s);
                // Safety: the grid's strips are disjoint (`StripGrid::range`) and each is made
                // once here, then owned by its one job.
                (s, unsafe { frame.columns(x0, x1 - x0) }, std::mem::take(b))
            })
            .collect();
        jobs.sort_by_key(|&(s, ..)| (std::cmp::Reverse(strip_ns[s]), s));
        // A buffer and drawers for each thread, reused by its strips (the drawers' scratch,
        // zeroed when made, cost 1.5% of bench-1000's instructions made per strip).
        let queue = Instant::now();
        let times: Vec<[u64; 4]> = run_in_order(
            jobs.iter_mut().collect(),
            || (StripBuffer::default(), Drawers::new(&opts)),
            |(buf, drawers), (_, out, order)| pass.run(avx2, order, (buf, drawers), out),
        );
        let queue = queue.elapsed().as_nanos() as u64 * rayon::current_num_threads().min(n) as u64;
        for ((s, _, order), t) in jobs.into_iter().zip(&times) {
            (strip_ns[s], buckets[s]) = (t.iter().sum(), order);
        }
        let idle = queue.saturating_sub(strip_ns.iter().sum());
        let sum = |k: usize| times.iter().map(|t| t[k]).sum();
        StageTimes { clear: sum(0), sprites: sum(1), background: sum(2), pack: sum(3), idle, ..StageTimes::default() }
    }

    /// The reference compositor: the same sprites, shaded and resampled by the same code, but
    /// each drawn back to front onto the background by tiny-skia's `draw_pixmap` (premultiplied
    /// SourceOver) after being quantised to its own pixmap. The fast path must agree with this
    /// within one 8-bit step (tested).
    pub fn render_reference(&mut self, scene: &Scene, camera: &Camera, width: u32, height: u32) -> Pixmap {
        let proj = camera.projection(width, height);
        let bg = Background::new(&proj, scene.panorama.as_deref(), scene.ground.as_deref(), scene.ground_color);
        let mut out = Pixmap::new(proj.width, proj.height).expect("a non-zero frame size");
        let h = proj.height as usize;
        let mut strip = StripBuffer::default();
        for s in 0..(proj.width as usize).div_ceil(STRIP) {
            strip.reset(STRIP.min(proj.width as usize - s * STRIP), h);
            bg.fill_strip((s * STRIP) as u32, h, &mut strip.pixels, (&strip.opaque, h.div_ceil(64)), &strip.drawn);
            blit_rows(&mut out, &strip.pixels, strip.width, s * STRIP);
        }
        // Every pixel composited (no front-to-back early out), under the frame's other options.
        let options = RenderOptions { occlusion: false, ..self.options };
        self.with_plan(scene, &proj, |draws, shaders| {
            for i in (0..draws.len()).rev() {
                let (x0, x1) = draws[i].billboard.cols;
                let mut layer = StripBuffer::default();
                layer.reset((x1 - x0) as usize, h);
                draw_strip(&proj, draws, shaders, &[i], x0, (&mut layer, &mut Drawers::new(&options)));
                let Some(mut pm) = Pixmap::new(x1 - x0, proj.height) else { continue };
                blit_rows(&mut pm, &layer.pixels, layer.width, 0);
                let paint = tiny_skia::PixmapPaint { quality: tiny_skia::FilterQuality::Nearest, ..Default::default() };
                out.draw_pixmap(x0 as i32, 0, pm.as_ref(), &paint, tiny_skia::Transform::identity(), None);
            }
        });
        out
    }

    /// Culls and sets up every sprite for `proj`, then calls `draw` with the sprites front to
    /// back (depth, id) and their shaders, all in one batch; updates the frame's counts.
    fn with_plan<R>(
        &mut self,
        scene: &Scene,
        proj: &Projection,
        draw: impl FnOnce(&[DrawSprite], &[SpriteShader]) -> R,
    ) -> R {
        let all = self.begin_frame(scene, proj);
        let visible = front_to_back(&all);
        let result = self.draw_batch(scene, &visible, draw);
        self.end_frame(scene, &all, 0);
        result
    }

    /// Starts a frame: the sprites that survive culling, set up, in the scene's order
    /// (`front_to_back` sorts them).
    fn begin_frame(&mut self, scene: &Scene, proj: &Projection) -> Vec<Visible> {
        if self.states.len() != scene.sprites.len() {
            self.states.resize_with(scene.sprites.len(), SpriteState::default);
        }
        self.frame_no += 1;
        (self.morph_texels, self.stand_ins) = (0, 0);
        if self.lights_seen != scene.lights {
            self.lights_seen.clone_from(&scene.lights);
            self.lights_version += 1;
            self.colors = scene.lights.iter().map(|l| l.color).collect();
        }
        self.prepare(scene, proj)
    }

    /// Ends a frame: its counts, and the morph cache forgets what went unused for a while
    /// (everything when the cache is off).
    fn end_frame(&mut self, scene: &Scene, visible: &[Visible], hidden: usize) {
        self.stats.maps_built = visible.iter().map(|v| v.built).sum();
        self.stats.maps_rebuilt = visible.iter().map(|v| v.rebuilt).sum();
        self.stats.times = StageTimes::default();
        self.stats.drawn = visible.len() - hidden;
        self.stats.hidden = hidden;
        self.stats.sprites = scene.sprites.len();
        self.stats.culled = self.stats.sprites - visible.len();
        (self.stats.morph_texels, self.stats.stand_ins) = (self.morph_texels, self.stand_ins);
        let (now, keep) = (self.frame_no, if self.options.morph_cache { MORPH_CACHE_FRAMES } else { 0 });
        self.morphs.retain(|_, (_, used)| now - *used < keep);
        self.stats.morph_cache_bytes = self.bound_morph_cache();
        self.stats.morph_cache_peak_bytes = self.stats.morph_cache_peak_bytes.max(self.stats.morph_cache_bytes);
    }

    /// Forgets kept morphs, the longest-unused first (ties by key, so the same ones on every
    /// run), until they hold at most `morph_cache_bytes`; never one used this frame, which
    /// the next frame most likely shows again. Returns the bytes kept.
    fn bound_morph_cache(&mut self) -> usize {
        let bytes = |e: &(Option<Arc<View>>, u64)| e.0.as_deref().map_or(0, View::heap_bytes);
        let mut total: usize = self.morphs.values().map(bytes).sum();
        if total <= self.options.morph_cache_bytes {
            return total;
        }
        let now = self.frame_no;
        let mut old: Vec<(u64, MorphKey)> =
            self.morphs.iter().filter(|(_, e)| e.1 < now).map(|(k, e)| (e.1, *k)).collect();
        old.sort_unstable();
        for (_, k) in old {
            if total <= self.options.morph_cache_bytes {
                break;
            }
            total -= self.morphs.remove(&k).as_ref().map_or(0, bytes);
        }
        total
    }

    /// Chooses (or morphs) and sets up the views of `batch` in parallel, then calls `draw`
    /// with the batch's sprites and shaders.
    fn draw_batch<R>(
        &mut self,
        scene: &Scene,
        batch: &[&Visible],
        draw: impl FnOnce(&[DrawSprite], &[SpriteShader]) -> R,
    ) -> R {
        let chosen = self.choose_views(scene, batch);
        let views = prepare_views(scene, batch, &chosen);
        let (draws, shaders) = self.plan(scene, batch, &views);
        draw(&draws, &shaders)
    }

    /// What the compositor needs of each sprite: its billboard and view, and its shader.
    fn plan<'a>(
        &'a self,
        scene: &Scene,
        sprites: &[&'a Visible],
        views: &'a [Cow<View>],
    ) -> (Vec<DrawSprite<'a>>, Vec<SpriteShader<'a>>) {
        // Whether the shaders' runs take the AVX2 clone: once a frame, not once a sprite.
        let (cull_lights, avx2) = (self.options.light_cull, self.options.avx2 && crate::simd::avx2_available());
        // In parallel: about 0.2 µs a sprite, which one thread made a serial 0.2 ms of a
        // bench-1000 frame. In pieces of at least 256 sprites (`PAR_MIN`): split finer, the
        // pieces' hand-offs cost more than the work (bench-1000 on two threads: this step 225
        // µs of wall time split finely, 58 on one thread, 110 in pieces of 256).
        let shaders = sprites
            .par_iter()
            .with_min_len(PAR_MIN)
            .zip(views)
            .map(|(v, view)| shader_for(&self.states, &self.colors, scene, v, view, (cull_lights, avx2)))
            .collect();
        let draws = sprites.iter().zip(views).map(|(v, view)| DrawSprite { billboard: v.billboard, view }).collect();
        (draws, shaders)
    }

    /// The view of every visible sprite: reference views borrowed, morphs from the cache or
    /// computed (in parallel, each distinct key once). The viewing yaw is quantised (to 2/width
    /// radians of the level's width) before morphing, so a key fixes the result. A morph keeps
    /// normal and depth layers only for a mode that shades with them (the key has the mode).
    /// Under a morph budget, the morphs it defers are stood in for (`budget`).
    fn choose_views<'s>(&mut self, scene: &'s Scene, visible: &[&Visible]) -> Vec<Chosen<'s>> {
        let keys: Vec<Option<MorphKey>> = visible.iter().map(|v| v.key).collect();
        let mut missing: Vec<MorphKey> =
            keys.iter().flatten().filter(|k| !self.morphs.contains_key(k)).copied().collect();
        missing.sort_unstable();
        missing.dedup();
        let missing = self.within_budget(scene, visible, &keys, missing);
        self.make_morphs(scene, missing);
        // What stands in for a deferred morph: the kept morphs as they are after this batch's.
        let deferred = keys.iter().flatten().any(|k| !self.morphs.contains_key(k));
        let kept = if deferred { self.kept_yaws() } else { budget::KeptYaws::new() };
        let mut chosen = Vec::with_capacity(visible.len());
        for (v, key) in visible.iter().zip(&keys) {
            chosen.push(match key {
                Some(k) if !self.morphs.contains_key(k) => self.stand_in(scene, v, k, &kept),
                _ => self.kept_or_reference(scene, v, key.as_ref()),
            });
        }
        chosen
    }

    /// Makes the morphs of `keys` (in parallel, each once) and keeps them, `None` for a yaw
    /// that takes a reference view as it is; counts their texels into the frame's.
    fn make_morphs(&mut self, scene: &Scene, keys: Vec<MorphKey>) {
        let params = self.options.morph_params();
        let made: Vec<(MorphKey, Option<Arc<View>>)> = keys
            .into_par_iter()
            .map(|k| {
                let asset = scene.assets[k.asset].for_mode(k.mode);
                let phi = k.phi(asset.view_count());
                let params = MorphParams { layers: k.mode.shades_normals(), albedo: k.mode.preshades(), ..params };
                let view = crate::morph::select_with(asset, phi, k.level, f64::INFINITY, true, &params);
                (
                    k,
                    match view {
                        Cow::Owned(v) => Some(Arc::new(v)),
                        Cow::Borrowed(_) => None,
                    },
                )
            })
            .collect();
        for (k, v) in made {
            if v.is_some() {
                self.morph_texels = self.morph_texels.saturating_add(morph_texels(scene, &k));
            }
            self.morphs.insert(k, (v, self.frame_no));
        }
    }

    /// A sprite's view when its morph (if it has a key) is kept: the kept morph, or the
    /// reference view (or the morph made here) that `select_with` gives.
    fn kept_or_reference<'s>(&mut self, scene: &'s Scene, v: &Visible, key: Option<&MorphKey>) -> Chosen<'s> {
        if let Some((Some(view), used)) = key.and_then(|k| self.morphs.get_mut(k)) {
            *used = self.frame_no;
            return Chosen::Shared(view.clone());
        }
        let (opts, params) = (self.options, self.options.morph_params());
        let s = &scene.sprites[v.id];
        let asset = scene.assets[s.asset].for_mode(v.mode);
        let phi = key.map_or(v.phi, |k| k.phi(asset.view_count()));
        let params = MorphParams { layers: v.mode.shades_normals(), albedo: v.mode.preshades(), ..params };
        match crate::morph::select_with(asset, phi, v.level, v.screen_height, opts.morph, &params) {
            Cow::Borrowed(b) => Chosen::Ref(b),
            Cow::Owned(o) => Chosen::Shared(Arc::new(o)),
        }
    }

    /// The view that stands in for sprite `v`'s deferred morph `k`: the kept morph of the
    /// nearest yaw, or the nearest reference view (`budget::stand_in`).
    fn stand_in<'s>(&mut self, scene: &'s Scene, v: &Visible, k: &MorphKey, kept: &budget::KeptYaws) -> Chosen<'s> {
        self.stand_ins += 1;
        let asset = scene.assets[k.asset].for_mode(k.mode);
        let views = asset.view_count();
        if let (Some(yaw_step), _) = budget::stand_in(k, views, kept) {
            if let Some((Some(view), used)) = self.morphs.get_mut(&MorphKey { yaw_step, ..*k }) {
                *used = self.frame_no;
                return Chosen::Shared(view.clone());
            }
        }
        let nearest = crate::morph::Between::of(k.phi(views), views).nearest();
        Chosen::Ref(crate::morph::level_of(asset, nearest, v.level))
    }

    /// The kept morphs' yaws, for the stand-ins (`budget::kept_yaws`).
    fn kept_yaws(&self) -> budget::KeptYaws {
        budget::kept_yaws(self.morphs.iter().filter(|(_, e)| e.0.is_some()).map(|(k, _)| k))
    }

    /// The `missing` morphs to make in this batch: all of them without a budget, else those
    /// `budget::within_budget` picks by how far off their stand-ins would be on screen.
    fn within_budget(
        &mut self,
        scene: &Scene,
        visible: &[&Visible],
        keys: &[Option<MorphKey>],
        missing: Vec<MorphKey>,
    ) -> Vec<MorphKey> {
        // Without the cache a morph made under the budget would be forgotten at the frame's end,
        // and a still view would never become exact: no budget then.
        let Some(limit) = self.options.morph_budget.filter(|_| self.options.morph_cache) else {
            return missing;
        };
        if missing.is_empty() {
            return missing;
        }
        let (kept, params) = (self.kept_yaws(), self.options.morph_params());
        let mut tallest: HashMap<MorphKey, f64> = HashMap::new();
        for (v, k) in visible.iter().zip(keys) {
            if let Some(k) = k {
                let h = tallest.entry(*k).or_insert(0.0);
                *h = h.max(v.screen_height);
            }
        }
        let candidates = missing
            .into_iter()
            .map(|key| {
                let asset = scene.assets[key.asset].for_mode(key.mode);
                let views = asset.view_count();
                let free = matches!(
                    crate::morph::plan(asset, key.phi(views), key.level, f64::INFINITY, true, &params),
                    crate::morph::Plan::Nearest(_)
                );
                let (_, steps_off) = budget::stand_in(&key, views, &kept);
                let error = steps_off as f64 / key.steps as f64 * tallest.get(&key).copied().unwrap_or(0.0);
                budget::Candidate { key, texels: if free { 0 } else { morph_texels(scene, &key) }, error }
            })
            .collect();
        budget::within_budget(candidates, limit, self.morph_texels).0
    }

    /// Culls every sprite and sets up the survivors (in the scene's order: `front_to_back`).
    fn prepare(&mut self, scene: &Scene, proj: &Projection) -> Vec<Visible> {
        let (opts, version) = (self.options, self.lights_version);
        let visible: Vec<Visible> = scene
            .sprites
            .par_iter()
            .zip(self.states.par_iter_mut())
            .with_min_len(PAR_MIN)
            .enumerate()
            .filter_map(|(id, (s, st))| prepare_sprite(scene, proj, &opts, version, id, s, st))
            .collect();
        visible
    }
}

/// The visible sprites front to back, by (depth in `total_cmp`'s order, id): the keys are
/// unique (the id breaks ties), so the order is a stable sort's. References are sorted, not
/// the 264-byte entries: sorting those moved each about log₂ n times (forest: 152 → 117 µs
/// of the serial set-up with `sort_by_cached_key`, which still moved each once, half of the
/// set-up's instructions on the calling thread).
fn front_to_back(visible: &[Visible]) -> Vec<&Visible> {
    let mut order: Vec<&Visible> = visible.iter().collect();
    order.sort_unstable_by_key(|v| (total_order_key(v.billboard.depth), v.id));
    order
}

/// An integer whose order is `f64::total_cmp`'s (the same bit transform).
fn total_order_key(x: f64) -> i64 {
    let bits = x.to_bits() as i64;
    bits ^ (((bits >> 63) as u64) >> 1) as i64
}

/// The fewest sprites a task of the per-sprite steps (the cull, the shaders' set-up, and the
/// views' set-up where it runs in parallel) takes: their work a sprite is small (0.06–0.3 µs for a reference view), and split
/// finer their tasks' hand-offs cost more than it on two threads.
const PAR_MIN: usize = 256;

/// The views the sprites are shaded from, set up for their mode (most are the chosen view
/// itself, borrowed; in parallel where one is pre-shaded).
fn prepare_views<'a>(scene: &Scene, batch: &[&Visible], chosen: &'a [Chosen]) -> Vec<Cow<'a, View>> {
    let prepare = |(v, chosen): (&&Visible, &'a Chosen)| {
        // The asset whose layers the mode shades (derived ones for the image-only modes).
        let s = &scene.sprites[v.id];
        let asset = scene.assets[s.asset].for_mode(v.mode);
        let view = Cow::Borrowed(chosen.view());
        let pose = crate::derive::Pose { facing_yaw: v.billboard.yaw as f32, yaw: s.yaw as f32, scale: s.scale as f32 };
        crate::derive::prepare_view(asset, view, v.mode, &pose, &v.lights, scene.shading.ambient)
    };
    // Only the hull-shadow mode does work here (it shades the whole view); for every other
    // mode a sprite's step borrows its view, and handing the list to the pool cost more than
    // the step (bench-1000 on two threads: about 60 µs of wall time in parallel).
    if batch.iter().any(|v| v.mode.preshades()) {
        batch.par_iter().with_min_len(PAR_MIN).zip(chosen).map(prepare).collect()
    } else {
        batch.iter().zip(chosen).map(prepare).collect()
    }
}

/// Records in `cov` what the batch's sprites will make opaque, strip by strip in parallel
/// (each strip owns its columns of the record).
fn mark_batch(cov: &mut Coverage, proj: &Projection, batch: &[&Visible], views: &[Chosen], spans: bool) {
    let words = cov.words();
    cov.bits_mut().par_chunks_mut(STRIP * words).enumerate().for_each(|(s, bits)| {
        let cols = (s * STRIP) as u32..(s * STRIP) as u32 + (bits.len() / words) as u32;
        for (v, c) in batch.iter().zip(views) {
            crate::occlusion::mark(bits, words, proj, &v.billboard, c.view(), cols.clone(), spans);
        }
    });
}

/// Per strip of a `w`-column frame, into `buckets` (last frame's, refilled: their memory is
/// kept), the sprites (indices into `draws`, front to back) whose columns meet it.
fn strip_buckets(draws: &[DrawSprite], grid: &StripGrid, buckets: &mut Vec<Vec<usize>>) {
    let w = grid.w;
    buckets.resize_with(grid.count(), Vec::new);
    buckets.iter_mut().for_each(Vec::clear);
    for (i, d) in draws.iter().enumerate() {
        let (a, b) = d.billboard.cols;
        let b = (b as usize).min(w);
        if (a as usize) < b {
            for bucket in &mut buckets[grid.of(a as usize)..grid.of(b - 1) + 1] {
                bucket.push(i);
            }
        }
    }
}

fn shader_for<'a>(
    states: &'a [SpriteState],
    colors: &'a [Vec3],
    scene: &Scene,
    v: &'a Visible,
    view: &'a View,
    (cull_lights, avx2): (bool, bool),
) -> SpriteShader<'a> {
    let s = &scene.sprites[v.id];
    let maps = v.mode.support_maps().and_then(|lit| states[v.id].maps.get(2 * v.level + lit as usize)?.as_ref());
    SpriteShader::new(ShaderInputs {
        mode: v.mode,
        view,
        facing: Facing::from_yaw(v.billboard.yaw as f32),
        radius: v.billboard.radius as f32,
        height: v.billboard.height as f32,
        scale: s.scale as f32,
        yaw: s.yaw as f32,
        lights: &v.lights,
        colors,
        ambient: scene.shading.ambient,
        maps,
        cull_lights,
        avx2,
    })
}

/// Lights relative to a sprite's base centre (computed in f64, then narrowed: precise at any
/// distance from the origin).
pub fn relative_lights(scene: &Scene, base: glam::DVec2) -> Vec<ShadeLight> {
    scene
        .lights
        .iter()
        .map(|l| ShadeLight {
            position: Vec3::new((l.position.x - base.x) as f32, l.position.y as f32, (l.position.z - base.y) as f32),
            intensity: l.intensity,
            color: l.color,
            inverse_square: l.falloff == Falloff::InverseSquare,
        })
        .collect()
}

fn prepare_sprite(
    scene: &Scene,
    proj: &Projection,
    opts: &RenderOptions,
    lights_version: u64,
    id: usize,
    s: &SpriteInstance,
    st: &mut SpriteState,
) -> Option<Visible> {
    let asset = &scene.assets[s.asset];
    let billboard =
        Billboard::new(proj, s.position, asset.radius as f64 * s.scale, asset.height as f64 * s.scale, opts.cull)?;
    let levels = asset.views[0].len();
    let screen_height = billboard.screen_height(proj);
    let level = if opts.mips { mip_level(asset.size().1, screen_height, levels) } else { 0 };
    let mode = opts.mode.unwrap_or(scene.shading.mode).for_asset(asset);
    let mut lights = Vec::new();
    let (mut built, mut rebuilt) = (0, 0);
    if let Some(literal) = mode.support_maps() {
        let slot = 2 * level + literal as usize;
        if st.maps.len() <= slot {
            st.maps.resize_with(slot + 1, || None);
            st.stamps.resize(slot + 1, None);
        }
        let (r, h) = (billboard.radius as f32, billboard.height as f32);
        let m = crate::shade::support::rim_components((asset.map_resolution >> level).max(1));
        let maps = &mut st.maps[slot];
        let existed = maps.is_some();
        // Keyed by the whole support: radius, height and M (another asset may share R and H).
        // Without the map cache, every map is made anew every frame.
        if !opts.map_cache || maps.as_ref().is_none_or(|mp| mp.radius != r || mp.height != h || mp.m != m) {
            *maps = Some(SupportMaps::new(m, r, h, literal));
            st.stamps[slot] = None;
        }
        // The maps depend on the lights relative to the sprite: while neither the scene's
        // lights nor the sprite moved, there is nothing to compare (with many lights and
        // sprites, comparing each light of each sprite's maps cost more than the frame's
        // shading).
        let stamp = (lights_version, s.position);
        if st.stamps[slot] != Some(stamp) {
            lights = relative_lights(scene, s.position);
            let n = maps.as_mut().map_or(0, |mp| mp.update(&lights));
            st.stamps[slot] = Some(stamp);
            if existed {
                rebuilt = n;
                st.rebuilt += n as u64;
            } else {
                built = n;
            }
        }
    } else {
        lights = relative_lights(scene, s.position);
    }
    let phi = billboard.yaw - s.yaw;
    let mut v = Visible { id, billboard, level, screen_height, phi, mode, lights, built, rebuilt, key: None };
    v.key = morph_key(scene, &v, opts);
    Some(v)
}

/// The mip level whose height is the smallest at least the sprite's screen height.
pub fn mip_level(base_height: usize, screen_height: f64, levels: usize) -> usize {
    if !(screen_height > 0.0) {
        return levels - 1;
    }
    let l = (base_height as f64 / screen_height).log2().floor();
    if l.is_finite() && l > 0.0 {
        (l as usize).min(levels - 1)
    } else {
        0
    }
}

/// A strip of columns being drawn: its pixels (row-major at the strip's width, premultiplied)
/// and, per column, a bit per row set once the pixel is opaque and the rows sprites drew
/// into.
#[derive(Default)]
struct StripBuffer {
    pixels: Vec<[f32; 4]>,
    opaque: Vec<u64>,
    /// Per column, rows `[lo, hi)` that hold every pixel a sprite drew into: the others are
    /// still transparent, so the background writes them without reading them.
    drawn: Vec<(u32, u32)>,
    /// Columns, the pixels' row stride.
    width: usize,
}

impl StripBuffer {
    /// Clears the buffer to `n` transparent columns of `h` rows.
    #[inline(always)]
    fn reset(&mut self, n: usize, h: usize) {
        self.pixels.clear();
        self.pixels.resize(n * h, [0.0; 4]);
        self.opaque.clear();
        self.opaque.resize(n * h.div_ceil(64), 0);
        self.drawn.clear();
        self.drawn.resize(n, (0, 0));
        self.width = n;
    }
}

/// What each strip keeps between frames, by strip: the memory of its bytes and of its list of
/// sprites, and its cost.
#[derive(Default)]
struct StripsKept {
    /// CPU time in the last frame, in nanoseconds: the strips go to the threads the costliest
    /// first.
    strip_ns: Vec<u64>,
    /// The last frame's sprites (`strip_buckets`), refilled each frame.
    buckets: Vec<Vec<usize>>,
    /// The strip grid's shift, when a test sets it, instead of the one the pixmap's address
    /// picks (`StripGrid::new`).
    forced_shift: Option<usize>,
}

/// What every strip's pass shares: the frame's sprites, their shaders and the background.
struct StripPass<'a> {
    proj: &'a Projection,
    draws: &'a [DrawSprite<'a>],
    shaders: &'a [SpriteShader<'a>],
    bg: &'a Background<'a>,
}

impl StripPass<'_> {
    /// The whole pass of the strip whose columns of the frame are `out` (its sprites `order`,
    /// front to back): cleared, drawn, filled with the background and packed into `out`, each
    /// in its AVX2 clone when `avx2`; returns the nanoseconds of each stage.
    fn run(
        &self,
        avx2: bool,
        order: &[usize],
        (buf, drawers): (&mut StripBuffer, &mut Drawers),
        out: &mut StripColumns,
    ) -> [u64; 4] {
        let h = self.proj.height as usize;
        let t0 = Instant::now();
        reset_dispatched(avx2, buf, out.n, h);
        let x0 = out.x0 as u32;
        let t1 = Instant::now();
        draw_strip_dispatched(avx2, self.proj, self.draws, self.shaders, order, x0, (buf, drawers));
        let t2 = Instant::now();
        fill_strip_dispatched(avx2, self.bg, x0, h, &mut buf.pixels, (&buf.opaque, h.div_ceil(64)), &buf.drawn);
        let t3 = Instant::now();
        pack_strip_dispatched(avx2, &buf.pixels, out, avx2);
        let t4 = Instant::now();
        [t1 - t0, t2 - t1, t3 - t2, t4 - t3].map(|d| d.as_nanos() as u64)
    }
}

crate::avx2_dispatch! {
    /// `draw_strip`, in the AVX2 clone when asked.
    fn draw_strip_dispatched(
        proj: &Projection,
        draws: &[DrawSprite],
        shaders: &[SpriteShader],
        order: &[usize],
        x0: u32,
        strip: (&mut StripBuffer, &mut Drawers),
    ) = draw_strip;
}

crate::avx2_dispatch! {
    /// `StripBuffer::reset`, in the AVX2 clone when asked (its clearing in 32-byte stores).
    fn reset_dispatched(buf: &mut StripBuffer, n: usize, h: usize) = StripBuffer::reset;
}

crate::avx2_dispatch! {
    /// `Background::fill_strip`, in the AVX2 clone when asked.
    fn fill_strip_dispatched(
        bg: &Background,
        x0: u32,
        h: usize,
        strip: &mut [[f32; 4]],
        opaque: (&[u64], usize),
        drawn: &[(u32, u32)],
    ) = Background::fill_strip;
}

crate::avx2_dispatch! {
    /// `pack_strip`, in the AVX2 clone when asked.
    fn pack_strip_dispatched(strip: &[[f32; 4]], out: &mut StripColumns, avx2: bool) = pack_strip;
}

/// Draws the sprites `order` (indices into `draws`, front to back) into the strip starting
/// at column `x0`, where they overlap it, with drawers `d` (made for the frame's options, which
/// they carry; their scratch carries nothing from one column to the next).
#[inline(always)]
fn draw_strip(
    proj: &Projection,
    draws: &[DrawSprite],
    shaders: &[SpriteShader],
    order: &[usize],
    x0: u32,
    (strip, d): (&mut StripBuffer, &mut Drawers),
) {
    let x1 = x0 + strip.width as u32;
    for &i in order {
        let (sprite, shader) = (&draws[i], &shaders[i]);
        let (a, b) = sprite.billboard.cols;
        let (lo, hi) = (a.max(x0), b.min(x1));
        if lo >= hi {
            continue;
        }
        match shader {
            SpriteShader::Unshaded(s) => columns(&mut d.unshaded, proj, sprite, s, lo..hi, x0, strip),
            SpriteShader::Flat(s) => columns(&mut d.flat, proj, sprite, s, lo..hi, x0, strip),
            SpriteShader::Cylinder(s) => columns(&mut d.cylinder, proj, sprite, s, lo..hi, x0, strip),
            SpriteShader::NormalMap(s) => columns(&mut d.normalmap, proj, sprite, s, lo..hi, x0, strip),
        }
    }
}

#[inline(always)]
fn columns<S: Shader>(
    d: &mut ColumnDrawer<S::Column>,
    proj: &Projection,
    sprite: &DrawSprite,
    shader: &S,
    cols: std::ops::Range<u32>,
    x0: u32,
    strip: &mut StripBuffer,
) {
    let (h, words) = (proj.height as usize, (proj.height as usize).div_ceil(64));
    // Rows every column's samples fall in (the billboard's screen box, a row wider each way
    // for the rounding of the column hits): a column opaque over all of them is skipped
    // before its hit and map are computed (most columns of a dense scene are).
    let (top, bottom) = sprite.billboard.screen_rows(proj);
    let rows =
        ((top - 1.0).floor().max(0.0).min(h as f64) as usize, (bottom + 2.0).ceil().max(0.0).min(h as f64) as usize);
    for x in cols {
        let i = (x - x0) as usize;
        let opaque = &mut strip.opaque[i * words..][..words];
        if d.occlusion && crate::rowbits::all_set(opaque, rows.0, rows.1) {
            continue;
        }
        if let Some((a, b)) = d.draw(proj, sprite, shader, x, (&mut strip.pixels[i..], strip.width), opaque) {
            let (lo, hi) = &mut strip.drawn[i];
            (*lo, *hi) = if lo == hi { (a as u32, b as u32) } else { ((*lo).min(a as u32), (*hi).max(b as u32)) };
        }
    }
}

/// Runs `job` on every item of `items` in parallel, taking them strictly in order: each of
/// rayon's threads takes the next item from one shared queue as it finishes one (with
/// `init`'s state, made once a thread). With the items sorted costliest first, the threads
/// end together, the last items being the cheapest; rayon's `par_iter` splits the list into
/// halves instead, so that one thread took the costliest half. Returns `job`'s results in
/// `items`' order; which thread runs an item changes nothing it computes.
fn run_in_order<T: Send, S, R: Send>(
    items: Vec<T>,
    init: impl Fn() -> S + Sync,
    job: impl Fn(&mut S, T) -> R + Sync,
) -> Vec<R> {
    let n = items.len();
    // Locked once an item, by two threads a few dozen times a frame: never a cost to see.
    let queue = std::sync::Mutex::new(items.into_iter().enumerate());
    let next = || queue.lock().unwrap_or_else(|e| e.into_inner()).next();
    let workers = rayon::current_num_threads().clamp(1, n.max(1));
    let done: Vec<Vec<(usize, R)>> = (0..workers)
        .into_par_iter()
        .with_max_len(1)
        .map(|_| {
            let (mut state, mut out) = (None, Vec::new());
            while let Some((i, item)) = next() {
                out.push((i, job(state.get_or_insert_with(&init), item)));
            }
            out
        })
        .collect();
    let mut all: Vec<(usize, R)> = done.into_iter().flatten().collect();
    all.sort_unstable_by_key(|&(i, _)| i);
    all.into_iter().map(|(_, r)| r).collect()
}

/// One drawer per shader type, so scratch is reused across the sprites of a strip.
struct Drawers {
    unshaded: ColumnDrawer<()>,
    flat: ColumnDrawer<()>,
    cylinder: ColumnDrawer<crate::shade::cylinder::CylinderColumn>,
    normalmap: ColumnDrawer<crate::shade::basic::NormalMapColumn>,
}

impl Drawers {
    fn new(opts: &RenderOptions) -> Self {
        Drawers { unshaded: drawer(opts), flat: drawer(opts), cylinder: drawer(opts), normalmap: drawer(opts) }
    }
}

fn drawer<C: Default>(opts: &RenderOptions) -> ColumnDrawer<C> {
    let mut d = ColumnDrawer::new(opts.occlusion);
    (d.spans, d.hoist) = (opts.spans, opts.hoist);
    d.set_avx2(opts.avx2);
    d
}

/// Writes premultiplied pixels, row-major `n` wide, into `pm` from column `x0`.
fn blit_rows(pm: &mut Pixmap, pixels: &[[f32; 4]], n: usize, x0: usize) {
    let w = pm.width() as usize;
    let data = pm.data_mut();
    for (y, row) in pixels.chunks_exact(n).enumerate() {
        for (i, a) in row.iter().enumerate() {
            let o = (y * w + x0 + i) * 4;
            data[o..o + 4].copy_from_slice(&pixel_to_u8(*a));
        }
    }
}

/// Quantises a finished strip (premultiplied, row-major at its width) into its columns of
/// the frame, `out`, row by row: one flat loop, which vectorises, or with `avx2` its AVX2 form
/// (`pixels_to_u8_avx2`: the same bytes, about 30 instructions for eight pixels where the
/// loop's took 40).
#[inline(always)]
fn pack_strip(strip: &[[f32; 4]], out: &mut StripColumns, avx2: bool) {
    for (y, src) in strip.chunks_exact(out.n.max(1)).enumerate() {
        let dst = out.row(y);
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // A whole strip's row as arrays, so that the inlined loop is two fixed blocks of
            // eight (with the slices' lengths unknown, each row cost about 7 instructions
            // more, 0.4 M a frame at 1280×720: `benches/counts.sh`).
            let whole = <&[[f32; 4]; STRIP]>::try_from(src).ok().zip(<&mut [[u8; 4]; STRIP]>::try_from(&mut *dst).ok());
            // Safety: `avx2` is the flag `pack_strip_dispatched` chose its AVX2 clone by, which
            // asserted that the CPU has AVX2 (`StripPass::run` passes the same value to both).
            match whole {
                Some((src, dst)) => unsafe { crate::color::pixels_to_u8_avx2(src, dst) },
                None => unsafe { crate::color::pixels_to_u8_avx2(src, dst) },
            }
            continue;
        }
        crate::color::pixels_to_u8(src, dst);
    }
}

/// The frame's strips: `STRIP` columns each, the grid shifted so that a strip's part of every
/// row is one whole 64-byte line of the pixmap where it can be (the first and last strips are
/// then narrower). Two tasks then never write to the same line (with the pixmap 16 bytes past
/// a line, as the allocator gives it, every strip's 64 bytes a row were two lines, each shared
/// with a neighbour). Which columns a strip holds changes none of their bytes.
#[derive(Clone, Copy, Debug)]
struct StripGrid {
    /// The frame's columns.
    w: usize,
    /// Columns the grid starts before column 0 (0..STRIP).
    shift: usize,
}

impl StripGrid {
    /// The grid for a frame `w` pixels wide whose pixmap bytes are `data`.
    fn new(w: usize, data: &[u8]) -> Self {
        StripGrid::at_offset(w, data.as_ptr() as usize % 64)
    }

    /// The grid for a frame `w` pixels wide whose bytes start `offset` bytes past a 64-byte
    /// line: its rows all start at that offset only when a row is whole lines; otherwise, or
    /// when the offset is not a whole pixel, no shift.
    fn at_offset(w: usize, offset: usize) -> Self {
        let shift = if (w * 4).is_multiple_of(64) && offset.is_multiple_of(4) { offset / 4 } else { 0 };
        StripGrid { w, shift }
    }

    fn count(&self) -> usize {
        (self.w + self.shift).div_ceil(STRIP)
    }

    /// The strip holding column `x`.
    fn of(&self, x: usize) -> usize {
        (x + self.shift) / STRIP
    }

    /// Strip `s`'s columns.
    fn range(&self, s: usize) -> (usize, usize) {
        ((s * STRIP).saturating_sub(self.shift), ((s + 1) * STRIP - self.shift).min(self.w))
    }
}

/// The pixmap's pixels, shared by the strips' tasks, each of which writes only its own
/// columns (the borrow of the pixmap is held for as long as this lives).
struct FrameRows<'a> {
    ptr: *mut [u8; 4],
    w: usize,
    h: usize,
    _pixmap: std::marker::PhantomData<&'a mut [u8]>,
}

// Safety: a `FrameRows` hands out pixels only through `columns`, whose callers promise that no
// two `StripColumns` overlap (each is then used by one task at a time: `row` takes it by
// `&mut`); the pixels themselves are plain bytes.
unsafe impl Send for FrameRows<'_> {}
// Safety: as for `Send`.
unsafe impl Sync for FrameRows<'_> {}

impl<'a> FrameRows<'a> {
    fn new(data: &'a mut [u8], w: usize, h: usize) -> Self {
        assert_eq!(data.len(), w * h * 4, "a pixmap of w × h pixels");
        FrameRows { ptr: data.as_mut_ptr().cast(), w, h, _pixmap: std::marker::PhantomData }
    }

    /// Columns `x0..x0 + n` of every row, to write.
    ///
    /// # Safety
    /// While the result lives, nothing else may refer to those pixels: no two `StripColumns`
    /// of the same frame may overlap.
    unsafe fn columns(&self, x0: usize, n: usize) -> StripColumns<'_> {
        assert!(x0 + n <= self.w, "columns inside the frame");
        StripColumns { frame: self, x0, n }
    }
}

/// One strip's columns of the frame, its own to write (`FrameRows::columns`).
struct StripColumns<'f> {
    frame: &'f FrameRows<'f>,
    x0: usize,
    n: usize,
}

impl StripColumns<'_> {
    /// Row `y` of the columns.
    #[inline(always)]
    fn row(&mut self, y: usize) -> &mut [[u8; 4]] {
        let f = self.frame;
        assert!(y < f.h, "a row inside the frame");
        // Safety: in bounds (`columns` asserted the columns, and `y` is asserted) of the
        // pixmap's `w × h` pixels, borrowed mutably by `f` for its life; `columns`' caller
        // promised that nothing else refers to these columns, and this borrows `self`
        // mutably for as long as the row lives.
        unsafe { std::slice::from_raw_parts_mut(f.ptr.add(y * f.w + self.x0), self.n) }
    }
}

/// A light of `spritewalk shade`: object frame, white unless a colour is given.
pub fn object_light(position: Vec3, intensity: f32, color: Vec3) -> ShadeLight {
    ShadeLight { position, intensity, color, inverse_square: false }
}

/// Shades one sprite seen from object-frame yaw `yaw` (radians) at the asset's resolution,
/// orthographic as in SPEC §1: the image the model produces before compositing. The sprite
/// stands at the origin with yaw 0, so lights are in the object frame.
pub fn shade_sprite(
    asset: &crate::asset::SpriteAsset,
    yaw: f64,
    lights: &[ShadeLight],
    ambient: f32,
    mode: Mode,
    morph: bool,
) -> crate::color::LinearImage {
    let mode = mode.for_asset(asset);
    let asset = asset.for_mode(mode);
    let view = crate::morph::select(asset, yaw, 0, f64::INFINITY, morph);
    let pose = crate::derive::Pose::object(yaw as f32);
    let view = crate::derive::prepare_view(asset, view, mode, &pose, lights, ambient);
    let maps = mode.support_maps().map(|literal| {
        let m = crate::shade::support::rim_components(asset.map_resolution);
        let mut maps = SupportMaps::new(m, asset.radius, asset.height, literal);
        maps.update(lights);
        maps
    });
    let colors: Vec<Vec3> = lights.iter().map(|l| l.color).collect();
    let shader = SpriteShader::new(ShaderInputs {
        mode,
        view: &view,
        facing: Facing::from_yaw(yaw as f32),
        radius: asset.radius,
        height: asset.height,
        scale: 1.0,
        yaw: 0.0,
        lights,
        colors: &colors,
        ambient,
        maps: maps.as_ref(),
        cull_lights: true,
        avx2: crate::simd::avx2_available(),
    });
    crate::shade::shade_view(&shader, &view)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where the strips start changes no byte: the default scene at a width whose rows are
    /// whole lines and at one whose rows are not, drawn with the strip grid at every shift,
    /// against the grid its pixmap's address picks; and every pixel is drawn (the scene's
    /// background is opaque everywhere), so that no grid drops a column.
    #[test]
    fn the_strip_grid_changes_no_byte() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/default.toml");
        let scene = crate::scene::load(&path).expect("the default scene");
        let cam = Camera::from_start(&scene.camera);
        for (w, h) in [(320, 90), (301, 47)] {
            let mut r = Renderer::new(&scene);
            let base = r.render(&scene, &cam, w, h).data().to_vec();
            assert!(base.chunks_exact(4).all(|p| p[3] == 255), "{w}×{h}: every pixel opaque");
            for shift in 0..STRIP {
                r.strips.forced_shift = Some(shift);
                let frame = r.render(&scene, &cam, w, h);
                assert!(frame.data() == &base[..], "{w}×{h}: the grid shifted by {shift} changed bytes");
            }
        }
    }

    #[test]
    fn strip_grid_by_hand() {
        // 48 columns (three lines a row), 16 bytes past a line: columns 0..12 fill the first
        // line's last 48 bytes, then a line a strip, and the last strip the 4 columns left.
        let g = StripGrid::at_offset(48, 16);
        assert_eq!(g.count(), 4);
        assert_eq!([0, 1, 2, 3].map(|s| g.range(s)), [(0, 12), (12, 28), (28, 44), (44, 48)]);
        assert_eq!([0, 11, 12, 43, 44, 47].map(|x| g.of(x)), [0, 0, 1, 2, 3, 3]);
        // Rows not whole lines (40 columns, 160 bytes), or an offset inside a pixel: no shift.
        assert_eq!(StripGrid::at_offset(40, 16).shift, 0);
        assert_eq!(StripGrid::at_offset(48, 18).shift, 0);
        assert_eq!(StripGrid::at_offset(48, 0).shift, 0);
    }

    proptest::proptest! {
        /// The strips hold the frame's columns in order, each once, none empty or wider than
        /// `STRIP`, and `of` finds every column's strip.
        #[test]
        fn strip_grid_holds_every_column_once(w in 1usize..3000, shift in 0usize..STRIP) {
            let g = StripGrid { w, shift };
            let mut next = 0;
            for s in 0..g.count() {
                let (a, b) = g.range(s);
                proptest::prop_assert!(a == next && a < b && b - a <= STRIP, "strip {s}: {a}..{b}");
                proptest::prop_assert!((a..b).all(|x| g.of(x) == s));
                next = b;
            }
            proptest::prop_assert_eq!(next, w);
        }

        /// Where a row is whole lines, every strip but the first starts on a line of every row
        /// (so that no two strips write to one line).
        #[test]
        fn strip_grid_starts_strips_on_lines(lines in 1usize..200, pixel in 0usize..16, y in 0usize..1000) {
            let (w, offset) = (lines * 16, pixel * 4);
            let g = StripGrid::at_offset(w, offset);
            for s in 1..g.count() {
                let byte = offset + (y * w + g.range(s).0) * 4;
                proptest::prop_assert_eq!(byte % 64, 0, "strip {} of {}", s, g.count());
            }
        }
    }

    #[test]
    fn mip_level_picks_the_level_just_above_screen_size() {
        assert_eq!(mip_level(512, 600.0, 10), 0);
        assert_eq!(mip_level(512, 512.0, 10), 0);
        assert_eq!(mip_level(512, 255.0, 10), 1);
        assert_eq!(mip_level(512, 20.0, 10), 4);
        assert_eq!(mip_level(512, 0.001, 10), 9);
        assert_eq!(mip_level(512, f64::NAN, 10), 9);
    }

    proptest::proptest! {
        /// The key orders any two floats as `total_cmp` does (NaNs, zeros, infinities too).
        #[test]
        fn total_order_key_is_total_cmp(a in proptest::num::f64::ANY, b in proptest::num::f64::ANY) {
            proptest::prop_assert_eq!(total_order_key(a).cmp(&total_order_key(b)), a.total_cmp(&b));
        }
    }

    #[test]
    fn run_in_order_runs_each_item_once_and_keeps_their_order() {
        for threads in [1, 2, 3, 8] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for n in [0, 1, 2, 7, 80] {
                let runs = std::sync::atomic::AtomicUsize::new(0);
                let inits = std::sync::atomic::AtomicUsize::new(0);
                let out = pool.install(|| {
                    run_in_order(
                        (0..n).map(|i| i * 10).collect(),
                        || inits.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
                        |_, x| {
                            runs.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            x + 1
                        },
                    )
                });
                assert_eq!(out, (0..n).map(|i| i * 10 + 1).collect::<Vec<_>>(), "{threads} threads, {n} items");
                assert_eq!(runs.into_inner(), n);
                // State is made only by a thread that takes an item, at most once each.
                assert!(inits.into_inner() <= threads.min(n));
            }
        }
    }

    #[test]
    fn total_order_key_by_hand() {
        let xs = [f64::NEG_INFINITY, -1.0, -0.0, 0.0, 1e-300, 1.0, f64::INFINITY, f64::NAN];
        for w in xs.windows(2) {
            assert!(total_order_key(w[0]) < total_order_key(w[1]), "{} < {}", w[0], w[1]);
        }
    }
}
