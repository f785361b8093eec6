//! `--viewer URL`: the recording's stream to a running Rerun viewer, as a log sink that
//! never blocks on a viewer that is not there.
//!
//! rerun's `GrpcSink` queues 100 messages while it tries to connect, then blocks its
//! caller, and its drop waits for a flush; with no viewer listening, the stream would
//! stall (and, shared with the file sink, stall the file). [`ViewerSink`] wraps it and
//! forwards only while the connection is up: before, it holds the first second of the
//! stream (connecting takes a few ms, so a viewer started first sees the run from its
//! start), then only what a late viewer needs to make sense of the stream (store info,
//! the layout, the activation), dropping data; after a disconnect it drops everything.
//! Each change of state is reported once.

use std::mem::ManuallyDrop;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use re_sdk::external::re_uri::ProxyUri;
use re_sdk::log::LogMsg;
use re_sdk::sink::{GrpcSink, GrpcSinkConnectionState, LogSink, SinkFlushError};

/// The viewer's default address (`rerun` listens there).
pub const DEFAULT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Parses `--viewer`'s value; the error names the value and what is accepted.
pub fn parse_url(s: &str) -> Result<ProxyUri, String> {
    s.parse::<ProxyUri>()
        .map_err(|e| format!("--viewer {s:?}: {e}; expected a viewer's proxy address such as {DEFAULT_URL}"))
}

/// How long the first connection attempt may take: until then everything is held (so a
/// viewer started before the run sees it from tick 0); after it, "nothing listening" is
/// reported and data is dropped until a viewer comes.
const GRACE: Duration = Duration::from_secs(1);

/// Where the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// No viewer yet: data is dropped, the stream's head is held.
    Waiting,
    /// Forwarding.
    Connected,
    /// The viewer went away (or refused the stream): everything is dropped.
    Gone,
}

/// What the link shares with the recorder's report.
#[derive(Debug)]
pub struct Link {
    url: String,
    state: Mutex<State>,
    /// The stream's head (store infos, blueprint, activation), sent on connecting.
    held: Mutex<Vec<LogMsg>>,
    forwarded: AtomicU64,
    dropped: AtomicU64,
    /// Messages the recorder offered the viewer's thread / could not hand over.
    offered: AtomicU64,
    behind: AtomicU64,
    /// "Nothing listening" has been reported.
    absent_noted: AtomicBool,
    /// Lines to report, once each, in order (read by the recorder thread).
    notes: Mutex<Vec<String>>,
}

/// How the live view went, for the summary.
pub type Report = common::summary::ViewerReport;

impl Link {
    /// Takes the lines not yet reported.
    pub fn take_notes(&self) -> Vec<String> {
        std::mem::take(&mut *self.notes.lock().expect("not poisoned"))
    }

    /// Counts a message the recorder offered the viewer's thread, and whether that
    /// thread was too far behind to take it.
    pub fn count_offered(&self, taken: bool) {
        self.offered.fetch_add(1, Ordering::Relaxed);
        if !taken {
            self.behind.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Whether a viewer was connected at some point.
    pub fn ever_connected(&self) -> bool {
        *self.state.lock().expect("not poisoned") != State::Waiting
    }

    /// The summary's view of the link.
    pub fn report(&self) -> Report {
        let state = *self.state.lock().expect("not poisoned");
        Report {
            url: self.url.clone(),
            connected: state != State::Waiting,
            forwarded: self.forwarded.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            offered: self.offered.load(Ordering::Relaxed),
            behind: self.behind.load(Ordering::Relaxed),
            state: match state {
                State::Waiting => "never connected",
                State::Connected => "connected to the end",
                State::Gone => "viewer went away",
            }
            .into(),
        }
    }

    fn note(&self, line: String) {
        self.notes.lock().expect("not poisoned").push(line);
    }
}

/// The sink: the gRPC client, and the link it reports through.
pub struct ViewerSink {
    grpc: ManuallyDrop<GrpcSink>,
    link: Arc<Link>,
}

impl Drop for ViewerSink {
    fn drop(&mut self) {
        if self.link.ever_connected() {
            // SAFETY: dropped once, here, and never used again.
            unsafe { ManuallyDrop::drop(&mut self.grpc) };
        }
        // Else left alone: rerun's client would wait 5 s for a flush to a viewer that
        // never came; its thread (a connect retry every 100 ms) ends with the process.
    }
}

impl ViewerSink {
    /// Starts connecting to `url` (in the background; nothing blocks).
    pub fn new(url: ProxyUri) -> (ViewerSink, Arc<Link>) {
        let link = Arc::new(Link {
            url: url.to_string(),
            state: Mutex::new(State::Waiting),
            held: Mutex::new(Vec::new()),
            forwarded: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            offered: AtomicU64::new(0),
            behind: AtomicU64::new(0),
            absent_noted: AtomicBool::new(false),
            notes: Mutex::new(Vec::new()),
        });
        (ViewerSink { grpc: ManuallyDrop::new(GrpcSink::new(url)), link: link.clone() }, link)
    }

    /// The state after looking at the connection (and whether the first connection
    /// attempt is still within its grace period), reporting each change once.
    fn update(&self) -> (State, bool) {
        let mut state = self.link.state.lock().expect("not poisoned");
        let status = self.grpc.status();
        let in_grace = matches!(status, GrpcSinkConnectionState::Connecting { started } if started.elapsed() <= GRACE);
        if *state == State::Waiting
            && matches!(status, GrpcSinkConnectionState::Connecting { .. })
            && !in_grace
            && !self.link.absent_noted.swap(true, Ordering::Relaxed)
        {
            self.link.note(format!(
                "viewer: nothing listening at {} (start one with `rerun`); the run goes on, the live view starts when a viewer does",
                self.link.url
            ));
            // What the grace period held beyond the head is stale by the time a viewer comes.
            let mut held = self.link.held.lock().expect("not poisoned");
            let before = held.len();
            held.retain(is_head);
            self.link.dropped.fetch_add((before - held.len()) as u64, Ordering::Relaxed);
        }
        let now = match (status, *state) {
            (_, State::Gone) => State::Gone,
            (GrpcSinkConnectionState::Connected, _) => State::Connected,
            (GrpcSinkConnectionState::Connecting { .. }, s) => s,
            (GrpcSinkConnectionState::Disconnected(_), State::Waiting) => State::Gone,
            (GrpcSinkConnectionState::Disconnected(_), State::Connected) => State::Gone,
        };
        if now != *state {
            let url = &self.link.url;
            self.link.note(match now {
                State::Connected => format!("viewer: connected to {url}; streaming"),
                State::Gone => {
                    format!("viewer: {url} went away or refused the stream; the run goes on without the live view")
                }
                State::Waiting => unreachable!("never goes back to waiting"),
            });
            if now == State::Connected {
                let held = std::mem::take(&mut *self.link.held.lock().expect("not poisoned"));
                self.link.forwarded.fetch_add(held.len() as u64, Ordering::Relaxed);
                self.grpc.send_all(held);
            }
            *state = now;
        }
        (now, in_grace)
    }
}

/// Messages a viewer needs whenever it connects: which stores exist, the layout.
fn is_head(msg: &LogMsg) -> bool {
    match msg {
        LogMsg::SetStoreInfo(_) | LogMsg::BlueprintActivationCommand(_) => true,
        LogMsg::ArrowMsg(store, _) => store.kind() == re_sdk::StoreKind::Blueprint,
    }
}

impl LogSink for ViewerSink {
    fn send(&self, msg: LogMsg) {
        match self.update() {
            (State::Connected, _) => {
                self.link.forwarded.fetch_add(1, Ordering::Relaxed);
                // Blocks while the viewer applies back-pressure: only the viewer's
                // own stream waits (the recorder drops batches it cannot hand over).
                self.grpc.send(msg);
            }
            (State::Waiting, in_grace) if in_grace || is_head(&msg) => {
                self.link.held.lock().expect("not poisoned").push(msg)
            }
            (State::Waiting | State::Gone, _) => {
                self.link.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        // A run shorter than the first connection: give the viewer its grace period.
        while let (State::Waiting, true) = self.update() {
            std::thread::sleep(Duration::from_millis(10));
        }
        match self.update().0 {
            State::Connected => self.grpc.flush_blocking(timeout),
            // Nothing was handed to the client that it could still deliver.
            State::Waiting | State::Gone => Ok(()),
        }
    }
}
