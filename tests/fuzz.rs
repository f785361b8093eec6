//! The input surface fuzzed: random command lines (known and unknown flags, values of
//! every type, unicode, huge and tiny numbers) and random experiment TOML files, each
//! run through the real `supervisor sim`. Every case ends in time with exit 0 (ran),
//! 9 (the experiment diverged: a result) or 2 (refused: one line, naming what); never a
//! panic or a signal; a refused run leaves none of its output files, a run that ran
//! leaves all of them, and nothing else appears beside them.
//!
//! Then the network surface of a run over Zenoh (on loopback, without TLS: the peer is
//! let in): random bytes on both of its TCP ports, before and during a lockstep run,
//! leave the run equal to `sim`; right-sized samples with random contents on every key
//! of the run end it with one of its exit codes or not at all, never a panic, and
//! nothing the plant applied is something its validation rejects.

mod support;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use support::{command, free_port, scratch, serial, sim_trace, waiting_for_a_controller};

/// Longest a case may take (the grids below keep every valid run to a few thousand ticks).
const BOUND: Duration = Duration::from_secs(60);

/// Experiment and sim flags whose values are free (duration, rate and substeps are drawn
/// from small pools so that a valid run stays short).
const FLAGS: &[&str] = &[
    "--controller",
    "--disturbance",
    "--profile",
    "--seed",
    "--initial-estimate",
    "--start",
    "--trajectory",
    "--lambda",
    "--kd",
    "--gamma",
    "--phi",
    "--k",
    "--belt-hardening",
    "--projection",
    "--lose-controls",
    "--lose-disturbances",
    "--miss-limit",
    "--max-force",
    // Not flags of sim.
    "--frobnicate",
    "-x",
    "--Duration",
    "---controller",
    "\u{2014}controller",
    "--clock",
];

/// Values of every kind: valid ones of each flag, numbers at the edges, lists, unicode.
const VALUES: &[&str] = &[
    "",
    "0",
    "-0",
    "1",
    "-1",
    "0.5",
    "10",
    "1e308",
    "-1e308",
    "1e-308",
    "5e-324",
    "1e400",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "18446744073709551615",
    "18446744073709551616",
    "-9223372036854775809",
    "0x10",
    "1_000",
    " 1",
    "1 ",
    "1,2,3",
    "1,,2",
    "1,2",
    ",",
    "10,2,4,5,5,2,9,7,10,11",
    "1,2,3,4,5,6,7,8,9,10,11",
    "0..10",
    "5..3",
    "3..3",
    "0..18446744073709551615",
    "true",
    "robust",
    "multi-input",
    "single-input",
    "smooth",
    "worst-case",
    "belt",
    "random",
    "paper",
    "exciting",
    "sin-squared",
    "rest",
    "on-trajectory",
    "θ",
    "💥",
    "\u{202e}evil",
    "a\nb",
    "\t",
    "--",
    "-",
    "=",
    "lockstep",
];

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(VALUES).prop_map(str::to_owned),
        1 => "\\PC{0,12}",
        1 => any::<f64>().prop_map(|v| v.to_string()),
        1 => any::<i64>().prop_map(|v| v.to_string()),
    ]
}

/// Flags with values they accept (so that about half the cases run, and the runs cover
/// every law, profile, trajectory and preset).
const VALID: &[(&str, &[&str])] = &[
    ("--controller", &["multi-input", "robust", "single-input", "pd", "computed-torque"]),
    ("--disturbance", &["0", "3", "10"]),
    ("--profile", &["smooth", "worst-case", "belt", "random", "axis", "friction", "aligned"]),
    ("--seed", &["0", "7", "18446744073709551615"]),
    ("--initial-estimate", &["0.5", "1", "0"]),
    ("--start", &["rest", "on-trajectory"]),
    ("--trajectory", &["paper", "exciting", "sin-squared"]),
    ("--lambda", &["1", "50"]),
    ("--kd", &["20", "1,2,3"]),
    ("--gamma", &["10,2,4,5,5,2,9,7,10,11", "1000"]),
    ("--phi", &["0", "0.5"]),
    ("--k", &["5000"]),
    ("--belt-hardening", &["0", "100"]),
    ("--gains", &["paper", "excitation"]),
    ("--leakage", &["none", "sigma", "e"]),
    ("--sigma", &["0", "0.01", "1"]),
    ("--encoder-resolution", &["0", "1e-5"]),
    ("--noise-q", &["0", "1e-4"]),
    ("--noise-ddq", &["0.1"]),
    ("--measurement", &["full", "position"]),
    ("--observer-bandwidth", &["300", "1000"]),
    ("--delay-ticks", &["0", "3"]),
    ("--miss-rate", &["0", "0.1"]),
    ("--lose-controls", &["0..10", "5"]),
    ("--lose-disturbances", &["3"]),
    ("--miss-limit", &["1", "10"]),
    ("--max-force", &["1e7", "1e3"]),
];

fn valid_pair() -> impl Strategy<Value = Vec<String>> {
    prop::sample::select(VALID)
        .prop_flat_map(|(f, vs)| prop::sample::select(vs).prop_map(move |v| vec![f.to_owned(), v.to_owned()]))
}

fn flag_pair() -> impl Strategy<Value = Vec<String>> {
    prop_oneof![
        12 => valid_pair(),
        2 => Just(vec!["--projection".to_owned()]),
        4 => (prop::sample::select(FLAGS), value()).prop_map(|(f, v)| vec![f.to_owned(), v]),
        1 => (prop::sample::select(FLAGS), value()).prop_map(|(f, v)| vec![format!("{f}={v}")]),
        1 => prop::sample::select(FLAGS).prop_map(|f| vec![f.to_owned()]),
        1 => value().prop_map(|v| vec![v]),
    ]
}

/// Duration, rate and substeps from pools of small valid and of invalid values.
fn bounded() -> impl Strategy<Value = Vec<String>> {
    let pool = |valid: &'static [&'static str], invalid: &'static [&'static str]| prop_oneof![6 => prop::sample::select(valid), 1 => prop::sample::select(invalid)];
    let duration = pool(&["0.01", "0.05", "0.2"], &["0", "-1", "NaN", "1e400", "abc", "0.0001"]);
    let rate = pool(&["100", "1000", "20000", "10"], &["0", "1e7", "-5", "x"]);
    let substeps = pool(&["1", "3"], &["0", "100000", "x", "-1"]);
    (duration, rate, substeps)
        .prop_map(|(d, r, s)| ["--duration", d, "--rate", r, "--substeps", s].iter().map(|x| x.to_string()).collect())
}

/// Which outputs a case asks for; some point where nothing can be written.
#[derive(Debug, Clone, Copy)]
struct Outputs {
    trace: bool,
    summary: bool,
    record: bool,
    unwritable: bool,
}

fn outputs() -> impl Strategy<Value = Outputs> {
    (any::<bool>(), any::<bool>(), prop::bool::weighted(0.2), prop::bool::weighted(0.1))
        .prop_map(|(trace, summary, record, unwritable)| Outputs { trace, summary, record, unwritable })
}

/// Runs `supervisor sim <args>` with the outputs in `dir` and checks the outcome.
fn check_case(dir: &Path, args: &[String], o: Outputs) -> Result<(), TestCaseError> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let base = if o.unwritable { dir.join("missing-dir") } else { dir.to_path_buf() };
    let mut wanted = Vec::new();
    let mut cmd = command("supervisor");
    cmd.arg("sim").args(args);
    for (on, flag, name) in
        [(o.trace, "--trace", "run.csv"), (o.summary, "--summary", "run.json"), (o.record, "--record", "run.rrd")]
    {
        if on {
            cmd.arg(flag).arg(base.join(name));
            wanted.push(base.join(name));
        }
    }
    let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if started.elapsed() > BOUND {
            let _ = child.kill();
            let _ = child.wait();
            return Err(TestCaseError::fail(format!("hung past {BOUND:?}: {args:?}")));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    let code = status.code();
    prop_assert!(matches!(code, Some(0 | 2 | 9)), "exit {:?} for {:?}:\n{}", status, args, err);
    let left: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| !wanted.contains(p))
        .map(|p| p.display().to_string())
        .collect();
    prop_assert!(left.is_empty(), "files nobody asked for: {:?} ({:?})", left, args);
    if code == Some(2) {
        prop_assert_eq!(err.trim_end().lines().count(), 1, "one line for {:?}:\n{}", args, err);
        prop_assert!(err.starts_with("error: "), "{}", err);
        for p in &wanted {
            prop_assert!(!p.exists(), "{} left by a refused run {:?}", p.display(), args);
        }
    } else {
        prop_assert!(!o.unwritable || wanted.is_empty(), "an unwritable output was accepted: {:?}", args);
        for p in &wanted {
            prop_assert!(
                p.metadata().map(|m| m.len() > 0).unwrap_or(false),
                "{} missing after {:?}",
                p.display(),
                args
            );
        }
        if o.summary {
            let text = std::fs::read_to_string(base.join("run.json")).unwrap();
            prop_assert!(serde_json::from_str::<serde_json::Value>(&text).is_ok(), "summary is JSON");
        }
    }
    Ok(())
}

/// A TOML value of any type, valid or not for the key it lands on.
fn toml_value() -> impl Strategy<Value = String> {
    let float = any::<f64>().prop_map(|v| {
        if v.is_nan() {
            "nan".to_owned()
        } else if v.is_infinite() {
            if v > 0.0 { "inf" } else { "-inf" }.to_owned()
        } else {
            format!("{v:?}")
        }
    });
    let leaf = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        float,
        any::<bool>().prop_map(|v| v.to_string()),
        prop::sample::select(VALUES).prop_map(|s| format!("{s:?}")),
        "\\PC{0,8}".prop_map(|s| format!("{s:?}")),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..11).prop_map(|v| format!("[{}]", v.join(", "))),
            prop::collection::vec(inner, 0..3).prop_map(|v| {
                let fields: Vec<String> = v.iter().enumerate().map(|(i, x)| format!("f{i} = {x}")).collect();
                format!("{{ {} }}", fields.join(", "))
            }),
        ]
    })
}

const TOML_KEYS: &[&str] = &[
    "controller",
    "disturbance",
    "profile",
    "seed",
    "duration",
    "rate",
    "substeps",
    "initial_estimate",
    "start",
    "trajectory",
    "lambda",
    "kd",
    "gamma",
    "phi",
    "k",
    "belt_hardening",
    "projection",
    "leakage",
    "sigma",
    "gains",
    "nonsense",
    "initial-estimate",
    "Rate",
];

/// A key with a value of the right type (quoted for strings, arrays for lists).
fn valid_toml_line() -> impl Strategy<Value = String> {
    valid_pair().prop_map(|kv| {
        let key = kv[0].trim_start_matches("--").replace('-', "_");
        let v = &kv[1];
        let value = if v.parse::<f64>().is_ok() && !matches!(key.as_str(), "initial_estimate" | "lose_controls") {
            if matches!(key.as_str(), "kd" | "gamma") {
                format!("[{v}]")
            } else {
                v.to_owned()
            }
        } else if v.contains(',') {
            format!("[{v}]")
        } else {
            format!("{v:?}")
        };
        format!("{key} = {value}")
    })
}

fn toml_text() -> impl Strategy<Value = String> {
    let wild = (prop::sample::select(TOML_KEYS), toml_value()).prop_map(|(k, v)| format!("{k} = {v}"));
    let line = prop_oneof![3 => valid_toml_line(), 1 => wild];
    let garbage =
        prop::sample::select(&["[plant]", "[plant]\nmass = 1", "= 3", "[[x]]", "rate = ", "\u{feff}", "#"][..]);
    (prop::collection::vec(line, 0..5), prop::option::weighted(0.15, garbage)).prop_map(|(lines, g)| {
        let mut text = lines.join("\n");
        if let Some(g) = g {
            text.push('\n');
            text.push_str(g);
        }
        text
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_command_lines_run_or_are_refused_in_one_line(
        pairs in prop::collection::vec(flag_pair(), 0..4),
        bounded in bounded(),
        o in outputs(),
    ) {
        let dir = scratch("random_command_lines_run_or_are_refused_in_one_line");
        let mut args: Vec<String> = bounded;
        args.extend(pairs.into_iter().flatten());
        check_case(&dir, &args, o)?;
    }

    #[test]
    fn random_experiment_files_run_or_are_refused_in_one_line(text in toml_text(), o in outputs()) {
        let dir = scratch("random_experiment_files_run_or_are_refused_in_one_line");
        let config = std::env::temp_dir().join(format!("cmm-fuzz-{}.toml", std::process::id()));
        std::fs::write(&config, &text).unwrap();
        // The CLI keeps the run short whatever the file says (flags win over the file).
        let args: Vec<String> = ["--config", config.to_str().unwrap(), "--duration", "0.02", "--rate", "1000", "--substeps", "1"]
            .iter().map(|s| s.to_string()).collect();
        let r = check_case(&dir, &args, o);
        let _ = std::fs::remove_file(&config);
        r.map_err(|e| TestCaseError::fail(format!("{e}\nTOML:\n{text}")))?;
    }
}

/// A lockstep run over Zenoh on loopback waiting for a controller on another "host":
/// the supervisor, its two ports and the trace it writes.
fn waiting_run(dir: &Path, run_id: &str, exp: &[&str]) -> (std::process::Child, u16, std::path::PathBuf) {
    let port = free_port("127.0.0.1");
    let (csv, sum) = (dir.join(format!("{run_id}.csv")), dir.join(format!("{run_id}.json")));
    let sup =
        waiting_for_a_controller(command("supervisor"), run_id, &format!("tcp/127.0.0.1:{port}"), exp, &csv, &sum);
    (sup, port, csv)
}

/// Writes `bytes` to 127.0.0.1:`port` on a new connection (retried while the port is not
/// listening yet), reads what comes back for a moment, closes.
fn throw_at(port: u16, bytes: &[u8]) {
    use std::io::{Read, Write};
    let until = Instant::now() + Duration::from_secs(20);
    let mut s = loop {
        match std::net::TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => break s,
            Err(e) if Instant::now() > until => panic!("port {port} never listened: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    let _ = s.write_all(bytes);
    let _ = s.set_read_timeout(Some(Duration::from_millis(20)));
    let _ = s.read(&mut [0u8; 256]);
}

fn joined_controller(port: u16, run_id: &str) -> std::process::Child {
    command("controller")
        .args(["--transport", "zenoh", "--connect", &format!("tcp/127.0.0.1:{port}"), "--run-id", run_id])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The supervisor's and controller's stderr, once both ended; the supervisor's status.
fn ended(sup: std::process::Child, ctl: std::process::Child) -> (std::process::ExitStatus, String) {
    let out = sup.wait_with_output().unwrap();
    let mut ctl = ctl;
    let _ = ctl.kill();
    let ctl = ctl.wait_with_output().unwrap();
    let err = format!("{}{}", String::from_utf8_lossy(&out.stderr), String::from_utf8_lossy(&ctl.stderr));
    (out.status, err)
}

const RUN: [&str; 4] = ["--disturbance", "10", "--duration", "3"];

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_on_the_ports_of_a_zenoh_run_change_nothing(
        before in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..4096), 1..6),
        during in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..4096), 1..6),
    ) {
        let _g = serial();
        let dir = scratch("random_bytes_on_the_ports_of_a_zenoh_run_change_nothing");
        let (sup, port, csv) = waiting_run(&dir, "tf-bytes", &RUN);
        for (i, b) in before.iter().enumerate() {
            throw_at(port + (i % 2) as u16, b);
        }
        let ctl = joined_controller(port, "tf-bytes");
        for (i, b) in during.iter().enumerate() {
            throw_at(port + (i % 2) as u16, b);
        }
        let (status, err) = ended(sup, ctl);
        prop_assert!(status.success(), "{err}");
        prop_assert!(!err.contains("panicked"), "{err}");
        prop_assert!(std::fs::read(&csv).unwrap() == sim_trace(&dir, "bytes", &RUN), "the run differs from sim: {err}");
    }
}

/// Right-sized samples with random contents on every key, from a peer the run lets in
/// (no TLS, loopback), throughout a lockstep run: it ends with one of its own exit codes
/// and an error line (or runs to its end), no process panics or dies of a signal, and
/// every force and disturbance the plant applied is one its validation accepts (finite,
/// within --max-force and D). (What such a peer can do to a run is why a run that other
/// hosts reach needs TLS or `--insecure`.)
#[test]
fn random_samples_from_a_peer_let_in_are_applied_only_when_valid() {
    let _g = serial();
    let dir = scratch("random_samples_from_a_peer_let_in_are_applied_only_when_valid");
    for case in 0..3 {
        let run_id = format!("tf-samples-{case}");
        let (sup, port, csv) = waiting_run(&dir, &run_id, &RUN);
        let intruder = command("intruder")
            .args(["--run-id", &run_id, "--random", "--seconds", "10"])
            .args(["--connect", &format!("tcp/127.0.0.1:{port}"), "--connect", &format!("tcp/127.0.0.1:{}", port + 1)])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_secs(4)); // its spec request times out, then it publishes
        let ctl = joined_controller(port, &run_id);
        let (status, err) = ended(sup, ctl);
        let intruder = intruder.wait_with_output().unwrap();
        assert!(intruder.status.success(), "intruder: {}", String::from_utf8_lossy(&intruder.stderr));
        let code = status.code().unwrap_or_else(|| panic!("the supervisor died of a signal: {status:?}\n{err}"));
        // A forged state or sample the bus cannot take is an error of the bus (1), one
        // the plant or controller cannot take ends them (3, 4), silence is a hang (5, 6).
        assert!([0, 1, 3, 4, 5, 6, 9, 10].contains(&code), "exit {code}: {err}");
        assert!(code == 0 || err.lines().any(|l| l.starts_with("error: ")), "exit {code} without a word: {err}");
        assert!(!err.contains("panicked"), "{err}");
        eprintln!("random samples, case {case}: exit {code}; {}", err.lines().last().unwrap_or_default());
        if !csv.exists() {
            continue;
        }
        let (header, rows) = common::trace::read(&csv).unwrap();
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let (tau, d) = ([col("tau1"), col("tau2"), col("tau3")], [col("d1"), col("d2"), col("d3")]);
        let max_force = common::options::DEFAULTS.max_force;
        for r in &rows {
            assert!(
                tau.iter().all(|&i| r[i].is_finite() && r[i].abs() <= max_force),
                "a force the plant rejects: {r:?}"
            );
            let norm = d.iter().map(|&i| r[i] * r[i]).sum::<f64>().sqrt();
            assert!(norm <= 10.0 * (1.0 + 1e-9), "a disturbance beyond D = 10: {r:?}");
        }
    }
}
