//! Self-intersection test: which pairs of faces of a mesh cross each other.
//!
//! What it computes: the number of face pairs whose triangles intersect, for the check that FEM
//! meshers and 3D printers make before they accept a surface.
//!
//! How: a uniform grid over the triangles' bounding boxes finds candidate pairs (each pair is
//! tested in exactly one cell: the one holding the lower corner of the two boxes' overlap), and
//! an exact-in-structure segment/triangle test decides: two non-coplanar triangles intersect iff an
//! edge of one pierces the other. Pairs that share an edge are skipped (they meet along it by
//! construction); pairs that share one vertex are tested with the edges opposite to that vertex
//! (an edge through the shared vertex can meet the other triangle only there). Coplanar overlaps
//! are not counted (a fold-over shows up as a flipped face instead).
//!
//! Assumptions: orientation signs are computed in `f64` without exact predicates, so triangles
//! that touch within round-off may go either way.

use super::TriMesh;
use nalgebra::Point3;
use rayon::prelude::*;

/// Signed volume of the tetrahedron (a, b, c, d), times 6.
#[inline]
fn orient(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>, d: &Point3<f64>) -> f64 {
    (b - a).cross(&(c - a)).dot(&(d - a))
}

/// True when segment pq crosses (or touches) triangle abc; false for a segment in its plane.
fn segment_hits_triangle(p: &Point3<f64>, q: &Point3<f64>, t: &[Point3<f64>; 3]) -> bool {
    let s1 = orient(&t[0], &t[1], &t[2], p);
    let s2 = orient(&t[0], &t[1], &t[2], q);
    if (s1 > 0.0 && s2 > 0.0) || (s1 < 0.0 && s2 < 0.0) || (s1 == 0.0 && s2 == 0.0) {
        return false;
    }
    let e0 = orient(p, q, &t[0], &t[1]);
    let e1 = orient(p, q, &t[1], &t[2]);
    let e2 = orient(p, q, &t[2], &t[0]);
    (e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0) || (e0 <= 0.0 && e1 <= 0.0 && e2 <= 0.0)
}

/// True when faces `f` and `g` of `mesh` intersect (see the module docs for shared vertices).
pub fn faces_intersect(mesh: &TriMesh, f: usize, g: usize) -> bool {
    let (tf, tg) = (mesh.faces()[f], mesh.faces()[g]);
    let shared: Vec<(usize, usize)> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .filter(|&(i, j)| tf[i] == tg[j])
        .collect();
    let (pf, pg) = (mesh.triangle(f), mesh.triangle(g));
    match shared.len() {
        0 => (0..3).any(|k| {
            segment_hits_triangle(&pf[k], &pf[(k + 1) % 3], &pg)
                || segment_hits_triangle(&pg[k], &pg[(k + 1) % 3], &pf)
        }),
        1 => {
            let (i, j) = shared[0];
            segment_hits_triangle(&pf[(i + 1) % 3], &pf[(i + 2) % 3], &pg)
                || segment_hits_triangle(&pg[(j + 1) % 3], &pg[(j + 2) % 3], &pf)
        }
        _ => false,
    }
}

/// Result of [`self_intersections`].
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SelfIntersections {
    /// Number of intersecting face pairs.
    pub pairs: usize,
    /// Up to 10 of them, `(f, g)` with `f < g`, in increasing order.
    pub examples: Vec<(u32, u32)>,
}

/// Counts the intersecting face pairs of `mesh` (deterministic for any thread count).
pub fn self_intersections(mesh: &TriMesh) -> SelfIntersections {
    let nf = mesh.n_faces();
    if nf < 2 {
        return SelfIntersections {
            pairs: 0,
            examples: vec![],
        };
    }
    let boxes: Vec<(Point3<f64>, Point3<f64>)> = (0..nf)
        .into_par_iter()
        .map(|f| {
            let [a, b, c] = mesh.triangle(f);
            (a.inf(&b).inf(&c), a.sup(&b).sup(&c))
        })
        .collect();
    let mean_extent = boxes.iter().map(|(lo, hi)| (hi - lo).max()).sum::<f64>() / nf as f64;
    let (lo, hi) = super::bounding_box(mesh).expect("non-empty mesh");
    let diag = (hi - lo).max().max(f64::MIN_POSITIVE);
    // Cells about twice the typical triangle, but at most 2^20 per axis.
    let cell = (2.0 * mean_extent).max(diag / (1 << 20) as f64);
    let key = |p: &Point3<f64>| -> [i64; 3] {
        let r = (p - lo) / cell;
        [r.x.floor() as i64, r.y.floor() as i64, r.z.floor() as i64]
    };
    let mut entries: Vec<([i64; 3], u32)> = Vec::with_capacity(nf * 2);
    for (f, (a, b)) in boxes.iter().enumerate() {
        let (ka, kb) = (key(a), key(b));
        for x in ka[0]..=kb[0] {
            for y in ka[1]..=kb[1] {
                for z in ka[2]..=kb[2] {
                    entries.push(([x, y, z], f as u32));
                }
            }
        }
    }
    entries.par_sort_unstable();
    let mut groups: Vec<(usize, usize)> = Vec::new();
    let mut s = 0;
    for i in 1..=entries.len() {
        if i == entries.len() || entries[i].0 != entries[s].0 {
            if i - s > 1 {
                groups.push((s, i));
            }
            s = i;
        }
    }
    let mut found: Vec<(u32, u32)> = groups
        .par_iter()
        .flat_map_iter(|&(s, e)| {
            let cell_key = entries[s].0;
            let mut hits = Vec::new();
            for i in s..e {
                for j in i + 1..e {
                    let (f, g) = (entries[i].1 as usize, entries[j].1 as usize);
                    let (bf, bg) = (&boxes[f], &boxes[g]);
                    let olo = bf.0.sup(&bg.0);
                    let ohi = bf.1.inf(&bg.1);
                    if olo.x > ohi.x || olo.y > ohi.y || olo.z > ohi.z || key(&olo) != cell_key {
                        continue;
                    }
                    if faces_intersect(mesh, f, g) {
                        hits.push((f.min(g) as u32, f.max(g) as u32));
                    }
                }
            }
            hits
        })
        .collect();
    found.sort_unstable();
    SelfIntersections {
        pairs: found.len(),
        examples: found.into_iter().take(10).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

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
        assert!(r.examples.iter().all(|&(f, g)| f < 1280 && g >= 1280));
    }

    #[test]
    fn pushed_in_vertex_pierces_the_far_side() {
        let mut m = shapes::icosphere(3, 1.0);
        // Push one vertex through the sphere to the other side.
        let v = 0;
        let p = m.positions()[v];
        m.positions_mut()[v] = Point3::from(-p.coords * 1.5);
        assert!(self_intersections(&m).pairs > 0);
    }
}
