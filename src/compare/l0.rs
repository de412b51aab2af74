//! `l0`: mesh denoising via L0 minimization (He and Schaefer 2013).
//!
//! What it computes: the vertex positions `p` that minimise
//! `|p - p*|^2 + alpha |R p|^2 + beta |D p - delta|^2 + lambda |delta|_0` (paper eq. 8, 10),
//! with `p*` the input, `D` the area-based edge operator (paper eq. 6: for an interior edge
//! `(p1, p3)` with opposite vertices `p2`, `p4` it is a vector that vanishes when the two
//! triangles are coplanar), `R` the regulariser `p1 - p2 + p3 - p4` of each edge (eq. 9) and
//! `delta` an auxiliary per-edge vector whose number of non-zero edges is penalised. It
//! alternates (paper section 3.2):
//! - `delta_e = D_e p` if `|D_e p|^2 >= lambda / beta`, else 0 (the L0 step, eq. 12);
//! - `(I + beta D^T D + alpha R^T R) p = p* + beta D^T delta`, solved for x, y, z by a sparse
//!   Cholesky factorisation (faer; the matrix is symmetric positive definite);
//! - `beta <- mu_beta beta`, `alpha <- mu_alpha alpha`, until `beta >= beta_max`.
//!
//! `D`'s coefficients are recomputed from the current positions before each step, as the
//! authors and the reference code do. Boundary edges contribute no term; boundary vertices
//! are free like the others.
//!
//! Parameters (thesis Table 7.5; defaults: Fandisk row): `lambda` (0.01), `alpha` (0.00346),
//! `beta` (initial, 0.001), `mu_alpha` (0.5), `mu_beta` (1.414), `beta_max` (1000), and
//! `auto` (0): with `auto=1`, `lambda` and `alpha` are replaced by the paper's
//! recommendation `0.02 l^2 gamma` and `0.1 gamma` (`l` the mean edge length, `gamma` the mean
//! dihedral angle in radians).
//!
//! References: L. He, S. Schaefer, "Mesh denoising via L0 minimization", ACM TOG 32(4)
//! (SIGGRAPH 2013); Hurtado (2018), Table 7.5.

use super::common::{check_finite, check_mesh};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh, geometry};
use faer::Mat;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use nalgebra::{Point3, Vector3};

pub struct L0;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "lambda",
        0.01,
        0.0,
        1e12,
        "weight of the L0 term (absolute units)",
    ),
    ParamSpec::real("alpha", 0.00346, 0.0, 1e12, "initial regularisation weight"),
    ParamSpec::real(
        "beta",
        0.001,
        1e-12,
        1e12,
        "initial weight of the auxiliary coupling",
    ),
    ParamSpec::real("mu_alpha", 0.5, 0.0, 0.9999, "alpha multiplier per step"),
    ParamSpec::real("mu_beta", 1.414, 1.001, 1e4, "beta multiplier per step"),
    ParamSpec::real(
        "beta_max",
        1000.0,
        1e-9,
        1e12,
        "stop when beta reaches this",
    ),
    ParamSpec::count(
        "auto",
        0,
        1,
        "1: ignore lambda and alpha and use the paper's 0.02 l^2 gamma and 0.1 gamma",
    ),
];

/// The interior edges with the four vertices `(v1, v2, v3, v4)` of the operator: the edge is
/// `(v1, v3)`, face `(v1, v3, v4)` is on one side, `v2` the apex of the other face.
fn edge_quads(mesh: &TriMesh, topo: &Topology) -> Vec<([u32; 4], [u32; 2])> {
    let faces = mesh.faces();
    let mut out = Vec::new();
    for (e, &[a, b]) in topo.edges.iter().enumerate() {
        let fs = topo.edge_faces(e);
        if fs.len() != 2 {
            continue;
        }
        let (f1, f2) = (fs[0], fs[1]);
        let t1 = faces[f1 as usize];
        // Orientation of the edge in f1: v1 -> v3 along f1's winding.
        let k = t1.iter().position(|&x| x == a).unwrap_or(0);
        let (v1, v3) = if t1[(k + 1) % 3] == b { (a, b) } else { (b, a) };
        let apex = |t: [u32; 3]| t.into_iter().find(|&x| x != a && x != b);
        let (Some(v4), Some(v2)) = (apex(t1), apex(faces[f2 as usize])) else {
            continue;
        };
        out.push(([v1, v2, v3, v4], [f1, f2]));
    }
    out
}

/// Coefficients of the area-based edge operator (He and Schaefer 2013, eq. 6).
fn coefficients(p: &[Point3<f64>; 4], a134: f64, a123: f64) -> Option<[f64; 4]> {
    let [p1, p2, p3, p4] = p;
    let total = a123 + a134;
    let l2 = (p1 - p3).norm_squared();
    if total <= 0.0 || l2 <= 0.0 {
        return None;
    }
    let (p12, p13, p14, p23, p34) = (p1 - p2, p1 - p3, p1 - p4, p2 - p3, p3 - p4);
    Some([
        (a123 * p34.dot(&p13) - a134 * p13.dot(&p23)) / (l2 * total),
        a134 / total,
        (-a123 * p13.dot(&p14) - a134 * p12.dot(&p13)) / (l2 * total),
        a123 / total,
    ])
}

/// Mean dihedral angle (radians) over all edges, boundary edges counting 0.
fn mean_dihedral(mesh: &TriMesh, topo: &Topology) -> f64 {
    let n = geometry::face_normals(mesh);
    let mut s = 0.0;
    for e in 0..topo.n_edges() {
        let fs = topo.edge_faces(e);
        if fs.len() == 2 {
            s += n[fs[0] as usize]
                .dot(&n[fs[1] as usize])
                .clamp(-1.0, 1.0)
                .acos();
        }
    }
    if topo.n_edges() == 0 {
        0.0
    } else {
        s / topo.n_edges() as f64
    }
}

impl Method for L0 {
    fn name(&self) -> &'static str {
        "l0"
    }
    fn summary(&self) -> &'static str {
        "mesh denoising via L0 minimization (He and Schaefer 2013)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let fail = |message: String| CompareError::Failed {
            method: "l0".into(),
            message,
        };
        let topo = Topology::build(mesh);
        let (mut lambda, mut alpha) = (p.get("lambda"), p.get("alpha"));
        if p.count("auto") == 1 {
            let l = geometry::mean_edge_length(mesh);
            let gamma = mean_dihedral(mesh, &topo);
            lambda = 0.02 * l * l * gamma;
            alpha = 0.1 * gamma;
        }
        let (mut beta, beta_max) = (p.get("beta"), p.get("beta_max"));
        let (mu_a, mu_b) = (p.get("mu_alpha"), p.get("mu_beta"));
        let quads = edge_quads(mesh, &topo);
        let nv = mesh.n_vertices();
        let target = mesh.positions().to_vec();
        let mut pos = target.clone();
        let mut coef = vec![[0.0f64; 4]; quads.len()];
        let mut delta = vec![Vector3::zeros(); quads.len()];
        let mut trips: Vec<(u32, u32, f64)> = Vec::with_capacity(nv + 16 * quads.len());
        let r = [1.0, -1.0, 1.0, -1.0];
        let mut steps = 0usize;
        // The sparsity pattern is the same at every step: one symbolic factorisation.
        let mut symbolic: Option<SymbolicLlt<u32>> = None;
        while beta < beta_max {
            steps += 1;
            if steps > 100_000 {
                return Err(fail("too many steps (mu_beta too close to 1?)".into()));
            }
            // Edge operator of the current positions and the L0 step.
            let cur = TriMesh::new(pos.clone(), mesh.faces().to_vec())
                .map_err(|e| fail(format!("intermediate mesh is invalid: {e}")))?;
            for (k, (q, [f1, f2])) in quads.iter().enumerate() {
                let pts = q.map(|v| pos[v as usize]);
                let a134 = geometry::face_area(&cur, *f1 as usize);
                let a123 = geometry::face_area(&cur, *f2 as usize);
                coef[k] = coefficients(&pts, a134, a123).unwrap_or([0.0; 4]);
                let d: Vector3<f64> = (0..4).map(|i| coef[k][i] * pts[i].coords).sum();
                delta[k] = if d.norm_squared() >= lambda / beta {
                    d
                } else {
                    Vector3::zeros()
                };
            }
            // Assemble I + beta D^T D + alpha R^T R (lower triangle) and the right side.
            trips.clear();
            for v in 0..nv as u32 {
                trips.push((v, v, 1.0));
            }
            let mut rhs = Mat::<f64>::from_fn(nv, 3, |i, j| target[i][j]);
            for (k, (q, _)) in quads.iter().enumerate() {
                let c = coef[k];
                for a in 0..4 {
                    for b in 0..4 {
                        let (ra, cb) = (q[a], q[b]);
                        if ra >= cb {
                            trips.push((ra, cb, beta * c[a] * c[b] + alpha * r[a] * r[b]));
                        }
                    }
                    for j in 0..3 {
                        rhs[(q[a] as usize, j)] += beta * c[a] * delta[k][j];
                    }
                }
            }
            // Sum duplicates in a fixed order (sorted by column, then row).
            trips.sort_unstable_by_key(|&(r, c, _)| (c, r));
            let mut merged: Vec<Triplet<u32, u32, f64>> = Vec::with_capacity(trips.len());
            for &(r, c, v) in &trips {
                match merged.last_mut() {
                    Some(t) if t.row == r && t.col == c => t.val += v,
                    _ => merged.push(Triplet::new(r, c, v)),
                }
            }
            let a = SparseColMat::<u32, f64>::try_new_from_triplets(nv, nv, &merged)
                .map_err(|e| fail(format!("sparse matrix assembly: {e:?}")))?;
            let sym = match &symbolic {
                Some(s) => s.clone(),
                None => {
                    let s = SymbolicLlt::try_new(a.symbolic(), faer::Side::Lower)
                        .map_err(|e| fail(format!("symbolic Cholesky failed: {e:?}")))?;
                    symbolic = Some(s.clone());
                    s
                }
            };
            let llt = Llt::try_new_with_symbolic(sym, a.as_ref(), faer::Side::Lower)
                .map_err(|e| fail(format!("Cholesky factorisation failed: {e:?}")))?;
            llt.solve_in_place(rhs.as_mut());
            for (i, pt) in pos.iter_mut().enumerate() {
                *pt = Point3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]);
            }
            check_finite(&pos, self.name())?;
            beta *= mu_b;
            alpha *= mu_a;
        }
        mesh.positions_mut().copy_from_slice(&pos);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operator_vanishes_on_planar_quads_and_not_on_bent_ones() {
        let p1 = Point3::new(0.0, 0.0, 0.0);
        let p3 = Point3::new(1.0, 0.0, 0.0);
        let p4 = Point3::new(0.3, 0.7, 0.0);
        let p2 = Point3::new(0.8, -1.6, 0.0);
        let area = |a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>| {
            0.5 * (b - a).cross(&(c - a)).norm()
        };
        let pts = [p1, p2, p3, p4];
        let c = coefficients(&pts, area(&p1, &p3, &p4), area(&p1, &p2, &p3)).unwrap();
        let d: Vector3<f64> = (0..4).map(|i| c[i] * pts[i].coords).sum();
        assert!(d.norm() < 1e-12, "{d:?}");
        let bent = [p1, Point3::new(0.8, -1.6, 0.5), p3, p4];
        let c = coefficients(&bent, area(&p1, &p3, &p4), area(&p1, &bent[1], &p3)).unwrap();
        let d: Vector3<f64> = (0..4).map(|i| c[i] * bent[i].coords).sum();
        assert!(d.norm() > 0.1, "{d:?}");
    }
}
