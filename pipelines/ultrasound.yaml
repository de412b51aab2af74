# pipelines/ultrasound.yaml: the thesis' ultrasound recipe (Hurtado 2018, section 7.8) on an
# ultrasound-like phantom: an ellipsoid in thick slices (0.5 x 0.5 x 2 mm) with multiplicative
# speckle, made by `medsurf phantom` (see samples/README.md); its analytic surface is
# samples/us_phantom_truth.ply, so the result can be judged against truth:
#
#   cargo run --release -- run pipelines/ultrasound.yaml
#   cargo run --release -- compare out/us_phantom.ply samples/us_phantom_truth.ply
name: ultrasound
input: ../samples/us_phantom.nii.gz
output: ../out/us_phantom.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar, upsample: auto }   # mask topology, vertices placed by the
                                                         # intensities; thick slices of a clean
                                                         # image upsampled first
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - volume_check: { reference: marching_cubes, tolerance: 0.02, on_violation: error }
  - write_ply: { space: ras }
  - render: { output: ../out/us_phantom_sheet.png, modes: [flat, curvature, normals], width: 320, height: 240 }
