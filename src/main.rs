//! The `lagrt` command line: argument parsing only; every command calls the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use lagrt::accel::bench::{self, BenchConfig, RayKind, RaySource};
use lagrt::accel::bvh::Kernel;
use lagrt::experiment::{self, Event, Shard};
use lagrt::flow::{self, AccelKind, RunConfig};
use lagrt::measure::alloc::CountingAlloc;
use lagrt::mesh::topology::EdgeMap;
use lagrt::method::Method;
use lagrt::render::{image_io, Pass, SceneFile, Spp, ThreadUse};
use lagrt::smoothing::crease::Creases;
use lagrt::smoothing::{subdivision, SmoothAngle};
use lagrt::{mesh, Error, Result};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[derive(Parser)]
#[command(
    name = "lagrt",
    version,
    about = "A terminal workbench for smooth-shading research in ray tracing"
)]
struct Cli {
    /// Without a command, the workbench TUI opens.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Clone, Copy, ValueEnum)]
enum PreviewArg {
    /// What the terminal answers it can show (sixel, kitty, iTerm2), else half blocks.
    Auto,
    /// Two pixels per cell with the upper half block.
    Halfblocks,
    /// Sixel graphics (xterm -ti vt340, foot, WezTerm, mlterm).
    Sixel,
    /// The kitty graphics protocol (kitty, Ghostty, Konsole).
    Kitty,
    /// iTerm2's inline images (iTerm2, WezTerm).
    Iterm2,
}

#[derive(Clone, Copy, ValueEnum)]
enum StatsFormat {
    Json,
}

#[derive(Clone, Copy, ValueEnum)]
enum AccelArg {
    Bvh,
    BruteForce,
}

#[derive(Subcommand)]
enum Command {
    /// Render a mesh with a shading method to PNG (sRGB) or EXR (linear).
    Render {
        /// An OBJ file or builtin:NAME[:PARAMS] (see `lagrt info --list`).
        mesh: String,
        #[arg(long, short, default_value = "flat", help = lagrt::method::SYNTAX)]
        method: Method,
        /// A scene file (TOML); defaults fit the mesh in view with one light.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Image size as WxH (overrides the scene).
        #[arg(long, value_parser = parse_size)]
        size: Option<(u32, u32)>,
        /// Worker threads (0: all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output image; .exr writes linear floats.
        #[arg(long, short, default_value = "render.png")]
        out: PathBuf,
        /// Print run statistics on stdout.
        #[arg(long)]
        stats: Option<StatsFormat>,
        /// Write a debug pass instead of the shaded image: normal, geometric-normal, depth, face-id.
        #[arg(long)]
        aov: Option<Pass>,
        /// Acceleration: bvh, or brute-force (every ray against every face, as the paper).
        #[arg(long, value_enum, default_value = "bvh")]
        accel: AccelArg,
        /// Samples per pixel (1..=64): stratified jitter inside each pixel, anti-aliasing
        /// the shaded image (debug passes stay one ray per pixel centre).
        #[arg(long, default_value = "1")]
        spp: Spp,
        /// Smooth by angle, degrees (0..=180; 0 = off, the paper's rule): edges sharper
        /// than this split the vertex normals and are creases for subdivision.
        #[arg(long, default_value = "0")]
        smooth_angle: SmoothAngle,
    },
    /// Subdivide a mesh and write it as OBJ (polygons kept, world coordinates).
    Subdivide {
        /// An OBJ file or builtin:NAME[:PARAMS].
        mesh: String,
        /// simple:N, catmull-clark:N, loop:N, or lagrange-surface:N[:ALPHA] (the curved
        /// patches, each tessellated N times into 4^N triangles).
        #[arg(long, short)]
        method: String,
        /// Output OBJ file.
        #[arg(long, short)]
        out: PathBuf,
        /// Smooth by angle, degrees (0..=180; 0 = off): edges sharper than this stay
        /// sharp creases through every level (and split the patches' vertex normals).
        #[arg(long, default_value = "0")]
        smooth_angle: SmoothAngle,
    },
    /// Measure closest-hit ray throughput of the BVH (no shading) and its build time.
    Bench {
        /// An OBJ file or builtin:NAME[:PARAMS].
        mesh: String,
        /// Ray set: coherent (one per pixel of the fitted camera), incoherent (sphere to box),
        /// or packet (the coherent set traced as 4x4-tile packets).
        #[arg(long, default_value = "coherent")]
        rays: RayKind,
        /// Trace the rays of this file instead: little-endian f32, 6 per ray (origin xyz,
        /// direction xyz), as ../shared/bench/side_by_side.py writes them.
        #[arg(long, conflicts_with_all = ["rays", "size"])]
        rays_file: Option<PathBuf>,
        /// Rays as WxH.
        #[arg(long, value_parser = parse_size, default_value = "1024x1024")]
        size: (u32, u32),
        /// Worker threads (0: all cores).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Print the measurements as one JSON object on stdout.
        #[arg(long)]
        stats: Option<StatsFormat>,
        /// Traversal kernel: baseline, avx2 or avx512 (default: the widest this CPU runs).
        #[arg(long)]
        kernel: Option<Kernel>,
    },
    /// Run experiments: `experiment FILE.toml`, `experiment all` (every file in
    /// experiments/ into results/<stem>/), `experiment merge DIR... --out DIR`, or
    /// `experiment compare COMMITTED RERUN` (how well a rerun reproduces the time table).
    Experiment {
        /// An experiment file (TOML), `all`, `merge` or `compare`.
        target: String,
        /// With `merge`: the result folders of the shards to join; with `compare`: the
        /// committed folder and the rerun's.
        dirs: Vec<PathBuf>,
        /// Output folder (default results/<file stem>; required for merge).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run every N-th job starting at the K-th, as K/N (for job arrays).
        #[arg(long)]
        shard: Option<Shard>,
    },
    /// Measure one run of one job of an experiment in this process and print its record:
    /// reads the job as JSON on stdin (what `lagrt experiment` sends each run's process).
    Measure,
    /// The workbench: pick a mesh and a method, watch it render, compare, export.
    Tui {
        /// Directories to list OBJ files from, besides assets/meshes.
        dirs: Vec<PathBuf>,
        /// Where `e` writes session tables (default: results).
        #[arg(long)]
        out: Option<PathBuf>,
        /// How the preview is drawn.
        #[arg(long, value_enum, default_value = "auto")]
        preview: PreviewArg,
    },
    /// Print a mesh's validation report.
    Info {
        /// An OBJ file or builtin:NAME[:PARAMS].
        mesh: Option<String>,
        /// List the built-in primitives.
        #[arg(long)]
        list: bool,
    },
}

/// `WxH` for `--size`, under the same caps as a scene file's `width` and `height`.
fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("size '{s}' must be WxH, for example 512x512"))?;
    let p = |v: &str| {
        v.parse::<u32>()
            .map_err(|_| format!("size '{s}': '{v}' is not a whole number"))
    };
    let (w, h) = (p(w)?, p(h)?);
    lagrt::render::scene::check_image_size(w, h).map_err(|e| format!("size {e}"))?;
    Ok((w, h))
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print as clap writes them.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!("lagrt: {}", one_line(&e));
            return ExitCode::from(e.exit_code() as u8);
        }
    };
    let command = cli.command.unwrap_or(Command::Tui {
        dirs: Vec::new(),
        out: None,
        preview: PreviewArg::Auto,
    });
    match run(command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lagrt: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A clap error as one line like every other error: its message (the lines before the
/// first blank one, without clap's `error: `) and the usage of the command.
fn one_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let joined = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut paragraphs = text.split("\n\n");
    let message = paragraphs.next().unwrap_or_default();
    let mut line = joined(message.strip_prefix("error: ").unwrap_or(message));
    if let Some(usage) = paragraphs.find_map(|p| p.trim().strip_prefix("Usage: ")) {
        line.push_str(&format!(" (usage: {})", joined(usage)));
    }
    line
}

/// How the render's threads spent it, for the summary line: ` (2 threads on bands 99 % of
/// the render, on a CPU 71 % of that)`.
fn thread_use_note(u: &ThreadUse, threads: usize, render_ms: f64) -> String {
    let Some(on_bands) = u.on_bands(threads, render_ms) else {
        return String::new();
    };
    let plural = if threads == 1 { "" } else { "s" };
    let running = u
        .on_cpu()
        .map(|r| format!(", on a CPU {:.0} % of that", 100.0 * r))
        .unwrap_or_default();
    format!(
        " ({threads} thread{plural} on bands {:.0} % of the render{running})",
        100.0 * on_bands
    )
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Render {
            mesh,
            method,
            scene,
            size,
            threads,
            out,
            stats,
            aov,
            accel,
            spp,
            smooth_angle,
        } => {
            let mesh = mesh::load(&mesh)?;
            let scene = match scene {
                Some(path) => SceneFile::load(&path)?,
                None => SceneFile::default(),
            };
            let pass = aov.unwrap_or_default();
            let cfg = RunConfig {
                method: Some(method),
                scene,
                size,
                threads,
                pass,
                accel: match accel {
                    AccelArg::Bvh => AccelKind::Bvh,
                    AccelArg::BruteForce => AccelKind::BruteForce,
                },
                spp,
                smooth_angle,
            };
            let output = flow::run(&mesh, &cfg, None, None)?;
            image_io::write(&output.frame, pass, &out)?;
            let r = &output.record;
            if stats.is_some() {
                let json = serde_json::to_string(r).map_err(|e| Error::new(e.to_string()))?;
                println!("{json}");
            }
            eprintln!(
                "wrote {}: {}x{} {} {}, {} faces, {} triangles; prepare {:.1} ms, bvh {:.1} ms, render {:.1} ms{}",
                out.display(),
                r.width,
                r.height,
                r.mesh,
                r.method,
                r.faces,
                r.triangles,
                r.prepare_ms,
                r.bvh_ms,
                r.render_ms,
                thread_use_note(&output.thread_use, r.threads, r.render_ms)
            );
            Ok(())
        }
        Command::Subdivide {
            mesh,
            method,
            out,
            smooth_angle,
        } => {
            if let Some(params) = method.strip_prefix("lagrange-surface:") {
                return tessellate_patches(&mesh, params, smooth_angle, &out);
            }
            let method: Method = method.parse()?;
            let Method::Subdivide {
                scheme,
                levels,
                smooth: false,
            } = method
            else {
                return Err(Error::new(format!(
                    "subdivide: method '{method}' is not a subdivision (expected simple:N, \
                     catmull-clark:N, loop:N or lagrange-surface:N[:ALPHA], without +phong: \
                     shading is not geometry)"
                )));
            };
            let mesh = mesh::load(&mesh)?;
            let creases = Creases::by_angle(&mesh, &EdgeMap::new(&mesh), smooth_angle);
            let (sub, _) = subdivision::subdivide_creased(&mesh, scheme, levels, creases)?;
            mesh::obj::write(&sub, &out)?;
            let creased = if smooth_angle.is_off() {
                String::new()
            } else {
                format!(", edges over {smooth_angle} degrees kept sharp")
            };
            eprintln!(
                "wrote {}: {} {method}{creased}, {} vertices, {} faces",
                out.display(),
                mesh.name,
                sub.positions.len(),
                sub.face_count()
            );
            Ok(())
        }
        Command::Bench {
            mesh,
            rays,
            rays_file,
            size,
            threads,
            stats,
            kernel,
        } => {
            let mesh = mesh::load(&mesh)?;
            let cfg = BenchConfig {
                rays: rays_file.map_or(RaySource::Set(rays), RaySource::File),
                width: size.0,
                height: size.1,
                threads,
                kernel,
            };
            let r = bench::run(&mesh, &cfg)?;
            if stats.is_some() {
                let json = serde_json::to_string(&r).map_err(|e| Error::new(e.to_string()))?;
                println!("{json}");
            } else {
                let set = match (&r.rays_file, r.width, r.height) {
                    (Some(file), ..) => format!("rays from {file}"),
                    (None, Some(w), Some(h)) => format!("{} rays ({w}x{h})", r.ray_set),
                    _ => format!("{} rays", r.ray_set),
                };
                println!(
                    "{}: {} triangles, {} {set}, {} thread(s)",
                    r.mesh, r.triangles, r.rays, r.threads
                );
                println!(
                    "  {:.2} Mrays/s (median of {}; {:.2} per CPU-second per thread), {} hits, {:.1} box and {:.1} triangle tests per ray",
                    r.mrays_per_s,
                    bench::RUNS,
                    r.mrays_per_cpu_s,
                    r.hits,
                    r.box_tests_per_ray,
                    r.triangle_tests_per_ray
                );
                println!(
                    "  BVH build {:.2} ms ({:.2} ms CPU), {} nodes, {} kernel",
                    r.bvh_build_ms, r.bvh_build_cpu_ms, r.bvh_nodes, r.kernel
                );
            }
            Ok(())
        }
        Command::Experiment {
            target,
            dirs,
            out,
            shard,
        } => run_experiments(&target, &dirs, out, shard),
        Command::Measure => {
            let mut text = String::new();
            std::io::Read::read_to_string(&mut std::io::stdin(), &mut text)
                .map_err(|e| Error::new(format!("measure: cannot read stdin: {e}")))?;
            let job: experiment::process::MeasureJob = serde_json::from_str(&text)
                .map_err(|e| Error::new(format!("measure: stdin is not a job: {e}")))?;
            let m = experiment::process::measure(&job)?;
            let json = serde_json::to_string(&m).map_err(|e| Error::new(e.to_string()))?;
            println!("{json}");
            Ok(())
        }
        Command::Tui { dirs, out, preview } => {
            use lagrt::tui::graphics::PreviewMode;
            let preview = match preview {
                PreviewArg::Auto => PreviewMode::Auto,
                PreviewArg::Halfblocks => PreviewMode::Halfblocks,
                PreviewArg::Sixel => PreviewMode::Sixel,
                PreviewArg::Kitty => PreviewMode::Kitty,
                PreviewArg::Iterm2 => PreviewMode::Iterm2,
            };
            lagrt::tui::run(lagrt::tui::Options { dirs, out, preview })
        }
        Command::Info { mesh, list } => {
            if list || mesh.is_none() {
                println!("built-in meshes (builtin:NAME[:PARAMS]):");
                for (name, what) in mesh::primitives::CATALOGUE {
                    println!("  builtin:{name:<16} {what}");
                }
            }
            if let Some(m) = mesh {
                // Large files take seconds: show how far the reading is on a terminal.
                let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
                let mut shown = false;
                let m = mesh::load_with_progress(&m, &mut |done, total| {
                    if tty && total > 0 {
                        eprint!("\rreading {m}: {:>3} %", done * 100 / total);
                        shown = true;
                    }
                })?;
                if shown {
                    eprintln!();
                }
                println!("{}", mesh::validate::report(&m));
                for w in &m.warnings {
                    println!("warning: {w}");
                }
            }
            Ok(())
        }
    }
}

/// `lagrt experiment ...`: a file, `all`, or `merge`.
fn run_experiments(
    target: &str,
    dirs: &[PathBuf],
    out: Option<PathBuf>,
    shard: Option<Shard>,
) -> Result<()> {
    if target == "merge" {
        let out =
            out.ok_or_else(|| Error::new("experiment merge: name the output with --out DIR"))?;
        if shard.is_some() {
            return Err(Error::new(
                "experiment merge: --shard applies to runs, not merges",
            ));
        }
        let files = experiment::merge(dirs, &out)?;
        eprintln!(
            "merged {} folder(s) into {}: {} files",
            dirs.len(),
            out.display(),
            files.len()
        );
        return Ok(());
    }
    if target == "compare" {
        let [committed, rerun] = dirs else {
            return Err(Error::new(
                "experiment compare: name two result folders: COMMITTED RERUN",
            ));
        };
        let s = experiment::stability::compare(committed, rerun)?;
        println!("{s}");
        return Ok(());
    }
    if !dirs.is_empty() {
        return Err(Error::new(format!(
            "experiment {target}: unexpected extra arguments (only merge and compare take \
             folders)"
        )));
    }
    let files: Vec<PathBuf> = if target == "all" {
        if out.is_some() {
            return Err(Error::new(
                "experiment all writes results/<stem>/ per file; --out applies to one file",
            ));
        }
        let mut v: Vec<PathBuf> = std::fs::read_dir("experiments")
            .map_err(|e| Error::new(format!("experiments/: {e} (run from the repository root)")))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        v.sort();
        v
    } else {
        vec![PathBuf::from(target)]
    };
    // Check every file before running any, so a typo in the last does not waste the first.
    let exps = files
        .iter()
        .map(|f| experiment::Experiment::load(f))
        .collect::<Result<Vec<_>>>()?;
    let mut failures = Vec::new();
    for e in &exps {
        let dest = out
            .clone()
            .unwrap_or_else(|| experiment::runner::default_out_dir(e));
        eprintln!("experiment {} -> {}", e.stem, dest.display());
        let printer = Printer::new();
        let progress = |ev: &Event| printer.print(ev);
        let summary = experiment::run(
            e,
            &experiment::RunOptions {
                out_dir: Some(dest),
                shard,
                progress: Some(&progress),
                cancel: None,
                exe: None,
            },
        )?;
        eprintln!(
            "experiment {}: {} jobs run, {} already done, {} over a face limit, {} failed",
            e.stem,
            summary.ran,
            summary.already_done,
            summary.limited,
            summary.failures.len()
        );
        failures.extend(summary.failures.iter().map(|f| format!("{}: {f}", e.stem)));
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(Error::new(format!(
            "{} job(s) failed (their tables have gaps; rerun to retry them): {}",
            failures.len(),
            failures.join("; ")
        )))
    }
}

/// Progress lines on stderr: a line rewritten in place per run on a terminal, one plain
/// line per finished job when piped.
struct Printer {
    tty: bool,
}

impl Printer {
    fn new() -> Printer {
        use std::io::IsTerminal;
        Printer {
            tty: std::io::stderr().is_terminal(),
        }
    }

    fn print(&self, ev: &Event) {
        use std::io::Write;
        let eta = |s: Option<f64>| match s {
            Some(s) if s.is_finite() => {
                let s = s.round() as u64;
                format!("ETA {}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
            }
            _ => "ETA --".into(),
        };
        let mut err = std::io::stderr().lock();
        let clear = if self.tty { "\r\x1b[2K" } else { "" };
        let _ = match ev {
            Event::Start { jobs, done } => writeln!(err, "{jobs} jobs, {done} already in runs.csv"),
            Event::Run {
                job,
                jobs,
                label,
                run,
                runs,
                warmup,
                total_ms,
                eta_s,
            } if self.tty => write!(
                err,
                "{clear}[{job}/{jobs}] {label}: run {run}/{runs}{} {total_ms:.1} ms  {}",
                if *warmup { " (warm-up)" } else { "" },
                eta(*eta_s)
            ),
            Event::Run { .. } => Ok(()),
            Event::JobDone {
                job,
                jobs,
                label,
                median_total_ms,
                elapsed_s,
                eta_s,
            } => writeln!(
                err,
                "{clear}[{job}/{jobs}] {label}: done, median total {median_total_ms:.2} ms; elapsed {:.0} s, {}",
                elapsed_s,
                eta(*eta_s)
            ),
            Event::Skipped {
                job,
                jobs,
                label,
                why,
            } => writeln!(err, "{clear}[{job}/{jobs}] {label}: skipped ({why})"),
            Event::Failed {
                job,
                jobs,
                label,
                error,
            } => writeln!(err, "{clear}[{job}/{jobs}] {label}: FAILED: {error}"),
            Event::Wrote { files } => writeln!(err, "{clear}wrote {} files", files.len()),
        };
        let _ = err.flush();
    }
}

/// `lagrt subdivide --method lagrange-surface:N[:ALPHA]`: the `lagrange-surface` patches of
/// `mesh` tessellated `N` times, written as OBJ.
fn tessellate_patches(
    mesh: &str,
    params: &str,
    smooth_angle: SmoothAngle,
    out: &std::path::Path,
) -> Result<()> {
    let bad = |why: String| {
        Error::new(format!(
            "subdivide: method 'lagrange-surface:{params}': {why} (expected \
             lagrange-surface:N[:ALPHA], N in 1..=6)"
        ))
    };
    let (levels, alpha) = params.split_once(':').unwrap_or((params, ""));
    let levels: u32 = levels
        .parse()
        .ok()
        .filter(|n| (1..=6).contains(n))
        .ok_or_else(|| bad(format!("level '{levels}' is not a whole number in 1..=6")))?;
    let method: Method = if alpha.is_empty() {
        "lagrange-surface".parse()?
    } else {
        format!("lagrange-surface:{alpha}").parse()?
    };
    let mesh = mesh::load(mesh)?;
    let prepared = lagrt::smoothing::prepare_with(&mesh, method, smooth_angle)?;
    let lagrt::smoothing::Field::LagrangeSurface(field) = &prepared.field else {
        return Err(bad("not a patch method".into()));
    };
    let sub = lagrt::smoothing::lagrange_surface::tessellate(&mesh, &prepared.mesh, field, levels);
    mesh::obj::write(&sub, out)?;
    eprintln!(
        "wrote {}: {} {method} tessellated {levels} times, {} vertices, {} faces",
        out.display(),
        mesh.name,
        sub.positions.len(),
        sub.face_count()
    );
    Ok(())
}
