//! One bit per row of a screen column, a word per 64 rows: which rows are (or will be) opaque.
//!
//! The occlusion record (`occlusion`) marks what sprites will make opaque; a strip's buffer
//! keeps what they have made opaque, so that the compositor finds a column's first and last
//! open rows, and the background its runs of open pixels, 64 rows at a time instead of
//! reading each pixel's alpha.

/// The mask of bits `lo..=hi` of a word.
#[inline]
fn span_mask(lo: usize, hi: usize) -> u64 {
    (u64::MAX >> (63 - hi)) & (u64::MAX << lo)
}

/// The words of rows `first..end` (non-empty), each with the mask of its rows in the range.
/// Over an exclusive range: an inclusive one's searches (`find_map`, `all`) compiled to
/// functions of their own, called for every query, outside the AVX2 clones.
#[inline]
fn words(first: usize, end: usize) -> impl DoubleEndedIterator<Item = (usize, u64)> {
    let (w0, w1) = (first / 64, (end - 1) / 64);
    (w0..w1 + 1).map(move |w| {
        let lo = if w == w0 { first % 64 } else { 0 };
        let hi = if w == w1 { (end - 1) % 64 } else { 63 };
        (w, span_mask(lo, hi))
    })
}

/// Sets the bits of rows `first..end`, a word at a time.
pub fn set_rows(bits: &mut [u64], first: usize, end: usize) {
    if first < end {
        for (w, mask) in words(first, end) {
            bits[w] |= mask;
        }
    }
}

/// Whether bits `first..end` are all set (an empty range is).
pub fn all_set(bits: &[u64], first: usize, end: usize) -> bool {
    first >= end || words(first, end).all(|(w, mask)| bits[w] & mask == mask)
}

/// The first row of `first..end` whose bit is clear.
#[inline]
pub fn first_clear(bits: &[u64], first: usize, end: usize) -> Option<usize> {
    if first >= end {
        return None;
    }
    words(first, end).find_map(|(w, mask)| {
        let open = !bits[w] & mask;
        (open != 0).then(|| w * 64 + open.trailing_zeros() as usize)
    })
}

/// The last row of `first..end` whose bit is clear.
#[inline]
pub fn last_clear(bits: &[u64], first: usize, end: usize) -> Option<usize> {
    if first >= end {
        return None;
    }
    words(first, end).rev().find_map(|(w, mask)| {
        let open = !bits[w] & mask;
        (open != 0).then(|| w * 64 + 63 - open.leading_zeros() as usize)
    })
}

/// The first row of `first..end` whose bit is set.
#[inline]
pub fn first_set(bits: &[u64], first: usize, end: usize) -> Option<usize> {
    if first >= end {
        return None;
    }
    words(first, end).find_map(|(w, mask)| {
        let on = bits[w] & mask;
        (on != 0).then(|| w * 64 + on.trailing_zeros() as usize)
    })
}

/// The maximal runs `[a, b)` of rows of `first..end` whose bits are clear, in order: the
/// pixels still open, for loops over plain ranges.
#[inline]
pub fn clear_runs(bits: &[u64], first: usize, end: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut pos = first;
    std::iter::from_fn(move || {
        let a = first_clear(bits, pos, end)?;
        let b = first_set(bits, a, end).unwrap_or(end);
        pos = b;
        Some((a, b))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Every query agrees with a plain bool per row.
        #[test]
        fn queries_agree_with_a_bool_per_row(
            set in prop::collection::vec(any::<bool>(), 1..200),
            runs in prop::collection::vec((0usize..200, 0usize..200), 0..4),
            (a, b) in (0usize..220, 0usize..220),
        ) {
            let n = set.len();
            let mut bits = vec![0u64; n.div_ceil(64)];
            let mut rows = set.clone();
            for (r, &on) in set.iter().enumerate() {
                bits[r / 64] |= (on as u64) << (r % 64);
            }
            for &(x, y) in &runs {
                let (x, y) = (x.min(n), y.min(n));
                set_rows(&mut bits, x, y);
                if x < y {
                    rows[x..y].fill(true);
                }
            }
            let (a, b) = (a.min(n), b.min(n));
            let open: Vec<usize> = (a..b).filter(|&r| !rows[r]).collect();
            let runs: Vec<usize> = clear_runs(&bits, a, b).flat_map(|(x, y)| x..y).collect();
            prop_assert_eq!(&runs, &open);
            // Maximal: a run never ends where the next begins.
            let ends: Vec<(usize, usize)> = clear_runs(&bits, a, b).collect();
            prop_assert!(ends.windows(2).all(|w| w[0].1 < w[1].0));
            prop_assert_eq!(first_clear(&bits, a, b), open.first().copied());
            prop_assert_eq!(last_clear(&bits, a, b), open.last().copied());
            prop_assert_eq!(all_set(&bits, a, b), open.is_empty());
        }
    }

    #[test]
    fn rows_are_set_across_words() {
        let mut bits = [0u64; 2];
        set_rows(&mut bits, 2, 5);
        assert_eq!(bits, [0b11100, 0]);
        set_rows(&mut bits, 62, 66);
        assert_eq!(bits, [0b11100 | 3 << 62, 0b11]);
        assert!(all_set(&bits, 62, 66) && all_set(&bits, 2, 5));
        assert!(!all_set(&bits, 1, 5) && !all_set(&bits, 4, 63));
    }

    #[test]
    fn word_edges() {
        let mut bits = vec![0u64; 3];
        set_rows(&mut bits, 63, 129);
        assert_eq!(bits, [1 << 63, u64::MAX, 1]);
        assert_eq!(first_clear(&bits, 63, 130), Some(129));
        assert_eq!(last_clear(&bits, 0, 129), Some(62));
        assert!(all_set(&bits, 63, 129));
        assert!(!all_set(&bits, 62, 129));
    }
}
