//! How every binary reads its command line: clap, and a usage error is one line on
//! stderr with exit code 2 (help and version print as usual).

/// Exits as clap would, except that a usage error is one line: clap's message without
/// its usage and help hints, `program: ` first when given.
pub fn exit_on(e: clap::Error, program: Option<&str>) -> ! {
    if !e.use_stderr() {
        e.exit();
    }
    let text = e.to_string();
    let line = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .collect::<Vec<_>>()
        .join(" ");
    match program {
        Some(p) => eprintln!("{p}: {line}"),
        None => eprintln!("{line}"),
    }
    std::process::exit(crate::exit::Exit::BadInput.code() as i32);
}

/// This process's arguments as `P`, or the exit of [`exit_on`].
pub fn parse<P: clap::Parser>(program: &str) -> P {
    P::try_parse().unwrap_or_else(|e| exit_on(e, Some(program)))
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Flags {
        #[arg(long)]
        n: u32,
    }

    /// clap's message for a bad value names the flag and the value on its first line,
    /// which is all `exit_on` keeps.
    #[test]
    fn a_usage_error_names_the_flag_and_the_value() {
        let e = Flags::try_parse_from(["x", "--n", "minus"]).unwrap_err();
        assert!(e.use_stderr());
        let first = e.to_string().lines().next().unwrap_or_default().to_owned();
        assert!(first.contains("--n") && first.contains("minus"), "{first}");
    }
}
