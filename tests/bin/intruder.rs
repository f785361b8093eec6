//! A hostile peer for the end-to-end tests of secure links and of the network surface
//! (tests/secure.rs, tests/fuzz.rs): it knows a run's id and addresses, joins them over
//! Zenoh with whatever certificate it is given, asks for the spec, and publishes
//! controls, states and disturbances under the run's keys as fast as it can for a while
//! (each at every tick of the run's first `--ticks`, and a control at once for every
//! state it hears: whichever tick the plant waits for is in flight). The control's force
//! is within the plant's bounds: applied, it would change the run. With `--random`,
//! their contents are random bytes of the right size. It prints one JSON line of what
//! it did and heard, and exits 0.

use std::time::{Duration, Instant};

use clap::Parser;
use common::msg::{Control, Disturbance, State};
use common::os::bus::net::{self, Fetched, Links, Port};
use common::os::bus::secure::TlsArgs;
use common::os::bus::{self, secure::LinkFiles, Payload};

#[derive(Parser)]
struct Args {
    /// The run's id
    #[arg(long)]
    run_id: String,
    /// A locator to join (the supervisor's, the plant's); repeated
    #[arg(long, required = true)]
    connect: Vec<String>,
    /// How long to publish [s]
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Ticks to cover: each sample kind is sent for ticks 0..TICKS, over and over
    #[arg(long, default_value_t = 2000)]
    ticks: u64,
    /// Random contents (right-sized) instead of a full-force control
    #[arg(long)]
    random: bool,
    #[command(flatten)]
    tls: TlsArgs,
}

/// What the intruder did: the test reads it back.
#[derive(serde::Serialize)]
struct Report {
    /// Whether the supervisor answered its spec request (and what).
    spec: String,
    controls: u64,
    states: u64,
    disturbances: u64,
    /// States of the run it received (a refused peer receives none); not listened for
    /// with `--random` (its own random states come back to it).
    states_heard: Option<u64>,
}

/// A small xorshift generator: reproducible per process, no dependency.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn sample<T: Payload>(&mut self) -> T {
        let mut bytes = vec![0u8; std::mem::size_of::<T>()];
        for b in bytes.iter_mut() {
            *b = self.next() as u8;
        }
        bytemuck::pod_read_unaligned(&bytes)
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(report) => {
            println!("{}", serde_json::to_string(&report).expect("serialises"));
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("intruder: {e}");
            std::process::ExitCode::from(3)
        }
    }
}

/// A control, state and disturbance of `tick` that would throw the axes if applied (the
/// state's time is one the run never has: the intruder knows its own).
fn full_force(tick: u64) -> (Control, State, Disturbance) {
    let mut c = Control::default();
    let mut s = State::default();
    (c.tick, c.tau, s.tick, s.t, s.q) = (tick, [5e4; 3], tick, -1.0, [1.0; 3]);
    (c, s, Disturbance { tick, d: [5e4; 3] })
}

fn run(args: &Args) -> Result<Report, Box<dyn std::error::Error>> {
    let files = LinkFiles { tls: args.tls.resolve()?, zenoh_config: None };
    let spec =
        match net::fetch_spec(&args.connect[0], &files, &args.run_id, common::version::build(), Duration::from_secs(3))
        {
            Ok(Fetched::Spec(json)) => format!("answered: {json}"),
            Ok(Fetched::Refused { supervisor_build }) => format!("refused by build {supervisor_build}"),
            Err(e) => format!("none: {e}"),
        };
    let links = Links { listen: vec![], connect: args.connect.clone(), lossless: false, who: None, files };
    let port = Port::open(&args.run_id, &links, "intruder", "cmm/inbox/intruder", 16)?;
    let everyone = [bus::INBOX_PLANT, bus::INBOX_CONTROLLER, bus::INBOX_SUPERVISOR, bus::INBOX_INJECTOR];
    let controls = port.outlet::<Control>(bus::CONTROL, &everyone)?;
    let states = port.outlet::<State>(bus::STATE, &everyone)?;
    let disturbances = port.outlet::<Disturbance>(bus::DISTURBANCE, &everyone)?;
    let heard = port.inlet::<State>(bus::STATE)?;
    eprintln!("intruder: publishing");
    let mut noise = Noise(0x9e37_79b9_7f4a_7c15 ^ u64::from(std::process::id()));
    let mut report =
        Report { spec, controls: 0, states: 0, disturbances: 0, states_heard: (!args.random).then_some(0) };
    let until = Instant::now() + Duration::from_secs_f64(args.seconds);
    let mut tick = 0;
    while Instant::now() < until {
        // Its own states come back to it (Zenoh delivers to the session's subscribers):
        // those of a time the run never has.
        while let Ok(Some(state)) = heard.receive() {
            if let (Some(n), true) = (report.states_heard.as_mut(), state.t >= 0.0) {
                *n += 1;
                controls.send_notifying(full_force(state.tick).0, everyone.len())?;
                report.controls += 1;
            }
        }
        let (c, s, d) = if args.random { (noise.sample(), noise.sample(), noise.sample()) } else { full_force(tick) };
        controls.send_notifying(c, everyone.len())?;
        states.send_notifying(s, everyone.len())?;
        disturbances.send_notifying(d, everyone.len())?;
        (report.controls, report.states, report.disturbances) =
            (report.controls + 1, report.states + 1, report.disturbances + 1);
        tick = (tick + 1) % args.ticks.max(1);
    }
    Ok(report)
}
