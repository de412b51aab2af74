//! The adaptive-patch denoiser: the QP solver on its own (against clarabel, KKT residuals,
//! degenerate inputs) and the whole method on SharpSphere (thesis Table 7.10 protocol).

use medsurf::denoise::qp::{self, QpProblem, QpWorkspace, SolverParams};
use medsurf::denoise::{self, DenoiseOverrides, DenoiseParams, Preset};
use medsurf::mesh::{self, TriMesh};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load_obj(path: &std::path::Path) -> TriMesh {
    mesh::io::read_mesh(path).unwrap()
}

/// Gaussian noise of `sigma` mean edge lengths along the area-weighted vertex normals.
fn add_noise(m: &TriMesh, sigma: f64, seed: u64) -> TriMesh {
    mesh::noise::add_noise(
        m,
        &mesh::noise::NoiseParams {
            sigma,
            seed,
            ..Default::default()
        },
    )
    .unwrap()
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

/// The KKT conditions of `min 1/2 u^T H u + b^T u, 0 <= u <= 1, a^T u = a0` at `u`, computed
/// here from the data, independently of the solver: with `g = H u + b` and `c_i = g_i +
/// lambda a_i`, stationarity needs `c_i = 0` for a free variable, `c_i >= 0` (the lower bound's
/// multiplier) at 0 and `c_i <= 0` at 1. Returns the smallest, over `lambda`, of the largest
/// violation, where a free variable within `eps` of a bound may count as at it (an
/// `eps`-active set, as any tolerance-based solver needs), and that `lambda`.
fn kkt_violation(n: usize, h: &[f64], b: &[f64], a: &[f64], u: &[f64], eps: f64) -> (f64, f64) {
    let g: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| h[i * n + j] * u[j]).sum::<f64>() + b[i])
        .collect();
    let violation = |lambda: f64| {
        (0..n)
            .map(|i| {
                let c = g[i] + lambda * a[i];
                let lower = (-c).max(0.0);
                let upper = c.max(0.0);
                if u[i] <= 0.0 {
                    lower
                } else if u[i] >= 1.0 {
                    upper
                } else {
                    let mut v = c.abs();
                    if u[i] <= eps {
                        v = v.min(lower);
                    }
                    if u[i] >= 1.0 - eps {
                        v = v.min(upper);
                    }
                    v
                }
            })
            .fold(0.0f64, f64::max)
    };
    // The violation is convex (piecewise linear) in lambda: ternary search on a bracket that
    // holds every -g_i / a_i.
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        if a[i] > 0.0 {
            lo = lo.min(-g[i] / a[i]);
            hi = hi.max(-g[i] / a[i]);
        }
    }
    let (mut lo, mut hi) = (lo - 1.0, hi + 1.0);
    for _ in 0..300 {
        let m1 = lo + (hi - lo) / 3.0;
        let m2 = hi - (hi - lo) / 3.0;
        if violation(m1) <= violation(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let lambda = 0.5 * (lo + hi);
    (violation(lambda), lambda)
}

/// The smallest eigenvalue of `H` on the free variables' directions within `a^T d = 0`, from
/// nalgebra's symmetric eigen-decomposition of `P H_FF P` (`P` the projector onto
/// `a_F^T d = 0`; the `a_F` direction adds an eigenvalue 0, so the result is at most 0).
fn reduced_min_eigenvalue(n: usize, h: &[f64], a: &[f64], u: &[f64]) -> f64 {
    let free: Vec<usize> = (0..n).filter(|&i| u[i] > 0.0 && u[i] < 1.0).collect();
    let k = free.len();
    if k == 0 {
        return 0.0;
    }
    let hf = nalgebra::DMatrix::from_fn(k, k, |r, c| h[free[r] * n + free[c]]);
    let af = nalgebra::DVector::from_fn(k, |r, _| a[free[r]]);
    let p = if af.norm() > 0.0 {
        nalgebra::DMatrix::identity(k, k) - &af * af.transpose() / af.norm_squared()
    } else {
        nalgebra::DMatrix::identity(k, k)
    };
    let m = &p * hf * &p;
    let m = (&m + m.transpose()) * 0.5;
    m.symmetric_eigen().eigenvalues.min()
}

#[test]
fn qp_reaches_kkt_points_on_nonconvex_instances() {
    let mut ws = QpWorkspace::new();
    let params = SolverParams::default();
    let mut nonconvex = 0;
    let mut second_order = 0;
    let mut worst: f64 = 0.0;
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
        // Primal feasibility and the first-order conditions, from H, b, a and a0 alone.
        assert_feasible(&u, &a, a0);
        let (v, lambda) = kkt_violation(n, &h, &b, &a, &u, params.tolerance);
        worst = worst.max(v);
        assert!(
            v <= params.tolerance,
            "seed {seed}, n = {n}: KKT violation {v:e} (lambda {lambda}) above {:e}",
            params.tolerance
        );
        let f = objective(n, &h, &b, &u);
        assert!((f - out.objective).abs() <= 1e-9 * f.abs().max(1.0));
        assert!(f <= f0 + 1e-12, "no descent from the start point");
        // The second-order flag against an eigen-decomposition of the reduced Hessian.
        let flag = qp::is_second_order_point(&p, &u, &mut Vec::new());
        let min_eig = reduced_min_eigenvalue(n, &h, &a, &u);
        let scale = (0..n).map(|i| h[i * n + i].abs()).fold(0.0, f64::max);
        if flag {
            assert!(
                min_eig >= -1e-8 * scale,
                "seed {seed}: flagged second-order but the reduced Hessian has eigenvalue {min_eig:e}"
            );
            second_order += 1;
        } else {
            assert!(
                min_eig < 0.0,
                "seed {seed}: not flagged second-order but the reduced Hessian is PSD ({min_eig:e})"
            );
        }
    }
    assert!(
        nonconvex > 20,
        "the test set should be mostly non-convex ({nonconvex})"
    );
    eprintln!(
        "non-convex QPs: {nonconvex} of 40; KKT violation at most {worst:e}; {second_order} second-order points"
    );
}

#[test]
fn second_order_flag_tells_a_saddle_from_a_minimum() {
    // H = -I on u0 + u1 = 1: g = -u, stationary at u = (1/2, 1/2) with lambda = 1/2
    // (g + lambda a = 0); along the feasible d = (1, -1) the curvature is -2, so the point is
    // the maximum of f on the segment, not a minimum.
    let h = [-1.0, 0.0, 0.0, -1.0];
    let p = QpProblem {
        n: 2,
        h: &h,
        b: &[0.0, 0.0],
        a: &[1.0, 1.0],
        a0: 1.0,
    };
    let u = [0.5, 0.5];
    assert!(kkt_violation(2, &h, &[0.0, 0.0], &[1.0, 1.0], &u, 0.0).0 < 1e-15);
    assert!(!qp::is_second_order_point(&p, &u, &mut Vec::new()));
    // The same point of the convex H = identity is the minimiser.
    let h = [1.0, 0.0, 0.0, 1.0];
    let p = QpProblem { h: &h, ..p };
    assert!(qp::is_second_order_point(&p, &u, &mut Vec::new()));
    // A vertex (both variables at bounds) has no free direction: second-order trivially.
    let u = [1.0, 0.0];
    assert!(qp::is_second_order_point(&p, &u, &mut Vec::new()));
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
    // Errors from denoise() itself: no faces, invalid parameters (mesh untouched).
    let mut empty = TriMesh::default();
    assert!(matches!(
        denoise::denoise(&mut empty, &DenoiseParams::default()),
        Err(denoise::DenoiseError::EmptyMesh)
    ));
    let mut cube = mesh::shapes::cube(1.0);
    let before = cube.clone();
    let mut bad = DenoiseParams::default();
    bad.neighborhood.max_distance = -1.0;
    let e = denoise::denoise(&mut cube, &bad).unwrap_err();
    assert!(e.to_string().contains("max_distance"), "{e}");
    assert_eq!(cube, before);
    // A low-pass pass: its parameters are checked, and it keeps the volume (the pass's
    // correction) while moving the vertices.
    let mut lp = DenoiseParams::from_preset(Preset::Auto);
    // (passband, iterations, blend) out of range, and the field the error names; a blend
    // weight of 1 is the adaptive pass (no `low_pass` at all).
    for (passband, iterations, blend, field) in [
        (2.5, 20, 0.0, "low_pass.passband"),
        (0.01, 0, 0.0, "low_pass.iterations"),
        (0.01, 20, 1.0, "low_pass.blend"),
    ] {
        lp.low_pass = Some(denoise::LowPassParams {
            passband,
            iterations,
            blend,
        });
        assert!(
            lp.validate().unwrap_err().to_string().contains(field),
            "{field}"
        );
    }
    lp.low_pass = Some(denoise::LowPassParams {
        passband: 0.01,
        iterations: 20,
        blend: 0.0,
    });
    let clean = mesh::shapes::torus(10.0, 3.0, 48, 16);
    let mut m = add_noise(&clean, 0.3, 4);
    let v0 = mesh::signed_volume(&m);
    let r = denoise::denoise(&mut m, &lp).unwrap();
    assert!(r.iterations.is_empty() && r.qp.count == 0 && r.low_pass_seconds > 0.0);
    assert!(((mesh::signed_volume(&m) - v0) / v0).abs() < 1e-4);
    assert!(msae(&m, &clean) < 0.5 * msae(&add_noise(&clean, 0.3, 4), &clean));
    // A blend: the adaptive pass's output and the filter's, half and half, settled by the same
    // guard and volume correction.
    let noisy = add_noise(&clean, 0.3, 4);
    let mut adaptive = noisy.clone();
    let mut ap = lp;
    ap.low_pass = None;
    denoise::denoise(&mut adaptive, &ap).unwrap();
    let mut half = noisy.clone();
    let mut hp = lp;
    hp.low_pass = Some(denoise::LowPassParams {
        passband: 0.01,
        iterations: 20,
        blend: 0.5,
    });
    let r = denoise::denoise(&mut half, &hp).unwrap();
    assert!(!r.iterations.is_empty() && r.low_pass_seconds > 0.0);
    // Within the blend's tolerance (0.1 %) of the input's volume, as are both its ends.
    assert!(((mesh::signed_volume(&half) - v0) / v0).abs() < 1e-3);
    // The filter's end of a blend has no tangential steps.
    let mut filtered = noisy.clone();
    let mut fp = lp;
    fp.vertex_update.tangential_iterations = 0;
    denoise::denoise(&mut filtered, &fp).unwrap();
    let (mut off_mid, mut spread) = (0.0, 0.0);
    for v in 0..noisy.n_vertices() {
        let (a, f) = (adaptive.positions()[v], filtered.positions()[v]);
        off_mid += (half.positions()[v] - nalgebra::center(&a, &f)).norm();
        spread += (a - f).norm();
    }
    // At the midpoint but where the guard holds a vertex back (none here).
    assert!(off_mid < 1e-6 * spread, "{off_mid} vs {spread}");
}

/// The thesis presets' prefilter is the author's global smoothing (rounds of one bilateral
/// normal iteration and 7 vertex steps, sigma_s 0.5, sigma_c 1 + rounds / 100), and rounds
/// recompute the normals from the moved surface: 3 rounds of 1 + 7 are not 3 normal iterations
/// followed by 21 vertex steps.
#[test]
fn prefilter_rounds_recompute_the_normals() {
    let f = DenoiseParams::from_preset(Preset::ThesisFandisk).prefilter;
    assert_eq!(
        (f.rounds, f.normal_iterations, f.vertex_iterations),
        (3, 1, 7)
    );
    assert_eq!((f.sigma_s, f.sigma_c_scale), (Some(0.5), 1.03));
    let d = DenoiseParams::from_preset(Preset::ThesisDevil).prefilter;
    assert_eq!((d.rounds, d.sigma_c_scale), (1, 1.01));
    assert!(
        DenoiseParams::from_preset(Preset::ThesisBlock)
            .prefilter
            .is_off()
    );

    // Overrides, as a pipeline stage and `-p` give them, and their checks.
    let o: DenoiseOverrides = serde_json::from_str(
        r#"{"prefilter_rounds": 2, "prefilter_sigma_s": 0.4, "prefilter_sigma_c_scale": 1.5}"#,
    )
    .unwrap();
    let mut p = DenoiseParams::from_preset(Preset::ThesisBlock);
    o.apply(&mut p);
    assert_eq!(
        (
            p.prefilter.rounds,
            p.prefilter.sigma_s,
            p.prefilter.sigma_c_scale
        ),
        (2, Some(0.4), 1.5)
    );
    p.prefilter.sigma_s = Some(-1.0);
    let e = p.validate().unwrap_err().to_string();
    assert!(e.contains("prefilter_sigma_s"), "{e}");

    let clean = mesh::shapes::icosphere(3, 1.0);
    let noisy = add_noise(&clean, 0.3, 5);
    let run = |rounds: usize, normal: usize, vertex: usize| {
        let mut p = DenoiseParams::from_preset(Preset::ThesisFandisk);
        p.external_iterations = 0;
        p.prefilter.rounds = rounds;
        p.prefilter.normal_iterations = normal;
        p.prefilter.vertex_iterations = vertex;
        let mut m = noisy.clone();
        let r = denoise::denoise(&mut m, &p).unwrap();
        assert_eq!(r.prefilter_seconds > 0.0, rounds > 0);
        m
    };
    let (rounds, once) = (run(3, 1, 7), run(1, 3, 21));
    let (e_rounds, e_once) = (msae(&clean, &rounds), msae(&clean, &once));
    assert!(e_rounds < msae(&clean, &noisy) * 0.6, "{e_rounds}");
    assert!((e_rounds - e_once).abs() > 1e-3, "{e_rounds} vs {e_once}");
    // Zero rounds is off: the mesh does not move.
    assert_eq!(run(0, 1, 7).positions(), noisy.positions());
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
    let c = medsurf::metrics::compare(&m, &clean).unwrap();
    eprintln!(
        "metrics::compare: MSAE (nearest face) {:.3}, mean vertex distance {:.6}, volume error {:.6}",
        c.msae_deg, c.mean_vertex_distance, c.volume_error
    );
    assert!(before > 13.0);
    // Measured 4.589 degrees (4.71 before the guard untangled what still crossed at the end,
    // 4.86 before the fold guard), volume error 0.00014 (0.00086 before): 5 %.
    assert!(after <= 4.589 * 1.05, "MSAE {after}");
    assert!(dv < 0.00015, "volume error {dv}");
    assert!(medsurf::Topology::build(&m).validate(&m).is_closed());
    assert_eq!(report.qp.count, 3 * 20_882);
    assert_eq!(report.qp.not_converged, 0);
}

/// Thesis Table 7.15 on the thesis' own noisy input (guided_denoising's `Fandisk0.3`, on which
/// Sun's row is reproduced to three digits): the `bilateral-normal` and `guided` peers, run as
/// the thesis' code runs them, land on the thesis' rows; our `thesis-fandisk` preset is pinned
/// at its measured value (2.364; the thesis reads 2.352), and with one extra start per QP at or
/// below the thesis (2.350).
#[test]
fn fandisk_table_7_15_on_the_thesis_input() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/meshes");
    let clean = load_obj(&root.join("fandisk.off"));
    let noisy = load_obj(&root.join("fandisk_noisy0.3.obj"));
    let msae_nearest = |m: &TriMesh| medsurf::metrics::compare(m, &clean).unwrap().msae_deg;
    assert!(msae_nearest(&noisy) > 28.0);

    // A peer method with the thesis' parameters of its Fandisk row, and its MSAE.
    let peer = |method: &str, params: &[(&str, f64)]| {
        let mut m = noisy.clone();
        let o = params.iter().map(|&(k, v)| (k.to_string(), v)).collect();
        medsurf::compare::run(method, &mut m, &o).unwrap();
        msae_nearest(&m)
    };
    let table_7_4 = [
        ("sigma_s", 0.35),
        ("normal_iterations", 25.0),
        ("vertex_iterations", 20.0),
    ];
    let bn = peer("bilateral-normal", &table_7_4);
    // Thesis Table 7.15: 3.377610 (with the face in its own ring this reads 3.638).
    assert!((bn - 3.37761).abs() < 0.002, "bilateral-normal MSAE {bn}");
    let gd = peer(
        "guided",
        &[
            ("sigma_c", 2.0),
            ("sigma_s", 0.25),
            ("normal_iterations", 25.0),
            ("vertex_iterations", 20.0),
        ],
    );
    // Thesis Table 7.15: 2.627640; measured 2.6302 (2.985 when the vertices move only after
    // the last normal iteration).
    assert!((gd - 2.62764).abs() < 0.005, "guided MSAE {gd}");

    let mut m = noisy.clone();
    let report =
        denoise::denoise(&mut m, &DenoiseParams::from_preset(Preset::ThesisFandisk)).unwrap();
    let ours = msae_nearest(&m);
    eprintln!(
        "Fandisk (thesis input): bilateral-normal {bn:.4}, guided {gd:.4}, adaptive {ours:.4}"
    );
    // Measured 2.3636 (thesis 2.352): the prefilter as the author's tool ran it (3 rounds of
    // one normal iteration and 7 vertex steps, then the untangling). 2.733 with one round of 3
    // normal iterations and 7 vertex steps, 2.999 with warm starts, 3.081 with the prefilter
    // over the patches' neighbourhoods as well. 3 %.
    assert!(ours <= 2.3636 * 1.03, "adaptive MSAE {ours}");
    assert_eq!(report.qp.not_converged, 0);

    // One extra seeded start per QP, the lower objective kept (a better local optimum of the
    // same non-convex QPs): measured 2.3503, at or below the thesis' 2.35165. The `bench`
    // method's `restarts` is the same setting.
    let mut p = DenoiseParams::from_preset(Preset::ThesisFandisk);
    p.patches.restarts = 1;
    let mut m = noisy.clone();
    denoise::denoise(&mut m, &p).unwrap();
    let restarted = msae_nearest(&m);
    let mut b = noisy.clone();
    let o = [("preset".to_string(), 7.0), ("restarts".to_string(), 1.0)].into();
    medsurf::compare::run("adaptive", &mut b, &o).unwrap();
    assert_eq!(b.positions(), m.positions());
    assert!(
        restarted < ours && restarted <= 2.35165,
        "with a restart: {restarted}"
    );
}

/// Thesis Table 7.13 protocol on Block (needs /work/shared; run with `--ignored`).
#[test]
#[ignore]
fn block_table_7_13() {
    let path =
        std::path::Path::new("/work/shared/data/meshes/guided_denoising/Block0.4/Original.obj");
    if !path.exists() {
        eprintln!("skipped: {} not found", path.display());
        return;
    }
    let clean = load_obj(path);
    let noisy = add_noise(&clean, 0.1, 42);
    let mut m = noisy.clone();
    let params = DenoiseParams::from_preset(Preset::ThesisBlock);
    let report = denoise::denoise(&mut m, &params).unwrap();
    let after = msae(&clean, &m);
    let v0 = mesh::signed_volume(&clean);
    let dv = (mesh::signed_volume(&m) - v0).abs() / v0;
    eprintln!(
        "Block ({} faces): MSAE noisy {:.3}, denoised {after:.3}, volume error {dv:.5}\n{}",
        clean.n_faces(),
        msae(&clean, &noisy),
        serde_json::to_string_pretty(&report.iterations).unwrap()
    );
    let c = medsurf::metrics::compare(&m, &clean).unwrap();
    eprintln!(
        "metrics::compare: MSAE (nearest face) {:.3}, mean vertex distance {:.6}, volume error {:.6}",
        c.msae_deg, c.mean_vertex_distance, c.volume_error
    );
    assert!(after <= 2.0, "MSAE {after}");
}

/// QP throughput probe (run with `--ignored --nocapture`, ideally with RAYON_NUM_THREADS=1).
#[test]
#[ignore]
fn qp_throughput() {
    use medsurf::denoise::patches;
    let clean = mesh::shapes::icosphere(5, 1.0);
    let mut m = add_noise(&clean, 0.1, 7);
    let mel = mesh::mean_edge_length(&m);
    m.scale(1.0 / mel);
    let topo = medsurf::Topology::build(&m);
    let faces = m.faces().to_vec();
    let adj = patches::FaceAdjacency::new(&faces, &topo);
    let areas = mesh::face_areas(&m);
    let centroids = mesh::face_centroids(&m);
    let normals = mesh::face_normals(&m);
    let el: Vec<[f64; 3]> = (0..m.n_faces())
        .map(|f| {
            let t = m.triangle(f);
            [
                (t[1] - t[0]).norm(),
                (t[2] - t[1]).norm(),
                (t[0] - t[2]).norm(),
            ]
        })
        .collect();
    let data = patches::FaceData {
        areas: &areas,
        centroids: &centroids,
        normals: &normals,
        face_neighbors: &topo.face_neighbors,
        edge_lengths: &el,
    };
    for (mv, md) in [(20usize, 2.0f64), (40, 5.0), (100, 5.0)] {
        let mut nb = patches::build_neighborhoods(&adj, &centroids, md, mv, 10);
        let params = DenoiseParams::from_preset(Preset::ThesisDragon).patches;
        let cpu = || -> f64 {
            // Process CPU time (utime + stime, clock ticks of 10 ms).
            let t = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
            let f: Vec<&str> = t
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect();
            (f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0)) / 100.0
        };
        let c0 = cpu();
        let st = patches::solve_patches(&data, &mut nb, &params, 1, false, &|_| {}).unwrap();
        let s = cpu() - c0;
        let q = st.stats(false);
        let (mean_n, mean_it, mean_nt) = (q.mean_n, q.mean_iterations, q.mean_newton_steps);
        eprintln!(
            "max_vars {mv}: {} QPs, mean n {mean_n:.1}, mean it {mean_it:.1}, newton {mean_nt:.2}, {:.0} QPs/s per core (process CPU time; {} threads)",
            q.count,
            q.count as f64 / s,
            rayon::current_num_threads()
        );
    }
}

// ---------------------------------------------------------------- CLI and determinism

#[test]
fn cli_denoise_is_deterministic_across_threads() {
    use crate::util::{Dir, assert_exit, medsurf, repo_path};
    let dir = Dir::new("denoise-cli");
    let input = repo_path("tests/data/meshes/fandisk_noisy0.1.off");
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(&format!("out{threads}.ply"));
        let report = dir.join(&format!("report{threads}.json"));
        let o = medsurf([
            "denoise".as_ref(),
            input.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
            "--preset".as_ref(),
            "thesis-fandisk".as_ref(),
            "--external-iterations".as_ref(),
            "2".as_ref(),
            "--threads".as_ref(),
            threads.as_ref(),
            "--report".as_ref(),
            report.as_os_str(),
        ]);
        assert_exit(&o, 0);
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        assert_eq!(r["iterations"].as_array().unwrap().len(), 2);
        assert!(r["qp"]["count"].as_u64().unwrap() > 0);
        outs.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(outs[0], outs[1], "output differs between 1 and 2 threads");
    // The mesh moved and stayed a valid mesh with the input's connectivity.
    let a = mesh::io::read_mesh(&input).unwrap();
    let b = mesh::io::read_mesh(dir.join("out1.ply")).unwrap();
    assert_eq!(a.faces(), b.faces());
    assert_ne!(a.positions(), b.positions());
}

#[test]
fn cli_denoise_defaults_to_auto_and_records_its_choice() {
    use crate::util::{Dir, assert_exit, medsurf, repo_path};
    let dir = Dir::new("denoise-auto");
    let input = repo_path("tests/data/meshes/fandisk_noisy0.1.off");
    let (out, report) = (dir.join("o.ply"), dir.join("r.json"));
    let run = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec![
            "denoise".into(),
            input.clone().into(),
            "-o".into(),
            out.clone().into(),
            "--report".into(),
            report.clone().into(),
            "--external-iterations".into(),
            "1".into(),
        ];
        args.extend(extra.iter().map(|s| s.into()));
        assert_exit(&medsurf(args), 0);
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(&report).unwrap()).unwrap()
    };
    let r = run(&[]);
    let sigma = r["auto"]["noise_sigma"]
        .as_f64()
        .expect("auto's noise estimate");
    // The file's noise is 0.1 of the mean edge length (weak): no prefilter, no relaxation.
    assert!((0.05..0.2).contains(&sigma), "{sigma}");
    assert_eq!(r["auto"]["strong_noise"], false);
    assert_eq!(r["params"]["prefilter"]["normal_iterations"], 0);
    assert_eq!(r["params"]["guard"]["relax_iterations"], 0);
    // A parameter set by the user wins over auto's choice; another preset has no `auto`.
    let r = run(&["--prefilter-normal-iterations", "2"]);
    assert_eq!(r["params"]["prefilter"]["normal_iterations"], 2);
    let r = run(&["--preset", "noise"]);
    assert!(r["auto"].is_null());
    assert_eq!(r["params"]["guard"]["relax_iterations"], 10);
}

#[test]
fn cli_denoise_rejects_bad_parameters() {
    use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr};
    let dir = Dir::new("denoise-bad");
    let input = repo_path("tests/data/meshes/fandisk.off");
    let out = dir.join("o.ply");
    for (flag, value, word) in [
        ("--max-vars", "0", "max_vars"),
        ("--gamma", "-1", "gamma"),
        ("--delta", "NaN", "delta"),
        ("--preset", "smooth", "preset"),
    ] {
        let o = medsurf([
            "denoise".as_ref(),
            input.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
            flag.as_ref(),
            value.as_ref(),
        ]);
        assert_exit(&o, 1);
        assert!(stderr(&o).contains(word), "{flag} {value}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

#[test]
fn denoise_library_determinism_and_closed_output() {
    // Same bytes for 1 and 2 threads, directly through the library (torus: genus 1).
    let clean = mesh::shapes::torus(1.0, 0.4, 48, 24);
    let noisy = add_noise(&clean, 0.1, 3);
    let params = DenoiseParams::from_preset(Preset::Noise);
    let run = |threads: usize| {
        let mut m = noisy.clone();
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| denoise::denoise(&mut m, &params).unwrap());
        m
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.positions(), b.positions());
    let (before, after) = (msae(&clean, &noisy), msae(&clean, &a));
    eprintln!("torus: MSAE noisy {before:.4}, denoised {after:.4}");
    // Pinned about 5 % above the value measured on 2026-12-15, so that a regression of the
    // default recipe shows.
    const MEASURED: f64 = 1.871;
    assert!(
        after <= 1.05 * MEASURED && after < 0.5 * before,
        "MSAE {after}"
    );
    assert!(medsurf::Topology::build(&a).validate(&a).is_closed());
}

#[test]
fn auto_preset_adapts_to_the_noise_and_beats_taubin_on_an_organic_shape() {
    // A torus knot-like organic case made in code: a torus with weak and strong normal noise.
    // `auto` (the default) must measure the noise, run the prefilter only for the strong one,
    // and beat Taubin's filter (the peer's defaults: lambda 0.5, mu -0.53, 10 steps) on both.
    let clean = mesh::shapes::torus(1.0, 0.4, 64, 32);
    for (sigma, measured) in [(0.2, AUTO_TORUS_02), (0.5, AUTO_TORUS_05)] {
        let noisy = add_noise(&clean, sigma, 11);
        let (params, choice) = Preset::Auto.params_for(&noisy);
        let choice = choice.expect("auto reports its choice");
        assert!(
            (0.75..1.15).contains(&(choice.noise_sigma / sigma)),
            "{choice:?}"
        );
        assert_eq!(choice.strong_noise, sigma > 0.3);
        let mut m = noisy.clone();
        denoise::denoise(&mut m, &params).unwrap();
        let mut t = noisy.clone();
        medsurf::compare::run("taubin", &mut t, &Default::default()).unwrap();
        let (ours, taubin) = (msae(&clean, &m), msae(&clean, &t));
        let before = msae(&clean, &noisy);
        eprintln!("torus at {sigma}: MSAE noisy {before:.3}, auto {ours:.3}, taubin {taubin:.3}");
        // Pinned about 5 % above the value measured on 2026-12-15.
        assert!(
            ours <= 1.05 * measured && ours < taubin,
            "auto {ours}, taubin {taubin}"
        );
    }
}
const AUTO_TORUS_02: f64 = 1.495;
const AUTO_TORUS_05: f64 = 3.384;

/// The upper half (`z > 0`) of a sphere of radius 10: an open surface with one border loop.
fn hemisphere() -> TriMesh {
    let s = mesh::shapes::icosphere(4, 10.0);
    let mut index = vec![u32::MAX; s.n_vertices()];
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    for t in s.faces() {
        let c = t.iter().map(|&v| s.positions()[v as usize].z).sum::<f64>() / 3.0;
        if c > 0.0 {
            faces.push(t.map(|v| {
                if index[v as usize] == u32::MAX {
                    index[v as usize] = positions.len() as u32;
                    positions.push(s.positions()[v as usize]);
                }
                index[v as usize]
            }));
        }
    }
    TriMesh::new(positions, faces).unwrap()
}

/// The length of the border of `m` (the edges with one face).
fn border_length(m: &TriMesh, topo: &medsurf::Topology) -> f64 {
    (0..topo.edges.len())
        .filter(|&e| topo.edge_faces(e).len() == 1)
        .map(|e| {
            let [a, b] = topo.edges[e];
            (m.positions()[a as usize] - m.positions()[b as usize]).norm()
        })
        .sum()
}

#[test]
fn an_open_surface_has_its_border_denoised_and_its_hole_kept() {
    // An open mesh's border vertices take part in vertex updating (default), without sliding
    // along the surface; `fix_boundary` holds them, as before 2026-12-24.
    let clean = hemisphere();
    let topo = medsurf::Topology::build(&clean);
    let border = topo.boundary_vertices(clean.n_vertices());
    let n_border = border.iter().filter(|&&b| b).count();
    assert!(n_border > 50, "{n_border}");
    let noisy = add_noise(&clean, 0.35, 3);
    // Distance of the border vertices to the sphere, mean.
    let off = |m: &TriMesh| {
        let d: f64 = (0..m.n_vertices())
            .filter(|&v| border[v])
            .map(|v| (m.positions()[v].coords.norm() - 10.0).abs())
            .sum();
        d / n_border as f64
    };
    let (params, _) = Preset::Auto.params_for(&noisy);
    let mut free = noisy.clone();
    let rep = denoise::denoise(&mut free, &params).unwrap();
    assert_eq!(rep.free_boundary_vertices, n_border);
    // No enclosed volume to keep once the border moves: the correction is off and said so.
    assert_eq!(rep.params.volume.mode, denoise::volume::VolumeMode::Off);
    assert!(rep.volume.is_none());
    let mut held_params = params;
    held_params.vertex_update.fix_boundary = true;
    let mut held = noisy.clone();
    let rep_held = denoise::denoise(&mut held, &held_params).unwrap();
    assert_eq!(rep_held.free_boundary_vertices, 0);
    for v in (0..noisy.n_vertices()).filter(|&v| border[v]) {
        assert_eq!(
            held.positions()[v],
            noisy.positions()[v],
            "held border vertex {v} moved"
        );
    }
    let (m_free, m_held, m_noisy) = (
        msae(&clean, &free),
        msae(&clean, &held),
        msae(&clean, &noisy),
    );
    let mut t = noisy.clone();
    medsurf::compare::run("taubin", &mut t, &Default::default()).unwrap();
    let m_taubin = msae(&clean, &t);
    eprintln!(
        "hemisphere at 0.35: MSAE noisy {m_noisy:.3}, border free {m_free:.3}, held {m_held:.3}, \
         taubin {m_taubin:.3}; border offset noisy {:.4}, free {:.4}",
        off(&noisy),
        off(&free)
    );
    // The border is denoised: its vertices come about half-way back to the sphere (0.53 of
    // the noisy offset measured; a held border keeps all of it).
    assert!(
        off(&free) < 0.6 * off(&noisy),
        "{} {}",
        off(&free),
        off(&noisy)
    );
    // The hole does not grow: the border keeps its length (a tangential slide would shorten it).
    let (l_clean, l_free) = (border_length(&clean, &topo), border_length(&free, &topo));
    assert!((l_free / l_clean - 1.0).abs() < 0.01, "{l_free} {l_clean}");
    // Pinned about 5 % above the value measured on 2026-12-24.
    assert!(m_free <= 1.05 * OPEN_HEMISPHERE_035, "{m_free}");
    assert!(
        m_free < 0.8 * m_held && m_free < m_taubin,
        "{m_free} {m_held} {m_taubin}"
    );
}
const OPEN_HEMISPHERE_035: f64 = 2.531;

/// Writes `$TMPDIR/medsurf_ico6_noisy.ply` (81,920 faces, noise 0.1) for the whole-process
/// speed check of docs/denoiser.md (run with `--ignored`).
#[test]
#[ignore]
fn write_speed_fixture() {
    let m = add_noise(&mesh::shapes::icosphere(6, 1.0), 0.1, 1);
    assert_eq!(m.n_faces(), 81_920);
    let path = std::env::temp_dir().join("medsurf_ico6_noisy.ply");
    mesh::io::write_mesh(&path, &m, &mesh::io::WriteOptions::default()).unwrap();
    eprintln!("wrote {}", path.display());
}

/// Ablation of the solver and G options on SharpSphere (repo) and Block (/work/shared):
/// prints MSAE, volume error and QP time per variant (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn ablation() {
    use medsurf::denoise::{GDiagonal, InitialPoint};
    let block =
        std::path::Path::new("/work/shared/data/meshes/guided_denoising/Block0.4/Original.obj");
    let mut cases = vec![("sharpsphere", sharpsphere(), Preset::ThesisSharpsphere)];
    if block.exists() {
        cases.push(("block", load_obj(block), Preset::ThesisBlock));
    }
    for (name, clean, preset) in cases {
        let noisy = add_noise(&clean, 0.1, 42);
        let base = DenoiseParams::from_preset(preset);
        let variants: Vec<(&str, DenoiseParams)> = vec![
            ("default (own-edge-first, uniform)", base),
            ("g-diagonal thesis", {
                let mut p = base;
                p.patches.g_diagonal = GDiagonal::Thesis;
                p
            }),
            ("g-diagonal own-edge-mean", {
                let mut p = base;
                p.patches.g_diagonal = GDiagonal::OwnEdgeMean;
                p
            }),
            ("initial nearest-first", {
                let mut p = base;
                p.patches.initial_point = InitialPoint::NearestFirst;
                p
            }),
            ("warm start", {
                let mut p = base;
                p.patches.warm_start = true;
                p
            }),
            ("2 restarts", {
                let mut p = base;
                p.patches.restarts = 2;
                p
            }),
        ];
        for (label, p) in variants {
            let mut m = noisy.clone();
            let r = denoise::denoise(&mut m, &p).unwrap();
            let v0 = mesh::signed_volume(&clean);
            let qp_s: f64 = r.iterations.iter().map(|i| i.qp_seconds).sum();
            eprintln!(
                "{name:12} {label:36} MSAE {:.3}  vol.err {:.5}  QP {:.2} s  nonconvex {:.3}  fractional {:.3}  median it {}",
                msae(&clean, &m),
                (mesh::signed_volume(&m) - v0).abs() / v0,
                qp_s,
                r.qp.share_nonconvex.unwrap_or(f64::NAN),
                r.qp.share_fractional,
                r.qp.median_iterations
            );
        }
    }
}
