//! `adaptive`: ours, Hurtado's adaptive-patch denoiser ([`crate::denoise::denoise`]), behind
//! the comparison interface.
//!
//! Parameters: `preset`, the index of a [`crate::denoise::Preset`]:
//! 0 staircase, 1 noise (the default, the medical recipe of thesis section 7.8),
//! 2 thesis-sharpsphere, 3 thesis-sharpsphere-bilateral, 4 thesis-dragon, 5 thesis-block,
//! 6 thesis-devil, 7 thesis-fandisk, 8 thesis-joint, 9 thesis-balljoint, 10 thesis-gargoyle,
//! 11 thesis-building, 12 thesis-keyboard (thesis Table 7.9 rows), 13 auto. The numbers are
//! fixed (parameter files use them), whatever the order of [`Preset::ALL`]. `restarts`: extra
//! seeded random starts per QP, the lowest objective kept (a better local optimum of the same
//! QP; docs/results.md, "Fandisk"). Finer control is in `medsurf denoise`.
//!
//! References: J. Hurtado, "Mesh denoising using adaptive patches", 2018, chapters 4-5 and
//! Table 7.9.

use super::common::check_mesh;
use super::{CompareError, Method, ParamSpec, Params};
use crate::denoise::{Preset, denoise};
use crate::mesh::TriMesh;

pub struct Adaptive;

static PARAMS: &[ParamSpec] = &[
    ParamSpec::count(
        "preset",
        1,
        13,
        "preset index: 0 staircase, 1 noise, 2 thesis-sharpsphere, 3 thesis-sharpsphere-bilateral, \
         4 thesis-dragon, 5 thesis-block, 6 thesis-devil, 7 thesis-fandisk, 8 thesis-joint, \
         9 thesis-balljoint, 10 thesis-gargoyle, 11 thesis-building, 12 thesis-keyboard, 13 auto",
    ),
    ParamSpec::count(
        "restarts",
        0,
        16,
        "extra seeded random starts per QP, the lowest objective kept (the preset's, 0, by default)",
    ),
];

/// The preset of each index of the `preset` parameter (see the module docs).
pub(crate) const BY_INDEX: [Preset; 14] = [
    Preset::Staircase,
    Preset::Noise,
    Preset::ThesisSharpsphere,
    Preset::ThesisSharpsphereBilateral,
    Preset::ThesisDragon,
    Preset::ThesisBlock,
    Preset::ThesisDevil,
    Preset::ThesisFandisk,
    Preset::ThesisJoint,
    Preset::ThesisBalljoint,
    Preset::ThesisGargoyle,
    Preset::ThesisBuilding,
    Preset::ThesisKeyboard,
    Preset::Auto,
];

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
        let preset = BY_INDEX[p.count("preset").min(BY_INDEX.len() - 1)];
        let (mut params, _) = preset.params_for(mesh);
        if p.count("restarts") > 0 {
            params.patches.restarts = p.count("restarts");
        }
        denoise(mesh, &params).map_err(|e| CompareError::Failed {
            method: self.name().into(),
            message: e.to_string(),
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preset_indices_are_the_documented_ones() {
        // The parameter files of benches/params and docs/results.md use these numbers.
        let names: Vec<&str> = BY_INDEX.iter().map(|p| p.name()).collect();
        assert_eq!(names[0], "staircase");
        assert_eq!(names[2], "thesis-sharpsphere");
        assert_eq!(names[5], "thesis-block");
        assert_eq!(names[7], "thesis-fandisk");
        assert_eq!(names[13], "auto");
        // Every preset has exactly one index.
        for p in Preset::ALL {
            assert_eq!(BY_INDEX.iter().filter(|&&q| q == p).count(), 1, "{p}");
        }
    }
}
