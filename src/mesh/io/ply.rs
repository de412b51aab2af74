//! PLY: reading through `ply-rs-bw` (ASCII, binary LE/BE), writing with a hand-written encoder.

use super::{MeshIoError, Parsed, PositionPrecision, WriteOptions, push_polygon};
use crate::mesh::TriMesh;
use nalgebra::Point3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    ElementDef, Encoding, Header, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType,
};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

#[derive(Default)]
struct Vertex {
    p: [f64; 3],
}

impl Vertex {
    #[inline]
    fn set(&mut self, name: &str, v: f64) -> PropertyAccessResult {
        let i = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return PropertyAccessResult::Ignored,
        };
        self.p[i] = v;
        PropertyAccessResult::Set
    }
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex::default()
    }
    fn set_char(&mut self, n: &str, v: i8) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_uchar(&mut self, n: &str, v: u8) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_short(&mut self, n: &str, v: i16) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_ushort(&mut self, n: &str, v: u16) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_int(&mut self, n: &str, v: i32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_uint(&mut self, n: &str, v: u32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_float(&mut self, n: &str, v: f32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_double(&mut self, n: &str, v: f64) -> PropertyAccessResult {
        self.set(n, v)
    }
}

/// A face: up to three indices inline, longer polygons in `extra`; `bad` marks a negative
/// index (the value kept for the message).
#[derive(Default)]
struct Face {
    len: u32,
    tri: [u32; 3],
    extra: Vec<u32>,
    negative: Option<i64>,
}

impl Face {
    fn set_list<T: Copy + Into<i64>>(&mut self, name: &str, v: &[T]) -> PropertyAccessResult {
        if name != "vertex_indices" && name != "vertex_index" {
            return PropertyAccessResult::Ignored;
        }
        self.len = v.len().min(u32::MAX as usize) as u32;
        let mut conv = v.iter().map(|&x| {
            let x: i64 = x.into();
            if x < 0 || x > u32::MAX as i64 {
                self.negative.get_or_insert(x);
                0
            } else {
                x as u32
            }
        });
        if v.len() <= 3 {
            for slot in self.tri.iter_mut().take(v.len()) {
                *slot = conv.next().unwrap_or(0);
            }
        } else {
            self.extra = conv.collect();
        }
        PropertyAccessResult::Set
    }
}

impl PropertyAccess for Face {
    fn new() -> Self {
        Face::default()
    }
    fn set_list_char(&mut self, n: &str, v: Vec<i8>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_uchar(&mut self, n: &str, v: Vec<u8>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_short(&mut self, n: &str, v: Vec<i16>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_ushort(&mut self, n: &str, v: Vec<u16>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_int(&mut self, n: &str, v: Vec<i32>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_uint(&mut self, n: &str, v: Vec<u32>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
}

/// Skips every property of an element that is neither `vertex` nor `face`.
struct Ignore;
impl PropertyAccess for Ignore {
    fn new() -> Self {
        Ignore
    }
}

fn header_of<'a>(bytes: &'a [u8], path: &Path) -> Result<(Reader<&'a [u8]>, Header), MeshIoError> {
    let mut reader = Reader::new(bytes);
    let header = Parser::<Ignore>::new()
        .read_header(&mut reader)
        .map_err(|e| {
            MeshIoError::parse(
                path,
                e.line(),
                format!("bad PLY header: {}", ply_message(&e)),
            )
        })?;
    Ok((reader, header))
}

/// Reads the header `comment` lines of a PLY file (for example `SPACE=RAS`).
pub fn read_ply_comments(path: impl AsRef<Path>) -> Result<Vec<String>, MeshIoError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| MeshIoError::io(path, e))?;
    let (_, header) = header_of(&bytes, path)?;
    Ok(header.comments)
}

fn is_int(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Parsed, MeshIoError> {
    let (mut reader, header) = header_of(bytes, path)?;
    let perr = |m: String| MeshIoError::parse(path, None, m);
    let vdef = header
        .elements
        .get("vertex")
        .ok_or_else(|| perr("PLY has no 'vertex' element".into()))?;
    for axis in ["x", "y", "z"] {
        match vdef.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(perr(format!("PLY vertex property '{axis}' is a list")));
            }
            None => return Err(perr(format!("PLY vertex element has no property '{axis}'"))),
        }
    }
    let mut face_list: Option<&str> = None;
    if let Some(fdef) = header.elements.get("face") {
        let prop = fdef
            .properties
            .get("vertex_indices")
            .or_else(|| fdef.properties.get("vertex_index"))
            .ok_or_else(|| {
                perr("PLY face element has no 'vertex_indices' or 'vertex_index' list".into())
            })?;
        match &prop.data_type {
            PropertyType::List(_, t) if is_int(t) => {}
            _ => {
                return Err(perr(format!(
                    "PLY face property '{}' must be a list of integers",
                    prop.name
                )));
            }
        }
        face_list = Some(prop.name.as_str());
    }
    check_counts(&header, reader.get_ref().len(), face_list).map_err(perr)?;
    let mut verts: Vec<Vertex> = Vec::new();
    let mut faces_raw: Vec<Face> = Vec::new();
    for (name, def) in &header.elements {
        let what = |e: ply_rs_bw::parser::ParseError| {
            MeshIoError::parse(
                path,
                e.line(),
                format!(
                    "reading PLY element '{name}' ({} declared): {}",
                    def.count,
                    ply_message(&e)
                ),
            )
        };
        match name.as_str() {
            "vertex" => {
                verts = Parser::<Vertex>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(what)?
            }
            "face" => {
                faces_raw = Parser::<Face>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(what)?
            }
            // A binary element without properties occupies no bytes: nothing to skip (and
            // reading its count of nothing would take as long as the count is large).
            _ if def.properties.is_empty() && header.encoding != Encoding::Ascii => {}
            _ => {
                Parser::<Ignore>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(what)?;
            }
        }
    }
    let mut positions = Vec::with_capacity(verts.len());
    for (i, v) in verts.iter().enumerate() {
        if !v.p.iter().all(|c| c.is_finite()) {
            return Err(perr(format!(
                "vertex {i} has a non-finite coordinate ({}, {}, {})",
                v.p[0], v.p[1], v.p[2]
            )));
        }
        positions.push(Point3::new(v.p[0], v.p[1], v.p[2]));
    }
    drop(verts);
    let mut faces = Vec::with_capacity(faces_raw.len());
    let mut polygons = 0;
    for (i, f) in faces_raw.iter().enumerate() {
        if let Some(x) = f.negative {
            return Err(perr(format!("face {i} has an invalid vertex index {x}")));
        }
        if f.len < 3 {
            return Err(perr(format!(
                "face {i} has {} vertices; a face needs at least 3",
                f.len
            )));
        }
        let idx: &[u32] = if f.len == 3 { &f.tri } else { &f.extra };
        for &k in idx {
            if k as usize >= positions.len() {
                return Err(perr(format!(
                    "face {i} refers to vertex {k}, but the file has only {} vertices",
                    positions.len()
                )));
            }
        }
        polygons += push_polygon(idx, &mut faces) as usize;
    }
    Ok((positions, faces, polygons))
}

/// The fewest bytes one element of `def` can take: in binary the scalars' sizes and each list's
/// count (a face's index list with at least 3 entries, since a face needs 3 vertices); in ASCII
/// two characters per number (digit and separator), at least one line break.
fn min_element_bytes(def: &ElementDef, ascii: bool, face_list: Option<&str>) -> u64 {
    let mut bytes = 0u64;
    let mut numbers = 0u64;
    for (name, p) in &def.properties {
        match &p.data_type {
            PropertyType::Scalar(t) => {
                bytes += scalar_size(t);
                numbers += 1;
            }
            PropertyType::List(count, item) => {
                let entries = if def.name == "face" && face_list == Some(name.as_str()) {
                    3
                } else {
                    0
                };
                bytes += scalar_size(count) + entries * scalar_size(item);
                numbers += 1 + entries;
            }
        }
    }
    if ascii { (2 * numbers).max(1) } else { bytes }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Refuses element counts that the bytes after the header cannot hold, before anything is
/// read or allocated for them.
fn check_counts(header: &Header, left: usize, face_list: Option<&str>) -> Result<(), String> {
    let ascii = header.encoding == Encoding::Ascii;
    let mut need = 0u64;
    let mut parts = Vec::new();
    for (name, def) in &header.elements {
        let each = min_element_bytes(def, ascii, face_list);
        let n = (def.count as u64).saturating_mul(each);
        need = need.saturating_add(n);
        if n > 0 {
            parts.push(format!("{} '{name}' x {each}", def.count));
        }
    }
    // The last ASCII line may lack its line break.
    let left = left as u64 + u64::from(ascii);
    if need > left {
        return Err(format!(
            "the header declares more than the file holds: {} need at least {need} bytes{}, but only {} follow the header; the file is truncated or its element counts are wrong",
            parts.join(" + "),
            if face_list.is_some() {
                " (a face has at least 3 vertex indices)"
            } else {
                ""
            },
            left - u64::from(ascii)
        ));
    }
    Ok(())
}

/// A `ply-rs` error as one short line, without its own `Line N: ` prefix (the line number is
/// already in [`MeshIoError::Parse`]).
fn ply_message(e: &ply_rs_bw::parser::ParseError) -> String {
    let text = e.to_string();
    let text = match e.line() {
        Some(n) => text
            .strip_prefix(&format!("Line {n}: "))
            .map(str::to_string)
            .unwrap_or(text),
        None => text,
    };
    first_line(&text)
}

fn first_line(s: &str) -> String {
    // ply-rs messages may quote the whole offending line over several lines: keep them short.
    let one: String = s.split('\n').map(str::trim).collect::<Vec<_>>().join(" ");
    if one.len() > 300 {
        let mut cut = 300;
        while !one.is_char_boundary(cut) {
            cut -= 1;
        }
        format!("{}...", &one[..cut])
    } else {
        one
    }
}

/// Encodes a PLY file: header, then vertices (`x y z` double or float, optional `nx ny nz`
/// float, optional `red green blue` uchar) and triangles (`list uchar int vertex_indices`).
pub(super) fn encode(mesh: &TriMesh, o: &WriteOptions) -> Vec<u8> {
    let nv = mesh.n_vertices();
    let nf = mesh.n_faces();
    let mut out = Vec::new();
    let fmt = if o.ascii {
        "ascii"
    } else {
        "binary_little_endian"
    };
    let pt = match o.precision {
        PositionPrecision::Float64 => "double",
        PositionPrecision::Float32 => "float",
    };
    let _ = write!(out, "ply\nformat {fmt} 1.0\n");
    for c in &o.comments {
        let _ = writeln!(out, "comment {c}");
    }
    let _ = writeln!(out, "element vertex {nv}");
    for a in ["x", "y", "z"] {
        let _ = writeln!(out, "property {pt} {a}");
    }
    if o.normals.is_some() {
        for a in ["nx", "ny", "nz"] {
            let _ = writeln!(out, "property float {a}");
        }
    }
    if o.colors.is_some() {
        for a in ["red", "green", "blue"] {
            let _ = writeln!(out, "property uchar {a}");
        }
    }
    // `int` is what every reader expects; `uint` only when indices would not fit.
    let itype = if nv > i32::MAX as usize {
        "uint"
    } else {
        "int"
    };
    let _ = write!(
        out,
        "element face {nf}\nproperty list uchar {itype} vertex_indices\nend_header\n"
    );
    let pos = mesh.positions();
    let f32p = o.precision == PositionPrecision::Float32;
    if o.ascii {
        // Rust's float Display is the shortest string that parses back to the same value.
        for (i, p) in pos.iter().enumerate() {
            if f32p {
                let _ = write!(out, "{} {} {}", p.x as f32, p.y as f32, p.z as f32);
            } else {
                let _ = write!(out, "{} {} {}", p.x, p.y, p.z);
            }
            if let Some(n) = &o.normals {
                let _ = write!(
                    out,
                    " {} {} {}",
                    n[i].x as f32, n[i].y as f32, n[i].z as f32
                );
            }
            if let Some(c) = &o.colors {
                let _ = write!(out, " {} {} {}", c[i][0], c[i][1], c[i][2]);
            }
            out.push(b'\n');
        }
        for f in mesh.faces() {
            let _ = writeln!(out, "3 {} {} {}", f[0], f[1], f[2]);
        }
        return out;
    }
    let pbytes = if f32p { 12 } else { 24 };
    let stride =
        pbytes + if o.normals.is_some() { 12 } else { 0 } + if o.colors.is_some() { 3 } else { 0 };
    let head = out.len();
    out.resize(head + nv * stride + nf * 13, 0);
    let (vbuf, fbuf) = out[head..].split_at_mut(nv * stride);
    const CHUNK: usize = 1 << 14;
    vbuf.par_chunks_mut(stride * CHUNK)
        .enumerate()
        .for_each(|(c, buf)| {
            for (k, rec) in buf.chunks_exact_mut(stride).enumerate() {
                let i = c * CHUNK + k;
                let p = &pos[i];
                let mut at = 0;
                if f32p {
                    for v in [p.x as f32, p.y as f32, p.z as f32] {
                        rec[at..at + 4].copy_from_slice(&v.to_le_bytes());
                        at += 4;
                    }
                } else {
                    for v in [p.x, p.y, p.z] {
                        rec[at..at + 8].copy_from_slice(&v.to_le_bytes());
                        at += 8;
                    }
                }
                if let Some(n) = &o.normals {
                    for v in [n[i].x as f32, n[i].y as f32, n[i].z as f32] {
                        rec[at..at + 4].copy_from_slice(&v.to_le_bytes());
                        at += 4;
                    }
                }
                if let Some(col) = &o.colors {
                    rec[at..at + 3].copy_from_slice(&col[i]);
                }
            }
        });
    let faces = mesh.faces();
    fbuf.par_chunks_mut(13 * CHUNK)
        .enumerate()
        .for_each(|(c, buf)| {
            for (k, rec) in buf.chunks_exact_mut(13).enumerate() {
                let f = &faces[c * CHUNK + k];
                rec[0] = 3;
                for j in 0..3 {
                    rec[1 + 4 * j..5 + 4 * j].copy_from_slice(&f[j].to_le_bytes());
                }
            }
        });
    out
}
