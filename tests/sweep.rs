//! `supervisor sweep`: every row is the `sim` run of its combination (same figures, bit
//! for bit), divergence is reported per row, and a bad grid is refused in one line with
//! nothing run or written.

mod support;

use support::{json, scratch, supervisor};

/// A PNG plot: decodes, 900 × 560 RGB, and is a drawing (not one colour).
fn assert_png(path: &std::path::Path) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).expect("PNG written")));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut pixels = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut pixels).expect("decodes");
    assert_eq!((info.width, info.height, info.color_type), (900, 560, png::ColorType::Rgb), "{}", path.display());
    let distinct: std::collections::BTreeSet<&[u8]> = pixels.chunks(3).collect();
    assert!(distinct.len() > 10, "{}: {} colours", path.display(), distinct.len());
}

#[test]
fn every_row_is_the_sim_run_of_its_combination() {
    let dir = scratch("every_row_is_the_sim_run_of_its_combination");
    let out = dir.join("grid");
    let run = supervisor(&[
        "sweep",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "3",
        "--vary",
        "disturbance=0,10",
        "--vary",
        "controller=multi-input,robust",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let rows = json(&out.join("sweep.json"));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "a header and a line per run");
    assert!(csv.starts_with("disturbance,controller,ticks,"));
    // A plot per metric against the numeric flag (not the law), one line per law.
    for metric in ["rms_x", "rms_theta", "rms_x3", "estimate_error"] {
        let svg = std::fs::read_to_string(out.join(format!("{metric}-vs-disturbance.svg"))).unwrap();
        assert!(svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{metric}");
        assert!(svg.contains("controller=multi-input") && svg.contains("controller=robust"), "{metric}: legend");
        assert!(!out.join(format!("{metric}-vs-controller.svg")).exists());
        assert_png(&out.join(format!("{metric}-vs-disturbance.png")));
    }
    for (row, (d, law)) in
        rows.iter().zip([("0", "multi-input"), ("0", "robust"), ("10", "multi-input"), ("10", "robust")])
    {
        assert_eq!(row["values"], serde_json::json!([["disturbance", d], ["controller", law]]));
        let summary = dir.join(format!("{d}-{law}.json"));
        let sim = supervisor(&[
            "sim",
            "--duration",
            "3",
            "--disturbance",
            d,
            "--controller",
            law,
            "--summary",
            summary.to_str().unwrap(),
        ]);
        assert!(sim.status.success());
        let t = &json(&summary)["tracking"];
        assert_eq!(row["rms_error"], t["rms_error"], "{d} {law}");
        assert_eq!(row["max_tau"], t["max_abs_tau"], "{d} {law}");
        assert_eq!(row["v_max_rise"], t["lyapunov_max_rise"], "{d} {law}");
        assert_eq!(row["policy"], json(&summary)["misses"], "what the policy did, {d} {law}");
        assert_eq!(row["ticks"], 3000);
        assert!(row["diverged"].is_null());
    }
}

#[test]
fn a_run_that_diverges_says_so_in_its_row() {
    let dir = scratch("a_run_that_diverges_says_so_in_its_row");
    let out = dir.join("grid");
    let run = supervisor(&[
        "sweep",
        "--out",
        out.to_str().unwrap(),
        "--controller",
        "multi-input",
        "--duration",
        "5",
        "--vary",
        "rate=10,100,1000",
    ]);
    assert!(run.status.success(), "a diverged run is a result, not a failure of the sweep");
    let rows = json(&out.join("sweep.json"));
    let (slow, fast) = (&rows[0], &rows[2]);
    let k = slow["diverged"][0].as_u64().expect("10 Hz diverges with the paper's gains");
    assert!(k < 50 && slow["ticks"].as_u64().unwrap() == k);
    assert!(fast["diverged"].is_null() && fast["ticks"] == 5000);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with(&format!("10,{k},{k},")), "{csv}");
    assert!(String::from_utf8_lossy(&run.stdout).contains(&format!("at tick {k}")));
    // 10 .. 1000 Hz spans two decades: a log axis.
    let svg = std::fs::read_to_string(out.join("estimate_error-vs-rate.svg")).unwrap();
    assert!(svg.contains("rate (log)"), "a log rate axis");
}

#[test]
fn a_bad_grid_is_refused_in_one_line_before_anything_runs() {
    let dir = scratch("a_bad_grid_is_refused_in_one_line_before_anything_runs");
    let out = dir.join("grid");
    for (vary, field) in [
        (vec!["nope=1,2"], "--vary"),
        (vec!["rate=0,1000"], "--rate"),
        (vec!["rate=1..10:1"], "--vary"),
        (vec!["disturbance=1,,2"], "--vary"),
        (vec!["controller=nonsense"], "--vary"),
        (vec!["rate=1..2:200", "disturbance=0..1:100"], "--vary"),
        (vec!["rate=10,20", "rate=30"], "--vary"),
    ] {
        let mut args = vec!["sweep", "--out", out.to_str().unwrap()];
        for v in &vary {
            args.extend(["--vary", v]);
        }
        let run = supervisor(&args);
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{vary:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(field), "{vary:?}: {err}");
        assert!(!out.exists(), "{vary:?}: the output directory was created");
    }
    // Live options: only with --live, valid, and not the per-run outputs.
    for (extra, field) in [
        (vec!["--clock", "lockstep"], "--clock"),
        (vec!["--rt"], "--rt"),
        (vec!["--live", "--budget", "2"], "--budget"),
        (vec!["--live", "--run-id", "x"], "--run-id"),
        (vec!["--live", "--histograms", "h"], "--histograms"),
    ] {
        let mut args = vec!["sweep", "--out", out.to_str().unwrap(), "--vary", "disturbance=0,1"];
        args.extend(&extra);
        let run = supervisor(&args);
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{extra:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(field), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?}: the output directory was created");
    }
}

/// A `--live --clock lockstep` sweep runs the real loop deterministically: every row
/// equals the row of the `sim` sweep of the same grid (lockstep = sim, byte for byte).
/// At 20 kHz, a rate this machine cannot keep in realtime: a run that did not get
/// `--clock lockstep` would miss deadlines and differ.
#[test]
fn a_lockstep_live_sweep_equals_the_sim_sweep() {
    let _g = support::serial();
    let dir = scratch("a_lockstep_live_sweep_equals_the_sim_sweep");
    let grid = [
        "--rate",
        "20000",
        "--duration",
        "0.3",
        "--vary",
        "disturbance=0,10",
        "--vary",
        "controller=multi-input,robust",
    ];
    let (sim, live) = (dir.join("sim"), dir.join("live"));
    let run = supervisor(&[&["sweep", "--out", sim.to_str().unwrap()], &grid[..]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let run =
        supervisor(&[&["sweep", "--live", "--clock", "lockstep", "--out", live.to_str().unwrap()], &grid[..]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (a, b) = (json(&sim.join("sweep.json")), json(&live.join("sweep.json")));
    let (a, b) = (a.as_array().unwrap(), b.as_array().unwrap());
    assert_eq!(a.len(), 4);
    for (x, y) in a.iter().zip(b) {
        for k in ["values", "ticks", "rms_error", "max_error", "max_tau", "estimate_error", "v_max_rise", "diverged"] {
            assert_eq!(x[k], y[k], "{k} of {}", x["values"]);
        }
        assert_eq!(y["policy"]["control"], 0, "lockstep has no deadline: {y}");
        assert_eq!(x["policy"], y["policy"], "the same policy record: {y}");
        assert_eq!(y["live"]["lost_ticks"], 0, "{y}");
    }
}

/// `--live`: each combination runs as a real live loop, one at a time; the rows carry the
/// loop's misses and latency percentiles next to the tracking figures, and nothing of
/// the runs is left behind.
#[test]
fn a_live_sweep_runs_the_real_loop_once_per_combination() {
    let _g = support::serial();
    let dir = scratch("a_live_sweep_runs_the_real_loop_once_per_combination");
    let out = dir.join("grid");
    let run = supervisor(&[
        "sweep",
        "--live",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "1.5",
        "--vary",
        "disturbance=0,10",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let rows = json(&out.join("sweep.json"));
    for (row, d) in rows.as_array().unwrap().iter().zip([0.0, 10.0]) {
        assert_eq!(row["ticks"], 1500, "{row}");
        assert!(row["rms_error"][0].as_f64().is_some_and(|v| v.is_finite() && v > 0.0), "{row}");
        let live = &row["live"];
        assert!(row["policy"]["control"].as_u64().is_some() && live["fault"].is_null(), "{row}");
        assert_eq!(live["lost_ticks"], 0, "{row}");
        let s2a = live["sense_to_actuate_us"].as_array().unwrap();
        assert!(s2a[0].as_f64().unwrap() > 0.0 && s2a[1].as_f64().unwrap() >= s2a[0].as_f64().unwrap());
        let dl = live["disturbance_latency_us"][0].as_f64().unwrap();
        assert_eq!(dl > 0.0, d > 0.0, "a disturbance latency only with D > 0: {row}");
    }
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(
        "misses,disturbance_misses,rejected_controls,rejected_disturbances,safe_state_entries,\
             first_safe_state_tick,lost_ticks,s2a_p50_us,s2a_p99_us,d_p50_us,d_p99_us,fault"
    ));
    let left: Vec<_> = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("cmm-sweep-"))
        .collect();
    assert!(left.is_empty(), "scratch directories left: {left:?}");
    // The runs' ids are sweep<pid>-<i>: none of their shared memory may remain.
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!("cmm_{}_sweep", common::os::user_dir::uid())))
        .collect();
    assert!(shm.is_empty(), "{shm:?}");
}

/// A `[sweep]` table in the experiment file is the same grid as the `--vary` flags.
#[test]
fn a_sweep_table_in_the_config_is_the_same_grid_as_vary() {
    let dir = scratch("a_sweep_table_in_the_config_is_the_same_grid_as_vary");
    let config = dir.join("exp.toml");
    std::fs::write(&config, "duration = 2.0\n[sweep]\ndisturbance = [0, 10]\nkd = [20, [10, 20, 30]]\n").unwrap();
    let (a, b) = (dir.join("a"), dir.join("b"));
    let table = supervisor(&["sweep", "--out", a.to_str().unwrap(), "--config", config.to_str().unwrap()]);
    assert!(table.status.success(), "{}", String::from_utf8_lossy(&table.stderr));
    let flags = supervisor(&[
        "sweep",
        "--out",
        b.to_str().unwrap(),
        "--duration",
        "2",
        "--vary",
        "disturbance=0,10",
        "--vary",
        "kd=20,10/20/30",
    ]);
    assert!(flags.status.success(), "{}", String::from_utf8_lossy(&flags.stderr));
    let (ra, rb) = (json(&a.join("sweep.json")), json(&b.join("sweep.json")));
    assert_eq!(ra.as_array().unwrap().len(), 4);
    assert_eq!(ra, rb);
}
