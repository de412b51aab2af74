# pipelines/head_mri_oblique.yaml: a real, low-resolution head MRI with anisotropic voxels
# (4 x 4 x 5 mm) and an oblique, LPS-stored affine (dipy's aniso_vox sample). It shows the
# coordinate handling: the surface lands in RAS world mm on the image, outward, in one piece
# (largest component: the threshold also catches noise islands), written as LPS for tools
# that expect DICOM space.
#
#   cargo run --release -- run pipelines/head_mri_oblique.yaml
name: head_mri_oblique
input: ../tests/data/volumes/aniso_vox.nii.gz
output: ../out/head_lps.ply
stages:
  - load: { xform: sform }
  - threshold: { lower: 300, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar }
  - denoise: { name: noise, preset: noise, max_vars: 20, restore_volume: true }
  - volume_check: { reference: marching_cubes, tolerance: 0.005 }
  - write_ply: { space: lps }
