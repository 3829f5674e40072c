//! The workbench's scene: the mesh in a slightly reflective material on a reflective
//! ground plane, so that each switch has something to act on: `s` the mesh's shadow on
//! the ground, `r` the mirror images of mesh and ground in each other, `t` the
//! terminator of coarse smooth meshes, `g` the ground itself.

use crate::mesh::PolyMesh;
use crate::render::scene::{EffectsFile, GroundFile, MaterialFile};
use crate::render::SceneFile;

use super::camera::Orbit;
use super::method_panel::Effects;

/// Mirror reflectivity of the mesh: enough to show the ground in its lower half.
pub const MESH_REFLECTIVITY: f32 = 0.15;
/// Mirror reflectivity of the ground: enough to show the mesh's mirror image.
pub const GROUND_REFLECTIVITY: f32 = 0.3;

/// The scene of `mesh` seen from `orbit` with `effects`.
pub fn scene(mesh: &PolyMesh, orbit: &Orbit, effects: &Effects) -> SceneFile {
    SceneFile {
        camera: Some(orbit.camera(mesh)),
        effects: Some(EffectsFile {
            shadows: Some(effects.shadows),
            reflections: Some(effects.reflections),
            shadow_terminator: Some(effects.shadow_terminator),
            specular: None,
        }),
        material: Some(MaterialFile {
            reflectivity: Some(MESH_REFLECTIVITY),
            ..Default::default()
        }),
        ground: effects.ground.then(|| GroundFile {
            height: None,
            material: MaterialFile {
                reflectivity: Some(GROUND_REFLECTIVITY),
                ..Default::default()
            },
        }),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::{self, RunConfig};
    use crate::mesh;
    use crate::render::image_io::to_srgb8;
    use crate::render::Frame;

    fn render(mesh: &PolyMesh, method: &str, fx: Effects) -> Frame {
        let cfg = RunConfig {
            method: Some(method.parse().unwrap()),
            scene: scene(mesh, &Orbit::default(), &fx),
            size: Some((64, 48)),
            ..Default::default()
        };
        flow::run(mesh, &cfg, None, None).unwrap().frame
    }

    /// Pixels whose displayed colour differs by more than 4 of 255 in some channel.
    fn changed(a: &Frame, b: &Frame) -> usize {
        a.rgb
            .iter()
            .zip(&b.rgb)
            .filter(|(&p, &q)| {
                let (p, q) = (to_srgb8(p), to_srgb8(q));
                (0..3).any(|i| p[i].abs_diff(q[i]) > 4)
            })
            .count()
    }

    #[test]
    fn each_switch_visibly_changes_the_default_scene() {
        // The terminator shows on coarse smooth meshes: an 8-sided cylinder with phong
        // normals (1.6 % of the image changes; the ground's switches change far more).
        let mesh = mesh::load("builtin:cylinder:8").unwrap();
        let on = Effects::default();
        let base = render(&mesh, "phong", on);
        let n = (64 * 48) as usize;
        // At least 1 % of the image changes with each switch.
        for (name, fx) in [
            (
                "shadows",
                Effects {
                    shadows: false,
                    ..on
                },
            ),
            (
                "reflections",
                Effects {
                    reflections: false,
                    ..on
                },
            ),
            (
                "terminator",
                Effects {
                    shadow_terminator: false,
                    ..on
                },
            ),
            (
                "ground",
                Effects {
                    ground: false,
                    ..on
                },
            ),
        ] {
            let c = changed(&base, &render(&mesh, "phong", fx));
            assert!(c * 100 >= n, "{name}: only {c} of {n} pixels change");
        }
    }
}
