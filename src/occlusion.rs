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
//! The record is exact and conservative: per screen column, one bit per row, set when a
//! nearer sprite's solid texel will be drawn there (the record maps rows to texels with the
//! compositor's own arithmetic, [`ColumnMap`]). A sprite is hidden when every row it can
//! cover in every column it can cover is set.

use crate::asset::View;
use crate::camera::Projection;
use crate::cull::Billboard;
use crate::raster::ColumnMap;
use crate::rowbits::{all_set, set_rows};

/// Per screen column, which rows will be opaque. Column-major: a strip of columns owns
/// a contiguous part of the record, as it owns its columns of the frame.
#[derive(Clone, Debug, Default)]
pub struct Coverage {
    h: usize,
    words: usize,
    bits: Vec<u64>,
}

impl Coverage {
    /// An empty record for a `w`×`h` frame.
    pub fn new(w: usize, h: usize) -> Coverage {
        let words = h.div_ceil(64).max(1);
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
        (cols.0 as usize..cols.1 as usize)
            .all(|c| c * self.words < self.bits.len() && all_set(&self.bits[c * self.words..][..self.words], r0, r1))
    }
}

/// Records the pixels that `view`, drawn on `billboard`, will make opaque in screen columns
/// `cols` (whose record is `bits`, `words` per column, from `cols.start`): in each column, the
/// screen rows whose texel, as the compositor samples it ([`ColumnMap`]), lies in the
/// column's solid run.
pub fn mark(
    bits: &mut [u64],
    words: usize,
    proj: &Projection,
    billboard: &Billboard,
    view: &View,
    cols: std::ops::Range<u32>,
    spans: bool,
) {
    let h = proj.height as usize;
    let (x0, x1) = (billboard.cols.0.max(cols.start), billboard.cols.1.min(cols.end));
    for x in x0..x1 {
        // The compositor's own map (`spans` as it draws), so that the two agree to the bit.
        let Some(map) = ColumnMap::new(proj, billboard, view, x, h, spans) else { continue };
        let Some(run) = view.solid.get(map.c).copied().flatten() else { continue };
        let (first, end) = map.rows_sampling(run.y1 as usize, run.y2 as usize);
        set_rows(&mut bits[(x - cols.start) as usize * words..][..words], first, end);
    }
}

impl Coverage {
    /// Whether every pixel `billboard` can cover is opaque: in each of its columns, the rows
    /// between the billboard's top and bottom edges there (whatever view it shows: the
    /// compositor draws inside them). Tighter than the billboard's screen rectangle, whose
    /// top and bottom are those of its nearest and farthest edges.
    pub fn hides_billboard(&self, proj: &Projection, billboard: &Billboard) -> bool {
        let h = self.h as f64;
        middle_first(billboard, proj).all(|x| {
            let Some(hit) = billboard.hit(proj, x) else { return true };
            let (top, bottom) = (hit.y_top.floor().max(0.0), hit.y_bottom.ceil().min(h));
            !(top < bottom) || self.hides((x, x + 1), (top as usize, bottom as usize))
        })
    }
}

/// A billboard's columns, its middle one first: a sprite that shows at all most often shows
/// there, so most sprites are found visible at the first column tested.
fn middle_first(billboard: &Billboard, proj: &Projection) -> impl Iterator<Item = u32> {
    let (x0, x1) = (billboard.cols.0, billboard.cols.1.min(proj.width));
    std::iter::once(x0 + (x1.saturating_sub(x0)) / 2).filter(move |&m| m < x1).chain(x0..x1)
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
    fn hides_needs_every_row_of_every_column() {
        let mut cov = Coverage::new(2, 18);
        let words = cov.words();
        set_rows(&mut cov.bits_mut()[..words], 4, 18);
        assert!(cov.hides((0, 1), (4, 18)));
        assert!(!cov.hides((0, 1), (3, 18)), "row 3 is not set");
        assert!(!cov.hides((0, 2), (4, 18)), "column 1 is not set");
        assert!(cov.hides((0, 1), (4, 100)), "rows past the frame are clipped");
    }

    #[test]
    fn masks_cross_word_boundaries() {
        // 1100 rows: 18 words per column.
        let h = 1100;
        let mut cov = Coverage::new(1, h);
        assert_eq!(cov.words(), 18);
        set_rows(cov.bits_mut(), 500, 1100);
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
        View::from_columns(w, h, albedo)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
        /// Every pixel the record sets is opaque once the sprite is drawn alone, whatever the
        /// sprite's distance (magnified or minified), place and solid runs.
        #[test]
        fn marked_pixels_are_opaque_once_drawn(
            (h, runs) in (1usize..80).prop_flat_map(|h| {
                (Just(h), prop::collection::vec((0..h).prop_flat_map(move |a| (Just(a), a..h)), 1..24))
            }),
            x in -3.0f64..3.0,
            z in 0.3f64..60.0,
            (width, height) in (8u32..200, 8u32..200),
        ) {
            let v = view(runs.len(), h, &runs);
            let cam = crate::camera::Camera {
                position: glam::DVec2::ZERO,
                eye_height: 1.0,
                yaw: 0.0,
                hfov: 1.2,
                pitch: 0.0,
            };
            let proj = cam.projection(width, height);
            let Some(bb) = Billboard::new(&proj, glam::DVec2::new(x, -z), 0.5, 2.0, true) else { return Ok(()) };
            let mut cov = Coverage::new(width as usize, height as usize);
            let words = cov.words();
            mark(cov.bits_mut(), words, &proj, &bb, &v, 0..width, true);
            let mut drawer = ColumnDrawer::<()>::new(true);
            let sprite = DrawSprite { billboard: bb, view: &v };
            for col in 0..width as usize {
                let mut column = vec![[0.0f32; 4]; height as usize];
                let mut opaque = vec![0u64; words];
                drawer.draw(&proj, &sprite, &UnshadedShader, col as u32, (&mut column, 1), &mut opaque);
                for (row, p) in column.iter().enumerate() {
                    if cov.bits[col * words + row / 64] >> (row % 64) & 1 == 1 {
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
