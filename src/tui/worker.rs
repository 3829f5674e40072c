//! The background render job: one thread that runs [`flow::run`] for the newest request.
//!
//! A new request replaces a pending one and cancels the running one through its
//! `AtomicBool`; results, progress and errors go to a sink as [`Event`]s (the jobs'
//! channel, see [`super::jobs`]), tagged with the request id so the app can drop what a
//! newer request superseded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::camera::Orbit;
use super::meshes::LazyMesh;
use super::method_panel::Effects;
use super::scene::scene;
use crate::flow::{self, RunConfig, RunRecord};
use crate::mesh::PolyMesh;
use crate::method::Method;
use crate::render::{Frame, Pass, GROUND_FACE, NO_FACE};
use crate::Result;

/// The divisor of the coarse preview's resolution.
pub const COARSE_DIVISOR: u32 = 4;

/// One render the app asks for.
#[derive(Debug, Clone)]
pub struct Request {
    /// Increasing id; events carry it back.
    pub id: u64,
    /// Loaded by the job if it is not yet.
    pub mesh: Arc<LazyMesh>,
    pub method: Method,
    pub orbit: Orbit,
    pub effects: Effects,
    /// The full size: the pane in pixels.
    pub size: (u32, u32),
    /// Also render flat at the same settings (for the table's increase over flat).
    pub baseline: bool,
}

impl Request {
    /// The flow's configuration of this request for the loaded `mesh`.
    pub fn config(&self, mesh: &PolyMesh) -> RunConfig {
        RunConfig {
            method: Some(self.method),
            scene: scene(mesh, &self.orbit, &self.effects),
            size: Some(self.size),
            ..Default::default()
        }
    }
}

/// A gate a job waits at before it renders, opened by whoever holds it: tests use it to
/// know a request is running (and not yet finished) when they send the next one.
#[derive(Debug, Default)]
pub struct Gate {
    open: Mutex<bool>,
    opened: Condvar,
}

impl Gate {
    /// A closed gate.
    pub fn closed() -> Arc<Gate> {
        Arc::new(Gate::default())
    }

    /// Let every waiting and later job through.
    pub fn open(&self) {
        *self.open.lock().unwrap_or_else(PoisonError::into_inner) = true;
        self.opened.notify_all();
    }

    fn wait(&self) {
        let mut open = self.open.lock().unwrap_or_else(PoisonError::into_inner);
        while !*open {
            open = self
                .opened
                .wait(open)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }
}

/// Where the worker's events go.
pub type Sink = Box<dyn Fn(Event) + Send + Sync>;

/// Which part of a job a progress event belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Coarse,
    Baseline,
    Full,
    Error,
}

/// What the worker reports.
#[derive(Debug, Clone)]
pub enum Event {
    /// A low-resolution preview of the request's render.
    Coarse { id: u64, frame: Frame },
    /// Tiles done so far in a stage (`total` 0: preparing, no tile yet); rays per second
    /// of the stage's tracing; time since the request started.
    Progress {
        id: u64,
        stage: Stage,
        done: usize,
        total: usize,
        rays_per_second: f64,
        elapsed: Duration,
    },
    /// The flat render of the same settings finished.
    Baseline { id: u64, record: RunRecord },
    /// The full render finished; `angular_error_deg` is set where the mesh has an analytic
    /// surface.
    Finished {
        id: u64,
        frame: Frame,
        record: RunRecord,
        angular_error_deg: Option<f64>,
    },
    /// The request stopped on a cancel or a newer request.
    Cancelled { id: u64 },
    /// The flow returned an error (a method not available, a bad mesh).
    Failed { id: u64, error: String },
}

#[derive(Default)]
struct Slot {
    pending: Option<Request>,
    running: Option<Arc<AtomicBool>>,
    shutdown: bool,
}

#[derive(Default)]
struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The handle of the render thread.
pub struct Worker {
    shared: Arc<Shared>,
    /// Also for the worker's own reports of requests dropped before they ran.
    sink: Arc<Sink>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    /// Start the render thread, reporting to `sink`.
    pub fn start(sink: Sink) -> Worker {
        Worker::with_gate(sink, None)
    }

    /// Start the render thread; each job waits at `gate` (if any) before it renders.
    pub fn with_gate(sink: Sink, gate: Option<Arc<Gate>>) -> Worker {
        let shared = Arc::new(Shared::default());
        let sink = Arc::new(sink);
        let thread = {
            let shared = Arc::clone(&shared);
            let sink = Arc::clone(&sink);
            std::thread::Builder::new()
                .name("lagrt-render".into())
                .spawn(move || serve(&shared, &**sink, gate.as_deref()))
                .expect("cannot start the render thread")
        };
        Worker {
            shared,
            sink,
            thread: Some(thread),
        }
    }

    /// Run `req` next: it replaces any pending request (reported cancelled), and the
    /// running one is cancelled.
    pub fn submit(&self, req: Request) {
        let mut slot = self.shared.lock();
        if let Some(old) = slot.pending.replace(req) {
            (self.sink)(Event::Cancelled { id: old.id });
        }
        if let Some(c) = &slot.running {
            c.store(true, Ordering::Relaxed);
        }
        self.shared.wake.notify_one();
    }

    /// Drop the pending request (reported cancelled) and cancel the running one.
    pub fn cancel(&self) {
        let mut slot = self.shared.lock();
        if let Some(old) = slot.pending.take() {
            (self.sink)(Event::Cancelled { id: old.id });
        }
        if let Some(c) = &slot.running {
            c.store(true, Ordering::Relaxed);
        }
    }

    /// False once the render thread has ended (it only ends on a panic or shutdown).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        {
            let mut slot = self.shared.lock();
            slot.shutdown = true;
            slot.pending = None;
            if let Some(c) = &slot.running {
                c.store(true, Ordering::Relaxed);
            }
            self.shared.wake.notify_one();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The thread body: take the newest request, run it, repeat until shut down.
fn serve(shared: &Shared, sink: &(dyn Fn(Event) + Sync), gate: Option<&Gate>) {
    loop {
        let (req, cancel) = {
            let mut slot = shared.lock();
            loop {
                if slot.shutdown {
                    return;
                }
                if let Some(req) = slot.pending.take() {
                    let cancel = Arc::new(AtomicBool::new(false));
                    slot.running = Some(Arc::clone(&cancel));
                    break (req, cancel);
                }
                slot = shared
                    .wake
                    .wait(slot)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        run_job(&req, &cancel, sink, gate);
        shared.lock().running = None;
    }
}

/// Run one request to its end: load the mesh if needed, coarse preview, flat baseline if
/// asked, the full render, then the error against the analytic surface. Sends every step
/// through `send`; waits at `gate` (if any) after its first progress event.
pub fn run_job(
    req: &Request,
    cancel: &AtomicBool,
    send: &(dyn Fn(Event) + Sync),
    gate: Option<&Gate>,
) {
    let id = req.id;
    let start = Instant::now();
    let stopped = || cancel.load(Ordering::Relaxed);
    let outcome = (|| -> Result<Option<Event>> {
        send(Event::Progress {
            id,
            stage: Stage::Coarse,
            done: 0,
            total: 0,
            rays_per_second: 0.0,
            elapsed: Duration::ZERO,
        });
        let mesh = match req.mesh.load() {
            Ok(l) => Arc::clone(&l.mesh),
            Err(e) => return Err(crate::Error::new(e.clone())),
        };
        if let Some(g) = gate {
            g.wait();
        }
        if stopped() {
            return Ok(None);
        }
        let config = req.config(&mesh);
        let stage =
            |cfg: &RunConfig, which: Stage| stage(&mesh, id, cfg, which, start, cancel, send);
        let (w, h) = req.size;
        let coarse = RunConfig {
            size: Some(((w / COARSE_DIVISOR).max(1), (h / COARSE_DIVISOR).max(1))),
            ..config.clone()
        };
        let out = stage(&coarse, Stage::Coarse)?;
        if stopped() || out.record.cancelled {
            return Ok(None);
        }
        send(Event::Coarse {
            id,
            frame: out.frame,
        });
        if req.baseline && req.method != Method::Flat {
            let flat = RunConfig {
                method: Some(Method::Flat),
                ..config.clone()
            };
            let out = stage(&flat, Stage::Baseline)?;
            if stopped() || out.record.cancelled {
                return Ok(None);
            }
            send(Event::Baseline {
                id,
                record: out.record,
            });
        }
        let full = stage(&config, Stage::Full)?;
        if stopped() || full.record.cancelled {
            return Ok(None);
        }
        let angular_error_deg = angular_error(&mesh, &config, &|cfg| stage(cfg, Stage::Error))?;
        if stopped() {
            return Ok(None);
        }
        Ok(Some(Event::Finished {
            id,
            frame: full.frame,
            record: full.record,
            angular_error_deg,
        }))
    })();
    send(match outcome {
        Ok(Some(done)) => done,
        Ok(None) => Event::Cancelled { id },
        Err(e) => Event::Failed { id, error: e.0 },
    });
}

/// One flow run with progress events: one as it starts, then one per tile.
fn stage(
    mesh: &PolyMesh,
    id: u64,
    cfg: &RunConfig,
    stage: Stage,
    job_start: Instant,
    cancel: &AtomicBool,
    send: &(dyn Fn(Event) + Sync),
) -> Result<flow::RunOutput> {
    let event = |done, total, rays_per_second| Event::Progress {
        id,
        stage,
        done,
        total,
        rays_per_second,
        elapsed: job_start.elapsed(),
    };
    send(event(0, 0, 0.0));
    // The rate counts from the first finished tile: preparation and the BVH come before.
    let first: Mutex<Option<(Instant, u64)>> = Mutex::new(None);
    let progress = |p: crate::render::Progress| {
        let (t0, r0) = *first
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get_or_insert((Instant::now(), p.rays));
        let secs = t0.elapsed().as_secs_f64();
        let rate = if secs > 0.0 {
            p.rays.saturating_sub(r0) as f64 / secs
        } else {
            0.0
        };
        send(event(p.tiles_done, p.tiles_total, rate))
    };
    flow::run(mesh, cfg, Some(&progress), Some(cancel))
}

/// The mean angle, in degrees, between the shading normal at each pixel's hit (the normal
/// pass) and the analytic surface's normal at the closest point to that hit (the hit from
/// the depth pass), over the pixels that see the mesh. `None` without an analytic surface.
fn angular_error(
    mesh: &PolyMesh,
    config: &RunConfig,
    run: &dyn Fn(&RunConfig) -> Result<flow::RunOutput>,
) -> Result<Option<f64>> {
    let Some(analytic) = mesh.analytic else {
        return Ok(None);
    };
    let pass = |pass| RunConfig {
        pass,
        ..config.clone()
    };
    let normals = run(&pass(Pass::Normal))?;
    let depth = run(&pass(Pass::Depth))?;
    if normals.record.cancelled || depth.record.cancelled {
        return Ok(None);
    }
    let mut scene = config
        .scene
        .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)?;
    let (w, h) = (normals.frame.width, normals.frame.height);
    (scene.width, scene.height) = (w, h);
    let rays = scene.camera.rays(w, h);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let face = normals.frame.face[i];
            if face == NO_FACE || face == GROUND_FACE {
                continue;
            }
            let ray = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
            let d = ray.d.as_dvec3();
            let p = ray.o.as_dvec3() + d * depth.frame.rgb[i].x as f64;
            let (_, mut truth) = analytic.closest_point(p);
            if truth.dot(-d) < 0.0 {
                truth = -truth;
            }
            let Some(ns) = normals.frame.rgb[i].as_dvec3().try_normalize() else {
                continue;
            };
            sum += ns.dot(truth).clamp(-1.0, 1.0).acos().to_degrees();
            n += 1;
        }
    }
    Ok((n > 0).then(|| sum / n as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh;
    use std::sync::mpsc::{self, Receiver};

    fn request(id: u64, method: &str, size: (u32, u32)) -> Request {
        Request {
            id,
            mesh: Arc::new(LazyMesh::new(|| mesh::load("builtin:icosphere:1"))),
            method: method.parse().unwrap(),
            orbit: Orbit::default(),
            effects: Effects::default(),
            size,
            baseline: true,
        }
    }

    /// A worker whose jobs wait at `gate` before they render, and its events.
    fn worker(gate: Option<Arc<Gate>>) -> (Worker, Receiver<Event>) {
        let (tx, rx) = mpsc::channel();
        let tx = Mutex::new(tx);
        let w = Worker::with_gate(
            Box::new(move |e| {
                let _ = tx.lock().unwrap().send(e);
            }),
            gate,
        );
        (w, rx)
    }

    fn events_until_end(rx: &Receiver<Event>, id: u64) -> Vec<Event> {
        let mut out = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline {
            let Ok(e) = rx.recv_timeout(Duration::from_millis(100)) else {
                continue;
            };
            let end = matches!(
                e,
                Event::Finished { id: i, .. } | Event::Cancelled { id: i } | Event::Failed { id: i, .. }
                    if i == id
            );
            out.push(e);
            if end {
                return out;
            }
        }
        panic!("request {id} did not finish in time: {out:?}");
    }

    fn run(req: &Request) -> Vec<Event> {
        let events = Mutex::new(Vec::new());
        run_job(
            req,
            &AtomicBool::new(false),
            &|e| events.lock().unwrap().push(e),
            None,
        );
        events.into_inner().unwrap()
    }

    #[test]
    fn a_job_sends_coarse_baseline_and_finished_with_the_error() {
        let events = run(&request(7, "phong", (32, 24)));
        let Some(Event::Coarse { frame, .. }) =
            events.iter().find(|e| matches!(e, Event::Coarse { .. }))
        else {
            panic!("no coarse frame: {events:?}");
        };
        assert_eq!((frame.width, frame.height), (8, 6));
        assert!(events
            .iter()
            .any(|e| matches!(e, Event::Baseline { record, .. } if record.method == "flat")));
        let Some(Event::Finished {
            frame,
            record,
            angular_error_deg,
            ..
        }) = events.last()
        else {
            panic!("no finished render: {events:?}");
        };
        assert_eq!((frame.width, frame.height), (32, 24));
        assert_eq!(record.method, "phong");
        // Phong normals of the 80-triangle icosphere are off by a few degrees between
        // vertices; flat normals of the same mesh by more.
        let err = angular_error_deg.expect("the icosphere has an analytic sphere");
        let flat = run(&request(8, "flat", (32, 24)));
        let Some(Event::Finished {
            angular_error_deg: Some(flat_err),
            ..
        }) = flat.last()
        else {
            panic!("no finished flat render: {flat:?}");
        };
        assert!(err > 0.5 && err < 5.0, "{err}");
        assert!(err < 0.8 * flat_err, "phong {err} vs flat {flat_err}");
    }

    #[test]
    fn flat_normals_of_a_fine_sphere_are_closer_than_of_a_coarse_one() {
        let err = |source: &str| {
            let mesh = mesh::load(source).unwrap();
            let config = request(1, "flat", (24, 24)).config(&mesh);
            let run = |cfg: &RunConfig| flow::run(&mesh, cfg, None, None);
            angular_error(&mesh, &config, &run).unwrap().unwrap()
        };
        assert!(err("builtin:icosphere:3") < err("builtin:icosphere:1"));
    }

    #[test]
    fn a_method_the_flow_refuses_fails_with_the_flow_error() {
        // Eight Catmull-Clark levels of 20,480 triangles exceed the subdivision limit.
        let req = Request {
            mesh: Arc::new(LazyMesh::new(|| mesh::load("builtin:icosphere:5"))),
            ..request(3, "catmull-clark:8", (16, 16))
        };
        let events = run(&req);
        let Some(Event::Failed { id: 3, error }) = events.last() else {
            panic!("expected a failure: {events:?}");
        };
        assert!(error.contains("catmull-clark:8 would make"), "{error}");
    }

    #[test]
    fn a_mesh_that_does_not_load_fails_with_its_error() {
        let req = Request {
            mesh: Arc::new(LazyMesh::new(|| mesh::load("builtin:nonesuch"))),
            ..request(4, "flat", (16, 16))
        };
        let events = run(&req);
        assert!(
            matches!(events.last(), Some(Event::Failed { id: 4, error }) if error.contains("nonesuch")),
            "{events:?}"
        );
    }

    #[test]
    fn a_newer_request_cancels_the_running_one() {
        let gate = Gate::closed();
        let (w, rx) = worker(Some(Arc::clone(&gate)));
        w.submit(request(1, "flat", (64, 48)));
        // Request 1 has started: it waits at the gate until request 2 is in.
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Event::Progress { id: 1, .. }) => {}
            other => panic!("expected the first request to start, got {other:?}"),
        }
        w.submit(request(2, "flat", (16, 16)));
        gate.open();
        let events = events_until_end(&rx, 2);
        assert!(events
            .iter()
            .any(|e| matches!(e, Event::Cancelled { id: 1 })));
        assert!(!events.iter().any(|e| matches!(
            e,
            Event::Finished { id: 1, .. } | Event::Coarse { id: 1, .. }
        )));
        assert!(matches!(events.last(), Some(Event::Finished { id: 2, .. })));
    }

    #[test]
    fn a_pending_request_is_replaced_by_a_newer_one() {
        let gate = Gate::closed();
        let (w, rx) = worker(Some(Arc::clone(&gate)));
        w.submit(request(1, "flat", (64, 48)));
        w.submit(request(2, "flat", (64, 48)));
        w.submit(request(3, "flat", (16, 16)));
        gate.open();
        let events = events_until_end(&rx, 3);
        assert!(!events
            .iter()
            .any(|e| matches!(e, Event::Finished { id: 1 | 2, .. })));
        assert!(events
            .iter()
            .any(|e| matches!(e, Event::Cancelled { id: 2 })));
        assert!(matches!(events.last(), Some(Event::Finished { id: 3, .. })));
    }

    #[test]
    fn cancel_reports_a_pending_request_that_never_ran() {
        let gate = Gate::closed();
        let (w, rx) = worker(Some(Arc::clone(&gate)));
        w.submit(request(1, "flat", (64, 48)));
        w.submit(request(2, "flat", (16, 16)));
        w.cancel();
        gate.open();
        let events = events_until_end(&rx, 2);
        assert!(matches!(events.last(), Some(Event::Cancelled { id: 2 })));
        assert!(!events
            .iter()
            .any(|e| matches!(e, Event::Finished { .. } | Event::Coarse { .. })));
    }

    #[test]
    fn cancel_stops_the_running_request() {
        let gate = Gate::closed();
        let (w, rx) = worker(Some(Arc::clone(&gate)));
        w.submit(request(5, "flat", (64, 48)));
        assert!(matches!(
            rx.recv_timeout(Duration::from_secs(30)),
            Ok(Event::Progress { id: 5, .. })
        ));
        w.cancel();
        gate.open();
        let events = events_until_end(&rx, 5);
        assert!(matches!(events.last(), Some(Event::Cancelled { id: 5 })));
        assert!(!events.iter().any(|e| matches!(e, Event::Coarse { .. })));
    }
}
