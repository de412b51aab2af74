//! `sun`: fast and effective feature-preserving mesh denoising (Sun, Rosin, Martin, Langbein
//! 2007).
//!
//! What it computes: two stages.
//! 1. Normal filtering, `normal_iterations` times (paper eq. 4-5):
//!    `n_i <- normalize(sum_{j in {i} ∪ N_f(i)} f(<n_i, n_j>) n_j)` with
//!    `f(x) = (x - T)^2` for `x > T` and 0 otherwise; `N_f(i)` are the faces that share a
//!    vertex with face `i`. Normals that differ by more than `acos T` do not mix, which keeps
//!    sharp edges.
//! 2. Vertex updating, `vertex_iterations` times (paper eq. 7, thesis eq. 5-4): the vertices
//!    are moved so the faces become orthogonal to the filtered normals.
//!
//! Boundaries: the face rings are one-sided there; vertex updating uses only existing faces.
//!
//! Parameters: `threshold` T in [0, 1) (thesis Table 7.3; Fandisk 0.55), `normal_iterations`
//! (Fandisk 20), `vertex_iterations` (Fandisk 40).
//!
//! References: X. Sun, P. L. Rosin, R. R. Martin, F. C. Langbein, "Fast and effective
//! feature-preserving mesh denoising", IEEE TVCG 13(5), 2007; Hurtado (2018), Table 7.3.

use super::common::{
    check_finite, check_mesh, closed_face_rings, face_normals, normalize_or, vertex_update,
};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh};
use nalgebra::Vector3;
use rayon::prelude::*;

pub struct Sun;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "threshold",
        0.55,
        0.0,
        0.999_999,
        "T: smallest normal cosine that mixes",
    ),
    ParamSpec::count(
        "normal_iterations",
        20,
        10_000,
        "normal filtering iterations",
    ),
    ParamSpec::count(
        "vertex_iterations",
        40,
        10_000,
        "vertex updating iterations",
    ),
];

impl Method for Sun {
    fn name(&self) -> &'static str {
        "sun"
    }
    fn summary(&self) -> &'static str {
        "fast and effective feature-preserving denoising (Sun, Rosin, Martin, Langbein 2007)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let t = p.get("threshold");
        let topo = Topology::build(mesh);
        let (off, ring) = closed_face_rings(&topo, mesh);
        let mut n = face_normals(mesh);
        let mut next = n.clone();
        for _ in 0..p.count("normal_iterations") {
            next.par_iter_mut().enumerate().for_each(|(i, o)| {
                let ni = n[i];
                let mut acc = Vector3::zeros();
                for &j in &ring[off[i] as usize..off[i + 1] as usize] {
                    let nj = n[j as usize];
                    let c = ni.dot(&nj);
                    if c > t {
                        acc += (c - t) * (c - t) * nj;
                    }
                }
                *o = normalize_or(acc, ni);
            });
            std::mem::swap(&mut n, &mut next);
        }
        let mut work = mesh.clone();
        vertex_update(&mut work, &topo, &n, p.count("vertex_iterations"));
        check_finite(work.positions(), self.name())?;
        *mesh = work;
        Ok(())
    }
}
