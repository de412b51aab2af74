"""Type stubs of the native module ``medsurf._medsurf`` (re-exported by ``medsurf``)."""

import os
from collections.abc import Mapping, Sequence
from typing import Any, Literal, final

import numpy as np
import numpy.typing as npt

__all__ = ["LoadedVolume", "MedsurfError", "__version__", "denoise", "extract", "load_volume", "run"]
__version__: str

_Path = str | os.PathLike[str]

class MedsurfError(Exception):
    """An error of medsurf: unreadable or invalid input, invalid parameters, a failed run.

    The message is the command-line tool's: it names the file, field or YAML line. When
    :func:`run` fails, ``report`` holds the run report (a dict), as written to the report file.
    """

    report: dict[str, Any]

@final
class LoadedVolume:
    """A volume read by :func:`load_volume`."""

    @property
    def data(self) -> npt.NDArray[np.float32]:
        """The scaled intensities, shape (nx, ny, nz), indexed ``[i, j, k]`` (Fortran order)."""
    @property
    def affine(self) -> npt.NDArray[np.float64]:
        """4 x 4 voxel index -> world (RAS millimetres) affine, as nibabel's ``img.affine``."""
    @property
    def format(self) -> Literal["nifti1", "nifti2", "metaimage", "nrrd", "dicom"]: ...
    @property
    def affine_source(self) -> str:
        """Which header fields gave the affine (e.g. ``sform``)."""
    @property
    def warnings(self) -> list[str]:
        """What the reader warned about (no orientation, non-finite voxels, ...)."""
    @property
    def header(self) -> dict[str, Any]:
        """The header summary: version, dims, pixdim, datatype, sform/qform codes, ..."""

def load_volume(
    path: _Path,
    *,
    xform: Literal["auto", "sform", "qform"] = "auto",
    frame: int = 0,
    series: str | None = None,
) -> LoadedVolume:
    """Reads a NIfTI-1/2, MetaImage, NRRD file or a DICOM series (a folder, or one file in it).

    ``xform`` picks the NIfTI affine (``auto``: sform, else qform, else pixdim); ``frame`` the
    volume of a 4D image; ``series`` the SeriesInstanceUID of a folder holding several.
    Raises :class:`MedsurfError` naming the file when it cannot be read.
    """

def extract(
    data: npt.ArrayLike,
    affine: npt.ArrayLike,
    *,
    lower: float | None = None,
    upper: float | None = None,
    label: float | None = None,
    otsu: bool = False,
    largest_component: bool = False,
    fill_holes: bool = False,
    surface: Literal["mask", "scalar"] = "mask",
    space: Literal["ras", "lps"] = "ras",
    upsample: Literal["none", "auto"] | tuple[int, int, int] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Segments a volume and extracts its closed, outward surface, as ``medsurf extract``.

    ``data``: a 3D array indexed ``[i, j, k]`` (any memory order; converted to float32).
    ``affine``: 4 x 4, voxel index -> world millimetres (RAS), last row (0, 0, 0, 1).
    Foreground: ``value >= lower`` (and ``<= upper``), one integer ``label``, or Otsu's
    threshold; exactly one of ``lower``, ``label``, ``otsu``. ``surface="scalar"`` places
    the vertices at the iso-value ``lower`` (sub-voxel). ``space="lps"`` negates x and y.
    ``upsample``: ``"auto"`` extracts thick slices of an image that is not speckled on a
    near-isotropic grid (cubic B-spline interpolation of the coarse axes), three factors per
    voxel axis always, ``None`` / ``"none"`` never (as ``medsurf extract --upsample``).
    Returns ``(vertices (n, 3) float64 mm, faces (m, 3) int64)``, counter-clockwise seen from
    outside. Raises :class:`MedsurfError` for invalid thresholds or an empty segmentation,
    ``ValueError`` for arrays of the wrong shape. Warns (``UserWarning``) when
    ``largest_component`` discards more voxels than it keeps: the structure may be in pieces;
    and when ``fill_holes`` adds more than half as many voxels as the threshold segmented: the
    structure may be a shell (a skull, a cyst wall) whose cavity was filled.
    """

def denoise(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    preset: str = "auto",
    *,
    threads: int | None = None,
    **params: float | int | bool | str,
) -> tuple[npt.NDArray[np.float64], dict[str, Any]]:
    """Hurtado's adaptive-patch denoising, as ``medsurf denoise``; the faces are unchanged.

    ``preset``: ``auto`` (the default, as in ``medsurf denoise``: the noise pass adapted to
    the noise it measures), ``staircase``, ``noise`` or a thesis preset (``medsurf denoise
    --help``); ``params`` override it with the keys of a pipeline's ``denoise`` stage (``medsurf
    stages``), e.g. ``delta=10, external_iterations=2, volume="off"``; on an open mesh the
    border is denoised too, and ``fix_boundary=True`` holds it instead. ``threads``: worker
    threads (default: all cores; the result is the same for any number).
    Returns ``(vertices (n, 3) float64, report)``; the report is the CLI's ``--report`` JSON.
    """

def run(
    pipeline_path: _Path,
    input: _Path | None = None,
    output: _Path | None = None,
    set: Sequence[str] | Mapping[str, object] | None = None,
    *,
    report: _Path | None = None,
    series: str | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    """Runs a YAML pipeline, as ``medsurf run``, and returns its run report (also written).

    ``input``, ``output``, ``report`` override the file's; ``set`` holds ``STAGE.PARAM=VALUE``
    overrides (``["threshold.lower=40"]`` or ``{"threshold.lower": 40}``). A failed run raises
    :class:`MedsurfError` whose ``report`` attribute is the report.
    """
