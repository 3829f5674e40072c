//! The results table: one row per finished render of the session, its comparison with
//! flat on the same mesh and settings, the running CSV log and the CSV export.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::camera::Orbit;
use super::method_panel::Effects;
use crate::experiment::runner::{utc_iso8601, utc_now, Provenance};
use crate::flow::RunRecord;
use crate::{Error, Result};

/// The log every finished render is appended to, under the current directory.
pub const LOG_PATH: &str = "results/tui-log.csv";

/// The settings that make two renders comparable: same mesh, size, effects and view.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Setting {
    pub mesh: String,
    pub width: u32,
    pub height: u32,
    pub effects: Effects,
    /// Yaw, tilt and zoom of the orbit, as bits (the same key press gives the same bits).
    pub view: [u32; 3],
}

impl Setting {
    pub fn new(
        mesh: &str,
        (width, height): (u32, u32),
        effects: Effects,
        orbit: &Orbit,
    ) -> Setting {
        Setting {
            mesh: mesh.to_string(),
            width,
            height,
            effects,
            view: [orbit.yaw_deg, orbit.pitch_deg, orbit.zoom].map(f32::to_bits),
        }
    }
}

/// One finished render: the flow's record, the effects it ran with, how it compares with
/// flat at the same setting and its error against the analytic surface.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub mesh: String,
    pub method: String,
    pub vertices: usize,
    pub faces: usize,
    pub triangles: usize,
    pub width: u32,
    pub height: u32,
    pub shadows: bool,
    pub reflections: bool,
    pub shadow_terminator: bool,
    pub ground: bool,
    /// The orbit camera: yaw and tilt in degrees, zoom.
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub zoom: f32,
    pub prepare_ms: f64,
    pub bvh_ms: f64,
    pub render_ms: f64,
    pub total_ms: f64,
    pub rays_primary: u64,
    pub rays_shadow: u64,
    pub rays_reflection: u64,
    pub heap_peak_bytes: usize,
    pub heap_retained_bytes: usize,
    /// `total_ms` over flat's at the same setting, minus one, in percent.
    pub total_increase_pct: Option<f64>,
    /// `heap_peak_bytes` over flat's at the same setting, minus one, in percent.
    pub heap_peak_increase_pct: Option<f64>,
    /// Mean angle between shading normals and the analytic surface's, degrees.
    pub angle_mean_deg: Option<f64>,
    /// Provenance, as every experiment row carries it.
    pub threads: usize,
    pub commit: String,
    pub date: String,
    pub cpu: String,
    pub cores: usize,
}

impl Row {
    /// A row from a flow record and the effects and view it ran with.
    pub fn new(
        r: &RunRecord,
        fx: &Effects,
        orbit: &Orbit,
        angle_mean_deg: Option<f64>,
        provenance: &Provenance,
    ) -> Row {
        Row {
            mesh: r.mesh.clone(),
            method: r.method.clone(),
            vertices: r.vertices,
            faces: r.faces,
            triangles: r.triangles,
            width: r.width,
            height: r.height,
            shadows: fx.shadows,
            reflections: fx.reflections,
            shadow_terminator: fx.shadow_terminator,
            ground: fx.ground,
            yaw_deg: orbit.yaw_deg,
            pitch_deg: orbit.pitch_deg,
            zoom: orbit.zoom,
            prepare_ms: r.prepare_ms,
            bvh_ms: r.bvh_ms,
            render_ms: r.render_ms,
            total_ms: r.total_ms,
            rays_primary: r.rays_primary,
            rays_shadow: r.rays_shadow,
            rays_reflection: r.rays_reflection,
            heap_peak_bytes: r.heap_peak_bytes,
            heap_retained_bytes: r.heap_retained_bytes,
            total_increase_pct: None,
            heap_peak_increase_pct: None,
            angle_mean_deg,
            threads: r.threads,
            commit: provenance.commit.clone(),
            date: utc_now(),
            cpu: provenance.cpu.clone(),
            cores: provenance.cores,
        }
    }

    /// The setting this row was rendered at.
    pub fn setting(&self) -> Setting {
        let fx = Effects {
            shadows: self.shadows,
            reflections: self.reflections,
            shadow_terminator: self.shadow_terminator,
            ground: self.ground,
        };
        let orbit = Orbit {
            yaw_deg: self.yaw_deg,
            pitch_deg: self.pitch_deg,
            zoom: self.zoom,
        };
        Setting::new(&self.mesh, (self.width, self.height), fx, &orbit)
    }

    /// True for a flat render.
    pub fn is_flat(&self) -> bool {
        self.method == "flat"
    }

    /// Fill the increases over `flat` (a flat row at the same setting).
    pub fn compare_with(&mut self, flat: &Row) {
        let pct = |a: f64, b: f64| (b > 0.0).then(|| (a / b - 1.0) * 100.0);
        self.total_increase_pct = pct(self.total_ms, flat.total_ms);
        self.heap_peak_increase_pct = pct(self.heap_peak_bytes as f64, flat.heap_peak_bytes as f64);
    }
}

/// The rows of a session.
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub rows: Vec<Row>,
    /// Flat renders kept for comparison only (the baselines rendered on demand).
    pub baselines: Vec<Row>,
}

impl Table {
    /// The flat row at `setting`: a table row or a baseline.
    pub fn flat_at(&self, setting: &Setting) -> Option<&Row> {
        self.rows
            .iter()
            .chain(&self.baselines)
            .rev()
            .find(|r| r.is_flat() && &r.setting() == setting)
    }

    /// Keep a flat render for comparisons without listing it.
    pub fn add_baseline(&mut self, row: Row) {
        self.baselines.push(row);
    }

    /// Add a finished render, compared with flat where there is one; returns the row.
    pub fn push(&mut self, mut row: Row) -> &Row {
        if let Some(flat) = self.flat_at(&row.setting()).cloned() {
            row.compare_with(&flat);
        } else if row.is_flat() {
            let own = row.clone();
            row.compare_with(&own);
        }
        self.rows.push(row);
        self.rows.last().expect("just pushed")
    }
}

/// Write rows as CSV (header first).
fn write_rows<W: Write>(out: W, rows: &[Row], header: bool) -> Result<()> {
    let mut w = csv::WriterBuilder::new()
        .has_headers(header)
        .from_writer(out);
    for r in rows {
        w.serialize(r).map_err(|e| Error::new(e.to_string()))?;
    }
    if rows.is_empty() && header {
        w.write_record(HEADER)
            .map_err(|e| Error::new(e.to_string()))?;
    }
    w.flush().map_err(|e| Error::new(e.to_string()))
}

/// The CSV header, in [`Row`]'s field order.
pub const HEADER: [&str; 31] = [
    "mesh",
    "method",
    "vertices",
    "faces",
    "triangles",
    "width",
    "height",
    "shadows",
    "reflections",
    "shadow_terminator",
    "ground",
    "yaw_deg",
    "pitch_deg",
    "zoom",
    "prepare_ms",
    "bvh_ms",
    "render_ms",
    "total_ms",
    "rays_primary",
    "rays_shadow",
    "rays_reflection",
    "heap_peak_bytes",
    "heap_retained_bytes",
    "total_increase_pct",
    "heap_peak_increase_pct",
    "angle_mean_deg",
    "threads",
    "commit",
    "date",
    "cpu",
    "cores",
];

/// Append `row` to the CSV log at `path`, writing the header when the file is new.
pub fn append_log(path: &Path, row: &Row) -> Result<()> {
    let shown = path.display();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::new(format!("{}: {e}", dir.display())))?;
    }
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::new(format!("{shown}: {e}")))?;
    let fresh = file
        .metadata()
        .map_err(|e| Error::new(format!("{shown}: {e}")))?
        .len()
        == 0;
    write_rows(file, std::slice::from_ref(row), fresh)
        .map_err(|e| Error::new(format!("{shown}: {e}")))
}

/// Export `rows` to `dir/session-YYYYMMDD-HHMMSS.csv` (UTC `unix_secs`), written to a
/// temporary file and renamed; returns the path.
pub fn export(dir: &Path, rows: &[Row], unix_secs: u64) -> Result<PathBuf> {
    fs::create_dir_all(dir).map_err(|e| Error::new(format!("{}: {e}", dir.display())))?;
    let path = dir.join(format!("session-{}.csv", timestamp(unix_secs)));
    let tmp = path.with_extension("csv.tmp");
    let shown = path.display();
    let written = fs::File::create(&tmp)
        .map_err(|e| Error::new(format!("{}: {e}", tmp.display())))
        .and_then(|f| write_rows(f, rows, true));
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(Error::new(format!("{shown}: {e}")));
    }
    fs::rename(&tmp, &path).map_err(|e| Error::new(format!("{shown}: {e}")))?;
    Ok(path)
}

/// `YYYYMMDD-HHMMSS` of a Unix time, UTC.
pub fn timestamp(unix_secs: u64) -> String {
    // 2026-12-14T19:30:05Z -> 20261214-193005
    utc_iso8601(unix_secs)
        .chars()
        .filter(|c| !matches!(c, '-' | ':' | 'Z'))
        .map(|c| if c == 'T' { '-' } else { c })
        .collect()
}

/// Bytes in a short human form: 512 B, 12.3 KiB, 4.5 MiB.
pub fn human_bytes(n: usize) -> String {
    const UNITS: [&str; 4] = ["B", "KiB", "MiB", "GiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A row with fixed measures, for tests and snapshots.
    pub(crate) fn row(mesh: &str, method: &str, total_ms: f64, heap: usize) -> Row {
        Row {
            mesh: mesh.into(),
            method: method.into(),
            vertices: 42,
            faces: 80,
            triangles: 80,
            width: 96,
            height: 64,
            shadows: true,
            reflections: true,
            shadow_terminator: true,
            ground: true,
            yaw_deg: 30.0,
            pitch_deg: 20.0,
            zoom: 1.0,
            prepare_ms: 0.5,
            bvh_ms: 1.5,
            render_ms: total_ms - 2.0,
            total_ms,
            rays_primary: 6144,
            rays_shadow: 3000,
            rays_reflection: 0,
            heap_peak_bytes: heap,
            heap_retained_bytes: heap / 2,
            total_increase_pct: None,
            heap_peak_increase_pct: None,
            angle_mean_deg: Some(2.5),
            threads: 1,
            commit: "abc1234".into(),
            date: "2026-12-14T19:30:00Z".into(),
            cpu: "test cpu".into(),
            cores: 2,
        }
    }

    #[test]
    fn rows_compare_with_flat_at_the_same_setting() {
        let mut t = Table::default();
        t.add_baseline(row("builtin:icosphere:2", "flat", 10.0, 1000));
        let r = t.push(row("builtin:icosphere:2", "phong", 15.0, 1500));
        assert_eq!(r.total_increase_pct, Some(50.0));
        assert_eq!(r.heap_peak_increase_pct, Some(50.0));
        let mut other = row("builtin:icosphere:2", "phong", 15.0, 1500);
        other.width = 10;
        assert_eq!(t.push(other).total_increase_pct, None);
        // After an orbit, flat of the old view is no baseline.
        let mut turned = row("builtin:icosphere:2", "phong", 15.0, 1500);
        turned.yaw_deg += 15.0;
        assert_eq!(t.push(turned).total_increase_pct, None);
        assert_eq!(
            t.push(row("cube", "flat", 3.0, 10)).total_increase_pct,
            Some(0.0)
        );
        assert_eq!(t.rows.len(), 4);
    }

    #[test]
    fn the_log_has_one_header_and_a_row_per_render() {
        let dir = std::env::temp_dir().join(format!("lagrt-log-{}", std::process::id()));
        let path = dir.join("results/tui-log.csv");
        let _ = fs::remove_dir_all(&dir);
        append_log(&path, &row("a", "flat", 3.0, 1)).unwrap();
        append_log(&path, &row("a", "phong", 4.0, 2)).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[0], HEADER.join(","));
        assert!(lines[2].starts_with("a,phong,"));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn export_writes_a_named_file_with_the_header() {
        let dir = std::env::temp_dir().join(format!("lagrt-export-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let p = export(&dir, &[row("a", "flat", 3.0, 1)], 1_765_738_800).unwrap();
        assert_eq!(
            p.file_name().unwrap().to_str().unwrap(),
            "session-20251214-190000.csv"
        );
        let text = fs::read_to_string(&p).unwrap();
        assert_eq!(text.lines().next().unwrap(), HEADER.join(","));
        assert_eq!(text.lines().count(), 2);
        let empty = export(&dir.join("e"), &[], 0).unwrap();
        assert_eq!(fs::read_to_string(empty).unwrap().trim(), HEADER.join(","));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn timestamps_and_sizes_read_well() {
        assert_eq!(timestamp(0), "19700101-000000");
        assert_eq!(timestamp(951_782_400), "20000229-000000");
        assert_eq!(human_bytes(512), "512 B");
        assert_eq!(human_bytes(1536), "1.5 KiB");
        assert_eq!(human_bytes(5 * 1024 * 1024), "5.0 MiB");
    }
}
