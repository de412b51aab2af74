//! `medsurf extract VOLUME -o OUT.ply`: load a volume (NIfTI, MetaImage, NRRD or a DICOM series), segment it, run marching cubes and
//! write a closed, outward surface mesh (PLY with `comment SPACE=RAS|LPS`), with an optional
//! JSON report.

use super::ExitError;
use anyhow::{Context, Result};
use medsurf::mesh::io::{WriteOptions, write_mesh};
use medsurf::mesh::{Topology, signed_volume, total_area};
use medsurf::surface::{ExtractError, McParams, Space, SurfaceKind, extract};
use medsurf::volume::nifti::{LoadParams, XformChoice};
use medsurf::volume::read::read_volume;
use medsurf::volume::threshold::ThresholdParams;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SurfaceArg {
    /// Staircase iso-surface of the binary mask (vertices at edge midpoints).
    Mask,
    /// Sub-voxel iso-surface of the intensity at the threshold, restricted to the mask.
    Scalar,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SpaceArg {
    /// NIfTI world coordinates (x Right, y Anterior, z Superior).
    Ras,
    /// DICOM/ITK coordinates (x Left, y Posterior, z Superior).
    Lps,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum XformArg {
    /// sform if set, else qform, else pixdim.
    Auto,
    /// The sform (an error when sform_code is 0).
    Sform,
    /// The qform (an error when qform_code is 0).
    Qform,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input volume (.nii, .nii.gz, .mha, .mhd, .nrrd, .nhdr; detected from the content), or a
    /// folder of DICOM files (or one file in it).
    pub volume: PathBuf,
    /// Output mesh (.ply, .obj, .off, .stl; PLY gets `comment SPACE=...`). With --labels: an
    /// existing folder (label_<N>.ply in it) or a path holding `{label}`.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Label map mode: one closed surface per label, `all` or a list like `2,17,41`; touching
    /// labels share their interface (same vertices and triangles).
    #[arg(long, value_name = "all|N,M,...")]
    pub labels: Option<String>,
    /// With --labels: run the staircase and noise passes of the denoiser jointly over all
    /// labels (interfaces stay shared, the seams where three labels meet are smoothed along
    /// themselves, each label's volume is kept).
    #[arg(long, requires = "labels")]
    pub smooth: bool,
    /// With --labels: also draw a PNG picture sheet of the labels in colour (seen from outside
    /// and cut open through the centre, with a legend; after --smooth when given).
    #[arg(long, requires = "labels", value_name = "PNG")]
    pub sheet: Option<PathBuf>,
    /// Foreground is `value >= LOWER` (scaled intensity units; may be negative, e.g. CT HU).
    #[arg(long, allow_negative_numbers = true)]
    pub lower: Option<f64>,
    /// With --lower: foreground also needs `value <= UPPER`.
    #[arg(long, allow_negative_numbers = true)]
    pub upper: Option<f64>,
    /// Foreground is one integer label of a label map.
    #[arg(long, allow_negative_numbers = true)]
    pub label: Option<f64>,
    /// Otsu's automatic threshold.
    #[arg(long)]
    pub otsu: bool,
    /// Keep only the largest 6-connected component.
    #[arg(long)]
    pub largest_component: bool,
    /// Fill enclosed background cavities (a closed shell's too, a skull's or a cyst wall's:
    /// warns when the filling outweighs half the segmented voxels).
    #[arg(long)]
    pub fill_holes: bool,
    /// Mask (staircase) or scalar (sub-voxel, needs --lower or --otsu) surface.
    #[arg(long, value_enum, default_value = "mask")]
    pub surface: SurfaceArg,
    /// Output coordinates.
    #[arg(long, value_enum, default_value = "ras")]
    pub space: SpaceArg,
    /// Which NIfTI header affine places the voxels (other formats: auto only).
    #[arg(long, value_enum, default_value = "auto")]
    pub xform: XformArg,
    /// Frame of a 4D volume (from 0).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// DICOM: the SeriesInstanceUID to read when the folder holds several series.
    #[arg(long, value_name = "UID")]
    pub series: Option<String>,
    /// Cubic B-spline upsampling of coarse (thick-slice) axes before extraction: none, auto
    /// (clean images only, to a near-isotropic grid: 1x1x3 mm -> 1x1x1 mm) or factors FX,FY,FZ
    /// per voxel axis. Not with --labels.
    #[arg(long, default_value = "none", value_name = "none|auto|FX,FY,FZ")]
    pub upsample: medsurf::volume::Upsample,
    /// Write a JSON report (affine, counts, volume, area, flags, timings).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// The JSON report of one extraction.
#[derive(Debug, Serialize)]
struct Report {
    input: String,
    output: String,
    /// `nifti1`, `nifti2`, `metaimage`, `nrrd` or `dicom`.
    format: &'static str,
    /// For a DICOM series: the series read, its slices and transfer syntax.
    #[serde(skip_serializing_if = "Option::is_none")]
    dicom: Option<medsurf::volume::DicomSeriesInfo>,
    dims: [usize; 3],
    /// Voxel -> world (RAS mm) affine, row-major 4x4.
    affine: [[f64; 4]; 4],
    affine_source: String,
    /// NIfTI: the header's sform and qform (RAS mm) when their codes are set, used or not, and
    /// the largest distance between where they place a voxel.
    sform: Option<[[f64; 4]; 4]>,
    qform: Option<[[f64; 4]; 4]>,
    sform_qform_difference_mm: Option<f64>,
    space: &'static str,
    surface: SurfaceKind,
    /// `(lower, upper)` bounds applied by the segmentation.
    threshold: (f64, Option<f64>),
    /// Iso-level of the scalar surface (None in mask mode).
    level: Option<f32>,
    /// Segmented voxels, of the upsampled grid when `upsampled.applied`.
    voxels: usize,
    voxel_volume_mm3: f64,
    segmented_volume_mm3: f64,
    /// `--upsample`: the factors, the test and the grid used.
    #[serde(skip_serializing_if = "Option::is_none")]
    upsampled: Option<medsurf::surface::upsample::UpsampleSummary>,
    components_removed: usize,
    /// Foreground voxels in the components `--largest-component` discarded.
    voxels_removed: usize,
    holes_filled: usize,
    /// Background voxels `--fill-holes` added.
    voxels_filled: usize,
    mesh_volume_mm3: f64,
    mesh_area_mm2: f64,
    faces: usize,
    vertices: usize,
    components: usize,
    closed: bool,
    manifold: bool,
    oriented: bool,
    watertight: bool,
    genus: Option<i64>,
    warnings: Vec<String>,
    timings_ms: Timings,
}

#[derive(Debug, Serialize, Default)]
struct Timings {
    load: f64,
    segment: f64,
    marching_cubes: f64,
    validate: f64,
    write: f64,
    total: f64,
}

pub(super) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

pub(super) fn bad_args(message: String) -> anyhow::Error {
    ExitError { code: 2, message }.into()
}

pub fn run(args: Args) -> Result<()> {
    if let Some(sel) = args.labels.clone() {
        return super::labels::run(args, &sel);
    }
    let t_total = Instant::now();
    let (tp, surface, space, lp) = parameters(&args)?;
    let mut timings = Timings::default();

    let t = Instant::now();
    let loaded = read_volume(&args.volume, &lp)?;
    timings.load = ms(t);
    // (the reader has logged its warnings)
    let vol = &loaded.volume;

    let mcp = McParams {
        surface,
        space,
        upsample: args.upsample,
    };
    let ex = match extract(vol, &tp, &mcp) {
        Ok(ex) => ex,
        Err(ExtractError::EmptySegmentation { bounds, range }) => anyhow::bail!(
            "no voxel of {} passes the threshold {bounds}: {range}; choose another threshold \
             (nothing written)",
            args.volume.display()
        ),
        Err(e @ ExtractError::Threshold(_)) => {
            return Err(e).with_context(|| format!("cannot segment {}", args.volume.display()));
        }
        Err(e) => {
            return Err(e).with_context(|| format!("marching cubes on {}", args.volume.display()));
        }
    };
    timings.segment = ex.segment_seconds * 1e3;
    timings.marching_cubes = ex.surface_seconds * 1e3;
    let (seg, level, mesh, upsampled) = (ex.segmentation, ex.level, ex.mesh, ex.upsampled);

    let t = Instant::now();
    let val = Topology::build(&mesh).validate(&mesh);
    let (mesh_volume, mesh_area) = (signed_volume(&mesh), total_area(&mesh));
    timings.validate = ms(t);

    let t = Instant::now();
    let opts = WriteOptions::with_comments([format!("SPACE={}", space.as_str())]);
    write_mesh(&args.output, &mesh, &opts)
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    timings.write = ms(t);
    timings.total = ms(t_total);

    let m = vol.voxel_to_world();
    let affine = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
    // `--largest-component` on a structure in pieces, `--fill-holes` on a shell.
    let seg_warnings = seg.warnings(
        "leaving out `--largest-component`",
        "leaving out `--fill-holes`",
    );
    for w in &seg_warnings {
        tracing::warn!("{w}");
    }
    let report = Report {
        input: args.volume.display().to_string(),
        output: args.output.display().to_string(),
        format: loaded.format.as_str(),
        dicom: loaded.dicom.clone(),
        dims: vol.dims(),
        affine,
        affine_source: loaded.affine_fields.clone(),
        sform: loaded.header.sform,
        qform: loaded.header.qform,
        sform_qform_difference_mm: loaded.header.sform_qform_difference_mm,
        space: space.as_str(),
        surface,
        threshold: seg.threshold_used,
        level,
        voxels: seg.voxels,
        voxel_volume_mm3: seg.mask.voxel_volume(),
        segmented_volume_mm3: seg.voxels as f64 * seg.mask.voxel_volume(),
        upsampled,
        components_removed: seg.components_removed,
        voxels_removed: seg.voxels_removed,
        holes_filled: seg.holes_filled,
        voxels_filled: seg.voxels_filled,
        mesh_volume_mm3: mesh_volume,
        mesh_area_mm2: mesh_area,
        faces: mesh.n_faces(),
        vertices: mesh.n_vertices(),
        components: val.components,
        closed: val.is_closed(),
        manifold: val.is_manifold(),
        oriented: val.is_oriented(),
        watertight: val.is_watertight(),
        genus: val.genus(),
        warnings: loaded
            .warnings
            .iter()
            .cloned()
            .chain(seg_warnings)
            .collect(),
        timings_ms: timings,
    };
    tracing::info!(
        "{}: {} faces, {} vertices, volume {:.1} mm^3, watertight {}",
        args.output.display(),
        report.faces,
        report.vertices,
        report.mesh_volume_mm3,
        report.watertight
    );
    if let Some(path) = &args.report {
        let json = serde_json::to_vec_pretty(&report)?;
        medsurf::io_util::write_bytes_atomic(path, &json)
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    Ok(())
}

/// The threshold, surface kind, output space and load parameters of the arguments, checked
/// (with the output paths) before anything is read.
fn parameters(args: &Args) -> Result<(ThresholdParams, SurfaceKind, Space, LoadParams)> {
    let tp = ThresholdParams {
        lower: args.lower,
        upper: args.upper,
        label: args.label,
        otsu: args.otsu,
        largest_component: args.largest_component,
        fill_holes: args.fill_holes,
    };
    tp.validate().map_err(|e| bad_args(e.to_string()))?;
    let surface = match args.surface {
        SurfaceArg::Mask => SurfaceKind::Mask,
        SurfaceArg::Scalar => SurfaceKind::Scalar,
    };
    if surface == SurfaceKind::Scalar && tp.label.is_some() {
        return Err(bad_args(
            "--surface scalar needs an intensity threshold (--lower or --otsu); \
             a label map has no intensity to interpolate, use --surface mask"
                .into(),
        ));
    }
    medsurf::mesh::io::MeshFormat::from_path(&args.output)?;
    super::check_output_path(&args.output, "output mesh")?;
    if let Some(r) = &args.report {
        super::check_output_path(r, "report")?;
    }
    let (space, lp) = space_and_load_params(args);
    Ok((tp, surface, space, lp))
}

/// The output space and the reader options of `args` (shared with the label mode).
pub(super) fn space_and_load_params(args: &Args) -> (Space, LoadParams) {
    let space = match args.space {
        SpaceArg::Ras => Space::Ras,
        SpaceArg::Lps => Space::Lps,
    };
    let lp = LoadParams {
        xform: match args.xform {
            XformArg::Auto => XformChoice::Auto,
            XformArg::Sform => XformChoice::Sform,
            XformArg::Qform => XformChoice::Qform,
        },
        frame: args.frame,
        series: args.series.clone(),
    };
    (space, lp)
}
