//! Hard cases for every normal field and every method: each mesh below must give finite,
//! unit shading normals and finite shadow-ray origins everywhere on every triangle, and
//! render at 48x48 without a non-finite sample or a panic.

mod common;

use std::f64::consts::TAU;

use glam::{DVec3, Vec3};
use lagrt::flow::{self, RunConfig};
use lagrt::mesh::{primitives, PolyMesh};

/// Barycentrics that cover a triangle: corners, edge midpoints, centroid and a grid.
fn barycentrics() -> Vec<Vec3> {
    let mut b = vec![
        Vec3::X,
        Vec3::Y,
        Vec3::Z,
        Vec3::new(0.5, 0.5, 0.0),
        Vec3::new(0.0, 0.5, 0.5),
        Vec3::new(0.5, 0.0, 0.5),
        Vec3::splat(1.0 / 3.0),
    ];
    let n = 8;
    for i in 0..=n {
        for j in 0..=n - i {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            b.push(Vec3::new(u, v, 1.0 - u - v));
        }
    }
    b
}

/// Check every method on `mesh` as the module says, rendered from the fitted view.
fn check(mesh: &PolyMesh) {
    check_seen_by(mesh, "");
}

/// [`check`], rendered with the scene text `scene` (a camera that can see the mesh).
fn check_seen_by(mesh: &PolyMesh, scene: &str) {
    let bary = barycentrics();
    for method in common::METHODS {
        let prepared = common::prepare_method(mesh, method);
        let tri = &prepared.mesh;
        let points: Vec<_> = (0..tri.tris.len() as u32)
            .flat_map(|t| bary.iter().map(move |&b| common::surface_point(tri, t, b)))
            .collect();
        assert!(!points.is_empty(), "{} / {method}: no triangle", mesh.name);
        for (hit, (n, shadow)) in points
            .iter()
            .zip(common::evaluate(&prepared.field, tri, &points))
        {
            assert!(
                n.is_finite() && (n.length() - 1.0).abs() < 1e-4,
                "{} / {method}: normal {n} at tri {} b {}",
                mesh.name,
                hit.tri,
                hit.b
            );
            assert!(
                shadow.is_finite(),
                "{} / {method}: shadow point {shadow} at tri {} b {}",
                mesh.name,
                hit.tri,
                hit.b
            );
        }
        let cfg = RunConfig {
            method: Some(method.parse().unwrap()),
            scene: lagrt::render::SceneFile::parse(scene).unwrap(),
            size: Some((48, 48)),
            threads: 1,
            ..Default::default()
        };
        let out = flow::run(mesh, &cfg, None, None)
            .unwrap_or_else(|e| panic!("{} / {method}: {e}", mesh.name));
        assert_eq!(out.record.nonfinite_samples, 0, "{} / {method}", mesh.name);
        // An all-background frame has no sample to be non-finite: the mesh must be seen.
        let seen = common::object_pixels(&out.frame);
        assert!(seen > 0, "{} / {method}: no pixel sees the mesh", mesh.name);
    }
}

fn mesh(name: &str, positions: Vec<Vec3>, faces: &[Vec<u32>]) -> PolyMesh {
    let m = PolyMesh::from_faces(name, positions, faces);
    m.check().unwrap();
    m
}

#[test]
fn coincident_lagrange_nodes() {
    // Triangle 0 repeats a position (its chord nodes coincide exactly; the triangle list
    // drops it); triangle 2 has two vertices 1e-6 apart, so its chord nodes nearly do.
    let p = vec![
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, -1.0),
        Vec3::new(1.0, 1e-6, 0.0),
        Vec3::new(0.5, 0.6, -0.5),
    ];
    check(&mesh(
        "coincident-nodes",
        p,
        &[vec![0, 1, 2], vec![0, 1, 3], vec![3, 1, 4], vec![3, 4, 5]],
    ));
}

#[test]
fn cancelling_vertex_normals_double_sided_sheet() {
    let p = vec![Vec3::ZERO, Vec3::X, Vec3::NEG_Z];
    let m = mesh("double-sided", p, &[vec![0, 1, 2], vec![0, 2, 1]]);
    check(&m);
    // Every vertex and mid-edge normal cancels: the interpolating fields fall back to each
    // side's own face normal, never to the other side's.
    for method in [
        "phong",
        "lagrange-quadratic",
        "lagrange-quadratic:average",
        "lagrange-quadratic:faces",
    ] {
        let prepared = common::prepare_method(&m, method);
        let tri = &prepared.mesh;
        let points: Vec<_> = (0..2)
            .flat_map(|t| {
                barycentrics()
                    .into_iter()
                    .map(move |b| common::surface_point(tri, t, b))
            })
            .collect();
        for (hit, (n, _)) in points
            .iter()
            .zip(common::evaluate(&prepared.field, tri, &points))
        {
            assert!(
                n.distance(tri.face_normal(hit.tri)) < 1e-6,
                "{method}: {n} at {}",
                hit.b
            );
        }
    }
}

#[test]
fn opposite_corner_normals() {
    // Vertex 0 is shared by one face facing +y and two facing -y, so its normal is -y,
    // while vertex 1's is +y: halfway along edge 0-1 the interpolated normal is zero.
    let p = vec![
        Vec3::ZERO,
        Vec3::X,
        Vec3::NEG_Z,
        Vec3::NEG_X,
        Vec3::Z,
        Vec3::new(-1.0, 0.0, 0.5),
        Vec3::new(-0.5, 0.0, 1.0),
    ];
    let m = mesh(
        "opposite-normals",
        p,
        &[vec![0, 1, 2], vec![0, 4, 3], vec![0, 6, 5]],
    );
    let n = lagrt::smoothing::normals::vertex_normals(&m, lagrt::method::NormalWeight::Mean);
    assert!(
        n[0].dot(n[1]) < -0.999,
        "the set-up: opposite normals {} {}",
        n[0],
        n[1]
    );
    check(&m);
}

#[test]
fn sliver_triangles() {
    // A strip of triangles of length 1 and height 1e-7 (aspect 1e7), slightly bent.
    let mut p = Vec::new();
    for i in 0..5 {
        p.push(Vec3::new(i as f32, 0.0, 0.0));
        p.push(Vec3::new(i as f32 + 0.5, 1e-7, 1e-7 * i as f32));
    }
    let mut faces = Vec::new();
    for i in 0..4u32 {
        faces.push(vec![2 * i, 2 * i + 2, 2 * i + 1]);
        faces.push(vec![2 * i + 1, 2 * i + 2, 2 * i + 3]);
    }
    let m = mesh("slivers", p, &faces);
    assert_eq!(
        lagrt::smoothing::TriMesh::from_poly(&m).tris.len(),
        8,
        "slivers are traced"
    );
    // 1e-7 is far below a pixel of the fitted view: a camera 1e-4 in front, 1 degree
    // wide, sees the strip about three pixel rows tall.
    check_seen_by(
        &m,
        "[camera]\neye = [0.7, 5e-8, 1e-4]\ntarget = [0.7, 5e-8, 0.0]\nfov = 1\n",
    );
}

#[test]
fn vertex_of_valence_48() {
    let mut p = vec![Vec3::new(0.0, 0.3, 0.0)];
    for i in 0..48 {
        let a = TAU as f32 * i as f32 / 48.0;
        p.push(Vec3::new(a.cos(), 0.0, -a.sin()));
    }
    let faces: Vec<Vec<u32>> = (0..48).map(|i| vec![0, 1 + i, 1 + (i + 1) % 48]).collect();
    check(&mesh("valence-48", p, &faces));
}

#[test]
fn polygon_of_32_sides() {
    let p: Vec<Vec3> = (0..32)
        .map(|i| {
            let a = TAU as f32 * i as f32 / 32.0;
            Vec3::new(a.cos(), 0.0, -a.sin())
        })
        .collect();
    check(&mesh("32-gon", p, &[(0..32).collect()]));
}

#[test]
fn non_manifold_fin() {
    // Three triangles on edge 0-1.
    let p = vec![
        Vec3::ZERO,
        Vec3::X,
        Vec3::new(0.5, 0.0, 1.0),
        Vec3::new(0.5, 0.0, -1.0),
        Vec3::new(0.5, 1.0, 0.0),
    ];
    check(&mesh(
        "fin",
        p,
        &[vec![0, 1, 2], vec![1, 0, 3], vec![0, 1, 4]],
    ));
}

#[test]
fn non_manifold_bow_tie() {
    // Two triangles that share only vertex 0.
    let p = vec![
        Vec3::ZERO,
        Vec3::new(1.0, 0.0, 0.5),
        Vec3::new(1.0, 0.2, -0.5),
        Vec3::new(-1.0, 0.0, -0.5),
        Vec3::new(-1.0, -0.2, 0.5),
    ];
    check(&mesh("bow-tie", p, &[vec![0, 1, 2], vec![0, 3, 4]]));
}

#[test]
fn isolated_vertices() {
    let p = vec![
        Vec3::ZERO,
        Vec3::X,
        Vec3::NEG_Z,
        Vec3::new(0.5, 0.5, 0.5),
        Vec3::new(-0.5, 0.2, 0.1),
    ];
    check(&mesh("isolated", p, &[vec![0, 1, 2]]));
}

#[test]
fn duplicate_faces() {
    let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
    let faces = [
        vec![0, 2, 1],
        vec![0, 2, 1],
        vec![0, 1, 3],
        vec![0, 3, 2],
        vec![1, 2, 3],
        vec![1, 2, 3],
    ];
    check(&mesh("duplicates", p, &faces));
}

#[test]
fn far_from_the_origin() {
    let sphere = primitives::uv_sphere(8, 6, Vec3::ONE);
    let offset = DVec3::new(1e6, -1e6, 1e6);
    let world: Vec<DVec3> = sphere
        .positions
        .iter()
        .map(|p| p.as_dvec3() + offset)
        .collect();
    let m = PolyMesh::from_world_positions(
        "far",
        &world,
        sphere.face_starts.clone(),
        sphere.indices.clone(),
    );
    m.check().unwrap();
    check(&m);
}

#[test]
fn tiny_scale() {
    let sphere = primitives::uv_sphere(8, 6, Vec3::ONE);
    let p = sphere.positions.iter().map(|p| *p * 1e-5).collect();
    let faces: Vec<Vec<u32>> = sphere.faces().map(|f| f.to_vec()).collect();
    check(&mesh("tiny", p, &faces));
}
