//! The transport's floor: a bare iceoryx2 ping-pong between two processes with the loop's
//! own payloads (a `State` out, a `Control` back), the same ports, inboxes and wait
//! strategy as the loop (`bus::Endpoint`: a futex word per inbox), and no law, no
//! physics, no third process. Without `futex` (event waits), each side is woken
//! through an iceoryx2 event service instead, as the loop was before, so the bench
//! shows what the futex inbox saves.

use std::time::Duration;

use common::error::Error;
use common::msg::{Control, State};
use common::options::WaitMode;
use common::os::bus::shm::{self, Svc};
use common::os::bus::{Endpoint, Inlet, Route};
use common::os::clock::now_ns;
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;

const PING: &str = "cmm/bench/ping";
const PONG: &str = "cmm/bench/pong";
const INBOX_LEADER: &str = "cmm/bench/inbox/leader";
const INBOX_ECHO: &str = "cmm/bench/inbox/echo";
/// Tick value that tells the echo to leave.
const STOP: u64 = u64::MAX;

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

    /// Waits for the next sample on `inlet`.
    fn next<T: common::os::bus::Payload>(&self, bus: &Endpoint, inlet: &Inlet<T>) -> Result<T, Error> {
        loop {
            if let Some(v) = inlet.receive()? {
                return Ok(v);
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

/// The leader: `n` round trips after `warmup`, the round-trip times in ns. Woken through
/// the loop's inboxes, or with `iceoryx2_event` (event waits) through iceoryx2 events.
pub fn lead(run_id: &str, n: u64, warmup: u64, wait: WaitMode, iceoryx2_event: bool) -> Result<Histogram<u64>, Error> {
    let bus = Endpoint::open(&Route::shm(run_id), "bench-leader", INBOX_LEADER, wait)?;
    let wake = Wake::open(iceoryx2_event, run_id, "bench-leader", INBOX_LEADER, INBOX_ECHO)?;
    let ping = bus.outlet::<State>(PING, &wake.outlet_inboxes(INBOX_ECHO))?;
    let pong = bus.inlet::<Control>(PONG)?;
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    let mut args = vec!["bench-peer", "pingpong", "--run-id", run_id, "--wait"];
    let w = crate::spelling::kebab(&wait);
    args.push(&w);
    if iceoryx2_event {
        args.push("--iceoryx2-event");
    }
    let mut echo = std::process::Command::new(&exe)
        .args(&args)
        .spawn()
        .map_err(|source| Error::Spawn { program: exe.display().to_string(), source })?;
    while bus.subscribers::<State>(PING)? < 1 || bus.publishers::<Control>(PONG)? < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("bounds");
    for i in 0..warmup + n {
        let t0 = now_ns();
        ping.send(state_with_tick(i))?;
        wake.notify_peer()?;
        let c = wake.next(&bus, &pong)?;
        let rtt = now_ns() - t0;
        if c.tick != i {
            return Err(Error::Internal(format!("ping-pong out of order: sent {i}, got {}", c.tick)));
        }
        if i >= warmup {
            h.saturating_record(rtt.max(1));
        }
    }
    ping.send(state_with_tick(STOP))?;
    wake.notify_peer()?;
    let _ = echo.wait();
    Ok(h)
}

/// The echo peer (`supervisor bench-peer pingpong`): answers each ping with a `Control`.
pub fn echo(run_id: &str, wait: WaitMode, iceoryx2_event: bool) -> Result<(), Error> {
    common::os::signals::install_child_handlers();
    let bus = Endpoint::open(&Route::shm(run_id), "bench-echo", INBOX_ECHO, wait)?;
    let wake = Wake::open(iceoryx2_event, run_id, "bench-echo", INBOX_ECHO, INBOX_LEADER)?;
    let ping = bus.inlet::<State>(PING)?;
    let pong = bus.outlet::<Control>(PONG, &wake.outlet_inboxes(INBOX_LEADER))?;
    let mut reply = Control::default();
    loop {
        let s = wake.next(&bus, &ping)?;
        if s.tick == STOP || common::os::signals::stop_requested() {
            return Ok(());
        }
        reply.tick = s.tick;
        pong.send(reply)?;
        wake.notify_peer()?;
    }
}
