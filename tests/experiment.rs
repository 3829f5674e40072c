//! The experiment runner end to end: a tiny experiment writes every table with the right
//! columns and rows, shards merge into the same tables, a rerun resumes, the accuracy
//! measures rank methods as they must, and bad files name the bad key.
//!
//! The tiny experiment's methods: flat, phong, and simple subdivision (`simple:1`), so the
//! tables see a method that changes the face count.

use std::path::{Path, PathBuf};

use lagrt::experiment::process::ImageMeasures;
use lagrt::experiment::{self, runner, Experiment, RunOptions, Shard};
use lagrt::measure::record::RunRecord;

// The counting allocator, as the binary installs it, so the memory columns are real.
#[global_allocator]
static ALLOC: lagrt::measure::alloc::CountingAlloc = lagrt::measure::alloc::CountingAlloc;

/// The heap counters are process-wide: tests that measure runs take turns, or one test's
/// `reset_peak` would cut into another's run.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

const METHODS: [&str; 3] = ["flat", "phong", "simple:1"];

const TINY: &str = r#"
name = "tiny"
width = 32
height = 32
threads = 1
warmup = 1
repeats = 3
accuracy = true
methods = ["flat", "phong", "simple:1"]
brute_force_methods = ["flat", "phong"]
brute_force_width = 16
brute_force_height = 16
brute_force_repeats = 2

[[meshes]]
name = "ico"
source = "builtin:icosphere:1"
paper = 4

[[meshes]]
name = "torus"
source = "builtin:torus:8x6"
paper = 3
"#;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lagrt-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny() -> Experiment {
    Experiment::parse(TINY, "tiny", Path::new(".")).unwrap()
}

fn run(e: &Experiment, out: &Path, shard: Option<Shard>) -> experiment::Summary {
    experiment::run(
        e,
        &RunOptions {
            out_dir: Some(out.to_path_buf()),
            shard,
            progress: None,
            cancel: None,
            exe: Some(PathBuf::from(env!("CARGO_BIN_EXE_lagrt"))),
        },
    )
    .unwrap()
}

/// A CSV as header and rows.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

/// A table without the columns that depend on timing, the clock, the machine's load or
/// the measuring order.
fn without_timing(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let (h, rows) = read_csv(path);
    let keep: Vec<usize> = (0..h.len())
        .filter(|&i| {
            let c = &h[i];
            !(c.ends_with("_ms")
                || c.ends_with("_pct")
                || c.ends_with("_bytes")
                || c.starts_with("load_")
                || c == "seq"
                || c == "brute_force_over_bvh"
                || c == "date")
        })
        .collect();
    let pick = |r: &Vec<String>| keep.iter().map(|&i| r[i].clone()).collect::<Vec<_>>();
    let mut rows: Vec<Vec<String>> = rows.iter().map(pick).collect();
    // runs.csv is in measuring order, which differs between a run and merged shards.
    if path.ends_with("runs.csv") {
        rows.sort();
    }
    (pick(&h), rows)
}

#[test]
fn a_tiny_experiment_writes_every_table() {
    let _serial = serial();
    let out = scratch("tiny");
    let e = tiny();
    let s = run(&e, &out, None);
    assert!(s.failures.is_empty(), "{:?}", s.failures);
    assert_eq!(s.ran, 2 * 3 + 2 * 2 * 2);

    let provenance = [
        "width", "height", "threads", "repeats", "runs", "commit", "date", "cpu", "cores",
    ];
    let expect = |file: &str, cols: &[&str], rows: usize| {
        let (h, r) = read_csv(&out.join(file));
        let mut want: Vec<String> = cols.iter().map(|s| s.to_string()).collect();
        want.extend(provenance.iter().map(|s| s.to_string()));
        assert_eq!(h, want, "{file}");
        assert_eq!(r.len(), rows, "{file}");
        (h, r)
    };
    expect(
        "faces.csv",
        &[
            "mesh",
            "source",
            "method",
            "faces_in",
            "faces",
            "triangles",
            "face_ratio",
        ],
        6,
    );
    // Subdivision changes the face count: simple:1 splits every face in four.
    let (fh, fr) = read_csv(&out.join("faces.csv"));
    let faces_of = |mesh: &str, method: &str| {
        let r = fr
            .iter()
            .find(|r| r[col(&fh, "mesh")] == mesh && r[col(&fh, "method")] == method)
            .unwrap_or_else(|| panic!("no faces row {mesh} {method}: {fr:?}"));
        let n = |c: &str| r[col(&fh, c)].parse::<f64>().unwrap();
        (n("faces_in"), n("faces"), n("triangles"), n("face_ratio"))
    };
    // icosphere:1 is 80 triangles; torus:8x6 is 48 quads (96 triangles).
    assert_eq!(faces_of("ico", "flat"), (80.0, 80.0, 80.0, 1.0));
    assert_eq!(faces_of("ico", "phong"), (80.0, 80.0, 80.0, 1.0));
    assert_eq!(faces_of("ico", "simple:1"), (80.0, 320.0, 320.0, 4.0));
    assert_eq!(faces_of("torus", "flat"), (48.0, 48.0, 96.0, 1.0));
    assert_eq!(faces_of("torus", "simple:1"), (48.0, 192.0, 384.0, 4.0));
    let (th, tr) = expect(
        "time.csv",
        &[
            "mesh",
            "method",
            "accel",
            "faces",
            "triangles",
            "prepare_ms",
            "bvh_ms",
            "render_ms",
            "total_ms",
            "render_increase_pct",
            "total_increase_pct",
            "render_increase_ci_low_pct",
            "render_increase_ci_high_pct",
            "render_increase_rerun_low_pct",
            "render_increase_rerun_high_pct",
            "total_increase_ci_low_pct",
            "total_increase_ci_high_pct",
            "total_increase_rerun_low_pct",
            "total_increase_rerun_high_pct",
        ],
        6 + 3,
    );
    let (mh, mr) = expect(
        "memory.csv",
        &[
            "mesh",
            "method",
            "faces",
            "triangles",
            "heap_peak_bytes",
            "heap_retained_bytes",
            "peak_rss_bytes",
            "heap_peak_increase_pct",
            "heap_retained_increase_pct",
            "heap_peak_increase_ci_low_pct",
            "heap_peak_increase_ci_high_pct",
            "heap_peak_increase_rerun_low_pct",
            "heap_peak_increase_rerun_high_pct",
            "heap_retained_increase_ci_low_pct",
            "heap_retained_increase_ci_high_pct",
            "heap_retained_increase_rerun_low_pct",
            "heap_retained_increase_rerun_high_pct",
        ],
        6 + 3,
    );
    let (bh, br) = expect(
        "baseline.csv",
        &[
            "mesh",
            "method",
            "faces",
            "triangles",
            "bvh_total_ms",
            "brute_force_total_ms",
            "brute_force_over_bvh",
            "bvh_increase_pct",
            "brute_force_increase_pct",
        ],
        2 * 2 + 2,
    );
    let (ah, ar) = expect(
        "accuracy.csv",
        &[
            "family",
            "level",
            "mesh",
            "method",
            "faces_in",
            "faces",
            "triangles",
            "normal_err_mean_deg",
            "normal_err_p95_deg",
            "normal_err_max_deg",
            "position_err_mean",
            "position_err_max",
            "silhouette_err_pct",
            "silhouette_px",
            "normal_err_surface_deg",
            "rmse",
            "psnr_db",
            "shared_px",
            "smoothness",
            "ref_smoothness",
            "prepare_ms",
            "bvh_ms",
            "render_ms",
            "total_ms",
            "heap_peak_bytes",
            "heap_retained_bytes",
        ],
        6,
    );

    // flat's increase over itself is exactly zero, in every table and in the averages.
    let zero = |h: &[String], rows: &[Vec<String>], method_col: &str, cols: &[&str]| {
        let m = col(h, method_col);
        let mut seen = 0;
        for r in rows.iter().filter(|r| r[m] == "flat") {
            for c in cols {
                assert_eq!(r[col(h, c)].parse::<f64>().unwrap(), 0.0, "{c}: {r:?}");
            }
            seen += 1;
        }
        assert_eq!(seen, 3, "two meshes and the average");
    };
    zero(
        &th,
        &tr,
        "method",
        &["render_increase_pct", "total_increase_pct"],
    );
    zero(
        &mh,
        &mr,
        "method",
        &["heap_peak_increase_pct", "heap_retained_increase_pct"],
    );
    zero(
        &bh,
        &br,
        "method",
        &["bvh_increase_pct", "brute_force_increase_pct"],
    );
    // Every other mesh row has a number there, and the heap is really counted.
    let ti = col(&th, "total_increase_pct");
    assert!(tr.iter().all(|r| r[ti].parse::<f64>().is_ok()));
    let hp = col(&mh, "heap_peak_bytes");
    assert!(mr[..6].iter().all(|r| r[hp].parse::<u64>().unwrap() > 0));
    let bo = col(&bh, "brute_force_over_bvh");
    assert!(br.iter().all(|r| r[bo].parse::<f64>().unwrap() > 0.0));
    // Against the true surface: flat facets err by degrees, phong by less on every mesh.
    let am = col(&ah, "normal_err_mean_deg");
    let angle = |mesh: &str, method: &str| -> f64 {
        ar.iter()
            .find(|r| r[col(&ah, "mesh")] == mesh && r[col(&ah, "method")] == method)
            .map(|r| r[am].parse().unwrap())
            .unwrap_or_else(|| panic!("no accuracy row {mesh} {method}"))
    };
    for mesh in ["ico", "torus"] {
        let (flat, phong) = (angle(mesh, "flat"), angle(mesh, "phong"));
        assert!(flat > 2.0 && flat < 30.0, "{mesh} flat {flat}");
        assert!(
            phong >= 0.0 && phong < flat,
            "{mesh} phong {phong} vs flat {flat}"
        );
    }

    // The raw runs: every measured run of every job.
    let (rh, rr) = read_csv(&out.join("runs.csv"));
    assert_eq!(rr.len(), 2 * 3 * 3 + 2 * 2 * 2 * 2);
    for c in [
        "mesh",
        "method",
        "faces",
        "triangles",
        "width",
        "height",
        "threads",
        "repeats",
        "commit",
        "date",
        "cpu",
        "cores",
        "prepare_ms",
        "bvh_ms",
        "render_ms",
        "total_ms",
        "heap_peak_bytes",
        "heap_retained_bytes",
        "peak_rss_bytes",
    ] {
        col(&rh, c);
    }
    // Every run had a process of its own: a job's retained heap is the same in every
    // repeat, to the byte.
    let key = |r: &Vec<String>| ["set", "mesh", "method", "accel"].map(|c| r[col(&rh, c)].clone());
    for r in &rr {
        let same: Vec<&Vec<String>> = rr.iter().filter(|o| key(o) == key(r)).collect();
        let retained = |o: &Vec<String>| o[col(&rh, "heap_retained_bytes")].clone();
        assert!(
            same.iter().all(|o| retained(o) == retained(r)),
            "{:?}",
            key(r)
        );
        assert!(retained(r).parse::<u64>().unwrap() > 0);
    }
    // Repeats go round-robin over a mesh's methods: the measuring order of ico's main
    // runs is flat, phong, simple:1, flat, phong, simple:1, ...
    let mut ico: Vec<&Vec<String>> = rr
        .iter()
        .filter(|r| r[col(&rh, "mesh")] == "ico" && r[col(&rh, "set")] == "main")
        .collect();
    ico.sort_by_key(|r| r[col(&rh, "seq")].parse::<u64>().unwrap());
    let order: Vec<&str> = ico.iter().map(|r| r[col(&rh, "method")].as_str()).collect();
    assert_eq!(order, METHODS.repeat(3));
    // ... and each round visits every mesh, so a job's repeats spread over the whole set:
    // the main runs go ico's round, torus's round, ico's next round, ...
    let mut main: Vec<&Vec<String>> = rr.iter().filter(|r| r[col(&rh, "set")] == "main").collect();
    main.sort_by_key(|r| r[col(&rh, "seq")].parse::<u64>().unwrap());
    let meshes: Vec<&str> = main
        .chunks(METHODS.len())
        .map(|round| {
            let m = round[0][col(&rh, "mesh")].as_str();
            assert!(round.iter().all(|r| r[col(&rh, "mesh")] == m), "{round:?}");
            m
        })
        .collect();
    assert_eq!(meshes, ["ico", "torus"].repeat(3));
    for c in [
        "seq",
        "job_id",
        "mesh_hash",
        "nonfinite_samples",
        "box_tests",
        "triangle_tests",
        "load_start",
        "load_end",
    ] {
        col(&rh, c);
    }
    // Every increase has both intervals, each holding the estimate.
    for r in tr.iter().filter(|r| r[col(&th, "method")] != "flat") {
        for m in ["render", "total"] {
            let v = |c: &str| r[col(&th, c)].parse::<f64>().unwrap();
            let est = v(&format!("{m}_increase_pct"));
            for kind in ["ci", "rerun"] {
                let (lo, hi) = (
                    v(&format!("{m}_increase_{kind}_low_pct")),
                    v(&format!("{m}_increase_{kind}_high_pct")),
                );
                assert!(
                    lo <= est && est <= hi,
                    "{m} {kind}: {lo} {est} {hi} in {r:?}"
                );
            }
        }
    }
    let date = &rr[0][col(&rh, "date")];
    assert!(
        date.len() == 20 && date.ends_with('Z') && &date[10..11] == "T",
        "{date}"
    );

    for mesh in ["ico", "torus"] {
        for m in METHODS {
            assert!(out.join(runner::image_path(mesh, m)).exists(), "{mesh} {m}");
        }
    }
    for f in [
        "table1.png",
        "accuracy_vs_time.png",
        "report.md",
        "experiment.toml",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for s in [
        "+383.71 %",
        "+23.96 %",
        "+6.34 %",
        "+51.23 %",
        "computed comparisons",
    ] {
        assert!(report.contains(s), "report lacks {s}");
    }
    // Flat's own column is 0 by definition, never "not distinguishable from flat".
    assert!(report.contains("| ico | +0.00 % |"), "{report}");
    assert!(!report.contains("+0.00 % (n.s.)"), "{report}");

    // A rerun finds everything done and rewrites the same tables.
    let again = run(&e, &out, None);
    assert_eq!((again.ran, again.already_done), (0, 14));
    assert_eq!(read_csv(&out.join("runs.csv")).1, rr);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn shards_merge_into_the_same_tables() {
    let _serial = serial();
    let e = tiny();
    let whole = scratch("whole");
    run(&e, &whole, None);
    let (a, b) = (scratch("shard1"), scratch("shard2"));
    let s1 = run(&e, &a, Some("1/2".parse().unwrap()));
    let s2 = run(&e, &b, Some("2/2".parse().unwrap()));
    assert_eq!(s1.ran + s2.ran, 14);
    assert!(s1.ran > 0 && s2.ran > 0);
    let merged = scratch("merged");
    experiment::merge(&[a.clone(), b.clone()], &merged).unwrap();
    for f in [
        "runs.csv",
        "faces.csv",
        "time.csv",
        "memory.csv",
        "baseline.csv",
        "accuracy.csv",
    ] {
        assert_eq!(
            without_timing(&merged.join(f)),
            without_timing(&whole.join(f)),
            "{f}"
        );
    }
    for mesh in ["ico", "torus"] {
        for m in METHODS {
            assert!(merged.join(runner::image_path(mesh, m)).exists());
        }
    }
    assert!(merged.join("table1.png").exists() && merged.join("report.md").exists());
    for d in [whole, a, b, merged] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn an_interrupted_run_resumes_from_runs_csv() {
    let _serial = serial();
    let e = tiny();
    let out = scratch("resume");
    // Run half the jobs, as an interrupted run would leave them.
    let first = run(&e, &out, Some("1/2".parse().unwrap()));
    let rest = run(&e, &out, None);
    assert_eq!(rest.already_done, first.ran);
    assert_eq!(first.ran + rest.ran, 14);
    let (_, rows) = read_csv(&out.join("runs.csv"));
    assert_eq!(rows.len(), 2 * 3 * 3 + 2 * 2 * 2 * 2);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn accuracy_ranks_methods_and_levels() {
    let _serial = serial();
    let text = r#"
width = 48
height = 48
threads = 1
warmup = 0
repeats = 1
accuracy = true
methods = ["flat", "phong", "phong:area"]
outputs = ["accuracy"]
[[meshes]]
name = "ell1"
source = "builtin:ellipsoid:8x6"
family = "ellipsoid"
level = 1
[[meshes]]
name = "ell2"
source = "builtin:ellipsoid:16x12"
family = "ellipsoid"
level = 2
[[meshes]]
name = "ell3"
source = "builtin:ellipsoid:32x24"
family = "ellipsoid"
level = 3
"#;
    let e = Experiment::parse(text, "acc", Path::new(".")).unwrap();
    let out = scratch("accuracy");
    run(&e, &out, None);
    let (h, rows) = read_csv(&out.join("accuracy.csv"));
    let err = |mesh: &str, method: &str| -> f64 {
        rows.iter()
            .find(|r| r[col(&h, "mesh")] == mesh && r[col(&h, "method")] == method)
            .map(|r| r[col(&h, "normal_err_mean_deg")].parse().unwrap())
            .unwrap_or_else(|| panic!("no row {mesh} {method}"))
    };
    assert!(
        err("ell3", "phong") < err("ell3", "flat"),
        "phong {} vs flat {}",
        err("ell3", "phong"),
        err("ell3", "flat")
    );
    // An ellipsoid's varying curvature keeps interpolated normals off the true ones, less
    // so on finer levels (a sphere's mean face normals are exact, so it would not rank).
    for m in ["flat", "phong", "phong:area"] {
        let e: Vec<f64> = ["ell1", "ell2", "ell3"].iter().map(|l| err(l, m)).collect();
        assert!(e[0] > e[1] && e[1] > e[2], "{m}: {e:?}");
    }
    // Smooth shading is smoother than flat on the same mesh, by the smoothness number.
    let smooth = |method: &str| -> f64 {
        rows.iter()
            .find(|r| r[col(&h, "mesh")] == "ell2" && r[col(&h, "method")] == method)
            .map(|r| r[col(&h, "smoothness")].parse().unwrap())
            .unwrap()
    };
    assert!(smooth("phong") < smooth("flat"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_files_name_the_key() {
    let dir = scratch("bad");
    let cases = [
        ("repeats = 0\n", "repeats"),
        ("warmpu = 1\n", "warmpu"),
        ("methods = [\"flat\", \"gouraud\"]\n", "methods[1]"),
        (
            "brute_force_methods = [\"nope\"]\n",
            "brute_force_methods[0]",
        ),
        ("outputs = [\"accuracy\"]\n", "outputs"),
        (
            "[[meshes]]\nsource = \"builtin:cube\"\nlevel = \"x\"\n",
            "level",
        ),
        (
            "[[meshes]]\nsource = \"builtin:cube\"\npaper = 9\n",
            "meshes[1].paper",
        ),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let body = if text.starts_with("methods") {
            format!("{text}[[meshes]]\nsource = \"builtin:cube\"\n")
        } else if text.starts_with("[[") {
            format!("methods = [\"flat\"]\n[[meshes]]\nsource = \"builtin:icosphere:1\"\n{text}")
        } else {
            format!("{text}methods = [\"flat\"]\n[[meshes]]\nsource = \"builtin:cube\"\n")
        };
        let path = dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, body).unwrap();
        let e = Experiment::load(&path).unwrap_err().0;
        assert!(e.contains(key), "{text:?} -> {e}");
        assert!(e.contains(&format!("bad{i}.toml")), "{e}");
    }
    // A mesh that does not load fails its jobs, names the mesh, and the others still run.
    let e = Experiment::parse(
        "width = 8\nheight = 8\nwarmup = 0\nrepeats = 1\nmethods = [\"flat\"]\n\
         [[meshes]]\nname = \"gone\"\nsource = \"no/such.obj\"\n\
         [[meshes]]\nsource = \"builtin:cube\"\n",
        "bad",
        Path::new("."),
    )
    .unwrap();
    let s = run(&e, &dir.join("out"), None);
    assert_eq!(s.ran, 1);
    assert_eq!(s.failures.len(), 1);
    assert!(s.failures[0].contains("gone"), "{:?}", s.failures);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn face_limits_skip_jobs_and_say_so() {
    let _serial = serial();
    let e = Experiment::parse(
        r#"
width = 8
height = 8
warmup = 0
repeats = 1
methods = ["flat", "phong"]
outputs = ["time", "baseline", "report"]
brute_force_methods = ["flat"]
brute_force_max_faces = 100
[max_faces]
phong = 100
[[meshes]]
source = "builtin:icosphere:1"
[[meshes]]
source = "builtin:icosphere:2"
"#,
        "limits",
        Path::new("."),
    )
    .unwrap();
    let out = scratch("limits");
    let s = run(&e, &out, None);
    // icosphere:2 (320 faces): no phong, no brute-force comparison (BVH and brute force).
    assert_eq!((s.ran, s.limited), (5, 3), "{s:?}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("icosphere:2 phong"), "{report}");
    let (_, rows) = read_csv(&out.join("baseline.csv"));
    assert_eq!(rows.len(), 1 + 1, "one mesh and the average");
    let _ = std::fs::remove_dir_all(&out);
}

/// The lagrt binary, whose `measure` subcommand every run's process is.
fn lagrt() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_lagrt"))
}

/// `lagrt measure` of job `job` of the experiment `text`.
fn measure(text: &str, job: usize) -> serde_json::Value {
    use std::io::Write;
    let request = serde_json::json!({
        "experiment": text, "stem": "m", "base_dir": ".", "job": job,
        "images": false, "image": null
    });
    let mut child = lagrt()
        .arg("measure")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["record"].clone()
}

#[test]
fn measure_gives_the_record_render_gives() {
    let text = "width = 24\nheight = 20\nthreads = 1\nmethods = [\"phong\"]\n\
                [[meshes]]\nname = \"builtin:icosphere:1\"\nsource = \"builtin:icosphere:1\"\n";
    let measured = measure(text, 0);
    let png = scratch("measure-render").join("x.png");
    let out = lagrt()
        .args([
            "render",
            "builtin:icosphere:1",
            "-m",
            "phong",
            "--size",
            "24x20",
        ])
        .args(["--threads", "1", "--stats", "json", "-o"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rendered: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (a, b) = (measured.as_object().unwrap(), rendered.as_object().unwrap());
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "one record, one set of names"
    );
    let timing = |k: &str| {
        k.ends_with("_ms") || k.starts_with("load_") || k == "date" || k == "peak_rss_bytes"
    };
    for (k, v) in a {
        if !timing(k) {
            assert_eq!(v, &b[k], "{k}");
        }
    }
    assert!(a["heap_retained_bytes"].as_u64().unwrap() > 0);
    // Every name of the record is a column of runs.csv.
    let header = runner::row_header();
    for k in a.keys().filter(|k| *k != "cancelled") {
        assert!(header.contains(k), "runs.csv lacks {k}");
    }
    std::fs::remove_dir_all(png.parent().unwrap()).unwrap();
}

#[test]
fn a_runs_peak_rss_is_its_own_process() {
    let text = "width = 16\nheight = 16\nthreads = 1\nmethods = [\"flat\", \"catmull-clark:2\"]\n\
                [[meshes]]\nname = \"bunny\"\nsource = \"assets/meshes/bunny.obj\"\n";
    let rss = |job| measure(text, job)["peak_rss_bytes"].as_u64().unwrap();
    let (flat, cc2) = (rss(0), rss(1));
    // catmull-clark:2 makes 48 triangles of every bunny triangle: megabytes more.
    assert!(cc2 > 2 * flat, "flat {flat}, catmull-clark:2 {cc2}");
    // A second flat run in a fresh process peaks within 10 % of the first.
    let again = rss(0);
    assert!(again.abs_diff(flat) * 10 < flat, "{flat} vs {again}");
}

/// The rows of `runs.csv` as (set, mesh, method, repeat) -> (job_id, date), sorted.
fn run_keys(dir: &Path) -> Vec<(String, String)> {
    let (h, rows) = read_csv(&dir.join("runs.csv"));
    let mut v: Vec<(String, String)> = rows
        .iter()
        .map(|r| {
            (
                ["set", "mesh", "method", "accel", "repeat"]
                    .map(|c| r[col(&h, c)].clone())
                    .join(" "),
                format!("{} {}", r[col(&h, "job_id")], r[col(&h, "seq")]),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn resume_remeasures_exactly_the_changed_jobs() {
    let _serial = serial();
    let dir = scratch("identity");
    let tri = |z: f32| format!("v 0 0 0\nv 1 0 0\nv 0 1 {z}\nv 1 1 0\nf 1 2 4 3\n");
    std::fs::write(dir.join("a.obj"), tri(0.0)).unwrap();
    std::fs::write(dir.join("b.obj"), tri(0.0)).unwrap();
    let with = |light: f64, extra: &str| {
        format!(
            "{extra}width = 12\nheight = 12\nthreads = 1\nwarmup = 0\nrepeats = 2\n\
             methods = [\"flat\", \"phong\"]\noutputs = [\"time\"]\n\
             [scene]\nlights = [{{ position = [{light}, 3.0, 3.0] }}]\n\
             [[meshes]]\nname = \"a\"\nsource = \"a.obj\"\n\
             [[meshes]]\nname = \"b\"\nsource = \"b.obj\"\n"
        )
    };
    let text = |light: f64| with(light, "");
    let out = dir.join("out");
    let go = |t: &str| run(&Experiment::parse(t, "id", &dir).unwrap(), &out, None);
    assert_eq!(go(&text(1.0)).ran, 4);
    let before = run_keys(&out);
    // Edit one mesh's content: only its two jobs run again.
    std::fs::write(dir.join("b.obj"), tri(0.25)).unwrap();
    let s = go(&text(1.0));
    assert_eq!((s.ran, s.already_done), (2, 2));
    let after = run_keys(&out);
    assert_eq!(after.len(), 8, "no stale or duplicated rows: {after:?}");
    for (k, v) in &before {
        let now = &after.iter().find(|(k2, _)| k2 == k).unwrap().1;
        assert_eq!(now == v, k.contains(" a "), "{k}: {v} -> {now}");
    }
    // Edit the scene: every job's resolved scene changes.
    let s = go(&text(-1.0));
    assert_eq!((s.ran, s.already_done), (4, 0));
    assert_eq!(run_keys(&out).len(), 8);
    // Anti-aliasing and the smooth angle change every image: every job runs again, and
    // the tables take only the rows of the current settings.
    for extra in ["spp = 4\n", "spp = 4\nsmooth_angle = 30\n"] {
        let s = go(&with(-1.0, extra));
        assert_eq!((s.ran, s.already_done), (4, 0), "{extra}");
        assert_eq!(run_keys(&out).len(), 8, "{extra}");
        assert_eq!(go(&with(-1.0, extra)).already_done, 4, "{extra}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_experiment_resumes_without_losing_or_repeating_a_row() {
    let dir = scratch("crash");
    let file = dir.join("crash.toml");
    std::fs::write(
        &file,
        "width = 12\nheight = 12\nthreads = 1\nwarmup = 1\nrepeats = 2\n\
         methods = [\"flat\", \"phong\"]\noutputs = [\"faces\", \"time\", \"memory\", \"report\"]\n\
         [[meshes]]\nsource = \"builtin:icosphere:1\"\n\
         [[meshes]]\nsource = \"builtin:cube\"\n",
    )
    .unwrap();
    let experiment = |out: &Path, kill_after: Option<u64>| {
        let mut c = lagrt();
        c.arg("experiment").arg(&file).arg("--out").arg(out);
        if let Some(n) = kill_after {
            c.env("LAGRT_TEST_KILL_AFTER_SEQ", n.to_string());
        }
        c.output().unwrap().status
    };
    let whole = dir.join("whole");
    assert!(experiment(&whole, None).success());
    let want = without_timing(&whole.join("runs.csv"));
    assert_eq!(want.1.len(), 8);
    for kill_after in [1, 4, 7] {
        let out = dir.join(format!("killed{kill_after}"));
        assert!(!experiment(&out, Some(kill_after)).success());
        let (_, rows) = read_csv(&out.join("runs.csv"));
        assert_eq!(
            rows.len() as u64,
            kill_after,
            "the runs before the kill are kept"
        );
        assert!(experiment(&out, None).success());
        let mut got = without_timing(&out.join("runs.csv"));
        got.1.sort();
        let mut w = want.clone();
        w.1.sort();
        assert_eq!(got, w, "killed after {kill_after}");
        for f in ["faces.csv", "time.csv", "memory.csv"] {
            assert_eq!(
                without_timing(&out.join(f)),
                without_timing(&whole.join(f)),
                "{f}"
            );
        }
    }
    // An output folder that cannot be made says which and why.
    let bad = Path::new("/proc/lagrt-no-such-folder");
    let out = lagrt()
        .arg("experiment")
        .arg(&file)
        .arg("--out")
        .arg(bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("/proc/lagrt-no-such-folder")
            && err.contains("cannot"),
        "{err}"
    );
    assert!(
        err.lines()
            .any(|l| l.starts_with("lagrt: ") && l.contains("cannot create")),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_experiment_file_loads_and_plans() {
    let mut n = 0;
    for entry in std::fs::read_dir("experiments").unwrap().flatten() {
        let p = entry.path();
        if p.extension().is_some_and(|x| x == "toml") {
            let e = Experiment::load(&p).unwrap_or_else(|err| panic!("{}: {err}", p.display()));
            let jobs = runner::plan(&e);
            assert!(
                jobs.len() >= e.meshes.len() * e.methods.len(),
                "{}",
                p.display()
            );
            n += 1;
        }
    }
    assert!(n >= 3, "{n} experiment files");
}

/// A tiny experiment file in `dir`, named `stem.toml`.
fn tiny_file(dir: &Path, stem: &str, extra: &str) -> PathBuf {
    let p = dir.join(format!("{stem}.toml"));
    std::fs::write(
        &p,
        format!(
            "width = 12\nheight = 12\nthreads = 1\nwarmup = 0\nrepeats = 2\n{extra}\
             methods = [\"flat\", \"phong\"]\n\
             outputs = [\"faces\", \"time\", \"memory\", \"images\", \"report\"]\n\
             [[meshes]]\nsource = \"builtin:icosphere:1\"\n\
             [[meshes]]\nsource = \"builtin:torus:8x6\"\n"
        ),
    )
    .unwrap();
    p
}

fn ok(c: &mut std::process::Command) -> String {
    let out = c.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{c:?}: {err}");
    err
}

#[test]
fn experiment_all_and_merge_from_the_command_line() {
    let dir = scratch("cli");
    std::fs::create_dir_all(dir.join("experiments")).unwrap();
    tiny_file(&dir.join("experiments"), "one", "");
    tiny_file(&dir.join("experiments"), "two", "name = \"second\"\n");
    ok(lagrt().current_dir(&dir).args(["experiment", "all"]));
    for stem in ["one", "two"] {
        let (_, rows) = read_csv(&dir.join("results").join(stem).join("runs.csv"));
        assert_eq!(rows.len(), 2 * 2 * 2, "{stem}");
    }
    // Overlapping shards (a half and the whole) merge into the whole, once each.
    let d = |s: &str| dir.join(s);
    ok(lagrt().current_dir(&dir).args([
        "experiment",
        "experiments/one.toml",
        "--shard",
        "1/2",
        "--out",
        "half",
    ]));
    let image = d("half").join(runner::image_path("builtin:icosphere:1", "flat"));
    let png = std::fs::read(&image).unwrap();
    ok(lagrt().current_dir(&dir).args([
        "experiment",
        "merge",
        "./half",
        "results/one",
        "--out",
        "half",
    ]));
    assert_eq!(
        std::fs::read(&image).unwrap(),
        png,
        "merge onto a source folder keeps its images"
    );
    for f in ["runs.csv", "faces.csv", "time.csv", "memory.csv"] {
        assert_eq!(
            without_timing(&d("half").join(f)),
            without_timing(&d("results/one").join(f)),
            "{f}"
        );
    }
    // A shard of another experiment is refused, naming it.
    let out = lagrt()
        .current_dir(&dir)
        .args([
            "experiment",
            "merge",
            "results/one",
            "results/two",
            "--out",
            "mixed",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("results/two"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_parallel_recipe_merges_into_a_single_runs_tables() {
    let dir = scratch("cluster");
    let file = tiny_file(&dir, "tiny", "");
    let single = dir.join("single");
    ok(lagrt()
        .arg("experiment")
        .arg(&file)
        .arg("--out")
        .arg(&single));
    let merged = dir.join("merged");
    // Without GNU parallel on PATH the recipe takes xargs -P.
    ok(std::process::Command::new("sh")
        .arg("experiments/cluster/parallel.sh")
        .arg(&file)
        .arg("3")
        .arg(&merged)
        .env("LAGRT", env!("CARGO_BIN_EXE_lagrt"))
        .env("PATH", "/usr/bin:/bin"));
    for f in ["runs.csv", "faces.csv", "time.csv", "memory.csv"] {
        assert_eq!(
            without_timing(&merged.join(f)),
            without_timing(&single.join(f)),
            "{f}"
        );
    }
    assert!(merged
        .join(runner::image_path("builtin:torus:8x6", "phong"))
        .exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_tiny_scaling_experiment_writes_its_table_and_plot() {
    let _serial = serial();
    let e = Experiment::parse(
        r#"
width = 12
height = 12
threads = 1
warmup = 0
repeats = 1
methods = ["flat", "phong"]
outputs = ["scaling", "scaling-plot"]
brute_force_methods = ["flat"]
brute_force_width = 12
brute_force_height = 12
brute_force_repeats = 1
brute_force_max_faces = 100
[[meshes]]
name = "ico-L1"
source = "builtin:icosphere:1"
family = "ico"
level = 1
[[meshes]]
name = "ico-L2"
source = "builtin:icosphere:2"
family = "ico"
level = 2
"#,
        "scaling",
        Path::new("."),
    )
    .unwrap();
    let out = scratch("scaling");
    let s = run(&e, &out, None);
    // icosphere:2 has 320 faces: over the brute-force limit, so no comparison there.
    assert_eq!((s.ran, s.limited), (2 * 2 + 2, 2), "{s:?}");
    let (h, rows) = read_csv(&out.join("scaling.csv"));
    assert_eq!(rows.len(), 6);
    let faces_in: Vec<&str> = rows
        .iter()
        .map(|r| r[col(&h, "faces_in")].as_str())
        .collect();
    assert_eq!(faces_in, ["80", "80", "80", "80", "320", "320"]);
    let accel: Vec<&str> = rows.iter().map(|r| r[col(&h, "accel")].as_str()).collect();
    assert_eq!(accel, ["bvh", "bvh", "bvh", "brute-force", "bvh", "bvh"]);
    let png = std::fs::read(out.join("scaling.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    let _ = std::fs::remove_dir_all(&out);
}

/// The paper suite renders like the paper's renderer, with reflections: its scene makes
/// every method cast reflection rays (checked on the first mesh, small).
#[test]
fn the_paper_scene_casts_reflection_rays() {
    // Every set that renders the paper's scene casts reflection and shadow rays with each
    // of its methods' kinds (a flat, a Lagrange and, in its set, a curved-patch frame);
    // the variant without reflections casts none, so their difference is the reflections.
    let e = lagrt::experiment::Experiment::load(std::path::Path::new("experiments/paper.toml"))
        .expect("paper.toml loads");
    let mesh = lagrt::mesh::load(&e.meshes[0].source).unwrap();
    let sets = std::iter::once(runner::Set::Main).chain((0..e.sets.len()).map(runner::Set::Extra));
    let mut seen_without = false;
    for set in sets {
        let methods: Vec<String> = match set {
            runner::Set::Extra(i) => e.sets[i].methods.iter().map(|m| m.to_string()).collect(),
            _ => vec!["flat".into(), "lagrange-curve:16".into()],
        };
        let reflective =
            !matches!(set, runner::Set::Extra(i) if e.sets[i].name == "no-reflections");
        seen_without |= !reflective;
        for method in [methods.first().unwrap(), methods.last().unwrap()] {
            let cfg = lagrt::flow::RunConfig {
                method: Some(method.parse().unwrap()),
                scene: e.scene_of(set).clone(),
                size: Some((24, 24)),
                threads: 1,
                ..Default::default()
            };
            let out = lagrt::flow::run(&mesh, &cfg, None, None).unwrap();
            let r = &out.record;
            assert_eq!(r.rays_reflection > 0, reflective, "{set:?} {method}: {r:?}");
            assert!(r.rays_shadow > 0, "{set:?} {method}");
        }
    }
    assert!(seen_without, "paper.toml keeps a set without reflections");
}

#[test]
fn the_report_states_smoothness_from_runs_csv_alone() {
    // No run is measured: a results folder holding only the experiment file and a
    // runs.csv written by hand, regenerated by `merge`, gives the smoothness table and
    // says where the Lagrange curve is not smoother than flat.
    let dir = scratch("report-from-rows");
    let text = "name = \"rows\"\nwidth = 8\nheight = 8\nrepeats = 1\n\
                methods = [\"flat\", \"phong\", \"lagrange-curve:16\"]\n\
                outputs = [\"report\"]\n\
                [[meshes]]\nname = \"m1\"\nsource = \"builtin:uv-sphere:16x12\"\npaper = 1\n\
                [[meshes]]\nname = \"m2\"\nsource = \"builtin:cylinder:60\"\npaper = 2\n";
    let src = dir.join("in");
    std::fs::create_dir_all(&src).unwrap();
    std::fs::write(src.join(runner::EXPERIMENT_COPY), text).unwrap();
    let smoothness = [
        ("m1", "flat", 0.0200),
        ("m1", "phong", 0.0010),
        ("m1", "lagrange-curve:16", 0.0250),
        ("m2", "flat", 0.0300),
        ("m2", "phong", 0.0030),
        ("m2", "lagrange-curve:16", 0.0100),
    ];
    let rows: Vec<runner::Row> = smoothness
        .iter()
        .enumerate()
        .map(|(i, &(mesh, method, s))| runner::Row {
            context: runner::RunContext {
                experiment: "rows".into(),
                set: "main".into(),
                seq: i as u64 + 1,
                repeat: 1,
                repeats: 1,
                faces_in: 10,
                ..Default::default()
            },
            record: RunRecord {
                mesh: mesh.into(),
                method: method.into(),
                accel: "bvh".into(),
                spp: 1,
                width: 8,
                height: 8,
                faces: 10,
                triangles: 20,
                total_ms: 1.0,
                ..Default::default()
            },
            image: ImageMeasures {
                smoothness: Some(s),
                ..Default::default()
            },
        })
        .collect();
    runner::write_rows(&src.join(runner::RUNS_CSV), &rows).unwrap();
    let out = dir.join("out");
    experiment::merge(std::slice::from_ref(&src), &out).unwrap();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let table = report
        .split("## Smoothness (Table 1's claim)")
        .nth(1)
        .unwrap_or_else(|| panic!("no smoothness section:\n{report}"));
    assert!(
        table.contains("| m1 | 0.02000 | 0.00100 | 0.02500 |"),
        "{table}"
    );
    assert!(
        table.contains("| m2 | 0.03000 | 0.00300 | 0.01000 |"),
        "{table}"
    );
    assert!(
        table.contains(
            "`lagrange-curve:16` is **not smoother** than `flat` on 1 of 2 meshes: m1 \
             (0.02500 vs 0.02000)"
        ),
        "{table}"
    );
    assert!(table.contains("contradicts the paper's claim"), "{table}");
    assert!(
        table.contains(
            "`phong` is smoother than `flat` on all 2 meshes: flat's number is 10.00x to 20.00x"
        ),
        "{table}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
