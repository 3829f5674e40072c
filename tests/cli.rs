//! The command line as a user runs it: the real binary, its JSON statistics, its images
//! read back, and its one-line errors (clap's own included).

mod common;

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

fn lagrt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lagrt"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(out: &Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `lagrt render MESH ARGS... --stats json --out OUT`: the statistics, parsed.
fn render_stats(mesh: &str, args: &[&str], out: &Path) -> Value {
    let mut all = vec![
        "render",
        mesh,
        "--stats",
        "json",
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let text = stdout(&lagrt(&all));
    assert_eq!(text.lines().count(), 1, "one JSON line: {text}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn count(stats: &Value, key: &str) -> u64 {
    stats[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} is a count in {stats}"))
}

/// The linear RGB of an EXR file.
fn read_exr(path: &Path) -> (u32, u32, Vec<[f32; 3]>) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_rgb32f();
    let px = img.pixels().map(|p| p.0).collect();
    (img.width(), img.height(), px)
}

#[test]
fn stats_json_counts_the_rays_cast() {
    let dir = common::temp_dir("cli-stats");
    let png = dir.join("out.png");
    let s = render_stats("builtin:icosphere:2", &["--size", "24x16"], &png);
    assert_eq!(s["mesh"], "builtin:icosphere:2");
    assert_eq!(s["method"], "flat");
    assert_eq!((count(&s, "width"), count(&s, "height")), (24, 16));
    assert_eq!(count(&s, "rays_primary"), 24 * 16);
    assert_eq!(
        count(&s, "rays_reflection"),
        0,
        "no mirror, no reflection ray"
    );
    assert!(
        count(&s, "rays_shadow") > 0,
        "the default light casts shadows"
    );
    assert_eq!(count(&s, "nonfinite_samples"), 0);
    assert_eq!(count(&s, "faces"), 320);
    assert!(s["render_ms"].as_f64().is_some_and(|t| t >= 0.0), "{s}");
    assert!(png.is_file(), "the image is written too");

    let scene = dir.join("mirror.toml");
    std::fs::write(&scene, "[material]\nreflectivity = 0.5\n[ground]\n").unwrap();
    let m = render_stats(
        "builtin:icosphere:2",
        &["--size", "24x16", "--scene", scene.to_str().unwrap()],
        &png,
    );
    assert_eq!(count(&m, "rays_primary"), 24 * 16);
    assert!(count(&m, "rays_reflection") > 0, "a mirror reflects: {m}");
}

#[test]
fn brute_force_renders_the_bvh_image() {
    let dir = common::temp_dir("cli-accel");
    let (bvh, brute) = (dir.join("bvh.exr"), dir.join("brute.exr"));
    // Shadow and reflection rays go through the accelerator too.
    let scene = dir.join("ground.toml");
    std::fs::write(&scene, "[ground]\nreflectivity = 0.3\n").unwrap();
    let scene = scene.to_str().unwrap();
    let args = ["--size", "32x32", "--method", "phong", "--scene", scene];
    let a = render_stats("builtin:torus:12x8", &args, &bvh);
    let mut brute_args = args.to_vec();
    brute_args.extend(["--accel", "brute-force"]);
    let b = render_stats("builtin:torus:12x8", &brute_args, &brute);
    assert_eq!(
        (a["accel"].as_str(), b["accel"].as_str()),
        (Some("bvh"), Some("brute-force"))
    );
    let (ia, ib) = (read_exr(&bvh), read_exr(&brute));
    assert_eq!(ia.2.len(), 32 * 32);
    let bits =
        |px: &[[f32; 3]]| -> Vec<[u32; 3]> { px.iter().map(|c| c.map(f32::to_bits)).collect() };
    assert_eq!(bits(&ia.2), bits(&ib.2), "the same image, bit for bit");
    assert!(
        ia.2.iter().filter(|c| **c != ia.2[0]).count() > 100,
        "the image shows the torus"
    );
    for key in ["rays_primary", "rays_shadow", "rays_reflection"] {
        assert_eq!(count(&a, key), count(&b, key), "{key}");
        assert!(count(&a, key) > 0, "{key} cast");
    }
    // Brute force tests every triangle per ray: far more tests than the BVH, no boxes.
    assert!(count(&b, "triangle_tests") > 4 * count(&a, "triangle_tests"));
    assert_eq!(count(&b, "box_tests"), 0);
}

#[test]
fn normal_aov_exr_holds_unit_normals_on_the_object() {
    let dir = common::temp_dir("cli-aov");
    let (normal, depth) = (dir.join("n.exr"), dir.join("depth.exr"));
    for (aov, path) in [("normal", &normal), ("depth", &depth)] {
        let out = lagrt(&[
            "render",
            "builtin:icosphere:2",
            "--method",
            "phong",
            "--size",
            "32x24",
            "--aov",
            aov,
            "--out",
            path.to_str().unwrap(),
        ]);
        stdout(&out);
    }
    let (w, h, n) = read_exr(&normal);
    let (_, _, depth) = read_exr(&depth);
    assert_eq!((w, h), (32, 24));
    // The depth pass tells the object (a distance) from the background (0).
    let mut object = 0;
    for (i, (n, t)) in n.iter().zip(&depth).enumerate() {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if t[0] > 0.0 {
            object += 1;
            assert!(
                (len - 1.0).abs() < 1e-4,
                "pixel {i}: normal {n:?} of length {len}"
            );
        } else {
            assert_eq!(*n, [0.0; 3], "pixel {i}: background holds no normal");
        }
    }
    assert!(object > w * h / 10, "{object} object pixels");
    assert!(object < w * h, "some background");
}

#[test]
fn info_reports_a_mesh_and_lists_the_primitives() {
    let list = stdout(&lagrt(&["info", "--list"]));
    for name in [
        "icosphere:L",
        "uv-sphere:SxR",
        "torus:SxR",
        "cube",
        "plane[:N]",
    ] {
        assert!(
            list.lines()
                .any(|l| l.trim_start().starts_with(&format!("builtin:{name} "))),
            "{name} in {list}"
        );
    }
    let report = stdout(&lagrt(&["info", "builtin:cube"]));
    let field = |key: &str| {
        report
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .map(str::trim)
            .unwrap_or_else(|| panic!("{key} in {report}"))
    };
    assert_eq!(field("vertices"), "8");
    assert_eq!(field("faces"), "6 (6 quads)");
    assert_eq!(field("triangles"), "12");
    assert_eq!(field("edges"), "12");
    assert_eq!(field("boundary edges"), "0");
    assert!(
        !report.contains("built-in meshes"),
        "no list without --list"
    );
}

#[test]
fn bad_arguments_fail_with_one_line_starting_lagrt() {
    for (args, want) in [
        (&["render", "builtin:cube", "--size", "0x5"][..], "0x5"),
        (&["render", "builtin:cube", "--size", "5"], "WxH"),
        (
            &["render", "builtin:cube", "--size", "16385x1"],
            "1..=16384",
        ),
        (
            &["render", "builtin:cube", "--size", "16384x16384"],
            "268435456 pixels, at most 67108864",
        ),
        (&["bench", "builtin:cube", "--size", "9000x9000"], "pixels"),
        (
            &["render", "builtin:cube", "--method", "gouraud"],
            "gouraud",
        ),
        (&["render", "builtin:cube", "--method", "loop:x"], "loop:x"),
        (&["render", "builtin:cube", "extra"], "'extra'"),
        (&["info", "builtin:cube", "more"], "'more'"),
        (&["render", "builtin:cube", "--frobnicate"], "--frobnicate"),
        (&["render"], "<MESH>"),
        (&["renderr"], "renderr"),
        (&["render", "builtin:cube", "--accel", "kd-tree"], "kd-tree"),
    ] {
        let out = lagrt(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert_eq!(out.status.code(), Some(2), "{args:?}: usage errors exit 2");
        assert!(out.stdout.is_empty(), "{args:?}: nothing on stdout");
        assert_eq!(
            stderr.trim_end().lines().count(),
            1,
            "{args:?}: one line, got {stderr:?}"
        );
        assert!(
            stderr.starts_with("lagrt: ") && stderr.contains(want),
            "{args:?}: {stderr:?}, want {want:?}"
        );
    }
    // Help and version are not errors.
    for args in [&["--help"][..], &["render", "--help"], &["--version"]] {
        let text = stdout(&lagrt(args));
        assert!(text.contains("lagrt"), "{args:?}: {text}");
    }
    // `render --help` names every method family the parser accepts.
    let help = stdout(&lagrt(&["render", "--help"]));
    for family in [
        "flat",
        "phong",
        "simple:1",
        "catmull-clark:1",
        "loop:1",
        "lagrange-curve:16",
        "lagrange-quadratic",
        "lagrange-surface",
    ] {
        assert!(family.parse::<lagrt::method::Method>().is_ok(), "{family}");
        let name = family.split(':').next().unwrap();
        assert!(help.contains(name), "render --help lacks {name}: {help}");
    }
}
