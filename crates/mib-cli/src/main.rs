//! The `mib` binary: parses the command line, runs one subcommand, prints errors as one line and
//! maps them to exit codes, the same as `mib-view`'s: 0 success; 2 refused input (a bad file or
//! argument, a gap the model does not accept, an existing output); 1 a failure of the machine
//! (the tensor backend).

/// `println!` that returns the write's error instead of panicking: a reader that closes early
/// (`mib info clip.bvh | head`) ends the command quietly (see `main`), as ripgrep's does.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

/// `print!` as [`outln!`] is `println!`.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)
    }};
}

mod cli;
mod commands;
mod files;
mod model;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let result = match args.command {
        cli::Command::Fill(a) => commands::fill::run(a),
        cli::Command::Info(a) => commands::info::run(a),
        cli::Command::Export(a) => commands::export::run(a),
        cli::Command::Eval(a) => commands::eval::run(a),
        cli::Command::Calibrate(a) => commands::calibrate::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // Standard output closed by its reader: what was asked for has been read.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            // One line: the error and its causes, each printed once.
            let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
            eprintln!("error: {}", chain.join(": "));
            let machine = e.chain().any(|c| {
                c.downcast_ref::<mib_model::Error>()
                    .is_some_and(|m| !m.is_bad_input())
            });
            ExitCode::from(if machine { 1 } else { 2 })
        }
    }
}
