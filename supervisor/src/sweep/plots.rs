//! The sweep's plots (plotters, SVG and PNG): each metric against each numeric varied
//! flag, one line per combination of the other varied flags; an axis whose values are
//! positive and span two decades or more is drawn logarithmic. Runs that diverged leave
//! a gap (their figures are of a run cut short; the table and CSV say where it diverged).
//! The PNG is the same drawing on a bitmap (`crate::plotting`: font, labels, PNG).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::error::Error;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::Row;
use crate::plotting::{draw_png, register_font, tick_label};

/// The metrics drawn: file-name stem and what it is.
const METRICS: [(&str, &str); 4] = [
    ("rms_x", "RMS error x [m]"),
    ("rms_theta", "RMS error θ [rad]"),
    ("rms_x3", "RMS error x3 [m]"),
    ("estimate_error", "‖â − a‖ / ‖a‖ at the end"),
];

/// A point of a series: x, and y unless the run left a gap.
type Point = (f64, Option<f64>);

fn metric(r: &Row, name: &str) -> f64 {
    match name {
        "rms_x" => r.rms_error[0],
        "rms_theta" => r.rms_error[1],
        "rms_x3" => r.rms_error[2],
        _ => r.estimate_error,
    }
}

/// Whether values this wide are better read on a log axis.
fn log_scale(v: &[f64]) -> bool {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    !finite.is_empty() && lo > 0.0 && hi / lo >= 100.0
}

/// Plot size [px].
const SIZE: (u32, u32) = (900, 560);

/// Writes `<metric>-vs-<flag>.svg` and `.png` into `dir` for every numeric varied flag.
pub fn write(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>, Error> {
    let mut written = Vec::new();
    let Some(first) = rows.first() else { return Ok(written) };
    register_font()?;
    for (axis, (flag, _)) in first.values.iter().enumerate() {
        let xs: Option<Vec<f64>> = rows.iter().map(|r| r.values[axis].1.parse::<f64>().ok()).collect();
        let Some(xs) = xs else { continue };
        for (name, label) in METRICS {
            let plot = Plot { rows, axis, xs: &xs, flag, name, label };
            let svg = dir.join(format!("{name}-vs-{flag}.svg"));
            let fail = |p: &Path, e: Box<dyn std::error::Error>| Error::Internal(format!("plot {}: {e}", p.display()));
            plot.draw(SVGBackend::new(&svg, SIZE).into_drawing_area()).map_err(|e| fail(&svg, e))?;
            let png = dir.join(format!("{name}-vs-{flag}.png"));
            plot.png(&png).map_err(|e| fail(&png, e))?;
            written.extend([svg, png]);
        }
    }
    Ok(written)
}

/// One plot: a metric of the rows against one varied flag.
#[derive(Clone, Copy)]
struct Plot<'a> {
    rows: &'a [Row],
    axis: usize,
    xs: &'a [f64],
    flag: &'a str,
    name: &'a str,
    label: &'a str,
}

impl Plot<'_> {
    /// Draws on a bitmap and encodes it as an 8-bit RGB PNG.
    fn png(&self, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
        draw_png(path, SIZE, |area| self.draw(area))
    }

    /// Draws the plot on `root` (an SVG file or a bitmap).
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), Box<dyn std::error::Error>>
    where
        DB::ErrorType: 'static,
    {
        let Plot { rows, axis, xs, flag, name, label } = *self;
        let ys: Vec<f64> = rows.iter().map(|r| if r.diverged.is_none() { metric(r, name) } else { f64::NAN }).collect();
        let (log_x, log_y) = (log_scale(xs), log_scale(&ys));
        let tx = |v: f64| if log_x { v.log10() } else { v };
        let ty = |v: f64| if log_y { v.log10() } else { v };
        // One series per combination of the other flags, in the order they first appear.
        let mut series: BTreeMap<usize, (String, Vec<Point>)> = BTreeMap::new();
        let mut keys: Vec<String> = Vec::new();
        for (i, r) in rows.iter().enumerate() {
            let key: Vec<String> =
                r.values.iter().enumerate().filter(|(j, _)| *j != axis).map(|(_, (f, v))| format!("{f}={v}")).collect();
            let key = key.join(" ");
            let idx = keys.iter().position(|k| *k == key).unwrap_or_else(|| {
                keys.push(key.clone());
                keys.len() - 1
            });
            let entry = series.entry(idx).or_insert_with(|| (key, Vec::new()));
            // A diverged run's figures are of a run cut short: a gap, not a point.
            let drawn = ys[i].is_finite() && (!log_y || ys[i] > 0.0) && r.diverged.is_none();
            entry.1.push((tx(xs[i]), drawn.then(|| ty(ys[i]))));
        }
        for (_, points) in series.values_mut() {
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let span = |v: &mut dyn Iterator<Item = f64>| {
            let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
            if !lo.is_finite() {
                (0.0, 1.0)
            } else if hi > lo {
                let pad = 0.05 * (hi - lo);
                (lo - pad, hi + pad)
            } else {
                (lo - 0.5, hi + 0.5)
            }
        };
        let (x0, x1) = span(&mut xs.iter().map(|&x| tx(x)));
        let (y0, y1) = span(&mut series.values().flat_map(|(_, p)| p.iter().filter_map(|q| q.1)));
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{label} against {flag} (diverged runs: gaps)"), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        // Linear axes: labels resolve a tenth of the span (a narrow range of large values).
        let fmt = |log: bool, span: f64| {
            move |v: &f64| {
                if log {
                    tick_label(10f64.powf(*v), 0.0)
                } else {
                    tick_label(*v, span / 10.0)
                }
            }
        };
        chart
            .configure_mesh()
            .x_desc(if log_x { format!("{flag} (log)") } else { flag.to_owned() })
            .y_desc(if log_y { format!("{label} (log)") } else { label.to_owned() })
            .x_label_formatter(&fmt(log_x, x1 - x0))
            .y_label_formatter(&fmt(log_y, y1 - y0))
            .draw()?;
        for (i, (key, points)) in series.values().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let legend = if key.is_empty() { name.to_owned() } else { key.clone() };
            // Lines between neighbouring points only: a gap breaks the line.
            let segments: Vec<Vec<(f64, f64)>> = points
                .split(|p| p.1.is_none())
                .map(|seg| seg.iter().filter_map(|&(x, y)| y.map(|y| (x, y))).collect())
                .filter(|seg: &Vec<(f64, f64)>| !seg.is_empty())
                .collect();
            for (j, seg) in segments.iter().enumerate() {
                let drawn = chart.draw_series(LineSeries::new(seg.iter().copied(), color.stroke_width(2)))?;
                if j == 0 {
                    drawn
                        .label(legend.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
                }
                chart.draw_series(seg.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
            }
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        root.present()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_axes_only_for_positive_values_over_two_decades() {
        assert!(log_scale(&[10.0, 100.0, 1000.0]));
        assert!(!log_scale(&[10.0, 500.0]));
        assert!(!log_scale(&[0.0, 10.0, 1000.0]), "zero cannot be drawn on a log axis");
        assert!(log_scale(&[f64::NAN, 1e-4, 1e-1]), "gaps are ignored");
        assert!(!log_scale(&[f64::NAN]));
    }
}
