//! `windowed-sinc`: the windowed sinc low-pass filter of Taubin, Zhang & Golub (1996), as VTK's
//! `vtkWindowedSincPolyDataFilter` and 3D Slicer's surface smoothing run it.
//!
//! What it computes: [`crate::mesh::smooth::windowed_sinc`], a Hamming-windowed Chebyshev
//! approximation of an ideal low-pass of the uniform Laplacian, of order `iterations`, with
//! pass band `passband`; boundary vertices stay fixed (VTK with boundary smoothing off).
//!
//! Parameters: `passband` (default 0.1, VTK's; 3D Slicer's default smoothing factor 0.5 is
//! 0.01), `iterations` (default 20, VTK's and Slicer's).
//!
//! References: G. Taubin, T. Zhang and G. Golub, "Optimal surface smoothing as filter design",
//! ECCV 1996.

use super::common::{check_finite, check_mesh};
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::{Topology, TriMesh};

pub struct WindowedSinc;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real(
        "passband",
        0.1,
        1e-6,
        1.99,
        "pass-band frequency k_PB of the uniform Laplacian; smaller smooths more",
    ),
    ParamSpec::count(
        "iterations",
        20,
        10_000,
        "order of the Chebyshev polynomial",
    ),
];

impl Method for WindowedSinc {
    fn name(&self) -> &'static str {
        "windowed-sinc"
    }
    fn summary(&self) -> &'static str {
        "windowed sinc low-pass filter (Taubin, Zhang & Golub 1996; VTK's and 3D Slicer's)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let topo = Topology::build(mesh);
        let (off, ring) =
            crate::denoise::vertex_update::vertex_rings(mesh.faces(), &topo, mesh.n_vertices());
        let held = topo.boundary_vertices(mesh.n_vertices());
        let mut pos = mesh.positions().to_vec();
        crate::mesh::smooth::windowed_sinc(
            &mut pos,
            (&off, &ring),
            &held,
            p.count("iterations"),
            p.get("passband"),
        );
        check_finite(&pos, self.name())?;
        mesh.positions_mut().copy_from_slice(&pos);
        Ok(())
    }
}
