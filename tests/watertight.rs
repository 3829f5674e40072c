//! Watertightness (pbrt-v4's Triangle/Watertight): a closed mesh lets no ray through,
//! whether the ray is random, aimed exactly at a vertex, or aimed at a point of an edge.

mod common;

use common::Rng;
use glam::{DVec3, Vec3};
use lagrt::accel::{BruteForce, Bvh, Counters, Intersect, Ray};
use lagrt::mesh::{self, PolyMesh};
use lagrt::render::{Pass, NO_FACE};

/// `builtin:icosphere:4` with every vertex moved radially by up to 10%: still closed and
/// star-shaped about the origin, but with no regular structure the test could rely on.
fn jittered_sphere(seed: u64) -> PolyMesh {
    let mut m = mesh::load("builtin:icosphere:4").unwrap();
    let mut rng = Rng::new(seed);
    for p in &mut m.positions {
        *p *= rng.range(0.9, 1.1);
    }
    m
}

/// Every ray must hit: in the BVH (closest and any hit) all of them, in brute force
/// every `brute_every`-th (it tests every triangle per ray).
fn all_hit(tris: &[[Vec3; 3]], rays: &[Ray], brute_every: usize, what: &str) {
    let bvh = Bvh::build(tris);
    let brute = BruteForce::new(tris);
    let mut c = Counters::default();
    for (i, ray) in rays.iter().enumerate() {
        assert!(
            bvh.intersect(ray, f32::INFINITY, &mut c).is_some(),
            "{what}: BVH lets ray {i} through: {ray:?}"
        );
        assert!(
            i % brute_every != 0 || brute.intersect(ray, f32::INFINITY, &mut c).is_some(),
            "{what}: brute force lets ray {i} through: {ray:?}"
        );
        assert!(
            bvh.occluded(ray, f32::INFINITY, &mut c),
            "{what}: BVH any-hit lets ray {i} through: {ray:?}"
        );
    }
}

#[test]
fn random_rays_from_inside_a_jittered_sphere_all_hit() {
    for seed in 0..4 {
        let m = jittered_sphere(seed);
        let tris = corners(&m);
        let mut rng = Rng::new(100 + seed);
        let rays: Vec<Ray> = (0..20_000)
            .map(|_| Ray {
                o: rng.ball() * 0.85,
                d: rng.unit(),
            })
            .collect();
        all_hit(&tris, &rays, 16, "random rays");
    }
}

fn corners(m: &PolyMesh) -> Vec<[Vec3; 3]> {
    common::corners(m)
}

#[test]
fn rays_aimed_exactly_at_vertices_and_edges_all_hit() {
    let m = jittered_sphere(7);
    let tris = corners(&m);
    let mut rng = Rng::new(8);
    let mut rays = Vec::new();
    // From several inside points to every vertex exactly.
    for _ in 0..3 {
        let o = rng.ball() * 0.5;
        for &p in &m.positions {
            rays.push(Ray { o, d: p - o });
        }
    }
    // To points of every edge: the midpoint and random points, as rounded to f32.
    for t in &tris {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let o = rng.ball() * 0.5;
            rays.push(Ray {
                o,
                d: (a + b) * 0.5 - o,
            });
            let s = rng.range(0.0, 1.0);
            rays.push(Ray {
                o,
                d: a + (b - a) * s - o,
            });
        }
    }
    // And from the exact centre along axis directions through vertices (ties in the
    // permutation of the watertight test).
    for d in [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z] {
        rays.push(Ray { o: Vec3::ZERO, d });
    }
    all_hit(&tris, &rays, 4, "aimed rays");
}

/// A closed convex mesh rendered from 50 random views: a background pixel whose four
/// neighbours all see the mesh lies inside the (convex) silhouette, so it is a crack.
#[test]
fn renders_of_a_closed_mesh_have_no_cracks() {
    let m = mesh::load("builtin:icosphere:3").unwrap();
    let mut rng = Rng::new(50);
    let size = 48u32;
    let mut hits = 0usize;
    for view in 0..50 {
        let eye = rng.unit() * rng.range(1.6, 4.0);
        let target = rng.ball() * 0.3;
        let scene = format!(
            "[camera]\neye = [{}, {}, {}]\ntarget = [{}, {}, {}]\nfov = {}\n",
            eye.x,
            eye.y,
            eye.z,
            target.x,
            target.y,
            target.z,
            rng.range(40.0, 80.0)
        );
        let (frame, _) = common::render(&m, &scene, size, Pass::FaceId);
        let at = |x: u32, y: u32| frame.face[(y * size + x) as usize];
        for y in 1..size - 1 {
            for x in 1..size - 1 {
                if at(x, y) != NO_FACE {
                    hits += 1;
                    continue;
                }
                let around = [at(x - 1, y), at(x + 1, y), at(x, y - 1), at(x, y + 1)];
                assert!(
                    around.contains(&NO_FACE),
                    "view {view}: background pixel ({x}, {y}) inside the silhouette ({scene})"
                );
            }
        }
    }
    assert!(hits > 50 * 200, "the views see the mesh ({hits} pixels)");
}

#[test]
fn a_far_away_jittered_sphere_is_still_watertight() {
    // Recentred on load, so a mesh 1e6 from the origin traces like one at it.
    let m = common::transformed(&jittered_sphere(3), 1.0, DVec3::splat(1e6));
    let tris = corners(&m);
    let mut rng = Rng::new(9);
    let rays: Vec<Ray> = (0..5_000)
        .map(|_| Ray {
            o: rng.ball() * 0.85,
            d: rng.unit(),
        })
        .collect();
    all_hit(&tris, &rays, 16, "far sphere");
}
