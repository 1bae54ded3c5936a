//! The `mib` binary: parses the command line, runs one subcommand, prints errors as one line and
//! maps them to exit codes (2: bad input or refused operation).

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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error chain joined with ": ".
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            let mut line = String::new();
            for c in chain {
                if !line.contains(&c) {
                    if !line.is_empty() {
                        line.push_str(": ");
                    }
                    line.push_str(&c);
                }
            }
            eprintln!("error: {line}");
            ExitCode::from(2)
        }
    }
}
