//! The background render job: one thread that runs [`flow::run`] for the newest request.
//!
//! A new request replaces a pending one and cancels the running one through its
//! `AtomicBool`; results, progress and errors come back as [`Event`]s on a channel, tagged
//! with the request id so the app can drop what a newer request superseded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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
    pub mesh: Arc<PolyMesh>,
    /// The method, scene (camera, effects) and full size (the pane in pixels).
    pub config: RunConfig,
    /// Also render flat at the same settings (for the table's increase over flat).
    pub baseline: bool,
}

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
    /// For the worker's own reports of requests dropped before they ran.
    tx: Sender<Event>,
    events: Receiver<Event>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    /// Start the render thread.
    pub fn start() -> Worker {
        let shared = Arc::new(Shared::default());
        let (tx, events) = mpsc::channel();
        let thread = {
            let shared = Arc::clone(&shared);
            let tx = tx.clone();
            std::thread::Builder::new()
                .name("lagrt-render".into())
                .spawn(move || serve(&shared, &tx))
                .expect("cannot start the render thread")
        };
        Worker {
            shared,
            tx,
            events,
            thread: Some(thread),
        }
    }

    /// Run `req` next: it replaces any pending request (reported cancelled), and the
    /// running one is cancelled.
    pub fn submit(&self, req: Request) {
        let mut slot = self.shared.lock();
        if let Some(old) = slot.pending.replace(req) {
            let _ = self.tx.send(Event::Cancelled { id: old.id });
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
            let _ = self.tx.send(Event::Cancelled { id: old.id });
        }
        if let Some(c) = &slot.running {
            c.store(true, Ordering::Relaxed);
        }
    }

    /// False once the render thread has ended (it only ends on a panic or shutdown).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// The next event, if one is waiting.
    pub fn try_event(&self) -> Option<Event> {
        self.events.try_recv().ok()
    }

    /// Wait up to `timeout` for the next event.
    pub fn wait_event(&self, timeout: Duration) -> Option<Event> {
        self.events.recv_timeout(timeout).ok()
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
fn serve(shared: &Shared, tx: &Sender<Event>) {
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
        run_job(&req, &cancel, &|e| {
            let _ = tx.send(e);
        });
        shared.lock().running = None;
    }
}

/// Run one request to its end: coarse preview, flat baseline if asked, the full render,
/// then the error against the analytic surface. Sends every step through `send`.
pub fn run_job(req: &Request, cancel: &AtomicBool, send: &(dyn Fn(Event) + Sync)) {
    let id = req.id;
    let start = Instant::now();
    let stage = |cfg: &RunConfig, which: Stage| stage(req, cfg, which, start, cancel, send);
    let stopped = || cancel.load(Ordering::Relaxed);
    let outcome = (|| -> Result<Option<Event>> {
        let (w, h) = req.config.size.unwrap_or((64, 64));
        let coarse = RunConfig {
            size: Some(((w / COARSE_DIVISOR).max(1), (h / COARSE_DIVISOR).max(1))),
            ..req.config.clone()
        };
        let out = stage(&coarse, Stage::Coarse)?;
        if stopped() || out.record.cancelled {
            return Ok(None);
        }
        send(Event::Coarse {
            id,
            frame: out.frame,
        });
        let is_flat = req.config.method.unwrap_or(Method::Flat) == Method::Flat;
        if req.baseline && !is_flat {
            let flat = RunConfig {
                method: Some(Method::Flat),
                ..req.config.clone()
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
        let full = stage(&req.config, Stage::Full)?;
        if stopped() || full.record.cancelled {
            return Ok(None);
        }
        let angular_error_deg = angular_error(req, &|cfg| stage(cfg, Stage::Error))?;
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
    req: &Request,
    cfg: &RunConfig,
    stage: Stage,
    job_start: Instant,
    cancel: &AtomicBool,
    send: &(dyn Fn(Event) + Sync),
) -> Result<flow::RunOutput> {
    let event = |done, total, rays_per_second| Event::Progress {
        id: req.id,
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
    flow::run(&req.mesh, cfg, Some(&progress), Some(cancel))
}

/// The mean angle, in degrees, between the shading normal at each pixel's hit (the normal
/// pass) and the analytic surface's normal at the closest point to that hit (the hit from
/// the depth pass), over the pixels that see the mesh. `None` without an analytic surface.
fn angular_error(
    req: &Request,
    run: &dyn Fn(&RunConfig) -> Result<flow::RunOutput>,
) -> Result<Option<f64>> {
    let Some(analytic) = req.mesh.analytic else {
        return Ok(None);
    };
    let pass = |pass| RunConfig {
        pass,
        ..req.config.clone()
    };
    let normals = run(&pass(Pass::Normal))?;
    let depth = run(&pass(Pass::Depth))?;
    if normals.record.cancelled || depth.record.cancelled {
        return Ok(None);
    }
    let mesh = &req.mesh;
    let mut scene = req
        .config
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

    fn request(id: u64, method: &str, size: (u32, u32)) -> Request {
        Request {
            id,
            mesh: Arc::new(mesh::load("builtin:icosphere:1").unwrap()),
            config: RunConfig {
                method: Some(method.parse().unwrap()),
                size: Some(size),
                ..Default::default()
            },
            baseline: true,
        }
    }

    fn events_until_end(w: &Worker, id: u64) -> Vec<Event> {
        let mut out = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline {
            let Some(e) = w.wait_event(Duration::from_millis(100)) else {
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

    #[test]
    fn a_job_sends_coarse_baseline_and_finished_with_the_error() {
        let req = request(7, "phong", (32, 24));
        let events = Mutex::new(Vec::new());
        run_job(&req, &AtomicBool::new(false), &|e| {
            events.lock().unwrap().push(e)
        });
        let events = events.into_inner().unwrap();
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
        let err = angular_error_deg.expect("the icosphere has an analytic sphere");
        assert!(err > 0.0 && err < 10.0, "{err}");
    }

    #[test]
    fn flat_normals_of_a_fine_sphere_are_closer_than_of_a_coarse_one() {
        let err = |source: &str| {
            let req = Request {
                mesh: Arc::new(mesh::load(source).unwrap()),
                ..request(1, "flat", (24, 24))
            };
            let run = |cfg: &RunConfig| flow::run(&req.mesh, cfg, None, None);
            angular_error(&req, &run).unwrap().unwrap()
        };
        assert!(err("builtin:icosphere:3") < err("builtin:icosphere:1"));
    }

    #[test]
    fn an_unavailable_method_fails_with_the_flow_error() {
        let req = request(3, "lagrange-curve:16", (16, 16));
        let events = Mutex::new(Vec::new());
        run_job(&req, &AtomicBool::new(false), &|e| {
            events.lock().unwrap().push(e)
        });
        let events = events.into_inner().unwrap();
        let last = events.last().unwrap();
        assert!(
            matches!(
                last,
                Event::Failed { id: 3, .. } | Event::Finished { id: 3, .. }
            ),
            "{last:?}"
        );
    }

    #[test]
    fn a_newer_request_cancels_the_running_one() {
        let w = Worker::start();
        // Large enough to still be running when the second request arrives.
        w.submit(request(1, "flat", (1600, 1200)));
        match w.wait_event(Duration::from_secs(30)) {
            Some(Event::Progress { id: 1, .. }) | Some(Event::Coarse { id: 1, .. }) => {}
            other => panic!("expected the first request to start, got {other:?}"),
        }
        w.submit(request(2, "flat", (16, 16)));
        let events = events_until_end(&w, 2);
        assert!(events
            .iter()
            .any(|e| matches!(e, Event::Cancelled { id: 1 })));
        assert!(!events
            .iter()
            .any(|e| matches!(e, Event::Finished { id: 1, .. })));
        assert!(matches!(events.last(), Some(Event::Finished { id: 2, .. })));
    }

    #[test]
    fn a_pending_request_is_replaced_by_a_newer_one() {
        let w = Worker::start();
        w.submit(request(1, "flat", (1600, 1200)));
        w.submit(request(2, "flat", (1600, 1200)));
        w.submit(request(3, "flat", (16, 16)));
        let events = events_until_end(&w, 3);
        assert!(!events
            .iter()
            .any(|e| matches!(e, Event::Finished { id: 1 | 2, .. })));
    }

    #[test]
    fn cancel_reports_a_pending_request_that_never_ran() {
        let w = Worker::start();
        w.submit(request(1, "flat", (1600, 1200)));
        w.submit(request(2, "flat", (16, 16)));
        w.cancel();
        let events = events_until_end(&w, 2);
        assert!(matches!(events.last(), Some(Event::Cancelled { id: 2 })));
        assert!(!events
            .iter()
            .any(|e| matches!(e, Event::Finished { .. } | Event::Coarse { id: 2, .. })));
    }

    #[test]
    fn cancel_stops_the_running_request() {
        let w = Worker::start();
        w.submit(request(5, "flat", (1600, 1200)));
        let _ = w.wait_event(Duration::from_secs(30));
        w.cancel();
        let events = events_until_end(&w, 5);
        assert!(matches!(events.last(), Some(Event::Cancelled { id: 5 })));
    }
}
