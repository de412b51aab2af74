//! `compare` (the nine metrics), the nearest-point searches and the exact self-intersection count
//! on a ~1.3 M-face pair: icosphere(8) against a noisy copy.
//! Run: `cargo bench --bench metrics`.

use divan::Bencher;
use medsurf::TriMesh;
use medsurf::mesh::noise::{NoiseParams, add_noise};
use medsurf::mesh::shapes::icosphere;
use medsurf::metrics::{compare, nearest_distances};
use std::sync::LazyLock;

static PAIR: LazyLock<(TriMesh, TriMesh)> = LazyLock::new(|| {
    let clean = icosphere(8, 100.0);
    let noisy = add_noise(
        &clean,
        &NoiseParams {
            sigma: 0.1,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    (clean, noisy)
});

fn main() {
    let (c, _) = &*PAIR;
    eprintln!(
        "pair: {} vertices, {} faces each",
        c.n_vertices(),
        c.n_faces()
    );
    divan::main();
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn compare_1m(b: Bencher) {
    let (clean, noisy) = &*PAIR;
    b.bench(|| compare(divan::black_box(noisy), divan::black_box(clean)).unwrap());
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn nearest_distances_1m(b: Bencher) {
    let (clean, noisy) = &*PAIR;
    b.bench(|| nearest_distances(divan::black_box(noisy.positions()), clean).unwrap());
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn build_bvh_1m(b: Bencher) {
    let (clean, _) = &*PAIR;
    b.bench(|| medsurf::metrics::NearestTriangle::new(divan::black_box(clean)).unwrap());
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn build_kdtree_1m(b: Bencher) {
    let (clean, _) = &*PAIR;
    b.bench(|| medsurf::metrics::NearestVertex::new(divan::black_box(clean.positions())).unwrap());
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn self_intersections_1m(b: Bencher) {
    let (_, noisy) = &*PAIR;
    b.bench(|| medsurf::mesh::intersect::self_intersections(divan::black_box(noisy)));
}
