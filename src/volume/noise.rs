//! How clean an image is inside a segmentation: whether its scalar surface is the image's own
//! smooth interpolant, with nothing to remove.
//!
//! The measure is the spread of the intensities' first differences between neighbouring voxels
//! of the region's interior (the voxels at least two voxels, in city-block distance, inside its
//! edge): their median absolute value, times 1.4826 (a Gaussian's median absolute deviation
//! inverted) over `sqrt(2)`, is the noise's standard deviation for white noise, and bounds it
//! from above otherwise. It counts texture as noise: an image with anatomy inside the region
//! (a T1 brain's grey and white matter) is not clean by it, nor is speckle, white or blurred.
//! Higher-order filters (Immerkær's 1996 mask, the 3D product of second differences) were tried
//! first: they pass smooth texture and blurred speckle alike, and read a blurred speckle of 0.5
//! (0.019) nearly as clean as the MNI152 white-matter map (up to 0.010).
//! [`ImageNoise::relative`] divides the spread by the contrast at the boundary: the median
//! intensity of the region's voxels within two voxels of its edge minus that of the
//! background's voxels within two voxels of it. [`ImageNoise::ramp_share`] is the share of
//! those voxels within the middle 80 % of the contrast: a binary or label image has none, and
//! its scalar surface is its mask's, terraces and all.
//!
//! What it reads (docs/results.md, "Clean images"): the MNI152 white-matter probability map at
//! 2 and 3 mm 0.002-0.007; simulated acquisitions without speckle 0.0000-0.008; with a speckle
//! of 0.1 blurred by 0.75 voxels 0.024-0.037, white 0.05 0.073; the MNI152 T1 template 0.034;
//! the bundled ultrasound samples 0.074 and 0.148.

use super::{Mask, Volume};

/// Below this [`ImageNoise::relative`], an image is clean (module docs): twice what the
/// white-matter map reads, half what a blurred speckle of 0.1 reads.
pub const CLEAN_IMAGE_NOISE: f64 = 0.012;

/// At least this [`ImageNoise::ramp_share`] for a clean image (module docs).
pub const MIN_RAMP_SHARE: f64 = 0.1;

/// Median absolute deviation of a standard Gaussian, inverted.
const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// At most this many voxels are visited (every `k`-th one in storage order beyond it).
const MAX_VISITS: usize = 1_000_000;

/// How clean an image is (module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImageNoise {
    /// The noise's standard deviation, in intensity units.
    pub sigma: f64,
    /// The boundary contrast, in intensity units (positive).
    pub contrast: f64,
    /// `sigma / contrast`.
    pub relative: f64,
    /// The share of the voxels next to the boundary with intensities in the middle 80 % of
    /// the contrast.
    pub ramp_share: f64,
    /// Interior voxels the noise was measured on.
    pub samples: usize,
}

impl ImageNoise {
    /// Whether the image reads as clean ([`CLEAN_IMAGE_NOISE`]).
    pub fn is_clean(&self) -> bool {
        self.relative < CLEAN_IMAGE_NOISE && self.ramp_share >= MIN_RAMP_SHARE
    }
}

/// How clean `image` is inside `mask` (same grid; module docs). `None` when the region has no
/// voxel two voxels inside its edge and the grid's, or no background next to it, or no
/// contrast.
pub fn image_noise(image: &Volume<f32>, mask: &Mask) -> Option<ImageNoise> {
    let [nx, ny, nz] = image.dims();
    if mask.dims() != [nx, ny, nz] || nx < 5 || ny < 5 || nz < 5 {
        return None;
    }
    let (d, m) = (image.data(), mask.data());
    let (sy, sz) = (nx as isize, (nx * ny) as isize);
    // The city-block ball of radius 2, without its centre.
    let mut ball = Vec::with_capacity(24);
    for dz in -2isize..=2 {
        for dy in -2isize..=2 {
            for dx in -2isize..=2 {
                let r = dx.abs() + dy.abs() + dz.abs();
                if r > 0 && r <= 2 {
                    ball.push(dx + sy * dy + sz * dz);
                }
            }
        }
    }
    let step = (nx * ny * nz).div_ceil(MAX_VISITS).max(1);
    let (mut responses, mut inside, mut outside) = (Vec::new(), Vec::new(), Vec::new());
    let interior = |i: usize, j: usize, k: usize| {
        i >= 2 && j >= 2 && k >= 2 && i + 2 < nx && j + 2 < ny && k + 2 < nz
    };
    for l in (0..nx * ny * nz).step_by(step) {
        let (i, j, k) = (l % nx, (l / nx) % ny, l / (nx * ny));
        if !interior(i, j, k) {
            continue;
        }
        let me = m[l] != 0;
        let same = ball
            .iter()
            .filter(|&&o| (m[(l as isize + o) as usize] != 0) == me)
            .count();
        match (me, same == ball.len()) {
            (true, true) => {
                for o in [1, sy, sz] {
                    let next = d[(l as isize + o) as usize];
                    responses.push((f64::from(next) - f64::from(d[l])).abs());
                }
            }
            (true, false) => inside.push(d[l]),
            (false, false) => outside.push(d[l]),
            (false, true) => {}
        }
    }
    let samples = responses.len() / 3;
    let sigma = MAD_TO_SIGMA * median(&responses)? / std::f64::consts::SQRT_2;
    let near = inside.len() + outside.len();
    let (lo, hi) = (median(&inside)?, median(&outside)?);
    let (lo, hi) = (lo.min(hi), lo.max(hi));
    let contrast = hi - lo;
    if !(contrast > 0.0 && sigma.is_finite()) {
        return None;
    }
    let (a, b) = (lo + 0.1 * contrast, hi - 0.1 * contrast);
    let ramp = inside
        .iter()
        .chain(&outside)
        .filter(|&&x| f64::from(x) > a && f64::from(x) < b)
        .count();
    Some(ImageNoise {
        sigma,
        contrast,
        relative: sigma / contrast,
        ramp_share: ramp as f64 / near as f64,
        samples,
    })
}

/// The median of finite values (NaN ones are dropped); `None` when there are none.
fn median<T: Into<f64> + Copy>(v: &[T]) -> Option<f64> {
    let mut x: Vec<f64> = v
        .iter()
        .map(|&x| x.into())
        .filter(|x| x.is_finite())
        .collect();
    if x.is_empty() {
        return None;
    }
    let h = x.len() / 2;
    let (_, mid, _) = x.select_nth_unstable_by(h, f64::total_cmp);
    Some(*mid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::phantom::{PhantomParams, PhantomShape, phantom};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn ellipsoid(speckle: f64) -> crate::volume::Phantom {
        phantom(&PhantomParams {
            shape: PhantomShape::Ellipsoid,
            dims: [48, 48, 40],
            spacing: [1.0, 1.0, 1.0],
            speckle,
            blur: 0.75,
            seed: 5,
        })
        .unwrap()
    }

    fn mask_of(v: &Volume<f32>, level: f32) -> Mask {
        v.with_data(v.data().iter().map(|&x| u8::from(x >= level)).collect())
            .unwrap()
    }

    #[test]
    fn a_clean_image_reads_clean_and_added_noise_reads_as_added() {
        let clean = ellipsoid(0.0).volume;
        let mask = mask_of(&clean, 50.0);
        let n = image_noise(&clean, &mask).unwrap();
        assert!(n.is_clean() && n.relative < 0.002, "{n:?}");
        assert!(n.contrast > 40.0 && n.contrast < 100.0, "{n:?}");
        assert!(n.ramp_share > 0.3, "{n:?}");
        // Gaussian noise of 5 % of the contrast.
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let g = Normal::new(0.0, 0.05 * n.contrast).unwrap();
        let noisy = clean
            .with_data(
                clean
                    .data()
                    .iter()
                    .map(|&x| x + g.sample(&mut rng) as f32)
                    .collect(),
            )
            .unwrap();
        let m = image_noise(&noisy, &mask).unwrap();
        assert!(!m.is_clean(), "{m:?}");
        assert!((m.relative / 0.05 - 1.0).abs() < 0.15, "{m:?}");
        // A binary image of the same region: flat inside, but no partial-volume ramp.
        let binary = clean
            .with_data(mask.data().iter().map(|&x| f32::from(x) * 100.0).collect())
            .unwrap();
        let b = image_noise(&binary, &mask).unwrap();
        assert!(
            b.relative == 0.0 && b.ramp_share == 0.0 && !b.is_clean(),
            "{b:?}"
        );
    }

    #[test]
    fn blurred_speckle_reads_noisy() {
        // The phantom blurs after the speckle, as an ultrasound probe's point spread does.
        let v = ellipsoid(0.1).volume;
        let n = image_noise(&v, &mask_of(&v, 50.0)).unwrap();
        assert!(n.relative > 1.5 * CLEAN_IMAGE_NOISE, "{n:?}");
    }

    #[test]
    fn no_interior_gives_none() {
        let v = ellipsoid(0.0).volume;
        let empty = v.with_data(vec![0u8; v.len()]).unwrap();
        assert_eq!(image_noise(&v, &empty), None);
        let full = v.with_data(vec![1u8; v.len()]).unwrap();
        assert_eq!(image_noise(&v, &full), None);
    }
}
