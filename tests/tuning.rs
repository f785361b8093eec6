//! `supervisor tune` on real runs: every tunable changed mid-run in a lockstep loop
//! gives exactly the trace of `supervisor sim --schedule` with the changes the run
//! acknowledged (byte for byte), over iceoryx2 and over Zenoh; bad changes are refused
//! in one line and leave the run untouched; a "next tick" change in a realtime loop
//! takes effect at the tick the plant reports. Serialized with the other end-to-end
//! tests.

mod support;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::Duration;

use common::tuning::Schedule;
use support::{command, scratch, serial, sim_trace, summary, supervisor};

/// Lockstep runs this long: some 1.5 s here, so a change at [`AT`] is asked well
/// before the plant gets there.
const DURATION: &str = "30";
/// The tick each change is asked for.
const AT: u64 = 20_000;

fn socket(run_id: &str) -> PathBuf {
    common::os::user_dir::base().join("tune").join(format!("{run_id}.sock"))
}

/// Starts `supervisor ARGS` as run `run_id` writing `DIR/live.csv` and `DIR/live.json`,
/// and waits until its tune socket is there.
fn start(run_id: &str, dir: &Path, args: &[&str]) -> Child {
    let mut child = command("supervisor")
        .args(["--run-id", run_id, "--duration", DURATION])
        .args(["--trace", dir.join("live.csv").to_str().unwrap(), "--summary", dir.join("live.json").to_str().unwrap()])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    for _ in 0..500 {
        if socket(run_id).exists() {
            return child;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("no tune socket for run {run_id}");
}

fn tune(run_id: &str, change: &[&str]) -> Output {
    supervisor(&[&["tune", "--run-id", run_id], change].concat())
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The live run's trace and summary, once it ended successfully.
fn finish(child: Child, dir: &Path) -> (Vec<u8>, common::summary::Summary) {
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "live run: {}", text(&out.stderr));
    (std::fs::read(dir.join("live.csv")).unwrap(), summary(&dir.join("live.json")))
}

/// The tick of the first row where two traces differ (`None`: identical).
fn first_difference(a: &[u8], b: &[u8]) -> Option<u64> {
    let (a, b) = (text(a), text(b));
    let row = a.lines().zip(b.lines()).skip(1).find(|(x, y)| x != y)?;
    Some(row.0.split(',').next().unwrap().parse().unwrap())
}

/// A lockstep run of `exp` changed by `change` from tick [`AT`]: it equals `sim
/// --schedule` of what it acknowledged byte for byte, and departs from the untuned
/// `sim` at tick AT or the one after (a gain of the update shows in the next estimate),
/// never before.
fn a_change_equals_sim_schedule(name: &str, exp: &[&str], change: &[&str], live: &[&str]) {
    changed_at(name, exp, change, live, Some(AT));
}

/// [`a_change_equals_sim_schedule`] from tick `at`, or from the next tick the plant
/// starts (`None`).
fn changed_at(name: &str, exp: &[&str], change: &[&str], live: &[&str], at: Option<u64>) {
    let _g = serial();
    let dir = scratch(name);
    let run_id = format!("tune-{}", &name[..name.len().min(20)]).replace('_', "-");
    let child = start(&run_id, &dir, &[exp, &["--clock", "lockstep"], live].concat());
    let asked = at.map(|k| k.to_string());
    let when: Vec<&str> = asked.as_deref().map_or(vec![], |k| vec!["--at-tick", k]);
    let out = tune(&run_id, &[&when[..], change].concat());
    let said = text(&out.stdout);
    assert!(out.status.success(), "tune: {}{said}", text(&out.stderr));
    let (trace, s) = finish(child, &dir);
    assert_eq!(s.tuning.len(), 1, "one change acknowledged: {:?}", s.tuning);
    let tick = s.tuning[0].tick;
    assert!(said.contains(&format!("in force from tick {tick}")), "{said}");
    assert_eq!((s.tuning[0].epoch, Some(tick)), (1, at.or(Some(tick))));
    let schedule = dir.join("schedule.toml");
    std::fs::write(&schedule, Schedule::of(&s.tuning).to_toml()).unwrap();
    let base = [exp, &["--duration", DURATION]].concat();
    let scheduled = sim_trace(&dir, "scheduled", &[&base[..], &["--schedule", schedule.to_str().unwrap()]].concat());
    assert!(
        trace == scheduled,
        "{name}: the tuned live trace differs from sim --schedule from tick {:?}",
        first_difference(&trace, &scheduled)
    );
    let plain = sim_trace(&dir, "plain", &base);
    let departs = first_difference(&trace, &plain).expect("the change changed the run");
    assert!((tick..=tick + 1).contains(&departs), "{name}: departs from the untuned run at tick {departs}, not {tick}");
    // The trace says from which row the change is in force.
    let tuning: Vec<u64> =
        text(&trace).lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap()).collect();
    let k = tick as usize;
    assert!(tuning[..k].iter().all(|&e| e == 0) && tuning[k..].iter().all(|&e| e == 1));
}

#[test]
fn kd_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("kd", &["--disturbance", "10"], &["--kd", "30,25,40"], &[]);
}

#[test]
fn gamma_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("gamma", &[], &["--gamma", "20,4,8,10,10,4,18,14,20,22"], &[]);
}

#[test]
fn lambda_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule(
        "lambda",
        &["--disturbance", "10", "--profile", "worst-case"],
        &["--lambda", "35"],
        &[],
    );
}

#[test]
fn phi_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("phi", &["--disturbance", "10"], &["--phi", "0.05"], &[]);
}

#[test]
fn the_single_input_sliding_gain_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("k", &["--controller", "single-input"], &["--k", "8000"], &[]);
}

#[test]
fn sigma_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("sigma", &["--disturbance", "10", "--leakage", "sigma"], &["--sigma", "0.05"], &[]);
}

#[test]
fn the_disturbance_bound_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("disturbance", &["--disturbance", "10"], &["--disturbance", "4"], &[]);
}

/// From a profile answered a tick ahead to one answered on the state: the injector
/// switches how it answers at the tick, and nothing is missed.
#[test]
fn the_profile_changed_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("profile", &["--disturbance", "10"], &["--profile", "worst-case"], &[]);
}

/// The tightest case: a change for the next tick reaches the controller and the injector
/// with the state before it, and the injector answers that tick a tick ahead.
#[test]
fn a_next_tick_change_of_the_disturbance_equals_sim_schedule() {
    changed_at("next-tick", &["--disturbance", "10"], &["--disturbance", "3", "--profile", "random"], &[], None);
}

#[test]
fn adaptation_switched_off_mid_run_equals_sim_schedule() {
    a_change_equals_sim_schedule("adaptation", &[], &["--adaptation", "off"], &[]);
}

#[test]
fn a_change_over_zenoh_equals_sim_schedule() {
    a_change_equals_sim_schedule(
        "zenoh",
        &["--disturbance", "10"],
        &["--kd", "30", "--disturbance", "6"],
        &["--transport", "zenoh"],
    );
}

/// Bad changes, and what cannot change live, are refused in one line naming the flag
/// (exit 2); a second change while one is pending is refused; the run is untouched by
/// all of them: it equals `sim --schedule` of the one change it took.
#[test]
fn bad_changes_are_refused_in_one_line_and_leave_the_run_untouched() {
    let _g = serial();
    let dir = scratch("bad_changes_are_refused");
    let out = tune("tune-nobody", &["--kd", "30"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--run-id"), "{}", text(&out.stderr));
    let run_id = "tune-refusals";
    let child = start(run_id, &dir, &["--clock", "lockstep"]);
    // A client that connects and never sends: the others are served all the same, and
    // it is told (after a second, or when the run ends if that is sooner).
    let mut silent = std::os::unix::net::UnixStream::connect(socket(run_id)).unwrap();
    for (change, field) in [
        (&["--kd", "-1"][..], "--kd"),
        (&["--gamma", "1,2,3"], "--gamma"),
        (&["--phi", "nan"], "--phi"),
        (&["--disturbance", "5"], "--disturbance"),
        (&["--rate", "500"], "--rate"),
        (&["--controller", "pd"], "--controller"),
        (&["--transport", "zenoh"], "--transport"),
        (&["--at-tick", "1", "--kd", "30"], "--at-tick"),
        (&["--at-tick", "30000", "--kd", "30"], "--at-tick"),
        (&[], "change"),
    ] {
        let out = tune(run_id, change);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{change:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{change:?}: one line: {err}");
        assert!(err.contains(field), "{change:?} names {field}: {err}");
    }
    let at = AT.to_string();
    let mut pending = command("supervisor")
        .args(["tune", "--run-id", run_id, "--at-tick", &at, "--kd", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once the plant scheduled the first change for tick AT, a second is refused until then.
    let mut first = String::new();
    BufReader::new(pending.stdout.as_mut().unwrap()).read_line(&mut first).unwrap();
    assert!(first.contains(&format!("scheduled from tick {AT}")), "{first}");
    let refused = tune(run_id, &["--lambda", "30"]);
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    assert!(text(&refused.stderr).contains("pending"), "{}", text(&refused.stderr));
    assert!(pending.wait_with_output().unwrap().status.success());
    let mut told = String::new();
    std::io::Read::read_to_string(&mut silent, &mut told).unwrap();
    assert!(told.contains("no request line") || told.contains("ended before it took this request"), "{told}");
    let (trace, s) = finish(child, &dir);
    assert_eq!(s.tuning.len(), 1);
    let schedule = dir.join("schedule.toml");
    std::fs::write(&schedule, Schedule::of(&s.tuning).to_toml()).unwrap();
    let sim = sim_trace(&dir, "sim", &["--duration", DURATION, "--schedule", schedule.to_str().unwrap()]);
    assert!(trace == sim, "the refused changes touched the run (from tick {:?})", first_difference(&trace, &sim));
}

/// A "next tick" change in a realtime loop at 1 kHz: the plant takes it at the next
/// tick it starts, every part switches there (the trace's change column, the summary,
/// what `tune` reports agree), and how far that is from the newest tick the supervisor
/// had seen is printed (measured, not asserted).
#[test]
fn a_next_tick_change_in_a_realtime_loop_takes_effect_where_reported() {
    let _g = serial();
    let dir = scratch("a_next_tick_change_in_a_realtime_loop");
    let run_id = "tune-realtime";
    let child = command("supervisor")
        .args(["--run-id", run_id, "--duration", "3", "--disturbance", "10"])
        .args(["--trace", dir.join("live.csv").to_str().unwrap(), "--summary", dir.join("live.json").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while !support::longer_than(dir.join("live.csv"), 100_000) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = tune(run_id, &["--kd", "30"]);
    let said = text(&out.stdout);
    assert!(out.status.success(), "{}{said}", text(&out.stderr));
    let (trace, s) = finish(child, &dir);
    let k = s.tuning[0].tick;
    assert!(
        said.contains(&format!("scheduled from tick {k}")) && said.contains(&format!("in force from tick {k}")),
        "{said}"
    );
    let seen: u64 = said.split("had seen tick ").nth(1).unwrap().split(')').next().unwrap().parse().unwrap();
    assert!(k > seen, "the change is in force after the newest tick seen");
    eprintln!(
        "next-tick change: in force from tick {k}, {} ticks after the newest the supervisor had seen ({seen})",
        k - seen
    );
    let rows = text(&trace);
    let column: Vec<(u64, u64)> = rows
        .lines()
        .skip(1)
        .map(|l| (l.split(',').next().unwrap().parse().unwrap(), l.rsplit(',').next().unwrap().parse().unwrap()))
        .collect();
    assert!(
        column.iter().all(|&(tick, epoch)| epoch == u64::from(tick >= k)),
        "the change column switches at tick {k}"
    );
}
