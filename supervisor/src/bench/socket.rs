//! The baseline a user would write without shared memory: the same loop (the same
//! `Machine`, the same law, the same samples) with the controller in another process
//! over a Unix domain stream socket. Blocking reads stand for `--wait event`,
//! non-blocking reads polled in a loop for `--wait spin`.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};

use common::config::Experiment;
use common::control::{ControlLaw, Measurement};
use common::error::Error;
use common::machine::Machine;
use common::model::V3;
use common::msg::{Control, State};
use common::options::WaitMode;
use common::os::clock::now_ns;
use common::trace::TraceRow;
use hdrhistogram::Histogram;

/// Reads one sample's bytes (a `Pod` sample: every bit pattern is a valid value).
fn read_sample<T: bytemuck::Pod>(s: &mut UnixStream, wait: WaitMode) -> std::io::Result<T> {
    let mut v = T::zeroed();
    let buf = bytemuck::bytes_of_mut(&mut v);
    let mut got = 0;
    while got < buf.len() {
        match s.read(&mut buf[got..]) {
            Ok(0) => return Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "peer closed")),
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && wait == WaitMode::Spin => std::hint::spin_loop(),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(v)
}

/// How long the socket controller has to connect (it starts in milliseconds).
const ACCEPT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// The connection of `peer` on `listener`, or an error if it exits first or does not
/// connect within `timeout`: a peer that died must not hang the bench.
fn accept_from(
    listener: &UnixListener,
    peer: &mut std::process::Child,
    timeout: std::time::Duration,
) -> Result<UnixStream, Error> {
    let io = |e: std::io::Error| Error::Internal(format!("the socket baseline's accept: {e}"));
    listener.set_nonblocking(true).map_err(io)?;
    let until = std::time::Instant::now() + timeout;
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).map_err(io)?;
                return Ok(stream);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(io(e)),
        }
        if let Some(status) = peer.try_wait().map_err(io)? {
            return Err(Error::Internal(format!("the socket controller ended ({status}) before it connected")));
        }
        if std::time::Instant::now() > until {
            return Err(Error::Internal(format!("the socket controller did not connect within {timeout:?}")));
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// What the socket loop measured [ns], one sample per tick.
pub struct SocketHops {
    /// Sense → actuate: the state written → the control read back.
    pub round_trip: Histogram<u64>,
    /// The state's hop alone: written → the controller's read returns.
    pub state: Histogram<u64>,
}

/// Runs the experiment's loop for `exp.ticks()` ticks with the law in a peer process;
/// returns the round trips and state hops, and the trace rows to `sink`.
pub fn run(exp: &Experiment, wait: WaitMode, mut sink: impl FnMut(&TraceRow)) -> Result<SocketHops, Error> {
    // The socket's directory, removed on every way out.
    let scratch = crate::run::child::Scratch::new("cmm-bench-socket")?;
    let path = scratch.0.join(format!("loop-{}.sock", crate::spelling::kebab(&wait)));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).map_err(|e| Error::Internal(format!("bind {}: {e}", path.display())))?;
    let spec = common::spec::Spec::new(
        "socket",
        exp.clone(),
        common::options::LiveOptions { clock: common::options::ClockMode::Lockstep, wait, ..Default::default() },
    );
    let exe = std::env::current_exe().map_err(|e| Error::Internal(e.to_string()))?;
    let mut peer = std::process::Command::new(exe)
        .args(["bench-peer", "socket-controller", "--socket"])
        .arg(&path)
        .args(["--spec", &spec.to_json()])
        .spawn()
        .map_err(|e| Error::Internal(format!("cannot start the socket controller: {e}")))?;
    let mut stream = match accept_from(&listener, &mut peer, ACCEPT_TIMEOUT) {
        Ok(s) => s,
        Err(e) => {
            let _ = peer.kill();
            let _ = peer.wait();
            return Err(e);
        }
    };
    stream.set_nonblocking(wait == WaitMode::Spin).map_err(|e| Error::Internal(e.to_string()))?;
    let truth = exp.params();
    let law = exp.law(); // only for the Lyapunov column; the peer runs the real one
    let dt = exp.period();
    let mut machine = Machine::new(truth, exp.initial_state(), dt, exp.substeps);
    let mut h = SocketHops { round_trip: super::histogram(), state: super::histogram() };
    for k in 0..exp.ticks() {
        let x = machine.measurement();
        let mut st = crate::bench::pingpong::state_with_tick(k);
        st.t = exp.time_of(k);
        st.q = x.q.into();
        st.dq = x.dq.into();
        st.ddq = x.ddq.into();
        let t0 = now_ns();
        st.publish_ns = t0;
        stream.write_all(bytemuck::bytes_of(&st)).map_err(|e| Error::Internal(format!("socket write: {e}")))?;
        let c: Control = read_sample(&mut stream, wait).map_err(|e| Error::Internal(format!("socket read: {e}")))?;
        h.round_trip.saturating_record((now_ns() - t0).max(1));
        h.state.saturating_record(c.state_latency_ns.max(1));
        if c.tick != k {
            return Err(Error::Internal(format!("socket loop out of order: tick {k}, answer {}", c.tick)));
        }
        let out = common::control::ControlOutput { tau: V3::from(c.tau), s: V3::from(c.s), estimates: c.estimates };
        // Every answer is applied at its tick; D = 0, no change: as `sim` has it.
        let from = common::trace::Provenance {
            control_tick: k,
            disturbance_tick: common::plant_policy::NO_CONTROL,
            safe: false,
            tuning: 0,
        };
        sink(&common::sim::trace_row(&law, &truth, exp, k, &x, &out, V3::zeros(), from));
        machine.step(&out.tau, &V3::zeros());
    }
    drop(stream);
    let _ = peer.wait();
    Ok(h)
}

/// The controller peer (`supervisor bench-peer socket-controller`).
pub fn controller(path: &std::path::Path, spec: &common::spec::Spec) -> Result<(), Error> {
    common::os::signals::install_child_handlers();
    let mut stream =
        UnixStream::connect(path).map_err(|e| Error::Internal(format!("connect {}: {e}", path.display())))?;
    stream.set_nonblocking(spec.live.wait == WaitMode::Spin).map_err(|e| Error::Internal(e.to_string()))?;
    let exp = &spec.experiment;
    let mut law = exp.law();
    let dt = exp.period();
    loop {
        let st: State = match read_sample(&mut stream, spec.live.wait) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(Error::io("socket read", e)),
        };
        let receive_ns = now_ns();
        let x = Measurement { q: V3::from(st.q), dq: V3::from(st.dq), ddq: V3::from(st.ddq) };
        let out = law.step(exp.time_of(st.tick), &x, dt);
        let c = Control {
            tick: st.tick,
            tau: out.tau.into(),
            s: out.s.into(),
            estimates: out.estimates,
            receive_ns,
            state_latency_ns: receive_ns.saturating_sub(st.publish_ns),
            compute_ns: now_ns() - receive_ns,
            publish_ns: now_ns(),
            ..Control::default()
        };
        stream.write_all(bytemuck::bytes_of(&c)).map_err(|e| Error::Internal(e.to_string()))?;
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    fn listener(tag: &str) -> (crate::run::child::Scratch, UnixListener) {
        let scratch = crate::run::child::Scratch::new(tag).unwrap();
        let l = UnixListener::bind(scratch.0.join("s.sock")).unwrap();
        (scratch, l)
    }

    /// A peer that exits without connecting, or never connects, ends the wait with an
    /// error naming which; the bench does not hang on it.
    #[test]
    fn accept_gives_up_on_a_peer_that_ended_or_never_connects() {
        let (_d, l) = listener("cmm-accept-ended");
        let mut ended = std::process::Command::new("true").spawn().unwrap();
        let e = accept_from(&l, &mut ended, Duration::from_secs(30)).unwrap_err().to_string();
        assert!(e.contains("ended") && e.contains("before it connected"), "{e}");

        let (_d, l) = listener("cmm-accept-silent");
        let mut silent = std::process::Command::new("sleep").arg("30").spawn().unwrap();
        let e = accept_from(&l, &mut silent, Duration::from_millis(200)).unwrap_err().to_string();
        let _ = silent.kill();
        let _ = silent.wait();
        assert!(e.contains("did not connect within 200ms"), "{e}");
    }
}
