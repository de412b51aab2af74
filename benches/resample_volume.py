#!/usr/bin/env python3
"""Resample a NIfTI volume to a finer grid by trilinear interpolation, for a large real surface.

Why: decimation (issue 16) is measured on a ~1 M-face surface, and no head CT is bundled. The MNI
ICBM152 2009a T1 template (1 mm, skull-stripped) resampled to 0.5 mm and extracted with scalar
marching cubes gives a real brain surface of about 1 M faces: the same anatomy as the 1 mm
surface, sampled four times as densely, with the template's own intensities between the voxel
centres (trilinear, so no new detail is invented and no smoothing is added).

What it writes: a NIfTI-1 file (float32) whose voxel i' lies at the input's voxel i'/FACTOR
(corner-aligned: the first and last voxel centres are the input's), grid (n - 1) * FACTOR + 1 per
axis, affine = input affine with its 3x3 part divided by FACTOR (both the sform and the qform are
set from it, codes as in the input's sform).

Usage: python3 benches/resample_volume.py IN.nii.gz OUT.nii.gz [--factor 2]
Then:  medsurf extract OUT.nii.gz -o head.ply --lower 20 --largest-component --fill-holes \
           --surface scalar
"""

import argparse

import nibabel as nib
import numpy as np
from scipy import ndimage


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--factor", type=int, default=2, help="voxels per input voxel and axis")
    args = ap.parse_args()
    if args.factor < 1:
        ap.error("--factor must be a positive integer")
    img = nib.load(args.input)
    data = np.asanyarray(img.dataobj).astype(np.float32)
    if data.ndim != 3:
        ap.error(f"{args.input}: expected a 3D volume, got shape {data.shape}")
    shape = tuple((n - 1) * args.factor + 1 for n in data.shape)
    # Corner-aligned (grid_mode=False): output voxel i' samples input position i' / factor.
    out = ndimage.zoom(data, [s / n for s, n in zip(shape, data.shape)], order=1,
                       grid_mode=False, mode="nearest", output=np.float32)
    assert out.shape == shape, (out.shape, shape)
    affine = img.affine.copy()
    affine[:3, :3] /= args.factor
    res = nib.Nifti1Image(out, affine)
    code = int(img.header["sform_code"]) or 1
    res.set_sform(affine, code=code)
    res.set_qform(affine, code=code)
    nib.save(res, args.output)
    print(f"{args.input} {data.shape} -> {args.output} {shape}, spacing "
          f"{np.round(nib.affines.voxel_sizes(affine), 4).tolist()} mm")


if __name__ == "__main__":
    main()
