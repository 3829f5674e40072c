//! OBJ files with MTL materials: groups welded back into one mesh, each face with its
//! material, MTL `illum` turned into the effects it calls for; a missing MTL file is a
//! warning, not an error; the shipped bunny loads clean.

mod common;

use std::path::Path;

use glam::Vec3;
use lagrt::flow::{self, RunConfig};
use lagrt::mesh::{self, validate, PolyMesh};
use lagrt::render::{Scene, SceneFile};

/// A closed square pyramid in two groups that share all five positions: the sides at
/// y = 0 and x = 1 are `matte`, the other two sides and the base `mirror`.
const PYRAMID: &str = "mtllib two.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 0.5 1
g front
usemtl matte
f 1 2 5
f 2 3 5
g back
usemtl mirror
f 3 4 5
f 4 1 5
f 1 4 3 2
";

fn mtl(mirror_illum: u8) -> String {
    format!(
        "newmtl matte\nKa 0.3 0.05 0.05\nKd 0.8 0.2 0.2\nKs 0.5 0.5 0.5\nNs 10\nillum 1\n\n\
         newmtl mirror\nKd 0.2 0.2 0.8\nKs 0.6 0.6 0.6\nNs 50\nillum {mirror_illum}\n"
    )
}

fn load_pyramid(dir: &Path, mtl_text: Option<&str>) -> PolyMesh {
    let obj = dir.join("pyramid.obj");
    std::fs::write(&obj, PYRAMID).unwrap();
    if let Some(text) = mtl_text {
        std::fs::write(dir.join("two.mtl"), text).unwrap();
    }
    mesh::load(obj.to_str().unwrap()).unwrap()
}

fn scene(m: &PolyMesh) -> Scene {
    SceneFile::default()
        .resolve(&m.view_bounds(), m.origin, &m.materials)
        .unwrap()
}

fn render(m: &PolyMesh) -> flow::RunOutput {
    let cfg = RunConfig {
        method: Some("flat".parse().unwrap()),
        size: Some((32, 32)),
        threads: 1,
        ..Default::default()
    };
    flow::run(m, &cfg, None, None).unwrap()
}

#[test]
fn groups_weld_and_keep_their_materials_and_effects() {
    let dir = common::temp_dir("obj-mtl");
    let m = load_pyramid(&dir, Some(&mtl(3)));
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    // Welded: the five positions once, and the pyramid closed across the group seam.
    assert_eq!(m.positions.len(), 5);
    assert_eq!(m.face_count(), 5);
    let r = validate::report(&m);
    assert_eq!(
        (r.edges, r.boundary_edges, r.inconsistent_winding_edges),
        (8, 0, 0)
    );
    let names: Vec<&str> = m.materials.iter().map(|x| x.name.as_str()).collect();
    let (matte, mirror) = (
        names.iter().position(|&n| n == "matte").expect("matte"),
        names.iter().position(|&n| n == "mirror").expect("mirror"),
    );
    let want: Vec<u32> = [matte, matte, mirror, mirror, mirror]
        .map(|i| i as u32)
        .to_vec();
    assert_eq!(m.face_materials, want);
    assert_eq!(m.materials[matte].illum, Some(1));
    assert_eq!(m.materials[mirror].illum, Some(3));

    // illum 1: ambient and diffuse, no highlight. illum 3: highlight and a mirror.
    let s = scene(&m);
    let (a, b) = (&s.materials[matte], &s.materials[mirror]);
    assert_eq!(a.ks, Vec3::ZERO);
    assert_eq!(a.kd, Vec3::new(0.8, 0.2, 0.2));
    assert_eq!(a.reflectivity, 0.0);
    assert_eq!(b.ks, Vec3::splat(0.6));
    assert_eq!(b.n, 50.0);
    assert!((b.reflectivity - 0.6).abs() < 1e-6, "{}", b.reflectivity);
    let fx = s.effects();
    assert!(fx.specular && fx.reflections);

    let out = render(&m);
    assert!(out.record.rays_reflection > 0, "the mirror reflects");
    // The matte faces show their red, lit or not (the ambient term is red too).
    let matte_px: Vec<Vec3> = (0..out.frame.rgb.len())
        .filter(|&i| out.frame.face[i] < 2)
        .map(|i| out.frame.rgb[i])
        .collect();
    assert!(matte_px.len() > 20, "{} matte pixels", matte_px.len());
    let sum: Vec3 = matte_px.iter().sum();
    assert!(
        sum.x > 2.0 * sum.z,
        "matte pixels are red: mean {}",
        sum / matte_px.len() as f32
    );

    // With illum 2 on the mirror material nothing reflects: no reflection ray is cast.
    let plain = load_pyramid(&dir, Some(&mtl(2)));
    let fx = scene(&plain).effects();
    assert!(fx.specular && !fx.reflections);
    assert_eq!(render(&plain).record.rays_reflection, 0);
}

#[test]
fn a_missing_mtl_file_warns_and_the_mesh_loads() {
    let dir = common::temp_dir("obj-no-mtl");
    let m = load_pyramid(&dir, None);
    assert_eq!(m.face_count(), 5);
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
    assert!(
        m.warnings[0].contains("pyramid.obj") && m.warnings[0].contains("materials not loaded"),
        "{}",
        m.warnings[0]
    );
    assert!(m.materials.is_empty());
    assert_eq!(render(&m).record.nonfinite_samples, 0);
    // The binary says so and goes on.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lagrt"))
        .args(["info", dir.join("pyramid.obj").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines()
            .any(|l| l.starts_with("warning: ") && l.contains("materials not loaded")),
        "{text}"
    );
}

#[test]
fn the_shipped_bunny_loads_and_validates() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/bunny.obj");
    let m = mesh::load(path.to_str().unwrap()).unwrap();
    assert_eq!(m.triangle_count(), 3674);
    assert_eq!(m.face_count(), 3674);
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    let r = validate::report(&m);
    assert!(!r.has_warnings(), "{}", validate::report(&m));
    assert_eq!(r.boundary_edges, 0, "closed");
    assert_eq!(r.isolated_vertices, 0);
    assert_eq!(r.vertices, 1839);
}
