//! DICOM series through `read_volume` and the CLI: the series of tests/data/formats/dicom
//! (written by pydicom, see make_dicom.py) give SimpleITK's affine, slice order and voxel values
//! (recorded by SimpleITK in sitk_reference.json); MR_small (a real scanner file) gives the same
//! volume and surface as SimpleITK's NIfTI of it; folders with several series, gaps, tilts,
//! odd slices, duplicates, multi-frame or JPEG 2000 files and non-DICOM folders give clear
//! errors; `--series` and the load stage's `series:` pick a series.

use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr, stdout};
use medsurf::mesh::{bounding_box, signed_volume};
use medsurf::surface::{McParams, Space, SurfaceKind, marching_cubes};
use medsurf::volume::nifti::{AffineSource, LoadParams};
use medsurf::volume::threshold::{ThresholdParams, segment};
use medsurf::volume::{LoadedVolume, VolumeFormat, read_volume};
use serde_json::Value;
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    repo_path(&format!("tests/data/formats/dicom/{name}"))
}

fn reference() -> Value {
    let text = std::fs::read_to_string(data("sitk_reference.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn load_series(name: &str, series: Option<&str>) -> Result<LoadedVolume, String> {
    let p = LoadParams {
        series: series.map(str::to_string),
        ..Default::default()
    };
    read_volume(&data(name), &p).map_err(|e| e.to_string())
}

fn load(name: &str) -> LoadedVolume {
    load_series(name, None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn err(name: &str) -> String {
    match load_series(name, None) {
        Ok(_) => panic!("{name} was read"),
        Err(e) => e,
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Affine, dims, slice order and voxels equal SimpleITK's record of the series.
fn assert_matches_sitk(what: &str, l: &LoadedVolume, rec: &Value) {
    assert_eq!(l.format, VolumeFormat::Dicom, "{what}");
    assert_eq!(l.affine_source, AffineSource::Dicom, "{what}");
    let size: Vec<usize> = floats(&rec["size"]).iter().map(|&x| x as usize).collect();
    assert_eq!(l.volume.dims().to_vec(), size, "{what}: dims");
    let m = l.volume.voxel_to_world();
    for (r, row) in rec["affine_ras"].as_array().unwrap().iter().enumerate() {
        for (c, x) in floats(row).into_iter().enumerate() {
            assert!(
                (m[(r, c)] - x).abs() < 1e-9,
                "{what}: affine[{r}][{c}] = {} but SimpleITK gives {x}\n{m}",
                m[(r, c)]
            );
        }
    }
    let values = floats(&rec["values"]);
    assert_eq!(values.len(), l.volume.len(), "{what}");
    for (i, (&a, &b)) in l.volume.data().iter().zip(&values).enumerate() {
        assert!(
            (f64::from(a) - b).abs() <= 1e-6 * b.abs().max(1.0),
            "{what}: voxel {i} = {a} but SimpleITK gives {b}"
        );
    }
    let order: Vec<String> = rec["files_in_sitk_order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    let info = l.dicom.as_ref().expect("DICOM series info");
    assert_eq!(info.files, order, "{what}: slice order");
    assert_eq!(info.slices, order.len());
    let spacing = floats(&rec["spacing"]);
    assert!((info.slice_spacing - spacing[2]).abs() < 1e-9, "{what}");
}

/// The synthetic series (oblique with per-slice rescale, RLE, uint8 implicit VR, signed 12-bit
/// sagittal, and both series of a two-series folder) against SimpleITK.
#[test]
fn series_match_simpleitk() {
    let r = reference();
    assert!(
        r["note"].as_str().unwrap().contains("SimpleITK"),
        "{}",
        r["note"]
    );
    let series = &r["series"];
    for name in ["oblique", "u8_implicit", "s12"] {
        assert_matches_sitk(name, &load(name), &series[name]);
    }
    // RLE: the same voxels and geometry as the uncompressed series.
    let rle = load("oblique_rle");
    assert_matches_sitk("oblique_rle", &rle, &series["oblique"]);
    assert!(
        rle.dicom.as_ref().unwrap().transfer_syntax.contains("RLE"),
        "{:?}",
        rle.dicom
    );
    for s in ["t1", "t2"] {
        let rec = &series[format!("two_series/{s}")];
        let uid = rec["series_uid"].as_str().unwrap();
        let l = load_series("two_series", Some(uid)).unwrap();
        assert_matches_sitk(s, &l, rec);
        assert_eq!(l.dicom.as_ref().unwrap().series_uid, uid);
        assert_eq!(l.dicom.as_ref().unwrap().other_series.len(), 1);
    }
    // The oblique series is not trivially placed: rescale varies per slice, spacing is
    // anisotropic and SliceThickness (2.0) is not the spacing (1.3).
    let o = load("oblique");
    let m = o.volume.voxel_to_world();
    let norms = [0, 1, 2].map(|c| m.fixed_view::<3, 1>(0, c).norm());
    assert!((norms[0] - 0.45).abs() < 1e-9 && (norms[1] - 0.7).abs() < 1e-9);
    assert!((norms[2] - 1.3).abs() < 1e-9, "{norms:?}");
    assert!(
        o.affine_fields.starts_with("dicom: series "),
        "{}",
        o.affine_fields
    );
}

/// One file of a folder reads its own series; `series` picks another.
#[test]
fn a_file_reads_its_series() {
    let r = reference();
    let t2 = &r["series"]["two_series/t2"];
    let file = format!(
        "two_series/{}",
        t2["files_in_sitk_order"][1].as_str().unwrap()
    );
    let l = load(&file);
    assert_matches_sitk("t2 by file", &l, t2);
    let t1 = &r["series"]["two_series/t1"];
    let l = load_series(&file, t1["series_uid"].as_str()).unwrap();
    assert_matches_sitk("t1 by file + series", &l, t1);
}

/// MR_small (NEMA WG04 via pydicom; Explicit VR LE, big endian and RLE) gives SimpleITK's volume (its
/// NIfTI written by SimpleITK) and the NIfTI path's surfaces.
#[test]
fn mr_small_matches_simpleitk_nifti() {
    let twin = read_volume(&data("pydicom/mr_small.nii.gz"), &LoadParams::default()).unwrap();
    for name in [
        "pydicom/mr_small",
        "pydicom/mr_small_rle",
        "pydicom/mr_small_bigendian",
    ] {
        let l = load(name);
        assert_eq!(l.volume.dims(), twin.volume.dims(), "{name}");
        assert_eq!(l.volume.data(), twin.volume.data(), "{name}: voxels");
        let d = (l.volume.voxel_to_world() - twin.volume.voxel_to_world())
            .abs()
            .max();
        assert!(d < 1e-5, "{name}: affines differ by {d}");
        assert!(
            l.warnings.iter().any(|w| w.contains("single slice")),
            "{:?}",
            l.warnings
        );
        let tp = ThresholdParams {
            lower: Some(600.0),
            ..Default::default()
        };
        let (sa, sb) = (
            segment(&l.volume, &tp).unwrap(),
            segment(&twin.volume, &tp).unwrap(),
        );
        assert!(sa.voxels > 100, "{}", sa.voxels);
        for surface in [SurfaceKind::Mask, SurfaceKind::Scalar] {
            let mc = McParams {
                surface,
                space: Space::Ras,
                ..McParams::default()
            };
            let a = marching_cubes(&l.volume, &sa.mask, 600.0, &mc).unwrap();
            let b = marching_cubes(&twin.volume, &sb.mask, 600.0, &mc).unwrap();
            assert_eq!(a.n_faces(), b.n_faces(), "{name}");
            let (va, vb) = (signed_volume(&a), signed_volume(&b));
            assert!(
                va > 0.0 && (va / vb - 1.0).abs() < 1e-4,
                "{name}: {va} vs {vb}"
            );
            let (ba, bb) = (bounding_box(&a).unwrap(), bounding_box(&b).unwrap());
            assert!((ba.0 - bb.0).abs().max() < 0.01 && (ba.1 - bb.1).abs().max() < 0.01);
        }
    }
}

/// Two series and no choice: the error lists both (UID, modality, description, slices);
/// `--series` picks one in `info`; an unknown UID lists the series too.
#[test]
fn two_series_are_listed_and_chosen() {
    let r = reference();
    let uids: Vec<&str> = ["t1", "t2"]
        .map(|s| {
            r["series"][format!("two_series/{s}")]["series_uid"]
                .as_str()
                .unwrap()
        })
        .to_vec();
    let e = err("two_series");
    for needle in [
        "2 DICOM series",
        "--series",
        uids[0],
        uids[1],
        "\"T1 axial\"",
        "\"T2 sagittal\"",
        "MR",
        "3 slices",
    ] {
        assert!(e.contains(needle), "{needle} missing in {e}");
    }
    let dir = data("two_series");
    let out = medsurf(["info", dir.to_str().unwrap()]);
    assert_exit(&out, 1);
    assert!(stderr(&out).contains(uids[1]), "{}", stderr(&out));
    let out = medsurf(["info", dir.to_str().unwrap(), "--series", uids[1], "--json"]);
    assert_exit(&out, 0);
    let j: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(j["format"], "dicom");
    assert_eq!(j["dicom"]["series_uid"], uids[1]);
    assert_eq!(j["dicom"]["description"], "T2 sagittal");
    assert_eq!(j["dims"], serde_json::json!([5, 4, 3]));
    let e = load_series("two_series", Some("1.2.3.4")).err().unwrap();
    assert!(
        e.contains("no series with SeriesInstanceUID 1.2.3.4") && e.contains(uids[0]),
        "{e}"
    );
}

/// `medsurf info DIR` prints the format, series UID, slices, spacing and affine.
#[test]
fn info_describes_a_series() {
    let out = medsurf(["info", data("oblique").to_str().unwrap()]);
    assert_exit(&out, 0);
    let s = stdout(&out);
    for key in [
        "format            dicom",
        "series UID        1.2.826.0.1.3680043.8.498.",
        "5 slice(s), 1.300000 mm apart",
        "dims              8 x 6 x 5",
        "spacing (mm)      0.450000 0.700000 1.300000",
        "affine (RAS mm)",
        "transfer syntax   Explicit VR Little Endian",
    ] {
        assert!(s.contains(key), "{key} missing in\n{s}");
    }
}

/// `extract --series` and a pipeline's `load: { series: ... }` / `run --series` read the chosen
/// series; the reports say `dicom`.
#[test]
fn extract_and_run_choose_a_series() {
    let r = reference();
    let uid = r["series"]["two_series/t1"]["series_uid"]
        .as_str()
        .unwrap()
        .to_string();
    let dir = Dir::new("dicom-extract");
    let two = data("two_series");
    let out = medsurf([
        "extract",
        two.to_str().unwrap(),
        "-o",
        dir.join("t1.ply").to_str().unwrap(),
        "--lower",
        "500",
        "--series",
        &uid,
        "--report",
        dir.join("t1.json").to_str().unwrap(),
    ]);
    assert_exit(&out, 0);
    let rep: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("t1.json")).unwrap()).unwrap();
    assert_eq!(rep["format"], "dicom");
    assert_eq!(rep["dicom"]["series_uid"], uid.as_str());
    assert_eq!(rep["dims"], serde_json::json!([5, 4, 3]));

    let yaml = dir.join("p.yaml");
    let pipeline = |series: &str| {
        format!(
            "name: dicom\ninput: {}\noutput: out.ply\nstages:\n  - load: {{ {series} }}\n  - threshold: {{ lower: 500 }}\n  - marching_cubes: {{}}\n  - write_ply: {{}}\n",
            two.display()
        )
    };
    std::fs::write(&yaml, pipeline(&format!("series: \"{uid}\""))).unwrap();
    let out = medsurf(["run", yaml.to_str().unwrap()]);
    assert_exit(&out, 0);
    let rep: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out.report.json")).unwrap())
            .unwrap();
    assert!(
        rep["affine_source"]
            .as_str()
            .unwrap()
            .contains(&format!("dicom: series {uid}")),
        "{}",
        rep["affine_source"]
    );
    // No series in the file: the run fails listing the series; --series chooses.
    std::fs::write(&yaml, pipeline("")).unwrap();
    let out = medsurf(["run", yaml.to_str().unwrap()]);
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("2 DICOM series"), "{}", stderr(&out));
    let out = medsurf(["run", yaml.to_str().unwrap(), "--series", &uid]);
    assert_exit(&out, 0);
}

/// A missing slice, a tilt, an odd slice size or orientation, duplicate positions, a
/// multi-frame file and JPEG 2000: errors naming the files (one line each).
#[test]
fn bad_series_give_clear_errors() {
    let r = reference();
    let e = err("bad_gap");
    let [a, b] = [0, 1].map(|i| r["bad_gap_neighbours"][i].as_str().unwrap().to_string());
    assert!(
        e.contains(&format!("{a} and {b} are 4.0000 mm apart"))
            && e.contains("2.0000 mm")
            && e.contains("missing slice"),
        "{e}"
    );
    let e = err("bad_tilt");
    assert!(
        e.contains("gantry tilt") && e.contains(".dcm is 0.5000 mm beside"),
        "{e}"
    );
    let e = err("bad_size");
    assert!(
        e.contains(&format!(
            "{} has Rows x Columns 3 x 5",
            r["bad_size_file"].as_str().unwrap()
        )),
        "{e}"
    );
    let e = err("bad_orientation");
    assert!(
        e.contains(&format!(
            "{} has ImageOrientationPatient",
            r["bad_orientation_file"].as_str().unwrap()
        )),
        "{e}"
    );
    let e = err("multiframe");
    assert!(
        e.contains("MF.dcm") && e.contains("NumberOfFrames = 3"),
        "{e}"
    );
    let e = err("pydicom/mr_small_jp2klossless");
    assert!(
        e.contains("MR_small_jp2klossless.dcm")
            && e.contains("JPEG 2000")
            && e.contains("1.2.840.10008.1.2.4.90"),
        "{e}"
    );
    for e in [
        err("bad_gap"),
        err("bad_tilt"),
        err("bad_size"),
        err("bad_orientation"),
        err("multiframe"),
    ] {
        assert!(!e.contains('\n'), "{e}");
    }

    // Duplicate positions: one slice copied under another name.
    let dir = Dir::new("dicom-duplicate");
    let src = data("oblique");
    for f in std::fs::read_dir(&src).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, dir.join(f.file_name().unwrap().to_str().unwrap())).unwrap();
    }
    std::fs::copy(src.join("IM0010.dcm"), dir.join("ZZ_copy.dcm")).unwrap();
    let e = read_volume(&dir.path, &LoadParams::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("IM0010.dcm and ZZ_copy.dcm are at the same position"),
        "{e}"
    );
    // A non-DICOM file next to the series is ignored; a lone slice of it is still one series.
    std::fs::remove_file(dir.join("ZZ_copy.dcm")).unwrap();
    std::fs::write(dir.join("README.txt"), "notes").unwrap();
    let l = read_volume(&dir.path, &LoadParams::default()).unwrap();
    assert_eq!(l.volume.dims(), [8, 6, 5]);
}

/// Folders without DICOM files, and `series` for a non-DICOM file, are refused clearly.
#[test]
fn non_dicom_inputs_are_refused() {
    let e = err("not_dicom");
    assert!(
        e.contains("not_dicom") && e.contains("not DICOM") && e.contains("DICOM series"),
        "{e}"
    );
    let empty = Dir::new("dicom-empty");
    let e = read_volume(&empty.path, &LoadParams::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("an empty folder"), "{e}");
    let out = medsurf(["info", data("not_dicom").to_str().unwrap()]);
    assert_exit(&out, 1);
    assert!(
        stderr(&out).contains("unknown volume format"),
        "{}",
        stderr(&out)
    );
    let nii = data("pydicom/mr_small.nii.gz");
    let p = LoadParams {
        series: Some("1.2.3".into()),
        ..Default::default()
    };
    let e = read_volume(&nii, &p).err().unwrap().to_string();
    assert!(e.contains("series apply to DICOM folders only"), "{e}");
}

/// A slice whose Rows and Columns promise far more pixel data than the file holds is refused
/// before the volume is allocated (issue 14: 65535 x 32767 16-bit pixels asked for an 8.6 GB
/// voxel buffer from a 1 kB file), uncompressed or RLE-compressed.
#[test]
fn rows_and_columns_beyond_the_file_are_refused_before_allocating() {
    fn set_us(d: &mut [u8], tag: [u8; 4], v: u16) {
        let mut key = tag.to_vec();
        key.extend_from_slice(b"US\x02\x00");
        let at = d
            .windows(key.len())
            .position(|w| w == &key[..])
            .expect("the element is in the file")
            + key.len();
        d[at..at + 2].copy_from_slice(&v.to_le_bytes());
    }
    for (series, compressed) in [("s12", false), ("oblique_rle", true)] {
        let mut d = std::fs::read(data(&format!("{series}/IM0003.dcm"))).unwrap();
        let len = d.len();
        set_us(&mut d, [0x28, 0, 0x10, 0], 0xffff);
        set_us(&mut d, [0x28, 0, 0x11, 0], 0x7fff);
        let dir = Dir::new(&format!("dicom-huge-{series}"));
        std::fs::write(dir.join("IM0003.dcm"), &d).unwrap();
        let t = std::time::Instant::now();
        let e = read_volume(&dir.path, &LoadParams::default())
            .expect_err("refused")
            .to_string();
        assert!(t.elapsed().as_secs_f64() < 2.0, "{:?}", t.elapsed());
        assert!(
            e.contains("IM0003.dcm")
                && e.contains("65535 x 32767 x 2 = 4294770690 bytes")
                && e.contains(&format!("the file has {len} bytes"))
                && e.contains("truncated or the header is wrong")
                && e.contains("expands at most") == compressed
                && !e.contains('\n'),
            "{e}"
        );
    }
}
