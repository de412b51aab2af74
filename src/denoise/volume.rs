//! Volume preservation of a pass: a local correction, then an exact global one.
//!
//! # What it computes
//! Smoothing a surface moves each vertex along its normal by `d_v = (x_v - x0_v) . n0_v`
//! (x0: the pass input, n0: its area-weighted vertex normals). The high-frequency part of `d` is
//! the smoothing itself (steps of a staircase, noise); its low-frequency part is shrinkage, which
//! on thin structures (a wire, a thin bone plate, a gyrus) removes a large share of their volume
//! while a global count barely moves. The local correction removes that part: `d` is low-passed
//! over the surface (repeated area-weighted averaging over the faces around each vertex, about
//! `radius^2` times, so a Gaussian of a few `radius` mean edge lengths), and every vertex moves
//! back by it, `x_v <- x_v - lowpass(d)_v n_v`. Then a uniform offset `t` along the vertex normals
//! (Newton on V(t), dV/dt = area) restores the input's enclosed volume exactly. The denoiser
//! passes the whole correction through its fold guard, so it cannot fold the surface.
//!
//! Boundary (`fixed`) vertices do not move.

use crate::mesh::{Topology, signed_volume_of, vertex_normals_of};
use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How a pass keeps the enclosed volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema, Default)]
#[serde(rename_all = "kebab-case")]
pub enum VolumeMode {
    /// Nothing (the thesis' method as printed).
    Off,
    /// The low-frequency normal displacement undone locally, then the volume restored exactly
    /// (the default of the medical presets).
    #[default]
    Local,
}

impl<'de> Deserialize<'de> for VolumeMode {
    /// `local` or `off`; YAML reads a bare `off` as `false`, so booleans are taken too
    /// (`false` = off, `true` = local).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Bool(bool),
            Name(String),
        }
        match Raw::deserialize(d)? {
            Raw::Bool(b) => Ok(if b {
                VolumeMode::Local
            } else {
                VolumeMode::Off
            }),
            Raw::Name(n) => match n.as_str() {
                "local" => Ok(VolumeMode::Local),
                "off" | "none" => Ok(VolumeMode::Off),
                other => Err(serde::de::Error::custom(format!(
                    "unknown volume mode `{other}`; expected `local` or `off`"
                ))),
            },
        }
    }
}

/// Parameters of volume preservation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VolumeParams {
    /// `local` or `off`.
    pub mode: VolumeMode,
    /// Width of the local correction, in mean edge lengths (default 4): wider than the steps the
    /// pass removes (a slice step), narrower than the structures whose volume it keeps.
    pub radius: f64,
}

impl Default for VolumeParams {
    fn default() -> Self {
        VolumeParams {
            mode: VolumeMode::Local,
            radius: 4.0,
        }
    }
}

/// What the correction did (volumes in normalised units cubed are reported as ratios).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct VolumeReport {
    /// Relative volume change of the pass before the correction.
    pub change_before: f64,
    /// Relative volume change after it (0 unless the fold guard held a move back).
    pub change_after: f64,
    /// Largest local offset, in mean edge lengths.
    pub max_local_offset: f64,
}

fn face_areas_of(pos: &[Point3<f64>], faces: &[[u32; 3]]) -> Vec<f64> {
    faces
        .par_iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| pos[i as usize]);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .collect()
}

/// Low-pass filter of per-vertex values over the faces around each vertex, `iterations` times.
fn smooth_over_faces(
    values: &mut Vec<f64>,
    faces: &[[u32; 3]],
    topo: &Topology,
    face_areas: &[f64],
    iterations: usize,
) {
    let mut next = vec![0.0; values.len()];
    for _ in 0..iterations {
        let cur = &*values;
        next.par_iter_mut().enumerate().for_each(|(v, out)| {
            let (mut s, mut w) = (0.0, 0.0);
            for &f in topo.vertex_faces(v) {
                let [a, b, c] = faces[f as usize];
                let af = face_areas[f as usize];
                s += af * (cur[a as usize] + cur[b as usize] + cur[c as usize]) / 3.0;
                w += af;
            }
            *out = if w > 0.0 { s / w } else { cur[v] };
        });
        std::mem::swap(values, &mut next);
    }
}

/// Relative change of the enclosed volume of `pos` against `input`.
pub fn relative_change(faces: &[[u32; 3]], input: &[Point3<f64>], pos: &[Point3<f64>]) -> f64 {
    let v_in = signed_volume_of(input, faces);
    if v_in != 0.0 {
        (signed_volume_of(pos, faces) - v_in) / v_in
    } else {
        0.0
    }
}

/// Moves the non-fixed vertices of `pos` along their normals by one uniform offset so that the
/// enclosed volume is that of `input` (Newton on V(t), dV/dt = area; up to 6 steps, to 1e-10
/// relative). Returns the relative volume change left.
pub fn restore_uniform(
    faces: &[[u32; 3]],
    fixed: &[bool],
    input: &[Point3<f64>],
    pos: &mut [Point3<f64>],
) -> f64 {
    let v_in = signed_volume_of(input, faces);
    for _ in 0..6 {
        let err = v_in - signed_volume_of(pos, faces);
        if err.abs() <= 1e-10 * v_in.abs() {
            break;
        }
        // Summed in face order: the same bits for any number of threads.
        let area: f64 = face_areas_of(pos, faces).iter().sum();
        if !(area > 0.0 && area.is_finite()) {
            break;
        }
        let t = err / area;
        let n = vertex_normals_of(pos, faces);
        pos.par_iter_mut().enumerate().for_each(|(v, p)| {
            if !fixed[v] {
                *p += n[v] * t;
            }
        });
    }
    relative_change(faces, input, pos)
}

/// A closed component is "small" when the diagonal of its bounding box is at most this many
/// correction radii (in mean edge lengths): the patch neighbourhoods and the volume correction's
/// low-pass filter then span the whole component.
pub(crate) const SMALL_EXTENT: f64 = 3.0;

/// Taubin's lambda | mu pair (Taubin 1995, section 4: pass band k_PB = 1/lambda + 1/mu ~ 0.11).
const TAUBIN: [f64; 2] = [0.5, -0.53];
/// Taubin rounds (one lambda and one mu step each) on a small component.
const TAUBIN_ROUNDS: usize = 10;

/// The small closed components of a mesh (see [`SMALL_EXTENT`]): blobs of a few voxels (speckle
/// islands, pieces of a wire thinner than a voxel). The adaptive-patch passes leave them alone:
/// a patch that spans a whole blob averages its normals into one, and fitting the vertices to
/// that flattens the blob (it lost 86 % of its volume in a pass on an ultrasound of thin wires),
/// while offsetting it back along its normals rounds it off. They are smoothed instead by a low-
/// pass filter (Taubin's lambda | mu) and then scaled about their centroid to their input volume:
/// a similarity changes no angle, so the result is as smooth as the filter made it.
#[derive(Debug, Clone)]
pub(crate) struct SmallComponents {
    /// Component label per vertex (`u32::MAX` for vertices in no face).
    label: Vec<u32>,
    /// Per component: small or not.
    small: Vec<bool>,
    /// How many components are small.
    pub count: usize,
    /// How many vertices they hold.
    pub vertices: usize,
}

impl SmallComponents {
    /// Components of the mesh (faces joined through shared vertices, union-find; labels in order
    /// of first appearance, so the result does not depend on threads) with no `fixed` vertex
    /// whose bounding box in `pos` has a diagonal of at most `max_extent`.
    pub(crate) fn find(
        faces: &[[u32; 3]],
        pos: &[Point3<f64>],
        fixed: &[bool],
        max_extent: f64,
    ) -> SmallComponents {
        let n = pos.len();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn root(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                parent[x as usize] = parent[parent[x as usize] as usize];
                x = parent[x as usize];
            }
            x
        }
        let mut used = vec![false; n];
        for t in faces {
            for &v in t {
                used[v as usize] = true;
            }
            let r0 = root(&mut parent, t[0]);
            for &v in &t[1..] {
                let r = root(&mut parent, v);
                let r0 = root(&mut parent, r0);
                if r != r0 {
                    parent[r.max(r0) as usize] = r.min(r0);
                }
            }
        }
        let mut label = vec![u32::MAX; n];
        let mut root_label = vec![u32::MAX; n];
        let mut lo: Vec<Point3<f64>> = Vec::new();
        let mut hi: Vec<Point3<f64>> = Vec::new();
        let mut has_fixed: Vec<bool> = Vec::new();
        for v in 0..n {
            if !used[v] {
                continue;
            }
            let r = root(&mut parent, v as u32) as usize;
            if root_label[r] == u32::MAX {
                root_label[r] = lo.len() as u32;
                lo.push(pos[v]);
                hi.push(pos[v]);
                has_fixed.push(false);
            }
            let c = root_label[r] as usize;
            label[v] = c as u32;
            lo[c] = lo[c].inf(&pos[v]);
            hi[c] = hi[c].sup(&pos[v]);
            has_fixed[c] |= fixed[v];
        }
        let small: Vec<bool> = (0..lo.len())
            .map(|c| !has_fixed[c] && (hi[c] - lo[c]).norm() <= max_extent)
            .collect();
        let count = small.iter().filter(|&&s| s).count();
        let mut sc = SmallComponents {
            label,
            small,
            count,
            vertices: 0,
        };
        sc.vertices = (0..n).filter(|&v| sc.contains(v)).count();
        sc
    }

    /// Whether vertex `v` is in a small component.
    pub(crate) fn contains(&self, v: usize) -> bool {
        let l = self.label[v];
        l != u32::MAX && self.small[l as usize]
    }

    /// Smooths the small components of `pos` (Taubin's filter over the vertex rings given as
    /// CSR `ring_offsets` / `ring_list`), then [`rescale`](Self::rescale)s them. Other vertices
    /// do not move.
    pub(crate) fn smooth(
        &self,
        faces: &[[u32; 3]],
        (ring_offsets, ring_list): (&[u32], &[u32]),
        input: &[Point3<f64>],
        pos: &mut [Point3<f64>],
    ) {
        if self.count == 0 {
            return;
        }
        let members: Vec<usize> = (0..pos.len()).filter(|&v| self.contains(v)).collect();
        let mut next: Vec<Point3<f64>> = members.iter().map(|&v| pos[v]).collect();
        for _ in 0..TAUBIN_ROUNDS {
            for factor in TAUBIN {
                next.par_iter_mut().zip(&members).for_each(|(o, &v)| {
                    let ring = &ring_list[ring_offsets[v] as usize..ring_offsets[v + 1] as usize];
                    if ring.is_empty() {
                        return;
                    }
                    let mut c = nalgebra::Vector3::zeros();
                    for &u in ring {
                        c += pos[u as usize].coords;
                    }
                    c /= ring.len() as f64;
                    *o = pos[v] + (c - pos[v].coords) * factor;
                });
                for (&v, p) in members.iter().zip(&next) {
                    pos[v] = *p;
                }
            }
        }
        self.rescale(faces, input, pos);
    }

    /// Scales each small component of `pos` about its vertex centroid so that it encloses its
    /// volume in `input` (a component whose volume changed sign or vanished is left alone).
    pub(crate) fn rescale(
        &self,
        faces: &[[u32; 3]],
        input: &[Point3<f64>],
        pos: &mut [Point3<f64>],
    ) {
        if self.count == 0 {
            return;
        }
        let members: Vec<usize> = (0..pos.len()).filter(|&v| self.contains(v)).collect();
        let nc = self.small.len();
        let mut v_in = vec![0.0; nc];
        let mut v_now = vec![0.0; nc];
        // Volumes about each component's first vertex: translation-invariant for a closed
        // component, and well conditioned far from the origin.
        let mut anchor: Vec<Option<Point3<f64>>> = vec![None; nc];
        for t in faces {
            let c = self.label[t[0] as usize] as usize;
            if !self.small[c] {
                continue;
            }
            let o = *anchor[c].get_or_insert(input[t[0] as usize]);
            let vol = |p: &[Point3<f64>]| {
                let [a, b, d] = t.map(|i| p[i as usize] - o);
                a.dot(&b.cross(&d)) / 6.0
            };
            v_in[c] += vol(input);
            v_now[c] += vol(pos);
        }
        let mut centroid = vec![nalgebra::Vector3::zeros(); nc];
        let mut count = vec![0usize; nc];
        for &v in &members {
            let c = self.label[v] as usize;
            centroid[c] += pos[v].coords;
            count[c] += 1;
        }
        for &v in &members {
            let c = self.label[v] as usize;
            if v_in[c] * v_now[c] > 0.0 {
                let s = (v_in[c] / v_now[c]).cbrt();
                let g = centroid[c] / count[c] as f64;
                pos[v] = Point3::from(g + (pos[v].coords - g) * s);
            }
        }
    }
}

/// Corrects the volume of `pos` against the pass input `input` (see the module docs).
pub fn preserve_volume(
    faces: &[[u32; 3]],
    topo: &Topology,
    input: &[Point3<f64>],
    pos: &mut Vec<Point3<f64>>,
    fixed: &[bool],
    params: &VolumeParams,
) -> VolumeReport {
    let v_in = signed_volume_of(input, faces);
    let rel = |v: f64| if v_in != 0.0 { (v - v_in) / v_in } else { 0.0 };
    let mut report = VolumeReport {
        change_before: rel(signed_volume_of(pos, faces)),
        ..VolumeReport::default()
    };
    if params.mode == VolumeMode::Off || v_in == 0.0 || !v_in.is_finite() {
        report.change_after = report.change_before;
        return report;
    }
    let n0 = vertex_normals_of(input, faces);
    let mut d: Vec<f64> = (0..pos.len())
        .into_par_iter()
        .map(|v| {
            if fixed[v] {
                0.0
            } else {
                (pos[v] - input[v]).dot(&n0[v])
            }
        })
        .collect();
    let face_areas = face_areas_of(pos, faces);
    let iterations = (params.radius * params.radius).ceil() as usize;
    smooth_over_faces(&mut d, faces, topo, &face_areas, iterations);
    report.max_local_offset = d.iter().fold(0.0, |m, x| m.max(x.abs()));
    let n = vertex_normals_of(pos, faces);
    let mut target: Vec<Point3<f64>> = (0..pos.len())
        .into_par_iter()
        .map(|v| {
            if fixed[v] {
                pos[v]
            } else {
                pos[v] - n[v] * d[v]
            }
        })
        .collect();
    restore_uniform(faces, fixed, input, &mut target);
    *pos = target;
    report.change_after = rel(signed_volume_of(pos, faces));
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{TriMesh, shapes};

    #[test]
    fn shrinkage_is_undone_and_the_volume_restored() {
        let m = shapes::icosphere(4, 10.0);
        let topo = Topology::build(&m);
        let input = m.positions().to_vec();
        // Shrink one half (x > 0) by 5 % towards the centre: a local loss of volume.
        let mut pos: Vec<_> = input
            .iter()
            .map(|p| {
                if p.x > 0.0 {
                    Point3::from(p.coords * 0.95)
                } else {
                    *p
                }
            })
            .collect();
        let fixed = vec![false; input.len()];
        let r = preserve_volume(
            m.faces(),
            &topo,
            &input,
            &mut pos,
            &fixed,
            &VolumeParams::default(),
        );
        assert!(r.change_before < -0.05, "{r:?}");
        assert!(r.change_after.abs() < 1e-9, "{r:?}");
        // The shrunk half came back out and the other half stayed near its place. A uniform
        // offset alone would leave both halves 0.25 off (RMS radius error 0.25).
        let rms = (pos
            .iter()
            .map(|p| (p.coords.norm() - 10.0).powi(2))
            .sum::<f64>()
            / pos.len() as f64)
            .sqrt();
        assert!(rms < 0.1, "RMS radius error {rms}");
    }

    /// A big noisy sphere and a small ellipsoidal blob beside it, in one mesh.
    fn sphere_and_blob() -> (Vec<Point3<f64>>, Vec<[u32; 3]>, usize) {
        let big = shapes::icosphere(3, 10.0);
        let blob = shapes::ellipsoid(1, [0.6, 0.6, 1.8]);
        let mut pos = big.positions().to_vec();
        let n_big = pos.len();
        let mut faces = big.faces().to_vec();
        pos.extend(
            blob.positions()
                .iter()
                .map(|p| p + nalgebra::Vector3::new(15.0, 0.0, 0.0)),
        );
        faces.extend(blob.faces().iter().map(|t| t.map(|i| i + n_big as u32)));
        (pos, faces, n_big)
    }

    #[test]
    fn small_components_are_found_by_their_extent() {
        let (pos, faces, n_big) = sphere_and_blob();
        let fixed = vec![false; pos.len()];
        let sc = SmallComponents::find(&faces, &pos, &fixed, 5.0);
        assert_eq!(sc.count, 1);
        assert_eq!(sc.vertices, pos.len() - n_big);
        assert!(!sc.contains(0) && sc.contains(n_big));
        // A boundary (fixed) vertex keeps a component out, and so does a larger extent.
        let mut fixed = fixed;
        fixed[n_big] = true;
        assert_eq!(SmallComponents::find(&faces, &pos, &fixed, 5.0).count, 0);
        assert_eq!(
            SmallComponents::find(&faces, &pos, &vec![false; pos.len()], 3.0).count,
            0
        );
        assert_eq!(
            SmallComponents::find(&faces, &pos, &vec![false; pos.len()], 50.0).count,
            2
        );
    }

    #[test]
    fn small_components_are_smoothed_at_their_volume_and_nothing_else_moves() {
        let (input, faces, n_big) = sphere_and_blob();
        let fixed = vec![false; input.len()];
        let sc = SmallComponents::find(&faces, &input, &fixed, 5.0);
        let m = TriMesh::new(input.clone(), faces.clone()).unwrap();
        let topo = Topology::build(&m);
        let (ro, rl) = crate::denoise::vertex_update::vertex_rings(&faces, &topo, input.len());
        let mut pos = input.clone();
        sc.smooth(&faces, (&ro, &rl), &input, &mut pos);
        assert_eq!(&pos[..n_big], &input[..n_big]);
        let blob_faces: Vec<[u32; 3]> = faces
            .iter()
            .filter(|t| t[0] as usize >= n_big)
            .copied()
            .collect();
        let (v0, v1) = (
            signed_volume_of(&input, &blob_faces),
            signed_volume_of(&pos, &blob_faces),
        );
        assert!(((v1 - v0) / v0).abs() < 1e-9, "{v0} -> {v1}");
        // The filter did change the blob (it rounds the elongated ellipsoid a little).
        assert!(
            pos[n_big..]
                .iter()
                .zip(&input[n_big..])
                .any(|(a, b)| (a - b).norm() > 1e-3)
        );
    }
}
