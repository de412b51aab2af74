//! `medsurf colorize MESH -o OUT.ply --by curvature`: per-vertex colours for viewers such as
//! MeshLab (PLY `red green blue`).

use anyhow::{Context, Result, bail};
use medsurf::mesh::io::{MeshFormat, WriteOptions, read_mesh, write_mesh};
use medsurf::render::{self, ColourBy};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum By {
    /// Signed mean curvature, blue (concave) - white - red (convex), as `render --mode curvature`.
    Curvature,
    /// Area-weighted vertex normal as RGB (n + 1) / 2.
    Normals,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl).
    pub mesh: PathBuf,
    /// Output mesh; must be .ply (the only format here with vertex colours).
    #[arg(short, long)]
    pub output: PathBuf,
    /// What the colours show.
    #[arg(long, value_enum, default_value_t = By::Curvature)]
    pub by: By,
    /// Curvature colour range LO,HI (LO blue, midpoint white, HI red); default: symmetric,
    /// the 95th percentile of |H|. Give the same range to colour several meshes alike.
    #[arg(long, value_parser = super::render::parse_pair, allow_hyphen_values = true)]
    pub range: Option<(f64, f64)>,
    /// Write ASCII PLY instead of binary.
    #[arg(long)]
    pub ascii: bool,
}

pub fn run(args: Args) -> Result<()> {
    let fmt = MeshFormat::from_path(&args.output)?;
    if fmt != MeshFormat::Ply {
        bail!(
            "output '{}' must be a .ply file: only PLY stores per-vertex colours",
            args.output.display()
        );
    }
    super::check_output_path(&args.output, "output mesh")?;
    let mesh = read_mesh(&args.mesh).context("cannot read the input mesh")?;
    let by = match args.by {
        By::Curvature => ColourBy::Curvature,
        By::Normals => ColourBy::Normals,
    };
    let vc = render::vertex_colours(&mesh, by, args.range)?;
    let mut comments = vec![format!(
        "medsurf colorize --by {}",
        match by {
            ColourBy::Curvature => "curvature",
            ColourBy::Normals => "normals",
        }
    )];
    if let Some((lo, hi)) = vc.range {
        comments.push(format!("curvature range {lo} {hi} (blue to red)"));
        tracing::info!("curvature range {lo} .. {hi}");
    }
    let options = WriteOptions {
        ascii: args.ascii,
        comments,
        colors: Some(vc.colours),
        ..Default::default()
    };
    write_mesh(&args.output, &mesh, &options)
        .with_context(|| format!("cannot write '{}'", args.output.display()))?;
    Ok(())
}
