//! How well a rerun reproduces a committed experiment: the share of per-mesh cells of
//! `time.csv` whose rerun increase over flat lies inside the committed run's 95 % rerun
//! interval (and, for comparison, inside its confidence interval, which a rerun with its
//! own noise misses more often), and how far each method's average over the meshes that
//! count in averages moved. A reviewer reruns the paper suite on a machine like ours and runs
//! `lagrt experiment compare results/paper RERUN` to see whether the committed figures
//! hold; the measurement issue's target is 90 % of the cells inside and every average
//! within 3 points.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::Deserialize;

use crate::measure::record::read_csv;
use crate::{Error, Result};

/// One cell of `time.csv`: a method's increase of total time over flat on one mesh.
#[derive(Debug, Clone, Deserialize)]
struct Cell {
    mesh: String,
    method: String,
    accel: String,
    total_increase_pct: f64,
    total_increase_ci_low_pct: f64,
    total_increase_ci_high_pct: f64,
    total_increase_rerun_low_pct: f64,
    total_increase_rerun_high_pct: f64,
}

/// Which meshes count in averages, from `runs.csv`.
#[derive(Debug, Clone, Deserialize)]
struct MeshRow {
    mesh: String,
    in_average: bool,
}

/// A cell of the rerun outside the committed rerun interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Outside {
    pub mesh: String,
    pub method: String,
    pub committed: f64,
    /// The committed rerun interval.
    pub low: f64,
    pub high: f64,
    pub rerun: f64,
}

/// A method's average increase over the meshes that count, in both runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Average {
    pub method: String,
    pub committed: f64,
    pub rerun: f64,
}

/// The comparison of a rerun with a committed run.
#[derive(Debug, Clone, PartialEq)]
pub struct Stability {
    /// Cells (mesh, method other than flat) present in both runs.
    pub cells: usize,
    /// Cells outside the committed rerun interval.
    pub outside: Vec<Outside>,
    /// Cells inside the committed confidence interval.
    pub inside_ci: usize,
    pub averages: Vec<Average>,
}

impl Stability {
    /// Percentage of the cells whose rerun increase lies in the committed rerun interval.
    pub fn inside_pct(&self) -> f64 {
        self.share(self.cells - self.outside.len())
    }

    /// Percentage of the cells whose rerun increase lies in the committed confidence
    /// interval.
    pub fn inside_ci_pct(&self) -> f64 {
        self.share(self.inside_ci)
    }

    fn share(&self, n: usize) -> f64 {
        if self.cells == 0 {
            return 0.0;
        }
        100.0 * n as f64 / self.cells as f64
    }

    /// The largest move of a method's average, percentage points.
    pub fn largest_average_move(&self) -> f64 {
        self.averages
            .iter()
            .map(|a| (a.rerun - a.committed).abs())
            .fold(0.0, f64::max)
    }
}

fn cells(dir: &Path) -> Result<BTreeMap<(String, String), Cell>> {
    let path = dir.join("time.csv");
    let rows: Vec<Cell> = read_csv(&path)?;
    if rows.is_empty() {
        return Err(Error::new(format!(
            "{}: no time table (is this an experiment's result folder?)",
            path.display()
        )));
    }
    Ok(rows
        .into_iter()
        // The table's own average rows are not cells: averages are compared apart.
        .filter(|c| c.accel == "bvh" && c.method != "flat" && c.mesh != "average")
        .map(|c| ((c.mesh.clone(), c.method.clone()), c))
        .collect())
}

/// Compare the rerun in `rerun` with the committed run in `committed` (result folders of
/// one experiment file).
pub fn compare(committed: &Path, rerun: &Path) -> Result<Stability> {
    let base = cells(committed)?;
    let again = cells(rerun)?;
    let counted: BTreeMap<String, bool> = read_csv::<MeshRow>(&committed.join("runs.csv"))?
        .into_iter()
        .map(|r| (r.mesh, r.in_average))
        .collect();
    let mut outside = Vec::new();
    let mut sums: BTreeMap<&str, (f64, f64, usize)> = BTreeMap::new();
    let (mut n, mut inside_ci) = (0, 0);
    for (key, c) in &base {
        let Some(r) = again.get(key) else { continue };
        n += 1;
        let ci = c.total_increase_ci_low_pct..=c.total_increase_ci_high_pct;
        inside_ci += usize::from(ci.contains(&r.total_increase_pct));
        let (low, high) = (
            c.total_increase_rerun_low_pct,
            c.total_increase_rerun_high_pct,
        );
        if !(low..=high).contains(&r.total_increase_pct) {
            outside.push(Outside {
                mesh: c.mesh.clone(),
                method: c.method.clone(),
                committed: c.total_increase_pct,
                low,
                high,
                rerun: r.total_increase_pct,
            });
        }
        if counted.get(&c.mesh).copied().unwrap_or(false) {
            let s = sums.entry(&c.method).or_default();
            s.0 += c.total_increase_pct;
            s.1 += r.total_increase_pct;
            s.2 += 1;
        }
    }
    let averages = sums
        .into_iter()
        .map(|(m, (a, b, k))| Average {
            method: m.to_string(),
            committed: a / k as f64,
            rerun: b / k as f64,
        })
        .collect();
    Ok(Stability {
        cells: n,
        outside,
        inside_ci,
        averages,
    })
}

impl fmt::Display for Stability {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} of {} cells ({:.0} %) inside the committed 95 % rerun intervals of total time \
             over flat ({} inside the confidence intervals, {:.0} %)",
            self.cells - self.outside.len(),
            self.cells,
            self.inside_pct(),
            self.inside_ci,
            self.inside_ci_pct()
        )?;
        for o in &self.outside {
            writeln!(
                f,
                "  outside: {} {}: committed {:+.1} % [{:+.1}, {:+.1}], rerun {:+.1} %",
                o.mesh, o.method, o.committed, o.low, o.high, o.rerun
            )?;
        }
        writeln!(f, "averages over the meshes that count:")?;
        for a in &self.averages {
            writeln!(
                f,
                "  {:<28} committed {:+6.1} %  rerun {:+6.1} %  moved {:+.1} points",
                a.method,
                a.committed,
                a.rerun,
                a.rerun - a.committed
            )?;
        }
        write!(
            f,
            "largest move of an average: {:.1} points",
            self.largest_average_move()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "mesh,method,accel,total_increase_pct,total_increase_ci_low_pct,\
                          total_increase_ci_high_pct,total_increase_rerun_low_pct,\
                          total_increase_rerun_high_pct";

    fn folder(name: &str, time: &[&str]) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("lagrt-stability-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut text = format!("{HEADER}\n");
        for row in time {
            text.push_str(row);
            text.push('\n');
        }
        std::fs::write(dir.join("time.csv"), text).unwrap();
        std::fs::write(
            dir.join("runs.csv"),
            "mesh,in_average\nm1,true\nm2,true\nbunny,false\n",
        )
        .unwrap();
        dir
    }

    #[test]
    fn cells_outside_their_interval_and_moved_averages_are_found() {
        let committed = folder(
            "a",
            &[
                "m1,flat,bvh,0,0,0,0,0",
                "m1,phong,bvh,4.0,3.5,4.5,3.0,5.0",
                "m2,phong,bvh,6.0,5.5,6.5,5.0,7.0",
                "bunny,phong,bvh,2.0,1.5,2.5,1.0,3.0",
                "m1,phong,brute-force,300,295,305,290,310",
                "average,phong,bvh,4.0,3.8,4.2,3.5,4.5",
            ],
        );
        let rerun = folder(
            "b",
            &[
                "m1,flat,bvh,0,0,0,0,0",
                "m1,phong,bvh,4.5,4.0,5.0,3.5,5.5",
                "m2,phong,bvh,9.0,8.0,10.0,7.5,10.5",
                "bunny,phong,bvh,2.7,2.0,3.0,1.5,3.5",
                "m1,phong,brute-force,1,0,2,0,2",
                "average,phong,bvh,6.75,6.0,7.0,5.5,8.0",
            ],
        );
        let s = compare(&committed, &rerun).unwrap();
        // Flat, the brute-force set and the table's average rows are not cells; the bunny
        // is, but not averaged.
        assert_eq!(s.cells, 3);
        assert_eq!(s.outside.len(), 1);
        assert_eq!(
            (s.outside[0].mesh.as_str(), s.outside[0].rerun),
            ("m2", 9.0)
        );
        assert!((s.inside_pct() - 200.0 / 3.0).abs() < 1e-9);
        // m1 (4.5) is inside both of its committed intervals, the bunny (2.7) only inside
        // the wider rerun interval.
        assert_eq!(s.inside_ci, 1);
        assert_eq!(
            s.averages,
            [Average {
                method: "phong".into(),
                committed: 5.0,
                rerun: 6.75
            }]
        );
        assert_eq!(s.largest_average_move(), 1.75);
        let text = s.to_string();
        assert!(text.starts_with("2 of 3 cells (67 %) inside"), "{text}");
        assert!(
            text.contains("(1 inside the confidence intervals, 33 %)"),
            "{text}"
        );
        assert!(text.contains("outside: m2 phong"), "{text}");
        for d in [committed, rerun] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn a_folder_without_a_time_table_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("lagrt-stability-none-{}", std::process::id()));
        let e = compare(&dir, &dir).unwrap_err();
        assert!(e.0.contains("time.csv: no time table"), "{e}");
    }
}
