//! `supervisor`: the user's entry point to cmm-loop. `supervisor sim` runs the reference
//! loop in one process; `supervisor` runs the live loop over iceoryx2; `supervisor bench`
//! measures it. Exit codes are `common::exit::Exit`; errors say their own class.

mod bench;
mod cli;
mod histograms;
mod percentile_plot;
mod plotting;
mod relay;
mod review;
mod run;
mod spelling;
mod sweep;
mod tune;
mod tune_protocol;

use cli::{BenchPeer, Command};
use common::error::Error;
use common::exit::Exit;

fn run(cli: &cli::Cli) -> Result<Exit, Error> {
    match &cli.command {
        Some(Command::Bench(b)) => bench::run(b).map(|()| Exit::Success),
        Some(Command::BenchPeer { peer }) => match peer {
            BenchPeer::Pingpong { run_id, wait, bus, connect, hold } => {
                bench::pingpong::echo(run_id, *wait, *bus, connect.as_deref(), *hold)
            }
            BenchPeer::PingpongReader { run_id, hold } => bench::pingpong::reader(run_id, *hold),
            BenchPeer::PingpongSemaphore { run_id } => bench::sem_floor::echo(run_id),
            BenchPeer::SocketController { socket, spec } => {
                bench::socket::controller(socket, &common::spec::Spec::from_json(spec)?)
            }
        }
        .map(|()| Exit::Success),
        Some(Command::Sweep(args)) => sweep::run(args),
        Some(Command::Tune(args)) => tune::run(args),
        Some(Command::Replay(args)) => review::replay::run(args),
        Some(Command::Compare(args)) => review::compare::run(args),
        Some(Command::Figure(args)) => review::figures::run(args).map(|()| Exit::Success),
        Some(Command::Relay(args)) => relay::run(args).map(|()| Exit::Success),
        Some(Command::Sim(args)) => {
            let exp = args.run.resolve()?;
            let faults = args.faults()?;
            let schedule = args.schedule(&exp)?;
            run::sim::run(&args.run, &exp, &faults, &schedule)
        }
        None => {
            // Every input is checked before anything starts.
            let exp = cli.run.resolve()?;
            cli.live.resolve()?;
            run::live::run(&cli.run, &cli.live, &exp)
        }
    }
}

fn main() {
    common::os::bus::net::tune_runtime();
    let cli = cli::parse();
    match run(&cli) {
        Ok(exit) => exit.exit(),
        Err(e) => {
            eprintln!("error: {e}");
            e.exit().exit()
        }
    }
}
