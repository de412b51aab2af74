//! `medsurf denoise IN -o OUT [--preset P] [--alpha A] ...`: Hurtado's adaptive-patch
//! denoising (see `medsurf::denoise`); flags override the preset. With `--method NAME
//! [--param KEY=VALUE ...]` one of the peer methods of `medsurf::compare` runs instead.

use anyhow::{Context, Result};
use medsurf::compare;
use medsurf::denoise::{DenoiseOverrides, DenoiseParams, Preset, denoise};
use medsurf::mesh::io::{MeshFormat, WriteOptions, read_mesh, read_ply_comments, write_mesh};
use std::path::Path;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl).
    #[arg(required_unless_present = "list_methods")]
    pub input: Option<PathBuf>,
    /// Output mesh; the format follows the extension.
    #[arg(short, long, required_unless_present = "list_methods")]
    pub output: Option<PathBuf>,
    /// Method: adaptive (Hurtado's adaptive patches, the default), or a peer for comparison:
    /// laplacian, taubin, hc-laplacian, fleishman, jones, sun, bilateral-normal, guided, l0.
    #[arg(short, long, default_value = "adaptive")]
    pub method: String,
    /// A parameter, e.g. `--param iterations=20` (repeatable): of a peer method (see
    /// `--list-methods`), or for the adaptive method any key of the pipeline's `denoise` stage
    /// (`medsurf stages`), e.g. `--param sigma_s=0.5`; flags below override `--param`.
    #[arg(short, long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// List the methods with their parameters and defaults, and exit.
    #[arg(long)]
    pub list_methods: bool,
    /// Parameter preset: auto (the noise pass adapted to the noise it measures), staircase,
    /// noise, thesis-sharpsphere, thesis-sharpsphere-bilateral, thesis-dragon, thesis-block,
    /// thesis-devil, thesis-fandisk, thesis-joint, thesis-balljoint, thesis-gargoyle,
    /// thesis-building, thesis-keyboard.
    #[arg(long, default_value = "auto")]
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
    /// Prefilter: rounds of those normal and vertex iterations, the normals recomputed from
    /// the moved surface each round (thesis-fandisk: 3 rounds of 1 + 7).
    #[arg(long)]
    pub prefilter_rounds: Option<usize>,
    /// Fold guard: shorten vertex steps that would create a self-intersection or flip a face
    /// (`true`, the default, or `false` for the thesis' unguarded vertex updating).
    #[arg(long)]
    pub guard: Option<bool>,
    /// Volume preservation: `local` (default of the staircase, noise and auto presets) or `off`
    /// (always off on an open surface whose border moves: it encloses no volume).
    #[arg(long, value_parser = parse_volume_mode)]
    pub volume: Option<medsurf::denoise::volume::VolumeMode>,
    /// Hold the border vertices of an open surface at their input positions (`true`), or
    /// denoise them too (`false`, the default; they never slide along the surface).
    #[arg(long)]
    pub fix_boundary: Option<bool>,
    /// Worker threads (default: all cores). The output is identical for any value.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the run report (times, QP statistics, parameters) as JSON.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

fn parse_volume_mode(s: &str) -> Result<medsurf::denoise::volume::VolumeMode, String> {
    use medsurf::denoise::volume::VolumeMode;
    match s {
        "local" => Ok(VolumeMode::Local),
        "off" => Ok(VolumeMode::Off),
        _ => Err(format!("unknown volume mode {s:?}; expected local or off")),
    }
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
            prefilter_rounds: self.prefilter_rounds,
            guard: self.guard,
            volume: self.volume,
            fix_boundary: self.fix_boundary,
            ..DenoiseOverrides::default()
        }
    }
}

/// `--param KEY=VALUE` pairs of the adaptive method, read as the YAML mapping of a pipeline's
/// `denoise` stage (so the keys, types and error messages are the pipeline's).
fn adaptive_param_overrides(pairs: &[String]) -> Result<DenoiseOverrides> {
    let mut yaml = String::new();
    for pair in pairs {
        let Some((key, value)) = pair.split_once('=') else {
            anyhow::bail!("--param {pair:?}: expected KEY=VALUE, e.g. --param sigma_s=0.5");
        };
        yaml.push_str(&format!("{}: {}\n", key.trim(), value.trim()));
    }
    if yaml.is_empty() {
        return Ok(DenoiseOverrides::default());
    }
    serde_saphyr::from_str::<DenoiseOverrides>(&yaml).map_err(|e| {
        anyhow::anyhow!(
            "--param: {e}\n(the adaptive method takes the keys of a pipeline's denoise stage; see `medsurf stages`)"
        )
    })
}

/// Text of `--list-methods`: every method, its parameters, defaults and help.
pub fn method_listing() -> String {
    let mut s = String::from(
        "adaptive: Hurtado's adaptive patches (the default); parameters: the flags of `medsurf denoise --help`\n",
    );
    for m in compare::methods().iter().filter(|m| m.name() != "adaptive") {
        s += &format!("{}: {}\n", m.name(), m.summary());
        for p in m.params() {
            let d = p
                .default
                .map(|d| d.to_string())
                .unwrap_or_else(|| "auto".into());
            s += &format!("    {} = {}  ({})\n", p.name, d, p.help);
        }
    }
    s
}

/// Runs a peer method of `medsurf::compare` on a mesh file.
fn run_peer(args: &Args, input: &Path, output: &Path) -> Result<()> {
    let method = compare::find(&args.method)?;
    let overrides = compare::parse_overrides(&args.params)?;
    let params = compare::resolve(method, &overrides)?;
    MeshFormat::from_path(output)?;
    super::check_output_path(output, "output mesh")?;
    if let Some(r) = &args.report {
        super::check_output_path(r, "report")?;
    }
    let mut mesh = read_mesh(input)?;
    let pool = super::thread_pool(args.threads)?;
    pool.install(|| method.run(&mut mesh, &params))
        .with_context(|| format!("cannot denoise {}", input.display()))?;
    let desc: Vec<String> = params
        .iter()
        .map(|(k, v)| format!("{k}={}", v.map(|x| x.to_string()).unwrap_or("auto".into())))
        .collect();
    let opts = WriteOptions::with_comments([format!(
        "medsurf denoise --method {} {}",
        method.name(),
        desc.join(" ")
    )]);
    write_mesh(output, &mesh, &opts)
        .with_context(|| format!("cannot write {}", output.display()))?;
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    if args.list_methods {
        print!("{}", method_listing());
        return Ok(());
    }
    let (Some(input), Some(output)) = (args.input.clone(), args.output.clone()) else {
        anyhow::bail!("medsurf denoise needs an input mesh and -o OUTPUT");
    };
    if args.method != "adaptive" {
        return run_peer(&args, &input, &output);
    }
    let preset: Preset = args.preset.parse()?;
    let param_overrides = adaptive_param_overrides(&args.params)?;
    let with_overrides = |mut p: DenoiseParams| {
        param_overrides.apply(&mut p);
        args.overrides().apply(&mut p);
        p
    };
    // Checked before reading the mesh; `auto` changes only the prefilter once it has seen it.
    with_overrides(DenoiseParams::from_preset(preset)).validate()?;
    if args.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    // Check the output extension and folder before doing any work.
    MeshFormat::from_path(&output)?;
    super::check_output_path(&output, "output mesh")?;
    if let Some(r) = &args.report {
        super::check_output_path(r, "report")?;
    }
    let mut mesh = read_mesh(&input)
        .with_context(|| format!("cannot read the input mesh {}", input.display()))?;
    // `auto` may have run the chosen pass already as one of its trials (kept when no override
    // changes it: the pass is deterministic, so running it again gives the same bits).
    let pool = match args.threads {
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the thread pool")?,
        ),
        None => None,
    };
    let (chosen, auto, trial) = match preset {
        Preset::Auto => {
            let (p, c, t) = in_pool(&pool, || {
                medsurf::denoise::adapt::auto_params_and_pass(&mesh)
            });
            (p, Some(c), t)
        }
        _ => (DenoiseParams::from_preset(preset), None, None),
    };
    let params = with_overrides(chosen);
    params.validate()?;
    if let Some(a) = &auto {
        tracing::info!(
            "auto: noise {:.3} mean edge lengths, prefilter {} + {}",
            a.noise_sigma,
            a.prefilter_normal_iterations,
            a.prefilter_vertex_iterations
        );
    }
    let report = match trial.filter(|_| params == chosen) {
        Some((out, report)) => {
            mesh = out;
            Ok(report)
        }
        None => in_pool(&pool, || denoise(&mut mesh, &params)),
    }
    .with_context(|| format!("cannot denoise {}", input.display()))?;
    let report = medsurf::denoise::DenoiseReport { auto, ..report };
    if report.free_boundary_vertices > 0 {
        tracing::info!(
            "open surface: its {} border vertices were denoised too and the volume correction \
             was off (an open surface whose border moves encloses no volume); \
             `--fix-boundary true` holds the border",
            report.free_boundary_vertices
        );
    }
    let mut options = WriteOptions::default();
    if MeshFormat::from_path(&input)? == MeshFormat::Ply {
        options.comments = read_ply_comments(&input)?;
    }
    write_mesh(&output, &mesh, &options)
        .with_context(|| format!("cannot write {}", output.display()))?;
    if let Some(path) = &args.report {
        let json = serde_json::to_vec_pretty(&report)?;
        medsurf::io_util::write_bytes_atomic(path, &json)
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    tracing::info!(
        "denoised {} ({} faces, preset {preset}) in {:.2} s: {} QPs, mean n {:.1}",
        input.display(),
        report.n_faces,
        report.total_seconds,
        report.qp.count,
        report.qp.mean_n
    );
    Ok(())
}

/// Runs `f` in `pool` (the `--threads` pool) if there is one, else in the global pool.
fn in_pool<R: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}
