//! What each fuzz target feeds to medsurf, shared by the libFuzzer targets
//! (`fuzz/fuzz_targets/*.rs`) and the corpus replay and mutation tests (`tests/fuzz_corpus.rs`,
//! which include this file with `#[path]`). Every entry point is the one the command line
//! uses: `read_volume` on a file or a DICOM folder (format detection included), `parse_mesh`
//! on the bytes of a mesh file, `Pipeline::from_str` on a pipeline's text.
//!
//! A reader may return `Ok` or `Err` for any input; a panic, a hang or an allocation beyond
//! what the input can hold is a bug.

#![allow(dead_code)]

use medsurf::mesh::io::{MeshFormat, parse_mesh};
use medsurf::pipeline::{Pipeline, RunOverrides};
use medsurf::volume::{LoadParams, read_volume};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One fuzz target: a reader and the way its input is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// A `.nii` file: the input as it is.
    Nifti,
    /// A `.nii.gz` file: byte 0 even, the rest gzip-compressed by the harness (the
    /// decompressed stream is fuzzed); odd, the rest as the file (the gzip stream is fuzzed).
    NiftiGz,
    /// A MetaImage header (`x.mhd`) and a data file (`x.raw`): see [`split_detached`].
    MetaImage,
    /// A NRRD header (`x.nhdr`) and a data file (`x.raw`): see [`split_detached`].
    Nrrd,
    /// One to four DICOM files in a folder, read as a series: see [`split_series`].
    Dicom,
    /// PLY bytes.
    Ply,
    /// OBJ bytes.
    Obj,
    /// OFF bytes.
    Off,
    /// STL bytes (ASCII or binary).
    Stl,
    /// Pipeline YAML text (invalid UTF-8 is rejected before parsing, as `Pipeline::load` does).
    PipelineYaml,
}

impl Target {
    /// Every target, in the order of `fuzz/Cargo.toml`.
    pub const ALL: [Target; 10] = [
        Target::Nifti,
        Target::NiftiGz,
        Target::MetaImage,
        Target::Nrrd,
        Target::Dicom,
        Target::Ply,
        Target::Obj,
        Target::Off,
        Target::Stl,
        Target::PipelineYaml,
    ];

    /// The target's name: its binary in `fuzz/Cargo.toml` and its folder in `fuzz/corpus/`.
    pub fn name(self) -> &'static str {
        match self {
            Target::Nifti => "nifti",
            Target::NiftiGz => "nifti_gz",
            Target::MetaImage => "metaimage",
            Target::Nrrd => "nrrd",
            Target::Dicom => "dicom",
            Target::Ply => "ply",
            Target::Obj => "obj",
            Target::Off => "off",
            Target::Stl => "stl",
            Target::PipelineYaml => "pipeline_yaml",
        }
    }

    /// Runs the reader on `data` inside `dir` (a scratch folder of the caller's; files in it
    /// are overwritten). `Ok` or `Err` are both fine: the message is returned for inspection.
    pub fn run(self, data: &[u8], dir: &Path) -> Result<(), String> {
        let mesh = |format: MeshFormat, name: &str| {
            parse_mesh(data, format, Path::new(name))
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        match self {
            Target::Nifti => volume(dir, &[("x.nii", data)], "x.nii"),
            Target::NiftiGz => {
                let (mode, rest) = data.split_first().unwrap_or((&0, &[]));
                let file = if mode % 2 == 0 {
                    let mut enc =
                        flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
                    enc.write_all(rest).map_err(|e| e.to_string())?;
                    enc.finish().map_err(|e| e.to_string())?
                } else {
                    rest.to_vec()
                };
                volume(dir, &[("x.nii.gz", &file)], "x.nii.gz")
            }
            Target::MetaImage => {
                let (head, raw) = split_detached(data);
                volume(dir, &[("x.mhd", head), ("x.raw", raw)], "x.mhd")
            }
            Target::Nrrd => {
                let (head, raw) = split_detached(data);
                volume(dir, &[("x.nhdr", head), ("x.raw", raw)], "x.nhdr")
            }
            Target::Dicom => dicom(dir, data),
            Target::Ply => mesh(MeshFormat::Ply, "x.ply"),
            Target::Obj => mesh(MeshFormat::Obj, "x.obj"),
            Target::Off => mesh(MeshFormat::Off, "x.off"),
            Target::Stl => mesh(MeshFormat::Stl, "x.stl"),
            Target::PipelineYaml => {
                let text = std::str::from_utf8(data).map_err(|e| e.to_string())?;
                let file = dir.join("pipeline.yaml");
                let p = Pipeline::from_str(text, &file, &RunOverrides::default())
                    .map_err(|e| e.to_string())?;
                // What `run` computes before reading any voxel.
                let _ = p.params_hash();
                Ok(())
            }
        }
    }
}

/// Splits a detached-header input: the first two bytes are the header length `L`
/// (little-endian), the next `L` bytes the header, the rest the data file. When the input is
/// shorter than `2 + L`, everything after the two bytes is the header and the data file is
/// empty. A header names its data file `x.raw` (`ElementDataFile = x.raw`, `data file: x.raw`)
/// to read it; an attached header (`.mha`, `.nrrd`) simply has `L` = its whole length.
pub fn split_detached(data: &[u8]) -> (&[u8], &[u8]) {
    if data.len() < 2 {
        return (data, &[]);
    }
    let l = u16::from_le_bytes([data[0], data[1]]) as usize;
    let rest = &data[2..];
    if l <= rest.len() {
        rest.split_at(l)
    } else {
        (rest, &[])
    }
}

/// The inverse of [`split_detached`], for building corpus files.
pub fn join_detached(head: &[u8], raw: &[u8]) -> Vec<u8> {
    let l = u16::try_from(head.len()).expect("headers are shorter than 64 KiB");
    let mut out = l.to_le_bytes().to_vec();
    out.extend_from_slice(head);
    out.extend_from_slice(raw);
    out
}

/// Most files of a [`Target::Dicom`] input.
pub const SERIES_MAX: usize = 4;

/// Splits a DICOM-series input. Byte 0: bits 0-1 are the number of files less one (1 to
/// [`SERIES_MAX`]); bit 2 set reads the series through its first file's path (`medsurf run
/// --input IM0.dcm`), clear through the folder. Then every file but the last is a u16 LE length
/// and that many bytes; the last file is the rest (an input that ends early has fewer files).
pub fn split_series(data: &[u8]) -> (bool, Vec<&[u8]>) {
    let Some((&mode, mut rest)) = data.split_first() else {
        return (false, vec![&[]]);
    };
    let n = usize::from(mode & 3) + 1;
    let mut files = Vec::with_capacity(n);
    while files.len() + 1 < n && rest.len() >= 2 {
        let l = usize::from(u16::from_le_bytes([rest[0], rest[1]]));
        if l > rest.len() - 2 {
            break;
        }
        files.push(&rest[2..2 + l]);
        rest = &rest[2 + l..];
    }
    files.push(rest);
    (mode & 4 != 0, files)
}

/// The inverse of [`split_series`], for building corpus files.
pub fn join_series(by_file: bool, files: &[&[u8]]) -> Vec<u8> {
    assert!((1..=SERIES_MAX).contains(&files.len()));
    let mut out = vec![(files.len() - 1) as u8 | if by_file { 4 } else { 0 }];
    for (i, f) in files.iter().enumerate() {
        if i + 1 < files.len() {
            let l = u16::try_from(f.len()).expect("DICOM files shorter than 64 KiB");
            out.extend_from_slice(&l.to_le_bytes());
        }
        out.extend_from_slice(f);
    }
    out
}

/// Writes the files of a [`Target::Dicom`] input as `IM0.dcm`, `IM1.dcm`, ... into the folder
/// `series` of `dir` (removing those of a longer earlier input) and reads the series with
/// `read_volume`.
fn dicom(dir: &Path, data: &[u8]) -> Result<(), String> {
    let (by_file, files) = split_series(data);
    let series = dir.join("series");
    std::fs::create_dir_all(&series).map_err(|e| format!("harness: {e}"))?;
    for i in 0..SERIES_MAX {
        let p = series.join(format!("IM{i}.dcm"));
        match files.get(i) {
            Some(bytes) => std::fs::write(&p, bytes).map_err(|e| format!("harness: {e}"))?,
            None => match std::fs::remove_file(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(format!("harness: {e}"));
                }
                _ => {}
            },
        }
    }
    let path = if by_file {
        series.join("IM0.dcm")
    } else {
        series
    };
    read_volume(&path, &LoadParams::default())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Writes `files` into `dir` and reads `main` with `read_volume` (default parameters, and
/// frame 1 as well when the image has frames, so that the frame-picking paths run too).
fn volume(dir: &Path, files: &[(&str, &[u8])], main: &str) -> Result<(), String> {
    for (name, bytes) in files {
        std::fs::write(dir.join(name), bytes).map_err(|e| format!("harness: {e}"))?;
    }
    let path: PathBuf = dir.join(main);
    let v = read_volume(&path, &LoadParams::default()).map_err(|e| e.to_string())?;
    if v.header.frames > 1 {
        let p = LoadParams {
            frame: 1,
            ..LoadParams::default()
        };
        read_volume(&path, &p).map_err(|e| e.to_string())?;
    }
    Ok(())
}
