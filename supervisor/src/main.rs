//! `supervisor`: the user's entry point to cmm-loop. `supervisor sim` runs the reference
//! loop in one process; `supervisor` runs the live loop over iceoryx2.

mod cli;
mod histograms;
mod live;
mod recording;
mod sim_cmd;
mod summary;

use cli::Command;

fn main() {
    let cli = cli::parse();
    let (args, live) = match &cli.command {
        Some(Command::Sim(args)) => (args, false),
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
    let result = if live { live::run(args, &cli.live, &exp) } else { sim_cmd::run(args, &exp).map(|()| 0) };
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
