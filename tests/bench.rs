//! `supervisor bench` end to end with tiny counts: it runs, its JSON has every field, and
//! the socket baseline computes the same trace as the iceoryx2 loop (both equal `sim`),
//! so the comparison is between equal work. No timing is asserted.

mod support;

use std::path::Path;

use support::{command, scratch, serial, supervisor};

fn keys(v: &serde_json::Value, want: &[&str], at: &str) {
    for k in want {
        assert!(v.get(k).is_some(), "{at}: missing field {k} in {v}");
    }
}

/// Runs `supervisor <args>` with a temp dir of its own, and checks that the bench and its
/// child runs left nothing in it (experiment files, recordings, sockets). The dir is
/// short (`/tmp/cmmb<pid>-<tag>`): a Unix socket's path must fit in 108 bytes.
fn bench_leaving_nothing(tag: &str, args: &[&str]) -> std::process::Output {
    let tmp = std::env::temp_dir().join(format!("cmmb{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let out = command("supervisor").args(args).env("TMPDIR", &tmp).output().unwrap();
    let left: Vec<_> = std::fs::read_dir(&tmp).unwrap().flatten().map(|e| e.file_name()).collect();
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(left.is_empty(), "the bench left {left:?} in its temp dir");
    out
}

const STATS: [&str; 6] = ["count", "p50_us", "p90_us", "p99_us", "p999_us", "max_us"];

/// A figure measured in every round (`Measured`): each round's figures, and each
/// percentile's median over them.
fn assert_measured(m: &serde_json::Value, rounds: usize, ticks: u64, at: &str) {
    let r = m["rounds"].as_array().unwrap_or_else(|| panic!("{at}: rounds in {m}"));
    assert_eq!(r.len(), rounds, "{at}: one figure per round");
    for s in r {
        keys(s, &STATS, at);
        assert_eq!(s["count"], ticks, "{at}: one sample per tick of the round");
        let p = |k: &str| s[k].as_f64().unwrap();
        assert!(p("min_us") <= p("p50_us") && p("p50_us") <= p("p99_us") && p("p99_us") <= p("max_us"), "{at}: {s}");
    }
    for k in &STATS[1..] {
        let mut v: Vec<f64> = r.iter().map(|s| s[k].as_f64().unwrap()).collect();
        v.sort_by(f64::total_cmp);
        assert_eq!(m["median"][k].as_f64(), Some(v[v.len() / 2]), "{at}: {k} is the median of the rounds");
    }
}

/// A ratio (`Spread`): per round, the quotient of the rounds' figures; its median, min
/// and max of those whose two runs both found the host in its usual state (the others
/// listed in `left_out`).
fn assert_ratio(v: &serde_json::Value, a: &serde_json::Value, b: &serde_json::Value, k: &str, at: &str) {
    let rounds: Vec<f64> = v["rounds"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let (ra, rb) = (a["rounds"].as_array().unwrap(), b["rounds"].as_array().unwrap());
    for (i, q) in rounds.iter().enumerate() {
        let want = ra[i][k].as_f64().unwrap() / rb[i][k].as_f64().unwrap();
        assert!((q - want).abs() <= 1e-12 * want.abs(), "{at}: round {i}: {q} is not {want}");
    }
    let usual = |m: &serde_json::Value, i: usize| m["usual_host"][i].as_bool().unwrap();
    let left_out: Vec<usize> = (0..rounds.len()).filter(|&i| !(usual(a, i) && usual(b, i))).collect();
    assert_eq!(v["left_out"], serde_json::json!(left_out), "{at}: the rounds left out");
    let mut kept: Vec<f64> =
        rounds.iter().enumerate().filter(|(i, _)| !left_out.contains(i)).map(|(_, q)| *q).collect();
    kept.sort_by(f64::total_cmp);
    if kept.is_empty() {
        assert!(v["median"].is_null() && v["min"].is_null() && v["max"].is_null(), "{at}: no round kept: {v}");
        return;
    }
    let n = kept.len();
    let median = if n % 2 == 1 { kept[n / 2] } else { 0.5 * (kept[n / 2 - 1] + kept[n / 2]) };
    assert_eq!(v["median"].as_f64(), Some(median), "{at}: median of the rounds kept");
    assert_eq!((v["min"].as_f64(), v["max"].as_f64()), (kept.first().copied(), kept.last().copied()), "{at}");
}

/// Every run's host state is its probes' p50 against the host's usual state.
fn assert_host_states(m: &serde_json::Value, usual_p50: f64, at: &str) {
    let host = m["host_p50_us"].as_array().unwrap_or_else(|| panic!("{at}: host_p50_us in {m}"));
    assert_eq!(host.len(), m["rounds"].as_array().unwrap().len(), "{at}: one probe per round");
    for (i, p) in host.iter().enumerate() {
        let usual = p.as_f64().unwrap() <= 1.5 * usual_p50;
        assert_eq!(m["usual_host"][i].as_bool(), Some(usual), "{at}: round {i}, probe {p} against {usual_p50}");
    }
}

/// The ratio `name` as printed is what the JSON's `spread` holds ("n/a" when no round
/// was kept).
fn assert_printed(stdout: &str, wait: &str, name: &str, spread: &serde_json::Value) {
    let shown = printed_p50(stdout, wait, name);
    match spread["median"].as_f64() {
        Some(median) => {
            assert!((shown - median).abs() <= 0.005 + 1e-9, "{wait} {name}: printed {shown}, JSON {median}")
        }
        None => assert!(shown.is_nan(), "{wait} {name}: printed {shown}, JSON has no median"),
    }
}

/// The printed ratio `→ name: p50 M (a–b)` of the table of `wait`.
fn printed_p50(stdout: &str, wait: &str, name: &str) -> f64 {
    let table = stdout.split(&format!("round trip, {wait} waits")).nth(1).expect("the wait's table");
    let line = table.lines().find(|l| l.starts_with(&format!("  → {name}: p50 "))).expect("the ratio's line");
    match line[format!("  → {name}: p50 ").len()..].split([' ', ';']).next().unwrap() {
        "n/a" => f64::NAN,
        v => v.parse().unwrap(),
    }
}

/// One wait's round-trip report of a 3-round, 6000-tick bench: the rounds alternate,
/// every part is measured, every ratio is the quotient of its parts and is printed as
/// the JSON holds it, the one-CPU rows exist for event waits only, and the pictures.
fn check_round_trip(r: &serde_json::Value, stdout: &str, plots: &Path) {
    let wait = r["wait"].as_str().unwrap();
    assert_eq!((r["rounds"].as_u64(), r["ticks_per_round"].as_u64()), (Some(3), Some(2000)));
    // The rounds alternate: each runs every configuration, the next in reverse.
    let order: Vec<Vec<String>> = serde_json::from_value(r["run_order"].clone()).unwrap();
    assert_eq!(order.len(), 3);
    let mut back = order[0].clone();
    back.reverse();
    assert_eq!((&order[1], &order[2]), (&back, &order[0]), "{wait}: alternating rounds");
    let parts = [
        "loop_iceoryx2",
        "floor_pingpong",
        "socket_loop",
        "loop_zenoh",
        "loop_zenoh_tls",
        "loop_with_disturbance",
        "disturbance_latency",
    ];
    for part in parts {
        assert_measured(&r[part], 3, 2000, &format!("{wait} {part}"));
    }
    check_host_probe(r, &parts, wait);
    check_ratios(r, stdout, wait);
    check_zenoh_hops(&r["zenoh_hops"], &r["socket_loop"], &r["loop_zenoh"], stdout, wait);
    check_loop_hops(&r["loop_hops"], &r["floor_pingpong"], &r["loop_iceoryx2"], stdout, wait);
    // Event waits: loop, floor and baseline again with both ends on one CPU; spin
    // has none (two spinners cannot share a CPU).
    if wait == "event" {
        let o = &r["one_cpu"];
        keys(o, &["cpu", "socket_over_loop_p50", "socket_over_loop_p99", "loop_over_floor_p50"], "one_cpu");
        for part in ["loop_iceoryx2", "floor_pingpong", "floor_pingpong_iceoryx2_event", "socket_loop"] {
            assert_measured(&o[part], 3, 2000, &format!("one CPU, {part}"));
        }
        assert_ratio(&o["socket_over_loop_p50"], &o["socket_loop"], &o["loop_iceoryx2"], "p50_us", "one CPU");
        assert_measured(&r["floor_pingpong_iceoryx2_event"], 3, 2000, "the iceoryx2 event floor");
    } else {
        assert!(r["one_cpu"].is_null(), "{}", r["one_cpu"]);
    }
    check_pictures(plots, wait);
}

/// The host was probed before and after every run of every configuration (this
/// machine has two CPUs or more), each run's state is the slower of its two probes, and
/// each figure's state follows from it.
fn check_host_probe(r: &serde_json::Value, parts: &[&str], wait: &str) {
    if r["host_probe"].is_null() {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(cpus, 1, "{wait}: no host probe on {cpus} CPUs (a probe failed, or probing was skipped)");
        return;
    }
    let probe = &r["host_probe"];
    let (before, after) = (probe["before"].as_object().unwrap(), probe["after"].as_object().unwrap());
    let order = r["run_order"][0].as_array().unwrap();
    assert_eq!((before.len(), after.len()), (order.len(), order.len()), "{wait}: probes per configuration");
    for name in order {
        let name = name.as_str().unwrap();
        assert_measured(&before[name], 3, 5000, &format!("{wait} probe before {name}"));
        assert_measured(&after[name], 3, 5000, &format!("{wait} probe after {name}"));
    }
    let p50 = |m: &serde_json::Value, i: usize| m["rounds"][i]["p50_us"].as_f64().unwrap();
    let runs: Vec<f64> = before.iter().flat_map(|(k, b)| (0..3).map(|i| p50(b, i).max(p50(&after[k], i)))).collect();
    assert_eq!(probe["runs_p50_us"]["rounds"], serde_json::json!(runs), "{wait}: each run the slower of its probes");
    let usual = probe["usual_p50_us"].as_f64().unwrap();
    let elsewhere = runs.iter().filter(|&&p| p > 1.5 * usual).count();
    assert_eq!(probe["elsewhere"].as_u64(), Some(elsewhere as u64), "{wait}: runs elsewhere");
    for part in parts {
        assert_host_states(&r[part], usual, &format!("{wait} {part}"));
        let host = r[part]["host_p50_us"].as_array().unwrap();
        assert!(host.iter().all(|p| runs.contains(&p.as_f64().unwrap())), "{wait} {part}: a run's state");
    }
}

/// Each ratio is the quotient of its two parts, and what is printed is what the JSON holds.
fn check_ratios(r: &serde_json::Value, stdout: &str, wait: &str) {
    for (ratio, a, b) in [
        ("loop_over_floor", "loop_iceoryx2", "floor_pingpong"),
        ("socket_over_loop", "socket_loop", "loop_iceoryx2"),
        ("zenoh_over_socket", "loop_zenoh", "socket_loop"),
        ("zenoh_tls_over_zenoh", "loop_zenoh_tls", "loop_zenoh"),
        ("disturbance_cost", "loop_with_disturbance", "loop_iceoryx2"),
        ("disturbance_over_control", "disturbance_latency", "loop_with_disturbance"),
    ] {
        for (at, k) in [("p50", "p50_us"), ("p99", "p99_us")] {
            let at_name = format!("{wait} {ratio}_{at}");
            assert_ratio(&r[format!("{ratio}_{at}")], &r[a], &r[b], k, &at_name);
        }
    }
    for (name, key) in [
        ("loop/floor", "loop_over_floor_p50"),
        ("socket/loop", "socket_over_loop_p50"),
        ("zenoh/socket", "zenoh_over_socket_p50"),
        ("zenoh TLS/zenoh", "zenoh_tls_over_zenoh_p50"),
    ] {
        assert_printed(stdout, wait, name, &r[key]);
    }
}

/// Where Zenoh's time goes: every hop measured in every round, each ratio the quotient
/// of its parts and printed as the JSON holds it.
fn check_zenoh_hops(
    z: &serde_json::Value,
    socket: &serde_json::Value,
    zenoh: &serde_json::Value,
    stdout: &str,
    wait: &str,
) {
    let parts = [
        "floor",
        "floor_in_callback",
        "put",
        "to_thread",
        "to_callback",
        "back",
        "back_from_callback",
        "loop_state",
        "socket_state",
    ];
    for part in parts {
        assert_measured(&z[part], 3, 2000, &format!("{wait} zenoh_hops.{part}"));
    }
    let ratios = [
        ("floor_over_socket_p50", &z["floor"], socket, "zenoh floor/socket"),
        ("loop_over_zenoh_floor_p50", zenoh, &z["floor"], "zenoh/zenoh floor"),
        ("thread_over_callback_p50", &z["to_thread"], &z["to_callback"], "thread/callback"),
        ("state_hop_over_socket_p50", &z["loop_state"], &z["socket_state"], "zenoh hop/socket hop"),
    ];
    check_p50_ratios(z, ratios, stdout, &format!("{wait} zenoh_hops"), wait);
    // A hop is part of its round trip: the ping reaches the echo before the pong leaves.
    let p50 = |v: &serde_json::Value| v["median"]["p50_us"].as_f64().unwrap();
    assert!(p50(&z["to_thread"]) < p50(&z["floor"]) && p50(&z["back"]) < p50(&z["floor"]), "{wait}: {z}");
    assert!(p50(&z["to_callback"]) < p50(&z["floor_in_callback"]), "{wait}: {z}");
    assert!(p50(&z["back_from_callback"]) < p50(&z["floor_in_callback"]), "{wait}: {z}");
}

/// Each `(ratio, a, b, printed)` of `hops`: the quotient of `a` and `b` at p50, round by
/// round, and printed under `printed` in `wait`'s table as the JSON holds it.
fn check_p50_ratios<const N: usize>(
    hops: &serde_json::Value,
    ratios: [(&str, &serde_json::Value, &serde_json::Value, &str); N],
    stdout: &str,
    at: &str,
    wait: &str,
) {
    for (ratio, a, b, printed) in ratios {
        assert_ratio(&hops[ratio], a, b, "p50_us", &format!("{at}.{ratio}"));
        assert_printed(stdout, wait, printed, &hops[ratio]);
    }
}

/// Where the loop's time goes over its floor: every part measured in every round, each
/// ratio the quotient of its parts and printed as the JSON holds it.
fn check_loop_hops(h: &serde_json::Value, floor: &serde_json::Value, lp: &serde_json::Value, stdout: &str, wait: &str) {
    let parts = [
        "floor_ping",
        "floor_pong",
        "floor_hold",
        "floor_reader",
        "floor_reader_ping",
        "floor_reader_pong",
        "loop_state",
        "loop_compute",
    ];
    for part in parts {
        assert_measured(&h[part], 3, 2000, &format!("{wait} loop_hops.{part}"));
    }
    assert_eq!(h["reader_subscribed"], "last", "{wait}: the reader subscribes last, as the supervisor does");
    let ratios = [
        ("hold_over_floor_p50", &h["floor_hold"], floor, "loop's buffers/floor"),
        ("reader_over_hold_p50", &h["floor_reader"], &h["floor_hold"], "with a reader/loop's buffers"),
        ("loop_over_reader_p50", lp, &h["floor_reader"], "loop/floor with a reader"),
        ("state_hop_over_ping_p50", &h["loop_state"], &h["floor_ping"], "loop's state hop/floor's ping"),
    ];
    check_p50_ratios(h, ratios, stdout, &format!("{wait} loop_hops"), wait);
    // A hop is part of its round trip, and so is the law of the loop.
    let p50 = |v: &serde_json::Value| v["median"]["p50_us"].as_f64().unwrap();
    assert!(p50(&h["floor_ping"]) < p50(floor) && p50(&h["floor_pong"]) < p50(floor), "{wait}: {h}");
    let reader = p50(&h["floor_reader"]);
    assert!(p50(&h["floor_reader_ping"]) < reader && p50(&h["floor_reader_pong"]) < reader, "{wait}: {h}");
    assert!(p50(&h["loop_state"]) + p50(&h["loop_compute"]) < p50(lp), "{wait}: {h}");
}

/// The picture of the comparison, both formats, its legend naming every configuration.
fn check_pictures(plots: &Path, wait: &str) {
    let png = plots.join(format!("round-trip-{wait}.png"));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).expect("the PNG")));
    let info = decoder.read_info().expect("a PNG").info().clone();
    assert_eq!((info.width, info.height), (1000, 560));
    let svg = std::fs::read_to_string(plots.join(format!("round-trip-{wait}.svg"))).expect("the SVG");
    for label in [
        "loop (iceoryx2)",
        "floor (bare ping-pong)",
        "socket loop",
        "zenoh loop",
        "zenoh loop, TLS",
        "loop with D &gt; 0",
    ] {
        assert!(svg.contains(label), "{wait}: the SVG's legend names {label:?}");
    }
    let hops = std::fs::read_to_string(plots.join(format!("zenoh-hops-{wait}.svg"))).expect("the hops' SVG");
    assert!(plots.join(format!("zenoh-hops-{wait}.png")).is_file(), "{wait}: the hops' PNG");
    for label in
        ["socket loop: state hop", "zenoh floor: put()", "zenoh floor: hop to the callback", "zenoh loop: state hop"]
    {
        assert!(hops.contains(label), "{wait}: the hops' legend names {label:?}");
    }
}

#[test]
fn bench_round_trip_runs_and_its_socket_baseline_computes_the_same_trace() {
    let _g = serial();
    let dir = scratch("bench_round_trip_runs_and_its_socket_baseline_computes_the_same_trace");
    let (json, sock, plots) = (dir.join("bench.json"), dir.join("socket.csv"), dir.join("plots"));
    let tls = support::certs::Certs::make(&dir, "127.0.0.1").flags("lab", "cmm-run");
    let tls: Vec<&str> = tls.iter().map(String::as_str).collect();
    let out = supervisor(
        &[
            &["bench"][..],
            &tls[..],
            &[
                "--ticks",
                "6000",
                "--rounds",
                "3",
                "--skip-hard-rate",
                "--disturbance",
                "0",
                "--json",
                json.to_str().unwrap(),
                "--socket-trace",
                sock.to_str().unwrap(),
                "--plots",
                plots.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("glossary"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    keys(&v, &["machine", "experiment", "round_trip", "hard_rate"], "report");
    keys(&v["machine"], &["cpus", "kernel", "load_average"], "machine");
    let rts = v["round_trip"].as_array().unwrap();
    assert_eq!(rts.len(), 2, "event and spin");
    for r in rts {
        check_round_trip(r, &stdout, &plots);
    }
    // Same laws, same ticks: the socket loop's trace is sim's, byte for byte (and sim's
    // is the iceoryx2 loop's, see live_loop.rs).
    let sim = dir.join("sim.csv");
    let o = supervisor(&["sim", "--duration", "2", "--disturbance", "0", "--trace", sim.to_str().unwrap()]);
    assert!(o.status.success());
    assert!(std::fs::read(&sock).unwrap() == std::fs::read(&sim).unwrap(), "socket baseline trace differs from sim");
}

/// One realtime run of the hard-rate part (0.3 s, `ticks` ticks): every field, every
/// figure, CPU times a 0.3 s run can have.
fn assert_hard_rate_run(r: &serde_json::Value, ticks: u64) {
    keys(
        r,
        &[
            "rate",
            "wait",
            "rt",
            "pin",
            "keep_awake",
            "profile",
            "record",
            "rt_granted",
            "ticks",
            "wake_lateness",
            "period_jitter",
            "sense_to_actuate",
            "disturbance_latency",
            "disturbance_misses",
            "disturbance_miss_rate",
            "disturbance_over_control_p50",
            "cpu_seconds",
            "wake_spin_us",
            "misses",
            "miss_rate",
            "overruns",
            "overrun_rate",
            "host_stall_rate_over_budget",
            "cyclictest",
        ],
        "run",
    );
    for part in ["wake_lateness", "period_jitter", "sense_to_actuate", "disturbance_latency"] {
        keys(&r[part], &STATS, part);
    }
    keys(&r["cpu_seconds"], &["plant", "controller", "injector", "supervisor"], "cpu_seconds");
    if !r["cyclictest"].is_null() {
        let late = r["cyclictest"]["late_over_budget_per_tick"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&late), "a share of wake-ups: {late}");
    }
    // /proc's CPU time has 10 ms resolution: a 0.3 s event-driven plant may read 0; it
    // can never exceed what its run could use (two CPUs, start-up included).
    for who in ["plant", "controller", "injector"] {
        let cpu = r["cpu_seconds"][who].as_f64().unwrap();
        assert!((0.0..=2.0 * (0.3 + 2.0)).contains(&cpu), "{who}: {cpu} s of CPU");
    }
    assert_eq!(r["ticks"], ticks);
    assert_eq!(r["wake_lateness"]["count"], ticks);
}

#[test]
fn bench_hard_rate_part_reports_every_figure() {
    let _g = serial();
    let dir = scratch("bench_hard_rate_part_reports_every_figure");
    let (json, plots) = (dir.join("bench.json"), dir.join("plots"));
    let out = bench_leaving_nothing(
        "hr",
        &[
            "bench",
            "--plots",
            plots.to_str().unwrap(),
            "--ticks",
            "200",
            "--waits",
            "event",
            "--rates",
            "1000",
            "--seconds",
            "0.3",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rt = &v["round_trip"][0];
    assert!(
        rt["loop_zenoh_tls"].is_null() && rt["zenoh_tls_over_zenoh_p50"].is_null(),
        "no TLS row without certificates"
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("zenoh, TLS"));
    let hr = &v["hard_rate"];
    keys(
        &hr["stall_profile"],
        &[
            "seconds",
            "stalls",
            "stalls_over_100us",
            "stalls_over_1ms",
            "stalls_over_10ms",
            "stalled_fraction",
            "max_gap_us",
            "gap_p50_us",
            "gap_p99_us",
        ],
        "stall_profile",
    );
    let runs = hr["runs"].as_array().unwrap();
    assert_eq!(
        runs.len(),
        11,
        "event --no-pin, event, event --rt, event --rt --keep-awake, event --rt with plain sleep, spin --rt, event \
         --record, event --rt --record, and event --no-pin, event, event --rt answering the state-dependent worst case"
    );
    assert_eq!(runs.iter().filter(|r| r["keep_awake"] == true).count(), 1);
    let on_the_state: Vec<_> = runs.iter().filter(|r| r["profile"] == "worst-case").collect();
    assert_eq!(on_the_state.len(), 3, "three rows answer on the state");
    assert!(runs.iter().filter(|r| r["profile"] != "worst-case").all(|r| r["profile"] == "smooth"));
    // Answered on the state, every tick's disturbance has a latency (the default profile
    // is held before the state goes out: latency 0 at every tick).
    for r in &on_the_state {
        assert!(r["disturbance_latency"]["p50_us"].as_f64().unwrap() > 0.0, "{r}");
    }
    // Event-driven without --rt is on one CPU unless the row says --no-pin.
    assert_eq!(runs.iter().filter(|r| r["pin"] == true).count(), 3);
    for r in runs.iter().filter(|r| r["rt"] == false) {
        let placed = if r["pin"] == true { "affinity" } else { "none" };
        assert_eq!(r["rt_granted"], format!("plant {placed}; controller {placed}"), "{r}");
    }
    for r in runs {
        assert_hard_rate_run(r, 300);
    }
    assert!(runs.iter().any(|r| r["record"] == true) && runs.iter().any(|r| r["rt"] == true));
    // The wake lateness of the realtime runs at the rate, against cyclictest's if it ran.
    let svg = std::fs::read_to_string(plots.join("hard-rate-1000hz.svg")).expect("the rate's picture");
    for label in ["loop, event", "loop, event --rt", "loop, event --rt --keep-awake", "loop, spin --rt"] {
        assert!(svg.lines().any(|l| l.trim() == label), "the picture has the curve {label:?}");
    }
    assert!(plots.join("hard-rate-1000hz.png").is_file());
    let cyclictest = runs.iter().any(|r| !r["cyclictest"].is_null());
    assert_eq!(svg.contains("cyclictest, same priority"), cyclictest, "cyclictest's curve where it ran");
}

/// `--host-only`: the stall profile and each rate's stalls over its budget, no loop run.
#[test]
fn bench_host_only_measures_the_host_and_runs_no_loop() {
    let _g = serial();
    let dir = scratch("bench_host_only_measures_the_host_and_runs_no_loop");
    let json = dir.join("bench.json");
    let out = supervisor(&[
        "bench",
        "--host-only",
        "--rates",
        "1000,2000",
        "--seconds",
        "0.3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["round_trip"].as_array().map(Vec::len), Some(0));
    let hr = &v["hard_rate"];
    assert_eq!(hr["runs"].as_array().map(Vec::len), Some(0));
    let at = hr["host_stalls_over_budget"].as_array().unwrap();
    assert_eq!(at.len(), 2);
    for (h, rate) in at.iter().zip([1000.0, 2000.0]) {
        keys(h, &["rate", "budget_us", "per_tick"], "host_stalls_over_budget");
        assert_eq!(h["rate"], rate);
        assert_eq!(h["budget_us"].as_f64(), Some(0.8e6 / rate), "the default budget, 0.8 T");
        let p = h["per_tick"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p), "{p}");
    }
    // A longer budget can only see fewer (or as many) stalls: per second, 1 kHz's 800 µs
    // budget counts a subset of 2 kHz's 400 µs one.
    let per_s = |h: &serde_json::Value| h["per_tick"].as_f64().unwrap() * h["rate"].as_f64().unwrap();
    assert!(per_s(&at[0]) <= per_s(&at[1]));
}

#[test]
fn bench_rejects_bad_input() {
    for (args, field) in [
        (vec!["bench", "--ticks", "0"], "--ticks"),
        (vec!["bench", "--rounds", "0"], "--rounds"),
        (vec!["bench", "--ticks", "3", "--rounds", "4"], "--ticks"),
        (vec!["bench", "--plots", "/etc/hostname"], "--plots"),
        (vec!["bench", "--plots", "/nonexistent-cmm/plots"], "--plots"),
        (vec!["bench", "--rates", "0"], "--rates"),
        (vec!["bench", "--seconds", "-1"], "--seconds"),
        (vec!["bench", "--host-only", "--skip-hard-rate"], "--skip-hard-rate"),
        (vec!["bench", "--netns", "--netns-delays-ms", "-1"], "--netns-delays-ms"),
        (vec!["bench", "--host-only", "--netns"], "--netns"),
    ] {
        let out = supervisor(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(field) && err.trim_end().lines().count() == 1, "{err}");
    }
    // A controller's certificate as the TLS row's run: refused before any row runs.
    let certs = support::certs::Certs::make(&scratch("bench_rejects_bad_input"), "127.0.0.1");
    let tls = certs.flags("lab", "cmm-controller");
    let out =
        supervisor(&[&["bench", "--skip-hard-rate"][..], &tls.iter().map(String::as_str).collect::<Vec<_>>()].concat());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--tls-cert") && err.contains("serverAuth") && err.trim_end().lines().count() == 1, "{err}");
}

/// `--netns`: the Zenoh loop across two network namespaces, one row per rate × delay,
/// each a complete run; an added delay shows in sense → actuate as twice itself at
/// least (it is added each way), or, past the budget, as every tick missed.
#[test]
fn bench_netns_rows_run_across_namespaces_with_and_without_delay() {
    if !support::root_or_skip("bench_netns_rows_run_across_namespaces_with_and_without_delay", "network namespaces") {
        return;
    }
    let _g = serial();
    let dir = scratch("bench_netns_rows_run_across_namespaces_with_and_without_delay");
    let json = dir.join("bench.json");
    let out = bench_leaving_nothing(
        "netns",
        &[
            "bench",
            "--ticks",
            "200",
            "--waits",
            "event",
            "--skip-hard-rate",
            "--netns",
            "--rates",
            "500",
            "--seconds",
            "1",
            "--netns-delays-ms",
            "0,0.3",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("zenoh across two network namespaces"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["netns"].as_array().expect("netns rows");
    assert_eq!(rows.len(), 2);
    for r in rows {
        keys(
            r,
            &["rate", "delay_ms", "ticks", "sense_to_actuate", "miss_rate", "disturbance_miss_rate", "fault"],
            "netns",
        );
        assert_eq!(r["ticks"], 500, "{r}");
        assert!(r["fault"].is_null(), "{r}");
    }
    let delayed = &rows[1];
    assert_eq!(delayed["delay_ms"], 0.3);
    let s = &delayed["sense_to_actuate"];
    assert!(
        s["count"] == 0 || s["p50_us"].as_f64().unwrap() >= 600.0,
        "0.3 ms each way adds at least 0.6 ms to the round trip: {delayed}"
    );
}
