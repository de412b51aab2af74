#!/usr/bin/env python3
"""Writes the label maps of docs/results.md, "Label maps (issue 15)", from the MNI ICBM152 2009a
T1 template (../shared/data/volumes/nilearn/, also samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz).

All are intensity classes of the template (a crude tissue map, not a segmentation; see
samples/README.md): 1 = dark (CSF-like, thin and ragged), 2 = intermediate (grey-matter-like),
3 = bright (white-matter-like), 0 = background.
  tissue_1mm.nii.gz        the classes at 1 mm (197 x 233 x 189)
  tissue_2mm.nii.gz        every second voxel (99 x 117 x 95): samples/mni_tissue_labels_2mm.nii.gz
  tissue_1x1x1.5mm.nii.gz  slices 0, 1.5, 3, ... of the 1 mm classes rounded to the nearest
                           (197 x 233 x 126, 1 x 1 x 1.5 mm)
  tissue24_1x1x1.5mm.nii.gz the 1 x 1 x 1.5 mm classes, each cut into 8 sectors by the planes
                           x = 0 (left / right), y = -18 and z = 18 mm: 24 labels,
                           (class - 1) * 8 + sector + 1
  parcels_2mm.nii.gz       label 2 of the 2 mm map cut into 12 x 12 x 12-voxel blocks, the blocks
                           holding label-2 voxels numbered 10, 11, ... in C order of the block
                           index; labels 1 and 3 kept: 247 labels, most of them thin pieces of a
                           ribbon one or two voxels thick

Usage: python3 benches/label_maps.py T1.nii.gz OUT_DIR   (needs numpy and nibabel)
"""

import sys
from pathlib import Path

import nibabel as nib
import numpy as np


def classes(d):
    lab = np.zeros(d.shape, np.uint8)
    lab[(d > 20) & (d <= 100)] = 1
    lab[(d > 100) & (d <= 165)] = 2
    lab[d > 165] = 3
    return lab


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    t1, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    img = nib.load(t1)
    lab = classes(np.asarray(img.dataobj).astype(np.float32))
    aff = img.affine.copy()
    nib.save(nib.Nifti1Image(lab, aff), out / "tissue_1mm.nii.gz")

    a2 = aff.copy()
    a2[:3, :3] *= 2
    t2 = lab[::2, ::2, ::2]
    nib.save(nib.Nifti1Image(t2, a2), out / "tissue_2mm.nii.gz")

    idx = np.round(np.arange(int(lab.shape[2] / 1.5)) * 1.5).astype(int)
    idx = idx[idx < lab.shape[2]]
    aa = aff.copy()
    aa[:3, 2] *= 1.5
    ta = lab[:, :, idx]
    nib.save(nib.Nifti1Image(ta, aa), out / "tissue_1x1x1.5mm.nii.gz")

    ijk = np.indices(ta.shape).reshape(3, -1)
    xyz = aa[:3, :3] @ ijk + aa[:3, 3:4]
    sector = ((xyz[0] < 0).astype(int) * 4 + (xyz[1] < -18).astype(int) * 2
              + (xyz[2] < 18).astype(int)).reshape(ta.shape)
    t24 = np.where(ta > 0, (ta.astype(int) - 1) * 8 + sector + 1, 0).astype(np.uint8)
    nib.save(nib.Nifti1Image(t24, aa), out / "tissue24_1x1x1.5mm.nii.gz")

    i, j, k = np.indices(t2.shape)
    key = (i // 12) * 10000 + (j // 12) * 100 + (k // 12)
    m = t2 == 2
    _, inv = np.unique(key[m], return_inverse=True)
    parcels = t2.astype(np.uint16)
    parcels[m] = 10 + inv.ravel()
    nib.save(nib.Nifti1Image(parcels, a2), out / "parcels_2mm.nii.gz")
    for f in sorted(out.glob("*.nii.gz")):
        d = np.asarray(nib.load(f).dataobj)
        print(f"{f}: {d.shape}, {len(np.unique(d)) - 1} labels")


if __name__ == "__main__":
    main()
