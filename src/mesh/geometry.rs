//! Whole-mesh and per-face geometric quantities.
//!
//! What it computes: face areas, centroids and unit normals, area-weighted vertex normals,
//! mean edge length, total area, the signed enclosed volume (thesis eq. 6-21/6-22),
//! barycentric vertex areas and the cotangent-Laplacian mean curvature (eq. 6-19/6-20).
//! Whole-mesh functions run in parallel with rayon and give the same result for any thread
//! count (every reduction is done in a fixed order).

use super::TriMesh;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Twice the area vector of a triangle: `(b - a) x (c - a)`.
#[inline]
pub fn triangle_cross(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Vector3<f64> {
    (b - a).cross(&(c - a))
}

/// Unit normal of a triangle; the zero vector for a zero-area (degenerate) triangle.
#[inline]
pub fn triangle_normal(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Vector3<f64> {
    let n = triangle_cross(a, b, c);
    let l = n.norm();
    if l > 0.0 && l.is_finite() {
        n / l
    } else {
        Vector3::zeros()
    }
}

/// Area of face `f`.
#[inline]
pub fn face_area(mesh: &TriMesh, f: usize) -> f64 {
    let [a, b, c] = mesh.triangle(f);
    0.5 * triangle_cross(&a, &b, &c).norm()
}

/// Unit normal of face `f` (zero for a degenerate face).
#[inline]
pub fn face_normal(mesh: &TriMesh, f: usize) -> Vector3<f64> {
    let [a, b, c] = mesh.triangle(f);
    triangle_normal(&a, &b, &c)
}

/// Centroid of face `f`.
#[inline]
pub fn face_centroid(mesh: &TriMesh, f: usize) -> Point3<f64> {
    let [a, b, c] = mesh.triangle(f);
    Point3::from((a.coords + b.coords + c.coords) / 3.0)
}

/// Areas of all faces.
pub fn face_areas(mesh: &TriMesh) -> Vec<f64> {
    (0..mesh.n_faces())
        .into_par_iter()
        .map(|f| face_area(mesh, f))
        .collect()
}

/// Unit normals of all faces (zero for degenerate faces).
pub fn face_normals(mesh: &TriMesh) -> Vec<Vector3<f64>> {
    (0..mesh.n_faces())
        .into_par_iter()
        .map(|f| face_normal(mesh, f))
        .collect()
}

/// `v / |v|`, or `fallback` when `v` is zero or not finite.
#[inline]
pub fn normalize_or(v: Vector3<f64>, fallback: Vector3<f64>) -> Vector3<f64> {
    let l = v.norm();
    if l > 0.0 && l.is_finite() {
        v / l
    } else {
        fallback
    }
}

/// The mean distance between the centroids of edge-adjacent faces (each interior edge counted
/// once): the spatial kernel width sigma_c of bilateral normal filtering (Zheng et al. 2011;
/// thesis eq. 5-2). `None` when no face has a neighbour.
pub fn mean_adjacent_centroid_distance(
    centroids: &[Point3<f64>],
    face_neighbors: &[[u32; 3]],
) -> Option<f64> {
    let (mut sum, mut count) = (0.0, 0usize);
    for (f, nbs) in face_neighbors.iter().enumerate() {
        for &g in nbs {
            if g != crate::mesh::topology::NONE && (g as usize) > f {
                sum += (centroids[f] - centroids[g as usize]).norm();
                count += 1;
            }
        }
    }
    (count > 0).then(|| sum / count as f64)
}

/// Centroids of all faces.
pub fn face_centroids(mesh: &TriMesh) -> Vec<Point3<f64>> {
    (0..mesh.n_faces())
        .into_par_iter()
        .map(|f| face_centroid(mesh, f))
        .collect()
}

/// Area-weighted unit vertex normals (thesis eq. 6-9 with w_j = area): the normalised sum of
/// the unweighted cross products of the incident faces. Isolated vertices get zero.
pub fn vertex_normals(mesh: &TriMesh) -> Vec<Vector3<f64>> {
    vertex_normals_of(mesh.positions(), mesh.faces())
}

/// [`vertex_normals`] of a position array and a face list.
pub fn vertex_normals_of(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> Vec<Vector3<f64>> {
    let mut acc = vec![Vector3::zeros(); positions.len()];
    for tri in faces {
        let [a, b, c] = tri.map(|i| positions[i as usize]);
        let n = triangle_cross(&a, &b, &c);
        for &v in tri {
            acc[v as usize] += n;
        }
    }
    acc.par_iter_mut().for_each(|n| {
        let l = n.norm();
        *n = if l > 0.0 { *n / l } else { Vector3::zeros() };
    });
    acc
}

/// Mean length over the unique edges of the mesh (0 for an empty mesh).
pub fn mean_edge_length(mesh: &TriMesh) -> f64 {
    let mut edges: Vec<(u32, u32)> = Vec::with_capacity(mesh.n_faces() * 3);
    for t in mesh.faces() {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                edges.push((a.min(b), a.max(b)));
            }
        }
    }
    edges.par_sort_unstable();
    edges.dedup();
    if edges.is_empty() {
        return 0.0;
    }
    let p = mesh.positions();
    let sum: f64 = edges
        .iter()
        .map(|&(a, b)| (p[a as usize] - p[b as usize]).norm())
        .sum();
    sum / edges.len() as f64
}

/// Total surface area.
pub fn total_area(mesh: &TriMesh) -> f64 {
    face_areas(mesh).iter().sum()
}

/// Signed enclosed volume, the sum of the signed tetrahedra spanned by the origin and each
/// face (thesis eq. 6-21/6-22). Positive for a closed, outward-oriented surface. To limit
/// round-off on meshes far from the origin the tetrahedra are spanned from the bounding-box
/// centre, which leaves the result of a closed mesh unchanged.
pub fn signed_volume(mesh: &TriMesh) -> f64 {
    signed_volume_of(mesh.positions(), mesh.faces())
}

/// [`signed_volume`] of a position array and a face list.
pub fn signed_volume_of(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> f64 {
    let Some(&first) = positions.first() else {
        return 0.0;
    };
    let (lo, hi) = positions
        .iter()
        .fold((first, first), |(lo, hi), q| (lo.inf(q), hi.sup(q)));
    let o = nalgebra::center(&lo, &hi);
    let per_face: Vec<f64> = faces
        .par_iter()
        .map(|tri| {
            let [a, b, c] = tri.map(|i| positions[i as usize]);
            let (a, b, c) = (a - o, b - o, c - o);
            a.dot(&b.cross(&c)) / 6.0
        })
        .collect();
    per_face.iter().sum()
}

/// Axis-aligned bounding box `(min, max)`, or `None` for a mesh without vertices.
pub fn bounding_box(mesh: &TriMesh) -> Option<(Point3<f64>, Point3<f64>)> {
    let p = mesh.positions();
    let first = *p.first()?;
    let (mut lo, mut hi) = (first, first);
    for q in p {
        lo = lo.inf(q);
        hi = hi.sup(q);
    }
    Some((lo, hi))
}

/// Barycentric vertex areas: each face gives a third of its area to each of its corners.
pub fn vertex_areas(mesh: &TriMesh) -> Vec<f64> {
    let areas = face_areas(mesh);
    let mut va = vec![0.0; mesh.n_vertices()];
    for (tri, a) in mesh.faces().iter().zip(&areas) {
        for &v in tri {
            va[v as usize] += a / 3.0;
        }
    }
    va
}

/// Cotangent-Laplacian mean-curvature vectors K(v) (thesis eq. 6-19):
/// `K(v) = 1/(2 area(v)) * sum_i (cot alpha_i + cot beta_i) (x - x_i)`, with barycentric
/// vertex areas. For a sphere of radius r, |K| = 2/r.
pub fn mean_curvature_vectors(mesh: &TriMesh) -> Vec<Vector3<f64>> {
    let p = mesh.positions();
    let mut acc = vec![Vector3::zeros(); mesh.n_vertices()];
    for tri in mesh.faces() {
        for k in 0..3 {
            // Corner k is opposite edge (i, j); its cotangent weights that edge.
            let (o, i, j) = (
                tri[k] as usize,
                tri[(k + 1) % 3] as usize,
                tri[(k + 2) % 3] as usize,
            );
            let u = p[i] - p[o];
            let v = p[j] - p[o];
            let cross = u.cross(&v).norm();
            if cross <= f64::EPSILON * u.norm() * v.norm() {
                continue;
            }
            let cot = u.dot(&v) / cross;
            let d = p[i] - p[j];
            acc[i] += cot * d;
            acc[j] -= cot * d;
        }
    }
    let va = vertex_areas(mesh);
    acc.iter()
        .zip(&va)
        .map(|(k, &a)| {
            if a > 0.0 {
                k / (2.0 * a)
            } else {
                Vector3::zeros()
            }
        })
        .collect()
}

/// Unsigned mean curvature per vertex, kappa_H = |K(v)| / 2 (thesis eq. 6-20); 1/r on a sphere.
pub fn mean_curvature(mesh: &TriMesh) -> Vec<f64> {
    mean_curvature_vectors(mesh)
        .iter()
        .map(|k| k.norm() / 2.0)
        .collect()
}

/// Signed mean curvature per vertex: kappa_H with the sign of K(v) . n(v), positive where the
/// surface is convex (a sphere with outward normals has +1/r everywhere).
pub fn signed_mean_curvature(mesh: &TriMesh) -> Vec<f64> {
    let n = vertex_normals(mesh);
    mean_curvature_vectors(mesh)
        .iter()
        .zip(&n)
        .map(|(k, n)| {
            let h = k.norm() / 2.0;
            if k.dot(n) < 0.0 { -h } else { h }
        })
        .collect()
}

/// Test fixtures shared by unit tests across modules.
#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;

    /// The unit cube [0,1]^3, 12 outward triangles.
    pub fn unit_cube() -> TriMesh {
        crate::mesh::shapes::cube(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn unit_cube_volume_and_area() {
        let m = tests_support::unit_cube();
        assert!((signed_volume(&m) - 1.0).abs() < 1e-12);
        assert!((total_area(&m) - 6.0).abs() < 1e-12);
    }

    #[test]
    fn sphere_area_volume_curvature() {
        let r = 2.0;
        let m = shapes::icosphere(5, r);
        let a = total_area(&m);
        let v = signed_volume(&m);
        let pi = std::f64::consts::PI;
        assert!((a / (4.0 * pi * r * r) - 1.0).abs() < 2e-3, "area {a}");
        assert!(
            (v / (4.0 / 3.0 * pi * r.powi(3)) - 1.0).abs() < 3e-3,
            "volume {v}"
        );
        let h = signed_mean_curvature(&m);
        let mean = h.iter().sum::<f64>() / h.len() as f64;
        assert!((mean * r - 1.0).abs() < 1e-2, "mean curvature {mean}");
        let worst = h.iter().map(|&x| (x * r - 1.0).abs()).fold(0.0, f64::max);
        assert!(worst < 0.2, "worst relative curvature error {worst}");
    }

    #[test]
    fn degenerate_face_has_zero_normal() {
        let m = TriMesh::new(
            vec![
                Point3::origin(),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(2.0, 0.0, 0.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        assert_eq!(face_normal(&m, 0), Vector3::zeros());
        assert_eq!(face_area(&m, 0), 0.0);
    }
}
