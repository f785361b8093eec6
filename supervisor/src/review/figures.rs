//! `supervisor figure`: the figures of the docs, drawn from runs in this process with
//! the project's plotting code (SVG and PNG). `convergence`: IV.A on the exciting
//! trajectory for 60 s in `sim`, the worst estimate error max_i |â_i/a_i − 1| against
//! time on a log axis, with the paper's gains and with `--gains excitation` at 1 and
//! 4 kHz, and the 3 % line common/tests/convergence.rs asserts over 30–60 s.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use common::config::ExperimentArgs;
use common::control::multi_input::GainPreset;
use common::control::LawKind;
use common::error::Error;
use common::trajectory::Trajectory;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plotting::{draw_png, register_font, tick_label};

/// `supervisor figure` flags.
#[derive(Debug, Clone, Args)]
pub struct FigureArgs {
    #[command(subcommand)]
    pub figure: Figure,
}

/// The figures.
#[derive(Debug, Clone, Subcommand)]
pub enum Figure {
    /// Parameter convergence of IV.A: the paper's gains against `--gains excitation`
    Convergence {
        /// Where to write it (and the same drawing as PNG beside it)
        #[arg(long, value_name = "FILE.svg", default_value = "docs/convergence.svg")]
        out: PathBuf,
    },
}

/// Length of the runs [s].
const SECONDS: f64 = 60.0;
/// Picture size [px].
const SIZE: (u32, u32) = (900, 480);
/// The convergence test's bound over the second half of the run.
const TEST_BOUND: f64 = 0.03;

/// One run of the figure: its gains, rate and legend.
struct Run {
    gains: GainPreset,
    rate: f64,
    legend: &'static str,
}

const RUNS: [Run; 3] = [
    Run { gains: GainPreset::Paper, rate: 1000.0, legend: "--gains paper (1 kHz)" },
    Run { gains: GainPreset::Excitation, rate: 1000.0, legend: "--gains excitation (1 kHz)" },
    Run { gains: GainPreset::Excitation, rate: 4000.0, legend: "--gains excitation --rate 4000" },
];

/// The worst estimate error of `run`, every 50 ms: (t, max_i |â_i/a_i − 1|).
fn worst_estimate_error(run: &Run) -> Result<Vec<(f64, f64)>, Error> {
    let exp = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        trajectory: Some(Trajectory::Exciting),
        gains: Some(run.gains),
        duration: Some(SECONDS),
        rate: Some(run.rate),
        ..Default::default()
    }
    .resolve()?;
    let truth = exp.params().a;
    let every = (exp.rate / 20.0).round().max(1.0) as u64;
    let mut points = Vec::new();
    common::sim::run(&exp, |r| {
        if r.tick % every == 0 {
            let worst = r.estimates[..truth.len()].iter().zip(truth).map(|(e, a)| (e / a - 1.0).abs());
            points.push((r.t, worst.fold(0.0, f64::max)));
        }
    });
    Ok(points)
}

/// Draws the runs' series on `root` (an SVG file or a bitmap).
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    series: &[Vec<(f64, f64)>],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (lo, hi) = (-3.0, 1.0); // log10 of the error: 0.1 % .. 1000 %
    let mut chart = ChartBuilder::on(&root)
        .caption("IV.A on `exciting`, sim, â(0) = 0.5 a: worst estimate error max_i |â_i/a_i − 1|", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..SECONDS, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("worst |â_i/a_i − 1| (log)")
        .y_labels(5)
        .y_label_formatter(&|v: &f64| format!("{} %", tick_label(100.0 * 10f64.powf(*v), 0.0)))
        .draw()?;
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, TEST_BOUND.log10()), (SECONDS, TEST_BOUND.log10())],
            6,
            4,
            BLACK.into(),
        ))?
        .label("3 % (the convergence test, over 30–60 s)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    let colors = [RGBColor(0xc0, 0x39, 0x2b), RGBColor(0x24, 0x71, 0xa3), RGBColor(0x27, 0xae, 0x60)];
    for ((run, points), color) in RUNS.iter().zip(series).zip(colors) {
        let line = points.iter().map(|&(t, e)| (t, e.max(1e-12).log10().clamp(lo, hi)));
        chart
            .draw_series(LineSeries::new(line, color.stroke_width(2)))?
            .label(run.legend)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        // Between the paper gains (above 100 %) and the converged runs (below 3 %) after 20 s.
        .configure_series_labels()
        .position(SeriesLabelPosition::MiddleRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Writes the convergence figure to `out` and the same drawing as PNG beside it.
fn convergence(out: &Path) -> Result<Vec<PathBuf>, Error> {
    common::config::check_writable("--out", &out.to_path_buf())?;
    let series = RUNS.iter().map(worst_estimate_error).collect::<Result<Vec<_>, _>>()?;
    register_font()?;
    let fail = |p: &Path, e: Box<dyn std::error::Error>| Error::Internal(format!("figure {}: {e}", p.display()));
    draw(SVGBackend::new(out, SIZE).into_drawing_area(), &series).map_err(|e| fail(out, e))?;
    let png = out.with_extension("png");
    draw_png(&png, SIZE, |area| draw(area, &series)).map_err(|e| fail(&png, e))?;
    Ok(vec![out.to_path_buf(), png])
}

/// Runs `supervisor figure`.
pub fn run(args: &FigureArgs) -> Result<(), Error> {
    let written = match &args.figure {
        Figure::Convergence { out } => convergence(out)?,
    };
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}
