//! Label maps: one closed surface per label, with every interface between two labels made once
//! and shared by both (issue 15).
//!
//! # What it computes
//! [`label_surfaces`] turns a label volume (integer labels, 0 = background) into a
//! [`LabelSurfaces`]: ONE vertex array in world millimetres (or LPS) and, per pair of touching
//! labels `a < b` (background included as label 0), the faces of their interface, oriented
//! outward from `a` (right-hand normals pointing from `a` into `b`). Label `L`'s closed surface
//! ([`LabelSurfaces::label_faces`]) is the union of its interfaces, with the faces of those where
//! `L` is the second label reversed; two labels that touch use the same vertices and the same
//! triangles there, by index.
//!
//! # Method: multi-label marching tetrahedra on the Kuhn subdivision
//! A cube-based multi-label marching cubes needs a case table for every assignment of labels
//! to the 8 corners (up to 8 distinct labels), with consistent face rules where three or more
//! labels meet. Tetrahedra avoid all of this: every cell of the (virtually padded) voxel-centre
//! grid is split into the 6 tetrahedra of the Kuhn (Freudenthal) subdivision around its main
//! diagonal, `p, p + e_i, p + e_i + e_j, p + (1, 1, 1)` for the 6 orders `(i, j, k)` of the axes.
//! Neighbouring cells split their common face along the same diagonal, so the tetrahedra form a
//! conforming mesh. Per tetrahedron:
//! - one label: nothing;
//! - two labels: the triangle (1 + 3 corners) or the planar quad (2 + 2, two triangles) through
//!   the midpoints of the edges between them;
//! - three or four labels: a vertex at the centroid of each tetrahedron face with three labels
//!   and one at the tetrahedron's centroid; every face segment (between two edge midpoints, or
//!   from an edge midpoint to a face centroid) is coned to the centroid.
//!
//! Vertices are keyed by the grid edge (or tetrahedron face) they lie on, so both sides of every
//! tetrahedron face use the same ones. The face segments depend on the face's three labels only,
//! so the two tetrahedra sharing a face agree on them.
//!
//! # Guarantees
//! - Every label's surface is closed, edge- and vertex-manifold and outward oriented, also where
//!   three or more labels meet (the seams, where the complex of all interfaces is non-manifold).
//!   Within a tetrahedron each label's corners are joined by tetrahedron edges, so each label
//!   meets the tetrahedron's boundary in one disc and its part of the tetrahedron is a ball (a
//!   cone over the disc, or the side of a plane); the label's region is isotopic to the binary
//!   marching tetrahedra region of `label == L`, which is bounded by a manifold because no grid
//!   value equals the level 0.5.
//! - No triangle crosses another: the pieces in one tetrahedron are planar cuts or cones from an
//!   interior point over disjoint boundary segments.
//! - Label `L`'s surface is, with `L` against everything else, the binary marching tetrahedra
//!   surface of `label == L` up to the position of the extra vertices where three labels meet.
//! - Vertices sit at grid-edge midpoints (axis edges, face and body diagonals of the cells),
//!   tetrahedron face centroids and tetrahedron centroids; the grid is padded by background, so
//!   labels touching the border are closed half a voxel outside it. The affine and `Space`
//!   handling are those of [`super::marching_cubes_mask`] (mirrors reverse the winding).
//! - Deterministic: cells are visited in scan order (a single pass, no threads).
//!
//! The tetrahedra are tied to the storage axes (the Kuhn diagonal), so the same voxels stored in
//! another axis order give a slightly different triangulation (the binary path conjugates its
//! case table to avoid this).
//!
//! # References
//! - H. W. Kuhn, "Some combinatorial lemmas in topology", IBM J. Res. Dev. 4 (1960) (the
//!   subdivision of the cube into 6 tetrahedra).
//! - A. Guéziec, R. Hummel, "Exploiting triangulated surface extraction using tetrahedral
//!   decomposition", IEEE TVCG 1 (1995) (marching tetrahedra).
//! - Z. Wu, J. M. Sullivan, "Multiple material marching cubes algorithm", Int. J. Numer. Meth.
//!   Eng. 58 (2003) (face and cell centre vertices where three or more materials meet).

use super::{Space, SurfaceError};
use crate::mesh::TriMesh;
use crate::volume::Volume;
use nalgebra::{Matrix4, Point3, Vector3, Vector4};
use std::collections::{BTreeMap, HashMap};

/// A label volume: one integer label per voxel, 0 = background.
pub type LabelVolume = Volume<u32>;

/// Largest label accepted from a floating-point volume (every integer up to 2^24 is exact in
/// `f32`).
pub const MAX_LABEL: u32 = 1 << 24;

/// Errors of label-map handling.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum LabelError {
    /// A voxel value is not a non-negative integer.
    #[error(
        "voxel ({i}, {j}, {k}) has the value {value}, which is not a label: a label map holds \
         non-negative integers (0 = background, at most {MAX_LABEL}); use a segmentation, or a \
         threshold for an intensity image",
        i = voxel[0], j = voxel[1], k = voxel[2]
    )]
    NotALabel {
        /// The first offending voxel (i, j, k).
        voxel: [usize; 3],
        /// Its value.
        value: f32,
    },
    /// Marching failed (too many vertices).
    #[error(transparent)]
    Surface(#[from] SurfaceError),
}

/// Converts the values of a volume (as the readers give them) to labels.
///
/// Errors: the first voxel that is NaN, infinite, negative, not an integer or above
/// [`MAX_LABEL`].
pub fn label_volume(volume: &Volume<f32>) -> Result<LabelVolume, LabelError> {
    let mut out = Vec::with_capacity(volume.len());
    let [nx, ny, _] = volume.dims();
    for (idx, &v) in volume.data().iter().enumerate() {
        if !(v >= 0.0 && v <= MAX_LABEL as f32 && v.fract() == 0.0) {
            return Err(LabelError::NotALabel {
                voxel: [idx % nx, (idx / nx) % ny, idx / (nx * ny)],
                value: v,
            });
        }
        out.push(v as u32);
    }
    Ok(volume
        .with_data(out)
        .expect("same dims and affine as a valid volume"))
}

/// Voxel count of every non-zero label present, in increasing label order.
pub fn label_counts(labels: &LabelVolume) -> BTreeMap<u32, usize> {
    let mut counts = BTreeMap::new();
    for &l in labels.data() {
        if l != 0 {
            *counts.entry(l).or_insert(0usize) += 1;
        }
    }
    counts
}

/// The interface between labels `a < b` (background is label 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Interface {
    /// The lower label.
    pub a: u32,
    /// The higher label.
    pub b: u32,
    /// Triangles into [`LabelSurfaces::positions`], normals pointing from `a` into `b`.
    pub faces: Vec<[u32; 3]>,
}

/// The surfaces of all labels of a label map: shared vertices and one face list per interface.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LabelSurfaces {
    /// All vertices, world mm (or LPS).
    pub positions: Vec<Point3<f64>>,
    /// The interfaces, sorted by `(a, b)`; none is empty.
    pub interfaces: Vec<Interface>,
}

impl LabelSurfaces {
    /// The non-zero labels that have a surface, increasing.
    pub fn labels(&self) -> Vec<u32> {
        let mut l: Vec<u32> = self
            .interfaces
            .iter()
            .flat_map(|i| [i.a, i.b])
            .filter(|&l| l != 0)
            .collect();
        l.sort_unstable();
        l.dedup();
        l
    }

    /// The interfaces of `label`, in order.
    pub fn interfaces_of(&self, label: u32) -> impl Iterator<Item = &Interface> {
        self.interfaces
            .iter()
            .filter(move |i| i.a == label || i.b == label)
    }

    /// Label `label`'s closed, outward surface as faces into [`Self::positions`]: its interfaces
    /// in order, reversed where it is the higher label.
    pub fn label_faces(&self, label: u32) -> Vec<[u32; 3]> {
        let mut out = Vec::new();
        for i in self.interfaces_of(label) {
            if i.a == label {
                out.extend_from_slice(&i.faces);
            } else {
                out.extend(i.faces.iter().map(|&[p, q, r]| [p, r, q]));
            }
        }
        out
    }

    /// Label `label`'s surface as a mesh of its own (vertices renumbered in order of first use).
    pub fn label_mesh(&self, label: u32) -> TriMesh {
        compact(&self.positions, &self.label_faces(label))
    }

    /// All interfaces as one mesh over the shared vertices (the faces in interface order; not a
    /// manifold where three labels meet), and the first face of each interface (plus the total).
    pub fn complex(&self) -> (TriMesh, Vec<usize>) {
        let mut faces = Vec::new();
        let mut offsets = Vec::with_capacity(self.interfaces.len() + 1);
        for i in &self.interfaces {
            offsets.push(faces.len());
            faces.extend_from_slice(&i.faces);
        }
        offsets.push(faces.len());
        (
            TriMesh::from_parts_unchecked(self.positions.clone(), faces),
            offsets,
        )
    }
}

/// The mesh of `faces` with only the vertices they use, numbered in order of first use.
pub(crate) fn compact(positions: &[Point3<f64>], faces: &[[u32; 3]]) -> TriMesh {
    let mut map = vec![u32::MAX; positions.len()];
    let mut pos = Vec::new();
    let out: Vec<[u32; 3]> = faces
        .iter()
        .map(|t| {
            t.map(|v| {
                let m = &mut map[v as usize];
                if *m == u32::MAX {
                    *m = pos.len() as u32;
                    pos.push(positions[v as usize]);
                }
                *m
            })
        })
        .collect();
    TriMesh::from_parts_unchecked(pos, out)
}

/// The 6 Kuhn tetrahedra of a cell: offsets (bits x = 1, y = 2, z = 4) of their 4 corners, each
/// corner componentwise above the previous one.
const KUHN: [[u8; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// The 4 faces of a tetrahedron (corner slots, increasing) and the slot opposite each.
const TET_FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];

/// Marching state: the padded grid, the vertex maps and the output.
struct Builder<'a> {
    labels: &'a [u32],
    nx: usize,
    ny: usize,
    nz: usize,
    /// Padded grid widths (points -1..=n per axis).
    w: usize,
    h: usize,
    /// Index-space positions.
    positions: Vec<Point3<f64>>,
    edge_ids: HashMap<u64, u32, foldhash::fast::FixedState>,
    face_ids: HashMap<u64, u32, foldhash::fast::FixedState>,
    interfaces: BTreeMap<(u32, u32), Vec<[u32; 3]>>,
}

impl Builder<'_> {
    /// Label at padded point `(x, y, z)` (each in 0..=n + 1; 0 and n + 1 are the padding).
    #[inline]
    fn label(&self, x: usize, y: usize, z: usize) -> u32 {
        if x == 0 || y == 0 || z == 0 || x > self.nx || y > self.ny || z > self.nz {
            0
        } else {
            self.labels[(x - 1) + self.nx * ((y - 1) + self.ny * (z - 1))]
        }
    }

    #[inline]
    fn point_index(&self, p: [usize; 3]) -> u64 {
        (p[0] + self.w * (p[1] + self.h * p[2])) as u64
    }

    /// Index-space position of padded point `p`.
    #[inline]
    fn index_pos(p: [usize; 3]) -> Vector3<f64> {
        Vector3::new(p[0] as f64 - 1.0, p[1] as f64 - 1.0, p[2] as f64 - 1.0)
    }

    /// The vertex at the midpoint of the edge from `p` to `q` (`q` componentwise above `p`).
    fn edge_vertex(&mut self, p: [usize; 3], q: [usize; 3]) -> u32 {
        let d = (q[0] - p[0]) | (q[1] - p[1]) << 1 | (q[2] - p[2]) << 2;
        let key = self.point_index(p) << 3 | d as u64;
        let n = self.positions.len() as u32;
        let id = *self.edge_ids.entry(key).or_insert(n);
        if id == n {
            let m = (Self::index_pos(p) + Self::index_pos(q)) * 0.5;
            self.positions.push(Point3::from(m));
        }
        id
    }

    /// The vertex at the centroid of the triangle `p, q, r` (each componentwise above the
    /// previous one).
    fn face_vertex(&mut self, p: [usize; 3], q: [usize; 3], r: [usize; 3]) -> u32 {
        let bits = |a: [usize; 3], b: [usize; 3]| {
            ((b[0] - a[0]) | (b[1] - a[1]) << 1 | (b[2] - a[2]) << 2) as u64
        };
        let key = self.point_index(p) << 6 | bits(p, q) << 3 | bits(p, r);
        let n = self.positions.len() as u32;
        let id = *self.face_ids.entry(key).or_insert(n);
        if id == n {
            let c = (Self::index_pos(p) + Self::index_pos(q) + Self::index_pos(r)) / 3.0;
            self.positions.push(Point3::from(c));
        }
        id
    }

    /// Adds triangle `t` between labels `x != y`, oriented with its normal pointing away from
    /// `reference`, a point strictly on the side of the lower label.
    fn emit(&mut self, x: u32, y: u32, t: [u32; 3], reference: Vector3<f64>) {
        let [p, q, r] = t.map(|v| self.positions[v as usize].coords);
        let n = (q - p).cross(&(r - p));
        let c = (p + q + r) / 3.0;
        let t = if n.dot(&(c - reference)) >= 0.0 {
            t
        } else {
            [t[0], t[2], t[1]]
        };
        self.interfaces
            .entry((x.min(y), x.max(y)))
            .or_default()
            .push(t);
    }

    /// Marches one tetrahedron with padded corners `c` (each componentwise above the previous).
    fn tet(&mut self, c: [[usize; 3]; 4]) {
        let l = c.map(|p| self.label(p[0], p[1], p[2]));
        if l[0] == l[1] && l[1] == l[2] && l[2] == l[3] {
            return;
        }
        let mut distinct = l.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        let pos = c.map(Self::index_pos);
        let edge = |b: &mut Self, s: usize, t: usize| {
            let (s, t) = (s.min(t), s.max(t));
            b.edge_vertex(c[s], c[t])
        };
        if distinct.len() == 2 {
            let lo = distinct[0];
            let ins: Vec<usize> = (0..4).filter(|&s| l[s] == lo).collect();
            let outs: Vec<usize> = (0..4).filter(|&s| l[s] != lo).collect();
            let reference = ins.iter().map(|&s| pos[s]).sum::<Vector3<f64>>() / ins.len() as f64;
            let hi = distinct[1];
            match (ins.len(), outs.len()) {
                (1, 3) | (3, 1) => {
                    let (apex, base) = if ins.len() == 1 {
                        (ins[0], &outs)
                    } else {
                        (outs[0], &ins)
                    };
                    let t = [
                        edge(self, apex, base[0]),
                        edge(self, apex, base[1]),
                        edge(self, apex, base[2]),
                    ];
                    self.emit(lo, hi, t, reference);
                }
                _ => {
                    // 2 + 2: the planar quad through the midpoints of the 4 edges between the
                    // pairs, in cyclic order (p r), (r q), (q s), (s p).
                    let (p, q, r, s) = (ins[0], ins[1], outs[0], outs[1]);
                    let m = [
                        edge(self, p, r),
                        edge(self, r, q),
                        edge(self, q, s),
                        edge(self, s, p),
                    ];
                    self.emit(lo, hi, [m[0], m[1], m[2]], reference);
                    self.emit(lo, hi, [m[0], m[2], m[3]], reference);
                }
            }
            return;
        }
        // Three or four labels: cone every face segment to the centroid.
        let centre = Point3::from((pos[0] + pos[1] + pos[2] + pos[3]) / 4.0);
        let cid = self.positions.len() as u32;
        self.positions.push(centre);
        for f in TET_FACES {
            let [s0, s1, s2] = f;
            let fl = [l[s0], l[s1], l[s2]];
            if fl[0] == fl[1] && fl[1] == fl[2] {
                continue;
            }
            if fl[0] != fl[1] && fl[1] != fl[2] && fl[0] != fl[2] {
                let fc = self.face_vertex(c[s0], c[s1], c[s2]);
                for (u, v) in [(s0, s1), (s1, s2), (s0, s2)] {
                    let m = edge(self, u, v);
                    let reference = if l[u] < l[v] { pos[u] } else { pos[v] };
                    self.emit(l[u], l[v], [m, fc, cid], reference);
                }
            } else {
                // Two labels on the face: the odd corner is cut off by one segment.
                let odd = if fl[0] == fl[1] {
                    s2
                } else if fl[0] == fl[2] {
                    s1
                } else {
                    s0
                };
                let others: Vec<usize> = f.iter().copied().filter(|&s| s != odd).collect();
                let (m0, m1) = (edge(self, odd, others[0]), edge(self, odd, others[1]));
                let (lo_slot, (x, y)) = if l[odd] < l[others[0]] {
                    (odd, (l[odd], l[others[0]]))
                } else {
                    (others[0], (l[others[0]], l[odd]))
                };
                self.emit(x, y, [m0, m1, cid], pos[lo_slot]);
            }
        }
    }
}

/// The surfaces of all labels of `labels` (see the module documentation), in world mm (or LPS
/// when `space` asks for it).
///
/// Errors: more vertices than 32-bit indices address.
pub fn label_surfaces(labels: &LabelVolume, space: Space) -> Result<LabelSurfaces, LabelError> {
    let [nx, ny, nz] = labels.dims();
    if nx == 0 || ny == 0 || nz == 0 {
        return Ok(LabelSurfaces::default());
    }
    let mut b = Builder {
        labels: labels.data(),
        nx,
        ny,
        nz,
        w: nx + 2,
        h: ny + 2,
        positions: Vec::new(),
        edge_ids: HashMap::with_hasher(foldhash::fast::FixedState::with_seed(15)),
        face_ids: HashMap::with_hasher(foldhash::fast::FixedState::with_seed(15)),
        interfaces: BTreeMap::new(),
    };
    // Cells with lower corner at padded point (x, y, z), x in 0..=nx.
    for z in 0..=nz {
        for y in 0..=ny {
            for x in 0..=nx {
                let corner = |o: u8| {
                    [
                        x + (o & 1) as usize,
                        y + ((o >> 1) & 1) as usize,
                        z + ((o >> 2) & 1) as usize,
                    ]
                };
                let l0 = b.label(x, y, z);
                if (1..8u8).all(|o| {
                    let p = corner(o);
                    b.label(p[0], p[1], p[2]) == l0
                }) {
                    continue;
                }
                for tet in KUHN {
                    b.tet(tet.map(corner));
                }
                if b.positions.len() >= u32::MAX as usize - 16 {
                    return Err(SurfaceError::TooManyVertices(b.positions.len()).into());
                }
            }
        }
    }
    let m = match space {
        Space::Ras => *labels.voxel_to_world(),
        Space::Lps => {
            Matrix4::from_diagonal(&Vector4::new(-1.0, -1.0, 1.0, 1.0)) * labels.voxel_to_world()
        }
    };
    let flip = m.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    let positions = b
        .positions
        .iter()
        .map(|p| {
            let q = m * Vector4::new(p.x, p.y, p.z, 1.0);
            Point3::new(q.x, q.y, q.z)
        })
        .collect();
    let interfaces = b
        .interfaces
        .into_iter()
        .map(|((a, bb), mut faces)| {
            if flip {
                for t in &mut faces {
                    t.swap(1, 2);
                }
            }
            Interface { a, b: bb, faces }
        })
        .collect();
    Ok(LabelSurfaces {
        positions,
        interfaces,
    })
}

/// Which labels to extract: `all` (every non-zero label present) or a list.
///
/// CLI: `all` or `N,M,...`; YAML: `all` or `[N, M, ...]`.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum LabelSelection {
    /// Every non-zero label present in the volume.
    #[default]
    All,
    /// These labels (non-zero, increasing, no repeats).
    List(Vec<u32>),
}

impl LabelSelection {
    /// Parses `all` or a comma-separated list of positive integer labels.
    pub fn parse(s: &str) -> Result<LabelSelection, String> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(LabelSelection::All);
        }
        let list = s
            .split(',')
            .map(|p| {
                let p = p.trim();
                p.parse::<u32>().map_err(|_| {
                    format!("`{p}` is not a label: give `all` or a comma list like 2,17,41")
                })
            })
            .collect::<Result<Vec<u32>, String>>()?;
        LabelSelection::from_list(list)
    }

    /// Checks a list: labels are positive (0 is the background), sorted and deduplicated.
    pub fn from_list(mut list: Vec<u32>) -> Result<LabelSelection, String> {
        if list.is_empty() {
            return Err("the label list is empty: give `all` or labels like 2,17,41".into());
        }
        if list.contains(&0) {
            return Err(
                "label 0 is the background and has no surface; list non-zero labels".into(),
            );
        }
        list.sort_unstable();
        list.dedup();
        Ok(LabelSelection::List(list))
    }

    /// The labels asked for, given the labels present with their voxel counts: `(wanted,
    /// missing)`, both increasing; `missing` are listed labels with no voxel.
    pub fn resolve(&self, counts: &BTreeMap<u32, usize>) -> (Vec<u32>, Vec<u32>) {
        match self {
            LabelSelection::All => (counts.keys().copied().collect(), Vec::new()),
            LabelSelection::List(l) => l.iter().partition(|x| counts.contains_key(x)),
        }
    }
}

impl<'de> serde::Deserialize<'de> for LabelSelection {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Word(String),
            List(Vec<u32>),
        }
        match Raw::deserialize(d)? {
            Raw::Word(w) => LabelSelection::parse(&w).map_err(serde::de::Error::custom),
            Raw::List(l) => LabelSelection::from_list(l).map_err(serde::de::Error::custom),
        }
    }
}

/// The output path of `label`: `spec` with `{label}` replaced by the number if it holds it,
/// else `spec/label_<N>.ply` (`spec` a folder).
pub fn label_output_path(spec: &std::path::Path, label: u32) -> std::path::PathBuf {
    let s = spec.to_string_lossy();
    if s.contains("{label}") {
        std::path::PathBuf::from(s.replace("{label}", &label.to_string()))
    } else {
        spec.join(format!("label_{label}.ply"))
    }
}

/// Per-label numbers of a label surface set (the CLI and pipeline reports).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LabelStats {
    /// The label.
    pub label: u32,
    /// Voxels with this label.
    pub voxels: usize,
    /// `voxels` times the voxel volume, mm^3.
    pub voxel_volume_mm3: f64,
    /// Volume enclosed by the label's surface, mm^3.
    pub mesh_volume_mm3: f64,
    /// `mesh_volume / voxel_volume - 1`.
    pub volume_change: f64,
    /// Faces and vertices of the label's surface.
    pub faces: usize,
    pub vertices: usize,
    /// Connected components of the surface.
    pub components: usize,
    /// No boundary edge.
    pub closed: bool,
    /// Edge- and vertex-manifold.
    pub manifold: bool,
    /// Consistently oriented.
    pub oriented: bool,
    /// Intersecting face pairs within the label's surface (exact test).
    pub self_intersections: usize,
    /// The labels it touches (0 = background).
    pub neighbours: Vec<u32>,
}

/// [`LabelStats`] of `labels` (each with a surface in `s`), `counts` from [`label_counts`],
/// `voxel_mm3` the volume of one voxel.
pub fn label_stats(
    s: &LabelSurfaces,
    labels: &[u32],
    counts: &BTreeMap<u32, usize>,
    voxel_mm3: f64,
) -> Vec<LabelStats> {
    use rayon::prelude::*;
    labels
        .par_iter()
        .map(|&l| {
            let faces = s.label_faces(l);
            let mesh = compact(&s.positions, &faces);
            let v = crate::mesh::Topology::build(&mesh).validate(&mesh);
            let voxels = counts.get(&l).copied().unwrap_or(0);
            let vox = voxels as f64 * voxel_mm3;
            let vol = crate::mesh::signed_volume(&mesh);
            LabelStats {
                label: l,
                voxels,
                voxel_volume_mm3: vox,
                mesh_volume_mm3: vol,
                volume_change: if vox > 0.0 { vol / vox - 1.0 } else { 0.0 },
                faces: mesh.n_faces(),
                vertices: mesh.n_vertices(),
                components: v.components,
                closed: v.is_closed(),
                manifold: v.is_manifold(),
                oriented: v.is_oriented(),
                self_intersections: crate::mesh::intersect::intersecting_pairs(
                    mesh.positions(),
                    mesh.faces(),
                )
                .len(),
                neighbours: s
                    .interfaces_of(l)
                    .map(|i| if i.a == l { i.b } else { i.a })
                    .collect(),
            }
        })
        .collect()
}
