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

/// The neighbours of every vertex (the other corners of its faces) as CSR `(offsets, list)`,
/// each row sorted.
pub fn vertex_rings(
    faces: &[[u32; 3]],
    topo: &Topology,
    n_vertices: usize,
) -> (Vec<u32>, Vec<u32>) {
    let rows: Vec<Vec<u32>> = (0..n_vertices)
        .into_par_iter()
        .map(|v| {
            let mut r: Vec<u32> = topo
                .vertex_faces(v)
                .iter()
                .flat_map(|&f| faces[f as usize])
                .filter(|&u| u as usize != v)
                .collect();
            r.sort_unstable();
            r.dedup();
            r
        })
        .collect();
    let mut offsets = Vec::with_capacity(n_vertices + 1);
    offsets.push(0u32);
    let mut list = Vec::new();
    for r in rows {
        list.extend_from_slice(&r);
        offsets.push(list.len() as u32);
    }
    (offsets, list)
}

/// Tangential relaxation: `iterations` steps moving every free vertex half-way to the mean of its
/// neighbours *within its tangent plane* (the normal component of the umbrella vector removed),
/// so that the triangles become more regular while the surface keeps its place; each step under
/// the guard's per-step test. Marching cubes of intensities makes slivers (a vertex close to a
/// grid corner); their normals are noisy even where the surface is smooth.
pub fn relax_tangentially(
    faces: &[[u32; 3]],
    topo: &Topology,
    positions: &mut Vec<Point3<f64>>,
    fixed: &[bool],
    iterations: usize,
    mut guard: Option<&mut FoldGuard<'_>>,
) {
    if iterations == 0 {
        return;
    }
    let (off, ring) = vertex_rings(faces, topo, positions.len());
    let mut next = positions.clone();
    for _ in 0..iterations {
        let pos = &*positions;
        let normals = crate::mesh::vertex_normals_of(pos, faces);
        next.par_iter_mut().enumerate().for_each(|(v, out)| {
            let r = &ring[off[v] as usize..off[v + 1] as usize];
            let x = pos[v];
            if fixed[v] || r.is_empty() {
                *out = x;
                return;
            }
            let c = r
                .iter()
                .fold(Vector3::zeros(), |s, &u| s + pos[u as usize].coords)
                / r.len() as f64;
            let d = c - x.coords;
            let n = normals[v];
            *out = x + (d - n * n.dot(&d)) * 0.5;
        });
        if let Some(g) = guard.as_deref_mut() {
            g.enforce(positions, &mut next, false);
        }
        std::mem::swap(positions, &mut next);
    }
}
