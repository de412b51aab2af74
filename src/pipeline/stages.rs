//! Parameters of the stages that exist only in pipelines (the others use the library's params
//! structs directly).

use super::spec::StageParams;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// What a `volume_check` compares the current surface's enclosed volume with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum VolumeReference {
    /// The marching-cubes surface (before any smoothing).
    #[default]
    MarchingCubes,
    /// The segmented voxel count times the voxel volume. Marching cubes itself differs from it
    /// by a few percent on thin structures, so use a loose tolerance.
    Voxels,
}

/// What to do when a volume check fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum OnViolation {
    /// Fail the run (exit code 3); nothing is written at the output path.
    #[default]
    Error,
    /// Log a warning, record it in the report and go on.
    Warn,
}

/// `volume_check.tolerance` must be below this fraction (50 %).
pub const MAX_TOLERANCE: f64 = 0.5;

/// `volume_check`: fails (or warns) when |V - V_ref| / V_ref > tolerance for the current surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VolumeCheckParams {
    /// The reference volume: `marching_cubes` (the raw surface) or `voxels` (count x voxel volume).
    pub reference: VolumeReference,
    /// Largest allowed relative change, a fraction below 0.5: 0.01 for 1 %.
    pub tolerance: f64,
    /// `error` (exit code 3, no output) or `warn`.
    pub on_violation: OnViolation,
}

impl Default for VolumeCheckParams {
    fn default() -> Self {
        VolumeCheckParams {
            reference: VolumeReference::MarchingCubes,
            tolerance: 0.01,
            on_violation: OnViolation::Error,
        }
    }
}

impl StageParams for VolumeCheckParams {
    fn check(&self) -> Result<(), String> {
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(format!(
                "tolerance must be a finite number >= 0 (a fraction: 0.01 is 1 %), not {}",
                self.tolerance
            ));
        }
        // A fraction of 0.5 or more lets the surface halve or grow by half and still pass:
        // that is a percentage written as a fraction (`tolerance: 1` meant 1 %), not a check.
        if self.tolerance >= MAX_TOLERANCE {
            return Err(format!(
                "tolerance is a fraction, and {} allows a change of {} %; write 1 % as 0.01 \
                 (tolerances of {MAX_TOLERANCE} and more are refused)",
                self.tolerance,
                100.0 * self.tolerance
            ));
        }
        Ok(())
    }
    fn check_key(&self) -> Option<&'static str> {
        Some("tolerance")
    }
}

/// `write_ply`: writes the current surface as PLY, atomically, when the whole run succeeded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WritePlyParams {
    /// `ras` (default) or `lps`; the header gets `comment SPACE=RAS` or `SPACE=LPS`.
    pub space: crate::surface::Space,
    /// Binary little-endian (default) or ASCII.
    pub binary: bool,
    /// Also write per-vertex normals (nx, ny, nz).
    pub normals: bool,
    /// Where to write, relative to the pipeline file; default: the pipeline's `output`.
    pub path: Option<PathBuf>,
}

impl Default for WritePlyParams {
    fn default() -> Self {
        WritePlyParams {
            space: crate::surface::Space::Ras,
            binary: true,
            normals: false,
            path: None,
        }
    }
}

impl StageParams for WritePlyParams {}

/// `denoise`: one adaptive-patch pass, a preset plus overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(default)]
pub struct DenoiseStageParams {
    /// Parameter set to start from: `staircase` (delta 0, the marching-cubes staircase),
    /// `auto` (the default: the noise pass adapted to the noise it measures), `noise` (delta 15
    /// + bilateral) or a thesis preset (`medsurf stages`).
    pub preset: Option<crate::denoise::Preset>,
    /// After the pass, move every vertex by the same distance along its normal so that the
    /// pass's input volume is restored exactly (the offset is reported in mm).
    pub restore_volume: bool,
    /// Any parameter of the method, overriding the preset.
    #[serde(flatten)]
    pub overrides: crate::denoise::DenoiseOverrides,
}

impl DenoiseStageParams {
    /// The preset the stage starts from (`auto` when none is given).
    pub fn preset(&self) -> crate::denoise::Preset {
        self.preset.unwrap_or(crate::denoise::Preset::Auto)
    }

    /// The preset (default `auto`) with the overrides applied, before seeing the mesh (`auto`
    /// gives its choice for weak noise).
    pub fn resolve(&self) -> crate::denoise::DenoiseParams {
        let mut p = crate::denoise::DenoiseParams::from_preset(self.preset());
        self.overrides.apply(&mut p);
        p
    }

    /// The parameters for `mesh` (what `auto` chose there, then the overrides) and, for `auto`,
    /// what it measured. `source`: what the pipeline read of the marching-cubes surface and its
    /// image (`auto` runs one external iteration on the weak noise left from a clean image,
    /// [`crate::denoise::adapt::auto_params_from`]).
    pub fn resolve_for(
        &self,
        mesh: &crate::mesh::TriMesh,
        source: crate::denoise::adapt::Source,
    ) -> (
        crate::denoise::DenoiseParams,
        Option<crate::denoise::adapt::AutoChoice>,
    ) {
        let (mut p, auto) = self.preset().params_from(mesh, source);
        self.overrides.apply(&mut p);
        (p, auto)
    }
}

impl StageParams for DenoiseStageParams {
    fn check(&self) -> Result<(), String> {
        self.resolve().validate().map_err(|e| e.to_string())
    }
}

/// `render`: a PNG sheet with one column per surface so far (the marching-cubes surface and each
/// denoise pass) and one row per mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default)]
pub struct RenderStageParams {
    /// The PNG to write, relative to the pipeline file.
    pub output: PathBuf,
    /// Picture options (modes, panel width and height, view, ...).
    #[serde(flatten)]
    pub options: crate::render::RenderOptions,
}

impl Default for RenderStageParams {
    fn default() -> Self {
        RenderStageParams {
            output: PathBuf::from("sheet.png"),
            options: crate::render::RenderOptions::default(),
        }
    }
}

impl RenderStageParams {
    /// Renders `panels` (label, surface) into `path`.
    pub fn render(
        &self,
        panels: &[(String, &crate::mesh::TriMesh)],
        path: &std::path::Path,
    ) -> Result<(), String> {
        let panels: Vec<(&str, &crate::mesh::TriMesh)> =
            panels.iter().map(|(l, m)| (l.as_str(), *m)).collect();
        let image =
            crate::render::render_panels(&panels, &self.options).map_err(|e| e.to_string())?;
        image.write_png(path).map_err(|e| e.to_string())
    }
}

impl RenderStageParams {
    /// The first option set that the label sheet of label mode does not use (it takes output,
    /// width, height, view and supersample), or `None`.
    pub fn label_sheet_misfit(&self) -> Option<&'static str> {
        let (o, d) = (&self.options, crate::render::RenderOptions::default());
        [
            (o.modes != d.modes, "modes"),
            (!o.labels.is_empty(), "labels"),
            (o.range.is_some(), "range"),
            (o.projection != d.projection, "projection"),
            (o.fov_deg != d.fov_deg, "fov_deg"),
            (o.cull_back_faces != d.cull_back_faces, "cull_back_faces"),
            (o.colour_bar != d.colour_bar, "colour_bar"),
            (o.shared_camera != d.shared_camera, "shared_camera"),
        ]
        .into_iter()
        .find_map(|(set, key)| set.then_some(key))
    }

    /// Draws the label sheet of `surfaces` (the labels `labels` in colour) into `path`.
    pub fn render_labels(
        &self,
        surfaces: &crate::surface::labels::LabelSurfaces,
        labels: &[u32],
        path: &std::path::Path,
    ) -> Result<(), String> {
        let o = &self.options;
        let opts = crate::render::labels::LabelSheetOptions {
            width: o.width,
            height: o.height,
            view: o.view,
            supersample: o.supersample,
        };
        let image = crate::render::labels::render_label_sheet(surfaces, labels, &opts)
            .map_err(|e| e.to_string())?;
        image.write_png(path).map_err(|e| e.to_string())
    }
}

impl StageParams for RenderStageParams {
    fn check(&self) -> Result<(), String> {
        crate::render::validate(&self.options, 1).map_err(|e| e.to_string())
    }
}

impl StageParams for crate::mesh::decimate::DecimateParams {
    fn check(&self) -> Result<(), String> {
        self.validate().map_err(|e| e.to_string())
    }
}

/// `threshold`: the segmentation of the intensity volume ([`ThresholdParams`]), or, with
/// `labels`, label mode: the volume is a label map and every listed label gets its own closed
/// surface, the interfaces between touching labels shared.
///
/// [`ThresholdParams`]: crate::volume::threshold::ThresholdParams
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(default)]
pub struct ThresholdStageParams {
    /// Label mode: `all` (every non-zero label present) or a list like `[2, 17, 41]`; then
    /// marching cubes builds one surface set with shared interfaces, the denoise passes run
    /// jointly and `write_ply`'s path holds `{label}`. Not with the other threshold keys.
    #[serde(serialize_with = "serialize_labels")]
    pub labels: Option<crate::surface::labels::LabelSelection>,
    #[serde(flatten)]
    pub threshold: crate::volume::threshold::ThresholdParams,
}

/// `all` as the word (the untagged enum would write `null`, read back as "no labels").
fn serialize_labels<S: serde::Serializer>(
    l: &Option<crate::surface::labels::LabelSelection>,
    s: S,
) -> Result<S::Ok, S::Error> {
    use crate::surface::labels::LabelSelection;
    match l {
        None => s.serialize_none(),
        Some(LabelSelection::All) => s.serialize_some("all"),
        Some(LabelSelection::List(v)) => s.serialize_some(v),
    }
}

impl ThresholdStageParams {
    /// The threshold keys set beside `labels` (which label mode does not take).
    fn conflicting(&self) -> Option<&'static str> {
        let t = &self.threshold;
        [
            (t.lower.is_some(), "lower"),
            (t.upper.is_some(), "upper"),
            (t.label.is_some(), "label"),
            (t.otsu, "otsu"),
            (t.largest_component, "largest_component"),
            (t.fill_holes, "fill_holes"),
        ]
        .into_iter()
        .find(|(on, _)| *on)
        .map(|(_, k)| k)
    }
}

impl StageParams for ThresholdStageParams {
    fn check(&self) -> Result<(), String> {
        if self.labels.is_some() {
            if let Some(k) = self.conflicting() {
                return Err(format!(
                    "`labels` takes the labels of a label map as they are; `{k}` does not apply \
                     to it: remove `{k}` (or `labels` for an intensity threshold)"
                ));
            }
            return Ok(());
        }
        self.threshold.validate().map_err(|e| e.to_string())
    }
    fn check_key(&self) -> Option<&'static str> {
        if self.labels.is_some() {
            return self.conflicting().or(Some("labels"));
        }
        None
    }
}
