//! `supervisor sim` end to end: outputs, bit-exact traces, and bad input.

mod support;

use common::config::ExperimentArgs;
use common::control::LawKind;
use common::trace::{self, TraceRow};
use support::{scratch, supervisor};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The trace CSV holds exactly the bits the loop computed: every column of every row
/// reads back to the same f64 as the in-process run of the same experiment.
#[test]
fn trace_reads_back_bit_identical_to_the_loop() {
    let dir = scratch("trace_reads_back_bit_identical_to_the_loop");
    for (law, profile) in [("robust", "smooth"), ("single-input", "belt"), ("multi-input", "random")] {
        let csv = dir.join(format!("{law}.csv"));
        let args = [
            "sim",
            "--controller",
            law,
            "--profile",
            profile,
            "--duration",
            "0.5",
            "--disturbance",
            "4",
            "--trace",
            csv.to_str().unwrap(),
        ];
        let out = supervisor(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        let (header, rows) = trace::read(&csv).unwrap();
        let kind: LawKind = serde_json::from_value(serde_json::json!(law)).unwrap();
        assert_eq!(header, trace::header(kind));
        let exp = ExperimentArgs {
            controller: Some(kind),
            duration: Some(0.5),
            disturbance: Some(4.0),
            profile: Some(serde_json::from_value(serde_json::json!(profile)).unwrap()),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let mut expected: Vec<TraceRow> = Vec::new();
        common::sim::run(&exp, |r| expected.push(*r));
        assert_eq!(rows.len(), expected.len());
        let n_s = kind.sliding_names().len();
        let n_e = kind.n_estimates();
        for (got, r) in rows.iter().zip(&expected) {
            let mut want = vec![r.tick as f64, r.t];
            let e = r.error();
            for v in [&r.q, &r.dq, &r.q_des, &e, &r.tau, &r.d] {
                want.extend(v.iter());
            }
            want.extend(r.s.iter().take(n_s));
            want.extend(r.estimates.iter().take(n_e));
            want.push(r.v);
            want.extend(r.from.values());
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(got), bits(&want), "row {}", r.tick);
        }
    }
}

#[test]
fn summary_json_has_the_run() {
    let dir = scratch("summary_json_has_the_run");
    let json = dir.join("s.json");
    let out = supervisor(&["sim", "--duration", "2", "--disturbance", "10", "--summary", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["experiment"]["disturbance"], 10.0);
    assert_eq!(v["experiment"]["phi"], 0.5, "φ = D / k_d by default");
    assert_eq!(v["tracking"]["ticks"], 2000);
    assert!(v["tracking"]["max_disturbance_norm"].as_f64().unwrap() <= 10.0);
    assert_eq!(v["tracking"]["estimates"].as_array().unwrap().len(), 10);
    // The derived geometry is reported: the CM splits the beam (l1 + l2 = L), and a9 = M + m.
    let g = &v["plant"]["geometry"];
    assert!((g["l1"].as_f64().unwrap() + g["l2"].as_f64().unwrap() - 1.5).abs() < 1e-12);
    assert_eq!(v["plant"]["a"][8], 300.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("rms") && stdout.contains("ahat10"), "{stdout}");
}

/// Bad input: one line naming the field, non-zero exit, no output written.
#[test]
fn bad_input_is_one_line_naming_the_field() {
    let dir = scratch("bad_input_is_one_line_naming_the_field");
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "rate = [\n").unwrap();
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "rate = 100\nrte = 5\n").unwrap();
    let bad_plant = dir.join("plant.toml");
    std::fs::write(&bad_plant, "[plant]\nbig_m = -200\n").unwrap();
    let trace = dir.join("never.csv");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--disturbance".into(), "-1".into()], "--disturbance"),
        (vec!["--rate".into(), "0".into()], "--rate"),
        (vec!["--rate".into(), "inf".into()], "--rate"),
        (vec!["--duration".into(), "NaN".into()], "--duration"),
        (vec!["--duration".into(), "0".into()], "--duration"),
        (vec!["--gamma".into(), "10,2,4,5,5,2,9,7,10,0".into()], "--gamma"),
        (vec!["--gamma".into(), "10,2,4,5,5,2,9,7,10,-1".into()], "--gamma"),
        (vec!["--gamma".into(), "1,2,3".into()], "--gamma"),
        (vec!["--kd".into(), "0".into()], "--kd"),
        (vec!["--lambda".into(), "-50".into()], "--lambda"),
        (vec!["--phi".into(), "-0.1".into()], "--phi"),
        (vec!["--initial-estimate".into(), "1,2".into()], "--initial-estimate"),
        (vec!["--initial-estimate".into(), "nan".into()], "--initial-estimate"),
        (vec!["--profile".into(), "gaussian".into()], "--profile"),
        (vec!["--controller".into(), "pid".into()], "--controller"),
        (vec!["--config".into(), malformed.display().to_string()], "--config"),
        (vec!["--config".into(), unknown.display().to_string()], "rte"),
        (vec!["--config".into(), dir.join("missing.toml").display().to_string()], "--config"),
        (vec!["--config".into(), bad_plant.display().to_string()], "plant.big_m"),
        (vec!["--summary".into(), "/nonexistent-dir/s.json".into()], "--summary"),
    ];
    for (args, field) in cases {
        let mut full = vec!["sim".to_owned()];
        full.extend(args.iter().cloned());
        full.extend(["--trace".to_owned(), trace.display().to_string()]);
        let refs: Vec<&str> = full.iter().map(String::as_str).collect();
        let out = supervisor(&refs);
        let err = stderr(&out);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: not one line:\n{err}");
        assert!(err.contains(field), "{args:?}: message does not name {field}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: something ran");
        assert!(!trace.exists(), "{args:?}: an output was written");
    }
}

/// `sim` says what the plant's policy did without any scripted fault: with a force
/// limit below the law's forces controls are rejected (each a miss too), the tenth
/// consecutive miss enters the safe state, and both the printed line and the summary
/// say so; a run where the policy does nothing prints no policy line and counts zeros.
#[test]
fn sim_reports_what_the_policy_did_unscripted() {
    let dir = scratch("sim_reports_what_the_policy_did_unscripted");
    let json = dir.join("s.json");
    let out = supervisor(&["sim", "--max-force", "1000", "--duration", "2", "--summary", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let p = support::summary(&json).misses;
    assert!(p.rejected_controls > 0, "{p:?}");
    assert!(p.control >= p.rejected_controls, "a rejected control is a miss: {p:?}");
    let first = p.first_miss_tick.expect("a first miss");
    assert_eq!(p.first_rejected_tick, Some(first), "the rejections are the misses here: {p:?}");
    // The 10th consecutive miss (--miss-limit 10) enters it; the next state is the first
    // published in it (as the live plant flags it).
    assert_eq!(p.first_safe_state_tick, Some(first + 10), "{p:?}");
    assert!(p.safe_state_entries >= 1, "{p:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.starts_with("plant policy")).expect("a policy line");
    assert!(line.contains(&format!("{} rejected controls", p.rejected_controls)), "{line}");

    let out = supervisor(&["sim", "--duration", "1", "--summary", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(support::summary(&json).misses, common::summary::Policy::default());
    assert!(!String::from_utf8_lossy(&out.stdout).contains("plant policy"));
}

/// A duration that would run for days is refused before anything starts, in `sim` and
/// live alike.
#[test]
fn a_run_of_days_is_refused_in_one_line() {
    for args in [&["sim", "--duration", "1e15"][..], &["--duration", "1e6"]] {
        let out = supervisor(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = stderr(&out);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.starts_with("error: invalid --duration"), "{err}");
    }
}

/// `supervisor figure convergence` draws the docs' convergence figure from its three
/// `sim` runs, as SVG and PNG, with a legend naming each run and the test's bound; an
/// output in a missing directory is refused in one line and nothing is written.
#[test]
fn the_convergence_figure_is_drawn_from_its_runs() {
    let dir = scratch("the_convergence_figure_is_drawn_from_its_runs");
    let svg = dir.join("convergence.svg");
    let out = supervisor(&["figure", "convergence", "--out", svg.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    for legend in ["gains paper (1 kHz)", "gains excitation (1 kHz)", "gains excitation --rate 4000", "3 %"] {
        assert!(text.contains(legend), "the legend names {legend}");
    }
    for colour in ["#C0392B", "#2471A3", "#27AE60"] {
        let lines = text.lines().filter(|l| l.contains("<polyline") && l.contains(&format!("stroke=\"{colour}\"")));
        assert!(lines.count() >= 2, "the series drawn in {colour} and its legend mark");
    }
    let png = std::fs::read(dir.join("convergence.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let bad = dir.join("missing").join("c.svg");
    let out = supervisor(&["figure", "convergence", "--out", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&out.stderr).trim().lines().count(), 1);
    assert!(!bad.exists());
}
