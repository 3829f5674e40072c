//! lagrt's BVH against obvhs (CWBVH, PLOC builder) and tinybvh-rs on the very rays
//! `lagrt bench` traces, in one process, interleaved round by round (A B C A B C ...).
//!
//! Each round builds every structure once (timed) and traces both ray sets with it: closest
//! hit, then any hit where the crate has it. Figures are medians over rounds with their
//! spread. Round 0 also checks every tracer's closest hits against lagrt's: a ray hit by one
//! and missed by the other, or a `t` differing by more than 1e-4 relative, is a mismatch.
//!
//! Throughput is rays per CPU-second of this process (Linux schedstat, as `lagrt bench`'s
//! `mrays_per_cpu_s`): on a machine shared with other work it measures the work, where wall
//! time also measures the queue; the wall-clock median is printed beside it.

mod tracer;

use std::time::Instant;

use glam::Vec3;
use lagrt::accel::bench::{corners, rays, RayKind};
use lagrt::accel::{Counters, Ray};
use lagrt::measure::cpu_time::process_ns;
use tracer::Tracer;

const USAGE: &str = "usage: bvh-crates [--mesh SOURCE]... [--size WxH] [--rounds N]";
const RAY_SETS: [RayKind; 2] = [RayKind::Coherent, RayKind::Incoherent];
/// Relative tolerance on the closest-hit `t` against lagrt's.
const T_TOLERANCE: f32 = 1e-4;

struct Args {
    meshes: Vec<String>,
    width: u32,
    height: u32,
    rounds: usize,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        meshes: Vec::new(),
        width: 512,
        height: 512,
        rounds: 7,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value; {USAGE}"));
        match flag.as_str() {
            "--mesh" => args.meshes.push(value()?),
            "--size" => {
                let v = value()?;
                let (w, h) = v
                    .split_once('x')
                    .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
                    .filter(|&(w, h): &(u32, u32)| w > 0 && h > 0)
                    .ok_or(format!("--size '{v}': expected WxH, both positive"))?;
                (args.width, args.height) = (w, h);
            }
            "--rounds" => {
                let v = value()?;
                args.rounds = v
                    .parse()
                    .ok()
                    .filter(|&n| n > 0)
                    .ok_or(format!("--rounds '{v}': expected a positive integer"))?;
            }
            _ => return Err(format!("unknown argument '{flag}'; {USAGE}")),
        }
    }
    if args.meshes.is_empty() {
        let bunny = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/meshes/bunny.obj");
        args.meshes = vec![bunny.to_string(), "builtin:icosphere:6".to_string()];
    }
    Ok(args)
}

/// The tracers, in the order each round runs them.
const TRACERS: &[&str] = &[
    "lagrt main",
    #[cfg(feature = "speed")]
    "lagrt speed",
    "obvhs CWBVH (own Moller test)",
    "obvhs CWBVH + lagrt watertight leaf",
];

/// CPU and wall time of one timed step, seconds.
#[derive(Clone, Copy)]
struct Took {
    cpu: f64,
    wall: f64,
}

fn timed<R>(f: impl FnOnce() -> R) -> (R, Took) {
    let (cpu0, wall0) = (process_ns(), Instant::now());
    let r = f();
    let wall = wall0.elapsed().as_secs_f64();
    let cpu = match (cpu0, process_ns()) {
        (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
        _ => wall,
    };
    (r, Took { cpu, wall })
}

/// What one tracer did on one ray set in one round.
struct SetRound {
    closest: Took,
    any: Option<Took>,
    /// Closest-hit `t` per ray, infinite for a miss.
    t: Vec<f32>,
    /// Any-hit answer per ray.
    occluded: Option<Vec<bool>>,
    counters: Counters,
}

/// What one tracer did on one mesh in one round.
struct Round {
    build: Took,
    sets: Vec<SetRound>,
}

#[inline(never)]
fn closest_pass<T: Tracer>(tracer: &T, rays: &[Ray], counters: &mut Counters) -> Vec<f32> {
    rays.iter()
        .map(|r| tracer.closest(r, counters).unwrap_or(f32::INFINITY))
        .collect()
}

#[inline(never)]
fn any_pass<T: Tracer>(tracer: &T, rays: &[Ray], counters: &mut Counters) -> Option<Vec<bool>> {
    rays.iter()
        .map(|r| tracer.occluded(r, f32::INFINITY, counters))
        .collect()
}

fn run<T: Tracer>(build: impl FnOnce() -> T, sets: &[Vec<Ray>]) -> Round {
    let (tracer, build) = timed(build);
    let sets = sets
        .iter()
        .map(|rays| {
            let mut counters = Counters::default();
            let (t, closest) = timed(|| closest_pass(&tracer, rays, &mut counters));
            let (occluded, any) = timed(|| any_pass(&tracer, rays, &mut Counters::default()));
            SetRound {
                closest,
                any: occluded.is_some().then_some(any),
                t,
                occluded,
                counters,
            }
        })
        .collect();
    Round { build, sets }
}

/// Build and trace with tracer `index` of [`TRACERS`].
fn run_tracer(index: usize, tris: &[[Vec3; 3]], sets: &[Vec<Ray>]) -> Round {
    match TRACERS[index] {
        "lagrt main" => run(|| lagrt::accel::Bvh::build(tris), sets),
        #[cfg(feature = "speed")]
        "lagrt speed" => run(|| tracer::SpeedBvh::build(tris), sets),
        "obvhs CWBVH (own Moller test)" => {
            let prims: Vec<_> = tris.iter().map(tracer::obvhs_triangle).collect();
            run(|| tracer::ObvhsOwn::build(&prims), sets)
        }
        "obvhs CWBVH + lagrt watertight leaf" => run(|| tracer::ObvhsWatertight::build(tris), sets),
        other => unreachable!("tracer '{other}' has no build"),
    }
}

/// Median and range of `v`.
fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn fmt_stats(v: Vec<f64>) -> String {
    let (m, lo, hi) = stats(v);
    format!("{m:.2} [{lo:.2}-{hi:.2}]")
}

/// Mismatches of a tracer's round-0 answers against lagrt main's.
fn mismatches(reference: &SetRound, other: &SetRound) -> String {
    let mut hit_miss = 0;
    let mut t_off = 0;
    for (&a, &b) in reference.t.iter().zip(&other.t) {
        match (a.is_finite(), b.is_finite()) {
            (true, true) if (a - b).abs() > T_TOLERANCE * a.abs() => t_off += 1,
            (true, false) | (false, true) => hit_miss += 1,
            _ => {}
        }
    }
    let any = other.occluded.as_ref().map(|occ| {
        occ.iter()
            .zip(&reference.t)
            .filter(|(&o, t)| o != t.is_finite())
            .count()
    });
    match any {
        Some(n) => format!("{hit_miss} / {t_off} / {n}"),
        None => format!("{hit_miss} / {t_off} / -"),
    }
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("bvh-crates: {e}");
            std::process::exit(2);
        }
    };
    // One thread: lagrt's build would otherwise use every core rayon sees.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    let mut meshes = Vec::new();
    for source in &args.meshes {
        let mesh = match lagrt::mesh::load(source) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("bvh-crates: {source}: {e}");
                std::process::exit(1);
            }
        };
        let tris = corners(&mesh);
        if let Err(e) = lagrt::accel::Bvh::check_size(tris.len()) {
            eprintln!("bvh-crates: {source}: {e}");
            std::process::exit(1);
        }
        let sets: Vec<Vec<Ray>> = RAY_SETS
            .iter()
            .map(|&k| rays(k, &mesh.view_bounds(), args.width, args.height))
            .collect();
        meshes.push((mesh.name.clone(), tris, sets));
    }
    // rounds[r][mesh][tracer]
    let mut rounds: Vec<Vec<Vec<Round>>> = Vec::new();
    for r in 0..args.rounds {
        eprintln!("round {} of {}", r + 1, args.rounds);
        let per_mesh = meshes
            .iter()
            .map(|(_, tris, sets)| {
                (0..TRACERS.len())
                    .map(|i| pool.install(|| run_tracer(i, tris, sets)))
                    .collect()
            })
            .collect();
        // Keep the answers of round 0 only (for the checks); later rounds keep their times.
        let mut per_mesh: Vec<Vec<Round>> = per_mesh;
        if r > 0 {
            for round in per_mesh.iter_mut().flatten() {
                for s in &mut round.sets {
                    s.t = Vec::new();
                    s.occluded = None;
                }
            }
        }
        rounds.push(per_mesh);
    }
    print_tables(&args, &meshes, &rounds);
}

type MeshCase = (String, Vec<[Vec3; 3]>, Vec<Vec<Ray>>);

fn print_tables(args: &Args, meshes: &[MeshCase], rounds: &[Vec<Vec<Round>>]) {
    println!(
        "{} rounds, {}x{} rays per set, one thread; Mrays per CPU-second: median [min-max] over rounds",
        args.rounds, args.width, args.height
    );
    println!();
    println!("| mesh | tris | tracer | build ms (CPU) |");
    println!("|---|---|---|---|");
    for (m, (name, tris, _)) in meshes.iter().enumerate() {
        for (i, tracer) in TRACERS.iter().enumerate() {
            let build = rounds.iter().map(|r| r[m][i].build.cpu * 1e3).collect();
            println!(
                "| {name} | {} | {tracer} | {} |",
                tris.len(),
                fmt_stats(build)
            );
        }
    }
    println!();
    println!(
        "| mesh | rays | tracer | closest hit | vs lagrt main | closest (wall) | any hit | tri tests/ray | mismatches (hit-miss / t / any) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (m, (name, _, sets)) in meshes.iter().enumerate() {
        for (s, kind) in RAY_SETS.iter().enumerate() {
            let n = sets[s].len() as f64;
            let rate = |took: Took| n / took.cpu.max(1e-9) * 1e-6;
            let closest_of = |i: usize| -> Vec<f64> {
                rounds
                    .iter()
                    .map(|r| rate(r[m][i].sets[s].closest))
                    .collect()
            };
            let (reference, _, _) = stats(closest_of(0));
            for (i, tracer) in TRACERS.iter().enumerate() {
                let closest = closest_of(i);
                let (median, _, _) = stats(closest.clone());
                let wall = rounds
                    .iter()
                    .map(|r| n / r[m][i].sets[s].closest.wall.max(1e-9) * 1e-6)
                    .collect();
                let any: Option<Vec<f64>> = rounds
                    .iter()
                    .map(|r| r[m][i].sets[s].any.map(rate))
                    .collect();
                let first = &rounds[0][m][i].sets[s];
                let tri_tests = first.counters.triangle_tests as f64 / n;
                println!(
                    "| {name} | {} | {tracer} | {} | {:.2}x | {:.2} | {} | {} | {} |",
                    match kind {
                        RayKind::Coherent => "coherent",
                        RayKind::Incoherent => "incoherent",
                    },
                    fmt_stats(closest),
                    median / reference,
                    stats(wall).0,
                    any.map_or("-".to_string(), fmt_stats),
                    if tri_tests > 0.0 {
                        format!("{tri_tests:.2}")
                    } else {
                        "-".to_string()
                    },
                    mismatches(&rounds[0][m][0].sets[s], first),
                );
            }
        }
    }
}
