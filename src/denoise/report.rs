//! What a denoising pass reports: QP statistics, per-iteration times, guard and volume.

use super::{DenoiseParams, guard, patches, volume};
use serde::Serialize;

/// Statistics of the QPs of one external iteration (or of all).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct QpStats {
    /// Number of QPs solved.
    pub count: usize,
    /// Mean number of variables.
    pub mean_n: f64,
    /// Maximum number of variables.
    pub max_n: usize,
    /// SPG iterations: mean, median, maximum (restarts included).
    pub mean_iterations: f64,
    pub median_iterations: u32,
    pub max_iterations: u32,
    /// Mean accepted Newton (active-set) steps.
    pub mean_newton_steps: f64,
    /// Share of QPs whose Hessian is not positive semidefinite on the constraint plane
    /// (`None` when not measured).
    pub share_nonconvex: Option<f64>,
    /// Share of memberships strictly between 0 and 1.
    pub share_fractional: f64,
    /// Largest final KKT residual.
    pub max_kkt_residual: f64,
    /// QPs that hit the iteration limit before the tolerance.
    pub not_converged: usize,
}

impl QpStats {
    pub(super) fn from_faces(stats: &[patches::FaceQpStat], convexity: bool) -> QpStats {
        let count = stats.len();
        if count == 0 {
            return QpStats::default();
        }
        let mut its: Vec<u32> = stats.iter().map(|s| s.iterations).collect();
        its.sort_unstable();
        let nsum: u64 = stats.iter().map(|s| s.n as u64).sum();
        let frac: u64 = stats.iter().map(|s| s.fractional as u64).sum();
        QpStats {
            count,
            mean_n: nsum as f64 / count as f64,
            max_n: stats.iter().map(|s| s.n as usize).max().unwrap_or(0),
            mean_iterations: its.iter().map(|&x| x as f64).sum::<f64>() / count as f64,
            median_iterations: its[count / 2],
            max_iterations: its[count - 1],
            mean_newton_steps: stats.iter().map(|s| s.newton_steps as f64).sum::<f64>()
                / count as f64,
            share_nonconvex: convexity
                .then(|| stats.iter().filter(|s| s.nonconvex).count() as f64 / count as f64),
            share_fractional: if nsum > 0 {
                frac as f64 / nsum as f64
            } else {
                0.0
            },
            max_kkt_residual: stats.iter().map(|s| s.kkt_residual).fold(0.0, f64::max),
            not_converged: stats.iter().filter(|s| !s.converged).count(),
        }
    }
}

/// Times and QP statistics of one external iteration.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct IterationReport {
    pub geometry_seconds: f64,
    pub neighborhood_seconds: f64,
    pub qp_seconds: f64,
    pub patch_filter_seconds: f64,
    pub bilateral_seconds: f64,
    pub vertex_update_seconds: f64,
    /// sigma_c used by the bilateral filter (mean edge lengths).
    pub sigma_c: f64,
    pub qp: QpStats,
}

/// What [`denoise`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DenoiseReport {
    /// The parameters used.
    pub params: DenoiseParams,
    pub n_vertices: usize,
    pub n_faces: usize,
    /// The input's mean edge length (the normalisation scale).
    pub mean_edge_length: f64,
    pub prefilter_seconds: f64,
    pub iterations: Vec<IterationReport>,
    /// QP statistics over all external iterations.
    pub qp: QpStats,
    /// What the fold guard prevented (`None` when it was off).
    pub guard: Option<guard::GuardReport>,
    /// What the volume correction did (`None` when it was off).
    pub volume: Option<volume::VolumeReport>,
    /// Closed components smaller than the patch neighbourhoods (a few voxels: speckle islands,
    /// pieces of a sub-voxel wire), smoothed by Taubin's filter and rescaled to their volume
    /// instead of by the adaptive patches (with `volume: local` only; see `denoise::volume`).
    pub small_components: usize,
    /// Vertices in those components.
    pub small_component_vertices: usize,
    /// Time of the end of the pass: the fold guard's crossing checks, relaxation, volume
    /// correction (the per-step checks are in each iteration's `vertex_update_seconds`).
    pub guard_and_volume_seconds: f64,
    pub total_seconds: f64,
    /// What the `auto` preset measured and chose (`None` for the other presets; set by the
    /// caller of [`super::denoise`], which chose the parameters).
    pub auto: Option<super::adapt::AutoChoice>,
}
