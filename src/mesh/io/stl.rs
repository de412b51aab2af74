//! STL, ASCII or binary (detected by content: a binary file is exactly `84 + 50 n` bytes).
//! STL stores each triangle's corners separately; exactly coincident corners are welded into
//! shared vertices in first-seen order, so a closed STL gives a closed indexed mesh.

use super::obj::lines;
use super::{MeshIoError, Parsed, push_polygon};
use crate::mesh::{TriMesh, triangle_normal};
use nalgebra::Point3;
use std::collections::HashMap;
use std::path::Path;

/// Welds exactly equal corner positions (`-0.0` equals `0.0`), numbering vertices in
/// first-seen order (deterministic: the map is only looked up, never iterated).
struct Welder {
    map: HashMap<[u64; 3], u32>,
    positions: Vec<Point3<f64>>,
}

impl Welder {
    fn new(corners: usize) -> Self {
        Welder {
            map: HashMap::with_capacity(corners / 4),
            positions: Vec::with_capacity(corners / 4),
        }
    }
    #[inline]
    fn add(&mut self, p: [f64; 3]) -> u32 {
        // `+ 0.0` turns -0.0 into 0.0, so the two weld together.
        let key = p.map(|c| (c + 0.0).to_bits());
        let n = self.positions.len() as u32;
        *self.map.entry(key).or_insert_with(|| {
            self.positions.push(Point3::new(p[0], p[1], p[2]));
            n
        })
    }
}

fn is_binary(bytes: &[u8]) -> Option<usize> {
    if bytes.len() < 84 {
        return None;
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
    (84 + 50 * n == bytes.len()).then_some(n)
}

fn starts_with_solid(bytes: &[u8]) -> bool {
    let start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    bytes[start..]
        .get(..5)
        .is_some_and(|s| s.eq_ignore_ascii_case(b"solid"))
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Parsed, MeshIoError> {
    if let Some(n) = is_binary(bytes) {
        return parse_binary(bytes, n, path);
    }
    if starts_with_solid(bytes) {
        return parse_ascii(bytes, path);
    }
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        return Err(MeshIoError::parse(
            path,
            None,
            format!(
                "binary STL header declares {n} triangles, which needs {} bytes, but the file \
                 has {} (truncated or corrupt)",
                84 + 50 * n,
                bytes.len()
            ),
        ));
    }
    Err(MeshIoError::parse(
        path,
        None,
        format!(
            "not an STL file: {} bytes, too short for binary STL and no 'solid' keyword",
            bytes.len()
        ),
    ))
}

fn parse_binary(bytes: &[u8], n: usize, path: &Path) -> Result<Parsed, MeshIoError> {
    let mut w = Welder::new(3 * n);
    let mut faces = Vec::with_capacity(n);
    for (t, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let mut tri = [0u32; 3];
        for (k, slot) in tri.iter_mut().enumerate() {
            let o = 12 + 12 * k;
            let c = [0, 4, 8].map(|d| {
                let b = &rec[o + d..o + d + 4];
                f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64
            });
            if !c.iter().all(|v| v.is_finite()) {
                return Err(MeshIoError::parse(
                    path,
                    None,
                    format!("triangle {t} has a non-finite coordinate {c:?}"),
                ));
            }
            *slot = w.add(c);
        }
        faces.push(tri);
    }
    Ok((w.positions, faces, 0))
}

fn parse_ascii(bytes: &[u8], path: &Path) -> Result<Parsed, MeshIoError> {
    let mut w = Welder::new(bytes.len() / 40);
    let mut faces = Vec::new();
    let mut corners: Vec<u32> = Vec::with_capacity(4);
    let mut in_facet: Option<usize> = None;
    let mut polygons = 0;
    let mut saw_end = false;
    for (ln, raw) in lines(bytes) {
        let err = |m: String| MeshIoError::parse(path, Some(ln), m);
        let line = std::str::from_utf8(raw).map_err(|_| err("not valid UTF-8".into()))?;
        let mut t = line.split_ascii_whitespace();
        let Some(kw) = t.next() else { continue };
        match kw {
            "facet" => {
                if in_facet.is_some() {
                    return Err(err("'facet' before the previous 'endfacet'".into()));
                }
                in_facet = Some(ln);
                corners.clear();
            }
            "vertex" => {
                if in_facet.is_none() {
                    return Err(err("'vertex' outside a facet".into()));
                }
                let mut c = [0.0; 3];
                for (j, slot) in c.iter_mut().enumerate() {
                    let tok = t
                        .next()
                        .ok_or_else(|| err(format!("vertex has {j} coordinates, needs 3")))?;
                    *slot = super::parse_coord(tok)
                        .ok_or_else(|| err(format!("invalid or non-finite coordinate '{tok}'")))?;
                }
                corners.push(w.add(c));
            }
            "endfacet" => {
                if in_facet.take().is_none() {
                    return Err(err("'endfacet' without 'facet'".into()));
                }
                if corners.len() < 3 {
                    return Err(err(format!(
                        "facet has {} vertices; a face needs at least 3",
                        corners.len()
                    )));
                }
                polygons += push_polygon(&corners, &mut faces) as usize;
            }
            "endsolid" => saw_end = true,
            "solid" | "outer" | "endloop" => {}
            other => {
                return Err(err(format!("unexpected keyword '{other}' in ASCII STL")));
            }
        }
    }
    if let Some(ln) = in_facet {
        return Err(MeshIoError::parse(
            path,
            Some(ln),
            "truncated ASCII STL: this facet has no 'endfacet'",
        ));
    }
    if !saw_end {
        return Err(MeshIoError::parse(
            path,
            None,
            "truncated ASCII STL: no 'endsolid' line",
        ));
    }
    Ok((w.positions, faces, polygons))
}

/// Encodes binary STL: 80-byte header, count, then per triangle its unit normal and corners
/// as `f32` (STL cannot store `f64`: positions are rounded to single precision).
pub(super) fn encode(mesh: &TriMesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(84 + 50 * mesh.n_faces());
    let mut header = [b' '; 80];
    let tag = b"binary STL written by medsurf";
    header[..tag.len()].copy_from_slice(tag);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(mesh.n_faces() as u32).to_le_bytes());
    for f in 0..mesh.n_faces() {
        let [a, b, c] = mesh.triangle(f);
        let n = triangle_normal(&a, &b, &c);
        for v in [n.x, n.y, n.z, a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}
