//! The morph budget: which of a frame's fresh morphs it makes, and what stands in for the rest.
//!
//! A walk that turns needs fresh morphs for nearly every near sprite in every frame, at about
//! 60 ns of one core a texel: without a budget, one frame in twenty of bench-1000's walks
//! took 75–115 ms where the median took 9–13, and forest's orbit 83 ms a frame. With a budget of texels a frame (`RenderOptions::morph_budget`), a frame makes
//! the fresh morphs whose stand-ins would be furthest off first, until the budget is spent,
//! and shows each other sprite from a stand-in: the kept morph of the nearest quantised yaw
//! (same asset, mode, level and steps), or the nearest reference view, whichever is nearer.
//! The next frames make the deferred morphs. Everything is counted in texels and yaw steps,
//! never in time, so the frames are the same for any thread count and on every run; but they
//! depend on the frames before (what is kept), so `render` (one frame) never budgets, and the
//! timedemo only when asked (`--morph-budget`).

use crate::frame::MorphKey;
use crate::shade::Mode;
use std::collections::HashMap;

/// The walkthrough's budget (`walk --morph-budget`; the timedemo has none unless asked): 2¹⁸
/// texels, about two full-resolution morphs of a 256 × 469 view, some 15 ms of one core, so
/// that two threads spend about 8 ms a frame on morphs at most.
pub const DEFAULT_MORPH_BUDGET: usize = 1 << 18;

/// The yaw steps of the kept morphs, by what else their key fixes (asset, mode, steps,
/// level), each list sorted.
pub(crate) type KeptYaws = HashMap<(usize, Mode, i64, usize), Vec<i64>>;

/// The index of `keys` (the kept morphs' keys) by everything but the yaw.
pub(crate) fn kept_yaws<'k>(keys: impl Iterator<Item = &'k MorphKey>) -> KeptYaws {
    let mut kept = KeptYaws::new();
    for k in keys {
        kept.entry((k.asset, k.mode, k.steps, k.level)).or_default().push(k.yaw_step);
    }
    for yaws in kept.values_mut() {
        yaws.sort_unstable();
    }
    kept
}

/// Steps from `a` to `b` the shorter way round a circle of `n` steps.
fn circular(a: i64, b: i64, n: i64) -> i64 {
    let d = (a - b).rem_euclid(n);
    d.min(n - d)
}

/// The stand-in for the deferred morph `k` of an asset with `views` reference views: the yaw
/// step of a kept morph (`Some`) or of the nearest reference view (`None`), whichever is
/// nearer around the circle, and that distance in steps. A tie takes the reference view (it
/// is exact), and between two kept morphs the lower step.
pub(crate) fn stand_in(k: &MorphKey, views: usize, kept: &KeptYaws) -> (Option<i64>, i64) {
    let n = views as i64 * k.steps;
    let r = k.yaw_step.rem_euclid(k.steps);
    let reference = r.min(k.steps - r);
    let Some(yaws) = kept.get(&(k.asset, k.mode, k.steps, k.level)).filter(|y| !y.is_empty()) else {
        return (None, reference);
    };
    // The nearest kept yaw is beside k's place in the sorted list, or at an end (round the
    // circle).
    let at = yaws.partition_point(|&y| y < k.yaw_step);
    let candidates = [at.checked_sub(1), Some(at), Some(0), Some(yaws.len() - 1)];
    let best = candidates
        .into_iter()
        .flatten()
        .filter_map(|i| yaws.get(i).copied())
        .map(|y| (circular(y, k.yaw_step, n), y))
        .min();
    match best {
        Some((d, y)) if d < reference => (Some(y), d),
        _ => (None, reference),
    }
}

/// A fresh morph the frame could make: its key, its texels (0 for a yaw that takes a
/// reference view as it is), and how far off its stand-in would be on screen.
pub(crate) struct Candidate {
    pub key: MorphKey,
    pub texels: usize,
    /// The stand-in's distance in yaw, as a fraction of the reference views' spacing, times
    /// the tallest sprite on screen (pixels) that wants this morph.
    pub error: f64,
}

/// The candidates to make now, under `budget` texels a frame of which `spent` are spent:
/// the free ones, then the costly ones by error, largest first (ties by key), until one does
/// not fit. The first costly morph of a frame is always made, even past the budget, so that
/// every deferred morph is made in some later frame. Returns the keys in key order and the
/// texels spent after them.
pub(crate) fn within_budget(mut candidates: Vec<Candidate>, budget: usize, mut spent: usize) -> (Vec<MorphKey>, usize) {
    candidates.sort_unstable_by(|a, b| b.error.total_cmp(&a.error).then(a.key.cmp(&b.key)));
    let mut made = Vec::new();
    let mut open = true;
    for c in candidates {
        if c.texels == 0 {
            made.push(c.key);
        } else if open && (spent == 0 || spent.saturating_add(c.texels) <= budget) {
            spent = spent.saturating_add(c.texels);
            made.push(c.key);
        } else {
            open = false;
        }
    }
    made.sort_unstable();
    (made, spent)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(yaw_step: i64) -> MorphKey {
        MorphKey { asset: 0, mode: Mode::Cylinder, yaw_step, steps: 10, level: 1 }
    }

    #[test]
    fn circular_distance_by_hand() {
        assert_eq!(circular(1, 79, 80), 2);
        assert_eq!(circular(79, 1, 80), 2);
        assert_eq!(circular(40, 0, 80), 40);
        assert_eq!(circular(13, 13, 80), 0);
    }

    #[test]
    fn stand_in_by_hand() {
        // 8 views of 10 steps each: reference views at steps 0, 10, ..., 70.
        let kept = kept_yaws([key(14), key(31), key(78)].iter());
        // Step 16: the kept 14 is 2 off, the reference 20 is 4 off.
        assert_eq!(stand_in(&key(16), 8, &kept), (Some(14), 2));
        // Step 18: the kept 14 is 4 off, the reference 20 is 2 off.
        assert_eq!(stand_in(&key(18), 8, &kept), (None, 2));
        // Step 1, round the circle: the kept 78 is 3 off, the reference 0 is 1 off.
        assert_eq!(stand_in(&key(1), 8, &kept), (None, 1));
        // Step 76: the kept 78 is 2 off, the reference 80 ≡ 0 is 4 off.
        assert_eq!(stand_in(&key(76), 8, &kept), (Some(78), 2));
        // Step 33: kept 31 at 2 against the reference 30 at 3.
        assert_eq!(stand_in(&key(33), 8, &kept), (Some(31), 2));
        // Step 35: the reference 40 and the kept 31 are 5 and 4 off.
        assert_eq!(stand_in(&key(35), 8, &kept), (Some(31), 4));
        // A tie takes the reference view: step 12 is 2 from the kept 14 and from 10.
        assert_eq!(stand_in(&key(12), 8, &kept), (None, 2));
        // Another level has nothing kept: the reference.
        let other = MorphKey { level: 0, ..key(16) };
        assert_eq!(stand_in(&other, 8, &kept), (None, 4));
    }

    #[test]
    fn stand_in_between_two_kept_takes_the_lower_on_a_tie() {
        let kept = kept_yaws([key(33), key(37)].iter());
        assert_eq!(stand_in(&key(35), 8, &kept), (Some(33), 2));
    }

    fn cand(yaw_step: i64, texels: usize, error: f64) -> Candidate {
        Candidate { key: key(yaw_step), texels, error }
    }

    #[test]
    fn within_budget_by_hand() {
        let c = || vec![cand(1, 100, 1.0), cand(2, 100, 3.0), cand(3, 0, 0.5), cand(4, 100, 2.0), cand(5, 10, 0.1)];
        // 250 texels: the errors 3 and 2 fit, 1 does not, and the small one after it waits
        // too (the order is by error, not by what fits); the free one is always made.
        assert_eq!(within_budget(c(), 250, 0), (vec![key(2), key(3), key(4)], 200));
        // Nothing spent yet: the first costly one is made even past the budget.
        assert_eq!(within_budget(c(), 50, 0), (vec![key(2), key(3)], 100));
        // Already spent: nothing costly fits.
        assert_eq!(within_budget(c(), 50, 40), (vec![key(3)], 40));
        // Enough for all.
        assert_eq!(within_budget(c(), 1000, 0).1, 310);
        // Equal errors: by key.
        let tied = vec![cand(9, 100, 1.0), cand(8, 100, 1.0)];
        assert_eq!(within_budget(tied, 150, 0), (vec![key(8)], 100));
    }
}
