//! Composite stage: draws prepared sprites into a column-major frame, front to back.
//!
//! Input: one screen column of a strip's buffer (top row first, premultiplied
//! sRGB-encoded RGBA in f32), a sprite's billboard, view and shader. Output: the sprite's
//! texels composited *under* what is already there (front to back), skipping transparent runs
//! through the per-column spans and, optionally, pixels that are already opaque.

use crate::asset::View;
use crate::background::OPAQUE;
use crate::camera::Projection;
use crate::color::{encode_fast, linear_to_srgb_table, srgb8_to_linear_table, unpack_texel, ENCODE_STEPS};
use crate::cull::Billboard;
use crate::shade::Shader;

/// What a sprite needs to be drawn: its billboard and the view it shows.
pub struct DrawSprite<'a> {
    pub billboard: Billboard,
    pub view: &'a View,
}

/// How screen column `x` samples a sprite's view: the view column, the screen rows
/// `[first, end)` whose centres fall on the column's span, and the texel row of each. The
/// compositor and the occlusion record both use it, so that they agree to the bit.
#[derive(Clone, Copy, Debug)]
pub struct ColumnMap {
    /// The view column.
    pub c: usize,
    pub first: usize,
    pub end: usize,
    /// Texel row coordinate at row `first`, and its step per row down.
    r0: f32,
    dr: f32,
    /// The span's rows.
    lo: usize,
    hi: usize,
}

impl ColumnMap {
    /// The map of column `x` of a frame `h` rows high, or `None` when the column shows none
    /// of the view.
    #[inline]
    pub fn new(proj: &Projection, billboard: &Billboard, view: &View, x: u32, h: usize) -> Option<ColumnMap> {
        let hit = billboard.hit(proj, x)?;
        let c = ((hit.u * view.width as f64) as usize).min(view.width - 1);
        let span = view.spans[c]?;
        let px_h = hit.y_bottom - hit.y_top;
        if !(px_h > 0.0) {
            return None;
        }
        let rows_per_px = view.height as f64 / px_h;
        // Screen rows whose centre falls on the span's texel rows y1..=y2.
        let y_lo = hit.y_bottom - (span.y2 + 1) as f64 / rows_per_px;
        let y_hi = hit.y_bottom - span.y1 as f64 / rows_per_px;
        let first = (y_lo - 0.5).ceil().max(0.0);
        let end = (y_hi - 0.5).ceil().min(h as f64);
        if !(first < end) {
            return None;
        }
        // Texel row of screen row i: (y_bottom − (i + ½))·rows_per_px, in f32 relative to the
        // first row (the offsets stay small, so f32 is exact enough).
        let r0 = ((hit.y_bottom - (first + 0.5)) * rows_per_px) as f32;
        let (lo, hi) = (span.y1 as usize, span.y2 as usize);
        Some(ColumnMap { c, first: first as usize, end: end as usize, r0, dr: rows_per_px as f32, lo, hi })
    }

    /// The texel row that row `first + k` samples: non-increasing in `k`.
    #[inline]
    pub fn texel_row_at(&self, k: usize) -> usize {
        ((self.r0 - k as f32 * self.dr).max(0.0) as usize).clamp(self.lo, self.hi)
    }

    /// The rows `[a, b)` of `[first, end)` whose texel rows lie in `lo..=hi` (a run: the
    /// texel row only falls down the column), found by bisection.
    pub fn rows_sampling(&self, lo: usize, hi: usize) -> (usize, usize) {
        let n = self.end - self.first;
        // The first k whose texel row is at most hi, and the first whose is below lo.
        let a = partition(n, |k| self.texel_row_at(k) > hi);
        let b = partition(n, |k| self.texel_row_at(k) >= lo);
        (self.first + a, self.first + b.max(a))
    }
}

/// The first `k` in `0..n` for which `pred` is false (`pred` true then false).
fn partition(n: usize, pred: impl Fn(usize) -> bool) -> usize {
    let (mut lo, mut hi) = (0, n);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Per-strip scratch for one shader's column type.
pub struct ColumnDrawer<C> {
    col: C,
    table: &'static [f32; ENCODE_STEPS + 1],
    decode: &'static [f32; 256],
    /// Skip pixels that are already opaque (front-to-back early out).
    pub occlusion: bool,
    /// The pixels of the current column to shade: offset from the first row, texel row,
    /// texel, and the shaded colour.
    at: Vec<u32>,
    rows: Vec<u32>,
    texels: Vec<[f32; 4]>,
    rgb: Vec<[f32; 3]>,
}

impl<C: Default> ColumnDrawer<C> {
    /// A drawer with fresh scratch.
    pub fn new(occlusion: bool) -> Self {
        ColumnDrawer {
            col: C::default(),
            table: linear_to_srgb_table(),
            decode: srgb8_to_linear_table(),
            occlusion,
            at: Vec::new(),
            rows: Vec::new(),
            texels: Vec::new(),
            rgb: Vec::new(),
        }
    }

    /// Draws screen column `x` of `sprite` into `accum` (the column, top row first); returns
    /// the rows `[first, end)` it may have composited into, if any.
    #[inline]
    pub fn draw<S: Shader<Column = C>>(
        &mut self,
        proj: &Projection,
        sprite: &DrawSprite,
        shader: &S,
        x: u32,
        accum: &mut [[f32; 4]],
    ) -> Option<(usize, usize)> {
        let map = ColumnMap::new(proj, &sprite.billboard, sprite.view, x, accum.len())?;
        let view = sprite.view;
        let (mut first, mut end) = (map.first, map.end);
        if self.occlusion {
            // Only the rows from the first to the last pixel not yet opaque; none: the column
            // is hidden and needs no shading set-up at all.
            let open = |p: &[f32; 4]| p[3] < OPAQUE;
            let a = accum[first..end].iter().position(open)?;
            let b = accum[first..end].iter().rposition(open).unwrap_or(a);
            (first, end) = (first + a, first + b + 1);
        }
        let c = map.c;
        shader.column(c, &mut self.col);
        let column = &view.packed[c * view.height..(c + 1) * view.height];
        let skip = first - map.first;
        // In three phases, each a simple loop: the pixels to shade (not yet opaque, texel
        // covered), their shading (vectorised by the shader), their compositing.
        let n = end - first;
        let (at, rows, texels) = (&mut self.at, &mut self.rows, &mut self.texels);
        // Sized for every row, filled up to `m` (no growth checks in the loop).
        at.resize(n, 0);
        rows.resize(n, 0);
        texels.resize(n, [0.0; 4]);
        let mut m = 0;
        for (k, px) in accum[first..end].iter().enumerate() {
            if self.occlusion && px[3] >= OPAQUE {
                continue;
            }
            let r = map.texel_row_at(skip + k);
            let packed = column[r];
            if packed >> 24 == 0 {
                continue;
            }
            let texel = unpack_texel(self.decode, packed);
            (at[m], rows[m], texels[m]) = (k as u32, r as u32, texel);
            m += 1;
        }
        let (at, rows, texels) = (&at[..m], &rows[..m], &texels[..m]);
        self.rgb.resize(m, [0.0; 3]);
        shader.pixels(&self.col, rows, texels, &mut self.rgb);
        let accum = &mut accum[first..end];
        for ((&k, texel), rgb) in at.iter().zip(texels.iter()).zip(&self.rgb) {
            let px = &mut accum[k as usize];
            let w = (1.0 - px[3]) * texel[3];
            px[0] += w * encode_fast(self.table, rgb[0]);
            px[1] += w * encode_fast(self.table, rgb[1]);
            px[2] += w * encode_fast(self.table, rgb[2]);
            px[3] += w;
        }
        Some((first, end))
    }
}
