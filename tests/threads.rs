//! Thread determinism: a frame is the same, bit for bit, and casts the same rays whatever
//! the number of worker threads, with reflections, shadows and the paper's method.

use lagrt::flow::{self, RunConfig, RunOutput};
use lagrt::mesh;
use lagrt::render::SceneFile;

/// A mirror sphere-ish mesh over a mirror ground: primary, shadow and reflection rays.
const SCENE: &str = "max_depth = 3\n[material]\nreflectivity = 0.4\n[ground]\nreflectivity = 0.3\n";

fn run(mesh: &mesh::PolyMesh, method: &str, threads: usize) -> RunOutput {
    let cfg = RunConfig {
        method: Some(method.parse().unwrap()),
        scene: SceneFile::parse(SCENE).unwrap(),
        size: Some((40, 32)),
        threads,
        ..Default::default()
    };
    flow::run(mesh, &cfg, None, None).unwrap_or_else(|e| panic!("{method}: {e}"))
}

#[test]
fn frames_and_ray_counts_do_not_depend_on_the_thread_count() {
    let m = mesh::load("builtin:icosphere:2").unwrap();
    for method in ["lagrange-curve:16", "phong"] {
        let one = run(&m, method, 1);
        let (f, r) = (&one.frame, &one.record);
        assert_eq!(r.threads, 1);
        assert!(
            r.rays_reflection > 0 && r.rays_shadow > 0,
            "{method}: {r:?}"
        );
        assert!(
            f.face.contains(&lagrt::render::GROUND_FACE),
            "the ground is seen"
        );
        let bits = |o: &RunOutput| -> Vec<[u32; 3]> {
            o.frame
                .rgb
                .iter()
                .map(|c| c.to_array().map(f32::to_bits))
                .collect()
        };
        // 0 is all cores; 3 splits the rows unevenly on any machine.
        for threads in [2, 3, 0] {
            let other = run(&m, method, threads);
            let o = &other.record;
            assert!(threads == 0 || o.threads == threads, "{method}: {o:?}");
            assert_eq!(bits(&one), bits(&other), "{method}: {threads} threads");
            assert_eq!(f.face, other.frame.face, "{method}: {threads} threads");
            let counts = |r: &flow::RunRecord| {
                (
                    r.rays_primary,
                    r.rays_shadow,
                    r.rays_reflection,
                    r.triangle_tests,
                    r.box_tests,
                    r.nonfinite_samples,
                )
            };
            assert_eq!(counts(r), counts(o), "{method}: {threads} threads");
        }
    }
}

/// How the threads spent a render is measured inside it: their time on bands is at most
/// the workers' time (`threads * render_ms`), most of it for one thread (which runs every
/// band back to back), and the CPU time they ran there at most that wall time.
#[test]
fn thread_use_stays_within_the_render() {
    let m = mesh::load("builtin:icosphere:3").unwrap();
    for threads in [1, 2] {
        let o = run(&m, "phong", threads);
        let (u, r) = (&o.thread_use, &o.record);
        let on_bands = u.on_bands(r.threads, r.render_ms).unwrap();
        assert!(
            u.band_ms > 0.0 && on_bands <= 1.0 && (threads > 1 || on_bands > 0.5),
            "{threads}: {u:?} in {} ms",
            r.render_ms
        );
        #[cfg(unix)]
        {
            let cpu = u.band_cpu_ms.unwrap();
            assert!(
                cpu > 0.0 && u.on_cpu().unwrap() <= 1.0 + 1e-3,
                "{threads}: {u:?} in {} ms",
                r.render_ms
            );
        }
    }
}
