//! Executing a [`Pipeline`]: the stages in order, the checks between them, the report.
//!
//! Outputs are staged: `write_ply` and `render` write complete files to hidden temporary paths
//! in the destination folder, and only when every stage has succeeded are they renamed into
//! place (all of them or, if a rename fails, none). A failed run (including a failed volume
//! check) writes nothing at the output paths; files already there from an earlier run are left
//! as they were, never deleted, and the report, written in any case, says why the run failed
//! and lists those files under `untouched_outputs`.

use super::report::{
    DenoiseSummary, DistanceSummary, RunReport, SegmentationSummary, StageReport,
    VolumeCheckReport, file_stamp, peak_memory_mib,
};
use super::spec::Named;
use super::stages::{
    DenoiseStageParams, OnViolation, RenderStageParams, VolumeCheckParams, VolumeReference,
    WritePlyParams,
};
use super::{Pipeline, StageSpec, checks};
use crate::denoise::{self, DenoiseParams};
use crate::mesh::{self, TriMesh};
use crate::metrics::DistanceStats;
use crate::surface;
use crate::surface::labels::{
    LabelStats, LabelSurfaces, LabelVolume, label_counts, label_output_path, label_stats,
    label_surfaces, label_volume,
};
use crate::volume::nifti::LoadedVolume;
use crate::volume::read::read_volume;
use crate::volume::threshold::{Segmentation, intensity_range, segment};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("stage `{stage}` (load): {source}")]
    Load {
        stage: String,
        source: crate::volume::read::VolumeReadError,
    },
    #[error("stage `{stage}` (threshold): {source}")]
    Threshold {
        stage: String,
        source: crate::volume::threshold::ThresholdError,
    },
    /// The segmentation is empty: the threshold is outside the intensity range.
    #[error(
        "stage `{stage}` (threshold): the segmentation is empty: no voxel lies in {range}; \
         the volume's intensities span {lo} to {hi}; choose a threshold inside that range"
    )]
    EmptySegmentation {
        stage: String,
        range: String,
        lo: f64,
        hi: f64,
    },
    #[error("stage `{stage}` (marching_cubes): {source}")]
    Surface {
        stage: String,
        source: crate::surface::SurfaceError,
    },
    #[error("stage `{stage}` (marching_cubes): {source}")]
    Upsample {
        stage: String,
        source: crate::surface::upsample::UpsampleError,
    },
    #[error("stage `{stage}` (marching_cubes): the surface is empty")]
    EmptySurface { stage: String },
    #[error("stage `{stage}` (denoise): {source}")]
    Denoise {
        stage: String,
        source: crate::denoise::DenoiseError,
    },
    #[error("stage `{stage}` (decimate): {source}")]
    Decimate {
        stage: String,
        source: crate::mesh::decimate::DecimateError,
    },
    #[error("stage `{stage}` (denoise): restore_volume could not restore {target_mm3:.3} mm^3")]
    RestoreVolume { stage: String, target_mm3: f64 },
    #[error("stage `{stage}` ({kind}): {message}")]
    Measure {
        stage: String,
        kind: String,
        message: String,
    },
    /// The surface's volume drifted beyond the tolerance (exit code 3).
    #[error(
        "stage `{stage}` (volume_check): the volume changed by {change:+.3} % against {reference} \
         ({final_mm3:.1} vs {reference_mm3:.1} mm^3), more than the tolerance of {tolerance:.3} %"
    )]
    VolumeCheck {
        stage: String,
        reference: String,
        reference_mm3: f64,
        final_mm3: f64,
        change: f64,
        tolerance: f64,
    },
    /// Label mode: the input is not a label map.
    #[error("stage `{stage}` (threshold): {input} is not a label map: {source}")]
    NotALabelMap {
        stage: String,
        input: PathBuf,
        source: crate::surface::labels::LabelError,
    },
    /// Label mode: none of the labels asked for has a voxel.
    #[error(
        "stage `{stage}` (threshold): {input} has none of the labels asked for ({asked}); its \
         labels are {present}"
    )]
    NoLabels {
        stage: String,
        input: PathBuf,
        asked: String,
        present: String,
    },
    /// Label mode: multi-label marching failed.
    #[error("stage `{stage}` (marching_cubes): {source}")]
    LabelSurface {
        stage: String,
        source: crate::surface::labels::LabelError,
    },
    #[error("stage `{stage}` ({kind}): cannot write {path}: {message}")]
    Write {
        stage: String,
        kind: String,
        path: PathBuf,
        message: String,
    },
}

impl RunError {
    /// Process exit code: 3 for a failed volume check, else 1.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::VolumeCheck { .. } => 3,
            _ => 1,
        }
    }
}

/// A file written to a temporary path, renamed into place when the run succeeds.
struct Staged {
    tmp: PathBuf,
    dest: PathBuf,
}

fn staging_path(dest: &Path) -> PathBuf {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = dest
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    dest.with_file_name(format!(".{name}.staged-{}.{ext}", std::process::id()))
}

/// Renames the staged files into place, all or none: a file already at a destination is kept
/// (hard-linked, or copied, beside it) until every rename has succeeded, and put back if one
/// fails.
fn commit(staged: &[Staged]) -> Result<(), RunError> {
    let backup_of = |dest: &Path| {
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        dest.with_file_name(format!(".{name}.previous-{}", std::process::id()))
    };
    let fail = |s: &Staged, e: std::io::Error| RunError::Write {
        stage: "commit".into(),
        kind: "write_ply".into(),
        path: s.dest.clone(),
        message: e.to_string(),
    };
    // (destination, its backup if it existed)
    let mut done: Vec<(&Path, Option<PathBuf>)> = Vec::new();
    let mut outcome = Ok(());
    for s in staged {
        let backup = if s.dest.is_file() {
            let b = backup_of(&s.dest);
            let _ = std::fs::remove_file(&b);
            let kept =
                std::fs::hard_link(&s.dest, &b).or_else(|_| std::fs::copy(&s.dest, &b).map(|_| ()));
            if let Err(e) = kept {
                outcome = Err(fail(s, e));
                break;
            }
            Some(b)
        } else {
            None
        };
        if let Err(e) = std::fs::rename(&s.tmp, &s.dest) {
            if let Some(b) = backup {
                let _ = std::fs::remove_file(b);
            }
            outcome = Err(fail(s, e));
            break;
        }
        done.push((&s.dest, backup));
    }
    for (dest, backup) in done {
        match (&outcome, backup) {
            (Ok(()), Some(b)) => {
                let _ = std::fs::remove_file(b);
            }
            (Ok(()), None) => {}
            (Err(_), Some(b)) => {
                let _ = std::fs::rename(b, dest);
            }
            (Err(_), None) => {
                let _ = std::fs::remove_file(dest);
            }
        }
    }
    outcome
}

fn create_parent(path: &Path) -> std::io::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir),
        _ => Ok(()),
    }
}

/// Everything the stages pass on.
#[derive(Default)]
struct State {
    volume: Option<LoadedVolume>,
    segmentation: Option<Segmentation>,
    /// Whether marching cubes extracted the surface on an upsampled grid.
    upsampled: bool,
    /// Whether marching cubes placed the vertices by the intensities (`surface: scalar`) of an
    /// image that reads as clean (`volume::noise`), on a near-isotropic grid (the file's or an
    /// upsampled one): its surface is the image's own interpolant.
    clean_scalar: bool,
    /// The threshold stage's parameters (marching cubes segments an upsampled grid again).
    threshold: Option<crate::volume::threshold::ThresholdParams>,
    mesh: Option<TriMesh>,
    /// The marching-cubes surface, reference for distances and volume checks.
    mc: Option<TriMesh>,
    mc_volume: Option<f64>,
    /// The noise estimate of `mc` (`denoise::adapt::estimate_noise`), measured for the first
    /// `auto` pass that asks.
    mc_noise: Option<f64>,
    /// Whether the image read clean (`volume::noise`; `None`: no reading, a mask surface or a
    /// region without interior).
    image_clean: Option<bool>,
    voxel_volume: Option<f64>,
    /// The exact count of self-intersecting face pairs of `mesh`, made by the stage that last
    /// changed it (the next denoise pass's fold guard need not count them again).
    crossings: Option<usize>,
    /// The topology and integrity of `mesh`'s faces (a denoise pass moves vertices only, so
    /// they hold until a stage makes new faces and clears them).
    topology: Option<(mesh::Topology, checks::Integrity)>,
    /// Surfaces after each mesh-producing stage, for `render`.
    snapshots: Vec<(String, TriMesh)>,
    /// Whether to keep them (only a `render` stage reads them).
    keep_snapshots: bool,
    staged: Vec<Staged>,
    /// Label mode (a threshold with `labels`).
    labels: Option<LabelState>,
}

/// What label mode passes on.
struct LabelState {
    /// The label map, until marching cubes.
    volume: Option<LabelVolume>,
    /// Voxels of every non-zero label present.
    counts: BTreeMap<u32, usize>,
    /// The labels asked for that have voxels, increasing.
    wanted: Vec<u32>,
    voxel_mm3: f64,
    /// The surface set (after marching cubes).
    surfaces: Option<LabelSurfaces>,
    /// The marching positions (the fold guard's reference) and each label's marching volume.
    mc_positions: Vec<nalgebra::Point3<f64>>,
    mc_volumes: BTreeMap<u32, f64>,
}

fn rel(a: f64, b: f64) -> Option<f64> {
    (b != 0.0 && b.is_finite()).then(|| (a - b) / b)
}

impl Pipeline {
    /// Runs the pipeline in the ambient rayon pool. Returns the report (also on failure) and
    /// the outcome; the report is not written here (see [`Pipeline::run_and_report`]).
    pub fn run(&self) -> (RunReport, Result<(), RunError>) {
        let t0 = Instant::now();
        let stamp = file_stamp(&self.input);
        let mut report = RunReport {
            medsurf_version: env!("CARGO_PKG_VERSION").to_string(),
            pipeline: self.spec.name.clone(),
            pipeline_file: self.file.display().to_string(),
            params_sha256: self.params_hash(),
            input: self.input.display().to_string(),
            input_bytes: stamp.map(|s| s.0),
            input_mtime_ns: stamp.map(|s| s.1),
            output: None,
            status: "running".into(),
            exit_code: 0,
            error: None,
            threads: rayon::current_num_threads(),
            affine: None,
            affine_source: None,
            sform: None,
            qform: None,
            sform_qform_difference_mm: None,
            dims: None,
            voxel_volume_mm3: None,
            segmented_voxels: None,
            segmentation_volume_mm3: None,
            warnings: Vec::new(),
            untouched_outputs: Vec::new(),
            stages: Vec::new(),
            volume_check: None,
            total_seconds: 0.0,
            peak_memory_mib: None,
        };
        let mut state = State {
            keep_snapshots: self
                .spec
                .stages
                .iter()
                .any(|s| matches!(s, StageSpec::Render(_))),
            ..State::default()
        };
        let mut result = Ok(());
        for stage in &self.spec.stages {
            let t = Instant::now();
            let mut sr = StageReport::new(stage.name(), stage.kind());
            tracing::info!("stage `{}` ({})", stage.name(), stage.kind());
            let r = self.run_stage(stage, &mut state, &mut sr, &mut report);
            sr.seconds = t.elapsed().as_secs_f64();
            report.stages.push(sr);
            if let Err(e) = r {
                result = Err(e);
                break;
            }
        }
        if result.is_ok()
            && let Err(e) = commit(&state.staged)
        {
            result = Err(e);
        }
        if result.is_err() {
            // Nothing of a failed run stays, and what was at the output paths before the run
            // (an earlier run's files) is left exactly as it was: never deleted, never replaced.
            for s in &state.staged {
                let _ = std::fs::remove_file(&s.tmp);
            }
            let wanted = state.labels.as_ref().map(|l| l.wanted.clone());
            for dest in self.destinations_for(wanted.as_deref()) {
                if dest.exists() {
                    let w = format!(
                        "the run failed, so it wrote nothing: {} is from before this run and was left as it was",
                        dest.display()
                    );
                    tracing::warn!("{w}");
                    report.warnings.push(w);
                    report.untouched_outputs.push(dest.display().to_string());
                }
            }
        } else if state.labels.is_some() {
            // Label mode: the pattern (when a write_ply wrote to it), each file of which is in
            // the write_ply stage's `paths`.
            if self
                .spec
                .stages
                .iter()
                .any(|s| matches!(s, StageSpec::WritePly(w) if w.params.path.is_none()))
            {
                report.output = Some(self.output.display().to_string());
            }
        } else if state.staged.iter().any(|s| s.dest == self.output) {
            report.output = Some(self.output.display().to_string());
        }
        match &result {
            Ok(()) => report.status = "ok".into(),
            Err(e) => {
                report.status = "failed".into();
                report.exit_code = e.exit_code();
                report.error = Some(e.to_string());
            }
        }
        report.total_seconds = t0.elapsed().as_secs_f64();
        report.peak_memory_mib = peak_memory_mib();
        (report, result)
    }

    /// The files the pipeline writes when it succeeds: each `write_ply`'s and `render`'s.
    pub fn destinations(&self) -> Vec<PathBuf> {
        let base = self.file.parent().unwrap_or(Path::new(""));
        let mut out: Vec<PathBuf> = Vec::new();
        for stage in &self.spec.stages {
            let dest = match stage {
                StageSpec::WritePly(s) => match &s.params.path {
                    Some(p) => super::resolve(base, p),
                    None => self.output.clone(),
                },
                StageSpec::Render(s) => super::resolve(base, &s.params.output),
                _ => continue,
            };
            if !out.contains(&dest) {
                out.push(dest);
            }
        }
        out
    }

    /// [`Self::destinations`] with each `{label}` pattern expanded for `labels` (label mode;
    /// without the labels, a pattern stands for no file yet).
    fn destinations_for(&self, labels: Option<&[u32]>) -> Vec<PathBuf> {
        let mut out = Vec::new();
        for d in self.destinations() {
            if d.to_string_lossy().contains("{label}") {
                out.extend(
                    labels
                        .unwrap_or_default()
                        .iter()
                        .map(|&l| label_output_path(&d, l)),
                );
            } else {
                out.push(d);
            }
        }
        out
    }

    /// Runs the pipeline and writes the report (JSON, atomically) to `self.report`.
    pub fn run_and_report(&self) -> (RunReport, Result<(), RunError>) {
        let (report, result) = self.run();
        let json = serde_json::to_string_pretty(&report).unwrap_or_default();
        let written = create_parent(&self.report)
            .and_then(|_| crate::io_util::write_bytes_atomic(&self.report, json.as_bytes()));
        if let Err(e) = written {
            tracing::error!("cannot write the report {}: {e}", self.report.display());
        }
        (report, result)
    }

    /// Runs one stage: the match only dispatches to the function of its kind.
    fn run_stage(
        &self,
        stage: &StageSpec,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let name = stage.name().to_string();
        match stage {
            StageSpec::Load(s) => self.run_load(s, name, st, report),
            StageSpec::Threshold(s) if s.params.labels.is_some() => {
                self.run_label_threshold(s, name, st, sr, report)
            }
            StageSpec::Threshold(s) => self.run_threshold(s, name, st, sr, report),
            StageSpec::MarchingCubes(_) if st.labels.is_some() => {
                self.run_label_marching_cubes(name, st, sr)
            }
            StageSpec::MarchingCubes(s) => self.run_marching_cubes(s, name, st, sr),
            StageSpec::Denoise(s) if st.labels.is_some() => {
                self.run_label_denoise(s, name, st, sr, report)
            }
            StageSpec::Denoise(s) => self.run_denoise(s, name, st, sr, report),
            StageSpec::VolumeCheck(s) if st.labels.is_some() => {
                self.run_label_volume_check(s, name, st, sr, report)
            }
            StageSpec::WritePly(s) if st.labels.is_some() => {
                self.run_label_write_ply(s, name, st, sr)
            }
            StageSpec::Decimate(s) => self.run_decimate(s, name, st, sr),
            StageSpec::VolumeCheck(s) => self.run_volume_check(s, name, st, sr, report),
            StageSpec::WritePly(s) => self.run_write_ply(s, name, st, sr),
            StageSpec::Render(s) => self.run_render(s, name, st, sr),
        }
    }

    /// Reads the input volume and records its grid and affine in the report.
    fn run_load(
        &self,
        s: &Named<crate::volume::nifti::LoadParams>,
        name: String,
        st: &mut State,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let loaded = read_volume(&self.input, &s.params).map_err(|source| RunError::Load {
            stage: name.clone(),
            source,
        })?;
        let m = loaded.volume.voxel_to_world();
        let mut a = [[0.0; 4]; 4];
        for (r, row) in a.iter_mut().enumerate() {
            for (c, x) in row.iter_mut().enumerate() {
                *x = m[(r, c)];
            }
        }
        // (the reader has logged its warnings)
        report.affine = Some(a);
        report.sform = loaded.header.sform;
        report.qform = loaded.header.qform;
        report.sform_qform_difference_mm = loaded.header.sform_qform_difference_mm;
        report.affine_source = Some(loaded.affine_fields.clone());
        report.dims = Some(loaded.volume.dims());
        report.voxel_volume_mm3 = Some(loaded.volume.voxel_volume());
        report.warnings.extend(loaded.warnings.iter().cloned());
        st.volume = Some(loaded);
        Ok(())
    }

    /// Segments the volume; an empty segmentation is an error naming the intensity range.
    fn run_threshold(
        &self,
        s: &Named<super::stages::ThresholdStageParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let vol = &st.volume.as_ref().expect("checked order").volume;
        let seg = segment(vol, &s.params.threshold).map_err(|source| RunError::Threshold {
            stage: name.clone(),
            source,
        })?;
        let range = intensity_range(vol);
        let (lo, up) = seg.threshold_used;
        if seg.voxels == 0 {
            let (a, b) = range.unwrap_or((f32::NAN, f32::NAN));
            let range = match up {
                Some(u) => format!("[{lo}, {u}]"),
                None => format!("[{lo}, inf)"),
            };
            return Err(RunError::EmptySegmentation {
                stage: name,
                range,
                lo: a as f64,
                hi: b as f64,
            });
        }
        let vv = vol.voxel_volume();
        report.segmented_voxels = Some(seg.voxels);
        report.segmentation_volume_mm3 = Some(seg.voxels as f64 * vv);
        st.voxel_volume = Some(seg.voxels as f64 * vv);
        sr.segmentation = Some(SegmentationSummary {
            threshold: (lo, up),
            voxels: seg.voxels,
            components_removed: seg.components_removed,
            voxels_removed: seg.voxels_removed,
            holes_filled: seg.holes_filled,
            voxels_filled: seg.voxels_filled,
            intensity_range: range,
        });
        for w in seg.warnings("`largest_component: false`", "`fill_holes: false`") {
            let w = format!("stage `{name}`: {w}");
            tracing::warn!("{w}");
            report.warnings.push(w);
        }
        st.segmentation = Some(seg);
        st.threshold = Some(s.params.threshold);
        Ok(())
    }

    /// Extracts the surface, the reference of the later stages, and frees the volume.
    fn run_marching_cubes(
        &self,
        s: &Named<surface::McParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        let vol = &st.volume.as_ref().expect("checked order").volume;
        let seg = st.segmentation.as_ref().expect("checked order");
        let level = seg.threshold_used.0 as f32;
        let m = surface::marching_cubes(vol, &seg.mask, level, &s.params).map_err(|source| {
            RunError::Surface {
                stage: name.clone(),
                source,
            }
        })?;
        // Measured on the file's grid, before any upsampling: reported for a surface placed by
        // the intensities, and read by `upsample: auto` for either kind.
        let scalar = s.params.surface == surface::SurfaceKind::Scalar;
        let noise = (scalar || s.params.upsample == crate::volume::Upsample::Auto)
            .then(|| crate::volume::image_noise(vol, &seg.mask))
            .flatten();
        let reported = noise.filter(|_| scalar);
        if let Some(n) = &reported {
            tracing::info!(
                "stage `{name}`: image noise {:.4} of the contrast {:.3} ({})",
                n.relative,
                n.contrast,
                if n.is_clean() { "clean" } else { "noisy" }
            );
        }
        // On a grid of thick slices the image's interpolant still runs straight between them
        // (the upsampling below refines it); only a near-isotropic one, which `upsample: auto`
        // leaves as it is, is its own best surface.
        let isotropic = crate::volume::Upsample::Auto.factors(vol.voxel_to_world()) == [1, 1, 1];
        st.image_clean = reported.as_ref().map(|n| n.is_clean());
        sr.image_noise = reported;
        let threshold = st.threshold.as_ref().expect("checked order");
        let (up, summary) = surface::upsample::upsampled_surface(
            vol,
            seg,
            threshold,
            &m,
            &s.params,
            noise.as_ref(),
        )
        .map_err(|source| RunError::Upsample {
            stage: name.clone(),
            source,
        })?;
        st.mc_noise = summary.as_ref().and_then(|u| u.source_noise_sigma);
        if let Some(u) = &summary {
            tracing::info!(
                "stage `{name}`: upsample {:?} {} (source noise {:?})",
                u.factors,
                if u.applied {
                    "applied"
                } else {
                    "not applied: the image reads as speckled"
                },
                u.source_noise_sigma
            );
        }
        sr.upsampled = summary;
        st.upsampled = up.is_some();
        st.clean_scalar = st.image_clean == Some(true) && (isotropic || st.upsampled);
        let m = match up {
            Some(u) => {
                let vv = u.segmentation.mask.voxel_volume();
                st.voxel_volume = Some(u.segmentation.voxels as f64 * vv);
                u.mesh
            }
            None => m,
        };
        if m.is_empty() {
            return Err(RunError::EmptySurface { stage: name });
        }
        let v = mesh::signed_volume(&m);
        st.mc_volume = Some(v);
        st.mc = Some(m.clone());
        if st.keep_snapshots {
            st.snapshots.push((name.clone(), m.clone()));
        }
        st.mesh = Some(m);
        st.topology = None;
        self.describe_mesh(st, sr, None);
        // The baseline for the denoise stages' counts.
        sr.self_intersections = st
            .mesh
            .as_ref()
            .map(|m| mesh::intersect::self_intersections(m).pairs);
        st.crossings = sr.self_intersections;
        // The raw surface is the reference, so these are its own deviations.
        sr.relative_to_voxels = st.voxel_volume.and_then(|vv| rel(v, vv));
        // Free what later stages do not need.
        st.volume = None;
        st.segmentation = None;
        Ok(())
    }

    /// One denoising pass with its fold guard, volume restoration and distance to the marching-cubes surface.
    fn run_denoise(
        &self,
        s: &Named<DenoiseStageParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let why = match s.params.preset() {
            // The cubic interpolant has no slice terraces, and smoothing them away costs shape:
            // on 27 thick-slice MRI cases the pass raised MSAE and distance to the truth
            // (docs/results.md, "Cubic upsampling of thick slices").
            denoise::Preset::Staircase if st.upsampled => Some(
                "the surface was extracted on an upsampled grid, which has no slice terraces: \
                 the staircase pass is skipped",
            ),
            // A clean image's scalar surface is its own smooth interpolant, which either pass
            // only moves away from the anatomy (docs/results.md, "Clean images").
            denoise::Preset::Staircase if st.clean_scalar => Some(
                "the surface was placed by the intensities of a clean image on a near-isotropic \
                 grid, its own smooth interpolant: the staircase pass is skipped",
            ),
            denoise::Preset::Auto if st.clean_scalar => Some(
                "the image reads as clean (the marching-cubes stage's `image_noise`) and the \
                 surface was placed by its intensities on a near-isotropic grid: there is no \
                 noise for `auto` to remove, and the pass is skipped (`preset: noise` would run)",
            ),
            _ => None,
        };
        if let Some(why) = why {
            tracing::info!("stage `{name}`: {why}");
            sr.skipped = Some(why.into());
            sr.self_intersections = st.crossings;
            if st.keep_snapshots {
                let m = st.mesh.clone().expect("checked order");
                st.snapshots.push((name, m));
            }
            let v = st.mesh.as_ref().map(mesh::signed_volume);
            self.describe_mesh(st, sr, v);
            return Ok(());
        }
        if s.params.preset() == denoise::Preset::Auto && st.mc_noise.is_none() {
            st.mc_noise = st.mc.as_ref().map(denoise::adapt::estimate_noise);
        }
        let m = st.mesh.as_mut().expect("checked order");
        let source = denoise::adapt::Source {
            surface_noise: st.mc_noise,
            image_clean: st.image_clean,
            from_image: true,
        };
        let (params, auto): (DenoiseParams, _) = s.params.resolve_for(m, source);
        let v_in = mesh::signed_volume(m);
        // No face may turn by more than 90 degrees against the pass input (a marching-cubes
        // riser laid flat over two passes is a smoothed staircase, not a fold).
        let input = m.positions().to_vec();
        let pass_input = denoise::PassInput {
            reference: Some(&input),
            extra_fixed: None,
            crossing_free: st.crossings == Some(0),
            topology: st.topology.as_ref().map(|t| &t.0),
        };
        let mut rep =
            denoise::denoise_with(m, &params, &pass_input).map_err(|source| RunError::Denoise {
                stage: name.clone(),
                source,
            })?;
        rep.auto = auto;
        if s.params.restore_volume {
            let t = checks::restore_volume(m, v_in).ok_or(RunError::RestoreVolume {
                stage: name.clone(),
                target_mm3: v_in,
            })?;
            sr.restore_volume_offset_mm = Some(t);
        }
        sr.flipped_faces = Some(checks::flipped_faces(&input, m));
        drop(input);
        sr.denoise = Some(denoise_summary(&rep));
        guard_warning(&name, &rep, &params, report);
        let mc = st.mc.as_ref().expect("checked order");
        // Built for each pass and dropped after it (about 140 bytes per face: 148 MB at a
        // million faces, which the next pass's peak need not carry; the build takes 0.11 s
        // on the main job's 261,792 faces).
        let bvh = crate::metrics::NearestTriangle::new(mc).map_err(|e| RunError::Measure {
            stage: name.clone(),
            kind: "denoise".into(),
            message: e.to_string(),
        })?;
        let d = DistanceStats::of_mesh_to(m, &bvh, Some(mc.positions()));
        drop(bvh);
        sr.distance_to_mc_mm = Some(DistanceSummary {
            mean: d.mean,
            p95: d.p95,
            max: d.max,
        });
        // The guard's proof when it has one (a volume offset after the pass moves vertices it
        // did not judge), else the count.
        let proven = rep.output_crossing_free && !s.params.restore_volume;
        sr.self_intersections = Some(if proven {
            0
        } else {
            mesh::intersect::self_intersections(m).pairs
        });
        if let Some(d) = sr.denoise.as_mut() {
            d.crossing_free_by_guard = proven;
        }
        st.crossings = sr.self_intersections;
        let prev = Some(v_in);
        if st.keep_snapshots {
            st.snapshots.push((name.clone(), m.clone()));
        }
        self.describe_mesh(st, sr, prev);
        Ok(())
    }

    /// Decimates the surface; records the counts and the distance to the stage's input.
    fn run_decimate(
        &self,
        s: &Named<crate::mesh::decimate::DecimateParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        use crate::mesh::decimate::{decimate, distance_to_input};
        let m = st.mesh.as_mut().expect("checked order");
        let v_in = mesh::signed_volume(m);
        let (out, counts) = decimate(m, &s.params).map_err(|source| RunError::Decimate {
            stage: name.clone(),
            source,
        })?;
        let d = distance_to_input(&out, m).map_err(|e| RunError::Measure {
            stage: name.clone(),
            kind: "decimate".into(),
            message: e.to_string(),
        })?;
        sr.decimate = Some(super::report::DecimateSummary {
            counts,
            distance_to_input_mm: d,
        });
        sr.self_intersections = Some(mesh::intersect::self_intersections(&out).pairs);
        st.crossings = sr.self_intersections;
        *m = out;
        st.topology = None;
        if st.keep_snapshots {
            st.snapshots.push((name, m.clone()));
        }
        self.describe_mesh(st, sr, Some(v_in));
        Ok(())
    }

    /// Compares the surface volume with the reference: an error or a warning when off by more than the tolerance.
    fn run_volume_check(
        &self,
        s: &Named<VolumeCheckParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let m = st.mesh.as_ref().expect("checked order");
        let v = mesh::signed_volume(m);
        let (reference, v_ref) = match s.params.reference {
            VolumeReference::MarchingCubes => ("marching_cubes", st.mc_volume),
            VolumeReference::Voxels => ("voxels", st.voxel_volume),
        };
        let v_ref = v_ref.unwrap_or(f64::NAN);
        let change = rel(v, v_ref).unwrap_or(f64::INFINITY);
        let passed = change.abs() <= s.params.tolerance;
        let vc = VolumeCheckReport {
            stage: name.clone(),
            passed,
            reference: reference.into(),
            reference_mm3: v_ref,
            final_mm3: v,
            relative_change: change,
            tolerance: s.params.tolerance,
            on_violation: match s.params.on_violation {
                OnViolation::Error => "error".into(),
                OnViolation::Warn => "warn".into(),
            },
        };
        sr.volume_check = Some(vc.clone());
        report.volume_check = Some(vc);
        if !passed {
            let e = RunError::VolumeCheck {
                stage: name,
                reference: reference.into(),
                reference_mm3: v_ref,
                final_mm3: v,
                change: 100.0 * change,
                tolerance: 100.0 * s.params.tolerance,
            };
            on_violation(s.params.on_violation, e, report)?;
        }
        Ok(())
    }

    /// Where a `write_ply` stage writes: its `path` (relative to the pipeline file), else the
    /// run's output.
    fn ply_path(&self, s: &Named<WritePlyParams>) -> PathBuf {
        match &s.params.path {
            Some(p) => super::resolve(self.file.parent().unwrap_or(Path::new("")), p),
            None => self.output.clone(),
        }
    }

    /// Stages the PLY of the current surface (renamed into place when the run succeeds).
    fn run_write_ply(
        &self,
        s: &Named<WritePlyParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        let dest = self.ply_path(s);
        let out = st.mesh.as_ref().expect("checked order").clone();
        self.stage_ply(s, &name, out, Vec::new(), &dest, &mut st.staged)?;
        sr.path = Some(dest.display().to_string());
        Ok(())
    }

    /// Writes `out` (RAS) as the PLY of a `write_ply` stage to a staging path for `dest`.
    fn stage_ply(
        &self,
        s: &Named<WritePlyParams>,
        name: &str,
        mut out: TriMesh,
        extra_comments: Vec<String>,
        dest: &Path,
        staged: &mut Vec<Staged>,
    ) -> Result<(), RunError> {
        if s.params.space == surface::Space::Lps {
            for p in out.positions_mut() {
                p.x = -p.x;
                p.y = -p.y;
            }
        }
        let mut comments = vec![
            format!("SPACE={}", s.params.space.as_str()),
            format!(
                "medsurf {} pipeline {}",
                env!("CARGO_PKG_VERSION"),
                self.spec.name
            ),
        ];
        comments.extend(extra_comments);
        let options = mesh::io::WriteOptions {
            ascii: !s.params.binary,
            comments,
            normals: s.params.normals.then(|| mesh::vertex_normals(&out)),
            ..Default::default()
        };
        let tmp = staging_path(dest);
        let werr = |message: String| RunError::Write {
            stage: name.to_string(),
            kind: "write_ply".into(),
            path: dest.to_path_buf(),
            message,
        };
        create_parent(dest).map_err(|e| werr(e.to_string()))?;
        mesh::io::write_mesh(&tmp, &out, &options).map_err(|e| werr(e.to_string()))?;
        staged.push(Staged {
            tmp,
            dest: dest.to_path_buf(),
        });
        Ok(())
    }

    /// Stages the picture sheet of the surfaces so far.
    fn run_render(
        &self,
        s: &Named<RenderStageParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        let dest = super::resolve(
            self.file.parent().unwrap_or(Path::new("")),
            &s.params.output,
        );
        let werr = |message: String| RunError::Write {
            stage: name.clone(),
            kind: "render".into(),
            path: dest.clone(),
            message,
        };
        create_parent(&dest).map_err(|e| werr(e.to_string()))?;
        let tmp = staging_path(&dest);
        match &st.labels {
            Some(ls) => {
                let surfaces = ls.surfaces.as_ref().ok_or_else(|| {
                    werr("there is no surface yet: put `render` after `marching_cubes`".into())
                })?;
                s.params
                    .render_labels(surfaces, &ls.wanted, &tmp)
                    .map_err(werr)?;
            }
            None => {
                let panels: Vec<(String, &TriMesh)> =
                    st.snapshots.iter().map(|(n, m)| (n.clone(), m)).collect();
                s.params.render(&panels, &tmp).map_err(werr)?;
            }
        }
        st.staged.push(Staged {
            tmp,
            dest: dest.clone(),
        });
        sr.path = Some(dest.display().to_string());
        Ok(())
    }

    /// Fills the mesh fields of a stage report from the current surface.
    fn describe_mesh(&self, st: &mut State, sr: &mut StageReport, previous_volume: Option<f64>) {
        let m = st.mesh.as_ref().expect("a mesh stage has a mesh");
        let v = mesh::signed_volume(m);
        let (_, integrity) = st.topology.get_or_insert_with(|| {
            let topo = mesh::Topology::build(m);
            let integrity = checks::integrity_of(&topo, m);
            (topo, integrity)
        });
        let integrity = integrity.clone();
        sr.volume_mm3 = Some(v);
        sr.area_mm2 = Some(mesh::total_area(m));
        sr.faces = Some(m.n_faces());
        sr.vertices = Some(m.n_vertices());
        sr.watertight = Some(integrity.watertight);
        sr.components = Some(integrity.components);
        sr.relative_volume_change = previous_volume.and_then(|p| rel(v, p));
        sr.relative_to_marching_cubes = st.mc_volume.and_then(|r| rel(v, r));
        sr.relative_to_voxels = st.voxel_volume.and_then(|r| rel(v, r));
    }
}

/// The report of a denoise pass.
fn denoise_summary(rep: &denoise::DenoiseReport) -> DenoiseSummary {
    DenoiseSummary {
        params: serde_json::to_value(rep.params).unwrap_or_default(),
        qp: serde_json::to_value(&rep.qp).unwrap_or_default(),
        seconds: serde_json::json!({
            "prefilter": rep.prefilter_seconds,
            "low_pass": rep.low_pass_seconds,
            "iterations": rep.iterations.iter().map(|i| serde_json::json!({
                "geometry": i.geometry_seconds,
                "neighborhoods": i.neighborhood_seconds,
                "qps": i.qp_seconds,
                "patch_filter": i.patch_filter_seconds,
                "bilateral": i.bilateral_seconds,
                "vertex_update": i.vertex_update_seconds,
            })).collect::<Vec<_>>(),
            "guard_and_volume": rep.guard_and_volume_seconds,
            "total": rep.total_seconds,
        }),
        mean_edge_length_mm: rep.mean_edge_length,
        guard: rep.guard.clone(),
        volume: rep.volume.clone(),
        small_components: rep.small_components,
        small_component_vertices: rep.small_component_vertices,
        auto: rep.auto,
        crossing_free_by_guard: false,
    }
}

/// A warning in the log and the report when the fold guard held vertices back.
fn guard_warning(
    name: &str,
    rep: &denoise::DenoiseReport,
    params: &DenoiseParams,
    report: &mut RunReport,
) {
    if let Some(g) = rep.guard.as_ref().filter(|g| !g.is_clean()) {
        let at = g
            .examples
            .first()
            .map(|p| format!(" (first at {:.1}, {:.1}, {:.1} mm)", p[0], p[1], p[2]))
            .unwrap_or_default();
        let w = format!(
            "stage `{name}`: the fold guard held back {} vertices{at}: their steps would \
             have created {} self-intersecting face pairs and turned faces by more than {} \
             degrees {} times (summed over the iterations); the surface is free of both",
            g.vertices_held_back,
            g.prevented_intersections,
            params.guard.max_turn_degrees,
            g.prevented_flips
        );
        tracing::warn!("{w}");
        report.warnings.push(w);
    }
}

/// Fills the summary fields of a label-mode mesh stage from the per-label numbers.
fn describe_labels(sr: &mut StageReport, s: &LabelSurfaces, stats: Vec<LabelStats>) {
    sr.faces = Some(s.interfaces.iter().map(|i| i.faces.len()).sum());
    sr.vertices = Some(s.positions.len());
    sr.watertight = Some(stats.iter().all(|l| l.closed && l.manifold && l.oriented));
    sr.self_intersections = Some(stats.iter().map(|l| l.self_intersections).sum());
    for l in &stats {
        tracing::info!(
            "label {}: {} voxels ({:.1} mm^3), mesh {:.1} mm^3 ({:+.2} %), {} faces, closed {}, \
             manifold {}, {} self-intersections",
            l.label,
            l.voxels,
            l.voxel_volume_mm3,
            l.mesh_volume_mm3,
            100.0 * l.volume_change,
            l.faces,
            l.closed,
            l.manifold,
            l.self_intersections
        );
    }
    sr.labels = Some(stats);
}

/// Label mode (a `threshold` with `labels`): the stages over the label surface set.
impl Pipeline {
    /// Reads the volume as a label map and picks the labels; a listed label without voxels is
    /// a warning, none at all an error.
    fn run_label_threshold(
        &self,
        s: &Named<super::stages::ThresholdStageParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let sel = s.params.labels.clone().expect("label mode");
        let vol = &st.volume.as_ref().expect("checked order").volume;
        let labels = label_volume(vol).map_err(|source| RunError::NotALabelMap {
            stage: name.clone(),
            input: self.input.clone(),
            source,
        })?;
        let counts = label_counts(&labels);
        let (wanted, missing) = sel.resolve(&counts);
        for l in &missing {
            let w = format!(
                "stage `{name}`: label {l} has no voxel in {}: no surface",
                self.input.display()
            );
            tracing::warn!("{w}");
            report.warnings.push(w);
        }
        if wanted.is_empty() {
            let asked = match &sel {
                crate::surface::labels::LabelSelection::All => "all".to_string(),
                crate::surface::labels::LabelSelection::List(l) => l
                    .iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
            };
            let mut present: Vec<String> = counts.keys().take(20).map(|l| l.to_string()).collect();
            if counts.len() > 20 {
                present.push(format!("... ({} labels)", counts.len()));
            }
            return Err(RunError::NoLabels {
                stage: name,
                input: self.input.clone(),
                asked,
                present: if present.is_empty() {
                    "none (all voxels are 0)".into()
                } else {
                    present.join(", ")
                },
            });
        }
        let vv = labels.voxel_volume();
        let voxels: usize = wanted.iter().map(|l| counts[l]).sum();
        report.segmented_voxels = Some(voxels);
        report.segmentation_volume_mm3 = Some(voxels as f64 * vv);
        sr.label_voxels = Some(wanted.iter().map(|&l| (l, counts[&l])).collect());
        st.labels = Some(LabelState {
            volume: Some(labels),
            counts,
            wanted,
            voxel_mm3: vv,
            surfaces: None,
            mc_positions: Vec::new(),
            mc_volumes: BTreeMap::new(),
        });
        // The intensity volume is not needed any more.
        st.volume = None;
        Ok(())
    }

    /// Multi-label marching ([`crate::surface::labels`]): one surface set whose interfaces are
    /// shared by the two labels on either side.
    fn run_label_marching_cubes(
        &self,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        let ls = st.labels.as_mut().expect("label mode");
        let labels = ls.volume.take().expect("checked order");
        let surfaces = label_surfaces(&labels, surface::Space::Ras).map_err(|source| {
            RunError::LabelSurface {
                stage: name.clone(),
                source,
            }
        })?;
        drop(labels);
        let stats = label_stats(&surfaces, &ls.wanted, &ls.counts, ls.voxel_mm3);
        ls.mc_volumes = stats.iter().map(|l| (l.label, l.mesh_volume_mm3)).collect();
        ls.mc_positions = surfaces.positions.clone();
        describe_labels(sr, &surfaces, stats);
        ls.surfaces = Some(surfaces);
        Ok(())
    }

    /// A joint denoising pass ([`crate::denoise::joint`]) over all interfaces: the seam curves
    /// where three labels meet are smoothed along themselves and then held, each label's volume
    /// is restored.
    fn run_label_denoise(
        &self,
        s: &Named<DenoiseStageParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let ls = st.labels.as_mut().expect("label mode");
        let surfaces = ls.surfaces.as_mut().expect("checked order");
        let (params, auto) = s.params.resolve_for(
            &surfaces.complex().0,
            crate::denoise::adapt::Source {
                from_image: true,
                ..Default::default()
            },
        );
        // The fold guard's reference is the marching surface, as in `extract --labels --smooth`.
        let mut r =
            crate::denoise::joint::denoise_labels(surfaces, &params, Some(&ls.mc_positions))
                .map_err(|source| RunError::Denoise {
                    stage: name.clone(),
                    source,
                })?;
        r.pass.auto = auto;
        sr.denoise = Some(denoise_summary(&r.pass));
        sr.seam_vertices = Some(r.seam_vertices);
        sr.seam_smoothing = Some(r.seams);
        guard_warning(&name, &r.pass, &params, report);
        let stats = label_stats(surfaces, &ls.wanted, &ls.counts, ls.voxel_mm3);
        describe_labels(sr, surfaces, stats);
        Ok(())
    }

    /// Checks every label's volume against its marching (or voxel) volume; the report of the
    /// run keeps the label furthest off.
    fn run_label_volume_check(
        &self,
        s: &Named<VolumeCheckParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
        report: &mut RunReport,
    ) -> Result<(), RunError> {
        let ls = st.labels.as_ref().expect("label mode");
        let surfaces = ls.surfaces.as_ref().expect("checked order");
        let now = crate::denoise::joint::label_volumes(surfaces, &surfaces.positions);
        let reference = match s.params.reference {
            VolumeReference::MarchingCubes => "marching_cubes",
            VolumeReference::Voxels => "voxels",
        };
        let mut checks = Vec::with_capacity(ls.wanted.len());
        for &l in &ls.wanted {
            let v = now.get(&l).copied().unwrap_or(0.0);
            let v_ref = match s.params.reference {
                VolumeReference::MarchingCubes => ls.mc_volumes.get(&l).copied(),
                VolumeReference::Voxels => ls.counts.get(&l).map(|&n| n as f64 * ls.voxel_mm3),
            }
            .unwrap_or(f64::NAN);
            let change = rel(v, v_ref).unwrap_or(f64::INFINITY);
            checks.push(super::report::LabelVolumeCheck {
                label: l,
                check: VolumeCheckReport {
                    stage: name.clone(),
                    passed: change.abs() <= s.params.tolerance,
                    reference: reference.into(),
                    reference_mm3: v_ref,
                    final_mm3: v,
                    relative_change: change,
                    tolerance: s.params.tolerance,
                    on_violation: match s.params.on_violation {
                        OnViolation::Error => "error".into(),
                        OnViolation::Warn => "warn".into(),
                    },
                },
            });
        }
        let worst = checks
            .iter()
            .max_by(|a, b| {
                a.check
                    .relative_change
                    .abs()
                    .total_cmp(&b.check.relative_change.abs())
            })
            .cloned()
            .expect("label mode has labels");
        sr.volume_check = Some(worst.check.clone());
        report.volume_check = Some(worst.check.clone());
        let failed: Vec<_> = checks.iter().filter(|c| !c.check.passed).cloned().collect();
        sr.label_volume_checks = Some(checks);
        for c in failed {
            let e = RunError::VolumeCheck {
                stage: name.clone(),
                reference: format!("label {}'s {reference} volume", c.label),
                reference_mm3: c.check.reference_mm3,
                final_mm3: c.check.final_mm3,
                change: 100.0 * c.check.relative_change,
                tolerance: 100.0 * s.params.tolerance,
            };
            on_violation(s.params.on_violation, e, report)?;
        }
        Ok(())
    }

    /// Stages one PLY per label (the `{label}` of the path replaced by the label), each the
    /// label's closed surface with the interface triangles its neighbours have too.
    fn run_label_write_ply(
        &self,
        s: &Named<WritePlyParams>,
        name: String,
        st: &mut State,
        sr: &mut StageReport,
    ) -> Result<(), RunError> {
        let pattern = self.ply_path(s);
        let ls = st.labels.as_ref().expect("label mode");
        let surfaces = ls.surfaces.as_ref().expect("checked order");
        let mut paths = Vec::with_capacity(ls.wanted.len());
        for &l in &ls.wanted {
            let dest = label_output_path(&pattern, l);
            let out = surfaces.label_mesh(l);
            let comments = vec![format!("label {l}")];
            self.stage_ply(s, &name, out, comments, &dest, &mut st.staged)?;
            paths.push(dest.display().to_string());
        }
        sr.path = Some(pattern.display().to_string());
        sr.paths = Some(paths);
        Ok(())
    }
}

/// A failed volume check: the run's error (`error`) or a warning in the report (`warn`).
fn on_violation(mode: OnViolation, e: RunError, report: &mut RunReport) -> Result<(), RunError> {
    match mode {
        OnViolation::Error => Err(e),
        OnViolation::Warn => {
            tracing::warn!("{e}");
            report.warnings.push(e.to_string());
            Ok(())
        }
    }
}
