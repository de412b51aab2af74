//! NIfTI-1 and NIfTI-2 single-file images (`.nii`, `.nii.gz`) into a [`Volume<f32>`] placed in
//! world millimetres.
//!
//! # What it computes
//! [`load_nifti`] reads one 3D volume (one frame of a 4D file), applies the intensity scaling
//! (`scl_slope`, `scl_inter`) and attaches the voxel -> world affine chosen like nibabel's
//! `get_best_affine`: the sform if `sform_code > 0`, else the qform if `qform_code > 0`, else the
//! "method 1" diagonal `diag(pixdim[1..4])` of the NIfTI-1 standard (with a warning). The
//! affine is scaled to millimetres from the spatial unit of `xyzt_units`.
//!
//! * Compression is detected from the content (gzip magic `1f 8b`), not the file name.
//! * Byte order is detected from `sizeof_hdr` (348 or 540 in either byte order).
//! * NIfTI-1 (348 bytes) and NIfTI-2 (540 bytes, 64-bit dims) headers are parsed here by one
//!   parser from a table of field offsets per version, with the usual fix-up (a `pixdim[0]`
//!   other than +-1 becomes 1). The voxel data are decoded here too, so that the sizes are
//!   checked against the file before anything large is allocated, only the requested frame is
//!   kept in memory, and the scaling follows nibabel (a slope of 0 or a non-finite slope means
//!   "no scaling").
//! * Supported datatypes: uint8, int8, int16, uint16, int32, uint32, int64, uint64, float32,
//!   float64. Others (binary, complex, RGB, float128) are rejected naming the datatype.
//! * Non-finite voxels (NaN, +-Inf, after scaling) are kept as they are and counted in
//!   [`LoadedVolume::nonfinite_voxels`] with a warning; the segmentation
//!   ([`crate::volume::threshold`]) never puts a non-finite voxel in the foreground.
//!
//! # References
//! * NIfTI-1 standard, `nifti1.h` (NIfTI DFWG, 2004): header layout, qform/sform methods 1-3,
//!   quaternion to rotation (`nifti_quatern_to_mat44` in `nifti1_io.c`).
//! * NIfTI-2 header, `nifti2.h` (NIfTI DFWG, 2011).
//! * nibabel `Nifti1Header.get_best_affine`, `quaternions.quat2mat`, `get_slope_inter`.

use super::Volume;
use super::read::VolumeFormat;
use nalgebra::{Matrix3, Matrix4};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{self, BufReader, Cursor, Read};
use std::path::{Path, PathBuf};

/// Upper bound on the voxels of one 3D frame (2^31, an 8 GiB `f32` volume): larger headers
/// are rejected as corrupt rather than attempted.
pub const MAX_VOXELS: u64 = 1 << 31;

/// Which affine to use for the voxel -> world mapping.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum XformChoice {
    /// sform if `sform_code > 0`, else qform if `qform_code > 0`, else `diag(pixdim)`
    /// (nibabel's `get_best_affine` order).
    #[default]
    Auto,
    /// The sform; an error if `sform_code` is 0.
    Sform,
    /// The qform (quaternion); an error if `qform_code` is 0.
    Qform,
}

/// Parameters of the `load` stage (YAML keys `xform: auto|sform|qform`, `frame: 0`,
/// `series: UID`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LoadParams {
    /// Affine choice (default `auto`); `sform` / `qform` apply to NIfTI only (MetaImage, NRRD
    /// and DICOM need `auto`).
    pub xform: XformChoice,
    /// Frame (volume) of a 4D image, counted from 0 (default 0): NIfTI's 4th dimension,
    /// MetaImage's 4th `DimSize`, or the index along NRRD's non-spatial axis (a `list`,
    /// `vector` or `time` kind, or `none` in `space directions`). For 3D images and DICOM
    /// series it must be 0.
    pub frame: usize,
    /// DICOM only: the `SeriesInstanceUID` of the series to read when the input folder holds
    /// several (default: the only series, or the series of the file given).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<String>,
}

/// Where the voxel -> world affine of a loaded volume came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum AffineSource {
    /// The `srow_x/y/z` rows (sform).
    Sform,
    /// The quaternion, offsets, `pixdim` and qfac (qform).
    Qform,
    /// `diag(pixdim[1], pixdim[2], pixdim[3])`, origin 0 (no orientation in the header).
    Pixdim,
    /// A MetaImage header: `TransformMatrix`, `Offset`, `ElementSpacing` (or their aliases and
    /// defaults; [`LoadedVolume::affine_fields`] says which), in ITK's LPS world.
    #[serde(rename = "metaimage")]
    MetaImage,
    /// A NRRD header: `space directions` and `space origin`, or `spacings` (see
    /// [`LoadedVolume::affine_fields`]), in the header's `space`.
    Nrrd,
    /// A DICOM series: `ImageOrientationPatient`, `ImagePositionPatient` (of the first slice,
    /// and of all for the slice spacing) and `PixelSpacing`, in DICOM's LPS patient space.
    Dicom,
}

/// Byte order of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    Little,
    Big,
}

/// A summary of the header fields that matter for placing and interpreting the voxels.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeaderSummary {
    /// 1 (348-byte header) or 2 (540-byte header).
    pub version: u8,
    /// `dim[1..=dim[0]]`: the grid, and the number of frames as the 4th entry of a 4D image.
    pub dims: Vec<i64>,
    /// `pixdim[1..=dim[0]]` as stored (spatial ones in [`Self::spatial_unit`]).
    pub pixdim: Vec<f64>,
    /// `pixdim[0]` as stored (qfac: -1 flips the k axis of the qform; 0 is read as 1).
    pub qfac: f64,
    /// NIfTI datatype code (2 = uint8, 4 = int16, 16 = float32, ...).
    pub datatype: i16,
    /// Datatype name (`uint8`, `int16`, ...).
    pub datatype_name: String,
    /// `sform_code` (0 = unset, 1 scanner, 2 aligned, 3 Talairach, 4 MNI).
    pub sform_code: i32,
    /// `qform_code` (same codes).
    pub qform_code: i32,
    /// Spatial unit of `xyzt_units` (`unknown`, `meter`, `mm`, `micron`).
    pub spatial_unit: String,
    /// `scl_slope` as stored.
    pub scl_slope: f64,
    /// `scl_inter` as stored.
    pub scl_inter: f64,
    /// `descrip`, up to its first NUL.
    pub descrip: String,
    /// Byte order of header and data.
    pub byte_order: ByteOrder,
    /// The file content was gzip-compressed.
    pub gzip: bool,
    /// Offset of the voxel data from the start of the (decompressed) file.
    pub vox_offset: u64,
    /// Number of header extensions found between the header and the data.
    pub extensions: usize,
    /// Number of 3D frames (1 for a 3D image).
    pub frames: usize,
    /// NIfTI: the sform in RAS mm (row-major 4 x 4) when `sform_code > 0`, whether used or not.
    pub sform: Option<[[f64; 4]; 4]>,
    /// NIfTI: the qform in RAS mm when `qform_code > 0`, whether used or not.
    pub qform: Option<[[f64; 4]; 4]>,
    /// NIfTI with both codes set: the largest distance (mm) between where the sform and the
    /// qform place a voxel centre; above [`XFORM_AGREEMENT_MM`] the load warns.
    pub sform_qform_difference_mm: Option<f64>,
}

/// A volume read from a file (NIfTI, MetaImage, NRRD) or a DICOM series (see
/// [`super::read::read_volume`]).
#[derive(Debug, Clone)]
pub struct LoadedVolume {
    /// The file format.
    pub format: VolumeFormat,
    /// Where the affine came from, for reports: `sform`, `qform` or `pixdim` for NIfTI (as
    /// [`Self::affine_source`]); for the other formats the format and the header fields, such as
    /// `metaimage: TransformMatrix+Offset+ElementSpacing (LPS)` or
    /// `nrrd: space directions+space origin (left-posterior-superior)`.
    pub affine_fields: String,
    /// The scaled intensities (`stored * scl_slope + scl_inter` when the slope is finite and
    /// non-zero) of the chosen frame, with the voxel -> world (mm) affine.
    pub volume: Volume<f32>,
    /// Which header fields gave the affine.
    pub affine_source: AffineSource,
    /// Header summary. For MetaImage and NRRD files it holds the equivalent values: `version`
    /// 0, the NIfTI code of the voxel type, `pixdim` = the spacing, `sform_code` and
    /// `qform_code` 0, `vox_offset` = where the data starts in its file, `gzip` = compressed.
    pub header: HeaderSummary,
    /// Things worth telling the user (no orientation in the header, qfac 0, non-finite
    /// voxels, unknown units, ...). Also emitted with `tracing::warn!`.
    pub warnings: Vec<String>,
    /// Number of NaN / infinite voxels in the chosen frame (they are never foreground).
    pub nonfinite_voxels: usize,
    /// For a DICOM series: which series was read, its slices and transfer syntax.
    pub dicom: Option<super::dicom::DicomSeriesInfo>,
}

/// Errors reading a NIfTI file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum NiftiError {
    /// The file cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The content is not a NIfTI-1/2 image.
    #[error("{path} is not a NIfTI file: {reason}")]
    NotNifti { path: PathBuf, reason: String },
    /// A header + image pair (`.hdr`/`.img`, magic `ni1`/`ni2`).
    #[error(
        "{path} is a NIfTI header of a .hdr/.img pair, which is not supported: convert it to a single .nii or .nii.gz file (for example with nibabel or fslchfiletype)"
    )]
    PairNotSupported { path: PathBuf },
    /// A header field has an impossible value.
    #[error("{path}: invalid header: {reason}")]
    BadHeader { path: PathBuf, reason: String },
    /// The datatype is not one that can be read as intensities.
    #[error(
        "{path}: datatype {name} (code {code}) is not supported; supported: uint8, int8, int16, uint16, int32, uint32, int64, uint64, float32, float64"
    )]
    UnsupportedDatatype {
        path: PathBuf,
        code: i16,
        name: String,
    },
    /// The file ends before the data the header announces.
    ///
    /// For a compressed file the counts are of decompressed bytes, and `gzip` says whether the
    /// compressed file itself is cut or holds a complete but short gzip stream.
    #[error(
        "{path} is truncated: the header announces {expected} bytes up to the end of the voxel data but {}",
        match .gzip {
            None => format!("the file has only {found}"),
            Some(GzipEnd::Cut) => format!("the gzip stream breaks off after {found} decompressed bytes (the compressed file is cut short; download or copy it again)"),
            Some(GzipEnd::Complete) => format!("its complete gzip stream holds only {found} decompressed bytes (the image was compressed short or the header is wrong)"),
        }
    )]
    Truncated {
        path: PathBuf,
        expected: u64,
        found: u64,
        /// `None` for an uncompressed file.
        gzip: Option<GzipEnd>,
    },
    /// `frame` is not a frame of the image.
    #[error("{path}: frame {frame} requested but the image has {frames} frame(s) (0..{frames})")]
    FrameOutOfRange {
        path: PathBuf,
        frame: usize,
        frames: usize,
    },
    /// `xform: sform|qform` asked for an affine whose code is 0.
    #[error(
        "{path}: {which} requested but {which}_code is 0 (not set); use xform: auto, or the other one"
    )]
    XformUnavailable { path: PathBuf, which: &'static str },
    /// The chosen affine is singular or not finite.
    #[error("{path}: the {source_name} affine is singular or not finite: rows {matrix}")]
    BadAffine {
        path: PathBuf,
        source_name: &'static str,
        matrix: String,
    },
}

/// Header fields shared by NIfTI-1 and NIfTI-2, widened to 64 bits.
#[derive(Debug, Clone)]
struct RawHeader {
    byte_order: ByteOrder,
    dim: [i64; 8],
    datatype: i16,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl_slope: f64,
    scl_inter: f64,
    xyzt_units: u8,
    descrip: String,
    qform_code: i32,
    sform_code: i32,
    quatern: [f64; 3],
    qoffset: [f64; 3],
    srow: [[f64; 4]; 3],
    magic: [u8; 4],
}

/// Datatype code -> (name, bytes per voxel) for the supported ones.
fn datatype_info(code: i16) -> Option<(&'static str, usize)> {
    Some(match code {
        2 => ("uint8", 1),
        256 => ("int8", 1),
        4 => ("int16", 2),
        512 => ("uint16", 2),
        8 => ("int32", 4),
        768 => ("uint32", 4),
        1024 => ("int64", 8),
        1280 => ("uint64", 8),
        16 => ("float32", 4),
        64 => ("float64", 8),
        _ => return None,
    })
}

/// Name of any NIfTI datatype code (for messages).
fn datatype_name(code: i16) -> String {
    if let Some((n, _)) = datatype_info(code) {
        return n.to_string();
    }
    match code {
        0 => "unknown".into(),
        1 => "binary (1 bit)".into(),
        32 => "complex64".into(),
        128 => "rgb24".into(),
        1536 => "float128".into(),
        1792 => "complex128".into(),
        2048 => "complex256".into(),
        2304 => "rgba32".into(),
        c => format!("unknown code {c}"),
    }
}

/// Reads up to `buf.len()` bytes, stopping early only at end of input.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Little helper to read fixed-offset fields of a header buffer in a byte order.
struct Fields<'a> {
    b: &'a [u8],
    big: bool,
}

impl Fields<'_> {
    fn arr<const N: usize>(&self, at: usize) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.b[at..at + N]);
        if self.big {
            a.reverse();
        }
        a
    }
    fn i32(&self, at: usize) -> i32 {
        i32::from_le_bytes(self.arr(at))
    }
    /// A signed integer of `width` bytes (1: unsigned).
    fn int(&self, at: usize, width: usize) -> i64 {
        match width {
            1 => self.b[at] as i64,
            2 => i16::from_le_bytes(self.arr(at)) as i64,
            4 => i32::from_le_bytes(self.arr(at)) as i64,
            _ => i64::from_le_bytes(self.arr(at)),
        }
    }
    /// An IEEE float of `width` bytes (4 or 8), widened to `f64`.
    fn float(&self, at: usize, width: usize) -> f64 {
        match width {
            4 => f32::from_le_bytes(self.arr(at)) as f64,
            _ => f64::from_le_bytes(self.arr(at)),
        }
    }
}

fn cstr(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).trim_end().to_string()
}

/// Where the header fields medsurf reads are, per version: byte offsets, and the widths of
/// the integer and float fields that differ between the versions.
struct Layout {
    /// `dim[8]`: offset and bytes per entry (int16 / int64).
    dim: (usize, usize),
    /// `datatype` (int16 in both versions).
    datatype: usize,
    /// `pixdim[8]`, `scl_slope`, `scl_inter`, `quatern_*`, `qoffset_*`, `srow_*`: offsets, and
    /// the bytes of each float (float32 / float64).
    pixdim: usize,
    scl_slope: usize,
    scl_inter: usize,
    quatern: usize,
    qoffset: usize,
    srow: usize,
    float: usize,
    /// `vox_offset`: offset, and whether it is a float (NIfTI-1's float32) or an int64.
    vox_offset: (usize, bool),
    /// `xyzt_units`: offset and bytes (char / int32; its low byte is used).
    xyzt_units: (usize, usize),
    /// `descrip[80]`.
    descrip: usize,
    /// `qform_code`, `sform_code`: offsets and bytes (int16 / int32).
    qform_code: usize,
    sform_code: usize,
    code: usize,
    magic: usize,
}

/// `nifti1.h` (348 bytes).
const NIFTI1: Layout = Layout {
    dim: (40, 2),
    datatype: 70,
    pixdim: 76,
    scl_slope: 112,
    scl_inter: 116,
    quatern: 256,
    qoffset: 268,
    srow: 280,
    float: 4,
    vox_offset: (108, true),
    xyzt_units: (123, 1),
    descrip: 148,
    qform_code: 252,
    sform_code: 254,
    code: 2,
    magic: 344,
};

/// `nifti2.h` (540 bytes).
const NIFTI2: Layout = Layout {
    dim: (16, 8),
    datatype: 12,
    pixdim: 104,
    scl_slope: 176,
    scl_inter: 184,
    quatern: 352,
    qoffset: 376,
    srow: 400,
    float: 8,
    vox_offset: (168, false),
    xyzt_units: (500, 4),
    descrip: 240,
    qform_code: 344,
    sform_code: 348,
    code: 4,
    magic: 4,
};

/// Parses a NIfTI-`version` header (`buf` holds all of it) in the byte order `sizeof_hdr`
/// gave, and returns it with the stored `pixdim[0]` (qfac); the header's `pixdim[0]` is fixed
/// up to 1 unless it is +-1.
///
/// NIfTI-1 is also checked as the `nifti` crate did when it parsed these headers: a magic other
/// than `n+1` / `ni1` is not NIfTI, and `dim[0]` must tell the same byte order as `sizeof_hdr`
/// (read little-endian, `dim[0] > 7` means big-endian).
fn parse_header(
    path: &Path,
    buf: &[u8],
    version: u8,
    big: bool,
) -> Result<(RawHeader, f64), NiftiError> {
    let l = if version == 1 { &NIFTI1 } else { &NIFTI2 };
    let mut magic = [0u8; 4];
    magic.copy_from_slice(&buf[l.magic..l.magic + 4]);
    if version == 1 {
        if &magic != b"n+1\0" && &magic != b"ni1\0" {
            return Err(NiftiError::NotNifti {
                path: path.to_path_buf(),
                reason: format!(
                    "bad magic {:?} for a NIfTI-1 header",
                    String::from_utf8_lossy(&magic)
                ),
            });
        }
        let dim0_big = u16::from_le_bytes([buf[40], buf[41]]) > 7;
        if dim0_big != big {
            let order = |b: bool| if b { "big-endian" } else { "little-endian" };
            return Err(NiftiError::BadHeader {
                path: path.to_path_buf(),
                reason: format!(
                    "inconsistent byte order (sizeof_hdr says {}, dim[0] says {})",
                    order(big),
                    order(dim0_big)
                ),
            });
        }
    }
    let r = Fields { b: buf, big };
    let dim: [i64; 8] = std::array::from_fn(|i| r.int(l.dim.0 + l.dim.1 * i, l.dim.1));
    let float = |at: usize| r.float(at, l.float);
    let floats = |at: usize| -> [f64; 3] { std::array::from_fn(|i| float(at + l.float * i)) };
    let mut pixdim: [f64; 8] = std::array::from_fn(|i| float(l.pixdim + l.float * i));
    let stored_qfac = pixdim[0];
    if pixdim[0] != 1.0 && pixdim[0] != -1.0 {
        pixdim[0] = 1.0;
    }
    let row = |at: usize| -> [f64; 4] { std::array::from_fn(|j| float(at + l.float * j)) };
    let raw = RawHeader {
        byte_order: if big {
            ByteOrder::Big
        } else {
            ByteOrder::Little
        },
        dim,
        datatype: r.int(l.datatype, 2) as i16,
        pixdim,
        vox_offset: match l.vox_offset {
            (at, true) => float(at),
            (at, false) => r.int(at, 8) as f64,
        },
        scl_slope: float(l.scl_slope),
        scl_inter: float(l.scl_inter),
        xyzt_units: (r.int(l.xyzt_units.0, l.xyzt_units.1) & 0xff) as u8,
        descrip: cstr(&buf[l.descrip..l.descrip + 80]),
        qform_code: r.int(l.qform_code, l.code) as i32,
        sform_code: r.int(l.sform_code, l.code) as i32,
        quatern: floats(l.quatern),
        qoffset: floats(l.qoffset),
        srow: std::array::from_fn(|i| row(l.srow + 4 * l.float * i)),
        magic,
    };
    Ok((raw, stored_qfac))
}

/// sform and qform agree when they place every voxel centre of the grid within this distance
/// (mm) of each other.
pub const XFORM_AGREEMENT_MM: f64 = 1e-3;

/// The largest distance (mm) between where the affines `a` and `b` place a voxel centre of a
/// grid of `dims`, and the voxel where it occurs. The difference of two affines is affine, so
/// its largest norm over the grid is at one of the eight corner voxels.
fn xform_disagreement(a: &Matrix4<f64>, b: &Matrix4<f64>, dims: [u64; 3]) -> (f64, [u64; 3]) {
    let mut worst = (0.0f64, [0u64; 3]);
    for corner in 0..8 {
        let ijk: [u64; 3] = std::array::from_fn(|k| {
            if corner & (1 << k) != 0 {
                dims[k] - 1
            } else {
                0
            }
        });
        let p = nalgebra::Point3::new(ijk[0] as f64, ijk[1] as f64, ijk[2] as f64);
        let d = (a.transform_point(&p) - b.transform_point(&p)).norm();
        // NaN (a non-finite affine) counts as the largest disagreement.
        if d > worst.0 || d.is_nan() {
            worst = (d, ijk);
        }
        if d.is_nan() {
            break;
        }
    }
    worst
}

/// The 4 x 4 rows of an affine, for reports.
pub(crate) fn rows4(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Rotation matrix of the unit quaternion with imaginary part `(b, c, d)` and non-negative real
/// part, as `nifti_quatern_to_mat44` computes it (for `b^2 + c^2 + d^2` at 1 to within 1e-7 the
/// real part is 0 and `(b, c, d)` is renormalised).
pub fn quaternion_to_rotation(b: f64, c: f64, d: f64) -> Matrix3<f64> {
    let (mut b, mut c, mut d) = (b, c, d);
    let mut a = 1.0 - (b * b + c * c + d * d);
    if a < 1e-7 {
        let n = (b * b + c * c + d * d).sqrt();
        if n > 0.0 {
            b /= n;
            c /= n;
            d /= n;
        }
        a = 0.0;
    } else {
        a = a.sqrt();
    }
    Matrix3::new(
        a * a + b * b - c * c - d * d,
        2.0 * (b * c - a * d),
        2.0 * (b * d + a * c),
        2.0 * (b * c + a * d),
        a * a + c * c - b * b - d * d,
        2.0 * (c * d - a * b),
        2.0 * (b * d - a * c),
        2.0 * (c * d + a * b),
        a * a + d * d - c * c - b * b,
    )
}

/// The qform affine: `R * diag(pixdim[1], pixdim[2], qfac * pixdim[3])` plus the offsets
/// (NIfTI-1 method 2). `qfac` must already be +-1.
pub fn qform_affine(
    quatern: [f64; 3],
    qoffset: [f64; 3],
    pixdim: [f64; 3],
    qfac: f64,
) -> Matrix4<f64> {
    let r = quaternion_to_rotation(quatern[0], quatern[1], quatern[2]);
    let s = [pixdim[0], pixdim[1], pixdim[2] * qfac];
    let mut m = Matrix4::identity();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = r[(i, j)] * s[j];
        }
        m[(i, 3)] = qoffset[i];
    }
    m
}

fn unit_info(xyzt_units: u8) -> (&'static str, f64) {
    match xyzt_units & 0x07 {
        1 => ("meter", 1000.0),
        2 => ("mm", 1.0),
        3 => ("micron", 1e-3),
        0 => ("unknown", 1.0),
        _ => ("invalid", 1.0),
    }
}

/// An opened input: the (decompressed) byte stream, whether it was gzip, and the file length
/// when uncompressed.
type Opened = (Box<dyn Read>, bool, Option<u64>);

/// Opens `path`, decompressing when its content starts with the gzip magic.
fn open(path: &Path) -> Result<Opened, NiftiError> {
    let io_err = |source| NiftiError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; 2];
    let n = read_full(&mut r, &mut magic).map_err(io_err)?;
    let head = Cursor::new(magic[..n].to_vec());
    let chained = head.chain(r);
    if n == 2 && magic == [0x1f, 0x8b] {
        let dec = flate2::read::MultiGzDecoder::new(BufReader::with_capacity(1 << 20, chained));
        Ok((Box::new(dec), true, None))
    } else {
        Ok((Box::new(chained), false, Some(len)))
    }
}

/// The number of values the header of a NIfTI file declares (voxels times frames), reading only
/// the header; `None` when it is not a readable NIfTI header.
pub(crate) fn header_values(path: &Path) -> Option<u64> {
    let (mut r, _, _) = open(path).ok()?;
    let mut buf = vec![0u8; 540];
    let got = read_full(&mut r, &mut buf).ok()?;
    buf.truncate(got);
    let first: [u8; 4] = buf.get(..4)?.try_into().ok()?;
    let (version, big) = match (i32::from_le_bytes(first), i32::from_be_bytes(first)) {
        (348, _) => (1, false),
        (_, 348) => (1, true),
        (540, _) => (2, false),
        (_, 540) => (2, true),
        _ => return None,
    };
    let h = match version {
        1 if got >= 348 => parse_header(path, &buf, 1, big).ok()?.0,
        2 if got >= 540 => parse_header(path, &buf, 2, big).ok()?.0,
        _ => return None,
    };
    let ndim = usize::try_from(h.dim[0])
        .ok()
        .filter(|n| (1..=7).contains(n))?;
    h.dim[1..=ndim].iter().try_fold(1u64, |acc, &d| {
        u64::try_from(d)
            .ok()
            .filter(|&d| d >= 1)
            .and_then(|d| acc.checked_mul(d))
    })
}

/// How a gzip stream that ends before the voxel data ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GzipEnd {
    /// The compressed file is cut: the deflate data stops in the middle (no gzip trailer).
    Cut,
    /// The gzip stream is complete (its checksum matches) but holds fewer bytes than the
    /// header announces: the image was compressed short, or the header is wrong.
    Complete,
}

/// The (decompressed) content of the file, with the offset of the next byte. A gzip decoder's
/// "unexpected end of file" (the compressed file is cut) ends the stream and sets `cut`, so
/// that the reader reports truncation with the number of bytes there were.
struct Stream {
    inner: Box<dyn Read>,
    gzip: bool,
    pos: u64,
    cut: bool,
}

impl Read for Stream {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.cut {
            return Ok(0);
        }
        match self.inner.read(buf) {
            Ok(n) => {
                self.pos += n as u64;
                Ok(n)
            }
            Err(e) if self.gzip && e.kind() == io::ErrorKind::UnexpectedEof => {
                self.cut = true;
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }
}

/// Reads one 3D frame of a NIfTI-1 or NIfTI-2 file into world coordinates.
///
/// # Parameters
/// * `path`: a `.nii` or `.nii.gz` file (compression is detected from the content).
/// * `params`: the affine choice and the 4D frame, see [`LoadParams`].
///
/// # Errors
/// A [`NiftiError`] naming the file for unreadable, non-NIfTI, truncated or inconsistent input,
/// unsupported datatypes, an out-of-range frame, an unset forced xform or a singular affine.
pub fn load_nifti(path: &Path, params: &LoadParams) -> Result<LoadedVolume, NiftiError> {
    let (inner, gzip, file_len) = open(path)?;
    let mut r = Stream {
        inner,
        gzip,
        pos: 0,
        cut: false,
    };
    let cx = Context { path, gzip };
    let (version, hdr_len, h, stored_qfac) = read_header(&cx, &mut r)?;
    let layout = data_layout(&cx, &h, hdr_len, params.frame, file_len)?;
    let (frame_data, extensions) = read_frame(&cx, &mut r, &layout, hdr_len, params.frame)?;
    let mut warnings = Vec::new();
    // --- scaling (nibabel get_slope_inter)
    let (slope, inter) = if h.scl_slope == 0.0 || !h.scl_slope.is_finite() {
        (1.0, 0.0)
    } else if !h.scl_inter.is_finite() {
        return Err(cx.bad(format!(
            "scl_slope = {} is valid but scl_inter = {} is not finite",
            h.scl_slope, h.scl_inter
        )));
    } else {
        (h.scl_slope, h.scl_inter)
    };
    let values = decode(&frame_data, h.datatype, layout.big, slope, inter);
    drop(frame_data);
    let nonfinite = values.par_iter().filter(|v| !v.is_finite()).count();
    if nonfinite > 0 {
        warnings.push(format!(
            "{nonfinite} voxel(s) are NaN or infinite; they are treated as background"
        ));
    }
    let x = xforms(&cx, &h, &layout, stored_qfac, params.xform, &mut warnings)?;
    let [nx, ny, nz] = layout.grid;
    let grid = [nx as usize, ny as usize, nz as usize];
    let volume = Volume::new(grid, values, x.affine).map_err(|_| NiftiError::BadAffine {
        path: path.to_path_buf(),
        source_name: x.source_name,
        matrix: super::affine_text(&x.affine),
    })?;
    for w in &warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    let header = HeaderSummary {
        version,
        dims: h.dim[1..=layout.ndim].to_vec(),
        pixdim: h.pixdim[1..=layout.ndim].to_vec(),
        qfac: stored_qfac,
        datatype: h.datatype,
        datatype_name: layout.datatype_name.to_string(),
        sform_code: h.sform_code,
        qform_code: h.qform_code,
        spatial_unit: x.unit_name.to_string(),
        scl_slope: h.scl_slope,
        scl_inter: h.scl_inter,
        descrip: h.descrip.clone(),
        byte_order: h.byte_order,
        gzip,
        vox_offset: layout.vox_offset,
        extensions,
        frames: layout.frames as usize,
        sform: x.sform.as_ref().map(rows4),
        qform: x.qform.as_ref().map(rows4),
        sform_qform_difference_mm: x.disagreement.map(|(d, _)| d),
    };
    Ok(LoadedVolume {
        volume,
        format: if version == 1 {
            VolumeFormat::Nifti1
        } else {
            VolumeFormat::Nifti2
        },
        affine_fields: x.source_name.to_string(),
        affine_source: x.chosen,
        header,
        warnings,
        nonfinite_voxels: nonfinite,
        dicom: None,
    })
}

/// The file being read, for error messages.
struct Context<'a> {
    path: &'a Path,
    gzip: bool,
}

impl Context<'_> {
    fn bad(&self, reason: String) -> NiftiError {
        NiftiError::BadHeader {
            path: self.path.to_path_buf(),
            reason,
        }
    }

    fn not_nifti(&self, reason: String) -> NiftiError {
        NiftiError::NotNifti {
            path: self.path.to_path_buf(),
            reason,
        }
    }

    /// A failed read of the (decompressed) stream: corrupt gzip data (at a known offset), or an
    /// I/O error of the file.
    fn fail(&self, e: io::Error, at: u64) -> NiftiError {
        if self.gzip {
            self.not_nifti(format!(
                "gzip data is corrupt after {at} decompressed bytes ({e})"
            ))
        } else {
            NiftiError::Io {
                path: self.path.to_path_buf(),
                source: e,
            }
        }
    }

    fn truncated(&self, expected: u64, found: u64, cut: bool) -> NiftiError {
        NiftiError::Truncated {
            path: self.path.to_path_buf(),
            expected,
            found,
            gzip: if self.gzip {
                Some(if cut { GzipEnd::Cut } else { GzipEnd::Complete })
            } else {
                None
            },
        }
    }
}

/// The header: `sizeof_hdr` first (it gives the version and the byte order), then the rest of
/// it and no more, so that the stream stands at the start of the extension area. Returns the
/// version, the header length, the header and the stored qfac; a `.hdr`/`.img` magic is
/// [`NiftiError::PairNotSupported`].
fn read_header(cx: &Context, r: &mut Stream) -> Result<(u8, usize, RawHeader, f64), NiftiError> {
    let mut buf = vec![0u8; 540];
    let got = read_full(r, &mut buf[..4]).map_err(|e| cx.fail(e, r.pos))?;
    if got < 4 {
        return Err(cx.not_nifti(format!("only {got} bytes, a NIfTI header has 348 or 540")));
    }
    let first = [buf[0], buf[1], buf[2], buf[3]];
    let (version, big) = match (i32::from_le_bytes(first), i32::from_be_bytes(first)) {
        (348, _) => (1u8, false),
        (_, 348) => (1, true),
        (540, _) => (2, false),
        (_, 540) => (2, true),
        _ => {
            return Err(cx.not_nifti(
                "the first 4 bytes (sizeof_hdr) are neither 348 (NIfTI-1) nor 540 (NIfTI-2)".into(),
            ));
        }
    };
    let hdr_len = if version == 1 { 348 } else { 540 };
    let got = 4 + read_full(r, &mut buf[4..hdr_len]).map_err(|e| cx.fail(e, r.pos))?;
    if got < hdr_len {
        return Err(cx.truncated(hdr_len as u64, got as u64, r.cut));
    }
    buf.truncate(hdr_len);
    let (h, stored_qfac) = parse_header(cx.path, &buf, version, big)?;
    match (version, &h.magic) {
        (1, b"n+1\0") | (2, b"n+2\0") => {}
        (1, b"ni1\0") | (2, b"ni2\0") => {
            return Err(NiftiError::PairNotSupported {
                path: cx.path.to_path_buf(),
            });
        }
        _ => {
            return Err(cx.not_nifti(format!(
                "bad magic {:?} for a NIfTI-{version} header",
                String::from_utf8_lossy(&h.magic)
            )));
        }
    }
    Ok((version, hdr_len, h, stored_qfac))
}

/// Where the voxels are: the grid, the frames, their bytes and `vox_offset`, all checked
/// (against the file's length when it is not compressed) before anything is read.
struct DataLayout {
    ndim: usize,
    grid: [u64; 3],
    frames: u64,
    datatype_name: &'static str,
    frame_bytes: u64,
    data_bytes: u64,
    vox_offset: u64,
    big: bool,
}

fn data_layout(
    cx: &Context,
    h: &RawHeader,
    hdr_len: usize,
    frame: usize,
    file_len: Option<u64>,
) -> Result<DataLayout, NiftiError> {
    let ndim = h.dim[0];
    if !(1..=7).contains(&ndim) {
        return Err(cx.bad(format!("dim[0] = {ndim}, must be 1..7")));
    }
    let ndim = ndim as usize;
    for i in 1..=ndim {
        if h.dim[i] < 1 {
            return Err(cx.bad(format!("dim[{i}] = {} must be at least 1", h.dim[i])));
        }
    }
    for i in 5..=ndim {
        if h.dim[i] > 1 {
            return Err(cx.bad(format!(
                "dim[{i}] = {}: images with more than 4 dimensions are not supported",
                h.dim[i]
            )));
        }
    }
    let d = |i: usize| if i <= ndim { h.dim[i] as u64 } else { 1 };
    let (nx, ny, nz) = (d(1), d(2), d(3));
    let frames = d(4);
    let nvox = nx
        .checked_mul(ny)
        .and_then(|v| v.checked_mul(nz))
        .filter(|&v| v <= MAX_VOXELS)
        .ok_or_else(|| {
            cx.bad(format!(
                "dims {nx} x {ny} x {nz} exceed the limit of {MAX_VOXELS} voxels per frame"
            ))
        })?;
    let (datatype_name, bpv) =
        datatype_info(h.datatype).ok_or_else(|| NiftiError::UnsupportedDatatype {
            path: cx.path.to_path_buf(),
            code: h.datatype,
            name: self::datatype_name(h.datatype),
        })?;
    let frame_bytes = nvox * bpv as u64;
    let data_bytes = frame_bytes
        .checked_mul(frames)
        .filter(|&b| b <= (1u64 << 50))
        .ok_or_else(|| cx.bad(format!("{frames} frames of {frame_bytes} bytes is absurd")))?;
    if frame as u64 >= frames {
        return Err(NiftiError::FrameOutOfRange {
            path: cx.path.to_path_buf(),
            frame,
            frames: frames as usize,
        });
    }
    if !h.vox_offset.is_finite() || h.vox_offset < hdr_len as f64 || h.vox_offset > 1e12 {
        return Err(cx.bad(format!(
            "vox_offset = {} (must be at least {hdr_len}, the header size)",
            h.vox_offset
        )));
    }
    let vox_offset = h.vox_offset as u64;
    let expected_len = vox_offset + data_bytes;
    if let Some(len) = file_len
        && len < expected_len
    {
        return Err(cx.truncated(expected_len, len, false));
    }
    Ok(DataLayout {
        ndim,
        grid: [nx, ny, nz],
        frames,
        datatype_name,
        frame_bytes,
        data_bytes,
        vox_offset,
        big: h.byte_order == ByteOrder::Big,
    })
}

/// Streams the rest of the file: the extensions (counted), the skipped frames, the frame (kept,
/// returned with the extension count) and the frames after it, to detect truncation; a gzip
/// stream is read to its end so that a corrupt trailer (CRC) is reported. Nothing is kept but
/// the frame: the extension area (`hdr_len..vox_offset`, which a compressed file can make as
/// large as it likes) is counted as it streams past.
fn read_frame(
    cx: &Context,
    r: &mut Stream,
    layout: &DataLayout,
    hdr_len: usize,
    frame: usize,
) -> Result<(Vec<u8>, usize), NiftiError> {
    let (vox_offset, frame_bytes) = (layout.vox_offset, layout.frame_bytes);
    let expected_len = vox_offset + layout.data_bytes;
    let want_ext = vox_offset - hdr_len as u64;
    let ext = count_extensions(&mut r.by_ref().take(want_ext), want_ext, layout.big);
    let extensions = ext.map_err(|e| cx.fail(e, r.pos))?;
    let skip = frame as u64 * frame_bytes;
    let mut frame_data: Vec<u8> = Vec::new();
    if r.pos == vox_offset {
        let skipped = io::copy(&mut r.by_ref().take(skip), &mut io::sink());
        let skipped = skipped.map_err(|e| cx.fail(e, r.pos))?;
        if skipped == skip {
            if !cx.gzip {
                frame_data.reserve_exact(frame_bytes as usize);
            } else {
                // A compressed stream may end early: grow with what it delivers.
                frame_data.reserve(frame_bytes.min(1 << 24) as usize);
            }
            let n = r.by_ref().take(frame_bytes).read_to_end(&mut frame_data);
            n.map_err(|e| cx.fail(e, r.pos))?;
            let rest = layout.data_bytes - skip - frame_bytes;
            let n = io::copy(&mut r.by_ref().take(rest), &mut io::sink());
            n.map_err(|e| cx.fail(e, r.pos))?;
        }
    }
    if r.pos < expected_len {
        return Err(cx.truncated(expected_len, r.pos, r.cut));
    }
    if cx.gzip {
        let n = io::copy(r, &mut io::sink());
        n.map_err(|e| cx.fail(e, r.pos))?;
        if r.cut {
            return Err(cx.not_nifti(format!(
                "the gzip stream is cut short after the voxel data ({} decompressed bytes; its end and checksum are missing)",
                r.pos
            )));
        }
    }
    Ok((frame_data, extensions))
}

/// The affines of a header: the chosen one (in mm) and where it came from, the sform and qform
/// when their codes are set (for the report), and how far apart they place the grid.
struct Xforms {
    chosen: AffineSource,
    source_name: &'static str,
    affine: Matrix4<f64>,
    sform: Option<Matrix4<f64>>,
    qform: Option<Matrix4<f64>>,
    disagreement: Option<(f64, [u64; 3])>,
    unit_name: &'static str,
}

/// The affine `choice` picks (nibabel's `get_best_affine` order for `auto`), scaled to mm.
fn xforms(
    cx: &Context,
    h: &RawHeader,
    layout: &DataLayout,
    stored_qfac: f64,
    choice: XformChoice,
    warnings: &mut Vec<String>,
) -> Result<Xforms, NiftiError> {
    let (unit_name, unit_scale) = unit_info(h.xyzt_units);
    if unit_name == "invalid" {
        warnings.push(format!(
            "xyzt_units = {} has an invalid spatial unit; millimetres assumed",
            h.xyzt_units
        ));
    }
    let mut qfac = h.pixdim[0];
    if stored_qfac == 0.0 {
        warnings.push("pixdim[0] (qfac) is 0; treated as 1".into());
    } else if stored_qfac != 1.0 && stored_qfac != -1.0 {
        warnings.push(format!("pixdim[0] (qfac) is {stored_qfac}; treated as 1"));
        qfac = 1.0;
    }
    let unavailable = |which| NiftiError::XformUnavailable {
        path: cx.path.to_path_buf(),
        which,
    };
    let (chosen, source_name) = match choice {
        XformChoice::Auto | XformChoice::Sform if h.sform_code > 0 => {
            (AffineSource::Sform, "sform")
        }
        XformChoice::Auto | XformChoice::Qform if h.qform_code > 0 => {
            (AffineSource::Qform, "qform")
        }
        XformChoice::Auto => (AffineSource::Pixdim, "pixdim"),
        XformChoice::Sform => return Err(unavailable("sform")),
        XformChoice::Qform => return Err(unavailable("qform")),
    };
    let pd = |i: usize| if i <= layout.ndim { h.pixdim[i] } else { 1.0 };
    let spacing = [pd(1), pd(2), pd(3)];
    let spacing = if chosen != AffineSource::Sform && spacing.iter().any(|&s| s < 0.0) {
        warnings.push(format!(
            "negative pixdim {spacing:?}: their absolute values are used"
        ));
        spacing.map(f64::abs)
    } else {
        spacing
    };
    let to_mm = |mut m: Matrix4<f64>| {
        if unit_scale != 1.0 {
            for i in 0..3 {
                for j in 0..4 {
                    m[(i, j)] *= unit_scale;
                }
            }
        }
        m
    };
    // Both header affines when their codes are set, for the report and the comparison.
    let sform = (h.sform_code > 0).then(|| {
        let mut m = Matrix4::identity();
        for i in 0..3 {
            for j in 0..4 {
                m[(i, j)] = h.srow[i][j];
            }
        }
        to_mm(m)
    });
    let qform = (h.qform_code > 0).then(|| {
        to_mm(qform_affine(
            h.quatern,
            h.qoffset,
            spacing.map(f64::abs),
            qfac,
        ))
    });
    let affine = match chosen {
        AffineSource::Sform => sform.expect("sform_code > 0"),
        AffineSource::Qform => qform.expect("qform_code > 0"),
        _ => {
            warnings.push(
                "sform_code and qform_code are both 0: no orientation in the header; using diag(pixdim) with origin 0 (NIfTI method 1)"
                    .into(),
            );
            to_mm(Matrix4::new_nonuniform_scaling(&nalgebra::Vector3::new(
                spacing[0], spacing[1], spacing[2],
            )))
        }
    };
    let disagreement = match (&sform, &qform) {
        (Some(s), Some(q)) => Some(xform_disagreement(s, q, layout.grid)),
        _ => None,
    };
    if let Some((d, corner)) = disagreement
        && (d > XFORM_AGREEMENT_MM || d.is_nan())
    {
        let (used, other) = if chosen == AffineSource::Qform {
            ("qform", "sform")
        } else {
            ("sform", "qform")
        };
        warnings.push(format!(
            "sform (code {}) and qform (code {}) disagree: they place voxel {corner:?} {d:.4} mm apart \
             (more than {XFORM_AGREEMENT_MM} mm); medsurf uses the {used}, but a program that \
             reads the {other} (ITK-based viewers such as 3D Slicer read the qform) shows the \
             image elsewhere than this surface; choose with `xform: sform` or `xform: qform` \
             (both affines are in the report)",
            h.sform_code, h.qform_code
        ));
    }
    Ok(Xforms {
        chosen,
        source_name,
        affine,
        sform,
        qform,
        disagreement,
        unit_name,
    })
}

/// Counts the header extensions in the `len` bytes between the header and `vox_offset`, read
/// from `r` to their end (nothing is kept): a 4-byte flag (`extension[0] != 0` means
/// extensions follow), then blocks of `esize` (int32, a multiple of 16 including its 8-byte
/// head) and `ecode`. A block that does not fit ends the count. Fewer than `len` bytes is not
/// an error here (the caller compares the stream position with `vox_offset`).
fn count_extensions<R: Read>(r: &mut R, len: u64, big: bool) -> io::Result<usize> {
    let mut n = 0;
    let mut flag = [0u8; 4];
    if len >= 4 && read_full(r, &mut flag)? == 4 && flag[0] != 0 {
        let mut left = len - 4;
        let mut head = [0u8; 8];
        while left >= 8 && read_full(r, &mut head)? == 8 {
            left -= 8;
            let f = Fields { b: &head, big };
            let esize = f.i32(0) as i64;
            if esize < 8 || (esize - 8) as u64 > left {
                break;
            }
            let body = (esize - 8) as u64;
            if io::copy(&mut r.take(body), &mut io::sink())? < body {
                return Ok(n);
            }
            left -= body;
            n += 1;
        }
    }
    io::copy(r, &mut io::sink())?;
    Ok(n)
}

/// Decodes raw voxels to `f32` intensities `v * slope + inter` (in f64, then rounded once).
fn decode(raw: &[u8], datatype: i16, big: bool, slope: f64, inter: f64) -> Vec<f32> {
    fn run<const N: usize>(
        raw: &[u8],
        big: bool,
        slope: f64,
        inter: f64,
        conv: fn([u8; N]) -> f64,
    ) -> Vec<f32> {
        let scaled = slope != 1.0 || inter != 0.0;
        raw.par_chunks_exact(N)
            .map(|c| {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                if big {
                    a.reverse();
                }
                let v = conv(a);
                if scaled {
                    (v * slope + inter) as f32
                } else {
                    v as f32
                }
            })
            .collect()
    }
    match datatype {
        2 => run::<1>(raw, big, slope, inter, |a| a[0] as f64),
        256 => run::<1>(raw, big, slope, inter, |a| a[0] as i8 as f64),
        4 => run::<2>(raw, big, slope, inter, |a| i16::from_le_bytes(a) as f64),
        512 => run::<2>(raw, big, slope, inter, |a| u16::from_le_bytes(a) as f64),
        8 => run::<4>(raw, big, slope, inter, |a| i32::from_le_bytes(a) as f64),
        768 => run::<4>(raw, big, slope, inter, |a| u32::from_le_bytes(a) as f64),
        1024 => run::<8>(raw, big, slope, inter, |a| i64::from_le_bytes(a) as f64),
        1280 => run::<8>(raw, big, slope, inter, |a| u64::from_le_bytes(a) as f64),
        16 => run::<4>(raw, big, slope, inter, |a| f32::from_le_bytes(a) as f64),
        64 => run::<8>(raw, big, slope, inter, f64::from_le_bytes),
        _ => unreachable!("datatype checked by datatype_info"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_identity_and_flip() {
        let r = quaternion_to_rotation(0.0, 0.0, 0.0);
        assert!((r - Matrix3::identity()).norm() < 1e-15);
        // 180 degrees about z: (b, c, d) = (0, 0, 1), a = 0
        let r = quaternion_to_rotation(0.0, 0.0, 1.0);
        assert!((r - Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0)).norm() < 1e-12);
        let m = qform_affine([0.0; 3], [1.0, 2.0, 3.0], [2.0, 3.0, 4.0], -1.0);
        assert_eq!(m[(2, 2)], -4.0);
        assert_eq!(m[(0, 0)], 2.0);
        assert_eq!(m[(1, 3)], 2.0);
    }

    #[test]
    fn decode_scaling_and_order() {
        let raw = [0x01u8, 0x02];
        assert_eq!(decode(&raw, 4, false, 1.0, 0.0), vec![513.0]);
        assert_eq!(decode(&raw, 4, true, 2.0, 1.0), vec![517.0]);
        assert_eq!(decode(&[0xff], 256, false, 1.0, 0.0), vec![-1.0]);
    }
}
