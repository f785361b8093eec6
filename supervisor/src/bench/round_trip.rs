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
use hdrhistogram::Histogram;
use serde::Serialize;

use std::collections::BTreeMap;

use super::core_probe::{self, HostProbe};
use super::loop_hops::{self, LoopHops};
use super::pingpong::FloorBus;
use super::rounds::{self, Measured, Spread};
use super::zenoh_hops::{self, ZenohHops};
use super::{live_run, pingpong, sem_floor, socket, BenchArgs, Stats};
use crate::run::args::LiveArgs;
use crate::run::child::ChildRun;

/// Loop, floor and socket baseline with both ends on one CPU (event waits): no wake-up
/// crosses cores, so what is left is each mechanism's own cost, not the VM's IPI.
#[derive(Debug, Clone, Serialize)]
pub struct OneCpu {
    /// The CPU (the last allowed one, where `--pin` puts an event-driven loop).
    pub cpu: usize,
    /// The full loop with `--pin`.
    pub loop_iceoryx2: Measured,
    /// The bare ping-pong, leader and echo on the CPU (the loop's futex inboxes).
    pub floor_pingpong: Measured,
    /// The same ping-pong woken through iceoryx2 events instead.
    pub floor_pingpong_iceoryx2_event: Measured,
    /// The socket loop, leader and controller on the CPU.
    pub socket_loop: Measured,
    /// socket / loop at p50 (> 1: the loop is faster).
    pub socket_over_loop_p50: Spread,
    /// ... at p99.
    pub socket_over_loop_p99: Spread,
    /// loop / floor at p50.
    pub loop_over_floor_p50: Spread,
}

/// The round-trip part for one wait strategy: every configuration in every round, and
/// each ratio the median of its per-round ratios.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    /// Wait strategy.
    pub wait: WaitMode,
    /// Rounds run.
    pub rounds: usize,
    /// Round trips per configuration and round.
    pub ticks_per_round: u64,
    /// The configurations of each round, in the order they ran.
    pub run_order: Vec<Vec<&'static str>>,
    /// Event waits: the same three on one CPU (`None` for spin: two spinners cannot
    /// share a CPU).
    pub one_cpu: Option<OneCpu>,
    /// Full loop over iceoryx2 (sense → actuate).
    pub loop_iceoryx2: Measured,
    /// Bare iceoryx2 ping-pong.
    pub floor_pingpong: Measured,
    /// The loop taken apart against its floor: buffers, third reader, hops, law.
    pub loop_hops: LoopHops,
    /// The host's state around each run (`None`: fewer than two CPUs, or a probe failed).
    pub host_probe: Option<HostProbe>,
    /// The loop over a Unix domain socket.
    pub socket_loop: Measured,
    /// The same loop over Zenoh on loopback (`--transport zenoh`): TCP, three processes.
    pub loop_zenoh: Measured,
    /// Zenoh loop / socket loop at p50.
    pub zenoh_over_socket_p50: Spread,
    /// ... at p99.
    pub zenoh_over_socket_p99: Spread,
    /// The Zenoh loop taken apart: Zenoh alone, hop by hop, against the socket.
    pub zenoh_hops: ZenohHops,
    /// The Zenoh loop with every link mutual TLS (`--tls-*` given; else `None`).
    pub loop_zenoh_tls: Option<Measured>,
    /// Zenoh with TLS / plain Zenoh at p50.
    pub zenoh_tls_over_zenoh_p50: Option<Spread>,
    /// ... at p99.
    pub zenoh_tls_over_zenoh_p99: Option<Spread>,
    /// The ping-pong floor woken through iceoryx2 events instead of the loop's futex
    /// inboxes (event waits only).
    pub floor_pingpong_iceoryx2_event: Option<Measured>,
    /// The ping-pong floor with a shared-memory semaphore as the event (event waits only).
    pub floor_pingpong_semaphore: Option<Measured>,
    /// Share of a core its leader used (the semaphore's timed wait polls), per round.
    pub floor_pingpong_semaphore_cpu: Option<Spread>,
    /// loop / floor at p50.
    pub loop_over_floor_p50: Spread,
    /// loop / floor at p99.
    pub loop_over_floor_p99: Spread,
    /// socket / loop at p50.
    pub socket_over_loop_p50: Spread,
    /// socket / loop at p99.
    pub socket_over_loop_p99: Spread,
    /// The full loop with `D > 0`: sense → control held.
    pub loop_with_disturbance: Measured,
    /// ... and sense → disturbance held (the injector's answer).
    pub disturbance_latency: Measured,
    /// sense → actuate with D > 0 / with D = 0 at p50: what the injector costs the loop.
    pub disturbance_cost_p50: Spread,
    /// ... at p99.
    pub disturbance_cost_p99: Spread,
    /// disturbance latency / sense → actuate (both with `D > 0`) at p50.
    pub disturbance_over_control_p50: Spread,
    /// ... at p99.
    pub disturbance_over_control_p99: Spread,
}

/// One configuration of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Which {
    Loop,
    Zenoh,
    ZenohFloor,
    ZenohFloorInCallback,
    ZenohTls,
    WithDisturbance,
    Floor,
    FloorHold,
    FloorReader,
    FloorEvent,
    FloorSemaphore,
    Socket,
    PinnedLoop,
    PinnedFloor,
    PinnedFloorEvent,
    PinnedSocket,
}

impl Which {
    /// Its name in `run_order`.
    fn name(self) -> &'static str {
        match self {
            Which::Loop => "loop",
            Which::Zenoh => "zenoh",
            Which::ZenohFloor => "zenoh floor",
            Which::ZenohFloorInCallback => "zenoh floor, in callback",
            Which::ZenohTls => "zenoh, TLS",
            Which::WithDisturbance => "loop with D > 0",
            Which::Floor => "floor",
            Which::FloorHold => "floor, the loop's buffers",
            Which::FloorReader => "floor, with a reader",
            Which::FloorEvent => "floor, iceoryx2 event",
            Which::FloorSemaphore => "floor, semaphore",
            Which::Socket => "socket",
            Which::PinnedLoop => "loop, one CPU",
            Which::PinnedFloor => "floor, one CPU",
            Which::PinnedFloorEvent => "floor, iceoryx2 event, one CPU",
            Which::PinnedSocket => "socket, one CPU",
        }
    }
}

/// Every configuration for `wait`: the one-CPU ones and the floors woken otherwise only
/// for event waits, Zenoh over TLS only with certificates.
fn configurations(wait: WaitMode, tls: bool) -> Vec<Which> {
    use Which::*;
    let mut all =
        vec![Loop, Floor, FloorHold, FloorReader, Socket, Zenoh, ZenohFloor, ZenohFloorInCallback, WithDisturbance];
    if tls {
        all.push(ZenohTls);
    }
    if wait == WaitMode::Event {
        all.extend([FloorEvent, FloorSemaphore, PinnedLoop, PinnedFloor, PinnedFloorEvent, PinnedSocket]);
    }
    all
}

/// The ping-pong floor of run `id` over `bus` (its files removed after, whatever the
/// outcome).
fn floor(id: &str, exp: &Experiment, wait: WaitMode, bus: FloorBus) -> Result<pingpong::Hops, Error> {
    floor_with(id, exp, wait, bus, pingpong::Setup::BARE)
}

/// The same, set up as `setup` says.
fn floor_with(
    id: &str,
    exp: &Experiment,
    wait: WaitMode,
    bus: FloorBus,
    setup: pingpong::Setup,
) -> Result<pingpong::Hops, Error> {
    let h = pingpong::lead(id, exp.ticks(), 1000.min(exp.ticks()), wait, bus, setup);
    common::os::bus::remove_run_files(id);
    h
}

/// The round trip of the ping-pong floor of run `id` over `bus`, without its hops.
fn floor_round_trip(id: &str, exp: &Experiment, wait: WaitMode, bus: FloorBus) -> Result<Stats, Error> {
    floor(id, exp, wait, bus).map(|h| Stats::of(&h.round_trip))
}

/// The loop of the round trip for `wait` (lockstep, `exp`'s ticks), with run id `id`.
fn lockstep_loop(args: &BenchArgs, exp: &Experiment, wait: WaitMode, id: String) -> ChildRun {
    ChildRun {
        experiment: ExperimentArgs { rate: Some(exp.rate), duration: Some(exp.duration), ..args.experiment.clone() },
        live: LiveArgs { clock: ClockMode::Lockstep, wait, run_id: Some(id), ..LiveArgs::default() },
        record: None,
        viewer: None,
    }
}

/// The socket baseline, writing its trace to `--socket-trace` when `trace` (event waits,
/// first round): its round trip and its state hop.
fn socket_baseline(args: &BenchArgs, exp: &Experiment, wait: WaitMode, trace: bool) -> Result<Got, Error> {
    let mut trace = match (&args.socket_trace, wait, trace) {
        (Some(p), WaitMode::Event, true) => {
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
    Ok((vec![("socket", Stats::of(&sock.round_trip)), ("socket_state", Stats::of(&sock.state))], None))
}

/// Each histogram's figures, under its name.
fn named<const N: usize>(histograms: [(&'static str, &Histogram<u64>); N]) -> Vec<(&'static str, Stats)> {
    histograms.into_iter().map(|(k, h)| (k, Stats::of(h))).collect()
}

/// What one run of a configuration measured: its figures by name, and the share of a
/// core the semaphore floor's leader used.
type Got = (Vec<(&'static str, Stats)>, Option<f64>);

/// The iceoryx2 floor with the loop's buffers, and a reader if `reader`: its round
/// trip and hops.
fn loop_floor(args: &BenchArgs, exp: &Experiment, wait: WaitMode, reader: bool) -> Result<Got, Error> {
    let hold = common::os::bus::hold_of_run(exp.rate, exp.ticks(), ClockMode::Lockstep);
    let setup = pingpong::Setup { hold, reader: reader.then(|| args.reader_order()) };
    let id = format!("benchpr{}-{}", std::process::id(), crate::spelling::kebab(&wait));
    let h = floor_with(&id, exp, wait, FloorBus::Iceoryx2, setup)?;
    let keys = if reader {
        [("floor_reader", &h.round_trip), ("floor_reader_ping", &h.ping), ("floor_reader_pong", &h.pong)]
    } else {
        [("floor_hold", &h.round_trip), ("floor_hold_ping", &h.ping), ("floor_hold_pong", &h.pong)]
    };
    Ok((named(keys), None))
}

/// Runs `which` once in round `round` (`exp`: this round's ticks).
fn run_once(args: &BenchArgs, exp: &Experiment, wait: WaitMode, which: Which, round: usize) -> Result<Got, Error> {
    let (w, pid) = (crate::spelling::kebab(&wait), std::process::id());
    let child = |tag: &str| lockstep_loop(args, exp, wait, format!("bench{tag}{pid}-{w}-{round}"));
    let sense = |run: &ChildRun| Stats::of_summary(&live_run(run)?, "sense_to_actuate");
    let cpu = common::os::rt::event_loop_cpu();
    let pinned = || {
        common::os::rt::PinnedThread::to(cpu)
            .ok_or_else(|| Error::Internal(format!("cannot bind the bench to CPU {cpu}")))
    };
    let one = |key, s: Result<Stats, Error>| s.map(|s| (vec![(key, s)], None));
    match which {
        Which::Loop => {
            let summary = live_run(&child(""))?;
            let of = |k| Stats::of_summary(&summary, k);
            let got = vec![("loop", of("sense_to_actuate")?), ("loop_state", of("state_one_way")?)];
            Ok(([got, vec![("loop_compute", of("controller_compute")?)]].concat(), None))
        }
        Which::Zenoh => {
            let mut zenoh = child("z");
            zenoh.live.transport = Transport::Zenoh;
            let summary = live_run(&zenoh)?;
            let state = Stats::of_summary(&summary, "state_one_way")?;
            Ok((vec![("zenoh", Stats::of_summary(&summary, "sense_to_actuate")?), ("zenoh_state", state)], None))
        }
        Which::ZenohFloor => {
            let h = floor(&format!("benchzf{pid}-{w}"), exp, wait, FloorBus::Zenoh)?;
            let (put, to) = (("zenoh_put", &h.send), ("zenoh_to_thread", &h.ping));
            Ok((named([("zenoh_floor", &h.round_trip), put, to, ("zenoh_back", &h.pong)]), None))
        }
        Which::ZenohFloorInCallback => {
            let h = floor(&format!("benchzc{pid}-{w}"), exp, wait, FloorBus::ZenohInCallback)?;
            let to = ("zenoh_to_callback", &h.ping);
            Ok((named([("zenoh_in_callback", &h.round_trip), to, ("zenoh_back_from_callback", &h.pong)]), None))
        }
        Which::ZenohTls => {
            let mut zenoh = child("t");
            zenoh.live.transport = Transport::Zenoh;
            zenoh.live.links.tls = args.tls.clone();
            one("zenoh_tls", sense(&zenoh))
        }
        Which::WithDisturbance => {
            let mut with_d = child("d");
            with_d.experiment.disturbance =
                Some(if exp.disturbance > 0.0 { exp.disturbance } else { args.hard_rate_disturbance.max(1.0) });
            let summary = live_run(&with_d)?;
            let control = Stats::of_summary(&summary, "sense_to_actuate")?;
            Ok((vec![("with_d", control), ("d_latency", Stats::of_summary(&summary, "disturbance_latency")?)], None))
        }
        Which::Floor => {
            let h = floor(&format!("benchpp{pid}-{w}"), exp, wait, FloorBus::Iceoryx2)?;
            Ok((named([("floor", &h.round_trip), ("floor_ping", &h.ping), ("floor_pong", &h.pong)]), None))
        }
        Which::FloorHold => loop_floor(args, exp, wait, false),
        Which::FloorReader => loop_floor(args, exp, wait, true),
        Which::FloorEvent => {
            one("floor_event", floor_round_trip(&format!("benchev{pid}"), exp, wait, FloorBus::Iceoryx2Event))
        }
        Which::FloorSemaphore => {
            let id = format!("benchsem{pid}");
            let r = sem_floor::lead(&id, exp.ticks(), 1000.min(exp.ticks()));
            common::os::bus::remove_run_files(&id);
            let (h, share) = r?;
            Ok((vec![("floor_semaphore", Stats::of(&h))], Some(share)))
        }
        Which::Socket => socket_baseline(args, exp, wait, round == 0),
        Which::PinnedLoop => {
            let mut run = child("p");
            run.live.pin = true;
            one("pin_loop", sense(&run))
        }
        // The leaders are this thread, bound to the CPU while they run; their peers
        // inherit the binding when they are spawned.
        Which::PinnedFloor => {
            let _pin = pinned()?;
            one("pin_floor", floor_round_trip(&format!("benchpp{pid}-{w}-pin"), exp, wait, FloorBus::Iceoryx2))
        }
        Which::PinnedFloorEvent => {
            let _pin = pinned()?;
            let id = format!("benchpp{pid}-{w}-pin");
            one("pin_floor_event", floor_round_trip(&id, exp, wait, FloorBus::Iceoryx2Event))
        }
        Which::PinnedSocket => {
            let _pin = pinned()?;
            one("pin_socket", socket::run(exp, wait, |_| {}).map(|h| Stats::of(&h.round_trip)))
        }
    }
}

/// What the rounds measured: each figure's rounds by name, the semaphore floor's share
/// of a core per round, the ticks per round, the order of each round.
struct Rounds {
    figures: BTreeMap<&'static str, Vec<Stats>>,
    probes: Option<core_probe::Record>,
    /// Each figure's host state round by round: its run's ([`core_probe::Record::after`]).
    hosts: BTreeMap<&'static str, Vec<f64>>,
    shares: Vec<f64>,
    per_round: u64,
    order: Vec<Vec<&'static str>>,
}

/// Every configuration for `wait` in `args.rounds` alternating rounds of
/// `--ticks / --rounds` round trips.
fn measure_rounds(args: &BenchArgs, exp: &Experiment, wait: WaitMode) -> Result<Rounds, Error> {
    let per_round = (exp.ticks() / args.rounds as u64).max(1);
    let round_exp = Experiment { duration: per_round as f64 / exp.rate, ..exp.clone() };
    let configs = configurations(wait, args.tls.any());
    let mut r = Rounds {
        figures: BTreeMap::new(),
        probes: core_probe::Record::start(),
        hosts: BTreeMap::new(),
        shares: Vec::new(),
        per_round,
        order: Vec::new(),
    };
    for round in 0..args.rounds {
        eprintln!("bench: round {}/{} ({})", round + 1, args.rounds, crate::spelling::kebab(&wait));
        let order = rounds::order(round, configs.len());
        r.order.push(order.iter().map(|&i| configs[i].name()).collect());
        for i in order {
            r.probes = r.probes.take().and_then(|p| p.before(configs[i].name()));
            // Which configuration and round failed, not only its child's run id.
            let (got, share) = run_once(args, &round_exp, wait, configs[i], round).map_err(|e| {
                super::in_run(e, || {
                    let w = crate::spelling::kebab(&wait);
                    format!("round {}/{} ({w}), {}", round + 1, args.rounds, configs[i].name())
                })
            })?;
            let host = r.probes.take().and_then(|p| p.after(configs[i].name()));
            let host = host.map(|(p, run)| {
                r.probes = Some(p);
                run
            });
            for (key, s) in got {
                r.figures.entry(key).or_default().push(s);
                r.hosts.entry(key).or_default().extend(host);
            }
            r.shares.extend(share);
        }
    }
    Ok(r)
}

/// Every configuration of the round trip for `wait`, in rounds, and their ratios.
pub fn measure(args: &BenchArgs, exp: &Experiment, wait: WaitMode) -> Result<RoundTrip, Error> {
    let Rounds { mut figures, probes, mut hosts, shares, per_round: ticks_per_round, order: run_order } =
        measure_rounds(args, exp, wait)?;
    let host_probe = probes.map(core_probe::Record::finish);
    let usual_p50 = host_probe.as_ref().map(|p| p.usual_p50_us);
    let mut take = |key: &str| {
        let rounds = figures.remove(key)?;
        Some(match (usual_p50, hosts.remove(key)) {
            (Some(usual), Some(host)) => Measured::probed(rounds, host, usual),
            _ => Measured::of(rounds),
        })
    };
    let missing = || Error::Internal("a configuration of the round trip did not run".into());
    let p50: fn(&Stats) -> f64 = |s| s.p50_us;
    let p99: fn(&Stats) -> f64 = |s| s.p99_us;
    let loop_iceoryx2 = take("loop").ok_or_else(missing)?;
    let floor_pingpong = take("floor").ok_or_else(missing)?;
    let socket_loop = take("socket").ok_or_else(missing)?;
    let loop_zenoh = take("zenoh").ok_or_else(missing)?;
    let mut need = |key: &str| take(key).ok_or_else(missing);
    let loop_hops = LoopHops::of(
        [need("floor_ping")?, need("floor_pong")?, need("floor_hold")?],
        [need("floor_reader")?, need("floor_reader_ping")?, need("floor_reader_pong")?],
        [need("loop_state")?, need("loop_compute")?],
        (&floor_pingpong, &loop_iceoryx2),
        args.reader_order(),
    );
    let zenoh_hops = ZenohHops::of(
        [need("zenoh_floor")?, need("zenoh_in_callback")?, need("zenoh_put")?, need("zenoh_to_thread")?],
        [need("zenoh_to_callback")?, need("zenoh_back_from_callback")?, need("zenoh_back")?],
        [need("zenoh_state")?, need("socket_state")?],
        &socket_loop,
        &loop_zenoh,
    );
    let loop_zenoh_tls = take("zenoh_tls");
    let loop_with_disturbance = take("with_d").ok_or_else(missing)?;
    let disturbance_latency = take("d_latency").ok_or_else(missing)?;
    let one_cpu = match (take("pin_loop"), take("pin_floor"), take("pin_floor_event"), take("pin_socket")) {
        (Some(l), Some(f), Some(e), Some(s)) => Some(OneCpu {
            cpu: common::os::rt::event_loop_cpu(),
            socket_over_loop_p50: s.over(&l, p50),
            socket_over_loop_p99: s.over(&l, p99),
            loop_over_floor_p50: l.over(&f, p50),
            loop_iceoryx2: l,
            floor_pingpong: f,
            floor_pingpong_iceoryx2_event: e,
            socket_loop: s,
        }),
        _ => None,
    };
    Ok(RoundTrip {
        wait,
        rounds: args.rounds,
        ticks_per_round,
        run_order,
        one_cpu,
        loop_over_floor_p50: loop_iceoryx2.over(&floor_pingpong, p50),
        loop_over_floor_p99: loop_iceoryx2.over(&floor_pingpong, p99),
        socket_over_loop_p50: socket_loop.over(&loop_iceoryx2, p50),
        socket_over_loop_p99: socket_loop.over(&loop_iceoryx2, p99),
        zenoh_over_socket_p50: loop_zenoh.over(&socket_loop, p50),
        zenoh_over_socket_p99: loop_zenoh.over(&socket_loop, p99),
        zenoh_hops,
        loop_hops,
        host_probe,
        zenoh_tls_over_zenoh_p50: loop_zenoh_tls.as_ref().map(|t| t.over(&loop_zenoh, p50)),
        zenoh_tls_over_zenoh_p99: loop_zenoh_tls.as_ref().map(|t| t.over(&loop_zenoh, p99)),
        loop_zenoh_tls,
        disturbance_cost_p50: loop_with_disturbance.over(&loop_iceoryx2, p50),
        disturbance_cost_p99: loop_with_disturbance.over(&loop_iceoryx2, p99),
        disturbance_over_control_p50: disturbance_latency.over(&loop_with_disturbance, p50),
        disturbance_over_control_p99: disturbance_latency.over(&loop_with_disturbance, p99),
        floor_pingpong_iceoryx2_event: take("floor_event"),
        floor_pingpong_semaphore: take("floor_semaphore"),
        floor_pingpong_semaphore_cpu: (!shares.is_empty()).then(|| Spread::of(shares)),
        loop_iceoryx2,
        floor_pingpong,
        socket_loop,
        loop_zenoh,
        loop_with_disturbance,
        disturbance_latency,
    })
}

/// What the names of the round-trip table mean (printed once, above it).
pub const GLOSSARY: &str = "\
glossary
  loop      the real plant and controller processes, lockstep over iceoryx2;
            sense → actuate as the plant sees it (state published → control held)
  floor     a bare iceoryx2 ping-pong with the loop's payloads and waits: the bus alone
            (woken as the loop is; 'iceoryx2 event' and 'semaphore' wake it otherwise;
            'the loop's buffers': each subscriber holds what the loop's hold; 'with a
            reader': also a third process takes every sample off the bus once a
            millisecond, as the supervisor takes the loop's, subscribed after the two
            ends as the supervisor is, or 'first' with --floor-reader-first)
  socket    the same loop over a Unix domain socket: the conventional baseline
  zenoh     the same loop over Zenoh on loopback TCP ('TLS': every link mutual TLS)
  zenoh floor  a bare Zenoh ping-pong with the loop's payloads and waits ('in callback':
            the echo answers inside Zenoh's callback); a hop is one sample from its
            send until the receiver holds it, on one clock
  D > 0     the loop with the disturbance injector answering each state too
  one CPU   loop, floor and socket with both ends on one CPU (event waits)
  a/b       the median over the rounds of each round's a / b (min–max over the rounds);
            the rows are each percentile's median over the rounds";

/// One line of the round-trip table: the medians, and the p50's spread over the rounds.
pub(super) fn row(out: &mut impl Write, name: &str, m: &Measured) {
    let s = &m.median;
    let p50 = Spread::of(m.rounds.iter().map(|r| r.p50_us).collect());
    let _ = writeln!(
        out,
        "  {:<30} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1}   {:.1}–{:.1}",
        name, s.count, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us, p50.min, p50.max
    );
}

/// One ratio line: `a/b p50 median (min–max), p99 …`.
pub(super) fn ratio_line(out: &mut impl Write, name: &str, p50: &Spread, p99: Option<&Spread>) {
    let f = |s: &Spread| match s.median.is_nan() {
        true => "n/a".to_owned(),
        false => format!("{:.2} ({:.2}–{:.2})", s.median, s.min, s.max),
    };
    let p99 = p99.map(|s| format!(", p99 {}", f(s))).unwrap_or_default();
    let (n, out_of) = (p50.rounds.len(), p50.left_out.len());
    let kept = match out_of {
        0 => String::new(),
        _ if out_of == n => "; no round found the host in its usual state for both runs".to_owned(),
        _ => format!("; {} of {n} rounds, the others found the host elsewhere", n - out_of),
    };
    let _ = writeln!(out, "  → {name}: p50 {}{p99}{kept}", f(p50));
}

/// What the host probe saw, above the table.
fn host_lines(out: &mut impl Write, p: &HostProbe) {
    let s = &p.runs_p50_us;
    let _ = writeln!(
        out,
        "the host around each run: one cache line from CPU to CPU and back, p50 {:.2} µs ({:.2}–{:.2}); usual {:.2}",
        s.median, s.min, s.max, p.usual_p50_us
    );
    if p.waited_runs > 0 {
        let _ = writeln!(out, "  runs that waited for the usual state: {}, {:.1} s in all", p.waited_runs, p.waited_s);
    }
    if p.elsewhere > 0 {
        let _ = writeln!(
            out,
            "  {} of {} runs found it over {}× the usual: each ratio leaves out their rounds",
            p.elsewhere,
            s.rounds.len(),
            core_probe::CHANGED
        );
    }
}

/// The round-trip table of one wait strategy, its rows grouped by the question they
/// answer, each ratio under the rows it compares.
fn print_one(out: &mut impl Write, r: &RoundTrip) {
    let w = crate::spelling::kebab(&r.wait);
    let _ = writeln!(
        out,
        "\nround trip, {w} waits: sense → actuate [µs], medians of {} alternating rounds of {} ticks",
        r.rounds, r.ticks_per_round
    );
    let _ = writeln!(
        out,
        "  {:<30} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}   p50 min–max",
        "configuration", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    match &r.host_probe {
        Some(p) => host_lines(out, p),
        None => {
            let _ = writeln!(
                out,
                "the host was not probed (fewer than two CPUs, or a probe failed): ratios keep every round"
            );
        }
    }
    let _ = writeln!(out, "what the loop costs over its bus");
    row(out, "loop", &r.loop_iceoryx2);
    row(out, "floor", &r.floor_pingpong);
    for (name, m) in
        [("floor, iceoryx2 event", &r.floor_pingpong_iceoryx2_event), ("floor, semaphore", &r.floor_pingpong_semaphore)]
    {
        if let Some(m) = m {
            row(out, name, m);
        }
    }
    ratio_line(out, "loop/floor", &r.loop_over_floor_p50, Some(&r.loop_over_floor_p99));
    loop_hops::print(out, &r.loop_hops);
    if let Some(cpu) = &r.floor_pingpong_semaphore_cpu {
        let _ = writeln!(
            out,
            "  (the semaphore floor's leader used {:.0} % of a core: its timed wait polls)",
            100.0 * cpu.median
        );
    }
    let _ = writeln!(out, "what the transport costs");
    row(out, "socket", &r.socket_loop);
    row(out, "zenoh", &r.loop_zenoh);
    ratio_line(out, "socket/loop", &r.socket_over_loop_p50, Some(&r.socket_over_loop_p99));
    ratio_line(out, "zenoh/socket", &r.zenoh_over_socket_p50, Some(&r.zenoh_over_socket_p99));
    if let (Some(t), Some(p50), Some(p99)) =
        (&r.loop_zenoh_tls, &r.zenoh_tls_over_zenoh_p50, &r.zenoh_tls_over_zenoh_p99)
    {
        row(out, "zenoh, TLS", t);
        ratio_line(out, "zenoh TLS/zenoh", p50, Some(p99));
    }
    zenoh_hops::print(out, &r.zenoh_hops);
    let _ = writeln!(out, "what the disturbance costs");
    row(out, "loop with D > 0", &r.loop_with_disturbance);
    row(out, "its disturbance latency", &r.disturbance_latency);
    ratio_line(out, "D>0/D=0 (loop with D > 0 / loop)", &r.disturbance_cost_p50, Some(&r.disturbance_cost_p99));
    ratio_line(out, "disturbance/control", &r.disturbance_over_control_p50, Some(&r.disturbance_over_control_p99));
    if let Some(o) = &r.one_cpu {
        let _ = writeln!(out, "what the cores cost (all on CPU {})", o.cpu);
        row(out, "loop, one CPU", &o.loop_iceoryx2);
        row(out, "floor, one CPU", &o.floor_pingpong);
        row(out, "floor, iceoryx2 event, one CPU", &o.floor_pingpong_iceoryx2_event);
        row(out, "socket, one CPU", &o.socket_loop);
        ratio_line(out, "loop/floor, one CPU", &o.loop_over_floor_p50, None);
        ratio_line(out, "socket/loop, one CPU", &o.socket_over_loop_p50, Some(&o.socket_over_loop_p99));
    }
}

/// The round-trip tables, after the glossary.
pub fn print(out: &mut impl Write, round_trip: &[RoundTrip]) {
    if round_trip.is_empty() {
        return;
    }
    let _ = writeln!(out, "\n{GLOSSARY}");
    for r in round_trip {
        print_one(out, r);
    }
}
