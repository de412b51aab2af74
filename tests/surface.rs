//! Marching cubes: analytic shapes, topology on random volumes, affines, determinism.

use medsurf::mesh::{Topology, TriMesh, bounding_box, signed_volume, total_area};
use medsurf::surface::{
    ExtractError, McParams, Space, SurfaceKind, extract, marching_cubes, marching_cubes_mask,
    marching_cubes_scalar,
};
use medsurf::volume::threshold::{ThresholdError, ThresholdParams, segment};
use medsurf::volume::{Mask, Volume};
use nalgebra::{Matrix4, Point3, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A volume whose voxel (i, j, k) holds `f(world position of its centre)`.
fn sample<T>(dims: [usize; 3], affine: Matrix4<f64>, f: impl Fn(Point3<f64>) -> T) -> Volume<T> {
    let mut d = Vec::with_capacity(dims.iter().product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                d.push(f(
                    affine.transform_point(&Point3::new(i as f64, j as f64, k as f64))
                ));
            }
        }
    }
    Volume::new(dims, d, affine).unwrap()
}

fn scaling(sx: f64, sy: f64, sz: f64) -> Matrix4<f64> {
    Matrix4::new_nonuniform_scaling(&Vector3::new(sx, sy, sz))
}

fn threshold(v: &Volume<f32>, level: f32) -> Mask {
    v.with_data(v.data().iter().map(|&x| (x > level) as u8).collect())
        .unwrap()
}

/// Asserts closed, edge- and vertex-manifold, oriented, no degenerate faces, positive volume.
fn assert_watertight(m: &TriMesh, what: &str) {
    let r = Topology::build(m).validate(m);
    assert!(r.is_watertight(), "{what}: {r:?}");
    assert_eq!(r.zero_area_faces, 0, "{what}: {r:?}");
    assert_eq!(r.unreferenced_vertices, 0, "{what}: {r:?}");
    assert!(
        signed_volume(m) > 0.0,
        "{what}: volume {}",
        signed_volume(m)
    );
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn ras() -> McParams {
    McParams::default()
}

#[test]
fn scalar_sphere_volume_and_area_within_one_percent() {
    let r = 14.0;
    let c = Point3::new(17.0, 17.0, 17.0);
    let v = sample([35, 35, 35], Matrix4::identity(), |p| {
        (r - (p - c).norm()) as f32
    });
    let m = marching_cubes_scalar(&v, 0.0, None, &ras()).unwrap();
    assert_watertight(&m, "sphere");
    let r_ = Topology::build(&m).validate(&m);
    assert_eq!((r_.components, r_.genus()), (1, Some(0)));
    let (vol, area) = (signed_volume(&m), total_area(&m));
    assert!(rel(vol, 4.0 / 3.0 * PI * r * r * r) < 0.01, "volume {vol}");
    assert!(rel(area, 4.0 * PI * r * r) < 0.01, "area {area}");
    // Vertices lie on the sphere to a small fraction of a voxel.
    let worst = m
        .positions()
        .iter()
        .map(|p| ((p - c).norm() - r).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "max radial error {worst}");
    // With its own threshold mask as support: the same surface.
    let s = threshold(&v, 0.0);
    let m2 = marching_cubes_scalar(&v, 0.0, Some(&s), &ras()).unwrap();
    assert_eq!(m, m2);
}

#[test]
fn mask_sphere_volume_bias() {
    let r = 14.0;
    let c = Point3::new(17.0, 17.0, 17.0);
    let v = sample([35, 35, 35], Matrix4::identity(), |p| {
        (r - (p - c).norm()) as f32
    });
    let mask = threshold(&v, 0.0);
    let m = marching_cubes_mask(&mask, &ras()).unwrap();
    assert_watertight(&m, "mask sphere");
    let vol = signed_volume(&m);
    let voxels = mask.data().iter().filter(|&&x| x != 0).count() as f64;
    let exact = 4.0 / 3.0 * PI * r * r * r;
    // The staircase surface cuts the convex voxel corners and fills the concave ones: it encloses
    // slightly less than the voxel count (0.27 % here, r = 14 voxels) and is within 1 % of the
    // analytic volume.
    let bias = (voxels - vol) / voxels;
    assert!(bias > 0.0 && bias < 0.01, "bias {bias}");
    assert!(rel(vol, exact) < 0.01, "vol {vol} exact {exact}");
    assert!(rel(voxels, exact) < 0.01, "voxels {voxels} exact {exact}");
}

#[test]
fn anisotropic_spheroid_in_world_mm() {
    // Voxels 0.5 x 0.5 x 2 mm; prolate spheroid a = b = 6 mm, c = 15 mm.
    let (a, cz) = (6.0, 15.0);
    let aff = scaling(0.5, 0.5, 2.0);
    let centre = Point3::new(8.0, 8.0, 20.0);
    let v = sample([33, 33, 21], aff, |p| {
        let d = p - centre;
        let q = ((d.x / a).powi(2) + (d.y / a).powi(2) + (d.z / cz).powi(2)).sqrt();
        // Roughly a distance in mm near the surface.
        ((1.0 - q) * a) as f32
    });
    let m = marching_cubes_scalar(&v, 0.0, None, &ras()).unwrap();
    assert_watertight(&m, "spheroid");
    let e = (1.0 - a * a / (cz * cz)).sqrt();
    let area = 2.0 * PI * a * a * (1.0 + cz / (a * e) * e.asin());
    let vol = 4.0 / 3.0 * PI * a * a * cz;
    assert!(rel(signed_volume(&m), vol) < 0.01, "{}", signed_volume(&m));
    assert!(rel(total_area(&m), area) < 0.01, "{}", total_area(&m));
    let (lo, hi) = bounding_box(&m).unwrap();
    assert!((hi.z - lo.z - 2.0 * cz).abs() < 0.5, "z extent {lo} {hi}");
    assert!((hi.x - lo.x - 2.0 * a).abs() < 0.2, "x extent {lo} {hi}");
}

#[test]
fn scalar_torus_genus_one() {
    let (big, small) = (12.0, 5.0);
    let c = Point3::new(19.0, 19.0, 8.0);
    let v = sample([39, 39, 17], Matrix4::identity(), |p| {
        let d = p - c;
        let q = ((d.x * d.x + d.y * d.y).sqrt() - big).hypot(d.z);
        (small - q) as f32
    });
    let m = marching_cubes_scalar(&v, 0.0, None, &ras()).unwrap();
    assert_watertight(&m, "torus");
    let r = Topology::build(&m).validate(&m);
    assert_eq!((r.components, r.genus()), (1, Some(1)));
    assert!(rel(signed_volume(&m), 2.0 * PI * PI * big * small * small) < 0.01);
    assert!(rel(total_area(&m), 4.0 * PI * PI * big * small) < 0.01);
}

#[test]
fn mirrored_affine_gives_the_same_world_surface() {
    // The same voxels in world space, stored once with +x and once with -x (LAS-like) columns.
    let dims = [9, 7, 6];
    let aff = Matrix4::new(
        0.8, 0.0, 0.0, -3.0, //
        0.0, 1.1, 0.0, 2.0, //
        0.0, 0.0, 1.5, 5.0, //
        0.0, 0.0, 0.0, 1.0,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let data: Vec<u8> = (0..dims.iter().product::<usize>())
        .map(|_| rng.random_bool(0.5) as u8)
        .collect();
    let a = Volume::new(dims, data.clone(), aff).unwrap();
    // Voxel i of `b` is voxel nx - 1 - i of `a`.
    let mut mirrored = vec![0u8; data.len()];
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                mirrored[i + dims[0] * (j + dims[1] * k)] =
                    data[(dims[0] - 1 - i) + dims[0] * (j + dims[1] * k)];
            }
        }
    }
    let flip = Matrix4::new(
        -1.0,
        0.0,
        0.0,
        (dims[0] - 1) as f64,
        0.0,
        1.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let b = Volume::new(dims, mirrored, aff * flip).unwrap();
    assert!(b.voxel_to_world().fixed_view::<3, 3>(0, 0).determinant() < 0.0);
    let ma = marching_cubes_mask(&a, &ras()).unwrap();
    let mb = marching_cubes_mask(&b, &ras()).unwrap();
    assert_watertight(&ma, "a");
    assert_watertight(&mb, "mirrored");
    assert_eq!(ma.n_faces(), mb.n_faces());
    let (va, vb) = (signed_volume(&ma), signed_volume(&mb));
    assert!(va > 0.0 && (va - vb).abs() < 1e-9 * va, "{va} {vb}");
    let (la, ha) = bounding_box(&ma).unwrap();
    let (lb, hb) = bounding_box(&mb).unwrap();
    assert!((la - lb).norm() < 1e-12 && (ha - hb).norm() < 1e-12);
    // The same vertex set.
    let key = |m: &TriMesh| {
        let mut v: Vec<[i64; 3]> = m
            .positions()
            .iter()
            .map(|p| [p.x, p.y, p.z].map(|c| (c * 1e6).round() as i64))
            .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(key(&ma), key(&mb));

    // Stored transposed (j fastest): swap the data axes and the affine columns.
    let t_dims = [dims[1], dims[0], dims[2]];
    let mut transposed = vec![0u8; data.len()];
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                transposed[j + dims[1] * (i + dims[0] * k)] = data[i + dims[0] * (j + dims[1] * k)];
            }
        }
    }
    let swap = Matrix4::new(
        0.0, 1.0, 0.0, 0.0, //
        1.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, 1.0, 0.0, //
        0.0, 0.0, 0.0, 1.0,
    );
    let c = Volume::new(t_dims, transposed, aff * swap).unwrap();
    let mc = marching_cubes_mask(&c, &ras()).unwrap();
    assert_watertight(&mc, "transposed");
    assert!((signed_volume(&mc) - va).abs() < 1e-9 * va);
    assert_eq!(key(&ma), key(&mc));
}

#[test]
fn lps_negates_x_and_y_and_keeps_volume_positive() {
    let aff = Matrix4::new_translation(&Vector3::new(10.0, -4.0, 3.0)) * scaling(1.0, 2.0, 0.5);
    let v = sample([6, 5, 8], aff, |p| {
        (p.x > 11.0 && p.y < 2.0 && p.z > 4.0) as u8
    });
    let r = marching_cubes_mask(&v, &ras()).unwrap();
    let l = marching_cubes_mask(
        &v,
        &McParams {
            space: Space::Lps,
            ..McParams::default()
        },
    )
    .unwrap();
    assert_watertight(&l, "lps");
    assert_eq!(r.faces(), l.faces());
    for (p, q) in r.positions().iter().zip(l.positions()) {
        assert_eq!((q.x, q.y, q.z), (-p.x, -p.y, p.z));
    }
    assert!((signed_volume(&r) - signed_volume(&l)).abs() < 1e-9);
}

#[test]
fn single_voxel_border_and_empty() {
    let one = Volume::new([1, 1, 1], vec![1u8], scaling(2.0, 2.0, 2.0)).unwrap();
    let m = marching_cubes_mask(&one, &ras()).unwrap();
    assert_watertight(&m, "single voxel");
    assert!((signed_volume(&m) - 8.0 / 6.0).abs() < 1e-12);

    // A full block touches every border: closed half a voxel outside the border voxels.
    let full = Volume::new([4, 3, 5], vec![1u8; 60], Matrix4::identity()).unwrap();
    let m = marching_cubes_mask(&full, &ras()).unwrap();
    assert_watertight(&m, "full block");
    let (lo, hi) = bounding_box(&m).unwrap();
    assert_eq!(
        (lo, hi),
        (Point3::new(-0.5, -0.5, -0.5), Point3::new(3.5, 2.5, 4.5))
    );
    // A scalar field above the level everywhere: the same connectivity, capped at the border
    // voxel centres (0.001 voxel outside them).
    let fv = Volume::new([4, 3, 5], vec![3.0f32; 60], Matrix4::identity()).unwrap();
    let ms = marching_cubes_scalar(&fv, 1.0, None, &ras()).unwrap();
    assert_watertight(&ms, "scalar block");
    assert_eq!(m.faces(), ms.faces());
    let (lo, hi) = bounding_box(&ms).unwrap();
    let e = medsurf::surface::T_MIN;
    assert!((lo - Point3::new(-e, -e, -e)).norm() < 1e-12, "{lo}");
    assert!(
        (hi - Point3::new(3.0 + e, 2.0 + e, 4.0 + e)).norm() < 1e-12,
        "{hi}"
    );

    let empty = Volume::new([5, 5, 5], vec![0u8; 125], Matrix4::identity()).unwrap();
    assert!(marching_cubes_mask(&empty, &ras()).unwrap().is_empty());
    let zero = Volume::new([0, 3, 3], Vec::<u8>::new(), Matrix4::identity()).unwrap();
    assert!(marching_cubes_mask(&zero, &ras()).unwrap().is_empty());
}

#[test]
fn diagonal_neighbours_stay_separate_and_manifold() {
    // Voxels touching along an edge only, and at a corner only.
    let edge = Volume::new([2, 2, 1], vec![1, 0, 0, 1], Matrix4::identity()).unwrap();
    let m = marching_cubes_mask(&edge, &ras()).unwrap();
    assert_watertight(&m, "edge contact");
    assert_eq!(Topology::build(&m).validate(&m).components, 2);
    let mut d = vec![0u8; 8];
    d[0] = 1;
    d[7] = 1;
    let corner = Volume::new([2, 2, 2], d, Matrix4::identity()).unwrap();
    let m = marching_cubes_mask(&corner, &ras()).unwrap();
    assert_watertight(&m, "corner contact");
    assert_eq!(Topology::build(&m).validate(&m).components, 2);
    // A 3D checkerboard: every face of every cube is ambiguous.
    let cb = sample([6, 6, 6], Matrix4::identity(), |p| {
        ((p.x + p.y + p.z).round() as i64 % 2 == 0) as u8
    });
    let m = marching_cubes_mask(&cb, &ras()).unwrap();
    assert_watertight(&m, "checkerboard");
    assert_eq!(Topology::build(&m).validate(&m).components, 108);
}

#[test]
fn scalar_level_equal_to_voxel_values_has_no_degenerate_faces() {
    // Integer intensities with the level on a value: vertices would sit on grid corners.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let v = Volume::new(
        [12, 11, 10],
        (0..1320).map(|_| rng.random_range(0..4) as f32).collect(),
        Matrix4::identity(),
    )
    .unwrap();
    for level in [0.0, 1.0, 2.0] {
        let m = marching_cubes_scalar(&v, level, None, &ras()).unwrap();
        assert_watertight(&m, &format!("level {level}"));
    }
}

#[test]
fn scalar_mode_with_support_follows_the_support() {
    // Two blobs; the support keeps only the first: one component, at the iso-level.
    let v = sample([30, 16, 16], Matrix4::identity(), |p| {
        let a = 5.0 - (p - Point3::new(7.5, 7.5, 7.5)).norm();
        let b = 5.0 - (p - Point3::new(21.5, 7.5, 7.5)).norm();
        a.max(b) as f32
    });
    let support = v
        .with_data(
            (0..v.len())
                .map(|n| (v.data()[n] > 0.0 && n % 30 < 15) as u8)
                .collect(),
        )
        .unwrap();
    let params = McParams {
        surface: SurfaceKind::Scalar,
        space: Space::Ras,
        ..McParams::default()
    };
    let m = marching_cubes(&v, &support, 0.0, &params).unwrap();
    assert_watertight(&m, "support");
    assert_eq!(Topology::build(&m).validate(&m).components, 1);
    // The same as the iso-surface of the first blob alone.
    let first = sample([30, 16, 16], Matrix4::identity(), |p| {
        (5.0 - (p - Point3::new(7.5, 7.5, 7.5)).norm()) as f32
    });
    let alone = marching_cubes_scalar(&first, 0.0, None, &ras()).unwrap();
    assert_eq!(alone.n_faces(), m.n_faces());
    assert!((signed_volume(&m) - signed_volume(&alone)).abs() < 1e-9);
    let mask_mode = marching_cubes(&v, &support, 0.0, &McParams::default()).unwrap();
    assert_eq!(mask_mode.faces(), m.faces());
}

#[test]
fn extract_is_segment_then_marching_cubes_at_the_lower_bound() {
    // Two blobs of radius 5 and 3 (intensity = distance inside the surface).
    let v = sample([30, 16, 16], scaling(0.5, 0.5, 1.0), |p| {
        let a = 2.5 - (p - Point3::new(3.75, 3.75, 7.5)).norm();
        let b = 1.5 - (p - Point3::new(10.75, 3.75, 7.5)).norm();
        a.max(b) as f32
    });
    let tp = ThresholdParams {
        lower: Some(0.2),
        largest_component: true,
        ..Default::default()
    };
    for surface in [SurfaceKind::Mask, SurfaceKind::Scalar] {
        let params = McParams {
            surface,
            space: Space::Lps,
            ..McParams::default()
        };
        let ex = extract(&v, &tp, &params).unwrap();
        let seg = segment(&v, &tp).unwrap();
        assert_eq!(ex.segmentation, seg);
        assert_eq!(ex.segmentation.components_removed, 1);
        let level = (surface == SurfaceKind::Scalar).then_some(0.2f32);
        assert_eq!(ex.level, level);
        let direct = marching_cubes(&v, &seg.mask, level.unwrap_or(0.5), &params).unwrap();
        assert_eq!(ex.mesh, direct);
        assert_watertight(&ex.mesh, "extract");
        assert_eq!(Topology::build(&ex.mesh).validate(&ex.mesh).components, 1);
    }
    // The errors: invalid thresholds, a scalar surface of a label, an empty segmentation.
    let scalar = McParams {
        surface: SurfaceKind::Scalar,
        space: Space::Ras,
        ..McParams::default()
    };
    let none = ThresholdParams::default();
    assert!(matches!(
        extract(&v, &none, &ras()),
        Err(ExtractError::Threshold(ThresholdError::Mode { .. }))
    ));
    let label = ThresholdParams {
        label: Some(1.0),
        ..Default::default()
    };
    assert_eq!(
        extract(&v, &label, &scalar).unwrap_err(),
        ExtractError::ScalarOfLabel
    );
    let high = ThresholdParams {
        lower: Some(7.0),
        upper: Some(9.0),
        ..Default::default()
    };
    let e = extract(&v, &high, &ras()).unwrap_err();
    let (lo, hi) = medsurf::volume::intensity_range(&v).unwrap();
    assert_eq!(
        e.to_string(),
        format!(
            "no voxel passes the threshold [7, 9]: the intensities range from {lo} to {hi}; \
             choose another threshold"
        )
    );
}

#[test]
fn identical_output_for_one_and_two_threads() {
    let c = Point3::new(20.0, 18.0, 30.0);
    let v = sample([41, 37, 61], scaling(0.9, 1.0, 1.2), |p| {
        (15.0 - (p - c).norm() + 2.0 * (p.x * 0.7).sin()) as f32
    });
    let run = |n: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        pool.install(|| {
            (
                marching_cubes_scalar(&v, 0.0, None, &ras()).unwrap(),
                marching_cubes_mask(&threshold(&v, 0.0), &ras()).unwrap(),
            )
        })
    };
    let (a1, b1) = run(1);
    let (a2, b2) = run(2);
    assert!(a1.n_faces() > 1000);
    assert_eq!(a1, a2);
    assert_eq!(b1, b2);
    assert_watertight(&a1, "scalar");
    assert_watertight(&b1, "mask");
}

/// A random 0/1 volume with the given density.
fn noise_mask(dims: [usize; 3], density: f64, seed: u64) -> Mask {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = dims.iter().product();
    let d = (0..n).map(|_| rng.random_bool(density) as u8).collect();
    Volume::new(dims, d, Matrix4::identity()).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_masks_are_watertight(
        nx in 1usize..12, ny in 1usize..12, nz in 1usize..20,
        density in 0.05f64..0.95, seed in any::<u64>(),
    ) {
        let mask = noise_mask([nx, ny, nz], density, seed);
        let m = marching_cubes_mask(&mask, &ras()).unwrap();
        if mask.data().iter().all(|&x| x == 0) {
            prop_assert!(m.is_empty());
        } else {
            let r = Topology::build(&m).validate(&m);
            prop_assert!(r.is_watertight(), "{:?}", r);
            prop_assert_eq!(r.zero_area_faces, 0);
            prop_assert_eq!(r.unreferenced_vertices, 0);
            prop_assert!(signed_volume(&m) > 0.0);
            // Every vertex is the midpoint of a grid edge: exactly one half coordinate.
            for p in m.positions() {
                let halves = [p.x, p.y, p.z].iter().filter(|c| c.fract().abs() == 0.5).count();
                prop_assert_eq!(halves, 1);
            }
        }
    }

    #[test]
    fn random_scalar_fields_are_watertight(
        nx in 1usize..10, ny in 1usize..10, nz in 1usize..18,
        level in -0.5f32..0.5, seed in any::<u64>(), mirror in any::<bool>(),
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = nx * ny * nz;
        let data: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let aff = scaling(if mirror { -0.7 } else { 0.7 }, 1.3, 0.4);
        let v = Volume::new([nx, ny, nz], data, aff).unwrap();
        let m = marching_cubes_scalar(&v, level, None, &ras()).unwrap();
        if v.data().iter().all(|&x| x <= level) {
            prop_assert!(m.is_empty());
        } else {
            let r = Topology::build(&m).validate(&m);
            prop_assert!(r.is_watertight(), "{:?}", r);
            prop_assert_eq!(r.zero_area_faces, 0);
            prop_assert!(signed_volume(&m) > 0.0);
        }
        // A random support on top: still watertight.
        let support = noise_mask([nx, ny, nz], 0.5, seed ^ 1);
        let mut support = support;
        support.set_voxel_to_world(aff).unwrap();
        let ms = marching_cubes_scalar(&v, level, Some(&support), &ras()).unwrap();
        if !ms.is_empty() {
            let r = Topology::build(&ms).validate(&ms);
            prop_assert!(r.is_watertight(), "{:?}", r);
            prop_assert!(signed_volume(&ms) > 0.0);
        }
    }
}

// ---- Real data and the `medsurf extract` command ----

mod extract {
    use super::*;
    use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr};
    use medsurf::mesh::io::read_mesh;
    use medsurf::volume::nifti::{LoadParams, load_nifti};
    use medsurf::volume::threshold::{ThresholdParams, segment};

    const MNI: &str = "samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz";

    fn run_extract(dir: &Dir, surface: &str, extra: &[&str]) -> (TriMesh, serde_json::Value) {
        let out = dir.join(&format!("{surface}.ply"));
        let rep = dir.join(&format!("{surface}.json"));
        let mut args = vec![
            "extract".to_string(),
            repo_path(MNI).display().to_string(),
            "-o".into(),
            out.display().to_string(),
            "--lower".into(),
            "20".into(),
            "--surface".into(),
            surface.into(),
            "--report".into(),
            rep.display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = medsurf(&args);
        assert_exit(&o, 0);
        let header = std::fs::read(&out).unwrap();
        let text = String::from_utf8_lossy(&header[..200]);
        let space = if extra.contains(&"lps") { "LPS" } else { "RAS" };
        assert!(text.contains(&format!("comment SPACE={space}")), "{text}");
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
        (read_mesh(&out).unwrap(), report)
    }

    #[test]
    fn mni_scalar_surface() {
        let dir = Dir::new("mc-mni-scalar");
        let (m, r) = run_extract(&dir, "scalar", &[]);
        assert_watertight(&m, "MNI scalar");
        let v = Topology::build(&m).validate(&m);
        assert_eq!((v.components, v.genus()), (1, Some(0)));
        // scikit-image at level 20: 261,792 faces enclosing 1,907,117 mm^3.
        assert!(rel(m.n_faces() as f64, 261_792.0) < 0.01, "{}", m.n_faces());
        assert!(
            rel(signed_volume(&m), 1_907_117.0) < 0.005,
            "{}",
            signed_volume(&m)
        );
        // Inside the sampled extent (the cap where the brain meets the bottom slice lies 0.001 mm
        // below it).
        let (lo, hi) = bounding_box(&m).unwrap();
        let e = 1.01e-3;
        assert!(lo.x >= -98.0 - e && hi.x <= 98.0 + e, "{lo} {hi}");
        assert!(lo.y >= -134.0 - e && hi.y <= 98.0 + e, "{lo} {hi}");
        assert!(lo.z >= -72.0 - e && hi.z <= 116.0 + e, "{lo} {hi}");
        assert_eq!(r["watertight"], true);
        assert_eq!(r["faces"], m.n_faces());
        assert_eq!(r["voxels"], 1_886_539);
        assert_eq!(r["affine_source"], "sform");
        assert_eq!(r["affine"][0][3], -98.0);
        assert!(r["timings_ms"]["marching_cubes"].as_f64().unwrap() > 0.0);
    }

    /// `--upsample`: `auto` leaves an isotropic image alone; explicit factors extract on the
    /// finer grid (the same volume, more faces) and the report says so.
    #[test]
    fn upsample_factors_refine_the_grid() {
        let dir = Dir::new("mc-mni-upsample");
        let (plain, _) = run_extract(&dir, "scalar", &[]);
        let (auto, r) = run_extract(&dir, "scalar", &["--upsample", "auto"]);
        assert_eq!(
            auto, plain,
            "auto on a 1 mm isotropic image changes nothing"
        );
        assert!(r.get("upsampled").is_none(), "{}", r["upsampled"]);
        let (fine, r) = run_extract(&dir, "scalar", &["--upsample", "1,1,2"]);
        let up = &r["upsampled"];
        assert_eq!(up["applied"], true, "{up}");
        assert_eq!(up["factors"], serde_json::json!([1, 1, 2]));
        assert_eq!(up["upsampled_dims"], serde_json::json!([197, 233, 378]));
        assert_eq!(
            up["upsampled_spacing_mm"],
            serde_json::json!([1.0, 1.0, 0.5])
        );
        assert_eq!(r["voxel_volume_mm3"], 0.5);
        assert!(fine.n_faces() as f64 > 1.3 * plain.n_faces() as f64);
        assert!(rel(signed_volume(&fine), signed_volume(&plain)) < 0.01);
        assert_watertight(&fine, "MNI upsampled");
        let o = medsurf([
            "extract",
            &repo_path(MNI).display().to_string(),
            "-o",
            &dir.join("bad.ply").display().to_string(),
            "--lower",
            "20",
            "--upsample",
            "1,2",
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("three factors"), "{}", stderr(&o));
    }

    #[test]
    fn mni_mask_surface_and_lps() {
        let dir = Dir::new("mc-mni-mask");
        let (m, r) = run_extract(&dir, "mask", &[]);
        assert_watertight(&m, "MNI mask");
        assert!(
            rel(signed_volume(&m), 1_886_539.0) < 0.002,
            "{}",
            signed_volume(&m)
        );
        assert!(rel(r["mesh_volume_mm3"].as_f64().unwrap(), signed_volume(&m)) < 1e-9);
        let (l, _) = run_extract(&dir, "mask", &["--space", "lps"]);
        assert_eq!(l.faces(), m.faces());
        for (p, q) in m.positions().iter().zip(l.positions()) {
            assert_eq!((q.x, q.y, q.z), (-p.x, -p.y, p.z));
        }
        assert!(rel(signed_volume(&l), signed_volume(&m)) < 1e-12);
    }

    #[test]
    fn las_big_endian_volume_matches_its_ras_restorage() {
        let path = repo_path("tests/data/volumes/anatomical.nii");
        let las = load_nifti(&path, &LoadParams::default()).unwrap().volume;
        assert!(las.voxel_to_world()[(0, 0)] < 0.0, "the file is LAS");
        let tp = ThresholdParams {
            otsu: true,
            ..Default::default()
        };
        let mask = segment(&las, &tp).unwrap().mask;
        // Re-store RAS: reverse the x axis of the data, move the origin to the other end.
        let [nx, ny, nz] = mask.dims();
        let mut data = vec![0u8; mask.len()];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    data[i + nx * (j + ny * k)] = *mask.get(nx - 1 - i, j, k);
                }
            }
        }
        let mut flip = Matrix4::identity();
        flip[(0, 0)] = -1.0;
        flip[(0, 3)] = (nx - 1) as f64;
        let ras_mask = Volume::new(mask.dims(), data, mask.voxel_to_world() * flip).unwrap();
        assert!(ras_mask.voxel_to_world()[(0, 0)] > 0.0);
        let a = marching_cubes_mask(&mask, &ras()).unwrap();
        let b = marching_cubes_mask(&ras_mask, &ras()).unwrap();
        assert_watertight(&a, "LAS");
        assert_watertight(&b, "RAS");
        let (va, vb) = (signed_volume(&a), signed_volume(&b));
        assert!(va > 0.0 && rel(vb, va) < 1e-12, "{va} {vb}");
        let (la, ha) = bounding_box(&a).unwrap();
        let (lb, hb) = bounding_box(&b).unwrap();
        assert!((la - lb).norm() < 1e-9 && (ha - hb).norm() < 1e-9);
        assert_eq!(a.n_faces(), b.n_faces());
    }

    #[test]
    fn empty_segmentation_is_an_error_without_output() {
        let dir = Dir::new("mc-empty");
        let out = dir.join("x.ply");
        let o = medsurf([
            "extract",
            &repo_path(MNI).display().to_string(),
            "-o",
            &out.display().to_string(),
            "--lower",
            "1000",
        ]);
        assert_exit(&o, 1);
        let e = stderr(&o);
        assert!(
            e.contains(">= 1000") && e.contains("range from 0 to"),
            "{e}"
        );
        assert!(!out.exists());
        assert!(dir.listing().is_empty(), "{:?}", dir.listing());
    }

    #[test]
    fn bad_arguments_exit_2() {
        let dir = Dir::new("mc-badargs");
        let out = dir.join("x.ply").display().to_string();
        let mni = repo_path(MNI).display().to_string();
        for args in [
            vec!["extract", &mni, "-o", &out],
            vec!["extract", &mni, "-o", &out, "--lower", "1", "--otsu"],
            vec![
                "extract",
                &mni,
                "-o",
                &out,
                "--label",
                "3",
                "--surface",
                "scalar",
            ],
            vec![
                "extract",
                &mni,
                "-o",
                &out,
                "--lower",
                "1",
                "--surface",
                "smooth",
            ],
        ] {
            let o = medsurf(&args);
            assert_exit(&o, 2);
            assert!(!stderr(&o).is_empty());
        }
        let o = medsurf(["extract", "/nonexistent.nii", "-o", &out, "--lower", "1"]);
        assert_exit(&o, 1);
        assert!(stderr(&o).contains("nonexistent.nii"), "{}", stderr(&o));
        assert!(dir.listing().is_empty());
    }
}
