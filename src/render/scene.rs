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

/// The deepest mirror recursion a scene may ask for. The Whitted tracer recurses once per
/// bounce, so this bounds its stack; beyond a few bounces a mirror adds nothing visible.
pub const MAX_DEPTH: u32 = 64;
/// The most lights a scene may have: each costs a shadow ray per hit.
pub const MAX_LIGHTS: usize = 256;
/// The largest image side, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The most pixels an image may have (8192 x 8192): a frame holds colour, normals, depth
/// and polygon ids per pixel, so this keeps one frame to a few GB at most.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;

/// The largest scene file read: scene files are a few hundred bytes.
pub const MAX_SCENE_BYTES: u64 = 1 << 20;

/// Read a file of at most `max` bytes. The size is checked before reading, so a huge file
/// fails at once naming itself instead of exhausting memory; a file that grows while it is
/// read is cut at `max + 1` bytes and refused the same way.
pub fn read_capped(path: &Path, max: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let cannot = |e: std::io::Error| Error::new(format!("{}: cannot read: {e}", path.display()));
    let too_big = |bytes: u64| {
        Error::new(format!(
            "{}: {bytes} bytes, more than the {max} this file may have",
            path.display()
        ))
    };
    let file = std::fs::File::open(path).map_err(cannot)?;
    let bytes = file.metadata().map_err(cannot)?.len();
    if bytes > max {
        return Err(too_big(bytes));
    }
    let mut data = Vec::with_capacity(bytes as usize);
    file.take(max + 1).read_to_end(&mut data).map_err(cannot)?;
    if data.len() as u64 > max {
        return Err(too_big(data.len() as u64));
    }
    Ok(data)
}

/// [`read_capped`] for UTF-8 text.
pub fn read_text(path: &Path, max: u64) -> Result<String> {
    String::from_utf8(read_capped(path, max)?)
        .map_err(|e| Error::new(format!("{}: not UTF-8 text: {e}", path.display())))
}

/// Check an image size against [`MAX_IMAGE_SIDE`] and [`MAX_IMAGE_PIXELS`] before any
/// frame is allocated.
pub fn check_image_size(width: u32, height: u32) -> std::result::Result<(), String> {
    let pixels = width as u64 * height as u64;
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        Err(format!(
            "{width}x{height}: each side must be in 1..={MAX_IMAGE_SIDE}"
        ))
    } else if pixels > MAX_IMAGE_PIXELS {
        Err(format!(
            "{width}x{height} is {pixels} pixels, at most {MAX_IMAGE_PIXELS}"
        ))
    } else {
        Ok(())
    }
}

/// An error naming `key` when one of `values` is NaN or infinite.
fn finite<'a, T: Copy + Into<f64> + std::fmt::Display + 'a>(
    key: &str,
    values: impl IntoIterator<Item = &'a T>,
) -> Result<()> {
    match values.into_iter().find(|&&v| !v.into().is_finite()) {
        Some(v) => Err(Error::new(format!("{key}: {v} is not a finite number"))),
        None => Ok(()),
    }
}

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
        let text = read_text(path, MAX_SCENE_BYTES)?;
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
            if v == Some(0) || v.is_some_and(|v| v > MAX_IMAGE_SIDE) {
                return Err(Error::new(format!("{key} must be in 1..={MAX_IMAGE_SIDE}")));
            }
        }
        check_image_size(self.width.unwrap_or(512), self.height.unwrap_or(512))
            .map_err(|e| Error::new(format!("width x height: {e}")))?;
        if let Some(d) = self.max_depth.filter(|&d| d > MAX_DEPTH) {
            return Err(Error::new(format!(
                "max_depth must be at most {MAX_DEPTH}, not {d}"
            )));
        }
        finite("background", self.background.iter().flatten())?;
        finite("ambient", self.ambient.iter().flatten())?;
        if let Some(c) = &self.camera {
            finite("camera.eye", c.eye.iter().flatten())?;
            finite("camera.target", c.target.iter().flatten())?;
            finite("camera.up", c.up.iter().flatten())?;
            if c.fov.is_some_and(|f| !(f > 0.0 && f < 180.0)) {
                return Err(Error::new("camera.fov must be in (0, 180) degrees"));
            }
        }
        let lights = self.lights.as_deref().unwrap_or_default();
        if lights.len() > MAX_LIGHTS {
            return Err(Error::new(format!(
                "lights: {} lights, at most {MAX_LIGHTS}",
                lights.len()
            )));
        }
        for (i, l) in lights.iter().enumerate() {
            finite(
                &format!("lights[{i}].position"),
                l.position.iter().flatten(),
            )?;
            finite(&format!("lights[{i}].color"), l.color.iter().flatten())?;
            if l.intensity.is_some_and(|x| !(x.is_finite() && x >= 0.0)) {
                return Err(Error::new(format!("lights[{i}].intensity must be >= 0")));
            }
        }
        if let Some(g) = &self.ground {
            finite("ground.height", g.height.iter())?;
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
            finite(&format!("{key}.color"), m.color.iter().flatten())?;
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
    /// Fails on a degenerate camera (the eye at the target, `up` zero or along the view)
    /// and on positions or default intensities that overflow once moved into the mesh's
    /// frame.
    pub fn resolve(
        &self,
        bounds: &Bounds,
        origin: DVec3,
        mesh_materials: &[MeshMaterial],
    ) -> Result<Scene> {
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
        check_camera(&camera)?;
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
            .enumerate()
            .map(|(i, l)| {
                let position = l.position.map(local).unwrap_or(default_light);
                let d = (position - centre).length().max(f32::MIN_POSITIVE);
                let intensity = l.intensity.unwrap_or(1.0 / falloff.factor(d));
                let light = Light {
                    position,
                    radiance: Vec3::from_array(l.color.unwrap_or([1.0; 3])) * intensity,
                    casts_shadows: l.shadows.unwrap_or(true),
                };
                if !(light.position.is_finite() && light.radiance.is_finite()) {
                    return Err(Error::new(format!(
                        "lights[{i}]: position or intensity out of range (too far from the mesh)"
                    )));
                }
                Ok(light)
            })
            .collect::<Result<Vec<_>>>()?;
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
        if ground.is_some_and(|g| !g.height.is_finite()) {
            return Err(Error::new(
                "ground.height is out of range (too far from the mesh)",
            ));
        }
        let fx = self.effects.clone().unwrap_or_default();
        Ok(Scene {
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
        })
    }
}

/// Reject cameras with no view direction or no up direction to build an image plane
/// from; a silent fallback would render a view nobody asked for.
fn check_camera(c: &Camera) -> Result<()> {
    let forward = c.target - c.eye;
    if !(c.eye.is_finite() && c.target.is_finite()) {
        return Err(Error::new(
            "camera.eye and camera.target are out of range (too far from the mesh)",
        ));
    }
    if forward.length_squared() < f32::MIN_POSITIVE {
        return Err(Error::new(format!(
            "camera.eye equals camera.target ({}): no view direction",
            c.eye
        )));
    }
    if c.up.length_squared() < f32::MIN_POSITIVE {
        return Err(Error::new("camera.up is zero"));
    }
    if forward.normalize().cross(c.up.normalize()).length() < 1e-4 {
        return Err(Error::new(format!(
            "camera.up {} is parallel to the view direction {}; give another camera.up",
            c.up,
            forward.normalize()
        )));
    }
    Ok(())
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
        // A scene kd scales the MTL colour, as a scene ka does.
        kd: scalar(|m| m.kd, mtl_kd, 0.9, tint),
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
        assert!(e.contains("falloff") && e.contains("cubic"), "{e}");
        let e = SceneFile::parse("[material]\nreflectivity = 2")
            .unwrap_err()
            .0;
        assert!(e.contains("material.reflectivity"), "{e}");
    }

    #[test]
    fn effects_follow_materials_and_lights() {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        let s = SceneFile::default().resolve(&b, DVec3::ZERO, &[]).unwrap();
        let fx = s.effects();
        assert!(fx.shadows && fx.specular && !fx.reflections);
        let s =
            SceneFile::parse("[material]\nks = 0\nreflectivity = 0.5\n[[lights]]\nshadows = false")
                .unwrap()
                .resolve(&b, DVec3::ZERO, &[])
                .unwrap();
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
        let s = SceneFile::default()
            .resolve(&b, DVec3::ZERO, &[mtl(1)])
            .unwrap();
        assert_eq!(s.materials[0].kd, Vec3::new(0.5, 0.2, 0.1));
        assert!(!s.effects().specular);
        let s = SceneFile::default()
            .resolve(&b, DVec3::ZERO, &[mtl(3)])
            .unwrap();
        assert!(s.effects().reflections && s.effects().specular);
        assert!(s.materials[0].reflectivity > 0.0);
        let s = SceneFile::default()
            .resolve(&b, DVec3::ZERO, &[mtl(0)])
            .unwrap();
        assert!(s.materials[0].unlit && !s.effects().specular);
    }

    #[test]
    fn non_finite_numbers_are_errors_naming_the_key() {
        for (text, key) in [
            ("background = [nan, 0, 0]", "background"),
            ("ambient = [0, inf, 0]", "ambient"),
            ("[camera]\neye = [nan, 0, 0]", "camera.eye"),
            ("[camera]\ntarget = [0, 0, -inf]", "camera.target"),
            ("[camera]\nup = [0, nan, 0]", "camera.up"),
            ("[camera]\nfov = nan", "camera.fov"),
            ("[[lights]]\nposition = [nan, 0, 0]", "lights[0].position"),
            ("[[lights]]\ncolor = [1, 1, inf]", "lights[0].color"),
            (
                "[[lights]]\n[[lights]]\nintensity = nan",
                "lights[1].intensity",
            ),
            ("[material]\ncolor = [nan, 1, 1]", "material.color"),
            ("[material]\nn = inf", "material.n"),
            ("[materials.steel]\nkd = nan", "materials.steel.kd"),
            ("[material]\nreflectivity = nan", "material.reflectivity"),
            ("[ground]\nheight = nan", "ground.height"),
            ("[ground]\nks = -inf", "ground.ks"),
        ] {
            let e = SceneFile::parse(text).unwrap_err().0;
            assert!(e.starts_with(key), "{text}: {e}");
        }
    }

    #[test]
    fn sizes_depths_and_light_counts_are_bounded() {
        let e = SceneFile::parse("max_depth = 100000").unwrap_err().0;
        assert!(e.contains("max_depth") && e.contains("64"), "{e}");
        assert!(SceneFile::parse("max_depth = 64").is_ok());
        let e = SceneFile::parse("width = 16384\nheight = 16384")
            .unwrap_err()
            .0;
        assert!(e.contains("pixels"), "{e}");
        assert!(SceneFile::parse("width = 8192\nheight = 8192").is_ok());
        assert!(check_image_size(16385, 1).is_err() && check_image_size(0, 5).is_err());
        let lights = "[[lights]]\n".repeat(MAX_LIGHTS + 1);
        let e = SceneFile::parse(&lights).unwrap_err().0;
        assert!(e.starts_with("lights:") && e.contains("257"), "{e}");
    }

    #[test]
    fn huge_scene_files_fail_before_reading() {
        let path = std::env::temp_dir().join(format!("lagrt-huge-{}.toml", std::process::id()));
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(MAX_SCENE_BYTES + 1).unwrap();
        let e = SceneFile::load(&path).unwrap_err().0;
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("bytes, more than"), "{e}");
    }

    #[test]
    fn degenerate_cameras_and_far_lights_are_errors() {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        let resolve = |text: &str| {
            SceneFile::parse(text)
                .unwrap()
                .resolve(&b, DVec3::ZERO, &[])
                .map(|_| ())
                .map_err(|e| e.0)
        };
        let e = resolve("[camera]\neye = [1, 2, 3]\ntarget = [1, 2, 3]").unwrap_err();
        assert!(e.contains("camera.eye equals camera.target"), "{e}");
        // The default target is the bounding-box centre.
        assert!(resolve("[camera]\neye = [0, 0, 0]").is_err());
        let e = resolve("[camera]\nup = [0, 0, 0]").unwrap_err();
        assert!(e.contains("camera.up is zero"), "{e}");
        let e = resolve("[camera]\neye = [0, 5, 0]\ntarget = [0, 0, 0]").unwrap_err();
        assert!(e.contains("camera.up") && e.contains("parallel"), "{e}");
        assert!(resolve("[camera]\neye = [0, 5, 0]\ntarget = [0, 0, 0]\nup = [0, 0, 1]").is_ok());
        let e = resolve("[[lights]]\nposition = [1e300, 0, 0]").unwrap_err();
        assert!(e.starts_with("lights[0]"), "{e}");
        let e = resolve("falloff = \"inverse-square\"\n[[lights]]\nposition = [1e30, 0, 0]")
            .unwrap_err();
        assert!(e.starts_with("lights[0]"), "{e}");
        let e = resolve("[ground]\nheight = 1e300").unwrap_err();
        assert!(e.starts_with("ground.height"), "{e}");
    }

    /// A scene `kd` scales the MTL colour, as a scene `ka` does; without one the MTL
    /// values stand as they are.
    #[test]
    fn a_scene_kd_keeps_the_mtl_colour() {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        let colour = Vec3::new(0.5, 0.2, 0.1);
        let mtl = MeshMaterial {
            name: "m".into(),
            ka: None,
            kd: Some(colour),
            ks: None,
            ns: None,
            illum: None,
        };
        let resolve = |text: &str| {
            SceneFile::parse(text)
                .unwrap()
                .resolve(&b, DVec3::ZERO, std::slice::from_ref(&mtl))
                .unwrap()
                .materials[0]
        };
        let m = resolve("[material]\nka = 0.2\nkd = 0.5");
        assert!((m.kd - colour * 0.5).abs().max_element() < 1e-7, "{}", m.kd);
        assert!((m.ka - colour * 0.2).abs().max_element() < 1e-7, "{}", m.ka);
        let m = resolve("");
        assert_eq!(m.kd, colour);
        let m = resolve("[materials.m]\nkd = 1.0\ncolor = [0, 1, 0]");
        assert_eq!(m.kd, Vec3::Y);
    }
}
