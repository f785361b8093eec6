//! The round-trip part of `supervisor bench`, per wait strategy (lockstep, `--ticks`
//! ticks): the full loop (real `plant` and `controller` processes and laws, sense →
//! actuate as the plant sees it), over iceoryx2, over Zenoh on loopback and with the
//! injector answering too; the floor (a bare iceoryx2 ping-pong with the same payloads
//! and waits, also woken through iceoryx2's event and a semaphore); the baseline (the
//! same loop over a Unix socket); and, event-driven, the same on one CPU.

use std::io::Write;

use common::config::{Experiment, ExperimentArgs};
use common::error::Error;
use common::options::{ClockMode, Transport, WaitMode};
use serde::Serialize;

use super::{live_run, pingpong, ratio, sem_floor, socket, BenchArgs, Stats};
use crate::run::args::LiveArgs;
use crate::run::child::ChildRun;

/// Loop, floor and socket baseline with both ends on one CPU (event waits): no wake-up
/// crosses cores, so what is left is each mechanism's own cost, not the VM's IPI.
#[derive(Debug, Clone, Serialize)]
pub struct OneCpu {
    /// The CPU (the last allowed one, where `--pin` puts an event-driven loop).
    pub cpu: usize,
    /// The full loop with `--pin`.
    pub loop_iceoryx2: Stats,
    /// The bare ping-pong, leader and echo on the CPU (the loop's futex inboxes).
    pub floor_pingpong: Stats,
    /// The same ping-pong woken through iceoryx2 events instead.
    pub floor_pingpong_iceoryx2_event: Stats,
    /// The socket loop, leader and controller on the CPU.
    pub socket_loop: Stats,
    /// socket / loop at p50 (> 1: the loop is faster).
    pub socket_over_loop_p50: f64,
    /// ... at p99.
    pub socket_over_loop_p99: f64,
    /// loop / floor at p50.
    pub loop_over_floor_p50: f64,
}

/// The round-trip part for one wait strategy.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    /// Event waits: the same three on one CPU (`None` for spin: two spinners cannot
    /// share a CPU).
    pub one_cpu: Option<OneCpu>,
    /// Wait strategy.
    pub wait: WaitMode,
    /// Full loop over iceoryx2 (sense → actuate).
    pub loop_iceoryx2: Stats,
    /// Bare iceoryx2 ping-pong.
    pub floor_pingpong: Stats,
    /// The loop over a Unix domain socket.
    pub socket_loop: Stats,
    /// The same loop over Zenoh on loopback (`--transport zenoh`): TCP, three processes.
    pub loop_zenoh: Stats,
    /// Zenoh loop / socket loop at p50.
    pub zenoh_over_socket_p50: f64,
    /// ... at p99.
    pub zenoh_over_socket_p99: f64,
    /// The ping-pong floor woken through iceoryx2 events instead of the loop's futex
    /// inboxes (event waits only).
    pub floor_pingpong_iceoryx2_event: Option<Stats>,
    /// The ping-pong floor with a shared-memory semaphore as the event (event waits only).
    pub floor_pingpong_semaphore: Option<Stats>,
    /// Share of a core its leader used (the semaphore's timed wait polls).
    pub floor_pingpong_semaphore_cpu: Option<f64>,
    /// loop / floor at p50.
    pub loop_over_floor_p50: f64,
    /// loop / floor at p99.
    pub loop_over_floor_p99: f64,
    /// socket / loop at p50.
    pub socket_over_loop_p50: f64,
    /// socket / loop at p99.
    pub socket_over_loop_p99: f64,
    /// The full loop with `D > 0`: sense → control held.
    pub loop_with_disturbance: Stats,
    /// ... and sense → disturbance held (the injector's answer).
    pub disturbance_latency: Stats,
    /// disturbance latency / sense → actuate (both with `D > 0`) at p50.
    pub disturbance_over_control_p50: f64,
    /// ... at p99.
    pub disturbance_over_control_p99: f64,
}

/// The ping-pong floor of run `id` (its files removed after, whatever the outcome).
fn floor(id: &str, exp: &Experiment, wait: WaitMode, iceoryx2_event: bool) -> Result<Stats, Error> {
    let h = pingpong::lead(id, exp.ticks(), 1000.min(exp.ticks()), wait, iceoryx2_event);
    common::os::bus::remove_run_files(id);
    Ok(Stats::of(&h?))
}

/// Loop, floor and socket baseline on one CPU (event waits). The loop (`pinned_loop`:
/// the D = 0 loop with `--pin`) places itself; the floor's and the baseline's
/// leaders are this thread, bound to the CPU while they run, and their peers inherit the
/// binding when they are spawned.
fn one_cpu_round_trip(exp: &Experiment, pinned_loop: &ChildRun, w: &str) -> Result<OneCpu, Error> {
    let cpu = common::os::rt::event_loop_cpu();
    let loop_iceoryx2 = Stats::of_summary(&live_run(pinned_loop)?, "sense_to_actuate")?;
    let (floor_pingpong, floor_pingpong_iceoryx2_event, socket_loop) = {
        let _pin = common::os::rt::PinnedThread::to(cpu)
            .ok_or_else(|| Error::Internal(format!("cannot bind the bench to CPU {cpu}")))?;
        let id = format!("benchpp{}-{w}-pin", std::process::id());
        (
            floor(&id, exp, WaitMode::Event, false)?,
            floor(&id, exp, WaitMode::Event, true)?,
            Stats::of(&socket::run(exp, WaitMode::Event, |_| {})?),
        )
    };
    Ok(OneCpu {
        cpu,
        socket_over_loop_p50: ratio(socket_loop.p50_us, loop_iceoryx2.p50_us),
        socket_over_loop_p99: ratio(socket_loop.p99_us, loop_iceoryx2.p99_us),
        loop_over_floor_p50: ratio(loop_iceoryx2.p50_us, floor_pingpong.p50_us),
        loop_iceoryx2,
        floor_pingpong,
        floor_pingpong_iceoryx2_event,
        socket_loop,
    })
}

/// The loop of the round trip for `wait` (lockstep, this bench's ticks), with run id `id`.
fn lockstep_loop(args: &BenchArgs, exp: &Experiment, wait: WaitMode, id: String) -> ChildRun {
    ChildRun {
        experiment: ExperimentArgs { rate: Some(exp.rate), duration: Some(exp.duration), ..args.experiment.clone() },
        live: LiveArgs { clock: ClockMode::Lockstep, wait, run_id: Some(id), ..LiveArgs::default() },
        record: None,
        viewer: None,
    }
}

/// The socket baseline, writing its trace to `--socket-trace` (event waits).
fn socket_baseline(args: &BenchArgs, exp: &Experiment, wait: WaitMode) -> Result<Stats, Error> {
    let mut trace = match (&args.socket_trace, wait) {
        (Some(p), WaitMode::Event) => {
            Some(common::trace::TraceWriter::create(p, exp.controller).map_err(|e| Error::Internal(e.to_string()))?)
        }
        _ => None,
    };
    let mut trace_err = None;
    let sock = socket::run(exp, wait, |row| {
        if let Some(t) = trace.as_mut() {
            if let Err(e) = t.write(row) {
                trace_err.get_or_insert(e);
            }
        }
    })?;
    if let Some(t) = trace.as_mut() {
        t.flush().map_err(|e| Error::Internal(e.to_string()))?;
    }
    if let Some(e) = trace_err {
        return Err(Error::Internal(format!("--socket-trace: {e}")));
    }
    Ok(Stats::of(&sock))
}

/// Every configuration of the round trip for `wait`.
pub fn measure(args: &BenchArgs, exp: &Experiment, wait: WaitMode) -> Result<RoundTrip, Error> {
    let w = crate::spelling::kebab(&wait);
    let pid = std::process::id();
    // Every variant of the loop is the lockstep loop with one change (and a run id of its
    // own): over Zenoh on loopback, with D > 0, on one CPU.
    let base = lockstep_loop(args, exp, wait, format!("bench{pid}-{w}"));
    let loop_iceoryx2 = Stats::of_summary(&live_run(&base)?, "sense_to_actuate")?;
    let mut zenoh = lockstep_loop(args, exp, wait, format!("benchz{pid}-{w}"));
    zenoh.live.transport = Transport::Zenoh;
    let loop_zenoh = Stats::of_summary(&live_run(&zenoh)?, "sense_to_actuate")?;
    // The same loop with the injector on the critical path.
    let mut with_d = base.clone();
    with_d.experiment.disturbance =
        Some(if exp.disturbance > 0.0 { exp.disturbance } else { args.hard_rate_disturbance.max(1.0) });
    let with_d = live_run(&with_d)?;
    let loop_with_disturbance = Stats::of_summary(&with_d, "sense_to_actuate")?;
    let disturbance_latency = Stats::of_summary(&with_d, "disturbance_latency")?;
    let floor_pingpong = floor(&format!("benchpp{pid}-{w}"), exp, wait, false)?;
    let event = wait == WaitMode::Event;
    let floor_pingpong_iceoryx2_event =
        if event { Some(floor(&format!("benchev{pid}"), exp, wait, true)?) } else { None };
    let (floor_pingpong_semaphore, floor_pingpong_semaphore_cpu) = if event {
        let id = format!("benchsem{pid}");
        let r = sem_floor::lead(&id, exp.ticks(), 1000.min(exp.ticks()));
        common::os::bus::remove_run_files(&id);
        let (h, cpu) = r?;
        (Some(Stats::of(&h)), Some(cpu))
    } else {
        (None, None)
    };
    let socket_loop = socket_baseline(args, exp, wait)?;
    let one_cpu = if event {
        let mut pinned = lockstep_loop(args, exp, wait, format!("bench{pid}-{w}-pin"));
        pinned.live.pin = true;
        Some(one_cpu_round_trip(exp, &pinned, w.as_str())?)
    } else {
        None
    };
    Ok(RoundTrip {
        one_cpu,
        wait,
        loop_over_floor_p50: ratio(loop_iceoryx2.p50_us, floor_pingpong.p50_us),
        loop_over_floor_p99: ratio(loop_iceoryx2.p99_us, floor_pingpong.p99_us),
        socket_over_loop_p50: ratio(socket_loop.p50_us, loop_iceoryx2.p50_us),
        socket_over_loop_p99: ratio(socket_loop.p99_us, loop_iceoryx2.p99_us),
        zenoh_over_socket_p50: ratio(loop_zenoh.p50_us, socket_loop.p50_us),
        zenoh_over_socket_p99: ratio(loop_zenoh.p99_us, socket_loop.p99_us),
        loop_zenoh,
        loop_iceoryx2,
        floor_pingpong,
        floor_pingpong_iceoryx2_event,
        floor_pingpong_semaphore,
        floor_pingpong_semaphore_cpu,
        socket_loop,
        disturbance_over_control_p50: ratio(disturbance_latency.p50_us, loop_with_disturbance.p50_us),
        disturbance_over_control_p99: ratio(disturbance_latency.p99_us, loop_with_disturbance.p99_us),
        loop_with_disturbance,
        disturbance_latency,
    })
}

/// One line of the round-trip table.
fn row(out: &mut impl Write, name: &str, s: &Stats) {
    let _ = writeln!(
        out,
        "{:<34} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1}",
        name, s.count, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
    );
}

/// The round-trip table and its ratios.
pub fn print(out: &mut impl Write, round_trip: &[RoundTrip]) {
    if round_trip.is_empty() {
        return;
    }
    let _ = writeln!(out, "\nround trip, sense → actuate [µs]");
    let _ = writeln!(
        out,
        "{:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "configuration", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    for r in round_trip {
        let w = crate::spelling::kebab(&r.wait);
        for (name, s) in [
            ("loop over iceoryx2", Some(&r.loop_iceoryx2)),
            ("floor: iceoryx2 ping-pong", Some(&r.floor_pingpong)),
            ("floor, iceoryx2 event", r.floor_pingpong_iceoryx2_event.as_ref()),
            ("floor, semaphore event", r.floor_pingpong_semaphore.as_ref()),
            ("baseline: loop over Unix socket", Some(&r.socket_loop)),
            ("loop over Zenoh, loopback TCP", Some(&r.loop_zenoh)),
            ("loop with D > 0", Some(&r.loop_with_disturbance)),
            ("  its disturbance latency", Some(&r.disturbance_latency)),
        ] {
            let Some(s) = s else { continue };
            row(out, &format!("{name} ({w})"), s);
        }
        let _ = writeln!(
            out,
            "  ratios ({w}): loop/floor p50 {:.2}, p99 {:.2}; socket/loop p50 {:.2}, p99 {:.2}; zenoh/socket p50 {:.2}, p99 {:.2}; disturbance/control p50 {:.2}, p99 {:.2}",
            r.loop_over_floor_p50,
            r.loop_over_floor_p99,
            r.socket_over_loop_p50,
            r.socket_over_loop_p99,
            r.zenoh_over_socket_p50,
            r.zenoh_over_socket_p99,
            r.disturbance_over_control_p50,
            r.disturbance_over_control_p99
        );
        if let Some(o) = &r.one_cpu {
            for (name, s) in [
                ("loop over iceoryx2, one CPU", &o.loop_iceoryx2),
                ("floor: ping-pong, one CPU", &o.floor_pingpong),
                ("floor, iceoryx2 event, one CPU", &o.floor_pingpong_iceoryx2_event),
                ("baseline: socket loop, one CPU", &o.socket_loop),
            ] {
                row(out, &format!("{name} ({w})"), s);
            }
            let _ = writeln!(
                out,
                "  ratios ({w}, all on CPU {}): loop/floor p50 {:.2}; socket/loop p50 {:.2}, p99 {:.2}",
                o.cpu, o.loop_over_floor_p50, o.socket_over_loop_p50, o.socket_over_loop_p99
            );
        }
        if let Some(cpu) = r.floor_pingpong_semaphore_cpu {
            let _ = writeln!(
                out,
                "  semaphore floor: its leader used {:.0} % of a core (the timed wait polls)",
                100.0 * cpu
            );
        }
    }
}
