//! The `--summary FILE.json` of every run, `sim` and live: one definition, written by the
//! supervisor and read back by `bench`, `sweep`, `bench --netns` and the tests. Every
//! struct here refuses unknown fields and every field is required (an absent value is an
//! explicit `null`: `Option`s are read with `Option::deserialize`, not serde's default
//! of `None`), so a renamed or missing field fails to read instead of reading as a
//! default. [`SCHEMA`] changes whenever a field does. (The nested `experiment` and
//! `live` are the spec's own types, whose few defaulted fields keep old specs readable.)

use serde::{Deserialize, Serialize};

use crate::config::Experiment;
use crate::error::Error;
use crate::metrics::TrackingSummary;
use crate::model::Geometry;
use crate::options::LiveOptions;

/// The summary's schema version; a reader of another version refuses the file.
pub const SCHEMA: u32 = 7;

/// Ticks `start..end` (half-open).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TickRange {
    /// First tick.
    pub start: u64,
    /// One past the last.
    pub end: u64,
}

/// Which loop ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// `supervisor sim`.
    Sim,
    /// The live loop.
    Live,
}

/// The derived geometry and the true parameters (Table I leaves l1, l2, I_CM out).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantReport {
    /// l1, l2, I_CM.
    pub geometry: Geometry,
    /// The true parameter vector `a`.
    pub a: Vec<f64>,
}

/// What the plant's policy did (`common::plant_policy`), in `sim` and live alike.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Policy {
    /// Control deadline misses (a rejected control is one too).
    pub control: u64,
    /// Disturbance deadline misses.
    pub disturbance: u64,
    /// Longest run of consecutive control misses.
    pub longest_run: u64,
    /// Ticks started more than a period late.
    pub overruns: u64,
    /// Entries into the safe state.
    pub safe_state_entries: u64,
    /// First tick with a control or disturbance miss.
    #[serde(deserialize_with = "Option::deserialize")]
    pub first_miss_tick: Option<u64>,
    /// First state published in the safe state (the tick after the one whose close
    /// entered it).
    #[serde(deserialize_with = "Option::deserialize")]
    pub first_safe_state_tick: Option<u64>,
    /// Tick of the last control applied before the first safe state.
    #[serde(deserialize_with = "Option::deserialize")]
    pub last_control_before_safe_state: Option<u64>,
    /// Controls rejected (non-finite or beyond `--max-force`).
    pub rejected_controls: u64,
    /// First tick whose control was rejected.
    #[serde(deserialize_with = "Option::deserialize")]
    pub first_rejected_tick: Option<u64>,
    /// Disturbances rejected (non-finite or beyond the bound D).
    pub rejected_disturbances: u64,
    /// States that did not follow the newest one (dropped; live only).
    pub out_of_order_states: u64,
    /// Controller restarts (live only).
    pub controller_restarts: u32,
}

/// Builds [`Policy`] from what the plant's policy reports tick by tick (`sim`; the live
/// ledger reads the same from the plant's states).
#[derive(Debug, Clone, Default)]
pub struct PolicyWatch {
    report: Policy,
    safe: bool,
    last_applied: Option<u64>,
}

impl PolicyWatch {
    /// Tick `k` closed with `counters`, in the safe state or not, having applied the
    /// control of `applied_tick` (`u64::MAX`: none).
    pub fn observe(&mut self, k: u64, counters: &crate::plant_policy::Counters, safe: bool, applied_tick: u64) {
        let r = &mut self.report;
        if counters.misses + counters.disturbance_misses > r.control + r.disturbance {
            r.first_miss_tick.get_or_insert(k);
        }
        if counters.rejected > r.rejected_controls {
            r.first_rejected_tick.get_or_insert(k);
        }
        if safe && !self.safe {
            r.safe_state_entries += 1;
            if r.first_safe_state_tick.is_none() {
                // The first state published in it is the next one, as the live ledger
                // reads it off the plant's flags.
                r.first_safe_state_tick = Some(k + 1);
                r.last_control_before_safe_state = self.last_applied;
            }
        }
        self.safe = safe;
        if applied_tick != u64::MAX {
            self.last_applied = Some(applied_tick);
        }
        r.control = counters.misses;
        r.disturbance = counters.disturbance_misses;
        r.longest_run = counters.longest_miss_run;
        r.overruns = counters.overruns;
        r.rejected_controls = counters.rejected;
        r.rejected_disturbances = counters.rejected_disturbances;
    }

    /// What was observed.
    pub fn report(&self) -> Policy {
        self.report.clone()
    }
}

/// What the supervisor did not see: each lost tick has a marker row in the trace
/// (tick and time, every other field NaN), an event in the recording, and no part in
/// the metrics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lost {
    /// Ticks without a row.
    pub ticks: u64,
    /// Their ranges.
    pub ranges: Vec<TickRange>,
    /// Rows closed without the control sample the plant applied: their sliding
    /// variable and estimates are NaN.
    pub rows_without_their_control: u64,
}

/// Where and what diverged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Diverged {
    /// The first tick that diverged (the rows end before it).
    pub tick: u64,
    /// Its time [s].
    pub t: f64,
    /// The quantity, as the trace names it.
    pub what: String,
    /// Its value, as text (it may be non-finite).
    pub value: String,
}

/// Why a live run ended early.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultReport {
    /// Its exit code (`common::exit::Exit`).
    pub code: u8,
    /// Its one line.
    pub message: String,
}

/// How far the plant fell behind its schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BehindSchedule {
    /// Ticks started more than a period late.
    pub ticks_more_than_a_period_late: u64,
    /// The most it was behind [ms].
    pub max_ms: f64,
    /// `--max-lag-ms`.
    pub bound_ms: f64,
    /// Ticks per second the plant sustained.
    pub sustained_hz: f64,
}

/// The real-time setup each part was granted, as `rt::describe` words it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtGranted {
    /// The plant.
    pub plant: String,
    /// The controller.
    pub controller: String,
    /// The disturbance injector (`D > 0`).
    #[serde(deserialize_with = "Option::deserialize")]
    pub injector: Option<String>,
}

/// CPU time each part of a live run used [s] (`None`: not measured).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CpuSeconds {
    /// The plant process.
    #[serde(deserialize_with = "Option::deserialize")]
    pub plant: Option<f64>,
    /// The controller process (the last one, after restarts).
    #[serde(deserialize_with = "Option::deserialize")]
    pub controller: Option<f64>,
    /// The disturbance injector thread.
    #[serde(deserialize_with = "Option::deserialize")]
    pub injector: Option<f64>,
    /// The supervisor's other threads (main, recorder).
    #[serde(deserialize_with = "Option::deserialize")]
    pub supervisor: Option<f64>,
}

/// One timing histogram [ns].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistogramRow {
    /// Histogram name.
    pub name: String,
    /// Samples.
    pub count: u64,
    /// Min.
    pub min_ns: u64,
    /// p50.
    pub p50_ns: u64,
    /// p90.
    pub p90_ns: u64,
    /// p99.
    pub p99_ns: u64,
    /// p99.9.
    pub p999_ns: u64,
    /// p99.99.
    pub p9999_ns: u64,
    /// Max.
    pub max_ns: u64,
}

/// How the live view went.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewerReport {
    /// The viewer's address.
    pub url: String,
    /// Whether a viewer was connected at some point.
    pub connected: bool,
    /// Rerun messages sent to the viewer / dropped for want of one (before it came,
    /// after it went).
    pub forwarded: u64,
    /// See `forwarded`.
    pub dropped: u64,
    /// The loop's messages (batches of rows, events) offered to the live view / lost
    /// because its thread was behind (a slow viewer): the loop never waits for it.
    pub offered: u64,
    /// See `offered`.
    pub behind: u64,
    /// How the link ended.
    pub state: String,
}

/// What happened to the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingReport {
    /// The file (`None`: live view only).
    #[serde(deserialize_with = "Option::deserialize")]
    pub path: Option<String>,
    /// Rows logged to the file.
    pub rows: u64,
    /// Every row made it and the footer was written after them.
    pub complete: bool,
    /// What went wrong, if anything.
    #[serde(deserialize_with = "Option::deserialize")]
    pub error: Option<String>,
    /// The live view, if asked for.
    #[serde(deserialize_with = "Option::deserialize")]
    pub viewer: Option<ViewerReport>,
    /// Times the file's queue was full and the supervisor waited for the disk.
    pub queue_full_waits: u64,
    /// How long it waited in all [ms].
    pub waited_ms: f64,
}

/// A run's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    /// [`SCHEMA`].
    pub schema: u32,
    /// `sim` or live.
    pub mode: Mode,
    /// The live run's id (`None` in `sim`).
    #[serde(deserialize_with = "Option::deserialize")]
    pub run_id: Option<String>,
    /// The experiment as resolved.
    pub experiment: Experiment,
    /// The plant's geometry and parameters.
    pub plant: PlantReport,
    /// The live options (`None` in `sim`).
    #[serde(deserialize_with = "Option::deserialize")]
    pub live: Option<LiveOptions>,
    /// Ctrl-C or SIGTERM ended it.
    pub stopped_by_signal: bool,
    /// Why the run ended early (`None`: it ran its duration or was stopped on request).
    #[serde(deserialize_with = "Option::deserialize")]
    pub fault: Option<FaultReport>,
    /// The first divergence, if any (exit code 9).
    #[serde(deserialize_with = "Option::deserialize")]
    pub diverged: Option<Diverged>,
    /// What the plant's policy did.
    pub misses: Policy,
    /// Ticks the supervisor did not see (always none in `sim`).
    pub lost: Lost,
    /// How far the plant fell behind (live).
    #[serde(deserialize_with = "Option::deserialize")]
    pub behind_schedule: Option<BehindSchedule>,
    /// The real-time setup granted (live).
    #[serde(deserialize_with = "Option::deserialize")]
    pub rt_granted: Option<RtGranted>,
    /// Disturbances the injector sent (live, `D > 0`).
    #[serde(deserialize_with = "Option::deserialize")]
    pub disturbances_sent: Option<u64>,
    /// CPU time of each part (live).
    #[serde(deserialize_with = "Option::deserialize")]
    pub cpu_seconds: Option<CpuSeconds>,
    /// The timing histograms (live; empty in `sim`).
    pub histograms: Vec<HistogramRow>,
    /// Largest ‖d‖₂ the plant applied (live).
    #[serde(deserialize_with = "Option::deserialize")]
    pub max_applied_disturbance_norm: Option<f64>,
    /// Tracking error, forces, V, estimates.
    pub tracking: TrackingSummary,
    /// The changes in force during the run, in order, each from its tick (`supervisor
    /// tune`, `sim --schedule`): `tuning::Schedule::of` them replays the run in `sim`.
    pub tuning: Vec<crate::tuning::Applied>,
    /// The recording, if any.
    #[serde(deserialize_with = "Option::deserialize")]
    pub recording: Option<RecordingReport>,
    /// The order each state and control was handed to its readers (live over shared
    /// memory; `None`: `sim`, Zenoh, or no state came).
    #[serde(deserialize_with = "Option::deserialize")]
    pub delivery_order: Option<DeliveryOrder>,
    /// The peers the supervisor's secure links refused (`None`: the run's links
    /// authenticate no one: `sim`, iceoryx2, Zenoh without TLS).
    #[serde(deserialize_with = "Option::deserialize")]
    pub refused_peers: Option<RefusedPeers>,
}

/// The readers of the loop's samples, first served first, as the supervisor found them
/// when the first state came (every reader had subscribed by then): iceoryx2 hands a sample to one subscriber after another, so a
/// reader ahead of the controller (states) or the plant (controls) delays it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeliveryOrder {
    /// The state's readers (process names: controller, injector, supervisor).
    pub state: Vec<String>,
    /// The control's readers (plant, supervisor).
    pub control: Vec<String>,
}

/// The peers a run's secure links refused (the supervisor's own; the plant names those
/// it refuses on stderr).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefusedPeers {
    /// How many, named or not.
    pub count: u64,
    /// The line of each named one, as on stderr (the first
    /// [`crate::os::bus::refusals::NAMED`]).
    pub named: Vec<String>,
}

impl Summary {
    /// The summary JSON in `text`; refuses another schema version and any missing,
    /// renamed or unknown field, naming `what` (the file).
    pub fn from_json(what: &str, text: &str) -> Result<Summary, Error> {
        #[derive(Deserialize)]
        struct Version {
            schema: Option<u32>,
        }
        let v: Version =
            serde_json::from_str(text).map_err(|e| Error::Internal(format!("summary {what}: not a summary: {e}")))?;
        if v.schema != Some(SCHEMA) {
            return Err(Error::Internal(format!(
                "summary {what}: schema {} where this build reads {SCHEMA}",
                v.schema.map_or("(none)".to_owned(), |s| s.to_string())
            )));
        }
        serde_json::from_str(text).map_err(|e| Error::Internal(format!("summary {what}: {e}")))
    }

    /// Reads the summary at `path`.
    pub fn read(path: &std::path::Path) -> Result<Summary, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(format!("read {}", path.display()), e))?;
        Summary::from_json(&path.display().to_string(), &text)
    }

    /// The summary as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a summary always serialises")
    }

    /// The histogram `name` (`None` in `sim`).
    pub fn histogram(&self, name: &str) -> Option<&HistogramRow> {
        self.histograms.iter().find(|h| h.name == name)
    }
}
