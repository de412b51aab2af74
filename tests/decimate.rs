//! Decimation (issue 16): closed, manifold, intersection-free results within a distance bound,
//! volume kept, deterministic, clear errors on bad input.

use crate::util::{Dir, assert_exit, medsurf, stderr};
use medsurf::mesh::decimate::{DecimateError, DecimateParams, decimate, distance_to_input};
use medsurf::mesh::intersect::self_intersections;
use medsurf::mesh::io::{WriteOptions, read_mesh, write_mesh};
use medsurf::mesh::noise::{NoiseParams, add_noise};
use medsurf::mesh::{Topology, TriMesh, shapes, signed_volume};
use medsurf::metrics::NearestTriangle;
use medsurf::surface::{McParams, marching_cubes_mask};
use medsurf::volume::{Mask, Volume};
use nalgebra::{Matrix4, Point3};

/// A voxelised ball (radius 9 voxels of 1 mm) through mask marching cubes, with normal noise of
/// 0.1 mean edge lengths: a staircase surface with many coplanar faces, noise on top.
fn noisy_mc_sphere() -> TriMesh {
    let n = 24;
    let c = (n as f64 - 1.0) / 2.0;
    let mut d = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r2 = (i as f64 - c).powi(2) + (j as f64 - c).powi(2) + (k as f64 - c).powi(2);
                d.push((r2 <= 81.0) as u8);
            }
        }
    }
    let mask: Mask = Volume::new([n, n, n], d, Matrix4::identity()).unwrap();
    let mc = marching_cubes_mask(&mask, &McParams::default()).unwrap();
    add_noise(
        &mc,
        &NoiseParams {
            sigma: 0.1,
            seed: 7,
            ..NoiseParams::default()
        },
    )
    .unwrap()
}

fn ratio(r: f64) -> DecimateParams {
    DecimateParams {
        ratio: Some(r),
        ..DecimateParams::default()
    }
}

/// Asserts the guarantees: closed, manifold, oriented, no self-intersection, the face target
/// met, the volume within `vol_tol`, the Hausdorff distance within `hausdorff`.
fn assert_good(input: &TriMesh, out: &TriMesh, target: usize, vol_tol: f64, hausdorff: f64) {
    let v = Topology::build(out).validate(out);
    assert!(v.is_watertight(), "{v:?}");
    let vin = Topology::build(input).validate(input);
    assert_eq!(v.genus(), vin.genus(), "topology changed: {v:?}");
    assert_eq!(self_intersections(out).pairs, 0);
    assert!(out.n_faces() <= target + 1, "{} > {target}", out.n_faces());
    let dv = (signed_volume(out) - signed_volume(input)) / signed_volume(input);
    assert!(dv.abs() <= vol_tol, "volume change {dv}");
    let d = distance_to_input(out, input).unwrap();
    assert!(d.hausdorff <= hausdorff, "{d:?}");
    assert!(d.mean > 0.0 && d.mean <= d.hausdorff, "{d:?}");
}

#[test]
fn icosphere_to_ten_percent_keeps_the_guarantees() {
    let m = shapes::icosphere(4, 10.0); // 5120 faces, edges ~0.75
    let (out, rep) = decimate(&m, &ratio(0.1)).unwrap();
    assert_eq!(rep.faces_before, 5120);
    assert_eq!(rep.faces_after, out.n_faces());
    assert_eq!(rep.target_faces, 512);
    assert_good(&m, &out, 512, 0.005, 0.5);
}

/// A shell 0.3 mm thick: two concentric spheres (the inner one wound inwards), 10240 faces. At
/// 2 % the coarse faces of one sphere would cut through the other; those collapses are refused
/// (faces of the other sphere are found through the grid) and the result stays free of
/// self-intersections.
#[test]
fn thin_shell_collapses_that_would_cut_the_other_wall_are_refused() {
    let outer = shapes::icosphere(4, 10.0);
    let inner = shapes::icosphere(4, 9.7);
    let n = outer.n_vertices() as u32;
    let (mut pos, mut faces) = outer.into_parts();
    let (pi, fi) = inner.into_parts();
    pos.extend(pi);
    faces.extend(fi.into_iter().map(|[a, b, c]| [a + n, c + n, b + n]));
    let m = TriMesh::new(pos, faces).unwrap();
    assert_eq!(self_intersections(&m).pairs, 0);
    let (out, rep) = decimate(&m, &ratio(0.02)).unwrap();
    assert!(rep.refused_intersection > 0, "{rep:?}");
    assert!(out.n_faces() < m.n_faces() / 4, "{rep:?}");
    assert_eq!(self_intersections(&out).pairs, 0);
    let v = Topology::build(&out).validate(&out);
    assert!(v.is_watertight(), "{v:?}");
    assert!(signed_volume(&out) > 0.0);
}

#[test]
fn torus_to_five_percent_keeps_genus_one() {
    let m = shapes::torus(10.0, 3.0, 96, 48); // 9216 faces
    let (out, _) = decimate(&m, &ratio(0.05)).unwrap();
    assert_good(&m, &out, (9216.0f64 * 0.05).round() as usize, 0.005, 1.0);
}

#[test]
fn noisy_marching_cubes_sphere_keeps_the_guarantees() {
    let m = noisy_mc_sphere();
    let target = (m.n_faces() as f64 * 0.1).round() as usize;
    let (out, rep) = decimate(&m, &ratio(0.1)).unwrap();
    assert_eq!(rep.faces_after, out.n_faces());
    assert_good(&m, &out, target, 0.005, 1.0);
    // Without volume preservation the same run is still valid, but the volume drifts more.
    let p = DecimateParams {
        preserve_volume: false,
        ..ratio(0.1)
    };
    let (free, _) = decimate(&m, &p).unwrap();
    assert_good(&m, &free, target, 0.05, 1.5);
    let v0 = signed_volume(&m);
    assert!(
        ((signed_volume(&out) - v0) / v0).abs() < ((signed_volume(&free) - v0) / v0).abs(),
        "volume preservation did not help"
    );
}

#[test]
fn max_error_bounds_the_distance_and_stops_on_its_own() {
    let m = noisy_mc_sphere();
    let bound = 0.3;
    let p = DecimateParams {
        max_error_mm: Some(bound),
        ..DecimateParams::default()
    };
    let (out, rep) = decimate(&m, &p).unwrap();
    assert!(rep.refused_error > 0, "{rep:?}");
    assert!(out.n_faces() < m.n_faces() / 2, "{rep:?}");
    let v = Topology::build(&out).validate(&out);
    assert!(v.is_watertight(), "{v:?}");
    let d = distance_to_input(&out, &m).unwrap();
    // The bound is checked at the new vertices and face samples; between samples and from the
    // input's side the distance may exceed it a little.
    assert!(d.result_to_input_max <= 1.5 * bound, "{d:?}");
    // A tighter bound keeps more faces.
    let tight = DecimateParams {
        max_error_mm: Some(0.1),
        ..DecimateParams::default()
    };
    let (out2, _) = decimate(&m, &tight).unwrap();
    assert!(out2.n_faces() > out.n_faces());
}

/// The largest distance from the input's vertices and face centroids to `out` (exact
/// point-triangle distances through parry's BVH).
fn input_points_to_result_max(input: &TriMesh, out: &TriMesh) -> f64 {
    let to_out = NearestTriangle::new(out).unwrap();
    let mut pts = input.positions().to_vec();
    pts.extend((0..input.n_faces()).map(|f| {
        let [a, b, c] = input.triangle(f);
        Point3::from((a.coords + b.coords + c.coords) / 3.0)
    }));
    to_out
        .nearest_many(&pts)
        .iter()
        .fold(0.0f64, |m, x| m.max(x.1))
}

/// `max_error_mm` is a true bound from the input's side: with a face target far below what the
/// bound allows, every input vertex and face centroid stays within the bound of the result
/// (exactly, not only at the new vertices), while the same target without the bound leaves
/// input vertices further away. On a noisy sphere and a noisy torus.
#[test]
fn max_error_bounds_the_distance_from_every_input_point() {
    let torus = add_noise(
        &shapes::torus(10.0, 3.0, 96, 48),
        &NoiseParams {
            sigma: 0.15,
            seed: 3,
            ..NoiseParams::default()
        },
    )
    .unwrap();
    for (m, bound) in [(noisy_mc_sphere(), 0.25), (torus, 0.2)] {
        let (free, _) = decimate(&m, &ratio(0.02)).unwrap();
        let free_max = input_points_to_result_max(&m, &free);
        assert!(free_max > bound, "the bound would not bind: {free_max}");
        let p = DecimateParams {
            max_error_mm: Some(bound),
            ..ratio(0.02)
        };
        let (out, rep) = decimate(&m, &p).unwrap();
        assert!(rep.refused_error > 0, "{rep:?}");
        assert!(out.n_faces() < m.n_faces() / 4, "{rep:?}");
        let max = input_points_to_result_max(&m, &out);
        assert!(max <= bound * (1.0 + 1e-9), "{max} > {bound}: {rep:?}");
        let d = distance_to_input(&out, &m).unwrap();
        assert!(d.input_to_result_max <= bound * (1.0 + 1e-9), "{d:?}");
        let v = Topology::build(&out).validate(&out);
        assert!(v.is_watertight(), "{v:?}");
        assert_eq!(self_intersections(&out).pairs, 0);
    }
}

#[test]
fn target_faces_and_ratio_one() {
    let m = shapes::icosphere(3, 5.0); // 1280 faces
    let p = DecimateParams {
        target_faces: Some(300),
        ..DecimateParams::default()
    };
    let (out, _) = decimate(&m, &p).unwrap();
    assert!(
        out.n_faces() == 300 || out.n_faces() == 299,
        "{}",
        out.n_faces()
    );
    let (same, rep) = decimate(&m, &ratio(1.0)).unwrap();
    assert_eq!(rep.collapses, 0);
    assert_eq!(same, m);
}

#[test]
fn output_is_identical_for_one_and_two_threads() {
    let m = noisy_mc_sphere();
    let run = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| decimate(&m, &ratio(0.2)).unwrap().0)
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.faces(), b.faces());
    let bits = |m: &TriMesh| -> Vec<u64> {
        m.positions()
            .iter()
            .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn bad_input_and_parameters_are_refused() {
    // An open mesh: an icosphere with one face removed.
    let m = shapes::icosphere(2, 1.0);
    let (p, mut f) = m.clone().into_parts();
    f.pop();
    let open = TriMesh::new(p, f).unwrap();
    let e = decimate(&open, &ratio(0.5)).unwrap_err();
    assert_eq!(e, DecimateError::NotClosed(3));
    assert!(e.to_string().contains("not closed"), "{e}");
    for r in [0.0, -0.1, 1.5, f64::NAN] {
        assert!(matches!(
            decimate(&m, &ratio(r)),
            Err(DecimateError::BadRatio(_))
        ));
    }
    let zero = DecimateParams {
        target_faces: Some(0),
        ..DecimateParams::default()
    };
    assert_eq!(decimate(&m, &zero).unwrap_err(), DecimateError::ZeroTarget);
    assert_eq!(
        decimate(&m, &DecimateParams::default()).unwrap_err(),
        DecimateError::NoTarget
    );
    let both = DecimateParams {
        target_faces: Some(10),
        ..ratio(0.5)
    };
    assert_eq!(decimate(&m, &both).unwrap_err(), DecimateError::TwoTargets);
    // Flipped winding on one face.
    let (p, mut f) = m.clone().into_parts();
    f[0].swap(1, 2);
    let bad = TriMesh::new(p, f).unwrap();
    assert!(matches!(
        decimate(&bad, &ratio(0.5)),
        Err(DecimateError::NotOriented(_))
    ));
}

#[test]
fn cli_decimates_writes_a_report_and_refuses_bad_arguments() {
    let dir = Dir::new("decimate-cli");
    let input = dir.join("in.ply");
    let m = noisy_mc_sphere();
    write_mesh(&input, &m, &WriteOptions::default()).unwrap();
    let (out, rep) = (dir.join("out.ply"), dir.join("r.json"));
    let o = medsurf([
        "decimate",
        input.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--ratio",
        "0.2",
        "--report",
        rep.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let d = read_mesh(&out).unwrap();
    let (lib, _) = decimate(&m, &ratio(0.2)).unwrap();
    assert_eq!(
        d.faces(),
        lib.faces(),
        "the CLI runs the library's decimation"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert_eq!(r["faces_before"].as_u64(), Some(m.n_faces() as u64));
    assert_eq!(r["faces_after"].as_u64(), Some(d.n_faces() as u64));
    let h = r["distance_to_input"]["hausdorff"].as_f64().unwrap();
    let mean = r["distance_to_input"]["mean"].as_f64().unwrap();
    assert!(h > 0.0 && h < 1.0 && mean > 0.0 && mean < h, "{r}");
    // `medsurf info --distance-to` measures the same distances.
    let o = medsurf([
        "info",
        out.to_str().unwrap(),
        "--distance-to",
        input.to_str().unwrap(),
        "--json",
    ]);
    assert_exit(&o, 0);
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["distance_to"]["hausdorff"].as_f64(), Some(h));
    assert_eq!(info["distance_to"]["mean"].as_f64(), Some(mean));
    // Bad arguments: clear errors, exit code 1 or 2, nothing written.
    let bad = dir.join("bad.ply");
    let run = |extra: &[&str]| {
        let mut a = vec![
            "decimate",
            input.to_str().unwrap(),
            "-o",
            bad.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        medsurf(a)
    };
    let o = run(&["--ratio", "1.5"]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains("ratio must be in (0, 1]"),
        "{}",
        stderr(&o)
    );
    let o = run(&["--target-faces", "0"]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("target_faces must be at least 1"));
    let o = run(&[]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("--ratio, --target-faces or --max-error"));
    let o = run(&["--ratio", "0.5", "--target-faces", "10"]);
    assert_exit(&o, 2);
    // An open mesh names the problem and the file.
    let (p, mut f) = m.into_parts();
    f.truncate(f.len() - 1);
    let open = dir.join("open.ply");
    write_mesh(
        &open,
        &TriMesh::new(p, f).unwrap(),
        &WriteOptions::default(),
    )
    .unwrap();
    let o = medsurf([
        "decimate",
        open.to_str().unwrap(),
        "-o",
        bad.to_str().unwrap(),
        "--ratio",
        "0.5",
    ]);
    assert_exit(&o, 1);
    let e = stderr(&o);
    assert!(e.contains("open.ply") && e.contains("not closed"), "{e}");
    // A missing output folder is found before any work.
    let o = medsurf([
        "decimate",
        input.to_str().unwrap(),
        "-o",
        dir.join("nope/x.ply").to_str().unwrap(),
        "--ratio",
        "0.5",
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("does not exist"));
    assert!(!bad.exists());
}

const PIPELINE: &str = "\
name: dec
input: vol.nii.gz
output: out/surface.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: mask }
  - decimate: { ratio: 0.25 }
  - volume_check: { reference: marching_cubes, tolerance: 0.01 }
  - write_ply: {}
";

#[test]
fn pipeline_stage_decimates_and_reports() {
    use medsurf::volume::nifti_write::{WriteOptions as NiftiOptions, write_nifti};
    use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
    let dir = Dir::new("decimate-pipe");
    let p = phantom(&PhantomParams {
        shape: PhantomShape::Sphere,
        dims: [24, 24, 24],
        spacing: [1.0, 1.0, 1.0],
        ..Default::default()
    })
    .unwrap();
    write_nifti(&dir.join("vol.nii.gz"), &p.volume, &NiftiOptions::default()).unwrap();
    std::fs::write(dir.join("p.yaml"), PIPELINE).unwrap();
    let o = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&o, 0);
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("out/surface.report.json")).unwrap(),
    )
    .unwrap();
    let st = r["stages"].as_array().unwrap();
    let mc = &st[2];
    let dec = &st[3];
    assert_eq!(dec["kind"], "decimate");
    let before = mc["faces"].as_u64().unwrap();
    let after = dec["faces"].as_u64().unwrap();
    assert_eq!(dec["decimate"]["faces_before"].as_u64(), Some(before));
    assert!(after <= (before as f64 * 0.25).round() as u64 + 1, "{dec}");
    assert_eq!(dec["watertight"], true);
    assert_eq!(dec["self_intersections"].as_u64(), Some(0));
    assert!(
        dec["decimate"]["distance_to_input_mm"]["hausdorff"]
            .as_f64()
            .unwrap()
            < 1.0
    );
    let out = read_mesh(dir.join("out/surface.ply")).unwrap();
    assert_eq!(out.n_faces() as u64, after);
    // Order and parameters are checked before any voxel is read.
    let bad = PIPELINE.replace(
        "  - volume_check",
        "  - denoise: { preset: noise }\n  - volume_check",
    );
    std::fs::write(dir.join("bad.yaml"), bad).unwrap();
    let o = medsurf(["validate", dir.join("bad.yaml").to_str().unwrap()]);
    assert_exit(&o, 2);
    assert!(
        stderr(&o).contains("after the decimation"),
        "{}",
        stderr(&o)
    );
    std::fs::write(
        dir.join("bad2.yaml"),
        PIPELINE.replace("ratio: 0.25", "ratio: 2"),
    )
    .unwrap();
    let o = medsurf(["validate", dir.join("bad2.yaml").to_str().unwrap()]);
    assert_exit(&o, 2);
    let e = stderr(&o);
    assert!(
        e.contains("bad2.yaml") && e.contains("ratio must be in (0, 1]"),
        "{e}"
    );
}
