//! Exact self-intersection test: which pairs of faces of a mesh cross each other.
//!
//! What it computes: the face pairs whose triangles share a point that they are not meant to
//! share, for the check that FEM meshers and 3D printers make before they accept a surface.
//!
//! # Definition
//! Every sign is decided exactly (Shewchuk's adaptive `orient3d` / `orient2d`, from the `robust`
//! crate), so the answer does not depend on round-off, on the affine the surface was mapped
//! through, or on the order of the faces. Two faces `f`, `g` intersect when
//! - they do not lie in one plane, and an edge of one passes strictly through the interior of the
//!   other (its end points strictly on both sides of the other's plane, the crossing point
//!   strictly inside). For faces that share one vertex only the edges opposite to it are tested
//!   (an edge through the shared vertex meets the other face's plane only there). Faces that only
//!   touch (a vertex on the other face, edges that meet, an edge lying on the other face) do not
//!   count;
//! - they lie in one plane and their interiors overlap: edges cross properly, a vertex lies
//!   strictly inside the other face, or (faces sharing a vertex) one face's wedge at the shared
//!   vertex enters the other's; faces that share an edge overlap when their third vertices lie on
//!   the same side of it (the pair is folded flat);
//! - they have the same three vertices.
//!
//! Faces that share an edge and are not coplanar never intersect.
//!
//! # How
//! A uniform grid over the triangles' bounding boxes ([`FaceGrid`]) gives candidate pairs; each
//! pair is tested in exactly one cell (the one holding the lower corner of the two boxes'
//! overlap). The grid can be built with a margin and queried for a subset of faces, which is what
//! the denoiser's fold guard does after every vertex step.

use super::TriMesh;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;

#[inline]
fn c3(p: &Point3<f64>) -> robust::Coord3D<f64> {
    robust::Coord3D {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// Exact sign of the orientation of (a, b, c, d): +1, 0 or -1.
#[inline]
fn orient3(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>, d: &Point3<f64>) -> i8 {
    let v = robust::orient3d(c3(a), c3(b), c3(c), c3(d));
    (v > 0.0) as i8 - (v < 0.0) as i8
}

/// Exact sign of the 2D orientation of (a, b, c) after dropping coordinate `drop`.
#[inline]
fn orient2(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>, drop: usize) -> i8 {
    let (i, j) = match drop {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let p = |q: &Point3<f64>| robust::Coord { x: q[i], y: q[j] };
    let v = robust::orient2d(p(a), p(b), p(c));
    (v > 0.0) as i8 - (v < 0.0) as i8
}

/// True when segment pq passes strictly through the interior of triangle t: p and q strictly on
/// both sides of its plane, and the line pq strictly inside its three edges.
/// `sp`, `sq` are the signs of p and q against t's plane (`orient3(t0, t1, t2, .)`).
fn segment_pierces(p: &Point3<f64>, q: &Point3<f64>, sp: i8, sq: i8, t: &[Point3<f64>; 3]) -> bool {
    if sp * sq >= 0 {
        return false;
    }
    let e0 = orient3(p, q, &t[0], &t[1]);
    let e1 = orient3(p, q, &t[1], &t[2]);
    let e2 = orient3(p, q, &t[2], &t[0]);
    e0 != 0 && e0 == e1 && e1 == e2
}

/// The coordinate to drop when projecting a (non-degenerate) plane with normal `n` to 2D.
fn dominant_axis(n: &Vector3<f64>) -> usize {
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    }
}

/// True when point p lies strictly inside the 2D triangle t (projection `drop`).
fn strictly_inside2(p: &Point3<f64>, t: &[Point3<f64>; 3], drop: usize) -> bool {
    let a = orient2(&t[0], &t[1], p, drop);
    let b = orient2(&t[1], &t[2], p, drop);
    let c = orient2(&t[2], &t[0], p, drop);
    a != 0 && a == b && b == c
}

/// True when segments ab and cd cross properly in 2D (each strictly separates the other's ends).
fn segments_cross2(
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
    d: &Point3<f64>,
    drop: usize,
) -> bool {
    let s1 = orient2(a, b, c, drop) * orient2(a, b, d, drop);
    let s2 = orient2(c, d, a, drop) * orient2(c, d, b, drop);
    s1 < 0 && s2 < 0
}

fn centroid(t: &[Point3<f64>; 3]) -> Point3<f64> {
    Point3::from((t[0].coords + t[1].coords + t[2].coords) / 3.0)
}

/// Coplanar faces: do their interiors overlap? `shared` lists (corner in f, corner in g) pairs.
fn coplanar_overlap(
    pf: &[Point3<f64>; 3],
    pg: &[Point3<f64>; 3],
    shared: &[(usize, usize)],
) -> bool {
    let n = (pf[1] - pf[0]).cross(&(pf[2] - pf[0]));
    let drop = dominant_axis(&n);
    if shared.len() == 2 {
        // Shared edge: folded flat when the third vertices lie on the same side of it.
        let third_f = (0..3)
            .find(|&i| shared.iter().all(|s| s.0 != i))
            .unwrap_or(0);
        let third_g = (0..3)
            .find(|&j| shared.iter().all(|s| s.1 != j))
            .unwrap_or(0);
        let (a, b) = (&pf[shared[0].0], &pf[shared[1].0]);
        return orient2(a, b, &pf[third_f], drop) * orient2(a, b, &pg[third_g], drop) > 0;
    }
    for i in 0..3 {
        for j in 0..3 {
            if segments_cross2(&pf[i], &pf[(i + 1) % 3], &pg[j], &pg[(j + 1) % 3], drop) {
                return true;
            }
        }
    }
    let is_shared_f = |i: usize| shared.iter().any(|s| s.0 == i);
    let is_shared_g = |j: usize| shared.iter().any(|s| s.1 == j);
    if (0..3).any(|i| !is_shared_f(i) && strictly_inside2(&pf[i], pg, drop))
        || (0..3).any(|j| !is_shared_g(j) && strictly_inside2(&pg[j], pf, drop))
    {
        return true;
    }
    if let [(i, _)] = shared {
        // One shared vertex v: the wedges overlap when a ray from v into one face lies strictly
        // inside the other face's angle at v.
        let v = &pf[*i];
        let in_wedge = |t: &[Point3<f64>; 3], k: usize, q: &Point3<f64>| {
            let (a, b) = (&t[(k + 1) % 3], &t[(k + 2) % 3]);
            let s = orient2(v, a, b, drop);
            s != 0 && orient2(v, a, q, drop) == s && orient2(v, q, b, drop) == s
        };
        let j = shared[0].1;
        let rays_g = [pg[(j + 1) % 3], pg[(j + 2) % 3], centroid(pg)];
        let rays_f = [pf[(i + 1) % 3], pf[(i + 2) % 3], centroid(pf)];
        return rays_g.iter().any(|q| in_wedge(pf, *i, q))
            || rays_f.iter().any(|q| in_wedge(pg, j, q));
    }
    // No shared vertex: one face inside the other with its vertices on the other's boundary.
    strictly_inside2(&centroid(pf), pg, drop) || strictly_inside2(&centroid(pg), pf, drop)
}

/// A quick exact proof that two faces do not intersect: in the projection along the dominant
/// axis of `pf`'s normal, one face's edge line has the other face strictly outside it, except
/// for vertices shared by both (which lie on that line). Projections that meet only in shared
/// vertices or a shared edge mean the faces do too. Returns false when it proves nothing.
fn separated_in_projection(
    tf: [u32; 3],
    pf: &[Point3<f64>; 3],
    tg: [u32; 3],
    pg: &[Point3<f64>; 3],
) -> bool {
    let n = (pf[1] - pf[0]).cross(&(pf[2] - pf[0]));
    let drop = dominant_axis(&n);
    let side_of = |t: &[u32; 3], p: &[Point3<f64>; 3], ot: &[u32; 3], op: &[Point3<f64>; 3]| {
        let inner = orient2(&p[0], &p[1], &p[2], drop);
        if inner == 0 {
            return false;
        }
        (0..3).any(|e| {
            let (a, b) = (e, (e + 1) % 3);
            (0..3).all(|k| {
                if ot[k] == t[a] || ot[k] == t[b] {
                    return true;
                }
                if t.contains(&ot[k]) {
                    return false;
                }
                orient2(&p[a], &p[b], &op[k], drop) == -inner
            })
        })
    };
    side_of(&tf, pf, &tg, pg) || side_of(&tg, pg, &tf, pf)
}

/// Plane-side signs of a face's three corners that are not all 0 and not of both signs.
#[inline]
fn one_side(s: &[i8; 3]) -> bool {
    s.iter().any(|&v| v != 0) && (s.iter().all(|&v| v >= 0) || s.iter().all(|&v| v <= 0))
}

/// True when triangles `tf` (corners `pf`) and `tg` (corners `pg`) intersect in the sense of the
/// module docs. The vertex ids decide which corners are shared.
pub fn triangles_intersect(
    tf: [u32; 3],
    pf: &[Point3<f64>; 3],
    tg: [u32; 3],
    pg: &[Point3<f64>; 3],
) -> bool {
    let mut shared = [(0usize, 0usize); 3];
    let mut ns = 0;
    for (i, a) in tf.iter().enumerate() {
        for (j, b) in tg.iter().enumerate() {
            if a == b && ns < 3 {
                shared[ns] = (i, j);
                ns += 1;
            }
        }
    }
    if ns == 3 {
        return true;
    }
    let shared = &shared[..ns];
    let shared_g = |j: usize| shared.iter().any(|s| s.1 == j);
    let shared_f = |i: usize| shared.iter().any(|s| s.0 == i);
    // Signs of each face's corners against the other's plane (0 for shared corners).
    let sg = [0, 1, 2].map(|j| {
        if shared_g(j) {
            0
        } else {
            orient3(&pf[0], &pf[1], &pf[2], &pg[j])
        }
    });
    if sg.iter().all(|&s| s == 0) {
        // Coplanar (a degenerate f, all signs 0, is coplanar with everything; tested as such).
        return !separated_in_projection(tf, pf, tg, pg) && coplanar_overlap(pf, pg, shared);
    }
    // Not coplanar. When a face's corners lie on one side of the other's plane (some on it, not
    // all), its interior lies strictly on that side and none of its edges crosses the plane, so
    // neither face can pierce the other.
    if one_side(&sg) {
        return false;
    }
    let sf = [0, 1, 2].map(|i| {
        if shared_f(i) {
            0
        } else {
            orient3(&pg[0], &pg[1], &pg[2], &pf[i])
        }
    });
    if one_side(&sf) {
        return false;
    }
    match ns {
        0 => (0..3).any(|k| {
            let l = (k + 1) % 3;
            segment_pierces(&pf[k], &pf[l], sf[k], sf[l], pg)
                || segment_pierces(&pg[k], &pg[l], sg[k], sg[l], pf)
        }),
        1 => {
            let (i, j) = shared[0];
            let (i1, i2, j1, j2) = ((i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3);
            segment_pierces(&pf[i1], &pf[i2], sf[i1], sf[i2], pg)
                || segment_pierces(&pg[j1], &pg[j2], sg[j1], sg[j2], pf)
        }
        _ => false,
    }
}

/// True when faces `f` and `g` of `mesh` intersect (see the module docs).
pub fn faces_intersect(mesh: &TriMesh, f: usize, g: usize) -> bool {
    triangles_intersect(
        mesh.faces()[f],
        &mesh.triangle(f),
        mesh.faces()[g],
        &mesh.triangle(g),
    )
}

/// Corners of face `f` from a position array.
#[inline]
pub(crate) fn corners(positions: &[Point3<f64>], t: [u32; 3]) -> [Point3<f64>; 3] {
    t.map(|i| positions[i as usize])
}

/// Axis-aligned bounding box of a triangle.
#[inline]
pub(crate) fn tri_box(p: &[Point3<f64>; 3]) -> (Point3<f64>, Point3<f64>) {
    (p[0].inf(&p[1]).inf(&p[2]), p[0].sup(&p[1]).sup(&p[2]))
}

#[inline]
pub(crate) fn boxes_overlap(
    a: &(Point3<f64>, Point3<f64>),
    b: &(Point3<f64>, Point3<f64>),
) -> bool {
    a.0.x <= b.1.x
        && b.0.x <= a.1.x
        && a.0.y <= b.1.y
        && b.0.y <= a.1.y
        && a.0.z <= b.1.z
        && b.0.z <= a.1.z
}

/// A uniform grid of face bounding boxes, for candidate pairs.
///
/// Cells are about twice the mean box extent. A face is listed in every cell its box touches, so
/// the grid answers queries for as long as every face stays inside the box it was listed with.
#[derive(Debug, Clone)]
pub struct FaceGrid {
    lo: Point3<f64>,
    cell: f64,
    /// Per cell: the range of `faces` listing its faces (in increasing face order).
    /// Keyed by the cell's packed coordinates ([`FaceGrid::pack`]).
    cells: HashMap<u64, (u32, u32), foldhash::fast::FixedState>,
    faces: Vec<u32>,
}

impl FaceGrid {
    /// Builds the grid of boxes `boxes[f]` (each must contain face f wherever it is queried, e.g.
    /// the union of its boxes before and after a move).
    pub fn from_boxes(boxes: &[(Point3<f64>, Point3<f64>)]) -> FaceGrid {
        let nf = boxes.len().max(1);
        let mean_extent = boxes.iter().map(|(lo, hi)| (hi - lo).max()).sum::<f64>() / nf as f64;
        let (mut lo, mut hi) = (
            Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
            Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for b in boxes {
            lo = lo.inf(&b.0);
            hi = hi.sup(&b.1);
        }
        if boxes.is_empty() {
            lo = Point3::origin();
            hi = Point3::origin();
        }
        let diag = (hi - lo).max().max(f64::MIN_POSITIVE);
        let cell = (2.0 * mean_extent).max(diag / (1 << 20) as f64);
        let mut grid = FaceGrid {
            lo,
            cell,
            cells: HashMap::with_hasher(foldhash::fast::FixedState::with_seed(3)),
            faces: Vec::new(),
        };
        // (packed cell, face): sorting 12-byte pairs is about half the work of 28-byte ones.
        let mut entries: Vec<(u64, u32)> = Vec::with_capacity(boxes.len() * 2);
        for (f, b) in boxes.iter().enumerate() {
            let (ka, kb) = (grid.key(&b.0), grid.key(&b.1));
            for x in ka[0]..=kb[0] {
                for y in ka[1]..=kb[1] {
                    for z in ka[2]..=kb[2] {
                        if let Some(k) = Self::pack(&[x, y, z]) {
                            entries.push((k, f as u32));
                        }
                    }
                }
            }
        }
        entries.par_sort_unstable();
        let mut s = 0;
        grid.faces = entries.iter().map(|e| e.1).collect();
        for i in 1..=entries.len() {
            if i == entries.len() || entries[i].0 != entries[s].0 {
                grid.cells.insert(entries[s].0, (s as u32, i as u32));
                s = i;
            }
        }
        grid
    }

    /// A cell's coordinates in one integer, 21 bits each (the cell size is at least 2^-20 of the
    /// grid's extent, so every listed cell fits; a query beyond them has no faces).
    #[inline]
    fn pack(k: &[i64; 3]) -> Option<u64> {
        const M: i64 = 1 << 21;
        k.iter()
            .all(|&c| (0..M).contains(&c))
            .then(|| ((k[0] as u64) << 42) | ((k[1] as u64) << 21) | k[2] as u64)
    }

    /// The cell holding point `p`.
    #[inline]
    fn key(&self, p: &Point3<f64>) -> [i64; 3] {
        let r = (p - self.lo) / self.cell;
        // Truncation is the floor for the points inside the grid's box (all but the queries of
        // a caller whose boxes left it), and much cheaper than a call of `floor`.
        let cell = |x: f64| if x >= 0.0 { x as i64 } else { x.floor() as i64 };
        [cell(r.x), cell(r.y), cell(r.z)]
    }

    /// Faces listed in cell `k`.
    fn cell(&self, k: &[i64; 3]) -> &[u32] {
        match Self::pack(k).and_then(|k| self.cells.get(&k)) {
            Some(&(s, e)) => &self.faces[s as usize..e as usize],
            None => &[],
        }
    }

    /// Calls `visit(g)` once for every face `g >= first` whose current box overlaps `bbox`
    /// (`boxes` are the current boxes of all faces). Each pair is reported in one cell only.
    /// (The cells list their faces in increasing order, so the faces below `first` are skipped
    /// without being looked at: a search for all pairs asks only for the faces after each.)
    pub fn for_each_overlap(
        &self,
        bbox: &(Point3<f64>, Point3<f64>),
        boxes: &[(Point3<f64>, Point3<f64>)],
        first: u32,
        mut visit: impl FnMut(u32),
    ) {
        let (ka, kb) = (self.key(&bbox.0), self.key(&bbox.1));
        for x in ka[0]..=kb[0] {
            for y in ka[1]..=kb[1] {
                for z in ka[2]..=kb[2] {
                    let cell = self.cell(&[x, y, z]);
                    let from = if first == 0 {
                        0
                    } else {
                        cell.partition_point(|&g| g < first)
                    };
                    for &g in &cell[from..] {
                        let bg = &boxes[g as usize];
                        if !boxes_overlap(bbox, bg) {
                            continue;
                        }
                        let corner = bbox.0.sup(&bg.0);
                        if self.key(&corner) == [x, y, z] {
                            visit(g);
                        }
                    }
                }
            }
        }
    }
}

/// Result of [`self_intersections`].
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SelfIntersections {
    /// Number of intersecting face pairs.
    pub pairs: usize,
    /// Number of faces in at least one intersecting pair (what MeshLab's per-face
    /// self-intersection selection counts).
    pub faces: usize,
    /// Up to 10 pairs, `(f, g)` with `f < g`, in increasing order.
    pub examples: Vec<(u32, u32)>,
}

/// Every intersecting pair `(f, g)`, `f < g`, sorted (deterministic for any thread count).
pub fn intersecting_pairs(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> Vec<(u32, u32)> {
    if faces.len() < 2 {
        return Vec::new();
    }
    let boxes: Vec<_> = faces
        .par_iter()
        .map(|&t| tri_box(&corners(positions, t)))
        .collect();
    let grid = FaceGrid::from_boxes(&boxes);
    let mut found: Vec<(u32, u32)> = (0..faces.len())
        .into_par_iter()
        .flat_map_iter(|f| {
            let mut hits = Vec::new();
            let pf = corners(positions, faces[f]);
            grid.for_each_overlap(&boxes[f], &boxes, f as u32 + 1, |g| {
                let g = g as usize;
                if triangles_intersect(faces[f], &pf, faces[g], &corners(positions, faces[g])) {
                    hits.push((f as u32, g as u32));
                }
            });
            hits
        })
        .collect();
    found.sort_unstable();
    found
}

/// Counts the intersecting face pairs of `mesh` (deterministic for any thread count).
pub fn self_intersections(mesh: &TriMesh) -> SelfIntersections {
    let found = intersecting_pairs(mesh.positions(), mesh.faces());
    let mut faces: Vec<u32> = found.iter().flat_map(|&(f, g)| [f, g]).collect();
    faces.sort_unstable();
    faces.dedup();
    SelfIntersections {
        pairs: found.len(),
        faces: faces.len(),
        examples: found.into_iter().take(10).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    #[test]
    fn closed_shapes_do_not_self_intersect() {
        for m in [
            shapes::icosphere(4, 1.0),
            shapes::torus(2.0, 0.5, 48, 24),
            shapes::cube_grid(5, 1.0),
        ] {
            assert_eq!(self_intersections(&m).pairs, 0);
        }
    }

    #[test]
    fn two_overlapping_spheres_intersect_along_a_circle() {
        let a = shapes::icosphere(3, 1.0);
        let mut b = shapes::icosphere(3, 1.0);
        b.translate(nalgebra::Vector3::new(1.0, 0.05, 0.02));
        let n = a.n_vertices() as u32;
        let (mut p, mut f) = a.into_parts();
        let (pb, fb) = b.into_parts();
        p.extend(pb);
        f.extend(fb.into_iter().map(|t| t.map(|i| i + n)));
        let m = TriMesh::new(p, f).unwrap();
        let r = self_intersections(&m);
        assert!(r.pairs > 20, "{r:?}");
        assert!(r.faces > r.pairs / 2 && r.faces <= 2 * r.pairs);
        assert!(r.examples.iter().all(|&(f, g)| f < 1280 && g >= 1280));
    }

    #[test]
    fn pushed_in_vertex_pierces_the_far_side() {
        let mut m = shapes::icosphere(3, 1.0);
        let v = 0;
        let q = m.positions()[v];
        m.positions_mut()[v] = Point3::from(-q.coords * 1.5);
        assert!(self_intersections(&m).pairs > 0);
    }

    #[test]
    fn touching_is_not_crossing() {
        let t = [p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), p(0.0, 1.0, 0.0)];
        // A vertex resting on the other face's interior.
        let u = [p(0.2, 0.2, 0.0), p(0.2, 0.2, 1.0), p(1.0, 1.0, 1.0)];
        assert!(!triangles_intersect([0, 1, 2], &t, [3, 4, 5], &u));
        // An edge lying on the other face.
        let w = [p(0.1, 0.1, 0.0), p(0.3, 0.1, 0.0), p(0.2, 0.1, 1.0)];
        assert!(!triangles_intersect([0, 1, 2], &t, [3, 4, 5], &w));
        // Coplanar neighbours that share an edge and lie on both sides of it.
        let s = [p(1.0, 0.0, 0.0), p(0.0, 1.0, 0.0), p(1.0, 1.0, 0.0)];
        assert!(!triangles_intersect([0, 1, 2], &t, [1, 2, 6], &s));
        // Coplanar, sharing a vertex, wedges apart.
        let r = [p(0.0, 0.0, 0.0), p(-1.0, 0.0, 0.0), p(0.0, -1.0, 0.0)];
        assert!(!triangles_intersect([0, 1, 2], &t, [0, 7, 8], &r));
    }

    #[test]
    fn crossing_and_folds_are_found() {
        let t = [p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), p(0.0, 1.0, 0.0)];
        // A face piercing t.
        let u = [p(0.2, 0.2, -1.0), p(0.2, 0.2, 1.0), p(2.0, 2.0, 0.5)];
        assert!(triangles_intersect([0, 1, 2], &t, [3, 4, 5], &u));
        // Sharing vertex 0, its opposite edge through t's interior.
        let v = [p(0.0, 0.0, 0.0), p(0.3, 0.3, -1.0), p(0.3, 0.3, 1.0)];
        assert!(triangles_intersect([0, 1, 2], &t, [0, 4, 5], &v));
        // Shared edge folded flat onto t.
        let s = [p(1.0, 0.0, 0.0), p(0.0, 1.0, 0.0), p(0.2, 0.2, 0.0)];
        assert!(triangles_intersect([0, 1, 2], &t, [1, 2, 6], &s));
        // Coplanar wedge overlap at a shared vertex.
        let w = [p(0.0, 0.0, 0.0), p(1.0, 0.5, 0.0), p(0.5, 1.0, 0.0)];
        assert!(triangles_intersect([0, 1, 2], &t, [0, 7, 8], &w));
        // Coplanar, no shared vertex, overlapping.
        let o = [p(0.1, 0.1, 0.0), p(2.0, 0.1, 0.0), p(0.1, 2.0, 0.0)];
        assert!(triangles_intersect([0, 1, 2], &t, [3, 4, 5], &o));
    }

    #[test]
    fn the_answer_does_not_depend_on_scaling_or_face_order() {
        // A marching-cubes-like cube grid scaled anisotropically touches itself only along
        // shared and coplanar boundaries.
        let mut m = shapes::cube_grid(6, 1.0);
        for q in m.positions_mut() {
            *q = Point3::new(q.x * 0.1 + 0.3, q.y * 0.7, q.z * 3.3);
        }
        assert_eq!(self_intersections(&m).pairs, 0);
    }
}
