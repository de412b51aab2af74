"""Shared code of the Python evaluation scripts in benches/ (folds_vs_vtk.py, medical_vs_vtk.py).

What lives here:
  * running the medsurf binary (pipelines, extract, noise, denoise, compare);
  * mesh I/O and numpy <-> VTK / PyMeshLab conversion;
  * the peer smoothers: VTK windowed sinc exactly as 3D Slicer's default surface smoothing,
    VTK surface nets on the label map, PyMeshLab Taubin;
  * metrics: PyMeshLab self-intersecting faces and topology, signed volume, flipped faces,
    mean dihedral angle, exact point-to-surface distance and MSAE against a truth mesh;
  * the acquisition simulator (exact partial-volume box sampling of a closed mesh by ray parity,
    blur, multiplicative gamma speckle) and the synthetic shapes (metaballs, torus-knot tube,
    thin shells, rods, wires).
Everything is seeded; nothing here writes into the repository.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import nibabel as nib
import numpy as np
import pymeshlab
import scipy.ndimage as ndi
import trimesh
import vtk
import yaml
from scipy.spatial import cKDTree
from vtk.util import numpy_support

ROOT = Path(__file__).resolve().parents[2]
PIPELINES = ROOT / "pipelines"
DEFAULT_MEDSURF = ROOT / "target" / "release" / "medsurf"
SHARED = Path("/work/shared/data")
DEFAULT_SCRATCH = Path("/tmp/medsurf_eval")

# 3D Slicer's default closed-surface smoothing (vtkBinaryLabelmapToClosedSurfaceConversionRule,
# smoothing factor 0.5): 20 iterations, pass band 10^(-4 * factor).
SLICER_SMOOTHING_FACTOR = 0.5
SLICER_ITERATIONS = 20
SLICER_PASSBAND = 10.0 ** (-4.0 * SLICER_SMOOTHING_FACTOR)  # 0.01

VERBOSE = True


def log(*a):
    if VERBOSE:
        print(*a, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# medsurf
# --------------------------------------------------------------------------------------------


# The binary that making a case's truth mesh runs (the MNI cortex is extracted by medsurf);
# the scripts' `--medsurf` sets it through `use_medsurf`.
CASE_MEDSURF = DEFAULT_MEDSURF


def use_medsurf(path) -> None:
    """Makes the case library run `path` instead of target/release/medsurf."""
    global CASE_MEDSURF
    CASE_MEDSURF = Path(path)


def wait_for_binary(path: Path, timeout_s: float = 900.0) -> Path:
    """The release binary may be (re)built under us: wait until it exists and is executable."""
    path = Path(path)
    t0 = time.time()
    while not (path.exists() and os.access(path, os.X_OK)):
        if time.time() - t0 > timeout_s:
            sys.exit(f"medsurf binary {path} not found after {timeout_s:.0f} s")
        log(f"waiting for {path} ...")
        time.sleep(15)
    return path


def sh(cmd, check=True):
    cmd = [str(c) for c in cmd]
    log("+ " + " ".join(shlex.quote(c) for c in cmd))
    p = subprocess.run(cmd, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise RuntimeError(f"command failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-3000:]}")
    return p


@dataclass
class PipelineRun:
    rc: int
    report: dict
    output: Path | None
    seconds: float
    stderr: str = ""

    def stage(self, kind=None, name=None):
        for s in self.report.get("stages", []):
            if (kind is None or s.get("kind") == kind) and (name is None or s.get("name") == name):
                return s
        return None

    def stages(self, kind):
        return [s for s in self.report.get("stages", []) if s.get("kind") == kind]


class Medsurf:
    def __init__(self, path=DEFAULT_MEDSURF):
        self.path = wait_for_binary(Path(path))

    def fingerprint(self) -> dict:
        """Which binary: `medsurf --version`, size, mtime and sha256 (it may be rebuilt while a
        script runs; the scripts compare the fingerprint at the start and the end)."""
        import hashlib

        st = self.path.stat()
        v = subprocess.run([str(self.path), "--version"], capture_output=True, text=True).stdout.strip()
        h = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        return {"version": v, "size": st.st_size, "mtime": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(st.st_mtime)), "sha256_16": h}

    def _cmd(self, *args):
        return [self.path, "-q", *args]

    def pipeline_stage_names(self, pipeline: Path) -> dict:
        """{stage kind: [stage names]} of a pipeline file (names default to the kind)."""
        doc = yaml.safe_load(Path(pipeline).read_text())
        out = {}
        for st in doc["stages"]:
            ((kind, params),) = st.items()
            name = (params or {}).get("name", kind)
            out.setdefault(kind, []).append(name)
        return out

    def threshold_params(self, pipeline: Path) -> dict:
        doc = yaml.safe_load(Path(pipeline).read_text())
        for st in doc["stages"]:
            if "threshold" in st:
                return dict(st["threshold"] or {})
        return {}

    def run_pipeline(self, pipeline, volume, output, report, sets=None, scratch=None) -> PipelineRun:
        """`medsurf run` with --set overrides. The volume check is set to warn so that a
        violation still leaves a surface to measure (the report keeps the check's verdict), and
        render outputs are redirected into the scratch directory (never into the repository)."""
        sets = dict(sets or {})
        names = self.pipeline_stage_names(pipeline)
        for n in names.get("volume_check", []):
            sets.setdefault(f"{n}.on_violation", "warn")
        for i, n in enumerate(names.get("render", [])):
            sets.setdefault(f"{n}.output", str(Path(scratch or Path(output).parent) / f"{Path(output).stem}_sheet{i}.png"))
        args = ["run", pipeline, "--input", volume, "--output", output, "--report", report]
        for k, v in sets.items():
            args += ["--set", f"{k}={v}"]
        t = time.perf_counter()
        p = sh(self._cmd(*args), check=False)
        dt = time.perf_counter() - t
        rep = json.loads(Path(report).read_text()) if Path(report).exists() else {}
        if p.returncode != 0:
            log(f"medsurf run exited {p.returncode}: {p.stderr.strip()[-800:]}")
        return PipelineRun(p.returncode, rep, Path(output) if Path(output).exists() else None, dt, p.stderr)

    def extract(self, volume, output, lower, largest_component=True, fill_holes=True, surface="mask", upper=None):
        args = ["extract", volume, "-o", output, "--lower", lower, "--surface", surface]
        if upper is not None:
            args += ["--upper", upper]
        if largest_component:
            args.append("--largest-component")
        if fill_holes:
            args.append("--fill-holes")
        sh(self._cmd(*args))
        return Path(output)

    def phantom_from_mesh(self, mesh_path, output, spacing, seed, blur_vox=0.75, speckle_std=0.25, margin_mm=4.0, sub=4):
        """`medsurf phantom --from-mesh`: the Rust acquisition simulator (same model as
        simulate_acquisition: partial volume from sub^3 samples, blur, gamma speckle; its own
        grid placement, sub-sample positions and random stream, so not the same bytes)."""
        sh(self._cmd("phantom", "--from-mesh", mesh_path, "--spacing", ",".join(f"{x:g}" for x in spacing),
                     "--blur", blur_vox, "--speckle", speckle_std, "--seed", seed, "--margin", margin_mm,
                     "--subsamples", sub, "-o", output))
        return Path(output)

    def noise(self, inp, output, sigma, seed, direction="normal"):
        sh(self._cmd("noise", inp, "-o", output, "--sigma", sigma, "--direction", direction, "--seed", seed))
        return Path(output)

    def denoise(self, inp, output, *extra):
        t = time.perf_counter()
        sh(self._cmd("denoise", inp, "-o", output, *extra))
        return Path(output), time.perf_counter() - t

    def compare(self, result, reference) -> dict:
        p = sh(self._cmd("compare", result, reference, "--json"))
        return json.loads(p.stdout)

    def decimate(self, inp, output, ratio):
        sh(self._cmd("decimate", inp, "-o", output, "--ratio", ratio))
        return Path(output)


# --------------------------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------------------------


@dataclass
class Mesh:
    V: np.ndarray  # (n, 3) float64
    F: np.ndarray  # (m, 3) int64
    meta: dict = field(default_factory=dict)

    def copy_with(self, V):
        return Mesh(np.asarray(V, dtype=np.float64), self.F, dict(self.meta))


def load_mesh(path) -> Mesh:
    m = trimesh.load(str(path), force="mesh", process=False)
    return Mesh(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))


def save_mesh(path, mesh: Mesh):
    """PLY/OBJ/OFF/STL by extension (binary PLY); no vertex merging, no reordering."""
    t = trimesh.Trimesh(mesh.V, mesh.F, process=False)
    t.export(str(path))
    return Path(path)


def face_normals(V, F):
    """(unit normals, areas) of the faces; degenerate faces get a zero normal."""
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    a = np.linalg.norm(n, axis=1)
    un = np.divide(n, a[:, None], out=np.zeros_like(n), where=a[:, None] > 0)
    return un, 0.5 * a


def signed_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def surface_area(V, F):
    return float(face_normals(V, F)[1].sum())


def mean_edge_length(V, F):
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return float(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1).mean())


def flip_if_inward(mesh: Mesh) -> Mesh:
    if signed_volume(mesh.V, mesh.F) < 0:
        return Mesh(mesh.V, mesh.F[:, ::-1].copy(), mesh.meta)
    return mesh


def normalize_mesh(mesh: Mesh, size_mm: float) -> Mesh:
    """Centred at the origin, largest bounding-box extent = size_mm, outward."""
    lo, hi = mesh.V.min(0), mesh.V.max(0)
    V = (mesh.V - 0.5 * (lo + hi)) * (size_mm / (hi - lo).max())
    return flip_if_inward(Mesh(V, mesh.F, mesh.meta))


# ---- VTK ---------------------------------------------------------------------------------


def to_vtk(mesh: Mesh) -> vtk.vtkPolyData:
    pts = vtk.vtkPoints()
    pts.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(mesh.V), deep=True))
    F = np.ascontiguousarray(mesh.F, dtype=np.int64)
    cells = vtk.vtkCellArray()
    offsets = numpy_support.numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(F) + 1, 3, dtype=np.int64), deep=True)
    conn = numpy_support.numpy_to_vtkIdTypeArray(F.ravel(), deep=True)
    cells.SetData(offsets, conn)
    pd = vtk.vtkPolyData()
    pd.SetPoints(pts)
    pd.SetPolys(cells)
    return pd


def from_vtk(pd: vtk.vtkPolyData) -> Mesh:
    if pd.GetPolys().GetMaxCellSize() > 3:
        tri = vtk.vtkTriangleFilter()
        tri.SetInputData(pd)
        tri.Update()
        pd = tri.GetOutput()
    V = numpy_support.vtk_to_numpy(pd.GetPoints().GetData()).astype(np.float64)
    conn = numpy_support.vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).astype(np.int64)
    return Mesh(V, conn.reshape(-1, 3))


def windowed_sinc(mesh: Mesh, iterations=SLICER_ITERATIONS, passband=SLICER_PASSBAND) -> Mesh:
    """vtkWindowedSincPolyDataFilter with 3D Slicer's settings (defaults: its 'smoothing factor
    0.5'): boundary and feature-edge smoothing off, non-manifold smoothing on, normalised
    coordinates on. Same connectivity as the input."""
    f = vtk.vtkWindowedSincPolyDataFilter()
    f.SetInputData(to_vtk(mesh))
    f.SetNumberOfIterations(int(iterations))
    f.SetPassBand(float(passband))
    f.BoundarySmoothingOff()
    f.FeatureEdgeSmoothingOff()
    f.NonManifoldSmoothingOn()
    f.NormalizeCoordinatesOn()
    f.Update()
    V = numpy_support.vtk_to_numpy(f.GetOutput().GetPoints().GetData()).astype(np.float64)
    assert V.shape == mesh.V.shape
    return mesh.copy_with(V)


def surface_nets(mask: np.ndarray, affine: np.ndarray) -> Mesh:
    """vtkSurfaceNets3D (default smoothing) on a binary label map, mapped to world mm by the
    4x4 affine (voxel centres at integer indices); the mask is padded by one voxel so the
    surface closes at the image border, and faces are wound outward."""
    m = np.pad(mask.astype(np.uint8), 1)
    im = vtk.vtkImageData()
    im.SetDimensions(*m.shape)
    im.SetOrigin(-1.0, -1.0, -1.0)
    im.GetPointData().SetScalars(numpy_support.numpy_to_vtk(m.ravel(order="F"), deep=True))
    sn = vtk.vtkSurfaceNets3D()
    sn.SetInputData(im)
    sn.SetValue(0, 1)
    sn.Update()
    out = from_vtk(sn.GetOutput())
    V = out.V @ affine[:3, :3].T + affine[:3, 3]
    return flip_if_inward(Mesh(V, out.F))


# ---- PyMeshLab -----------------------------------------------------------------------------


def pml_set(mesh: Mesh) -> pymeshlab.MeshSet:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.V, face_matrix=mesh.F.astype(np.int32)))
    return ms


_SI_WORKER = Path(__file__).with_name("pml_si_worker.py")


def pml_self_intersecting_faces_many(meshes, workers=2) -> list:
    """PyMeshLab's self-intersecting face counts (compute_selection_by_self_intersections_per_face,
    then the selected face count), each mesh in a fresh Python process (see pml_si_worker.py:
    in-process results depended on the process's history), `workers` at a time."""
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    with tempfile.TemporaryDirectory(prefix="pml_si_") as d:
        paths = []
        for i, m in enumerate(meshes):
            p = Path(d) / f"m{i}.npz"
            np.savez(p, V=m.V, F=m.F)
            paths.append(p)

        def one(p):
            r = subprocess.run([sys.executable, str(_SI_WORKER), str(p)], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"pml_si_worker failed: {r.stderr[-2000:]}")
            return int(r.stdout.split()[-1])

        with ThreadPoolExecutor(max(1, workers)) as ex:
            return list(ex.map(one, paths))


def pml_self_intersecting_faces(mesh: Mesh) -> int:
    return pml_self_intersecting_faces_many([mesh], 1)[0]


def pml_topology(mesh: Mesh) -> dict:
    ms = pml_set(mesh)
    t = ms.get_topological_measures()
    return {
        "closed": int(t["boundary_edges"]) == 0,
        "manifold": bool(t["is_mesh_two_manifold"]),
        "boundary_edges": int(t["boundary_edges"]),
        "non_manifold_edges": int(t["non_two_manifold_edges"]),
        "non_manifold_vertices": int(t["non_two_manifold_vertices"]),
        "components": int(t["connected_components_number"]),
        "genus": int(t["genus"]) if t.get("genus") is not None else None,
    }


def pml_taubin(mesh: Mesh, lam=0.5, mu=-0.53, steps=10) -> Mesh:
    """MeshLab's Taubin smoothing: each step is one lambda pass and one mu pass."""
    ms = pml_set(mesh)
    ms.apply_coord_taubin_smoothing(lambda_=lam, mu=mu, stepsmoothnum=steps)
    V = ms.current_mesh().vertex_matrix().astype(np.float64)
    assert V.shape == mesh.V.shape
    return mesh.copy_with(V)


# --------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------


def flipped_faces(before: Mesh, after: Mesh) -> int:
    """Faces whose normal turned by more than 90 degrees (same connectivity, face i vs face i);
    degenerate faces on either side are not counted (as medsurf's report does)."""
    a, _ = face_normals(before.V, before.F)
    b, _ = face_normals(after.V, after.F)
    return int((np.einsum("ij,ij->i", a, b) < 0).sum())


def mean_dihedral_deg(mesh: Mesh) -> float:
    """Mean over interior manifold edges (exactly two faces) of the angle between the unit
    normals of the two faces, in degrees (0 = flat; lower = smoother)."""
    F = mesh.F
    n, _ = face_normals(mesh.V, F)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    fid = np.tile(np.arange(len(F)), 3)
    key = e[:, 0] * (len(mesh.V) + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, fid = key[order], fid[order]
    uniq, start, cnt = np.unique(key, return_index=True, return_counts=True)
    two = start[cnt == 2]
    f0, f1 = fid[two], fid[two + 1]
    d = np.clip(np.einsum("ij,ij->i", n[f0], n[f1]), -1.0, 1.0)
    return float(np.degrees(np.arccos(d)).mean()) if len(d) else float("nan")


def _closest_on_triangles(P, A, B, C):
    """Exact closest points on triangles (A, B, C) to points P (all (n, 3)); Ericson's method."""
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / denom
        w = vc / denom
        res = A + ab * v[:, None] + ac * w[:, None]  # interior
        # edges
        m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        res = np.where(m_ab[:, None], A + ab * t[:, None], res)
        m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        res = np.where(m_ac[:, None], A + ac * t[:, None], res)
        m_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        res = np.where(m_bc[:, None], B + (C - B) * t[:, None], res)
    # vertices (checked last, they take precedence)
    res = np.where(((d1 <= 0) & (d2 <= 0))[:, None], A, res)
    res = np.where(((d3 >= 0) & (d4 <= d3))[:, None], B, res)
    res = np.where(((d6 >= 0) & (d5 <= d6))[:, None], C, res)
    bad = ~np.isfinite(res).all(axis=1)  # degenerate triangles: nearest vertex
    if bad.any():
        cand = np.stack([A[bad], B[bad], C[bad]], 1)
        k = np.linalg.norm(cand - P[bad, None], axis=2).argmin(1)
        res[bad] = cand[np.arange(bad.sum()), k]
    return res


class SurfaceQuery:
    """Closest point on a truth surface: a KD-tree on the truth's face centroids gives the K
    nearest candidate faces, each refined by the exact point-triangle closest point; the nearest
    of those is returned. The candidate radius is checked: when the best exact distance exceeds
    the distance to the K-th centroid minus the largest face circumradius, the point is re-queried
    with more candidates, so the answer is exact."""

    def __init__(self, truth: Mesh, k=16):
        self.t = truth
        self.k = k
        self.A, self.B, self.C = (truth.V[truth.F[:, i]] for i in range(3))
        self.cent = (self.A + self.B + self.C) / 3.0
        self.rad = max(np.linalg.norm(X - self.cent, axis=1).max() for X in (self.A, self.B, self.C))
        self.tree = cKDTree(self.cent)
        self.normals, _ = face_normals(truth.V, truth.F)

    def query(self, P):
        P = np.asarray(P, dtype=np.float64)
        dist = np.full(len(P), np.inf)
        face = np.zeros(len(P), dtype=np.int64)
        todo = np.arange(len(P))
        k = self.k
        while len(todo):
            k = min(k, len(self.cent))
            dc, idx = self.tree.query(P[todo], k=k)
            dc, idx = dc.reshape(len(todo), -1), idx.reshape(len(todo), -1)
            best_d = np.full(len(todo), np.inf)
            best_f = np.zeros(len(todo), dtype=np.int64)
            for j in range(idx.shape[1]):
                f = idx[:, j]
                q = _closest_on_triangles(P[todo], self.A[f], self.B[f], self.C[f])
                d = np.linalg.norm(q - P[todo], axis=1)
                better = d < best_d
                best_d[better], best_f[better] = d[better], f[better]
            dist[todo], face[todo] = best_d, best_f
            # a face not among the candidates has its centroid farther than dc[:, -1], so every
            # point of it is farther than dc[:, -1] - rad: only then is the answer certain
            unsure = (best_d > dc[:, -1] - self.rad) & (k < len(self.cent))
            todo = todo[unsure]
            k *= 4
        return dist, face


def distance_to_surface(points, query: SurfaceQuery) -> dict:
    d, _ = query.query(points)
    return {"mean": float(d.mean()), "p95": float(np.percentile(d, 95)), "max": float(d.max())}


def msae_to_truth_deg(mesh: Mesh, query: SurfaceQuery) -> float:
    """Area-weighted mean angle (degrees) between each face's normal and the normal of the truth
    face nearest to its centroid (exact closest point, see SurfaceQuery)."""
    n, a = face_normals(mesh.V, mesh.F)
    c = mesh.V[mesh.F].mean(axis=1)
    _, f = query.query(c)
    d = np.clip(np.einsum("ij,ij->i", n, query.normals[f]), -1.0, 1.0)
    return float((np.degrees(np.arccos(d)) * a).sum() / a.sum())


def msae_same_connectivity_deg(mesh: Mesh, clean: Mesh) -> float:
    """Area-weighted (result areas) mean angle between face i of the result and face i of the
    clean mesh, degrees."""
    n, a = face_normals(mesh.V, mesh.F)
    m, _ = face_normals(clean.V, clean.F)
    d = np.clip(np.einsum("ij,ij->i", n, m), -1.0, 1.0)
    return float((np.degrees(np.arccos(d)) * a).sum() / a.sum())


def surface_metrics(mesh: Mesh, mc: Mesh | None, same_connectivity: bool, si: int | None = None) -> dict:
    """The per-surface columns of folds_vs_vtk: PyMeshLab self-intersecting faces and topology,
    flipped faces against the MC surface (when the connectivity is the same), volume and its
    change against the MC surface, mean dihedral angle."""
    vol = signed_volume(mesh.V, mesh.F)
    top = pml_topology(mesh)
    out = {
        "faces": int(len(mesh.F)),
        "pml_self_intersecting_faces": pml_self_intersecting_faces(mesh) if si is None else si,
        "flipped_vs_mc": flipped_faces(mc, mesh) if (mc is not None and same_connectivity) else None,
        "volume_mm3": vol,
        "volume_change_pct": (100.0 * (vol - signed_volume(mc.V, mc.F)) / signed_volume(mc.V, mc.F)) if mc is not None else None,
        "closed": top["closed"],
        "manifold": top["manifold"],
        "components": top["components"],
        "mean_dihedral_deg": mean_dihedral_deg(mesh),
    }
    return out


# --------------------------------------------------------------------------------------------
# segmentation (the same clean-up as medsurf's threshold stage, for surface nets)
# --------------------------------------------------------------------------------------------

SIX = ndi.generate_binary_structure(3, 1)


def threshold_mask(data, lower, upper=None, largest_component=True, fill_holes=True):
    m = data >= lower
    if upper is not None:
        m &= data <= upper
    if largest_component and m.any():
        lab, n = ndi.label(m, structure=SIX)
        if n > 1:
            sizes = np.bincount(lab.ravel())
            sizes[0] = 0
            m = lab == sizes.argmax()
    if fill_holes:
        m = ndi.binary_fill_holes(m, structure=SIX)
    return m


def load_volume(path):
    img = nib.load(str(path))
    data = np.asarray(img.dataobj, dtype=np.float32)
    if data.ndim > 3:
        data = data[..., 0]
    return data, img.affine


# --------------------------------------------------------------------------------------------
# acquisition simulator
# --------------------------------------------------------------------------------------------


def write_nifti(path, data, affine):
    img = nib.Nifti1Image(np.asarray(data, dtype=np.float32), affine)
    img.set_sform(affine, code=1)
    img.set_qform(affine, code=1)
    img.header.set_xyzt_units("mm")
    nib.save(img, str(path))
    return Path(path)


def grid_for(lo, hi, spacing, margin_mm):
    """Axis-aligned grid covering [lo - margin, hi + margin]: (shape, origin of voxel (0,0,0))."""
    spacing = np.asarray(spacing, dtype=np.float64)
    lo = np.asarray(lo) - margin_mm
    hi = np.asarray(hi) + margin_mm
    shape = np.ceil((hi - lo) / spacing).astype(int) + 1
    return tuple(int(s) for s in shape), lo


def affine_for(spacing, origin):
    A = np.eye(4)
    A[:3, :3] = np.diag(spacing)
    A[:3, 3] = origin
    return A


def inside_fraction_mesh(mesh: Mesh, spacing, origin, shape, sub=4) -> np.ndarray:
    """Fraction of each voxel (box of size `spacing` centred at origin + index * spacing) inside
    the closed mesh, from sub^3 regular sub-points per voxel with an exact ray-parity inside test:
    every sub-point column parallel to z is intersected with every triangle over it (vectorised
    scan conversion), and a sub-point is inside when an odd number of crossings lie below it. The
    sub-grid is offset by an irrational fraction so that no ray passes through a mesh vertex or
    edge."""
    spacing = np.asarray(spacing, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    n = np.asarray(shape) * sub
    h = spacing / sub
    jitter = np.array([0.1234567, 0.2345671, 0.0]) * h  # xy only: z crossings are continuous
    o = origin - 0.5 * spacing + 0.5 * h + jitter  # centre of fine sample (0,0,0)
    V = mesh.V
    A, B, C = (V[mesh.F[:, i]] for i in range(3))
    # fine column index range covered by each triangle's xy bounding box
    mn = np.minimum(np.minimum(A, B), C)[:, :2]
    mx = np.maximum(np.maximum(A, B), C)[:, :2]
    i0 = np.maximum(np.ceil((mn - o[:2]) / h[:2]).astype(np.int64), 0)
    i1 = np.minimum(np.floor((mx - o[:2]) / h[:2]).astype(np.int64), n[:2] - 1)
    cx = np.maximum(i1[:, 0] - i0[:, 0] + 1, 0)
    cy = np.maximum(i1[:, 1] - i0[:, 1] + 1, 0)
    cnt = cx * cy
    toggles = np.zeros((n[0] * n[1], n[2] + 1), dtype=np.uint8)
    # process triangles in chunks to bound memory
    order = np.arange(len(cnt))
    chunk_pairs = 4_000_000
    csum = np.cumsum(cnt)
    start = 0
    while start < len(order):
        base = csum[start - 1] if start > 0 else 0
        stop = int(np.searchsorted(csum, base + chunk_pairs, side="right"))
        stop = max(stop, start + 1)
        sel = order[start:stop]
        c = cnt[sel]
        tri = np.repeat(sel, c)
        local = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        gx = i0[tri, 0] + local % cx[tri]
        gy = i0[tri, 1] + local // cx[tri]
        px = o[0] + gx * h[0]
        py = o[1] + gy * h[1]
        a, b, cc = A[tri], B[tri], C[tri]
        # barycentric coordinates of (px, py) in the triangle's xy projection
        det = (b[:, 0] - a[:, 0]) * (cc[:, 1] - a[:, 1]) - (cc[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        ok = det != 0
        with np.errstate(divide="ignore", invalid="ignore"):
            l1 = ((px - a[:, 0]) * (cc[:, 1] - a[:, 1]) - (cc[:, 0] - a[:, 0]) * (py - a[:, 1])) / det
            l2 = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
            l0 = 1.0 - l1 - l2
        hit = ok & (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        z = l0 * a[:, 2] + l1 * b[:, 2] + l2 * cc[:, 2]
        gx, gy, z = gx[hit], gy[hit], z[hit]
        # the crossing toggles every fine sample with z above it
        k = np.clip(np.ceil((z - o[2]) / h[2]).astype(np.int64), 0, n[2])
        np.bitwise_xor.at(toggles, (gx * n[1] + gy, k), 1)
        start = stop
    inside = np.bitwise_xor.accumulate(toggles, axis=1)[:, : n[2]].astype(np.float32)
    inside = inside.reshape(n[0], n[1], n[2])
    return inside.reshape(shape[0], sub, shape[1], sub, shape[2], sub).mean(axis=(1, 3, 5))


def inside_fraction_fn(fn, spacing, origin, shape, sub=4) -> np.ndarray:
    """Same as inside_fraction_mesh for an analytic indicator fn(x, y, z) -> bool (world mm),
    evaluated slab by slab."""
    spacing = np.asarray(spacing, dtype=np.float64)
    h = spacing / sub
    o = np.asarray(origin) - 0.5 * spacing + 0.5 * h
    xs = o[0] + h[0] * np.arange(shape[0] * sub)
    ys = o[1] + h[1] * np.arange(shape[1] * sub)
    out = np.zeros(shape, dtype=np.float32)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    for k in range(shape[2]):
        acc = np.zeros((shape[0], shape[1]), dtype=np.float32)
        for s in range(sub):
            z = o[2] + h[2] * (k * sub + s)
            ins = fn(X, Y, np.full_like(X, z)).astype(np.float32)
            acc += ins.reshape(shape[0], sub, shape[1], sub).mean(axis=(1, 3))
        out[:, :, k] = acc / sub
    return out


def speckle(data, std, rng):
    """Multiplicative gamma speckle with mean 1 and standard deviation std."""
    k = 1.0 / std**2
    return data * rng.gamma(k, 1.0 / k, size=data.shape).astype(np.float32)


@dataclass
class Acquisition:
    data: np.ndarray
    affine: np.ndarray
    truth: Mesh | None


def simulate_acquisition(mesh: Mesh, spacing, seed, blur_vox=0.75, speckle_std=0.25, margin_mm=4.0, sub=4) -> Acquisition:
    """Ultrasound-like volume of a closed truth mesh (world mm): exact partial-volume box sampling
    (inside fraction from sub^3 sub-points per voxel), scaled to 0..100 so that iso 50 is the
    truth surface, Gaussian blur of blur_vox voxels per axis, multiplicative gamma speckle."""
    rng = np.random.default_rng(seed)
    shape, origin = grid_for(mesh.V.min(0), mesh.V.max(0), spacing, margin_mm)
    frac = inside_fraction_mesh(mesh, spacing, origin, shape, sub)
    data = 100.0 * frac
    if blur_vox > 0:
        data = ndi.gaussian_filter(data, blur_vox)
    if speckle_std > 0:
        data = speckle(data, speckle_std, rng)
    return Acquisition(data.astype(np.float32), affine_for(spacing, origin), mesh)


# --------------------------------------------------------------------------------------------
# shapes
# --------------------------------------------------------------------------------------------


def implicit_mesh(fn, lo, hi, step, level=0.0) -> Mesh:
    """Iso-surface {fn = level} (fn > level inside) by skimage marching cubes on a fine grid."""
    from skimage.measure import marching_cubes

    xs = [np.arange(l, h + step, step) for l, h in zip(lo, hi)]
    X, Y, Z = np.meshgrid(*xs, indexing="ij")
    f = fn(X, Y, Z)
    f = np.pad(f, 1, constant_values=min(f.min(), level) - 1.0)
    v, faces, _, _ = marching_cubes(f, level, spacing=(step, step, step))
    v = v + np.asarray(lo) - step
    return flip_if_inward(Mesh(v.astype(np.float64), faces.astype(np.int64)))


def metaballs(seed, n=7, size_mm=50.0, step=0.4) -> Mesh:
    """A blobby sum of Gaussians (one connected organic shape), largest extent ~size_mm."""
    rng = np.random.default_rng(seed)
    c = np.zeros((n, 3))
    for i in range(1, n):  # a random walk, so the blobs overlap
        c[i] = c[rng.integers(0, i)] + rng.normal(size=3) * 7.0
    r = rng.uniform(6.0, 10.0, size=n)

    def fn(X, Y, Z):
        s = np.zeros_like(X)
        for ci, ri in zip(c, r):
            s += np.exp(-((X - ci[0]) ** 2 + (Y - ci[1]) ** 2 + (Z - ci[2]) ** 2) / (ri**2))
        return s

    lo, hi = c.min(0) - 2.5 * r.max(), c.max(0) + 2.5 * r.max()
    return normalize_mesh(implicit_mesh(fn, lo, hi, step=step, level=0.5), size_mm)


def tube_mesh(P, radius, n_v=16, closed=False) -> Mesh:
    """A closed triangle tube of the given radius around the polyline P (n, 3), with
    parallel-transport frames; a closed curve (closed=True) gets its closing twist spread evenly
    along the tube, an open one gets flat end caps."""
    P = np.asarray(P, dtype=np.float64)
    n_u = len(P)
    if closed:
        T = np.roll(P, -1, 0) - np.roll(P, 1, 0)
    else:
        T = np.gradient(P, axis=0)
    T /= np.linalg.norm(T, axis=1)[:, None]
    N = np.zeros_like(P)
    a = np.cross(T[0], [0.0, 0.0, 1.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(T[0], [1.0, 0.0, 0.0])
    N[0] = a / np.linalg.norm(a)
    for i in range(1, n_u):
        v = N[i - 1] - T[i] * np.dot(N[i - 1], T[i])
        N[i] = v / np.linalg.norm(v)
    if closed:  # spread the closing twist
        v = N[-1] - T[0] * np.dot(N[-1], T[0])
        v /= np.linalg.norm(v)
        ang = np.arctan2(np.dot(np.cross(v, N[0]), T[0]), np.dot(v, N[0]))
        Bn = np.cross(T, N)
        phi = ang * np.arange(n_u) / n_u
        N = N * np.cos(phi)[:, None] + Bn * np.sin(phi)[:, None]
    B = np.cross(T, N)
    s = np.linspace(0, 2 * np.pi, n_v, endpoint=False)
    V = (P[:, None, :] + radius * (np.cos(s)[None, :, None] * N[:, None, :] + np.sin(s)[None, :, None] * B[:, None, :])).reshape(-1, 3)
    rings = n_u if closed else n_u - 1
    i, j = np.meshgrid(np.arange(rings), np.arange(n_v), indexing="ij")
    a0 = i * n_v + j
    a1 = ((i + 1) % n_u) * n_v + j
    a2 = ((i + 1) % n_u) * n_v + (j + 1) % n_v
    a3 = i * n_v + (j + 1) % n_v
    F = [np.stack([a0, a1, a2], -1).reshape(-1, 3), np.stack([a0, a2, a3], -1).reshape(-1, 3)]
    if not closed:
        c0, c1 = len(V), len(V) + 1
        V = np.vstack([V, P[0], P[-1]])
        j = np.arange(n_v)
        F.append(np.stack([np.full(n_v, c0), j, (j + 1) % n_v], -1))
        F.append(np.stack([np.full(n_v, c1), (n_u - 1) * n_v + (j + 1) % n_v, (n_u - 1) * n_v + j], -1))
    return flip_if_inward(Mesh(V, np.concatenate(F).astype(np.int64)))


def torus_knot(p=2, q=3, R=16.0, r=6.0, tube=3.5, n_u=600, n_v=24) -> Mesh:
    """A closed tube of radius `tube` around a (p, q) torus knot (~50 mm across)."""
    t = np.linspace(0, 2 * np.pi, n_u, endpoint=False)
    rr = R + r * np.cos(q * t)
    P = np.stack([rr * np.cos(p * t), rr * np.sin(p * t), r * np.sin(q * t)], 1)
    return tube_mesh(P, tube, n_v=n_v, closed=True)


def merge_meshes(meshes) -> Mesh:
    V, F, off = [], [], 0
    for m in meshes:
        V.append(m.V)
        F.append(m.F + off)
        off += len(m.V)
    return Mesh(np.vstack(V), np.vstack(F))


def gyri(seed=3, size_mm=50.0, step=0.5) -> Mesh:
    """A cortex-like folded ball: a sphere whose radius is modulated by a few random plane
    waves of 10-14 mm wavelength (gyri and sulci of ~3 mm depth), largest extent ~size_mm."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(7, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    k = 2 * np.pi / rng.uniform(10.0, 14.0, size=7)
    ph = rng.uniform(0, 2 * np.pi, size=7)

    def fn(X, Y, Z):
        f = 21.0 - np.sqrt(X**2 + Y**2 + Z**2)
        for di, ki, pi in zip(d, k, ph):
            f += 0.9 * np.cos(ki * (di[0] * X + di[1] * Y + di[2] * Z) + pi)
        return f

    return normalize_mesh(implicit_mesh(fn, (-28, -28, -28), (28, 28, 28), step=step), size_mm)


def mni_cortex(size_mm=70.0) -> Mesh:
    """A real cortical surface: the MNI152 white-matter map (1 mm), blurred (Gaussian, 1 voxel)
    inside a smooth ball window of radius 30 mm over the left superior frontal and parietal
    lobes, medsurf's scalar marching-cubes surface at 0.5 (largest component, holes filled),
    scaled to ~size_mm. No mesh smoothing: a truth made by a low-pass mesh filter would favour
    the low-pass peers (their output lies in their own pass band)."""
    import nibabel as nib
    from scipy import ndimage

    img = nib.load(str(SHARED / "volumes/nilearn/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz"))
    a = np.asarray(img.dataobj, dtype=np.float32)
    a = ndimage.gaussian_filter(a / max(float(a.max()), 1e-9), 1.0)
    ijk = np.indices(a.shape, dtype=np.float32)
    centre = np.array([0.35, 0.5, 0.72]) * np.array(a.shape)
    r = np.sqrt(sum((ijk[i] - centre[i]) ** 2 for i in range(3)))
    a = a * (1.0 / (1.0 + np.exp((r - 30.0) / 2.0))).astype(np.float32)
    DEFAULT_SCRATCH.mkdir(parents=True, exist_ok=True)
    vol = DEFAULT_SCRATCH / "mni_wm_ball.nii.gz"
    nib.save(nib.Nifti1Image(a.astype(np.float32), img.affine), str(vol))
    out = Medsurf(CASE_MEDSURF).extract(vol, DEFAULT_SCRATCH / "mni_wm_ball_mc.ply", 0.5, surface="scalar")
    return normalize_mesh(load_mesh(out), size_mm)

def decimated(mesh: Mesh, ratio: float, name: str) -> Mesh:
    """`mesh` decimated to `ratio` of its faces by `medsurf decimate` (quadric edge collapse:
    small faces where the surface folds, large ones where it is flat), cached by name in the
    scratch directory."""
    DEFAULT_SCRATCH.mkdir(parents=True, exist_ok=True)
    src = save_mesh(DEFAULT_SCRATCH / f"{name}_full.ply", mesh)
    out = DEFAULT_SCRATCH / f"{name}_dec{ratio:g}.ply"
    Medsurf(CASE_MEDSURF).decimate(src, out, ratio)
    return load_mesh(out)


def coarse_mesh_library(size_mm=50.0) -> dict:
    """Organic meshes whose detail spans only a few edge lengths (the noisy case set `coarse`):
    gyri marching-cubed on grids of 1 and 1.4 mm (instead of 0.5), and gyri, the MNI cortex,
    metaballs and the torus knot decimated to 10-50 % of their faces."""
    lib = mesh_library(size_mm)
    return {
        "gyri_c1": lambda: normalize_mesh(gyri(seed=8, step=1.0), size_mm),
        "gyri_c14": lambda: normalize_mesh(gyri(step=1.4), size_mm),
        "gyri_dec0.1": lambda: decimated(lib["gyri"](), 0.1, "gyri"),
        "cortex_dec0.25": lambda: decimated(lib["mni_cortex"](), 0.25, "mni_cortex"),
        "cortex_dec0.5": lambda: decimated(lib["mni_cortex"](), 0.5, "mni_cortex"),
        "metaballs_dec0.1": lambda: decimated(lib["metaballs"](), 0.1, "metaballs"),
        "torusknot_dec0.25": lambda: decimated(lib["torusknot"](), 0.25, "torusknot"),
    }


def scanned_mesh_library(size_mm=50.0) -> dict:
    """Real organic meshes made by others, never used for tuning (the noisy case set `scanned`):
    the sample meshes PyMeshLab's wheel ships for its tests (`pymeshlab/tests/sample_meshes`):
    the Stanford bunny (remeshed, 56,172 faces), a cow (5,804 faces of very uneven size and
    shape) and a bone (3,022 faces). Unreferenced vertices are dropped."""
    root = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"

    def load(name):
        m = load_mesh(root / name)
        used = np.unique(m.F)
        remap = np.full(len(m.V), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        return normalize_mesh(Mesh(m.V[used], remap[m.F]), size_mm)

    return {name: (lambda f=f: load(f)) for name, f in
            (("bunny", "bunny.obj"), ("cow", "cow.obj"), ("bone", "bone.ply"))}


def mesh_library(size_mm=50.0) -> dict:
    """name -> callable returning a closed, outward truth mesh scaled to ~size_mm."""
    files = {
        "nut": SHARED / "meshes/pyvista/nut.ply",
        "block": SHARED / "meshes/guided_denoising/Block0.4/Original.obj",
        "sharpsphere": SHARED / "meshes/guided_denoising/SharpSphere0.3/Original.obj",
        "twelve": SHARED / "meshes/guided_denoising/Twelve0.5Impulsive/Original.obj",
        "fandisk": SHARED / "meshes/hurtado_adaptive_patches/fandisk.off",
    }
    lib = {name: (lambda p=p: normalize_mesh(load_mesh(p), size_mm)) for name, p in files.items()}
    lib["metaballs"] = lambda: normalize_mesh(metaballs(seed=7), size_mm)
    lib["metaballs2"] = lambda: normalize_mesh(metaballs(seed=11, n=9), size_mm)
    lib["torusknot"] = lambda: normalize_mesh(torus_knot(), size_mm)
    lib["gyri"] = lambda: normalize_mesh(gyri(), size_mm)
    lib["mni_cortex"] = lambda: mni_cortex()
    # shapes of the check of 2026-12-24 (the volume case set `check`), none used for tuning
    lib["capsule"] = lambda: normalize_mesh(capsule_mesh(), size_mm)
    lib["helix"] = lambda: normalize_mesh(helix_tube(), size_mm)
    lib["ellipsoid"] = lambda: normalize_mesh(ellipsoid_mesh(), size_mm)
    # a torus of slivers (the noisy case set `slivers`)
    lib["sliver_torus"] = lambda: normalize_mesh(sliver_torus(), size_mm)
    # bone-like shells and a plate (the volume case set `shells`), in millimetres as they are
    lib["shell3"] = lambda: shell_mesh(size_mm / 2, 3.0)
    lib["shell5"] = lambda: shell_mesh(size_mm / 2, 5.0)
    lib["plate3"] = lambda: tilted_plate(3.0)
    return lib


def shell_mesh(radius: float, wall: float, level: int = 5) -> Mesh:
    """A closed spherical shell: the outer sphere (outward) and the inner one (faces reversed, so
    that the normals point into the cavity), icospheres of `level`, `wall` mm apart."""
    import trimesh

    o = trimesh.creation.icosphere(level)
    V, F = np.asarray(o.vertices, dtype=np.float64), np.asarray(o.faces, dtype=np.int64)
    return Mesh(np.concatenate([V * radius, V * (radius - wall)]), np.concatenate([F, F[:, ::-1] + len(V)]))


def tilted_plate(thickness: float, side: float = 44.0, tilt_deg: float = 30.0) -> Mesh:
    """A plate of side x side x thickness mm (a bone plate), edges rounded by Taubin smoothing of
    its box subdivided to edges of 1 mm, tilted by tilt_deg about x (across the slices)."""
    import trimesh

    b = trimesh.creation.box(extents=[side, side, thickness])
    v, f = trimesh.remesh.subdivide_to_size(b.vertices, b.faces, max_edge=1.0)
    m = trimesh.Trimesh(v, f)
    for _ in range(3):
        trimesh.smoothing.filter_taubin(m, iterations=10)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.radians(tilt_deg), [1, 0, 0]))
    return Mesh(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))


def capsule_mesh() -> Mesh:
    """A capsule (cylinder of radius 8, 30 long, round ends) along z, its faces subdivided to
    edges of at most 1 mm (the exact distances need no long thin faces)."""
    import trimesh

    m = trimesh.creation.capsule(height=30, radius=8, count=[64, 64])
    v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=1.0)
    return Mesh(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64))


def sliver_torus(nu: int = 400, nv: int = 12) -> Mesh:
    """A torus (radii 10 and 3) cut `nu` times around and `nv` times across its tube: faces
    about 12 times longer than wide, as CAD exports of round parts have."""
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    w = 10.0 + 3.0 * np.cos(v)
    V = np.stack([w * np.cos(u), w * np.sin(u), 3.0 * np.sin(v)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return Mesh(V.astype(np.float64), F.astype(np.int64))


def helix_tube() -> Mesh:
    """A tube of radius 3 around three turns of a helix (radius 12, pitch 13.8), flat ends."""
    t = np.linspace(0, 6 * np.pi, 500)
    P = np.stack([12 * np.cos(t), 12 * np.sin(t), 2.2 * t], 1)
    return tube_mesh(P, 3.0, n_v=20, closed=False)


def ellipsoid_mesh() -> Mesh:
    """An icosphere (level 5) scaled to axes 1 : 0.7 : 0.45."""
    import trimesh

    m = trimesh.creation.icosphere(5)
    return Mesh(np.asarray(m.vertices, dtype=np.float64) * [1.0, 0.7, 0.45], np.asarray(m.faces, dtype=np.int64))


def cut_mesh(mesh: Mesh, keep) -> Mesh:
    """The faces of `mesh` whose centroid passes `keep` (an (n, 3) -> bool mask), vertices
    compacted: an open surface."""
    c = mesh.V[mesh.F].mean(axis=1)
    F = mesh.F[keep(c)]
    used = np.unique(F)
    index = -np.ones(len(mesh.V), dtype=np.int64)
    index[used] = np.arange(len(used))
    return Mesh(mesh.V[used], index[F])


def terrain(n=90) -> Mesh:
    """A height field z = f(x, y) over 50 x 50 mm (one open border)."""
    x, y = np.meshgrid(np.linspace(-25, 25, n), np.linspace(-25, 25, n), indexing="ij")
    z = 4 * np.sin(x / 6) * np.cos(y / 7) + 2 * np.exp(-((x - 8) ** 2 + (y + 5) ** 2) / 40)
    V = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)])
    return Mesh(V, F.astype(np.int64))


def open_tube(n_v=24) -> Mesh:
    """A bent tube of radius 4 mm without end caps (two open borders)."""
    t = np.linspace(0, np.pi, 300)
    P = np.stack([20 * np.cos(t), 20 * np.sin(t), 5 * np.sin(2 * t)], 1)
    m = tube_mesh(P, 4.0, n_v=n_v, closed=False)
    return Mesh(m.V[:-2], m.F[: -2 * n_v])


def open_mesh_library(size_mm=50.0) -> dict:
    """name -> callable returning an open mesh (with a border) scaled to ~size_mm: pyvista's
    airplane (a CAD model of seven open parts) and open surfaces made by cutting or in code."""
    import trimesh

    def ico(level):
        m = trimesh.creation.icosphere(level)
        return Mesh(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))

    return {
        "airplane": lambda: normalize_mesh(load_mesh(SHARED / "meshes/pyvista/airplane.ply"), size_mm),
        "hemisphere": lambda: cut_mesh(normalize_mesh(ico(5), size_mm), lambda c: c[:, 2] > 0),
        "gyri_cut": lambda: cut_mesh(normalize_mesh(gyri(seed=5), size_mm), lambda c: c[:, 2] > -5),
        "metaballs_cut": lambda: cut_mesh(normalize_mesh(metaballs(seed=7), size_mm), lambda c: c[:, 0] < 3),
        "terrain": lambda: normalize_mesh(terrain(), size_mm),
        "tube_open": lambda: normalize_mesh(open_tube(), size_mm),
    }


# --------------------------------------------------------------------------------------------
# one volume through medsurf and the peers
# --------------------------------------------------------------------------------------------


def _bool(v):
    return v if isinstance(v, bool) else str(v).strip().lower() in ("1", "true", "yes", "on")


def threshold_options(ms: Medsurf, pipeline, sets) -> dict:
    """The pipeline's threshold stage parameters with the --set overrides applied."""
    names = ms.pipeline_stage_names(pipeline)
    name = names["threshold"][0]
    p = ms.threshold_params(pipeline)
    for k, v in sets.items():
        stage, _, key = k.partition(".")
        if stage == name:
            p[key] = v
    return {
        "lower": float(p["lower"]),
        "upper": float(p["upper"]) if p.get("upper") is not None else None,
        "largest_component": _bool(p.get("largest_component", False)),
        "fill_holes": _bool(p.get("fill_holes", False)),
    }


def first_pass_pipeline(pipeline, dest) -> Path | None:
    """A copy of the pipeline (in the scratch dir) that stops after its first denoise pass: its
    output is the first pass's surface (render stages dropped). None when the pipeline has fewer
    than two denoise passes."""
    doc = yaml.safe_load(Path(pipeline).read_text())
    kinds = [next(iter(st)) for st in doc["stages"]]
    if kinds.count("denoise") < 2:
        return None
    first = kinds.index("denoise")
    stages = [st for i, st in enumerate(doc["stages"]) if kinds[i] not in ("denoise", "render") or i == first]
    doc["stages"] = stages
    doc["name"] = doc.get("name", "p") + "_first_pass"
    base = Path(pipeline).parent
    for key in ("input", "output"):
        if key in doc:
            doc[key] = str((base / doc[key]).resolve())
    Path(dest).write_text(yaml.safe_dump(doc, sort_keys=False))
    return Path(dest)


@dataclass
class CaseSurfaces:
    mc: Mesh
    methods: dict  # label -> Mesh (all but 'surface nets' share the MC connectivity)
    run: PipelineRun
    first_pass_run: PipelineRun | None
    first_pass_name: str | None
    mask_voxels: int
    notes: list
    seconds: dict


def make_surfaces(ms: Medsurf, volume, pipeline, sets, work: Path, first_pass=True, nets=True, taubin=True, sinc_passbands=(SLICER_PASSBAND,)) -> CaseSurfaces:
    """Runs the pipeline on the volume, writes the same marching-cubes surface with
    `medsurf extract` (same threshold options), and smooths that surface with the peers."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    notes, secs = [], {}
    run = ms.run_pipeline(pipeline, volume, work / "medsurf.ply", work / "medsurf.report.json", sets, work)
    secs["medsurf pipeline"] = run.seconds
    if run.output is None:
        raise RuntimeError(f"medsurf run failed (exit {run.rc}): {run.report.get('error') or run.stderr[-500:]}")
    thr = threshold_options(ms, pipeline, sets)
    ms.extract(volume, work / "mc.ply", thr["lower"], thr["largest_component"], thr["fill_holes"], upper=thr["upper"])
    mc = load_mesh(work / "mc.ply")
    rep_mc = run.stage("marching_cubes") or {}
    if rep_mc.get("faces") != len(mc.F):
        notes.append(f"extract MC faces {len(mc.F)} != report marching_cubes faces {rep_mc.get('faces')}")
    methods = {}
    out = load_mesh(run.output)
    if out.F.shape != mc.F.shape or not np.array_equal(out.F, mc.F):
        notes.append("pipeline output does not share the extract MC connectivity (flipped-vs-MC not comparable)")
        out.meta["same_connectivity"] = False
    methods["medsurf"] = out
    fp_run, fp_name = None, None
    if first_pass:
        fp = first_pass_pipeline(pipeline, work / "first_pass.yaml")
        if fp is not None:
            fp_run = ms.run_pipeline(fp, volume, work / "medsurf_first.ply", work / "medsurf_first.report.json", sets, work)
            fp_name = ms.pipeline_stage_names(fp)["denoise"][0]
            if fp_run.output is not None:
                first = load_mesh(fp_run.output)
                if first.F.shape != mc.F.shape or not np.array_equal(first.F, mc.F):
                    first.meta["same_connectivity"] = False  # an upsampled grid
                methods[f"medsurf {fp_name} pass only"] = first
    for pb in sinc_passbands:
        t = time.perf_counter()
        label = "windowed sinc (Slicer)" if pb == SLICER_PASSBAND and len(sinc_passbands) == 1 else f"windowed sinc pb {pb:g}"
        methods[label] = windowed_sinc(mc, passband=pb)
        secs[label] = time.perf_counter() - t
    if taubin:
        t = time.perf_counter()
        methods["taubin"] = pml_taubin(mc)
        secs["taubin"] = time.perf_counter() - t
    data, affine = load_volume(volume)
    mask = threshold_mask(data, thr["lower"], thr["upper"], thr["largest_component"], thr["fill_holes"])
    seg = (run.stage("threshold") or {}).get("segmentation", {})
    if seg.get("voxels") is not None and seg["voxels"] != int(mask.sum()):
        notes.append(f"python mask {int(mask.sum())} voxels != medsurf segmentation {seg['voxels']} (surface nets input)")
    if nets:
        t = time.perf_counter()
        sn = surface_nets(mask, affine)
        sn.meta["same_connectivity"] = False
        methods["surface nets (VTK)"] = sn
        secs["surface nets (VTK)"] = time.perf_counter() - t
    return CaseSurfaces(mc, methods, run, fp_run, fp_name, int(mask.sum()), notes, secs)


def report_counts(run: PipelineRun | None) -> dict:
    """The medsurf report's own counts: self-intersecting face PAIRS of the MC surface and after
    each denoise pass, and faces flipped by each pass (against that pass's input)."""
    if run is None or not run.report:
        return {}
    out = {"mc_pairs": (run.stage("marching_cubes") or {}).get("self_intersections")}
    for s in run.stages("denoise"):
        out[s["name"]] = {"pairs": s.get("self_intersections"), "flipped": s.get("flipped_faces"),
                          "rel_vol_mc": s.get("relative_to_marching_cubes")}
    vc = run.report.get("volume_check")
    out["volume_check_passed"] = (vc or {}).get("passed") if isinstance(vc, dict) else None
    return out


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------


def fmt(v, nd=2):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, float):
        if not np.isfinite(v):
            return "nan"
        return f"{v:.{nd}f}"
    return str(v)


def markdown_table(rows, columns) -> str:
    """rows: list of dicts; columns: list of (header, key, digits)."""
    head = "| " + " | ".join(h for h, _, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(fmt(r.get(k), nd) for _, k, nd in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])


class NumpyJSON(json.JSONEncoder):
    def default(self, o):
        if isinstance(o, np.integer):
            return int(o)
        if isinstance(o, np.floating):
            return float(o)
        if isinstance(o, np.bool_):
            return bool(o)
        if isinstance(o, Path):
            return str(o)
        return super().default(o)


def dump_json(path, obj):
    Path(path).write_text(json.dumps(obj, indent=2, cls=NumpyJSON))
