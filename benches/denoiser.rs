//! The whole denoiser, repeating the thesis' timing tables on noisy tori (noise 0.1 mean edge
//! lengths along the normals; the thesis used decimated dragons, which we do not have):
//! - Table 7.17: 10 k .. 100 k faces, thesis-dragon preset (alpha 1, beta 1, gamma 0.2,
//!   delta 10; 2 external, 3 patch, 0 bilateral, 10 vertex; max-distance 2, max-vars 20);
//! - Table 7.19: 50 k faces, max-distance 5, max-vars 20 .. 100.
//!
//! Uses the ambient rayon pool (all cores). Run: `cargo bench --bench denoiser`.

use divan::Bencher;
use medsurf::TriMesh;
use medsurf::denoise::{DenoiseParams, Preset, denoise};
use medsurf::mesh::noise::{NoiseParams, add_noise};
use medsurf::mesh::shapes::torus;

fn noisy_torus(faces: usize) -> TriMesh {
    // torus(nu, nv) has 2 nu nv faces; nu = 2 nv.
    let nv = ((faces as f64 / 4.0).sqrt()).round() as usize;
    let clean = torus(1.0, 0.4, 2 * nv, nv);
    add_noise(
        &clean,
        &NoiseParams {
            sigma: 0.1,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap()
}

fn main() {
    divan::main();
}

/// Table 7.17 (thesis: 16.953, 48.03, 99.482, 139.197, 181.457 s).
#[divan::bench(args = [10_000, 25_000, 50_000, 75_000, 100_000], sample_count = 2, sample_size = 1)]
fn table_7_17_faces(b: Bencher, faces: usize) {
    let m = noisy_torus(faces);
    let mut params = DenoiseParams::from_preset(Preset::ThesisDragon);
    params.report_convexity = false;
    b.bench(|| {
        let mut x = m.clone();
        denoise(&mut x, &params).unwrap()
    });
}

/// Table 7.19 (thesis, 50 k faces: 125.418, 210.603, 339.913, 521.772, 839.643 s).
#[divan::bench(args = [20, 40, 60, 80, 100], sample_count = 2, sample_size = 1)]
fn table_7_19_max_vars(b: Bencher, max_vars: usize) {
    let m = noisy_torus(50_000);
    let mut params = DenoiseParams::from_preset(Preset::ThesisDragon);
    params.neighborhood.max_distance = 5.0;
    params.neighborhood.max_vars = max_vars;
    params.report_convexity = false;
    b.bench(|| {
        let mut x = m.clone();
        denoise(&mut x, &params).unwrap()
    });
}
