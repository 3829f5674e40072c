//! Small geometric vocabulary shared by every module: bounding boxes, polygon normals,
//! floating-point error bounds.

use glam::{Vec3, Vec3A};

/// An axis-aligned bounding box. The empty box has `min > max` so that a union with it is
/// the identity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Aabb {
    /// The box containing nothing.
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// The smallest box containing all `points`.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Vec3>) -> Aabb {
        points
            .into_iter()
            .fold(Aabb::EMPTY, |b, &p| b.grow_point(p))
    }

    /// This box grown to contain `p`.
    #[inline]
    pub fn grow_point(self, p: Vec3) -> Aabb {
        Aabb {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    /// The union of two boxes.
    #[inline]
    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    /// True when the box contains no point.
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }

    /// The centre of the box.
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    /// The edge lengths of the box (zero for the empty box).
    pub fn extent(&self) -> Vec3 {
        if self.is_empty() {
            Vec3::ZERO
        } else {
            self.max - self.min
        }
    }

    /// Surface area, the SAH's measure of how likely a random ray is to hit the box.
    #[inline]
    pub fn surface_area(&self) -> f32 {
        let e = self.extent();
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    /// Radius of the bounding sphere about the box centre.
    pub fn bounding_radius(&self) -> f32 {
        self.extent().length() * 0.5
    }
}

/// What a view is fitted to: a point set's bounding box, and the radius of the smallest
/// sphere about the box centre that holds every point. For a sphere mesh that radius is
/// the sphere's (the box's half diagonal would be 1.73 times it), so a fitted view is
/// filled by the object, not by the corners of its box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub aabb: Aabb,
    /// Largest distance of a point from the box centre; zero for no points.
    pub radius: f32,
}

impl Bounds {
    /// The bounds of `points`.
    pub fn of_points(points: &[Vec3]) -> Bounds {
        let aabb = Aabb::from_points(points);
        let c = aabb.centre();
        let r2 = points
            .iter()
            .map(|p| p.distance_squared(c))
            .fold(0.0f32, f32::max);
        Bounds {
            aabb,
            radius: r2.sqrt(),
        }
    }

    /// The centre of the box (and of the sphere).
    pub fn centre(&self) -> Vec3 {
        self.aabb.centre()
    }
}

/// `gamma(n)` of Higham / pbrt: a bound on the relative error of `n` floating-point
/// operations, `n u / (1 - n u)` with `u` the unit roundoff.
#[inline]
pub const fn gamma(n: i32) -> f32 {
    let u = f32::EPSILON * 0.5;
    (n as f32 * u) / (1.0 - n as f32 * u)
}

/// Newell's normal of a polygon: twice its vector area. Robust for non-planar and
/// non-convex polygons, and zero exactly when the polygon has no area.
pub fn newell_normal(points: impl IntoIterator<Item = Vec3> + Clone) -> Vec3 {
    let mut first = None;
    let mut prev = None;
    let mut n = Vec3::ZERO;
    // Accumulate about the first vertex so that a polygon far from the origin keeps its
    // precision (the cross products are of small vectors).
    for p in points {
        let o = *first.get_or_insert(p);
        let q = p - o;
        if let Some(pq) = prev {
            n += Vec3::cross(pq, q);
        }
        prev = Some(q);
    }
    n
}

/// The unit normal of a triangle, or `None` when it has no area (repeated or collinear
/// vertices) or is so thin that its normal direction is meaningless in f32.
pub fn triangle_normal(p0: Vec3, p1: Vec3, p2: Vec3) -> Option<Vec3> {
    triangle_normal_a(p0.into(), p1.into(), p2.into()).map(Vec3::from)
}

/// [`triangle_normal`] of corners in SIMD registers' layout (their fourth lanes anything
/// finite, never read into the first three): the cross product, lengths and division
/// are the scalar ones lane by lane, in the scalar order, so the bits are the same.
#[inline(always)]
pub fn triangle_normal_a(p0: Vec3A, p1: Vec3A, p2: Vec3A) -> Option<Vec3A> {
    let (e1, e2) = (p1 - p0, p2 - p0);
    unit_or_none_a(e1.cross(e2), e1.length() * e2.length())
}

/// `v / |v|` unless `|v|` is zero, not finite, or negligible against `scale` (the product
/// of the lengths `v` was computed from), where the direction is rounding noise.
pub fn unit_or_none(v: Vec3, scale: f32) -> Option<Vec3> {
    unit_or_none_a(v.into(), scale).map(Vec3::from)
}

/// [`unit_or_none`] in SIMD registers' layout (the fourth lane anything finite): the
/// same operations lane by lane, so the same bits; the result's finiteness is one
/// compare of its lanes.
#[inline(always)]
pub fn unit_or_none_a(v: Vec3A, scale: f32) -> Option<Vec3A> {
    let len = v.length();
    if len.is_finite() && len > 0.0 && len > scale * 1e-12 {
        let n = v / len;
        n.is_finite().then_some(n)
    } else {
        None
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Uniform floats in [-1, 1) from a xorshift generator seeded with `seed`.
    pub(crate) fn uniform(mut seed: u64) -> impl FnMut() -> f32 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        }
    }

    #[test]
    fn triangle_normal_lanes_have_the_scalar_bits() {
        // Random triangles (and slivers: a corner moved onto another's edge) against the
        // scalar code written out: the cross product, the lengths' product and the
        // tests of `unit_or_none`, component by component.
        let mut next = uniform(0x6a09_e667_f3bc_c908);
        let mut v = || Vec3::new(next(), next(), next());
        let scalar = |p0: Vec3, p1: Vec3, p2: Vec3| {
            let (a, b) = (p1 - p0, p2 - p0);
            let c = Vec3::new(
                a.y * b.z - b.y * a.z,
                a.z * b.x - b.z * a.x,
                a.x * b.y - b.x * a.y,
            );
            let len_of = |v: Vec3| ((v.x * v.x + v.y * v.y) + v.z * v.z).sqrt();
            let (len, scale) = (len_of(c), len_of(a) * len_of(b));
            if len.is_finite() && len > 0.0 && len > scale * 1e-12 {
                let n = Vec3::new(c.x / len, c.y / len, c.z / len);
                (n.x.is_finite() && n.y.is_finite() && n.z.is_finite()).then_some(n)
            } else {
                None
            }
        };
        let bits = |n: Option<Vec3>| n.map(|n| n.to_array().map(f32::to_bits));
        let mut some = 0;
        for k in 0..10_000 {
            let (p0, p1) = (v(), v());
            let p2 = if k % 10 == 0 {
                p0 + (p1 - p0) * 0.25
            } else {
                v()
            };
            let want = scalar(p0, p1, p2);
            some += usize::from(want.is_some());
            assert_eq!(
                bits(triangle_normal(p0, p1, p2)),
                bits(want),
                "{p0} {p1} {p2}"
            );
            // The lane code with a finite fourth lane that is not the third component.
            let got = triangle_normal_a(
                Vec3A::from_vec4(p0.extend(0.5)),
                Vec3A::from_vec4(p1.extend(7.0)),
                Vec3A::from_vec4(p2.extend(-3.0)),
            );
            assert_eq!(bits(got.map(Vec3::from)), bits(want), "{p0} {p1} {p2}");
        }
        assert!(some > 9_000);
        assert_eq!(triangle_normal(Vec3::ZERO, Vec3::X, Vec3::X * 2.0), None);
    }
}
