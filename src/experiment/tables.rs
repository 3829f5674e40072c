//! Tables like the paper's, as a pure function of the rows of `runs.csv`: the same rows
//! give the same tables, whether they came from one run or from merged shards.
//!
//! Columns are named with their units (`render_ms`, `heap_peak_bytes`, `_pct`). Each file
//! is written to a temporary file and renamed into place.

use std::path::{Path, PathBuf};

#[cfg(feature = "plot")]
use super::plot;
use super::report;
use super::runner::{self, Job, Row, Set};
use super::spec::{Experiment, Output};
use crate::error::{Error, Result};
use crate::flow::AccelKind;
use crate::measure::median;
use crate::measure::record;
use crate::method::Method;

/// The increase of `v` over `base` in percent, the paper's measure: `(v - base) / base *
/// 100`. Exactly 0 for `v == base`.
pub fn increase_pct(v: f64, base: f64) -> Option<f64> {
    (base > 0.0 && v.is_finite()).then(|| (v - base) / base * 100.0)
}

/// Resamples of each bootstrap interval.
const RESAMPLES: usize = 2000;

/// SplitMix64: the bootstrap's fixed-seed generator, so the same rows give the same
/// intervals in a single run and in merged shards.
struct SplitMix(u64);

impl SplitMix {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) % n as u64) as usize
    }
}

/// The increase of a method over flat on one mesh: the median over the round-robin rounds
/// of the increase of the method's run over flat's run of the same round, in percent.
///
/// Pairing by round is what the interleaved design is for: a burst of outside load that
/// slows one round slows both runs of its pair, and their ratio cancels it, where the
/// ratio of two separate medians does not. On three runs of the paper suite this halved the
/// width of the 95 % intervals. `None` without a pair.
pub fn paired_increase(pairs: &[(f64, f64)]) -> Option<f64> {
    let mut v: Vec<f64> = pairs
        .iter()
        .map(|&(x, base)| increase_pct(x, base))
        .collect::<Option<_>>()?;
    median(&mut v)
}

/// The mean over `groups` (one per mesh, each its `(method, flat)` pairs of runs by
/// round) of the paired increase: a cell's estimate for one group, a table's average row
/// for several.
pub fn mean_increase(groups: &[Vec<(f64, f64)>]) -> Option<f64> {
    let v: Vec<f64> = groups
        .iter()
        .map(|g| paired_increase(g))
        .collect::<Option<_>>()?;
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The two 95 % intervals of an increase, in percent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intervals {
    /// Where the increase itself lies: the percentile bootstrap interval.
    pub ci: (f64, f64),
    /// Where a rerun's estimate of it lands: the estimate plus the 2.5 % and 97.5 %
    /// quantiles of the difference of two independent bootstrap replicates. A rerun
    /// carries its own noise besides this run's, so it falls inside even an exact
    /// confidence interval only about 83 % of the time (|Z| < 1.96 / sqrt 2); this
    /// interval, about sqrt 2 wider, is the one `experiment compare` checks a rerun against.
    pub rerun: (f64, f64),
}

/// The bootstrap intervals of [`mean_increase`]: a resample draws pairs with replacement
/// within every group. `None` without a group of at least two pairs.
pub fn increase_intervals(groups: &[Vec<(f64, f64)>]) -> Option<Intervals> {
    if groups.is_empty() || groups.iter().any(|g| g.len() < 2) {
        return None;
    }
    let estimate = mean_increase(groups)?;
    let mut rng = SplitMix(0x5eed);
    let mut means = Vec::with_capacity(RESAMPLES);
    let mut resample = Vec::new();
    for _ in 0..RESAMPLES {
        let mut sum = 0.0;
        for g in groups {
            resample.clear();
            resample.extend((0..g.len()).map(|_| g[rng.below(g.len())]));
            sum += paired_increase(&resample)?;
        }
        means.push(sum / groups.len() as f64);
    }
    // Replicates i and i + R/2 come from independent resamples.
    let mut diffs: Vec<f64> = (0..RESAMPLES)
        .map(|i| means[i] - means[(i + RESAMPLES / 2) % RESAMPLES])
        .collect();
    let quantiles = |v: &mut Vec<f64>| {
        v.sort_by(|x, y| x.total_cmp(y));
        let at = |q: f64| v[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
        (at(0.025), at(0.975))
    };
    let (lo, hi) = quantiles(&mut diffs);
    Some(Intervals {
        ci: quantiles(&mut means),
        rerun: (estimate + lo, estimate + hi),
    })
}

/// The pairs `(s, flat)` of a measure of runs with the same repeat number: the runs of
/// one round-robin round.
pub fn pairs(s: &Stats, flat: &Stats, f: fn(&Row) -> f64) -> Vec<(f64, f64)> {
    s.runs_of
        .iter()
        .filter_map(|r| {
            flat.runs_of
                .iter()
                .find(|b| b.context.repeat == r.context.repeat)
                .map(|b| (f(r), f(b)))
        })
        .collect()
}

/// The per-mesh pair groups of the jobs in `of`, each against the flat job of its mesh.
fn groups(all: &[Stats], of: &[&Stats], f: fn(&Row) -> f64) -> Option<Vec<Vec<(f64, f64)>>> {
    of.iter()
        .map(|s| flat_of(all, s).map(|flat| pairs(s, flat, f)))
        .collect()
}

/// The increase of `s` over the flat job of its mesh, set, accelerator and size (see
/// [`paired_increase`]); 0 for flat itself.
pub fn increase_over_flat(all: &[Stats], s: &Stats, f: fn(&Row) -> f64) -> Option<f64> {
    mean_increase(&groups(all, &[s], f)?)
}

/// The intervals of `s`'s increase over flat of its mesh, or of the average over the
/// meshes in `of` (each against its own flat).
pub fn intervals_of(all: &[Stats], of: &[&Stats], f: fn(&Row) -> f64) -> Option<Intervals> {
    increase_intervals(&groups(all, of, f)?)
}

/// The measured runs of one job, summarised.
#[derive(Debug, Clone)]
pub struct Stats<'a> {
    pub job: Job,
    /// The first measured run (faces, image measures, provenance).
    pub row: &'a Row,
    /// Every measured run, by repeat.
    pub runs_of: Vec<&'a Row>,
    /// The most recent date of the runs.
    pub date: &'a str,
    pub runs: usize,
    pub prepare_ms: f64,
    pub bvh_ms: f64,
    pub render_ms: f64,
    pub total_ms: f64,
    pub heap_peak_bytes: f64,
    pub heap_retained_bytes: f64,
    pub peak_rss_bytes: Option<u64>,
}

impl Stats<'_> {
    pub fn mesh(&self) -> &str {
        &self.row.record.mesh
    }
    pub fn method(&self) -> &str {
        &self.row.record.method
    }
}

/// The jobs of the plan that have rows, in plan order, with medians of their runs.
pub fn summarize<'a>(e: &Experiment, rows: &'a [Row]) -> Vec<Stats<'a>> {
    runner::plan(e)
        .into_iter()
        .filter_map(|job| {
            let mut runs: Vec<&Row> = rows.iter().filter(|r| job.matches(e, r)).collect();
            runs.sort_by_key(|r| r.context.repeat);
            let row = *runs.first()?;
            let med = |f: fn(&Row) -> f64| {
                let mut v: Vec<f64> = runs.iter().map(|r| f(r)).collect();
                median(&mut v).unwrap_or(0.0)
            };
            Some(Stats {
                row,
                date: runs
                    .iter()
                    .map(|r| r.record.date.as_str())
                    .max()
                    .unwrap_or(""),
                runs: runs.len(),
                prepare_ms: med(|r| r.record.prepare_ms),
                bvh_ms: med(|r| r.record.bvh_ms),
                render_ms: med(|r| r.record.render_ms),
                total_ms: med(|r| r.record.total_ms),
                heap_peak_bytes: med(|r| r.record.heap_peak_bytes as f64),
                heap_retained_bytes: med(|r| r.record.heap_retained_bytes as f64),
                peak_rss_bytes: runs.iter().filter_map(|r| r.record.peak_rss_bytes).max(),
                runs_of: runs,
                job,
            })
        })
        .collect()
}

/// The flat job of the same mesh, set, accelerator and size as `s`.
pub fn flat_of<'a, 'b>(all: &'b [Stats<'a>], s: &Stats) -> Option<&'b Stats<'a>> {
    all.iter().find(|o| {
        o.job.method == Method::Flat
            && o.job.mesh == s.job.mesh
            && o.job.set == s.job.set
            && o.job.accel == s.job.accel
            && (o.job.width, o.job.height) == (s.job.width, s.job.height)
    })
}

/// A number with `d` decimals; empty for none.
pub fn num(v: Option<f64>, d: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.d$}"),
        Some(x) if x.is_nan() => String::new(),
        Some(x) => (if x > 0.0 { "inf" } else { "-inf" }).into(),
        None => String::new(),
    }
}

fn int(v: f64) -> String {
    format!("{}", v.round() as i64)
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// The provenance columns every table row ends with.
pub const PROVENANCE: [&str; 9] = [
    "width", "height", "threads", "repeats", "runs", "commit", "date", "cpu", "cores",
];

fn provenance(s: &Stats) -> Vec<String> {
    let r = s.row;
    vec![
        r.record.width.to_string(),
        r.record.height.to_string(),
        r.record.threads.to_string(),
        r.context.repeats.to_string(),
        s.runs.to_string(),
        r.record.commit.clone(),
        s.date.to_string(),
        r.record.cpu.clone(),
        r.record.cores.to_string(),
    ]
}

fn blank_provenance() -> Vec<String> {
    vec![String::new(); PROVENANCE.len()]
}

/// A table: header and rows of strings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    fn new(cols: &[&str]) -> Table {
        Table::with(cols, &[])
    }

    /// A table whose columns `cols` are followed by the increases over flat of the
    /// `measures` (`total` gives `total_increase_pct`) and then their intervals, in the
    /// order [`intervals`] fills them.
    fn with(cols: &[&str], measures: &[&str]) -> Table {
        let increases = measures.iter().map(|m| format!("{m}_increase_pct"));
        let intervals = measures.iter().flat_map(|m| {
            ["ci_low", "ci_high", "rerun_low", "rerun_high"]
                .map(|k| format!("{m}_increase_{k}_pct"))
        });
        Table {
            header: cols
                .iter()
                .map(|s| s.to_string())
                .chain(increases)
                .chain(intervals)
                .chain(PROVENANCE.iter().map(|s| s.to_string()))
                .collect(),
            rows: Vec::new(),
        }
    }

    /// The value of column `col` in row `i`.
    pub fn get(&self, i: usize, col: &str) -> Option<&str> {
        let c = self.header.iter().position(|h| h == col)?;
        self.rows.get(i)?.get(c).map(String::as_str)
    }

    /// Write as CSV through a temporary file renamed into place.
    pub fn write(&self, path: &Path) -> Result<()> {
        let err = |e: &dyn std::fmt::Display| Error::new(format!("{}: {e}", path.display()));
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(&self.header).map_err(|e| err(&e))?;
        for r in &self.rows {
            w.write_record(r).map_err(|e| err(&e))?;
        }
        let bytes = w.into_inner().map_err(|e| err(&e))?;
        record::write_atomic(path, &bytes)
    }
}

/// The means over the meshes that count in averages, per method, of `cols(stats)`
/// values (one per numeric column, `None` where missing).
fn averages(
    e: &Experiment,
    all: &[Stats],
    set: Set,
    accel: AccelKind,
    cols: &dyn Fn(&Stats) -> Vec<Option<f64>>,
) -> Vec<(Method, usize, Vec<Option<f64>>)> {
    let methods: Vec<Method> = match set {
        Set::Main => e.methods.clone(),
        Set::Baseline => e
            .brute_force
            .as_ref()
            .map(|b| b.methods.clone())
            .unwrap_or_default(),
        Set::Extra(i) => e.sets[i].methods.clone(),
    };
    methods
        .into_iter()
        .filter_map(|m| {
            let of: Vec<Vec<Option<f64>>> = all
                .iter()
                .filter(|s| {
                    s.job.method == m
                        && s.job.set == set
                        && s.job.accel == accel
                        && s.row.context.in_average
                })
                .map(cols)
                .collect();
            let n = of.len();
            if n == 0 {
                return None;
            }
            let width = of[0].len();
            let means = (0..width)
                .map(|c| {
                    let v: Vec<f64> = of.iter().filter_map(|r| r[c]).collect();
                    (v.len() == n).then(|| v.iter().sum::<f64>() / n as f64)
                })
                .collect();
            Some((m, n, means))
        })
        .collect()
}

/// Table 2: faces and triangles per mesh and method.
pub fn faces(all: &[Stats]) -> Table {
    let mut t = Table::new(&[
        "mesh",
        "source",
        "method",
        "faces_in",
        "faces",
        "triangles",
        "face_ratio",
    ]);
    for s in all.iter().filter(|s| s.job.set == Set::Main) {
        let r = s.row;
        let mut row = vec![
            r.record.mesh.clone(),
            r.context.source.clone(),
            r.record.method.clone(),
            r.context.faces_in.to_string(),
            r.record.faces.to_string(),
            r.record.triangles.to_string(),
            num(
                Some(r.record.faces as f64 / r.context.faces_in.max(1) as f64),
                3,
            ),
        ];
        row.extend(provenance(s));
        t.rows.push(row);
    }
    t
}

/// Table 3: median phase times and the increase over flat; average rows at the end.
pub fn time(e: &Experiment, all: &[Stats]) -> Table {
    let mut t = Table::with(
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
        ],
        &["render", "total"],
    );
    let incr = |s: &Stats| {
        (
            increase_over_flat(all, s, RENDER),
            increase_over_flat(all, s, TOTAL),
        )
    };
    for s in all.iter().filter(|s| s.job.set == Set::Main) {
        let (ri, ti) = incr(s);
        let mut row = vec![
            s.row.record.mesh.clone(),
            s.row.record.method.clone(),
            s.row.record.accel.clone(),
            s.row.record.faces.to_string(),
            s.row.record.triangles.to_string(),
            num(Some(s.prepare_ms), 3),
            num(Some(s.bvh_ms), 3),
            num(Some(s.render_ms), 3),
            num(Some(s.total_ms), 3),
            num(ri, 2),
            num(ti, 2),
        ];
        row.extend(intervals(all, &[s], &[RENDER, TOTAL]));
        row.extend(provenance(s));
        t.rows.push(row);
    }
    for (m, _, v) in averages(e, all, Set::Main, AccelKind::Bvh, &|s| {
        let (ri, ti) = incr(s);
        vec![
            Some(s.prepare_ms),
            Some(s.bvh_ms),
            Some(s.render_ms),
            Some(s.total_ms),
            ri,
            ti,
        ]
    }) {
        let mut row = vec![
            "average".into(),
            m.to_string(),
            "bvh".into(),
            String::new(),
            String::new(),
        ];
        row.extend(v[..4].iter().map(|x| num(*x, 3)));
        row.extend(v[4..].iter().map(|x| num(*x, 2)));
        row.extend(intervals(all, &averaged(all, m), &[RENDER, TOTAL]));
        row.extend(blank_provenance());
        t.rows.push(row);
    }
    t
}

/// Table 4: heap peak and retained bytes (medians), peak RSS, and the increase over flat.
pub fn memory(e: &Experiment, all: &[Stats]) -> Table {
    let mut t = Table::with(
        &[
            "mesh",
            "method",
            "faces",
            "triangles",
            "heap_peak_bytes",
            "heap_retained_bytes",
            "peak_rss_bytes",
        ],
        &["heap_peak", "heap_retained"],
    );
    let incr = |s: &Stats| {
        (
            increase_over_flat(all, s, HEAP_PEAK),
            increase_over_flat(all, s, HEAP_RETAINED),
        )
    };
    for s in all.iter().filter(|s| s.job.set == Set::Main) {
        let (pi, ri) = incr(s);
        let mut row = vec![
            s.row.record.mesh.clone(),
            s.row.record.method.clone(),
            s.row.record.faces.to_string(),
            s.row.record.triangles.to_string(),
            int(s.heap_peak_bytes),
            int(s.heap_retained_bytes),
            opt(s.peak_rss_bytes),
            num(pi, 2),
            num(ri, 2),
        ];
        row.extend(intervals(all, &[s], &[HEAP_PEAK, HEAP_RETAINED]));
        row.extend(provenance(s));
        t.rows.push(row);
    }
    for (m, _, v) in averages(e, all, Set::Main, AccelKind::Bvh, &|s| {
        let (pi, ri) = incr(s);
        vec![Some(s.heap_peak_bytes), Some(s.heap_retained_bytes), pi, ri]
    }) {
        let mut row = vec![
            "average".into(),
            m.to_string(),
            String::new(),
            String::new(),
            v[0].map(int).unwrap_or_default(),
            v[1].map(int).unwrap_or_default(),
            String::new(),
            num(v[2], 2),
            num(v[3], 2),
        ];
        row.extend(intervals(
            all,
            &averaged(all, m),
            &[HEAP_PEAK, HEAP_RETAINED],
        ));
        row.extend(blank_provenance());
        t.rows.push(row);
    }
    t
}

/// Measures of a run that the tables give intervals for.
pub const RENDER: fn(&Row) -> f64 = |r| r.record.render_ms;
pub const TOTAL: fn(&Row) -> f64 = |r| r.record.total_ms;
pub const HEAP_PEAK: fn(&Row) -> f64 = |r| r.record.heap_peak_bytes as f64;
pub const HEAP_RETAINED: fn(&Row) -> f64 = |r| r.record.heap_retained_bytes as f64;

/// The main-set BVH jobs of `method` on the meshes that count in averages.
pub fn averaged<'a, 'b>(all: &'b [Stats<'a>], method: Method) -> Vec<&'b Stats<'a>> {
    all.iter()
        .filter(|s| {
            s.job.method == method
                && s.job.set == Set::Main
                && s.job.accel == AccelKind::Bvh
                && s.row.context.in_average
        })
        .collect()
}

/// Per measure, the low and high columns of the confidence interval and of the rerun
/// interval (blank where there are none).
fn intervals(all: &[Stats], of: &[&Stats], measures: &[fn(&Row) -> f64]) -> Vec<String> {
    measures
        .iter()
        .flat_map(|&f| {
            let i = intervals_of(all, of, f);
            [
                num(i.map(|i| i.ci.0), 2),
                num(i.map(|i| i.ci.1), 2),
                num(i.map(|i| i.rerun.0), 2),
                num(i.map(|i| i.rerun.1), 2),
            ]
        })
        .collect()
}

/// The brute-force comparison: the same frame with a BVH and with every ray against every
/// triangle (the paper's renderer), and the increases over flat under each.
pub fn baseline(e: &Experiment, all: &[Stats]) -> Table {
    let mut t = Table::new(&[
        "mesh",
        "method",
        "faces",
        "triangles",
        "bvh_total_ms",
        "brute_force_total_ms",
        "brute_force_over_bvh",
        "bvh_increase_pct",
        "brute_force_increase_pct",
    ]);
    let pair = |s: &Stats| {
        let bf = all.iter().find(|o| {
            o.job.set == Set::Baseline
                && o.job.accel == AccelKind::BruteForce
                && o.job.mesh == s.job.mesh
                && o.job.method == s.job.method
        });
        let bi = increase_over_flat(all, s, TOTAL);
        let fi = bf.and_then(|b| increase_over_flat(all, b, TOTAL));
        (bf, bi, fi)
    };
    let bvh = |s: &&Stats| s.job.set == Set::Baseline && s.job.accel == AccelKind::Bvh;
    for s in all.iter().filter(bvh) {
        let (bf, bi, fi) = pair(s);
        let mut row = vec![
            s.row.record.mesh.clone(),
            s.row.record.method.clone(),
            s.row.record.faces.to_string(),
            s.row.record.triangles.to_string(),
            num(Some(s.total_ms), 3),
            num(bf.map(|b| b.total_ms), 3),
            num(bf.map(|b| b.total_ms / s.total_ms.max(1e-9)), 2),
            num(bi, 2),
            num(fi, 2),
        ];
        row.extend(provenance(s));
        t.rows.push(row);
    }
    for (m, _, v) in averages(e, all, Set::Baseline, AccelKind::Bvh, &|s| {
        let (bf, bi, fi) = pair(s);
        vec![
            Some(s.total_ms),
            bf.map(|b| b.total_ms),
            bf.map(|b| b.total_ms / s.total_ms.max(1e-9)),
            bi,
            fi,
        ]
    }) {
        let mut row = vec![
            "average".into(),
            m.to_string(),
            String::new(),
            String::new(),
        ];
        row.extend([
            num(v[0], 3),
            num(v[1], 3),
            num(v[2], 2),
            num(v[3], 2),
            num(v[4], 2),
        ]);
        row.extend(blank_provenance());
        t.rows.push(row);
    }
    t
}

/// Error against the analytic surface per mesh, level and method, with what it cost: the
/// three errors measured apart (normal at the closest point, position in bounding radii,
/// silhouette), the camera-free surface normal error, and RMSE / PSNR over the pixels
/// both masks share (`shared_px`).
pub fn accuracy(all: &[Stats]) -> Table {
    let mut t = Table::new(&[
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
    ]);
    for s in all
        .iter()
        .filter(|s| s.job.set == Set::Main && s.row.image.silhouette_px.is_some())
    {
        let r = s.row;
        let mut row = vec![
            r.context.family.clone(),
            r.context.level.to_string(),
            r.record.mesh.clone(),
            r.record.method.clone(),
            r.context.faces_in.to_string(),
            r.record.faces.to_string(),
            r.record.triangles.to_string(),
            num(r.image.normal_err_mean_deg, 4),
            num(r.image.normal_err_p95_deg, 4),
            num(r.image.normal_err_max_deg, 4),
            num(r.image.position_err_mean, 6),
            num(r.image.position_err_max, 6),
            num(r.image.silhouette_err_pct, 3),
            opt(r.image.silhouette_px),
            num(r.image.normal_err_surface_deg, 4),
            num(r.image.rmse, 6),
            num(r.image.psnr_db, 3),
            opt(r.image.shared_px),
            num(r.image.smoothness, 6),
            num(r.image.ref_smoothness, 6),
            num(Some(s.prepare_ms), 3),
            num(Some(s.bvh_ms), 3),
            num(Some(s.render_ms), 3),
            num(Some(s.total_ms), 3),
            int(s.heap_peak_bytes),
            int(s.heap_retained_bytes),
        ];
        row.extend(provenance(s));
        t.rows.push(row);
    }
    t
}

/// One of the errors of the accuracy experiment, as the plot and the report show it.
pub struct ErrorKind {
    pub name: &'static str,
    /// Axis label with the unit.
    pub axis: &'static str,
    pub value: fn(&Stats) -> Option<f64>,
}

/// The three errors measured apart.
pub const ERROR_KINDS: [ErrorKind; 3] = [
    ErrorKind {
        name: "normal",
        axis: "mean normal error (degrees)",
        value: |s| s.row.image.normal_err_mean_deg,
    },
    ErrorKind {
        name: "position",
        axis: "mean position error (bounding radii)",
        value: |s| s.row.image.position_err_mean,
    },
    ErrorKind {
        name: "silhouette",
        axis: "silhouette error (% of true pixels)",
        value: |s| s.row.image.silhouette_err_pct,
    },
];

/// The jobs measured against a true surface (main set, mesh with an analytic surface).
pub fn has_accuracy(s: &Stats) -> bool {
    s.job.set == Set::Main && s.row.image.silhouette_px.is_some()
}

/// The indices of the points `(time, error)` no other point dominates (no more time and
/// less error, or less time and no more error), by time.
pub fn pareto_indices(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        let (p, q) = (points[a], points[b]);
        p.0.total_cmp(&q.0).then(p.1.total_cmp(&q.1))
    });
    let mut front: Vec<usize> = Vec::new();
    for i in order {
        if front.last().is_none_or(|&l| points[i].1 < points[l].1) {
            front.push(i);
        }
    }
    front
}

/// The front's points themselves, by time.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    pareto_indices(points)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

/// Time and memory per method as faces grow, with and without a BVH.
pub fn scaling(e: &Experiment, all: &[Stats]) -> Table {
    let mut t = Table::new(&[
        "family",
        "level",
        "mesh",
        "method",
        "set",
        "accel",
        "faces_in",
        "faces",
        "triangles",
        "prepare_ms",
        "bvh_ms",
        "render_ms",
        "total_ms",
        "heap_peak_bytes",
        "heap_retained_bytes",
        "peak_rss_bytes",
    ]);
    for s in all {
        let r = s.row;
        let mut row = vec![
            r.context.family.clone(),
            r.context.level.to_string(),
            r.record.mesh.clone(),
            r.record.method.clone(),
            s.job.set.name(e).into(),
            s.job.accel.name().into(),
            r.context.faces_in.to_string(),
            r.record.faces.to_string(),
            r.record.triangles.to_string(),
            num(Some(s.prepare_ms), 3),
            num(Some(s.bvh_ms), 3),
            num(Some(s.render_ms), 3),
            num(Some(s.total_ms), 3),
            int(s.heap_peak_bytes),
            int(s.heap_retained_bytes),
            opt(s.peak_rss_bytes),
        ];
        row.extend(provenance(s));
        t.rows.push(row);
    }
    t
}

/// Every table, image and plot the experiment asks for, from `rows`, into `out`.
pub fn write_all(e: &Experiment, rows: &[Row], out: &Path) -> Result<Vec<PathBuf>> {
    let all = summarize(e, rows);
    let mut files = vec![out.join(runner::RUNS_CSV)];
    let mut table = |o: Output, t: Table| -> Result<()> {
        if e.writes(o) {
            let p = out.join(o.file());
            t.write(&p)?;
            files.push(p);
        }
        Ok(())
    };
    table(Output::Faces, faces(&all))?;
    table(Output::Time, time(e, &all))?;
    table(Output::Memory, memory(e, &all))?;
    table(Output::Baseline, baseline(e, &all))?;
    table(Output::Accuracy, accuracy(&all))?;
    table(Output::Scaling, scaling(e, &all))?;
    #[cfg(feature = "plot")]
    if e.writes(Output::Table1) {
        let p = out.join(Output::Table1.file());
        if plot::contact_sheet(e, &all, out, &p)? {
            files.push(p);
        }
    }
    #[cfg(feature = "plot")]
    if e.writes(Output::AccuracyPlot) {
        let p = out.join(Output::AccuracyPlot.file());
        if plot::accuracy_vs_time(&all, &p)? {
            files.push(p);
        }
    }
    #[cfg(feature = "plot")]
    if e.writes(Output::ScalingPlot) {
        let p = out.join(Output::ScalingPlot.file());
        if plot::scaling(&all, &p)? {
            files.push(p);
        }
    }
    #[cfg(not(feature = "plot"))]
    if let Some(o) = [Output::Table1, Output::AccuracyPlot, Output::ScalingPlot]
        .into_iter()
        .find(|&o| e.writes(o))
    {
        return Err(Error::new(format!(
            "{} needs plotting: this lagrt was built without the `plot` feature",
            o.file()
        )));
    }
    if e.writes(Output::Report) {
        let p = out.join(Output::Report.file());
        record::write_atomic(&p, report::markdown(e, &all).as_bytes())?;
        files.push(p);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_hold_the_estimate_and_see_noise() {
        // A clear 10 % increase with little noise: the interval excludes 0, and a rerun's
        // interval is wider than the confidence interval.
        let clear: Vec<(f64, f64)> = (0..7)
            .map(|i| (110.0 + (i % 3) as f64, 100.0 + ((i + 1) % 3) as f64))
            .collect();
        let i = increase_intervals(std::slice::from_ref(&clear)).unwrap();
        let est = mean_increase(std::slice::from_ref(&clear)).unwrap();
        let (lo, hi) = i.ci;
        assert!(lo <= est && est <= hi && lo > 0.0, "{lo} {est} {hi}");
        assert!(i.rerun.0 <= est && est <= i.rerun.1, "{i:?}");
        assert!(i.rerun.1 - i.rerun.0 > hi - lo, "{i:?}");
        // Noise larger than the difference: the interval holds 0.
        let noisy: Vec<(f64, f64)> = (0..7)
            .map(|i| {
                (
                    100.0 + [9.0, -8.0, 3.0, -2.0, 7.0, -6.0, 1.0][i],
                    100.0 + [-7.0, 8.0, -1.0, 4.0, -9.0, 2.0, 0.0][i],
                )
            })
            .collect();
        let (lo, hi) = increase_intervals(&[noisy]).unwrap().ci;
        assert!(lo < 0.0 && hi > 0.0, "{lo} {hi}");
        // The same rows give the same intervals; one pair gives an estimate but none.
        assert_eq!(
            increase_intervals(std::slice::from_ref(&clear)),
            increase_intervals(&[clear])
        );
        assert_eq!(increase_intervals(&[vec![(1.0, 1.0)]]), None);
        assert_eq!(mean_increase(&[vec![(1.5, 1.0)]]), Some(50.0));
        assert_eq!(mean_increase(&[]), None);
    }

    #[test]
    fn a_slow_round_slows_both_runs_of_its_pair_and_cancels() {
        // Outside load scales whole rounds by up to 1.4: each pair's increase is still
        // 10 %, so the estimate and both intervals are 10 %.
        let load = [1.0, 1.4, 1.0, 1.2, 1.0, 1.35, 1.05];
        let rounds: Vec<(f64, f64)> = load.iter().map(|k| (110.0 * k, 100.0 * k)).collect();
        let i = increase_intervals(std::slice::from_ref(&rounds)).unwrap();
        let near = |v: f64| (v - 10.0).abs() < 1e-9;
        assert!(near(paired_increase(&rounds).unwrap()));
        assert!(
            near(i.ci.0) && near(i.ci.1) && near(i.rerun.0) && near(i.rerun.1),
            "{i:?}"
        );
        // Two meshes: the average row is the mean of their paired increases.
        let other: Vec<(f64, f64)> = load.iter().map(|k| (130.0 * k, 100.0 * k)).collect();
        assert!((mean_increase(&[rounds, other]).unwrap() - 20.0).abs() < 1e-9);
    }

    #[test]
    fn the_front_keeps_undominated_points() {
        let p = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (0.5, 9.0)];
        assert_eq!(
            pareto_front(&p),
            vec![(0.5, 9.0), (1.0, 5.0), (2.0, 3.0), (4.0, 1.0)]
        );
        assert_eq!(pareto_indices(&p), [4, 0, 1, 3]);
    }

    #[test]
    fn medians_and_increases() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
        assert_eq!(increase_pct(7.25, 7.25), Some(0.0));
        assert_eq!(increase_pct(2.0, 1.0), Some(100.0));
        assert_eq!(increase_pct(2.0, 0.0), None);
        assert_eq!(num(Some(0.0), 2), "0.00");
        assert_eq!(num(Some(f64::INFINITY), 2), "inf");
    }
}
