//! `medsurf denoise IN -o OUT [--preset P] [--alpha A] ...`: Hurtado's adaptive-patch
//! denoising (see `medsurf::denoise`). Flags override the preset.

use anyhow::{Context, Result};
use medsurf::denoise::{DenoiseOverrides, DenoiseParams, Preset, denoise};
use medsurf::mesh::io::{MeshFormat, WriteOptions, read_mesh, read_ply_comments, write_mesh};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl).
    pub input: PathBuf,
    /// Output mesh; the format follows the extension.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Parameter preset: staircase, noise, thesis-sharpsphere, thesis-sharpsphere-bilateral,
    /// thesis-dragon, thesis-block, thesis-devil, thesis-fandisk, thesis-joint,
    /// thesis-balljoint, thesis-gargoyle, thesis-building, thesis-keyboard.
    #[arg(long, default_value = "noise")]
    pub preset: String,
    /// alpha: weight of the normal-variation term (eq. 4-17).
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f64>,
    /// beta: weight of the distance-to-reference term.
    #[arg(long, allow_negative_numbers = true)]
    pub beta: Option<f64>,
    /// gamma: weight of the regularity (gradient) term.
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// delta: weight of the normal-coherence term.
    #[arg(long, allow_negative_numbers = true)]
    pub delta: Option<f64>,
    /// External iterations.
    #[arg(long)]
    pub external_iterations: Option<usize>,
    /// Patch-based normal filtering iterations (eq. 5-1).
    #[arg(long)]
    pub patch_iterations: Option<usize>,
    /// Bilateral normal filtering iterations (eq. 5-2).
    #[arg(long)]
    pub bilateral_iterations: Option<usize>,
    /// Vertex updating iterations (eq. 5-4).
    #[arg(long)]
    pub vertex_iterations: Option<usize>,
    /// Neighbourhood radius in mean edge lengths.
    #[arg(long, allow_negative_numbers = true)]
    pub max_distance: Option<f64>,
    /// Maximum faces (QP variables) per neighbourhood.
    #[arg(long)]
    pub max_vars: Option<usize>,
    /// Prefilter: bilateral normal iterations before the loop.
    #[arg(long)]
    pub prefilter_normal_iterations: Option<usize>,
    /// Prefilter: vertex updating iterations before the loop.
    #[arg(long)]
    pub prefilter_vertex_iterations: Option<usize>,
    /// Worker threads (default: all cores). The output is identical for any value.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the run report (times, QP statistics, parameters) as JSON.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

impl Args {
    fn overrides(&self) -> DenoiseOverrides {
        DenoiseOverrides {
            alpha: self.alpha,
            beta: self.beta,
            gamma: self.gamma,
            delta: self.delta,
            external_iterations: self.external_iterations,
            patch_iterations: self.patch_iterations,
            bilateral_iterations: self.bilateral_iterations,
            vertex_iterations: self.vertex_iterations,
            max_distance: self.max_distance,
            max_vars: self.max_vars,
            prefilter_normal_iterations: self.prefilter_normal_iterations,
            prefilter_vertex_iterations: self.prefilter_vertex_iterations,
            ..DenoiseOverrides::default()
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let preset: Preset = args.preset.parse()?;
    let mut params = DenoiseParams::from_preset(preset);
    args.overrides().apply(&mut params);
    params.validate()?;
    if args.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    // Check the output extension before doing any work.
    MeshFormat::from_path(&args.output)?;
    let mut mesh = read_mesh(&args.input)
        .with_context(|| format!("cannot read the input mesh {}", args.input.display()))?;
    let run = |mesh: &mut medsurf::TriMesh| denoise(mesh, &params);
    let report = match args.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .context("cannot start the thread pool")?
            .install(|| run(&mut mesh)),
        None => run(&mut mesh),
    }
    .with_context(|| format!("cannot denoise {}", args.input.display()))?;
    let mut options = WriteOptions::default();
    if MeshFormat::from_path(&args.input)? == MeshFormat::Ply {
        options.comments = read_ply_comments(&args.input)?;
    }
    write_mesh(&args.output, &mesh, &options)
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    if let Some(path) = &args.report {
        let json = serde_json::to_vec_pretty(&report)?;
        medsurf::io_util::write_bytes_atomic(path, &json)
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    tracing::info!(
        "denoised {} ({} faces, preset {preset}) in {:.2} s: {} QPs, mean n {:.1}",
        args.input.display(),
        report.n_faces,
        report.total_seconds,
        report.qp.count,
        report.qp.mean_n
    );
    Ok(())
}
