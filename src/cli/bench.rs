//! `medsurf bench --clean CLEAN [--noisy NOISY | --sigma K --direction normal|random --seed S]
//! [--methods all|a,b,c] [--params FILE.yaml] [--format markdown|csv|json] [--out FILE]`:
//! runs every chosen method on the same noisy mesh and prints the thesis-style comparison
//! table (Hurtado 2018, Tables 7.10-7.16): one row per method, the nine metrics and seconds as
//! columns, the best value of each column marked.

use super::noise::Direction;
use anyhow::{Context, Result, bail};
use medsurf::compare::{self, bench};
use medsurf::mesh::io::read_mesh;
use medsurf::mesh::noise::{NoiseParams, add_noise};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Markdown,
    Csv,
    Json,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The clean (reference) mesh.
    #[arg(long)]
    pub clean: PathBuf,
    /// A noisy version of the clean mesh (same vertices and faces, in the same order).
    #[arg(long, conflicts_with_all = ["sigma", "direction", "seed", "impulsive"])]
    pub noisy: Option<PathBuf>,
    /// Make the noisy mesh: Gaussian noise with this sigma, in mean edge lengths.
    #[arg(long, allow_negative_numbers = true)]
    pub sigma: Option<f64>,
    /// Direction of the generated noise.
    #[arg(long, value_enum, default_value = "normal")]
    pub direction: Direction,
    /// Seed of the generated noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Impulsive noise: move only this fraction of the vertices.
    #[arg(long, allow_negative_numbers = true)]
    pub impulsive: Option<f64>,
    /// Methods to run: `all` or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub methods: String,
    /// YAML file of per-method parameter overrides: `sun: {threshold: 0.4}`.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "markdown")]
    pub format: Format,
    /// Write the table here instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Title line of the table (markdown); default: the clean mesh's file name.
    #[arg(long)]
    pub title: Option<String>,
    /// Also draw a PNG sheet: one column per mesh (clean, noisy, each method), rows flat,
    /// curvature and normals, one shared camera.
    #[arg(long, value_name = "OUT.png")]
    pub sheet: Option<PathBuf>,
    /// Panel width and height of the sheet, in pixels.
    #[arg(long, value_name = "W,H", default_value = "240,180", value_parser = parse_size)]
    pub sheet_size: (u32, u32),
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(',')
        .ok_or_else(|| format!("expected W,H (for example 240,180), not {s:?}"))?;
    let parse = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("expected W,H in whole pixels, not {s:?}"))
    };
    Ok((parse(w)?, parse(h)?))
}

pub fn run(args: Args) -> Result<()> {
    let sheet_options = medsurf::render::RenderOptions {
        modes: vec![
            medsurf::render::Mode::Flat,
            medsurf::render::Mode::Curvature,
            medsurf::render::Mode::Normals,
        ],
        width: args.sheet_size.0,
        height: args.sheet_size.1,
        ..Default::default()
    };
    if let Some(p) = &args.sheet {
        // Impossible sizes and a wrong extension fail before any method runs.
        medsurf::render::validate(&sheet_options, 2)?;
        if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            anyhow::bail!("--sheet {}: the sheet is a PNG file (.png)", p.display());
        }
        super::check_output_path(p, "sheet")?;
    }
    if let Some(p) = &args.out {
        super::check_output_path(p, "table")?;
    }
    let runs = method_runs(&args)?;
    let clean = read_mesh(&args.clean)?;
    let noisy = noisy_mesh(&args, &clean)?;
    let title = title(&args);
    let table = bench::run_bench(&title, &clean, &noisy, &runs, |res, reference| {
        medsurf::metrics::compare(res, reference)
            .map(|r| r.metrics().map(|(_, v)| v))
            .map_err(|e| e.to_string())
    })?;
    let text = match args.format {
        Format::Markdown => table.to_markdown(),
        Format::Csv => table.to_csv(),
        Format::Json => table.to_json() + "\n",
    };
    match &args.out {
        Some(p) => medsurf::io_util::write_bytes_atomic(p, text.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?,
        None => print!("{text}"),
    }
    if let Some(p) = &args.sheet {
        let mut panels: Vec<(&str, &medsurf::TriMesh)> = vec![("clean", &clean)];
        for r in table.reference.iter().chain(&table.rows) {
            if let Some(m) = &r.mesh {
                let label = if r.method == "(noisy input)" {
                    "noisy"
                } else {
                    r.method.as_str()
                };
                panels.push((label, m));
            }
        }
        medsurf::render::render_panels(&panels, &sheet_options)?.write_png(p)?;
    }
    Ok(())
}

/// The methods to run (`--methods`, `all` for every one) with their parameter overrides
/// (`--params`), checked before any runs.
fn method_runs(args: &Args) -> Result<Vec<bench::MethodRun>> {
    let names: Vec<String> = if args.methods.trim() == "all" {
        compare::method_names()
            .into_iter()
            .map(String::from)
            .collect()
    } else {
        args.methods
            .split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect()
    };
    if names.is_empty() {
        bail!("--methods lists no method; use `all` or names such as taubin,sun");
    }
    let overrides = match &args.params {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read parameter file {}", p.display()))?;
            bench::parse_params_yaml(&text)
                .with_context(|| format!("in parameter file {}", p.display()))?
        }
        None => Default::default(),
    };
    let runs: Vec<bench::MethodRun> = names
        .iter()
        .map(|n| bench::MethodRun {
            name: n.clone(),
            overrides: overrides.get(n).cloned().unwrap_or_default(),
        })
        .collect();
    bench::validate_runs(&runs)?;
    Ok(runs)
}

/// The noisy mesh: `--noisy` as read (a warning when its counts differ from the clean mesh),
/// or the clean mesh with seeded noise of `--sigma`.
fn noisy_mesh(args: &Args, clean: &medsurf::TriMesh) -> Result<medsurf::TriMesh> {
    Ok(match (&args.noisy, args.sigma) {
        (Some(p), _) => {
            let m = read_mesh(p)?;
            if m.n_vertices() != clean.n_vertices() || m.n_faces() != clean.n_faces() {
                tracing::warn!(
                    "{} has {} vertices / {} faces, the clean mesh {} / {}",
                    p.display(),
                    m.n_vertices(),
                    m.n_faces(),
                    clean.n_vertices(),
                    clean.n_faces()
                );
            }
            m
        }
        (None, Some(sigma)) => add_noise(
            clean,
            &NoiseParams {
                sigma,
                direction: args.direction.into(),
                seed: args.seed,
                impulsive: args.impulsive,
            },
        )?,
        (None, None) => bail!("give --noisy NOISY or --sigma K to make the noisy mesh"),
    })
}

/// The table's title: `--title`, else the clean mesh's name and how the noisy one was made.
fn title(args: &Args) -> String {
    args.title.clone().unwrap_or_else(|| {
        let name = args
            .clean
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match (&args.noisy, args.sigma) {
            (Some(n), _) => format!("{name} vs {}", n.display()),
            (None, Some(s)) => format!(
                "{name}, sigma {s} x mean edge, {:?} direction, seed {}",
                args.direction, args.seed
            ),
            _ => name,
        }
    })
}
