//! `supervisor`: the user's entry point to cmm-loop. `supervisor sim` runs the reference
//! loop in one process; `supervisor` runs the live loop over iceoryx2; `supervisor bench`
//! measures it.

mod bench;
mod cli;
mod histograms;
mod ledger;
mod live;
mod recording;
mod sim_cmd;
mod summary;

use cli::{BenchPeer, Command};

fn exit_with(result: Result<i32, String>) -> ! {
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

fn main() {
    let cli = cli::parse();
    let (args, live) = match &cli.command {
        Some(Command::Sim(args)) => (args, false),
        Some(Command::Bench(b)) => {
            // Bad benchmark flags are input errors too (exit 2), before anything runs.
            let r = bench::run(b);
            if let Err(e) = &r {
                if e.starts_with("invalid ") {
                    eprintln!("error: {e}");
                    std::process::exit(2);
                }
            }
            exit_with(r.map(|()| 0))
        }
        Some(Command::BenchPeer { peer }) => exit_with(
            match peer {
                BenchPeer::Pingpong { run_id, wait } => bench::pingpong::echo(run_id, *wait),
                BenchPeer::SocketController { socket, spec } => {
                    common::live::Spec::from_json(spec).and_then(|s| bench::socket::controller(socket, &s))
                }
            }
            .map(|()| 0),
        ),
        None => (&cli.run, true),
    };
    let exp = match args.resolve() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    if live {
        if let Err(e) = cli.live.resolve() {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
    exit_with(if live { live::run(args, &cli.live, &exp) } else { sim_cmd::run(args, &exp).map(|()| 0) })
}
