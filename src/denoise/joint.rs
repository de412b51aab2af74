//! Joint denoising of a label complex (issue 15): one pass over all interfaces together, so
//! that every vertex moves once for all the labels that use it and the interfaces stay shared.
//!
//! # What it computes
//! [`denoise_labels`] runs the denoiser ([`super::denoise_with`]) on the complex of all
//! interfaces of a [`LabelSurfaces`] (one mesh over the shared vertex array; not a manifold
//! where three or more labels meet), with the *seam* vertices held at their input positions: the
//! vertices that lie on faces of three or more labels (background included), i.e. on the lines
//! and points where three or more labels meet. Elsewhere a vertex lies on one interface between
//! two labels, whose faces around it form a disc, so the denoiser sees an ordinary surface
//! there. The faces (and so the interfaces, by index) do not change; only positions do.
//!
//! Before the pass the seam curves themselves are smoothed ([`smooth_seams`]: Taubin steps
//! along each curve, the points where curves meet held still, through the fold guard), so
//! that the seams do not keep the staircase of the voxels that the pass removes around them.
//!
//! Then each label's enclosed volume is restored to its value before the pass: with `g_Lv` the
//! gradient of label `L`'s volume with respect to vertex `v`, every vertex but the seam
//! junctions moves by `d_v = sum_L lambda_L g_Lv` (the smallest displacement that changes the
//! volumes by the requested amounts, to first order), `lambda` from the `K x K` system
//! `sum_v g_Mv . g_Lv lambda_L = dV_M` over the `K` labels (a vertex inside an interface touches
//! two labels, one on a seam curve three or more; the system is a graph Laplacian of the label
//! adjacency grounded at the background), a few Newton rounds. The move goes through the fold
//! guard (no new intersection among all faces of all labels, no face turned beyond the guard's
//! limit against the reference).
//!
//! # Guarantees
//! - Every label's surface keeps its connectivity (closed, manifold, outward as it was) and the
//!   interfaces stay identical by index; a seam vertex stays on the same faces of the same
//!   labels (it moves only by the smoothing of its seam curve), and where curves meet it does
//!   not move.
//! - With the guard on (the presets), no two faces of the complex cross unless they did before
//!   the pass: in particular no label's surface intersects itself or another's.
//! - Each label's volume is restored to the pass input's (to the guard's limits).

use super::guard::FoldGuard;
use super::{DenoiseError, DenoiseParams, DenoiseReport, PassInput, denoise_with};
use crate::mesh::{Topology, signed_volume_of};
use crate::surface::labels::LabelSurfaces;
use nalgebra::{DMatrix, DVector, Point3, Vector3};
use serde::Serialize;
use std::collections::BTreeMap;

/// What one joint pass did.
#[derive(Debug, Clone, Serialize)]
pub struct JointReport {
    /// The denoiser's report of the complex.
    pub pass: DenoiseReport,
    /// Vertices where three or more labels meet (held still by the pass itself).
    pub seam_vertices: usize,
    /// Per label: volume before the pass, after the denoiser, after the per-label correction
    /// (mesh units cubed).
    pub volumes: Vec<LabelVolumeChange>,
    /// Vertices whose volume-correction step the fold guard shortened or undid.
    pub correction_vertices_held: usize,
    /// The smoothing of the seam curves before the pass.
    pub seams: SeamSmoothing,
}

/// What the smoothing along the seams did (see [`smooth_seams`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SeamSmoothing {
    /// Seam vertices on a seam curve (two seam neighbours), which were smoothed.
    pub curve_vertices: usize,
    /// Seam vertices where curves meet or end (held still).
    pub junctions: usize,
    /// Curve vertices whose step the fold guard shortened or undid.
    pub held_back: usize,
    /// Largest step of a curve vertex (mesh units).
    pub max_step: f64,
}

/// Taubin steps (pairs of a `lambda` and a `mu` step) along the seam curves.
pub const SEAM_STEPS: usize = 10;
/// Taubin's shrinking step along a seam curve.
pub const SEAM_LAMBDA: f64 = 0.5;
/// Taubin's inflating step (Taubin 1995: `1/lambda + 1/mu` about 0.1, a pass band near 0.1).
pub const SEAM_MU: f64 = -0.53;

/// The seam graph of a label complex: for every vertex, its neighbours along the edges that
/// three or more faces of the complex share (the lines where three or more labels meet),
/// increasing.
pub fn seam_graph(faces: &[[u32; 3]], n_vertices: usize) -> Vec<Vec<u32>> {
    let mut edges: Vec<(u32, u32)> = faces
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    edges.sort_unstable();
    let mut out = vec![Vec::new(); n_vertices];
    for run in edges.chunk_by(|x, y| x == y) {
        if run.len() >= 3 {
            let (a, b) = run[0];
            out[a as usize].push(b);
            out[b as usize].push(a);
        }
    }
    for n in &mut out {
        n.sort_unstable();
    }
    out
}

/// Smooths the seam curves of the label complex `complex` in place: Taubin's lambda-mu
/// smoothing (Taubin 1995) of each vertex with exactly two seam neighbours towards their
/// midpoint ([`SEAM_STEPS`] pairs of steps), the junctions (one or more than two seam
/// neighbours) held still; then the moves go through the fold guard (no new crossing among all
/// faces, no face turned beyond the limit against `reference`). So a seam's staircase becomes
/// a smooth curve that the pass then fits the interfaces to; the seam stays on its labels'
/// interfaces by construction (the faces do not change).
pub fn smooth_seams(
    complex: &mut crate::mesh::TriMesh,
    reference: Option<&[Point3<f64>]>,
    guard: &super::guard::GuardParams,
) -> SeamSmoothing {
    let graph = seam_graph(complex.faces(), complex.n_vertices());
    let topo = Topology::build(complex);
    smooth_seam_curves(complex, &graph, &topo, reference, guard)
}

/// [`smooth_seams`] with the seam graph and the complex's topology given.
fn smooth_seam_curves(
    complex: &mut crate::mesh::TriMesh,
    graph: &[Vec<u32>],
    topo: &Topology,
    reference: Option<&[Point3<f64>]>,
    guard: &super::guard::GuardParams,
) -> SeamSmoothing {
    let curve: Vec<u32> = (0..graph.len() as u32)
        .filter(|&v| graph[v as usize].len() == 2)
        .collect();
    let mut report = SeamSmoothing {
        curve_vertices: curve.len(),
        junctions: graph
            .iter()
            .filter(|n| !n.is_empty() && n.len() != 2)
            .count(),
        ..SeamSmoothing::default()
    };
    if curve.is_empty() {
        return report;
    }
    let from = complex.positions().to_vec();
    let mut to = from.clone();
    let mut next = Vec::with_capacity(curve.len());
    for step in 0..2 * SEAM_STEPS {
        let f = if step % 2 == 0 { SEAM_LAMBDA } else { SEAM_MU };
        next.clear();
        next.extend(curve.iter().map(|&v| {
            let [a, b] = [graph[v as usize][0], graph[v as usize][1]];
            let p = to[v as usize];
            let mid = nalgebra::center(&to[a as usize], &to[b as usize]);
            p + (mid - p) * f
        }));
        for (&v, &p) in curve.iter().zip(&next) {
            to[v as usize] = p;
        }
    }
    if guard.enabled {
        let mut g = FoldGuard::new(complex.faces(), topo, &from, reference, guard);
        g.enforce(&from, &mut to, true);
        report.held_back = g.finish(&to, |p| *p).vertices_held_back;
    }
    report.max_step = curve
        .iter()
        .map(|&v| (to[v as usize] - from[v as usize]).norm())
        .fold(0.0, f64::max);
    complex.positions_mut().copy_from_slice(&to);
    report
}

/// One label's volume through a joint pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LabelVolumeChange {
    pub label: u32,
    pub before: f64,
    pub after_pass: f64,
    pub after: f64,
}

/// The vertices that lie on faces of three or more labels (background included).
pub fn seam_vertices(s: &LabelSurfaces) -> Vec<bool> {
    // Up to two distinct labels per vertex; a third marks the seam.
    let mut first = vec![[u32::MAX; 2]; s.positions.len()];
    let mut seam = vec![false; s.positions.len()];
    for i in &s.interfaces {
        for t in &i.faces {
            for &v in t {
                let v = v as usize;
                for l in [i.a, i.b] {
                    let f = &mut first[v];
                    if f[0] == l || f[1] == l {
                        continue;
                    }
                    if f[0] == u32::MAX {
                        f[0] = l;
                    } else if f[1] == u32::MAX {
                        f[1] = l;
                    } else {
                        seam[v] = true;
                    }
                }
            }
        }
    }
    seam
}

/// Enclosed volume of every non-zero label of `s` at positions `pos`.
pub fn label_volumes(s: &LabelSurfaces, pos: &[Point3<f64>]) -> BTreeMap<u32, f64> {
    let mut out: BTreeMap<u32, f64> = BTreeMap::new();
    for i in &s.interfaces {
        let v = signed_volume_of(pos, &i.faces);
        if i.a != 0 {
            *out.entry(i.a).or_default() += v;
        }
        *out.entry(i.b).or_default() -= v;
    }
    out
}

/// Per interface `(a, b)`: its free vertices with their gradients of `a`'s volume.
type InterfaceGradients = BTreeMap<(u32, u32), Vec<(u32, Vector3<f64>)>>;

/// Per free vertex: its gradient for each label (index into the label list).
type VertexLabelGradients = Vec<(u32, Vec<(usize, Vector3<f64>)>)>;

/// Per free vertex and label: the gradient of the label's volume (only the interfaces' lower
/// labels are stored; the higher label's gradient is the negative).
fn volume_gradients(s: &LabelSurfaces, pos: &[Point3<f64>], fixed: &[bool]) -> InterfaceGradients {
    let mut out = BTreeMap::new();
    for i in &s.interfaces {
        let mut g: BTreeMap<u32, Vector3<f64>> = BTreeMap::new();
        for t in &i.faces {
            let p = t.map(|v| pos[v as usize].coords);
            for k in 0..3 {
                let v = t[k];
                if fixed[v as usize] {
                    continue;
                }
                let (q, r) = (p[(k + 1) % 3], p[(k + 2) % 3]);
                *g.entry(v).or_insert_with(Vector3::zeros) += q.cross(&r) / 6.0;
            }
        }
        out.insert((i.a, i.b), g.into_iter().collect());
    }
    out
}

/// Moves the vertices of `pos` not `fixed` so that each label's volume is `target` (see the
/// module docs; a vertex on a seam curve has a gradient for each of its three or more labels);
/// `rounds` Newton steps. Returns the moved positions.
fn correct_volumes(
    s: &LabelSurfaces,
    pos: &[Point3<f64>],
    fixed: &[bool],
    target: &BTreeMap<u32, f64>,
    rounds: usize,
) -> Vec<Point3<f64>> {
    let labels: Vec<u32> = target.keys().copied().collect();
    let index: BTreeMap<u32, usize> = labels.iter().enumerate().map(|(k, &l)| (l, k)).collect();
    let k = labels.len();
    let mut out = pos.to_vec();
    for _ in 0..rounds {
        let now = label_volumes(s, &out);
        let dv = DVector::from_iterator(k, labels.iter().map(|l| target[l] - now[l]));
        let scale = target.values().fold(0.0f64, |m, v| m.max(v.abs()));
        if dv.amax() <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
            break;
        }
        let grads = volume_gradients(s, &out, fixed);
        // Per vertex: its gradient for each (lower label, higher label) interface it lies on.
        let mut per_vertex: BTreeMap<u32, Vec<(u32, u32, Vector3<f64>)>> = BTreeMap::new();
        for (&(a, b), gs) in &grads {
            for &(v, g) in gs {
                per_vertex.entry(v).or_default().push((a, b, g));
            }
        }
        // d_v = sum_L lambda_L g_Lv, g_Lv = sum over its interfaces (+g for the lower label,
        // -g for the higher).
        let label_grad = |entries: &[(u32, u32, Vector3<f64>)]| -> Vec<(usize, Vector3<f64>)> {
            let mut m: BTreeMap<usize, Vector3<f64>> = BTreeMap::new();
            for &(a, b, g) in entries {
                if let Some(&ia) = index.get(&a) {
                    *m.entry(ia).or_insert_with(Vector3::zeros) += g;
                }
                if let Some(&ib) = index.get(&b) {
                    *m.entry(ib).or_insert_with(Vector3::zeros) -= g;
                }
            }
            m.into_iter().collect()
        };
        let mut gm = DMatrix::<f64>::zeros(k, k);
        let lg: VertexLabelGradients = per_vertex
            .iter()
            .map(|(&v, e)| (v, label_grad(e)))
            .collect();
        for (_, gl) in &lg {
            for &(p, gp) in gl {
                for &(q, gq) in gl {
                    gm[(p, q)] += gp.dot(&gq);
                }
            }
        }
        let diag_max = (0..k).fold(0.0f64, |m, i| m.max(gm[(i, i)]));
        if diag_max <= 0.0 {
            break;
        }
        for i in 0..k {
            gm[(i, i)] += 1e-12 * diag_max;
        }
        let Some(ch) = gm.cholesky() else { break };
        let lambda = ch.solve(&dv);
        for (v, gl) in &lg {
            let d: Vector3<f64> = gl.iter().map(|&(p, g)| g * lambda[p]).sum();
            out[*v as usize] += d;
        }
    }
    out
}

/// Rounds of [`restore_label_volumes`]: a second one spreads what the guard held back over the
/// other vertices.
const CORRECTION_ROUNDS: usize = 2;

/// Restores each label's volume to `target` from the positions of `complex` (the vertices not
/// `fixed` move, see [`correct_volumes`]), through the fold guard; where the guard shortens a
/// step, that vertex is held and the next round asks the others. Returns the positions and the
/// vertices held back in the first round.
fn restore_label_volumes(
    s: &LabelSurfaces,
    complex: &crate::mesh::TriMesh,
    topo: &Topology,
    mut fixed: Vec<bool>,
    target: &BTreeMap<u32, f64>,
    reference: Option<&[Point3<f64>]>,
    params: &DenoiseParams,
) -> (Vec<Point3<f64>>, usize) {
    let mut cur = complex.positions().to_vec();
    if !params.guard.enabled {
        return (correct_volumes(s, &cur, &fixed, target, 8), 0);
    }
    let mut first_held = 0;
    for round in 0..CORRECTION_ROUNDS {
        let wanted = correct_volumes(s, &cur, &fixed, target, 8);
        let mut to = wanted.clone();
        let mut guard = FoldGuard::new(complex.faces(), topo, &cur, reference, &params.guard);
        guard.enforce(&cur, &mut to, true);
        let held = guard.finish(&to, |p| *p).vertices_held_back;
        if round == 0 {
            first_held = held;
        }
        for (f, (a, b)) in fixed.iter_mut().zip(to.iter().zip(&wanted)) {
            *f |= a != b;
        }
        cur = to;
        if held == 0 {
            break;
        }
    }
    (cur, first_held)
}

/// One joint pass over the label complex `s` (see the module docs): positions change in place.
///
/// `reference`: positions of the complex before every pass (the marching-tetrahedra surface),
/// for the fold guard's turn test.
///
/// # Errors
/// As [`super::denoise`] (invalid parameters, an empty complex).
pub fn denoise_labels(
    s: &mut LabelSurfaces,
    params: &DenoiseParams,
    reference: Option<&[Point3<f64>]>,
) -> Result<JointReport, DenoiseError> {
    let fixed = seam_vertices(s);
    let before = label_volumes(s, &s.positions);
    let (mut complex, _) = s.complex();
    let graph = seam_graph(complex.faces(), complex.n_vertices());
    let topo = Topology::build(&complex);
    let seams = smooth_seam_curves(&mut complex, &graph, &topo, reference, &params.guard);
    let input = PassInput {
        reference,
        extra_fixed: Some(&fixed),
        crossing_free: false,
        topology: Some(&topo),
    };
    let pass = denoise_with(&mut complex, params, &input)?;
    // The volume correction may move the seam curves too (on the same faces); only the
    // junctions stay.
    let junction: Vec<bool> = fixed
        .iter()
        .zip(&graph)
        .map(|(&f, n)| f && n.len() != 2)
        .collect();
    let after_pass = label_volumes(s, complex.positions());
    let mut correction_vertices_held = 0;
    let pos: Vec<Point3<f64>> = if params.volume.mode != super::volume::VolumeMode::Off {
        let (pos, held) =
            restore_label_volumes(s, &complex, &topo, junction, &before, reference, params);
        correction_vertices_held = held;
        pos
    } else {
        complex.positions().to_vec()
    };
    let after = label_volumes(s, &pos);
    s.positions = pos;
    let volumes = before
        .iter()
        .map(|(&label, &b)| LabelVolumeChange {
            label,
            before: b,
            after_pass: after_pass[&label],
            after: after[&label],
        })
        .collect();
    Ok(JointReport {
        pass,
        seam_vertices: fixed.iter().filter(|&&f| f).count(),
        seams,
        volumes,
        correction_vertices_held,
    })
}
