//! View selection and morphing stage (SPEC §5): the sprite image for a viewing yaw.
//!
//! Input: a sprite asset, the viewing yaw in the object frame, the mip level. Output: the view
//! to shade — a reference view when the yaw is (within an epsilon of) a reference yaw or the
//! sprite is tiny on screen, otherwise an in-between view (view morphing).

use crate::asset::{SpriteAsset, View};
use std::borrow::Cow;

/// Fractions within this of 0 or 1 use the nearest reference view, with no morph work.
pub const NEAREST_EPSILON: f32 = 1e-3;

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
        let x = (phi / std::f64::consts::TAU).rem_euclid(1.0) * k as f64;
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

/// The view of `asset` to shade at object-frame yaw `phi`, mip level `level`, for a sprite
/// `screen_height` pixels tall on screen (`f64::INFINITY` when not on a screen).
///
/// For now the nearest reference view; morphing replaces this for in-between yaws.
pub fn select(asset: &SpriteAsset, phi: f64, level: usize, _screen_height: f64, _morph: bool) -> Cow<'_, View> {
    let b = Between::of(phi, asset.view_count());
    let chain = &asset.views[b.nearest()];
    Cow::Borrowed(&chain[level.min(chain.len() - 1)])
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
}
