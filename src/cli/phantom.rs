//! `medsurf phantom`: a synthetic volume with known truth, NIfTI float32, iso-value 50 on the
//! surface. Either an analytic shape (`--shape S --dims NX,NY,NZ`) with its analytic surface, or
//! the simulated acquisition of a closed mesh (`--from-mesh MESH`: partial-volume sampling on a
//! grid around it, blur, speckle) with the mesh itself as truth.

use anyhow::{Context, Result, anyhow};
use medsurf::mesh::io::{
    MeshFormat, WriteOptions as MeshWriteOptions, read_mesh, read_ply_comments, write_mesh,
};
use medsurf::volume::mesh_phantom::{
    DEFAULT_MARGIN_MM, DEFAULT_SUBSAMPLES, MeshGrid, MeshPhantomError, MeshPhantomParams,
    phantom_from_mesh,
};
use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
use std::path::{Path, PathBuf};

// `conflicts_with = "shape"` rather than `requires = "from_mesh"` for the mesh-only options:
// clap accepts any member of a group for `requires` (clap-rs/clap#4707).
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["shape", "from_mesh"])))]
pub struct Args {
    /// Analytic shape: sphere, ellipsoid, torus, two-spheres or wire (a thin torus).
    #[arg(long, value_parser = parse_shape)]
    pub shape: Option<PhantomShape>,
    /// Instead of a shape: simulate the acquisition of this closed mesh (.ply, .obj, .off, .stl;
    /// world mm, RAS; a PLY tagged `SPACE=LPS` is turned to RAS). The grid covers its bounding
    /// box plus --margin at --spacing; each voxel is 100 x the inside fraction of its box
    /// (--subsamples^3 samples), then --blur, then --speckle.
    #[arg(long, value_name = "MESH")]
    pub from_mesh: Option<PathBuf>,
    /// Grid size NX,NY,NZ (each 16..1024); --shape only (a mesh's grid follows the mesh).
    #[arg(long, value_parser = parse_dims, default_value = "64,64,64", conflicts_with = "from_mesh")]
    pub dims: [usize; 3],
    /// Voxel size SX,SY,SZ in mm.
    #[arg(long, value_parser = parse_spacing, default_value = "1,1,1")]
    pub spacing: [f64; 3],
    /// Standard deviation of the multiplicative speckle (Gamma, mean 1); 0 = none.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub speckle: f64,
    /// Gaussian blur sigma in voxels (per axis); 0 = none.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub blur: f64,
    /// Seed of the speckle (same seed, same bytes, any thread count).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// With --from-mesh: background around the mesh's bounding box, mm [default: 4].
    #[arg(
        long,
        value_name = "MM",
        allow_negative_numbers = true,
        conflicts_with = "shape"
    )]
    pub margin: Option<f64>,
    /// With --from-mesh: sub-samples per voxel and axis (1..=16; K^3 per voxel) [default: 4].
    #[arg(long, value_name = "K", conflicts_with = "shape")]
    pub subsamples: Option<usize>,
    /// Output volume (.nii or .nii.gz), float32, iso-value 50 on the surface.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the true surface here (.ply, .obj, .off, .stl), world mm (RAS): the analytic
    /// surface, or the input mesh.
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
    match (&args.from_mesh, args.shape) {
        (Some(mesh), _) => run_mesh(&args, mesh),
        (None, Some(shape)) => run_shape(&args, shape),
        (None, None) => anyhow::bail!("give --shape or --from-mesh"),
    }
}

fn run_shape(args: &Args, shape: PhantomShape) -> Result<()> {
    let params = PhantomParams {
        shape,
        dims: args.dims,
        spacing: args.spacing,
        speckle: args.speckle,
        blur: args.blur,
        seed: args.seed,
    };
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

fn run_mesh(args: &Args, path: &Path) -> Result<()> {
    let mut mesh = read_mesh(path)?;
    if MeshFormat::from_path(path)? == MeshFormat::Ply
        && read_ply_comments(path)?
            .iter()
            .any(|c| c.trim().eq_ignore_ascii_case("SPACE=LPS"))
    {
        tracing::info!("{}: SPACE=LPS, turned to RAS", path.display());
        for p in mesh.positions_mut() {
            p.x = -p.x;
            p.y = -p.y;
        }
    }
    // NIfTI-1 stores each dimension in 16 bits: refuse before the work, not after.
    if let Ok(g) = MeshGrid::for_mesh(
        &mesh,
        args.spacing,
        args.margin.unwrap_or(DEFAULT_MARGIN_MM),
    ) && let Some(a) = (0..3).find(|&a| g.dims[a] > i16::MAX as usize)
    {
        anyhow::bail!(
            "{}: the grid would have {} voxels along {}, more than NIfTI-1's {}; use a coarser \
             spacing along that axis",
            path.display(),
            g.dims[a],
            ["x", "y", "z"][a],
            i16::MAX
        );
    }
    let params = MeshPhantomParams {
        spacing: args.spacing,
        margin: args.margin.unwrap_or(DEFAULT_MARGIN_MM),
        subsamples: args.subsamples.unwrap_or(DEFAULT_SUBSAMPLES),
        blur: args.blur,
        speckle: args.speckle,
        seed: args.seed,
    };
    let ph = phantom_from_mesh(&mesh, &params).map_err(|e| match e {
        MeshPhantomError::Param(_) => anyhow!(e),
        _ => anyhow!("{}: {e}", path.display()),
    })?;
    write_nifti(&args.output, &ph.volume, &WriteOptions::default())
        .context("cannot write the phantom volume")?;
    let g = &ph.grid;
    if let Some(t) = &args.truth {
        let opts = MeshWriteOptions::with_comments([
            "SPACE=RAS".to_string(),
            format!(
                "medsurf phantom --from-mesh {} spacing {:?}: the input mesh, world mm, \
                 encloses {} mm^3",
                path.file_name().unwrap_or_default().to_string_lossy(),
                g.spacing,
                ph.mesh_volume
            ),
        ]);
        write_mesh(t, &mesh, &opts).context("cannot write the truth mesh")?;
    }
    let rel = if ph.mesh_volume > 0.0 {
        100.0 * (ph.sampled_volume - ph.mesh_volume) / ph.mesh_volume
    } else {
        0.0
    };
    println!(
        "{} {}x{}x{} spacing {},{},{} mm, voxel 0 at ({:.3}, {:.3}, {:.3}): mesh volume {:.3} mm^3, \
         partial-volume sum {:.3} mm^3 ({rel:+.3} %), iso-value 50 -> {}",
        path.display(),
        g.dims[0],
        g.dims[1],
        g.dims[2],
        g.spacing[0],
        g.spacing[1],
        g.spacing[2],
        g.origin[0],
        g.origin[1],
        g.origin[2],
        ph.mesh_volume,
        ph.sampled_volume,
        args.output.display()
    );
    Ok(())
}
