//! The experiment runner end to end: a tiny experiment writes every table with the right
//! columns and rows, shards merge into the same tables, a rerun resumes, the accuracy
//! measures rank methods as they must, and bad files name the bad key.
//!
//! The tiny experiment's methods: flat, phong, and simple subdivision (`simple:1`), so the
//! tables see a method that changes the face count.

use std::path::{Path, PathBuf};

use lagrt::experiment::{self, runner, Experiment, RunOptions, Shard};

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

/// A table without the columns that depend on timing, the clock or the allocator's
/// neighbours (other tests run in parallel in this process).
fn without_timing(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let (h, rows) = read_csv(path);
    let keep: Vec<usize> = (0..h.len())
        .filter(|&i| {
            let c = &h[i];
            !(c.ends_with("_ms")
                || c.ends_with("_pct")
                || c.ends_with("_bytes")
                || c == "brute_force_over_bvh"
                || c == "date")
        })
        .collect();
    let pick = |r: &Vec<String>| keep.iter().map(|&i| r[i].clone()).collect::<Vec<_>>();
    (pick(&h), rows.iter().map(pick).collect())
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
            "angle_mean_deg",
            "angle_p95_deg",
            "angle_max_deg",
            "angle_pixels",
            "rmse",
            "psnr_db",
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
    let am = col(&ah, "angle_mean_deg");
    assert!(ar.iter().all(|r| r[am].parse::<f64>().unwrap() > 0.0));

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
name = "ico1"
source = "builtin:icosphere:1"
family = "ico"
level = 1
[[meshes]]
name = "ico2"
source = "builtin:icosphere:2"
family = "ico"
level = 2
[[meshes]]
name = "ico3"
source = "builtin:icosphere:3"
family = "ico"
level = 3
"#;
    let e = Experiment::parse(text, "acc", Path::new(".")).unwrap();
    let out = scratch("accuracy");
    run(&e, &out, None);
    let (h, rows) = read_csv(&out.join("accuracy.csv"));
    let err = |mesh: &str, method: &str| -> f64 {
        rows.iter()
            .find(|r| r[col(&h, "mesh")] == mesh && r[col(&h, "method")] == method)
            .map(|r| r[col(&h, "angle_mean_deg")].parse().unwrap())
            .unwrap_or_else(|| panic!("no row {mesh} {method}"))
    };
    assert!(
        err("ico3", "phong") < err("ico3", "flat"),
        "phong {} vs flat {}",
        err("ico3", "phong"),
        err("ico3", "flat")
    );
    for m in ["phong", "phong:area"] {
        let e: Vec<f64> = ["ico1", "ico2", "ico3"].iter().map(|l| err(l, m)).collect();
        assert!(e[0] > e[1] && e[1] > e[2], "{m}: {e:?}");
    }
    // Smooth shading is smoother than flat on the same mesh, by the smoothness number.
    let smooth = |method: &str| -> f64 {
        rows.iter()
            .find(|r| r[col(&h, "mesh")] == "ico2" && r[col(&h, "method")] == method)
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
outputs = ["time", "baseline"]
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
    let report = std::fs::read_to_string(out.join("report.md")).unwrap_or_default();
    assert!(report.is_empty() || report.contains("icosphere:2 phong"));
    let (_, rows) = read_csv(&out.join("baseline.csv"));
    assert_eq!(rows.len(), 1 + 1, "one mesh and the average");
    let _ = std::fs::remove_dir_all(&out);
}
