//! `medsurf compare RESULT REFERENCE`: the nine metrics of Hurtado (2018), section 6.2.

use anyhow::{Context, Result};
use medsurf::mesh::io::read_mesh;
use medsurf::metrics::compare;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The evaluated mesh M' (for example a denoised surface).
    pub result: PathBuf,
    /// The reference ("desired") mesh M.
    pub reference: PathBuf,
    /// Print exactly one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let result = read_mesh(&args.result).context("cannot read the result mesh")?;
    let reference = read_mesh(&args.reference).context("cannot read the reference mesh")?;
    let report = compare(&result, &reference).context("cannot compare the meshes")?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "result     {} ({} vertices, {} faces)",
        args.result.display(),
        report.result_vertices,
        report.result_faces
    );
    println!(
        "reference  {} ({} vertices, {} faces)",
        args.reference.display(),
        report.reference_vertices,
        report.reference_faces
    );
    let eq = [
        "6-5", "6-13", "6-8", "6-16", "6-14", "6-11", "6-18", "6.2.8", "6-22",
    ];
    println!("{:<22} {:>16}  thesis eq.", "metric", "value");
    for ((name, v), e) in report.metrics().iter().zip(eq) {
        println!("{name:<22} {v:>16.6e}  {e}");
    }
    println!(
        "{:<22} {:>16.6e}",
        "max_vertex_distance", report.max_vertex_distance
    );
    Ok(())
}
