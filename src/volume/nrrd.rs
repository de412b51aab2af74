//! NRRD (`.nrrd` with the data after the header, `.nhdr` with a separate data file) into a
//! [`Volume<f32>`] placed in RAS millimetres.
//!
//! # What it computes
//! [`load_nrrd`] parses the header (`NRRD0001`..`NRRD0005`, `field: desc` lines up to a blank
//! line; `key:=value` lines and `#` comments skipped), reads one 3D volume and attaches the
//! voxel -> world affine:
//!
//! * With `space directions`: the direction vector of each spatial axis (the axes whose entry
//!   is not `none`) is the affine's column for that axis, `space origin` its translation (0
//!   with a warning when absent). They are in the header's `space`, converted to RAS:
//!   `right-anterior-superior` (RAS) as is, `left-anterior-superior` (LAS) with x negated,
//!   `left-posterior-superior` (LPS) with x and y negated. `scanner-xyz`, `3D-right-handed`,
//!   `3D-left-handed` or a `space dimension` without `space` are read as LPS with a warning:
//!   ITK's NrrdImageIO (and hence 3D Slicer) does not convert them and places them in its LPS
//!   world, so medsurf agrees with those tools. `space units` other than mm (m, cm, um) are
//!   converted to mm. The `-time` spaces (4D space vectors) are refused.
//! * Without `space directions`: `diag(spacings)` (1 where a spacing is missing or `nan`, with a
//!   warning), origin 0, identity direction in LPS, as ITK does: the file says nothing about
//!   orientation, so there is a warning.
//!
//! A non-spatial axis (`none` in `space directions`, or a `kinds` entry other than `domain` /
//! `space`, such as `list`, `vector`, `time`, `RGB-color`; without either, the 4th axis of a 4D
//! array) of size > 1 selects the frame `LoadParams::frame` along it, wherever it is (a leading
//! vector axis is interleaved and is picked value by value). At most one such axis is allowed.
//! A 2D image becomes one slice.
//!
//! Data: `type` any NRRD scalar type and its aliases (`uchar`, `signed char`, `short`,
//! `ushort`, `int`, `uint`, `longlong`, `ulonglong`, `float`, `double`, `int8`..`uint64`,
//! `int16_t`, ...; `block` refused); `encoding` raw, gzip (`gz`), ascii (`text`, `txt`);
//! bzip2 and hex are refused with a message (no maintained pure-Rust bzip2 decoder is a
//! dependency of medsurf). `endian` (little assumed with a warning when a multi-byte type has
//! none), `data file` (one file relative to the header's folder; `LIST` and format-string
//! forms are refused), `line skip` (lines of the data file), `byte skip` (bytes after the line
//! skip; for gzip, bytes of the decompressed stream; -1 with raw: the data is at the end of the
//! file). Sizes are checked against the data before the voxels are allocated.
//!
//! # References
//! * "Definition of NRRD File Format", Teem 1.9+ (`https://teem.sourceforge.net/nrrd/format.html`).
//! * ITK `itkNrrdImageIO.cxx` (space conversion to LPS); pynrrd 1.1 `reader.py` (skips).

use super::Volume;
use super::nifti::{AffineSource, ByteOrder, HeaderSummary, LoadParams, LoadedVolume, XformChoice};
use super::rawdata::{
    self, Encoding, Payload, PayloadError, Scalar, Start, World, normal_of, ras_affine,
};
use super::read::VolumeFormat;
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// Errors reading a NRRD file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum NrrdError {
    /// The file cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The file does not start with the NRRD magic or its header is malformed.
    #[error("{path} is not a NRRD file: {reason}")]
    NotNrrd { path: PathBuf, reason: String },
    /// A header field is missing or has an impossible value.
    #[error("{path}: NRRD field `{field}`: {reason}")]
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
    /// `frame` is not an index of the non-spatial axis.
    #[error(
        "{path}: frame {frame} requested but the non-spatial axis {axis} ({kind}) has {frames} entries"
    )]
    FrameOutOfRange {
        path: PathBuf,
        frame: usize,
        axis: usize,
        kind: String,
        frames: usize,
    },
    /// The affine is singular or not finite.
    #[error(
        "{path}: the voxel-to-world affine from {fields} is singular or not finite: rows {matrix}"
    )]
    BadAffine {
        path: PathBuf,
        fields: String,
        matrix: String,
    },
}

/// The number of values (`sizes` multiplied out) the header of a NRRD file declares, reading
/// only the header; `None` when it cannot be read.
pub(crate) fn header_values(path: &Path) -> Option<u64> {
    let h = read_header(path).ok()?;
    h.get("sizes")?.split_whitespace().try_fold(1u64, |acc, t| {
        t.parse::<u64>()
            .ok()
            .filter(|&d| d >= 1)
            .and_then(|d| acc.checked_mul(d))
    })
}

/// True when `head` (the first bytes of a file) starts with the NRRD magic `NRRD000`.
pub fn looks_like_nrrd(head: &[u8]) -> bool {
    head.starts_with(b"NRRD000")
}

struct Header {
    fields: HashMap<String, String>,
    /// Byte offset of the first data byte of an attached header.
    end: u64,
}

impl Header {
    /// The value of `field` (or its spelling without spaces, e.g. `byteskip`).
    fn get(&self, field: &str) -> Option<&str> {
        self.fields
            .get(field)
            .or_else(|| self.fields.get(&field.replace(' ', "")))
            .map(String::as_str)
    }
}

fn read_header(path: &Path) -> Result<Header, NrrdError> {
    let io_err = |source| NrrdError::Io {
        path: path.to_path_buf(),
        source,
    };
    let not = |reason: String| NrrdError::NotNrrd {
        path: path.to_path_buf(),
        reason,
    };
    let f = File::open(path).map_err(io_err)?;
    let mut r = BufReader::new(f).take(1 << 20);
    let mut line = Vec::new();
    let mut end = 0u64;
    let mut fields = HashMap::new();
    let mut first = true;
    loop {
        line.clear();
        let n = r.read_until(b'\n', &mut line).map_err(io_err)?;
        end += n as u64;
        if n == 0 {
            if first {
                return Err(not("the file is empty".into()));
            }
            // a detached header may end at the end of the file
            break;
        }
        let text = String::from_utf8_lossy(&line);
        let text = text.trim_end_matches(['\n', '\r']);
        if first {
            first = false;
            let ok = text.len() == 8
                && text.starts_with("NRRD000")
                && text.as_bytes()[7].is_ascii_digit();
            if !ok {
                return Err(not(format!(
                    "the first line {:?} is not a NRRD magic (NRRD0001 .. NRRD0005)",
                    text.chars().take(20).collect::<String>()
                )));
            }
            continue;
        }
        if text.is_empty() {
            break;
        }
        if text.starts_with('#') {
            continue;
        }
        let kv = text.find(":=");
        let fd = text.find(": ");
        match (fd, kv) {
            (Some(i), kv) if kv.is_none_or(|k| i < k) => {
                fields.insert(
                    text[..i].trim().to_ascii_lowercase(),
                    text[i + 2..].trim().to_string(),
                );
            }
            (_, Some(_)) => {} // key:=value, not ours
            _ => {
                return Err(not(format!(
                    "header line {:?} is neither `field: description` nor `key:=value`",
                    text.chars().take(60).collect::<String>()
                )));
            }
        }
    }
    Ok(Header { fields, end })
}

fn scalar_type(name: &str) -> Option<Scalar> {
    let n = name
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_ascii_lowercase();
    Some(match n.as_str() {
        "signed char" | "int8" | "int8_t" => Scalar::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => Scalar::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            Scalar::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => Scalar::U16,
        "int" | "signed int" | "int32" | "int32_t" => Scalar::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => Scalar::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => Scalar::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            Scalar::U64
        }
        "float" => Scalar::F32,
        "double" => Scalar::F64,
        _ => return None,
    })
}

/// Splits a `space directions` / `space origin` value into its entries: `(x,y,z)` vectors
/// (spaces allowed inside the parentheses) and bare words such as `none`.
fn vector_tokens(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut depth = 0;
    for c in s.chars() {
        match c {
            '(' => {
                depth += 1;
                cur.push(c);
            }
            ')' => {
                depth -= 1;
                cur.push(c);
                if depth == 0 {
                    out.push(std::mem::take(&mut cur));
                }
            }
            c if c.is_whitespace() && depth == 0 => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
            c => cur.push(c),
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Parses `(x,y,z)` into its numbers.
fn parse_vector(tok: &str) -> Option<Vec<f64>> {
    let inner = tok.strip_prefix('(')?.strip_suffix(')')?;
    inner
        .split(',')
        .map(|t| t.trim().parse::<f64>().ok())
        .collect()
}

/// A [`NrrdError::BadField`] of `path`.
fn bad(path: &Path, field: &'static str, reason: String) -> NrrdError {
    NrrdError::BadField {
        path: path.to_path_buf(),
        field,
        reason,
    }
}

/// A [`NrrdError::Unsupported`] of `path`.
fn unsupported(path: &Path, what: String, hint: &'static str) -> NrrdError {
    NrrdError::Unsupported {
        path: path.to_path_buf(),
        what,
        hint,
    }
}

/// The array a header declares: `dimension`, `sizes` and `type`.
struct Array {
    dim: usize,
    sizes: Vec<u64>,
    scalar: Scalar,
}

/// How and where the values are stored: `encoding`, `endian`, the skips and `data file`.
struct Storage {
    encoding: Encoding,
    big: bool,
    line_skip: i64,
    byte_skip: i64,
    data_file: PathBuf,
    /// The data follows the header in the same file.
    attached: bool,
    /// Bytes before the data in `data_file`: the header's when attached.
    base: u64,
}

/// `space directions`: the direction of each axis, `None` for a non-spatial one.
type Directions = Vec<Option<Vector3<f64>>>;

/// The axes of the array: the world space, the direction of each axis, which axes are spatial
/// and which (if any) is the frame axis.
struct Axes {
    space: Option<String>,
    world: Option<World>,
    directions: Option<Directions>,
    spatial_axes: Vec<usize>,
    frame_axis: Option<usize>,
}

/// The voxel -> world placement: the direction-spacing columns (RAS-converted by
/// [`ras_affine`]) and the fields it came from.
struct Placement {
    cols: Matrix3<f64>,
    affine: nalgebra::Matrix4<f64>,
    affine_fields: String,
}

/// Reads one 3D frame of a NRRD file (`.nrrd`, or `.nhdr` with its data file) into RAS world
/// coordinates.
///
/// # Parameters
/// * `path`: the `.nrrd` / `.nhdr` file; a detached data file is found relative to its folder.
/// * `params`: `frame` picks the index along a non-spatial axis (list, vector, time); `xform`
///   must be `auto` (the sform/qform choice is NIfTI's).
///
/// # Errors
/// A [`NrrdError`] naming the file (and the field) for unreadable or inconsistent headers,
/// unsupported types, encodings or spaces, truncated or oversized data, an out-of-range frame or
/// a singular affine.
pub fn load_nrrd(path: &Path, params: &LoadParams) -> Result<LoadedVolume, NrrdError> {
    if params.xform != XformChoice::Auto {
        return Err(unsupported(
            path,
            format!("xform: {:?}", params.xform).to_lowercase(),
            "the sform/qform choice applies to NIfTI files only; use xform: auto",
        ));
    }
    let h = read_header(path)?;
    let mut warnings = Vec::new();
    let array = array_fields(path, &h)?;
    let storage = storage_fields(path, &h, array.scalar, &mut warnings)?;
    let axes = axes(path, &h, &array, params.frame, &mut warnings)?;
    let placement = placement(path, &h, &array, &axes, &mut warnings)?;
    let (payload, values) =
        read_voxels(path, &array, &storage, &axes, params.frame, &mut warnings)?;
    let values = rawdata::pick_frame(values, &array.sizes, axes.frame_axis, params.frame as u64);
    let nonfinite = values.iter().filter(|v| !v.is_finite()).count();
    if nonfinite > 0 {
        warnings.push(format!(
            "{nonfinite} voxel(s) are NaN or infinite; they are treated as background"
        ));
    }
    let grid = frame_grid(&array, &axes);
    let dims = [grid[0] as usize, grid[1] as usize, grid[2] as usize];
    let volume = Volume::new(dims, values, placement.affine).map_err(|_| NrrdError::BadAffine {
        path: path.to_path_buf(),
        fields: placement.affine_fields.clone(),
        matrix: super::affine_text(&placement.affine),
    })?;
    for w in &warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    let header = header_summary(&h, &array, &storage, &axes, &placement, &payload);
    Ok(LoadedVolume {
        volume,
        format: VolumeFormat::Nrrd,
        affine_fields: placement.affine_fields,
        affine_source: AffineSource::Nrrd,
        header,
        warnings,
        nonfinite_voxels: nonfinite,
        dicom: None,
    })
}

/// `dimension` (2 to 4), `sizes` (one whole number >= 1 per axis) and `type` (a scalar type).
fn array_fields(path: &Path, h: &Header) -> Result<Array, NrrdError> {
    let dim: usize = match h.get("dimension") {
        Some(v) => v
            .parse()
            .map_err(|_| bad(path, "dimension", format!("{v:?} is not a whole number")))?,
        None => return Err(bad(path, "dimension", "missing".into())),
    };
    if !(2..=4).contains(&dim) {
        return Err(bad(
            path,
            "dimension",
            format!("{dim}: only 2D, 3D and 4D arrays can be read"),
        ));
    }
    let sizes: Vec<u64> = match h.get("sizes") {
        Some(v) => {
            let xs: Option<Vec<u64>> = v.split_whitespace().map(|t| t.parse().ok()).collect();
            match xs {
                Some(xs) if xs.len() == dim && xs.iter().all(|&x| x >= 1) => xs,
                _ => {
                    return Err(bad(
                        path,
                        "sizes",
                        format!("{v:?}: expected {dim} whole numbers >= 1 (dimension: {dim})"),
                    ));
                }
            }
        }
        None => return Err(bad(path, "sizes", "missing".into())),
    };
    let scalar = match h.get("type") {
        Some(v) if v.eq_ignore_ascii_case("block") => {
            return Err(unsupported(
                path,
                "type: block".into(),
                "only scalar numeric types can be read as intensities",
            ));
        }
        Some(v) => scalar_type(v).ok_or_else(|| {
            bad(
                path,
                "type",
                format!("{v:?} is not a NRRD scalar type (uchar, short, ushort, int, uint, longlong, ulonglong, float, double, int8..uint64 and their aliases)"),
            )
        })?,
        None => return Err(bad(path, "type", "missing".into())),
    };
    Ok(Array { dim, sizes, scalar })
}

/// `encoding`, `endian` (little, with a warning, when a multi-byte binary type has none),
/// `line skip`, `byte skip` and `data file` (the header's own file when absent).
fn storage_fields(
    path: &Path,
    h: &Header,
    scalar: Scalar,
    warnings: &mut Vec<String>,
) -> Result<Storage, NrrdError> {
    let encoding = match h.get("encoding").map(str::to_ascii_lowercase).as_deref() {
        Some("raw") => Encoding::Raw,
        Some("gzip" | "gz") => Encoding::Gzip,
        Some("ascii" | "text" | "txt") => Encoding::Ascii,
        Some(e @ ("bzip2" | "bz2" | "hex")) => {
            return Err(unsupported(
                path,
                format!("encoding: {e}"),
                "re-save the file with raw or gzip encoding (for example with SimpleITK or `unu save -e gzip`)",
            ));
        }
        Some(e) => {
            return Err(bad(
                path,
                "encoding",
                format!("{e:?} is not a NRRD encoding"),
            ));
        }
        None => return Err(bad(path, "encoding", "missing".into())),
    };
    let big = match h.get("endian").map(str::to_ascii_lowercase).as_deref() {
        Some("little") => false,
        Some("big") => true,
        Some(e) => {
            return Err(bad(
                path,
                "endian",
                format!("{e:?} is neither little nor big"),
            ));
        }
        None => {
            if scalar.size() > 1 && encoding != Encoding::Ascii {
                warnings
                    .push("no `endian` field for a multi-byte type: little-endian assumed".into());
            }
            false
        }
    };
    let skip = |field: &'static str| -> Result<i64, NrrdError> {
        match h.get(field) {
            Some(v) => v.parse::<i64>().ok().filter(|&x| x >= -1).ok_or_else(|| {
                bad(
                    path,
                    field,
                    format!("{v:?} must be -1 or a whole number >= 0"),
                )
            }),
            None => Ok(0),
        }
    };
    let line_skip = skip("line skip")?;
    if line_skip < 0 {
        return Err(bad(
            path,
            "line skip",
            "-1 is not allowed for line skip".into(),
        ));
    }
    let byte_skip = skip("byte skip")?;
    let (data_file, attached) = match h.get("data file") {
        Some(v) => {
            let first = v.split_whitespace().next().unwrap_or("");
            if first.eq_ignore_ascii_case("LIST")
                || (v.contains('%') && v.split_whitespace().count() > 1)
            {
                return Err(unsupported(
                    path,
                    format!("data file: {v} (the data split over several files)"),
                    "join the files into one (for example with SimpleITK: read, then WriteImage to .nrrd)",
                ));
            }
            let f = Path::new(v);
            let f = if f.is_absolute() {
                f.to_path_buf()
            } else {
                path.parent().unwrap_or(Path::new("")).join(f)
            };
            (f, false)
        }
        None => (path.to_path_buf(), true),
    };
    Ok(Storage {
        encoding,
        big,
        line_skip,
        byte_skip,
        data_file,
        attached,
        base: if attached { h.end } else { 0 },
    })
}

/// The axes: the world space, `space directions`, `kinds`, the spatial axes and the frame axis
/// (at most one non-spatial axis of size > 1; `frame` must index it).
fn axes(
    path: &Path,
    h: &Header,
    array: &Array,
    frame: usize,
    warnings: &mut Vec<String>,
) -> Result<Axes, NrrdError> {
    let dim = array.dim;
    let (space, world) = world_space(path, h, warnings)?;
    let directions = space_directions(path, h, dim)?;
    if directions.is_some() && world.is_none() {
        return Err(bad(
            path,
            "space",
            "`space directions` is given but neither `space` nor `space dimension` is".into(),
        ));
    }
    let kinds: Option<Vec<String>> = match h.get("kinds") {
        Some(v) => {
            let ks: Vec<String> = v.split_whitespace().map(|s| s.to_string()).collect();
            if ks.len() != dim {
                return Err(bad(
                    path,
                    "kinds",
                    format!("{} entries for {dim} axes", ks.len()),
                ));
            }
            Some(ks)
        }
        None => None,
    };
    let spatial: Vec<bool> = match (&directions, &kinds) {
        (Some(d), _) => d.iter().map(Option::is_some).collect(),
        (None, Some(k)) => k
            .iter()
            .map(|k| {
                k.eq_ignore_ascii_case("domain")
                    || k.eq_ignore_ascii_case("space")
                    || k == "???"
                    || k.eq_ignore_ascii_case("none")
            })
            .collect(),
        (None, None) => (0..dim).map(|i| i < 3).collect(),
    };
    let oriented = directions.is_some() || kinds.is_some();
    let frame_axis = frame_axis(
        path,
        array,
        &spatial,
        kinds.as_deref(),
        oriented,
        frame,
        warnings,
    )?;
    let spatial_axes: Vec<usize> = (0..dim).filter(|&i| spatial[i]).collect();
    // Non-spatial axes of size 1 are dropped; they do not count as spatial.
    if !(2..=3).contains(&spatial_axes.len()) {
        return Err(bad(
            path,
            "kinds",
            format!(
                "{} spatial axes (axes {spatial_axes:?}); a volume needs 3 (or 2 for one slice)",
                spatial_axes.len()
            ),
        ));
    }
    Ok(Axes {
        space,
        world,
        directions,
        spatial_axes,
        frame_axis,
    })
}

/// `space` (lower-cased) and the world it names; `space dimension: 3` alone is LPS (as ITK).
fn world_space(
    path: &Path,
    h: &Header,
    warnings: &mut Vec<String>,
) -> Result<(Option<String>, Option<World>), NrrdError> {
    let space = h.get("space").map(|s| s.to_ascii_lowercase());
    let space_dim = match h.get("space dimension") {
        Some(v) => Some(v.parse::<usize>().map_err(|_| {
            bad(
                path,
                "space dimension",
                format!("{v:?} is not a whole number"),
            )
        })?),
        None => None,
    };
    let world = match space.as_deref() {
        Some("right-anterior-superior" | "ras") => Some(World::Ras),
        Some("left-anterior-superior" | "las") => Some(World::Las),
        Some("left-posterior-superior" | "lps") => Some(World::Lps),
        Some(s @ ("scanner-xyz" | "3d-right-handed" | "3d-left-handed")) => {
            warnings.push(format!(
                "space {s}: read as left-posterior-superior, as ITK and 3D Slicer do (no conversion)"
            ));
            Some(World::Lps)
        }
        Some(
            s @ ("right-anterior-superior-time"
            | "rast"
            | "left-anterior-superior-time"
            | "last"
            | "left-posterior-superior-time"
            | "lpst"
            | "scanner-xyz-time"
            | "3d-right-handed-time"
            | "3d-left-handed-time"),
        ) => {
            return Err(unsupported(
                path,
                format!("space: {s} (a 4D space with time)"),
                "re-save the volume with a 3D space (for example with SimpleITK)",
            ));
        }
        Some(s) => return Err(bad(path, "space", format!("{s:?} is not a NRRD space"))),
        None => match space_dim {
            Some(3) => {
                warnings.push(
                    "`space dimension: 3` without `space`: read as left-posterior-superior, as ITK does"
                        .into(),
                );
                Some(World::Lps)
            }
            Some(d) => {
                return Err(bad(
                    path,
                    "space dimension",
                    format!("{d}: only 3D world spaces are supported"),
                ));
            }
            None => None,
        },
    };
    if let (Some(d), Some(_)) = (space_dim, &space)
        && d != 3
    {
        return Err(bad(
            path,
            "space dimension",
            format!("{d} does not match the 3D space"),
        ));
    }
    Ok((space, world))
}

/// `space directions`: one finite 3-vector or `none` per axis.
fn space_directions(path: &Path, h: &Header, dim: usize) -> Result<Option<Directions>, NrrdError> {
    let Some(v) = h.get("space directions") else {
        return Ok(None);
    };
    let toks = vector_tokens(v);
    if toks.len() != dim {
        return Err(bad(
            path,
            "space directions",
            format!("{} entries for {dim} axes", toks.len()),
        ));
    }
    let mut out = Vec::new();
    for t in &toks {
        if t.eq_ignore_ascii_case("none") {
            out.push(None);
            continue;
        }
        match parse_vector(t) {
            Some(xs) if xs.len() == 3 && xs.iter().all(|x| x.is_finite()) => {
                out.push(Some(Vector3::new(xs[0], xs[1], xs[2])));
            }
            _ => {
                return Err(bad(
                    path,
                    "space directions",
                    format!("{t:?} is not a 3-vector (x,y,z) of finite numbers or none"),
                ));
            }
        }
    }
    Ok(Some(out))
}

/// The one non-spatial axis of size > 1 (if any), with `frame` checked against it. `oriented`:
/// `kinds` or `space directions` said which axes are spatial.
fn frame_axis(
    path: &Path,
    array: &Array,
    spatial: &[bool],
    kinds: Option<&[String]>,
    oriented: bool,
    frame: usize,
    warnings: &mut Vec<String>,
) -> Result<Option<usize>, NrrdError> {
    let (dim, sizes) = (array.dim, &array.sizes);
    let describe = |i: usize| {
        kinds
            .map(|k| k[i].clone())
            .unwrap_or_else(|| "non-spatial".into())
    };
    let big_ns: Vec<usize> = (0..dim).filter(|&i| !spatial[i] && sizes[i] > 1).collect();
    if big_ns.len() > 1 {
        return Err(unsupported(
            path,
            format!(
                "more than one non-spatial axis (axes {big_ns:?}: {})",
                big_ns
                    .iter()
                    .map(|&i| describe(i))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            "extract one 3D volume first",
        ));
    }
    let frame_axis = big_ns.first().copied();
    let out_of_range = |axis, kind, frames| NrrdError::FrameOutOfRange {
        path: path.to_path_buf(),
        frame,
        axis,
        kind,
        frames,
    };
    let Some(a) = frame_axis else {
        if frame != 0 {
            return Err(out_of_range(dim, "no non-spatial axis".into(), 1));
        }
        return Ok(None);
    };
    if frame as u64 >= sizes[a] {
        return Err(out_of_range(a, describe(a), sizes[a] as usize));
    }
    if !oriented {
        warnings.push(format!(
            "axis {a} of the 4D array is taken as the frame axis (no kinds or space directions say which)"
        ));
    }
    warnings.push(format!(
        "axis {a} ({}, {} entries) is not spatial: frame {frame} of it is used",
        describe(a),
        sizes[a],
    ));
    Ok(frame_axis)
}

/// `space units` as a factor to mm (1 with a warning when not understood).
fn units_scale(h: &Header, warnings: &mut Vec<String>) -> f64 {
    let Some(v) = h.get("space units") else {
        return 1.0;
    };
    let us: Vec<String> = v
        .split_whitespace()
        .map(|u| u.trim_matches('"').to_ascii_lowercase())
        .collect();
    let scale = |u: &str| match u {
        "mm" | "millimeter" | "millimeters" | "millimetre" | "millimetres" => Some(1.0),
        "m" | "meter" | "meters" | "metre" | "metres" => Some(1000.0),
        "cm" => Some(10.0),
        "um" | "micron" | "microns" | "µm" => Some(1e-3),
        _ => None,
    };
    match us.first().map(|u| (u, scale(u))) {
        Some((u, Some(s))) if us.iter().all(|x| x == u) => s,
        _ => {
            warnings.push(format!("space units {v}: not understood; mm assumed"));
            1.0
        }
    }
}

/// The affine: `space directions` + `space origin` in the header's space, or (without
/// directions) `spacings` on an identity LPS direction; a 2D image gets the normal as 3rd axis.
fn placement(
    path: &Path,
    h: &Header,
    array: &Array,
    axes: &Axes,
    warnings: &mut Vec<String>,
) -> Result<Placement, NrrdError> {
    let units_scale = units_scale(h, warnings);
    let mut cols = Matrix3::zeros();
    let (world, affine_fields) = match &axes.directions {
        Some(d) => {
            for (c, &a) in axes.spatial_axes.iter().enumerate() {
                if let Some(v) = d[a] {
                    cols.set_column(c, &(v * units_scale));
                }
            }
            let w = axes.world.unwrap_or(World::Lps);
            let origin_field = if h.get("space origin").is_some() {
                "space origin"
            } else {
                warnings.push("no `space origin`: origin 0".into());
                "origin 0"
            };
            let name = axes
                .space
                .clone()
                .unwrap_or_else(|| "space dimension 3".into());
            (w, format!("nrrd: space directions+{origin_field} ({name})"))
        }
        None => {
            spacing_columns(
                path,
                h,
                array.dim,
                &axes.spatial_axes,
                units_scale,
                &mut cols,
                warnings,
            )?;
            (
                World::Lps,
                "nrrd: spacings, identity direction (LPS)".to_string(),
            )
        }
    };
    let origin = match h.get("space origin") {
        Some(v) => match parse_vector(v.trim()) {
            Some(xs) if xs.len() == 3 && xs.iter().all(|x| x.is_finite()) => {
                Vector3::new(xs[0], xs[1], xs[2]) * units_scale
            }
            _ => {
                return Err(bad(
                    path,
                    "space origin",
                    format!("{v:?} is not a 3-vector (x,y,z) of finite numbers"),
                ));
            }
        },
        None => Vector3::zeros(),
    };
    if axes.spatial_axes.len() == 2 {
        let n = normal_of(cols.column(0).into_owned(), cols.column(1).into_owned());
        cols.set_column(2, &n);
    }
    let affine = ras_affine(cols, origin, world);
    Ok(Placement {
        cols,
        affine,
        affine_fields,
    })
}

/// Without `space directions`: the diagonal of `cols` from `spacings` (1 mm, with a warning,
/// where a spacing is missing or `nan`), and the warning that the header has no orientation.
fn spacing_columns(
    path: &Path,
    h: &Header,
    dim: usize,
    spatial_axes: &[usize],
    units_scale: f64,
    cols: &mut Matrix3<f64>,
    warnings: &mut Vec<String>,
) -> Result<(), NrrdError> {
    let sp: Vec<Option<f64>> = match h.get("spacings") {
        Some(v) => {
            let toks: Vec<&str> = v.split_whitespace().collect();
            if toks.len() != dim {
                return Err(bad(
                    path,
                    "spacings",
                    format!("{} entries for {dim} axes", toks.len()),
                ));
            }
            toks.iter()
                .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite() && *x != 0.0))
                .collect()
        }
        None => vec![None; dim],
    };
    for (c, &a) in spatial_axes.iter().enumerate() {
        let s = match sp[a] {
            Some(s) => s.abs(),
            None => {
                warnings.push(format!("axis {a} has no spacing: 1 mm assumed"));
                1.0
            }
        };
        cols[(c, c)] = s * units_scale;
    }
    warnings.push(
        "no `space directions`: no orientation in the header; placed as ITK does (LPS, identity direction, origin 0)"
            .into(),
    );
    Ok(())
}

/// The grid of one 3D frame: the sizes of the spatial axes (1 for the missing third of a 2D
/// image).
fn frame_grid(array: &Array, axes: &Axes) -> [u64; 3] {
    std::array::from_fn(|c| axes.spatial_axes.get(c).map_or(1, |&a| array.sizes[a]))
}

/// The payload read and the values of its frame range (the sizes checked first).
fn read_voxels(
    path: &Path,
    array: &Array,
    s: &Storage,
    axes: &Axes,
    frame: usize,
    warnings: &mut Vec<String>,
) -> Result<(Payload, Vec<f32>), NrrdError> {
    let grid = frame_grid(array, axes);
    let frame_values = grid[0].saturating_mul(grid[1]).saturating_mul(grid[2]);
    let total = rawdata::checked_total(&array.sizes, frame_values, array.scalar)
        .map_err(|r| bad(path, "sizes", r))?;
    let start = match (s.byte_skip, s.encoding) {
        (-1, Encoding::Raw) => Start::End,
        (-1, _) => {
            return Err(bad(
                path,
                "byte skip",
                "-1 (data at the end of the file) is only meaningful with raw encoding".into(),
            ));
        }
        (b, Encoding::Raw | Encoding::Ascii) => Start::At(b as u64),
        (_, _) => Start::At(0),
    };
    let payload = Payload {
        base: s.base,
        start,
        line_skip: s.line_skip as u64,
        encoding: s.encoding,
        compressed_size: None,
        skip_decompressed: if s.encoding == Encoding::Gzip {
            s.byte_skip.max(0) as u64
        } else {
            0
        },
        exact: !s.attached && s.line_skip == 0 && s.byte_skip == 0 && s.encoding == Encoding::Raw,
        scalar: array.scalar,
        big_endian: s.big,
    };
    let keep = rawdata::frame_range(&array.sizes, axes.frame_axis, frame as u64, total);
    let values =
        rawdata::read_values(&s.data_file, &payload, total, keep, warnings).map_err(|source| {
            NrrdError::Data {
                path: path.to_path_buf(),
                place: if s.attached {
                    "after the header".into()
                } else {
                    format!("data file {}", s.data_file.display())
                },
                source,
            }
        })?;
    Ok((payload, values))
}

/// What `medsurf info` shows of the header, in NIfTI terms.
fn header_summary(
    h: &Header,
    array: &Array,
    s: &Storage,
    axes: &Axes,
    placement: &Placement,
    payload: &Payload,
) -> HeaderSummary {
    HeaderSummary {
        version: 0,
        dims: array.sizes.iter().map(|&d| d as i64).collect(),
        pixdim: (0..3).map(|c| placement.cols.column(c).norm()).collect(),
        qfac: 1.0,
        datatype: array.scalar.nifti_code(),
        datatype_name: array.scalar.name().to_string(),
        sform_code: 0,
        qform_code: 0,
        spatial_unit: "mm".into(),
        scl_slope: 1.0,
        scl_inter: 0.0,
        descrip: h.get("content").unwrap_or("").to_string(),
        byte_order: if s.big {
            ByteOrder::Big
        } else {
            ByteOrder::Little
        },
        gzip: s.encoding == Encoding::Gzip,
        vox_offset: match payload.start {
            Start::At(b) => payload.base + b,
            Start::End => 0,
        },
        extensions: 0,
        frames: axes.frame_axis.map_or(1, |a| array.sizes[a] as usize),
        sform: None,
        qform: None,
        sform_qform_difference_mm: None,
    }
}
