//! Segmentation of an intensity volume into a binary [`Mask`]: a threshold, then optionally the
//! largest connected component, then optionally hole filling.
//!
//! # What it computes
//! [`segment`] runs, in this order:
//! 1. **Threshold** (exactly one of):
//!    * `lower` (and optional `upper`): foreground is `lower <= v <= upper` (inclusive, in the
//!      scaled intensity units of the loaded volume);
//!    * `label`: foreground is the voxels of one integer label, `|v - label| < 0.5` (robust to the
//!      float rounding of scaled label maps);
//!    * `otsu`: Otsu's threshold `t` (see [`otsu_threshold`]), foreground is `v >= t`.
//!
//!    Non-finite voxels (NaN, +-Inf) are never foreground.
//! 2. **Largest component** (`largest_component`): keep the largest 6-connected foreground
//!    component (face neighbours); of equally large ones, the one whose first voxel (lowest
//!    linear index `i + nx * (j + ny * k)`) comes first.
//! 3. **Fill holes** (`fill_holes`): background components that are not 6-connected to the
//!    grid border become foreground. Background uses 6-connectivity like the foreground (a
//!    cavity touching the outside only through an edge or corner counts as a hole and is
//!    filled); this makes the filled mask free of enclosed cavities that marching cubes would
//!    turn into inner surfaces.
//!
//! All passes are linear in the number of voxels (breadth-first search with a `Vec` queue, no
//! recursion) and deterministic. An empty result is not an error here; the caller decides
//! (use [`intensity_range`] to tell the user which values the volume has).
//!
//! # References
//! * N. Otsu, "A threshold selection method from gray-level histograms", IEEE Trans. SMC 9(1),
//!   1979, eq. (18) (maximise the between-class variance).

use super::{Mask, Volume};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Parameters of the `threshold` stage. Exactly one of `lower`, `label`, `otsu` selects the
/// threshold; `upper` is allowed only with `lower`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ThresholdParams {
    /// Inclusive lower bound: foreground `v >= lower`.
    pub lower: Option<f64>,
    /// Inclusive upper bound (only with `lower`): foreground `v <= upper`.
    pub upper: Option<f64>,
    /// One integer label of a label map: foreground `|v - label| < 0.5`.
    pub label: Option<f64>,
    /// Otsu's automatic threshold (256-bin histogram of the finite voxels).
    pub otsu: bool,
    /// Keep only the largest 6-connected component.
    pub largest_component: bool,
    /// Fill background regions not 6-connected to the border (the cavity of a closed shell
    /// too, a skull or a cyst wall: the run warns when the filling outweighs half the segmented
    /// voxels).
    pub fill_holes: bool,
}

/// The result of [`segment`].
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// 0/1 mask on the grid and affine of the input volume.
    pub mask: Mask,
    /// The bounds applied: `(lower, upper)`; for a label `(label - 0.5, Some(label + 0.5))`
    /// (exclusive there), for Otsu `(t, None)`.
    pub threshold_used: (f64, Option<f64>),
    /// Foreground voxels of the final mask.
    pub voxels: usize,
    /// Components discarded by `largest_component` (0 when off).
    pub components_removed: usize,
    /// Foreground voxels discarded by `largest_component`.
    pub voxels_removed: usize,
    /// Enclosed background components filled by `fill_holes` (0 when off).
    pub holes_filled: usize,
    /// Voxels added by `fill_holes`.
    pub voxels_filled: usize,
}

/// Errors of [`segment`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ThresholdError {
    /// Not exactly one of `lower`, `label`, `otsu`.
    #[error(
        "threshold: give exactly one of `lower` (with optional `upper`), `label` or `otsu: true` (got {given})"
    )]
    Mode { given: String },
    /// `upper` without `lower`.
    #[error("threshold: `upper` needs `lower` (for a single label use `label`)")]
    UpperWithoutLower,
    /// A bound is NaN/infinite, `upper < lower`, or a label is not an integer.
    #[error("threshold: invalid value: {0}")]
    Value(String),
    /// Otsu needs at least two distinct finite values.
    #[error(
        "threshold: Otsu's method needs at least two distinct finite intensities, but {0}; give `lower` instead"
    )]
    OtsuDegenerate(String),
}

impl ThresholdParams {
    /// Checks the combination of parameters (see [`ThresholdError`]).
    pub fn validate(&self) -> Result<(), ThresholdError> {
        let mut given = Vec::new();
        if self.lower.is_some() {
            given.push("lower");
        }
        if self.label.is_some() {
            given.push("label");
        }
        if self.otsu {
            given.push("otsu");
        }
        if self.upper.is_some() && self.lower.is_none() {
            return Err(ThresholdError::UpperWithoutLower);
        }
        if given.len() != 1 {
            return Err(ThresholdError::Mode {
                given: if given.is_empty() {
                    "none".into()
                } else {
                    given.join(" and ")
                },
            });
        }
        for (name, v) in [
            ("lower", self.lower),
            ("upper", self.upper),
            ("label", self.label),
        ] {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(ThresholdError::Value(format!("{name} = {v} is not finite")));
            }
        }
        if let (Some(lo), Some(hi)) = (self.lower, self.upper)
            && hi < lo
        {
            return Err(ThresholdError::Value(format!(
                "upper = {hi} is below lower = {lo}"
            )));
        }
        if let Some(l) = self.label
            && l.fract() != 0.0
        {
            return Err(ThresholdError::Value(format!(
                "label = {l} is not an integer"
            )));
        }
        Ok(())
    }
}

/// `(min, max)` of the finite voxel values, `None` when there is none.
pub fn intensity_range(vol: &Volume<f32>) -> Option<(f32, f32)> {
    vol.data()
        .par_iter()
        .filter(|v| v.is_finite())
        .fold(
            || None,
            |acc: Option<(f32, f32)>, &v| match acc {
                None => Some((v, v)),
                Some((a, b)) => Some((a.min(v), b.max(v))),
            },
        )
        .reduce(
            || None,
            |x, y| match (x, y) {
                (None, o) | (o, None) => o,
                (Some((a, b)), Some((c, d))) => Some((a.min(c), b.max(d))),
            },
        )
}

/// Otsu's threshold over the finite voxels.
///
/// # What it computes
/// A 256-bin histogram over `[min, max]` of the finite values (bin `k` holds
/// `min + k w <= v < min + (k+1) w`, `w = (max - min) / 256`, the maximum in bin 255); the split
/// `k*` maximising the between-class variance `w0 w1 (mu0 - mu1)^2` (Otsu 1979, eq. 18; the
/// first maximum on ties), computed with bin centres. The returned threshold is the lower edge
/// of bin `k* + 1`, `t = min + (k*+1) w`: foreground is `v >= t`.
pub fn otsu_threshold(vol: &Volume<f32>) -> Result<f64, ThresholdError> {
    let (lo, hi) = intensity_range(vol)
        .ok_or_else(|| ThresholdError::OtsuDegenerate("no voxel is finite".into()))?;
    if lo == hi {
        return Err(ThresholdError::OtsuDegenerate(format!(
            "every finite voxel is {lo}"
        )));
    }
    let (lo, hi) = (lo as f64, hi as f64);
    let w = (hi - lo) / 256.0;
    let hist = vol
        .data()
        .par_chunks(1 << 16)
        .map(|c| {
            let mut h = [0u64; 256];
            for &v in c {
                if v.is_finite() {
                    let b = (((v as f64 - lo) / w) as usize).min(255);
                    h[b] += 1;
                }
            }
            h
        })
        .reduce(
            || [0u64; 256],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        );
    let total: u64 = hist.iter().sum();
    let centre = |k: usize| lo + (k as f64 + 0.5) * w;
    let sum_all: f64 = (0..256).map(|k| hist[k] as f64 * centre(k)).sum();
    let (mut n0, mut s0) = (0u64, 0.0f64);
    let (mut best, mut best_k) = (-1.0f64, 0usize);
    for (k, &h) in hist.iter().enumerate().take(255) {
        n0 += h;
        s0 += h as f64 * centre(k);
        let n1 = total - n0;
        if n0 == 0 || n1 == 0 {
            continue;
        }
        let (m0, m1) = (s0 / n0 as f64, (sum_all - s0) / n1 as f64);
        let var = (n0 as f64) * (n1 as f64) * (m0 - m1) * (m0 - m1);
        if var > best {
            best = var;
            best_k = k;
        }
    }
    Ok(lo + (best_k as f64 + 1.0) * w)
}

/// Thresholds `vol` and post-processes the mask (see the module documentation).
///
/// # Parameters
/// * `vol`: intensities (scaled units, as loaded).
/// * `params`: see [`ThresholdParams`]; checked with [`ThresholdParams::validate`].
///
/// # Errors
/// Invalid parameter combinations and values, and Otsu on a volume with fewer than two
/// distinct finite values.
pub fn segment(
    vol: &Volume<f32>,
    params: &ThresholdParams,
) -> Result<Segmentation, ThresholdError> {
    params.validate()?;
    let (pred_lo, pred_hi, used): (f64, f64, (f64, Option<f64>)) = if let Some(lo) = params.lower {
        (
            lo,
            params.upper.unwrap_or(f64::INFINITY),
            (lo, params.upper),
        )
    } else if let Some(l) = params.label {
        (l, l, (l - 0.5, Some(l + 0.5)))
    } else {
        let t = otsu_threshold(vol)?;
        (t, f64::INFINITY, (t, None))
    };
    let is_label = params.label.is_some();
    let data: Vec<u8> = vol
        .data()
        .par_iter()
        .map(|&v| {
            let v = v as f64;
            let fg = if is_label {
                (v - pred_lo).abs() < 0.5
            } else {
                v.is_finite() && v >= pred_lo && v <= pred_hi
            };
            fg as u8
        })
        .collect();
    let mut mask = vol
        .with_data(data)
        .expect("same grid and affine as the input volume");
    let dims = mask.dims();
    let (mut components_removed, mut voxels_removed) = (0, 0);
    if params.largest_component {
        (components_removed, voxels_removed) = keep_largest_component(mask.data_mut(), dims);
    }
    let (mut holes_filled, mut voxels_filled) = (0, 0);
    if params.fill_holes {
        (holes_filled, voxels_filled) = fill_holes(mask.data_mut(), dims);
    }
    let voxels = mask.data().par_iter().filter(|&&m| m != 0).count();
    Ok(Segmentation {
        mask,
        threshold_used: used,
        voxels,
        components_removed,
        voxels_removed,
        holes_filled,
        voxels_filled,
    })
}

/// Breadth-first flood fill over 6-neighbours: every voxel reachable from the voxels already
/// in `queue` whose value is `from` is set to `to`. The queue holds only the front of the fill
/// (a voxel leaves it once its neighbours are visited), so it stays small: at 0.5 mm the
/// background of a head volume is some 50 M voxels, which a queue of every visited voxel held
/// as 400 MB. Returns the number of voxels set (including the seeds, which the caller has
/// already set); the queue is empty on return.
fn flood(
    data: &mut [u8],
    dims: [usize; 3],
    queue: &mut VecDeque<usize>,
    from: u8,
    to: u8,
) -> usize {
    let [nx, ny, nz] = dims;
    let sxy = nx * ny;
    let mut n = queue.len();
    while let Some(v) = queue.pop_front() {
        let i = v % nx;
        let j = (v / nx) % ny;
        let k = v / sxy;
        let mut visit = |w: usize, data: &mut [u8]| {
            if data[w] == from {
                data[w] = to;
                queue.push_back(w);
                n += 1;
            }
        };
        if i > 0 {
            visit(v - 1, data);
        }
        if i + 1 < nx {
            visit(v + 1, data);
        }
        if j > 0 {
            visit(v - nx, data);
        }
        if j + 1 < ny {
            visit(v + nx, data);
        }
        if k > 0 {
            visit(v - sxy, data);
        }
        if k + 1 < nz {
            visit(v + sxy, data);
        }
    }
    n
}

impl Segmentation {
    /// A warning when `largest_component` discarded more foreground than it kept: the
    /// structure is likely in pieces (a thin structure sampled by thick slices breaks up at the
    /// threshold), and the surface shows only one of them. `keep_all` says how the caller's
    /// user keeps every piece (a YAML key or a command-line flag).
    pub fn fragmented_warning(&self, keep_all: &str) -> Option<String> {
        let (kept, removed) = (self.voxels, self.voxels_removed);
        (removed > kept).then(|| {
            format!(
                "the largest component kept {kept} voxels and {removed} were discarded in {} \
                 other components ({:.0} % of the segmented voxels): the structure may be broken \
                 into pieces (a thin structure across thick slices breaks up at the threshold); \
                 {keep_all} keeps every piece, a lower threshold may join them",
                self.components_removed,
                100.0 * removed as f64 / (kept + removed) as f64
            )
        })
    }

    /// A warning when `fill_holes` added more than half as many voxels as the threshold
    /// segmented: the structure is likely a shell (a skull, the wall of a hollow organ or a
    /// cyst) whose cavity was filled, and its surface then has no inner side (a closed shell
    /// of thickness `t` and outer radius `R` has a cavity of more than half its own volume
    /// when `t < 0.31 R`). Speckle holes and small enclosed spots fill a few percent.
    /// `keep_cavity` says how the caller's user keeps the cavity.
    pub fn cavity_warning(&self, keep_cavity: &str) -> Option<String> {
        let filled = self.voxels_filled;
        let segmented = self.voxels.saturating_sub(filled);
        (filled > 0 && 2 * filled > segmented).then(|| {
            format!(
                "hole filling added {filled} voxels in {} enclosed background regions, {:.0} % of \
                 the {segmented} voxels the threshold segmented: the structure may be a shell \
                 (a skull, the wall of a hollow organ or a cyst) whose cavity was filled, and \
                 the surface then has no inner side; {keep_cavity} keeps the cavity",
                self.holes_filled,
                100.0 * filled as f64 / segmented.max(1) as f64
            )
        })
    }

    /// [`Self::fragmented_warning`] and [`Self::cavity_warning`], in that order.
    pub fn warnings(&self, keep_all: &str, keep_cavity: &str) -> Vec<String> {
        self.fragmented_warning(keep_all)
            .into_iter()
            .chain(self.cavity_warning(keep_cavity))
            .collect()
    }
}

/// Keeps the largest 6-connected component of a 0/1 mask (ties: lowest first voxel index).
/// Returns (components removed, voxels removed).
pub fn keep_largest_component(data: &mut [u8], dims: [usize; 3]) -> (usize, usize) {
    // 1 = unvisited foreground, 2 = visited foreground.
    let mut queue = VecDeque::new();
    let (mut n_comp, mut total) = (0usize, 0usize);
    let (mut best_size, mut best_seed) = (0usize, usize::MAX);
    for s in 0..data.len() {
        if data[s] == 1 {
            data[s] = 2;
            queue.push_back(s);
            let size = flood(data, dims, &mut queue, 1, 2);
            n_comp += 1;
            total += size;
            if size > best_size {
                best_size = size;
                best_seed = s;
            }
        }
    }
    if n_comp <= 1 {
        data.par_iter_mut().for_each(|m| *m = (*m != 0) as u8);
        return (0, 0);
    }
    data[best_seed] = 3;
    queue.push_back(best_seed);
    flood(data, dims, &mut queue, 2, 3);
    data.par_iter_mut().for_each(|m| *m = (*m == 3) as u8);
    (n_comp - 1, total - best_size)
}

/// Fills the background components of a 0/1 mask that are not 6-connected to the border.
/// Returns (holes filled, voxels filled).
pub fn fill_holes(data: &mut [u8], dims: [usize; 3]) -> (usize, usize) {
    let [nx, ny, nz] = dims;
    // 0 = background not (yet) reached from the border, 2 = outside background.
    let mut queue = VecDeque::new();
    let seed = |v: usize, data: &mut [u8], queue: &mut VecDeque<usize>| {
        if data[v] == 0 {
            data[v] = 2;
            queue.push_back(v);
        }
    };
    for k in 0..nz {
        for j in 0..ny {
            let border_row = k == 0 || k + 1 == nz || j == 0 || j + 1 == ny;
            let row = nx * (j + ny * k);
            if border_row {
                for i in 0..nx {
                    seed(row + i, data, &mut queue);
                }
            } else {
                seed(row, data, &mut queue);
                seed(row + nx - 1, data, &mut queue);
            }
        }
    }
    flood(data, dims, &mut queue, 0, 2);
    let (mut holes, mut filled) = (0, 0);
    for s in 0..data.len() {
        if data[s] == 0 {
            data[s] = 3;
            queue.push_back(s);
            filled += flood(data, dims, &mut queue, 0, 3);
            holes += 1;
        }
    }
    data.par_iter_mut().for_each(|m| *m = (*m != 2) as u8);
    (holes, filled)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;

    fn vol(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> f32) -> Volume<f32> {
        let mut d = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    d.push(f(i, j, k));
                }
            }
        }
        Volume::new(dims, d, Matrix4::identity()).unwrap()
    }

    #[test]
    fn validation_messages() {
        let p = ThresholdParams::default();
        assert!(matches!(p.validate(), Err(ThresholdError::Mode { .. })));
        let p = ThresholdParams {
            lower: Some(1.0),
            otsu: true,
            ..Default::default()
        };
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .contains("lower and otsu")
        );
        let p = ThresholdParams {
            upper: Some(1.0),
            label: Some(1.0),
            ..Default::default()
        };
        assert_eq!(p.validate(), Err(ThresholdError::UpperWithoutLower));
        let p = ThresholdParams {
            lower: Some(2.0),
            upper: Some(1.0),
            ..Default::default()
        };
        assert!(matches!(p.validate(), Err(ThresholdError::Value(_))));
        let p = ThresholdParams {
            label: Some(1.5),
            ..Default::default()
        };
        assert!(matches!(p.validate(), Err(ThresholdError::Value(_))));
    }

    #[test]
    fn components_holes_and_ties() {
        // a hollow 5x5x5 cube shell (hole of 27) at the origin corner, a 2-voxel blob, a
        // single voxel far away
        let v = vol([12, 12, 12], |i, j, k| {
            let inner = |x: usize| (1..4).contains(&x);
            let shell = i < 5 && j < 5 && k < 5 && !(inner(i) && inner(j) && inner(k));
            let blob = (i == 8 || i == 9) && j == 8 && k == 8;
            let single = i == 11 && j == 11 && k == 11;
            if shell || blob || single { 10.0 } else { 0.0 }
        });
        let p = ThresholdParams {
            lower: Some(5.0),
            ..Default::default()
        };
        let s = segment(&v, &p).unwrap();
        assert_eq!(s.voxels, 125 - 27 + 3);
        let p = ThresholdParams {
            lower: Some(5.0),
            largest_component: true,
            fill_holes: true,
            ..Default::default()
        };
        let s = segment(&v, &p).unwrap();
        assert_eq!(s.components_removed, 2);
        assert_eq!(s.voxels_removed, 3);
        assert_eq!(s.holes_filled, 1);
        assert_eq!(s.voxels_filled, 27);
        assert_eq!(s.voxels, 125);
        // tie: two single voxels, the first in index order wins
        let v = vol([4, 4, 4], |i, j, k| {
            ((i, j, k) == (3, 0, 2) || (i, j, k) == (0, 3, 1)) as u8 as f32
        });
        let p = ThresholdParams {
            lower: Some(1.0),
            largest_component: true,
            ..Default::default()
        };
        let s = segment(&v, &p).unwrap();
        assert_eq!(*s.mask.get(0, 3, 1), 1);
        assert_eq!(*s.mask.get(3, 0, 2), 0);
    }

    #[test]
    fn otsu_label_nan() {
        let v = vol([10, 1, 1], |i, _, _| match i {
            0..=3 => 10.0,
            4 => f32::NAN,
            5 => f32::INFINITY,
            _ => 200.0,
        });
        let t = otsu_threshold(&v).unwrap();
        assert!(t > 10.0 && t <= 200.0, "{t}");
        let s = segment(
            &v,
            &ThresholdParams {
                otsu: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.voxels, 4);
        let s = segment(
            &v,
            &ThresholdParams {
                label: Some(10.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.voxels, 4);
        assert_eq!(intensity_range(&v), Some((10.0, 200.0)));
        let c = vol([3, 1, 1], |_, _, _| 1.0);
        assert!(matches!(
            otsu_threshold(&c),
            Err(ThresholdError::OtsuDegenerate(_))
        ));
    }
}
