//! Writing a [`Volume`] as a single-file NIfTI-1 image (`.nii`, or `.nii.gz` by extension).
//!
//! # What it computes
//! A 348-byte NIfTI-1 header (magic `n+1`, `vox_offset` 352, no extensions, units mm,
//! `scl_slope` 1 / `scl_inter` 0) followed by the voxels in the volume's order. The affine is
//! stored twice:
//! * as the sform (`srow_x/y/z`, exactly the affine rounded to `f32`), and
//! * as the qform: spacings are the column norms of the linear part `M`, the rotation is
//!   `R = M diag(1/s)` with its third column negated and `qfac = pixdim[0] = -1` when
//!   `det M < 0`, orthonormalised (polar decomposition) and turned into a quaternion with
//!   `a >= 0` (`nifti_mat44_to_quatern` of `nifti1_io.c`). When `M` is sheared (the columns are
//!   not orthogonal to within 1e-5) the qform cannot represent it: `qform_code` is then 0.
//!
//! Both codes are [`WriteOptions::xform_code`] (default 2, "aligned anatomical"). Output goes
//! through [`crate::io_util::write_atomic`]. gzip uses level 1 (as nibabel) and a zero
//! timestamp, so the same volume gives the same bytes.
//!
//! # References
//! NIfTI-1 standard `nifti1.h` (methods 2 and 3), `nifti1_io.c` `nifti_mat44_to_quatern`.

use super::Volume;
use crate::io_util::write_atomic;
use nalgebra::{Matrix3, Matrix4};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A voxel type that can be written: `u8` (uint8), `i16` (int16), `f32` (float32).
pub trait NiftiElement: Copy + Send + Sync + 'static {
    /// NIfTI datatype code.
    const DATATYPE: i16;
    /// Bytes per voxel.
    const SIZE: usize;
    /// Appends the value's bytes in the given byte order.
    fn put(self, big_endian: bool, out: &mut Vec<u8>);
}

impl NiftiElement for u8 {
    const DATATYPE: i16 = 2;
    const SIZE: usize = 1;
    fn put(self, _: bool, out: &mut Vec<u8>) {
        out.push(self);
    }
}

impl NiftiElement for i16 {
    const DATATYPE: i16 = 4;
    const SIZE: usize = 2;
    fn put(self, big: bool, out: &mut Vec<u8>) {
        out.extend_from_slice(&if big {
            self.to_be_bytes()
        } else {
            self.to_le_bytes()
        });
    }
}

impl NiftiElement for f32 {
    const DATATYPE: i16 = 16;
    const SIZE: usize = 4;
    fn put(self, big: bool, out: &mut Vec<u8>) {
        out.extend_from_slice(&if big {
            self.to_be_bytes()
        } else {
            self.to_le_bytes()
        });
    }
}

/// Options of [`write_nifti`].
#[derive(Debug, Clone, PartialEq)]
pub struct WriteOptions {
    /// Write header and data big-endian (for tests; default little-endian).
    pub big_endian: bool,
    /// `sform_code` and `qform_code` (default 2, aligned anatomical; 1 scanner).
    pub xform_code: i16,
    /// `descrip` (at most 79 bytes are kept).
    pub descrip: String,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            big_endian: false,
            xform_code: 2,
            descrip: "medsurf".into(),
        }
    }
}

/// Errors of [`write_nifti`].
#[derive(Debug, thiserror::Error)]
pub enum NiftiWriteError {
    /// A grid dimension does not fit NIfTI-1's signed 16-bit `dim`.
    #[error("cannot write {path}: dims {dims:?} exceed 32767, the NIfTI-1 limit")]
    TooLarge { path: PathBuf, dims: [usize; 3] },
    /// The affine does not fit `f32`.
    #[error("cannot write {path}: the affine has values that do not fit a 32-bit float")]
    BadAffine { path: PathBuf },
    /// The file cannot be written.
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// The qform decomposition of an affine: `M = R diag(pixdim[0], pixdim[1], qfac pixdim[2])`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Qform {
    /// Quaternion imaginary part `(b, c, d)`, real part `a = sqrt(1 - b^2 - c^2 - d^2) >= 0`.
    pub quatern: [f64; 3],
    /// Translation (`qoffset_x/y/z`).
    pub qoffset: [f64; 3],
    /// Voxel spacings (column norms of `M`).
    pub pixdim: [f64; 3],
    /// +1, or -1 when `det M < 0` (the k axis flipped).
    pub qfac: f64,
}

/// The qform of `m`, or `None` when its linear part is sheared or singular.
pub fn affine_to_qform(m: &Matrix4<f64>) -> Option<Qform> {
    let lin: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let s = [0, 1, 2].map(|j| lin.column(j).norm());
    if s.iter().any(|&x| !x.is_finite() || x <= 0.0) {
        return None;
    }
    let mut r = lin;
    for (j, &sj) in s.iter().enumerate() {
        r.column_mut(j).scale_mut(1.0 / sj);
    }
    let rtr = r.transpose() * r;
    if (rtr - Matrix3::identity()).abs().max() > 1e-5 {
        return None;
    }
    let qfac = if r.determinant() < 0.0 {
        r.column_mut(2).neg_mut();
        -1.0
    } else {
        1.0
    };
    // closest rotation (polar decomposition)
    let svd = r.svd(true, true);
    let r = svd.u? * svd.v_t?;
    let (r11, r12, r13) = (r[(0, 0)], r[(0, 1)], r[(0, 2)]);
    let (r21, r22, r23) = (r[(1, 0)], r[(1, 1)], r[(1, 2)]);
    let (r31, r32, r33) = (r[(2, 0)], r[(2, 1)], r[(2, 2)]);
    let tr = r11 + r22 + r33 + 1.0;
    let (a, mut b, mut c, mut d): (f64, f64, f64, f64);
    if tr > 0.5 {
        a = 0.5 * tr.sqrt();
        b = 0.25 * (r32 - r23) / a;
        c = 0.25 * (r13 - r31) / a;
        d = 0.25 * (r21 - r12) / a;
    } else {
        let xd = 1.0 + r11 - (r22 + r33);
        let yd = 1.0 + r22 - (r11 + r33);
        let zd = 1.0 + r33 - (r11 + r22);
        if xd > 1.0 {
            b = 0.5 * xd.sqrt();
            c = 0.25 * (r12 + r21) / b;
            d = 0.25 * (r13 + r31) / b;
            a = 0.25 * (r32 - r23) / b;
        } else if yd > 1.0 {
            c = 0.5 * yd.sqrt();
            b = 0.25 * (r12 + r21) / c;
            d = 0.25 * (r23 + r32) / c;
            a = 0.25 * (r13 - r31) / c;
        } else {
            d = 0.5 * zd.sqrt();
            b = 0.25 * (r13 + r31) / d;
            c = 0.25 * (r23 + r32) / d;
            a = 0.25 * (r21 - r12) / d;
        }
        if a < 0.0 {
            (b, c, d) = (-b, -c, -d);
        }
    }
    Some(Qform {
        quatern: [b, c, d],
        qoffset: [m[(0, 3)], m[(1, 3)], m[(2, 3)]],
        pixdim: s,
        qfac,
    })
}

/// Builds the 352 bytes before the data (header + empty extension flag).
fn header_bytes<T: NiftiElement>(vol: &Volume<T>, opts: &WriteOptions) -> Vec<u8> {
    let big = opts.big_endian;
    let mut h = vec![0u8; 352];
    let put =
        |h: &mut [u8], at: usize, bytes: &[u8]| h[at..at + bytes.len()].copy_from_slice(bytes);
    let i16b = |v: i16| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let i32b = |v: i32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let f32b = |v: f32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let m = vol.voxel_to_world();
    let q = affine_to_qform(m);
    let [nx, ny, nz] = vol.dims();
    put(&mut h, 0, &i32b(348));
    let dim = [3, nx as i16, ny as i16, nz as i16, 1, 1, 1, 1];
    for (i, d) in dim.iter().enumerate() {
        put(&mut h, 40 + 2 * i, &i16b(*d));
    }
    put(&mut h, 70, &i16b(T::DATATYPE));
    put(&mut h, 72, &i16b(8 * T::SIZE as i16));
    let spacing = q
        .map(|q| q.pixdim)
        .unwrap_or_else(|| [0, 1, 2].map(|j| m.fixed_view::<3, 1>(0, j).norm()));
    let pixdim = [
        q.map(|q| q.qfac).unwrap_or(1.0),
        spacing[0],
        spacing[1],
        spacing[2],
        1.0,
        1.0,
        1.0,
        1.0,
    ];
    for (i, p) in pixdim.iter().enumerate() {
        put(&mut h, 76 + 4 * i, &f32b(*p as f32));
    }
    put(&mut h, 108, &f32b(352.0));
    put(&mut h, 112, &f32b(1.0));
    put(&mut h, 116, &f32b(0.0));
    h[123] = 2; // xyzt_units: mm
    let descrip = opts.descrip.as_bytes();
    let n = descrip.len().min(79);
    put(&mut h, 148, &descrip[..n]);
    put(
        &mut h,
        252,
        &i16b(if q.is_some() { opts.xform_code } else { 0 }),
    );
    put(&mut h, 254, &i16b(opts.xform_code));
    if let Some(q) = q {
        for (i, v) in q.quatern.iter().chain(q.qoffset.iter()).enumerate() {
            put(&mut h, 256 + 4 * i, &f32b(*v as f32));
        }
    }
    for i in 0..3 {
        for j in 0..4 {
            put(&mut h, 280 + 16 * i + 4 * j, &f32b(m[(i, j)] as f32));
        }
    }
    put(&mut h, 344, b"n+1\0");
    h
}

/// Writes `vol` to `path` as NIfTI-1 (gzip-compressed when the name ends in `.gz`).
///
/// # Parameters
/// * `path`: output file; written atomically.
/// * `vol`: the voxels and their affine (sform, and qform when not sheared).
/// * `opts`: byte order, xform code, description.
///
/// # Errors
/// Dimensions above 32767, an affine that does not fit `f32`, I/O errors; all name the file.
pub fn write_nifti<T: NiftiElement>(
    path: &Path,
    vol: &Volume<T>,
    opts: &WriteOptions,
) -> Result<(), NiftiWriteError> {
    let dims = vol.dims();
    if dims.iter().any(|&d| d > i16::MAX as usize) {
        return Err(NiftiWriteError::TooLarge {
            path: path.to_path_buf(),
            dims,
        });
    }
    if vol
        .voxel_to_world()
        .iter()
        .any(|&x| !(x as f32).is_finite())
    {
        return Err(NiftiWriteError::BadAffine {
            path: path.to_path_buf(),
        });
    }
    let header = header_bytes(vol, opts);
    let gz = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    let big = opts.big_endian;
    let write_all = |w: &mut dyn Write| -> io::Result<()> {
        w.write_all(&header)?;
        let mut buf = Vec::with_capacity((1 << 16) * T::SIZE);
        for chunk in vol.data().chunks(1 << 16) {
            buf.clear();
            for &v in chunk {
                v.put(big, &mut buf);
            }
            w.write_all(&buf)?;
        }
        Ok(())
    };
    write_atomic(path, |w| {
        if gz {
            let mut enc = flate2::GzBuilder::new()
                .mtime(0)
                .write(w, flate2::Compression::new(1));
            write_all(&mut enc)?;
            enc.finish()?;
            Ok(())
        } else {
            write_all(w)
        }
    })
    .map_err(|source| NiftiWriteError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::nifti::qform_affine;

    #[test]
    fn qform_round_trip_rotations() {
        // rotations of all kinds, including 180 degrees (a = 0) and mirrored
        let rots = [
            nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0),
            nalgebra::Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
            nalgebra::Rotation3::from_euler_angles(0.0, std::f64::consts::PI, 0.0),
            nalgebra::Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::PI),
            nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 0.0),
        ];
        for rot in rots {
            for flip in [1.0, -1.0] {
                let mut m = Matrix4::identity();
                let lin = rot.matrix()
                    * Matrix3::from_diagonal(&nalgebra::Vector3::new(0.5, 2.0, 3.0 * flip));
                m.fixed_view_mut::<3, 3>(0, 0).copy_from(&lin);
                m[(0, 3)] = 10.0;
                m[(2, 3)] = -4.0;
                let q = affine_to_qform(&m).unwrap();
                assert_eq!(q.qfac, flip);
                let back = qform_affine(q.quatern, q.qoffset, q.pixdim, q.qfac);
                assert!((back - m).abs().max() < 1e-12, "{m}{back}");
            }
        }
        let mut sheared = Matrix4::identity();
        sheared[(0, 1)] = 0.3;
        assert!(affine_to_qform(&sheared).is_none());
    }
}
