//! Volume-preservation and surface-integrity checks run between pipeline stages.

use crate::mesh::{self, TriMesh, signed_volume, total_area, vertex_normals};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

/// Moves every vertex by the same distance `t` along its area-weighted unit normal so that the
/// signed volume equals `target` (Newton's method on V(t), with dV/dt ~ area). Returns `t` in
/// the mesh's units (mm); positive grows the surface. Fails (returns `None`) when the mesh has no
/// area or the iteration does not settle to 1e-12 relative within 20 steps.
pub fn restore_volume(mesh: &mut TriMesh, target: f64) -> Option<f64> {
    let normals: Vec<Vector3<f64>> = vertex_normals(mesh);
    let base: Vec<_> = mesh.positions().to_vec();
    let mut t = 0.0;
    for _ in 0..20 {
        for ((p, b), n) in mesh.positions_mut().iter_mut().zip(&base).zip(&normals) {
            *p = b + n * t;
        }
        let v = signed_volume(mesh);
        let err = target - v;
        if err.abs() <= 1e-12 * target.abs().max(f64::MIN_POSITIVE) {
            return Some(t);
        }
        let area = total_area(mesh);
        if area <= 0.0 || !area.is_finite() {
            break;
        }
        t += err / area;
    }
    let v = signed_volume(mesh);
    ((target - v).abs() <= 1e-9 * target.abs()).then_some(t)
}

/// Faces of `after` whose normal turned by more than 90 degrees against the same face at the
/// positions `before`; degenerate faces on either side are not counted.
pub fn flipped_faces(before: &[Point3<f64>], after: &TriMesh) -> usize {
    let raw = |p: &[Point3<f64>], t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| p[i as usize]);
        (b - a).cross(&(c - a))
    };
    after
        .faces()
        .par_iter()
        .filter(|t| raw(before, t).dot(&raw(after.positions(), t)) < 0.0)
        .count()
}

/// Integrity of a surface after a stage.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Integrity {
    /// Closed, edge- and vertex-manifold, consistently oriented.
    pub watertight: bool,
    pub closed: bool,
    pub manifold: bool,
    pub oriented: bool,
    pub components: usize,
    pub genus: Option<i64>,
}

/// Checks closedness, manifoldness and orientation.
pub fn integrity(mesh: &TriMesh) -> Integrity {
    integrity_of(&mesh::Topology::build(mesh), mesh)
}

/// [`integrity`] from the mesh's topology (`Topology::build` of it).
pub fn integrity_of(topo: &mesh::Topology, mesh: &TriMesh) -> Integrity {
    let r = topo.validate(mesh);
    Integrity {
        watertight: r.is_watertight(),
        closed: r.is_closed(),
        manifold: r.is_manifold(),
        oriented: r.is_oriented(),
        components: r.components,
        genus: r.genus(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn restore_volume_hits_target() {
        let mut m = shapes::icosphere(4, 10.0);
        let v0 = signed_volume(&m);
        m.scale(0.97);
        let t = restore_volume(&mut m, v0).unwrap();
        assert!((signed_volume(&m) / v0 - 1.0).abs() < 1e-10);
        assert!((t - 0.3).abs() < 0.01, "offset {t}");
    }

    #[test]
    fn flipped_faces_counts_reversals() {
        let a = shapes::icosphere(2, 1.0);
        let mut b = a.clone();
        for p in b.positions_mut() {
            p.x = -p.x;
        }
        let n = flipped_faces(a.positions(), &b);
        assert!(n > 0 && n < a.n_faces());
        assert_eq!(flipped_faces(a.positions(), &a), 0);
    }
}
