//! The loop's bus: the names every process agrees on (services, inboxes) and one
//! interface over two transports, so that no binary knows which one it has:
//! [`shm`] (iceoryx2 shared memory, one host, the default) and [`net`] (Zenoh over TCP,
//! between hosts). A process joins a run through a [`Route`] as an [`Endpoint`], sends
//! with an [`Outlet`] (a sample out, then its receivers' inboxes woken) and reads with an
//! [`Inlet`] (samples copied out, oldest first); every wait of every process goes through
//! [`Endpoint::wait`].

pub mod changes;
pub mod futex;
pub mod net;
pub mod refusals;
pub mod secure;
pub mod shm;

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;

use crate::config::ConfigError;
use crate::options::WaitMode;

pub use shm::{config, leftover_files, leftover_shm, remove_run_files, sweep_dead_nodes};

/// `State_k`, plant → controller, supervisor.
pub const STATE: &str = "cmm/state";
/// A change asked of the plant, supervisor → plant (`tuning.rs`).
pub const TUNE_REQUEST: &str = "cmm/tune/request";
/// A change the plant scheduled, with its tick: plant → controller, injector, supervisor.
pub const TUNE_APPLIED: &str = "cmm/tune/applied";
/// `Control_k`, controller → plant, supervisor.
pub const CONTROL: &str = "cmm/control";
/// `Disturbance_k`, supervisor → plant.
pub const DISTURBANCE: &str = "cmm/disturbance";
/// The plant's inbox (notified by the controller and the supervisor).
pub const INBOX_PLANT: &str = "cmm/inbox/plant";
/// The controller's inbox (notified by the plant).
pub const INBOX_CONTROLLER: &str = "cmm/inbox/controller";
/// The supervisor's inbox (notified by the plant with its closing sample; the supervisor
/// otherwise drains at its own pace).
pub const INBOX_SUPERVISOR: &str = "cmm/inbox/supervisor";
/// The disturbance injector's inbox (notified by the plant every tick when `D > 0`).
pub const INBOX_INJECTOR: &str = "cmm/inbox/injector";

/// The fewest samples a subscriber holds before samples are lost.
pub const BUFFER: usize = 4096;
/// The most: the shared-memory segments are sized for every subscriber's full buffer
/// (at 65 536 a state publisher's segment is about 90 MiB).
pub const MAX_HOLD: usize = 65_536;
/// How long the supervisor, which is not real-time, may stop (a stall, SIGSTOP, a
/// swapped-out page) at any rate up to `MAX_HOLD / HOLD_S` Hz without losing a sample.
pub const HOLD_S: f64 = 3.0;

/// Samples each subscriber of a run at `rate` Hz holds: [`HOLD_S`] seconds of ticks,
/// at least [`BUFFER`], at most [`MAX_HOLD`]. Every process of a run computes it from
/// the same spec, so the services' QoS agree.
pub fn hold_for(rate: f64) -> usize {
    let ticks = (rate * HOLD_S).ceil();
    if ticks.is_finite() && ticks > 0.0 {
        (ticks as usize).clamp(BUFFER, MAX_HOLD)
    } else {
        BUFFER
    }
}

/// Samples each subscriber of a run holds: [`hold_for`] its rate, and in lockstep the
/// whole run up to [`MAX_HOLD`]. Lockstep has no deadline and nothing paces the plant to
/// the supervisor, which reads as fast as it can: one slower than the loop fell more
/// than 3 s of ticks behind in a long run and lost samples. Every process computes it
/// from the same spec.
pub fn hold_of_run(rate: f64, ticks: u64, clock: crate::options::ClockMode) -> usize {
    let realtime = hold_for(rate);
    match clock {
        crate::options::ClockMode::Lockstep => {
            usize::try_from(ticks.saturating_add(1)).unwrap_or(MAX_HOLD).clamp(realtime, MAX_HOLD)
        }
        crate::options::ClockMode::Realtime => realtime,
    }
}

/// Samples each subscriber of a service of `T` holds: `hold` for the loop's samples;
/// a change (`msg::Tune`, 1 KiB: a few per run, one pending at a time) is held
/// [`LARGE_HOLD`] deep, so its shared memory stays small at any rate. Both sides of a
/// service compute it from `T`, so their QoS agree.
pub fn hold_of<T: 'static>(hold: usize) -> usize {
    if is_large::<T>() {
        LARGE_HOLD
    } else {
        hold
    }
}

/// Whether `T` is the large payload, a change (`msg::Tune`): held [`LARGE_HOLD`] deep,
/// never dropped.
pub fn is_large<T: 'static>() -> bool {
    std::any::TypeId::of::<T>() == std::any::TypeId::of::<crate::msg::Tune>()
}

/// [`hold_of`] a large payload.
pub const LARGE_HOLD: usize = 16;

/// What travels on the bus: a plain `#[repr(C)]` value, placed in shared memory as it is
/// (iceoryx2) or sent as its bytes (Zenoh).
pub trait Payload: Debug + Copy + Send + ZeroCopySend + bytemuck::Pod + 'static {}
impl<T: Debug + Copy + Send + ZeroCopySend + bytemuck::Pod + 'static> Payload for T {}

pub use crate::options::Transport;

/// The file prefix of a run of this user: everything iceoryx2 and the futex inboxes
/// create for it in `/dev/shm` starts with this (users of one host may pick the same
/// run id).
pub fn prefix(run_id: &str) -> String {
    format!("cmm_{}_{run_id}_", crate::os::user_dir::uid())
}

/// An error from the bus: which port or operation, and the transport's own word for it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{transport}: {what}: {detail}")]
pub struct BusError {
    /// `iceoryx2` or `zenoh`.
    pub transport: &'static str,
    /// The service, port or operation.
    pub what: String,
    /// The transport's error.
    pub detail: String,
}

pub(crate) fn err(what: &str, e: impl Debug) -> BusError {
    BusError { transport: "iceoryx2", what: what.to_owned(), detail: format!("{e:?}") }
}

/// Checks a run id: it becomes part of file names in `/dev/shm` and of Zenoh keys.
pub fn validate_run_id(id: &str) -> Result<(), ConfigError> {
    let ok =
        !id.is_empty() && id.len() <= 32 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field: "--run-id".into(),
            value: id.into(),
            accepted: "1 to 32 characters of [A-Za-z0-9_-]".into(),
        })
    }
}

/// Where one process meets the others of run `run_id`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    /// The run (iceoryx2 prefix, Zenoh key prefix).
    pub run_id: String,
    /// `None`: shared memory. Otherwise the Zenoh links of this process.
    pub net: Option<net::Links>,
    /// Samples each subscriber holds ([`hold_of_run`]).
    pub hold: usize,
}

impl Route {
    /// The run's shared memory, with the smallest buffers.
    pub fn shm(run_id: &str) -> Route {
        Route { run_id: run_id.to_owned(), net: None, hold: BUFFER }
    }
}

/// A service kept open ([`Endpoint::hold`]); Zenoh's need no holding.
pub struct Held<T: Payload>(#[allow(dead_code)] Option<shm::PubSub<T>>);

// One per process, built once and never moved in a tick: boxing the large shared-memory
// port would only add an indirection to every wait on the hot path.
#[allow(clippy::large_enum_variant)]
enum Port {
    Shm(shm::Port),
    Net(net::Port),
}

/// One process's presence on the bus: its port (node and inbox) and its wait strategy.
pub struct Endpoint {
    port: Port,
    wait: WaitMode,
}

impl Endpoint {
    /// Joins `route`'s run as node `name`, listening on the inbox `inbox`.
    pub fn open(route: &Route, name: &str, inbox: &str, wait: WaitMode) -> Result<Endpoint, BusError> {
        let port = match &route.net {
            None => Port::Shm(shm::Port::open(&route.run_id, name, inbox, route.hold)?),
            Some(links) => Port::Net(net::Port::open(&route.run_id, links, name, inbox, route.hold)?),
        };
        Ok(Endpoint { port, wait })
    }

    /// A publisher on `service` that notifies the inboxes `notify` after each sample, in
    /// this order (see [`Outlet::send_notifying`]).
    pub fn outlet<T: Payload>(&self, service: &str, notify: &[&str]) -> Result<Outlet<T>, BusError> {
        Ok(match &self.port {
            Port::Shm(p) => Outlet::Shm(p.outlet(service, notify)?),
            Port::Net(p) => Outlet::Net(p.outlet(service, notify)?),
        })
    }

    /// A subscriber on `service` holding the route's `hold` samples.
    pub fn inlet<T: Payload>(&self, service: &str) -> Result<Inlet<T>, BusError> {
        Ok(match &self.port {
            Port::Shm(p) => Inlet::Shm(p.inlet(service)?),
            Port::Net(p) => Inlet::Net(p.inlet(service)?),
        })
    }

    /// Waits for the next notification of this endpoint's inbox, at most `timeout`.
    /// Spinning returns at once (the caller polls its inlets again); over Zenoh it first
    /// yields the CPU, since what it waits for arrives on Zenoh's own threads, which a
    /// spinner would keep off a core (BENCHMARKS.md section 7). Event-driven blocks on
    /// the inbox. Either way the caller drains its inlets afterwards: a wake-up says
    /// only that something may have arrived.
    #[inline]
    pub fn wait(&self, timeout: Duration) -> Result<(), BusError> {
        match (self.wait, &self.port) {
            (WaitMode::Spin, Port::Net(_)) => {
                std::thread::yield_now();
                Ok(())
            }
            (WaitMode::Spin, _) => {
                std::hint::spin_loop();
                Ok(())
            }
            (WaitMode::Event, Port::Shm(p)) => p.wait(timeout),
            (WaitMode::Event, Port::Net(p)) => {
                p.wait(timeout);
                Ok(())
            }
        }
    }

    /// Number of subscribers of the service `service` (how the plant knows everyone is
    /// connected before tick 0).
    pub fn subscribers<T: Payload>(&self, service: &str) -> Result<usize, BusError> {
        match &self.port {
            Port::Shm(p) => p.subscribers::<T>(service),
            Port::Net(p) => p.count(service, net::Side::Subscriber),
        }
    }

    /// Number of publishers of the service `service`.
    pub fn publishers<T: Payload>(&self, service: &str) -> Result<usize, BusError> {
        match &self.port {
            Port::Shm(p) => p.publishers::<T>(service),
            Port::Net(p) => p.count(service, net::Side::Publisher),
        }
    }

    /// Keeps `service` in existence while the handle lives. Over shared memory a service
    /// is removed when the last process using it lets go, so one that only looks at its
    /// subscribers before anyone else has opened it would create and remove it with every
    /// look, under the feet of the processes opening it.
    pub fn hold<T: Payload>(&self, service: &str) -> Result<Held<T>, BusError> {
        Ok(Held(match &self.port {
            Port::Shm(p) => Some(p.service::<T>(service)?),
            Port::Net(_) => None,
        }))
    }

    /// The subscribers of `service` (their processes' names) in the order each sample is
    /// handed to them, over shared memory; `None` over Zenoh, which has no such order.
    pub fn readers_in_order<T: Payload>(&self, service: &str) -> Result<Option<Vec<String>>, BusError> {
        match &self.port {
            Port::Shm(p) => p.readers::<T>(service).map(Some),
            Port::Net(_) => Ok(None),
        }
    }

    /// The Zenoh session of a network endpoint (the run's handshake uses it).
    pub fn zenoh(&self) -> Option<&net::Port> {
        match &self.port {
            Port::Shm(_) => None,
            Port::Net(p) => Some(p),
        }
    }
}

/// A publisher with the inboxes of its receivers: one sample out, its receivers woken.
pub enum Outlet<T: Payload> {
    /// Over shared memory.
    Shm(shm::ShmOutlet<T>),
    /// Over Zenoh.
    Net(net::NetOutlet<T>),
}

impl<T: Payload> Outlet<T> {
    /// Publishes `value` and notifies every inbox.
    #[inline]
    pub fn send(&self, value: T) -> Result<(), BusError> {
        let n = match self {
            Outlet::Shm(o) => o.inboxes(),
            Outlet::Net(o) => o.inboxes(),
        };
        self.send_notifying(value, n)
    }

    /// Wakes the inboxes `range` of a sample already sent without them: a receiver
    /// whose answer is not needed before the next tick is woken off the critical path.
    /// Over Zenoh a receiver wakes on the sample itself and its mask is fixed at the
    /// send: nothing to do (`Outlet::defers` is false).
    #[inline]
    pub fn notify(&self, range: std::ops::Range<usize>) {
        if let Outlet::Shm(o) = self {
            o.notify(range);
        }
    }

    /// Whether `notify` can wake an inbox after the send (shared memory).
    pub fn defers(&self) -> bool {
        matches!(self, Outlet::Shm(_))
    }

    /// Publishes `value` and notifies only the first `n` inboxes: a receiver that
    /// drains at its own pace is not woken every tick (it would take a core away from
    /// the loop).
    #[inline]
    pub fn send_notifying(&self, value: T, n: usize) -> Result<(), BusError> {
        match self {
            Outlet::Shm(o) => o.send_notifying(value, n),
            Outlet::Net(o) => o.send_notifying(value, n),
        }
    }
}

/// A subscriber whose samples are copied out, oldest first.
pub enum Inlet<T: Payload> {
    /// Over shared memory.
    Shm(shm::ShmInlet<T>),
    /// Over Zenoh.
    Net(net::NetInlet<T>),
}

impl<T: Payload> Inlet<T> {
    /// The oldest waiting sample, if any.
    #[inline]
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        match self {
            Inlet::Shm(i) => i.receive(),
            Inlet::Net(i) => i.receive(),
        }
    }
}
