//! The live loop end to end: real plant, controller and supervisor processes over
//! iceoryx2. Every test takes the machine-wide lock (`serial`), so two loops never share
//! the 2 cores.

mod support;

use std::path::Path;
use std::process::Stdio;

use support::{
    alive, children_of, command, json, longer_than, scratch, serial, shm_files, sim_trace, supervisor,
    wait_for_children,
};

fn live(dir: &Path, name: &str, run_id: &str, args: &[&str]) -> (std::process::Output, Vec<u8>, serde_json::Value) {
    let csv = dir.join(format!("{name}.live.csv"));
    let sum = dir.join(format!("{name}.json"));
    let mut full = vec!["--run-id", run_id, "--trace", csv.to_str().unwrap(), "--summary", sum.to_str().unwrap()];
    full.extend_from_slice(args);
    let out = supervisor(&full);
    let trace = std::fs::read(&csv).unwrap_or_default();
    let summary = if sum.exists() { json(&sum) } else { serde_json::Value::Null };
    (out, trace, summary)
}

/// Lockstep runs of the three processes reproduce `supervisor sim` byte for byte, for
/// each law and baseline, with and without a disturbance.
#[test]
fn lockstep_is_byte_identical_to_sim() {
    let _g = serial();
    let dir = scratch("lockstep_is_byte_identical_to_sim");
    for law in ["multi-input", "robust", "single-input", "pd", "computed-torque"] {
        for d in ["0", "10"] {
            let exp = ["--controller", law, "--disturbance", d, "--profile", "worst-case", "--duration", "1.5"];
            let name = format!("{law}-{d}");
            let (out, live_trace, summary) =
                live(&dir, &name, &format!("t-lockstep-{law}-{d}"), &[&exp[..], &["--clock", "lockstep"]].concat());
            assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
            assert_eq!(summary["tracking"]["ticks"], 1500);
            // The supervisor's readers subscribe after the loop's own: iceoryx2 hands
            // each sample to the controller (states) and the plant (controls) first.
            let states: &[&str] =
                if d == "0" { &["controller", "supervisor"] } else { &["controller", "injector", "supervisor"] };
            assert_eq!(summary["delivery_order"]["state"], serde_json::json!(states), "{name}");
            assert_eq!(summary["delivery_order"]["control"], serde_json::json!(["plant", "supervisor"]), "{name}");
            let reference = sim_trace(&dir, &name, &exp);
            assert!(live_trace == reference, "{name}: the lockstep trace differs from sim");
        }
    }
    // Every profile's d(q, q', t) reaches the plant through the injector unchanged.
    for profile in ["smooth", "belt", "random", "axis", "friction", "aligned"] {
        let exp = ["--disturbance", "10", "--profile", profile, "--duration", "1"];
        let (out, live_trace, _) =
            live(&dir, profile, &format!("t-lockstep-{profile}"), &[&exp[..], &["--clock", "lockstep"]].concat());
        assert!(out.status.success(), "{profile}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(live_trace == sim_trace(&dir, profile, &exp), "{profile}: the lockstep trace differs from sim");
    }
    // A modelled sensor (quantisation, noise on q and q'') reads the same in both.
    let exp = [
        "--controller",
        "single-input",
        "--encoder-resolution",
        "1e-5",
        "--noise-q",
        "1e-4",
        "--noise-ddq",
        "0.1",
        "--duration",
        "1",
    ];
    let (out, live_trace, _) =
        live(&dir, "sensor", "t-lockstep-sensor", &[&exp[..], &["--clock", "lockstep"]].concat());
    assert!(out.status.success(), "sensor: {}", String::from_utf8_lossy(&out.stderr));
    assert!(live_trace == sim_trace(&dir, "sensor", &exp), "sensor: the lockstep trace differs from sim");
    // Position-only measurement: the controller's observer (second order for IV.B,
    // third for IV.C) reconstructs what `sim`'s does, bit for bit.
    for law in ["robust", "single-input"] {
        let exp = ["--controller", law, "--measurement", "position", "--encoder-resolution", "1e-6", "--duration", "1"];
        let name = format!("position-{law}");
        let (out, live_trace, _) =
            live(&dir, &name, &format!("t-lockstep-{name}"), &[&exp[..], &["--clock", "lockstep"]].concat());
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(live_trace == sim_trace(&dir, &name, &exp), "{name}: the lockstep trace differs from sim");
    }
    // The wait strategy changes how samples are waited for, never what is computed.
    let exp = ["--disturbance", "10", "--duration", "1"];
    let (out, live_trace, _) =
        live(&dir, "spin", "t-lockstep-spin", &[&exp[..], &["--clock", "lockstep", "--wait", "spin"]].concat());
    assert!(out.status.success(), "spin: {}", String::from_utf8_lossy(&out.stderr));
    assert!(live_trace == sim_trace(&dir, "spin", &exp), "spin: the lockstep trace differs from sim");
    // `--pin` places the three participants (affinity, no privileges needed) and
    // changes nothing else: each reports affinity alone, and the trace is sim's.
    let exp = ["--disturbance", "10", "--profile", "worst-case", "--duration", "1"];
    let (out, live_trace, summary) =
        live(&dir, "pin", "t-lockstep-pin", &[&exp[..], &["--clock", "lockstep", "--pin"]].concat());
    assert!(out.status.success(), "pin: {}", String::from_utf8_lossy(&out.stderr));
    assert!(live_trace == sim_trace(&dir, "pin", &exp), "pin: the lockstep trace differs from sim");
    for who in ["plant", "controller", "injector"] {
        assert_eq!(summary["rt_granted"][who], "affinity", "{who}: {}", summary["rt_granted"]);
    }
}

/// A realtime run at 1 kHz: exactly duration × rate ticks on the k·T grid, histogram
/// counts that match, and a trace equal to sim up to the first deadline miss (all of it
/// if there was none). No timing is asserted: the machine may be loaded.
#[test]
fn realtime_run_keeps_the_grid_and_matches_sim_until_a_miss() {
    let _g = serial();
    let dir = scratch("realtime_run_keeps_the_grid_and_matches_sim_until_a_miss");
    let exp = ["--disturbance", "10", "--duration", "2", "--rate", "1000"];
    let hgrm = dir.join("hgrm");
    let (out, live_trace, summary) =
        live(&dir, "rt", "t-realtime", &[&exp[..], &["--histograms", hgrm.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Realtime, event-driven, iceoryx2: the three share one CPU by default (`--no-pin`
    // leaves them to the kernel), with nothing else of --rt.
    for who in ["plant", "controller", "injector"] {
        assert_eq!(summary["rt_granted"][who], "affinity", "{who}: {}", summary["rt_granted"]);
    }
    let (_, rows) = common::trace::read(&dir.join("rt.live.csv")).unwrap();
    assert_eq!(rows.len(), 2000);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k as f64);
        assert_eq!(r[1].to_bits(), (k as f64 * (1.0 / 1000.0)).to_bits(), "t_k is not k·T at tick {k}");
        let d = (r[17] * r[17] + r[18] * r[18] + r[19] * r[19]).sqrt();
        assert!(d <= 10.0, "‖d‖ = {d} > D at tick {k}");
    }
    let hist = |name: &str| {
        summary["histograms"].as_array().unwrap().iter().find(|h| h["name"] == name).unwrap()["count"].as_u64().unwrap()
    };
    let misses = summary["misses"]["control"].as_u64().unwrap();
    assert_eq!(hist("wake_lateness"), 2000);
    assert_eq!(hist("sense_to_actuate") + misses, 2000);
    assert_eq!(hist("controller_compute"), 2000, "the controller answers every state, late or not");
    assert_eq!(hist("state_one_way"), 2000, "every State the controller answered");
    // --histograms: one percentile-distribution file per histogram, with the same count.
    for h in summary["histograms"].as_array().unwrap() {
        let name = h["name"].as_str().unwrap();
        let text = std::fs::read_to_string(hgrm.join(format!("{name}.hgrm"))).unwrap();
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"));
        let total = format!("Total count    = {:>12}]", h["count"].as_u64().unwrap());
        assert!(text.contains(&total), "{name}: {total} not in\n{text}");
    }
    same_as_sim_until_the_first_miss(&live_trace, &sim_trace(&dir, "rt", &exp), &summary);
}

/// A realtime trace equals `sim`'s up to its first miss (all of it without one).
fn same_as_sim_until_the_first_miss(live_trace: &[u8], reference: &[u8], summary: &serde_json::Value) {
    match summary["misses"]["first_miss_tick"].as_u64() {
        None => assert!(live_trace == reference, "no miss, yet the trace differs from sim"),
        Some(m) => {
            let live_lines: Vec<&[u8]> = live_trace.split(|&b| b == b'\n').collect();
            let sim_lines: Vec<&[u8]> = reference.split(|&b| b == b'\n').collect();
            let first_diff = live_lines.iter().zip(&sim_lines).position(|(a, b)| a != b);
            if let Some(line) = first_diff {
                // Line 0 is the header, line k + 1 is tick k.
                assert!(line as u64 > m, "trace differs at tick {} before the first miss at {m}", line - 1);
            }
        }
    }
}

/// Position-only measurement in a realtime loop (the controller's observer, IV.B and
/// IV.C): `sim`'s trace until the first miss, and the whole run, misses included, as
/// `supervisor replay` recomputes it from what the plant applied.
#[test]
fn a_realtime_position_only_run_is_sim_until_a_miss_and_replays_identical() {
    let _g = serial();
    let dir = scratch("a_realtime_position_only_run");
    for law in ["robust", "single-input"] {
        let exp = ["--controller", law, "--measurement", "position", "--disturbance", "10", "--duration", "1"];
        let name = format!("position-{law}");
        let (out, live_trace, summary) = live(&dir, &name, &format!("t-rt-{name}"), &exp);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        same_as_sim_until_the_first_miss(&live_trace, &sim_trace(&dir, &name, &exp), &summary);
        let (csv, sum) = (dir.join(format!("{name}.live.csv")), dir.join(format!("{name}.json")));
        let out = supervisor(&["replay", "--trace", csv.to_str().unwrap(), "--summary", sum.to_str().unwrap()]);
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success() && said.starts_with("identical: 1000 ticks"), "{name}: {said}");
    }
}

/// `--keep-awake` with `--pin`: the plant reports its CPU kept awake, the others their
/// placement, and the physics is untouched (sim's trace until the first miss).
#[test]
fn a_kept_awake_pinned_run_is_the_same_run() {
    let _g = serial();
    let dir = scratch("a_kept_awake_pinned_run_is_the_same_run");
    let exp = ["--disturbance", "10", "--profile", "worst-case", "--duration", "1"];
    let (out, live_trace, summary) = live(&dir, "awake", "t-awake", &[&exp[..], &["--pin", "--keep-awake"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(summary["rt_granted"]["plant"], "affinity, kept awake", "{}", summary["rt_granted"]);
    assert_eq!(summary["rt_granted"]["controller"], "affinity");
    assert_eq!(summary["tracking"]["ticks"], 1000);
    same_as_sim_until_the_first_miss(&live_trace, &sim_trace(&dir, "awake", &exp), &summary);
}

/// Two live runs at once with different run ids: neither sees the other (both still
/// reproduce sim exactly).
#[test]
fn concurrent_runs_with_different_ids_do_not_interfere() {
    let _g = serial();
    let dir = scratch("concurrent_runs_with_different_ids_do_not_interfere");
    let spawn = |id: &str, law: &str| {
        let csv = dir.join(format!("{id}.csv"));
        let child = command("supervisor")
            .args(["--run-id", id, "--clock", "lockstep", "--controller", law, "--disturbance", "5", "--duration", "1"])
            .args(["--trace", csv.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (child, csv)
    };
    let (a, csv_a) = spawn("t-concurrent-a", "robust");
    let (b, csv_b) = spawn("t-concurrent-b", "single-input");
    for (c, csv, law) in [(a, csv_a, "robust"), (b, csv_b, "single-input")] {
        let out = c.wait_with_output().unwrap();
        assert!(out.status.success(), "{law}: {}", String::from_utf8_lossy(&out.stderr));
        let reference = sim_trace(&dir, law, &["--controller", law, "--disturbance", "5", "--duration", "1"]);
        assert!(std::fs::read(&csv).unwrap() == reference, "{law}: trace disturbed by the other run");
    }
}

/// Realtime runs side by side, each placed on one CPU by default, take different CPUs
/// (the supervisor claims its loop's CPU): each run's plant and controller are bound
/// to the CPU its summary names, the supervisor's main thread is kept off it, and the
/// two runs' CPUs differ while there are two to take.
#[test]
fn realtime_runs_side_by_side_take_different_cpus() {
    let _g = serial();
    let dir = scratch("realtime_runs_side_by_side_take_different_cpus");
    let cpus = common::os::rt::allowed_cpus();
    let spawn = |id: &str| {
        let sum = dir.join(format!("{id}.json"));
        let child = command("supervisor")
            .args(["--run-id", id, "--disturbance", "10", "--duration", "5", "--summary", sum.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (child, sum)
    };
    let (a, sum_a) = spawn("t-side-a");
    let kids_a = wait_for_children(a.id(), 2, || true);
    let (b, sum_b) = spawn("t-side-b");
    let kids_b = wait_for_children(b.id(), 2, || true);
    std::thread::sleep(std::time::Duration::from_millis(500));
    // The CPUs a process's main thread may use (its Cpus_allowed_list: "0", "0,2-3").
    let allowed = |pid: u32| -> Vec<u64> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let list = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap_or("").trim().to_string();
        list.split(',')
            .filter(|r| !r.is_empty())
            .flat_map(|r| {
                let (lo, hi) = r.split_once('-').unwrap_or((r, r));
                lo.parse::<u64>().unwrap()..=hi.parse::<u64>().unwrap()
            })
            .collect()
    };
    let placed = |sup: u32, kids: &[u32]| (allowed(sup), kids.iter().map(|&k| allowed(k)).collect::<Vec<_>>());
    let (placed_a, placed_b) = (placed(a.id(), &kids_a), placed(b.id(), &kids_b));
    let mut claimed = Vec::new();
    for (c, sum, (supervisor, kids)) in [(a, sum_a, placed_a), (b, sum_b, placed_b)] {
        let out = c.wait_with_output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let cpu = json(&sum)["live"]["loop_cpu"].as_u64().expect("a placed run names its CPU");
        assert_eq!(kids, vec![vec![cpu]; 2], "plant and controller bound to the claimed CPU");
        if cpus.len() >= 2 {
            assert!(
                !supervisor.is_empty() && !supervisor.contains(&cpu),
                "supervisor on {supervisor:?}, loop on {cpu}"
            );
        }
        claimed.push(cpu);
    }
    if cpus.len() >= 2 {
        assert_ne!(claimed[0], claimed[1], "two runs side by side on one CPU");
    }
    assert_eq!(
        claimed[0],
        *common::os::cpu_claim::candidates(&cpus).first().unwrap() as u64,
        "the first takes the highest"
    );
}

/// Ctrl-C (SIGINT to the supervisor) in the middle of a run: exit 0, complete outputs,
/// no child left, nothing of the run left in /dev/shm.
#[test]
fn ctrl_c_stops_everything_cleanly() {
    let _g = serial();
    let dir = scratch("ctrl_c_stops_everything_cleanly");
    let csv = dir.join("run.csv");
    let sum = dir.join("run.json");
    let run_id = "t-ctrl-c";
    let child = command("supervisor")
        .args(["--run-id", run_id, "--disturbance", "10", "--duration", "60"])
        .args(["--trace", csv.to_str().unwrap(), "--summary", sum.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Wait until the loop runs (children up, rows flowing).
    let kids = wait_for_children(pid, 2, || longer_than(&csv, 10_000));
    assert_eq!(kids.len(), 2, "plant and controller should be running");
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: a signal to the supervisor this test spawned.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "exit {:?}: {}", out.status, String::from_utf8_lossy(&out.stderr));
    let s = json(&sum);
    assert_eq!(s["stopped_by_signal"], true);
    let ticks = s["tracking"]["ticks"].as_u64().unwrap();
    assert!(ticks > 0 && ticks < 60_000);
    let (_, rows) = common::trace::read(&csv).unwrap();
    assert_eq!(rows.len() as u64, ticks, "every tick closed is in the trace");
    assert!(String::from_utf8_lossy(&out.stdout).contains("sense_to_actuate"), "summary table printed");
    for k in kids {
        assert!(!alive(k), "child {k} outlived the supervisor");
    }
    assert!(shm_files(run_id).is_empty(), "left in /dev/shm: {:?}", shm_files(run_id));
}

/// Live-only options are validated before anything starts, too.
#[test]
fn bad_live_options_start_nothing() {
    let _g = serial();
    for (args, field) in [
        (vec!["--budget", "1.5"], "--budget"),
        (vec!["--miss-limit", "0"], "--miss-limit"),
        (vec!["--run-id", "a/b"], "--run-id"),
        (vec!["--clock", "wallclock"], "--clock"),
        // Would wrap when turned into ns (and fire the watchdog at tick 0).
        (vec!["--clock", "lockstep", "--watchdog-ms", "18446744073709551615"], "--watchdog-ms"),
        (vec!["--hang-timeout-ms", "86400001"], "--hang-timeout-ms"),
        (vec!["--progress", "0"], "--progress"),
        (vec!["--delay-ticks", "3"], "--delay-ticks"),
        (vec!["--miss-rate", "0.1"], "--miss-rate"),
        (vec!["--progress", "NaN"], "--progress"),
        (vec!["--progress", "86401"], "--progress"),
        (vec!["--keep-awake", "--no-pin"], "--keep-awake"),
        (vec!["--keep-awake", "--clock", "lockstep"], "--keep-awake"),
        (vec!["--no-pin", "--pin"], "--no-pin"),
        (vec!["--no-pin", "--rt"], "--no-pin"),
    ] {
        let dir = scratch("bad_live_options_start_nothing");
        let trace = dir.join("never.csv");
        let mut child = command("supervisor")
            .args(&args)
            .args(["--trace", trace.to_str().unwrap()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id();
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(2), "{args:?}");
        assert!(children_of(pid).is_empty());
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(field), "{err}");
        assert!(!trace.exists(), "{args:?}: an output was written");
        assert!(shm_files(&format!("cmm{pid}")).is_empty(), "{args:?}: the bus was touched");
    }
}

/// SIGKILL of the controller mid-run: the plant holds, then enters its safe state within
/// `miss_limit + 1` ticks of the last control it got; the supervisor names the dead
/// controller, exits with code 4, and nothing of the run is left behind.
#[test]
fn killed_controller_puts_the_plant_in_its_safe_state() {
    let _g = serial();
    let dir = scratch("killed_controller_puts_the_plant_in_its_safe_state");
    let sum = dir.join("run.json");
    let run_id = "t-kill-controller";
    let child = command("supervisor")
        .args(["--run-id", run_id, "--duration", "60", "--disturbance", "10", "--miss-limit", "10"])
        .args(["--summary", sum.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let kids = wait_for_children(pid, 2, || true);
    assert_eq!(kids.len(), 2);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let controller = kids
        .iter()
        .copied()
        .find(|k| std::fs::read_to_string(format!("/proc/{k}/comm")).map(|c| c.trim() == "controller").unwrap_or(false))
        .expect("controller process");
    // SAFETY: a signal to a child of the supervisor this test spawned.
    unsafe { libc::kill(controller as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(err.contains("controller") && err.contains("signal 9"), "{err}");
    let s = json(&sum);
    let safe = s["misses"]["first_safe_state_tick"].as_u64().expect("the plant reached its safe state");
    let last_control = s["misses"]["last_control_before_safe_state"].as_u64().expect("a control was applied before");
    // Controls up to tick c were applied; ticks c+1 .. c+N missed; State_{c+N+1} is the
    // first published in the safe state.
    assert!(safe <= last_control + 10 + 1, "safe state at tick {safe}, last control at {last_control}");
    for k in kids {
        assert!(!alive(k), "child {k} left running");
    }
    assert!(shm_files(run_id).is_empty(), "left in /dev/shm: {:?}", shm_files(run_id));
}

/// A rate this machine cannot keep (1 MHz: the 1 µs period is below the loop's floor, a
/// one-CPU futex ping-pong of about 3 µs, so no placement keeps it) is an outcome: the plant falls behind by more than
/// `--max-lag-ms` and the run stops with its own exit code, naming the rate asked and
/// the rate sustained; nothing is left behind.
#[test]
fn a_rate_that_cannot_be_kept_stops_the_run() {
    let _g = serial();
    let dir = scratch("a_rate_that_cannot_be_kept_stops_the_run");
    let out = supervisor(&[
        "--run-id",
        "t-rate",
        "--rate",
        "1000000",
        "--duration",
        "20",
        "--max-lag-ms",
        "50",
        "--summary",
        dir.join("run.json").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(i32::from(common::exit::Exit::RateNotKept.code())), "{err}");
    assert!(err.contains("asked 1000000 Hz") && err.contains("sustained"), "{err}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let sustained = s["behind_schedule"]["sustained_hz"].as_f64().unwrap();
    assert!(sustained > 0.0 && sustained < 1_000_000.0, "{sustained}");
    // The summary has the lateness of the ticks that were closed (the one past the
    // bound never was): late, but within the bound (to the histogram's 3 digits).
    let max_ms = s["behind_schedule"]["max_ms"].as_f64().unwrap();
    assert!(max_ms > 1.0 && max_ms <= 50.0 * 1.001, "{max_ms}");
    assert!(err.contains("ms behind schedule"), "{err}");
    assert!(shm_files("t-rate").is_empty());
}

/// A diverging run (10 Hz: the paper's law is unstable below ~250 Hz) is an outcome: sim
/// and a lockstep live run both stop at the same first tick beyond the bound with their
/// own exit code and one line saying what diverged, and write the same, complete trace
/// up to it.
#[test]
fn a_diverging_run_stops_the_same_way_in_sim_and_live() {
    let _g = serial();
    let dir = scratch("a_diverging_run_stops_the_same_way_in_sim_and_live");
    let (sim_csv, live_csv, summary) = (dir.join("sim.csv"), dir.join("live.csv"), dir.join("sim.json"));
    let diverged = i32::from(common::exit::Exit::Diverged.code());
    let sim = supervisor(&[
        "sim",
        "--rate",
        "10",
        "--trace",
        sim_csv.to_str().unwrap(),
        "--summary",
        summary.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&sim.stderr);
    assert_eq!(sim.status.code(), Some(diverged), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("diverged at tick") && err.contains("bound"), "{err}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let k = s["diverged"]["tick"].as_u64().unwrap();
    let (_, rows) = common::trace::read(&sim_csv).unwrap();
    assert_eq!(rows.len() as u64, k, "the trace ends with the tick before the divergence");
    let live = supervisor(&[
        "--run-id",
        "t-diverge",
        "--rate",
        "10",
        "--clock",
        "lockstep",
        "--trace",
        live_csv.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&live.stderr);
    assert_eq!(live.status.code(), Some(diverged), "{err}");
    assert!(err.contains(&format!("plant: diverged at tick {k},")), "{err}");
    assert!(std::fs::read(&live_csv).unwrap() == std::fs::read(&sim_csv).unwrap(), "live and sim traces differ");
    assert!(shm_files("t-diverge").is_empty());
}
