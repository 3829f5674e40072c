//! Scene TOML: parsing never panics, and a scene that parses either resolves against a
//! small mesh to finite numbers only or is refused with an error (a degenerate camera).
#![no_main]

use glam::{DVec3, Vec3};
use lagrt::geometry::Bounds;
use lagrt::render::scene::SceneFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|s: &str| {
    let Ok(file) = SceneFile::parse(s) else {
        return;
    };
    let bounds = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
    let Ok(scene) = file.resolve(&bounds, DVec3::ZERO, &[]) else {
        return;
    };
    let c = &scene.camera;
    for v in [c.eye, c.target, c.up, scene.background, scene.ambient] {
        assert!(v.is_finite(), "{s:?}: {scene:?}");
    }
    for l in &scene.lights {
        assert!(l.position.is_finite() && l.radiance.is_finite(), "{s:?}: {l:?}");
    }
});
