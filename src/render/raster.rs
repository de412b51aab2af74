//! The software rasteriser: a camera fitted to the scene, vertex projection to fixed-point
//! sample coordinates, and a z-buffered visibility buffer (nearest face id per sample).
//!
//! What it computes: for every sample of a `w x h` sample grid (the output image times the
//! supersampling factor in each direction), the index of the nearest face covering the sample
//! centre, or [`NO_FACE`]. Shading is a separate pass over this buffer (see `super::shade`),
//! so one rasterisation serves every mode of a sheet.
//!
//! Method: half-space (edge-function) rasterisation of each triangle over its bounding box in
//! 24.8 fixed point with a top-left style tie rule, so that two triangles sharing an edge never
//! both cover, nor both miss, a sample on it (Pineda, "A parallel algorithm for polygon
//! rasterization", SIGGRAPH 1988). Depth is interpolated linearly in screen space (view depth
//! for the orthographic camera, -1/z for the perspective one, both affine in screen space).
//! Faces are binned into bands of sample rows; bands are rasterised in parallel, each in face
//! order with a strict depth test, so the result does not depend on the number of threads.

use crate::mesh::TriMesh;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Sentinel of an uncovered sample in the visibility buffer.
pub const NO_FACE: u32 = u32::MAX;

/// Fixed-point sub-sample bits.
const SUB_BITS: u32 = 8;
const ONE: i64 = 1 << SUB_BITS;
const HALF: i64 = ONE / 2;
/// Sample rows per parallel band.
const BAND: usize = 16;

/// Camera projection.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Parallel projection: sizes do not depend on depth (default; areas can be measured).
    #[default]
    Orthographic,
    /// Pinhole camera with the field of view of `RenderOptions::fov_deg`.
    Perspective,
}

/// A camera fitted to a scene, mapping world points to output-pixel coordinates.
///
/// Viewing direction: the camera sits in the direction
/// `d = (sin(az) cos(el), -cos(az) cos(el), sin(el))` from the scene centre, with +z up on
/// screen (for el in (-90, 90)) and `(cos az, sin az, 0)` to the right. Azimuth 0, elevation 0
/// looks along +y (from the -y side, the "front" view of Blender); elevation 90 looks down -z.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    right: Vector3<f64>,
    up: Vector3<f64>,
    dir: Vector3<f64>,
    eye: Point3<f64>,
    projection: Projection,
    scale: f64,
    u0: f64,
    v0: f64,
    cx: f64,
    cy: f64,
}

/// A rectangle of output pixels `(x, y, width, height)`.
pub type Viewport = (f64, f64, f64, f64);

impl Camera {
    /// Fits a camera to all vertices of `meshes`: the scene's projected extent fills the
    /// viewport (less a margin of `margin` times its size on each side), centred, aspect
    /// preserved. Parameters: `view` = (azimuth, elevation) in degrees, `fov_deg` is used by
    /// the perspective projection only. Returns `None` when the meshes have no vertices.
    pub fn fit(
        meshes: &[&TriMesh],
        view: (f64, f64),
        projection: Projection,
        fov_deg: f64,
        viewport: Viewport,
        margin: f64,
    ) -> Option<Camera> {
        let (az, el) = (view.0.to_radians(), view.1.to_radians());
        let dir = Vector3::new(az.sin() * el.cos(), -az.cos() * el.cos(), el.sin());
        let right = Vector3::new(az.cos(), az.sin(), 0.0);
        let up = dir.cross(&right);
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        let mut any = false;
        for m in meshes {
            if let Some((a, b)) = crate::mesh::bounding_box(m) {
                lo = lo.inf(&a);
                hi = hi.sup(&b);
                any = true;
            }
        }
        if !any {
            return None;
        }
        let centre = nalgebra::center(&lo, &hi);
        let radius = ((hi - lo).norm() * 0.5).max(1e-300);
        let eye = match projection {
            Projection::Orthographic => centre,
            Projection::Perspective => {
                let half = (fov_deg.clamp(1.0, 170.0) * 0.5).to_radians();
                centre + dir * (radius / half.sin()) * 1.05
            }
        };
        let mut cam = Camera {
            right,
            up,
            dir,
            eye,
            projection,
            scale: 1.0,
            u0: 0.0,
            v0: 0.0,
            cx: 0.0,
            cy: 0.0,
        };
        // Projected extent of every vertex (min/max are exact, so any order gives the same).
        let ext = meshes
            .iter()
            .flat_map(|m| {
                m.positions()
                    .par_iter()
                    .map(|p| cam.uv(p))
                    .collect::<Vec<_>>()
            })
            .fold(
                [f64::INFINITY, -f64::INFINITY, f64::INFINITY, -f64::INFINITY],
                |e, (u, v)| [e[0].min(u), e[1].max(u), e[2].min(v), e[3].max(v)],
            );
        let (du, dv) = (ext[1] - ext[0], ext[3] - ext[2]);
        let (vx, vy, vw, vh) = viewport;
        let (aw, ah) = (vw * (1.0 - 2.0 * margin), vh * (1.0 - 2.0 * margin));
        let s = match (du > 0.0, dv > 0.0) {
            (true, true) => (aw / du).min(ah / dv),
            (true, false) => aw / du,
            (false, true) => ah / dv,
            (false, false) => 1.0,
        };
        cam.scale = s;
        cam.u0 = 0.5 * (ext[0] + ext[1]);
        cam.v0 = 0.5 * (ext[2] + ext[3]);
        cam.cx = vx + 0.5 * vw;
        cam.cy = vy + 0.5 * vh;
        Some(cam)
    }

    /// Projection-plane coordinates (before scaling) and view depth of `p`.
    #[inline]
    fn uvz(&self, p: &Point3<f64>) -> (f64, f64, f64) {
        let d = p - self.eye;
        let (x, y) = (d.dot(&self.right), d.dot(&self.up));
        let z = -d.dot(&self.dir); // distance in front of the eye (perspective)
        match self.projection {
            Projection::Orthographic => (x, y, z),
            Projection::Perspective => {
                let z = z.max(1e-12);
                (x / z, y / z, z)
            }
        }
    }

    #[inline]
    fn uv(&self, p: &Point3<f64>) -> (f64, f64) {
        let (u, v, _) = self.uvz(p);
        (u, v)
    }

    /// Output-pixel coordinates `(x, y)` of `p` (y down) and its depth key (smaller = nearer).
    #[inline]
    pub fn project(&self, p: &Point3<f64>) -> (f64, f64, f64) {
        let (u, v, z) = self.uvz(p);
        let x = self.cx + (u - self.u0) * self.scale;
        let y = self.cy - (v - self.v0) * self.scale;
        let key = match self.projection {
            Projection::Orthographic => z,
            Projection::Perspective => -1.0 / z,
        };
        (x, y, key)
    }

    /// Output pixels per world unit of an orthographic camera (per unit of `x/z` for a
    /// perspective one).
    pub fn pixels_per_unit(&self) -> f64 {
        self.scale
    }

    /// Unit vector from the scene towards the camera.
    pub fn view_dir(&self) -> Vector3<f64> {
        self.dir
    }

    /// The headlight: a directional light fixed to the camera, from above-left of the
    /// viewing direction (so that facets facing the viewer still differ in brightness).
    pub fn light_dir(&self) -> Vector3<f64> {
        (self.dir * 1.0 + self.up * 0.45 - self.right * 0.3).normalize()
    }

    /// The projection.
    pub fn projection(&self) -> Projection {
        self.projection
    }
}

/// Vertices projected to fixed-point sample coordinates.
pub(crate) struct Projected {
    /// 24.8 fixed-point sample coordinates.
    pub xy: Vec<[i64; 2]>,
    /// Depth keys (smaller = nearer).
    pub key: Vec<f64>,
}

/// Projects every vertex of `mesh` to sample coordinates (`ss` samples per output pixel and
/// axis).
pub(crate) fn project(mesh: &TriMesh, cam: &Camera, ss: u32) -> Projected {
    let f = ss as f64 * ONE as f64;
    let (xy, key): (Vec<[i64; 2]>, Vec<f64>) = mesh
        .positions()
        .par_iter()
        .map(|p| {
            let (x, y, k) = cam.project(p);
            // Clamp far outside values (cannot happen for a fitted camera) to stay in range.
            let lim = 1e12;
            (
                [
                    (x * f).round().clamp(-lim, lim) as i64,
                    (y * f).round().clamp(-lim, lim) as i64,
                ],
                k,
            )
        })
        .unzip();
    Projected { xy, key }
}

/// Signed doubled area of the projected face in fixed point: negative = front-facing
/// (counter-clockwise seen from the camera, with y pointing down on screen).
#[inline]
pub(crate) fn screen_area(p: &Projected, t: &[u32; 3]) -> i64 {
    let [a, b, c] = t.map(|i| p.xy[i as usize]);
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// The visibility buffer: nearest face per sample.
pub(crate) struct VisBuffer {
    pub w: usize,
    pub h: usize,
    pub ids: Vec<u32>,
}

/// Sample-row and column range `(r0, r1, c0, c1)` (inclusive) whose centres may lie in the
/// face's bounding box, or `None` when it covers no sample centre or is culled.
#[inline]
fn face_rows(
    p: &Projected,
    t: &[u32; 3],
    w: usize,
    h: usize,
    cull: bool,
    clip: Option<&[f64]>,
) -> Option<[i64; 4]> {
    let area = screen_area(p, t);
    if area == 0 || (cull && area > 0) {
        return None;
    }
    if let Some(c) = clip
        && t.iter().all(|&i| c[i as usize] > 0.0)
    {
        return None;
    }
    let [a, b, c] = t.map(|i| p.xy[i as usize]);
    let (minx, maxx) = (a[0].min(b[0]).min(c[0]), a[0].max(b[0]).max(c[0]));
    let (miny, maxy) = (a[1].min(b[1]).min(c[1]), a[1].max(b[1]).max(c[1]));
    let lo = |m: i64| (m - HALF + ONE - 1).div_euclid(ONE); // ceil((m - half) / one)
    let hi = |m: i64| (m - HALF).div_euclid(ONE); // floor
    let (r0, r1) = (lo(miny).max(0), hi(maxy).min(h as i64 - 1));
    let (c0, c1) = (lo(minx).max(0), hi(maxx).min(w as i64 - 1));
    (r0 <= r1 && c0 <= c1).then_some([r0, r1, c0, c1])
}

/// Rasterises `mesh` (projected as `p`) into a `w x h` sample visibility buffer. Back faces
/// are skipped when `cull` is set, else drawn like front faces (shading tells them apart).
/// With `clip` (one value per vertex, interpolated linearly in screen space: exact for the
/// orthographic camera), the samples where it is positive are not drawn: a clipping plane.
pub(crate) fn rasterize(
    mesh: &TriMesh,
    p: &Projected,
    w: usize,
    h: usize,
    cull: bool,
    clip: Option<&[f64]>,
) -> VisBuffer {
    let faces = mesh.faces();
    let n_bands = h.div_ceil(BAND).max(1);
    // Band range of each face, in parallel; then a stable counting sort into bins.
    // Sample bounding box of each face (`r0 > r1` when it covers nothing), kept for the
    // rasterisation pass.
    let boxes: Vec<[i32; 4]> = faces
        .par_iter()
        .map(|t| match face_rows(p, t, w, h, cull, clip) {
            Some(b) => b.map(|x| x as i32),
            None => [1, 0, 1, 0],
        })
        .collect();
    let ranges: Vec<(u32, u32)> = boxes
        .par_iter()
        .map(|b| {
            if b[0] > b[1] {
                (1, 0)
            } else {
                ((b[0] as usize / BAND) as u32, (b[1] as usize / BAND) as u32)
            }
        })
        .collect();
    let mut offsets = vec![0usize; n_bands + 1];
    for &(b0, b1) in &ranges {
        // An empty range (b0 > b1) marks a face that covers no sample.
        for b in b0..=b1 {
            offsets[b as usize + 1] += 1;
        }
    }
    for b in 0..n_bands {
        offsets[b + 1] += offsets[b];
    }
    let mut fill = offsets.clone();
    let mut bins = vec![0u32; offsets[n_bands]];
    for (f, &(b0, b1)) in ranges.iter().enumerate() {
        if b0 > b1 {
            continue;
        }
        for b in b0..=b1 {
            bins[fill[b as usize]] = f as u32;
            fill[b as usize] += 1;
        }
    }
    drop(ranges);

    let mut ids = vec![NO_FACE; w * h];
    // The depth buffer of a band lives only while the band is rasterised; each worker reuses
    // its own.
    ids.par_chunks_mut(BAND * w).enumerate().for_each_init(
        Vec::new,
        |depth: &mut Vec<f32>, (band, ids)| {
            depth.clear();
            depth.resize(ids.len(), f32::INFINITY);
            let row0 = band * BAND;
            let rows = ids.len() / w;
            for &f in &bins[offsets[band]..offsets[band + 1]] {
                let b = boxes[f as usize].map(|x| x as i64);
                raster_face(mesh, p, clip, f, b, w, row0, rows, ids, depth);
            }
        },
    );
    VisBuffer { w, h, ids }
}

/// Rasterises face `f`, of sample bounding box `[r0, r1, c0, c1]`, into the band of `rows`
/// sample rows starting at `row0`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn raster_face(
    mesh: &TriMesh,
    p: &Projected,
    clip: Option<&[f64]>,
    f: u32,
    [r0, r1, c0, c1]: [i64; 4],
    w: usize,
    row0: usize,
    rows: usize,
    ids: &mut [u32],
    depth: &mut [f32],
) {
    let t = &mesh.faces()[f as usize];
    let r0 = r0.max(row0 as i64);
    let r1 = r1.min((row0 + rows) as i64 - 1);
    if r0 > r1 {
        return;
    }
    // Order the corners so that the doubled area is positive.
    let mut idx = [t[0] as usize, t[1] as usize, t[2] as usize];
    if screen_area(p, t) < 0 {
        idx.swap(1, 2);
    }
    let v = idx.map(|i| p.xy[i]);
    let k = idx.map(|i| p.key[i]);
    let area =
        (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[1][1] - v[0][1]) * (v[2][0] - v[0][0]);
    debug_assert!(area > 0);
    // Edge i runs from v[i] to v[(i+1)%3]; E_i(p) = dx * (py - ay) - dy * (px - ax).
    let mut dx = [0i64; 3];
    let mut dy = [0i64; 3];
    let mut bias = [0i64; 3];
    for i in 0..3 {
        let (a, b) = (v[i], v[(i + 1) % 3]);
        dx[i] = b[0] - a[0];
        dy[i] = b[1] - a[1];
        // Tie rule: a sample exactly on an edge belongs to the triangle for which the edge
        // runs downwards, or rightwards when horizontal; the neighbour across it (which runs
        // the edge the other way) does not take it.
        bias[i] = if dy[i] > 0 || (dy[i] == 0 && dx[i] > 0) {
            0
        } else {
            -1
        };
    }
    let px0 = c0 * ONE + HALF;
    let py0 = r0 * ONE + HALF;
    let e_at = |i: usize| dx[i] * (py0 - v[i][1]) - dy[i] * (px0 - v[i][0]) + bias[i];
    let mut row_e = [e_at(0), e_at(1), e_at(2)];
    let step_x = [-dy[0] * ONE, -dy[1] * ONE, -dy[2] * ONE];
    let step_y = [dx[0] * ONE, dx[1] * ONE, dx[2] * ONE];
    let inv_area = 1.0 / area as f64;
    // Barycentric weight of corner 2 is E_0 / area, of corner 0 is E_1 / area.
    let (k0, dk1, dk2) = (k[0], k[1] - k[0], k[2] - k[0]);
    // Clip values of the corners; a face wholly on the kept side needs no per-sample test.
    let cv = clip
        .map(|c| idx.map(|i| c[i]))
        .filter(|c| c.iter().any(|&x| x > 0.0));
    for r in r0..=r1 {
        let mut e = row_e;
        let base = (r as usize - row0) * w;
        for c in c0..=c1 {
            if (e[0] | e[1] | e[2]) >= 0 {
                // Unbiased edge values for the interpolation.
                let l2 = (e[0] - bias[0]) as f64 * inv_area;
                let l0 = (e[1] - bias[1]) as f64 * inv_area;
                let l1 = 1.0 - l0 - l2;
                let z = (k0 + l1 * dk1 + l2 * dk2) as f32;
                let i = base + c as usize;
                let kept = match cv {
                    Some(v) => l0 * v[0] + l1 * v[1] + l2 * v[2] <= 0.0,
                    None => true,
                };
                if kept && z < depth[i] {
                    depth[i] = z;
                    ids[i] = f;
                }
            }
            e[0] += step_x[0];
            e[1] += step_x[1];
            e[2] += step_x[2];
        }
        row_e[0] += step_y[0];
        row_e[1] += step_y[1];
        row_e[2] += step_y[2];
    }
}

/// Barycentric coordinates of the sample `(col, row)` in face `t` (screen-space; for the
/// perspective camera corrected with the per-vertex depth). Used by the shading pass.
#[inline]
pub(crate) fn barycentric(
    p: &Projected,
    t: &[u32; 3],
    col: usize,
    row: usize,
    perspective: bool,
) -> [f64; 3] {
    let v = t.map(|i| p.xy[i as usize]);
    let (px, py) = (col as i64 * ONE + HALF, row as i64 * ONE + HALF);
    let e = |a: [i64; 2], b: [i64; 2]| (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
    let area =
        (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[1][1] - v[0][1]) * (v[2][0] - v[0][0]);
    if area == 0 {
        return [1.0 / 3.0; 3];
    }
    let inv = 1.0 / area as f64;
    let mut l = [
        e(v[1], v[2]) as f64 * inv,
        e(v[2], v[0]) as f64 * inv,
        e(v[0], v[1]) as f64 * inv,
    ];
    if perspective {
        // key = -1/z is affine in screen space; attribute / z is too.
        let w = t.map(|i| -p.key[i as usize]);
        let s: f64 = (0..3).map(|i| l[i] * w[i]).sum();
        if s != 0.0 {
            for i in 0..3 {
                l[i] = l[i] * w[i] / s;
            }
        }
    }
    l.map(|x| x.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn covered(vis: &VisBuffer) -> usize {
        vis.ids.iter().filter(|&&i| i != NO_FACE).count()
    }

    #[test]
    fn sphere_coverage_matches_disc_area() {
        let m = shapes::icosphere(5, 1.0);
        let (w, h) = (400usize, 300usize);
        let cam = Camera::fit(
            &[&m],
            (30.0, 20.0),
            Projection::Orthographic,
            30.0,
            (0.0, 0.0, w as f64, h as f64),
            0.05,
        )
        .unwrap();
        let p = project(&m, &cam, 1);
        let vis = rasterize(&m, &p, w, h, false, None);
        let r = cam.pixels_per_unit();
        let disc = std::f64::consts::PI * r * r;
        let got = covered(&vis) as f64;
        assert!((got / disc - 1.0).abs() < 0.01, "{got} vs {disc}");
        // Culling back faces does not change what a closed surface shows.
        let culled = rasterize(&m, &p, w, h, true, None);
        assert_eq!(culled.ids, vis.ids);
    }

    #[test]
    fn shared_edges_cover_each_sample_once() {
        // A square of two triangles, viewed head-on: every sample inside is covered by exactly
        // one triangle (no cracks along the diagonal) and the count is the area.
        let m = TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 1.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        let cam = Camera::fit(
            &[&m],
            (0.0, 0.0),
            Projection::Orthographic,
            30.0,
            (0.0, 0.0, 64.0, 64.0),
            0.25,
        )
        .unwrap();
        let p = project(&m, &cam, 1);
        let vis = rasterize(&m, &p, 64, 64, false, None);
        assert_eq!(covered(&vis), 32 * 32);
        let a = vis.ids.iter().filter(|&&i| i == 0).count();
        let b = vis.ids.iter().filter(|&&i| i == 1).count();
        assert_eq!(a + b, 1024);
        assert!(a > 400 && b > 400);
        // Seen from the front, the square is counter-clockwise, so it is front-facing.
        assert!(screen_area(&p, &m.faces()[0]) < 0);
        // Seen from behind it is culled.
        let cam = Camera::fit(
            &[&m],
            (180.0, 0.0),
            Projection::Orthographic,
            30.0,
            (0.0, 0.0, 64.0, 64.0),
            0.25,
        )
        .unwrap();
        let p = project(&m, &cam, 1);
        assert_eq!(covered(&rasterize(&m, &p, 64, 64, true, None)), 0);
        assert_eq!(covered(&rasterize(&m, &p, 64, 64, false, None)), 1024);
    }
}
