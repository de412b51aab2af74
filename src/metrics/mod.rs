//! The nine evaluation metrics of Hurtado (2018), thesis section 6.2, comparing a result mesh
//! M' (for example a denoised surface) with a reference ("desired") mesh M.
//!
//! What it computes: [`compare`] returns a [`MetricsReport`] with
//!
//! | field | thesis | definition |
//! |---|---|---|
//! | `mean_vertex_distance` | eq. 6-5 | `sum_i area(v'_i) dist(x'_i, T) / A'`, T the nearest reference triangle |
//! | `l2_vertex` | eq. 6-13 | `sqrt(sum_i area(v'_i) dist(x'_i, T)^2 / A')` |
//! | `mean_quadric` | eq. 6-6..6-8 | `sum_i area(v'_i) Q^v(x'_i) / A'`, `Q^v(x) = sum_{f in N_f(v)} area(f) (n_f . x + d_f)^2`, v the nearest reference vertex |
//! | `tangential` | eq. 6-9..6-11 | `sum_i area(v'_i) |n_v - n'_i| / A'`, area-weighted unit vertex normals, v the nearest reference vertex |
//! | `l2_normal` | eq. 6-14 | `sqrt(sum_j area(f'_j) |n_f - n'_j|^2 / A')`, f the reference face nearest to the centroid of f'_j |
//! | `msae_deg` | eq. 6-16 | `(1/n'_f) sum_j acos(n_f . n'_j)`, in degrees, same f as above |
//! | `mean_curvature` | eq. 6-17/6-18 with kappa_H of 6-19/6-20 | `sum_i area(v'_i) |kappa_H(v) - kappa_H(v'_i)| / A'`, v the nearest reference vertex |
//! | `area_error` | section 6.2.8 | `|A' - A| / A` |
//! | `volume_error` | eq. 6-21/6-22 | `|V' - V| / |V|` |
//!
//! `area(v)` is the barycentric vertex area, `A'` the total area of M' (the sum of the vertex
//! areas), normals are unit length. All metrics are one-sided (result to reference) as in
//! the thesis, and 0 when the two meshes are equal.
//!
//! Nearest triangle: exact point-triangle projection on a `parry3d-f64` BVH built once per
//! reference. Nearest vertex: an exact `kiddo` k-d tree query. Queries run in parallel with
//! rayon; every sum is taken sequentially in element order, so results are bit-identical for
//! any thread count.
//!
//! References: J. Hurtado, "Mesh denoising using adaptive patches", MSc thesis, PUC-Rio,
//! 2018, section 6.2; Cignoni, Rocchini, Scopigno, "Metro: measuring error on simplified
//! surfaces", CGF 1998 (mean distance); Garland, Heckbert, "Surface simplification using
//! quadric error metrics", SIGGRAPH 1997; Kim, Kim, Kim, "Discrete differential error metric
//! for surface simplification", PG 2002 (tangential and curvature errors); Belyaev, Ohtake,
//! "A comparison of mesh smoothing methods", 2003 (L2 vertex/normal errors); Meyer, Desbrun,
//! Schroeder, Barr, "Discrete differential-geometry operators for triangulated 2-manifolds",
//! 2003 (cotangent mean curvature).

use crate::mesh::{
    TriMesh, face_areas, face_centroids, face_normals, mean_curvature, signed_volume, vertex_areas,
    vertex_normals,
};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Vector as PVec;
use parry3d_f64::shape::{CompositeShapeRef, TriMesh as ParryMesh};
use rayon::prelude::*;
use serde::Serialize;

/// Errors of the metrics: meshes the metrics are not defined for.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum MetricsError {
    /// A mesh has no faces (which one is named).
    #[error("the {0} mesh has no faces; metrics need at least one triangle")]
    Empty(&'static str),
    /// The result mesh has zero total area (all faces degenerate).
    #[error("the {0} mesh has zero total area; area-weighted metrics are undefined")]
    ZeroArea(&'static str),
}

/// The nine metrics of thesis section 6.2 plus the sizes they were computed from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricsReport {
    /// Eq. 6-5: area-weighted mean distance from the result vertices to the reference surface.
    pub mean_vertex_distance: f64,
    /// Eq. 6-13: area-weighted RMS distance from the result vertices to the reference surface.
    pub l2_vertex: f64,
    /// Eq. 6-8: area-weighted mean quadric error (squared length times area).
    pub mean_quadric: f64,
    /// Eq. 6-16: mean angle between result face normals and nearest reference face normals, degrees.
    pub msae_deg: f64,
    /// Eq. 6-14: area-weighted RMS of the face-normal difference vectors.
    pub l2_normal: f64,
    /// Eq. 6-11: area-weighted mean length of the vertex-normal difference vectors.
    pub tangential: f64,
    /// Eq. 6-18: area-weighted mean absolute difference of the mean curvature kappa_H (eq. 6-20).
    pub mean_curvature: f64,
    /// |A' - A| / A.
    pub area_error: f64,
    /// |V' - V| / |V| (eq. 6-22 volumes).
    pub volume_error: f64,
    /// Largest vertex-to-reference distance (the one-sided Hausdorff distance over vertices).
    pub max_vertex_distance: f64,
    pub result_vertices: usize,
    pub result_faces: usize,
    pub reference_vertices: usize,
    pub reference_faces: usize,
    pub result_area: f64,
    pub reference_area: f64,
    pub result_volume: f64,
    pub reference_volume: f64,
}

impl MetricsReport {
    /// The nine metrics as `(name, value)` pairs in the order of the table above.
    pub fn metrics(&self) -> [(&'static str, f64); 9] {
        [
            ("mean_vertex_distance", self.mean_vertex_distance),
            ("l2_vertex", self.l2_vertex),
            ("mean_quadric", self.mean_quadric),
            ("msae_deg", self.msae_deg),
            ("l2_normal", self.l2_normal),
            ("tangential", self.tangential),
            ("mean_curvature", self.mean_curvature),
            ("area_error", self.area_error),
            ("volume_error", self.volume_error),
        ]
    }
}

#[inline]
fn pv(p: &Point3<f64>) -> PVec {
    PVec::new(p.x, p.y, p.z)
}

/// Exact nearest-triangle queries on a fixed reference mesh (a `parry3d-f64` BVH).
pub struct NearestTriangle {
    mesh: ParryMesh,
}

impl NearestTriangle {
    /// Builds the BVH of `reference`. Errors if it has no faces.
    pub fn new(reference: &TriMesh) -> Result<Self, MetricsError> {
        if reference.is_empty() {
            return Err(MetricsError::Empty("reference"));
        }
        let verts = reference.positions().iter().map(pv).collect();
        let mesh = ParryMesh::new(verts, reference.faces().to_vec())
            .map_err(|_| MetricsError::Empty("reference"))?;
        Ok(NearestTriangle { mesh })
    }

    /// The nearest reference face to `p` and the distance to it (exact projection).
    #[inline]
    pub fn nearest(&self, p: &Point3<f64>) -> (u32, f64) {
        let q = pv(p);
        match CompositeShapeRef(&self.mesh).project_local_point(q, f64::MAX, false) {
            Some((face, proj)) => (face, (proj.point - q).length()),
            None => (0, f64::INFINITY),
        }
    }

    /// Like [`NearestTriangle::nearest`], with a known upper bound on the distance (for
    /// example the distance to a mesh vertex used by a face) that prunes the BVH search.
    /// Still exact: if nothing is found within the bound, the unbounded search runs.
    #[inline]
    pub fn nearest_within(&self, p: &Point3<f64>, bound: f64) -> (u32, f64) {
        let q = pv(p);
        let max = bound * (1.0 + 1e-9) + f64::MIN_POSITIVE;
        match CompositeShapeRef(&self.mesh).project_local_point(q, max, false) {
            Some((face, proj)) => (face, (proj.point - q).length()),
            None => self.nearest(p),
        }
    }

    /// Nearest faces and distances for many points, in parallel, in input order.
    pub fn nearest_many(&self, points: &[Point3<f64>]) -> Vec<(u32, f64)> {
        points.par_iter().map(|p| self.nearest(p)).collect()
    }
}

/// Exact nearest-vertex queries on a fixed point set (a `kiddo` k-d tree).
pub struct NearestVertex {
    tree: ImmutableKdTree<f64, 3>,
}

impl NearestVertex {
    /// Builds the tree of `points` (at least one point).
    pub fn new(points: &[Point3<f64>]) -> Result<Self, MetricsError> {
        let pts: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree =
            ImmutableKdTree::new_from_slice(&pts).map_err(|_| MetricsError::Empty("reference"))?;
        Ok(NearestVertex { tree })
    }

    /// Index of the nearest point to `p` and its squared distance.
    #[inline]
    pub fn nearest(&self, p: &Point3<f64>) -> (u32, f64) {
        let r = self
            .tree
            .query(&[p.x, p.y, p.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        (r.item, r.distance)
    }

    /// Nearest point indices for many points, in parallel, in input order.
    pub fn nearest_many(&self, points: &[Point3<f64>]) -> Vec<u32> {
        points.par_iter().map(|p| self.nearest(p).0).collect()
    }
}

/// Distance from each point to the nearest triangle of `reference` (exact), in input order.
/// Used for the distance from a denoised surface to its marching-cubes surface.
pub fn nearest_distances(
    points: &[Point3<f64>],
    reference: &TriMesh,
) -> Result<Vec<f64>, MetricsError> {
    let bvh = NearestTriangle::new(reference)?;
    Ok(points.par_iter().map(|p| bvh.nearest(p).1).collect())
}

/// Summary of a set of distances: weighted mean, weighted 95th percentile and maximum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DistanceStats {
    /// Weighted mean (area-weighted when built by [`DistanceStats::of_mesh`]).
    pub mean: f64,
    /// Weighted 95th percentile: the smallest distance d such that the weight of the
    /// distances <= d is at least 95% of the total.
    pub p95: f64,
    /// Largest distance.
    pub max: f64,
}

impl DistanceStats {
    /// Statistics of `distances` with `weights` (same length, >= 0). With all weights zero
    /// (or no distances) every field is 0.
    pub fn weighted(distances: &[f64], weights: &[f64]) -> DistanceStats {
        assert_eq!(distances.len(), weights.len(), "one weight per distance");
        let total: f64 = weights.iter().sum();
        let max = distances.iter().copied().fold(0.0, f64::max);
        if distances.is_empty() || total <= 0.0 {
            return DistanceStats {
                mean: 0.0,
                p95: 0.0,
                max,
            };
        }
        let mean = distances
            .iter()
            .zip(weights)
            .map(|(d, w)| d * w)
            .sum::<f64>()
            / total;
        let mut order: Vec<u32> = (0..distances.len() as u32).collect();
        order.par_sort_unstable_by(|&a, &b| {
            distances[a as usize]
                .total_cmp(&distances[b as usize])
                .then(a.cmp(&b))
        });
        let target = 0.95 * total;
        let mut acc = 0.0;
        let mut p95 = max;
        for &i in &order {
            acc += weights[i as usize];
            if acc >= target {
                p95 = distances[i as usize];
                break;
            }
        }
        DistanceStats { mean, p95, max }
    }

    /// Distances from the vertices of `mesh` to the surface of `reference`, weighted by the
    /// barycentric vertex areas of `mesh` (so `mean` is eq. 6-5).
    pub fn of_mesh(mesh: &TriMesh, reference: &TriMesh) -> Result<DistanceStats, MetricsError> {
        let d = nearest_distances(mesh.positions(), reference)?;
        Ok(DistanceStats::weighted(&d, &vertex_areas(mesh)))
    }

    /// [`DistanceStats::of_mesh`] against a reference whose BVH is built already (a pipeline
    /// measures every stage against the same marching-cubes surface). With `matching`, the
    /// reference's positions of a mesh with the same vertices (a denoised surface and the one
    /// it was smoothed from), each vertex's distance to its own counterpart bounds its search,
    /// which prunes the BVH without changing the result.
    pub fn of_mesh_to(
        mesh: &TriMesh,
        reference: &NearestTriangle,
        matching: Option<&[Point3<f64>]>,
    ) -> DistanceStats {
        let p = mesh.positions();
        let d: Vec<f64> = match matching.filter(|q| q.len() == p.len()) {
            Some(q) => p
                .par_iter()
                .zip(q)
                .map(|(a, b)| reference.nearest_within(a, (a - b).norm()).1)
                .collect(),
            None => p.par_iter().map(|a| reference.nearest(a).1).collect(),
        };
        DistanceStats::weighted(&d, &vertex_areas(mesh))
    }
}

/// Faces around each vertex as CSR `(offsets, faces)`, faces in increasing order.
fn vertex_faces_csr(mesh: &TriMesh) -> (Vec<u32>, Vec<u32>) {
    let n = mesh.n_vertices();
    let mut off = vec![0u32; n + 1];
    for t in mesh.faces() {
        for &v in t {
            off[v as usize + 1] += 1;
        }
    }
    for i in 0..n {
        off[i + 1] += off[i];
    }
    let mut fill = off.clone();
    let mut list = vec![0u32; off[n] as usize];
    for (f, t) in mesh.faces().iter().enumerate() {
        for &v in t {
            list[fill[v as usize] as usize] = f as u32;
            fill[v as usize] += 1;
        }
    }
    (off, list)
}

/// The angle between two unit vectors in degrees, `acos(a . b)` of eq. 6-16 evaluated as
/// `atan2(|a x b|, a . b)`, which is accurate for small angles too (acos loses half the
/// digits near 1). A zero normal (degenerate face) gives 0.
#[inline]
fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b)).to_degrees()
}

/// Computes the nine metrics of thesis section 6.2 for `result` (M') against `reference` (M).
/// See the module documentation for the formulas.
///
/// Errors: either mesh has no faces, or the result has zero area.
pub fn compare(result: &TriMesh, reference: &TriMesh) -> Result<MetricsReport, MetricsError> {
    if result.is_empty() {
        return Err(MetricsError::Empty("result"));
    }
    let bvh = NearestTriangle::new(reference)?;
    let kd = NearestVertex::new(reference.positions())?;

    // Result-side quantities.
    let r_face_area = face_areas(result);
    let r_area: f64 = r_face_area.iter().sum();
    if r_area <= 0.0 {
        return Err(MetricsError::ZeroArea("result"));
    }
    let r_vertex_area = vertex_areas(result);
    let r_face_normal = face_normals(result);
    let r_vertex_normal = vertex_normals(result);
    let r_curv = mean_curvature(result);
    let r_centroid = face_centroids(result);

    // Reference-side quantities.
    let m_face_area = face_areas(reference);
    let m_area: f64 = m_face_area.iter().sum();
    let m_face_normal = face_normals(reference);
    let m_vertex_normal = vertex_normals(reference);
    let m_curv = mean_curvature(reference);
    let (vf_off, vf_list) = vertex_faces_csr(reference);
    let m_pos = reference.positions();
    let m_faces = reference.faces();

    // Per result vertex: (distance to the nearest triangle, quadric, normal error, curvature error).
    let per_vertex: Vec<[f64; 4]> = result
        .positions()
        .par_iter()
        .enumerate()
        .map(|(i, x)| {
            let (v, d2) = kd.nearest(x);
            let v = v as usize;
            // The nearest vertex bounds the distance to the surface when it has faces.
            let (_, dist) = if vf_off[v + 1] > vf_off[v] {
                bvh.nearest_within(x, d2.sqrt())
            } else {
                bvh.nearest(x)
            };
            let mut q = 0.0;
            for &f in &vf_list[vf_off[v] as usize..vf_off[v + 1] as usize] {
                let f = f as usize;
                let n = m_face_normal[f];
                let xk = m_pos[m_faces[f][0] as usize];
                let e = n.dot(&(x - xk));
                q += m_face_area[f] * e * e;
            }
            let t = (m_vertex_normal[v] - r_vertex_normal[i]).norm();
            let c = (m_curv[v] - r_curv[i]).abs();
            [dist, q, t, c]
        })
        .collect();
    // Per result face: (|n - n'|^2, angle in degrees) to the reference face nearest the centroid.
    let per_face: Vec<[f64; 2]> = r_centroid
        .par_iter()
        .enumerate()
        .map(|(j, c)| {
            let (v, d2) = kd.nearest(c);
            let (f, _) = if vf_off[v as usize + 1] > vf_off[v as usize] {
                bvh.nearest_within(c, d2.sqrt())
            } else {
                bvh.nearest(c)
            };
            let n = m_face_normal[f as usize];
            let np = r_face_normal[j];
            [(n - np).norm_squared(), angle_deg(&n, &np)]
        })
        .collect();

    let mut s = [0.0f64; 5]; // dist, dist^2, quadric, tangential, curvature
    let mut max_d = 0.0f64;
    for (w, pv) in r_vertex_area.iter().zip(&per_vertex) {
        s[0] += w * pv[0];
        s[1] += w * pv[0] * pv[0];
        s[2] += w * pv[1];
        s[3] += w * pv[2];
        s[4] += w * pv[3];
        max_d = max_d.max(pv[0]);
    }
    let mut n2 = 0.0;
    let mut ang = 0.0;
    for (a, pf) in r_face_area.iter().zip(&per_face) {
        n2 += a * pf[0];
        ang += pf[1];
    }
    let r_vol = signed_volume(result);
    let m_vol = signed_volume(reference);
    Ok(MetricsReport {
        mean_vertex_distance: s[0] / r_area,
        l2_vertex: (s[1] / r_area).sqrt(),
        mean_quadric: s[2] / r_area,
        msae_deg: ang / result.n_faces() as f64,
        l2_normal: (n2 / r_area).sqrt(),
        tangential: s[3] / r_area,
        mean_curvature: s[4] / r_area,
        area_error: relative(r_area, m_area),
        volume_error: relative(r_vol, m_vol),
        max_vertex_distance: max_d,
        result_vertices: result.n_vertices(),
        result_faces: result.n_faces(),
        reference_vertices: reference.n_vertices(),
        reference_faces: reference.n_faces(),
        result_area: r_area,
        reference_area: m_area,
        result_volume: r_vol,
        reference_volume: m_vol,
    })
}

/// `|a - b| / |b|`; 0 when both are 0 and infinity when only `b` is.
fn relative(a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    if d == 0.0 { 0.0 } else { d / b.abs() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn identical_meshes_give_zero() {
        let m = shapes::icosphere(3, 1.0);
        let r = compare(&m, &m).unwrap();
        for (name, v) in r.metrics() {
            assert!(v.abs() < 1e-9, "{name} = {v}");
        }
    }

    #[test]
    fn nearest_triangle_distance_is_exact() {
        let m = shapes::cube(2.0); // [-1, 1]^3 or [0, 2]^3: use its bounding box
        let (lo, hi) = crate::mesh::bounding_box(&m).unwrap();
        let c = nalgebra::center(&lo, &hi);
        let p = c + Vector3::new(0.0, 0.0, 3.0);
        let d = nearest_distances(&[p], &m).unwrap()[0];
        assert!((d - (3.0 - (hi.z - c.z))).abs() < 1e-12, "{d}");
    }

    #[test]
    fn distance_stats_percentile() {
        let d: Vec<f64> = (1..=100).map(f64::from).collect();
        let w = vec![1.0; 100];
        let s = DistanceStats::weighted(&d, &w);
        assert_eq!(s.max, 100.0);
        assert_eq!(s.p95, 95.0);
        assert!((s.mean - 50.5).abs() < 1e-12);
    }
}
