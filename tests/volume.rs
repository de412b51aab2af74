//! NIfTI loading (world affines, NIfTI-2, 4D frames, corrupt input), segmentation, the NIfTI
//! writer and the phantoms.

use crate::util::{Dir, repo_path};
use medsurf::volume::nifti::{AffineSource, ByteOrder, LoadParams, NiftiError, XformChoice};
use medsurf::volume::threshold::{ThresholdParams, segment};
use medsurf::volume::{intensity_range, load_nifti};
use nalgebra::Matrix4;
use std::io::{Read, Write};

fn vol_path(name: &str) -> std::path::PathBuf {
    repo_path(&format!("tests/data/volumes/{name}"))
}

fn load(name: &str) -> medsurf::volume::LoadedVolume {
    load_nifti(&vol_path(name), &LoadParams::default()).unwrap()
}

fn gunzip(path: &std::path::Path) -> Vec<u8> {
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap())
        .read_to_end(&mut out)
        .unwrap();
    out
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn assert_affine(got: &Matrix4<f64>, rows: [[f64; 4]; 3], tol: f64) {
    for i in 0..3 {
        for j in 0..4 {
            assert!(
                (got[(i, j)] - rows[i][j]).abs() <= tol,
                "affine[{i}][{j}] = {} expected {} (tol {tol})\n{got}",
                got[(i, j)],
                rows[i][j]
            );
        }
    }
    assert_eq!(
        got.row(3).iter().copied().collect::<Vec<_>>(),
        [0.0, 0.0, 0.0, 1.0]
    );
}

fn sum(v: &medsurf::volume::Volume<f32>) -> f64 {
    v.data().iter().map(|&x| x as f64).sum()
}

/// Patches little-endian NIfTI-1 header bytes.
fn put_i16(b: &mut [u8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_f32(b: &mut [u8], at: usize, v: f32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn anatomical_big_endian_las() {
    let l = load("anatomical.nii");
    assert_eq!(l.header.version, 1);
    assert_eq!(l.header.byte_order, ByteOrder::Big);
    assert!(!l.header.gzip);
    assert_eq!(l.volume.dims(), [33, 41, 25]);
    assert_eq!(l.affine_source, AffineSource::Sform);
    assert_affine(
        l.volume.voxel_to_world(),
        [
            [-2.0, 0.0, 0.0, 32.0],
            [0.0, 2.0, 0.0, -40.0],
            [0.0, 0.0, 2.0, -16.0],
        ],
        1e-6,
    );
    // raw int16 sum, min and max computed independently from the big-endian bytes
    assert_eq!(sum(&l.volume), 284_166_082.0);
    assert_eq!(intensity_range(&l.volume), Some((-610.0, 30393.0)));
    assert_eq!(l.header.datatype_name, "int16");
    // the qform (quaternion with qfac -1) gives the same affine
    let q = load_nifti(
        &vol_path("anatomical.nii"),
        &LoadParams {
            xform: XformChoice::Qform,
            frame: 0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(q.affine_source, AffineSource::Qform);
    assert_affine(
        q.volume.voxel_to_world(),
        [
            [-2.0, 0.0, 0.0, 32.0],
            [0.0, 2.0, 0.0, -40.0],
            [0.0, 0.0, 2.0, -16.0],
        ],
        1e-6,
    );
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
}

#[test]
fn nifti2_frames() {
    let f0 = load("example_nifti2.nii.gz");
    assert_eq!(f0.header.version, 2);
    assert!(f0.header.gzip);
    assert_eq!(f0.header.frames, 2);
    assert_eq!(f0.header.dims, vec![32, 20, 12, 2]);
    assert_eq!(f0.volume.dims(), [32, 20, 12]);
    assert_eq!(f0.affine_source, AffineSource::Sform);
    let rows = [
        [-2.0, 0.0, 0.0, 117.8551025390625],
        [
            0.0,
            1.9737114906311035,
            -0.35552823543548584,
            -35.72294235229492,
        ],
        [
            0.0,
            0.3232076168060303,
            2.171081781387329,
            -7.248798370361328,
        ],
    ];
    assert_affine(f0.volume.voxel_to_world(), rows, 1e-12);
    // sums of the int16 frames computed independently from the raw bytes
    assert_eq!(sum(&f0.volume), 3_461_748.0);
    let f1 = load_nifti(
        &vol_path("example_nifti2.nii.gz"),
        &LoadParams {
            frame: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(sum(&f1.volume), 3_465_054.0);
    assert_eq!(*f1.volume.get(1, 2, 3), 382.0);
    // qform (quaternion, qfac -1) agrees with the sform
    let q = load_nifti(
        &vol_path("example_nifti2.nii.gz"),
        &LoadParams {
            xform: XformChoice::Qform,
            frame: 0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_affine(q.volume.voxel_to_world(), rows, 1e-5);
    let err = load_nifti(
        &vol_path("example_nifti2.nii.gz"),
        &LoadParams {
            frame: 2,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, NiftiError::FrameOutOfRange { frames: 2, .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("frame 2") && msg.contains("2 frame(s)"),
        "{msg}"
    );
    assert!(msg.contains("example_nifti2.nii.gz"), "{msg}");
}

#[test]
fn standard_and_aniso() {
    let s = load("standard.nii.gz");
    assert_eq!(s.volume.dims(), [4, 5, 7]);
    assert_eq!(s.affine_source, AffineSource::Sform);
    assert_affine(
        s.volume.voxel_to_world(),
        [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 3.0, 0.0, 0.0],
            [0.0, 0.0, 2.0, 0.0],
        ],
        0.0,
    );
    let seg = segment(
        &s.volume,
        &ThresholdParams {
            lower: Some(127.5),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(seg.voxels, 30);
    // forcing the qform of a file whose qform_code is 0 is an error
    let err = load_nifti(
        &vol_path("standard.nii.gz"),
        &LoadParams {
            xform: XformChoice::Qform,
            frame: 0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(
        err,
        NiftiError::XformUnavailable { which: "qform", .. }
    ));

    // aniso_vox: the oblique affine of /work/shared/data/SOURCES.md (3 decimals there)
    let a = load("aniso_vox.nii.gz");
    assert_eq!(a.volume.dims(), [58, 58, 24]);
    let rows = [
        [-4.0, 0.0, -0.052, 118.76],
        [0.024, -3.256, -2.903, 132.20],
        [-0.034, -2.323, 4.07, 22.82],
    ];
    assert_affine(a.volume.voxel_to_world(), rows, 6e-3);
    assert!((a.volume.voxel_volume() - 80.0).abs() < 0.1);
    let q = load_nifti(
        &vol_path("aniso_vox.nii.gz"),
        &LoadParams {
            xform: XformChoice::Qform,
            frame: 0,
            ..Default::default()
        },
    )
    .unwrap();
    let d = (q.volume.voxel_to_world() - a.volume.voxel_to_world())
        .abs()
        .max();
    assert!(d < 1e-3, "qform and sform differ by {d}");
}

#[test]
fn mni_sform_only_and_counts() {
    let l = load_nifti(
        &repo_path("samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"),
        &LoadParams::default(),
    )
    .unwrap();
    assert_eq!(l.volume.dims(), [197, 233, 189]);
    assert_eq!(l.header.qform_code, 0);
    assert_eq!(l.header.sform_code, 2);
    assert_eq!(l.affine_source, AffineSource::Sform);
    assert_affine(
        l.volume.voxel_to_world(),
        [
            [1.0, 0.0, 0.0, -98.0],
            [0.0, 1.0, 0.0, -134.0],
            [0.0, 0.0, 1.0, -72.0],
        ],
        0.0,
    );
    let nonzero = l.volume.data().iter().filter(|&&v| v > 0.0).count();
    assert_eq!(nonzero, 1_886_539);
    let seg = segment(
        &l.volume,
        &ThresholdParams {
            lower: Some(0.5),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(seg.voxels, 1_886_539);
    let seg2 = segment(
        &l.volume,
        &ThresholdParams {
            lower: Some(20.0),
            largest_component: true,
            fill_holes: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        seg2.voxels > 1_500_000 && seg2.voxels <= 2_000_000,
        "{}",
        seg2.voxels
    );
    let otsu = segment(
        &l.volume,
        &ThresholdParams {
            otsu: true,
            ..Default::default()
        },
    )
    .unwrap();
    let (t, _) = otsu.threshold_used;
    assert!(t > 5.0 && t < 200.0, "otsu {t}");
}

#[test]
fn corrupt_and_foreign_input() {
    let dir = Dir::new("volume-corrupt");
    let anat = std::fs::read(vol_path("anatomical.nii")).unwrap();
    // truncated plain file: data cut
    let p = dir.join("cut.nii");
    std::fs::write(&p, &anat[..60_000]).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        matches!(
            err,
            NiftiError::Truncated {
                expected: 68_002,
                found: 60_000,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("cut.nii"));
    // truncated inside the header
    std::fs::write(&p, &anat[..200]).unwrap();
    assert!(matches!(
        load_nifti(&p, &LoadParams::default()).unwrap_err(),
        NiftiError::Truncated { .. }
    ));
    // truncated gzip stream (named .nii: compression detected from the content)
    let gz = gzip(&anat);
    let p = dir.join("cutgz.nii");
    std::fs::write(&p, &gz[..gz.len() / 2]).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        matches!(
            err,
            NiftiError::Truncated { .. } | NiftiError::NotNifti { .. }
        ),
        "{err}"
    );
    // a complete gzip named .nii loads
    std::fs::write(&p, &gz).unwrap();
    let l = load_nifti(&p, &LoadParams::default()).unwrap();
    assert!(l.header.gzip);
    assert_eq!(sum(&l.volume), 284_166_082.0);
    // an uncompressed file named .nii.gz loads too
    let p = dir.join("plain.nii.gz");
    std::fs::write(&p, &anat).unwrap();
    assert_eq!(
        sum(&load_nifti(&p, &LoadParams::default()).unwrap().volume),
        284_166_082.0
    );
    // a text file
    let p = dir.join("notes.nii");
    std::fs::write(&p, "this is not an image\n".repeat(30)).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(matches!(err, NiftiError::NotNifti { .. }), "{err}");
    assert!(err.to_string().contains("not a NIfTI file"));
    // empty file, missing file
    std::fs::write(&p, b"").unwrap();
    assert!(matches!(
        load_nifti(&p, &LoadParams::default()).unwrap_err(),
        NiftiError::NotNifti { .. }
    ));
    assert!(matches!(
        load_nifti(&dir.join("missing.nii"), &LoadParams::default()).unwrap_err(),
        NiftiError::Io { .. }
    ));
}

#[test]
fn header_field_checks() {
    let dir = Dir::new("volume-header");
    let std_bytes = gunzip(&vol_path("standard.nii.gz"));
    let try_patch = |name: &str, f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = std_bytes.clone();
        f(&mut b);
        let p = dir.join(name);
        std::fs::write(&p, gzip(&b)).unwrap();
        load_nifti(&p, &LoadParams::default())
    };
    // dims 0 and negative
    let e = try_patch("d0.nii.gz", &|b| put_i16(b, 42, 0)).unwrap_err();
    assert!(matches!(e, NiftiError::BadHeader { .. }), "{e}");
    let e = try_patch("dneg.nii.gz", &|b| put_i16(b, 44, -5)).unwrap_err();
    assert!(e.to_string().contains("dim[2] = -5"), "{e}");
    // absurd dims with little data: an error, not a huge allocation
    let e = try_patch("huge.nii.gz", &|b| {
        put_i16(b, 42, 32767);
        put_i16(b, 44, 32767);
        put_i16(b, 46, 1);
    })
    .unwrap_err();
    assert!(matches!(e, NiftiError::Truncated { .. }), "{e}");
    let e = try_patch("huge2.nii.gz", &|b| {
        put_i16(b, 42, 32767);
        put_i16(b, 44, 32767);
        put_i16(b, 46, 32767);
    })
    .unwrap_err();
    assert!(e.to_string().contains("exceed the limit"), "{e}");
    // unsupported datatype
    let e = try_patch("cplx.nii.gz", &|b| put_i16(b, 70, 32)).unwrap_err();
    assert!(e.to_string().contains("complex64"), "{e}");
    let e = try_patch("rgb.nii.gz", &|b| put_i16(b, 70, 128)).unwrap_err();
    assert!(e.to_string().contains("rgb24"), "{e}");
    // scaling: slope 2, inter 1 -> 255 becomes 511; slope 0 and NaN mean no scaling
    let l = try_patch("scl.nii.gz", &|b| {
        put_f32(b, 112, 2.0);
        put_f32(b, 116, 1.0);
    })
    .unwrap();
    assert_eq!(intensity_range(&l.volume), Some((1.0, 511.0)));
    for (name, slope) in [("s0.nii.gz", 0.0f32), ("snan.nii.gz", f32::NAN)] {
        let l = try_patch(name, &|b| {
            put_f32(b, 112, slope);
            put_f32(b, 116, 7.0);
        })
        .unwrap();
        assert_eq!(intensity_range(&l.volume), Some((0.0, 255.0)), "{name}");
    }
    // units: metres -> x1000
    let l = try_patch("m.nii.gz", &|b| b[123] = 1).unwrap();
    assert_eq!(l.volume.voxel_to_world()[(1, 1)], 3000.0);
    assert_eq!(l.header.spatial_unit, "meter");
    // a header extension between header and data (vox_offset 368)
    let l = try_patch("ext.nii.gz", &|b| {
        b[348] = 1;
        let mut ext = Vec::new();
        ext.extend_from_slice(&16i32.to_le_bytes());
        ext.extend_from_slice(&6i32.to_le_bytes());
        ext.extend_from_slice(b"comment\0");
        b.splice(352..352, ext);
        put_f32(b, 108, 368.0);
    })
    .unwrap();
    assert_eq!(l.header.extensions, 1);
    assert_eq!(l.header.vox_offset, 368);
    let base = load("standard.nii.gz");
    assert_eq!(l.volume.data(), base.volume.data());
    // neither sform nor qform: pixdim diagonal with a warning
    let l = try_patch("noxf.nii.gz", &|b| put_i16(b, 254, 0)).unwrap();
    assert_eq!(l.affine_source, AffineSource::Pixdim);
    assert_affine(
        l.volume.voxel_to_world(),
        [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 3.0, 0.0, 0.0],
            [0.0, 0.0, 2.0, 0.0],
        ],
        0.0,
    );
    assert!(l.warnings.iter().any(|w| w.contains("no orientation")));
    // forcing the sform when sform_code is 0
    let p = dir.join("noxf.nii.gz");
    let e = load_nifti(
        &p,
        &LoadParams {
            xform: XformChoice::Sform,
            frame: 0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("sform_code is 0"), "{e}");
    // a header + image pair header
    let e = try_patch("pair.nii.gz", &|b| b[344..348].copy_from_slice(b"ni1\0")).unwrap_err();
    assert!(matches!(e, NiftiError::PairNotSupported { .. }), "{e}");
    // a NIfTI-1 header with another magic names it
    let e = try_patch("magic.nii.gz", &|b| b[344..348].copy_from_slice(b"n+2\0")).unwrap_err();
    assert!(matches!(e, NiftiError::NotNifti { .. }), "{e}");
    assert!(e.to_string().contains(r#"bad magic "n+2\0""#), "{e}");
    // dim[0] written big-endian in a little-endian header (sizeof_hdr): the byte orders differ
    let e = try_patch("order.nii.gz", &|b| {
        b[40..42].copy_from_slice(&3i16.to_be_bytes())
    })
    .unwrap_err();
    assert!(matches!(e, NiftiError::BadHeader { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("sizeof_hdr says little-endian, dim[0] says big-endian"),
        "{e}"
    );
}

#[test]
fn qform_only_with_qfac_zero() {
    // anatomical.nii (big-endian) with sform_code 0 and pixdim[0] = 0: the qform is used, and
    // qfac 0 is read as +1, so the k axis is no longer flipped: diag(-2, 2, -2).
    let dir = Dir::new("volume-qform");
    let mut b = std::fs::read(vol_path("anatomical.nii")).unwrap();
    b[254..256].copy_from_slice(&0i16.to_be_bytes());
    b[76..80].copy_from_slice(&0f32.to_be_bytes());
    let p = dir.join("qonly.nii");
    std::fs::write(&p, &b).unwrap();
    let l = load_nifti(&p, &LoadParams::default()).unwrap();
    assert_eq!(l.affine_source, AffineSource::Qform);
    assert_eq!(l.header.qfac, 0.0);
    assert!(
        l.warnings.iter().any(|w| w.contains("qfac")),
        "{:?}",
        l.warnings
    );
    assert_affine(
        l.volume.voxel_to_world(),
        [
            [-2.0, 0.0, 0.0, 32.0],
            [0.0, 2.0, 0.0, -40.0],
            [0.0, 0.0, -2.0, -16.0],
        ],
        1e-6,
    );
    // with pixdim[0] = -1 restored it is the LAS affine again
    b[76..80].copy_from_slice(&(-1f32).to_be_bytes());
    std::fs::write(&p, &b).unwrap();
    let l = load_nifti(&p, &LoadParams::default()).unwrap();
    assert_eq!(l.affine_source, AffineSource::Qform);
    assert_eq!(l.volume.voxel_to_world()[(2, 2)], 2.0);
}

#[test]
fn load_params_yaml() {
    let p: LoadParams = serde_saphyr::from_str("xform: qform\nframe: 1\n").unwrap();
    assert_eq!(
        p,
        LoadParams {
            xform: XformChoice::Qform,
            frame: 1,
            ..Default::default()
        }
    );
    let p: LoadParams = serde_saphyr::from_str("{}").unwrap();
    assert_eq!(p, LoadParams::default());
    assert!(serde_saphyr::from_str::<LoadParams>("xform: best\n").is_err());
    assert!(serde_saphyr::from_str::<LoadParams>("frames: 1\n").is_err());
    let t: ThresholdParams =
        serde_saphyr::from_str("lower: 20\nlargest_component: true\n").unwrap();
    assert_eq!(t.lower, Some(20.0));
    assert!(t.largest_component && !t.fill_holes);
    assert!(serde_saphyr::from_str::<ThresholdParams>("low: 20\n").is_err());
}

mod writer {
    use super::*;
    use medsurf::volume::nifti_write::{WriteOptions, affine_to_qform, write_nifti};
    use medsurf::volume::{Mask, Volume};

    fn ramp<T>(dims: [usize; 3], f: impl Fn(usize) -> T, m: Matrix4<f64>) -> Volume<T> {
        let n = dims[0] * dims[1] * dims[2];
        Volume::new(dims, (0..n).map(f).collect(), m).unwrap()
    }

    fn rows(m: &Matrix4<f64>) -> [[f64; 4]; 3] {
        [0, 1, 2].map(|i| [0, 1, 2, 3].map(|j| m[(i, j)]))
    }

    #[test]
    fn round_trip_types_orders_and_compression() {
        let dir = Dir::new("volume-write");
        let a = load("aniso_vox.nii.gz");
        let m = *a.volume.voxel_to_world();
        let dims = [7, 5, 3];
        let u8v = ramp(dims, |i| (i * 7 % 256) as u8, m);
        let i16v = ramp(dims, |i| i as i16 * -37, m);
        let f32v = ramp(dims, |i| i as f32 * 0.25 - 3.0, m);
        for (name, big) in [
            ("a.nii", false),
            ("b.nii.gz", false),
            ("c.nii", true),
            ("d.NII.GZ", true),
        ] {
            let opts = WriteOptions {
                big_endian: big,
                ..Default::default()
            };
            for (k, expect) in [0usize, 1, 2].into_iter().zip([
                u8v.data().iter().map(|&x| x as f32).collect::<Vec<_>>(),
                i16v.data().iter().map(|&x| x as f32).collect(),
                f32v.data().to_vec(),
            ]) {
                let p = dir.join(&format!("{k}{name}"));
                match k {
                    0 => write_nifti(&p, &u8v, &opts).unwrap(),
                    1 => write_nifti(&p, &i16v, &opts).unwrap(),
                    _ => write_nifti(&p, &f32v, &opts).unwrap(),
                }
                let raw = std::fs::read(&p).unwrap();
                assert_eq!(
                    raw[..2] == [0x1f, 0x8b],
                    name.to_lowercase().ends_with(".gz")
                );
                let l = load_nifti(&p, &LoadParams::default()).unwrap();
                assert_eq!(
                    l.header.byte_order,
                    if big {
                        ByteOrder::Big
                    } else {
                        ByteOrder::Little
                    }
                );
                assert_eq!(l.header.datatype_name, ["uint8", "int16", "float32"][k]);
                assert_eq!(l.volume.dims(), dims);
                assert_eq!(l.volume.data(), &expect[..], "{name} {k}");
                assert_eq!(l.affine_source, AffineSource::Sform);
                assert_affine(l.volume.voxel_to_world(), rows(&m), 1e-4);
                // the qform written from the oblique LPS affine reproduces it
                let q = load_nifti(
                    &p,
                    &LoadParams {
                        xform: XformChoice::Qform,
                        frame: 0,
                        ..Default::default()
                    },
                )
                .unwrap();
                assert_affine(q.volume.voxel_to_world(), rows(&m), 2e-3);
            }
        }
        // same input, same bytes
        let p1 = dir.join("same1.nii.gz");
        let p2 = dir.join("same2.nii.gz");
        write_nifti(&p1, &f32v, &WriteOptions::default()).unwrap();
        write_nifti(&p2, &f32v, &WriteOptions::default()).unwrap();
        assert_eq!(std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
    }

    #[test]
    fn mirrored_mask_and_sheared_affine() {
        let dir = Dir::new("volume-write-las");
        // the same mask stored with a RAS and a mirrored (LAS) affine: qfac -1 is not needed
        // for an x flip, the quaternion absorbs it; the loaded affines equal what was written.
        let ras = Matrix4::new(
            2.0, 0.0, 0.0, -10.0, 0.0, 2.0, 0.0, 4.0, 0.0, 0.0, 3.0, 1.0, 0.0, 0.0, 0.0, 1.0,
        );
        let mut las = ras;
        las[(0, 0)] = -2.0;
        las[(0, 3)] = 10.0;
        let mask: Mask = ramp([4, 4, 4], |i| (i % 3 == 0) as u8, las);
        let p = dir.join("las.nii.gz");
        write_nifti(&p, &mask, &WriteOptions::default()).unwrap();
        let q = affine_to_qform(&las).unwrap();
        assert_eq!(q.qfac, -1.0);
        for xform in [XformChoice::Sform, XformChoice::Qform] {
            let l = load_nifti(
                &p,
                &LoadParams {
                    xform,
                    frame: 0,
                    ..Default::default()
                },
            )
            .unwrap();
            assert_affine(l.volume.voxel_to_world(), rows(&las), 1e-6);
            assert_eq!(
                l.volume.data(),
                &mask.data().iter().map(|&x| x as f32).collect::<Vec<_>>()[..]
            );
        }
        // a sheared affine: sform kept, qform_code 0
        let mut sh = ras;
        sh[(0, 1)] = 0.5;
        let v = ramp([3, 3, 3], |i| i as f32, sh);
        let p = dir.join("shear.nii");
        write_nifti(&p, &v, &WriteOptions::default()).unwrap();
        let l = load_nifti(&p, &LoadParams::default()).unwrap();
        assert_eq!(l.header.qform_code, 0);
        assert_affine(l.volume.voxel_to_world(), rows(&sh), 1e-6);
        let e = load_nifti(
            &p,
            &LoadParams {
                xform: XformChoice::Qform,
                frame: 0,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, NiftiError::XformUnavailable { .. }));
    }

    #[test]
    fn nonfinite_voxels_are_counted_and_background() {
        let dir = Dir::new("volume-nan");
        let v = ramp(
            [4, 4, 4],
            |i| match i {
                3 => f32::NAN,
                9 => f32::INFINITY,
                10 => f32::NEG_INFINITY,
                _ => i as f32,
            },
            Matrix4::identity(),
        );
        let p = dir.join("nan.nii");
        write_nifti(&p, &v, &WriteOptions::default()).unwrap();
        let l = load_nifti(&p, &LoadParams::default()).unwrap();
        assert_eq!(l.nonfinite_voxels, 3);
        assert!(l.warnings.iter().any(|w| w.contains("3 voxel")));
        assert_eq!(intensity_range(&l.volume), Some((0.0, 63.0)));
        let s = segment(
            &l.volume,
            &ThresholdParams {
                lower: Some(-1e30),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.voxels, 61);
        // all voxels NaN: no range, Otsu refuses, a threshold gives an empty mask
        let all_nan = ramp([2, 2, 2], |_| f32::NAN, Matrix4::identity());
        assert_eq!(intensity_range(&all_nan), None);
        assert!(
            segment(
                &all_nan,
                &ThresholdParams {
                    otsu: true,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}

mod phantoms {
    use super::*;
    use medsurf::mesh::{Topology, signed_volume};
    use medsurf::volume::Volume;
    use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
    use nalgebra::Point3;

    /// Trilinear interpolation at a fractional voxel position (clamped to the grid).
    fn trilinear(v: &Volume<f32>, p: Point3<f64>) -> f64 {
        let d = v.dims();
        let c = |x: f64, n: usize| x.clamp(0.0, (n - 1) as f64);
        let (x, y, z) = (c(p.x, d[0]), c(p.y, d[1]), c(p.z, d[2]));
        let (i, j, k) = (
            (x.floor() as usize).min(d[0] - 2),
            (y.floor() as usize).min(d[1] - 2),
            (z.floor() as usize).min(d[2] - 2),
        );
        let (fx, fy, fz) = (x - i as f64, y - j as f64, z - k as f64);
        let mut acc = 0.0;
        for (dk, wz) in [(0, 1.0 - fz), (1, fz)] {
            for (dj, wy) in [(0, 1.0 - fy), (1, fy)] {
                for (di, wx) in [(0, 1.0 - fx), (1, fx)] {
                    acc += wx * wy * wz * *v.get(i + di, j + dj, k + dk) as f64;
                }
            }
        }
        acc
    }

    fn params(shape: PhantomShape, dims: [usize; 3], spacing: [f64; 3]) -> PhantomParams {
        PhantomParams {
            shape,
            dims,
            spacing,
            ..Default::default()
        }
    }

    #[test]
    fn iso50_volume_and_truth_placement() {
        for shape in [
            PhantomShape::Sphere,
            PhantomShape::Ellipsoid,
            PhantomShape::Torus,
            PhantomShape::TwoSpheres,
        ] {
            for (dims, spacing) in [
                ([48, 48, 48], [1.0, 1.0, 1.0]),
                ([80, 60, 40], [0.75, 1.0, 1.5]),
            ] {
                let ph = phantom(&params(shape, dims, spacing)).unwrap();
                let v = &ph.volume;
                let inside = v.data().iter().filter(|&&x| x > 50.0).count();
                let vox_vol = inside as f64 * v.voxel_volume();
                let rel = (vox_vol - ph.analytic_volume).abs() / ph.analytic_volume;
                assert!(
                    rel < 0.03,
                    "{shape} {dims:?}: voxels {vox_vol} analytic {} ({rel})",
                    ph.analytic_volume
                );
                // the truth mesh: closed, outward, with the analytic volume
                let topo = Topology::build(&ph.truth).validate(&ph.truth);
                assert!(topo.is_watertight(), "{shape}");
                let mv = signed_volume(&ph.truth);
                assert!((mv - ph.analytic_volume).abs() / ph.analytic_volume < 0.005);
                // the truth lies on the iso-50 surface of the voxels (world -> voxel)
                let inv = v.voxel_to_world().try_inverse().unwrap();
                let mut worst = 0.0f64;
                for p in ph.truth.positions().iter().step_by(7) {
                    let ijk = inv.transform_point(p);
                    worst = worst.max((trilinear(v, ijk) - 50.0).abs());
                }
                // the ramp is 2 coarse voxels wide: 50 +- 10 is within a fifth of a voxel
                assert!(worst < 10.0, "{shape} {dims:?}: iso error {worst}");
            }
        }
        // centred on the origin: the grid centre maps to 0
        let ph = phantom(&params(PhantomShape::Sphere, [20, 30, 40], [1.0, 2.0, 0.5])).unwrap();
        let c = ph.volume.voxel_to_world_point(Point3::new(9.5, 14.5, 19.5));
        assert!(c.coords.norm() < 1e-12);
        assert_eq!(*ph.volume.get(10, 15, 20), 100.0);
        assert_eq!(*ph.volume.get(0, 0, 0), 0.0);
    }

    #[test]
    fn speckle_blur_and_determinism() {
        let p = PhantomParams {
            shape: PhantomShape::Sphere,
            dims: [40, 40, 40],
            spacing: [1.0; 3],
            speckle: 0.3,
            blur: 0.0,
            seed: 7,
        };
        let a = phantom(&p).unwrap();
        let clean = phantom(&PhantomParams { speckle: 0.0, ..p }).unwrap();
        let ratios: Vec<f64> = a
            .volume
            .data()
            .iter()
            .zip(clean.volume.data())
            .filter(|&(_, &c)| c == 100.0)
            .map(|(&n, _)| n as f64 / 100.0)
            .collect();
        let n = ratios.len() as f64;
        let mean = ratios.iter().sum::<f64>() / n;
        let sd = (ratios.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(ratios.len() > 5000);
        assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
        assert!((sd - 0.3).abs() < 0.02, "sd {sd}");
        // same seed, same bytes (through the writer); another seed differs
        let dir = Dir::new("volume-phantom");
        let pb = PhantomParams { blur: 1.2, ..p };
        let write = |params: &PhantomParams, name: &str| {
            let path = dir.join(name);
            let ph = phantom(params).unwrap();
            medsurf::volume::write_nifti(&path, &ph.volume, &Default::default()).unwrap();
            std::fs::read(path).unwrap()
        };
        let b1 = write(&pb, "1.nii.gz");
        let b2 = write(&pb, "2.nii.gz");
        assert_eq!(b1, b2);
        let b3 = write(&PhantomParams { seed: 8, ..pb }, "3.nii.gz");
        assert_ne!(b1, b3);
        // blur smooths the speckle: the interior spread drops
        let blurred = phantom(&pb).unwrap();
        let var = |v: &Volume<f32>| {
            let xs: Vec<f64> = v
                .data()
                .iter()
                .zip(clean.volume.data())
                .filter(|&(_, &c)| c == 100.0)
                .map(|(&x, _)| x as f64)
                .collect();
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64
        };
        assert!(var(&blurred.volume) < 0.3 * var(&a.volume));
        // invalid parameters
        for bad in [
            PhantomParams {
                dims: [8, 64, 64],
                ..p
            },
            PhantomParams {
                spacing: [1.0, 0.0, 1.0],
                ..p
            },
            PhantomParams { speckle: -0.1, ..p },
            PhantomParams {
                blur: f64::NAN,
                ..p
            },
        ] {
            assert!(phantom(&bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn phantom_cli() {
        let dir = Dir::new("volume-phantom-cli");
        let vol = dir.join("torus.nii.gz");
        let truth = dir.join("torus.ply");
        let out = crate::util::medsurf([
            "phantom",
            "--shape",
            "torus",
            "--dims",
            "40,40,20",
            "--spacing",
            "1,1,2",
            "--speckle",
            "0.1",
            "--seed",
            "3",
            "-o",
            vol.to_str().unwrap(),
            "--truth",
            truth.to_str().unwrap(),
        ]);
        crate::util::assert_exit(&out, 0);
        assert!(crate::util::stdout(&out).contains("analytic volume"));
        let l = load_nifti(&vol, &LoadParams::default()).unwrap();
        assert_eq!(l.volume.dims(), [40, 40, 20]);
        assert_eq!(l.header.datatype_name, "float32");
        assert!((l.volume.voxel_volume() - 2.0).abs() < 1e-9);
        let mesh = medsurf::mesh::io::read_mesh(&truth).unwrap();
        let topo = Topology::build(&mesh).validate(&mesh);
        assert!(topo.is_watertight());
        assert_eq!(topo.genus(), Some(1));
        // bad input: a clear message and exit code 1
        let out = crate::util::medsurf(["phantom", "--shape", "cube", "-o", vol.to_str().unwrap()]);
        assert_ne!(out.status.code(), Some(0));
        assert!(crate::util::stderr(&out).contains("two-spheres"));
        let out = crate::util::medsurf([
            "phantom",
            "--shape",
            "sphere",
            "--dims",
            "4,64,64",
            "-o",
            vol.to_str().unwrap(),
        ]);
        crate::util::assert_exit(&out, 1);
        assert!(crate::util::stderr(&out).contains("16..=1024"));
    }
}

// ---------------------------------------------------------------- untrusted input (issue 14)

#[test]
fn truncated_nii_gz_is_reported_as_truncated() {
    use medsurf::volume::nifti::GzipEnd;
    let dir = Dir::new("volume-gz-cut");
    let anat = std::fs::read(vol_path("anatomical.nii")).unwrap();
    let gz = gzip(&anat);
    // The compressed file cut in half: the stream breaks off.
    let p = dir.join("cut.nii.gz");
    std::fs::write(&p, &gz[..gz.len() / 2]).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    let NiftiError::Truncated {
        expected,
        found,
        gzip: Some(GzipEnd::Cut),
        ..
    } = err
    else {
        panic!("{err}");
    };
    assert_eq!(expected, 68_002);
    assert!(found > 348 && found < expected, "{found}");
    let m = err.to_string();
    assert!(
        m.contains("cut.nii.gz is truncated")
            && m.contains(&format!("breaks off after {found} decompressed bytes"))
            && m.contains("cut short"),
        "{m}"
    );
    // Format detection still sees a NIfTI header in the cut stream (any name).
    let q = dir.join("cut.dat");
    std::fs::write(&q, &gz[..gz.len() / 2]).unwrap();
    let e = medsurf::volume::read_volume(&q, &LoadParams::default()).unwrap_err();
    assert!(e.to_string().contains("is truncated"), "{e}");
    // A complete gzip stream of a short image: the exact count of what it holds.
    std::fs::write(&p, gzip(&anat[..50_000])).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        matches!(
            err,
            NiftiError::Truncated {
                expected: 68_002,
                found: 50_000,
                gzip: Some(GzipEnd::Complete),
                ..
            }
        ),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("holds only 50000 decompressed bytes"),
        "{err}"
    );
    // Inside the header.
    std::fs::write(&p, gzip(&anat[..200])).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        matches!(
            err,
            NiftiError::Truncated {
                expected: 348,
                found: 200,
                ..
            }
        ),
        "{err}"
    );
    // Only the gzip trailer (checksum and length) missing: the data is complete, the file is
    // still broken.
    std::fs::write(&p, &gz[..gz.len() - 8]).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        err.to_string().contains("cut short after the voxel data"),
        "{err}"
    );
    // A bit flip in the deflate data: corrupt, with where.
    let mut bad = gz.clone();
    bad[gz.len() / 3] ^= 0x55;
    std::fs::write(&p, &bad).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(
        err.to_string().contains("corrupt after") || err.to_string().contains("truncated"),
        "{err}"
    );
    // An uncompressed file keeps its plain message.
    let p = dir.join("cut.nii");
    std::fs::write(&p, &anat[..60_000]).unwrap();
    let err = load_nifti(&p, &LoadParams::default()).unwrap_err();
    assert!(err.to_string().contains("the file has only 60000"), "{err}");
}

/// `medsurf info` on a .nii.gz whose extension area (header to vox_offset) is 1 GiB of zeros
/// that compress to about 5 MB, with the process's address space capped at 768 MiB: the
/// reader streams past the area instead of holding it in memory.
#[test]
fn gzip_bomb_in_the_extension_area_is_not_read_into_memory() {
    use std::os::unix::process::CommandExt;
    let dir = Dir::new("volume-gz-bomb");
    let standard = gunzip(&vol_path("standard.nii.gz"));
    let mut head = standard[..348].to_vec();
    put_f32(&mut head, 108, (1u64 << 30) as f32);
    let chunk = 16usize << 20;
    let mut first = head.clone();
    first.resize(chunk, 0);
    let zeros = gzip(&vec![0u8; chunk]);
    let mut file = gzip(&first);
    for _ in 1..64 {
        file.extend_from_slice(&zeros);
    }
    file.extend_from_slice(&gzip(&standard[352..]));
    assert!(file.len() < 6 << 20, "{}", file.len());
    let p = dir.join("bomb.nii.gz");
    std::fs::write(&p, &file).unwrap();
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_medsurf"));
    cmd.args(["info", p.to_str().unwrap()])
        .env("RAYON_NUM_THREADS", "1")
        .env_remove("RUST_LOG");
    // SAFETY: only setrlimit, which is async-signal-safe, runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let cap = 768u64 << 20;
            let lim = libc::rlimit {
                rlim_cur: cap,
                rlim_max: cap,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{}",
        text,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("4 x 5 x 7"), "{text}");
}

#[test]
fn sform_and_qform_that_disagree_warn_and_both_are_recorded() {
    let dir = Dir::new("volume-xforms");
    // standard.nii.gz has only an sform (code 2, zooms 1 x 3 x 2, dims 4 x 5 x 7); give it a
    // qform (code 1) turned 45 degrees about z, offset (5, -3, 1).
    let mut b = gunzip(&vol_path("standard.nii.gz"));
    put_f32(&mut b, 76, 1.0); // qfac
    put_i16(&mut b, 252, 1);
    let s = (std::f64::consts::PI / 8.0).sin() as f32;
    for (k, v) in [0.0, 0.0, s, 5.0, -3.0, 1.0].into_iter().enumerate() {
        put_f32(&mut b, 256 + 4 * k, v);
    }
    let p = dir.join("two.nii.gz");
    std::fs::write(&p, gzip(&b)).unwrap();
    let l = load_nifti(&p, &LoadParams::default()).unwrap();
    assert_eq!(l.affine_source, AffineSource::Sform);
    let sform = l.header.sform.expect("sform recorded");
    let qform = l.header.qform.expect("qform recorded");
    // The qform, computed here: R_z(45 deg) diag(1, 3, 2) + offset.
    let (c, sn) = (
        std::f64::consts::FRAC_PI_4.cos(),
        std::f64::consts::FRAC_PI_4.sin(),
    );
    let want = [
        [c, -3.0 * sn, 0.0, 5.0],
        [sn, 3.0 * c, 0.0, -3.0],
        [0.0, 0.0, 2.0, 1.0],
    ];
    for i in 0..3 {
        for j in 0..4 {
            assert!((qform[i][j] - want[i][j]).abs() < 1e-6, "{qform:?}");
        }
    }
    assert_eq!(sform, medsurf_rows(l.volume.voxel_to_world()));
    // The largest corner distance, computed here from the two matrices.
    let mut worst: f64 = 0.0;
    for i in [0.0, 3.0] {
        for j in [0.0, 4.0] {
            for k in [0.0, 6.0] {
                let d: f64 = (0..3)
                    .map(|r| {
                        let a = sform[r][0] * i + sform[r][1] * j + sform[r][2] * k + sform[r][3];
                        let q = qform[r][0] * i + qform[r][1] * j + qform[r][2] * k + qform[r][3];
                        (a - q).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt();
                worst = worst.max(d);
            }
        }
    }
    let got = l.header.sform_qform_difference_mm.unwrap();
    assert!(
        (got - worst).abs() < 1e-9 && worst > 1.0,
        "{got} vs {worst}"
    );
    let w: Vec<&String> = l
        .warnings
        .iter()
        .filter(|w| w.contains("disagree"))
        .collect();
    assert_eq!(w.len(), 1, "{:?}", l.warnings);
    assert!(
        w[0].contains("uses the sform") && w[0].contains("3D Slicer") && w[0].contains("xform:"),
        "{}",
        w[0]
    );
    // Forcing the qform: the warning says which one is used.
    let q = load_nifti(
        &p,
        &LoadParams {
            xform: XformChoice::Qform,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        q.warnings.iter().any(|w| w.contains("uses the qform")),
        "{:?}",
        q.warnings
    );
    assert_eq!(medsurf_rows(q.volume.voxel_to_world()), qform);
    // Files whose two affines agree: recorded, no warning.
    for name in ["anatomical.nii", "aniso_vox.nii.gz"] {
        let l = load(name);
        assert!(l.header.sform.is_some() && l.header.qform.is_some());
        assert!(l.header.sform_qform_difference_mm.unwrap() < 1e-3);
        assert!(!l.warnings.iter().any(|w| w.contains("disagree")), "{name}");
    }
    // Only one of them set: nothing to compare.
    let l = load("standard.nii.gz");
    assert!(l.header.qform.is_none() && l.header.sform_qform_difference_mm.is_none());
}

fn medsurf_rows(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}
