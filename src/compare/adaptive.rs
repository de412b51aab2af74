//! `adaptive`: ours, Hurtado's adaptive-patch denoiser ([`crate::denoise::denoise`]), behind
//! the comparison interface.
//!
//! Parameters: `preset`, the index of a [`crate::denoise::Preset`]:
//! 0 staircase, 1 noise (the default, the medical recipe of thesis section 7.8),
//! 2 thesis-sharpsphere, 3 thesis-sharpsphere-bilateral, 4 thesis-dragon, 5 thesis-block,
//! 6 thesis-devil, 7 thesis-fandisk, 8 thesis-joint, 9 thesis-balljoint, 10 thesis-gargoyle,
//! 11 thesis-building, 12 thesis-keyboard (thesis Table 7.9 rows). Finer control is in
//! `medsurf denoise`.
//!
//! References: J. Hurtado, "Mesh denoising using adaptive patches", 2018, chapters 4-5 and
//! Table 7.9.

use super::common::check_mesh;
use super::{CompareError, Method, ParamSpec, Params};
use crate::denoise::{DenoiseParams, Preset, denoise};
use crate::mesh::TriMesh;

pub struct Adaptive;

static PARAMS: &[ParamSpec] = &[ParamSpec::count(
    "preset",
    1,
    12,
    "preset index: 0 staircase, 1 noise, 2 thesis-sharpsphere, 3 thesis-sharpsphere-bilateral, \
     4 thesis-dragon, 5 thesis-block, 6 thesis-devil, 7 thesis-fandisk, 8 thesis-joint, \
     9 thesis-balljoint, 10 thesis-gargoyle, 11 thesis-building, 12 thesis-keyboard",
)];

impl Method for Adaptive {
    fn name(&self) -> &'static str {
        "adaptive"
    }
    fn summary(&self) -> &'static str {
        "ours: adaptive patches for mesh denoising (Hurtado 2018)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn run(&self, mesh: &mut TriMesh, p: &Params) -> Result<(), CompareError> {
        check_mesh(mesh, self.name())?;
        let preset = Preset::ALL[p.count("preset").min(Preset::ALL.len() - 1)];
        denoise(mesh, &DenoiseParams::from_preset(preset)).map_err(|e| CompareError::Failed {
            method: self.name().into(),
            message: e.to_string(),
        })?;
        Ok(())
    }
}
