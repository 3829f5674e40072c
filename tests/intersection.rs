//! The ray-triangle test against an f64 reference, degenerate triangles, the BVH against
//! brute force, and pbrt-v4's Reintersect property: a ray spawned from a hit with
//! `offset_ray_origin` never hits its own triangle.

mod common;

use glam::{DVec3, Vec3};
use lagrt::accel::offset::{hit_point, offset_ray_origin};
use lagrt::accel::triangle::{intersect, RayPre};
use lagrt::accel::{BruteForce, Bvh, Counters, Intersect, Ray};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn vec3(r: f32) -> impl Strategy<Value = Vec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

fn tri(r: f32) -> impl Strategy<Value = [Vec3; 3]> {
    [vec3(r), vec3(r), vec3(r)]
}

/// The exact-ish answer: Moller-Trumbore in f64 on the f32 inputs. Returns
/// `(t, barycentrics, determinant relative to |d| |e1| |e2|)`.
fn reference(ray: &Ray, p: &[Vec3; 3]) -> Option<(f64, DVec3, f64)> {
    let (o, d) = (ray.o.as_dvec3(), ray.d.as_dvec3());
    let [p0, p1, p2] = p.map(|v| v.as_dvec3());
    let (e1, e2) = (p1 - p0, p2 - p0);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    let scale = d.length() * e1.length() * e2.length();
    if det == 0.0 || scale == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - p0;
    let u = s.dot(pv) * inv;
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    let t = e2.dot(q) * inv;
    Some((t, DVec3::new(1.0 - u - v, u, v), det.abs() / scale))
}

/// Twice the area relative to the squared longest edge: how far from degenerate.
fn fatness(p: &[Vec3; 3]) -> f64 {
    let [p0, p1, p2] = p.map(|v| v.as_dvec3());
    let area2 = (p1 - p0).cross(p2 - p0).length();
    let l = (p1 - p0)
        .length()
        .max((p2 - p0).length())
        .max((p2 - p1).length());
    area2 / (l * l).max(f64::MIN_POSITIVE)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, failure_persistence: None, rng_seed: RngSeed::Fixed(0x1a9e_0002), ..ProptestConfig::default() })]

    /// Hit or miss as the f64 reference says, except within a tiny margin of an edge;
    /// t and barycentrics close.
    #[test]
    fn agrees_with_an_f64_reference(
        p in tri(1.0),
        o in vec3(3.0),
        b in (-0.3f32..1.3, -0.3f32..1.3),
    ) {
        prop_assume!(fatness(&p) > 1e-3);
        // Aim at a point with barycentrics (1 - b0 - b1, b0, b1): inside or just outside.
        let target = p[0] * (1.0 - b.0 - b.1) + p[1] * b.0 + p[2] * b.1;
        let ray = Ray { o, d: target - o };
        prop_assume!(ray.d.length() > 1e-3);
        let Some((t_ref, b_ref, rel_det)) = reference(&ray, &p) else {
            return Ok(());
        };
        prop_assume!(rel_det > 1e-3); // not grazing
        let got = intersect(&RayPre::new(&ray), &p, f32::INFINITY);
        let margin = 1e-4;
        let inside = b_ref.min_element() > margin && t_ref > margin;
        let outside = b_ref.min_element() < -margin || t_ref < -margin;
        if inside {
            let (t, bary) = got.expect("reference hits, f32 test misses");
            prop_assert!((t as f64 - t_ref).abs() <= 1e-4 * t_ref.max(1.0), "t {t} vs {t_ref}");
            prop_assert!((bary.as_dvec3() - b_ref).abs().max_element() < 1e-4,
                "b {bary:?} vs {b_ref:?}");
            prop_assert!((bary.x + bary.y + bary.z - 1.0).abs() < 1e-5);
        } else if outside {
            prop_assert!(got.is_none(), "reference misses ({b_ref:?}, t {t_ref}), f32 hits {got:?}");
        }
        // The range is honoured: the hit is refused once the range ends short of it.
        if let Some((t, _)) = got {
            prop_assert!(intersect(&RayPre::new(&ray), &p, t * 0.999).is_none());
            prop_assert!(t > 0.0);
        }
    }

    /// Triangles with repeated corners or exactly collinear corners are never hit.
    #[test]
    fn never_hits_a_degenerate_triangle(
        a in (-8i32..8, -8i32..8, -8i32..8),
        v in (-4i32..4, -4i32..4, -4i32..4),
        k in (-3i32..4, -3i32..4),
        o in vec3(20.0),
        aim in vec3(8.0),
        repeated in any::<bool>(),
    ) {
        let f = |t: (i32, i32, i32)| Vec3::new(t.0 as f32, t.1 as f32, t.2 as f32);
        let (a, v) = (f(a), f(v));
        // Small integers: the collinear corners are exact in f32.
        let p = if repeated {
            [a, a, a + v * k.0 as f32]
        } else {
            [a, a + v * k.0 as f32, a + v * k.1 as f32]
        };
        // Aim at the segment itself as well as anywhere.
        for target in [aim, a, p[1], p[2], (p[1] + p[2]) * 0.5] {
            let ray = Ray { o, d: target - o };
            if ray.d == Vec3::ZERO {
                continue;
            }
            let pre = RayPre::new(&ray);
            prop_assert!(intersect(&pre, &p, f32::INFINITY).is_none(), "hit {p:?} with {ray:?}");
            let mut c = Counters::default();
            prop_assert!(Bvh::build(&[p]).intersect(&ray, f32::INFINITY, &mut c).is_none());
            prop_assert!(BruteForce::new(&[p]).intersect(&ray, f32::INFINITY, &mut c).is_none());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, rng_seed: RngSeed::Fixed(0x1a9e_0003), ..ProptestConfig::default() })]

    /// The BVH answers exactly as brute force: the same t, the same triangle up to ties,
    /// the same any-hit answer, on random triangle soups and rays.
    #[test]
    fn bvh_finds_what_brute_force_finds(
        tris in prop::collection::vec(tri(1.0), 1..300),
        seed in any::<u64>(),
        shrink in 0.02f32..0.5,
    ) {
        // Small triangles scattered in the box, so the tree has depth and empty space.
        let tris: Vec<[Vec3; 3]> = tris
            .iter()
            .map(|t| {
                let c = t[0];
                [c, c + (t[1] - c) * shrink, c + (t[2] - c) * shrink]
            })
            .collect();
        let bvh = Bvh::build(&tris);
        let brute = BruteForce::new(&tris);
        let mut rng = common::Rng::new(seed);
        let mut c = Counters::default();
        let mut hits = 0;
        for i in 0..200 {
            let o = rng.unit() * rng.range(0.0, 3.0);
            // Half the rays anywhere, half at a point of some triangle, so some hit.
            let aim = if i % 2 == 0 {
                rng.ball()
            } else {
                let t = &tris[(rng.0.next_u64() % tris.len() as u64) as usize];
                let b = common::uniform_barycentric(rng.next_f64(), rng.next_f64());
                t[0] * b.x + t[1] * b.y + t[2] * b.z
            };
            let ray = Ray { o, d: aim - o };
            let t_max = if rng.range(0.0, 1.0) < 0.3 { rng.range(0.0, 3.0) } else { f32::INFINITY };
            let a = bvh.intersect(&ray, t_max, &mut c);
            let b = brute.intersect(&ray, t_max, &mut c);
            match (a, b) {
                (None, None) => {}
                (Some(a), Some(b)) => {
                    hits += 1;
                    prop_assert_eq!(a.t, b.t, "t differs: {:?} vs {:?}", a, b);
                    if a.tri != b.tri {
                        // A tie: the other triangle is hit at exactly the same t.
                        let other = intersect(&RayPre::new(&ray), &tris[b.tri as usize], f32::INFINITY);
                        prop_assert_eq!(other.map(|h| h.0), Some(a.t));
                        let mine = intersect(&RayPre::new(&ray), &tris[a.tri as usize], f32::INFINITY);
                        prop_assert_eq!(mine.map(|h| h.0), Some(a.t));
                    } else {
                        prop_assert_eq!(a.b, b.b);
                    }
                }
                (a, b) => prop_assert!(false, "BVH {:?} vs brute force {:?} for {:?}", a, b, ray),
            }
            prop_assert_eq!(
                bvh.occluded(&ray, t_max, &mut c),
                brute.occluded(&ray, t_max, &mut c)
            );
        }
        prop_assert!(hits > 0, "no ray hit any of {} triangles", tris.len());
    }

    /// pbrt-v4's Reintersect: from a hit, rays spawned in any direction from the offset
    /// origin never hit the triangle they left, far from the origin as near it.
    #[test]
    fn spawned_rays_never_hit_their_own_triangle(
        p in tri(1.0),
        scale in prop::sample::select(vec![1e-4f32, 1.0, 1e3]),
        offset in prop::sample::select(vec![0.0f32, 10.0, 1e4]),
        seed in any::<u64>(),
    ) {
        prop_assume!(fatness(&p) > 1e-4);
        let p = p.map(|v| v * scale + Vec3::splat(offset));
        let Some(ng) = lagrt::geometry::triangle_normal(p[0], p[1], p[2]) else {
            return Ok(());
        };
        let mut rng = common::Rng::new(seed);
        let mut spawned_from = 0;
        for _ in 0..50 {
            // A ray from somewhere to a random interior point.
            let (u, v) = (rng.range(0.0, 1.0), rng.range(0.0, 1.0));
            let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
            let target = p[0] * (1.0 - u - v) + p[1] * u + p[2] * v;
            let o = target + rng.unit() * (scale * 4.0);
            let ray = Ray { o, d: target - o };
            let Some((_, b)) = intersect(&RayPre::new(&ray), &p, f32::INFINITY) else {
                continue;
            };
            let (hp, err) = hit_point(&p, b);
            spawned_from += 1;
            for _ in 0..8 {
                let w = rng.unit();
                let so = offset_ray_origin(hp, err, ng, w);
                let spawned = Ray { o: so, d: w };
                prop_assert!(
                    intersect(&RayPre::new(&spawned), &p, f32::INFINITY).is_none(),
                    "spawned ray {spawned:?} from {hp:?} hits its own triangle {p:?}"
                );
            }
        }
        prop_assert!(spawned_from > 0, "no ray aimed at {p:?} hit it");
    }
}

/// The case proptest found: exactly collinear corners that the sheared edge functions
/// called a hit before degenerate triangles were rejected.
#[test]
fn collinear_triangle_found_by_proptest_is_not_hit() {
    let p = [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.0, -1.0, 0.0),
        Vec3::new(0.0, 2.0, 3.0),
    ];
    let ray = Ray {
        o: Vec3::new(4.918859, -15.832138, -14.95843),
        d: Vec3::new(-4.918859, 16.332138, 16.458431),
    };
    assert!(intersect(&RayPre::new(&ray), &p, f32::INFINITY).is_none());
    let mut c = Counters::default();
    assert!(Bvh::build(&[p])
        .intersect(&ray, f32::INFINITY, &mut c)
        .is_none());
    assert!(BruteForce::new(&[p])
        .intersect(&ray, f32::INFINITY, &mut c)
        .is_none());
}
