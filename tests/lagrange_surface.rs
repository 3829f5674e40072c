//! `lagrange-surface`: the curved patches are traced watertight, render every hard mesh,
//! and curve the silhouette toward the analytic surface a primitive approximates.

mod common;

use common::Rng;
use glam::{DVec3, Vec3};
use lagrt::flow::{self, RunConfig};
use lagrt::mesh::{self, primitives, PolyMesh};
use lagrt::render::{Frame, Pass, SceneFile, NO_FACE};

fn render(mesh: &PolyMesh, method: &str, scene: &str, size: u32, pass: Pass) -> Frame {
    let cfg = RunConfig {
        method: Some(method.parse().unwrap()),
        scene: SceneFile::parse(scene).expect("scene parses"),
        size: Some((size, size)),
        threads: 1,
        pass,
        ..Default::default()
    };
    let out = flow::run(mesh, &cfg, None, None).unwrap_or_else(|e| panic!("{method}: {e}"));
    assert_eq!(out.record.nonfinite_samples, 0, "{} / {method}", mesh.name);
    out.frame
}

/// The crack check of `tests/watertight.rs` on the curved surface: a closed convex mesh
/// from 50 random views, where a background pixel whose four neighbours all see the mesh
/// would be a ray slipping between two patches.
#[test]
fn renders_of_a_closed_mesh_have_no_cracks() {
    let m = mesh::load("builtin:icosphere:2").unwrap();
    let mut rng = Rng::new(51);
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
        let method = if view % 2 == 0 {
            "lagrange-surface"
        } else {
            "lagrange-surface:1"
        };
        let frame = render(&m, method, &scene, size, Pass::FaceId);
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

/// Hard meshes (open, non-manifold, cancelling normals, far away, tiny) render finite
/// and visible under both shadings.
#[test]
fn hard_meshes_render_finite_and_visible() {
    let sphere = primitives::uv_sphere(8, 6, Vec3::ONE);
    let far: Vec<DVec3> = sphere
        .positions
        .iter()
        .map(|p| p.as_dvec3() + DVec3::new(1e6, -1e6, 1e6))
        .collect();
    let tiny: Vec<Vec3> = sphere.positions.iter().map(|p| *p * 1e-5).collect();
    let faces: Vec<Vec<u32>> = sphere.faces().map(|f| f.to_vec()).collect();
    let meshes = [
        PolyMesh::from_world_positions(
            "far",
            &far,
            sphere.face_starts.clone(),
            sphere.indices.clone(),
        ),
        PolyMesh::from_faces("tiny", tiny, &faces),
        PolyMesh::from_faces(
            "double-sided",
            vec![Vec3::ZERO, Vec3::X, Vec3::NEG_Z],
            &[vec![0, 1, 2], vec![0, 2, 1]],
        ),
        PolyMesh::from_faces(
            "fin",
            vec![
                Vec3::ZERO,
                Vec3::X,
                Vec3::new(0.5, 0.0, 1.0),
                Vec3::new(0.5, 0.0, -1.0),
                Vec3::new(0.5, 1.0, 0.0),
            ],
            &[vec![0, 1, 2], vec![1, 0, 3], vec![0, 1, 4]],
        ),
        primitives::cube(),
    ];
    let scene = "[material]\nreflectivity = 0.3\n[ground]\n";
    for m in &meshes {
        m.check().unwrap();
        for method in ["lagrange-surface", "lagrange-surface:0.75:quadratic"] {
            let frame = render(m, method, scene, 32, Pass::Shaded);
            let seen = frame.face.iter().filter(|&&f| f < NO_FACE - 1).count();
            assert!(seen > 0, "{} / {method}: no object pixel", m.name);
        }
    }
}

/// Silhouette and depth error against the analytic surface, as in the accuracy
/// experiment: pixels whose coverage differs from the analytic surface's, over its pixels,
/// and the mean depth difference where both are hit, relative to the object's size.
fn errors(mesh: &PolyMesh, method: &str, size: u32) -> (f64, f64) {
    let analytic = mesh.analytic.expect("a primitive with an analytic surface");
    let scene = SceneFile::default()
        .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
        .unwrap();
    let rays = scene.camera.rays(size, size);
    let depth = render(mesh, method, "", size, Pass::Depth);
    let ids = render(mesh, method, "", size, Pass::FaceId);
    let (mut wrong, mut inside, mut dt, mut both) = (0usize, 0usize, 0f64, 0usize);
    for y in 0..size {
        for x in 0..size {
            let i = (y * size + x) as usize;
            let r = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
            let truth = analytic.intersect(r.o.as_dvec3(), r.d.as_dvec3(), 0.0);
            let hit = ids.face[i] != NO_FACE;
            inside += truth.is_some() as usize;
            wrong += (truth.is_some() != hit) as usize;
            if let (Some((t, _)), true) = (truth, hit) {
                dt += (f64::from(depth.rgb[i].x) - t).abs() * r.d.as_dvec3().length();
                both += 1;
            }
        }
    }
    let diameter = mesh.bounds().extent().max_element() as f64;
    (
        100.0 * wrong as f64 / inside as f64,
        dt / both as f64 / diameter,
    )
}

#[test]
fn silhouette_and_position_error_are_a_third_of_flat() {
    for name in ["builtin:uv-sphere:16x12", "builtin:torus:24x12"] {
        let m = mesh::load(name).unwrap();
        let (flat_sil, flat_pos) = errors(&m, "flat", 128);
        let (sil, pos) = errors(&m, "lagrange-surface", 128);
        println!(
            "{name}: silhouette error flat {flat_sil:.3} % lagrange-surface {sil:.3} %; \
             position error flat {flat_pos:.2e} lagrange-surface {pos:.2e} (of the diameter)"
        );
        assert!(
            sil <= flat_sil / 3.0,
            "{name}: silhouette {sil} vs flat {flat_sil}"
        );
        assert!(
            pos <= flat_pos / 3.0,
            "{name}: position {pos} vs flat {flat_pos}"
        );
    }
}
