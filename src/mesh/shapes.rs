//! Analytic shapes as triangle meshes: fixtures for tests and the truth surfaces of phantoms.
//!
//! Every shape is closed, manifold and outward-oriented.

use super::TriMesh;
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// An axis-aligned cube `[0, size]^3` of 12 triangles.
pub fn cube(size: f64) -> TriMesh {
    cube_grid(1, size)
}

/// An axis-aligned cube `[0, size]^3` whose faces are each split into `n x n` squares of two
/// triangles (`12 n^2` faces, sharp edges and corners).
pub fn cube_grid(n: usize, size: f64) -> TriMesh {
    let n = n.max(1);
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    let mut index: HashMap<[usize; 3], u32> = HashMap::new();
    let mut vid = |ijk: [usize; 3], positions: &mut Vec<Point3<f64>>| -> u32 {
        *index.entry(ijk).or_insert_with(|| {
            positions.push(Point3::new(
                ijk[0] as f64 * size / n as f64,
                ijk[1] as f64 * size / n as f64,
                ijk[2] as f64 * size / n as f64,
            ));
            (positions.len() - 1) as u32
        })
    };
    // For each of the 6 faces: axis normal to it, side (0 or n), and the two in-plane axes
    // ordered so that (u x v) points outward.
    for axis in 0..3 {
        for side in [0usize, n] {
            let (mut u, mut v) = ((axis + 1) % 3, (axis + 2) % 3);
            if side == 0 {
                std::mem::swap(&mut u, &mut v);
            }
            for a in 0..n {
                for b in 0..n {
                    let at = |da: usize, db: usize| {
                        let mut ijk = [0usize; 3];
                        ijk[axis] = side;
                        ijk[u] = a + da;
                        ijk[v] = b + db;
                        ijk
                    };
                    let q = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
                    let q = q.map(|c| vid(c, &mut positions));
                    faces.push([q[0], q[1], q[2]]);
                    faces.push([q[0], q[2], q[3]]);
                }
            }
        }
    }
    TriMesh::from_parts_unchecked(positions, faces)
}

/// A geodesic sphere of radius `r` centred at the origin: an icosahedron subdivided
/// `level` times (`20 * 4^level` faces), vertices projected onto the sphere.
pub fn icosphere(level: u32, r: f64) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut positions: Vec<Point3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Point3::from(Vector3::from(*p).normalize()))
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(faces.len() * 4);
        for &[a, b, c] in &faces {
            let mut m = |i: u32, j: u32| -> u32 {
                *mid.entry((i.min(j), i.max(j))).or_insert_with(|| {
                    let p =
                        (positions[i as usize].coords + positions[j as usize].coords).normalize();
                    positions.push(Point3::from(p));
                    (positions.len() - 1) as u32
                })
            };
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    for p in &mut positions {
        p.coords *= r;
    }
    TriMesh::from_parts_unchecked(positions, faces)
}

/// An ellipsoid with semi-axes `(a, b, c)` centred at the origin (a scaled icosphere).
pub fn ellipsoid(level: u32, axes: [f64; 3]) -> TriMesh {
    let mut m = icosphere(level, 1.0);
    for p in m.positions_mut() {
        p.x *= axes[0];
        p.y *= axes[1];
        p.z *= axes[2];
    }
    m
}

/// A torus around the z axis with tube centre radius `big_r` and tube radius `small_r`,
/// `nu` segments around the axis and `nv` around the tube.
pub fn torus(big_r: f64, small_r: f64, nu: usize, nv: usize) -> TriMesh {
    let (nu, nv) = (nu.max(3), nv.max(3));
    let mut positions = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        let u = i as f64 / nu as f64 * std::f64::consts::TAU;
        for j in 0..nv {
            let v = j as f64 / nv as f64 * std::f64::consts::TAU;
            let w = big_r + small_r * v.cos();
            positions.push(Point3::new(w * u.cos(), w * u.sin(), small_r * v.sin()));
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
    let mut faces = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    TriMesh::from_parts_unchecked(positions, faces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Topology, signed_volume, total_area};
    use std::f64::consts::PI;

    #[test]
    fn shapes_are_closed_and_outward() {
        for m in [
            cube_grid(3, 2.0),
            icosphere(3, 1.0),
            torus(2.0, 0.5, 64, 32),
            ellipsoid(3, [1.0, 2.0, 3.0]),
        ] {
            let report = Topology::build(&m).validate(&m);
            assert!(
                report.is_closed() && report.is_manifold() && report.is_oriented(),
                "{report:?}"
            );
            assert!(signed_volume(&m) > 0.0);
        }
        let t = torus(2.0, 0.5, 256, 128);
        assert!((signed_volume(&t) / (2.0 * PI * PI * 2.0 * 0.25) - 1.0).abs() < 1e-3);
        assert!((total_area(&t) / (4.0 * PI * PI * 2.0 * 0.5) - 1.0).abs() < 1e-3);
        assert_eq!(Topology::build(&t).validate(&t).genus(), Some(1));
        assert!((signed_volume(&cube_grid(4, 2.0)) - 8.0).abs() < 1e-12);
    }
}
