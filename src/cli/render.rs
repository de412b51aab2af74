//! `medsurf render MESH [MESH ...] -o OUT.png`: headless pictures (flat shading, mean-curvature
//! map, normal map) of one mesh or a comparison sheet of several meshes and modes.

use anyhow::{Context, Result, bail};
use medsurf::mesh::io::read_mesh;
use medsurf::render::{self, Mode, Projection, RenderOptions};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mesh files (.ply, .obj, .off, .stl), one sheet column each.
    #[arg(required = true)]
    pub meshes: Vec<PathBuf>,
    /// Output PNG file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Render mode(s), one sheet row each: flat, curvature, normals, or a list such as
    /// flat,curvature,normals.
    #[arg(long = "mode", value_delimiter = ',', default_value = "flat")]
    pub modes: Vec<Mode>,
    /// Width of one panel in pixels (1..=16384).
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Height of one panel in pixels (1..=16384).
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Camera direction as AZIMUTH,ELEVATION in degrees (azimuth 0 looks along +y, elevation
    /// 90 looks down from +z).
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true, default_value = "30,20")]
    pub view: (f64, f64),
    /// Panel labels, one per mesh, in order (default: the file names without extension on
    /// sheets, none on a single image).
    #[arg(long = "label", num_args = 1..)]
    pub labels: Vec<String>,
    /// Curvature colour range LO,HI (LO blue, midpoint white, HI red); default: symmetric,
    /// the 95th percentile of |H| over all meshes.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub range: Option<(f64, f64)>,
    /// Samples per pixel along each axis (1..=8) for anti-aliasing.
    #[arg(long, default_value_t = 3)]
    pub supersample: u32,
    /// Perspective camera (default orthographic).
    #[arg(long)]
    pub perspective: bool,
    /// Skip faces seen from behind (default: draw them, brown in flat mode).
    #[arg(long)]
    pub cull_back_faces: bool,
    /// No colour bar in curvature panels.
    #[arg(long)]
    pub no_colour_bar: bool,
    /// Fit the camera to each mesh alone (default: one camera for all panels, so that they
    /// compare).
    #[arg(long)]
    pub fit_each: bool,
}

/// Parses `A,B` into two finite numbers.
pub fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b] = parts[..] else {
        return Err(format!(
            "expected two numbers separated by a comma, got '{s}'"
        ));
    };
    let num = |x: &str| {
        x.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("'{x}' is not a finite number (in '{s}')"))
    };
    Ok((num(a)?, num(b)?))
}

/// Checks that `path` ends in `.png`.
fn check_png(path: &Path) -> Result<()> {
    let ok = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !ok {
        bail!(
            "output '{}' must be a .png file (medsurf render writes PNG images)",
            path.display()
        );
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    check_png(&args.output)?;
    super::check_output_path(&args.output, "picture")?;
    let sheet = args.meshes.len() > 1 || args.modes.len() > 1;
    let labels: Vec<String> = if !args.labels.is_empty() {
        args.labels.clone()
    } else if sheet {
        args.meshes
            .iter()
            .map(|p| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| p.display().to_string())
            })
            .collect()
    } else {
        Vec::new()
    };
    let opts = RenderOptions {
        modes: args.modes.clone(),
        width: args.width,
        height: args.height,
        view: args.view,
        labels,
        range: args.range,
        supersample: args.supersample,
        projection: if args.perspective {
            Projection::Perspective
        } else {
            Projection::Orthographic
        },
        cull_back_faces: args.cull_back_faces,
        colour_bar: !args.no_colour_bar,
        shared_camera: !args.fit_each,
        ..Default::default()
    };
    // Fail on impossible options before reading any mesh.
    render::validate(&opts, args.meshes.len())?;
    if !opts.labels.is_empty() && opts.labels.len() != args.meshes.len() {
        bail!(render::RenderError::LabelCount {
            labels: opts.labels.len(),
            meshes: args.meshes.len(),
        });
    }
    let meshes = args
        .meshes
        .iter()
        .map(|p| read_mesh(p).context("cannot read an input mesh"))
        .collect::<Result<Vec<_>>>()?;
    for (m, p) in meshes.iter().zip(&args.meshes) {
        if m.n_faces() == 0 {
            bail!(
                "mesh '{}' has no faces: there is nothing to render",
                p.display()
            );
        }
    }
    let refs: Vec<_> = meshes.iter().collect();
    let img = render::render(&refs, &opts)?;
    img.write_png(&args.output)?;
    tracing::info!(
        "wrote {} ({} x {} pixels, {} panel(s))",
        args.output.display(),
        img.width(),
        img.height(),
        args.meshes.len() * args.modes.len()
    );
    Ok(())
}
