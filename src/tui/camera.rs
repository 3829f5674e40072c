//! The orbit camera: yaw, tilt and zoom about the mesh's bounding-box centre.

use glam::Vec3;

use crate::mesh::PolyMesh;
use crate::render::camera::{Camera, DEFAULT_FOV_DEGREES, DEFAULT_VIEW_DIRECTION};
use crate::render::scene::CameraFile;

/// The camera as an orbit about the mesh's bounding-box centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    /// Distance divisor: 1 fits the mesh in view, 2 is twice as close.
    pub zoom: f32,
}

impl Default for Orbit {
    /// The view `lagrt render` uses by default.
    fn default() -> Self {
        let d = DEFAULT_VIEW_DIRECTION;
        Orbit {
            yaw_deg: d.x.atan2(d.z).to_degrees(),
            pitch_deg: d.y.atan2(d.x.hypot(d.z)).to_degrees(),
            zoom: 1.0,
        }
    }
}

impl Orbit {
    /// Turn by `deg` of yaw.
    pub fn orbit(&mut self, deg: f32) {
        self.yaw_deg = (self.yaw_deg + deg).rem_euclid(360.0);
    }

    /// Tilt by `deg` of pitch, short of the poles.
    pub fn tilt(&mut self, deg: f32) {
        self.pitch_deg = (self.pitch_deg + deg).clamp(-85.0, 85.0);
    }

    /// Multiply the zoom, within 0.2..=20.
    pub fn zoom_by(&mut self, f: f32) {
        self.zoom = (self.zoom * f).clamp(0.2, 20.0);
    }

    /// The camera (world eye and target) looking at `mesh` from this orbit.
    pub fn camera(&self, mesh: &PolyMesh) -> CameraFile {
        let b = mesh.view_bounds();
        let r = b.radius.max(f32::MIN_POSITIVE);
        let distance = Camera::fit_distance(r, DEFAULT_FOV_DEGREES) / self.zoom;
        let (yaw, pitch) = (self.yaw_deg.to_radians(), self.pitch_deg.to_radians());
        let dir = Vec3::new(
            pitch.cos() * yaw.sin(),
            pitch.sin(),
            pitch.cos() * yaw.cos(),
        );
        let world = |p: Vec3| (mesh.origin + p.as_dvec3()).to_array();
        CameraFile {
            eye: Some(world(b.centre() + dir * distance)),
            target: Some(world(b.centre())),
            up: None,
            fov: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh;
    use crate::render::SceneFile;

    #[test]
    fn the_default_orbit_is_the_default_camera() {
        let mesh = mesh::load("builtin:torus:8x6").unwrap();
        let scene = SceneFile {
            camera: Some(Orbit::default().camera(&mesh)),
            ..Default::default()
        };
        let ours = scene
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        let theirs = SceneFile::default()
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        assert!(ours.camera.eye.distance(theirs.camera.eye) < 1e-4);
        assert!(ours.camera.target.distance(theirs.camera.target) < 1e-6);
    }

    #[test]
    fn zooming_in_moves_the_eye_closer_and_tilt_stops_short_of_the_pole() {
        let mesh = mesh::load("builtin:cube").unwrap();
        let dist = |o: &Orbit| {
            let c = o.camera(&mesh);
            let (e, t) = (c.eye.unwrap(), c.target.unwrap());
            ((e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2) + (e[2] - t[2]).powi(2)).sqrt()
        };
        let mut o = Orbit::default();
        let home = dist(&o);
        o.zoom_by(2.0);
        assert!((dist(&o) - home / 2.0).abs() < 1e-6 * home);
        for _ in 0..20 {
            o.tilt(15.0);
        }
        assert_eq!(o.pitch_deg, 85.0);
        o.orbit(-400.0);
        assert!((0.0..360.0).contains(&o.yaw_deg));
    }
}
