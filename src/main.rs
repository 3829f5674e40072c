//! The `lagrt` command line: argument parsing only; every command calls the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use lagrt::flow::{self, AccelKind, RunConfig};
use lagrt::measure::alloc::CountingAlloc;
use lagrt::method::Method;
use lagrt::render::{image_io, Pass, SceneFile};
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
    /// Two pixels per cell with the upper half block.
    Halfblocks,
    /// The best this build can do: half blocks.
    Auto,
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
        /// flat, phong, simple:N, catmull-clark:N, loop:N, lagrange-curve:K, lagrange-quadratic[:RULE].
        #[arg(long, short, default_value = "flat")]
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
    },
    /// The workbench: pick a mesh and a method, watch it render, compare, export.
    Tui {
        /// Directories to list OBJ files from, besides assets/meshes.
        dirs: Vec<PathBuf>,
        /// Where `e` writes session tables (default: results).
        #[arg(long)]
        out: Option<PathBuf>,
        /// How the preview is drawn; sixel and kitty are not in this build.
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

fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("size '{s}' must be WxH, for example 512x512"))?;
    let p = |v: &str| -> std::result::Result<u32, String> {
        match v.parse::<u32>() {
            Ok(n) if (1..=16384).contains(&n) => Ok(n),
            _ => Err(format!(
                "size '{s}': '{v}' is not a whole number in 1..=16384"
            )),
        }
    };
    Ok((p(w)?, p(h)?))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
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
            };
            let output = flow::run(&mesh, &cfg, None, None)?;
            image_io::write(&output.frame, pass, &out)?;
            let r = &output.record;
            if stats.is_some() {
                let json = serde_json::to_string(r).map_err(|e| Error::new(e.to_string()))?;
                println!("{json}");
            }
            eprintln!(
                "wrote {}: {}x{} {} {}, {} faces, {} triangles; prepare {:.1} ms, bvh {:.1} ms, render {:.1} ms",
                out.display(),
                r.width,
                r.height,
                r.mesh,
                r.method,
                r.faces,
                r.triangles,
                r.prepare_ms,
                r.bvh_ms,
                r.render_ms
            );
            Ok(())
        }
        Command::Tui {
            dirs,
            out,
            preview: PreviewArg::Halfblocks | PreviewArg::Auto,
        } => lagrt::tui::run(lagrt::tui::Options { dirs, out }),
        Command::Info { mesh, list } => {
            if list || mesh.is_none() {
                println!("built-in meshes (builtin:NAME[:PARAMS]):");
                for (name, what) in mesh::primitives::CATALOGUE {
                    println!("  builtin:{name:<16} {what}");
                }
            }
            if let Some(m) = mesh {
                let m = mesh::load(&m)?;
                println!("{}", mesh::validate::report(&m));
                for w in &m.warnings {
                    println!("warning: {w}");
                }
            }
            Ok(())
        }
    }
}
