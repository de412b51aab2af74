//! Decimation: quadric error metric edge collapse that keeps a closed surface closed, manifold
//! and free of self-intersections.
//!
//! What it computes: [`decimate`] collapses edges of a closed, manifold, consistently oriented
//! mesh, cheapest first, until the face count reaches the target ([`DecimateParams::ratio`] or
//! [`DecimateParams::target_faces`]) or no edge can be collapsed within the error bound
//! ([`DecimateParams::max_error_mm`]). The vertex and face arrays are compacted at the end
//! (surviving vertices and faces keep their relative order).
//!
//! # Method
//! - Cost and placement: Garland and Heckbert's quadric error metric (SIGGRAPH 1997) with
//!   area-weighted face planes. The new vertex minimises the summed quadric of the edge's end
//!   points; with volume preservation on (the default) the minimum is taken on the plane of
//!   positions that keep the volume enclosed by the faces around the collapse unchanged
//!   (Lindstrom and Turk, "Fast and memory efficient polygonal simplification", 1998): the
//!   enclosed volume changes by a linear function of the new position, so the constrained
//!   minimum solves the 2x2 normal equations on that plane. The solves are regularised towards
//!   the edge midpoint (weight 1e-7 of the quadric's trace), so flat directions get the
//!   position nearest to it; a solution further than two edge lengths from the midpoint falls
//!   back to the best of the end points and the midpoint (projected onto the volume plane).
//! - Order: a 4-ary heap (`dary_heap`: four children share a cache line) of candidate
//!   collapses with lazy invalidation: every vertex has a version stamp, bumped when its
//!   quadric, position or neighbourhood changes, and a candidate whose stamp (the sum of its
//!   end points') is stale is skipped; when the heap holds more than two entries per live
//!   edge, the stale ones are dropped in one linear pass (the candidates are totally ordered,
//!   so this does not change the pop order). Candidates enter the heap with a cheap lower
//!   bound of their cost (the quadric's minimum without the volume plane: no reads of the
//!   faces around the edge); a popped candidate is evaluated exactly, and when its cost is
//!   higher than its key (always, for a bound; or its neighbourhood moved) it goes back into
//!   the heap with that cost, so collapses still happen in the order of their exact costs.
//!   Costs are ordered as `f32` (exact costs rounded up, bounds down), ties broken by the
//!   edge's vertex indices, so the result does not
//!   depend on the thread count (only the initial costs are computed in parallel) or on hash
//!   order.
//! - Checks, per collapse: the link condition (the two end points share exactly the two
//!   vertices opposite the edge, each of valence 4 or more), so the result stays a closed
//!   2-manifold; no face around the collapse turns by more than 90 degrees or becomes
//!   degenerate; no face around the collapse intersects another face (exact predicates of
//!   [`crate::mesh::intersect::triangles_intersect`] against the faces that a dynamic uniform
//!   grid lists near the collapse, those whose boxes overlap a moved face's box); with
//!   `max_error_mm`, both directions of the distance: the new vertex and sample points of the
//!   new faces (centroids, spoke midpoints) lie within `max_error_mm` of the input surface (an
//!   exact nearest-triangle query on a BVH of the input), and every input vertex and input
//!   face centroid that the faces around the collapse carry lies within `max_error_mm` of a
//!   new face (exact point-triangle distances). The input's points are tracked as in Garland
//!   and Heckbert's tracked variant: each removed or moved one is attached to its nearest new
//!   face and re-attached at every later collapse around that face, so the bound holds for
//!   all of them, not only for the points a collapse creates.
//!
//! The Hausdorff and mean distances between the result and the input are measured by
//! [`distance_to_input`] (the report of `medsurf decimate` and of the pipeline stage).

use super::intersect::{boxes_overlap, corners, tri_box, triangles_intersect};
use super::{Topology, TriMesh, signed_volume, triangle_cross};
use crate::metrics::NearestTriangle;
use dary_heap::QuaternaryHeap;
use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;
use std::cmp::Ordering;
use std::collections::HashMap;

/// The grid's cell map: a fixed-seed fast hash (only looked up, never iterated).
type CellMap = HashMap<[i64; 3], Vec<Entry>, foldhash::fast::FixedState>;

/// A face listed in a grid cell, with its bounding box rounded outward to `f32` (a prefilter
/// read from the cell's own memory; the exact box and test follow).
#[derive(Debug, Clone, Copy)]
struct Entry {
    face: u32,
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Entry {
    fn new(face: u32, b: &Aabb) -> Entry {
        let down = |x: f64| (x - (x.abs() * 1e-6 + 1e-30)) as f32;
        let up = |x: f64| (x + (x.abs() * 1e-6 + 1e-30)) as f32;
        Entry {
            face,
            lo: [down(b.0.x), down(b.0.y), down(b.0.z)],
            hi: [up(b.1.x), up(b.1.y), up(b.1.z)],
        }
    }

    /// False only when the boxes are certainly apart (`b` as made by [`Entry::new`]: both
    /// rounded outward).
    #[inline]
    fn may_overlap(&self, b: &Entry) -> bool {
        self.lo[0] <= b.hi[0]
            && b.lo[0] <= self.hi[0]
            && self.lo[1] <= b.hi[1]
            && b.lo[1] <= self.hi[1]
            && self.lo[2] <= b.hi[2]
            && b.lo[2] <= self.hi[2]
    }
}

/// Errors of [`decimate`]: inputs and parameters it cannot work with.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DecimateError {
    /// The input has boundary edges (holes).
    #[error(
        "the mesh is not closed ({0} boundary edges); decimation needs a closed surface \
         (fill the holes first, e.g. extract the surface from a volume with medsurf extract)"
    )]
    NotClosed(usize),
    /// The input has non-manifold edges or vertices.
    #[error(
        "the mesh is not manifold ({edges} non-manifold edges, {vertices} non-manifold \
         vertices); decimation needs a 2-manifold surface"
    )]
    NotManifold { edges: usize, vertices: usize },
    /// Neighbouring faces are wound in opposite directions.
    #[error(
        "the mesh is not consistently oriented ({0} edges traversed the same way by both \
         faces); decimation needs outward-wound faces"
    )]
    NotOriented(usize),
    /// `ratio` outside (0, 1].
    #[error("ratio must be in (0, 1] (the fraction of faces to keep, 0.1 keeps 10 %), not {0}")]
    BadRatio(f64),
    /// `target_faces` is 0.
    #[error("target_faces must be at least 1 (the number of faces to keep)")]
    ZeroTarget,
    /// Both `ratio` and `target_faces`.
    #[error("give either ratio or target_faces, not both")]
    TwoTargets,
    /// Neither a target nor an error bound.
    #[error(
        "give ratio, target_faces or max_error_mm: decimation needs a target or an error bound"
    )]
    NoTarget,
    /// `max_error_mm` not a positive finite number.
    #[error("max_error_mm must be a finite number > 0 (a distance in mm), not {0}")]
    BadMaxError(f64),
}

/// Parameters of [`decimate`]. At least one of `ratio`, `target_faces`, `max_error_mm`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DecimateParams {
    /// Fraction of the faces to keep, in (0, 1]: 0.1 keeps 10 %.
    pub ratio: Option<f64>,
    /// Number of faces to keep (instead of `ratio`).
    pub target_faces: Option<usize>,
    /// Largest allowed distance, in mm, between the result and the input; collapses beyond it
    /// are refused. Every input vertex and input face centroid stays within it of the result
    /// (exact, tracked through the collapses), and the new vertices and new faces (sampled at
    /// their centroids and spoke midpoints) within it of the input. Alone (no ratio or
    /// target), decimation goes on while collapses stay within the bound.
    pub max_error_mm: Option<f64>,
    /// Keep the enclosed volume: place each new vertex on the plane of positions that leave the
    /// volume around the collapse unchanged (default true).
    pub preserve_volume: bool,
}

impl Default for DecimateParams {
    fn default() -> Self {
        DecimateParams {
            ratio: None,
            target_faces: None,
            max_error_mm: None,
            preserve_volume: true,
        }
    }
}

impl DecimateParams {
    /// Checks the parameters (not the mesh).
    pub fn validate(&self) -> Result<(), DecimateError> {
        if self.ratio.is_some() && self.target_faces.is_some() {
            return Err(DecimateError::TwoTargets);
        }
        if let Some(r) = self.ratio
            && !(r.is_finite() && r > 0.0 && r <= 1.0)
        {
            return Err(DecimateError::BadRatio(r));
        }
        if self.target_faces == Some(0) {
            return Err(DecimateError::ZeroTarget);
        }
        if let Some(e) = self.max_error_mm
            && !(e.is_finite() && e > 0.0)
        {
            return Err(DecimateError::BadMaxError(e));
        }
        if self.ratio.is_none() && self.target_faces.is_none() && self.max_error_mm.is_none() {
            return Err(DecimateError::NoTarget);
        }
        Ok(())
    }

    /// The face count to stop at for an input of `n_faces` faces (0: only the error bound).
    pub fn target_for(&self, n_faces: usize) -> usize {
        match (self.ratio, self.target_faces) {
            (Some(r), _) => ((n_faces as f64 * r).round() as usize).max(1),
            (_, Some(t)) => t,
            _ => 0,
        }
    }
}

/// What [`decimate`] did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DecimateReport {
    pub faces_before: usize,
    pub faces_after: usize,
    pub vertices_before: usize,
    pub vertices_after: usize,
    /// The face count decimation aimed at (0: only the error bound).
    pub target_faces: usize,
    pub collapses: usize,
    /// Candidates refused by the link condition (the result would not be a manifold).
    pub refused_link: usize,
    /// Candidates refused because a face would flip or degenerate.
    pub refused_flip: usize,
    /// Candidates refused because a face would intersect another.
    pub refused_intersection: usize,
    /// Candidates refused by `max_error_mm`.
    pub refused_error: usize,
    pub volume_before: f64,
    pub volume_after: f64,
    /// `(volume_after - volume_before) / |volume_before|`.
    pub volume_change: f64,
}

/// A symmetric quadric `x^T A x + 2 b.x + c`, stored as the 10 distinct entries.
#[derive(Debug, Clone, Copy, Default)]
struct Quadric {
    a: [f64; 6], // xx, xy, xz, yy, yz, zz
    b: [f64; 3],
    c: f64,
}

impl Quadric {
    /// `w (n.x + d)^2`.
    fn plane(n: &Vector3<f64>, d: f64, w: f64) -> Quadric {
        Quadric {
            a: [
                w * n.x * n.x,
                w * n.x * n.y,
                w * n.x * n.z,
                w * n.y * n.y,
                w * n.y * n.z,
                w * n.z * n.z,
            ],
            b: [w * d * n.x, w * d * n.y, w * d * n.z],
            c: w * d * d,
        }
    }

    fn add(&self, o: &Quadric) -> Quadric {
        let mut r = *self;
        for i in 0..6 {
            r.a[i] += o.a[i];
        }
        for i in 0..3 {
            r.b[i] += o.b[i];
        }
        r.c += o.c;
        r
    }

    fn matrix(&self) -> Matrix3<f64> {
        let a = &self.a;
        Matrix3::new(a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5])
    }

    fn eval(&self, p: &Point3<f64>) -> f64 {
        let v = p.coords;
        let av = self.matrix() * v;
        (v.dot(&av) + 2.0 * Vector3::from(self.b).dot(&v) + self.c).max(0.0)
    }
}

/// A candidate collapse in the heap: cheapest first, ties by vertex indices. 16 bytes, so
/// that the heap's sift stays within fewer cache lines: the cost is kept as `f32`, and one
/// stamp, `stamp[a] + stamp[b]`, stands for both (stamps only grow, so the sum is unchanged
/// exactly when both are). Packed into one `u128` (cost in `f32` total order, a, b, stamps),
/// so that a comparison is one integer comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cand {
    key: u128,
}

impl Cand {
    fn new(cost: f32, stamps: u32, a: u32, b: u32) -> Cand {
        let bits = cost.to_bits();
        // The unsigned order of these bits is `f32::total_cmp`'s order.
        let ord = bits ^ if bits >> 31 == 1 { u32::MAX } else { 1 << 31 };
        Cand {
            key: (ord as u128) << 96 | (a as u128) << 64 | (b as u128) << 32 | stamps as u128,
        }
    }

    fn cost(&self) -> f32 {
        let ord = (self.key >> 96) as u32;
        f32::from_bits(if ord >> 31 == 1 {
            ord ^ (1 << 31)
        } else {
            !ord
        })
    }

    fn a(&self) -> u32 {
        (self.key >> 64) as u32
    }

    fn b(&self) -> u32 {
        (self.key >> 32) as u32
    }

    fn stamps(&self) -> u32 {
        self.key as u32
    }

    fn with_cost(&self, cost: f32) -> Cand {
        Cand::new(cost, self.stamps(), self.a(), self.b())
    }
}

/// `x` as `f32`, rounded up (costs are >= 0).
fn cost32(x: f64) -> f32 {
    let c = x as f32;
    if (c as f64) < x { c.next_up() } else { c }
}

/// `x` as `f32`, rounded down, at least 0.
fn cost32_down(x: f64) -> f32 {
    let c = x.max(0.0) as f32;
    if (c as f64) > x {
        c.next_down().max(0.0)
    } else {
        c
    }
}

impl PartialOrd for Cand {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Cand {
    fn cmp(&self, o: &Self) -> Ordering {
        // Reversed: the heap is a max-heap.
        o.key.cmp(&self.key)
    }
}

/// A dynamic uniform grid of face bounding boxes (cells listed in a hash map; only looked up,
/// never iterated, so hash order cannot reach the result).
struct DynGrid {
    lo: Point3<f64>,
    cell: f64,
    cells: CellMap,
}

type Aabb = (Point3<f64>, Point3<f64>);

impl DynGrid {
    /// The grid of the live faces (`alive[f]`) of `faces` at `pos`, cells of size `cell`.
    fn build(pos: &[Point3<f64>], faces: &[[u32; 3]], alive: &[bool], cell: f64) -> DynGrid {
        let boxes: Vec<Option<Aabb>> = faces
            .par_iter()
            .zip(alive)
            .map(|(t, &a)| a.then(|| tri_box(&corners(pos, *t))))
            .collect();
        let lo = boxes
            .iter()
            .flatten()
            .fold(Point3::new(f64::MAX, f64::MAX, f64::MAX), |l, b| {
                l.inf(&b.0)
            });
        let mut grid = DynGrid {
            lo,
            cell,
            cells: CellMap::default(),
        };
        for (f, b) in boxes.iter().enumerate() {
            if let Some(b) = b {
                grid.insert(f as u32, b);
            }
        }
        grid
    }

    fn key(&self, p: &Point3<f64>) -> [i64; 3] {
        let r = (p - self.lo) / self.cell;
        [r.x.floor() as i64, r.y.floor() as i64, r.z.floor() as i64]
    }

    /// The cell range `[lo, hi]` (inclusive) a box touches.
    fn range(&self, b: &Aabb) -> ([i64; 3], [i64; 3]) {
        (self.key(&b.0), self.key(&b.1))
    }

    fn insert(&mut self, face: u32, b: &Aabb) {
        let e = Entry::new(face, b);
        let (ka, kb) = self.range(b);
        for x in ka[0]..=kb[0] {
            for y in ka[1]..=kb[1] {
                for z in ka[2]..=kb[2] {
                    self.cells.entry([x, y, z]).or_default().push(e);
                }
            }
        }
    }

    fn remove(&mut self, face: u32, b: &Aabb) {
        let (ka, kb) = self.range(b);
        for x in ka[0]..=kb[0] {
            for y in ka[1]..=kb[1] {
                for z in ka[2]..=kb[2] {
                    if let Some(list) = self.cells.get_mut(&[x, y, z])
                        && let Some(i) = list.iter().position(|e| e.face == face)
                    {
                        list.swap_remove(i);
                    }
                }
            }
        }
    }

    /// Face `face` moved from box `old` to box `new`: its entries are rewritten in the cells
    /// both boxes touch, removed from the cells only `old` touches and added to those only
    /// `new` touches.
    fn update(&mut self, face: u32, old: &Aabb, new: &Aabb) {
        let (oa, ob) = self.range(old);
        let (na, nb) = self.range(new);
        if (oa, ob) != (na, nb) {
            self.remove(face, old);
            self.insert(face, new);
            return;
        }
        let e = Entry::new(face, new);
        for x in oa[0]..=ob[0] {
            for y in oa[1]..=ob[1] {
                for z in oa[2]..=ob[2] {
                    if let Some(list) = self.cells.get_mut(&[x, y, z])
                        && let Some(slot) = list.iter_mut().find(|s| s.face == face)
                    {
                        *slot = e;
                    }
                }
            }
        }
    }
}

/// A face around a collapse: its id, its corners' ids and positions after the collapse.
type MovedFace = (u32, [u32; 3], [Point3<f64>; 3]);

/// Why a candidate was refused.
enum Refusal {
    Link,
    Flip,
    Intersection,
    Error,
}

/// The heap is purged of stale candidates when it holds more than this many entries per live
/// edge (a closed mesh has 3/2 edges per face). Purging keeps the pop order: candidates are
/// totally ordered, so the heap pops the same sequence whatever its layout.
const PURGE: usize = 2;

/// Grid cell size in (current) mean edge lengths: the faces near a collapse are gathered from
/// about 2 x 2 x 2 cells of a few dozen faces each.
const CELL: f64 = 3.0;

/// Tikhonov weight of the placement solves, relative to the trace of the quadric: directions
/// in which the quadric is (nearly) flat get the solution closest to the edge midpoint.
const REGULARISATION: f64 = 1e-7;

/// The minimiser of `x^T A x + 2 g.x`, regularised towards `x = 0` (the edge midpoint).
fn solve_regularised(a: &Matrix3<f64>, g: &Vector3<f64>) -> Option<Vector3<f64>> {
    let lambda = REGULARISATION * a.trace() + f64::MIN_POSITIVE;
    (a + Matrix3::identity() * lambda)
        .try_inverse()
        .map(|inv| -(inv * g))
}

/// The minimiser of `x^T A x + 2 g.x` on the plane `n.x = d`: `x = x0 + T y` with `x0` the
/// plane's point nearest to 0 and `T` an orthonormal basis of the plane, `y` from the 2x2
/// normal equations (regularised as in [`solve_regularised`]).
fn solve_on_plane(
    a: &Matrix3<f64>,
    g: &Vector3<f64>,
    n: &Vector3<f64>,
    d: f64,
) -> Option<Vector3<f64>> {
    let nn = n.norm_squared();
    let x0 = n * (d / nn);
    let u = n / nn.sqrt();
    let helper = if u.x.abs() < 0.6 {
        Vector3::x()
    } else if u.y.abs() < 0.6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let t1 = u.cross(&helper).normalize();
    let t2 = u.cross(&t1);
    let (at1, at2) = (a * t1, a * t2);
    let lambda = REGULARISATION * a.trace() + f64::MIN_POSITIVE;
    let (m11, m12, m22) = (t1.dot(&at1) + lambda, t1.dot(&at2), t2.dot(&at2) + lambda);
    let r = a * x0 + g;
    let (r1, r2) = (-t1.dot(&r), -t2.dot(&r));
    let det = m11 * m22 - m12 * m12;
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    let y1 = (m22 * r1 - m12 * r2) / det;
    let y2 = (m11 * r2 - m12 * r1) / det;
    Some(x0 + t1 * y1 + t2 * y2)
}

/// No point in a tracker list.
const NONE: u32 = u32::MAX;

/// The input's points that `max_error_mm` keeps within the bound of the result: every input
/// vertex (point `v`) and every input face's centroid (point `n_vertices + f`). A point is
/// "untracked" while its vertex or face is still unchanged in the result (distance 0); the
/// first collapse that moves it attaches it to the nearest new face, and every later collapse
/// around that face re-attaches it to the nearest face of the new fan, after checking that it
/// is within the bound of it (so the distance from every tracked point to the result never
/// exceeds the bound: the faces outside a collapse's fan do not move). The lists are singly
/// linked through `next`, headed per face.
struct Tracker {
    pts: Vec<Point3<f64>>,
    n_vertices: usize,
    head: Vec<u32>,
    next: Vec<u32>,
    vert_untracked: Vec<bool>,
    face_untracked: Vec<bool>,
    /// Scratch of the last check: the faces around the collapse, the points gathered from
    /// them and the index (into the moved faces) of each one's nearest new face.
    fan: Vec<u32>,
    pool: Vec<u32>,
    pool_pos: Vec<Point3<f64>>,
    nearest: Vec<u32>,
    boxes: Vec<Aabb>,
}

impl Tracker {
    fn new(mesh: &TriMesh) -> Tracker {
        let nv = mesh.n_vertices();
        let nf = mesh.n_faces();
        let mut pts = mesh.positions().to_vec();
        pts.extend((0..nf).map(|f| {
            let [a, b, c] = mesh.triangle(f);
            Point3::from((a.coords + b.coords + c.coords) / 3.0)
        }));
        Tracker {
            next: vec![NONE; pts.len()],
            pts,
            n_vertices: nv,
            head: vec![NONE; nf],
            vert_untracked: vec![true; nv],
            face_untracked: vec![true; nf],
            fan: Vec::new(),
            pool: Vec::new(),
            pool_pos: Vec::new(),
            nearest: Vec::new(),
            boxes: Vec::new(),
        }
    }

    /// The faces around the collapse of (a, b) and the points they track, into the scratch.
    fn gather(&mut self, vf: &[Vec<u32>], faces: &[[u32; 3]], a: u32, b: u32) {
        self.fan.clear();
        self.fan.extend_from_slice(&vf[a as usize]);
        self.fan.extend(
            vf[b as usize]
                .iter()
                .copied()
                .filter(|&f| !faces[f as usize].contains(&a)),
        );
        self.pool.clear();
        for &f in &self.fan {
            let mut p = self.head[f as usize];
            while p != NONE {
                self.pool.push(p);
                p = self.next[p as usize];
            }
            if self.face_untracked[f as usize] {
                self.pool.push((self.n_vertices + f as usize) as u32);
            }
        }
        for v in [a, b] {
            if self.vert_untracked[v as usize] {
                self.pool.push(v);
            }
        }
        // Their positions, contiguous for the distance loops.
        self.pool_pos.clear();
        self.pool_pos
            .extend(self.pool.iter().map(|&p| self.pts[p as usize]));
    }

    /// Finds each gathered point's nearest moved face; false when one is further than `bound`.
    fn assign(&mut self, moved: &[MovedFace], bound: f64) -> bool {
        self.boxes.clear();
        self.boxes.extend(moved.iter().map(|(_, _, p)| tri_box(p)));
        self.nearest.clear();
        let b2 = bound * bound;
        for q in &self.pool_pos {
            let (mut best, mut arg) = (f64::INFINITY, 0u32);
            for (i, (_, _, p)) in moved.iter().enumerate() {
                if box_dist2(&self.boxes[i], q) >= best {
                    continue;
                }
                let d = point_triangle_dist2(q, p);
                if d < best {
                    (best, arg) = (d, i as u32);
                }
            }
            if best > b2 {
                return false;
            }
            self.nearest.push(arg);
        }
        true
    }

    /// Whether an input point (one gathered by the last [`Tracker::gather`], or a corner of a
    /// moved face other than the new vertex `a` still at its input position) lies within
    /// `bound` of `q`: then the input surface does too.
    fn input_point_within(&self, q: &Point3<f64>, bound: f64, a: u32, moved: &[MovedFace]) -> bool {
        let b2 = bound * bound;
        self.pool_pos.iter().any(|p| (p - q).norm_squared() <= b2)
            || moved.iter().any(|(_, t, p)| {
                (0..3).any(|j| {
                    t[j] != a
                        && self.vert_untracked[t[j] as usize]
                        && (p[j] - q).norm_squared() <= b2
                })
            })
    }

    /// Attaches the gathered points to their nearest new faces (after a successful
    /// [`Tracker::assign`] for the same collapse).
    fn commit(&mut self, a: u32, b: u32, moved: &[MovedFace]) {
        for &f in &self.fan {
            self.head[f as usize] = NONE;
            self.face_untracked[f as usize] = false;
        }
        self.vert_untracked[a as usize] = false;
        self.vert_untracked[b as usize] = false;
        for (&pi, &i) in self.pool.iter().zip(&self.nearest) {
            let f = moved[i as usize].0 as usize;
            self.next[pi as usize] = self.head[f];
            self.head[f] = pi;
        }
    }
}

/// Squared distance from `q` to the box `b` (0 inside).
#[inline]
fn box_dist2(b: &Aabb, q: &Point3<f64>) -> f64 {
    let mut d = 0.0;
    for k in 0..3 {
        let e = (b.0[k] - q[k]).max(q[k] - b.1[k]).max(0.0);
        d += e * e;
    }
    d
}

/// Squared distance from `q` to the triangle `t` (its closest point by Voronoi region, as in
/// Ericson, "Real-Time Collision Detection", 5.1.5).
pub(crate) fn point_triangle_dist2(q: &Point3<f64>, t: &[Point3<f64>; 3]) -> f64 {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, q - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm_squared();
    }
    let bp = q - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm_squared();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (ap - ab * v).norm_squared();
    }
    let cp = q - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm_squared();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (ap - ac * w).norm_squared();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (bp - (c - b) * w).norm_squared();
    }
    let denom = va + vb + vc;
    if !(denom.abs() > 0.0 && denom.is_finite()) {
        // Degenerate triangle: the nearest of its edges.
        let seg = |p: &Point3<f64>, r: &Point3<f64>| {
            let d = r - p;
            let l = d.norm_squared();
            let t = if l > 0.0 {
                ((q - p).dot(&d) / l).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (q - (p + d * t)).norm_squared()
        };
        return seg(a, b).min(seg(b, c)).min(seg(c, a));
    }
    let (v, w) = (vb / denom, vc / denom);
    (ap - ab * v - ac * w).norm_squared()
}

/// A planned collapse of edge (a, b) into a at `pos`.
#[derive(Debug, Clone, Copy)]
struct Plan {
    pos: Point3<f64>,
    cost: f64,
}

/// The working state of a decimation.
struct State<'a> {
    pos: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
    face_alive: Vec<bool>,
    vert_alive: Vec<bool>,
    vf: Vec<Vec<u32>>,
    quadric: Vec<Quadric>,
    stamp: Vec<u32>,
    grid: DynGrid,
    params: &'a DecimateParams,
    input: Option<NearestTriangle>,
    /// With `max_error_mm`: the input's points attached to the faces near which they lie.
    track: Option<Tracker>,
    ring_a: Vec<u32>,
    ring_b: Vec<u32>,
    /// Scratch of [`State::within_error`]: the spokes checked.
    spokes: Vec<u32>,
    /// Scratch of [`State::no_intersection`]: the faces around the collapse (sorted), the
    /// faces the grid lists near it, those faces with their corners and boxes, the moved
    /// faces' boxes.
    fan: Vec<u32>,
    near_ids: Vec<u32>,
    near: Vec<NearFace>,
    fboxes: Vec<Aabb>,
}

/// A face's plane for [`Plane::separates`]: a corner, the (unnormalised) normal and the
/// error bound of the side test per unit of `|q - p0|_inf`.
struct Plane {
    p0: Point3<f64>,
    n: Vector3<f64>,
    err: f64,
}

impl Plane {
    fn of(p: &[Point3<f64>; 3]) -> Plane {
        let (u, v) = (p[1] - p[0], p[2] - p[0]);
        // The rounding error of n.(q - p0), all differences and products in f64, is below
        // 7 eps times its permanent (Shewchuk's orient3d bound), and the permanent is below
        // 6 |u|_inf |v|_inf |q - p0|_inf: 1e-13 leaves a margin of more than 20.
        Plane {
            p0: p[0],
            n: u.cross(&v),
            err: 1e-13 * u.amax() * v.amax(),
        }
    }

    /// True only when the corners of the face `tg` at `pg` that it does not share with the
    /// face `tf` of this plane (at least one) lie strictly on one side of the plane, proven in
    /// floating point: then the exact [`triangles_intersect`] finds the faces apart too (its
    /// first decision, from the same signs). False when it proves nothing. The plane's face
    /// must not be degenerate (the moved faces are not: [`State::no_flip`]), or the exact
    /// test would take them as coplanar.
    #[inline]
    fn separates(&self, tf: [u32; 3], tg: [u32; 3], pg: &[Point3<f64>; 3]) -> bool {
        let mut side = 0.0f64;
        for (t, q) in tg.iter().zip(pg) {
            if tf.contains(t) {
                continue;
            }
            let w = q - self.p0;
            let s = self.n.dot(&w);
            let e = self.err * w.amax();
            if !(s.abs() > e && s * side >= 0.0) {
                return false;
            }
            side = s;
        }
        side != 0.0
    }
}

/// A face near a collapse: its corners' ids and positions and its bounding box.
type NearFace = ([u32; 3], [Point3<f64>; 3], Aabb);

impl<'a> State<'a> {
    fn new(mesh: &TriMesh, params: &'a DecimateParams, cell: f64) -> Result<Self, DecimateError> {
        let pos = mesh.positions().to_vec();
        let faces = mesh.faces().to_vec();
        let nv = pos.len();
        let mut vf = vec![Vec::new(); nv];
        for (f, t) in faces.iter().enumerate() {
            for &v in t {
                vf[v as usize].push(f as u32);
            }
        }
        let face_q: Vec<Quadric> = faces
            .par_iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| pos[i as usize]);
                let cr = triangle_cross(&a, &b, &c);
                let l = cr.norm();
                if l > 0.0 && l.is_finite() {
                    let n = cr / l;
                    Quadric::plane(&n, -n.dot(&a.coords), 0.5 * l)
                } else {
                    Quadric::default()
                }
            })
            .collect();
        let quadric: Vec<Quadric> = vf
            .par_iter()
            .map(|fs| {
                fs.iter()
                    .fold(Quadric::default(), |q, &f| q.add(&face_q[f as usize]))
            })
            .collect();
        let grid = DynGrid::build(&pos, &faces, &vec![true; faces.len()], cell);
        let input = match params.max_error_mm {
            Some(_) => Some(NearestTriangle::new(mesh).map_err(|_| DecimateError::NoTarget)?),
            None => None,
        };
        Ok(State {
            face_alive: vec![true; faces.len()],
            vert_alive: vec![true; nv],
            stamp: vec![0; nv],
            pos,
            faces,
            vf,
            quadric,
            grid,
            params,
            input,
            track: params.max_error_mm.map(|_| Tracker::new(mesh)),
            ring_a: Vec::new(),
            ring_b: Vec::new(),
            spokes: Vec::new(),
            fan: Vec::new(),
            near_ids: Vec::new(),
            near: Vec::new(),
            fboxes: Vec::new(),
        })
    }

    /// The volume plane `n.x = d` of the collapse of (a, b): positions `x` of the new vertex
    /// that keep the volume enclosed by the faces around a and b (`n` is zero when the
    /// faces give no direction). Computed relative to `o`.
    fn volume_plane(&self, a: u32, b: u32, o: &Point3<f64>) -> (Vector3<f64>, f64) {
        let mut n = Vector3::zeros();
        let mut six_v = 0.0;
        let mut visit = |f: u32, moving: bool| {
            let t = self.faces[f as usize];
            let p = t.map(|i| self.pos[i as usize] - o);
            six_v += p[0].dot(&p[1].cross(&p[2]));
            if moving {
                // The face after the collapse: its a/b corner k at x contributes x.(p1 x p2).
                let k = t.iter().position(|&i| i == a || i == b).unwrap_or(0);
                n += p[(k + 1) % 3].cross(&p[(k + 2) % 3]);
            }
        };
        for &f in &self.vf[a as usize] {
            let t = self.faces[f as usize];
            visit(f, !t.contains(&b));
        }
        for &f in &self.vf[b as usize] {
            let t = self.faces[f as usize];
            if t.contains(&a) {
                continue; // already counted (it disappears)
            }
            visit(f, true);
        }
        (n, six_v)
    }

    /// Where the collapse of (a, b) puts the new vertex, and its quadric cost.
    fn plan(&self, a: u32, b: u32) -> Plan {
        let (pa, pb) = (self.pos[a as usize], self.pos[b as usize]);
        let q = self.quadric[a as usize].add(&self.quadric[b as usize]);
        let o = Point3::from((pa.coords + pb.coords) * 0.5);
        let len = (pb - pa).norm();
        let m = q.matrix();
        // Quadric about o: x^T A x + 2 g.x + q(o).
        let g = m * o.coords + Vector3::from(q.b);
        let plane = if self.params.preserve_volume {
            let (n, d) = self.volume_plane(a, b, &o);
            (n.norm() > 1e-12 * len * len).then_some((n, d))
        } else {
            None
        };
        let x = match plane {
            Some((n, d)) => solve_on_plane(&m, &g, &n, d),
            None => solve_regularised(&m, &g),
        };
        let ok = |x: &Vector3<f64>| x.iter().all(|c| c.is_finite()) && x.norm() <= 2.0 * len;
        let pos = match x {
            Some(x) if ok(&x) => o + x,
            _ => {
                // End points and midpoint, on the volume plane when there is one.
                let onto = |p: Point3<f64>| match plane {
                    Some((n, d)) => {
                        let x = p - o;
                        o + x - n * ((n.dot(&x) - d) / n.norm_squared())
                    }
                    None => p,
                };
                [onto(pa), onto(pb), onto(o)]
                    .into_iter()
                    .min_by(|p, r| q.eval(p).total_cmp(&q.eval(r)))
                    .unwrap_or(o)
            }
        };
        Plan {
            cost: q.eval(&pos),
            pos,
        }
    }

    /// The sorted neighbour vertices of `v` into `out`.
    fn ring(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        for &f in &self.vf[v as usize] {
            out.extend(self.faces[f as usize].iter().copied().filter(|&i| i != v));
        }
        out.sort_unstable();
        out.dedup();
    }

    /// The link condition and the valence of the two opposite vertices.
    fn link_ok(&mut self, a: u32, b: u32) -> bool {
        let (mut ra, mut rb) = (
            std::mem::take(&mut self.ring_a),
            std::mem::take(&mut self.ring_b),
        );
        self.ring(a, &mut ra);
        self.ring(b, &mut rb);
        let mut common = 0;
        let mut valence_ok = true;
        for v in &ra {
            if rb.binary_search(v).is_ok() {
                common += 1;
                valence_ok &= self.vf[*v as usize].len() >= 4;
            }
        }
        let shared_faces = self.vf[a as usize]
            .iter()
            .filter(|&&f| self.faces[f as usize].contains(&b))
            .count();
        (self.ring_a, self.ring_b) = (ra, rb);
        common == 2 && shared_faces == 2 && valence_ok
    }

    /// The faces that survive around the collapse, with their corners after it.
    fn moved_faces(&self, a: u32, b: u32, pos: &Point3<f64>) -> Vec<MovedFace> {
        let mut out = Vec::with_capacity(self.vf[a as usize].len() + self.vf[b as usize].len());
        for v in [a, b] {
            for &f in &self.vf[v as usize] {
                let t = self.faces[f as usize];
                if t.contains(&a) && t.contains(&b) {
                    continue;
                }
                let nt = t.map(|i| if i == b { a } else { i });
                let p = nt.map(|i| if i == a { *pos } else { self.pos[i as usize] });
                out.push((f, nt, p));
            }
        }
        out
    }

    /// No face around the collapse flips (turns by more than 90 degrees) or degenerates.
    fn no_flip(&self, moved: &[MovedFace]) -> bool {
        moved.iter().all(|(f, _, p)| {
            let old = self.faces[*f as usize].map(|i| self.pos[i as usize]);
            let n0 = triangle_cross(&old[0], &old[1], &old[2]);
            let n1 = triangle_cross(&p[0], &p[1], &p[2]);
            let longest = (p[1] - p[0])
                .norm_squared()
                .max((p[2] - p[1]).norm_squared())
                .max((p[0] - p[2]).norm_squared());
            n1.norm() > 1e-10 * longest && n0.dot(&n1) >= 0.0
        })
    }

    /// No face around the collapse intersects another face (or each other).
    fn no_intersection(&mut self, a: u32, b: u32, moved: &[MovedFace]) -> bool {
        let mut fan = std::mem::take(&mut self.fan);
        fan.clear();
        fan.extend_from_slice(&self.vf[a as usize]);
        fan.extend_from_slice(&self.vf[b as usize]);
        fan.sort_unstable();
        let mut fboxes = std::mem::take(&mut self.fboxes);
        fboxes.clear();
        fboxes.extend(moved.iter().map(|(_, _, p)| tri_box(p)));
        // One grid query with the union of the moved faces' boxes gathers the nearby faces
        // (dead faces are not listed; a face listed in several cells is kept once).
        let union = fboxes
            .iter()
            .skip(1)
            .fold(fboxes[0], |u, b| (u.0.inf(&b.0), u.1.sup(&b.1)));
        let mut ids = std::mem::take(&mut self.near_ids);
        ids.clear();
        let union32 = Entry::new(0, &union);
        let (ka, kb) = self.grid.range(&union);
        for x in ka[0]..=kb[0] {
            for y in ka[1]..=kb[1] {
                for z in ka[2]..=kb[2] {
                    if let Some(list) = self.grid.cells.get(&[x, y, z]) {
                        ids.extend(
                            list.iter()
                                .filter(|e| e.may_overlap(&union32))
                                .map(|e| e.face),
                        );
                    }
                }
            }
        }
        ids.sort_unstable();
        ids.dedup();
        let mut near = std::mem::take(&mut self.near);
        near.clear();
        for &g in &ids {
            if fan.binary_search(&g).is_err() {
                let t = self.faces[g as usize];
                let p = corners(&self.pos, t);
                near.push((t, p, tri_box(&p)));
            }
        }
        // Before the exact test, a floating-point proof (with a safe error bound) that one
        // face lies on one side of the other's plane: `triangles_intersect` would say no too.
        let apart = |tf: [u32; 3], pf: &[Point3<f64>; 3], pl: &Plane, tg, pg: &_| {
            pl.separates(tf, tg, pg) || Plane::of(pg).separates(tg, tf, pf)
        };
        let mut ok = true;
        'faces: for (i, (_, tf, pf)) in moved.iter().enumerate() {
            let bf = &fboxes[i];
            let pl = Plane::of(pf);
            for (tg, pg, bg) in &near {
                if boxes_overlap(bf, bg)
                    && !apart(*tf, pf, &pl, *tg, pg)
                    && triangles_intersect(*tf, pf, *tg, pg)
                {
                    ok = false;
                    break 'faces;
                }
            }
            for (j, (_, tg, pg)) in moved.iter().enumerate().skip(i + 1) {
                if boxes_overlap(bf, &fboxes[j])
                    && !apart(*tf, pf, &pl, *tg, pg)
                    && triangles_intersect(*tf, pf, *tg, pg)
                {
                    ok = false;
                    break 'faces;
                }
            }
        }
        (self.fan, self.fboxes, self.near_ids, self.near) = (fan, fboxes, ids, near);
        ok
    }

    /// The new vertex and the new faces' centroids and spoke midpoints lie within the bound.
    /// (After [`State::tracked_within_error`] for the same collapse: its gathered input points
    /// are the cheap first proof, an input point within the bound of a sample; the BVH query
    /// decides the others. A spoke shared by two new faces is checked once.)
    fn within_error(&mut self, a: u32, pos: &Point3<f64>, moved: &[MovedFace]) -> bool {
        let (Some(bvh), Some(bound), Some(tr)) =
            (&self.input, self.params.max_error_mm, &self.track)
        else {
            return true;
        };
        let near = |p: &Point3<f64>| {
            tr.input_point_within(p, bound, a, moved) || bvh.nearest_within(p, bound).1 <= bound
        };
        let mut spokes = std::mem::take(&mut self.spokes);
        spokes.clear();
        let ok = near(pos)
            && moved.iter().all(|(_, t, p)| {
                let c = Point3::from((p[0].coords + p[1].coords + p[2].coords) / 3.0);
                near(&c)
                    && (0..3).all(|j| {
                        if p[j] == *pos || t[j] == a || spokes.contains(&t[j]) {
                            return true;
                        }
                        spokes.push(t[j]);
                        near(&Point3::from((p[j].coords + pos.coords) * 0.5))
                    })
            });
        self.spokes = spokes;
        ok
    }

    /// Every input point tracked by a face around the collapse (and those of the input's
    /// vertices and faces that the collapse moves for the first time) lies within the bound of
    /// a new face; each is attached to its nearest new face (kept in the tracker's scratch for
    /// [`State::apply`]).
    fn tracked_within_error(&mut self, a: u32, b: u32, moved: &[MovedFace]) -> bool {
        let (Some(tr), Some(bound)) = (&mut self.track, self.params.max_error_mm) else {
            return true;
        };
        tr.gather(&self.vf, &self.faces, a, b);
        tr.assign(moved, bound)
    }

    /// Checks the collapse of (a, b) to `plan`; `Ok` with the moved faces when it may be done.
    fn check(&mut self, a: u32, b: u32, plan: &Plan) -> Result<Vec<MovedFace>, Refusal> {
        if !self.link_ok(a, b) {
            return Err(Refusal::Link);
        }
        let moved = self.moved_faces(a, b, &plan.pos);
        if !self.no_flip(&moved) {
            return Err(Refusal::Flip);
        }
        if !self.tracked_within_error(a, b, moved.as_slice())
            || !self.within_error(a, &plan.pos, &moved)
        {
            return Err(Refusal::Error);
        }
        if !self.no_intersection(a, b, &moved) {
            return Err(Refusal::Intersection);
        }
        Ok(moved)
    }

    /// Collapses b into a at `plan.pos`; returns the number of faces removed (2).
    fn apply(&mut self, a: u32, b: u32, plan: &Plan, moved: &[MovedFace]) -> usize {
        let (ai, bi) = (a as usize, b as usize);
        if let Some(tr) = &mut self.track {
            tr.commit(a, b, moved);
        }
        let dying: Vec<u32> = self.vf[ai]
            .iter()
            .copied()
            .filter(|&f| self.faces[f as usize].contains(&b))
            .collect();
        for &f in &dying {
            let fi = f as usize;
            self.face_alive[fi] = false;
            let bx = tri_box(&corners(&self.pos, self.faces[fi]));
            self.grid.remove(f, &bx);
            for v in self.faces[fi] {
                self.vf[v as usize].retain(|&g| g != f);
            }
        }
        for (f, nt, p) in moved {
            let fi = *f as usize;
            let old = tri_box(&corners(&self.pos, self.faces[fi]));
            self.grid.update(*f, &old, &tri_box(p));
            self.faces[fi] = *nt;
        }
        let from_b = std::mem::take(&mut self.vf[bi]);
        self.vf[ai].extend(from_b);
        self.pos[ai] = plan.pos;
        self.quadric[ai] = self.quadric[ai].add(&self.quadric[bi]);
        self.vert_alive[bi] = false;
        self.stamp[ai] += 1;
        self.stamp[bi] += 1;
        dying.len()
    }

    /// Whether a heap candidate still stands for a live edge at its end points' stamps.
    fn is_current(&self, c: &Cand) -> bool {
        let (a, b) = (c.a() as usize, c.b() as usize);
        self.vert_alive[a]
            && self.vert_alive[b]
            && self.stamp[a].wrapping_add(self.stamp[b]) == c.stamps()
    }

    /// A lower bound of the cost of [`State::plan`] for (a, b), from the two quadrics alone:
    /// the minimum of the regularised quadric without the volume plane (no constraint can
    /// lower it), less the regularisation's share at the furthest placement (two edge
    /// lengths). Cheap: no reads of the faces around the edge.
    fn cost_bound(&self, a: u32, b: u32) -> f64 {
        let (pa, pb) = (self.pos[a as usize], self.pos[b as usize]);
        let q = self.quadric[a as usize].add(&self.quadric[b as usize]);
        let o = Point3::from((pa.coords + pb.coords) * 0.5);
        let m = q.matrix();
        let g = m * o.coords + Vector3::from(q.b);
        let lambda = REGULARISATION * m.trace() + f64::MIN_POSITIVE;
        match solve_regularised(&m, &g) {
            Some(x) if x.iter().all(|c| c.is_finite()) => {
                q.eval(&o) + g.dot(&x) - lambda * 4.0 * (pb - pa).norm_squared()
            }
            _ => 0.0,
        }
    }

    /// A heap candidate for the edge (a, b) at the current stamps, with the lower bound of its
    /// cost ([`State::cost_bound`]; the exact cost is computed when it is popped).
    fn candidate(&self, a: u32, b: u32) -> Cand {
        let (a, b) = (a.min(b), a.max(b));
        Cand::new(
            cost32_down(self.cost_bound(a, b)),
            self.stamp[a as usize].wrapping_add(self.stamp[b as usize]),
            a,
            b,
        )
    }
}

/// Decimates `mesh` (closed, manifold, consistently oriented) per `params`.
///
/// Errors: bad parameters; an open, non-manifold or inconsistently oriented input.
pub fn decimate(
    mesh: &TriMesh,
    params: &DecimateParams,
) -> Result<(TriMesh, DecimateReport), DecimateError> {
    params.validate()?;
    let topo = Topology::build(mesh);
    let val = topo.validate(mesh);
    if !val.is_closed() {
        return Err(DecimateError::NotClosed(val.boundary_edges));
    }
    if !val.is_manifold() {
        return Err(DecimateError::NotManifold {
            edges: val.non_manifold_edges,
            vertices: val.non_manifold_vertices,
        });
    }
    if !val.is_oriented() {
        return Err(DecimateError::NotOriented(val.inconsistent_edges));
    }
    let n0 = mesh.n_faces();
    let target = params.target_for(n0);
    // Faces grow as they merge: grid cells of CELL mean edge lengths at the current face
    // count (the grid is rebuilt each time the face count halves).
    let mean_edge = super::mean_edge_length(mesh);
    let cell_size =
        |n: usize| (CELL * mean_edge * (n0 as f64 / n as f64).sqrt()).max(f64::MIN_POSITIVE);
    let mut st = State::new(mesh, params, cell_size(n0))?;
    let mut heap: QuaternaryHeap<Cand> = topo
        .edges
        .par_iter()
        .map(|&[a, b]| st.candidate(a, b))
        .collect::<Vec<_>>()
        .into();
    let mut report = DecimateReport {
        faces_before: n0,
        faces_after: n0,
        vertices_before: mesh.n_vertices(),
        vertices_after: 0,
        target_faces: target,
        collapses: 0,
        refused_link: 0,
        refused_flip: 0,
        refused_intersection: 0,
        refused_error: 0,
        volume_before: signed_volume(mesh),
        volume_after: 0.0,
        volume_change: 0.0,
    };
    let mut ring = Vec::new();
    let mut last: Option<(Cand, usize, Plan)> = None;
    let mut n_faces = n0;
    let mut next_rebuild = n0 / 2;
    while n_faces > target {
        if n_faces <= next_rebuild {
            st.grid = DynGrid::build(&st.pos, &st.faces, &st.face_alive, cell_size(n_faces));
            next_rebuild = n_faces / 2;
        }
        if heap.len() > PURGE * 3 * n_faces / 2 {
            // Most entries are stale: drop them in one linear pass instead of popping each.
            let mut v = std::mem::take(&mut heap).into_vec();
            v.retain(|c| st.is_current(c));
            heap = v.into();
        }
        let Some(c) = heap.pop() else { break };
        let (a, b) = (c.a(), c.b());
        if !st.is_current(&c) {
            continue;
        }
        // A candidate pushed back with its exact cost and popped again before any collapse
        // has the same plan (nothing around it moved).
        let plan = match last {
            Some((lc, n, p)) if lc == c && n == report.collapses => p,
            _ => st.plan(a, b),
        };
        let cost = cost32(plan.cost);
        if cost > c.cost() {
            let exact = c.with_cost(cost);
            heap.push(exact);
            last = Some((exact, report.collapses, plan));
            continue;
        }
        match st.check(a, b, &plan) {
            Ok(moved) => {
                n_faces -= st.apply(a, b, &plan, &moved);
                report.collapses += 1;
                st.ring(a, &mut ring);
                for &x in &ring {
                    heap.push(st.candidate(a, x));
                }
            }
            Err(Refusal::Link) => report.refused_link += 1,
            Err(Refusal::Flip) => report.refused_flip += 1,
            Err(Refusal::Intersection) => report.refused_intersection += 1,
            Err(Refusal::Error) => report.refused_error += 1,
        }
    }
    let out = compact(&st);
    report.faces_after = out.n_faces();
    report.vertices_after = out.n_vertices();
    report.volume_after = signed_volume(&out);
    report.volume_change = (report.volume_after - report.volume_before)
        / report.volume_before.abs().max(f64::MIN_POSITIVE);
    Ok((out, report))
}

/// The surviving vertices and faces, renumbered in their original order.
fn compact(st: &State) -> TriMesh {
    let mut new_id = vec![u32::MAX; st.pos.len()];
    let mut pos = Vec::new();
    for (v, &alive) in st.vert_alive.iter().enumerate() {
        if alive && !st.vf[v].is_empty() {
            new_id[v] = pos.len() as u32;
            pos.push(st.pos[v]);
        }
    }
    let faces: Vec<[u32; 3]> = st
        .faces
        .iter()
        .zip(&st.face_alive)
        .filter(|(_, alive)| **alive)
        .map(|(t, _)| t.map(|i| new_id[i as usize]))
        .collect();
    TriMesh::from_parts_unchecked(pos, faces)
}

/// Distances between a decimated surface and its input, in mm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InputDistance {
    /// Symmetric Hausdorff distance: the larger of the two one-sided maxima.
    pub hausdorff: f64,
    /// Mean of the two one-sided area-weighted mean distances.
    pub mean: f64,
    /// Largest distance from the result (vertices and 10 points per face) to the input.
    pub result_to_input_max: f64,
    /// Area-weighted mean distance from the result to the input.
    pub result_to_input_mean: f64,
    /// Largest distance from the input's vertices to the result.
    pub input_to_result_max: f64,
    /// Vertex-area-weighted mean distance from the input's vertices to the result.
    pub input_to_result_mean: f64,
}

/// Barycentric sample points per face of [`distance_to_input`] (a level-3 grid: 10 points).
const SAMPLES: [[f64; 3]; 10] = {
    let mut s = [[0.0; 3]; 10];
    let mut n = 0;
    let mut i = 0;
    while i <= 3 {
        let mut j = 0;
        while i + j <= 3 {
            s[n] = [i as f64 / 3.0, j as f64 / 3.0, (3 - i - j) as f64 / 3.0];
            n += 1;
            j += 1;
        }
        i += 1;
    }
    s
};

/// Hausdorff and mean distances between `result` and `input` (exact point-to-triangle
/// distances; the result is sampled at 10 barycentric points per face, the input at its
/// vertices). Deterministic for any thread count.
pub fn distance_to_input(
    result: &TriMesh,
    input: &TriMesh,
) -> Result<InputDistance, crate::metrics::MetricsError> {
    let to_input = NearestTriangle::new(input)?;
    let to_result = NearestTriangle::new(result)?;
    let per_face: Vec<(f64, f64, f64)> = (0..result.n_faces())
        .into_par_iter()
        .map(|f| {
            let [a, b, c] = result.triangle(f);
            let area = 0.5 * triangle_cross(&a, &b, &c).norm();
            let (mut max, mut sum) = (0.0f64, 0.0);
            for w in SAMPLES {
                let p = Point3::from(a.coords * w[0] + b.coords * w[1] + c.coords * w[2]);
                let d = to_input.nearest(&p).1;
                max = max.max(d);
                sum += d;
            }
            (max, sum / SAMPLES.len() as f64 * area, area)
        })
        .collect();
    let fwd_max = per_face.iter().fold(0.0f64, |m, x| m.max(x.0));
    let fwd_area: f64 = per_face.iter().map(|x| x.2).sum();
    let fwd_mean = per_face.iter().map(|x| x.1).sum::<f64>() / fwd_area.max(f64::MIN_POSITIVE);
    let back = to_result.nearest_many(input.positions());
    let areas = super::vertex_areas(input);
    let back_d: Vec<f64> = back.iter().map(|x| x.1).collect();
    let stats = crate::metrics::DistanceStats::weighted(&back_d, &areas);
    Ok(InputDistance {
        hausdorff: fwd_max.max(stats.max),
        mean: 0.5 * (fwd_mean + stats.mean),
        result_to_input_max: fwd_max,
        result_to_input_mean: fwd_mean,
        input_to_result_max: stats.max,
        input_to_result_mean: stats.mean,
    })
}
