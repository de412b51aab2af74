//! The `medsurf` command line: parse arguments, run one subcommand, map errors to exit codes.
//!
//! Each subcommand lives in its own file under `src/cli/`, with a clap `Args` struct and a
//! `run(args) -> anyhow::Result<()>`. Errors print once, as one line with their cause chain.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Medical image volumes to clean, watertight, detail-preserving surface meshes.
#[derive(Parser, Debug)]
#[command(name = "medsurf", version, about, long_about = None)]
struct Cli {
    /// More log output (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Counts, bounding box, area, volume and a validation report of a mesh.
    Info(cli::info::Args),
    /// Smooth a mesh with one of the peer denoisers (laplacian, taubin, sun, guided, l0, ...).
    Smooth(cli::smooth::Args),
    /// Run denoisers on the same noisy mesh and print the comparison table of the thesis.
    Bench(cli::bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    cli::init_logging(cli.verbose, cli.quiet);
    let result = match cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Smooth(a) => cli::smooth::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("medsurf: error: {err:#}");
            ExitCode::from(cli::exit_code(&err))
        }
    }
}
