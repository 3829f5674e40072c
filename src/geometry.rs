//! Small geometric vocabulary shared by every module: bounding boxes, polygon normals,
//! floating-point error bounds.

use glam::Vec3;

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
    unit_or_none(
        Vec3::cross(p1 - p0, p2 - p0),
        (p1 - p0).length() * (p2 - p0).length(),
    )
}

/// `v / |v|` unless `|v|` is zero, not finite, or negligible against `scale` (the product
/// of the lengths `v` was computed from), where the direction is rounding noise.
pub fn unit_or_none(v: Vec3, scale: f32) -> Option<Vec3> {
    let len = v.length();
    if len.is_finite() && len > 0.0 && len > scale * 1e-12 {
        let n = v / len;
        n.is_finite().then_some(n)
    } else {
        None
    }
}
