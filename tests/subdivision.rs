//! Subdivision (simple, Catmull-Clark, Loop): known positions, counts by formula, what
//! each scheme must preserve, and inputs that must not break it.

mod common;

use glam::Vec3;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

use lagrt::accel::{Bvh, Counters, Intersect, Ray};
use lagrt::flow::{self, RunConfig};
use lagrt::mesh::topology::EdgeMap;
use lagrt::mesh::{primitives, validate, PolyMesh};
use lagrt::method::{Method, Scheme};
use lagrt::smoothing::{self, catmull_clark, loop_subdivision, simple, subdivision, Field};

const SCHEMES: [Scheme; 3] = [Scheme::Simple, Scheme::CatmullClark, Scheme::Loop];

fn one_level(scheme: Scheme, mesh: &PolyMesh) -> PolyMesh {
    match scheme {
        Scheme::Simple => simple::subdivide(mesh),
        Scheme::CatmullClark => catmull_clark::subdivide(mesh),
        Scheme::Loop => loop_subdivision::subdivide(mesh),
        Scheme::LoopWarren => subdivision::subdivide(mesh, scheme, 1).unwrap(),
    }
}

fn edge_count(mesh: &PolyMesh) -> usize {
    EdgeMap::new(mesh).edge_count()
}

fn euler(mesh: &PolyMesh) -> i64 {
    mesh.positions.len() as i64 - edge_count(mesh) as i64 + mesh.face_count() as i64
}

/// (V', E', F') one level of `scheme` must give for a closed mesh.
fn expected_counts(scheme: Scheme, m: &PolyMesh) -> (usize, usize, usize) {
    let (v, e, f) = (m.positions.len(), edge_count(m), m.face_count());
    let sum_n = m.indices.len();
    let tris = m.faces().filter(|f| f.len() == 3).count();
    match scheme {
        Scheme::CatmullClark => (v + e + f, 2 * e + sum_n, sum_n),
        // Triangles split 1 -> 4 through midpoints only; other faces get a centroid.
        Scheme::Simple => (
            v + e + f - tris,
            2 * e + sum_n,
            4 * tris + (sum_n - 3 * tris),
        ),
        // Loop counts are those of the fan triangulation: n - 3 diagonals per polygon.
        Scheme::Loop | Scheme::LoopWarren => {
            let (e_t, f_t) = (e + sum_n - 3 * f, m.triangle_count());
            (v + e_t, 2 * e_t + 3 * f_t, 4 * f_t)
        }
    }
}

/// Six times the signed volume a closed mesh encloses: positive when its faces are wound
/// counter-clockwise seen from outside.
fn signed_volume(m: &PolyMesh) -> f32 {
    let p = |i: u32| m.positions[i as usize];
    m.faces()
        .flat_map(|f| (1..f.len() - 1).map(move |k| p(f[0]).dot(p(f[k]).cross(p(f[k + 1])))))
        .sum()
}

fn check_closed_counts(scheme: Scheme, m: &PolyMesh) {
    let s = one_level(scheme, m);
    let got = (s.positions.len(), edge_count(&s), s.face_count());
    assert_eq!(got, expected_counts(scheme, m), "{scheme} of {}", m.name);
    assert_eq!(
        euler(&s),
        euler(m),
        "{scheme} of {}: Euler characteristic",
        m.name
    );
    let r = validate::report(&s);
    assert_eq!(r.boundary_edges, 0, "{scheme} of {}", m.name);
    assert_eq!(r.non_manifold_edges, 0, "{scheme} of {}", m.name);
    assert_eq!(r.non_manifold_vertices, 0, "{scheme} of {}", m.name);
    assert_eq!(r.inconsistent_winding_edges, 0, "{scheme} of {}", m.name);
    assert!(signed_volume(m) > 0.0, "{}", m.name);
    assert!(
        signed_volume(&s) > 0.0,
        "{scheme} of {}: winding flipped",
        m.name
    );
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-6
}

fn sorted_abs(p: Vec3) -> [f32; 3] {
    let mut a = p.abs().to_array();
    a.sort_by(f32::total_cmp);
    a
}

#[test]
fn catmull_clark_of_the_cube_matches_the_textbook() {
    let cube = primitives::cube();
    let s = catmull_clark::subdivide(&cube);
    assert_eq!(s.positions.len(), 26);
    assert_eq!(edge_count(&s), 48);
    assert_eq!(s.face_count(), 24);
    assert!(s.faces().all(|f| f.len() == 4));
    // Vertex points keep their indices: the corners move to 5/9 of the way.
    for (old, new) in cube.positions.iter().zip(&s.positions) {
        assert!(
            (*new - *old * (5.0 / 9.0)).length() < 1e-6,
            "{old} -> {new}"
        );
    }
    // Then 12 edge points at (+-3/4, +-3/4, 0) and permutations, 6 face points at the centres.
    for p in &s.positions[8..20] {
        let a = sorted_abs(*p);
        assert!(
            close(a[0], 0.0) && close(a[1], 0.75) && close(a[2], 0.75),
            "{p}"
        );
    }
    for p in &s.positions[20..] {
        let a = sorted_abs(*p);
        assert!(
            close(a[0], 0.0) && close(a[1], 0.0) && close(a[2], 1.0),
            "{p}"
        );
    }
    assert_eq!(euler(&s), 2);
}

#[test]
fn loop_of_the_regular_tetrahedron_matches_the_masks() {
    // Centred, so each vertex's three neighbours sum to minus itself: beta = 3/16 gives
    // 7/16 v - 3/16 v = v / 4, and an edge point 3/8 (a + b) + 1/8 (c + d) = (a + b) / 4.
    let pos = vec![
        Vec3::new(1.0, 1.0, 1.0),
        Vec3::new(1.0, -1.0, -1.0),
        Vec3::new(-1.0, 1.0, -1.0),
        Vec3::new(-1.0, -1.0, 1.0),
    ];
    let tet = PolyMesh::from_faces(
        "tetrahedron",
        pos.clone(),
        &[vec![0, 2, 1], vec![0, 1, 3], vec![0, 3, 2], vec![1, 2, 3]],
    );
    assert_eq!(validate::report(&tet).inconsistent_winding_edges, 0);
    let s = loop_subdivision::subdivide(&tet);
    for (old, new) in pos.iter().zip(&s.positions) {
        assert!((*new - *old * 0.25).length() < 1e-6);
    }
    let edges = EdgeMap::new(&tet);
    for (e, [a, b]) in edges.edges.iter().enumerate() {
        let want = (pos[*a as usize] + pos[*b as usize]) * 0.25;
        assert!((s.positions[4 + e] - want).length() < 1e-6);
    }
}

fn closed_meshes() -> Vec<PolyMesh> {
    vec![
        primitives::cube(),
        primitives::icosphere(1),
        primitives::uv_sphere(8, 6, Vec3::ONE),
        primitives::torus(8, 6),
        primitives::cylinder(7),
        primitives::cone(5),
    ]
}

#[test]
fn closed_meshes_keep_counts_euler_and_closedness() {
    for m in closed_meshes() {
        for scheme in SCHEMES {
            check_closed_counts(scheme, &m);
        }
    }
}

#[test]
fn the_torus_stays_genus_one_over_levels() {
    let torus = primitives::torus(6, 4);
    assert_eq!(euler(&torus), 0);
    for scheme in SCHEMES {
        let s = subdivision::subdivide(&torus, scheme, 2).unwrap();
        assert_eq!(euler(&s), 0, "{scheme}");
        assert_eq!(validate::report(&s).boundary_edges, 0, "{scheme}");
    }
}

#[test]
fn smoothing_schemes_stay_in_the_convex_hull_and_shrink_it() {
    // Catmull-Clark and Loop masks have non-negative weights at valence 3 and more, so
    // every new point lies in the hull of the old ones: inside the unit sphere here. Both
    // approximate rather than interpolate, so points move strictly inside.
    for m in [
        primitives::icosphere(1),
        primitives::uv_sphere(8, 6, Vec3::ONE),
    ] {
        for scheme in [Scheme::CatmullClark, Scheme::Loop] {
            let s = subdivision::subdivide(&m, scheme, 2).unwrap();
            let radius = |p: &Vec3| p.length();
            assert!(
                s.positions.iter().map(radius).all(|r| r <= 1.0 + 1e-5),
                "{scheme}"
            );
            assert!(s.positions.iter().map(radius).all(|r| r > 0.8), "{scheme}");
            assert!(
                s.positions[..m.positions.len()]
                    .iter()
                    .map(radius)
                    .all(|r| r < 0.999),
                "{scheme}"
            );
        }
    }
}

#[test]
fn simple_subdivision_never_moves_a_point() {
    for m in closed_meshes().into_iter().chain([primitives::plane(3)]) {
        let s = simple::subdivide(&m);
        assert_eq!(&s.positions[..m.positions.len()], &m.positions[..]);
        // Every new point is a midpoint or centroid: inside the parent's bounds.
        let b = m.bounds();
        assert!(s
            .positions
            .iter()
            .all(|p| p.cmpge(b.min - 1e-6).all() && p.cmple(b.max + 1e-6).all()));
    }
}

#[test]
fn subdivided_plane_stays_planar_with_fixed_corners() {
    let plane = primitives::plane(4);
    for scheme in SCHEMES {
        let s = subdivision::subdivide(&plane, scheme, 2).unwrap();
        assert!(s.positions.iter().all(|p| p.y == 0.0), "{scheme}");
        assert!(
            s.positions
                .iter()
                .all(|p| p.x.abs() <= 1.0 && p.z.abs() <= 1.0),
            "{scheme}"
        );
        let r = validate::report(&s);
        assert_eq!(r.inconsistent_winding_edges, 0, "{scheme}");
        assert_eq!(r.non_manifold_vertices, 0, "{scheme}");
    }
    // Catmull-Clark pins a patch's corners and keeps its straight border straight.
    let s = subdivision::subdivide(&plane, Scheme::CatmullClark, 2).unwrap();
    for corner in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let c = Vec3::new(corner.0, 0.0, corner.1);
        assert!(s.positions.iter().any(|p| (*p - c).length() < 1e-6), "{c}");
    }
}

/// Rays from inside a closed mesh, including rays aimed exactly at its vertices, must all
/// hit: a crack between subdivided faces would let one through.
fn assert_watertight(mesh: &PolyMesh, inside: Vec3) {
    let tri = smoothing::TriMesh::from_poly(mesh);
    let bvh = Bvh::build(&tri.all_corners());
    let mut counters = Counters::default();
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let spiral = (0..2000).map(|i| {
        let y = 1.0 - 2.0 * (i as f32 + 0.5) / 2000.0;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * i as f32;
        Vec3::new(r * phi.cos(), y, r * phi.sin())
    });
    let at_vertices = mesh.positions.iter().map(|p| *p - inside);
    for d in spiral.chain(at_vertices) {
        let ray = Ray { o: inside, d };
        assert!(
            bvh.intersect(&ray, f32::INFINITY, &mut counters).is_some(),
            "{}: a ray from {inside} towards {d} escaped",
            mesh.name
        );
    }
}

#[test]
fn subdivided_closed_meshes_stay_watertight() {
    for m in [
        primitives::cube(),
        primitives::icosphere(0),
        primitives::uv_sphere(6, 4, Vec3::ONE),
        primitives::cylinder(5),
    ] {
        for scheme in SCHEMES {
            let s = subdivision::subdivide(&m, scheme, 2).unwrap();
            assert_watertight(&s, Vec3::new(0.01, 0.02, 0.03));
        }
    }
}

fn render(mesh: &PolyMesh, method: Method, size: u32) -> flow::RunOutput {
    let cfg = RunConfig {
        method: Some(method),
        size: Some((size, size)),
        threads: 1,
        ..Default::default()
    };
    flow::run(mesh, &cfg, None, None).unwrap_or_else(|e| panic!("{method} of {}: {e}", mesh.name))
}

#[test]
fn subdivided_sphere_renders_every_pixel_finite() {
    let sphere = primitives::icosphere(1);
    for method in ["catmull-clark:2", "loop:2", "simple:2"] {
        let out = render(&sphere, method.parse().unwrap(), 64);
        assert_eq!(out.record.nonfinite_samples, 0, "{method}");
        assert!(out
            .frame
            .face
            .iter()
            .any(|&f| f < out.session.prepared().faces as u32));
    }
}

#[test]
fn plus_phong_prepares_a_smooth_field_and_renders() {
    let sphere = primitives::icosphere(0);
    let smooth = smoothing::prepare(&sphere, "catmull-clark:1+phong".parse().unwrap()).unwrap();
    assert!(matches!(smooth.field, Field::Phong(_)));
    let flat = smoothing::prepare(&sphere, "catmull-clark:1".parse().unwrap()).unwrap();
    assert!(matches!(flat.field, Field::Flat(_)));
    assert_eq!(smooth.faces, 60);
    assert_eq!(smooth.vertices, 12 + 30 + 20);

    let a = render(&sphere, "loop:1+phong".parse().unwrap(), 48);
    let b = render(&sphere, "loop:1".parse().unwrap(), 48);
    assert_eq!(a.record.nonfinite_samples, 0);
    assert_eq!(a.record.faces, 80);
    assert_eq!(a.record.method, "loop:1+phong");
    // Same triangles, different normals: the images differ, and not by rounding.
    let smoothed = common::pixels_differing(&a.frame, &b.frame, 0.01);
    assert!(smoothed > 100, "{smoothed} pixels differ");
}

#[test]
fn children_inherit_materials_and_the_analytic_surface() {
    let mut m = primitives::cylinder(5);
    m.face_materials = (0..m.face_count() as u32).collect();
    m.origin = glam::DVec3::new(10.0, 0.0, -3.0);
    for scheme in SCHEMES {
        let s = one_level(scheme, &m);
        assert_eq!(s.face_materials.len(), s.face_count(), "{scheme}");
        assert_eq!(s.origin, m.origin);
        assert_eq!(s.name, m.name);
        // Children come in parent order; each parent's children carry its material.
        let mut seen: Vec<u32> = s.face_materials.clone();
        seen.dedup();
        assert_eq!(seen, m.face_materials, "{scheme}");
    }
    let sphere = primitives::uv_sphere(8, 6, Vec3::ONE);
    assert!(sphere.analytic.is_some());
    for scheme in SCHEMES {
        assert_eq!(one_level(scheme, &sphere).analytic, sphere.analytic);
    }
}

#[test]
fn too_deep_a_request_fails_with_a_message() {
    let bunny_sized = primitives::icosphere(4);
    let e = subdivision::subdivide(&bunny_sized, Scheme::CatmullClark, 8).unwrap_err();
    assert!(e.to_string().contains("fewer levels"), "{e}");
    assert_eq!(
        subdivision::subdivide(&bunny_sized, Scheme::Loop, 0)
            .unwrap()
            .indices,
        bunny_sized.indices
    );
}

/// Inputs that break careless subdivision code, each with what it exercises.
fn hard_meshes() -> Vec<PolyMesh> {
    let tri =
        |a: [f32; 3], b: [f32; 3], c: [f32; 3]| vec![Vec3::from(a), Vec3::from(b), Vec3::from(c)];
    let mut out = Vec::new();
    // Fin: three triangles on one edge.
    out.push(PolyMesh::from_faces(
        "fin",
        vec![
            Vec3::ZERO,
            Vec3::Y,
            Vec3::X,
            Vec3::Z,
            Vec3::new(-1.0, 0.0, -1.0),
        ],
        &[vec![0, 1, 2], vec![1, 0, 3], vec![0, 1, 4]],
    ));
    // Bow-tie: two triangles sharing only a vertex.
    out.push(PolyMesh::from_faces(
        "bow-tie",
        vec![
            Vec3::ZERO,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
            Vec3::new(-1.0, -1.0, 0.0),
        ],
        &[vec![0, 2, 1], vec![0, 3, 4]],
    ));
    // Isolated vertices around a quad.
    out.push(PolyMesh::from_faces(
        "isolated",
        vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::Y,
            Vec3::splat(5.0),
            Vec3::splat(-5.0),
        ],
        &[vec![0, 1, 2, 3]],
    ));
    // Duplicate faces: a cube with one face twice, and a lone triangle twice.
    let mut cube = primitives::cube();
    let first: Vec<u32> = cube.face(0).to_vec();
    cube.indices.extend_from_slice(&first);
    cube.face_starts.push(cube.indices.len() as u32);
    cube.name = "cube with a duplicate face".into();
    out.push(cube);
    out.push(PolyMesh::from_faces(
        "duplicate triangle",
        tri([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        &[vec![0, 1, 2], vec![0, 1, 2]],
    ));
    // A 32-gon, and a closed prism of 32-gon caps.
    let ring: Vec<Vec3> = (0..32)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / 32.0;
            Vec3::new(a.cos(), 0.0, -a.sin())
        })
        .collect();
    out.push(PolyMesh::from_faces(
        "32-gon",
        ring.clone(),
        &[(0..32).collect()],
    ));
    out.push(primitives::cylinder(32));
    // A vertex of valence 48: an open fan and a closed cone.
    let mut fan_pos = vec![Vec3::ZERO];
    fan_pos.extend((0..48).map(|i| {
        let a = std::f32::consts::TAU * i as f32 / 48.0;
        Vec3::new(a.cos(), 0.0, -a.sin())
    }));
    let fan: Vec<Vec<u32>> = (0..48).map(|i| vec![0, 1 + i, 1 + (i + 1) % 48]).collect();
    out.push(PolyMesh::from_faces("valence-48 fan", fan_pos, &fan));
    out.push(primitives::cone(48));
    // Degenerate faces: repeated indices, consecutive and not, and a zero-area triangle.
    out.push(PolyMesh::from_faces(
        "degenerate",
        vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        ],
        &[
            vec![0, 1, 2],
            vec![1, 1, 2],
            vec![0, 1, 0, 2],
            vec![0, 1, 3],
            vec![1, 4, 2, 2],
        ],
    ));
    out
}

#[test]
fn hard_inputs_never_panic_and_stay_finite() {
    for m in hard_meshes() {
        for scheme in SCHEMES {
            let s = subdivision::subdivide(&m, scheme, 2).unwrap();
            let n = s.positions.len() as u32;
            assert!(
                s.positions.iter().all(|p| p.is_finite()),
                "{scheme} of {}",
                m.name
            );
            assert!(s.indices.iter().all(|&i| i < n), "{scheme} of {}", m.name);
            assert_eq!(*s.face_starts.last().unwrap() as usize, s.indices.len());
            for smooth in [false, true] {
                let method = Method::Subdivide {
                    scheme,
                    levels: 1,
                    smooth,
                };
                let out = render(&m, method, 16);
                assert_eq!(out.record.nonfinite_samples, 0, "{method} of {}", m.name);
                assert!(
                    common::object_pixels(&out.frame) > 0,
                    "{method} of {}: the mesh is seen",
                    m.name
                );
            }
        }
    }
}

#[test]
fn sharp_features_follow_their_rules() {
    let hard = hard_meshes();
    // The fin's shared edge is sharp: its endpoints meet 3+ sharp edges and stay put.
    let fin = &hard[0];
    for scheme in [Scheme::CatmullClark, Scheme::Loop] {
        let s = one_level(scheme, fin);
        assert_eq!(s.positions[0], fin.positions[0], "{scheme}");
        assert_eq!(s.positions[1], fin.positions[1], "{scheme}");
    }
    // The bow-tie's shared vertex has two fans: fixed.
    let bow = &hard[1];
    for scheme in [Scheme::CatmullClark, Scheme::Loop] {
        assert_eq!(one_level(scheme, bow).positions[0], Vec3::ZERO, "{scheme}");
    }
    // Two closed tetrahedra touching at one vertex: no sharp edge there, but two fans, so
    // the shared tip stays put (averaging both rings would pull it into neither).
    let tip = Vec3::new(0.3, 0.0, 0.0);
    let mut pos = vec![tip];
    for s in [1.0f32, -1.0] {
        pos.extend([
            Vec3::new(s, 1.0, 0.0),
            Vec3::new(s, -1.0, 1.0),
            Vec3::new(s, -1.0, -1.0),
        ]);
    }
    let tet = |a: u32| {
        [
            vec![0, a, a + 1],
            vec![0, a + 1, a + 2],
            vec![0, a + 2, a],
            vec![a, a + 2, a + 1],
        ]
    };
    let faces: Vec<Vec<u32>> = tet(1).into_iter().chain(tet(4)).collect();
    let touching = PolyMesh::from_faces("touching tetrahedra", pos, &faces);
    assert_eq!(validate::report(&touching).non_manifold_vertices, 1);
    for scheme in [Scheme::CatmullClark, Scheme::Loop] {
        assert_eq!(one_level(scheme, &touching).positions[0], tip, "{scheme}");
    }
    // The fan's rim is a boundary curve: a rim vertex takes 3/4 v + 1/8 of its rim
    // neighbours under both schemes; the centre takes the interior mask and, by symmetry,
    // stays at the centre.
    let fan = &hard[7];
    let p = &fan.positions;
    let want = 0.75 * p[1] + 0.125 * (p[2] + p[48]);
    for scheme in [Scheme::CatmullClark, Scheme::Loop] {
        let s = one_level(scheme, fan);
        assert!((s.positions[1] - want).length() < 1e-6, "{scheme}");
        assert!(s.positions[0].length() < 1e-6, "{scheme}");
    }
}

#[test]
fn the_subdivide_command_writes_polygons_in_world_coordinates() {
    let dir = common::temp_dir("subdivide");
    let out = dir.join("cube-cc.obj");
    let lagrt = |method: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_lagrt"))
            .args(["subdivide", "builtin:cube", "--method", method, "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let ok = lagrt("catmull-clark:1");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let back = lagrt::mesh::load(out.to_str().unwrap()).unwrap();
    assert_eq!(back.positions.len(), 26);
    assert_eq!(back.face_count(), 24);
    assert!(
        back.faces().all(|f| f.len() == 4),
        "quads kept, not triangulated"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains("v 0.55555"),
        "corners at 5/9 in world coordinates"
    );
    for bad in ["phong", "flat", "catmull-clark:1+phong"] {
        let r = lagrt(bad);
        assert!(!r.status.success(), "{bad}");
        assert!(
            String::from_utf8_lossy(&r.stderr).contains("not a subdivision"),
            "{bad}"
        );
    }
    // Smooth by angle: the cube's 90-degree edges are creases, so its corners stay put.
    let corner = |m: &lagrt::mesh::PolyMesh| {
        m.positions
            .iter()
            .any(|p| p.abs().cmpge(Vec3::splat(0.999)).all())
    };
    assert!(!corner(&back), "without creases the corners move in");
    let creased = std::process::Command::new(env!("CARGO_BIN_EXE_lagrt"))
        .args(["subdivide", "builtin:cube", "-m", "catmull-clark:2"])
        .args(["--smooth-angle", "30", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&creased.stderr);
    assert!(creased.status.success(), "{said}");
    assert!(said.contains("edges over 30 degrees kept sharp"), "{said}");
    let sharp = lagrt::mesh::load(out.to_str().unwrap()).unwrap();
    assert_eq!(sharp.face_count(), 96);
    assert!(corner(&sharp), "creased corners stay at the cube's corners");
    // Every vertex of a creased cube stays on the cube's surface.
    assert!(sharp
        .positions
        .iter()
        .all(|p| (p.abs().max_element() - 1.0).abs() < 1e-5));
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(files.len(), 1, "no temporary file left behind");
}

fn primitive_spec() -> impl Strategy<Value = String> {
    prop_oneof![
        (0u32..=2).prop_map(|l| format!("icosphere:{l}")),
        (3u32..=12, 3u32..=8).prop_map(|(s, r)| format!("uv-sphere:{s}x{r}")),
        (3u32..=12, 3u32..=8).prop_map(|(s, r)| format!("torus:{s}x{r}")),
        (3u32..=16).prop_map(|s| format!("cylinder:{s}")),
        (3u32..=16).prop_map(|s| format!("cone:{s}")),
        Just("cube".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, rng_seed: RngSeed::Fixed(0x1a9e_0005), ..ProptestConfig::default() })]

    #[test]
    fn random_primitives_subdivide_by_formula(spec in primitive_spec()) {
        let m = lagrt::mesh::load(&format!("builtin:{spec}")).unwrap();
        for scheme in SCHEMES {
            check_closed_counts(scheme, &m);
        }
    }
}
