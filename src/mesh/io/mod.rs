//! Mesh readers and writers (PLY, OBJ, OFF, STL), chosen by file extension.
//!
//! What it does:
//! - [`read_mesh`] reads `.ply` (ASCII, binary little- and big-endian, through `ply-rs-bw`),
//!   `.obj` (`v` and `f` lines; `a`, `a/b`, `a/b/c`, `a//c` and negative indices), `.off`
//!   (`OFF`/`COFF`/`NOFF`/`CNOFF`/`STOFF` headers, `#` comments, colours after the indices
//!   ignored) and `.stl` (ASCII or binary, detected by content; exactly coincident vertices
//!   are welded in first-seen order). Polygons with more than three vertices are
//!   fan-triangulated, with one warning per file.
//! - [`write_mesh`] writes PLY (binary little-endian by default, ASCII on request, `double`
//!   positions by default so that a round trip is bit-exact, optional normals, colours and
//!   header comments), OBJ, OFF and binary STL, always atomically through
//!   [`crate::io_util::write_atomic`].
//!
//! Every malformed input gives a [`MeshIoError`] that names the file and the problem (with a
//! line number for the text formats); readers never panic.

mod obj;
mod off;
mod ply;
mod stl;

use crate::mesh::{MeshError, TriMesh};
use nalgebra::{Point3, Vector3};
use std::fmt;
use std::path::{Path, PathBuf};

pub use ply::read_ply_comments;

/// The file formats medsurf reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// Wavefront OBJ (geometry only).
    Obj,
    /// Object File Format.
    Off,
    /// STL (ASCII or binary when reading; binary when writing).
    Stl,
}

/// The supported extensions, for error messages.
pub const SUPPORTED_EXTENSIONS: &str = ".ply, .obj, .off, .stl";

impl MeshFormat {
    /// The format of `path` from its extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<MeshFormat, MeshIoError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "ply" => Ok(MeshFormat::Ply),
            "obj" => Ok(MeshFormat::Obj),
            "off" => Ok(MeshFormat::Off),
            "stl" => Ok(MeshFormat::Stl),
            _ => Err(MeshIoError::UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

impl fmt::Display for MeshFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MeshFormat::Ply => "PLY",
            MeshFormat::Obj => "OBJ",
            MeshFormat::Off => "OFF",
            MeshFormat::Stl => "STL",
        })
    }
}

/// Errors reading or writing a mesh file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshIoError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The extension is not one of the supported formats.
    #[error(
        "{}: unknown mesh format {}; supported extensions are {SUPPORTED_EXTENSIONS}",
        .path.display(),
        if .extension.is_empty() { "(no extension)".to_string() } else { format!("'.{}'", .extension) }
    )]
    UnknownFormat { path: PathBuf, extension: String },
    /// The content is malformed: truncated, wrong counts, bad numbers, bad indices...
    #[error("{}: {}{message}", .path.display(), line_prefix(*.line))]
    Parse {
        path: PathBuf,
        /// 1-based line number, for text formats.
        line: Option<usize>,
        message: String,
    },
    /// The arrays read do not form a valid mesh (index out of range, non-finite coordinate).
    #[error("{}: {source}", .path.display())]
    Mesh {
        path: PathBuf,
        #[source]
        source: MeshError,
    },
    /// The [`WriteOptions`] do not fit the mesh (wrong number of normals or colours, a comment
    /// with a line break).
    #[error("{}: {message}", .path.display())]
    InvalidOptions { path: PathBuf, message: String },
}

fn line_prefix(line: Option<usize>) -> String {
    match line {
        Some(l) => format!("line {l}: "),
        None => String::new(),
    }
}

impl MeshIoError {
    pub(crate) fn parse(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        MeshIoError::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        MeshIoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Precision of PLY vertex positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PositionPrecision {
    /// `double` (lossless round trip of `f64` positions). The default.
    #[default]
    Float64,
    /// `float` (half the size, about 7 significant digits).
    Float32,
}

/// Options for [`write_mesh`].
///
/// PLY honours every field. OBJ writes `comments` as `#` lines and `normals` as `vn` lines;
/// OFF and STL have no place for them and ignore them (and STL is always binary `f32`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WriteOptions {
    /// PLY: ASCII instead of binary little-endian.
    pub ascii: bool,
    /// PLY: header `comment ...` lines (for example `SPACE=RAS`). No line breaks.
    pub comments: Vec<String>,
    /// Per-vertex normals (PLY `nx ny nz` floats; OBJ `vn`). One per vertex.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// PLY: per-vertex colours (`red green blue` uchar). One per vertex.
    pub colors: Option<Vec<[u8; 3]>>,
    /// PLY: position precision (default `double`).
    pub precision: PositionPrecision,
}

impl WriteOptions {
    /// Binary PLY with these header comments.
    pub fn with_comments<I, S>(comments: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        WriteOptions {
            comments: comments.into_iter().map(Into::into).collect(),
            ..Default::default()
        }
    }

    fn check(&self, path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
        let bad = |message: String| MeshIoError::InvalidOptions {
            path: path.to_path_buf(),
            message,
        };
        if let Some(n) = &self.normals
            && n.len() != mesh.n_vertices()
        {
            return Err(bad(format!(
                "{} normals given for {} vertices",
                n.len(),
                mesh.n_vertices()
            )));
        }
        if let Some(c) = &self.colors
            && c.len() != mesh.n_vertices()
        {
            return Err(bad(format!(
                "{} colours given for {} vertices",
                c.len(),
                mesh.n_vertices()
            )));
        }
        if let Some(c) = self.comments.iter().find(|c| c.contains(['\n', '\r'])) {
            return Err(bad(format!("comment {c:?} contains a line break")));
        }
        Ok(())
    }
}

/// Reads a mesh, choosing the format by extension (case-insensitive).
///
/// Errors: [`MeshIoError`] naming the file: unknown extension, unreadable file, malformed
/// content (with a line number for text formats), index out of range, non-finite
/// coordinate, face with fewer than three vertices.
pub fn read_mesh(path: impl AsRef<Path>) -> Result<TriMesh, MeshIoError> {
    let path = path.as_ref();
    let format = MeshFormat::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|e| MeshIoError::io(path, e))?;
    parse_mesh(&bytes, format, path)
}

/// Parses mesh file content already in memory; `path` is only used in messages.
pub fn parse_mesh(bytes: &[u8], format: MeshFormat, path: &Path) -> Result<TriMesh, MeshIoError> {
    let (positions, faces, polygons) = match format {
        MeshFormat::Ply => ply::parse(bytes, path)?,
        MeshFormat::Obj => obj::parse(bytes, path)?,
        MeshFormat::Off => off::parse(bytes, path)?,
        MeshFormat::Stl => stl::parse(bytes, path)?,
    };
    if polygons > 0 {
        tracing::warn!(
            "{}: {polygons} polygons with more than 3 vertices were fan-triangulated",
            path.display()
        );
    }
    TriMesh::new(positions, faces).map_err(|source| MeshIoError::Mesh {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes a mesh, choosing the format by extension, atomically (a failed write leaves no
/// file). PLY honours every [`WriteOptions`] field; STL is binary with `f32` coordinates.
pub fn write_mesh(
    path: impl AsRef<Path>,
    mesh: &TriMesh,
    options: &WriteOptions,
) -> Result<(), MeshIoError> {
    let path = path.as_ref();
    let format = MeshFormat::from_path(path)?;
    options.check(path, mesh)?;
    let result = match format {
        MeshFormat::Ply => {
            let bytes = ply::encode(mesh, options);
            crate::io_util::write_bytes_atomic(path, &bytes)
        }
        MeshFormat::Obj => crate::io_util::write_atomic(path, |w| obj::write(w, mesh, options)),
        MeshFormat::Off => crate::io_util::write_atomic(path, |w| off::write(w, mesh)),
        MeshFormat::Stl => {
            let bytes = stl::encode(mesh);
            crate::io_util::write_bytes_atomic(path, &bytes)
        }
    };
    result.map_err(|e| MeshIoError::io(path, e))
}

/// Encodes a mesh as PLY bytes in memory (see [`write_mesh`]).
pub fn encode_ply(mesh: &TriMesh, options: &WriteOptions) -> Vec<u8> {
    ply::encode(mesh, options)
}

/// What a reader returns: positions, triangles, and the number of polygons fan-triangulated.
pub(crate) type Parsed = (Vec<Point3<f64>>, Vec<[u32; 3]>, usize);

/// Appends polygon `idx` (>= 3 vertices) as a triangle fan; returns true if it had more than 3.
#[inline]
pub(crate) fn push_polygon(idx: &[u32], faces: &mut Vec<[u32; 3]>) -> bool {
    for k in 1..idx.len() - 1 {
        faces.push([idx[0], idx[k], idx[k + 1]]);
    }
    idx.len() > 3
}

/// Parses one finite `f64`, for the text readers.
#[inline]
pub(crate) fn parse_coord(tok: &str) -> Option<f64> {
    tok.parse::<f64>().ok().filter(|v| v.is_finite())
}
