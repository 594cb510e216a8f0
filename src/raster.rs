//! Composite stage: draws prepared sprites into a strip of columns, front to back.
//!
//! Input: one screen column of a strip's buffer (top row first, its pixels a stride apart,
//! premultiplied sRGB-encoded RGBA in f32), a sprite's billboard, view and shader. Output:
//! the sprite's texels composited *under* what is already there (front to back), skipping
//! transparent runs through the per-column spans and, optionally, pixels that are already
//! opaque (found 64 rows at a time from the column's opaque bits, `rowbits`).

use crate::asset::{Span, View};
use crate::background::OPAQUE;
use crate::camera::Projection;
use crate::color::{encode_run, srgb8_to_linear_table, unpack_texel};
use crate::cull::Billboard;
use crate::num::floor_index;
use crate::rowbits;
use crate::shade::Shader;
use glam::Vec4;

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
    /// of the view. With `spans` false, the map covers every row of the view column, its
    /// transparent rows too (the cost of drawing without the spans, to measure them).
    #[inline(always)]
    pub fn new(
        proj: &Projection,
        billboard: &Billboard,
        view: &View,
        x: u32,
        h: usize,
        spans: bool,
    ) -> Option<ColumnMap> {
        let hit = billboard.hit(proj, x)?;
        let c = ((hit.u * view.width as f64) as usize).min(view.width - 1);
        let span = if spans { view.spans[c]? } else { Span { y1: 0, y2: view.height.checked_sub(1)? as u32 } };
        let px_h = hit.y_bottom - hit.y_top;
        if !(px_h > 0.0) {
            return None;
        }
        // Two divisions that do not wait for each other.
        let rows_per_px = view.height as f64 / px_h;
        let px_per_row = px_h / view.height as f64;
        // Screen rows whose centre falls on the span's texel rows y1..=y2.
        let y_lo = hit.y_bottom - (span.y2 + 1) as f64 * px_per_row;
        let y_hi = hit.y_bottom - span.y1 as f64 * px_per_row;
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
        // k through u32: one instruction (usize takes several); the floor in float
        // operations (`num`), the same value as the saturating cast.
        (floor_index(self.r0 - k as u32 as f32 * self.dr, self.hi as f32) as usize).max(self.lo)
    }

    /// `texel_row_at(k0 + i)` for each `i` of `out`, in one plain loop that vectorises (the
    /// same operations a lane; k through i32, whose conversion is one vector instruction and
    /// gives the same float as u32's for any row).
    #[inline(always)]
    pub fn texel_rows(&self, k0: usize, out: &mut [u32]) {
        let (r0, dr, hi, lo) = (self.r0, self.dr, self.hi as f32, self.lo as u32);
        let k0 = k0 as i32;
        for (i, o) in out.iter_mut().enumerate() {
            *o = floor_index(r0 - (k0 + i as i32) as f32 * dr, hi).max(lo);
        }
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

/// The rows `ys` of a column to shade whose texels are covered (texel row of row `y`:
/// `texrows[y - first]`), appended from `m` to the drawer's screen rows, texel rows and
/// texels; returns the new `m`.
#[inline(always)]
fn gather_rows(
    ys: std::ops::Range<usize>,
    (texrows, first): (&[u32], usize),
    column: &[u32],
    decode: &[f32; 256],
    (at, rows, texels): (&mut [u32], &mut [u32], &mut [[f32; 4]]),
    mut m: usize,
) -> usize {
    for (y, &r) in ys.clone().zip(&texrows[ys.start - first..ys.end - first]) {
        let packed = column[r as usize];
        if packed >> 24 != 0 {
            (at[m], rows[m], texels[m]) = (y as u32, r, unpack_texel(decode, packed));
            m += 1;
        }
    }
    m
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
    decode: &'static [f32; 256],
    /// Skip pixels that are already opaque (front-to-back early out).
    pub occlusion: bool,
    /// Walk only the view column's span (`RenderOptions::spans`).
    pub spans: bool,
    /// One column set-up and one vectorised run per column (`RenderOptions::hoist`).
    pub hoist: bool,
    /// The pixels of the current column to shade: screen row, texel row, texel, and the
    /// shaded colour.
    at: Vec<u32>,
    rows: Vec<u32>,
    texels: Vec<[f32; 4]>,
    rgb: Vec<[f32; 3]>,
    /// The texel row of every row of the column's range (`ColumnMap::texel_rows`).
    texrows: Vec<u32>,
}

impl<C: Default> ColumnDrawer<C> {
    /// A drawer with fresh scratch, every skip on but `occlusion` as given.
    pub fn new(occlusion: bool) -> Self {
        ColumnDrawer {
            col: C::default(),
            decode: srgb8_to_linear_table(),
            occlusion,
            spans: true,
            hoist: true,
            at: Vec::new(),
            rows: Vec::new(),
            texels: Vec::new(),
            rgb: Vec::new(),
            texrows: Vec::new(),
        }
    }

    /// Draws screen column `x` of `sprite` into `accum` (the column, top row first: row `y`
    /// is `accum[y * stride]`), whose opaque rows are the set bits of `opaque` (kept up to
    /// date here); returns the rows `[first, end)` it may have composited into, if any.
    #[inline(always)]
    pub fn draw<S: Shader<Column = C>>(
        &mut self,
        proj: &Projection,
        sprite: &DrawSprite,
        shader: &S,
        x: u32,
        (accum, stride): (&mut [[f32; 4]], usize),
        opaque: &mut [u64],
    ) -> Option<(usize, usize)> {
        let h = accum.len().div_ceil(stride);
        let map = ColumnMap::new(proj, &sprite.billboard, sprite.view, x, h, self.spans)?;
        let view = sprite.view;
        let (mut first, mut end) = (map.first, map.end);
        if self.occlusion {
            // Only the rows from the first to the last pixel not yet opaque; none: the column
            // is hidden and needs no shading set-up at all.
            let a = rowbits::first_clear(opaque, first, end)?;
            let b = rowbits::last_clear(opaque, first, end).unwrap_or(a);
            (first, end) = (a, b + 1);
        }
        let c = map.c;
        shader.column(c, &mut self.col);
        let column = &view.packed[c * view.height..(c + 1) * view.height];
        // Touch each cache line of the texel rows the column samples first: independent
        // loads that the core overlaps, so that a column's misses cost about one memory
        // latency rather than one per line (the gather loop below finds each line late).
        let (r_top, r_bottom) = (map.texel_row_at(first - map.first), map.texel_row_at(end - 1 - map.first));
        let touched = (r_bottom..=r_top).step_by(16).fold(0, |acc, r| acc | column[r]);
        std::hint::black_box(touched);
        // In four phases, each a simple loop: the pixels to shade (not yet opaque, by the
        // runs of clear bits, which reads no pixel: in a row-major strip each pixel of a
        // column is on a cache line of its own; texel covered), their shading (vectorised by
        // the shader), their encoding, their compositing.
        let n = end - first;
        let (at, rows, texels) = (&mut self.at, &mut self.rows, &mut self.texels);
        // Sized for every row, filled up to `m` (no growth checks in the loop).
        at.resize(n, 0);
        rows.resize(n, 0);
        texels.resize(n, [0.0; 4]);
        // The texel rows first, for the whole range at once (vectorised), so that the gather
        // below is only loads, a test and stores.
        self.texrows.resize(n, 0);
        map.texel_rows(first - map.first, &mut self.texrows);
        let texrows = (&self.texrows[..], first);
        // Plain loops, not a closure: they must inline into a dispatched clone (`frame`).
        let decode = self.decode;
        let mut m = 0;
        if self.occlusion {
            for (a, b) in rowbits::clear_runs(opaque, first, end) {
                m = gather_rows(a..b, texrows, column, decode, (at, rows, texels), m);
            }
        } else {
            m = gather_rows(first..end, texrows, column, decode, (at, rows, texels), m);
        }
        let (at, texels) = (&at[..m], &texels[..m]);
        self.rgb.resize(m, [0.0; 3]);
        if self.hoist {
            shader.pixels(&self.col, &rows[..m], texels, &mut self.rgb);
        } else {
            // The column's set-up again for each pixel, and the pixel shaded alone (`pixel`
            // gives the bits `pixels` gives): what the hoisting saves.
            for ((&r, &texel), rgb) in rows[..m].iter().zip(texels).zip(&mut self.rgb) {
                shader.column(c, &mut self.col);
                *rgb = shader.pixel(&self.col, r as usize, texel);
            }
        }
        // Encoded in one flat loop, which vectorises; composited on the encoded values.
        encode_run(self.rgb.as_flattened_mut());
        // The opaque bits of the current word gather in a register (the rows only go down
        // the column), stored once a word: setting them in memory pixel by pixel chained
        // every pixel's store to the next one's load of the same word.
        let (mut word, mut bits) = (first / 64, 0u64);
        for ((&y, texel), rgb) in at.iter().zip(texels.iter()).zip(&self.rgb) {
            let y = y as usize;
            let px = &mut accum[y * stride];
            // In glam's four lanes (one SSE operation each): p + w·(r, g, b, 1) is, lane by
            // lane, the sums p_k + w·rgb_k and p_a + w of a channel at a time, to the bit.
            let p = Vec4::from_array(*px);
            let w = (1.0 - p.w) * texel[3];
            let q = p + Vec4::splat(w) * Vec4::new(rgb[0], rgb[1], rgb[2], 1.0);
            *px = q.to_array();
            if y / 64 != word {
                opaque[word] |= bits;
                (word, bits) = (y / 64, 0);
            }
            bits |= ((q.w >= OPAQUE) as u64) << (y % 64);
        }
        opaque[word] |= bits;
        Some((first, end))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorised texel rows are `texel_row_at`'s, row for row, for maps that magnify,
    /// minify, start below the span or run past it.
    #[test]
    fn texel_rows_are_texel_row_at() {
        let maps = [(511.7, 0.37, 0, 511), (300.2, 2.9, 40, 260), (12.0, 0.01, 3, 9), (1e4, 1.3, 0, 7000)];
        for (r0, dr, lo, hi) in maps {
            let map = ColumnMap { c: 0, first: 10, end: 700, r0, dr, lo, hi };
            for k0 in [0, 1, 7, 333] {
                let mut out = vec![0; 690 - k0];
                map.texel_rows(k0, &mut out);
                for (i, &r) in out.iter().enumerate() {
                    assert_eq!(r as usize, map.texel_row_at(k0 + i), "r0 {r0} dr {dr} k {}", k0 + i);
                }
            }
        }
    }
}
