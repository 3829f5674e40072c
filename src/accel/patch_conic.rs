//! The algebraic ray-patch test: the roots of a ray with a quadratic Bezier triangle
//! from the pencil of two conics, without subdividing.
//!
//! Why: the subdivision search ([`super::patch`]) splits a curved patch until each cell is
//! nearly affine along the ray, tens of cells deep on a large patch seen at its outline or
//! on the long thin patches of a capped fan. Here the cost does not depend on the patch's
//! shape or size on screen.
//!
//! In the ray's frame (`x`, `y` across the ray, `z` its parameter) the ray is the line
//! `x = y = 0`, and each coordinate of the patch is a quadratic form of the barycentrics:
//! `x(w) = w^T X w` with the symmetric matrix `X` of the net's `x` coordinates (corners on
//! the diagonal, edge points off it). The hits are the common points of the two conics
//! `X` and `Y` inside the triangle `w >= 0`. Every member `X + s Y` of their pencil passes
//! through those points, and the ones with `det(X + s Y) = 0`, the real roots of a cubic
//! in `s`, are pairs of lines. A pair of real lines holds every real common point (it
//! holds all four), so the lines of one member, each met with one of the conics in a
//! quadratic, give every candidate. Each is polished by Newton's method on `(u, v)` in
//! f64 and kept where its residual is within the search's tolerance; the caller takes `t` from the patch point
//! there, as it does for the search's roots.
//!
//! The split of a degenerate conic `C = l m^T + m l^T` follows Richter-Gebert
//! (*Perspectives on Projective Geometry*, 2011, 11.3): `adj(C) = -p p^T` for the lines'
//! common point `p`, and `C + [p]_x` has rank one, its rows and columns the two lines.
//!
//! Every step that could lose a root is checked, and the caller falls back to the
//! subdivision search ([`roots`] returns `None`) when one fails:
//! - a pencil whose cubic vanishes (both conics degenerate: a flat patch, or a patch in a
//!   plane holding the ray) or has a double root (tangent conics: a grazing ray);
//! - no member that splits into real lines (all common points are then touching points);
//! - computed lines that do not reproduce their member to 1e-7 (a root of the cubic too
//!   inexact to split);
//! - a line lying in the conic it is met with, or meeting it nearly tangentially
//!   ([`NEAR_TANGENT`]: a ray grazing the patch, whose two close roots the search
//!   resolves as it did before);
//! - a candidate near the triangle that Newton does not polish into a root, or moves far
//!   (a tangent line, or a root too close to another to tell apart).
//!
//! Since every member vanishes at the common points whatever its `s` (`Y` vanishes there),
//! an inexact root of the cubic costs accuracy of the lines only, which the reconstruction
//! check bounds and Newton's polish repairs. The roots returned satisfy the search's
//! residual bound in f64, so [`super::patch::hit_error`] bounds their hit points as it
//! does the search's.

use glam::{DMat3, DVec2, DVec3, Vec3};

use super::patch::Net;

/// Most roots a ray has with a quadratic patch (two lines, each meeting a conic twice).
pub const MAX_ROOTS: usize = 4;
/// How far outside the triangle (in barycentrics) a candidate is still polished: the
/// caller's own margin is far smaller, so a root it accepts is never dropped here.
const CANDIDATE_MARGIN: f64 = 0.05;
/// A line pair whose common point `p` (of the member scaled to entries of at most 1) has
/// `|p|^2` at least this is split well enough that no other member is tried.
const WELL_SEPARATED: f64 = 1e-3;
/// A line meets a conic nearly tangentially when its quadratic's discriminant is within
/// this of its coefficients' scale squared: two roots closer than about `1e-3` of the
/// line's span (the subdivision search's depth limit), which the search decides.
const NEAR_TANGENT: f64 = 1e-6;
/// Newton steps of the polish at most.
const POLISH_STEPS: usize = 6;
/// How far (in `(u, v)`) the polish may move a candidate before the split is not trusted.
const POLISH_REACH: f64 = 1e-2;

/// The roots of a ray with a patch, as barycentrics (summing to 1, within
/// [`CANDIDATE_MARGIN`] of the triangle).
#[derive(Debug, Clone, Copy, Default)]
pub struct Roots {
    len: usize,
    at: [Vec3; MAX_ROOTS],
}

impl Roots {
    fn push(&mut self, w: DVec3) {
        self.at[self.len] = w.as_vec3();
        self.len += 1;
    }

    pub fn iter(&self) -> impl Iterator<Item = &Vec3> {
        self.at[..self.len].iter()
    }
}

/// The symmetric matrix of one coordinate of the net: `w^T M w` is that coordinate of the
/// patch at barycentrics `w`.
fn conic(n: &Net, axis: usize) -> DMat3 {
    let c = n.map(|p| f64::from(p[axis]));
    DMat3::from_cols(
        DVec3::new(c[0], c[3], c[5]),
        DVec3::new(c[3], c[1], c[4]),
        DVec3::new(c[5], c[4], c[2]),
    )
}

/// The adjugate of a symmetric matrix (its rows, the cross products of column pairs).
fn adjugate(m: &DMat3) -> DMat3 {
    let (a, b, c) = (m.x_axis, m.y_axis, m.z_axis);
    DMat3::from_cols(b.cross(c), c.cross(a), a.cross(b))
}

/// `tr(A B)` of two symmetric matrices.
fn trace_product(a: &DMat3, b: &DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

fn max_abs(m: &DMat3) -> f64 {
    m.x_axis
        .abs()
        .max(m.y_axis.abs())
        .max(m.z_axis.abs())
        .max_element()
}

/// The real roots of `c[3] s^3 + c[2] s^2 + c[1] s + c[0]` (Cardano, trigonometric where
/// all three are real), each polished by two Newton steps; `None` near a double root.
fn cubic_roots(c: [f64; 4]) -> Option<([f64; 3], usize)> {
    let (a, b, d) = (c[2] / c[3], c[1] / c[3], c[0] / c[3]);
    let q = (a * a - 3.0 * b) / 9.0;
    let r = (2.0 * a * a * a - 9.0 * a * b + 27.0 * d) / 54.0;
    let (r2, q3) = (r * r, q * q * q);
    if !(r2.is_finite() && q3.is_finite()) || (r2 - q3).abs() <= 1e-9 * r2.abs().max(q3.abs()) {
        return None;
    }
    let mut s = [0.0; 3];
    let count = if r2 < q3 {
        let theta = (r / q3.sqrt()).clamp(-1.0, 1.0).acos();
        let k = -2.0 * q.sqrt();
        let third = std::f64::consts::TAU / 3.0;
        for (i, s) in s.iter_mut().enumerate() {
            *s = k * ((theta + third * i as f64) / 3.0).cos() - a / 3.0;
        }
        3
    } else {
        let big = -r.signum() * (r.abs() + (r2 - q3).sqrt()).cbrt();
        let small = if big == 0.0 { 0.0 } else { q / big };
        s[0] = big + small - a / 3.0;
        1
    };
    for s in &mut s[..count] {
        for _ in 0..2 {
            let f = ((*s + a) * *s + b) * *s + d;
            let df = (3.0 * *s + 2.0 * a) * *s + b;
            if df != 0.0 {
                *s -= f / df;
            }
        }
    }
    Some((s, count))
}

/// The two lines of the degenerate conic `c` (normalised to entries of at most 1), or
/// `None` when they are not real or do not reproduce `c`; with the lines' quality, the
/// squared norm of their common point (larger is better separated).
fn split(c: &DMat3) -> Option<(DVec3, DVec3, f64)> {
    let b = adjugate(c);
    let diag = DVec3::new(b.x_axis.x, b.y_axis.y, b.z_axis.z);
    let i = if diag.x.abs() >= diag.y.abs() && diag.x.abs() >= diag.z.abs() {
        0
    } else if diag.y.abs() >= diag.z.abs() {
        1
    } else {
        2
    };
    // Real lines: adj(C) = -p p^T is negative semidefinite.
    let quality = -diag[i];
    if quality.is_nan() || quality <= 1e-14 {
        return None;
    }
    let p = b.col(i) / quality.sqrt();
    let cross = DMat3::from_cols(
        DVec3::new(0.0, -p.z, p.y),
        DVec3::new(p.z, 0.0, -p.x),
        DVec3::new(-p.y, p.x, 0.0),
    );
    let d = *c + cross;
    // The largest entry's row and column.
    let (mut row, mut col, mut best) = (0, 0, -1.0);
    for k in 0..3 {
        for j in 0..3 {
            let x = d.col(k)[j].abs();
            if x > best {
                (row, col, best) = (j, k, x);
            }
        }
    }
    let l = d.row(row);
    let m = d.col(col);
    let rebuilt = outer(l, m) + outer(m, l);
    let k = trace_product(c, &rebuilt) / trace_product(&rebuilt, &rebuilt);
    let residual = max_abs(&(*c - rebuilt * k));
    (k.is_finite() && residual <= 1e-7).then_some((l, m, quality))
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The points of line `l` on conic `e`, as barycentrics `w` (summing to 1) near the
/// triangle; `None` when the line lies in the conic or nearly touches it.
fn meet(l: DVec3, e: &DMat3, out: &mut [DVec3; 2]) -> Option<usize> {
    // Two points spanning the line, from its largest coefficient.
    let k = if l.x.abs() >= l.y.abs() && l.x.abs() >= l.z.abs() {
        0
    } else if l.y.abs() >= l.z.abs() {
        1
    } else {
        2
    };
    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
    let mut a = DVec3::ZERO;
    a[i] = l[k];
    a[k] = -l[i];
    let mut b = DVec3::ZERO;
    b[j] = l[k];
    b[k] = -l[j];
    // w = alpha a + beta b on the conic: a homogeneous quadratic in (alpha, beta).
    let (ea, eb) = (*e * a, *e * b);
    let (qa, qb, qc) = (a.dot(ea), a.dot(eb), b.dot(eb));
    let scale = qa.abs().max(qb.abs()).max(qc.abs());
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let disc = qb * qb - qa * qc;
    let near = NEAR_TANGENT * scale * scale;
    if disc < -near {
        return Some(0);
    }
    if disc <= near {
        // Nearly tangent: two roots too close for the polish to tell apart, or none.
        return None;
    }
    let q = -(qb + disc.sqrt().copysign(qb));
    if q == 0.0 {
        return None;
    }
    let mut count = 0;
    for (alpha, beta) in [(q, qa), (qc, q)] {
        let w = a * alpha + b * beta;
        let sum = w.x + w.y + w.z;
        // Not at infinity, and near the triangle.
        if sum.abs() > 1e-12 * w.abs().max_element() {
            let w = w / sum;
            if w.min_element() >= -CANDIDATE_MARGIN {
                out[count] = w;
                count += 1;
            }
        }
    }
    Some(count)
}

/// `(x, y)` of the patch at `(u, v)` and the Jacobian's columns.
fn residual(x: &DMat3, y: &DMat3, uv: DVec2) -> (DVec2, DVec2, DVec2) {
    let w = DVec3::new(1.0 - uv.x - uv.y, uv.x, uv.y);
    let (xw, yw) = (*x * w, *y * w);
    let f = DVec2::new(w.dot(xw), w.dot(yw));
    let du = DVec2::new(xw.y - xw.x, yw.y - yw.x) * 2.0;
    let dv = DVec2::new(xw.z - xw.x, yw.z - yw.x) * 2.0;
    (f, du, dv)
}

/// Newton's method from `w`: the root's `(u, v)` if the residual falls within `tol` and
/// the root is within [`POLISH_REACH`] of the start.
fn polish(x: &DMat3, y: &DMat3, w: DVec3, tol: f64) -> Option<DVec2> {
    let start = DVec2::new(w.y, w.z);
    let accept = |f: DVec2, uv: DVec2| {
        let ok = f.x.abs() <= tol && f.y.abs() <= tol && (uv - start).length() <= POLISH_REACH;
        ok.then_some(uv)
    };
    let mut uv = start;
    for _ in 0..POLISH_STEPS {
        let (f, du, dv) = residual(x, y, uv);
        let det = du.x * dv.y - du.y * dv.x;
        let converged = f.x.abs() <= tol * 1e-3 && f.y.abs() <= tol * 1e-3;
        if converged || det == 0.0 || !det.is_finite() {
            // The residual at `uv` is `f`: no need to evaluate it again.
            return accept(f, uv);
        }
        uv -= DVec2::new(f.x * dv.y - f.y * dv.x, du.x * f.y - du.y * f.x) / det;
    }
    let (f, _, _) = residual(x, y, uv);
    accept(f, uv)
}

/// Every root of the ray (the frame's `z` axis) with the patch `local` (its net in the
/// ray's frame) within [`CANDIDATE_MARGIN`] of the triangle, where the residual `(x, y)`
/// is at most `tol`; `None` when the pencil is degenerate or a step is not trusted (see
/// the module comment), and the subdivision search must decide.
pub fn roots(local: &Net, tol: f32) -> Option<Roots> {
    let (x, y) = (conic(local, 0), conic(local, 1));
    let (sx, sy) = (max_abs(&x), max_abs(&y));
    if !(sx > 0.0 && sy > 0.0) {
        return None;
    }
    // The pencil of the conics scaled to entries of at most 1.
    let (xn, yn) = (x * sx.recip(), y * sy.recip());
    let (ax, ay) = (adjugate(&xn), adjugate(&yn));
    let d = [
        xn.determinant(),
        trace_product(&ax, &yn),
        trace_product(&xn, &ay),
        yn.determinant(),
    ];
    if d.iter().all(|d| d.abs() <= 1e-10) {
        return None;
    }
    // Members `X + s Y`, or `s X + Y` when that cubic's lead is the larger.
    let y_lead = d[3].abs() >= d[0].abs();
    let cubic = if y_lead { d } else { [d[3], d[2], d[1], d[0]] };
    let (ss, count) = cubic_roots(cubic)?;
    let mut best: Option<(DVec3, DVec3, f64, bool)> = None;
    for &s in &ss[..count] {
        let (mx, my) = if y_lead { (1.0, s) } else { (s, 1.0) };
        let member = xn * mx + yn * my;
        let scale = max_abs(&member);
        if !(scale > 0.0 && scale.is_finite()) {
            continue;
        }
        if let Some((l, m, quality)) = split(&(member * scale.recip())) {
            if best.is_none_or(|b| quality > b.2) {
                // Met with the conic the member leans on less, so that the points are on
                // both.
                best = Some((l, m, quality, my.abs() >= mx.abs()));
            }
            // Any real pair holds every root: the first well-separated one will do.
            if quality >= WELL_SEPARATED {
                break;
            }
        }
    }
    let (l, m, _, with_x) = best?;
    let e = if with_x { &xn } else { &yn };
    let tol = f64::from(tol);
    let mut out = Roots::default();
    for line in [l, m] {
        let mut pts = [DVec3::ZERO; 2];
        let n = meet(line, e, &mut pts)?;
        for w in &pts[..n] {
            let uv = polish(&x, &y, *w, tol)?;
            out.push(DVec3::new(1.0 - uv.x - uv.y, uv.x, uv.y));
        }
    }
    Some(out)
}
