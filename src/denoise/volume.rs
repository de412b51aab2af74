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
    use crate::mesh::shapes;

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
}
