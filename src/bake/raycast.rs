//! Analytic primitives and exact ray intersection for the bake stage.
//!
//! Input: a `Ray` (origin, unit direction, object frame, f64 for robust quadratics).
//! Output: the `Span` where the ray's line is inside a convex primitive (entry/exit parameter
//! and outward unit normals), and, for `Solid`s (a convex primitive, optionally minus a set of
//! convex "cutters"), the first solid point at or after `tmin`. A `Model` is a union of solids.

use glam::DVec3;

/// A ray `origin + t·dir`; `dir` must be unit length so that `t` is a distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: DVec3,
    pub dir: DVec3,
}

impl Ray {
    /// The point at parameter `t`.
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// The interval of the ray's (infinite) line inside a convex primitive, `t0 <= t1`, with the
/// outward unit normals at both ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    pub t0: f64,
    pub n0: DVec3,
    pub t1: f64,
    pub n1: DVec3,
}

/// A convex analytic primitive in the object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Sphere {
        center: DVec3,
        radius: f64,
    },
    /// Axis-aligned ellipsoid.
    Ellipsoid {
        center: DVec3,
        radii: DVec3,
    },
    /// Capped cone frustum from `base` (radius `r0`) to `top` (radius `r1`), any axis; with
    /// `r0 == r1` it is a capped cylinder, with `r1 == 0` a cone.
    Frustum {
        base: DVec3,
        top: DVec3,
        r0: f64,
        r1: f64,
    },
    /// Box of half-extents `half`, turned by `yaw` radians about the vertical through `center`.
    Box {
        center: DVec3,
        half: DVec3,
        yaw: f64,
    },
}

/// Collects the crossings of a line with a convex surface; the span is their min and max.
/// Collecting candidates rather than classifying cases keeps every primitive's code short
/// and tolerant of grazing rays (a double root simply gives a zero-length span).
#[derive(Default)]
struct Crossings {
    span: Option<Span>,
}

impl Crossings {
    fn add(&mut self, t: f64, n: DVec3) {
        if !t.is_finite() {
            return;
        }
        match &mut self.span {
            None => self.span = Some(Span { t0: t, n0: n, t1: t, n1: n }),
            Some(s) => {
                if t < s.t0 {
                    s.t0 = t;
                    s.n0 = n;
                }
                if t > s.t1 {
                    s.t1 = t;
                    s.n1 = n;
                }
            }
        }
    }
}

/// Real roots of `a t² + b t + c = 0` (numerically stable form), smaller first.
fn quadratic(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    if a.abs() < 1e-12 {
        // Degenerate: linear equation (e.g. a ray parallel to a cone's side).
        if b.abs() < 1e-12 {
            return None;
        }
        let t = -c / b;
        return Some((t, t));
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let (x, y) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
    Some((x.min(y), x.max(y)))
}

impl Shape {
    /// A capped vertical cylinder standing on the point `base` (its bottom centre).
    pub fn cylinder_y(base: DVec3, radius: f64, height: f64) -> Shape {
        Shape::Frustum { base, top: base + DVec3::Y * height, r0: radius, r1: radius }
    }

    /// The span of the ray's line inside the primitive, if the line meets it.
    pub fn span(&self, ray: &Ray) -> Option<Span> {
        match *self {
            Shape::Sphere { center, radius } => sphere_span(ray, center, radius),
            Shape::Ellipsoid { center, radii } => ellipsoid_span(ray, center, radii),
            Shape::Frustum { base, top, r0, r1 } => frustum_span(ray, base, top, r0, r1),
            Shape::Box { center, half, yaw } => box_span(ray, center, half, yaw),
        }
    }

    /// A conservative axis-aligned bounding box (min, max).
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Shape::Sphere { center, radius } => (center - radius, center + radius),
            Shape::Ellipsoid { center, radii } => (center - radii, center + radii),
            Shape::Frustum { base, top, r0, r1 } => {
                // A disc of radius r and unit normal a spans r·sqrt(1 − a_i²) along axis i;
                // the frustum is the convex hull of its two cap discs.
                let a = (top - base).normalize_or_zero();
                let e = (DVec3::ONE - a * a).max(DVec3::ZERO).powf(0.5);
                let (lo0, hi0) = (base - e * r0, base + e * r0);
                let (lo1, hi1) = (top - e * r1, top + e * r1);
                (lo0.min(lo1), hi0.max(hi1))
            }
            Shape::Box { center, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let ex = (c * half.x).abs() + (s * half.z).abs();
                let ez = (s * half.x).abs() + (c * half.z).abs();
                let e = DVec3::new(ex, half.y, ez);
                (center - e, center + e)
            }
        }
    }

    /// The largest horizontal distance from the y axis of any point of the primitive
    /// (conservative), to check that an object fits its support cylinder.
    pub fn max_radius(&self) -> f64 {
        let h = |p: DVec3| (p.x * p.x + p.z * p.z).sqrt();
        match *self {
            Shape::Sphere { center, radius } => h(center) + radius,
            Shape::Ellipsoid { center, radii } => h(center) + radii.x.max(radii.z),
            Shape::Frustum { base, top, r0, r1 } => (h(base) + r0).max(h(top) + r1),
            Shape::Box { center, half, .. } => h(center) + (half.x * half.x + half.z * half.z).sqrt(),
        }
    }
}

fn sphere_span(ray: &Ray, center: DVec3, radius: f64) -> Option<Span> {
    let oc = ray.origin - center;
    let (t0, t1) = quadratic(1.0, 2.0 * oc.dot(ray.dir), oc.length_squared() - radius * radius)?;
    let n = |t: f64| (ray.at(t) - center) / radius;
    Some(Span { t0, n0: n(t0), t1, n1: n(t1) })
}

/// Solved as a unit sphere in coordinates scaled by 1/radii; `t` is unchanged by the scaling
/// because the scaled direction is not renormalised.
fn ellipsoid_span(ray: &Ray, center: DVec3, radii: DVec3) -> Option<Span> {
    let o = (ray.origin - center) / radii;
    let d = ray.dir / radii;
    let (t0, t1) = quadratic(d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0)?;
    // The gradient of |q/radii|² is 2q/radii²: the outward normal.
    let n = |t: f64| ((ray.at(t) - center) / (radii * radii)).normalize();
    Some(Span { t0, n0: n(t0), t1, n1: n(t1) })
}

fn frustum_span(ray: &Ray, base: DVec3, top: DVec3, r0: f64, r1: f64) -> Option<Span> {
    let axis = top - base;
    let len = axis.length();
    if len <= 0.0 {
        return None;
    }
    let a = axis / len;
    let k = (r1 - r0) / len; // radius growth per unit of axis length
    let o = ray.origin - base;
    let (oz, dz) = (o.dot(a), ray.dir.dot(a));
    let (op, dp) = (o - a * oz, ray.dir - a * dz);
    let rr = r0 + k * oz;
    let mut x = Crossings::default();
    // Lateral surface |q⊥| = r0 + k·z, kept only where 0 <= z <= len (this also drops the
    // mirrored nappe of the cone, which lies at z < 0 or z > len).
    let lateral = quadratic(dp.dot(dp) - k * k * dz * dz, 2.0 * (op.dot(dp) - k * rr * dz), op.dot(op) - rr * rr);
    if let Some((ta, tb)) = lateral {
        for t in [ta, tb] {
            let q = o + ray.dir * t;
            let z = q.dot(a);
            if (0.0..=len).contains(&z) {
                let radial = (q - a * z).normalize_or_zero();
                x.add(t, (radial - a * k).normalize_or(-a));
            }
        }
    }
    // Caps: the planes z = 0 and z = len, within their discs.
    if dz.abs() > 1e-15 {
        for (z, r, n) in [(0.0, r0, -a), (len, r1, a)] {
            let t = (z - oz) / dz;
            let q = o + ray.dir * t;
            if (q - a * z).length_squared() <= r * r {
                x.add(t, n);
            }
        }
    }
    x.span
}

fn box_span(ray: &Ray, center: DVec3, half: DVec3, yaw: f64) -> Option<Span> {
    // Into the box frame: rotate by -yaw about y.
    let (s, c) = yaw.sin_cos();
    let to_local = |v: DVec3| DVec3::new(c * v.x - s * v.z, v.y, s * v.x + c * v.z);
    let to_world = |v: DVec3| DVec3::new(c * v.x + s * v.z, v.y, -s * v.x + c * v.z);
    let o = to_local(ray.origin - center);
    let d = to_local(ray.dir);
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut n0, mut n1) = (DVec3::ZERO, DVec3::ZERO);
    for i in 0..3 {
        let e = DVec3::AXES[i];
        if d[i].abs() < 1e-15 {
            if o[i].abs() > half[i] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((-half[i] - o[i]) / d[i], (half[i] - o[i]) / d[i]);
        let (mut na, mut nb) = (-e, e);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
            std::mem::swap(&mut na, &mut nb);
        }
        if ta > t0 {
            t0 = ta;
            n0 = na;
        }
        if tb < t1 {
            t1 = tb;
            n1 = nb;
        }
    }
    if t0 > t1 || !t0.is_finite() {
        return None;
    }
    Some(Span { t0, n0: to_world(n0), t1, n1: to_world(n1) })
}

/// A solid: a convex primitive minus zero or more convex cutters (flutes, notches).
#[derive(Clone, Debug, PartialEq)]
pub struct Solid {
    pub shape: Shape,
    pub cutters: Vec<Shape>,
}

impl Solid {
    /// A solid without cutters.
    pub fn new(shape: Shape) -> Self {
        Solid { shape, cutters: Vec::new() }
    }

    /// The first point of the solid on the ray in `[tmin, tmax)`, with its outward normal.
    ///
    /// For a ray starting inside the solid the point is `tmin` and the normal is meaningless
    /// (only occlusion tests start there).
    pub fn first_hit(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<(f64, DVec3)> {
        let s = self.shape.span(ray)?;
        if s.t1 < tmin || s.t0 >= tmax {
            return None;
        }
        let (mut t, mut n) = if s.t0 >= tmin { (s.t0, s.n0) } else { (tmin, s.n0) };
        // Walk past cutter intervals that cover t; each cutter can push t at most once,
        // because t only grows and leaves its interval for good.
        let mut moved = !self.cutters.is_empty();
        while moved {
            moved = false;
            for c in self.cutters.iter().filter_map(|c| c.span(ray)) {
                if c.t0 <= t && t < c.t1 {
                    // Inside the cutter the solid's surface is the cutter's exit, facing
                    // into the cut: the cutter's outward normal reversed.
                    t = c.t1;
                    n = -c.n1;
                    moved = true;
                }
            }
        }
        (t < s.t1 && t < tmax).then_some((t, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f64; 3], d: [f64; 3]) -> Ray {
        Ray { origin: DVec3::from(o), dir: DVec3::from(d).normalize() }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-9
    }

    #[test]
    fn sphere_hit_from_plus_z() {
        let s = Shape::Sphere { center: DVec3::ZERO, radius: 1.0 };
        let sp = s.span(&ray([0.0, 0.0, 5.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((sp.t0 - 4.0).abs() < 1e-12 && (sp.t1 - 6.0).abs() < 1e-12);
        assert!(close(sp.n0, DVec3::Z) && close(sp.n1, -DVec3::Z));
        assert!(s.span(&ray([0.0, 1.01, 5.0], [0.0, 0.0, -1.0])).is_none());
    }

    #[test]
    fn ellipsoid_hit_along_x() {
        let s = Shape::Ellipsoid { center: DVec3::new(0.0, 1.0, 0.0), radii: DVec3::new(2.0, 1.0, 0.5) };
        let sp = s.span(&ray([5.0, 1.0, 0.0], [-1.0, 0.0, 0.0])).unwrap();
        assert!((sp.t0 - 3.0).abs() < 1e-12 && close(sp.n0, DVec3::X));
        let sp = s.span(&ray([0.0, 1.0, 5.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((sp.t0 - 4.5).abs() < 1e-12 && close(sp.n0, DVec3::Z));
    }

    #[test]
    fn cylinder_side_and_cap() {
        let c = Shape::cylinder_y(DVec3::ZERO, 0.5, 2.0);
        let sp = c.span(&ray([0.0, 1.0, 3.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((sp.t0 - 2.5).abs() < 1e-12 && close(sp.n0, DVec3::Z));
        assert!((sp.t1 - 3.5).abs() < 1e-12 && close(sp.n1, -DVec3::Z));
        // From above: the top cap at y = 2.
        let sp = c.span(&ray([0.1, 5.0, 0.0], [0.0, -1.0, 0.0])).unwrap();
        assert!((sp.t0 - 3.0).abs() < 1e-12 && close(sp.n0, DVec3::Y));
        assert!((sp.t1 - 5.0).abs() < 1e-12 && close(sp.n1, -DVec3::Y));
        // Above the top: miss.
        assert!(c.span(&ray([0.0, 2.1, 3.0], [0.0, 0.0, -1.0])).is_none());
    }

    #[test]
    fn cone_side_normal_tilts_up() {
        // Cone of base radius 1 and height 1: side at 45°, half-way up the radius is 0.5.
        let c = Shape::Frustum { base: DVec3::ZERO, top: DVec3::Y, r0: 1.0, r1: 0.0 };
        let sp = c.span(&ray([0.0, 0.5, 3.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((sp.t0 - 2.5).abs() < 1e-12);
        let s2 = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(sp.n0, DVec3::new(0.0, s2, s2)));
        // The mirrored nappe above the apex is not part of the solid.
        assert!(c.span(&ray([0.0, 1.5, 3.0], [0.0, 0.0, -1.0])).is_none());
    }

    #[test]
    fn tilted_cylinder_hit() {
        // Axis along +x from x=0 to x=2, radius 0.5: hit from +y at y = 0.5.
        let c = Shape::Frustum { base: DVec3::ZERO, top: DVec3::new(2.0, 0.0, 0.0), r0: 0.5, r1: 0.5 };
        let sp = c.span(&ray([1.0, 4.0, 0.0], [0.0, -1.0, 0.0])).unwrap();
        assert!((sp.t0 - 3.5).abs() < 1e-12 && close(sp.n0, DVec3::Y));
        let sp = c.span(&ray([5.0, 0.1, 0.0], [-1.0, 0.0, 0.0])).unwrap();
        assert!((sp.t0 - 3.0).abs() < 1e-12 && close(sp.n0, DVec3::X));
    }

    #[test]
    fn turned_box_hit() {
        let b = Shape::Box { center: DVec3::ZERO, half: DVec3::splat(1.0), yaw: std::f64::consts::FRAC_PI_4 };
        // The corner of the turned box faces +z at distance sqrt(2).
        let sp = b.span(&ray([0.0, 0.0, 5.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((sp.t0 - (5.0 - 2f64.sqrt())).abs() < 1e-12);
        let sp = b.span(&ray([0.5, 0.0, 5.0], [0.0, 0.0, -1.0])).unwrap();
        let s2 = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(sp.n0, DVec3::new(s2, 0.0, s2)));
    }

    #[test]
    fn cutter_makes_a_groove() {
        // A cylinder minus a thin cylinder on its front face: the ray through the groove
        // hits the groove's back wall, facing the viewer.
        let mut s = Solid::new(Shape::cylinder_y(DVec3::ZERO, 1.0, 2.0));
        s.cutters.push(Shape::cylinder_y(DVec3::new(0.0, 0.5, 1.0), 0.2, 1.0));
        let r = ray([0.0, 1.0, 5.0], [0.0, 0.0, -1.0]);
        let (t, n) = s.first_hit(&r, 0.0, f64::INFINITY).unwrap();
        assert!((t - 4.2).abs() < 1e-9, "t={t}");
        assert!(close(n, DVec3::Z));
        // Outside the groove's height the plain cylinder is hit.
        let r = ray([0.0, 0.25, 5.0], [0.0, 0.0, -1.0]);
        assert!((s.first_hit(&r, 0.0, f64::INFINITY).unwrap().0 - 4.0).abs() < 1e-9);
    }
}
