//! Bilateral normal filtering (thesis eq. 5-2, Algorithm 9; Zheng, Fu, Au & Tai 2011,
//! "Bilateral normal filtering for mesh denoising", IEEE TVCG 17(10)).

use super::patches::Neighborhoods;
use crate::mesh::geometry::normalize_or;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// The spatial kernel width sigma_c of eq. 5-2: the mean distance between the centroids of
/// edge-adjacent faces ([`crate::mesh::geometry::mean_adjacent_centroid_distance`]), 1 when no
/// face has a neighbour.
pub fn mean_adjacent_centroid_distance(
    centroids: &[Point3<f64>],
    face_neighbors: &[[u32; 3]],
) -> f64 {
    crate::mesh::geometry::mean_adjacent_centroid_distance(centroids, face_neighbors).unwrap_or(1.0)
}

/// Bilateral normal filtering over the neighbourhoods, `iterations` times.
///
/// # What it computes
/// `n_k <- normalise( sum_j a_j Kc(|c_k - c_j|) Ks(|n_k - n_j|) n_j )` over every face `j` of the
/// neighbourhood of `k` (the face itself included), with Gaussian kernels
/// `K(x) = exp(-x^2 / (2 sigma^2))` (eq. 5-2). The memberships are not used.
///
/// # Parameters
/// `sigma_c`: spatial width (normalised units); `sigma_s`: normal-difference width (0.35 in the
/// thesis).
pub fn bilateral_filter(
    nb: &Neighborhoods,
    areas: &[f64],
    centroids: &[Point3<f64>],
    normals: &mut Vec<Vector3<f64>>,
    sigma_c: f64,
    sigma_s: f64,
    iterations: usize,
) {
    let ic = -0.5 / (sigma_c * sigma_c);
    let is = -0.5 / (sigma_s * sigma_s);
    let mut next = vec![Vector3::zeros(); normals.len()];
    for _ in 0..iterations {
        let cur = &*normals;
        next.par_iter_mut().enumerate().for_each(|(k, out)| {
            let ck = centroids[k];
            let nk = cur[k];
            let mut s = Vector3::zeros();
            for &f in nb.row(k) {
                let f = f as usize;
                let dc = (centroids[f] - ck).norm_squared();
                let ds = (cur[f] - nk).norm_squared();
                let w = areas[f] * (ic * dc + is * ds).exp();
                s += cur[f] * w;
            }
            *out = normalize_or(s, nk);
        });
        std::mem::swap(normals, &mut next);
    }
}
