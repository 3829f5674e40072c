//! The one flow every front end drives: mesh -> prepare(method) -> BVH -> render.
//!
//! `lagrt render`, the experiments and the TUI all build a [`Session`] (or call [`run`],
//! a session and its first frame); none has a private copy of any step.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::Serialize;

use glam::DVec3;

use crate::accel::patch::PatchBvh;
use crate::accel::{BruteForce, Bvh, Intersect};
use crate::error::{Error, Result};
use crate::geometry::Bounds;
use crate::measure::alloc;
use crate::measure::record::{self, utc_now, Provenance};
use crate::mesh::{MeshMaterial, PolyMesh};
use crate::method::Method;
use crate::render::{
    self, Frame, GBuffer, Pass, Progress, RenderOptions, RenderStats, SceneFile, Spp, ThreadUse,
};
use crate::smoothing::{self, FieldVisitor, Prepared, ShadingField, SmoothAngle};

/// How rays find triangles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AccelKind {
    /// Binned-SAH BVH.
    #[default]
    Bvh,
    /// Every ray against every triangle, as the paper's renderer does.
    BruteForce,
}

impl AccelKind {
    /// The name in rows, tables and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            AccelKind::Bvh => "bvh",
            AccelKind::BruteForce => "brute-force",
        }
    }
}

impl std::str::FromStr for AccelKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<AccelKind> {
        match s {
            "bvh" => Ok(AccelKind::Bvh),
            "brute-force" => Ok(AccelKind::BruteForce),
            _ => Err(Error::new(format!(
                "unknown accelerator '{s}' (expected bvh or brute-force)"
            ))),
        }
    }
}

/// Everything one run needs besides the mesh.
#[derive(Debug, Clone, Default)]
pub struct RunConfig {
    pub method: Option<Method>,
    pub scene: SceneFile,
    /// Overrides the scene's image size.
    pub size: Option<(u32, u32)>,
    /// 0: all cores.
    pub threads: usize,
    pub pass: Pass,
    pub accel: AccelKind,
    /// Samples per pixel of the shaded pass (default one: the pixel centre).
    pub spp: Spp,
    /// Edges sharper than this are creases (default off: the paper's rule).
    pub smooth_angle: SmoothAngle,
}

pub use crate::measure::record::RunRecord;

/// The output of [`run`].
pub struct RunOutput {
    pub frame: Frame,
    pub record: RunRecord,
    /// How the render's threads spent it (not a column of the record, see [`ThreadUse`]).
    pub thread_use: ThreadUse,
    pub session: Session,
}

/// A mesh prepared with a method and its acceleration structure built, once, on a thread
/// pool of its own: any number of frames (other cameras, sizes, scenes, passes) render
/// from it without preparing or building again.
///
/// The pool is created before the clock starts and every phase (preparation, BVH build,
/// render) runs inside it, so `threads` holds for all of them and no timed phase pays
/// for starting threads.
pub struct Session {
    pool: rayon::ThreadPool,
    prepared: Prepared,
    accel: Box<dyn AccelVisit>,
    accel_kind: AccelKind,
    /// The mesh before the method: what every scene is fitted to, so all methods of a
    /// mesh are seen by the same camera and lights.
    mesh_name: String,
    bounds: Bounds,
    origin: DVec3,
    materials: Vec<MeshMaterial>,
    bvh_ms: f64,
    heap_peak_bytes: usize,
    heap_retained_bytes: usize,
    /// Samples per pixel of shaded frames (see [`Session::set_spp`]).
    spp: Spp,
}

impl Session {
    /// Prepare `mesh` with `method` and build `accel` over it on a pool of `threads`
    /// workers (0: all cores).
    pub fn new(
        mesh: &PolyMesh,
        method: Method,
        accel: AccelKind,
        threads: usize,
    ) -> Result<Session> {
        Self::with_smooth_angle(mesh, method, SmoothAngle::OFF, accel, threads)
    }

    /// [`Session::new`] with the edges sharper than `smooth_angle` as creases.
    pub fn with_smooth_angle(
        mesh: &PolyMesh,
        method: Method,
        smooth_angle: SmoothAngle,
        accel: AccelKind,
        threads: usize,
    ) -> Result<Session> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::new(format!("cannot start {threads} threads: {e}")))?;
        // Let every worker start (and allocate what a thread holds) before counting.
        pool.broadcast(|_| ());
        let heap_before = alloc::current();
        alloc::reset_peak();
        let (prepared, accel_box, bvh_ms) = pool.install(|| -> Result<_> {
            let prepared = smoothing::prepare_with(mesh, method, smooth_angle)?;
            let bvh_start = Instant::now();
            let corners = prepared.mesh.all_corners();
            let built: Box<dyn AccelVisit> = match (&prepared.field, accel) {
                // Curved patches are traced as patches, over their own BVH.
                (smoothing::Field::LagrangeSurface(f), AccelKind::Bvh) => {
                    Box::new(PatchBvh::build(&f.patches))
                }
                (smoothing::Field::LagrangeSurface(f), AccelKind::BruteForce) => {
                    Box::new(PatchBvh::brute_force(&f.patches))
                }
                (_, AccelKind::Bvh) => {
                    Bvh::check_size(corners.len()).map_err(|e| {
                        Error::new(format!(
                            "{}: {e}; --accel brute-force traces any number",
                            mesh.name
                        ))
                    })?;
                    Box::new(Bvh::build(&corners))
                }
                (_, AccelKind::BruteForce) => Box::new(BruteForce::new(&corners)),
            };
            drop(corners);
            Ok((prepared, built, bvh_start.elapsed().as_secs_f64() * 1e3))
        })?;
        let heap_peak_bytes = alloc::peak().saturating_sub(heap_before);
        // What the prepared mesh, its field and the accelerator hold.
        let heap_retained_bytes = alloc::current().saturating_sub(heap_before);
        Ok(Session {
            pool,
            prepared,
            accel: accel_box,
            accel_kind: accel,
            mesh_name: mesh.name.clone(),
            bounds: mesh.view_bounds(),
            origin: mesh.origin,
            materials: mesh.materials.clone(),
            bvh_ms,
            heap_peak_bytes,
            heap_retained_bytes,
            spp: Spp::ONE,
        })
    }

    /// Samples per pixel of the shaded frames [`Session::render`] makes from now on
    /// (the TUI's final pass, `--spp`); the G-buffer stays one ray per pixel.
    pub fn set_spp(&mut self, spp: Spp) {
        self.spp = spp;
    }

    /// What the method made.
    pub fn prepared(&self) -> &Prepared {
        &self.prepared
    }

    /// Worker threads of the session's pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Wall time of the acceleration structure's build, milliseconds.
    pub fn bvh_ms(&self) -> f64 {
        self.bvh_ms
    }

    /// Heap held by the prepared mesh, field and accelerator (0 without the counting
    /// allocator).
    pub fn heap_retained_bytes(&self) -> usize {
        self.heap_retained_bytes
    }

    /// `file` resolved against the mesh before the method, at `size` if given.
    pub fn scene(&self, file: &SceneFile, size: Option<(u32, u32)>) -> Result<render::Scene> {
        let mut scene = file.resolve(&self.bounds, self.origin, &self.materials)?;
        if let Some((w, h)) = size {
            scene.width = w;
            scene.height = h;
        }
        Ok(scene)
    }

    fn options<'a>(
        &self,
        pass: Pass,
        progress: Option<&'a (dyn Fn(Progress) + Sync)>,
        cancel: Option<&'a AtomicBool>,
    ) -> RenderOptions<'a> {
        RenderOptions {
            threads: self.threads(),
            pass,
            spp: self.spp,
            progress,
            cancel,
        }
    }

    /// Render one pass of `scene`.
    pub fn render(
        &self,
        scene: &render::Scene,
        pass: Pass,
        progress: Option<&(dyn Fn(Progress) + Sync)>,
        cancel: Option<&AtomicBool>,
    ) -> Result<(Frame, RenderStats)> {
        let opts = self.options(pass, progress, cancel);
        self.pool
            .install(|| self.accel.frame(&self.prepared, scene, &opts))
    }

    /// Render one pass of `scene` and its record: the session's costs with the render's,
    /// the heap peak of the build or of the render on top of what the session holds
    /// (whichever is higher), the process's peak resident set and the load average
    /// before and after the render; and how its threads spent it.
    pub fn measured(
        &self,
        scene: &render::Scene,
        pass: Pass,
        progress: Option<&(dyn Fn(Progress) + Sync)>,
        cancel: Option<&AtomicBool>,
    ) -> Result<(Frame, RunRecord, ThreadUse)> {
        let load_start = record::load_average();
        let heap_before = alloc::current();
        alloc::reset_peak();
        let (frame, stats) = self.render(scene, pass, progress, cancel)?;
        let mut record = self.record(scene, &stats);
        record.heap_peak_bytes = record
            .heap_peak_bytes
            .max(alloc::peak().saturating_sub(heap_before) + self.heap_retained_bytes);
        record.peak_rss_bytes = alloc::peak_rss();
        record.load_start = load_start;
        record.load_end = record::load_average();
        Ok((frame, record, stats.thread_use))
    }

    /// Render every pass of `scene` at once (see [`render::GBuffer`]).
    pub fn gbuffer(
        &self,
        scene: &render::Scene,
        progress: Option<&(dyn Fn(Progress) + Sync)>,
        cancel: Option<&AtomicBool>,
    ) -> Result<(GBuffer, RenderStats)> {
        let opts = self.options(Pass::Shaded, progress, cancel);
        self.pool
            .install(|| self.accel.gbuffer(&self.prepared, scene, &opts))
    }

    /// The record of a render of this session: the build's costs with the render's.
    pub fn record(&self, scene: &render::Scene, s: &RenderStats) -> RunRecord {
        let p = &self.prepared;
        let prov = Provenance::here();
        RunRecord {
            mesh: self.mesh_name.clone(),
            method: p.method.to_string(),
            smooth_angle: p.smooth_angle.get(),
            accel: self.accel_kind.name().into(),
            spp: s.spp,
            vertices: p.vertices,
            faces: p.faces,
            triangles: p.triangles(),
            width: scene.width,
            height: scene.height,
            threads: s.threads,
            prepare_ms: p.prepare_ms,
            bvh_ms: self.bvh_ms,
            render_ms: s.render_ms,
            total_ms: p.prepare_ms + self.bvh_ms + s.render_ms,
            rays_primary: s.rays_primary,
            rays_shadow: s.rays_shadow,
            rays_reflection: s.rays_reflection,
            triangle_tests: s.triangle_tests,
            box_tests: s.box_tests,
            nonfinite_samples: s.nonfinite_samples,
            heap_peak_bytes: self.heap_peak_bytes,
            heap_retained_bytes: self.heap_retained_bytes,
            peak_rss_bytes: None,
            load_start: None,
            load_end: None,
            cancelled: s.cancelled,
            commit: prov.commit.clone(),
            date: utc_now(),
            cpu: prov.cpu.clone(),
            cores: prov.cores,
        }
    }
}

/// Prepare, build and render `mesh` once as `cfg` says: a [`Session`] and its first frame.
pub fn run(
    mesh: &PolyMesh,
    cfg: &RunConfig,
    progress: Option<&(dyn Fn(Progress) + Sync)>,
    cancel: Option<&AtomicBool>,
) -> Result<RunOutput> {
    let load_start = record::load_average();
    let mut session = Session::with_smooth_angle(
        mesh,
        cfg.method.unwrap_or(Method::Flat),
        cfg.smooth_angle,
        cfg.accel,
        cfg.threads,
    )?;
    session.set_spp(cfg.spp);
    let scene = session.scene(&cfg.scene, cfg.size)?;
    let (frame, mut record, thread_use) = session.measured(&scene, cfg.pass, progress, cancel)?;
    // The whole run's load: from before the preparation.
    record.load_start = load_start;
    Ok(RunOutput {
        frame,
        record,
        thread_use,
        session,
    })
}

/// An acceleration structure that can render a prepared mesh: the bridge from the
/// runtime choices (accelerator, field) to the monomorphic render loops.
trait AccelVisit: Send + Sync {
    fn frame(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)>;
    fn gbuffer(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(GBuffer, RenderStats)>;
}

/// A render over any surface: a frame of one pass or the G-buffer.
trait Renderer {
    type Output;
    fn go<S: render::Surface>(
        &self,
        surface: &S,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Self::Output, RenderStats)>;
}

struct OnePass;
impl Renderer for OnePass {
    type Output = Frame;
    fn go<S: render::Surface>(
        &self,
        s: &S,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)> {
        render::render(s, scene, opts)
    }
}

struct AllPasses;
impl Renderer for AllPasses {
    type Output = GBuffer;
    fn go<S: render::Surface>(
        &self,
        s: &S,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(GBuffer, RenderStats)> {
        render::render_gbuffer(s, scene, opts)
    }
}

/// Run `r` over the mesh surface of `accel` and the concrete field of `p`.
fn visit<A: Intersect, R: Renderer>(
    accel: &A,
    p: &Prepared,
    scene: &render::Scene,
    opts: &RenderOptions,
    r: R,
) -> Result<(R::Output, RenderStats)> {
    struct Go<'a, A, R> {
        accel: &'a A,
        p: &'a Prepared,
        scene: &'a render::Scene,
        opts: &'a RenderOptions<'a>,
        r: R,
    }
    impl<A: Intersect, R: Renderer> FieldVisitor for Go<'_, A, R> {
        type Output = Result<(R::Output, RenderStats)>;
        fn visit<F: ShadingField>(self, field: &F) -> Self::Output {
            let surface = render::MeshSurface {
                mesh: &self.p.mesh,
                accel: self.accel,
                field,
            };
            self.r.go(&surface, self.scene, self.opts)
        }
    }
    p.field.visit(Go {
        accel,
        p,
        scene,
        opts,
        r,
    })
}

/// Run `r` over the curved patches of a `lagrange-surface` field and their BVH.
fn visit_patches<R: Renderer>(
    accel: &PatchBvh,
    p: &Prepared,
    scene: &render::Scene,
    opts: &RenderOptions,
    r: R,
) -> Result<(R::Output, RenderStats)> {
    let smoothing::Field::LagrangeSurface(field) = &p.field else {
        return Err(Error::new("a patch BVH renders lagrange-surface only"));
    };
    let surface = render::surface::PatchSurface {
        mesh: &p.mesh,
        accel,
        field,
    };
    r.go(&surface, scene, opts)
}

impl AccelVisit for PatchBvh {
    fn frame(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)> {
        visit_patches(self, p, scene, opts, OnePass)
    }
    fn gbuffer(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(GBuffer, RenderStats)> {
        visit_patches(self, p, scene, opts, AllPasses)
    }
}

impl<A: Intersect + Send + Sync> AccelVisit for A {
    fn frame(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)> {
        visit(self, p, scene, opts, OnePass)
    }
    fn gbuffer(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(GBuffer, RenderStats)> {
        visit(self, p, scene, opts, AllPasses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh;

    /// A scene with every effect: shadows, a highlight, a reflective ground.
    const SCENE: &str = r#"
[ground]
reflectivity = 0.5
[material]
reflectivity = 0.2
"#;

    fn cfg(method: &str, scene: &SceneFile, size: (u32, u32), pass: Pass) -> RunConfig {
        RunConfig {
            method: Some(method.parse().unwrap()),
            scene: scene.clone(),
            size: Some(size),
            threads: 2,
            pass,
            accel: AccelKind::Bvh,
            ..Default::default()
        }
    }

    #[test]
    fn two_cameras_from_one_session_equal_two_runs() {
        let mesh = mesh::load("builtin:torus:12x8").unwrap();
        let front = SceneFile::parse(SCENE).unwrap();
        let mut side = front.clone();
        side.camera = Some(render::scene::CameraFile {
            eye: Some([4.0, 1.0, 0.5]),
            ..Default::default()
        });
        let session = Session::new(&mesh, "phong".parse().unwrap(), AccelKind::Bvh, 2).unwrap();
        for (scene, size) in [(&front, (24, 16)), (&side, (16, 20))] {
            let (frame, stats) = session
                .render(
                    &session.scene(scene, Some(size)).unwrap(),
                    Pass::Shaded,
                    None,
                    None,
                )
                .unwrap();
            let alone = run(&mesh, &cfg("phong", scene, size, Pass::Shaded), None, None).unwrap();
            assert_eq!(frame, alone.frame);
            assert_eq!(stats.rays_reflection, alone.record.rays_reflection);
            assert!(stats.rays_reflection > 0 && stats.rays_shadow > 0);
        }
    }

    #[test]
    fn the_gbuffer_equals_the_separate_passes_bit_for_bit() {
        let mesh = mesh::load("builtin:icosphere:2").unwrap();
        let scene = SceneFile::parse(SCENE).unwrap();
        for method in ["flat", "lagrange-quadratic"] {
            let session = Session::new(&mesh, method.parse().unwrap(), AccelKind::Bvh, 1).unwrap();
            let resolved = session.scene(&scene, Some((20, 18))).unwrap();
            let (g, gstats) = session.gbuffer(&resolved, None, None).unwrap();
            let bits = |f: &Frame| -> Vec<[u32; 3]> {
                f.rgb
                    .iter()
                    .map(|c| c.to_array().map(f32::to_bits))
                    .collect()
            };
            for pass in [
                Pass::Shaded,
                Pass::Normal,
                Pass::GeometricNormal,
                Pass::Depth,
                Pass::FaceId,
            ] {
                let (alone, stats) = session.render(&resolved, pass, None, None).unwrap();
                let from_g = g.frame(pass);
                assert_eq!(bits(&from_g), bits(&alone), "{method} {pass:?}");
                assert_eq!(from_g.face, alone.face, "{method} {pass:?}");
                if pass == Pass::Shaded {
                    // The G-buffer traces exactly the shaded pass's rays.
                    assert_eq!(
                        (
                            gstats.rays_primary,
                            gstats.rays_shadow,
                            gstats.rays_reflection
                        ),
                        (stats.rays_primary, stats.rays_shadow, stats.rays_reflection)
                    );
                }
            }
            assert!(g.face.contains(&render::GROUND_FACE));
            assert!(g.face.iter().any(|&f| f < 1000));
        }
    }

    #[test]
    fn a_session_keeps_its_thread_count() {
        let mesh = mesh::load("builtin:cube").unwrap();
        let s = Session::new(&mesh, Method::Flat, AccelKind::Bvh, 3).unwrap();
        assert_eq!(s.threads(), 3);
        let scene = s.scene(&SceneFile::default(), Some((8, 8))).unwrap();
        let (_, stats) = s.render(&scene, Pass::Shaded, None, None).unwrap();
        assert_eq!(stats.threads, 3);
    }
}
