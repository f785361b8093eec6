//! Every valid combination of the live loop's transport, wait and placement either runs
//! its 2 s at 1 kHz to the end, without a fault, or is refused in one line naming why,
//! before anything starts. Event-driven over iceoryx2 at most 1 % of the controls may
//! miss. The others' shares are printed, not bounded: on this 2-vCPU VM spinning with
//! `--rt` missed 0-46 of 2000 (2.3 %) and Zenoh event-driven 3-276 (0.15-14 %), in the
//! build before this test as in this one (alternating rounds), so a bound there would
//! test the host's noise (issue 22 stays open for them).

mod support;

use support::{command, scratch, serial, summary};

#[test]
fn every_transport_wait_and_placement_runs_or_is_refused_in_one_line() {
    let _g = serial();
    let dir = scratch("combinations");
    let mut outcomes = Vec::new();
    for transport in ["iceoryx2", "zenoh"] {
        for wait in ["event", "spin"] {
            for placement in ["--rt", "--pin", "--no-pin"] {
                let name = format!("{transport}-{wait}{placement}");
                let json = dir.join(format!("{name}.json"));
                let out = command("supervisor")
                    .args(["--transport", transport, "--wait", wait, placement, "--duration", "2"])
                    .args(["--run-id", &format!("t-comb-{}", outcomes.len()), "--summary", json.to_str().unwrap()])
                    .output()
                    .unwrap();
                let stderr = String::from_utf8_lossy(&out.stderr).trim().to_owned();
                match out.status.code() {
                    Some(2) => {
                        assert_eq!(stderr.lines().count(), 1, "{name}: refused in one line: {stderr}");
                        assert!(stderr.starts_with("error: invalid"), "{name}: {stderr}");
                        assert!(!json.exists(), "{name}: a refused run writes nothing");
                        outcomes.push(format!("{name}: refused: {stderr}"));
                    }
                    Some(0) => {
                        let s = summary(&json);
                        assert_eq!(s.tracking.ticks, 2000, "{name}");
                        let share = s.misses.control as f64 / s.tracking.ticks as f64;
                        if transport == "iceoryx2" && wait == "event" {
                            assert!(share <= 0.01, "{name}: {} of 2000 controls missed", s.misses.control);
                        }
                        assert!(s.fault.is_none(), "{name}: {:?}", s.fault);
                        outcomes.push(format!("{name}: ran, {} misses", s.misses.control));
                    }
                    code => panic!("{name}: exit {code:?}: {stderr}"),
                }
            }
        }
    }
    eprintln!("{}", outcomes.join("\n"));
    // Refused are exactly the realtime loops spinning over Zenoh where there are fewer
    // than 3 CPUs; everything else ran.
    let few = common::os::rt::allowed_cpus().len() < 3;
    for o in &outcomes {
        let spin_over_zenoh = o.starts_with("zenoh-spin");
        assert_eq!(o.contains(": refused: "), spin_over_zenoh && few, "{o}");
    }
}
