"""Volume cases of the evaluation scripts: each builds (seeded) a NIfTI volume in the scratch
directory and says which bundled pipeline and threshold it goes through, and, when known, the
truth surface. Generated volumes never go into the repository."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import nibabel as nib
import numpy as np
import scipy.ndimage as ndi

from .common import (
    PIPELINES,
    ROOT,
    SHARED,
    Mesh,
    affine_for,
    flip_if_inward,
    grid_for,
    inside_fraction_fn,
    inside_fraction_mesh,
    merge_meshes,
    mesh_library,
    save_mesh,
    simulate_acquisition,
    speckle,
    tube_mesh,
    write_nifti,
)


@dataclass
class VolumeCase:
    name: str
    description: str
    volume: Path
    pipeline: Path
    sets: dict = field(default_factory=dict)  # medsurf --set overrides
    truth: Mesh | None = None
    # metrics only for result elements inside this world box (lo, hi), e.g. away from the
    # faces of a cut-out sub-block where the surfaces are capped
    roi: tuple | None = None


# ---- a) - c): files on disk --------------------------------------------------------------


def case_us_phantom(work: Path) -> VolumeCase:
    return VolumeCase("us_phantom", "bundled ellipsoid phantom, 0.5x0.5x2 mm, speckle", ROOT / "samples/us_phantom.nii.gz",
                      PIPELINES / "ultrasound.yaml", {"threshold.lower": 50})


def case_aniso_head(work: Path) -> VolumeCase:
    return VolumeCase("aniso_head", "real head MRI, 4x4x5 mm, oblique LPS-stored (dipy aniso_vox)",
                      ROOT / "tests/data/volumes/aniso_vox.nii.gz", PIPELINES / "ultrasound.yaml", {"threshold.lower": 300})


def case_spine_us(work: Path) -> VolumeCase:
    """PLUS' freehand 3D ultrasound of a spine phantom (.mha, 0.5 mm iso), converted to NIfTI by
    SimpleITK (which writes the LPS -> RAS flip into the NIfTI header)."""
    import SimpleITK as sitk

    out = work / "spine_us.nii.gz"
    if not out.exists():
        sitk.WriteImage(sitk.ReadImage(str(SHARED / "volumes/plus/SpinePhantomFreehandReconstructed.mha")), str(out))
    return VolumeCase("spine_us", "real freehand 3D US (PLUS spine phantom), 0.5 mm iso, .mha -> NIfTI", out,
                      PIPELINES / "ultrasound.yaml", {"threshold.lower": 128})


# ---- d) CT-like thin bone at 3 mm slices ---------------------------------------------------


def case_ct_shell(work: Path, seed=1) -> VolumeCase:
    """A hollow ellipsoid (wall 1.3 mm) pierced by three rods (radius 1 mm), like a vertebral
    body's cortical shell and trabecular struts, partial-volume sampled (4x4x4 sub-points) at
    1 x 1 x 3 mm; bone 700 HU, soft tissue 40 HU, Gaussian noise 20 HU."""
    spacing = (1.0, 1.0, 3.0)
    ax = np.array([26.0, 19.0, 32.0])
    wall = 1.3
    rods = [  # (point, direction, radius, half length)
        (np.zeros(3), np.array([1.0, 0.2, 0.1]), 1.0, 34.0),
        (np.array([0.0, 4.0, 6.0]), np.array([0.1, 1.0, 0.3]), 1.0, 28.0),
        (np.array([5.0, -3.0, 0.0]), np.array([0.2, 0.3, 1.0]), 1.0, 40.0),
    ]

    def fn(X, Y, Z):
        r_out = (X / ax[0]) ** 2 + (Y / ax[1]) ** 2 + (Z / ax[2]) ** 2
        a_in = ax - wall
        r_in = (X / a_in[0]) ** 2 + (Y / a_in[1]) ** 2 + (Z / a_in[2]) ** 2
        ins = (r_out <= 1.0) & (r_in > 1.0)
        for p, d, r, hl in rods:
            d = d / np.linalg.norm(d)
            dx, dy, dz = X - p[0], Y - p[1], Z - p[2]
            t = dx * d[0] + dy * d[1] + dz * d[2]
            perp2 = dx**2 + dy**2 + dz**2 - t**2
            ins |= (perp2 <= r * r) & (np.abs(t) <= hl)
        return ins

    shape, origin = grid_for(-ax - 10, ax + 10, spacing, 0.0)
    frac = inside_fraction_fn(fn, spacing, origin, shape, sub=4)
    rng = np.random.default_rng(seed)
    data = 40.0 + 660.0 * frac + rng.normal(0.0, 20.0, size=frac.shape)
    out = write_nifti(work / "ct_shell.nii.gz", data, affine_for(spacing, origin))
    return VolumeCase("ct_shell", "CT-like hollow shell (wall 1.3 mm) + 3 rods (r 1 mm), 1x1x3 mm, HU, noise 20",
                      out, PIPELINES / "mri_brain.yaml", {"threshold.lower": 200})


# ---- e) thin wires in ultrasound -------------------------------------------------------------


def wire_meshes(radius=0.55) -> Mesh:
    t = np.linspace(0.0, 1.0, 160)
    lines = [
        np.stack([-18 + 36 * t, -10 + 6 * t, -8 + 10 * t], 1),  # oblique straight wire
        np.stack([6 * np.cos(4 * np.pi * t) + 4, 6 * np.sin(4 * np.pi * t) + 6, -16 + 32 * t], 1),  # helix
        np.stack([-16 + 32 * t, 14 + 3 * np.sin(3 * np.pi * t), 3 * np.cos(2 * np.pi * t)], 1),  # in-plane wave
        np.stack([-14 + 0 * t, -14 + 28 * t, 8 + 4 * t], 1),  # nearly horizontal wire (across slices)
    ]
    return merge_meshes([tube_mesh(P, radius, n_v=12) for P in lines])


def case_us_wires(work: Path, seed=2) -> VolumeCase:
    """Four thin tubes (radius 0.55 mm, about one in-plane voxel) at 0.5 x 0.5 x 2 mm: bright
    reflectors (200) on speckled tissue (20), partial-volume sampled, blur 0.75 voxel,
    multiplicative gamma speckle std 0.3; largest_component off, so speckle islands stay."""
    spacing = (0.5, 0.5, 2.0)
    wires = wire_meshes()
    shape, origin = grid_for(wires.V.min(0), wires.V.max(0), spacing, 4.0)
    frac = inside_fraction_mesh(wires, spacing, origin, shape, sub=4)
    data = 20.0 + 180.0 * frac
    data = ndi.gaussian_filter(data, 0.75)
    data = speckle(data, 0.3, np.random.default_rng(seed))
    out = write_nifti(work / "us_wires.nii.gz", data, affine_for(spacing, origin))
    return VolumeCase("us_wires", "4 thin wires (r 0.55 mm) in speckle, 0.5x0.5x2 mm, all components", out,
                      PIPELINES / "ultrasound.yaml", {"threshold.lower": 50, "threshold.largest_component": "false"})


# ---- f) ultrasound-like volumes of closed meshes --------------------------------------------

MESH_SHAPES = ["nut", "block", "sharpsphere", "twelve", "fandisk", "metaballs", "torusknot"]


def case_from_mesh(work: Path, shape: str, spacing=(0.5, 0.5, 2.0), seed=3, size_mm=50.0, blur_vox=0.75, speckle_std=0.25,
                   simulator="python", medsurf=None) -> VolumeCase:
    """simulator: "python" (simulate_acquisition) or "cli" (`medsurf phantom --from-mesh`, needs
    `medsurf`, a common.Medsurf)."""
    truth = mesh_library(size_mm)[shape]()
    sp = "x".join(f"{s:g}" for s in spacing)
    name = f"us_{shape}" if tuple(spacing) == (0.5, 0.5, 2.0) else f"us_{shape}@{sp}"
    stem = name.replace("@", "_")
    if simulator == "cli":
        if medsurf is None:
            raise ValueError("simulator 'cli' needs the medsurf binary")
        mesh_p = save_mesh(work / f"{stem}_truth.ply", truth)
        out = medsurf.phantom_from_mesh(mesh_p, work / f"{stem}_cli.nii.gz", spacing, seed, blur_vox=blur_vox,
                                        speckle_std=speckle_std)
    elif simulator == "python":
        acq = simulate_acquisition(truth, spacing, seed=seed, blur_vox=blur_vox, speckle_std=speckle_std)
        out = write_nifti(work / f"{stem}.nii.gz", acq.data, acq.affine)
    else:
        raise ValueError(f"unknown simulator {simulator!r}; expected python or cli")
    return VolumeCase(name, f"{shape} ({size_mm:g} mm) simulated US ({simulator}), {sp} mm, blur {blur_vox} vox, speckle {speckle_std}",
                      out, PIPELINES / "ultrasound.yaml", {"threshold.lower": 50}, truth=truth)


# ---- MNI white matter, thick slices -----------------------------------------------------------


def case_mni_wm_iso(work: Path, block=((25, 105), (90, 170), (80, 140)), k=3, level=127.5, margin_mm=4.0,
                    name="mni_wm_iso") -> VolumeCase:
    """A sub-block of the MNI152 white-matter map (1 mm) averaged over k x k x k voxels: a clean,
    isotropic k mm image of real anatomy. Truth, ROI and pipeline as case_mni_wm_thick."""
    img = nib.load(str(SHARED / "volumes/nilearn/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz"))
    a = np.asarray(img.dataobj, dtype=np.float32)
    (x0, x1), (y0, y1), (z0, z1) = block
    sub = a[x0:x1, y0:y1, z0:z1]
    A = img.affine.copy()
    A[:3, 3] = A[:3, :3] @ np.array([x0, y0, z0]) + A[:3, 3]
    n = [d // k for d in sub.shape]
    avg = sub[: n[0] * k, : n[1] * k, : n[2] * k].reshape(n[0], k, n[1], k, n[2], k).mean(axis=(1, 3, 5))
    S = np.eye(4)
    for i in range(3):
        S[i, i], S[i, 3] = float(k), (k - 1) / 2.0
    out = write_nifti(work / f"{name}.nii.gz", np.ascontiguousarray(avg), A @ S)
    from skimage.measure import marching_cubes
    v, f, _, _ = marching_cubes(np.pad(sub, 1), level)
    v = (v - 1.0) @ A[:3, :3].T + A[:3, 3]
    truth = flip_if_inward(Mesh(v.astype(np.float64), f.astype(np.int64)))
    lo = A[:3, 3] + margin_mm
    hi = A[:3, :3] @ (np.array(sub.shape) - 1.0) + A[:3, 3] - margin_mm
    return VolumeCase(name, f"MNI152 WM {sub.shape[0]}x{sub.shape[1]}x{sub.shape[2]} block {block}, averaged to {k} mm isotropic, iso {level}",
                      out, PIPELINES / "ultrasound.yaml", {"threshold.lower": level}, truth=truth, roi=(lo, hi))


def case_mni_wm_thick(work: Path, block=((25, 105), (90, 170), (80, 140)), level=127.5, margin_mm=4.0,
                      axis=2, k=3, name="mni_wm_thick") -> VolumeCase:
    """A sub-block of the MNI152 white-matter map (1 mm; by default 80x80x60), made thick-slice
    by averaging each k consecutive slices along `axis` (by default 3 along z: 1 x 1 x 3 mm).
    Truth: skimage marching cubes at 127.5 of the original 1 mm block (zero-padded so it
    closes), in world mm. Both surfaces are capped where white matter meets the block's faces,
    so metrics only count result elements more than margin_mm inside the block."""
    from skimage.measure import marching_cubes

    img = nib.load(str(SHARED / "volumes/nilearn/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz"))
    a = np.asarray(img.dataobj, dtype=np.float32)
    (x0, x1), (y0, y1), (z0, z1) = block
    sub = a[x0:x1, y0:y1, z0:z1]
    A = img.affine.copy()
    A[:3, 3] = A[:3, :3] @ np.array([x0, y0, z0]) + A[:3, 3]  # voxel (0,0,0) of the block
    moved = np.moveaxis(sub, axis, -1)
    nk = moved.shape[-1] // k
    thick = moved[..., : k * nk].reshape(moved.shape[:-1] + (nk, k)).mean(axis=-1)
    thick = np.ascontiguousarray(np.moveaxis(thick, -1, axis))
    S = np.eye(4)
    S[axis, axis], S[axis, 3] = float(k), (k - 1) / 2.0  # thick voxel j sits at old index k j + (k - 1) / 2
    out = write_nifti(work / f"{name}.nii.gz", thick, A @ S)
    v, f, _, _ = marching_cubes(np.pad(sub, 1), level)
    v = (v - 1.0) @ A[:3, :3].T + A[:3, 3]
    truth = flip_if_inward(Mesh(v.astype(np.float64), f.astype(np.int64)))
    lo = A[:3, 3] + margin_mm
    hi = A[:3, :3] @ (np.array(sub.shape) - 1.0) + A[:3, 3] - margin_mm
    spacing = "x".join("%g" % (k if i == axis else 1) for i in range(3))
    return VolumeCase(name, f"MNI152 WM {sub.shape[0]}x{sub.shape[1]}x{sub.shape[2]} block {block}, {k}-slice average along {'xyz'[axis]} ({spacing} mm), iso {level}",
                      out, PIPELINES / "ultrasound.yaml", {"threshold.lower": level}, truth=truth, roi=(lo, hi))
