#!/usr/bin/env python3
"""Accuracy against known truth: medsurf against 3D Slicer's default smoothing (VTK windowed
sinc) and Taubin.

Two modes (both by default):

volume  Closed truth meshes through the acquisition simulator (exact partial-volume box sampling,
        Gaussian blur 0.75 voxel, multiplicative gamma speckle std 0.25, iso 50 = truth) at
        0.5x0.5x2, 1x1x3 and 0.4x0.4x1.6 mm, plus the MNI152 white-matter map averaged over 3
        slices (truth: its 1 mm iso-surface at 127.5). Each volume goes through
        `medsurf run pipelines/ultrasound.yaml`; the same marching-cubes surface (`medsurf
        extract`) is smoothed by windowed sinc (Slicer default: 20 iterations, pass band 0.01)
        and Taubin (PyMeshLab, lambda 0.5, mu -0.53, 10 steps); VTK surface nets on the label
        map is shown for information. Metrics against the truth mesh: MSAE (area-weighted mean
        angle between each face normal and the normal of the truth face nearest to its centroid),
        mean and p95 distance from the vertices to the truth surface (exact closest point: a
        KD-tree on truth face centroids proposes candidates, each refined by the exact
        point-triangle distance, with a certificate that no other face can be closer), volume
        change against the MC surface and the truth, PyMeshLab self-intersecting faces.

noisy   Clean meshes (generated organic shapes and the meshes in /work/shared/data/meshes,
        scaled to 50 mm) with Gaussian noise along the vertex normals, sigma 0.2 and 0.5 mean
        edge lengths (`medsurf noise`), then `medsurf denoise` (default preset) against Taubin
        and windowed sinc (20 iterations, pass band 0.01 and 0.1). Metrics against the clean
        mesh: MSAE with the same connectivity (face i vs face i, area-weighted), medsurf
        compare's own MSAE (nearest face, unweighted, eq. 6-16), mean vertex distance to the
        clean surface.
        The case set `open` has open meshes (a border): pyvista's airplane, a hemisphere, gyri
        and metaballs cut by a plane, a height field, a tube without end caps.

Each table is followed by the ratio medsurf / best peer (windowed sinc or Taubin; lower is better
for medsurf) per row and its mean.

Usage: python3 benches/medical_vs_vtk.py [--mode volume|noisy|both] [--cases all|a,b]
       [--simulator python|cli] [--seed N] [--denoise-args ARGS] [--out-dir DIR] [--medsurf PATH] [--pipeline YAML]
       [--json FILE] [--list]

A noisy case is MESH@SIGMA (noise seed 1, or --seed) or MESH@SIGMA@SEED; any sigma > 0 can be
named (--list shows the meshes at the two default levels).

--simulator cli makes the mesh volumes with `medsurf phantom --from-mesh` (the same model in
Rust, its own grid placement and random stream) instead of eval/common.py's simulator.
"""

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval import cases as C  # noqa: E402
from eval.common import (  # noqa: E402
    use_medsurf,
    DEFAULT_MEDSURF,
    DEFAULT_SCRATCH,
    Medsurf,
    Mesh,
    SurfaceQuery,
    distance_to_surface,
    dump_json,
    load_mesh,
    log,
    make_surfaces,
    markdown_table,
    mesh_library,
    coarse_mesh_library,
    scanned_mesh_library,
    open_mesh_library,
    msae_same_connectivity_deg,
    msae_to_truth_deg,
    normalize_mesh,
    pml_self_intersecting_faces_many,
    pml_taubin,
    save_mesh,
    signed_volume,
    windowed_sinc,
)

SPACINGS = {"0.5x0.5x2": (0.5, 0.5, 2.0), "1x1x3": (1.0, 1.0, 3.0), "0.4x0.4x1.6": (0.4, 0.4, 1.6)}
VOLUME_SHAPES = ["metaballs", "torusknot"]
# open meshes (a border) for the noisy mode only: the case set `open`
OPEN_SHAPES = ["airplane", "hemisphere", "gyri_cut", "metaballs_cut", "terrain", "tube_open"]
ALL_SHAPES = C.MESH_SHAPES + ["metaballs2", "gyri", "mni_cortex"]


MNI_BLOCKS = {"a": ((25, 105), (90, 170), (80, 140)), "b": ((90, 170), (40, 120), (60, 120)),
              "c": ((50, 130), (120, 200), (40, 100))}
MNI_THICK_VARIANTS = {
    f"mni_wm_thick@{b}{'xyz'[axis]}{k}": {"block": blk, "axis": axis, "k": k}
    for b, blk in MNI_BLOCKS.items() for axis in range(3) for k in (2, 3, 4)
    if (b, axis, k) != ("a", 2, 3)  # that one is mni_wm_thick
}


ISO_SPACINGS = {"1x1x1": (1.0, 1.0, 1.0), "2x2x2": (2.0, 2.0, 2.0)}
CLEAN_ISO_SHAPES = ["metaballs", "torusknot", "gyri", "mni_cortex", "fandisk"]
CHECK_SHAPES = ["capsule", "helix", "ellipsoid"]
# thin bone-like structures (case set `shells`): shells of 3 and 5 mm walls, a tilted 3 mm plate
SHELL_SHAPES = ["shell3", "shell5", "plate3"]


def volume_case_factories():
    f = {}
    for s in ALL_SHAPES:
        for sp_name, sp in SPACINGS.items():
            f[f"{s}@{sp_name}"] = lambda work, s=s, sp=sp, **sim: C.case_from_mesh(work, s, spacing=sp, **sim)
    f["mni_wm_thick"] = lambda work, **sim: C.case_mni_wm_thick(work)
    # More thick-slice MRI (not in the default list): other slice axes and thicknesses, other blocks.
    for name, kw in MNI_THICK_VARIANTS.items():
        f[name] = lambda work, name=name, kw=kw, **sim: C.case_mni_wm_thick(work, name=name, **kw)
    # Clean isotropic images: the white-matter map averaged to 2 and 3 mm, and the mesh phantoms
    # without speckle at 1 and 2 mm (the case set `clean-iso`).
    for b, blk in MNI_BLOCKS.items():
        for k in (2, 3):
            f[f"mni_wm_iso@{b}{k}"] = lambda work, b=b, blk=blk, k=k, **sim: C.case_mni_wm_iso(
                work, block=blk, k=k, name=f"mni_wm_iso_{b}{k}")
    # The check of 2026-12-24 (case set `check`): shapes not used for tuning, speckle draw 5.
    for s in CHECK_SHAPES + SHELL_SHAPES:
        for sp_name, sp in SPACINGS.items():
            f[f"{s}@{sp_name}@5"] = lambda work, s=s, sp=sp, **sim: C.case_from_mesh(work, s, spacing=sp, seed=5, **sim)
    for s in CLEAN_ISO_SHAPES:
        for sp_name, sp in ISO_SPACINGS.items():
            f[f"{s}@{sp_name}@clean"] = lambda work, s=s, sp=sp, **sim: C.case_from_mesh(
                work, s, spacing=sp, speckle_std=0.0, **sim)
    return f


VOLUME_CASES = volume_case_factories()
# the default list is cut to stay under ~5 minutes on 2 cores; every other case runs by name
VOLUME_DEFAULT = [f"{s}@{sp}" for s in VOLUME_SHAPES for sp in SPACINGS] + ["fandisk@0.5x0.5x2", "mni_wm_thick"]
VOLUME_SETS = {
    "mri-thick": ["mni_wm_thick"] + list(MNI_THICK_VARIANTS),
    "clean-iso": [f"mni_wm_iso@{b}{k}" for b in MNI_BLOCKS for k in (2, 3)]
    + [f"{s}@{sp}@clean" for s in CLEAN_ISO_SHAPES for sp in ISO_SPACINGS],
    "check": [f"{s}@{sp}@5" for s in CHECK_SHAPES for sp in SPACINGS],
    "shells": [f"{s}@{sp}@5" for s in SHELL_SHAPES for sp in SPACINGS],
}

NOISY_MESHES = {
    **{s: (lambda s=s: mesh_library()[s]()) for s in ALL_SHAPES},
    **{s: (lambda s=s: open_mesh_library()[s]()) for s in OPEN_SHAPES},
    "sphere": lambda: normalize_mesh(load_mesh("/work/shared/data/meshes/pyvista/sphere.ply"), 50.0),
    **{s: (lambda s=s: mesh_library()[s]()) for s in ("capsule", "sliver_torus")},
    **{s: (lambda s=s: coarse_mesh_library()[s]()) for s in coarse_mesh_library()},
    **{s: (lambda s=s: scanned_mesh_library()[s]()) for s in scanned_mesh_library()},
}
COARSE_MESHES = tuple(coarse_mesh_library())
SCANNED_MESHES = tuple(scanned_mesh_library())
NOISY_SIGMAS = (0.2, 0.5)
NOISY_DEFAULT = [f"{m}@{s:g}" for m in ["metaballs", "torusknot", "sharpsphere", "fandisk", "sphere"] for s in NOISY_SIGMAS]
SLIVER_MESHES = ("capsule", "sliver_torus")
NOT_IN_SETS_AB = OPEN_SHAPES + list(SLIVER_MESHES) + list(COARSE_MESHES) + list(SCANNED_MESHES)
NOISY_CASES = [f"{m}@{s:g}" for m in NOISY_MESHES if m not in NOT_IN_SETS_AB for s in NOISY_SIGMAS]
# the case sets of docs/results.md: set A = every mesh at 0.2 and 0.5 with seed 1 (22 cases), set B =
# every mesh at 0.2, 0.35 and 0.5 with seeds 2 and 3 (66 cases, other draws and a level between)
NOISY_SETS = {
    "set-a": NOISY_CASES,
    "set-b": [f"{m}@{s}@{seed}" for seed in (2, 3) for m in NOISY_MESHES
              if m not in NOT_IN_SETS_AB for s in ("0.2", "0.35", "0.5")],
    # meshes of long thin faces, whose own normals noise tips over: the capsule (its cylinder's
    # faces 30 times longer than wide), a torus of slivers and the airplane's coarse CAD parts
    "slivers": [f"{m}@{s}@5" for m in ("capsule", "sliver_torus", "airplane") for s in ("0.2", "0.35", "0.5")],
    "open": [f"{m}@{s}@{seed}" for seed in (5, 6) for m in OPEN_SHAPES for s in ("0.2", "0.35", "0.5")],
    # organic detail a mesh barely resolves: coarse and decimated meshes (docs/results.md)
    "coarse": [f"{m}@{s}@8" for m in COARSE_MESHES for s in ("0.2", "0.35", "0.5")],
    # real organic meshes made by others (PyMeshLab's sample meshes), never used for tuning
    "scanned": [f"{m}@{s}@{seed}" for seed in (9, 10) for m in SCANNED_MESHES for s in ("0.2", "0.35", "0.5")],
}

# the two classes of docs/results.md's summaries of the noisy cases
ORGANIC_MESHES = ("metaballs", "metaballs2", "gyri", "mni_cortex", "sphere", "torusknot",
                  "hemisphere", "gyri_cut", "metaballs_cut", "terrain", "tube_open", *COARSE_MESHES,
                  *SCANNED_MESHES)
PEERS_VOLUME = ("windowed sinc (Slicer)", "taubin")
PEERS_NOISY = ("taubin", "windowed sinc pb 0.01", "windowed sinc pb 0.1")


def restrict(mesh: Mesh, roi):
    """(mesh with only the faces whose centroid is in roi, vertices in roi)."""
    if roi is None:
        return mesh, mesh.V
    lo, hi = roi
    c = mesh.V[mesh.F].mean(axis=1)
    keep = np.all((c >= lo) & (c <= hi), axis=1)
    vk = np.all((mesh.V >= lo) & (mesh.V <= hi), axis=1)
    return Mesh(mesh.V, mesh.F[keep]), mesh.V[vk]


def volume_mode(ms, names, out, simulator="python", pipeline=None):
    rows, infos = [], []
    for n in names:
        log(f"== volume {n}")
        t0 = time.perf_counter()
        try:
            case = VOLUME_CASES[n](out / "volumes", simulator=simulator, medsurf=ms)
            cs = make_surfaces(ms, case.volume, Path(pipeline) if pipeline else case.pipeline, case.sets, out / n.replace("@", "_"), first_pass=False)
        except Exception as e:
            log(f"case {n} failed: {e}")
            infos.append({"case": n, "error": str(e)})
            continue
        q = SurfaceQuery(case.truth)
        vt = signed_volume(case.truth.V, case.truth.F)
        vmc = signed_volume(cs.mc.V, cs.mc.F)
        meshes = {"marching cubes (raw)": cs.mc, **cs.methods}
        si = dict(zip(meshes, pml_self_intersecting_faces_many(list(meshes.values()))))
        for label, mesh in meshes.items():
            sub, pts = restrict(mesh, case.roi)
            d = distance_to_surface(pts, q)
            v = signed_volume(mesh.V, mesh.F)
            rows.append({
                "case": n, "method": label, "faces": len(mesh.F),
                "msae_deg": msae_to_truth_deg(sub, q), "dist_mean": d["mean"], "dist_p95": d["p95"],
                "dv_mc_pct": 100 * (v - vmc) / vmc, "dv_truth_pct": 100 * (v - vt) / vt,
                "si_faces": si[label],
            })
        infos.append({"case": n, "description": case.description, "notes": cs.notes, "medsurf_seconds": cs.run.seconds,
                      "volume_check_passed": (cs.run.report.get("volume_check") or {}).get("passed"),
                      "roi": [list(map(float, r)) for r in case.roi] if case.roi is not None else None,
                      "seconds": time.perf_counter() - t0})
        log(f"   {infos[-1]['seconds']:.1f} s")
    return rows, infos


def parse_noisy_case(name, default_seed=1):
    """MESH@SIGMA[@SEED] -> (mesh, sigma, seed), or None if it is not a noisy case."""
    parts = name.split("@")
    if len(parts) not in (2, 3) or parts[0] not in NOISY_MESHES:
        return None
    try:
        sigma = float(parts[1])
        seed = int(parts[2]) if len(parts) == 3 else default_seed
    except ValueError:
        return None
    if not (sigma > 0 and seed >= 0):
        return None
    return parts[0], parts[1], seed


def noisy_mode(ms, names, out, seed=1, denoise_args=()):
    rows, infos = [], []
    work = out / "noisy"
    work.mkdir(parents=True, exist_ok=True)
    for n in names:
        mname, sigma, s = parse_noisy_case(n, seed)
        # a case with its own seed keeps its name; the default seed is named only if it is not 1
        if len(n.split("@")) == 2 and s != 1:
            n = f"{n}@{s}"
        log(f"== noisy {n}")
        t0 = time.perf_counter()
        clean = NOISY_MESHES[mname]()
        tag = n.replace("@", "_s")
        clean_p = save_mesh(work / f"{mname}_clean.ply", clean)
        noisy_p = ms.noise(clean_p, work / f"{tag}_noisy.ply", sigma, seed=s)
        noisy = load_mesh(noisy_p)
        results = {"noisy (input)": (noisy, 0.0, noisy_p)}
        p, dt = ms.denoise(noisy_p, work / f"{tag}_medsurf.ply", *denoise_args)
        results["medsurf"] = (load_mesh(p), dt, p)
        t = time.perf_counter()
        results["taubin"] = (pml_taubin(noisy), time.perf_counter() - t, None)
        for pb in (0.01, 0.1):
            t = time.perf_counter()
            results[f"windowed sinc pb {pb:g}"] = (windowed_sinc(noisy, iterations=20, passband=pb), time.perf_counter() - t, None)
        q = SurfaceQuery(clean)
        si = dict(zip(results, pml_self_intersecting_faces_many([m for m, _, _ in results.values()])))
        for label, (mesh, secs, path) in results.items():
            if path is None:
                path = save_mesh(work / f"{tag}_{label.replace(' ', '_')}.ply", mesh)
            cmp = ms.compare(path, clean_p)
            rows.append({
                "case": n, "method": label,
                "msae_deg": msae_same_connectivity_deg(mesh, clean),
                "msae_compare_deg": cmp["msae_deg"],
                "dist_mean": distance_to_surface(mesh.V, q)["mean"],
                "dist_compare": cmp["mean_vertex_distance"],
                "si_faces": si[label],
                "seconds": secs,
            })
        infos.append({"case": n, "faces": len(clean.F), "seconds": time.perf_counter() - t0})
        log(f"   {infos[-1]['seconds']:.1f} s")
    return rows, infos


def ratios(rows, peers, keys):
    """Per case: medsurf's value, the best peer's value and name, and the ratio, per key."""
    out = []
    for case in dict.fromkeys(r["case"] for r in rows):
        rs = {r["method"]: r for r in rows if r["case"] == case}
        if "medsurf" not in rs:
            continue
        o = {"case": case}
        for k in keys:
            cand = [(rs[p][k], p) for p in peers if p in rs]
            best, name = min(cand)
            o[f"{k}_medsurf"] = rs["medsurf"][k]
            o[f"{k}_best"] = best
            o[f"{k}_best_name"] = name
            o[f"{k}_ratio"] = rs["medsurf"][k] / best if best > 0 else float("nan")
        out.append(o)
    if out:
        o = {"case": "**mean ratio**"}
        for k in keys:
            o[f"{k}_ratio"] = float(np.mean([r[f"{k}_ratio"] for r in out]))
        out.append(o)
    return out


def ratio_columns(keys, labels):
    cols = [("case", "case", 0)]
    for k, lab in zip(keys, labels):
        cols += [(f"{lab} medsurf", f"{k}_medsurf", 3), (f"{lab} best peer", f"{k}_best", 3),
                 ("peer", f"{k}_best_name", 0), (f"ratio", f"{k}_ratio", 2)]
    return cols


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=["volume", "noisy", "both"], default="both")
    ap.add_argument("--cases", default="all",
                    help="comma-separated case names (volume: SHAPE@SPACING or mni_wm_thick; noisy: MESH@SIGMA[@SEED], "
                         "or the sets set-a, set-b of docs/results.md), or 'all' (the default list of each mode); "
                         "see --list")
    ap.add_argument("--out-dir", default=str(DEFAULT_SCRATCH / "medical"))
    ap.add_argument("--medsurf", default=str(DEFAULT_MEDSURF))
    ap.add_argument("--simulator", choices=["python", "cli"], default="python",
                    help="acquisition simulator of the mesh volume cases: eval/common.py's simulate_acquisition "
                         "(default) or `medsurf phantom --from-mesh`")
    ap.add_argument("--seed", type=int, default=1,
                    help="noise seed of the noisy cases that do not name one (MESH@SIGMA@SEED does; default 1)")
    ap.add_argument("--denoise-args", default="",
                    help="extra arguments of `medsurf denoise` in the noisy mode, one string, e.g. "
                         "'--param sigma_s=0.5' (for experiments; the tables use none)")
    ap.add_argument("--pipeline", help="volume mode: run every case through this pipeline instead of its own "
                    "(pipelines/ultrasound.yaml for all but none), e.g. pipelines/mri_brain.yaml")
    ap.add_argument("--json", help="also write all rows as JSON")
    ap.add_argument("--list", action="store_true", help="list every known case (default ones marked *) and exit")
    a = ap.parse_args()
    use_medsurf(a.medsurf)
    if a.list:
        print("volume cases:", ", ".join(c + ("*" if c in VOLUME_DEFAULT else "") for c in VOLUME_CASES))
        print("noisy cases:", ", ".join(c + ("*" if c in NOISY_DEFAULT else "") for c in NOISY_CASES))
        print("volume case sets:", ", ".join(f"{k} ({len(v)} cases)" for k, v in VOLUME_SETS.items()))
        print("noisy case sets:", ", ".join(f"{k} ({len(v)} cases)" for k, v in NOISY_SETS.items()))
        return
    if a.cases == "all":
        vol_names = VOLUME_DEFAULT if a.mode in ("volume", "both") else []
        noisy_names = NOISY_DEFAULT if a.mode in ("noisy", "both") else []
    else:
        names = [c.strip() for c in a.cases.split(",") if c.strip()]
        names = [n for c in names for n in {**NOISY_SETS, **VOLUME_SETS}.get(c, [c])]
        vol_names = [c for c in names if c in VOLUME_CASES and a.mode != "noisy"]
        noisy_names = [c for c in names if parse_noisy_case(c) and a.mode != "volume"]
        unknown = [c for c in names if c not in VOLUME_CASES and not parse_noisy_case(c)]
        if unknown:
            sys.exit(f"unknown case(s) {unknown}; see --list")
    out = Path(a.out_dir)
    (out / "volumes").mkdir(parents=True, exist_ok=True)
    ms = Medsurf(a.medsurf)
    fp0 = ms.fingerprint()
    print(f"medsurf binary: {ms.path} ({fp0['version']}, built {fp0['mtime']}, sha256 {fp0['sha256_16']})")
    print(f"acquisition simulator: {a.simulator}")
    if a.denoise_args:
        print(f"extra denoise arguments (noisy mode): {a.denoise_args}")
    print()
    result = {"medsurf": str(ms.path), "denoise_args": a.denoise_args}
    t_all = time.perf_counter()
    if vol_names:
        t = time.perf_counter()
        rows, infos = volume_mode(ms, vol_names, out, a.simulator, a.pipeline)
        print("## volume mode: against the truth surface\n")
        print(markdown_table(rows, [
            ("case", "case", 0), ("method", "method", 0), ("faces", "faces", 0), ("MSAE deg", "msae_deg", 2),
            ("dist mean mm", "dist_mean", 3), ("dist p95 mm", "dist_p95", 3), ("dV vs MC %", "dv_mc_pct", 2),
            ("dV vs truth %", "dv_truth_pct", 2), ("SI faces (PyMeshLab)", "si_faces", 0)]))
        keys = ("msae_deg", "dist_mean")
        rt = ratios(rows, PEERS_VOLUME, keys)
        print("\nmedsurf / best of (windowed sinc (Slicer), taubin):\n")
        print(markdown_table(rt, ratio_columns(keys, ("MSAE deg", "dist mean mm"))))
        print()
        for i in infos:
            if i.get("error"):
                print(f"- **{i['case']}**: FAILED: {i['error']}")
            else:
                vc = i["volume_check_passed"]
                print(f"- **{i['case']}**: {i['description']}; medsurf {i['medsurf_seconds']:.1f} s; volume check "
                      f"{'passed' if vc else 'FAILED (set to warn)' if vc is not None else '-'}"
                      + (f"; {'; '.join(i['notes'])}" if i["notes"] else "")
                      + ("; metrics inside the ROI only" if i.get("roi") else ""))
        dt = time.perf_counter() - t
        print(f"\nvolume mode: {dt:.0f} s\n")
        result["volume"] = {"rows": rows, "ratios": rt, "cases": infos, "seconds": dt}
    if noisy_names:
        t = time.perf_counter()
        rows, infos = noisy_mode(ms, noisy_names, out, a.seed, shlex.split(a.denoise_args))
        print("## noisy mode: against the clean mesh\n")
        print(markdown_table(rows, [
            ("case (mesh@sigma)", "case", 0), ("method", "method", 0), ("MSAE deg (face i)", "msae_deg", 2),
            ("MSAE deg (medsurf compare)", "msae_compare_deg", 2), ("dist mean mm", "dist_mean", 4),
            ("dist (medsurf compare)", "dist_compare", 4), ("SI faces (PyMeshLab)", "si_faces", 0), ("seconds", "seconds", 2)]))
        keys = ("msae_deg", "dist_mean")
        rt = ratios(rows, PEERS_NOISY, keys)
        print("\nmedsurf / best of (taubin, windowed sinc pb 0.01, pb 0.1):\n")
        print(markdown_table(rt, ratio_columns(keys, ("MSAE deg", "dist mean mm"))))
        print()
        for label, pick in (("organic", True), ("CAD", False)):
            sel = [r["msae_deg_ratio"] for r in rt
                   if not r["case"].startswith("**") and (r["case"].split("@")[0] in ORGANIC_MESHES) == pick]
            if sel:
                print(f"- MSAE ratio, {label} ({len(sel)} cases): mean {np.mean(sel):.3f}, worst {max(sel):.3f}")
        dt = time.perf_counter() - t
        print(f"\nnoisy mode: {dt:.0f} s")
        result["noisy"] = {"rows": rows, "ratios": rt, "cases": infos, "seconds": dt}
    fp1 = ms.fingerprint()
    result["binary"] = [fp0, fp1]
    if fp1 != fp0:
        print(f"\nWARNING: the medsurf binary changed during the run ({fp0} -> {fp1}); rows mix two builds")
    result["seconds"] = time.perf_counter() - t_all
    print(f"\ntotal {result['seconds']:.0f} s")
    if a.json:
        dump_json(a.json, result)


if __name__ == "__main__":
    main()
