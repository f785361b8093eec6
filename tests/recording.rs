//! `--record`: the `.rrd` is decoded with the rerun crate's own decoder and checked
//! against the trace of the same run; files are also checked with the official
//! `rerun rrd verify` (the `rerun` CLI from `pip install rerun-sdk==0.36.3`).

mod support;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Stdio;

use re_log_encoding::DecoderApp;
use re_sdk::log::{Chunk, LogMsg};
use support::{alive, command, longer_than, rerun_cli, scratch, serial, shm_files, supervisor, wait_for_children};

/// What a recording holds: per entity, the rows on the `tick` timeline with their
/// scalars; the timelines seen; the number of text-log rows.
#[derive(Debug, Default, PartialEq)]
struct Rrd {
    scalars: BTreeMap<String, BTreeMap<i64, Vec<f64>>>,
    timelines: BTreeSet<String>,
    entities: BTreeSet<String>,
    events: usize,
    images: usize,
}

fn decode(path: &Path) -> Rrd {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("recording exists"));
    let mut rrd = Rrd::default();
    let scalars = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
    let text = re_sdk_types::archetypes::TextLog::descriptor_text().component;
    let image = re_sdk_types::archetypes::EncodedImage::descriptor_blob().component;
    for msg in DecoderApp::decode_lazy(file) {
        let msg = msg.expect("decodes");
        let LogMsg::ArrowMsg(store, arrow) = msg else { continue };
        if store.kind() != re_sdk::StoreKind::Recording {
            continue;
        }
        let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
        let entity = chunk.entity_path().to_string();
        rrd.entities.insert(entity.clone());
        for name in chunk.timelines().keys() {
            rrd.timelines.insert(name.to_string());
        }
        if chunk.components().contains_component(text) {
            rrd.events += chunk.num_rows();
        }
        if chunk.components().contains_component(image) {
            rrd.images += 1;
        }
        if chunk.components().contains_component(scalars) && !chunk.is_static() {
            let ticks: Vec<i64> = chunk.iter_indices(&"tick".into()).map(|(t, _)| t.as_i64()).collect();
            let values: Vec<Vec<f64>> = chunk.iter_slices::<f64>(scalars).map(|s| s.to_vec()).collect();
            assert_eq!(ticks.len(), values.len());
            let e = rrd.scalars.entry(entity).or_default();
            for (t, v) in ticks.into_iter().zip(values) {
                assert!(e.insert(t, v).is_none(), "tick {t} logged twice");
            }
        }
    }
    rrd
}

fn verify(path: &Path) {
    let out = std::process::Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(path)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .expect("rerun runs");
    assert!(
        out.status.success(),
        "rerun rrd verify {}: {}{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

const PER_TICK: [&str; 11] = [
    "/plant/q",
    "/reference/q",
    "/error/q",
    "/control/tau",
    "/controller/s",
    "/estimate/a",
    "/estimate/ratio/1",
    "/estimate/ratio/2",
    "/lyapunov/V",
    "/disturbance/d",
    "/disturbance/norm",
];

/// Constants of the run, logged at the first and last tick of each batch only (the
/// viewer draws the same flat line at a fraction of the bytes).
const CONSTANT: [&str; 3] = ["/truth/a", "/truth/ratio", "/disturbance/bound"];

/// A constant's rows: at least the run's first and last tick, far fewer than one per
/// tick, every one holding `want`.
fn assert_constant(rrd: &Rrd, entity: &str, ticks: i64, want: &[f64]) {
    let rows = &rrd.scalars[entity];
    assert!(rows.contains_key(&0) && rows.contains_key(&(ticks - 1)), "{entity}: first and last tick");
    assert!(rows.len() as i64 <= 2 * (ticks / 100 + 1), "{entity}: {} rows for {ticks} ticks", rows.len());
    for (k, v) in rows {
        assert_eq!(v, want, "{entity} at tick {k}");
    }
}

/// Recorded values equal the trace CSV of the same run, tick for tick and bit for bit;
/// every per-tick entity has one row per tick on both timelines.
#[test]
fn recording_of_a_live_run_matches_its_trace() {
    let _g = serial();
    let dir = scratch("recording_of_a_live_run_matches_its_trace");
    let (csv, rrd_path) = (dir.join("run.csv"), dir.join("run.rrd"));
    let out = supervisor(&[
        "--run-id",
        "t-record",
        "--clock",
        "lockstep",
        "--disturbance",
        "10",
        "--duration",
        "1.5",
        "--trace",
        csv.to_str().unwrap(),
        "--record",
        rrd_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rrd = decode(&rrd_path);
    for t in ["tick", "sim_time"] {
        assert!(rrd.timelines.contains(t), "timeline {t} missing: {:?}", rrd.timelines);
    }
    for e in PER_TICK.iter().chain(&["/timing/latency"]) {
        assert_eq!(rrd.scalars.get(*e).map(|m| m.len()), Some(1500), "{e}: rows");
    }
    assert!(rrd.entities.contains("/events") && rrd.events >= 2, "start and end events");
    assert_eq!(rrd.images, 1, "one percentile plot of the histograms");
    let (header, rows) = common::trace::read(&csv).unwrap();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let truth = common::config::ExperimentArgs::default().resolve().unwrap().params().a.to_vec();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for r in &rows {
        let k = r[0] as i64;
        let csv_cols = |names: &[&str]| names.iter().map(|n| r[col(n)]).collect::<Vec<f64>>();
        let checks: [(&str, Vec<f64>); 7] = [
            ("/plant/q", csv_cols(&["x", "theta", "x3"])),
            ("/reference/q", csv_cols(&["xd", "thetad", "x3d"])),
            ("/error/q", csv_cols(&["ex", "etheta", "ex3"])),
            ("/control/tau", csv_cols(&["tau1", "tau2", "tau3"])),
            ("/disturbance/d", csv_cols(&["d1", "d2", "d3"])),
            ("/controller/s", csv_cols(&["s1", "s2", "s3"])),
            ("/lyapunov/V", csv_cols(&["V"])),
        ];
        for (e, want) in checks {
            assert_eq!(bits(&rrd.scalars[e][&k]), bits(&want), "{e} at tick {k}");
        }
        let est: Vec<f64> = (1..=10).map(|i| r[col(&format!("ahat{i}"))]).collect();
        assert_eq!(bits(&rrd.scalars["/estimate/a"][&k]), bits(&est), "estimates at tick {k}");
        // Each estimate over its truth (in two plots of five): the line 1.0 is the truth.
        let ratio: Vec<f64> = est.iter().zip(&truth).map(|(e, a)| e / a).collect();
        assert_eq!(bits(&rrd.scalars["/estimate/ratio/1"][&k]), bits(&ratio[..5]), "â/a 1–5 at tick {k}");
        assert_eq!(bits(&rrd.scalars["/estimate/ratio/2"][&k]), bits(&ratio[5..]), "â/a 6–10 at tick {k}");
        let norm = rrd.scalars["/disturbance/norm"][&k].clone();
        assert!(norm.len() == 1 && norm[0] <= 10.0, "‖d‖ within D at tick {k}: {norm:?}");
    }
    assert_constant(&rrd, "/disturbance/bound", 1500, &[10.0]);
    assert_constant(&rrd, "/truth/a", 1500, &truth);
    assert_constant(&rrd, "/truth/ratio", 1500, &[1.0]);
    verify(&rrd_path);
}

/// A lockstep run and `sim` of the same experiment record the same data (timing,
/// histograms and events aside, which only a live run has).
#[test]
fn lockstep_and_sim_recordings_hold_the_same_data() {
    let _g = serial();
    let dir = scratch("lockstep_and_sim_recordings_hold_the_same_data");
    let exp = ["--controller", "single-input", "--disturbance", "3", "--profile", "belt", "--duration", "1"];
    let live = dir.join("live.rrd");
    let sim = dir.join("sim.rrd");
    let out = supervisor(
        &[&["--run-id", "t-record-same", "--clock", "lockstep", "--record", live.to_str().unwrap()], &exp[..]].concat(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = supervisor(&[&["sim", "--record", sim.to_str().unwrap()], &exp[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (a, b) = (decode(&live), decode(&sim));
    // IV.C's six estimates are one plot of ratios.
    for e in PER_TICK.into_iter().filter(|e| *e != "/estimate/ratio/2") {
        assert_eq!(a.scalars.get(e).map(|m| m.len()), Some(1000), "{e}");
        assert!(a.scalars[e] == b.scalars[e], "{e} differs between lockstep and sim");
    }
    for e in CONSTANT {
        assert!(a.scalars[e] == b.scalars[e], "{e} differs between lockstep and sim");
    }
    verify(&live);
    verify(&sim);
}

/// The identifiability monitor's slowest rate is in the recording beside the estimates,
/// one row on the last tick of each whole 5 s window, equal (as log₁₀) to what the summary
/// reports.
#[test]
fn the_identifiability_monitor_is_recorded_per_window() {
    let _g = serial();
    let dir = scratch("the_identifiability_monitor_is_recorded_per_window");
    let rec = dir.join("sim.rrd");
    let summary = dir.join("summary.json");
    let out = supervisor(&[
        "sim",
        "--controller",
        "multi-input",
        "--trajectory",
        "exciting",
        "--duration",
        "12",
        "--record",
        rec.to_str().unwrap(),
        "--summary",
        summary.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = common::summary::Summary::read(&summary).unwrap();
    let windows = s.tracking.identifiability.expect("IV.A is monitored").window_slowest_rates;
    assert_eq!(windows.len(), 2, "{windows:?}");
    let rows = &decode(&rec).scalars["/adaptation/slowest_rate"];
    let logged: Vec<(i64, f64)> = rows.iter().map(|(k, v)| (*k, v[0])).collect();
    let want: Vec<(i64, f64)> = windows.iter().zip([4999, 9999]).map(|(r, k)| (k, r.log10())).collect();
    assert_eq!(logged, want);
    verify(&rec);
}

/// Ctrl-C in the middle of a recorded realtime run: the file is complete (the official
/// verifier accepts it) and holds every tick the summary counts.
#[test]
fn ctrl_c_leaves_a_complete_recording() {
    let _g = serial();
    let dir = scratch("ctrl_c_leaves_a_complete_recording");
    let (rrd_path, sum) = (dir.join("run.rrd"), dir.join("run.json"));
    let child = command("supervisor")
        .args(["--run-id", "t-record-ctrl-c", "--disturbance", "10", "--duration", "60"])
        .args(["--record", rrd_path.to_str().unwrap(), "--summary", sum.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Past its first batches (about 500 B a tick): the run is under way, not starting.
    let kids = wait_for_children(child.id(), 2, || longer_than(&rrd_path, 1_000_000));
    // SAFETY: a signal to the child we spawned.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sum).unwrap()).unwrap();
    assert_eq!(s["recording"]["complete"], true, "{}", s["recording"]);
    let ticks = s["tracking"]["ticks"].as_u64().unwrap() as usize;
    verify(&rrd_path);
    let rrd = decode(&rrd_path);
    for e in PER_TICK {
        assert_eq!(rrd.scalars[e].len(), ticks, "{e}: every tick recorded");
    }
    assert_constant(&rrd, "/disturbance/bound", ticks as i64, &[10.0]);
    assert!(rrd.events >= 3, "start, stop request and end are logged");
    for k in kids {
        assert!(!alive(k));
    }
    assert!(shm_files("t-record-ctrl-c").is_empty());
}

/// A recording that cannot be written fails fast, before anything starts.
#[test]
fn unwritable_recording_fails_before_the_loop_starts() {
    let _g = serial();
    for args in [vec!["--record", "/nonexistent-dir/run.rrd"], vec!["sim", "--record", "/proc/run.rrd"]] {
        let out = supervisor(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("--record"), "{err}");
        assert!(out.stdout.is_empty(), "nothing ran");
    }
}

/// Unmounts on drop, so a failing test leaves no mount behind.
struct Mount(std::path::PathBuf);

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// The disk fills in the middle of a recorded run (a 300 KiB tmpfs): the loop keeps
/// running to the end, the error is reported, and the summary marks the recording
/// incomplete.
#[test]
fn a_full_disk_marks_the_recording_incomplete_but_the_run_goes_on() {
    if !support::root_or_skip("a_full_disk_marks_the_recording_incomplete_but_the_run_goes_on", "to mount a tmpfs") {
        return;
    }
    let _g = serial();
    let dir = scratch("a_full_disk_marks_the_recording_incomplete_but_the_run_goes_on");
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let st = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=300k", "tmpfs"])
        .arg(&small)
        .status()
        .expect("mount runs");
    assert!(st.success(), "this test needs to mount a small tmpfs (root, as on the CI machines)");
    let _m = Mount(small.clone());
    let (rrd_path, sum) = (small.join("run.rrd"), dir.join("run.json"));
    let out = supervisor(&[
        "--run-id",
        "t-record-full",
        "--duration",
        "3",
        "--record",
        rrd_path.to_str().unwrap(),
        "--summary",
        sum.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "the loop itself is fine: {}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sum).unwrap()).unwrap();
    assert_eq!(s["tracking"]["ticks"], 3000, "every tick ran");
    assert_eq!(s["recording"]["complete"], false);
    assert!(s["recording"]["error"].as_str().is_some_and(|e| !e.is_empty()));
    assert!(String::from_utf8_lossy(&out.stdout).contains("INCOMPLETE"));
    assert!(shm_files("t-record-full").is_empty());
}
