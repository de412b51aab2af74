//! `medsurf smooth IN -o OUT --method NAME [--param key=value ...]`: runs one peer denoiser
//! (the comparison methods of [`medsurf::compare`]) on a mesh file.

use anyhow::{Context, Result};
use medsurf::compare;
use medsurf::mesh::io::{WriteOptions, read_mesh, write_mesh};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input mesh (.ply, .obj, .off, .stl).
    pub input: Option<PathBuf>,
    /// Output mesh; the format follows the extension.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Method: laplacian, taubin, hc-laplacian, fleishman, jones, sun, bilateral-normal,
    /// guided, l0.
    #[arg(short, long, default_value = "bilateral-normal")]
    pub method: String,
    /// Override a parameter of the method, e.g. `--param iterations=20` (repeatable).
    #[arg(short, long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// List the methods with their parameters and defaults, and exit.
    #[arg(long)]
    pub list: bool,
}

/// Text of `--list`: every method, its parameters, defaults and help.
pub fn method_listing() -> String {
    let mut s = String::new();
    for m in compare::methods() {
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

pub fn run(args: Args) -> Result<()> {
    if args.list {
        print!("{}", method_listing());
        return Ok(());
    }
    let input = args
        .input
        .context("missing the input mesh (medsurf smooth IN -o OUT --method NAME)")?;
    let output = args.output.context("missing -o OUT")?;
    let method = compare::find(&args.method)?;
    let overrides = compare::parse_overrides(&args.params)?;
    let params = compare::resolve(method, &overrides)?;
    let mut mesh = read_mesh(&input)?;
    let t = std::time::Instant::now();
    method
        .run(&mut mesh, &params)
        .with_context(|| format!("smoothing {}", input.display()))?;
    tracing::info!("{} took {:.3} s", method.name(), t.elapsed().as_secs_f64());
    let desc: Vec<String> = params
        .iter()
        .map(|(k, v)| format!("{k}={}", v.map(|x| x.to_string()).unwrap_or("auto".into())))
        .collect();
    let opts = WriteOptions::with_comments([format!(
        "medsurf smooth --method {} {}",
        method.name(),
        desc.join(" ")
    )]);
    write_mesh(&output, &mesh, &opts)?;
    Ok(())
}
