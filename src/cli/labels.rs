//! `medsurf extract LABELS --labels all|N,M,... -o DIR`: one closed surface per label of a label
//! map, with the interfaces between touching labels shared (see [`medsurf::surface::labels`]).
//! Writes `DIR/label_<N>.ply`, or the path `-o` gives with `{label}` replaced; `--smooth` runs
//! the staircase and noise passes jointly ([`medsurf::denoise::joint`]).

use super::extract::{Args, bad_args, ms};
use anyhow::{Context, Result};
use medsurf::denoise::joint::denoise_labels;
use medsurf::denoise::{DenoiseParams, Preset};
use medsurf::mesh::io::{MeshFormat, WriteOptions, write_mesh};
use medsurf::render::labels::{LabelSheetOptions, render_label_sheet};
use medsurf::surface::Space;
use medsurf::surface::labels::{
    LabelSelection, LabelStats, label_counts, label_output_path, label_stats, label_surfaces,
    label_volume,
};
use medsurf::volume::read::read_volume;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The JSON report of a label extraction.
#[derive(Debug, Serialize)]
struct Report {
    input: String,
    /// The `-o` argument (a folder or a `{label}` pattern).
    output: String,
    format: &'static str,
    dims: [usize; 3],
    /// Voxel -> world (RAS mm) affine, row-major 4x4.
    affine: [[f64; 4]; 4],
    space: &'static str,
    voxel_volume_mm3: f64,
    /// The `--labels` argument as given.
    labels_requested: String,
    /// Non-zero labels present in the volume.
    labels_present: usize,
    /// Interfaces (pairs of touching labels, background included) and vertices of the whole
    /// surface set.
    interfaces: usize,
    vertices: usize,
    /// One entry per label written, increasing (after the last stage).
    labels: Vec<LabelEntry>,
    /// With --smooth: the per-label numbers after marching and after each joint pass.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    stages: Vec<StageEntry>,
    warnings: Vec<String>,
    timings_ms: Timings,
}

#[derive(Debug, Serialize)]
struct LabelEntry {
    file: String,
    #[serde(flatten)]
    stats: LabelStats,
}

#[derive(Debug, Serialize)]
struct StageEntry {
    stage: &'static str,
    seconds: f64,
    /// Vertices where three or more labels meet (joint passes: smoothed along their curves, then
    /// held still by the pass).
    #[serde(skip_serializing_if = "Option::is_none")]
    seam_vertices: Option<usize>,
    /// The smoothing of the seam curves before the joint pass.
    #[serde(skip_serializing_if = "Option::is_none")]
    seam_smoothing: Option<medsurf::denoise::joint::SeamSmoothing>,
    labels: Vec<LabelStats>,
}

#[derive(Debug, Serialize, Default)]
struct Timings {
    load: f64,
    marching: f64,
    smooth: f64,
    validate: f64,
    write: f64,
    total: f64,
}

/// Checks the `-o` of label mode before any work: a `{label}` pattern with a mesh extension in
/// an existing folder, or an existing folder.
fn check_output(output: &Path) -> Result<()> {
    if output.to_string_lossy().contains("{label}") {
        let probe = label_output_path(output, 1);
        MeshFormat::from_path(&probe)?;
        super::check_output_path(&probe, "output mesh")?;
    } else if !output.is_dir() {
        return Err(bad_args(format!(
            "with --labels, -o is a folder (surfaces written as label_<N>.ply in it) or a path \
             holding {{label}} (e.g. out/label_{{label}}.ply); {} is neither an existing folder \
             nor a pattern: create the folder first",
            output.display()
        )));
    }
    Ok(())
}

/// The intensity options that label mode does not take: an error naming the first given.
fn reject_intensity_options(args: &Args) -> Result<()> {
    let conflicting = [
        (args.lower.is_some(), "--lower"),
        (args.upper.is_some(), "--upper"),
        (args.label.is_some(), "--label"),
        (args.otsu, "--otsu"),
        (args.largest_component, "--largest-component"),
        (args.fill_holes, "--fill-holes"),
        (
            matches!(args.surface, super::extract::SurfaceArg::Scalar),
            "--surface scalar",
        ),
        (
            args.upsample != medsurf::volume::Upsample::None,
            "--upsample (a label map is not interpolated)",
        ),
    ];
    if let Some((_, name)) = conflicting.iter().find(|(on, _)| *on) {
        return Err(bad_args(format!(
            "--labels takes the labels of a label map as they are; {name} does not apply to it"
        )));
    }
    Ok(())
}

/// Label mode of `medsurf extract` (`--labels` given).
pub fn run(args: Args, selection: &str) -> Result<()> {
    let t_total = Instant::now();
    let sel = LabelSelection::parse(selection).map_err(|e| bad_args(format!("--labels: {e}")))?;
    reject_intensity_options(&args)?;
    check_output(&args.output)?;
    if let Some(r) = &args.report {
        super::check_output_path(r, "report")?;
    }
    if let Some(p) = &args.sheet {
        super::check_output_path(p, "picture sheet")?;
    }
    let (space, lp) = super::extract::space_and_load_params(&args);
    let mut timings = Timings::default();

    let t = Instant::now();
    let loaded = read_volume(&args.volume, &lp)?;
    let labels = label_volume(&loaded.volume)
        .with_context(|| format!("{} is not a label map", args.volume.display()))?;
    timings.load = ms(t);
    let counts = label_counts(&labels);
    let (wanted, missing) = sel.resolve(&counts);
    let mut warnings = loaded.warnings.clone();
    for l in &missing {
        let w = format!(
            "label {l} has no voxel in {}: no surface",
            args.volume.display()
        );
        tracing::warn!("{w}");
        warnings.push(w);
    }
    if wanted.is_empty() {
        anyhow::bail!(
            "{} has none of the labels asked for ({}); its labels are {} (nothing written)",
            args.volume.display(),
            selection,
            present_list(&counts)
        );
    }

    let t = Instant::now();
    let surfaces = label_surfaces(&labels, space)
        .with_context(|| format!("marching the labels of {}", args.volume.display()))?;
    timings.marching = ms(t);

    let mut surfaces = surfaces;
    let stages = if args.smooth {
        smooth_jointly(
            &args,
            &labels,
            &mut surfaces,
            &wanted,
            &counts,
            &mut timings,
        )?
    } else {
        Vec::new()
    };
    let t = Instant::now();
    let stats = match stages.last() {
        Some(s) => s.labels.clone(),
        None => label_stats(&surfaces, &wanted, &counts, labels.voxel_volume()),
    };
    timings.validate += ms(t);

    let t = Instant::now();
    let entries = write_labels(&args.output, &surfaces, stats, space)?;
    if let Some(path) = &args.sheet {
        render_label_sheet(&surfaces, &wanted, &LabelSheetOptions::default())
            .and_then(|img| img.write_png(path))
            .with_context(|| format!("cannot draw the picture sheet {}", path.display()))?;
        tracing::info!(
            "{}: picture sheet of {} label(s)",
            path.display(),
            wanted.len()
        );
    }
    timings.write = ms(t);
    timings.total = ms(t_total);

    if let Some(path) = &args.report {
        let m = labels.voxel_to_world();
        let report = Report {
            input: args.volume.display().to_string(),
            output: args.output.display().to_string(),
            format: loaded.format.as_str(),
            dims: labels.dims(),
            affine: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])),
            space: space.as_str(),
            voxel_volume_mm3: labels.voxel_volume(),
            labels_requested: selection.to_string(),
            labels_present: counts.len(),
            interfaces: surfaces.interfaces.len(),
            vertices: surfaces.positions.len(),
            labels: entries,
            stages,
            warnings,
            timings_ms: timings,
        };
        let json = serde_json::to_vec_pretty(&report)?;
        medsurf::io_util::write_bytes_atomic(path, &json)
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    Ok(())
}

/// `--smooth`: the staircase and noise passes run jointly over the label complex; the per-label
/// statistics after marching and after each pass.
fn smooth_jointly(
    args: &Args,
    labels: &medsurf::surface::labels::LabelVolume,
    surfaces: &mut medsurf::surface::labels::LabelSurfaces,
    wanted: &[u32],
    counts: &std::collections::BTreeMap<u32, usize>,
    timings: &mut Timings,
) -> Result<Vec<StageEntry>> {
    let mut stages = Vec::new();
    let reference = surfaces.positions.clone();
    let t = Instant::now();
    let stats = label_stats(surfaces, wanted, counts, labels.voxel_volume());
    timings.validate += ms(t);
    stages.push(StageEntry {
        stage: "marching",
        seconds: timings.marching / 1e3,
        seam_vertices: None,
        seam_smoothing: None,
        labels: stats,
    });
    for (stage, preset) in [("staircase", Preset::Staircase), ("noise", Preset::Noise)] {
        let mut p = DenoiseParams::from_preset(preset);
        p.neighborhood.max_vars = 20;
        let t = Instant::now();
        let r = denoise_labels(surfaces, &p, Some(&reference))
            .with_context(|| format!("the joint {stage} pass on {}", args.volume.display()))?;
        let seconds = t.elapsed().as_secs_f64();
        timings.smooth += seconds * 1e3;
        let t = Instant::now();
        let stats = label_stats(surfaces, wanted, counts, labels.voxel_volume());
        timings.validate += ms(t);
        tracing::info!(
            "joint {stage} pass: {seconds:.1} s, {} seam vertices",
            r.seam_vertices
        );
        stages.push(StageEntry {
            stage,
            seconds,
            seam_vertices: Some(r.seam_vertices),
            seam_smoothing: Some(r.seams),
            labels: stats,
        });
    }
    Ok(stages)
}

/// Writes one PLY per label (atomically) and returns the report entries.
fn write_labels(
    output: &Path,
    surfaces: &medsurf::surface::labels::LabelSurfaces,
    stats: Vec<LabelStats>,
    space: Space,
) -> Result<Vec<LabelEntry>> {
    let opts = WriteOptions::with_comments([format!("SPACE={}", space.as_str())]);
    let mut entries = Vec::with_capacity(stats.len());
    for st in stats {
        let path: PathBuf = label_output_path(output, st.label);
        write_mesh(&path, &surfaces.label_mesh(st.label), &opts)
            .with_context(|| format!("cannot write {}", path.display()))?;
        tracing::info!(
            "{}: label {}, {} faces, volume {:.1} mm^3 ({} voxels, {:+.2} %), closed {}, manifold {}",
            path.display(),
            st.label,
            st.faces,
            st.mesh_volume_mm3,
            st.voxels,
            100.0 * st.volume_change,
            st.closed,
            st.manifold
        );
        entries.push(LabelEntry {
            file: path.display().to_string(),
            stats: st,
        });
    }
    Ok(entries)
}

/// `1, 2, 3` (at most 20 labels, then `...`), or `none (all voxels are 0)`.
pub fn present_list(counts: &std::collections::BTreeMap<u32, usize>) -> String {
    if counts.is_empty() {
        return "none (all voxels are 0)".into();
    }
    let mut s: Vec<String> = counts.keys().take(20).map(|l| l.to_string()).collect();
    if counts.len() > 20 {
        s.push(format!("... ({} labels)", counts.len()));
    }
    s.join(", ")
}
