#!/usr/bin/env python3
"""VTK's vtkFlyingEdges3D vs medsurf's marching cubes on the same volume, in the same run.

What it measures: the iso-surface at LEVEL of the MNI T1 template (or another NIfTI), one thread
for VTK (SMP backend "Sequential"), median of several runs; then medsurf's marching cubes (the
divan bench `marching_cubes`, scalar mode, 1 and 2 threads, median) and prints the ratio
medsurf / VTK. Face counts and enclosed volumes are printed for both, as a sanity check.

Usage: pip install vtk nibabel; python3 benches/vtk_flying_edges.py [VOLUME.nii.gz] [--level 20]
       [--runs 15]. Needs cargo (it runs `cargo bench --bench marching_cubes -- mni_scalar`, which
       always uses the MNI sample; with another VOLUME only the VTK side changes).
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
import time

import nibabel as nib
import numpy as np
import vtk
from vtk.util import numpy_support

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MNI = os.path.join(ROOT, "samples", "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")


def vtk_image(path):
    img = nib.load(path)
    data = np.asarray(img.dataobj, dtype=np.float32)
    im = vtk.vtkImageData()
    im.SetDimensions(*data.shape[:3])
    zooms = img.header.get_zooms()[:3]
    im.SetSpacing(*[float(z) for z in zooms])
    arr = numpy_support.numpy_to_vtk(data.ravel(order="F"), deep=True)
    im.GetPointData().SetScalars(arr)
    return im, data.shape


def run_vtk(im, level, runs):
    vtk.vtkSMPTools.SetBackend("Sequential")
    times, out = [], None
    for _ in range(runs):
        fe = vtk.vtkFlyingEdges3D()
        fe.SetInputData(im)
        fe.SetValue(0, level)
        fe.ComputeNormalsOff()
        fe.ComputeGradientsOff()
        fe.ComputeScalarsOff()
        t0 = time.perf_counter()
        fe.Update()
        times.append((time.perf_counter() - t0) * 1e3)
        out = fe.GetOutput()
    mass = vtk.vtkMassProperties()
    tri = vtk.vtkTriangleFilter()
    tri.SetInputData(out)
    mass.SetInputConnection(tri.GetOutputPort())
    mass.Update()
    return statistics.median(times), min(times), out.GetNumberOfCells(), mass.GetVolume()


def to_ms(value, unit):
    return float(value) * {"ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}[unit]


def run_medsurf():
    """Runs the divan bench and returns {threads: (median_ms, fastest_ms)} of mni_scalar."""
    env = dict(os.environ)
    cmd = ["cargo", "bench", "--bench", "marching_cubes", "--", "mni_scalar"]
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout
    res = {}
    # Lines like "│  ├─ 1         29.18 ms      │ 80.7 ms       │ 39.54 ms      │ ..."
    pat = re.compile(r"[├╰]─ (\d+)\s+([\d.]+) (\S+)\s+│\s+[\d.]+ \S+\s+│\s+([\d.]+) (\S+)")
    for line in out.splitlines():
        m = pat.search(line)
        if m:
            res[int(m.group(1))] = (to_ms(m.group(4), m.group(5)), to_ms(m.group(2), m.group(3)))
    if not res:
        sys.exit("could not parse the divan output:\n" + out)
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("volume", nargs="?", default=MNI)
    ap.add_argument("--level", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=15)
    a = ap.parse_args()
    im, shape = vtk_image(a.volume)
    med, fastest, cells, volume = run_vtk(im, a.level, a.runs)
    print(f"volume {os.path.basename(a.volume)} {shape[:3]} level {a.level}")
    print(f"VTK {vtk.vtkVersion.GetVTKVersion()} vtkFlyingEdges3D, 1 thread: median {med:.1f} ms, "
          f"fastest {fastest:.1f} ms ({a.runs} runs), {cells} triangles, volume {volume:.0f} mm^3")
    ours = run_medsurf()
    for threads, (m, f) in sorted(ours.items()):
        print(f"medsurf marching_cubes_scalar, {threads} thread(s): median {m:.1f} ms, "
              f"fastest {f:.1f} ms; ratio medsurf/VTK median {m / med:.2f}, fastest {f / fastest:.2f}")


if __name__ == "__main__":
    main()
