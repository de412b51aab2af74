# pipelines/ultrasound_spine.yaml: the thesis' ultrasound recipe (Hurtado 2018, section 7.8) on a
# real scan: freehand 3D ultrasound of a spine phantom reconstructed by the PLUS toolkit
# (samples/SpinePhantomFreehandReconstructed.mha, MetaImage, uint8, 0.5 mm; see samples/README.md).
# The bright bone surface lies above about 128; the largest component is the phantom block. There
# is no ground truth: judge the result by eye (the sheet) and by the report.
#
#   cargo run --release -- run pipelines/ultrasound_spine.yaml
#   cargo run --release -- info out/spine.ply
name: ultrasound_spine
input: ../samples/SpinePhantomFreehandReconstructed.mha
output: ../out/spine.ply
stages:
  - load: {}
  - threshold: { lower: 128, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar, upsample: auto }   # mask topology, vertices placed by the
                                                         # intensities; thick slices of a clean
                                                         # image upsampled first
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - volume_check: { reference: marching_cubes, tolerance: 0.02, on_violation: warn }
  - write_ply: { space: ras }
  - render: { output: ../out/spine_sheet.png, modes: [flat, curvature, normals], width: 320, height: 240 }
