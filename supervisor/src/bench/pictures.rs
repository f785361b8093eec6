//! `supervisor bench --plots DIR`: each comparison as a latency percentile plot, SVG and
//! PNG, drawn from the figures the bench prints (each percentile's median over the
//! rounds): per wait strategy the loop against its floor, the socket baseline, Zenoh
//! and the loop with D > 0, and where Zenoh's time goes hop by hop; per rate the
//! realtime runs' wake lateness against cyclictest's on the same host.

use std::path::{Path, PathBuf};

use common::error::Error;
use plotters::prelude::{IntoDrawingArea, SVGBackend};

use super::hard_rate::{self, HardRate};
use super::round_trip::RoundTrip;
use super::Stats;
use crate::percentile_plot::{draw, Curve, LIGHT};
use crate::plotting::{draw_png, register_font};
use crate::review::palette;

/// Picture size [px].
const SIZE: (u32, u32) = (1000, 560);

fn curve(i: usize, label: impl Into<String>, s: &Stats) -> Curve {
    Curve { label: label.into(), color: palette::on_light(i), points: s.curve() }
}

/// Writes `name`.svg and `name`.png in `dir`.
fn write(dir: &Path, name: &str, title: &str, curves: &[Curve]) -> Result<Vec<PathBuf>, Error> {
    let (svg, png) = (dir.join(format!("{name}.svg")), dir.join(format!("{name}.png")));
    let fail = |p: &Path, e: Box<dyn std::error::Error>| Error::Internal(format!("--plots {}: {e}", p.display()));
    draw(SVGBackend::new(&svg, SIZE).into_drawing_area(), title, curves, LIGHT, 1).map_err(|e| fail(&svg, e))?;
    draw_png(&png, SIZE, |area| draw(area, title, curves, LIGHT, 1)).map_err(|e| fail(&png, e))?;
    Ok(vec![svg, png])
}

/// The round trip of one wait strategy: every configuration's sense → actuate.
fn round_trip(dir: &Path, r: &RoundTrip) -> Result<Vec<PathBuf>, Error> {
    let w = crate::spelling::kebab(&r.wait);
    let mut curves = vec![
        curve(0, "loop (iceoryx2)", &r.loop_iceoryx2.median),
        curve(1, "floor (bare ping-pong)", &r.floor_pingpong.median),
        curve(2, "socket loop", &r.socket_loop.median),
        curve(3, "zenoh loop (loopback)", &r.loop_zenoh.median),
        curve(4, "loop with D > 0", &r.loop_with_disturbance.median),
    ];
    if let Some(t) = &r.loop_zenoh_tls {
        curves.push(curve(5, "zenoh loop, TLS (loopback)", &t.median));
    }
    let title = format!("round trip, {w} waits: sense → actuate (medians of {} rounds)", r.rounds);
    write(dir, &format!("round-trip-{w}"), &title, &curves)
}

/// Where the Zenoh loop's time goes for one wait strategy: the socket's state hop, the
/// Zenoh floor's hops, the Zenoh loop's state hop (six curves, one per colour).
fn zenoh_hops(dir: &Path, r: &RoundTrip) -> Result<Vec<PathBuf>, Error> {
    let (w, z) = (crate::spelling::kebab(&r.wait), &r.zenoh_hops);
    let curves = [
        ("socket loop: state hop", &z.socket_state),
        ("zenoh floor: put()", &z.put),
        ("zenoh floor: hop to the callback", &z.to_callback),
        ("zenoh floor: hop to the thread", &z.to_thread),
        ("zenoh floor: back, put in callback", &z.back_from_callback),
        ("zenoh loop: state hop", &z.loop_state),
    ];
    let curves: Vec<Curve> = curves.iter().enumerate().map(|(i, (label, m))| curve(i, *label, &m.median)).collect();
    let title = format!("zenoh, {w} waits: each hop's latency against the socket's (medians of {} rounds)", r.rounds);
    write(dir, &format!("zenoh-hops-{w}"), &title, &curves)
}

/// The realtime runs of the picture: the default event-driven loop, with `--rt`, kept
/// awake, and spinning (the table has the rest).
const PICTURED: [&str; 4] = ["event", "event --rt", "event --rt --keep-awake", "spin --rt"];

/// The realtime runs at `rate`: each pictured one's wake lateness, and cyclictest's at
/// the priority of `--rt`.
fn hard_rate_at(dir: &Path, h: &HardRate, rate: f64) -> Result<Vec<PathBuf>, Error> {
    let mut curves = Vec::new();
    let mut cyclictest = None;
    // The table names a run of another profile than `smooth` after it: the pictured runs
    // are those of the bench's profile (the first run's).
    let profile = h.runs.first().map(|r| r.profile.clone()).unwrap_or_default();
    let suffix = if profile == "smooth" { String::new() } else { format!(" {profile}") };
    for name in PICTURED {
        let named = |r: &&super::hard_rate::HardRateRun| hard_rate::config_name(r) == format!("{name}{suffix}");
        let Some(run) = h.runs.iter().filter(|r| r.rate == rate).find(named) else { continue };
        curves.push(curve(curves.len(), format!("loop, {name}"), &run.wake_lateness));
        if name == "event --rt" {
            cyclictest = run.cyclictest.clone();
        }
    }
    if let Some(c) = cyclictest {
        let n = c.count.max(1) as f64;
        let points = vec![(2.0, c.p50_us), (100.0_f64.min(n), c.p99_us), (n, c.max_us)];
        curves.push(Curve { label: "cyclictest, same priority".into(), color: [0, 0, 0], points });
    }
    let title = format!("wake lateness at {rate} Hz, realtime: the loop against cyclictest on this host");
    write(dir, &format!("hard-rate-{rate}hz"), &title, &curves)
}

/// Every picture, in `dir` (created if missing); the files written.
pub fn write_all(dir: &Path, round_trips: &[RoundTrip], hard_rate: Option<&HardRate>) -> Result<Vec<PathBuf>, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(format!("--plots {}", dir.display()), e))?;
    register_font()?;
    let mut written = Vec::new();
    for r in round_trips {
        written.extend(round_trip(dir, r)?);
        written.extend(zenoh_hops(dir, r)?);
    }
    if let Some(h) = hard_rate {
        let mut rates: Vec<f64> = h.runs.iter().map(|r| r.rate).collect();
        rates.sort_by(f64::total_cmp);
        rates.dedup();
        for rate in rates {
            written.extend(hard_rate_at(dir, h, rate)?);
        }
    }
    Ok(written)
}
