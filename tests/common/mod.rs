//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::{DVec3, Vec3};
use lagrt::accel::bench::SplitMix64;
use lagrt::flow::{self, RunConfig};
use lagrt::mesh::PolyMesh;
use lagrt::method::Method;
use lagrt::render::{Frame, Pass, SceneFile};
use lagrt::smoothing::{
    prepare, Field, FieldVisitor, Prepared, ShadingField, SurfacePoint, TriMesh,
};

/// A deterministic generator for the tests.
pub struct Rng(pub SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(SplitMix64(seed))
    }
    /// Uniform in [0, 1), with f64 resolution.
    pub fn next_f64(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.0.next_f32()
    }
    /// Uniform on the unit sphere.
    pub fn unit(&mut self) -> Vec3 {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, std::f32::consts::TAU);
        let s = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(s * phi.cos(), s * phi.sin(), z)
    }
    /// Uniform in the unit ball.
    pub fn ball(&mut self) -> Vec3 {
        self.unit() * self.range(0.0, 1.0).cbrt()
    }
}

/// The triangle corners of a mesh as the renderer traces them.
pub fn corners(mesh: &PolyMesh) -> Vec<[Vec3; 3]> {
    lagrt::accel::bench::corners(mesh)
}

/// Render `mesh` with the scene text `scene` at `size`, as `lagrt render` does.
pub fn render(mesh: &PolyMesh, scene: &str, size: u32, pass: Pass) -> (Frame, flow::RunRecord) {
    let cfg = RunConfig {
        method: None,
        scene: SceneFile::parse(scene).expect("scene parses"),
        size: Some((size, size)),
        threads: 1,
        pass,
        ..Default::default()
    };
    let out = flow::run(mesh, &cfg, None, None).expect("render runs");
    (out.frame, out.record)
}

/// `mesh` moved to world coordinates `scale * p + offset` (through the f64 loader path).
pub fn transformed(mesh: &PolyMesh, scale: f64, offset: DVec3) -> PolyMesh {
    let world: Vec<DVec3> = mesh
        .positions
        .iter()
        .map(|p| (p.as_dvec3() + mesh.origin) * scale + offset)
        .collect();
    let mut m = PolyMesh::from_world_positions(
        mesh.name.clone(),
        &world,
        mesh.face_starts.clone(),
        mesh.indices.clone(),
    );
    m.face_materials = mesh.face_materials.clone();
    m.materials = mesh.materials.clone();
    m
}

/// A fresh empty directory for files a test writes, removed (with its files) when dropped,
/// also when the test fails.
pub struct TempDir(std::path::PathBuf);

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A [`TempDir`] named for the test and the process.
pub fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("lagrt-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    TempDir(dir)
}

/// Pixels of `a` and `b` whose colours differ by more than `by` in some channel: a real
/// difference, not a rounding one.
pub fn pixels_differing(a: &Frame, b: &Frame, by: f32) -> usize {
    assert_eq!(a.rgb.len(), b.rgb.len(), "frames of one size");
    a.rgb
        .iter()
        .zip(&b.rgb)
        .filter(|(p, q)| (**p - **q).abs().max_element() > by)
        .count()
}

/// Pixels of `frame` that see a face of the mesh (not the background, not the ground).
pub fn object_pixels(frame: &Frame) -> usize {
    frame
        .face
        .iter()
        .filter(|&&f| f != lagrt::render::NO_FACE && f != lagrt::render::GROUND_FACE)
        .count()
}

/// Every method, at small parameters: the hard cases must hold under all of them.
pub const METHODS: [&str; 13] = [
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
    "lagrange-surface",
    "lagrange-surface:0.75:quadratic",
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
                .map(|h| {
                    (
                        f.shading_normal(self.mesh, h),
                        f.shadow_point(self.mesh, h, false),
                    )
                })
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

/// Uniform barycentrics over a triangle from two uniform numbers (the square-root map).
pub fn uniform_barycentric(r1: f64, r2: f64) -> Vec3 {
    let s = r1.sqrt();
    let (u, v) = (1.0 - s, s * (1.0 - r2));
    Vec3::new(u as f32, v as f32, (1.0 - u - v) as f32)
}
