//! The colours of every plot in a recording, and the distance that keeps them apart.
//!
//! One hue per axis in every view (x, θ, x3 and the series that belong to them: τ1, d1,
//! s1, …), so a reviewer learns it once; the desired trajectory in the same hue, dimmed
//! and thinner, so it reads as the guide the measured line follows. The hues are the
//! Okabe–Ito set (distinguishable with the common colour-vision deficiencies), lifted
//! where needed to stand out on the viewer's black plot background.
//!
//! Two lines in one view are distinguishable when their CIE 1976 colour difference
//! ΔE*ab is at least [`MIN_DELTA_E`]. ΔE ≈ 2.3 is a just-noticeable difference between
//! two large patches side by side; a plot's lines are 1–2 px wide and apart, where
//! chroma differences shrink (small-field colour vision), so the bound is ten times
//! that. The closest pair of the Okabe–Ito set itself is ΔE 26 apart (sky blue and
//! blue), so 20 admits a designed categorical palette and rejects near-repeats such as
//! the viewer's hashed default colours gave (two purples a shade apart, ΔE ≈ 2).

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// The smallest CIE 1976 ΔE*ab between two series of one view.
#[cfg(test)]
pub const MIN_DELTA_E: f64 = 20.0;

/// The plot background of the viewer's dark theme (measured in its screenshots).
#[cfg(test)]
pub const BACKGROUND: Rgb = [0, 0, 0];

/// Axis 1, 2, 3 (x, θ, x3): sky blue, orange, bluish green.
pub const AXIS: [Rgb; 3] = [[86, 180, 233], [230, 159, 0], [0, 190, 140]];

/// The desired trajectory of each axis: its hue at 55 % brightness.
pub const DESIRED: [Rgb; 3] = [dim(AXIS[0]), dim(AXIS[1]), dim(AXIS[2])];

/// Categorical colours for series that are not axes (estimates, runs, timings).
pub const CATEGORICAL: [Rgb; 6] =
    [[86, 180, 233], [230, 159, 0], [0, 190, 140], [240, 228, 66], [204, 121, 167], [213, 94, 0]];

/// Light grey: a reference line (the truth 1.0, the norm ‖d‖).
pub const REFERENCE: Rgb = [190, 190, 190];

/// Red: a bound that must not be crossed (D).
pub const BOUND: Rgb = [255, 60, 60];

/// Line widths [ui points]: measured, and desired/reference (thinner).
pub const MEASURED_WIDTH: f32 = 1.5;
/// See [`MEASURED_WIDTH`].
pub const GUIDE_WIDTH: f32 = 1.0;

const fn dim(c: Rgb) -> Rgb {
    [(c[0] as u16 * 55 / 100) as u8, (c[1] as u16 * 55 / 100) as u8, (c[2] as u16 * 55 / 100) as u8]
}

/// Categorical colour `i` (cycling: callers with more series than colours say so).
pub fn categorical(i: usize) -> Rgb {
    CATEGORICAL[i % CATEGORICAL.len()]
}

/// The same for a white background (the docs' figures): the Okabe–Ito set with blue for
/// sky blue and without yellow, which do not stand out on white.
pub const ON_LIGHT: [Rgb; 6] =
    [[0, 114, 178], [230, 159, 0], [0, 158, 115], [213, 94, 0], [204, 121, 167], [86, 86, 86]];

/// Categorical colour `i` on a white background (cycling).
pub fn on_light(i: usize) -> Rgb {
    ON_LIGHT[i % ON_LIGHT.len()]
}

/// CIE L*a*b* (D65) of an sRGB colour.
#[cfg(test)]
pub fn lab(c: Rgb) -> [f64; 3] {
    let linear = |u: u8| {
        let v = u as f64 / 255.0;
        if v <= 0.04045 {
            v / 12.92
        } else {
            ((v + 0.055) / 1.055).powf(2.4)
        }
    };
    let [r, g, b] = c.map(linear);
    // sRGB → XYZ (D65), normalised by the white point.
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    let f = |t: f64| if t > 216.0 / 24389.0 { t.cbrt() } else { (24389.0 / 27.0 * t + 16.0) / 116.0 };
    let (fx, fy, fz) = (f(x), f(y), f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// CIE 1976 ΔE*ab.
#[cfg(test)]
pub fn delta_e(a: Rgb, b: Rgb) -> f64 {
    let (p, q) = (lab(a), lab(b));
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// The closest pair of `colours` (its ΔE, and the pair's indices).
#[cfg(test)]
pub fn closest_pair(colours: &[Rgb]) -> Option<(f64, usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for i in 0..colours.len() {
        for j in i + 1..colours.len() {
            let d = delta_e(colours[i], colours[j]);
            if best.is_none_or(|(b, ..)| d < b) {
                best = Some((d, i, j));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The conversion against published values (sRGB white, black, primaries).
    #[test]
    fn lab_is_cie_lab() {
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 0.05);
        assert!(close(lab([255, 255, 255]), [100.0, 0.0, 0.0]), "{:?}", lab([255, 255, 255]));
        assert!(close(lab([0, 0, 0]), [0.0, 0.0, 0.0]));
        assert!(close(lab([255, 0, 0]), [53.24, 80.09, 67.20]), "{:?}", lab([255, 0, 0]));
        assert!(close(lab([0, 255, 0]), [87.73, -86.18, 83.18]), "{:?}", lab([0, 255, 0]));
        assert!(close(lab([0, 0, 255]), [32.30, 79.19, -107.86]), "{:?}", lab([0, 0, 255]));
    }

    /// Every set a view draws together is at least the bound apart, and each colour
    /// stands out from the background by more.
    #[test]
    fn every_set_drawn_together_is_distinguishable() {
        let states: Vec<Rgb> = AXIS.iter().chain(DESIRED.iter()).copied().collect();
        let disturbance: Vec<Rgb> = AXIS.iter().copied().chain([REFERENCE, BOUND]).collect();
        // IV.C's six estimates share a plot with the truth line.
        let truth_and_estimates: Vec<Rgb> = CATEGORICAL.iter().copied().chain([REFERENCE]).collect();
        for (name, set) in [
            ("states", states),
            ("disturbance", disturbance),
            ("estimates", truth_and_estimates),
            ("categorical", CATEGORICAL.to_vec()),
        ] {
            let (d, i, j) = closest_pair(&set).unwrap();
            assert!(d >= MIN_DELTA_E, "{name}: {:?} and {:?} are ΔE {d:.1} apart", set[i], set[j]);
            for c in set {
                assert!(delta_e(c, BACKGROUND) >= 2.0 * MIN_DELTA_E, "{name}: {c:?} on the background");
            }
        }
    }

    /// The light set is as far apart, and each colour stands out from white.
    #[test]
    fn the_light_set_is_distinguishable_on_white() {
        let (d, i, j) = closest_pair(&ON_LIGHT).unwrap();
        assert!(d >= MIN_DELTA_E, "{:?} and {:?} are ΔE {d:.1} apart", ON_LIGHT[i], ON_LIGHT[j]);
        for c in ON_LIGHT {
            assert!(delta_e(c, [255, 255, 255]) >= 2.0 * MIN_DELTA_E, "{c:?} on white");
        }
    }

    /// The bound rejects what the viewer's hashed defaults did (two purples a shade
    /// apart) and the closest Okabe–Ito pair passes it.
    #[test]
    fn the_bound_separates_a_palette_from_near_repeats() {
        assert!(delta_e([204, 90, 230], [210, 96, 236]) < MIN_DELTA_E);
        assert!(delta_e([213, 94, 0], [230, 159, 0]) > MIN_DELTA_E);
    }
}
