//! The built-in objects of `bake`: a fluted column, a tree, a statue and a sphere on a pedestal.
//!
//! Input: an `Object` name. Output: its `Model`, a union of `Solid`s with procedural
//! materials (albedo as a pure function of the object-frame position, hashed, no RNG state),
//! plus the support cylinder (radius R, height H) that bounds it. `Model::hit` gives the
//! closest surface point on a ray, `Model::occluded` tests a shadow segment.

use super::noise::{fbm3, hash3, value3};
use super::raycast::{Ray, Shape, Solid};
use glam::DVec3;
use std::sync::OnceLock;

/// A procedural albedo (linear RGB), a function of the object-frame position only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// A constant linear-RGB albedo.
    Plain([f64; 3]),
    /// Cream marble with soft grey veins.
    Marble,
    /// Marble darkened inside flutes cut into a shaft of radius `shaft_r` about the y axis.
    FlutedMarble { shaft_r: f64 },
    /// Warm sandstone with grain.
    Stone,
    /// Dark bark with vertical furrows around the vertical axis.
    Bark,
    /// Foliage: green clumps and speckle, darker low in the crown.
    Leaves,
    /// Bronze under a blotchy verdigris patina.
    Bronze,
    /// A ball of alternating coloured segments about a vertical axis through `center`.
    Ball { center: DVec3 },
}

fn mix3(a: [f64; 3], b: [f64; 3], t: f64) -> DVec3 {
    DVec3::from(a).lerp(DVec3::from(b), t.clamp(0.0, 1.0))
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Material {
    /// The linear-RGB albedo at object-frame point `p`.
    pub fn albedo(&self, p: DVec3) -> DVec3 {
        match *self {
            Material::Plain(c) => DVec3::from(c),
            Material::Marble => marble(p),
            Material::FlutedMarble { shaft_r } => fluted_marble(p, shaft_r),
            Material::Stone => stone(p),
            Material::Bark => bark(p),
            Material::Leaves => leaves(p),
            Material::Bronze => bronze(p),
            Material::Ball { center } => ball_albedo(p - center),
        }
    }
}

fn marble(p: DVec3) -> DVec3 {
    // Veins: thin dark bands where a turbulent, slanted phase crosses an integer; few and
    // wavy (a few per metre), as in real marble, not contour lines.
    let turb = fbm3(p.x * 2.0, p.y * 2.0, p.z * 2.0, 4, 11);
    let phase = (p.x * 0.8 + p.y * 0.5 + p.z * 0.6) * 2.0 + 3.0 * turb;
    let vein = 1.0 - smoothstep(0.0, 0.14, (phase * std::f64::consts::PI).sin().abs());
    let cloud = fbm3(p.x * 6.0, p.y * 6.0, p.z * 6.0, 3, 12);
    let base = mix3([0.64, 0.61, 0.54], [0.76, 0.73, 0.66], cloud);
    base.lerp(DVec3::new(0.42, 0.43, 0.45), vein * 0.4)
}

fn fluted_marble(p: DVec3, shaft_r: f64) -> DVec3 {
    // Weathering settles in the flutes: darker where the surface lies inside the shaft's
    // radius (only grooves do), so the fluting reads even in unshaded views.
    let depth = shaft_r - (p.x * p.x + p.z * p.z).sqrt();
    marble(p) * (1.0 - 0.22 * smoothstep(0.0, 0.02, depth))
}

fn stone(p: DVec3) -> DVec3 {
    let blotch = fbm3(p.x * 4.0, p.y * 4.0, p.z * 4.0, 4, 21);
    let grain = value3(p.x * 60.0, p.y * 60.0, p.z * 60.0, 22);
    mix3([0.34, 0.28, 0.20], [0.50, 0.43, 0.32], blotch) * (0.9 + 0.15 * grain)
}

fn bark(p: DVec3) -> DVec3 {
    // Furrows run vertically: noise stretched along y, sampled by the angle about the axis.
    let a = p.z.atan2(p.x);
    let furrow = fbm3(a * 7.0, p.y * 1.5, 0.0, 3, 31);
    let dark = smoothstep(0.35, 0.6, furrow);
    let fleck = value3(p.x * 40.0, p.y * 40.0, p.z * 40.0, 32);
    mix3([0.035, 0.022, 0.014], [0.12, 0.075, 0.045], dark) * (0.85 + 0.3 * fleck)
}

fn leaves(p: DVec3) -> DVec3 {
    // Clumps (~12 cm) set the light/dark pattern; speckle (~3 cm) breaks it into leaves.
    let clump = fbm3(p.x * 8.0, p.y * 8.0, p.z * 8.0, 3, 41);
    let speck = value3(p.x * 30.0, p.y * 30.0, p.z * 30.0, 42);
    let hue = fbm3(p.x * 2.0, p.y * 2.0, p.z * 2.0, 2, 43);
    let lit = smoothstep(0.3, 0.7, clump) * 0.7 + speck * 0.3;
    let dark = mix3([0.025, 0.07, 0.015], [0.05, 0.09, 0.012], hue);
    let light = mix3([0.12, 0.26, 0.04], [0.22, 0.30, 0.05], hue);
    // Lower crown is more shadowed inside the foliage: a gentle height factor.
    let low = 0.75 + 0.25 * smoothstep(1.8, 3.2, p.y);
    dark.lerp(light, lit) * low
}

fn bronze(p: DVec3) -> DVec3 {
    let patina = fbm3(p.x * 6.0, p.y * 6.0, p.z * 6.0, 4, 51);
    let metal = DVec3::new(0.26, 0.14, 0.06);
    let verd = mix3([0.10, 0.24, 0.18], [0.16, 0.34, 0.26], patina);
    metal.lerp(verd, smoothstep(0.35, 0.55, patina))
}

fn ball_albedo(q: DVec3) -> DVec3 {
    // Eight segments about the vertical axis and a pale band at the equator: the pattern
    // turns with the view, so every reference view differs.
    let seg = ((q.z.atan2(q.x) / std::f64::consts::TAU + 0.5) * 8.0).floor() as i64;
    let band = q.y.abs() < 0.06;
    let c = if band {
        [0.78, 0.72, 0.55]
    } else if seg % 2 == 0 {
        [0.55, 0.13, 0.05]
    } else {
        [0.12, 0.22, 0.45]
    };
    let mottle = fbm3(q.x * 10.0, q.y * 10.0, q.z * 10.0, 2, 61);
    DVec3::from(c) * (0.9 + 0.2 * mottle)
}

/// One part of a model: a solid and its material.
#[derive(Clone, Debug, PartialEq)]
pub struct Prim {
    pub solid: Solid,
    pub material: Material,
}

/// A surface point found by a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance from the origin).
    pub t: f64,
    /// Object-frame point.
    pub p: DVec3,
    /// Outward unit normal, object frame.
    pub n: DVec3,
    /// Index of the primitive hit.
    pub prim: usize,
}

/// A union of primitives inside its support cylinder (radius `radius`, height `height`).
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub radius: f64,
    pub height: f64,
    pub prims: Vec<Prim>,
    bounds: Vec<(DVec3, DVec3)>,
}

/// Slab test of a ray against an axis-aligned box, within `[tmin, tmax]`.
fn ray_meets_box(ray: &Ray, (lo, hi): (DVec3, DVec3), tmin: f64, tmax: f64) -> bool {
    let (mut t0, mut t1) = (tmin, tmax);
    for i in 0..3 {
        let (o, d) = (ray.origin[i], ray.dir[i]);
        if d.abs() < 1e-15 {
            if o < lo[i] || o > hi[i] {
                return false;
            }
            continue;
        }
        let (a, b) = ((lo[i] - o) / d, (hi[i] - o) / d);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    t0 <= t1
}

impl Model {
    /// A model from its parts; the support cylinder must enclose them.
    pub fn new(radius: f64, height: f64, prims: Vec<Prim>) -> Model {
        let bounds = prims.iter().map(|p| p.solid.shape.bounds()).collect();
        Model { radius, height, prims, bounds }
    }

    /// Conservative world bounds of primitive `i` (min, max).
    pub fn bounds(&self, i: usize) -> (DVec3, DVec3) {
        self.bounds[i]
    }

    /// The closest hit in `[tmin, tmax)` among the primitives `candidates`.
    pub fn hit_among(&self, ray: &Ray, candidates: &[usize], tmin: f64, tmax: f64) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for &i in candidates {
            let limit = best.map_or(tmax, |b| b.t);
            if let Some((t, n)) = self.prims[i].solid.first_hit(ray, tmin, limit) {
                // Ties (t equal) keep the lower index: deterministic and order-independent.
                best = Some(Hit { t, p: ray.at(t), n, prim: i });
            }
        }
        best
    }

    /// The closest hit in `[tmin, tmax)` among all primitives.
    pub fn hit(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<Hit> {
        let cands: Vec<usize> =
            (0..self.prims.len()).filter(|&i| ray_meets_box(ray, self.bounds[i], tmin, tmax)).collect();
        self.hit_among(ray, &cands, tmin, tmax)
    }

    /// Whether any primitive has a solid point on the ray in `[tmin, tmax)`.
    pub fn occluded(&self, ray: &Ray, tmin: f64, tmax: f64) -> bool {
        (0..self.prims.len()).any(|i| {
            ray_meets_box(ray, self.bounds[i], tmin, tmax) && self.prims[i].solid.first_hit(ray, tmin, tmax).is_some()
        })
    }

    /// The albedo of a hit.
    pub fn albedo(&self, hit: &Hit) -> DVec3 {
        self.prims[hit.prim].material.albedo(hit.p)
    }
}

/// A built-in object that `bake` can ray-cast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Object {
    Column,
    Tree,
    Statue,
    Sphere,
}

impl Object {
    /// Every built-in object, in the order `bake` lists them.
    pub const ALL: [Object; 4] = [Object::Column, Object::Tree, Object::Statue, Object::Sphere];

    /// The object's name as used on the command line and for asset folders.
    pub fn name(self) -> &'static str {
        match self {
            Object::Column => "column",
            Object::Tree => "tree",
            Object::Statue => "statue",
            Object::Sphere => "sphere",
        }
    }

    /// The object called `name`, if any.
    pub fn from_name(name: &str) -> Option<Object> {
        Object::ALL.into_iter().find(|o| o.name() == name)
    }

    /// R: radius of the support cylinder, which covers the object's horizontal extent.
    pub fn radius(self) -> f32 {
        self.model().radius as f32
    }

    /// H: height of the support cylinder, which covers the whole object.
    pub fn height(self) -> f32 {
        self.model().height as f32
    }

    /// The object's geometry, built once per process.
    pub fn model(self) -> &'static Model {
        static MODELS: [OnceLock<Model>; 4] = [const { OnceLock::new() }; 4];
        let i = self as usize;
        MODELS[i].get_or_init(|| match self {
            Object::Column => column(),
            Object::Tree => tree(),
            Object::Statue => statue(),
            Object::Sphere => sphere_on_pedestal(),
        })
    }
}

fn v(x: f64, y: f64, z: f64) -> DVec3 {
    DVec3::new(x, y, z)
}

fn prim(shape: Shape, material: Material) -> Prim {
    Prim { solid: Solid::new(shape), material }
}

fn cyl(base: DVec3, top: DVec3, r: f64) -> Shape {
    Shape::Frustum { base, top, r0: r, r1: r }
}

fn frustum(y0: f64, y1: f64, r0: f64, r1: f64) -> Shape {
    Shape::Frustum { base: v(0.0, y0, 0.0), top: v(0.0, y1, 0.0), r0, r1 }
}

fn ell(c: DVec3, r: DVec3) -> Shape {
    Shape::Ellipsoid { center: c, radii: r }
}

fn ball(c: DVec3, r: f64) -> Shape {
    Shape::Sphere { center: c, radius: r }
}

fn bx(c: DVec3, half: DVec3, yaw: f64) -> Shape {
    Shape::Box { center: c, half, yaw }
}

/// Doric-like column: square plinth, stepped base, shaft with 20 flutes (grooves cut by thin
/// cylinders with rounded ends), necking, echinus and a square abacus, the widest part.
/// Chipped corners on plinth and abacus break the four-fold symmetry.
fn column() -> Model {
    use Material::Marble;
    let (shaft_r, y0, y1) = (0.25, 0.32, 2.62);
    let (flute_r, flute_off, fy0, fy1) = (0.035, 0.012, 0.42, 2.52);
    let mut cutters = Vec::new();
    for k in 0..20 {
        let a = std::f64::consts::TAU * (k as f64 + 0.5) / 20.0;
        let c = v(a.cos(), 0.0, a.sin()) * (shaft_r + flute_off);
        cutters.push(cyl(c + v(0.0, fy0, 0.0), c + v(0.0, fy1, 0.0), flute_r));
        cutters.push(ball(c + v(0.0, fy0, 0.0), flute_r));
        cutters.push(ball(c + v(0.0, fy1, 0.0), flute_r));
    }
    let shaft = Prim {
        solid: Solid { shape: frustum(y0, y1, shaft_r, shaft_r), cutters },
        material: Material::FlutedMarble { shaft_r },
    };
    let chipped = |shape: Shape, chip: Shape| Prim { solid: Solid { shape, cutters: vec![chip] }, material: Marble };
    let prims = vec![
        chipped(bx(v(0.0, 0.08, 0.0), v(0.40, 0.08, 0.40), 0.0), ball(v(-0.40, 0.16, 0.40), 0.09)),
        prim(frustum(0.16, 0.22, 0.36, 0.36), Marble),
        prim(frustum(0.22, 0.27, 0.36, 0.30), Marble),
        prim(frustum(0.27, 0.33, 0.30, 0.30), Marble),
        shaft,
        prim(frustum(2.61, 2.68, 0.27, 0.27), Marble),
        prim(frustum(2.68, 2.82, 0.27, 0.40), Marble),
        chipped(bx(v(0.0, 2.89, 0.0), v(0.42, 0.07, 0.42), 0.0), ball(v(0.42, 2.96, 0.42), 0.11)),
    ];
    Model::new(0.6, 3.0, prims)
}

/// Tree: flared, slightly leaning trunk, two branches, and a crown of overlapping ellipsoids
/// heavier towards +x, so the silhouette changes around the axis.
fn tree() -> Model {
    use Material::{Bark, Leaves};
    let branch = |a: DVec3, b: DVec3, r0: f64, r1: f64| Shape::Frustum { base: a, top: b, r0, r1 };
    let lumps = [
        (v(0.05, 2.45, 0.0), v(0.80, 0.70, 0.78)),
        (v(0.50, 2.75, 0.25), v(0.52, 0.50, 0.50)),
        (v(-0.45, 2.30, -0.35), v(0.50, 0.45, 0.48)),
        (v(0.15, 2.05, 0.55), v(0.45, 0.40, 0.42)),
        (v(-0.15, 3.00, -0.10), v(0.50, 0.48, 0.50)),
        (v(0.65, 2.20, -0.35), v(0.40, 0.38, 0.40)),
    ];
    let mut prims = vec![
        prim(frustum(0.0, 0.3, 0.22, 0.13), Bark),
        prim(branch(v(0.0, 0.3, 0.0), v(0.05, 2.0, 0.02), 0.13, 0.08), Bark),
        prim(branch(v(0.02, 1.5, 0.0), v(0.45, 2.2, 0.25), 0.055, 0.03), Bark),
        prim(branch(v(0.03, 1.7, 0.0), v(-0.35, 2.3, -0.2), 0.05, 0.03), Bark),
    ];
    prims.extend(lumps.iter().map(|&(c, r)| prim(ell(c, r), Leaves)));
    // Leaf clusters: small spheres half-sunk into the lumps' surfaces at hashed places make
    // the silhouette and the normals bumpy. Any that would leave the support is dropped.
    let (radius, height) = (1.2, 3.6);
    for k in 0..72 {
        let h = |salt: i64| hash3(k, salt, 0, 7);
        let (c, r) = lumps[k as usize % lumps.len()];
        let (z, a) = (h(1) * 2.0 - 1.0, h(2) * std::f64::consts::TAU);
        let dir = v((1.0 - z * z).sqrt() * a.cos(), z, (1.0 - z * z).sqrt() * a.sin());
        let cluster = ball(c + r * dir * 0.93, 0.13 + 0.09 * h(3));
        let (lo, hi) = cluster.bounds();
        if cluster.max_radius() <= radius && lo.y >= 0.0 && hi.y <= height {
            prims.push(prim(cluster, Leaves));
        }
    }
    Model::new(radius, height, prims)
}

/// Statue: stone pedestal, bronze robed figure with a raised right arm holding a torch and a
/// tablet in the lowered left hand; the face (nose) looks towards +z.
fn statue() -> Model {
    use Material::{Bronze, Stone};
    let limb = |a: DVec3, b: DVec3, r: f64| prim(cyl(a, b, r), Bronze);
    let (shoulder_r, elbow_r, hand_r) = (v(0.21, 1.66, 0.0), v(0.34, 1.86, 0.10), v(0.40, 2.07, 0.17));
    let (shoulder_l, hand_l) = (v(-0.21, 1.64, 0.0), v(-0.27, 1.29, 0.10));
    let prims = vec![
        prim(bx(v(0.0, 0.25, 0.0), v(0.36, 0.25, 0.36), 0.0), Stone),
        prim(bx(v(0.0, 0.53, 0.0), v(0.40, 0.03, 0.40), 0.0), Stone),
        prim(frustum(0.56, 1.32, 0.22, 0.15), Bronze),
        prim(ell(v(0.0, 1.48, 0.0), v(0.19, 0.26, 0.13)), Bronze),
        prim(ell(v(0.0, 1.66, 0.0), v(0.24, 0.07, 0.12)), Bronze),
        prim(frustum(1.68, 1.84, 0.05, 0.05), Bronze),
        prim(ball(v(0.0, 1.93, 0.01), 0.105), Bronze),
        prim(ell(v(0.0, 1.93, 0.11), v(0.02, 0.03, 0.025)), Bronze),
        limb(shoulder_r, elbow_r, 0.045),
        prim(ball(elbow_r, 0.045), Bronze),
        limb(elbow_r, hand_r, 0.04),
        prim(ball(hand_r, 0.05), Bronze),
        prim(
            Shape::Frustum { base: hand_r - v(0.0, 0.03, 0.0), top: hand_r + v(0.01, 0.09, 0.01), r0: 0.02, r1: 0.045 },
            Bronze,
        ),
        limb(shoulder_l, hand_l, 0.045),
        prim(ball(hand_l, 0.05), Bronze),
        prim(bx(v(-0.24, 1.25, 0.17), v(0.10, 0.13, 0.02), 0.3), Bronze),
    ];
    Model::new(0.6, 2.2, prims)
}

/// A segmented ball on a stone pedestal.
fn sphere_on_pedestal() -> Model {
    use Material::Stone;
    let center = v(0.0, 1.21, 0.0);
    let prims = vec![
        prim(bx(v(0.0, 0.05, 0.0), v(0.30, 0.05, 0.30), 0.0), Stone),
        prim(frustum(0.10, 0.70, 0.18, 0.18), Stone),
        prim(frustum(0.70, 0.78, 0.18, 0.28), Stone),
        prim(frustum(0.78, 0.84, 0.28, 0.28), Stone),
        prim(ball(center, 0.38), Material::Ball { center }),
    ];
    Model::new(0.5, 1.6, prims)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_object_fits_its_support() {
        for o in Object::ALL {
            let m = o.model();
            for (i, p) in m.prims.iter().enumerate() {
                let (lo, hi) = m.bounds(i);
                assert!(p.solid.shape.max_radius() <= m.radius + 1e-9, "{} {i}", o.name());
                assert!(lo.y >= -1e-9 && hi.y <= m.height + 1e-9, "{} {i}", o.name());
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for o in Object::ALL {
            assert_eq!(Object::from_name(o.name()), Some(o));
        }
        assert_eq!(Object::from_name("teapot"), None);
    }

    #[test]
    fn albedo_in_range() {
        for o in Object::ALL {
            for p in &o.model().prims {
                for i in 0..100 {
                    let q = DVec3::new(i as f64 * 0.01, i as f64 * 0.03, -(i as f64) * 0.02);
                    let a = p.material.albedo(q);
                    assert!(a.min_element() >= 0.0 && a.max_element() <= 1.0, "{a}");
                }
            }
        }
    }
}
