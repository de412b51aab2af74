//! Marching cubes on the MNI T1 template (197 x 233 x 189, uint8) at level 20, scalar and mask
//! mode, 1 and 2 threads, and on a 2x trilinear upsampling of it (393 x 465 x 377).
//!
//! Run: `cargo bench --bench marching_cubes`. Compare with VTK: `python3 benches/vtk_flying_edges.py`.

use divan::Bencher;
use medsurf::surface::{McParams, marching_cubes_mask, marching_cubes_scalar};
use medsurf::volume::{Mask, Volume};
use nalgebra::Matrix4;
use std::sync::OnceLock;

const MNI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
);
const LEVEL: f32 = 20.0;

fn main() {
    divan::main();
}

/// The MNI template as `f32` with its sform, through medsurf's loader.
fn load(path: &str) -> Volume<f32> {
    let p = medsurf::volume::nifti::LoadParams::default();
    medsurf::volume::nifti::load_nifti(std::path::Path::new(path), &p)
        .expect("read the MNI sample")
        .volume
}

/// 2x trilinear upsampling (new voxel spacing half the old; `2n - 1` samples per axis).
fn upsample2(v: &Volume<f32>) -> Volume<f32> {
    let [nx, ny, nz] = v.dims();
    let (mx, my, mz) = (2 * nx - 1, 2 * ny - 1, 2 * nz - 1);
    let mut out = vec![0f32; mx * my * mz];
    let src = v.data();
    let at = |i: usize, j: usize, k: usize| src[i + nx * (j + ny * k)];
    for k in 0..mz {
        let (k0, k1) = (k / 2, k.div_ceil(2));
        for j in 0..my {
            let (j0, j1) = (j / 2, j.div_ceil(2));
            for i in 0..mx {
                let (i0, i1) = (i / 2, i.div_ceil(2));
                let mut s = 0.0;
                for kk in [k0, k1] {
                    for jj in [j0, j1] {
                        for ii in [i0, i1] {
                            s += at(ii, jj, kk);
                        }
                    }
                }
                out[i + mx * (j + my * k)] = s / 8.0;
            }
        }
    }
    let half = Matrix4::new_nonuniform_scaling(&nalgebra::Vector3::new(0.5, 0.5, 0.5));
    Volume::new([mx, my, mz], out, v.voxel_to_world() * half).expect("upsampled")
}

fn threshold(v: &Volume<f32>) -> Mask {
    v.with_data(v.data().iter().map(|&x| (x > LEVEL) as u8).collect())
        .expect("mask")
}

fn mni() -> &'static (Volume<f32>, Mask) {
    static V: OnceLock<(Volume<f32>, Mask)> = OnceLock::new();
    V.get_or_init(|| {
        let v = load(MNI);
        let m = threshold(&v);
        (v, m)
    })
}

fn mni2() -> &'static (Volume<f32>, Mask) {
    static V: OnceLock<(Volume<f32>, Mask)> = OnceLock::new();
    V.get_or_init(|| {
        let v = upsample2(&mni().0);
        let m = threshold(&v);
        (v, m)
    })
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

#[divan::bench(args = [1, 2], sample_count = 20)]
fn mni_scalar(b: Bencher, threads: usize) {
    let (v, _) = mni();
    let p = pool(threads);
    b.bench(|| p.install(|| marching_cubes_scalar(v, LEVEL, None, &McParams::default()).unwrap()));
}

#[divan::bench(args = [1, 2], sample_count = 20)]
fn mni_mask(b: Bencher, threads: usize) {
    let (_, m) = mni();
    let p = pool(threads);
    b.bench(|| p.install(|| marching_cubes_mask(m, &McParams::default()).unwrap()));
}

#[divan::bench(args = [1, 2], sample_count = 5)]
fn mni_upsampled2_scalar(b: Bencher, threads: usize) {
    let (v, _) = mni2();
    let p = pool(threads);
    b.bench(|| p.install(|| marching_cubes_scalar(v, LEVEL, None, &McParams::default()).unwrap()));
}

#[divan::bench(args = [1, 2], sample_count = 5)]
fn mni_upsampled2_mask(b: Bencher, threads: usize) {
    let (_, m) = mni2();
    let p = pool(threads);
    b.bench(|| p.install(|| marching_cubes_mask(m, &McParams::default()).unwrap()));
}
