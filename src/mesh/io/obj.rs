//! Wavefront OBJ: `v` and `f` lines only (normals, texture coordinates, groups, materials
//! are ignored when reading).

use super::{MeshIoError, Parsed, WriteOptions, parse_coord, push_polygon};
use crate::mesh::TriMesh;
use nalgebra::Point3;
use std::io::{self, Write};
use std::path::Path;

/// Lines of a text file with 1-based numbers; `\r\n` and `\r` endings accepted.
pub(super) fn lines(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    bytes
        .split(|&b| b == b'\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix(b"\r").unwrap_or(l)))
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Parsed, MeshIoError> {
    let mut positions: Vec<Point3<f64>> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut polygons = 0usize;
    let mut idx: Vec<u32> = Vec::with_capacity(8);
    // Positive indices may refer forward; check them at the end (largest one and its line).
    let mut max_index: (u64, usize) = (0, 0);
    for (ln, raw) in lines(bytes) {
        let first = raw.iter().position(|b| !b.is_ascii_whitespace());
        let Some(first) = first else { continue };
        let raw = &raw[first..];
        let is_v = raw.starts_with(b"v ") || raw.starts_with(b"v\t");
        let is_f = raw.starts_with(b"f ") || raw.starts_with(b"f\t");
        if !is_v && !is_f {
            continue;
        }
        let err = |m: String| MeshIoError::parse(path, Some(ln), m);
        let line = std::str::from_utf8(raw).map_err(|_| err("not valid UTF-8".into()))?;
        let line = line.split('#').next().unwrap_or("");
        let mut toks = line.split_ascii_whitespace();
        toks.next();
        if is_v {
            let mut c = [0.0; 3];
            for (k, slot) in c.iter_mut().enumerate() {
                let t = toks
                    .next()
                    .ok_or_else(|| err(format!("vertex line has {k} coordinates, needs 3")))?;
                *slot = parse_coord(t)
                    .ok_or_else(|| err(format!("invalid or non-finite coordinate '{t}'")))?;
            }
            positions.push(Point3::new(c[0], c[1], c[2]));
        } else {
            idx.clear();
            for t in toks {
                let head = t.split('/').next().unwrap_or("");
                let v: i64 = head
                    .parse()
                    .map_err(|_| err(format!("invalid face index '{t}'")))?;
                let n = positions.len() as i64;
                let resolved = if v > 0 {
                    if v as u64 > max_index.0 {
                        max_index = (v as u64, ln);
                    }
                    v - 1
                } else if v < 0 {
                    if -v > n {
                        return Err(err(format!(
                            "relative index {v} points before the first vertex ({n} so far)"
                        )));
                    }
                    n + v
                } else {
                    return Err(err("face index 0 (OBJ indices start at 1)".into()));
                };
                if resolved > u32::MAX as i64 {
                    return Err(err(format!("face index {v} is too large")));
                }
                idx.push(resolved as u32);
            }
            if idx.len() < 3 {
                return Err(err(format!(
                    "face has {} vertices; a face needs at least 3",
                    idx.len()
                )));
            }
            polygons += push_polygon(&idx, &mut faces) as usize;
        }
    }
    if max_index.0 > positions.len() as u64 {
        return Err(MeshIoError::parse(
            path,
            Some(max_index.1),
            format!(
                "face index {} is out of range: the file has {} vertices",
                max_index.0,
                positions.len()
            ),
        ));
    }
    Ok((positions, faces, polygons))
}

/// Writes `v` lines (shortest round-trip decimal), optional `vn`, and 1-based `f` lines
/// (`f a//a` when normals are written).
pub(super) fn write<W: Write>(w: &mut W, mesh: &TriMesh, o: &WriteOptions) -> io::Result<()> {
    writeln!(w, "# medsurf {}", env!("CARGO_PKG_VERSION"))?;
    for c in &o.comments {
        writeln!(w, "# {c}")?;
    }
    for p in mesh.positions() {
        writeln!(w, "v {} {} {}", p.x, p.y, p.z)?;
    }
    if let Some(n) = &o.normals {
        for v in n {
            writeln!(w, "vn {} {} {}", v.x, v.y, v.z)?;
        }
        for f in mesh.faces() {
            let [a, b, c] = f.map(|i| i + 1);
            writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
        }
    } else {
        for f in mesh.faces() {
            writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
        }
    }
    Ok(())
}
