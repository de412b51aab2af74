//! The marching cubes engine: slabs of z-layers in parallel, two padded z-planes at a time,
//! one vertex per crossed grid edge.
//!
//! # Layout
//! The grid is padded by one plane of background on every side without copying the volume:
//! padded corner `(I, J, K)` is voxel `(I - 1, J - 1, K - 1)`, and corners outside the volume
//! are outside. A padded plane is a `W x H = (nx + 2) x (ny + 2)` byte array of 0/1 classes.
//! Cell layer `K` (0..=nz) lies between planes `K` and `K + 1`.
//!
//! # Vertex numbering (deterministic, independent of the slab partition)
//! Vertices are numbered plane by plane: the x-edges of plane `K` in scan order (J, then I),
//! then its y-edges, then the z-edges from plane `K` to `K + 1`; then plane `K + 1`. A slab of
//! layers `[K0, K1)` owns the xy-edges of planes `K0..K1` and the z-edges of layers `K0..K1`. It
//! numbers the xy-edges of plane `K1` (owned by the next slab, which numbers them first) the same
//! way, into ids flagged with [`FOREIGN`], which the assembly maps to the next slab's range.
//! Faces are emitted layer by layer, cells in scan order. So the output is the same for every
//! slab size and thread count.

use super::tables::CaseTable;
use super::{Space, SurfaceError};
use crate::mesh::TriMesh;
use nalgebra::{Matrix4, Point3, Vector4};
use rayon::prelude::*;

/// Flag of a vertex id that refers to the next slab's numbering.
const FOREIGN: u32 = 1 << 31;

/// Cell layers per slab (fixed, so that the partition never depends on the thread count; it
/// does not change the output in any case).
const SLAB_LAYERS: usize = 8;

/// Smallest fraction of a grid edge between a scalar-mode vertex and a grid corner (see
/// [`super::marching_cubes_scalar`]).
pub const T_MIN: f64 = 1e-3;

/// A scalar field sampled on the grid: inside/outside classes and crossing positions.
pub(crate) trait Field: Sync {
    /// Writes the class (1 inside, 0 outside) of voxels `base..base + out.len()` (one row).
    fn classify_row(&self, base: usize, out: &mut [u8]);
    /// Fraction of the way from voxel `a` to voxel `b` (linear indices, exactly one of them
    /// inside) where the surface crosses, in `[T_MIN, 1 - T_MIN]`.
    fn crossing(&self, a: usize, b: usize) -> f64;
    /// Distance, as a fraction of the edge, from an inside border voxel to the vertex on its
    /// edge to the padding outside the grid.
    fn pad_offset(&self) -> f64;
}

/// A binary mask: inside where the value is non-zero, crossings at edge midpoints.
pub(crate) struct MaskField<'a> {
    pub data: &'a [u8],
}

impl Field for MaskField<'_> {
    #[inline]
    fn classify_row(&self, base: usize, out: &mut [u8]) {
        let src = &self.data[base..base + out.len()];
        for (o, &v) in out.iter_mut().zip(src) {
            *o = (v != 0) as u8;
        }
    }

    #[inline]
    fn crossing(&self, _a: usize, _b: usize) -> f64 {
        0.5
    }

    #[inline]
    fn pad_offset(&self) -> f64 {
        0.5
    }
}

/// An intensity field: inside where `value > level` (or where the support is non-zero, when
/// given); crossings interpolated linearly where the two values straddle `level` (`va <= level
/// <= vb` or the reverse, so supports from an inclusive threshold `v >= level` interpolate too).
pub(crate) struct ScalarField<'a> {
    pub data: &'a [f32],
    pub support: Option<&'a [u8]>,
    pub level: f32,
}

impl Field for ScalarField<'_> {
    #[inline]
    fn classify_row(&self, base: usize, out: &mut [u8]) {
        match self.support {
            Some(s) => {
                let src = &s[base..base + out.len()];
                for (o, &v) in out.iter_mut().zip(src) {
                    *o = (v != 0) as u8;
                }
            }
            None => {
                let src = &self.data[base..base + out.len()];
                let level = self.level;
                for (o, &v) in out.iter_mut().zip(src) {
                    *o = (v > level) as u8;
                }
            }
        }
    }

    #[inline]
    fn crossing(&self, a: usize, b: usize) -> f64 {
        let (va, vb) = (self.data[a] as f64, self.data[b] as f64);
        let t = (self.level as f64 - va) / (vb - va);
        if (0.0..=1.0).contains(&t) {
            t.clamp(T_MIN, 1.0 - T_MIN)
        } else {
            // The values do not straddle `level` (the support disagrees with the intensity on
            // this edge), or they are not finite: the midpoint.
            0.5
        }
    }

    #[inline]
    fn pad_offset(&self) -> f64 {
        T_MIN
    }
}

/// Per-thread scratch buffers for one slab.
struct Scratch {
    cls_a: Vec<u8>,
    cls_b: Vec<u8>,
    span_a: Vec<(u32, u32)>,
    span_b: Vec<(u32, u32)>,
    xa: Vec<u32>,
    ya: Vec<u32>,
    xb: Vec<u32>,
    yb: Vec<u32>,
    z: Vec<u32>,
    foreign_positions: Vec<Point3<f64>>,
}

impl Scratch {
    fn new(w: usize, h: usize) -> Scratch {
        Scratch {
            cls_a: vec![0; w * h + SLACK],
            cls_b: vec![0; w * h + SLACK],
            span_a: vec![EMPTY_SPAN; h],
            span_b: vec![EMPTY_SPAN; h],
            xa: vec![0; w * h],
            ya: vec![0; w * h],
            xb: vec![0; w * h],
            yb: vec![0; w * h],
            z: vec![0; w * h],
            foreign_positions: Vec::new(),
        }
    }
}

/// Zero bytes after a class plane, so that 8-byte words can be read at any column.
const SLACK: usize = 16;

/// The 8 classes at `p..p + 8` as a little-endian word (byte `l` = column `p + l`).
#[inline(always)]
fn word(buf: &[u8], p: usize) -> u64 {
    let b: [u8; 8] = buf[p..p + 8].try_into().expect("8 bytes");
    u64::from_le_bytes(b)
}

/// Calls `f(i)` in increasing order for every `i` in `lo..=hi` whose byte in `diff(i0)` (the
/// word for columns `i0..i0 + 8`) is non-zero: skips 8 columns at a time where nothing changes.
#[inline(always)]
fn for_each_set(lo: usize, hi: usize, diff: impl Fn(usize) -> u64, mut f: impl FnMut(usize)) {
    let mut i0 = lo;
    while i0 <= hi {
        let mut d = diff(i0);
        let n = hi + 1 - i0;
        if n < 8 {
            d &= (1u64 << (8 * n)) - 1;
        }
        while d != 0 {
            let lane = (d.trailing_zeros() / 8) as usize;
            f(i0 + lane);
            d &= !(0xFFu64 << (8 * lane));
        }
        i0 += 8;
    }
}

/// First and last index of a non-zero byte, by words.
fn nonzero_span(row: &[u8]) -> Option<(usize, usize)> {
    let mut chunks = row.chunks_exact(8);
    let mut first = None;
    for (c, ch) in chunks.by_ref().enumerate() {
        let w = u64::from_le_bytes(ch.try_into().expect("8 bytes"));
        if w != 0 {
            first = Some(8 * c + (w.trailing_zeros() / 8) as usize);
            break;
        }
    }
    let first = match first {
        Some(f) => f,
        None => {
            row.len() - chunks.remainder().len()
                + chunks.remainder().iter().position(|&b| b != 0)?
        }
    };
    let last = row.iter().rposition(|&b| b != 0).unwrap_or(first);
    Some((first, last))
}

/// `(first, last)` padded column of the inside voxels of a row; empty when `first > last`.
const EMPTY_SPAN: (u32, u32) = (u32::MAX, 0);

/// Union of spans.
#[inline]
fn span_union(a: (u32, u32), b: (u32, u32)) -> (u32, u32) {
    (a.0.min(b.0), a.1.max(b.1))
}

/// The output of one slab, with slab-local (and [`FOREIGN`]) vertex ids.
struct SlabOut {
    positions: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
}

/// Grid geometry shared by the slab workers.
struct Grid<'a, F: Field> {
    field: &'a F,
    nx: usize,
    ny: usize,
    nz: usize,
    w: usize,
    /// Index space -> output space (world, then LPS if asked).
    m: Matrix4<f64>,
    /// Reverse the winding (the map mirrors).
    flip: bool,
    /// The case table conjugated to this grid's axes.
    table: CaseTable,
}

impl<F: Field> Grid<'_, F> {
    #[inline]
    fn lin(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.nx * (j + self.ny * k)
    }

    #[inline]
    fn point(&self, x: f64, y: f64, z: f64) -> Point3<f64> {
        let p = self.m * Vector4::new(x, y, z, 1.0);
        Point3::new(p.x, p.y, p.z)
    }

    /// Classifies padded plane `k` into `cls` and the row spans.
    fn classify_plane(&self, k: usize, cls: &mut [u8], spans: &mut [(u32, u32)]) {
        let (nx, ny, w) = (self.nx, self.ny, self.w);
        if k == 0 || k == self.nz + 1 {
            cls.fill(0);
            spans.fill(EMPTY_SPAN);
            return;
        }
        spans[0] = EMPTY_SPAN;
        spans[ny + 1] = EMPTY_SPAN;
        for jj in 1..=ny {
            let row = &mut cls[jj * w + 1..jj * w + 1 + nx];
            self.field.classify_row(self.lin(0, jj - 1, k - 1), row);
            spans[jj] = match nonzero_span(row) {
                Some((first, last)) => (first as u32 + 1, last as u32 + 1),
                None => EMPTY_SPAN,
            };
        }
    }

    /// Numbers the crossed x- and y-edges of padded plane `k`, appending their positions.
    /// Ids are `base + index in positions`.
    #[allow(clippy::too_many_arguments)]
    fn number_plane(
        &self,
        k: usize,
        cls: &[u8],
        spans: &[(u32, u32)],
        ids_x: &mut [u32],
        ids_y: &mut [u32],
        positions: &mut Vec<Point3<f64>>,
        base: u32,
    ) {
        let (nx, ny, nz, w) = (self.nx, self.ny, self.nz, self.w);
        if k == 0 || k == nz + 1 {
            // Padding planes have no inside voxel, hence no crossed x- or y-edge.
            return;
        }
        let zc = k as f64 - 1.0;
        // x-edges: between padded columns ii and ii + 1 of row jj.
        for (jj, &(lo, hi)) in spans.iter().enumerate().take(ny + 1).skip(1) {
            if lo > hi {
                continue;
            }
            let row = jj * w;
            let diff = |i: usize| word(cls, row + i) ^ word(cls, row + i + 1);
            for_each_set(lo as usize - 1, hi as usize, diff, |ii| {
                ids_x[row + ii] = base + positions.len() as u32;
                let t = if ii == 0 {
                    1.0 - self.field.pad_offset()
                } else if ii == nx {
                    self.field.pad_offset()
                } else {
                    let a = self.lin(ii - 1, jj - 1, k - 1);
                    self.field.crossing(a, a + 1)
                };
                positions.push(self.point(ii as f64 - 1.0 + t, jj as f64 - 1.0, zc));
            });
        }
        // y-edges: between rows jj and jj + 1.
        for jj in 0..=ny {
            let (lo, hi) = span_union(spans[jj], spans[jj + 1]);
            if lo > hi {
                continue;
            }
            let row = jj * w;
            let diff = |i: usize| word(cls, row + i) ^ word(cls, row + w + i);
            for_each_set(lo as usize, hi as usize, diff, |ii| {
                ids_y[row + ii] = base + positions.len() as u32;
                let t = if jj == 0 {
                    1.0 - self.field.pad_offset()
                } else if jj == ny {
                    self.field.pad_offset()
                } else {
                    let a = self.lin(ii - 1, jj - 1, k - 1);
                    self.field.crossing(a, a + nx)
                };
                positions.push(self.point(ii as f64 - 1.0, jj as f64 - 1.0 + t, zc));
            });
        }
    }

    /// Numbers the crossed z-edges between padded planes `k` and `k + 1`.
    #[allow(clippy::too_many_arguments)]
    fn number_z(
        &self,
        k: usize,
        cls_a: &[u8],
        span_a: &[(u32, u32)],
        cls_b: &[u8],
        span_b: &[(u32, u32)],
        ids_z: &mut [u32],
        positions: &mut Vec<Point3<f64>>,
    ) {
        let (nx, ny, nz, w) = (self.nx, self.ny, self.nz, self.w);
        let plane = nx * ny;
        for jj in 1..=ny {
            let (lo, hi) = span_union(span_a[jj], span_b[jj]);
            if lo > hi {
                continue;
            }
            let row = jj * w;
            let diff = |i: usize| word(cls_a, row + i) ^ word(cls_b, row + i);
            for_each_set(lo as usize, hi as usize, diff, |ii| {
                ids_z[row + ii] = positions.len() as u32;
                let t = if k == 0 {
                    1.0 - self.field.pad_offset()
                } else if k == nz {
                    self.field.pad_offset()
                } else {
                    let a = self.lin(ii - 1, jj - 1, k - 1);
                    self.field.crossing(a, a + plane)
                };
                positions.push(self.point(ii as f64 - 1.0, jj as f64 - 1.0, k as f64 - 1.0 + t));
            });
        }
    }

    /// Marches the cells of layers `k0..k1`.
    fn slab(&self, k0: usize, k1: usize, s: &mut Scratch) -> SlabOut {
        let (ny, w) = (self.ny, self.w);
        let mut positions = Vec::new();
        let mut faces: Vec<[u32; 3]> = Vec::new();
        self.classify_plane(k0, &mut s.cls_a, &mut s.span_a);
        self.number_plane(
            k0,
            &s.cls_a,
            &s.span_a,
            &mut s.xa,
            &mut s.ya,
            &mut positions,
            0,
        );
        for k in k0..k1 {
            self.classify_plane(k + 1, &mut s.cls_b, &mut s.span_b);
            self.number_z(
                k,
                &s.cls_a,
                &s.span_a,
                &s.cls_b,
                &s.span_b,
                &mut s.z,
                &mut positions,
            );
            if k + 1 < k1 {
                self.number_plane(
                    k + 1,
                    &s.cls_b,
                    &s.span_b,
                    &mut s.xb,
                    &mut s.yb,
                    &mut positions,
                    0,
                );
            } else {
                s.foreign_positions.clear();
                self.number_plane(
                    k + 1,
                    &s.cls_b,
                    &s.span_b,
                    &mut s.xb,
                    &mut s.yb,
                    &mut s.foreign_positions,
                    FOREIGN,
                );
            }
            // Cells of layer k.
            let (a, b) = (&s.cls_a, &s.cls_b);
            let ids = [&s.xa, &s.xb, &s.ya, &s.yb, &s.z];
            for jj in 0..=ny {
                let (lo, hi) = span_union(
                    span_union(s.span_a[jj], s.span_a[jj + 1]),
                    span_union(s.span_b[jj], s.span_b[jj + 1]),
                );
                if lo > hi {
                    continue;
                }
                let row = jj * w;
                // A cell is trivial when its 8 corners agree; test 8 cells per word.
                let diff = |i: usize| {
                    let p = row + i;
                    let c = word(a, p);
                    (c ^ word(a, p + 1))
                        | (c ^ word(a, p + w))
                        | (c ^ word(a, p + w + 1))
                        | (c ^ word(b, p))
                        | (c ^ word(b, p + 1))
                        | (c ^ word(b, p + w))
                        | (c ^ word(b, p + w + 1))
                };
                for_each_set(lo as usize - 1, hi as usize, diff, |ii| {
                    let p = row + ii;
                    let case = (a[p] as usize)
                        | (a[p + 1] as usize) << 1
                        | (a[p + w] as usize) << 2
                        | (a[p + w + 1] as usize) << 3
                        | (b[p] as usize) << 4
                        | (b[p + 1] as usize) << 5
                        | (b[p + w] as usize) << 6
                        | (b[p + w + 1] as usize) << 7;
                    let id = |e: u8| -> u32 {
                        let (arr, dx, dy) = EDGE_LOOKUP[e as usize];
                        ids[arr as usize][p + dx as usize + dy as usize * w]
                    };
                    let n = self.table.count[case] as usize;
                    for t in &self.table.tris[case][..n] {
                        let (v0, v1, v2) = (id(t[0]), id(t[1]), id(t[2]));
                        faces.push(if self.flip {
                            [v0, v2, v1]
                        } else {
                            [v0, v1, v2]
                        });
                    }
                });
            }
            std::mem::swap(&mut s.cls_a, &mut s.cls_b);
            std::mem::swap(&mut s.span_a, &mut s.span_b);
            std::mem::swap(&mut s.xa, &mut s.xb);
            std::mem::swap(&mut s.ya, &mut s.yb);
        }
        SlabOut { positions, faces }
    }
}

/// For each cube edge: the id array that holds it (0 xa, 1 xb, 2 ya, 3 yb, 4 z: `a`/`b` = lower /
/// upper plane of the layer) and the (x, y) offset of its lower corner from the cell's.
const EDGE_LOOKUP: [(u8, u8, u8); 12] = [
    (0, 0, 0),
    (0, 0, 1),
    (1, 0, 0),
    (1, 0, 1),
    (2, 0, 0),
    (2, 1, 0),
    (3, 0, 0),
    (3, 1, 0),
    (4, 0, 0),
    (4, 1, 0),
    (4, 0, 1),
    (4, 1, 1),
];

/// The signed permutation closest to the affine's linear part: voxel axis `d` runs mostly along
/// world axis `perm[d]`, backwards when `flip[d]`. Identity when the axes are too oblique to
/// assign (two voxel axes closest to the same world axis).
fn world_axes(voxel_to_world: &Matrix4<f64>) -> ([usize; 3], [bool; 3]) {
    let mut perm = [0usize; 3];
    let mut flip = [false; 3];
    for d in 0..3 {
        let col = voxel_to_world.fixed_view::<3, 1>(0, d);
        let w = (0..3)
            .max_by(|&a, &b| col[a].abs().total_cmp(&col[b].abs()).then(b.cmp(&a)))
            .unwrap_or(d);
        perm[d] = w;
        flip[d] = col[w] < 0.0;
    }
    if perm[0] == perm[1] || perm[1] == perm[2] || perm[0] == perm[2] {
        return ([0, 1, 2], [false; 3]);
    }
    (perm, flip)
}

/// Marches `field` on a `dims` grid and maps the vertices through `voxel_to_world` (then to
/// LPS if asked). See [`super`] for the guarantees.
pub(crate) fn march<F: Field>(
    field: &F,
    dims: [usize; 3],
    voxel_to_world: &Matrix4<f64>,
    space: Space,
) -> Result<TriMesh, SurfaceError> {
    let [nx, ny, nz] = dims;
    if nx == 0 || ny == 0 || nz == 0 {
        return Ok(TriMesh::default());
    }
    let m = match space {
        Space::Ras => *voxel_to_world,
        Space::Lps => Matrix4::from_diagonal(&Vector4::new(-1.0, -1.0, 1.0, 1.0)) * voxel_to_world,
    };
    let flip = m.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    let (perm, axis_flip) = world_axes(voxel_to_world);
    let grid = Grid {
        table: CaseTable::conjugated(perm, axis_flip),
        field,
        nx,
        ny,
        nz,
        w: nx + 2,
        m,
        flip,
    };
    let h = ny + 2;
    let layers = nz + 1;
    let slabs: Vec<(usize, usize)> = (0..layers)
        .step_by(SLAB_LAYERS)
        .map(|k0| (k0, (k0 + SLAB_LAYERS).min(layers)))
        .collect();
    let outs: Vec<SlabOut> = slabs
        .par_iter()
        .map_init(
            || Scratch::new(nx + 2, h),
            |s, &(k0, k1)| grid.slab(k0, k1, s),
        )
        .collect();
    let mut offsets = Vec::with_capacity(outs.len() + 1);
    let mut total = 0usize;
    for o in &outs {
        offsets.push(total);
        total += o.positions.len();
    }
    offsets.push(total);
    if total >= FOREIGN as usize {
        return Err(SurfaceError::TooManyVertices(total));
    }
    let n_faces: usize = outs.iter().map(|o| o.faces.len()).sum();
    let mut positions = Vec::with_capacity(total);
    let mut faces = Vec::with_capacity(n_faces);
    for (s, o) in outs.iter().enumerate() {
        positions.extend_from_slice(&o.positions);
        let (own, next) = (offsets[s] as u32, offsets[s + 1] as u32);
        faces.extend(o.faces.iter().map(|t| {
            t.map(|v| {
                if v & FOREIGN != 0 {
                    next + (v & !FOREIGN)
                } else {
                    own + v
                }
            })
        }));
    }
    Ok(TriMesh::from_parts_unchecked(positions, faces))
}
