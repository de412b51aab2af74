//! An acquisition simulator: the volume a scanner would record of a closed surface mesh.
//!
//! # What it computes
//! [`phantom_from_mesh`] turns a closed triangle mesh (world mm, RAS) into an intensity volume
//! whose iso-value **50** is the mesh, the way scanners make volumes of anatomy:
//! 1. **Grid** ([`MeshGrid::for_mesh`]): axis-aligned, voxel size `spacing`, covering the mesh's
//!    bounding box plus `margin` mm on every side and centred on the box: per axis
//!    `dims = ceil((hi - lo + 2 margin) / spacing) + 1` and voxel 0 at
//!    `(lo + hi) / 2 - (dims - 1) / 2 * spacing`. The affine is `diag(spacing)` with that
//!    origin, so voxel centres are where marching cubes puts its grid corners.
//! 2. **Partial volume** ([`partial_volume`]): every voxel is the box of size `spacing` centred
//!    on its centre; its value is `100 x` the fraction of `K^3` regular sub-samples of the box
//!    (`K` = `subsamples`, the sub-sample centres at `(s + 1/2) / K` of the box per axis) that lie
//!    inside the mesh. Across a planar surface this fraction is linear in the voxel position,
//!    so the linear interpolation of marching cubes puts iso 50 on the plane.
//! 3. **Blur** (`blur > 0`): the separable Gaussian of
//!    [`crate::volume::phantom::gaussian_blur`], `blur` voxels along each axis (the point spread
//!    of the scanner; it moves a curved iso-surface inwards by about `sigma^2 (k1 + k2) / 2`).
//! 4. **Speckle** (`speckle > 0`): the multiplicative Gamma noise of
//!    [`crate::volume::phantom::Speckle`] (mean 1, standard deviation `speckle`), the same
//!    definition and random streams as the analytic phantoms.
//!
//! The order, blur then speckle, is the one of `benches/eval/common.py`'s
//! `simulate_acquisition` (the analytic phantoms speckle first, then blur).
//!
//! # The inside test
//! Rays run along x, one per sub-sample row `(y, z)`. Each slab of voxels (one z index) collects
//! the crossings of its `K * K * ny` rows with the triangles over them, sorts them once per row,
//! and a sub-sample at `x` is inside when an odd number of crossings lie strictly before `x`;
//! so a slab costs `O(crossings log crossings + voxels K^2)` and the whole grid
//! `O(faces + crossings + voxels K^2)`, never samples times faces.
//!
//! Rays through edges and vertices are decided exactly: whether a ray `(y, z)` meets a triangle
//! is decided by `robust::orient2d` (Shewchuk's adaptive exact predicate) on the triangle's
//! projection onto the yz plane, with the ray perturbed symbolically to `(y + e, z + e^2)`
//! (`e` infinitesimal), so a ray through a shared edge or vertex meets exactly one of the
//! triangles on either side, and a ray that grazes a fold meets two or none. Triangles parallel
//! to x are never met. For a closed surface every row then has an even number of crossings and
//! the parity is exact; only the crossing's x position is rounded.
//!
//! Every value is a count of sub-samples, the slabs run in parallel, and the speckle has one
//! random stream per slice: the output is bit-identical for any number of threads.
//!
//! Limits: at most [`MAX_VOXELS`] voxels (about 2 GiB of `f32`, twice that while blurring);
//! the error names a spacing that fits. The mesh must be closed and manifold (no boundary edge,
//! no edge with three or more faces, every vertex one fan); its orientation does not matter.
//! A self-intersecting mesh counts the parity: a region inside two overlapping components is
//! outside.

use super::Volume;
use super::phantom::{Speckle, gaussian_blur};
use crate::mesh::{Topology, TriMesh, signed_volume};
use nalgebra::{Matrix4, Vector4};
use rayon::prelude::*;
use robust::{Coord, orient2d};

/// The largest grid [`phantom_from_mesh`] makes: 2^29 (about 537 million) voxels.
pub const MAX_VOXELS: usize = 1 << 29;

/// Default sub-samples per voxel and axis (`K`; `K^3` sub-samples per voxel).
pub const DEFAULT_SUBSAMPLES: usize = 4;

/// Default margin around the mesh's bounding box, mm.
pub const DEFAULT_MARGIN_MM: f64 = 4.0;

/// Parameters of [`phantom_from_mesh`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshPhantomParams {
    /// Voxel size in mm, each finite and > 0.
    pub spacing: [f64; 3],
    /// Background around the mesh's bounding box, mm (finite, >= 0).
    pub margin: f64,
    /// Sub-samples per voxel and axis, 1..=16.
    pub subsamples: usize,
    /// Gaussian blur sigma in voxels (0 = none), in [0, 16].
    pub blur: f64,
    /// Standard deviation of the multiplicative Gamma speckle (0 = none), in [0, 10].
    pub speckle: f64,
    /// Seed of the speckle.
    pub seed: u64,
}

impl Default for MeshPhantomParams {
    fn default() -> Self {
        MeshPhantomParams {
            spacing: [1.0; 3],
            margin: DEFAULT_MARGIN_MM,
            subsamples: DEFAULT_SUBSAMPLES,
            blur: 0.0,
            speckle: 0.0,
            seed: 0,
        }
    }
}

/// Errors of [`phantom_from_mesh`] and [`MeshGrid::for_mesh`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum MeshPhantomError {
    /// A parameter is out of its range.
    #[error("phantom: {0}")]
    Param(String),
    /// The mesh has no faces.
    #[error("the mesh has no faces; the phantom needs a closed surface")]
    Empty,
    /// The mesh is not a closed manifold surface, so inside and outside are not defined.
    #[error(
        "the mesh is not a closed manifold surface ({boundary_edges} boundary edges, \
         {non_manifold_edges} edges with 3 or more faces, {non_manifold_vertices} non-manifold \
         vertices); a phantom needs to know inside from outside: close the holes and split the \
         non-manifold parts first (e.g. MeshLab's 'Close Holes' and 'Repair non Manifold \
         Edges/Vertices'), and check with `medsurf info MESH`"
    )]
    NotClosed {
        boundary_edges: usize,
        non_manifold_edges: usize,
        non_manifold_vertices: usize,
    },
    /// The grid would be larger than [`MAX_VOXELS`].
    #[error(
        "the grid would be {} x {} x {} = {voxels} voxels, more than the limit of {limit}; \
         use a coarser spacing (about {} mm fits) or a smaller margin",
        .dims[0], .dims[1], .dims[2], fmt_spacing(.suggested_spacing)
    )]
    TooLarge {
        dims: [usize; 3],
        voxels: u128,
        limit: usize,
        suggested_spacing: [f64; 3],
    },
}

fn fmt_spacing(s: &[f64; 3]) -> String {
    s.map(|x| format!("{x}")).join(",")
}

/// An axis-aligned voxel grid: `dims` voxels of size `spacing`, voxel `(0, 0, 0)` centred at
/// `origin` (world mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshGrid {
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// Centre of voxel `(0, 0, 0)`, mm.
    pub origin: [f64; 3],
    /// Voxel size, mm.
    pub spacing: [f64; 3],
}

/// Voxels per axis for an extent (mm) at a spacing, as a float (may be huge).
fn dims_for(extent: [f64; 3], spacing: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|a| (extent[a] / spacing[a]).ceil() + 1.0)
}

impl MeshGrid {
    /// The grid of a mesh (see the module documentation): the bounding box plus `margin` mm,
    /// centred on the box.
    ///
    /// # Errors
    /// [`MeshPhantomError::Empty`] for a mesh without faces, [`MeshPhantomError::Param`] for a
    /// spacing or margin out of range, [`MeshPhantomError::TooLarge`] above [`MAX_VOXELS`].
    pub fn for_mesh(
        mesh: &TriMesh,
        spacing: [f64; 3],
        margin: f64,
    ) -> Result<MeshGrid, MeshPhantomError> {
        check_spacing_margin(spacing, margin)?;
        if mesh.is_empty() {
            return Err(MeshPhantomError::Empty);
        }
        // Only the vertices the faces use count.
        let (lo, hi) = used_bounds(mesh).ok_or(MeshPhantomError::Empty)?;
        let extent = [0, 1, 2].map(|a| hi[a] - lo[a] + 2.0 * margin);
        let d = dims_for(extent, spacing);
        let voxels = d[0] * d[1] * d[2];
        if voxels.is_nan() || voxels > MAX_VOXELS as f64 {
            // The spacing that fits: scale by the cube root of the excess, then up until it fits.
            let mut f = (voxels / MAX_VOXELS as f64).cbrt();
            let mut s = spacing;
            for _ in 0..64 {
                s = spacing.map(|x| round_up_3(x * f));
                let d = dims_for(extent, s);
                if d[0] * d[1] * d[2] <= MAX_VOXELS as f64 {
                    break;
                }
                f *= 1.02;
            }
            let dims = d.map(|x| if x < 1e30 { x as usize } else { usize::MAX });
            return Err(MeshPhantomError::TooLarge {
                dims,
                voxels: if voxels < 1e38 {
                    voxels as u128
                } else {
                    u128::MAX
                },
                limit: MAX_VOXELS,
                suggested_spacing: s,
            });
        }
        let dims = d.map(|x| x as usize);
        let origin =
            [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]) - 0.5 * (dims[a] as f64 - 1.0) * spacing[a]);
        Ok(MeshGrid {
            dims,
            origin,
            spacing,
        })
    }

    /// The voxel -> world affine: `diag(spacing)`, translation `origin`.
    pub fn affine(&self) -> Matrix4<f64> {
        let mut m = Matrix4::from_diagonal(&Vector4::new(
            self.spacing[0],
            self.spacing[1],
            self.spacing[2],
            1.0,
        ));
        for a in 0..3 {
            m[(a, 3)] = self.origin[a];
        }
        m
    }

    /// Number of voxels.
    pub fn n_voxels(&self) -> usize {
        self.dims.iter().product()
    }
}

/// Rounds up to 3 significant digits.
fn round_up_3(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return x;
    }
    let e = 10f64.powi(x.log10().floor() as i32 - 2);
    (x / e).ceil() * e
}

/// Bounding box of the vertices used by at least one face.
fn used_bounds(mesh: &TriMesh) -> Option<([f64; 3], [f64; 3])> {
    let p = mesh.positions();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for f in mesh.faces() {
        for &v in f {
            let q = p[v as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        }
    }
    lo[0].is_finite().then_some((lo, hi))
}

fn check_spacing_margin(spacing: [f64; 3], margin: f64) -> Result<(), MeshPhantomError> {
    if spacing.iter().any(|&s| !s.is_finite() || s <= 0.0) {
        return Err(MeshPhantomError::Param(format!(
            "spacing {spacing:?}: each must be finite and > 0"
        )));
    }
    if !(margin.is_finite() && margin >= 0.0) {
        return Err(MeshPhantomError::Param(format!(
            "margin {margin} mm must be finite and >= 0"
        )));
    }
    Ok(())
}

fn validate(p: &MeshPhantomParams) -> Result<(), MeshPhantomError> {
    check_spacing_margin(p.spacing, p.margin)?;
    let bad = |s: String| Err(MeshPhantomError::Param(s));
    if !(1..=16).contains(&p.subsamples) {
        return bad(format!("subsamples {} must be in 1..=16", p.subsamples));
    }
    if !(0.0..=10.0).contains(&p.speckle) {
        return bad(format!("speckle {} must be in [0, 10]", p.speckle));
    }
    if !(0.0..=16.0).contains(&p.blur) {
        return bad(format!("blur {} must be in [0, 16] voxels", p.blur));
    }
    Ok(())
}

/// A simulated acquisition of a mesh.
#[derive(Debug, Clone)]
pub struct MeshPhantom {
    /// Intensities 0 (outside) .. 100 (inside), iso-value 50 on the mesh, after blur and
    /// speckle.
    pub volume: Volume<f32>,
    /// The grid of `volume`.
    pub grid: MeshGrid,
    /// The volume the mesh encloses, mm^3 (absolute signed volume).
    pub mesh_volume: f64,
    /// The partial-volume sum before blur and speckle, mm^3: `sum(value) / 100 * voxel
    /// volume`, the sampled estimate of `mesh_volume`.
    pub sampled_volume: f64,
}

/// Checks that `mesh` is a closed manifold surface (no boundary edge, no edge of three or more
/// faces, no non-manifold vertex).
///
/// # Errors
/// [`MeshPhantomError::Empty`] or [`MeshPhantomError::NotClosed`] with the counts.
pub fn check_closed(mesh: &TriMesh) -> Result<(), MeshPhantomError> {
    if mesh.is_empty() {
        return Err(MeshPhantomError::Empty);
    }
    let r = Topology::build(mesh).validate(mesh);
    if r.is_closed() && r.is_manifold() {
        Ok(())
    } else {
        Err(MeshPhantomError::NotClosed {
            boundary_edges: r.boundary_edges,
            non_manifold_edges: r.non_manifold_edges,
            non_manifold_vertices: r.non_manifold_vertices,
        })
    }
}

/// Simulates the acquisition of a closed mesh (see the module documentation).
///
/// # Errors
/// Parameters out of range, a mesh that is empty, open or not manifold, a grid above
/// [`MAX_VOXELS`].
pub fn phantom_from_mesh(
    mesh: &TriMesh,
    p: &MeshPhantomParams,
) -> Result<MeshPhantom, MeshPhantomError> {
    validate(p)?;
    check_closed(mesh)?;
    let grid = MeshGrid::for_mesh(mesh, p.spacing, p.margin)?;
    let mut volume = partial_volume(mesh, &grid, p.subsamples);
    let vox: f64 = grid.spacing.iter().product();
    let sampled_volume = volume.data().iter().map(|&v| v as f64).sum::<f64>() / 100.0 * vox;
    if p.blur > 0.0 {
        gaussian_blur(volume.data_mut(), grid.dims, p.blur);
    }
    if let Some(s) = Speckle::new(p.speckle, p.seed) {
        s.apply(volume.data_mut(), grid.dims);
    }
    Ok(MeshPhantom {
        volume,
        grid,
        mesh_volume: signed_volume(mesh).abs(),
        sampled_volume,
    })
}

/// A triangle projected onto the yz plane, counter-clockwise there, with its x coordinates.
struct Projected {
    /// `(y, z)` of the corners, counter-clockwise.
    yz: [Coord<f64>; 3],
    /// x of the corners.
    x: [f64; 3],
    /// Range of fine rows (y index) and fine layers (z index) that may meet it, inclusive.
    b: [usize; 2],
    c: [usize; 2],
}

/// Whether the ray through `p` (perturbed to `p + (e, e^2)`) lies strictly left of `a -> b`.
#[inline]
fn left_of(a: Coord<f64>, b: Coord<f64>, p: Coord<f64>) -> bool {
    let s = orient2d(a, b, p);
    if s != 0.0 {
        return s > 0.0;
    }
    // p is on the line a-b: d orient / d p.y (the perturbation e) is a.z - b.z, then
    // d orient / d p.z (e^2) is b.y - a.y.
    if a.y != b.y {
        return a.y > b.y;
    }
    b.x > a.x
}

/// The fine sample index range `[lo, hi]` (inclusive, clamped to `0..n`) whose centres
/// `o + (i + 1/2) h` may lie in `[min, max]`, widened by one for rounding; `None` if empty.
fn fine_range(min: f64, max: f64, o: f64, h: f64, n: usize) -> Option<[usize; 2]> {
    let lo = ((min - o) / h - 0.5).ceil() - 1.0;
    let hi = ((max - o) / h - 0.5).floor() + 1.0;
    if !(hi >= 0.0 && lo <= (n - 1) as f64 && lo <= hi) {
        return None;
    }
    Some([lo.max(0.0) as usize, (hi.min((n - 1) as f64)) as usize])
}

/// The fine sample grid of [`partial_volume`]: `k` samples per voxel and axis; the centre of
/// sample `i` along axis `a` is `o[a] + (i + 1/2) h[a]`, `n[a]` samples in all.
struct Fine {
    o: [f64; 3],
    h: [f64; 3],
    n: [usize; 3],
    k: usize,
}

impl Fine {
    fn at(&self, a: usize, i: usize) -> f64 {
        self.o[a] + (i as f64 + 0.5) * self.h[a]
    }

    /// First fine x sample whose centre is strictly after `v`.
    fn first_after(&self, v: f64) -> usize {
        let nfx = self.n[0];
        let g = ((v - self.o[0]) / self.h[0] - 0.5).floor() + 1.0;
        let mut i = if g <= 0.0 {
            0
        } else if g >= nfx as f64 {
            nfx
        } else {
            g as usize
        };
        while i < nfx && self.at(0, i) <= v {
            i += 1;
        }
        while i > 0 && self.at(0, i - 1) > v {
            i -= 1;
        }
        i
    }
}

/// The partial-volume intensities of `mesh` on `grid`: `100 x` the inside fraction of each
/// voxel's box from `sub^3` sub-samples (see the module documentation). The mesh is assumed
/// closed ([`check_closed`]); on an open mesh a row with an odd number of crossings treats its
/// last crossing as leaving (logged as a warning).
///
/// # Panics
/// If `sub` is 0 or a dimension of `grid` is 0.
pub fn partial_volume(mesh: &TriMesh, grid: &MeshGrid, sub: usize) -> Volume<f32> {
    assert!(sub > 0 && grid.dims.iter().all(|&d| d > 0));
    let [nx, ny, nz] = grid.dims;
    let k = sub;
    let fine = Fine {
        o: [0, 1, 2].map(|a| grid.origin[a] - 0.5 * grid.spacing[a]),
        h: grid.spacing.map(|s| s / k as f64),
        n: [nx * k, ny * k, nz * k],
        k,
    };
    let (tris, buckets) = project_triangles(mesh, &fine, nz);

    let k3 = (k * k * k) as f64;
    let mut data = vec![0f32; nx * ny * nz];
    let bar = crate::progress::bar(nz as u64, "partial volume");
    let odd_rows: usize = data
        .par_chunks_mut(nx * ny)
        .zip(buckets.par_iter())
        .enumerate()
        .map(|(kz, (out, bucket))| {
            let mut counts = vec![0u32; nx * ny];
            let cross = slab_crossings(&tris, bucket, &fine, kz);
            let nfy = fine.n[1];
            let mut odd = 0usize;
            for row in cross.chunk_by(|p, q| p.0 == q.0) {
                if row.len() % 2 == 1 {
                    odd += 1;
                }
                let bi = row[0].0 % nfy;
                let line = &mut counts[(bi / k) * nx..(bi / k + 1) * nx];
                for pair in row.chunks_exact(2) {
                    let (a0, a1) = (fine.first_after(pair[0].1), fine.first_after(pair[1].1));
                    add_run(line, k, a0, a1);
                }
            }
            for (v, &c) in out.iter_mut().zip(&counts) {
                *v = (100.0 * c as f64 / k3) as f32;
            }
            bar.inc(1);
            odd
        })
        .sum();
    bar.finish_and_clear();
    if odd_rows > 0 {
        tracing::warn!(
            "{odd_rows} sample rows met the mesh an odd number of times (the mesh is not closed); \
             the partial volume is not reliable there"
        );
    }
    Volume::new(grid.dims, data, grid.affine()).expect("dims match and the affine is diagonal")
}

/// Triangles that rays along x can meet, counter-clockwise in yz, with their sample ranges;
/// and per voxel slab (z index, `nz` of them) the triangles over it, in face order.
fn project_triangles(mesh: &TriMesh, fine: &Fine, nz: usize) -> (Vec<Projected>, Vec<Vec<u32>>) {
    let (o, h, k) = (fine.o, fine.h, fine.k);
    let mut tris: Vec<Projected> = Vec::with_capacity(mesh.n_faces());
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nz];
    for f in 0..mesh.n_faces() {
        let [p0, p1, p2] = mesh.triangle(f);
        let mut yz = [p0, p1, p2].map(|p| Coord { x: p.y, y: p.z });
        let mut x = [p0.x, p1.x, p2.x];
        let area = orient2d(yz[0], yz[1], yz[2]);
        if area == 0.0 {
            continue;
        }
        if area < 0.0 {
            yz.swap(1, 2);
            x.swap(1, 2);
        }
        let (ymin, ymax) = (p0.y.min(p1.y).min(p2.y), p0.y.max(p1.y).max(p2.y));
        let (zmin, zmax) = (p0.z.min(p1.z).min(p2.z), p0.z.max(p1.z).max(p2.z));
        let (Some(b), Some(c)) = (
            fine_range(ymin, ymax, o[1], h[1], fine.n[1]),
            fine_range(zmin, zmax, o[2], h[2], fine.n[2]),
        ) else {
            continue;
        };
        let t = tris.len() as u32;
        for bucket in &mut buckets[c[0] / k..=c[1] / k] {
            bucket.push(t);
        }
        tris.push(Projected { yz, x, b, c });
    }
    (tris, buckets)
}

/// Where the sample rays along x of voxel slab `kz` cross the triangles of `bucket`: (row, x)
/// with row = local layer * fine y count + fine y index, sorted by row, then x.
fn slab_crossings(tris: &[Projected], bucket: &[u32], fine: &Fine, kz: usize) -> Vec<(usize, f64)> {
    let (k, nfy) = (fine.k, fine.n[1]);
    let mut cross: Vec<(usize, f64)> = Vec::new();
    let (c_lo, c_hi) = (kz * k, kz * k + k - 1);
    for &t in bucket {
        let t = &tris[t as usize];
        let [a, b, c] = t.yz;
        for ci in t.c[0].max(c_lo)..=t.c[1].min(c_hi) {
            let z = fine.at(2, ci);
            for bi in t.b[0]..=t.b[1] {
                let p = Coord {
                    x: fine.at(1, bi),
                    y: z,
                };
                if !(left_of(a, b, p) && left_of(b, c, p) && left_of(c, a, p)) {
                    continue;
                }
                // Barycentric x (rounded; the decision above is exact).
                let w = [
                    fast_orient(b, c, p).max(0.0),
                    fast_orient(c, a, p).max(0.0),
                    fast_orient(a, b, p).max(0.0),
                ];
                let sw = w[0] + w[1] + w[2];
                // Relative to corner 0, so that a triangle of constant x gives
                // exactly that x.
                let xs = if sw > 0.0 {
                    t.x[0] + (w[1] * (t.x[1] - t.x[0]) + w[2] * (t.x[2] - t.x[0])) / sw
                } else {
                    (t.x[0] + t.x[1] + t.x[2]) / 3.0
                };
                cross.push(((ci - c_lo) * nfy + bi, xs));
            }
        }
    }
    cross.sort_unstable_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
    cross
}

/// `orient2d` in plain floating point (for interpolation weights only).
#[inline]
fn fast_orient(a: Coord<f64>, b: Coord<f64>, p: Coord<f64>) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Adds one to the voxel of every fine sample in `a0..a1` (fine index `a` is in voxel `a / k`).
#[inline]
fn add_run(line: &mut [u32], k: usize, a0: usize, a1: usize) {
    if a0 >= a1 {
        return;
    }
    let (i0, i1) = (a0 / k, (a1 - 1) / k);
    if i0 == i1 {
        line[i0] += (a1 - a0) as u32;
        return;
    }
    line[i0] += (k * (i0 + 1) - a0) as u32;
    line[i1] += (a1 - k * i1) as u32;
    for c in &mut line[i0 + 1..i1] {
        *c += k as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_fill_voxels() {
        let mut line = vec![0u32; 4];
        add_run(&mut line, 4, 2, 13);
        assert_eq!(line, vec![2, 4, 4, 1]);
        add_run(&mut line, 4, 5, 6);
        assert_eq!(line, vec![2, 5, 4, 1]);
        add_run(&mut line, 4, 7, 7);
        assert_eq!(line, vec![2, 5, 4, 1]);
    }

    #[test]
    fn perturbed_edge_rule_is_consistent() {
        // Two triangles sharing the edge (0,0)-(1,1), on either side: every point of the
        // shared edge is claimed by exactly one of them.
        let c = |x: f64, y: f64| Coord { x, y };
        let t1 = [c(0.0, 0.0), c(1.0, 0.0), c(1.0, 1.0)];
        let t2 = [c(0.0, 0.0), c(1.0, 1.0), c(0.0, 1.0)];
        let inside = |t: &[Coord<f64>; 3], p| {
            left_of(t[0], t[1], p) && left_of(t[1], t[2], p) && left_of(t[2], t[0], p)
        };
        for s in [0.0, 0.25, 0.5, 0.75] {
            let p = c(s, s);
            assert_eq!(inside(&t1, p) as u8 + inside(&t2, p) as u8, 1, "{s}");
        }
        // the square's outer boundary is half-open: [0, 1) x [0, 1)
        assert!(inside(&t1, c(0.5, 0.0)) || inside(&t2, c(0.5, 0.0)));
        assert!(!(inside(&t1, c(0.5, 1.0)) || inside(&t2, c(0.5, 1.0))));
        assert!(inside(&t1, c(0.0, 0.5)) || inside(&t2, c(0.0, 0.5)));
        assert!(!(inside(&t1, c(1.0, 0.5)) || inside(&t2, c(1.0, 0.5))));
    }

    #[test]
    fn suggested_spacing_fits() {
        let m = crate::mesh::shapes::cube(1000.0);
        let e = MeshGrid::for_mesh(&m, [0.5; 3], 0.0).unwrap_err();
        let MeshPhantomError::TooLarge {
            suggested_spacing, ..
        } = e
        else {
            panic!("{e:?}")
        };
        let g = MeshGrid::for_mesh(&m, suggested_spacing, 0.0).unwrap();
        assert!(g.n_voxels() <= MAX_VOXELS);
        assert!(g.n_voxels() > MAX_VOXELS / 2, "{g:?}");
    }
}
