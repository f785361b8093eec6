//! `--record run.rrd` and `--viewer`: the run as a Rerun recording, to a file for offline
//! review and/or streamed to a running viewer.
//!
//! Rerun is only ever called from the recorder's own threads: the loop hands each batch
//! of rows to the file's thread over a channel and offers it to the viewer's thread over
//! a bounded one (dropped, and counted, when that thread is behind), and each thread logs
//! the batch column-wise (`send_columns`), so a slow disk, a slow viewer or a stalling
//! logger never reaches the loop. The file is complete (end-of-stream marker written)
//! when its thread drops the last stream at [`Recorder::finish`].
//!
//! Memory and size stay constant per tick, whatever the length of the run:
//! - no RRD footer while the loop runs: its manifest keeps every chunk's metadata in
//!   memory until the end (rerun#12623), so a long recorded run grew without bound; the
//!   footer is added after the loop (`crate::review::rrd_footer`);
//! - a batch is one second of ticks (one chunk per entity per second), so the fixed
//!   per-chunk cost of the encoding is spread over many rows;
//! - what is constant over the run (the true parameters, the bound D) is logged at the
//!   first and last tick of each batch only: the viewer draws the same flat line.

pub mod entity;
mod layout;

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

use common::config::Experiment;
use common::control::LawKind;
use common::error::Error;
use common::trace::TraceRow;
use re_sdk::external::re_uri::ProxyUri;
use re_sdk::RecordingStream;

use crate::histograms::Percentiles;
use crate::review::viewer_link::{Link, ViewerSink};
use entity::Logger;

/// The application id of every recording: the viewer shows runs opened together
/// (`rerun a.rrd b.rrd`) as recordings of one application, with one layout.
pub const APP_ID: &str = "cmm-loop";

/// What made the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// `supervisor sim`.
    Sim,
    /// A live run with this clock.
    Live(common::options::ClockMode),
}

/// The paper's name of a law (the section it comes from), or the baseline's.
fn paper_name(kind: LawKind) -> &'static str {
    match kind {
        LawKind::MultiInput => "IV.A",
        LawKind::Robust => "IV.B",
        LawKind::SingleInput => "IV.C",
        LawKind::Pd => "PD",
        LawKind::ComputedTorque => "CT",
    }
}

/// The recording's name in the viewer: what ran, on which clock, when. Two runs opened
/// together are told apart by it.
pub fn recording_name(exp: &Experiment, source: Source, started: re_sdk::time::Timestamp) -> String {
    let what = match source {
        Source::Sim => "sim".to_string(),
        Source::Live(clock) => format!("live {}", crate::spelling::kebab(&clock)),
    };
    let iso = started.format_iso();
    // Whole seconds: the name is for people.
    let when = iso.split('.').next().map(|s| format!("{}Z", s.trim_end_matches('Z'))).unwrap_or(iso);
    format!(
        "{} D={} {} {} Hz {what} {when}",
        paper_name(exp.controller),
        exp.disturbance,
        crate::spelling::kebab(&exp.profile),
        exp.rate
    )
}

/// Timeline of ticks.
pub const TICK: &str = "tick";
/// Timeline of simulated time.
pub const SIM_TIME: &str = "sim_time";

/// Per-tick timing of a live run (absent in `sim`).
#[derive(Debug, Clone, Copy, Default)]
pub struct TickTiming {
    /// Actual wake − deadline [ns].
    pub wake_lateness_ns: u64,
    /// State published → control held [ns] (0 on a miss).
    pub sense_to_actuate_ns: u64,
    /// Controller compute time [ns].
    pub compute_ns: u64,
}

/// Severity of an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Start, stop, settings.
    Info,
    /// Misses, safe state.
    Warn,
    /// Faults.
    Error,
}

/// An event of the run, logged with the batch it came in.
#[derive(Debug, Clone)]
pub struct Event {
    /// Its tick.
    pub tick: u64,
    /// Its time [s].
    pub t: f64,
    /// Its severity.
    pub level: Level,
    /// What happened.
    pub text: String,
}

/// What the loop hands the recorder's threads (shared: the file and the viewer log the
/// same batches).
#[derive(Clone)]
pub enum Msg {
    /// One batch: up to a second of ticks, and the events since the last batch (one
    /// message, so a storm of events cannot crowd the rows out of the viewer's queue).
    Batch {
        /// The ticks.
        rows: Arc<Vec<(TraceRow, Option<TickTiming>)>>,
        /// The events.
        events: Arc<Vec<Event>>,
        /// The identifiability windows the ticks closed: `(tick, t, slowest rate [1/s])`,
        /// from the run's own monitor (the summary's).
        windows: Arc<Vec<(u64, f64, f64)>>,
        /// Changes of the bound D: `(tick from which it is in force, D)`.
        bounds: Arc<Vec<(u64, f64)>>,
    },
    /// The final histograms' percentile curves.
    Histograms(Arc<Vec<Percentiles>>),
    /// The changes in force during the run (`tuning::Applied`), at its end.
    Changes(Arc<Vec<common::tuning::Applied>>),
}

/// What happened to the recording (the summary's).
pub type Report = common::summary::RecordingReport;

/// Where the recording goes.
#[derive(Debug, Clone, Default)]
pub struct Targets {
    /// `--record FILE`.
    pub file: Option<PathBuf>,
    /// `--viewer URL`.
    pub viewer: Option<ProxyUri>,
}

/// Batches (seconds of the run) the viewer's thread may be behind before the loop's
/// next one is dropped.
const VIEWER_QUEUE: usize = 4;

/// Batches (seconds of the run) the file's thread may be behind before the loop waits
/// for it: a disk slower than the run holds the supervisor back (counted; the bus holds
/// the states meanwhile, and a supervisor held back further loses ticks, counted
/// too), never unbounded memory.
const FILE_QUEUE: usize = 8;

/// A bounded queue whose sender waits when it is full, counting how often and how long.
struct WaitingQueue<T> {
    tx: SyncSender<T>,
    waits: u64,
    waited_ns: u64,
}

impl<T> WaitingQueue<T> {
    fn new(capacity: usize) -> (WaitingQueue<T>, Receiver<T>) {
        let (tx, rx) = sync_channel(capacity);
        (WaitingQueue { tx, waits: 0, waited_ns: 0 }, rx)
    }

    /// Queues `msg`, waiting while the queue is full; false if the receiver is gone.
    fn send(&mut self, msg: T) -> bool {
        match self.tx.try_send(msg) {
            Ok(()) => true,
            Err(TrySendError::Disconnected(_)) => false,
            Err(TrySendError::Full(msg)) => {
                let start = std::time::Instant::now();
                self.waits += 1;
                let sent = self.tx.send(msg).is_ok();
                self.waited_ns += u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
                sent
            }
        }
    }
}

/// The file's thread.
struct FileOutput {
    tx: WaitingQueue<Msg>,
    handle: JoinHandle<(u64, Option<String>)>,
    path: PathBuf,
}

/// The viewer's thread.
struct ViewerOutput {
    tx: SyncSender<Msg>,
    handle: JoinHandle<()>,
    link: Arc<Link>,
}

/// The loop's handle on the recorder's threads.
pub struct Recorder {
    file: Option<FileOutput>,
    viewer: Option<ViewerOutput>,
    batch: Vec<(TraceRow, Option<TickTiming>)>,
    events: Vec<Event>,
    windows: Vec<(u64, f64, f64)>,
    bounds: Vec<(u64, f64)>,
    batch_rows: usize,
}

/// Rows per batch: one second of ticks, at most this many (the loop holds one batch).
const MAX_BATCH: usize = 10_000;

/// One second of ticks at `rate_hz`, within `1..=MAX_BATCH`.
fn batch_rows(rate_hz: f64) -> usize {
    (rate_hz.round() as usize).clamp(1, MAX_BATCH)
}

/// A stream of this run (name, start time, layout) into `sink`.
fn stream(
    exp: &Experiment,
    source: Source,
    id: &re_sdk::external::re_log_types::RecordingId,
    started: re_sdk::time::Timestamp,
    sink: Box<dyn re_sdk::sink::LogSink>,
) -> Result<RecordingStream, String> {
    let stream = re_sdk::RecordingStreamBuilder::new(APP_ID)
        .enabled(true)
        // One recording id for the file and the live view: the same run.
        .recording_id(id.clone())
        .send_properties(true)
        .recording_name(recording_name(exp, source, started))
        .recording_started(re_sdk_types::components::Timestamp(started.nanos_since_epoch().into()))
        .buffered()
        .map_err(|e| e.to_string())?;
    // What was buffered (store info, name) goes to the sink first.
    stream.set_sink(sink);
    crate::review::blueprint::send(&stream, APP_ID, &layout::layout(exp, source))?;
    Ok(stream)
}

fn spawn<T: Send + 'static>(name: &str, f: impl FnOnce() -> T + Send + 'static) -> Result<JoinHandle<T>, Error> {
    std::thread::Builder::new().name(name.into()).spawn(f).map_err(|e| Error::io(format!("start the {name} thread"), e))
}

impl Recorder {
    /// Opens the file (failing fast if it cannot be created), starts connecting to the
    /// viewer (in the background: a viewer that is not there is reported, not waited
    /// for), and starts the threads. `None` if there is nowhere to record to.
    pub fn start(targets: &Targets, exp: &Experiment, source: Source) -> Result<Option<Recorder>, Error> {
        if targets.file.is_none() && targets.viewer.is_none() {
            return Ok(None);
        }
        let id = re_sdk::external::re_log_types::RecordingId::random();
        let started = re_sdk::time::Timestamp::now();
        let file = match &targets.file {
            Some(path) => {
                let fail = |e: &dyn std::fmt::Display| Error::Internal(format!("--record {}: {e}", path.display()));
                let sink =
                    re_sdk::sink::FileSink::with_options(path, re_sdk::sink::FileSinkOptions { write_footer: false })
                        .map_err(|e| fail(&e))?;
                let stream = stream(exp, source, &id, started, Box::new(sink)).map_err(|e| fail(&e))?;
                let (tx, rx) = WaitingQueue::new(FILE_QUEUE);
                let (exp, p) = (exp.clone(), path.clone());
                let handle = spawn("recorder", move || record_file(Logger::start(stream, &exp), rx, &p))?;
                Some(FileOutput { tx, handle, path: path.clone() })
            }
            None => None,
        };
        let viewer = match &targets.viewer {
            Some(url) => {
                let (sink, link) = ViewerSink::new(url.clone());
                let stream = stream(exp, source, &id, started, Box::new(sink))
                    .map_err(|e| Error::Internal(format!("--viewer {url}: {e}")))?;
                let (tx, rx) = sync_channel(VIEWER_QUEUE);
                let (exp, l) = (exp.clone(), link.clone());
                let handle = spawn("viewer", move || stream_to_viewer(Logger::start(stream, &exp), rx, &l))?;
                Some(ViewerOutput { tx, handle, link })
            }
            None => None,
        };
        let batch_rows = batch_rows(exp.rate);
        let batch = Vec::with_capacity(batch_rows);
        Ok(Some(Recorder {
            file,
            viewer,
            batch,
            events: Vec::new(),
            windows: Vec::new(),
            bounds: Vec::new(),
            batch_rows,
        }))
    }

    /// Queues one tick (sent in batches), with the slowest adaptation rate of the
    /// identifiability window it closed, if it closed one (`Metrics::add`'s).
    pub fn row(&mut self, row: &TraceRow, timing: Option<TickTiming>, closed_window: Option<f64>) {
        self.batch.push((*row, timing));
        if let Some(rate) = closed_window {
            self.windows.push((row.tick, row.t, rate));
        }
        if self.batch.len() >= self.batch_rows {
            self.flush();
        }
    }

    /// Hands what is queued to the threads.
    pub fn flush(&mut self) {
        if !self.batch.is_empty() || !self.events.is_empty() {
            let rows = std::mem::replace(&mut self.batch, Vec::with_capacity(self.batch_rows));
            let events = std::mem::take(&mut self.events);
            let windows = std::mem::take(&mut self.windows);
            let bounds = Arc::new(std::mem::take(&mut self.bounds));
            self.send(Msg::Batch {
                rows: Arc::new(rows),
                events: Arc::new(events),
                windows: Arc::new(windows),
                bounds,
            });
        }
    }

    /// Logs an event at tick `tick`.
    pub fn event(&mut self, tick: u64, t: f64, level: Level, text: impl Into<String>) {
        // No flush: the timelines order rows and events, and a flush per event would
        // turn a run with many misses into many small chunks.
        self.events.push(Event { tick, t, level, text: text.into() });
    }

    /// What the file holds so far [bytes] (`None` without a file, or if it cannot be read).
    pub fn bytes_on_disk(&self) -> Option<u64> {
        self.file.as_ref().and_then(|f| std::fs::metadata(&f.path).ok()).map(|m| m.len())
    }

    /// A change in force from its tick, at time `t`, leaving the bound D at `bound`: its
    /// event, and the step of the bound line (the same in `sim` and live).
    pub fn change(&mut self, applied: &common::tuning::Applied, t: f64, bound: f64) {
        self.event(applied.tick, t, Level::Info, applied.event());
        self.bounds.push((applied.tick, bound));
    }

    /// Logs the changes in force during the run (what a replay of the recording needs).
    pub fn changes(&mut self, applied: &[common::tuning::Applied]) {
        self.send(Msg::Changes(Arc::new(applied.to_vec())));
    }

    /// Logs the final histograms' percentile plot.
    pub fn histograms(&mut self, curves: Vec<Percentiles>) {
        self.send(Msg::Histograms(Arc::new(curves)));
    }

    fn send(&mut self, msg: Msg) {
        if let Some(v) = &self.viewer {
            // Never waits: a viewer's thread that is behind loses this message.
            let taken =
                !matches!(v.tx.try_send(msg.clone()), Err(TrySendError::Full(_) | TrySendError::Disconnected(_)));
            v.link.count_offered(taken);
        }
        if let Some(f) = self.file.as_mut() {
            // A dead recorder thread already knows its error; the loop goes on.
            let _ = f.tx.send(msg);
        }
    }

    /// Flushes, closes the file (footer) and the live view, and reports.
    pub fn finish(mut self) -> Report {
        self.flush();
        let viewer = self.viewer.take().map(|v| {
            drop(v.tx);
            // Delivers the tail to a connected viewer (a viewer that never came is not
            // waited for beyond the first second: `viewer_link`).
            let _ = v.handle.join();
            v.link.report()
        });
        let mut report =
            Report { path: None, rows: 0, complete: true, error: None, viewer, queue_full_waits: 0, waited_ms: 0.0 };
        if let Some(f) = self.file.take() {
            report.path = Some(f.path.display().to_string());
            report.queue_full_waits = f.tx.waits;
            report.waited_ms = f.tx.waited_ns as f64 / 1e6;
            drop(f.tx);
            match f.handle.join() {
                Ok((rows, error)) => {
                    report.rows = rows;
                    report.complete = error.is_none();
                    report.error = error;
                }
                Err(_) => {
                    report.complete = false;
                    report.error = Some("the recorder thread panicked".into());
                }
            }
        }
        report
    }
}

/// The file's thread: logs every message, closes the stream, then adds the footer
/// (unless rows are missing).
fn record_file(mut logger: Logger, rx: Receiver<Msg>, path: &Path) -> (u64, Option<String>) {
    while let Ok(msg) = rx.recv() {
        logger.log(&msg);
    }
    // Closing the last stream ends the file; then the footer.
    let (rows, mut error) = logger.close();
    if error.is_none() {
        error = crate::review::rrd_footer::add(path).err();
    }
    (rows, error)
}

/// The viewer's thread: logs what it is handed, reporting each change of the link once.
fn stream_to_viewer(mut logger: Logger, rx: Receiver<Msg>, link: &Link) {
    let report = |link: &Link| {
        for line in link.take_notes() {
            eprintln!("{line}");
        }
    };
    while let Ok(msg) = rx.recv() {
        logger.log(&msg);
        report(link);
    }
    let _ = logger.close();
    report(link);
}

/// One line for the summary: where the recording is and whether it is complete, and
/// how the live view went.
pub fn describe(r: &Report) -> String {
    let mut lines = Vec::new();
    if let Some(path) = &r.path {
        let held = if r.queue_full_waits > 0 {
            format!("; the disk held the supervisor back {} times, {:.0} ms in all", r.queue_full_waits, r.waited_ms)
        } else {
            String::new()
        };
        lines.push(match &r.error {
            None => format!("recording            {path} ({} ticks, complete{held})", r.rows),
            Some(e) => format!("recording            {path} INCOMPLETE ({} ticks logged{held}): {e}", r.rows),
        });
    }
    if let Some(v) = &r.viewer {
        let counts = if v.connected {
            format!(
                " ({} rerun messages sent; {} of the loop's {} batches lost while the viewer was behind)",
                v.forwarded, v.behind, v.offered
            )
        } else {
            String::new()
        };
        lines.push(format!("live view            {}: {}{counts}", v.url, v.state));
    }
    lines.join("\n")
}

#[cfg(test)]
mod queue_tests {
    use super::WaitingQueue;

    /// A consumer slower than the producer: the producer waits (counted) instead of the
    /// queue growing, and every message arrives, in order.
    #[test]
    fn a_slow_consumer_holds_the_sender_back_and_loses_nothing() {
        let (mut q, rx) = WaitingQueue::new(1);
        let consumer = std::thread::spawn(move || {
            let mut got = Vec::new();
            while let Ok(v) = rx.recv() {
                std::thread::sleep(std::time::Duration::from_millis(20));
                got.push(v);
            }
            got
        });
        for i in 0..6u32 {
            assert!(q.send(i));
        }
        let (waits, waited_ns) = (q.waits, q.waited_ns);
        drop(q);
        assert_eq!(consumer.join().unwrap(), (0..6).collect::<Vec<_>>());
        // Six messages into one slot and one in the consumer's hands: the rest waited.
        assert!(waits >= 1 && waited_ns > 0, "the sender waited {waits} times, {waited_ns} ns");
    }

    #[test]
    fn a_gone_consumer_is_reported_not_waited_for() {
        let (mut q, rx) = WaitingQueue::new(1);
        drop(rx);
        assert!(!q.send(1u8));
    }
}
