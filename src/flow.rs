//! The one flow every front end drives: mesh -> prepare(method) -> BVH -> render.
//!
//! `lagrt render`, the experiments and the TUI all call [`run`]; none has a private copy
//! of any step.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::Serialize;

use crate::accel::{BruteForce, Bvh, Intersect};
use crate::error::Result;
use crate::measure::alloc;
use crate::mesh::PolyMesh;
use crate::method::Method;
use crate::render::{self, Frame, Pass, Progress, RenderOptions, RenderStats, SceneFile, Spp};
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

/// What one run produced and cost: the `--stats json` object and a CSV row's measures.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    pub mesh: String,
    pub method: String,
    /// Smooth angle, degrees (0: off).
    pub smooth_angle: f32,
    pub accel: AccelKind,
    pub spp: u32,
    pub vertices: usize,
    pub faces: usize,
    pub triangles: usize,
    pub width: u32,
    pub height: u32,
    pub threads: usize,
    pub prepare_ms: f64,
    pub bvh_ms: f64,
    pub render_ms: f64,
    pub total_ms: f64,
    pub rays_primary: u64,
    pub rays_shadow: u64,
    pub rays_reflection: u64,
    pub triangle_tests: u64,
    pub box_tests: u64,
    pub nonfinite_samples: u64,
    /// Highest live heap during the run above the level before it (0 when the counting
    /// allocator is not installed).
    pub heap_peak_bytes: usize,
    /// Heap held by the prepared mesh, field and acceleration structure after the run.
    pub heap_retained_bytes: usize,
    pub cancelled: bool,
}

/// The output of [`run`].
pub struct RunOutput {
    pub frame: Frame,
    pub record: RunRecord,
    pub prepared: Prepared,
}

/// Prepare, build and render `mesh` as `cfg` says. The scene is resolved against the
/// original mesh, so every method of a mesh is seen by the same camera and lights.
pub fn run(
    mesh: &PolyMesh,
    cfg: &RunConfig,
    progress: Option<&(dyn Fn(Progress) + Sync)>,
    cancel: Option<&AtomicBool>,
) -> Result<RunOutput> {
    let method = cfg.method.unwrap_or(Method::Flat);
    let mut scene = cfg
        .scene
        .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials);
    if let Some((w, h)) = cfg.size {
        scene.width = w;
        scene.height = h;
    }
    let heap_before = alloc::current();
    alloc::reset_peak();
    alloc::reset_peak_rss();
    let start = Instant::now();
    let prepared = smoothing::prepare_with(mesh, method, cfg.smooth_angle)?;
    let bvh_start = Instant::now();
    let corners: Vec<[glam::Vec3; 3]> = (0..prepared.mesh.tris.len() as u32)
        .map(|t| prepared.mesh.corners(t))
        .collect();
    let accel: Box<dyn AccelVisit> = match cfg.accel {
        AccelKind::Bvh => Box::new(Bvh::build(&corners)),
        AccelKind::BruteForce => Box::new(BruteForce::new(&corners)),
    };
    drop(corners);
    let bvh_ms = bvh_start.elapsed().as_secs_f64() * 1e3;
    let opts = RenderOptions {
        threads: cfg.threads,
        pass: cfg.pass,
        spp: cfg.spp,
        progress,
        cancel,
    };
    let (frame, stats) = accel.render(&prepared, &scene, &opts)?;
    let total_ms = start.elapsed().as_secs_f64() * 1e3;
    let heap_peak_bytes = alloc::peak().saturating_sub(heap_before);
    // Retained: what the prepared data and the accelerator hold, without the frame.
    let heap_retained_bytes = if alloc::installed() {
        alloc::current()
            .saturating_sub(heap_before)
            .saturating_sub(frame.rgb.capacity() * 12 + frame.face.capacity() * 4)
    } else {
        0
    };
    let record = record(mesh, &prepared, &scene, &stats, bvh_ms, total_ms, cfg.accel);
    let record = RunRecord {
        heap_peak_bytes,
        heap_retained_bytes,
        ..record
    };
    drop(accel);
    Ok(RunOutput {
        frame,
        record,
        prepared,
    })
}

fn record(
    mesh: &PolyMesh,
    p: &Prepared,
    scene: &render::Scene,
    s: &RenderStats,
    bvh_ms: f64,
    total_ms: f64,
    accel: AccelKind,
) -> RunRecord {
    RunRecord {
        mesh: mesh.name.clone(),
        method: p.method.to_string(),
        smooth_angle: p.smooth_angle.get(),
        accel,
        spp: s.spp,
        vertices: p.vertices,
        faces: p.faces,
        triangles: p.triangles(),
        width: scene.width,
        height: scene.height,
        threads: s.threads,
        prepare_ms: p.prepare_ms,
        bvh_ms,
        render_ms: s.render_ms,
        total_ms,
        rays_primary: s.rays_primary,
        rays_shadow: s.rays_shadow,
        rays_reflection: s.rays_reflection,
        triangle_tests: s.triangle_tests,
        box_tests: s.box_tests,
        nonfinite_samples: s.nonfinite_samples,
        heap_peak_bytes: 0,
        heap_retained_bytes: 0,
        cancelled: s.cancelled,
    }
}

/// An acceleration structure that can render a prepared mesh: the bridge from the
/// runtime choices (accelerator, field) to the monomorphic render loop.
trait AccelVisit {
    fn render(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)>;
}

impl<A: Intersect> AccelVisit for A {
    fn render(
        &self,
        p: &Prepared,
        scene: &render::Scene,
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats)> {
        struct Go<'a, A> {
            accel: &'a A,
            p: &'a Prepared,
            scene: &'a render::Scene,
            opts: &'a RenderOptions<'a>,
        }
        impl<A: Intersect> FieldVisitor for Go<'_, A> {
            type Output = Result<(Frame, RenderStats)>;
            fn visit<F: ShadingField>(self, field: &F) -> Self::Output {
                let surface = render::MeshSurface {
                    mesh: &self.p.mesh,
                    accel: self.accel,
                    field,
                };
                render::render(&surface, self.scene, self.opts)
            }
        }
        p.field.visit(Go {
            accel: self,
            p,
            scene,
            opts,
        })
    }
}
