//! Synthetic volumes of analytic shapes with a known surface, for testing the whole pipeline.
//!
//! # What it computes
//! [`phantom`] samples a smooth inside/outside field of an analytic shape on a grid:
//!
//! `I(p) = 100 * clamp(0.5 - d(p) / w, 0, 1)`
//!
//! where `d` is the signed distance to the surface (negative inside) and `w = 2 * max(spacing)`
//! mm is the width of the linear ramp (at least two voxels along every axis). So the iso-value
//! **50** is exactly the analytic surface, the inside is 100 and the outside 0. Then, in order:
//! * **speckle** (`speckle > 0`): every voxel is multiplied by an independent Gamma variate of
//!   mean 1 and standard deviation `speckle` (shape `1/speckle^2`, scale `speckle^2`), as a
//!   multiplicative ultrasound-like noise;
//! * **blur** (`blur > 0`): a separable Gaussian of standard deviation `blur` voxels along each
//!   axis (kernel radius `ceil(3 blur)`, normalised, edges clamped). Blurring after the speckle
//!   makes the noise spatially correlated. It moves the iso-surface inwards by about
//!   `sigma^2 (k1 + k2) / 2` (sigma in mm, k the principal curvatures), which is small for the
//!   default radii.
//!
//! **Frame.** The affine is `diag(spacing)` with origin `-(dims - 1) / 2 * spacing`, so the
//! centre of the grid is the world origin, and every shape is centred there. With
//! `L = dims * spacing` the extent (mm) per axis and `m = min(L)`:
//!
//! | shape | surface |
//! |---|---|
//! | `sphere` | radius `0.3 m` |
//! | `ellipsoid` | semi-axes `(0.36 m, 0.28 m, 0.2 m)` along x, y, z |
//! | `torus` | around z, tube centre radius `0.25 m`, tube radius `0.1 m` |
//! | `two-spheres` | radius `0.15 m` each, centres `(+-0.22 L_x, 0, 0)` (gap at least `0.14 m`) |
//!
//! The ellipsoid uses the first-order distance `k0 (k0 - 1) / k1` (`k0 = |p / a|`,
//! `k1 = |p / a^2|`), exact on the surface, so its iso-50 surface is exact too.
//!
//! The **truth** mesh is the same analytic surface, finely tessellated, in the same world frame:
//! icospheres of level 5 (20,480 faces per sphere), a level-5 ellipsoid, a 256 x 96 torus.
//!
//! The random stream is ChaCha8 seeded with `seed`, one stream per z slice, so the output is the
//! same for any thread count.

use super::Volume;
use crate::mesh::TriMesh;
use crate::mesh::shapes::{ellipsoid, icosphere, torus};
use nalgebra::{Matrix4, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The analytic shape of a phantom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PhantomShape {
    /// A sphere of radius `0.3 min(L)`.
    Sphere,
    /// An ellipsoid with semi-axes `(0.36, 0.28, 0.2) min(L)`.
    Ellipsoid,
    /// A torus around z, radii `0.25 min(L)` and `0.1 min(L)` (genus 1).
    Torus,
    /// Two disjoint spheres of radius `0.15 min(L)` on the x axis (two components).
    TwoSpheres,
    /// A thin wire: a torus around z, radii `0.3 min(L)` and `0.04 min(L)` (genus 1), about one
    /// voxel thick at thick-slice spacings.
    Wire,
}

impl PhantomShape {
    /// The names accepted by [`std::str::FromStr`] (and the CLI).
    pub const NAMES: [&'static str; 5] = ["sphere", "ellipsoid", "torus", "two-spheres", "wire"];
}

impl std::str::FromStr for PhantomShape {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sphere" => Ok(Self::Sphere),
            "ellipsoid" => Ok(Self::Ellipsoid),
            "torus" => Ok(Self::Torus),
            "two-spheres" => Ok(Self::TwoSpheres),
            "wire" => Ok(Self::Wire),
            _ => Err(format!(
                "unknown phantom shape {s:?}; expected one of {}",
                Self::NAMES.join(", ")
            )),
        }
    }
}

impl std::fmt::Display for PhantomShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = match self {
            Self::Sphere => 0,
            Self::Ellipsoid => 1,
            Self::Torus => 2,
            Self::TwoSpheres => 3,
            Self::Wire => 4,
        };
        f.write_str(Self::NAMES[i])
    }
}

/// Parameters of [`phantom`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhantomParams {
    /// The shape.
    pub shape: PhantomShape,
    /// Grid `(nx, ny, nz)`, each 16..=1024, at most 2^28 voxels.
    pub dims: [usize; 3],
    /// Voxel size in mm, each finite and > 0.
    pub spacing: [f64; 3],
    /// Standard deviation of the multiplicative Gamma noise (0 = none), in [0, 10].
    #[serde(default)]
    pub speckle: f64,
    /// Gaussian blur sigma in voxels (0 = none), in [0, 16].
    #[serde(default)]
    pub blur: f64,
    /// Seed of the noise.
    #[serde(default)]
    pub seed: u64,
}

impl Default for PhantomParams {
    fn default() -> Self {
        PhantomParams {
            shape: PhantomShape::Sphere,
            dims: [64, 64, 64],
            spacing: [1.0; 3],
            speckle: 0.0,
            blur: 0.0,
            seed: 0,
        }
    }
}

/// A phantom volume and its ground-truth surface.
#[derive(Debug, Clone)]
pub struct Phantom {
    /// Intensities 0 (outside) .. 100 (inside), iso-value 50 on the surface.
    pub volume: Volume<f32>,
    /// The analytic surface, closed and outward, in the world frame of `volume`.
    pub truth: TriMesh,
    /// The volume enclosed by the analytic surface, mm^3 (`4/3 pi r^3`, `4/3 pi a b c`,
    /// `2 pi^2 R r^2`).
    pub analytic_volume: f64,
}

/// Errors of [`phantom`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum PhantomError {
    /// A parameter is out of its range.
    #[error("phantom: {0}")]
    Param(String),
}

fn validate(p: &PhantomParams) -> Result<(), PhantomError> {
    let bad = |s: String| Err(PhantomError::Param(s));
    if p.dims.iter().any(|&d| !(16..=1024).contains(&d)) {
        return bad(format!("dims {:?}: each must be in 16..=1024", p.dims));
    }
    if p.dims.iter().product::<usize>() > 1 << 28 {
        return bad(format!("dims {:?}: more than 2^28 voxels", p.dims));
    }
    if p.spacing.iter().any(|&s| !s.is_finite() || s <= 0.0) {
        return bad(format!(
            "spacing {:?}: each must be finite and > 0",
            p.spacing
        ));
    }
    if !(0.0..=10.0).contains(&p.speckle) {
        return bad(format!("speckle {} must be in [0, 10]", p.speckle));
    }
    if !(0.0..=16.0).contains(&p.blur) {
        return bad(format!("blur {} must be in [0, 16] voxels", p.blur));
    }
    Ok(())
}

/// The analytic description: signed distance, truth mesh, volume.
enum Geometry {
    Sphere {
        c: [Vector3<f64>; 2],
        n: usize,
        r: f64,
    },
    Ellipsoid {
        a: Vector3<f64>,
    },
    Torus {
        big: f64,
        small: f64,
    },
}

impl Geometry {
    fn new(p: &PhantomParams) -> Geometry {
        let l = [0, 1, 2].map(|a| p.dims[a] as f64 * p.spacing[a]);
        let m = l[0].min(l[1]).min(l[2]);
        match p.shape {
            PhantomShape::Sphere => Geometry::Sphere {
                c: [Vector3::zeros(); 2],
                n: 1,
                r: 0.3 * m,
            },
            PhantomShape::TwoSpheres => Geometry::Sphere {
                c: [
                    Vector3::new(-0.22 * l[0], 0.0, 0.0),
                    Vector3::new(0.22 * l[0], 0.0, 0.0),
                ],
                n: 2,
                r: 0.15 * m,
            },
            PhantomShape::Ellipsoid => Geometry::Ellipsoid {
                a: Vector3::new(0.36 * m, 0.28 * m, 0.2 * m),
            },
            PhantomShape::Torus => Geometry::Torus {
                big: 0.25 * m,
                small: 0.1 * m,
            },
            PhantomShape::Wire => Geometry::Torus {
                big: 0.3 * m,
                small: 0.04 * m,
            },
        }
    }

    #[inline]
    fn distance(&self, q: Vector3<f64>) -> f64 {
        match self {
            Geometry::Sphere { c, n, r } => c[..*n]
                .iter()
                .map(|c| (q - c).norm() - r)
                .fold(f64::INFINITY, f64::min),
            Geometry::Ellipsoid { a } => {
                let k0 = q.component_div(a).norm();
                let k1 = q.component_div(&a.component_mul(a)).norm();
                if k1 == 0.0 {
                    -a.min()
                } else {
                    k0 * (k0 - 1.0) / k1
                }
            }
            Geometry::Torus { big, small } => {
                let rho = (q.x * q.x + q.y * q.y).sqrt() - big;
                (rho * rho + q.z * q.z).sqrt() - small
            }
        }
    }

    fn truth(&self) -> TriMesh {
        match self {
            Geometry::Sphere { c, n, r } => {
                let mut positions = Vec::new();
                let mut faces = Vec::new();
                for c in &c[..*n] {
                    let s = icosphere(5, *r);
                    let off = positions.len() as u32;
                    positions.extend(s.positions().iter().map(|p| p + c));
                    faces.extend(s.faces().iter().map(|f| f.map(|i| i + off)));
                }
                TriMesh::new(positions, faces).expect("valid indices and finite positions")
            }
            Geometry::Ellipsoid { a } => ellipsoid(5, [a.x, a.y, a.z]),
            Geometry::Torus { big, small } => torus(*big, *small, 256, 96),
        }
    }

    fn volume(&self) -> f64 {
        match self {
            Geometry::Sphere { n, r, .. } => *n as f64 * 4.0 / 3.0 * PI * r.powi(3),
            Geometry::Ellipsoid { a } => 4.0 / 3.0 * PI * a.x * a.y * a.z,
            Geometry::Torus { big, small } => 2.0 * PI * PI * big * small * small,
        }
    }
}

/// The voxel -> world affine of a phantom grid: `diag(spacing)`, grid centre at the origin.
pub fn phantom_affine(dims: [usize; 3], spacing: [f64; 3]) -> Matrix4<f64> {
    let mut m = Matrix4::from_diagonal(&nalgebra::Vector4::new(
        spacing[0], spacing[1], spacing[2], 1.0,
    ));
    for a in 0..3 {
        m[(a, 3)] = -(dims[a] as f64 - 1.0) / 2.0 * spacing[a];
    }
    m
}

/// Builds a phantom (see the module documentation).
///
/// # Errors
/// [`PhantomError::Param`] for dims outside 16..=1024 (or more than 2^28 voxels), spacing not
/// finite and positive, speckle outside [0, 10], blur outside [0, 16].
pub fn phantom(p: &PhantomParams) -> Result<Phantom, PhantomError> {
    validate(p)?;
    let geo = Geometry::new(p);
    let [nx, ny, nz] = p.dims;
    let affine = phantom_affine(p.dims, p.spacing);
    let w = 2.0 * p.spacing.iter().fold(0.0f64, |a, &b| a.max(b));
    let origin = Vector3::new(affine[(0, 3)], affine[(1, 3)], affine[(2, 3)]);
    let s = p.spacing;
    let speckle = Speckle::new(p.speckle, p.seed);
    let mut data = vec![0f32; nx * ny * nz];
    data.par_chunks_mut(nx * ny)
        .enumerate()
        .for_each(|(k, slice)| {
            let mut rng = speckle.map(|s| s.slice_rng(k));
            for j in 0..ny {
                for i in 0..nx {
                    let q =
                        origin + Vector3::new(i as f64 * s[0], j as f64 * s[1], k as f64 * s[2]);
                    let d = geo.distance(q);
                    let mut v = 100.0 * (0.5 - d / w).clamp(0.0, 1.0);
                    if let (Some(s), Some(r)) = (&speckle, rng.as_mut()) {
                        v *= s.sample(r);
                    }
                    slice[i + nx * j] = v as f32;
                }
            }
        });
    if p.blur > 0.0 {
        gaussian_blur(&mut data, p.dims, p.blur);
    }
    let volume = Volume::new(p.dims, data, affine).expect("dims and affine are valid");
    Ok(Phantom {
        volume,
        truth: geo.truth(),
        analytic_volume: geo.volume(),
    })
}

/// Multiplicative speckle: independent Gamma variates of mean 1 and standard deviation `sd`
/// (shape `1 / sd^2`, scale `sd^2`), drawn from ChaCha8 seeded with `seed`, one stream per z
/// slice (stream `k` for slice `k`, voxels in storage order within it). So the noise of a voxel
/// depends only on the seed and its position, never on the number of threads. Shared by the
/// analytic phantoms ([`phantom`]) and the mesh phantoms
/// ([`crate::volume::mesh_phantom::phantom_from_mesh`]).
#[derive(Debug, Clone, Copy)]
pub struct Speckle {
    gamma: Gamma<f64>,
    seed: u64,
}

impl Speckle {
    /// The speckle of standard deviation `sd` (finite, > 0) and `seed`; `None` when `sd` is 0
    /// (no speckle) or not a finite positive number.
    pub fn new(sd: f64, seed: u64) -> Option<Speckle> {
        if !(sd.is_finite() && sd > 0.0) {
            return None;
        }
        let gamma = Gamma::new(1.0 / (sd * sd), sd * sd).ok()?;
        Some(Speckle { gamma, seed })
    }

    /// The random stream of z slice `k`.
    pub fn slice_rng(&self, k: usize) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::seed_from_u64(self.seed);
        r.set_stream(k as u64);
        r
    }

    /// The next variate of a slice's stream.
    #[inline]
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        self.gamma.sample(rng)
    }

    /// Multiplies every voxel of `data` (grid `dims`, x fastest) by its variate, in place:
    /// `(value as f64 * variate) as f32`. Slices run in parallel, each on its own stream.
    pub fn apply(&self, data: &mut [f32], dims: [usize; 3]) {
        let slice_len = dims[0] * dims[1];
        if slice_len == 0 {
            return;
        }
        data.par_chunks_mut(slice_len)
            .enumerate()
            .for_each(|(k, slice)| {
                let mut rng = self.slice_rng(k);
                for v in slice {
                    *v = (*v as f64 * self.sample(&mut rng)) as f32;
                }
            });
    }
}

/// Normalised Gaussian kernel of standard deviation `sigma` (samples), radius `ceil(3 sigma)`.
fn kernel(sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-r..=r)
        .map(|t| (-(t * t) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= s);
    k
}

/// Separable Gaussian blur (sigma in voxels, clamped edges), in place. Deterministic: every
/// output value is a fixed-order sum.
pub fn gaussian_blur(data: &mut [f32], dims: [usize; 3], sigma: f64) {
    let k = kernel(sigma);
    let r = (k.len() / 2) as i64;
    let [nx, ny, _] = dims;
    let strides = [1usize, nx, nx * ny];
    for axis in 0..3 {
        let n = dims[axis] as i64;
        let stride = strides[axis];
        let src = data.to_vec();
        data.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(kz, slice)| {
                for j in 0..ny {
                    for i in 0..nx {
                        let idx = [i, j, kz];
                        let c = idx[axis] as i64;
                        let base = i + nx * j + nx * ny * kz - idx[axis] * stride;
                        let mut acc = 0.0f64;
                        for (t, &wt) in k.iter().enumerate() {
                            let q = (c + t as i64 - r).clamp(0, n - 1) as usize;
                            acc += wt * src[base + q * stride] as f64;
                        }
                        slice[i + nx * j] = acc as f32;
                    }
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_preserves_constants_and_mass() {
        let dims = [17, 16, 18];
        let mut d = vec![3.0f32; 17 * 16 * 18];
        gaussian_blur(&mut d, dims, 1.5);
        assert!(d.iter().all(|&x| (x - 3.0).abs() < 1e-5));
        let mut d = vec![0.0f32; 17 * 16 * 18];
        d[8 + 17 * (8 + 16 * 9)] = 1.0;
        gaussian_blur(&mut d, dims, 1.0);
        let s: f64 = d.iter().map(|&x| x as f64).sum();
        assert!((s - 1.0).abs() < 1e-5);
        assert!(d[8 + 17 * (8 + 16 * 9)] < 0.1);
    }

    #[test]
    fn shape_names() {
        for n in PhantomShape::NAMES {
            assert_eq!(n.parse::<PhantomShape>().unwrap().to_string(), n);
        }
        assert!("cube".parse::<PhantomShape>().is_err());
    }
}
