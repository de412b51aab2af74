"""Shared helpers: the repository's files, the `medsurf` command to compare with, a PLY reader."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _find_cli() -> Path | None:
    """The `medsurf` binary: $MEDSURF_BIN, else the release build of this checkout."""
    env = os.environ.get("MEDSURF_BIN")
    if env:
        path = Path(env)
        if not path.is_file():
            pytest.fail(f"MEDSURF_BIN={env} is not a file")
        return path
    for target in filter(None, [os.environ.get("CARGO_TARGET_DIR"), str(REPO / "target")]):
        path = Path(target) / "release" / "medsurf"
        if path.is_file():
            return path
    found = shutil.which("medsurf")
    return Path(found) if found else None


class Cli:
    """Runs the `medsurf` command."""

    def __init__(self, path: Path):
        self.path = path

    def __call__(self, *args: object) -> subprocess.CompletedProcess:
        out = subprocess.run(
            [str(self.path), *map(str, args)],
            capture_output=True,
            text=True,
            env={k: v for k, v in os.environ.items() if k != "RUST_LOG"},
        )
        assert out.returncode == 0, f"medsurf {args} failed:\n{out.stderr}"
        return out

    def json(self, *args: object) -> dict:
        return json.loads(self(*args).stdout)


@pytest.fixture(scope="session")
def cli() -> Cli:
    path = _find_cli()
    if path is None:
        pytest.skip("no medsurf binary (set MEDSURF_BIN or run `cargo build --release`)")
    return Cli(path)


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a binary little-endian PLY as medsurf writes it (double x y z,
    uchar-int triangle lists)."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode().splitlines()
    assert "format binary_little_endian 1.0" in header, header
    assert "property double x" in header and "property list uchar int vertex_indices" in header
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    nf = int(next(h for h in header if h.startswith("element face")).split()[2])
    vertices = np.frombuffer(raw, dtype="<f8", count=3 * nv, offset=end).reshape(nv, 3)
    tri = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    faces = np.frombuffer(raw, dtype=tri, count=nf, offset=end + 24 * nv)
    assert (faces["n"] == 3).all()
    assert end + 24 * nv + tri.itemsize * nf == len(raw)
    return vertices, faces["i"].astype(np.int64)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume of a closed, outward mesh (divergence theorem)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
