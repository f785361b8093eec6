//! `supervisor replay` on real runs: a realtime run with real misses (the controller
//! stopped with SIGSTOP long enough to put the plant in its safe state), held inputs and
//! a change made with `supervisor tune` replays identical in one process; a trace edited
//! in one value is reported at that tick and column. Serialized with the other
//! end-to-end tests.

mod support;

use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use support::{children_of, command, longer_than, scratch, serial, summary, supervisor};

fn replay(dir: &Path, trace: &str) -> (Option<i32>, String) {
    let out = supervisor(&[
        "replay",
        "--trace",
        dir.join(trace).to_str().unwrap(),
        "--summary",
        dir.join("run.json").to_str().unwrap(),
    ]);
    (out.status.code(), String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr))
}

/// `trace` with the field `column` of tick `tick` replaced by `value`, as `DIR/NAME`.
fn edited(dir: &Path, tick: usize, column: &str, value: &str, name: &str) {
    let text = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let i = lines[0].split(',').position(|c| c == column).unwrap();
    let mut fields: Vec<&str> = lines[tick + 1].split(',').collect();
    fields[i] = value;
    lines[tick + 1] = fields.join(",");
    std::fs::write(dir.join(name), lines.join("\n") + "\n").unwrap();
}

#[test]
fn a_realtime_run_with_misses_a_safe_state_and_a_change_replays_identical() {
    let _g = serial();
    let dir = scratch("a_realtime_run_with_misses_replays_identical");
    let run_id = "replay-rt";
    let sup = command("supervisor")
        .args(["--run-id", run_id, "--duration", "4", "--disturbance", "10", "--miss-limit", "5"])
        .args(["--trace", dir.join("run.csv").to_str().unwrap(), "--summary", dir.join("run.json").to_str().unwrap()])
        .args(["--record", dir.join("run.rrd").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while !longer_than(dir.join("run.csv"), 200_000) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let tuned =
        supervisor(&["tune", "--run-id", run_id, "--kd", "30", "--disturbance", "6", "--profile", "worst-case"]);
    assert!(tuned.status.success(), "{}", String::from_utf8_lossy(&tuned.stderr));
    let controller = children_of(sup.id())
        .into_iter()
        .find(|k| std::fs::read_to_string(format!("/proc/{k}/comm")).is_ok_and(|c| c.trim() == "controller"))
        .expect("the controller runs");
    // 40 ms stopped at 1 kHz: some 40 misses, the fifth enters the safe state.
    // SAFETY: signals to the controller this test's supervisor started.
    unsafe { libc::kill(controller as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(40));
    // SAFETY: as above.
    unsafe { libc::kill(controller as i32, libc::SIGCONT) };
    let out = sup.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir.join("run.json"));
    assert!(s.misses.control >= 10 && s.misses.safe_state_entries >= 1, "real misses: {:?}", s.misses);
    assert_eq!(s.tuning.len(), 1);
    let (code, said) = replay(&dir, "run.csv");
    assert_eq!(code, Some(0), "{said}");
    assert!(said.starts_with("identical: 4000 ticks"), "{said}");
    assert!(!said.contains(" 0 held controls") && !said.contains(" 0 ticks in the safe state"), "{said}");
    assert!(said.contains("1 changes"), "{said}");
    // The recording alone holds what the replay needs, and replays the same.
    let out = supervisor(&["replay", dir.join("run.rrd").to_str().unwrap()]);
    let from_rrd = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{from_rrd}");
    assert!(from_rrd.starts_with("identical: 4000 ticks") && from_rrd.contains("1 changes"), "{from_rrd}");
    // One value edited: named at its tick and column.
    let k = s.misses.first_miss_tick.unwrap() as usize + 3;
    for (column, name) in [("x", "x.csv"), ("tau2", "tau.csv"), ("d3", "d.csv"), ("ahat4", "est.csv")] {
        let text = std::fs::read_to_string(dir.join("run.csv")).unwrap();
        let at = text.lines().next().unwrap().split(',').position(|c| c == column).unwrap();
        let old: f64 = text.lines().nth(k + 1).unwrap().split(',').nth(at).unwrap().parse().unwrap();
        edited(&dir, k, column, &(old * (1.0 + 1e-12) + 1e-300).to_string(), name);
        let (code, said) = replay(&dir, name);
        assert_eq!(code, Some(11), "{said}");
        assert!(said.starts_with(&format!("differs: tick {k}, column {column}: recorded")), "{column}: {said}");
    }
    // Which control the plant applied, edited: the replay applies another one.
    let text = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    let at = text.lines().next().unwrap().split(',').position(|c| c == "control_tick").unwrap();
    let recorded = text.lines().nth(k + 1).unwrap().split(',').nth(at).unwrap().to_owned();
    let other = if recorded == k.to_string() { k - 1 } else { k };
    edited(&dir, k, "control_tick", &other.to_string(), "which.csv");
    let (code, said) = replay(&dir, "which.csv");
    assert_eq!(code, Some(11), "{said}");
    assert!(said.starts_with(&format!("differs: tick {k}, column ")), "{said}");
}

/// `sim --schedule --record`: the recording replays identical; its trace, replayed with
/// the summary of the same experiment without the change, differs at the change's tick
/// (the replay recomputes the run; it does not read the answers back).
#[test]
fn a_scheduled_sim_recording_replays_identical() {
    let dir = scratch("a_scheduled_sim_recording_replays_identical");
    let schedule = dir.join("s.toml");
    std::fs::write(&schedule, "[[change]]\nat_time = 0.5\nlambda = 30.0\nprofile = \"worst-case\"\n").unwrap();
    let rrd = dir.join("sim.rrd");
    let (trace, plain) = (dir.join("t.csv"), dir.join("plain.json"));
    let args = ["sim", "--duration", "1", "--disturbance", "10"];
    let out = supervisor(&[&args[..], &["--summary", plain.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let outputs = ["--record", rrd.to_str().unwrap(), "--trace", trace.to_str().unwrap()];
    let out = supervisor(&[&args[..], &outputs, &["--schedule", schedule.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = supervisor(&["replay", rrd.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{said}");
    assert!(said.starts_with("identical: 1000 ticks") && said.contains("1 changes"), "{said}");
    let out = supervisor(&["replay", "--trace", trace.to_str().unwrap(), "--summary", plain.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(out.status.code(), Some(11), "{said}");
    assert!(said.starts_with("differs: tick 500, column "), "{said}");
}
