//! Helpers the integration tests share: evaluating a prepared field at chosen points, the
//! methods under test, and a tiny deterministic random number generator.

#![allow(dead_code)] // Each test binary uses its own subset.

use glam::Vec3;
use lagrt::mesh::PolyMesh;
use lagrt::method::Method;
use lagrt::smoothing::{
    prepare, Field, FieldVisitor, Prepared, ShadingField, SurfacePoint, TriMesh,
};

/// Every method, at small parameters: the hard cases must hold under all of them.
pub const METHODS: [&str; 11] = [
    "flat",
    "phong",
    "lagrange-curve:16",
    "lagrange-curve:16:chord",
    "lagrange-quadratic",
    "lagrange-quadratic:average",
    "lagrange-quadratic:faces",
    "simple:1",
    "catmull-clark:1",
    "loop:1",
    "catmull-clark:1+phong",
];

/// `prepare(mesh, method)`, failing the test with the mesh and method named.
pub fn prepare_method(mesh: &PolyMesh, method: &str) -> Prepared {
    let m: Method = method.parse().expect("method string parses");
    prepare(mesh, m).unwrap_or_else(|e| panic!("{}: prepare {method}: {e}", mesh.name))
}

/// The shading normal and shadow-ray origin of `field` at each of `points`.
pub fn evaluate(field: &Field, mesh: &TriMesh, points: &[SurfacePoint]) -> Vec<(Vec3, Vec3)> {
    struct Eval<'a> {
        mesh: &'a TriMesh,
        points: &'a [SurfacePoint],
    }
    impl FieldVisitor for Eval<'_> {
        type Output = Vec<(Vec3, Vec3)>;
        fn visit<F: ShadingField>(self, f: &F) -> Self::Output {
            self.points
                .iter()
                .map(|h| (f.shading_normal(self.mesh, h), f.shadow_point(self.mesh, h)))
                .collect()
        }
    }
    field.visit(Eval { mesh, points })
}

/// The point of triangle `tri` at barycentrics `b`.
pub fn surface_point(mesh: &TriMesh, tri: u32, b: Vec3) -> SurfacePoint {
    let [p0, p1, p2] = mesh.corners(tri);
    SurfacePoint {
        tri,
        b,
        p: p0 * b.x + p1 * b.y + p2 * b.z,
    }
}

/// SplitMix64: a deterministic generator with no dependency.
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Uniform barycentrics over a triangle from two uniform numbers (the square-root map).
pub fn uniform_barycentric(r1: f64, r2: f64) -> Vec3 {
    let s = r1.sqrt();
    let (u, v) = (1.0 - s, s * (1.0 - r2));
    Vec3::new(u as f32, v as f32, (1.0 - u - v) as f32)
}
