//! Image volumes in physical space: a 3D array plus the affine that maps voxel indices to
//! world millimetres (RAS), as nibabel and SimpleITK model images.
//!
//! Files: [`read_volume`] reads NIfTI-1/2, MetaImage, NRRD and DICOM series (format detected
//! from the content), each into the same [`LoadedVolume`].
//!
//! Linear index: voxel `(i, j, k)` of a volume with dims `(nx, ny, nz)` is
//! `data[i + nx * (j + ny * k)]` (x varies fastest, as NIfTI stores it). The affine maps the
//! voxel centre `(i, j, k)` to world coordinates.

pub mod dicom;
pub mod mesh_phantom;
pub mod metaimage;
pub mod nifti;
pub mod nifti_write;
pub mod noise;
pub mod nrrd;
pub mod phantom;
mod rawdata;
pub mod read;
pub mod resample;
pub mod threshold;

pub use dicom::{DicomError, DicomSeriesInfo, load_dicom};
pub use mesh_phantom::{MeshPhantom, MeshPhantomError, MeshPhantomParams, phantom_from_mesh};
pub use metaimage::{MetaImageError, load_metaimage};
pub use nifti::{
    AffineSource, HeaderSummary, LoadParams, LoadedVolume, NiftiError, XformChoice, load_nifti,
};
pub use nifti_write::{NiftiWriteError, WriteOptions, write_nifti};
pub use noise::{CLEAN_IMAGE_NOISE, ImageNoise, image_noise};
pub use nrrd::{NrrdError, load_nrrd};
pub use phantom::{Phantom, PhantomError, PhantomParams, PhantomShape, phantom};
pub use rawdata::PayloadError;
pub use read::{VolumeFormat, VolumeReadError, detect_format, read_volume};
pub use resample::{ResampleError, Upsample, upsample_cubic};
pub use threshold::{
    Segmentation, ThresholdError, ThresholdParams, intensity_range, otsu_threshold, segment,
};

use nalgebra::{Matrix4, Point3};

/// A 3D scalar volume with its voxel -> world affine.
#[derive(Debug, Clone, PartialEq)]
pub struct Volume<T> {
    dims: [usize; 3],
    data: Vec<T>,
    voxel_to_world: Matrix4<f64>,
}

/// A binary segmentation: 0 = background, 1 = foreground.
pub type Mask = Volume<u8>;

/// Errors constructing a volume from raw parts.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum VolumeError {
    /// The data length does not match the dimensions.
    #[error("volume data has {len} values but dims {dims:?} need {expected}")]
    SizeMismatch {
        dims: [usize; 3],
        len: usize,
        expected: usize,
    },
    /// The affine is singular or not finite, so voxels cannot be placed in the world.
    #[error("the voxel-to-world affine is singular or not finite")]
    BadAffine,
}

impl<T> Volume<T> {
    /// Builds a volume; `data.len()` must equal `nx * ny * nz` and the affine must be finite and
    /// invertible.
    pub fn new(
        dims: [usize; 3],
        data: Vec<T>,
        voxel_to_world: Matrix4<f64>,
    ) -> Result<Self, VolumeError> {
        let expected = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if expected != Some(data.len()) {
            return Err(VolumeError::SizeMismatch {
                dims,
                len: data.len(),
                expected: expected.unwrap_or(usize::MAX),
            });
        }
        let lin = voxel_to_world.fixed_view::<3, 3>(0, 0).determinant();
        if !voxel_to_world.iter().all(|x| x.is_finite()) || lin == 0.0 || !lin.is_finite() {
            return Err(VolumeError::BadAffine);
        }
        Ok(Volume {
            dims,
            data,
            voxel_to_world,
        })
    }

    /// Grid dimensions `(nx, ny, nz)`.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The voxel values, `data[i + nx * (j + ny * k)]`.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// Mutable voxel values.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the volume, returning its values.
    pub fn into_data(self) -> Vec<T> {
        self.data
    }

    /// The voxel -> world (mm) affine.
    pub fn voxel_to_world(&self) -> &Matrix4<f64> {
        &self.voxel_to_world
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the volume has no voxel.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Linear index of voxel `(i, j, k)`.
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// Value at voxel `(i, j, k)`.
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> &T {
        &self.data[self.index(i, j, k)]
    }

    /// World position of the voxel centre `(i, j, k)` (fractional indices allowed).
    pub fn voxel_to_world_point(&self, ijk: Point3<f64>) -> Point3<f64> {
        self.voxel_to_world.transform_point(&ijk)
    }

    /// Volume of one voxel in mm^3: |det| of the affine's linear part.
    pub fn voxel_volume(&self) -> f64 {
        self.voxel_to_world
            .fixed_view::<3, 3>(0, 0)
            .determinant()
            .abs()
    }

    /// A volume of the same grid and affine with other values.
    pub fn with_data<U>(&self, data: Vec<U>) -> Result<Volume<U>, VolumeError> {
        Volume::new(self.dims, data, self.voxel_to_world)
    }

    /// Replaces the affine (for example to re-orient a mask); it must be finite and invertible.
    pub fn set_voxel_to_world(&mut self, m: Matrix4<f64>) -> Result<(), VolumeError> {
        let lin = m.fixed_view::<3, 3>(0, 0).determinant();
        if !m.iter().all(|x| x.is_finite()) || lin == 0.0 || !lin.is_finite() {
            return Err(VolumeError::BadAffine);
        }
        self.voxel_to_world = m;
        Ok(())
    }
}

/// The top three rows of an affine, for error messages.
pub(crate) fn affine_text(affine: &Matrix4<f64>) -> String {
    format!(
        "{:?}",
        [0, 1, 2].map(|i| [0, 1, 2, 3].map(|j| affine[(i, j)]))
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_checks() {
        let v = Volume::new(
            [2, 3, 4],
            (0..24).collect::<Vec<u32>>(),
            Matrix4::identity(),
        )
        .unwrap();
        assert_eq!(*v.get(1, 2, 3), 1 + 2 * (2 + 3 * 3));
        assert!(Volume::new([2, 3, 4], vec![0u8; 23], Matrix4::identity()).is_err());
        assert_eq!(
            Volume::new([1, 1, 1], vec![0u8], Matrix4::zeros()),
            Err(VolumeError::BadAffine)
        );
        let s = Matrix4::new_nonuniform_scaling(&nalgebra::Vector3::new(-0.5, 0.5, 2.0));
        assert!((Volume::new([1, 1, 1], vec![0u8], s).unwrap().voxel_volume() - 0.5).abs() < 1e-15);
    }
}
