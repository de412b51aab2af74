//! The `auto` preset: the noise pass with its prefilter chosen from the noise it meets.
//!
//! # What it measures
//! The noise level of the input, in mean edge lengths: for every vertex `v` the offset
//! `d_v = n_v · (p_v - c_v) / l` of the vertex from the centroid `c_v` of its neighbours along
//! its area-weighted normal `n_v` (`l` the mean edge length), and its robust spread
//! `sigma = 1.4826 · median |d_v - median d|`. On a smooth surface with Gaussian noise of
//! standard deviation `s` edge lengths along the normals this gives 1.0-1.1 `s` at `s` = 0.2
//! and 0.75-0.9 `s` at 0.5 (the normals themselves get noisier; measured on ten shapes,
//! docs/results.md); a clean mesh gives 0.00-0.05 (0.12 on a coarse 1,000-face nut), a
//! marching-cubes staircase about 0.25.
//!
//! # What it chooses
//! The `noise` preset, with these changes (each measured on the noisy-mesh benchmark,
//! docs/results.md "The noise-adaptive pass"):
//! - no umbrella relaxation of the spots the fold guard held back (`guard.relax_iterations` 0):
//!   on noisy inputs the guard holds back hundreds of one-step flips of slivers, and relaxing
//!   all of them flattens detail (cortex 1.11 -> 0.99 x the best peer without it);
//! - for strong noise (`sigma >= 0.27` edge lengths) the thesis' prefilter (section 5.6,
//!   3 bilateral normal + 7 vertex iterations), so that the adaptive patches start from normals
//!   the noise has not tipped over (torus knot at 0.5: 1.38 -> 0.54 x the best peer);
//! - for weak noise 2 tangential relaxation steps instead of 5: weak noise distorts the
//!   triangles little, and relaxing them further slides the faces along the surface (UV sphere
//!   at 0.2: 1.10 -> 0.98 x the best peer); strong noise keeps 5.
//!
//! Parameters the user sets explicitly are applied after this choice and win.

use super::{DenoiseParams, Preset};
use crate::mesh::{Topology, TriMesh};
use serde::Serialize;

/// The noise level at and above which the `auto` preset runs the prefilter, in mean edge lengths.
pub const STRONG_NOISE: f64 = 0.27;

/// What the `auto` preset measured on its input and chose (recorded in the report).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AutoChoice {
    /// The estimated noise level along the normals, in mean edge lengths (module docs).
    pub noise_sigma: f64,
    /// True when `noise_sigma >= STRONG_NOISE`: the prefilter runs.
    pub strong_noise: bool,
    /// Prefilter bilateral normal iterations chosen.
    pub prefilter_normal_iterations: usize,
    /// Prefilter vertex iterations chosen.
    pub prefilter_vertex_iterations: usize,
    /// Tangential relaxation steps chosen.
    pub tangential_iterations: usize,
}

/// The robust noise level of `mesh` along its normals, in mean edge lengths (module docs);
/// 0 for a mesh without faces or edges.
pub fn estimate_noise(mesh: &TriMesh) -> f64 {
    let l = crate::mesh::mean_edge_length(mesh);
    if mesh.n_faces() == 0 || !l.is_finite() || l <= 0.0 {
        return 0.0;
    }
    let topo = Topology::build(mesh);
    let pos = mesh.positions();
    let (off, ring) = super::vertex_update::vertex_rings(mesh.faces(), &topo, pos.len());
    let normals = crate::mesh::vertex_normals(mesh);
    let mut d: Vec<f64> = (0..pos.len())
        .filter_map(|v| {
            let r = &ring[off[v] as usize..off[v + 1] as usize];
            let n = normals[v];
            if r.is_empty() || n == nalgebra::Vector3::zeros() {
                return None;
            }
            let c = r.iter().fold(nalgebra::Vector3::zeros(), |s, &u| {
                s + pos[u as usize].coords
            }) / r.len() as f64;
            Some(n.dot(&(pos[v].coords - c)) / l)
        })
        .filter(|x| x.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let med = median(&mut d);
    let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
    1.4826 * median(&mut dev)
}

/// The median of a non-empty slice (reordered; the upper median for even lengths).
fn median(x: &mut [f64]) -> f64 {
    let k = x.len() / 2;
    *x.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The `auto` preset's parameters for `mesh` and what was measured (module docs).
pub fn auto_params(mesh: &TriMesh) -> (DenoiseParams, AutoChoice) {
    let mut p = DenoiseParams::from_preset(Preset::Auto);
    let sigma = estimate_noise(mesh);
    let strong = sigma >= STRONG_NOISE;
    if strong {
        p.prefilter.normal_iterations = 3;
        p.prefilter.vertex_iterations = 7;
    } else {
        p.vertex_update.tangential_iterations = 2;
    }
    let choice = AutoChoice {
        noise_sigma: sigma,
        strong_noise: strong,
        prefilter_normal_iterations: p.prefilter.normal_iterations,
        prefilter_vertex_iterations: p.prefilter.vertex_iterations,
        tangential_iterations: p.vertex_update.tangential_iterations,
    };
    (p, choice)
}

impl Preset {
    /// The preset's parameters for `mesh`: `auto` measures the mesh (and says what it chose),
    /// every other preset ignores it.
    pub fn params_for(self, mesh: &TriMesh) -> (DenoiseParams, Option<AutoChoice>) {
        match self {
            Preset::Auto => {
                let (p, c) = auto_params(mesh);
                (p, Some(c))
            }
            _ => (DenoiseParams::from_preset(self), None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    /// Moves every vertex along its normal by a seeded Gaussian of `s` mean edge lengths.
    fn with_noise(m: &TriMesh, s: f64, seed: u64) -> TriMesh {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let l = crate::mesh::mean_edge_length(m);
        let n = crate::mesh::vertex_normals(m);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let g = Normal::new(0.0, s * l).unwrap();
        let pos = m
            .positions()
            .iter()
            .zip(&n)
            .map(|(p, n)| p + n * g.sample(&mut rng))
            .collect();
        TriMesh::new(pos, m.faces().to_vec()).unwrap()
    }

    #[test]
    fn the_noise_estimate_follows_the_noise_added() {
        let clean = shapes::icosphere(4, 10.0);
        assert!(estimate_noise(&clean) < 0.03, "{}", estimate_noise(&clean));
        let mut last = 0.0;
        for s in [0.1, 0.2, 0.35, 0.5] {
            let e = estimate_noise(&with_noise(&clean, s, 7));
            assert!(
                e > last && (0.75..1.15).contains(&(e / s)),
                "noise {s}: estimate {e}"
            );
            last = e;
        }
    }

    #[test]
    fn auto_runs_the_prefilter_only_for_strong_noise() {
        let clean = shapes::icosphere(4, 10.0);
        let (weak, c) = Preset::Auto.params_for(&with_noise(&clean, 0.15, 3));
        let c = c.unwrap();
        assert!(!c.strong_noise && weak.prefilter.normal_iterations == 0);
        let (strong, c) = Preset::Auto.params_for(&with_noise(&clean, 0.5, 3));
        let c = c.unwrap();
        assert!(c.strong_noise && strong.prefilter.normal_iterations == 3);
        assert_eq!(strong.prefilter.vertex_iterations, 7);
        assert_eq!(strong.vertex_update.tangential_iterations, 5);
        // Otherwise the noise preset, without the relaxation of held-back spots and with fewer
        // tangential steps for weak noise.
        let mut noise = DenoiseParams::from_preset(Preset::Noise);
        noise.guard.relax_iterations = 0;
        assert_eq!(strong.guard, noise.guard);
        noise.vertex_update.tangential_iterations = 2;
        assert_eq!(weak, noise);
        assert!(Preset::Noise.params_for(&clean).1.is_none());
    }
}
