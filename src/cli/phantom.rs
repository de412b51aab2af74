//! `medsurf phantom --shape S --dims NX,NY,NZ --spacing SX,SY,SZ -o VOL.nii.gz [--truth T.ply]`:
//! a synthetic volume of an analytic shape (iso-value 50 on the surface) and its true surface.

use anyhow::{Context, Result};
use medsurf::mesh::io::{MeshFormat, WriteOptions as MeshWriteOptions, write_mesh};
use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shape: sphere, ellipsoid, torus, two-spheres or wire (a thin torus).
    #[arg(long, value_parser = parse_shape)]
    pub shape: PhantomShape,
    /// Grid size NX,NY,NZ (each 16..1024).
    #[arg(long, value_parser = parse_dims, default_value = "64,64,64")]
    pub dims: [usize; 3],
    /// Voxel size SX,SY,SZ in mm.
    #[arg(long, value_parser = parse_spacing, default_value = "1,1,1")]
    pub spacing: [f64; 3],
    /// Standard deviation of the multiplicative speckle (Gamma, mean 1); 0 = none.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub speckle: f64,
    /// Gaussian blur sigma in voxels; 0 = none.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub blur: f64,
    /// Seed of the speckle (same seed, same bytes).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output volume (.nii or .nii.gz), float32, iso-value 50 on the surface.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the analytic surface mesh here (.ply, .obj, .off, .stl), world mm (RAS).
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

fn parse_shape(s: &str) -> Result<PhantomShape, String> {
    s.parse()
}

fn parse_triple<T: std::str::FromStr>(s: &str, what: &str) -> Result<[T; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "{what} must be three comma-separated numbers, got {s:?}"
        ));
    }
    let mut out = Vec::with_capacity(3);
    for p in parts {
        out.push(
            p.parse::<T>()
                .map_err(|_| format!("{what}: {p:?} is not a valid number"))?,
        );
    }
    out.try_into().map_err(|_| unreachable!())
}

fn parse_dims(s: &str) -> Result<[usize; 3], String> {
    parse_triple(s, "dims")
}

fn parse_spacing(s: &str) -> Result<[f64; 3], String> {
    parse_triple(s, "spacing")
}

pub fn run(args: Args) -> Result<()> {
    let params = PhantomParams {
        shape: args.shape,
        dims: args.dims,
        spacing: args.spacing,
        speckle: args.speckle,
        blur: args.blur,
        seed: args.seed,
    };
    let lower = args.output.to_string_lossy().to_lowercase();
    if !(lower.ends_with(".nii") || lower.ends_with(".nii.gz")) {
        anyhow::bail!(
            "output {} must end in .nii or .nii.gz",
            args.output.display()
        );
    }
    super::check_output_path(&args.output, "phantom volume")?;
    if let Some(t) = &args.truth {
        MeshFormat::from_path(t)?;
        super::check_output_path(t, "truth mesh")?;
    }
    let ph = phantom(&params)?;
    write_nifti(&args.output, &ph.volume, &WriteOptions::default())
        .context("cannot write the phantom volume")?;
    if let Some(t) = &args.truth {
        let opts = MeshWriteOptions::with_comments([
            "SPACE=RAS".to_string(),
            format!(
                "medsurf phantom {} dims {:?} spacing {:?} analytic volume {} mm^3",
                params.shape, params.dims, params.spacing, ph.analytic_volume
            ),
        ]);
        write_mesh(t, &ph.truth, &opts).context("cannot write the truth mesh")?;
    }
    println!(
        "{} {}x{}x{} spacing {},{},{} mm: analytic volume {:.3} mm^3, iso-value 50 -> {}",
        params.shape,
        params.dims[0],
        params.dims[1],
        params.dims[2],
        params.spacing[0],
        params.spacing[1],
        params.spacing[2],
        ph.analytic_volume,
        args.output.display()
    );
    Ok(())
}
