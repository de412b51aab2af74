//! The run report: one JSON object that scripts read. Keep its keys stable.

use serde::Serialize;

/// Area-weighted mean, 95th percentile and maximum of per-vertex distances (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DistanceSummary {
    pub mean: f64,
    pub p95: f64,
    pub max: f64,
}

/// Result of one `volume_check` stage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VolumeCheckReport {
    pub stage: String,
    pub passed: bool,
    /// `marching_cubes` or `voxels`.
    pub reference: String,
    pub reference_mm3: f64,
    pub final_mm3: f64,
    /// (V - V_ref) / V_ref, signed.
    pub relative_change: f64,
    pub tolerance: f64,
    /// `error` or `warn`.
    pub on_violation: String,
}

/// What a segmentation stage found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentationSummary {
    /// The inclusive intensity range kept, `[lower, upper]` (upper `null` = no upper bound).
    pub threshold: (f64, Option<f64>),
    pub voxels: usize,
    pub components_removed: usize,
    /// Foreground voxels in the components `largest_component` discarded.
    pub voxels_removed: usize,
    pub holes_filled: usize,
    /// Background voxels `fill_holes` added.
    pub voxels_filled: usize,
    /// The finite intensity range of the volume.
    pub intensity_range: Option<(f32, f32)>,
}

/// Statistics of a denoise pass.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DenoiseSummary {
    /// The resolved parameters of the pass.
    pub params: serde_json::Value,
    /// QP statistics of the whole pass.
    pub qp: serde_json::Value,
    pub mean_edge_length_mm: f64,
    /// Seconds per phase: each external iteration's geometry, neighbourhoods, QPs, patch
    /// filter, bilateral filter, vertex update; the end of the pass (guard and volume); total.
    pub seconds: serde_json::Value,
    /// What the fold guard prevented (absent when it was off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub guard: Option<crate::denoise::guard::GuardReport>,
    /// What the volume correction did (absent when it was off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume: Option<crate::denoise::volume::VolumeReport>,
    /// Closed components smaller than the patch neighbourhoods (speckle islands, pieces of a
    /// sub-voxel wire), smoothed by Taubin's filter at their volume instead of by the adaptive
    /// patches; and the vertices in them.
    pub small_components: usize,
    pub small_component_vertices: usize,
    /// What the `auto` preset measured (noise level in mean edge lengths) and chose.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auto: Option<crate::denoise::adapt::AutoChoice>,
    /// True when the stage's `self_intersections` (0) comes from the fold guard instead of a
    /// count: the input had none and the guard's last check judged every moved face at its
    /// output position (exact predicates), so a count would give 0 too.
    pub crossing_free_by_guard: bool,
}

/// One stage of the run, in order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageReport {
    pub name: String,
    pub kind: String,
    pub seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<SegmentationSummary>,
    /// Marching cubes with `upsample`: the factors, the test and the grid used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upsampled: Option<crate::surface::upsample::UpsampleSummary>,
    /// Marching cubes: the image's noise inside the segmentation (`volume::noise`), on the
    /// file's grid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_noise: Option<crate::volume::ImageNoise>,
    /// Signed enclosed volume of the surface after the stage (mesh stages).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume_mm3: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub area_mm2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faces: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vertices: Option<usize>,
    /// Closed, manifold and consistently oriented.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watertight: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub components: Option<usize>,
    /// Volume change against the previous mesh stage, (V - V_prev) / V_prev.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_volume_change: Option<f64>,
    /// Against the marching-cubes surface.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_to_marching_cubes: Option<f64>,
    /// Against the segmented voxel volume.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_to_voxels: Option<f64>,
    /// Distance of this surface's vertices to the marching-cubes surface (denoise stages).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_to_mc_mm: Option<DistanceSummary>,
    /// Intersecting face pairs (marching-cubes and denoise stages; for a denoise stage see
    /// `denoise.crossing_free_by_guard`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub self_intersections: Option<usize>,
    /// Faces whose normal turned by more than 90 degrees in this pass (denoise stages).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flipped_faces: Option<usize>,
    /// Uniform normal offset applied by `restore_volume` (mm).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub restore_volume_offset_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub denoise: Option<DenoiseSummary>,
    /// Why a denoise stage left the surface as it was (a `staircase` pass on a surface
    /// extracted on an upsampled grid, which has no slice terraces).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume_check: Option<VolumeCheckReport>,
    /// What a decimate stage did, and the distance of its result to its input surface.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decimate: Option<DecimateSummary>,
    /// File this stage wrote (committed only if the run succeeded); in label mode the
    /// `{label}` pattern.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    /// Label mode: the labels asked for that have voxels (threshold stage) and their voxel
    /// counts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_voxels: Option<std::collections::BTreeMap<u32, usize>>,
    /// Label mode, mesh stages: per label after the stage (voxels, voxel volume, mesh volume,
    /// faces, closed / manifold, self-intersections, neighbours), increasing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub labels: Option<Vec<crate::surface::labels::LabelStats>>,
    /// Label mode, denoise stages: vertices where three or more labels meet (the seams: smoothed
    /// along their curves before the pass, then held still by it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seam_vertices: Option<usize>,
    /// Label mode, denoise stages: the smoothing of the seam curves before the pass.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seam_smoothing: Option<crate::denoise::joint::SeamSmoothing>,
    /// Label mode, volume_check stages: the check of each label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_volume_checks: Option<Vec<LabelVolumeCheck>>,
    /// Label mode, write_ply stages: the files, one per label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paths: Option<Vec<String>>,
}

/// One label's volume check (label mode).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelVolumeCheck {
    pub label: u32,
    #[serde(flatten)]
    pub check: VolumeCheckReport,
}

impl StageReport {
    pub fn new(name: &str, kind: &str) -> StageReport {
        StageReport {
            name: name.to_string(),
            kind: kind.to_string(),
            seconds: 0.0,
            segmentation: None,
            upsampled: None,
            image_noise: None,
            skipped: None,
            volume_mm3: None,
            area_mm2: None,
            faces: None,
            vertices: None,
            watertight: None,
            components: None,
            relative_volume_change: None,
            relative_to_marching_cubes: None,
            relative_to_voxels: None,
            distance_to_mc_mm: None,
            self_intersections: None,
            flipped_faces: None,
            restore_volume_offset_mm: None,
            denoise: None,
            volume_check: None,
            decimate: None,
            path: None,
            label_voxels: None,
            labels: None,
            seam_vertices: None,
            seam_smoothing: None,
            label_volume_checks: None,
            paths: None,
        }
    }
}

/// The whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunReport {
    pub medsurf_version: String,
    pub pipeline: String,
    pub pipeline_file: String,
    /// SHA-256 of the resolved stage parameters.
    pub params_sha256: String,
    pub input: String,
    /// Size of the input file in bytes when the run started (`null` when it could not be read).
    pub input_bytes: Option<u64>,
    /// Modification time of the input file when the run started, in nanoseconds since the Unix
    /// epoch (`null` when unknown). With `input_bytes` and `params_sha256`, what `medsurf batch`
    /// compares to skip an up-to-date subject.
    pub input_mtime_ns: Option<u64>,
    /// The written surface (`null` when the run failed: nothing was written; see
    /// `untouched_outputs`).
    pub output: Option<String>,
    /// `ok` or `failed`.
    pub status: String,
    /// 0 ok, 1 run error, 3 volume check failed.
    pub exit_code: u8,
    pub error: Option<String>,
    pub threads: usize,
    /// The voxel -> world (RAS mm) affine used, row-major.
    pub affine: Option<[[f64; 4]; 4]>,
    /// `sform`, `qform` or `pixdim` (NIfTI), or the format and header fields, e.g.
    /// `metaimage: TransformMatrix+Offset+ElementSpacing (LPS)`.
    pub affine_source: Option<String>,
    /// NIfTI: the header's sform (RAS mm, row-major) when `sform_code > 0`, used or not.
    pub sform: Option<[[f64; 4]; 4]>,
    /// NIfTI: the header's qform (RAS mm) when `qform_code > 0`, used or not.
    pub qform: Option<[[f64; 4]; 4]>,
    /// NIfTI with both set: the largest distance (mm) between where they place a voxel; above
    /// 0.001 mm `warnings` says so.
    pub sform_qform_difference_mm: Option<f64>,
    pub dims: Option<[usize; 3]>,
    /// Volume of one voxel (mm^3).
    pub voxel_volume_mm3: Option<f64>,
    pub segmented_voxels: Option<usize>,
    /// Segmented voxels x voxel volume (mm^3).
    pub segmentation_volume_mm3: Option<f64>,
    pub warnings: Vec<String>,
    /// When the run failed: the output paths that hold a file from before this run, left as it
    /// was (a failed run writes, replaces and deletes nothing there). Empty otherwise.
    pub untouched_outputs: Vec<String>,
    pub stages: Vec<StageReport>,
    /// The last volume check of the run.
    pub volume_check: Option<VolumeCheckReport>,
    pub total_seconds: f64,
    /// Peak resident memory of the process (MiB), where the OS reports it.
    pub peak_memory_mib: Option<f64>,
}

/// Size (bytes) and modification time (nanoseconds since the Unix epoch) of a file, `None`
/// when it cannot be read or its time is before the epoch.
pub fn file_stamp(path: &std::path::Path) -> Option<(u64, u64)> {
    let meta = std::fs::metadata(path).ok()?;
    let since = meta
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?;
    Some((meta.len(), u64::try_from(since.as_nanos()).ok()?))
}

/// Peak resident set size of this process in MiB (Linux `VmHWM`).
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// A decimate stage's counts and its distance to the surface it decimated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DecimateSummary {
    #[serde(flatten)]
    pub counts: crate::mesh::decimate::DecimateReport,
    /// Hausdorff and mean distances (mm) between the result and the stage's input surface.
    pub distance_to_input_mm: crate::mesh::decimate::InputDistance,
}
