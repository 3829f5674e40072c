//! Ray tracing quadratic Bezier triangles: the patches of `lagrange-surface`.
//!
//! A [`Net`] is the control net of a quadratic Bezier triangle over barycentrics `w`:
//! `P(w) = sum_i w_i^2 c_i + 2 sum_{i<j} w_i w_j c_ij`. The patch lies in the convex hull
//! of its net, so the net's box bounds it, and the net of any sub-triangle of the domain
//! follows from the blossom by midpoints alone ([`split4`]).
//!
//! Intersection: the net is moved into a frame of the ray, where `x` and `y` are the
//! distances from the ray across it and `z` is the ray parameter `t`. A hit is a root of
//! `(x, y)(w) = 0`. The whole patch is first culled when a separating axis puts the ray
//! outside it (below). A patch so nearly affine in `(x, y)` that the map is one-to-one on
//! it is solved by Newton's method at once (below). Any other, curved one is solved
//! algebraically ([`super::patch_conic`]: `x = 0` and `y = 0` are two conics in the
//! barycentrics, and the pencil of conics gives all their common points without
//! subdividing, whatever the patch's size on screen or shape); where that pencil is
//! degenerate or a step of it is not trusted, the subdivision search decides. Before
//! either, a curved patch whose net spans the ray's origin is let go at once where a root
//! behind the origin bounds every other root ([`PatchSearch::left_behind`]): a shadow or
//! mirror ray leaving the patch it starts on, which otherwise costs a whole solve to find
//! only the point it left.
//!
//! The subdivision search (after Nishita's Bezier clipping and the subdivision ray tracers
//! of triangular Bezier patches): a sub-triangle is culled when a separating axis puts the
//! ray outside it: its net box, the line across the direction to its net's centroid, or an
//! edge of its corner triangle pushed out by the most the quadratic part can bulge past
//! it ([`PatchSearch::visible`] gives the bound), or when it lies outside the `t` range.
//! The rest are split in four, nearest first, until one is so nearly affine in `(x, y)`
//! that the map is one-to-one on it. There Newton's method on
//! `(u, v) = (w_1, w_2)` starts from the root of the cell's affine part (the ray's
//! barycentrics in its corner triangle, clamped into the cell) and finds its only root.
//! Since the culling is conservative (convex hull and exact bulge bounds, padded by the
//! frame's rounding and the solver's tolerance; proptests against the search without the
//! edge cull, and the algebraic roots against every root that search finds), a root the
//! patch has is never culled: the cell holding it is either solved
//! or split, and at the depth limit ([`MAX_DEPTH`], cells of 1/1024 of the patch's
//! parameter width) the cell's centroid is taken as the hit, a point of the patch within
//! the cell's box of the ray. Grazing rays are the ones that reach that depth (the
//! algebraic solve hands them on: tangent conics make a double root of its cubic); a ray
//! touching a patch twice finds both roots (in different cells, or on the two lines of the
//! pencil) and keeps the closer. Both paths accept a root by the same residual bound in
//! `(x, y)`, so [`hit_error`] bounds the hit point of either for the ray offsets. The
//! BVH over the patches ([`super::patch_bvh`]) bounds each by its exact box ([`patch_bounds`]: corners, the
//! extremes of the edge curves and the interior critical point), tighter than the net's.
//!
//! Watertightness: a root is accepted a little outside the patch ([`DOMAIN_MARGIN`], then
//! clamped onto it), so a ray through an edge that two patches share is caught by at
//! least one of them despite Newton's last-bit error (the algebraic roots, polished in
//! f64, are far inside that margin, whichever path each side takes). The shared edge's net points are
//! the same numbers in both patches and every midpoint formula below is symmetric, so
//! the cells along the edge hold bit-identical edge points on both sides.
//!
//! Counters: a ray-patch test counts as a triangle test, and every box tested (BVH node
//! or subdivision cell) as a box test.

use std::mem::MaybeUninit;

use glam::{Mat3A, Vec2, Vec3, Vec3A};

pub use super::patch_bvh::PatchBvh;
use super::patch_conic::{self, Roots};
use super::{Counters, Ray};
use crate::geometry::{gamma, Aabb};

/// A quadratic Bezier triangle's control net: corners `c_0, c_1, c_2`, then the edge
/// points `c_01, c_12, c_20`.
pub type Net = [Vec3; 6];

/// Subdivision levels at most: cells of `2^-MAX_DEPTH` of the patch's parameter width.
pub const MAX_DEPTH: u32 = 10;
/// How far outside the patch a root is still accepted (then clamped onto it), in units of
/// the solver's tolerance over the patch's size: enough to cover Newton's last-bit error
/// in the barycentrics, and so little that the sliver of extrapolated patch it admits
/// lies within the ray offsets' error bound (a convex crease's neighbour would otherwise
/// shadow the strip along the edge).
const DOMAIN_MARGIN: f32 = 8.0;
/// Newton iterations at most.
const NEWTON_STEPS: usize = 8;
/// Newton steps at most of [`PatchSearch::left_behind`]: from the affine start, a ray
/// leaving the patch converges in a few; one that does not is left to the full solve.
const LEFT_BEHIND_STEPS: usize = 4;
/// Residual of Newton's method, relative to the net's distance from the ray origin.
const RELATIVE_TOLERANCE: f32 = 2e-6;

/// The point of the patch at barycentrics `w`.
#[inline]
pub fn eval(n: &Net, w: Vec3) -> Vec3 {
    n[0] * (w.x * w.x)
        + n[1] * (w.y * w.y)
        + n[2] * (w.z * w.z)
        + (n[3] * (w.x * w.y) + n[4] * (w.y * w.z) + n[5] * (w.z * w.x)) * 2.0
}

/// A bound on the rounding error of [`eval`] per axis.
#[inline]
pub fn eval_error(n: &Net, w: Vec3) -> Vec3 {
    let w = w.abs();
    (n[0].abs() * (w.x * w.x)
        + n[1].abs() * (w.y * w.y)
        + n[2].abs() * (w.z * w.z)
        + (n[3].abs() * (w.x * w.y) + n[4].abs() * (w.y * w.z) + n[5].abs() * (w.z * w.x)) * 2.0)
        * gamma(8)
}

/// The partial derivatives `dP/du` and `dP/dv` at `w`, where `u = w_1`, `v = w_2` and
/// `w_0 = 1 - u - v`. Their cross product points to the side of the winding normal.
#[inline]
pub fn partials(n: &Net, w: Vec3) -> (Vec3, Vec3) {
    // dP/dw_i = 2 (w_i c_i + sum_{j != i} w_j c_ij).
    let d0 = (n[0] * w.x + n[3] * w.y + n[5] * w.z) * 2.0;
    let d1 = (n[3] * w.x + n[1] * w.y + n[4] * w.z) * 2.0;
    let d2 = (n[5] * w.x + n[4] * w.y + n[2] * w.z) * 2.0;
    (d1 - d0, d2 - d0)
}

/// The box of the net, which contains the patch.
pub fn bounds(n: &Net) -> Aabb {
    Aabb::from_points(n)
}

/// The box of the patch itself, tighter than its net's: per axis the quadratic takes its
/// extremes over the triangle at a corner, at an extreme of an edge curve, or at its
/// interior critical point, so the box of those points (each a point of the patch) is the
/// patch's box. Padded by their rounding and by the solver's tolerance at the patch's
/// scale (as [`hit_error`]), so a root the search accepts is never outside it.
pub fn patch_bounds(n: &Net) -> Aabb {
    let mut b = Aabb::from_points(&n[..3]);
    for k in 0..3 {
        let a = n.map(|p| p[k]);
        // The edges (corner i, edge point, corner j): the extreme of the quadratic Bezier.
        for (i, j, e) in [(0, 1, 3), (1, 2, 4), (2, 0, 5)] {
            let s = (a[i] - a[e]) / (a[i] - 2.0 * a[e] + a[j]);
            if s > 0.0 && s < 1.0 {
                let mut w = Vec3::ZERO;
                w[i] = 1.0 - s;
                w[j] = s;
                b = b.grow_point(eval(n, w));
            }
        }
        // Inside: the gradient in (u, v) vanishes, a 2x2 linear system.
        let (h11, h22) = (a[1] - 2.0 * a[3] + a[0], a[2] - 2.0 * a[5] + a[0]);
        let h12 = a[4] - a[3] - a[5] + a[0];
        let (g1, g2) = (a[0] - a[3], a[0] - a[5]);
        let det = h11 * h22 - h12 * h12;
        let (u, v) = ((g1 * h22 - g2 * h12) / det, (h11 * g2 - h12 * g1) / det);
        if u > 0.0 && v > 0.0 && u + v < 1.0 {
            b = b.grow_point(eval(n, Vec3::new(1.0 - u - v, u, v)));
        }
    }
    let net = bounds(n);
    let scale = net
        .min
        .abs()
        .max(net.max.abs())
        .max(net.extent())
        .max_element();
    let pad = Vec3::splat(scale * (4.0 * RELATIVE_TOLERANCE + gamma(16)));
    Aabb {
        min: (b.min - pad).max(net.min),
        max: (b.max + pad).min(net.max),
    }
}

/// The nets of the four sub-triangles of the domain split at its edge midpoints: corner
/// 0's, corner 1's, corner 2's and the middle one, each wound like the parent. Every
/// point is a symmetric midpoint formula, so two patches sharing an edge get the same
/// numbers on it.
#[inline]
pub fn split4(n: &Net) -> [Net; 4] {
    let [c0, c1, c2, c01, c12, c20] = *n;
    let half = |a: Vec3, b: Vec3| (a + b) * 0.5;
    // On the edges: the halves of each control leg, and the curve's midpoint.
    let (h01, h10) = (half(c0, c01), half(c1, c01));
    let (h12, h21) = (half(c1, c12), half(c2, c12));
    let (h20, h02) = (half(c2, c20), half(c0, c20));
    let s01 = ((c0 + c1) + c01 * 2.0) * 0.25;
    let s12 = ((c1 + c2) + c12 * 2.0) * 0.25;
    let s20 = ((c2 + c0) + c20 * 2.0) * 0.25;
    // Inside: the blossom at two edge midpoints meeting at corner i.
    let i0 = ((c01 + c20) + (c0 + c12)) * 0.25;
    let i1 = ((c01 + c12) + (c1 + c20)) * 0.25;
    let i2 = ((c12 + c20) + (c2 + c01)) * 0.25;
    [
        [c0, s01, s20, h01, i0, h02],
        [s01, c1, s12, h10, h12, i1],
        [s20, s12, c2, i2, h21, h20],
        [s12, s20, s01, i2, i0, i1],
    ]
}

/// The parameter-domain corners `(u, v)` of [`split4`]'s sub-triangles.
#[inline]
fn split4_domain(d: &[Vec2; 3]) -> [[Vec2; 3]; 4] {
    let [a, b, c] = *d;
    let (ab, bc, ca) = ((a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5);
    [[a, ab, ca], [ab, b, bc], [ca, bc, c], [bc, ca, ab]]
}

/// A hit on a patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchHit {
    pub t: f32,
    /// Patch index, in the numbering of the nets the BVH was built over.
    pub patch: u32,
    /// Barycentrics on the patch, inside it.
    pub b: Vec3,
}

/// A ray's frame: `x` and `y` across the ray, `z` its parameter.
#[derive(Debug, Clone, Copy)]
pub struct RayFrame {
    /// Rows `ex`, `ey` (unit, across the ray) and `ez = d / |d|^2`, so that the third
    /// coordinate of `to_frame (p - o)` is the ray parameter.
    to_frame: Mat3A,
    /// `|ez|`, the ray parameter per unit of distance along the ray.
    pub(super) ez_length: f32,
    /// The origin's largest coordinate magnitude.
    pub(super) o_max: f32,
    /// The ray's origin and direction.
    pub(super) o_a: Vec3A,
    pub(super) d: Vec3A,
}

impl RayFrame {
    pub fn new(ray: &Ray) -> RayFrame {
        let len2 = ray.d.length_squared();
        let (ex, ey) = (ray.d / len2.sqrt()).any_orthonormal_pair();
        let ez = ray.d / len2;
        RayFrame {
            to_frame: Mat3A::from_cols(ex.into(), ey.into(), ez.into()).transpose(),
            ez_length: ez.length(),
            o_max: ray.o.abs().max_element(),
            o_a: Vec3A::from(ray.o),
            d: Vec3A::from(ray.d),
        }
    }

    /// The net in the ray's frame, and the largest coordinate magnitude involved (of the
    /// points, the origin and their differences), which scales the frame's rounding error.
    #[inline]
    fn transform(&self, n: &Net) -> (Net, f32) {
        let mut out = [Vec3::ZERO; 6];
        let mut r = Vec3A::splat(self.o_max);
        for (o, p) in out.iter_mut().zip(n) {
            let p = Vec3A::from(*p);
            let q = p - self.o_a;
            r = r.max(q.abs()).max(p.abs());
            *o = (self.to_frame * q).into();
        }
        (out, r.max_element())
    }
}

/// A sub-triangle of the domain still to be searched.
#[derive(Clone, Copy)]
struct Cell {
    net: Net,
    domain: [Vec2; 3],
    depth: u32,
    /// Smallest `t` over the cell's net, for nearest-first order.
    t_near: f32,
}

/// The accepted root of one cell.
enum CellResult {
    /// No root in the cell.
    Empty,
    /// The root at these barycentrics, at ray parameter `t`.
    Root(Vec3, f32),
    /// Not decided at this size: split the cell.
    Split,
}

/// Searches one patch for the roots a ray has with it.
struct PatchSearch {
    net: Net,
    tol: f32,
    t_min: f32,
    /// Cull cells by the separating axes of their corner triangle as well as by their box
    /// (false only for the exhaustive reference the tests hold the culled search to).
    edge_cull: bool,
}

impl PatchSearch {
    /// The closest root with `t_min < t < t_max` (or, with `any`, the first found).
    fn run(&self, mut t_max: f32, any: bool, c: &mut Counters) -> Option<(f32, Vec3)> {
        let t_near = self.visible(&self.net, t_max, c)?;
        // A curved patch: solved algebraically unless the pencil is degenerate.
        if self.edge_cull && !nearly_affine(&self.net) {
            if t_near <= self.t_min && self.left_behind() {
                return None;
            }
            if let Some(roots) = patch_conic::roots(&self.net, self.tol) {
                return self.closest_root(&roots, t_max, any);
            }
        }
        // Uninitialised, as it is per patch test: each split pops one cell and pushes at
        // most four, so no more than 3 MAX_DEPTH + 1 are ever held.
        let mut stack = [const { MaybeUninit::<Cell>::uninit() }; 3 * MAX_DEPTH as usize + 2];
        stack[0].write(Cell {
            net: self.net,
            domain: [Vec2::ZERO, Vec2::X, Vec2::Y],
            depth: 0,
            t_near,
        });
        let mut top = 1;
        let mut best = None;
        while top > 0 {
            top -= 1;
            // SAFETY: entries below `top` were written and are read once each.
            let cell = unsafe { stack[top].assume_init_read() };
            if cell.t_near >= t_max {
                continue;
            }
            match self.cell(&cell, t_max) {
                CellResult::Empty => {}
                CellResult::Root(b, t) => {
                    t_max = t;
                    best = Some((t, b));
                    if any {
                        break;
                    }
                }
                CellResult::Split => {
                    let nets = split4(&cell.net);
                    let domains = split4_domain(&cell.domain);
                    let mut kids = [MaybeUninit::<Cell>::uninit(); 4];
                    let mut count = 0;
                    for (net, domain) in nets.into_iter().zip(domains) {
                        if let Some(t_near) = self.visible(&net, t_max, c) {
                            kids[count].write(Cell {
                                net,
                                domain,
                                depth: cell.depth + 1,
                                t_near,
                            });
                            count += 1;
                        }
                    }
                    // SAFETY: the first `count` kids were written.
                    let kids = unsafe {
                        std::slice::from_raw_parts_mut(kids.as_mut_ptr().cast::<Cell>(), count)
                    };
                    // Farthest pushed first, so the nearest is searched first.
                    kids.sort_unstable_by(|a, b| b.t_near.total_cmp(&a.t_near));
                    for k in kids.iter() {
                        stack[top].write(*k);
                        top += 1;
                    }
                }
            }
        }
        best
    }

    /// The cull: `None` when the net, in the ray's frame, provably holds no root with
    /// `t_min < t < t_max`, else its smallest `t`. Separating axes between the ray (the
    /// frame's `z` axis) and the patch: the net's box, the direction to the net's centroid
    /// ([`beyond_the_centroid`]), then the outward normals of the corner triangle, pushed out by the most the quadratic part can bulge past them.
    /// With `w_a w_b <= 1/4` and `w_0 w_1 + w_1 w_2 + w_2 w_0 <= 1/3`, the patch is the
    /// corner triangle's affine map plus `sum_{a<b} w_a w_b d_ab` with
    /// `d_ab = 2 c_ab - c_a - c_b`, so along an inward normal `m` it reaches no further
    /// out than `max(sum min(0, m . d) / 4, min(0, min m . d) / 3)`. Both tests are padded
    /// by the solver's tolerance, since a root is accepted with a residual up to it.
    #[inline]
    fn visible(&self, n: &Net, t_max: f32, c: &mut Counters) -> Option<f32> {
        c.box_tests += 1;
        let (mut lo, mut hi) = (n[0], n[0]);
        for p in &n[1..] {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let pad = self.tol;
        if lo.x > pad || hi.x < -pad || lo.y > pad || hi.y < -pad {
            return None;
        }
        if hi.z <= self.t_min || lo.z >= t_max {
            return None;
        }
        if self.edge_cull && (beyond_the_centroid(n, 2.0 * pad) || beyond_an_edge(n, 2.0 * pad)) {
            return None;
        }
        Some(lo.z)
    }

    /// Solve or split one cell that passed the cull.
    fn cell(&self, cell: &Cell, t_max: f32) -> CellResult {
        let n = &cell.net;
        let start = self.start(&cell.net, &cell.domain);
        if cell.depth >= MAX_DEPTH {
            // Too small to split further: the cell holds the ray, so the patch passes
            // within the cell's size of it. Newton's root if it finds one, else the start
            // (the point of the cell nearest the ray by its corner triangle).
            // The start is only taken where the whole cell lies ahead of the origin: near
            // it, the cell may be the surface a secondary ray leaves.
            return match self.newton(start) {
                Some(uv) => self.accept(uv, t_max),
                None if cell.t_near > self.t_min => self.accept(start, t_max),
                None => CellResult::Empty,
            };
        }
        if !nearly_affine(n) {
            return CellResult::Split;
        }
        match self.newton(start) {
            Some(uv) => {
                if inside(&cell.domain, uv, 0.01) {
                    self.accept(uv, t_max)
                } else {
                    // One-to-one on the cell, and its root lies elsewhere.
                    CellResult::Empty
                }
            }
            None => CellResult::Split,
        }
    }

    /// Where Newton starts in a cell: the ray's barycentrics in the cell's corner triangle
    /// (the affine part's root), clamped into the cell, as `(u, v)` of the patch; the
    /// centroid in the exhaustive reference or where the triangle is degenerate.
    #[inline]
    fn start(&self, net: &Net, d: &[Vec2; 3]) -> Vec2 {
        let centroid = (d[0] + d[1] + d[2]) / 3.0;
        if !self.edge_cull {
            return centroid;
        }
        let p = net.map(|p| Vec2::new(p.x, p.y));
        let l = Vec3::new(
            p[1].perp_dot(p[2]),
            p[2].perp_dot(p[0]),
            p[0].perp_dot(p[1]),
        );
        let sum = l.x + l.y + l.z;
        let l = (l / sum).max(Vec3::ZERO);
        let total = l.x + l.y + l.z;
        if !(total > 0.0 && total.is_finite()) {
            return centroid;
        }
        (d[0] * l.x + d[1] * l.y + d[2] * l.z) / total
    }

    /// True when the patch has no root beyond `t_min`, shown at a root behind it: the case
    /// of a ray leaving the patch (a shadow or reflection ray spawned on it), whose only
    /// root is the point it left, just behind its origin. Then neither the conic solve nor
    /// the search is needed.
    ///
    /// Newton's method finds a root `w*` with `t* <= t_min`, at
    /// `P* = P(w*)`, where the patch has unit normal `n` (in the ray's frame, turned to the
    /// ray's side: `n_z > 0`) and Jacobian `J` (least singular value `sigma`). Since `P`
    /// is quadratic, `P(w* + d) = P* + J d + Q(d)` exactly, with `Q` half its constant
    /// second derivatives, and the height over the tangent plane is the quadratic form
    /// `n . Q(d) = d^T A d <= lambda |d|^2` (`lambda`, the largest eigenvalue of `A` or 0).
    /// A root the search accepts is `P* + s e_z + eps` (`s = t - t*`, `|eps| <= e`: its
    /// and `w*`'s residuals across the ray), so
    /// - along `n`: `s n_z <= lambda |d|^2 + e`;
    /// - across `n`: `sigma |d| <= |J d| <= s tau + q |d|^2 + e`, with `tau = |e_z - n_z n|`
    ///   and `q` the most `Q` moves a unit `d` in the tangent plane.
    ///
    /// Together `sigma |d| - k |d|^2 <= c` with `k = lambda tau / n_z + q` and
    /// `c = e (1 + tau / n_z)`. The left side is concave in `|d|`, so where it exceeds `c`
    /// at both `r = 2 c / sigma` and the domain's reach `D` from `w*`, every root lies
    /// within `r` of `w*` (else within `D`), and its `t` is at most
    /// `t* + (lambda r^2 + e_n) / n_z` (`e_n` the part of `eps` along `n`). On a patch
    /// curving away from the ray (`lambda = 0`: the outside of a convex surface) that holds
    /// whatever `r`. Where the bound is not beyond `t_min`, no root is. Padded by the
    /// rounding of `n` (it is normal to `J` only up to that) and of `A`, and by a margin
    /// on `D` for the roots accepted just outside the domain.
    fn left_behind(&self) -> bool {
        let n = &self.net;
        // Newton's method, to a residual well inside the tolerance (it widens the bound),
        // from the corner triangle's point nearest the ray's origin: the point the ray
        // leaves is near it whatever the ray's direction (the affine start, along the ray,
        // is far from it on grazing rays).
        let (e1, e2) = (n[1] - n[0], n[2] - n[0]);
        let (g11, g12, g22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let (b1, b2) = (-e1.dot(n[0]), -e2.dot(n[0]));
        let gram = g11 * g22 - g12 * g12;
        let mut uv = Vec2::new(b1 * g22 - b2 * g12, g11 * b2 - g12 * b1) / gram;
        if !uv.is_finite() {
            return false;
        }
        let mut steps = 0;
        let (w, p, du, dv) = loop {
            let w = Vec3::new(1.0 - uv.x - uv.y, uv.x, uv.y);
            let p = eval(n, w);
            let (du, dv) = partials(n, w);
            if p.x.abs().max(p.y.abs()) <= self.tol * 0.25 {
                break (w, p, du, dv);
            }
            let det = du.x * dv.y - du.y * dv.x;
            steps += 1;
            if steps > LEFT_BEHIND_STEPS || det == 0.0 || !det.is_finite() {
                return false;
            }
            uv -= Vec2::new(p.x * dv.y - p.y * dv.x, du.x * p.y - du.y * p.x) / det;
        };
        if p.z > self.t_min {
            return false;
        }
        let cross = du.cross(dv);
        let normal = cross.normalize_or_zero();
        let normal = if normal.z < 0.0 { -normal } else { normal };
        if normal.z <= 0.0 {
            return false;
        }
        let TangentForm {
            d01,
            d20,
            e,
            ldu,
            ldv,
            normal_error,
            curve_error,
            lambda,
        } = TangentForm::at(n, du, dv, cross, normal);
        // What the normal's error makes of `n . J d`.
        let slope = normal_error * (ldu + ldv);
        let lambda = lambda.max(0.0);
        // The tangential parts of Q's coefficients, bounded by the form of their lengths.
        let tangential = |v: Vec3| (v - normal * normal.dot(v)).length();
        let (q1, q2, q12) = (tangential(d01), tangential(d20), tangential(e));
        let q = ((q1 + q2) * 0.5 + ((q1 - q2) * (q1 - q2) * 0.25 + q12 * q12).sqrt())
            * (1.0 + gamma(8))
            + curve_error;
        // sigma^2 = (F - sqrt(F^2 - 4 det)) / 2 with det = |du x dv|^2.
        let (f, det) = (ldu * ldu + ldv * ldv, cross.length_squared());
        let sigma =
            (2.0 * det / (f + (f * f - 4.0 * det).max(0.0).sqrt())).sqrt() * (1.0 - gamma(8));
        let residual = eval_error(n, w);
        let (ex, ey) = (
            self.tol + p.x.abs() + residual.x,
            self.tol + p.y.abs() + residual.y,
        );
        let eps = (ex * ex + ey * ey).sqrt();
        let tau = (1.0 - normal.z * normal.z).max(0.0).sqrt() + normal_error;
        let lean = tau / normal.z;
        let reach = reach(uv);
        let radius = if lambda == 0.0 {
            0.0
        } else {
            let k = lambda * lean + q;
            let sigma = sigma - slope * lean;
            let c = eps * (1.0 + lean);
            let r = 2.0 * c / sigma;
            let apart = |d: f32| sigma * d - (k * d) * d > c * (1.0 + gamma(8));
            if sigma > 0.0 && r < reach && apart(r) && apart(reach) {
                r
            } else {
                reach
            }
        };
        let across = normal.x.abs() * ex + normal.y.abs() * ey;
        let height = lambda * radius * radius + slope * radius + across;
        p.z + residual.z + height / normal.z * (1.0 + gamma(8)) <= self.t_min
    }

    /// The closest of the algebraic `roots` on the patch and in range (with `any`, the
    /// first).
    fn closest_root(&self, roots: &Roots, t_max: f32, any: bool) -> Option<(f32, Vec3)> {
        let mut best = None;
        let mut t_max = t_max;
        for w in roots.iter() {
            if let CellResult::Root(b, t) = self.accept(Vec2::new(w.y, w.z), t_max) {
                t_max = t;
                best = Some((t, b));
                if any {
                    break;
                }
            }
        }
        best
    }

    /// A root at `uv` if it is on the patch (within the margin) and in range.
    fn accept(&self, uv: Vec2, t_max: f32) -> CellResult {
        let w = Vec3::new(1.0 - uv.x - uv.y, uv.x, uv.y);
        if w.min_element() < -self.margin() {
            return CellResult::Empty;
        }
        // A root found just outside the patch must lie ahead of the origin as found:
        // clamping it onto the patch moves it along the edge, which for a ray leaving the
        // patch next to that edge can carry the point it left past the origin (a false
        // self-hit).
        if w.min_element() < 0.0 && eval(&self.net, w).z <= self.t_min {
            return CellResult::Empty;
        }
        let w = w.max(Vec3::ZERO);
        let w = w / (w.x + w.y + w.z);
        let t = eval(&self.net, w).z;
        if t > self.t_min && t < t_max {
            CellResult::Root(w, t)
        } else {
            CellResult::Empty
        }
    }

    /// How far outside the patch, in barycentrics, a root is accepted: [`DOMAIN_MARGIN`]
    /// tolerances over the net's size across the ray.
    fn margin(&self) -> f32 {
        let n = &self.net;
        let size = n[1..]
            .iter()
            .map(|p| (*p - n[0]).truncate().abs().max_element())
            .fold(0.0, f32::max);
        (DOMAIN_MARGIN * self.tol / size).min(1e-3)
    }

    /// Newton's method on `(x, y)(u, v) = 0` from `uv`: the root, if the residual falls
    /// below the tolerance.
    fn newton(&self, mut uv: Vec2) -> Option<Vec2> {
        for _ in 0..NEWTON_STEPS {
            let w = Vec3::new(1.0 - uv.x - uv.y, uv.x, uv.y);
            let p = eval(&self.net, w);
            let (du, dv) = partials(&self.net, w);
            let det = du.x * dv.y - du.y * dv.x;
            if det == 0.0 || !det.is_finite() {
                break;
            }
            let step = Vec2::new(p.x * dv.y - p.y * dv.x, du.x * p.y - du.y * p.x) / det;
            uv -= step;
            if !uv.is_finite() || uv.abs().max_element() > 4.0 {
                return None;
            }
            if step.abs().max_element() < 1e-7 {
                break;
            }
        }
        let w = Vec3::new(1.0 - uv.x - uv.y, uv.x, uv.y);
        let p = eval(&self.net, w);
        let converged = p.x.abs() <= self.tol && p.y.abs() <= self.tol;
        converged.then_some(uv)
    }
}

/// True when every net point of `n` lies more than `pad` (twice the solver's tolerance, as
/// an accepted root's residual is within it per axis) beyond the line through the ray
/// (the frame's origin in `(x, y)`) across the direction to the net's centroid: the net's
/// convex hull, hence the patch, is then on the far side. A separating axis the box and
/// the edges miss on long thin patches seen along their length (the spokes of a capped
/// fan).
#[inline]
fn beyond_the_centroid(n: &Net, pad: f32) -> bool {
    let p = n.map(|p| Vec2::new(p.x, p.y));
    let c = p.iter().fold(Vec2::ZERO, |a, &b| a + b);
    let len = c.length();
    let near = p.iter().fold(f32::INFINITY, |a, &b| a.min(b.dot(c)));
    near > pad * len
}

/// True when the ray (the frame's origin in `(x, y)`) lies more than `pad` (in units of the
/// normal's 1-norm) outside one edge of the corner triangle of `n`, beyond the most the
/// patch bulges past that edge (see [`PatchSearch::visible`]).
#[inline]
fn beyond_an_edge(n: &Net, pad: f32) -> bool {
    let p = n.map(|p| Vec2::new(p.x, p.y));
    let area2 = (p[1] - p[0]).perp_dot(p[2] - p[0]);
    let inward = if area2 < 0.0 { -1.0 } else { 1.0 };
    let d = [
        p[3] * 2.0 - p[0] - p[1],
        p[4] * 2.0 - p[1] - p[2],
        p[5] * 2.0 - p[2] - p[0],
    ];
    [(0, 1), (1, 2), (2, 0)].into_iter().any(|(a, b)| {
        let m = (p[b] - p[a]).perp() * inward;
        let k = d.map(|d| m.dot(d).min(0.0));
        let bulge = ((k[0] + k[1] + k[2]) * 0.25).max(k[0].min(k[1]).min(k[2]) / 3.0);
        -m.dot(p[a]) < bulge - pad * (m.x.abs() + m.y.abs())
    })
}

/// True when the net, seen along the ray, is so close to its corner triangle that the map
/// `(u, v) -> (x, y)` is one-to-one on the cell, with room for Newton's method: the
/// quadratic part's Jacobian is at most half the affine part's least stretch.
///
/// The map is the corner triangle's affine map `A` plus `Q(w) = sum_{a<b} w_a w_b d_ab`
/// with `d_ab = 2 c_ab - c_a - c_b`. `dQ/du = (w_0 - w_1) d_01 + w_2 (d_12 - d_20)` and
/// `dQ/dv = (w_0 - w_2) d_20 + w_1 (d_12 - d_01)` are affine in `w`, so their lengths on
/// the cell are at most their largest at its corners, and the Frobenius norm of the
/// two bounds `|dQ|`. The least singular value of the 2x2 `dA` is exact. Where
/// `|dQ| < s_min(dA)`, `F(p) - F(q) = dA (p - q) + (integral of dQ) (p - q)` vanishes only
/// at `p = q`: one root at most.
#[inline]
fn nearly_affine(n: &Net) -> bool {
    let p = n.map(|p| Vec2::new(p.x, p.y));
    let d01 = p[3] * 2.0 - p[0] - p[1];
    let d12 = p[4] * 2.0 - p[1] - p[2];
    let d20 = p[5] * 2.0 - p[2] - p[0];
    let qu = d01.length_squared().max((d12 - d20).length_squared());
    let qv = d20.length_squared().max((d12 - d01).length_squared());
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let det = e1.perp_dot(e2);
    let frob = e1.length_squared() + e2.length_squared();
    // s_min^2 = (F - sqrt(F^2 - 4 det^2)) / 2 = 2 det^2 / (F + sqrt(F^2 - 4 det^2)).
    let s_min2 = 2.0 * det * det / (frob + (frob * frob - 4.0 * det * det).max(0.0).sqrt());
    // Half the least stretch, squared: a quarter; padded by the rounding of the bound.
    4.0 * (qu + qv) * (1.0 + 1e-5) < s_min2
}

/// The second-order part of a patch at a point, as [`PatchSearch::left_behind`] and
/// [`curves_away`] bound the patch's height over its tangent plane there:
/// `P(w + d) = P(w) + J d + Q(d)` with `Q(d) = -d01 d_u^2 + 2 e d_u d_v - d20 d_v^2`, and
/// the height's quadratic form `A = [[a, b], [b, c]]` along the unit normal.
struct TangentForm {
    d01: Vec3,
    d20: Vec3,
    e: Vec3,
    /// The lengths of the partials `du`, `dv`.
    ldu: f32,
    ldv: f32,
    /// The computed unit normal's error, and what it makes of `A`.
    normal_error: f32,
    curve_error: f32,
    /// `A`'s largest eigenvalue plus `curve_error`: positive where the patch may curve
    /// toward the normal's side.
    lambda: f32,
}

impl TangentForm {
    /// The form of the net `n` at a point with partials `du`, `dv`, their cross product
    /// `cross` and the unit `normal` along it (either way).
    #[inline]
    fn at(n: &Net, du: Vec3, dv: Vec3, cross: Vec3, normal: Vec3) -> TangentForm {
        let d01 = n[3] * 2.0 - n[0] - n[1];
        let d20 = n[5] * 2.0 - n[2] - n[0];
        let e = n[4] - n[3] - n[5] + n[0];
        let (a, b, c) = (-normal.dot(d01), normal.dot(e), -normal.dot(d20));
        let (ldu, ldv) = (du.length(), dv.length());
        let normal_error = gamma(8) * (1.0 + ldu * ldv / cross.length());
        let curve_error = normal_error * (d01.length() + d20.length() + 2.0 * e.length());
        let lambda = (a + c) * 0.5 + ((a - c) * (a - c) * 0.25 + b * b).sqrt() + curve_error;
        TangentForm {
            d01,
            d20,
            e,
            ldu,
            ldv,
            normal_error,
            curve_error,
            lambda,
        }
    }
}

/// The farthest any accepted root lies from `uv` in the patch's domain: the domain's far
/// corner, and a margin for the roots accepted just outside it.
#[inline]
fn reach(uv: Vec2) -> f32 {
    [Vec2::ZERO, Vec2::X, Vec2::Y]
        .map(|corner| (corner - uv).length())
        .into_iter()
        .fold(0.0, f32::max)
        + 0.01
}

/// True when `uv` lies in the triangle `d`, up to `margin` of its barycentrics.
#[inline]
fn inside(d: &[Vec2; 3], uv: Vec2, margin: f32) -> bool {
    let (e1, e2, q) = (d[1] - d[0], d[2] - d[0], uv - d[0]);
    let det = e1.perp_dot(e2);
    let b1 = q.perp_dot(e2) / det;
    let b2 = e1.perp_dot(q) / det;
    b1 >= -margin && b2 >= -margin && 1.0 - b1 - b2 >= -margin
}

/// True when a ray leaving the patch `net` from its point at barycentrics `w` (a shadow or
/// mirror ray spawned at a hit there, its origin offset off the patch) provably has no
/// root on it ahead of its origin: then the patch test of that ray and patch can be skipped.
/// The proof costs no solve, where the full test of the patch the ray starts on is the most
/// expensive one a secondary ray runs (the cull cannot reject it, and it ends in Newton's
/// method or [`PatchSearch::left_behind`]).
///
/// At `w` the patch has unit normal `n`, turned to the ray (`n . dir > 0`). Since `P` is
/// quadratic, `P(w + d) = P(w) + J d + Q(d)` exactly, so every point of the patch (and of
/// the sliver just outside it where a root is still accepted) lies at height
/// `n . J d + d^T A d` over the tangent plane ([`PatchSearch::left_behind`] names the
/// terms): at most `rise` (`n` is normal to the computed `J` only up to its rounding, and
/// that `J` to the exact one only up to its own) where the largest eigenvalue of `A`,
/// plus its rounding, is not positive: the patch curves away from the ray's side. The ray
/// climbs from its origin's height `h` over the plane, so for `t > 0` it stays more than
/// `h - rise` from every point of the patch (`rise` also covers the climb's rounding over
/// the patch's reach), and a root needs it within `sqrt 2` tolerances of one (the residual
/// `search` accepts, at the tolerance it sets for this ray and patch; a root found just
/// outside the patch must lie ahead of the origin before it is clamped, see
/// [`PatchSearch::accept`]). Where `h - rise > 2` tolerances, there is none. (The one
/// point the full test takes without a residual, a cell's at the search's depth limit, is
/// not a root: a ray that reaches it there may be told of it by the full test, not by
/// this proof.)
///
/// The work is done on the net moved by its first corner, so that every rounding error
/// scales with the patch's size, not with its distance from the world's origin; the move
/// itself rounds each difference by at most one unit in its last place.
pub fn curves_away(net: &Net, w: Vec3, ray: &Ray) -> bool {
    let base = net[0];
    let n = net.map(|p| p - base);
    let (du, dv) = partials(&n, w);
    let cross = du.cross(dv);
    let normal = cross.normalize_or_zero();
    let normal = if normal.dot(ray.d) < 0.0 {
        -normal
    } else {
        normal
    };
    let climb = normal.dot(ray.d);
    if climb <= 0.0 || climb.is_nan() {
        return false;
    }
    let form = TangentForm::at(&n, du, dv, cross, normal);
    let (lambda, normal_error) = (form.lambda, form.normal_error);
    if lambda > 0.0 || lambda.is_nan() {
        return false;
    }
    let (ldu, ldv) = (form.ldu, form.ldv);
    let reach = reach(Vec2::new(w.y, w.z));
    // The moved net's largest coordinate: the scale of the rounding of the move, of `J`
    // (each partial sums four products of net points and weights at most 1) and of the
    // climb over the patch's reach (its box, twice over).
    let size = n.iter().fold(0.0, |m: f32, p| m.max(p.abs().max_element()));
    let rise = (normal_error * (ldu + ldv) + gamma(5) * 14.0 * size) * reach
        + (normal_error + gamma(3)) * 4.0 * size
        + gamma(2) * size;
    // The origin's height over the tangent plane at the patch's point (not its rounded
    // evaluation: less that error), less the rounding of the move and of the product.
    let lift = (ray.o - base) - eval(&n, w);
    let height = normal.dot(lift)
        - normal.abs().dot(eval_error(&n, w))
        - (gamma(4) + normal_error)
            * (lift.abs().element_sum() + (ray.o - base).abs().element_sum());
    // The tolerance `search` sets for this ray and patch (see `RayFrame::transform`).
    let o = Vec3A::from(ray.o);
    let mut r = o.abs();
    for q in net {
        let q = Vec3A::from(*q);
        r = r.max(q.abs()).max((q - o).abs());
    }
    let tol = RELATIVE_TOLERANCE * r.max_element();
    height - rise > 2.0 * tol * (1.0 + gamma(4))
}

/// Intersect `ray` (in its `frame`) with the patch `net`.
pub fn intersect_patch(
    ray: &RayFrame,
    net: &Net,
    t_max: f32,
    any: bool,
    c: &mut Counters,
) -> Option<(f32, Vec3)> {
    search(ray, net, t_max, any, true, c)
}

/// [`intersect_patch`], with or without the edge cull and the affine Newton start.
fn search(
    ray: &RayFrame,
    net: &Net,
    t_max: f32,
    any: bool,
    edge_cull: bool,
    c: &mut Counters,
) -> Option<(f32, Vec3)> {
    c.triangle_tests += 1;
    let (net, r) = ray.transform(net);
    let tol = RELATIVE_TOLERANCE * r;
    // Roots closer than the solver can tell apart from the origin are the surface a
    // secondary ray leaves (its origin is offset by more than this, see `hit_error`).
    let t_min = tol * ray.ez_length;
    PatchSearch {
        net,
        tol,
        t_min,
        edge_cull,
    }
    .run(t_max, any, c)
}

/// A bound on the error of a patch hit point, per axis: the evaluation's rounding, and the
/// solver's tolerance at the patch's own scale, so that a ray leaving the hit, offset by
/// this bound, does not find the patch again at the point it left (tested on and next to
/// patch edges, where a root is clamped onto the patch). The point is evaluated on the
/// patch at the hit's barycentrics, so how far it lies from the ray that found it (the
/// residual accepted across that ray, at the ray's scale: a far camera's tolerance is
/// larger) does not enter.
pub fn hit_error(net: &Net, w: Vec3) -> Vec3 {
    let b = bounds(net);
    let scale = b.min.abs().max(b.max.abs()).max(b.extent()).max_element();
    eval_error(net, w) + Vec3::splat(4.0 * RELATIVE_TOLERANCE * scale)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A curved net: a bump over the unit right triangle in the xy plane.
    fn bump() -> Net {
        [
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(0.5, 0.0, 0.4),
            Vec3::new(0.5, 0.5, 0.4),
            Vec3::new(0.0, 0.5, 0.4),
        ]
    }

    fn grid() -> impl Iterator<Item = Vec3> {
        (0..=8).flat_map(|i| {
            (0..=8 - i).map(move |j| {
                let (u, v) = (i as f32 / 8.0, j as f32 / 8.0);
                Vec3::new(1.0 - u - v, u, v)
            })
        })
    }

    #[test]
    fn split_nets_evaluate_like_the_parent() {
        let n = bump();
        let subs = split4(&n);
        let domains = split4_domain(&[Vec2::ZERO, Vec2::X, Vec2::Y]);
        for (s, d) in subs.iter().zip(&domains) {
            for w in grid() {
                let uv = d[0] * w.x + d[1] * w.y + d[2] * w.z;
                let parent = eval(&n, Vec3::new(1.0 - uv.x - uv.y, uv.x, uv.y));
                assert!((eval(s, w) - parent).length() < 1e-6, "{w}");
            }
        }
    }

    #[test]
    fn the_patch_box_holds_the_patch_and_is_inside_the_net_box() {
        let mut c = [0f32; 18];
        for seed in 0..200u32 {
            for (k, x) in c.iter_mut().enumerate() {
                // A cheap hash to -1..1.
                let h = (seed * 18 + k as u32).wrapping_mul(2_654_435_761) >> 8;
                *x = h as f32 / (1 << 23) as f32 - 1.0;
            }
            let n = random_net(&c, 1.5);
            let (tight, loose) = (patch_bounds(&n), bounds(&n));
            let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
            for i in 0..=64 {
                for j in 0..=64 - i {
                    let (u, v) = (i as f32 / 64.0, j as f32 / 64.0);
                    let p = eval(&n, Vec3::new(1.0 - u - v, u, v));
                    assert!(
                        p.cmpge(tight.min).all() && p.cmple(tight.max).all(),
                        "{seed}"
                    );
                    (lo, hi) = (lo.min(p), hi.max(p));
                }
            }
            assert!(tight.min.cmpge(loose.min).all() && tight.max.cmple(loose.max).all());
            // Tight: within a grid cell's reach of the sampled extremes.
            let slack = (loose.extent() * 0.01).max_element();
            assert!((tight.min - lo).abs().max_element() < slack, "{seed}");
            assert!((tight.max - hi).abs().max_element() < slack, "{seed}");
        }
    }

    #[test]
    fn partials_match_finite_differences() {
        let n = bump();
        let h = 1e-3;
        for w in grid() {
            let (du, dv) = partials(&n, w);
            let fd_u = (eval(&n, w + Vec3::new(-h, h, 0.0)) - eval(&n, w - Vec3::new(-h, h, 0.0)))
                / (2.0 * h);
            let fd_v = (eval(&n, w + Vec3::new(-h, 0.0, h)) - eval(&n, w - Vec3::new(-h, 0.0, h)))
                / (2.0 * h);
            assert!(
                (du - fd_u).length() < 1e-3 && (dv - fd_v).length() < 1e-3,
                "{w}"
            );
        }
    }

    fn closest(net: &Net, ray: &Ray) -> Option<(f32, Vec3)> {
        intersect_patch(
            &RayFrame::new(ray),
            net,
            f32::INFINITY,
            false,
            &mut Counters::default(),
        )
    }

    #[test]
    fn rays_down_onto_the_bump_hit_the_point_above_them() {
        let n = bump();
        for w in grid() {
            let p = eval(&n, w);
            let ray = Ray {
                o: p + Vec3::new(0.01, -0.02, 2.0),
                d: Vec3::new(-0.01, 0.02, -2.0) * 0.5,
            };
            let (t, b) = closest(&n, &ray).unwrap_or_else(|| panic!("missed {w}"));
            assert!((t - 2.0).abs() < 1e-4, "{w}: t {t}");
            assert!((eval(&n, b) - p).length() < 1e-4, "{w}: {b}");
            let any = intersect_patch(
                &RayFrame::new(&ray),
                &n,
                f32::INFINITY,
                true,
                &mut Counters::default(),
            );
            assert!(any.is_some());
            // Not past t_max.
            let short = intersect_patch(
                &RayFrame::new(&ray),
                &n,
                t * 0.99,
                false,
                &mut Counters::default(),
            );
            assert!(short.is_none(), "{w}");
        }
    }

    #[test]
    fn a_ray_through_the_bump_twice_gets_the_nearer_hit() {
        // Horizontally through the bump's dome along y = 0.3, where the patch is
        // z = 0.8 (w0 w1 + 0.21) with w0 + w1 = 0.7: from 0.168 at its edges to 0.266 in
        // the middle, so at z = 0.22 the ray goes in and out.
        let n = bump();
        let top = eval(&n, Vec3::new(0.35, 0.35, 0.3));
        for (o, d) in [
            (Vec3::new(-1.0, 0.3, 0.22), Vec3::X),
            (Vec3::new(2.0, 0.3, 0.22), -Vec3::X),
        ] {
            let ray = Ray { o, d };
            let (t, b) = closest(&n, &ray).expect("hits the dome");
            let p = eval(&n, b);
            // The nearer of the two crossings is the one on the ray's side of the top.
            assert!((p.x - top.x) * d.x < 0.0, "{p} from {o}");
            assert!((ray.o + ray.d * t - p).length() < 1e-4);
        }
    }

    /// The ray leaving `net` at barycentrics `w` along `d` (normalised, as the renderer's
    /// shadow and mirror rays are), its origin offset off
    /// the patch as the renderer offsets it.
    pub(in crate::accel) fn leaving(net: &Net, w: Vec3, d: Vec3) -> Ray {
        let (du, dv) = partials(net, w);
        let ng = du.cross(dv).normalize();
        let d = d.normalize();
        let o = crate::accel::offset::offset_ray_origin(eval(net, w), hit_error(net, w), ng, d);
        Ray { o, d }
    }

    /// [`PatchSearch::left_behind`] for `ray` and `net`, set up as [`search`] sets it up.
    fn left_behind(net: &Net, ray: &Ray) -> bool {
        let frame = RayFrame::new(ray);
        let (local, r) = frame.transform(net);
        let tol = RELATIVE_TOLERANCE * r;
        PatchSearch {
            net: local,
            tol,
            t_min: tol * frame.ez_length,
            edge_cull: true,
        }
        .left_behind()
    }

    #[test]
    fn rays_leaving_the_dome_leave_it_behind_unless_they_cross_it_again() {
        let n = bump();
        // Up from the dome's outside, whatever the direction: it curves away from them.
        for w in grid().filter(|w| w.min_element() > 0.05) {
            let (du, dv) = partials(&n, w);
            let ng = du.cross(dv).normalize();
            for tangent in [Vec3::ZERO, du, dv * -3.0, (du - dv) * 5.0] {
                let d = ng + tangent.reject_from(ng);
                let ray = leaving(&n, w, d);
                assert!(left_behind(&n, &ray), "{w} {d}");
                assert!(closest(&n, &ray).is_none(), "{w} {d}");
            }
        }
        // From the inside of its first crossing along y = 0.3 at z = 0.22, toward the second:
        // not left behind, and the second crossing is the hit.
        let (o, d) = (Vec3::new(-1.0, 0.3, 0.22), Vec3::X);
        let (t, b) = closest(&n, &Ray { o, d }).expect("hits the dome");
        let ray = leaving(&n, b, d);
        assert!(!left_behind(&n, &ray));
        let (t2, _) = closest(&n, &ray).expect("the second crossing");
        assert!(t2 > 0.05 && ray.o.x + t2 > o.x + t + 0.05, "{t2}");
    }

    /// Barycentrics on and next to the three edges of a patch: `inset` in from the edge
    /// opposite each corner (negative: outside it), at 15 points along it.
    fn along_the_edges(inset: f32) -> impl Iterator<Item = Vec3> {
        (1..16).flat_map(move |i| {
            let s = i as f32 / 16.0;
            (0..3).map(move |k| {
                let mut w = Vec3::ZERO;
                w[k] = inset;
                w[(k + 1) % 3] = (1.0 - inset) * s;
                w[(k + 2) % 3] = (1.0 - inset) * (1.0 - s);
                w
            })
        })
    }

    /// Shadow and mirror rays spawned on the dome's outside on and next to its edges (by
    /// the renderer's offset rule), in directions all round the normal down to grazing
    /// ones: the dome lies below every tangent plane, so none may find it again. A root
    /// found just outside an edge is clamped onto the patch; its `t` must not then move
    /// ahead of the origin.
    #[test]
    fn rays_leaving_the_dome_at_its_edges_do_not_hit_it_again() {
        let n = bump();
        let mut c = Counters::default();
        for inset in [0.0, 1e-7, 1e-5, 1e-4, 1e-3] {
            for w in along_the_edges(inset) {
                let (du, dv) = partials(&n, w);
                let ng = du.cross(dv).normalize();
                let (e1, e2) = ng.any_orthonormal_pair();
                for k in 0..16 {
                    let a = k as f32 * std::f32::consts::TAU / 16.0;
                    for lift in [1.0, 0.2, 0.02, 0.002] {
                        let d = ng * lift + e1 * a.cos() + e2 * a.sin();
                        let ray = leaving(&n, w, d);
                        let frame = RayFrame::new(&ray);
                        let hit = intersect_patch(&frame, &n, f32::INFINITY, false, &mut c);
                        assert!(hit.is_none(), "from {w} along {d}: {hit:?}");
                        let any = intersect_patch(&frame, &n, f32::INFINITY, true, &mut c);
                        assert!(any.is_none(), "any-hit from {w} along {d}: {any:?}");
                    }
                }
            }
        }
    }

    /// A hit's point (the patch at the reported barycentrics, which the renderer shades
    /// and spawns rays from) lies on the ray (`t` is its parameter) up to the residual the
    /// solver accepts across the ray, the tolerance at the ray's scale, widened by the
    /// clamp of a root found just outside an edge ([`DOMAIN_MARGIN`]), for rays aimed at
    /// and just past the patch's edges from all round it. Not so for grazing rays, whose
    /// hit at the depth limit is a point of the last cell the ray passes (within its size):
    /// they are counted apart.
    #[test]
    fn a_hit_at_an_edge_lies_on_the_ray_within_the_residual_bound() {
        let n = bump();
        let mut c = Counters::default();
        let (mut hits, mut grazing, mut bad) = (0, 0, Vec::new());
        for inset in [0.0, 1e-6, 1e-4, -1e-7, -1e-6, -1e-5] {
            for w in along_the_edges(inset) {
                let target = eval(&n, w);
                for k in 0..12 {
                    let a = k as f32 * std::f32::consts::TAU / 12.0;
                    for (height, reach) in [(3.0, 0.5), (1.0, 3.0), (0.3, 3.0)] {
                        let o = target + Vec3::new(a.cos() * reach, a.sin() * reach, height);
                        let ray = Ray { o, d: target - o };
                        let frame = RayFrame::new(&ray);
                        let Some((t, b)) =
                            intersect_patch(&frame, &n, f32::INFINITY, false, &mut c)
                        else {
                            continue;
                        };
                        let (du, dv) = partials(&n, b);
                        if du.cross(dv).normalize().dot(ray.d.normalize()).abs() < 0.05 {
                            grazing += 1;
                            continue;
                        }
                        hits += 1;
                        let tol = RELATIVE_TOLERANCE * frame.transform(&n).1;
                        let bound = (1.0 + DOMAIN_MARGIN) * tol * 2.0
                            + ((ray.o.abs() + (ray.d * t).abs()) * gamma(3)).max_element();
                        let off = (eval(&n, b) - (ray.o + ray.d * t)).length();
                        if off > bound {
                            bad.push((inset, w, o, off, bound));
                        }
                    }
                }
            }
        }
        assert!(
            bad.is_empty(),
            "{} of {hits}: {:?}",
            bad.len(),
            &bad[..bad.len().min(8)]
        );
        assert!(hits > 1000 && grazing < hits / 5, "{hits} {grazing}");
    }

    #[test]
    fn grazing_rays_at_the_top_of_the_dome_hit_or_pass_consistently() {
        // Tangent rays just above and just below the dome's highest line.
        let n = [
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, -1.0, 1.0),
            Vec3::new(0.5, 0.0, 1.0),
            Vec3::new(-0.5, 0.0, 1.0),
        ];
        let top = (0..=200)
            .flat_map(|i| (0..=200 - i).map(move |j| (i, j)))
            .map(|(i, j)| {
                let (u, v) = (i as f32 / 200.0, j as f32 / 200.0);
                eval(&n, Vec3::new(1.0 - u - v, u, v))
            })
            .fold(Vec3::ZERO, |a, p| if p.z > a.z { p } else { a });
        // Along the highest point's y (the edges arch only to 0.5, below it).
        let mut c = Counters::default();
        let below = Ray {
            o: Vec3::new(-3.0, top.y, top.z * 0.999),
            d: Vec3::X,
        };
        assert!(
            intersect_patch(&RayFrame::new(&below), &n, f32::INFINITY, false, &mut c).is_some()
        );
        let above = Ray {
            o: Vec3::new(-3.0, top.y, top.z * 1.01),
            d: Vec3::X,
        };
        assert!(
            intersect_patch(&RayFrame::new(&above), &n, f32::INFINITY, false, &mut c).is_none()
        );
    }

    /// A random curved net: corners in the unit cube, edge points off the chord
    /// midpoints by up to `bend` (from 8 numbers in -1..1 and 9 in 0..1).
    pub(in crate::accel) fn random_net(c: &[f32], bend: f32) -> Net {
        let v = |k: usize| Vec3::new(c[k], c[k + 1], c[k + 2]);
        let [p0, p1, p2] = [v(0), v(3), v(6)];
        [
            p0,
            p1,
            p2,
            (p0 + p1) * 0.5 + (v(9) - 0.5) * bend,
            (p1 + p2) * 0.5 + (v(12) - 0.5) * bend,
            (p2 + p0) * 0.5 + (v(15) - 0.5) * bend,
        ]
    }

    /// A ray from `eye` (3 numbers in -1..1, pushed out to distance 3) through the point
    /// of `net` at the barycentrics of 2 numbers in 0..1, off it by `miss`.
    pub(in crate::accel) fn ray_at(net: &Net, eye: &[f32], b: &[f32], miss: f32) -> (Ray, Vec3) {
        let (u, v) = if b[0] + b[1] > 1.0 {
            (1.0 - b[0], 1.0 - b[1])
        } else {
            (b[0], b[1])
        };
        let w = Vec3::new(1.0 - u - v, u, v);
        let eye = Vec3::new(eye[0], eye[1], eye[2]);
        let o = eye.normalize_or(Vec3::Z) * 3.0;
        let target = eval(net, w) + Vec3::new(miss, -miss, miss * 0.5);
        (Ray { o, d: target - o }, w)
    }

    /// Whether the point of `net` at barycentrics `b` lies on `ray` (within 1e-5 of it):
    /// a root, as opposed to a cell's point the search returns at its depth limit.
    fn on_ray(net: &Net, ray: &Ray, b: Vec3) -> bool {
        let p = eval(net, b) - ray.o;
        p.cross(ray.d).length() / ray.d.length() < 1e-5
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]

        /// The edge and centroid culls never reject a net the ray passes through.
        #[test]
        fn the_cull_keeps_every_net_a_ray_hits(
            c in proptest::collection::vec(-1f32..1.0, 18),
            eye in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0f32..2.0,
        ) {
            let net = random_net(&c, bend);
            let (ray, w) = ray_at(&net, &eye, &b, 0.0);
            let (local, r) = RayFrame::new(&ray).transform(&net);
            let tol = RELATIVE_TOLERANCE * r;
            proptest::prop_assert!(!beyond_an_edge(&local, 2.0 * tol));
            proptest::prop_assert!(!beyond_the_centroid(&local, 2.0 * tol));
            // And so does each sub-net (a cell two levels down) holding the point.
            let uv = Vec2::new(w.y, w.z);
            let root = [Vec2::ZERO, Vec2::X, Vec2::Y];
            for (sub, d) in split4(&local).iter().zip(split4_domain(&root)) {
                for (subsub, dd) in split4(sub).iter().zip(split4_domain(&d)) {
                    if inside(&dd, uv, 0.0) {
                        proptest::prop_assert!(!beyond_an_edge(subsub, 2.0 * tol));
                        proptest::prop_assert!(!beyond_the_centroid(subsub, 2.0 * tol));
                    }
                }
            }
        }

        /// The culled search finds the roots the exhaustive one (box cull only, Newton
        /// from the centroid) finds, and any-hit agrees with closest-hit. A root is a
        /// hit within the solver's tolerance of the ray; a grazing ray's hit at the depth
        /// limit is a point of a cell near it, which the tighter cull may rightly drop.
        #[test]
        fn the_culled_search_finds_the_roots_of_the_exhaustive_one(
            c in proptest::collection::vec(-1f32..1.0, 18),
            eye in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0f32..2.0,
            miss in -0.2f32..0.2,
        ) {
            let net = random_net(&c, bend);
            let (ray, _) = ray_at(&net, &eye, &b, miss);
            let frame = RayFrame::new(&ray);
            let mut k = Counters::default();
            let fast = search(&frame, &net, f32::INFINITY, false, true, &mut k);
            let slow = search(&frame, &net, f32::INFINITY, false, false, &mut k);
            let any = search(&frame, &net, f32::INFINITY, true, true, &mut k);
            proptest::prop_assert_eq!(any.is_some(), fast.is_some());
            let root = |h: Option<(f32, Vec3)>| h.filter(|&(_, b)| on_ray(&net, &ray, b));
            if let Some((ts, _)) = root(slow) {
                let (tf, _) = fast.expect("the culled search misses a root");
                proptest::prop_assert!(tf <= ts + 1e-4, "{} behind {}", tf, ts);
            }
            if let Some((tf, _)) = root(fast) {
                let (ts, _) = slow.expect("the exhaustive search misses a root");
                proptest::prop_assert!(ts <= tf + 1e-4, "{} behind {}", ts, tf);
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(1000))]

        /// A ray leaving a patch that `left_behind` lets go has no root beyond its origin
        /// by the exhaustive search.
        #[test]
        fn a_patch_left_behind_has_no_root_ahead(
            c in proptest::collection::vec(-1f32..1.0, 18),
            dir in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0f32..1.5,
        ) {
            let net = random_net(&c, bend);
            let (_, w) = ray_at(&net, &[0.0; 3], &b, 0.0);
            let d = Vec3::new(dir[0], dir[1], dir[2]).normalize_or(Vec3::Z);
            let ray = leaving(&net, w, d);
            if left_behind(&net, &ray) {
                let frame = RayFrame::new(&ray);
                let mut k = Counters::default();
                let hit = search(&frame, &net, f32::INFINITY, false, false, &mut k);
                let root = hit.filter(|&(_, b)| on_ray(&net, &ray, b));
                proptest::prop_assert!(root.is_none(), "{:?}", root);
            }
        }
    }

    #[test]
    fn most_rays_leaving_random_patches_are_left_behind_at_once() {
        let mut c = [0f32; 26];
        let (mut behind, mut tried) = (0, 0);
        for seed in 0..400u32 {
            for (k, x) in c.iter_mut().enumerate() {
                let h = (seed * 26 + k as u32).wrapping_mul(2_654_435_761) >> 8;
                *x = h as f32 / (1 << 24) as f32;
            }
            let s = c.map(|x| 2.0 * x - 1.0);
            let net = random_net(&s[..18], 0.05 * c[18]);
            let (_, w) = ray_at(&net, &[0.0; 3], &c[19..21], 0.0);
            let ray = leaving(
                &net,
                w,
                Vec3::new(s[21], s[22], s[23]).normalize_or(Vec3::Z),
            );
            tried += 1;
            behind += left_behind(&net, &ray) as u32;
        }
        assert!(behind * 100 >= tried * 60, "{behind} of {tried}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]

        /// A ray leaving a patch that `curves_away` lets go has no root ahead of its
        /// origin by the exhaustive search, nor any hit by the patch test, at any place and
        /// scale.
        #[test]
        fn a_patch_curving_away_has_no_root_ahead(
            c in proptest::collection::vec(-1f32..1.0, 18),
            dir in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0f32..1.5,
            size in 0.001f32..1.0,
            shift in 0f32..100.0,
        ) {
            let net = random_net(&c, bend).map(|p| p * size + Vec3::new(1.0, -2.0, 3.0) * shift);
            let (_, w) = ray_at(&net, &[0.0; 3], &b, 0.0);
            let d = Vec3::new(dir[0], dir[1], dir[2]).normalize_or(Vec3::Z);
            let ray = leaving(&net, w, d);
            if curves_away(&net, w, &ray) {
                let frame = RayFrame::new(&ray);
                let mut k = Counters::default();
                let hit = search(&frame, &net, f32::INFINITY, false, false, &mut k);
                let root = hit.filter(|&(_, b)| on_ray(&net, &ray, b));
                proptest::prop_assert!(root.is_none(), "{:?}", root);
                let hit = intersect_patch(&frame, &net, f32::INFINITY, false, &mut k);
                proptest::prop_assert!(hit.is_none(), "{:?}", hit);
            }
        }
    }

    /// A ray leaving a sheared, nearly flat patch just inside an edge, whose root lies just
    /// outside the patch behind the origin: clamped onto the patch, that root's point
    /// would lie ahead of the origin, a self-hit `accept` refuses (found by a review's
    /// float32 emulation; `curves_away` lets the ray go, and the patch test must agree).
    #[test]
    fn a_root_behind_the_origin_is_not_clamped_ahead_of_it() {
        let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        let net = [
            v(9.146122, 2.012478, 1.997987),
            v(10.146122, 2.012478, 1.997987),
            v(11.012049, 2.427258, 1.997987),
            v(9.646122, 2.012478, 2.001408),
            v(10.579085, 2.219868, 2.001408),
            v(10.079085, 2.219868, 2.001408),
        ];
        let w = v(0.658249, 0.341721, 2.98e-5);
        let ray = leaving(&net, w, v(0.851950, 0.391111, 0.348157));
        let frame = RayFrame::new(&ray);
        let hit = intersect_patch(&frame, &net, f32::INFINITY, false, &mut Counters::default());
        assert!(hit.is_none(), "{hit:?}");
        assert!(curves_away(&net, w, &ray));
    }

    /// Rays leaving the convex side of the dome (up) or of the bowl, its mirror image
    /// (down), are all let go by `curves_away`; rays leaving their concave sides never.
    /// Both sit away from the world's origin, as a mesh's patches do, small against their
    /// coordinates (the ray offsets scale with those, the proof's rounding with the size).
    #[test]
    fn rays_leaving_the_convex_side_are_let_go_and_the_concave_side_never() {
        let away = Vec3::new(10.0, 20.0, 30.0);
        let dome = bump().map(|p| p + away);
        let bowl = bump().map(|p| Vec3::new(p.x, p.y, -p.z) + away);
        let dirs = [Vec3::new(0.3, 0.2, 1.0), Vec3::new(-0.5, 0.4, 0.6), Vec3::Z];
        let (mut convex, mut tried) = (0, 0);
        for (net, up_is_convex) in [(dome, true), (bowl, false)] {
            for w in grid().filter(|w| w.min_element() > 0.05) {
                let (du, dv) = partials(&net, w);
                let ng = du.cross(dv).normalize();
                for d in dirs.into_iter().flat_map(|d| [d, -d]) {
                    let side = ng.dot(d.normalize());
                    if side.abs() < 0.1 {
                        continue;
                    }
                    let away = curves_away(&net, w, &leaving(&net, w, d));
                    if (side > 0.0) == up_is_convex {
                        tried += 1;
                        convex += away as u32;
                    } else {
                        assert!(!away, "concave side let go at {w} along {d}");
                    }
                }
            }
        }
        assert_eq!(convex, tried);
        assert!(tried > 100, "{tried}");
    }

    /// The roots of `ray` with `net` the exhaustive search finds, each next one searched
    /// beyond the last (so roots closer than that step count once), true roots only.
    fn exhaustive_roots(net: &Net, ray: &Ray) -> Vec<f32> {
        let frame = RayFrame::new(ray);
        let (local, r) = frame.transform(net);
        let tol = RELATIVE_TOLERANCE * r;
        let mut search = PatchSearch {
            net: local,
            tol,
            t_min: tol * frame.ez_length,
            edge_cull: false,
        };
        let mut out = Vec::new();
        let mut k = Counters::default();
        while let Some((t, b)) = search.run(f32::INFINITY, false, &mut k) {
            if on_ray(net, ray, b) {
                out.push(t);
            }
            search.t_min = t + 1e-3;
        }
        out
    }

    /// The algebraic roots' ray parameters, or `None` where it falls back to the search.
    fn conic_roots(net: &Net, ray: &Ray) -> Option<Vec<f32>> {
        let frame = RayFrame::new(ray);
        let (local, r) = frame.transform(net);
        let roots = patch_conic::roots(&local, RELATIVE_TOLERANCE * r)?;
        Some(roots.iter().map(|&w| eval(&local, w).z).collect())
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(400))]

        /// Where the pencil of conics decides, it finds every root the exhaustive search
        /// finds, the farther ones too (a shadow ray's any-hit may stop at any of them).
        #[test]
        fn the_conic_solve_finds_every_root(
            c in proptest::collection::vec(-1f32..1.0, 18),
            eye in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0.2f32..2.0,
            miss in -0.2f32..0.2,
        ) {
            let net = random_net(&c, bend);
            let (ray, _) = ray_at(&net, &eye, &b, miss);
            if let Some(found) = conic_roots(&net, &ray) {
                for t in exhaustive_roots(&net, &ray) {
                    proptest::prop_assert!(
                        found.iter().any(|f| (f - t).abs() < 2e-3),
                        "root at {} not in {:?}", t, found
                    );
                }
            }
        }
    }

    #[test]
    fn the_conic_solve_decides_most_curved_patches_and_leaves_flat_ones() {
        let mut c = [0f32; 24];
        let (mut decided, mut tried) = (0, 0);
        for seed in 0..400u32 {
            for (k, x) in c.iter_mut().enumerate() {
                let h = (seed * 24 + k as u32).wrapping_mul(2_654_435_761) >> 8;
                *x = h as f32 / (1 << 24) as f32;
            }
            let s = c.map(|x| 2.0 * x - 1.0);
            let net = random_net(&s[..18], 0.5 + c[23]);
            let (ray, _) = ray_at(&net, &s[18..21], &c[21..23], 0.0);
            tried += 1;
            if let Some(found) = conic_roots(&net, &ray) {
                decided += 1;
                // The ray was aimed at a point of the patch.
                assert!(!found.is_empty(), "{seed}");
            }
        }
        assert!(decided * 100 >= tried * 95, "{decided} of {tried}");
        // A flat patch: both conics are line pairs through the line at infinity. Every
        // member of the pencil splits into that line and one through the root, so where
        // the rounded cubic does not vanish the split still finds the root.
        let flat = [
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(0.0, 0.5, 0.0),
        ];
        let ray = Ray {
            o: Vec3::new(0.2, 0.3, 1.0),
            d: Vec3::new(0.1, 0.05, -1.0),
        };
        let (t, _) = closest(&flat, &ray).expect("hits the flat patch");
        if let Some(found) = conic_roots(&flat, &ray) {
            assert!(found.iter().any(|f| (f - t).abs() < 1e-5), "{found:?}, {t}");
        }
        // In a plane holding the ray, one coordinate across the ray vanishes on the whole
        // patch: no pencil, the search decides.
        let along = Ray {
            o: Vec3::new(-1.0, 0.3, 0.0),
            d: Vec3::X,
        };
        assert!(conic_roots(&flat, &along).is_none());
    }

    /// On the bunny's outline, where rays graze its patches, every pixel whose ray has a
    /// root with some patch (by the exhaustive search over all patches) is hit by the BVH
    /// and the culled, algebraic test, and no nearer than that root.
    #[test]
    fn the_bunny_outline_keeps_every_grazing_hit() {
        use crate::method::{Method, PatchShading};
        let mesh = crate::mesh::load("assets/meshes/bunny.obj").unwrap();
        let method = Method::LagrangeSurface {
            alpha_milli: 750,
            shading: PatchShading::Geometric,
        };
        let prepared = crate::smoothing::prepare(&mesh, method).unwrap();
        let crate::smoothing::Field::LagrangeSurface(f) = prepared.field else {
            panic!("wrong field")
        };
        let nets = &f.patches;
        let scene = crate::render::SceneFile::default()
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        let rays = scene.camera.rays(256, 256);
        let bvh = PatchBvh::build(nets);
        let mut k = Counters::default();
        let mut checked = 0;
        for y in 40..74 {
            for x in 76..128 {
                let ray = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
                let frame = RayFrame::new(&ray);
                let want = nets
                    .iter()
                    .filter_map(|n| {
                        let (t, b) = search(&frame, n, f32::INFINITY, false, false, &mut k)?;
                        on_ray(n, &ray, b).then_some(t)
                    })
                    .min_by(f32::total_cmp);
                let got = bvh.intersect(nets, &ray, f32::INFINITY, None, &mut k);
                if let Some(t) = want {
                    checked += 1;
                    let h = got.unwrap_or_else(|| panic!("pixel ({x}, {y}) misses a root at {t}"));
                    assert!(h.t <= t * (1.0 + 1e-4), "({x}, {y}): {} behind {t}", h.t);
                }
            }
        }
        assert!(checked > 100, "{checked}");
    }

    #[test]
    fn bvh_and_brute_force_agree_with_each_patch_tested_alone() {
        // A row of bumps at different heights.
        let nets: Vec<Net> = (0..40)
            .map(|k| {
                let o = Vec3::new((k % 8) as f32 * 0.7, (k / 8) as f32 * 0.7, 0.1 * k as f32);
                bump().map(|p| p + o)
            })
            .collect();
        let bvh = PatchBvh::build(&nets);
        let brute = PatchBvh::brute_force(&nets);
        let mut c = Counters::default();
        for i in 0..60 {
            for j in 0..40 {
                let ray = Ray {
                    o: Vec3::new(i as f32 * 0.1 - 0.3, j as f32 * 0.1 - 0.3, 10.0),
                    d: Vec3::new(0.05, 0.02, -1.0),
                };
                let want = nets
                    .iter()
                    .enumerate()
                    .filter_map(|(k, n)| closest(n, &ray).map(|(t, _)| (t, k)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let got = bvh.intersect(&nets, &ray, f32::INFINITY, None, &mut c);
                let all = brute.intersect(&nets, &ray, f32::INFINITY, None, &mut c);
                assert_eq!(got.map(|h| h.patch as usize), want.map(|w| w.1));
                assert_eq!(all.map(|h| h.patch), got.map(|h| h.patch));
                assert_eq!(
                    bvh.occluded(&nets, &ray, f32::INFINITY, None, &mut c),
                    want.is_some()
                );
            }
        }
        assert!(c.box_tests > 0 && c.triangle_tests > 0);
    }
}
