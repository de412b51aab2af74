//! `medsurf info MESH`: counts, bounding box, area, volume and the validation report.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mesh file (.ply, .obj, .off, .stl).
    pub mesh: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let _ = args;
    anyhow::bail!("mesh reading is not available yet")
}
