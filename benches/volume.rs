//! Volume stage timings: NIfTI loading, segmentation, phantoms, writing.
//! `cargo bench --bench volume`

use medsurf::volume::nifti::{LoadParams, load_nifti};
use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
use medsurf::volume::threshold::{ThresholdParams, segment};
use std::path::PathBuf;

fn main() {
    divan::main();
}

fn mni() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")
}

/// gunzip + decode of the MNI template (197 x 233 x 189 uint8, 1.6 MB gz).
#[divan::bench(sample_count = 10)]
fn load_mni_gz() -> usize {
    load_nifti(&mni(), &LoadParams::default())
        .unwrap()
        .volume
        .len()
}

/// Threshold 20 + largest component + fill holes on the MNI template (8.7 M voxels).
#[divan::bench(sample_count = 10)]
fn segment_mni(b: divan::Bencher) {
    let v = load_nifti(&mni(), &LoadParams::default()).unwrap().volume;
    let p = ThresholdParams {
        lower: Some(20.0),
        largest_component: true,
        fill_holes: true,
        ..Default::default()
    };
    b.bench(|| segment(&v, &p).unwrap().voxels);
}

/// Otsu threshold only on the MNI template.
#[divan::bench(sample_count = 10)]
fn otsu_mni(b: divan::Bencher) {
    let v = load_nifti(&mni(), &LoadParams::default()).unwrap().volume;
    let p = ThresholdParams {
        otsu: true,
        ..Default::default()
    };
    b.bench(|| segment(&v, &p).unwrap().voxels);
}

/// 128^3 sphere phantom with speckle 0.3 and blur 1 voxel.
#[divan::bench(sample_count = 5)]
fn phantom_128_speckle_blur() -> usize {
    phantom(&PhantomParams {
        shape: PhantomShape::Torus,
        dims: [128; 3],
        spacing: [1.0; 3],
        speckle: 0.3,
        blur: 1.0,
        seed: 1,
    })
    .unwrap()
    .volume
    .len()
}

/// Writing the MNI template as float32 .nii.gz (35 MB raw).
#[divan::bench(sample_count = 5)]
fn write_mni_f32_gz(b: divan::Bencher) {
    let v = load_nifti(&mni(), &LoadParams::default()).unwrap().volume;
    let dir = std::env::temp_dir().join(format!("medsurf-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("mni.nii.gz");
    b.bench(|| medsurf::volume::write_nifti(&out, &v, &Default::default()).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}
