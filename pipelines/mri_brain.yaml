# pipelines/mri_brain.yaml: brain surface from the bundled MNI152 T1 template.
#
#   cargo run --release -- run pipelines/mri_brain.yaml
#
# writes out/brain.ply (RAS mm, `comment SPACE=RAS`) and out/brain.report.json.
# The recipe is the thesis' (Hurtado 2018, section 7.8): marching cubes of a segmentation, a
# staircase pass of the adaptive-patch denoiser (delta 0), then a noise pass (delta > 0 with
# bilateral normal filtering); the volume is checked against the marching-cubes surface.
name: mri_brain
input: ../samples/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
output: ../out/brain.ply
stages:
  - load: { xform: auto }
  - threshold: { lower: 20, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar, upsample: auto }   # mask topology, vertices placed by the
                                                         # intensities; thick slices of a clean
                                                         # image upsampled first
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: auto, max_vars: 20 }
  - volume_check: { reference: marching_cubes, tolerance: 0.01, on_violation: error }
  - write_ply: { space: ras, binary: true }
