//! `medsurf info`, `noise` and `compare`: output, JSON, exit codes, no output on failure.

use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr, stdout};
use medsurf::mesh::io::read_mesh;
use medsurf::mesh::{mean_edge_length, vertex_normals};

fn data(name: &str) -> String {
    repo_path(&format!("tests/data/meshes/{name}"))
        .display()
        .to_string()
}

#[test]
fn info_table_and_json() {
    let out = medsurf(["info", &data("nut.ply")]);
    assert_exit(&out, 0);
    let s = stdout(&out);
    assert!(s.contains("genus             1"), "{s}");
    assert!(s.contains("faces             1046"), "{s}");
    let out = medsurf(["info", &data("sharpsphere.obj"), "--json"]);
    assert_exit(&out, 0);
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["vertices"], 10443);
    assert_eq!(v["faces"], 20882);
    assert_eq!(v["genus"], 0);
    assert_eq!(v["watertight"], true);
    assert!((v["volume"].as_f64().unwrap() - 3571.01).abs() < 0.01);
    assert!(v["mean_edge_length"].as_f64().unwrap() > 0.0);
    let out = medsurf(["info", &data("airplane.ply"), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["closed"], false);
    assert!(v["genus"].is_null());
}

#[test]
fn info_errors_name_the_file() {
    let dir = Dir::new("cli-info-err");
    let bad = dir.join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n").unwrap();
    let out = medsurf(["info", bad.to_str().unwrap()]);
    assert_exit(&out, 1);
    let e = stderr(&out);
    assert!(e.contains("bad.off") && e.contains("end of file"), "{e}");
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
    let out = medsurf(["info", "mesh.vtk"]);
    assert_exit(&out, 1);
    assert!(stderr(&out).contains(".ply, .obj, .off, .stl"));
}

#[test]
fn noise_rms_along_normals_and_seeds() {
    let dir = Dir::new("cli-noise");
    let input = data("sharpsphere.obj");
    let a = dir.join("a.ply");
    let out = medsurf([
        "noise",
        &input,
        "-o",
        a.to_str().unwrap(),
        "--sigma",
        "0.1",
        "--seed",
        "7",
    ]);
    assert_exit(&out, 0);
    let orig = read_mesh(&input).unwrap();
    let noisy = read_mesh(&a).unwrap();
    assert_eq!(noisy.faces(), orig.faces());
    let mel = mean_edge_length(&orig);
    let normals = vertex_normals(&orig);
    let mut sq = 0.0;
    let mut tangential = 0.0f64;
    for ((p, q), n) in orig.positions().iter().zip(noisy.positions()).zip(&normals) {
        let d = q - p;
        sq += d.norm_squared();
        tangential = tangential.max(d.cross(n).norm());
    }
    let rms = (sq / orig.n_vertices() as f64).sqrt() / mel;
    assert!((rms - 0.1).abs() < 0.003, "rms {rms} mean edge lengths");
    assert!(tangential < 1e-9 * mel.max(1.0), "{tangential}");

    let b = dir.join("b.ply");
    let c = dir.join("c.ply");
    assert_exit(
        &medsurf([
            "noise",
            &input,
            "-o",
            b.to_str().unwrap(),
            "--sigma",
            "0.1",
            "--seed",
            "7",
        ]),
        0,
    );
    assert_exit(
        &medsurf([
            "noise",
            &input,
            "-o",
            c.to_str().unwrap(),
            "--sigma",
            "0.1",
            "--seed",
            "8",
        ]),
        0,
    );
    let (ba, bb, bc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert_eq!(ba, bb);
    assert_ne!(ba, bc);

    let d = dir.join("d.obj");
    let out = medsurf([
        "noise",
        &input,
        "-o",
        d.to_str().unwrap(),
        "--sigma",
        "0.2",
        "--direction",
        "random",
        "--impulsive",
        "0.05",
    ]);
    assert_exit(&out, 0);
    let imp = read_mesh(&d).unwrap();
    let moved = imp
        .positions()
        .iter()
        .zip(orig.positions())
        .filter(|(x, y)| x != y)
        .count();
    assert_eq!(moved, (0.05 * orig.n_vertices() as f64).round() as usize);
}

#[test]
fn noise_bad_flags_fail_without_output() {
    let dir = Dir::new("cli-noise-bad");
    let input = data("fandisk.off");
    let out_path = dir.join("o.ply");
    let o = out_path.to_str().unwrap();
    for (args, needle) in [
        (vec!["--sigma", "-0.1"], "sigma"),
        (vec!["--sigma", "0.1", "--impulsive", "0"], "(0, 1]"),
        (vec!["--sigma", "0.1", "--impulsive", "1.5"], "(0, 1]"),
    ] {
        let mut a = vec!["noise", input.as_str(), "-o", o];
        a.extend(args);
        let out = medsurf(&a);
        assert_exit(&out, 1);
        assert!(stderr(&out).contains(needle), "{}", stderr(&out));
    }
    // Unknown output format, missing input: error and no file.
    let out = medsurf([
        "noise",
        &input,
        "-o",
        dir.join("o.vtk").to_str().unwrap(),
        "--sigma",
        "0.1",
    ]);
    assert_exit(&out, 1);
    let out = medsurf(["noise", "/nonexistent/in.off", "-o", o, "--sigma", "0.1"]);
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("/nonexistent/in.off"));
    // A bad direction is a usage error (clap, exit 2).
    let out = medsurf([
        "noise",
        &input,
        "-o",
        o,
        "--sigma",
        "0.1",
        "--direction",
        "up",
    ]);
    assert_exit(&out, 2);
    assert!(dir.listing().is_empty(), "{:?}", dir.listing());
}

#[test]
fn compare_table_and_json() {
    let clean = data("fandisk.off");
    let noisy = data("fandisk_noisy0.1.off");
    let out = medsurf(["compare", &noisy, &clean]);
    assert_exit(&out, 0);
    assert!(stdout(&out).contains("msae_deg"));
    let out = medsurf(["compare", &noisy, &clean, "--json"]);
    assert_exit(&out, 0);
    let s = stdout(&out);
    assert_eq!(s.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&s).unwrap();
    for key in [
        "mean_vertex_distance",
        "l2_vertex",
        "mean_quadric",
        "msae_deg",
        "l2_normal",
        "tangential",
        "mean_curvature",
        "area_error",
        "volume_error",
    ] {
        let x = v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing in {s}"));
        assert!(x > 0.0, "{key} = {x}");
    }
    assert_eq!(v["result_faces"], 12946);
    let out = medsurf(["compare", &clean, &clean, "--json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["msae_deg"].as_f64(), Some(0.0));
    assert_eq!(v["mean_vertex_distance"].as_f64(), Some(0.0));
}

#[test]
fn compare_errors() {
    let out = medsurf(["compare", &data("fandisk.off"), "/nonexistent/ref.ply"]);
    assert_exit(&out, 1);
    let e = stderr(&out);
    assert!(
        e.contains("reference") && e.contains("/nonexistent/ref.ply"),
        "{e}"
    );
    let out = medsurf(["compare", &data("fandisk.off")]);
    assert_exit(&out, 2);
}
