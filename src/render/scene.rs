//! Scenes: the camera, lights, materials and settings of a render, from a TOML file or
//! defaults that fit the mesh in view with one light.
//!
//! Every key of the file is optional; an unknown key or a bad value is an error naming it.
//! Positions in the file are world coordinates; they are moved into the mesh's recentred
//! frame here.

use std::collections::BTreeMap;
use std::path::Path;

use glam::{DVec3, Vec3};
use serde::Deserialize;

use super::camera::{Camera, DEFAULT_FOV_DEGREES, DEFAULT_VIEW_DIRECTION};
use crate::error::{Error, Result};
use crate::geometry::Bounds;
use crate::mesh::MeshMaterial;

/// How a light's contribution falls off with distance `d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Falloff {
    /// `1 / d`, as the paper's equations 2 and 3 divide.
    #[default]
    Linear,
    /// No falloff.
    None,
    /// `1 / d^2`, the physical law.
    InverseSquare,
}

impl Falloff {
    /// The attenuation factor at distance `d`.
    #[inline]
    pub fn factor(self, d: f32) -> f32 {
        match self {
            Falloff::Linear => 1.0 / d,
            Falloff::None => 1.0,
            Falloff::InverseSquare => 1.0 / (d * d),
        }
    }
}

/// A material of the paper's model. Colours are premultiplied: `ka = Ka * colour`, and so on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Ambient reflectance (equation 1).
    pub ka: Vec3,
    /// Diffuse reflectance (equation 2).
    pub kd: Vec3,
    /// Specular reflectance (equation 3); zero means no specular term.
    pub ks: Vec3,
    /// Phong exponent `n`.
    pub n: f32,
    /// Weight of the mirror-reflected ray; zero means no reflection ray.
    pub reflectivity: f32,
    /// MTL `illum 0`: the colour as is, no lighting.
    pub unlit: bool,
}

impl Material {
    /// True when the material has a specular term.
    pub fn has_specular(&self) -> bool {
        !self.unlit && self.ks.max_element() > 0.0
    }
}

/// A point light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    pub position: Vec3,
    /// Colour times intensity: `Id = Is` of equations 2 and 3.
    pub radiance: Vec3,
    pub casts_shadows: bool,
}

/// The effects the scene calls for, fixed before the first ray.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Effects {
    pub shadows: bool,
    pub specular: bool,
    pub reflections: bool,
    /// Shadow rays from the curved surface the vertex normals imply (Hanika 2021).
    pub shadow_terminator: bool,
}

/// An optional ground plane `y = height` under the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    pub height: f32,
    pub material: Material,
}

/// A resolved scene in the mesh's local frame, ready to render.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub width: u32,
    pub height: u32,
    pub camera: Camera,
    pub lights: Vec<Light>,
    /// One per mesh material (at least one).
    pub materials: Vec<Material>,
    pub ground: Option<Ground>,
    pub background: Vec3,
    /// Ambient light `Ia` (equation 1).
    pub ambient: Vec3,
    pub falloff: Falloff,
    /// Reflection depth limit.
    pub max_depth: u32,
    /// What the scene asked for; [`Scene::effects`] gives what actually runs.
    pub requested: Effects,
}

impl Scene {
    /// The effects that run: those requested that some material or light calls for.
    pub fn effects(&self) -> Effects {
        let mats = || {
            self.materials
                .iter()
                .chain(self.ground.as_ref().map(|g| &g.material))
        };
        let lit = !self.lights.is_empty();
        Effects {
            shadows: self.requested.shadows && self.lights.iter().any(|l| l.casts_shadows),
            specular: self.requested.specular && lit && mats().any(|m| m.has_specular()),
            reflections: self.requested.reflections
                && self.max_depth > 0
                && mats().any(|m| m.reflectivity > 0.0),
            shadow_terminator: self.requested.shadow_terminator,
        }
    }
}

/// A material as the scene file states it; unset fields keep the mesh's (MTL) values or
/// the defaults.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialFile {
    /// Base colour, multiplied into `ka` and `kd`. Default [0.85, 0.62, 0.42].
    pub color: Option<[f32; 3]>,
    /// Ambient coefficient. Default 0.1.
    pub ka: Option<f32>,
    /// Diffuse coefficient. Default 0.9.
    pub kd: Option<f32>,
    /// Specular coefficient (white highlight). Default 0.5.
    pub ks: Option<f32>,
    /// Phong exponent. Default 32.
    pub n: Option<f32>,
    /// Mirror reflectivity in [0, 1]. Default 0.
    pub reflectivity: Option<f32>,
}

/// A light as the scene file states it.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LightFile {
    /// World position. Default: above, left of and in front of the mesh.
    pub position: Option<[f64; 3]>,
    /// Default white.
    pub color: Option<[f32; 3]>,
    /// Default: the falloff at the mesh centre times intensity is 1 (so `Kd` shows as is).
    pub intensity: Option<f32>,
    /// Default true.
    pub shadows: Option<bool>,
}

/// The camera as the scene file states it.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// World position. Default: fitted to the mesh, seen from (0.35, 0.45, 1).
    pub eye: Option<[f64; 3]>,
    /// World point looked at. Default: the bounding-box centre.
    pub target: Option<[f64; 3]>,
    /// Default +y.
    pub up: Option<[f32; 3]>,
    /// Vertical field of view in degrees. Default 40.
    pub fov: Option<f32>,
}

/// Effect switches of the scene file.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EffectsFile {
    /// Default true.
    pub shadows: Option<bool>,
    /// Default true (runs only where a material has `ks > 0`).
    pub specular: Option<bool>,
    /// Default true (runs only where a material reflects).
    pub reflections: Option<bool>,
    /// Default true.
    pub shadow_terminator: Option<bool>,
}

/// The ground plane of the scene file.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroundFile {
    /// World y of the plane. Default: the bottom of the mesh's bounding box.
    pub height: Option<f64>,
    /// Default: a light grey, `ks = 0`.
    #[serde(flatten)]
    pub material: MaterialFile,
}

/// A scene file (TOML). Every key optional.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Image width in pixels. Default 512.
    pub width: Option<u32>,
    /// Image height in pixels. Default 512.
    pub height: Option<u32>,
    /// Colour of rays that hit nothing. Default [0.05, 0.05, 0.07].
    pub background: Option<[f32; 3]>,
    /// Ambient light `Ia`. Default [1, 1, 1].
    pub ambient: Option<[f32; 3]>,
    /// `linear` (default, the paper's), `none` or `inverse-square`.
    pub falloff: Option<Falloff>,
    /// Reflection depth limit. Default 3.
    pub max_depth: Option<u32>,
    pub effects: Option<EffectsFile>,
    pub camera: Option<CameraFile>,
    /// Default: one light.
    pub lights: Option<Vec<LightFile>>,
    /// Applies to every mesh material.
    pub material: Option<MaterialFile>,
    /// Per MTL material name, applied after `material`.
    pub materials: Option<BTreeMap<String, MaterialFile>>,
    pub ground: Option<GroundFile>,
}

impl SceneFile {
    /// Parse a scene file; errors name the file, the line and the key.
    pub fn load(path: &Path) -> Result<SceneFile> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::new(format!("{}: cannot read: {e}", path.display())))?;
        Self::parse(&text).map_err(|e| Error::new(format!("{}: {e}", path.display())))
    }

    /// Parse scene TOML text.
    pub fn parse(text: &str) -> Result<SceneFile> {
        let file: SceneFile = toml::from_str(text)
            .map_err(|e| Error::new(e.to_string().trim().replace('\n', " ").replace("  ", " ")))?;
        file.check()?;
        Ok(file)
    }

    fn check(&self) -> Result<()> {
        let positive = |key: &str, v: Option<f32>| match v {
            Some(x) if !(x.is_finite() && x > 0.0) => Err(Error::new(format!(
                "{key} must be a positive number, not {x}"
            ))),
            _ => Ok(()),
        };
        for (key, v) in [("width", self.width), ("height", self.height)] {
            if v == Some(0) || v.is_some_and(|v| v > 16384) {
                return Err(Error::new(format!("{key} must be in 1..=16384")));
            }
        }
        if let Some(c) = &self.camera {
            if c.fov.is_some_and(|f| !(f > 0.0 && f < 180.0)) {
                return Err(Error::new("camera.fov must be in (0, 180) degrees"));
            }
        }
        for (i, l) in self.lights.iter().flatten().enumerate() {
            if l.intensity.is_some_and(|x| !(x.is_finite() && x >= 0.0)) {
                return Err(Error::new(format!("lights[{i}].intensity must be >= 0")));
            }
        }
        let mats = self
            .material
            .iter()
            .map(|m| ("material".to_string(), m))
            .chain(
                self.materials
                    .iter()
                    .flatten()
                    .map(|(k, m)| (format!("materials.{k}"), m)),
            )
            .chain(
                self.ground
                    .iter()
                    .map(|g| ("ground".to_string(), &g.material)),
            );
        for (key, m) in mats {
            positive(&format!("{key}.n"), m.n)?;
            for (field, v) in [("ka", m.ka), ("kd", m.kd), ("ks", m.ks)] {
                if v.is_some_and(|x| !(x.is_finite() && x >= 0.0)) {
                    return Err(Error::new(format!("{key}.{field} must be >= 0")));
                }
            }
            if m.reflectivity.is_some_and(|r| !(0.0..=1.0).contains(&r)) {
                return Err(Error::new(format!("{key}.reflectivity must be in [0, 1]")));
            }
        }
        Ok(())
    }

    /// Resolve against a mesh: its bounds (local frame), world origin and MTL materials.
    pub fn resolve(
        &self,
        bounds: &Bounds,
        origin: DVec3,
        mesh_materials: &[MeshMaterial],
    ) -> Scene {
        let local = |p: [f64; 3]| (DVec3::from_array(p) - origin).as_vec3();
        let cam_file = self.camera.clone().unwrap_or_default();
        let fov = cam_file.fov.unwrap_or(DEFAULT_FOV_DEGREES);
        let mut camera = Camera::fit(bounds, DEFAULT_VIEW_DIRECTION, fov);
        if let Some(t) = cam_file.target {
            camera.target = local(t);
        }
        if let Some(e) = cam_file.eye {
            camera.eye = local(e);
        }
        if let Some(u) = cam_file.up {
            camera.up = Vec3::from_array(u);
        }
        let falloff = self.falloff.unwrap_or_default();
        let centre = bounds.centre();
        let r = bounds.aabb.bounding_radius().max(f32::MIN_POSITIVE);
        let default_light = centre + Vec3::new(-0.5, 1.0, 0.8).normalize() * 3.0 * r;
        let lights = match &self.lights {
            Some(ls) => ls.clone(),
            None => vec![LightFile::default()],
        };
        let lights = lights
            .iter()
            .map(|l| {
                let position = l.position.map(local).unwrap_or(default_light);
                let d = (position - centre).length().max(f32::MIN_POSITIVE);
                let intensity = l.intensity.unwrap_or(1.0 / falloff.factor(d));
                Light {
                    position,
                    radiance: Vec3::from_array(l.color.unwrap_or([1.0; 3])) * intensity,
                    casts_shadows: l.shadows.unwrap_or(true),
                }
            })
            .collect();
        let overrides = self.material.clone().unwrap_or_default();
        let mut materials: Vec<Material> = mesh_materials
            .iter()
            .map(|m| {
                let named = self.materials.as_ref().and_then(|ms| ms.get(&m.name));
                material(Some(m), &overrides, named)
            })
            .collect();
        if materials.is_empty() {
            materials.push(material(None, &overrides, None));
        }
        let ground = self.ground.as_ref().map(|g| {
            let grey = MaterialFile {
                color: Some([0.7, 0.7, 0.7]),
                ks: Some(0.0),
                ..Default::default()
            };
            Ground {
                height: g
                    .height
                    .map(|h| (h - origin.y) as f32)
                    .unwrap_or(bounds.aabb.min.y),
                material: material(None, &grey, Some(&g.material)),
            }
        });
        let fx = self.effects.clone().unwrap_or_default();
        Scene {
            width: self.width.unwrap_or(512),
            height: self.height.unwrap_or(512),
            camera,
            lights,
            materials,
            ground,
            background: Vec3::from_array(self.background.unwrap_or([0.05, 0.05, 0.07])),
            ambient: Vec3::from_array(self.ambient.unwrap_or([1.0; 3])),
            falloff,
            max_depth: self.max_depth.unwrap_or(3),
            requested: Effects {
                shadows: fx.shadows.unwrap_or(true),
                specular: fx.specular.unwrap_or(true),
                reflections: fx.reflections.unwrap_or(true),
                shadow_terminator: fx.shadow_terminator.unwrap_or(true),
            },
        }
    }
}

/// Combine an MTL material with the scene's overrides (`base`, then `named`).
fn material(
    mtl: Option<&MeshMaterial>,
    base: &MaterialFile,
    named: Option<&MaterialFile>,
) -> Material {
    let pick = |f: fn(&MaterialFile) -> Option<f32>| named.and_then(f).or_else(|| f(base));
    let color = named
        .and_then(|m| m.color)
        .or(base.color)
        .map(Vec3::from_array);
    let default_color = Vec3::new(0.85, 0.62, 0.42);
    let scalar =
        |f: fn(&MaterialFile) -> Option<f32>, from_mtl: Option<Vec3>, default: f32, tint: Vec3| {
            match (pick(f), from_mtl, color) {
                (Some(k), _, c) => c.unwrap_or(tint) * k,
                (None, Some(v), None) => v,
                (None, Some(v), Some(c)) => c * v.max_element(),
                (None, None, c) => c.unwrap_or(tint) * default,
            }
        };
    let mtl_kd = mtl.and_then(|m| m.kd);
    let tint = mtl_kd.unwrap_or(default_color);
    let mut m = Material {
        ka: scalar(|m| m.ka, mtl.and_then(|m| m.ka), 0.1, tint),
        kd: scalar(
            |m| m.kd,
            mtl_kd,
            0.9,
            if mtl_kd.is_some() { Vec3::ONE } else { tint },
        ),
        // The highlight is the light's colour: the base colour tints ka and kd only.
        ks: pick(|m| m.ks)
            .map(Vec3::splat)
            .or(mtl.and_then(|m| m.ks))
            .unwrap_or(Vec3::splat(0.5)),
        n: pick(|m| m.n)
            .or(mtl.and_then(|m| m.ns))
            .unwrap_or(32.0)
            .max(1e-3),
        reflectivity: pick(|m| m.reflectivity).unwrap_or(0.0),
        unlit: false,
    };
    // A kd given by the MTL file is already the colour: don't tint it twice.
    if pick(|m| m.kd).is_none() && mtl_kd.is_some() && color.is_none() {
        m.kd = mtl_kd.unwrap_or(default_color);
    }
    // MTL illum: 0 colour only, 1 no highlight, 2 highlight, 3 highlight + reflection.
    match mtl.and_then(|m| m.illum) {
        Some(0) => m.unlit = true,
        Some(1) => m.ks = Vec3::ZERO,
        Some(3..) if pick(|m| m.reflectivity).is_none() => {
            m.reflectivity = (m.ks.element_sum() / 3.0).clamp(0.0, 1.0)
        }
        _ => {}
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_named() {
        let e = SceneFile::parse("widht = 3").unwrap_err().0;
        assert!(e.contains("widht"), "{e}");
        let e = SceneFile::parse("[camera]\nfov = 200").unwrap_err().0;
        assert!(e.contains("camera.fov"), "{e}");
        let e = SceneFile::parse("falloff = \"cubic\"").unwrap_err().0;
        assert!(e.contains("cubic") || e.contains("falloff"), "{e}");
        let e = SceneFile::parse("[material]\nreflectivity = 2")
            .unwrap_err()
            .0;
        assert!(e.contains("material.reflectivity"), "{e}");
    }

    #[test]
    fn effects_follow_materials_and_lights() {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        let s = SceneFile::default().resolve(&b, DVec3::ZERO, &[]);
        let fx = s.effects();
        assert!(fx.shadows && fx.specular && !fx.reflections);
        let s =
            SceneFile::parse("[material]\nks = 0\nreflectivity = 0.5\n[[lights]]\nshadows = false")
                .unwrap()
                .resolve(&b, DVec3::ZERO, &[]);
        let fx = s.effects();
        assert!(!fx.shadows && !fx.specular && fx.reflections);
    }

    #[test]
    fn mtl_illum_is_honoured() {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        let mtl = |illum| MeshMaterial {
            name: "m".into(),
            ka: None,
            kd: Some(Vec3::new(0.5, 0.2, 0.1)),
            ks: Some(Vec3::splat(0.4)),
            ns: Some(10.0),
            illum: Some(illum),
        };
        let s = SceneFile::default().resolve(&b, DVec3::ZERO, &[mtl(1)]);
        assert_eq!(s.materials[0].kd, Vec3::new(0.5, 0.2, 0.1));
        assert!(!s.effects().specular);
        let s = SceneFile::default().resolve(&b, DVec3::ZERO, &[mtl(3)]);
        assert!(s.effects().reflections && s.effects().specular);
        assert!(s.materials[0].reflectivity > 0.0);
        let s = SceneFile::default().resolve(&b, DVec3::ZERO, &[mtl(0)]);
        assert!(s.materials[0].unlit && !s.effects().specular);
    }
}
