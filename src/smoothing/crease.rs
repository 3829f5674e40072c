//! Smooth by angle: the edges whose dihedral angle exceeds a threshold are creases.
//!
//! The paper averages the normals around a vertex across every edge, so a cylinder's caps
//! and sides blend into a dome. With a smooth angle (Blender's "smooth by angle", 3ds
//! Max's smoothing groups), an edge between two faces whose normals differ by more than
//! the angle is a crease:
//!
//! - **Normals** (phong, the Lagrange modes, `+phong` after subdivision): every vertex is
//!   split into one vertex per fan of faces joined across non-crease edges
//!   ([`split_at_creases`]), so each fan averages its own normal and the shared normal
//!   code ([`super::normals`]) needs no rule of its own. Positions are copied exactly, so
//!   the traced surface is unchanged and stays watertight. The Lagrange-curve search then
//!   stops at a crease (it is a boundary of the split mesh), so no sample of the far side
//!   shades a hit. Bow-tie vertices, several fans without any crease, split too.
//! - **Subdivision** (Catmull-Clark, Loop): creases are infinitely sharp edges, with
//!   OpenSubdiv's rules (`sdc/crease.h`): a crease edge's point is its midpoint; a vertex
//!   on one crease edge (a dart) is smooth, on two follows the B-spline crease mask
//!   `3/4 v + 1/8 (a + b)`, on three or more (a corner) stays fixed. The creases of a
//!   level are the halves of the parent's ([`Creases::children`]), so the crease stays
//!   sharp at every level and the `+phong` pass splits along it.
//!
//! The angle is measured between the unit (Newell) normals of the two faces on an edge;
//! an edge of a degenerate face (no normal) is never a crease. 0 turns it off (the
//! paper's rule); 180 marks nothing.

use std::borrow::Cow;
use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;

use super::subdivision::{child, is_sharp};

/// The smooth angle in degrees; 0 means off.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default)]
pub struct SmoothAngle(f32);

impl SmoothAngle {
    /// Off: normals average across every edge, as the paper does.
    pub const OFF: SmoothAngle = SmoothAngle(0.0);

    /// The angle of `degrees`, which must lie in 0..=180.
    pub fn degrees(degrees: f32) -> Result<SmoothAngle> {
        if (0.0..=180.0).contains(&degrees) {
            Ok(SmoothAngle(degrees))
        } else {
            Err(Error::new(format!(
                "smooth angle {degrees} is outside 0..=180 degrees (0 turns it off)"
            )))
        }
    }

    /// The angle, degrees.
    pub fn get(self) -> f32 {
        self.0
    }

    /// True when smoothing by angle is off.
    pub fn is_off(self) -> bool {
        self.0 == 0.0
    }
}

impl fmt::Display for SmoothAngle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl FromStr for SmoothAngle {
    type Err = Error;
    fn from_str(s: &str) -> Result<SmoothAngle> {
        let d: f32 = s
            .trim()
            .parse()
            .map_err(|_| Error::new(format!("smooth angle '{s}' is not a number of degrees")))?;
        SmoothAngle::degrees(d)
    }
}

/// Edges marked as creases, by their endpoints (smaller index first), sorted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Creases {
    keys: Vec<u64>,
}

fn key(a: u32, b: u32) -> u64 {
    ((a.min(b) as u64) << 32) | a.max(b) as u64
}

impl Creases {
    /// The edges of `mesh` (with edge map `edges`) between exactly two faces whose normals
    /// differ by more than `angle`; none when the angle is off.
    pub fn by_angle(mesh: &PolyMesh, edges: &EdgeMap, angle: SmoothAngle) -> Creases {
        if angle.is_off() {
            return Creases::default();
        }
        let normals: Vec<_> = (0..mesh.face_count())
            .map(|f| mesh.face_area_normal(f).normalize_or_zero())
            .collect();
        let cos = angle.get().to_radians().cos();
        let keys = (0..edges.edge_count())
            .filter(|&e| match edges.uses(e) {
                [u, w] => {
                    let (a, b) = (normals[u.face as usize], normals[w.face as usize]);
                    a != glam::Vec3::ZERO && b != glam::Vec3::ZERO && a.dot(b) < cos
                }
                _ => false,
            })
            .map(|e| key(edges.edges[e][0], edges.edges[e][1]))
            .collect();
        // Edge ids follow the sorted keys, so these are sorted too.
        Creases { keys }
    }

    /// True when there is no crease.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Number of crease edges.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// True when the edge from `a` to `b` is a crease.
    pub fn contains(&self, a: u32, b: u32) -> bool {
        self.keys.binary_search(&key(a, b)).is_ok()
    }

    /// Per edge of `edges`: sharp for subdivision, that is a boundary, a fin or a crease.
    pub fn sharp_edges(&self, edges: &EdgeMap) -> Vec<bool> {
        (0..edges.edge_count())
            .map(|e| is_sharp(edges, e) || self.contains(edges.edges[e][0], edges.edges[e][1]))
            .collect()
    }

    /// The creases after one level of a scheme that keeps vertex indices and numbers the
    /// point of edge `e` of `edges` `vertices + e`: both halves of every crease.
    pub fn children(&self, edges: &EdgeMap, vertices: usize) -> Creases {
        if self.is_empty() {
            return Creases::default();
        }
        let mut keys = Vec::with_capacity(2 * self.keys.len());
        for (e, &[a, b]) in edges.edges.iter().enumerate() {
            if self.contains(a, b) {
                let mid = (vertices + e) as u32;
                keys.extend([key(a, mid), key(mid, b)]);
            }
        }
        keys.sort_unstable();
        Creases { keys }
    }
}

/// `mesh` with every vertex split into one vertex per fan of faces joined across edges
/// that are not creases (borrowed unchanged when there is no crease). The first fan of a
/// vertex keeps its index; the others get new vertices at the same position, appended.
pub fn split_at_creases<'a>(mesh: &'a PolyMesh, creases: &Creases) -> Cow<'a, PolyMesh> {
    if creases.is_empty() {
        return Cow::Borrowed(mesh);
    }
    let edges = EdgeMap::new(mesh);
    let fan = edges.corner_fans(mesh, |e| {
        let [a, b] = edges.edges[e];
        !creases.contains(a, b)
    });
    let mut positions = mesh.positions.clone();
    // The vertex of each fan, by its root corner; the first fan met keeps the index.
    let mut vertex_of_root = vec![u32::MAX; mesh.indices.len()];
    let mut kept = vec![false; mesh.positions.len()];
    let mut indices = mesh.indices.clone();
    for (s, slot) in indices.iter_mut().enumerate() {
        let root = fan[s] as usize;
        if vertex_of_root[root] == u32::MAX {
            let v = *slot as usize;
            vertex_of_root[root] = if kept[v] {
                positions.push(positions[v]);
                (positions.len() - 1) as u32
            } else {
                kept[v] = true;
                v as u32
            };
        }
        *slot = vertex_of_root[root];
    }
    Cow::Owned(child(
        mesh,
        positions,
        mesh.face_starts.clone(),
        indices,
        mesh.face_materials.clone(),
    ))
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::mesh::primitives;
    use crate::method::Method;
    use crate::smoothing::{prepare_with, FieldVisitor, Prepared, ShadingField, SurfacePoint};

    const SAMPLES: [Vec3; 4] = [
        Vec3::new(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0),
        Vec3::new(0.8, 0.1, 0.1),
        Vec3::new(0.1, 0.8, 0.1),
        Vec3::new(0.1, 0.1, 0.8),
    ];

    /// (face normal, shading normal) at a few barycentrics of every traced triangle.
    fn normals(p: &Prepared) -> Vec<(Vec3, Vec3)> {
        struct At<'a>(&'a Prepared);
        impl FieldVisitor for At<'_> {
            type Output = Vec<(Vec3, Vec3)>;
            fn visit<F: ShadingField>(self, field: &F) -> Self::Output {
                let mesh = &self.0.mesh;
                let mut out = Vec::new();
                for tri in 0..mesh.tris.len() as u32 {
                    let [a, b, c] = mesh.corners(tri);
                    for w in SAMPLES {
                        let hit = SurfacePoint {
                            tri,
                            b: w,
                            p: w.x * a + w.y * b + w.z * c,
                        };
                        out.push((mesh.face_normal(tri), field.shading_normal(mesh, &hit)));
                    }
                }
                out
            }
        }
        p.field.visit(At(p))
    }

    #[test]
    fn cylinder_at_30_degrees_has_flat_caps_and_smooth_sides() {
        let cylinder = primitives::cylinder(16);
        let at30 = SmoothAngle::degrees(30.0).unwrap();
        for method in ["phong", "lagrange-curve:16", "lagrange-quadratic"] {
            let m: Method = method.parse().unwrap();
            let p = prepare_with(&cylinder, m, at30).unwrap();
            let (mut caps, mut bent) = (0, 0);
            for (nf, ns) in normals(&p) {
                if nf.y.abs() > 0.99 {
                    // A cap: exactly its face normal.
                    caps += 1;
                    assert!((ns - nf).length() < 1e-5, "{method}: cap {ns} vs {nf}");
                } else {
                    // A side: horizontal (no cap in its average), and interpolated.
                    assert!(ns.y.abs() < 1e-4, "{method}: side {ns}");
                    if ns.angle_between(nf).to_degrees() > 3.0 {
                        bent += 1;
                    }
                }
            }
            assert!(
                caps > 0 && bent > 0,
                "{method}: {caps} cap, {bent} bent samples"
            );
            // Off (the paper's rule): the caps bend towards the sides.
            let off = prepare_with(&cylinder, m, SmoothAngle::OFF).unwrap();
            assert!(normals(&off)
                .iter()
                .any(|(nf, ns)| nf.y.abs() > 0.99 && ns.angle_between(*nf) > 0.1));
        }
    }

    #[test]
    fn creases_stay_sharp_through_subdivision() {
        let cylinder = primitives::cylinder(8);
        let at30 = SmoothAngle::degrees(30.0).unwrap();
        for method in ["catmull-clark:2", "loop:2", "catmull-clark:2+phong"] {
            let m: Method = method.parse().unwrap();
            let p = prepare_with(&cylinder, m, at30).unwrap();
            // The caps' rims are creases: everything from the top cap stays at y = 1,
            // and the top of the cylinder is as wide as the input's (8-gon inradius).
            let top: Vec<Vec3> = p
                .mesh
                .positions
                .iter()
                .copied()
                .filter(|q| q.y > 0.999)
                .collect();
            assert!(top.iter().all(|q| (q.y - 1.0).abs() < 1e-5), "{method}");
            let widest = top.iter().map(|q| q.x.hypot(q.z)).fold(0.0, f32::max);
            assert!(widest > 0.92, "{method}: {widest}");
            let off = prepare_with(&cylinder, m, SmoothAngle::OFF).unwrap();
            assert!(
                off.mesh.positions.iter().all(|q| q.y < 0.99),
                "{method} off"
            );
        }
        let p = prepare_with(&cylinder, "catmull-clark:2+phong".parse().unwrap(), at30).unwrap();
        for (nf, ns) in normals(&p) {
            if (nf - Vec3::Y).length() < 1e-3 {
                assert!((ns - Vec3::Y).length() < 1e-4, "{ns}");
            }
        }
    }

    #[test]
    fn angles_parse_and_check_their_range() {
        assert_eq!("30".parse::<SmoothAngle>().unwrap().get(), 30.0);
        assert!("0".parse::<SmoothAngle>().unwrap().is_off());
        assert_eq!(SmoothAngle::degrees(22.5).unwrap().to_string(), "22.5");
        for bad in ["-1", "181", "NaN", "inf", "x"] {
            let e = bad.parse::<SmoothAngle>().unwrap_err().0;
            assert!(e.contains("smooth angle"), "{bad}: {e}");
        }
    }

    #[test]
    fn cube_edges_are_creases_below_90_degrees() {
        let cube = primitives::cube();
        let edges = EdgeMap::new(&cube);
        let at = |d| Creases::by_angle(&cube, &edges, SmoothAngle::degrees(d).unwrap());
        assert_eq!(at(30.0).len(), 12);
        assert!(at(90.0).is_empty());
        assert!(at(0.0).is_empty());
        // Every corner splits into its three faces' vertices.
        let split = split_at_creases(&cube, &at(30.0));
        assert_eq!(split.positions.len(), 24);
        assert_eq!(split.indices.len(), cube.indices.len());
        for (s, &v) in split.indices.iter().enumerate() {
            assert_eq!(
                split.positions[v as usize],
                cube.positions[cube.indices[s] as usize]
            );
        }
    }
}
