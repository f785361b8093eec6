//! `supervisor`: the user's entry point to cmm-loop.

mod cli;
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
    let result = if live {
        Err("the live loop is not built yet; use `supervisor sim`".to_owned())
    } else {
        sim_cmd::run(args, &exp)
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
