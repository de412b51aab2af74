//! `medsurf phantom --from-mesh`: the acquisition simulator (partial-volume sampling of a closed
//! mesh, blur, speckle). Exactness of the inside fraction against independent counts, the
//! iso-50 surface against the mesh, refusals, determinism.

use crate::util::{Dir, assert_exit, medsurf, stderr, stdout};
use medsurf::mesh::io::{WriteOptions, read_mesh, write_mesh};
use medsurf::mesh::shapes::{cube, cube_grid, icosphere};
use medsurf::mesh::{TriMesh, face_normal, signed_volume};
use medsurf::metrics::nearest_distances;
use medsurf::volume::mesh_phantom::{
    MeshGrid, MeshPhantomError, MeshPhantomParams, partial_volume, phantom_from_mesh,
};
use medsurf::volume::nifti::{LoadParams, load_nifti};
use nalgebra::{Point3, Rotation3, Vector3};
use std::path::Path;
use std::process::Command;

/// `m` with every vertex mapped by `f`.
fn mapped(m: &TriMesh, f: impl Fn(&Point3<f64>) -> Point3<f64>) -> TriMesh {
    TriMesh::new(m.positions().iter().map(f).collect(), m.faces().to_vec()).unwrap()
}

/// The axis-aligned box `[lo, hi]` as a mesh (`cube_grid(n)` stretched).
fn aligned_box(n: usize, lo: [f64; 3], hi: [f64; 3]) -> TriMesh {
    mapped(&cube_grid(n, 1.0), |p| {
        Point3::new(
            lo[0] + p.x * (hi[0] - lo[0]),
            lo[1] + p.y * (hi[1] - lo[1]),
            lo[2] + p.z * (hi[2] - lo[2]),
        )
    })
}

/// Centre of fine sample `s` of voxel `i` along an axis (as the simulator defines them).
fn sample(grid: &MeshGrid, axis: usize, i: usize, s: usize, k: usize) -> f64 {
    let h = grid.spacing[axis] / k as f64;
    grid.origin[axis] - 0.5 * grid.spacing[axis] + ((i * k + s) as f64 + 0.5) * h
}

/// The simulator's value for `count` inside sub-samples of `k^3`.
fn value(count: usize, k: usize) -> f32 {
    (100.0 * count as f64 / (k * k * k) as f64) as f32
}

/// Expected values of an axis-aligned box, one axis at a time: `inside(axis, coordinate)`.
fn expected_box(grid: &MeshGrid, k: usize, inside: impl Fn(usize, f64) -> bool) -> Vec<f32> {
    let counts: Vec<Vec<usize>> = (0..3)
        .map(|a| {
            (0..grid.dims[a])
                .map(|i| {
                    (0..k)
                        .filter(|&s| inside(a, sample(grid, a, i, s, k)))
                        .count()
                })
                .collect()
        })
        .collect();
    let [nx, ny, nz] = grid.dims;
    let mut out = Vec::with_capacity(nx * ny * nz);
    for kz in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                out.push(value(counts[0][i] * counts[1][j] * counts[2][kz], k));
            }
        }
    }
    out
}

fn assert_same(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len());
    let bad = got.iter().zip(want).filter(|(g, w)| g != w).count();
    assert_eq!(bad, 0, "{what}: {bad} voxels differ");
    assert!(
        want.iter().any(|&w| w > 0.0 && w < 100.0),
        "{what}: no partial voxel"
    );
    assert!(
        want.iter().any(|&w| w > 50.0 && w < 100.0),
        "{what}: no mostly-full voxel"
    );
    assert!(want.contains(&100.0), "{what}: no full voxel");
}

#[test]
fn aligned_box_is_exact() {
    // Anisotropic voxels, faces at generic positions (no sample on a face).
    let grid = MeshGrid {
        dims: [12, 14, 6],
        origin: [0.0; 3],
        spacing: [1.0, 0.5, 2.0],
    };
    let (lo, hi) = ([1.3, 0.77, 1.9], [8.45, 5.1, 7.3]);
    for (n, k) in [(1, 4), (3, 4), (2, 3), (1, 5)] {
        let m = aligned_box(n, lo, hi);
        let v = partial_volume(&m, &grid, k);
        let want = expected_box(&grid, k, |a, c| c >= lo[a] && c <= hi[a]);
        assert_same(v.data(), &want, &format!("generic box n {n} k {k}"));
        assert_eq!(v.voxel_to_world()[(1, 1)], 0.5);
    }
}

#[test]
fn box_through_sample_centres_is_exact() {
    // Every face through a plane of sample centres and every edge along a sample ray: the
    // rays through edges and vertices are decided by the symbolic perturbation (y + e, z + e^2),
    // so the box counts as (x0, x1] x [y0, y1) x [z0, z1) (the crossing strictly before a sample
    // counts). All coordinates are dyadic, so the test's sample centres are the simulator's.
    let grid = MeshGrid {
        dims: [8, 6, 8],
        origin: [0.0; 3],
        spacing: [1.0, 0.5, 2.0],
    };
    let k = 4;
    let s = |a: usize, i: usize| sample(&grid, a, i / k, i % k, k);
    // y and z spans of 18 samples each: the faces' diagonals pass through sample centres too
    let (lo, hi) = ([s(0, 5), s(1, 4), s(2, 4)], [s(0, 18), s(1, 22), s(2, 22)]);
    for n in [1, 2] {
        let m = aligned_box(n, lo, hi);
        let v = partial_volume(&m, &grid, k);
        let want = expected_box(&grid, k, |a, c| {
            if a == 0 {
                c > lo[a] && c <= hi[a]
            } else {
                c >= lo[a] && c < hi[a]
            }
        });
        assert_same(v.data(), &want, &format!("box on samples n {n}"));
        // and the total is the box volume, exactly
        let total: f64 = v.data().iter().map(|&x| x as f64 / 100.0).sum();
        let box_vol = (0..3).map(|a| hi[a] - lo[a]).product::<f64>(); // voxel volume 1
        assert!(
            (total - box_vol).abs() < 1e-5 * box_vol,
            "{total} vs {box_vol}"
        );
    }
}

#[test]
fn rotated_cube_matches_brute_force() {
    let rot = Rotation3::from_euler_angles(0.3, -0.7, 1.1);
    let c = Vector3::new(3.2, -1.7, 10.4);
    let m = mapped(&cube_grid(2, 8.0), |p| {
        Point3::from(rot * (p.coords - Vector3::repeat(4.0)) + c)
    });
    let spacing = [0.7, 0.9, 1.3];
    let grid = MeshGrid::for_mesh(&m, spacing, 1.0).unwrap();
    let k = 4;
    let v = partial_volume(&m, &grid, k);
    // Brute force: a sample is inside the convex cube when it is behind all six face planes.
    let planes: Vec<(Vector3<f64>, f64)> = (0..m.n_faces())
        .step_by(8) // cube_grid(2): 8 triangles per face
        .map(|f| {
            let n = face_normal(&m, f);
            (n, n.dot(&m.triangle(f)[0].coords))
        })
        .collect();
    assert_eq!(planes.len(), 6);
    let [nx, ny, nz] = grid.dims;
    let mut want = Vec::with_capacity(nx * ny * nz);
    for kz in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let mut count = 0;
                for sz in 0..k {
                    for sy in 0..k {
                        for sx in 0..k {
                            let p = Vector3::new(
                                sample(&grid, 0, i, sx, k),
                                sample(&grid, 1, j, sy, k),
                                sample(&grid, 2, kz, sz, k),
                            );
                            if planes.iter().all(|(n, d)| n.dot(&p) < *d) {
                                count += 1;
                            }
                        }
                    }
                }
                want.push(value(count, k));
            }
        }
    }
    assert_same(v.data(), &want, "rotated cube");
    let vox: f64 = spacing.iter().product();
    let total = v.data().iter().map(|&x| x as f64 / 100.0).sum::<f64>() * vox;
    assert!(
        (total - 512.0).abs() / 512.0 < 0.01,
        "sampled {total} of 512"
    );
    // the grid covers the box plus the margin, centred on it
    let hi: Vec<f64> = (0..3)
        .map(|a| grid.origin[a] + (grid.dims[a] - 1) as f64 * spacing[a])
        .collect();
    for a in 0..3 {
        let (mn, mx) = m
            .positions()
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p[a]), h.max(p[a])));
        assert!(grid.origin[a] <= mn - 1.0 && hi[a] >= mx + 1.0);
        assert!(((grid.origin[a] + hi[a]) / 2.0 - (mn + mx) / 2.0).abs() < 1e-9);
        assert!(hi[a] - grid.origin[a] < mx - mn + 2.0 + spacing[a] + 1e-9);
    }
}

/// Writes `mesh` as binary PLY at `path`.
fn write(path: &Path, mesh: &TriMesh) {
    write_mesh(path, mesh, &WriteOptions::default()).unwrap();
}

/// `medsurf phantom --from-mesh IN --spacing S -o VOL --truth T`, then `medsurf extract VOL
/// --lower 50 --surface scalar`; returns (extracted mesh, truth file's mesh, stdout).
fn phantom_and_extract(dir: &Dir, input: &Path, spacing: &str) -> (TriMesh, TriMesh, String) {
    let vol = dir.join("vol.nii.gz");
    let truth = dir.join("truth.ply");
    let out = medsurf([
        "phantom",
        "--from-mesh",
        input.to_str().unwrap(),
        "--spacing",
        spacing,
        "-o",
        vol.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
    ]);
    assert_exit(&out, 0);
    let text = stdout(&out);
    let surf = dir.join("surf.ply");
    let ex = medsurf([
        "extract",
        vol.to_str().unwrap(),
        "--lower",
        "50",
        "--surface",
        "scalar",
        "-o",
        surf.to_str().unwrap(),
    ]);
    assert_exit(&ex, 0);
    (read_mesh(&surf).unwrap(), read_mesh(&truth).unwrap(), text)
}

#[test]
fn sphere_phantom_extracts_onto_the_mesh() {
    let dir = Dir::new("mesh-phantom-sphere");
    let r = 9.0;
    let c = Vector3::new(12.3, -4.1, 30.7);
    let sphere = mapped(&icosphere(4, r), |p| p + c);
    let input = dir.join("sphere.ply");
    write(&input, &sphere);
    let v_mesh = signed_volume(&sphere);
    // Measured (r = 9 mm): 1 mm voxels -1.10 % volume, mean 0.036 mm, max 0.113 mm;
    // 0.6 x 0.8 x 2 mm voxels -0.89 %, 0.053 mm, 0.253 mm. Marching cubes of a box-sampled
    // convex surface sits slightly inside it (chords, and the box average of a curved
    // boundary), so the volume error is a loss.
    for (spacing, vol_tol, mean_tol, max_tol) in [
        ("1,1,1", 0.013, 0.045, 0.15),
        ("0.6,0.8,2", 0.011, 0.065, 0.32),
    ] {
        let (surf, truth, text) = phantom_and_extract(&dir, &input, spacing);
        assert!(text.contains("partial-volume sum"), "{text}");
        // the truth file is the input mesh
        assert_eq!(truth.faces(), sphere.faces());
        assert_eq!(truth.positions(), sphere.positions());
        let v = signed_volume(&surf);
        let rel = (v - v_mesh) / v_mesh;
        assert!(
            rel < 0.0 && rel > -vol_tol,
            "{spacing}: volume {v} vs mesh {v_mesh} ({rel})"
        );
        // every extracted vertex lies within a fraction of a voxel of the mesh
        let d = nearest_distances(surf.positions(), &sphere).unwrap();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let max = d.iter().cloned().fold(0.0, f64::max);
        assert!(mean < mean_tol, "{spacing}: mean distance {mean} mm");
        assert!(max < max_tol, "{spacing}: max distance {max} mm");
    }
}

#[test]
fn volume_header_places_the_grid() {
    let dir = Dir::new("mesh-phantom-header");
    let m = aligned_box(1, [-3.0, 2.0, 5.0], [4.0, 6.5, 9.0]);
    let input = dir.join("box.obj");
    write(&input, &m);
    let vol = dir.join("box.nii");
    let out = medsurf([
        "phantom",
        "--from-mesh",
        input.to_str().unwrap(),
        "--spacing",
        "0.5,1,2",
        "--margin",
        "3",
        "--subsamples",
        "2",
        "-o",
        vol.to_str().unwrap(),
    ]);
    assert_exit(&out, 0);
    let l = load_nifti(&vol, &LoadParams::default()).unwrap();
    let g = MeshGrid::for_mesh(&m, [0.5, 1.0, 2.0], 3.0).unwrap();
    assert_eq!(l.volume.dims(), g.dims);
    // extent + 2 margins over the spacing, rounded up, + 1: 13 / 0.5, 10.5 / 1, 10 / 2
    assert_eq!(g.dims, [27, 12, 6]);
    let a = l.volume.voxel_to_world();
    for i in 0..3 {
        assert!((a[(i, i)] - g.spacing[i]).abs() < 1e-6);
        assert!((a[(i, 3)] - g.origin[i]).abs() < 1e-5, "{a}");
    }
    // the same values as the library's
    let want = partial_volume(&m, &g, 2);
    assert_eq!(l.volume.data(), want.data());
}

#[test]
fn open_and_non_manifold_meshes_are_refused() {
    let dir = Dir::new("mesh-phantom-open");
    let s = icosphere(2, 5.0);
    let mut faces = s.faces().to_vec();
    faces.pop();
    let open = TriMesh::new(s.positions().to_vec(), faces).unwrap();
    let input = dir.join("holey_sphere.ply");
    write(&input, &open);
    let vol = dir.join("v.nii.gz");
    let out = medsurf([
        "phantom",
        "--from-mesh",
        input.to_str().unwrap(),
        "-o",
        vol.to_str().unwrap(),
    ]);
    assert_exit(&out, 1);
    let e = stderr(&out);
    assert!(e.contains("holey_sphere.ply"), "{e}");
    assert!(e.contains("3 boundary edges"), "{e}");
    assert!(e.contains("Close Holes"), "{e}");
    assert!(!vol.exists());
    // three cubes' faces on one edge: two cubes sharing an edge, plus a third face there
    let a = cube(1.0);
    let b = mapped(&a, |p| p + Vector3::new(1.0, 1.0, 0.0));
    let (mut pos, mut fs) = (a.positions().to_vec(), a.faces().to_vec());
    let off = pos.len() as u32;
    pos.extend_from_slice(b.positions());
    fs.extend(b.faces().iter().map(|f| f.map(|i| i + off)));
    let two = TriMesh::new(pos, fs).unwrap();
    // not welded: closed and manifold, accepted (parity is per component)
    assert!(phantom_from_mesh(&two, &MeshPhantomParams::default()).is_ok());
    let welded = {
        let (mut pos, mut fs) = two.into_parts();
        // weld b's corners that coincide with a's
        let n = pos.len();
        let mut map: Vec<u32> = (0..n as u32).collect();
        for i in 8..n {
            if let Some(j) = (0..8).find(|&j| pos[j] == pos[i]) {
                map[i] = j as u32;
            }
        }
        for f in &mut fs {
            *f = f.map(|i| map[i as usize]);
        }
        pos.truncate(n);
        TriMesh::new(pos, fs).unwrap()
    };
    match phantom_from_mesh(&welded, &MeshPhantomParams::default()) {
        Err(MeshPhantomError::NotClosed {
            boundary_edges: 0,
            non_manifold_edges,
            ..
        }) => assert!(non_manifold_edges > 0),
        other => panic!("{other:?}"),
    }
}

#[test]
fn limits_and_argument_errors() {
    let dir = Dir::new("mesh-phantom-args");
    let input = dir.join("s.ply");
    write(&input, &icosphere(1, 10.0));
    let vol = dir.join("v.nii.gz");
    let run = |extra: &[&str]| {
        let mut args = vec!["phantom", "-o", vol.to_str().unwrap()];
        args.extend_from_slice(extra);
        medsurf(args)
    };
    let inp = input.to_str().unwrap();
    // a grid above the limit names a spacing that fits
    let out = run(&["--from-mesh", inp, "--spacing", "0.01,0.01,0.01"]);
    assert_exit(&out, 1);
    let e = stderr(&out);
    assert!(
        e.contains("voxels, more than the limit") && e.contains("mm fits"),
        "{e}"
    );
    assert!(e.contains("s.ply"), "{e}");
    // the suggested spacing works (parsed back from the message)
    let sugg = e
        .split("about ")
        .nth(1)
        .unwrap()
        .split(" mm")
        .next()
        .unwrap();
    let g = MeshGrid::for_mesh(
        &icosphere(1, 10.0),
        {
            let v: Vec<f64> = sugg.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        },
        4.0,
    );
    assert!(g.is_ok(), "{sugg}: {g:?}");
    // NIfTI-1's 32767 voxels per axis, refused before the work
    let long = dir.join("long.ply");
    write(&long, &aligned_box(1, [0.0, 0.0, 0.0], [4000.0, 1.0, 1.0]));
    let out = run(&[
        "--from-mesh",
        long.to_str().unwrap(),
        "--spacing",
        "0.1,1,1",
    ]);
    assert_exit(&out, 1);
    assert!(
        stderr(&out).contains("along x, more than NIfTI-1's 32767"),
        "{}",
        stderr(&out)
    );
    for (extra, code, needle) in [
        (&["--from-mesh", inp, "--subsamples", "0"][..], 1, "1..=16"),
        (&["--from-mesh", inp, "--margin", "-1"][..], 1, "margin"),
        (&["--from-mesh", inp, "--blur", "17"][..], 1, "blur"),
        (&["--from-mesh", inp, "--dims", "20,20,20"][..], 2, "--dims"),
        (&["--shape", "sphere", "--margin", "2"][..], 2, "--margin"),
        (
            &["--shape", "sphere", "--subsamples", "2"][..],
            2,
            "--subsamples",
        ),
        (&["--shape", "sphere", "--from-mesh", inp][..], 2, "--shape"),
        (&[][..], 2, "--shape"),
        (&["--from-mesh", "missing.stl"][..], 1, "missing.stl"),
    ] {
        let out = run(extra);
        assert_exit(&out, code);
        assert!(stderr(&out).contains(needle), "{extra:?}: {}", stderr(&out));
    }
    assert!(!vol.exists());
}

/// `medsurf phantom --from-mesh` with `RAYON_NUM_THREADS=threads`; the output's bytes.
fn noisy_bytes(dir: &Dir, input: &Path, seed: &str, threads: &str) -> Vec<u8> {
    let vol = dir.join(&format!("v-{seed}-{threads}.nii.gz"));
    let out = Command::new(env!("CARGO_BIN_EXE_medsurf"))
        .args(["phantom", "--from-mesh", input.to_str().unwrap()])
        .args([
            "--spacing",
            "0.5,0.5,2",
            "--blur",
            "0.75",
            "--speckle",
            "0.3",
        ])
        .args(["--seed", seed, "-o", vol.to_str().unwrap()])
        .env("RAYON_NUM_THREADS", threads)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert_exit(&out, 0);
    std::fs::read(vol).unwrap()
}

#[test]
fn deterministic_for_any_thread_count_and_seeded() {
    let dir = Dir::new("mesh-phantom-determinism");
    let input = dir.join("s.stl");
    write(
        &input,
        &mapped(&icosphere(3, 6.0), |p| p + Vector3::new(0.3, 0.1, -2.0)),
    );
    let one = noisy_bytes(&dir, &input, "5", "1");
    let two = noisy_bytes(&dir, &input, "5", "2");
    assert_eq!(one, two, "1 vs 2 threads");
    let other = noisy_bytes(&dir, &input, "6", "2");
    assert_ne!(one, other, "another seed");
    // the speckle is multiplicative with mean 1: deep inside the mean stays near 100
    let p = MeshPhantomParams {
        spacing: [0.5, 0.5, 2.0],
        blur: 0.75,
        speckle: 0.3,
        seed: 5,
        ..Default::default()
    };
    let s = mapped(&icosphere(3, 6.0), |p| p + Vector3::new(0.3, 0.1, -2.0));
    let noisy = phantom_from_mesh(&s, &p).unwrap();
    let clean = phantom_from_mesh(&s, &MeshPhantomParams { speckle: 0.0, ..p }).unwrap();
    let ratios: Vec<f64> = noisy
        .volume
        .data()
        .iter()
        .zip(clean.volume.data())
        .filter(|&(_, &c)| c > 50.0)
        .map(|(&n, &c)| n as f64 / c as f64)
        .collect();
    let n = ratios.len() as f64;
    let mean = ratios.iter().sum::<f64>() / n;
    let sd = (ratios.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(n > 1000.0, "{n}");
    assert!((mean - 1.0).abs() < 0.03, "mean {mean}");
    assert!((sd - 0.3).abs() < 0.03, "sd {sd}");
    // the blur-free, noise-free sum is the sampled volume of the sphere
    let sharp = phantom_from_mesh(
        &s,
        &MeshPhantomParams {
            spacing: [0.5, 0.5, 2.0],
            ..Default::default()
        },
    )
    .unwrap();
    assert!((sharp.sampled_volume - sharp.mesh_volume).abs() / sharp.mesh_volume < 0.01);
    // the bytes on disk are the library's
    let vol = dir.join("lib.nii.gz");
    medsurf::volume::write_nifti(&vol, &noisy.volume, &Default::default()).unwrap();
    assert_eq!(std::fs::read(vol).unwrap(), one);
}
