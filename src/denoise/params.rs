//! Parameters of the denoiser: the thesis' terms and iterations, the presets (Table 7.9 and the
//! medical recipe), validation, and the flat overrides that the CLI and pipelines share.

use super::qp::SolverParams;
use super::{DenoiseError, guard, volume};
use serde::{Deserialize, Serialize};
use std::str::FromStr;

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
    /// Hold the boundary vertices of an open surface at their input positions (default false:
    /// they take part in vertex updating like the others, which denoises the border too, and
    /// never slide along the surface, so holes do not grow). The volume correction needs a held
    /// boundary: an open surface whose boundary moves encloses no defined volume, and the pass
    /// then skips it. A closed surface has no boundary, so this changes nothing there.
    pub fix_boundary: bool,
}

impl Default for VertexUpdateParams {
    fn default() -> Self {
        VertexUpdateParams {
            iterations: 10,
            tangential_iterations: 0,
            fix_boundary: false,
        }
    }
}

/// Prefilter for strong noise (section 5.6): `rounds` times, bilateral normal filtering of the
/// current surface's normals (`normal_iterations`) then vertex updating (`vertex_iterations`),
/// before the external iterations.
///
/// The thesis presets run it as the author's tool did (its global smoothing: rounds of one
/// normal iteration and 7 vertex steps, `sigma_s = 0.8 - 0.006 * 50 = 0.5` and
/// `sigma_c = 1 + rounds / 100` mean centroid distances from its default sliders; docs/results.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PrefilterParams {
    /// Rounds; the normals are recomputed from the moved surface at the start of each.
    pub rounds: usize,
    /// Bilateral normal iterations per round (thesis presets: 1; devil 1, fandisk and joint
    /// 3 rounds).
    pub normal_iterations: usize,
    /// Vertex updating iterations per round (thesis: 7).
    pub vertex_iterations: usize,
    /// Range kernel width; `None` = the pass's `bilateral.sigma_s`.
    pub sigma_s: Option<f64>,
    /// Spatial kernel width, in mean distances between the centroids of edge-adjacent faces
    /// (used when `bilateral.sigma_c` is not set).
    pub sigma_c_scale: f64,
}

impl Default for PrefilterParams {
    fn default() -> Self {
        PrefilterParams {
            rounds: 1,
            normal_iterations: 0,
            vertex_iterations: 0,
            sigma_s: None,
            sigma_c_scale: 1.0,
        }
    }
}

impl PrefilterParams {
    /// The thesis presets' prefilter: `rounds` rounds of the author's global smoothing.
    fn thesis(rounds: usize) -> Self {
        if rounds == 0 {
            return PrefilterParams::default();
        }
        PrefilterParams {
            rounds,
            normal_iterations: 1,
            vertex_iterations: 7,
            sigma_s: Some(0.5),
            sigma_c_scale: 1.0 + rounds as f64 / 100.0,
        }
    }

    /// True when the prefilter changes nothing.
    pub fn is_off(&self) -> bool {
        self.rounds == 0 || (self.normal_iterations == 0 && self.vertex_iterations == 0)
    }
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
    /// A low-pass filter run instead of the prefilter and the external iterations (the rest of
    /// the pass, its fold guard and volume correction, as for the adaptive steps), or blended
    /// with their output ([`LowPassParams::blend`]). Off in every preset; `auto` sets it where
    /// its risk estimate says the filter, or a blend, is closer to the surface than the
    /// adaptive pass ([`super::adapt`], "Which filter").
    pub low_pass: Option<LowPassParams>,
}

/// The windowed sinc low-pass filter of a pass ([`crate::mesh::smooth::windowed_sinc`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LowPassParams {
    /// Pass-band frequency of the uniform Laplacian, in (0, 2); smaller smooths more.
    pub passband: f64,
    /// Order of the Chebyshev polynomial (one umbrella product each).
    pub iterations: usize,
    /// The weight of the adaptive pass's output in a blend with the filter's, in [0, 1): 0 runs
    /// the filter alone; above 0 the pass runs its adaptive steps and end, then moves every
    /// vertex to `blend` times that position plus `1 - blend` times the filter's output of the
    /// input, under the same fold guard and volume correction.
    #[serde(default)]
    pub blend: f64,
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
    /// The noise pass adapted to its input (the default of `medsurf denoise` and of the bundled
    /// pipelines' noise pass): `noise` without relaxing the held-back spots, plus the thesis'
    /// prefilter (3 + 7) when the measured noise is strong and 2 tangential steps instead of 5
    /// when it is weak ([`super::adapt`]).
    Auto,
    /// Table 7.9 SharpSphere, the "Ours" row of Table 7.10 (no bilateral), max-vars 20.
    ThesisSharpsphere,
    /// Table 7.9 SharpSphere with its 5 bilateral iterations ("Ours (*)" of Table 7.10).
    ThesisSharpsphereBilateral,
    /// Table 7.9 Dragon (also the timing runs of Tables 7.17 / 7.19), max-vars 20.
    ThesisDragon,
    /// Table 7.9 Block (Table 7.13).
    ThesisBlock,
    /// Table 7.9 Devil, prefilter 1 round of 1 + 7.
    ThesisDevil,
    /// Table 7.9 Fandisk, prefilter 3 rounds of 1 + 7.
    ThesisFandisk,
    /// Table 7.9 Joint, prefilter 3 rounds of 1 + 7.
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
    pub const ALL: [Preset; 14] = [
        Preset::Staircase,
        Preset::Noise,
        Preset::Auto,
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
    pub const NAMES: [&'static str; 14] = [
        "staircase",
        "noise",
        "auto",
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
        // (alpha, beta, gamma, delta, external, patch, bilateral, vertex, max_vars, prefilter rounds)
        let (al, be, ga, de, ext, pat, bil, ver, mv, pre) = match preset {
            Preset::Staircase => (1.0, 1.0, 0.2, 0.0, 1, 2, 0, 10, 100, 0),
            Preset::Noise | Preset::Auto => (1.0, 1.0, 0.2, 15.0, 2, 3, 5, 10, 100, 0),
            Preset::ThesisSharpsphere => (1.0, 2.0, 0.8, 8.0, 3, 3, 0, 10, 20, 0),
            Preset::ThesisSharpsphereBilateral => (1.0, 2.0, 0.8, 8.0, 3, 3, 5, 10, 20, 0),
            Preset::ThesisDragon => (1.0, 1.0, 0.2, 10.0, 2, 3, 0, 10, 20, 0),
            Preset::ThesisBlock => (1.0, 1.0, 0.1, 30.0, 3, 5, 2, 10, 100, 0),
            Preset::ThesisDevil => (1.0, 1.0, 0.01, 40.0, 1, 5, 2, 10, 100, 1),
            Preset::ThesisFandisk => (1.0, 1.0, 0.2, 10.0, 3, 5, 2, 10, 100, 3),
            Preset::ThesisJoint => (1.0, 2.0, 0.3, 30.0, 3, 6, 2, 10, 100, 3),
            Preset::ThesisBalljoint => (1.0, 1.0, 0.1, 5.0, 2, 3, 2, 10, 100, 0),
            Preset::ThesisGargoyle => (1.0, 1.0, 0.2, 10.0, 2, 5, 1, 10, 100, 0),
            Preset::ThesisBuilding => (1.0, 1.0, 0.2, 20.0, 2, 3, 1, 10, 100, 0),
            Preset::ThesisKeyboard => (1.0, 1.0, 0.2, 20.0, 2, 3, 1, 10, 100, 0),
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
                // The thesis' rows start every QP afresh (its code hands the solver no start);
                // the previous iteration's memberships as start are our speed-up, kept for the
                // medical presets. Measured (docs/results.md): with them Fandisk on the thesis'
                // input reads 2.999 instead of 2.733, Block 1.7408 instead of 1.7344,
                // SharpSphere 5.6072 instead of 5.6085.
                warm_start: matches!(preset, Preset::Staircase | Preset::Noise | Preset::Auto),
                ..PatchParams::default()
            },
            bilateral: BilateralParams {
                iterations: bil,
                // The medical noise pass: a wider range kernel than the thesis' 0.35, so that
                // slice terraces and speckle bumps are smoothed rather than kept as creases
                // (measured in docs/results.md; the thesis presets keep 0.35).
                sigma_s: if matches!(preset, Preset::Noise | Preset::Auto) {
                    0.7
                } else {
                    0.35
                },
                ..BilateralParams::default()
            },
            vertex_update: VertexUpdateParams {
                iterations: ver,
                tangential_iterations: match preset {
                    Preset::Staircase | Preset::Noise | Preset::Auto => 5,
                    _ => 0,
                },
                fix_boundary: false,
            },
            prefilter: PrefilterParams::thesis(pre),
            guard: guard::GuardParams {
                relax_iterations: match preset {
                    Preset::Staircase | Preset::Noise => 10,
                    _ => 0,
                },
                ..guard::GuardParams::default()
            },
            volume: volume::VolumeParams {
                mode: match preset {
                    Preset::Staircase | Preset::Noise | Preset::Auto => volume::VolumeMode::Local,
                    _ => volume::VolumeMode::Off,
                },
                ..volume::VolumeParams::default()
            },
            // An O(n^3) statistic per QP (about 5 % of a pass): on request only.
            report_convexity: false,
            low_pass: None,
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
        let pre = &self.prefilter;
        if let Some(v) = pre.sigma_s
            && !(v.is_finite() && v > 0.0)
        {
            return Err(bad("prefilter_sigma_s", v, "must be a finite number > 0"));
        }
        if !(pre.sigma_c_scale.is_finite() && pre.sigma_c_scale > 0.0) {
            return Err(bad(
                "prefilter_sigma_c_scale",
                pre.sigma_c_scale,
                "must be a finite number > 0",
            ));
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
        if let Some(lp) = self.low_pass {
            if !(lp.passband > 0.0 && lp.passband < 2.0) {
                return Err(bad("low_pass.passband", lp.passband, "must be in (0, 2)"));
            }
            if !(1..=10_000).contains(&lp.iterations) {
                return Err(bad(
                    "low_pass.iterations",
                    lp.iterations,
                    "must be 1 to 10000",
                ));
            }
            if !(0.0..1.0).contains(&lp.blend) {
                return Err(bad(
                    "low_pass.blend",
                    lp.blend,
                    "must be in [0, 1) (0: the filter alone; leave `low_pass` out for the \
                     adaptive pass alone)",
                ));
            }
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
    /// Prefilter: rounds of normal then vertex iterations, the normals recomputed from the
    /// moved surface each round (3 in thesis-fandisk).
    pub prefilter_rounds: Option<usize>,
    /// Prefilter: range kernel width (default: `sigma_s`; 0.5 in the thesis presets).
    pub prefilter_sigma_s: Option<f64>,
    /// Prefilter: spatial kernel width in mean distances between the centroids of
    /// edge-adjacent faces (default 1; 1 + rounds / 100 in the thesis presets).
    pub prefilter_sigma_c_scale: Option<f64>,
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
    /// the staircase and noise presets, 0 in auto and the thesis presets).
    pub relax_iterations: Option<usize>,
    /// Tangential relaxation steps at the end of the pass (5 in the staircase, noise and auto
    /// presets).
    pub tangential_iterations: Option<usize>,
    /// Hold the boundary vertices of an open surface still (default false: they are denoised
    /// too, and the volume correction, undefined there, is skipped).
    pub fix_boundary: Option<bool>,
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
        set!(prefilter_rounds => prefilter.rounds);
        set!(prefilter_sigma_c_scale => prefilter.sigma_c_scale);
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
        set!(fix_boundary => vertex_update.fix_boundary);
        set!(volume => volume.mode);
        set!(volume_radius => volume.radius);
        set!(report_convexity => report_convexity);
        if let Some(v) = self.sigma_c {
            p.bilateral.sigma_c = Some(v);
        }
        if let Some(v) = self.prefilter_sigma_s {
            p.prefilter.sigma_s = Some(v);
        }
    }
}
