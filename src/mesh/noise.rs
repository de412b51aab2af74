//! Synthetic noise for denoising experiments.
//!
//! What it computes: [`add_noise`] moves every vertex (or, for impulsive noise, a random
//! fraction of them) by `sigma * mean_edge_length * N(0, 1)` along its area-weighted unit
//! vertex normal (thesis eq. 6-9) or along a uniformly random unit direction. Faces and vertex
//! order are unchanged. The random stream is ChaCha8 seeded with `seed`, consumed in vertex
//! order, so the same seed gives the same bytes on every machine and thread count.
//!
//! References: the noise model of the denoising literature used in Hurtado (2018), chapter 7
//! (Gaussian noise with standard deviation proportional to the mean edge length), e.g. Zheng
//! et al., "Bilateral normal filtering for mesh denoising", IEEE TVCG 2011.

use crate::mesh::{TriMesh, mean_edge_length, vertex_normals};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, UnitSphere};

/// Direction of the displacement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseDirection {
    /// Along the area-weighted vertex normal (the usual benchmark noise).
    #[default]
    Normal,
    /// Along a uniformly random unit direction, drawn per vertex.
    Random,
}

/// Parameters of [`add_noise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseParams {
    /// Standard deviation in units of the mean edge length (for example 0.1); >= 0.
    pub sigma: f64,
    /// Displacement direction.
    pub direction: NoiseDirection,
    /// Seed of the ChaCha8 random stream.
    pub seed: u64,
    /// Impulsive noise: only this fraction of the vertices (in (0, 1]) moves, chosen at
    /// random; `None` moves every vertex.
    pub impulsive: Option<f64>,
}

impl Default for NoiseParams {
    fn default() -> Self {
        NoiseParams {
            sigma: 0.1,
            direction: NoiseDirection::Normal,
            seed: 0,
            impulsive: None,
        }
    }
}

/// Errors of [`add_noise`]: parameters out of range.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum NoiseError {
    /// `sigma` is negative or not finite.
    #[error("noise sigma must be a finite number >= 0, got {0}")]
    BadSigma(f64),
    /// The impulsive fraction is outside (0, 1].
    #[error("impulsive fraction must be in (0, 1], got {0}")]
    BadFraction(f64),
}

impl NoiseParams {
    /// Checks the ranges of `sigma` and `impulsive`.
    pub fn validate(&self) -> Result<(), NoiseError> {
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(NoiseError::BadSigma(self.sigma));
        }
        if let Some(f) = self.impulsive
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(NoiseError::BadFraction(f));
        }
        Ok(())
    }
}

/// Returns a copy of `mesh` with noise added (see the module documentation).
///
/// Parameters: `params.sigma` in mean edge lengths, `direction`, `seed`, `impulsive`.
/// With `impulsive = Some(f)`, exactly `round(f * n)` vertices (at least one) move, chosen
/// by a seeded partial Fisher-Yates shuffle. Vertices with no faces (zero normal) do not move
/// under normal noise.
pub fn add_noise(mesh: &TriMesh, params: &NoiseParams) -> Result<TriMesh, NoiseError> {
    params.validate()?;
    let mut out = mesh.clone();
    let n = mesh.n_vertices();
    if n == 0 {
        return Ok(out);
    }
    let scale = params.sigma * mean_edge_length(mesh);
    let normals = match params.direction {
        NoiseDirection::Normal => vertex_normals(mesh),
        NoiseDirection::Random => Vec::new(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let moving: Vec<u32> = match params.impulsive {
        None => (0..n as u32).collect(),
        Some(f) => {
            let k = ((f * n as f64).round() as usize).clamp(1, n);
            let mut idx: Vec<u32> = (0..n as u32).collect();
            for i in 0..k {
                let j = rng.random_range(i..n);
                idx.swap(i, j);
            }
            idx.truncate(k);
            idx.sort_unstable();
            idx
        }
    };
    let pos = out.positions_mut();
    for &v in &moving {
        let g: f64 = StandardNormal.sample(&mut rng);
        let dir = match params.direction {
            NoiseDirection::Normal => normals[v as usize],
            NoiseDirection::Random => {
                let d: [f64; 3] = UnitSphere.sample(&mut rng);
                Vector3::new(d[0], d[1], d[2])
            }
        };
        pos[v as usize] += dir * (scale * g);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn same_seed_same_mesh_faces_unchanged() {
        let m = shapes::icosphere(3, 1.0);
        let p = NoiseParams {
            sigma: 0.2,
            seed: 3,
            ..Default::default()
        };
        let a = add_noise(&m, &p).unwrap();
        let b = add_noise(&m, &p).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.faces(), m.faces());
        let c = add_noise(&m, &NoiseParams { seed: 4, ..p }).unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn impulsive_moves_the_fraction() {
        let m = shapes::icosphere(3, 1.0);
        let p = NoiseParams {
            impulsive: Some(0.1),
            direction: NoiseDirection::Random,
            ..Default::default()
        };
        let a = add_noise(&m, &p).unwrap();
        let moved = a
            .positions()
            .iter()
            .zip(m.positions())
            .filter(|(x, y)| x != y)
            .count();
        let expect = (0.1 * m.n_vertices() as f64).round() as usize;
        assert_eq!(moved, expect);
    }

    #[test]
    fn bad_params_rejected() {
        let m = shapes::cube(1.0);
        for p in [
            NoiseParams {
                sigma: -1.0,
                ..Default::default()
            },
            NoiseParams {
                sigma: f64::NAN,
                ..Default::default()
            },
            NoiseParams {
                impulsive: Some(0.0),
                ..Default::default()
            },
            NoiseParams {
                impulsive: Some(1.5),
                ..Default::default()
            },
        ] {
            assert!(add_noise(&m, &p).is_err());
        }
    }
}
