//! `medsurf decimate IN -o OUT (--ratio R | --target-faces N) [--max-error MM] [--no-volume]
//! [--report R.json]`: quadric edge collapse that keeps the surface closed, manifold and free of
//! self-intersections (see `medsurf::mesh::decimate`).

use anyhow::{Context, Result};
use medsurf::mesh::decimate::{DecimateParams, decimate, distance_to_input};
use medsurf::mesh::io::{MeshFormat, WriteOptions, read_mesh, read_ply_comments, write_mesh};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl): closed, manifold and consistently oriented.
    pub input: PathBuf,
    /// Output mesh; the format follows the extension. PLY header comments of a PLY input are
    /// kept.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Fraction of the faces to keep, in (0, 1]: 0.1 keeps 10 %.
    #[arg(long, allow_negative_numbers = true, conflicts_with = "target_faces")]
    pub ratio: Option<f64>,
    /// Number of faces to keep.
    #[arg(long)]
    pub target_faces: Option<usize>,
    /// Refuse collapses that put the surface further than this many mm from the input: every
    /// input vertex and face centroid stays within it of the result, and the new vertices and
    /// sample points of the new faces within it of the input. Alone, decimation goes on while
    /// collapses stay within the bound.
    #[arg(long, allow_negative_numbers = true)]
    pub max_error: Option<f64>,
    /// Do not keep the enclosed volume (plain quadric placement).
    #[arg(long)]
    pub no_volume: bool,
    /// Worker threads (default: all cores). The output is identical for any value.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write a JSON report: faces before/after, refused collapses, volume change, Hausdorff and
    /// mean distance to the input (mm), seconds.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct Report {
    input: String,
    output: String,
    params: DecimateParams,
    #[serde(flatten)]
    decimate: medsurf::mesh::decimate::DecimateReport,
    distance_to_input: medsurf::mesh::decimate::InputDistance,
    seconds: f64,
}

pub fn run(args: Args) -> Result<()> {
    let params = DecimateParams {
        ratio: args.ratio,
        target_faces: args.target_faces,
        max_error_mm: args.max_error,
        preserve_volume: !args.no_volume,
    };
    params.validate().map_err(|e| {
        anyhow::anyhow!("{e}")
            .context("medsurf decimate: use --ratio, --target-faces or --max-error")
    })?;
    // Check the output extension and folders before doing any work.
    MeshFormat::from_path(&args.output)?;
    super::check_output_path(&args.output, "output mesh")?;
    if let Some(r) = &args.report {
        super::check_output_path(r, "report")?;
    }
    let mesh = read_mesh(&args.input)
        .with_context(|| format!("cannot read the input mesh {}", args.input.display()))?;
    let pool = super::thread_pool(args.threads)?;
    let start = std::time::Instant::now();
    let (out, rep) = pool
        .install(|| decimate(&mesh, &params))
        .with_context(|| format!("cannot decimate {}", args.input.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    let mut options = WriteOptions::default();
    if MeshFormat::from_path(&args.input)? == MeshFormat::Ply {
        options.comments = read_ply_comments(&args.input)?;
    }
    write_mesh(&args.output, &out, &options)
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    tracing::info!(
        "decimated {}: {} -> {} faces in {seconds:.2} s, volume change {:+.4} %",
        args.input.display(),
        rep.faces_before,
        rep.faces_after,
        100.0 * rep.volume_change
    );
    if let Some(path) = &args.report {
        let distance = pool.install(|| distance_to_input(&out, &mesh))?;
        let report = Report {
            input: args.input.display().to_string(),
            output: args.output.display().to_string(),
            params,
            decimate: rep,
            distance_to_input: distance,
            seconds,
        };
        let json = serde_json::to_vec_pretty(&report)?;
        medsurf::io_util::write_bytes_atomic(path, &json)
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    Ok(())
}
