//! The `auto` preset: the noise pass with its prefilter and range kernel chosen from the noise
//! it meets.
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
//!   the noise has not tipped over (torus knot at 0.5: 1.38 -> 0.54 x the best peer). A
//!   `sigma` from 0.16 to 0.27 is read again along the normals of the input after 20 Taubin
//!   steps, and strong noise by either reading runs the prefilter: on slivers the input's own
//!   normals are mostly noise and the first reading misses it (`Smoothed::noise`; a sliver
//!   capsule at noise 0.35: 31.3 -> 3.4 degrees MSAE, docs/results.md "Slivers");
//! - for weak noise 2 tangential relaxation steps instead of 5: weak noise distorts the
//!   triangles little, and relaxing them further slides the faces along the surface (UV sphere
//!   at 0.2: 1.10 -> 0.98 x the best peer); strong noise keeps 5;
//! - for weak noise (from 0.16 edge lengths, [`CREASE_NOISE_FLOOR`]: not the residue of a
//!   staircase pass) on a creased surface the narrow range kernel (`sigma_s` 0.5 instead of
//!   0.7): creased when [`crease_tails`], the standard deviation of the umbrella offsets after
//!   20 Taubin steps over their robust spread, is 1.2 or more (block, fandisk, twelve and
//!   SharpSphere at 0.2 read 1.27-1.56, the organic meshes 0.76-1.09; twelve at 0.2:
//!   1.09 -> 0.74 x the best peer). Strong noise keeps 0.7: there the narrow kernel keeps
//!   noise as creases (torus knot at 0.5: 0.54 -> 2.02) and the tails of creased and smooth
//!   surfaces overlap.
//!
//! - in a pipeline, for weak noise (below [`CREASE_NOISE_FLOOR`]) left from a clean image, one
//!   external iteration of 2 vertex steps instead of two of 10: the pipeline hands over the
//!   noise estimate of its marching-cubes surface, and below [`CLEAN_SOURCE_NOISE`] (0.12) what
//!   the staircase pass left is the partial-volume shape of the image, which a full noise pass
//!   smooths away (thick-slice MRI of the MNI152 white-matter map in 27 blocks and slice
//!   geometries: 0.80 x windowed sinc's MSAE and 0.72 x its distance on average, against
//!   0.83 / 0.81 with one full iteration; on nine of them 0.79 / 0.70 against 0.87 / 0.87
//!   with the full pass); speckled images read 0.17-0.22 there and keep the full pass.
//!   A pipeline whose marching-cubes stage found the image itself clean, on a near-isotropic
//!   grid (`volume::noise`), skips an `auto` pass altogether: the surface placed by the
//!   intensities is then the image's own smooth interpolant, and on 16 clean isotropic images
//!   and 9 upsampled thick-slice ones even this light pass moved it away from the truth
//!   (docs/results.md, "Clean images").
//!
//! # How long it smooths
//! From a noise estimate of [`CREASE_NOISE_FLOOR`] on (so never on what a staircase pass
//! leaves) and with the wide kernel (a creased surface under weak noise is not tried: on a
//! noisy cube the rise reads 0.0125 and 10 iterations cost 9 %), `auto` runs the pass chosen
//! above twice on copies of the input, with the preset's 5 bilateral normal iterations and with
//! [`MORE_BILATERAL_ITERATIONS`] (10), and measures the residual of each, the input's offset from the output along the output's normals: its
//! neighbour autocorrelation ([`residual_autocorrelation`]) is about 0 for white noise, below 0
//! when the pass removed only the noise's high frequencies, above 0 when it removed smooth parts
//! of the surface too. When the longer pass raises it by less than [`WHITE_RESIDUAL_RISE`]
//! (0.015) what it removed on top was still noise, and `auto` keeps 10 iterations; otherwise 5.
//! On the 88 noisy cases of the benchmark this separates exactly the cases that 10 iterations
//! help (every UV sphere, metaballs, torus knot case and gyri from 0.35 on: rises -0.017 to
//! 0.013; UV sphere at 0.2 0.98-1.09 -> 0.67-0.73 x the best peer) from those they hurt (the CAD
//! meshes, the cortex and gyri at 0.2: 0.017 to 0.21; the cortex at 0.2 0.96 -> 1.18). It is a
//! discrepancy principle on the increment, not on the level: the residual over the noise
//! estimate, the statistic first tried, reads 0.81-1.05 on both kinds alike. Where `auto` then
//! weighs its pass against the filters (closed surfaces of white noise outside pipelines, "Which
//! filter" below), the two trial passes are weighed the same way instead, and the one of lower
//! risk estimate is kept ([`AutoChoice::trial_risks`]): on the 119 trials of the benchmark's noisy
//! sets the estimate picks the pass of lower MSAE on 110, the rise on 108, and it takes the
//! coarse meshes the rise misread (a decimated torus knot and metaballs, a low-poly bone, a
//! 642-vertex icosphere: rises 0.017-0.046, 3-18 % lower MSAE with 10) to the longer pass
//! (docs/results.md, "The trial passes weighed by their risk"). The cost is the two trial
//! passes, and where they are weighed one more run of the pass not kept per probe:
//! [`auto_params_and_pass`] hands back the chosen one, which `medsurf denoise` writes when no
//! override changes it (a pipeline's pass has a reference surface and runs its own).
//!
//! # Where it smooths less
//! The same statistic, read on the pass kept (the longer, the preset's or, on creases under weak
//! noise, the narrow-kernel pass, all run on copies of the input from [`CREASE_NOISE_FLOOR`]
//! on), says when even that pass removed shape: its residual correlates with its neighbours
//! (above [`SHAPE_RESIDUAL`], 0), provided the input's own roughness is white: the residual of
//! the 20 Taubin steps of [`crease_tails`] on the input reads at most 0 too (the benchmark's
//! noisy meshes -0.13 to -0.03; the terraces and speckle blobs of a raw marching-cubes surface,
//! which the full pass must remove, read 0.04-0.25). `auto` then steps down the
//! [`LIGHTER_PASSES`], 2 bilateral
//! normal iterations with 2 patch filtering iterations, then with 1 (the preset's are 5 and 3),
//! while the residual still reads above 0. Filtering face normals over neighbourhoods of two
//! mean edge lengths flattens detail that a mesh barely resolves (folds a few edge lengths
//! wide: a decimated or coarse cortex), and rounds creases under moderate noise. On the 33
//! cases of noise draw 7 the kept pass read -0.07 to -0.045 on every smooth organic mesh (left
//! as it was, output byte-identical) and above 0 on 11 cases, the coarse nut at 0.2 among them
//! (1.15 -> 0.77 x the best peer); on coarse and decimated organic meshes it takes the cortex
//! decimated to a quarter from 1.51 to 1.18 x at 0.2 (docs/results.md, "Detail a mesh barely
//! resolves"). Each step costs one pass on a copy.
//!
//! # Which filter
//! Normal filtering over two mean edge lengths, then fitting the vertices to the normals, is not
//! always the best smoother: on meshes whose faces are large or uneven for their shape (a
//! low-poly bone, a decimated cortex, a cow of very uneven faces) a low-pass filter of the
//! vertices is closer to the surface. So from [`CREASE_NOISE_FLOOR`] on `auto` weighs the
//! adaptive pass it kept against the windowed sinc filters of [`LOW_PASS_BANDS`] (order
//! [`LOW_PASS_ITERATIONS`]; [`crate::mesh::smooth`]), each run as a pass
//! ([`super::DenoiseParams::low_pass`]: its fold guard and volume correction, no tangential
//! steps), and against the blends of the adaptive output with each filter's, by Stein's
//! unbiased estimate of the squared error along the normals ([`pass_risk`]), which needs no
//! clean surface: the residual, the noise estimate and one more run of each pass on the input
//! moved by a small random step along the normals give it. The estimate is linear in the
//! output's residual and divergence ([`RiskTerms`]), so the risk of a blend `w A + (1 - w) F`
//! is a quadratic in `w` whose minimum is in closed form (the SURE-optimal combination of
//! Luisier & Blu's SURE-LET, with two terms); `auto` takes the blend (or the filter alone,
//! `w = 0`) of least risk when it is below the adaptive pass's, and records its weight
//! ([`super::LowPassParams::blend`]). Two estimates with errors of different kinds average out
//! in a blend: where the adaptive pass and a filter are about as close to the surface (a tie
//! for the estimate), their average is closer than either (the bunny at 0.2: 4.20 and 4.00
//! degrees alone, 3.89 blended). Only closed surfaces are
//! weighed: on an open one the adaptive pass denoises the border, which the filters hold, and
//! the smoothed normals near a border are not the noise's direction; there the estimate picked
//! a filter on 3 of the benchmark's 36 open cases and all three lost (the airplane at 0.2 went
//! from 0.83 to 1.17 x the best peer). A pipeline's pass is not weighed either
//! ([`Source::from_image`]): a surface from an image has the image's structured roughness, not
//! white noise. A mesh of fewer than [`PROBE_VERTICES`] vertices is probed more than once
//! ([`probe_count`]), and one of fewer than [`MIN_WEIGHED_VERTICES`] not weighed, where the
//! estimate scatters more than the margins between the passes; nor is an input
//! whose own roughness reads structured (the residual of the 20 Taubin steps above
//! [`WHITE_INPUT_RESIDUAL`], as a raw marching-cubes surface's terraces read). On the benchmark's
//! smooth shapes and creased meshes the adaptive pass wins by far, and its weight in the
//! blend is 1 or close to it; on the real meshes of the `scanned` set and the coarse meshes the
//! filters take a large share (docs/results.md, "Real meshes made by others"), and the lowest
//! pass band where the shape is smooth over many faces (a low-poly bone, a decimated gyrus, a
//! torus of slivers; "A third pass band"). The weighing costs one more adaptive pass and two
//! low-pass passes per band (each with its probe), on copies, and the blend one more adaptive
//! pass (the one whose parameters it records).
//!
//! Parameters the user sets explicitly are applied after this choice and win (the trial passes
//! use the choice before them).

use super::{DenoiseParams, Preset};
use crate::mesh::{Topology, TriMesh};
use rayon::prelude::*;
use serde::Serialize;

/// The noise level at and above which the `auto` preset runs the prefilter, in mean edge lengths.
pub const STRONG_NOISE: f64 = 0.27;

/// The noise estimate below which the range kernel is left alone: what a staircase pass leaves
/// on a marching-cubes surface reads 0.05-0.12, noise of 0.2 edge lengths 0.20-0.26 (the
/// surfaces after a staircase pass read 0.96-1.26 in [`crease_tails`], around its threshold, and
/// the narrow kernel did nothing for them: metaballs +0.5 % and +2.8 % MSAE, fandisk -0.4 %).
pub const CREASE_NOISE_FLOOR: f64 = 0.16;

/// The noise estimate of the surface as extracted (a pipeline's marching-cubes surface, placed
/// by the intensities) below which a pass on weak noise runs one external iteration instead of
/// two, with [`CLEAN_SOURCE_VERTEX_ITERATIONS`] vertex steps: the image had next to no noise,
/// and what the staircase pass left is partial-volume shape, not noise. The marching-cubes
/// surfaces of thick-slice MRI (the MNI152 white-matter map, 2-4 slices averaged along x, y or
/// z, three blocks) read 0.06-0.085 and those of the speckled ultrasound phantoms 0.17-0.22
/// (docs/results.md, "One noise iteration on clean images").
pub const CLEAN_SOURCE_NOISE: f64 = 0.12;

/// The vertex steps of `auto`'s pass on weak noise from a clean image ([`CLEAN_SOURCE_NOISE`];
/// the `noise` preset's are 10). On 27 thick-slice MRI cases 2 read better than 0, 5 and 10 in
/// both MSAE and distance to the truth on every case tried (docs/results.md).
pub const CLEAN_SOURCE_VERTEX_ITERATIONS: usize = 2;

/// The [`crease_tails`] at and above which weak noise gets the narrow range kernel.
pub const CREASE_TAILS: f64 = 1.2;

/// The narrow range kernel width `sigma_s` for weak noise on a creased surface (the `noise`
/// preset's is 0.7).
pub const NARROW_SIGMA_S: f64 = 0.5;

/// The bilateral normal iterations (per external iteration) that `auto` tries beside the
/// preset's 5 on a noisy input (module docs, "How long it smooths").
pub const MORE_BILATERAL_ITERATIONS: usize = 10;

/// The rise of the residual's neighbour autocorrelation ([`residual_autocorrelation`]) from the
/// preset's pass to the longer one below which the longer one is kept: what the longer pass
/// removed on top was noise (organic meshes rose by -0.017 to 0.013 on the benchmark, the
/// meshes it hurts by 0.017 to 0.21; docs/results.md).
pub const WHITE_RESIDUAL_RISE: f64 = 0.015;

/// What the `auto` preset measured on its input and chose (recorded in the report).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AutoChoice {
    /// The estimated noise level along the normals, in mean edge lengths (module docs).
    pub noise_sigma: f64,
    /// The same reading along the normals of the input after 20 Taubin steps (taken when
    /// `noise_sigma` is from [`CREASE_NOISE_FLOOR`] to [`STRONG_NOISE`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_sigma_smoothed_normals: Option<f64>,
    /// True when `noise_sigma` or `noise_sigma_smoothed_normals` is at least [`STRONG_NOISE`]:
    /// the prefilter runs.
    pub strong_noise: bool,
    /// Prefilter bilateral normal iterations chosen.
    pub prefilter_normal_iterations: usize,
    /// Prefilter vertex iterations chosen.
    pub prefilter_vertex_iterations: usize,
    /// Tangential relaxation steps chosen.
    pub tangential_iterations: usize,
    /// [`crease_tails`] of the input (measured for weak noise at or above
    /// [`CREASE_NOISE_FLOOR`] only; 1 otherwise).
    pub crease_tails: f64,
    /// The bilateral range kernel width chosen.
    pub sigma_s: f64,
    /// How much the residual's neighbour autocorrelation rose from the pass with the preset's
    /// bilateral iterations to the one with [`MORE_BILATERAL_ITERATIONS`] (measured at or above
    /// [`CREASE_NOISE_FLOOR`] with the wide kernel only, by running both; 0 otherwise, infinite
    /// when a trial pass failed).
    pub residual_rise: f64,
    /// The bilateral normal iterations chosen.
    pub bilateral_iterations: usize,
    /// The [`residual_autocorrelation`] of the pass kept (measured from [`CREASE_NOISE_FLOOR`]
    /// on, where `auto` runs its passes on copies of the input).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_autocorrelation: Option<f64>,
    /// The residual autocorrelation of the 20 Taubin steps of [`crease_tails`] on the input,
    /// measured when the pass kept reads above [`SHAPE_RESIDUAL`]: above it too, the input's
    /// roughness is structured (a marching-cubes surface's terraces), its removal reads positive
    /// whatever the pass, and no lighter pass is tried.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_residual_autocorrelation: Option<f64>,
    /// How many of the [`LIGHTER_PASSES`] `auto` stepped down to because the pass before
    /// removed shape (its residual autocorrelation above [`SHAPE_RESIDUAL`], on an input whose
    /// roughness is white).
    pub lighter_steps: usize,
    /// The patch filtering iterations chosen.
    pub patch_iterations: usize,
    /// The noise estimate of the surface the pipeline extracted (its marching-cubes surface),
    /// when the pass has one ([`CLEAN_SOURCE_NOISE`]; a pipeline hands it over for the light
    /// pass only when the image itself does not read noisy, and records it either way).
    pub source_noise_sigma: Option<f64>,
    /// The external iterations chosen.
    pub external_iterations: usize,
    /// The vertex steps per external iteration chosen.
    pub vertex_iterations: usize,
    /// The risk estimates ([`pass_risk`]) of the two trial passes (the preset's bilateral
    /// iterations first, then [`MORE_BILATERAL_ITERATIONS`]), where they were weighed (module
    /// docs, "How long it smooths"): the lower one was kept.
    pub trial_risks: Option<[f64; 2]>,
    /// Stein's unbiased risk estimates ([`pass_risk`]) of the adaptive pass kept and of the
    /// [`LOW_PASS_BANDS`] filters, in that order, in units of the noise variance per vertex
    /// (measured on closed surfaces outside pipelines, from [`CREASE_NOISE_FLOOR`] on; module
    /// docs, "Which filter").
    pub risks: Option<[f64; 1 + LOW_PASS_BANDS.len()]>,
    /// The pass band of the low-pass filter taken, alone or in a blend, if one was.
    pub low_pass_band: Option<f64>,
    /// The weight of the adaptive pass's output in the blend taken (0: the filter alone), if
    /// one was ([`super::LowPassParams::blend`]).
    pub blend_weight: Option<f64>,
    /// The risk estimate of that blend.
    pub blend_risk: Option<f64>,
}

/// The robust noise level of `mesh` along its normals, in mean edge lengths (module docs);
/// 0 for a mesh without faces or edges.
pub fn estimate_noise(mesh: &TriMesh) -> f64 {
    let l = crate::mesh::mean_edge_length(mesh);
    if mesh.n_faces() == 0 || !l.is_finite() || l <= 0.0 {
        return 0.0;
    }
    let topo = Topology::build(mesh);
    let (off, ring) = super::vertex_update::vertex_rings(mesh.faces(), &topo, mesh.n_vertices());
    let normals = crate::mesh::vertex_normals_of(mesh.positions(), mesh.faces());
    offsets_sigma(mesh.positions(), &normals, (&off, &ring), l)
}

/// The robust spread ([`robust_sigma`]) of the [`umbrella_offsets`] of `pos` along `normals`,
/// in units of `l`; 0 when `l` is not a positive length or no offset is finite.
fn offsets_sigma(
    pos: &[nalgebra::Point3<f64>],
    normals: &[nalgebra::Vector3<f64>],
    rings: (&[u32], &[u32]),
    l: f64,
) -> f64 {
    if !(l.is_finite() && l > 0.0) {
        return 0.0;
    }
    let mut d: Vec<f64> = umbrella_offsets(pos, normals, rings)
        .into_iter()
        .map(|x| x / l)
        .filter(|x| x.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    robust_sigma(&mut d)
}

/// The offsets `n_v · (p_v - c_v)` of every vertex with neighbours and a normal from the
/// centroid of its neighbours (`rings` as [`super::vertex_update::vertex_rings`]), along
/// `normals` (area-weighted vertex normals, of `pos` or of a smoothed copy); only finite values.
fn umbrella_offsets(
    pos: &[nalgebra::Point3<f64>],
    normals: &[nalgebra::Vector3<f64>],
    rings: (&[u32], &[u32]),
) -> Vec<f64> {
    let (off, ring) = rings;
    (0..pos.len())
        .filter_map(|v| {
            let r = &ring[off[v] as usize..off[v + 1] as usize];
            let n = normals[v];
            if r.is_empty() || n == nalgebra::Vector3::zeros() {
                return None;
            }
            let c = r.iter().fold(nalgebra::Vector3::zeros(), |s, &u| {
                s + pos[u as usize].coords
            }) / r.len() as f64;
            Some(n.dot(&(pos[v].coords - c)))
        })
        .filter(|x| x.is_finite())
        .collect()
}

/// `1.4826 · median |x - median x|` of a non-empty slice (reordered).
fn robust_sigma(x: &mut [f64]) -> f64 {
    let med = median(x);
    let mut dev: Vec<f64> = x.iter().map(|v| (v - med).abs()).collect();
    1.4826 * median(&mut dev)
}

/// How heavy the tails of the surface's umbrella offsets are once the noise is smoothed away:
/// 20 Taubin steps (lambda 0.5, mu -0.53, uniform weights) of `mesh`, then the standard
/// deviation of the umbrella offsets over their robust spread (module docs). About 1 on a
/// smooth surface, whatever the noise was; well above 1 where creases (a few vertices with
/// large offsets) remain; infinite when every offset but a few is 0 (a clean CAD mesh);
/// 1 for a mesh without faces.
pub fn crease_tails(mesh: &TriMesh) -> f64 {
    if mesh.n_faces() == 0 {
        return 1.0;
    }
    Smoothed::of(mesh).tails()
}

/// `mesh` after the [`TAUBIN_STEPS`] of [`crease_tails`], with its vertex rings and its
/// area-weighted vertex normals: what the crease statistic and the noise reading along smoothed
/// normals ([`Smoothed::noise`]) share.
struct Smoothed<'a> {
    mesh: &'a TriMesh,
    rings: Rings,
    pos: Vec<nalgebra::Point3<f64>>,
    normals: Vec<nalgebra::Vector3<f64>>,
}

impl<'a> Smoothed<'a> {
    fn of(mesh: &'a TriMesh) -> Smoothed<'a> {
        Smoothed::with_rings(mesh, Rings::of(mesh))
    }

    /// [`Smoothed::of`] with the vertex rings of `mesh` already built.
    fn with_rings(mesh: &'a TriMesh, rings: Rings) -> Smoothed<'a> {
        let faces = mesh.faces();
        let (off, ring) = (&rings.off, &rings.ring);
        let mut pos = mesh.positions().to_vec();
        let mut next = pos.clone();
        for _ in 0..TAUBIN_STEPS {
            for f in [0.5, -0.53] {
                let cur = &pos;
                next.par_iter_mut().enumerate().for_each(|(v, out)| {
                    let r = &ring[off[v] as usize..off[v + 1] as usize];
                    if r.is_empty() {
                        *out = cur[v];
                        return;
                    }
                    let c = r.iter().fold(nalgebra::Vector3::zeros(), |s, &u| {
                        s + cur[u as usize].coords
                    }) / r.len() as f64;
                    *out = cur[v] + (c - cur[v].coords) * f;
                });
                std::mem::swap(&mut pos, &mut next);
            }
        }
        let normals = crate::mesh::vertex_normals_of(&pos, faces);
        Smoothed {
            mesh,
            rings,
            pos,
            normals,
        }
    }

    /// The [`residual_autocorrelation`] of the Taubin steps: below 0 when what they removed is
    /// white noise, above 0 when the input's roughness is itself structured (the terraces and
    /// speckle blobs of a marching-cubes surface: 0.04-0.26 on the benchmark's, against -0.11 to
    /// -0.03 on its noisy meshes).
    fn residual_autocorrelation(&self) -> f64 {
        autocorrelation_of(
            self.mesh.positions(),
            &self.pos,
            self.mesh.faces(),
            (&self.rings.off, &self.rings.ring),
        )
    }

    /// [`crease_tails`].
    fn tails(&self) -> f64 {
        let mut d = umbrella_offsets(
            &self.pos,
            &self.normals,
            (&self.rings.off, &self.rings.ring),
        );
        if d.is_empty() {
            return 1.0;
        }
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        let rs = robust_sigma(&mut d);
        if rs > 0.0 {
            std / rs
        } else if std > 0.0 {
            f64::INFINITY
        } else {
            1.0
        }
    }

    /// The noise reading of [`estimate_noise`] with the normals of the smoothed surface: the
    /// input's umbrella offsets along them, in mean edge lengths. Where the input's own normals
    /// are themselves mostly noise (slivers: a capsule whose cylinder is cut into faces 30
    /// times longer than wide reads 0.21 under noise of 0.35 edge lengths, 0.30 this way) it
    /// reads the noise the plain estimate misses; on regular meshes the two agree to 0.01 at
    /// noise 0.2.
    fn noise(&self) -> f64 {
        let l = crate::mesh::mean_edge_length(self.mesh);
        offsets_sigma(
            self.mesh.positions(),
            &self.normals,
            (&self.rings.off, &self.rings.ring),
            l,
        )
    }
}

/// The Taubin steps of [`crease_tails`].
const TAUBIN_STEPS: usize = 20;

/// The median of a non-empty slice (reordered; the upper median for even lengths).
fn median(x: &mut [f64]) -> f64 {
    let k = x.len() / 2;
    *x.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The neighbour autocorrelation of the residual of a pass: `r_v = n_v · (p_v - q_v)` for the
/// input positions `p` and the output positions `q` (`n_v` the output's area-weighted vertex
/// normal), less its mean, and then `sum_v r_v · mean_{u ~ v} r_u / sum_v r_v^2` over the vertex
/// rings of `faces`. About 0 when the residual is white noise (what the pass removed was the
/// noise), below 0 when it is only the noise's high frequencies (the pass left the low ones),
/// above 0 when it carries smooth parts of the surface (the pass removed shape). 0 when the
/// pass moved nothing or the vertex counts differ.
pub fn residual_autocorrelation(input: &TriMesh, output: &TriMesh) -> f64 {
    let n = input.n_vertices();
    if output.n_vertices() != n || output.faces() != input.faces() || n == 0 {
        return 0.0;
    }
    Rings::of(output).autocorrelation(input, output)
}

/// [`residual_autocorrelation`] over the vertex rings of the (common) faces; the vertex counts
/// and faces are the caller's to check.
fn autocorrelation_over(input: &TriMesh, output: &TriMesh, rings: (&[u32], &[u32])) -> f64 {
    autocorrelation_of(input.positions(), output.positions(), output.faces(), rings)
}

/// [`autocorrelation_over`] of positions `output` against `input` (the same vertices; `faces`
/// give the output's normals).
fn autocorrelation_of(
    input: &[nalgebra::Point3<f64>],
    output: &[nalgebra::Point3<f64>],
    faces: &[[u32; 3]],
    rings: (&[u32], &[u32]),
) -> f64 {
    let (off, ring) = rings;
    let n = input.len();
    let normals = crate::mesh::vertex_normals_of(output, faces);
    let mut r: Vec<f64> = (0..n)
        .map(|v| normals[v].dot(&(input[v] - output[v])))
        .map(|x| if x.is_finite() { x } else { 0.0 })
        .collect();
    let mean = r.iter().sum::<f64>() / n as f64;
    r.iter_mut().for_each(|x| *x -= mean);
    let (mut num, mut den) = (0.0, 0.0);
    for v in 0..n {
        let ring = &ring[off[v] as usize..off[v + 1] as usize];
        den += r[v] * r[v];
        if !ring.is_empty() {
            let m = ring.iter().map(|&u| r[u as usize]).sum::<f64>() / ring.len() as f64;
            num += r[v] * m;
        }
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Runs the pass `p` on copies of `mesh` with its bilateral iterations and with
/// [`MORE_BILATERAL_ITERATIONS`], and returns how much [`residual_autocorrelation`] rose from
/// the first to the second (None when a pass fails: the caller's own pass then reports why).
pub fn smoothing_rise(mesh: &TriMesh, p: &DenoiseParams) -> Option<f64> {
    trial_passes(mesh, p).map(|t| t.rise)
}

/// The two trial passes of [`smoothing_rise`]: their outputs and reports, and the rise.
pub struct TrialPasses {
    pub rise: f64,
    /// The pass with the preset's bilateral iterations and the one with
    /// [`MORE_BILATERAL_ITERATIONS`]: (parameters, output, report).
    pub short: (DenoiseParams, TriMesh, super::DenoiseReport),
    pub long: (DenoiseParams, TriMesh, super::DenoiseReport),
}

/// Runs the two passes of [`smoothing_rise`] and keeps their outputs (None when one fails).
pub fn trial_passes(mesh: &TriMesh, p: &DenoiseParams) -> Option<TrialPasses> {
    trial_passes_over(mesh, p, &Rings::of(mesh))
}

/// [`trial_passes`] with the input's vertex rings.
fn trial_passes_over(mesh: &TriMesh, p: &DenoiseParams, rings: &Rings) -> Option<TrialPasses> {
    let run = |iterations: usize| {
        let mut q = *p;
        q.bilateral.iterations = iterations;
        run_pass(mesh, &q)
    };
    let short = run(p.bilateral.iterations)?;
    let long = run(MORE_BILATERAL_ITERATIONS)?;
    let rise = rings.autocorrelation(mesh, &long.1) - rings.autocorrelation(mesh, &short.1);
    Some(TrialPasses { rise, short, long })
}

/// One pass `p` on a copy of `mesh`: (parameters, output, report), None when it fails.
fn run_pass(
    mesh: &TriMesh,
    p: &DenoiseParams,
) -> Option<(DenoiseParams, TriMesh, super::DenoiseReport)> {
    run_pass_over(mesh, p, None)
}

/// [`run_pass`] with the topology of `mesh`'s faces when the caller has it (passes on copies of
/// one mesh, and on its probes, share it).
fn run_pass_over(
    mesh: &TriMesh,
    p: &DenoiseParams,
    topology: Option<&Topology>,
) -> Option<(DenoiseParams, TriMesh, super::DenoiseReport)> {
    let mut out = mesh.clone();
    let input = super::PassInput {
        topology,
        ..super::PassInput::default()
    };
    let report = super::denoise_with(&mut out, p, &input).ok()?;
    Some((*p, out, report))
}

/// The vertex rings of a mesh, for the [`residual_autocorrelation`] of passes on it (every
/// pass output has the input's faces, so one set serves them all).
#[derive(Clone)]
struct Rings {
    off: Vec<u32>,
    ring: Vec<u32>,
}

impl Rings {
    fn of(mesh: &TriMesh) -> Rings {
        let topo = Topology::build(mesh);
        let (off, ring) =
            super::vertex_update::vertex_rings(mesh.faces(), &topo, mesh.n_vertices());
        Rings { off, ring }
    }

    fn autocorrelation(&self, input: &TriMesh, output: &TriMesh) -> f64 {
        autocorrelation_over(input, output, (&self.off, &self.ring))
    }

    #[cfg(test)]
    fn into_parts(self) -> (Vec<u32>, Vec<u32>) {
        (self.off, self.ring)
    }
}

/// The lighter passes `auto` steps down to, in turn, while the pass it has removed shape
/// (its residual's [`residual_autocorrelation`] above [`SHAPE_RESIDUAL`]): (bilateral normal
/// iterations, patch filtering iterations), against the preset's 5 and 3.
pub const LIGHTER_PASSES: [(usize, usize); 2] = [(2, 2), (2, 1)];

/// The [`residual_autocorrelation`] above which a pass removed shape as well as noise (about 0
/// for a white residual, below 0 when the pass left some of the noise's low frequencies): the
/// residual then holds smooth parts of the surface (module docs, "Where it smooths less").
pub const SHAPE_RESIDUAL: f64 = 0.0;

/// The residual autocorrelation of the 20 Taubin steps on the input up to which `auto` takes
/// the input's roughness for white noise when it weighs the low-pass filters (module docs,
/// "Which filter"): the benchmark's noisy meshes read -0.13 to -0.03 and a cow of very uneven
/// faces 0.004 (its faces' unevenness is shape the Taubin steps move), the terraces and speckle
/// blobs of raw marching-cubes surfaces 0.04-0.25.
pub const WHITE_INPUT_RESIDUAL: f64 = 0.02;

/// A pass chosen on a copy of the input, with its residual autocorrelation.
type Tried = (DenoiseParams, TriMesh, super::DenoiseReport, f64);

/// Steps `tried` down the [`LIGHTER_PASSES`] while its residual autocorrelation is above
/// [`SHAPE_RESIDUAL`]; returns the pass kept and how many steps were taken (a lighter pass that
/// fails ends the descent at the pass before it).
fn lighten(mesh: &TriMesh, rings: &Rings, tried: Tried) -> (Tried, usize) {
    let mut cur = tried;
    let mut steps = 0;
    for (bilateral, patch) in LIGHTER_PASSES {
        if cur.3 <= SHAPE_RESIDUAL || cur.3.is_nan() {
            break;
        }
        let mut q = cur.0;
        q.bilateral.iterations = bilateral.min(q.bilateral.iterations);
        q.patches.iterations = patch.min(q.patches.iterations);
        if q == cur.0 {
            break;
        }
        let Some((q, out, report)) = run_pass(mesh, &q) else {
            break;
        };
        let ac = rings.autocorrelation(mesh, &out);
        cur = (q, out, report, ac);
        steps += 1;
    }
    (cur, steps)
}

/// The windowed sinc pass bands (order [`LOW_PASS_ITERATIONS`]) that `auto` weighs against its
/// adaptive pass by their risk estimates (module docs, "Which filter"): a tenth of 3D Slicer's
/// default (0.001, for shapes smooth at the scale of many faces: a low-poly bone, a decimated
/// gyrus, a torus of slivers), 3D Slicer's default smoothing (0.01) and VTK's default (0.1,
/// about Taubin's filter). Lower bands add nothing: at 0.0003 the benchmark's sliver meshes read
/// within 4 % of 0.001, and at 0.0001 the window no longer smooths (docs/results.md, "A third
/// pass band").
pub const LOW_PASS_BANDS: [f64; 3] = [0.001, 0.01, 0.1];

/// The order of the [`LOW_PASS_BANDS`] filters (VTK's and 3D Slicer's default).
pub const LOW_PASS_ITERATIONS: usize = 20;

/// The step of the risk estimate's finite difference, in noise standard deviations. The
/// adaptive pass is not smooth at the scale of a tiny step (its neighbourhoods, active sets and
/// fold guard switch): at 0.05 the estimated difference between its risk and a filter's was
/// 0.39-0.48 above the true one on a coarse torus (0.17-0.19 at 0.2; the test below), and its
/// own risk read 0.21 for a true 0.28 on the cow at noise 0.5 (0.26 at 0.2). What `auto`
/// compares is that difference; over 132 such pairs on 66 benchmark meshes its error is 0.033
/// on average (rms 0.050) at 0.05, 0.029 (0.042) at 0.2 and 0.031 (0.057) at 0.5
/// (docs/results.md, "The probe's step").
const RISK_STEP: f64 = 0.2;

/// The fewest vertices a mesh must have for `auto` to weigh the filters: the estimate scatters
/// as `1 / sqrt(vertices x probes)` (±0.03 at 2,562 vertices and one probe), and below this
/// even [`MAX_PROBES`] probes see fewer than [`PROBE_VERTICES`]. With one probe on the
/// benchmark's 422-vertex UV sphere and 523-vertex nut the estimate picked a filter alone on 4 of
/// 18 cases and all four lost (the sphere at 0.5, draw 2: 0.68 -> 1.03 x the best peer).
pub const MIN_WEIGHED_VERTICES: usize = 250;

/// The vertices the risk estimate should see: a mesh of fewer is probed [`probe_count`] times
/// (at most [`MAX_PROBES`]) and the divergences averaged, so that the estimate's scatter, as
/// `1 / sqrt(vertices x probes)`, stays about that of one probe on this many vertices.
pub const PROBE_VERTICES: usize = 1000;

/// The most probes of a small mesh.
pub const MAX_PROBES: usize = 4;

/// How many probes the risk estimate of a mesh of `n` vertices averages.
pub fn probe_count(n: usize) -> usize {
    PROBE_VERTICES.div_ceil(n.max(1)).clamp(1, MAX_PROBES)
}

/// The input moved along `normals` by `step` times a random sign per vertex (a fixed seed, so
/// the same for every run and thread count), and those signs. The signs must be independent of
/// the vertex order: a structured sequence (a multiplicative hash of the index) correlates with
/// the neighbours of a mesh written in order and biases the divergence.
/// Probe `k` has seed `k` past the first.
fn probe(
    mesh: &TriMesh,
    normals: &[nalgebra::Vector3<f64>],
    step: f64,
    k: u64,
) -> (TriMesh, Vec<f64>) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x005E_ED0F_5CE5 + k);
    let signs: Vec<f64> = (0..mesh.n_vertices())
        .map(|_| if rng.random::<bool>() { 1.0 } else { -1.0 })
        .collect();
    let pos = mesh
        .positions()
        .iter()
        .zip(normals)
        .zip(&signs)
        .map(|((p, n), &b)| p + n * (step * b))
        .collect();
    let moved = TriMesh::new(pos, mesh.faces().to_vec()).unwrap_or_else(|_| mesh.clone());
    (moved, signs)
}

/// What [`pass_risk`] reads of one pass: the residual `r_v = n_v · (q_v - p_v)` of its output
/// `q` against the input `p` along `normals`, and the Monte-Carlo divergence
/// `div = sum_v b_v n_v · (q'_v - q_v) / step` from its output `q'` on the probed input. Both
/// are linear in the output, so a blend of two passes' outputs has the blend of their terms.
#[derive(Debug, Clone, PartialEq)]
pub struct RiskTerms {
    /// `r_v` per vertex.
    pub residual: Vec<f64>,
    /// `div`.
    pub divergence: f64,
}

impl RiskTerms {
    /// The terms of the output `out` of a pass on `input`, and `probed` of the same pass on
    /// the input moved by `step` times `signs` along `normals`; `None` when the vertex counts
    /// differ.
    pub fn of(
        input: &TriMesh,
        normals: &[nalgebra::Vector3<f64>],
        (out, probed): (&TriMesh, &TriMesh),
        (signs, step): (&[f64], f64),
    ) -> Option<RiskTerms> {
        let n = input.n_vertices();
        if out.n_vertices() != n || probed.n_vertices() != n || normals.len() != n {
            return None;
        }
        let (p, q, qp) = (input.positions(), out.positions(), probed.positions());
        let mut divergence = 0.0;
        let residual = (0..n)
            .map(|v| {
                divergence += signs[v] * normals[v].dot(&(qp[v] - q[v])) / step;
                normals[v].dot(&(q[v] - p[v]))
            })
            .collect();
        Some(RiskTerms {
            residual,
            divergence,
        })
    }

    /// Stein's unbiased risk estimate from these terms with noise `s` (module docs of
    /// [`pass_risk`]): `(|r|^2 - N s^2 + 2 s^2 div) / (N s^2)`.
    pub fn risk(&self, s: f64) -> f64 {
        self.blended(self, 1.0, s)
    }

    /// The risk of the output `w` times this pass's plus `1 - w` times `other`'s.
    pub fn blended(&self, other: &RiskTerms, w: f64, s: f64) -> f64 {
        let n = self.residual.len();
        if n == 0 || s.is_nan() || s <= 0.0 || other.residual.len() != n {
            return f64::NAN;
        }
        let rr: f64 = self
            .residual
            .iter()
            .zip(&other.residual)
            .map(|(a, b)| (w * a + (1.0 - w) * b).powi(2))
            .sum();
        let div = w * self.divergence + (1.0 - w) * other.divergence;
        let nf = n as f64;
        (rr - nf * s * s + 2.0 * s * s * div) / (nf * s * s)
    }

    /// The weight `w` in [0, 1] of this pass's output in its blend with `other`'s that
    /// minimises [`RiskTerms::blended`] (the risk is quadratic in `w`):
    /// `w = -(r_o · (r - r_o) + s^2 (div - div_o)) / |r - r_o|^2`, clamped; 1 when the two
    /// outputs have the same residual.
    pub fn best_weight(&self, other: &RiskTerms, s: f64) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for (a, b) in self.residual.iter().zip(&other.residual) {
            num += b * (a - b);
            den += (a - b) * (a - b);
        }
        num += s * s * (self.divergence - other.divergence);
        let w = -num / den;
        if den > 0.0 && w.is_finite() {
            w.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }
}

/// Stein's unbiased risk estimate of a pass's squared error along `normals`, per vertex and in
/// units of the noise variance `s^2` (Stein 1981; the Monte-Carlo divergence of Ramani, Blu &
/// Unser 2008): `(|r|^2 - N s^2 + 2 s^2 div) / (N s^2)` for the residual `r_v = n_v · (q_v - p_v)`
/// of the output `q` against the input `p`, and `div = sum_v b_v n_v · (q'_v - q_v) / step` from
/// the output `q'` of the same pass on the input moved by `step b_v` along `n_v` (random signs).
/// For white noise of standard deviation `s` along the normals its expectation is the mean
/// squared distance from the output to the clean surface along them, whatever the pass; it
/// needs no clean surface.
pub fn pass_risk(
    input: &TriMesh,
    normals: &[nalgebra::Vector3<f64>],
    s: f64,
    outputs: (&TriMesh, &TriMesh),
    probe: (&[f64], f64),
) -> f64 {
    RiskTerms::of(input, normals, outputs, probe).map_or(f64::NAN, |t| t.risk(s))
}

/// The weight of the adaptive pass in a blend is rounded to `1 / BLEND_STEPS` (a readable,
/// repeatable parameter); a weight that rounds to 1 keeps the adaptive pass alone.
const BLEND_STEPS: f64 = 100.0;

/// What [`least_risk`] chose.
struct Weighed {
    params: DenoiseParams,
    kept: (TriMesh, super::DenoiseReport),
    risks: [f64; 1 + LOW_PASS_BANDS.len()],
    band: Option<f64>,
    blend: Option<(f64, f64)>,
}

/// A pass's parameters, output and report.
type Pass = (DenoiseParams, TriMesh, super::DenoiseReport);

/// What Stein's risk estimate of a pass needs of `auto`'s input (module docs, "Which filter"):
/// the normals and the noise `s` (mesh units) along them, the probes and the input's topology,
/// the same for every pass weighed.
struct Weigher<'a> {
    mesh: &'a TriMesh,
    normals: Vec<nalgebra::Vector3<f64>>,
    s: f64,
    step: f64,
    topo: Topology,
    probes: Vec<(TriMesh, Vec<f64>)>,
}

impl<'a> Weigher<'a> {
    /// For noise `sigma` mean edge lengths along `normals`.
    fn new(mesh: &'a TriMesh, normals: &[nalgebra::Vector3<f64>], sigma: f64) -> Weigher<'a> {
        let s = sigma * crate::mesh::mean_edge_length(mesh);
        let step = RISK_STEP * s;
        let probes = (0..probe_count(mesh.n_vertices()) as u64)
            .map(|k| probe(mesh, normals, step, k))
            .collect();
        Weigher {
            mesh,
            normals: normals.to_vec(),
            s,
            step,
            topo: Topology::build(mesh),
            probes,
        }
    }

    /// Pass `q` on `m`, the input or a probe (all have the input's faces: one topology serves).
    fn run(&self, m: &TriMesh, q: &DenoiseParams) -> Option<Pass> {
        run_pass_over(m, q, Some(&self.topo))
    }

    /// The [`RiskTerms`] of pass `q` whose output on the input is `out`, the divergence averaged
    /// over the probes (the residual is the same for every probe).
    fn terms(&self, q: &DenoiseParams, out: &TriMesh) -> Option<RiskTerms> {
        let mut terms: Option<RiskTerms> = None;
        for (probed, signs) in &self.probes {
            let (_, out_probed, _) = self.run(probed, q)?;
            let t = RiskTerms::of(
                self.mesh,
                &self.normals,
                (out, &out_probed),
                (signs, self.step),
            )?;
            match terms.as_mut() {
                Some(acc) => acc.divergence += t.divergence,
                None => terms = Some(t),
            }
        }
        terms.map(|mut t| {
            t.divergence /= self.probes.len() as f64;
            t
        })
    }
}

/// The pass `auto` keeps among its adaptive pass `kept` (parameters `p`; its [`RiskTerms`]
/// when the trial measured them), the [`LOW_PASS_BANDS`] filters and the blends of the adaptive
/// output with each filter's: the lowest [`pass_risk`] by `weigher`. The risk of a
/// blend follows from the two passes' [`RiskTerms`] (they are linear in the output), and the
/// weight of least risk from a quadratic ([`RiskTerms::best_weight`]); the pass the blend's
/// parameters describe is then run ([`super::LowPassParams::blend`]). A filter alone is the
/// blend of weight 0. Returns the parameters, the output and report, the risks of the
/// adaptive pass and of each filter alone (adaptive first), the pass band taken, if any, and
/// the weight and risk of the blend.
fn least_risk(
    weigher: &Weigher,
    (p, kept): (DenoiseParams, (TriMesh, super::DenoiseReport)),
    kept_terms: Option<RiskTerms>,
) -> Weighed {
    let (mesh, s) = (weigher.mesh, weigher.s);
    let mut w = Weighed {
        params: p,
        kept,
        risks: [f64::NAN; 1 + LOW_PASS_BANDS.len()],
        band: None,
        blend: None,
    };
    let Some(adaptive) = kept_terms.or_else(|| weigher.terms(&p, &w.kept.0)) else {
        return w;
    };
    let r0 = adaptive.risk(s);
    w.risks[0] = r0;
    // (risk, weight, band) of the best blend, and the filter's pass.
    let mut best: Option<((f64, f64, f64), Pass)> = None;
    for (i, band) in LOW_PASS_BANDS.into_iter().enumerate() {
        let q = low_pass_of(&p, band, 0.0);
        let Some(pass) = weigher.run(mesh, &q) else {
            continue;
        };
        let Some(filter) = weigher.terms(&q, &pass.1) else {
            continue;
        };
        w.risks[i + 1] = filter.risk(s);
        let weight = (adaptive.best_weight(&filter, s) * BLEND_STEPS).round() / BLEND_STEPS;
        let r = adaptive.blended(&filter, weight, s);
        if weight < 1.0 && r < r0 && best.as_ref().is_none_or(|b| r < b.0.0) {
            best = Some(((r, weight, band), pass));
        }
    }
    let Some(((r, weight, band), (q, out, report))) = best else {
        return w;
    };
    w.band = Some(band);
    w.blend = Some((weight, r));
    if weight == 0.0 {
        (w.params, w.kept) = (q, (out, report));
        return w;
    }
    if let Some((b, out, report)) = weigher.run(mesh, &low_pass_of(&p, band, weight)) {
        (w.params, w.kept) = (b, (out, report));
    } else {
        (w.band, w.blend) = (None, None);
    }
    w
}

/// The pass of `p` blended at `weight` with the windowed sinc filter of pass band `band` (order
/// [`LOW_PASS_ITERATIONS`]; [`super::LowPassParams`]). At the weight 0, the filter alone as
/// `auto` weighs it: without tangential steps, since the filter's uniform weights already even
/// out the vertices along the surface.
fn low_pass_of(p: &DenoiseParams, band: f64, weight: f64) -> DenoiseParams {
    let mut q = *p;
    q.low_pass = Some(super::LowPassParams {
        passband: band,
        iterations: LOW_PASS_ITERATIONS,
        blend: weight,
    });
    if weight == 0.0 {
        q.vertex_update.tangential_iterations = 0;
    }
    q
}

/// The `auto` preset's parameters for `mesh` and what was measured (module docs).
pub fn auto_params(mesh: &TriMesh) -> (DenoiseParams, AutoChoice) {
    let (p, c, _) = auto_params_and_pass(mesh);
    (p, c)
}

/// What a pipeline read of the surface a pass's input came from, and of its image
/// ([`auto_params_from`]). The default knows nothing (`medsurf denoise`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Source {
    /// [`estimate_noise`] of the marching-cubes surface.
    pub surface_noise: Option<f64>,
    /// Whether its image reads clean ([`crate::volume::ImageNoise::is_clean`]); `None`: not
    /// read (a mask surface, or no interior to read).
    pub image_clean: Option<bool>,
    /// The pass input was extracted from an image (a pipeline's pass): its roughness is the
    /// image's (partial-volume terraces, speckle blobs), not white noise along the normals, so
    /// the risk estimate that weighs the low-pass filters does not hold, and they are not
    /// weighed (module docs, "Which filter").
    pub from_image: bool,
}

impl Source {
    /// A surface extracted from an image, known only by its noise estimate.
    pub fn surface(noise: f64) -> Source {
        Source {
            surface_noise: Some(noise),
            image_clean: None,
            from_image: true,
        }
    }
}

/// [`auto_params`] for a pass whose input came from `source`: on weak noise below
/// [`CREASE_NOISE_FLOOR`] from a clean source (a surface estimate below [`CLEAN_SOURCE_NOISE`],
/// and an image that does not read noisy), one external iteration of
/// [`CLEAN_SOURCE_VERTEX_ITERATIONS`] vertex steps. A surface that reads smooth from an image
/// that reads noisy (a large smooth shape under speckle) gets the full pass (docs/results.md,
/// "Speckled images that read smooth"). The surface estimate is recorded either way.
pub fn auto_params_from(mesh: &TriMesh, source: Source) -> (DenoiseParams, AutoChoice) {
    let (mut p, mut c, _) = choose(mesh, !source.from_image);
    c.source_noise_sigma = source.surface_noise;
    let clean_source = source.surface_noise.is_some_and(|s| s < CLEAN_SOURCE_NOISE)
        && source.image_clean != Some(false);
    if c.noise_sigma < CREASE_NOISE_FLOOR && clean_source {
        p.external_iterations = 1;
        p.vertex_update.iterations = CLEAN_SOURCE_VERTEX_ITERATIONS;
        c.external_iterations = p.external_iterations;
        c.vertex_iterations = p.vertex_update.iterations;
    }
    (p, c)
}

/// [`auto_params`], and when the choice ran trial passes, the one with the chosen parameters:
/// `medsurf denoise` then writes that output instead of running the same pass a third time
/// (the pass is deterministic, so the result is the same).
pub fn auto_params_and_pass(
    mesh: &TriMesh,
) -> (
    DenoiseParams,
    AutoChoice,
    Option<(TriMesh, super::DenoiseReport)>,
) {
    choose(mesh, true)
}

/// What `auto` reads of its input to decide whether it weighs passes by their risk, measured
/// once and kept for the report.
struct Input<'a, 'b> {
    mesh: &'a TriMesh,
    rings: &'b Rings,
    smoothed: &'b mut Option<Smoothed<'a>>,
    autocorrelation: &'b mut Option<f64>,
}

impl<'a> Input<'a, '_> {
    /// The input after 20 Taubin steps, made on first use.
    fn smoothed(&mut self) -> &Smoothed<'a> {
        let (mesh, rings) = (self.mesh, self.rings);
        self.smoothed
            .get_or_insert_with(|| Smoothed::with_rings(mesh, rings.clone()))
    }

    /// Whether passes on the input (`report` of one of them) are weighed by their risk: closed
    /// surfaces only (on an open one the adaptive pass moves the border, which the filters
    /// hold), of [`MIN_WEIGHED_VERTICES`] or more, and only where the input's own roughness
    /// reads white, as the estimate assumes (not a marching-cubes surface's terraces; module
    /// docs, "Which filter").
    fn weighable(&mut self, report: &super::DenoiseReport) -> bool {
        if report.free_boundary_vertices != 0 || self.mesh.n_vertices() < MIN_WEIGHED_VERTICES {
            return false;
        }
        self.residual_autocorrelation() <= WHITE_INPUT_RESIDUAL
    }

    /// The residual autocorrelation of the Taubin steps on the input (how white its own
    /// roughness reads), measured on first use.
    fn residual_autocorrelation(&mut self) -> f64 {
        if let Some(x) = *self.autocorrelation {
            return x;
        }
        let x = self.smoothed().residual_autocorrelation();
        *self.autocorrelation = Some(x);
        x
    }

    /// The risk estimate's setting for noise `sigma` along the smoothed normals.
    fn weigher(&mut self, sigma: f64) -> Weigher<'a> {
        let mesh = self.mesh;
        Weigher::new(mesh, &self.smoothed().normals, sigma)
    }
}

/// The trial pass `auto` keeps (module docs, "How long it smooths"): where `weigher` is given,
/// the one of lower risk estimate, with its [`RiskTerms`] and both estimates (the shorter
/// pass's first); elsewhere, or when an estimate fails, the longer pass when the residual's
/// rise is below [`WHITE_RESIDUAL_RISE`].
fn keep_trial(
    t: TrialPasses,
    weigher: Option<&Weigher>,
) -> (Pass, Option<RiskTerms>, Option<[f64; 2]>) {
    let terms = weigher.and_then(|w| {
        let short = w.terms(&t.short.0, &t.short.1)?;
        let long = w.terms(&t.long.0, &t.long.1)?;
        let risks = [short.risk(w.s), long.risk(w.s)];
        risks
            .iter()
            .all(|r| r.is_finite())
            .then_some((short, long, risks))
    });
    match terms {
        Some((_, long, r)) if r[1] < r[0] => (t.long, Some(long), Some(r)),
        Some((short, _, r)) => (t.short, Some(short), Some(r)),
        None if t.rise < WHITE_RESIDUAL_RISE => (t.long, None, None),
        None => (t.short, None, None),
    }
}

/// [`auto_params_and_pass`], weighing the low-pass filters only when `weigh_filters`.
fn choose(
    mesh: &TriMesh,
    weigh_filters: bool,
) -> (
    DenoiseParams,
    AutoChoice,
    Option<(TriMesh, super::DenoiseReport)>,
) {
    let mut p = DenoiseParams::from_preset(Preset::Auto);
    let sigma = estimate_noise(mesh);
    // Weak noise by the input's own normals: read it again along smoothed ones, which slivers
    // cannot fool (module docs); the crease statistic comes from the same smoothed surface.
    let mut smoothed = ((CREASE_NOISE_FLOOR..STRONG_NOISE).contains(&sigma) && mesh.n_faces() > 0)
        .then(|| Smoothed::of(mesh));
    let sigma_smoothed = smoothed.as_ref().map(Smoothed::noise);
    let strong = sigma >= STRONG_NOISE || sigma_smoothed.is_some_and(|s| s >= STRONG_NOISE);
    if strong {
        p.prefilter.normal_iterations = 3;
        p.prefilter.vertex_iterations = 7;
    } else {
        p.vertex_update.tangential_iterations = 2;
    }
    let tails = match &smoothed {
        Some(sm) if !strong => sm.tails(),
        _ => 1.0,
    };
    if tails >= CREASE_TAILS {
        p.bilateral.sigma_s = NARROW_SIGMA_S;
    }
    // Noisy: with the wide kernel try the longer pass too (module docs, "How long it smooths"),
    // with the narrow one run the pass; then step down while it removed shape ("Where it
    // smooths less").
    let (mut rise, mut autocorrelation, mut lighter) = (0.0, None, 0);
    let mut input_autocorrelation = None;
    let (mut risks, mut low_pass_band, mut blend) = (None, None, None);
    let (mut kept, mut kept_terms, mut trial_risks) = (None, None, None);
    let noise = sigma_smoothed.map_or(sigma, |x| x.max(sigma));
    let mut weigher: Option<Weigher> = None;
    if sigma >= CREASE_NOISE_FLOOR {
        let rings = smoothed
            .as_ref()
            .map_or_else(|| Rings::of(mesh), |sm| sm.rings.clone());
        let mut input = Input {
            mesh,
            rings: &rings,
            smoothed: &mut smoothed,
            autocorrelation: &mut input_autocorrelation,
        };
        let tried = if tails < CREASE_TAILS {
            match trial_passes_over(mesh, &p, &rings) {
                Some(t) => {
                    rise = t.rise;
                    if weigh_filters && input.weighable(&t.short.2) {
                        weigher = Some(input.weigher(noise));
                    }
                    let (pass, terms, r) = keep_trial(t, weigher.as_ref());
                    (kept_terms, trial_risks) = (terms, r);
                    Some(pass)
                }
                None => {
                    rise = f64::INFINITY;
                    None
                }
            }
        } else {
            run_pass(mesh, &p)
        };
        if let Some((q, out, report)) = tried {
            let ac = rings.autocorrelation(mesh, &out);
            // A positive reading means shape only where the input's own roughness is white.
            if ac > SHAPE_RESIDUAL {
                input.residual_autocorrelation();
            }
            let tried = (q, out, report, ac);
            let ((q, out, report, ac), steps) = match *input.autocorrelation {
                Some(x) if x > SHAPE_RESIDUAL => (tried, 0),
                _ => lighten(mesh, &rings, tried),
            };
            (autocorrelation, lighter) = (Some(ac), steps);
            if weigher.is_none() && weigh_filters && input.weighable(&report) {
                weigher = Some(input.weigher(noise));
            }
            if let Some(wr) = &weigher {
                // The trial's terms are of the pass kept unless a lighter one replaced it.
                let w = least_risk(wr, (q, (out, report)), kept_terms.filter(|_| steps == 0));
                (p, risks, low_pass_band, blend) = (w.params, Some(w.risks), w.band, w.blend);
                kept = Some(w.kept);
            } else {
                p = q;
                kept = Some((out, report));
            }
        }
    }
    let choice = AutoChoice {
        noise_sigma: sigma,
        noise_sigma_smoothed_normals: sigma_smoothed,
        strong_noise: strong,
        prefilter_normal_iterations: p.prefilter.normal_iterations,
        prefilter_vertex_iterations: p.prefilter.vertex_iterations,
        tangential_iterations: p.vertex_update.tangential_iterations,
        crease_tails: tails,
        sigma_s: p.bilateral.sigma_s,
        residual_rise: rise,
        bilateral_iterations: p.bilateral.iterations,
        residual_autocorrelation: autocorrelation,
        input_residual_autocorrelation: input_autocorrelation,
        lighter_steps: lighter,
        patch_iterations: p.patches.iterations,
        source_noise_sigma: None,
        external_iterations: p.external_iterations,
        vertex_iterations: p.vertex_update.iterations,
        trial_risks,
        risks,
        low_pass_band,
        blend_weight: blend.map(|b| b.0),
        blend_risk: blend.map(|b| b.1),
    };
    (p, choice, kept)
}

impl Preset {
    /// The preset's parameters for `mesh`: `auto` measures the mesh (and says what it chose),
    /// every other preset ignores it.
    pub fn params_for(self, mesh: &TriMesh) -> (DenoiseParams, Option<AutoChoice>) {
        self.params_from(mesh, Source::default())
    }

    /// [`Preset::params_for`] for a pass whose input came from `source` ([`auto_params_from`]).
    pub fn params_from(
        self,
        mesh: &TriMesh,
        source: Source,
    ) -> (DenoiseParams, Option<AutoChoice>) {
        match self {
            Preset::Auto => {
                let (p, c) = auto_params_from(mesh, source);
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
    use nalgebra::{Point3, Vector3};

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
    fn weak_noise_on_creases_gets_the_narrow_range_kernel() {
        // A cube keeps heavy-tailed offsets along its edges after the Taubin steps (4.7 clean,
        // 2.1 at 0.2); a torus does not (0.76 / 0.98), nor a noisy icosphere (1.02). (A clean
        // icosphere reads 1.3, its twelve valence-5 vertices; on a clean mesh the range kernel
        // hardly matters.)
        for (m, noise, creased) in [
            (shapes::cube_grid(30, 10.0), [0.0, 0.2], true),
            (shapes::torus(10.0, 3.0, 96, 32), [0.0, 0.2], false),
            (shapes::icosphere(4, 10.0), [0.1, 0.2], false),
            (shapes::cube_grid(30, 10.0), [0.1, 0.12], true),
        ] {
            for s in noise {
                let noisy = if s > 0.0 {
                    with_noise(&m, s, 5)
                } else {
                    m.clone()
                };
                let t = crease_tails(&noisy);
                assert_eq!(t >= CREASE_TAILS, creased, "noise {s}: tails {t}");
                let (p, c) = Preset::Auto.params_for(&noisy);
                let c = c.unwrap();
                assert!(!c.strong_noise);
                // Below the floor (a clean mesh, or what a staircase pass leaves) the kernel
                // stays wide and the tails are not measured.
                let above = c.noise_sigma >= CREASE_NOISE_FLOOR;
                assert_eq!(c.crease_tails == 1.0, !above || t == 1.0, "noise {s}");
                let want = if creased && above {
                    NARROW_SIGMA_S
                } else {
                    0.7
                };
                assert_eq!((p.bilateral.sigma_s, c.sigma_s), (want, want));
            }
        }
        // Strong noise keeps the wide kernel and does not measure the tails.
        let (p, c) = Preset::Auto.params_for(&with_noise(&shapes::cube_grid(30, 10.0), 0.5, 5));
        assert_eq!((p.bilateral.sigma_s, c.unwrap().crease_tails), (0.7, 1.0));
    }

    #[test]
    fn the_residual_autocorrelation_tells_noise_from_shape() {
        let clean = shapes::icosphere(4, 10.0);
        let noisy = with_noise(&clean, 0.2, 9);
        // Removing exactly the noise leaves a white residual.
        let white = residual_autocorrelation(&noisy, &clean);
        assert!(white.abs() < 0.05, "white {white}");
        // One umbrella step removes the noise's high frequencies only.
        let topo = Topology::build(&noisy);
        let (off, ring) =
            super::super::vertex_update::vertex_rings(noisy.faces(), &topo, noisy.n_vertices());
        let pos = noisy.positions();
        let step: Vec<_> = (0..pos.len())
            .map(|v| {
                let r = &ring[off[v] as usize..off[v + 1] as usize];
                let c = r.iter().fold(nalgebra::Vector3::zeros(), |s, &u| {
                    s + pos[u as usize].coords
                }) / r.len() as f64;
                pos[v] + (c - pos[v].coords) * 0.5
            })
            .collect();
        let step = TriMesh::new(step, noisy.faces().to_vec()).unwrap();
        let high = residual_autocorrelation(&noisy, &step);
        assert!(high < -0.1, "high-pass {high}");
        // Flattening a smooth bump as well puts shape into the residual.
        let n = crate::mesh::vertex_normals(&clean);
        let bumped: Vec<_> = noisy
            .positions()
            .iter()
            .zip(clean.positions())
            .zip(&n)
            .map(|((p, c), n)| p - n * (0.3 * (c.x / 3.0).sin()))
            .collect();
        let bumped = TriMesh::new(bumped, noisy.faces().to_vec()).unwrap();
        let shape = residual_autocorrelation(&noisy, &bumped);
        assert!(shape > 0.3, "shape {shape}");
        assert_eq!(residual_autocorrelation(&noisy, &noisy), 0.0);
    }

    #[test]
    fn the_kept_trial_pass_is_the_chosen_pass() {
        // Where the choice ran trial passes it hands back the one with the chosen parameters,
        // which `medsurf denoise` writes instead of running it again: it must be that pass.
        let torus = with_noise(&shapes::torus(10.0, 3.0, 64, 24), 0.25, 5);
        let (p, c, kept) = auto_params_and_pass(&torus);
        let (out, report) = kept.expect("the rule tries both passes here");
        assert_eq!(report.params, p);
        let mut again = torus.clone();
        super::super::denoise(&mut again, &p).unwrap();
        assert_eq!(out.positions(), again.positions());
        assert_eq!(c.bilateral_iterations, p.bilateral.iterations);
        // Below the noise floor nothing is tried and nothing is kept.
        let (_, _, none) = auto_params_and_pass(&with_noise(&shapes::icosphere(4, 10.0), 0.1, 4));
        assert!(none.is_none());
    }

    #[test]
    fn auto_smooths_longer_only_where_the_residual_stays_noise() {
        // A noisy torus: 10 bilateral iterations remove only more noise (rise 0.013; MSAE 1.71
        // -> 1.32 degrees); a cube under strong noise: they round its edges and the residual
        // takes up their shape (rise 0.15; 4.99 -> 8.45 degrees).
        let torus = with_noise(&shapes::torus(10.0, 3.0, 96, 32), 0.25, 4);
        let (p, c) = Preset::Auto.params_for(&torus);
        let c = c.unwrap();
        assert!(c.residual_rise < WHITE_RESIDUAL_RISE, "{c:?}");
        assert_eq!((p.bilateral.iterations, c.bilateral_iterations), (10, 10));
        // Its residual is noise: no lighter pass.
        assert!(
            c.residual_autocorrelation.unwrap() < SHAPE_RESIDUAL,
            "{c:?}"
        );
        assert_eq!((c.lighter_steps, p.patches.iterations), (0, 3));
        let cube = shapes::cube_grid(30, 10.0);
        let (p, c) = Preset::Auto.params_for(&with_noise(&cube, 0.35, 4));
        let c = c.unwrap();
        assert!(c.residual_rise > 0.1, "{c:?}");
        assert_eq!((p.bilateral.iterations, c.bilateral_iterations), (5, 5));
        // A creased surface under weak noise (the narrow kernel) is not tried: on the cube at
        // 0.2 the rise reads 0.0125 but 10 iterations cost 9 % (1.37 -> 1.50 degrees). Nor is a
        // mesh below the noise floor.
        for (m, s) in [(cube, 0.2), (shapes::icosphere(4, 10.0), 0.1)] {
            let (p, c) = Preset::Auto.params_for(&with_noise(&m, s, 4));
            assert_eq!((p.bilateral.iterations, c.unwrap().residual_rise), (5, 0.0));
        }
    }

    /// An icosphere of radius 10 with folds of 2 mm amplitude and about 7 mm wavelength: detail
    /// a coarse mesh barely resolves, as on a decimated cortex.
    fn folded(level: u32) -> TriMesh {
        let s = shapes::icosphere(level, 10.0);
        let pos = s
            .positions()
            .iter()
            .map(|p| {
                let w = (0.9 * p.x).sin() * (0.9 * p.y).sin() + (0.9 * p.z).cos();
                nalgebra::Point3::from(p.coords * (1.0 + 0.1 * w))
            })
            .collect();
        TriMesh::new(pos, s.faces().to_vec()).unwrap()
    }

    #[test]
    fn auto_smooths_less_where_the_pass_removed_shape() {
        // Folds of about 9 edge lengths under noise of 0.2: the preset's pass flattens them (its
        // residual autocorrelation reads 0.57, MSAE 13.2 degrees); both lighter passes are
        // taken (0.25 after the last one, 7.3 degrees).
        let clean = folded(4);
        let noisy = with_noise(&clean, 0.2, 6);
        let (p, c, kept) = auto_params_and_pass(&noisy);
        let mut standard = DenoiseParams::from_preset(Preset::Auto);
        standard.vertex_update.tangential_iterations = 2;
        let mut out = noisy.clone();
        super::super::denoise(&mut out, &standard).unwrap();
        assert!(residual_autocorrelation(&noisy, &out) > 0.3);
        // The input's own roughness is white noise.
        assert!(
            c.input_residual_autocorrelation.unwrap() < SHAPE_RESIDUAL,
            "{c:?}"
        );
        assert!(!c.strong_noise && c.sigma_s == 0.7, "{c:?}");
        assert_eq!(c.lighter_steps, 2, "{c:?}");
        assert_eq!(
            (p.bilateral.iterations, p.patches.iterations),
            LIGHTER_PASSES[1]
        );
        assert_eq!(
            (c.bilateral_iterations, c.patch_iterations),
            LIGHTER_PASSES[1]
        );
        let (kept, report) = kept.unwrap();
        assert_eq!(report.params, p);
        // The lighter adaptive pass (weighed against the low-pass filters afterwards).
        let mut adaptive = p;
        adaptive.low_pass = None;
        adaptive.vertex_update.tangential_iterations = 2; // the filter's pass has none
        let mut lighter = noisy.clone();
        super::super::denoise(&mut lighter, &adaptive).unwrap();
        let ac = residual_autocorrelation(&noisy, &lighter);
        assert_eq!(c.residual_autocorrelation, Some(ac));
        let msae = |m: &TriMesh| crate::metrics::compare(m, &clean).unwrap().msae_deg;
        let (light, full) = (msae(&lighter), msae(&out));
        assert!(light < 0.65 * full, "{light} against {full}");
        // Pinned about 5 % above the value measured on 2026-12-25 (7.309 degrees).
        assert!(light <= 1.05 * 7.309, "{light}");
        // Weighed by their risk estimates, the low-pass filter of VTK's default pass band beats
        // even the lighter pass here (measured 4.090 degrees on 2026-12-25).
        assert_eq!(c.low_pass_band, Some(0.1), "{c:?}");
        assert!(msae(&kept) <= 1.05 * 4.090, "{}", msae(&kept));
        // The kept pass is the chosen one.
        let mut again = noisy.clone();
        super::super::denoise(&mut again, &p).unwrap();
        assert_eq!(kept.positions(), again.positions());
    }

    #[test]
    fn structured_roughness_is_smoothed_fully() {
        // Bands of alternating radius 2-3 edges wide, as a marching-cubes surface's terraces:
        // the input's roughness is itself correlated (its Taubin residual reads 0.15 and 0.12),
        // the pass's residual reads positive for removing it (0.41, 0.22), and no lighter pass
        // is taken.
        for (amp, freq) in [(0.04, 2.0), (0.03, 3.0)] {
            let s = shapes::icosphere(4, 10.0);
            let band = |p: &nalgebra::Point3<f64>| 1.0 + amp * (freq * p.z).sin().signum();
            let pos = s
                .positions()
                .iter()
                .map(|p| nalgebra::Point3::from(p.coords * band(p)))
                .collect();
            let banded = TriMesh::new(pos, s.faces().to_vec()).unwrap();
            let (p, c, kept) = auto_params_and_pass(&banded);
            assert!(c.residual_autocorrelation.unwrap() > 0.1, "{c:?}");
            assert!(c.input_residual_autocorrelation.unwrap() > 0.05, "{c:?}");
            assert_eq!(c.lighter_steps, 0, "{c:?}");
            assert!(
                p.bilateral.iterations >= 5 && p.patches.iterations == 3,
                "{c:?}"
            );
            assert_eq!(kept.unwrap().1.params, p);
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

    /// Slivers (a torus cut 400 times around and 12 times across its tube: faces 12 times longer
    /// than wide) under noise of 0.35 edge lengths: their own normals are mostly noise and the
    /// plain estimate reads weak noise; along the smoothed surface's normals it reads strong
    /// noise, and the prefilter runs. A regular torus at 0.2 reads the same both ways and keeps
    /// the weak-noise choice.
    /// `m` through the windowed sinc filter of pass band `band` (order
    /// [`LOW_PASS_ITERATIONS`]) over `rings`, nothing held.
    fn low_passed(m: &TriMesh, (off, ring): &(Vec<u32>, Vec<u32>), band: f64) -> TriMesh {
        let mut pos = m.positions().to_vec();
        let held = vec![false; pos.len()];
        crate::mesh::smooth::windowed_sinc(&mut pos, (off, ring), &held, LOW_PASS_ITERATIONS, band);
        TriMesh::new(pos, m.faces().to_vec()).unwrap()
    }

    /// The true mean squared error of `pos` along `normals` from `clean`'s vertices, over `s^2`:
    /// what [`pass_risk`] estimates.
    fn error_along(pos: &[Point3<f64>], clean: &TriMesh, normals: &[Vector3<f64>], s: f64) -> f64 {
        let sum: f64 = (pos.iter().zip(clean.positions()).zip(normals))
            .map(|((q, c), n)| n.dot(&(q - c)).powi(2))
            .sum();
        sum / (clean.n_vertices() as f64 * s * s)
    }

    #[test]
    fn the_risk_estimate_weighs_the_adaptive_pass_on_a_coarse_torus() {
        // A torus of 32 x 8 segments under noise 0.35 and 0.5: what `auto` compares is the
        // difference in risk between its adaptive pass and a filter. The adaptive pass switches
        // (neighbourhoods, active sets, the fold guard) within a tiny probe step; at the step of
        // 0.05 the estimated difference was 0.48 and 0.39 above the true one, at 0.2 it is 0.17
        // and 0.19 above.
        let clean = shapes::torus(10.0, 2.0, 32, 8);
        let normals = crate::mesh::vertex_normals(&clean);
        let l = crate::mesh::mean_edge_length(&clean);
        for (sigma, seed) in [(0.35, 4), (0.5, 5)] {
            let noisy = with_noise(&clean, sigma, seed);
            let (s, step) = (sigma * l, RISK_STEP * sigma * l);
            let (probed, signs) = probe(&noisy, &normals, step, 0);
            let (mut adaptive, _) = auto_params(&noisy);
            adaptive.low_pass = None;
            let filter = low_pass_of(&adaptive, 0.1, 0.0);
            let [(risk_a, truth_a), (risk_f, truth_f)] = [adaptive, filter].map(|p| {
                let (_, out, _) = run_pass_over(&noisy, &p, None).unwrap();
                let (_, out_probed, _) = run_pass_over(&probed, &p, None).unwrap();
                let risk = pass_risk(&noisy, &normals, s, (&out, &out_probed), (&signs, step));
                (risk, error_along(out.positions(), &clean, &normals, s))
            });
            // The filter is far closer here (true risks 0.57 and 0.16 at 0.35); the order
            // holds at either step, the size of the gap only at the larger one.
            assert!(truth_f < truth_a && risk_f < risk_a, "noise {sigma}");
            let error = (risk_a - risk_f) - (truth_a - truth_f);
            assert!(
                error.abs() < 0.3,
                "noise {sigma}: difference off by {error}"
            );
        }
    }

    #[test]
    fn the_trial_passes_are_weighed_by_their_risk() {
        // A 642-vertex icosphere under noise 0.35 and 0.5: 10 bilateral iterations bring it
        // closer to the sphere, but its residual's rise (0.026 and 0.023) is above
        // `WHITE_RESIDUAL_RISE`, so the rise alone kept 5. Weighed by their risk estimates the
        // longer pass is kept, and it is closer along the normals (true risks 0.048 against
        // 0.067 and 0.024 against 0.040).
        let clean = shapes::icosphere(3, 10.0);
        let normals = crate::mesh::vertex_normals(&clean);
        let l = crate::mesh::mean_edge_length(&clean);
        for (sigma, seed) in [(0.35, 4), (0.5, 5)] {
            let noisy = with_noise(&clean, sigma, seed);
            let (p, c, _) = auto_params_and_pass(&noisy);
            assert!(
                c.residual_rise >= WHITE_RESIDUAL_RISE,
                "noise {sigma}: {c:?}"
            );
            let [short, long] = c
                .trial_risks
                .expect("a closed mesh of white noise is weighed");
            assert!(long < short, "noise {sigma}: {short} {long}");
            assert_eq!(c.bilateral_iterations, MORE_BILATERAL_ITERATIONS);
            let [truth_short, truth_long] = [5, MORE_BILATERAL_ITERATIONS].map(|it| {
                let mut q = p;
                (q.low_pass, q.bilateral.iterations) = (None, it);
                let (_, out, _) = run_pass_over(&noisy, &q, None).unwrap();
                error_along(out.positions(), &clean, &normals, sigma * l)
            });
            assert!(
                truth_long < 0.8 * truth_short,
                "noise {sigma}: {truth_short} {truth_long}"
            );
        }
        // A mesh too small to weigh keeps the rise's verdict.
        let small = with_noise(&shapes::ellipsoid(2, [10.0, 7.0, 4.5]), 0.35, 4);
        assert!(small.n_vertices() < MIN_WEIGHED_VERTICES);
        let (_, c, _) = auto_params_and_pass(&small);
        assert!(c.trial_risks.is_none() && c.risks.is_none());
        let long = c.residual_rise < WHITE_RESIDUAL_RISE;
        assert_eq!(c.bilateral_iterations == MORE_BILATERAL_ITERATIONS, long);
    }

    #[test]
    fn the_risk_estimate_follows_the_error_of_a_filter() {
        // White noise along the normals of an icosphere, removed by the low-pass filters
        // `auto` weighs: the estimate (which sees only the noisy input, the output and one
        // probed output) agrees with the true mean squared error along the normals.
        let clean = shapes::icosphere(4, 10.0);
        let normals = crate::mesh::vertex_normals(&clean);
        let l = crate::mesh::mean_edge_length(&clean);
        for (sigma, seed) in [(0.2, 3), (0.5, 4), (0.2, 5), (0.5, 8)] {
            let noisy = with_noise(&clean, sigma, seed);
            let s = sigma * l;
            let step = RISK_STEP * s;
            let (probed, signs) = probe(&noisy, &normals, step, 0);
            for band in LOW_PASS_BANDS {
                let rings = Rings::of(&noisy).into_parts();
                let (out, out_probed) = (
                    low_passed(&noisy, &rings, band),
                    low_passed(&probed, &rings, band),
                );
                let risk = pass_risk(&noisy, &normals, s, (&out, &out_probed), (&signs, step));
                let truth = error_along(out.positions(), &clean, &normals, s);
                // One probe: its off-diagonal terms scatter the estimate by a few hundredths
                // (measured -0.01 to +0.05 here); a missing or doubled divergence term would be
                // off by 0.1-0.4.
                assert!(
                    (risk - truth).abs() < 0.07,
                    "noise {sigma}, band {band}: risk {risk}, truth {truth}"
                );
            }
        }
    }

    #[test]
    fn a_blend_of_two_passes_has_the_risk_of_its_terms() {
        // The two filters' outputs on a noisy icosphere: the blend's risk from their terms
        // follows the true error of the blended output, and the weight of least risk is the
        // minimum of that quadratic (a grid of weights finds none lower).
        let clean = shapes::icosphere(4, 10.0);
        let normals = crate::mesh::vertex_normals(&clean);
        let l = crate::mesh::mean_edge_length(&clean);
        let rings = Rings::of(&clean).into_parts();
        for (sigma, seed) in [(0.2, 3), (0.5, 4)] {
            let noisy = with_noise(&clean, sigma, seed);
            let (s, step) = (sigma * l, RISK_STEP * sigma * l);
            let (probed, signs) = probe(&noisy, &normals, step, 0);
            let [a, b] = [0.01, 0.1].map(|band| {
                (
                    low_passed(&noisy, &rings, band),
                    low_passed(&probed, &rings, band),
                )
            });
            let ta = RiskTerms::of(&noisy, &normals, (&a.0, &a.1), (&signs, step)).unwrap();
            let tb = RiskTerms::of(&noisy, &normals, (&b.0, &b.1), (&signs, step)).unwrap();
            let w = ta.best_weight(&tb, s);
            let best = ta.blended(&tb, w, s);
            for k in 0..=20 {
                let x = k as f64 / 20.0;
                assert!(best <= ta.blended(&tb, x, s) + 1e-12, "{w} {x}");
            }
            assert_eq!(ta.risk(s), ta.blended(&tb, 1.0, s));
            // A mesh of this size is probed once; smaller ones more often, up to four times.
            assert_eq!(
                [clean.n_vertices(), 999, 422, 100].map(probe_count),
                [1, 2, 3, 4]
            );
            assert_eq!(tb.risk(s), ta.blended(&tb, 0.0, s));
            let blended: Vec<_> = (a.0.positions().iter().zip(b.0.positions()))
                .map(|(x, y)| Point3::from(x.coords * w + y.coords * (1.0 - w)))
                .collect();
            let truth = error_along(&blended, &clean, &normals, s);
            assert!((best - truth).abs() < 0.07, "{sigma}: {best} vs {truth}");
        }
    }

    #[test]
    fn a_torus_of_slivers_takes_the_lowest_pass_band() {
        // A torus cut 400 times around and 12 times across its tube (faces ten times longer
        // than wide) under noise of 0.2 mean edge lengths: normals over two edge lengths see a
        // fifth of the tube, and the shape is smooth over many faces, so the lowest pass band
        // reads the lowest risk, and its normals are far closer than those of 3D Slicer's
        // default pass band.
        let clean = shapes::torus(10.0, 3.0, 400, 12);
        let msae = |m: &TriMesh| crate::metrics::compare(m, &clean).unwrap().msae_deg;
        for seed in [5, 6] {
            let noisy = with_noise(&clean, 0.2, seed);
            let (p, c, kept) = auto_params_and_pass(&noisy);
            let risks = c.risks.unwrap();
            assert_eq!(c.low_pass_band, Some(LOW_PASS_BANDS[0]), "{c:?}");
            assert!(risks[1] < risks[2] && risks[1] < risks[0], "{risks:?}");
            let (kept, _) = kept.unwrap();
            let mut slicer = noisy.clone();
            let mut adaptive = p;
            adaptive.low_pass = None;
            super::super::denoise(&mut slicer, &low_pass_of(&adaptive, 0.01, 0.0)).unwrap();
            let (got, before) = (msae(&kept), msae(&slicer));
            assert!(got < 0.9 * before, "seed {seed}: {got} against {before}");
            // Pinned about 5 % above the values measured on 2026-12-25 (7.260 and 7.142
            // degrees, against 8.403 and 8.607 with the pass band 0.01).
            assert!(got <= 1.05 * 7.26, "seed {seed}: {got}");
        }
    }

    #[test]
    fn auto_takes_the_filter_of_least_risk() {
        // A torus coarse around its tube (2,400 faces, 10 around the tube: 36 degrees between
        // neighbouring faces there) under noise of 0.3 edge lengths: a low-pass filter of the
        // vertices is closer to it along the normals than normal filtering over two edge
        // lengths, the risk estimate says so, and the blend it takes is closer than both. A
        // noisy cube keeps the adaptive pass, which keeps its creases.
        let along_normals = |m: &TriMesh, c: &TriMesh| {
            error_along(m.positions(), c, &crate::mesh::vertex_normals(c), 1.0)
        };
        let msae = |m: &TriMesh, c: &TriMesh| crate::metrics::compare(m, c).unwrap().msae_deg;
        for (clean, low) in [
            (shapes::torus(10.0, 3.0, 120, 10), true),
            (shapes::cube_grid(20, 10.0), false),
        ] {
            let noisy = with_noise(&clean, 0.3, 8);
            let (p, c, kept) = auto_params_and_pass(&noisy);
            let risks = c.risks.unwrap();
            assert_eq!(c.low_pass_band.is_some(), low, "{c:?}");
            // A pipeline's pass (a surface from an image, whose roughness is not white noise)
            // does not weigh the filters.
            let (q, from_image) = Preset::Auto.params_from(&noisy, Source::surface(0.3));
            let from_image = from_image.unwrap();
            assert!(
                from_image.risks.is_none() && q.low_pass.is_none(),
                "{from_image:?}"
            );
            assert_eq!(p.low_pass.map(|l| l.passband), c.low_pass_band);
            assert_eq!(p.low_pass.map(|l| l.blend), c.blend_weight);
            // The kept pass is the chosen one, parameters and all.
            let (kept, _) = kept.unwrap();
            let mut again = noisy.clone();
            super::super::denoise(&mut again, &p).unwrap();
            assert_eq!(kept.positions(), again.positions());
            // The adaptive pass alone and the filter alone (as weighed).
            let mut adaptive = p;
            adaptive.low_pass = None;
            let filter = low_pass_of(&adaptive, c.low_pass_band.unwrap_or(0.01), 0.0);
            let run = |q: &DenoiseParams| {
                let mut m = noisy.clone();
                super::super::denoise(&mut m, q).unwrap();
                m
            };
            let (a, f) = (run(&adaptive), run(&filter));
            let e = [&kept, &a, &f].map(|m| along_normals(m, &clean));
            if let (Some(b), Some(r)) = (c.low_pass_band, c.blend_risk) {
                // Taken with a lower risk than the adaptive pass's and at most the filter's
                // own (a weight of 0 is a candidate); and truly closer along the normals.
                let alone = risks[1 + LOW_PASS_BANDS.iter().position(|&x| x == b).unwrap()];
                assert!(r < risks[0] && r <= alone + 1e-3, "{c:?}");
                assert!(e[0] < e[1] && e[0] <= 1.02 * e[2], "{e:?} {c:?}");
            } else {
                assert_eq!(kept.positions(), a.positions());
                assert!(msae(&kept, &clean) < msae(&f, &clean));
            }
        }
    }

    #[test]
    fn slivers_are_read_along_smoothed_normals() {
        let slivers = with_noise(&shapes::torus(10.0, 3.0, 400, 12), 0.35, 3);
        let (p, c) = auto_params(&slivers);
        let smoothed = c.noise_sigma_smoothed_normals.unwrap();
        assert!(c.noise_sigma < 0.25, "{c:?}");
        assert!(smoothed > 0.28, "{c:?}");
        assert!(c.strong_noise && c.crease_tails == 1.0, "{c:?}");
        assert_eq!(
            (p.prefilter.normal_iterations, p.prefilter.vertex_iterations),
            (3, 7)
        );
        let regular = with_noise(&shapes::torus(10.0, 3.0, 96, 32), 0.2, 3);
        let (p, c) = auto_params(&regular);
        let smoothed = c.noise_sigma_smoothed_normals.unwrap();
        assert!((smoothed - c.noise_sigma).abs() < 0.015, "{c:?}");
        assert!(
            !c.strong_noise && p.prefilter.normal_iterations == 0,
            "{c:?}"
        );
        assert_eq!(c.crease_tails, crease_tails(&regular));
        // Strong noise by the plain estimate needs no second reading.
        let strong = with_noise(&shapes::torus(10.0, 3.0, 96, 32), 0.5, 3);
        let (_, c) = auto_params(&strong);
        assert!(
            c.strong_noise && c.noise_sigma_smoothed_normals.is_none(),
            "{c:?}"
        );
    }

    #[test]
    fn weak_noise_from_a_clean_image_gets_one_external_iteration() {
        let weak = with_noise(&shapes::icosphere(4, 10.0), 0.05, 3);
        let two = Preset::Auto.params_for(&weak).0.external_iterations;
        assert_eq!(two, 2);
        for (source, expected) in [
            (None, two),
            (Some(0.07), 1),
            (Some(CLEAN_SOURCE_NOISE), two),
            (Some(0.2), two),
        ] {
            let from = Source {
                surface_noise: source,
                image_clean: None,
                from_image: true,
            };
            let (p, c) = Preset::Auto.params_from(&weak, from);
            let c = c.unwrap();
            assert_eq!(
                (p.external_iterations, c.external_iterations),
                (expected, expected),
                "{source:?}"
            );
            assert_eq!(c.source_noise_sigma, source);
            let steps = if expected == 1 {
                CLEAN_SOURCE_VERTEX_ITERATIONS
            } else {
                10
            };
            assert_eq!(
                (p.vertex_update.iterations, c.vertex_iterations),
                (steps, steps)
            );
            // Nothing else changes.
            let mut q = p;
            q.external_iterations = two;
            q.vertex_update.iterations = 10;
            assert_eq!(q, Preset::Auto.params_for(&weak).0);
        }
        // An image that reads noisy keeps both iterations whatever its surface read (the
        // estimate is still recorded); one that reads clean does not change the surface's verdict.
        for (image_clean, expected) in [(Some(false), two), (Some(true), 1), (None, 1)] {
            let from = Source {
                surface_noise: Some(0.07),
                image_clean,
                from_image: true,
            };
            let (p, c) = Preset::Auto.params_from(&weak, from);
            assert_eq!(p.external_iterations, expected, "{image_clean:?}");
            assert_eq!(c.unwrap().source_noise_sigma, Some(0.07));
        }
        // Noise the pass itself measures keeps both iterations whatever the source read.
        let noisy = with_noise(&shapes::icosphere(4, 10.0), 0.35, 3);
        let (p, _) = Preset::Auto.params_from(&noisy, Source::surface(0.05));
        assert_eq!(p.external_iterations, two);
        // Other presets ignore the source.
        let (p, c) = Preset::Noise.params_from(&weak, Source::surface(0.05));
        assert!(c.is_none() && p == DenoiseParams::from_preset(Preset::Noise));
    }
}
