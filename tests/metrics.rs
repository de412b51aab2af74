//! The nine metrics: zeros on equal meshes, known values on concentric spheres, rigid-motion
//! invariance, MSAE against a direct per-face computation, exact distances, determinism.

use crate::util::repo_path;
use medsurf::TriMesh;
use medsurf::mesh::io::read_mesh;
use medsurf::mesh::{face_normals, shapes, signed_volume, total_area};
use medsurf::metrics::{DistanceStats, MetricsError, compare, nearest_distances};
use nalgebra::{Matrix4, Point3, Rotation3, Translation3, Vector3};
use proptest::prelude::*;

fn fandisk() -> (TriMesh, TriMesh) {
    let clean = read_mesh(repo_path("tests/data/meshes/fandisk.off")).unwrap();
    let noisy = read_mesh(repo_path("tests/data/meshes/fandisk_noisy0.1.off")).unwrap();
    (clean, noisy)
}

#[test]
fn equal_meshes_give_zeros() {
    let m = read_mesh(repo_path("tests/data/meshes/sharpsphere.obj")).unwrap();
    let r = compare(&m, &m).unwrap();
    for (name, v) in r.metrics() {
        assert!(v.abs() < 1e-9, "{name} = {v}");
    }
    assert_eq!(r.result_faces, 20882);
    assert_eq!(r.max_vertex_distance, 0.0);
}

#[test]
fn concentric_spheres_known_values() {
    let inner = shapes::icosphere(4, 1.0);
    let mut outer = inner.clone();
    outer.scale(1.1);
    let r = compare(&outer, &inner).unwrap();
    // Every outer vertex is 0.1 from the inner vertex below it, and a little less from the
    // inner polyhedron (its faces bulge outward less than the sphere: within 1e-3 here).
    assert!(
        (r.mean_vertex_distance - 0.1).abs() < 2e-3,
        "{}",
        r.mean_vertex_distance
    );
    assert!(r.l2_vertex >= r.mean_vertex_distance);
    assert!((r.area_error - 0.21).abs() < 1e-9, "{}", r.area_error);
    assert!((r.volume_error - 0.331).abs() < 1e-9, "{}", r.volume_error);
    assert!(r.msae_deg < 1e-6 && r.tangential < 1e-12 && r.l2_normal < 1e-6);
    // kappa_H = 1/r: |1 - 1/1.1| = 0.0909...
    assert!(
        (r.mean_curvature - (1.0 - 1.0 / 1.1)).abs() < 2e-3,
        "{}",
        r.mean_curvature
    );
    // Quadric of a vertex: sum over the faces around its nearest vertex of area * d^2,
    // with d ~ 0.1 and the star area ~ 3 * vertex area: about 3 * A/n * 0.01.
    assert!(r.mean_quadric > 0.0);
}

#[test]
fn msae_agrees_with_direct_per_face_angles() {
    let (clean, noisy) = fandisk();
    let r = compare(&noisy, &clean).unwrap();
    let a = face_normals(&noisy);
    let b = face_normals(&clean);
    let direct: f64 = a
        .iter()
        .zip(&b)
        .map(|(x, y)| x.dot(y).clamp(-1.0, 1.0).acos().to_degrees())
        .sum::<f64>()
        / a.len() as f64;
    let rel = (r.msae_deg - direct).abs() / direct;
    assert!(rel < 0.05, "msae {} vs direct {direct}", r.msae_deg);
    assert!(r.msae_deg > 1.0);
    // Noise of 0.1 mean edge lengths: the distances are a fraction of an edge.
    assert!(r.mean_vertex_distance > 0.0 && r.mean_vertex_distance < 0.1 * 0.3);
}

#[test]
fn distances_to_a_cube_are_exact() {
    let cube = shapes::cube(2.0);
    let (lo, hi) = medsurf::mesh::bounding_box(&cube).unwrap();
    let c = nalgebra::center(&lo, &hi);
    let h = (hi.x - lo.x) / 2.0;
    let pts = [
        c + Vector3::new(0.0, 0.0, h + 0.5),         // above a face
        c + Vector3::new(h + 0.3, h + 0.4, 0.0),     // beside an edge
        c + Vector3::new(h + 1.0, h + 2.0, h + 2.0), // beyond a corner
        c + Vector3::new(0.0, 0.0, h - 0.25),        // inside, near a face
    ];
    let d = nearest_distances(&pts, &cube).unwrap();
    let expect = [0.5, 0.5, 3.0, 0.25];
    for (x, y) in d.iter().zip(expect) {
        assert!((x - y).abs() < 1e-12, "{x} vs {y}");
    }
    let s = DistanceStats::weighted(&d, &[1.0, 1.0, 1.0, 1.0]);
    assert_eq!(s.max, 3.0);
    assert!((s.mean - 1.0625).abs() < 1e-12);
    let s = DistanceStats::of_mesh(&cube, &cube).unwrap();
    assert_eq!((s.mean, s.p95, s.max), (0.0, 0.0, 0.0));
}

#[test]
fn empty_meshes_are_errors() {
    let empty = TriMesh::new(vec![Point3::origin()], vec![]).unwrap();
    let m = shapes::cube(1.0);
    assert_eq!(
        compare(&empty, &m).unwrap_err(),
        MetricsError::Empty("result")
    );
    assert_eq!(
        compare(&m, &empty).unwrap_err(),
        MetricsError::Empty("reference")
    );
    assert!(nearest_distances(&[Point3::origin()], &empty).is_err());
}

#[test]
fn same_result_for_any_thread_count() {
    let (clean, noisy) = fandisk();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| compare(&noisy, &clean).unwrap())
    };
    let a = run(1);
    let b = run(3);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

fn rigid(axis: [f64; 3], angle: f64, t: [f64; 3]) -> Matrix4<f64> {
    let axis = Vector3::from(axis);
    let axis = if axis.norm() < 1e-3 {
        Vector3::z_axis()
    } else {
        nalgebra::Unit::new_normalize(axis)
    };
    Translation3::new(t[0], t[1], t[2]).to_homogeneous()
        * Rotation3::from_axis_angle(&axis, angle).to_homogeneous()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn rigid_motions_keep_area_volume_and_metrics(
        axis in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.2f64..3.2,
        t in prop::array::uniform3(-100.0f64..100.0),
    ) {
        let m = rigid(axis, angle, t);
        let base = shapes::torus(2.0, 0.7, 24, 12);
        let mut noisy = medsurf::mesh::noise::add_noise(
            &base,
            &medsurf::mesh::noise::NoiseParams { sigma: 0.05, seed: 1, ..Default::default() },
        ).unwrap();
        let before = compare(&noisy, &base).unwrap();
        let mut moved = base.clone();
        moved.transform(&m);
        prop_assert!((total_area(&moved) / total_area(&base) - 1.0).abs() < 1e-10);
        prop_assert!((signed_volume(&moved) / signed_volume(&base) - 1.0).abs() < 1e-9);
        noisy.transform(&m);
        let after = compare(&noisy, &moved).unwrap();
        for ((name, x), (_, y)) in before.metrics().iter().zip(after.metrics().iter()) {
            let tol = 1e-6 * x.abs().max(1e-9) + 1e-9;
            prop_assert!((x - y).abs() <= tol, "{} {} vs {}", name, x, y);
        }
    }
}
