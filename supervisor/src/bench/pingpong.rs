//! The transport's floor: a bare iceoryx2 ping-pong between two processes with the loop's
//! own payloads (a `State` out, a `Control` back), the same QoS, inbox events and wait
//! strategy as the loop, and no law, no physics, no third process.

use common::bus::{self, Svc};
use common::clock::now_ns;
use common::live::WaitMode;
use common::msg::{Control, State};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;

const PING: &str = "cmm/bench/ping";
const PONG: &str = "cmm/bench/pong";
const INBOX_LEADER: &str = "cmm/bench/inbox/leader";
const INBOX_ECHO: &str = "cmm/bench/inbox/echo";
/// Tick value that tells the echo to leave.
const STOP: u64 = u64::MAX;

/// Waits for the next sample on `sub` with `wait`.
fn next<T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend>(
    sub: &Subscriber<Svc, T, ()>,
    inbox: &Listener<Svc>,
    wait: WaitMode,
) -> Result<T, String> {
    loop {
        if let Some(v) = bus::receive(sub)? {
            return Ok(v);
        }
        match wait {
            WaitMode::Spin => std::hint::spin_loop(),
            WaitMode::Event => bus::wait(inbox, std::time::Duration::from_millis(100))?,
        }
    }
}

/// A `State` carrying only its tick (the payload size is what matters).
pub fn state_with_tick(tick: u64) -> State {
    State { tick, ..State::default() }
}

/// The leader: `n` round trips after `warmup`, the round-trip times in ns.
pub fn lead(run_id: &str, n: u64, warmup: u64, wait: WaitMode) -> Result<Histogram<u64>, String> {
    let cfg = bus::config(run_id)?;
    let node = bus::node(&cfg, "bench-leader")?;
    let ping = bus::publisher::<State>(&node, PING)?;
    let pong = bus::subscriber::<Control>(&node, PONG)?;
    let inbox = bus::listener(&node, INBOX_LEADER)?;
    let to_echo = bus::notifier(&node, INBOX_ECHO)?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut echo = std::process::Command::new(exe)
        .args(["bench-peer", "pingpong", "--run-id", run_id, "--wait", crate::sim_cmd::kebab(&wait).as_str()])
        .spawn()
        .map_err(|e| format!("cannot start the echo: {e}"))?;
    while bus::subscribers::<State>(&node, PING)? < 1 || bus::publishers::<Control>(&node, PONG)? < 1 {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("bounds");
    for i in 0..warmup + n {
        let t0 = now_ns();
        bus::send(&ping, state_with_tick(i), &[&to_echo])?;
        let c = next(&pong, &inbox, wait)?;
        let rtt = now_ns() - t0;
        if c.tick != i {
            return Err(format!("ping-pong out of order: sent {i}, got {}", c.tick));
        }
        if i >= warmup {
            h.saturating_record(rtt.max(1));
        }
    }
    bus::send(&ping, state_with_tick(STOP), &[&to_echo])?;
    let _ = echo.wait();
    Ok(h)
}

/// The echo peer (`supervisor bench-peer pingpong`): answers each ping with a `Control`.
pub fn echo(run_id: &str, wait: WaitMode) -> Result<(), String> {
    common::signals::install_child_handlers();
    let cfg = bus::config(run_id)?;
    let node = bus::node(&cfg, "bench-echo")?;
    let ping = bus::subscriber::<State>(&node, PING)?;
    let pong = bus::publisher::<Control>(&node, PONG)?;
    let inbox = bus::listener(&node, INBOX_ECHO)?;
    let to_leader = bus::notifier(&node, INBOX_LEADER)?;
    let mut reply = Control::default();
    loop {
        let s = next(&ping, &inbox, wait)?;
        if s.tick == STOP || common::signals::stop_requested() {
            return Ok(());
        }
        reply.tick = s.tick;
        bus::send(&pong, reply, &[&to_leader])?;
    }
}
