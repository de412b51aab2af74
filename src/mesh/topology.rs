//! Connectivity of a [`TriMesh`], computed on request.
//!
//! [`Topology::build`] sorts the half-edges once and derives from them the unique edges with
//! their faces, the edge-adjacent face neighbours, vertex -> faces (CSR: offsets + flat list)
//! and, on request, the vertex-adjacent face rings N_f(f) used by the denoisers. It stays valid
//! while the faces are unchanged (moving vertices does not invalidate it).

use super::TriMesh;
use serde::Serialize;

/// Marker for "no such element" in `u32` index arrays (no neighbour across a boundary edge).
pub const NONE: u32 = u32::MAX;

/// Edges, neighbours and vertex rings of a triangle mesh.
#[derive(Debug, Clone)]
pub struct Topology {
    /// Unique undirected edges `(a, b)` with `a < b`, sorted.
    pub edges: Vec<[u32; 2]>,
    /// CSR offsets into `edge_face_list`: the faces of edge `e` are
    /// `edge_face_list[edge_face_offsets[e]..edge_face_offsets[e + 1]]`.
    pub edge_face_offsets: Vec<u32>,
    /// Flat list of the faces of each edge, in increasing face order.
    pub edge_face_list: Vec<u32>,
    /// For each face, its three edges: edge `k` joins corners `k` and `k + 1 (mod 3)`.
    pub face_edges: Vec<[u32; 3]>,
    /// For each face, the face across each of its edges, or [`NONE`] when the edge is a
    /// boundary or non-manifold edge.
    pub face_neighbors: Vec<[u32; 3]>,
    /// CSR offsets into `vertex_face_list`.
    pub vertex_face_offsets: Vec<u32>,
    /// Flat list of the faces around each vertex, in increasing face order.
    pub vertex_face_list: Vec<u32>,
}

impl Topology {
    /// Builds the connectivity of `mesh`. Faces with repeated indices contribute no edge
    /// between the repeated corners.
    pub fn build(mesh: &TriMesh) -> Topology {
        let faces = mesh.faces();
        let nf = faces.len();
        let nv = mesh.n_vertices();
        // Half-edges keyed by their undirected edge.
        let mut half: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(3 * nf);
        for (f, t) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a != b {
                    half.push((a.min(b), a.max(b), f as u32, k as u8));
                }
            }
        }
        half.sort_unstable();
        let mut edges = Vec::with_capacity(half.len() / 2 + 1);
        let mut edge_face_offsets = Vec::with_capacity(half.len() / 2 + 2);
        let mut edge_face_list = Vec::with_capacity(half.len());
        let mut face_edges = vec![[NONE; 3]; nf];
        let mut face_neighbors = vec![[NONE; 3]; nf];
        let mut i = 0;
        while i < half.len() {
            let (a, b) = (half[i].0, half[i].1);
            let mut j = i;
            while j < half.len() && half[j].0 == a && half[j].1 == b {
                j += 1;
            }
            let e = edges.len() as u32;
            edges.push([a, b]);
            edge_face_offsets.push(edge_face_list.len() as u32);
            for h in &half[i..j] {
                edge_face_list.push(h.2);
                face_edges[h.2 as usize][h.3 as usize] = e;
            }
            if j - i == 2 {
                let (f0, k0, f1, k1) = (half[i].2, half[i].3, half[i + 1].2, half[i + 1].3);
                face_neighbors[f0 as usize][k0 as usize] = f1;
                face_neighbors[f1 as usize][k1 as usize] = f0;
            }
            i = j;
        }
        edge_face_offsets.push(edge_face_list.len() as u32);

        let mut counts = vec![0u32; nv + 1];
        for t in faces {
            for (k, &v) in t.iter().enumerate() {
                if !t[..k].contains(&v) {
                    counts[v as usize + 1] += 1;
                }
            }
        }
        for v in 0..nv {
            counts[v + 1] += counts[v];
        }
        let vertex_face_offsets = counts;
        let mut fill = vertex_face_offsets.clone();
        let mut vertex_face_list = vec![0u32; vertex_face_offsets[nv] as usize];
        for (f, t) in faces.iter().enumerate() {
            for (k, &v) in t.iter().enumerate() {
                if !t[..k].contains(&v) {
                    vertex_face_list[fill[v as usize] as usize] = f as u32;
                    fill[v as usize] += 1;
                }
            }
        }
        Topology {
            edges,
            edge_face_offsets,
            edge_face_list,
            face_edges,
            face_neighbors,
            vertex_face_offsets,
            vertex_face_list,
        }
    }

    /// Number of unique edges.
    pub fn n_edges(&self) -> usize {
        self.edges.len()
    }

    /// Faces incident to edge `e`.
    #[inline]
    pub fn edge_faces(&self, e: usize) -> &[u32] {
        let (s, t) = (self.edge_face_offsets[e], self.edge_face_offsets[e + 1]);
        &self.edge_face_list[s as usize..t as usize]
    }

    /// Faces incident to vertex `v`, in increasing order.
    #[inline]
    pub fn vertex_faces(&self, v: usize) -> &[u32] {
        let (s, t) = (self.vertex_face_offsets[v], self.vertex_face_offsets[v + 1]);
        &self.vertex_face_list[s as usize..t as usize]
    }

    /// True when vertex `v` lies on a boundary edge.
    pub fn boundary_vertices(&self, n_vertices: usize) -> Vec<bool> {
        let mut b = vec![false; n_vertices];
        for (e, &[x, y]) in self.edges.iter().enumerate() {
            if self.edge_faces(e).len() == 1 {
                b[x as usize] = true;
                b[y as usize] = true;
            }
        }
        b
    }

    /// Appends to `out` the vertex-adjacent face ring N_f(f) of face `f`: every face other than
    /// `f` that shares at least one vertex with it, in increasing order, without repeats.
    pub fn face_vertex_ring(&self, mesh: &TriMesh, f: usize, out: &mut Vec<u32>) {
        self.face_vertex_ring_of(mesh.faces(), f, out);
    }

    /// [`Self::face_vertex_ring`] for the faces this topology was built from.
    pub fn face_vertex_ring_of(&self, faces: &[[u32; 3]], f: usize, out: &mut Vec<u32>) {
        let start = out.len();
        for &v in &faces[f] {
            out.extend(
                self.vertex_faces(v as usize)
                    .iter()
                    .filter(|&&g| g as usize != f),
            );
        }
        out[start..].sort_unstable();
        let mut w = start;
        for r in start..out.len() {
            if r == start || out[r] != out[w - 1] {
                out[w] = out[r];
                w += 1;
            }
        }
        out.truncate(w);
    }

    /// The vertex-adjacent face rings of all faces as CSR `(offsets, list)`.
    pub fn face_vertex_rings(&self, mesh: &TriMesh) -> (Vec<u32>, Vec<u32>) {
        self.face_vertex_rings_of(mesh.faces())
    }

    /// [`Self::face_vertex_rings`] for the faces this topology was built from.
    pub fn face_vertex_rings_of(&self, faces: &[[u32; 3]]) -> (Vec<u32>, Vec<u32>) {
        let mut offsets = Vec::with_capacity(faces.len() + 1);
        let mut list = Vec::with_capacity(faces.len() * 13);
        offsets.push(0);
        for f in 0..faces.len() {
            self.face_vertex_ring_of(faces, f, &mut list);
            offsets.push(list.len() as u32);
        }
        (offsets, list)
    }

    /// Checks the mesh for the defects that matter downstream (see [`ValidationReport`]).
    pub fn validate(&self, mesh: &TriMesh) -> ValidationReport {
        let faces = mesh.faces();
        let nv = mesh.n_vertices();
        let mut boundary_edges = 0;
        let mut non_manifold_edges = 0;
        let mut inconsistent_edges = 0;
        for e in 0..self.n_edges() {
            let fs = self.edge_faces(e);
            match fs.len() {
                1 => boundary_edges += 1,
                2 => {
                    let [a, b] = self.edges[e];
                    let dir = |f: u32| {
                        let t = faces[f as usize];
                        (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
                    };
                    if dir(fs[0]) == dir(fs[1]) {
                        inconsistent_edges += 1;
                    }
                }
                _ => non_manifold_edges += 1,
            }
        }
        // Non-manifold vertices: the faces around a vertex must form one edge-connected fan.
        let mut non_manifold_vertices = 0;
        let mut unreferenced_vertices = 0;
        let mut fan: Vec<u32> = Vec::new();
        let mut stack: Vec<u32> = Vec::new();
        let mut seen: Vec<bool> = Vec::new();
        for v in 0..nv {
            let vf = self.vertex_faces(v);
            if vf.is_empty() {
                unreferenced_vertices += 1;
                continue;
            }
            fan.clear();
            fan.extend_from_slice(vf);
            seen.clear();
            seen.resize(fan.len(), false);
            stack.clear();
            stack.push(0);
            seen[0] = true;
            let mut reached = 1;
            while let Some(i) = stack.pop() {
                let f = fan[i as usize] as usize;
                for (k, &g) in self.face_neighbors[f].iter().enumerate() {
                    // Only neighbours across an edge that contains v.
                    let t = faces[f];
                    if g == NONE || (t[k] as usize != v && t[(k + 1) % 3] as usize != v) {
                        continue;
                    }
                    if let Ok(j) = fan.binary_search(&g)
                        && !seen[j]
                    {
                        seen[j] = true;
                        reached += 1;
                        stack.push(j as u32);
                    }
                }
            }
            if reached != fan.len() {
                non_manifold_vertices += 1;
            }
        }
        // Connected components over shared vertices (union-find).
        let mut parent: Vec<u32> = (0..nv as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        for t in faces {
            let r0 = find(&mut parent, t[0]);
            for &v in &t[1..] {
                let r = find(&mut parent, v);
                if r != r0 {
                    parent[r as usize] = r0;
                }
            }
        }
        let mut components = 0;
        for v in 0..nv {
            if !self.vertex_faces(v).is_empty() && find(&mut parent, v as u32) == v as u32 {
                components += 1;
            }
        }
        let mut zero_area_faces = 0;
        for (f, t) in faces.iter().enumerate() {
            let [a, b, c] = mesh.triangle(f);
            let longest = (b - a)
                .norm_squared()
                .max((c - b).norm_squared())
                .max((a - c).norm_squared());
            let cross = super::triangle_cross(&a, &b, &c).norm();
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || cross <= 1e-14 * longest {
                zero_area_faces += 1;
            }
        }
        let referenced = nv - unreferenced_vertices;
        let euler = referenced as i64 - self.n_edges() as i64 + faces.len() as i64;
        ValidationReport {
            vertices: nv,
            faces: faces.len(),
            edges: self.n_edges(),
            boundary_edges,
            non_manifold_edges,
            non_manifold_vertices,
            inconsistent_edges,
            components,
            euler_characteristic: euler,
            zero_area_faces,
            unreferenced_vertices,
        }
    }
}

/// What [`Topology::validate`] found. A surface that FEM meshers and 3D printers accept has
/// `is_watertight()`: closed, edge- and vertex-manifold and consistently oriented.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ValidationReport {
    pub vertices: usize,
    pub faces: usize,
    pub edges: usize,
    /// Edges with exactly one face.
    pub boundary_edges: usize,
    /// Edges with three or more faces.
    pub non_manifold_edges: usize,
    /// Vertices whose faces do not form a single edge-connected fan.
    pub non_manifold_vertices: usize,
    /// Two-face edges traversed in the same direction by both faces.
    pub inconsistent_edges: usize,
    /// Connected components (faces joined through shared vertices).
    pub components: usize,
    /// V - E + F over the referenced vertices.
    pub euler_characteristic: i64,
    /// Faces with a repeated index or (relative to their longest edge) no area.
    pub zero_area_faces: usize,
    /// Vertices used by no face.
    pub unreferenced_vertices: usize,
}

impl ValidationReport {
    /// No boundary edges (and at least one face).
    pub fn is_closed(&self) -> bool {
        self.faces > 0 && self.boundary_edges == 0
    }
    /// Edge- and vertex-manifold.
    pub fn is_manifold(&self) -> bool {
        self.non_manifold_edges == 0 && self.non_manifold_vertices == 0
    }
    /// Consistently oriented across every interior edge.
    pub fn is_oriented(&self) -> bool {
        self.inconsistent_edges == 0
    }
    /// Closed, manifold and consistently oriented.
    pub fn is_watertight(&self) -> bool {
        self.is_closed() && self.is_manifold() && self.is_oriented()
    }
    /// Total genus of a closed manifold surface, `C - chi / 2`; `None` otherwise.
    pub fn genus(&self) -> Option<i64> {
        if self.is_closed()
            && self.is_manifold()
            && (2 * self.components as i64 - self.euler_characteristic) % 2 == 0
        {
            Some((2 * self.components as i64 - self.euler_characteristic) / 2)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;
    use nalgebra::Point3;

    #[test]
    fn cube_topology() {
        let m = shapes::cube(1.0);
        let t = Topology::build(&m);
        assert_eq!(t.n_edges(), 18);
        let r = t.validate(&m);
        assert!(r.is_watertight());
        assert_eq!(r.euler_characteristic, 2);
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.components, 1);
        for f in 0..m.n_faces() {
            assert!(t.face_neighbors[f].iter().all(|&g| g != NONE));
        }
    }

    #[test]
    fn detects_boundary_orientation_and_nonmanifold() {
        let p = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.5, 0.5, 1.0),
            Point3::new(9.0, 9.0, 9.0),
        ];
        // Two triangles with inconsistent winding across edge (1, 2), a third on that edge.
        let m = TriMesh::new(p, vec![[0, 1, 2], [1, 2, 3], [1, 4, 2]]).unwrap();
        let r = Topology::build(&m).validate(&m);
        assert_eq!(r.non_manifold_edges, 1);
        assert_eq!(r.unreferenced_vertices, 1);
        assert!(r.boundary_edges > 0 && !r.is_closed());

        let p2 = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        let m2 = TriMesh::new(p2, vec![[0, 1, 2], [1, 2, 3]]).unwrap();
        assert_eq!(Topology::build(&m2).validate(&m2).inconsistent_edges, 1);
    }

    #[test]
    fn bowtie_vertex_is_nonmanifold() {
        // Two tetrahedra sharing one vertex.
        let mut a = shapes::icosphere(0, 1.0);
        let n = a.n_vertices() as u32;
        let (mut p, mut f) = a.clone().into_parts();
        for q in a.positions_mut() {
            q.x += 2.0;
        }
        p.extend_from_slice(a.positions());
        let shift = p[0].coords - p[n as usize + 3].coords;
        for q in &mut p[n as usize..] {
            *q += shift;
        }
        let f2: Vec<[u32; 3]> = a
            .faces()
            .iter()
            .map(|t| t.map(|i| if i == 3 { 0 } else { i + n }))
            .collect();
        f.extend(f2);
        let m = TriMesh::new(p, f).unwrap();
        let r = Topology::build(&m).validate(&m);
        assert_eq!(r.non_manifold_vertices, 1);
        assert_eq!(r.components, 1);
    }

    #[test]
    fn vertex_ring_of_regular_face() {
        let m = shapes::icosphere(3, 1.0);
        let t = Topology::build(&m);
        let mut ring = Vec::new();
        // An interior face with all corners of valence 6 has 12 vertex-adjacent faces.
        let f = (0..m.n_faces())
            .find(|&f| {
                m.faces()[f]
                    .iter()
                    .all(|&v| t.vertex_faces(v as usize).len() == 6)
            })
            .unwrap();
        t.face_vertex_ring(&m, f, &mut ring);
        assert_eq!(ring.len(), 12);
        assert!(!ring.contains(&(f as u32)));
    }
}
