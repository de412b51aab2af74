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

/// Running totals of per-face QP statistics, from which [`QpStats`] is made without keeping a
/// record per face (40 bytes per face and iteration: 80 MB for a pass of two iterations over a
/// million faces). Every total is an integer count or a maximum, so merging the tallies of
/// chunks in any grouping gives the same statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QpTally {
    count: usize,
    n_sum: u64,
    max_n: u32,
    fractional: u64,
    iterations_sum: u64,
    newton_sum: u64,
    /// QPs per number of SPG iterations (index), for the median and the maximum.
    iterations_hist: Vec<u64>,
    nonconvex: usize,
    max_kkt_residual: f64,
    not_converged: usize,
}

impl QpTally {
    /// Counts one face's QP.
    pub fn add(&mut self, s: &patches::FaceQpStat) {
        self.count += 1;
        self.n_sum += s.n as u64;
        self.max_n = self.max_n.max(s.n);
        self.fractional += s.fractional as u64;
        self.iterations_sum += s.iterations as u64;
        self.newton_sum += s.newton_steps as u64;
        let i = s.iterations as usize;
        if self.iterations_hist.len() <= i {
            self.iterations_hist.resize(i + 1, 0);
        }
        self.iterations_hist[i] += 1;
        self.nonconvex += s.nonconvex as usize;
        self.max_kkt_residual = self.max_kkt_residual.max(s.kkt_residual);
        self.not_converged += !s.converged as usize;
    }

    /// Adds the QPs counted by `other`.
    pub fn merge(&mut self, other: &QpTally) {
        self.count += other.count;
        self.n_sum += other.n_sum;
        self.max_n = self.max_n.max(other.max_n);
        self.fractional += other.fractional;
        self.iterations_sum += other.iterations_sum;
        self.newton_sum += other.newton_sum;
        if self.iterations_hist.len() < other.iterations_hist.len() {
            self.iterations_hist.resize(other.iterations_hist.len(), 0);
        }
        for (a, b) in self.iterations_hist.iter_mut().zip(&other.iterations_hist) {
            *a += b;
        }
        self.nonconvex += other.nonconvex;
        self.max_kkt_residual = self.max_kkt_residual.max(other.max_kkt_residual);
        self.not_converged += other.not_converged;
    }

    /// Number of QPs counted.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The statistics; `convexity`: whether the QPs were tested for convexity.
    pub fn stats(&self, convexity: bool) -> QpStats {
        let count = self.count;
        if count == 0 {
            return QpStats::default();
        }
        // The median is the (count / 2)-th iteration count in increasing order.
        let mut seen = 0u64;
        let mut median = 0u32;
        for (i, &c) in self.iterations_hist.iter().enumerate() {
            seen += c;
            if seen > (count / 2) as u64 {
                median = i as u32;
                break;
            }
        }
        let max_iterations = self
            .iterations_hist
            .iter()
            .rposition(|&c| c > 0)
            .unwrap_or(0);
        QpStats {
            count,
            mean_n: self.n_sum as f64 / count as f64,
            max_n: self.max_n as usize,
            mean_iterations: self.iterations_sum as f64 / count as f64,
            median_iterations: median,
            max_iterations: max_iterations as u32,
            mean_newton_steps: self.newton_sum as f64 / count as f64,
            share_nonconvex: convexity.then(|| self.nonconvex as f64 / count as f64),
            share_fractional: if self.n_sum > 0 {
                self.fractional as f64 / self.n_sum as f64
            } else {
                0.0
            },
            max_kkt_residual: self.max_kkt_residual,
            not_converged: self.not_converged,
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
    /// Time of the low-pass filter that replaced the adaptive steps
    /// ([`super::DenoiseParams::low_pass`]; 0 when there was none).
    pub low_pass_seconds: f64,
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
    /// True when the output is known to have no self-intersecting face pair without counting
    /// them: the input was declared crossing-free ([`super::PassInput::crossing_free`]) and the
    /// fold guard's whole-pass check judged every moved face at its output position.
    pub output_crossing_free: bool,
    /// Boundary vertices of an open surface that took part in vertex updating
    /// ([`super::VertexUpdateParams::fix_boundary`] false). When there were any, the volume
    /// correction did not run (an open surface whose boundary moves encloses no defined volume)
    /// and `params.volume.mode` reads `off`.
    pub free_boundary_vertices: usize,
}

impl DenoiseReport {
    /// The report of a pass over `mesh` (mean edge length `mel`) before it runs.
    pub(crate) fn new(params: &DenoiseParams, mesh: &crate::mesh::TriMesh, mel: f64) -> Self {
        DenoiseReport {
            params: *params,
            n_vertices: mesh.n_vertices(),
            n_faces: mesh.n_faces(),
            mean_edge_length: mel,
            prefilter_seconds: 0.0,
            low_pass_seconds: 0.0,
            iterations: Vec::new(),
            qp: QpStats::default(),
            guard: None,
            volume: None,
            small_components: 0,
            small_component_vertices: 0,
            guard_and_volume_seconds: 0.0,
            total_seconds: 0.0,
            auto: None,
            output_crossing_free: false,
            free_boundary_vertices: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stat(n: u32, iterations: u32, kkt: f64, converged: bool) -> patches::FaceQpStat {
        patches::FaceQpStat {
            n,
            iterations,
            newton_steps: iterations % 3,
            fractional: n / 2,
            kkt_residual: kkt,
            converged,
            nonconvex: iterations % 2 == 1,
        }
    }

    /// The tally, merged from chunks of any size, gives what sorting every face's record gives.
    #[test]
    fn a_merged_tally_has_the_statistics_of_the_whole() {
        let faces: Vec<patches::FaceQpStat> = (0..1001u32)
            .map(|k| {
                stat(
                    5 + k % 16,
                    (k * 7919) % 37 + (k % 100 == 0) as u32 * 500,
                    k as f64 * 1e-9,
                    k % 250 != 3,
                )
            })
            .collect();
        let mut its: Vec<u32> = faces.iter().map(|s| s.iterations).collect();
        its.sort_unstable();
        let count = faces.len();
        for chunk in [1usize, 7, 256, 2000] {
            let mut all = QpTally::default();
            for c in faces.chunks(chunk) {
                let mut t = QpTally::default();
                c.iter().for_each(|s| t.add(s));
                all.merge(&t);
            }
            let q = all.stats(true);
            assert_eq!(q.count, count);
            assert_eq!(q.median_iterations, its[count / 2]);
            assert_eq!(q.max_iterations, its[count - 1]);
            let mean_it = its.iter().map(|&x| x as f64).sum::<f64>() / count as f64;
            assert_eq!(q.mean_iterations, mean_it);
            assert_eq!(q.max_n, 20);
            assert_eq!(q.not_converged, 4);
            assert_eq!(q.max_kkt_residual, 1000.0 * 1e-9);
            let nonconvex = faces.iter().filter(|s| s.nonconvex).count();
            assert_eq!(q.share_nonconvex, Some(nonconvex as f64 / count as f64));
            assert_eq!(all.stats(false).share_nonconvex, None);
        }
        assert_eq!(QpTally::default().stats(false), QpStats::default());
    }
}
