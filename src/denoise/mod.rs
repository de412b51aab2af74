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
//! An optional prefilter (section 5.6: bilateral normal filtering + vertex updating, in one or
//! more rounds) runs before the loop for strong noise.
//!
//! The result is bit-identical for any number of rayon threads.

pub mod adapt;
pub mod bilateral;
pub mod guard;
pub mod joint;
mod params;
pub mod patches;
pub mod qp;
mod report;
pub mod vertex_update;
pub mod volume;

pub use params::*;
pub use report::*;

use crate::mesh::{Topology, TriMesh};
use nalgebra::{Point3, Vector3};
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

/// Face areas, centroids, unit normals and edge lengths, written straight into their four
/// arrays (no array of tuples beside them: at a million faces that was 80 MB at the noise
/// pass's peak).
fn face_geometry(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> FaceArrays {
    use rayon::prelude::*;
    let nf = faces.len();
    let mut a = vec![0.0; nf];
    let mut c = vec![Point3::origin(); nf];
    let mut n = vec![Vector3::zeros(); nf];
    let mut e = vec![[0.0; 3]; nf];
    faces
        .par_iter()
        .zip(a.par_iter_mut())
        .zip(c.par_iter_mut())
        .zip(n.par_iter_mut())
        .zip(e.par_iter_mut())
        .for_each(|((((t, ai), ci), ni), ei)| {
            let p = [
                positions[t[0] as usize],
                positions[t[1] as usize],
                positions[t[2] as usize],
            ];
            let cr = (p[1] - p[0]).cross(&(p[2] - p[0]));
            let l = cr.norm();
            *ni = if l > 0.0 { cr / l } else { Vector3::zeros() };
            *ci = Point3::from((p[0].coords + p[1].coords + p[2].coords) / 3.0);
            *ei = [
                (p[1] - p[0]).norm(),
                (p[2] - p[1]).norm(),
                (p[0] - p[2]).norm(),
            ];
            *ai = 0.5 * l;
        });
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
    denoise_with(
        mesh,
        params,
        &PassInput {
            reference,
            ..PassInput::default()
        },
    )
}

/// The relative volume change up to which a blend ([`LowPassParams::blend`]) is not
/// corrected again: the blend of two outputs whose volume was corrected differs from it by
/// second-order terms (0.002-0.03 % on a coarse noisy torus), and correcting those locally moves
/// the blend off both outputs (there 4.29 -> 4.52 degrees MSAE at a weight of 0.5).
const BLEND_VOLUME_TOLERANCE: f64 = 1e-3;

/// What a pass knows about its input besides the mesh, for [`denoise_with`].
#[derive(Debug, Clone, Copy, Default)]
pub struct PassInput<'a> {
    /// Positions of a mesh with the same faces against which the fold guard's normal test is
    /// measured too (see [`denoise_against`]).
    pub reference: Option<&'a [Point3<f64>]>,
    /// One flag per vertex: held at its input position like the boundary vertices (the seams
    /// of a label complex, [`joint`]).
    pub extra_fixed: Option<&'a [bool]>,
    /// The caller has counted the input's self-intersections exactly and found none (a
    /// pipeline counts every stage's output): the fold guard then skips its own count of the
    /// input's crossings, which only the untangling and the "tangled in the input" exemption
    /// read. Setting it for an input that does cross itself would let the guard freeze those
    /// crossings instead of undoing them; it never lets a new one through.
    pub crossing_free: bool,
    /// The topology of the mesh's faces (`Topology::build` of the mesh), when the caller has
    /// it already; built here otherwise.
    pub topology: Option<&'a Topology>,
}

/// [`denoise`] with what the caller knows about the input ([`PassInput`]).
///
/// # Errors
/// As [`denoise_against`]; a mask of another length is an invalid parameter.
pub fn denoise_with(
    mesh: &mut TriMesh,
    params: &DenoiseParams,
    input: &PassInput,
) -> Result<DenoiseReport, DenoiseError> {
    let PassInput {
        reference,
        extra_fixed,
        crossing_free,
        topology,
    } = *input;
    let t_start = Instant::now();
    let mel = check_input(mesh, params, reference, extra_fixed)?;
    let built;
    let topo = match topology {
        Some(t) if t.face_neighbors.len() == mesh.n_faces() => t,
        _ => {
            built = Topology::build(mesh);
            &built
        }
    };
    let held = Held::of(topo, mesh.n_vertices(), params, extra_fixed);
    let resolved = held.resolve(params);
    let (params, fixed) = (&resolved, &held.fixed);
    let original: Vec<Point3<f64>> = mesh.positions().to_vec();
    let (lo, hi) = crate::mesh::bounding_box(mesh).unwrap_or((Point3::origin(), Point3::origin()));
    let center = nalgebra::center(&lo, &hi);
    let inv = 1.0 / mel;
    let mut pos: Vec<Point3<f64>> = original
        .iter()
        .map(|p| Point3::from((p - center) * inv))
        .collect();
    let faces = mesh.faces().to_vec();
    let mut report = DenoiseReport::new(params, mesh, mel);
    report.free_boundary_vertices = held.free_boundary;
    let input_pos = pos.clone();
    // Small closed components stay still through the adaptive steps (see `volume`).
    let small = (params.volume.mode != volume::VolumeMode::Off).then(|| {
        volume::SmallComponents::find(
            &faces,
            &pos,
            fixed,
            volume::SMALL_EXTENT * params.volume.radius,
        )
    });
    let (still, anchored) = held.still_and_anchored(small.as_ref());
    if let Some(sc) = &small {
        report.small_components = sc.count;
        report.small_component_vertices = sc.vertices;
    }
    let mut fold_guard = params
        .guard
        .enabled
        .then(|| guard::FoldGuard::new(&faces, topo, &pos, reference, &params.guard));
    let frame = guard::OutputFrame {
        scale: mel,
        center,
        original: &original,
        normalised: &input_pos,
        fixed,
    };
    if let Some(g) = fold_guard.as_mut() {
        g.set_output_frame(frame);
        if crossing_free {
            g.assume_crossing_free();
        }
    }
    let pass = Pass {
        faces: &faces,
        topo,
        still: &still,
        anchored: &anchored,
        params,
    };
    let mut all_stats = QpTally::default();
    pass.steps(&mut pos, fold_guard.as_mut(), &mut report, &mut all_stats)?;
    let t_finish = Instant::now();
    pass.finish(
        (&input_pos, None),
        &mut pos,
        small.as_ref(),
        fold_guard.as_mut(),
        &mut report,
    );
    let mut blend_seconds = 0.0;
    if let Some(lp) = params.low_pass.filter(|lp| lp.blend > 0.0) {
        pass.blend(
            &input_pos,
            &mut pos,
            lp,
            small.as_ref(),
            fold_guard.as_mut(),
            &mut report,
        );
        blend_seconds = report.low_pass_seconds;
    }
    report.guard_and_volume_seconds = t_finish.elapsed().as_secs_f64() - blend_seconds;
    // The guard's last whole-pass check judged every moved face at its output position, so a
    // crossing-free input gives a crossing-free output.
    report.output_crossing_free = crossing_free && fold_guard.is_some();
    report.guard =
        fold_guard.map(|g| g.finish(&pos, |p| Point3::from(p.coords * mel + center.coords)));
    // Undo the normalisation; held vertices, and vertices that did not move, keep their
    // exact input positions.
    for (v, p) in mesh.positions_mut().iter_mut().enumerate() {
        *p = frame.place(v, &pos[v]);
    }
    report.qp = all_stats.stats(params.report_convexity);
    drop(pos);
    release_free_heap();
    report.total_seconds = t_start.elapsed().as_secs_f64();
    Ok(report)
}

/// Which vertices a pass holds: `fixed` (an open surface's border with `fix_boundary`, and the
/// caller's `extra_fixed`), the border itself, and how many border vertices move.
struct Held {
    fixed: Vec<bool>,
    boundary: Vec<bool>,
    free_boundary: usize,
}

impl Held {
    fn of(
        topo: &Topology,
        n_vertices: usize,
        params: &DenoiseParams,
        extra_fixed: Option<&[bool]>,
    ) -> Held {
        // An open surface's border vertices take part in vertex updating unless held
        // (`fix_boundary`); they never slide along the surface (`still_and_anchored`).
        let boundary = topo.boundary_vertices(n_vertices);
        let mut fixed = if params.vertex_update.fix_boundary {
            boundary.clone()
        } else {
            vec![false; n_vertices]
        };
        for (f, &x) in fixed.iter_mut().zip(extra_fixed.unwrap_or(&[])) {
            *f |= x;
        }
        let free_boundary = boundary
            .iter()
            .zip(&fixed)
            .filter(|(b, f)| **b && !**f)
            .count();
        Held {
            fixed,
            boundary,
            free_boundary,
        }
    }

    /// `params` with the volume correction off when the border moves: the enclosed volume of
    /// an open surface whose border moves depends on the origin, so there is nothing to keep
    /// (nor small closed components to single out).
    fn resolve(&self, params: &DenoiseParams) -> DenoiseParams {
        let mut p = *params;
        if self.free_boundary > 0 && p.volume.mode != volume::VolumeMode::Off {
            p.volume.mode = volume::VolumeMode::Off;
            tracing::debug!(
                "open surface: its {} border vertices are denoised too, and the volume \
                 correction is off (an open surface whose border moves encloses no volume); \
                 `fix_boundary: true` holds the border and keeps the correction",
                self.free_boundary
            );
        }
        p
    }

    /// What the vertex updates hold (`fixed` and the small closed components), and what the
    /// umbrella and tangential steps hold: that and the border, which they would pull inwards
    /// (a hole grows).
    fn still_and_anchored(
        &self,
        small: Option<&volume::SmallComponents>,
    ) -> (Vec<bool>, Vec<bool>) {
        let still: Vec<bool> = match small {
            Some(sc) if sc.count > 0 => (0..self.fixed.len())
                .map(|v| self.fixed[v] || sc.contains(v))
                .collect(),
            _ => self.fixed.clone(),
        };
        let anchored = if self.free_boundary > 0 {
            still
                .iter()
                .zip(&self.boundary)
                .map(|(&s, &b)| s || b)
                .collect()
        } else {
            still.clone()
        };
        (still, anchored)
    }
}

/// Hands the heap memory freed by the pass's iterations back to the operating system. The
/// neighbourhoods and memberships (about 170 MB at a million faces) live in thousands of
/// per-chunk blocks, which glibc keeps in its per-thread arenas when they are freed; without
/// this, the guard's and the report's later allocations would come on top of them.
fn release_free_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `malloc_trim` only walks glibc's own free lists; it has no preconditions.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Checks the arguments of [`denoise_with`]; returns the mean edge length.
fn check_input(
    mesh: &TriMesh,
    params: &DenoiseParams,
    reference: Option<&[Point3<f64>]>,
    extra_fixed: Option<&[bool]>,
) -> Result<f64, DenoiseError> {
    if extra_fixed.is_some_and(|x| x.len() != mesh.n_vertices()) {
        return Err(DenoiseError::InvalidParameter {
            field: "extra_fixed",
            value: format!("{} flags", extra_fixed.map_or(0, |x| x.len())),
            reason: "give one flag per vertex of the mesh",
        });
    }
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
    Ok(mel)
}

/// One pass's fixed data: the faces, their topology, the vertices that stay still, the
/// parameters.
struct Pass<'a> {
    faces: &'a [[u32; 3]],
    topo: &'a Topology,
    /// Held by the vertex updates (eq. 5-4).
    still: &'a [bool],
    /// Held by the umbrella and tangential steps too: `still` and an open surface's boundary.
    anchored: &'a [bool],
    params: &'a DenoiseParams,
}

impl Pass<'_> {
    /// The neighbourhoods at `centroids`, built in place of `previous` (whose memberships
    /// then start the QPs) when there is one.
    fn neighborhoods(
        &self,
        centroids: &[Point3<f64>],
        previous: Option<patches::Neighborhoods>,
    ) -> patches::Neighborhoods {
        let nbp = self.params.neighborhood;
        let search = patches::NeighborhoodSearch {
            adj: &patches::FaceAdjacency::new(self.faces, self.topo),
            centroids,
            max_distance: nbp.max_distance,
            max_vars: nbp.max_vars,
            min_faces: nbp.min_faces,
        };
        match previous {
            Some(p) => search.rebuild(p),
            None => search.build(),
        }
    }

    /// `bilateral.sigma_c`, else `scale` mean distances between adjacent face centroids.
    fn sigma_c(&self, centroids: &[Point3<f64>], scale: f64) -> f64 {
        self.params.bilateral.sigma_c.unwrap_or_else(|| {
            scale * bilateral::mean_adjacent_centroid_distance(centroids, &self.topo.face_neighbors)
        })
    }

    /// The pass's smoothing before its end ([`Pass::finish`]): the low-pass filter of
    /// `params.low_pass`, or the prefilter and the external iterations of the adaptive patches.
    fn steps(
        &self,
        pos: &mut Vec<Point3<f64>>,
        mut fold_guard: Option<&mut guard::FoldGuard>,
        report: &mut DenoiseReport,
        all_stats: &mut QpTally,
    ) -> Result<(), DenoiseError> {
        let params = self.params;
        if let Some(lp) = params.low_pass.filter(|lp| lp.blend == 0.0) {
            // The end of the pass (guard, volume) follows as for the adaptive steps.
            report.low_pass_seconds = self.low_pass(pos, lp);
            return Ok(());
        }
        report.prefilter_seconds = self.prefilter(pos, fold_guard.as_deref_mut());
        // After the prefilter, whose rounds resolve part of a noisy input's tangle (on the
        // thesis' Fandisk 2.395 -> 2.364 degrees against untangling first).
        if let Some(g) = fold_guard.as_deref_mut() {
            g.untangle(pos, self.anchored);
        }
        let mut previous: Option<patches::Neighborhoods> = None;
        for it in 0..params.external_iterations {
            let ir = self.external_iteration(
                it,
                pos,
                fold_guard.as_deref_mut(),
                &mut previous,
                all_stats,
            )?;
            report.iterations.push(ir);
        }
        release_free_heap();
        Ok(())
    }

    /// The windowed sinc filter of `lp` applied to `pos` in place; returns its seconds.
    fn low_pass(&self, pos: &mut [Point3<f64>], lp: LowPassParams) -> f64 {
        let t = Instant::now();
        let (off, ring) = vertex_update::vertex_rings(self.faces, self.topo, pos.len());
        crate::mesh::smooth::windowed_sinc(
            pos,
            (&off, &ring),
            self.anchored,
            lp.iterations,
            lp.passband,
        );
        t.elapsed().as_secs_f64()
    }

    /// The blend of a pass's finished adaptive output `pos` with the low-pass filter's output
    /// of the input ([`LowPassParams::blend`]): every vertex moves to `blend` times its position
    /// plus `1 - blend` times the filter's, then the pass's end settles the move (volume
    /// correction, and the fold guard from the adaptive output, which it has judged).
    fn blend(
        &self,
        input_pos: &[Point3<f64>],
        pos: &mut Vec<Point3<f64>>,
        lp: LowPassParams,
        small: Option<&volume::SmallComponents>,
        fold_guard: Option<&mut guard::FoldGuard>,
        report: &mut DenoiseReport,
    ) {
        let mut filtered = input_pos.to_vec();
        report.low_pass_seconds = self.low_pass(&mut filtered, lp);
        // The filter's pass ends with the volume correction too (its guard is the blend's).
        if self.params.volume.mode != volume::VolumeMode::Off {
            volume::preserve_volume(
                self.faces,
                self.topo,
                input_pos,
                &mut filtered,
                self.still,
                &self.params.volume,
            );
        }
        let adaptive = pos.clone();
        // What the filter holds (the border, small closed components) keeps its adaptive end.
        for (v, p) in pos.iter_mut().enumerate() {
            if !self.anchored[v] {
                *p = Point3::from(
                    adaptive[v].coords * lp.blend + filtered[v].coords * (1.0 - lp.blend),
                );
            }
        }
        self.finish((input_pos, Some(&adaptive)), pos, small, fold_guard, report);
    }

    /// The prefilter for strong noise (section 5.6): `rounds` times, bilateral normal filtering
    /// of the current surface's normals, then vertex updating. Returns its seconds (0 when off).
    fn prefilter(
        &self,
        pos: &mut Vec<Point3<f64>>,
        mut fold_guard: Option<&mut guard::FoldGuard>,
    ) -> f64 {
        let pre = self.params.prefilter;
        if pre.is_off() {
            return 0.0;
        }
        let t = Instant::now();
        // Zheng et al.'s filter over the vertex rings, the face itself excluded, as the thesis'
        // code runs it (its `bilateral_normal_filtering`), not over the patches' neighbourhoods.
        let nb = patches::Neighborhoods::vertex_rings(self.faces, self.topo);
        let sigma_s = pre.sigma_s.unwrap_or(self.params.bilateral.sigma_s);
        for _ in 0..pre.rounds {
            let (areas, centroids, mut normals, _) = face_geometry(pos, self.faces);
            let sigma_c = self.sigma_c(&centroids, pre.sigma_c_scale);
            bilateral::bilateral_filter(
                &nb,
                &areas,
                &centroids,
                &mut normals,
                sigma_c,
                sigma_s,
                pre.normal_iterations,
            );
            vertex_update::update_vertices_guarded(
                self.faces,
                self.topo,
                pos,
                &normals,
                self.still,
                pre.vertex_iterations,
                fold_guard.as_deref_mut(),
            );
        }
        t.elapsed().as_secs_f64()
    }

    /// External iteration `it` (thesis Algorithm 11): neighbourhoods, one QP per face, patch
    /// filtering (eq. 5-1), bilateral filtering (eq. 5-2), vertex updating (eq. 5-4).
    fn external_iteration(
        &self,
        it: usize,
        pos: &mut Vec<Point3<f64>>,
        fold_guard: Option<&mut guard::FoldGuard>,
        previous: &mut Option<patches::Neighborhoods>,
        all_stats: &mut QpTally,
    ) -> Result<IterationReport, DenoiseError> {
        let (faces, topo, params) = (self.faces, self.topo, self.params);
        let mut ir = IterationReport::default();
        let t = Instant::now();
        let (areas, centroids, mut normals, edge_lengths) = face_geometry(pos, faces);
        ir.geometry_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        // The previous iteration's neighbourhoods carry their memberships over as the QPs'
        // start, and are freed chunk by chunk as the new ones are built.
        let warm = previous.take().filter(|_| params.patches.warm_start);
        let mut nb = self.neighborhoods(&centroids, warm);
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
        let stats = patches::solve_patches(
            &data,
            &mut nb,
            &params.patches,
            0x5EED_0000 + it as u64,
            params.report_convexity,
            &|k| bar.inc(k),
        )?;
        bar.finish_and_clear();
        ir.qp_seconds = t.elapsed().as_secs_f64();
        ir.qp = stats.stats(params.report_convexity);
        tracing::info!(
            iteration = it + 1,
            qps = ir.qp.count,
            mean_n = ir.qp.mean_n,
            median_iterations = ir.qp.median_iterations,
            seconds = ir.qp_seconds,
            "adaptive patches"
        );
        all_stats.merge(&stats);

        let t = Instant::now();
        patches::patch_filter(&nb, &areas, &mut normals, params.patches.iterations);
        ir.patch_filter_seconds = t.elapsed().as_secs_f64();

        let t = Instant::now();
        ir.sigma_c = self.sigma_c(&centroids, 1.0);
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
            faces,
            topo,
            pos,
            &normals,
            self.still,
            params.vertex_update.iterations,
            fold_guard,
        );
        ir.vertex_update_seconds = t.elapsed().as_secs_f64();
        if params.patches.warm_start && it + 1 < params.external_iterations {
            *previous = Some(nb);
        }
        Ok(ir)
    }

    /// The end of the pass: relaxation of the spots the per-step test held back, the volume
    /// correction, then one crossing check of the whole pass (each step was judged for turned
    /// faces already). Only if what that check held back leaves the volume off by more than
    /// 1e-5 are further rounds of volume correction and check run (at most four in all).
    fn finish(
        &self,
        (input_pos, blended_from): (&[Point3<f64>], Option<&[Point3<f64>]>),
        pos: &mut Vec<Point3<f64>>,
        small: Option<&volume::SmallComponents>,
        mut fold_guard: Option<&mut guard::FoldGuard>,
        report: &mut DenoiseReport,
    ) {
        let (faces, topo, params, still) = (self.faces, self.topo, self.params, self.still);
        let anchored = self.anchored;
        // A blend's move starts from the finished adaptive output, whose own end ran already.
        let first = blended_from.is_none();
        for round in 0..4 {
            let start = match (round, blended_from) {
                (0, Some(a)) => a.to_vec(),
                (0, None) => input_pos.to_vec(),
                _ => pos.clone(),
            };
            if let (Some(g), 0, true) = (fold_guard.as_deref_mut(), round, first) {
                g.relax_held(pos, anchored, params.guard.relax_iterations);
            }
            if round == 0 && first {
                vertex_update::relax_tangentially(
                    faces,
                    topo,
                    pos,
                    anchored,
                    params.vertex_update.tangential_iterations,
                    fold_guard.as_deref_mut(),
                );
            }
            // A blend of two outputs whose volume was corrected has that volume to second
            // order; correcting it again where it does not need it moves it off both outputs.
            let settled = !first
                && volume::relative_change(faces, input_pos, pos).abs() <= BLEND_VOLUME_TOLERANCE;
            if params.volume.mode != volume::VolumeMode::Off && !settled {
                let vr =
                    volume::preserve_volume(faces, topo, input_pos, pos, still, &params.volume);
                report.volume.get_or_insert(vr);
            }
            if let Some(sc) = small.filter(|sc| sc.count > 0) {
                if round == 0 && first {
                    let (ro, rl) = vertex_update::vertex_rings(faces, topo, pos.len());
                    sc.smooth(faces, (&ro, &rl), input_pos, pos);
                } else {
                    sc.rescale(faces, input_pos, pos);
                }
            }
            let Some(g) = fold_guard.as_deref_mut() else {
                break;
            };
            g.enforce(&start, pos, true);
            let change = volume::relative_change(faces, input_pos, pos);
            if let Some(vr) = report.volume.as_mut() {
                vr.change_after = change;
            }
            if report.volume.is_none() || change.abs() <= 1e-5 || settled {
                break;
            }
        }
        // Inside the input's tangle faces may cross again: untangle what still crosses.
        if let Some(g) = fold_guard
            && g.untangle_remaining(pos, anchored, guard::FINAL_UNTANGLE_ROUNDS)
            && let Some(vr) = report.volume.as_mut()
        {
            vr.change_after = volume::relative_change(faces, input_pos, pos);
        }
    }
}
