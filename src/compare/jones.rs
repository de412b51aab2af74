//! `jones`: non-iterative, feature-preserving mesh smoothing (Jones, Durand, Desbrun 2003).
//!
//! What it computes: every vertex `p` becomes a robust weighted mean of its predictions
//! `Pi_q(p) = p - <p - c_q, n_q> n_q` (its projection onto the tangent plane of each nearby
//! face `q`, centroid `c_q`):
//! `p' = sum_q a_q f(|c_q - p|) g(|Pi_q(p) - p|) Pi_q(p) / sum_q a_q f g`,
//! with `a_q` the face area and Gaussians `f` (spatial, `sigma_f`) and `g` (influence,
//! `sigma_g`). The faces are those whose centroid lies within `2 sigma_f` of `p`, reached
//! through faces that share vertices. The normals `n_q` are *mollified*: they are the face
//! normals of a copy of the mesh whose vertices were replaced by the `f`-weighted (`sigma_f / 2`)
//! mean of the nearby face centroids, as the paper prescribes to make the predictors robust.
//! One pass, no iterations; boundary vertices are treated like the others.
//!
//! Parameters: `sigma_f`, `sigma_g` in mean edge lengths (thesis Table 7.2; defaults are the
//! Fandisk row, 1.3 and 1.4).
//!
//! References: T. R. Jones, F. Durand, M. Desbrun, "Non-iterative, feature-preserving mesh
//! smoothing", ACM TOG 22(3) (SIGGRAPH 2003); Hurtado (2018), Table 7.2.

use super::common::{StampSet, check_finite, check_mesh, face_normals, par_map_scratch};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh, geometry};
use nalgebra::Point3;

pub struct Jones;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "sigma_f",
        1.3,
        1e-3,
        100.0,
        "spatial sigma, in mean edge lengths",
    ),
    ParamSpec::real(
        "sigma_g",
        1.4,
        1e-3,
        100.0,
        "influence sigma, in mean edge lengths",
    ),
];

impl Method for Jones {
    fn name(&self) -> &'static str {
        "jones"
    }
    fn summary(&self) -> &'static str {
        "non-iterative feature-preserving smoothing (Jones, Durand, Desbrun 2003)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let e = geometry::mean_edge_length(mesh);
        let sigma_f = p.get("sigma_f") * e;
        let sigma_g = p.get("sigma_g") * e;
        if sigma_f <= 0.0 {
            return Err(CompareError::Failed {
                method: self.name().into(),
                message: "the mesh has zero mean edge length".into(),
            });
        }
        let topo = Topology::build(mesh);
        let (ring_off, ring) = topo.face_vertex_rings(mesh);
        let nf = mesh.n_faces();
        let n = mesh.n_vertices();
        let areas = geometry::face_areas(mesh);
        let cents = geometry::face_centroids(mesh);
        let pos = mesh.positions();
        let radius = 2.0 * sigma_f;
        // Faces within `radius` of p, by a breadth-first search over vertex-sharing faces
        // starting at the faces of vertex v.
        let gather = |v: usize, seen: &mut StampSet, out: &mut Vec<u32>| {
            seen.clear();
            out.clear();
            let pv = pos[v];
            for &f in topo.vertex_faces(v) {
                if seen.insert(f as usize) && (cents[f as usize] - pv).norm() <= radius {
                    out.push(f);
                }
            }
            let mut head = 0;
            while head < out.len() {
                let f = out[head] as usize;
                head += 1;
                for &g in &ring[ring_off[f] as usize..ring_off[f + 1] as usize] {
                    if seen.insert(g as usize) && (cents[g as usize] - pv).norm() <= radius {
                        out.push(g);
                    }
                }
            }
        };
        // Mollified vertex positions (spatial weights with sigma_f / 2), then their normals.
        let sigma_m = 0.5 * sigma_f;
        let mut moll = vec![Point3::origin(); n];
        par_map_scratch(
            &mut moll,
            || (StampSet::new(nf), Vec::new()),
            |v, (seen, list)| {
                gather(v, seen, list);
                let mut acc = nalgebra::Vector3::zeros();
                let mut w = 0.0;
                for &f in list.iter() {
                    let c = cents[f as usize];
                    let d2 = (c - pos[v]).norm_squared();
                    let wf = areas[f as usize] * (-0.5 * d2 / (sigma_m * sigma_m)).exp();
                    acc += wf * c.coords;
                    w += wf;
                }
                if w > 0.0 {
                    Point3::from(acc / w)
                } else {
                    pos[v]
                }
            },
        );
        let moll_mesh =
            TriMesh::new(moll, mesh.faces().to_vec()).map_err(|err| CompareError::Failed {
                method: self.name().into(),
                message: format!("mollified mesh is invalid: {err}"),
            })?;
        let mn = face_normals(&moll_mesh);
        let mut out = vec![Point3::origin(); n];
        par_map_scratch(
            &mut out,
            || (StampSet::new(nf), Vec::new()),
            |v, (seen, list)| {
                gather(v, seen, list);
                let pv = pos[v];
                let mut acc = nalgebra::Vector3::zeros();
                let mut w = 0.0;
                for &f in list.iter() {
                    let f = f as usize;
                    let nq = mn[f];
                    let proj = pv - nq * (pv - cents[f]).dot(&nq);
                    let ds = (cents[f] - pv).norm_squared();
                    let dg = (proj - pv).norm_squared();
                    let wq = areas[f]
                        * (-0.5 * ds / (sigma_f * sigma_f)).exp()
                        * (-0.5 * dg / (sigma_g * sigma_g)).exp();
                    acc += wq * proj.coords;
                    w += wq;
                }
                if w > 0.0 { Point3::from(acc / w) } else { pv }
            },
        );
        check_finite(&out, self.name())?;
        mesh.positions_mut().copy_from_slice(&out);
        Ok(())
    }
}
