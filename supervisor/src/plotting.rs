//! What every figure the supervisor draws shares (plotters, SVG and PNG): the embedded
//! font, the tick labels, the PNG encoding. Text is laid out (both) and rasterised (PNG)
//! with an embedded DejaVu Sans: no system font library in the build, no font lookup at
//! run time, the same pictures on every machine.

use std::path::Path;
use std::sync::OnceLock;

use common::error::Error;
use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, FontStyle, IntoDrawingArea};

/// Registers the font of every plot's text once (plotters is built without system font
/// lookup, so the font is bytes: DejaVu Sans, embedded).
pub fn register_font() -> Result<(), Error> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "the embedded DejaVu Sans is not a font".to_string())
    })
    .clone()
    .map_err(Error::Internal)
}

/// Draws a `size` picture with `draw` on a bitmap and writes it to `path` as an 8-bit
/// RGB PNG (the same drawing an SVG backend gets).
pub fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend, Shift>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::write(path, png_bytes(size, draw)?)?;
    Ok(())
}

/// Draws a `size` picture with `draw` on a bitmap and encodes it as an 8-bit RGB PNG.
pub fn png_bytes(
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend, Shift>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<Vec<u8>, Box<dyn std::error::Error>> {
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    draw(BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area())?;
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.write_header()?.write_image_data(&rgb)?;
    Ok(out)
}

/// A tick label: plain decimals for ordinary magnitudes, scientific otherwise; at least
/// three significant digits, and enough decimals to tell ticks `step` apart (0: any).
pub fn tick_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&v.abs()) {
        let significant = (2 - v.abs().log10().floor() as i32).max(0);
        let resolving = if step > 0.0 { (-step.log10()).ceil() as i32 } else { 0 };
        let decimals = significant.max(resolving).clamp(0, 12) as usize;
        let s = format!("{v:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s
        }
    } else {
        format!("{v:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_read_like_numbers() {
        assert_eq!(tick_label(0.0, 0.0), "0");
        assert_eq!(tick_label(2.5, 0.0), "2.5");
        assert_eq!(tick_label(10.0, 0.0), "10");
        assert_eq!(tick_label(1.5e-6, 0.0), "1.50e-6");
        assert_eq!(tick_label(-0.004, 0.0), "-0.004");
        assert_eq!(tick_label(63.0957, 0.0), "63.1");
        assert_eq!(tick_label(3981.07, 0.0), "3981");
    }

    #[test]
    fn tick_labels_of_a_narrow_range_differ() {
        // RMS errors 0.1709 .. 0.1721: ticks 0.0001 apart must not all read 0.171.
        let labels: Vec<String> = (0..6).map(|i| tick_label(0.1710 + 0.0002 * i as f64, 0.00012)).collect();
        assert_eq!(labels, ["0.171", "0.1712", "0.1714", "0.1716", "0.1718", "0.172"]);
        assert_eq!(tick_label(5.0, 1.0), "5", "a wide range keeps short labels");
    }
}
