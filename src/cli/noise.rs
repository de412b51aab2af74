//! `medsurf noise IN -o OUT --sigma K`: add seeded Gaussian (or impulsive) noise to a mesh.

use anyhow::{Context, Result};
use medsurf::mesh::io::{MeshFormat, WriteOptions, read_mesh, read_ply_comments, write_mesh};
use medsurf::mesh::noise::{NoiseDirection, NoiseParams, add_noise};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Along the area-weighted vertex normal.
    Normal,
    /// Along a uniformly random unit direction per vertex.
    Random,
}

impl From<Direction> for NoiseDirection {
    fn from(d: Direction) -> NoiseDirection {
        match d {
            Direction::Normal => NoiseDirection::Normal,
            Direction::Random => NoiseDirection::Random,
        }
    }
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl).
    pub input: PathBuf,
    /// Output mesh; the format follows the extension. PLY header comments of a PLY input
    /// are kept.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Standard deviation in mean edge lengths (>= 0), e.g. 0.1.
    #[arg(long, allow_negative_numbers = true)]
    pub sigma: f64,
    /// Displacement direction.
    #[arg(long, value_enum, default_value_t = Direction::Normal)]
    pub direction: Direction,
    /// Seed of the random stream (same seed, same output bytes).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Impulsive noise: move only this fraction of the vertices, in (0, 1].
    #[arg(long, allow_negative_numbers = true)]
    pub impulsive: Option<f64>,
}

pub fn run(args: Args) -> Result<()> {
    let params = NoiseParams {
        sigma: args.sigma,
        direction: args.direction.into(),
        seed: args.seed,
        impulsive: args.impulsive,
    };
    params.validate()?;
    // Check the output extension and folder before doing any work.
    MeshFormat::from_path(&args.output)?;
    super::check_output_path(&args.output, "output mesh")?;
    let mesh = read_mesh(&args.input).context("cannot read the input mesh")?;
    let noisy = add_noise(&mesh, &params)?;
    let mut options = WriteOptions::default();
    if MeshFormat::from_path(&args.input)? == MeshFormat::Ply {
        options.comments = read_ply_comments(&args.input)?;
    }
    write_mesh(&args.output, &noisy, &options).context("cannot write the output mesh")?;
    tracing::info!(
        "wrote {} ({} vertices, sigma {} mean edge lengths, seed {})",
        args.output.display(),
        noisy.n_vertices(),
        params.sigma,
        params.seed
    );
    Ok(())
}
