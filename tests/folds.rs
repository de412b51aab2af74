//! Fold-free passes (issue 10): the exact self-intersection count against an independent
//! checker, and the bundled recipes on thin and speckled volumes built in code: no crossing
//! faces, no flipped faces, the marching-cubes volume kept within 1 %.

use crate::util::{Dir, assert_exit, medsurf, repo_path, stdout};
use serde_json::Value;

/// `medsurf info --self-intersections --json` of a mesh: (faces, pairs).
fn count(path: &std::path::Path) -> (u64, u64) {
    let o = medsurf([
        "info",
        path.to_str().unwrap(),
        "--self-intersections",
        "--json",
    ]);
    assert_exit(&o, 0);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let si = &v["self_intersections"];
    (si["faces"].as_u64().unwrap(), si["pairs"].as_u64().unwrap())
}

/// The exact count finds the faces PyMeshLab's per-face test selects (counts in
/// tests/data/README.md), on two crossing spheres, a sphere with vertices pushed through, and the
/// folded ultrasound surface of the unguarded denoiser.
#[test]
fn exact_count_matches_pymeshlab() {
    for (file, pymeshlab_faces) in [
        ("folded_two_spheres.ply", 82),
        ("folded_pushed_sphere.ply", 16),
        ("folded_us_phantom.ply", 235),
    ] {
        let (faces, pairs) = count(&repo_path(&format!("tests/data/meshes/{file}")));
        assert_eq!(faces, pymeshlab_faces, "{file}");
        assert!(pairs >= faces / 2, "{file}: {pairs} pairs");
    }
}

/// Marching-cubes surfaces touch themselves only along shared or coplanar boundaries: none of
/// that counts, also through an oblique, anisotropic affine (PyMeshLab flags 54 faces here).
#[test]
fn marching_cubes_surfaces_do_not_self_intersect() {
    let dir = Dir::new("mc-si");
    let out = dir.join("mc.ply");
    let o = medsurf([
        "extract",
        repo_path("tests/data/volumes/aniso_vox.nii.gz")
            .to_str()
            .unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--lower",
        "300",
    ]);
    assert_exit(&o, 0);
    assert_eq!(count(&out), (0, 0));
}

/// Runs a bundled pipeline on `input` with `sets`, asserts success and the fold and volume
/// guarantees of every denoise stage, and returns the report.
fn run_guarded(dir: &Dir, pipeline: &str, input: &std::path::Path, sets: &[&str]) -> Value {
    let out = dir.join("out.ply");
    let report = dir.join("report.json");
    let mut args = vec![
        "run".to_string(),
        repo_path(pipeline).display().to_string(),
        "--input".into(),
        input.display().to_string(),
        "--output".into(),
        out.display().to_string(),
        "--report".into(),
        report.display().to_string(),
    ];
    for s in sets {
        args.push("--set".into());
        args.push(s.to_string());
    }
    let o = medsurf(&args);
    assert_exit(&o, 0);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let stages = r["stages"].as_array().unwrap();
    let mut passes = 0;
    for s in stages.iter().filter(|s| s["kind"] == "denoise") {
        passes += 1;
        let name = s["name"].as_str().unwrap();
        if s["skipped"].is_string() {
            // Only a staircase pass after an upsampled extraction is skipped.
            assert_eq!(name, "staircase", "{pipeline}");
            assert_eq!(stages[2]["upsampled"]["applied"], true, "{pipeline}");
            assert_eq!(s["self_intersections"], 0, "{pipeline} {name}");
            continue;
        }
        assert_eq!(s["self_intersections"], 0, "{pipeline} {name}");
        // That 0 is the fold guard's (its input had no crossing, and its check judged the
        // output positions); the written surface is counted below.
        assert_eq!(
            s["denoise"]["crossing_free_by_guard"], true,
            "{pipeline} {name}"
        );
        assert_eq!(s["flipped_faces"], 0, "{pipeline} {name}");
        assert_eq!(s["watertight"], true, "{pipeline} {name}");
        let dv = s["relative_to_marching_cubes"].as_f64().unwrap();
        assert!(dv.abs() <= 0.01, "{pipeline} {name}: volume change {dv}");
        // The passes did their job: they moved the surface (a pass that avoids folds by hardly
        // moving would keep it on the marching-cubes staircase).
        let d = s["distance_to_mc_mm"]["mean"].as_f64().unwrap();
        assert!(d > 0.02, "{pipeline} {name}: mean distance to MC {d} mm");
    }
    assert_eq!(passes, 2);
    // The guard's verdict against an exact count of the output.
    assert_eq!(count(&out), (0, 0), "{pipeline}: the written surface");
    r
}

/// `medsurf phantom` into `dir/name` with the given options; returns the volume's path.
fn phantom(dir: &Dir, name: &str, options: &[&str]) -> std::path::PathBuf {
    let vol = dir.join(name);
    let mut args = vec!["phantom"];
    args.extend_from_slice(options);
    args.extend_from_slice(&["-o", vol.to_str().unwrap()]);
    assert_exit(&medsurf(&args), 0);
    vol
}

/// A speckled ultrasound-like ellipsoid in 4:1 slices (the bundled sample's recipe).
#[test]
fn speckled_thick_slices_do_not_fold() {
    let dir = Dir::new("fold-speckle");
    let vol = phantom(
        &dir,
        "v.nii.gz",
        &[
            "--shape",
            "ellipsoid",
            "--dims",
            "64,64,16",
            "--spacing",
            "0.5,0.5,2",
            "--speckle",
            "0.3",
            "--seed",
            "5",
        ],
    );
    run_guarded(
        &dir,
        "pipelines/ultrasound.yaml",
        &vol,
        &["threshold.lower=50"],
    );
}

/// A speckled thin wire (about one slice thick), every speckle island kept.
#[test]
fn thin_speckled_wire_keeps_its_volume() {
    let dir = Dir::new("fold-wire");
    let vol = phantom(
        &dir,
        "w.nii.gz",
        &[
            "--shape",
            "wire",
            "--dims",
            "96,96,24",
            "--spacing",
            "0.5,0.5,2",
            "--speckle",
            "0.3",
            "--seed",
            "3",
        ],
    );
    let r = run_guarded(
        &dir,
        "pipelines/ultrasound.yaml",
        &vol,
        &["threshold.lower=50", "threshold.largest_component=false"],
    );
    // Speckle islands (closed blobs of a voxel or two) are smoothed at their volume, not
    // flattened by patches wider than they are nor rounded off by the volume correction: their
    // dihedral angles stay at those of the marching-cubes blobs or below, and the whole surface
    // ends up smoother than marching cubes.
    for s in r["stages"].as_array().unwrap() {
        if s["kind"] == "denoise" {
            assert!(
                s["denoise"]["small_components"].as_u64().unwrap() > 10,
                "{s}"
            );
        }
    }
    let mc = dir.join("mc.ply");
    assert_exit(
        &medsurf([
            "extract",
            vol.to_str().unwrap(),
            "-o",
            mc.to_str().unwrap(),
            "--lower",
            "50",
            "--fill-holes",
            "--surface",
            "scalar",
        ]),
        0,
    );
    let (mc_all, mc_islands) = mean_dihedral_degrees(&mc);
    let (out_all, out_islands) = mean_dihedral_degrees(&dir.join("out.ply"));
    assert!(
        out_all < 0.9 * mc_all,
        "mean dihedral {out_all} vs MC {mc_all}"
    );
    assert!(
        out_islands < mc_islands + 1.0,
        "islands: mean dihedral {out_islands} vs MC {mc_islands}"
    );
}

/// Mean angle (degrees) between the normals of edge-adjacent faces: over the whole mesh, and over
/// its components of at most 8 faces (one-voxel islands).
fn mean_dihedral_degrees(path: &std::path::Path) -> (f64, f64) {
    use medsurf::mesh::{Topology, face_normals, topology::NONE};
    let m = medsurf::mesh::io::read_mesh(path).unwrap();
    let topo = Topology::build(&m);
    let n = face_normals(&m);
    // Face components by union-find over edge neighbours.
    let mut parent: Vec<usize> = (0..m.n_faces()).collect();
    fn root(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for (f, nb) in topo.face_neighbors.iter().enumerate() {
        for &g in nb {
            if g != NONE {
                let (a, b) = (root(&mut parent, f), root(&mut parent, g as usize));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut size = vec![0usize; m.n_faces()];
    for f in 0..m.n_faces() {
        size[root(&mut parent, f)] += 1;
    }
    let (mut all, mut n_all, mut isl, mut n_isl) = (0.0, 0usize, 0.0, 0usize);
    for (f, nb) in topo.face_neighbors.iter().enumerate() {
        for &g in nb.iter().filter(|&&g| g != NONE && (g as usize) > f) {
            let a = n[f]
                .dot(&n[g as usize])
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            all += a;
            n_all += 1;
            if size[root(&mut parent, f)] <= 8 {
                isl += a;
                n_isl += 1;
            }
        }
    }
    assert!(n_isl > 0, "no one-voxel islands in {}", path.display());
    (all / n_all as f64, isl / n_isl as f64)
}

/// CT-like thin structure at 3 mm slices through the MRI recipe, and the real 4 x 4 x 5 mm head
/// MRI (thin structures one or two voxels thick) through the ultrasound recipe.
#[test]
fn thick_slice_thin_structures_do_not_fold() {
    let dir = Dir::new("fold-ct");
    let vol = phantom(
        &dir,
        "ct.nii.gz",
        &[
            "--shape",
            "wire",
            "--dims",
            "64,64,24",
            "--spacing",
            "1,1,3",
            "--blur",
            "0.7",
        ],
    );
    // On the file's grid (both passes) and upsampled (`auto`: the wire phantom is clean, so the
    // staircase pass is skipped and the noise pass smooths the finer surface).
    run_guarded(
        &dir,
        "pipelines/mri_brain.yaml",
        &vol,
        &["threshold.lower=50", "marching_cubes.upsample=none"],
    );
    let r = run_guarded(
        &dir,
        "pipelines/mri_brain.yaml",
        &vol,
        &["threshold.lower=50"],
    );
    assert!(r["stages"][3]["skipped"].is_string(), "{}", r["stages"][3]);
    let head = repo_path("tests/data/volumes/aniso_vox.nii.gz");
    let r = run_guarded(
        &dir,
        "pipelines/ultrasound.yaml",
        &head,
        &["threshold.lower=300"],
    );
    // The guard worked here (the unguarded recipe folds this head), and said so.
    let warned = r["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap_or("").contains("fold guard held back"));
    assert!(warned, "{:?}", r["warnings"]);
}
