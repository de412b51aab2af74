//! MetaImage (ITK's `.mha` with the data in the same file, `.mhd` with a separate `.raw` /
//! `.zraw`) into a [`Volume<f32>`] placed in RAS millimetres.
//!
//! # What it computes
//! [`load_metaimage`] parses the `Key = Value` header up to `ElementDataFile` (which ends it),
//! reads one 3D volume (one frame of a 4D image; a 2D image is one slice) and attaches the
//! voxel -> world affine of ITK's MetaImageIO, converted from ITK's LPS world to our RAS one:
//!
//! * direction `D`: `TransformMatrix` (aliases `Rotation`, `Orientation`; default identity),
//!   read so that the direction of voxel axis `j` (column `j` of ITK's `GetDirection()`) is
//!   `TransformMatrix[N j .. N j + N]` (`N = NDims`): ITK writes the matrix transposed, one
//!   axis direction after the other (checked against SimpleITK 2.5 with a non-symmetric
//!   matrix);
//! * spacing `S`: `ElementSpacing` (fallback `ElementSize`, then 1 with a warning);
//! * origin `o`: `Offset` (aliases `Position`, `Origin`; default 0);
//! * LPS affine `[D S | o]`, then RAS = `diag(-1, -1, 1) * LPS`.
//!
//! `AnatomicalOrientation` and `CenterOfRotation` do not change the placement (as in ITK); the
//! first is reported in the header summary's `descrip`.
//!
//! Data: `ElementType` any of the MET_ scalar types (`MET_UCHAR`, `MET_CHAR`, `MET_USHORT`,
//! `MET_SHORT`, `MET_UINT`, `MET_INT`, `MET_ULONG`, `MET_LONG`, `MET_ULONG_LONG`,
//! `MET_LONG_LONG`, `MET_FLOAT`, `MET_DOUBLE`; MetaIO's `MET_ULONG`/`MET_LONG` are 4 bytes,
//! `MET_*LONG_LONG` 8), `BinaryDataByteOrderMSB` / `ElementByteOrderMSB`, `CompressedData` (zlib
//! or gzip stream; `CompressedDataSize` when present), `BinaryData = False` (ASCII values),
//! `HeaderSize` (bytes to skip in the data file; -1: the data is at the end of the file).
//! `ElementNumberOfChannels` > 1 and `ElementDataFile = LIST` or file patterns are refused
//! with a message saying so. Sizes are checked against the data before the voxels are
//! allocated.
//!
//! # References
//! * MetaIO documentation (Kitware, `https://itk.org/Wiki/ITK/MetaIO/Documentation`): tags.
//! * ITK `itkMetaImageIO.cxx` (`ReadImageInformation`: direction from `TransformMatrix`).

use super::Volume;
use super::nifti::{AffineSource, ByteOrder, HeaderSummary, LoadParams, LoadedVolume, XformChoice};
use super::rawdata::{
    self, Encoding, Payload, PayloadError, Scalar, Start, World, normal_of, parse_numbers,
    ras_affine,
};
use super::read::VolumeFormat;
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// Errors reading a MetaImage file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MetaImageError {
    /// The file cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The header is not a MetaImage header.
    #[error("{path} is not a MetaImage file: {reason}")]
    NotMetaImage { path: PathBuf, reason: String },
    /// A header field is missing or has an impossible value.
    #[error("{path}: MetaImage field {field}: {reason}")]
    BadField {
        path: PathBuf,
        field: &'static str,
        reason: String,
    },
    /// A feature of the format that medsurf does not read.
    #[error("{path}: {what} is not supported; {hint}")]
    Unsupported {
        path: PathBuf,
        what: String,
        hint: &'static str,
    },
    /// The voxel data cannot be read or does not match the header.
    #[error("{path}: voxel data ({place}): {source}")]
    Data {
        path: PathBuf,
        /// The data file and the header field that names it.
        place: String,
        #[source]
        source: PayloadError,
    },
    /// `frame` is not a frame of the 4D image.
    #[error("{path}: frame {frame} requested but the image has {frames} frame(s) (DimSize[3])")]
    FrameOutOfRange {
        path: PathBuf,
        frame: usize,
        frames: usize,
    },
    /// The affine is singular or not finite.
    #[error(
        "{path}: the voxel-to-world affine from TransformMatrix, ElementSpacing and Offset is singular or not finite: rows {matrix}"
    )]
    BadAffine { path: PathBuf, matrix: String },
}

/// The header: keys (as written) -> values, and the byte offset just after it.
struct Header {
    fields: HashMap<String, (String, String)>,
    end: u64,
}

impl Header {
    /// The value of the first of `keys` present (keys compared case-insensitively).
    fn get(&self, keys: &[&'static str]) -> Option<(&'static str, &str)> {
        keys.iter().find_map(|k| {
            self.fields
                .get(&k.to_ascii_lowercase())
                .map(|(_, v)| (*k, v.as_str()))
        })
    }
}

/// Reads the header lines up to and including `ElementDataFile` (at most 1 MiB).
fn read_header(path: &Path) -> Result<Header, MetaImageError> {
    let io_err = |source| MetaImageError::Io {
        path: path.to_path_buf(),
        source,
    };
    let not = |reason: String| MetaImageError::NotMetaImage {
        path: path.to_path_buf(),
        reason,
    };
    let f = File::open(path).map_err(io_err)?;
    let mut r = BufReader::new(f).take(1 << 20);
    let mut fields = HashMap::new();
    let mut end = 0u64;
    let mut line = Vec::new();
    loop {
        line.clear();
        let n = r.read_until(b'\n', &mut line).map_err(io_err)?;
        if n == 0 {
            return Err(not(if fields.is_empty() {
                "no `Key = Value` header".into()
            } else {
                "the header has no ElementDataFile line (it must end the header)".into()
            }));
        }
        end += n as u64;
        let text = String::from_utf8_lossy(&line);
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let Some((k, v)) = text.split_once('=') else {
            return Err(not(format!(
                "header line {:?} is not `Key = Value`",
                text.chars().take(60).collect::<String>()
            )));
        };
        let (k, v) = (k.trim().to_string(), v.trim().to_string());
        let last = k.eq_ignore_ascii_case("ElementDataFile");
        fields.insert(k.to_ascii_lowercase(), (k, v));
        if last {
            break;
        }
    }
    Ok(Header { fields, end })
}

/// The number of voxels (`DimSize` multiplied out) the header of a MetaImage file declares,
/// reading only the header; `None` when it cannot be read.
pub(crate) fn header_values(path: &Path) -> Option<u64> {
    let h = read_header(path).ok()?;
    let (_, dims) = h.get(&["DimSize"])?;
    dims.split_whitespace().try_fold(1u64, |acc, t| {
        t.parse::<u64>()
            .ok()
            .filter(|&d| d >= 1)
            .and_then(|d| acc.checked_mul(d))
    })
}

/// True when `head` (the first bytes of a file) starts like a MetaImage header: its first
/// non-blank line is `ObjectType = ...` or `NDims = ...`.
pub fn looks_like_metaimage(head: &[u8]) -> bool {
    let text = String::from_utf8_lossy(&head[..head.len().min(256)]);
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    first.is_some_and(|l| {
        l.split_once('=').is_some_and(|(k, _)| {
            let k = k.trim();
            k.eq_ignore_ascii_case("ObjectType") || k.eq_ignore_ascii_case("NDims")
        })
    })
}

fn element_type(name: &str) -> Option<Scalar> {
    Some(match name.to_ascii_uppercase().as_str() {
        "MET_UCHAR" => Scalar::U8,
        "MET_CHAR" => Scalar::I8,
        "MET_USHORT" => Scalar::U16,
        "MET_SHORT" => Scalar::I16,
        "MET_UINT" | "MET_ULONG" => Scalar::U32,
        "MET_INT" | "MET_LONG" => Scalar::I32,
        "MET_ULONG_LONG" => Scalar::U64,
        "MET_LONG_LONG" => Scalar::I64,
        "MET_FLOAT" => Scalar::F32,
        "MET_DOUBLE" => Scalar::F64,
        _ => return None,
    })
}

fn parse_bool(v: &str) -> Option<bool> {
    match v.to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" => Some(true),
        "false" | "0" | "no" => Some(false),
        _ => None,
    }
}

/// A [`MetaImageError::BadField`] of `path`.
fn bad(path: &Path, field: &'static str, reason: String) -> MetaImageError {
    MetaImageError::BadField {
        path: path.to_path_buf(),
        field,
        reason,
    }
}

/// The `n` finite numbers of the value `v` of `field` (`ndims` for the message).
fn numbers(
    path: &Path,
    field: &'static str,
    v: &str,
    n: usize,
    ndims: usize,
) -> Result<Vec<f64>, MetaImageError> {
    let xs = parse_numbers(v)
        .ok_or_else(|| bad(path, field, format!("{v:?} is not a list of numbers")))?;
    if xs.len() != n || xs.iter().any(|x| !x.is_finite()) {
        return Err(bad(
            path,
            field,
            format!("{v:?}: expected {n} finite numbers (NDims = {ndims})"),
        ));
    }
    Ok(xs)
}

/// The image a header declares: `NDims`, `DimSize` and `ElementType` (one channel).
struct Array {
    ndims: usize,
    dims: Vec<u64>,
    scalar: Scalar,
}

/// How and where the values are stored.
struct Storage {
    big: bool,
    compressed: bool,
    binary: bool,
    compressed_size: Option<u64>,
    header_size: i64,
    data_file: PathBuf,
    /// `ElementDataFile = LOCAL`: the data follows the header.
    local: bool,
}

/// The voxel -> world placement and the fields it came from.
struct Placement {
    spacing: Vec<f64>,
    affine: nalgebra::Matrix4<f64>,
    affine_fields: String,
}

/// Reads one 3D frame of a MetaImage file (`.mha`, or `.mhd` with its data file) into RAS world
/// coordinates.
///
/// # Parameters
/// * `path`: the `.mha` / `.mhd` header file; a separate data file is found relative to its
///   folder.
/// * `params`: `frame` picks the frame of a 4D image; `xform` must be `auto` (the sform/qform
///   choice is NIfTI's).
///
/// # Errors
/// A [`MetaImageError`] naming the file (and the field) for unreadable or inconsistent headers,
/// unsupported element types or channels, truncated or oversized data, an out-of-range frame or
/// a singular affine.
pub fn load_metaimage(path: &Path, params: &LoadParams) -> Result<LoadedVolume, MetaImageError> {
    if params.xform != XformChoice::Auto {
        return Err(MetaImageError::Unsupported {
            path: path.to_path_buf(),
            what: format!("xform: {:?}", params.xform).to_lowercase(),
            hint: "the sform/qform choice applies to NIfTI files only; use xform: auto",
        });
    }
    let h = read_header(path)?;
    let mut warnings = Vec::new();
    let array = array_fields(path, &h)?;
    let storage = storage_fields(path, &h)?;
    let placement = placement(path, &h, array.ndims, &mut warnings)?;
    let (payload, values) = read_voxels(path, &h, &array, &storage, params.frame, &mut warnings)?;
    let dims = &array.dims;
    let nonfinite = values.iter().filter(|v| !v.is_finite()).count();
    if nonfinite > 0 {
        warnings.push(format!(
            "{nonfinite} voxel(s) are NaN or infinite; they are treated as background"
        ));
    }
    let nz = if array.ndims >= 3 { dims[2] } else { 1 };
    let grid = [dims[0] as usize, dims[1] as usize, nz as usize];
    let volume =
        Volume::new(grid, values, placement.affine).map_err(|_| MetaImageError::BadAffine {
            path: path.to_path_buf(),
            matrix: super::affine_text(&placement.affine),
        })?;
    for w in &warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    let header = header_summary(&h, &array, &storage, placement.spacing, &payload);
    Ok(LoadedVolume {
        volume,
        format: VolumeFormat::MetaImage,
        affine_fields: placement.affine_fields,
        affine_source: AffineSource::MetaImage,
        header,
        warnings,
        nonfinite_voxels: nonfinite,
        dicom: None,
    })
}

/// `ObjectType` (Image), `NDims` (2 to 4), `DimSize`, `ElementNumberOfChannels` (1) and
/// `ElementType`.
fn array_fields(path: &Path, h: &Header) -> Result<Array, MetaImageError> {
    if let Some((_, v)) = h.get(&["ObjectType"])
        && !v.eq_ignore_ascii_case("Image")
    {
        return Err(bad(
            path,
            "ObjectType",
            format!("{v:?} is not an image (expected Image)"),
        ));
    }
    let ndims = match h.get(&["NDims"]) {
        Some((_, v)) => v
            .parse::<usize>()
            .map_err(|_| bad(path, "NDims", format!("{v:?} is not a whole number")))?,
        None => return Err(bad(path, "NDims", "missing".into())),
    };
    if !(2..=4).contains(&ndims) {
        return Err(bad(
            path,
            "NDims",
            format!("{ndims}: only 2D, 3D and 4D images can be read"),
        ));
    }
    let dims: Vec<u64> = match h.get(&["DimSize"]) {
        Some((f, v)) => {
            let xs = numbers(path, f, v, ndims, ndims)?;
            if xs.iter().any(|&x| x < 1.0 || x.fract() != 0.0 || x > 1e12) {
                return Err(bad(
                    path,
                    "DimSize",
                    format!("{v:?}: sizes must be whole numbers >= 1"),
                ));
            }
            xs.iter().map(|&x| x as u64).collect()
        }
        None => return Err(bad(path, "DimSize", "missing".into())),
    };
    if let Some((_, v)) = h.get(&["ElementNumberOfChannels"]) {
        let c = v.parse::<u64>().map_err(|_| {
            bad(
                path,
                "ElementNumberOfChannels",
                format!("{v:?} is not a whole number"),
            )
        })?;
        if c > 1 {
            return Err(MetaImageError::Unsupported {
                path: path.to_path_buf(),
                what: format!("ElementNumberOfChannels = {c} (a multi-component image)"),
                hint: "extract one component to a scalar image first (for example with SimpleITK's VectorIndexSelectionCast)",
            });
        }
    }
    let scalar = match h.get(&["ElementType"]) {
        Some((_, v)) => element_type(v).ok_or_else(|| {
            bad(
                path,
                "ElementType",
                format!(
                    "{v:?} is not a supported scalar type (MET_UCHAR, MET_CHAR, MET_USHORT, MET_SHORT, MET_UINT, MET_INT, MET_ULONG, MET_LONG, MET_ULONG_LONG, MET_LONG_LONG, MET_FLOAT, MET_DOUBLE)"
                ),
            )
        })?,
        None => return Err(bad(path, "ElementType", "missing".into())),
    };
    Ok(Array {
        ndims,
        dims,
        scalar,
    })
}

/// The byte order, compression and ASCII flags, `CompressedDataSize`, `HeaderSize` and
/// `ElementDataFile`.
fn storage_fields(path: &Path, h: &Header) -> Result<Storage, MetaImageError> {
    let flag = |keys: &[&'static str]| -> Result<Option<bool>, MetaImageError> {
        match h.get(keys) {
            Some((f, v)) => parse_bool(v)
                .map(Some)
                .ok_or_else(|| bad(path, f, format!("{v:?} is not True or False"))),
            None => Ok(None),
        }
    };
    let big = flag(&["BinaryDataByteOrderMSB", "ElementByteOrderMSB"])?.unwrap_or(false);
    let compressed = flag(&["CompressedData"])?.unwrap_or(false);
    let binary = flag(&["BinaryData"])?.unwrap_or(true);
    let compressed_size = match h.get(&["CompressedDataSize"]) {
        Some((_, v)) => Some(v.parse::<u64>().map_err(|_| {
            bad(
                path,
                "CompressedDataSize",
                format!("{v:?} is not a whole number"),
            )
        })?),
        None => None,
    };
    let header_size = match h.get(&["HeaderSize"]) {
        Some((_, v)) => v.parse::<i64>().ok().filter(|&x| x >= -1).ok_or_else(|| {
            bad(
                path,
                "HeaderSize",
                format!("{v:?} must be -1 or a byte count"),
            )
        })?,
        None => 0,
    };
    let (data_file, local) = match h.get(&["ElementDataFile"]) {
        Some((_, v)) if v.eq_ignore_ascii_case("LOCAL") => (path.to_path_buf(), true),
        Some((_, v))
            if v.split_whitespace()
                .next()
                .is_some_and(|w| w.eq_ignore_ascii_case("LIST"))
                || (v.contains('%') && v.split_whitespace().count() > 1) =>
        {
            return Err(MetaImageError::Unsupported {
                path: path.to_path_buf(),
                what: format!("ElementDataFile = {v} (the data split over several files)"),
                hint: "write the image as one .mha or one .mhd + .raw (for example with SimpleITK's WriteImage)",
            });
        }
        Some((_, "")) => return Err(bad(path, "ElementDataFile", "empty".into())),
        Some((_, v)) => {
            let f = Path::new(v);
            let f = if f.is_absolute() {
                f.to_path_buf()
            } else {
                path.parent().unwrap_or(Path::new("")).join(f)
            };
            (f, false)
        }
        None => return Err(bad(path, "ElementDataFile", "missing".into())),
    };
    Ok(Storage {
        big,
        compressed,
        binary,
        compressed_size,
        header_size,
        data_file,
        local,
    })
}

/// ITK's placement: `TransformMatrix` (transposed), `ElementSpacing` and `Offset` in LPS, the
/// first three axes spatial (a 4th is frames); a 2D image gets the normal as 3rd axis.
fn placement(
    path: &Path,
    h: &Header,
    ndims: usize,
    warnings: &mut Vec<String>,
) -> Result<Placement, MetaImageError> {
    let spacing = match h.get(&["ElementSpacing", "ElementSize"]) {
        Some((f, v)) => numbers(path, f, v, ndims, ndims)?,
        None => {
            warnings.push("no ElementSpacing or ElementSize: spacing 1 mm assumed".into());
            vec![1.0; ndims]
        }
    };
    let spacing_field = if h.get(&["ElementSpacing"]).is_some() {
        "ElementSpacing"
    } else if h.get(&["ElementSize"]).is_some() {
        "ElementSize"
    } else {
        "spacing 1"
    };
    if spacing[..ndims.min(3)].contains(&0.0) {
        return Err(bad(
            path,
            spacing_field,
            format!("{spacing:?}: a spacing is 0"),
        ));
    }
    let origin_kv = h.get(&["Offset", "Position", "Origin"]);
    let origin = match origin_kv {
        Some((f, v)) => numbers(path, f, v, ndims, ndims)?,
        None => vec![0.0; ndims],
    };
    let matrix_kv = h.get(&["TransformMatrix", "Rotation", "Orientation"]);
    let tm = match matrix_kv {
        Some((f, v)) => numbers(path, f, v, ndims * ndims, ndims)?,
        None => {
            let mut m = vec![0.0; ndims * ndims];
            for i in 0..ndims {
                m[i * ndims + i] = 1.0;
            }
            m
        }
    };
    let sp = ndims.min(3);
    let mut cols = Matrix3::zeros();
    for j in 0..sp {
        for i in 0..sp {
            cols[(i, j)] = tm[ndims * j + i] * spacing[j];
        }
    }
    let mut o = Vector3::zeros();
    for i in 0..sp {
        o[i] = origin[i];
    }
    if ndims == 2 {
        let n = normal_of(cols.column(0).into_owned(), cols.column(1).into_owned());
        cols.set_column(2, &n);
    }
    let affine = ras_affine(cols, o, World::Lps);
    let affine_fields = format!(
        "metaimage: {}+{}+{spacing_field} (LPS)",
        matrix_kv.map_or("identity direction", |(f, _)| f),
        origin_kv.map_or("origin 0", |(f, _)| f),
    );
    Ok(Placement {
        spacing,
        affine,
        affine_fields,
    })
}

/// The payload read and the values of frame `frame` (the sizes checked first).
fn read_voxels(
    path: &Path,
    h: &Header,
    array: &Array,
    s: &Storage,
    frame: usize,
    warnings: &mut Vec<String>,
) -> Result<(Payload, Vec<f32>), MetaImageError> {
    let (ndims, dims) = (array.ndims, &array.dims);
    let (nx, ny) = (dims[0], dims[1]);
    let nz = if ndims >= 3 { dims[2] } else { 1 };
    let frames = if ndims == 4 { dims[3] } else { 1 };
    let frame_values = nx.saturating_mul(ny).saturating_mul(nz);
    let total = rawdata::checked_total(dims, frame_values, array.scalar)
        .map_err(|r| bad(path, "DimSize", r))?;
    if frame as u64 >= frames {
        return Err(MetaImageError::FrameOutOfRange {
            path: path.to_path_buf(),
            frame,
            frames: frames as usize,
        });
    }
    let (base, start) = match (s.header_size, s.local) {
        (-1, _) => (0, Start::End),
        (n, _) if n > 0 => (0, Start::At(n as u64)),
        (_, true) => (h.end, Start::At(0)),
        (_, false) => (0, Start::At(0)),
    };
    let encoding = match (s.binary, s.compressed) {
        (false, true) => {
            return Err(bad(
                path,
                "CompressedData",
                "True with BinaryData = False: compressed ASCII data is not a MetaImage layout"
                    .into(),
            ));
        }
        (false, false) => Encoding::Ascii,
        (true, true) => Encoding::Zlib,
        (true, false) => Encoding::Raw,
    };
    let payload = Payload {
        base,
        start,
        line_skip: 0,
        encoding,
        compressed_size: s.compressed_size,
        skip_decompressed: 0,
        exact: !s.local && s.header_size == 0 && encoding == Encoding::Raw,
        scalar: array.scalar,
        big_endian: s.big,
    };
    let axis = (ndims == 4).then_some(3);
    let keep = rawdata::frame_range(dims, axis, frame as u64, total);
    let values =
        rawdata::read_values(&s.data_file, &payload, total, keep, warnings).map_err(|source| {
            MetaImageError::Data {
                path: path.to_path_buf(),
                place: if s.local {
                    "after the header, ElementDataFile = LOCAL".into()
                } else {
                    format!("ElementDataFile {}", s.data_file.display())
                },
                source,
            }
        })?;
    Ok((
        payload,
        rawdata::pick_frame(values, dims, axis, frame as u64),
    ))
}

/// What `medsurf info` shows of the header, in NIfTI terms.
fn header_summary(
    h: &Header,
    array: &Array,
    s: &Storage,
    spacing: Vec<f64>,
    payload: &Payload,
) -> HeaderSummary {
    let orientation = h
        .get(&["AnatomicalOrientation"])
        .map(|(_, v)| v.to_string());
    let dims = &array.dims;
    HeaderSummary {
        version: 0,
        dims: dims.iter().map(|&d| d as i64).collect(),
        pixdim: spacing,
        qfac: 1.0,
        datatype: array.scalar.nifti_code(),
        datatype_name: array.scalar.name().to_string(),
        sform_code: 0,
        qform_code: 0,
        spatial_unit: "mm".into(),
        scl_slope: 1.0,
        scl_inter: 0.0,
        descrip: orientation
            .map(|o| format!("AnatomicalOrientation = {o}"))
            .unwrap_or_default(),
        byte_order: if s.big {
            ByteOrder::Big
        } else {
            ByteOrder::Little
        },
        gzip: s.compressed,
        vox_offset: match payload.start {
            Start::At(b) => payload.base + b,
            Start::End => 0,
        },
        extensions: 0,
        frames: if array.ndims == 4 {
            dims[3] as usize
        } else {
            1
        },
        sform: None,
        qform: None,
        sform_qform_difference_mm: None,
    }
}
