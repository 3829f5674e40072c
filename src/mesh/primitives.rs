//! Built-in primitives, addressed as `builtin:NAME[:PARAMS]`.
//!
//! All are centred at the origin, about unit size, wound counter-clockwise seen from
//! outside, and carry the analytic surface they approximate where there is one.

use std::collections::HashMap;
use std::f32::consts::{PI, TAU};

use glam::{DVec3, Vec3};

use super::{Analytic, PolyMesh};
use crate::error::{Error, Result};

/// Tube radius of `builtin:torus` (ring radius 1).
pub const TORUS_MINOR: f32 = 0.4;
/// Semi-axes of `builtin:ellipsoid`: three different curvatures.
pub const ELLIPSOID_RADII: Vec3 = Vec3::new(1.0, 0.5, 0.75);

/// One line per primitive: its address form and what it makes.
pub const CATALOGUE: &[(&str, &str)] = &[
    ("icosphere:L", "unit sphere, 20 * 4^L triangles"),
    (
        "uv-sphere:SxR",
        "unit sphere, S segments x R bands: quads, triangle fans at the poles",
    ),
    (
        "ellipsoid:SxR",
        "ellipsoid with semi-axes 1, 0.5, 0.75, tessellated like uv-sphere",
    ),
    ("torus:SxR", "torus (ring 1, tube 0.4), S x R quads"),
    ("cube", "the +-1 cube, 6 quads"),
    (
        "cylinder:S",
        "capped cylinder: S side quads, two S-gon caps",
    ),
    ("cone:S", "cone: S side triangles, one S-gon base"),
    ("plane[:N]", "the +-1 square in xz facing +y, N x N quads"),
];

/// Build the primitive named by `spec` (the part after `builtin:`).
pub fn build(spec: &str) -> Result<PolyMesh> {
    let (name, params) = spec.split_once(':').unwrap_or((spec, ""));
    let bad = |what: &str| {
        Error::new(format!(
            "builtin:{spec}: {what} (expected one of: {})",
            CATALOGUE.iter().map(|c| c.0).collect::<Vec<_>>().join(", ")
        ))
    };
    let one = |default: Option<u32>, lo: u32, hi: u32| -> Result<u32> {
        let v = match (params, default) {
            ("", Some(d)) => d,
            ("", None) => return Err(bad("missing parameter")),
            (p, _) => p
                .parse()
                .map_err(|_| bad(&format!("'{p}' is not a whole number")))?,
        };
        if !(lo..=hi).contains(&v) {
            return Err(bad(&format!("parameter {v} is outside {lo}..={hi}")));
        }
        Ok(v)
    };
    let two = |lo: u32, hi: u32| -> Result<(u32, u32)> {
        let (a, b) = params
            .split_once('x')
            .ok_or_else(|| bad("parameters must be SxR, for example 16x12"))?;
        let parse = |s: &str| -> Result<u32> {
            let v: u32 = s
                .parse()
                .map_err(|_| bad(&format!("'{s}' is not a whole number")))?;
            if (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(bad(&format!("parameter {v} is outside {lo}..={hi}")))
            }
        };
        Ok((parse(a)?, parse(b)?))
    };
    let mut mesh = match name {
        "icosphere" => icosphere(one(None, 0, 9)?),
        "uv-sphere" => {
            let (s, r) = two(3, 4096)?;
            if r < 2 {
                return Err(bad("a uv-sphere needs at least 2 bands"));
            }
            uv_sphere(s, r, Vec3::ONE)
        }
        "ellipsoid" => {
            let (s, r) = two(3, 4096)?;
            if r < 2 {
                return Err(bad("an ellipsoid needs at least 2 bands"));
            }
            uv_sphere(s, r, ELLIPSOID_RADII)
        }
        "torus" => {
            let (s, r) = two(3, 4096)?;
            torus(s, r)
        }
        "cube" if params.is_empty() => cube(),
        "cylinder" => cylinder(one(None, 3, 65536)?),
        "cone" => cone(one(None, 3, 65536)?),
        "plane" => plane(one(Some(1), 1, 4096)?),
        _ => return Err(bad("unknown primitive")),
    };
    mesh.name = format!("builtin:{spec}");
    Ok(mesh)
}

/// An icosahedron subdivided `level` times, vertices pushed onto the unit sphere.
pub fn icosphere(level: u32) -> PolyMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut pos: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<Vec3>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                pos.push(((pos[a as usize] + pos[b as usize]) * 0.5).normalize());
                pos.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    let faces: Vec<Vec<u32>> = tris.iter().map(|t| t.to_vec()).collect();
    let mut m = PolyMesh::from_faces("icosphere", pos, &faces);
    m.analytic = Some(Analytic::Sphere {
        centre: DVec3::ZERO,
        radius: 1.0,
    });
    m
}

/// A latitude-longitude sphere scaled by `radii`: `s` segments, `r` bands, quads between
/// rings and triangle fans at the poles (`s * r` faces).
pub fn uv_sphere(s: u32, r: u32, radii: Vec3) -> PolyMesh {
    let mut pos = vec![Vec3::Y * radii];
    for band in 1..r {
        let theta = PI * band as f32 / r as f32;
        for seg in 0..s {
            let phi = TAU * seg as f32 / s as f32;
            let p = Vec3::new(
                theta.sin() * phi.cos(),
                theta.cos(),
                -theta.sin() * phi.sin(),
            );
            pos.push(p * radii);
        }
    }
    pos.push(-Vec3::Y * radii);
    let south = pos.len() as u32 - 1;
    let ring = |band: u32, seg: u32| 1 + (band - 1) * s + seg % s;
    let mut faces = Vec::with_capacity((s * r) as usize);
    for seg in 0..s {
        faces.push(vec![0, ring(1, seg), ring(1, seg + 1)]);
    }
    for band in 1..r - 1 {
        for seg in 0..s {
            faces.push(vec![
                ring(band, seg),
                ring(band + 1, seg),
                ring(band + 1, seg + 1),
                ring(band, seg + 1),
            ]);
        }
    }
    for seg in 0..s {
        faces.push(vec![ring(r - 1, seg), south, ring(r - 1, seg + 1)]);
    }
    let mut m = PolyMesh::from_faces("uv-sphere", pos, &faces);
    m.analytic = Some(if radii == Vec3::ONE {
        Analytic::Sphere {
            centre: DVec3::ZERO,
            radius: 1.0,
        }
    } else {
        Analytic::Ellipsoid {
            centre: DVec3::ZERO,
            radii: radii.as_dvec3(),
        }
    });
    m
}

/// A torus about the y axis, ring radius 1, tube radius [`TORUS_MINOR`]: `s` segments
/// around the ring, `r` around the tube, all quads.
pub fn torus(s: u32, r: u32) -> PolyMesh {
    let mut pos = Vec::with_capacity((s * r) as usize);
    for i in 0..s {
        let phi = TAU * i as f32 / s as f32;
        let radial = Vec3::new(phi.cos(), 0.0, -phi.sin());
        for j in 0..r {
            let theta = TAU * j as f32 / r as f32;
            pos.push(
                radial * (1.0 + TORUS_MINOR * theta.cos()) + Vec3::Y * TORUS_MINOR * theta.sin(),
            );
        }
    }
    let id = |i: u32, j: u32| (i % s) * r + j % r;
    let mut faces = Vec::with_capacity((s * r) as usize);
    for i in 0..s {
        for j in 0..r {
            faces.push(vec![id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    let mut m = PolyMesh::from_faces("torus", pos, &faces);
    m.analytic = Some(Analytic::Torus {
        centre: DVec3::ZERO,
        major: 1.0,
        minor: TORUS_MINOR as f64,
    });
    m
}

/// The cube with corners at +-1.
pub fn cube() -> PolyMesh {
    let pos = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 != 0 { 1.0 } else { -1.0 },
                if i & 2 != 0 { 1.0 } else { -1.0 },
                if i & 4 != 0 { 1.0 } else { -1.0 },
            )
        })
        .collect();
    let faces = [
        vec![0, 4, 6, 2], // -x
        vec![1, 3, 7, 5], // +x
        vec![0, 1, 5, 4], // -y
        vec![2, 6, 7, 3], // +y
        vec![0, 2, 3, 1], // -z
        vec![4, 5, 7, 6], // +z
    ];
    PolyMesh::from_faces("cube", pos, &faces)
}

fn circle(s: u32, y: f32) -> impl Iterator<Item = Vec3> {
    (0..s).map(move |i| {
        let phi = TAU * i as f32 / s as f32;
        Vec3::new(phi.cos(), y, -phi.sin())
    })
}

/// A capped cylinder of radius 1 and height 2: `s` side quads and two `s`-gon caps.
pub fn cylinder(s: u32) -> PolyMesh {
    let pos: Vec<Vec3> = circle(s, -1.0).chain(circle(s, 1.0)).collect();
    let mut faces: Vec<Vec<u32>> = (0..s)
        .map(|i| vec![i, (i + 1) % s, s + (i + 1) % s, s + i])
        .collect();
    faces.push((0..s).rev().collect());
    faces.push((s..2 * s).collect());
    PolyMesh::from_faces("cylinder", pos, &faces)
}

/// A cone of base radius 1 and height 2: `s` side triangles and an `s`-gon base.
pub fn cone(s: u32) -> PolyMesh {
    let mut pos: Vec<Vec3> = circle(s, -1.0).collect();
    pos.push(Vec3::Y);
    let mut faces: Vec<Vec<u32>> = (0..s).map(|i| vec![i, (i + 1) % s, s]).collect();
    faces.push((0..s).rev().collect());
    PolyMesh::from_faces("cone", pos, &faces)
}

/// The square [-1, 1]^2 in the xz plane facing +y, as an `n x n` grid of quads.
pub fn plane(n: u32) -> PolyMesh {
    let mut pos = Vec::with_capacity(((n + 1) * (n + 1)) as usize);
    for j in 0..=n {
        for i in 0..=n {
            let x = -1.0 + 2.0 * i as f32 / n as f32;
            let z = 1.0 - 2.0 * j as f32 / n as f32;
            pos.push(Vec3::new(x, 0.0, z));
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    let mut faces = Vec::with_capacity((n * n) as usize);
    for j in 0..n {
        for i in 0..n {
            faces.push(vec![id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    PolyMesh::from_faces("plane", pos, &faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_counts_follow_the_parameters() {
        let uv = build("uv-sphere:16x12").unwrap();
        assert_eq!(uv.face_count(), 192);
        assert_eq!(uv.faces().filter(|f| f.len() == 4).count(), 160);
        assert_eq!(uv.faces().filter(|f| f.len() == 3).count(), 32);
        assert_eq!(build("icosphere:3").unwrap().face_count(), 1280);
        assert_eq!(build("torus:24x12").unwrap().face_count(), 288);
        assert_eq!(build("cylinder:8").unwrap().face_count(), 10);
        assert_eq!(build("cone:8").unwrap().face_count(), 9);
        assert_eq!(build("plane:3").unwrap().face_count(), 9);
    }

    #[test]
    fn faces_wind_outward() {
        for spec in [
            "icosphere:1",
            "uv-sphere:8x6",
            "torus:8x6",
            "cube",
            "cylinder:6",
            "cone:6",
        ] {
            let m = build(spec).unwrap();
            let c = m.bounds().centre();
            for f in 0..m.face_count() {
                let n = m.face_area_normal(f);
                let centroid = m
                    .face(f)
                    .iter()
                    .map(|&i| m.positions[i as usize])
                    .sum::<Vec3>()
                    / m.face(f).len() as f32;
                // For the torus, outward is away from the tube's centre line.
                let inner = if spec.starts_with("torus") {
                    Vec3::new(centroid.x, 0.0, centroid.z).normalize()
                } else {
                    c
                };
                assert!(
                    n.dot(centroid - inner) > 0.0,
                    "{spec} face {f} winds inward"
                );
            }
        }
    }

    #[test]
    fn bad_specs_are_clear_errors() {
        let e = build("icosphere:x").unwrap_err().0;
        assert!(e.contains("'x' is not a whole number"), "{e}");
        assert!(build("teapot").unwrap_err().0.contains("unknown primitive"));
        assert!(build("uv-sphere:16").unwrap_err().0.contains("SxR"));
        assert!(build("icosphere:40").unwrap_err().0.contains("outside"));
    }
}
