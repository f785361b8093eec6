//! The transport's floor: a bare ping-pong between two processes with the loop's own
//! payloads (a `State` out, a `Control` back), the same ports, inboxes and wait strategy
//! as the loop (`bus::Endpoint`), and no law, no physics, no third process (unless asked
//! for: a reader taking every sample as the supervisor takes the loop's). Over
//! iceoryx2 each side is woken through its futex inbox, as the loop is, or (event
//! waits) through an iceoryx2 event service, as the loop was before, so the bench shows
//! what the futex inbox saves. Over Zenoh (loopback TCP) the echo either waits as the
//! loop's controller does (Zenoh's callback queues the sample and wakes the thread) or
//! answers inside Zenoh's callback; every sample carries its send time, so each hop is
//! measured on its own (one clock: both ends are on this host).

use std::time::Duration;

use common::error::Error;
use common::msg::{Control, State};
use common::options::WaitMode;
use common::os::bus::shm::{self, Svc};
use common::os::bus::{net, Endpoint, Inlet, Outlet, Route};
use common::os::clock::now_ns;
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;

const PING: &str = "cmm/bench/ping";
const PONG: &str = "cmm/bench/pong";
const INBOX_LEADER: &str = "cmm/bench/inbox/leader";
const INBOX_ECHO: &str = "cmm/bench/inbox/echo";
const INBOX_READER: &str = "cmm/bench/inbox/reader";
/// Tick value that tells the echo to leave.
const STOP: u64 = u64::MAX;
/// How long either side waits for the other's next sample before it gives up.
const SILENCE: Duration = Duration::from_secs(10);

/// How a side is woken: the endpoint's own inbox (the loop's futex word), or an
/// iceoryx2 event service of its own (its listener, the peer's notifier).
enum Wake {
    Bus,
    Iceoryx2Event(Box<EventEnds>),
}

/// An iceoryx2 event inbox: this side's listener, the peer's notifier, their node.
struct EventEnds {
    listener: Listener<Svc>,
    peer: Notifier<Svc>,
    _node: iceoryx2::node::Node<Svc>,
}

impl Wake {
    fn open(event: bool, run_id: &str, name: &str, own: &str, peer: &str) -> Result<Wake, Error> {
        if !event {
            return Ok(Wake::Bus);
        }
        let node = shm::node(&shm::config(run_id)?, &format!("{name}-event"))?;
        let (listener, peer) = (shm::listener(&node, own)?, shm::notifier(&node, peer)?);
        Ok(Wake::Iceoryx2Event(Box::new(EventEnds { listener, peer, _node: node })))
    }

    /// The peer's inboxes the outlet itself notifies (none when the event does it).
    fn outlet_inboxes<'a>(&self, peer: &'a str) -> Vec<&'a str> {
        match self {
            Wake::Bus => vec![peer],
            Wake::Iceoryx2Event(_) => vec![],
        }
    }

    fn notify_peer(&self) -> Result<(), Error> {
        if let Wake::Iceoryx2Event(ends) = self {
            ends.peer.notify().map_err(|e| Error::Internal(format!("notify: {e:?}")))?;
        }
        Ok(())
    }

    /// Waits for the next sample on `inlet`; an error after [`SILENCE`] without one (the
    /// peer is gone: neither side may wait for ever).
    fn next<T: common::os::bus::Payload>(&self, bus: &Endpoint, inlet: &Inlet<T>) -> Result<T, Error> {
        let since = std::time::Instant::now();
        loop {
            if let Some(v) = inlet.receive()? {
                return Ok(v);
            }
            if since.elapsed() > SILENCE {
                return Err(Error::Internal(format!("the ping-pong's peer sent nothing for {SILENCE:?}")));
            }
            if common::os::signals::stop_requested() {
                return Err(Error::Internal("the ping-pong was stopped by a signal".into()));
            }
            match self {
                Wake::Bus => bus.wait(Duration::from_millis(100))?,
                Wake::Iceoryx2Event(ends) => shm::wait_event(&ends.listener, Duration::from_millis(100))?,
            }
        }
    }
}

/// A `State` carrying only its tick (the payload size is what matters).
pub fn state_with_tick(tick: u64) -> State {
    State { tick, ..State::default() }
}

/// What carries a ping-pong and wakes its ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FloorBus {
    /// iceoryx2, each side woken through its futex inbox, as the loop is.
    Iceoryx2,
    /// iceoryx2, each side woken through an iceoryx2 event service (event waits).
    Iceoryx2Event,
    /// Zenoh on loopback TCP, the echo waiting as the loop's controller does.
    Zenoh,
    /// Zenoh on loopback TCP, the echo answering inside Zenoh's callback.
    ZenohInCallback,
}

impl FloorBus {
    fn is_zenoh(self) -> bool {
        matches!(self, FloorBus::Zenoh | FloorBus::ZenohInCallback)
    }
}

/// What a ping-pong measured [ns], `n` samples each: the round trip and its hops.
pub struct Hops {
    /// Ping sent → pong held by the leader.
    pub round_trip: Histogram<u64>,
    /// The leader's send call alone (over Zenoh: the put, its TCP write included).
    pub send: Histogram<u64>,
    /// Ping sent → the echo holds it (its waiting thread, or Zenoh's callback).
    pub ping: Histogram<u64>,
    /// Pong sent → the leader's waiting thread holds it.
    pub pong: Histogram<u64>,
}

/// The floor's Zenoh links: lossless (congestion blocks, as in lockstep), plain TCP.
fn links(listen: Vec<String>, connect: Vec<String>) -> net::Links {
    net::Links { listen, connect, lossless: true, who: None, files: Default::default() }
}

/// The leader's route and, over Zenoh, the locator the echo connects to: the leader
/// listens on a free loopback port.
fn leader_route(run_id: &str, bus: FloorBus, hold: usize) -> Result<(Route, Option<String>), Error> {
    if !bus.is_zenoh() {
        return Ok((Route { hold, ..Route::shm(run_id) }, None));
    }
    let addr = std::net::TcpListener::bind(crate::run::args::DEFAULT_LISTEN)
        .and_then(|l| l.local_addr())
        .map_err(|e| Error::io("find a free loopback port for the Zenoh floor", e))?;
    let at = net::locator(net::Scheme::Tcp, addr);
    Ok((Route { net: Some(links(vec![at.clone()], vec![])), ..Route::shm(run_id) }, Some(at)))
}

/// The echo's route: the leader's run, over Zenoh connected to `connect`.
fn echo_route(run_id: &str, connect: Option<&str>, hold: usize) -> Route {
    Route { net: connect.map(|c| links(vec![], vec![c.to_owned()])), hold, ..Route::shm(run_id) }
}

/// A peer process of the floor: `supervisor bench-peer` with `args`.
fn spawn_peer(args: &[&str]) -> Result<std::process::Child, Error> {
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    let mut cmd = std::process::Command::new(&exe);
    cmd.arg("bench-peer").args(args);
    cmd.spawn().map_err(|source| Error::Spawn { program: exe.display().to_string(), source })
}

/// A peer process that is killed and reaped if it is still running when this is
/// dropped (an error on the way, a peer that never answered); [`PeerGuard::finish`]
/// waits for it to leave by itself.
struct PeerGuard(std::process::Child);

impl PeerGuard {
    /// Waits for the peer to leave; an error if it failed (`what` it is).
    fn finish(mut self, what: &str) -> Result<(), Error> {
        match self.0.wait() {
            Ok(status) if status.success() => Ok(()),
            Ok(status) => Err(Error::Internal(format!("the ping-pong's {what} ended badly ({status})"))),
            Err(e) => Err(Error::io("wait for the ping-pong's peer", e)),
        }
    }
}

impl Drop for PeerGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// The third process of a floor with a reader, once it has subscribed to both services
/// (`others` subscribers of each were there before it).
fn start_reader(ep: &Endpoint, run_id: &str, hold: &str, others: usize) -> Result<PeerGuard, Error> {
    let mut reader = PeerGuard(spawn_peer(&["pingpong-reader", "--run-id", run_id, "--hold", hold])?);
    let since = std::time::Instant::now();
    while ep.subscribers::<State>(PING)? <= others || ep.subscribers::<Control>(PONG)? <= others {
        if let Ok(Some(status)) = reader.0.try_wait() {
            return Err(Error::Internal(format!("the ping-pong's reader ended ({status}) before it subscribed")));
        }
        if since.elapsed() > SILENCE {
            return Err(Error::Internal(format!("the ping-pong's reader did not subscribe within {SILENCE:?}")));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(reader)
}

/// When a floor's reader subscribes: iceoryx2 delivers a sample to its subscribers in
/// the order they came, so the first one's delivery is on everybody's path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReaderOrder {
    /// Before the two ends (`supervisor bench --floor-reader-first`).
    First,
    /// After them, as the supervisor subscribes after the loop's processes.
    Last,
}

/// How a floor is set up beyond its bus: each subscriber's buffer (`hold` samples, as
/// in `bus::Route`) and whether a third process reads every sample as the supervisor's
/// ledger reads the loop's (`reader`; iceoryx2 only), subscribing when.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// Samples each subscriber holds.
    pub hold: usize,
    /// A third process reads every ping and pong (iceoryx2 only).
    pub reader: Option<ReaderOrder>,
}

impl Setup {
    /// The smallest buffers, no reader: the bus alone.
    pub const BARE: Setup = Setup { hold: common::os::bus::BUFFER, reader: None };
}

/// The leader: `n` round trips after `warmup` over `bus`, and their hops.
pub fn lead(run_id: &str, n: u64, warmup: u64, wait: WaitMode, bus: FloorBus, setup: Setup) -> Result<Hops, Error> {
    let (route, connect) = leader_route(run_id, bus, setup.hold)?;
    let ep = Endpoint::open(&route, "bench-leader", INBOX_LEADER, wait)?;
    let wake = Wake::open(bus == FloorBus::Iceoryx2Event, run_id, "bench-leader", INBOX_LEADER, INBOX_ECHO)?;
    let hold = setup.hold.to_string();
    let order = setup.reader.filter(|_| !bus.is_zenoh());
    let reader = match order {
        Some(ReaderOrder::First) => Some(start_reader(&ep, run_id, &hold, 0)?),
        _ => None,
    };
    let ping = ep.outlet::<State>(PING, &wake.outlet_inboxes(INBOX_ECHO))?;
    let pong = ep.inlet::<Control>(PONG)?;
    let (w, b) = (crate::spelling::kebab(&wait), crate::spelling::kebab(&bus));
    let mut args = vec!["pingpong", "--run-id", run_id, "--wait", &w, "--bus", &b, "--hold", &hold];
    if let Some(c) = &connect {
        args.extend(["--connect", c]);
    }
    let mut echo = PeerGuard(spawn_peer(&args)?);
    let reader = match order {
        Some(ReaderOrder::Last) => {
            let since = std::time::Instant::now();
            while ep.subscribers::<State>(PING)? < 1 && since.elapsed() < SILENCE {
                std::thread::sleep(Duration::from_millis(1));
            }
            Some(start_reader(&ep, run_id, &hold, 1)?)
        }
        _ => reader,
    };
    let readers = 1 + usize::from(reader.is_some());
    let measured = exchange(&ep, &wake, (&ping, &pong), (n, warmup), &mut echo.0, readers)?;
    let _ = ping.send(state_with_tick(STOP));
    let _ = wake.notify_peer();
    echo.finish("echo")?;
    if let Some(r) = reader {
        r.finish("reader")?;
    }
    Ok(measured)
}

/// The leader's side once the echo is spawned: waits until it is connected (or gone),
/// then `warmup + n` round trips.
fn exchange(
    ep: &Endpoint,
    wake: &Wake,
    (ping, pong): (&Outlet<State>, &Inlet<Control>),
    (n, warmup): (u64, u64),
    echo: &mut std::process::Child,
    readers: usize,
) -> Result<Hops, Error> {
    let since = std::time::Instant::now();
    while ep.subscribers::<State>(PING)? < readers || ep.publishers::<Control>(PONG)? < 1 {
        if let Ok(Some(status)) = echo.try_wait() {
            return Err(Error::Internal(format!("the ping-pong's echo ended ({status}) before it connected")));
        }
        if since.elapsed() > SILENCE {
            return Err(Error::Internal(format!("the ping-pong's echo did not connect within {SILENCE:?}")));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let h = super::histogram;
    let mut hops = Hops { round_trip: h(), send: h(), ping: h(), pong: h() };
    for i in 0..warmup + n {
        let t0 = now_ns();
        ping.send(State { publish_ns: t0, ..state_with_tick(i) })?;
        let sent = now_ns();
        wake.notify_peer()?;
        let c = wake.next(ep, pong)?;
        let back = now_ns();
        if c.tick != i {
            return Err(Error::Internal(format!("ping-pong out of order: sent {i}, got {}", c.tick)));
        }
        // One clock: the echo held the ping after it was sent and answered before the
        // pong came back, so the hops add up to the round trip.
        if !(t0 <= c.receive_ns && c.receive_ns <= c.publish_ns && c.publish_ns <= back) {
            return Err(Error::Internal(format!(
                "ping-pong tick {i}: the echo held it at {} and answered at {}, not between {t0} and {back}",
                c.receive_ns, c.publish_ns
            )));
        }
        if i >= warmup {
            hops.round_trip.saturating_record((back - t0).max(1));
            hops.send.saturating_record((sent - t0).max(1));
            hops.ping.saturating_record(c.state_latency_ns.max(1));
            hops.pong.saturating_record(back.saturating_sub(c.publish_ns).max(1));
        }
    }
    Ok(hops)
}

/// The echo's answer to `s`, held since `received` [ns]: its tick and the times of the hop.
fn answer(s: &State, received: u64) -> Control {
    Control {
        tick: s.tick,
        receive_ns: received,
        state_latency_ns: received.saturating_sub(s.publish_ns),
        publish_ns: now_ns(),
        ..Control::default()
    }
}

/// The echo peer (`supervisor bench-peer pingpong`): answers each ping with a `Control`.
pub fn echo(run_id: &str, wait: WaitMode, bus: FloorBus, connect: Option<&str>, hold: usize) -> Result<(), Error> {
    common::os::signals::install_child_handlers();
    let ep = Endpoint::open(&echo_route(run_id, connect, hold), "bench-echo", INBOX_ECHO, wait)?;
    if bus == FloorBus::ZenohInCallback {
        return echo_in_callback(&ep);
    }
    let wake = Wake::open(bus == FloorBus::Iceoryx2Event, run_id, "bench-echo", INBOX_ECHO, INBOX_LEADER)?;
    let ping = ep.inlet::<State>(PING)?;
    let pong = ep.outlet::<Control>(PONG, &wake.outlet_inboxes(INBOX_LEADER))?;
    loop {
        let s = wake.next(&ep, &ping)?;
        let received = now_ns();
        if s.tick == STOP || common::os::signals::stop_requested() {
            return Ok(());
        }
        pong.send(answer(&s, received))?;
        wake.notify_peer()?;
    }
}

/// The echo answering each ping inside Zenoh's subscriber callback, on Zenoh's receive
/// thread: no queue and no wake-up on its side, what a Zenoh user's own callback sees.
fn echo_in_callback(ep: &Endpoint) -> Result<(), Error> {
    let port = ep.zenoh().ok_or_else(|| Error::Internal("the in-callback echo needs a Zenoh endpoint".into()))?;
    let pong = port.outlet::<Control>(PONG, &[INBOX_LEADER])?;
    let (done, finished) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
    let last = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(now_ns()));
    let heard = last.clone();
    let ping = port.on_each::<State>(PING, move |s| {
        let received = now_ns();
        heard.store(received, std::sync::atomic::Ordering::Relaxed);
        if s.tick == STOP {
            let _ = done.try_send(Ok(()));
        } else if let Err(e) = pong.send_notifying(answer(&s, received), 1) {
            let _ = done.try_send(Err(e.to_string()));
        }
    })?;
    loop {
        match finished.recv_timeout(Duration::from_millis(100)) {
            Ok(r) => return r.map_err(|e| Error::Internal(format!("the in-callback echo's put: {e}"))),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if !common::os::signals::stop_requested() => {
                if ping.malformed() > 0 {
                    return Err(Error::Internal("the in-callback echo got pings of another size".into()));
                }
                let quiet = now_ns().saturating_sub(last.load(std::sync::atomic::Ordering::Relaxed));
                if Duration::from_nanos(quiet) > SILENCE {
                    return Err(Error::Internal(format!("the ping-pong's leader sent nothing for {SILENCE:?}")));
                }
            }
            Err(_) => return Ok(()),
        }
    }
}

/// The reader peer (`supervisor bench-peer pingpong-reader`): takes every ping and pong
/// off the bus the way the supervisor's ledger takes the loop's states and controls,
/// all that waits, once a millisecond (not notified), until the leader's last ping.
pub fn reader(run_id: &str, hold: usize) -> Result<(), Error> {
    common::os::signals::install_child_handlers();
    let route = Route { hold, ..Route::shm(run_id) };
    let ep = Endpoint::open(&route, "bench-reader", INBOX_READER, WaitMode::Event)?;
    let (pings, pongs) = (ep.inlet::<State>(PING)?, ep.inlet::<Control>(PONG)?);
    let mut heard = std::time::Instant::now();
    loop {
        while let Some(s) = pings.receive()? {
            if s.tick == STOP {
                return Ok(());
            }
            heard = std::time::Instant::now();
        }
        while pongs.receive()?.is_some() {}
        if heard.elapsed() > SILENCE {
            return Err(Error::Internal(format!("the ping-pong's reader heard nothing for {SILENCE:?}")));
        }
        if common::os::signals::stop_requested() {
            return Ok(());
        }
        ep.wait(Duration::from_millis(1))?;
    }
}
