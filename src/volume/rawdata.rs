//! Shared machinery of the key-value volume formats (MetaImage, NRRD): scalar types, reading
//! the voxel payload of a data file (raw, zlib, gzip or ASCII, with skips) with its size checked
//! before anything large is allocated, decoding to `f32`, picking one frame of a 4D array, and
//! placing an LPS/RAS direction-spacing-origin triple as our RAS affine.

use super::nifti::MAX_VOXELS;
use nalgebra::{Matrix3, Matrix4, Vector3};
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

/// A scalar voxel type of a MetaImage or NRRD file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scalar {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl Scalar {
    /// Bytes per value.
    pub(crate) fn size(self) -> usize {
        match self {
            Scalar::U8 | Scalar::I8 => 1,
            Scalar::U16 | Scalar::I16 => 2,
            Scalar::U32 | Scalar::I32 | Scalar::F32 => 4,
            Scalar::U64 | Scalar::I64 | Scalar::F64 => 8,
        }
    }

    /// The NIfTI name of the same type (`uint8`, `int16`, `float32`, ...).
    pub(crate) fn name(self) -> &'static str {
        match self {
            Scalar::U8 => "uint8",
            Scalar::I8 => "int8",
            Scalar::U16 => "uint16",
            Scalar::I16 => "int16",
            Scalar::U32 => "uint32",
            Scalar::I32 => "int32",
            Scalar::U64 => "uint64",
            Scalar::I64 => "int64",
            Scalar::F32 => "float32",
            Scalar::F64 => "float64",
        }
    }

    /// The NIfTI datatype code of the same type (for [`super::HeaderSummary::datatype`]).
    pub(crate) fn nifti_code(self) -> i16 {
        match self {
            Scalar::U8 => 2,
            Scalar::I8 => 256,
            Scalar::U16 => 512,
            Scalar::I16 => 4,
            Scalar::U32 => 768,
            Scalar::I32 => 8,
            Scalar::U64 => 1280,
            Scalar::I64 => 1024,
            Scalar::F32 => 16,
            Scalar::F64 => 64,
        }
    }
}

/// How the voxel values are stored in the data file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Encoding {
    /// Binary values as they are.
    Raw,
    /// A zlib (or gzip, detected from the first bytes) stream of the binary values
    /// (MetaImage `CompressedData = True`).
    Zlib,
    /// A gzip stream of the binary values (NRRD `encoding: gzip`).
    Gzip,
    /// Whitespace-separated decimal numbers (NRRD `encoding: ascii`, MetaImage
    /// `BinaryData = False`).
    Ascii,
}

/// Where the payload starts in the data file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Start {
    /// This many bytes from the start of the file (after any skipped lines).
    At(u64),
    /// The payload is the last bytes of the file (MetaImage `HeaderSize = -1`, NRRD
    /// `byte skip: -1`); with compression, the compressed size must be known.
    End,
}

/// What to read from one data file.
#[derive(Debug, Clone)]
pub(crate) struct Payload {
    /// Bytes of the file before everything else (the attached header).
    pub base: u64,
    /// Where the values start after `base` and the skipped lines.
    pub start: Start,
    /// Lines to skip after `base` (NRRD `line skip`).
    pub line_skip: u64,
    pub encoding: Encoding,
    /// Size of the compressed stream when the header gives it (MetaImage `CompressedDataSize`).
    pub compressed_size: Option<u64>,
    /// Bytes of the decompressed stream to skip before the values (NRRD `byte skip` with gzip).
    pub skip_decompressed: u64,
    /// The file holds nothing but the payload (a detached raw file with no skips): a length
    /// other than the payload's is an error, not a warning.
    pub exact: bool,
    pub scalar: Scalar,
    pub big_endian: bool,
}

/// Why the voxel data of a MetaImage or NRRD file cannot be read; the format's error adds the
/// file and the header fields.
#[derive(Debug, thiserror::Error)]
pub enum PayloadError {
    #[error("cannot read the data file: {0}")]
    Io(#[from] io::Error),
    #[error(
        "truncated: the header's sizes and type need {expected} bytes (or values) of voxel data but there are only {found}; the file is incomplete or the header is wrong"
    )]
    Truncated { expected: u64, found: u64 },
    #[error(
        "{found} bytes (or values) of voxel data but the header's sizes and type need exactly {expected}; the header does not describe this data"
    )]
    WrongLength { expected: u64, found: u64 },
    #[error("the compressed data is corrupt after {at} decompressed bytes ({message})")]
    Corrupt { at: u64, message: String },
    #[error("{0}")]
    Other(String),
}

/// The number of values of an array of `sizes`, checked: every size at least 1, the total of
/// one 3D frame (`frame_values`) within [`MAX_VOXELS`], all bytes within 2^50.
pub(crate) fn checked_total(
    sizes: &[u64],
    frame_values: u64,
    scalar: Scalar,
) -> Result<u64, String> {
    if let Some(i) = sizes.iter().position(|&s| s == 0) {
        return Err(format!("size of axis {i} is 0"));
    }
    if frame_values > MAX_VOXELS {
        return Err(format!(
            "{frame_values} voxels per 3D frame exceed the limit of {MAX_VOXELS}; the header is probably corrupt"
        ));
    }
    let total = sizes
        .iter()
        .try_fold(1u64, |a, &s| a.checked_mul(s))
        .filter(|&t| {
            t.checked_mul(scalar.size() as u64)
                .is_some_and(|b| b <= 1 << 50)
        })
        .ok_or_else(|| format!("sizes {sizes:?} describe an impossibly large array"))?;
    Ok(total)
}

/// Reads values `keep.0 .. keep.1` (counted in values, not bytes) of the payload of `total`
/// values in `file`, decoded to `f32`. Every value of the payload is accounted for: a payload
/// shorter than `total` values is [`PayloadError::Truncated`]; a longer one is an error for
/// compressed or `exact` payloads and a warning otherwise (pushed on `warnings`).
pub(crate) fn read_values(
    file: &Path,
    p: &Payload,
    total: u64,
    keep: (u64, u64),
    warnings: &mut Vec<String>,
) -> Result<Vec<f32>, PayloadError> {
    // A header may name any path: a device (/dev/zero, /dev/urandom), a pipe (opening one waits
    // for a writer) or a folder holds no voxel data. Checked before opening.
    if !std::fs::metadata(file)?.is_file() {
        return Err(PayloadError::Other(
            "it is not a regular file (a device, pipe or folder holds no voxel data)".into(),
        ));
    }
    let f = File::open(file)?;
    let len = f.metadata()?.len();
    let mut r = BufReader::with_capacity(1 << 20, f);
    r.seek(SeekFrom::Start(p.base))?;
    let mut pos = p.base;
    for _ in 0..p.line_skip {
        let mut line = Vec::new();
        let n = (&mut r).take(1 << 20).read_until(b'\n', &mut line)?;
        if n == 0 {
            return Err(PayloadError::Other(format!(
                "it ends before the {} lines to skip (line skip)",
                p.line_skip
            )));
        }
        pos += n as u64;
    }
    match p.encoding {
        Encoding::Raw => read_raw(&mut r, p, total, keep, pos, len, warnings),
        Encoding::Zlib | Encoding::Gzip => read_compressed(&mut r, p, total, keep, pos, len),
        Encoding::Ascii => read_ascii(&mut r, p, total, keep, len),
    }
}

/// The data file, buffered, standing after `base` and the skipped lines.
type DataReader = BufReader<File>;

/// [`read_values`] of a raw payload: its start (`pos` after the skipped lines, or the end of
/// the file of `len` bytes), its length checked, then only the kept values read.
fn read_raw(
    r: &mut DataReader,
    p: &Payload,
    total: u64,
    keep: (u64, u64),
    pos: u64,
    len: u64,
    warnings: &mut Vec<String>,
) -> Result<Vec<f32>, PayloadError> {
    let vsize = p.scalar.size() as u64;
    let total_bytes = total * vsize;
    let start = match p.start {
        Start::At(b) => pos
            .checked_add(b)
            .ok_or_else(|| PayloadError::Other(format!("offset {b} is absurd")))?,
        Start::End => len
            .checked_sub(total_bytes)
            .ok_or(PayloadError::Truncated {
                expected: total_bytes,
                found: len,
            })?,
    };
    let available = len.saturating_sub(start);
    if available < total_bytes {
        return Err(PayloadError::Truncated {
            expected: total_bytes,
            found: available,
        });
    }
    if available > total_bytes {
        if p.exact {
            return Err(PayloadError::WrongLength {
                expected: total_bytes,
                found: available,
            });
        }
        warnings.push(format!(
            "{} bytes after the voxel data are ignored",
            available - total_bytes
        ));
    }
    r.seek(SeekFrom::Start(start + keep.0 * vsize))?;
    let want = (keep.1 - keep.0) * vsize;
    let mut buf = vec![0u8; want as usize];
    r.read_exact(&mut buf)?;
    Ok(decode(&buf, p.scalar, p.big_endian))
}

/// [`read_values`] of a zlib or gzip payload (gzip detected from its first bytes): the values
/// before `keep` skipped, the kept ones decoded, the rest counted, so that a short or long
/// stream is an error.
fn read_compressed(
    r: &mut DataReader,
    p: &Payload,
    total: u64,
    keep: (u64, u64),
    pos: u64,
    len: u64,
) -> Result<Vec<f32>, PayloadError> {
    let vsize = p.scalar.size() as u64;
    let total_bytes = total * vsize;
    let start = match (p.start, p.compressed_size) {
        (Start::At(b), _) => pos + b,
        (Start::End, Some(c)) => len.checked_sub(c).ok_or(PayloadError::Truncated {
            expected: c,
            found: len,
        })?,
        (Start::End, None) => {
            return Err(PayloadError::Other(
                "the data is said to be at the end of the file but its compressed size is unknown"
                    .into(),
            ));
        }
    };
    r.seek(SeekFrom::Start(start))?;
    let limit = p.compressed_size.unwrap_or(u64::MAX);
    if let Some(c) = p.compressed_size
        && len.saturating_sub(start) < c
    {
        return Err(PayloadError::Truncated {
            expected: c,
            found: len.saturating_sub(start),
        });
    }
    let mut src = r.by_ref().take(limit);
    let head = src.fill_buf()?;
    let gzip = p.encoding == Encoding::Gzip || head.starts_with(&[0x1f, 0x8b]);
    let mut dec: Box<dyn Read + '_> = if gzip {
        Box::new(flate2::read::MultiGzDecoder::new(src))
    } else {
        Box::new(flate2::read::ZlibDecoder::new(src))
    };
    let corrupt = |at: u64, e: io::Error| PayloadError::Corrupt {
        at,
        message: e.to_string(),
    };
    let skip = p.skip_decompressed + keep.0 * vsize;
    let skipped =
        io::copy(&mut (&mut dec).take(skip), &mut io::sink()).map_err(|e| corrupt(0, e))?;
    let want = (keep.1 - keep.0) * vsize;
    let mut buf = Vec::with_capacity(want.min(1 << 24) as usize);
    let got = (&mut dec)
        .take(want)
        .read_to_end(&mut buf)
        .map_err(|e| corrupt(skipped, e))? as u64;
    let rest = total_bytes - keep.1 * vsize;
    let tail = io::copy(&mut (&mut dec).take(rest + 1), &mut io::sink())
        .map_err(|e| corrupt(skipped + got, e))?;
    let found = (skipped + got + tail).saturating_sub(p.skip_decompressed);
    if found < total_bytes {
        return Err(PayloadError::Truncated {
            expected: total_bytes,
            found,
        });
    }
    if found > total_bytes {
        let extra =
            io::copy(&mut dec, &mut io::sink()).map_err(|e| corrupt(skipped + got + tail, e))?;
        return Err(PayloadError::WrongLength {
            expected: total_bytes,
            found: found + extra,
        });
    }
    Ok(decode(&buf, p.scalar, p.big_endian))
}

/// [`read_values`] of an ASCII payload: whitespace- or comma-separated numbers, exactly
/// `total` of them.
fn read_ascii(
    r: &mut DataReader,
    p: &Payload,
    total: u64,
    keep: (u64, u64),
    len: u64,
) -> Result<Vec<f32>, PayloadError> {
    let start = match p.start {
        Start::At(b) => b, // relative to the current position
        Start::End => {
            return Err(PayloadError::Other(
                "ASCII data cannot be located from the end of the file (byte skip -1)".into(),
            ));
        }
    };
    io::copy(&mut r.by_ref().take(start), &mut io::sink())?;
    // ASCII needs a few bytes per value: the file length bounds what can be in it.
    if total > len {
        return Err(PayloadError::Truncated {
            expected: total,
            found: len,
        });
    }
    let mut text = String::new();
    r.read_to_string(&mut text)
        .map_err(|e| PayloadError::Other(format!("the ASCII data is not text ({e})")))?;
    let mut out = Vec::with_capacity((keep.1 - keep.0) as usize);
    let mut n = 0u64;
    for tok in text.split(|c: char| c.is_whitespace() || c == ',') {
        if tok.is_empty() {
            continue;
        }
        let v: f64 = tok.parse().map_err(|_| {
            PayloadError::Other(format!(
                "value {n} of the ASCII data, {tok:?}, is not a number"
            ))
        })?;
        if n >= keep.0 && n < keep.1 {
            out.push(v as f32);
        }
        n += 1;
    }
    if n < total {
        return Err(PayloadError::Truncated {
            expected: total,
            found: n,
        });
    }
    if n > total {
        return Err(PayloadError::WrongLength {
            expected: total,
            found: n,
        });
    }
    Ok(out)
}

/// Decodes binary values of `scalar` in the given byte order to `f32`.
pub(crate) fn decode(raw: &[u8], scalar: Scalar, big: bool) -> Vec<f32> {
    fn run<const N: usize>(raw: &[u8], big: bool, conv: fn([u8; N]) -> f64) -> Vec<f32> {
        raw.chunks_exact(N)
            .map(|c| {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                if big {
                    a.reverse();
                }
                conv(a) as f32
            })
            .collect()
    }
    match scalar {
        Scalar::U8 => raw.iter().map(|&b| b as f32).collect(),
        Scalar::I8 => raw.iter().map(|&b| b as i8 as f32).collect(),
        Scalar::I16 => run::<2>(raw, big, |a| i16::from_le_bytes(a) as f64),
        Scalar::U16 => run::<2>(raw, big, |a| u16::from_le_bytes(a) as f64),
        Scalar::I32 => run::<4>(raw, big, |a| i32::from_le_bytes(a) as f64),
        Scalar::U32 => run::<4>(raw, big, |a| u32::from_le_bytes(a) as f64),
        Scalar::I64 => run::<8>(raw, big, |a| i64::from_le_bytes(a) as f64),
        Scalar::U64 => run::<8>(raw, big, |a| u64::from_le_bytes(a) as f64),
        Scalar::F32 => run::<4>(raw, big, |a| f32::from_le_bytes(a) as f64),
        Scalar::F64 => run::<8>(raw, big, f64::from_le_bytes),
    }
}

/// The values range to read for frame `frame` of the axis `axis` of an array of `sizes` (x
/// fastest): contiguous when the axis is the slowest one, else the whole array.
pub(crate) fn frame_range(
    sizes: &[u64],
    axis: Option<usize>,
    frame: u64,
    total: u64,
) -> (u64, u64) {
    match axis {
        Some(a) if a + 1 == sizes.len() => {
            let inner: u64 = sizes[..a].iter().product();
            (frame * inner, (frame + 1) * inner)
        }
        _ => (0, total),
    }
}

/// Picks index `frame` of axis `axis` out of `values` (the range given by [`frame_range`]),
/// giving the remaining axes in their order.
pub(crate) fn pick_frame(
    values: Vec<f32>,
    sizes: &[u64],
    axis: Option<usize>,
    frame: u64,
) -> Vec<f32> {
    let Some(a) = axis else { return values };
    if a + 1 == sizes.len() {
        return values;
    }
    let inner: usize = sizes[..a].iter().product::<u64>() as usize;
    let n = sizes[a] as usize;
    let outer: usize = sizes[a + 1..].iter().product::<u64>() as usize;
    let f = frame as usize;
    let mut out = Vec::with_capacity(inner * outer);
    for o in 0..outer {
        let base = (o * n + f) * inner;
        out.extend_from_slice(&values[base..base + inner]);
    }
    out
}

/// World space of a header's directions and origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum World {
    /// x left, y posterior, z superior (ITK, DICOM, Slicer's files).
    Lps,
    /// x right, y anterior, z superior (NIfTI, medsurf).
    Ras,
    /// x left, y anterior, z superior (Analyze).
    Las,
}

/// The RAS voxel -> world affine of axis vectors `columns` (direction times spacing, one per
/// voxel axis i, j, k) and `origin`, both given in `world`: `x` (and `y` for LPS) rows negated.
pub(crate) fn ras_affine(
    columns: Matrix3<f64>,
    origin: Vector3<f64>,
    world: World,
) -> Matrix4<f64> {
    let flip = match world {
        World::Lps => Vector3::new(-1.0, -1.0, 1.0),
        World::Ras => Vector3::new(1.0, 1.0, 1.0),
        World::Las => Vector3::new(-1.0, 1.0, 1.0),
    };
    let mut m = Matrix4::identity();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = flip[r] * columns[(r, c)] + 0.0; // no -0 in reports
        }
        m[(r, 3)] = flip[r] * origin[r] + 0.0;
    }
    m
}

/// A unit vector orthogonal to `a` and `b` (for the missing k axis of a 2D image), or z.
pub(crate) fn normal_of(a: Vector3<f64>, b: Vector3<f64>) -> Vector3<f64> {
    let n = a.cross(&b);
    if n.norm() > 0.0 && n.norm().is_finite() {
        n / n.norm()
    } else {
        Vector3::z()
    }
}

/// Parses whitespace-separated numbers, `None` if any is not a number.
pub(crate) fn parse_numbers(s: &str) -> Option<Vec<f64>> {
    s.split_whitespace()
        .map(|t| t.parse::<f64>().ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pick_frames() {
        // sizes (2 channels, 3 x): values c + 2 x
        let v: Vec<f32> = (0..6).map(|i| i as f32).collect();
        assert_eq!(
            pick_frame(v.clone(), &[2, 3], Some(0), 1),
            vec![1.0, 3.0, 5.0]
        );
        assert_eq!(frame_range(&[3, 2], Some(1), 1, 6), (3, 6));
        assert_eq!(
            pick_frame(v, &[3, 2], Some(1), 1),
            (0..6).map(|i| i as f32).collect::<Vec<_>>()
        );
    }

    #[test]
    fn decode_orders() {
        assert_eq!(decode(&[1, 2], Scalar::U16, false), vec![513.0]);
        assert_eq!(decode(&[1, 2], Scalar::U16, true), vec![258.0]);
        assert_eq!(decode(&[0xff], Scalar::I8, false), vec![-1.0]);
    }
}
