//! Label maps (issue 15): one closed surface per label, shared interfaces.

use medsurf::mesh::intersect::intersecting_pairs;
use medsurf::mesh::{Topology, TriMesh, signed_volume_of};
use medsurf::surface::labels::{
    LabelError, LabelSurfaces, LabelVolume, label_counts, label_surfaces, label_volume,
};
use medsurf::surface::{McParams, Space, marching_cubes_mask};
use medsurf::volume::Volume;
use nalgebra::Matrix4;

/// A label volume from `f(i, j, k)` with the given affine.
pub fn labels(
    dims: [usize; 3],
    m: Matrix4<f64>,
    mut f: impl FnMut(usize, usize, usize) -> u32,
) -> LabelVolume {
    let mut d = Vec::with_capacity(dims.iter().product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                d.push(f(i, j, k));
            }
        }
    }
    Volume::new(dims, d, m).unwrap()
}

fn sq(x: f64) -> f64 {
    x * x
}

/// A ball of radius `r` voxels around the grid centre, cut by the planes x = c and y = c into
/// label 1 (x < c), 2 (x >= c, y < c) and 3 (x >= c, y >= c): three labels and the background
/// meeting along lines and at points.
pub fn three_sectors(n: usize, r: f64, m: Matrix4<f64>) -> LabelVolume {
    let c = (n as f64 - 1.0) / 2.0;
    labels([n, n, n], m, |i, j, k| {
        let (x, y, z) = (i as f64, j as f64, k as f64);
        if sq(x - c) + sq(y - c) + sq(z - c) > r * r {
            0
        } else if x < c {
            1
        } else if y < c {
            2
        } else {
            3
        }
    })
}

/// Voronoi cells of `seeds` pseudo-random points inside a ball of radius `r`: dozens of small
/// labels with many triple lines and quadruple points.
pub fn voronoi_ball(n: usize, r: f64, seeds: usize) -> LabelVolume {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let c = (n as f64 - 1.0) / 2.0;
    let pts: Vec<[f64; 3]> = (0..seeds)
        .map(|_| {
            [
                c + r * (2.0 * next() - 1.0),
                c + r * (2.0 * next() - 1.0),
                c + r * (2.0 * next() - 1.0),
            ]
        })
        .collect();
    labels([n, n, n], Matrix4::identity(), |i, j, k| {
        let p = [i as f64, j as f64, k as f64];
        if sq(p[0] - c) + sq(p[1] - c) + sq(p[2] - c) > r * r {
            return 0;
        }
        let mut best = (f64::INFINITY, 0);
        for (s, q) in pts.iter().enumerate() {
            let d = sq(p[0] - q[0]) + sq(p[1] - q[1]) + sq(p[2] - q[2]);
            if d < best.0 {
                best = (d, s as u32 + 1);
            }
        }
        best.1
    })
}

/// Per-label checks: closed, manifold, oriented, no zero-area face, no self-intersection.
/// Returns each label's enclosed volume.
pub fn check_labels(s: &LabelSurfaces) -> Vec<(u32, f64)> {
    let mut out = Vec::new();
    for l in s.labels() {
        let faces = s.label_faces(l);
        let mesh = s.label_mesh(l);
        let r = Topology::build(&mesh).validate(&mesh);
        assert!(r.is_watertight(), "label {l}: {r:?}");
        assert_eq!(r.zero_area_faces, 0, "label {l}");
        let hits = intersecting_pairs(&s.positions, &faces);
        assert!(
            hits.is_empty(),
            "label {l}: {} intersecting pairs",
            hits.len()
        );
        out.push((l, signed_volume_of(&s.positions, &faces)));
    }
    out
}

/// Every face of the complex belongs to exactly two labels (counting the background), and the
/// faces two labels have in common (as vertex triples) are exactly their interface, reversed on
/// one side: no patch is triangulated twice or differently.
pub fn check_shared(s: &LabelSurfaces) {
    use std::collections::{BTreeMap, BTreeSet};
    let key = |t: &[u32; 3]| {
        let mut k = *t;
        k.sort_unstable();
        k
    };
    let mut owners: BTreeMap<[u32; 3], Vec<u32>> = BTreeMap::new();
    for l in s.labels() {
        let faces = s.label_faces(l);
        let set: BTreeSet<[u32; 3]> = faces.iter().map(key).collect();
        assert_eq!(set.len(), faces.len(), "label {l} uses a triangle twice");
        for k in set {
            owners.entry(k).or_default().push(l);
        }
    }
    for i in &s.interfaces {
        assert!(i.a < i.b && !i.faces.is_empty());
        for t in &i.faces {
            let mut expect = vec![i.a, i.b];
            expect.retain(|&l| l != 0);
            assert_eq!(
                owners[&key(t)],
                expect,
                "face {t:?} of interface {}|{}",
                i.a,
                i.b
            );
        }
    }
    let total: usize = s.interfaces.iter().map(|i| i.faces.len()).sum();
    assert_eq!(owners.len(), total);
}

fn voxel_volume(v: &LabelVolume) -> f64 {
    v.voxel_volume()
}

#[test]
fn three_labels_meeting_along_lines_are_closed_manifold_and_keep_volume() {
    let v = three_sectors(24, 9.5, Matrix4::identity());
    let s = label_surfaces(&v, Space::Ras).unwrap();
    assert_eq!(s.labels(), vec![1, 2, 3]);
    let pairs: Vec<(u32, u32)> = s.interfaces.iter().map(|i| (i.a, i.b)).collect();
    assert_eq!(pairs, vec![(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]);
    let counts = label_counts(&v);
    check_shared(&s);
    for (l, vol) in check_labels(&s) {
        let vox = counts[&l] as f64 * voxel_volume(&v);
        let rel = (vol - vox) / vox;
        assert!(
            rel.abs() < 0.02,
            "label {l}: mesh {vol}, voxels {vox}, {rel:+.4}"
        );
    }
}

#[test]
fn dozens_of_voronoi_labels() {
    let v = voronoi_ball(26, 11.5, 36);
    let s = label_surfaces(&v, Space::Ras).unwrap();
    let counts = label_counts(&v);
    assert!(counts.len() >= 30, "{} labels", counts.len());
    assert_eq!(s.labels(), counts.keys().copied().collect::<Vec<_>>());
    check_shared(&s);
    for (l, vol) in check_labels(&s) {
        let vox = counts[&l] as f64;
        let rel = (vol - vox) / vox;
        let mc = (mc_volume(&v, l) - vox) / vox;
        // No further from the voxel volume than the single-label marching cubes of the label.
        assert!(
            rel.abs() <= mc.abs(),
            "label {l} ({vox} voxels): {rel:+.4} vs mc {mc:+.4}"
        );
        if vox >= 100.0 {
            assert!(rel.abs() < 0.02, "label {l} ({vox} voxels): {rel:+.4}");
        }
    }
}

#[test]
fn thin_labels_are_no_worse_than_single_label_marching_cubes() {
    // Label 2: a plate 1 voxel thick between labels 1 and 3; label 4: a tilted slab about 1.7
    // voxels thick through a ball of label 5.
    let v = labels([20, 20, 30], Matrix4::identity(), |i, j, k| {
        let inside = (2..18).contains(&i) && (2..18).contains(&j);
        let (x, y, z) = (i as f64, j as f64, k as f64);
        if inside && (2..8).contains(&k) {
            1
        } else if inside && k == 8 {
            2
        } else if inside && (9..14).contains(&k) {
            3
        } else if sq(x - 9.5) + sq(y - 9.5) + sq(z - 21.0) <= 64.0 {
            if (x + y - 19.0).abs() < 1.2 { 4 } else { 5 }
        } else {
            0
        }
    });
    let s = label_surfaces(&v, Space::Ras).unwrap();
    let counts = label_counts(&v);
    check_shared(&s);
    for (l, vol) in check_labels(&s) {
        let vox = counts[&l] as f64;
        let rel = (vol - vox) / vox;
        let mc = (mc_volume(&v, l) - vox) / vox;
        assert!(
            rel.abs() <= mc.abs() + 1e-12,
            "label {l}: {rel:+.4} vs mc {mc:+.4}"
        );
    }
}

#[test]
fn anisotropic_and_mirrored_spacing() {
    // 1 x 1 x 1.5 mm, x mirrored (LAS storage) and shifted: volumes stay positive and within 2 %.
    let m = Matrix4::new(
        -1.0, 0.0, 0.0, 40.0, //
        0.0, 1.0, 0.0, -7.0, //
        0.0, 0.0, 1.5, 3.0, //
        0.0, 0.0, 0.0, 1.0,
    );
    let v = three_sectors(24, 9.5, m);
    let counts = label_counts(&v);
    for space in [Space::Ras, Space::Lps] {
        let s = label_surfaces(&v, space).unwrap();
        check_shared(&s);
        for (l, vol) in check_labels(&s) {
            let vox = counts[&l] as f64 * 1.5;
            assert!(
                ((vol - vox) / vox).abs() < 0.02,
                "label {l}: {vol} vs {vox}"
            );
        }
    }
    let s = label_surfaces(&v, Space::Ras).unwrap();
    let lo = s
        .positions
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    // Half a voxel outside the first voxel centre (z = 3 mm at k = 0, minus 0.75 mm) at most.
    assert!(lo >= 3.0 - 0.75 - 1e-9, "{lo}");
}

#[test]
fn empty_and_single_label_volumes() {
    let v = labels([4, 4, 4], Matrix4::identity(), |_, _, _| 0);
    let s = label_surfaces(&v, Space::Ras).unwrap();
    assert!(s.interfaces.is_empty() && s.positions.is_empty());
    // One voxel: an octahedron-like closed surface of the right orientation.
    let v = labels([3, 3, 3], Matrix4::identity(), |i, j, k| {
        (i == 1 && j == 1 && k == 1) as u32 * 9
    });
    let s = label_surfaces(&v, Space::Ras).unwrap();
    assert_eq!(s.labels(), vec![9]);
    let vols = check_labels(&s);
    assert!(vols[0].1 > 0.0 && vols[0].1 < 1.0, "{vols:?}");
}

#[test]
fn random_labels_per_voxel_are_still_closed_manifold() {
    let mut state = 12345u64;
    let v = labels([9, 8, 7], Matrix4::identity(), |_, _, _| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) % 5) as u32
    });
    let s = label_surfaces(&v, Space::Ras).unwrap();
    assert_eq!(s.labels(), vec![1, 2, 3, 4]);
    check_shared(&s);
    check_labels(&s);
}

#[test]
fn non_integer_and_negative_values_are_rejected() {
    let m = Matrix4::identity();
    let v = Volume::new([2, 2, 1], vec![0.0f32, 1.0, 2.5, 3.0], m).unwrap();
    let e = label_volume(&v).unwrap_err();
    assert_eq!(
        e,
        LabelError::NotALabel {
            voxel: [0, 1, 0],
            value: 2.5
        }
    );
    assert!(e.to_string().contains("(0, 1, 0)"), "{e}");
    let v = Volume::new([2, 1, 1], vec![0.0f32, -1.0], m).unwrap();
    assert!(matches!(
        label_volume(&v),
        Err(LabelError::NotALabel {
            voxel: [1, 0, 0],
            ..
        })
    ));
    let v = Volume::new([2, 1, 1], vec![f32::NAN, 1.0], m).unwrap();
    assert!(label_volume(&v).is_err());
    let v = Volume::new([2, 1, 1], vec![7.0f32, 1.0], m).unwrap();
    assert_eq!(label_volume(&v).unwrap().data(), &[7, 1]);
}

fn mc_volume(v: &LabelVolume, l: u32) -> f64 {
    let mask = v
        .with_data(v.data().iter().map(|&x| (x == l) as u8).collect())
        .unwrap();
    let m: TriMesh = marching_cubes_mask(&mask, &McParams::default()).unwrap();
    medsurf::mesh::signed_volume(&m)
}

mod cli {
    use super::three_sectors;
    use crate::util::{Dir, assert_exit, medsurf, stderr};
    use medsurf::volume::Volume;
    use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
    use nalgebra::Matrix4;

    fn write_sectors(dir: &Dir) -> std::path::PathBuf {
        let v = three_sectors(
            16,
            6.5,
            Matrix4::new_nonuniform_scaling(&[1.0, 1.0, 1.5].into()),
        );
        let f = v
            .with_data(v.data().iter().map(|&l| l as f32).collect())
            .unwrap();
        let p = dir.join("labels.nii.gz");
        write_nifti(&p, &f, &WriteOptions::default()).unwrap();
        p
    }

    /// `medsurf extract INPUT --labels LABELS -o OUT`, then `extra`.
    fn extract_labels(
        input: &std::path::Path,
        labels: &str,
        out: &std::path::Path,
        extra: &[&std::ffi::OsStr],
    ) -> std::process::Output {
        let mut a: Vec<&std::ffi::OsStr> = vec![
            "extract".as_ref(),
            input.as_os_str(),
            "--labels".as_ref(),
            labels.as_ref(),
            "-o".as_ref(),
            out.as_os_str(),
        ];
        a.extend_from_slice(extra);
        medsurf(a)
    }

    /// A scratch folder with the sector label map and an empty `out` folder in it.
    fn sectors_and_out_dir(name: &str) -> (Dir, std::path::PathBuf, std::path::PathBuf) {
        let dir = Dir::new(name);
        let input = write_sectors(&dir);
        let out = dir.join("out");
        std::fs::create_dir(&out).unwrap();
        (dir, input, out)
    }

    #[test]
    fn extract_labels_writes_one_closed_surface_per_label_and_a_report() {
        let (dir, input, out) = sectors_and_out_dir("labels-cli");
        let report = dir.join("r.json");
        let o = extract_labels(
            &input,
            "all",
            &out,
            &["--report".as_ref(), report.as_os_str()],
        );
        assert_exit(&o, 0);
        let mut files: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        files.sort();
        assert_eq!(files, ["label_1.ply", "label_2.ply", "label_3.ply"]);
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        let labels = r["labels"].as_array().unwrap();
        assert_eq!(labels.len(), 3);
        for l in labels {
            assert_eq!(l["closed"], true, "{l}");
            assert_eq!(l["manifold"], true, "{l}");
            assert_eq!(l["self_intersections"], 0, "{l}");
            let (vox, mesh) = (
                l["voxel_volume_mm3"].as_f64().unwrap(),
                l["mesh_volume_mm3"].as_f64().unwrap(),
            );
            assert!(vox > 0.0 && ((mesh - vox) / vox).abs() < 0.05, "{l}");
        }
        // The written mesh is the reported one.
        let m = medsurf::mesh::io::read_mesh(out.join("label_2.ply")).unwrap();
        assert_eq!(m.n_faces() as u64, labels[1]["faces"].as_u64().unwrap());
        assert_eq!(r["voxel_volume_mm3"], 1.5);
    }

    #[test]
    fn extract_labels_smooth_reports_every_stage() {
        let dir = Dir::new("labels-cli-smooth");
        let input = write_sectors(&dir);
        let report = dir.join("r.json");
        let o = extract_labels(
            &input,
            "all",
            &dir.path,
            &["--smooth".as_ref(), "--report".as_ref(), report.as_os_str()],
        );
        assert_exit(&o, 0);
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        let stages = r["stages"].as_array().unwrap();
        let names: Vec<&str> = stages
            .iter()
            .map(|s| s["stage"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["marching", "staircase", "noise"]);
        assert!(stages[1]["seam_vertices"].as_u64().unwrap() > 0);
        for s in stages {
            for (l, l0) in s["labels"]
                .as_array()
                .unwrap()
                .iter()
                .zip(stages[0]["labels"].as_array().unwrap())
            {
                assert_eq!(l["closed"], true, "{l}");
                assert_eq!(l["manifold"], true, "{l}");
                assert_eq!(l["self_intersections"], 0, "{l}");
                let (v, v0) = (
                    l["mesh_volume_mm3"].as_f64().unwrap(),
                    l0["mesh_volume_mm3"].as_f64().unwrap(),
                );
                assert!(((v - v0) / v0).abs() < 0.03, "{l} vs {l0}");
            }
        }
        // The files hold the smoothed surfaces: the last stage's volumes.
        let m = medsurf::mesh::io::read_mesh(dir.join("label_1.ply")).unwrap();
        let v = medsurf::mesh::signed_volume(&m);
        let last = stages[2]["labels"][0]["mesh_volume_mm3"].as_f64().unwrap();
        assert!((v - last).abs() < 1e-3 * last, "{v} vs {last}");
        assert!((v - stages[0]["labels"][0]["mesh_volume_mm3"].as_f64().unwrap()).abs() > 0.0);
    }

    #[test]
    fn extract_labels_pattern_and_missing_label_warning() {
        let dir = Dir::new("labels-cli-pattern");
        let input = write_sectors(&dir);
        let pattern = dir.join("s_{label}.obj");
        let report = dir.join("r.json");
        let o = extract_labels(
            &input,
            "3,9",
            &pattern,
            &["--report".as_ref(), report.as_os_str()],
        );
        assert_exit(&o, 0);
        assert!(
            stderr(&o).contains("label 9 has no voxel"),
            "{}",
            stderr(&o)
        );
        assert!(dir.join("s_3.obj").is_file());
        assert!(!dir.join("s_9.obj").exists() && !dir.join("s_1.obj").exists());
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        assert_eq!(r["labels"].as_array().unwrap().len(), 1);
        assert!(
            r["warnings"][0].as_str().unwrap().contains("label 9"),
            "{r}"
        );
    }

    #[test]
    fn extract_labels_sheet_is_a_png_of_the_labels_and_a_bad_path_writes_nothing() {
        let (dir, input, out) = sectors_and_out_dir("labels-cli-sheet");
        let sheet = dir.join("sheet.png");
        let args = |sheet: &std::path::Path| {
            extract_labels(
                &input,
                "all",
                &out,
                &["--sheet".as_ref(), sheet.as_os_str()],
            )
        };
        // A sheet path in a missing folder: refused before any surface is made or written.
        let o = args(&dir.join("missing").join("sheet.png"));
        assert_exit(&o, 1);
        assert!(
            stderr(&o).contains("picture sheet") && stderr(&o).contains("does not exist"),
            "{}",
            stderr(&o)
        );
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
        let o = args(&sheet);
        assert_exit(&o, 0);
        let dec = png::Decoder::new(std::io::Cursor::new(std::fs::read(&sheet).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        assert!(info.width > info.height && info.height > 0, "{info:?}");
        // Every label's colour is on the sheet (the three sectors all reach the outside).
        assert_eq!(info.color_type, png::ColorType::Rgb);
        super::sheet::assert_label_colours_show(&buf, 3);
    }

    #[test]
    fn extract_labels_bad_input_gives_clear_errors() {
        let dir = Dir::new("labels-cli-bad");
        let input = write_sectors(&dir);
        let run = |args: &[&std::ffi::OsStr]| {
            let mut a: Vec<&std::ffi::OsStr> = vec!["extract".as_ref()];
            a.extend_from_slice(args);
            medsurf(a)
        };
        let d = dir.path.as_os_str();
        // Malformed list, background, conflicting threshold: usage errors before reading.
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "2,x".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("`x` is not a label"), "{}", stderr(&o));
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "0".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("background"), "{}", stderr(&o));
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "all".as_ref(),
            "--lower".as_ref(),
            "1".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("--lower"), "{}", stderr(&o));
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "all".as_ref(),
            "--upsample".as_ref(),
            "auto".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("not interpolated"), "{}", stderr(&o));
        // -o neither a folder nor a pattern.
        let missing = dir.join("nope");
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "all".as_ref(),
            "-o".as_ref(),
            missing.as_os_str(),
        ]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("{label}"), "{}", stderr(&o));
        // Only absent labels: an error naming the labels present.
        let o = run(&[
            input.as_os_str(),
            "--labels".as_ref(),
            "7".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 1);
        assert!(
            stderr(&o).contains("its labels are 1, 2, 3"),
            "{}",
            stderr(&o)
        );
        // An intensity image is not a label map: the file and the voxel are named.
        let v = Volume::new(
            [2, 2, 2],
            vec![0.0f32, 1.0, 2.0, 0.5, 0.0, 0.0, 0.0, 0.0],
            Matrix4::identity(),
        )
        .unwrap();
        let bad = dir.join("t1.nii");
        write_nifti(&bad, &v, &WriteOptions::default()).unwrap();
        let o = run(&[
            bad.as_os_str(),
            "--labels".as_ref(),
            "all".as_ref(),
            "-o".as_ref(),
            d,
        ]);
        assert_exit(&o, 1);
        let e = stderr(&o);
        assert!(
            e.contains("t1.nii is not a label map") && e.contains("(1, 1, 0)"),
            "{e}"
        );
        assert!(
            dir.listing().iter().all(|f| !f.ends_with(".ply")),
            "{:?}",
            dir.listing()
        );
    }
}

mod joint {
    use super::{check_labels, check_shared, three_sectors, voronoi_ball};
    use medsurf::denoise::joint::{denoise_labels, seam_graph, seam_vertices, smooth_seams};
    use medsurf::denoise::{DenoiseParams, Preset};
    use medsurf::surface::Space;
    use medsurf::surface::labels::{LabelSurfaces, label_surfaces};
    use nalgebra::Matrix4;

    fn params(preset: Preset) -> DenoiseParams {
        let mut p = DenoiseParams::from_preset(preset);
        p.neighborhood.max_vars = 20;
        p
    }

    /// Both passes; after each: every label closed, manifold, free of self-intersections,
    /// within 3 % of its marching volume; the faces unchanged, the seam junctions still.
    fn two_passes(mut s: LabelSurfaces) {
        let faces_before = s.interfaces.clone();
        let mc = check_labels(&s);
        let reference = s.positions.clone();
        let seam = seam_vertices(&s);
        assert!(seam.iter().any(|&x| x), "no seam vertex");
        let graph = seam_graph(s.complex().0.faces(), s.positions.len());
        // Every seam-graph vertex is a seam vertex.
        assert!(graph.iter().zip(&seam).all(|(n, &x)| n.is_empty() || x));
        for preset in [Preset::Staircase, Preset::Noise] {
            let before = s.positions.clone();
            let r = denoise_labels(&mut s, &params(preset), Some(&reference)).unwrap();
            assert_eq!(r.seam_vertices, seam.iter().filter(|&&x| x).count());
            // Connectivity (so every interface, by index) unchanged; seams did not move; the
            // rest did.
            assert_eq!(s.interfaces, faces_before);
            check_shared(&s);
            // Seam vertices on a seam curve move a little (the curve is smoothed along
            // itself), the junctions of curves not at all.
            let mut moved = 0;
            for (v, (p, q)) in before.iter().zip(&s.positions).enumerate() {
                if seam[v] && graph[v].len() == 2 {
                    assert!(
                        (p - q).norm() <= 0.5,
                        "seam vertex {v} moved {}",
                        (p - q).norm()
                    );
                } else if seam[v] {
                    assert_eq!(p, q, "seam junction {v} moved");
                } else if (p - q).norm() > 1e-3 {
                    moved += 1;
                }
            }
            assert!(
                r.seams.curve_vertices > 0 && r.seams.max_step > 0.0,
                "{:?}",
                r.seams
            );
            assert!(
                moved * 2 > seam.iter().filter(|&&x| !x).count(),
                "{preset:?}: only {moved} moved"
            );
            for ((l, v0), (l1, v)) in mc.iter().zip(check_labels(&s)) {
                assert_eq!(*l, l1);
                let rel = (v - v0) / v0;
                assert!(rel.abs() < 0.03, "{preset:?} label {l}: {rel:+.4}");
            }
            for c in &r.volumes {
                // The per-label correction restored each label's pass input volume.
                assert!(
                    ((c.after - c.before) / c.before).abs() < 1e-3,
                    "{preset:?} {c:?} held {}",
                    r.correction_vertices_held
                );
            }
        }
    }

    #[test]
    fn joint_passes_keep_three_sectors_shared_closed_and_volume() {
        two_passes(
            label_surfaces(&three_sectors(22, 8.5, Matrix4::identity()), Space::Ras).unwrap(),
        );
    }

    #[test]
    fn joint_passes_on_dozens_of_labels_anisotropic() {
        let mut v = voronoi_ball(20, 8.5, 24);
        v.set_voxel_to_world(Matrix4::new_nonuniform_scaling(&[1.0, 1.0, 1.5].into()))
            .unwrap();
        two_passes(label_surfaces(&v, Space::Ras).unwrap());
    }

    /// Mean turning angle (degrees) of the seam curves at their inner vertices.
    fn seam_turning(pos: &[nalgebra::Point3<f64>], graph: &[Vec<u32>]) -> f64 {
        let (mut sum, mut n) = (0.0, 0usize);
        for (v, nb) in graph.iter().enumerate() {
            if let [a, b] = nb[..] {
                let (d0, d1) = (pos[v] - pos[a as usize], pos[b as usize] - pos[v]);
                sum += d0.angle(&d1).to_degrees();
                n += 1;
            }
        }
        sum / n.max(1) as f64
    }

    #[test]
    fn seam_curves_are_smoothed_along_themselves_without_folds() {
        for s in [
            label_surfaces(&three_sectors(22, 8.5, Matrix4::identity()), Space::Ras).unwrap(),
            label_surfaces(&voronoi_ball(20, 8.5, 24), Space::Ras).unwrap(),
        ] {
            let (mut complex, _) = s.complex();
            let graph = seam_graph(complex.faces(), complex.n_vertices());
            let before = complex.positions().to_vec();
            let t0 = seam_turning(&before, &graph);
            let r = smooth_seams(&mut complex, Some(&before), &Default::default());
            let after = complex.positions();
            let t1 = seam_turning(after, &graph);
            // The staircase of the voxels (right-angle turns) becomes a smooth curve.
            assert!(r.curve_vertices > 100 && r.junctions > 0, "{r:?}");
            assert!(t1 < 0.5 * t0, "turning {t0:.1} -> {t1:.1} degrees");
            for (v, nb) in graph.iter().enumerate() {
                let d = (after[v] - before[v]).norm();
                if nb.len() == 2 {
                    assert!(d <= 0.5, "curve vertex {v} moved {d}");
                } else {
                    assert_eq!(d, 0.0, "vertex {v} (not on a curve) moved");
                }
            }
            assert!(intersecting_pairs_of(after, complex.faces()).is_empty());
        }
    }

    fn intersecting_pairs_of(p: &[nalgebra::Point3<f64>], f: &[[u32; 3]]) -> Vec<(u32, u32)> {
        medsurf::mesh::intersect::intersecting_pairs(p, f)
    }

    #[test]
    fn joint_passes_smooth_the_staircase_of_an_interface() {
        // A ball of label 2 inside a ball of label 1: the 1|2 interface is a staircase sphere
        // with no seam, which the two passes round (its normals come closer to radial).
        let c = 10.0;
        let v = super::labels([21, 21, 21], Matrix4::identity(), |i, j, k| {
            let r2 = super::sq(i as f64 - c) + super::sq(j as f64 - c) + super::sq(k as f64 - c);
            if r2 <= 5.5f64.powi(2) {
                2
            } else if r2 <= 8.5f64.powi(2) {
                1
            } else {
                0
            }
        });
        let mut s = label_surfaces(&v, Space::Ras).unwrap();
        assert!(!seam_vertices(&s).iter().any(|&x| x));
        let deviation = |s: &LabelSurfaces| {
            let i = s.interfaces.iter().find(|i| (i.a, i.b) == (1, 2)).unwrap();
            let mut sum = 0.0;
            for t in &i.faces {
                let [p, q, r] = t.map(|v| s.positions[v as usize]);
                // Normals point from label 1 into label 2: inward.
                let fnrm = (q - p).cross(&(r - p)).normalize();
                let radial = (nalgebra::Point3::new(c, c, c)
                    - (p.coords + q.coords + r.coords) / 3.0)
                    .coords
                    .normalize();
                sum += fnrm.dot(&radial).clamp(-1.0, 1.0).acos().to_degrees();
            }
            sum / i.faces.len() as f64
        };
        let d0 = deviation(&s);
        let reference = s.positions.clone();
        denoise_labels(&mut s, &params(Preset::Staircase), Some(&reference)).unwrap();
        let d1 = deviation(&s);
        denoise_labels(&mut s, &params(Preset::Noise), Some(&reference)).unwrap();
        let d2 = deviation(&s);
        // (The single-label marching cubes of label 2 goes from 17.6 to 3.5 degrees through
        // the same two passes; the tetrahedral surface starts at 34 and ends near 6.)
        assert!(
            d1 < 0.9 * d0 && d2 < 0.25 * d0,
            "mean normal deviation {d0:.2} -> {d1:.2} -> {d2:.2} degrees"
        );
        check_labels(&s);
    }
}

/// Label mode of the YAML pipelines: `threshold: { labels: ... }`.
mod pipeline {
    use super::three_sectors;
    use crate::util::{Dir, assert_exit, medsurf, stderr};
    use medsurf::mesh::TriMesh;
    use medsurf::surface::Space;
    use medsurf::surface::labels::label_surfaces;
    use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
    use nalgebra::Matrix4;
    use std::collections::BTreeSet;
    use std::path::{Path, PathBuf};

    const LABELS: &str = "\
name: labels_test
input: labels.nii.gz
output: out/label_{label}.ply
stages:
  - load: {}
  - threshold: { labels: all }
  - marching_cubes: {}
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: noise, max_vars: 20, external_iterations: 1 }
  - volume_check: { reference: marching_cubes, tolerance: 0.03 }
  - write_ply: {}
";

    /// Three sectors of a ball (touching along planes, meeting along a line) at 1 x 1 x 1.5 mm,
    /// as a float NIfTI; and the label volume.
    fn write_sectors(dir: &Dir) -> (PathBuf, medsurf::surface::labels::LabelVolume) {
        let v = three_sectors(
            14,
            5.5,
            Matrix4::new_nonuniform_scaling(&[1.0, 1.0, 1.5].into()),
        );
        let f = v
            .with_data(v.data().iter().map(|&l| l as f32).collect())
            .unwrap();
        let p = dir.join("labels.nii.gz");
        write_nifti(&p, &f, &WriteOptions::default()).unwrap();
        (p, v)
    }

    fn run(yaml: &Path, extra: &[&str]) -> std::process::Output {
        let mut a = vec!["run", yaml.to_str().unwrap()];
        a.extend_from_slice(extra);
        medsurf(a)
    }

    /// A triangle by its corner positions (bits), rotated to start at the smallest corner
    /// (orientation kept).
    fn key(m: &TriMesh, f: [u32; 3]) -> [[u64; 3]; 3] {
        let p = f.map(|v| {
            let q = m.positions()[v as usize];
            [q.x.to_bits(), q.y.to_bits(), q.z.to_bits()]
        });
        let i = (0..3).min_by_key(|&i| p[i]).unwrap();
        [p[i], p[(i + 1) % 3], p[(i + 2) % 3]]
    }

    fn triangles(m: &TriMesh, reversed: bool) -> BTreeSet<[[u64; 3]; 3]> {
        m.faces()
            .iter()
            .map(|&[a, b, c]| key(m, if reversed { [a, c, b] } else { [a, b, c] }))
            .collect()
    }

    #[test]
    fn label_pipeline_writes_one_closed_surface_per_label_with_shared_interfaces() {
        let dir = Dir::new("labels-pipeline");
        let (_, vol) = write_sectors(&dir);
        let yaml = dir.join("p.yaml");
        std::fs::write(&yaml, LABELS).unwrap();
        let o = run(&yaml, &[]);
        assert_exit(&o, 0);
        let out = dir.join("out");
        let mut files: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        files.sort();
        assert_eq!(
            files,
            [
                "label.report.json",
                "label_1.ply",
                "label_2.ply",
                "label_3.ply"
            ]
        );
        let meshes: Vec<TriMesh> = (1..=3)
            .map(|l| medsurf::mesh::io::read_mesh(out.join(format!("label_{l}.ply"))).unwrap())
            .collect();
        for m in &meshes {
            let v = medsurf::mesh::Topology::build(m).validate(m);
            assert!(v.is_closed() && v.is_manifold() && v.is_oriented(), "{v:?}");
        }
        // Each interface between two labels is in both files: the same triangles by position,
        // opposite orientation; as many as the marching interface has.
        let mc = label_surfaces(&vol, Space::Ras).unwrap();
        for (a, b) in [(1u32, 2u32), (1, 3), (2, 3)] {
            let n = mc
                .interfaces
                .iter()
                .find(|i| i.a == a && i.b == b)
                .map_or(0, |i| i.faces.len());
            assert!(n > 0, "labels {a} and {b} touch");
            let ta = triangles(&meshes[a as usize - 1], false);
            let tb = triangles(&meshes[b as usize - 1], true);
            assert_eq!(ta.intersection(&tb).count(), n, "interface {a}-{b}");
        }
        // The report: per label after every mesh stage, the written files the smoothed ones.
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("label.report.json")).unwrap()).unwrap();
        assert_eq!(r["status"], "ok");
        assert!(
            r["output"].as_str().unwrap().ends_with("label_{label}.ply"),
            "{r}"
        );
        let stages = r["stages"].as_array().unwrap();
        let by = |name: &str| stages.iter().find(|s| s["name"] == name).unwrap();
        assert_eq!(
            by("threshold")["label_voxels"].as_object().unwrap().len(),
            3
        );
        let mc_labels = by("marching_cubes")["labels"].as_array().unwrap().clone();
        for stage in ["marching_cubes", "staircase", "noise"] {
            let ls = by(stage)["labels"].as_array().unwrap();
            assert_eq!(ls.len(), 3, "{stage}");
            for (l, l0) in ls.iter().zip(&mc_labels) {
                for k in ["voxels", "voxel_volume_mm3", "mesh_volume_mm3", "faces"] {
                    assert!(l[k].as_f64().unwrap() > 0.0, "{stage}: {l}");
                }
                assert_eq!(l["self_intersections"], 0, "{stage}: {l}");
                assert_eq!(l["closed"], true, "{stage}: {l}");
                let (v, v0) = (
                    l["mesh_volume_mm3"].as_f64().unwrap(),
                    l0["mesh_volume_mm3"].as_f64().unwrap(),
                );
                assert!(((v - v0) / v0).abs() < 0.03, "{stage}: {l} vs {l0}");
            }
        }
        assert!(by("staircase")["seam_vertices"].as_u64().unwrap() > 0);
        let checks = by("volume_check")["label_volume_checks"]
            .as_array()
            .unwrap();
        assert_eq!(checks.len(), 3);
        assert!(checks.iter().all(|c| c["passed"] == true));
        let noise = by("noise")["labels"].as_array().unwrap();
        for (l, m) in noise.iter().zip(&meshes) {
            assert_eq!(l["faces"].as_u64().unwrap(), m.n_faces() as u64);
            let v = medsurf::mesh::signed_volume(m);
            let want = l["mesh_volume_mm3"].as_f64().unwrap();
            assert!((v - want).abs() < 1e-3 * want, "{v} vs {want}");
        }
        // Smoothed: not the marching surface.
        let v0 = mc_labels[0]["mesh_volume_mm3"].as_f64().unwrap();
        assert_ne!(medsurf::mesh::signed_volume(&meshes[0]), v0);
        assert_eq!(
            by("write_ply")["paths"].as_array().unwrap().len(),
            3,
            "{}",
            by("write_ply")
        );
    }

    #[test]
    fn bundled_label_pipeline_is_valid() {
        let o = medsurf([
            "validate",
            crate::util::repo_path("pipelines/labels.yaml")
                .to_str()
                .unwrap(),
        ]);
        assert_exit(&o, 0);
    }

    #[test]
    fn label_pipeline_bad_cases_are_refused_clearly() {
        let dir = Dir::new("labels-pipeline-bad");
        let (input, _) = write_sectors(&dir);
        let write = |name: &str, yaml: &str| {
            let p = dir.join(name);
            std::fs::write(&p, yaml).unwrap();
            p
        };
        // An output without {label}: from the file, from --output, from a write_ply path.
        let p = write(
            "no_label.yaml",
            &LABELS.replace("out/label_{label}.ply", "out/all.ply"),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("holds no `{label}`") && e.contains("`output:`"),
            "{e}"
        );
        let p = write("ok.yaml", LABELS);
        let flat = dir.join("flat.ply");
        let o = run(&p, &["--output", flat.to_str().unwrap()]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("holds no `{label}`") && e.contains("--output"),
            "{e}"
        );
        let p = write(
            "path.yaml",
            &LABELS.replace("write_ply: {}", "write_ply: { path: x.ply }"),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("holds no `{label}`") && e.contains("line 11"),
            "{e}"
        );
        // `labels` with `lower` (and the like).
        let p = write(
            "lower.yaml",
            &LABELS.replace("{ labels: all }", "{ labels: all, lower: 1 }"),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("`lower` does not apply") && e.contains("line 6"),
            "{e}"
        );
        // A bad label list.
        let p = write(
            "zero.yaml",
            &LABELS.replace("{ labels: all }", "{ labels: [0, 2] }"),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("background"), "{}", stderr(&o));
        // The label sheet takes no render modes.
        let p = write(
            "render.yaml",
            &LABELS.replace(
                "  - write_ply: {}",
                "  - write_ply: {}\n  - render: { output: s.png, modes: [curvature] }",
            ),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("label sheet") && e.contains("`modes`") && e.contains("line 12"),
            "{e}"
        );
        // `{label}` without label mode.
        let p = write(
            "intensity.yaml",
            &LABELS.replace("{ labels: all }", "{ lower: 1 }"),
        );
        let o = run(&p, &["--input", input.to_str().unwrap()]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("has no `labels`"), "{}", stderr(&o));
        // A non-integer map: a run error naming the file and the voxel; nothing written.
        let v = three_sectors(8, 3.0, Matrix4::identity());
        let f = v
            .with_data(
                v.data()
                    .iter()
                    .map(|&l| if l == 2 { 2.5 } else { l as f32 })
                    .collect(),
            )
            .unwrap();
        let frac = dir.join("frac.nii.gz");
        write_nifti(&frac, &f, &WriteOptions::default()).unwrap();
        let o = run(&p_ok(&dir), &["--input", frac.to_str().unwrap()]);
        assert_exit(&o, 1);
        let e = stderr(&o);
        assert!(
            e.contains("frac.nii.gz is not a label map") && e.contains("2.5"),
            "{e}"
        );
        assert!(!dir.join("out").join("label_1.ply").exists());
        // A listed label that is absent is a warning; none present at all is an error.
        let p = write(
            "missing.yaml",
            &LABELS.replace("{ labels: all }", "{ labels: [7, 9] }"),
        );
        let o = run(&p, &[]);
        assert_exit(&o, 1);
        let e = stderr(&o);
        assert!(
            e.contains("none of the labels asked for (7, 9)") && e.contains("1, 2, 3"),
            "{e}"
        );
    }

    #[test]
    fn label_pipeline_set_auto_and_all_or_nothing() {
        let dir = Dir::new("labels-pipeline-set");
        write_sectors(&dir);
        // `--set threshold.labels=...` reaches the run (and `all` survives another --set); the
        // `auto` preset measures the whole label set.
        let auto = LABELS.replace("preset: noise, ", "preset: auto, ");
        let yaml = dir.join("p.yaml");
        std::fs::write(&yaml, &auto).unwrap();
        let o = run(&yaml, &["--set", "threshold.labels=[1, 3]"]);
        assert_exit(&o, 0);
        let out = dir.join("out");
        assert!(out.join("label_1.ply").exists() && out.join("label_3.ply").exists());
        assert!(!out.join("label_2.ply").exists());
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("label.report.json")).unwrap()).unwrap();
        let noise = r["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == "noise");
        assert!(noise.unwrap()["denoise"]["auto"].is_object(), "{r}");
        std::fs::remove_dir_all(&out).unwrap();
        let p = medsurf::pipeline::Pipeline::load(
            &yaml,
            &medsurf::pipeline::RunOverrides {
                sets: vec!["threshold.labels=all".into(), "noise.delta=10".into()],
                ..Default::default()
            },
        )
        .unwrap();
        let t = p
            .spec
            .stages
            .iter()
            .find(|s| s.kind() == "threshold")
            .unwrap();
        assert!(
            serde_json::to_string(t)
                .unwrap()
                .contains(r#""labels":"all""#),
            "{}",
            serde_json::to_string(t).unwrap()
        );
        // A run whose volume check fails writes none of the label files and leaves an earlier
        // run's files as they were, listed as untouched.
        assert_exit(&run(&yaml, &[]), 0);
        let before: Vec<Vec<u8>> = (1..=3)
            .map(|l| std::fs::read(out.join(format!("label_{l}.ply"))).unwrap())
            .collect();
        let o = run(&yaml, &["--set", "volume_check.tolerance=0"]);
        assert_exit(&o, 3);
        for (l, b) in (1..=3).zip(&before) {
            assert_eq!(
                &std::fs::read(out.join(format!("label_{l}.ply"))).unwrap(),
                b
            );
        }
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("label.report.json")).unwrap()).unwrap();
        assert_eq!(r["status"], "failed");
        assert_eq!(r["untouched_outputs"].as_array().unwrap().len(), 3, "{r}");
        let hidden: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(hidden.is_empty(), "{hidden:?}");
    }

    fn p_ok(dir: &Dir) -> PathBuf {
        dir.join("ok.yaml")
    }

    #[test]
    fn label_pipeline_render_draws_the_label_sheet() {
        let dir = Dir::new("labels-pipeline-render");
        write_sectors(&dir);
        let yaml = dir.join("p.yaml");
        let text = LABELS.replace(
            "  - write_ply: {}",
            "  - render: { output: out/labels.png, width: 160, height: 120 }\n  - write_ply: {}",
        );
        std::fs::write(&yaml, text).unwrap();
        let o = run(&yaml, &[]);
        assert_exit(&o, 0);
        let png = std::fs::read(dir.join("out").join("labels.png")).unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(png));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        // Two panels side by side, the legend under them.
        assert_eq!(info.width, 320);
        assert!(info.height > 120, "{}", info.height);
        buf.truncate(info.buffer_size());
        // All three labels' colours show (they are on the outside of the ball).
        super::sheet::assert_label_colours_show(&buf, 3);
    }
}

mod sheet {
    use super::labels;
    use medsurf::render::labels::{LabelSheetOptions, label_colour, render_label_sheet};
    use medsurf::surface::Space;
    use medsurf::surface::labels::label_surfaces;
    use nalgebra::Matrix4;

    /// Whether `p` is `c` up to shading (the same direction in RGB, not white).
    pub fn same_hue(p: [u8; 3], c: [u8; 3]) -> bool {
        if p == [255; 3] || p.iter().all(|&x| x < 8) {
            return false;
        }
        let (p, c) = (p.map(f64::from), c.map(f64::from));
        let dot: f64 = (0..3).map(|i| p[i] * c[i]).sum();
        let np = p.iter().map(|x| x * x).sum::<f64>().sqrt();
        let nc = c.iter().map(|x| x * x).sum::<f64>().sqrt();
        dot / (np * nc) > 0.998
    }

    /// Each of the `n` labels' colours covers more than 50 pixels of the RGB image `buf`.
    pub fn assert_label_colours_show(buf: &[u8], n: usize) {
        for rank in 0..n {
            let c = label_colour(rank, n);
            let count = buf
                .chunks(3)
                .filter(|p| same_hue([p[0], p[1], p[2]], c))
                .count();
            assert!(count > 50, "label rank {rank}: {count} pixels");
        }
    }

    /// Pixels of colour `c` (up to shading) in the columns `x0..x1` of the panels (above the
    /// legend): count and centroid.
    fn pixels(img: &medsurf::render::RgbImage, x0: u32, x1: u32, c: [u8; 3]) -> (usize, f64, f64) {
        let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
        for y in 0..opts().height {
            for x in x0..x1 {
                if same_hue(img.pixel(x, y), c) {
                    n += 1;
                    sx += x as f64;
                    sy += y as f64;
                }
            }
        }
        (n, sx / n.max(1) as f64, sy / n.max(1) as f64)
    }

    /// A ball of label 2 (radius 4.5 voxels) inside a shell of label 1 (radius 8.5).
    fn nested() -> medsurf::surface::labels::LabelSurfaces {
        let v = labels([21, 21, 21], Matrix4::identity(), |i, j, k| {
            let r2 = [i, j, k]
                .iter()
                .map(|&x| (x as f64 - 10.0).powi(2))
                .sum::<f64>();
            if r2 <= 4.5 * 4.5 {
                2
            } else if r2 <= 8.5 * 8.5 {
                1
            } else {
                0
            }
        });
        label_surfaces(&v, Space::Ras).unwrap()
    }

    fn opts() -> LabelSheetOptions {
        LabelSheetOptions {
            width: 200,
            height: 160,
            view: (0.0, 0.0),
            supersample: 2,
        }
    }

    #[test]
    fn outside_shows_the_outer_label_and_the_cut_shows_both_nested() {
        let s = nested();
        let img = render_label_sheet(&s, &[1, 2], &opts()).unwrap();
        assert_eq!(img.width(), 400);
        let (c1, c2) = (label_colour(0, 2), label_colour(1, 2));
        // Outside: the shell hides the inner ball.
        let (n1, _, _) = pixels(&img, 0, 200, c1);
        let (n2, _, _) = pixels(&img, 0, 200, c2);
        assert!(n1 > 3000, "{n1}");
        assert_eq!(n2, 0);
        // Cut through the centre, facing the camera: a disc of label 2 in a ring of label 1,
        // concentric, with areas near 4.5^2 : (8.5^2 - 4.5^2).
        let (m1, x1, y1) = pixels(&img, 200, 400, c1);
        let (m2, x2, y2) = pixels(&img, 200, 400, c2);
        assert!(m1 > 1000 && m2 > 500, "{m1} {m2}");
        assert!(
            (x1 - x2).abs() < 2.0 && (y1 - y2).abs() < 2.0,
            "{x1},{y1} vs {x2},{y2}"
        );
        let ratio = m2 as f64 / m1 as f64;
        let want = 4.5f64.powi(2) / (8.5f64.powi(2) - 4.5f64.powi(2));
        assert!((ratio / want - 1.0).abs() < 0.35, "{ratio} vs {want}");
        // The legend lists both labels under the panels.
        assert!(img.height() > 160);
        let legend = |c| {
            (160..img.height())
                .flat_map(|y| (0..400).map(move |x| (x, y)))
                .filter(|&(x, y)| img.pixel(x, y) == c)
                .count()
        };
        assert!(legend(c1) > 10 && legend(c2) > 10);
    }

    #[test]
    fn a_selection_draws_the_other_labels_as_background() {
        let s = nested();
        let img = render_label_sheet(&s, &[2], &opts()).unwrap();
        let c = label_colour(0, 1);
        let (n, _, _) = pixels(&img, 0, 200, c);
        let all = render_label_sheet(&s, &[1, 2], &opts()).unwrap();
        let (n_all, _, _) = pixels(&all, 0, 200, label_colour(0, 2));
        // The inner ball alone, in the first colour: about (4.5 / 8.5)^2 of the shell's disc.
        assert!(n > 500 && (n as f64) < 0.5 * n_all as f64, "{n} vs {n_all}");
        assert!(render_label_sheet(&s, &[7], &opts()).is_err());
    }

    #[test]
    fn sheet_is_the_same_for_any_thread_count() {
        let s = nested();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| render_label_sheet(&s, &[1, 2], &opts()).unwrap())
        };
        assert_eq!(run(1).data(), run(2).data());
    }
}
