//! A test-sized soak: the main job recorded for half a minute with `--progress`, whose
//! lines must show every process's memory flat after the first interval and the
//! recording growing by a constant number of bytes per tick (scripts/soak.sh is the same
//! for minutes or hours).

mod support;

use std::collections::HashMap;

use support::{scratch, serial, supervisor};

/// One `progress key=value ...` line.
fn parse(line: &str) -> HashMap<String, f64> {
    line.split_whitespace()
        .skip(1)
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.parse().unwrap_or(f64::NAN)))
        .collect()
}

#[test]
fn a_recorded_main_job_keeps_memory_flat_and_bytes_per_tick_constant() {
    let _g = serial();
    let dir = scratch("a_recorded_main_job_keeps_memory_flat_and_bytes_per_tick_constant");
    let rrd = dir.join("run.rrd");
    let out = supervisor(&[
        "--run-id",
        "t-soak",
        "--disturbance",
        "10",
        "--duration",
        "32",
        "--progress",
        "4",
        "--record",
        rrd.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<HashMap<String, f64>> = stderr.lines().filter(|l| l.starts_with("progress ")).map(parse).collect();
    assert!(lines.len() >= 6, "a line every 4 s of a 32 s run:\n{stderr}");
    // Each interval's own ticks add up to the total.
    let sum: f64 = lines.iter().map(|l| l["ticks"]).sum();
    assert_eq!(sum, lines.last().unwrap()["total_ticks"], "{stderr}");
    // Memory: after the first interval (start-up, first batches), no process grows by 1 MiB.
    for p in ["supervisor", "plant", "controller"] {
        let key = format!("rss_kib_{p}");
        let first = lines[0][&key];
        let max = lines[1..].iter().map(|l| l[&key]).fold(f64::MIN, f64::max);
        assert!(first.is_finite() && first > 0.0, "{p}: RSS read\n{stderr}");
        assert!(max - first < 1024.0, "{p}: RSS grew {first} -> {max} KiB\n{stderr}");
    }
    // The recording: bytes per tick so far is the same at the second line as at the last
    // (a per-tick cost that grew with the run would raise it), within the lag of one
    // unwritten batch.
    let per_tick = |l: &HashMap<String, f64>| l["recording_bytes"] / l["total_ticks"];
    let (early, late) = (per_tick(&lines[1]), per_tick(lines.last().unwrap()));
    assert!(early > 100.0 && (late / early - 1.0).abs() < 0.15, "bytes per tick {early:.1} then {late:.1}\n{stderr}");
}
