//! Pictures of label maps: every label's surface in its own colour, seen whole and cut open.
//!
//! What it draws: a sheet of two panels over one camera, and a legend under them.
//! - **outside**: the surfaces of the shown labels ([`LabelSurfaces`]), each face in the colour of
//!   the label it bounds on the side the camera sees, Lambert-shaded with the headlight of
//!   [`super::Camera`];
//! - **cut**: the same scene clipped by the world plane through the centre of the scene's box
//!   that faces the camera most (x, y or z = const), the half towards the camera removed; the
//!   section is filled ("capped") with the colour of the label it cuts, so nested labels show as
//!   nested bands.
//!
//! Method: the interfaces are drawn once each (two touching labels share their triangles, so
//! there is nothing to sort out between coincident faces). For the nearest face at a sample,
//! the camera is on one side of it, label `S`, and looks into the other, `T`. Outside every label
//! (`S` background) the sample shows `T`'s surface. With the clipping plane, `S` not background
//! means the ray met no surface between the plane and this face, so the point of the plane on
//! that ray lies inside `S`: the sample shows `S`'s section, shaded as the plane. This is exact
//! per sample for closed surfaces (the clipping is per sample too, see
//! [`super::raster::rasterize`]).
//!
//! Colours: for up to ten labels the Tableau 10 palette (Stone 2007) in increasing label order;
//! for more, hues a golden angle apart with alternating saturation and value, so neighbours in
//! the list differ. Deterministic: the bytes of the image do not depend on the thread count.

use super::raster::{self, Camera, Projection};
use super::{FIT_MARGIN, Mode, RenderError, RenderOptions, RgbImage, font, shade, sheet};
use crate::mesh::{TriMesh, face_normals};
use crate::surface::labels::LabelSurfaces;
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// Most labels listed in the legend (the rest are counted).
pub const MAX_LEGEND: usize = 48;
/// Ambient share of the label shading (brighter than the grey flat mode, so that the colours
/// stay recognisable on faces turned away from the light).
const AMBIENT: f64 = 0.30;

/// Tableau 10 (Tableau Software; Stone, "Choosing colors for data visualization", 2006).
const TABLEAU10: [[u8; 3]; 10] = [
    [78, 121, 167],
    [242, 142, 43],
    [225, 87, 89],
    [118, 183, 178],
    [89, 161, 79],
    [237, 201, 72],
    [176, 122, 161],
    [255, 157, 167],
    [156, 117, 95],
    [186, 176, 172],
];

/// Options of [`render_label_sheet`]. `Default`: panels of 640 x 480 seen from azimuth 30,
/// elevation 20 degrees (as [`RenderOptions`]), supersampled 3 x 3.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelSheetOptions {
    /// Width of one panel in pixels.
    pub width: u32,
    /// Height of one panel in pixels.
    pub height: u32,
    /// `(azimuth, elevation)` in degrees.
    pub view: (f64, f64),
    /// Samples per pixel along each axis (1..=8).
    pub supersample: u32,
}

impl Default for LabelSheetOptions {
    fn default() -> Self {
        let r = RenderOptions::default();
        LabelSheetOptions {
            width: r.width,
            height: r.height,
            view: r.view,
            supersample: r.supersample,
        }
    }
}

/// The colour of the `rank`-th of `n` labels (labels in increasing order).
pub fn label_colour(rank: usize, n: usize) -> [u8; 3] {
    if n <= TABLEAU10.len() {
        return TABLEAU10[rank % TABLEAU10.len()];
    }
    let h = (rank as f64 * 137.507_764_050_037_85).rem_euclid(360.0);
    let (s, v) = match rank % 3 {
        0 => (0.65, 0.90),
        1 => (0.45, 0.80),
        _ => (0.80, 0.70),
    };
    hsv_rgb(h, s, v)
}

fn hsv_rgb(h: f64, s: f64, v: f64) -> [u8; 3] {
    let c = v * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|t| (255.0 * (t + m)).round().clamp(0.0, 255.0) as u8)
}

/// The clipping plane of the cut panel: world axis, the plane's coordinate, and the sign of the
/// removed side (`+1`: coordinates above the plane are removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    pub axis: usize,
    pub at: f64,
    pub side: f64,
}

impl Cut {
    /// The axis plane through the centre of `mesh`'s box that faces the view direction `dir`
    /// (from the scene towards the camera) most, removing the half towards the camera.
    fn facing(mesh: &TriMesh, dir: &Vector3<f64>) -> Cut {
        let axis = (0..3)
            .max_by(|&i, &j| dir[i].abs().total_cmp(&dir[j].abs()))
            .unwrap_or(0);
        let (lo, hi) = mesh
            .positions()
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[axis]), hi.max(p[axis]))
            });
        Cut {
            axis,
            at: 0.5 * (lo + hi),
            side: if dir[axis] >= 0.0 { 1.0 } else { -1.0 },
        }
    }

    /// A short description, e.g. `cut at y = 12.0`.
    pub fn describe(&self) -> String {
        format!("cut at {} = {:.1}", ["x", "y", "z"][self.axis], self.at)
    }
}

/// One face of the scene: the label inside (the face's normal points out of it) and outside.
#[derive(Debug, Clone, Copy)]
struct Sides {
    inside: u32,
    outside: u32,
}

/// Renders the label sheet of `labels` (the labels to show; the others are drawn as if they were
/// background) of the surface set `s`: the outside and cut panels side by side and the legend
/// under them. Errors: options out of range (see [`super::validate`]), or nothing to draw.
pub fn render_label_sheet(
    s: &LabelSurfaces,
    labels: &[u32],
    opts: &LabelSheetOptions,
) -> Result<RgbImage, RenderError> {
    let ro = RenderOptions {
        width: opts.width,
        height: opts.height,
        view: opts.view,
        supersample: opts.supersample,
        colour_bar: false,
        ..RenderOptions::default()
    };
    super::validate(&ro, 2)?;
    let shown: BTreeMap<u32, usize> = labels.iter().enumerate().map(|(r, &l)| (l, r)).collect();
    let keep = |l: u32| if shown.contains_key(&l) { l } else { 0 };
    let mut faces = Vec::new();
    let mut sides = Vec::new();
    for i in &s.interfaces {
        let (a, b) = (keep(i.a), keep(i.b));
        if a == b {
            continue;
        }
        faces.extend_from_slice(&i.faces);
        sides.extend(std::iter::repeat_n(
            Sides {
                inside: a,
                outside: b,
            },
            i.faces.len(),
        ));
    }
    if faces.is_empty() {
        return Err(RenderError::NoMeshes);
    }
    let mesh = TriMesh::from_parts_unchecked(s.positions.clone(), faces);
    let (w, h, ss) = (opts.width, opts.height, opts.supersample);
    let layout = sheet::Layout::new(w, h, true, None);
    let cam = Camera::fit(
        &[&mesh],
        opts.view,
        Projection::Orthographic,
        ro.fov_deg,
        layout.viewport(),
        FIT_MARGIN,
    )
    .ok_or(RenderError::NoMeshes)?;
    let colour = |l: u32| label_colour(shown[&l], shown.len());
    let proj = raster::project(&mesh, &cam, ss);
    let cut = Cut::facing(&mesh, &cam.view_dir());
    let clip: Vec<f64> = mesh
        .positions()
        .iter()
        .map(|p| cut.side * (p[cut.axis] - cut.at))
        .collect();
    let mut cap_normal = Vector3::zeros();
    cap_normal[cut.axis] = cut.side;
    let normals = face_normals(&mesh);
    let light = cam.light_dir();
    let lit = |c: [u8; 3], n: &Vector3<f64>| {
        let i = AMBIENT + (1.0 - AMBIENT) * n.dot(&light).max(0.0);
        c.map(|x| (x as f64 * i).round().clamp(0.0, 255.0) as u8)
    };

    let legend_h = legend_height(labels, 2 * w, layout.text_scale);
    let mut img = RgbImage::new_white(2 * w, h + legend_h);
    let mut panel = vec![255u8; w as usize * h as usize * 3];
    for (col, clipped) in [false, true].into_iter().enumerate() {
        let vis = raster::rasterize(
            &mesh,
            &proj,
            (w * ss) as usize,
            (h * ss) as usize,
            false,
            clipped.then_some(clip.as_slice()),
        );
        let colours: Vec<[u8; 3]> = mesh
            .faces()
            .iter()
            .zip(&sides)
            .zip(&normals)
            .map(|((t, sd), n)| {
                // Front-facing: the normal points to the camera, which is on the outside.
                let front = raster::screen_area(&proj, t) < 0;
                let (near, far, n) = if front {
                    (sd.outside, sd.inside, *n)
                } else {
                    (sd.inside, sd.outside, -n)
                };
                if near != 0 {
                    lit(colour(near), &cap_normal)
                } else {
                    lit(colour(far), &n)
                }
            })
            .collect();
        panel.fill(255);
        shade::shade_panel(
            Mode::Flat,
            &mesh,
            &shade::Colours::PerFace(colours),
            &vis,
            &proj,
            false,
            ss as usize,
            w as usize,
            &mut panel,
        );
        let text = if clipped {
            cut.describe()
        } else {
            format!("{} label(s), outside", labels.len())
        };
        sheet::draw_label(&mut panel, &layout, &text);
        sheet::blit(&mut img.data, 2, 1, &panel, w, h, col as u32, 0);
    }
    draw_legend(&mut img, labels, h, layout.text_scale);
    Ok(img)
}

/// Legend geometry for `n` entries in a strip `width` pixels wide: (entries drawn, columns,
/// column width, row height, padding).
fn legend_grid(labels: &[u32], width: u32, scale: u32) -> (usize, u32, u32, u32, u32) {
    let pad = 3 * scale;
    let row_h = font::GLYPH_HEIGHT * scale + 2 * pad;
    let drawn = labels.len().min(MAX_LEGEND);
    let widest = labels
        .iter()
        .take(drawn)
        .map(|l| font::text_width(&l.to_string(), scale))
        .max()
        .unwrap_or(0)
        .max(font::text_width("+999 more", scale));
    let col_w = row_h + pad + widest + 3 * pad;
    let cols = (width.saturating_sub(2 * pad) / col_w).max(1);
    (drawn, cols, col_w, row_h, pad)
}

fn legend_height(labels: &[u32], width: u32, scale: u32) -> u32 {
    let (drawn, cols, _, row_h, pad) = legend_grid(labels, width, scale);
    let extra = usize::from(labels.len() > drawn);
    let rows = (drawn + extra).div_ceil(cols as usize) as u32;
    rows * row_h + 2 * pad
}

/// Draws the legend (a swatch and the label number per label) under the panels, from row `y0`.
fn draw_legend(img: &mut RgbImage, labels: &[u32], y0: u32, scale: u32) {
    let (iw, ih) = (img.width, img.height);
    let (drawn, cols, col_w, row_h, pad) = legend_grid(labels, iw, scale);
    let sw = row_h - 2 * pad;
    let at = |k: usize| {
        let (r, c) = ((k / cols as usize) as u32, (k % cols as usize) as u32);
        (pad + c * col_w, y0 + pad + r * row_h + pad)
    };
    for (k, &l) in labels.iter().take(drawn).enumerate() {
        let (x, y) = at(k);
        let c = label_colour(k, labels.len());
        for yy in y..(y + sw).min(ih) {
            for xx in x..(x + sw).min(iw) {
                let i = ((yy * iw + xx) * 3) as usize;
                let edge = yy == y || xx == x || yy + 1 == y + sw || xx + 1 == x + sw;
                img.data[i..i + 3].copy_from_slice(if edge { &sheet::INK } else { &c });
            }
        }
        let text = l.to_string();
        font::draw_text(
            &mut img.data,
            iw,
            ih,
            (x + sw + pad) as i64,
            y as i64,
            &text,
            scale,
            sheet::INK,
        );
    }
    if labels.len() > drawn {
        let (x, y) = at(drawn);
        let text = format!("+{} more", labels.len() - drawn);
        font::draw_text(
            &mut img.data,
            iw,
            ih,
            x as i64,
            y as i64,
            &text,
            scale,
            sheet::INK,
        );
    }
}
