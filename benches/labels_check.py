#!/usr/bin/env python3
"""Checks a label-mode run (issue 15) from its PLY files and JSON report, independently of medsurf.

Input: the folder of `label_<N>.ply` files written by
  medsurf run pipelines/labels.yaml --input LABELS --output DIR/label_{label}.ply
(or `medsurf extract LABELS --labels all -o DIR --smooth --report R`), and that run's report.

What it measures, from the PLY files alone (numpy, exact coordinates):
  * per label: closed and manifold (every edge used by exactly two faces, consistently
    oriented), enclosed volume;
  * interfaces: every triangle, as its three vertex positions, is found in at most two labels,
    and where in two, with opposite orientation (a shared interface); "near misses" are pairs of
    vertices of different labels closer than 1e-6 of the mean edge length without being the same
    point; the triangles found in one label only (the surfaces towards the background) form a
    closed, consistently oriented surface whose volume is the sum of the labels' volumes (so no
    part of an interface is triangulated differently by the two sides);
and, from the report: each label's voxel volume, its volume after marching and after every
denoise stage, self-intersections (medsurf's exact count), seconds per stage, peak memory.

With `--single-mc LABELS --medsurf BIN`, every label further than 2 % from its voxel volume after
marching is also extracted alone (`medsurf extract LABELS --label N`, binary marching cubes) to
check the issue's bound for thin labels: no further from the voxel volume than that.

Usage: python3 benches/labels_check.py DIR [--report DIR/label.report.json] [--json OUT]
       [--single-mc LABELS.nii.gz --medsurf target/release/medsurf]
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def read_ply(path):
    """Vertices (n x 3 float64) and faces (m x 3 int64) of a PLY (binary little endian or ascii,
    double or float vertices, uchar/int face lists of triangles)."""
    data = path.read_bytes()
    end = data.index(b"end_header") + len(b"end_header")
    end += 1 if data[end:end + 1] == b"\n" else 2
    header = data[:end].decode("ascii").splitlines()
    fmt = header[1].split()[1]
    nv = nf = 0
    vprops = []
    elem = None
    for line in header:
        w = line.split()
        if w[:1] == ["element"]:
            elem = w[1]
            if elem == "vertex":
                nv = int(w[2])
            elif elem == "face":
                nf = int(w[2])
        elif w[:1] == ["property"] and elem == "vertex":
            vprops.append(w[1])
    if fmt == "ascii":
        rows = data[end:].decode("ascii").split("\n")
        v = np.array([r.split()[:3] for r in rows[:nv]], dtype=np.float64)
        f = np.array([r.split()[1:4] for r in rows[nv:nv + nf]], dtype=np.int64)
        return v, f
    if fmt != "binary_little_endian":
        sys.exit(f"{path}: PLY format {fmt} is not read by this script")
    vt = {"double": "<f8", "float": "<f4", "float64": "<f8", "float32": "<f4"}[vprops[0]]
    vdt = np.dtype([(f"p{i}", vt) for i in range(len(vprops))])
    v = np.frombuffer(data, dtype=vdt, count=nv, offset=end)
    v = np.stack([v["p0"], v["p1"], v["p2"]], axis=1).astype(np.float64)
    fdt = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    f = np.frombuffer(data, dtype=fdt, count=nf, offset=end + nv * vdt.itemsize)
    if not np.all(f["n"] == 3):
        sys.exit(f"{path}: not a triangle mesh")
    return v, f["i"].astype(np.int64)


def volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def closed_manifold(f):
    """Every directed edge once and its reverse once: closed, manifold along edges, oriented."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    rkey = e[:, 1] * (int(e.max()) + 1) + e[:, 0]
    u, cnt = np.unique(key, return_counts=True)
    if np.any(cnt != 1):
        return False
    return bool(np.all(np.isin(rkey, u, assume_unique=False)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--report", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--single-mc", type=Path, help="the label map, to compare thin labels")
    ap.add_argument("--medsurf", default="target/release/medsurf")
    a = ap.parse_args()
    files = sorted(a.dir.glob("label_*.ply"), key=lambda p: int(p.stem.split("_")[1]))
    if not files:
        sys.exit(f"no label_<N>.ply in {a.dir}")
    # Global vertex ids by exact coordinates.
    meshes = {}
    for p in files:
        meshes[int(p.stem.split("_")[1])] = read_ply(p)
    allv = np.concatenate([m[0] for m in meshes.values()])
    uniq, inv = np.unique(allv, axis=0, return_inverse=True)
    inv = inv.ravel()
    out = {"labels": {}, "files": len(files)}
    tri_keys = []
    off = 0
    edge_len = []
    for lab, (v, f) in meshes.items():
        g = inv[off:off + len(v)][f]
        off += len(v)
        out["labels"][lab] = {
            "faces": int(len(f)),
            "closed_manifold": closed_manifold(f),
            "volume_mm3": volume(v, f),
        }
        edge_len.append(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean())
        # Canonical key of a triangle: rotate so the smallest id comes first (orientation kept).
        r = np.argmin(g, axis=1)
        idx = (np.arange(3)[None, :] + r[:, None]) % 3
        gc = np.take_along_axis(g, idx, axis=1)
        tri_keys.append(np.column_stack([gc, np.full(len(gc), lab)]))
    t = np.concatenate(tri_keys)
    # Unoriented key: sorted ids; orientation sign: whether the rotated triple is increasing.
    s = np.sort(t[:, :3], axis=1)
    orient = (t[:, 1] < t[:, 2]).astype(np.int64)
    _, tid, tcount = np.unique(s, axis=0, return_inverse=True, return_counts=True)
    tid = tid.ravel()
    per = tcount[tid]
    shared = per == 2
    # Where a triangle is in two labels: opposite orientations, different labels.
    order = np.argsort(tid[shared], kind="stable")
    pairs = np.nonzero(shared)[0][order].reshape(-1, 2)
    opposite = bool(np.all(orient[pairs[:, 0]] != orient[pairs[:, 1]]))
    distinct = bool(np.all(t[pairs[:, 0], 3] != t[pairs[:, 1], 3]))
    once = np.nonzero(per == 1)[0]
    outer = t[once, :3]
    out["interfaces"] = {
        "triangles_in_more_than_two_labels": int(np.sum(per > 2)),
        "shared_triangles": int(len(pairs)),
        "shared_with_opposite_orientation": opposite and distinct,
        "background_triangles": int(len(once)),
        "background_surface_closed_manifold": closed_manifold(outer),
        "background_surface_volume_mm3": volume(uniq, outer),
        "sum_of_label_volumes_mm3": sum(x["volume_mm3"] for x in out["labels"].values()),
    }
    # Near misses: distinct points closer than 1e-6 of the mean edge length.
    tol = 1e-6 * float(np.mean(edge_len))
    try:
        from scipy.spatial import cKDTree

        near = cKDTree(uniq).query_pairs(tol)
        out["interfaces"]["near_miss_vertex_pairs"] = len(near)
    except ImportError:
        out["interfaces"]["near_miss_vertex_pairs"] = None
    iface = out["interfaces"]
    iface["volumes_agree"] = bool(
        abs(iface["background_surface_volume_mm3"] - iface["sum_of_label_volumes_mm3"])
        <= 1e-9 * abs(iface["sum_of_label_volumes_mm3"]) + 1e-9
    )

    rep_path = a.report or a.dir / "label.report.json"
    if rep_path.exists():
        rep = json.loads(rep_path.read_text())
        summarise_report(rep, out)
        if a.single_mc:
            single_mc(rep, a.single_mc, a.medsurf, out)
    print_summary(out)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))


def summarise_report(rep, out):
    """Per label and stage: volume change against the voxels (marching) and against marching
    (denoise stages), self-intersections; stage seconds and peak memory."""
    stages = [s for s in rep["stages"] if "labels" in s]
    march = {x["label"]: x for x in stages[0]["labels"]}
    out["stages"] = []
    for s in stages:
        rows = {x["label"]: x for x in s["labels"]}
        dv_vox = [r["volume_change"] for r in rows.values()]
        dv_mc = [
            r["mesh_volume_mm3"] / march[k]["mesh_volume_mm3"] - 1.0 for k, r in rows.items()
        ]
        out["stages"].append(
            {
                "stage": s["name"],
                "seconds": s["seconds"],
                "labels": len(rows),
                "closed_manifold": sum(r["closed"] and r["manifold"] for r in rows.values()),
                "self_intersections": sum(r["self_intersections"] for r in rows.values()),
                "max_abs_change_vs_voxels": max(abs(x) for x in dv_vox),
                "within_2pct_of_voxels": sum(abs(x) <= 0.02 for x in dv_vox),
                "max_abs_change_vs_marching": max(abs(x) for x in dv_mc),
            }
        )
    out["total_seconds"] = rep.get("total_seconds")
    out["peak_memory_mib"] = rep.get("peak_memory_mib")
    out["status"] = rep.get("status")


def single_mc(rep, volume, medsurf, out):
    """Labels beyond 2 % of their voxel volume after marching: the single-label marching cubes'
    change, and whether the label surface is no further off."""
    march = next(s for s in rep["stages"] if "labels" in s)["labels"]
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for x in march:
            if abs(x["volume_change"]) <= 0.02:
                continue
            r = Path(d) / "r.json"
            cmd = [medsurf, "extract", str(volume), "--label", str(x["label"]), "-o",
                   str(Path(d) / "m.ply"), "--report", str(r)]
            subprocess.run(cmd, check=True, capture_output=True)
            j = json.loads(r.read_text())
            single = j["mesh_volume_mm3"] / j["segmented_volume_mm3"] - 1.0
            rows.append({"label": x["label"], "voxels": x["voxels"],
                         "labels_change": x["volume_change"], "single_mc_change": single,
                         "no_further": abs(x["volume_change"]) <= abs(single) + 1e-12})
    out["thin_labels"] = rows


def print_summary(out):
    labs = out["labels"]
    print(f"{out['files']} label files; closed + manifold (from the PLYs): "
          f"{sum(x['closed_manifold'] for x in labs.values())} / {len(labs)}; "
          f"faces {sum(x['faces'] for x in labs.values())}")
    i = out["interfaces"]
    print(f"shared triangles {i['shared_triangles']} (opposite orientation, different labels: "
          f"{i['shared_with_opposite_orientation']}), background triangles "
          f"{i['background_triangles']}, in >2 labels {i['triangles_in_more_than_two_labels']}, "
          f"near-miss vertex pairs {i['near_miss_vertex_pairs']}")
    print(f"background surface closed + manifold {i['background_surface_closed_manifold']}, "
          f"volume {i['background_surface_volume_mm3']:.3f} vs sum of labels "
          f"{i['sum_of_label_volumes_mm3']:.3f} mm^3 (agree: {i['volumes_agree']})")
    for s in out.get("stages", []):
        print(f"{s['stage']:>16}: {s['seconds']:7.1f} s, closed+manifold {s['closed_manifold']}/"
              f"{s['labels']}, self-intersections {s['self_intersections']}, "
              f"max |dV| vs voxels {100 * s['max_abs_change_vs_voxels']:.2f} % "
              f"({s['within_2pct_of_voxels']} within 2 %), vs marching "
              f"{100 * s['max_abs_change_vs_marching']:.3f} %")
    if "thin_labels" in out:
        t = out["thin_labels"]
        worse = [r for r in t if not r["no_further"]]
        print(f"labels beyond 2 % of their voxel volume after marching: {len(t)}; no further off "
              f"than single-label marching cubes: {len(t) - len(worse)}")
        for r in worse:
            print(f"  label {r['label']} ({r['voxels']} voxels): {100 * r['labels_change']:+.2f} % "
                  f"vs single MC {100 * r['single_mc_change']:+.2f} %")
    if "total_seconds" in out:
        print(f"total {out['total_seconds']:.1f} s, peak {out['peak_memory_mib']:.0f} MiB, "
              f"status {out['status']}")


if __name__ == "__main__":
    main()
