//! The shading pass: colours of the samples of a visibility buffer, box-filtered down to
//! output pixels.
//!
//! What it computes, per mode (see [`super::Mode`]):
//! - `flat`: per-face Lambert shading `c = 255 (a + (1 - a) max(0, n . l))` of a grey surface
//!   with ambient `a` and the camera's headlight `l`; back faces (seen from behind: a hole or
//!   a flipped face) are shaded the same with `-n` but in a brown tint so that they stand out.
//! - `curvature`: signed mean curvature per vertex (thesis eq. 6-19/6-20), interpolated
//!   barycentrically at each sample and mapped with the diverging colour map; unshaded, with
//!   a dark outline on the silhouette so that white (flat) regions stay visible on the white
//!   background.
//! - `normals`: face normal `n` as RGB `(n + 1) / 2`, unshaded.
//!
//! Each output pixel is the mean of its `ss x ss` samples (a box filter); uncovered samples
//! are white. Rows are shaded in parallel; every pixel depends only on its own samples.

use super::Mode;
use super::colormap;
use super::raster::{self, Camera, NO_FACE, Projected, VisBuffer};
use crate::mesh::{TriMesh, face_normals};
use rayon::prelude::*;

/// Ambient share of the flat shading.
const AMBIENT: f64 = 0.12;
/// Albedo of the flat-shaded surface (grey).
const ALBEDO: [f64; 3] = [0.86, 0.86, 0.86];
/// Albedo of back faces (brown).
const BACK_ALBEDO: [f64; 3] = [0.80, 0.52, 0.36];
/// Silhouette outline colour of the curvature mode.
const OUTLINE: [u8; 3] = [70, 70, 70];
const WHITE: [u8; 3] = [255, 255, 255];

/// Per-mesh colour inputs of the shading pass.
pub(crate) enum Colours<'a> {
    /// One colour per face.
    PerFace(Vec<[u8; 3]>),
    /// Per-vertex scalar values and the colour-map range.
    Curvature(&'a [f64], (f64, f64)),
}

/// The face colours of the flat mode under camera `cam`.
pub(crate) fn flat_colours(mesh: &TriMesh, p: &Projected, cam: &Camera) -> Vec<[u8; 3]> {
    let l = cam.light_dir();
    let normals = face_normals(mesh);
    mesh.faces()
        .par_iter()
        .zip(normals.par_iter())
        .map(|(t, n)| {
            let front = raster::screen_area(p, t) < 0;
            let (n, albedo) = if front {
                (*n, ALBEDO)
            } else {
                (-n, BACK_ALBEDO)
            };
            let lambert = n.dot(&l).max(0.0);
            let i = AMBIENT + (1.0 - AMBIENT) * lambert;
            albedo.map(|a| (255.0 * a * i).round().clamp(0.0, 255.0) as u8)
        })
        .collect()
}

/// The face colours of the normal-map mode.
pub(crate) fn normal_colours(mesh: &TriMesh) -> Vec<[u8; 3]> {
    face_normals(mesh)
        .par_iter()
        .map(|n| colormap::normal_rgb([n.x, n.y, n.z]))
        .collect()
}

/// Shades the `width x height` panel `out` (RGB8, row-major) from the visibility buffer `vis`
/// (of `width*ss x height*ss` samples).
#[allow(clippy::too_many_arguments)]
pub(crate) fn shade_panel(
    mode: Mode,
    mesh: &TriMesh,
    colours: &Colours,
    vis: &VisBuffer,
    p: &Projected,
    perspective: bool,
    ss: usize,
    width: usize,
    out: &mut [u8],
) {
    let faces = mesh.faces();
    let outline = mode == Mode::Curvature;
    let (sw, sh) = (vis.w, vis.h);
    let is_bg = |c: isize, r: isize| -> bool {
        c < 0
            || r < 0
            || c >= sw as isize
            || r >= sh as isize
            || vis.ids[r as usize * sw + c as usize] == NO_FACE
    };
    let sample = |c: usize, r: usize| -> [u8; 3] {
        let f = vis.ids[r * sw + c];
        if f == NO_FACE {
            return WHITE;
        }
        if outline {
            let d = ss as isize;
            let (ci, ri) = (c as isize, r as isize);
            if is_bg(ci - d, ri) || is_bg(ci + d, ri) || is_bg(ci, ri - d) || is_bg(ci, ri + d) {
                return OUTLINE;
            }
        }
        match colours {
            Colours::PerFace(rgb) => rgb[f as usize],
            Colours::Curvature(values, range) => {
                let t = &faces[f as usize];
                let l = raster::barycentric(p, t, c, r, perspective);
                let v = l[0] * values[t[0] as usize]
                    + l[1] * values[t[1] as usize]
                    + l[2] * values[t[2] as usize];
                colormap::map_value(v, *range)
            }
        }
    };
    let n = (ss * ss) as u32;
    out.par_chunks_mut(width * 3)
        .enumerate()
        .for_each(|(y, row)| {
            for x in 0..width {
                let mut acc = [0u32; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let c = sample(x * ss + sx, y * ss + sy);
                        acc[0] += c[0] as u32;
                        acc[1] += c[1] as u32;
                        acc[2] += c[2] as u32;
                    }
                }
                for k in 0..3 {
                    row[x * 3 + k] = ((acc[k] + n / 2) / n) as u8;
                }
            }
        });
}
