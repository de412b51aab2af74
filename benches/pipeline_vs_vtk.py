#!/usr/bin/env python3
"""The whole mri_brain pipeline against a VTK/Slicer-style pipeline, same volume, same run.

What it measures: wall time and peak memory (max RSS of the child process) of
  1. `medsurf run pipelines/mri_brain.yaml` (the release binary of this tree, or --medsurf), and
  2. the usual VTK recipe that 3D Slicer's segmentation export uses: threshold at the same level,
     vtkDiscreteFlyingEdges3D / vtkFlyingEdges3D, then vtkWindowedSincPolyDataFilter
     (20 iterations, pass band 0.1, non-manifold smoothing on, normalised coordinates),
     run in a child Python process.
Each is run RUNS times; the median is printed, with the machine.

Usage: pip install vtk nibabel; python3 benches/pipeline_vs_vtk.py [--runs 3] [--medsurf BIN]
(without --medsurf, `cargo build --release` runs first, so the timed binary is the tree's own)
"""

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MNI = os.path.join(ROOT, "samples", "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")
BIN = os.path.join(ROOT, "target", "release", "medsurf")

VTK_CHILD = r"""
import sys, nibabel as nib, numpy as np, vtk
from vtk.util import numpy_support
img = nib.load(sys.argv[1]); a = np.asarray(img.dataobj, dtype=np.float32)
mask = (a >= 20).astype(np.uint8)
imd = vtk.vtkImageData(); imd.SetDimensions(*mask.shape)
imd.GetPointData().SetScalars(numpy_support.numpy_to_vtk(mask.ravel(order="F"), deep=True))
fe = vtk.vtkFlyingEdges3D(); fe.SetInputData(imd); fe.SetValue(0, 0.5); fe.ComputeNormalsOff()
ws = vtk.vtkWindowedSincPolyDataFilter(); ws.SetInputConnection(fe.GetOutputPort())
ws.SetNumberOfIterations(20); ws.SetPassBand(0.1); ws.NonManifoldSmoothingOn(); ws.NormalizeCoordinatesOn()
ws.BoundarySmoothingOff(); ws.FeatureEdgeSmoothingOff()
ws.Update()
print(ws.GetOutput().GetNumberOfCells())
"""


def timed(cmd):
    """Wall seconds and peak RSS (MiB) of one child process, via GNU time's %M."""
    t = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-f", "%M"] + cmd, check=True, capture_output=True, text=True)
    return time.perf_counter() - t, int(p.stderr.strip().splitlines()[-1]) / 1024.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--medsurf", help="the medsurf binary to time (default: build this tree's)")
    args = ap.parse_args()
    binary = args.medsurf or BIN
    if not args.medsurf:
        subprocess.run(["cargo", "build", "--release"], cwd=ROOT, check=True)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.processor())
    print(f"machine: {cpu}, {os.cpu_count()} cores")
    pipeline = os.path.join(ROOT, "pipelines", "mri_brain.yaml")
    ours = [timed([binary, "-q", "run", pipeline]) for _ in range(args.runs)]
    theirs = [timed([sys.executable, "-c", VTK_CHILD, MNI]) for _ in range(args.runs)]
    ow, vw = (statistics.median(w for w, _ in r) for r in (ours, theirs))
    om, vm = (max(m for _, m in r) for r in (ours, theirs))
    print(f"medsurf run mri_brain.yaml: {ow:6.2f} s wall (median of {args.runs}), peak {om:.0f} MiB")
    print(f"VTK flying edges + sinc:    {vw:6.2f} s wall (median of {args.runs}), peak {vm:.0f} MiB")
    print(f"ratio medsurf / VTK:        {ow / vw:.2f}")


if __name__ == "__main__":
    main()
