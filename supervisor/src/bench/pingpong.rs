//! The transport's floor: a bare iceoryx2 ping-pong between two processes with the loop's
//! own payloads (a `State` out, a `Control` back), the same ports, inbox events and wait
//! strategy as the loop (`bus::Endpoint`), and no law, no physics, no third process.

use std::time::Duration;

use common::bus::{Endpoint, Inlet, Route};
use common::clock::now_ns;
use common::error::Error;
use common::live::WaitMode;
use common::msg::{Control, State};
use hdrhistogram::Histogram;

const PING: &str = "cmm/bench/ping";
const PONG: &str = "cmm/bench/pong";
const INBOX_LEADER: &str = "cmm/bench/inbox/leader";
const INBOX_ECHO: &str = "cmm/bench/inbox/echo";
/// Tick value that tells the echo to leave.
const STOP: u64 = u64::MAX;

/// Waits for the next sample on `inlet` with the endpoint's wait strategy.
fn next<T: common::bus::Payload>(bus: &Endpoint, inlet: &Inlet<T>) -> Result<T, Error> {
    loop {
        if let Some(v) = inlet.receive()? {
            return Ok(v);
        }
        bus.wait(Duration::from_millis(100))?;
    }
}

/// A `State` carrying only its tick (the payload size is what matters).
pub fn state_with_tick(tick: u64) -> State {
    State { tick, ..State::default() }
}

/// The leader: `n` round trips after `warmup`, the round-trip times in ns.
pub fn lead(run_id: &str, n: u64, warmup: u64, wait: WaitMode) -> Result<Histogram<u64>, Error> {
    let bus = Endpoint::open(&Route::shm(run_id), "bench-leader", INBOX_LEADER, wait)?;
    let ping = bus.outlet::<State>(PING, &[INBOX_ECHO])?;
    let pong = bus.inlet::<Control>(PONG)?;
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    let mut echo = std::process::Command::new(&exe)
        .args(["bench-peer", "pingpong", "--run-id", run_id, "--wait", crate::report::kebab(&wait).as_str()])
        .spawn()
        .map_err(|source| Error::Spawn { program: exe.display().to_string(), source })?;
    while bus.subscribers::<State>(PING)? < 1 || bus.publishers::<Control>(PONG)? < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("bounds");
    for i in 0..warmup + n {
        let t0 = now_ns();
        ping.send(state_with_tick(i))?;
        let c = next(&bus, &pong)?;
        let rtt = now_ns() - t0;
        if c.tick != i {
            return Err(Error::Internal(format!("ping-pong out of order: sent {i}, got {}", c.tick)));
        }
        if i >= warmup {
            h.saturating_record(rtt.max(1));
        }
    }
    ping.send(state_with_tick(STOP))?;
    let _ = echo.wait();
    Ok(h)
}

/// The echo peer (`supervisor bench-peer pingpong`): answers each ping with a `Control`.
pub fn echo(run_id: &str, wait: WaitMode) -> Result<(), Error> {
    common::signals::install_child_handlers();
    let bus = Endpoint::open(&Route::shm(run_id), "bench-echo", INBOX_ECHO, wait)?;
    let ping = bus.inlet::<State>(PING)?;
    let pong = bus.outlet::<Control>(PONG, &[INBOX_LEADER])?;
    let mut reply = Control::default();
    loop {
        let s = next(&bus, &ping)?;
        if s.tick == STOP || common::signals::stop_requested() {
            return Ok(());
        }
        reply.tick = s.tick;
        pong.send(reply)?;
    }
}
