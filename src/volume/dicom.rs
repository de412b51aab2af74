//! DICOM series (a folder of single-frame image files) into a [`Volume<f32>`] placed in RAS
//! millimetres, as ITK's `ImageSeriesReader` (SimpleITK, 3D Slicer) places it.
//!
//! # What it computes
//! [`load_dicom`] takes a folder, or one file in it, and:
//!
//! 1. finds the DICOM files of the folder (not its sub-folders) by content: the `DICM` magic at
//!    byte 128 of a DICOM Part 10 file (files without that header, such as raw data sets, are
//!    not read); non-image objects (no `Rows` / `Columns`, e.g. a `DICOMDIR`) are skipped;
//! 2. groups them by `SeriesInstanceUID` (0020,000E) and picks one series: the one of
//!    [`LoadParams::series`] when set, else the series of the file given, else the only one. With
//!    several series and no choice it fails with [`DicomError::SeveralSeries`], which lists each
//!    series (UID, modality, description, slice count);
//! 3. checks that the slices fit one grid: same `Rows`, `Columns`, `PixelSpacing`,
//!    `ImageOrientationPatient`, bit layout and transfer syntax; orthonormal orientation cosines;
//! 4. sorts the slices by `ImagePositionPatient` projected on the slice normal
//!    `n = row x column` (the two direction cosines of `ImageOrientationPatient`), ascending —
//!    not by file name or `InstanceNumber` — and checks the spacing: two slices at one position
//!    (several echoes, phases or acquisitions in one series), an uneven gap (a missing slice:
//!    more than 1 % or 0.01 mm from the typical gap) or positions off the normal (gantry tilt,
//!    more than 1 % of the spacing or 0.01 mm) are errors naming the files;
//! 5. reads the pixels of each slice (`dicom-pixeldata`), takes the `BitsStored` bits below
//!    `HighBit` of each 8, 16 or 32-bit value, signed (two's complement) when
//!    `PixelRepresentation` is 1, and applies each slice's own `RescaleSlope` /
//!    `RescaleIntercept` (default 1 / 0) in double precision.
//!
//! Placement (LPS, DICOM's patient coordinates, then RAS = `diag(-1, -1, 1) * LPS`):
//!
//! * voxel axis i runs along a row (the first cosine triple of `ImageOrientationPatient`) with
//!   spacing `PixelSpacing[1]` (the column spacing); axis j runs down the columns (the second
//!   triple) with spacing `PixelSpacing[0]` (the row spacing);
//! * axis k runs along `n`, with spacing `(d_last - d_first) / (slices - 1)` from the projected
//!   positions `d` (not `SliceThickness`, which may differ from the spacing); a single slice
//!   takes `SpacingBetweenSlices`, else 1 mm (as ITK), with a warning;
//! * the origin is the `ImagePositionPatient` of the first slice (the centre of its first
//!   voxel).
//!
//! This is ITK's geometry (origin of the first slice, direction columns row / column / normal,
//! spacing from the first and last positions); `tests/volume_dicom.rs` checks the affine and the
//! voxels against SimpleITK's.
//!
//! Transfer syntaxes: Implicit and Explicit VR Little Endian, Explicit VR Big Endian, Deflated
//! Explicit VR Little Endian, RLE Lossless, and JPEG Baseline / Extended / Lossless (pure Rust
//! decoders of `dicom-transfer-syntax-registry`). JPEG 2000, JPEG-LS, JPEG XL and video
//! syntaxes are refused naming the syntax: convert such series first (for example with
//! `gdcmconv --raw` or dcm2niix).
//!
//! Not read (refused with a message saying so): multi-frame and enhanced files
//! (`NumberOfFrames` > 1 or functional groups), colour images (`SamplesPerPixel` > 1), float
//! pixel data, tilted (sheared) series. A `ModalityLUTSequence` is not applied (a warning says
//! so).
//!
//! # References
//! * DICOM PS3.3 C.7.6.2 (Image Plane Module: `ImagePositionPatient`,
//!   `ImageOrientationPatient`, `PixelSpacing` as row spacing \ column spacing) and C.7.6.3
//!   (Image Pixel Module: `BitsAllocated`, `BitsStored`, `HighBit`, `PixelRepresentation`).
//! * ITK `itkImageSeriesReader.hxx` (`GenerateOutputInformation`: spacing and direction from
//!   the first and last slice) and `itkGDCMSeriesFileNames` (order along the normal).

use super::Volume;
use super::nifti::{
    AffineSource, ByteOrder, HeaderSummary, LoadParams, LoadedVolume, MAX_VOXELS, XformChoice,
};
use super::rawdata::{World, ras_affine};
use super::read::VolumeFormat;
use dicom_dictionary_std::tags;
use dicom_encoding::transfer_syntax::TransferSyntaxIndex;
use dicom_object::{DefaultDicomObject, OpenFileOptions, Tag};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

/// Errors reading a DICOM series. Every variant names the folder or the file.
#[derive(Debug, thiserror::Error)]
pub enum DicomError {
    /// A file or folder cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// A file with the DICOM magic that the parser cannot read.
    #[error("{path}: not a readable DICOM file: {message}")]
    Parse { path: PathBuf, message: String },
    /// The folder holds no DICOM image file.
    #[error("{dir}: no DICOM image in this folder ({reason})")]
    NoImages { dir: PathBuf, reason: String },
    /// Several series and no choice.
    #[error(
        "{dir} holds {count} DICOM series; choose one with --series UID (or `series: UID` in the load stage):{list}"
    )]
    SeveralSeries {
        dir: PathBuf,
        count: usize,
        list: String,
    },
    /// The requested series is not in the folder.
    #[error("{dir}: no series with SeriesInstanceUID {uid}; the folder holds:{list}")]
    SeriesNotFound {
        dir: PathBuf,
        uid: String,
        list: String,
    },
    /// A required field is missing or has an impossible value.
    #[error("{path}: DICOM field {field}: {reason}")]
    BadField {
        path: PathBuf,
        field: &'static str,
        reason: String,
    },
    /// Something medsurf does not read.
    #[error("{path}: {what} is not supported; {hint}")]
    Unsupported {
        path: PathBuf,
        what: String,
        hint: &'static str,
    },
    /// The slices of the series do not form one regular grid.
    #[error("DICOM series {uid} in {dir}: {reason}")]
    Geometry {
        dir: PathBuf,
        uid: String,
        reason: String,
    },
    /// The pixel data cannot be decoded or has the wrong size.
    #[error("{path}: pixel data: {message}")]
    Pixels { path: PathBuf, message: String },
    /// The affine is singular or not finite.
    #[error(
        "DICOM series {uid} in {dir}: the voxel-to-world affine is singular or not finite: rows {matrix}"
    )]
    BadAffine {
        dir: PathBuf,
        uid: String,
        matrix: String,
    },
}

/// What was read of a DICOM series (for `info` and reports).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DicomSeriesInfo {
    /// `SeriesInstanceUID`.
    pub series_uid: String,
    /// `SeriesDescription` (empty when absent).
    pub description: String,
    /// `Modality` (CT, MR, ...).
    pub modality: String,
    /// Number of slices (files) of the series.
    pub slices: usize,
    /// Distance between slices along the normal (mm), from the positions.
    pub slice_spacing: f64,
    /// The transfer syntax (name and UID).
    pub transfer_syntax: String,
    /// The files in slice order (k = 0 first).
    pub files: Vec<String>,
    /// Other series of the folder (UIDs), not read.
    pub other_series: Vec<String>,
}

/// True when `head` (the first bytes of a file) has the DICOM Part 10 magic `DICM` at byte
/// 128.
pub fn has_dicom_magic(head: &[u8]) -> bool {
    head.len() >= 132 && &head[128..132] == b"DICM"
}

fn file_has_magic(path: &Path) -> io::Result<bool> {
    let mut head = Vec::with_capacity(132);
    File::open(path)?.take(132).read_to_end(&mut head)?;
    Ok(has_dicom_magic(&head))
}

/// The files of `dir` (not sub-folders) with the DICOM magic, sorted by name, and the number
/// of other files.
fn dicom_files(dir: &Path) -> Result<(Vec<PathBuf>, usize), DicomError> {
    let io_err = |path: &Path, source| DicomError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    let mut others = 0;
    for entry in std::fs::read_dir(dir).map_err(|e| io_err(dir, e))? {
        let entry = entry.map_err(|e| io_err(dir, e))?;
        let path = entry.path();
        if !path.is_file() {
            continue;
        }
        if file_has_magic(&path).map_err(|e| io_err(&path, e))? {
            files.push(path);
        } else {
            others += 1;
        }
    }
    files.sort();
    Ok((files, others))
}

/// True when `dir` is a folder holding at least one file with the DICOM magic.
pub fn is_dicom_dir(dir: &Path) -> bool {
    dir.is_dir() && dicom_files(dir).is_ok_and(|(f, _)| !f.is_empty())
}

/// The most that deflate can expand data (about 1032:1): the bound on a deflated data set.
const MAX_DEFLATE_RATIO: u64 = 1032;

/// Checks every value length a file declares, before dicom-rs reads it: dicom-rs allocates (and
/// zeroes) each value at the length its header declares, so a few bytes saying "4 GB" would make
/// it take 4 GB. A value cannot be longer than the file (for a deflated data set: than the file
/// can inflate to). The file meta group is walked with dicom-rs's own header decoder, the way
/// dicom-rs reads it (PS3.10 7.1); the data set with its token reader, which yields each header
/// before reading its
/// value, through the whole file (elements after the pixel data too: the pixel reader reads
/// them). Whatever does not parse is left for dicom-rs to report.
fn check_lengths(path: &Path) -> Result<(), DicomError> {
    use std::io::{BufReader, Seek, SeekFrom};
    let mut file = File::open(path).map_err(|source| io_error(path, source))?;
    let file_len = file
        .metadata()
        .map_err(|source| io_error(path, source))?
        .len();
    let Some((start, ts_uid)) = check_meta_lengths(path, &mut file, file_len)? else {
        return Ok(());
    };
    let Some(ts) = ts_uid.and_then(|uid| TransferSyntaxRegistry.get(&uid)) else {
        return Ok(());
    };
    if start >= file_len {
        return Ok(());
    }
    file.seek(SeekFrom::Start(start))
        .map_err(|source| io_error(path, source))?;
    check_dataset_lengths(path, BufReader::new(file), file_len, ts)
}

/// A [`DicomError::Io`] of `path`.
fn io_error(path: &Path, source: io::Error) -> DicomError {
    DicomError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The error of a value length beyond `bound`, the most that `of` can hold.
fn too_long(path: &Path, what: String, len: u64, bound: u64, of: &str) -> DicomError {
    DicomError::Parse {
        path: path.to_path_buf(),
        message: format!(
            "{what} declares a value of {len} bytes, more than {of} ({bound} bytes): the file is truncated or damaged"
        ),
    }
}

/// The file meta group, read as dicom-rs reads it (its own explicit VR little endian header
/// decoder): after the preamble and magic, (0002,0000) with the group's length, then elements
/// until that many bytes are read, each no longer than the file. Returns where the data set
/// starts and the transfer syntax UID, or `None` when the group does not parse.
fn check_meta_lengths(
    path: &Path,
    file: &mut File,
    file_len: u64,
) -> Result<Option<(u64, Option<String>)>, DicomError> {
    use dicom_encoding::Decode;
    use std::io::BufReader;
    let io_err = |source| io_error(path, source);
    let mut head = Vec::new();
    (&mut *file)
        .take(132)
        .read_to_end(&mut head)
        .map_err(io_err)?;
    if !has_dicom_magic(&head) {
        return Ok(None);
    }
    let mut meta = BufReader::new(file);
    let decoder = dicom_encoding::decode::file_header_decoder();
    let mut pos = 132u64;
    let Ok((first, n)) = decoder.decode_header(&mut meta) else {
        return Ok(None);
    };
    pos += n as u64;
    let mut word = [0u8; 4];
    if first.tag != Tag(0x0002, 0x0000)
        || first.len.get() != Some(4)
        || meta.read_exact(&mut word).is_err()
    {
        return Ok(None);
    }
    pos += 4;
    let group_length = u64::from(u32::from_le_bytes(word));
    let mut read = 0u64;
    let mut ts_uid = None;
    while read < group_length {
        let Ok((h, n)) = decoder.decode_header(&mut meta) else {
            return Ok(None);
        };
        let Some(len) = h.len.get().map(u64::from) else {
            return Ok(None);
        };
        if len > file_len {
            let what = format!(
                "file meta element ({:04X},{:04X})",
                h.tag.group(),
                h.tag.element()
            );
            return Err(too_long(path, what, len, file_len, "the whole file"));
        }
        let mut value = Vec::new();
        if (&mut meta)
            .take(len)
            .read_to_end(&mut value)
            .map_err(io_err)?
            < len as usize
        {
            return Ok(None);
        }
        if h.tag == Tag(0x0002, 0x0010) {
            let uid = String::from_utf8_lossy(&value);
            ts_uid = Some(uid.trim_end_matches(['\0', ' ']).to_string());
        }
        read += n as u64 + len;
        pos += n as u64 + len;
    }
    Ok(Some((pos, ts_uid)))
}

/// The data set from `src` (standing at its start) with dicom-rs's token reader, which yields
/// each header before reading its value: no element or item longer than the file (for a
/// deflated data set: than the file can inflate to).
fn check_dataset_lengths(
    path: &Path,
    src: std::io::BufReader<File>,
    file_len: u64,
    ts: &dicom_encoding::TransferSyntax,
) -> Result<(), DicomError> {
    use dicom_encoding::transfer_syntax::Codec;
    use dicom_parser::dataset::{DataSetReader, DataToken};
    let (reader, bound, of): (Box<dyn Read>, u64, &str) = match ts.codec() {
        Codec::Dataset(Some(adapter)) => (
            adapter.adapt_reader(Box::new(src)),
            file_len.saturating_mul(MAX_DEFLATE_RATIO),
            "a deflated file of this size can hold",
        ),
        Codec::Dataset(None) => return Ok(()),
        _ => (Box::new(src), file_len, "the whole file"),
    };
    let Ok(tokens) = DataSetReader::new_with_ts(reader, ts) else {
        return Ok(());
    };
    for token in tokens {
        let Ok(token) = token else {
            return Ok(());
        };
        match token {
            DataToken::ElementHeader(h) => {
                if let Some(len) = h.len.get()
                    && u64::from(len) > bound
                {
                    let what = format!("element ({:04X},{:04X})", h.tag.group(), h.tag.element());
                    return Err(too_long(path, what, u64::from(len), bound, of));
                }
            }
            DataToken::ItemStart { len } => {
                if let Some(len) = len.get()
                    && u64::from(len) > bound
                {
                    return Err(too_long(path, "an item".into(), u64::from(len), bound, of));
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// The header fields of one image file that place and decode it.
#[derive(Debug, Clone)]
struct Slice {
    file: PathBuf,
    series_uid: String,
    description: String,
    modality: String,
    transfer_syntax: String,
    rows: u32,
    cols: u32,
    position: Option<Vector3<f64>>,
    orientation: Option<[f64; 6]>,
    /// (row spacing, column spacing).
    pixel_spacing: Option<[f64; 2]>,
    spacing_between: Option<f64>,
    thickness: Option<f64>,
    bits_allocated: u16,
    bits_stored: u16,
    high_bit: u16,
    signed: bool,
    samples: u16,
    photometric: String,
    frames: u32,
    enhanced: bool,
    modality_lut: bool,
    float_pixels: bool,
    slope: f64,
    intercept: f64,
    /// The file's length in bytes (what its pixel data can hold).
    file_len: u64,
}

type Obj = DefaultDicomObject;

fn text(obj: &Obj, tag: Tag) -> String {
    obj.get(tag)
        .and_then(|e| e.to_str().ok())
        .map(|s| {
            s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
                .to_string()
        })
        .unwrap_or_default()
}

fn floats(
    obj: &Obj,
    path: &Path,
    tag: Tag,
    field: &'static str,
    n: usize,
) -> Result<Option<Vec<f64>>, DicomError> {
    let Some(e) = obj.get(tag) else {
        return Ok(None);
    };
    if e.header().len.0 == 0 {
        return Ok(None);
    }
    let xs = e.to_multi_float64().map_err(|err| DicomError::BadField {
        path: path.to_path_buf(),
        field,
        reason: format!("not a list of numbers ({err})"),
    })?;
    if xs.len() != n || xs.iter().any(|x| !x.is_finite()) {
        return Err(DicomError::BadField {
            path: path.to_path_buf(),
            field,
            reason: format!("{xs:?}: expected {n} finite numbers"),
        });
    }
    Ok(Some(xs))
}

fn uint(obj: &Obj, path: &Path, tag: Tag, field: &'static str) -> Result<Option<u32>, DicomError> {
    match obj.get(tag) {
        None => Ok(None),
        Some(e) if e.header().len.0 == 0 => Ok(None),
        Some(e) => e
            .to_int::<u32>()
            .map(Some)
            .map_err(|err| DicomError::BadField {
                path: path.to_path_buf(),
                field,
                reason: format!("not a whole number ({err})"),
            }),
    }
}

fn open_header(path: &Path) -> Result<Obj, DicomError> {
    check_lengths(path)?;
    OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(path)
        .map_err(|e| DicomError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}

/// The header of one file, `None` when it is not an image (no `Rows` / `Columns`).
fn read_slice(path: &Path) -> Result<Option<Slice>, DicomError> {
    let obj = open_header(path)?;
    let p = path.to_path_buf();
    let (Some(rows), Some(cols)) = (
        uint(&obj, path, tags::ROWS, "Rows (0028,0010)")?,
        uint(&obj, path, tags::COLUMNS, "Columns (0028,0011)")?,
    ) else {
        return Ok(None);
    };
    if rows == 0 || cols == 0 {
        return Err(DicomError::BadField {
            path: p,
            field: "Rows (0028,0010) / Columns (0028,0011)",
            reason: format!("{rows} x {cols}: an image needs at least one row and column"),
        });
    }
    let (bits_allocated, bits_stored, high_bit, signed) = bit_layout(&obj, path)?;
    let one = |tag, field| -> Result<Option<f64>, DicomError> {
        Ok(floats(&obj, path, tag, field, 1)?.map(|v| v[0]))
    };
    let slope = one(tags::RESCALE_SLOPE, "RescaleSlope (0028,1053)")?.unwrap_or(1.0);
    if slope == 0.0 {
        return Err(DicomError::BadField {
            path: p,
            field: "RescaleSlope (0028,1053)",
            reason: "0: every voxel would have the same value".into(),
        });
    }
    let ts = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches('\0')
        .to_string();
    Ok(Some(Slice {
        file: p.clone(),
        series_uid: text(&obj, tags::SERIES_INSTANCE_UID),
        description: text(&obj, tags::SERIES_DESCRIPTION),
        modality: text(&obj, tags::MODALITY),
        transfer_syntax: ts,
        rows,
        cols,
        position: floats(
            &obj,
            path,
            tags::IMAGE_POSITION_PATIENT,
            "ImagePositionPatient (0020,0032)",
            3,
        )?
        .map(|v| Vector3::new(v[0], v[1], v[2])),
        orientation: floats(
            &obj,
            path,
            tags::IMAGE_ORIENTATION_PATIENT,
            "ImageOrientationPatient (0020,0037)",
            6,
        )?
        .map(|v| std::array::from_fn(|i| v[i])),
        pixel_spacing: floats(
            &obj,
            path,
            tags::PIXEL_SPACING,
            "PixelSpacing (0028,0030)",
            2,
        )?
        .map(|v| [v[0], v[1]]),
        spacing_between: one(
            tags::SPACING_BETWEEN_SLICES,
            "SpacingBetweenSlices (0018,0088)",
        )?,
        thickness: one(tags::SLICE_THICKNESS, "SliceThickness (0018,0050)")?,
        bits_allocated,
        bits_stored,
        high_bit,
        signed,
        samples: uint(
            &obj,
            path,
            tags::SAMPLES_PER_PIXEL,
            "SamplesPerPixel (0028,0002)",
        )?
        .unwrap_or(1) as u16,
        photometric: text(&obj, tags::PHOTOMETRIC_INTERPRETATION),
        frames: uint(
            &obj,
            path,
            tags::NUMBER_OF_FRAMES,
            "NumberOfFrames (0028,0008)",
        )?
        .unwrap_or(1),
        enhanced: obj
            .get(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
            .is_some()
            || obj.get(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE).is_some(),
        modality_lut: obj.get(tags::MODALITY_LUT_SEQUENCE).is_some(),
        float_pixels: obj.get(tags::FLOAT_PIXEL_DATA).is_some()
            || obj.get(tags::DOUBLE_FLOAT_PIXEL_DATA).is_some(),
        slope,
        intercept: one(tags::RESCALE_INTERCEPT, "RescaleIntercept (0028,1052)")?.unwrap_or(0.0),
        file_len: std::fs::metadata(path)
            .map_err(|source| DicomError::Io {
                path: p.clone(),
                source,
            })?
            .len(),
    }))
}

/// `BitsAllocated`, `BitsStored` (default: all), `HighBit` (default: `BitsStored - 1`) and
/// whether `PixelRepresentation` says signed.
fn bit_layout(obj: &Obj, path: &Path) -> Result<(u16, u16, u16, bool), DicomError> {
    let missing = |field: &'static str| DicomError::BadField {
        path: path.to_path_buf(),
        field,
        reason: "missing".into(),
    };
    let bits_allocated = uint(obj, path, tags::BITS_ALLOCATED, "BitsAllocated (0028,0100)")?
        .ok_or_else(|| missing("BitsAllocated (0028,0100)"))? as u16;
    let bits_stored = uint(obj, path, tags::BITS_STORED, "BitsStored (0028,0101)")?
        .map_or(bits_allocated, |b| b as u16);
    let high_bit = uint(obj, path, tags::HIGH_BIT, "HighBit (0028,0102)")?
        .map_or(bits_stored.saturating_sub(1), |b| b as u16);
    let signed = uint(
        obj,
        path,
        tags::PIXEL_REPRESENTATION,
        "PixelRepresentation (0028,0103)",
    )?
    .ok_or_else(|| missing("PixelRepresentation (0028,0103)"))?
        == 1;
    Ok((bits_allocated, bits_stored, high_bit, signed))
}

/// One line per series: UID, modality, description, slice count.
fn series_list(groups: &BTreeMap<String, Vec<Slice>>) -> String {
    let mut s = String::new();
    for (uid, slices) in groups {
        let first = &slices[0];
        let _ = write!(
            s,
            "\n  {} ({}, {:?}, {} slice{})",
            if uid.is_empty() {
                "(no SeriesInstanceUID)"
            } else {
                uid
            },
            if first.modality.is_empty() {
                "modality ?"
            } else {
                &first.modality
            },
            first.description,
            slices.len(),
            if slices.len() == 1 { "" } else { "s" }
        );
    }
    s
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// The geometry of a sorted series.
struct Grid {
    /// Slices in k order.
    order: Vec<usize>,
    spacing_k: f64,
    normal: Vector3<f64>,
    row: Vector3<f64>,
    col: Vector3<f64>,
    /// (row spacing, column spacing).
    pixel_spacing: [f64; 2],
    warnings: Vec<String>,
}

/// Pixel data of at least this many bytes per slice must be within [`MAX_COMPRESSION`] of the
/// file's length when it is compressed (the threshold of dicom-rs's own guard).
const LARGE_SLICE_BYTES: u64 = 16 << 20;

/// The most a compressed slice (RLE, JPEG, deflate) may expand: the ratio above which dicom-rs's
/// JPEG decoder refuses a large frame (RLE's PackBits cannot exceed 64:1 at all).
const MAX_COMPRESSION: u64 = 64;

/// Checks, before any voxel is allocated, that the file can hold the pixel data its header
/// announces (Rows x Columns x BitsAllocated/8 bytes): uncompressed, the file must be at least
/// that long; compressed, a large slice ([`LARGE_SLICE_BYTES`] or more) may expand at most
/// [`MAX_COMPRESSION`] times. A header of a few bytes thus never makes the reader allocate
/// gigabytes for the volume.
fn pixel_bytes_fit(s: &Slice) -> Result<(), DicomError> {
    let need = u64::from(s.rows) * u64::from(s.cols) * u64::from(s.bits_allocated / 8).max(1);
    let plain = TransferSyntaxRegistry
        .get(&s.transfer_syntax)
        .is_some_and(|ts| ts.is_codec_free());
    let fits = if plain {
        need <= s.file_len
    } else {
        need < LARGE_SLICE_BYTES || need <= s.file_len.saturating_mul(MAX_COMPRESSION)
    };
    if fits {
        return Ok(());
    }
    Err(DicomError::Pixels {
        path: s.file.clone(),
        message: format!(
            "Rows x Columns x BitsAllocated/8 = {} x {} x {} = {need} bytes, but the file has {} bytes{}: the file is truncated or the header is wrong",
            s.rows,
            s.cols,
            s.bits_allocated / 8,
            s.file_len,
            if plain {
                String::new()
            } else {
                format!(" (compressed data expands at most {MAX_COMPRESSION} times)")
            }
        ),
    })
}

/// A [`DicomError::Geometry`] of the series `uid` in `dir`.
fn geometry_error(dir: &Path, uid: &str, reason: String) -> DicomError {
    DicomError::Geometry {
        dir: dir.to_path_buf(),
        uid: uid.to_string(),
        reason,
    }
}

/// Checks that `slices` form one regular grid and sorts them along the normal.
fn grid(dir: &Path, uid: &str, slices: &[Slice]) -> Result<Grid, DicomError> {
    let first = &slices[0];
    let mut warnings = Vec::new();
    for s in slices {
        check_slice(s)?;
        same_layout(dir, uid, first, s)?;
    }
    let InPlane {
        row,
        col,
        normal,
        pixel_spacing,
    } = in_plane(first, &mut warnings)?;

    // --- order along the normal
    let d: Vec<f64> = slices
        .iter()
        .map(|s| s.position.unwrap().dot(&normal))
        .collect();
    let mut order: Vec<usize> = (0..slices.len()).collect();
    order.sort_by(|&a, &b| {
        d[a].total_cmp(&d[b])
            .then_with(|| slices[a].file.cmp(&slices[b].file))
    });
    let spacing_k = if order.len() == 1 {
        single_slice_spacing(first, &mut warnings)
    } else {
        slice_spacing(dir, uid, slices, &order, &d, normal)?
    };
    Ok(Grid {
        order,
        spacing_k,
        normal,
        row,
        col,
        pixel_spacing,
        warnings,
    })
}

/// A slice medsurf can read: single-frame, grey-level, 8/16/32-bit integer pixels whose bits
/// fit, placed (`ImagePositionPatient`, `ImageOrientationPatient`).
fn check_slice(s: &Slice) -> Result<(), DicomError> {
    let p = || s.file.clone();
    if s.enhanced || s.frames > 1 {
        return Err(DicomError::Unsupported {
            path: p(),
            what: format!(
                "a multi-frame or enhanced DICOM image (NumberOfFrames = {}{})",
                s.frames,
                if s.enhanced {
                    ", functional groups"
                } else {
                    ""
                }
            ),
            hint: "convert it to NIfTI first (for example with dcm2niix) or to single-frame files",
        });
    }
    if s.samples != 1 {
        return Err(DicomError::Unsupported {
            path: p(),
            what: format!(
                "a colour image (SamplesPerPixel = {}, PhotometricInterpretation {})",
                s.samples, s.photometric
            ),
            hint: "medsurf reads grey-level (MONOCHROME1/2) images only",
        });
    }
    if s.float_pixels {
        return Err(DicomError::Unsupported {
            path: p(),
            what: "float pixel data".into(),
            hint: "convert the series to NIfTI first",
        });
    }
    if !matches!(s.bits_allocated, 8 | 16 | 32) {
        return Err(DicomError::Unsupported {
            path: p(),
            what: format!("BitsAllocated = {}", s.bits_allocated),
            hint: "medsurf reads 8, 16 and 32-bit pixels",
        });
    }
    pixel_bytes_fit(s)?;
    if s.bits_stored == 0
        || s.bits_stored > s.bits_allocated
        || s.high_bit >= s.bits_allocated
        || s.high_bit + 1 < s.bits_stored
    {
        return Err(DicomError::BadField {
            path: p(),
            field: "BitsStored (0028,0101) / HighBit (0028,0102)",
            reason: format!(
                "BitsStored {} with HighBit {} do not fit BitsAllocated {}",
                s.bits_stored, s.high_bit, s.bits_allocated
            ),
        });
    }
    if s.position.is_none() {
        return Err(DicomError::BadField {
            path: p(),
            field: "ImagePositionPatient (0020,0032)",
            reason: "missing: the slice cannot be placed (a secondary capture or a derived image?)"
                .into(),
        });
    }
    if s.orientation.is_none() {
        return Err(DicomError::BadField {
            path: p(),
            field: "ImageOrientationPatient (0020,0037)",
            reason: "missing: the slice cannot be placed".into(),
        });
    }
    Ok(())
}

/// The same grid and layout as the first slice: rows and columns, orientation, pixel spacing,
/// bit layout.
fn same_layout(dir: &Path, uid: &str, first: &Slice, s: &Slice) -> Result<(), DicomError> {
    let differs = |what: &str, a: String, b: String| {
        geometry_error(
            dir,
            uid,
            format!(
                "{} has {what} {b} but {} has {a}: the files do not form one volume (remove the odd file, or split the series)",
                name_of(&s.file),
                name_of(&first.file)
            ),
        )
    };
    if (s.rows, s.cols) != (first.rows, first.cols) {
        return Err(differs(
            "Rows x Columns",
            format!("{} x {}", first.rows, first.cols),
            format!("{} x {}", s.rows, s.cols),
        ));
    }
    let (o, o0) = (s.orientation.unwrap(), first.orientation.unwrap());
    if o.iter().zip(&o0).any(|(a, b)| (a - b).abs() > 1e-4) {
        return Err(differs(
            "ImageOrientationPatient",
            format!("{o0:?}"),
            format!("{o:?}"),
        ));
    }
    let (ps, ps0) = (s.pixel_spacing, first.pixel_spacing);
    let ps_differ = match (ps, ps0) {
        (Some(a), Some(b)) => a
            .iter()
            .zip(&b)
            .any(|(x, y)| (x - y).abs() > 1e-4 * x.abs().max(y.abs())),
        (None, None) => false,
        _ => true,
    };
    if ps_differ {
        return Err(differs(
            "PixelSpacing",
            format!("{ps0:?}"),
            format!("{ps:?}"),
        ));
    }
    let layout = |s: &Slice| (s.bits_allocated, s.bits_stored, s.high_bit, s.signed);
    if layout(s) != layout(first) {
        let text = |s: &Slice| {
            format!(
                "{}/{}/{}/{}",
                s.bits_allocated, s.bits_stored, s.high_bit, s.signed as u8
            )
        };
        return Err(differs(
            "BitsAllocated/BitsStored/HighBit/PixelRepresentation",
            text(first),
            text(s),
        ));
    }
    Ok(())
}

/// The in-plane geometry of the first slice: the row and column cosines (orthogonal unit
/// vectors), the slice normal and the pixel spacing (1 mm, with a warning, when absent).
fn in_plane(first: &Slice, warnings: &mut Vec<String>) -> Result<InPlane, DicomError> {
    let o = first.orientation.unwrap();
    let row = Vector3::new(o[0], o[1], o[2]);
    let col = Vector3::new(o[3], o[4], o[5]);
    if (row.norm() - 1.0).abs() > 1e-3
        || (col.norm() - 1.0).abs() > 1e-3
        || row.dot(&col).abs() > 1e-3
    {
        return Err(DicomError::BadField {
            path: first.file.clone(),
            field: "ImageOrientationPatient (0020,0037)",
            reason: format!("{o:?}: the row and column cosines must be orthogonal unit vectors"),
        });
    }
    let (row, col) = (row.normalize(), col.normalize());
    let normal = row.cross(&col).normalize();
    let pixel_spacing = match first.pixel_spacing {
        Some(ps) if ps[0] > 0.0 && ps[1] > 0.0 => ps,
        Some(ps) => {
            return Err(DicomError::BadField {
                path: first.file.clone(),
                field: "PixelSpacing (0028,0030)",
                reason: format!("{ps:?}: spacings must be positive"),
            });
        }
        None => {
            warnings.push("no PixelSpacing: 1 mm assumed within the slices".into());
            [1.0, 1.0]
        }
    };
    Ok(InPlane {
        row,
        col,
        normal,
        pixel_spacing,
    })
}

/// The in-plane geometry of a series.
struct InPlane {
    row: Vector3<f64>,
    col: Vector3<f64>,
    normal: Vector3<f64>,
    pixel_spacing: [f64; 2],
}

/// The spacing along the normal of a single slice, as ITK (GDCM): SpacingBetweenSlices, else
/// 1 mm; never SliceThickness. With a warning saying which.
fn single_slice_spacing(first: &Slice, warnings: &mut Vec<String>) -> f64 {
    let (v, what) = match first.spacing_between {
        Some(v) if v > 0.0 => (v, format!("SpacingBetweenSlices, {v} mm")),
        _ => (1.0, "1 mm (no SpacingBetweenSlices; as ITK)".to_string()),
    };
    warnings.push(format!(
        "a single slice: its spacing along the normal is {what}{}",
        first
            .thickness
            .map(|t| format!("; SliceThickness is {t} mm"))
            .unwrap_or_default()
    ));
    v
}

/// The spacing along the normal of several slices (`order`: sorted by `d`, their distances
/// along `normal`): distinct positions, even gaps, and all on the line along the normal (no
/// gantry tilt).
fn slice_spacing(
    dir: &Path,
    uid: &str,
    slices: &[Slice],
    order: &[usize],
    d: &[f64],
    normal: Vector3<f64>,
) -> Result<f64, DicomError> {
    let n = order.len();
    let geo = |reason: String| geometry_error(dir, uid, reason);
    let gaps: Vec<f64> = order.windows(2).map(|w| d[w[1]] - d[w[0]]).collect();
    let name = |i: usize| name_of(&slices[order[i]].file);
    if let Some(i) = gaps.iter().position(|&g| g < 1e-3) {
        return Err(geo(format!(
            "{} and {} are at the same position ({:.4} mm along the slice normal): several acquisitions, echoes or time points share this series; medsurf reads one 3D volume (split the series, e.g. with dcm2niix)",
            name(i),
            name(i + 1),
            d[order[i]]
        )));
    }
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let typical = sorted[sorted.len() / 2];
    let tol = (0.01 * typical).max(0.01);
    if let Some(i) = gaps.iter().position(|&g| (g - typical).abs() > tol) {
        return Err(geo(format!(
            "uneven slice spacing: {} and {} are {:.4} mm apart along the slice normal, the other slices {:.4} mm{}; medsurf reads equally spaced slices only",
            name(i),
            name(i + 1),
            gaps[i],
            typical,
            if gaps[i] > typical {
                " (a missing slice?)"
            } else {
                ""
            }
        )));
    }
    let spacing = (d[order[n - 1]] - d[order[0]]) / (n - 1) as f64;
    let p0 = slices[order[0]].position.unwrap();
    let tol = (0.01 * spacing).max(0.01);
    for (i, &s) in order.iter().enumerate() {
        let off = slices[s].position.unwrap() - p0;
        let perp = off - normal * off.dot(&normal);
        if perp.norm() > tol {
            return Err(geo(format!(
                "the slice positions do not lie along the slice normal: {} is {:.4} mm beside the line through {} (gantry tilt or a sheared acquisition, slice {i} of {n}); medsurf does not resample tilted series: correct the tilt first (for example with dcm2niix)",
                name(i),
                perp.norm(),
                name(0)
            )));
        }
    }
    Ok(spacing)
}

/// The stored integer values of one frame as `f64`: the `bits_stored` bits ending at
/// `high_bit` of each `bits_allocated`-bit little-endian (native) cell, two's complement when
/// `signed`.
pub(crate) fn stored_values(
    bytes: &[u8],
    bits_allocated: u16,
    bits_stored: u16,
    high_bit: u16,
    signed: bool,
) -> Vec<f64> {
    let shift = u32::from(high_bit + 1 - bits_stored);
    let bits = u32::from(bits_stored);
    let mask: u64 = if bits >= 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    };
    let conv = |cell: u64| -> f64 {
        let v = (cell >> shift) & mask;
        if signed && bits < 64 && v >> (bits - 1) & 1 == 1 {
            (v as i64 - (1i64 << bits)) as f64
        } else {
            v as f64
        }
    };
    match bits_allocated {
        8 => bytes.iter().map(|&b| conv(u64::from(b))).collect(),
        16 => bytes
            .chunks_exact(2)
            .map(|c| conv(u64::from(u16::from_ne_bytes([c[0], c[1]]))))
            .collect(),
        _ => bytes
            .chunks_exact(4)
            .map(|c| conv(u64::from(u32::from_ne_bytes([c[0], c[1], c[2], c[3]]))))
            .collect(),
    }
}

/// Checks an RLE Lossless fragment (PS3.5 Annex G) before dicom-rs decodes it: its header must
/// fit the fragment and each segment the image needs must decode (PackBits, G.3.1) to at least
/// Rows x Columns bytes. dicom-rs 0.10 panics on a fragment shorter than its header and indexes
/// out of bounds on a short segment (both found by the fuzzer).
fn check_rle_fragment(f: &[u8], rows: u32, cols: u32, bits_allocated: u16) -> Result<(), String> {
    let u32_at = |i: usize| u32::from_le_bytes([f[i], f[i + 1], f[i + 2], f[i + 3]]);
    if f.len() < 4 {
        return Err(format!("{} bytes, shorter than its header", f.len()));
    }
    let n = u64::from(u32_at(0));
    if 4 * (n + 1) > f.len() as u64 {
        return Err(format!(
            "the header lists {n} segments, more than its {} bytes hold",
            f.len()
        ));
    }
    let n = n as usize;
    let mut offsets: Vec<usize> = (0..n).map(|k| u32_at(4 + 4 * k) as usize).collect();
    offsets.push(f.len());
    let need = u64::from(rows) * u64::from(cols);
    let segments = usize::from(bits_allocated / 8).max(1);
    for k in 0..segments.min(n) {
        let Some(seg) = f.get(offsets[k]..offsets[k + 1]) else {
            return Err(format!("segment {k} lies outside the fragment"));
        };
        // The bytes the segment decodes to, as a PackBits reader counts them.
        let (mut got, mut at) = (0u64, 0usize);
        while at < seg.len() {
            let h = seg[at] as i8;
            at += 1;
            if h == -128 {
                continue;
            }
            if h < 0 {
                if at >= seg.len() {
                    break;
                }
                got += (1 - i64::from(h)) as u64;
                at += 1;
            } else {
                let run = (h as usize + 1).min(seg.len() - at);
                got += run as u64;
                at += h as usize + 1;
            }
        }
        if got < need {
            return Err(format!(
                "segment {k} decodes to {got} bytes, but Rows x Columns = {rows} x {cols} need {need}"
            ));
        }
    }
    Ok(())
}

/// The voxel values of one slice (rows x columns, column index fastest), rescaled.
fn slice_pixels(s: &Slice) -> Result<Vec<f32>, DicomError> {
    let obj = dicom_object::open_file(&s.file).map_err(|e| DicomError::Parse {
        path: s.file.clone(),
        message: e.to_string(),
    })?;
    let px = |message: String| DicomError::Pixels {
        path: s.file.clone(),
        message,
    };
    if obj.get(tags::PIXEL_DATA).is_none() {
        return Err(px(
            if obj.get(tags::FLOAT_PIXEL_DATA).is_some()
                || obj.get(tags::DOUBLE_FLOAT_PIXEL_DATA).is_some()
            {
                "float pixel data is not supported; convert the series to NIfTI first".into()
            } else {
                "no PixelData (7FE0,0010) element".into()
            },
        ));
    }
    if s.transfer_syntax == dicom_dictionary_std::uids::RLE_LOSSLESS
        && let Some(fragments) = obj
            .get(tags::PIXEL_DATA)
            .and_then(|e| e.value().fragments())
    {
        for (i, f) in fragments.iter().enumerate() {
            check_rle_fragment(f, s.rows, s.cols, s.bits_allocated)
                .map_err(|m| px(format!("RLE fragment {i}: {m}; the file is damaged")))?;
        }
    }
    let decoded = obj
        .decode_pixel_data()
        .map_err(|e| px(format!("cannot decode ({e})")))?;
    let n = s.rows as usize * s.cols as usize;
    let need = n * usize::from(s.bits_allocated / 8);
    let data = decoded.data();
    if data.len() < need {
        return Err(px(format!(
            "{} bytes but Rows x Columns x BitsAllocated/8 = {} x {} x {} need {need}: the file is truncated or the header is wrong",
            data.len(),
            s.rows,
            s.cols,
            s.bits_allocated / 8
        )));
    }
    let stored = stored_values(
        &data[..need],
        s.bits_allocated,
        s.bits_stored,
        s.high_bit,
        s.signed,
    );
    Ok(stored
        .into_iter()
        .map(|v| (v * s.slope + s.intercept) as f32)
        .collect())
}

/// The transfer syntax's name, and whether its pixel data can be decoded here.
fn syntax(uid: &str) -> (String, bool) {
    match TransferSyntaxRegistry.get(uid) {
        Some(ts) => (format!("{} ({uid})", ts.name()), ts.can_decode_all()),
        None => (format!("unknown transfer syntax {uid}"), false),
    }
}

/// Reads one DICOM series (see the module documentation) into RAS world coordinates.
///
/// # Parameters
/// * `path`: a folder of DICOM files, or one file in it (its series is read unless
///   `params.series` names another).
/// * `params`: `series` picks the series by `SeriesInstanceUID`; `xform` must be `auto` and
///   `frame` 0.
///
/// # Errors
/// A [`DicomError`] naming the folder or file: no DICOM image, several series and no choice,
/// missing or inconsistent fields, duplicate / uneven / tilted slice positions, multi-frame,
/// colour or compressed data that cannot be decoded here.
pub fn load_dicom(path: &Path, params: &LoadParams) -> Result<LoadedVolume, DicomError> {
    let (dir, given) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf();
        (dir, Some(path.to_path_buf()))
    };
    if params.xform != XformChoice::Auto {
        return Err(DicomError::Unsupported {
            path: path.to_path_buf(),
            what: format!("xform: {:?}", params.xform).to_lowercase(),
            hint: "the sform/qform choice applies to NIfTI files only; use xform: auto",
        });
    }
    if params.frame != 0 {
        return Err(DicomError::Unsupported {
            path: path.to_path_buf(),
            what: format!("frame {} of a DICOM series", params.frame),
            hint: "a DICOM series is one 3D volume here; use frame 0",
        });
    }
    let (mut groups, skipped) = series_of_folder(&dir)?;
    let wanted = params.series.as_deref().map(str::trim);
    let uid = pick_series(&dir, &groups, wanted, given.as_deref())?;
    let other_series: Vec<String> = groups.keys().filter(|k| **k != uid).cloned().collect();
    let slices = groups.remove(&uid).unwrap_or_default();
    check_transfer_syntaxes(&slices)?;
    let g = grid(&dir, &uid, &slices)?;
    let mut warnings = g.warnings.clone();
    if skipped > 0 {
        warnings.push(format!(
            "{skipped} DICOM file(s) without Rows / Columns (not images) were skipped"
        ));
    }
    if !other_series.is_empty() {
        tracing::info!(
            "{}: reading series {uid}; {} other series in the folder",
            dir.display(),
            other_series.len()
        );
    }
    let first = &slices[0];
    if slices.iter().any(|s| s.modality_lut) {
        warnings.push(
            "a ModalityLUTSequence is present but not applied (RescaleSlope / RescaleIntercept are)"
                .into(),
        );
    }
    if first.photometric == "MONOCHROME1" {
        warnings.push(
            "PhotometricInterpretation MONOCHROME1: values are kept as stored (viewers show low values bright); thresholds apply to the stored, rescaled values"
                .into(),
        );
    }
    let values = series_pixels(&dir, &uid, &slices, &g.order)?;

    // --- placement
    let (nx, ny, nz) = (first.cols as usize, first.rows as usize, slices.len());
    let [ps_row, ps_col] = g.pixel_spacing;
    let columns = Matrix3::from_columns(&[g.row * ps_col, g.col * ps_row, g.normal * g.spacing_k]);
    let origin = slices[g.order[0]].position.unwrap();
    let affine = ras_affine(columns, origin, World::Lps);
    let volume = Volume::new([nx, ny, nz], values, affine).map_err(|_| DicomError::BadAffine {
        dir: dir.clone(),
        uid: uid.clone(),
        matrix: super::affine_text(&affine),
    })?;
    for w in &warnings {
        tracing::warn!("{}: {w}", dir.display());
    }
    let (ts_name, _) = syntax(&first.transfer_syntax);
    let info = DicomSeriesInfo {
        series_uid: uid.clone(),
        description: first.description.clone(),
        modality: first.modality.clone(),
        slices: nz,
        slice_spacing: g.spacing_k,
        transfer_syntax: ts_name,
        files: g.order.iter().map(|&i| name_of(&slices[i].file)).collect(),
        other_series,
    };
    let nonfinite = volume.data().iter().filter(|v| !v.is_finite()).count();
    Ok(LoadedVolume {
        volume,
        format: VolumeFormat::Dicom,
        affine_fields: format!(
            "dicom: series {uid} ({nz} slice{}): ImageOrientationPatient+ImagePositionPatient+PixelSpacing (LPS)",
            if nz == 1 { "" } else { "s" }
        ),
        affine_source: AffineSource::Dicom,
        header: header_summary(first, [nx, ny, nz], [ps_col, ps_row, g.spacing_k]),
        warnings,
        nonfinite_voxels: nonfinite,
        dicom: Some(info),
    })
}

/// The image slices of the DICOM files of `dir` (headers read in parallel), grouped by
/// `SeriesInstanceUID`, and the number of DICOM files that are not images.
fn series_of_folder(dir: &Path) -> Result<(BTreeMap<String, Vec<Slice>>, usize), DicomError> {
    let (files, others) = dicom_files(dir)?;
    if files.is_empty() {
        return Err(DicomError::NoImages {
            dir: dir.to_path_buf(),
            reason: format!(
                "none of its {others} file(s) has the DICOM magic DICM at byte 128; sub-folders are not searched"
            ),
        });
    }
    let headers: Vec<Result<Option<Slice>, DicomError>> =
        files.par_iter().map(|f| read_slice(f)).collect();
    let mut groups: BTreeMap<String, Vec<Slice>> = BTreeMap::new();
    let mut skipped = 0;
    for h in headers {
        match h? {
            Some(s) => groups.entry(s.series_uid.clone()).or_default().push(s),
            None => skipped += 1,
        }
    }
    if groups.is_empty() {
        return Err(DicomError::NoImages {
            dir: dir.to_path_buf(),
            reason: format!(
                "its {} DICOM file(s) have no Rows / Columns (not images: a DICOMDIR, reports, ...)",
                files.len()
            ),
        });
    }
    Ok((groups, skipped))
}

/// The series to read: `wanted`, else the series of the file `given`, else the only one.
fn pick_series(
    dir: &Path,
    groups: &BTreeMap<String, Vec<Slice>>,
    wanted: Option<&str>,
    given: Option<&Path>,
) -> Result<String, DicomError> {
    Ok(match (wanted, given) {
        (Some(uid), _) => {
            if !groups.contains_key(uid) {
                return Err(DicomError::SeriesNotFound {
                    dir: dir.to_path_buf(),
                    uid: uid.to_string(),
                    list: series_list(groups),
                });
            }
            uid.to_string()
        }
        (None, Some(file)) => {
            let hit = groups
                .iter()
                .find(|(_, v)| v.iter().any(|s| s.file.file_name() == file.file_name()));
            match hit {
                Some((u, _)) => u.clone(),
                None => {
                    return Err(DicomError::NoImages {
                        dir: dir.to_path_buf(),
                        reason: format!("{} is not a DICOM image", file.display()),
                    });
                }
            }
        }
        (None, None) if groups.len() == 1 => groups.keys().next().cloned().unwrap_or_default(),
        (None, None) => {
            return Err(DicomError::SeveralSeries {
                count: groups.len(),
                list: series_list(groups),
                dir: dir.to_path_buf(),
            });
        }
    })
}

/// Every slice's transfer syntax must be one whose pixel data can be decoded here.
fn check_transfer_syntaxes(slices: &[Slice]) -> Result<(), DicomError> {
    let first = &slices[0];
    for s in slices {
        if s.transfer_syntax != first.transfer_syntax {
            tracing::debug!(
                "{}: transfer syntax {} (the first slice has {})",
                s.file.display(),
                s.transfer_syntax,
                first.transfer_syntax
            );
        }
        let (name, ok) = syntax(&s.transfer_syntax);
        if !ok {
            return Err(DicomError::Unsupported {
                path: s.file.clone(),
                what: format!("the pixel data's transfer syntax {name}"),
                hint: "medsurf decodes uncompressed, deflated, RLE and JPEG (baseline, extended, lossless) DICOM; decompress the series first (for example with `gdcmconv --raw` or `dcmdjpeg`/`dcmdrle`) or convert it with dcm2niix",
            });
        }
    }
    Ok(())
}

/// The voxels, slice by slice in k `order` (decoded in parallel; the first failing slice in k
/// order is reported), after checking the grid's size.
fn series_pixels(
    dir: &Path,
    uid: &str,
    slices: &[Slice],
    order: &[usize],
) -> Result<Vec<f32>, DicomError> {
    let first = &slices[0];
    let (nx, ny, nz) = (first.cols as usize, first.rows as usize, slices.len());
    let total = (nx as u64) * (ny as u64) * (nz as u64);
    if total > MAX_VOXELS {
        return Err(geometry_error(
            dir,
            uid,
            format!(
                "{nx} x {ny} x {nz} voxels exceed the limit of {MAX_VOXELS}; the series is too large"
            ),
        ));
    }
    let mut values = vec![0f32; nx * ny * nz];
    let results: Vec<Result<(), DicomError>> = values
        .par_chunks_mut(nx * ny)
        .zip(order.par_iter())
        .map(|(chunk, &i)| {
            chunk.copy_from_slice(&slice_pixels(&slices[i])?);
            Ok(())
        })
        .collect();
    for r in results {
        r?;
    }
    Ok(values)
}

/// What `medsurf info` shows of the series, in NIfTI terms (`dims` and `spacing` of the grid).
fn header_summary(first: &Slice, dims: [usize; 3], spacing: [f64; 3]) -> HeaderSummary {
    let scalar = match (first.bits_allocated, first.signed) {
        (8, false) => super::rawdata::Scalar::U8,
        (8, true) => super::rawdata::Scalar::I8,
        (16, false) => super::rawdata::Scalar::U16,
        (16, true) => super::rawdata::Scalar::I16,
        (_, false) => super::rawdata::Scalar::U32,
        (_, true) => super::rawdata::Scalar::I32,
    };
    HeaderSummary {
        version: 0,
        dims: dims.iter().map(|&d| d as i64).collect(),
        pixdim: spacing.to_vec(),
        qfac: 1.0,
        datatype: scalar.nifti_code(),
        datatype_name: scalar.name().to_string(),
        sform_code: 0,
        qform_code: 0,
        spatial_unit: "mm".into(),
        scl_slope: first.slope,
        scl_inter: first.intercept,
        descrip: first.description.clone(),
        byte_order: ByteOrder::Little,
        gzip: false,
        vox_offset: 0,
        extensions: 0,
        frames: 1,
        sform: None,
        qform: None,
        sform_qform_difference_mm: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stored_bits_and_sign() {
        // 12 bits stored in 16, signed: 0x0FFF is -1, 0x0800 is -2048, 0x07FF is 2047; the
        // 4 bits above HighBit are ignored (0xF001 is 1).
        let cells: [u16; 4] = [0x0FFF, 0x0800, 0x07FF, 0xF001];
        let bytes: Vec<u8> = cells.iter().flat_map(|c| c.to_ne_bytes()).collect();
        assert_eq!(
            stored_values(&bytes, 16, 12, 11, true),
            vec![-1.0, -2048.0, 2047.0, 1.0]
        );
        assert_eq!(
            stored_values(&bytes, 16, 12, 11, false),
            vec![4095.0, 2048.0, 2047.0, 1.0]
        );
        // HighBit 15 with 12 bits stored: the value is in the top 12 bits.
        let bytes: Vec<u8> = [0xFFF0u16].iter().flat_map(|c| c.to_ne_bytes()).collect();
        assert_eq!(stored_values(&bytes, 16, 12, 15, true), vec![-1.0]);
        assert_eq!(
            stored_values(&[0x80, 0x7F], 8, 8, 7, true),
            vec![-128.0, 127.0]
        );
        assert_eq!(
            stored_values(&[0x80, 0x7F], 8, 8, 7, false),
            vec![128.0, 127.0]
        );
        let b: Vec<u8> = (-5i32).to_ne_bytes().to_vec();
        assert_eq!(stored_values(&b, 32, 32, 31, true), vec![-5.0]);
        assert_eq!(stored_values(&b, 32, 32, 31, false), vec![4294967291.0]);
    }

    #[test]
    fn magic() {
        let mut h = vec![0u8; 132];
        assert!(!has_dicom_magic(&h));
        h[128..].copy_from_slice(b"DICM");
        assert!(has_dicom_magic(&h));
        assert!(!has_dicom_magic(&h[..131]));
    }
}
