//! View selection and morphing stage (SPEC §5): the sprite image for a viewing yaw.
//!
//! Input: a sprite asset, the viewing yaw φ in the object frame, the mip level and the
//! sprite's height on screen. Output: the view to shade — a reference view (borrowed, no work)
//! when the yaw is within an epsilon of a reference yaw or the sprite is tiny on screen,
//! otherwise an in-between view of the same size as the level's views:
//!
//! - With depth layers, a depth-based view morph (Seitz & Dyer 1996; Chen & Williams 1993),
//!   exact for orthographic views about the vertical axis. A texel (c, r) of view k (yaw φ_k)
//!   with depth δ is the point P = s·r(φ_k) + h·ŷ − δ·d(φ_k); in the view of yaw φ it lands
//!   in the same row r, at s' = P·r(φ) = s·cos Δ + δ·sin Δ with depth δ' = −P·d(φ) =
//!   −s·sin Δ + δ·cos Δ, Δ = φ − φ_k. So each row warps on its own, horizontally, and both
//!   neighbouring views are forward-warped into the in-between view, row by row:
//!   1. *Pieces.* Each covered texel of a source row is a piece of surface. A partly covered
//!      texel whose neighbours differ is a silhouette crossing the row: a solid piece α long
//!      on the side of the more covered neighbour; one whose neighbours are alike is an edge
//!      along the row: the whole texel at density α; in between, a mix. Depth along the row
//!      is piecewise linear between the pieces' centres where neighbours are one surface
//!      (depths within [`MorphParams::connect_slope`] texel widths); on an unjoined side and
//!      on the outer side of an edge texel it follows the texel's normal (dδ/ds = n·r / n·d:
//!      steep where a smooth surface turns edge-on at its silhouette).
//!   2. *Splatting with coverage.* Each piece is warped and split at the target texels'
//!      boundaries into fragments that carry their exact covered length × density, depth,
//!      colour and normal. A piece whose ends swap faces away from the in-between view and
//!      is dropped (the fold at a silhouette). Fragments of one surface in one target texel
//!      add up; others (up to four per texel) are resolved front to back, a nearer
//!      fragment hiding what it overlaps. So coverage is exact for the piecewise-linear
//!      surface: a stretched or compressed surface stays covered, a silhouette lands at its
//!      sub-texel place, no crack opens inside a surface, and alpha is never cross-faded.
//!   3. *Blend.* Where both warped views see one surface (depths within
//!      [`MorphParams::z_tolerance`] texels), colour, normal and depth blend with weights
//!      1 − f and f (times coverage) and the coverage is the larger of the two (each view
//!      misses a sliver of the silhouette on its far side: the union is the coverage);
//!      where one is nearer by more, it is composited over the other (occlusion); where one
//!      view alone sees something, it is taken as it is (the weights renormalised). A view
//!      counts with presence min(1, 2·weight), so the morph tends to the reference view as f
//!      tends to 0 or 1: no pop where `select` switches to the nearest view.
//!   4. *Holes.* Runs of at most [`MorphParams::max_hole`] empty texels between covered ones
//!      that no view sees as empty (a gap of a source row warped there) are filled from
//!      their row neighbours (interpolated; from the farther one across a depth step).
//! - Without depth layers, a cross-dissolve: premultiplied colour and coverage blended by f.
//!
//! The normal and depth layers are morphed with the albedo (normals are in the object frame,
//! so they move with their texel unchanged and blend as coverage-weighted means, keeping
//! their length as the layers do; the depth is re-expressed in the in-between view),
//! so every shading mode, `normalmap` included, shades the morphed view like a reference view.
//! (A morph for a mode that shades only the albedo keeps only the packed albedo the
//! compositor reads: [`MorphParams::layers`].)
//! The packed albedo the compositor reads, the spans and the solid runs are made as the
//! rows are written, from the block still in the cache (the f32 albedo is kept only with the
//! layers, and not read again). The morph runs at the mip level the frame asks for, so its cost
//! scales with the sprite's size on screen. Rows are independent: a large view is split into
//! row ranges warped in parallel, which gives the same bytes for any split and thread count.

use crate::asset::{Span, SpriteAsset, View};
use crate::color::Packer;
use std::borrow::Cow;
use std::f64::consts::TAU;

/// Fractions within this of 0 or 1 use the nearest reference view, with no morph work
/// (1/1000 of the view spacing: 0.02° for 16 views, far below what a texel can show).
pub const NEAREST_EPSILON: f32 = 1e-3;

/// Sprites shorter than this on screen (pixels) use the nearest reference view: a few pixels
/// cannot show the difference, and the frame has many such sprites.
pub const MIN_MORPH_SCREEN_HEIGHT: f64 = 24.0;

/// The parameters of the morph. `Default` is what `select` uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MorphParams {
    /// Fractions within this of 0 or 1 take the nearest view.
    pub epsilon: f32,
    /// Sprites shorter than this on screen (pixels) take the nearest view.
    pub min_screen_height: f64,
    /// Two horizontally neighbouring texels of a source row belong to one surface (and are
    /// joined when warped) when their depths differ by at most this many texel widths.
    pub connect_slope: f32,
    /// Samples of the two warped views whose depths differ by at most this many texel widths
    /// are the same surface and blend; beyond it the nearer one hides the other.
    pub z_tolerance: f32,
    /// The longest run of empty texels in a morphed row, between covered texels and seen as
    /// empty by no view, that is filled from its neighbours.
    pub max_hole: usize,
    /// Whether a morph keeps its f32 albedo, normal and depth layers (`select_with`; the
    /// warp leaves out normals and depth from the start, though the sources' normals still
    /// shape it, so the albedo is the same). A morph for a mode that shades only the packed
    /// albedo the compositor reads needs none: it then keeps 4 bytes a texel, not 36.
    pub layers: bool,
    /// Whether a morph that keeps its layers keeps the f32 albedo among them. Without it,
    /// a flag a texel (`View::coverage`) stands in for the albedo's alpha: all that a mode
    /// which shades from the packed albedo reads of it (the normal-map shaders' covered
    /// neighbours). The morph then keeps 21 bytes a texel, not 36; no pixel changes.
    pub albedo: bool,
}

impl Default for MorphParams {
    fn default() -> Self {
        MorphParams {
            epsilon: NEAREST_EPSILON,
            min_screen_height: MIN_MORPH_SCREEN_HEIGHT,
            connect_slope: 3.0,
            z_tolerance: 2.0,
            max_hole: 2,
            layers: true,
            albedo: true,
        }
    }
}

/// Where a viewing yaw falls between reference views: views `k0`, `k1 = k0 + 1 mod K` and the
/// fraction from `k0` towards `k1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Between {
    pub k0: usize,
    pub k1: usize,
    pub frac: f32,
}

impl Between {
    /// The neighbouring reference views of yaw `phi` (radians, object frame) among `k` views.
    pub fn of(phi: f64, k: usize) -> Between {
        let x = (phi / TAU).rem_euclid(1.0) * k as f64;
        let k0 = (x.floor() as usize).min(k - 1);
        let frac = ((x - k0 as f64) as f32).clamp(0.0, 1.0);
        Between { k0, k1: (k0 + 1) % k, frac }
    }

    /// The nearest reference view.
    pub fn nearest(&self) -> usize {
        if self.frac < 0.5 {
            self.k0
        } else {
            self.k1
        }
    }
}

/// What `select` does for a yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Plan {
    /// Reference view k as it is (borrowed).
    Nearest(usize),
    /// Cross-dissolve between the two neighbouring views (no depth layer).
    CrossDissolve(Between),
    /// Depth-based view morph between the two neighbouring views.
    Warp(Between),
}

/// What `select` does for yaw `phi` at `level` for a sprite `screen_height` pixels tall.
pub fn plan(asset: &SpriteAsset, phi: f64, level: usize, screen_height: f64, morph: bool, p: &MorphParams) -> Plan {
    let k = asset.view_count();
    let b = Between::of(phi, k);
    // NaN heights take the nearest view too.
    let tall = screen_height >= p.min_screen_height;
    if !morph || k < 2 || !tall {
        return Plan::Nearest(b.nearest());
    }
    if b.frac <= p.epsilon {
        return Plan::Nearest(b.k0);
    }
    if b.frac >= 1.0 - p.epsilon {
        return Plan::Nearest(b.k1);
    }
    let (a, c) = (level_of(asset, b.k0, level), level_of(asset, b.k1, level));
    if a.depth.is_some() && c.depth.is_some() {
        Plan::Warp(b)
    } else {
        Plan::CrossDissolve(b)
    }
}

/// View `k` of `asset` at mip level `level` (the coarsest where the chain is shorter).
pub fn level_of(asset: &SpriteAsset, k: usize, level: usize) -> &View {
    let chain = &asset.views[k];
    &chain[level.min(chain.len() - 1)]
}

/// The view of `asset` to shade at object-frame yaw `phi`, mip level `level`, for a sprite
/// `screen_height` pixels tall on screen (`f64::INFINITY` when not on a screen); `morph`
/// false always takes the nearest view. Borrowed (byte-identical, no work) for the nearest
/// view, owned for a morph. Uses `MorphParams::default()`.
pub fn select(asset: &SpriteAsset, phi: f64, level: usize, screen_height: f64, morph: bool) -> Cow<'_, View> {
    select_with(asset, phi, level, screen_height, morph, &MorphParams::default())
}

/// `select` with explicit parameters.
pub fn select_with<'a>(
    asset: &'a SpriteAsset,
    phi: f64,
    level: usize,
    screen_height: f64,
    morph: bool,
    p: &MorphParams,
) -> Cow<'a, View> {
    let made = match plan(asset, phi, level, screen_height, morph, p) {
        Plan::Nearest(k) => return Cow::Borrowed(level_of(asset, k, level)),
        Plan::CrossDissolve(b) => cross_dissolve(level_of(asset, b.k0, level), level_of(asset, b.k1, level), b.frac),
        Plan::Warp(b) => warp_between(asset, b, level, p),
    };
    Cow::Owned(match (p.layers, p.albedo) {
        (false, _) => packed_only(made),
        (true, false) => without_albedo(made),
        (true, true) => made,
    })
}

/// `v` with its f32 albedo replaced by the coverage flags (`MorphParams::albedo`); a warp
/// made without the albedo already has them.
pub fn without_albedo(v: View) -> View {
    if v.albedo.is_empty() {
        return v;
    }
    let coverage = v.albedo.iter().map(|a| a[3] > 0.0).collect();
    View { albedo: Vec::new(), coverage, ..v }
}

/// `v` with only what the compositor reads (the packed albedo, the spans and solid runs):
/// the f32 albedo, normals and depth dropped, 4 bytes a texel kept of 36.
pub fn packed_only(v: View) -> View {
    View { albedo: Vec::new(), normal: None, depth: None, coverage: Vec::new(), ..v }
}

/// The depth-based morph of `asset` for `b` at `level` (both views must have depth).
pub fn warp_between(asset: &SpriteAsset, b: Between, level: usize, p: &MorphParams) -> View {
    let step = TAU / asset.view_count() as f64;
    let d0 = b.frac as f64 * step;
    let sources = [
        Source { view: level_of(asset, b.k0, level), yaw: b.k0 as f64 * step, delta: d0, weight: 1.0 - b.frac },
        Source { view: level_of(asset, b.k1, level), yaw: b.k1 as f64 * step, delta: d0 - step, weight: b.frac },
    ];
    warp_views(&sources, asset.radius, p)
}

/// A cross-dissolve of two views of the same size: premultiplied colour, coverage, (mean)
/// normals and depth blended with weights 1 − `frac` and `frac` (SPEC §5, without depth).
pub fn cross_dissolve(a: &View, b: &View, frac: f32) -> View {
    assert_eq!((a.width, a.height), (b.width, b.height), "views of one sprite have one size");
    let (wa, wb) = (1.0 - frac, frac);
    let n = a.albedo.len();
    let mut albedo = vec![[0.0f32; 4]; n];
    let mut normal = a.normal.as_ref().and(b.normal.as_ref()).map(|_| vec![[0.0f32; 3]; n]);
    let mut depth = a.depth.as_ref().and(b.depth.as_ref()).map(|_| vec![0.0f32; n]);
    for i in 0..n {
        let (pa, pb) = (a.albedo[i], b.albedo[i]);
        let (ua, ub) = (wa * pa[3], wb * pb[3]);
        let alpha = ua + ub;
        if alpha <= 0.0 {
            continue;
        }
        albedo[i] = [
            (ua * pa[0] + ub * pb[0]) / alpha,
            (ua * pa[1] + ub * pb[1]) / alpha,
            (ua * pa[2] + ub * pb[2]) / alpha,
            alpha.min(1.0),
        ];
        if let (Some(out), Some(na), Some(nb)) = (&mut normal, &a.normal, &b.normal) {
            out[i] = clamp_unit([
                (ua * na[i][0] + ub * nb[i][0]) / alpha,
                (ua * na[i][1] + ub * nb[i][1]) / alpha,
                (ua * na[i][2] + ub * nb[i][2]) / alpha,
            ]);
        }
        if let (Some(out), Some(da), Some(db)) = (&mut depth, &a.depth, &b.depth) {
            out[i] = (ua * da[i] + ub * db[i]) / alpha;
        }
    }
    let mut v = View {
        width: a.width,
        height: a.height,
        albedo,
        normal,
        depth,
        spans: Vec::new(),
        solid: Vec::new(),
        packed: Vec::new(),
        coverage: Vec::new(),
    };
    v.compute_spans();
    v
}

/// One source of a warp: a view with depth, its own yaw φ_k, the yaw Δ = φ − φ_k from it to
/// the in-between view (radians), and its blend weight.
#[derive(Clone, Copy, Debug)]
pub struct Source<'a> {
    pub view: &'a View,
    pub yaw: f64,
    pub delta: f64,
    pub weight: f32,
}

/// Forward-warps the `sources` (views of one sprite at one level, all with depth, support
/// radius `radius`) into the in-between view and blends them (see the module docs).
///
/// # Panics
/// If there is no source, a source has no depth layer or the sources differ in size.
pub fn warp_views(sources: &[Source], radius: f32, p: &MorphParams) -> View {
    let (w, h) = (sources[0].view.width, sources[0].view.height);
    assert!(sources.iter().all(|s| (s.view.width, s.view.height) == (w, h)), "views of one sprite have one size");
    let with_normals = sources.iter().all(|s| s.view.normal.is_some());
    let n = w * h;
    // The packed albedo, spans and solid runs are made as the rows are written (from the
    // rows still in the cache); the f32 layers only where the morph keeps them.
    let mut out = View {
        width: w,
        height: h,
        albedo: if p.layers && p.albedo { vec![[0.0; 4]; n] } else { Vec::new() },
        normal: (with_normals && p.layers).then(|| vec![[0.0; 3]; n]),
        depth: p.layers.then(|| vec![0.0; n]),
        spans: Vec::new(),
        solid: Vec::new(),
        packed: vec![0; n],
        coverage: if p.layers && !p.albedo { vec![false; n] } else { Vec::new() },
    };
    // Texels per object unit, horizontally: depths are handled in texel widths.
    let scale = w as f32 / (2.0 * radius);
    // Large views are split into row ranges warped in parallel: rows are independent, so
    // the bytes do not depend on the split (nor on the thread count).
    let blocks = h.div_ceil(BLOCK);
    let parts = if n >= PARALLEL_TEXELS { rayon::current_num_threads().clamp(1, blocks) } else { 1 };
    let per_part = blocks.div_ceil(parts) * BLOCK;
    let ranges: Vec<(usize, usize)> = (0..h).step_by(per_part).map(|r0| (r0, (r0 + per_part).min(h))).collect();
    let layers = Layers {
        albedo: !out.albedo.is_empty(),
        coverage: !out.coverage.is_empty(),
        normals: out.normal.is_some(),
        depth: out.depth.is_some(),
    };
    let mut targets: Vec<Columns> = ranges.iter().map(|&(r0, r1)| Columns::new(r0, r1, w)).collect();
    for col in out.packed.chunks_mut(h) {
        split_column(col, &ranges, targets.iter_mut().map(|t| &mut t.packed));
    }
    for col in out.albedo.chunks_mut(h) {
        split_column(col, &ranges, targets.iter_mut().map(|t| &mut t.albedo));
    }
    for col in out.coverage.chunks_mut(h) {
        split_column(col, &ranges, targets.iter_mut().map(|t| &mut t.coverage));
    }
    if let Some(normal) = &mut out.normal {
        for col in normal.chunks_mut(h) {
            split_column(col, &ranges, targets.iter_mut().map(|t| &mut t.normal));
        }
    }
    if let Some(depth) = &mut out.depth {
        for col in depth.chunks_mut(h) {
            split_column(col, &ranges, targets.iter_mut().map(|t| &mut t.depth));
        }
    }
    // The warped normals are summed only where the morph keeps them (they shape nothing
    // else: the sources' normals give the depth slopes, which are read from the sources).
    let run = |t: Columns| {
        if layers.normals {
            warp_rows::<true>(sources, scale, with_normals, layers, p, t)
        } else {
            warp_rows::<false>(sources, scale, with_normals, layers, p, t)
        }
    };
    let part_spans: Vec<Vec<Option<Span>>> = if targets.len() > 1 {
        use rayon::prelude::*;
        targets.into_par_iter().map(run).collect()
    } else {
        targets.into_iter().map(run).collect()
    };
    // Each part's spans are of its rows: a column's span runs from the lowest part's first
    // covered row to the highest part's last.
    let spans = (0..w)
        .map(|c| {
            part_spans.iter().filter_map(|sp| sp[c]).reduce(|a, b| Span { y1: a.y1.min(b.y1), y2: a.y2.max(b.y2) })
        })
        .collect();
    out.set_spans_from_packed(spans);
    out
}

/// Views of at least this many texels are warped in parallel row ranges.
const PARALLEL_TEXELS: usize = 1 << 15;

/// The output rows r0..r1 of every column of a warp (a row range of a column-major view),
/// and the spans of those rows.
struct Columns<'a> {
    r0: usize,
    r1: usize,
    packed: Vec<&'a mut [u32]>,
    spans: Vec<Option<Span>>,
    albedo: Vec<&'a mut [[f32; 4]]>,
    coverage: Vec<&'a mut [bool]>,
    normal: Vec<&'a mut [[f32; 3]]>,
    depth: Vec<&'a mut [f32]>,
}

impl<'a> Columns<'a> {
    fn new(r0: usize, r1: usize, w: usize) -> Self {
        Columns {
            r0,
            r1,
            packed: Vec::with_capacity(w),
            spans: vec![None; w],
            albedo: Vec::new(),
            coverage: Vec::new(),
            normal: Vec::new(),
            depth: Vec::new(),
        }
    }
}

/// The layers a warp writes besides the packed albedo.
#[derive(Clone, Copy)]
struct Layers {
    albedo: bool,
    /// The coverage flags, where the albedo is not kept.
    coverage: bool,
    normals: bool,
    depth: bool,
}

/// Splits column `col` of one layer at the row ranges and hands each part to its target.
fn split_column<'a, 'b, T: 'a>(
    col: &'a mut [T],
    ranges: &[(usize, usize)],
    layers: impl Iterator<Item = &'b mut Vec<&'a mut [T]>>,
) where
    'a: 'b,
{
    let mut rest = col;
    for (layer, &(r0, r1)) in layers.zip(ranges) {
        let (part, tail) = rest.split_at_mut(r1 - r0);
        layer.push(part);
        rest = tail;
    }
}

/// Warps and blends output rows t.r0..t.r1 (see `warp_views`); returns their spans. `N`:
/// whether the warped normals are summed and blended (`layers.normals`).
fn warp_rows<const N: bool>(
    sources: &[Source],
    scale: f32,
    with_normals: bool,
    layers: Layers,
    p: &MorphParams,
    mut t: Columns,
) -> Vec<Option<Span>> {
    let w = sources[0].view.width;
    let mut warps: Vec<RowWarp<N>> = sources.iter().map(|s| RowWarp::new(s, w, scale, with_normals)).collect();
    let mut blend = Resolved::new(w);
    let mut weights = vec![0.0; w];
    let mut block = OutBlock::new(w, layers);
    // Rows go in blocks of BLOCK: each block of the column-major views is gathered with
    // contiguous reads per column, and written back with contiguous writes per column.
    for r0 in (t.r0..t.r1).step_by(BLOCK) {
        let rows = BLOCK.min(t.r1 - r0);
        for wp in &mut warps {
            wp.load_block(r0, rows);
        }
        for k in 0..rows {
            for wp in &mut warps {
                wp.warp_row(k, p.connect_slope);
            }
            let (lo, hi) = warps.iter().fold((w, 0), |(lo, hi), wp| (lo.min(wp.lo), hi.max(wp.hi)));
            if lo >= hi {
                continue;
            }
            blend.clear(lo, hi);
            blend_views::<N>(&warps, p.z_tolerance, &mut weights, &mut blend);
            fill_holes::<N>(&mut blend, p.max_hole, p.connect_slope);
            block.write_row(&blend, k, scale);
        }
        block.flush(r0 - t.r0, rows, &mut t);
    }
    t.spans
}

/// Rows per block of the warp (at most 32: `OutBlock::rows` keeps a bit a row).
const BLOCK: usize = 32;
const _: () = assert!(BLOCK <= 32);

/// Row stride of the block scratch for rows `w` texels wide: padded so that the rows of a
/// block do not all fall into one cache set (a power-of-two stride would).
fn block_stride(w: usize) -> usize {
    w + 5
}

/// Row-major scratch of one block of morphed rows, and the columns written.
struct OutBlock {
    w: usize,
    stride: usize,
    packer: Packer,
    packed: Vec<u32>,
    albedo: Option<Vec<[f32; 4]>>,
    coverage: Option<Vec<bool>>,
    normal: Option<Vec<[f32; 3]>>,
    depth: Option<Vec<f32>>,
    /// Per column, the rows of the block written (bit k for row k): covered, so in the span.
    rows: Vec<u32>,
    lo: usize,
    hi: usize,
}

impl OutBlock {
    fn new(w: usize, layers: Layers) -> Self {
        let stride = block_stride(w);
        OutBlock {
            w,
            stride,
            packer: Packer::new(),
            packed: vec![0; stride * BLOCK],
            albedo: layers.albedo.then(|| vec![[0.0; 4]; stride * BLOCK]),
            coverage: layers.coverage.then(|| vec![false; stride * BLOCK]),
            rows: vec![0; w],
            normal: layers.normals.then(|| vec![[0.0; 3]; stride * BLOCK]),
            depth: layers.depth.then(|| vec![0.0; stride * BLOCK]),
            lo: w,
            hi: 0,
        }
    }

    /// Writes a blended row as row `k` of the block: straight colour (packed, and as f32
    /// where kept), mean normals, depth in object units.
    fn write_row(&mut self, row: &Resolved, k: usize, scale: f32) {
        self.lo = self.lo.min(row.lo);
        self.hi = self.hi.max(row.hi);
        // A layer at a time, over zipped slices of the row (a bounds check a layer and a
        // texel otherwise).
        let (lo, hi) = (row.lo, row.hi);
        let (out, cov) = (lo + k * self.stride..hi + k * self.stride, &row.cov[lo..hi]);
        let texels = self.packed[out.clone()].iter_mut().zip(&mut self.rows[lo..hi]).zip(cov).zip(&row.col[lo..hi]);
        let straight =
            |a: f32, p: &[f32; 3]| [(p[0] / a).min(1.0), (p[1] / a).min(1.0), (p[2] / a).min(1.0), a.min(1.0)];
        let packer = self.packer;
        if let Some(albedo) = &mut self.albedo {
            for ((((o, seen), &a), p), f) in texels.zip(&mut albedo[out.clone()]) {
                if a > 0.0 {
                    *f = straight(a, p);
                    *o = packer.pack(*f);
                    *seen |= 1 << k;
                }
            }
        } else if let Some(coverage) = &mut self.coverage {
            for ((((o, seen), &a), p), f) in texels.zip(&mut coverage[out.clone()]) {
                if a > 0.0 {
                    *o = packer.pack(straight(a, p));
                    *seen |= 1 << k;
                    *f = true;
                }
            }
        } else {
            for (((o, seen), &a), p) in texels {
                if a > 0.0 {
                    *o = packer.pack(straight(a, p));
                    *seen |= 1 << k;
                }
            }
        }
        if let Some(n) = &mut self.normal {
            for ((o, &a), m) in n[out.clone()].iter_mut().zip(cov).zip(&row.nrm[lo..hi]) {
                if a > 0.0 {
                    *o = clamp_unit(*m);
                }
            }
        }
        if let Some(d) = &mut self.depth {
            for ((o, &a), z) in d[out].iter_mut().zip(cov).zip(&row.z[lo..hi]) {
                if a > 0.0 {
                    *o = z / scale;
                }
            }
        }
    }

    /// Copies the block into rows r0..r0 + rows of the columns `out`, extends their spans
    /// and clears it.
    fn flush(&mut self, r0: usize, rows: usize, out: &mut Columns) {
        let (w, lo, hi) = (self.stride, self.lo, self.hi);
        if lo >= hi {
            return;
        }
        for c in lo..hi {
            let seen = std::mem::take(&mut self.rows[c]);
            if seen != 0 {
                // Rows of the view: the block's first is out.r0 + r0.
                let (first, last) =
                    ((out.r0 + r0) as u32 + seen.trailing_zeros(), (out.r0 + r0) as u32 + 31 - seen.leading_zeros());
                // Blocks come bottom up: a span found below keeps its first row.
                let sp = &mut out.spans[c];
                *sp = Some(sp.map_or(Span { y1: first, y2: last }, |s| Span { y1: s.y1, y2: last }));
            }
            transpose(&self.packed, &mut out.packed[c][r0..r0 + rows], w, c);
            if let Some(src) = &self.albedo {
                transpose(src, &mut out.albedo[c][r0..r0 + rows], w, c);
            }
            if let Some(src) = &self.coverage {
                transpose(src, &mut out.coverage[c][r0..r0 + rows], w, c);
            }
            if let Some(src) = &self.normal {
                transpose(src, &mut out.normal[c][r0..r0 + rows], w, c);
            }
            if let Some(src) = &self.depth {
                transpose(src, &mut out.depth[c][r0..r0 + rows], w, c);
            }
        }
        // Cleared row by row (contiguous) for the next block.
        for k in 0..rows {
            self.packed[k * w + lo..k * w + hi].fill(0);
            if let Some(a) = &mut self.albedo {
                a[k * w + lo..k * w + hi].fill([0.0; 4]);
            }
            if let Some(f) = &mut self.coverage {
                f[k * w + lo..k * w + hi].fill(false);
            }
            if let Some(n) = &mut self.normal {
                n[k * w + lo..k * w + hi].fill([0.0; 3]);
            }
            if let Some(d) = &mut self.depth {
                d[k * w + lo..k * w + hi].fill(0.0);
            }
        }
        (self.lo, self.hi) = (self.w, 0);
    }
}

/// Column `c` of a row-major block with row stride `w` into `dst` (one element per row).
#[inline]
fn transpose<T: Copy>(src: &[T], dst: &mut [T], w: usize, c: usize) {
    for (d, s) in dst.iter_mut().zip(src[c..].iter().step_by(w)) {
        *d = *s;
    }
}

/// Fragments kept per target texel and source view; more are merged into the nearest one.
const FRAGMENTS: usize = 4;

/// The part of a warped source piece that falls into one target texel: its extent
/// [x0, x1) in target texel units, its coverage (length × density) and coverage-weighted
/// sums of depth, colour and normal.
#[derive(Clone, Copy, Default)]
struct Fragment {
    x0: f32,
    x1: f32,
    cov: f32,
    z: f32,
    c: [f32; 3],
    n: [f32; 3],
}

/// Per target texel of one row: coverage, premultiplied colour, mean normal and mean depth (texel widths; `f32::INFINITY` where empty), over columns lo..hi.
struct Resolved {
    /// How much of the texel some view sees as empty (blend only).
    empty: Vec<f32>,
    cov: Vec<f32>,
    col: Vec<[f32; 3]>,
    nrm: Vec<[f32; 3]>,
    z: Vec<f32>,
    lo: usize,
    hi: usize,
}

impl Resolved {
    fn new(w: usize) -> Self {
        Resolved {
            empty: vec![0.0; w],
            cov: vec![0.0; w],
            col: vec![[0.0; 3]; w],
            nrm: vec![[0.0; 3]; w],
            z: vec![f32::INFINITY; w],
            lo: 0,
            hi: 0,
        }
    }

    fn clear(&mut self, lo: usize, hi: usize) {
        self.cov[lo..hi].fill(0.0);
        self.z[lo..hi].fill(f32::INFINITY);
        (self.lo, self.hi) = (lo, hi);
    }
}

/// A covered source texel of the current row: its covered part [a, b) of [c, c + 1) (source
/// texel units) with its density (coverage per length), the centre m of that part, depth d
/// (texel widths), colour and normal.
#[derive(Clone, Copy)]
struct Sample {
    col: usize,
    a: f32,
    b: f32,
    dens: f32,
    m: f32,
    d: f32,
    c: [f32; 3],
    n: [f32; 3],
}

impl Sample {
    /// An unused slot.
    const CLEAR: Sample = Sample { col: 0, a: 0.0, b: 0.0, dens: 0.0, m: 0.0, d: 0.0, c: [0.0; 3], n: [0.0; 3] };
}

/// Steepest depth slope (texel widths per texel) taken from a normal: a surface seen edge-on.
const MAX_NORMAL_SLOPE: f32 = 32.0;

/// The warp of one source view into the in-between view, row by row.
/// `N`: whether the fragments sum their normals (see `warp_rows`).
struct RowWarp<'a, const N: bool> {
    view: &'a View,
    depth: &'a [f32],
    normal: Option<&'a [[f32; 3]]>,
    weight: f32,
    sin: f32,
    cos: f32,
    /// r(φ_k) and d(φ_k) in (x, z): the source view's axes, for the normals.
    axes: [f32; 4],
    half: f32,
    scale: f32,
    /// The covered texels of each row of the current block: row k's first `counts[k]` of
    /// the `w` slots from `k·w`.
    block: Vec<Sample>,
    counts: [usize; BLOCK],
    frags: Vec<Fragment>,
    count: Vec<u8>,
    /// The running fragment (of texel `cur_j`, `usize::MAX` when none).
    cur: Fragment,
    cur_j: usize,
    /// Coverage of the current texel in the running fragment whose colour and normal are
    /// not yet added.
    pend: f32,
    /// Per target texel, how much of it this view sees as empty (through gaps of a row),
    /// and the texels written since it was last cleared (gaps are rare: most rows clear none).
    empty: Vec<f32>,
    empty_dirty: (usize, usize),
    /// Target columns with fragments this row.
    lo: usize,
    hi: usize,
    res: Resolved,
}

impl<'a, const N: bool> RowWarp<'a, N> {
    fn new(s: &Source<'a>, w: usize, scale: f32, with_normals: bool) -> Self {
        let depth = s.view.depth.as_deref().expect("warp_views needs a depth layer in every source");
        let (sin, cos) = s.delta.sin_cos();
        RowWarp {
            view: s.view,
            depth,
            normal: if with_normals { s.view.normal.as_deref() } else { None },
            weight: s.weight,
            sin: sin as f32,
            cos: cos as f32,
            axes: {
                let (s, c) = s.yaw.sin_cos();
                [c as f32, -s as f32, s as f32, c as f32]
            },
            half: w as f32 / 2.0,
            scale,
            block: vec![Sample::CLEAR; BLOCK * w],
            counts: [0; BLOCK],
            frags: vec![Fragment::default(); w * FRAGMENTS],
            count: vec![0; w],
            cur: Fragment::default(),
            cur_j: usize::MAX,
            pend: 0.0,
            empty: vec![0.0; w],
            empty_dirty: (w, 0),
            lo: w,
            hi: 0,
            res: Resolved::new(w),
        }
    }

    /// The target position x' and depth z' of the source point at s (texel units from the
    /// left edge) with depth d: s' = s·cos Δ + δ·sin Δ, δ' = −s·sin Δ + δ·cos Δ about the axis.
    #[inline]
    fn warp(&self, s: f32, d: f32) -> (f32, f32) {
        let u = s - self.half;
        (self.half + u * self.cos + d * self.sin, -u * self.sin + d * self.cos)
    }

    /// The depth slope dδ/ds along the row from a texel's normal: the row's tangent (ds, dδ)
    /// is normal to n, so dδ/ds = n·r / n·d, at most `MAX_NORMAL_SLOPE` steep.
    #[inline]
    fn normal_slope(&self, n: [f32; 3]) -> f32 {
        let nr = n[0] * self.axes[0] + n[2] * self.axes[1];
        let nd = n[0] * self.axes[2] + n[2] * self.axes[3];
        if nd * MAX_NORMAL_SLOPE > nr.abs() {
            nr / nd
        } else {
            MAX_NORMAL_SLOPE.copysign(nr)
        }
    }

    /// Gathers the covered texels of source rows r0..r0 + rows into the block's rows (in
    /// column order), reading each column's part of the block contiguously.
    fn load_block(&mut self, r0: usize, rows: usize) {
        let (v, w, h) = (self.view, self.view.width, self.view.height);
        self.counts = [0; BLOCK];
        for c in 0..w {
            let Some(sp) = v.spans[c] else { continue };
            let k0 = (sp.y1 as usize).max(r0) - r0;
            let k1 = (sp.y2 as usize + 1).min(r0 + rows).saturating_sub(r0);
            if k0 >= k1 {
                continue;
            }
            // The column's part of the block, sliced once (a bounds check a texel otherwise).
            let base = c * h + r0;
            let (albedo, depth) = (&v.albedo[base + k0..base + k1], &self.depth[base + k0..base + k1]);
            for (k, (p, &d)) in (k0..k1).zip(albedo.iter().zip(depth)) {
                if p[3] <= 0.0 {
                    continue;
                }
                let n = self.normal.map_or([0.0; 3], |nl| nl[base + k]);
                // A row holds at most w texels, one a column.
                let slot = k * w + self.counts[k];
                self.counts[k] += 1;
                let (a, b) = (c as f32, c as f32 + p[3].min(1.0));
                self.block[slot] = Sample {
                    col: c,
                    a,
                    b,
                    dens: 1.0,
                    // The centre as `gather` would place it (it moves only partly covered ones).
                    m: 0.5 * (a + b),
                    d: d * self.scale,
                    c: [p[0], p[1], p[2]],
                    n,
                };
            }
        }
    }

    /// Places the covered part of the partly covered texels of a row's covered texels.
    fn gather(samples: &mut [Sample]) {
        // A partly covered texel is an edge of its row's coverage when its neighbours differ
        // (a silhouette crossing the row: the covered part is a solid piece on the side of
        // the more covered neighbour), or an edge along the row when they are alike (the
        // whole texel at density α). In between, both: with e = |α_left − α_right|, the piece
        // is α + (1 − α)(1 − e) long at density α / length.
        let mut prev_alpha = 0.0;
        for j in 0..samples.len() {
            let s = samples[j];
            let alpha = s.b - s.a;
            let left = prev_alpha;
            prev_alpha = alpha;
            if alpha < 1.0 {
                let left = if j > 0 && samples[j - 1].col + 1 == s.col { left } else { 0.0 };
                let right = samples.get(j + 1).filter(|q| q.col == s.col + 1).map_or(0.0, |q| q.b - q.a);
                let e = (left - right).abs().min(1.0);
                let len = alpha + (1.0 - alpha) * (1.0 - e);
                let c = s.col as f32;
                let a = if left > right {
                    c
                } else if right > left {
                    c + 1.0 - len
                } else {
                    c + 0.5 - 0.5 * len
                };
                samples[j].a = a;
                samples[j].b = a + len;
                samples[j].dens = alpha / len;
                samples[j].m = 0.5 * (samples[j].a + samples[j].b);
            }
        }
    }

    /// Warps row `k` of the current block into this view's fragments and resolves them per
    /// target texel.
    fn warp_row(&mut self, k: usize, connect: f32) {
        for c in self.lo..self.hi {
            self.count[c] = 0;
        }
        (self.lo, self.hi) = (self.count.len(), 0);
        // The row's texels, out of the block while the row is warped (taken, not copied).
        let w = self.count.len();
        let mut block = std::mem::take(&mut self.block);
        let samples = &mut block[k * w..k * w + self.counts[k]];
        Self::gather(samples);
        let samples = &*samples;
        let (a, b) = self.empty_dirty;
        if a < b {
            self.empty[a..b].fill(0.0);
        }
        self.empty_dirty = (w, 0);
        let mut prev_xb = 0.0;
        let n = samples.len();
        // Depth slope from each texel to the next when they are joined (one surface).
        let mut to_next: Option<f32> = None;
        for j in 0..n {
            let s = &samples[j];
            let from_prev = to_next;
            to_next = samples.get(j + 1).and_then(|q| {
                (q.col == s.col + 1 && (s.d - q.d).abs() <= connect)
                    .then(|| ((q.d - s.d) / (q.m - s.m).max(1e-3)).clamp(-connect, connect))
            });
            // Depth slope towards each side: along the joined neighbour; on an unjoined side
            // (silhouette, depth step) the texel's own from its normal, else extrapolated from
            // the other side, else flat.
            // The texel's own slope is computed once, and only where it is used: an unjoined
            // side or a partly covered edge (below).
            let c = s.col as f32;
            let (edge_left, edge_right) = (s.a > c + 0.02, s.b < c + 0.98);
            let needed = from_prev.is_none() || to_next.is_none() || edge_left || edge_right;
            let slope = if needed { self.normal.map(|_| self.normal_slope(s.n)) } else { None };
            let own = |other: Option<f32>| slope.or(other).unwrap_or(0.0);
            let (mut left, mut right) =
                (from_prev.unwrap_or_else(|| own(to_next)), to_next.unwrap_or_else(|| own(from_prev)));
            // The outer side of a partly covered edge texel runs into a silhouette, where a
            // smooth surface turns edge-on: the chord to the neighbour is too flat there, the
            // texel's own normal knows better.
            if edge_left {
                left = slope.unwrap_or(left);
            } else if edge_right {
                right = slope.unwrap_or(right);
            }
            let da = s.d - left * (s.m - s.a);
            let db = s.d + right * (s.b - s.m);
            let gap = j > 0 && s.col > samples[j - 1].col + 1;
            let s = *s;
            let pa = self.warp(s.a, da);
            let pm = self.warp(s.m, s.d);
            let pb = self.warp(s.b, db);
            if (pm.0 - 0.5 * (pa.0 + pb.0)).abs() < 1e-3 {
                // No kink worth a second piece (the usual case inside a surface).
                self.piece(pa, pb, &s);
            } else {
                self.piece(pa, pm, &s);
                self.piece(pm, pb, &s);
            }
            self.commit(&s);
            // Empty texels between this texel and the previous one: the view sees through
            // there, so a hole of the morph that they cover is no crack.
            if gap {
                self.see_through(prev_xb, pa.0);
            }
            prev_xb = pb.0;
        }
        self.flush();
        self.resolve();
        self.block = block;
    }

    /// Records that this view sees empty space over the target interval [x0, x1).
    fn see_through(&mut self, x0: f32, x1: f32) {
        let w = self.empty.len();
        let j0 = x0.floor().max(0.0) as usize;
        let mut j = j0;
        while j < w && (j as f32) < x1 {
            self.empty[j] += (x1.min(j as f32 + 1.0) - x0.max(j as f32)).max(0.0);
            j += 1;
        }
        if j > j0 {
            self.empty_dirty = (self.empty_dirty.0.min(j0), self.empty_dirty.1.max(j));
        }
    }

    /// Splits the warped piece from `p0` to `p1` (x', z') into fragments per target texel;
    /// a piece whose order flips faces away from the in-between view and is dropped.
    #[inline(always)]
    fn piece(&mut self, (x0, z0): (f32, f32), (x1, z1): (f32, f32), s: &Sample) {
        let (a, b) = (x0.max(0.0), x1.min(self.count.len() as f32));
        if !(b > a && x1 > x0) {
            return;
        }
        // a ≥ 0, so the cast floors (through i32: a cheaper conversion than to usize).
        let j0 = a as i32 as usize;
        let end = (j0 + 1) as f32;
        if b <= end && a == x0 && b == x1 {
            // Within one target texel (the usual case).
            self.accumulate(j0, a, b, 0.5 * (z0 + z1), s);
            return;
        }
        let dz = (z1 - z0) / (x1 - x0);
        let (mut f0, mut j) = (a, j0);
        loop {
            let end = (j + 1) as f32;
            let f1 = b.min(end);
            if f1 > f0 {
                self.accumulate(j, f0, f1, z0 + dz * (0.5 * (f0 + f1) - x0), s);
            }
            if b <= end {
                break;
            }
            f0 = end;
            j += 1;
        }
    }

    /// Adds the fragment [x0, x1) of texel `j` to the running fragment when it continues it
    /// (the next piece of one surface in the same texel), else stores the running one.
    #[inline]
    fn accumulate(&mut self, j: usize, x0: f32, x1: f32, z: f32, s: &Sample) {
        let cov = (x1 - x0) * s.dens;
        if !(self.cur_j == j && (self.cur.x1 - x0).abs() <= 1e-4) {
            self.commit(s);
            self.flush();
            self.cur_j = j;
            self.cur = Fragment { x0, ..Fragment::default() };
        }
        self.pend += cov;
        let f = &mut self.cur;
        f.x1 = x1;
        f.cov += cov;
        f.z += z * cov;
    }

    /// Adds the colour and normal of texel `s` for its coverage `pend` in the running
    /// fragment (summed once per texel and fragment).
    #[inline]
    fn commit(&mut self, s: &Sample) {
        let (f, k) = (&mut self.cur, self.pend);
        for i in 0..3 {
            f.c[i] += s.c[i] * k;
            if N {
                f.n[i] += s.n[i] * k;
            }
        }
        self.pend = 0.0;
    }

    /// Stores the running fragment in its texel: merged with the last one there when they
    /// touch, else kept apart for the visibility test (beyond FRAGMENTS, merged into the one
    /// of the nearest depth).
    fn flush(&mut self) {
        let j = self.cur_j;
        if j == usize::MAX {
            return;
        }
        self.cur_j = usize::MAX;
        let g = self.cur;
        self.lo = self.lo.min(j);
        self.hi = self.hi.max(j + 1);
        let n = self.count[j] as usize;
        if n == 0 {
            // The texel's first fragment (the usual case): one index, not a slice of the slots.
            self.frags[j * FRAGMENTS] = g;
            self.count[j] = 1;
            return;
        }
        let slots = &mut self.frags[j * FRAGMENTS..(j + 1) * FRAGMENTS];
        let k = if (slots[n - 1].x1 - g.x0).abs() <= 1e-4 {
            n - 1
        } else if n < FRAGMENTS {
            slots[n] = g;
            self.count[j] += 1;
            return;
        } else {
            let z = g.z / g.cov;
            let gap = |f: &Fragment| (f.z / f.cov - z).abs();
            (1..FRAGMENTS).fold(0, |best, i| if gap(&slots[i]) < gap(&slots[best]) { i } else { best })
        };
        let f = &mut slots[k];
        f.x0 = f.x0.min(g.x0);
        f.x1 = f.x1.max(g.x1);
        f.cov += g.cov;
        f.z += g.z;
        for i in 0..3 {
            f.c[i] += g.c[i];
            if N {
                f.n[i] += g.n[i];
            }
        }
    }

    /// Per target texel: the fragments front to back, each counting only where no nearer one
    /// covers it (the nearer fragments' overlap with it times their mean density), summed
    /// into coverage, colour, normal and depth.
    fn resolve(&mut self) {
        let (lo, hi) = (self.lo, self.hi);
        if lo >= hi {
            // No fragment this row: the resolved row is empty (not the last row's).
            (self.res.lo, self.res.hi) = (0, 0);
            return;
        }
        self.res.clear(lo, hi);
        // Zipped over the texels lo..hi: one bounds check a slice, not a layer and a texel.
        let res = &mut self.res;
        let texels = self.count[lo..hi]
            .iter()
            .zip(self.frags[lo * FRAGMENTS..hi * FRAGMENTS].chunks_exact(FRAGMENTS))
            .zip(res.z[lo..hi].iter_mut().zip(&mut res.cov[lo..hi]))
            .zip(res.col[lo..hi].iter_mut().zip(&mut res.nrm[lo..hi]));
        for (((&n, frags), (rz, rcov)), (rcol, rnrm)) in texels {
            let (cov, col, nrm, z) = match n {
                0 => continue,
                1 => {
                    let f = &frags[0];
                    (f.cov, f.c, f.n, f.z)
                }
                _ => visible_sum::<N>(&frags[..n as usize]),
            };
            if cov > 0.0 {
                *rz = z / cov;
                *rcov = cov.min(1.0);
                let k = *rcov / cov;
                *rcol = [col[0] * k, col[1] * k, col[2] * k];
                // The coverage-weighted mean normal (its length kept, see `View::normal`).
                if N {
                    *rnrm = scale3(nrm, 1.0 / cov);
                }
            }
        }
    }
}

/// Coverage, colour, normal and depth sums of a target texel's fragments (more than one):
/// front to back, each counting only where no nearer one covers it (see `RowWarp::resolve`).
#[inline(never)]
fn visible_sum<const N: bool>(frags: &[Fragment]) -> (f32, [f32; 3], [f32; 3], f32) {
    let n = frags.len();
    let (mut cov, mut col, mut nrm, mut z) = (0.0f32, [0.0f32; 3], [0.0f32; 3], 0.0f32);
    let mut order = [0usize; FRAGMENTS];
    for (k, o) in order.iter_mut().enumerate().take(n) {
        *o = k;
    }
    let depth = |k: usize| frags[k].z / frags[k].cov;
    // Insertion sort by depth (stable: ties keep the order of arrival).
    for i in 1..n {
        let mut k = i;
        while k > 0 && depth(order[k]) < depth(order[k - 1]) {
            order.swap(k, k - 1);
            k -= 1;
        }
    }
    for (i, &k) in order[..n].iter().enumerate() {
        let f = &frags[k];
        let span = (f.x1 - f.x0).max(1e-12);
        let hidden: f32 = order[..i]
            .iter()
            .map(|&q| {
                let g = &frags[q];
                let overlap = (g.x1.min(f.x1) - g.x0.max(f.x0)).max(0.0);
                overlap * g.cov / (g.x1 - g.x0).max(1e-12)
            })
            .sum();
        let visible = (1.0 - hidden / span).clamp(0.0, 1.0);
        if visible > 0.0 {
            cov += f.cov * visible;
            z += f.z * visible;
            for i in 0..3 {
                col[i] += f.c[i] * visible;
                if N {
                    nrm[i] += f.n[i] * visible;
                }
            }
        }
    }
    (cov, col, nrm, z)
}

/// One view's sample of a target texel: coverage, premultiplied colour, mean normal, depth,
/// blend weight.
#[derive(Clone, Copy)]
struct Layer {
    cov: f32,
    col: [f32; 3],
    nrm: [f32; 3],
    z: f32,
    w: f32,
}

/// Blends the resolved rows of the views into `out` (over its columns lo..hi). Where two views see the
/// same surface (depths within `tol`), colour, normal and depth blend with the views'
/// weights and the coverage is the larger one (each view misses the silhouette on its far
/// side, so the union is the coverage); where one is nearer by more, it is composited over
/// the other; a view alone is taken as it is. A view's coverage counts with its presence
/// min(1, 2·weight), so that the morph tends to the reference view as the fraction tends to
/// 0 or 1 (no pop where `select` switches to the nearest view).
fn blend_views<const N: bool>(warps: &[RowWarp<N>], tol: f32, weights: &mut [f32], out: &mut Resolved) {
    let (lo, hi) = (out.lo, out.hi);
    // A view at a time over its texels, each folded into what the views before it left
    // (the same operations, in the same order, as a fold over the views a texel): `weights`
    // holds the folded weight, 0 where no view was taken yet (a view is taken only where
    // 2·weight·coverage > 0, and a fold's weight is a taken view's or the sum of two).
    weights[lo..hi].fill(0.0);
    for wp in warps {
        let r = &wp.res;
        let p = (2.0 * wp.weight).min(1.0);
        let (a, b) = (r.lo.max(lo), r.hi.min(hi));
        if a >= b {
            continue;
        }
        let views = r.cov[a..b].iter().zip(&r.col[a..b]).zip(&r.nrm[a..b]).zip(&r.z[a..b]);
        let acc = weights[a..b].iter_mut().zip(&mut out.cov[a..b]).zip(&mut out.col[a..b]);
        let acc = acc.zip(out.nrm[a..b].iter_mut().zip(&mut out.z[a..b]));
        for ((((&cov, col), nrm), &z), (((w, ocov), ocol), (onrm, oz))) in views.zip(acc) {
            if !(cov * p > 0.0) {
                continue;
            }
            let v = Layer { cov: p * cov, col: scale3(*col, p), nrm: if N { *nrm } else { [0.0; 3] }, z, w: wp.weight };
            let m = if *w == 0.0 {
                v
            } else {
                let onrm = if N { *onrm } else { [0.0; 3] };
                fold_layer::<N>(Layer { cov: *ocov, col: *ocol, nrm: onrm, z: *oz, w: *w }, v, tol)
            };
            (*w, *ocov, *ocol, *oz) = (m.w, m.cov, m.col, m.z);
            if N {
                *onrm = m.nrm;
            }
        }
    }
    // How much of each texel some view sees as empty.
    out.empty[lo..hi].fill(0.0);
    for wp in warps {
        for (e, &x) in out.empty[lo..hi].iter_mut().zip(&wp.empty[lo..hi]) {
            *e = e.max(x);
        }
    }
}

/// View `v`'s sample of a texel folded into `a`, the views' before it (see `blend_views`).
#[inline]
fn fold_layer<const N: bool>(a: Layer, v: Layer, tol: f32) -> Layer {
    if (v.z - a.z).abs() <= tol {
        // The same surface: straight colours blended by weight·coverage, union of
        // coverage.
        let (s0, s1) = (a.w * a.cov, v.w * v.cov);
        let total = s0 + s1;
        let cov = a.cov.max(v.cov);
        let mut col = [0.0; 3];
        let mut nrm = [0.0; 3];
        for k in 0..3 {
            col[k] = (a.w * a.col[k] + v.w * v.col[k]) / total * cov;
            if N {
                nrm[k] = (s0 * a.nrm[k] + s1 * v.nrm[k]) / total;
            }
        }
        Layer { cov, col, nrm, z: (s0 * a.z + s1 * v.z) / total, w: a.w + v.w }
    } else {
        // Different surfaces: the nearer over the farther.
        let (f, b) = if v.z < a.z { (v, a) } else { (a, v) };
        let t = 1.0 - f.cov;
        let sum = f.cov + t * b.cov;
        let mut col = [0.0; 3];
        let mut nrm = [0.0; 3];
        for k in 0..3 {
            col[k] = f.col[k] + t * b.col[k];
            if N {
                nrm[k] = (f.cov * f.nrm[k] + t * b.cov * b.nrm[k]) / sum;
            }
        }
        Layer { cov: sum.min(1.0), col, nrm, z: (f.cov * f.z + t * b.cov * b.z) / sum, w: f.w }
    }
}

#[inline]
fn scale3(a: [f32; 3], k: f32) -> [f32; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

/// Fills runs of at most `max` empty columns between two covered ones: by linear
/// interpolation when their depths differ by at most `slope` texel widths per column (a
/// crack in one surface), else from the farther one (a disocclusion neither view sees).
fn fill_holes<const N: bool>(row: &mut Resolved, max: usize, slope: f32) {
    if max == 0 {
        return;
    }
    let (lo, hi) = (row.lo, row.hi);
    let mut c = lo;
    while c < hi {
        if row.cov[c] > 0.0 {
            c += 1;
            continue;
        }
        let start = c;
        while c < hi && row.cov[c] <= 0.0 {
            c += 1;
        }
        let len = c - start;
        if start == lo || c == hi || len > max || row.empty[start..c].iter().any(|&e| e >= 0.5) {
            continue;
        }
        let (l, r) = (start - 1, c);
        let smooth = (row.z[l] - row.z[r]).abs() <= slope * (len + 1) as f32;
        for i in start..c {
            let t = if smooth {
                (i - l) as f32 / (len + 1) as f32
            } else if row.z[r] > row.z[l] {
                1.0
            } else {
                0.0
            };
            row.z[i] = row.z[l] + (row.z[r] - row.z[l]) * t;
            row.cov[i] = row.cov[l] + (row.cov[r] - row.cov[l]) * t;
            row.col[i] = lerp3(row.col[l], row.col[r], t);
            if N {
                row.nrm[i] = lerp3(row.nrm[l], row.nrm[r], t);
            }
        }
    }
}

#[inline]
fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// `n` shortened to length 1 if longer (a mean normal is at most unit long).
#[inline]
fn clamp_unit(n: [f32; 3]) -> [f32; 3] {
    let len2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    if len2 > 1.0 {
        scale3(n, 1.0 / len2.sqrt())
    } else {
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn between_reference_views() {
        let b = Between::of(std::f64::consts::TAU * 2.25 / 16.0, 16);
        assert_eq!((b.k0, b.k1), (2, 3));
        assert!((b.frac - 0.25).abs() < 1e-5);
        assert_eq!(b.nearest(), 2);
        let w = Between::of(-0.01, 16);
        assert_eq!((w.k0, w.k1), (15, 0));
        assert_eq!(w.nearest(), 0);
    }

    /// A view `w` texels wide, one row, with the given (alpha, depth) per column.
    fn row_view(texels: &[(f32, f32)]) -> View {
        let albedo: Vec<[f32; 4]> = texels.iter().map(|&(a, _)| [0.5, 0.25, 0.125, a]).collect();
        let depth: Vec<f32> = texels.iter().map(|&(_, d)| d).collect();
        View::from_rows(texels.len(), 1, &albedo, None, Some(&depth))
    }

    #[test]
    fn zero_rotation_warp_is_the_identity() {
        let v = row_view(&[(0.0, 0.0), (0.5, 0.1), (1.0, 0.0), (1.0, -0.2), (0.0, 0.0)]);
        let src = [Source { view: &v, yaw: 0.0, delta: 0.0, weight: 1.0 }];
        let out = warp_views(&src, 1.0, &MorphParams::default());
        for (a, b) in out.albedo.iter().zip(&v.albedo) {
            let n = if b[3] > 0.0 { 4 } else { 0 };
            assert_eq!(a[3], b[3]);
            for k in 0..n {
                assert!((a[k] - b[k]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
        for (a, b) in out.depth.unwrap().iter().zip(v.depth.as_ref().unwrap()) {
            assert!((a - b).abs() < 0.05, "{a} vs {b}");
        }
    }

    #[test]
    fn a_plane_at_depth_shifts_by_depth_times_sin() {
        // A fronto-parallel strip at depth δ = 2 texel widths (radius 5 → 10 texels, 1 per
        // unit): turning by Δ moves it by δ·sin Δ; take sin Δ = 0.5 → one texel right.
        let mut t = vec![(0.0, 0.0); 10];
        for x in t.iter_mut().take(6).skip(3) {
            *x = (1.0, 2.0);
        }
        let v = row_view(&t);
        let d = 0.5f64.asin();
        let out = warp_views(&[Source { view: &v, yaw: 0.0, delta: d, weight: 1.0 }], 5.0, &MorphParams::default());
        let cov: Vec<bool> = out.albedo.iter().map(|p| p[3] > 0.0).collect();
        // Centres 3.5..5.5 at s = −1.5..0.5 → s' = s·0.866 + 1 = −0.30..1.43 → x' = 4.70..6.43,
        // the half footprints reach 4.27..6.86: centres 4.5, 5.5, 6.5.
        assert_eq!(cov, [false, false, false, false, true, true, true, false, false, false]);
    }

    #[test]
    fn degenerate_views_warp_without_panic() {
        let p = MorphParams::default();
        // One texel, covered or not; an empty row; turns up to a quarter circle (2 views)
        // and beyond.
        for texels in [vec![(1.0, 0.0)], vec![(0.0, 0.0)], vec![(0.3, 0.4)], vec![(0.0, 0.0); 7]] {
            let v = row_view(&texels);
            for delta in [0.0, 0.3, -0.3, std::f64::consts::FRAC_PI_2, 2.0, -3.1] {
                let src = [
                    Source { view: &v, yaw: 0.0, delta, weight: 0.5 },
                    Source { view: &v, yaw: 1.0, delta: -delta, weight: 0.5 },
                ];
                let out = warp_views(&src, 1.0, &p);
                assert_eq!((out.width, out.height), (v.width, v.height));
                assert!(out.albedo.iter().flatten().all(|c| c.is_finite() && (0.0..=1.0).contains(c)));
                assert!(out.depth.unwrap().iter().all(|d| d.is_finite()));
            }
        }
        // A huge support radius (depths tiny in texels) and a tiny one (depths huge).
        let v = row_view(&[(1.0, 0.5), (1.0, -0.5), (0.5, 0.0)]);
        for radius in [1e-6, 1e6] {
            let out = warp_views(&[Source { view: &v, yaw: 0.0, delta: 0.2, weight: 1.0 }], radius, &p);
            assert!(out.albedo.iter().flatten().all(|c| c.is_finite()));
        }
    }

    /// A 40 × 70 blob with a tilted normal field and a depth bump; with `faint`, a ring of
    /// texels round it covered by alpha 0.001 (which packs to an alpha byte of 0).
    fn blob(faint: bool) -> View {
        let (w, h) = (40, 70);
        let mut albedo = vec![[0.0; 4]; w * h];
        let mut normal = vec![[0.0, 0.0, 1.0]; w * h];
        let mut depth = vec![0.0; w * h];
        for r in 0..h {
            for c in 0..w {
                let (x, y) = (c as f32 - 19.5, r as f32 - 34.5);
                let e = x * x / 300.0 + y * y / 1000.0;
                let alpha = if e < 1.0 {
                    1.0
                } else if faint && e < 1.2 {
                    0.001
                } else {
                    continue;
                };
                let i = r * w + c;
                albedo[i] = [0.2 + c as f32 / 80.0, 0.5, 0.9 - r as f32 / 140.0, alpha];
                normal[i] = [x / 40.0, 0.0, (1.0 - x * x / 1600.0).max(0.0).sqrt()];
                depth[i] = 3.0 - x * x / 200.0;
            }
        }
        View::from_rows(w, h, &albedo, Some(&normal), Some(&depth))
    }

    /// `v` seen from two yaws, the in-between view 0.2 from the first.
    fn two_sources(v: &View) -> [Source<'_>; 2] {
        [Source { view: v, yaw: 0.0, delta: 0.2, weight: 0.6 }, Source { view: v, yaw: 0.5, delta: -0.3, weight: 0.4 }]
    }

    #[test]
    fn a_morph_without_layers_has_the_same_albedo() {
        // The blob warped by two views (rows in more than one block): leaving the layers out
        // changes nothing else.
        let v = blob(false);
        let (w, h) = (v.width, v.height);
        let src = two_sources(&v);
        let full = warp_views(&src, 20.0, &MorphParams::default());
        let bare = warp_views(&src, 20.0, &MorphParams { layers: false, ..MorphParams::default() });
        assert!(full.normal.is_some() && full.depth.is_some());
        assert!(bare.normal.is_none() && bare.depth.is_none());
        assert!(full.albedo.iter().any(|a| a[3] > 0.0));
        // The packed albedo, spans and solid runs, made as the rows were written, are those
        // of the f32 albedo.
        let mut again = full.clone();
        again.compute_spans();
        assert!(again.packed == full.packed && again.spans == full.spans && again.solid == full.solid);
        assert!(full.spans.iter().flatten().count() > 10 && full.solid.iter().flatten().count() > 10);
        // What the frame keeps of it: the packed albedo the compositor reads, and its spans.
        assert!(bare.albedo.is_empty());
        let kept = packed_only(bare);
        assert!(kept.albedo.is_empty() && kept.normal.is_none() && kept.depth.is_none());
        assert!(kept.packed == full.packed && kept.spans == full.spans && kept.solid == full.solid);
        assert!(full.heap_bytes() >= 36 * w * h && kept.heap_bytes() < 5 * w * h, "{}", full.heap_bytes());
    }

    #[test]
    fn a_morph_without_its_albedo_keeps_the_coverage_and_every_other_layer() {
        // The faint-ringed blob warped by two views: without the f32 albedo, the flags are its
        // alpha's test to the texel, also where the packed alpha is 0; the rest is unchanged.
        let v = blob(true);
        let (w, h) = (v.width, v.height);
        let src = two_sources(&v);
        let full = warp_views(&src, 20.0, &MorphParams::default());
        let lean = warp_views(&src, 20.0, &MorphParams { albedo: false, ..MorphParams::default() });
        assert!(lean.albedo.is_empty() && full.coverage.is_empty());
        let want: Vec<bool> = full.albedo.iter().map(|a| a[3] > 0.0).collect();
        assert_eq!(lean.coverage, want);
        assert!((0..w * h).all(|i| lean.is_covered(i) == full.is_covered(i)));
        let faint = (0..w * h).filter(|&i| want[i] && full.packed[i] >> 24 == 0).count();
        assert!(faint > 10, "covered texels of packed alpha 0: {faint}");
        assert!(lean.packed == full.packed && lean.spans == full.spans && lean.solid == full.solid);
        assert!(lean.normal == full.normal && lean.depth == full.depth);
        assert!(lean.heap_bytes() < 22 * w * h, "{}", lean.heap_bytes());
        // A cross-dissolve (views without depth) loses its albedo the same way.
        let dissolved = cross_dissolve(&v, &v, 0.5);
        let flags: Vec<bool> = dissolved.albedo.iter().map(|a| a[3] > 0.0).collect();
        let lean = without_albedo(dissolved.clone());
        assert!(lean.albedo.is_empty() && lean.coverage == flags && lean.packed == dissolved.packed);
        assert_eq!(without_albedo(lean.clone()).coverage, flags);
    }

    #[test]
    fn a_row_one_view_leaves_empty_takes_nothing_of_the_row_before() {
        // View a covers all of the top row and none of the bottom one; view b only column 2
        // of the bottom row. Rows are warped from the bottom (view row 0) up: the morph's top
        // row is a's alone, with nothing of b's fragments of the row before.
        let (red, blue) = ([0.9, 0.1, 0.1, 1.0], [0.1, 0.1, 0.9, 1.0]);
        let mut a = vec![[0.0; 4]; 8];
        a[..4].fill(red);
        let mut b = vec![[0.0; 4]; 8];
        b[4 + 2] = blue;
        let (va, vb) =
            (View::from_rows(4, 2, &a, None, Some(&[0.0; 8])), View::from_rows(4, 2, &b, None, Some(&[0.0; 8])));
        let src = [
            Source { view: &va, yaw: 0.0, delta: 0.0, weight: 0.5 },
            Source { view: &vb, yaw: 0.0, delta: 0.0, weight: 0.5 },
        ];
        let out = warp_views(&src, 2.0, &MorphParams::default());
        let near = |p: [f32; 4], q: [f32; 4]| p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-6);
        let (top, bottom) = (1, 0);
        for c in 0..4 {
            assert!(near(out.albedo[out.idx(c, top)], red), "top row, column {c}: {:?}", out.albedo[out.idx(c, top)]);
        }
        assert!(near(out.albedo[out.idx(2, bottom)], blue), "{:?}", out.albedo[out.idx(2, bottom)]);
        assert_eq!(out.albedo[out.idx(1, bottom)][3], 0.0);
    }

    #[test]
    fn cross_dissolve_blends_premultiplied() {
        let a = row_view(&[(1.0, 0.0), (0.0, 0.0)]);
        let b = row_view(&[(0.0, 0.0), (1.0, 0.0)]);
        let m = cross_dissolve(&a, &b, 0.25);
        assert!((m.albedo[0][3] - 0.75).abs() < 1e-6 && (m.albedo[1][3] - 0.25).abs() < 1e-6);
        assert!((m.albedo[0][0] - 0.5).abs() < 1e-6, "straight colour is kept");
    }
}
