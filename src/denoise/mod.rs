//! Hurtado's adaptive-patch mesh denoising (Hurtado 2018, PhD thesis, PUC-Rio, chapters 4-5;
//! Hurtado, Montenegro, Gattass, Carvalho & Raposo, "Adaptive patches for mesh denoising",
//! SIBGRAPI 2018), with our own local QP solver ([`qp`]).
//!
//! # What it computes
//! Per external iteration (thesis Algorithm 11):
//! 1. areas, centroids and unit normals of the faces (section 5.1; the mesh is scaled once so
//!    that its mean edge length is 1, and scaled back at the end);
//! 2. neighbourhoods ([`patches::build_neighborhoods`], Algorithm 2);
//! 3. one QP per face (eq. 4-17) giving the membership function `u` of its adaptive patch
//!    ([`patches::solve_patches`]);
//! 4. patch-based normal filtering (eq. 5-1), `patches.iterations` times;
//! 5. bilateral normal filtering (eq. 5-2), `bilateral.iterations` times;
//! 6. vertex updating (eq. 5-4), `vertex_update.iterations` times.
//!
//! An optional prefilter (section 5.6: bilateral normal filtering + vertex updating) runs once
//! before the loop for strong noise.
//!
//! The result is bit-identical for any number of rayon threads.

pub mod bilateral;
pub mod guard;
pub mod patches;
pub mod qp;
pub mod vertex_update;
pub mod volume;

use crate::mesh::{Topology, TriMesh};
use nalgebra::{Point3, Vector3};
use qp::SolverParams;
use serde::{Deserialize, Serialize};
use std::str::FromStr;
use std::time::Instant;

/// Errors of [`denoise`] and of parameter handling.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DenoiseError {
    /// A parameter has an invalid value.
    #[error("invalid denoise parameter `{field}` = {value}: {reason}")]
    InvalidParameter {
        field: &'static str,
        value: String,
        reason: &'static str,
    },
    /// Unknown preset name.
    #[error("unknown denoise preset `{0}`; known presets: {known}", known = Preset::NAMES.join(", "))]
    UnknownPreset(String),
    /// The mesh has no faces.
    #[error("the mesh has no faces: nothing to denoise")]
    EmptyMesh,
    /// All edges have zero length (or the mesh is not finite).
    #[error("the mesh's mean edge length is {0}: cannot normalise its scale")]
    DegenerateScale(f64),
    /// Internal QP data error (should not happen for a valid mesh).
    #[error("QP assembly failed: {0}")]
    Qp(#[from] qp::QpError),
}

/// How the diagonal of the edge-length gradient operator G (eq. 4-13) is formed.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, Default,
)]
#[serde(rename_all = "kebab-case")]
pub enum GDiagonal {
    /// The thesis formula: `G_ii = sum of the lengths of the edges face i shares with the
    /// other faces of the neighbourhood`.
    Thesis,
    /// The author's code: as `Thesis`, plus the length of one of face i's own edges (edge 0,
    /// from corner 0 to corner 1), because the face compared with itself counts one own edge
    /// as shared. The published tables come from this kind of variant.
    OwnEdgeFirst,
    /// As `OwnEdgeFirst` with the mean of the three own edge lengths (independent of the
    /// corner order). The default: measured best (SharpSphere 4.84 vs 5.09 degrees, Block
    /// equal; see docs/denoiser.md).
    #[default]
    OwnEdgeMean,
}

/// Starting point of every QP.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, Default,
)]
#[serde(rename_all = "kebab-case")]
pub enum InitialPoint {
    /// `u_i = a0 / sum a = 0.2` everywhere (exactly feasible).
    #[default]
    Uniform,
    /// Membership 1 for the nearest faces until the area `a0` is reached.
    NearestFirst,
}

/// Neighbourhood parameters (Algorithm 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NeighborhoodParams {
    /// Radius of the Euclidean ball around the reference centroid, in mean edge lengths
    /// (`maxDistance`, thesis: 2).
    pub max_distance: f64,
    /// Maximum number of faces (QP variables) per neighbourhood, the nearest kept (`maxVars`).
    pub max_vars: usize,
    /// When the search admits fewer faces than this, the 1-ring of vertex-adjacent faces is
    /// used instead (author's code: 10).
    pub min_faces: usize,
}

impl Default for NeighborhoodParams {
    fn default() -> Self {
        NeighborhoodParams {
            max_distance: 2.0,
            max_vars: 100,
            min_faces: 10,
        }
    }
}

/// Adaptive-patch parameters: the QP of eq. 4-17 and the patch filter of eq. 5-1.
///
/// Each QP: minimise `1/2 u^T H u + b^T u` over `0 <= u <= 1`, `a^T u = a0`, with
/// `H = alpha A Q A + gamma G^T G`, `b_i = beta d_i a_k a_i + delta |n_i - n_k| a_k a_i`,
/// `a0 = area_fraction * sum_i a_i`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PatchParams {
    /// alpha: weight of the normal-variation term `u^T A Q A u`, `Q_ij = |n_i - n_j|`.
    pub alpha: f64,
    /// beta: weight of the distance-to-reference term `d_i a_k a_i u_i`.
    pub beta: f64,
    /// gamma: weight of the regularity term `u^T G^T G u` (eq. 4-13, 4-14).
    pub gamma: f64,
    /// delta: weight of the normal-coherence term `|n_i - n_k| a_k a_i u_i`.
    pub delta: f64,
    /// The fraction of the neighbourhood's area that the patch must have (thesis: 0.2).
    pub area_fraction: f64,
    /// Form of the diagonal of G.
    pub g_diagonal: GDiagonal,
    /// Patch-based filtering iterations (eq. 5-1) per external iteration.
    pub iterations: usize,
    /// QP starting point.
    pub initial_point: InitialPoint,
    /// Start each QP from the memberships of the previous external iteration (faces that were
    /// in the previous neighbourhood), else from `initial_point`.
    pub warm_start: bool,
    /// Extra deterministic random restarts per QP; the lowest objective is kept.
    pub restarts: usize,
    /// Solver options.
    pub solver: SolverParams,
}

impl Default for PatchParams {
    fn default() -> Self {
        PatchParams {
            alpha: 1.0,
            beta: 1.0,
            gamma: 0.2,
            delta: 15.0,
            area_fraction: 0.2,
            g_diagonal: GDiagonal::default(),
            iterations: 3,
            initial_point: InitialPoint::default(),
            warm_start: true,
            restarts: 0,
            solver: SolverParams::default(),
        }
    }
}

/// Bilateral normal filtering (eq. 5-2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BilateralParams {
    /// Iterations per external iteration (0 = off).
    pub iterations: usize,
    /// sigma_s, width of the normal-difference kernel (thesis: 0.35).
    pub sigma_s: f64,
    /// sigma_c in mean edge lengths; `None` = the mean distance between the centroids of
    /// edge-adjacent faces, recomputed every external iteration (thesis).
    pub sigma_c: Option<f64>,
}

impl Default for BilateralParams {
    fn default() -> Self {
        BilateralParams {
            iterations: 5,
            sigma_s: 0.35,
            sigma_c: None,
        }
    }
}

/// Vertex updating (eq. 5-4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VertexUpdateParams {
    /// Iterations per external iteration.
    pub iterations: usize,
    /// Tangential relaxation steps at the end of the pass (triangle shape only; 5 in the
    /// staircase and noise presets, 0 in the thesis presets).
    pub tangential_iterations: usize,
}

impl Default for VertexUpdateParams {
    fn default() -> Self {
        VertexUpdateParams {
            iterations: 10,
            tangential_iterations: 0,
        }
    }
}

/// Prefilter for strong noise (section 5.6): bilateral normal filtering then vertex updating,
/// once, before the external iterations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PrefilterParams {
    /// Bilateral normal iterations (thesis: devil 1, fandisk and joint 3).
    pub normal_iterations: usize,
    /// Vertex updating iterations (thesis: 7).
    pub vertex_iterations: usize,
}

/// All parameters of [`denoise`]. `Default` is the [`Preset::Noise`] recipe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DenoiseParams {
    /// External iterations (neighbourhoods and QPs rebuilt each time).
    pub external_iterations: usize,
    /// Neighbourhoods.
    pub neighborhood: NeighborhoodParams,
    /// Adaptive patches (QP + patch filter).
    pub patches: PatchParams,
    /// Bilateral normal filter.
    pub bilateral: BilateralParams,
    /// Vertex updating.
    pub vertex_update: VertexUpdateParams,
    /// Optional prefilter.
    pub prefilter: PrefilterParams,
    /// The fold guard of vertex updating (no self-intersections, no flipped faces).
    pub guard: guard::GuardParams,
    /// Volume preservation at the end of the pass.
    pub volume: volume::VolumeParams,
    /// Test every QP for convexity on its constraint plane (for the report; O(n^3) per face).
    pub report_convexity: bool,
}

impl Default for DenoiseParams {
    fn default() -> Self {
        DenoiseParams::from_preset(Preset::Noise)
    }
}

/// Named parameter sets: the thesis' medical recipe (section 7.8) and one per row of Table 7.9.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Staircase removal for marching-cubes meshes (section 7.8, first pass):
    /// alpha 1, beta 1, gamma 0.2, delta 0; 1 external, 2 patch, 0 bilateral, 10 vertex.
    Staircase,
    /// Noise removal (section 7.8, second pass): alpha 1, beta 1, gamma 0.2, delta 15;
    /// 2 external, 3 patch, 5 bilateral (sigma_s 0.7 instead of the thesis' 0.35), 10 vertex.
    Noise,
    /// Table 7.9 SharpSphere, the "Ours" row of Table 7.10 (no bilateral), max-vars 20.
    ThesisSharpsphere,
    /// Table 7.9 SharpSphere with its 5 bilateral iterations ("Ours (*)" of Table 7.10).
    ThesisSharpsphereBilateral,
    /// Table 7.9 Dragon (also the timing runs of Tables 7.17 / 7.19), max-vars 20.
    ThesisDragon,
    /// Table 7.9 Block (Table 7.13).
    ThesisBlock,
    /// Table 7.9 Devil, prefilter 1 + 7.
    ThesisDevil,
    /// Table 7.9 Fandisk, prefilter 3 + 7.
    ThesisFandisk,
    /// Table 7.9 Joint, prefilter 3 + 7.
    ThesisJoint,
    /// Table 7.9 Balljoint.
    ThesisBalljoint,
    /// Table 7.9 Gargoyle.
    ThesisGargoyle,
    /// Table 7.9 Building.
    ThesisBuilding,
    /// Table 7.9 Keyboard.
    ThesisKeyboard,
}

impl Preset {
    /// Every preset, in the order of [`Preset::NAMES`].
    pub const ALL: [Preset; 13] = [
        Preset::Staircase,
        Preset::Noise,
        Preset::ThesisSharpsphere,
        Preset::ThesisSharpsphereBilateral,
        Preset::ThesisDragon,
        Preset::ThesisBlock,
        Preset::ThesisDevil,
        Preset::ThesisFandisk,
        Preset::ThesisJoint,
        Preset::ThesisBalljoint,
        Preset::ThesisGargoyle,
        Preset::ThesisBuilding,
        Preset::ThesisKeyboard,
    ];
    /// The kebab-case names accepted by `FromStr`, serde and the CLI.
    pub const NAMES: [&'static str; 13] = [
        "staircase",
        "noise",
        "thesis-sharpsphere",
        "thesis-sharpsphere-bilateral",
        "thesis-dragon",
        "thesis-block",
        "thesis-devil",
        "thesis-fandisk",
        "thesis-joint",
        "thesis-balljoint",
        "thesis-gargoyle",
        "thesis-building",
        "thesis-keyboard",
    ];

    /// The preset's name.
    pub fn name(self) -> &'static str {
        let i = Preset::ALL.iter().position(|&p| p == self).unwrap_or(0);
        Preset::NAMES[i]
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = DenoiseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::NAMES
            .iter()
            .position(|&n| n.eq_ignore_ascii_case(s.trim()))
            .map(|i| Preset::ALL[i])
            .ok_or_else(|| DenoiseError::UnknownPreset(s.to_string()))
    }
}

impl DenoiseParams {
    /// The parameters of a preset.
    pub fn from_preset(preset: Preset) -> DenoiseParams {
        // (alpha, beta, gamma, delta, external, patch, bilateral, vertex, max_vars, prefilter)
        let (al, be, ga, de, ext, pat, bil, ver, mv, pre) = match preset {
            Preset::Staircase => (1.0, 1.0, 0.2, 0.0, 1, 2, 0, 10, 100, (0, 0)),
            Preset::Noise => (1.0, 1.0, 0.2, 15.0, 2, 3, 5, 10, 100, (0, 0)),
            Preset::ThesisSharpsphere => (1.0, 2.0, 0.8, 8.0, 3, 3, 0, 10, 20, (0, 0)),
            Preset::ThesisSharpsphereBilateral => (1.0, 2.0, 0.8, 8.0, 3, 3, 5, 10, 20, (0, 0)),
            Preset::ThesisDragon => (1.0, 1.0, 0.2, 10.0, 2, 3, 0, 10, 20, (0, 0)),
            Preset::ThesisBlock => (1.0, 1.0, 0.1, 30.0, 3, 5, 2, 10, 100, (0, 0)),
            Preset::ThesisDevil => (1.0, 1.0, 0.01, 40.0, 1, 5, 2, 10, 100, (1, 7)),
            Preset::ThesisFandisk => (1.0, 1.0, 0.2, 10.0, 3, 5, 2, 10, 100, (3, 7)),
            Preset::ThesisJoint => (1.0, 2.0, 0.3, 30.0, 3, 6, 2, 10, 100, (3, 7)),
            Preset::ThesisBalljoint => (1.0, 1.0, 0.1, 5.0, 2, 3, 2, 10, 100, (0, 0)),
            Preset::ThesisGargoyle => (1.0, 1.0, 0.2, 10.0, 2, 5, 1, 10, 100, (0, 0)),
            Preset::ThesisBuilding => (1.0, 1.0, 0.2, 20.0, 2, 3, 1, 10, 100, (0, 0)),
            Preset::ThesisKeyboard => (1.0, 1.0, 0.2, 20.0, 2, 3, 1, 10, 100, (0, 0)),
        };
        DenoiseParams {
            external_iterations: ext,
            neighborhood: NeighborhoodParams {
                max_vars: mv,
                ..NeighborhoodParams::default()
            },
            patches: PatchParams {
                alpha: al,
                beta: be,
                gamma: ga,
                delta: de,
                iterations: pat,
                ..PatchParams::default()
            },
            bilateral: BilateralParams {
                iterations: bil,
                // The medical noise pass: a wider range kernel than the thesis' 0.35, so that
                // slice terraces and speckle bumps are smoothed rather than kept as creases
                // (measured in docs/results.md; the thesis presets keep 0.35).
                sigma_s: if preset == Preset::Noise { 0.7 } else { 0.35 },
                ..BilateralParams::default()
            },
            vertex_update: VertexUpdateParams {
                iterations: ver,
                tangential_iterations: match preset {
                    Preset::Staircase | Preset::Noise => 5,
                    _ => 0,
                },
            },
            prefilter: PrefilterParams {
                normal_iterations: pre.0,
                vertex_iterations: pre.1,
            },
            guard: guard::GuardParams {
                relax_iterations: match preset {
                    Preset::Staircase | Preset::Noise => 10,
                    _ => 0,
                },
                ..guard::GuardParams::default()
            },
            volume: volume::VolumeParams {
                mode: match preset {
                    Preset::Staircase | Preset::Noise => volume::VolumeMode::Local,
                    _ => volume::VolumeMode::Off,
                },
                ..volume::VolumeParams::default()
            },
            // An O(n^3) statistic per QP (about 5 % of a pass): on request only.
            report_convexity: false,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DenoiseError> {
        fn bad(field: &'static str, value: impl ToString, reason: &'static str) -> DenoiseError {
            DenoiseError::InvalidParameter {
                field,
                value: value.to_string(),
                reason,
            }
        }
        let p = &self.patches;
        for (field, v) in [
            ("alpha", p.alpha),
            ("beta", p.beta),
            ("gamma", p.gamma),
            ("delta", p.delta),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, v, "must be a finite number >= 0"));
            }
        }
        if !(p.area_fraction > 0.0 && p.area_fraction <= 1.0) {
            return Err(bad("area_fraction", p.area_fraction, "must be in (0, 1]"));
        }
        let nbp = &self.neighborhood;
        if !(nbp.max_distance.is_finite() && nbp.max_distance > 0.0) {
            return Err(bad(
                "max_distance",
                nbp.max_distance,
                "must be a finite number > 0 (mean edge lengths)",
            ));
        }
        if nbp.max_vars == 0 {
            return Err(bad("max_vars", nbp.max_vars, "must be at least 1"));
        }
        if nbp.max_vars > 10_000 {
            return Err(bad("max_vars", nbp.max_vars, "must be at most 10000"));
        }
        let b = &self.bilateral;
        if !(b.sigma_s.is_finite() && b.sigma_s > 0.0) {
            return Err(bad("sigma_s", b.sigma_s, "must be a finite number > 0"));
        }
        if let Some(sc) = b.sigma_c
            && !(sc.is_finite() && sc > 0.0)
        {
            return Err(bad("sigma_c", sc, "must be a finite number > 0"));
        }
        let r = self.volume.radius;
        if !(r.is_finite() && r > 0.0 && r <= 100.0) {
            return Err(bad(
                "volume_radius",
                r,
                "must be in (0, 100] mean edge lengths",
            ));
        }
        let t = self.guard.max_turn_degrees;
        if !(t.is_finite() && t > 0.0 && t <= 180.0) {
            return Err(bad("max_turn_degrees", t, "must be in (0, 180] degrees"));
        }
        let s = &p.solver;
        if !(s.tolerance.is_finite() && s.tolerance > 0.0) {
            return Err(bad("solver.tolerance", s.tolerance, "must be > 0"));
        }
        if s.max_iterations == 0 {
            return Err(bad("solver.max_iterations", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// Flat, all-optional overrides of [`DenoiseParams`], shared by the CLI flags and the YAML
/// pipeline's `denoise` stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DenoiseOverrides {
    /// alpha: weight of the pairwise normal-difference term (eq. 4-17).
    pub alpha: Option<f64>,
    /// beta: weight of the distance-to-reference-face term (eq. 4-17).
    pub beta: Option<f64>,
    /// gamma: weight of the gradient regulariser G^T G (eq. 4-13, 4-17).
    pub gamma: Option<f64>,
    /// delta: weight of the normal-coherence term; 0 for staircase removal (eq. 4-17).
    pub delta: Option<f64>,
    /// External iterations (neighbourhoods and QPs rebuilt each time).
    pub external_iterations: Option<usize>,
    /// Patch-based normal filtering iterations (eq. 5-1).
    pub patch_iterations: Option<usize>,
    /// Bilateral normal filtering iterations (eq. 5-2).
    pub bilateral_iterations: Option<usize>,
    /// Vertex updating iterations (eq. 5-4).
    pub vertex_iterations: Option<usize>,
    /// Neighbourhood radius, in mean edge lengths (Algorithm 2).
    pub max_distance: Option<f64>,
    /// Largest neighbourhood (QP variables) per face; the nearest faces are kept.
    pub max_vars: Option<usize>,
    /// Prefilter for strong noise: bilateral normal iterations before the loop (section 5.6).
    pub prefilter_normal_iterations: Option<usize>,
    /// Prefilter: vertex updating iterations before the loop (section 5.6).
    pub prefilter_vertex_iterations: Option<usize>,
    /// Bilateral range kernel width sigma_s on normal differences (eq. 5-2; default 0.35).
    pub sigma_s: Option<f64>,
    /// Bilateral spatial kernel width sigma_c (default: the mean distance between centroids of
    /// edge-adjacent faces).
    pub sigma_c: Option<f64>,
    /// a0 as a fraction of the neighbourhood's area (constraint a^T u = a0; default 0.2).
    pub area_fraction: Option<f64>,
    /// Diagonal of G: `own-edge-mean` (the author's code, default), `own-edge-first` or
    /// `thesis` (eq. 4-13 as printed).
    pub g_diagonal: Option<GDiagonal>,
    /// Start each QP from the previous external iteration's memberships.
    pub warm_start: Option<bool>,
    /// Extra seeded random starts per QP, the lowest objective kept (default 0).
    pub restarts: Option<usize>,
    /// KKT tolerance of the QP solver (default 1e-6).
    pub tolerance: Option<f64>,
    /// Fold guard: shorten vertex steps that would create a self-intersection or flip a face
    /// (default true).
    pub guard: Option<bool>,
    /// Fold guard: largest turn of a face in one vertex step, and in pipelines against the
    /// pass input, degrees (default 90).
    pub max_turn_degrees: Option<f64>,
    /// Fold guard: guarded umbrella steps relaxing the spots where steps were held back (10 in
    /// the staircase and noise presets, 0 in the thesis presets).
    pub relax_iterations: Option<usize>,
    /// Tangential relaxation steps at the end of the pass (5 in the staircase and noise presets).
    pub tangential_iterations: Option<usize>,
    /// Volume preservation: `local` (the medical presets' default) or `off` (thesis presets).
    pub volume: Option<volume::VolumeMode>,
    /// Width of the local volume correction, in mean edge lengths (default 4).
    pub volume_radius: Option<f64>,
    /// Test every QP for convexity on its constraint plane, for the report's `share_nonconvex`
    /// (default false: it costs about 5 % of a pass).
    pub report_convexity: Option<bool>,
}

impl DenoiseOverrides {
    /// Writes every `Some` field into `p`.
    pub fn apply(&self, p: &mut DenoiseParams) {
        macro_rules! set {
            ($src:ident => $($dst:tt)+) => {
                if let Some(v) = self.$src {
                    p.$($dst)+ = v;
                }
            };
        }
        set!(alpha => patches.alpha);
        set!(beta => patches.beta);
        set!(gamma => patches.gamma);
        set!(delta => patches.delta);
        set!(external_iterations => external_iterations);
        set!(patch_iterations => patches.iterations);
        set!(bilateral_iterations => bilateral.iterations);
        set!(vertex_iterations => vertex_update.iterations);
        set!(max_distance => neighborhood.max_distance);
        set!(max_vars => neighborhood.max_vars);
        set!(prefilter_normal_iterations => prefilter.normal_iterations);
        set!(prefilter_vertex_iterations => prefilter.vertex_iterations);
        set!(sigma_s => bilateral.sigma_s);
        set!(area_fraction => patches.area_fraction);
        set!(g_diagonal => patches.g_diagonal);
        set!(warm_start => patches.warm_start);
        set!(restarts => patches.restarts);
        set!(tolerance => patches.solver.tolerance);
        set!(guard => guard.enabled);
        set!(max_turn_degrees => guard.max_turn_degrees);
        set!(relax_iterations => guard.relax_iterations);
        set!(tangential_iterations => vertex_update.tangential_iterations);
        set!(volume => volume.mode);
        set!(volume_radius => volume.radius);
        set!(report_convexity => report_convexity);
        if let Some(v) = self.sigma_c {
            p.bilateral.sigma_c = Some(v);
        }
    }
}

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
    fn from_faces(stats: &[patches::FaceQpStat], convexity: bool) -> QpStats {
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
}

/// Per-face area, centroid, unit normal and the lengths of edges 0, 1, 2.
type FaceGeom = (f64, Point3<f64>, Vector3<f64>, [f64; 3]);

/// Face areas, centroids, unit normals and edge lengths.
fn face_geometry(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> FaceArrays {
    use rayon::prelude::*;
    let g: Vec<FaceGeom> = faces
        .par_iter()
        .map(|t| {
            let p = [
                positions[t[0] as usize],
                positions[t[1] as usize],
                positions[t[2] as usize],
            ];
            let cr = (p[1] - p[0]).cross(&(p[2] - p[0]));
            let l = cr.norm();
            let n = if l > 0.0 { cr / l } else { Vector3::zeros() };
            let c = Point3::from((p[0].coords + p[1].coords + p[2].coords) / 3.0);
            let el = [
                (p[1] - p[0]).norm(),
                (p[2] - p[1]).norm(),
                (p[0] - p[2]).norm(),
            ];
            (0.5 * l, c, n, el)
        })
        .collect();
    let mut a = Vec::with_capacity(g.len());
    let mut c = Vec::with_capacity(g.len());
    let mut n = Vec::with_capacity(g.len());
    let mut e = Vec::with_capacity(g.len());
    for (ai, ci, ni, ei) in g {
        a.push(ai);
        c.push(ci);
        n.push(ni);
        e.push(ei);
    }
    (a, c, n, e)
}

/// Areas, centroids, normals, edge lengths of all faces.
type FaceArrays = (Vec<f64>, Vec<Point3<f64>>, Vec<Vector3<f64>>, Vec<[f64; 3]>);

/// Denoises `mesh` in place (vertex positions only; connectivity is unchanged).
///
/// # Parameters
/// `params`: see [`DenoiseParams`] and [`Preset`]; validated first.
///
/// # Errors
/// [`DenoiseError`] for invalid parameters, an empty mesh or a zero scale.
///
/// # References
/// Hurtado (2018), thesis chapters 4-5 (Algorithms 2, 8, 10; eq. 4-13, 4-17, 5-1, 5-2, 5-4).
pub fn denoise(mesh: &mut TriMesh, params: &DenoiseParams) -> Result<DenoiseReport, DenoiseError> {
    denoise_against(mesh, params, None)
}

/// [`denoise`] with the fold guard's normal test measured against `reference` (positions of a
/// mesh with the same faces, e.g. the marching-cubes surface before every pass) instead of
/// against this pass's input, so that a chain of passes never turns a face by more than
/// `guard.max_turn_degrees` in all. The input must satisfy that bound already.
///
/// # Errors
/// As [`denoise`]; a reference with another vertex count is an invalid parameter.
pub fn denoise_against(
    mesh: &mut TriMesh,
    params: &DenoiseParams,
    reference: Option<&[Point3<f64>]>,
) -> Result<DenoiseReport, DenoiseError> {
    let t_start = Instant::now();
    if let Some(r) = reference
        && r.len() != mesh.n_vertices()
    {
        return Err(DenoiseError::InvalidParameter {
            field: "reference",
            value: format!("{} vertices", r.len()),
            reason: "the reference surface must have the mesh's vertices and faces",
        });
    }
    params.validate()?;
    if mesh.n_faces() == 0 {
        return Err(DenoiseError::EmptyMesh);
    }
    let mel = crate::mesh::mean_edge_length(mesh);
    if !(mel.is_finite() && mel > 0.0) {
        return Err(DenoiseError::DegenerateScale(mel));
    }
    let topo = Topology::build(mesh);
    let (ring_offsets, ring_list) = topo.face_vertex_rings(mesh);
    let fixed = topo.boundary_vertices(mesh.n_vertices());
    let original: Vec<Point3<f64>> = mesh.positions().to_vec();
    let (lo, hi) = crate::mesh::bounding_box(mesh).unwrap_or((Point3::origin(), Point3::origin()));
    let center = nalgebra::center(&lo, &hi);
    let inv = 1.0 / mel;
    let mut pos: Vec<Point3<f64>> = original
        .iter()
        .map(|p| Point3::from((p - center) * inv))
        .collect();
    let faces = mesh.faces().to_vec();
    let nbp = params.neighborhood;
    let mut report = DenoiseReport {
        params: *params,
        n_vertices: mesh.n_vertices(),
        n_faces: mesh.n_faces(),
        mean_edge_length: mel,
        prefilter_seconds: 0.0,
        iterations: Vec::new(),
        qp: QpStats::default(),
        guard: None,
        volume: None,
        small_components: 0,
        small_component_vertices: 0,
        guard_and_volume_seconds: 0.0,
        total_seconds: 0.0,
    };
    let input_pos = pos.clone();
    // Small closed components stay still through the adaptive steps (see `volume`).
    let small = (params.volume.mode != volume::VolumeMode::Off).then(|| {
        volume::SmallComponents::find(
            &faces,
            &pos,
            &fixed,
            volume::SMALL_EXTENT * params.volume.radius,
        )
    });
    let still: Vec<bool> = match &small {
        Some(sc) if sc.count > 0 => (0..pos.len()).map(|v| fixed[v] || sc.contains(v)).collect(),
        _ => fixed.clone(),
    };
    if let Some(sc) = &small {
        report.small_components = sc.count;
        report.small_component_vertices = sc.vertices;
    }
    let mut fold_guard = params
        .guard
        .enabled
        .then(|| guard::FoldGuard::new(&faces, &topo, &pos, reference, &params.guard));

    // Prefilter (section 5.6).
    let pre = params.prefilter;
    if pre.normal_iterations > 0 || pre.vertex_iterations > 0 {
        let t = Instant::now();
        let (areas, centroids, mut normals, _) = face_geometry(&pos, &faces);
        let nb = patches::build_neighborhoods(
            &ring_offsets,
            &ring_list,
            &centroids,
            nbp.max_distance,
            nbp.max_vars,
            nbp.min_faces,
        );
        let sigma_c = params.bilateral.sigma_c.unwrap_or_else(|| {
            bilateral::mean_adjacent_centroid_distance(&centroids, &topo.face_neighbors)
        });
        bilateral::bilateral_filter(
            &nb,
            &areas,
            &centroids,
            &mut normals,
            sigma_c,
            params.bilateral.sigma_s,
            pre.normal_iterations,
        );
        vertex_update::update_vertices_guarded(
            &faces,
            &topo,
            &mut pos,
            &normals,
            &still,
            pre.vertex_iterations,
            fold_guard.as_mut(),
        );
        report.prefilter_seconds = t.elapsed().as_secs_f64();
    }

    let mut all_stats: Vec<patches::FaceQpStat> = Vec::new();
    let mut previous: Option<(patches::Neighborhoods, Vec<f64>)> = None;
    for it in 0..params.external_iterations {
        let mut ir = IterationReport::default();
        let t = Instant::now();
        let (areas, centroids, mut normals, edge_lengths) = face_geometry(&pos, &faces);
        ir.geometry_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let nb = patches::build_neighborhoods(
            &ring_offsets,
            &ring_list,
            &centroids,
            nbp.max_distance,
            nbp.max_vars,
            nbp.min_faces,
        );
        ir.neighborhood_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let data = patches::FaceData {
            areas: &areas,
            centroids: &centroids,
            normals: &normals,
            face_neighbors: &topo.face_neighbors,
            edge_lengths: &edge_lengths,
        };
        let bar = crate::progress::bar(
            faces.len() as u64,
            &format!("patches {}/{}", it + 1, params.external_iterations),
        );
        let warm = match (&previous, params.patches.warm_start) {
            (Some((pnb, pu)), true) => Some(patches::WarmStart {
                neighborhoods: pnb,
                memberships: pu,
            }),
            _ => None,
        };
        let (memberships, stats) = patches::solve_patches(
            &data,
            &nb,
            &params.patches,
            warm.as_ref(),
            0x5EED_0000 + it as u64,
            params.report_convexity,
            &|k| bar.inc(k),
        )?;
        bar.finish_and_clear();
        ir.qp_seconds = t.elapsed().as_secs_f64();
        ir.qp = QpStats::from_faces(&stats, params.report_convexity);
        tracing::info!(
            iteration = it + 1,
            qps = ir.qp.count,
            mean_n = ir.qp.mean_n,
            median_iterations = ir.qp.median_iterations,
            seconds = ir.qp_seconds,
            "adaptive patches"
        );
        all_stats.extend_from_slice(&stats);

        let t = Instant::now();
        patches::patch_filter(
            &nb,
            &memberships,
            &areas,
            &mut normals,
            params.patches.iterations,
        );
        ir.patch_filter_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        ir.sigma_c = params.bilateral.sigma_c.unwrap_or_else(|| {
            bilateral::mean_adjacent_centroid_distance(&centroids, &topo.face_neighbors)
        });
        bilateral::bilateral_filter(
            &nb,
            &areas,
            &centroids,
            &mut normals,
            ir.sigma_c,
            params.bilateral.sigma_s,
            params.bilateral.iterations,
        );
        ir.bilateral_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        vertex_update::update_vertices_guarded(
            &faces,
            &topo,
            &mut pos,
            &normals,
            &still,
            params.vertex_update.iterations,
            fold_guard.as_mut(),
        );
        ir.vertex_update_seconds = t.elapsed().as_secs_f64();
        report.iterations.push(ir);
        if params.patches.warm_start {
            previous = Some((nb, memberships));
        }
    }

    let t_finish = Instant::now();
    // The end of the pass: relaxation of the spots the per-step test held back, the volume
    // correction, then one crossing check of the whole pass (each step was judged for turned
    // faces already). Only if what that check held back leaves the volume off by more than
    // 1e-5 are further rounds of volume correction and check run (at most four in all).
    for round in 0..4 {
        let start = if round == 0 {
            input_pos.clone()
        } else {
            pos.clone()
        };
        if let (Some(g), 0) = (fold_guard.as_mut(), round) {
            g.relax_held(&mut pos, &still, params.guard.relax_iterations);
        }
        if round == 0 {
            vertex_update::relax_tangentially(
                &faces,
                &topo,
                &mut pos,
                &still,
                params.vertex_update.tangential_iterations,
                fold_guard.as_mut(),
            );
        }
        if params.volume.mode != volume::VolumeMode::Off {
            let vr = volume::preserve_volume(
                &faces,
                &topo,
                &input_pos,
                &mut pos,
                &still,
                &params.volume,
            );
            report.volume.get_or_insert(vr);
        }
        if let Some(sc) = small.as_ref().filter(|sc| sc.count > 0) {
            if round == 0 {
                let (ro, rl) = vertex_update::vertex_rings(&faces, &topo, pos.len());
                sc.smooth(&faces, (&ro, &rl), &input_pos, &mut pos);
            } else {
                sc.rescale(&faces, &input_pos, &mut pos);
            }
        }
        let Some(g) = fold_guard.as_mut() else { break };
        g.enforce(&start, &mut pos, true);
        let change = volume::relative_change(&faces, &input_pos, &pos);
        if let Some(vr) = report.volume.as_mut() {
            vr.change_after = change;
        }
        if report.volume.is_none() || change.abs() <= 1e-5 {
            break;
        }
    }
    report.guard_and_volume_seconds = t_finish.elapsed().as_secs_f64();
    report.guard =
        fold_guard.map(|g| g.finish(&pos, |p| Point3::from(p.coords * mel + center.coords)));
    // Undo the normalisation; boundary vertices keep their exact input positions.
    for (v, p) in mesh.positions_mut().iter_mut().enumerate() {
        *p = if fixed[v] {
            original[v]
        } else {
            Point3::from(pos[v].coords * mel + center.coords)
        };
    }
    report.qp = QpStats::from_faces(&all_stats, params.report_convexity);
    report.total_seconds = t_start.elapsed().as_secs_f64();
    Ok(report)
}
