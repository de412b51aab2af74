//! The adaptive-patch QPs (thesis eq. 4-17): assembly + solve of every face of a noisy
//! icosphere(5) (20,480 faces, noise 0.1 mean edge lengths) on ONE thread, for max-vars 20
//! (max-distance 2, as Table 7.17) and 40 / 100 (max-distance 5, as Table 7.19); divide the
//! time by 20,480 for the cost of one QP. Parameters: the thesis-dragon preset.
//! Run: `cargo bench --bench qp`.

use divan::Bencher;
use medsurf::TriMesh;
use medsurf::denoise::patches::{self, FaceData, Neighborhoods};
use medsurf::denoise::{DenoiseParams, Preset};
use medsurf::mesh::noise::{NoiseParams, add_noise};
use medsurf::mesh::{self, Topology};
use nalgebra::{Point3, Vector3};
use std::sync::LazyLock;

struct Fixture {
    areas: Vec<f64>,
    centroids: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    neighbors: Vec<[u32; 3]>,
    edge_lengths: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
    topo: Topology,
}

static FIX: LazyLock<Fixture> = LazyLock::new(|| {
    let clean = mesh::shapes::icosphere(5, 1.0);
    let mut m: TriMesh = add_noise(
        &clean,
        &NoiseParams {
            sigma: 0.1,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let mel = mesh::mean_edge_length(&m);
    m.scale(1.0 / mel);
    let topo = Topology::build(&m);
    Fixture {
        areas: mesh::face_areas(&m),
        centroids: mesh::face_centroids(&m),
        normals: mesh::face_normals(&m),
        edge_lengths: (0..m.n_faces())
            .map(|f| {
                let t = m.triangle(f);
                [
                    (t[1] - t[0]).norm(),
                    (t[2] - t[1]).norm(),
                    (t[0] - t[2]).norm(),
                ]
            })
            .collect(),
        neighbors: topo.face_neighbors.clone(),
        faces: m.faces().to_vec(),
        topo,
    }
});

fn neighborhoods(max_vars: usize) -> Neighborhoods {
    let f = &*FIX;
    let md = if max_vars <= 20 { 2.0 } else { 5.0 };
    let adj = patches::FaceAdjacency::new(&f.faces, &f.topo);
    patches::build_neighborhoods(&adj, &f.centroids, md, max_vars, 10)
}

fn main() {
    divan::main();
}

#[divan::bench(args = [20, 40, 100], sample_count = 5, sample_size = 1)]
fn qps_20480_one_thread(b: Bencher, max_vars: usize) {
    let f = &*FIX;
    let mut nb = neighborhoods(max_vars);
    let data = FaceData {
        areas: &f.areas,
        centroids: &f.centroids,
        normals: &f.normals,
        face_neighbors: &f.neighbors,
        edge_lengths: &f.edge_lengths,
    };
    let params = DenoiseParams::from_preset(Preset::ThesisDragon).patches;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    // Each run solves from the initial point: memberships left by the previous run are no
    // start (only `NeighborhoodSearch::rebuild` makes one).
    b.bench_local(|| {
        pool.install(|| patches::solve_patches(&data, &mut nb, &params, 1, false, &|_| {}).unwrap())
    });
}

#[divan::bench(args = [20, 100], sample_count = 5, sample_size = 1)]
fn neighborhoods_20480(b: Bencher, max_vars: usize) {
    b.bench(|| neighborhoods(max_vars));
}
