//! Neighbourhoods (thesis Algorithm 2) and the per-face QPs of the adaptive patches
//! (eq. 4-13, 4-17, Algorithm 3), solved in parallel with [`super::qp::solve_qp`].

// Dense numerical kernels index several arrays in lockstep; NaN-aware comparisons are
// deliberate (`!(x > y)` is true for NaN).
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::qp::{self, QpOutcome, QpProblem, QpWorkspace};
use super::{GDiagonal, InitialPoint, PatchParams};
use crate::mesh::geometry::normalize_or;
use crate::mesh::topology::{NONE, Topology};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Faces per parallel work item (keeps output order fixed and scheduling cheap).
pub(crate) const CHUNK: usize = 256;

/// The neighbourhood of every face and the memberships of its patch, in chunks of [`CHUNK`]
/// faces (the unit of parallel work). Those of the adaptive patches ([`build_neighborhoods`]):
/// row `k` lists face `k` first, then the others by increasing centroid distance (ties by face
/// index); see also [`Neighborhoods::vertex_rings`].
///
/// Chunks, not one array: the next external iteration's neighbourhoods are built chunk by
/// chunk in place of these ([`NeighborhoodSearch::rebuild`]), each chunk's memberships
/// carried over as the start of its new rows and the old chunk freed at once, so that the
/// previous and the new neighbourhoods and memberships are never all alive together (at a
/// million faces they are 170 MB each).
#[derive(Debug, Clone, Default)]
pub struct Neighborhoods {
    chunks: Vec<NbChunk>,
    /// What the chunks' `u` hold.
    state: MembershipState,
}

/// What [`NbChunk::u`] holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
enum MembershipState {
    /// Nothing (empty vectors).
    #[default]
    None,
    /// The previous iteration's memberships of the faces that were in the same face's previous
    /// row, NaN for the others: the QPs' starting points.
    Start,
    /// The memberships the QPs found.
    Solved,
}

/// [`CHUNK`] consecutive rows (fewer in the last chunk).
#[derive(Debug, Clone, Default)]
struct NbChunk {
    /// Row offsets into `faces`, one more than the rows.
    offsets: Vec<u32>,
    /// Concatenated rows.
    faces: Vec<u32>,
    /// Memberships aligned with `faces` (see [`MembershipState`]).
    u: Vec<f32>,
}

impl NbChunk {
    #[inline]
    fn row(&self, i: usize) -> &[u32] {
        &self.faces[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    #[inline]
    fn rows(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

impl Neighborhoods {
    /// Row `k`.
    #[inline]
    pub fn row(&self, k: usize) -> &[u32] {
        self.chunks[k / CHUNK].row(k % CHUNK)
    }

    /// The memberships of row `k` (aligned with [`Neighborhoods::row`]) once
    /// [`solve_patches`] has run; empty before.
    #[inline]
    pub fn memberships(&self, k: usize) -> &[f32] {
        if self.state != MembershipState::Solved {
            return &[];
        }
        let c = &self.chunks[k / CHUNK];
        let i = k % CHUNK;
        &c.u[c.offsets[i] as usize..c.offsets[i + 1] as usize]
    }

    /// Number of rows (faces).
    pub fn len(&self) -> usize {
        self.chunks.iter().map(NbChunk::rows).sum()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows given as CSR (`offsets` of length rows + 1 into `faces`).
    fn from_csr(offsets: &[u32], faces: &[u32]) -> Neighborhoods {
        let nf = offsets.len().saturating_sub(1);
        let chunks = (0..nf.div_ceil(CHUNK))
            .map(|c| {
                let (k0, k1) = (c * CHUNK, ((c + 1) * CHUNK).min(nf));
                let base = offsets[k0];
                NbChunk {
                    offsets: offsets[k0..=k1].iter().map(|&o| o - base).collect(),
                    faces: faces[base as usize..offsets[k1] as usize].to_vec(),
                    u: Vec::new(),
                }
            })
            .collect();
        Neighborhoods {
            chunks,
            state: MembershipState::None,
        }
    }

    /// The vertex-adjacent face rings `N_f(k)`: row `k` lists the faces sharing a vertex with
    /// face `k`, in increasing order, face `k` itself excluded. These are the neighbourhoods of
    /// Zheng et al.'s bilateral normal filter as the authors of the thesis' code run it (their
    /// `bilateral_normal_filtering`), for the prefilter and the `bilateral-normal` peer:
    /// with the face itself included, Table 7.15's bilateral-normal row is not reproduced
    /// (MSAE 3.638 against 3.378; without it 3.3775).
    pub fn vertex_rings(faces: &[[u32; 3]], topo: &Topology) -> Neighborhoods {
        let (offsets, faces) = topo.face_vertex_rings_of(faces);
        Neighborhoods::from_csr(&offsets, &faces)
    }
}

/// Per-thread scratch: stamped face marks (no clearing between faces) and QP buffers.
#[derive(Default)]
struct Scratch {
    stamp: Vec<u32>,
    local: Vec<u32>,
    generation: u32,
    /// Stamped vertex marks of the neighbourhood search.
    wstamp: Vec<u32>,
    wgen: u32,
    /// Candidates as (order key of the distance, face): [`order_key`] sorts as `f64::total_cmp`.
    cand: Vec<(u64, u32)>,
    h: Vec<f64>,
    /// The coordinates of the row's normals (x, y, z).
    nxyz: [Vec<f64>; 3],
    b: Vec<f64>,
    a: Vec<f64>,
    u: Vec<f64>,
    best: Vec<f64>,
    gcol: Vec<u32>,
    gval: Vec<f64>,
    gcnt: Vec<u8>,
    convex: Vec<f64>,
    qp: QpWorkspace,
}

impl Scratch {
    /// Starts a new marking round over `nf` faces.
    fn next_generation(&mut self, nf: usize) {
        if self.stamp.len() < nf {
            self.stamp = vec![0; nf];
            self.local = vec![0; nf];
            self.generation = 0;
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
    }

    /// Starts a new marking round over `nv` vertices.
    fn next_vertex_generation(&mut self, nv: usize) {
        if self.wstamp.len() < nv {
            self.wstamp = vec![0; nv];
            self.wgen = 0;
        }
        self.wgen = self.wgen.wrapping_add(1);
        if self.wgen == 0 {
            self.wstamp.iter_mut().for_each(|s| *s = 0);
            self.wgen = 1;
        }
    }
}

/// The mesh connectivity that [`build_neighborhoods`] walks: the faces and, per vertex, its
/// faces (CSR, as in [`crate::mesh::Topology`]).
#[derive(Debug, Clone, Copy)]
pub struct FaceAdjacency<'a> {
    pub faces: &'a [[u32; 3]],
    pub vertex_face_offsets: &'a [u32],
    pub vertex_face_list: &'a [u32],
}

impl<'a> FaceAdjacency<'a> {
    /// The adjacency of `faces` from their topology.
    pub fn new(faces: &'a [[u32; 3]], topo: &'a crate::mesh::Topology) -> FaceAdjacency<'a> {
        FaceAdjacency {
            faces,
            vertex_face_offsets: &topo.vertex_face_offsets,
            vertex_face_list: &topo.vertex_face_list,
        }
    }

    #[inline]
    fn vertex_faces(&self, v: u32) -> &[u32] {
        let (s, t) = (
            self.vertex_face_offsets[v as usize] as usize,
            self.vertex_face_offsets[v as usize + 1] as usize,
        );
        &self.vertex_face_list[s..t]
    }
}

/// Builds the neighbourhoods (thesis Algorithm 2 as the author's code runs it).
///
/// # What it computes
/// For each face `k`: a breadth-first search over vertex-adjacent faces, starting at `k` and
/// expanding from every admitted face; a face `j` is admitted when `|c_j - c_k| <= max_distance`.
/// When fewer than `min_faces` faces are admitted, the neighbourhood is `k` plus its 1-ring
/// N_f(k). Only the `max_vars` nearest faces are kept (ties by face index).
///
/// The search expands vertices, not faces: the faces vertex-adjacent to an admitted face are the
/// faces of its corners, so each vertex is expanded once (the first time an admitted face has
/// it), which visits every candidate about three times instead of once per admitted
/// neighbour; the admitted set, and so the result, is the same.
///
/// # Parameters
/// - `adj`: the faces and their vertex-face incidence;
/// - `centroids`: face centroids (in normalised units: mean edge length 1).
pub fn build_neighborhoods(
    adj: &FaceAdjacency,
    centroids: &[Point3<f64>],
    max_distance: f64,
    max_vars: usize,
    min_faces: usize,
) -> Neighborhoods {
    NeighborhoodSearch {
        adj,
        centroids,
        max_distance,
        max_vars,
        min_faces,
    }
    .build()
}

/// The arguments of the neighbourhood search (thesis Algorithm 2; see [`build_neighborhoods`]).
pub struct NeighborhoodSearch<'a> {
    pub adj: &'a FaceAdjacency<'a>,
    /// Face centroids (normalised units).
    pub centroids: &'a [Point3<f64>],
    pub max_distance: f64,
    pub max_vars: usize,
    pub min_faces: usize,
}

impl NeighborhoodSearch<'_> {
    /// The neighbourhoods of every face ([`build_neighborhoods`]).
    pub fn build(&self) -> Neighborhoods {
        let nf = self.centroids.len();
        let chunks = (0..nf.div_ceil(CHUNK))
            .into_par_iter()
            .map_init(Scratch::default, |s, c| self.chunk(c, s))
            .collect();
        Neighborhoods {
            chunks,
            state: MembershipState::None,
        }
    }

    /// [`NeighborhoodSearch::build`] for the next external iteration, in place of `previous`:
    /// when `previous` holds solved memberships, each new row starts with the memberships its
    /// face had in its previous row (NaN for faces that were not in it), the start of
    /// [`solve_patches`]' QPs. Each previous chunk is freed as soon as its new rows are built.
    pub fn rebuild(&self, previous: Neighborhoods) -> Neighborhoods {
        let nf = self.centroids.len();
        if previous.state != MembershipState::Solved || previous.len() != nf {
            drop(previous);
            return self.build();
        }
        let chunks = previous
            .chunks
            .into_par_iter()
            .enumerate()
            .map_init(Scratch::default, |s, (c, old)| {
                let mut new = self.chunk(c, s);
                carry_memberships(&old, &mut new, nf, s);
                new
            })
            .collect();
        Neighborhoods {
            chunks,
            state: MembershipState::Start,
        }
    }

    /// The rows of chunk `c`.
    fn chunk(&self, c: usize, s: &mut Scratch) -> NbChunk {
        let nf = self.centroids.len();
        let (k0, k1) = (c * CHUNK, ((c + 1) * CHUNK).min(nf));
        let mut offsets = Vec::with_capacity(k1 - k0 + 1);
        let mut faces = Vec::with_capacity((k1 - k0) * self.max_vars.min(64));
        offsets.push(0u32);
        for k in k0..k1 {
            self.row(k, s);
            faces.extend(s.cand.iter().map(|x| x.1));
            offsets.push(faces.len() as u32);
        }
        NbChunk {
            offsets,
            faces,
            u: Vec::new(),
        }
    }

    /// The row of face `k`, left in `s.cand` in order.
    fn row(&self, k: usize, s: &mut Scratch) {
        let (adj, centroids) = (self.adj, self.centroids);
        let nf = centroids.len();
        let nv = adj.vertex_face_offsets.len().saturating_sub(1);
        s.next_generation(nf);
        s.next_vertex_generation(nv);
        let (generation, vgen) = (s.generation, s.wgen);
        let ck = centroids[k];
        // Breadth-first search; `cand` holds the admitted faces with their distances (face `k`
        // first, at -1 so that it sorts first); `wstamp` marks the expanded vertices.
        s.cand.clear();
        s.cand.push((order_key(-1.0), k as u32));
        s.stamp[k] = generation;
        let mut head = 0;
        while head < s.cand.len() {
            let fc = s.cand[head].1 as usize;
            head += 1;
            for v in adj.faces[fc] {
                if s.wstamp[v as usize] == vgen {
                    continue;
                }
                s.wstamp[v as usize] = vgen;
                for &fj in adj.vertex_faces(v) {
                    let j = fj as usize;
                    if s.stamp[j] != generation {
                        s.stamp[j] = generation;
                        let d = (centroids[j] - ck).norm();
                        if d <= self.max_distance {
                            s.cand.push((order_key(d), fj));
                        }
                    }
                }
            }
        }
        if s.cand.len() < self.min_faces {
            // The 1-ring N_f(k): the faces of k's corners (each once).
            s.cand.truncate(1);
            s.next_generation(nf);
            let generation = s.generation;
            s.stamp[k] = generation;
            for v in adj.faces[k] {
                for &f in adj.vertex_faces(v) {
                    if s.stamp[f as usize] != generation {
                        s.stamp[f as usize] = generation;
                        s.cand
                            .push((order_key((centroids[f as usize] - ck).norm()), f));
                    }
                }
            }
        }
        // The `max_vars` nearest (ties by index), in order: select, then sort those.
        let keep = self.max_vars.max(1);
        if s.cand.len() > keep {
            s.cand.select_nth_unstable(keep - 1);
            s.cand.truncate(keep);
        }
        s.cand.sort_unstable();
    }
}

/// Fills `new.u` with the memberships of `old` (the same faces' previous rows, solved): entry
/// `(k, f)` gets face `f`'s membership in the previous row of `k`, NaN when `f` was not in it.
fn carry_memberships(old: &NbChunk, new: &mut NbChunk, nf: usize, s: &mut Scratch) {
    new.u.clear();
    new.u.resize(new.faces.len(), f32::NAN);
    for i in 0..new.rows().min(old.rows()) {
        s.next_generation(nf);
        let generation = s.generation;
        let o = old.offsets[i] as usize;
        for (j, &f) in old.row(i).iter().enumerate() {
            s.stamp[f as usize] = generation;
            s.local[f as usize] = (o + j) as u32;
        }
        let (a, b) = (new.offsets[i] as usize, new.offsets[i + 1] as usize);
        for (x, &f) in new.u[a..b].iter_mut().zip(&new.faces[a..b]) {
            if s.stamp[f as usize] == generation {
                *x = old.u[s.local[f as usize] as usize];
            }
        }
    }
}

/// An integer that orders as `f64::total_cmp` orders `x` (negatives below positives, NaNs at
/// the ends), so that candidates sort by plain integer comparison.
#[inline]
fn order_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// Geometry of the current mesh that the QPs read (normalised units).
pub struct FaceData<'a> {
    pub areas: &'a [f64],
    pub centroids: &'a [Point3<f64>],
    pub normals: &'a [Vector3<f64>],
    /// Edge-adjacent faces: across edge `e` (corners `e`, `e + 1`) of each face, or `NONE`.
    pub face_neighbors: &'a [[u32; 3]],
    /// Length of edge `e` of each face.
    pub edge_lengths: &'a [[f64; 3]],
}

/// Statistics of one face's QP.
#[derive(Debug, Clone, Copy, Default)]
pub struct FaceQpStat {
    pub n: u32,
    pub iterations: u32,
    pub newton_steps: u32,
    pub fractional: u32,
    pub kkt_residual: f64,
    pub converged: bool,
    pub nonconvex: bool,
}

/// Assembles and solves the QP (eq. 4-17) of every face, and stores the memberships `u` in
/// `nb` ([`Neighborhoods::memberships`]).
///
/// The memberships are stored in single precision: they weigh normals and start the next
/// iteration's QPs, and half the bytes are a fifth of a pass's memory; each QP is solved in
/// double precision. When `nb` comes from [`NeighborhoodSearch::rebuild`] the QPs start from the
/// previous iteration's memberships it carries (the others from `params.initial_point`).
/// Returns the tally of the QPs' statistics. The work is split into fixed chunks of faces, so
/// the result does not depend on the number of threads.
pub fn solve_patches(
    data: &FaceData,
    nb: &mut Neighborhoods,
    params: &PatchParams,
    seed: u64,
    check_convexity: bool,
    on_chunk: &(dyn Fn(u64) + Sync),
) -> Result<super::QpTally, qp::QpError> {
    let warm = nb.state == MembershipState::Start;
    let stats: Vec<Result<super::QpTally, qp::QpError>> = nb
        .chunks
        .par_iter_mut()
        .enumerate()
        .map_init(Scratch::default, |s, (c, ch)| {
            if !warm {
                ch.u.clear();
                ch.u.resize(ch.faces.len(), 0.0);
            }
            let mut st = super::QpTally::default();
            for i in 0..ch.rows() {
                let (o, e) = (ch.offsets[i] as usize, ch.offsets[i + 1] as usize);
                let k = c * CHUNK + i;
                st.add(&solve_face(
                    data,
                    k,
                    &ch.faces[o..e],
                    params,
                    warm,
                    seed,
                    check_convexity,
                    s,
                    &mut ch.u[o..e],
                )?);
            }
            on_chunk(st.count() as u64);
            Ok(st)
        })
        .collect();
    let mut all = super::QpTally::default();
    for s in stats {
        all.merge(&s?);
    }
    nb.state = MembershipState::Solved;
    Ok(all)
}

#[allow(clippy::too_many_arguments)]
fn solve_face(
    data: &FaceData,
    k: usize,
    row: &[u32],
    params: &PatchParams,
    warm: bool,
    seed: u64,
    check_convexity: bool,
    s: &mut Scratch,
    out: &mut [f32],
) -> Result<FaceQpStat, qp::QpError> {
    let n = row.len();
    let nf = data.areas.len();
    s.next_generation(nf);
    let generation = s.generation;
    for (i, &f) in row.iter().enumerate() {
        s.stamp[f as usize] = generation;
        s.local[f as usize] = i as u32;
    }
    s.h.clear();
    s.h.resize(n * n, 0.0);
    s.b.clear();
    s.a.clear();
    let ak = data.areas[k];
    let nk = data.normals[k];
    let ck = data.centroids[k];
    let (alpha, beta, gamma, delta) = (params.alpha, params.beta, params.gamma, params.delta);
    for &f in row {
        s.a.push(data.areas[f as usize]);
    }
    // alpha * A Q A (Q_ij = |n_i - n_j|, zero diagonal).
    if alpha != 0.0 {
        add_normal_difference_term(data, row, alpha, s);
    }
    // gamma * G^T G with G from eq. 4-13 (+ the author's own-edge diagonal term).
    if gamma != 0.0 {
        add_gradient_term(data, row, params.g_diagonal, gamma, generation, s);
    }
    let mut total_area = 0.0;
    for i in 0..n {
        let f = row[i] as usize;
        let ai = s.a[i];
        total_area += ai;
        let d = (data.centroids[f] - ck).norm();
        let nd = (data.normals[f] - nk).norm();
        s.b.push(beta * d * ak * ai + delta * nd * ak * ai);
    }
    let a0 = params.area_fraction * total_area;
    // Starting point(s).
    s.u.clear();
    s.u.resize(n, 0.0);
    initial_point(params.initial_point, &s.a, a0, &mut s.u);
    if warm {
        // The previous iteration's memberships (NaN: not in the previous row).
        for (x, &w) in s.u.iter_mut().zip(out.iter()) {
            if !w.is_nan() {
                *x = f64::from(w);
            }
        }
    }
    let problem = QpProblem {
        n,
        h: &s.h,
        b: &s.b,
        a: &s.a,
        a0,
    };
    let (res, iterations, newton) = solve_with_restarts(
        &problem,
        params,
        seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        (&mut s.u, &mut s.best),
        &mut s.qp,
    )?;
    for (o, &x) in out.iter_mut().zip(&s.u) {
        *o = x as f32;
    }
    let nonconvex = check_convexity && !qp::is_convex_on_plane(&problem, &mut s.convex);
    Ok(FaceQpStat {
        n: n as u32,
        iterations,
        newton_steps: newton,
        fractional: s.u.iter().filter(|&&x| x > 0.0 && x < 1.0).count() as u32,
        kkt_residual: res.kkt_residual,
        converged: res.converged,
        nonconvex,
    })
}

/// Writes `alpha A Q A` into `s.h` (`Q_ij = |n_i - n_j|`, eq. 4-17; the diagonal is left 0).
///
/// The normals are copied into three coordinate arrays first, so that the lower triangle is
/// computed row by row in straight loops the compiler vectorises (the same operations in the
/// same order as `alpha a_i a_j |n_i - n_j|` face by face, so the same bits), then mirrored.
fn add_normal_difference_term(data: &FaceData, row: &[u32], alpha: f64, s: &mut Scratch) {
    let n = row.len();
    for c in &mut s.nxyz {
        c.clear();
    }
    for &f in row {
        let nf = data.normals[f as usize];
        for (c, x) in s.nxyz.iter_mut().zip([nf.x, nf.y, nf.z]) {
            c.push(x);
        }
    }
    let [nx, ny, nz] = &s.nxyz;
    let coords = [&nx[..n], &ny[..n], &nz[..n]];
    normal_differences(coords, &s.a[..n], alpha, &mut s.h);
    for i in 1..n {
        for j in 0..i {
            s.h[j * n + i] = s.h[i * n + j];
        }
    }
}

/// The lower triangle of `alpha a_i a_j |n_i - n_j|` into the `n x n` matrix `h`.
#[inline(always)]
fn lower_normal_differences([nx, ny, nz]: [&[f64]; 3], a: &[f64], alpha: f64, h: &mut [f64]) {
    let n = a.len();
    for i in 1..n {
        let (xi, yi, zi, ai) = (nx[i], ny[i], nz[i], alpha * a[i]);
        let out = &mut h[i * n..i * n + i];
        for (j, o) in out.iter_mut().enumerate() {
            let (dx, dy, dz) = (xi - nx[j], yi - ny[j], zi - nz[j]);
            *o = ai * a[j] * (dx * dx + dy * dy + dz * dz).sqrt();
        }
    }
}

qp::avx2_twin! {
    /// [`lower_normal_differences`], on AVX2 where the CPU has it.
    fn normal_differences / lower_normal_differences_avx2 = lower_normal_differences(
        c: [&[f64]; 3],
        a: &[f64],
        alpha: f64,
        h: &mut [f64],
    ) -> ()
}

/// Solves the QP from `u`, then from `params.restarts` seeded random points, and leaves the
/// lowest objective's solution in `u` (`best` is scratch). Returns its outcome and the
/// iterations and Newton steps of all the solves.
fn solve_with_restarts(
    problem: &QpProblem,
    params: &PatchParams,
    seed: u64,
    (u, best): (&mut [f64], &mut Vec<f64>),
    ws: &mut QpWorkspace,
) -> Result<(QpOutcome, u32, u32), qp::QpError> {
    let mut res: QpOutcome = qp::solve_qp(problem, u, &params.solver, ws)?;
    let (mut iterations, mut newton) = (res.iterations, res.newton_steps);
    if params.restarts > 0 {
        best.clear();
        best.extend_from_slice(u);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..params.restarts {
            for x in u.iter_mut() {
                *x = rng.random::<f64>();
            }
            let r = qp::solve_qp(problem, u, &params.solver, ws)?;
            iterations += r.iterations;
            newton += r.newton_steps;
            if r.objective < res.objective {
                res = r;
                best.copy_from_slice(u);
            }
        }
        u.copy_from_slice(best);
    }
    Ok((res, iterations, newton))
}

/// Adds `gamma G^T G` to `s.h` (eq. 4-13, 4-14): G has one row per face of `row`, with the
/// face's own diagonal term (`g_diagonal`) plus the edges it shares with faces of the same
/// neighbourhood (marked with `generation` in `s.stamp`, local indices in `s.local`).
fn add_gradient_term(
    data: &FaceData,
    row: &[u32],
    g_diagonal: GDiagonal,
    gamma: f64,
    generation: u32,
    s: &mut Scratch,
) {
    let n = row.len();
    s.gcol.clear();
    s.gcol.resize(n * 4, 0);
    s.gval.clear();
    s.gval.resize(n * 4, 0.0);
    s.gcnt.clear();
    s.gcnt.resize(n, 0);
    for i in 0..n {
        let f = row[i] as usize;
        let el = &data.edge_lengths[f];
        let mut diag = match g_diagonal {
            GDiagonal::Thesis => 0.0,
            GDiagonal::OwnEdgeFirst => el[0],
            GDiagonal::OwnEdgeMean => (el[0] + el[1] + el[2]) / 3.0,
        };
        let mut c = 1usize;
        for e in 0..3 {
            let g = data.face_neighbors[f][e];
            if g != NONE && s.stamp[g as usize] == generation {
                let j = s.local[g as usize];
                s.gcol[i * 4 + c] = j;
                s.gval[i * 4 + c] = -el[e];
                diag += el[e];
                c += 1;
            }
        }
        s.gcol[i * 4] = i as u32;
        s.gval[i * 4] = diag;
        s.gcnt[i] = c as u8;
    }
    // (G^T G)_pq = sum_r G_rp G_rq.
    for r in 0..n {
        let c = s.gcnt[r] as usize;
        for x in 0..c {
            let p = s.gcol[r * 4 + x] as usize;
            let gp = gamma * s.gval[r * 4 + x];
            for y in 0..c {
                let q = s.gcol[r * 4 + y] as usize;
                s.h[p * n + q] += gp * s.gval[r * 4 + y];
            }
        }
    }
}

/// Fills `u` with the starting point `kind` for areas `a` and target `a0`.
fn initial_point(kind: InitialPoint, a: &[f64], a0: f64, u: &mut [f64]) {
    let total: f64 = a.iter().sum();
    match kind {
        InitialPoint::Uniform => {
            let v = if total > 0.0 { a0 / total } else { 0.0 };
            u.iter_mut().for_each(|x| *x = v);
        }
        InitialPoint::NearestFirst => {
            // Rows are sorted by distance, so fill in row order.
            let mut left = a0;
            for (x, &ai) in u.iter_mut().zip(a) {
                if left <= 0.0 {
                    *x = 0.0;
                } else if ai <= left {
                    *x = 1.0;
                    left -= ai;
                } else {
                    *x = left / ai;
                    left = 0.0;
                }
            }
        }
    }
}

/// Patch-based normal filtering (thesis eq. 5-1, Algorithm 8), `iterations` times with the
/// memberships fixed: `n_k <- normalise(sum_i u_i a_i n_i)` over the neighbourhood of `k`.
pub fn patch_filter(
    nb: &Neighborhoods,
    areas: &[f64],
    normals: &mut Vec<Vector3<f64>>,
    iterations: usize,
) {
    let mut next = vec![Vector3::zeros(); normals.len()];
    for _ in 0..iterations {
        let cur = &*normals;
        next.par_iter_mut().enumerate().for_each(|(k, out)| {
            debug_assert_eq!(nb.memberships(k).len(), nb.row(k).len());
            let mut s = Vector3::zeros();
            for (&f, &u) in nb.row(k).iter().zip(nb.memberships(k)) {
                let w = f64::from(u) * areas[f as usize];
                if w != 0.0 {
                    s += cur[f as usize] * w;
                }
            }
            *out = normalize_or(s, cur[k]);
        });
        std::mem::swap(normals, &mut next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{self, Topology, shapes};

    /// Algorithm 2 the plain way: a breadth-first search over the face rings, every admitted
    /// face sorted by (distance, index), the first `max_vars` kept.
    fn by_rings(m: &crate::TriMesh, r: f64, max_vars: usize, min_faces: usize) -> Vec<Vec<u32>> {
        let topo = Topology::build(m);
        let (off, list) = topo.face_vertex_rings(m);
        let ring = |f: usize| &list[off[f] as usize..off[f + 1] as usize];
        let c = mesh::face_centroids(m);
        (0..m.n_faces())
            .map(|k| {
                let mut seen = vec![false; m.n_faces()];
                seen[k] = true;
                let mut adm = vec![k as u32];
                let mut head = 0;
                while head < adm.len() {
                    let f = adm[head] as usize;
                    head += 1;
                    for &g in ring(f) {
                        if !seen[g as usize] {
                            seen[g as usize] = true;
                            if (c[g as usize] - c[k]).norm() <= r {
                                adm.push(g);
                            }
                        }
                    }
                }
                if adm.len() < min_faces {
                    adm = std::iter::once(k as u32)
                        .chain(ring(k).iter().copied())
                        .collect();
                }
                let d = |f: u32| {
                    if f as usize == k {
                        -1.0
                    } else {
                        (c[f as usize] - c[k]).norm()
                    }
                };
                adm.sort_by(|&a, &b| d(a).total_cmp(&d(b)).then(a.cmp(&b)));
                adm.truncate(max_vars);
                adm
            })
            .collect()
    }

    /// The AVX2 copy of the `alpha A Q A` kernel gives the plain kernel's bits.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_normal_differences_give_the_same_bits() {
        if !qp::has_avx2() {
            return;
        }
        let m = shapes::torus(2.0, 0.7, 12, 8);
        let nrm = mesh::face_normals(&m);
        let areas = mesh::face_areas(&m);
        for n in [2usize, 5, 20, 33, 100] {
            let c: [Vec<f64>; 3] = [0, 1, 2].map(|d| nrm[..n].iter().map(|v| v[d]).collect());
            let coords = [&c[0][..], &c[1][..], &c[2][..]];
            let (mut h0, mut h1) = (vec![0.0; n * n], vec![0.0; n * n]);
            lower_normal_differences(coords, &areas[..n], 1.3, &mut h0);
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { lower_normal_differences_avx2(coords, &areas[..n], 1.3, &mut h1) };
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&h0), bits(&h1), "n = {n}");
            assert!(n < 5 || h0.iter().any(|&x| x > 0.0), "n = {n}: all zero");
        }
    }

    /// A rebuild starts each new row from the memberships its face had in its previous row,
    /// NaN where the face was not in it, and is only a start (not memberships) until solved.
    #[test]
    fn a_rebuild_starts_each_row_from_its_previous_memberships() {
        let mut m = shapes::torus(2.0, 0.7, 40, 16);
        m.scale(1.0 / mesh::mean_edge_length(&m));
        let topo = Topology::build(&m);
        let faces = m.faces().to_vec();
        let adj = FaceAdjacency::new(&faces, &topo);
        let c = mesh::face_centroids(&m);
        let value = |k: usize, f: u32| ((k * 7919 + f as usize * 104_729) % 1000) as f32 / 1000.0;
        let search = |c| NeighborhoodSearch {
            adj: &adj,
            centroids: c,
            max_distance: 2.0,
            max_vars: 20,
            min_faces: 10,
        };
        let mut nb = search(&c).build();
        for (ci, ch) in nb.chunks.iter_mut().enumerate() {
            ch.u = vec![0.0; ch.faces.len()];
            for i in 0..ch.rows() {
                let (o, e) = (ch.offsets[i] as usize, ch.offsets[i + 1] as usize);
                for x in o..e {
                    ch.u[x] = value(ci * CHUNK + i, ch.faces[x]);
                }
            }
        }
        nb.state = MembershipState::Solved;
        // Moved centroids: some rows gain and lose faces.
        let moved: Vec<_> = c
            .iter()
            .enumerate()
            .map(|(k, p)| p + Vector3::new(0.3 * ((k % 7) as f64 / 7.0 - 0.5), 0.0, 0.0))
            .collect();
        let old = nb.clone();
        let new = search(&moved).rebuild(nb);
        assert_eq!(new.state, MembershipState::Start);
        assert!(new.memberships(0).is_empty(), "a start is not a solution");
        let (mut carried, mut fresh) = (0, 0);
        for k in 0..new.len() {
            let ch = &new.chunks[k / CHUNK];
            let i = k % CHUNK;
            let start = &ch.u[ch.offsets[i] as usize..ch.offsets[i + 1] as usize];
            for (&f, &u) in new.row(k).iter().zip(start) {
                if old.row(k).contains(&f) {
                    assert_eq!(u, value(k, f), "face {k}, entry {f}");
                    carried += 1;
                } else {
                    assert!(u.is_nan(), "face {k}, entry {f}: {u}");
                    fresh += 1;
                }
            }
        }
        assert!(
            carried > 10 * fresh && fresh > 0,
            "{carried} carried, {fresh} new"
        );
    }

    #[test]
    fn order_keys_sort_as_total_cmp() {
        let mut xs = vec![
            -1.0,
            0.0,
            -0.0,
            2.5,
            1e-300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            0.75,
            -0.75,
        ];
        let mut by_key = xs.clone();
        xs.sort_by(f64::total_cmp);
        by_key.sort_by_key(|&x| order_key(x));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&xs), bits(&by_key));
    }

    #[test]
    fn the_vertex_search_admits_what_the_face_rings_admit() {
        // A noisy torus (uneven centroid distances, many ties broken by index) in edge units.
        let clean = shapes::torus(2.0, 0.7, 40, 16);
        let noise = crate::mesh::noise::NoiseParams {
            sigma: 0.2,
            seed: 4,
            ..Default::default()
        };
        let mut m = crate::mesh::noise::add_noise(&clean, &noise).expect("noise");
        m.scale(1.0 / mesh::mean_edge_length(&m));
        let topo = Topology::build(&m);
        let faces = m.faces().to_vec();
        let adj = FaceAdjacency::new(&faces, &topo);
        let c = mesh::face_centroids(&m);
        // (radius, max_vars, min_faces): the main job's, a wide one, and one where most faces
        // fall back to their 1-ring.
        for (r, mv, mf) in [(2.0, 20, 10), (5.0, 100, 10), (0.9, 20, 10)] {
            let nb = build_neighborhoods(&adj, &c, r, mv, mf);
            let want = by_rings(&m, r, mv, mf);
            assert_eq!(nb.len(), want.len());
            for (k, w) in want.iter().enumerate() {
                assert_eq!(nb.row(k), &w[..], "face {k}, radius {r}, max_vars {mv}");
            }
        }
    }
}
