//! Rendering properties: no shadow acne, effect gating, scale and offset invariance, the
//! paper's shading equations by hand, and a clear error for every bad input.

mod common;

use std::process::Command;

use common::{render, transformed};
use glam::{DVec3, Vec3};
use lagrt::accel::offset::hit_point;
use lagrt::accel::{Bvh, Counters, Intersect};
use lagrt::method::Method;
use lagrt::render::{Frame, Pass, SceneFile, NO_FACE};
use lagrt::{mesh, smoothing};

const SIZE: u32 = 64;

fn bits(f: &Frame) -> Vec<[u32; 3]> {
    f.rgb
        .iter()
        .map(|c| c.to_array().map(f32::to_bits))
        .collect()
}

// ---------------------------------------------------------------- shadow acne

/// On a convex mesh shaded flat, no point facing the light can be in the mesh's shadow:
/// the image with shadows must equal the image without, bit for bit.
#[test]
fn no_shadow_acne_on_a_lit_sphere_near_and_far() {
    let unit = mesh::load("builtin:icosphere:4").unwrap();
    for (scale, offset) in [(1.0, 0.0), (1.0, 1e6), (1e-5, 0.0), (1e4, -3e5)] {
        let m = transformed(&unit, scale, DVec3::splat(offset));
        let (on, r_on) = render(&m, "", SIZE, Pass::Shaded);
        let (off, r_off) = render(&m, "[effects]\nshadows = false", SIZE, Pass::Shaded);
        assert!(r_on.rays_shadow > 500, "shadow rays were cast");
        assert_eq!(r_off.rays_shadow, 0);
        let differ = (0..on.rgb.len())
            .filter(|&i| on.rgb[i] != off.rgb[i])
            .count();
        assert_eq!(
            differ, 0,
            "scale {scale}, offset {offset}: {differ} self-shadowed pixels"
        );
    }
}

#[test]
fn no_shadow_acne_on_a_lit_plane_even_at_grazing_light() {
    let m = mesh::load("builtin:plane:8").unwrap();
    for light in [
        "",
        "[[lights]]\nposition = [-10.0, 0.3, 1.0]\n",
        "[[lights]]\nposition = [0.2, 40.0, 0.1]\n",
    ] {
        let (on, r_on) = render(&m, light, SIZE, Pass::Shaded);
        let off_scene = format!("[effects]\nshadows = false\n{light}");
        let (off, _) = render(&m, &off_scene, SIZE, Pass::Shaded);
        assert!(r_on.rays_shadow > 500);
        let differ = (0..on.rgb.len())
            .filter(|&i| on.rgb[i] != off.rgb[i])
            .count();
        assert_eq!(differ, 0, "light {light:?}: {differ} self-shadowed pixels");
    }
}

// ---------------------------------------------------------------- effect gating

#[test]
fn effects_not_called_for_cast_no_rays_and_change_no_pixel() {
    let m = mesh::load("builtin:icosphere:3").unwrap();
    // Reflections: none without a reflective material; disabled equals never had.
    let (never, r_never) = render(&m, "[ground]\n", SIZE, Pass::Shaded);
    let (disabled, r_disabled) = render(
        &m,
        "[effects]\nreflections = false\n[material]\nreflectivity = 0.5\n[ground]\n",
        SIZE,
        Pass::Shaded,
    );
    let (on, r_on) = render(
        &m,
        "[material]\nreflectivity = 0.5\n[ground]\n",
        SIZE,
        Pass::Shaded,
    );
    assert_eq!(r_never.rays_reflection, 0);
    assert_eq!(r_disabled.rays_reflection, 0);
    assert!(r_on.rays_reflection > 0);
    assert_eq!(bits(&never), bits(&disabled));
    let reflected = common::pixels_differing(&never, &on, 0.01);
    assert!(reflected > 100, "reflections change {reflected} pixels");

    // Shadows: off casts none; off equals a light that never casts.
    let (off, r_off) = render(
        &m,
        "[effects]\nshadows = false\n[ground]\n",
        SIZE,
        Pass::Shaded,
    );
    let (no_cast, r_no_cast) = render(
        &m,
        "[[lights]]\nshadows = false\n[ground]\n",
        SIZE,
        Pass::Shaded,
    );
    assert_eq!(r_off.rays_shadow, 0);
    assert_eq!(r_no_cast.rays_shadow, 0);
    assert!(r_never.rays_shadow > 0);
    assert_eq!(bits(&off), bits(&no_cast));
    let shadowed = common::pixels_differing(&off, &never, 0.01);
    assert!(shadowed > 50, "the sphere shadows {shadowed} ground pixels");

    // Highlights: disabled equals ks = 0.
    let (spec_off, _) = render(&m, "[effects]\nspecular = false", SIZE, Pass::Shaded);
    let (ks0, _) = render(&m, "[material]\nks = 0", SIZE, Pass::Shaded);
    let (spec_on, _) = render(&m, "", SIZE, Pass::Shaded);
    assert_eq!(bits(&spec_off), bits(&ks0));
    let highlight = common::pixels_differing(&spec_off, &spec_on, 0.05);
    assert!(highlight > 10, "the highlight shows on {highlight} pixels");
}

// ---------------------------------------------------------------- scale and offset

/// The camera and light defaults are fitted to the mesh, so a mesh moved a million units
/// away or shrunk to 1e-5 renders like the unit mesh.
#[test]
fn far_and_tiny_meshes_render_like_the_unit_mesh() {
    let unit = mesh::load("builtin:icosphere:3").unwrap();
    let scene = "[ground]\n[material]\nreflectivity = 0.3";
    let (reference, _) = render(&unit, scene, SIZE, Pass::Shaded);
    let seen = common::object_pixels(&reference);
    assert!(
        seen > SIZE as usize * SIZE as usize / 10,
        "{seen} sphere pixels"
    );
    for (scale, offset) in [
        (1.0, DVec3::new(1e6, -2e6, 1e6)),
        (1e-5, DVec3::ZERO),
        (1e-5, DVec3::splat(3.0)),
        (1e3, DVec3::splat(-1e7)),
    ] {
        let m = transformed(&unit, scale, offset);
        let (frame, _) = render(&m, scene, SIZE, Pass::Shaded);
        let n = frame.rgb.len();
        let err: Vec<f32> = (0..n)
            .map(|i| (frame.rgb[i] - reference.rgb[i]).abs().max_element())
            .collect();
        let mean = err.iter().sum::<f32>() / n as f32;
        let bad = err.iter().filter(|&&e| e > 0.02).count();
        assert!(
            mean < 2e-3 && bad <= n / 100,
            "scale {scale}, offset {offset}: mean error {mean}, {bad} pixels off by > 0.02"
        );
    }
}

// ---------------------------------------------------------------- shading by hand

/// A lit sphere's pixels match the paper's equations 1-3 evaluated here by hand, from the
/// hit point and face normal of the same primary ray.
#[test]
fn pixels_match_the_papers_equations() {
    let m = mesh::load("builtin:icosphere:4").unwrap();
    let text = "ambient = [0.3, 0.25, 0.2]\n\
        [material]\ncolor = [0.8, 0.6, 0.4]\nka = 0.2\nkd = 0.7\nks = 0.6\nn = 20\n\
        [[lights]]\nposition = [-3.0, 1.0, 1.0]\nintensity = 5.0\ncolor = [1.0, 0.9, 0.8]\n";
    let (frame, _) = render(&m, text, SIZE, Pass::Shaded);
    let scene = SceneFile::parse(text)
        .unwrap()
        .resolve(&m.view_bounds(), m.origin, &m.materials)
        .unwrap();
    let prepared = smoothing::prepare(&m, Method::Flat).unwrap();
    let tris = prepared.mesh.all_corners();
    let bvh = Bvh::build(&tris);
    let rays = scene.camera.rays(SIZE, SIZE);
    let light_pos = Vec3::new(-3.0, 1.0, 1.0) - m.origin.as_vec3();
    let light_rgb = Vec3::new(1.0, 0.9, 0.8) * 5.0;
    let colour = Vec3::new(0.8, 0.6, 0.4);
    let (ia, ka, kd, ks, n) = (
        Vec3::new(0.3, 0.25, 0.2),
        colour * 0.2,
        colour * 0.7,
        0.6,
        20.0,
    );
    let (mut checked, mut highlight, mut unlit) = (0, 0.0f32, 0);
    for y in (0..SIZE).step_by(3) {
        for x in (0..SIZE).step_by(3) {
            let ray = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
            let got = frame.rgb[(y * SIZE + x) as usize];
            let Some(h) = bvh.intersect(&ray, f32::INFINITY, &mut Counters::default()) else {
                assert_eq!(frame.face[(y * SIZE + x) as usize], NO_FACE);
                assert_eq!(got, scene.background);
                continue;
            };
            let p = tris[h.tri as usize];
            let (hit, _) = hit_point(&p, h.b);
            let mut normal = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            let v = -ray.d.normalize();
            if normal.dot(v) < 0.0 {
                normal = -normal;
            }
            let to_light = light_pos - hit;
            let d = to_light.length();
            let l = to_light / d;
            // Equation 1: I = Ia Ka.
            let mut want = ia * ka;
            let ln = l.dot(normal);
            if ln > 0.0 {
                // Equation 2: Id Kd (L.N) / d.
                want += light_rgb * kd * ln / d;
                // Equation 3: Is Ks (R.V)^n / d with R = -S + 2 (S.N) N, white highlight.
                let r = -l + 2.0 * ln * normal;
                let spec = light_rgb * ks * r.dot(v).max(0.0).powf(n) / d;
                highlight = highlight.max(spec.max_element());
                want += spec;
            } else {
                unlit += 1;
            }
            let err = (got - want).abs().max_element();
            assert!(
                err <= 2e-4 * want.max_element().max(1.0),
                "pixel ({x}, {y}): rendered {got:?}, equations give {want:?}"
            );
            checked += 1;
        }
    }
    assert!(checked > 50, "{checked} pixels checked");
    assert!(
        highlight > 0.2,
        "a checked pixel shows the highlight ({highlight})"
    );
    assert!(unlit > 0, "a checked pixel faces away from the light");
}

// ---------------------------------------------------------------- bad input

/// Each bad file and the message its error must contain.
fn bad_files(dir: &std::path::Path) -> Vec<(std::path::PathBuf, &'static str)> {
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    vec![
        (
            write("nan.obj", b"v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n"),
            "nan.obj:2: vertex coordinate 'nan' is not finite",
        ),
        (
            write("inf.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 -inf\nf 1 2 3\n"),
            "inf.obj:3: vertex coordinate '-inf' is not finite",
        ),
        (
            write("range.obj", format!("{tri}f 1 2 4\n").as_bytes()),
            "range.obj:4: face index 4 is out of range",
        ),
        (
            write("zero.obj", format!("{tri}f 0 1 2\n").as_bytes()),
            "zero.obj:4: face index 0",
        ),
        (
            write("nofaces.obj", tri.as_bytes()),
            "nofaces.obj: no faces",
        ),
        (
            write("binary.obj", &[0x7f, b'E', b'L', b'F', 0, 0, 1, 2, 3, 0, 0]),
            "binary.obj: not an OBJ file (binary data)",
        ),
        (
            write("latin1.obj", b"# caf\xe9\nv 0 0 0\n"),
            "latin1.obj: not an OBJ file (not UTF-8",
        ),
        (dir.join("missing.obj"), "missing.obj: cannot read"),
        (dir.to_path_buf(), "cannot read"),
    ]
}

#[test]
fn every_bad_mesh_gives_its_clear_error() {
    let dir = common::temp_dir("bad-mesh-lib");
    for (path, want) in bad_files(&dir) {
        let e = mesh::load(path.to_str().unwrap()).unwrap_err().0;
        assert!(
            e.contains(want),
            "{}: got '{e}', want '{want}'",
            path.display()
        );
        assert!(!e.contains('\n'), "one line: {e}");
    }
    for (spec, want) in [
        ("builtin:nothing", "builtin:nothing"),
        ("builtin:icosphere:x", "'x' is not a whole number"),
    ] {
        let e = mesh::load(spec).unwrap_err().0;
        assert!(e.contains(want), "{spec}: got '{e}'");
    }
}

#[test]
fn every_bad_scene_key_is_named() {
    for (text, want) in [
        ("bogus = 1", "bogus"),
        ("[camera]\nzoom = 2", "zoom"),
        ("[camera]\nfov = 200", "camera.fov"),
        ("[material]\nshiny = 1", "shiny"),
        ("[material]\nks = -1", "material.ks"),
        ("[[lights]]\nintensity = -2", "lights[0].intensity"),
        ("[[lights]]\nbright = 2", "bright"),
        ("[effects]\nmirrors = true", "mirrors"),
        ("[ground]\nbogus = 1", "bogus"),
        ("width = 0", "width"),
        ("falloff = \"cubic\"", "cubic"),
        (
            "[materials.skin]\nreflectivity = 3",
            "materials.skin.reflectivity",
        ),
    ] {
        let e = SceneFile::parse(text).unwrap_err().0;
        assert!(e.contains(want), "{text:?}: got '{e}', want '{want}'");
        assert!(!e.contains('\n'), "one line: {e}");
    }
    // Valid keys of every table parse.
    SceneFile::parse(
        "width = 8\n[ground]\nheight = 0.5\ncolor = [1.0, 1.0, 1.0]\nks = 0.1\n[camera]\nfov = 30\n",
    )
    .unwrap();
}

/// Run the binary; returns (success, stderr).
fn lagrt(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lagrt"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_binary_reports_bad_input_on_one_line_and_fails() {
    let dir = common::temp_dir("bad-mesh-bin");
    let out = dir.join("out.png");
    let out = out.to_str().unwrap();
    let scene = dir.join("bad.toml");
    std::fs::write(&scene, "[camera]\nzoom = 2\n").unwrap();
    let mut cases: Vec<(Vec<String>, String)> = bad_files(&dir)
        .into_iter()
        .map(|(p, want)| {
            let p = p.to_str().unwrap().to_string();
            (
                vec!["render".into(), p, "--out".into(), out.into()],
                want.to_string(),
            )
        })
        .collect();
    cases.push((
        [
            "render",
            "builtin:cube",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
            out,
        ]
        .map(String::from)
        .to_vec(),
        "zoom".into(),
    ));
    cases.push((
        ["info", "builtin:torus:3"].map(String::from).to_vec(),
        "builtin:torus:3".into(),
    ));
    cases.push((
        [
            "bench",
            dir.join("nan.obj").to_str().unwrap(),
            "--size",
            "8x8",
        ]
        .map(String::from)
        .to_vec(),
        "not finite".into(),
    ));
    for (args, want) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, stderr) = lagrt(&args);
        assert!(!ok, "{args:?} succeeded");
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
        assert_eq!(
            stderr.trim_end().lines().count(),
            1,
            "{args:?}: one line, got {stderr:?}"
        );
        assert!(
            stderr.starts_with("lagrt: ") && stderr.contains(&want),
            "{args:?}: {stderr:?}, want {want:?}"
        );
    }
    // And a good run succeeds.
    let (ok, stderr) = lagrt(&["render", "builtin:cube", "--size", "16x16", "--out", out]);
    assert!(ok, "{stderr}");
}
