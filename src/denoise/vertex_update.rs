//! Vertex updating (thesis eq. 5-4; Sun, Rosin, Martin & Langbein 2007, "Fast and effective
//! feature-preserving mesh denoising", IEEE TVCG 13(5)).

use super::guard::FoldGuard;
use crate::mesh::Topology;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Moves the vertices towards the planes given by the target face normals, `iterations` times.
///
/// # What it computes
/// `x_i <- x_i + 1/|F(i)| sum_{f in F(i)} n_f (n_f . (c_f - x_i))` (eq. 5-4; Algorithm 10 of the
/// thesis omits the `1/|F(i)|`), with the centroids `c_f` recomputed every iteration and the
/// normals `n_f` fixed. Vertices with `fixed[i]` (boundary) do not move; vertices without faces
/// do not move.
pub fn update_vertices(
    faces: &[[u32; 3]],
    topo: &Topology,
    positions: &mut Vec<Point3<f64>>,
    normals: &[Vector3<f64>],
    fixed: &[bool],
    iterations: usize,
) {
    update_vertices_guarded(faces, topo, positions, normals, fixed, iterations, None);
}

/// [`update_vertices`] under a [`FoldGuard`]: every step is checked for turned faces and the
/// steps that would turn one too far are shortened or undone. Crossings are the caller's to check
/// ([`FoldGuard::enforce`] with `intersections`), once for all its vertex steps.
pub fn update_vertices_guarded(
    faces: &[[u32; 3]],
    topo: &Topology,
    positions: &mut Vec<Point3<f64>>,
    normals: &[Vector3<f64>],
    fixed: &[bool],
    iterations: usize,
    mut guard: Option<&mut FoldGuard<'_>>,
) {
    let mut centroids = vec![Point3::origin(); faces.len()];
    let mut next = positions.clone();
    for _ in 0..iterations {
        let pos = &*positions;
        centroids.par_iter_mut().enumerate().for_each(|(f, c)| {
            let [a, b, d] = faces[f];
            *c = Point3::from(
                (pos[a as usize].coords + pos[b as usize].coords + pos[d as usize].coords) / 3.0,
            );
        });
        next.par_iter_mut().enumerate().for_each(|(v, out)| {
            let x = pos[v];
            let fs = topo.vertex_faces(v);
            if fixed[v] || fs.is_empty() {
                *out = x;
                return;
            }
            let mut s = Vector3::zeros();
            for &f in fs {
                let n = normals[f as usize];
                s += n * n.dot(&(centroids[f as usize] - x));
            }
            *out = x + s / fs.len() as f64;
        });
        if let Some(g) = guard.as_deref_mut() {
            g.enforce(positions, &mut next, false);
        }
        std::mem::swap(positions, &mut next);
    }
}
