//! `hc-laplacian`: Laplacian smoothing with the HC ("Humphrey's Classes") correction.
//!
//! What it computes (Vollmer et al. 1999, figure 3), per iteration with `o` the input points
//! and `q` the current ones:
//! `p_i = mean_{j in N(i)} q_j`, `b_i = p_i - (alpha o_i + (1 - alpha) q_i)`,
//! `q_i <- p_i - (beta b_i + (1 - beta) mean_{j in N(i)} b_j)`.
//! The correction pushes the Laplacian result back towards the original and the previous
//! positions, which removes most of the shrinkage. Boundary vertices stay fixed.
//!
//! Parameters: `alpha` (pull towards the input, default 0.1), `beta` (weight of a vertex's own
//! correction against its neighbours', default 0.6), `iterations` (default 10). The defaults
//! are within the ranges Vollmer et al. recommend (alpha in [0, 0.2], beta in [0.5, 1]).
//!
//! References: J. Vollmer, R. Mencl, H. Mueller, "Improved Laplacian smoothing of noisy
//! surface meshes", Computer Graphics Forum 18(3), 1999.

use super::common::{VertexAdjacency, check_finite, check_mesh};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

pub struct HcLaplacian;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "alpha",
        0.1,
        0.0,
        1.0,
        "weight of the original points in the correction",
    ),
    ParamSpec::real(
        "beta",
        0.6,
        0.0,
        1.0,
        "weight of a vertex's own correction vs. its neighbours'",
    ),
    ParamSpec::count("iterations", 10, 100_000, "number of HC iterations"),
];

impl Method for HcLaplacian {
    fn name(&self) -> &'static str {
        "hc-laplacian"
    }
    fn summary(&self) -> &'static str {
        "HC-corrected Laplacian smoothing (Vollmer, Mencl, Mueller 1999)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let (alpha, beta) = (p.get("alpha"), p.get("beta"));
        let topo = Topology::build(mesh);
        let n = mesh.n_vertices();
        let adj = VertexAdjacency::build(&topo, n);
        let fixed = topo.boundary_vertices(n);
        let orig = mesh.positions().to_vec();
        let mut q = orig.clone();
        let mut pts = orig.clone();
        let mut b = vec![Vector3::zeros(); n];
        for _ in 0..p.count("iterations") {
            pts.par_iter_mut()
                .zip(b.par_iter_mut())
                .enumerate()
                .for_each(|(i, (pi, bi))| {
                    let nb = adj.neighbors(i);
                    if fixed[i] || nb.is_empty() {
                        *pi = q[i];
                        *bi = Vector3::zeros();
                        return;
                    }
                    let mut c = Vector3::zeros();
                    for &j in nb {
                        c += q[j as usize].coords;
                    }
                    *pi = Point3::from(c / nb.len() as f64);
                    *bi = pi.coords - (alpha * orig[i].coords + (1.0 - alpha) * q[i].coords);
                });
            q.par_iter_mut().enumerate().for_each(|(i, qi)| {
                let nb = adj.neighbors(i);
                if fixed[i] || nb.is_empty() {
                    return;
                }
                let mut mb = Vector3::zeros();
                for &j in nb {
                    mb += b[j as usize];
                }
                mb /= nb.len() as f64;
                *qi = pts[i] - (beta * b[i] + (1.0 - beta) * mb);
            });
        }
        check_finite(&q, self.name())?;
        mesh.positions_mut().copy_from_slice(&q);
        Ok(())
    }
}
