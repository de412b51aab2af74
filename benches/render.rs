//! Render time of a 1.3 M-face mesh (icosphere level 8, 1,310,720 faces) at 1600 x 1200.
//!
//! Run: `cargo bench --bench render`. Each mode is one rasterisation plus one shading pass;
//! `sheet_3_modes` rasterises once and shades three panels.

use medsurf::TriMesh;
use medsurf::mesh::shapes;
use medsurf::render::{Mode, RenderOptions, render};
use std::sync::LazyLock;

static SPHERE: LazyLock<TriMesh> = LazyLock::new(|| shapes::icosphere(8, 1.0));

fn main() {
    divan::main();
}

fn opts(modes: &[Mode], supersample: u32) -> RenderOptions {
    RenderOptions {
        modes: modes.to_vec(),
        width: 1600,
        height: 1200,
        supersample,
        ..Default::default()
    }
}

#[divan::bench(args = [1, 2, 3], sample_count = 5)]
fn flat_1600x1200(bencher: divan::Bencher, supersample: u32) {
    let m = &*SPHERE;
    let o = opts(&[Mode::Flat], supersample);
    bencher.bench(|| render(&[m], &o).unwrap());
}

#[divan::bench(sample_count = 5)]
fn curvature_1600x1200_ss3(bencher: divan::Bencher) {
    let m = &*SPHERE;
    let o = opts(&[Mode::Curvature], 3);
    bencher.bench(|| render(&[m], &o).unwrap());
}

#[divan::bench(sample_count = 3)]
fn sheet_3_modes_1600x1200_ss3(bencher: divan::Bencher) {
    let m = &*SPHERE;
    let o = opts(&[Mode::Flat, Mode::Curvature, Mode::Normals], 3);
    bencher.bench(|| render(&[m], &o).unwrap());
}

#[divan::bench(sample_count = 3)]
fn encode_png_1600x1200(bencher: divan::Bencher) {
    let img = render(&[&*SPHERE], &opts(&[Mode::Flat], 3)).unwrap();
    bencher.bench(|| img.encode_png().unwrap());
}
