//! The adaptive-patch denoiser: the QP solver on its own (against clarabel, KKT residuals,
//! degenerate inputs) and the whole method on SharpSphere (thesis Table 7.10 protocol).

use medsurf::denoise::qp::{self, QpProblem, QpWorkspace, SolverParams};
use medsurf::denoise::{self, DenoiseOverrides, DenoiseParams, Preset};
use medsurf::mesh::{self, TriMesh};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Test-only OBJ reader for `v x y z` / `f a b c` lines (the library reader lives in
/// `mesh::io`).
fn load_obj(path: &std::path::Path) -> TriMesh {
    let text = std::fs::read_to_string(path).unwrap();
    let mut p = Vec::new();
    let mut f = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|x| x.parse().unwrap()).collect();
                p.push(Point3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let c: Vec<u32> = it
                    .take(3)
                    .map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1)
                    .collect();
                f.push([c[0], c[1], c[2]]);
            }
            _ => {}
        }
    }
    TriMesh::new(p, f).unwrap()
}

/// Gaussian noise of `sigma` mean edge lengths along the area-weighted vertex normals.
fn add_noise(m: &TriMesh, sigma: f64, seed: u64) -> TriMesh {
    let mut out = m.clone();
    let mel = mesh::mean_edge_length(m);
    let vn = mesh::vertex_normals(m);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma * mel).unwrap();
    for (p, n) in out.positions_mut().iter_mut().zip(&vn) {
        *p += n * normal.sample(&mut rng);
    }
    out
}

/// Mean angle (degrees) between corresponding face normals.
fn msae(a: &TriMesh, b: &TriMesh) -> f64 {
    let na = mesh::face_normals(a);
    let nb = mesh::face_normals(b);
    na.iter()
        .zip(&nb)
        .map(|(x, y)| x.dot(y).clamp(-1.0, 1.0).acos().to_degrees())
        .sum::<f64>()
        / na.len() as f64
}

fn sharpsphere() -> TriMesh {
    load_obj(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/meshes/sharpsphere.obj"),
    )
}

// ---------------------------------------------------------------- solver

/// A random QP of the denoiser's shape: areas a, H = alpha A Q A + gamma M^T M (+ shift).
fn random_qp(n: usize, alpha: f64, gamma: f64, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..0.6)).collect();
    let normals: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                1.0,
            )
            .normalize()
        })
        .collect();
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] = alpha * a[i] * a[j] * (normals[i] - normals[j]).norm();
        }
    }
    // M: a random sparse "gradient" with a positive diagonal.
    let mut mm = vec![0.0; n * n];
    for i in 0..n {
        mm[i * n + i] = rng.random_range(1.0..3.0);
        for _ in 0..3 {
            let j = rng.random_range(0..n);
            if j != i {
                mm[i * n + j] -= rng.random_range(0.5..1.0);
            }
        }
    }
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for r in 0..n {
                s += mm[r * n + i] * mm[r * n + j];
            }
            h[i * n + j] += gamma * s;
        }
    }
    let b: Vec<f64> = (0..n).map(|_| rng.random_range(-0.5..1.0)).collect();
    let a0 = 0.2 * a.iter().sum::<f64>();
    (h, b, a, a0)
}

fn clarabel_objective(n: usize, h: &[f64], b: &[f64], a: &[f64], a0: f64) -> f64 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
    };
    let dense: Vec<Vec<f64>> = (0..n).map(|i| h[i * n..(i + 1) * n].to_vec()).collect();
    let p = CscMatrix::from(&dense).to_triu();
    let mut rows = vec![a.to_vec()];
    for i in 0..n {
        let mut r = vec![0.0; n];
        r[i] = -1.0;
        rows.push(r);
    }
    for i in 0..n {
        let mut r = vec![0.0; n];
        r[i] = 1.0;
        rows.push(r);
    }
    let am = CscMatrix::from(&rows);
    let mut rhs = vec![a0];
    rhs.extend(std::iter::repeat_n(0.0, n));
    rhs.extend(std::iter::repeat_n(1.0, n));
    let cones = [ZeroConeT(1), NonnegativeConeT(2 * n)];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        ..DefaultSettings::default()
    };
    let mut s = DefaultSolver::new(&p, b, &am, &rhs, &cones, settings).unwrap();
    s.solve();
    assert!(matches!(
        s.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ));
    s.solution.obj_val
}

fn objective(n: usize, h: &[f64], b: &[f64], u: &[f64]) -> f64 {
    let mut f = 0.0;
    for i in 0..n {
        let mut hu = 0.0;
        for j in 0..n {
            hu += h[i * n + j] * u[j];
        }
        f += u[i] * (0.5 * hu + b[i]);
    }
    f
}

fn assert_feasible(u: &[f64], a: &[f64], a0: f64) {
    assert!(u.iter().all(|&x| (0.0..=1.0).contains(&x)));
    let s: f64 = u.iter().zip(a).map(|(x, y)| x * y).sum();
    assert!(
        (s - a0).abs() <= 1e-10 * a0.max(1.0),
        "a^T u = {s}, a0 = {a0}"
    );
}

#[test]
fn qp_matches_clarabel_on_convex_instances() {
    let mut ws = QpWorkspace::new();
    let params = SolverParams {
        tolerance: 1e-9,
        ..SolverParams::default()
    };
    for (seed, n) in [(1u64, 5usize), (2, 12), (3, 20), (4, 37), (5, 60), (6, 100)] {
        let (h, b, a, a0) = random_qp(n, 0.0, 0.3, seed);
        let p = QpProblem {
            n,
            h: &h,
            b: &b,
            a: &a,
            a0,
        };
        let mut u = vec![0.2; n];
        let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
        assert!(out.converged, "n = {n}: {out:?}");
        assert_feasible(&u, &a, a0);
        let ours = objective(n, &h, &b, &u);
        assert!((ours - out.objective).abs() <= 1e-9 * ours.abs().max(1.0));
        let theirs = clarabel_objective(n, &h, &b, &a, a0);
        let rel = (ours - theirs).abs() / theirs.abs().max(1e-12);
        assert!(
            rel <= 1e-6,
            "n = {n}: ours {ours}, clarabel {theirs}, rel {rel:e}"
        );
    }
}

#[test]
fn qp_reaches_kkt_points_on_nonconvex_instances() {
    let mut ws = QpWorkspace::new();
    let params = SolverParams::default();
    let mut nonconvex = 0;
    for seed in 0..40u64 {
        let n = 5 + (seed as usize * 7) % 96;
        let (h, b, a, a0) = random_qp(n, 1.0, 0.02, 100 + seed);
        let p = QpProblem {
            n,
            h: &h,
            b: &b,
            a: &a,
            a0,
        };
        if !qp::is_convex_on_plane(&p, &mut Vec::new()) {
            nonconvex += 1;
        }
        let mut u = vec![0.2; n];
        let f0 = objective(n, &h, &b, &u);
        let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
        assert!(out.converged, "seed {seed}, n = {n}: {out:?}");
        assert!(out.kkt_residual <= params.tolerance);
        assert_feasible(&u, &a, a0);
        assert!(
            out.objective <= f0 + 1e-12,
            "no descent from the start point"
        );
    }
    assert!(
        nonconvex > 20,
        "the test set should be mostly non-convex ({nonconvex})"
    );
}

#[test]
fn qp_degenerate_inputs() {
    let mut ws = QpWorkspace::new();
    let params = SolverParams::default();
    // n = 1: the equality fixes u.
    let p = QpProblem {
        n: 1,
        h: &[2.0],
        b: &[-1.0],
        a: &[0.5],
        a0: 0.1,
    };
    let mut u = [0.9];
    let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
    assert!(out.converged);
    assert!((u[0] - 0.2).abs() < 1e-14);
    // a0 = total area: every u is 1.
    let (h, b, a, _) = random_qp(15, 1.0, 0.1, 7);
    let total: f64 = a.iter().sum();
    let p = QpProblem {
        n: 15,
        h: &h,
        b: &b,
        a: &a,
        a0: total,
    };
    let mut u = vec![0.3; 15];
    let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
    assert!(out.converged);
    assert!(u.iter().all(|&x| x == 1.0), "{u:?}");
    // a0 = 0: every u is 0.
    let p = QpProblem {
        n: 15,
        h: &h,
        b: &b,
        a: &a,
        a0: 0.0,
    };
    let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
    assert!(out.converged);
    assert!(u.iter().all(|&x| x == 0.0));
    // All normals equal (Q = 0, alpha irrelevant) and a pure LP (H = 0).
    let n = 20;
    let zero = vec![0.0; n * n];
    let a = vec![0.4; n];
    let b: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
    let p = QpProblem {
        n,
        h: &zero,
        b: &b,
        a: &a,
        a0: 0.2 * 0.4 * n as f64,
    };
    let mut u = vec![0.2; n];
    let out = qp::solve_qp(&p, &mut u, &params, &mut ws).unwrap();
    assert!(out.converged, "{out:?}");
    // The LP optimum takes the 4 cheapest variables.
    for (i, &x) in u.iter().enumerate() {
        assert!(
            (x - if i < 4 { 1.0 } else { 0.0 }).abs() < 1e-9,
            "u[{i}] = {x}"
        );
    }
    // Mismatched lengths are an error, not a panic.
    let p = QpProblem {
        n: 3,
        h: &[0.0; 4],
        b: &[0.0; 3],
        a: &[1.0; 3],
        a0: 0.5,
    };
    assert!(qp::solve_qp(&p, &mut [0.0; 3], &params, &mut ws).is_err());
}

// ---------------------------------------------------------------- parameters

#[test]
fn presets_and_overrides() {
    for name in Preset::NAMES {
        let p: Preset = name.parse().unwrap();
        assert_eq!(p.name(), name);
        DenoiseParams::from_preset(p).validate().unwrap();
    }
    assert!("nope".parse::<Preset>().is_err());
    let mut p = DenoiseParams::from_preset(Preset::Staircase);
    DenoiseOverrides {
        delta: Some(5.0),
        max_vars: Some(0),
        ..Default::default()
    }
    .apply(&mut p);
    assert_eq!(p.patches.delta, 5.0);
    let e = p.validate().unwrap_err().to_string();
    assert!(e.contains("max_vars"), "{e}");
    p.neighborhood.max_vars = 20;
    p.patches.gamma = f64::NAN;
    assert!(p.validate().unwrap_err().to_string().contains("gamma"));
    // serde round trip, unknown fields rejected.
    let q = DenoiseParams::from_preset(Preset::ThesisBlock);
    let json = serde_json::to_string(&q).unwrap();
    let back: DenoiseParams = serde_json::from_str(&json).unwrap();
    assert_eq!(q, back);
    assert!(serde_json::from_str::<DenoiseParams>(r#"{"alfa": 1}"#).is_err());
    let o: DenoiseOverrides = serde_json::from_str(r#"{"delta": 5, "max_vars": 30}"#).unwrap();
    assert_eq!(o.max_vars, Some(30));
}

// ---------------------------------------------------------------- the method

#[test]
fn sharpsphere_table_7_10() {
    let clean = sharpsphere();
    assert_eq!(clean.n_faces(), 20_882);
    let noisy = add_noise(&clean, 0.1, 42);
    let mut m = noisy.clone();
    let params = DenoiseParams::from_preset(Preset::ThesisSharpsphere);
    let report = denoise::denoise(&mut m, &params).unwrap();
    let before = msae(&clean, &noisy);
    let after = msae(&clean, &m);
    let v0 = mesh::signed_volume(&clean);
    let dv = (mesh::signed_volume(&m) - v0).abs() / v0;
    eprintln!(
        "SharpSphere: MSAE noisy {before:.3}, denoised {after:.3}, volume error {dv:.5}, {:.2} s, qp {:?}",
        report.total_seconds, report.qp
    );
    assert!(before > 13.0);
    assert!(after <= 6.6, "MSAE {after}");
    assert!(dv < 0.002, "volume error {dv}");
    assert!(medsurf::Topology::build(&m).validate(&m).is_closed());
    assert_eq!(report.qp.count, 3 * 20_882);
    assert_eq!(report.qp.not_converged, 0);
}
