//! Time per peer denoiser (defaults) on a noisy 100,000-face torus.
//!
//! Run: `cargo bench --bench peers` (one sample per method: several methods take seconds).

use medsurf::TriMesh;
use medsurf::compare;
use medsurf::mesh::noise::{NoiseParams, add_noise};
use medsurf::mesh::shapes;
use std::collections::BTreeMap;
use std::sync::OnceLock;

fn main() {
    divan::main();
}

/// 250 x 200 x 2 = 100,000 faces, 50,000 vertices, noise 0.2 mean edge lengths.
fn input() -> &'static TriMesh {
    static M: OnceLock<TriMesh> = OnceLock::new();
    M.get_or_init(|| {
        let clean = shapes::torus(1.0, 0.4, 250, 200);
        add_noise(
            &clean,
            &NoiseParams {
                sigma: 0.2,
                seed: 1,
                ..Default::default()
            },
        )
        .expect("noise")
    })
}

const METHODS: &[&str] = &[
    "laplacian",
    "taubin",
    "hc-laplacian",
    "fleishman",
    "jones",
    "sun",
    "bilateral-normal",
    "guided",
    "l0",
];

#[divan::bench(args = METHODS, sample_count = 1, sample_size = 1)]
fn method(bencher: divan::Bencher, name: &str) {
    let none = BTreeMap::new();
    bencher
        .with_inputs(|| input().clone())
        .bench_local_values(|mut m| {
            compare::run(name, &mut m, &none).expect("run");
            m
        });
}
