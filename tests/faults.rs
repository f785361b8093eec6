//! Faults injected for real: signals to the real processes, then what the user relies
//! on (exit codes, messages, safe state, nothing left behind). Serialized with the other
//! end-to-end tests.

mod support;

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::Duration;

use support::{alive, command, json, longer_than, scratch, serial, shm_files, supervisor, wait_for_children};

fn start(run_id: &str, dir: &Path, args: &[&str]) -> Child {
    command("supervisor")
        .args(["--run-id", run_id])
        .args(["--trace", dir.join("run.csv").to_str().unwrap(), "--summary", dir.join("run.json").to_str().unwrap()])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts")
}

fn named(kids: &[u32], name: &str) -> u32 {
    kids.iter()
        .copied()
        .find(|k| std::fs::read_to_string(format!("/proc/{k}/comm")).map(|c| c.trim() == name).unwrap_or(false))
        .unwrap_or_else(|| panic!("no {name} among {kids:?}"))
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: sending a signal to a pid we spawned (or its child).
    unsafe { libc::kill(pid as i32, sig) };
}

fn gone_within(pid: u32, timeout: Duration) -> bool {
    let until = std::time::Instant::now() + timeout;
    while alive(pid) && std::time::Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    !alive(pid)
}

/// `--restart controller`: the run completes its duration, the controller rejoins, the
/// plant leaves its safe state once fresh samples flow, and the outage is counted.
#[test]
fn restarted_controller_rejoins_and_the_run_completes() {
    let _g = serial();
    let dir = scratch("restarted_controller_rejoins_and_the_run_completes");
    // A miss limit of 5 (5 ms) makes a re-spawn (exec, node, ports: tens of ms) show as a
    // safe-state outage, while host stalls that long are rare.
    let sup = start(
        "t-restart",
        &dir,
        &["--duration", "3", "--disturbance", "10", "--restart", "controller", "--miss-limit", "5"],
    );
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 400_000));
    let old = named(&kids, "controller");
    kill(old, libc::SIGKILL);
    let out = sup.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    let s = json(&dir.join("run.json"));
    assert_eq!(s["tracking"]["ticks"], 3000, "the run completes its duration");
    assert_eq!(s["misses"]["controller_restarts"], 1);
    let misses = s["misses"]["control"].as_u64().unwrap();
    assert!(misses > 0, "the outage shows as misses");
    let (_, rows) = common::trace::read(&dir.join("run.csv")).unwrap();
    assert_eq!(rows.len(), 3000);
    // Columns: tau1..3 at 14..16, estimates from 23 on.
    let applied = |r: &Vec<f64>| r[14] != 0.0 || r[16] != 0.0;
    // The outage: after `miss_limit` held ticks the plant applies zero force.
    // (The kill came after at least ~600 rows had been written.)
    let outage = rows.iter().skip(500).position(|r| !applied(r)).expect("the plant went to its safe state") + 500;
    let back = outage + rows[outage..].iter().position(applied).expect("control resumes");
    // Rejoined: from then on the control is applied, but for what a later safe state of
    // its own explains. A host stall of 5 ms (the miss limit) anywhere in the remaining
    // ~2 s puts the plant in its safe state again for a few ticks; the summary counts
    // each entry, so zero force after the rejoin is allowed only with a second entry,
    // and never for more than a tenth of the rest of the run.
    let entries = s["misses"]["safe_state_entries"].as_u64().unwrap();
    let after: Vec<&Vec<f64>> = rows[back..].iter().collect();
    let unapplied: Vec<f64> = after.iter().filter(|r| !applied(r)).map(|r| r[0]).collect();
    assert!(
        unapplied.is_empty() || entries >= 2,
        "control applied from tick {back} on but for a second safe state; not at ticks {unapplied:?} with {entries} safe-state entries (longest miss run {})",
        s["misses"]["longest_run"]
    );
    assert!(
        unapplied.len() * 10 < after.len(),
        "control applied for most of the rest of the run: {} of {} ticks without ({entries} safe-state entries)",
        unapplied.len(),
        after.len()
    );
    // Resumed from the last estimates, not from â(0): the mass estimate continues from
    // where it was before the outage.
    let (initial, before, resumed) = (rows[0][23 + 8], rows[outage - 1][23 + 8], rows[back][23 + 8]);
    assert!((before - initial).abs() > 10.0, "â9 should have moved before the kill: {initial} → {before}");
    // Resumed, not reset, and not adapted on the free-running plant while it was in its
    // safe state: where it was, up to the few ticks since the plant took control back.
    assert!(
        (resumed - before).abs() < 0.1 * (before - initial).abs(),
        "â9: initial {initial}, before {before} (row {}), resumed {resumed} (row {back}); misses {}",
        outage - 1,
        s["misses"]
    );
    assert!(shm_files("t-restart").is_empty());
}

/// SIGSTOP of the controller for fewer periods than the miss limit, then SIGCONT:
/// misses are counted, no safe state, the run completes.
#[test]
fn stopped_and_continued_controller_costs_misses_but_no_safe_state() {
    let _g = serial();
    let dir = scratch("stopped_and_continued_controller_costs_misses_but_no_safe_state");
    // A limit of 1000 misses at 1 kHz: a 150 ms stop is ~150 periods, far below it.
    // (Not a lower rate: below ~250 Hz the paper's law is unstable from rest.)
    let sup = start("t-sigstop", &dir, &["--duration", "3", "--miss-limit", "1000"]);
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    let ctl = named(&kids, "controller");
    kill(ctl, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(150));
    kill(ctl, libc::SIGCONT);
    let out = sup.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = json(&dir.join("run.json"));
    assert_eq!(s["tracking"]["ticks"], 3000);
    assert!(s["misses"]["control"].as_u64().unwrap() >= 50, "{}", s["misses"]);
    assert_eq!(s["misses"]["safe_state_entries"], 0, "{}", s["misses"]);
}

/// SIGKILL of the plant: the supervisor says so, exits 3, the controller is gone and
/// nothing of the run is left in /dev/shm.
#[test]
fn killed_plant_is_reported_and_cleaned_up() {
    let _g = serial();
    let dir = scratch("killed_plant_is_reported_and_cleaned_up");
    let sup = start("t-kill-plant", &dir, &["--duration", "60"]);
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    kill(named(&kids, "plant"), libc::SIGKILL);
    let out = sup.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("plant was killed by signal 9"), "{err}");
    for k in kids {
        assert!(!alive(k), "{k} left running");
    }
    assert!(shm_files("t-kill-plant").is_empty(), "{:?}", shm_files("t-kill-plant"));
    // The outputs are still written.
    assert!(json(&dir.join("run.json"))["fault"]["code"] == 3);
}

/// SIGKILL of the supervisor: the children notice and exit on their own; the next run
/// with the same id starts cleanly.
#[test]
fn children_exit_when_the_supervisor_is_killed() {
    let _g = serial();
    let dir = scratch("children_exit_when_the_supervisor_is_killed");
    let mut sup = start("t-kill-supervisor", &dir, &["--duration", "60"]);
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    assert_eq!(kids.len(), 2);
    kill(sup.id(), libc::SIGKILL);
    let _ = sup.wait();
    for k in &kids {
        assert!(gone_within(*k, Duration::from_secs(3)), "child {k} outlived the supervisor");
    }
    let rerun = dir.join("again.csv");
    let out = supervisor(&[
        "--run-id",
        "t-kill-supervisor",
        "--clock",
        "lockstep",
        "--duration",
        "0.5",
        "--trace",
        rerun.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(shm_files("t-kill-supervisor").is_empty());
}

/// SIGKILL of all three at once, then a fresh run with the same run id succeeds (stale
/// nodes and services of the dead run are cleaned up) and leaves nothing behind: not in
/// `/dev/shm`, not in the iceoryx2 root, not in the dead nodes' directories.
#[test]
fn a_run_after_killing_everything_starts_cleanly() {
    let _g = serial();
    let dir = scratch("a_run_after_killing_everything_starts_cleanly");
    let mut sup = start("t-kill-all", &dir, &["--duration", "60", "--disturbance", "10"]);
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    for k in &kids {
        kill(*k, libc::SIGKILL);
    }
    kill(sup.id(), libc::SIGKILL);
    let _ = sup.wait();
    for k in &kids {
        assert!(gone_within(*k, Duration::from_secs(2)));
    }
    let left = shm_files("t-kill-all");
    assert!(!left.is_empty(), "the killed run should have left shared memory (else this test proves nothing)");
    // Each killed process leaves its node's directory in the iceoryx2 root, too.
    assert!(left.iter().any(|f| f.contains("/iceoryx2/nodes/")), "no node directory left: {left:?}");
    let csv = dir.join("fresh.csv");
    let out = supervisor(&[
        "--run-id",
        "t-kill-all",
        "--clock",
        "lockstep",
        "--disturbance",
        "10",
        "--duration",
        "1",
        "--trace",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (_, rows) = common::trace::read(&csv).unwrap();
    assert_eq!(rows.len(), 1000);
    let left = shm_files("t-kill-all");
    assert!(left.is_empty(), "{} files left, the first: {:?}", left.len(), &left[..left.len().min(3)]);
}

/// A control value beyond the force limit is rejected by the plant and counts as a
/// miss; enough of them put the plant in its safe state. (`--max-force` far below what
/// the law asks for makes every sample absurd.)
#[test]
fn absurd_control_values_are_rejected_as_misses() {
    let _g = serial();
    let dir = scratch("absurd_control_values_are_rejected_as_misses");
    let sup = start("t-absurd", &dir, &["--duration", "0.5", "--max-force", "1e-6"]);
    let out = sup.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = json(&dir.join("run.json"));
    let rejected = s["misses"]["rejected_controls"].as_u64().unwrap();
    assert!(rejected >= 450, "rejected {rejected} of 500");
    assert!(s["misses"]["control"].as_u64().unwrap() >= rejected);
    assert_eq!(s["misses"]["safe_state_entries"], 1);
    let (_, rows) = common::trace::read(&dir.join("run.csv")).unwrap();
    // Nothing absurd was ever applied.
    assert!(rows.iter().all(|r| r[14].abs() <= 1e-6 && r[15].abs() <= 1e-6 && r[16].abs() <= 1e-6));
}

/// A controller that stops answering for longer than `--hang-timeout-ms` (SIGSTOP, no
/// SIGCONT) is declared hung: exit 5 naming the controller, nothing left running.
#[test]
fn hung_controller_is_detected() {
    let _g = serial();
    let dir = scratch("hung_controller_is_detected");
    let sup = start("t-hung", &dir, &["--duration", "60", "--hang-timeout-ms", "300"]);
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    kill(named(&kids, "controller"), libc::SIGSTOP);
    let out = sup.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "{err}");
    assert!(err.contains("controller hung"), "{err}");
    for k in kids {
        assert!(gone_within(k, Duration::from_secs(3)), "{k} left running");
    }
    assert!(shm_files("t-hung").is_empty());
    let s = json(&dir.join("run.json"));
    assert!(s["misses"]["safe_state_entries"].as_u64().unwrap() >= 1, "the plant went safe meanwhile");
}

/// Stderr of a finished child.
fn stderr_of(child: &mut Child) -> String {
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    err
}

/// An internal error of the supervisor in the middle of a run (injected through its
/// test hook) ends the run with exit 1, and the run guard still stops and reaps both
/// children and removes every file of the run.
#[test]
fn an_internal_error_mid_run_leaves_nothing_behind() {
    let _g = serial();
    let dir = scratch("an_internal_error_mid_run_leaves_nothing_behind");
    let mut sup = command("supervisor")
        .env("CMM_TEST_INTERNAL_ERROR_AT_TICK", "1500")
        .args(["--run-id", "t-internal", "--duration", "30", "--disturbance", "10"])
        .args(["--trace", dir.join("run.csv").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let kids = wait_for_children(sup.id(), 2, || !shm_files("t-internal").is_empty());
    assert_eq!(kids.len(), 2, "plant and controller started");
    let status = sup.wait().unwrap();
    let err = stderr_of(&mut sup);
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("injected internal error at tick 1500"), "{err}");
    for k in &kids {
        assert!(!alive(*k), "child {k} outlived the supervisor's error");
    }
    assert!(shm_files("t-internal").is_empty(), "{:?}", shm_files("t-internal"));
    assert!(!common::os::user_dir::runs().join("t-internal.lock").exists(), "the claim is released");
}

/// While a run holds its id, a second run with the same id is refused (one line naming
/// the id and the holder, exit 2) without touching the first, which completes.
#[test]
fn a_second_run_with_a_live_runs_id_is_refused() {
    let _g = serial();
    let dir = scratch("a_second_run_with_a_live_runs_id_is_refused");
    let mut first = start("t-same-id", &dir, &["--duration", "3"]);
    let kids = wait_for_children(first.id(), 2, || !shm_files("t-same-id").is_empty());
    assert_eq!(kids.len(), 2);
    let second = supervisor(&["--run-id", "t-same-id", "--duration", "1"]);
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("--run-id = t-same-id") && err.contains(&first.id().to_string()), "{err}");
    let status = first.wait().unwrap();
    assert!(status.success(), "the first run was disturbed: {}", stderr_of(&mut first));
    let (_, rows) = common::trace::read(&dir.join("run.csv")).unwrap();
    assert_eq!(rows.len(), 3000, "the first run is complete");
    assert!(shm_files("t-same-id").is_empty());
}

/// A SIGKILLed supervisor with the default run id (`cmm<pid>`, which no later run will
/// have) leaves its files; the next run, whatever its id, removes them.
#[test]
fn the_next_run_removes_what_a_killed_default_id_run_left() {
    let _g = serial();
    let dir = scratch("the_next_run_removes_what_a_killed_default_id_run_left");
    let mut sup = command("supervisor")
        .args(["--duration", "60", "--trace", dir.join("run.csv").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let id = format!("cmm{}", sup.id());
    let kids = wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 20_000));
    kill(sup.id(), libc::SIGKILL);
    let _ = sup.wait();
    for k in &kids {
        assert!(gone_within(*k, Duration::from_secs(2)), "children follow their parent");
    }
    assert!(!shm_files(&id).is_empty(), "the killed run left files (else this test proves nothing)");
    let out = supervisor(&["--run-id", "t-after-kill", "--clock", "lockstep", "--duration", "0.1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
}

/// A hand-written `--spec` gets the validation every flag gets: one line naming the
/// field, exit 2, for both children (a short Γ used to panic on a slice length).
#[test]
fn a_hand_written_spec_is_validated() {
    let exp = common::config::ExperimentArgs::default().resolve().unwrap();
    let live = common::options::LiveOptions { clock: common::options::ClockMode::Lockstep, ..Default::default() };
    let spec = common::spec::Spec::new("t-spec", exp, live);
    let mut json: serde_json::Value = serde_json::from_str(&spec.to_json()).unwrap();
    json["experiment"]["gamma"] = serde_json::json!([1.0, 2.0, 3.0]);
    let bad_gamma = json.to_string();
    let mut json: serde_json::Value = serde_json::from_str(&spec.to_json()).unwrap();
    json["live"]["watchdog_ms"] = serde_json::json!(u64::MAX);
    let bad_watchdog = json.to_string();
    for child in ["plant", "controller"] {
        for (spec, field) in
            [(bad_gamma.as_str(), "--gamma"), (bad_watchdog.as_str(), "--watchdog-ms"), ("{", "--spec")]
        {
            let out = command(child).args(["--spec", spec]).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{child} {field}: {err}");
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
            assert!(err.contains(field), "{child}: {err}");
        }
        assert!(shm_files("t-spec").is_empty());
    }
}

/// The disturbance injector is a loop participant of its own: while the supervisor's
/// main thread (trace, ledger, recorder, status) stalls for 1.5 s, the injector keeps
/// answering, so the plant does not hold a stale `d` for those 1500 ticks. (Before it
/// had its own thread, every tick of the stall was a disturbance miss.)
#[test]
fn the_injector_keeps_answering_while_the_supervisor_stalls() {
    let _g = serial();
    let dir = scratch("the_injector_keeps_answering_while_the_supervisor_stalls");
    let mut sup = command("supervisor")
        .env("CMM_TEST_STALL_SUPERVISOR", "500:1500")
        .args(["--run-id", "t-stall", "--duration", "3", "--disturbance", "10"])
        .args(["--trace", dir.join("run.csv").to_str().unwrap(), "--summary", dir.join("run.json").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = sup.wait().unwrap();
    let err = stderr_of(&mut sup);
    assert!(status.success(), "{err}");
    let s = json(&dir.join("run.json"));
    let dist_misses = s["misses"]["disturbance"].as_u64().unwrap();
    assert!(dist_misses < 150, "{dist_misses} disturbance misses: the stall reached the injector");
    assert_eq!(s["disturbances_sent"].as_u64(), Some(3000), "every state was answered");
    let (_, rows) = common::trace::read(&dir.join("run.csv")).unwrap();
    assert_eq!(rows.len(), 3000, "the trace is complete after the stall");
    assert!(shm_files("t-stall").is_empty());
}

/// The trace's lines by tick (the header dropped), and the ticks whose line is a lost
/// tick's marker (every field after tick and time NaN).
fn trace_lines(path: &Path) -> (Vec<(u64, String)>, Vec<u64>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows = Vec::new();
    let mut lost = Vec::new();
    for line in text.lines().skip(1) {
        let tick: u64 = line.split(',').next().unwrap().parse().unwrap();
        if line.split(',').skip(2).all(|f| f == "NaN") {
            lost.push(tick);
        } else {
            rows.push((tick, line.to_owned()));
        }
    }
    (rows, lost)
}

/// What a stalled run left: its exit code, its summary, the trace's rows (tick, line)
/// and lost ticks, and `sim`'s lines of the same experiment by tick.
struct Stalled {
    code: i32,
    summary: common::summary::Summary,
    rows: Vec<(u64, String)>,
    lost: Vec<u64>,
    sim: std::collections::HashMap<u64, String>,
}

/// Stops the supervisor (SIGSTOP) for `stop_ms`, `after_ms` after its 10 kHz run (D = 0)
/// has written its first rows, then lets it go on.
fn stalled_supervisor(run_id: &str, (after_ms, stop_ms): (u64, u64), duration: &str, live: &[&str]) -> Stalled {
    let dir = scratch(run_id);
    let flags = ["--rate", "10000", "--duration", duration, "--disturbance", "0"];
    let mut sup = start(run_id, &dir, &[&flags[..], live].concat());
    wait_for_children(sup.id(), 2, || longer_than(dir.join("run.csv"), 1_000));
    std::thread::sleep(Duration::from_millis(after_ms));
    kill(sup.id(), libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(stop_ms));
    kill(sup.id(), libc::SIGCONT);
    let code = sup.wait().unwrap().code().expect("exited");
    let summary = support::summary(&dir.join("run.json"));
    let (rows, lost) = trace_lines(&dir.join("run.csv"));
    let sim_trace = dir.join("sim.csv");
    let o = supervisor(&[&["sim"][..], &flags, &["--trace", sim_trace.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (sim, _) = trace_lines(&sim_trace);
    Stalled { code, summary, rows, lost, sim: sim.into_iter().collect() }
}

/// A supervisor stopped for 1 s at 10 kHz (10 000 ticks, within the 3 s the bus holds
/// for it) loses nothing: every tick has its row, in order, and a run without a miss is
/// `sim` line for line (each row is what the plant measured and applied).
#[test]
fn a_supervisor_stopped_for_a_second_loses_no_row() {
    let _g = serial();
    let Stalled { code, summary: s, rows, lost, sim } = stalled_supervisor("t-stall-1s", (1500, 1000), "4", &[]);
    assert_eq!(code, 0, "{:?} {:?}", s.fault, s.lost);
    assert_eq!((s.lost.ticks, lost.len()), (0, 0), "{:?}", s.lost);
    assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), (0..40_000).collect::<Vec<_>>(), "every tick, once");
    if s.misses.control == 0 {
        for (k, line) in &rows {
            assert_eq!(Some(line), sim.get(k), "tick {k}");
        }
    }
}

/// The same over Zenoh. Zenoh cannot keep a realtime 10 kHz here (sustained 7.4 kHz on
/// this 2-vCPU VM), so the plant and the controller run lockstep, about 1e4 ticks/s: a
/// 1 s stop of the supervisor is some 1e4 states queued in its Zenoh inlet (which holds
/// 3e4 at this rate), and not one row may be lost or differ from `sim`. (Lockstep
/// publishes with congestion control Block, so a stop near the 2 s `--watchdog-ms`
/// stalls the loop itself and the run ends with a named fault, 5 or 6, not a loss.)
#[test]
fn a_supervisor_stopped_for_a_second_loses_no_row_over_zenoh() {
    let _g = serial();
    let live = ["--transport", "zenoh", "--clock", "lockstep"];
    let Stalled { code, summary: s, rows, lost, sim } = stalled_supervisor("t-stall-zenoh", (1500, 1000), "8", &live);
    assert_eq!(code, 0, "{:?} {:?}", s.fault, s.lost);
    assert_eq!((s.lost.ticks, lost.len()), (0, 0), "{:?}", s.lost);
    assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), (0..80_000).collect::<Vec<_>>(), "every tick, once");
    for (k, line) in &rows {
        assert_eq!(Some(line), sim.get(k), "tick {k}");
    }
}

/// Stopped for 5 s, in lockstep (the plant and the controller go on as fast as they can:
/// some 3e4 ticks/s here, more than twice the 65 536 the bus holds in lockstep in 5 s,
/// and the 2e5 ticks take longer than the stop): the lost ticks are counted exactly (each tick is a
/// row or a lost tick's marker, never both, never neither; the summary's ranges are the
/// markers), no row pairs one tick with another's samples (lockstep is `sim`'s physics,
/// so every row must be `sim`'s line), and the run ends with its own exit code.
#[test]
fn a_supervisor_stopped_beyond_what_the_bus_holds_counts_every_lost_tick() {
    let _g = serial();
    let Stalled { code, summary: s, rows, lost, sim } =
        stalled_supervisor("t-stall-5s", (200, 5000), "20", &["--clock", "lockstep"]);
    assert_eq!(code, common::exit::Exit::SamplesLost.code() as i32, "{:?}", s.fault);
    assert!(s.lost.ticks > 0, "{:?}", s.lost);
    assert_eq!(s.lost.ticks, lost.len() as u64, "the summary counts the trace's markers");
    let from_ranges: Vec<u64> = s.lost.ranges.iter().flat_map(|r| r.start..r.end).collect();
    assert_eq!(from_ranges, lost, "the summary's ranges are the marked ticks");
    let mut all: Vec<u64> = rows.iter().map(|r| r.0).chain(lost.iter().copied()).collect();
    all.sort_unstable();
    assert_eq!(all, (0..200_000).collect::<Vec<_>>(), "each tick a row or a marker, once");
    assert_eq!(s.tracking.ticks, rows.len() as u64, "the metrics cover the rows alone");
    let message = &s.fault.as_ref().unwrap().message;
    assert!(message.contains(&format!("lost {} ticks", s.lost.ticks)));
    assert!(message.len() < 1000, "one readable line, not every range: {} bytes", message.len());
    assert_eq!((s.misses.control, s.lost.rows_without_their_control), (0, 0), "lockstep misses nothing");
    for (k, line) in &rows {
        assert_eq!(Some(line), sim.get(k), "tick {k}: a row from other ticks' samples");
    }
}
