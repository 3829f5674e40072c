//! The one measurement record: what one run of a mesh with a method cost and where it was
//! measured. `lagrt render --stats json`, `lagrt measure`, the experiments' `runs.csv`
//! and the TUI's log all write this type, so every front end uses the same column names.
//!
//! Also the CSV plumbing every table shares: files written whole through a synced
//! temporary file renamed into place, and logs appended one synced row at a time, so an
//! interrupted process leaves either the old or the new file, never half a row.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// What one run produced and cost, and the machine and code it ran on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub mesh: String,
    pub method: String,
    /// Smooth angle, degrees (0: off, the paper's rule).
    #[serde(default)]
    pub smooth_angle: f32,
    /// `bvh` or `brute-force`.
    pub accel: String,
    /// Samples per pixel of the shaded image.
    #[serde(default = "one_spp")]
    pub spp: u32,
    /// Vertices, polygons and triangles of the mesh as the method left it.
    pub vertices: usize,
    pub faces: usize,
    pub triangles: usize,
    pub width: u32,
    pub height: u32,
    pub threads: usize,
    pub prepare_ms: f64,
    pub bvh_ms: f64,
    pub render_ms: f64,
    /// Preparation, build and render.
    pub total_ms: f64,
    pub rays_primary: u64,
    pub rays_shadow: u64,
    pub rays_reflection: u64,
    pub triangle_tests: u64,
    pub box_tests: u64,
    /// Pixels whose value was NaN or infinite, written as black (absent in `runs.csv`
    /// files written before it was counted: 0).
    #[serde(default)]
    pub nonfinite_samples: u64,
    /// Highest live heap of the run above the level before it (0 without the counting
    /// allocator).
    pub heap_peak_bytes: usize,
    /// Heap held by the prepared mesh, its field and the accelerator.
    pub heap_retained_bytes: usize,
    /// Peak resident set of the process (Linux `VmHWM`) at the end of the run: of one
    /// job alone when the run had a process of its own (`lagrt measure`).
    pub peak_rss_bytes: Option<u64>,
    /// The machine's 1-minute load average before and after the run (Linux).
    pub load_start: Option<f64>,
    pub load_end: Option<f64>,
    /// Absent in `runs.csv` files written before the record was written whole.
    #[serde(default)]
    pub cancelled: bool,
    pub commit: String,
    /// UTC, ISO 8601.
    pub date: String,
    pub cpu: String,
    pub cores: usize,
}

/// The names of a CSV-serializable type's columns, in order.
pub fn header_of<T: Serialize>(example: &T) -> Vec<String> {
    let mut w = csv::WriterBuilder::new()
        .has_headers(true)
        .from_writer(Vec::new());
    let _ = w.serialize(example);
    let bytes = w.into_inner().unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    let mut r = csv::Reader::from_reader(text.as_bytes());
    r.headers()
        .map(|h| h.iter().map(String::from).collect())
        .unwrap_or_default()
}

/// The machine's 1-minute load average (Linux `/proc/loadavg`).
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The machine and code a run was measured on.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    pub commit: String,
    pub cpu: String,
    pub cores: usize,
}

impl Provenance {
    /// The commit of the repository holding `dir` (`git rev-parse --short HEAD`, or
    /// "unknown"), the CPU model and the core count.
    pub fn detect(dir: &Path) -> Provenance {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        let commit = std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(["rev-parse", "--short", "HEAD"])
            .stderr(std::process::Stdio::null())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown".into());
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        Provenance { commit, cpu, cores }
    }

    /// The provenance of the current directory, detected once per process.
    pub fn here() -> &'static Provenance {
        static HERE: OnceLock<Provenance> = OnceLock::new();
        HERE.get_or_init(|| Provenance::detect(Path::new(".")))
    }
}

/// Seconds since 1970-01-01T00:00:00Z from the system clock (0 if the clock is before it).
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// The current time in UTC as ISO 8601 (`2026-12-14T19:30:00Z`), from the system clock.
pub fn utc_now() -> String {
    utc_iso8601(unix_now())
}

/// Seconds since 1970-01-01T00:00:00Z as ISO 8601 (Howard Hinnant's civil-from-days).
pub fn utc_iso8601(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `path` with `.tmp` appended to its name: in the same folder, so the rename that puts
/// it in place is atomic.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Why a file could not be written, with the path; a read-only folder says so.
fn write_error(path: &Path, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::PermissionDenied {
        Error::new(format!(
            "{}: cannot write: permission denied (is the output folder read-only?)",
            path.display()
        ))
    } else {
        Error::new(format!("{}: cannot write: {e}", path.display()))
    }
}

/// Write `bytes` to `path` atomically: a temporary file in the same folder, synced, then
/// renamed over `path`. A reader (or a rerun after a crash) sees the old or the new file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_path(path);
    let io = |e| write_error(path, e);
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)?;
    // Make the rename itself durable.
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Rows of a serializable type as CSV text with a header; `header` is written alone when
/// there are no rows.
pub fn csv_text<T: Serialize>(rows: &[T], header: &[String]) -> Result<Vec<u8>> {
    if rows.is_empty() {
        return Ok(format!("{}\n", header.join(",")).into_bytes());
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| Error::new(e.to_string()))?;
    }
    w.into_inner().map_err(|e| Error::new(e.to_string()))
}

/// Append one row to the CSV log at `path`, writing the header first when the file is new
/// or empty, and sync it: a process killed after this returns keeps the row, one killed
/// during it leaves at most a partial last line, which [`read_csv`] drops.
pub fn append_csv<T: Serialize>(path: &Path, row: &T, header: &[String]) -> Result<()> {
    let io = |e| write_error(path, e);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    let mut len = f.metadata().map_err(io)?.len();
    if len > 0 {
        len = drop_torn_line(path, len).map_err(io)?;
    }
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.serialize(row).map_err(|e| Error::new(e.to_string()))?;
    let line = w.into_inner().map_err(|e| Error::new(e.to_string()))?;
    let mut bytes = Vec::new();
    if len == 0 {
        bytes.extend_from_slice(format!("{}\n", header.join(",")).as_bytes());
    }
    bytes.extend_from_slice(&line);
    f.write_all(&bytes).map_err(io)?;
    f.sync_data().map_err(io)
}

/// Cut a last line without its newline (a kill during an append) off the file of `len`
/// bytes; returns the new length.
fn drop_torn_line(path: &Path, len: u64) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    f.seek(SeekFrom::Start(len - 1))?;
    let mut last = [0u8];
    f.read_exact(&mut last)?;
    if last[0] == b'\n' {
        return Ok(len);
    }
    let mut text = Vec::new();
    f.seek(SeekFrom::Start(0))?;
    f.read_to_end(&mut text)?;
    let keep = text
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i as u64 + 1);
    f.set_len(keep)?;
    f.sync_data()?;
    Ok(keep)
}

/// Read the rows of a CSV file (none when it does not exist). A last line without its
/// newline is what a process killed while appending leaves: it is dropped, and so is a
/// trailing row that does not parse for the same reason.
pub fn read_csv<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>> {
    read_csv_with(path, |rec, header| rec.deserialize(Some(header)))
}

/// [`read_csv`] with a row built by `parse` from its fields and the file's header: for a
/// row made of several structs, each deserialised by column name.
pub fn read_csv_with<T>(
    path: &Path,
    parse: impl Fn(&csv::StringRecord, &csv::StringRecord) -> csv::Result<T>,
) -> Result<Vec<T>> {
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::new(format!("{}: cannot read: {e}", path.display()))),
    };
    let complete = match text.iter().rposition(|&b| b == b'\n') {
        Some(i) => &text[..=i],
        None => &text[..0],
    };
    let mut r = csv::Reader::from_reader(complete);
    let at =
        |i: usize, e: csv::Error| Error::new(format!("{}: row {}: {e}", path.display(), i + 1));
    let header = r.headers().map_err(|e| at(0, e))?.clone();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        rows.push(
            rec.and_then(|rec| parse(&rec, &header))
                .map_err(|e| at(i, e))?,
        );
    }
    Ok(rows)
}

/// The samples per pixel of rows written before anti-aliasing existed.
pub fn one_spp() -> u32 {
    1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Two {
        a: u32,
        b: String,
    }

    #[test]
    fn a_write_that_fails_names_the_file_and_leaves_the_old_one_intact() {
        let dir = std::env::temp_dir().join(format!("lagrt-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("time.csv");
        write_atomic(&p, b"old table\n").unwrap();
        // The temporary file cannot be made (here: a folder is in its way; on a full disk
        // or a read-only folder the same step fails), so the write fails before `p` is
        // touched.
        std::fs::create_dir(tmp_path(&p)).unwrap();
        let e = write_atomic(&p, b"new table\n").unwrap_err();
        assert!(
            e.0.starts_with(&format!("{}: cannot write", p.display())),
            "{e}"
        );
        assert_eq!(std::fs::read(&p).unwrap(), b"old table\n");
        let e = write_atomic(&dir.join("missing/x.csv"), b"").unwrap_err();
        assert!(e.0.contains("missing/x.csv: cannot write"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn appended_rows_survive_a_torn_last_line() {
        let dir = std::env::temp_dir().join(format!("lagrt-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("log.csv");
        let _ = std::fs::remove_file(&p);
        let header = header_of(&Two {
            a: 0,
            b: String::new(),
        });
        assert_eq!(header, ["a", "b"]);
        for a in 0..3 {
            append_csv(&p, &Two { a, b: "x,y".into() }, &header).unwrap();
        }
        // A kill in the middle of an append.
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"3,\"x").unwrap();
        let rows: Vec<Two> = read_csv(&p).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            rows[2],
            Two {
                a: 2,
                b: "x,y".into()
            }
        );
        // The next append replaces the torn line.
        append_csv(
            &p,
            &Two {
                a: 4,
                b: "z".into(),
            },
            &header,
        )
        .unwrap();
        let rows: Vec<Two> = read_csv(&p).unwrap();
        assert_eq!(rows.iter().map(|r| r.a).collect::<Vec<_>>(), [0, 1, 2, 4]);
        write_atomic(&p, &csv_text::<Two>(&[], &header).unwrap()).unwrap();
        assert!(read_csv::<Two>(&p).unwrap().is_empty());
        assert!(!tmp_path(&p).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn dates_are_iso_utc() {
        assert_eq!(utc_iso8601(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso8601(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_iso8601(1_797_283_845), "2026-12-14T21:30:45Z");
    }
}
