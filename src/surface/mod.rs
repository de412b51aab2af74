//! Marching cubes: binary masks and intensity volumes to closed, manifold, outward triangle
//! meshes in world millimetres.
//!
//! # What it computes
//! - [`marching_cubes_mask`]: the iso-surface at 0.5 of a binary mask (the "staircase" surface):
//!   one vertex at the midpoint of every grid edge between an inside and an outside voxel.
//! - [`marching_cubes_scalar`]: the iso-surface of an intensity at `level`, with vertices
//!   interpolated linearly along the grid edges (sub-voxel accurate), optionally restricted to a
//!   support mask.
//! - [`marching_cubes`]: either, chosen by [`McParams::surface`] (the YAML `marching_cubes`
//!   stage).
//! - [`extract`]: threshold, then [`marching_cubes`] (what `medsurf extract` and the Python
//!   package's `extract` run).
//!
//! # Guarantees (for every input, including noise)
//! - Inside is `value > level` (foreground). Faces are wound counter-clockwise seen from outside
//!   (right-hand normals point outward), so [`crate::mesh::signed_volume`] is positive.
//! - Closed (no boundary edge), edge- and vertex-manifold, consistently oriented: one vertex per
//!   crossed grid edge shared by all its triangles (no welding), and a case table that resolves
//!   every ambiguous face the same way in both cubes sharing it (inside corners separated: the
//!   inside is 6-connected, the outside 18-connected) and never triangulates across a cube face
//!   (see [`tables`] for the construction and its argument). Two inside voxels that touch only
//!   along an edge or at a corner give two separate surfaces that share no vertex.
//! - The grid is padded (virtually, without copying) by one voxel of background, so surfaces that
//!   touch the volume border are closed there: in mask mode half a voxel outside the border voxel
//!   centres (the staircase of whole voxels), in scalar mode [`T_MIN`] (0.001) of a voxel outside
//!   them (nothing is known beyond the last sample, so the cap is not extrapolated; the mesh stays
//!   within the sampled extent up to 0.001 voxel).
//! - The mesh is built in voxel index space (voxel `(i, j, k)` at `(i, j, k)`) and mapped through
//!   the volume's voxel -> world affine; when its determinant is negative (a mirror, e.g. LAS
//!   storage) the winding is reversed, so the surface stays outward and its volume positive.
//!   [`Space::Lps`] then negates x and y, a rotation by 180 degrees about z (determinant +1,
//!   no winding change).
//! - Deterministic: the same vertices and faces in the same order for any number of threads
//!   (slabs of z-layers run in parallel and are concatenated in order).
//!
//! # Scalar mode details
//! - Without support, inside is `value > level`; a voxel equal to `level` is outside.
//! - With a support mask, the support decides inside/outside (so the topology is exactly that of
//!   [`marching_cubes_mask`] of the support, closed and manifold), and the intensity places each
//!   vertex: where the edge's two values straddle `level` (one `<= level`, the other `>= level`)
//!   the vertex is at the linear crossing, else (the support disagrees with the intensity there)
//!   at the edge midpoint. With the support `{value > level}` (a plain threshold at `level`) this is exactly the
//!   unrestricted iso-surface; after largest-component selection it keeps only the kept
//!   components' surfaces, and holes filled in the support stay filled.
//! - A vertex is never closer than [`T_MIN`] (1e-3) of an edge to a grid corner: where a voxel
//!   equals `level` exactly the crossing would fall on the corner, and the several vertices on the
//!   edges around that corner would coincide (zero-area triangles). Clamping the crossing fraction
//!   into `[T_MIN, 1 - T_MIN]` nudges them apart by at most 0.001 voxel and does not change the
//!   connectivity. Non-finite crossings (infinite values) fall back to the midpoint; NaN voxels
//!   are outside.
//!
//! # References
//! - W. E. Lorensen, H. E. Cline, "Marching cubes: a high resolution 3D surface construction
//!   algorithm", SIGGRAPH 1987.
//! - P. Bourke, "Polygonising a scalar field", 1994 (case table by C. G. Bloyd): the
//!   separated-inside resolution of ambiguous faces used here.
//! - G. M. Nielson, B. Hamann, "The asymptotic decider: resolving the ambiguity in marching
//!   cubes", IEEE Visualization 1991 (why face ambiguities must be resolved consistently).
//! - Hurtado (2018), thesis chapter 3: marching cubes as the first stage before denoising.

pub mod labels;
pub(crate) mod marching_cubes;
pub mod tables;
pub mod upsample;

use crate::mesh::TriMesh;
use crate::volume::threshold::{
    Segmentation, ThresholdError, ThresholdParams, intensity_range, segment,
};
use crate::volume::{Mask, Volume};
use marching_cubes::{MaskField, ScalarField, march};
use serde::{Deserialize, Serialize};

pub use marching_cubes::T_MIN;

/// Which surface to extract (YAML / CLI: `mask` or `scalar`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum SurfaceKind {
    /// The iso-surface at 0.5 of the binary mask (staircase, vertices at edge midpoints).
    #[default]
    Mask,
    /// The iso-surface of the intensity at the threshold, restricted to the mask.
    Scalar,
}

/// The coordinate frame of the output vertices (YAML / CLI: `ras` or `lps`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// NIfTI world coordinates: x to the Right, y Anterior, z Superior.
    #[default]
    Ras,
    /// DICOM / ITK world coordinates: x to the Left, y Posterior, z Superior (RAS with x and y
    /// negated).
    Lps,
}

impl Space {
    /// `"RAS"` or `"LPS"`, as written in the PLY header comment `SPACE=...`.
    pub fn as_str(self) -> &'static str {
        match self {
            Space::Ras => "RAS",
            Space::Lps => "LPS",
        }
    }
}

/// Parameters of the `marching_cubes` stage.
///
/// YAML: `marching_cubes: { surface: mask|scalar, space: ras|lps, upsample: none|auto|[fx, fy,
/// fz] }`; defaults mask, ras, none.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct McParams {
    /// Mask (staircase) or scalar (sub-voxel) surface; used by [`marching_cubes`].
    pub surface: SurfaceKind,
    /// Output coordinate frame.
    pub space: Space,
    /// Cubic B-spline upsampling of coarse (thick-slice) axes before extraction: `auto` gives
    /// each axis with a spacing at least 1.5 times the finest the factor round(spacing /
    /// finest), when the image is not speckled (the surface's noise estimate on the file's grid
    /// below 0.155); `[fx, fy, fz]` always; `none` never. The stage report's `upsampled` says
    /// what was done. (Applied by [`extract`] and the pipeline stage through
    /// [`upsample::upsampled_surface`]; [`marching_cubes`] itself ignores it.)
    pub upsample: crate::volume::resample::Upsample,
}

/// Errors of surface extraction.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SurfaceError {
    /// The support mask is not on the grid of the intensity volume.
    #[error(
        "the support mask has dims {support:?} but the intensity volume has {volume:?}; \
         build the mask from the same volume"
    )]
    SupportDimsMismatch {
        volume: [usize; 3],
        support: [usize; 3],
    },
    /// The support mask's affine differs from the intensity volume's.
    #[error(
        "the support mask's voxel-to-world affine differs from the intensity volume's; \
         build the mask from the same volume"
    )]
    SupportAffineMismatch,
    /// The iso-level is NaN or infinite.
    #[error("the iso-level {0} is not a finite number")]
    BadLevel(f32),
    /// More vertices than the 31-bit ids of the slab assembly can address.
    #[error("the surface would have {0} vertices, more than 2^31; crop or downsample the volume")]
    TooManyVertices(usize),
}

/// The iso-surface at 0.5 of a binary mask (non-zero = inside), in world mm (or LPS).
///
/// # Parameters
/// - `mask`: the segmentation; its affine places the surface in the world.
/// - `params`: only `space` is used here (`surface` selects the mode in [`marching_cubes`]).
///
/// Every vertex is the midpoint of a grid edge; the result is closed, manifold, outward and
/// deterministic (see the module documentation). Empty mask: empty mesh.
///
/// Volume bias: the surface cuts the convex voxel corners and edges (and fills concave ones), so
/// on convex shapes it encloses a little less than the voxel count times the voxel volume: 0.27 %
/// less on a voxelised ball of radius 14 voxels, and within 1 % of the ball's analytic volume
/// (tests/surface.rs).
pub fn marching_cubes_mask(mask: &Mask, params: &McParams) -> Result<TriMesh, SurfaceError> {
    let field = MaskField { data: mask.data() };
    march(&field, mask.dims(), mask.voxel_to_world(), params.space)
}

/// The iso-surface of `volume` at `level`, with sub-voxel vertices, in world mm (or LPS).
///
/// # Parameters
/// - `volume`: the intensities; its affine places the surface in the world.
/// - `level`: the iso-value; inside is `value > level`.
/// - `support`: optional mask on the same grid that decides inside/outside (see the module
///   documentation, "Scalar mode details"); `None` = the plain iso-surface.
/// - `params`: only `space` is used here.
///
/// Errors: non-finite `level`; a support of other dims or affine.
pub fn marching_cubes_scalar(
    volume: &Volume<f32>,
    level: f32,
    support: Option<&Mask>,
    params: &McParams,
) -> Result<TriMesh, SurfaceError> {
    if !level.is_finite() {
        return Err(SurfaceError::BadLevel(level));
    }
    if let Some(s) = support {
        if s.dims() != volume.dims() {
            return Err(SurfaceError::SupportDimsMismatch {
                volume: volume.dims(),
                support: s.dims(),
            });
        }
        let (a, b) = (s.voxel_to_world(), volume.voxel_to_world());
        let scale = b.abs().max().max(1.0);
        if (a - b).abs().max() > 1e-9 * scale {
            return Err(SurfaceError::SupportAffineMismatch);
        }
    }
    let field = ScalarField {
        data: volume.data(),
        support: support.map(|s| s.data()),
        level,
    };
    march(&field, volume.dims(), volume.voxel_to_world(), params.space)
}

/// The surface chosen by `params.surface`: [`marching_cubes_mask`] of `mask`, or
/// [`marching_cubes_scalar`] of `volume` at `level` with `mask` as support.
pub fn marching_cubes(
    volume: &Volume<f32>,
    mask: &Mask,
    level: f32,
    params: &McParams,
) -> Result<TriMesh, SurfaceError> {
    match params.surface {
        SurfaceKind::Mask => marching_cubes_mask(mask, params),
        SurfaceKind::Scalar => marching_cubes_scalar(volume, level, Some(mask), params),
    }
}

/// A segmentation and the surface extracted from it: what `medsurf extract` computes.
#[derive(Debug, Clone)]
pub struct Extraction {
    /// The mask and its counts.
    pub segmentation: Segmentation,
    /// Iso-level of the scalar surface (the lower threshold bound); `None` for the mask surface.
    pub level: Option<f32>,
    /// The closed, outward surface in world mm (or LPS).
    pub mesh: TriMesh,
    /// Wall time of the segmentation, seconds.
    pub segment_seconds: f64,
    /// Wall time of marching cubes (with `upsample`, of both extractions and the upsampling),
    /// seconds.
    pub surface_seconds: f64,
    /// What `params.upsample` did ([`upsample::upsampled_surface`]); `segmentation` and `mesh`
    /// are then those of the upsampled grid.
    pub upsampled: Option<upsample::UpsampleSummary>,
}

/// Errors of [`extract`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ExtractError {
    /// Invalid threshold parameters (or Otsu on a constant volume).
    #[error(transparent)]
    Threshold(#[from] ThresholdError),
    /// A scalar surface of a label map.
    #[error(
        "a scalar surface needs an intensity threshold (`lower` or `otsu`); a label map has no \
         intensity to interpolate, use the mask surface"
    )]
    ScalarOfLabel,
    /// No voxel passes the threshold.
    #[error("no voxel passes the threshold {bounds}: {range}; choose another threshold")]
    EmptySegmentation {
        /// The bounds applied, e.g. `>= 50` or `[49.5, 50.5]`.
        bounds: String,
        /// The intensity range, e.g. `the intensities range from 0 to 100`.
        range: String,
    },
    /// Marching cubes failed.
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    /// The upsampling failed (a label threshold, a grid too large).
    #[error(transparent)]
    Upsample(#[from] upsample::UpsampleError),
}

/// Segments `volume` by `threshold` and extracts the surface `params` asks for; the scalar
/// surface is the iso-surface at the lower threshold bound, restricted to the mask.
///
/// Errors: invalid threshold parameters, a scalar surface of a label, an empty segmentation
/// (the message gives the intensity range), a marching cubes error.
pub fn extract(
    volume: &Volume<f32>,
    threshold: &ThresholdParams,
    params: &McParams,
) -> Result<Extraction, ExtractError> {
    threshold.validate()?;
    if params.surface == SurfaceKind::Scalar && threshold.label.is_some() {
        return Err(ExtractError::ScalarOfLabel);
    }
    let t = std::time::Instant::now();
    let segmentation = segment(volume, threshold)?;
    let segment_seconds = t.elapsed().as_secs_f64();
    if segmentation.voxels == 0 {
        let range = match intensity_range(volume) {
            Some((lo, hi)) => format!("the intensities range from {lo} to {hi}"),
            None => "the volume has no finite intensity".into(),
        };
        let bounds = match segmentation.threshold_used {
            (lo, Some(hi)) => format!("[{lo}, {hi}]"),
            (lo, None) => format!(">= {lo}"),
        };
        return Err(ExtractError::EmptySegmentation { bounds, range });
    }
    let level = match params.surface {
        SurfaceKind::Scalar => Some(segmentation.threshold_used.0 as f32),
        SurfaceKind::Mask => None,
    };
    let t = std::time::Instant::now();
    let mesh = marching_cubes(volume, &segmentation.mask, level.unwrap_or(0.5), params)?;
    let image_noise = (params.upsample == crate::volume::Upsample::Auto)
        .then(|| crate::volume::image_noise(volume, &segmentation.mask))
        .flatten();
    let (up, upsampled) = upsample::upsampled_surface(
        volume,
        &segmentation,
        threshold,
        &mesh,
        params,
        image_noise.as_ref(),
    )?;
    let (segmentation, mesh) = match up {
        Some(u) => (u.segmentation, u.mesh),
        None => (segmentation, mesh),
    };
    Ok(Extraction {
        segmentation,
        level,
        mesh,
        segment_seconds,
        surface_seconds: t.elapsed().as_secs_f64(),
        upsampled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Topology, signed_volume};
    use nalgebra::Matrix4;

    fn mask(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> bool) -> Mask {
        let mut d = Vec::with_capacity(dims.iter().product());
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    d.push(f(i, j, k) as u8);
                }
            }
        }
        Volume::new(dims, d, Matrix4::identity()).unwrap()
    }

    #[test]
    fn single_voxel_is_an_octahedron() {
        let m = mask([1, 1, 1], |_, _, _| true);
        let s = marching_cubes_mask(&m, &McParams::default()).unwrap();
        assert_eq!(s.n_vertices(), 6);
        assert_eq!(s.n_faces(), 8);
        let r = Topology::build(&s).validate(&s);
        assert!(r.is_watertight(), "{r:?}");
        // Octahedron with half-diagonals 0.5: volume 4/3 * 0.5^3.
        assert!((signed_volume(&s) - 4.0 / 3.0 * 0.125).abs() < 1e-12);
    }

    #[test]
    fn params_serde() {
        let p: McParams = serde_json::from_str(r#"{"surface":"scalar","space":"lps"}"#).unwrap();
        assert_eq!(p.surface, SurfaceKind::Scalar);
        assert_eq!(p.space, Space::Lps);
        let d: McParams = serde_json::from_str("{}").unwrap();
        assert_eq!(d, McParams::default());
        assert!(serde_json::from_str::<McParams>(r#"{"surfce":"mask"}"#).is_err());
        assert!(serde_json::from_str::<McParams>(r#"{"surface":"Mask"}"#).is_err());
    }

    #[test]
    fn support_checks() {
        let v = Volume::new([2, 2, 2], vec![1.0f32; 8], Matrix4::identity()).unwrap();
        let s = mask([2, 2, 1], |_, _, _| true);
        assert!(matches!(
            marching_cubes_scalar(&v, 0.5, Some(&s), &McParams::default()),
            Err(SurfaceError::SupportDimsMismatch { .. })
        ));
        assert!(matches!(
            marching_cubes_scalar(&v, f32::NAN, None, &McParams::default()),
            Err(SurfaceError::BadLevel(_))
        ));
        let mut m2 = *v.voxel_to_world();
        m2[(0, 3)] = 1.0;
        let s2 = mask([2, 2, 2], |_, _, _| true);
        let mut moved = s2.clone();
        moved.set_voxel_to_world(m2).unwrap();
        assert_eq!(
            marching_cubes_scalar(&v, 0.5, Some(&moved), &McParams::default()),
            Err(SurfaceError::SupportAffineMismatch)
        );
        assert!(marching_cubes_scalar(&v, 0.5, Some(&s2), &McParams::default()).is_ok());
    }
}
