//! `bilateral-normal`: bilateral normal filtering for mesh denoising (Zheng, Fu, Au, Tai 2011;
//! thesis eq. 3-4), local iterative scheme.
//!
//! What it computes: two stages.
//! 1. `normal_iterations` times, for every face `i` (eq. 3-4):
//!    `n_i <- normalize(sum_{j in N_f(i)} A_j W_c(|c_i - c_j|) W_s(|n_i - n_j|) n_j)`,
//!    `W_c(x) = exp(-x^2 / (2 sigma_c^2))`, `W_s(x) = exp(-x^2 / (2 sigma_s^2))`, `A_j` the area
//!    and `c_j` the centroid of face `j`, `N_f(i)` the faces sharing a vertex with `i`, face
//!    `i` itself excluded (as in the code the thesis ran: with `i` included its Table 7.15 row
//!    is not reproduced, MSAE 3.638 against 3.378; without, 3.3775).
//! 2. `vertex_iterations` of vertex updating (Sun et al. 2007, thesis eq. 5-4).
//!
//! Both stages call the adaptive denoiser's implementations
//! ([`crate::denoise::bilateral::bilateral_filter`], [`crate::denoise::vertex_update`]).
//!
//! Parameters: `sigma_s` (range, thesis Table 7.4; Fandisk 0.35), `sigma_c` (spatial, in
//! mean distances between adjacent face centroids; default 1, as Zheng et al. set it),
//! `normal_iterations` (Fandisk 25), `vertex_iterations` (Fandisk 20).
//!
//! References: Y. Zheng, H. Fu, O. K.-C. Au, C.-L. Tai, "Bilateral normal filtering for mesh
//! denoising", IEEE TVCG 17(10), 2011; Hurtado (2018), eq. 3-4 and Table 7.4.

use super::common::{
    check_finite, check_mesh, face_normals, mean_adjacent_centroid_distance, vertex_update,
};
use super::{CompareError, Method, ParamSpec, Params};
use crate::denoise::bilateral::bilateral_filter;
use crate::denoise::patches::Neighborhoods;
use crate::mesh::{Topology, TriMesh, geometry};

pub struct BilateralNormal;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "sigma_s",
        0.35,
        1e-6,
        10.0,
        "range sigma on normal differences",
    ),
    ParamSpec::real(
        "sigma_c",
        1.0,
        1e-6,
        100.0,
        "spatial sigma, in mean distances between adjacent face centroids",
    ),
    ParamSpec::count(
        "normal_iterations",
        25,
        10_000,
        "normal filtering iterations",
    ),
    ParamSpec::count(
        "vertex_iterations",
        20,
        10_000,
        "vertex updating iterations",
    ),
];

impl Method for BilateralNormal {
    fn name(&self) -> &'static str {
        "bilateral-normal"
    }
    fn summary(&self) -> &'static str {
        "bilateral normal filtering (Zheng, Fu, Au, Tai 2011)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let topo = Topology::build(mesh);
        let areas = geometry::face_areas(mesh);
        let cents = geometry::face_centroids(mesh);
        let sc = p.get("sigma_c") * mean_adjacent_centroid_distance(&topo, &cents);
        let ss = p.get("sigma_s");
        // The denoiser's bilateral filter (shared), over the vertex rings without the face.
        let nb = Neighborhoods::vertex_rings(mesh.faces(), &topo);
        let mut n = face_normals(mesh);
        if sc > 0.0 {
            bilateral_filter(
                &nb,
                &areas,
                &cents,
                &mut n,
                sc,
                ss,
                p.count("normal_iterations"),
            );
        }
        let mut work = mesh.clone();
        vertex_update(&mut work, &topo, &n, p.count("vertex_iterations"));
        check_finite(work.positions(), self.name())?;
        *mesh = work;
        Ok(())
    }
}
