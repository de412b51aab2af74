//! The windowed sinc low-pass filter of vertex positions (Taubin, Zhang & Golub 1996), the
//! smoothing 3D Slicer applies by default (VTK's `vtkWindowedSincPolyDataFilter`).
//!
//! # What it computes
//! `x <- f(K) x` for the uniform Laplacian `K = I - W` (`W` averages each vertex's one-ring), with
//! `f` the Chebyshev expansion, to order `iterations`, of a Hamming-windowed ideal low-pass with
//! pass-band frequency `k_pb` (`passband`, in `(0, 2)`):
//!
//! ```text
//! f(k) = sum_{i=0..N} c_i T_i(1 - k / 2),   c_0 = w_0 (theta + s) / pi,
//! c_i = 2 w_i sin(i (theta + s)) / (i pi),  theta = acos(1 - k_pb / 2),
//! w_i = 0.355768 + 0.487396 cos(t) + 0.144232 cos(2 t) + 0.012604 cos(3 t),  t = i pi / (N + 1)
//! ```
//!
//! (Taubin, Zhang & Golub, "Optimal surface smoothing as filter design", ECCV 1996, eq. 13 and
//! section 5). The window is Nuttall's, the default of VTK since 9.1 (the paper and older VTK
//! use Hamming's, `0.54 + 0.46 cos(t)`). The offset `s` is VTK's: Newton steps on
//! `f(k_pb) = 1` until it holds to 1e-3, so that low frequencies pass unchanged and the surface
//! does not shrink. The polynomial is applied with the three-term recurrence
//! `T_{i+1}(M) x = 2 M T_i(M) x - T_{i-1}(M) x`, `M = I - K / 2`: one umbrella product per
//! order. Held vertices keep their positions but take part in the recurrence (as VTK's fixed
//! vertices do); a vertex without neighbours stays.
//!
//! A smaller pass band smooths more: 0.1 is VTK's default (about Taubin's lambda 0.5, mu -0.53),
//! 0.01 the "smoothing factor 0.5" of 3D Slicer's surface export.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// The Chebyshev coefficients `c_0..=c_N` of the windowed sinc filter of order `iterations`
/// with pass band `passband` (module docs: Nuttall window), with VTK's Newton search for the
/// offset.
pub fn windowed_sinc_coefficients(iterations: usize, passband: f64) -> Vec<f64> {
    let n = iterations.max(1);
    let pi = std::f64::consts::PI;
    let theta = (1.0 - 0.5 * passband).acos();
    let w: Vec<f64> = (0..=n)
        .map(|i| {
            let t = i as f64 * pi / (n as f64 + 1.0);
            0.355768 + 0.487396 * t.cos() + 0.144232 * (2.0 * t).cos() + 0.012604 * (3.0 * t).cos()
        })
        .collect();
    let coefficients = |s: f64| -> Vec<f64> {
        (0..=n)
            .map(|i| {
                if i == 0 {
                    w[0] * (theta + s) / pi
                } else {
                    2.0 * w[i] * (i as f64 * (theta + s)).sin() / (i as f64 * pi)
                }
            })
            .collect()
    };
    let mut s = 0.0;
    let mut c = coefficients(s);
    if n < 2 {
        return c;
    }
    for _ in 0..500 {
        // The derivative's Chebyshev coefficients (d/dx of sum c_i T_i(x)).
        let mut d = vec![0.0; n + 1];
        d[n - 2] = 2.0 * (n as f64 - 1.0) * c[n - 1];
        for i in (0..n.saturating_sub(2)).rev() {
            d[i] = d[i + 2] + 2.0 * (i as f64 + 1.0) * c[i + 1];
        }
        let (mut f, mut fp) = (0.0, 0.0);
        for i in 0..=n {
            let t = (i as f64 * theta).cos();
            f += c[i] * t;
            fp += d[i] * t;
        }
        if (f - 1.0).abs() < 1e-3 || fp == 0.0 || !fp.is_finite() {
            break;
        }
        s -= (f - 1.0) / fp;
        c = coefficients(s);
    }
    c
}

/// Applies the windowed sinc filter (module docs) to `pos` over the vertex rings `(offsets,
/// list)` (CSR, each vertex's distinct neighbours); vertices with `held[v]` keep their
/// positions. Deterministic for any thread count.
pub fn windowed_sinc(
    pos: &mut [Point3<f64>],
    (off, ring): (&[u32], &[u32]),
    held: &[bool],
    iterations: usize,
    passband: f64,
) {
    let c = windowed_sinc_coefficients(iterations, passband);
    let nv = pos.len();
    // M x = x - (x - mean of the ring) / 2; a vertex without neighbours has M x = x / 2 + x / 2.
    let apply_m = |x: &[Vector3<f64>], out: &mut [Vector3<f64>]| {
        out.par_iter_mut().enumerate().for_each(|(v, o)| {
            let r = &ring[off[v] as usize..off[v + 1] as usize];
            *o = if r.is_empty() {
                x[v]
            } else {
                let mean =
                    r.iter().fold(Vector3::zeros(), |s, &u| s + x[u as usize]) / r.len() as f64;
                x[v] - (x[v] - mean) * 0.5
            };
        });
    };
    let mut t0: Vec<Vector3<f64>> = pos.iter().map(|p| p.coords).collect();
    let mut t1 = vec![Vector3::zeros(); nv];
    apply_m(&t0, &mut t1);
    let mut acc: Vec<Vector3<f64>> = t0
        .iter()
        .zip(&t1)
        .map(|(a, b)| a * c[0] + b * c[1])
        .collect();
    let mut t2 = vec![Vector3::zeros(); nv];
    for &ci in &c[2..] {
        apply_m(&t1, &mut t2);
        t2.par_iter_mut()
            .zip(t0.par_iter())
            .zip(acc.par_iter_mut())
            .for_each(|((m, &x0), a)| {
                *m = *m * 2.0 - x0;
                *a += *m * ci;
            });
        // (t0, t1, t2) <- (t1, t2, t0)
        std::mem::swap(&mut t0, &mut t1);
        std::mem::swap(&mut t1, &mut t2);
    }
    for ((p, a), &h) in pos.iter_mut().zip(&acc).zip(held) {
        if !h {
            *p = Point3::from(*a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Topology, shapes};

    fn rings(m: &crate::mesh::TriMesh) -> (Vec<u32>, Vec<u32>) {
        let topo = Topology::build(m);
        crate::denoise::vertex_update::vertex_rings(m.faces(), &topo, m.n_vertices())
    }

    /// `f(k)` of the coefficients: the filter's response to the Laplacian eigenvalue `k`.
    fn response(c: &[f64], k: f64) -> f64 {
        let x = 1.0 - 0.5 * k;
        let (mut t0, mut t1) = (1.0, x);
        let mut f = c[0] + c[1] * x;
        for &ci in &c[2..] {
            let t2 = 2.0 * x * t1 - t0;
            f += ci * t2;
            (t0, t1) = (t1, t2);
        }
        f
    }

    #[test]
    fn the_response_passes_low_frequencies_and_stops_high_ones() {
        for pb in [0.01, 0.1] {
            let c = windowed_sinc_coefficients(20, pb);
            assert!((response(&c, pb) - 1.0).abs() < 1e-3, "pass band {pb}");
            assert!(
                (response(&c, 0.0) - 1.0).abs() < 0.02,
                "pass band {pb}: {}",
                response(&c, 0.0)
            );
            // The Nuttall window's transition band is wide and its stop band deep: by k = 1.5
            // (0.8 of the way to the highest frequency, 2) nothing passes.
            for k in [1.5, 2.0] {
                assert!(
                    response(&c, k).abs() < 1e-3,
                    "pass band {pb}, k {k}: {}",
                    response(&c, k)
                );
            }
        }
        // The smaller pass band smooths more: about half the response at k = 0.3 (0.52
        // against 0.92).
        let (narrow, wide) = (
            windowed_sinc_coefficients(20, 0.01),
            windowed_sinc_coefficients(20, 0.1),
        );
        for k in [0.3, 0.6, 1.0] {
            assert!(response(&narrow, k) < 0.6 * response(&wide, k), "k {k}");
        }
    }

    #[test]
    fn it_removes_noise_without_shrinking_and_holds_held_vertices() {
        let clean = shapes::icosphere(4, 10.0);
        let mut pos = clean.positions().to_vec();
        // A deterministic zig-zag along the normal (the highest frequencies).
        for (v, p) in pos.iter_mut().enumerate() {
            let s = if (v * 2_654_435_761) % 7 < 3 {
                0.3
            } else {
                -0.2
            };
            *p += p.coords.normalize() * s;
        }
        let noisy = pos.clone();
        let (off, ring) = rings(&clean);
        let mut held = vec![false; pos.len()];
        held[5] = true;
        windowed_sinc(&mut pos, (&off, &ring), &held, 20, 0.1);
        assert_eq!(pos[5], noisy[5]);
        let radial = |p: &[Point3<f64>]| -> (f64, f64) {
            let r: Vec<f64> = p.iter().map(|q| q.coords.norm()).collect();
            let mean = r.iter().sum::<f64>() / r.len() as f64;
            let sd = (r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / r.len() as f64).sqrt();
            (mean, sd)
        };
        let (m0, s0) = radial(&noisy);
        let (m1, s1) = radial(&pos);
        assert!(s1 < 0.4 * s0, "roughness {s0} -> {s1}");
        assert!((m1 - m0).abs() < 0.01 * m0, "mean radius {m0} -> {m1}");
    }
}
