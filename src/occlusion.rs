//! Occlusion stage: sprites that nearer sprites already hide are skipped before any work.
//!
//! Input: the sprites nearer than a sprite, with the views they will be drawn with, and the
//! sprite's screen rectangle. Output: whether every pixel of that rectangle will already be
//! opaque when the sprite's turn comes — then the sprite is neither morphed, nor set up, nor
//! drawn. Drawing it would change no pixel (the front-to-back compositor skips opaque
//! pixels, and so does the background), so the frame's bytes are those of drawing every
//! sprite. The record is made before anything is drawn, from each view's solid runs
//! ([`View::solid`]), so the frame can then be drawn strip by strip in one pass, each strip
//! hot in the cache from its first sprite to its packing.
//!
//! The record is coarse and conservative: per screen column, one bit per block of
//! [`BLOCK_ROWS`] rows, set when a nearer sprite's solid texels cover every pixel of the
//! block, with a row of margin at each end of a run for rounding. A rectangle is hidden
//! when every block it touches is set.

use crate::asset::View;
use crate::camera::Projection;
use crate::cull::Billboard;

/// Rows per block of the record.
pub const BLOCK_ROWS: usize = 4;

/// Per screen column, which blocks of rows are opaque. Column-major: a strip of columns owns
/// a contiguous part, as it owns its part of the accumulation buffer.
#[derive(Clone, Debug, Default)]
pub struct Coverage {
    h: usize,
    words: usize,
    bits: Vec<u64>,
}

impl Coverage {
    /// An empty record for a `w`×`h` frame.
    pub fn new(w: usize, h: usize) -> Coverage {
        let words = h.div_ceil(BLOCK_ROWS).div_ceil(64).max(1);
        Coverage { h, words, bits: vec![0; w * words] }
    }

    /// Words per column.
    pub fn words(&self) -> usize {
        self.words
    }

    /// The record, column-major (`words()` per column), for strips to update their part.
    pub fn bits_mut(&mut self) -> &mut [u64] {
        &mut self.bits
    }

    /// Whether rows `rows.0..rows.1` of columns `cols.0..cols.1` are all opaque. An empty
    /// rectangle is hidden (it can show nothing).
    pub fn hides(&self, cols: (u32, u32), rows: (usize, usize)) -> bool {
        let (r0, r1) = (rows.0, rows.1.min(self.h));
        if r0 >= r1 || cols.0 >= cols.1 {
            return true;
        }
        let (b0, b1) = (r0 / BLOCK_ROWS, (r1 - 1) / BLOCK_ROWS);
        (cols.0 as usize..cols.1 as usize)
            .all(|c| c * self.words < self.bits.len() && all_set(&self.bits[c * self.words..][..self.words], b0, b1))
    }
}

/// Records the pixels that `view`, drawn on `billboard`, will make opaque in screen columns
/// `cols` (whose record is `bits`, `words` per column, from `cols.start`): in each column, the
/// screen rows whose texel (as the compositor samples it) lies in the column's solid run,
/// less one row at each end (the compositor's row arithmetic rounds differently by far less
/// than a row).
pub fn mark(
    bits: &mut [u64],
    words: usize,
    proj: &Projection,
    billboard: &Billboard,
    view: &View,
    cols: std::ops::Range<u32>,
) {
    let h = proj.height as usize;
    let (x0, x1) = (billboard.cols.0.max(cols.start), billboard.cols.1.min(cols.end));
    for x in x0..x1 {
        let Some(hit) = billboard.hit(proj, x) else { continue };
        let c = ((hit.u * view.width as f64) as usize).min(view.width - 1);
        let Some(run) = view.solid.get(c).copied().flatten() else { continue };
        let px_h = hit.y_bottom - hit.y_top;
        if !(px_h > 0.0) {
            continue;
        }
        let rows_per_px = view.height as f64 / px_h;
        // Row i samples texel ⌊(y_bottom − i − ½)·rows_per_px⌋: inside the run for
        // y_bottom − (y2 + 1)/rows_per_px < i + ½ ≤ y_bottom − y1/rows_per_px.
        let lo = hit.y_bottom - (run.y2 + 1) as f64 / rows_per_px - 0.5;
        let hi = hit.y_bottom - run.y1 as f64 / rows_per_px - 0.5;
        let (first, last) = (lo.floor() + 2.0, hi.floor() - 1.0);
        if !(first <= last) || last < 0.0 || first >= h as f64 {
            continue;
        }
        let (first, end) = (first.max(0.0) as usize, (last as usize + 1).min(h));
        set_blocks(&mut bits[(x - cols.start) as usize * words..][..words], first, end, h);
    }
}

/// Sets the bits of the blocks that lie wholly inside rows `first..end` (a block cut short
/// by the frame's bottom edge `h` counts as whole).
fn set_blocks(bits: &mut [u64], first: usize, end: usize, h: usize) {
    let b0 = first.div_ceil(BLOCK_ROWS);
    let b1 = if end == h { h.div_ceil(BLOCK_ROWS) } else { end / BLOCK_ROWS };
    for b in b0..b1 {
        bits[b / 64] |= 1u64 << (b % 64);
    }
}

/// Whether bits `b0..=b1` of `bits` are all set.
fn all_set(bits: &[u64], b0: usize, b1: usize) -> bool {
    (b0 / 64..=b1 / 64).all(|w| {
        let lo = if w == b0 / 64 { b0 % 64 } else { 0 };
        let hi = if w == b1 / 64 { b1 % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        bits[w] & mask == mask
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::asset::Span;
    use crate::background::OPAQUE;
    use crate::raster::{ColumnDrawer, DrawSprite};
    use crate::shade::UnshadedShader;
    use proptest::prelude::*;

    #[test]
    fn whole_blocks_inside_the_rows_are_set() {
        assert_eq!(BLOCK_ROWS, 4, "the cases below are written for blocks of 4 rows");
        // 18 rows: blocks 0..4, 4..8, 8..12, 12..16, 16..18.
        let mut bits = [0u64];
        set_blocks(&mut bits, 2, 15, 18);
        assert_eq!(bits[0], 0b0110, "rows 2..15 hold blocks 1 and 2 wholly");
        let mut bits = [0u64];
        set_blocks(&mut bits, 4, 18, 18);
        assert_eq!(bits[0], 0b11110, "the short last block counts when the rows reach the bottom");
        let mut bits = [0u64];
        set_blocks(&mut bits, 5, 7, 18);
        assert_eq!(bits[0], 0, "no block lies inside rows 5..7");
    }

    #[test]
    fn hides_needs_every_block_of_every_column() {
        let mut cov = Coverage::new(2, 18);
        let words = cov.words();
        set_blocks(&mut cov.bits_mut()[..words], 4, 18, 18);
        assert!(cov.hides((0, 1), (4, 18)));
        assert!(!cov.hides((0, 1), (3, 18)), "row 3 is in block 0, which is not set");
        assert!(!cov.hides((0, 2), (4, 18)), "column 1 is not set");
        assert!(cov.hides((0, 1), (4, 100)), "rows past the frame are clipped");
    }

    #[test]
    fn masks_cross_word_boundaries() {
        // 1100 rows: 275 blocks, 5 words per column.
        let h = 1100;
        let mut cov = Coverage::new(1, h);
        assert_eq!(cov.words(), 5);
        set_blocks(cov.bits_mut(), 500, 1100, h);
        // Blocks 125..=274 set (row 500 starts block 125), across words 1 to 4.
        assert!(cov.hides((0, 1), (500, 1100)));
        assert!(!cov.hides((0, 1), (499, 1100)));
    }

    #[test]
    fn empty_rectangles_are_hidden() {
        let cov = Coverage::new(4, 4);
        assert!(cov.hides((2, 2), (0, 4)));
        assert!(cov.hides((0, 4), (3, 3)));
        assert!(!cov.hides((0, 4), (0, 4)));
    }

    /// A `w`×`h` view whose column `c` is solid on rows `runs[c]` and half covered elsewhere
    /// (so that only the solid rows can make a pixel opaque on their own).
    fn view(w: usize, h: usize, runs: &[(usize, usize)]) -> View {
        let albedo = (0..w * h)
            .map(|i| {
                let (c, r) = (i / h, i % h);
                let (a, b) = runs[c];
                [0.5, 0.5, 0.5, if (a..=b).contains(&r) { 1.0 } else { 0.5 }]
            })
            .collect();
        let mut v = View {
            width: w,
            height: h,
            albedo,
            normal: None,
            depth: None,
            spans: vec![],
            solid: vec![],
            packed: vec![],
        };
        v.compute_spans();
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
        /// Every block the record sets is opaque once the sprite is drawn alone, whatever the
        /// sprite's distance (magnified or minified), place and solid runs.
        #[test]
        fn marked_blocks_are_opaque_once_drawn(
            (w, h) in (1usize..24, 1usize..80),
            seed in any::<u64>(),
            x in -3.0f64..3.0,
            z in 0.3f64..60.0,
            (width, height) in (8u32..200, 8u32..200),
        ) {
            let mut rng = seed;
            let mut next = |n: usize| { rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); (rng >> 33) as usize % n.max(1) };
            let runs: Vec<(usize, usize)> = (0..w).map(|_| { let a = next(h); (a, a + next(h - a)) }).collect();
            let v = view(w, h, &runs);
            let cam = crate::camera::Camera { position: glam::DVec2::ZERO, eye_height: 1.0, yaw: 0.0, hfov: 1.2, pitch: 0.0 };
            let proj = cam.projection(width, height);
            let Some(bb) = Billboard::new(&proj, glam::DVec2::new(x, -z), 0.5, 2.0, true) else { return Ok(()) };
            let mut cov = Coverage::new(width as usize, height as usize);
            let words = cov.words();
            mark(cov.bits_mut(), words, &proj, &bb, &v, 0..width);
            let mut drawer = ColumnDrawer::<()>::new(true);
            let sprite = DrawSprite { billboard: bb, view: &v };
            for col in 0..width as usize {
                let mut column = vec![[0.0f32; 4]; height as usize];
                drawer.draw(&proj, &sprite, &UnshadedShader, col as u32, &mut column);
                for (row, p) in column.iter().enumerate() {
                    let b = row / BLOCK_ROWS;
                    if cov.bits[col * words + b / 64] >> (b % 64) & 1 == 1 {
                        prop_assert!(p[3] >= OPAQUE, "column {col} row {row}: alpha {}", p[3]);
                    }
                }
            }
        }
    }

    #[test]
    fn solid_runs_are_the_longest_run_of_solid_texels() {
        let v = view(3, 10, &[(2, 4), (0, 9), (5, 5)]);
        assert_eq!(
            v.solid,
            vec![Some(Span { y1: 2, y2: 4 }), Some(Span { y1: 0, y2: 9 }), Some(Span { y1: 5, y2: 5 })]
        );
    }
}
