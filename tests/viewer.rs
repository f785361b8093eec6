//! What the viewer shows on opening a recording, read back from the `.rrd` with rerun's
//! own decoder: the blueprint store (layout, every time-series view's x range, the
//! timeline, the per-estimate plots), the recording's name and application id; and the
//! live view (`--viewer`), received by the real `rerun` CLI as a gRPC server saving what
//! it gets (`rerun --save`), on loopback.

mod support;

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::Path;

use re_log_encoding::DecoderApp;
use re_sdk::blueprint::components::{TimeRange, TimelineName, ViewClass};
use re_sdk::log::{Chunk, LogMsg};
use re_sdk_types::blueprint::archetypes::{TimeAxis, TimePanelBlueprint, ViewBlueprint};
use re_sdk_types::components::Name;
use re_sdk_types::datatypes::TimeRangeBoundary;
use support::{command, json, rerun_cli, scratch, serial, supervisor};

/// One store of a file: its application id, and its chunks by entity path.
#[derive(Default)]
struct Store {
    app: String,
    chunks: BTreeMap<String, Vec<Chunk>>,
}

/// The recording store and the blueprint store of a file, and whether the blueprint
/// is activated (made active and default).
struct File {
    recording: Store,
    blueprint: Store,
    activated: bool,
}

fn read(path: &Path) -> File {
    let reader = std::io::BufReader::new(std::fs::File::open(path).expect("recording exists"));
    let mut f = File { recording: Store::default(), blueprint: Store::default(), activated: false };
    for msg in DecoderApp::decode_lazy(reader) {
        match msg.expect("decodes") {
            LogMsg::SetStoreInfo(info) => {
                let store = match info.info.store_id.kind() {
                    re_sdk::StoreKind::Recording => &mut f.recording,
                    re_sdk::StoreKind::Blueprint => &mut f.blueprint,
                };
                store.app = info.info.store_id.application_id().to_string();
            }
            LogMsg::ArrowMsg(id, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
                let store = if id.kind() == re_sdk::StoreKind::Blueprint { &mut f.blueprint } else { &mut f.recording };
                store.chunks.entry(chunk.entity_path().to_string()).or_default().push(chunk);
            }
            LogMsg::BlueprintActivationCommand(cmd) => f.activated = cmd.make_active && cmd.make_default,
        }
    }
    f
}

/// The single value of component `C` at `entity`, if logged.
fn mono<C: re_sdk::Component>(store: &Store, entity: &str, component: re_sdk::ComponentIdentifier) -> Option<C> {
    store.chunks.get(entity)?.iter().find_map(|c| c.component_mono::<C>(component, 0)).map(|r| r.expect("deserializes"))
}

/// The views of a blueprint: path -> (class, display name).
fn views(bp: &Store) -> BTreeMap<String, (String, String)> {
    let class = ViewBlueprint::descriptor_class_identifier().component;
    let name = ViewBlueprint::descriptor_display_name().component;
    bp.chunks
        .keys()
        .filter(|p| p.starts_with("/view/") && p.matches('/').count() == 2)
        .filter_map(|p| {
            let c = mono::<ViewClass>(bp, p, class)?;
            let n = mono::<Name>(bp, p, name).map(|n| n.to_string()).unwrap_or_default();
            Some((p.clone(), (c.0.to_string(), n)))
        })
        .collect()
}

fn sim_recording(dir: &Path, name: &str, flags: &[&str]) -> std::path::PathBuf {
    let path = dir.join(name);
    let out = supervisor(&[&["sim", "--record", path.to_str().unwrap()], flags].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    path
}

/// Every time-series view spans t = 0 .. at least the end of the run on the `sim_time`
/// timeline, so the file opens on the whole run in seconds, however long it is (the
/// viewer's own fallback on a 2 000+ tick `tick` timeline is the cursor ± 1 000 ticks).
#[test]
fn a_recording_opens_on_the_whole_run_in_seconds() {
    let dir = scratch("a_recording_opens_on_the_whole_run_in_seconds");
    // 3 000 ticks: past the viewer's 2 000-tick fallback.
    let f = read(&sim_recording(&dir, "run.rrd", &["--disturbance", "10", "--duration", "3"]));
    assert!(f.activated, "the blueprint is made active and default");
    let timeline =
        mono::<TimelineName>(&f.blueprint, "/time_panel", TimePanelBlueprint::descriptor_timeline().component);
    assert_eq!(timeline.map(|t| t.to_string()), Some("sim_time".to_string()), "opens on sim_time");
    let views = views(&f.blueprint);
    let series: Vec<_> = views.iter().filter(|(_, (class, _))| class == "TimeSeries").collect();
    assert!(series.len() >= 7 + 10, "the paper's figures and one plot per estimate: {views:?}");
    for (path, (_, name)) in &series {
        let range =
            mono::<TimeRange>(&f.blueprint, &format!("{path}/TimeAxis"), TimeAxis::descriptor_view_range().component);
        let (start, end) = match range.map(|r| (r.0.start, r.0.end)) {
            Some((TimeRangeBoundary::Absolute(a), TimeRangeBoundary::Absolute(b))) => (a.0, b.0),
            other => panic!("view {name:?}: an absolute x range, not {other:?}"),
        };
        assert_eq!(start, 0, "view {name:?} starts at t = 0");
        assert!(end >= 3_000_000_000, "view {name:?} ends after the run: {end} ns");
    }
    // The data starts at t = 0 on sim_time, so the range's 0 is the run's start.
    let first = &f.recording.chunks["/error/q"][0];
    let t0 = first.iter_indices(&"sim_time".into()).map(|(t, _)| t.as_i64()).min();
    assert_eq!(t0, Some(0), "first tick at t = 0");
}

/// The estimates can be read: plots of each estimate over its truth (with the line
/// 1.0), and one small plot per estimate showing that estimate and its truth only.
#[test]
fn each_estimate_has_a_plot_of_its_own_and_a_ratio_to_its_truth() {
    let dir = scratch("each_estimate_has_a_plot_of_its_own_and_a_ratio_to_its_truth");
    for (law, names) in [("robust", 10usize), ("single-input", 6)] {
        let f = read(&sim_recording(&dir, &format!("{law}.rrd"), &["--controller", law, "--duration", "0.5"]));
        let views = views(&f.blueprint);
        let ratio: Vec<_> = views.values().filter(|(_, n)| n.contains("(1 = truth)")).collect();
        assert_eq!(ratio.len(), names.div_ceil(6), "{law}: ratio plots of at most six: {views:?}");
        // Each per-estimate view shows the estimate and its truth, one series of each,
        // a different one per view.
        let mut shown = Vec::new();
        for (path, (_, name)) in views.iter().filter(|(_, (_, n))| n.ends_with("(flat line)")) {
            let id = path.trim_start_matches("/view/");
            let mut visible_per_entity = Vec::new();
            for entity in ["estimate/a", "truth/a"] {
                let prefix = format!("/view/{id}/ViewContents/overrides/{entity}/visualizers/");
                let flags: Vec<bool> = f
                    .blueprint
                    .chunks
                    .iter()
                    .filter(|(p, _)| p.starts_with(&prefix))
                    .flat_map(|(_, cs)| cs.iter())
                    .filter_map(|c| {
                        c.component_batch::<re_sdk_types::components::Visible>(
                            re_sdk_types::archetypes::SeriesLines::descriptor_visible_series().component,
                            0,
                        )
                    })
                    .flat_map(|r| r.expect("deserializes").into_iter().map(|v| v.0 .0))
                    .collect();
                assert_eq!(flags.len(), names, "{law} {name}: a visibility flag per series of {entity}");
                assert_eq!(flags.iter().filter(|v| **v).count(), 1, "{law} {name}: one series of {entity}");
                visible_per_entity.push(flags.iter().position(|v| *v).unwrap());
            }
            assert_eq!(visible_per_entity[0], visible_per_entity[1], "{law} {name}: the estimate with its own truth");
            shown.push(visible_per_entity[0]);
        }
        shown.sort_unstable();
        assert_eq!(shown, (0..names).collect::<Vec<_>>(), "{law}: every estimate once");
    }
}

/// Runs opened together are told apart by their names and share one application (so
/// one viewer shows them with one layout): a sim and a lockstep run of the same flags.
#[test]
fn recordings_are_named_after_what_ran_and_share_one_application() {
    let _g = serial();
    let dir = scratch("recordings_are_named_after_what_ran_and_share_one_application");
    let flags = ["--controller", "single-input", "--disturbance", "3", "--profile", "belt", "--duration", "0.5"];
    let sim = read(&sim_recording(&dir, "sim.rrd", &flags));
    let live_path = dir.join("live.rrd");
    let out = supervisor(
        &[&["--run-id", "t-viewer-names", "--clock", "lockstep", "--record", live_path.to_str().unwrap()], &flags[..]]
            .concat(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let live = read(&live_path);
    let name = |f: &File| {
        mono::<Name>(&f.recording, "/__properties", re_sdk::RecordingInfo::descriptor_name().component)
            .map(|n| n.to_string())
            .expect("the recording has a name")
    };
    let (a, b) = (name(&sim), name(&live));
    for n in [&a, &b] {
        for part in ["IV.C", "D=3", "belt", "1000 Hz"] {
            assert!(n.contains(part), "{n:?} names {part:?}");
        }
        let when = n.rsplit(' ').next().unwrap();
        assert!(when.parse::<re_sdk::time::Timestamp>().is_ok(), "{n:?} ends with its start time");
    }
    assert!(a.contains(" sim ") && b.contains(" live lockstep "), "{a:?} / {b:?}: sim or live, and the clock");
    assert_ne!(a, b);
    for f in [&sim, &live] {
        assert_eq!(f.recording.app, "cmm-loop");
        assert_eq!(f.blueprint.app, "cmm-loop", "the layout belongs to the same application");
    }
}

/// `rerun --port P --save FILE`: a real viewer endpoint on loopback that writes what it
/// receives to FILE; killed (and waited for) on drop.
struct Receiver {
    child: std::process::Child,
    url: String,
}

impl Receiver {
    fn start(save: &Path) -> Receiver {
        // A port nobody uses: ask the kernel for one, then give it to rerun.
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let mut child = std::process::Command::new(rerun_cli());
        child
            .args(["--bind", "127.0.0.1", "--port", &port.to_string(), "--save"])
            .arg(save)
            .env("RERUN_ANALYTICS", "off")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            // Its own process group: the `rerun` on the PATH is a Python script that
            // runs the real binary as its child, and both must go.
            .process_group(0);
        // SAFETY: between fork and exec only async-signal-safe calls: signal(2). A test
        // run in the background of a non-interactive shell inherits SIGINT ignored; the
        // receiver must end on Ctrl-C as it does for a user.
        unsafe {
            child.pre_exec(|| {
                libc::signal(libc::SIGINT, libc::SIG_DFL);
                Ok(())
            });
        }
        let child = child.spawn().expect("rerun runs");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(std::time::Instant::now() < deadline, "rerun --save did not listen on {port}");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        Receiver { child, url: format!("rerun+http://127.0.0.1:{port}/proxy") }
    }

    /// Stops it the way a user does (Ctrl-C), so that the file is complete.
    fn stop(mut self) {
        self.signal(libc::SIGINT);
    }

    /// Kills it without warning: the viewer going away.
    fn kill(&mut self) {
        self.signal(libc::SIGKILL);
    }

    /// Signals its process group and waits for the script; then until nothing in the
    /// group is left (the real binary finishing its file).
    fn signal(&mut self, sig: i32) {
        let group = self.child.id() as i32;
        // SAFETY: a signal to the process group of the child we spawned.
        unsafe { libc::kill(-group, sig) };
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        // SAFETY: signal 0 only asks whether any process of the group is left (the
        // script is reaped by try_wait; a zombie still counts as left).
        while (self.child.try_wait().ok().flatten().is_none() || unsafe { libc::kill(-group, 0) } == 0)
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        // Whatever did not end by then is killed: a stuck receiver must not hang the suite.
        // SAFETY: as above.
        unsafe { libc::kill(-group, libc::SIGKILL) };
        let _ = self.child.wait();
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Per-tick scalars of a store, by entity and tick.
fn scalars(store: &Store) -> BTreeMap<String, BTreeMap<i64, Vec<f64>>> {
    let component = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
    let mut out: BTreeMap<String, BTreeMap<i64, Vec<f64>>> = BTreeMap::new();
    for (entity, chunks) in &store.chunks {
        for c in chunks.iter().filter(|c| !c.is_static() && c.components().contains_component(component)) {
            let ticks = c.iter_indices(&"tick".into()).map(|(t, _)| t.as_i64());
            let e = out.entry(entity.clone()).or_default();
            for (t, v) in ticks.zip(c.iter_slices::<f64>(component)) {
                e.insert(t, v.to_vec());
            }
        }
    }
    out
}

/// The live view gets what the file gets: every tick of every entity, the layout and
/// the name, and the same recording id (one run).
#[test]
fn the_live_view_receives_the_run_as_the_file_does() {
    let _g = serial();
    let dir = scratch("the_live_view_receives_the_run_as_the_file_does");
    let (got, file) = (dir.join("got.rrd"), dir.join("file.rrd"));
    let receiver = Receiver::start(&got);
    let out = supervisor(&[
        "--run-id",
        "t-viewer-live",
        "--clock",
        "lockstep",
        "--disturbance",
        "10",
        "--duration",
        "2.5",
        "--record",
        file.to_str().unwrap(),
        "--viewer",
        &receiver.url,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(stdout.contains("connected to the end"), "{stdout}");
    receiver.stop();
    let (live, rec) = (read(&got), read(&file));
    let (a, b) = (scalars(&live.recording), scalars(&rec.recording));
    assert_eq!(b["/error/q"].len(), 2500);
    assert!(a == b, "the live view's scalars differ from the file's");
    assert!(live.activated && !views(&live.blueprint).is_empty(), "the layout came too");
    assert_eq!(live.recording.app, "cmm-loop");
}

/// No viewer at the address: reported once, the run and its file complete as without
/// `--viewer`, and the summary says so.
#[test]
fn a_viewer_that_is_not_there_is_reported_once_and_the_run_goes_on() {
    let _g = serial();
    let dir = scratch("a_viewer_that_is_not_there_is_reported_once_and_the_run_goes_on");
    let (file, sum) = (dir.join("run.rrd"), dir.join("run.json"));
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    // Nothing listens on `port` once the probe above is dropped.
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let out = supervisor(&[
        "--run-id",
        "t-viewer-absent",
        "--duration",
        "3",
        "--record",
        file.to_str().unwrap(),
        "--summary",
        sum.to_str().unwrap(),
        "--viewer",
        &url,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.matches("viewer: nothing listening at").count(), 1, "{stderr}");
    let s = json(&sum);
    assert_eq!(s["recording"]["viewer"]["connected"], false, "{}", s["recording"]);
    assert_eq!(s["recording"]["complete"], true, "{}", s["recording"]);
    assert_eq!(s["tracking"]["ticks"], 3000);
}

/// The viewer goes away in the middle of a realtime run: reported once, the run goes on
/// to its end and its file is complete.
#[test]
fn a_viewer_that_goes_away_is_reported_once_and_the_run_goes_on() {
    let _g = serial();
    let dir = scratch("a_viewer_that_goes_away_is_reported_once_and_the_run_goes_on");
    let (got, file, sum) = (dir.join("got.rrd"), dir.join("run.rrd"), dir.join("run.json"));
    let mut receiver = Receiver::start(&got);
    let child = command("supervisor")
        .args(["--run-id", "t-viewer-gone", "--duration", "5", "--disturbance", "10"])
        .args(["--record", file.to_str().unwrap(), "--summary", sum.to_str().unwrap(), "--viewer", &receiver.url])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    receiver.kill();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.matches("viewer: connected to").count(), 1, "{stderr}");
    assert_eq!(stderr.matches("went away").count(), 1, "{stderr}");
    let s = json(&sum);
    assert_eq!(s["recording"]["viewer"]["state"], "viewer went away", "{}", s["recording"]);
    assert_eq!(s["recording"]["complete"], true, "{}", s["recording"]);
    assert_eq!(s["tracking"]["ticks"], 5000);
}

/// The overlay plots of a merged recording: title -> the line name of each entity it
/// shows (the static `SeriesLines` names of the recording).
fn overlay_lines(f: &File) -> Vec<(String, Vec<String>)> {
    let query = re_sdk_types::blueprint::archetypes::ViewContents::descriptor_query().component;
    let names = re_sdk_types::archetypes::SeriesLines::descriptor_names().component;
    views(&f.blueprint)
        .into_iter()
        .filter(|(_, (c, n))| c == "TimeSeries" && !n.starts_with("run 2"))
        .map(|(path, (_, title))| {
            let contents = &f.blueprint.chunks[&format!("{path}/ViewContents")][0];
            let entities: Vec<String> = contents
                .component_batch::<re_sdk::blueprint::components::QueryExpression>(query, 0)
                .expect("contents")
                .expect("deserializes")
                .into_iter()
                .map(|q| q.0.to_string())
                .collect();
            let shown = entities
                .iter()
                .map(|e| {
                    let statics: Vec<_> = f.recording.chunks[e].iter().filter(|c| c.is_static()).collect();
                    let last = statics.iter().rev().find_map(|c| c.component_batch::<Name>(names, 0)).expect("names");
                    let n = last.expect("deserializes");
                    assert_eq!(n.len(), 1, "{title}: {e} is one series");
                    n[0].to_string()
                })
                .collect();
            (title, shown)
        })
        .collect()
}

/// The merged copy of a run's per-tick entity: split into `/x`, `/theta`, `/x3` (error)
/// and `/tau1..3` (control), as is otherwise.
fn merged_equals(
    merged: &BTreeMap<String, BTreeMap<i64, Vec<f64>>>,
    run: usize,
    single: &BTreeMap<String, BTreeMap<i64, Vec<f64>>>,
    e: &str,
) -> bool {
    let parts: &[&str] = match e {
        "/error/q" => &["x", "theta", "x3"],
        "/control/tau" => &["tau1", "tau2", "tau3"],
        _ => return merged[&format!("/run{run}{e}")] == single[e],
    };
    parts.iter().enumerate().all(|(i, p)| {
        let column: BTreeMap<i64, Vec<f64>> = single[e].iter().map(|(k, v)| (*k, vec![v[i]])).collect();
        merged[&format!("/run{run}{e}/{p}")] == column
    })
}

/// `sweep --record`: every run of the grid in one recording, a subtree each holding
/// exactly what `sim --record` of its combination holds, overlaid with lines named by
/// the varied values.
#[test]
fn a_recorded_sweep_overlays_every_run() {
    let dir = scratch("a_recorded_sweep_overlays_every_run");
    let all = dir.join("all.rrd");
    let out = supervisor(&[
        "sweep",
        "--out",
        dir.join("grid").to_str().unwrap(),
        "--duration",
        "0.5",
        "--disturbance",
        "10",
        "--vary",
        "controller=multi-input,robust",
        "--record",
        all.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let f = read(&all);
    let merged = scalars(&f.recording);
    for (i, law) in ["multi-input", "robust"].iter().enumerate() {
        let one = sim_recording(
            &dir,
            &format!("{law}.rrd"),
            &["--controller", law, "--disturbance", "10", "--duration", "0.5"],
        );
        let single = scalars(&read(&one).recording);
        for e in ["/error/q", "/control/tau", "/estimate/a", "/estimate/ratio/1", "/estimate/ratio/2"] {
            assert!(merged_equals(&merged, i + 1, &single, e), "run {} ({law}): {e}", i + 1);
        }
    }
    for (title, mut shown) in overlay_lines(&f) {
        shown.sort();
        assert_eq!(shown, ["controller=multi-input", "controller=robust"], "{title}");
    }
}

fn compare(args: &[&str]) -> std::process::Output {
    supervisor(&[&["compare"], args].concat())
}

/// `supervisor compare`: each run's data under its own subtree, bit for bit; with two
/// runs their difference, which for a lockstep run and `sim` of the same flags is zero
/// at every tick (the two are the same run); one line per run per overlaid plot, named
/// after what differs.
#[test]
fn compare_overlays_the_runs_and_their_difference() {
    let _g = serial();
    let dir = scratch("compare_overlays_the_runs_and_their_difference");
    let flags = ["--disturbance", "10", "--duration", "1.5"];
    let sim = sim_recording(&dir, "sim.rrd", &flags);
    let lockstep = dir.join("lockstep.rrd");
    let out = supervisor(
        &[&["--run-id", "t-compare", "--clock", "lockstep", "--record", lockstep.to_str().unwrap()], &flags[..]]
            .concat(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let robust_a =
        sim_recording(&dir, "a.rrd", &["--controller", "multi-input", "--disturbance", "10", "--duration", "1.5"]);
    let both = dir.join("both.rrd");
    let out = compare(&[sim.to_str().unwrap(), lockstep.to_str().unwrap(), "--out", both.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (f, a, b) = (read(&both), read(&sim), read(&lockstep));
    let (fs, as_, bs) = (scalars(&f.recording), scalars(&a.recording), scalars(&b.recording));
    for e in ["/error/q", "/control/tau", "/estimate/a", "/lyapunov/V"] {
        assert!(merged_equals(&fs, 1, &as_, e), "/run1{e} is sim's {e}");
        assert!(merged_equals(&fs, 2, &bs, e), "/run2{e} is the lockstep run's {e}");
    }
    for d in ["/difference/error", "/difference/tau"] {
        assert_eq!(fs[d].len(), 1500, "{d}: every tick");
        assert!(fs[d].values().flatten().all(|v| *v == 0.0), "{d}: lockstep and sim are the same run");
    }
    // Each overlay plot: one visible series per run, named after what differs.
    let overlays = overlay_lines(&f);
    assert_eq!(overlays.len(), 7, "error and τ per axis, and V");
    for (title, mut shown) in overlays {
        shown.sort();
        assert_eq!(shown, ["live lockstep", "sim"], "{title}");
    }
    // Two laws: the labels are the laws, and the difference is not zero.
    let laws = dir.join("laws.rrd");
    let out = compare(&[robust_a.to_str().unwrap(), sim.to_str().unwrap(), "--out", laws.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("IV.A") && stdout.contains("IV.B"), "{stdout}");
    let fl = scalars(&read(&laws).recording);
    assert!(fl["/difference/error"].values().flatten().any(|v| *v != 0.0), "IV.A and IV.B differ");
}

/// Bad inputs to `compare`: one line naming what is wrong, exit 2, no output file.
#[test]
fn compare_refuses_bad_inputs_and_writes_nothing() {
    let dir = scratch("compare_refuses_bad_inputs_and_writes_nothing");
    let run = sim_recording(&dir, "run.rrd", &["--duration", "0.2"]);
    let csv = dir.join("not.rrd");
    std::fs::write(&csv, "tick,x\n0,1\n").unwrap();
    let out_path = dir.join("out.rrd");
    let (r, o, c) = (run.to_str().unwrap(), out_path.to_str().unwrap(), csv.to_str().unwrap());
    let missing = dir.join("missing.rrd");
    let nowhere = dir.join("no/such/dir.rrd");
    let cases: [(Vec<&str>, &str); 5] = [
        (vec![r, missing.to_str().unwrap(), "--out", o], "missing.rrd"),
        (vec![r, c, "--out", o], "not.rrd"),
        (vec![r, "--out", o], "RUN.rrd"),
        (vec![r, r, "--out", r], "--out"),
        (vec![r, r, "--out", nowhere.to_str().unwrap()], "--out"),
    ];
    for (args, names) in cases {
        let out = compare(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: one line: {stderr}");
        assert!(stderr.contains(names), "{args:?}: names {names}: {stderr}");
        assert!(!out_path.exists(), "{args:?}: nothing written");
    }
}

// Readable at the README's window size (`rerun run.rrd`, 1600×1000): what the viewer
// draws is computed from the blueprint and the recording with the viewer's own rules,
// measured in its screenshots (rerun 0.36.3):
// - chrome: top bar, tab bar and collapsed time panel take 80 of the 1000 points; a
//   view's title and time labels 44, its frame and value labels 70 of its width;
// - time labels: steps of 1, 10, 100 … ns up to 10 s, then 1 min, 10 min, 1 h …; a
//   step's labels are drawn from 60 points apart, at full strength from 80 (egui_plot's
//   `label_spacing`), readable here from 70;
// - legend: a column in the plot's corner, 31 points plus 5.8 per character of its
//   longest name wide (77 points for 8 characters, 135 for 18), 16 + 20 per entry tall,
//   cut (scrolled) beyond 80 % of the plot's height.

const WINDOW: (f64, f64) = (1600.0, 1000.0);
const CHROME_HEIGHT: f64 = 80.0;
const VIEW_TITLE_AND_AXIS: f64 = 44.0;
const VIEW_CHROME_WIDTH: f64 = 70.0;
const READABLE: f64 = 70.0;
const HALF_LABEL: f64 = 16.0;
/// Two lines of one view are told apart at a CIE 1976 ΔE*ab of at least this (ten
/// just-noticeable differences: thin lines need far more than the JND of large patches;
/// the closest pair of the Okabe–Ito palette is 26 apart).
const MIN_DELTA_E: f64 = 20.0;

/// CIE L*a*b* (D65) of an sRGB colour.
fn lab([r, g, b]: [u8; 3]) -> [f64; 3] {
    let lin = |u: u8| {
        let v = u as f64 / 255.0;
        if v <= 0.04045 {
            v / 12.92
        } else {
            ((v + 0.055) / 1.055).powf(2.4)
        }
    };
    let (r, g, b) = (lin(r), lin(g), lin(b));
    let xyz = [
        (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047,
        0.2126 * r + 0.7152 * g + 0.0722 * b,
        (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883,
    ];
    let f = xyz.map(|t: f64| if t > 216.0 / 24389.0 { t.cbrt() } else { (24389.0 / 27.0 * t + 16.0) / 116.0 });
    [116.0 * f[1] - 16.0, 500.0 * (f[0] - f[1]), 200.0 * (f[1] - f[2])]
}

fn delta_e(a: [u8; 3], b: [u8; 3]) -> f64 {
    let (p, q) = (lab(a), lab(b));
    p.iter().zip(q).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

/// The viewer's time steps [s].
const STEPS: [f64; 13] = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 60.0, 600.0, 3600.0, 43_200.0, 86_400.0];

/// Readable time labels on a `range`-second axis `width` points wide.
fn readable_labels(range: f64, width: f64) -> usize {
    let Some(step) = STEPS.iter().find(|s| *s * width / range >= READABLE) else { return 0 };
    ((range * (1.0 - HALF_LABEL / width)) / step * (1.0 + 1e-9)).floor() as usize + 1
}

/// A view placed in the window: its blueprint path, width and height [points].
struct Placed {
    path: String,
    width: f64,
    height: f64,
    /// The column (vertical container) it is stacked in.
    column: Option<String>,
}

fn batch<C: re_sdk::Component>(store: &Store, entity: &str, component: re_sdk::ComponentIdentifier) -> Vec<C> {
    store
        .chunks
        .get(entity)
        .and_then(|cs| cs.iter().rev().find_map(|c| c.component_batch::<C>(component, 0)))
        .map(|r| r.expect("deserializes"))
        .unwrap_or_default()
}

/// Places the container or view at `path` in `width × height`, noting empty regions.
fn place(
    bp: &Store,
    (path, column): (&str, Option<&str>),
    (width, height): (f64, f64),
    out: &mut Vec<Placed>,
    empty: &mut Vec<String>,
) {
    use re_sdk::blueprint::components::{ContainerKind, GridColumns, IncludedContent};
    use re_sdk_types::blueprint::archetypes::ContainerBlueprint;
    if path.starts_with("/view/") {
        out.push(Placed { path: path.to_string(), width, height, column: column.map(str::to_string) });
        return;
    }
    let kind = mono::<ContainerKind>(bp, path, ContainerBlueprint::descriptor_container_kind().component)
        .unwrap_or_else(|| panic!("{path}: a container"));
    let children: Vec<String> = batch::<IncludedContent>(bp, path, ContainerBlueprint::descriptor_contents().component)
        .into_iter()
        .map(|c| format!("/{}", c.0.to_string().trim_start_matches('/')))
        .collect();
    let n = children.len();
    if n == 0 {
        empty.push(format!("{path}: an empty container"));
        return;
    }
    let size = match kind {
        ContainerKind::Tabs => (width, height),
        ContainerKind::Horizontal => (width / n as f64, height),
        ContainerKind::Vertical => (width, height / n as f64),
        ContainerKind::Grid => {
            let columns = mono::<GridColumns>(bp, path, ContainerBlueprint::descriptor_grid_columns().component)
                .map_or(1, |c| c.0 .0 as usize);
            if !n.is_multiple_of(columns) {
                empty.push(format!("{path}: {n} views in a grid of {columns} columns leave empty cells"));
            }
            (width / columns as f64, height / n.div_ceil(columns) as f64)
        }
    };
    let column = (kind == ContainerKind::Vertical).then_some(path);
    for child in children {
        place(bp, (&child, column), size, out, empty);
    }
}

/// Every view of `f`, placed in the README's window.
fn placed_views(f: &File) -> Vec<Placed> {
    use re_sdk::blueprint::components::RootContainer;
    let root = mono::<RootContainer>(
        &f.blueprint,
        "/viewport",
        re_sdk_types::blueprint::archetypes::ViewportBlueprint::descriptor_root_container().component,
    )
    .expect("a root container");
    let b = root.0.bytes;
    let hex = |r: std::ops::Range<usize>| b[r].iter().map(|x| format!("{x:02x}")).collect::<String>();
    let id = format!("{}-{}-{}-{}-{}", hex(0..4), hex(4..6), hex(6..8), hex(8..10), hex(10..16));
    let (mut out, mut empty) = (Vec::new(), Vec::new());
    let root = format!("/container/{id}");
    place(&f.blueprint, (&root, None), (WINDOW.0, WINDOW.1 - CHROME_HEIGHT), &mut out, &mut empty);
    assert!(empty.is_empty(), "{empty:?}");
    out
}

/// The path of the view of the per-tick timing.
fn timing_view(f: &File) -> String {
    let query = re_sdk_types::blueprint::archetypes::ViewContents::descriptor_query().component;
    views(&f.blueprint)
        .into_keys()
        .find(|p| {
            batch::<re_sdk::blueprint::components::QueryExpression>(&f.blueprint, &format!("{p}/ViewContents"), query)
                .iter()
                .any(|q| q.0.to_string() == "/timing/latency")
        })
        .expect("a view of the per-tick timing")
}

/// A series a view draws: its name, colour, and whether it is visible.
struct Line {
    name: String,
    rgb: [u8; 3],
    visible: bool,
}

/// The lines of time-series view `path` and the end of its data [s].
fn lines_of(f: &File, path: &str) -> (Vec<Line>, f64) {
    use re_sdk_types::archetypes::SeriesLines;
    use re_sdk_types::components::{Color, Visible};
    let query = re_sdk_types::blueprint::archetypes::ViewContents::descriptor_query().component;
    let id = path.trim_start_matches("/view/");
    let (mut lines, mut end_ns) = (Vec::new(), 0i64);
    for q in
        batch::<re_sdk::blueprint::components::QueryExpression>(&f.blueprint, &format!("{path}/ViewContents"), query)
    {
        let entity = q.0.to_string();
        let chunks = &f.recording.chunks[&entity];
        let statics: Vec<&Chunk> = chunks.iter().filter(|c| c.is_static()).collect();
        let last = |component| statics.iter().rev().find_map(|c| c.component_batch::<Name>(component, 0));
        let names = last(SeriesLines::descriptor_names().component).expect("names").expect("deserializes");
        let colors: Vec<Color> = statics
            .iter()
            .rev()
            .find_map(|c| c.component_batch::<Color>(SeriesLines::descriptor_colors().component, 0))
            .unwrap_or_else(|| panic!("{entity}: colours of its own"))
            .expect("deserializes");
        assert_eq!(colors.len(), names.len(), "{entity}: a colour per series");
        let prefix = format!("/view/{id}/ViewContents/overrides/{}/visualizers/", entity.trim_start_matches('/'));
        let visible: Vec<bool> = f
            .blueprint
            .chunks
            .iter()
            .filter(|(p, _)| p.starts_with(&prefix))
            .flat_map(|(_, cs)| cs.iter())
            .filter_map(|c| c.component_batch::<Visible>(SeriesLines::descriptor_visible_series().component, 0))
            .flat_map(|r| r.expect("deserializes").into_iter().map(|v| v.0 .0))
            .collect();
        for (i, (n, c)) in names.iter().zip(&colors).enumerate() {
            let [r, g, b, _] = c.0.to_array();
            lines.push(Line { name: n.to_string(), rgb: [r, g, b], visible: visible.get(i).copied().unwrap_or(true) });
        }
        for c in chunks.iter().filter(|c| !c.is_static()) {
            end_ns = c.iter_indices(&"sim_time".into()).map(|(t, _)| t.as_i64()).fold(end_ns, i64::max);
        }
    }
    (lines, end_ns as f64 / 1e9)
}

/// What `assert_readable` saw: how many views with a legend it checked, and every
/// line's name and colour.
struct Seen {
    with_legend: usize,
    colours: BTreeMap<String, [u8; 3]>,
}

/// The readability of every time-series view of `f` (see the constants above).
fn assert_readable(f: &File, what: &str) -> Seen {
    use re_sdk::blueprint::components::Corner2D;
    use re_sdk_types::blueprint::archetypes::PlotLegend;
    use re_sdk_types::components::Visible;
    let class = ViewBlueprint::descriptor_class_identifier().component;
    let mut seen = Seen { with_legend: 0, colours: BTreeMap::new() };
    let mut column_ends: BTreeMap<String, Vec<(String, f64)>> = BTreeMap::new();
    for v in placed_views(f) {
        let title = mono::<Name>(&f.blueprint, &v.path, ViewBlueprint::descriptor_display_name().component)
            .map(|n| n.to_string())
            .unwrap_or_default();
        if mono::<ViewClass>(&f.blueprint, &v.path, class).map(|c| c.0.to_string()).as_deref() != Some("TimeSeries") {
            continue;
        }
        let at = format!("{what}, {title:?} ({:.0}×{:.0} points)", v.width, v.height);
        let (lines, data_end) = lines_of(f, &v.path);
        let shown: Vec<&Line> = lines.iter().filter(|l| l.visible).collect();
        assert!(!shown.is_empty(), "{at}: draws nothing");
        for l in &shown {
            let before = seen.colours.insert(l.name.clone(), l.rgb);
            assert!(before.is_none_or(|c| c == l.rgb), "{at}: {:?} has another colour in another view", l.name);
        }
        for (i, a) in shown.iter().enumerate() {
            for b in &shown[i + 1..] {
                let d = delta_e(a.rgb, b.rgb);
                assert!(d >= MIN_DELTA_E, "{at}: {:?} {:?} and {:?} {:?}: ΔE {d:.1}", a.name, a.rgb, b.name, b.rgb);
            }
        }
        let range = mono::<TimeRange>(
            &f.blueprint,
            &format!("{}/TimeAxis", v.path),
            TimeAxis::descriptor_view_range().component,
        );
        let end = match range.map(|r| r.0.end) {
            Some(TimeRangeBoundary::Absolute(t)) => t.0 as f64 / 1e9,
            other => panic!("{at}: an absolute end, not {other:?}"),
        };
        if let Some(c) = &v.column {
            column_ends.entry(c.clone()).or_default().push((title.clone(), end));
        }
        let plot = (v.width - VIEW_CHROME_WIDTH, v.height - VIEW_TITLE_AND_AXIS);
        let labels = readable_labels(end, plot.0);
        assert!(labels >= 3, "{at}: {labels} readable time labels on 0..{end} s");
        let legend_path = format!("{}/PlotLegend", v.path);
        let legend = mono::<Visible>(&f.blueprint, &legend_path, PlotLegend::descriptor_visible().component);
        // The title names what a view without a legend draws: its one line, or each
        // of its lines by name (`ahat1 and a1 (flat line)`).
        let stem = |name: &str| name.split([' ', '/']).next().unwrap_or_default().to_string();
        match legend.map(|v| v.0 .0) {
            Some(false) => {
                let named = shown.len() == 1 || shown.iter().all(|l| title.contains(&stem(&l.name)));
                assert!(named, "{at}: no legend, and the title does not name every line");
                continue;
            }
            Some(true) => assert!(shown.len() > 1, "{at}: a legend for one line, which the title names"),
            None => panic!("{at}: the legend is left to the viewer's default"),
        }
        let corner = mono::<Corner2D>(&f.blueprint, &legend_path, PlotLegend::descriptor_corner().component);
        assert_eq!(corner, Some(Corner2D::RightTop), "{at}: the legend in the right margin");
        let longest = lines.iter().map(|l| l.name.chars().count()).max().unwrap_or(0);
        let legend_width = 31.0 + 5.8 * longest as f64;
        let data_right = data_end / end * plot.0;
        assert!(
            data_right <= plot.0 - legend_width,
            "{at}: data to {data_right:.0} of {:.0} points, under the legend",
            plot.0
        );
        let legend_height = 16.0 + 20.0 * lines.len() as f64;
        assert!(legend_height <= 0.8 * plot.1, "{at}: a legend of {} entries is cut", lines.len());
        seen.with_legend += 1;
    }
    // Plots stacked in a column share their time range: their labels line up.
    for ends in column_ends.values() {
        assert!(ends.iter().all(|(_, e)| *e == ends[0].1), "{what}: one column, several time ranges: {ends:?}");
    }
    seen
}

/// Every time-series view of every kind of recording (sim of each law family, a live
/// run, compare, sweep) is readable at the README's window size: at least three
/// readable time labels, every pair of lines distinguishable, a legend where there is
/// more than one line and only there, beside the data and not cut; no empty region in
/// any tab. A live run's timing histograms come as one percentile plot, a picture.
#[test]
fn every_view_is_readable_at_the_readmes_window_size() {
    let _g = serial();
    let dir = scratch("every_view_is_readable_at_the_readmes_window_size");
    let robust =
        sim_recording(&dir, "robust.rrd", &["--controller", "robust", "--disturbance", "10", "--duration", "10"]);
    let single = sim_recording(&dir, "single.rrd", &["--controller", "single-input", "--duration", "2"]);
    let live = dir.join("live.rrd");
    let out = supervisor(&[
        "--run-id",
        "t-viewer-readable",
        "--clock",
        "lockstep",
        "--controller",
        "robust",
        "--disturbance",
        "10",
        "--duration",
        "2",
        "--record",
        live.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let both = dir.join("both.rrd");
    let out = compare(&[robust.to_str().unwrap(), live.to_str().unwrap(), "--out", both.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let swept = dir.join("sweep.rrd");
    let out = supervisor(&[
        "sweep",
        "--out",
        dir.join("grid").to_str().unwrap(),
        "--duration",
        "1",
        "--vary",
        "disturbance=0,5,10",
        "--record",
        swept.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for (path, what, at_least) in [
        (&robust, "sim IV.B", 7),
        (&single, "sim IV.C", 5),
        (&live, "live IV.B", 8),
        (&both, "compare", 9),
        (&swept, "sweep", 7),
    ] {
        let seen = assert_readable(&read(path), what);
        assert!(seen.with_legend >= at_least, "{what}: {} time-series views with a legend checked", seen.with_legend);
        if what != "sim IV.B" {
            continue;
        }
        // One hue per axis in every view; the desired trajectory dimmer than the state.
        let c = &seen.colours;
        for axis in [
            ["x [m]", "x − x_d [m]", "τ1 [N]", "d1 [N]", "s1 [m/s]"],
            ["θ [rad]", "θ − θ_d [rad]", "τ2 [N·m]", "d2 [N·m]", "s2 [rad/s]"],
            ["x3 [m]", "x3 − x3_d [m]", "τ3 [N]", "d3 [N]", "s3 [m/s]"],
        ] {
            let hues: Vec<_> = axis.iter().map(|n| c.get(*n).unwrap_or_else(|| panic!("a line {n:?}"))).collect();
            assert!(hues.iter().all(|h| *h == hues[0]), "{axis:?}: {hues:?}");
        }
        for (state, desired) in [("x [m]", "x_d [m]"), ("θ [rad]", "θ_d [rad]"), ("x3 [m]", "x3_d [m]")] {
            let (l, ld) = (lab(c[state])[0], lab(c[desired])[0]);
            assert!(ld < l - 10.0, "{desired} (L* {ld:.0}) dimmer than {state} (L* {l:.0})");
        }
    }
    // The percentile plot: a PNG the size it was drawn, with curves on its background.
    let f = read(&live);
    let blob = f.recording.chunks["/histograms/percentiles"]
        .iter()
        .find_map(|c| {
            c.component_batch::<re_sdk_types::components::Blob>(
                re_sdk_types::archetypes::EncodedImage::descriptor_blob().component,
                0,
            )
        })
        .expect("the percentile plot is logged")
        .expect("deserializes");
    let decoder = png::Decoder::new(std::io::Cursor::new(blob[0].0.to_vec()));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut pixels = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut pixels).expect("decodes");
    assert_eq!((info.width, info.height), (1600, 900));
    // Each quantity plotted per tick is drawn in the percentile plot in the same colour
    // (a lockstep run has no wake lateness: all zero per tick, no curve).
    let timing = &lines_of(&f, &timing_view(&f)).0;
    assert_eq!(timing.len(), 3, "wake lateness, sense → actuate, compute");
    let per_tick = scalars(&f.recording);
    let measured = |i: usize| per_tick["/timing/latency"].values().any(|v| v[i] > 0.0);
    assert!(measured(1) && measured(2), "sense → actuate and compute are measured in lockstep");
    for (_, l) in timing.iter().enumerate().filter(|(i, _)| measured(*i)) {
        let near = pixels.chunks(3).filter(|p| delta_e([p[0], p[1], p[2]], l.rgb) < 5.0).count();
        assert!(near > 500, "{:?} {:?}: {near} pixels of its colour in the percentile plot", l.name, l.rgb);
    }
}
