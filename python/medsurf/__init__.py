"""medsurf: medical image volumes to clean, watertight surface meshes, numpy in, numpy out.

The functions are bindings of the medsurf Rust library, the engine of the ``medsurf`` command:

- :func:`load_volume` reads NIfTI-1/2, MetaImage, NRRD or a DICOM series;
- :func:`extract` thresholds a volume and runs marching cubes (as ``medsurf extract``);
- :func:`denoise` runs Hurtado's adaptive-patch denoising (as ``medsurf denoise``);
- :func:`run` runs a YAML pipeline (as ``medsurf run``).

Errors raise :class:`MedsurfError` with the command's message; arrays of the wrong shape raise
``ValueError``. The GIL is released while the library works.
"""

from ._medsurf import (
    LoadedVolume,
    MedsurfError,
    __version__,
    denoise,
    extract,
    load_volume,
    run,
)

__all__ = [
    "LoadedVolume",
    "MedsurfError",
    "__version__",
    "denoise",
    "extract",
    "load_volume",
    "run",
]
