//! A local solver for the small dense QPs of the adaptive patches (thesis eq. 4-17).
//!
//! # What it computes
//! A first-order (KKT) point of
//!
//! ```text
//! minimise   f(u) = 1/2 u^T H u + b^T u
//! subject to 0 <= u_i <= 1,   a^T u = a0        (a_i >= 0, 0 <= a0 <= sum a_i)
//! ```
//!
//! for a symmetric (possibly indefinite) dense `H` with n up to a few hundred. The problems of
//! the denoiser are usually non-convex (`A Q A` is a Euclidean distance matrix scaled by areas),
//! so a local optimum is what is asked for, as in the author's code. [`is_second_order_point`]
//! tells whether a returned point also passes the second-order test (no feasible direction of
//! negative curvature), without changing the solve.
//!
//! # Method
//! 1. **Spectral projected gradient** (SPG; Birgin, Martinez & Raydan 2000, "Nonmonotone spectral
//!    projected gradient methods on convex sets", SIAM J. Optim. 10(4)) with the Barzilai-Borwein
//!    step and the non-monotone Armijo rule (memory 10). Because `f` is quadratic, `f` along the
//!    search direction is known in closed form from one product `H d`, so each iteration costs one
//!    matrix-vector product and two projections, and the line search is exact.
//! 2. **Newton / active-set refinement**: when the set of variables at a bound is the same in two
//!    consecutive iterations, the equality-constrained QP on the free variables is solved by
//!    null-space elimination of the variable with the largest `a_i` and a Cholesky factorisation
//!    of the reduced Hessian (when it is positive definite); the step is cut at the first bound
//!    it meets (that variable is fixed and the refinement repeats, its row and column deleted
//!    from the factor by a rank-one update, O(m^2), unless it was the eliminated variable). A
//!    face whose reduced Hessian is not positive definite is left to SPG.
//! 3. **Projection** onto `{0 <= u <= 1, a^T u = a0}`: `u_i = clip(v_i - lambda a_i, 0, 1)` with
//!    `lambda` the root of the monotone piecewise-linear `phi(lambda) = sum a_i u_i(lambda) - a0`,
//!    found by a bracketed Newton iteration with secant / bisection safeguards (Cominetti, Mascarenhas
//!    & Silva 2014, "A Newton's method for the continuous quadratic knapsack problem", Math. Prog.
//!    Comp. 6). Exact up to rounding; typically 2-4 evaluations of `phi` (in SSE2 lanes on
//!    x86-64, with the scalar code's operations and summation order).
//!
//! # Termination and tolerance
//! The KKT residual is `r(u) = || P(u - grad f(u)) - u ||_inf` (zero exactly at KKT points). The
//! solver stops when `r <= tolerance` (converged) or after `max_iterations` SPG iterations; it
//! always returns a feasible point and reports its residual and iteration counts.
//!
//! No allocation happens per solve once a [`QpWorkspace`] has grown to the largest `n`.

// Dense numerical kernels index several arrays in lockstep; NaN-aware comparisons are
// deliberate (`!(x > y)` is true for NaN).
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use serde::{Deserialize, Serialize};

/// `fn NAME / TWIN = BODY(args) -> R`: defines `NAME`, which runs `TWIN` (the
/// `#[inline(always)]` function `BODY` compiled with `#[target_feature(enable = "avx2")]`) when
/// the CPU has AVX2 (x86-64), else `BODY` as it is. The kernels given this twin add and
/// multiply element by element with no fused multiply-add (Rust never contracts `a * b + c`,
/// and AVX2 does not enable FMA), in the same order either way: only the width of the
/// registers differs, so the bits are the same on every x86-64 CPU (the tests compare them).
macro_rules! avx2_twin {
    ($(#[$meta:meta])* fn $name:ident / $twin:ident = $body:ident
        ($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty) => {
        $(#[$meta])*
        fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            if $crate::denoise::qp::has_avx2() {
                // SAFETY: the CPU has AVX2 (checked just above).
                return unsafe { $twin($($arg),*) };
            }
            $body($($arg),*)
        }

        #[doc = concat!("[`", stringify!($name), "`] compiled for AVX2.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $twin($($arg: $ty),*) -> $ret {
            $body($($arg),*)
        }
    };
}
pub(crate) use avx2_twin;

/// One QP: `min 1/2 u^T H u + b^T u  s.t.  0 <= u <= 1, a^T u = a0`.
#[derive(Debug, Clone, Copy)]
pub struct QpProblem<'a> {
    /// Number of variables.
    pub n: usize,
    /// Symmetric `n x n` matrix, row-major.
    pub h: &'a [f64],
    /// Linear term, length `n`.
    pub b: &'a [f64],
    /// Equality weights (face areas), length `n`, each `>= 0`.
    pub a: &'a [f64],
    /// Right-hand side of the equality, `0 <= a0 <= sum a`.
    pub a0: f64,
}

/// Options of [`solve_qp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// KKT tolerance on `|| P(u - grad f) - u ||_inf`.
    pub tolerance: f64,
    /// Maximum number of SPG iterations (Newton refinements are not counted).
    pub max_iterations: usize,
    /// Use the Newton / active-set refinement on the free variables.
    pub newton: bool,
    /// Try the Newton refinement only once the KKT residual is below this (an earlier try
    /// usually has the wrong active set and wastes a factorisation).
    pub newton_threshold: f64,
    /// Memory of the non-monotone line search (1 = monotone).
    pub memory: usize,
}

impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            tolerance: 1e-6,
            max_iterations: 2000,
            newton: true,
            newton_threshold: 0.5,
            memory: 10,
        }
    }
}

/// What [`solve_qp`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QpOutcome {
    /// SPG iterations.
    pub iterations: u32,
    /// Accepted Newton (active-set) steps.
    pub newton_steps: u32,
    /// Final KKT residual `|| P(u - grad f) - u ||_inf`.
    pub kkt_residual: f64,
    /// Final objective `1/2 u^T H u + b^T u`.
    pub objective: f64,
    /// `kkt_residual <= tolerance`.
    pub converged: bool,
}

/// Malformed QP data (a programming error of the caller, never of user input in the denoiser).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    /// An array has the wrong length.
    #[error("QP array `{name}` has length {len}, expected {expected}")]
    Dimension {
        name: &'static str,
        len: usize,
        expected: usize,
    },
    /// A negative or non-finite equality weight.
    #[error("QP equality weight a[{index}] = {value} must be finite and >= 0")]
    BadWeight { index: usize, value: f64 },
    /// `a0` outside `[0, sum a]`: the feasible set is empty.
    #[error("QP is infeasible: a0 = {a0} is outside [0, {total}]")]
    Infeasible { a0: f64, total: f64 },
    /// NaN or infinity in `H` or `b`.
    #[error("QP data `{name}` contains a non-finite value")]
    NonFinite { name: &'static str },
}

/// Reusable buffers of [`solve_qp`] (one per thread).
#[derive(Debug, Default, Clone)]
pub struct QpWorkspace {
    g: Vec<f64>,
    d: Vec<f64>,
    hd: Vec<f64>,
    v: Vec<f64>,
    t: Vec<f64>,
    state: Vec<i8>,
    prev_state: Vec<i8>,
    fhist: Vec<f64>,
    free: Vec<usize>,
    inv: Vec<f64>,
    a2: Vec<f64>,
    ridx: Vec<usize>,
    hp: Vec<f64>,
    ratio: Vec<f64>,
    red: Vec<f64>,
    /// Reciprocals of the diagonal of the factor in `red`.
    dinv: Vec<f64>,
    rg: Vec<f64>,
}

impl QpWorkspace {
    /// An empty workspace; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }

    fn reserve(&mut self, n: usize, memory: usize) {
        for v in [
            &mut self.g,
            &mut self.d,
            &mut self.hd,
            &mut self.v,
            &mut self.t,
            &mut self.ratio,
            &mut self.rg,
            &mut self.dinv,
            &mut self.inv,
            &mut self.a2,
        ] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.state.clear();
        self.state.resize(n, 0);
        self.prev_state.clear();
        self.prev_state.resize(n, 0);
        self.fhist.clear();
        self.fhist.reserve(memory.max(1));
        self.free.clear();
        self.free.reserve(n);
        self.ridx.clear();
        self.ridx.reserve(n);
        self.hp.clear();
        self.hp.reserve(n);
        if self.red.len() < n * n {
            self.red.resize(n * n, 0.0);
        }
    }
}

/// Euclidean projection of `v` onto `{0 <= u <= 1, a^T u = a0}`, written to `out`.
///
/// Returns the multiplier `lambda` with `out_i = clip(v_i - lambda a_i, 0, 1)`. `hint` is a
/// starting guess for `lambda` (the previous multiplier is a good one). Requires
/// `0 <= a0 <= sum a` (checked by [`solve_qp`]).
pub fn project(v: &[f64], a: &[f64], a0: f64, out: &mut [f64], hint: f64) -> f64 {
    let inv: Vec<f64> = a
        .iter()
        .map(|&x| if x > 0.0 { 1.0 / x } else { 0.0 })
        .collect();
    let a2: Vec<f64> = a.iter().map(|&x| x * x).collect();
    let total = a.iter().filter(|&&x| x > 0.0).sum();
    project_with(
        &Weights {
            a,
            inv: &inv,
            a2: &a2,
            total,
        },
        v,
        a0,
        out,
        hint,
    )
}

/// The equality weights with what the projection precomputes from them once per solve.
struct Weights<'a> {
    a: &'a [f64],
    /// `1 / a_i` (0 where `a_i = 0`).
    inv: &'a [f64],
    /// `a_i^2`.
    a2: &'a [f64],
    /// Sum of the positive `a_i`.
    total: f64,
}

fn project_with(wt: &Weights, v: &[f64], a0: f64, out: &mut [f64], hint: f64) -> f64 {
    let n = v.len();
    let (a, inv, a2, total) = (wt.a, wt.inv, wt.a2, wt.total);
    let (mut lo, mut hi) = breakpoint_range(v, a, inv);
    let eval = |lambda: f64, out: &mut [f64]| phi_and_slope(lambda, &v[..n], a, a2, &mut out[..n]);
    if total <= 0.0 {
        eval(0.0, out);
        return 0.0;
    }
    if a0 >= total {
        eval(lo, out);
        return lo;
    }
    if a0 <= 0.0 {
        eval(hi, out);
        return hi;
    }
    let (mut phi_lo, mut phi_hi) = (total, 0.0);
    let mut lambda = if hint > lo && hint < hi {
        hint
    } else {
        lo + (phi_lo - a0) * (hi - lo) / (phi_lo - phi_hi)
    };
    let tol = 1e-15 * total;
    // Which end moved last (Illinois rule against one-sided regula falsi stalls).
    let mut last_side = 0i8;
    for it in 0..400 {
        let (phi, slope) = eval(lambda, out);
        let err = phi - a0;
        if err.abs() <= tol {
            return lambda;
        }
        let side = if err > 0.0 {
            lo = lambda;
            phi_lo = phi;
            1
        } else {
            hi = lambda;
            phi_hi = phi;
            -1
        };
        if !(hi - lo > 4.0 * f64::EPSILON * (lo.abs() + hi.abs())) {
            break;
        }
        let mut next = if slope > 0.0 {
            lambda + err / slope
        } else {
            f64::NAN
        };
        if !(next > lo && next < hi) || it % 8 == 7 {
            // Secant on the bracket, halving the weight of the end that stayed (Illinois),
            // and plain bisection every 8th step.
            let (mut fl, mut fh) = (phi_lo - a0, phi_hi - a0);
            if side == last_side {
                if side > 0 {
                    fh *= 0.5;
                } else {
                    fl *= 0.5;
                }
            }
            next = lo + fl * (hi - lo) / (fl - fh);
            if !(next > lo && next < hi) || it % 8 == 7 {
                next = 0.5 * (lo + hi);
            }
        }
        last_side = side;
        if next == lambda {
            break;
        }
        lambda = next;
    }
    // Polish: with a long step (large |v|) lambda is only known to a relative precision of
    // ~1e-16, i.e. an absolute error in u of |v| 1e-16; a last Newton correction on the free
    // variables, applied to `out` directly, restores a^T u = a0 to rounding.
    let (phi, slope) = eval(lambda, out);
    let err = phi - a0;
    if slope > 0.0 && err != 0.0 {
        let c = err / slope;
        for i in 0..n {
            if a[i] > 0.0 && out[i] > 0.0 && out[i] < 1.0 {
                out[i] = (out[i] - c * a[i]).clamp(0.0, 1.0);
            }
        }
    }
    lambda
}

/// The smallest `(v_i - 1) / a_i` and the largest `v_i / a_i` over the positive `a_i` (the
/// range of `lambda` where `phi` is not constant), in four branch-free lanes (min and max are
/// exact, so the lanes give the sequential answer).
#[inline]
fn breakpoint_range(v: &[f64], a: &[f64], inv: &[f64]) -> (f64, f64) {
    let n = v.len();
    let (a, inv) = (&a[..n], &inv[..n]);
    let mut lo = [f64::INFINITY; 4];
    let mut hi = [f64::NEG_INFINITY; 4];
    let lane = |vi: f64, ai: f64, invi: f64, lo: &mut f64, hi: &mut f64| {
        let pos = ai > 0.0;
        let l = (vi - 1.0) * invi;
        let h = vi * invi;
        *lo = if pos && l < *lo { l } else { *lo };
        *hi = if pos && h > *hi { h } else { *hi };
    };
    let chunks = v
        .chunks_exact(4)
        .zip(a.chunks_exact(4))
        .zip(inv.chunks_exact(4));
    for ((vc, ac), ic) in chunks {
        for l in 0..4 {
            lane(vc[l], ac[l], ic[l], &mut lo[l], &mut hi[l]);
        }
    }
    let mut l0 = lo[0].min(lo[1]).min(lo[2].min(lo[3]));
    let mut h0 = hi[0].max(hi[1]).max(hi[2].max(hi[3]));
    for i in n - n % 4..n {
        lane(v[i], a[i], inv[i], &mut l0, &mut h0);
    }
    (l0, h0)
}

/// `phi(lambda) = sum a_i u_i(lambda)` and its slope `sum a_i^2` over the unclipped `i`, with
/// `u_i = clip(v_i - lambda a_i, 0, 1)` written to `out` (four lanes, fixed summation order;
/// on x86-64 two SSE2 registers of two lanes, with the same operations as the scalar lanes,
/// so both give the same bits).
#[inline]
fn phi_and_slope(lambda: f64, v: &[f64], a: &[f64], a2: &[f64], out: &mut [f64]) -> (f64, f64) {
    let n = v.len();
    let (a, a2, out) = (&a[..n], &a2[..n], &mut out[..n]);
    let (phi, slope) = phi_lanes(lambda, v, a, a2, out);
    let mut p_sum = (phi[0] + phi[1]) + (phi[2] + phi[3]);
    let mut s_sum = (slope[0] + slope[1]) + (slope[2] + slope[3]);
    let head = n - n % 4;
    for i in head..n {
        let w = v[i] - lambda * a[i];
        let u = w.clamp(0.0, 1.0);
        out[i] = u;
        p_sum += a[i] * u;
        s_sum += if u == w { a2[i] } else { 0.0 };
    }
    (p_sum, s_sum)
}

/// The four-lane sums of [`phi_and_slope`] over the first `4 * (n / 4)` entries (SSE2).
#[cfg(target_arch = "x86_64")]
#[inline]
fn phi_lanes(
    lambda: f64,
    v: &[f64],
    a: &[f64],
    a2: &[f64],
    out: &mut [f64],
) -> ([f64; 4], [f64; 4]) {
    use std::arch::x86_64::*;
    let n = v.len();
    let (a, a2, out) = (&a[..n], &a2[..n], &mut out[..n]);
    // SAFETY: SSE2 is part of the x86-64 baseline.
    let (lam, zero, one) = unsafe { (_mm_set1_pd(lambda), _mm_setzero_pd(), _mm_set1_pd(1.0)) };
    let (mut p01, mut p23, mut s01, mut s23) = (zero, zero, zero, zero);
    let chunks = v
        .chunks_exact(4)
        .zip(a.chunks_exact(4))
        .zip(a2.chunks_exact(4))
        .zip(out.chunks_exact_mut(4));
    for (((vc, ac), a2c), oc) in chunks {
        // SAFETY: every chunk has exactly four elements, so the unaligned two-element loads
        // and stores at offsets 0 and 2 stay inside it.
        unsafe {
            let lane = |off: usize, p: &mut __m128d, s: &mut __m128d, oc: *mut f64| {
                let av = _mm_loadu_pd(ac.as_ptr().add(off));
                let w = _mm_sub_pd(_mm_loadu_pd(vc.as_ptr().add(off)), _mm_mul_pd(lam, av));
                // max(0, w) then min(1, .): `clamp`'s results, -0 and NaN included.
                let u = _mm_min_pd(one, _mm_max_pd(zero, w));
                _mm_storeu_pd(oc.add(off), u);
                *p = _mm_add_pd(*p, _mm_mul_pd(av, u));
                let inside = _mm_cmpeq_pd(u, w);
                *s = _mm_add_pd(*s, _mm_and_pd(inside, _mm_loadu_pd(a2c.as_ptr().add(off))));
            };
            let op = oc.as_mut_ptr();
            lane(0, &mut p01, &mut s01, op);
            lane(2, &mut p23, &mut s23, op);
        }
    }
    let mut phi = [0.0f64; 4];
    let mut slope = [0.0f64; 4];
    // SAFETY: each store writes two elements of a four-element array.
    unsafe {
        _mm_storeu_pd(phi.as_mut_ptr(), p01);
        _mm_storeu_pd(phi.as_mut_ptr().add(2), p23);
        _mm_storeu_pd(slope.as_mut_ptr(), s01);
        _mm_storeu_pd(slope.as_mut_ptr().add(2), s23);
    }
    (phi, slope)
}

/// The four-lane sums of [`phi_and_slope`] over the first `4 * (n / 4)` entries.
#[cfg(not(target_arch = "x86_64"))]
#[inline]
fn phi_lanes(
    lambda: f64,
    v: &[f64],
    a: &[f64],
    a2: &[f64],
    out: &mut [f64],
) -> ([f64; 4], [f64; 4]) {
    let mut phi = [0.0f64; 4];
    let mut slope = [0.0f64; 4];
    let chunks = v
        .chunks_exact(4)
        .zip(a.chunks_exact(4))
        .zip(a2.chunks_exact(4))
        .zip(out.chunks_exact_mut(4));
    for (((vc, ac), a2c), oc) in chunks {
        for l in 0..4 {
            let w = vc[l] - lambda * ac[l];
            let u = w.clamp(0.0, 1.0);
            oc[l] = u;
            phi[l] += ac[l] * u;
            slope[l] += if u == w { a2c[l] } else { 0.0 };
        }
    }
    (phi, slope)
}

avx2_twin! {
    /// `out = H x` for symmetric `H`, as the sum of the rows `x_j H_j` over the non-zero `x_j`
    /// (in increasing `j`): the iterates and steps of these QPs are mostly zero (variables at
    /// the lower bound), so this touches a fraction of `H`.
    #[inline]
    fn matvec / matvec_avx2 = matvec_body(h: &[f64], x: &[f64], out: &mut [f64]) -> ()
}

#[inline(always)]
fn matvec_body(h: &[f64], x: &[f64], out: &mut [f64]) {
    let n = x.len();
    let out = &mut out[..n];
    out.iter_mut().for_each(|o| *o = 0.0);
    for (row, &xj) in h.chunks_exact(n).zip(x) {
        if xj != 0.0 {
            for (o, &hjk) in out.iter_mut().zip(row) {
                *o += xj * hjk;
            }
        }
    }
}

#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// True when every entry is finite: `x * 0` is 0 (or -0) for finite `x` and NaN otherwise,
/// summed in four lanes without an early exit so that the loop vectorises (every QP checks
/// its `n x n` Hessian).
#[inline]
fn all_finite(x: &[f64]) -> bool {
    let mut acc = [0.0f64; 4];
    let mut chunks = x.chunks_exact(4);
    for c in &mut chunks {
        for l in 0..4 {
            acc[l] += c[l] * 0.0;
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for &v in chunks.remainder() {
        s += v * 0.0;
    }
    s == 0.0
}

/// Validates the problem data.
fn check(p: &QpProblem, u: &[f64]) -> Result<(), QpError> {
    let n = p.n;
    for (name, len, expected) in [
        ("h", p.h.len(), n * n),
        ("b", p.b.len(), n),
        ("a", p.a.len(), n),
        ("u", u.len(), n),
    ] {
        if len != expected {
            return Err(QpError::Dimension {
                name,
                len,
                expected,
            });
        }
    }
    let mut total = 0.0;
    for (index, &value) in p.a.iter().enumerate() {
        if !(value.is_finite() && value >= 0.0) {
            return Err(QpError::BadWeight { index, value });
        }
        total += value;
    }
    if !all_finite(p.h) {
        return Err(QpError::NonFinite { name: "h" });
    }
    if !all_finite(p.b) {
        return Err(QpError::NonFinite { name: "b" });
    }
    if !(p.a0.is_finite() && p.a0 >= 0.0 && p.a0 <= total * (1.0 + 1e-12)) {
        return Err(QpError::Infeasible { a0: p.a0, total });
    }
    Ok(())
}

/// Solves one QP from the starting point in `u` (projected onto the feasible set first);
/// the result overwrites `u`.
///
/// The steps: the projection weights (`weights`), a feasible start, then spectral projected
/// gradient iterations (`spg_step`: Barzilai-Borwein step, non-monotone line search) until
/// the KKT residual (`residual`) is below the tolerance, with an active-set Newton refinement
/// (`newton_refinement`) once the active set has settled.
///
/// # Parameters
/// - `p`: the problem; `u`: start on entry, the KKT point on exit (always feasible);
/// - `params`: tolerance, iteration limit, Newton refinement, line-search memory;
/// - `ws`: reusable buffers.
///
/// # Errors
/// [`QpError`] when the arrays have the wrong lengths, contain NaN, or the set is empty.
pub fn solve_qp(
    p: &QpProblem,
    u: &mut [f64],
    params: &SolverParams,
    ws: &mut QpWorkspace,
) -> Result<QpOutcome, QpError> {
    check(p, u)?;
    let n = p.n;
    let mut out = QpOutcome::default();
    if n == 0 {
        out.converged = true;
        return Ok(out);
    }
    let memory = params.memory.max(1);
    ws.reserve(n, memory);

    // Projection weights, computed once (taken out of `ws` so that `ws` stays borrowable).
    let (inv, a2, total) = weights(p.a, ws);
    let wt = Weights {
        a: p.a,
        inv: &inv,
        a2: &a2,
        total,
    };

    // Feasible start.
    ws.v.copy_from_slice(u);
    let lambda = project_with(&wt, &ws.v, p.a0, u, 0.0);
    let mut it = Iterate {
        f: refresh(p, u, &mut ws.g),
        r: 0.0,
        alpha: 1.0,
        lambda,
        lambda_r: lambda,
    };
    it.r = residual(&wt, p.a0, u, ws, &mut it.lambda_r);
    if it.r > 0.0 {
        it.alpha = (1.0 / it.r).clamp(ALPHA_MIN, ALPHA_MAX);
    }
    ws.fhist.push(it.f);
    let mut newton_tried_for_state = false;
    set_state(u, &mut ws.prev_state);

    let mut k = 0usize;
    // `it.f`, `ws.g` and `it.r` are exact (just recomputed) at the current `u`.
    let mut fresh = true;
    while it.r > params.tolerance && k < params.max_iterations {
        k += 1;
        match spg_step(p, &wt, u, ws, &mut it, memory, params.tolerance) {
            SpgStep::Stalled | SpgStep::Converged => break,
            SpgStep::Retry => continue,
            SpgStep::Moved => fresh = false,
        }
        if k.is_multiple_of(32) {
            it.f = refresh(p, u, &mut ws.g);
        }
        if params.newton {
            set_state(u, &mut ws.state);
            if ws.state != ws.prev_state {
                std::mem::swap(&mut ws.state, &mut ws.prev_state);
                newton_tried_for_state = false;
            } else if !newton_tried_for_state && it.r < params.newton_threshold {
                newton_tried_for_state = true;
                out.newton_steps += newton_refinement(p, u, ws);
                it.f = refresh(p, u, &mut ws.g);
                it.r = residual(&wt, p.a0, u, ws, &mut it.lambda_r);
                fresh = true;
                set_state(u, &mut ws.prev_state);
                ws.fhist.clear();
                ws.fhist.push(it.f);
            }
        }
    }
    if !fresh {
        it.f = refresh(p, u, &mut ws.g);
        it.r = residual(&wt, p.a0, u, ws, &mut it.lambda_r);
    }
    ws.inv = inv;
    ws.a2 = a2;
    out.iterations = k as u32;
    out.kkt_residual = it.r;
    out.objective = it.f;
    out.converged = it.r <= params.tolerance;
    Ok(out)
}

/// Bounds of the Barzilai-Borwein step length.
const ALPHA_MIN: f64 = 1e-12;
const ALPHA_MAX: f64 = 1e8;

/// The scalars of the projected gradient loop.
struct Iterate {
    /// Objective at `u` (updated incrementally, recomputed every 32 steps).
    f: f64,
    /// KKT residual `||P(u - g) - u||_inf`.
    r: f64,
    /// Barzilai-Borwein step length.
    alpha: f64,
    /// Multiplier of the last projection of a gradient step and of a residual projection
    /// (each the warm start of the next).
    lambda: f64,
    lambda_r: f64,
}

/// The projection weights `1 / a_i` (0 where `a_i = 0`) and `a_i^2`, in the buffers taken out
/// of `ws`, and the sum of the positive `a_i`.
fn weights(a: &[f64], ws: &mut QpWorkspace) -> (Vec<f64>, Vec<f64>, f64) {
    let mut inv = std::mem::take(&mut ws.inv);
    let mut a2 = std::mem::take(&mut ws.a2);
    let mut total = 0.0;
    for i in 0..a.len() {
        inv[i] = if a[i] > 0.0 { 1.0 / a[i] } else { 0.0 };
        a2[i] = a[i] * a[i];
        if a[i] > 0.0 {
            total += a[i];
        }
    }
    (inv, a2, total)
}

/// The gradient `g = H u + b` and the objective `u^T (H u / 2 + b)`.
fn refresh(p: &QpProblem, u: &[f64], g: &mut [f64]) -> f64 {
    matvec(p.h, u, g);
    let mut f = 0.0;
    for i in 0..p.n {
        f += u[i] * (0.5 * g[i] + p.b[i]);
        g[i] += p.b[i];
    }
    f
}

/// The KKT residual `r(u) = ||P(u - g) - u||_inf` (the projection into `ws.t`, warm-started
/// and updated through `lambda_r`).
fn residual(wt: &Weights, a0: f64, u: &[f64], ws: &mut QpWorkspace, lambda_r: &mut f64) -> f64 {
    let n = u.len();
    for i in 0..n {
        ws.v[i] = u[i] - ws.g[i];
    }
    *lambda_r = project_with(wt, &ws.v, a0, &mut ws.t, *lambda_r);
    let mut r: f64 = 0.0;
    for i in 0..n {
        r = r.max((ws.t[i] - u[i]).abs());
    }
    r
}

/// What one projected gradient step did.
enum SpgStep {
    /// `u` moved; the gradient, objective, step length and history are updated.
    Moved,
    /// No descent with the Barzilai-Borwein step: retry with a unit step.
    Retry,
    /// No descent with a unit step: the residual is rounding noise.
    Stalled,
    /// The bound on the KKT residual from this step's direction is below the tolerance;
    /// `u` did not move.
    Converged,
}

/// One spectral projected gradient step: the direction `P(u - alpha g) - u`, a non-monotone
/// line search against the largest of the last `memory` objectives (exact along the
/// direction), then the gradient, objective and Barzilai-Borwein step length updated.
fn spg_step(
    p: &QpProblem,
    wt: &Weights,
    u: &mut [f64],
    ws: &mut QpWorkspace,
    it: &mut Iterate,
    memory: usize,
    tolerance: f64,
) -> SpgStep {
    let n = p.n;
    for i in 0..n {
        ws.v[i] = u[i] - it.alpha * ws.g[i];
    }
    it.lambda = project_with(wt, &ws.v, p.a0, &mut ws.t, it.lambda);
    for i in 0..n {
        ws.d[i] = ws.t[i] - u[i];
    }
    // The step's length bounds the KKT residual: |P(u - t g) - u|_2 grows with t and shrinks
    // divided by t (Calamai & More 1987, Lemma 2.2), so r(u) <= |d|_2 / min(alpha, 1). This
    // replaces a second projection per iteration.
    let dd = dot(&ws.d, &ws.d);
    it.r = dd.sqrt() / it.alpha.min(1.0);
    if it.r <= tolerance {
        return SpgStep::Converged;
    }
    let gd = dot(&ws.g, &ws.d);
    if gd >= 0.0 {
        // No descent along the projected step (rounding with a tiny or huge BB step).
        // A unit step always descends when r > 0 (g^T d <= -|d|^2); below that the
        // residual is rounding noise.
        if it.alpha == 1.0 {
            return SpgStep::Stalled;
        }
        it.alpha = 1.0;
        return SpgStep::Retry;
    }
    matvec(p.h, &ws.d, &mut ws.hd);
    let q = dot(&ws.d, &ws.hd);
    let fmax = ws.fhist.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut step = 1.0;
    if it.f + gd + 0.5 * q > fmax + 1e-4 * gd && q > 0.0 {
        step = (-gd / q).min(1.0);
    }
    if step == 1.0 {
        u.copy_from_slice(&ws.t);
    } else {
        for i in 0..n {
            u[i] += step * ws.d[i];
        }
    }
    for i in 0..n {
        ws.g[i] += step * ws.hd[i];
    }
    it.f += step * gd + 0.5 * step * step * q;
    it.alpha = if q > 0.0 {
        (dd / q).clamp(ALPHA_MIN, ALPHA_MAX)
    } else {
        ALPHA_MAX
    };
    if ws.fhist.len() == memory {
        ws.fhist.remove(0);
    }
    ws.fhist.push(it.f);
    SpgStep::Moved
}

/// Active-set refinement: Newton steps on the face of the current active set, repeated while
/// a step is cut by a bound (at most `n`). Returns the number of steps taken.
///
/// The reduced Hessian is factorised once; a step cut by a bound other than the eliminated
/// pivot removes one reduced variable, and the factor follows by deleting its row and column
/// (a rank-one update of the trailing block, O(m^2)) instead of a new factorisation.
fn newton_refinement(p: &QpProblem, u: &mut [f64], ws: &mut QpWorkspace) -> u32 {
    let mut steps = 0;
    let mut face: Option<Face> = None;
    for _ in 0..p.n {
        let f = match face.take() {
            Some(f) => f,
            None => match factor_face(p, u, ws) {
                Some(f) => f,
                None => break,
            },
        };
        match newton_step(p, u, ws, &f) {
            NewtonStep::Full => {
                steps += 1;
                break;
            }
            NewtonStep::Blocked(block) => {
                steps += 1;
                face = drop_variable(u, ws, f, block);
            }
            NewtonStep::Failed => break,
        }
    }
    steps
}

/// -1 at the lower bound, 1 at the upper bound, 0 strictly inside.
#[inline]
fn set_state(u: &[f64], s: &mut [i8]) {
    for (si, &ui) in s.iter_mut().zip(u) {
        *si = if ui <= 0.0 {
            -1
        } else if ui >= 1.0 {
            1
        } else {
            0
        };
    }
}

enum NewtonStep {
    /// Full step to the stationary point of the face.
    Full,
    /// Step cut at a bound by this variable (now fixed there).
    Blocked(usize),
    /// Not a descent direction.
    Failed,
}

/// The face of a Newton step: the free variables `ws.free`, the reduced ones `ws.ridx` (the
/// free ones but the eliminated pivot) with their ratios `ws.ratio = a_j / a_piv` and pivot
/// row `ws.hp = H_{piv j}`, and the Cholesky factor of the reduced Hessian in `ws.red`
/// (lower, row-major, `m x m`).
struct Face {
    piv: usize,
    eliminate: bool,
    m: usize,
    /// Smallest pivot the factorisation accepted (`1e-11 max|diag|`).
    min_pivot: f64,
}

/// Builds and factorises the reduced Hessian of the face `{u_i fixed for i at a bound,
/// a^T u = a0}`: null-space elimination of the free variable with the largest `a_i`,
/// `u_piv = (c - sum r_j u_j)`, so `d_piv = -sum r_j d_j`, `r_j = a_j / a_piv`. `None` when
/// nothing is free or the reduced Hessian is not clearly positive definite.
fn factor_face(p: &QpProblem, u: &[f64], ws: &mut QpWorkspace) -> Option<Face> {
    let n = p.n;
    let (h, a) = (p.h, p.a);
    ws.free.clear();
    let mut piv = usize::MAX;
    let mut amax = 0.0;
    for i in 0..n {
        if u[i] > 0.0 && u[i] < 1.0 {
            if piv == usize::MAX || a[i] > amax {
                piv = i;
                amax = a[i];
            }
            ws.free.push(i);
        }
    }
    if piv == usize::MAX {
        return None;
    }
    let eliminate = amax > 0.0;
    ws.ridx.clear();
    ws.ridx
        .extend(ws.free.iter().copied().filter(|&i| !eliminate || i != piv));
    let m = ws.ridx.len();
    if m == 0 {
        return None;
    }
    let ridx = &ws.ridx;
    let hpp = if eliminate { h[piv * n + piv] } else { 0.0 };
    ws.hp.clear();
    for (jj, &j) in ridx.iter().enumerate() {
        ws.ratio[jj] = if eliminate { a[j] / amax } else { 0.0 };
        ws.hp.push(if eliminate { h[piv * n + j] } else { 0.0 });
    }
    let (ratio, hp) = (&ws.ratio[..m], &ws.hp[..m]);
    let (red, dinv) = (&mut ws.red[..m * m], &mut ws.dinv[..m]);
    for (jj, &j) in ridx.iter().enumerate() {
        let (rj, hjp) = (ratio[jj], hp[jj]);
        let hrow = &h[j * n..(j + 1) * n];
        let out = &mut red[jj * m..jj * m + jj + 1];
        for (kk, o) in out.iter_mut().enumerate() {
            let rk = ratio[kk];
            *o = hrow[ridx[kk]] - rj * hp[kk] - rk * hjp + rj * rk * hpp;
        }
    }
    let mut dmax: f64 = 0.0;
    for j in 0..m {
        dmax = dmax.max(red[j * m + j].abs());
    }
    // Cholesky (lower) in place; fail when not clearly positive definite.
    if !cholesky(red, dinv, m, 1e-11, 0.0) {
        return None;
    }
    Some(Face {
        piv,
        eliminate,
        m,
        min_pivot: 1e-11 * dmax.max(1e-300),
    })
}

/// After a step blocked by `block`: the face without it, its factor updated in place
/// (row and column of `block` deleted), or `None` (refactorise) when `block` is the pivot,
/// another variable reached a bound too, or the updated factor has a pivot below the
/// factorisation's threshold.
fn drop_variable(u: &[f64], ws: &mut QpWorkspace, f: Face, block: usize) -> Option<Face> {
    if f.eliminate && block == f.piv {
        return None;
    }
    let still_free = ws
        .free
        .iter()
        .filter(|&&i| u[i] > 0.0 && u[i] < 1.0)
        .count();
    if still_free + 1 != ws.free.len() || f.m < 2 {
        return None;
    }
    let k = ws.ridx.iter().position(|&j| j == block)?;
    let m = f.m;
    if !cholesky_delete(&mut ws.red[..m * m], &mut ws.dinv[..m], m, k, f.min_pivot) {
        return None;
    }
    ws.free.retain(|&i| i != block);
    ws.ridx.remove(k);
    ws.hp.remove(k);
    ws.ratio.copy_within(k + 1..m, k);
    Some(Face { m: m - 1, ..f })
}

/// Deletes row and column `k` of the matrix `A = L L^T` from its lower Cholesky factor `l`
/// (row-major `m x m`), leaving the factor of the `(m-1) x (m-1)` matrix in `l` (row-major
/// `(m-1) x (m-1)`): the trailing block gets the rank-one update `L33 L33^T + l32 l32^T`
/// (Givens-like rotations, Golub & Van Loan 6.5.4), and the reciprocals of its diagonal in
/// `dinv` (as [`cholesky`] leaves them). False (and `l`, `dinv` undefined) when a new diagonal
/// entry is `<= min_pivot`.
fn cholesky_delete(l: &mut [f64], dinv: &mut [f64], m: usize, k: usize, min_pivot: f64) -> bool {
    // Rank-one update of the trailing block (rows and columns k+1..m), x = L[k+1.., k].
    for i in k + 1..m {
        let lii = l[i * m + i];
        let xi = l[i * m + k];
        let r = (lii * lii + xi * xi).sqrt();
        if !(r > min_pivot) {
            return false;
        }
        let (c, s, c_inv) = (r / lii, xi / lii, lii / r);
        l[i * m + i] = r;
        for j in i + 1..m {
            let lji = (l[j * m + i] + s * l[j * m + k]) * c_inv;
            l[j * m + k] = c * l[j * m + k] - s * lji;
            l[j * m + i] = lji;
        }
    }
    // Compact to (m-1) x (m-1), row k and column k left out (destinations never pass sources).
    let m1 = m - 1;
    for i in 0..m {
        if i == k {
            continue;
        }
        let ii = if i < k { i } else { i - 1 };
        for j in 0..=i {
            if j == k {
                continue;
            }
            let jj = if j < k { j } else { j - 1 };
            l[ii * m1 + jj] = l[i * m + j];
        }
    }
    // The diagonal from row k on changed or moved up one row.
    for i in k..m1 {
        dinv[i] = 1.0 / l[i * m1 + i];
    }
    true
}

/// One Newton step on the factorised face `f`: the reduced gradient, the direction from the
/// factor, the ratio test against the bounds, `u` updated, and `ws.g` too unless the step
/// was full (the caller then recomputes it).
/// Uses `ws.rg`, `ws.d`, `ws.hd`.
fn newton_step(p: &QpProblem, u: &mut [f64], ws: &mut QpWorkspace, f: &Face) -> NewtonStep {
    let n = p.n;
    let m = f.m;
    let gp = if f.eliminate { ws.g[f.piv] } else { 0.0 };
    for (jj, &j) in ws.ridx.iter().enumerate() {
        ws.rg[jj] = -(ws.g[j] - ws.ratio[jj] * gp);
    }
    // Solve L L^T dy = rg (rg holds -reduced gradient): forward by rows, backward by
    // columns of L^T, i.e. rows of L (contiguous), with the diagonal's reciprocals.
    let (red, dinv) = (&ws.red[..m * m], &ws.dinv[..m]);
    let y = &mut ws.rg[..m];
    for ii in 0..m {
        let s = y[ii] - dot4(&red[ii * m..ii * m + ii], &y[..ii]);
        y[ii] = s * dinv[ii];
    }
    for ii in (0..m).rev() {
        let yi = y[ii] * dinv[ii];
        y[ii] = yi;
        for (yk, &l) in y[..ii].iter_mut().zip(&red[ii * m..ii * m + ii]) {
            *yk -= l * yi;
        }
    }
    // Full-space direction.
    ws.d.iter_mut().for_each(|x| *x = 0.0);
    let mut dp = 0.0;
    for jj in 0..m {
        ws.d[ws.ridx[jj]] = y[jj];
        dp -= ws.ratio[jj] * y[jj];
    }
    if f.eliminate {
        ws.d[f.piv] = dp;
    }
    // Ratio test.
    let free = &ws.free;
    let mut tmax = 1.0;
    let mut block = usize::MAX;
    for &i in free.iter() {
        let di = ws.d[i];
        let t = if di > 0.0 {
            (1.0 - u[i]) / di
        } else if di < 0.0 {
            -u[i] / di
        } else {
            f64::INFINITY
        };
        if t < tmax {
            tmax = t;
            block = i;
        }
    }
    let gd = dot(&ws.g, &ws.d);
    if !(gd < 0.0) {
        return NewtonStep::Failed;
    }
    let t = tmax.max(0.0);
    for &i in free.iter() {
        u[i] = (u[i] + t * ws.d[i]).clamp(0.0, 1.0);
    }
    if block == usize::MAX {
        // The refinement ends here and its caller recomputes the gradient from `u`.
        return NewtonStep::Full;
    }
    u[block] = if ws.d[block] > 0.0 { 1.0 } else { 0.0 };
    // g += t H d for the next step (d is zero off the free set, which the product skips).
    matvec(p.h, &ws.d, &mut ws.hd);
    for i in 0..n {
        ws.g[i] += t * ws.hd[i];
    }
    NewtonStep::Blocked(block)
}

/// True when `H` restricted to the plane `a^T u = 0` is positive semidefinite (tested by a
/// Cholesky factorisation of the reduced Hessian with a small relative shift). Used for the
/// "share of non-convex QPs" statistic; costs O(n^3 / 6).
pub fn is_convex_on_plane(p: &QpProblem, scratch: &mut Vec<f64>) -> bool {
    let n = p.n;
    if n <= 1 {
        return true;
    }
    let (h, a) = (p.h, p.a);
    let mut piv = 0;
    for i in 0..n {
        if a[i] > a[piv] {
            piv = i;
        }
    }
    let eliminate = a[piv] > 0.0;
    let m = if eliminate { n - 1 } else { n };
    scratch.clear();
    scratch.resize(m * m + m, 0.0);
    let idx = |jj: usize| if !eliminate || jj < piv { jj } else { jj + 1 };
    let ratio = |j: usize| if eliminate { a[j] / a[piv] } else { 0.0 };
    let hpp = h[piv * n + piv];
    for jj in 0..m {
        let j = idx(jj);
        let rj = ratio(j);
        for kk in 0..=jj {
            let k = idx(kk);
            let rk = ratio(k);
            let v = if eliminate {
                h[j * n + k] - rj * h[k * n + piv] - rk * h[j * n + piv] + rj * rk * hpp
            } else {
                h[j * n + k]
            };
            scratch[jj * m + kk] = v;
        }
    }
    let (l, dinv) = scratch.split_at_mut(m * m);
    cholesky(l, dinv, m, 0.0, 1e-10)
}

/// True when the feasible point `u` (a KKT point, such as [`solve_qp`] returns) passes the
/// second-order test: `H` is positive semidefinite on the directions that keep every variable
/// at a bound where it is and `a^T u = a0` (the reduced Hessian on the free variables,
/// `0 < u_i < 1`), tested by a Cholesky factorisation with a small relative shift, as
/// [`is_convex_on_plane`] tests the whole plane. With strictly complementary multipliers a KKT
/// point that passes is a local minimiser; one that fails has a feasible direction of negative
/// curvature (a saddle point). Reads only `p` and `u`; costs O(m^3 / 6) for `m` free variables.
pub fn is_second_order_point(p: &QpProblem, u: &[f64], scratch: &mut Vec<f64>) -> bool {
    let n = p.n;
    let (h, a) = (p.h, p.a);
    let free: Vec<usize> = (0..n.min(u.len()))
        .filter(|&i| u[i] > 0.0 && u[i] < 1.0)
        .collect();
    let Some(&first) = free.first() else {
        return true;
    };
    // Eliminate the free variable with the largest weight through the equality.
    let mut piv = first;
    for &i in &free {
        if a[i] > a[piv] {
            piv = i;
        }
    }
    let eliminate = a[piv] > 0.0;
    let rest: Vec<usize> = free
        .iter()
        .copied()
        .filter(|&i| !eliminate || i != piv)
        .collect();
    let m = rest.len();
    if m == 0 {
        return true;
    }
    let ratio = |j: usize| if eliminate { a[j] / a[piv] } else { 0.0 };
    let hpp = h[piv * n + piv];
    scratch.clear();
    scratch.resize(m * m + m, 0.0);
    for (jj, &j) in rest.iter().enumerate() {
        let rj = ratio(j);
        for (kk, &k) in rest.iter().enumerate().take(jj + 1) {
            let rk = ratio(k);
            scratch[jj * m + kk] = if eliminate {
                h[j * n + k] - rj * h[k * n + piv] - rk * h[j * n + piv] + rj * rk * hpp
            } else {
                h[j * n + k]
            };
        }
    }
    let (l, dinv) = scratch.split_at_mut(m * m);
    cholesky(l, dinv, m, 0.0, 1e-10)
}

avx2_twin! {
    /// In-place Cholesky factorisation (lower, row-major, rows contiguous) of the symmetric
    /// `m x m` matrix whose lower triangle is in `l`, with the reciprocals of the factor's
    /// diagonal in `dinv` (the divisions of the off-diagonal entries become multiplications,
    /// off the dependency chain of the row). Fails (false) when a pivot is
    /// `<= rel_min * max|diag|`; `rel_shift * max|diag|` is added to the diagonal first.
    fn cholesky / cholesky_avx2 = cholesky_body(
        l: &mut [f64],
        dinv: &mut [f64],
        m: usize,
        rel_min: f64,
        rel_shift: f64,
    ) -> bool
}

#[inline(always)]
fn cholesky_body(l: &mut [f64], dinv: &mut [f64], m: usize, rel_min: f64, rel_shift: f64) -> bool {
    let dinv = &mut dinv[..m];
    let mut dmax: f64 = 0.0;
    for j in 0..m {
        dmax = dmax.max(l[j * m + j].abs());
    }
    let dmax = dmax.max(1e-300);
    let (min_pivot, shift) = (rel_min * dmax, rel_shift * dmax);
    for i in 0..m {
        let (done, rest) = l.split_at_mut(i * m);
        let row_i = &mut rest[..m];
        for j in 0..i {
            let row_j = &done[j * m..j * m + j];
            let s = row_i[j] - dot4(&row_i[..j], row_j);
            row_i[j] = s * dinv[j];
        }
        let s = row_i[i] + shift - dot4(&row_i[..i], &row_i[..i]);
        if !(s > min_pivot) {
            return false;
        }
        let d = s.sqrt();
        row_i[i] = d;
        dinv[i] = 1.0 / d;
    }
    true
}

/// Whether the CPU has AVX2, for the kernels that [`avx2_twin`] gives a copy compiled for it.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// Dot product with four accumulators (vectorises; fixed summation order).
#[inline(always)]
fn dot4(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut acc = [0.0f64; 4];
    let mut xc = x.chunks_exact(4);
    let mut yc = y.chunks_exact(4);
    for (a, b) in (&mut xc).zip(&mut yc) {
        acc[0] += a[0] * b[0];
        acc[1] += a[1] * b[1];
        acc[2] += a[2] * b[2];
        acc[3] += a[3] * b[3];
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (a, b) in xc.remainder().iter().zip(yc.remainder()) {
        s += a * b;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 copies of the kernels give the plain kernels' bits (no fused multiply-add,
    /// the same order of operations), on sizes with and without a remainder of the lanes.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_kernels_give_the_same_bits() {
        if !has_avx2() {
            return;
        }
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in [1usize, 3, 4, 7, 20, 37, 100] {
            // A symmetric positive definite matrix B B^T + n I, and a half-zero vector.
            let b: Vec<f64> = (0..n * n).map(|_| rng.random::<f64>() - 0.5).collect();
            let mut h = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    h[i * n + j] = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum::<f64>()
                        + if i == j { n as f64 } else { 0.0 };
                }
            }
            let x: Vec<f64> = (0..n)
                .map(|i| if i % 2 == 0 { rng.random::<f64>() } else { 0.0 })
                .collect();
            let (mut y0, mut y1) = (vec![0.0; n], vec![0.0; n]);
            matvec_body(&h, &x, &mut y0);
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { matvec_avx2(&h, &x, &mut y1) };
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&y0), bits(&y1), "matvec, n = {n}");
            let (mut l0, mut l1) = (h.clone(), h.clone());
            let (mut d0, mut d1) = (vec![0.0; n], vec![0.0; n]);
            assert!(cholesky_body(&mut l0, &mut d0, n, 1e-11, 0.0));
            // SAFETY: as above.
            assert!(unsafe { cholesky_avx2(&mut l1, &mut d1, n, 1e-11, 0.0) });
            assert_eq!(bits(&l0), bits(&l1), "cholesky, n = {n}");
            assert_eq!(bits(&d0), bits(&d1), "cholesky's reciprocals, n = {n}");
        }
    }

    #[test]
    fn projection_is_feasible_and_idempotent() {
        let v = [0.3, -2.0, 5.0, 0.7, 0.1];
        let a = [1.0, 2.0, 0.5, 0.0, 1.5];
        let a0 = 1.2;
        let mut u = [0.0; 5];
        project(&v, &a, a0, &mut u, 0.0);
        let s: f64 = u.iter().zip(&a).map(|(x, y)| x * y).sum();
        assert!((s - a0).abs() < 1e-13, "{s}");
        assert!(u.iter().all(|&x| (0.0..=1.0).contains(&x)));
        let mut w = [0.0; 5];
        project(&u, &a, a0, &mut w, 0.0);
        for i in 0..5 {
            assert!((u[i] - w[i]).abs() < 1e-13);
        }
    }

    #[test]
    fn cholesky_delete_matches_a_new_factorisation() {
        // A = B B^T + I for a fixed B: positive definite.
        let m = 7;
        let b: Vec<f64> = (0..m * m)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) / 3.0)
            .collect();
        let mut a = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                a[i * m + j] = (0..m).map(|k| b[i * m + k] * b[j * m + k]).sum::<f64>();
            }
            a[i * m + i] += 1.0;
        }
        let mut dinv = vec![0.0; m];
        for k in 0..m {
            let mut l = a.clone();
            assert!(cholesky(&mut l, &mut dinv, m, 1e-11, 0.0));
            for i in 0..m {
                assert_eq!(dinv[i], 1.0 / l[i * m + i]);
            }
            assert!(cholesky_delete(&mut l, &mut dinv, m, k, 0.0));
            let keep: Vec<usize> = (0..m).filter(|&i| i != k).collect();
            let m1 = m - 1;
            let mut r = vec![0.0; m1 * m1];
            for (ii, &i) in keep.iter().enumerate() {
                for (jj, &j) in keep.iter().enumerate() {
                    r[ii * m1 + jj] = a[i * m + j];
                }
            }
            assert!(cholesky(&mut r, &mut dinv, m1, 1e-11, 0.0));
            for ii in 0..m1 {
                for jj in 0..=ii {
                    let (x, y) = (l[ii * m1 + jj], r[ii * m1 + jj]);
                    assert!((x - y).abs() < 1e-12 * (1.0 + y.abs()), "k {k}: {x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn rejects_bad_data() {
        let h = [1.0];
        let mut u = [0.0];
        let p = QpProblem {
            n: 1,
            h: &h,
            b: &[0.0],
            a: &[1.0],
            a0: 2.0,
        };
        let e = solve_qp(
            &p,
            &mut u,
            &SolverParams::default(),
            &mut QpWorkspace::new(),
        );
        assert!(matches!(e, Err(QpError::Infeasible { .. })));
    }

    #[test]
    fn non_finite_hessian_or_linear_term_is_rejected() {
        let n = 5;
        for (which, at) in [(0, 0), (0, 7), (0, 24), (1, 1), (1, 4)] {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut h = vec![0.0; n * n];
                for i in 0..n {
                    h[i * n + i] = -3.5 + i as f64;
                }
                let mut b = vec![-1e300, 2.0, 0.0, -0.0, 1e-300];
                if which == 0 {
                    h[at] = bad;
                } else {
                    b[at] = bad;
                }
                let p = QpProblem {
                    n,
                    h: &h,
                    b: &b,
                    a: &[1.0; 5],
                    a0: 1.0,
                };
                let mut u = [0.2; 5];
                let e = solve_qp(
                    &p,
                    &mut u,
                    &SolverParams::default(),
                    &mut QpWorkspace::new(),
                );
                let name = if which == 0 { "h" } else { "b" };
                assert_eq!(
                    e.unwrap_err(),
                    QpError::NonFinite { name },
                    "{name}[{at}] = {bad}"
                );
            }
        }
        // Finite extremes pass the check.
        assert!(all_finite(&[
            f64::MAX,
            -f64::MAX,
            -0.0,
            f64::MIN_POSITIVE,
            1.0
        ]));
    }
}
