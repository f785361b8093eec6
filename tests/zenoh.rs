//! The loop over Zenoh (`--transport zenoh`) end to end: real processes, real TCP, on
//! loopback and across two network namespaces joined by a veth pair (root is needed
//! for those; every namespace and link a test makes is removed by a guard). Every test
//! takes the machine-wide lock (`serial`).

mod support;

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

use support::hosts::Hosts;
use support::{command, free_port, json, scratch, serial, sim_trace, supervisor};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Lockstep over Zenoh reproduces `sim` byte for byte: every law, a profile of the
/// state (answered on the state) and one of time alone (answered a tick ahead), and the
/// position-only measurement (the controller's observer, IV.B and IV.C).
#[test]
fn lockstep_over_zenoh_is_byte_identical_to_sim() {
    let _g = serial();
    let dir = scratch("lockstep_over_zenoh_is_byte_identical_to_sim");
    let position: &[&str] = &["--measurement", "position", "--encoder-resolution", "1e-6"];
    let cases: [(&str, &str, &[&str]); 7] = [
        ("multi-input", "worst-case", &[]),
        ("robust", "worst-case", &[]),
        ("single-input", "worst-case", &[]),
        ("multi-input", "smooth", &[]),
        ("robust", "friction", &[]),
        ("robust", "smooth", position),
        ("single-input", "worst-case", position),
    ];
    for (law, profile, more) in cases {
        let base = ["--controller", law, "--disturbance", "10", "--profile", profile, "--duration", "1"];
        let exp = [&base[..], more].concat();
        let name = format!("{law}-{profile}{}", if more.is_empty() { "" } else { "-pos" });
        let (csv, sum) = (dir.join(format!("{name}.csv")), dir.join(format!("{name}.json")));
        let live = [
            "--transport",
            "zenoh",
            "--clock",
            "lockstep",
            "--run-id",
            &format!("tz-{}", name.replace("single-input", "si")),
            "--trace",
            csv.to_str().unwrap(),
            "--summary",
            sum.to_str().unwrap(),
        ];
        let out = supervisor(&[&exp[..], &live].concat());
        assert!(out.status.success(), "{name}: {}", stderr(&out));
        let summary = json(&sum);
        assert_eq!(summary["live"]["transport"], "zenoh");
        assert!(summary["delivery_order"].is_null(), "Zenoh has no delivery order: {}", summary["delivery_order"]);
        assert_eq!(summary["tracking"]["ticks"], 1000);
        assert!(
            std::fs::read(&csv).unwrap() == sim_trace(&dir, &name, &exp),
            "{name}: the Zenoh trace differs from sim"
        );
    }
}

/// A realtime run over loopback: every tick on the grid, misses counted (none asserted:
/// the machine is shared), the samples' timing measured.
#[test]
fn a_realtime_zenoh_run_completes_with_its_misses_counted() {
    let _g = serial();
    let dir = scratch("a_realtime_zenoh_run_completes_with_its_misses_counted");
    let sum = dir.join("rt.json");
    let out = supervisor(&[
        "--transport",
        "zenoh",
        "--disturbance",
        "10",
        "--duration",
        "2",
        "--run-id",
        "tz-rt",
        "--summary",
        sum.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = json(&sum);
    assert_eq!(s["tracking"]["ticks"], 2000);
    let misses = s["misses"]["control"].as_u64().expect("control misses counted");
    assert!(misses <= 2000);
    let hists = s["histograms"].as_array().unwrap();
    let sa = hists.iter().find(|h| h["name"] == "sense_to_actuate").unwrap();
    assert_eq!(sa["count"].as_u64().unwrap() + misses, 2000, "every tick is either measured or a miss: {sa}");
}

/// Misuse of the network flags: one line, exit 2, nothing started.
#[test]
fn network_flags_are_checked() {
    let cases: [&[&str]; 6] = [
        &["--transport", "zenoh", "--listen", "tcp/0.0.0.0:7447"],
        &["--listen", "tcp/127.0.0.1:7447"],
        &["--remote-controller"],
        &["--transport", "zenoh", "--listen", "localhost:7447"],
        &["--transport", "zenoh", "--listen", "tcp/localhost:7447"],
        &["--transport", "zenoh", "--remote-controller", "--restart", "controller"],
    ];
    for args in cases {
        let out = supervisor(&[args, &["--duration", "0.1"]].concat());
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        let err = stderr(&out);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: started something");
    }
    for args in [
        &["--connect", "nowhere", "--run-id", "x"][..],
        &["--transport", "iceoryx2", "--connect", "tcp/127.0.0.1:1", "--run-id", "x"],
        &["--connect", "tcp/127.0.0.1:1"],
    ] {
        let out = command("controller").args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "controller {args:?}: {}", stderr(&out));
        assert_eq!(stderr(&out).trim().lines().count(), 1, "controller {args:?}: {}", stderr(&out));
    }
}

/// A supervisor that starts no controller, and one started by hand 1.5 s later that
/// joins it: the run equals `sim` (and in realtime is not taken for a hung one). One that
/// is killed mid-run is named as gone, after the plant's safe state, exit 4. Then a peer of another build asks to join: the supervisor refuses
/// it, names both builds, and exits 2.
#[test]
fn a_remote_controller_joins_late_leaves_and_another_build_is_refused() {
    let _g = serial();
    let dir = scratch("a_remote_controller_joins_late_leaves_and_another_build_is_refused");
    // A supervisor waiting for a remote controller on a free loopback port, and that
    // port's locator.
    let remote_supervisor = |run_id: &str, args: &[&str]| {
        let locator = format!("tcp/127.0.0.1:{}", free_port("127.0.0.1"));
        let sup = command("supervisor")
            .args(["--transport", "zenoh", "--remote-controller", "--listen", &locator, "--run-id", run_id])
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (sup, locator)
    };
    let controller = |locator: &str, run_id: &str| {
        let mut c = command("controller");
        c.args(["--transport", "zenoh", "--connect", locator, "--run-id", run_id]);
        c
    };
    let exp = ["--disturbance", "10", "--duration", "1"];
    let csv = dir.join("remote.csv");
    let (sup, locator) = remote_supervisor(
        "tz-remote",
        &[&exp[..], &["--clock", "lockstep", "--trace", csv.to_str().unwrap()]].concat(),
    );
    // Started by hand, later than the hang timeout: the controller's silence counts
    // from the first state, not from the supervisor's start.
    std::thread::sleep(Duration::from_millis(1500));
    let ctl = controller(&locator, "tz-remote").output().unwrap();
    let sup_out = sup.wait_with_output().unwrap();
    assert!(ctl.status.success(), "controller: {}\nsupervisor: {}", stderr(&ctl), stderr(&sup_out));
    assert!(sup_out.status.success(), "supervisor: {}", stderr(&sup_out));
    assert!(stderr(&sup_out).contains(&format!("--connect {locator} --run-id tz-remote")), "{}", stderr(&sup_out));
    assert!(std::fs::read(&csv).unwrap() == sim_trace(&dir, "remote", &exp), "the remote run differs from sim");

    // The same late start in realtime, where the plant runs on without an answer.
    let (sup, locator) = remote_supervisor("tz-late", &exp);
    std::thread::sleep(Duration::from_millis(1500));
    let ctl = controller(&locator, "tz-late").output().unwrap();
    let sup_out = sup.wait_with_output().unwrap();
    assert!(ctl.status.success(), "controller: {}\nsupervisor: {}", stderr(&ctl), stderr(&sup_out));
    assert!(sup_out.status.success(), "a controller started late is not a hung one: {}", stderr(&sup_out));

    // A controller that goes away mid-run (SIGKILL: its links close): the plant holds,
    // then its safe state; the supervisor names it and ends with the controller's code.
    let sum = dir.join("gone.json");
    let (sup, locator) = remote_supervisor("tz-gone", &["--duration", "30", "--summary", sum.to_str().unwrap()]);
    let mut ctl = controller(&locator, "tz-gone").stderr(Stdio::null()).spawn().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    ctl.kill().unwrap();
    let _ = ctl.wait();
    let out = sup.wait_with_output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(err.contains("controller on the network went away"), "{err}");
    let s = json(&sum);
    assert!(s["misses"]["safe_state_entries"].as_u64() >= Some(1), "the plant went to its safe state: {s}");

    // A peer of another build asks to join (this test speaks the handshake itself).
    let (sup, locator) = remote_supervisor("tz-refuse", &[]);
    let answer = common::os::bus::net::fetch_spec(
        &locator,
        &Default::default(),
        "tz-refuse",
        "0.0.0+another",
        Duration::from_secs(20),
    )
    .unwrap();
    assert_eq!(
        answer,
        common::os::bus::net::Fetched::Refused { supervisor_build: common::version::build().to_owned() }
    );
    let out = sup.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("a controller of build 0.0.0+another asked to join"), "{}", stderr(&out));
}

/// One run across the namespaces (`hosts`): the supervisor listening in the first, the
/// controller connecting from the second; the link cut `link_down_after` into the run;
/// with `delay_ms`, the controller reaches both through a relay in its namespace adding
/// this much each way. Its output, summary and trace.
fn run_across(
    hosts: &Hosts,
    dir: &Path,
    name: &str,
    extra: &[&str],
    link_down_after: Option<Duration>,
    delay_ms: Option<f64>,
) -> (Output, serde_json::Value, PathBuf) {
    let locator = format!("tcp/{}:7447", hosts.addr[0]);
    let mut relay = delay_ms.map(|d| {
        hosts
            .command(1, "supervisor")
            .args(["relay", "--delay-ms", &d.to_string()])
            .args(["--route", &format!("tcp/127.0.0.1:9001={locator}")])
            .args(["--route", &format!("tcp/127.0.0.1:9002=tcp/{}:7448", hosts.addr[0])])
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    });
    let (connect, plant) = match delay_ms {
        Some(_) => ("tcp/127.0.0.1:9001".to_string(), vec!["--plant", "tcp/127.0.0.1:9002"]),
        None => (locator.clone(), vec![]),
    };
    let sum = dir.join(format!("{name}.json"));
    let csv = dir.join(format!("{name}.csv"));
    let run_id = format!("tz-ns-{name}");
    let sup = hosts
        .command(0, "supervisor")
        .args(["--transport", "zenoh", "--remote-controller", "--listen", &locator, "--run-id", &run_id])
        // The namespaces are the test's own: nobody else reaches them.
        .arg("--insecure")
        .args(["--summary", sum.to_str().unwrap(), "--trace", csv.to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let ctl = hosts
        .command(1, "controller")
        .args(["--transport", "zenoh", "--connect", &connect, "--run-id", &run_id])
        .args(&plant)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if let Some(after) = link_down_after {
        std::thread::sleep(after);
        hosts.controller_link(false);
    }
    let out = sup.wait_with_output().unwrap();
    if link_down_after.is_some() {
        hosts.controller_link(true);
    }
    let mut ctl = ctl;
    let _ = ctl.kill();
    let _ = ctl.wait();
    if let Some(r) = relay.as_mut() {
        let _ = r.kill();
        let _ = r.wait();
    }
    let summary = if sum.exists() { json(&sum) } else { serde_json::Value::Null };
    (out, summary, csv)
}

/// Plant and supervisor on one "host", the controller on another, over a veth pair: a
/// lockstep run equals `sim`; a realtime run completes with its misses counted; the
/// controller's link going down puts the plant in its safe state and the supervisor
/// names the fault.
#[test]
fn across_two_network_namespaces() {
    if !support::root_or_skip("across_two_network_namespaces", "network namespaces, veth pairs, nftables") {
        return;
    }
    let _g = serial();
    let dir = scratch("across_two_network_namespaces");
    let hosts = Hosts::new("t");
    let run = |name: &str, extra: &[&str], link_down_after: Option<Duration>, delay_ms: Option<f64>| {
        run_across(&hosts, &dir, name, extra, link_down_after, delay_ms)
    };

    let exp = ["--disturbance", "10", "--duration", "1"];
    let (out, summary, csv) = run("lockstep", &[&exp[..], &["--clock", "lockstep"]].concat(), None, None);
    assert!(out.status.success(), "lockstep: {}", stderr(&out));
    assert_eq!(summary["tracking"]["ticks"], 1000);
    assert!(
        std::fs::read(&csv).unwrap() == sim_trace(&dir, "ns", &exp),
        "the lockstep run across hosts differs from sim"
    );

    let (out, summary, _) = run("realtime", &["--disturbance", "10", "--duration", "2"], None, None);
    assert!(out.status.success(), "realtime: {}", stderr(&out));
    assert_eq!(summary["tracking"]["ticks"], 2000);
    assert!(summary["misses"]["control"].as_u64().is_some());

    let (out, summary, _) = run("link-down", &["--duration", "30"], Some(Duration::from_secs(3)), None);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(5), "a lost link is a hung controller: {err}");
    assert!(err.contains("controller hung"), "{err}");
    assert!(summary["misses"]["safe_state_entries"].as_u64() >= Some(1), "the plant went to its safe state: {summary}");
    assert!(summary["tracking"]["ticks"].as_u64() < Some(30_000), "the run ended early");

    // Added delay, at 500 Hz (budget 0.8 × 2 ms = 1.6 ms; below ~300 Hz the paper's gains
    // diverge, docs/FINDINGS.md): 0.2 ms each way adds 0.4 ms to the round trip and stays
    // inside the budget; 1.5 ms each way puts every control past it.
    let sense_to_actuate_p50_ms = |s: &serde_json::Value| {
        let h = s["histograms"].as_array().unwrap().iter().find(|h| h["name"] == "sense_to_actuate").unwrap();
        h["p50_ns"].as_f64().unwrap() / 1e6
    };
    let slow = ["--rate", "500", "--duration", "3"];
    let (out, near, _) = run("delay-near", &slow, None, Some(0.2));
    assert!(out.status.success(), "0.2 ms: {}", stderr(&out));
    assert_eq!(near["tracking"]["ticks"], 1500);
    let near_misses = near["misses"]["control"].as_u64().unwrap();
    assert!(near_misses <= 75, "0.4 ms of a 1.6 ms budget: at most 5 % misses, {near_misses} of 1500");
    assert!(sense_to_actuate_p50_ms(&near) >= 0.4, "the relay's 0.4 ms round trip shows: {near}");
    let (out, far, _) = run("delay-far", &slow, None, Some(1.5));
    assert!(out.status.success(), "1.5 ms: {}", stderr(&out));
    let far_misses = far["misses"]["control"].as_u64().unwrap();
    assert!(far_misses >= 1350, "3 ms past a 1.6 ms budget: (nearly) every tick misses, {far_misses} of 1500");

    // Real loss, 2 % of the controller's packets to the plant: a lost control cannot
    // arrive before TCP retransmits it (fast retransmit takes three more segments, 6 ms
    // at 500 Hz; a timeout at least 200 ms), far past the 1.6 ms budget, and the controls
    // behind it wait too. So every lost data packet costs at least its tick.
    hosts.lose_to_plant(20);
    let (out, lossy, _) = run("loss", &[&slow[..], &["--hang-timeout-ms", "10000"]].concat(), None, None);
    let dropped = hosts.lost_to_plant();
    assert!(out.status.success(), "loss: {}", stderr(&out));
    assert_eq!(lossy["tracking"]["ticks"], 1500);
    let lossy_misses = lossy["misses"]["control"].as_u64().unwrap();
    eprintln!("2 % loss to the plant: {dropped} packets dropped, {lossy_misses} control misses of 1500 ticks");
    assert!(dropped > 0, "the rule dropped nothing");
    assert!(
        lossy_misses >= dropped / 2,
        "{dropped} packets lost (most of them controls, acknowledgements ride with them), {lossy_misses} misses"
    );
    assert!(far["misses"]["safe_state_entries"].as_u64() >= Some(1), "and the plant goes to its safe state");
}
