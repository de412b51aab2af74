//! One entry point for every volume format: [`read_volume`] detects the format of a file from
//! its content (then its name), or takes a folder as a DICOM series, and dispatches to the
//! NIfTI, MetaImage, NRRD or DICOM reader; all give the same [`LoadedVolume`] (voxels in RAS
//! millimetres).

use super::dicom::{DicomError, has_dicom_magic, is_dicom_dir, load_dicom};
use super::metaimage::{MetaImageError, load_metaimage, looks_like_metaimage};
use super::nifti::{LoadParams, LoadedVolume, NiftiError, load_nifti};
use super::nrrd::{NrrdError, load_nrrd, looks_like_nrrd};
use serde::Serialize;
use std::fs::File;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

/// A volume file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum VolumeFormat {
    /// NIfTI-1 (`.nii`, `.nii.gz`).
    Nifti1,
    /// NIfTI-2 (`.nii`, `.nii.gz`).
    Nifti2,
    /// MetaImage (`.mha`, `.mhd` + `.raw` / `.zraw`).
    #[serde(rename = "metaimage")]
    MetaImage,
    /// NRRD (`.nrrd`, `.nhdr` + data file).
    Nrrd,
    /// A DICOM series (a folder of files, or one file in it).
    Dicom,
}

impl VolumeFormat {
    /// A short name: `nifti1`, `nifti2`, `metaimage`, `nrrd`, `dicom`.
    pub fn as_str(self) -> &'static str {
        match self {
            VolumeFormat::Nifti1 => "nifti1",
            VolumeFormat::Nifti2 => "nifti2",
            VolumeFormat::MetaImage => "metaimage",
            VolumeFormat::Nrrd => "nrrd",
            VolumeFormat::Dicom => "dicom",
        }
    }
}

/// Errors of [`read_volume`]: the reader's own error, or why no reader applies.
#[derive(Debug, thiserror::Error)]
pub enum VolumeReadError {
    #[error(transparent)]
    Nifti(#[from] NiftiError),
    #[error(transparent)]
    MetaImage(#[from] MetaImageError),
    #[error(transparent)]
    Nrrd(#[from] NrrdError),
    #[error(transparent)]
    Dicom(#[from] DicomError),
    /// The file cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// Neither the content nor the name says which format the file is in.
    #[error(
        "{path}: unknown volume format ({reason}); medsurf reads NIfTI (.nii, .nii.gz), MetaImage (.mha, .mhd), NRRD (.nrrd, .nhdr) and DICOM series (a folder of DICOM files, or one file in it)"
    )]
    UnknownFormat { path: PathBuf, reason: String },
    /// `series` was given for an input that is not DICOM.
    #[error(
        "{path}: a series (--series / `series:`) was given, but this is a {format} file: series apply to DICOM folders only"
    )]
    SeriesNotDicom { path: PathBuf, format: &'static str },
}

/// Reads up to `n` bytes of `r`.
fn head_of<R: Read>(r: R, n: u64) -> io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    r.take(n).read_to_end(&mut buf)?;
    Ok(buf)
}

/// True when `head` is the start of a NIfTI-1 or NIfTI-2 header (sizeof_hdr 348 with magic
/// `n+1`/`ni1` at offset 344, or 540 with `n+2`/`ni2` at offset 4, either byte order).
fn looks_like_nifti(head: &[u8]) -> bool {
    if head.len() < 8 {
        return false;
    }
    let first = [head[0], head[1], head[2], head[3]];
    let (le, be) = (i32::from_le_bytes(first), i32::from_be_bytes(first));
    if le == 540 || be == 540 {
        return matches!(&head[4..8], b"n+2\0" | b"ni2\0");
    }
    (le == 348 || be == 348) && head.len() >= 348 && matches!(&head[344..348], b"n+1\0" | b"ni1\0")
}

/// The format of `path`, from its content first: a folder holding a file with the DICOM magic,
/// the NIfTI header (also inside gzip), the `NRRD000` magic, a MetaImage `ObjectType` /
/// `NDims` first line, the DICOM magic `DICM` at byte 128; then from the extension (`.nii`,
/// `.nii.gz`, `.mha`, `.mhd`, `.nrrd`, `.nhdr`). `Ok(None)` when neither says.
pub fn detect_format(path: &Path) -> Result<Option<VolumeFormat>, VolumeReadError> {
    let io_err = |source| VolumeReadError::Io {
        path: path.to_path_buf(),
        source,
    };
    if path.is_dir() {
        return Ok(is_dicom_dir(path).then_some(VolumeFormat::Dicom));
    }
    let head = head_of(File::open(path).map_err(io_err)?, 544).map_err(io_err)?;
    let nifti_version = |h: &[u8]| {
        let first = [h[0], h[1], h[2], h[3]];
        if i32::from_le_bytes(first) == 540 || i32::from_be_bytes(first) == 540 {
            VolumeFormat::Nifti2
        } else {
            VolumeFormat::Nifti1
        }
    };
    if head.starts_with(&[0x1f, 0x8b]) {
        let dec = flate2::read::MultiGzDecoder::new(File::open(path).map_err(io_err)?);
        // A corrupt or cut gzip stream is left for the NIfTI reader to report; the bytes
        // before the damage (kept by `read_to_end`) still tell the format.
        let mut inner = Vec::new();
        let _ = dec.take(544).read_to_end(&mut inner);
        if looks_like_nifti(&inner) {
            return Ok(Some(nifti_version(&inner)));
        }
    } else if looks_like_nifti(&head) {
        return Ok(Some(nifti_version(&head)));
    } else if looks_like_nrrd(&head) {
        return Ok(Some(VolumeFormat::Nrrd));
    } else if looks_like_metaimage(&head) {
        return Ok(Some(VolumeFormat::MetaImage));
    } else if has_dicom_magic(&head) {
        return Ok(Some(VolumeFormat::Dicom));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let by_name = if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        Some(VolumeFormat::Nifti1)
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        Some(VolumeFormat::MetaImage)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        Some(VolumeFormat::Nrrd)
    } else {
        None
    };
    Ok(by_name)
}

/// The number of values a volume file's header declares (voxels, times frames or channels when
/// there are several), reading only the header: a cheap size estimate before loading (the
/// Snakemake workflow sizes its memory requests with it). `None` when the file cannot be read
/// or its header is not understood ([`read_volume`] then says why), and for DICOM series.
pub fn header_values(path: &Path) -> Option<u64> {
    match detect_format(path).ok()?? {
        VolumeFormat::Nifti1 | VolumeFormat::Nifti2 => super::nifti::header_values(path),
        VolumeFormat::MetaImage => super::metaimage::header_values(path),
        VolumeFormat::Nrrd => super::nrrd::header_values(path),
        // A series' size needs every file's header; not estimated (the workflow then asks for
        // its base memory and retries with twice as much).
        VolumeFormat::Dicom => None,
    }
}

/// Reads one 3D volume (one frame of a 4D one) of any supported format into RAS world
/// millimetres: detects the format with [`detect_format`] and calls [`load_nifti`],
/// [`load_metaimage`], [`load_nrrd`] or, for a folder or a file with the DICOM magic,
/// [`load_dicom`] (which reads the folder's series).
///
/// # Errors
/// The reader's error (naming the file and the field), or
/// [`VolumeReadError::UnknownFormat`] when neither content nor name identifies the file (or a
/// folder holds no DICOM file), or [`VolumeReadError::SeriesNotDicom`] when `params.series` is
/// set for another format.
pub fn read_volume(path: &Path, params: &LoadParams) -> Result<LoadedVolume, VolumeReadError> {
    let format = detect_format(path)?;
    if let Some(f) = format
        && f != VolumeFormat::Dicom
        && params.series.is_some()
    {
        return Err(VolumeReadError::SeriesNotDicom {
            path: path.to_path_buf(),
            format: f.as_str(),
        });
    }
    match format {
        Some(VolumeFormat::Nifti1 | VolumeFormat::Nifti2) => Ok(load_nifti(path, params)?),
        Some(VolumeFormat::MetaImage) => Ok(load_metaimage(path, params)?),
        Some(VolumeFormat::Nrrd) => Ok(load_nrrd(path, params)?),
        Some(VolumeFormat::Dicom) => Ok(load_dicom(path, params)?),
        None if path.is_dir() => Err(VolumeReadError::UnknownFormat {
            path: path.to_path_buf(),
            reason: dir_reason(path),
        }),
        None => {
            let head = head_of(
                File::open(path).map_err(|source| VolumeReadError::Io {
                    path: path.to_path_buf(),
                    source,
                })?,
                132,
            )
            .unwrap_or_default();
            let reason = if head.starts_with(&[0x1f, 0x8b]) {
                "gzip-compressed, but not a NIfTI image".to_string()
            } else {
                "no NIfTI header, NRRD magic or MetaImage header, and no known extension"
                    .to_string()
            };
            Err(VolumeReadError::UnknownFormat {
                path: path.to_path_buf(),
                reason,
            })
        }
    }
}

/// Why a folder is not a volume: what it holds.
fn dir_reason(dir: &Path) -> String {
    match std::fs::read_dir(dir) {
        Err(e) => format!("a folder that cannot be listed: {e}"),
        Ok(entries) => {
            let files = entries
                .filter_map(Result::ok)
                .filter(|e| e.path().is_file())
                .count();
            if files == 0 {
                "an empty folder (no files; sub-folders are not searched)".to_string()
            } else {
                format!(
                    "a folder whose {files} file(s) are not DICOM (no DICM magic at byte 128); give the volume file itself, or the folder of a DICOM series"
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sniffing() {
        assert!(looks_like_nrrd(b"NRRD0004\ntype: short\n"));
        assert!(looks_like_metaimage(b"ObjectType = Image\nNDims = 3\n"));
        assert!(looks_like_metaimage(b"NDims = 3\n"));
        assert!(!looks_like_metaimage(b"ply\nformat ascii 1.0\n"));
        let mut h = vec![0u8; 348];
        h[..4].copy_from_slice(&348i32.to_le_bytes());
        h[344..348].copy_from_slice(b"n+1\0");
        assert!(looks_like_nifti(&h));
        h[344] = b'x';
        assert!(!looks_like_nifti(&h));
    }
}
