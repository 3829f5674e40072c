//! Normal accuracy against the analytic surface a coarse mesh approximates: points sampled
//! uniformly by area over the flat triangles, each method's shading normal compared with
//! the true normal at the closest surface point, the mean angle (area-weighted, as the
//! sampling is uniform by area). Run with `--nocapture` to see the figures.

mod common;

use glam::DVec3;
use lagrt::mesh;
use lagrt::smoothing::phong::PhongField;
use lagrt::smoothing::{Field, SurfacePoint, TriMesh};

const SAMPLES: usize = 20_000;
const RANKED: [&str; 4] = [
    "lagrange-quadratic:pn",
    "phong",
    "lagrange-curve:16",
    "flat",
];

/// Points uniform by area over the triangles of `tri`, fixed seed.
fn area_uniform_points(tri: &TriMesh) -> Vec<SurfacePoint> {
    let mut cdf = Vec::with_capacity(tri.tris.len());
    let mut total = 0.0;
    for t in 0..tri.tris.len() as u32 {
        let [a, b, c] = tri.corners(t);
        total += 0.5 * (b - a).cross(c - a).length() as f64;
        cdf.push(total);
    }
    let mut rng = common::Rng::new(0x5eed_1a9e);
    (0..SAMPLES)
        .map(|_| {
            let x = rng.next_f64() * total;
            let t = cdf.partition_point(|&c| c < x).min(cdf.len() - 1) as u32;
            let b = common::uniform_barycentric(rng.next_f64(), rng.next_f64());
            common::surface_point(tri, t, b)
        })
        .collect()
}

/// Mean angle in degrees between `field`'s normals at `points` and `truth`.
/// The angle is atan2(|n x t|, n.t) in f64: acos of an f32 dot product cannot resolve
/// angles below about 0.02 degrees.
fn mean_error(field: &Field, tri: &TriMesh, points: &[SurfacePoint], truth: &[DVec3]) -> f64 {
    let normals = common::evaluate(field, tri, points);
    let sum: f64 = normals
        .iter()
        .zip(truth)
        .map(|((n, _), t)| {
            let n = n.as_dvec3();
            n.cross(*t).length().atan2(n.dot(*t)).to_degrees()
        })
        .sum();
    sum / points.len() as f64
}

/// Mean angle in degrees between each method's shading normal and the analytic normal,
/// over the same area-uniform points of `source`'s triangles.
fn mean_errors(source: &str, methods: &[&str]) -> Vec<f64> {
    let mesh = mesh::load(source).unwrap();
    let analytic = mesh.analytic.expect("a primitive with an analytic surface");
    // The triangles are the same under every normal-field method: sample them once.
    let tri = TriMesh::from_poly(&mesh);
    let points = area_uniform_points(&tri);
    let truth: Vec<DVec3> = points
        .iter()
        .map(|h| analytic.closest_point(h.p.as_dvec3()).1)
        .collect();
    methods
        .iter()
        .map(|m| {
            let prepared = common::prepare_method(&mesh, m);
            assert_eq!(
                prepared.mesh.tris, tri.tris,
                "{m} traces the mesh's own triangles"
            );
            mean_error(&prepared.field, &prepared.mesh, &points, &truth)
        })
        .collect()
}

fn report(source: &str) -> Vec<f64> {
    let mut methods = RANKED.to_vec();
    methods.extend([
        "lagrange-quadratic:average",
        "lagrange-quadratic:faces",
        "lagrange-curve:16:chord",
    ]);
    let errors = mean_errors(source, &methods);
    println!("{source}: mean normal error (degrees) over {SAMPLES} area-uniform points");
    for (m, e) in methods.iter().zip(&errors) {
        println!("  {m:28} {e:8.4}");
    }
    errors[..RANKED.len()].to_vec()
}

/// Assert `e` (the errors of `methods`) strictly increases.
fn assert_ranked(source: &str, e: &[f64], methods: &[&str]) {
    for w in 0..e.len() - 1 {
        assert!(
            e[w] < e[w + 1],
            "{source}: {} ({:.4}) should be below {} ({:.4})",
            methods[w],
            e[w],
            methods[w + 1],
            e[w + 1]
        );
    }
}

#[test]
fn ranking_on_the_torus() {
    let e = report("builtin:torus:24x12");
    assert_ranked("torus", &e, &RANKED);
    // PN mid-edge normals clearly beat plain interpolation here.
    assert!(e[0] < 0.75 * e[1], "pn {:.4} vs phong {:.4}", e[0], e[1]);
}

#[test]
fn ranking_on_the_uv_sphere() {
    let e = report("builtin:uv-sphere:16x12");
    // The expected order pn < phong does not hold on a sphere under this measure, and
    // cannot: with vertex normals N_i = P_i (radial, as on a unit sphere), phong gives
    // normalise(sum b_i P_i) = normalise(p), which IS the analytic normal at the closest
    // point of p. Phong's error here is only its vertex normals' (the mean rule is off
    // radial by hundredths of a degree on uneven bands), see the test below. On a sphere
    // the PN rule reduces to the average rule (v_ij = 0 as (P_j - P_i).(P_i + P_j) = 0),
    // and the P2 field tilts off radial where a triangle's edges differ in length.
    assert!(e[1] <= e[0], "phong {:.4} vs pn {:.4}", e[1], e[0]);
    assert_ranked(
        "uv-sphere",
        &[e[0], e[2], e[3]],
        &[RANKED[0], RANKED[2], RANKED[3]],
    );
    assert_ranked("uv-sphere", &e[1..], &RANKED[1..]);
}

#[test]
fn phong_with_radial_vertex_normals_is_exact_on_a_sphere() {
    let mesh = mesh::load("builtin:uv-sphere:16x12").unwrap();
    let tri = TriMesh::from_poly(&mesh);
    let points = area_uniform_points(&tri);
    let truth: Vec<DVec3> = points.iter().map(|h| h.p.as_dvec3().normalize()).collect();
    let radial = Field::Phong(PhongField {
        vertex_normals: mesh.positions.iter().map(|p| p.normalize()).collect(),
    });
    let e = mean_error(&radial, &tri, &points, &truth);
    println!("uv-sphere:16x12, phong with radial vertex normals: {e:.6} degrees");
    assert!(e < 1e-3, "{e}");
}
