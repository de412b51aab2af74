//! The indexed triangle mesh at the centre of medsurf.
//!
//! A [`TriMesh`] is a list of `f64` vertex positions and a list of `[u32; 3]` faces, wound
//! counter-clockwise when seen from outside (so the right-hand normal points outward). Its
//! connectivity never changes after it is built: the denoisers only move vertices. Topology
//! (edges, neighbours, vertex rings) is computed on request by [`Topology::build`], and geometry
//! (areas, normals, volume, curvature) by the free functions of [`geometry`].

pub mod decimate;
pub mod geometry;
pub mod intersect;
pub mod io;
pub mod noise;
pub mod shapes;
pub mod smooth;
pub mod topology;

pub use geometry::*;
pub use topology::{Topology, ValidationReport};

use nalgebra::{Matrix4, Point3, Vector3};

/// Errors building a mesh from raw arrays.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum MeshError {
    /// A face refers to a vertex that does not exist. Check the face list of the input.
    #[error("face {face} refers to vertex {index}, but the mesh has only {n_vertices} vertices")]
    IndexOutOfRange {
        face: usize,
        index: u32,
        n_vertices: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        vertex: usize,
        x: f64,
        y: f64,
        z: f64,
    },
    /// More vertices than a `u32` index can address.
    #[error("the mesh has {0} vertices, more than a 32-bit index can address")]
    TooManyVertices(usize),
}

/// An indexed triangle mesh: `f64` positions, `[u32; 3]` faces, counter-clockwise = outward.
///
/// Invariants (checked by [`TriMesh::new`]): every index is `< positions.len()` and every
/// coordinate is finite. Faces with repeated indices are allowed (they are reported by
/// [`Topology::validate`]) so that bad inputs can still be inspected.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    positions: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Builds a mesh, checking that every face index is in range and every coordinate finite.
    pub fn new(positions: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        if positions.len() > u32::MAX as usize {
            return Err(MeshError::TooManyVertices(positions.len()));
        }
        if let Some((i, p)) = positions
            .iter()
            .enumerate()
            .find(|(_, p)| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
        {
            return Err(MeshError::NonFinite {
                vertex: i,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        let n = positions.len();
        for (f, tri) in faces.iter().enumerate() {
            for &index in tri {
                if index as usize >= n {
                    return Err(MeshError::IndexOutOfRange {
                        face: f,
                        index,
                        n_vertices: n,
                    });
                }
            }
        }
        Ok(TriMesh { positions, faces })
    }

    /// Builds a mesh without checks. The caller guarantees the invariants of [`TriMesh`]
    /// (used by marching cubes, whose indices are correct by construction).
    pub(crate) fn from_parts_unchecked(positions: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Self {
        debug_assert!(
            faces
                .iter()
                .flatten()
                .all(|&i| (i as usize) < positions.len())
        );
        TriMesh { positions, faces }
    }

    /// Vertex positions.
    pub fn positions(&self) -> &[Point3<f64>] {
        &self.positions
    }

    /// Mutable vertex positions: geometry may change, connectivity may not.
    pub fn positions_mut(&mut self) -> &mut [Point3<f64>] {
        &mut self.positions
    }

    /// Faces as vertex index triples, counter-clockwise = outward.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Number of faces.
    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }

    /// True when the mesh has no faces.
    pub fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// Consumes the mesh, returning positions and faces.
    pub fn into_parts(self) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        (self.positions, self.faces)
    }

    /// The three corner positions of face `f`.
    #[inline]
    pub fn triangle(&self, f: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Reverses the winding of every face (turns normals inside out).
    pub fn flip_orientation(&mut self) {
        for f in &mut self.faces {
            f.swap(1, 2);
        }
    }

    /// Applies a homogeneous 4x4 transform to every vertex. If the linear part has a negative
    /// determinant (a mirror), the winding is reversed so that outward normals stay outward.
    pub fn transform(&mut self, m: &Matrix4<f64>) {
        for p in &mut self.positions {
            *p = m.transform_point(p);
        }
        if m.fixed_view::<3, 3>(0, 0).determinant() < 0.0 {
            self.flip_orientation();
        }
    }

    /// Translates every vertex by `t`.
    pub fn translate(&mut self, t: Vector3<f64>) {
        for p in &mut self.positions {
            *p += t;
        }
    }

    /// Scales every vertex about the origin by `s` (> 0).
    pub fn scale(&mut self, s: f64) {
        for p in &mut self.positions {
            p.coords *= s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_rejects_out_of_range_and_nan() {
        let p = vec![
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        assert!(TriMesh::new(p.clone(), vec![[0, 1, 2]]).is_ok());
        assert!(matches!(
            TriMesh::new(p.clone(), vec![[0, 1, 3]]),
            Err(MeshError::IndexOutOfRange {
                face: 0,
                index: 3,
                ..
            })
        ));
        let mut q = p;
        q[1].y = f64::NAN;
        assert!(matches!(
            TriMesh::new(q, vec![[0, 1, 2]]),
            Err(MeshError::NonFinite { vertex: 1, .. })
        ));
    }

    #[test]
    fn mirror_transform_keeps_volume_positive() {
        let mut m = crate::mesh::geometry::tests_support::unit_cube();
        let v0 = signed_volume(&m);
        let mirror = Matrix4::new_nonuniform_scaling(&Vector3::new(-1.0, 1.0, 1.0));
        m.transform(&mirror);
        assert!((signed_volume(&m) - v0).abs() < 1e-12);
    }
}
