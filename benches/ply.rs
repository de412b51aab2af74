//! PLY throughput: binary little-endian write (encode, and atomic file write) and read, on
//! icosphere(8) (655 k vertices, 1.3 M faces, ~33 MB with double positions).
//! Run: `cargo bench --bench ply`.

use divan::Bencher;
use divan::counter::BytesCount;
use medsurf::TriMesh;
use medsurf::mesh::io::{
    MeshFormat, PositionPrecision, WriteOptions, encode_ply, parse_mesh, read_mesh, write_mesh,
};
use medsurf::mesh::shapes::icosphere;
use std::path::Path;
use std::sync::LazyLock;

static MESH: LazyLock<TriMesh> = LazyLock::new(|| icosphere(8, 1.0));

fn opts(ascii: bool) -> WriteOptions {
    WriteOptions {
        ascii,
        ..Default::default()
    }
}

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 5, sample_size = 1)]
fn encode_binary(b: Bencher) {
    let m = &*MESH;
    let n = encode_ply(m, &opts(false)).len();
    b.counter(BytesCount::new(n))
        .bench(|| encode_ply(divan::black_box(m), &opts(false)));
}

#[divan::bench(sample_count = 5, sample_size = 1)]
fn write_binary_file(b: Bencher) {
    let m = &*MESH;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.ply");
    let n = encode_ply(m, &opts(false)).len();
    b.counter(BytesCount::new(n))
        .bench(|| write_mesh(&path, m, &opts(false)).unwrap());
}

#[divan::bench(sample_count = 5, sample_size = 1)]
fn read_binary_double(b: Bencher) {
    let bytes = encode_ply(&MESH, &opts(false));
    b.counter(BytesCount::new(bytes.len())).bench(|| {
        parse_mesh(
            divan::black_box(&bytes),
            MeshFormat::Ply,
            Path::new("m.ply"),
        )
        .unwrap()
    });
}

#[divan::bench(sample_count = 5, sample_size = 1)]
fn read_binary_float(b: Bencher) {
    let o = WriteOptions {
        precision: PositionPrecision::Float32,
        ..Default::default()
    };
    let bytes = encode_ply(&MESH, &o);
    b.counter(BytesCount::new(bytes.len())).bench(|| {
        parse_mesh(
            divan::black_box(&bytes),
            MeshFormat::Ply,
            Path::new("m.ply"),
        )
        .unwrap()
    });
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn read_binary_file(b: Bencher) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.ply");
    write_mesh(&path, &MESH, &opts(false)).unwrap();
    let n = std::fs::metadata(&path).unwrap().len() as usize;
    b.counter(BytesCount::new(n))
        .bench(|| read_mesh(&path).unwrap());
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn encode_ascii(b: Bencher) {
    let m = &*MESH;
    let n = encode_ply(m, &opts(true)).len();
    b.counter(BytesCount::new(n))
        .bench(|| encode_ply(divan::black_box(m), &opts(true)));
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn read_ascii(b: Bencher) {
    let bytes = encode_ply(&MESH, &opts(true));
    b.counter(BytesCount::new(bytes.len())).bench(|| {
        parse_mesh(
            divan::black_box(&bytes),
            MeshFormat::Ply,
            Path::new("m.ply"),
        )
        .unwrap()
    });
}
