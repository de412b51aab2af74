//! `guided`: guided mesh normal filtering (Zhang, Deng, Zhang, Bouaziz, Liu 2015; thesis
//! eq. 3-5 to 3-8).
//!
//! What it computes, as the authors' code that the thesis ran does it: `normal_iterations`
//! times, on the current surface:
//! 1. Every face `j` has a patch `P_j = {j} ∪ N_f(j)` (the faces sharing a vertex with `j`).
//!    Its consistency is `H(P) = D(P) R(P)` (eq. 3-6 to 3-8): `D(P)` is the largest difference
//!    `|n_a - n_b|` between two faces of the patch, `R(P) = max_e phi(e) / (eps + sum_e phi(e))`
//!    over the edges `e` inside the patch, `phi(e)` the normal difference across `e`.
//! 2. The guidance normal `g_i` of face `i` is the area-weighted mean normal of the most
//!    consistent patch (smallest `H`; of equal ones the first of the ring faces by increasing
//!    index, then `i` itself) among the patches that contain `i` (those of `i` and of its ring
//!    faces) (eq. 3-5).
//! 3. Joint bilateral filtering (eq. 3-5):
//!    `n_i <- normalize(sum_j A_j K_s(|c_i - c_j|) K_r(|g_i - g_j|) n_j)` over the faces `j`
//!    whose centroids were within `sigma_c` mean adjacent-centroid distances of `c_i` on the
//!    input surface (reached through vertex-sharing faces; found once), `K_s` a Gaussian with
//!    sigma = one mean adjacent-centroid distance of the current surface, `K_r` a Gaussian with
//!    `sigma_s`.
//! 4. `vertex_iterations` of vertex updating (thesis eq. 5-4) to the filtered normals.
//!
//! Then `vertex_iterations` more of vertex updating. Moving the vertices inside every normal
//! iteration is what the thesis' numbers come from: on its own noisy Fandisk (guided_denoising's
//! `Fandisk0.3`) this reads MSAE 2.630 against Table 7.15's 2.628. Filtering the normals alone
//! and moving the vertices once at the end reads 2.985.
//!
//! Parameters: `sigma_c` (neighbourhood radius in mean centroid distances, thesis Table 7.6:
//! "2 ||e||", which is the radius multiple of the authors' code the thesis ran), `sigma_s`
//! (range sigma; Fandisk 0.25), `normal_iterations` (Fandisk 25), `vertex_iterations` (20).
//!
//! References: W. Zhang, B. Deng, J. Zhang, S. Bouaziz, L. Liu, "Guided mesh normal
//! filtering", Computer Graphics Forum 34(7) (Pacific Graphics 2015); Hurtado (2018),
//! eq. 3-5 to 3-8 and Table 7.6.

use super::common::{
    StampSet, check_finite, check_mesh, closed_face_rings, face_normals,
    mean_adjacent_centroid_distance, normalize_or, par_map_scratch, vertex_update,
};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::topology::NONE;
use crate::mesh::{Topology, TriMesh, geometry};
use nalgebra::Vector3;
use rayon::prelude::*;

pub struct Guided;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "sigma_c",
        2.0,
        1e-3,
        100.0,
        "neighbourhood radius, in mean distances between adjacent face centroids",
    ),
    ParamSpec::real(
        "sigma_s",
        0.25,
        1e-6,
        10.0,
        "range sigma on guidance-normal differences",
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

/// Patch consistency `H(P) = D(P) R(P)` of the patch `patch` (sorted face indices).
fn consistency(patch: &[u32], topo: &Topology, n: &[Vector3<f64>]) -> f64 {
    let mut d: f64 = 0.0;
    for (k, &a) in patch.iter().enumerate() {
        for &b in &patch[k + 1..] {
            d = d.max((n[a as usize] - n[b as usize]).norm());
        }
    }
    let (mut max_phi, mut sum_phi): (f64, f64) = (0.0, 0.0);
    for &a in patch {
        for &b in &topo.face_neighbors[a as usize] {
            if b != NONE && b > a && patch.binary_search(&b).is_ok() {
                let phi = (n[a as usize] - n[b as usize]).norm();
                max_phi = max_phi.max(phi);
                sum_phi += phi;
            }
        }
    }
    d * max_phi / (1e-9 + sum_phi)
}

impl Method for Guided {
    fn name(&self) -> &'static str {
        "guided"
    }
    fn summary(&self) -> &'static str {
        "guided mesh normal filtering (Zhang, Deng, Zhang, Bouaziz, Liu 2015)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let topo = Topology::build(mesh);
        let nf = mesh.n_faces();
        let (off, ring) = closed_face_rings(&topo, mesh);
        let patch = |f: usize| &ring[off[f] as usize..off[f + 1] as usize];
        let cents = geometry::face_centroids(mesh);
        let radius = p.get("sigma_c") * mean_adjacent_centroid_distance(&topo, &cents);
        let ir = 0.5 / (p.get("sigma_s") * p.get("sigma_s"));
        // Geometric neighbourhoods, found once on the input surface (as the authors' code does).
        let mut hoods: Vec<Vec<u32>> = vec![Vec::new(); nf];
        par_map_scratch(
            &mut hoods,
            || StampSet::new(nf),
            |i, seen| {
                seen.clear();
                let mut out = vec![i as u32];
                seen.insert(i);
                let mut head = 0;
                while head < out.len() {
                    let f = out[head] as usize;
                    head += 1;
                    for &g in patch(f) {
                        if seen.insert(g as usize)
                            && (cents[g as usize] - cents[i]).norm() <= radius
                        {
                            out.push(g);
                        }
                    }
                }
                out.sort_unstable();
                out
            },
        );
        // As the authors' code the thesis ran (`guided_bilateral_normal_filtering`): every
        // normal iteration filters the current surface's normals and moves the vertices.
        let mut work = mesh.clone();
        let mut h = vec![0.0; nf];
        let mut g = vec![Vector3::zeros(); nf];
        let mut filtered = face_normals(&work);
        let vertex_iterations = p.count("vertex_iterations");
        for _ in 0..p.count("normal_iterations") {
            let areas = geometry::face_areas(&work);
            let cents = geometry::face_centroids(&work);
            let dbar = mean_adjacent_centroid_distance(&topo, &cents);
            let is = if dbar > 0.0 { 0.5 / (dbar * dbar) } else { 0.0 };
            let n = face_normals(&work);
            h.par_iter_mut()
                .enumerate()
                .for_each(|(f, o)| *o = consistency(patch(f), &topo, &n));
            g.par_iter_mut().enumerate().for_each(|(i, o)| {
                // The first smallest consistency in the authors' order: the ring faces by
                // increasing index, then the face itself.
                let (mut best, mut hb) = (i, f64::INFINITY);
                for &j in patch(i).iter().filter(|&&j| j as usize != i) {
                    if h[j as usize] < hb {
                        (best, hb) = (j as usize, h[j as usize]);
                    }
                }
                if h[i] < hb {
                    best = i;
                }
                let mut acc = Vector3::zeros();
                for &k in patch(best) {
                    acc += areas[k as usize] * n[k as usize];
                }
                *o = normalize_or(acc, n[i]);
            });
            filtered.par_iter_mut().enumerate().for_each(|(i, o)| {
                let mut acc = Vector3::zeros();
                for &j in &hoods[i] {
                    let j = j as usize;
                    let w = areas[j]
                        * (-(cents[i] - cents[j]).norm_squared() * is).exp()
                        * (-(g[i] - g[j]).norm_squared() * ir).exp();
                    acc += w * n[j];
                }
                *o = normalize_or(acc, n[i]);
            });
            vertex_update(&mut work, &topo, &filtered, vertex_iterations);
        }
        vertex_update(&mut work, &topo, &filtered, vertex_iterations);
        check_finite(work.positions(), self.name())?;
        *mesh = work;
        Ok(())
    }
}
