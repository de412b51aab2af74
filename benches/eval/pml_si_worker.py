"""Counts PyMeshLab's self-intersecting faces of ONE mesh (an .npz with V and F) and prints the
count. Run as a fresh process per mesh: in one long-lived process PyMeshLab's
compute_selection_by_self_intersections_per_face was seen to return different counts for the
same mesh depending on what the process had filtered before (54 vs 83 faces on one surface), so
common.py isolates every call."""

import sys

import numpy as np
import pymeshlab

d = np.load(sys.argv[1])
ms = pymeshlab.MeshSet()
ms.add_mesh(pymeshlab.Mesh(vertex_matrix=d["V"].astype(np.float64), face_matrix=d["F"].astype(np.int32)))
ms.compute_selection_by_self_intersections_per_face()
print(int(ms.current_mesh().selected_face_number()))
