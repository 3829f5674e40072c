//! The validation report of `lagrt info`: what a mesh holds and what is wrong with it.

use std::collections::BTreeMap;
use std::fmt;

use glam::{DVec3, Vec3};

use super::topology::EdgeMap;
use super::PolyMesh;
use crate::geometry::unit_or_none;

/// Counts of everything that affects how a mesh traces and smooths.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    pub name: String,
    pub vertices: usize,
    pub faces: usize,
    /// Number of faces per vertex count (3: triangles, 4: quads, ...).
    pub faces_by_arity: BTreeMap<usize, usize>,
    /// Triangles after fan triangulation.
    pub triangles: usize,
    pub edges: usize,
    /// Faces that repeat a vertex or have no area; kept out of tracing.
    pub degenerate_faces: usize,
    pub boundary_edges: usize,
    /// Edges shared by more than two faces.
    pub non_manifold_edges: usize,
    /// Vertices whose faces do not form a single fan (bow-ties, fins).
    pub non_manifold_vertices: usize,
    /// Interior edges whose two faces traverse them in the same direction.
    pub inconsistent_winding_edges: usize,
    pub isolated_vertices: usize,
    /// Bounding box in world coordinates.
    pub bounds_min: DVec3,
    pub bounds_max: DVec3,
}

impl Report {
    /// True when anything would make a smoothing method or the tracer work around it.
    pub fn has_warnings(&self) -> bool {
        self.degenerate_faces
            + self.non_manifold_edges
            + self.non_manifold_vertices
            + self.inconsistent_winding_edges
            + self.isolated_vertices
            > 0
    }
}

/// True when face `f` repeats a vertex index or has no area: such faces are not traced.
pub fn is_degenerate(mesh: &PolyMesh, f: usize) -> bool {
    traced_area_normal(mesh, f).is_none()
}

/// The Newell area normal of face `f` (twice its vector area, not normalised), or `None`
/// when the face is degenerate (see [`is_degenerate`]). One pass for callers that need
/// both, so preparing a mesh computes each face's normal once.
pub fn traced_area_normal(mesh: &PolyMesh, f: usize) -> Option<Vec3> {
    let face = mesh.face(f);
    if let [a, b, c] = *face {
        // The loop below written out for a triangle, with the same operations in the
        // same order (so the same bits): most faces are triangles.
        if a == b || b == c || a == c {
            return None;
        }
        let [p0, p1, p2] = [a, b, c].map(|i| mesh.positions[i as usize]);
        let scale = (p1 - p0).length_squared() + (p2 - p1).length_squared();
        let scale = scale + (p0 - p2).length_squared();
        let area_normal = Vec3::ZERO + Vec3::cross(p1 - p0, p2 - p0);
        return unit_or_none(area_normal, scale).map(|_| area_normal);
    }
    for (i, a) in face.iter().enumerate() {
        if face[i + 1..].contains(a) {
            return None;
        }
    }
    let scale: f32 = (0..face.len())
        .map(|k| {
            let a = mesh.positions[face[k] as usize];
            let b = mesh.positions[face[(k + 1) % face.len()] as usize];
            (b - a).length_squared()
        })
        .sum();
    let area_normal = mesh.face_area_normal(f);
    unit_or_none(area_normal, scale).map(|_| area_normal)
}

/// Validate `mesh`: topology, degeneracies and bounds.
pub fn report(mesh: &PolyMesh) -> Report {
    let edges = EdgeMap::new(mesh);
    let mut r = Report {
        name: mesh.name.clone(),
        vertices: mesh.positions.len(),
        faces: mesh.face_count(),
        triangles: mesh.triangle_count(),
        edges: edges.edge_count(),
        ..Default::default()
    };
    for f in 0..mesh.face_count() {
        *r.faces_by_arity.entry(mesh.face(f).len()).or_default() += 1;
        if is_degenerate(mesh, f) {
            r.degenerate_faces += 1;
        }
    }
    for e in 0..edges.edge_count() {
        let uses = edges.uses(e);
        match uses.len() {
            1 => r.boundary_edges += 1,
            2 => {
                let (a, b) = (uses[0], uses[1]);
                if a.reversed == b.reversed {
                    r.inconsistent_winding_edges += 1;
                }
            }
            _ => r.non_manifold_edges += 1,
        }
    }
    // A vertex whose corners form more than one fan has a link that is not a single disc.
    let fans = edges.vertex_fans(mesh);
    r.non_manifold_vertices = fans.iter().filter(|&&n| n > 1).count();
    r.isolated_vertices = fans.iter().filter(|&&n| n == 0).count();
    let b = mesh.bounds();
    r.bounds_min = mesh.origin + b.min.as_dvec3();
    r.bounds_max = mesh.origin + b.max.as_dvec3();
    r
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let arity: Vec<String> = self
            .faces_by_arity
            .iter()
            .map(|(n, c)| match n {
                3 => format!("{c} triangles"),
                4 => format!("{c} quads"),
                n => format!("{c} {n}-gons"),
            })
            .collect();
        writeln!(f, "mesh                  {}", self.name)?;
        writeln!(f, "vertices              {}", self.vertices)?;
        writeln!(
            f,
            "faces                 {} ({})",
            self.faces,
            arity.join(", ")
        )?;
        writeln!(f, "triangles             {}", self.triangles)?;
        writeln!(f, "edges                 {}", self.edges)?;
        writeln!(f, "degenerate faces      {}", self.degenerate_faces)?;
        writeln!(f, "boundary edges        {}", self.boundary_edges)?;
        writeln!(f, "non-manifold edges    {}", self.non_manifold_edges)?;
        writeln!(f, "non-manifold vertices {}", self.non_manifold_vertices)?;
        writeln!(
            f,
            "inconsistent winding  {} edges",
            self.inconsistent_winding_edges
        )?;
        writeln!(f, "isolated vertices     {}", self.isolated_vertices)?;
        let (a, b) = (self.bounds_min, self.bounds_max);
        write!(
            f,
            "bounding box          [{:.6}, {:.6}, {:.6}] .. [{:.6}, {:.6}, {:.6}]",
            a.x, a.y, a.z, b.x, b.y, b.z
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_case_gives_the_polygon_loops_bits_and_verdicts() {
        // Ordinary, sliver, collinear, coincident, tiny, huge and far-off triangles.
        let mut tris = vec![
            [Vec3::ZERO, Vec3::X, Vec3::Y],
            [Vec3::ZERO, Vec3::X, Vec3::new(2.0, 1e-7, 0.0)],
            [Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.0, 0.0)],
            [Vec3::ONE, Vec3::ONE, Vec3::Z],
            [Vec3::ZERO, Vec3::splat(1e-30), Vec3::new(1e-30, 0.0, 0.0)],
            [Vec3::ZERO, Vec3::splat(1e19), Vec3::new(-1e19, 3e18, 0.0)],
            [
                Vec3::splat(1e6),
                Vec3::new(1e6 + 1.0, 1e6, 1e6),
                Vec3::new(1e6, 1e6 + 1.0, 1e6),
            ],
        ];
        let mut seed = 0x9e37_79b9u32;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f32 / u32::MAX as f32 - 0.5
        };
        for _ in 0..2000 {
            let p = Vec3::new(next(), next(), next());
            let thin = Vec3::new(next(), next(), next()) * 10f32.powi((next() * 20.0) as i32);
            tris.push([p, p + Vec3::new(next(), next(), next()), p + thin]);
        }
        for t in tris {
            let mesh = PolyMesh::from_faces("t", t.to_vec(), &[vec![0, 1, 2]]);
            let loop_scale: f32 = (0..3)
                .map(|k| (t[(k + 1) % 3] - t[k]).length_squared())
                .sum();
            let newell = mesh.face_area_normal(0);
            let want = unit_or_none(newell, loop_scale).map(|_| newell);
            let got = traced_area_normal(&mesh, 0);
            assert_eq!(
                got.map(|n| n.to_array().map(f32::to_bits)),
                want.map(|n| n.to_array().map(f32::to_bits)),
                "{t:?}"
            );
        }
    }
}
