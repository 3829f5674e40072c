//! Experiment files (TOML): which meshes, methods, image size, scene, threads, warm-up and
//! repeat counts, and which tables, images and plots to write.
//!
//! Every table is closed (`deny_unknown_fields`), and every error names the key it is
//! about, so a typo is caught before a long run starts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::method::Method;
use crate::render::{SceneFile, Spp};
use crate::smoothing::SmoothAngle;

/// The largest experiment file read (they are a few hundred bytes); checked before reading.
pub const MAX_EXPERIMENT_BYTES: u64 = 1 << 20;

/// What an experiment writes besides `runs.csv` (always written).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Output {
    /// `faces.csv`: faces and triangles per mesh and method (the paper's Table 2).
    Faces,
    /// `time.csv`: median phase times and the increase over flat (Table 3).
    Time,
    /// `memory.csv`: heap peak and retained bytes and the increase over flat (Table 4).
    Memory,
    /// `baseline.csv`: the time ratios with a BVH and with brute force.
    Baseline,
    /// `images/MESH__METHOD.png`: the shaded image of every mesh and method.
    Images,
    /// `table1.png`: a contact sheet of the images (the paper's Table 1).
    Table1,
    /// `accuracy.csv`: error against the analytic surface per mesh, level and method.
    Accuracy,
    /// `accuracy_vs_time.png`: each error (normal, position, silhouette) against total
    /// time, Pareto front marked.
    AccuracyPlot,
    /// `scaling.csv`: time and memory per method as faces grow.
    Scaling,
    /// `scaling.png`: the same, log-log.
    ScalingPlot,
    /// `report.md`: the tables next to the paper's numbers.
    Report,
}

impl Output {
    /// The file the output writes, relative to the output directory.
    pub fn file(self) -> &'static str {
        match self {
            Output::Faces => "faces.csv",
            Output::Time => "time.csv",
            Output::Memory => "memory.csv",
            Output::Baseline => "baseline.csv",
            Output::Images => "images/",
            Output::Table1 => "table1.png",
            Output::Accuracy => "accuracy.csv",
            Output::AccuracyPlot => "accuracy_vs_time.png",
            Output::Scaling => "scaling.csv",
            Output::ScalingPlot => "scaling.png",
            Output::Report => "report.md",
        }
    }
}

/// A mesh of an experiment as the file states it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MeshFile {
    /// Label in tables and file names. Default: the source.
    pub name: Option<String>,
    /// An OBJ path (relative to the repository, that is the folder above `experiments/`,
    /// or to the working directory) or `builtin:NAME[:PARAMS]`.
    pub source: String,
    /// A subdivision method applied before measuring (the result, triangulated, is the
    /// mesh every method starts from), for example `loop:2`.
    pub pre: Option<String>,
    /// Group of meshes that differ by tessellation level (accuracy and scaling plots).
    /// Default: the name.
    pub family: Option<String>,
    /// The tessellation level within the family. Default: 0.
    pub level: Option<u32>,
    /// Which of the paper's meshes (1..=8) this one stands in for, for the report.
    pub paper: Option<u32>,
    /// Whether the mesh counts in the averages over meshes. Default true.
    pub average: Option<bool>,
    /// Free text for the reader (why these parameters).
    pub note: Option<String>,
}

/// A further set of jobs (`[[sets]]`): other methods, image sizes or scene on some of
/// the meshes, measured like the main set and reported in a table of its own, for sweeps
/// (a parameter over its range, the image size) and variants (the scene without
/// reflections) that need not run on every mesh.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SetFile {
    /// Label in `runs.csv` (`set`) and the report; not "main" or "baseline".
    pub name: String,
    pub description: Option<String>,
    /// Method strings, in table order. Default: the experiment's.
    pub methods: Option<Vec<String>>,
    /// Names of the experiment's meshes to run on. Default: all.
    pub meshes: Option<Vec<String>>,
    /// Square image sizes, one job per size and method. Default: the experiment's size.
    pub sizes: Option<Vec<u32>>,
    /// Warm-up and measured runs per job. Default: the experiment's.
    pub warmup: Option<u32>,
    pub repeats: Option<u32>,
    /// An inline scene replacing the experiment's (the keys of a scene file).
    pub scene: Option<toml::Table>,
}

/// An experiment file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// Title of the report. Default: the file stem.
    pub name: Option<String>,
    pub description: Option<String>,
    /// Image size of the measured runs. Default 256 x 256.
    pub width: Option<u32>,
    pub height: Option<u32>,
    /// Worker threads (0: all cores). Default 0.
    pub threads: Option<usize>,
    /// Unmeasured runs before the measured ones, per job. Default 1.
    pub warmup: Option<u32>,
    /// Measured runs per job; tables show their median. Default 5.
    pub repeats: Option<u32>,
    /// Method strings, in table order.
    pub methods: Vec<String>,
    pub meshes: Vec<MeshFile>,
    /// What to write besides `runs.csv`. Default: faces, time, memory, baseline (with
    /// brute_force_methods), images, table1, accuracy and accuracy-plot (with
    /// accuracy = true), report.
    pub outputs: Option<Vec<Output>>,
    /// A scene file, relative to the experiment file.
    pub scene_file: Option<String>,
    /// An inline scene (the keys of a scene file); applied instead of `scene_file`.
    pub scene: Option<toml::Table>,
    /// Compare every method with the analytic surface of meshes that have one. Default
    /// false.
    pub accuracy: Option<bool>,
    /// Per method string: the largest input mesh (faces) it runs on.
    pub max_faces: Option<BTreeMap<String, usize>>,
    /// Methods that also run with brute-force intersection ("the paper's renderer"), each
    /// next to a BVH run at the same size.
    pub brute_force_methods: Option<Vec<String>>,
    /// Image size of the brute-force comparison. Default 64 x 64.
    pub brute_force_width: Option<u32>,
    pub brute_force_height: Option<u32>,
    /// Warm-up and measured runs of the brute-force comparison. Default 1 and 5.
    pub brute_force_warmup: Option<u32>,
    pub brute_force_repeats: Option<u32>,
    /// Largest input mesh (faces) the brute-force comparison (its brute-force and BVH
    /// runs) runs on. Default: no limit.
    pub brute_force_max_faces: Option<usize>,
    /// Samples per pixel of the shaded images (anti-aliasing), 1..=64. Default 1, the
    /// paper's one ray per pixel; the accuracy experiment's normal masks stay at one.
    pub spp: Option<u32>,
    /// Smooth angle in degrees, 0..=180: edges sharper than it are creases for every
    /// method. Default 0, off (the paper's rule).
    pub smooth_angle: Option<f32>,
    /// Further sets of jobs: sweeps and variants.
    pub sets: Option<Vec<SetFile>>,
}

/// A mesh of a checked experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshSpec {
    pub name: String,
    pub source: String,
    pub pre: Option<Method>,
    pub family: String,
    pub level: u32,
    pub paper: Option<u32>,
    pub average: bool,
    pub note: Option<String>,
}

/// The brute-force comparison of a checked experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct BruteForceSpec {
    pub methods: Vec<Method>,
    pub width: u32,
    pub height: u32,
    pub warmup: u32,
    pub repeats: u32,
    pub max_faces: Option<usize>,
}

/// A further set of a checked experiment (see [`SetFile`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SetSpec {
    pub name: String,
    pub description: String,
    pub methods: Vec<Method>,
    /// Indices into the experiment's meshes.
    pub meshes: Vec<usize>,
    pub sizes: Vec<(u32, u32)>,
    pub warmup: u32,
    pub repeats: u32,
    /// The set's own scene, if it has one.
    pub scene: Option<SceneFile>,
}

/// A checked experiment, every default applied.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The file stem: the name of `results/<stem>/`.
    pub stem: String,
    pub name: String,
    pub description: String,
    pub width: u32,
    pub height: u32,
    pub threads: usize,
    pub warmup: u32,
    pub repeats: u32,
    pub methods: Vec<Method>,
    pub meshes: Vec<MeshSpec>,
    pub outputs: Vec<Output>,
    pub scene: SceneFile,
    pub accuracy: bool,
    pub max_faces: Vec<(Method, usize)>,
    pub brute_force: Option<BruteForceSpec>,
    pub spp: Spp,
    pub smooth_angle: SmoothAngle,
    pub sets: Vec<SetSpec>,
    /// The folder relative mesh paths are tried against (besides the working directory).
    pub base_dir: PathBuf,
    /// The file's text, copied next to the results so `merge` can regenerate them.
    pub text: String,
}

fn key_err(key: &str, why: impl std::fmt::Display) -> Error {
    Error::new(format!("{key}: {why}"))
}

/// An inline scene table as a scene file.
fn inline_scene(key: &str, t: &toml::Table) -> Result<SceneFile> {
    let text = toml::to_string(t).map_err(|e| key_err(key, e))?;
    SceneFile::parse(&text).map_err(|e| key_err(key, e))
}

fn method_list(key: &str, list: &[String]) -> Result<Vec<Method>> {
    let methods = list
        .iter()
        .enumerate()
        .map(|(i, s)| method(&format!("{key}[{i}]"), s))
        .collect::<Result<Vec<_>>>()?;
    if methods.is_empty() {
        return Err(key_err(key, "names no method"));
    }
    for (i, m) in methods.iter().enumerate() {
        if methods[..i].contains(m) {
            return Err(key_err(
                &format!("{key}[{i}]"),
                format!("'{m}' is listed twice"),
            ));
        }
    }
    Ok(methods)
}

fn method(key: &str, s: &str) -> Result<Method> {
    s.parse::<Method>().map_err(|e| key_err(key, e))
}

fn size(key: &str, v: Option<u32>, default: u32) -> Result<u32> {
    match v.unwrap_or(default) {
        n @ 1..=16384 => Ok(n),
        n => Err(key_err(key, format!("{n} is outside 1..=16384"))),
    }
}

fn count(key: &str, v: Option<u32>, default: u32, lo: u32) -> Result<u32> {
    match v.unwrap_or(default) {
        n if (lo..=10_000).contains(&n) => Ok(n),
        n => Err(key_err(key, format!("{n} is outside {lo}..=10000"))),
    }
}

impl Experiment {
    /// Read and check an experiment file; errors name the file and the key.
    pub fn load(path: &Path) -> Result<Experiment> {
        let text = crate::render::scene::read_text(path, MAX_EXPERIMENT_BYTES)?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "experiment".into());
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Self::parse(&text, &stem, &dir).map_err(|e| Error::new(format!("{}: {e}", path.display())))
    }

    /// Check experiment TOML `text`; `dir` is the folder of the file (scene files are
    /// relative to it, meshes to it or its parent).
    pub fn parse(text: &str, stem: &str, dir: &Path) -> Result<Experiment> {
        Self::parse_with(text, stem, dir, true)
    }

    /// Check experiment TOML `text` for regenerating tables from rows (`merge`): the
    /// scene file is not read, as the tables do not depend on it.
    pub fn parse_for_tables(text: &str, stem: &str) -> Result<Experiment> {
        Self::parse_with(text, stem, Path::new("."), false)
    }

    fn parse_with(text: &str, stem: &str, dir: &Path, load_scene: bool) -> Result<Experiment> {
        let f: ExperimentFile = toml::from_str(text)
            .map_err(|e| Error::new(e.to_string().trim().replace('\n', " ").replace("  ", " ")))?;
        let width = size("width", f.width, 256)?;
        let height = size("height", f.height, 256)?;
        crate::render::scene::check_image_size(width, height)
            .map_err(|e| key_err("width x height", e))?;
        let warmup = count("warmup", f.warmup, 1, 0)?;
        let repeats = count("repeats", f.repeats, 5, 1)?;
        let methods = method_list("methods", &f.methods)?;
        if f.meshes.is_empty() {
            return Err(key_err("meshes", "names no mesh"));
        }
        let mut meshes: Vec<MeshSpec> = Vec::new();
        for (i, m) in f.meshes.iter().enumerate() {
            let key = |k: &str| format!("meshes[{i}].{k}");
            if m.source.trim().is_empty() {
                return Err(key_err(&key("source"), "is empty"));
            }
            let name = m.name.clone().unwrap_or_else(|| m.source.clone());
            if name.trim().is_empty() || name.contains(['\n', '\r']) {
                return Err(key_err(&key("name"), "must be a non-empty single line"));
            }
            if meshes.iter().any(|o| o.name == name) {
                return Err(key_err(&key("name"), format!("'{name}' is used twice")));
            }
            let pre = match &m.pre {
                Some(s) => {
                    let p = method(&key("pre"), s)?;
                    if !matches!(p, Method::Subdivide { smooth: false, .. }) {
                        return Err(key_err(
                            &key("pre"),
                            format!(
                                "'{s}' is not a subdivision (simple:N, catmull-clark:N, loop:N)"
                            ),
                        ));
                    }
                    Some(p)
                }
                None => None,
            };
            if m.paper.is_some_and(|p| !(1..=8).contains(&p)) {
                return Err(key_err(
                    &key("paper"),
                    "must be one of the paper's meshes 1..=8",
                ));
            }
            meshes.push(MeshSpec {
                family: m.family.clone().unwrap_or_else(|| name.clone()),
                name,
                source: m.source.clone(),
                pre,
                level: m.level.unwrap_or(0),
                paper: m.paper,
                average: m.average.unwrap_or(true),
                note: m.note.clone(),
            });
        }
        let scene = match (&f.scene, &f.scene_file) {
            (Some(t), _) => inline_scene("scene", t)?,
            (None, Some(p)) if load_scene => {
                SceneFile::load(&dir.join(p)).map_err(|e| key_err("scene_file", e))?
            }
            (None, _) => SceneFile::default(),
        };
        let mut max_faces = Vec::new();
        for (s, &n) in f.max_faces.iter().flatten() {
            let m = method(&format!("max_faces.\"{s}\""), s)?;
            max_faces.push((m, n));
        }
        let brute_force = match &f.brute_force_methods {
            Some(list) if !list.is_empty() => Some(BruteForceSpec {
                methods: list
                    .iter()
                    .enumerate()
                    .map(|(i, s)| method(&format!("brute_force_methods[{i}]"), s))
                    .collect::<Result<Vec<_>>>()?,
                width: size("brute_force_width", f.brute_force_width, 64)?,
                height: size("brute_force_height", f.brute_force_height, 64)?,
                warmup: count("brute_force_warmup", f.brute_force_warmup, 1, 0)?,
                repeats: count("brute_force_repeats", f.brute_force_repeats, 5, 1)?,
                max_faces: f.brute_force_max_faces,
            }),
            _ => {
                for (k, set) in [
                    ("brute_force_width", f.brute_force_width.is_some()),
                    ("brute_force_height", f.brute_force_height.is_some()),
                    ("brute_force_warmup", f.brute_force_warmup.is_some()),
                    ("brute_force_repeats", f.brute_force_repeats.is_some()),
                    ("brute_force_max_faces", f.brute_force_max_faces.is_some()),
                ] {
                    if set {
                        return Err(key_err(k, "is set but brute_force_methods names no method"));
                    }
                }
                None
            }
        };
        let accuracy = f.accuracy.unwrap_or(false);
        let spp = Spp::new(f.spp.unwrap_or(1)).map_err(|e| key_err("spp", e))?;
        let smooth_angle = SmoothAngle::degrees(f.smooth_angle.unwrap_or(0.0))
            .map_err(|e| key_err("smooth_angle", e))?;
        let mut sets: Vec<SetSpec> = Vec::new();
        for (i, sf) in f.sets.iter().flatten().enumerate() {
            let key = |k: &str| format!("sets[{i}].{k}");
            let name = sf.name.trim().to_string();
            if name.is_empty() || name.contains(['\n', '\r', ',']) {
                return Err(key_err(
                    &key("name"),
                    "must be a non-empty single line without commas",
                ));
            }
            if name == "main" || name == "baseline" || sets.iter().any(|o| o.name == name) {
                return Err(key_err(&key("name"), format!("'{name}' is already a set")));
            }
            let mesh_idx = match &sf.meshes {
                Some(names) => names
                    .iter()
                    .enumerate()
                    .map(|(j, n)| {
                        meshes.iter().position(|m| &m.name == n).ok_or_else(|| {
                            key_err(
                                &format!("sets[{i}].meshes[{j}]"),
                                format!("no mesh is named '{n}'"),
                            )
                        })
                    })
                    .collect::<Result<Vec<_>>>()?,
                None => (0..meshes.len()).collect(),
            };
            let sizes = match &sf.sizes {
                Some(list) if list.is_empty() => {
                    return Err(key_err(&key("sizes"), "names no size"))
                }
                Some(list) => list
                    .iter()
                    .enumerate()
                    .map(|(j, &n)| {
                        let k = format!("sets[{i}].sizes[{j}]");
                        let n = size(&k, Some(n), n)?;
                        crate::render::scene::check_image_size(n, n).map_err(|e| key_err(&k, e))?;
                        Ok((n, n))
                    })
                    .collect::<Result<Vec<_>>>()?,
                None => vec![(width, height)],
            };
            sets.push(SetSpec {
                name,
                description: sf.description.clone().unwrap_or_default(),
                methods: match &sf.methods {
                    Some(list) => method_list(&key("methods"), list)?,
                    None => methods.clone(),
                },
                meshes: mesh_idx,
                sizes,
                warmup: count(&key("warmup"), sf.warmup, warmup, 0)?,
                repeats: count(&key("repeats"), sf.repeats, repeats, 1)?,
                scene: sf
                    .scene
                    .as_ref()
                    .map(|t| inline_scene(&key("scene"), t))
                    .transpose()?,
            });
        }
        let outputs = match f.outputs {
            Some(o) => {
                if o.contains(&Output::Baseline) && brute_force.is_none() {
                    return Err(key_err("outputs", "'baseline' needs brute_force_methods"));
                }
                if (o.contains(&Output::Accuracy) || o.contains(&Output::AccuracyPlot)) && !accuracy
                {
                    return Err(key_err("outputs", "'accuracy' needs accuracy = true"));
                }
                if o.contains(&Output::Table1) && !o.contains(&Output::Images) {
                    return Err(key_err("outputs", "'table1' needs 'images'"));
                }
                o
            }
            None => {
                let mut o = vec![Output::Faces, Output::Time, Output::Memory];
                if brute_force.is_some() {
                    o.push(Output::Baseline);
                }
                o.extend([Output::Images, Output::Table1]);
                if accuracy {
                    o.extend([Output::Accuracy, Output::AccuracyPlot]);
                }
                o.push(Output::Report);
                o
            }
        };
        Ok(Experiment {
            stem: stem.to_string(),
            name: f.name.unwrap_or_else(|| stem.to_string()),
            description: f.description.unwrap_or_default(),
            width,
            height,
            threads: f.threads.unwrap_or(0),
            warmup,
            repeats,
            methods,
            meshes,
            outputs,
            scene,
            accuracy,
            max_faces,
            brute_force,
            spp,
            smooth_angle,
            sets,
            base_dir: dir.to_path_buf(),
            text: text.to_string(),
        })
    }

    /// The scene the jobs of `set` see: the set's own, or the experiment's.
    pub fn scene_of(&self, set: crate::experiment::runner::Set) -> &SceneFile {
        match set {
            crate::experiment::runner::Set::Extra(i) => {
                self.sets[i].scene.as_ref().unwrap_or(&self.scene)
            }
            _ => &self.scene,
        }
    }

    /// True when the experiment writes `o`.
    pub fn writes(&self, o: Output) -> bool {
        self.outputs.contains(&o)
    }

    /// Where to load a mesh from: `builtin:` names as they are; a relative path as given
    /// if it exists from the working directory, else relative to the repository (the
    /// folder above the experiment file's) or to the experiment file's folder.
    pub fn mesh_source(&self, source: &str) -> String {
        if source.starts_with("builtin:") || Path::new(source).is_absolute() {
            return source.to_string();
        }
        if Path::new(source).exists() {
            return source.to_string();
        }
        let candidates = [
            self.base_dir.parent().map(|p| p.join(source)),
            Some(self.base_dir.join(source)),
        ];
        candidates
            .into_iter()
            .flatten()
            .find(|p| p.exists())
            .map(|p| p.to_string_lossy().into_owned())
            .unwrap_or_else(|| source.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<Experiment> {
        Experiment::parse(t, "t", Path::new("."))
    }

    const OK: &str = "methods = [\"flat\"]\n[[meshes]]\nsource = \"builtin:cube\"\n";

    #[test]
    fn huge_experiment_files_fail_before_reading() {
        let path = std::env::temp_dir().join(format!("lagrt-huge-{}.exp.toml", std::process::id()));
        std::fs::File::create(&path)
            .unwrap()
            .set_len(MAX_EXPERIMENT_BYTES + 1)
            .unwrap();
        let e = Experiment::load(&path).unwrap_err().0;
        std::fs::remove_file(&path).unwrap();
        assert!(
            e.starts_with(&path.display().to_string()) && e.contains("bytes, more than"),
            "{e}"
        );
    }

    #[test]
    fn defaults_apply() {
        let e = parse(OK).unwrap();
        assert_eq!((e.width, e.height, e.warmup, e.repeats), (256, 256, 1, 5));
        assert_eq!(e.meshes[0].name, "builtin:cube");
        assert!(e.writes(Output::Report) && !e.writes(Output::Accuracy));
        assert_eq!((e.spp, e.smooth_angle), (Spp::ONE, SmoothAngle::OFF));
        let e = parse(&format!("spp = 16\nsmooth_angle = 30\n{OK}")).unwrap();
        assert_eq!((e.spp.get(), e.smooth_angle.get()), (16, 30.0));
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            ("widht = 3\n", "widht"),
            ("width = 0\n", "width"),
            ("repeats = 0\n", "repeats"),
            ("methods = [\"gouraud\"]\n", "methods[0]"),
            ("outputs = [\"tabel\"]\n", "tabel"),
            ("brute_force_max_faces = 3\n", "brute_force_max_faces"),
            ("[scene]\nwidht = 2\n", "scene"),
            ("[max_faces]\n\"loop:x\" = 3\n", "max_faces"),
            ("spp = 0\n", "spp"),
            ("spp = 65\n", "spp"),
            ("smooth_angle = 200\n", "smooth_angle"),
            ("[[sets]]\nname = \"main\"\n", "sets[0].name"),
            (
                "[[sets]]\nname = \"s\"\nmeshes = [\"x\"]\n",
                "sets[0].meshes[0]",
            ),
            ("[[sets]]\nname = \"s\"\nsizes = [0]\n", "sets[0].sizes[0]"),
            (
                "[[sets]]\nname = \"s\"\nmethods = [\"gouraud\"]\n",
                "sets[0].methods[0]",
            ),
            ("[[sets]]\nname = \"s\"\nrepeats = 0\n", "sets[0].repeats"),
            ("[[sets]]\nname = \"s\"\nwidht = 3\n", "widht"),
        ];
        for (extra, key) in cases {
            let text = if extra.starts_with("methods") {
                format!("{extra}[[meshes]]\nsource = \"builtin:cube\"\n")
            } else if extra.starts_with('[') {
                format!("{OK}{extra}")
            } else {
                format!("{extra}{OK}")
            };
            let e = parse(&text).unwrap_err().0;
            assert!(e.contains(key), "{extra:?}: {e}");
        }
        let e =
            parse("methods = [\"flat\"]\n[[meshes]]\nsource = \"builtin:cube\"\npre = \"phong\"\n")
                .unwrap_err()
                .0;
        assert!(e.contains("meshes[0].pre"), "{e}");
        let e = parse("methods = [\"flat\"]\n[[meshes]]\nsoruce = \"x\"\n")
            .unwrap_err()
            .0;
        assert!(e.contains("soruce"), "{e}");
    }
}
