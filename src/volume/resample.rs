//! Upsampling of coarse (thick-slice) axes by cubic B-spline interpolation, before
//! segmentation and surface extraction.
//!
//! # Why
//! A thick-slice volume (MRI at 1 x 1 x 3 mm, freehand ultrasound at 0.5 x 0.5 x 2 mm) gives a
//! marching-cubes surface whose vertices lie on the slice planes or on straight segments between
//! them, so every slice step is a terrace or a crease that the later passes must remove without
//! knowing where the tissue boundary ran between the slices. Interpolating the intensities along
//! the coarse axes onto a near-isotropic grid first puts vertices between the slices where a
//! smooth interpolant of the image crosses the threshold (3D Slicer's segmentation geometry
//! offers the same idea as its oversampling factor). On the thick-slice MRI benchmark cases the
//! surface after both passes is much closer to the truth with it (docs/results.md, "Cubic
//! upsampling of thick slices").
//!
//! # What it computes
//! Along each axis with factor `k > 1`, the interpolating cubic B-spline of the samples
//! (Unser's recursive prefilter, pole `z = sqrt(3) - 2`, mirror-symmetric boundaries; Unser
//! 1999, docs/references.md), evaluated at the centres of `k` equal sub-voxels of every voxel:
//! new voxel `i` sits at the old index `t = (i - (k - 1) / 2) / k`, so the new grid covers the
//! same extent (old indices `-0.5 .. n - 0.5`) and the new affine is the old one times
//! `diag(1 / k)` with that shift. Non-finite voxels are replaced by the smallest finite value
//! first (they are never foreground; a NaN would spread along the whole line).
//!
//! The result is the same for any thread count: every output value is computed on its own from
//! the same coefficients.

use super::{Volume, VolumeError};
use nalgebra::Matrix4;
use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The largest factor `auto` chooses for one axis.
pub const AUTO_MAX_FACTOR: usize = 8;

/// The largest factor that can be given for one axis.
pub const MAX_FACTOR: usize = 16;

/// A spacing at least this many times the finest axis' spacing makes `auto` upsample the axis.
pub const AUTO_MIN_RATIO: f64 = 1.5;

/// The most voxels an upsampled volume may have (6 GB of `f32`).
pub const MAX_VOXELS: usize = 1_500_000_000;

/// How the `load` stage resamples a volume (YAML `upsample: none | auto | [fx, fy, fz]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Upsample {
    /// Keep the grid (the default).
    #[default]
    None,
    /// Each axis whose spacing is at least [`AUTO_MIN_RATIO`] times the finest gets the factor
    /// `round(spacing / finest)`, at most [`AUTO_MAX_FACTOR`]: 1 x 1 x 3 mm gets `[1, 1, 3]`,
    /// 0.5 x 0.5 x 2 mm `[1, 1, 4]`, an isotropic volume nothing.
    Auto,
    /// Explicit factors per voxel axis (i, j, k), each 1 to [`MAX_FACTOR`].
    Factors([usize; 3]),
}

impl Upsample {
    /// The factors for a volume with this voxel -> world affine.
    pub fn factors(&self, voxel_to_world: &Matrix4<f64>) -> [usize; 3] {
        match *self {
            Upsample::None => [1; 3],
            Upsample::Factors(f) => f,
            Upsample::Auto => {
                let s = spacing(voxel_to_world);
                let finest = s.iter().copied().fold(f64::INFINITY, f64::min);
                s.map(|sa| {
                    let r = sa / finest;
                    if r.is_finite() && r >= AUTO_MIN_RATIO {
                        (r.round() as usize).clamp(1, AUTO_MAX_FACTOR)
                    } else {
                        1
                    }
                })
            }
        }
    }
}

impl std::str::FromStr for Upsample {
    type Err = String;
    /// `none`, `auto` or `FX,FY,FZ` (the command line's form).
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim().to_ascii_lowercase();
        match t.as_str() {
            "none" => return Ok(Upsample::None),
            "auto" => return Ok(Upsample::Auto),
            _ => {}
        }
        let f: Vec<usize> = t
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .map(|x| x.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}`: expected none, auto or three factors such as 1,1,3"))?;
        if f.len() != 3 || f.iter().any(|&x| x == 0 || x > MAX_FACTOR) {
            return Err(format!(
                "`{s}`: expected none, auto or three factors such as 1,1,3 (each 1 to {MAX_FACTOR})"
            ));
        }
        Ok(Upsample::Factors([f[0], f[1], f[2]]))
    }
}

impl Serialize for Upsample {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Upsample::None => s.serialize_str("none"),
            Upsample::Auto => s.serialize_str("auto"),
            Upsample::Factors(f) => f.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Upsample {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        const WHAT: &str = "`none`, `auto` or three factors such as [1, 1, 3] (each 1 to 16)";
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Upsample;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(WHAT)
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Upsample, E> {
                match v.trim().to_ascii_lowercase().as_str() {
                    "none" => Ok(Upsample::None),
                    "auto" => Ok(Upsample::Auto),
                    _ => Err(E::custom(format!("upsample `{v}`: expected {WHAT}"))),
                }
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Upsample, A::Error> {
                use serde::de::Error;
                let mut f = Vec::new();
                while let Some(x) = a.next_element::<u64>()? {
                    f.push(x);
                }
                if f.len() != 3 || f.iter().any(|&x| x == 0 || x > MAX_FACTOR as u64) {
                    return Err(A::Error::custom(format!("upsample {f:?}: expected {WHAT}")));
                }
                Ok(Upsample::Factors([
                    f[0] as usize,
                    f[1] as usize,
                    f[2] as usize,
                ]))
            }
        }
        d.deserialize_any(V)
    }
}

impl JsonSchema for Upsample {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Upsample".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "`none`, `auto` or three factors per voxel axis",
            "anyOf": [
                { "type": "string", "enum": ["none", "auto"] },
                { "type": "array", "items": { "type": "integer", "minimum": 1, "maximum": MAX_FACTOR },
                  "minItems": 3, "maxItems": 3 }
            ]
        })
    }
}

/// The spacing of each voxel axis: the lengths of the affine's first three columns.
pub fn spacing(voxel_to_world: &Matrix4<f64>) -> [f64; 3] {
    [0, 1, 2].map(|c| voxel_to_world.fixed_view::<3, 1>(0, c).norm())
}

/// Errors of [`upsample_cubic`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ResampleError {
    /// A factor is 0 or above [`MAX_FACTOR`].
    #[error("upsampling factors {0:?}: each must be 1 to {MAX_FACTOR}")]
    BadFactor([usize; 3]),
    /// The upsampled volume would be too large.
    #[error(
        "upsampling {dims:?} by {factors:?} would give {voxels} voxels, more than {MAX_VOXELS}; \
         give smaller factors (`upsample: [1, 1, 2]`) or `upsample: none`"
    )]
    TooLarge {
        dims: [usize; 3],
        factors: [usize; 3],
        voxels: u128,
    },
    #[error(transparent)]
    Volume(#[from] VolumeError),
}

/// The pole of the cubic B-spline prefilter.
const POLE: f64 = -0.267_949_192_431_122_7; // sqrt(3) - 2

/// `vol` upsampled by `factors` along its voxel axes (module docs).
pub fn upsample_cubic(
    vol: &Volume<f32>,
    factors: [usize; 3],
) -> Result<Volume<f32>, ResampleError> {
    if factors.iter().any(|&k| k == 0 || k > MAX_FACTOR) {
        return Err(ResampleError::BadFactor(factors));
    }
    let dims = vol.dims();
    let voxels: u128 = (0..3).map(|a| (dims[a] * factors[a]) as u128).product();
    if voxels > MAX_VOXELS as u128 {
        return Err(ResampleError::TooLarge {
            dims,
            factors,
            voxels,
        });
    }
    let floor = vol
        .data()
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(f32::INFINITY, f32::min);
    let floor = if floor.is_finite() { floor } else { 0.0 };
    let mut data: Vec<f32> = vol
        .data()
        .iter()
        .map(|&x| if x.is_finite() { x } else { floor })
        .collect();
    let mut cur = dims;
    let mut affine = *vol.voxel_to_world();
    for axis in 0..3 {
        let k = factors[axis];
        if k == 1 {
            continue;
        }
        data = upsample_axis(data, cur, axis, k);
        cur[axis] *= k;
        let mut s = Matrix4::identity();
        s[(axis, axis)] = 1.0 / k as f64;
        s[(axis, 3)] = -((k - 1) as f64) / (2.0 * k as f64);
        affine *= s;
    }
    Ok(Volume::new(cur, data, affine)?)
}

/// The volume `data` (dims `dims`) upsampled by `k` along `axis`.
fn upsample_axis(mut data: Vec<f32>, dims: [usize; 3], axis: usize, k: usize) -> Vec<f32> {
    let n = dims[axis];
    let inner: usize = dims[..axis].iter().product();
    let outer: usize = dims[axis + 1..].iter().product();
    // The spline coefficients in place, slab by slab (a slab: `n` rows of `inner` values).
    data.par_chunks_mut(n * inner)
        .for_each(|slab| prefilter_rows(slab, n, inner));
    let coef = data;
    let taps: Vec<([usize; 4], [f64; 4])> = (0..n * k).map(|i| taps(i, n, k)).collect();
    let rows = outer * n * k;
    let mut out = vec![0f32; rows * inner];
    // Output rows in chunks of about 64 k values.
    let per = (65_536 / inner.max(1)).max(1);
    out.par_chunks_mut(per * inner)
        .enumerate()
        .for_each(|(c, chunk)| {
            for (r, row) in chunk.chunks_mut(inner).enumerate() {
                let g = c * per + r;
                let (o, i) = (g / (n * k), g % (n * k));
                let (idx, w) = &taps[i];
                let base = o * n * inner;
                let src = idx.map(|m| &coef[base + m * inner..base + (m + 1) * inner]);
                for (x, y) in row.iter_mut().enumerate() {
                    let v = w[0] * src[0][x] as f64
                        + w[1] * src[1][x] as f64
                        + w[2] * src[2][x] as f64
                        + w[3] * src[3][x] as f64;
                    *y = v as f32;
                }
            }
        });
    out
}

/// The four coefficient indices (mirrored into `0..n`) and cubic B-spline weights of new
/// voxel `i` of `n * k`.
fn taps(i: usize, n: usize, k: usize) -> ([usize; 4], [f64; 4]) {
    let t = (i as f64 - (k - 1) as f64 / 2.0) / k as f64;
    let j = t.floor();
    let f = t - j;
    let j = j as i64;
    let f2 = f * f;
    let f3 = f2 * f;
    let w = [
        (1.0 - f).powi(3) / 6.0,
        (4.0 - 6.0 * f2 + 3.0 * f3) / 6.0,
        (1.0 + 3.0 * f + 3.0 * f2 - 3.0 * f3) / 6.0,
        f3 / 6.0,
    ];
    ([-1, 0, 1, 2].map(|o| mirror(j + o, n)), w)
}

/// `m` reflected into `0..n` (whole-sample symmetry about 0 and `n - 1`).
fn mirror(m: i64, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let p = 2 * (n as i64 - 1);
    let r = m.rem_euclid(p);
    (if r > n as i64 - 1 { p - r } else { r }) as usize
}

/// Replaces the `n` rows (of `inner` values each) of `slab` by their interpolating cubic
/// B-spline coefficients along the rows' direction (causal then anti-causal recursion, Unser
/// 1999, with mirror-symmetric boundaries).
fn prefilter_rows(slab: &mut [f32], n: usize, inner: usize) {
    if n < 2 {
        return;
    }
    let z = POLE;
    let gain = (1.0 - z) * (1.0 - 1.0 / z);
    let row = |m: usize| m * inner..(m + 1) * inner;
    let mut acc = vec![0f64; inner];
    // Causal initial value: sum_k z^k s[k] over the mirror-extended line, exactly for short
    // lines, to 1e-12 otherwise.
    let horizon = (1e-12f64.ln() / z.abs().ln()).ceil() as usize;
    if horizon < n {
        let mut zk = 1.0;
        for m in 0..horizon {
            for (a, &s) in acc.iter_mut().zip(&slab[row(m)]) {
                *a += zk * s as f64;
            }
            zk *= z;
        }
    } else {
        let zn = z.powi(n as i32 - 1);
        let mut z2n = zn * zn / z;
        let mut zk = z;
        for (a, (&s0, &sl)) in acc
            .iter_mut()
            .zip(slab[row(0)].iter().zip(&slab[row(n - 1)]))
        {
            *a = s0 as f64 + zn * sl as f64;
        }
        for m in 1..n - 1 {
            for (a, &s) in acc.iter_mut().zip(&slab[row(m)]) {
                *a += (zk + z2n) * s as f64;
            }
            zk *= z;
            z2n /= z;
        }
        let d = 1.0 - zn * zn;
        acc.iter_mut().for_each(|a| *a /= d);
    }
    acc.iter_mut().for_each(|a| *a *= gain);
    slab[row(0)]
        .iter_mut()
        .zip(&acc)
        .for_each(|(s, &a)| *s = a as f32);
    // Causal recursion c+[m] = gain s[m] + z c+[m-1], carried in f64.
    for m in 1..n {
        for (a, s) in acc.iter_mut().zip(&mut slab[row(m)]) {
            *a = gain * *s as f64 + z * *a;
            *s = *a as f32;
        }
    }
    // Anti-causal: c[n-1] = z / (z^2 - 1) (c+[n-1] + z c+[n-2]), c[m] = z (c[m+1] - c+[m]).
    let (last, prev) = (row(n - 1), row(n - 2));
    for x in 0..inner {
        let cp = slab[prev.start + x] as f64;
        acc[x] = z / (z * z - 1.0) * (acc[x] + z * cp);
        slab[last.start + x] = acc[x] as f32;
    }
    for m in (0..n - 1).rev() {
        for (a, s) in acc.iter_mut().zip(&mut slab[row(m)]) {
            *a = z * (*a - *s as f64);
            *s = *a as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_volume(vals: &[f32], axis: usize) -> Volume<f32> {
        let mut dims = [1; 3];
        dims[axis] = vals.len();
        let mut m = Matrix4::identity();
        m[(axis, axis)] = 3.0;
        m[(0, 3)] = 10.0;
        Volume::new(dims, vals.to_vec(), m).unwrap()
    }

    #[test]
    fn interpolates_the_samples_and_cubics() {
        // factor 3: new voxel 3 j + 1 sits on old voxel j, so the samples come back; a cubic
        // polynomial is reproduced away from the boundary.
        let f = |t: f64| 2.0 + 0.5 * t - 0.3 * t * t + 0.02 * t * t * t;
        let vals: Vec<f32> = (0..40).map(|j| f(j as f64) as f32).collect();
        for axis in 0..3 {
            let up = upsample_cubic(&line_volume(&vals, axis), {
                let mut k = [1; 3];
                k[axis] = 3;
                k
            })
            .unwrap();
            assert_eq!(up.dims()[axis], 120);
            for (j, &v) in vals.iter().enumerate() {
                let got = up.data()[3 * j + 1];
                assert!(
                    (got - v).abs() <= 1e-4 * v.abs().max(1.0),
                    "axis {axis} j {j}: {got} vs {v}"
                );
            }
            for i in 30..90 {
                let t = (i as f64 - 1.0) / 3.0;
                let got = up.data()[i] as f64;
                assert!(
                    (got - f(t)).abs() < 2e-3 * f(t).abs().max(1.0),
                    "i {i}: {got} vs {}",
                    f(t)
                );
            }
            // the same extent, voxel centres at the sub-voxel centres
            let a = up.voxel_to_world();
            assert!((a[(axis, axis)] - 1.0).abs() < 1e-12);
            let first = up.voxel_to_world_point(nalgebra::Point3::origin());
            let want = if axis == 0 { 10.0 - 1.0 } else { -1.0 };
            assert!((first[axis] - want).abs() < 1e-12, "{first:?}");
        }
    }

    #[test]
    fn auto_factors_follow_the_spacing() {
        let m = Matrix4::from_diagonal(&nalgebra::Vector4::new(0.5, 0.5, 2.0, 1.0));
        assert_eq!(Upsample::Auto.factors(&m), [1, 1, 4]);
        let m = Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, 1.2, 1.0, 1.0));
        assert_eq!(Upsample::Auto.factors(&m), [1, 1, 1]);
        let m = Matrix4::from_diagonal(&nalgebra::Vector4::new(0.1, 3.0, 0.1, 1.0));
        assert_eq!(Upsample::Auto.factors(&m), [1, AUTO_MAX_FACTOR, 1]);
        assert_eq!(Upsample::None.factors(&m), [1, 1, 1]);
    }

    #[test]
    fn non_finite_voxels_do_not_spread() {
        let mut vals = vec![5.0f32; 30];
        vals[10] = f32::NAN;
        vals[20] = 1.0;
        let up = upsample_cubic(&line_volume(&vals, 2), [1, 1, 2]).unwrap();
        assert!(up.data().iter().all(|x| x.is_finite()));
        assert!((up.data()[2] - 5.0).abs() < 1e-3);
        // the NaN became the smallest finite value
        let near: f32 = up.data()[20..22].iter().sum::<f32>() / 2.0;
        assert!(near < 2.0, "{near}");
    }

    #[test]
    fn bad_factors_and_huge_results_are_errors() {
        let v = line_volume(&[1.0, 2.0, 3.0], 0);
        assert!(matches!(
            upsample_cubic(&v, [0, 1, 1]),
            Err(ResampleError::BadFactor(_))
        ));
        assert!(matches!(
            upsample_cubic(&v, [17, 1, 1]),
            Err(ResampleError::BadFactor(_))
        ));
        let big = Volume::new([1000, 1000, 1], vec![0f32; 1_000_000], Matrix4::identity()).unwrap();
        let e = upsample_cubic(&big, [16, 16, 16]).unwrap_err();
        assert!(matches!(e, ResampleError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("upsample: none"), "{e}");
    }

    #[test]
    fn parses_none_auto_and_factors() {
        let p = |s: &str| serde_saphyr::from_str::<Upsample>(s);
        assert_eq!(p("none").unwrap(), Upsample::None);
        assert_eq!(p("auto").unwrap(), Upsample::Auto);
        assert_eq!(p("[1, 1, 3]").unwrap(), Upsample::Factors([1, 1, 3]));
        let e = p("[1, 3]").unwrap_err().to_string();
        assert!(e.contains("three factors"), "{e}");
        let e = p("cubic").unwrap_err().to_string();
        assert!(e.contains("`none`, `auto`"), "{e}");
        assert_eq!(
            "1,1,3".parse::<Upsample>().unwrap(),
            Upsample::Factors([1, 1, 3])
        );
        assert_eq!("AUTO".parse::<Upsample>().unwrap(), Upsample::Auto);
        assert!("1,1".parse::<Upsample>().is_err());
        assert!("1,1,99".parse::<Upsample>().is_err());
    }
}
