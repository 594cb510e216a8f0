//! The cylindrical shading support and its shading maps (paper §3.1–3.2, eq. 1–2; SPEC §4).
//!
//! Input: the support's radius R and height H, the map resolution S_res, and the lights
//! relative to the support's base centre. Output: dense maps Lu_i[j], Ll_i[j] (one light
//! vector per light and rim component), rebuilt only when the support moves or a light
//! changes. Rotation of the sprite never touches them: the cylinder is rotation-invariant.

use glam::Vec3;

/// A light as the shading model sees it: relative to the support's base centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadeLight {
    /// Position relative to the base centre of the support (world orientation), metres.
    pub position: Vec3,
    /// E_i: the length of the light vector (SPEC §4).
    pub intensity: f32,
    /// Colour the contribution is multiplied by (an addition to the paper).
    pub color: Vec3,
    /// `true`: intensity / distance² (an addition); `false`: the paper's constant length.
    pub inverse_square: bool,
}

impl ShadeLight {
    /// The light vector at point `p`: E·normalize(I − p) (the paper writes P − I; the vector
    /// must point to the light). Zero at zero distance, never NaN; an inverse-square light's
    /// length is capped at `MAX_LIGHT_LENGTH` (E / d² is infinite for a light a denormal
    /// distance from `p`, and ∞·0 is NaN).
    #[inline]
    pub fn vector_at(&self, p: Vec3) -> Vec3 {
        let d = self.position - p;
        let len2 = d.length_squared();
        if len2 <= 0.0 || !len2.is_finite() {
            return Vec3::ZERO;
        }
        let e = if self.inverse_square { (self.intensity / len2).min(MAX_LIGHT_LENGTH) } else { self.intensity };
        d * (e / len2.sqrt())
    }
}

/// Longest light vector of an inverse-square light: far past what a pixel can show (colours
/// saturate at 1), small enough that colour (≤ 1e6) times this, summed over every light a scene
/// may hold, stays finite in f32.
pub const MAX_LIGHT_LENGTH: f32 = 1e12;

/// Number of rim components M = 2·S_res (eq. 1: α = π / S_res, so 2π / α = 2·S_res).
pub fn rim_components(s_res: usize) -> usize {
    2 * s_res.max(1)
}

/// Angle a_j = 2πj / M of rim component j around +y, measured from +x (eq. 1).
pub fn rim_angle(j: usize, m: usize) -> f32 {
    std::f32::consts::TAU * j as f32 / m as f32
}

/// Upper and lower rim points of component j (eq. 2): Pu_j = (R cos a, H, R sin a),
/// Pl_j = Pu_j − H·ŷ.
pub fn rim_points(j: usize, m: usize, radius: f32, height: f32) -> (Vec3, Vec3) {
    let a = rim_angle(j, m);
    let pl = Vec3::new(radius * a.cos(), 0.0, radius * a.sin());
    (pl + Vec3::new(0.0, height, 0.0), pl)
}

/// Radial normal N_j = (cos a_j, 0, sin a_j) of component j.
pub fn rim_normal(j: usize, m: usize) -> Vec3 {
    let a = rim_angle(j, m);
    Vec3::new(a.cos(), 0.0, a.sin())
}

/// The paper's sub-space test as printed (§3.1): light i is kept for component j only when it
/// lies in j's half-space, (I_i − axis)·N_j > 0 with horizontal parts.
pub fn literal_keeps(light: Vec3, j: usize, m: usize) -> bool {
    let n = rim_normal(j, m);
    light.x * n.x + light.z * n.z > 0.0
}

/// Lu[j] = E·normalize(I − Pu_j) and Ll[j] = E·normalize(I − Pl_j) of one light at rim
/// component j of M (§3.2). With `literal`, both are zero where j's half-space excludes the
/// light.
pub fn rim_vectors(light: &ShadeLight, j: usize, m: usize, radius: f32, height: f32, literal: bool) -> [Vec3; 2] {
    if literal && !literal_keeps(light.position, j, m) {
        return [Vec3::ZERO; 2];
    }
    let (pu, pl) = rim_points(j, m, radius, height);
    [light.vector_at(pu), light.vector_at(pl)]
}

/// The shading maps of one support at one resolution: per light, its vectors at every upper
/// and lower rim component.
///
/// Stored by rim component, the lights of a component side by side (`[Lu_i[j], Ll_i[j]]` at
/// `j·L + i`): a screen column reads one component of every light, so its vectors are one
/// run of 24·L bytes, a cache line or two, where a map a light and a rim took a line each
/// (eight lines a column for four lights, most of them missed: a frame reads the maps of a
/// thousand sprites).
#[derive(Clone, Debug, PartialEq)]
pub struct SupportMaps {
    /// M: rim components per rim.
    pub m: usize,
    pub radius: f32,
    pub height: f32,
    pub literal: bool,
    /// The lights the vectors were computed for (to know when to rebuild).
    lights: Vec<ShadeLight>,
    vectors: Vec<[Vec3; 2]>,
}

impl SupportMaps {
    /// Empty maps (no lights yet) for a support.
    pub fn new(m: usize, radius: f32, height: f32, literal: bool) -> SupportMaps {
        SupportMaps { m, radius, height, literal, lights: Vec::new(), vectors: Vec::new() }
    }

    /// The lights the maps hold, in order.
    pub fn lights(&self) -> &[ShadeLight] {
        &self.lights
    }

    /// `[Lu_i[j], Ll_i[j]]` of every light i at rim component j, in the lights' order.
    #[inline]
    pub fn component(&self, j: usize) -> &[[Vec3; 2]] {
        let n = self.lights.len();
        &self.vectors[j * n..(j + 1) * n]
    }

    /// Brings the maps up to date with `lights`, rebuilding only the vectors of the lights
    /// that changed (a light kept at its index keeps its vectors, copied when the number of
    /// lights changes). Returns how many lights' maps were (re)built.
    pub fn update(&mut self, lights: &[ShadeLight]) -> usize {
        let (old, n) = (self.lights.len(), lights.len());
        if n != old {
            // Re-laid out at the new stride, the kept lights' vectors copied.
            let (mut vectors, kept) = (vec![[Vec3::ZERO; 2]; self.m * n], old.min(n));
            for j in 0..self.m {
                vectors[j * n..j * n + kept].copy_from_slice(&self.vectors[j * old..j * old + kept]);
            }
            self.vectors = vectors;
        }
        let mut built = 0;
        for (i, l) in lights.iter().enumerate() {
            if self.lights.get(i) == Some(l) {
                continue;
            }
            for j in 0..self.m {
                self.vectors[j * n + i] = rim_vectors(l, j, self.m, self.radius, self.height, self.literal);
            }
            built += 1;
        }
        self.lights.clear();
        self.lights.extend_from_slice(lights);
        built
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn light(p: Vec3, e: f32) -> ShadeLight {
        ShadeLight { position: p, intensity: e, color: Vec3::ONE, inverse_square: false }
    }

    #[test]
    fn eq1_components_and_sector_angle() {
        // S_res = 4: M = 8 components, α = π/4 apart.
        assert_eq!(rim_components(4), 8);
        assert!((rim_angle(1, 8) - std::f32::consts::FRAC_PI_4).abs() < 1e-7);
        assert!((rim_angle(4, 8) - std::f32::consts::PI).abs() < 1e-6);
    }

    #[test]
    fn eq2_rim_points() {
        // R = 2, H = 3, M = 4: component 1 sits at 90°, on +z.
        let (pu, pl) = rim_points(1, 4, 2.0, 3.0);
        assert!((pu - Vec3::new(0.0, 3.0, 2.0)).length() < 1e-6);
        assert!((pl - Vec3::new(0.0, 0.0, 2.0)).length() < 1e-6);
        assert!((rim_normal(2, 4) - Vec3::new(-1.0, 0.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn map_vectors_point_to_the_light_with_length_e() {
        // Light at (5, 0, 0), E = 2; component 0 of the lower rim at (1, 0, 0), R = 1:
        // Ll[0] = 2·(1, 0, 0). Upper rim at (1, 4, 0), H = 4: I − Pu = (4, −4, 0) → 2·(1, −1, 0)/√2.
        let [upper, lower] = rim_vectors(&light(Vec3::new(5.0, 0.0, 0.0), 2.0), 0, 8, 1.0, 4.0, false);
        assert!((lower - Vec3::new(2.0, 0.0, 0.0)).length() < 1e-6);
        let s = 2.0 / 2f32.sqrt();
        assert!((upper - Vec3::new(s, -s, 0.0)).length() < 1e-6);
    }

    #[test]
    fn light_on_a_rim_point_gives_zero_not_nan() {
        let mut maps = SupportMaps::new(8, 1.0, 2.0, false);
        maps.update(&[light(Vec3::new(1.0, 0.0, 0.0), 1.0)]);
        assert_eq!(maps.component(0)[0][1], Vec3::ZERO);
        assert!((0..8).all(|j| maps.component(j)[0].iter().all(|v| v.is_finite())));
    }

    #[test]
    fn inverse_square_falloff() {
        let l = ShadeLight { inverse_square: true, ..light(Vec3::new(2.0, 0.0, 0.0), 8.0) };
        // distance 2: 8 / 4 = 2.
        assert!((l.vector_at(Vec3::ZERO) - Vec3::new(2.0, 0.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn literal_test_drops_lights_behind_the_component() {
        // Light on +x: kept by component 0 (normal +x), dropped by component M/2 (normal −x),
        // and a light straight overhead is dropped by every component.
        assert!(literal_keeps(Vec3::new(3.0, 1.0, 0.0), 0, 8));
        assert!(!literal_keeps(Vec3::new(3.0, 1.0, 0.0), 4, 8));
        assert!((0..8).all(|j| !literal_keeps(Vec3::new(0.0, 5.0, 0.0), j, 8)));
    }

    #[test]
    fn update_rebuilds_only_changed_lights() {
        let mut maps = SupportMaps::new(8, 1.0, 2.0, false);
        let mut ls = vec![light(Vec3::X * 3.0, 1.0), light(Vec3::Z * 3.0, 1.0)];
        assert_eq!(maps.update(&ls), 2);
        assert_eq!(maps.update(&ls), 0);
        ls[1].position.y = 1.0;
        assert_eq!(maps.update(&ls), 1);
        ls.pop();
        assert_eq!(maps.update(&ls), 0);
        assert_eq!(maps.lights().len(), 1);
    }

    /// Every light's vectors sit at their component and index, through rebuilds of one light,
    /// lights added and removed: always what `rim_vectors` gives for the lights held.
    #[test]
    fn vectors_follow_their_lights_through_updates() {
        let m = 12;
        let mut maps = SupportMaps::new(m, 0.7, 1.9, false);
        let at = |k: f32| light(Vec3::new(3.0 * k.cos(), 1.0 + k, 3.0 * k.sin()), 0.5 + 0.1 * k);
        let check = |maps: &SupportMaps, ls: &[ShadeLight]| {
            assert_eq!(maps.lights(), ls);
            for j in 0..m {
                let got = maps.component(j);
                assert_eq!(got.len(), ls.len());
                for (i, l) in ls.iter().enumerate() {
                    assert_eq!(got[i], rim_vectors(l, j, m, 0.7, 1.9, false), "light {i}, component {j}");
                }
            }
        };
        let mut ls = vec![at(0.0), at(1.0)];
        assert_eq!(maps.update(&ls), 2);
        check(&maps, &ls);
        ls.push(at(2.0));
        ls.push(at(3.0));
        assert_eq!(maps.update(&ls), 2);
        check(&maps, &ls);
        ls[1] = at(5.0);
        assert_eq!(maps.update(&ls), 1);
        check(&maps, &ls);
        ls.truncate(1);
        assert_eq!(maps.update(&ls), 0);
        check(&maps, &ls);
        ls.clear();
        assert_eq!(maps.update(&ls), 0);
        check(&maps, &ls);
        ls.push(at(4.0));
        assert_eq!(maps.update(&ls), 1);
        check(&maps, &ls);
    }
}
