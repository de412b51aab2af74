//! The peer denoisers (`medsurf::compare`) and `medsurf bench` / `medsurf denoise --method`.

use crate::util::{Dir, assert_exit, medsurf, stderr, stdout};
use medsurf::TriMesh;
use medsurf::compare::{self, CompareError, bench};
use medsurf::mesh::noise::{NoiseDirection, NoiseParams, add_noise};
use medsurf::mesh::{face_normals, shapes, signed_volume};
use std::collections::BTreeMap;

fn noisy(mesh: &TriMesh, sigma: f64, seed: u64) -> TriMesh {
    add_noise(
        mesh,
        &NoiseParams {
            sigma,
            direction: NoiseDirection::Normal,
            seed,
            impulsive: None,
        },
    )
    .unwrap()
}

/// Mean angle (degrees) between corresponding face normals, over the faces `keep` selects.
fn mean_angle(a: &TriMesh, b: &TriMesh, keep: impl Fn(usize) -> bool) -> f64 {
    let (na, nb) = (face_normals(a), face_normals(b));
    let (mut s, mut k) = (0.0, 0);
    for f in 0..a.n_faces() {
        if keep(f) {
            s += na[f].dot(&nb[f]).clamp(-1.0, 1.0).acos().to_degrees();
            k += 1;
        }
    }
    s / k as f64
}

fn run(name: &str, mesh: &mut TriMesh, kv: &[(&str, f64)]) {
    let o: BTreeMap<String, f64> = kv.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    compare::run(name, mesh, &o).unwrap_or_else(|e| panic!("{name}: {e}"));
}

#[test]
fn every_method_reduces_normal_error_of_noisy_sphere() {
    let clean = shapes::icosphere(3, 1.0);
    let input = noisy(&clean, 0.2, 7);
    let before = mean_angle(&input, &clean, |_| true);
    for m in compare::method_names() {
        let mut mesh = input.clone();
        run(m, &mut mesh, &[]);
        assert_eq!(mesh.faces(), clean.faces(), "{m} changed the connectivity");
        let after = mean_angle(&mesh, &clean, |_| true);
        assert!(
            after < 0.8 * before,
            "{m}: normal error {after} vs noisy {before}"
        );
    }
}

#[test]
fn every_method_reduces_normal_error_of_noisy_cube() {
    let clean = shapes::cube_grid(8, 1.0);
    let input = noisy(&clean, 0.2, 3);
    let before = mean_angle(&input, &clean, |_| true);
    for m in compare::method_names() {
        let mut mesh = input.clone();
        // Isotropic smoothing rounds the cube: a few gentle steps only.
        let kv: &[(&str, f64)] = match m {
            "laplacian" => &[("iterations", 2.0), ("lambda", 0.3)],
            "taubin" | "hc-laplacian" => &[("iterations", 2.0)],
            _ => &[],
        };
        run(m, &mut mesh, kv);
        let after = mean_angle(&mesh, &clean, |_| true);
        assert!(
            after < 0.8 * before,
            "{m}: normal error {after} vs noisy {before}"
        );
    }
}

#[test]
fn taubin_and_windowed_sinc_keep_sphere_volume_within_one_percent() {
    let clean = shapes::icosphere(4, 1.0);
    let input = noisy(&clean, 0.1, 11);
    let v0 = signed_volume(&clean);
    let mut t = input.clone();
    run("taubin", &mut t, &[]);
    let rel = ((signed_volume(&t) - v0) / v0).abs();
    assert!(rel < 0.01, "taubin volume change {rel}");
    // The windowed sinc filter does not shrink either, at either pass band.
    for pb in [0.1, 0.01] {
        let mut w = input.clone();
        run("windowed-sinc", &mut w, &[("passband", pb)]);
        let rel = ((signed_volume(&w) - v0) / v0).abs();
        assert!(rel < 0.01, "windowed sinc {pb} volume change {rel}");
    }
    // Plain Laplacian with the same number of steps shrinks it far more: the test can fail.
    let mut l = input.clone();
    run("laplacian", &mut l, &[("iterations", 20.0)]);
    assert!(((signed_volume(&l) - v0) / v0).abs() > 0.02);
}

#[test]
fn normal_filters_keep_cube_edges_sharp() {
    let clean = shapes::cube_grid(8, 1.0);
    let input = noisy(&clean, 0.1, 5);
    // Faces touching a cube edge: a vertex with two coordinates on {0, 1}.
    let on_edge = |p: &nalgebra::Point3<f64>| {
        p.coords
            .iter()
            .filter(|x| x.abs() < 1e-9 || (*x - 1.0).abs() < 1e-9)
            .count()
            >= 2
    };
    let near_edge: Vec<bool> = clean
        .faces()
        .iter()
        .map(|t| t.iter().any(|&v| on_edge(&clean.positions()[v as usize])))
        .collect();
    for m in ["bilateral-normal", "guided"] {
        let mut mesh = input.clone();
        run(m, &mut mesh, &[]);
        let err = mean_angle(&mesh, &clean, |f| near_edge[f]);
        assert!(err < 4.0, "{m}: MSAE near cube edges {err} degrees");
    }
    let mut lap = input.clone();
    run("laplacian", &mut lap, &[]);
    assert!(mean_angle(&lap, &clean, |f| near_edge[f]) > 8.0);
}

#[test]
fn results_are_identical_for_any_thread_count() {
    let input = noisy(&shapes::icosphere(2, 1.0), 0.2, 1);
    for m in compare::method_names() {
        let go = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut mesh = input.clone();
            pool.install(|| run(m, &mut mesh, &[]));
            mesh
        };
        assert_eq!(go(1).positions(), go(3).positions(), "{m}");
    }
}

#[test]
fn open_meshes_run_and_laplacians_keep_the_boundary() {
    // A cube without its top: boundary edges all around z = 1.
    let cube = shapes::cube_grid(6, 1.0);
    let faces: Vec<[u32; 3]> = cube
        .faces()
        .iter()
        .copied()
        .filter(|t| {
            !t.iter()
                .all(|&v| (cube.positions()[v as usize].z - 1.0).abs() < 1e-9)
        })
        .collect();
    let open = TriMesh::new(cube.positions().to_vec(), faces).unwrap();
    let input = noisy(&open, 0.1, 2);
    for m in compare::method_names() {
        let mut mesh = input.clone();
        run(m, &mut mesh, &[]);
        assert!(
            mesh.positions()
                .iter()
                .all(|p| p.coords.iter().all(|x| x.is_finite())),
            "{m}"
        );
        if matches!(m, "laplacian" | "taubin" | "windowed-sinc" | "hc-laplacian") {
            let topo = medsurf::Topology::build(&input);
            let b = topo.boundary_vertices(input.n_vertices());
            for (v, &isb) in b.iter().enumerate() {
                if isb {
                    assert_eq!(mesh.positions()[v], input.positions()[v], "{m} moved {v}");
                }
            }
        }
    }
}

#[test]
fn clear_errors_for_unknown_methods_and_bad_parameters() {
    let mut mesh = shapes::icosphere(1, 1.0);
    let e = compare::run("bilateral", &mut mesh, &BTreeMap::new()).unwrap_err();
    assert!(matches!(e, CompareError::UnknownMethod { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("bilateral-normal") && msg.contains("l0"),
        "{msg}"
    );

    let o = compare::parse_overrides(&["iteration=3".into()]).unwrap();
    let e = compare::run("taubin", &mut mesh, &o).unwrap_err();
    assert!(e.to_string().contains("iterations"), "{e}");

    for bad in ["iterations=2.5", "iterations=-1", "lambda=nan", "lambda=7"] {
        let o = compare::parse_overrides(&[bad.into()]).unwrap();
        let e = compare::run("laplacian", &mut mesh, &o).unwrap_err();
        assert!(matches!(e, CompareError::BadParam { .. }), "{bad}: {e}");
    }
    for bad in ["iterations", "=3", "iterations=ten", "a=1 "] {
        let items = vec![bad.to_string(), "a=2".to_string()];
        assert!(compare::parse_overrides(&items).is_err(), "{bad}");
    }
    let mut empty = TriMesh::new(vec![], vec![]).unwrap();
    let e = compare::run("sun", &mut empty, &BTreeMap::new()).unwrap_err();
    assert!(matches!(e, CompareError::EmptyMesh { .. }));
}

#[test]
fn bench_table_has_every_method_and_marks_the_best() {
    let clean = shapes::icosphere(2, 1.0);
    let input = noisy(&clean, 0.2, 4);
    let runs: Vec<bench::MethodRun> = compare::method_names()
        .into_iter()
        .map(|n| bench::MethodRun {
            name: n.into(),
            overrides: BTreeMap::new(),
        })
        .collect();
    let table = bench::run_bench("t", &clean, &input, &runs, |r, c| {
        medsurf::metrics::compare(r, c)
            .map(|m| m.metrics().map(|(_, v)| v))
            .map_err(|e| e.to_string())
    })
    .unwrap();
    assert_eq!(table.rows.len(), runs.len());
    assert!(table.rows.iter().all(|r| r.error.is_none()));
    let md = table.to_markdown();
    for n in compare::method_names() {
        assert!(md.contains(&format!("| {n} |")), "{n}");
    }
    assert_eq!(md.matches("**").count(), 2 * 10 + 2, "{md}");
    let csv = table.to_csv();
    assert_eq!(csv.lines().count(), 1 + 1 + runs.len() + 1);
    let json: serde_json::Value = serde_json::from_str(&table.to_json()).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), runs.len());

    let e = bench::parse_params_yaml("sun: {threshold: 0.4}\nfoo: {x: 1}\n").unwrap_err();
    assert!(e.to_string().contains("foo"), "{e}");
    let p = bench::parse_params_yaml("sun: {threshold: 0.4, normal_iterations: 3}\n").unwrap();
    assert_eq!(p["sun"]["threshold"], 0.4);
    assert!(bench::parse_params_yaml("sun: {threshold: 2}\n").is_err());
}

#[test]
fn cli_denoise_method_and_bench() {
    let dir = Dir::new("compare-cli");
    let clean = dir.join("clean.off");
    let noisy_p = dir.join("noisy.off");
    let c = shapes::icosphere(2, 1.0);
    medsurf::mesh::io::write_mesh(&clean, &c, &Default::default()).unwrap();
    medsurf::mesh::io::write_mesh(&noisy_p, &noisy(&c, 0.2, 9), &Default::default()).unwrap();
    let out = dir.join("out.ply");
    let o = medsurf([
        "denoise",
        noisy_p.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--method",
        "taubin",
        "--param",
        "iterations=3",
    ]);
    assert_exit(&o, 0);
    let r = medsurf::mesh::io::read_mesh(&out).unwrap();
    assert_eq!(r.faces(), c.faces());

    // The adaptive method takes the keys of a pipeline's denoise stage through --param; flags
    // win over --param; an unknown key is refused with the list of keys.
    let report = dir.join("adaptive.json");
    let o = medsurf([
        "denoise",
        noisy_p.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--param",
        "sigma_s=0.5",
        "--param",
        "delta=3",
        "--delta",
        "4",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["params"]["bilateral"]["sigma_s"], 0.5, "{}", r["params"]);
    assert_eq!(r["params"]["patches"]["delta"], 4.0, "{}", r["params"]);
    let o = medsurf([
        "denoise",
        noisy_p.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--param",
        "sigma_z=0.5",
    ]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains("unknown field `sigma_z`") && stderr(&o).contains("sigma_s"),
        "{}",
        stderr(&o)
    );

    let o = medsurf([
        "denoise",
        noisy_p.to_str().unwrap(),
        "-o",
        "x.ply",
        "--method",
        "nope",
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("valid methods are"), "{}", stderr(&o));

    let o = medsurf([
        "bench",
        "--clean",
        clean.to_str().unwrap(),
        "--noisy",
        noisy_p.to_str().unwrap(),
        "--methods",
        "taubin,sun",
        "--format",
        "csv",
    ]);
    assert_exit(&o, 0);
    let s = stdout(&o);
    assert!(
        s.starts_with("method,mean_vertex_distance") && s.contains("\nsun,"),
        "{s}"
    );

    let o = medsurf([
        "bench",
        "--clean",
        clean.to_str().unwrap(),
        "--sigma",
        "0.2",
        "--methods",
        "taubin,frobnicate",
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("frobnicate"));
}

#[test]
fn bench_writes_a_sheet_of_all_methods() {
    let dir = Dir::new("compare-sheet");
    let clean = dir.join("clean.off");
    let noisy_p = dir.join("noisy.off");
    let c = shapes::icosphere(2, 1.0);
    medsurf::mesh::io::write_mesh(&clean, &c, &Default::default()).unwrap();
    medsurf::mesh::io::write_mesh(&noisy_p, &noisy(&c, 0.2, 9), &Default::default()).unwrap();
    let sheet = dir.join("sheet.png");
    let args = |sheet: &str| {
        vec![
            "bench".to_string(),
            "--clean".into(),
            clean.display().to_string(),
            "--noisy".into(),
            noisy_p.display().to_string(),
            "--methods".into(),
            "taubin,sun".into(),
            "--sheet".into(),
            sheet.to_string(),
            "--sheet-size".into(),
            "64,48".into(),
        ]
    };
    assert_exit(&medsurf(args(sheet.to_str().unwrap())), 0);
    let png = std::fs::read(&sheet).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // Width: clean, noisy and two methods, 64 pixels each.
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert_eq!(width, 4 * 64);
    let o = medsurf(args(dir.join("sheet.jpg").to_str().unwrap()));
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("PNG"), "{}", stderr(&o));
}
