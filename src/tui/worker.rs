//! The background render job: one thread that renders the newest request from a kept
//! [`Session`] of its mesh and method, preparing one only when none is kept.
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
use crate::experiment::surface_error::hit_error;
use crate::flow::{AccelKind, RunRecord, Session};
use crate::measure::metrics::{is_object, AngularError};
use crate::mesh::{Analytic, PolyMesh};
use crate::method::Method;
use crate::render::{self, Frame, GBuffer, Pass, Spp};
use crate::smoothing::SmoothAngle;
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
    /// Samples per pixel of the full render and the baseline (the coarse preview takes one).
    pub spp: Spp,
    /// Edges sharper than this are creases.
    pub smooth_angle: SmoothAngle,
    /// Also render flat at the same settings (for the table's increase over flat).
    pub baseline: bool,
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
    /// Loading the mesh, preparing it with the method and building its BVH.
    Prepare,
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
    /// The full render finished; `normal_err_mean_deg` is set where the mesh has an analytic
    /// surface; `prepared` is false when a kept session had the mesh prepared already (the
    /// record's preparation and build times are then those of that earlier request).
    Finished {
        id: u64,
        frame: Frame,
        record: RunRecord,
        normal_err_mean_deg: Option<f64>,
        prepared: bool,
        /// From the job's start to its end: what the user waited.
        elapsed: Duration,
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
    let mut sessions = Sessions::default();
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
        run_job(&req, &mut sessions, &cancel, sink, gate);
        shared.lock().running = None;
    }
}

/// The sessions the worker keeps between requests: the method's and flat's (the
/// baseline), so an orbit, a resize or a switch of the effects renders again without
/// preparing the mesh or building its BVH again. Two at most, the older dropped first.
#[derive(Default)]
pub struct Sessions {
    kept: Vec<Kept>,
    /// Sessions built so far.
    builds: u64,
}

struct Kept {
    mesh: Arc<PolyMesh>,
    method: Method,
    smooth_angle: SmoothAngle,
    session: Session,
}

impl Sessions {
    /// How many sessions are kept at most.
    const KEEP: usize = 2;

    /// The session of `method` on `mesh`; `build` is called (and the session built) only
    /// when none is kept.
    fn get(
        &mut self,
        mesh: &Arc<PolyMesh>,
        method: Method,
        smooth_angle: SmoothAngle,
        build: impl FnOnce(),
    ) -> Result<&mut Session> {
        let found = self.kept.iter().position(|k| {
            Arc::ptr_eq(&k.mesh, mesh) && k.method == method && k.smooth_angle == smooth_angle
        });
        let kept = match found {
            Some(i) => self.kept.remove(i),
            None => {
                build();
                self.builds += 1;
                // Drop what goes before building, so two old sessions and the new one
                // are never held at once.
                self.kept.truncate(Self::KEEP - 1);
                Kept {
                    mesh: Arc::clone(mesh),
                    method,
                    smooth_angle,
                    session: Session::with_smooth_angle(
                        mesh,
                        method,
                        smooth_angle,
                        AccelKind::Bvh,
                        0,
                    )?,
                }
            }
        };
        self.kept.insert(0, kept);
        Ok(&mut self.kept[0].session)
    }

    /// How many sessions were built (each a preparation and a BVH build).
    pub fn builds(&self) -> u64 {
        self.builds
    }
}

/// Run one request to its end: load the mesh if needed, prepare it (unless a kept
/// session has it), coarse preview, flat baseline if asked, the full render, then the
/// error against the analytic surface. Sends every step through `send`; waits at `gate`
/// (if any) after its first progress event.
pub fn run_job(
    req: &Request,
    sessions: &mut Sessions,
    cancel: &AtomicBool,
    send: &(dyn Fn(Event) + Sync),
    gate: Option<&Gate>,
) {
    let id = req.id;
    let start = Instant::now();
    let stopped = || cancel.load(Ordering::Relaxed);
    let progress = |stage, done, total, rays_per_second| {
        send(Event::Progress {
            id,
            stage,
            done,
            total,
            rays_per_second,
            elapsed: start.elapsed(),
        })
    };
    let outcome = (|| -> Result<Option<Event>> {
        progress(Stage::Prepare, 0, 0, 0.0);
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
        let file = scene(&mesh, &req.orbit, &req.effects);
        let mut prepared = false;
        let session = sessions.get(&mesh, req.method, req.smooth_angle, || {
            prepared = true;
            progress(Stage::Prepare, 0, 0, 0.0);
        })?;
        let (w, h) = req.size;
        let coarse = session.scene(
            &file,
            Some(((w / COARSE_DIVISOR).max(1), (h / COARSE_DIVISOR).max(1))),
        )?;
        let full = session.scene(&file, Some(req.size))?;
        session.set_spp(Spp::ONE);
        let (frame, record) = render(session, &coarse, Stage::Coarse, cancel, &progress)?;
        if stopped() || record.cancelled {
            return Ok(None);
        }
        send(Event::Coarse { id, frame });
        if req.baseline && req.method != Method::Flat {
            let flat = sessions.get(&mesh, Method::Flat, req.smooth_angle, || {
                progress(Stage::Prepare, 0, 0, 0.0)
            })?;
            flat.set_spp(req.spp);
            let (_, record) = render(flat, &full, Stage::Baseline, cancel, &progress)?;
            if stopped() || record.cancelled {
                return Ok(None);
            }
            send(Event::Baseline { id, record });
        }
        let session = sessions.get(&mesh, req.method, req.smooth_angle, || {})?;
        session.set_spp(req.spp);
        let (frame, record) = render(session, &full, Stage::Full, cancel, &progress)?;
        if stopped() || record.cancelled {
            return Ok(None);
        }
        progress(Stage::Error, 0, 1, 0.0);
        let normal_err_mean_deg = match mesh.analytic {
            Some(analytic) => {
                let (g, stats) = session.gbuffer(&full, None, Some(cancel))?;
                if stopped() || stats.cancelled {
                    return Ok(None);
                }
                normal_error(&g, &full, &analytic)
            }
            None => None,
        };
        Ok(Some(Event::Finished {
            id,
            frame,
            record,
            normal_err_mean_deg,
            prepared,
            elapsed: start.elapsed(),
        }))
    })();
    send(match outcome {
        Ok(Some(done)) => done,
        Ok(None) => Event::Cancelled { id },
        Err(e) => Event::Failed { id, error: e.0 },
    });
}

/// One measured render of `scene` with a progress event as it starts and one per tile.
fn render(
    session: &Session,
    scene: &render::Scene,
    stage: Stage,
    cancel: &AtomicBool,
    progress: &(dyn Fn(Stage, usize, usize, f64) + Sync),
) -> Result<(Frame, RunRecord)> {
    progress(stage, 0, 0, 0.0);
    // The rate counts from the first finished tile.
    let first: Mutex<Option<(Instant, u64)>> = Mutex::new(None);
    let tile = |p: crate::render::Progress| {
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
        progress(stage, p.tiles_done, p.tiles_total, rate)
    };
    session
        .measured(scene, Pass::Shaded, Some(&tile), Some(cancel))
        .map(|(frame, record, _)| (frame, record))
}

/// The mean angle, in degrees, between the shading normal at each pixel's hit and the
/// true surface's normal at the closest point to that hit, over the pixels that see the
/// mesh: the accuracy experiment's `normal_err_mean_deg`. `None` when no pixel does.
fn normal_error(g: &GBuffer, scene: &render::Scene, analytic: &Analytic) -> Option<f64> {
    let rays = scene.camera.rays(g.width, g.height);
    let angles: Vec<f64> = (0..g.face.len())
        .filter(|&i| is_object(g.face[i]))
        .map(|i| hit_error(&rays, g.width, i, g.normal[i], g.depth[i], analytic).0)
        .collect();
    AngularError::from_angles(angles).map(|e| e.mean_deg)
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
            spp: Spp::ONE,
            smooth_angle: SmoothAngle::OFF,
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
        run_with(req, &mut Sessions::default())
    }

    fn run_with(req: &Request, sessions: &mut Sessions) -> Vec<Event> {
        let events = Mutex::new(Vec::new());
        run_job(
            req,
            sessions,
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
            normal_err_mean_deg,
            ..
        }) = events.last()
        else {
            panic!("no finished render: {events:?}");
        };
        assert_eq!((frame.width, frame.height), (32, 24));
        assert_eq!(record.method, "phong");
        // The 80-triangle icosphere's vertex normals are radial, so phong's normal at a hit
        // is the true normal at the closest point of the sphere: no error but rounding.
        // Flat normals of the same mesh are off by degrees.
        let err = normal_err_mean_deg.expect("the icosphere has an analytic sphere");
        let flat = run(&request(8, "flat", (32, 24)));
        let Some(Event::Finished {
            normal_err_mean_deg: Some(flat_err),
            ..
        }) = flat.last()
        else {
            panic!("no finished flat render: {flat:?}");
        };
        assert!(err < 0.01, "{err}");
        assert!((1.0..20.0).contains(flat_err), "{flat_err}");
    }

    fn finished(events: &[Event]) -> (&Frame, &RunRecord, Option<f64>, bool) {
        match events.last() {
            Some(Event::Finished {
                frame,
                record,
                normal_err_mean_deg,
                prepared,
                ..
            }) => (frame, record, *normal_err_mean_deg, *prepared),
            _ => panic!("no finished render: {events:?}"),
        }
    }

    #[test]
    fn flat_normals_of_a_fine_sphere_are_closer_than_of_a_coarse_one() {
        let err = |source: &'static str| {
            let req = Request {
                mesh: Arc::new(LazyMesh::new(move || mesh::load(source))),
                ..request(1, "flat", (24, 24))
            };
            finished(&run(&req)).2.unwrap()
        };
        assert!(err("builtin:icosphere:3") < err("builtin:icosphere:1"));
    }

    #[test]
    fn after_an_orbit_or_a_switch_back_to_flat_only_a_render_runs() {
        let preparing = |events: &[Event]| {
            events
                .iter()
                .filter(|e| {
                    matches!(
                        e,
                        Event::Progress {
                            stage: Stage::Prepare,
                            ..
                        }
                    )
                })
                .count()
        };
        let mut sessions = Sessions::default();
        let first = request(1, "phong", (32, 24));
        let events = run_with(&first, &mut sessions);
        let (_, record, _, prepared) = finished(&events);
        assert!(prepared);
        // As the job starts, then building phong and flat.
        assert_eq!(preparing(&events), 3);
        // Phong and its flat baseline.
        assert_eq!(sessions.builds(), 2);
        let orbit = Orbit {
            yaw_deg: first.orbit.yaw_deg + 15.0,
            ..first.orbit
        };
        let second = Request {
            id: 2,
            orbit,
            ..first.clone()
        };
        let events = run_with(&second, &mut sessions);
        let (_, again, _, prepared) = finished(&events);
        assert!(!prepared);
        assert_eq!(sessions.builds(), 2, "an orbit prepares nothing");
        // One preparing event as the job starts, none for a build.
        assert_eq!(preparing(&events), 1);
        // The same session: the same preparation and build, another view.
        assert_eq!(
            (again.prepare_ms, again.bvh_ms),
            (record.prepare_ms, record.bvh_ms)
        );
        assert_ne!(again.rays_shadow, record.rays_shadow);
        let back_to_flat = Request {
            id: 3,
            method: Method::Flat,
            ..second.clone()
        };
        assert!(!finished(&run_with(&back_to_flat, &mut sessions)).3);
        assert_eq!(sessions.builds(), 2, "the baseline's flat session is kept");
        let other = Request {
            id: 4,
            method: "lagrange-curve:8".parse().unwrap(),
            ..second
        };
        assert!(finished(&run_with(&other, &mut sessions)).3);
        assert_eq!(sessions.builds(), 3);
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
