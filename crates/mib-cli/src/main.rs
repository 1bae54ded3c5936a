//! The `mib` binary: parses the command line, runs one subcommand, prints errors as one line and
//! maps them to exit codes, the same as `mib-view`'s: 0 success; 2 refused input (a bad file or
//! argument, a gap the model does not accept, an existing output); 1 a failure of the machine
//! (the tensor backend).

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
