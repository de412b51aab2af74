//! Helpers shared by the peer methods: vertex adjacency, input checks, a per-chunk parallel
//! map with reusable scratch, and the stamp set used by the neighbourhood searches.

use super::CompareError;
use crate::mesh::{Topology, TriMesh};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Vertex -> adjacent vertices (over mesh edges) in CSR form, each list in increasing order.
pub struct VertexAdjacency {
    pub offsets: Vec<u32>,
    pub list: Vec<u32>,
}

impl VertexAdjacency {
    pub fn build(topo: &Topology, n_vertices: usize) -> Self {
        let mut deg = vec![0u32; n_vertices + 1];
        for &[a, b] in &topo.edges {
            deg[a as usize + 1] += 1;
            deg[b as usize + 1] += 1;
        }
        for i in 0..n_vertices {
            deg[i + 1] += deg[i];
        }
        let offsets = deg;
        let mut fill = offsets.clone();
        let mut list = vec![0u32; topo.edges.len() * 2];
        // Edges are sorted by (a, b): pushing in edge order keeps each list sorted for the
        // `b` side; sort every list afterwards for the mixed case.
        for &[a, b] in &topo.edges {
            list[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            list[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        for v in 0..n_vertices {
            list[offsets[v] as usize..offsets[v + 1] as usize].sort_unstable();
        }
        VertexAdjacency { offsets, list }
    }

    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.list[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }
}

/// Rejects meshes without faces or vertices.
pub fn check_mesh(mesh: &TriMesh, method: &str) -> Result<(), CompareError> {
    if mesh.n_faces() == 0 || mesh.n_vertices() == 0 {
        return Err(CompareError::EmptyMesh {
            method: method.to_string(),
        });
    }
    Ok(())
}

/// Error for a result that is not finite (degenerate input such as zero-area faces).
pub fn check_finite(points: &[Point3<f64>], method: &str) -> Result<(), CompareError> {
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|x| x.is_finite()))
    {
        return Err(CompareError::Failed {
            method: method.to_string(),
            message: format!(
                "vertex {i} became non-finite (degenerate faces in the input?); the mesh was not changed"
            ),
        });
    }
    Ok(())
}

/// Chunk length for [`par_map_scratch`]: a few dozen chunks per run.
fn chunk_len(n: usize) -> usize {
    (n / 64).max(256)
}

/// `out[i] = f(i, &mut scratch)` in parallel; each chunk of indices makes its scratch once
/// with `init`. The result does not depend on the thread count.
pub fn par_map_scratch<T, S, I, F>(out: &mut [T], init: I, f: F)
where
    T: Send,
    I: Fn() -> S + Sync,
    F: Fn(usize, &mut S) -> T + Sync,
{
    let cl = chunk_len(out.len());
    out.par_chunks_mut(cl).enumerate().for_each(|(c, chunk)| {
        let mut s = init();
        for (k, o) in chunk.iter_mut().enumerate() {
            *o = f(c * cl + k, &mut s);
        }
    });
}

/// A set of small indices with O(1) clear: marks are valid while they equal the current stamp.
pub struct StampSet {
    marks: Vec<u32>,
    stamp: u32,
}

impl StampSet {
    pub fn new(n: usize) -> Self {
        StampSet {
            marks: vec![0; n],
            stamp: 0,
        }
    }
    pub fn clear(&mut self) {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.marks.iter_mut().for_each(|m| *m = 0);
            self.stamp = 1;
        }
    }
    /// Inserts `i`; true if it was not in the set.
    pub fn insert(&mut self, i: usize) -> bool {
        if self.marks[i] == self.stamp {
            false
        } else {
            self.marks[i] = self.stamp;
            true
        }
    }
}

pub use crate::mesh::geometry::{face_normals, normalize_or};

/// Mean distance between the centroids of edge-adjacent faces (Zheng et al. 2011's sigma_c);
/// 0 when no face has a neighbour.
pub fn mean_adjacent_centroid_distance(topo: &Topology, centroids: &[Point3<f64>]) -> f64 {
    crate::mesh::geometry::mean_adjacent_centroid_distance(centroids, &topo.face_neighbors)
        .unwrap_or(0.0)
}

/// Vertex updating from a target face-normal field (Sun et al. 2007, eq. 7; thesis eq. 5-4):
/// a thin adapter over [`crate::denoise::vertex_update::update_vertices`] (the denoiser's
/// implementation, shared), with no vertex held fixed, as the peers' papers do.
pub fn vertex_update(
    mesh: &mut TriMesh,
    topo: &Topology,
    normals: &[Vector3<f64>],
    iterations: usize,
) {
    let mut pos = mesh.positions().to_vec();
    let fixed = vec![false; pos.len()];
    crate::denoise::vertex_update::update_vertices(
        mesh.faces(),
        topo,
        &mut pos,
        normals,
        &fixed,
        iterations,
    );
    mesh.positions_mut().copy_from_slice(&pos);
}

/// The faces `{f} ∪ N_f(f)` as CSR: each face's vertex ring with the face itself inserted
/// in sorted position.
pub fn closed_face_rings(topo: &Topology, mesh: &TriMesh) -> (Vec<u32>, Vec<u32>) {
    let (off, ring) = topo.face_vertex_rings(mesh);
    let nf = mesh.n_faces();
    let mut o2 = Vec::with_capacity(nf + 1);
    let mut l2 = Vec::with_capacity(ring.len() + nf);
    o2.push(0u32);
    for f in 0..nf {
        let r = &ring[off[f] as usize..off[f + 1] as usize];
        let pos = r.partition_point(|&g| (g as usize) < f);
        l2.extend_from_slice(&r[..pos]);
        l2.push(f as u32);
        l2.extend_from_slice(&r[pos..]);
        o2.push(l2.len() as u32);
    }
    (o2, l2)
}
