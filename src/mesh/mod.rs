//! Meshes as the smoothing methods see them: polygons kept, positions in f32 about a
//! recentred origin, materials from MTL, and (for built-in primitives) the analytic surface
//! they approximate.
//!
//! Knows nothing of rays or terminals.

pub mod analytic;
pub mod obj;
pub mod primitives;
pub mod topology;
pub mod validate;

use glam::{DVec3, Vec3};

use crate::error::{Error, Result};
use crate::geometry::{newell_normal, Aabb, Bounds};
pub use analytic::Analytic;

/// A material as a mesh file states it (MTL), before the scene resolves it.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshMaterial {
    pub name: String,
    /// Ambient reflectance (MTL `Ka`).
    pub ka: Option<Vec3>,
    /// Diffuse reflectance (MTL `Kd`).
    pub kd: Option<Vec3>,
    /// Specular reflectance (MTL `Ks`).
    pub ks: Option<Vec3>,
    /// Phong exponent (MTL `Ns`).
    pub ns: Option<f32>,
    /// MTL illumination model: 0 colour only, 1 ambient + diffuse, 2 + highlight,
    /// 3 + ray-traced reflection.
    pub illum: Option<u8>,
}

/// A polygon mesh: the input of every smoothing method.
///
/// Faces are stored compressed (`face_starts` indexes `indices`), so quads and n-gons cost
/// no padding. Positions are f32 relative to `origin` (f64), chosen as the centre of the
/// bounding box: a mesh a million units from the world origin keeps full f32 precision.
#[derive(Debug, Clone, Default)]
pub struct PolyMesh {
    /// Display name (file stem or `builtin:...`).
    pub name: String,
    /// Vertex positions relative to `origin`.
    pub positions: Vec<Vec3>,
    /// World position of the local origin.
    pub origin: DVec3,
    /// `face_starts[f]..face_starts[f + 1]` is face `f`'s range in `indices`.
    pub face_starts: Vec<u32>,
    /// Vertex indices of all faces, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
    /// Material index per face (into `materials`); empty means material 0 everywhere.
    pub face_materials: Vec<u32>,
    /// Materials from the mesh file (may be empty: the scene's default applies).
    pub materials: Vec<MeshMaterial>,
    /// The analytic surface this mesh approximates, in local coordinates, if known.
    pub analytic: Option<Analytic>,
    /// Problems found while loading that did not stop it (a missing MTL file).
    pub warnings: Vec<String>,
}

impl PolyMesh {
    /// A mesh from positions and faces (lists of vertex indices), origin at zero.
    pub fn from_faces(name: impl Into<String>, positions: Vec<Vec3>, faces: &[Vec<u32>]) -> Self {
        let mut face_starts = Vec::with_capacity(faces.len() + 1);
        let mut indices = Vec::new();
        face_starts.push(0);
        for f in faces {
            indices.extend_from_slice(f);
            face_starts.push(indices.len() as u32);
        }
        PolyMesh {
            name: name.into(),
            positions,
            face_starts,
            indices,
            ..Default::default()
        }
    }

    /// Number of polygons.
    pub fn face_count(&self) -> usize {
        self.face_starts.len().saturating_sub(1)
    }

    /// The vertex indices of face `f`.
    #[inline]
    pub fn face(&self, f: usize) -> &[u32] {
        &self.indices[self.face_starts[f] as usize..self.face_starts[f + 1] as usize]
    }

    /// All faces in order.
    pub fn faces(&self) -> impl ExactSizeIterator<Item = &[u32]> + '_ {
        (0..self.face_count()).map(move |f| self.face(f))
    }

    /// The material index of face `f`.
    pub fn face_material(&self, f: usize) -> u32 {
        self.face_materials.get(f).copied().unwrap_or(0)
    }

    /// Number of triangles a fan triangulation gives (sum of `n - 2`).
    pub fn triangle_count(&self) -> usize {
        self.faces().map(|f| f.len().saturating_sub(2)).sum()
    }

    /// Newell normal of face `f` (twice its vector area; not normalised).
    pub fn face_area_normal(&self, f: usize) -> Vec3 {
        newell_normal(self.face(f).iter().map(|&i| self.positions[i as usize]))
    }

    /// Bounding box of the local positions.
    pub fn bounds(&self) -> Aabb {
        Aabb::from_points(&self.positions)
    }

    /// The bounds a view is fitted to: the box and the bounding sphere about its centre.
    pub fn view_bounds(&self) -> Bounds {
        Bounds::of_points(&self.positions)
    }

    /// Move the local origin to the bounding-box centre, so f32 positions are small.
    /// Positions given in f64 world coordinates are converted here, once.
    pub fn from_world_positions(
        name: impl Into<String>,
        world: &[DVec3],
        face_starts: Vec<u32>,
        indices: Vec<u32>,
    ) -> Self {
        let (lo, hi) = world.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), &p| (lo.min(p), hi.max(p)),
        );
        let origin = if world.is_empty() {
            DVec3::ZERO
        } else {
            (lo + hi) * 0.5
        };
        PolyMesh {
            name: name.into(),
            positions: world.iter().map(|&p| (p - origin).as_vec3()).collect(),
            origin,
            face_starts,
            indices,
            ..Default::default()
        }
    }

    /// Check the invariants every consumer relies on: indices in range, faces of at least
    /// three vertices, finite positions, at least one face.
    pub fn check(&self) -> Result<()> {
        if self.face_count() == 0 {
            return Err(Error::new(format!("{}: the mesh has no faces", self.name)));
        }
        if let Some(i) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::new(format!(
                "{}: vertex {} has a non-finite coordinate",
                self.name,
                i + 1
            )));
        }
        let n = self.positions.len() as u32;
        for (f, face) in self.faces().enumerate() {
            if face.len() < 3 {
                return Err(Error::new(format!(
                    "{}: face {} has {} vertices (at least 3 needed)",
                    self.name,
                    f + 1,
                    face.len()
                )));
            }
            if let Some(&i) = face.iter().find(|&&i| i >= n) {
                return Err(Error::new(format!(
                    "{}: face {} uses vertex {} but there are {} vertices",
                    self.name,
                    f + 1,
                    i + 1,
                    n
                )));
            }
        }
        Ok(())
    }
}

/// Load a mesh by name: `builtin:NAME[:PARAMS]` or a path to an OBJ file.
pub fn load(source: &str) -> Result<PolyMesh> {
    load_with_progress(source, &mut |_, _| {})
}

/// [`load`], calling `progress(bytes_read, file_bytes)` while an OBJ file is read.
pub fn load_with_progress(source: &str, progress: &mut dyn FnMut(u64, u64)) -> Result<PolyMesh> {
    let mesh = if let Some(spec) = source.strip_prefix("builtin:") {
        primitives::build(spec)?
    } else {
        obj::load_with_progress(std::path::Path::new(source), progress)?
    };
    mesh.check()?;
    Ok(mesh)
}
