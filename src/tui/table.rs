//! The results table: one row per finished render of the session, its comparison with
//! flat on the same mesh and settings, the running CSV log and the CSV export.

use std::fs;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::camera::Orbit;
use super::method_panel::Effects;
use crate::flow::RunRecord;
use crate::measure::record::{append_csv, csv_text, header_of, utc_iso8601, write_atomic};
use crate::{Error, Result};

/// The log every finished render is appended to, under the current directory.
pub const LOG_PATH: &str = "results/tui-log.csv";

/// The settings that make two renders comparable: same mesh, size, samples per pixel,
/// effects and view.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Setting {
    pub mesh: String,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub effects: Effects,
    /// Yaw, tilt and zoom of the orbit, as bits (the same key press gives the same bits).
    pub view: [u32; 3],
}

impl Setting {
    pub fn new(
        mesh: &str,
        (width, height): (u32, u32),
        spp: u32,
        effects: Effects,
        orbit: &Orbit,
    ) -> Setting {
        Setting {
            mesh: mesh.to_string(),
            width,
            height,
            spp,
            effects,
            view: [orbit.yaw_deg, orbit.pitch_deg, orbit.zoom].map(f32::to_bits),
        }
    }
}

/// The workbench's scene switches and orbit camera of a render: its columns beside the
/// record's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct View {
    pub shadows: bool,
    pub reflections: bool,
    pub shadow_terminator: bool,
    pub ground: bool,
    /// The orbit camera: yaw and tilt in degrees, zoom.
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub zoom: f32,
}

impl View {
    pub fn new(fx: &Effects, orbit: &Orbit) -> View {
        View {
            shadows: fx.shadows,
            reflections: fx.reflections,
            shadow_terminator: fx.shadow_terminator,
            ground: fx.ground,
            yaw_deg: orbit.yaw_deg,
            pitch_deg: orbit.pitch_deg,
            zoom: orbit.zoom,
        }
    }

    fn effects(&self) -> Effects {
        Effects {
            shadows: self.shadows,
            reflections: self.reflections,
            shadow_terminator: self.shadow_terminator,
            ground: self.ground,
        }
    }

    fn orbit(&self) -> Orbit {
        Orbit {
            yaw_deg: self.yaw_deg,
            pitch_deg: self.pitch_deg,
            zoom: self.zoom,
        }
    }
}

/// How a render compares with flat at its setting and with the true surface.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Versus {
    /// `total_ms` over flat's at the same setting, minus one, in percent.
    pub total_increase_pct: Option<f64>,
    /// `heap_peak_bytes` over flat's at the same setting, minus one, in percent.
    pub heap_peak_increase_pct: Option<f64>,
    /// Mean angle, degrees, between the shading normal at each pixel's hit and the true
    /// surface's normal at the closest point to that hit (the accuracy experiment's
    /// `normal_err_mean_deg`); empty without an analytic surface.
    pub normal_err_mean_deg: Option<f64>,
}

/// One finished render: the one measurement record (as `runs.csv` and `--stats json`
/// write it), the view it ran with, and how it compares.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub record: RunRecord,
    pub view: View,
    pub versus: Versus,
}

impl Row {
    /// A row from a record, the effects and view it ran with, and its normal error.
    pub fn new(
        record: RunRecord,
        fx: &Effects,
        orbit: &Orbit,
        normal_err_mean_deg: Option<f64>,
    ) -> Row {
        Row {
            record,
            view: View::new(fx, orbit),
            versus: Versus {
                normal_err_mean_deg,
                ..Default::default()
            },
        }
    }

    /// The setting this row was rendered at.
    pub fn setting(&self) -> Setting {
        let r = &self.record;
        Setting::new(
            &r.mesh,
            (r.width, r.height),
            r.spp,
            self.view.effects(),
            &self.view.orbit(),
        )
    }

    /// True for a flat render.
    pub fn is_flat(&self) -> bool {
        self.record.method == "flat"
    }

    /// Fill the increases over `flat` (a flat row at the same setting).
    pub fn compare_with(&mut self, flat: &RunRecord) {
        let pct = |a: f64, b: f64| (b > 0.0).then(|| (a / b - 1.0) * 100.0);
        let r = &self.record;
        self.versus.total_increase_pct = pct(r.total_ms, flat.total_ms);
        self.versus.heap_peak_increase_pct =
            pct(r.heap_peak_bytes as f64, flat.heap_peak_bytes as f64);
    }

    /// The row as CSV columns: the record's, the view's, the comparison's.
    fn columns(&self) -> (&RunRecord, &View, &Versus) {
        (&self.record, &self.view, &self.versus)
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
        if let Some(flat) = self.flat_at(&row.setting()) {
            let flat = flat.record.clone();
            row.compare_with(&flat);
        } else if row.is_flat() {
            let own = row.record.clone();
            row.compare_with(&own);
        }
        self.rows.push(row);
        self.rows.last().expect("just pushed")
    }
}

/// The CSV header of the rows.
fn header(row: &Row) -> Vec<String> {
    header_of(&row.columns())
}

/// Append `row` to the CSV log at `path` (synced, the header first when the file is new).
/// A log whose header is not this version's (older columns) is kept under a dated name
/// and a new one begun, so none of its rows is lost or read under the wrong columns; the
/// kept name is returned.
pub fn append_log(path: &Path, row: &Row, unix_secs: u64) -> Result<Option<PathBuf>> {
    let shown = path.display();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::new(format!("{}: {e}", dir.display())))?;
    }
    let header = header(row);
    let first_line = fs::read_to_string(path)
        .ok()
        .and_then(|t| t.lines().next().map(String::from));
    let kept = match first_line {
        Some(line) if line != header.join(",") => {
            let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("log");
            let old = path.with_file_name(format!("{stem}-{}.csv", timestamp(unix_secs)));
            fs::rename(path, &old).map_err(|e| Error::new(format!("{shown}: {e}")))?;
            Some(old)
        }
        _ => None,
    };
    append_csv(path, &row.columns(), &header)?;
    Ok(kept)
}

/// Export `rows` to `dir/session-YYYYMMDD-HHMMSS.csv` (UTC `unix_secs`), written whole
/// and renamed into place; returns the path. An empty table is an error: there is nothing
/// to export.
pub fn export(dir: &Path, rows: &[Row], unix_secs: u64) -> Result<PathBuf> {
    let Some(first) = rows.first() else {
        return Err(Error::new("nothing to export yet: no render has finished"));
    };
    fs::create_dir_all(dir).map_err(|e| Error::new(format!("{}: {e}", dir.display())))?;
    let path = dir.join(format!("session-{}.csv", timestamp(unix_secs)));
    let columns: Vec<_> = rows.iter().map(Row::columns).collect();
    write_atomic(&path, &csv_text(&columns, &header(first))?)?;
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
        let record = RunRecord {
            mesh: mesh.into(),
            method: method.into(),
            smooth_angle: 0.0,
            accel: "bvh".into(),
            spp: 1,
            vertices: 42,
            faces: 80,
            triangles: 80,
            width: 96,
            height: 64,
            threads: 1,
            prepare_ms: 0.5,
            bvh_ms: 1.5,
            render_ms: total_ms - 2.0,
            total_ms,
            rays_primary: 6144,
            rays_shadow: 3000,
            rays_reflection: 0,
            triangle_tests: 90_000,
            box_tests: 120_000,
            nonfinite_samples: 0,
            heap_peak_bytes: heap,
            heap_retained_bytes: heap / 2,
            peak_rss_bytes: None,
            load_start: None,
            load_end: None,
            cancelled: false,
            commit: "abc1234".into(),
            date: "2026-12-14T19:30:00Z".into(),
            cpu: "test cpu".into(),
            cores: 2,
        };
        let orbit = Orbit {
            yaw_deg: 30.0,
            pitch_deg: 20.0,
            zoom: 1.0,
        };
        Row::new(record, &Effects::default(), &orbit, Some(2.5))
    }

    #[test]
    fn rows_compare_with_flat_at_the_same_setting() {
        let mut t = Table::default();
        t.add_baseline(row("builtin:icosphere:2", "flat", 10.0, 1000));
        let r = t.push(row("builtin:icosphere:2", "phong", 15.0, 1500));
        assert_eq!(r.versus.total_increase_pct, Some(50.0));
        assert_eq!(r.versus.heap_peak_increase_pct, Some(50.0));
        let mut other = row("builtin:icosphere:2", "phong", 15.0, 1500);
        other.record.width = 10;
        assert_eq!(t.push(other).versus.total_increase_pct, None);
        // After an orbit, flat of the old view is no baseline; nor at other samples.
        let mut turned = row("builtin:icosphere:2", "phong", 15.0, 1500);
        turned.view.yaw_deg += 15.0;
        assert_eq!(t.push(turned).versus.total_increase_pct, None);
        let mut sampled = row("builtin:icosphere:2", "phong", 15.0, 1500);
        sampled.record.spp = 4;
        assert_eq!(t.push(sampled).versus.total_increase_pct, None);
        assert_eq!(
            t.push(row("cube", "flat", 3.0, 10))
                .versus
                .total_increase_pct,
            Some(0.0)
        );
        assert_eq!(t.rows.len(), 5);
    }

    /// The log's and the export's columns: the record's (as `runs.csv`), the view's, the
    /// comparison's.
    fn expected_header() -> String {
        let record = header_of(&row("a", "flat", 3.0, 1).record).join(",");
        format!(
            "{record},shadows,reflections,shadow_terminator,ground,yaw_deg,pitch_deg,zoom,\
             total_increase_pct,heap_peak_increase_pct,normal_err_mean_deg"
        )
    }

    #[test]
    fn the_log_has_one_header_and_a_row_per_render() {
        let dir = std::env::temp_dir().join(format!("lagrt-log-{}", std::process::id()));
        let path = dir.join("results/tui-log.csv");
        let _ = fs::remove_dir_all(&dir);
        assert_eq!(
            append_log(&path, &row("a", "flat", 3.0, 1), 0).unwrap(),
            None
        );
        append_log(&path, &row("a", "phong", 4.0, 2), 0).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[0], expected_header());
        assert!(lines[0].starts_with("mesh,method,smooth_angle,accel,spp,"));
        assert!(lines[2].starts_with("a,phong,"));
        assert!(lines[2].ends_with(",2.5"), "{}", lines[2]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_log_with_older_columns_is_kept_aside_not_appended_to() {
        let dir = std::env::temp_dir().join(format!("lagrt-oldlog-{}", std::process::id()));
        let path = dir.join("tui-log.csv");
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let old = "mesh,method,angle_mean_deg\na,flat,4.0\n";
        fs::write(&path, old).unwrap();
        let kept = append_log(&path, &row("a", "phong", 4.0, 2), 1_765_738_800)
            .unwrap()
            .expect("the old log is kept aside");
        assert_eq!(kept, dir.join("tui-log-20251214-190000.csv"));
        assert_eq!(fs::read_to_string(&kept).unwrap(), old);
        let text = fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next(), Some(expected_header().as_str()));
        assert_eq!(text.lines().count(), 2);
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
        assert_eq!(text.lines().next().unwrap(), expected_header());
        assert_eq!(text.lines().count(), 2);
        let empty = export(&dir.join("e"), &[], 0).unwrap_err();
        assert!(empty.0.contains("nothing to export"), "{empty}");
        assert!(!dir.join("e").exists());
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
