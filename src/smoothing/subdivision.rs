//! What the three subdivision schemes share: running a scheme for several levels, the
//! rule each vertex follows at sharp features, and the bookkeeping that makes a child mesh
//! out of its parent.
//!
//! The schemes themselves live in [`super::simple`], [`super::catmull_clark`] and
//! [`super::loop_subdivision`], one file each.

use glam::Vec3;

use super::crease::Creases;
use super::loop_subdivision::LoopWeights;
use super::{catmull_clark, loop_subdivision, simple};
use crate::error::Result;
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;
use crate::method::Scheme;

/// The most face corners a subdivided mesh may hold: far beyond what renders in useful
/// time, and below the u32 index range, so a too-deep request fails with a message instead
/// of exhausting memory.
pub const MAX_CORNERS: u64 = 1 << 28;

/// Subdivide `mesh` `levels` times with `scheme`. Fails before any work when the result
/// would exceed [`MAX_CORNERS`].
pub fn subdivide(mesh: &PolyMesh, scheme: Scheme, levels: u32) -> Result<PolyMesh> {
    Ok(subdivide_creased(mesh, scheme, levels, Creases::default())?.0)
}

/// [`subdivide`] with `creases` kept infinitely sharp at every level; also returns the
/// creases of the result (for a shading pass that splits its normals along them).
pub fn subdivide_creased(
    mesh: &PolyMesh,
    scheme: Scheme,
    levels: u32,
    creases: Creases,
) -> Result<(PolyMesh, Creases)> {
    let corners = predicted_corners(mesh, scheme, levels);
    if corners > MAX_CORNERS {
        return Err(crate::err!(
            "{}: {scheme}:{levels} would make about {corners} face corners (at most \
             {MAX_CORNERS}); use fewer levels",
            mesh.name
        ));
    }
    let mut out = (mesh.clone(), creases);
    for _ in 0..levels {
        let (m, c) = &out;
        out = match scheme {
            Scheme::Simple => simple::subdivide_creased(m, c),
            Scheme::CatmullClark => catmull_clark::subdivide_creased(m, c),
            Scheme::Loop => loop_subdivision::subdivide_creased(m, c, LoopWeights::Loop),
            Scheme::LoopWarren => loop_subdivision::subdivide_creased(m, c, LoopWeights::Warren),
        };
    }
    Ok(out)
}

/// Face corners after `levels` rounds: every scheme's first round makes 4 corners per
/// input corner or fewer (Loop: 12 per fan triangle), and every later round multiplies by 4.
fn predicted_corners(mesh: &PolyMesh, scheme: Scheme, levels: u32) -> u64 {
    if levels == 0 {
        return mesh.indices.len() as u64;
    }
    let first = match scheme {
        Scheme::Loop | Scheme::LoopWarren => 12 * mesh.triangle_count() as u64,
        Scheme::Simple | Scheme::CatmullClark => 4 * mesh.indices.len() as u64,
    };
    first.saturating_mul(4u64.saturating_pow(levels - 1))
}

/// How a vertex moves, by what surrounds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VertexRule {
    /// Inside a smooth fan: the scheme's interior mask.
    Smooth,
    /// On a boundary or crease curve with these two neighbours along it: the cubic B-spline
    /// curve mask `3/4 v + 1/8 (a + b)`.
    Crease([u32; 2]),
    /// Stays where it is: corners, meeting points of three or more sharp edges, vertices of
    /// several fans (bow-ties, fins) and isolated vertices.
    Fixed,
}

/// True when edge `e` is sharp: a boundary (one face) or a non-manifold fin (three or more),
/// where no pair of faces defines a smooth surface across it.
#[inline]
pub fn is_sharp(edges: &EdgeMap, e: usize) -> bool {
    edges.uses(e).len() != 2
}

/// The rule of every vertex of `mesh`, `sharp` telling for each edge whether it is sharp
/// (see [`Creases::sharp_edges`]). With `fix_corners`, a crease vertex that belongs to a
/// single face stays fixed (Catmull-Clark's corner rule, which keeps a quad patch's corners).
pub fn vertex_rules(
    mesh: &PolyMesh,
    edges: &EdgeMap,
    sharp_edges: &[bool],
    fix_corners: bool,
) -> Vec<VertexRule> {
    let n = mesh.positions.len();
    let mut sharp = vec![0u32; n];
    let mut along = vec![[u32::MAX; 2]; n];
    for (e, &[a, b]) in edges.edges.iter().enumerate() {
        if !sharp_edges[e] {
            continue;
        }
        for (v, other) in [(a, b), (b, a)] {
            let k = sharp[v as usize] as usize;
            if k < 2 {
                along[v as usize][k] = other;
            }
            sharp[v as usize] += 1;
        }
    }
    let mut faces = vec![0u32; n];
    for &v in &mesh.indices {
        faces[v as usize] += 1;
    }
    let fans = edges.vertex_fans(mesh);
    (0..n)
        .map(|v| match (fans[v], sharp[v]) {
            (1, 0 | 1) => VertexRule::Smooth,
            (1, 2) if !(fix_corners && faces[v] == 1) => VertexRule::Crease(along[v]),
            _ => VertexRule::Fixed,
        })
        .collect()
}

/// The crease mask of the cubic B-spline curve.
#[inline]
pub fn crease_point(positions: &[Vec3], v: usize, [a, b]: [u32; 2]) -> Vec3 {
    0.75 * positions[v] + 0.125 * (positions[a as usize] + positions[b as usize])
}

/// A child mesh: new geometry, everything else from the parent. `analytic` is kept because
/// the child approximates the same surface.
pub fn child(
    parent: &PolyMesh,
    positions: Vec<Vec3>,
    face_starts: Vec<u32>,
    indices: Vec<u32>,
    face_materials: Vec<u32>,
) -> PolyMesh {
    PolyMesh {
        name: parent.name.clone(),
        positions,
        origin: parent.origin,
        face_starts,
        indices,
        face_materials,
        materials: parent.materials.clone(),
        analytic: parent.analytic,
        warnings: parent.warnings.clone(),
    }
}

/// The material of each child face: the parent face's, repeated once per child; empty when
/// the parent uses material 0 everywhere.
pub fn child_materials(parent: &PolyMesh, children_of: impl Fn(usize) -> usize) -> Vec<u32> {
    if parent.face_materials.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::new();
    for f in 0..parent.face_count() {
        out.extend(std::iter::repeat_n(parent.face_material(f), children_of(f)));
    }
    out
}
