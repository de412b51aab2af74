#!/usr/bin/env python3
"""`medsurf decimate` against VTK's vtkQuadricDecimation and PyMeshLab's quadric edge collapse.

What it measures, on one closed surface (default: out/brain.ply, the MNI main job's output of
`medsurf run pipelines/mri_brain.yaml`, run first when missing) at one ratio (default 0.1):
  - faces after decimation;
  - symmetric Hausdorff distance and mean distance to the input, in mm, all three results
    measured the same way: PyMeshLab's get_hausdorff_distance (Metro) in both directions,
    sampling vertices and faces; the mean is the average of the two one-sided means;
  - volume change against the input (PyMeshLab's mesh_volume);
  - closed / manifold (PyMeshLab's topological measures) and self-intersecting faces
    (PyMeshLab's compute_selection_by_self_intersections_per_face);
  - wall time of the decimation alone: medsurf's own `seconds` from its report (reading and
    writing excluded), vtkQuadricDecimation.Update() (VolumePreservationOn), and the PyMeshLab
    filter call (preservetopology and preservenormal on, optimal placement).
Runs the three methods in turn RUNS times (medsurf, VTK, PyMeshLab, medsurf, ...: on a shared
machine the load drifts, and turns keep each round's figures comparable) and prints each
method's median time and the median of the per-round ratios medsurf / VTK (the results are
deterministic, so the meshes of the last round are measured). Also prints the load average
before and after, for the record.

--max-error MM passes `--max-error MM` to medsurf (VTK and PyMeshLab have no such bound).
--measure medsurf measures only medsurf's result (the other two are deterministic: their figures
do not change between runs of the same input, and Metro on 1 M faces takes minutes each).

Usage: pip install vtk pymeshlab; python3 benches/decimate_vs_vtk.py [--input M.ply]
       [--ratio 0.1] [--runs 3] [--max-error MM] [--measure all|medsurf]
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import pymeshlab
import vtk

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("MEDSURF_BIN", os.path.join(ROOT, "target", "release", "medsurf"))


def run_medsurf(inp, out, ratio, rpath, max_error=None):
    extra = [] if max_error is None else ["--max-error", str(max_error)]
    subprocess.run([BIN, "-q", "decimate", inp, "-o", out, "--ratio", str(ratio),
                    "--report", rpath] + extra, check=True)
    rep = json.load(open(rpath))
    return rep["seconds"], rep


def read_vtk(inp):
    r = vtk.vtkPLYReader()
    r.SetFileName(inp)
    r.Update()
    return r.GetOutput()


def run_vtk(mesh, out, ratio):
    q = vtk.vtkQuadricDecimation()
    q.SetInputData(mesh)
    q.SetTargetReduction(1.0 - ratio)
    q.VolumePreservationOn()
    t = time.perf_counter()
    q.Update()
    t = time.perf_counter() - t
    w = vtk.vtkPLYWriter()
    w.SetFileName(out)
    w.SetInputData(q.GetOutput())
    w.SetFileTypeToBinary()
    w.Write()
    return t


def run_pymeshlab(inp, out, ratio):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(inp)
    n = ms.current_mesh().face_number()
    t = time.perf_counter()
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(round(n * ratio)), preservetopology=True, preservenormal=True,
        optimalplacement=True)
    t = time.perf_counter() - t
    ms.save_current_mesh(out)
    return t


def measure(inp, result):
    """Faces, distances, volume change, topology and self-intersections, all by PyMeshLab."""
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(inp)
    ms.load_new_mesh(result)
    n_in = ms.mesh(0).vertex_number()
    n_out = ms.mesh(1).vertex_number()
    big = pymeshlab.PercentageValue(50)
    fwd = ms.get_hausdorff_distance(sampledmesh=1, targetmesh=0, samplevert=True, sampleface=True,
                                    samplenum=10 * max(n_in, n_out), maxdist=big)
    bwd = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=True,
                                    samplenum=10 * max(n_in, n_out), maxdist=big)
    ms.set_current_mesh(0)
    v_in = ms.get_geometric_measures()["mesh_volume"]
    ms.set_current_mesh(1)
    geo = ms.get_geometric_measures()
    topo = ms.get_topological_measures()
    ms.compute_selection_by_self_intersections_per_face()
    return {
        "faces": ms.current_mesh().face_number(),
        "hausdorff": max(fwd["max"], bwd["max"]),
        "mean": 0.5 * (fwd["mean"] + bwd["mean"]),
        # PyMeshLab gives no volume for a mesh it does not find watertight.
        "volume_change": (geo["mesh_volume"] - v_in) / v_in if "mesh_volume" in geo else None,
        "closed": topo["boundary_edges"] == 0,
        "manifold": topo["non_two_manifold_edges"] == 0 and topo["non_two_manifold_vertices"] == 0,
        "self_intersecting_faces": ms.current_mesh().selected_face_number(),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--input", default=os.path.join(ROOT, "out", "brain.ply"))
    ap.add_argument("--ratio", type=float, default=0.1)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--max-error", type=float, default=None)
    ap.add_argument("--measure", choices=("all", "medsurf"), default="all")
    args = ap.parse_args()
    if not os.path.exists(BIN):
        subprocess.run(["cargo", "build", "--release"], cwd=ROOT, check=True)
    if not os.path.exists(args.input):
        subprocess.run([BIN, "-q", "run", os.path.join(ROOT, "pipelines", "mri_brain.yaml")],
                       check=True)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                if l.startswith("model name")), platform.processor())
    print(f"machine: {cpu}, {os.cpu_count()} cores; vtk {vtk.vtkVersion.GetVTKVersion()}")
    me = "" if args.max_error is None else f", medsurf with --max-error {args.max_error}"
    print(f"input: {args.input}, ratio {args.ratio}{me}, median of {args.runs} runs")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        ours, v, p = (os.path.join(d, n) for n in ("medsurf.ply", "vtk.ply", "pymeshlab.ply"))
        rpath = os.path.join(d, "report.json")
        mesh = read_vtk(args.input)
        times = {"medsurf": [], "vtk": [], "pymeshlab": []}
        for _ in range(args.runs):
            t, rep = run_medsurf(args.input, ours, args.ratio, rpath, args.max_error)
            times["medsurf"].append(t)
            times["vtk"].append(run_vtk(mesh, v, args.ratio))
            times["pymeshlab"].append(run_pymeshlab(args.input, p, args.ratio))
        print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        ratios = [m / t for m, t in zip(times["medsurf"], times["vtk"])]
        print("times (s): " + "; ".join(f"{k} {' '.join(f'{x:.2f}' for x in ts)}"
                                       for k, ts in times.items()))
        print(f"medsurf / VTK per round: {' '.join(f'{r:.2f}' for r in ratios)}, "
              f"median {statistics.median(ratios):.2f}")
        sys.stdout.flush()
        for name, key, path in (("medsurf decimate", "medsurf", ours),
                                ("vtkQuadricDecimation (volume preservation)", "vtk", v),
                                ("PyMeshLab quadric edge collapse (topology, normals)",
                                 "pymeshlab", p)):
            if args.measure == "medsurf" and key != "medsurf":
                continue
            rows.append((name, statistics.median(times[key]), measure(args.input, path)))
    print("| method | faces | Hausdorff (mm) | mean (mm) | volume change | closed, manifold "
          "| self-intersecting faces | time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, t, m in rows:
        cm = "yes" if m["closed"] and m["manifold"] else \
            f"closed {m['closed']}, manifold {m['manifold']}"
        dv = "n/a" if m["volume_change"] is None else f"{100 * m['volume_change']:+.3f} %"
        print(f"| {name} | {m['faces']} | {m['hausdorff']:.3f} | {m['mean']:.4f} | {dv} | "
              f"{cm} | {m['self_intersecting_faces']} | {t:.2f} |")
    print(f"medsurf's own report: {json.dumps(rep['distance_to_input'])}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
