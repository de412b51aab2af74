//! The fold guard: vertex steps that never fold the surface.
//!
//! # What it guarantees
//! The surface after every guarded move
//! - has no pair of faces that intersect unless they did before the move, or both crossed some
//!   face in the pass input (a tangle of a noisy input may rearrange itself while it is undone,
//!   but no face joins it; so a pass over a surface without self-intersections never creates
//!   one) ([`crate::mesh::intersect`], exact predicates), checked after every vertex-update call
//!   (and after the volume offsets), and
//! - has no face whose normal turned by more than `max_turn_degrees` in one vertex step, nor a
//!   face of zero area, checked after every single step, and
//! - when the guard has a reference surface (in pipelines: the marching-cubes surface), no face
//!   turned by more than `max_turn_degrees` against it or against the pass input, checked after
//!   every move.
//!
//! A face may still turn further over many steps without a reference: that is how a denoiser
//! straightens a face that the noise had tipped over.
//!
//! # How
//! A move takes every vertex from `from` (a state that satisfies both conditions) to `to`. The
//! faces that fail are found (locally for the normal test; through a [`FaceGrid`] for
//! intersections), and the steps of their vertices are shortened: for the normal test halved,
//! up to four times, then undone; for intersections by sixteenths of the step (15/16, 14/16,
//! ... of it, then undone: a whole pass is judged at once, and a crossing usually needs only a
//! little of a long step taken back); the faces around the shortened steps are checked again,
//! until none fails. Undoing every step gives back `from`, so this ends, and it only shortens the
//! steps that would have folded something. Every decision is per face and per vertex in index
//! order, so the result is the same for any number of threads.
//!
//! Before a pass's first vertex step, [`FoldGuard::untangle`] gives the corners of the input's
//! crossing faces one guarded umbrella step (a noisy input's spikes), so that the pass starts from
//! a surface with fewer crossings of its own.

use crate::mesh::Topology;
use crate::mesh::intersect::{FaceGrid, corners, tri_box, triangles_intersect};
use crate::mesh::topology::NONE;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the fold guard.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GuardParams {
    /// Shorten the vertex steps that would create a self-intersection or turn a face too far
    /// (default on). Off reproduces the thesis' unguarded vertex updating.
    pub enabled: bool,
    /// Largest turn of a face's normal in one vertex step, and in pipelines against the pass
    /// input, in degrees (default 90: no face may flip).
    pub max_turn_degrees: f64,
    /// Umbrella relaxation steps, at the end of the pass, around the vertices that were held
    /// back (10 in the staircase and noise presets, for marching-cubes surfaces; 0 in the thesis
    /// presets, whose sharp creases it would round).
    pub relax_iterations: usize,
}

impl Default for GuardParams {
    fn default() -> Self {
        GuardParams {
            enabled: true,
            max_turn_degrees: 90.0,
            relax_iterations: 10,
        }
    }
}

/// What the guard prevented during one pass.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GuardReport {
    /// Faces that a step would have turned beyond `max_turn_degrees` or collapsed (summed over
    /// the steps).
    pub prevented_flips: usize,
    /// Crossing face pairs that a vertex-update call would have created (summed over calls).
    pub prevented_intersections: usize,
    /// Distinct vertices whose step was shortened or undone at least once.
    pub vertices_held_back: usize,
    /// Vertices that the untangling steps moved ([`FoldGuard::untangle`] before the pass,
    /// [`FoldGuard::untangle_remaining`] at its end; 0 when the input crosses nowhere).
    pub untangled_vertices: usize,
    /// Crossing face pairs left at the end of the pass (0 whenever the input crossed nowhere).
    pub crossing_pairs_left: usize,
    /// Up to 10 of those vertices' final positions (the mesh's own units), lowest index first.
    pub examples: Vec<[f64; 3]>,
}

impl GuardReport {
    /// True when the guard held no step back (an untangled input aside: that is a repair of the
    /// input, not a fold prevented).
    pub fn is_clean(&self) -> bool {
        self.vertices_held_back == 0
    }
}

/// Rounds of [`FoldGuard::untangle_remaining`] at the end of a pass whose input crossed itself.
/// On the noisy cases of `benches/medical_vs_vtk.py` whose outputs crossed (SharpSphere at 0.5
/// of set A, six cases of set B) PyMeshLab's self-intersecting faces went from 122 to 9 (one
/// case left), MSAE -0.41 to +0.01 %; SharpSphere's Table 7.10 protocol 51 pairs -> 0.
pub const FINAL_UNTANGLE_ROUNDS: usize = 10;

/// Umbrella steps of a round of [`FoldGuard::untangle_remaining`]: 1, doubled after a round that
/// left as many crossing pairs, up to this.
const MAX_UNTANGLE_STEPS: usize = 8;

/// Halvings of a vertex step that turns a face too far before the step is undone.
const TURN_HALVINGS: u8 = 4;

/// Steps of a move that creates a crossing are shortened by this fraction of their length at a
/// time (1/16), down to undone. Measured on the thesis' Fandisk protocol (a noisy input with
/// crossings of its own): MSAE 3.217 degrees with halving (1/2, 1/4, 1/8, undone), 3.125 in
/// eighths, 3.121 in sixteenths, 3.126 in 32nds, where the unguarded fit gives 3.130.
const CROSSING_LEVELS: u8 = 16;

/// An axis-aligned box (lower and upper corner).
type Aabb = (Point3<f64>, Point3<f64>);

/// Unit face normals of the reference surface and of the pass input.
type NormalPair = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// Where a pass's normalised positions end up in its output (see [`crate::denoise::denoise_with`]):
/// `p * scale + center`, except that a fixed vertex, and a vertex still at its normalised input
/// position, is written as its original position. Crossings are judged at these positions, so
/// that the guard's verdict is the output's own, to the last bit.
#[derive(Debug, Clone, Copy)]
pub struct OutputFrame<'a> {
    pub scale: f64,
    pub center: Point3<f64>,
    /// The pass input as the caller gave it (its own coordinates).
    pub original: &'a [Point3<f64>],
    /// The pass input, normalised (what [`FoldGuard::new`] was given).
    pub normalised: &'a [Point3<f64>],
    /// Vertices that keep their original position whatever the pass does.
    pub fixed: &'a [bool],
}

impl OutputFrame<'_> {
    /// The output position of vertex `v` at normalised position `p`.
    #[inline]
    pub fn place(&self, v: usize, p: &Point3<f64>) -> Point3<f64> {
        if self.fixed[v] || *p == self.normalised[v] {
            self.original[v]
        } else {
            Point3::from(p.coords * self.scale + self.center.coords)
        }
    }
}

/// The guard of one pass (see the module docs).
pub struct FoldGuard<'a> {
    faces: &'a [[u32; 3]],
    topo: &'a Topology,
    /// Unit normals of the reference surface and of the pass input, if there is a reference.
    reference: Option<NormalPair>,
    cos_max: f64,
    /// The pass input, and the faces that cross another face in it (a noisy input's own
    /// tangles; found on first need).
    input: Vec<Point3<f64>>,
    tangled: std::sync::OnceLock<Vec<bool>>,
    held: Vec<bool>,
    report: GuardReport,
    /// Where the positions end up: crossings are judged there (none: at the positions given).
    frame: Option<OutputFrame<'a>>,
}

fn raw_normal(p: &[Point3<f64>; 3]) -> Vector3<f64> {
    (p[1] - p[0]).cross(&(p[2] - p[0]))
}

/// The step `from -> to` of a vertex shortened for the `level`-th time: for a crossing
/// (`intersections`) from `(m - level + 1) / m` of its first length to `(m - level) / m`
/// ([`CROSSING_LEVELS`] = m), for a turned face halved; undone at the last level.
fn shortened(from: Point3<f64>, to: Point3<f64>, level: u8, intersections: bool) -> Point3<f64> {
    let levels = if intersections {
        CROSSING_LEVELS
    } else {
        TURN_HALVINGS
    };
    if level >= levels {
        from
    } else if intersections {
        let left = f64::from(levels - level);
        from + (to - from) * (left / (left + 1.0))
    } else {
        from + (to - from) * 0.5
    }
}

impl<'a> FoldGuard<'a> {
    /// A guard for a pass over `input`; with `reference` (a surface with the same faces, e.g. the
    /// one before a chain of passes) no face may turn too far against it either.
    pub fn new(
        faces: &'a [[u32; 3]],
        topo: &'a Topology,
        input: &[Point3<f64>],
        reference: Option<&[Point3<f64>]>,
        params: &GuardParams,
    ) -> FoldGuard<'a> {
        let unit_normals = |pos: &[Point3<f64>]| -> Vec<Vector3<f64>> {
            faces
                .par_iter()
                .map(|&t| {
                    let n = raw_normal(&corners(pos, t));
                    let l = n.norm();
                    if l > 0.0 { n / l } else { Vector3::zeros() }
                })
                .collect()
        };
        FoldGuard {
            faces,
            topo,
            reference: reference.map(|r| (unit_normals(r), unit_normals(input))),
            cos_max: params.max_turn_degrees.to_radians().cos(),
            input: input.to_vec(),
            tangled: std::sync::OnceLock::new(),
            held: vec![false; input.len()],
            report: GuardReport::default(),
            frame: None,
        }
    }

    /// Judges crossings at the output positions of `frame` instead of the positions given (the
    /// normal tests stay in the positions given: they do not depend on scale).
    pub fn set_output_frame(&mut self, frame: OutputFrame<'a>) {
        self.frame = Some(frame);
    }

    /// The grid of a move `from -> to` for the crossing test, and every face's box at `to`. Each
    /// face is listed with the union of its boxes before and after the move: the shortened
    /// steps keep it inside.
    fn move_grid(&self, from: &[Point3<f64>], to: &[Point3<f64>]) -> (FaceGrid, Vec<Aabb>) {
        let (now, listed): (Vec<_>, Vec<_>) = self
            .faces
            .par_iter()
            .map(|&t| {
                let (b, a) = (tri_box(&corners(to, t)), tri_box(&corners(from, t)));
                (b, (b.0.inf(&a.0), b.1.sup(&a.1)))
            })
            .unzip();
        (FaceGrid::from_boxes(&listed), now)
    }

    /// Vertex `v` at `p` at its output position (`p` itself without a frame).
    #[inline]
    fn place(&self, v: usize, p: &Point3<f64>) -> Point3<f64> {
        self.frame.as_ref().map_or(*p, |fr| fr.place(v, p))
    }

    /// `pos` at the output positions of the frame.
    fn placed(&self, pos: &[Point3<f64>]) -> Vec<Point3<f64>> {
        pos.par_iter()
            .enumerate()
            .map(|(v, p)| self.place(v, p))
            .collect()
    }

    /// True when face `f` at `pos` has area (unless it had none in `from`), has not turned too far
    /// against `from` (`step`) and has not turned too far against the reference.
    #[inline]
    fn face_ok(&self, from: &[Point3<f64>], pos: &[Point3<f64>], f: usize, step: bool) -> bool {
        let n = raw_normal(&corners(pos, self.faces[f]));
        let l = n.norm();
        let n0 = raw_normal(&corners(from, self.faces[f]));
        let l0 = n0.norm();
        if l0 == 0.0 {
            return true;
        }
        if !(l > 0.0 && l.is_finite()) {
            return false;
        }
        let step_ok = !step || n.dot(&n0) > self.cos_max * l * l0 || self.folded_in(from, f, &n0);
        let within = |r: &Vector3<f64>| *r == Vector3::zeros() || n.dot(r) > self.cos_max * l;
        let reference_ok = self
            .reference
            .as_ref()
            .is_none_or(|(r, i)| within(&r[f]) && within(&i[f]));
        step_ok && reference_ok
    }

    /// Records that the pass input has no self-intersections (counted exactly by the caller), so
    /// that [`FoldGuard::untangle`] and the crossing test need not count them again.
    pub fn assume_crossing_free(&mut self) {
        let _ = self.tangled.set(vec![false; self.faces.len()]);
    }

    /// Per face: does it cross another face in the pass input.
    fn tangled(&self) -> &[bool] {
        self.tangled.get_or_init(|| {
            let mut t = vec![false; self.faces.len()];
            let input = self.placed(&self.input);
            for (f, g) in crate::mesh::intersect::intersecting_pairs(&input, self.faces) {
                t[f as usize] = true;
                t[g as usize] = true;
            }
            t
        })
    }

    /// True when face `f` (raw normal `n0` in `from`) is folded over in `from`: its normal points
    /// away (more than 90 degrees) from the area-weighted mean normal of its edge neighbours.
    /// Straightening such a face (strong noise folds some faces of its input) turns it by more
    /// than 90 degrees and is a repair, not a fold, so the turn test lets it pass; the crossing
    /// test still applies.
    fn folded_in(&self, from: &[Point3<f64>], f: usize, n0: &Vector3<f64>) -> bool {
        let mut m = Vector3::zeros();
        for &g in &self.topo.face_neighbors[f] {
            if g != NONE {
                m += raw_normal(&corners(from, self.faces[g as usize]));
            }
        }
        m.dot(n0) < 0.0
    }

    /// Faces that have a vertex listed in `vertices` (sorted, without repeats).
    fn faces_of(&self, vertices: &[u32]) -> Vec<u32> {
        let mut fs: Vec<u32> = vertices
            .iter()
            .flat_map(|&v| self.topo.vertex_faces(v as usize).iter().copied())
            .collect();
        fs.sort_unstable();
        fs.dedup();
        fs
    }

    /// Shortens or undoes the steps from `from` to `to` until no face fails (see the module
    /// docs). `intersections = false`: one vertex step, judged by the face normals (against
    /// `from` and the reference); `true`: a whole call or a correction, judged by
    /// self-intersections, zero areas and the reference.
    pub fn enforce(&mut self, from: &[Point3<f64>], to: &mut [Point3<f64>], intersections: bool) {
        // The faces with a moved corner, in face order (one parallel pass, no sorting).
        let mut check: Vec<u32> = (0..self.faces.len() as u32)
            .into_par_iter()
            .filter(|&f| {
                self.faces[f as usize]
                    .iter()
                    .any(|&v| to[v as usize] != from[v as usize])
            })
            .collect();
        if check.is_empty() {
            return;
        }
        // Crossings are judged at the output positions (`placed`; normals at `from` and `to`).
        let (from_o, mut to_o, grid, mut boxes) = if intersections {
            let (from_o, to_o) = (self.placed(from), self.placed(to));
            let (grid, boxes) = self.move_grid(&from_o, &to_o);
            (from_o, to_o, Some(grid), boxes)
        } else {
            (Vec::new(), Vec::new(), None, Vec::new())
        };
        let mut level = vec![0u8; to.len()];
        let mut first = true;
        let mut in_check = vec![false; self.faces.len()];
        loop {
            check.iter().for_each(|&f| in_check[f as usize] = true);
            let in_check_now = &in_check;
            // When every face is checked, each pair is tested from its lower face, so the
            // grid need not even list the faces below it.
            let all_checked = check.len() == self.faces.len();
            let pos = &*to;
            let pos_o = &to_o;
            let verdicts: Vec<(u32, bool, Vec<u32>)> = check
                .par_iter()
                .filter_map(|&f| {
                    let fu = f as usize;
                    let flipped = !self.face_ok(from, pos, fu, !intersections);
                    let mut partners = Vec::new();
                    if let Some(grid) = &grid {
                        let tf = self.faces[fu];
                        let pf = corners(pos_o, tf);
                        let first = if all_checked { f + 1 } else { 0 };
                        grid.for_each_overlap(&boxes[fu], &boxes, first, |g| {
                            let tg = self.faces[g as usize];
                            // Only new crossings: a pair that crosses in `from` already (noisy
                            // input) is the denoiser's to straighten, not the guard's to freeze;
                            // nor is a new pair of two faces that both crossed something in the
                            // pass input (a tangle of the input rearranging itself as it is
                            // undone: no face joins the tangle). A pair of two checked faces is
                            // tested from its lower face.
                            let twice = in_check_now[g as usize] && g < f;
                            if g != f
                                && !twice
                                && triangles_intersect(tf, &pf, tg, &corners(pos_o, tg))
                                && !triangles_intersect(
                                    tf,
                                    &corners(&from_o, tf),
                                    tg,
                                    &corners(&from_o, tg),
                                )
                                && !(self.tangled()[fu] && self.tangled()[g as usize])
                            {
                                partners.push(g);
                            }
                        });
                    }
                    (flipped || !partners.is_empty()).then_some((f, flipped, partners))
                })
                .collect();
            if verdicts.is_empty() {
                break;
            }
            if first {
                self.report.prevented_flips += verdicts.iter().filter(|v| v.1).count();
                let mut pairs: Vec<(u32, u32)> = verdicts
                    .iter()
                    .flat_map(|(f, _, ps)| ps.iter().map(move |&g| ((*f).min(g), (*f).max(g))))
                    .collect();
                pairs.sort_unstable();
                pairs.dedup();
                self.report.prevented_intersections += pairs.len();
                first = false;
            }
            let mut w: Vec<u32> = verdicts
                .iter()
                .flat_map(|(f, _, ps)| std::iter::once(*f).chain(ps.iter().copied()))
                .flat_map(|f| self.faces[f as usize])
                .filter(|&v| to[v as usize] != from[v as usize])
                .collect();
            w.sort_unstable();
            w.dedup();
            if w.is_empty() {
                // Only faces that fail in `from` too (a flaw of the input): nothing to undo.
                break;
            }
            for &v in &w {
                let v = v as usize;
                level[v] += 1;
                self.held[v] = true;
                to[v] = shortened(from[v], to[v], level[v], intersections);
                if intersections {
                    to_o[v] = self.place(v, &to[v]);
                }
            }
            check.iter().for_each(|&f| in_check[f as usize] = false);
            check = self.faces_of(&w);
            if grid.is_some() {
                for &f in &check {
                    boxes[f as usize] = tri_box(&corners(&to_o, self.faces[f as usize]));
                }
            }
        }
    }

    /// Untangles the pass input before the first vertex step: the corners of the faces that
    /// cross another face in the input, and their one-ring, take one umbrella step (half-way to
    /// the mean of their neighbours), judged per step for turned faces and then by the crossing
    /// check (no new crossing but within the input's tangle). Noise that pushes a vertex through
    /// its neighbours leaves a spike whose faces cross; the denoiser's normals there are wrong,
    /// and the crossing check would otherwise hold its neighbours near their noisy positions for
    /// the whole pass. Measured on the thesis' Fandisk protocol (75 crossing pairs in the noisy
    /// input): MSAE 3.121 -> 2.701 degrees, 15 -> 0 crossing pairs left; SharpSphere 5.849 ->
    /// 5.608. Does nothing on an input without crossings.
    pub fn untangle(&mut self, pos: &mut Vec<Point3<f64>>, fixed: &[bool]) {
        let mut spikes = vec![false; pos.len()];
        for (f, _) in self.tangled().iter().enumerate().filter(|(_, t)| **t) {
            for v in self.faces[f] {
                spikes[v as usize] = true;
            }
        }
        if !spikes.contains(&true) {
            return;
        }
        let from = self.relax_spikes(pos, fixed, spikes, 1);
        self.report.untangled_vertices = pos.iter().zip(&from).filter(|(a, b)| a != b).count();
    }

    /// `steps` guarded umbrella steps around the vertices marked in `spikes` (and their
    /// one-ring), then the crossing check of the whole against the positions before; returns
    /// those positions.
    fn relax_spikes(
        &mut self,
        pos: &mut Vec<Point3<f64>>,
        fixed: &[bool],
        spikes: Vec<bool>,
        steps: usize,
    ) -> Vec<Point3<f64>> {
        let from = pos.clone();
        let held = std::mem::replace(&mut self.held, spikes);
        self.relax_held(pos, fixed, steps);
        self.held = held;
        self.enforce(&from, pos, true);
        from
    }

    /// Untangles what still crosses at the end of a pass whose input crossed itself (inside the
    /// input's tangle, faces may cross again: see [`FoldGuard::enforce`]): up to `rounds` times,
    /// the corners of the faces that cross now and their one-ring take guarded umbrella steps,
    /// as in [`FoldGuard::untangle`]; a round is kept only when fewer pairs cross after it, and
    /// a round that is not kept doubles the steps of the next (1, 2, 4, up to 8). Does nothing
    /// when the input crossed nowhere (the guard then keeps every output free of crossings).
    /// The pairs left are in the report; returns whether a vertex moved.
    pub fn untangle_remaining(
        &mut self,
        pos: &mut Vec<Point3<f64>>,
        fixed: &[bool],
        rounds: usize,
    ) -> bool {
        if !self.tangled().contains(&true) {
            return false;
        }
        let mut moved = false;
        let crossing = |g: &Self, pos: &[Point3<f64>]| {
            crate::mesh::intersect::intersecting_pairs(&g.placed(pos), g.faces)
        };
        let mut pairs = crossing(self, pos);
        let mut steps = 1;
        for _ in 0..rounds {
            if pairs.is_empty() {
                break;
            }
            let mut spikes = vec![false; pos.len()];
            for &(f, g) in &pairs {
                for v in self.faces[f as usize]
                    .into_iter()
                    .chain(self.faces[g as usize])
                {
                    spikes[v as usize] = true;
                }
            }
            let from = self.relax_spikes(pos, fixed, spikes, steps);
            let after = crossing(self, pos);
            if after.len() >= pairs.len() {
                *pos = from;
                if steps >= MAX_UNTANGLE_STEPS {
                    break;
                }
                steps *= 2;
                continue;
            }
            self.report.untangled_vertices += pos.iter().zip(&from).filter(|(a, b)| a != b).count();
            moved = true;
            pairs = after;
        }
        self.report.crossing_pairs_left = pairs.len();
        moved
    }

    /// Relaxes the surface around every vertex held back so far: `iterations` umbrella steps
    /// (each vertex of the region half-way to the mean of its neighbours) over the held vertices
    /// and their one-ring, each step guarded for turned faces (the caller judges crossings of the
    /// whole afterwards). A step that was held back leaves a crumpled spot (faces that stopped
    /// short of folding); relaxing it smooths the spot without folding it.
    pub fn relax_held(&mut self, pos: &mut Vec<Point3<f64>>, fixed: &[bool], iterations: usize) {
        let held: Vec<u32> = (0..pos.len() as u32)
            .filter(|&v| self.held[v as usize])
            .collect();
        if held.is_empty() || iterations == 0 {
            return;
        }
        let mut region: Vec<u32> = self
            .faces_of(&held)
            .iter()
            .flat_map(|&f| self.faces[f as usize])
            .filter(|&v| !fixed[v as usize])
            .collect();
        region.sort_unstable();
        region.dedup();
        let (off, ring_list) = super::vertex_update::vertex_rings(self.faces, self.topo, pos.len());
        let ring_of = |v: u32| &ring_list[off[v as usize] as usize..off[v as usize + 1] as usize];
        let held_before = self.held.clone();
        for _ in 0..iterations {
            let mut next = pos.clone();
            let cur = &*pos;
            let moved: Vec<Point3<f64>> = region
                .par_iter()
                .map(|&v| {
                    let ring = ring_of(v);
                    let x = cur[v as usize];
                    if ring.is_empty() {
                        return x;
                    }
                    let c = ring
                        .iter()
                        .fold(Vector3::zeros(), |s, &u| s + cur[u as usize].coords)
                        / ring.len() as f64;
                    Point3::from(x.coords * 0.5 + c * 0.5)
                })
                .collect();
            for (&v, p) in region.iter().zip(moved) {
                next[v as usize] = p;
            }
            self.enforce(pos, &mut next, false);
            *pos = next;
        }
        // Relaxation is not a held-back step of the method: keep the count of the passes' own.
        self.held = held_before;
    }

    /// The report, with examples taken from `positions` mapped by `to_world`.
    pub fn finish(
        self,
        positions: &[Point3<f64>],
        to_world: impl Fn(&Point3<f64>) -> Point3<f64>,
    ) -> GuardReport {
        let mut r = self.report;
        r.vertices_held_back = self.held.iter().filter(|&&h| h).count();
        r.examples = self
            .held
            .iter()
            .enumerate()
            .filter(|(_, h)| **h)
            .take(10)
            .map(|(v, _)| {
                let p = to_world(&positions[v]);
                [p.x, p.y, p.z]
            })
            .collect();
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{TriMesh, shapes};

    /// An icosphere, its topology, its positions, and the move pushing vertex 0 through the far
    /// side to `-scale` times its position.
    fn pushed_through(scale: f64) -> (TriMesh, Topology, Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let m = shapes::icosphere(3, 1.0);
        let topo = Topology::build(&m);
        let from = m.positions().to_vec();
        let mut to = from.clone();
        to[0] = Point3::from(-from[0].coords * scale);
        (m, topo, from, to)
    }

    #[test]
    fn a_vertex_pushed_through_the_far_side_is_held_back() {
        let (m, topo, from, mut to) = pushed_through(1.5);
        let q = from[0];
        // A harmless move elsewhere stays.
        to[5] = from[5] + (from[5].coords * 0.01);
        let mut g = FoldGuard::new(m.faces(), &topo, &from, None, &GuardParams::default());
        // Judged as a whole move: by its crossings.
        let mut whole = to.clone();
        g.enforce(&from, &mut whole, true);
        let after = TriMesh::new(whole.clone(), m.faces().to_vec()).unwrap();
        assert_eq!(crate::mesh::intersect::self_intersections(&after).pairs, 0);
        assert_eq!(whole[5], to[5]);
        // Judged as one vertex step: by its turned faces.
        g.enforce(&from, &mut to, false);
        assert_ne!(to[0], Point3::from(-q.coords * 1.5));
        let normals_before = crate::mesh::face_normals(&m);
        let stepped = TriMesh::new(to.clone(), m.faces().to_vec()).unwrap();
        let turned = crate::mesh::face_normals(&stepped)
            .iter()
            .zip(&normals_before)
            .filter(|(a, b)| a.dot(b) <= 0.0)
            .count();
        assert_eq!(turned, 0);
        assert_eq!(to[5], from[5] + (from[5].coords * 0.01));
        let r = g.finish(&to, |p| *p);
        assert!(
            r.vertices_held_back >= 1 && r.prevented_flips > 0 && r.prevented_intersections > 0,
            "{r:?}"
        );
    }

    #[test]
    fn a_tangle_of_the_input_may_rearrange_but_never_grows() {
        use crate::mesh::intersect::intersecting_pairs;
        use std::collections::BTreeSet;
        let m = shapes::icosphere(3, 1.0);
        let topo = Topology::build(&m);
        // The input: vertex 0 pushed through the far side (its faces cross the far cap).
        let mut input = m.positions().to_vec();
        let q = input[0];
        input[0] = Point3::from(-q.coords * 1.5);
        let faces_of = |pairs: &[(u32, u32)]| -> BTreeSet<u32> {
            pairs.iter().flat_map(|&(f, g)| [f, g]).collect()
        };
        let before = intersecting_pairs(&input, m.faces());
        let tangled = faces_of(&before);
        assert!(!before.is_empty());
        // Steps that move the spike's tip about: some only rearrange the tangle (new pairs of
        // two tangled faces), some would drag a face outside it in.
        let e1 = q.coords.cross(&Vector3::x()).normalize();
        let e2 = q.coords.cross(&e1).normalize();
        let (mut rearranged, mut held) = (0, 0);
        for s in [1.2, 1.45, 1.5, 1.55, 2.0] {
            for lateral in [Vector3::zeros(), e1 * 0.03, e2 * 0.05, e1 * -0.1, e2 * 0.3] {
                let mut to = input.clone();
                to[0] = Point3::from(-q.coords * s + lateral);
                let moved = intersecting_pairs(&to, m.faces());
                let new: Vec<(u32, u32)> = moved
                    .iter()
                    .filter(|p| before.binary_search(p).is_err())
                    .copied()
                    .collect();
                if new.is_empty() {
                    continue;
                }
                let within = new
                    .iter()
                    .all(|&(f, g)| tangled.contains(&f) && tangled.contains(&g));
                let mut g = FoldGuard::new(m.faces(), &topo, &input, None, &GuardParams::default());
                let mut judged = to.clone();
                g.enforce(&input, &mut judged, true);
                // Never a face outside the input's tangle crossing anything.
                let after = intersecting_pairs(&judged, m.faces());
                assert!(faces_of(&after).is_subset(&tangled), "{after:?}");
                // The step is kept exactly when it only rearranges the tangle.
                assert_eq!(judged[0] == to[0], within, "new pairs {new:?}");
                if within {
                    rearranged += 1;
                    // Without the exemption the same step is held back.
                    let mut g0 =
                        FoldGuard::new(m.faces(), &topo, &input, None, &GuardParams::default());
                    g0.tangled = std::sync::OnceLock::from(vec![false; m.faces().len()]);
                    let mut strict = to.clone();
                    g0.enforce(&input, &mut strict, true);
                    assert_ne!(strict[0], to[0]);
                } else {
                    held += 1;
                }
            }
        }
        assert!(rearranged > 0 && held > 0, "{rearranged} {held}");
    }

    #[test]
    fn a_crossing_step_is_shortened_not_undone() {
        // Vertex 0 pushed just through the far side: most of the step is harmless.
        let (m, topo, from, mut to) = pushed_through(1.05);
        let want = to[0];
        let mut g = FoldGuard::new(m.faces(), &topo, &from, None, &GuardParams::default());
        g.enforce(&from, &mut to, true);
        let after = TriMesh::new(to.clone(), m.faces().to_vec()).unwrap();
        assert_eq!(crate::mesh::intersect::self_intersections(&after).pairs, 0);
        // Kept at k/16 of the step for some k in 1..16: shortened, not held at `from`.
        let k = (to[0] - from[0]).norm() / (want - from[0]).norm() * 16.0;
        assert!(
            (k - k.round()).abs() < 1e-9 && (12.0..16.0).contains(&k.round()),
            "{k}"
        );
    }

    #[test]
    fn untangling_undoes_a_spike_and_leaves_a_clean_input_alone() {
        use crate::mesh::intersect::intersecting_pairs;
        use std::collections::BTreeSet;
        let (m, topo, _, input) = pushed_through(1.5);
        let faces_of = |pairs: &[(u32, u32)]| -> BTreeSet<u32> {
            pairs.iter().flat_map(|&(f, g)| [f, g]).collect()
        };
        let before = intersecting_pairs(&input, m.faces());
        assert!(!before.is_empty());
        let fixed = vec![false; input.len()];
        let mut pos = input.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &input, None, &GuardParams::default());
        g.untangle(&mut pos, &fixed);
        let after = intersecting_pairs(&pos, m.faces());
        assert!(
            after.len() < before.len(),
            "{} -> {}",
            before.len(),
            after.len()
        );
        assert!(faces_of(&after).is_subset(&faces_of(&before)));
        let r = g.finish(&pos, |p| *p);
        assert!(r.untangled_vertices > 0, "{r:?}");
        // Without crossings nothing moves.
        let clean = m.positions().to_vec();
        let mut same = clean.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &clean, None, &GuardParams::default());
        g.untangle(&mut same, &fixed);
        assert_eq!(same, clean);
        assert!(g.finish(&same, |p| *p).is_clean());
    }

    #[test]
    fn what_still_crosses_at_the_end_is_untangled_and_counted() {
        use crate::mesh::intersect::intersecting_pairs;
        let (m, topo, _, input) = pushed_through(1.5);
        let before = intersecting_pairs(&input, m.faces()).len();
        assert!(before > 0);
        let fixed = vec![false; input.len()];
        // A pass that ends where it started, inside its input's tangle.
        let mut pos = input.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &input, None, &GuardParams::default());
        assert!(g.untangle_remaining(&mut pos, &fixed, FINAL_UNTANGLE_ROUNDS));
        let left = intersecting_pairs(&pos, m.faces()).len();
        assert!(left < before, "{before} -> {left}");
        let r = g.finish(&pos, |p| *p);
        assert_eq!(r.crossing_pairs_left, left);
        assert!(r.untangled_vertices > 0);
        // A crossing-free input: nothing to do, nothing moves.
        let clean = m.positions().to_vec();
        let mut same = clean.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &clean, None, &GuardParams::default());
        assert!(!g.untangle_remaining(&mut same, &fixed, FINAL_UNTANGLE_ROUNDS));
        assert_eq!(same, clean);
        assert_eq!(g.finish(&same, |p| *p).crossing_pairs_left, 0);
    }

    #[test]
    fn harmless_moves_pass_untouched() {
        let m = shapes::torus(2.0, 0.5, 32, 16);
        let topo = Topology::build(&m);
        let from = m.positions().to_vec();
        let mut to: Vec<_> = from.iter().map(|p| Point3::from(p.coords * 1.01)).collect();
        let want = to.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &from, None, &GuardParams::default());
        g.enforce(&from, &mut to, true);
        assert_eq!(to, want);
        assert!(g.finish(&to, |p| *p).is_clean());
    }

    #[test]
    fn straightening_a_folded_face_is_not_held_back() {
        let m = shapes::icosphere(3, 1.0);
        let topo = Topology::build(&m);
        let clean = m.positions().to_vec();
        // Vertex 0 dragged across a neighbour: the faces around it fold over.
        let t = m.faces().iter().find(|t| t.contains(&0)).unwrap();
        let nb = if t[0] == 0 { t[1] } else { t[0] } as usize;
        let mut from = clean.clone();
        from[0] = clean[0] + (clean[nb] - clean[0]) * 2.2;
        let folded = TriMesh::new(from.clone(), m.faces().to_vec()).unwrap();
        let turned = crate::mesh::face_normals(&folded)
            .iter()
            .zip(&crate::mesh::face_normals(&m))
            .filter(|(a, b)| a.dot(b) < 0.0)
            .count();
        assert!(turned > 0, "the setup must fold faces");
        // The step back to the clean sphere turns those faces by more than 90 degrees: a repair.
        let mut to = clean.clone();
        let mut g = FoldGuard::new(m.faces(), &topo, &from, None, &GuardParams::default());
        g.enforce(&from, &mut to, false);
        assert_eq!(to, clean);
    }
}
