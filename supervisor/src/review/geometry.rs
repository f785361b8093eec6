//! How wide a time-series view is at the README's window size, and the time range that
//! gives it readable time labels and room for its legend beside the data.
//!
//! The viewer (rerun 0.36, `re_view_time_series::view_class`) labels a duration axis
//! with steps of 1, 10, 100 … ns up to 10 s, then 1 min, 10 min, 1 h, 12 h, 1 day
//! (`re_format::next_grid_tick_magnitude_nanos`), and egui_plot draws a step's labels
//! only when they are more than 60 points apart, fading in up to 80 (`AxisHints`'s
//! `label_spacing`). A 10 s run in a third of a 1600-point window is 50 points per
//! second: no 1 s label, and the 10 s step has one label in the run, "+0s". Wide views
//! and a range chosen here make at least three labels appear at [`READABLE`] spacing.
//!
//! The legend is drawn over the plot in a corner (`re_plot::legend`); with the range
//! ending past the run by the legend's width, the legend sits in the right margin,
//! beside the data instead of over them.

/// The README's window width [points] (`rerun run.rrd`, 1600×1000).
pub const WINDOW_WIDTH: f64 = 1600.0;

/// What a view's width loses to its frame, the value axis and its labels [points].
pub const VIEW_CHROME: f64 = 70.0;

/// Spacing at which a time label is readable [points]: the viewer draws it from 60 and
/// at full strength from 80; at 70 it has 70 % of the text's brightness.
pub const READABLE: f64 = 70.0;

/// Half a time label's width [points] ("+10s"): a label at the right edge this close is
/// cut.
const HALF_LABEL: f64 = 16.0;

/// A legend's width [points]: its frame, swatch and gaps, a gap to the data, and per
/// character of its longest name (measured in the viewer's screenshots: 77 points for 8
/// characters, 135 for 18; these round up).
const LEGEND_FRAME: f64 = 34.0 + 10.0;
const LEGEND_CHAR: f64 = 6.2;

/// The margin [points] right of the data of a view without a legend: the label of a
/// step at the run's end fits in it.
pub const END_MARGIN: f64 = 20.0;

/// The viewer's time steps [s] (see the module doc).
const STEPS: [f64; 18] = [
    1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 60.0, 600.0, 3600.0, 43_200.0, 86_400.0, 864_000.0, 8.64e6, 8.64e7,
    8.64e8, 8.64e9,
];

/// The plot width [points] of a view that has `fraction` of the window's width.
pub fn plot_width(fraction: f64) -> f64 {
    WINDOW_WIDTH * fraction - VIEW_CHROME
}

/// The width [points] of a legend whose longest name is `longest` characters.
pub fn legend_width(longest: usize) -> f64 {
    LEGEND_FRAME + LEGEND_CHAR * longest as f64
}

/// The step [s] of the readable time labels of a `range`-second axis `width` points
/// wide: the smallest of the viewer's steps at least [`READABLE`] apart. The viewer
/// labels every mark at the spacing of its own step (multiples of 10 s as 10 s marks),
/// so these labels are drawn at that strength or more, whatever finer step is drawn
/// fainter between them.
pub fn readable_step(range: f64, width: f64) -> f64 {
    STEPS.iter().copied().find(|s| s * width / range >= READABLE).unwrap_or(STEPS[STEPS.len() - 1])
}

/// The readable time labels [s] of a `range`-second axis `width` points wide: the
/// multiples of [`readable_step`] that fit inside.
#[cfg(test)]
pub fn readable_labels(range: f64, width: f64) -> Vec<f64> {
    let step = readable_step(range, width);
    let last = range * (1.0 - HALF_LABEL / width) * (1.0 + 1e-9);
    (0..).map(|i| i as f64 * step).take_while(|t| *t <= last).collect()
}

/// The end [s] of the time axis of a view `width` points wide showing a `duration`
/// second run, with `legend` points on its right kept free of data: the run and the
/// legend's margin, longer if that is what three readable labels (0, one step, two
/// steps) need.
pub fn time_range(duration: f64, width: f64, legend: f64) -> f64 {
    let duration = if duration.is_finite() && duration > 0.0 { duration } else { 1.0 };
    let base = duration * width / (width - legend).max(width / 2.0);
    base.max(2.0 * readable_step(base, width) / (1.0 - HALF_LABEL / width))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The diagnosis: a 10 s run in a third of the window has one readable label.
    #[test]
    fn a_third_of_the_window_has_one_label_for_ten_seconds() {
        let w = plot_width(1.0 / 3.0);
        assert_eq!(readable_step(10.0, w), 10.0);
        assert_eq!(readable_labels(10.0, w), [0.0]);
    }

    /// For runs of 10 ms to an hour, the chosen range has at least three readable
    /// labels and the data end before the legend; a full-width view with a legend is
    /// at least 80 % data, a half-width view without one at least 45 %.
    #[test]
    fn every_range_has_three_readable_labels_and_room_for_the_legend() {
        let cases = [
            (1.0, legend_width(14), 0.8),
            (1.0, legend_width(30), 0.8),
            (0.5, END_MARGIN, 0.45),
            (1.0, END_MARGIN, 0.9),
        ];
        for (fraction, legend, fill) in cases {
            let width = plot_width(fraction);
            for i in 0..260 {
                let duration = 0.01 * 1.05f64.powi(i);
                let range = time_range(duration, width, legend);
                let labels = readable_labels(range, width);
                assert!(labels.len() >= 3, "{duration} s in {width} pt: {range} s, labels {labels:?}");
                assert!(duration / range * width <= width - legend + 1e-6, "{duration} s: data under the legend");
                assert!(duration / range >= fill, "{duration} s in {width} pt: range {range} s");
            }
        }
    }

    /// The README's run, full width with a legend: a label every second.
    #[test]
    fn ten_seconds_full_width_has_a_label_per_second() {
        let width = plot_width(1.0);
        let range = time_range(10.0, width, legend_width(14));
        assert_eq!(readable_step(range, width), 1.0);
        assert!(readable_labels(range, width).len() >= 10);
    }
}
