//! `laplacian`: uniform (umbrella) Laplacian smoothing.
//!
//! What it computes: `iterations` Jacobi steps `x_i <- x_i + lambda (mean_{j in N(i)} x_j - x_i)`
//! over the one-ring `N(i)` of each vertex. Isotropic: it removes noise and features alike and
//! shrinks the surface; the thesis uses it as the baseline of Table 7.10 ("Uniform").
//! Boundary vertices (on an edge with one face) stay fixed.
//!
//! Parameters: `lambda` (step, default 0.5), `iterations` (default 10).
//!
//! References: G. Taubin, "A signal processing approach to fair surface design", SIGGRAPH
//! 1995 (section 3, the umbrella operator); Hurtado (2018), section 7.4.

use super::common::{VertexAdjacency, check_finite, check_mesh};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh};
use nalgebra::Point3;
use rayon::prelude::*;

pub struct Laplacian;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real("lambda", 0.5, 0.0, 1.0, "step size of each umbrella step"),
    ParamSpec::count("iterations", 10, 100_000, "number of smoothing steps"),
];

impl Method for Laplacian {
    fn name(&self) -> &'static str {
        "laplacian"
    }
    fn summary(&self) -> &'static str {
        "uniform Laplacian smoothing (umbrella operator; Taubin 1995)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        umbrella_smooth(mesh, &[p.get("lambda")], p.count("iterations"), self.name())
    }
}

/// `iterations` rounds of umbrella steps, one step per entry of `factors` in each round (one
/// factor: Laplacian smoothing; lambda and mu: Taubin's filter). Boundary vertices stay fixed.
pub(crate) fn umbrella_smooth(
    mesh: &mut TriMesh,
    factors: &[f64],
    iterations: usize,
    method: &str,
) -> Result<(), CompareError> {
    check_mesh(mesh, method)?;
    let topo = Topology::build(mesh);
    let adj = VertexAdjacency::build(&topo, mesh.n_vertices());
    let fixed = topo.boundary_vertices(mesh.n_vertices());
    let mut pos = mesh.positions().to_vec();
    let mut next = pos.clone();
    for _ in 0..iterations {
        for &f in factors {
            umbrella_step(&pos, &mut next, &adj, &fixed, f);
            std::mem::swap(&mut pos, &mut next);
        }
    }
    check_finite(&pos, method)?;
    mesh.positions_mut().copy_from_slice(&pos);
    Ok(())
}

/// One Jacobi umbrella step `out_i = x_i + factor (mean_j x_j - x_i)`; fixed and isolated
/// vertices are copied.
pub(crate) fn umbrella_step(
    pos: &[Point3<f64>],
    out: &mut [Point3<f64>],
    adj: &VertexAdjacency,
    fixed: &[bool],
    factor: f64,
) {
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let nb = adj.neighbors(i);
        if fixed[i] || nb.is_empty() {
            *o = pos[i];
            return;
        }
        let mut c = nalgebra::Vector3::zeros();
        for &j in nb {
            c += pos[j as usize].coords;
        }
        c /= nb.len() as f64;
        *o = pos[i] + factor * (c - pos[i].coords);
    });
}
