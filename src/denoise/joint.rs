//! Joint denoising of a label complex (issue 15): one pass over all interfaces together, so
//! that every vertex moves once for all the labels that use it and the interfaces stay shared.
//!
//! # What it computes
//! [`denoise_labels`] runs the denoiser ([`super::denoise_fixed`]) on the complex of all
//! interfaces of a [`LabelSurfaces`] (one mesh over the shared vertex array; not a manifold
//! where three or more labels meet), with the *seam* vertices held at their input positions: the
//! vertices that lie on faces of three or more labels (background included), i.e. on the lines
//! and points where three or more labels meet. Elsewhere a vertex lies on one interface between
//! two labels, whose faces around it form a disc, so the denoiser sees an ordinary surface
//! there. The faces (and so the interfaces, by index) do not change; only positions do.
//!
//! Then each label's enclosed volume is restored to its value before the pass: with `g_Lv` the
//! gradient of label `L`'s volume with respect to vertex `v`, the free vertices move by
//! `d_v = sum_L lambda_L g_Lv` (the smallest displacement that changes the volumes by the
//! requested amounts, to first order), `lambda` from the `K x K` system
//! `sum_v g_Mv . g_Lv lambda_L = dV_M` over the `K` labels (a free vertex touches two labels, so
//! the system is a graph Laplacian of the label adjacency grounded at the background), a few
//! Newton rounds. The move goes through the fold guard (no new intersection among all faces of
//! all labels, no face turned beyond the guard's limit against the reference).
//!
//! # Guarantees
//! - Every label's surface keeps its connectivity (closed, manifold, outward as it was) and the
//!   interfaces stay identical by index; the seams do not move.
//! - With the guard on (the presets), no two faces of the complex cross unless they did before
//!   the pass: in particular no label's surface intersects itself or another's.
//! - Each label's volume is restored to the pass input's (to the guard's limits).

use super::guard::FoldGuard;
use super::{DenoiseError, DenoiseParams, DenoiseReport, denoise_fixed};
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
    /// Vertices held still because three or more labels meet there.
    pub seam_vertices: usize,
    /// Per label: volume before the pass, after the denoiser, after the per-label correction
    /// (mesh units cubed).
    pub volumes: Vec<LabelVolumeChange>,
    /// Vertices whose volume-correction step the fold guard shortened or undid.
    pub correction_vertices_held: usize,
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

/// Moves the free vertices of `pos` so that each label's volume is `target` (see the module
/// docs); `rounds` Newton steps. Returns the moved positions.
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
    let pass = denoise_fixed(&mut complex, params, reference, Some(&fixed))?;
    let after_pass = label_volumes(s, complex.positions());
    let mut correction_vertices_held = 0;
    let pos: Vec<Point3<f64>> = if params.volume.mode != super::volume::VolumeMode::Off {
        let from = complex.positions().to_vec();
        let mut to = correct_volumes(s, &from, &fixed, &before, 4);
        if params.guard.enabled {
            let topo = Topology::build(&complex);
            let mut guard = FoldGuard::new(complex.faces(), &topo, &from, reference, &params.guard);
            guard.enforce(&from, &mut to, true);
            correction_vertices_held = guard.finish(&to, |p| *p).vertices_held_back;
        }
        to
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
        volumes,
        correction_vertices_held,
    })
}
