//! MetaImage and NRRD reading through `read_volume`: every good file of tests/data/formats
//! (written by SimpleITK, pynrrd or by hand; see make_formats.py) gives the same surface as its
//! NIfTI twin (written by nibabel with the same voxels and RAS affine); bad files give one-line
//! errors naming the file; the bundled spine ultrasound sample loads and runs.

use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr, stdout};
use medsurf::mesh::{TriMesh, bounding_box, signed_volume};
use medsurf::surface::{McParams, Space, SurfaceKind, marching_cubes};
use medsurf::volume::nifti::{AffineSource, LoadParams};
use medsurf::volume::threshold::{ThresholdParams, segment};
use medsurf::volume::{LoadedVolume, VolumeFormat, read_volume};
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    repo_path(&format!("tests/data/formats/{name}"))
}

fn load(name: &str, frame: usize) -> LoadedVolume {
    let p = LoadParams {
        frame,
        ..Default::default()
    };
    read_volume(&data(name), &p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Mask and scalar marching-cubes surfaces at 600.
fn surfaces(l: &LoadedVolume) -> [TriMesh; 2] {
    let tp = ThresholdParams {
        lower: Some(600.0),
        ..Default::default()
    };
    let seg = segment(&l.volume, &tp).unwrap();
    assert!(seg.voxels > 20, "{} voxels", seg.voxels);
    [SurfaceKind::Mask, SurfaceKind::Scalar].map(|surface| {
        marching_cubes(
            &l.volume,
            &seg.mask,
            600.0,
            &McParams {
                surface,
                space: Space::Ras,
                ..McParams::default()
            },
        )
        .unwrap()
    })
}

fn assert_same_surface(name: &str, a: &TriMesh, b: &TriMesh) {
    assert_eq!(a.n_faces(), b.n_faces(), "{name}: face counts");
    let (va, vb) = (signed_volume(a), signed_volume(b));
    assert!(va > 0.0, "{name}: volume {va}");
    assert!((va / vb - 1.0).abs() < 1e-4, "{name}: volume {va} vs {vb}");
    let (ba, bb) = (bounding_box(a).unwrap(), bounding_box(b).unwrap());
    for (p, q) in [(ba.0, bb.0), (ba.1, bb.1)] {
        assert!(
            (p - q).abs().max() < 0.01,
            "{name}: bounding box {ba:?} vs {bb:?}"
        );
    }
}

/// Every good file against its twin: same grid, same affine (to float32 precision of the
/// NIfTI sform), same voxels, same surfaces.
#[test]
fn formats_match_their_nifti_twins() {
    let cases: &[(&str, usize, &str, VolumeFormat)] = &[
        (
            "sphere_i16.mha",
            0,
            "sphere_i16.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_i16_zlib.mha",
            0,
            "sphere_i16.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_f32.mhd",
            0,
            "sphere_f32.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_f32_zraw.mhd",
            0,
            "sphere_f32.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_oblique.mha",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_be.mha",
            0,
            "sphere_be.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_headersize.mhd",
            0,
            "sphere_i16_b.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_tail.mhd",
            0,
            "sphere_i16_b.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_4d.mha",
            1,
            "sphere_4d_frame1.nii.gz",
            VolumeFormat::MetaImage,
        ),
        (
            "sphere_sitk.nrrd",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_lps_raw.nrrd",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_ras_gzip.nrrd",
            0,
            "sphere_oblique_f32.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_las_detached.nhdr",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_vector.nrrd",
            1,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_spacings.nrrd",
            0,
            "sphere_spacings.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_skips.nhdr",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
        (
            "sphere_ascii.nrrd",
            0,
            "sphere_oblique.nii.gz",
            VolumeFormat::Nrrd,
        ),
    ];
    for &(name, frame, twin, format) in cases {
        let a = load(name, frame);
        let b = load(twin, 0);
        assert_eq!(a.format, format, "{name}");
        assert_eq!(b.format, VolumeFormat::Nifti1, "{twin}");
        assert_eq!(a.volume.dims(), [12, 10, 8], "{name}");
        assert_eq!(a.volume.dims(), b.volume.dims(), "{name}");
        let (ma, mb) = (a.volume.voxel_to_world(), b.volume.voxel_to_world());
        assert!(
            (ma - mb).abs().max() < 1e-4,
            "{name}: affine\n{ma}\nvs {twin}\n{mb}"
        );
        assert_eq!(a.volume.data(), b.volume.data(), "{name}: voxels");
        let expected_source = match format {
            VolumeFormat::Nrrd => AffineSource::Nrrd,
            _ => AffineSource::MetaImage,
        };
        assert_eq!(a.affine_source, expected_source, "{name}");
        assert!(
            a.affine_fields.starts_with(format.as_str()),
            "{name}: {}",
            a.affine_fields
        );
        let (sa, sb) = (surfaces(&a), surfaces(&b));
        for (x, y) in sa.iter().zip(&sb) {
            assert_same_surface(name, x, y);
        }
    }
}

#[test]
fn affine_fields_are_reported() {
    let l = load("sphere_oblique.mha", 0);
    assert_eq!(
        l.affine_fields,
        "metaimage: TransformMatrix+Offset+ElementSpacing (LPS)"
    );
    assert_eq!(l.header.datatype_name, "int16");
    assert!(l.header.gzip);
    let l = load("sphere_ras_gzip.nrrd", 0);
    assert_eq!(
        l.affine_fields,
        "nrrd: space directions+space origin (right-anterior-superior)"
    );
    let l = load("sphere_spacings.nrrd", 0);
    assert!(
        l.warnings
            .iter()
            .any(|w| w.contains("no `space directions`"))
    );
    let l = load("sphere_vector.nrrd", 1);
    assert!(
        l.warnings.iter().any(|w| w.contains("frame 1")),
        "{:?}",
        l.warnings
    );
    let l = load("sphere_i16.nii.gz", 0);
    assert_eq!(l.affine_fields, "sform");
}

/// Frames out of range and a NIfTI-only xform are refused with the file named.
#[test]
fn frame_and_xform_errors() {
    let p = LoadParams {
        frame: 2,
        ..Default::default()
    };
    for name in ["sphere_4d.mha", "sphere_vector.nrrd", "sphere_i16.mha"] {
        let e = read_volume(&data(name), &p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains("frame 2"), "{e}");
    }
    let p = LoadParams {
        xform: medsurf::volume::XformChoice::Sform,
        ..Default::default()
    };
    let e = read_volume(&data("sphere_i16.mha"), &p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("NIfTI files only"), "{e}");
}

/// Each bad file: an error (never a panic) on one line that names the file and says what.
#[test]
fn bad_files_give_one_line_errors() {
    let cases: &[(&str, &str)] = &[
        ("bad_truncated.mha", "truncated"),
        ("bad_sizes.mhd", "need exactly"),
        ("bad_type.mha", "ElementType"),
        ("bad_channels.mha", "ElementNumberOfChannels = 3"),
        ("bad_huge.mha", "exceed the limit"),
        ("bad_missing.mhd", "no_such_file.raw"),
        ("bad_direction.mha", "singular"),
        ("bad_truncated.nrrd", "truncated"),
        ("bad_type.nrrd", "`type`"),
        ("bad_bzip2.nrrd", "bzip2"),
        ("bad_gzip.nrrd", "corrupt"),
        ("bad_sizes.nhdr", "truncated"),
        ("bad_magic.nrrd", "not a NRRD file"),
        ("make_formats.py", "unknown volume format"),
    ];
    for &(name, what) in cases {
        let e = match read_volume(&data(name), &LoadParams::default()) {
            Ok(_) => panic!("{name} was read"),
            Err(e) => e.to_string(),
        };
        assert!(!e.contains('\n'), "{name}: {e}");
        assert!(e.contains(name), "{name}: {e}");
        assert!(e.contains(what), "{name}: {e:?} lacks {what:?}");
    }
    // and through the CLI: exit code 1, one error line, no panic
    let dir = Dir::new("formats-bad-cli");
    let out = medsurf([
        "extract",
        data("bad_truncated.nrrd").to_str().unwrap(),
        "-o",
        dir.join("x.ply").to_str().unwrap(),
        "--lower",
        "1",
    ]);
    assert_exit(&out, 1);
    let err = stderr(&out);
    assert!(
        err.contains("bad_truncated.nrrd") && !err.contains("panicked"),
        "{err}"
    );
}

/// `medsurf extract` reads MetaImage and accepts negative thresholds (`--lower -10`; clap
/// used to take `-10` for a flag).
#[test]
fn extract_reads_metaimage_with_negative_thresholds() {
    let dir = Dir::new("formats-extract");
    let out_ply = dir.join("s.ply");
    let rep = dir.join("s.json");
    let out = medsurf([
        "extract",
        data("sphere_oblique.mha").to_str().unwrap(),
        "-o",
        out_ply.to_str().unwrap(),
        "--lower",
        "-10",
        "--upper",
        "500",
        "--report",
        rep.to_str().unwrap(),
    ]);
    assert_exit(&out, 0);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert_eq!(r["format"], "metaimage");
    assert_eq!(r["threshold"][0], -10.0);
    assert_eq!(
        r["affine_source"],
        "metaimage: TransformMatrix+Offset+ElementSpacing (LPS)"
    );
    let out = medsurf([
        "extract",
        data("sphere_oblique.mha").to_str().unwrap(),
        "-o",
        out_ply.to_str().unwrap(),
        "--label=-3",
    ]);
    // a label that no voxel has: a clear error, not a clap error about `-3`
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("no voxel"), "{}", stderr(&out));
}

/// `medsurf info VOLUME` prints the format, grid, spacing, affine and intensity range.
#[test]
fn info_describes_volumes() {
    let out = medsurf(["info", data("sphere_las_detached.nhdr").to_str().unwrap()]);
    assert_exit(&out, 0);
    let s = stdout(&out);
    for key in [
        "format",
        "nrrd",
        "dims",
        "12 x 10 x 8",
        "spacing",
        "affine",
        "intensity",
    ] {
        assert!(s.contains(key), "{key} missing in\n{s}");
    }
    let out = medsurf(["info", data("sphere_i16.mha").to_str().unwrap(), "--json"]);
    assert_exit(&out, 0);
    let j: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(j["format"], "metaimage");
    assert_eq!(j["dims"], serde_json::json!([12, 10, 8]));
    assert_eq!(j["intensity_max"], 933.0);
}

const SPINE: &str = "samples/SpinePhantomFreehandReconstructed.mha";

/// The bundled PLUS spine ultrasound: grid, spacing and the origin of SOURCES.md (LPS
/// (-74.5217, 165.573, 29.072)) in RAS.
#[test]
fn spine_sample_loads() {
    let l = read_volume(&repo_path(SPINE), &LoadParams::default()).unwrap();
    assert_eq!(l.format, VolumeFormat::MetaImage);
    assert_eq!(l.volume.dims(), [147, 106, 104]);
    let m = l.volume.voxel_to_world();
    let expected = nalgebra::Matrix4::new(
        -0.5, 0.0, 0.0, 74.5217, //
        0.0, -0.5, 0.0, -165.573, //
        0.0, 0.0, 0.5, 29.072, //
        0.0, 0.0, 0.0, 1.0,
    );
    assert!((m - expected).abs().max() < 1e-9, "{m}");
    assert_eq!(l.header.datatype_name, "uint8");
    assert!(l.header.gzip);
    assert_eq!(l.header.descrip, "AnatomicalOrientation = RAI");
}

/// `medsurf run pipelines/ultrasound_spine.yaml` succeeds (outputs redirected to a temp dir).
#[test]
fn spine_pipeline_runs() {
    let dir = Dir::new("formats-spine");
    let out = medsurf([
        "run",
        repo_path("pipelines/ultrasound_spine.yaml")
            .to_str()
            .unwrap(),
        "--output",
        dir.join("spine.ply").to_str().unwrap(),
        "--report",
        dir.join("spine.json").to_str().unwrap(),
        "--set",
        &format!("render.output={}", dir.join("sheet.png").display()),
    ]);
    assert_exit(&out, 0);
    assert!(dir.join("spine.ply").exists() && dir.join("sheet.png").exists());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("spine.json")).unwrap()).unwrap();
    assert_eq!(r["dims"], serde_json::json!([147, 106, 104]));
    assert_eq!(
        r["affine_source"],
        "metaimage: TransformMatrix+Offset+ElementSpacing (LPS)"
    );
}

/// Multi-file data is refused clearly; a 2D MetaImage is one slice; a data file name may hold
/// spaces.
#[test]
fn multi_file_refused_and_2d_is_one_slice() {
    let dir = Dir::new("formats-misc");
    let mhd = dir.join("list.mhd");
    std::fs::write(
        &mhd,
        "NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = LIST\na.raw\nb.raw\n",
    )
    .unwrap();
    let e = read_volume(&mhd, &LoadParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("list.mhd") && e.contains("several files"), "{e}");
    let nhdr = dir.join("pattern.nhdr");
    std::fs::write(
        &nhdr,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: s%03d.raw 1 2 1\n",
    )
    .unwrap();
    let e = read_volume(&nhdr, &LoadParams::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pattern.nhdr") && e.contains("several files"),
        "{e}"
    );

    let mhd = dir.join("slice.mhd");
    std::fs::write(
        &mhd,
        "ObjectType = Image\nNDims = 2\nDimSize = 3 2\nElementSpacing = 0.5 2\nOffset = 1 2\n\
         ElementType = MET_UCHAR\nElementDataFile = my slice.raw\n",
    )
    .unwrap();
    std::fs::write(dir.join("my slice.raw"), [1u8, 2, 3, 4, 5, 6]).unwrap();
    let l = read_volume(&mhd, &LoadParams::default()).unwrap();
    assert_eq!(l.volume.dims(), [3, 2, 1]);
    assert_eq!(l.volume.data(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let m = l.volume.voxel_to_world();
    assert_eq!(
        (m[(0, 0)], m[(1, 1)], m[(0, 3)], m[(1, 3)]),
        (-0.5, -2.0, -1.0, -2.0)
    );
    assert!(l.volume.voxel_volume() > 0.0);
}

/// The header-only size estimate (for the Snakemake workflow's memory requests) agrees with
/// what the readers load, in every format, without reading the data.
#[test]
fn header_values_count_voxels_and_frames() {
    use medsurf::volume::read::header_values;
    for (name, values) in [
        ("formats/sphere_i16.nii.gz", 12 * 10 * 8),
        ("formats/sphere_be.mha", 12 * 10 * 8),
        ("formats/sphere_f32.mhd", 12 * 10 * 8),
        ("formats/sphere_ascii.nrrd", 12 * 10 * 8),
        ("formats/sphere_las_detached.nhdr", 12 * 10 * 8),
        ("formats/sphere_4d.mha", 12 * 10 * 8 * 2),
        ("volumes/example_nifti2.nii.gz", 32 * 20 * 12 * 2),
    ] {
        assert_eq!(
            header_values(&repo_path(&format!("tests/data/{name}"))),
            Some(values),
            "{name}"
        );
    }
    let l = load("sphere_be.mha", 0);
    let [nx, ny, nz] = l.volume.dims();
    assert_eq!(
        header_values(&data("sphere_be.mha")),
        Some((nx * ny * nz) as u64)
    );
    for bad in ["bad_magic.nrrd", "no_such_file.nii"] {
        assert_eq!(header_values(&data(bad)), None, "{bad}");
    }
}

#[test]
fn data_files_that_are_not_regular_files_are_refused_without_reading() {
    // A header may name any path: a device that never ends, a pipe that waits for a writer.
    let dir = crate::util::Dir::new("formats-devices");
    let fifo = dir.join("pipe.raw");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo with a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    for (name, target) in [
        ("zero.mhd", "/dev/zero"),
        ("pipe.mhd", fifo.to_str().unwrap()),
    ] {
        for compressed in ["False", "True"] {
            let p = dir.join(name);
            std::fs::write(
                &p,
                format!(
                    "ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nCompressedData = {compressed}\nElementDataFile = {target}\n"
                ),
            )
            .unwrap();
            let t = std::time::Instant::now();
            let e = read_volume(&p, &LoadParams::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains("not a regular file") && e.contains(name), "{e}");
            assert!(t.elapsed().as_secs_f64() < 2.0);
        }
    }
    let p = dir.join("zero.nhdr");
    std::fs::write(
        &p,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\ndata file: /dev/zero\n",
    )
    .unwrap();
    let e = read_volume(&p, &LoadParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a regular file"), "{e}");
}
