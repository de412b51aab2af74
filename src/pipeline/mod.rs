//! YAML pipelines: load -> segment -> marching cubes -> denoise passes -> PLY, with
//! volume-preservation checks and a machine-readable run report.
//!
//! Two layers, as ripgrep splits raw and resolved arguments: [`spec`] mirrors the YAML (every
//! key, type and range checked with file, line and column before any voxel is read), and
//! [`Pipeline`] is the resolved, runnable form (paths resolved against the pipeline file's
//! folder, `--set` overrides applied, stage order checked). [`Pipeline::run`] executes it and
//! always returns a [`report::RunReport`], also when it fails.

pub mod batch;
pub mod checks;
pub mod report;
pub mod run;
pub mod spec;
pub mod stages;

use serde::{Deserialize, Serialize};
use spec::{Named, Pos, RawStage, StageParams};
use std::path::{Path, PathBuf};

pub use run::RunError;

/// The stages a pipeline can hold, in the YAML as `- KIND: { ... }`.
// A handful of these per pipeline, parsed once: the size of the denoise variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageSpec {
    /// Read the input volume (NIfTI, MetaImage, NRRD or a DICOM series).
    Load(Named<crate::volume::nifti::LoadParams>),
    /// Segment by threshold, label or Otsu, with clean-up.
    Threshold(Named<stages::ThresholdStageParams>),
    /// Extract the surface (mask: staircase iso 0.5; scalar: sub-voxel iso-surface).
    MarchingCubes(Named<crate::surface::McParams>),
    /// An adaptive-patch denoising pass.
    Denoise(Named<stages::DenoiseStageParams>),
    /// Reduce the face count (quadric edge collapse), keeping the surface closed, manifold and
    /// free of self-intersections.
    Decimate(Named<crate::mesh::decimate::DecimateParams>),
    /// Compare the current surface's volume with a reference.
    VolumeCheck(Named<stages::VolumeCheckParams>),
    /// Write the current surface as PLY.
    WritePly(Named<stages::WritePlyParams>),
    /// Render a sheet of the surfaces so far.
    Render(Named<stages::RenderStageParams>),
}

/// What flows between stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Data {
    Nothing,
    Volume,
    Mask,
    Mesh,
}

impl StageSpec {
    /// The stage kind as written in YAML.
    pub fn kind(&self) -> &'static str {
        match self {
            StageSpec::Load(_) => "load",
            StageSpec::Threshold(_) => "threshold",
            StageSpec::MarchingCubes(_) => "marching_cubes",
            StageSpec::Denoise(_) => "denoise",
            StageSpec::Decimate(_) => "decimate",
            StageSpec::VolumeCheck(_) => "volume_check",
            StageSpec::WritePly(_) => "write_ply",
            StageSpec::Render(_) => "render",
        }
    }

    /// The stage's name (its `name:` or its kind).
    pub fn name(&self) -> &str {
        let n = match self {
            StageSpec::Load(s) => &s.name,
            StageSpec::Threshold(s) => &s.name,
            StageSpec::MarchingCubes(s) => &s.name,
            StageSpec::Denoise(s) => &s.name,
            StageSpec::Decimate(s) => &s.name,
            StageSpec::VolumeCheck(s) => &s.name,
            StageSpec::WritePly(s) => &s.name,
            StageSpec::Render(s) => &s.name,
        };
        n.as_deref().unwrap_or(self.kind())
    }

    /// (needs, gives) in the data flow.
    fn flow(&self) -> (Data, Data) {
        match self {
            StageSpec::Load(_) => (Data::Nothing, Data::Volume),
            StageSpec::Threshold(_) => (Data::Volume, Data::Mask),
            StageSpec::MarchingCubes(_) => (Data::Mask, Data::Mesh),
            _ => (Data::Mesh, Data::Mesh),
        }
    }

    fn check_key(&self) -> Option<&'static str> {
        match self {
            StageSpec::Load(s) => s.params.check_key(),
            StageSpec::Threshold(s) => s.params.check_key(),
            StageSpec::MarchingCubes(s) => s.params.check_key(),
            StageSpec::Denoise(s) => s.params.check_key(),
            StageSpec::Decimate(s) => s.params.check_key(),
            StageSpec::VolumeCheck(s) => s.params.check_key(),
            StageSpec::WritePly(s) => s.params.check_key(),
            StageSpec::Render(s) => s.params.check_key(),
        }
    }

    fn check(&self) -> Result<(), String> {
        match self {
            StageSpec::Load(s) => s.params.check(),
            StageSpec::Threshold(s) => s.params.check(),
            StageSpec::MarchingCubes(s) => s.params.check(),
            StageSpec::Denoise(s) => s.params.check(),
            StageSpec::Decimate(s) => s.params.check(),
            StageSpec::VolumeCheck(s) => s.params.check(),
            StageSpec::WritePly(s) => s.params.check(),
            StageSpec::Render(s) => s.params.check(),
        }
    }

    fn known_keys(kind: &str) -> Option<Vec<String>> {
        Some(match kind {
            "load" => spec::known_keys::<crate::volume::nifti::LoadParams>(),
            "threshold" => spec::known_keys::<stages::ThresholdStageParams>(),
            "marching_cubes" => spec::known_keys::<crate::surface::McParams>(),
            "denoise" => spec::known_keys::<stages::DenoiseStageParams>(),
            "decimate" => spec::known_keys::<crate::mesh::decimate::DecimateParams>(),
            "volume_check" => spec::known_keys::<stages::VolumeCheckParams>(),
            "write_ply" => spec::known_keys::<stages::WritePlyParams>(),
            "render" => spec::known_keys::<stages::RenderStageParams>(),
            _ => return None,
        })
    }

    fn set(&mut self, key: &str, value: &str) -> Result<(), String> {
        match self {
            StageSpec::Load(s) => spec::set_param(s, key, value),
            StageSpec::Threshold(s) => spec::set_param(s, key, value),
            StageSpec::MarchingCubes(s) => spec::set_param(s, key, value),
            StageSpec::Denoise(s) => spec::set_param(s, key, value),
            StageSpec::Decimate(s) => spec::set_param(s, key, value),
            StageSpec::VolumeCheck(s) => spec::set_param(s, key, value),
            StageSpec::WritePly(s) => spec::set_param(s, key, value),
            StageSpec::Render(s) => spec::set_param(s, key, value),
        }
    }
}

/// Every stage kind with its documentation and parameters (for `medsurf stages` and the docs).
pub fn stage_catalog() -> Vec<(&'static str, &'static str, Vec<spec::ParamDoc>)> {
    vec![
        (
            "load",
            "Read the input volume (NIfTI-1/2 .nii / .nii.gz, MetaImage .mha / .mhd, NRRD .nrrd / .nhdr; format detected from the content, or a folder of DICOM files holding a series) into world mm (RAS).",
            spec::param_docs::<crate::volume::nifti::LoadParams>(),
        ),
        (
            "threshold",
            "Segment: exactly one of lower (with optional upper), label or otsu; then optional clean-up. Or `labels: all` (or a list): label mode, one surface per label of a label map with shared interfaces.",
            spec::param_docs::<stages::ThresholdStageParams>(),
        ),
        (
            "marching_cubes",
            "Closed, manifold, outward surface in world mm: mask (iso 0.5 of the segmentation: staircase) or scalar (iso-surface of the intensity at the threshold, inside the segmentation); `upsample: auto` extracts thick slices of a clean image on a near-isotropic grid (cubic B-spline).",
            spec::param_docs::<crate::surface::McParams>(),
        ),
        (
            "denoise",
            "An adaptive-patch denoising pass (Hurtado 2018): a preset plus overrides; staircase (delta 0) then noise (delta > 0, bilateral) is the thesis' medical recipe. A `staircase` pass is skipped (and the report says so) when marching cubes extracted the surface on an upsampled grid, which has no slice terraces, or placed it by the intensities of a clean image on a near-isotropic grid (the file's or an upsampled one; the marching-cubes stage's `image_noise`), where an `auto` pass is skipped too: the surface is then the image's own smooth interpolant.",
            spec::param_docs::<stages::DenoiseStageParams>(),
        ),
        (
            "decimate",
            "Reduce the face count by quadric edge collapse (Garland-Heckbert, volume-preserving placement): the surface stays closed, manifold and free of self-intersections; give ratio, target_faces and/or max_error_mm. After the denoise passes, before write_ply.",
            spec::param_docs::<crate::mesh::decimate::DecimateParams>(),
        ),
        (
            "volume_check",
            "Fail (exit 3) or warn when the current surface's volume differs from the reference by more than the tolerance.",
            spec::param_docs::<stages::VolumeCheckParams>(),
        ),
        (
            "write_ply",
            "Write the current surface as PLY (atomically, only when the whole run succeeded).",
            spec::param_docs::<stages::WritePlyParams>(),
        ),
        (
            "render",
            "Render a PNG sheet of the marching-cubes surface and each denoise pass (flat, curvature, normals); in label mode, the label sheet (each label in colour, seen from outside and cut open, with a legend).",
            spec::param_docs::<stages::RenderStageParams>(),
        ),
    ]
}

/// The pipeline file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineSpec {
    /// Name of the pipeline (used in the report).
    pub name: String,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Input volume, relative to the pipeline file; `--input` overrides.
    #[serde(default)]
    pub input: Option<PathBuf>,
    /// Output PLY, relative to the pipeline file; `--output` overrides.
    #[serde(default)]
    pub output: Option<PathBuf>,
    /// Run report (JSON); default `<output stem>.report.json` next to the output.
    #[serde(default)]
    pub report: Option<PathBuf>,
    /// The stages, in order.
    pub stages: Vec<StageSpec>,
}

/// Why a pipeline file or its command-line overrides are invalid (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("cannot read pipeline {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Yaml { path: PathBuf, message: String },
    #[error("{path}: {pos}: {message}{hint}")]
    At {
        path: PathBuf,
        pos: Pos,
        message: String,
        hint: String,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("--set {arg}: {message}")]
    Set { arg: String, message: String },
}

/// What one run changes of a pipeline file: the command line's `--input`, `--output`,
/// `--report`, `--set` and `--series` (or a batch table's row). Not to be confused with
/// [`crate::denoise::DenoiseOverrides`], the optional parameters of one denoising pass.
#[derive(Debug, Clone, Default)]
pub struct RunOverrides {
    /// `--input`: replaces the file's `input` (relative to the current directory).
    pub input: Option<PathBuf>,
    /// `--output`.
    pub output: Option<PathBuf>,
    /// `--report`.
    pub report: Option<PathBuf>,
    /// `--set STAGE.PARAM=VALUE`, applied in order.
    pub sets: Vec<String>,
    /// `--series UID`: the DICOM series of every load stage (after the `--set`s).
    pub series: Option<String>,
}

/// A validated, resolved pipeline, ready to run.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The pipeline file.
    pub file: PathBuf,
    /// The spec with `--set` applied and paths resolved.
    pub spec: PipelineSpec,
    pub input: PathBuf,
    pub output: PathBuf,
    pub report: PathBuf,
    /// Where each stage stands in the file.
    pub positions: Vec<Pos>,
}

/// `p` relative to `base` (unless absolute), with `.` and `name/..` removed lexically (no
/// file-system access, so the path need not exist yet).
pub(crate) fn resolve(base: &Path, p: &Path) -> PathBuf {
    use std::path::Component;
    let joined = if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    };
    let mut out = PathBuf::new();
    for c in joined.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                let last = out.components().next_back();
                if matches!(last, Some(Component::Normal(_))) {
                    out.pop();
                } else if !matches!(last, Some(Component::RootDir)) {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    if out.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        out
    }
}

impl Pipeline {
    /// Reads, checks and resolves a pipeline file. Nothing is read but the YAML.
    pub fn load(file: &Path, ov: &RunOverrides) -> Result<Pipeline, PipelineError> {
        let text = std::fs::read_to_string(file).map_err(|source| PipelineError::Read {
            path: file.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, file, ov)
    }

    /// As [`Pipeline::load`], from the file's text (`file` names it in errors and anchors
    /// relative paths).
    pub fn from_str(text: &str, file: &Path, ov: &RunOverrides) -> Result<Pipeline, PipelineError> {
        let path = file.to_path_buf();
        let mut spec: PipelineSpec =
            serde_saphyr::from_str(text).map_err(|e| PipelineError::Yaml {
                path: path.clone(),
                message: spec::yaml_message(&e),
            })?;
        let raw = spec::raw_stages(text).map_err(|message| PipelineError::Yaml {
            path: path.clone(),
            message,
        })?;
        check_keys(&path, &raw)?;
        let positions: Vec<Pos> = raw.iter().map(|r| r.pos).collect();
        // Unique names, so that --set and the report are unambiguous.
        for (i, s) in spec.stages.iter().enumerate() {
            if let Some(j) = spec.stages[..i].iter().position(|t| t.name() == s.name()) {
                return Err(PipelineError::At {
                    path,
                    pos: positions.get(i).copied().unwrap_or_default(),
                    message: format!(
                        "two stages are called `{}` (stages {} and {})",
                        s.name(),
                        j + 1,
                        i + 1
                    ),
                    hint: "; give one of them a `name:`".to_string(),
                });
            }
        }
        for arg in &ov.sets {
            apply_set(&mut spec, arg)?;
        }
        if let Some(uid) = &ov.series {
            for s in &mut spec.stages {
                if let StageSpec::Load(l) = s {
                    l.params.series = Some(uid.clone());
                }
            }
        }
        check_stages(&path, &spec, &raw)?;
        let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
        let input = match (&ov.input, &spec.input) {
            (Some(p), _) => p.clone(),
            (None, Some(p)) => resolve(&base, p),
            (None, None) => {
                return Err(PipelineError::Invalid {
                    path,
                    message: "no input volume: add `input: PATH` to the file or pass --input"
                        .into(),
                });
            }
        };
        let output = match (&ov.output, &spec.output) {
            (Some(p), _) => p.clone(),
            (None, Some(p)) => resolve(&base, p),
            (None, None) => {
                return Err(PipelineError::Invalid {
                    path,
                    message: "no output: add `output: PATH.ply` to the file or pass --output"
                        .into(),
                });
            }
        };
        for (i, s) in spec.stages.iter().enumerate() {
            if let StageSpec::WritePly(w) = s {
                let dest = w
                    .params
                    .path
                    .as_ref()
                    .map(|p| resolve(&base, p))
                    .unwrap_or_else(|| output.clone());
                if !dest
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("ply"))
                {
                    return Err(PipelineError::At {
                        path,
                        pos: positions.get(i).copied().unwrap_or_default(),
                        message: format!("stage `{}` writes PLY, but {} does not end in .ply", s.name(), dest.display()),
                        hint: "; name the output `something.ply` (use `medsurf extract` or mesh tools for other formats)".into(),
                    });
                }
            }
        }
        check_label_mode(
            &path,
            &spec,
            &positions,
            &base,
            &output,
            ov.output.is_some(),
        )?;
        let report = match (&ov.report, &spec.report) {
            (Some(p), _) => p.clone(),
            (None, Some(p)) => resolve(&base, p),
            (None, None) => default_report_path(&output),
        };
        Ok(Pipeline {
            file: path,
            spec,
            input,
            output,
            report,
            positions,
        })
    }

    /// Checks that `STAGE.PARAM` names a parameter of a stage of this pipeline, as `--set` would,
    /// without setting it (for override columns whose cells may all be empty).
    pub fn check_set_key(&self, lhs: &str) -> Result<(), String> {
        let mut spec = self.spec.clone();
        let (s, key) = find_stage(&mut spec, lhs)?;
        let known = StageSpec::known_keys(s.kind()).unwrap_or_default();
        spec::check_key(&known, key)
    }

    /// Every file a run writes, with the stage (or `report`) that writes it: the report, each
    /// `write_ply` destination and each `render` picture.
    pub fn written_files(&self) -> Vec<(String, PathBuf)> {
        let base = self.file.parent().unwrap_or(Path::new(""));
        let mut files = vec![("report".to_string(), self.report.clone())];
        for s in &self.spec.stages {
            match s {
                StageSpec::WritePly(w) => files.push((
                    s.name().to_string(),
                    w.params
                        .path
                        .as_ref()
                        .map(|p| resolve(base, p))
                        .unwrap_or_else(|| self.output.clone()),
                )),
                StageSpec::Render(r) => {
                    files.push((s.name().to_string(), resolve(base, &r.params.output)))
                }
                _ => {}
            }
        }
        files
    }

    /// SHA-256 (hex) of the resolved stage list: two runs with the same hash used the same
    /// parameters.
    pub fn params_hash(&self) -> String {
        use sha2::Digest;
        let json = serde_json::to_string(&self.spec.stages).unwrap_or_default();
        let digest = sha2::Sha256::digest(json.as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// `<dir>/<stem>.report.json` for an output `<dir>/<stem>.ply`; for a label-mode pattern
/// `<dir>/label_{label}.ply`, `<dir>/label.report.json` (the stem without `{label}` and the
/// separators beside it, `labels` if nothing is left).
pub fn default_report_path(output: &Path) -> PathBuf {
    let mut stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "medsurf".into());
    if stem.contains("{label}") {
        let s = stem.replace("{label}", "");
        let s = s.trim_matches(|c: char| c == '_' || c == '-' || c == '.' || c == ' ');
        stem = if s.is_empty() {
            "labels".into()
        } else {
            s.into()
        };
    }
    output.with_file_name(format!("{stem}.report.json"))
}

/// Label mode (a `threshold` with `labels`): every `write_ply` path holds `{label}`, the stages
/// that work on one surface (scalar marching cubes, decimate, restore_volume) are refused, and
/// `render` takes only the options of the label sheet; outside label mode no path holds
/// `{label}`.
fn check_label_mode(
    path: &Path,
    spec: &PipelineSpec,
    positions: &[Pos],
    base: &Path,
    output: &Path,
    output_from_cli: bool,
) -> Result<(), PipelineError> {
    let label_mode = spec
        .stages
        .iter()
        .any(|s| matches!(s, StageSpec::Threshold(t) if t.params.labels.is_some()));
    let at = |i: usize, message: String, hint: &str| PipelineError::At {
        path: path.to_path_buf(),
        pos: positions.get(i).copied().unwrap_or_default(),
        message,
        hint: hint.to_string(),
    };
    for (i, s) in spec.stages.iter().enumerate() {
        let name = s.name();
        match s {
            StageSpec::MarchingCubes(m)
                if label_mode && m.params.surface == crate::surface::SurfaceKind::Scalar =>
            {
                return Err(at(
                    i,
                    format!("stage `{name}`: a label map has no intensity for `surface: scalar`"),
                    "; use `surface: mask` (the default) with `threshold: { labels: ... }`",
                ));
            }
            StageSpec::MarchingCubes(m)
                if label_mode && m.params.upsample != crate::volume::Upsample::None =>
            {
                return Err(at(
                    i,
                    format!("stage `{name}`: a label map is not interpolated (`upsample`)"),
                    "; remove `upsample` (or set `upsample: none`) with `threshold: { labels: ... }`",
                ));
            }
            StageSpec::Decimate(_) if label_mode => {
                return Err(at(
                    i,
                    format!(
                        "stage `{name}` (decimate) does not run in label mode: decimating each \
                         label on its own would break the shared interfaces"
                    ),
                    "; remove it, or decimate the written PLYs with `medsurf decimate`",
                ));
            }
            StageSpec::Render(r) if label_mode => {
                if let Some(key) = r.params.label_sheet_misfit() {
                    return Err(at(
                        i,
                        format!(
                            "stage `{name}` (render) draws the label sheet in label mode (the \
                             labels in colour, outside and cut open); `{key}` does not apply to it"
                        ),
                        "; remove it: output, width, height, view and supersample apply",
                    ));
                }
            }
            StageSpec::Denoise(d) if label_mode && d.params.restore_volume => {
                return Err(at(
                    i,
                    format!(
                        "stage `{name}`: `restore_volume` (one normal offset for the whole \
                         surface) does not apply in label mode"
                    ),
                    "; remove it: the joint pass restores each label's volume itself",
                ));
            }
            StageSpec::WritePly(w) => {
                let dest = w
                    .params
                    .path
                    .as_ref()
                    .map(|p| resolve(base, p))
                    .unwrap_or_else(|| output.to_path_buf());
                let has = dest.to_string_lossy().contains("{label}");
                if has == label_mode {
                    continue;
                }
                let message = if label_mode {
                    format!(
                        "stage `{name}` writes one PLY per label (the threshold has `labels`), \
                         but {} holds no `{{label}}`",
                        dest.display()
                    )
                } else {
                    format!(
                        "stage `{name}` writes {}, which holds `{{label}}`, but the threshold \
                         has no `labels`",
                        dest.display()
                    )
                };
                let hint = if label_mode {
                    "put `{label}` in the file name, e.g. out/label_{label}.ply"
                } else {
                    "remove `{label}`, or give the threshold `labels: all`"
                };
                return Err(match (&w.params.path, output_from_cli) {
                    (Some(_), _) => at(i, message, &format!("; {hint}")),
                    (None, true) => PipelineError::Invalid {
                        path: path.to_path_buf(),
                        message: format!("{message} (from --output): {hint}"),
                    },
                    (None, false) => PipelineError::Invalid {
                        path: path.to_path_buf(),
                        message: format!(
                            "{message} (from the file's `output:`): {hint}, or pass --output"
                        ),
                    },
                });
            }
            _ => {}
        }
    }
    Ok(())
}

fn check_keys(path: &Path, raw: &[RawStage]) -> Result<(), PipelineError> {
    for r in raw {
        let Some(known) = StageSpec::known_keys(&r.kind) else {
            continue; // the typed pass has already refused unknown kinds
        };
        for (key, pos) in &r.keys {
            if !known.iter().any(|k| k == key) {
                let hint = match spec::suggest(key, &known) {
                    Some(s) => format!("; did you mean `{s}`?"),
                    None => format!("; `{}` takes: {}", r.kind, known.join(", ")),
                };
                return Err(PipelineError::At {
                    path: path.to_path_buf(),
                    pos: *pos,
                    message: format!("unknown parameter `{key}` in stage `{}`", r.kind),
                    hint,
                });
            }
        }
    }
    Ok(())
}

/// The stage called `stage` and the parameter key of a `STAGE.PARAM` override, or why there is
/// no such stage.
fn find_stage<'a>(
    spec: &'a mut PipelineSpec,
    lhs: &'a str,
) -> Result<(&'a mut StageSpec, &'a str), String> {
    let (stage, key) = lhs
        .split_once('.')
        .ok_or_else(|| "expected STAGE.PARAM=VALUE, e.g. noise.delta=10".to_string())?;
    let names: Vec<String> = spec.stages.iter().map(|s| s.name().to_string()).collect();
    let Some(s) = spec.stages.iter_mut().find(|s| s.name() == stage) else {
        let hint = spec::suggest(stage, &names)
            .map(|s| format!(" (did you mean `{s}`?)"))
            .unwrap_or_default();
        return Err(format!(
            "no stage is called `{stage}`{hint}; the stages are: {}",
            names.join(", ")
        ));
    };
    Ok((s, key.trim()))
}

fn apply_set(spec: &mut PipelineSpec, arg: &str) -> Result<(), PipelineError> {
    let err = |message: String| PipelineError::Set {
        arg: arg.to_string(),
        message,
    };
    let (lhs, value) = arg
        .split_once('=')
        .ok_or_else(|| err("expected STAGE.PARAM=VALUE, e.g. threshold.lower=0.5".into()))?;
    let (s, key) = find_stage(spec, lhs).map_err(err)?;
    s.set(key, value.trim()).map_err(err)
}

fn check_stages(path: &Path, spec: &PipelineSpec, raw: &[RawStage]) -> Result<(), PipelineError> {
    let at = |i: usize, message: String, hint: &str| PipelineError::At {
        path: path.to_path_buf(),
        pos: raw.get(i).map(|r| r.pos).unwrap_or_default(),
        message,
        hint: hint.to_string(),
    };
    if spec.stages.is_empty() {
        return Err(PipelineError::Invalid {
            path: path.to_path_buf(),
            message: "the pipeline has no stages".into(),
        });
    }
    let mut data = Data::Nothing;
    for (i, s) in spec.stages.iter().enumerate() {
        let (needs, gives) = s.flow();
        if needs != data {
            let hint = match needs {
                Data::Nothing => "; a pipeline loads one volume, first",
                Data::Volume => "; put `- load: {}` before it",
                Data::Mask => "; put `- threshold: { ... }` before it",
                Data::Mesh => "; put `- marching_cubes: {}` before it",
            };
            let what = match data {
                Data::Nothing => "nothing has been loaded",
                Data::Volume => "there is a volume but no segmentation",
                Data::Mask => "there is a segmentation but no surface",
                Data::Mesh => "there is already a surface",
            };
            return Err(at(
                i,
                format!(
                    "stage `{}` ({}) cannot run here: {what}",
                    s.name(),
                    s.kind()
                ),
                hint,
            ));
        }
        data = gives;
        if let StageSpec::Denoise(_) = s
            && let Some(d) = spec.stages[..i]
                .iter()
                .find(|t| matches!(t, StageSpec::Decimate(_)))
        {
            return Err(at(
                i,
                format!(
                    "stage `{}` (denoise) comes after the decimation `{}`",
                    s.name(),
                    d.name()
                ),
                "; denoise first, then decimate (the denoiser wants the dense surface)",
            ));
        }
        if let Err(m) = s.check() {
            let mut e = at(i, format!("stage `{}` ({}): {m}", s.name(), s.kind()), "");
            // Point at the offending key when the file has it.
            let key = s.check_key().and_then(|k| {
                let r = raw.get(i)?;
                r.keys.iter().find(|(name, _)| name == k).map(|(_, p)| *p)
            });
            if let (PipelineError::At { pos, .. }, Some(p)) = (&mut e, key) {
                *pos = p;
            }
            return Err(e);
        }
        if let StageSpec::MarchingCubes(m) = s
            && m.params.space != crate::surface::Space::Ras
        {
            return Err(at(
                i,
                format!("stage `{}`: surfaces are processed in RAS", s.name()),
                "; choose the written space with `write_ply: { space: lps }`",
            ));
        }
    }
    if !spec
        .stages
        .iter()
        .any(|s| matches!(s, StageSpec::WritePly(_)))
    {
        return Err(PipelineError::Invalid {
            path: path.to_path_buf(),
            message: "the pipeline writes nothing: add `- write_ply: {}` at the end".into(),
        });
    }
    Ok(())
}

impl StageParams for crate::volume::nifti::LoadParams {}
impl StageParams for crate::surface::McParams {}
