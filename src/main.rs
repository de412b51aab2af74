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
    /// A mesh's counts, bounding box, area, volume and validation report; or a volume's format, grid, spacing, affine and intensity range.
    Info(cli::info::Args),
    /// Run denoisers on the same noisy mesh and print the comparison table of the thesis.
    Bench(cli::bench::Args),
    /// Add seeded Gaussian or impulsive noise to a mesh.
    Noise(cli::noise::Args),
    /// The nine error metrics (Hurtado 2018, section 6.2) of a result mesh against a reference.
    Compare(cli::compare::Args),
    /// Run a YAML pipeline: load -> threshold -> marching cubes -> denoise passes -> PLY.
    Run(cli::run::RunArgs),
    /// Run a pipeline over a table of subjects (TSV), several at a time; reruns skip up-to-date subjects.
    Batch(cli::batch::Args),
    /// Check a pipeline file (keys, types, ranges, stage order) without reading any voxel.
    Validate(cli::run::ValidateArgs),
    /// List every pipeline stage kind with its parameters, defaults and documentation.
    Stages(cli::run::StagesArgs),
    /// A synthetic volume (NIfTI) with known truth: an analytic shape, or the simulated acquisition of a closed mesh.
    Phantom(cli::phantom::Args),
    /// Segment a volume (NIfTI, MetaImage, NRRD) and extract its closed, outward surface with marching cubes.
    Extract(cli::extract::Args),
    /// Denoise a mesh: Hurtado's adaptive patches (presets + overrides), or a peer method (--method).
    Denoise(Box<cli::denoise::Args>),
    /// Reduce a closed mesh's face count (quadric edge collapse) keeping it closed, manifold and free of self-intersections.
    Decimate(cli::decimate::Args),
    /// Headless PNG pictures (flat, curvature, normals) of meshes, or a comparison sheet.
    Render(cli::render::Args),
    /// Write a PLY with per-vertex colours (curvature or normals) for mesh viewers.
    Colorize(cli::colorize::Args),
}

fn main() -> ExitCode {
    // Behave like other command-line tools when the reader of stdout goes away
    // (`medsurf stages | head`): end quietly instead of panicking on a broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    cli::init_logging(cli.verbose, cli.quiet);
    let result = match cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Noise(a) => cli::noise::run(a),
        Command::Compare(a) => cli::compare::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::Batch(a) => cli::batch::run(a),
        Command::Validate(a) => cli::run::validate(a),
        Command::Stages(a) => cli::run::stages(a),
        Command::Phantom(a) => cli::phantom::run(a),
        Command::Extract(a) => cli::extract::run(a),
        Command::Denoise(a) => cli::denoise::run(*a),
        Command::Decimate(a) => cli::decimate::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::Colorize(a) => cli::colorize::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // The cause chain on one line; a cause whose text the message already holds (typed
            // errors quote their source) is not repeated.
            let mut message = err.to_string();
            for cause in err.chain().skip(1) {
                let text = cause.to_string();
                if !message.contains(&text) {
                    message = format!("{message}: {text}");
                }
            }
            eprintln!("medsurf: error: {message}");
            ExitCode::from(cli::exit_code(&err))
        }
    }
}
