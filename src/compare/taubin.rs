//! `taubin`: Taubin's lambda|mu smoothing, a low-pass filter that does not shrink.
//!
//! What it computes: `iterations` pairs of umbrella steps, first with `lambda > 0` (shrinking),
//! then with `mu < -lambda` (inflating): `x <- (I + mu K)(I + lambda K) x`, `K` the uniform
//! Laplacian. Its pass-band frequency is `k_PB = 1/lambda + 1/mu` (0.1 for the defaults).
//! Boundary vertices stay fixed.
//!
//! Parameters: `lambda` (default 0.5), `mu` (default -0.53), `iterations` (pairs, default 10).
//!
//! References: G. Taubin, "A signal processing approach to fair surface design", SIGGRAPH
//! 1995, section 4 (lambda = 0.5, mu = -0.53 as in its examples).

use super::laplacian::umbrella_smooth;
use super::{CompareError, Method, ParamSpec, Params};
use crate::mesh::TriMesh;

pub struct Taubin;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::real("lambda", 0.5, 0.0, 1.0, "positive (shrinking) step"),
    ParamSpec::real(
        "mu",
        -0.53,
        -1.0,
        0.0,
        "negative (inflating) step; |mu| > lambda",
    ),
    ParamSpec::count("iterations", 10, 100_000, "number of lambda|mu step pairs"),
];

impl Method for Taubin {
    fn name(&self) -> &'static str {
        "taubin"
    }
    fn summary(&self) -> &'static str {
        "Taubin lambda|mu smoothing without shrinkage (Taubin 1995)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        umbrella_smooth(
            mesh,
            &[p.get("lambda"), p.get("mu")],
            p.count("iterations"),
            self.name(),
        )
    }
}
