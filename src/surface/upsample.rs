//! Surface extraction on an upsampled grid: the `upsample` key of the `marching_cubes` stage
//! (and `medsurf extract --upsample`).
//!
//! # What it does
//! Thick slices put every marching-cubes vertex on a slice plane or on a straight segment
//! between two, and the smoothing passes cannot know where the boundary ran in between. With
//! `upsample`, the intensities are interpolated along the coarse axes by a cubic B-spline
//! ([`crate::volume::resample`]), the volume is segmented again with the same bounds and
//! clean-up, and the surface is extracted on that grid.
//!
//! A pipeline then skips its `staircase` pass: the interpolant has no slice terraces, and on
//! the thick-slice MRI cases the pass only cost shape (docs/results.md).
//!
//! `auto` does so only when the image is not speckled: when the noise estimate
//! ([`crate::denoise::adapt::estimate_noise`]) of the scalar surface on the file's grid is
//! below [`UPSAMPLE_MAX_SOURCE_NOISE`]. On thick-slice MRI of the MNI152 white-matter map
//! (0.06-0.085, 0.13-0.14 with Gaussian noise of 10 % of the contrast added) the result of both
//! passes is much closer to the truth (docs/results.md, "Cubic upsampling of thick slices");
//! under ultrasound-like speckle (0.17-0.22) the interpolant turns the speckle into smooth
//! bumps on a finer mesh, which the passes keep as shape (MSAE against the truth up to 2.4
//! times worse), so speckled images keep their grid.
//!
//! The surface's estimate depends on the shape: a large smooth one reads low under heavy
//! speckle (a capsule under speckle 0.25 reads 0.11, an ellipsoid 0.26), and upsampled it came
//! out at 1.5-1.8 times windowed sinc's MSAE. So `auto` also asks the image itself
//! ([`crate::volume::image_noise`], the robust spread of the intensities inside over the
//! boundary contrast) and keeps the grid from [`UPSAMPLE_MAX_IMAGE_NOISE`] on, when the image
//! has an interior to read.

use super::{McParams, SurfaceError, SurfaceKind, marching_cubes};
use crate::denoise::adapt::estimate_noise;
use crate::mesh::TriMesh;
use crate::volume::resample::{ResampleError, Upsample, spacing, upsample_cubic};
use crate::volume::threshold::{Segmentation, ThresholdError, ThresholdParams, segment};
use crate::volume::{ImageNoise, Volume};
use serde::Serialize;

/// The noise estimate of the surface on the file's grid (mean edge lengths) below which `auto`
/// upsamples: between thick-slice MRI with Gaussian noise of 10 % of the contrast (0.13-0.144)
/// and simulated ultrasound speckle of 0.25 (0.17-0.22, the real freehand ultrasound sample
/// 0.170).
pub const UPSAMPLE_MAX_SOURCE_NOISE: f64 = 0.155;

/// The image's own noise reading ([`crate::volume::ImageNoise::relative`]) from which `auto`
/// keeps the file's grid: between the images where upsampling helped (thick-slice MRI with
/// Gaussian noise of up to 13 % of the contrast, 0.20-0.215; mesh phantoms under speckle 0.15,
/// 0.22-0.24) and simulated speckle of 0.25 (0.36-0.40), where it did not (docs/results.md,
/// "Speckled images that read smooth").
pub const UPSAMPLE_MAX_IMAGE_NOISE: f64 = 0.3;

/// What the upsampling did, for reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UpsampleSummary {
    /// The stage's `upsample` (`auto` or factors).
    pub mode: Upsample,
    /// The factors per voxel axis (i, j, k) for this volume's spacing.
    pub factors: [usize; 3],
    /// The file's voxel spacing (mm).
    pub spacing_mm: [f64; 3],
    /// `auto`: the noise estimate of the scalar surface on the file's grid (mean edge lengths).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_noise_sigma: Option<f64>,
    /// `auto`: the image's own noise reading on the file's grid (relative to the boundary
    /// contrast), when the segmented region has an interior to read.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_noise: Option<f64>,
    /// Whether the surface was extracted on the upsampled grid (`auto` skips noisy images).
    pub applied: bool,
    /// The spacing of the grid the surface was extracted on (mm).
    pub upsampled_spacing_mm: Option<[f64; 3]>,
    /// That grid's dimensions.
    pub upsampled_dims: Option<[usize; 3]>,
    /// Seconds spent (test, interpolation, segmentation, extraction).
    pub seconds: f64,
}

/// Errors of [`upsampled_surface`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum UpsampleError {
    #[error("upsample: {0}")]
    Resample(#[from] ResampleError),
    #[error("upsample: segmenting the upsampled volume: {0}")]
    Threshold(#[from] ThresholdError),
    #[error("upsample: {0}")]
    Surface(#[from] SurfaceError),
    /// A label threshold: labels are not interpolated.
    #[error(
        "upsample applies to intensity images; a label (`label:` / `labels:`) is not \
         interpolated: remove `upsample` or set it to `none`"
    )]
    Label,
}

/// The surface on the upsampled grid, with its segmentation.
#[derive(Debug, Clone)]
pub struct Upsampled {
    pub mesh: TriMesh,
    pub segmentation: Segmentation,
}

/// Applies `params.upsample` (module docs) to the extraction of `coarse` from `volume` with
/// segmentation `seg` (made by `threshold`). `image_noise` is the image's reading on the file's
/// grid ([`crate::volume::image_noise`] of `volume` and `seg.mask`, `None` when it has no
/// interior to read); only `auto` uses it, so a caller with other factors may pass `None`
/// without reading. Returns the new surface when the grid changed and the summary whenever
/// some axis has a factor above 1.
pub fn upsampled_surface(
    volume: &Volume<f32>,
    seg: &Segmentation,
    threshold: &ThresholdParams,
    coarse: &TriMesh,
    params: &McParams,
    image_noise: Option<&ImageNoise>,
) -> Result<(Option<Upsampled>, Option<UpsampleSummary>), UpsampleError> {
    let factors = params.upsample.factors(volume.voxel_to_world());
    if factors == [1; 3] {
        return Ok((None, None));
    }
    if threshold.label.is_some() {
        return Err(UpsampleError::Label);
    }
    let t = std::time::Instant::now();
    let (lower, upper) = seg.threshold_used;
    let source_noise_sigma = match params.upsample {
        Upsample::Auto => Some(match params.surface {
            SurfaceKind::Scalar => estimate_noise(coarse),
            SurfaceKind::Mask => estimate_noise(&marching_cubes(
                volume,
                &seg.mask,
                lower as f32,
                &McParams {
                    surface: SurfaceKind::Scalar,
                    ..*params
                },
            )?),
        }),
        _ => None,
    };
    let image_noise = match params.upsample {
        Upsample::Auto => image_noise.map(|n| n.relative),
        _ => None,
    };
    let mut summary = UpsampleSummary {
        mode: params.upsample,
        factors,
        spacing_mm: spacing(volume.voxel_to_world()),
        source_noise_sigma,
        image_noise,
        applied: false,
        upsampled_spacing_mm: None,
        upsampled_dims: None,
        seconds: 0.0,
    };
    if source_noise_sigma.is_some_and(|s| s.is_nan() || s >= UPSAMPLE_MAX_SOURCE_NOISE)
        || image_noise.is_some_and(|x| x.is_nan() || x >= UPSAMPLE_MAX_IMAGE_NOISE)
    {
        summary.seconds = t.elapsed().as_secs_f64();
        return Ok((None, Some(summary)));
    }
    let fine = upsample_cubic(volume, factors)?;
    let again = ThresholdParams {
        lower: Some(lower),
        upper,
        label: None,
        otsu: false,
        ..*threshold
    };
    let segmentation = segment(&fine, &again)?;
    let level = match params.surface {
        SurfaceKind::Scalar => lower as f32,
        SurfaceKind::Mask => 0.5,
    };
    let mesh = marching_cubes(&fine, &segmentation.mask, level, params)?;
    summary.applied = true;
    summary.upsampled_spacing_mm = Some(spacing(fine.voxel_to_world()));
    summary.upsampled_dims = Some(fine.dims());
    summary.seconds = t.elapsed().as_secs_f64();
    Ok((Some(Upsampled { mesh, segmentation }), Some(summary)))
}
