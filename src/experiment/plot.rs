//! Figures: the contact sheet of images (the paper's Table 1), each error against total
//! time with the Pareto front, and time and memory against face count (log-log). Drawn
//! with plotters into a memory buffer, written as PNG by the `image` crate through a
//! temporary file. Every legend has a strip of its own beside its panel, so none covers
//! a point.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::runner::{self, Set};
use super::spec::Experiment;
use super::tables::{has_accuracy, pareto_front, Stats, ERROR_KINDS};
use crate::error::{Error, Result};
use crate::flow::AccelKind;
use crate::measure::record;

/// DejaVu Sans (see `assets/fonts/LICENSE`), registered as "sans-serif" for all labels.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and known good; a failure would only lose labels.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn perr(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> Error + '_ {
    move |e| Error::new(format!("{}: {e}", path.display()))
}

/// Save an RGB buffer as PNG, atomically (see [`record::write_atomic`]).
fn save_png(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let err = perr(path);
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| err(&"buffer size"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| err(&e))?;
    record::write_atomic(path, png.get_ref())
}

/// `(lo, hi)` of the positive values, widened to span at least a decade (so a log axis
/// has labels) with a margin.
fn log_range(v: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = v
        .filter(|x| x.is_finite() && *x > 0.0)
        .fold((f64::INFINITY, 0f64), |(a, b), x| (a.min(x), b.max(x)));
    if !lo.is_finite() {
        return None;
    }
    let grow = (10.0 / (hi / lo)).max(1.0).sqrt() * 1.15;
    Some((lo / grow, hi * grow))
}

fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 12] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 128),
        RGBColor(128, 128, 0),
    ];
    C[i % C.len()]
}

/// One line of a log-log panel.
struct Line {
    label: String,
    colour: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// Width of the legend strip right of every panel's plotting area.
const LEGEND_W: u32 = 230;
/// Characters of a legend line that fit the strip at the legend's font size.
const LEGEND_CHARS: usize = 30;

/// Draw a log-log panel; `front` points are ringed in black. The legend has a strip of
/// its own right of the plotting area, so it never covers a point.
fn panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    lines: &[Line],
    front: &[(f64, f64)],
    path: &Path,
) -> Result<()> {
    let err = perr(path);
    let (plot_area, legend_area) =
        area.split_horizontally(area.dim_in_pixel().0.saturating_sub(LEGEND_W));
    let pts = || lines.iter().flat_map(|l| l.points.iter().copied());
    let (Some(xr), Some(yr)) = (log_range(pts().map(|p| p.0)), log_range(pts().map(|p| p.1)))
    else {
        area.draw(&Text::new(
            format!("{title}: no data"),
            (20, 20),
            (FAMILY, 16).into_font(),
        ))
        .map_err(|e| err(&e))?;
        return Ok(());
    };
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, (FAMILY, 18))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d((xr.0..xr.1).log_scale(), (yr.0..yr.1).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 14))
        .x_labels(6)
        .y_labels(8)
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| short(*v))
        .draw()
        .map_err(|e| err(&e))?;
    for l in lines {
        let c = l.colour;
        let pts: Vec<(f64, f64)> = l
            .points
            .iter()
            .copied()
            .filter(|p| p.0 > 0.0 && p.1 > 0.0)
            .collect();
        if pts.is_empty() {
            continue;
        }
        let width = if l.dashed { 1 } else { 2 };
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(width)))
            .map_err(|e| err(&e))?;
        if l.dashed {
            chart
                .draw_series(pts.iter().map(|&p| Cross::new(p, 4, c.stroke_width(1))))
                .map_err(|e| err(&e))?;
        } else {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| err(&e))?;
        }
    }
    if !front.is_empty() {
        chart
            .draw_series(LineSeries::new(
                front.to_vec(),
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(
                front
                    .iter()
                    .map(|&p| Circle::new(p, 7, BLACK.stroke_width(2))),
            )
            .map_err(|e| err(&e))?;
    }
    legend(&legend_area, lines, !front.is_empty(), path)
}

/// The legend of a panel in its own strip: one entry per line, then the front's ring.
fn legend(
    area: &DrawingArea<BitMapBackend, Shift>,
    lines: &[Line],
    front: bool,
    path: &Path,
) -> Result<()> {
    let err = perr(path);
    let font = (FAMILY, 12).into_font();
    let (x, mut y) = (6i32, 48i32);
    for l in lines {
        let c = l.colour;
        let w = if l.dashed { 1 } else { 2 };
        area.draw(&PathElement::new(
            vec![(x, y), (x + 20, y)],
            c.stroke_width(w),
        ))
        .map_err(|e| err(&e))?;
        // A long label breaks before its bracket, onto a second line.
        let (first, rest) = match l.label.find(" (") {
            Some(i) if l.label.len() > LEGEND_CHARS => (&l.label[..i], Some(&l.label[i + 1..])),
            _ => (l.label.as_str(), None),
        };
        area.draw(&Text::new(first.to_string(), (x + 26, y - 7), font.clone()))
            .map_err(|e| err(&e))?;
        if let Some(rest) = rest {
            y += 15;
            area.draw(&Text::new(rest.to_string(), (x + 26, y - 7), font.clone()))
                .map_err(|e| err(&e))?;
        }
        y += 18;
    }
    if front {
        area.draw(&Circle::new((x + 10, y), 6, BLACK.stroke_width(2)))
            .map_err(|e| err(&e))?;
        area.draw(&Text::new("Pareto front", (x + 26, y - 7), font))
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// A compact axis label: three significant digits, k/M/G for large values.
fn short(v: f64) -> String {
    let a = v.abs();
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if a == 0.0 || !a.is_finite() {
        return format!("{v}");
    }
    for (scale, unit) in [(1e9, "G"), (1e6, "M"), (1e4, "k")] {
        if a >= scale {
            let s = if unit == "k" { 1e3 } else { scale };
            return format!("{}{unit}", trim(format!("{:.2}", v / s)));
        }
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    trim(format!("{v:.decimals$}"))
}

/// The families (in first-seen order) of the main-set jobs.
fn families(all: &[Stats], keep: impl Fn(&Stats) -> bool) -> Vec<String> {
    let mut f: Vec<String> = Vec::new();
    for s in all.iter().filter(|s| keep(s)) {
        if !f.contains(&s.row.context.family) {
            f.push(s.row.context.family.clone());
        }
    }
    f
}

/// The contact sheet: meshes as rows, methods as columns, each cell the job's image.
/// Returns false when there is no image to show.
pub fn contact_sheet(e: &Experiment, all: &[Stats], out: &Path, path: &Path) -> Result<bool> {
    register_font();
    let meshes: Vec<&Stats> = e
        .meshes
        .iter()
        .filter_map(|m| {
            all.iter()
                .find(|s| s.job.set == Set::Main && s.row.record.mesh == m.name)
        })
        .collect();
    if meshes.is_empty() {
        return Ok(false);
    }
    let cell = 160u32;
    let (label_w, head_h, pad) = (190u32, 34u32, 4u32);
    let cols = e.methods.len() as u32;
    let rows = meshes.len() as u32;
    let (w, h) = (
        label_w + cols * (cell + pad) + pad,
        head_h + rows * (cell + pad) + pad,
    );
    let mut buf = vec![255u8; (w * h * 3) as usize];
    for (r, s) in meshes.iter().enumerate() {
        for (c, m) in e.methods.iter().enumerate() {
            let x0 = label_w + pad + c as u32 * (cell + pad);
            let y0 = head_h + pad + r as u32 * (cell + pad);
            let file = out.join(runner::image_path(s.mesh(), &m.to_string()));
            let thumb = image::open(&file).ok().map(|img| {
                image::imageops::resize(
                    &img.to_rgb8(),
                    cell,
                    cell,
                    image::imageops::FilterType::Triangle,
                )
            });
            for y in 0..cell {
                for x in 0..cell {
                    let px = match &thumb {
                        Some(t) => t.get_pixel(x, y).0,
                        None => [200, 200, 200],
                    };
                    let i = (((y0 + y) * w + x0 + x) * 3) as usize;
                    buf[i..i + 3].copy_from_slice(&px);
                }
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let err = perr(path);
        let font = (FAMILY, 13).into_font();
        for (c, m) in e.methods.iter().enumerate() {
            let x = (label_w + pad + c as u32 * (cell + pad)) as i32;
            root.draw(&Text::new(m.to_string(), (x + 2, 10), font.clone()))
                .map_err(|e| err(&e))?;
        }
        for (r, s) in meshes.iter().enumerate() {
            let y = (head_h + pad + r as u32 * (cell + pad)) as i32;
            root.draw(&Text::new(
                s.mesh().to_string(),
                (6, y + cell as i32 / 2 - 16),
                font.clone(),
            ))
            .map_err(|e| err(&e))?;
            let faces = format!("{} faces", s.row.context.faces_in);
            root.draw(&Text::new(
                faces,
                (6, y + cell as i32 / 2 + 2),
                font.clone(),
            ))
            .map_err(|e| err(&e))?;
            for (c, m) in e.methods.iter().enumerate() {
                let file = out.join(runner::image_path(s.mesh(), &m.to_string()));
                if !file.exists() {
                    let x = (label_w + pad + c as u32 * (cell + pad)) as i32;
                    root.draw(&Text::new("no image", (x + 50, y + 72), font.clone()))
                        .map_err(|e| err(&e))?;
                }
            }
        }
        root.present().map_err(|e| err(&e))?;
    }
    save_png(path, w, h, buf)?;
    Ok(true)
}

/// Each error against total time (prepare + BVH + render): a row of three panels (normal,
/// position, silhouette error) per family, one line per method across levels, the Pareto
/// front of each panel ringed. Zero errors have no place on a log axis and are left out.
/// False when there is no data.
pub fn accuracy_vs_time(all: &[Stats], path: &Path) -> Result<bool> {
    register_font();
    let fams = families(all, has_accuracy);
    if fams.is_empty() {
        return Ok(false);
    }
    let cols = ERROR_KINDS.len();
    let (w, h) = (640 * cols as u32, 480 * fams.len() as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let areas = root.split_evenly((fams.len(), cols));
        for (fi, fam) in fams.iter().enumerate() {
            let of_fam = |s: &&Stats| has_accuracy(s) && &s.row.context.family == fam;
            let mut methods: Vec<String> = Vec::new();
            for s in all.iter().filter(of_fam) {
                if !methods.contains(&s.row.record.method) {
                    methods.push(s.row.record.method.clone());
                }
            }
            for (ki, kind) in ERROR_KINDS.iter().enumerate() {
                let lines: Vec<Line> = methods
                    .iter()
                    .enumerate()
                    .map(|(i, m)| {
                        let mut pts: Vec<(u32, f64, f64)> = all
                            .iter()
                            .filter(of_fam)
                            .filter(|s| &s.row.record.method == m)
                            .filter_map(|s| {
                                Some((s.row.context.level, s.total_ms, (kind.value)(s)?))
                            })
                            .collect();
                        pts.sort_by_key(|p| p.0);
                        Line {
                            label: m.clone(),
                            colour: colour(i),
                            dashed: false,
                            points: pts.into_iter().map(|p| (p.1, p.2)).collect(),
                        }
                    })
                    .collect();
                let all_pts: Vec<(f64, f64)> = lines
                    .iter()
                    .flat_map(|l| l.points.iter().copied())
                    .filter(|p| p.0 > 0.0 && p.1 > 0.0)
                    .collect();
                panel(
                    &areas[fi * cols + ki],
                    &format!("{fam}: {} error vs total time", kind.name),
                    "total time: prepare + BVH + render (ms, median)",
                    kind.axis,
                    &lines,
                    &pareto_front(&all_pts),
                    path,
                )?;
            }
        }
        root.present().map_err(|e| perr(path)(&e))?;
    }
    save_png(path, w, h, buf)?;
    Ok(true)
}

/// Total time and peak heap against input faces, log-log: a row of two panels per
/// family, one line per method, brute-force runs as thin lines with crosses.
pub fn scaling(all: &[Stats], path: &Path) -> Result<bool> {
    register_font();
    // The baseline's BVH runs duplicate the main runs (at the baseline's size): the
    // brute-force lines are drawn against the main BVH lines.
    let shown = |s: &Stats| !(s.job.set == Set::Baseline && s.job.accel == AccelKind::Bvh);
    let fams = families(all, shown);
    if fams.is_empty() {
        return Ok(false);
    }
    let (w, h) = (1440u32, 540 * fams.len() as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let areas = root.split_evenly((fams.len(), 2));
        for (fi, fam) in fams.iter().enumerate() {
            let mut keys: Vec<(String, AccelKind)> = Vec::new();
            for s in all
                .iter()
                .filter(|s| shown(s) && &s.row.context.family == fam)
            {
                let k = (s.row.record.method.clone(), s.job.accel);
                if !keys.contains(&k) {
                    keys.push(k);
                }
            }
            let methods: Vec<&String> = {
                let mut m: Vec<&String> = Vec::new();
                for (k, _) in &keys {
                    if !m.contains(&k) {
                        m.push(k);
                    }
                }
                m
            };
            let lines = |value: &dyn Fn(&Stats) -> f64| -> Vec<Line> {
                keys.iter()
                    .map(|(m, a)| {
                        let mut pts: Vec<(f64, f64)> = all
                            .iter()
                            .filter(|s| {
                                shown(s)
                                    && &s.row.context.family == fam
                                    && &s.row.record.method == m
                                    && s.job.accel == *a
                            })
                            .map(|s| (s.row.context.faces_in as f64, value(s)))
                            .collect();
                        pts.sort_by(|p, q| p.0.total_cmp(&q.0));
                        let ci = methods.iter().position(|x| *x == m).unwrap_or(0);
                        Line {
                            label: match a {
                                AccelKind::Bvh => m.clone(),
                                AccelKind::BruteForce => {
                                    let size = all
                                        .iter()
                                        .find(|s| s.job.accel == *a)
                                        .map(|s| format!(", {}x{}", s.job.width, s.job.height))
                                        .unwrap_or_default();
                                    format!("{m} (brute force{size})")
                                }
                            },
                            colour: colour(ci),
                            dashed: *a == AccelKind::BruteForce,
                            points: pts,
                        }
                    })
                    .collect()
            };
            panel(
                &areas[fi * 2],
                &format!("{fam}: total time"),
                "faces of the input mesh",
                "total time (ms, median)",
                &lines(&|s| s.total_ms),
                &[],
                path,
            )?;
            panel(
                &areas[fi * 2 + 1],
                &format!("{fam}: peak heap"),
                "faces of the input mesh",
                "heap peak (bytes, median)",
                &lines(&|s| s.heap_peak_bytes),
                &[],
                path,
            )?;
        }
        root.present().map_err(|e| perr(path)(&e))?;
    }
    save_png(path, w, h, buf)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_labels() {
        assert_eq!(short(1_500_000.0), "1.5M");
        assert_eq!(short(2.0), "2");
        assert_eq!(short(0.25), "0.25");
        assert_eq!(short(20_000.0), "20k");
    }
}
