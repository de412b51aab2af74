#!/usr/bin/env python3
"""Folds and volume on thin and speckled data: medsurf's pipeline against what a 3D Slicer user
gets, on the SAME marching-cubes surface.

For each case (a volume, a threshold, a bundled pipeline) this runs `medsurf run PIPELINE` (the
full recipe, and a copy stopped after its first denoise pass, to see which pass folds), writes the
pipeline's marching-cubes surface with `medsurf extract` (same threshold options; the face count is
checked against the report), and smooths that surface with
  * VTK windowed sinc exactly as Slicer's default closed-surface smoothing (smoothing factor 0.5:
    20 iterations, pass band 0.01, boundary/feature-edge smoothing off, non-manifold smoothing
    on, normalised coordinates),
  * PyMeshLab Taubin (lambda 0.5, mu -0.53, 10 steps),
and builds VTK surface nets (default smoothing) from the same label map. Every surface is then
measured with PyMeshLab (self-intersecting faces, topology) and numpy (flipped faces against the
MC surface, volume change, mean dihedral angle); the medsurf report's own counts are printed next
to PyMeshLab's.

Usage: python3 benches/folds_vs_vtk.py [--cases all|a,b,...] [--out-dir /tmp/medsurf_eval/folds]
       [--medsurf target/release/medsurf] [--json FILE] [--list]
See benches/eval/README.md for the columns.
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval import cases as C  # noqa: E402
from eval.common import (  # noqa: E402
    DEFAULT_MEDSURF,
    DEFAULT_SCRATCH,
    Medsurf,
    dump_json,
    fmt,
    log,
    make_surfaces,
    markdown_table,
    pml_self_intersecting_faces_many,
    report_counts,
    surface_metrics,
)

CASES = {
    "us_phantom": C.case_us_phantom,
    "aniso_head": C.case_aniso_head,
    "spine_us": C.case_spine_us,
    "ct_shell": C.case_ct_shell,
    "us_wires": C.case_us_wires,
    **{f"us_{s}": (lambda work, s=s: C.case_from_mesh(work, s)) for s in C.MESH_SHAPES},
}
DEFAULT = list(CASES)

COLUMNS = [
    ("case", "case", 0),
    ("method", "method", 0),
    ("faces", "faces", 0),
    ("SI faces (PyMeshLab)", "pml_self_intersecting_faces", 0),
    ("SI pairs (medsurf report)", "report_pairs", 0),
    ("flipped vs MC", "flipped_vs_mc", 0),
    ("flipped per pass (report)", "report_flipped", 0),
    ("volume mm3", "volume_mm3", 0),
    ("dV vs MC %", "volume_change_pct", 2),
    ("closed", "closed", 0),
    ("manifold", "manifold", 0),
    ("comps", "components", 0),
    ("mean dihedral deg", "mean_dihedral_deg", 2),
]


def evaluate(ms, case, work):
    t0 = time.perf_counter()
    cs = make_surfaces(ms, case.volume, case.pipeline, case.sets, work)
    rc = report_counts(cs.run)
    passes = [s["name"] for s in cs.run.stages("denoise")]
    rows = []
    base = {"case": case.name}
    meshes = {"marching cubes (raw)": cs.mc, **cs.methods}
    si = dict(zip(meshes, pml_self_intersecting_faces_many(list(meshes.values()))))
    r = {**base, "method": "marching cubes (raw)", **surface_metrics(cs.mc, cs.mc, True, si["marching cubes (raw)"]),
         "report_pairs": rc.get("mc_pairs")}
    rows.append(r)
    for label, mesh in cs.methods.items():
        same = mesh.meta.get("same_connectivity", True)
        r = {**base, "method": label, **surface_metrics(mesh, cs.mc, same, si[label])}
        if label == "medsurf":
            r["report_pairs"] = rc.get(passes[-1], {}).get("pairs") if passes else None
            r["report_flipped"] = " + ".join(fmt(rc[p]["flipped"]) for p in passes) if passes else None
            r["volume_check_passed"] = rc.get("volume_check_passed")
        elif label.startswith("medsurf ") and cs.first_pass_name:
            p = rc.get(cs.first_pass_name, {})
            r["report_pairs"] = p.get("pairs")
            r["report_flipped"] = fmt(p.get("flipped"))
            fp = report_counts(cs.first_pass_run).get(cs.first_pass_name, {})
            if fp.get("pairs") != p.get("pairs"):
                cs.notes.append(f"first-pass-only run reports {fp.get('pairs')} pairs, the full run's {cs.first_pass_name} pass {p.get('pairs')}")
        rows.append(r)
    info = {
        "case": case.name,
        "description": case.description,
        "volume": str(case.volume),
        "pipeline": str(case.pipeline),
        "sets": case.sets,
        "mask_voxels_python": cs.mask_voxels,
        "medsurf_report_counts": rc,
        "medsurf_seconds": cs.run.seconds,
        "medsurf_exit_code": cs.run.rc,
        "notes": cs.notes,
        "seconds": time.perf_counter() - t0,
    }
    return rows, info


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="all", help="comma-separated case names, or 'all' (default)")
    ap.add_argument("--out-dir", default=str(DEFAULT_SCRATCH / "folds"))
    ap.add_argument("--medsurf", default=str(DEFAULT_MEDSURF))
    ap.add_argument("--json", help="also write rows and per-case info as JSON")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    a = ap.parse_args()
    if a.list:
        print("\n".join(CASES))
        return
    names = DEFAULT if a.cases == "all" else [c.strip() for c in a.cases.split(",") if c.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        sys.exit(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    out = Path(a.out_dir)
    (out / "volumes").mkdir(parents=True, exist_ok=True)
    ms = Medsurf(a.medsurf)
    fp0 = ms.fingerprint()
    print(f"medsurf binary: {ms.path} ({fp0['version']}, built {fp0['mtime']}, sha256 {fp0['sha256_16']})\n")
    t_all = time.perf_counter()
    rows, infos = [], []
    for n in names:
        log(f"== {n}")
        try:
            case = CASES[n](out / "volumes")
            r, info = evaluate(ms, case, out / n)
        except Exception as e:  # one broken case must not hide the others
            log(f"case {n} failed: {e}")
            infos.append({"case": n, "error": str(e)})
            continue
        rows += r
        infos.append(info)
        log(f"   {info['seconds']:.1f} s")
    total = time.perf_counter() - t_all
    print(markdown_table(rows, COLUMNS))
    print()
    for i in infos:
        if i.get("error"):
            print(f"- **{i['case']}**: FAILED: {i['error']}")
            continue
        rc = i["medsurf_report_counts"]
        vc = rc.get("volume_check_passed")
        extra = "; ".join(i["notes"]) if i["notes"] else "extract MC = report MC faces"
        print(f"- **{i['case']}**: {i['description']}; medsurf {i['medsurf_seconds']:.1f} s, "
              f"volume check {'passed' if vc else 'FAILED (set to warn)' if vc is not None else '-'}; {extra}")
    fp1 = ms.fingerprint()
    if fp1 != fp0:
        print(f"\nWARNING: the medsurf binary changed during the run ({fp0} -> {fp1}); rows mix two builds")
    print(f"\ntotal {total:.0f} s")
    if a.json:
        dump_json(a.json, {"rows": rows, "cases": infos, "seconds": total, "medsurf": str(ms.path), "binary": [fp0, fp1]})


if __name__ == "__main__":
    main()
