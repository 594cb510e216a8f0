//! Occlusion stage: sprites that nearer sprites already hide are skipped before any work.
//!
//! Input: the frame's accumulation buffer after a depth-ordered batch of sprites was drawn,
//! and a farther sprite's screen rectangle. Output: whether every pixel of that rectangle is
//! already opaque — then the sprite is neither morphed, nor set up, nor drawn. Drawing it
//! would change no pixel (the front-to-back compositor skips opaque pixels, and so does the
//! background), so the frame's bytes are those of drawing every sprite.
//!
//! The record is coarse and conservative: per screen column, one bit per block of
//! [`BLOCK_ROWS`] rows, set once every pixel of the block is opaque. A rectangle is hidden
//! when every block it touches is set.

use crate::background::OPAQUE;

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

/// Whether bits `b0..=b1` of `bits` are all set.
fn all_set(bits: &[u64], b0: usize, b1: usize) -> bool {
    (b0 / 64..=b1 / 64).all(|w| {
        let lo = if w == b0 / 64 { b0 % 64 } else { 0 };
        let hi = if w == b1 / 64 { b1 % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        bits[w] & mask == mask
    })
}

/// Sets the bits of the blocks of `column` (one column of the accumulation buffer, top row
/// first; `bits` its words) that rows `r0..r1` touch and that are now opaque. Opacity only
/// grows while a frame is drawn, so set bits are never checked again.
pub fn update_column(bits: &mut [u64], column: &[[f32; 4]], r0: usize, r1: usize) {
    let r1 = r1.min(column.len());
    if r0 >= r1 {
        return;
    }
    for b in r0 / BLOCK_ROWS..=(r1 - 1) / BLOCK_ROWS {
        let (w, bit) = (b / 64, 1u64 << (b % 64));
        if bits[w] & bit != 0 {
            continue;
        }
        let rows = &column[b * BLOCK_ROWS..((b + 1) * BLOCK_ROWS).min(column.len())];
        if rows.iter().all(|p| p[3] >= OPAQUE) {
            bits[w] |= bit;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column(h: usize, opaque: std::ops::Range<usize>) -> Vec<[f32; 4]> {
        (0..h).map(|y| if opaque.contains(&y) { [0.5, 0.5, 0.5, 1.0] } else { [0.0; 4] }).collect()
    }

    #[test]
    fn a_block_is_set_only_when_all_its_rows_are_opaque() {
        assert_eq!(BLOCK_ROWS, 4, "the cases below are written for blocks of 4 rows");
        // 18 rows: blocks 0..4, 4..8, 8..12, 12..16, 16..18. Rows 2..18 opaque: blocks 1 to 4.
        let mut cov = Coverage::new(2, 18);
        let words = cov.words();
        let col = column(18, 2..18);
        update_column(&mut cov.bits_mut()[..words], &col, 0, 18);
        assert_eq!(cov.bits[0], 0b11110);
        assert!(cov.hides((0, 1), (4, 18)));
        assert!(!cov.hides((0, 1), (3, 18)), "row 3 is in block 0, which is not opaque");
        assert!(!cov.hides((0, 2), (4, 18)), "column 1 is not opaque");
        assert!(cov.hides((0, 1), (4, 100)), "rows past the frame are clipped");
    }

    #[test]
    fn masks_cross_word_boundaries() {
        // 1100 rows: 275 blocks, 5 words per column.
        let h = 1100;
        let mut cov = Coverage::new(1, h);
        assert_eq!(cov.words(), 5);
        let col = column(h, 0..h);
        update_column(cov.bits_mut(), &col, 500, 1100);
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
}
