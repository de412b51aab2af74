//! Object File Format: `OFF` (and `COFF`, `NOFF`, `CNOFF`, `STOFF`...) ASCII files, one
//! vertex or face per line, `#` comments; anything after a face's indices (a colour) and
//! after a vertex's three coordinates (normal, colour, texture) is ignored.

use super::obj::lines;
use super::{MeshIoError, Parsed, parse_coord, push_polygon};
use crate::mesh::TriMesh;
use nalgebra::Point3;
use std::io::{self, Write};
use std::path::Path;

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Parsed, MeshIoError> {
    let mut it = lines(bytes).filter_map(|(ln, raw)| {
        let s = match std::str::from_utf8(raw) {
            Ok(s) => s,
            Err(_) => return Some((ln, Err(()))),
        };
        let s = s.split('#').next().unwrap_or("").trim();
        (!s.is_empty()).then_some((ln, Ok(s)))
    });
    let mut next = |what: &str| -> Result<(usize, &str), MeshIoError> {
        match it.next() {
            Some((ln, Ok(s))) => Ok((ln, s)),
            Some((ln, Err(()))) => Err(MeshIoError::parse(path, Some(ln), "not valid UTF-8")),
            None => Err(MeshIoError::parse(
                path,
                None,
                format!("unexpected end of file: expected {what}"),
            )),
        }
    };
    let (ln, first) = next("the OFF header")?;
    let mut toks: Vec<&str> = first.split_ascii_whitespace().collect();
    let mut counts_line = ln;
    if let Some(kw) = toks.first().copied()
        && kw.to_ascii_uppercase().ends_with("OFF")
    {
        let prefix = &kw[..kw.len() - 3];
        if !prefix.chars().all(|c| matches!(c, 'S' | 'T' | 'C' | 'N')) {
            return Err(MeshIoError::parse(
                path,
                Some(ln),
                format!("unsupported OFF variant '{kw}' (only 3-D ASCII OFF is supported)"),
            ));
        }
        if toks
            .get(1)
            .is_some_and(|t| t.eq_ignore_ascii_case("BINARY"))
        {
            return Err(MeshIoError::parse(
                path,
                Some(ln),
                "binary OFF is not supported",
            ));
        }
        toks.remove(0);
        if toks.is_empty() {
            let (l2, s) = next("the vertex and face counts")?;
            counts_line = l2;
            toks = s.split_ascii_whitespace().collect();
        }
    }
    let cerr = |m: String| MeshIoError::parse(path, Some(counts_line), m);
    if toks.len() < 2 {
        return Err(cerr(format!(
            "expected 'vertices faces [edges]' counts, found '{}'",
            toks.join(" ")
        )));
    }
    let nv: usize = toks[0]
        .parse()
        .map_err(|_| cerr(format!("invalid vertex count '{}'", toks[0])))?;
    let nf: usize = toks[1]
        .parse()
        .map_err(|_| cerr(format!("invalid face count '{}'", toks[1])))?;
    if nv > u32::MAX as usize {
        return Err(cerr(format!(
            "{nv} vertices is more than a 32-bit index can address"
        )));
    }
    // Each record takes at least two bytes: cap the reservations by the file size.
    let mut positions = Vec::with_capacity(nv.min(bytes.len() / 2));
    for k in 0..nv {
        let (ln, s) = next(&format!("vertex {} of {nv}", k + 1))?;
        let err = |m: String| MeshIoError::parse(path, Some(ln), m);
        let mut t = s.split_ascii_whitespace();
        let mut c = [0.0; 3];
        for (j, slot) in c.iter_mut().enumerate() {
            let tok = t
                .next()
                .ok_or_else(|| err(format!("vertex line has {j} coordinates, needs 3")))?;
            *slot = parse_coord(tok)
                .ok_or_else(|| err(format!("invalid or non-finite coordinate '{tok}'")))?;
        }
        positions.push(Point3::new(c[0], c[1], c[2]));
    }
    let mut faces = Vec::with_capacity(nf.min(bytes.len() / 2));
    let mut polygons = 0;
    let mut idx: Vec<u32> = Vec::with_capacity(8);
    for k in 0..nf {
        let (ln, s) = next(&format!("face {} of {nf}", k + 1))?;
        let err = |m: String| MeshIoError::parse(path, Some(ln), m);
        let mut t = s.split_ascii_whitespace();
        let n_tok = t.next().unwrap_or("");
        let n: usize = n_tok
            .parse()
            .map_err(|_| err(format!("invalid face vertex count '{n_tok}'")))?;
        if n < 3 {
            return Err(err(format!(
                "face has {n} vertices; a face needs at least 3"
            )));
        }
        idx.clear();
        for j in 0..n {
            let tok = t
                .next()
                .ok_or_else(|| err(format!("face declares {n} vertices but lists {j}")))?;
            let v: u64 = tok
                .parse()
                .map_err(|_| err(format!("invalid face index '{tok}'")))?;
            if v >= nv as u64 {
                return Err(err(format!(
                    "face index {v} is out of range: the file has {nv} vertices"
                )));
            }
            idx.push(v as u32);
        }
        polygons += push_polygon(&idx, &mut faces) as usize;
    }
    Ok((positions, faces, polygons))
}

/// Writes `OFF`, counts, vertices (shortest round-trip decimal) and `3 a b c` faces.
pub(super) fn write<W: Write>(w: &mut W, mesh: &TriMesh) -> io::Result<()> {
    writeln!(w, "OFF")?;
    writeln!(w, "{} {} 0", mesh.n_vertices(), mesh.n_faces())?;
    for p in mesh.positions() {
        writeln!(w, "{} {} {}", p.x, p.y, p.z)?;
    }
    for f in mesh.faces() {
        writeln!(w, "3 {} {} {}", f[0], f[1], f[2])?;
    }
    Ok(())
}
