//! The latency percentile plot (HdrHistogram's): latency on a log axis against the
//! percentile on a log 1/(1 − p) axis, so p50 and p99.99 are read off one picture
//! (a linear histogram puts all but a sliver of the samples in its first bar).

use plotters::coord::combinators::{BindKeyPoints, IntoLogRange};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plotting::tick_label;
use crate::review::palette::Rgb;

/// Background, text and grid colours of a picture.
#[derive(Debug, Clone, Copy)]
pub struct Theme {
    /// Background.
    pub background: Rgb,
    /// Text, axes.
    pub foreground: Rgb,
    /// Grid lines.
    pub grid: Rgb,
}

/// Dark, like the viewer the recording opens in.
pub const DARK: Theme = Theme { background: [0, 0, 0], foreground: [225, 225, 225], grid: [55, 55, 55] };

/// Light, like the docs' other figures.
pub const LIGHT: Theme = Theme { background: [255, 255, 255], foreground: [20, 20, 20], grid: [215, 215, 215] };

/// One curve: its legend, its colour, its points `(1/(1 − p), µs)`, both increasing.
pub struct Curve {
    /// Legend.
    pub label: String,
    /// Colour.
    pub color: Rgb,
    /// The curve.
    pub points: Vec<(f64, f64)>,
}

/// The label of the percentile at 1/(1 − p) = `x`: 50 % at 2, 99.9 % at 1000.
pub fn percentile_label(x: f64) -> String {
    if x <= 1.0 {
        return "0 %".into();
    }
    let p = 100.0 * (1.0 - 1.0 / x);
    let nines = x.log10().round().max(0.0) as usize;
    format!("{p:.prec$} %", prec = nines.saturating_sub(2))
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Draws `curves` on `root` under `title`, with text sized for `scale` (1 for a
/// picture seen at its size, 2 for one shown at half size).
pub fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    curves: &[Curve],
    theme: Theme,
    scale: u32,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let fg = rgb(theme.foreground);
    root.fill(&rgb(theme.background))?;
    let font = |size: u32| ("sans-serif", size * scale).into_font().color(&fg);
    let root = root.titled(title, font(16))?;
    // The legend in a column of its own, right of the plot: never over a curve.
    let (width, _) = root.dim_in_pixel();
    let (plot, legend) = root.split_horizontally(width * 3 / 4);
    let points = curves.iter().flat_map(|c| c.points.iter());
    let (x_max, y_min, y_max) =
        points.fold((10.0f64, f64::INFINITY, 0.0f64), |(x, lo, hi), &(px, v)| (x.max(px), lo.min(v), hi.max(v)));
    let (y_min, y_max) = if y_min.is_finite() { (y_min.max(1e-3) / 1.5, y_max.max(1e-3) * 1.5) } else { (1.0, 10.0) };
    // Key points at the nines: 0, 50, 90, 99, … % up to what the samples resolve.
    let nines: Vec<f64> =
        [1.0, 2.0].into_iter().chain((1..=9).map(|k| 10f64.powi(k)).take_while(|x| *x <= x_max)).collect();
    let mut chart = ChartBuilder::on(&plot)
        .margin(8 * scale)
        .x_label_area_size(40 * scale)
        .y_label_area_size(64 * scale)
        .build_cartesian_2d((1.0..x_max * 1.2).log_scale().with_key_points(nines), (y_min..y_max).log_scale())?;
    chart
        .configure_mesh()
        .bold_line_style(rgb(theme.grid))
        .light_line_style(rgb(theme.grid).mix(0.4))
        .axis_style(fg)
        .label_style(font(13))
        .axis_desc_style(font(14))
        .x_desc("percentile (log 1/(1 − p))")
        .y_desc("latency [µs] (log)")
        .x_label_formatter(&|x| percentile_label(*x))
        .y_label_formatter(&|y| tick_label(*y, 0.0))
        .draw()?;
    let line_height = 22 * scale as i32;
    for (i, c) in curves.iter().enumerate() {
        let color = rgb(c.color);
        chart.draw_series(LineSeries::new(c.points.iter().copied(), color.stroke_width(2 * scale)))?;
        if c.points.len() < 20 {
            // Few points (one sample, or a few percentiles): each marked, so a curve of
            // one point shows and the percentiles read as samples, not a line.
            chart.draw_series(c.points.iter().map(|&p| Circle::new(p, 3 * scale, color.filled())))?;
        }
        let (x, y) = (4 * scale as i32, (12 + 8) * scale as i32 + i as i32 * line_height);
        let swatch = 18 * scale as i32;
        legend.draw(&PathElement::new(vec![(x, y), (x + swatch, y)], color.stroke_width(3 * scale)))?;
        legend.draw(&Text::new(c.label.clone(), (x + swatch + 6 * scale as i32, y - 8 * scale as i32), font(13)))?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_labelled_with_their_nines() {
        assert_eq!(percentile_label(1.0), "0 %");
        assert_eq!(percentile_label(2.0), "50 %");
        assert_eq!(percentile_label(10.0), "90 %");
        assert_eq!(percentile_label(100.0), "99 %");
        assert_eq!(percentile_label(1000.0), "99.9 %");
        assert_eq!(percentile_label(10_000.0), "99.99 %");
        assert_eq!(percentile_label(1e6), "99.9999 %");
    }
}
