//! Float-to-index conversions in float operations only.
//!
//! Rust's `as` casts from floats saturate and send NaN to 0, which takes several instructions
//! a lane and keeps the texel addressing loops from vectorising well. These give the same
//! integers for the values those loops make, in three operations a lane (compare-select,
//! floor, add), and never an out-of-range index: NaN and out-of-range values are clamped first.

/// 2²³: adding it to an integer-valued float below 2²³ leaves the integer in the low mantissa
/// bits.
pub(crate) const MAGIC: f32 = 8_388_608.0;

/// ⌊v⌋ with v clamped to `[0, max]` first (NaN gives 0); `max` a whole number below 2²³.
#[inline(always)]
pub fn floor_index(v: f32, max: f32) -> u32 {
    floor_parts(v, max).0
}

/// `floor_index` and the fraction v − ⌊v⌋ of the clamped v.
#[inline(always)]
pub fn floor_parts(v: f32, max: f32) -> (u32, f32) {
    let v = clamp(v, max);
    let f = v.floor();
    (whole_to_u32(f), v - f)
}

/// v rounded to the nearest whole number, ties to even (the float unit's rounding), with v
/// clamped to `[0, max]` first (NaN gives 0); `max` below 2²³.
#[inline(always)]
pub fn round_index(v: f32, max: f32) -> u32 {
    // The sum is rounded to a whole number, exactly the one wanted.
    whole_to_u32(clamp(v, max))
}

/// v clamped to `[0, max]`, NaN to 0, by comparisons that compile to one select each.
#[inline(always)]
fn clamp(v: f32, max: f32) -> f32 {
    let v = if v > 0.0 { v } else { 0.0 };
    if v < max {
        v
    } else {
        max
    }
}

/// A number in `[0, 2²³)` as an integer: adding 2²³ rounds it to a whole number (exact for
/// a whole one), which is then the sum's low mantissa bits.
#[inline(always)]
fn whole_to_u32(f: f32) -> u32 {
    (f + MAGIC).to_bits() - MAGIC.to_bits()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_index_is_the_saturating_cast_of_the_clamped_value() {
        let max = 1000.0;
        for k in -20_000..=2_020_000 {
            let v = k as f32 / 2000.0 - 0.3;
            let want = v.clamp(0.0, max) as u32;
            assert_eq!(floor_index(v, max), want, "{v}");
            let (i, f) = floor_parts(v, max);
            assert_eq!((i, f), (want, v.clamp(0.0, max) - want as f32), "{v}");
        }
        for v in [f32::NAN, f32::NEG_INFINITY, -0.0, -1e-30] {
            assert_eq!(floor_parts(v, max), (0, 0.0), "{v}");
        }
        assert_eq!(floor_parts(f32::INFINITY, max), (1000, 0.0));
        // The largest whole max and values just under it.
        let big = 8_388_607.0;
        assert_eq!(floor_index(big, big), 8_388_607);
        assert_eq!(floor_index(8_388_606.5, big), 8_388_606);
    }

    #[test]
    fn round_index_is_nearest_ties_to_even() {
        for k in -2000..=300_000 {
            let v = k as f32 / 1000.0;
            assert_eq!(round_index(v, 255.0), v.clamp(0.0, 255.0).round_ties_even() as u32, "{v}");
        }
        assert_eq!([0.5, 1.5, 2.5, 254.5].map(|v| round_index(v, 255.0)), [0, 2, 2, 254]);
        assert_eq!([f32::NAN, f32::NEG_INFINITY, f32::INFINITY].map(|v| round_index(v, 255.0)), [0, 0, 255]);
    }
}
