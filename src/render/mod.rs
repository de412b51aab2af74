//! Headless pictures of surfaces: flat shading, mean-curvature map and normal map, single
//! images and comparison sheets, written as PNG.
//!
//! What it computes: a software rasterisation (no GPU, no display server) of one or more
//! [`TriMesh`]es with a camera fitted to the bounding box of all of them, in one or more
//! [`Mode`]s. One mesh in one mode gives one `width x height` image; several meshes and/or
//! modes give a sheet with one column per mesh and one row per mode, every panel
//! `width x height`, labelled, all sharing one camera (and, in the curvature rows, one colour
//! range) so that they can be compared. The three modes are the visualisations of Hurtado
//! (2018), section 6.1 and figure 6.1: flat shading (noise shows as facet flicker), mean
//! curvature as colour from blue through white to red (thesis eq. 6-19/6-20), and the face
//! normal as RGB.
//!
//! Entry points: [`render`] (meshes and options, labels in the options), [`render_panels`]
//! (a list of `(label, mesh)`, as the pipeline's `render` stage uses it), [`RgbImage::write_png`],
//! and [`vertex_colours`] for coloured PLY output.
//!
//! Determinism: every parallel step writes disjoint pixels in a fixed order, so the bytes of
//! the PNG are the same for any number of threads.
//!
//! References: J. Hurtado, "Adaptive patches for mesh denoising", MSc thesis, PUC-Rio 2018,
//! section 6.1; J. Pineda, "A parallel algorithm for polygon rasterization", SIGGRAPH 1988;
//! ColorBrewer RdBu (Harrower & Brewer 2003).

pub mod colormap;
pub mod font;
pub mod labels;
pub mod raster;
mod shade;
mod sheet;

pub use raster::{Camera, Projection};

use crate::mesh::{TriMesh, signed_mean_curvature, vertex_normals};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Largest width or height of a panel, in pixels.
pub const MAX_SIDE: u32 = 16384;
/// Largest supersampling factor.
pub const MAX_SUPERSAMPLE: u32 = 8;
/// Memory budget of one render (sample buffers plus the output image), in bytes.
pub const MAX_BYTES: u64 = 1 << 30;
/// Quantile of |H| that sets the automatic curvature range `(-m, m)`.
pub const CURVATURE_QUANTILE: f64 = 0.95;
/// Margin around the fitted scene, as a fraction of the viewport on each side.
pub const FIT_MARGIN: f64 = 0.04;

/// What a panel shows.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Grey Lambert shading per face with a headlight and a little ambient light.
    Flat,
    /// Signed mean curvature per vertex, blue (concave) - white (0) - red (convex).
    Curvature,
    /// Face normal `n` as RGB `(n + 1) / 2`.
    Normals,
}

impl Mode {
    /// The mode's name as used on the command line and in YAML.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Flat => "flat",
            Mode::Curvature => "curvature",
            Mode::Normals => "normals",
        }
    }

    /// Parses a comma-separated list such as `flat,curvature,normals`.
    pub fn parse_list(s: &str) -> Result<Vec<Mode>, RenderError> {
        s.split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(str::parse)
            .collect()
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Mode {
    type Err = RenderError;
    fn from_str(s: &str) -> Result<Mode, RenderError> {
        match s.to_ascii_lowercase().as_str() {
            "flat" => Ok(Mode::Flat),
            "curvature" | "curv" => Ok(Mode::Curvature),
            "normals" | "normal" => Ok(Mode::Normals),
            _ => Err(RenderError::UnknownMode(s.to_string())),
        }
    }
}

/// Options of a render. `Default` gives one 640 x 480 flat image seen from azimuth 30,
/// elevation 20 degrees, supersampled 3 x 3.
///
/// In YAML (for example a pipeline's `render` stage) every field is optional:
/// `{ modes: [flat, curvature, normals], width: 480, height: 360, view: [30, 20] }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RenderOptions {
    /// Modes, one sheet row each.
    pub modes: Vec<Mode>,
    /// Width of one panel in pixels (1..=16384).
    pub width: u32,
    /// Height of one panel in pixels (1..=16384).
    pub height: u32,
    /// `(azimuth, elevation)` of the camera in degrees (see [`Camera`]); elevation in -90..=90.
    pub view: (f64, f64),
    /// One label per mesh (or none). Sheets without labels are labelled `mesh 1`, `mesh 2`, ...
    pub labels: Vec<String>,
    /// Curvature colour range `(lo, hi)`: `lo` blue, midpoint white, `hi` red. `None`: the
    /// symmetric range `(-m, m)`, `m` the 95th percentile of |H| over all meshes.
    pub range: Option<(f64, f64)>,
    /// Samples per pixel along each axis (1..=8) for anti-aliasing.
    pub supersample: u32,
    /// Orthographic (default) or perspective camera.
    pub projection: Projection,
    /// Field of view of the perspective camera, degrees.
    pub fov_deg: f64,
    /// Skip faces seen from behind. Off by default: back faces are drawn (brown in flat mode)
    /// so that holes and flipped faces show.
    pub cull_back_faces: bool,
    /// Draw the colour bar in curvature panels.
    pub colour_bar: bool,
    /// One camera for all panels (default), so that sizes and positions compare; when off,
    /// each mesh's column gets a camera fitted to that mesh alone.
    pub shared_camera: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            modes: vec![Mode::Flat],
            width: 640,
            height: 480,
            view: (30.0, 20.0),
            labels: Vec::new(),
            range: None,
            supersample: 3,
            projection: Projection::Orthographic,
            fov_deg: 30.0,
            cull_back_faces: false,
            colour_bar: true,
            shared_camera: true,
        }
    }
}

/// Errors of rendering and writing pictures. Each names the offending value and what to do.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "image size {width} x {height} is impossible: width and height must be 1..={MAX_SIDE} pixels"
    )]
    BadSize { width: u32, height: u32 },
    #[error(
        "rendering {panels} panel(s) of {width} x {height} pixels with supersampling {supersample} needs about {mib} MiB, over the {limit} MiB limit: lower the width, height or supersampling",
        limit = MAX_BYTES >> 20
    )]
    TooLarge {
        width: u32,
        height: u32,
        supersample: u32,
        panels: u64,
        mib: u64,
    },
    #[error("supersampling {0} is out of range: use 1..={MAX_SUPERSAMPLE}")]
    BadSupersample(u32),
    #[error("nothing to render: give at least one mesh")]
    NoMeshes,
    #[error("no render mode given: choose flat, curvature and/or normals")]
    NoModes,
    #[error(
        "unknown render mode '{0}': use flat, curvature or normals (or a list such as flat,curvature)"
    )]
    UnknownMode(String),
    #[error("mesh '{label}' has no faces: there is nothing to render")]
    EmptyMesh { label: String },
    #[error("{labels} label(s) for {meshes} mesh(es): give one label per mesh, or none")]
    LabelCount { labels: usize, meshes: usize },
    #[error(
        "view (azimuth {azimuth}, elevation {elevation}) is invalid: azimuth must be finite and elevation within -90..=90 degrees"
    )]
    BadView { azimuth: f64, elevation: f64 },
    #[error("curvature range ({lo}, {hi}) is invalid: give finite values with lo < hi")]
    BadRange { lo: f64, hi: f64 },
    #[error("field of view {0} degrees is invalid: use a value in 1..=170")]
    BadFov(f64),
    #[error("cannot write '{path}': {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot encode the PNG image: {0}")]
    Png(#[from] png::EncodingError),
}

/// An 8-bit RGB image, row-major, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl RgbImage {
    /// A white image.
    pub fn new_white(width: u32, height: u32) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![255; width as usize * height as usize * 3],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The RGB bytes, `3 * width * height`, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The pixel at column `x`, row `y` (panics when outside the image).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Encodes the image as an 8-bit RGB PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, RenderError> {
        let mut out = Vec::new();
        self.encode_to(&mut out)?;
        Ok(out)
    }

    fn encode_to<W: std::io::Write>(&self, w: W) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Balanced);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.data)?;
        writer.finish()
    }

    /// Writes the image as PNG to `path`, atomically (see [`crate::io_util::write_atomic`]).
    pub fn write_png(&self, path: &Path) -> Result<(), RenderError> {
        let mut png_err = None;
        let res = crate::io_util::write_atomic(path, |w| {
            self.encode_to(w).map_err(|e| match e {
                png::EncodingError::IoError(e) => e,
                other => {
                    png_err = Some(other);
                    std::io::Error::other("PNG encoding failed")
                }
            })
        });
        if let Some(e) = png_err {
            return Err(RenderError::Png(e));
        }
        res.map_err(|source| RenderError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// Checks the options that do not depend on the meshes, for `n_meshes` columns.
pub fn validate(opts: &RenderOptions, n_meshes: usize) -> Result<(), RenderError> {
    let (w, h) = (opts.width, opts.height);
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(RenderError::BadSize {
            width: w,
            height: h,
        });
    }
    let ss = opts.supersample;
    if ss == 0 || ss > MAX_SUPERSAMPLE {
        return Err(RenderError::BadSupersample(ss));
    }
    if opts.modes.is_empty() {
        return Err(RenderError::NoModes);
    }
    let (az, el) = opts.view;
    if !az.is_finite() || !el.is_finite() || !(-90.0..=90.0).contains(&el) {
        return Err(RenderError::BadView {
            azimuth: az,
            elevation: el,
        });
    }
    if let Some((lo, hi)) = opts.range
        && !(lo.is_finite() && hi.is_finite() && lo < hi)
    {
        return Err(RenderError::BadRange { lo, hi });
    }
    if !(opts.fov_deg.is_finite() && (1.0..=170.0).contains(&opts.fov_deg)) {
        return Err(RenderError::BadFov(opts.fov_deg));
    }
    // Memory: the face id per sample for one mesh at a time (depth lives in small per-band
    // buffers), plus one panel, the sheet and the PNG encoder's filtered copy of it.
    let panels = (n_meshes.max(1) * opts.modes.len()) as u64;
    let samples = w as u64 * h as u64 * (ss as u64).pow(2);
    let bytes = samples * 4 + w as u64 * h as u64 * 3 * (2 * panels + 1);
    if bytes > MAX_BYTES {
        return Err(RenderError::TooLarge {
            width: w,
            height: h,
            supersample: ss,
            panels,
            mib: bytes.div_ceil(1 << 20),
        });
    }
    Ok(())
}

/// Renders `meshes` with `opts` (labels from `opts.labels`): one `width x height` image for
/// one mesh and one mode, else a sheet of `meshes.len()` columns and `opts.modes.len()` rows.
pub fn render(meshes: &[&TriMesh], opts: &RenderOptions) -> Result<RgbImage, RenderError> {
    if !opts.labels.is_empty() && opts.labels.len() != meshes.len() {
        return Err(RenderError::LabelCount {
            labels: opts.labels.len(),
            meshes: meshes.len(),
        });
    }
    let sheet = meshes.len() > 1 || opts.modes.len() > 1;
    let labels: Vec<String> = if opts.labels.is_empty() {
        (1..=meshes.len())
            .map(|i| {
                if sheet {
                    format!("mesh {i}")
                } else {
                    String::new()
                }
            })
            .collect()
    } else {
        opts.labels.clone()
    };
    let panels: Vec<(&str, &TriMesh)> = labels
        .iter()
        .map(String::as_str)
        .zip(meshes.iter().copied())
        .collect();
    render_panels(&panels, opts)
}

/// Renders a list of `(label, mesh)` (the labels of `opts` are ignored): one column per mesh,
/// one row per mode. Panels are labelled `label - mode` (just `label` with one mode, just the
/// mode when the label is empty); a single panel with an empty label has no label strip.
pub fn render_panels(
    panels: &[(&str, &TriMesh)],
    opts: &RenderOptions,
) -> Result<RgbImage, RenderError> {
    validate(opts, panels.len())?;
    if panels.is_empty() {
        return Err(RenderError::NoMeshes);
    }
    for (label, m) in panels {
        if m.n_faces() == 0 {
            return Err(RenderError::EmptyMesh {
                label: label.to_string(),
            });
        }
    }
    let (w, h, ss) = (opts.width, opts.height, opts.supersample);
    let texts = panel_texts(panels, &opts.modes);
    let any_label = texts.iter().flatten().any(|t| !t.is_empty());

    // Curvature per vertex and its shared range.
    let want_curv = opts.modes.contains(&Mode::Curvature);
    let (curv, range) = curvatures(panels, opts, want_curv);
    let ticks = sheet::ticks(range);
    let layout = sheet::Layout::new(
        w,
        h,
        any_label,
        (want_curv && opts.colour_bar).then_some(&ticks),
    );
    let meshes: Vec<&TriMesh> = panels.iter().map(|(_, m)| *m).collect();
    let fit = |ms: &[&TriMesh]| {
        Camera::fit(
            ms,
            opts.view,
            opts.projection,
            opts.fov_deg,
            layout.viewport(),
            FIT_MARGIN,
        )
        .ok_or(RenderError::NoMeshes)
    };
    let shared = if opts.shared_camera {
        Some(fit(&meshes)?)
    } else {
        None
    };
    let perspective = opts.projection == Projection::Perspective;

    let (cols, rows) = (panels.len() as u32, opts.modes.len() as u32);
    let mut sheet_img = RgbImage::new_white(cols * w, rows * h);
    let (sw, sh) = (w as usize * ss as usize, h as usize * ss as usize);
    let mut panel = vec![255u8; w as usize * h as usize * 3];
    for (col, mesh) in meshes.iter().enumerate() {
        let cam = match &shared {
            Some(c) => c.clone(),
            None => fit(&[mesh])?,
        };
        let proj = raster::project(mesh, &cam, ss);
        let vis = raster::rasterize(mesh, &proj, sw, sh, opts.cull_back_faces, None);
        for (row, &mode) in opts.modes.iter().enumerate() {
            let colours = match mode {
                Mode::Flat => shade::Colours::PerFace(shade::flat_colours(mesh, &proj, &cam)),
                Mode::Normals => shade::Colours::PerFace(shade::normal_colours(mesh)),
                Mode::Curvature => shade::Colours::Curvature(&curv[col], range),
            };
            panel.fill(255);
            shade::shade_panel(
                mode,
                mesh,
                &colours,
                &vis,
                &proj,
                perspective,
                ss as usize,
                w as usize,
                &mut panel,
            );
            sheet::draw_label(&mut panel, &layout, &texts[row][col]);
            if mode == Mode::Curvature && opts.colour_bar {
                sheet::draw_colour_bar(&mut panel, &layout, range);
            }
            sheet::blit(
                &mut sheet_img.data,
                cols,
                rows,
                &panel,
                w,
                h,
                col as u32,
                row as u32,
            );
        }
    }
    Ok(sheet_img)
}

/// The label of each panel, per mode then per mesh: `label - mode`, just `label` with one
/// mode, just the mode when the label is empty (nothing for an empty label and one mode).
fn panel_texts(panels: &[(&str, &TriMesh)], modes: &[Mode]) -> Vec<Vec<String>> {
    let multi_mode = modes.len() > 1;
    modes
        .iter()
        .map(|mode| {
            panels
                .iter()
                .map(|(label, _)| match (label.is_empty(), multi_mode) {
                    (true, true) => mode.name().to_string(),
                    (true, false) => String::new(),
                    (false, true) => format!("{label} - {mode}"),
                    (false, false) => label.to_string(),
                })
                .collect()
        })
        .collect()
}

/// The signed mean curvature per vertex of each mesh (when a panel shows it) and the colour
/// range: `opts.range`, else symmetric over the pooled values, else (-1, 1).
fn curvatures(
    panels: &[(&str, &TriMesh)],
    opts: &RenderOptions,
    want_curv: bool,
) -> (Vec<Vec<f64>>, (f64, f64)) {
    let curv: Vec<Vec<f64>> = if want_curv {
        panels
            .iter()
            .map(|(_, m)| signed_mean_curvature(m))
            .collect()
    } else {
        Vec::new()
    };
    let range = match opts.range {
        Some(r) => r,
        None if want_curv => {
            let pooled: Vec<f64> = curv.iter().flatten().copied().collect();
            colormap::symmetric_range(&pooled, CURVATURE_QUANTILE)
        }
        None => (-1.0, 1.0),
    };
    (curv, range)
}

/// What [`vertex_colours`] colours by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ColourBy {
    /// Signed mean curvature on the diverging map (as the curvature mode).
    Curvature,
    /// Area-weighted vertex normal as RGB `(n + 1) / 2`.
    Normals,
}

impl std::str::FromStr for ColourBy {
    type Err = String;
    fn from_str(s: &str) -> Result<ColourBy, String> {
        match s.to_ascii_lowercase().as_str() {
            "curvature" | "curv" => Ok(ColourBy::Curvature),
            "normals" | "normal" => Ok(ColourBy::Normals),
            _ => Err(format!("unknown colouring '{s}': use curvature or normals")),
        }
    }
}

/// Per-vertex colours and the curvature range they were mapped with.
#[derive(Debug, Clone, PartialEq)]
pub struct VertexColours {
    /// One RGB colour per vertex.
    pub colours: Vec<[u8; 3]>,
    /// The curvature range used (`None` when colouring by normals).
    pub range: Option<(f64, f64)>,
}

/// Per-vertex colours of `mesh` (for coloured PLY output). For [`ColourBy::Curvature`] the
/// range is `range` or the automatic symmetric range (see [`RenderOptions::range`]); the range
/// used is returned with the colours.
pub fn vertex_colours(
    mesh: &TriMesh,
    by: ColourBy,
    range: Option<(f64, f64)>,
) -> Result<VertexColours, RenderError> {
    if let Some((lo, hi)) = range
        && !(lo.is_finite() && hi.is_finite() && lo < hi)
    {
        return Err(RenderError::BadRange { lo, hi });
    }
    Ok(match by {
        ColourBy::Curvature => {
            let h = signed_mean_curvature(mesh);
            let r = range.unwrap_or_else(|| colormap::symmetric_range(&h, CURVATURE_QUANTILE));
            VertexColours {
                colours: h.iter().map(|&v| colormap::map_value(v, r)).collect(),
                range: Some(r),
            }
        }
        ColourBy::Normals => VertexColours {
            colours: vertex_normals(mesh)
                .iter()
                .map(|n| colormap::normal_rgb([n.x, n.y, n.z]))
                .collect(),
            range: None,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn options_yaml_round_trip_and_typos_rejected() {
        let o: RenderOptions = serde_saphyr::from_str(
            "modes: [flat, curvature, normals]\nwidth: 480\nheight: 360\nview: [45, 10]\n",
        )
        .unwrap();
        assert_eq!(o.modes, vec![Mode::Flat, Mode::Curvature, Mode::Normals]);
        assert_eq!((o.width, o.height, o.view), (480, 360, (45.0, 10.0)));
        assert_eq!(o.supersample, 3);
        assert!(serde_saphyr::from_str::<RenderOptions>("widht: 3\n").is_err());
        // A pipeline stage can flatten the options next to its own fields.
        #[derive(Deserialize)]
        struct Stage {
            #[allow(dead_code)]
            output: String,
            #[serde(flatten)]
            options: RenderOptions,
        }
        let s: Stage = serde_saphyr::from_str("output: a.png\nmodes: [normals]\n").unwrap();
        assert_eq!(s.options.modes, vec![Mode::Normals]);
    }

    #[test]
    fn modes_parse() {
        assert_eq!(
            Mode::parse_list("flat, Curvature,normals").unwrap(),
            vec![Mode::Flat, Mode::Curvature, Mode::Normals]
        );
        assert!(matches!(
            Mode::parse_list("flat,shiny"),
            Err(RenderError::UnknownMode(m)) if m == "shiny"
        ));
    }

    #[test]
    fn deterministic_across_thread_counts() {
        let m = shapes::torus(2.0, 0.7, 48, 24);
        let o = RenderOptions {
            modes: vec![Mode::Flat, Mode::Curvature, Mode::Normals],
            width: 96,
            height: 72,
            ..Default::default()
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let a = one.install(|| render(&[&m], &o).unwrap());
        let b = render(&[&m], &o).unwrap();
        assert_eq!(a, b);
    }
}
