//! `fleishman`: bilateral mesh denoising (Fleishman, Drori, Cohen-Or 2003; thesis eq. 3-3).
//!
//! What it computes: per iteration, every vertex `v` moves along its (area-weighted) vertex
//! normal `n`: `v <- v + n * sum_q W_c(|v - q|) W_s(h_q) h_q / sum_q W_c W_s`, with
//! `h_q = <n, q - v>` and Gaussian weights `W_c(t) = exp(-t^2 / (2 sigma_c^2))`,
//! `W_s(h) = exp(-h^2 / (2 sigma_s^2))` (eq. 3-3). The neighbourhood is the set of vertices
//! connected to `v` within distance `2 sigma_c` (the vertex itself included); `sigma_s` is the
//! standard deviation of the offsets `|h_q|` in that neighbourhood, as the paper prescribes.
//! Boundary vertices move like the others (the paper has no special case).
//!
//! Parameters: `iterations` (thesis Table 7.1: Block 15, Fandisk 10; default 10), `sigma_c`
//! in mean edge lengths; when not given, it is chosen per vertex as the distance to its nearest
//! one-ring neighbour, as in the implementation the thesis used (the GuidedDenoising code of
//! Zhang et al. 2015), which leaves `iterations` as the only parameter of Table 7.1.
//!
//! References: S. Fleishman, I. Drori, D. Cohen-Or, "Bilateral mesh denoising", ACM TOG 22(3)
//! (SIGGRAPH 2003); Hurtado (2018), eq. 3-3 and Table 7.1.

use super::common::{StampSet, VertexAdjacency, check_finite, check_mesh, par_map_scratch};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh, geometry};
use nalgebra::Point3;

pub struct Fleishman;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::count("iterations", 10, 10_000, "number of iterations (Table 7.1)"),
    ParamSpec::auto(
        "sigma_c",
        1e-6,
        100.0,
        "spatial sigma in mean edge lengths; default: per vertex, its shortest one-ring edge",
    ),
];

impl Method for Fleishman {
    fn name(&self) -> &'static str {
        "fleishman"
    }
    fn summary(&self) -> &'static str {
        "bilateral mesh denoising (Fleishman, Drori, Cohen-Or 2003)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let n = mesh.n_vertices();
        let topo = Topology::build(mesh);
        let adj = VertexAdjacency::build(&topo, n);
        let fixed_sigma = p
            .opt("sigma_c")
            .map(|s| s * geometry::mean_edge_length(mesh));
        let mut work = mesh.clone();
        let mut next = vec![Point3::origin(); n];
        for _ in 0..p.count("iterations") {
            let normals = geometry::vertex_normals(&work);
            let pos = work.positions();
            par_map_scratch(
                &mut next,
                || (StampSet::new(n), Vec::<u32>::new()),
                |i, (seen, queue)| {
                    let pi = pos[i];
                    let ni = normals[i];
                    let nb = adj.neighbors(i);
                    if nb.is_empty() || ni.norm_squared() == 0.0 {
                        return pi;
                    }
                    let sigma_c = fixed_sigma.unwrap_or_else(|| {
                        nb.iter()
                            .map(|&j| (pos[j as usize] - pi).norm())
                            .fold(f64::INFINITY, f64::min)
                    });
                    if sigma_c <= 0.0 || !sigma_c.is_finite() {
                        return pi;
                    }
                    let radius = 2.0 * sigma_c;
                    // Breadth-first search over edges, kept within the radius.
                    seen.clear();
                    queue.clear();
                    seen.insert(i);
                    queue.push(i as u32);
                    let mut head = 0;
                    while head < queue.len() {
                        let v = queue[head] as usize;
                        head += 1;
                        for &w in adj.neighbors(v) {
                            if seen.insert(w as usize) && (pos[w as usize] - pi).norm() <= radius {
                                queue.push(w);
                            }
                        }
                    }
                    // sigma_s: standard deviation of the offsets |h| in the neighbourhood.
                    let k = queue.len() as f64;
                    let mut mean = 0.0;
                    for &q in queue.iter() {
                        mean += (pos[q as usize] - pi).dot(&ni).abs();
                    }
                    mean /= k;
                    let mut var = 0.0;
                    for &q in queue.iter() {
                        let d = (pos[q as usize] - pi).dot(&ni).abs() - mean;
                        var += d * d;
                    }
                    let sigma_s = (var / k).sqrt().max(1e-12);
                    let (mut sum, mut norm) = (0.0, 0.0);
                    for &q in queue.iter() {
                        let d = pos[q as usize] - pi;
                        let t = d.norm();
                        let h = d.dot(&ni);
                        let w = (-0.5 * t * t / (sigma_c * sigma_c)).exp()
                            * (-0.5 * h * h / (sigma_s * sigma_s)).exp();
                        sum += w * h;
                        norm += w;
                    }
                    if norm > 0.0 {
                        pi + ni * (sum / norm)
                    } else {
                        pi
                    }
                },
            );
            check_finite(&next, self.name())?;
            work.positions_mut().copy_from_slice(&next);
        }
        *mesh = work;
        Ok(())
    }
}
