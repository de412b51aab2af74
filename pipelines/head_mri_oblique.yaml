# pipelines/head_mri_oblique.yaml: a real, low-resolution head MRI with anisotropic voxels
# (4 x 4 x 5 mm) and an oblique, LPS-stored affine (dipy's aniso_vox sample). It shows the
# coordinate handling: the surface lands in RAS world mm on the image, outward, in one piece
# (largest component: the threshold also catches noise islands), written as LPS for tools
# that expect DICOM space.
#
# Smoothing is gentle on purpose: with 4-5 mm voxels the head's thin structures are one or two
# voxels thick. One staircase pass with 3 vertex iterations keeps the coarse anatomy; the fold
# guard keeps it free of crossing and flipped faces (the report's `self_intersections`,
# `flipped_faces`: 0), and the local volume correction plus `restore_volume` keep its volume.
# (For a smoother surface, the full two-pass recipe of pipelines/ultrasound.yaml is fold-free
# on this volume too: `medsurf run pipelines/ultrasound.yaml --input ... --set threshold.lower=300`.)
#
#   cargo run --release -- run pipelines/head_mri_oblique.yaml
name: head_mri_oblique
input: ../tests/data/volumes/aniso_vox.nii.gz
output: ../out/head_lps.ply
stages:
  - load: { xform: sform }
  - threshold: { lower: 300, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: mask }
  - denoise: { name: smooth, preset: staircase, vertex_iterations: 3, max_vars: 20, restore_volume: true }
  - volume_check: { reference: marching_cubes, tolerance: 0.005 }
  - write_ply: { space: lps }
